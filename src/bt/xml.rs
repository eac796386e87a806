//! BehaviorTree.CPP v4 XML: the writer and the reader.
//!
//! The writer emits the compact form Groot2 writes (`<DetectObject part="pC"/>`, not
//! `<Action ID="DetectObject" .../>`), one `<BehaviorTree>` per tree in document order and
//! one `<TreeNodesModel>` generated from the manifests. The reader accepts both forms,
//! refuses DTDs and entities (nothing is ever expanded), bounds the nesting depth without
//! recursing, and then runs the manifest-driven validator so that every problem of a file
//! is reported at once, each with its line and column.

use std::fmt::Write as _;

use quick_xml::Reader;
use quick_xml::escape::EscapeError;
use quick_xml::events::{BytesStart, Event};
use smol_str::SmolStr;

use super::error::{BtError, Pos};
use super::manifest::{NodeKind, NodeManifest, PortDirection, PortManifest, Semantics};
use super::model::{BehaviorTreeDoc, Node, TreeDef};

/// Deepest element nesting the reader accepts (`<root>` and `<BehaviorTree>` included).
pub const MAX_DEPTH: usize = 256;

// ---------------------------------------------------------------------------
// Writer
// ---------------------------------------------------------------------------

/// The document as BehaviorTree.CPP v4 XML (stable: same document, same bytes).
pub fn write_xml(doc: &BehaviorTreeDoc) -> String {
    let mut out = String::with_capacity(size_hint(doc));
    out.push_str("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    out.push_str("<root BTCPP_format=\"4\" main_tree_to_execute=\"");
    escape_into(&mut out, &doc.main_tree, true);
    out.push_str("\">\n");
    for t in &doc.trees {
        out.push_str("  <BehaviorTree ID=\"");
        escape_into(&mut out, &t.id, true);
        out.push_str("\">\n");
        write_node(&mut out, &t.root, 2);
        out.push_str("  </BehaviorTree>\n");
    }
    if !doc.models.is_empty() {
        out.push_str("  <TreeNodesModel>\n");
        for m in &doc.models {
            write_model(&mut out, m);
        }
        out.push_str("  </TreeNodesModel>\n");
    }
    out.push_str("</root>\n");
    out
}

/// About how many bytes [`write_xml`] writes for `doc` (escapes not counted, the
/// models guessed, a thirty-second more): the text is reserved once instead of doubling
/// as it grows, which at 100,000 parts held a 166 MB and a 332 MB buffer at once for a
/// 180 MB tree.
fn size_hint(doc: &BehaviorTreeDoc) -> usize {
    let mut n = 256 + 512 * doc.models.len();
    for t in &doc.trees {
        n += 40 + t.id.len();
        let mut stack = vec![(&t.root, 2usize)];
        while let Some((node, level)) = stack.pop() {
            let attrs: usize = node.attrs.iter().map(|(k, v)| k.len() + v.len() + 4).sum();
            n += 2 * level + node.id.len() + 4 + attrs;
            if !node.children.is_empty() {
                n += 2 * level + node.id.len() + 4;
                stack.extend(node.children.iter().map(|c| (c, level + 1)));
            }
        }
    }
    n + n / 32
}

fn indent(out: &mut String, level: usize) {
    for _ in 0..level {
        out.push_str("  ");
    }
}

fn write_node(out: &mut String, root: &Node, level: usize) {
    // explicit stack: (node, level, closing?)
    let mut stack: Vec<(&Node, usize, bool)> = vec![(root, level, false)];
    while let Some((n, lv, closing)) = stack.pop() {
        indent(out, lv);
        if closing {
            let _ = writeln!(out, "</{}>", n.id);
            continue;
        }
        out.push('<');
        out.push_str(&n.id);
        for (k, v) in &n.attrs {
            out.push(' ');
            out.push_str(k);
            out.push_str("=\"");
            escape_into(out, v, true);
            out.push('"');
        }
        if n.children.is_empty() {
            out.push_str("/>\n");
        } else {
            out.push_str(">\n");
            stack.push((n, lv, true));
            for c in n.children.iter().rev() {
                stack.push((c, lv + 1, false));
            }
        }
    }
}

