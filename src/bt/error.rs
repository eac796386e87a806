//! Errors of the behavior-tree layer, each convertible into a [`Diagnostic`].

use std::fmt;

use thiserror::Error;

use crate::diag::{Diagnostic, Location};

/// A 1-based line and column (in characters) in an XML text.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Pos {
    pub line: usize,
    pub column: usize,
}

impl fmt::Display for Pos {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.line, self.column)
    }
}

/// Everything that can go wrong while reading, validating, building or synthesizing a tree.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum BtError {
    /// Not well-formed XML, or not the BehaviorTree.CPP v4 document structure.
    #[error("malformed XML: {message}")]
    Xml { message: String, at: Option<Pos> },
    /// A `<!DOCTYPE>` or an entity reference other than the five predefined ones.
    #[error("{message}")]
    Doctype { message: String, at: Option<Pos> },
    /// Elements nested deeper than the reader accepts.
    #[error("elements nested deeper than {limit} levels")]
    TooDeep { limit: usize, at: Option<Pos> },
    /// More nodes than the reader was allowed to read (`--max-tree-nodes`).
    #[error("the document has more than {limit} nodes")]
    TooManyNodes { limit: usize, at: Option<Pos> },
    /// An element with more attributes than the reader accepts.
    #[error("an element has more than {limit} attributes")]
    TooManyAttributes { limit: usize, at: Option<Pos> },
    /// A node ID that is neither a built-in node nor listed in the `<TreeNodesModel>`.
    #[error("unknown node `{id}`")]
    UnknownNode {
        id: String,
        suggestion: Option<String>,
        at: Option<Pos>,
    },
    /// A port without a default that the node does not set.
    #[error("node `{node}` lacks required port `{port}`")]
    MissingPort {
        node: String,
        port: String,
        at: Option<Pos>,
    },
    /// An attribute that is not a port of the node.
    #[error("node `{node}` has no port `{port}`")]
    UnknownPort {
        node: String,
        port: String,
        at: Option<Pos>,
    },
    /// A port value of the wrong type (`num_attempts="three"`).
    #[error("port `{port}` of `{node}`: {message}")]
    BadPortValue {
        node: String,
        port: String,
        message: String,
        at: Option<Pos>,
    },
    /// A decorator without exactly one child, a leaf with children, a control without any.
    #[error("node `{node}` must have {expected}, found {found}")]
    ChildCount {
        node: String,
        expected: &'static str,
        found: usize,
        at: Option<Pos>,
    },
    /// A `SubTree` (or `main_tree_to_execute`) naming no `<BehaviorTree>`.
    #[error("no behavior tree with ID `{id}`")]
    UnknownTree { id: String, at: Option<Pos> },
    /// A node, tree or port name that BehaviorTree.CPP would not accept.
    #[error("invalid {what} `{id}`: {rule}")]
    InvalidName {
        what: &'static str,
        id: String,
        rule: &'static str,
        at: Option<Pos>,
    },
    /// Duplicate IDs, recursive subtrees and other structural problems.
    #[error("{message}")]
    Structure { message: String, at: Option<Pos> },
    /// The plan or the repair policy cannot be turned into a tree.
    #[error("cannot synthesize the behavior tree: {message}")]
    Synthesis { message: String },
}

impl BtError {
    /// The stable diagnostic code.
    pub fn code(&self) -> &'static str {
        match self {
            BtError::Xml { .. } => "bt-xml",
            BtError::Doctype { .. } => "bt-doctype",
            BtError::TooDeep { .. } => "bt-too-deep",
            BtError::TooManyNodes { .. } => "tree-limit",
            BtError::TooManyAttributes { .. } => "bt-too-many-attributes",
            BtError::UnknownNode { .. } => "bt-unknown-node",
            BtError::MissingPort { .. } => "bt-missing-port",
            BtError::UnknownPort { .. } => "bt-unknown-port",
            BtError::BadPortValue { .. } => "bt-bad-port-value",
            BtError::ChildCount { .. } => "bt-child-count",
            BtError::UnknownTree { .. } => "bt-unknown-tree",
            BtError::InvalidName { .. } => "bt-invalid-name",
            BtError::Structure { .. } => "bt-structure",
            BtError::Synthesis { .. } => "bt-synthesis",
        }
    }

    /// Where in the XML text the problem is, if it came from a text.
    pub fn pos(&self) -> Option<Pos> {
        match self {
            BtError::Xml { at, .. }
            | BtError::Doctype { at, .. }
            | BtError::TooDeep { at, .. }
            | BtError::TooManyNodes { at, .. }
            | BtError::TooManyAttributes { at, .. }
            | BtError::UnknownNode { at, .. }
            | BtError::MissingPort { at, .. }
            | BtError::UnknownPort { at, .. }
            | BtError::BadPortValue { at, .. }
            | BtError::ChildCount { at, .. }
            | BtError::UnknownTree { at, .. }
            | BtError::InvalidName { at, .. }
            | BtError::Structure { at, .. } => *at,
            BtError::Synthesis { .. } => None,
        }
    }

    /// The diagnostic, located in `file` (the name the user gave the XML file).
    pub fn to_diagnostic(&self, file: &str) -> Diagnostic {
        let d = Diagnostic::error(self.code(), self.to_string());
        let d = match self.pos() {
            Some(p) => d.at(Location::new(file, p.line, p.column)),
            None => d,
        };
        match self {
            BtError::UnknownNode {
                suggestion: Some(s),
                ..
            } => d.hint(format!(
                "did you mean `{s}`? Custom nodes must be listed in <TreeNodesModel>"
            )),
            BtError::UnknownNode { .. } => d.hint(
                "list the node in <TreeNodesModel> as <Action ID=...> or <Condition ID=...> with its ports",
            ),
            BtError::MissingPort { port, .. } => {
                d.hint(format!("add the attribute `{port}=\"...\"` (a value or a {{blackboard}} entry)"))
            }
            BtError::Doctype { .. } => {
                d.hint("remove the DOCTYPE; BehaviorTree.CPP files need no DTD or entities")
            }
            _ => d,
        }
    }
}

impl From<&BtError> for Diagnostic {
    fn from(e: &BtError) -> Diagnostic {
        e.to_diagnostic("<behavior-tree>")
    }
}
