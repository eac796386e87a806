//! The tree picture (`asmkb bt M --svg F`): every tree of the document once, the main
//! tree first, each SubTree drawn once (a SubTree node is a box naming it, as Groot
//! shows it collapsed), laid out left to right: the root at the left, children
//! stacked top to bottom in tick order.
//!
//! Node kinds are drawn as the BT literature draws them: a control node is a small
//! grey box with its symbol (`→` Sequence, `?` Fallback, `⇉` Parallel; `R` marks the
//! reactive ones, `*` the sequence with memory), a decorator a hexagon, an action a
//! blue rectangle, a condition a green ellipse (a stadium), a SubTree a purple
//! rounded box. A legend heads the picture.
//!
//! The width grows with the depth only, the height with the number of leaves. Trees
//! are packed into columns no taller than the main tree (or [`COLUMN`] pixels); a
//! tree of more leaves than a column holds draws its first ones and a node saying how
//! many it left out, and trees that would make the picture wider than
//! [`svg::MAX_SIDE`] are listed, not drawn: no side exceeds [`svg::MAX_SIDE`].

use std::fmt::Write as _;

use super::manifest::{Builtin, NodeKind};
use super::model::{BehaviorTreeDoc, Node, Resolved};
use crate::svg;

/// The tallest column, in pixels.
pub const COLUMN: f64 = 12_000.0;
/// Depth drawn at most; deeper nodes are counted in a `…` node.
const MAX_DEPTH: usize = 32;
const FONT: f64 = 12.0;
const ROW: f64 = 30.0;
const BOX_H: f64 = 22.0;
const PAD: f64 = 8.0;
const GAP_X: f64 = 26.0;
const MARGIN: f64 = 20.0;
const HEADING: f64 = 34.0;
const GAP_COLUMNS: f64 = 60.0;
/// Characters of a label at most.
const LABEL_CHARS: usize = 60;

#[derive(Clone, Copy, PartialEq)]
enum Shape {
    Control,
    Decorator,
    Action,
    Condition,
    SubTree,
    /// The `… k more` stand-in.
    More,
}

struct Item {
    depth: usize,
    row: f64,
    label: String,
    shape: Shape,
    parent: Option<usize>,
}

fn kind_of(doc: &BehaviorTreeDoc, n: &Node) -> NodeKind {
    match doc.resolve(&n.id) {
        Some(Resolved::Custom(m)) => m.kind,
        Some(Resolved::Builtin(b)) => b.manifest().kind,
        None if n.id == "SubTree" => NodeKind::SubTree,
        None => NodeKind::Action,
    }
}

/// The ports shown after an action's or SubTree's id: values, without the name and
/// the poses.
fn ports(n: &Node) -> String {
    let v: Vec<&str> = n
        .attrs
        .iter()
        .filter(|(k, _)| k != "name" && k != "ID" && !k.ends_with("_pose"))
        .map(|(_, v)| v.as_str())
        .collect();
    if v.is_empty() {
        String::new()
    } else {
        format!("({})", v.join(", "))
    }
}