fn write_model(out: &mut String, m: &NodeManifest) {
    out.push_str("    <");
    out.push_str(m.kind.as_str());
    out.push_str(" ID=\"");
    escape_into(out, &m.id, true);
    out.push('"');
    let mut meta: Vec<(&str, String)> = Vec::new();
    if let Some(s) = &m.semantics {
        meta.push(("semantics", s.render()));
    }
    meta.extend(m.metadata.iter().map(|(k, v)| (k.as_str(), v.clone())));
    if m.ports.is_empty() && meta.is_empty() {
        out.push_str("/>\n");
        return;
    }
    out.push_str(">\n");
    for p in &m.ports {
        out.push_str("      <");
        out.push_str(p.direction.tag());
        out.push_str(" name=\"");
        escape_into(out, &p.name, true);
        out.push('"');
        if !p.type_name.is_empty() {
            out.push_str(" type=\"");
            escape_into(out, &p.type_name, true);
            out.push('"');
        }
        if let Some(d) = &p.default {
            out.push_str(" default=\"");
            escape_into(out, d, true);
            out.push('"');
        }
        if p.description.is_empty() {
            out.push_str("/>\n");
        } else {
            out.push('>');
            escape_into(out, &p.description, false);
            out.push_str("</");
            out.push_str(p.direction.tag());
            out.push_str(">\n");
        }
    }
    // BT.CPP 4's node metadata (TreeNodeManifest::metadata), which Groot2 shows and
    // the loader ignores
    if !meta.is_empty() {
        out.push_str("      <MetadataFields>\n");
        for (k, v) in meta {
            out.push_str("        <Metadata ");
            out.push_str(k);
            out.push_str("=\"");
            escape_into(out, &v, true);
            out.push_str("\"/>\n");
        }
        out.push_str("      </MetadataFields>\n");
    }
    out.push_str("    </");
    out.push_str(m.kind.as_str());
    out.push_str(">\n");
}

/// XML escaping; in attributes also whitespace controls (so that no parser normalizes them).
fn escape_into(out: &mut String, s: &str, attr: bool) {
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' if attr => out.push_str("&quot;"),
            '\n' if attr => out.push_str("&#10;"),
            '\r' => out.push_str("&#13;"),
            '\t' if attr => out.push_str("&#9;"),
            c => out.push(c),
        }
    }
}

// ---------------------------------------------------------------------------
// Reader
// ---------------------------------------------------------------------------

/// The most attributes one element may have (a BehaviorTree.CPP node has a handful).
pub const MAX_ATTRIBUTES: usize = 1024;

/// Reads and validates a BehaviorTree.CPP v4 document. All validation problems are
/// returned together; a malformed file stops at its first syntax error.
pub fn read_xml(text: &str) -> Result<BehaviorTreeDoc, Vec<BtError>> {
    read_xml_limited(text, usize::MAX)
}

/// [`read_xml`], stopping with [`BtError::TooManyNodes`] at the first node past
/// `max_nodes` (counted as the document is read, before any is validated).
pub fn read_xml_limited(text: &str, max_nodes: usize) -> Result<BehaviorTreeDoc, Vec<BtError>> {
    let doc = parse_xml_limited(text, max_nodes).map_err(|e| vec![e])?;
    let errs = doc.validate();
    if errs.is_empty() { Ok(doc) } else { Err(errs) }
}

/// Byte offset -> line:column (1-based; column in characters).
struct Lines<'a> {
    text: &'a str,
    starts: Vec<usize>,
    /// The last position asked for `(offset, line start, column)`: the reader asks in
    /// increasing order, so a column is counted from there, not from the line's start
    /// (200,000 elements on one line would count the line 200,000 times).
    last: std::cell::Cell<(usize, usize, usize)>,
}

impl<'a> Lines<'a> {
    fn new(text: &'a str) -> Self {
        let mut starts = vec![0];
        starts.extend(text.match_indices('\n').map(|(i, _)| i + 1));
        Lines {
            text,
            starts,
            last: std::cell::Cell::new((0, 0, 1)),
        }
    }

    fn pos(&self, offset: usize) -> Pos {
        let offset = offset.min(self.text.len());
        let line = self.starts.partition_point(|&s| s <= offset).max(1);
        let start = self.starts[line - 1];
        let (last_off, last_start, last_col) = self.last.get();
        let (from, base) = if last_start == start && last_off <= offset {
            (last_off, last_col)
        } else {
            (start, 1)
        };
        let column = self
            .text
            .get(from..offset)
            .map(|s| s.chars().count())
            .unwrap_or(offset - from)
            + base;
        if self.text.is_char_boundary(offset) {
            self.last.set((offset, start, column));
        }
        Pos { line, column }
    }
}

enum Frame {
    Root,
    Tree {
        id: String,
        at: Pos,
        root: Option<Node>,
    },
    Node(Node),
    Models,
    Model(NodeManifest),
    Port {
        port: PortManifest,
    },
    /// A model's `<MetadataFields>`.
    MetadataFields,
    /// One `<Metadata key="value"/>`: its attributes.
    Metadata(Vec<(SmolStr, SmolStr)>, Pos),
    /// Inside an element we skip.
    Skip,
}

