//! Node manifests: what BehaviorTree.CPP calls a `TreeNodeManifest` (registration ID, node
//! type, typed ports). The validator, the XML writer (`<TreeNodesModel>`) and the tick
//! engine's builder all work from these manifests; the built-in nodes have theirs in
//! [`builtins`], the custom Actions and Conditions of a document come with the document.

use std::sync::OnceLock;

use crate::logic::{Cnf, parse_clause};

/// BehaviorTree.CPP's `NodeType`, as written in `<TreeNodesModel>`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum NodeKind {
    Action,
    Condition,
    Control,
    Decorator,
    SubTree,
}

impl NodeKind {
    pub fn as_str(self) -> &'static str {
        match self {
            NodeKind::Action => "Action",
            NodeKind::Condition => "Condition",
            NodeKind::Control => "Control",
            NodeKind::Decorator => "Decorator",
            NodeKind::SubTree => "SubTree",
        }
    }

    pub fn parse(s: &str) -> Option<NodeKind> {
        Some(match s {
            "Action" => NodeKind::Action,
            "Condition" => NodeKind::Condition,
            "Control" => NodeKind::Control,
            "Decorator" => NodeKind::Decorator,
            "SubTree" => NodeKind::SubTree,
            _ => return None,
        })
    }

    /// Whether nodes of this kind are leaves (no child elements).
    pub fn is_leaf(self) -> bool {
        matches!(
            self,
            NodeKind::Action | NodeKind::Condition | NodeKind::SubTree
        )
    }
}

/// `input_port`, `output_port` or `inout_port`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum PortDirection {
    Input,
    Output,
    InOut,
}

impl PortDirection {
    pub fn tag(self) -> &'static str {
        match self {
            PortDirection::Input => "input_port",
            PortDirection::Output => "output_port",
            PortDirection::InOut => "inout_port",
        }
    }

    pub fn from_tag(s: &str) -> Option<PortDirection> {
        Some(match s {
            "input_port" => PortDirection::Input,
            "output_port" => PortDirection::Output,
            "inout_port" => PortDirection::InOut,
            _ => return None,
        })
    }
}

/// The port types the synthesizer uses (written as BehaviorTree.CPP type names).
pub mod types {
    pub const STRING: &str = "std::string";
    pub const INT: &str = "int";
    pub const BOOL: &str = "bool";
    /// `x;y;z;qx;qy;qz;qw` in the assembly frame (metres, unit quaternion).
    pub const POSE: &str = "asmkb::Pose3D";
}

/// One typed port of a node.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct PortManifest {
    pub name: String,
    pub direction: PortDirection,
    /// A BehaviorTree.CPP type name (`std::string`, `int`, [`types::POSE`]); empty if untyped.
    pub type_name: String,
    /// A port with a default may be omitted; one without is required.
    pub default: Option<String>,
    pub description: String,
}

impl PortManifest {
    pub fn input(name: &str, type_name: &str, description: &str) -> Self {
        PortManifest {
            name: name.to_string(),
            direction: PortDirection::Input,
            type_name: type_name.to_string(),
            default: None,
            description: description.to_string(),
        }
    }

    pub fn with_default(mut self, default: &str) -> Self {
        self.default = Some(default.to_string());
        self
    }

    pub fn required(&self) -> bool {
        self.default.is_none() && self.direction != PortDirection::Output
    }
}

/// What a custom condition checks, so that a symbolic world can evaluate it without Rust
/// code per node. Written into `<TreeNodesModel>` as the attribute `semantics`.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Semantics {
    /// A CNF over the node's ports: `in-hand(?part, ?arm)` (variables are port names).
    Cnf(Cnf),
    /// A verification node: the postcondition of the action ticked just before it holds.
    PostOfLastAction,
}

impl Semantics {
    pub const POST_OF_LAST_ACTION: &'static str = "post(last-action)";

    /// `a(?x) ; b(?y) | c(?y)`: clauses separated by ` ; `.
    pub fn render(&self) -> String {
        match self {
            Semantics::Cnf(cnf) => cnf
                .0
                .iter()
                .map(|c| c.to_string())
                .collect::<Vec<_>>()
                .join(" ; "),
            Semantics::PostOfLastAction => Self::POST_OF_LAST_ACTION.to_string(),
        }
    }

