//! asmkb: a knowledge base and reasoning engine that plans robotic assembly and repairs
//! the plan when execution goes wrong (Parashar et al., "Meta-Modeling of Assembly
//! Contingencies and Planning for Repair").
//!
//! The pipeline stages are modules that take and return typed values; see
//! ARCHITECTURE.md for the map and the invariants.

#[doc(hidden)]
pub mod allocator;
pub mod bt;
#[doc(hidden)]
pub mod cli;
pub mod contingency;
pub mod diag;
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
pub mod svg;
pub mod vocab;
pub mod workspace;
