//! Pictures of trees in Graphviz DOT (the SVG picture is [`super::picture`]).

use std::fmt::Write as _;

use super::manifest::{Builtin, NodeKind};
use super::model::{BehaviorTreeDoc, Node};

fn esc(s: &str) -> String {
    s.replace('\\', "\\\\").replace('"', "\\\"")
}

/// Symbols in the style of the BT literature: `→` Sequence, `?` Fallback, `⇉` Parallel.
fn shape(doc: &BehaviorTreeDoc, n: &Node) -> (String, &'static str) {
    let label = match Builtin::from_id(&n.id) {
        Some(Builtin::Sequence) => "->".to_string(),
        Some(Builtin::ReactiveSequence) => "R->".to_string(),
        Some(Builtin::SequenceWithMemory) => "->*".to_string(),
        Some(Builtin::Fallback) => "?".to_string(),
        Some(Builtin::ReactiveFallback) => "R?".to_string(),
        Some(Builtin::Parallel) => format!(
            "=> {}/{}",
            n.attr("success_count").unwrap_or("-1"),
            n.attr("failure_count").unwrap_or("1")
        ),
        Some(Builtin::RetryUntilSuccessful) => {
            format!("Retry {}", n.attr("num_attempts").unwrap_or("?"))
        }
        Some(Builtin::Repeat) => format!("Repeat {}", n.attr("num_cycles").unwrap_or("?")),
        Some(Builtin::SubTree) => format!("SubTree {}", n.attr("ID").unwrap_or("?")),
        Some(b) => b.id().to_string(),
        None => {
            let ports: Vec<&str> = n
                .attrs
                .iter()
                .filter(|(k, _)| k != "name" && !k.ends_with("_pose"))
                .map(|(_, v)| v.as_str())
                .collect();
            format!("{}({})", n.id, ports.join(", "))
        }
    };
    let label = match n.name() {
        Some(name) if Builtin::from_id(&n.id).is_some() => format!("{label}\\n{}", esc(name)),
        _ => label,
    };
    let kind = match doc.resolve(&n.id) {
        Some(super::model::Resolved::Custom(m)) => m.kind,
        Some(super::model::Resolved::Builtin(b)) => b.manifest().kind,
        None => NodeKind::Action,
    };
    let style = match kind {
        NodeKind::Condition => "shape=ellipse",
        NodeKind::Action => "shape=box, style=filled, fillcolor=\"#dde8f7\"",
        NodeKind::SubTree => "shape=box, style=\"rounded,filled\", fillcolor=\"#e8f0d8\"",
        NodeKind::Decorator => "shape=hexagon",
        _ => "shape=box",
    };
    (label, style)
}

/// One tree of the document as DOT (SubTrees are drawn as boxes, not expanded).
pub fn tree_to_dot(doc: &BehaviorTreeDoc, tree_id: &str) -> Option<String> {
    let t = doc.tree(tree_id)?;
    let mut out = String::new();
    let _ = writeln!(out, "digraph \"{}\" {{", esc(&t.id));
    out.push_str("  node [fontname=\"Helvetica\"];\n");
    let mut next = 0usize;
    let mut stack: Vec<(&Node, usize, Option<usize>)> = vec![(&t.root, 0, None)];
    while let Some((n, id, parent)) = stack.pop() {
        let (label, style) = shape(doc, n);
        let _ = writeln!(out, "  n{id} [label=\"{}\", {style}];", esc_keep(&label));
        if let Some(p) = parent {
            let _ = writeln!(out, "  n{p} -> n{id};");
        }
        for c in n.children.iter().rev() {
            next += 1;
            stack.push((c, next, Some(id)));
        }
    }
    out.push_str("}\n");
    Some(out)
}

fn esc_keep(s: &str) -> String {
    s.split("\\n").map(esc).collect::<Vec<_>>().join("\\n")
}

/// Every tree of the document, one DOT `digraph` per tree, main tree first.
pub fn to_dot(doc: &BehaviorTreeDoc) -> String {
    let mut ids: Vec<&str> = vec![doc.main_tree.as_str()];
    ids.extend(
        doc.trees
            .iter()
            .map(|t| t.id.as_str())
            .filter(|i| *i != doc.main_tree),
    );
    ids.iter()
        .filter_map(|id| tree_to_dot(doc, id))
        .collect::<Vec<_>>()
        .join("\n")
}
