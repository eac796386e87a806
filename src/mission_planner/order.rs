//! Least-commitment levels, the total order, and the steps with their subassemblies.

use petgraph::algo::toposort;
use petgraph::graph::{DiGraph, NodeIndex};
use petgraph::unionfind::UnionFind;

use super::build::{Ctx, Edge, Node, StepGraph, Why};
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

fn graph_of(n: usize, edges: &[Edge]) -> DiGraph<(), ()> {
    let mut g = DiGraph::with_capacity(n, edges.len());
    for _ in 0..n {
        g.add_node(());
    }
    for e in edges {
        g.add_edge(NodeIndex::new(e.from), NodeIndex::new(e.to), ());
    }
    g
}

/// Nodes sorted by (level, earliest attachment in file order); a placement shares its
/// attach step's key but always has a lower level.
pub(crate) fn total_order(nodes: &[Node], level: &[usize]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..nodes.len()).collect();
    order.sort_unstable_by_key(|&i| (level[i], nodes[i].key, nodes[i].kind != StepKind::Place));
    order
}

/// A step before its subassembly is computed.
#[derive(Debug, Clone)]
pub(crate) struct Spec {
    pub kind: StepKind,
    pub atts: Vec<usize>,
    /// Placements: the parts placed.
    pub parts: Vec<u32>,
    pub done: bool,
    pub done_atts: Vec<usize>,
}

impl Spec {
    pub fn of(node: &Node) -> Spec {
        Spec {
            kind: node.kind,
            atts: node.atts.clone(),
            parts: node.parts.clone(),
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
pub(crate) fn lay_out(graph: &StepGraph) -> Laid {
    let g = graph_of(graph.nodes.len(), &graph.edges);
    let level = levels_along(&g, &toposort(&g, None).unwrap_or_default());
    let order = total_order(&graph.nodes, &level);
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
    let mut edges: Vec<Edge> = graph
        .edges
        .iter()
        .map(|e| Edge {
            from: step_of[e.from],
            to: step_of[e.to],
            why: e.why,
        })
        .collect();
    edges.sort_unstable_by_key(|e| (e.from, e.to));
    Laid {
        specs: order.iter().map(|&n| Spec::of(&graph.nodes[n])).collect(),
        levels,
        edges,
        precs: graph.precs.clone(),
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
                attachments: s.atts,
                parts: s.parts.into_iter().map(|p| p as usize).collect(),
            })
            .collect(),
        levels: laid.levels,
        edges: laid.edges.iter().map(|e| (e.from, e.to)).collect(),
    }
}

/// The nominal plan of a step graph.
pub(crate) fn finish(ctx: &Ctx, graph: &StepGraph) -> MissionPlan {
    to_plan(ctx, lay_out(graph), None)
}

/// Computes parts and subassemblies along the order and builds the plan.
pub(crate) fn to_plan(ctx: &Ctx, laid: Laid, contingency: Option<Contingency>) -> MissionPlan {
    let mut asm = Assembly::new(ctx);
    let steps = laid
        .specs
        .iter()
        .enumerate()
        .map(|(i, s)| asm.step(i, s))
        .collect();
    let edges = laid
        .edges
        .iter()
        .map(|e| StepEdge {
            from: e.from,
            to: e.to,
            reasons: reasons(ctx, e.why, &laid.precs),
        })
        .collect();
    MissionPlan {
        mission: ctx.p.mission.clone(),
        steps,
        levels: laid.levels,
        edges,
        contingency,
    }
}

fn reasons(ctx: &Ctx, why: Why, precs: &[usize]) -> Vec<EdgeReason> {
    let blocked_by = |i: &usize| {
        let e = &ctx.p.must_precede[*i];
        EdgeReason::BlockedBy {
            blocked: ctx.p.attachments[e.blocked].id.clone(),
            part: e.part.clone(),
            loc: e.loc.clone(),
        }
    };
    match why {
        Why::Precs(s, e) => precs[s as usize..e as usize]
            .iter()
            .map(blocked_by)
            .collect(),
        Why::Placement => vec![EdgeReason::Placement],
        Why::Executed => vec![EdgeReason::Executed],
        Why::Undo => vec![EdgeReason::Undo],
    }
}

/// The parts joined so far: a union-find whose roots keep their member lists (merged
/// small into large), rebuilt from scratch when an attachment is undone.
struct Assembly<'c> {
    ctx: &'c Ctx<'c>,
    /// Rank of each part in the order of part ids.
    rank: Vec<u32>,
    uf: UnionFind<u32>,
    /// The part names, shared by every step's [`Subassembly`].
    names: std::sync::Arc<[String]>,
    members: Vec<Vec<u32>>,
    made: Vec<bool>,
    placed: Vec<Vec<u32>>,
}

