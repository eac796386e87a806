//! The mission planner: orders a mission's attachments into a least-commitment plan
//! (the paper's "Mission Planning") and repairs that plan from a contingent state (the
//! paper's "Mission-level Contingencies").
//!
//! It works on typed values only: the KB/rules layer builds a [`PlanProblem`] (the rules
//! derive must-precede links from blocked-by relations, same-motion groups,
//! reversibility and alternative approaches) and this module never sees RDF, oxigraph or
//! the rule engine.
//!
//! # Steps
//!
//! The plan is a precedence graph (petgraph) whose nodes are *steps*:
//!
//! - **complex attachments**: a stability-dependence group is always one step (its
//!   members are done (almost) concurrently; must-precede links between members only
//!   order them inside the step). A same-motion group (the attachments one motion of a
//!   fastener makes, e.g. screw pB driven through pC into pD makes a1 and a2) is one step
//!   too, unless must-precede orders two of its members (directly or through other
//!   steps): then the group is dissolved and its members stay separate steps.
//! - **placements**: the parts a same-motion step joins other than its fasteners (the
//!   *passive* parts: the first part of each member is its fastener) must be brought
//!   together first. A `place` step is inserted just before the attach step unless the
//!   passive parts are already one subassembly *by then*, i.e. joined by the attachments
//!   the step necessarily follows (its ancestors in the precedence graph, plus
//!   attachments already made when replanning). The placement inherits the attach
//!   step's predecessors.
//!
//! # Levels and the total order
//!
//! `levels[k]` lists the steps whose longest path from a source of the graph has `k`
//! edges; each level is an antichain (its steps may run in any order or in parallel).
//! The total order sorts steps by level, then by the earliest (file-order) attachment of
//! the step (a placement uses the key of the attach step it prepares). This is a
//! topological order since every edge goes from a lower to a higher level.
//!
//! # Replanning
//!
//! [`replan`] takes the attachments already done, in the order they were done, and
//! classifies the state (facts are kept explicit in [`Contingency`] so that rules can
//! re-derive the class):
//!
//! - a not-yet-done attachment `b` is **blocked** when a done attachment `a` makes it
//!   impossible: either a must-precede link `b -> a` exists (b blocked-by a part that a
//!   involves), or `a` and `b` are members of one same-motion step with `b` earlier in
//!   the motion (members are listed in motion order: the fastener passes the parts in
//!   this order, so doing a later member first means the passive parts were not stacked).
//! - nothing blocked: the state is consistent with pi; pi is returned with the done
//!   steps marked (`contingency: None`). A complex step partially done is fine.
//! - every blocked attachment is blocked only by reversible attachments: first-order,
//!   procedural: the plan lists the done steps, `undo` steps for the blocking
//!   attachments (last done first), then pi over what remains.
//! - some attachment is blocked by an irreversible one: higher-order, grounding: the
//!   blocked attachment is re-grounded with its alternative approach (its own
//!   must-precede links are dropped) and the remaining mission is planned again
//!   (pi-hat). Without an alternative approach (or when the block is a same-motion one,
//!   which re-grounding cannot lift) there is no plan: [`PlanError::NoPlan`] names each
//!   such attachment, the done attachment, the blocking part and where the relation was
//!   written.
//!
//! Not modelled: undoing an attachment that later done attachments rest on, and
//! interleaving two complex steps (only precedence and motion order are checked).
//!
//! # Internals
//!
//! precedence graph on petgraph (complex attachments from stability and same-motion
//! groups, placement steps), cycle errors naming the relations and where they were
//! written, least-commitment levels, a deterministic total order, and replanning from a
//! contingent state (undo back to pi, re-grounded pi-hat, or no plan with the reason).
//! Typed values only. A plan's names are `SmolStr`s (inline up to 23 bytes) and an
//! edge's reasons an inline `SmallVec`, so a 10,000-part plan is not a hundred thousand
//! small heap strings and lists.
//!
//! At 100,000 parts the problem no longer fits in the cache, so what reads it in plan
//! order rather than file order pays a cache miss per read: the names are copied out
//! once in file order, the parts are indexed by inline copies of their ids, the edges'
//! reasons are built by reading the links in file order, the total order sorts packed
//! keys, and the topological order runs over the condensed graph's sorted edge list
//! instead of petgraph's linked lists. That took the planner at 100,000 parts from
//! 251–280 to 141–153 ms of CPU (BENCHMARKS.md, "Session 18").

mod build;
mod error;
mod order;
mod picture;
mod render;
mod replan;
mod subassembly;
#[cfg(test)]
mod tests;

