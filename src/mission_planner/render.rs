//! Plan output: text, JSON (hand-built, stable shape), DOT and SVG (drawn by
//! `picture`).

use std::fmt::Write as _;

use petgraph::algo::tred::{dag_to_toposorted_adjacency_list, dag_transitive_reduction_closure};
use petgraph::graph::{DiGraph, NodeIndex};
use serde::ser::{Serialize, SerializeMap, Serializer};
use serde_json::{Value, json};
use std::collections::HashSet;
use std::fmt;

use super::error::PlanError;
use super::{
    Blocking, Contingency, EdgeReason, MissionPlan, Regrounding, Step, StepEdge, StepKind,
    direction_label,
};

/// The largest plan whose drawing leaves out implied links.
pub const REDUCE_LIMIT: usize = 2_000;

/// A step's text, formatted as it is written.
struct StepText<'a>(&'a Step);

impl fmt::Display for StepText<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let step = self.0;
        if step.kind == StepKind::Undo {
            return write!(f, "undo {}", step.attachments.join(","));
        }
        for (i, p) in step.subassembly.iter().enumerate() {
            if i > 0 {
                f.write_str("+")?;
            }
            f.write_str(p)?;
        }
        Ok(())
    }
}

/// A plan's text (see [`MissionPlan::text`]): each step names the subassembly it makes
/// by the index of the step that began it, `[k]`, then writes what it adds: the loose
/// parts and the other subassemblies it joins (`[0] pC+pD -> [0] +pB -> [0] +pA`). A
/// step that adds nothing writes its attachments, `[0] (a3)`; an undo step `undo a2`.
/// Subassemblies are followed with a union-find over the parts the steps touch, so the
/// text and the time grow with the plan, not with the square of its size.
pub struct PlanText<'a>(&'a MissionPlan);

/// The subassemblies so far: each part a step touched is a node; a set's root holds
/// the index of the set's first step.
#[derive(Default)]
struct Joined<'a> {
    node: crate::fxhash::FxHashMap<&'a str, usize>,
    parent: Vec<usize>,
    first: Vec<usize>,
}

impl<'a> Joined<'a> {
    fn root(&mut self, mut n: usize) -> usize {
        while self.parent[n] != n {
            self.parent[n] = self.parent[self.parent[n]];
            n = self.parent[n];
        }
        n
    }

    fn add(&mut self, part: &'a str, root: usize) {
        let n = self.parent.len();
        self.parent.push(root);
        self.first.push(usize::MAX);
        self.node.insert(part, n);
    }

    fn fresh(&mut self, part: &'a str, first: usize) -> usize {
        let n = self.parent.len();
        self.parent.push(n);
        self.first.push(first);
        self.node.insert(part, n);
        n
    }
}

impl fmt::Display for PlanText<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut j = Joined::default();
        for (i, step) in self.0.steps.iter().enumerate() {
            if i > 0 {
                f.write_str(" -> ")?;
            }
            if step.kind == StepKind::Undo {
                write!(f, "undo {}", step.attachments.join(","))?;
                // the parts that leave are loose again, and so is a part left alone
                let alone = step.subassembly.len() <= 1;
                for p in &step.parts {
                    if alone || !step.subassembly.contains(p) {
                        j.node.remove(p.as_str());
                    }
                }
                if alone {
                    for p in step.subassembly.iter() {
                        j.node.remove(p);
                    }
                }
                continue;
            }
            let mut roots: Vec<usize> = Vec::new();
            let mut loose: Vec<&str> = Vec::new();
            for p in &step.parts {
                match j.node.get(p.as_str()) {
                    Some(&n) => roots.push(j.root(n)),
                    None => loose.push(p.as_str()),
                }
            }
            roots.sort_by_key(|r| j.first[*r]);
            roots.dedup();
            let made = roots.first().map_or(step.index, |r| j.first[*r]);
            write!(f, "[{made}] ")?;
            if roots.is_empty() {
                f.write_str(&loose.join("+"))?;
            } else if roots.len() == 1 && loose.is_empty() {
                write!(f, "({})", step.attachments.join(","))?;
            } else {
                let joined = roots[1..].iter().map(|r| format!("[{}]", j.first[*r]));
                let added: Vec<String> =
                    joined.chain(loose.iter().map(|p| p.to_string())).collect();
                write!(f, "+{}", added.join("+"))?;
            }
            let root = match roots.first() {
                Some(&r) => r,
                None => match loose.first() {
                    Some(p) => j.fresh(p, made),
                    None => continue,
                },
            };
            for &r in roots.iter().skip(1) {
                j.parent[r] = root;
            }
            for p in loose {
                if !j.node.contains_key(p) {
                    j.add(p, root);
                }
            }
        }
        Ok(())
    }
}

/// A plan's JSON (see [`MissionPlan::json`]). Keys are written in sorted order, as a
/// `serde_json::Value` would print them, so both forms are the same bytes.
pub struct PlanJson<'a> {
    plan: &'a MissionPlan,
    contingency: Option<&'a Value>,
}

