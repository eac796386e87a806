//! The plan's picture (`asmkb plan M --svg F`), laid out here by levels.
//!
//! One box per step, showing what the step adds: its kind, its attachments and the
//! parts they join (not the whole subassembly, which grows with every step). Rows are
//! the least-commitment levels, top to bottom; a level of more than [`PER_ROW`] steps
//! wraps onto several rows. Links are drawn without the ones a longer path implies
//! (the transitive reduction), each labelled beside itself, in the gap above its
//! target's row. A plan of more than [`MAX_STEPS`] steps draws its first ones and says
//! how many it left out, so no side exceeds [`svg::MAX_SIDE`] pixels.

use std::collections::HashMap;
use std::fmt::Write as _;

use super::{EdgeReason, MissionPlan, Step, StepKind};
use crate::svg;

/// Boxes per row at most.
pub const PER_ROW: usize = 6;
/// Steps drawn at most.
pub const MAX_STEPS: usize = 300;

const FONT: f64 = 13.0;
const SMALL: f64 = 12.0;
const LABEL: f64 = svg::MIN_FONT;
const LINE: f64 = 17.0;
/// Characters per line in a box.
const CHARS: usize = 32;
/// Lines of attachments, and of parts, per box.
const FIELD_LINES: usize = 3;
const PAD: f64 = 8.0;
const GAP_X: f64 = 36.0;
const MARGIN: f64 = 20.0;

/// The lines of a step's box: a title, then its attachments and parts.
fn box_lines(step: &Step) -> Vec<(String, bool)> {
    let done = if step.done { " (done)" } else { "" };
    let mut lines = vec![(format!("{} {}{done}", step.index, step.kind.name()), true)];
    let atts: Vec<&str> = step.attachments.iter().map(|a| a.as_str()).collect();
    let parts: Vec<&str> = step.parts.iter().map(|p| p.as_str()).collect();
    if step.kind != StepKind::Place && !atts.is_empty() {
        lines.extend(
            svg::wrap("", &atts, CHARS, FIELD_LINES)
                .into_iter()
                .map(|l| (l, false)),
        );
    }
    if step.kind != StepKind::Undo && !parts.is_empty() {
        lines.extend(
            svg::wrap("parts:", &parts, CHARS, FIELD_LINES)
                .into_iter()
                .map(|l| (l, false)),
        );
    }
    lines
}

/// An edge's label lines: at most three reasons, then `(+k more)`.
fn edge_lines(reasons: &[EdgeReason]) -> Vec<String> {
    let mut texts: Vec<String> = reasons.iter().map(EdgeReason::text).collect();
    texts.dedup();
    let mut l: Vec<String> = texts.iter().take(3).map(|t| svg::truncate(t, 44)).collect();
    if texts.len() > 3 {
        l.push(format!("(+{} more)", texts.len() - 3));
    }
    l
}

/// Where a box is: its top-left corner and size.
#[derive(Clone, Copy)]
struct Placed {
    x: f64,
    y: f64,
    h: f64,
}