    pub fn parse(s: &str) -> Result<Semantics, String> {
        if s.trim() == Self::POST_OF_LAST_ACTION {
            return Ok(Semantics::PostOfLastAction);
        }
        let mut clauses = Vec::new();
        for part in s.split(';') {
            clauses.push(parse_clause(part.trim()).map_err(|e| e.to_string())?);
        }
        Ok(Semantics::Cnf(Cnf(clauses)))
    }
}

/// A node type: registration ID, kind, typed ports.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct NodeManifest {
    pub id: String,
    pub kind: NodeKind,
    pub ports: Vec<PortManifest>,
    /// Conditions only: what the condition checks. Written as BT.CPP 4's node
    /// metadata (`<MetadataFields><Metadata semantics="..."/></MetadataFields>`).
    pub semantics: Option<Semantics>,
    /// Other metadata (key, value), written beside `semantics` (e.g. what a numbered
    /// SubTree variant is a variant of).
    pub metadata: Vec<(String, String)>,
}

impl NodeManifest {
    pub fn new(id: &str, kind: NodeKind, ports: Vec<PortManifest>) -> Self {
        NodeManifest {
            id: id.to_string(),
            kind,
            ports,
            semantics: None,
            metadata: Vec::new(),
        }
    }

    pub fn port(&self, name: &str) -> Option<&PortManifest> {
        self.ports.iter().find(|p| p.name == name)
    }

    /// How many children a node of this type takes: (min, max).
    pub fn child_bounds(&self) -> (usize, usize) {
        match self.kind {
            NodeKind::Control => (1, usize::MAX),
            NodeKind::Decorator => (1, 1),
            _ => (0, 0),
        }
    }
}

/// The built-in nodes the synthesizer and the tick engine support, with BehaviorTree.CPP
/// v4 names and ports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Builtin {
    Sequence,
    ReactiveSequence,
    SequenceWithMemory,
    Fallback,
    ReactiveFallback,
    Parallel,
    Inverter,
    ForceSuccess,
    ForceFailure,
    RetryUntilSuccessful,
    Repeat,
    SubTree,
    AlwaysSuccess,
    AlwaysFailure,
}

impl Builtin {
    pub const ALL: [Builtin; 14] = [
        Builtin::Sequence,
        Builtin::ReactiveSequence,
        Builtin::SequenceWithMemory,
        Builtin::Fallback,
        Builtin::ReactiveFallback,
        Builtin::Parallel,
        Builtin::Inverter,
        Builtin::ForceSuccess,
        Builtin::ForceFailure,
        Builtin::RetryUntilSuccessful,
        Builtin::Repeat,
        Builtin::SubTree,
        Builtin::AlwaysSuccess,
        Builtin::AlwaysFailure,
    ];

    pub fn id(self) -> &'static str {
        match self {
            Builtin::Sequence => "Sequence",
            Builtin::ReactiveSequence => "ReactiveSequence",
            Builtin::SequenceWithMemory => "SequenceWithMemory",
            Builtin::Fallback => "Fallback",
            Builtin::ReactiveFallback => "ReactiveFallback",
            Builtin::Parallel => "Parallel",
            Builtin::Inverter => "Inverter",
            Builtin::ForceSuccess => "ForceSuccess",
            Builtin::ForceFailure => "ForceFailure",
            Builtin::RetryUntilSuccessful => "RetryUntilSuccessful",
            Builtin::Repeat => "Repeat",
            Builtin::SubTree => "SubTree",
            Builtin::AlwaysSuccess => "AlwaysSuccess",
            Builtin::AlwaysFailure => "AlwaysFailure",
        }
    }

    pub fn from_id(id: &str) -> Option<Builtin> {
        Builtin::ALL.iter().copied().find(|b| b.id() == id)
    }

    pub fn manifest(self) -> &'static NodeManifest {
        let all = builtins();
        &all[Builtin::ALL.iter().position(|b| *b == self).unwrap_or(0)]
    }
}

