//! The HTN task planner (SHOP-style, total order), its domain and the plan validator.
//!
//! - [`domain`]: the typed [`Domain`] (operators, compound tasks, methods) and
//!   [`TaskProblem`] the KB layer (`kb::domain`) compiles from RDF and a mission plan.
//! - `search`: [`plan_tasks`] (and [`plan_tasks_owned`]), depth-first decomposition with backtracking over methods
//!   and bindings; every search ends in a plan, [`HtnError::NoPlan`] (with the deepest
//!   failure) or [`HtnError::Limit`].
//! - [`validate`]: replays a plan's primitives and checks every pre/postcondition and the goal.
//! - [`plan`]: the output types; `to_text` / `to_json` render them.
//!
//! # Internals
//!
//! a SHOP-style total-order HTN planner: compound tasks, methods with CNF preconditions
//! and ordered subtasks, operators with add/delete effects and CNF postconditions,
//! depth-first search with backtracking, limits; the validator replays a plan. The
//! domain is compiled from `ontology/skills.ttl` by `kb::domain`. `plan_tasks_owned`
//! takes the problem by value, so the plan keeps its initial state and goal instead of
//! copying them (the contingency engine's replans use it). Inside the search (`intern`)
//! every symbol is a `u32` numbered in string order, so the interned sorted state
//! visits atoms in the order the string state did and the plans are the same; bindings
//! are arrays by variable, lookups go to a hash set beside the sorted set used for the
//! scans that bind free variables, and strings are rebuilt only for the output
//! `TaskPlan`.

pub mod domain;
mod error;
mod intern;
pub mod plan;
mod render;
mod search;
mod state;
mod validate;

pub use domain::{
    CompoundTask, Domain, Method, Motion, MotionBindings, MotionPoses, Operator, ProblemStep,
    Subtask, TaskProblem,
};
pub use error::{Failure, HtnError, HtnLimits, LimitKind, MethodFailure};
pub use plan::{Formulas, Lifted, Params, PlannedPrimitive, Poses, SkillUse, Task, TaskPlan};
pub use render::TaskPlanText;
pub use search::{ATTACHMENT_VAR, plan_tasks, plan_tasks_owned};
pub use validate::{ValidationError, validate};
