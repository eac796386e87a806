//! Behavior trees: synthesis from a task plan, BehaviorTree.CPP v4 XML, a tick engine.
//!
//! This layer knows nothing of RDF: it takes a [`crate::htn::plan::TaskPlan`] and a typed
//! repair policy, and returns a document that a BehaviorTree.CPP 4.x executor can load.

mod arena;
pub mod dot;
pub mod engine;
pub mod error;
pub mod manifest;
pub mod model;
pub mod picture;
pub mod pose;
pub mod sim;
pub mod simstate;
pub mod synth;
pub mod xml;

pub use dot::{to_dot, tree_to_dot};
pub use engine::{NodeId, Ports, Status, TraceEvent, Tree, World};
pub use error::{BtError, Pos};
pub use manifest::{Builtin, NodeKind, NodeManifest, PortDirection, PortManifest, Semantics};
pub use model::{BehaviorTreeDoc, Node, TreeDef};
pub use picture::{doc_to_svg, tree_to_svg};
pub use sim::{Fault, FaultHook, SimEvent, SimState, SimWorld};
pub use synth::{
    ActionTemplate, PrecompiledRepair, RepairKind, RepairPolicy, RepairScope, Verifier, synthesize,
};
pub use xml::{parse_xml, read_xml, write_xml};