/// The manifests of the built-in nodes, in [`Builtin::ALL`] order.
pub fn builtins() -> &'static [NodeManifest] {
    static ALL: OnceLock<Vec<NodeManifest>> = OnceLock::new();
    ALL.get_or_init(|| {
        Builtin::ALL
            .iter()
            .map(|b| {
                let (kind, ports) = match b {
                    Builtin::Sequence
                    | Builtin::ReactiveSequence
                    | Builtin::SequenceWithMemory
                    | Builtin::Fallback
                    | Builtin::ReactiveFallback => (NodeKind::Control, vec![]),
                    Builtin::Parallel => (
                        NodeKind::Control,
                        vec![
                            PortManifest::input(
                                "success_count",
                                types::INT,
                                "number of children that must succeed (-1: all)",
                            )
                            .with_default("-1"),
                            PortManifest::input(
                                "failure_count",
                                types::INT,
                                "number of children that must fail (-1: all)",
                            )
                            .with_default("1"),
                        ],
                    ),
                    Builtin::Inverter | Builtin::ForceSuccess | Builtin::ForceFailure => {
                        (NodeKind::Decorator, vec![])
                    }
                    Builtin::RetryUntilSuccessful => (
                        NodeKind::Decorator,
                        vec![PortManifest::input(
                            "num_attempts",
                            types::INT,
                            "ticks of a failing child before FAILURE (-1: forever)",
                        )],
                    ),
                    Builtin::Repeat => (
                        NodeKind::Decorator,
                        vec![PortManifest::input(
                            "num_cycles",
                            types::INT,
                            "successes of the child before SUCCESS (-1: forever)",
                        )],
                    ),
                    Builtin::SubTree => (
                        NodeKind::SubTree,
                        vec![
                            PortManifest::input(
                                "_autoremap",
                                types::BOOL,
                                "share every blackboard entry with the parent",
                            )
                            .with_default("false"),
                        ],
                    ),
                    Builtin::AlwaysSuccess | Builtin::AlwaysFailure => (NodeKind::Action, vec![]),
                };
                NodeManifest::new(b.id(), kind, ports)
            })
            .collect()
    })
}

/// BehaviorTree.CPP registration IDs and tree IDs we accept: an ASCII letter or `_`, then
/// letters, digits or `_` (valid XML element names and C++-like identifiers).
pub fn is_valid_id(s: &str) -> bool {
    let mut chars = s.chars();
    match chars.next() {
        Some(c) if c.is_ascii_alphabetic() || c == '_' => {}
        _ => return false,
    }
    chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

pub const ID_RULE: &str =
    "an ID starts with an ASCII letter or `_` and continues with letters, digits or `_`";

/// BehaviorTree.CPP's `IsAllowedPortName`: starts with a letter, and is not `name` or `ID`.
pub fn is_valid_port_name(s: &str) -> bool {
    let mut chars = s.chars();
    match chars.next() {
        Some(c) if c.is_ascii_alphabetic() => {}
        _ => return false,
    }
    s != "name" && s != "ID" && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

pub const PORT_RULE: &str = "a port name starts with an ASCII letter, continues with letters, digits or `_`, and is not `name` or `ID`";

/// `detect-object`, `detectObject` -> `DetectObject`; always a valid ID.
pub fn camel_id(s: &str) -> String {
    let mut out = String::new();
    let mut upper = true;
    for c in s.chars() {
        if c.is_ascii_alphanumeric() {
            if upper {
                out.push(c.to_ascii_uppercase());
                upper = false;
            } else {
                out.push(c);
            }
        } else {
            upper = true;
        }
    }
    if out.is_empty() || out.starts_with(|c: char| c.is_ascii_digit()) {
        out.insert(0, 'N');
    }
    out
}

/// A parameter key as a port name: invalid characters become `_`, a leading non-letter
/// gets a `p` prefix, and `name`/`ID` become `name_`/`ID_`.
pub fn port_name(s: &str) -> String {
    let mut out: String = s
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    if !out.starts_with(|c: char| c.is_ascii_alphabetic()) {
        out.insert(0, 'p');
    }
    if out == "name" || out == "ID" {
        out.push('_');
    }
    out
}
