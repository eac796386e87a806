//! The task planner's output and the behavior-tree synthesizer's input: a task network
//! (mission steps -> skills -> primitives) and the grounded primitive sequence.
//!
//! These types know nothing of RDF: every name is a plain string (part ids such as
//! `pB`, arms `left`/`right`, skill and primitive local names such as `pickUp`, `screw`).

use litemap::LiteMap;
use nalgebra::Isometry3;

use crate::logic::{Atom, Cnf, Name, State};

/// A primitive's named parameters, ordered by name: a sorted vector, since a
/// primitive has a handful (a `BTreeMap` allocates a node of eleven slots for one, and
/// the parameters and poses were 40 % of a large plan's heap).
pub type Params = LiteMap<Name, Name>;

/// A primitive's named poses in the assembly frame, ordered by name (see [`Params`]).
pub type Poses = LiteMap<Name, Isometry3<f64>>;

/// A whole task plan for one mission.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskPlan {
    pub mission: String,
    /// One task per mission step, in execution order.
    pub tasks: Vec<Task>,
    /// The primitive sequence, in execution order; tasks refer to it by index.
    pub primitives: Vec<PlannedPrimitive>,
    /// The state the plan starts from.
    pub initial: State,
    /// What must hold at the end (every attachment done).
    pub goal: Vec<Atom>,
}

/// One mission step decomposed into skills.
#[derive(Debug, Clone, PartialEq)]
pub struct Task {
    /// The mission step's index.
    pub step: usize,
    /// `place`, `attach` or `undo`.
    pub kind: String,
    /// Human-readable: `place pC on pD`, `attach a1+a2 (screw pB)`.
    pub label: String,
    /// The attachments the step makes (ids).
    pub attachments: Vec<String>,
    pub skills: Vec<SkillUse>,
}

/// One skill of a task, with the method that decomposed it.
#[derive(Debug, Clone, PartialEq)]
pub struct SkillUse {
    /// The skill's local name: `detect`, `pickUp`, `move`, `align`, `fasten`, `release`, `verify`.
    pub skill: String,
    /// The method's local name (`fastenByScrewing`), or the skill's default decomposition.
    pub method: String,
    /// Indices into [`TaskPlan::primitives`].
    pub primitives: Vec<usize>,
}

/// A grounded skill primitive `pa = (head, pre, post)` with its parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedPrimitive {
    pub index: usize,
    /// The task (mission step index) it belongs to.
    pub step: usize,
    /// The skill it belongs to (`fasten`).
    pub skill: Name,
    /// The primitive's local name (`screw`), the head of `pa`.
    pub name: Name,
    /// `left` or `right`.
    pub arm: Name,
    /// Named parameters: `part`, `target`, `arm`, `station`, `attachment`, ...
    pub params: Params,
    /// Named poses (`grasp`, `target`, `station`) in the assembly frame.
    pub poses: Poses,
    /// Ground precondition, checked before the action.
    pub pre: Cnf,
    /// Ground postcondition, checked after the action (the paper's extension).
    pub post: Cnf,
    pub add: Vec<Atom>,
    pub del: Vec<Atom>,
    /// The named poses of `poses` it computes (its tree node writes them to the
    /// blackboard through output ports).
    pub computes: Vec<Name>,
}
