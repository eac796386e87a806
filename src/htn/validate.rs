//! The plan validator: replays the primitive sequence from the plan's initial state.

use thiserror::Error;

use super::plan::TaskPlan;
use crate::diag::Diagnostic;
use crate::logic::{Cnf, State};

/// What the replay found false.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ValidationError {
    #[error("primitive {index} `{name}`: precondition `{clause}` is false before it")]
    Precondition {
        index: usize,
        name: String,
        clause: String,
    },
    #[error("primitive {index} `{name}`: postcondition `{clause}` is false after it")]
    Postcondition {
        index: usize,
        name: String,
        clause: String,
    },
    #[error("primitive {index} `{name}`: condition `{clause}` is not ground")]
    NotGround {
        index: usize,
        name: String,
        clause: String,
    },
    #[error("the goal `{atom}` does not hold at the end of the plan")]
    Goal { atom: String },
}

impl From<&ValidationError> for Diagnostic {
    fn from(e: &ValidationError) -> Diagnostic {
        Diagnostic::error("invalid-task-plan", e.to_string())
            .hint("the primitive sequence was changed, or a primitive's effects do not give the next one's precondition")
    }
}

/// The first clause of a ground CNF that is false (or not ground) in `state`.
fn check(state: &State, cnf: &Cnf) -> Option<(String, bool)> {
    for c in &cnf.0 {
        let mut any = false;
        for l in &c.0 {
            match state.literal(l) {
                Some(true) => {
                    any = true;
                    break;
                }
                Some(false) => {}
                None => return Some((c.to_string(), false)),
            }
        }
        if !any {
            return Some((c.to_string(), true));
        }
    }
    None
}

/// Replays `plan.primitives` from `plan.initial`: every precondition before its
/// primitive, every postcondition after it (delete effects, then add effects applied),
/// and the goal at the end.
pub fn validate(plan: &TaskPlan) -> Result<(), ValidationError> {
    let mut state = plan.initial.clone();
    for (i, p) in plan.primitives.iter().enumerate() {
        if let Some((clause, ground)) = check(&state, &p.pre) {
            return Err(if ground {
                ValidationError::Precondition {
                    index: i,
                    name: p.name.clone(),
                    clause,
                }
            } else {
                ValidationError::NotGround {
                    index: i,
                    name: p.name.clone(),
                    clause,
                }
            });
        }
        for a in &p.del {
            state.remove(a);
        }
        for a in &p.add {
            state.add(a.clone());
        }
        if let Some((clause, ground)) = check(&state, &p.post) {
            return Err(if ground {
                ValidationError::Postcondition {
                    index: i,
                    name: p.name.clone(),
                    clause,
                }
            } else {
                ValidationError::NotGround {
                    index: i,
                    name: p.name.clone(),
                    clause,
                }
            });
        }
    }
    match plan.goal.iter().find(|a| !state.holds(a)) {
        Some(a) => Err(ValidationError::Goal {
            atom: a.to_string(),
        }),
        None => Ok(()),
    }
}
