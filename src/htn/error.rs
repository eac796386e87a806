//! The planner's outcomes other than a plan, and their diagnostics.

use std::fmt;
use std::time::Duration;

use thiserror::Error;

use crate::diag::{Diagnostic, Location};

/// Bounds on one search. Every search ends: a plan, no plan, or one of these reached.
///
/// The expansion and time bounds grow with the mission: a plan of N steps may take
/// `max(max_expansions, expansions_per_step * N)` expansions and `max(timeout,
/// time_per_step * N)`, so that a 100,000-part mission plans with the defaults while a
/// runaway decomposition of a small one is still stopped early. A per-step figure of 0
/// makes its bound fixed (what a bound given on the command line is).
#[derive(Debug, Clone, PartialEq)]
pub struct HtnLimits {
    /// Expansions (method applications plus primitive applications tried), whole plan.
    pub max_expansions: u64,
    /// Depth of the decomposition stack inside one step (recursive methods).
    pub max_depth: usize,
    /// Wall-clock time for the whole plan.
    pub timeout: Duration,
    /// Expansions allowed per mission step, when that is more than `max_expansions`.
    pub expansions_per_step: u64,
    /// Time allowed per mission step, when that is more than `timeout`.
    pub time_per_step: Duration,
}

impl Default for HtnLimits {
    /// 1,000,000 expansions or 500 per step, depth 500, 10 s or 1 ms per step.
    fn default() -> Self {
        HtnLimits {
            max_expansions: 1_000_000,
            max_depth: 500,
            timeout: Duration::from_secs(10),
            expansions_per_step: 500,
            time_per_step: Duration::from_millis(1),
        }
    }
}

impl HtnLimits {
    /// The bounds in force for a plan of `steps` mission steps (per-step figures
    /// folded in, and then 0).
    pub fn for_steps(&self, steps: usize) -> HtnLimits {
        let n = steps as u64;
        HtnLimits {
            max_expansions: self
                .max_expansions
                .max(self.expansions_per_step.saturating_mul(n)),
            max_depth: self.max_depth,
            timeout: self.timeout.max(
                self.time_per_step
                    .saturating_mul(steps.min(u32::MAX as usize) as u32),
            ),
            expansions_per_step: 0,
            time_per_step: Duration::ZERO,
        }
    }
}

/// Which limit stopped the search.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LimitKind {
    Expansions,
    Depth,
    Time,
}

impl LimitKind {
    pub fn name(self) -> &'static str {
        match self {
            LimitKind::Expansions => "expansions",
            LimitKind::Depth => "depth",
            LimitKind::Time => "time",
        }
    }
}

/// Why one method (or operator) could not be applied to a task.
#[derive(Debug, Clone, PartialEq)]
pub struct MethodFailure {
    /// The method's name, or the operator's for a primitive task.
    pub method: String,
    /// `precondition`, `postcondition`, `unbound`, `subtasks` (its subtasks failed deeper).
    pub reason: String,
    /// The false clause, ground as far as the bindings go.
    pub clause: Option<String>,
}

/// The deepest point the search reached in a step before every alternative failed.
#[derive(Debug, Clone, PartialEq)]
pub struct Failure {
    /// The mission step index.
    pub step: usize,
    /// The task that could not be decomposed, with its bindings: `fasten(part=pX, ...)`.
    pub task: String,
    /// The primitives planned in the step before it.
    pub progress: usize,
    /// Each method tried on it and why it failed.
    pub methods: Vec<MethodFailure>,
}

impl fmt::Display for Failure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "task {}", self.task)?;
        if self.methods.is_empty() {
            return f.write_str(": no method or primitive of this name");
        }
        f.write_str(": ")?;
        for (i, m) in self.methods.iter().enumerate() {
            if i > 0 {
                f.write_str("; ")?;
            }
            match &m.clause {
                Some(c) => write!(f, "{} {} `{}` is false", m.method, m.reason, c)?,
                None => write!(f, "{} {}", m.method, m.reason)?,
            }
        }
        Ok(())
    }
}

/// The planner's errors.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum HtnError {
    /// No decomposition of a step exists (and no other step is ready).
    #[error(
        "no task plan for mission `{mission}`: step {step} ({label}) cannot be decomposed; deepest failure: {failure}"
    )]
    NoPlan {
        mission: String,
        step: usize,
        label: String,
        failure: Box<Failure>,
    },
    /// Steps that can never become ready (their predecessors are not planned).
    #[error("no task plan for mission `{mission}`: step {step} waits for steps that never run")]
    Unreachable { mission: String, step: usize },
    #[error("the task planner reached its {} limit ({limit}) in step {step}", .kind.name())]
    Limit {
        kind: LimitKind,
        limit: String,
        step: usize,
    },
    /// A condition, effect or subtask string of the KB that does not parse or refers to
    /// nothing.
    #[error("malformed {what} `{text}` of `{subject}`: {message}")]
    BadCondition {
        subject: String,
        what: String,
        text: String,
        message: String,
        /// Boxed to keep the error small on the happy path.
        location: Option<Box<Location>>,
    },
    /// The mission plan and the KB disagree (an attachment the KB does not know).
    #[error("task problem: {0}")]
    Problem(String),
}

impl From<&HtnError> for Diagnostic {
    fn from(e: &HtnError) -> Diagnostic {
        match e {
            HtnError::NoPlan { failure, .. } => Diagnostic::error("no-task-plan", e.to_string())
                .hint(if failure.methods.is_empty() {
                    "declare the task as an asm:SkillPrimitive or give it an asm:SkillMethod".to_string()
                } else {
                    "add a method whose preconditions hold (ontology/skills.ttl or --kb FILE), or check the part types and attachment types of the mission".to_string()
                }),
            HtnError::Unreachable { .. } => Diagnostic::error("no-task-plan", e.to_string())
                .hint("the mission plan's precedence graph has an edge to a step that is not in it"),
            HtnError::Limit { kind, .. } => Diagnostic::error("htn-limit", e.to_string()).hint(
                match kind {
                    LimitKind::Time => "raise the task planner's timeout",
                    LimitKind::Expansions => "raise the task planner's expansion limit, or give methods stronger preconditions",
                    LimitKind::Depth => "a method probably recurses without progress (check its subtasks)",
                },
            ),
            HtnError::BadCondition { location, .. } => {
                Diagnostic::error("bad-condition", e.to_string())
                    .at_opt(location.as_deref().cloned())
                    .hint("a clause is literals joined by `|`, each `name(?var, ...)` or `!name(...)`; subtasks are names joined by ` ; `")
            }
            HtnError::Problem(_) => Diagnostic::error("bad-task-problem", e.to_string()),
        }
    }
}
