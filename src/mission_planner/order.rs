//! Least-commitment levels, the total order, and the steps with their subassemblies.

use petgraph::graph::{DiGraph, NodeIndex};
use smallvec::smallvec;
use smol_str::SmolStr;

use super::build::{Atts, Ctx, Edge, Node, StepGraph, Why};
use super::subassembly::{Components, Subassembly};
use super::{Contingency, EdgeReason, MissionPlan, Step, StepEdge, StepKind};

/// The level (longest path from a source) of each node of a DAG, given a topological
/// order of it.
pub(crate) fn levels_along<E>(g: &DiGraph<(), E>, topo: &[NodeIndex]) -> Vec<usize> {
    let mut level = vec![0usize; g.node_count()];
    for &n in topo {
        let next = level[n.index()] + 1;
        for t in g.neighbors(n) {
            level[t.index()] = level[t.index()].max(next);
        }
    }
    level
}

/// Kahn's algorithm over the `n` nodes joined by `edges` (source, target): the nodes
/// in a topological order, first the sources in index order, then each node as its
/// last predecessor is taken (first in, first out), a node's targets taken in the
/// order of `edges`. `visit(u, v)` is called for each edge when its source is taken.
/// Fewer than `n` nodes if the edges have a cycle. The adjacency is a compressed row
/// list: at 100,000 steps petgraph's linked edge lists no longer fit in the cache.
pub(crate) fn kahn<I>(n: usize, edges: I, mut visit: impl FnMut(usize, usize)) -> Vec<u32>
where
    I: IntoIterator<Item = (usize, usize)>,
    I::IntoIter: Clone,
{
    let edges = edges.into_iter();
    let mut start = vec![0u32; n + 1];
    let mut indegree = vec![0u32; n];
    for (u, v) in edges.clone() {
        start[u + 1] += 1;
        indegree[v] += 1;
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    let mut targets = vec![0u32; start[n] as usize];
    let mut at = start.clone();
    for (u, v) in edges {
        targets[at[u] as usize] = v as u32;
        at[u] += 1;
    }
    drop(at);
    let mut order: Vec<u32> = (0..n as u32)
        .filter(|&v| indegree[v as usize] == 0)
        .collect();
    order.reserve(n - order.len());
    let mut head = 0;
    while let Some(&u) = order.get(head) {
        head += 1;
        let u = u as usize;
        for &t in &targets[start[u] as usize..start[u + 1] as usize] {
            let t = t as usize;
            visit(u, t);
            indegree[t] -= 1;
            if indegree[t] == 0 {
                order.push(t as u32);
            }
        }
    }
    order
}

/// The level of each of the `n` nodes of a DAG given by its edges; all 0 if the edges
/// have a cycle.
fn levels_of(n: usize, edges: &[Edge]) -> Vec<usize> {
    let mut level = vec![0usize; n];
    let order = kahn(n, edges.iter().map(|e| (e.from, e.to)), |u, t| {
        level[t] = level[t].max(level[u] + 1);
    });
    if order.len() < n {
        level.iter_mut().for_each(|l| *l = 0);
    }
    level
}

/// `edges` (between `n` nodes) sorted by source (a counting sort), then by target.
fn sorted_by_ends(edges: Vec<Edge>, n: usize) -> Vec<Edge> {
    let mut start = vec![0usize; n + 1];
    for e in &edges {
        start[e.from + 1] += 1;
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    let mut out = edges.clone();
    let mut at = start.clone();
    for e in edges {
        out[at[e.from]] = e;
        at[e.from] += 1;
    }
    for w in start.windows(2) {
        out[w[0]..w[1]].sort_unstable_by_key(|e| e.to);
    }
    out
}

/// Nodes sorted by (level, earliest attachment in file order); a placement shares its
/// attach step's key but always has a lower level.
pub(crate) fn total_order(nodes: &[Node], level: &[usize]) -> Vec<usize> {
    // the keys packed side by side, so that the sort compares in place instead of
    // fetching two nodes per comparison (at 100,000 steps, two cache misses)
    let mut keyed: Vec<(usize, usize, bool, u32)> = nodes
        .iter()
        .zip(level)
        .enumerate()
        .map(|(i, (n, &l))| (l, n.key, n.kind != StepKind::Place, i as u32))
        .collect();
    keyed.sort_unstable();
    keyed.into_iter().map(|k| k.3 as usize).collect()
}

/// A step before its subassembly is computed.
#[derive(Debug, Clone)]
pub(crate) struct Spec {
    pub kind: StepKind,
    pub atts: Atts,
    /// Placements: the parts placed.
    pub parts: Vec<u32>,
    pub done: bool,
    pub done_atts: Vec<usize>,
}

impl Spec {
    /// The step of `node` (whose lists it takes).
    pub fn of(node: &mut Node) -> Spec {
        Spec {
            kind: node.kind,
            atts: std::mem::take(&mut node.atts),
            parts: std::mem::take(&mut node.parts),
            done: false,
            done_atts: Vec::new(),
        }
    }
}

/// Steps in total order, with levels and edges in step indices.
#[derive(Debug, Clone)]
pub(crate) struct Laid {
    pub specs: Vec<Spec>,
    pub levels: Vec<Vec<usize>>,
    pub edges: Vec<Edge>,
    /// The must-precede links behind the edges (see [`Why::Precs`]).
    pub precs: Vec<usize>,
}

/// Orders a step graph.
pub(crate) fn lay_out(graph: StepGraph) -> Laid {
    let StepGraph {
        mut nodes,
        mut edges,
        precs,
        ..
    } = graph;
    let level = levels_of(nodes.len(), &edges);
    let order = total_order(&nodes, &level);
    let mut step_of = vec![0; order.len()];
    for (i, &n) in order.iter().enumerate() {
        step_of[n] = i;
    }
    let mut levels: Vec<Vec<usize>> = Vec::new();
    for (i, &n) in order.iter().enumerate() {
        if levels.len() <= level[n] {
            levels.resize(level[n] + 1, Vec::new());
        }
        levels[level[n]].push(i);
    }
    for e in edges.iter_mut() {
        (e.from, e.to) = (step_of[e.from], step_of[e.to]);
    }
    let edges = sorted_by_ends(edges, order.len());
    Laid {
        specs: order.iter().map(|&n| Spec::of(&mut nodes[n])).collect(),
        levels,
        edges,
        precs,
    }
}

/// The index-only view of a laid-out graph.
pub(crate) fn ordering(laid: Laid) -> super::Ordering {
    super::Ordering {
        steps: laid
            .specs
            .into_iter()
            .map(|s| super::OrderedStep {
                kind: s.kind,
                attachments: s.atts.into_vec(),
                parts: s.parts.into_iter().map(|p| p as usize).collect(),
            })
            .collect(),
        levels: laid.levels,
        edges: laid.edges.iter().map(|e| (e.from, e.to)).collect(),
    }
}

/// The nominal plan of a step graph.
pub(crate) fn finish(ctx: &Ctx, graph: StepGraph) -> MissionPlan {
    to_plan(ctx, lay_out(graph), None)
}

/// Computes parts and subassemblies along the order and builds the plan.
pub(crate) fn to_plan(ctx: &Ctx, laid: Laid, contingency: Option<Contingency>) -> MissionPlan {
    // copied out once in file order: read from the problem's `String`s in plan order,
    // at 100,000 parts each name cost two cache misses
    let att_names: Vec<SmolStr> = ctx
        .p
        .attachments
        .iter()
        .map(|a| SmolStr::new(&a.id))
        .collect();
    let mut asm = Assembly::new(ctx, &att_names);
    let mut steps = Vec::with_capacity(laid.specs.len());
    let mut rest = &laid.specs[..];
    while let Some(s) = rest.first() {
        let run = match s.kind {
            StepKind::Undo => rest.iter().take_while(|s| s.kind == StepKind::Undo).count(),
            _ => 1,
        };
        let (now, later) = rest.split_at(run);
        asm.steps(steps.len(), now, &mut steps);
        rest = later;
    }
    let mut edges: Vec<StepEdge> = laid
        .edges
        .iter()
        .map(|e| StepEdge {
            from: e.from,
            to: e.to,
            reasons: match e.why {
                // filled in by `blocked_reasons`
                Why::Precs(s, t) => smallvec![EdgeReason::Placement; (t - s) as usize],
                Why::Placement => smallvec![EdgeReason::Placement],
                Why::Executed => smallvec![EdgeReason::Executed],
                Why::Undo => smallvec![EdgeReason::Undo],
            },
        })
        .collect();
    blocked_reasons(ctx, &att_names, &laid.edges, &laid.precs, &mut edges);
    MissionPlan {
        mission: ctx.p.mission.clone(),
        steps,
        levels: laid.levels,
        edges,
        contingency,
    }
}

/// Writes the blocked-by reasons of the edges `edges` (made from `laid`, reasons
/// sized but not yet written).
///
/// Read in edge order, the must-precede links jump around the problem: at 100,000
/// parts each reason was a cache miss on its link and another on the link's part name,
/// a third of the planner's time. So the places to write are sorted by link (a
/// counting sort), the links are read in file order, and each reason is written to its
/// places.
fn blocked_reasons(
    ctx: &Ctx,
    att_names: &[SmolStr],
    laid: &[Edge],
    precs: &[usize],
    edges: &mut [StepEdge],
) {
    let links = ctx.p.must_precede.len();
    let behind = |e: &Edge| match e.why {
        Why::Precs(s, t) => &precs[s as usize..t as usize],
        _ => &[],
    };
    let mut first = vec![0u32; links + 1];
    for &i in laid.iter().flat_map(behind) {
        first[i + 1] += 1;
    }
    for i in 0..links {
        first[i + 1] += first[i];
    }
    // (edge, offset in its reasons) of each link's reasons, by link
    let mut at = first.clone();
    let mut places = vec![(0u32, 0u32); first[links] as usize];
    for (k, e) in laid.iter().enumerate() {
        for (off, &i) in behind(e).iter().enumerate() {
            places[at[i] as usize] = (k as u32, off as u32);
            at[i] += 1;
        }
    }
    drop(at);
    for (i, e) in ctx.p.must_precede.iter().enumerate() {
        let here = &places[first[i] as usize..first[i + 1] as usize];
        if let Some((&(k, off), rest)) = here.split_last() {
            let reason = EdgeReason::BlockedBy {
                blocked: att_names[e.blocked].clone(),
                part: SmolStr::new(&e.part),
                loc: e.loc.clone(),
            };
            for &(k, off) in rest {
                edges[k as usize].reasons[off as usize] = reason.clone();
            }
            edges[k as usize].reasons[off as usize] = reason;
        }
    }
}

/// The parts joined so far along the order (see [`Components`]), the attachments made
/// and the placements done.
struct Assembly<'c> {
    ctx: &'c Ctx<'c>,
    att_names: &'c [SmolStr],
    comps: Components,
    made: Vec<bool>,
    placed: Vec<Vec<u32>>,
    /// Reused for the parts of each step.
    buf: Vec<u32>,
}

impl<'c> Assembly<'c> {
    fn new(ctx: &'c Ctx<'c>, att_names: &'c [SmolStr]) -> Self {
        Assembly {
            ctx,
            att_names,
            comps: Components::new(&ctx.p.parts),
            made: vec![false; ctx.att_count()],
            placed: Vec::new(),
            buf: Vec::new(),
        }
    }

    /// Makes the steps `specs`, numbered from `first`, onto `out`: one attach or place
    /// step, or a run of undo steps.
    fn steps(&mut self, first: usize, specs: &[Spec], out: &mut Vec<Step>) {
        match specs {
            [s] if s.kind != StepKind::Undo => {
                let mut parts = std::mem::take(&mut self.buf);
                self.parts_into(s, &mut parts);
                if s.kind == StepKind::Attach {
                    s.atts.iter().for_each(|&a| self.attach(a));
                } else {
                    self.place(&parts);
                }
                let subassembly = self.comps.subassembly(&parts);
                out.push(self.step(first, s, &parts, subassembly));
                self.buf = parts;
            }
            _ => self.undo(first, specs, out),
        }
    }

    /// The parts a step touches, sorted.
    fn parts_of(&self, s: &Spec) -> Vec<u32> {
        let mut parts = Vec::new();
        self.parts_into(s, &mut parts);
        parts
    }

    /// [`Assembly::parts_of`] into `parts` (cleared first).
    fn parts_into(&self, s: &Spec, parts: &mut Vec<u32>) {
        parts.clear();
        match s.kind {
            StepKind::Place => parts.extend_from_slice(&s.parts),
            _ => {
                let of = s.atts.iter().flat_map(|&a| self.ctx.att_parts(a));
                parts.extend(of.copied());
            }
        }
        self.sort_parts(parts);
    }

    fn step(&self, index: usize, s: &Spec, parts: &[u32], subassembly: Subassembly) -> Step {
        let names = |v: &[usize]| -> Vec<SmolStr> {
            v.iter().map(|&a| self.att_names[a].clone()).collect()
        };
        Step {
            index,
            kind: s.kind,
            attachments: names(&s.atts),
            parts: parts
                .iter()
                .map(|&p| self.ctx.part_names[p as usize].clone())
                .collect(),
            subassembly,
            done: s.done,
            done_attachments: names(&s.done_atts),
        }
    }

    fn sort_parts(&self, parts: &mut Vec<u32>) {
        parts.sort_unstable_by_key(|&p| self.comps.rank(p));
        parts.dedup();
    }

    fn attach(&mut self, a: usize) {
        self.made[a] = true;
        self.comps.join(self.ctx.att_parts(a));
    }

    fn place(&mut self, parts: &[u32]) {
        self.placed.push(parts.to_vec());
        self.comps.join(parts);
    }

    /// A run of undo steps. Each reports the subassembly the undone attachments' parts
    /// other than their moving parts stay in, once undone. A union-find cannot split,
    /// so the components after the whole run are rebuilt once, and the earlier steps'
    /// states are found backwards from there, joining back what each step undid.
    fn undo(&mut self, first: usize, specs: &[Spec], out: &mut Vec<Step>) {
        let ctx = self.ctx;
        // the made attachments each step undoes
        let undone: Vec<Vec<usize>> = specs
            .iter()
            .map(|s| {
                s.atts
                    .iter()
                    .copied()
                    .filter(|&a| std::mem::replace(&mut self.made[a], false))
                    .collect()
            })
            .collect();
        self.comps.reset();
        for a in (0..ctx.att_count()).filter(|&a| self.made[a]) {
            self.comps.join(ctx.att_parts(a));
        }
        for placed in &self.placed {
            self.comps.join(placed);
        }
        let after = self.comps.clone();
        let mut steps: Vec<Step> = Vec::with_capacity(specs.len());
        for (i, s) in specs.iter().enumerate().rev() {
            let mut rest: Vec<u32> = s
                .atts
                .iter()
                .flat_map(|&a| ctx.att_parts(a)[1..].iter().copied())
                .collect();
            self.sort_parts(&mut rest);
            let subassembly = self.comps.subassembly(&rest);
            steps.push(self.step(first + i, s, &self.parts_of(s), subassembly));
            for &a in &undone[i] {
                self.comps.join(ctx.att_parts(a));
            }
        }
        self.comps = after;
        out.extend(steps.into_iter().rev());
    }
}

#[cfg(test)]
mod tests {
    use super::kahn;

    /// Sources first in index order, then first in, first out, each node's targets in
    /// the order of the edges; every edge visited once, after its source is placed.
    #[test]
    fn kahn_orders_first_in_first_out_and_finds_cycles() {
        let edges = [(3, 1), (0, 2), (3, 0), (2, 1), (0, 4)];
        let mut seen = Vec::new();
        let order = kahn(5, edges, |u, v| seen.push((u, v)));
        assert_eq!(order, vec![3, 0, 2, 4, 1]);
        let mut sorted = seen.clone();
        sorted.sort_unstable();
        let mut want = edges.to_vec();
        want.sort_unstable();
        assert_eq!(sorted, want);
        assert_eq!(&seen[..2], &[(3, 1), (3, 0)], "3's targets in edge order");
        // 1 -> 2 -> 1 never frees either node
        let order = kahn(4, [(0, 1), (1, 2), (2, 1), (2, 3)], |_, _| {});
        assert_eq!(order, vec![0]);
        assert!(kahn(0, [], |_, _| {}).is_empty());
    }
}
