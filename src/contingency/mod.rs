//! The contingency engine: fault injection, monitoring, classification by rules,
//! the repair escalation ladder, Monte Carlo evaluation and crash-safe execution.
//!
//! # Internals
//!
//! the boundary between execution and knowledge (`model`: `Observation`, `Decision`,
//! trait `Decide`), `faults` (the `FaultCatalog` the KB declares, read by
//! `kb::contingency::fault_catalog`: where each kind strikes, its symptom, its cause's
//! effects, persistence and clearing actions, its mix weight; `NAME@TARGET:ARG` specs;
//! a seeded injector as a `bt::FaultHook` that knows no kind by name: it reports the
//! symptom where the fault showed, an action or a condition node, and the rules
//! classify from that), `engine` (monitoring from the tick trace, the escalation
//! ladder: precompiled repairs, task replan, mission replan, operator, attempts counted
//! on every rung per contingency (one kind at one part's step: a fault that recurs
//! there is the same contingency until the step completes or the plan changes for
//! another), a replan deferred while a precompiled retry around the failing node still
//! has budget, the decision cap a labelled safe stop; world-invariant violations end
//! the run as failed; explanations; the fsynced JSON-lines journal and resume; each
//! decision's wall-clock time from the failure to the tree ready,
//! `RunReport::repair_latencies`, kept out of the deterministic JSON; `journal` opens
//! the journal: an OS file lock, no silent truncation, the run's identity (a digest of
//! mission, KB, rules and options) in its first line, sequence numbers, and the
//! messages that name the line where a resumed run and its journal part; `Prepared`, a
//! plan ready to run, shares plan, document and tree shape, and makes the simulated
//! world's model on first use (the simulator's, not on the repaired tree's path);
//! `Replanner` holds what a replan needs from the KB, read once when the engine is
//! made, so a rung-2/3 repair is in-memory work; after a part substitution the run
//! continues from a `Retyped` pipeline, with every substitution in effect and its own
//! `Replanner`; with `--anticipate` an `Anticipator` worker thread computes the replan
//! from each new set of attachments done ahead of need and, speculatively, the replans
//! from that set plus each of the next `SPECULATE_AHEAD` attachments done early (out of
//! order) and the pipeline rebuilt with each look-alike type of the step in hand's
//! parts (`kb::contingency::look_alike_types`, from `rules/substitution.dl`); a key is
//! the request's shared done list plus an `Extra` (none, one attachment, or the
//! substitutions), and each queued replan carries the replanner of the pipeline it
//! continues and the engine's retype, so a request made after a substitution is
//! computed from the rebuilt pipeline; for each tick the engine lends the anticipator
//! to the monitor (`Ahead`), so an attachment done in the middle of a tick asks at once
//! and, with `--wait-for-worker`, waits for the worker as a robot's motions would let
//! it; a queue the engine shares with the worker lets a failure take a ready replan,
//! wait for the one being computed, or withdraw one not started and compute it itself;
//! a newer request withdraws the older ones still waiting, and the replans of older
//! requests (taken by nobody) go back to the worker to drop, so the control loop never
//! pays for freeing them; dropping the engine does not wait for the worker; the report
//! is the same either way), `eval` (Monte Carlo in three arms on the same trial seeds,
//! `none`, `retry` (a generic root re-tick) and `repairs`, on worker threads, each with
//! its own clone of the decider; counts merge by integer sums, so the report does not
//! depend on the thread count; Wilson intervals, per-kind outcomes by rung, the sweep's
//! SVG chart), `setup` (re-typing parts for the part-substituted replan: the mission's
//! text, read once, rewritten in memory and loaded as the file it came from through
//! `workspace::MissionSource`, so nothing is written and locations name the user's mission).
//! It never queries the KB while running: classification and repair choice come through
//! `Decide`, implemented by `kb::contingency::Reasoner`, and replans through the
//! `Replanner`'s copies (`kb::domain::TaskFacts`, the plan problem, the HTN domain).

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