/// The plan's inline list and name types, re-exported so users need not depend on them.
pub use smallvec::SmallVec;
pub use smol_str::SmolStr;

use crate::diag::Location;
use crate::mission::Direction;

pub use error::{CycleLink, CycleReason, PlanError};
pub use render::{PlanJson, PlanText, REDUCE_LIMIT};
pub use replan::replan;
pub use subassembly::Subassembly;

/// The input of the mission planner, built by the KB/rules layer.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanProblem {
    /// The mission name, e.g. `paper-example`.
    pub mission: String,
    /// Part ids in file order.
    pub parts: Vec<String>,
    /// Attachments in file order; the indices elsewhere refer to this list.
    pub attachments: Vec<Attachment>,
    /// Must-precede links derived from blocked-by relations.
    pub must_precede: Vec<Precedence>,
    /// Stability-dependence groups: done (almost) concurrently, one complex step.
    pub stability_groups: Vec<Group>,
    /// Attachments one motion of a fastener makes together, members in motion order.
    pub same_motion: Vec<Group>,
}

/// One attachment of the mission.
#[derive(Debug, Clone, PartialEq)]
pub struct Attachment {
    pub id: String,
    /// The parts it joins; the first is the moving part.
    pub parts: Vec<String>,
    /// The attachment type (`screwing`, `gluing`, ...), if known.
    pub kind: Option<String>,
    pub reversible: bool,
    /// The reverse attachment type (`unscrewing`), if any.
    pub undo: Option<String>,
    pub approach: Option<Direction>,
    /// Another side the attachment can be made from; under it the attachment's own
    /// blocked-by relations no longer hold (the paper's re-grounding).
    pub alternative_approach: Option<Direction>,
    pub loc: Location,
}

/// `before` must precede `after` because `blocked` (== `before`) is blocked by `part`,
/// which `after` involves.
#[derive(Debug, Clone, PartialEq)]
pub struct Precedence {
    pub before: usize,
    pub after: usize,
    /// The attachment whose blocked-by relation gave this link.
    pub blocked: usize,
    /// The blocking part.
    pub part: String,
    /// Where the blocked-by relation was written.
    pub loc: Location,
}

/// A group of attachments (indices into [`PlanProblem::attachments`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Group {
    pub members: Vec<usize>,
    pub loc: Location,
}

/// A plan: the steps in total order, the least-commitment levels and the precedence
/// graph between steps.
#[derive(Debug, Clone, PartialEq)]
pub struct MissionPlan {
    pub mission: String,
    /// Steps in the total order; `steps[i].index == i`.
    pub steps: Vec<Step>,
    /// Antichains of step indices, by longest path from a source.
    pub levels: Vec<Vec<usize>>,
    /// The precedence graph between steps (from, to are step indices).
    pub edges: Vec<StepEdge>,
    /// Set by [`replan`] when the state was not consistent with pi.
    pub contingency: Option<Contingency>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StepKind {
    /// Bring parts together (the passive parts of a same-motion step).
    Place,
    /// Make one complex attachment.
    Attach,
    /// Reverse an attachment (unscrew, extract, ...).
    Undo,
}

impl StepKind {
    pub fn name(self) -> &'static str {
        match self {
            StepKind::Place => "place",
            StepKind::Attach => "attach",
            StepKind::Undo => "undo",
        }
    }
}

/// One step of a plan.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    pub index: usize,
    pub kind: StepKind,
    /// Attachment ids, in file order (empty for placements).
    pub attachments: Vec<SmolStr>,
    /// The parts the step touches, sorted.
    pub parts: Vec<SmolStr>,
    /// The sorted part set of the subassembly those parts belong to after the step (for
    /// an undo step: the subassembly the undone attachments' other parts stay in).
    pub subassembly: Subassembly,
    /// Already executed (replanning).
    pub done: bool,
    /// For a partially executed complex step: the attachments already done.
    pub done_attachments: Vec<SmolStr>,
}

/// A link of the precedence graph between two steps.
#[derive(Debug, Clone, PartialEq)]
pub struct StepEdge {
    pub from: usize,
    pub to: usize,
    /// Almost always one reason, held inline: a plan has about four edges per step, so
    /// a heap list (and a heap string per name) for each would be most of the plan's
    /// allocations.
    pub reasons: SmallVec<[EdgeReason; 1]>,
}