/// The items of an iterator as a JSON array, serialized one by one.
struct Seq<F>(F);

impl<F, I> Serialize for Seq<F>
where
    F: Fn() -> I,
    I: Iterator,
    I::Item: Serialize,
{
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq((self.0)())
    }
}

/// A `Display` value as a JSON string, escaped as it is formatted.
struct Collected<T>(T);

impl<T: fmt::Display> Serialize for Collected<T> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(&self.0)
    }
}

impl Serialize for PlanJson<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let p = self.plan;
        let mut m = s.serialize_map(Some(6))?;
        match self.contingency {
            Some(c) => m.serialize_entry("contingency", c)?,
            None => m.serialize_entry(
                "contingency",
                &p.contingency.as_ref().map(Contingency::to_json),
            )?,
        }
        m.serialize_entry("edges", &Seq(|| p.edges.iter().map(edge_json)))?;
        m.serialize_entry("levels", &p.levels)?;
        m.serialize_entry("mission", &p.mission)?;
        m.serialize_entry("steps", &Seq(|| p.steps.iter().map(StepJson)))?;
        m.serialize_entry("text", &Collected(p.text()))?;
        m.end()
    }
}

struct StepJson<'a>(&'a Step);

impl Serialize for StepJson<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let st = self.0;
        let partial = !st.done_attachments.is_empty();
        let mut m = s.serialize_map(Some(6 + usize::from(partial)))?;
        m.serialize_entry("attachments", &st.attachments)?;
        m.serialize_entry("done", &st.done)?;
        if partial {
            m.serialize_entry("done_attachments", &st.done_attachments)?;
        }
        m.serialize_entry("index", &st.index)?;
        m.serialize_entry("kind", st.kind.name())?;
        m.serialize_entry("parts", &st.parts)?;
        m.serialize_entry("subassembly", &Seq(|| st.subassembly.iter()))?;
        m.end()
    }
}

fn edge_json(e: &StepEdge) -> Value {
    json!({
        "from": e.from,
        "to": e.to,
        "reasons": e.reasons.iter().map(EdgeReason::to_json).collect::<Vec<_>>(),
    })
}

impl Step {
    /// `pB+pC+pD` for attach and place steps, `undo a2` for undo steps.
    pub fn text(&self) -> String {
        StepText(self).to_string()
    }

    fn dot_label(&self) -> String {
        let what = match self.kind {
            StepKind::Place => format!("place {}", self.parts.join("+")),
            _ => format!("{} {}", self.kind.name(), self.attachments.join(", ")),
        };
        let done = if self.done { " (done)" } else { "" };
        let parts = match self.kind {
            StepKind::Attach => format!("\\nparts: {}", self.parts.join(", ")),
            _ => String::new(),
        };
        format!("{}: {what}{done}{parts}", self.index)
    }
}

impl EdgeReason {
    /// `a1 blocked-by pA`, `placement`, ...
    pub fn text(&self) -> String {
        match self {
            EdgeReason::BlockedBy { blocked, part, .. } => format!("{blocked} blocked-by {part}"),
            EdgeReason::Placement => "placement".into(),
            EdgeReason::Executed => "executed".into(),
            EdgeReason::Undo => "undo first".into(),
        }
    }

    fn to_json(&self) -> Value {
        match self {
            EdgeReason::BlockedBy { blocked, part, loc } => json!({
                "relation": "blocked-by", "blocked": blocked, "part": part, "at": loc.to_string(),
            }),
            other => json!({ "relation": other.text() }),
        }
    }
}

fn blocking_json(b: &Blocking) -> Value {
    json!({
        "blocked": b.blocked,
        "done": b.done,
        "done_reversible": b.done_reversible,
        "part": b.part,
        "relation": b.relation.name(),
        "at": b.loc.to_string(),
    })
}

fn regrounding_json(r: &Regrounding) -> Value {
    json!({
        "attachment": r.attachment,
        "from": r.from.map(direction_label),
        "to": direction_label(r.to),
    })
}

impl Contingency {
    pub fn to_json(&self) -> Value {
        json!({
            "level": self.level,
            "order": self.order.name(),
            "axis": self.axis.name(),
            "reason": self.reason,
            "done_attachment": self.done_attachment,
            "blocked_attachments": self.blocked_attachments,
            "blocks": self.blocks.iter().map(blocking_json).collect::<Vec<_>>(),
            "undone": self.undone,
            "regrounded": self.regrounded.iter().map(regrounding_json).collect::<Vec<_>>(),
        })
    }
}

impl MissionPlan {
    /// The attachments of the first `k` steps, in plan order: the attachments done
    /// once those steps are.
    pub fn attachments_of_first(&self, k: usize) -> Vec<String> {
        self.steps
            .iter()
            .take(k)
            .flat_map(|s| s.attachments.iter().map(|a| a.to_string()))
            .collect()
    }

    /// The steps joined by ` -> `, e.g. `[0] pC+pD -> [0] +pB -> [0] +pA` (see
    /// [`PlanText`]).
    pub fn to_text(&self) -> String {
        self.text().to_string()
    }