/// Parses the document structure without validating node IDs and ports.
pub fn parse_xml(text: &str) -> Result<BehaviorTreeDoc, BtError> {
    parse_xml_limited(text, usize::MAX)
}

/// [`parse_xml`], refusing a document of more than `max_nodes` tree nodes as soon as
/// the reader meets the first node past the limit. The text's size is the caller's to
/// bound (`--max-file-size` for a file, the body limit for `asmkb serve`): a fixed cap
/// here refused the trees asmkb itself writes for 100,000-part missions.
pub fn parse_xml_limited(text: &str, max_nodes: usize) -> Result<BehaviorTreeDoc, BtError> {
    let mut nodes = 0usize;
    let lines = Lines::new(text);
    let mut reader = Reader::from_str(text);
    {
        let c = reader.config_mut();
        c.check_end_names = true;
        c.expand_empty_elements = false;
        c.trim_text(false);
    }
    let mut stack: Vec<Frame> = Vec::new();
    let mut seen_root = false;
    let mut main_tree: Option<String> = None;
    let mut trees: Vec<TreeDef> = Vec::new();
    let mut models: Vec<NodeManifest> = Vec::new();
    let mut seen_models = false;

    loop {
        let ev = match reader.read_event() {
            Ok(ev) => ev,
            Err(e) => {
                let at = lines.pos(reader.error_position() as usize);
                return Err(xml_error(&e, at));
            }
        };
        let end = reader.buffer_position() as usize;
        match ev {
            Event::Start(ref e) | Event::Empty(ref e) => {
                let empty = matches!(ev, Event::Empty(_));
                let start = end.saturating_sub(e.len() + if empty { 3 } else { 2 });
                let at = lines.pos(start);
                if stack.len() >= MAX_DEPTH {
                    return Err(BtError::TooDeep {
                        limit: MAX_DEPTH,
                        at: Some(at),
                    });
                }
                let tag = std::str::from_utf8(e.name().as_ref())
                    .map_err(|_| BtError::Xml {
                        message: "element name is not UTF-8".into(),
                        at: Some(at),
                    })?
                    .to_string();
                let attrs = attributes(e, &lines, at)?;
                let frame = open(
                    &tag,
                    attrs,
                    at,
                    &stack,
                    &mut seen_root,
                    &mut main_tree,
                    &mut seen_models,
                )?;
                if matches!(frame, Frame::Node(_)) {
                    nodes += 1;
                    if nodes > max_nodes {
                        return Err(BtError::TooManyNodes {
                            limit: max_nodes,
                            at: Some(at),
                        });
                    }
                }
                stack.push(frame);
                if empty {
                    close(&mut stack, &mut trees, &mut models)?;
                }
            }
            Event::End(_) => close(&mut stack, &mut trees, &mut models)?,
            Event::Text(t) => {
                // the position is computed only for an error (most texts are indentation)
                let at = || lines.pos(end.saturating_sub(t.len()));
                if t.iter().all(u8::is_ascii_whitespace)
                    && !matches!(stack.last(), Some(Frame::Port { .. }) | None)
                {
                    continue;
                }
                let s = t.unescape().map_err(|e| xml_error(&e, at()))?;
                match stack.last_mut() {
                    Some(Frame::Port { port }) => port.description.push_str(&s),
                    _ if s.trim().is_empty() => {}
                    None => {
                        return Err(BtError::Xml {
                            message: "text outside the <root> element".into(),
                            at: Some(at()),
                        });
                    }
                    _ => {}
                }
            }
            Event::CData(t) => {
                if let Some(Frame::Port { port }) = stack.last_mut() {
                    port.description
                        .push_str(&String::from_utf8_lossy(t.as_ref()));
                }
            }
            Event::DocType(_) => {
                let at = lines.pos(text[..end].rfind("<!").unwrap_or(0));
                return Err(BtError::Doctype {
                    message: "DOCTYPE declarations are not accepted (no DTDs, no entity expansion)"
                        .into(),
                    at: Some(at),
                });
            }
            Event::Decl(_) | Event::PI(_) | Event::Comment(_) => {}
            Event::Eof => break,
        }
    }
    if !stack.is_empty() {
        return Err(BtError::Xml {
            message: "unexpected end of file: unclosed elements".into(),
            at: Some(lines.pos(text.len())),
        });
    }
    if !seen_root {
        return Err(BtError::Xml {
            message: "no <root> element".into(),
            at: Some(lines.pos(text.len())),
        });
    }
    let main_tree = match main_tree {
        Some(m) => m,
        None if trees.len() == 1 => trees[0].id.clone(),
        None => {
            return Err(BtError::Structure {
                message: "<root> needs main_tree_to_execute when it holds several <BehaviorTree>s"
                    .into(),
                at: Some(Pos { line: 1, column: 1 }),
            });
        }
    };
    Ok(BehaviorTreeDoc {
        main_tree,
        trees,
        models,
    })
}