impl<'c> Assembly<'c> {
    fn new(ctx: &'c Ctx<'c>) -> Self {
        let n = ctx.p.parts.len();
        Assembly {
            ctx,
            rank: super::build::ranks(&ctx.p.parts),
            uf: UnionFind::new(n),
            names: ctx.p.parts.clone().into(),
            members: (0..n as u32).map(|p| vec![p]).collect(),
            made: vec![false; ctx.att_count()],
            placed: Vec::new(),
        }
    }

    fn step(&mut self, index: usize, s: &Spec) -> Step {
        let mut parts: Vec<u32> = match s.kind {
            StepKind::Place => s.parts.clone(),
            _ => s
                .atts
                .iter()
                .flat_map(|&a| self.ctx.att_parts[a].iter().copied())
                .collect(),
        };
        self.sort_parts(&mut parts);
        let around = match s.kind {
            StepKind::Attach => {
                s.atts.iter().for_each(|&a| self.attach(a));
                parts.clone()
            }
            StepKind::Place => {
                self.place(&parts);
                parts.clone()
            }
            StepKind::Undo => self.undo(&s.atts),
        };
        let names = |v: &[usize]| -> Vec<String> {
            v.iter()
                .map(|&a| self.ctx.p.attachments[a].id.clone())
                .collect()
        };
        Step {
            index,
            kind: s.kind,
            attachments: names(&s.atts),
            parts: self.names(&parts),
            subassembly: self.component(&around),
            done: s.done,
            done_attachments: names(&s.done_atts),
        }
    }

    fn sort_parts(&self, parts: &mut Vec<u32>) {
        parts.sort_unstable_by_key(|&p| self.rank[p as usize]);
        parts.dedup();
    }

    fn names(&self, parts: &[u32]) -> Vec<String> {
        parts
            .iter()
            .map(|&p| self.ctx.p.parts[p as usize].clone())
            .collect()
    }

    fn union(&mut self, a: u32, b: u32) {
        let (ra, rb) = (self.uf.find_mut(a), self.uf.find_mut(b));
        if ra == rb {
            return;
        }
        self.uf.union(ra, rb);
        let root = self.uf.find_mut(ra);
        let mut big = std::mem::take(&mut self.members[ra as usize]);
        let mut small = std::mem::take(&mut self.members[rb as usize]);
        if big.len() < small.len() {
            std::mem::swap(&mut big, &mut small);
        }
        // members stay sorted by part rank: two sorted runs, which the stable sort merges
        // in linear time, so a step's subassembly is a copy, not a sort
        big.append(&mut small);
        let rank = &self.rank;
        big.sort_by_key(|&p| rank[p as usize]);
        self.members[root as usize] = big;
    }

    fn join(&mut self, parts: &[u32]) {
        for &p in parts.iter().skip(1) {
            self.union(parts[0], p);
        }
    }

    fn attach(&mut self, a: usize) {
        self.made[a] = true;
        let ctx = self.ctx;
        self.join(&ctx.att_parts[a]);
    }

    fn place(&mut self, parts: &[u32]) {
        self.placed.push(parts.to_vec());
        self.join(parts);
    }

    /// Undoes `atts`; returns the parts whose subassembly the step reports (the undone
    /// attachments' parts other than their moving parts).
    fn undo(&mut self, atts: &[usize]) -> Vec<u32> {
        let ctx = self.ctx;
        for &a in atts {
            self.made[a] = false;
        }
        let n = ctx.p.parts.len();
        self.uf = UnionFind::new(n);
        self.members = (0..n as u32).map(|p| vec![p]).collect();
        for a in 0..ctx.att_count() {
            if self.made[a] {
                self.join(&ctx.att_parts[a]);
            }
        }
        for placed in std::mem::take(&mut self.placed) {
            self.join(&placed);
            self.placed.push(placed);
        }
        let mut rest: Vec<u32> = atts
            .iter()
            .flat_map(|&a| ctx.att_parts[a][1..].iter().copied())
            .collect();
        self.sort_parts(&mut rest);
        rest
    }

    /// The sorted part names of the subassemblies containing `parts`.
    fn component(&mut self, parts: &[u32]) -> super::Subassembly {
        let mut roots: Vec<u32> = parts.iter().map(|&p| self.uf.find_mut(p)).collect();
        roots.sort_unstable();
        roots.dedup();
        let all: Vec<u32> = if let [r] = roots[..] {
            self.members[r as usize].clone()
        } else {
            let mut all: Vec<u32> = roots
                .iter()
                .flat_map(|&r| self.members[r as usize].iter().copied())
                .collect();
            self.sort_parts(&mut all);
            all
        };
        super::Subassembly::new(self.names.clone(), all)
    }
}
