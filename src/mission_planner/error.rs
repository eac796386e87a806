//! Planner errors and their diagnostics.

use std::fmt::Write as _;

use thiserror::Error;

use super::{BlockRelation, Blocking};
use crate::diag::{Diagnostic, Location};

/// Why one attachment of a cycle must come before the next.
#[derive(Debug, Clone, PartialEq)]
pub enum CycleReason {
    /// `blocked` is blocked by `part` (written at `loc`).
    BlockedBy {
        blocked: String,
        part: String,
        loc: Location,
    },
    /// Both attachments are in one stability-dependence group (one step).
    SameStep { loc: Location },
}

/// One link `from -> to` of a precedence cycle.
#[derive(Debug, Clone, PartialEq)]
pub struct CycleLink {
    pub from: String,
    pub to: String,
    pub reason: CycleReason,
}

impl CycleLink {
    pub fn loc(&self) -> &Location {
        match &self.reason {
            CycleReason::BlockedBy { loc, .. } | CycleReason::SameStep { loc } => loc,
        }
    }

    fn describe(&self) -> String {
        match &self.reason {
            CycleReason::BlockedBy { blocked, part, loc } => format!(
                "`{}` before `{}`: {blocked} blocked-by {part} (written at {loc})",
                self.from, self.to
            ),
            CycleReason::SameStep { loc } => format!(
                "`{}` with `{}`: one stability-dependence step (written at {loc})",
                self.from, self.to
            ),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Error)]
pub enum PlanError {
    /// The problem itself is malformed (an index out of range, an unknown part).
    #[error("invalid planning problem: {message}")]
    InvalidProblem {
        message: String,
        loc: Option<Location>,
    },
    /// The must-precede links (with the stability steps) form a cycle.
    #[error("{}", cycle_message(.links))]
    Cycle { links: Vec<CycleLink> },
    /// `done` names an attachment index that does not exist.
    #[error("done attachment #{index} does not exist (the mission has {count} attachments)")]
    UnknownDone { index: usize, count: usize },
    /// `done` lists one attachment twice.
    #[error("attachment `{attachment}` is listed as done twice (positions {first} and {second})")]
    DoneTwice {
        attachment: String,
        first: usize,
        second: usize,
        loc: Location,
    },
    /// The layout engine could not render the graph.
    #[error("cannot render the plan graph: {message}")]
    Render { message: String },
    /// Some attachment can no longer be made, and no repair is known.
    #[error("{}", no_plan_message(.blocks))]
    NoPlan { blocks: Vec<Blocking> },
}

fn cycle_message(links: &[CycleLink]) -> String {
    let mut names: Vec<&str> = links.iter().map(|l| l.from.as_str()).collect();
    if let Some(first) = links.first() {
        names.push(&first.from);
    }
    let mut s = format!("precedence cycle: {}", names.join(" -> "));
    for l in links {
        let _ = write!(s, "; {}", l.describe());
    }
    s
}

fn no_plan_message(blocks: &[Blocking]) -> String {
    let mut s = String::from("no plan from this state");
    for b in blocks {
        let why = match b.relation {
            BlockRelation::BlockedBy => format!(
                "`{}` is blocked by `{}` (written at {}), which done `{}` involves",
                b.blocked, b.part, b.loc, b.done
            ),
            BlockRelation::SameMotion => format!(
                "`{}` comes after `{}` in one motion (same-motion group at {}): `{}` can no longer be brought into place",
                b.done, b.blocked, b.loc, b.part
            ),
        };
        let fix = match b.relation {
            BlockRelation::BlockedBy => format!(
                "`{}` is irreversible and the KB knows no alternative approach for `{}`",
                b.done, b.blocked
            ),
            BlockRelation::SameMotion => format!(
                "`{}` is irreversible, and re-grounding cannot lift a same-motion block",
                b.done
            ),
        };
        let _ = write!(
            s,
            "; attachment `{}` can no longer be made: {why} ({fix})",
            b.blocked
        );
    }
    s
}

impl PlanError {
    pub fn code(&self) -> &'static str {
        match self {
            PlanError::InvalidProblem { .. } => "invalid-plan-problem",
            PlanError::Cycle { .. } => "precedence-cycle",
            PlanError::UnknownDone { .. } => "unknown-done-attachment",
            PlanError::DoneTwice { .. } => "done-twice",
            PlanError::NoPlan { .. } => "no-plan",
            PlanError::Render { .. } => "render-failed",
        }
    }

    pub fn location(&self) -> Option<&Location> {
        match self {
            PlanError::InvalidProblem { loc, .. } => loc.as_ref(),
            PlanError::Cycle { links } => links.first().map(CycleLink::loc),
            PlanError::UnknownDone { .. } => None,
            PlanError::DoneTwice { loc, .. } => Some(loc),
            PlanError::NoPlan { blocks } => blocks.first().map(|b| &b.loc),
            PlanError::Render { .. } => None,
        }
    }

    fn hint(&self) -> &'static str {
        match self {
            PlanError::InvalidProblem { .. } => {
                "this is a bug in the layer that built the problem; please report it"
            }
            PlanError::Cycle { .. } => {
                "remove or correct one of the blocked-by relations named above (or split the stability group)"
            }
            PlanError::UnknownDone { .. } => "name attachments declared in the mission",
            PlanError::DoneTwice { .. } => "list each done attachment once, in the order done",
            PlanError::NoPlan { .. } => {
                "teach the KB an alternative approach for the blocked attachment, or undo by hand"
            }
            PlanError::Render { .. } => "use the DOT output with graphviz instead",
        }
    }
}

impl From<&PlanError> for Diagnostic {
    fn from(e: &PlanError) -> Diagnostic {
        Diagnostic::error(e.code(), e.to_string())
            .at_opt(e.location().cloned())
            .hint(e.hint())
    }
}