pub(super) fn plan_svg(plan: &MissionPlan) -> String {
    let drawn = plan.steps.len().min(MAX_STEPS);
    let keep = plan.reduction();
    let edges: Vec<_> = plan
        .edges
        .iter()
        .filter(|e| e.from < drawn && e.to < drawn && keep(e.from, e.to))
        .collect();
    let lines: Vec<Vec<(String, bool)>> = plan.steps[..drawn].iter().map(box_lines).collect();
    let longest = lines
        .iter()
        .flatten()
        .map(|(l, _)| l.chars().count())
        .max()
        .unwrap_or(1);
    let bw = svg::text_width(&"x".repeat(longest), FONT) + 2.0 * PAD;
    let box_h = |i: usize| lines[i].len() as f64 * LINE + PAD;

    // rows: the levels in order, each sorted by the mean x of its drawn predecessors
    let mut preds: HashMap<usize, Vec<usize>> = HashMap::new();
    for e in &edges {
        preds.entry(e.to).or_default().push(e.from);
    }
    let mut slot_x: HashMap<usize, f64> = HashMap::new();
    let mut rows: Vec<Vec<usize>> = Vec::new();
    for level in &plan.levels {
        let mut steps: Vec<usize> = level.iter().copied().filter(|&s| s < drawn).collect();
        if steps.is_empty() {
            continue;
        }
        let key = |s: &usize| -> f64 {
            let xs: Vec<f64> = preds
                .get(s)
                .map(|p| p.iter().filter_map(|q| slot_x.get(q)).copied().collect())
                .unwrap_or_default();
            if xs.is_empty() {
                f64::MAX
            } else {
                xs.iter().sum::<f64>() / xs.len() as f64
            }
        };
        steps.sort_by(|a, b| key(a).total_cmp(&key(b)).then(a.cmp(b)));
        for chunk in steps.chunks(PER_ROW) {
            let n = chunk.len() as f64;
            for (j, &s) in chunk.iter().enumerate() {
                // slot centres, the row centred on the picture's axis
                slot_x.insert(s, j as f64 - (n - 1.0) / 2.0);
            }
            rows.push(chunk.to_vec());
        }
    }
    let widest = rows.iter().map(Vec::len).max().unwrap_or(1) as f64;
    let title_h = 28.0;
    let width = (2.0 * MARGIN + widest * bw + (widest - 1.0) * GAP_X).max(420.0);
    let centre = width / 2.0;

    // the gap above each row holds the labels of the links into it
    let mut label_rows: HashMap<usize, usize> = HashMap::new();
    for e in &edges {
        let r = rows.iter().position(|r| r.contains(&e.to)).unwrap_or(0);
        *label_rows.entry(r).or_default() += edge_lines(&e.reasons).len();
    }
    let mut placed: HashMap<usize, Placed> = HashMap::new();
    let mut y = MARGIN + title_h;
    for (r, row) in rows.iter().enumerate() {
        if r > 0 {
            let labels = label_rows.get(&r).copied().unwrap_or(0) as f64;
            y += 48.0_f64.max(labels.min(4.0) * (LABEL + 3.0) + 24.0);
        }
        let rh = row.iter().map(|&s| box_h(s)).fold(0.0, f64::max);
        for &s in row {
            let cx = centre + slot_x[&s] * (bw + GAP_X);
            placed.insert(
                s,
                Placed {
                    x: cx - bw / 2.0,
                    y,
                    h: box_h(s),
                },
            );
        }
        y += rh;
    }
    let left_out = plan.steps.len() - drawn;
    let height = y + MARGIN + if left_out > 0 { 24.0 } else { 0.0 };

    let mut o = String::new();
    let mut right = width;
    let total = plan.steps.len();
    svg::text(
        &mut o,
        MARGIN,
        MARGIN + 14.0,
        15.0,
        "start",
        " font-weight=\"bold\"",
        &format!(
            "plan of {}: {} {}, {} {}",
            plan.mission,
            total,
            if total == 1 { "step" } else { "steps" },
            plan.levels.len(),
            if plan.levels.len() == 1 {
                "level"
            } else {
                "levels"
            }
        ),
    );
    // links first, under the boxes
    let mut labels = String::new();
    let mut ins: HashMap<usize, usize> = HashMap::new();
    let mut outs: HashMap<usize, usize> = HashMap::new();
    for e in &edges {
        *ins.entry(e.to).or_default() += 1;
        *outs.entry(e.from).or_default() += 1;
    }
    let row_of: HashMap<usize, usize> = rows
        .iter()
        .enumerate()
        .flat_map(|(r, row)| row.iter().map(move |&s| (s, r)))
        .collect();
    let rows_between = |a: usize, b: usize| row_of[&b] > row_of[&a] + 1;
    let mut nth_in: HashMap<usize, usize> = HashMap::new();
    let mut nth_out: HashMap<usize, usize> = HashMap::new();
    for e in &edges {
        let (Some(a), Some(b)) = (placed.get(&e.from), placed.get(&e.to)) else {
            continue;
        };
        let (x0, y0) = (a.x + bw / 2.0, a.y + a.h);
        let (x1, y1) = (b.x + bw / 2.0, b.y);
        let k = ((y1 - y0) / 2.0).max(20.0);
        let at: Vec<String> = e
            .reasons
            .iter()
            .filter_map(|r| match r {
                EdgeReason::BlockedBy { loc, .. } => Some(loc.to_string()),
                _ => None,
            })
            .collect();
        let _ = writeln!(
            o,
            "<path d=\"M{x0:.1},{y0:.1} C{x0:.1},{:.1} {x1:.1},{:.1} {x1:.1},{y1:.1}\" fill=\"none\" stroke=\"#555\" stroke-width=\"1.3\" marker-end=\"url(#arrow)\"><title>{}</title></path>",
            y0 + k,
            y1 - k,
            svg::esc(&at.join(" "))
        );
        // the label beside the link, near the end that fewer links share (the source
        // of links that converge, the target of links that fan out), staggered among
        // the links of that end
        let el = edge_lines(&e.reasons);
        let near_source = ins[&e.to] > outs[&e.from];
        let slot = if near_source {
            let n = nth_out.entry(e.from).or_default();
            *n += 1;
            *n - 1
        } else {
            let n = nth_in.entry(e.to).or_default();
            *n += 1;
            *n - 1
        };
        let lh = LABEL + 2.0;
        let stagger = lh * (slot % 3) as f64;
        // the label's top, in the gap below the source's row or above the target's
        let top = if near_source || rows_between(e.from, e.to) {
            y0 + 6.0 + stagger
        } else {
            y1 - 8.0 - el.len() as f64 * lh - stagger
        };
        let lx = x_at(x0, y0, y0 + k, x1, y1 - k, y1, top + lh / 2.0);
        let ly = top + LABEL;
        for (i, l) in el.iter().enumerate() {
            right = right.max(lx + 5.0 + svg::text_width(l, LABEL) + MARGIN);
            svg::text(
                &mut labels,
                lx + 5.0,
                ly + i as f64 * (LABEL + 2.0),
                LABEL,
                "start",
                " fill=\"#333\" stroke=\"white\" stroke-width=\"3\" paint-order=\"stroke\"",
                l,
            );
        }
    }
    for (s, p) in placed
        .iter()
        .map(|(s, p)| (*s, *p))
        .collect::<std::collections::BTreeMap<_, _>>()
    {
        let step = &plan.steps[s];
        let fill = if step.done {
            "#e4e4e4"
        } else {
            match step.kind {
                StepKind::Place => "#fff6dc",
                StepKind::Attach => "#e6effa",
                StepKind::Undo => "#fbe3e3",
            }
        };
        let _ = writeln!(
            o,
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{bw:.1}\" height=\"{:.1}\" rx=\"4\" fill=\"{fill}\" stroke=\"#333\"/>",
            p.x, p.y, p.h
        );
        for (i, (l, bold)) in lines[s].iter().enumerate() {
            let (size, extra) = if *bold {
                (FONT, " font-weight=\"bold\"")
            } else {
                (SMALL, "")
            };
            svg::text(
                &mut o,
                p.x + PAD,
                p.y + LINE * (i as f64 + 1.0) - 3.0,
                size,
                "start",
                extra,
                l,
            );
        }
    }
    o.push_str(&labels);
    if left_out > 0 {
        svg::text(
            &mut o,
            MARGIN,
            height - MARGIN,
            SMALL,
            "start",
            "",
            &format!(
                "{left_out} more {} not drawn (`asmkb plan --dot` or `--json` has them all)",
                if left_out == 1 { "step" } else { "steps" }
            ),
        );
    }
    o.push_str("</svg>\n");
    svg::open(right, height, &format!("plan of {}", plan.mission)) + &o
}

/// The x of the cubic from (x0, y0) to (x1, y1), whose control points are straight
/// below and above the ends (at heights `c0`, `c1`), where it crosses height `y`.
fn x_at(x0: f64, y0: f64, c0: f64, x1: f64, c1: f64, y1: f64, y: f64) -> f64 {
    let at = |t: f64| {
        let u = 1.0 - t;
        let b = |p0: f64, p1: f64, p2: f64, p3: f64| {
            u * u * u * p0 + 3.0 * u * u * t * p1 + 3.0 * u * t * t * p2 + t * t * t * p3
        };
        (b(x0, x0, x1, x1), b(y0, c0, c1, y1))
    };
    // y rises with t: bisect
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..40 {
        let mid = (lo + hi) / 2.0;
        if at(mid).1 < y {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    at(lo).0
}