/// Why one step precedes another.
#[derive(Debug, Clone, PartialEq)]
pub enum EdgeReason {
    /// `blocked` is blocked by `part` (written at `loc`).
    BlockedBy {
        blocked: SmolStr,
        part: SmolStr,
        loc: Location,
    },
    /// A placement before the attach step it prepares.
    Placement,
    /// Steps already executed, in the order they were done.
    Executed,
    /// An undo step before what follows it.
    Undo,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ContingencyOrder {
    /// pi can be regained.
    First,
    /// pi cannot be regained; a pi-hat is planned.
    Higher,
}

impl ContingencyOrder {
    pub fn name(self) -> &'static str {
        match self {
            ContingencyOrder::First => "first",
            ContingencyOrder::Higher => "higher",
        }
    }
}

/// The knowledge axis of the meta-model a repair needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum KnowledgeAxis {
    Procedural,
    Elemental,
    Grounding,
}

impl KnowledgeAxis {
    pub fn name(self) -> &'static str {
        match self {
            KnowledgeAxis::Procedural => "procedural",
            KnowledgeAxis::Elemental => "elemental",
            KnowledgeAxis::Grounding => "grounding",
        }
    }
}

/// The relation through which a done attachment blocks another.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BlockRelation {
    /// `blocked` is blocked by `part`, which the done attachment involves.
    BlockedBy,
    /// Both are members of one same-motion step and the done one comes later in the
    /// motion: `part` can no longer be brought into place.
    SameMotion,
}

impl BlockRelation {
    pub fn name(self) -> &'static str {
        match self {
            BlockRelation::BlockedBy => "blocked-by",
            BlockRelation::SameMotion => "same-motion",
        }
    }
}

/// The fact "done attachment `done` makes `blocked` impossible".
#[derive(Debug, Clone, PartialEq)]
pub struct Blocking {
    pub blocked: String,
    pub done: String,
    /// Whether `done` can be reversed.
    pub done_reversible: bool,
    pub part: String,
    pub relation: BlockRelation,
    /// Where the blocked-by relation (or the same-motion group) was written.
    pub loc: Location,
}

/// An attachment made from its alternative approach in pi-hat.
#[derive(Debug, Clone, PartialEq)]
pub struct Regrounding {
    pub attachment: String,
    pub from: Option<Direction>,
    pub to: Direction,
}

/// A mission-level contingency, with the facts that classify it.
#[derive(Debug, Clone, PartialEq)]
pub struct Contingency {
    /// Always `"mission"` here.
    pub level: &'static str,
    pub order: ContingencyOrder,
    pub axis: KnowledgeAxis,
    pub reason: String,
    /// The first done attachment (in done order) that decides the class.
    pub done_attachment: String,
    /// The attachments made impossible, in file order.
    pub blocked_attachments: Vec<String>,
    pub blocks: Vec<Blocking>,
    /// Attachments undone by the repair, in undo order.
    pub undone: Vec<String>,
    /// Attachments re-grounded by the repair, in file order.
    pub regrounded: Vec<Regrounding>,
}

/// Plans the mission: steps, levels and the deterministic total order (see the module
/// docs), or the cycle that makes ordering impossible.
pub fn plan(problem: &PlanProblem) -> Result<MissionPlan, PlanError> {
    let ctx = build::Ctx::new(problem)?;
    let graph = build::build(&ctx, &build::Scope::nominal(problem))?;
    Ok(order::finish(&ctx, graph))
}

/// The same ordering as [`plan`], by indices only (no names, subassemblies or edge
/// reasons are materialized): what a later stage needs to walk the plan cheaply.
pub fn order(problem: &PlanProblem) -> Result<Ordering, PlanError> {
    let ctx = build::Ctx::new(problem)?;
    let graph = build::build(&ctx, &build::Scope::nominal(problem))?;
    Ok(order::ordering(order::lay_out(graph)))
}

/// A plan by indices: steps in total order, levels and edges in step indices.
#[derive(Debug, Clone, PartialEq)]
pub struct Ordering {
    pub steps: Vec<OrderedStep>,
    pub levels: Vec<Vec<usize>>,
    /// `(from, to)` step indices, sorted.
    pub edges: Vec<(usize, usize)>,
}

/// One step of an [`Ordering`].
#[derive(Debug, Clone, PartialEq)]
pub struct OrderedStep {
    pub kind: StepKind,
    /// Attachment indices in file order.
    pub attachments: Vec<usize>,
    /// For placements: the part indices placed.
    pub parts: Vec<usize>,
}

/// Owned copies of a plan's names, for callers that keep `String`s.
pub fn to_strings(names: &[SmolStr]) -> Vec<String> {
    names.iter().map(|n| n.to_string()).collect()
}

/// The short label of a direction (`+x` ... `-z`).
pub fn direction_label(d: Direction) -> &'static str {
    Direction::WORDS
        .iter()
        .find(|(_, x)| *x == d)
        .map(|(w, _)| *w)
        .unwrap_or("?")
}