fn xml_error(e: &quick_xml::Error, at: Pos) -> BtError {
    match e {
        quick_xml::Error::Escape(EscapeError::UnrecognizedEntity(_, name)) => BtError::Doctype {
            message: format!(
                "entity reference `&{name};` is not accepted (only &lt; &gt; &amp; &quot; &apos; and character references)"
            ),
            at: Some(at),
        },
        other => BtError::Xml {
            message: other.to_string(),
            at: Some(at),
        },
    }
}

fn attributes(
    e: &BytesStart<'_>,
    lines: &Lines<'_>,
    at: Pos,
) -> Result<Vec<(SmolStr, SmolStr)>, BtError> {
    let _ = lines;
    let mut out = Vec::new();
    // quick-xml's own duplicate check compares each attribute with all before it
    // (quadratic: 200,000 attributes hang it); the count is bounded and duplicates
    // found through a set instead
    let mut keys: crate::fxhash::FxHashSet<Vec<u8>> = Default::default();
    for a in e.attributes().with_checks(false) {
        let a = a.map_err(|err| BtError::Xml {
            message: err.to_string(),
            at: Some(at),
        })?;
        if out.len() >= MAX_ATTRIBUTES {
            return Err(BtError::TooManyAttributes {
                limit: MAX_ATTRIBUTES,
                at: Some(at),
            });
        }
        if !keys.insert(a.key.as_ref().to_vec()) {
            return Err(BtError::Xml {
                message: format!(
                    "duplicate attribute `{}`",
                    String::from_utf8_lossy(a.key.as_ref())
                ),
                at: Some(at),
            });
        }
        let k = std::str::from_utf8(a.key.as_ref())
            .map_err(|_| BtError::Xml {
                message: "attribute name is not UTF-8".into(),
                at: Some(at),
            })?
            .into();
        let v = a.unescape_value().map_err(|err| xml_error(&err, at))?;
        out.push((k, SmolStr::from(v)));
    }
    Ok(out)
}

fn take(attrs: &mut Vec<(SmolStr, SmolStr)>, k: &str) -> Option<String> {
    let i = attrs.iter().position(|(a, _)| a == k)?;
    Some(attrs.remove(i).1.into())
}

