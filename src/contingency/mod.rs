//! The contingency engine: fault injection, monitoring, classification by rules,
//! the repair escalation ladder, Monte Carlo evaluation and crash-safe execution.

pub mod model;

pub use model::{Decide, Decision, Observation, Symptom};