fn label(doc: &BehaviorTreeDoc, n: &Node) -> (String, Shape) {
    let named = |sym: String| match n.name() {
        Some(name) => format!("{sym}  {name}"),
        None => sym,
    };
    let (l, shape) = match Builtin::from_id(&n.id) {
        Some(Builtin::Sequence) => (named("→".into()), Shape::Control),
        Some(Builtin::ReactiveSequence) => (named("R→".into()), Shape::Control),
        Some(Builtin::SequenceWithMemory) => (named("→*".into()), Shape::Control),
        Some(Builtin::Fallback) => (named("?".into()), Shape::Control),
        Some(Builtin::ReactiveFallback) => (named("R?".into()), Shape::Control),
        Some(Builtin::Parallel) => (
            named(format!(
                "⇉ {}/{}",
                n.attr("success_count").unwrap_or("-1"),
                n.attr("failure_count").unwrap_or("1")
            )),
            Shape::Control,
        ),
        Some(Builtin::RetryUntilSuccessful) => (
            named(format!("Retry {}", n.attr("num_attempts").unwrap_or("?"))),
            Shape::Decorator,
        ),
        Some(Builtin::Repeat) => (
            named(format!("Repeat {}", n.attr("num_cycles").unwrap_or("?"))),
            Shape::Decorator,
        ),
        Some(Builtin::SubTree) => (
            format!("{}{}", n.attr("ID").unwrap_or("?"), ports(n)),
            Shape::SubTree,
        ),
        Some(b) => {
            let shape = match b.manifest().kind {
                NodeKind::Decorator => Shape::Decorator,
                NodeKind::Condition => Shape::Condition,
                NodeKind::Control => Shape::Control,
                _ => Shape::Action,
            };
            (named(b.id().to_string()), shape)
        }
        None => {
            let shape = match kind_of(doc, n) {
                NodeKind::Condition => Shape::Condition,
                NodeKind::Decorator => Shape::Decorator,
                NodeKind::Control => Shape::Control,
                NodeKind::SubTree => Shape::SubTree,
                NodeKind::Action => Shape::Action,
            };
            (format!("{}{}", n.id, ports(n)), shape)
        }
    };
    (svg::truncate(&l, LABEL_CHARS), shape)
}

fn count(n: &Node) -> usize {
    1 + n.children.iter().map(count).sum::<usize>()
}

fn more(k: usize, what: &str) -> String {
    format!(
        "… {k} more {} {what}",
        if k == 1 { "node" } else { "nodes" }
    )
}

/// Lays `n` out below `parent`; returns its row (leaves take one row each, a parent
/// sits midway between its first and last child). Stops at `budget` rows.
#[allow(clippy::too_many_arguments)]
fn lay(
    doc: &BehaviorTreeDoc,
    n: &Node,
    depth: usize,
    parent: Option<usize>,
    items: &mut Vec<Item>,
    next_row: &mut usize,
    budget: usize,
) -> f64 {
    let (label, shape) = label(doc, n);
    let me = items.len();
    items.push(Item {
        depth,
        row: 0.0,
        label,
        shape,
        parent,
    });
    let leaf = |items: &mut Vec<Item>, next_row: &mut usize, label: String| {
        let r = *next_row as f64;
        *next_row += 1;
        items.push(Item {
            depth: depth + 1,
            row: r,
            label,
            shape: Shape::More,
            parent: Some(me),
        });
        r
    };
    let row = if n.children.is_empty() {
        let r = *next_row as f64;
        *next_row += 1;
        r
    } else if depth + 1 >= MAX_DEPTH {
        let k: usize = n.children.iter().map(count).sum();
        leaf(items, next_row, more(k, "deeper, not drawn"))
    } else {
        let mut rows = Vec::with_capacity(n.children.len());
        for (i, c) in n.children.iter().enumerate() {
            if *next_row + 1 >= budget {
                let k: usize = n.children[i..].iter().map(count).sum();
                rows.push(leaf(items, next_row, more(k, "not drawn")));
                break;
            }
            rows.push(lay(doc, c, depth + 1, Some(me), items, next_row, budget));
        }
        (rows[0] + rows[rows.len() - 1]) / 2.0
    };
    items[me].row = row;
    row
}

/// One tree laid out: its items, the x of each depth's column and its size.
struct Section {
    title: String,
    items: Vec<Item>,
    col_x: Vec<f64>,
    widths: Vec<f64>,
    w: f64,
    h: f64,
}

fn node_w(item: &Item) -> f64 {
    let extra = match item.shape {
        Shape::Decorator => 16.0,
        Shape::Condition => 14.0,
        _ => 0.0,
    };
    svg::text_width(&item.label, FONT) + 2.0 * PAD + extra
}

