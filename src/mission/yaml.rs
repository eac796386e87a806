//! A small YAML tree with source positions, built from saphyr-parser's event stream.
//!
//! We build our own tree instead of using a serde or DOM loader because mission
//! diagnostics need (a) the line and column of every key and value, (b) duplicate keys
//! reported instead of silently overwritten, and (c) hard bounds on nesting depth and on
//! alias expansion so that a hostile file (an alias bomb) is refused, not expanded.

use saphyr_parser::{Event, Parser, ScalarStyle, Span};

/// Position of a node: 1-based line, 1-based column.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Pos {
    pub line: usize,
    pub column: usize,
}

impl Pos {
    fn of(span: &Span) -> Pos {
        Pos {
            line: span.start.line(),
            column: span.start.col() + 1,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub enum Node {
    Scalar {
        value: String,
        /// true for an unquoted scalar (so `~`/`null` mean null only there).
        plain: bool,
        pos: Pos,
    },
    Seq {
        items: Vec<Node>,
        pos: Pos,
    },
    Map {
        entries: Vec<(Node, Node)>,
        pos: Pos,
    },
}

impl Node {
    pub fn pos(&self) -> Pos {
        match self {
            Node::Scalar { pos, .. } | Node::Seq { pos, .. } | Node::Map { pos, .. } => *pos,
        }
    }

    /// The scalar's text, if this is a scalar.
    pub fn as_str(&self) -> Option<&str> {
        match self {
            Node::Scalar { value, .. } => Some(value),
            _ => None,
        }
    }

    /// A plain `~`, `null` or empty scalar.
    pub fn is_null(&self) -> bool {
        matches!(self, Node::Scalar { value, plain: true, .. }
            if value.is_empty() || value == "~" || value == "null" || value == "Null" || value == "NULL")
    }

    pub fn kind(&self) -> &'static str {
        match self {
            Node::Scalar { .. } if self.is_null() => "an empty value",
            Node::Scalar { .. } => "a scalar",
            Node::Seq { .. } => "a list",
            Node::Map { .. } => "a map",
        }
    }
}

/// Bounds that keep a hostile file from exhausting the stack or memory.
#[derive(Debug, Clone, Copy)]
pub struct YamlLimits {
    /// Maximum nesting depth of lists and maps.
    pub max_depth: usize,
    /// Maximum number of nodes in the tree, counting every alias expansion
    /// (`--max-yaml-nodes`). `None`: [`DEFAULT_MAX_YAML_NODES`] or one per byte of the
    /// text, whichever is more (a node takes at least a byte to write, so only aliases
    /// can pass that: the file size limit bounds the rest), and alias expansions alone
    /// at most [`DEFAULT_MAX_YAML_NODES`].
    pub max_nodes: Option<usize>,
}

/// The node limit of a YAML document when `--max-yaml-nodes` is not given, and the
/// most nodes alias expansions may add.
pub const DEFAULT_MAX_YAML_NODES: usize = 1_000_000;

impl Default for YamlLimits {
    fn default() -> Self {
        YamlLimits {
            max_depth: 64,
            max_nodes: None,
        }
    }
}

impl YamlLimits {
    /// The node limit for a text of `len` bytes, and the limit of alias expansions.
    fn nodes_for(&self, len: usize) -> (usize, usize) {
        match self.max_nodes {
            Some(n) => (n, n),
            None => (DEFAULT_MAX_YAML_NODES.max(len), DEFAULT_MAX_YAML_NODES),
        }
    }
}

/// Why a document was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum YamlErrorKind {
    /// Not YAML, or YAML a mission cannot be (a second document, too deep).
    Syntax,
    /// More nodes than the limit (`--max-yaml-nodes`): a limit, not a mistake.
    TooLarge { limit: usize },
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct YamlError {
    pub message: String,
    pub pos: Pos,
    pub kind: YamlErrorKind,
}

enum Frame {
    Seq {
        items: Vec<Node>,
        pos: Pos,
        anchor: usize,
    },
    Map {
        entries: Vec<(Node, Node)>,
        pending_key: Option<Node>,
        pos: Pos,
        anchor: usize,
    },
}

fn count_nodes(n: &Node) -> usize {
    match n {
        Node::Scalar { .. } => 1,
        Node::Seq { items, .. } => 1 + items.iter().map(count_nodes).sum::<usize>(),
        Node::Map { entries, .. } => {
            1 + entries
                .iter()
                .map(|(k, v)| count_nodes(k) + count_nodes(v))
                .sum::<usize>()
        }
    }
}

/// Parses one YAML document. Returns `Ok(None)` for an empty stream.
pub fn parse(text: &str, limits: YamlLimits) -> Result<Option<Node>, YamlError> {
    let mut parser = Parser::new_from_str(text);
    let mut stack: Vec<Frame> = Vec::new();
    let mut anchors: std::collections::HashMap<usize, Node> = std::collections::HashMap::new();
    let mut root: Option<Node> = None;
    let mut documents = 0usize;
    let mut nodes = 0usize;
    let mut expanded = 0usize;
    let (max_nodes, max_expanded) = limits.nodes_for(text.len());

    while let Some(ev) = parser.next_event() {
        let (event, span) = ev.map_err(|e| YamlError {
            message: e.info().to_string(),
            pos: Pos {
                line: e.marker().line(),
                column: e.marker().col() + 1,
            },
            kind: YamlErrorKind::Syntax,
        })?;
        let pos = Pos::of(&span);
        let completed: Option<(Node, usize)> = match event {
            Event::StreamStart | Event::StreamEnd | Event::Nothing | Event::DocumentEnd => None,
            Event::DocumentStart(_) => {
                documents += 1;
                if documents > 1 {
                    return Err(YamlError {
                        message: "a second YAML document (`---`) in one file".into(),
                        pos,
                        kind: YamlErrorKind::Syntax,
                    });
                }
                None
            }
            Event::Scalar(value, style, anchor, _tag) => Some((
                Node::Scalar {
                    value: value.into_owned(),
                    plain: style == ScalarStyle::Plain,
                    pos,
                },
                anchor,
            )),
            Event::Alias(id) => match anchors.get(&id) {
                Some(n) => {
                    let mut n = n.clone();
                    let more = count_nodes(&n);
                    nodes += more;
                    expanded += more;
                    if nodes > max_nodes || expanded > max_expanded {
                        let limit = if expanded > max_expanded {
                            max_expanded
                        } else {
                            max_nodes
                        };
                        return Err(YamlError {
                            message: format!(
                                "the document expands to more than {limit} nodes through aliases (an alias bomb?)"
                            ),
                            pos,
                            kind: YamlErrorKind::TooLarge { limit },
                        });
                    }
                    relocate(&mut n, pos);
                    Some((n, 0))
                }
                None => {
                    return Err(YamlError {
                        message: "alias to an unknown anchor".into(),
                        pos,
                        kind: YamlErrorKind::Syntax,
                    });
                }
            },
            Event::SequenceStart(anchor, _) => {
                if stack.len() >= limits.max_depth {
                    return Err(depth_error(limits, pos));
                }
                stack.push(Frame::Seq {
                    items: Vec::new(),
                    pos,
                    anchor,
                });
                None
            }
            Event::MappingStart(anchor, _) => {
                if stack.len() >= limits.max_depth {
                    return Err(depth_error(limits, pos));
                }
                stack.push(Frame::Map {
                    entries: Vec::new(),
                    pending_key: None,
                    pos,
                    anchor,
                });
                None
            }
            Event::SequenceEnd => match stack.pop() {
                Some(Frame::Seq { items, pos, anchor }) => Some((Node::Seq { items, pos }, anchor)),
                _ => unreachable_frame(pos)?,
            },
            Event::MappingEnd => match stack.pop() {
                Some(Frame::Map {
                    entries,
                    pos,
                    anchor,
                    ..
                }) => Some((Node::Map { entries, pos }, anchor)),
                _ => unreachable_frame(pos)?,
            },
        };
        if let Some((node, anchor)) = completed {
            nodes += 1;
            if nodes > max_nodes {
                return Err(YamlError {
                    message: format!("the document has more than {max_nodes} nodes"),
                    pos,
                    kind: YamlErrorKind::TooLarge { limit: max_nodes },
                });
            }
            if anchor != 0 {
                anchors.insert(anchor, node.clone());
            }
            match stack.last_mut() {
                None => root = Some(node),
                Some(Frame::Seq { items, .. }) => items.push(node),
                Some(Frame::Map {
                    entries,
                    pending_key,
                    ..
                }) => match pending_key.take() {
                    None => *pending_key = Some(node),
                    Some(k) => entries.push((k, node)),
                },
            }
        }
    }
    Ok(root)
}

fn relocate(n: &mut Node, at: Pos) {
    match n {
        Node::Scalar { pos, .. } => *pos = at,
        Node::Seq { pos, items } => {
            *pos = at;
            items.iter_mut().for_each(|i| relocate(i, at));
        }
        Node::Map { pos, entries } => {
            *pos = at;
            for (k, v) in entries {
                relocate(k, at);
                relocate(v, at);
            }
        }
    }
}

fn depth_error(limits: YamlLimits, pos: Pos) -> YamlError {
    YamlError {
        message: format!(
            "lists and maps nested deeper than {} levels",
            limits.max_depth
        ),
        pos,
        kind: YamlErrorKind::Syntax,
    }
}

fn unreachable_frame(pos: Pos) -> Result<Option<(Node, usize)>, YamlError> {
    Err(YamlError {
        message: "unbalanced YAML structure".into(),
        pos,
        kind: YamlErrorKind::Syntax,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(s: &str) -> Node {
        parse(s, YamlLimits::default()).unwrap().unwrap()
    }

    #[test]
    fn positions_are_one_based() {
        let n = p("parts:\n  pA: plain-tile\n");
        let Node::Map { entries, .. } = n else {
            panic!("not a map")
        };
        let Node::Map { entries: inner, .. } = &entries[0].1 else {
            panic!("not a map")
        };
        assert_eq!(inner[0].0.pos(), Pos { line: 2, column: 3 });
        assert_eq!(inner[0].1.pos(), Pos { line: 2, column: 7 });
        assert_eq!(inner[0].1.as_str(), Some("plain-tile"));
    }

    #[test]
    fn duplicate_keys_are_kept_for_the_caller_to_report() {
        let Node::Map { entries, .. } = p("a: 1\na: 2\n") else {
            panic!("not a map")
        };
        assert_eq!(entries.len(), 2);
    }

    #[test]
    fn alias_bomb_is_refused() {
        let mut s = String::from("a0: &a0 [x, x, x, x, x, x, x, x, x, x]\n");
        for i in 1..12 {
            let prev = i - 1;
            s.push_str(&format!(
                "a{i}: &a{i} [*a{prev}, *a{prev}, *a{prev}, *a{prev}, *a{prev}, *a{prev}, *a{prev}, *a{prev}, *a{prev}, *a{prev}]\n"
            ));
        }
        let err = parse(&s, YamlLimits::default()).unwrap_err();
        assert!(err.message.contains("alias bomb"), "{}", err.message);
    }

    #[test]
    fn deep_nesting_is_refused() {
        // Past our own depth limit...
        let s = format!("{}{}", "[".repeat(100), "]".repeat(100));
        let err = parse(&s, YamlLimits::default()).unwrap_err();
        assert!(err.message.contains("nested deeper"), "{}", err.message);
        // ...and far past it, where saphyr-parser's own recursion guard answers first.
        let s = format!("{}{}", "[".repeat(100_000), "]".repeat(100_000));
        let err = parse(&s, YamlLimits::default()).unwrap_err();
        assert!(
            err.message.contains("nested deeper") || err.message.contains("recursion limit"),
            "{}",
            err.message
        );
        assert_eq!(err.pos.line, 1);
    }

    #[test]
    fn syntax_error_has_position() {
        let err = parse("a: [1, 2\nb: 3\n", YamlLimits::default()).unwrap_err();
        assert!(err.pos.line >= 1);
    }
}