#[allow(clippy::too_many_arguments)]
fn open(
    tag: &str,
    mut attrs: Vec<(SmolStr, SmolStr)>,
    at: Pos,
    stack: &[Frame],
    seen_root: &mut bool,
    main_tree: &mut Option<String>,
    seen_models: &mut bool,
) -> Result<Frame, BtError> {
    let structure = |m: String| BtError::Structure {
        message: m,
        at: Some(at),
    };
    match stack.last() {
        None => {
            if tag != "root" || *seen_root {
                return Err(structure(format!(
                    "the document element must be a single <root>, found <{tag}>"
                )));
            }
            *seen_root = true;
            match take(&mut attrs, "BTCPP_format").as_deref() {
                Some("4") => {}
                Some(v) => {
                    return Err(structure(format!(
                        "BTCPP_format=\"{v}\": only BehaviorTree.CPP format 4 is supported"
                    )));
                }
                None => {
                    return Err(structure(
                        "<root> lacks BTCPP_format=\"4\" (BehaviorTree.CPP 4.x requires it)".into(),
                    ));
                }
            }
            *main_tree = take(&mut attrs, "main_tree_to_execute");
            Ok(Frame::Root)
        }
        Some(Frame::Root) => match tag {
            "BehaviorTree" => {
                let id = take(&mut attrs, "ID")
                    .ok_or_else(|| structure("<BehaviorTree> lacks its ID attribute".into()))?;
                Ok(Frame::Tree { id, at, root: None })
            }
            "TreeNodesModel" => {
                if *seen_models {
                    return Err(structure("only one <TreeNodesModel> is allowed".into()));
                }
                *seen_models = true;
                Ok(Frame::Models)
            }
            "include" => Err(structure(
                "<include> is not supported: put every tree in one file".into(),
            )),
            _ => Err(structure(format!(
                "<{tag}> cannot appear in <root> (expected <BehaviorTree> or <TreeNodesModel>)"
            ))),
        },
        Some(Frame::Tree { .. }) | Some(Frame::Node(_)) => {
            let id = match tag {
                "Action" | "Condition" | "Control" | "Decorator" => take(&mut attrs, "ID")
                    .ok_or_else(|| structure(format!("<{tag}> lacks its ID attribute")))?,
                _ => tag.to_string(),
            };
            if let Some((k, _)) = attrs
                .iter()
                .find(|(k, _)| k.starts_with('_') && k != "_autoremap")
            {
                return Err(BtError::UnknownPort {
                    node: id,
                    port: k.to_string(),
                    at: Some(at),
                });
            }
            Ok(Frame::Node(Node {
                id: id.into(),
                attrs,
                children: Vec::new(),
                at: Some(at),
            }))
        }
        Some(Frame::Models) => {
            let kind = NodeKind::parse(tag).ok_or_else(|| {
                structure(format!(
                    "<{tag}> cannot appear in <TreeNodesModel> (expected Action, Condition, Control, Decorator or SubTree)"
                ))
            })?;
            let id = take(&mut attrs, "ID")
                .ok_or_else(|| structure(format!("<{tag}> in <TreeNodesModel> lacks its ID")))?;
            let semantics = match take(&mut attrs, "semantics") {
                Some(s) => Some(Semantics::parse(&s).map_err(|m| BtError::BadPortValue {
                    node: id.clone(),
                    port: "semantics".into(),
                    message: m,
                    at: Some(at),
                })?),
                None => None,
            };
            Ok(Frame::Model(NodeManifest {
                id,
                kind,
                ports: Vec::new(),
                semantics,
                metadata: Vec::new(),
            }))
        }
        Some(Frame::Model(_)) if tag == "MetadataFields" => Ok(Frame::MetadataFields),
        Some(Frame::MetadataFields) if tag == "Metadata" => Ok(Frame::Metadata(attrs, at)),
        Some(Frame::Model(_)) => match PortDirection::from_tag(tag) {
            Some(direction) => {
                let name = take(&mut attrs, "name")
                    .ok_or_else(|| structure(format!("<{tag}> lacks its name attribute")))?;
                Ok(Frame::Port {
                    port: PortManifest {
                        name,
                        direction,
                        type_name: take(&mut attrs, "type").unwrap_or_default(),
                        default: take(&mut attrs, "default"),
                        description: String::new(),
                    },
                })
            }
            None => Ok(Frame::Skip),
        },
        Some(Frame::Port { .. })
        | Some(Frame::Skip)
        | Some(Frame::MetadataFields)
        | Some(Frame::Metadata(..)) => Ok(Frame::Skip),
    }
}

fn close(
    stack: &mut Vec<Frame>,
    trees: &mut Vec<TreeDef>,
    models: &mut Vec<NodeManifest>,
) -> Result<(), BtError> {
    let Some(f) = stack.pop() else {
        return Ok(());
    };
    match f {
        Frame::Node(n) => match stack.last_mut() {
            Some(Frame::Node(p)) => p.children.push(n),
            Some(Frame::Tree { id, root, .. }) => {
                if root.is_some() {
                    return Err(BtError::Structure {
                        message: format!(
                            "<BehaviorTree ID=\"{id}\"> must have exactly one root node"
                        ),
                        at: n.at,
                    });
                }
                *root = Some(n);
            }
            _ => {}
        },
        Frame::Tree { id, at, root } => {
            let root = root.ok_or_else(|| BtError::Structure {
                message: format!("<BehaviorTree ID=\"{id}\"> is empty"),
                at: Some(at),
            })?;
            trees.push(TreeDef {
                id,
                root,
                at: Some(at),
            });
        }
        Frame::Model(m) => models.push(m),
        Frame::Port { port } => {
            if let Some(Frame::Model(m)) = stack.last_mut() {
                m.ports.push(port);
            }
        }
        Frame::Metadata(attrs, at) => {
            let n = stack.len();
            if n >= 2
                && let Some(Frame::Model(m)) = stack.get_mut(n - 2)
            {
                for (k, v) in attrs {
                    if k == "semantics" {
                        m.semantics = Some(Semantics::parse(&v).map_err(|message| {
                            BtError::BadPortValue {
                                node: m.id.clone(),
                                port: "semantics".into(),
                                message,
                                at: Some(at),
                            }
                        })?);
                    } else {
                        m.metadata.push((k.into(), v.into()));
                    }
                }
            }
        }
        Frame::Root | Frame::Models | Frame::MetadataFields | Frame::Skip => {}
    }
    Ok(())
}
