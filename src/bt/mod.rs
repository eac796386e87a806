//! Behavior trees: synthesis from a task plan, BehaviorTree.CPP v4 XML, a tick engine.
//!
//! This layer knows nothing of RDF: it takes a [`crate::htn::plan::TaskPlan`] and a typed
//! repair policy, and returns a document that a BehaviorTree.CPP 4.x executor can load.
//!
//! # Internals
//!
//! behavior trees: `synth` (PPA subtrees, backchaining, skill subtrees, precompiled
//! repairs from a typed `RepairPolicy`), `xml` (BehaviorTree.CPP v4 writer and reader;
//! no DOCTYPE or entities, bounded depth), `manifest` (node manifests from which the
//! `TreeNodesModel` and the validator are generated), `engine` (an arena tick engine
//! with BT.CPP v4 semantics: reactive and memory controls, decorators, SubTree
//! remapping, blackboard, halting, trace; the built shape is shared behind an `Arc`, so
//! cloning a tree costs only its run-time state; building resolves node IDs and SubTree
//! targets through maps and keeps labels and ports in one string table; the first
//! instance of a SubTree body is recorded as a template (nodes, children, leaves and
//! bindings relative to its start, and the blackboard keys its ports name in first-use
//! order) and later instances copy it and look the keys up in their own scope, which
//! makes the same slots in the same order as building from the document; a body that
//! holds a SubTree, reads the blackboard while building or had an error is always built
//! from the document. Code in `Builder::add` that binds a port to a slot must go
//! through `bound_slot`, and code that reads the blackboard or inlines a SubTree while
//! building must count itself in `Builder::dynamic`, or a copied body would differ; the
//! scope maps of SubTree instances borrow their names from the document during the
//! build, and only the root scope is copied out, for `Tree::get`/`set`), `arena`
//! (synthesis's scratch trees: interned strings, nodes as `u32` ranges in one arena,
//! compared and hashed as integers; only what the document keeps becomes a `Node`,
//! since at 10,000 parts ~70,000 skill bodies are built and ~10 kept; synthesis lifts
//! each skill instance with a `Binder` whose value -> port map is a dense table by
//! symbol, kept across instances and reset after each, and which finds the values that
//! achievers and repairs add to a body by scanning the arena nodes made during that
//! instance in creation order rather than walking the body: the same port order,
//! because every node is made after its children, left to right, and only conditions
//! are made and dropped. Synthesis code that reuses nodes of an earlier instance, or
//! builds an action or helper leaf and then drops it, must keep that invariant or go
//! back to a walk), `sim` (a symbolic simulated world with fault hooks and its physical
//! invariants, checked after every action: one part per gripper, in-hand and
//! gripper-empty exclusive, a part in one place, no part of the assembly at a station;
//! what it acts as, `SimModel`, is built once per plan and shared by every world that
//! runs it, with each primitive's conditions and effects compiled; `SimModel::shared`
//! keeps the prepared plan's `Arc` for the preconditions its failure reasons quote
//! instead of copying them), `simstate` (the world's state interned: symbols and ground
//! atoms numbered once per plan, the state a bit set, so a precondition is a bit test
//! and an effect a bit flip; converts to and from `logic::State` at the boundaries:
//! journal, reports, tests), `dot` (DOT and SVG). Knows nothing of RDF.

mod arena;
pub mod btcpp;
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
    ActionTemplate, PrecompiledRepair, RepairKind, RepairPolicy, RepairScope, Synthesized,
    Verifier, synthesize, synthesize_staged,
};
pub use xml::{parse_xml, read_xml, write_xml};