    /// [`MissionPlan::to_text`] written as it is formatted. Each step writes what it
    /// adds, so the text grows linearly with the plan (the JSON's `subassembly` lists
    /// still grow with the square of a one-product plan's size).
    pub fn text(&self) -> PlanText<'_> {
        PlanText(self)
    }

    /// `{"mission", "steps", "levels", "contingency", "edges", "text"}`.
    pub fn to_json(&self) -> Value {
        serde_json::to_value(self.json(None)).unwrap_or(Value::Null)
    }

    /// [`MissionPlan::to_json`] as a serde value serialized as it is written (no
    /// document in memory; see [`MissionPlan::text`]), with `contingency` replaced by
    /// `contingency` when given.
    pub fn json<'a>(&'a self, contingency: Option<&'a Value>) -> PlanJson<'a> {
        PlanJson {
            plan: self,
            contingency,
        }
    }

    /// The precedence graph between steps in DOT: one box per step (labelled with its
    /// index, kind, attachments and subassembly), edges labelled with their reasons
    /// (the blocked-by relations' locations in the `tooltip`).
    pub fn to_dot(&self) -> String {
        self.dot_of(self.edges.iter())
    }

    /// [`MissionPlan::to_dot`] without the links a longer path already implies (the
    /// transitive reduction; graphs of more than [`REDUCE_LIMIT`] steps are kept whole).
    pub fn to_dot_reduced(&self) -> String {
        let keep = self.reduction();
        self.dot_of(self.edges.iter().filter(|e| keep(e.from, e.to)))
    }

    pub(super) fn reduction(&self) -> impl Fn(usize, usize) -> bool + use<> {
        let n = self.steps.len();
        let mut kept: HashSet<(usize, usize)> = HashSet::new();
        let whole = n > REDUCE_LIMIT || self.edges.iter().any(|e| e.from >= e.to || e.to >= n);
        if !whole {
            let mut g: DiGraph<(), ()> = DiGraph::with_capacity(n, self.edges.len());
            let order: Vec<NodeIndex> = (0..n).map(|_| g.add_node(())).collect();
            for e in &self.edges {
                g.add_edge(order[e.from], order[e.to], ());
            }
            let (list, _) = dag_to_toposorted_adjacency_list::<_, u32>(&g, &order);
            let (tred, _) = dag_transitive_reduction_closure(&list);
            kept.extend(
                self.edges
                    .iter()
                    .filter(|e| tred.contains_edge(e.from as u32, e.to as u32))
                    .map(|e| (e.from, e.to)),
            );
        }
        move |u, v| whole || kept.contains(&(u, v))
    }

    fn dot_of<'e>(&self, edges: impl Iterator<Item = &'e StepEdge>) -> String {
        let mut s = format!("digraph \"{}\" {{\n", escape(&self.mission));
        s.push_str("  node [shape=box];\n");
        for step in &self.steps {
            let fill = if step.done {
                ", fillcolor=\"lightgrey\""
            } else {
                ""
            };
            let _ = writeln!(
                s,
                "  s{} [label=\"{}\"{fill}];",
                step.index,
                escape_keep_newlines(&step.dot_label())
            );
        }
        for e in edges {
            let label: Vec<String> = e.reasons.iter().map(EdgeReason::text).collect();
            let at: Vec<String> = e
                .reasons
                .iter()
                .filter_map(|r| match r {
                    EdgeReason::BlockedBy { loc, .. } => Some(loc.to_string()),
                    _ => None,
                })
                .collect();
            let tooltip = if at.is_empty() {
                String::new()
            } else {
                format!(", tooltip=\"{}\"", escape(&at.join(" ")))
            };
            let _ = writeln!(
                s,
                "  s{} -> s{} [label=\"{}\"{tooltip}];",
                e.from,
                e.to,
                escape_keep_newlines(&short_label(&label))
            );
        }
        s.push_str("}\n");
        s
    }

    /// The precedence graph drawn as SVG (see `picture`): a box per step with
    /// what it adds, the links of the transitive reduction labelled beside themselves.
    pub fn to_svg(&self) -> Result<String, PlanError> {
        if self.steps.is_empty() {
            return Ok(EMPTY_SVG.to_string());
        }
        Ok(super::picture::plan_svg(self))
    }
}

const EMPTY_SVG: &str = "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"0\" height=\"0\" viewBox=\"0 0 0 0\"></svg>\n";

/// At most three reasons, then `(+k more)`, one per line (`\n` in DOT).
fn short_label(reasons: &[String]) -> String {
    let mut shown: Vec<String> = reasons.iter().take(3).cloned().collect();
    if reasons.len() > 3 {
        shown.push(format!("(+{} more)", reasons.len() - 3));
    }
    shown.join("\\n")
}

fn escape(s: &str) -> String {
    s.replace('\\', "\\\\").replace('"', "\\\"")
}

/// Escapes quotes and backslashes except the `\n` line breaks we put in.
fn escape_keep_newlines(s: &str) -> String {
    s.split("\\n").map(escape).collect::<Vec<_>>().join("\\n")
}