fn section(doc: &BehaviorTreeDoc, tree_id: &str, budget: usize) -> Option<Section> {
    let t = doc.tree(tree_id)?;
    let mut items = Vec::new();
    let mut rows = 0;
    lay(doc, &t.root, 0, None, &mut items, &mut rows, budget);
    let depth = items.iter().map(|i| i.depth).max().unwrap_or(0) + 1;
    let mut widths = vec![0.0_f64; depth];
    for i in &items {
        widths[i.depth] = widths[i.depth].max(node_w(i));
    }
    let mut col_x = Vec::with_capacity(depth);
    let mut x = 0.0;
    for w in &widths {
        col_x.push(x);
        x += w + GAP_X;
    }
    let total = count(&t.root);
    let title = format!(
        "{} {}: {total} {}",
        if t.id == doc.main_tree {
            "main tree"
        } else {
            "tree"
        },
        t.id,
        if total == 1 { "node" } else { "nodes" }
    );
    let w = (x - GAP_X).max(svg::text_width(&title, 15.0));
    Some(Section {
        title,
        items,
        col_x,
        widths,
        w,
        h: HEADING + rows as f64 * ROW,
    })
}

fn draw_node(o: &mut String, item: &Item, x: f64, cy: f64) {
    let w = node_w(item);
    let y = cy - BOX_H / 2.0;
    let (fill, text_x) = match item.shape {
        Shape::Control => ("#e2e2e2", x + PAD),
        Shape::Decorator => ("#fbeccb", x + PAD + 8.0),
        Shape::Action => ("#dde8f7", x + PAD),
        Shape::Condition => ("#dff2dc", x + PAD + 7.0),
        Shape::SubTree => ("#ece0f6", x + PAD),
        Shape::More => ("#ffffff", x + PAD),
    };
    match item.shape {
        Shape::Decorator => {
            let _ = writeln!(
                o,
                "<polygon points=\"{:.1},{cy:.1} {:.1},{y:.1} {:.1},{y:.1} {:.1},{cy:.1} {:.1},{:.1} {:.1},{:.1}\" fill=\"{fill}\" stroke=\"#333\"/>",
                x,
                x + 8.0,
                x + w - 8.0,
                x + w,
                x + w - 8.0,
                y + BOX_H,
                x + 8.0,
                y + BOX_H
            );
        }
        shape => {
            let (rx, dash, stroke) = match shape {
                Shape::Condition => (BOX_H / 2.0, "", "#333"),
                Shape::SubTree => (7.0, "", "#6a3d9a"),
                Shape::More => (0.0, " stroke-dasharray=\"4 3\"", "#888"),
                _ => (0.0, "", "#333"),
            };
            let _ = writeln!(
                o,
                "<rect x=\"{x:.1}\" y=\"{y:.1}\" width=\"{w:.1}\" height=\"{BOX_H}\" rx=\"{rx}\" fill=\"{fill}\" stroke=\"{stroke}\"{dash}/>"
            );
        }
    }
    let extra = if item.shape == Shape::Control {
        " font-weight=\"bold\""
    } else {
        ""
    };
    svg::text(o, text_x, cy + 4.0, FONT, "start", extra, &item.label);
}

fn draw_section(o: &mut String, s: &Section, ox: f64, oy: f64) {
    svg::text(
        o,
        ox,
        oy + 16.0,
        15.0,
        "start",
        " font-weight=\"bold\"",
        &s.title,
    );
    let top = oy + HEADING;
    let cy = |row: f64| top + row * ROW + ROW / 2.0;
    for item in &s.items {
        if let Some(p) = item.parent {
            let pi = &s.items[p];
            let px = ox + s.col_x[pi.depth] + node_w(pi);
            let trunk = ox + s.col_x[pi.depth] + s.widths[pi.depth] + GAP_X / 2.0;
            let cx = ox + s.col_x[item.depth];
            let _ = writeln!(
                o,
                "<path d=\"M{px:.1},{:.1} H{trunk:.1} V{:.1} H{cx:.1}\" fill=\"none\" stroke=\"#777\"/>",
                cy(pi.row),
                cy(item.row)
            );
        }
    }
    for item in &s.items {
        draw_node(o, item, ox + s.col_x[item.depth], cy(item.row));
    }
}

