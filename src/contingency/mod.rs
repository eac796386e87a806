//! The contingency engine: fault injection, monitoring, classification by rules,
//! the repair escalation ladder, Monte Carlo evaluation and crash-safe execution.

pub mod engine;
pub mod eval;
pub mod faults;
pub mod journal;
pub mod model;
pub mod setup;

pub use engine::{
    Engine, Explained, JournalOptions, RunOptions, RunReport, run_journaled, run_with_faults,
};
pub use eval::{EvalOptions, EvalReport, eval};
pub use faults::{FaultCatalog, FaultKind, FaultSpec, Injector};
pub use model::{Decide, Decision, Observation, Symptom};
