//! asmkb: a knowledge base and reasoning engine that plans robotic assembly and repairs
//! the plan when execution goes wrong (Parashar et al., "Meta-Modeling of Assembly
//! Contingencies and Planning for Repair").
//!
//! # A short guide
//!
//! Start from a [`workspace::Workspace`]: where the knowledge comes from (the shipped
//! `ontology/`, `kb/` and `rules/`, plus your own Turtle and rule files) and how far
//! each stage may go. Then, for a mission:
//!
//! ```
//! use asmkb::workspace::{MissionSource, Workspace};
//! # let home = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
//! let ws = Workspace::shipped(&home);
//! let mission = home.join("examples/wrs2020-belt-drive.yaml");
//!
//! // which skills apply to which attachment, and why (a proof down to the facts)
//! let r = ws.reason(Some(MissionSource::File(&mission)))?;
//! let rows = r.attachment_skills(None)?;
//! let why = r.why_skill(&rows[0], &rows[0].skills[0]).expect("a proof");
//! println!("{}", why);
//!
//! // the mission plan, the task plan and the behavior tree (BehaviorTree.CPP v4)
//! let p = ws.pipeline(MissionSource::File(&mission), &[])?;
//! let tree = ws.synthesize(&p)?;
//! let xml = asmkb::bt::write_xml(&tree);
//! assert!(xml.contains("BTCPP_format=\"4\""));
//!
//! // a failure: the contingency engine classifies it and repairs on the ladder
//! let mut decide = asmkb::kb::contingency::Reasoner::new(&p.reasoned.kb, &p.reasoned.model)
//!     .map_err(asmkb::workspace::Failure::Invalid)?;
//! let fault = asmkb::contingency::FaultSpec::parse("grasp-failed@bearing_plate:2")
//!     .expect("a fault spec");
//! let opts = asmkb::contingency::engine::RunOptions { faults: vec![fault], ..Default::default() };
//! let run = asmkb::contingency::engine::run_with_faults(&p, &opts, &mut decide, None)
//!     .expect("a run");
//! assert!(run.success(), "{}", run.to_text(false));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! The same pipeline runs behind `asmkb` (the command line) and `asmkb serve` (HTTP/JSON
//! for an executor of BehaviorTree.CPP trees; [`serve`], docs/SERVICE.md). The stages are
//! modules that take and return typed values: [`kb`] (the only one that touches the RDF
//! store), [`rules`], [`mission_planner`], [`htn`], [`bt`], [`contingency`]. See
//! ARCHITECTURE.md for the map and the invariants.

#[doc(hidden)]
pub mod allocator;
pub mod bt;
#[doc(hidden)]
pub mod cli;
pub mod contingency;
pub mod diag;
pub mod episodes;
pub mod fsio;
mod fxhash;
pub mod generate;
pub mod geometry;
pub mod htn;
pub mod kb;
pub mod logic;
pub mod mission;
pub mod mission_planner;
pub mod progress;
pub mod rng;
pub mod rules;
pub mod serve;
pub mod store;
pub mod svg;
pub mod vocab;
pub mod workspace;