const LEGEND: [(&str, Shape); 7] = [
    ("→  Sequence", Shape::Control),
    ("?  Fallback", Shape::Control),
    ("⇉  Parallel", Shape::Control),
    ("decorator", Shape::Decorator),
    ("action", Shape::Action),
    ("condition", Shape::Condition),
    ("SubTree", Shape::SubTree),
];

/// Every tree of the document in one picture (see the module doc).
pub fn doc_to_svg(doc: &BehaviorTreeDoc) -> String {
    let mut ids: Vec<&str> = vec![doc.main_tree.as_str()];
    ids.extend(
        doc.trees
            .iter()
            .map(|t| t.id.as_str())
            .filter(|i| *i != doc.main_tree),
    );
    let budget = ((COLUMN - HEADING) / ROW) as usize;
    let sections: Vec<Section> = ids
        .iter()
        .filter_map(|id| section(doc, id, budget))
        .collect();
    let legend_h = 44.0;
    let column = sections
        .first()
        .map_or(0.0_f64, |s| s.h)
        .clamp(2_400.0, COLUMN);
    // pack the sections into columns
    let mut placed: Vec<(usize, f64, f64)> = Vec::new();
    let (mut x, mut y, mut col_w, mut height) = (MARGIN, MARGIN + legend_h, 0.0_f64, 0.0_f64);
    let mut left_out: Vec<&str> = Vec::new();
    for (i, s) in sections.iter().enumerate() {
        if y + s.h > MARGIN + legend_h + column && col_w > 0.0 {
            x += col_w + GAP_COLUMNS;
            y = MARGIN + legend_h;
            col_w = 0.0;
        }
        if x + s.w + MARGIN > svg::MAX_SIDE {
            left_out.extend(sections[i..].iter().map(|s| s.title.as_str()));
            break;
        }
        placed.push((i, x, y));
        col_w = col_w.max(s.w);
        y += s.h + ROW;
        height = height.max(y);
    }
    let width = (x + col_w + MARGIN).max(760.0);
    let note_h = if left_out.is_empty() { 0.0 } else { 24.0 };
    let height = height + MARGIN + note_h;
    let mut o = svg::open(
        width,
        height,
        &format!("behavior trees of {}", doc.main_tree),
    );
    // the legend
    let mut lx = MARGIN;
    for (text, shape) in LEGEND {
        let item = Item {
            depth: 0,
            row: 0.0,
            label: text.to_string(),
            shape,
            parent: None,
        };
        draw_node(&mut o, &item, lx, MARGIN + BOX_H / 2.0);
        lx += node_w(&item) + 12.0;
    }
    for (i, x, y) in placed {
        draw_section(&mut o, &sections[i], x, y);
    }
    if !left_out.is_empty() {
        svg::text(
            &mut o,
            MARGIN,
            height - MARGIN,
            FONT,
            "start",
            "",
            &format!(
                "not drawn (the picture would be wider than {} px): {}",
                svg::MAX_SIDE,
                left_out.join("; ")
            ),
        );
    }
    o.push_str("</svg>\n");
    o
}

/// One tree of the document alone.
pub fn tree_to_svg(doc: &BehaviorTreeDoc, tree_id: &str) -> Option<String> {
    let budget = ((svg::MAX_SIDE - 2.0 * MARGIN - HEADING) / ROW) as usize;
    let s = section(doc, tree_id, budget)?;
    let (w, h) = (s.w + 2.0 * MARGIN, s.h + 2.0 * MARGIN);
    let mut o = svg::open(w, h, &s.title);
    draw_section(&mut o, &s, MARGIN, MARGIN);
    o.push_str("</svg>\n");
    Some(o)
}
