//! The planner's input: a [`Domain`] (primitive operators, compound tasks and their
//! methods, compiled from the KB by `kb::domain`) and a [`TaskProblem`] (the mission's
//! steps in mission order, the initial state, the goal).
//!
//! Plain Rust values: names are local names (`screw`, `fastenByScrewing`), parts and
//! arms are ids (`pB`, `left`).

use std::collections::BTreeMap;

use litemap::LiteMap;
use nalgebra::Isometry3;

use crate::diag::Location;
use crate::logic::{Arg, Atom, Cnf, Literal, State};

/// A primitive operator `pa = (head, pre, post)` with its add and delete effects.
#[derive(Debug, Clone, PartialEq)]
pub struct Operator {
    /// The head: the primitive's local name (`screw`).
    pub name: String,
    /// The skill it is a primitive of (`fasten`), empty if the KB says none.
    pub skill: String,
    pub pre: Cnf,
    pub post: Cnf,
    pub add: Vec<Literal>,
    pub del: Vec<Literal>,
    /// The named poses it computes (`asm:computesPose`): its tree node writes them.
    pub computes: Vec<String>,
    /// Where it is defined (file).
    pub source: Option<Location>,
}

/// A method `skill_m = (head, pre, subtasks, post)` of one compound task.
#[derive(Debug, Clone, PartialEq)]
pub struct Method {
    pub name: String,
    /// The compound task it refines.
    pub task: String,
    /// Lower first.
    pub priority: i64,
    pub pre: Cnf,
    /// Ordered subtasks (compound tasks or operators).
    pub subtasks: Vec<Subtask>,
    /// Checked after the subtasks (the paper's extension of HTN methods).
    pub post: Cnf,
    pub source: Option<Location>,
}

/// One subtask of a method: a task name and parameter renamings. A variable not renamed
/// keeps the value of the caller's variable of the same name.
#[derive(Debug, Clone, PartialEq)]
pub struct Subtask {
    pub name: String,
    /// `param = ?var` or `param = constant`.
    pub bind: Vec<(String, Arg)>,
}

/// A compound task and its methods, sorted by priority (then name).
#[derive(Debug, Clone, PartialEq)]
pub struct CompoundTask {
    pub name: String,
    /// A skill of the taxonomy (`detect` ... `verify`), as opposed to a step task.
    pub is_skill: bool,
    pub methods: Vec<Method>,
}

/// The planning domain.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Domain {
    pub operators: BTreeMap<String, Operator>,
    pub tasks: BTreeMap<String, CompoundTask>,
}

impl Domain {
    /// Sorts every task's methods by (priority, name).
    pub fn sort_methods(&mut self) {
        for t in self.tasks.values_mut() {
            t.methods
                .sort_by(|a, b| (a.priority, &a.name).cmp(&(b.priority, &b.name)));
        }
    }
}

/// One mission step to plan, in mission order.
#[derive(Debug, Clone, PartialEq)]
pub struct ProblemStep {
    /// The mission step's index.
    pub index: usize,
    /// `place`, `attach` or `undo`.
    pub kind: String,
    pub label: String,
    pub attachments: Vec<String>,
    /// Already executed: not planned again.
    pub done: bool,
    /// Steps that must be done first (the precedence graph).
    pub after: Vec<usize>,
    /// The motions, in order; each is one task of the domain.
    pub motions: Vec<Motion>,
    /// The task that ends the step (`finishStep`), with the step's bindings.
    pub finish: Option<Motion>,
}

/// A motion's single-valued variables by name, in name order. A motion has a few, and
/// a problem has one motion per part: a sorted vector, not a B-tree whose node has
/// room for eleven (at 10,000 parts the motions' maps were a fifth of the planner's
/// heap).
pub type MotionBindings = LiteMap<String, String>;

/// A motion's poses by name, each with the variable it goes with, in name order.
pub type MotionPoses = LiteMap<String, (String, Isometry3<f64>)>;

/// A task instance: a compound task (or operator) name with its variable bindings.
#[derive(Debug, Clone, PartialEq)]
pub struct Motion {
    /// The task: `attachMotion`, `placeMotion`, `undoMotion`, `finishStep`.
    pub task: String,
    /// Single-valued variables: `step`, `motion`, `part`, `target`, `station`, `feature`.
    pub bindings: MotionBindings,
    /// The attachments the motion makes: a clause that mentions `?attachment` holds for
    /// each of them (and vanishes when there are none).
    pub attachments: Vec<String>,
    /// Poses by name (`station`, `grasp`, `target`), each with the variable it goes with:
    /// a primitive gets the poses whose variable it mentions.
    pub poses: MotionPoses,
    /// The direction the moving part travels (`+z`, ...), when the KB gives one: the
    /// attachment's approach, or its alternative one where the mission planner
    /// re-grounded it (pi-hat). Each primitive that mentions `?target` gets it as its
    /// `approach` parameter.
    pub approach: Option<&'static str>,
}

/// The planning problem.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskProblem {
    pub mission: String,
    pub initial: State,
    /// `attached(a)` for every attachment of the mission.
    pub goal: Vec<Atom>,
    pub steps: Vec<ProblemStep>,
}
