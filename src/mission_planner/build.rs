//! Building the step graph: the must-precede graph over attachments (cycle check),
//! stability complexes (cycle check), same-motion complexes (dissolved where ordered),
//! and placements.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use petgraph::algo::{tarjan_scc, toposort};
use petgraph::graph::{DiGraph, EdgeIndex, NodeIndex};
use petgraph::unionfind::UnionFind;
use petgraph::visit::EdgeRef;
use smol_str::SmolStr;

use super::error::{CycleLink, CycleReason, PlanError};
use super::{PlanProblem, StepKind};
use crate::diag::Location;

/// FNV-1a: part ids are short and trusted, so a cheap hash will do.
#[derive(Default)]
struct Fnv(u64);

impl Hasher for Fnv {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        let mut h = if self.0 == 0 {
            0xcbf2_9ce4_8422_2325
        } else {
            self.0
        };
        for &b in bytes {
            h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
        self.0 = h;
    }
}

/// Part ids to indices. The keys are inline copies of the ids (`SmolStr`): at 100,000
/// parts a key that pointed at the problem's `String` cost a cache miss per lookup.
type PartIndex = HashMap<SmolStr, u32, BuildHasherDefault<Fnv>>;

/// The problem with its parts indexed.
pub(crate) struct Ctx<'a> {
    pub p: &'a PlanProblem,
    /// Part indices of every attachment, one after the other (see [`Ctx::att_parts`]).
    parts: Vec<u32>,
    /// Attachment `a`'s parts are `parts[start[a]..start[a + 1]]`.
    start: Vec<u32>,
    /// The part ids, by part index.
    pub part_names: Vec<SmolStr>,
}

impl<'a> Ctx<'a> {
    /// Indexes the problem and checks that every index and part name resolves.
    pub fn new(p: &'a PlanProblem) -> Result<Self, PlanError> {
        let part_names: Vec<SmolStr> = p.parts.iter().map(SmolStr::new).collect();
        let mut index = PartIndex::with_capacity_and_hasher(p.parts.len(), Default::default());
        for (i, part) in part_names.iter().enumerate() {
            if index.insert(part.clone(), i as u32).is_some() {
                return Err(invalid(format!("part `{part}` is listed twice"), None));
            }
        }
        let mut parts = Vec::with_capacity(p.attachments.len() * 3);
        let mut start = Vec::with_capacity(p.attachments.len() + 1);
        start.push(0);
        for a in &p.attachments {
            resolve_parts(a, &index, &mut parts)?;
            start.push(parts.len() as u32);
        }
        check_indices(p)?;
        Ok(Ctx {
            p,
            parts,
            start,
            part_names,
        })
    }

    pub fn att_count(&self) -> usize {
        self.p.attachments.len()
    }

    /// Part indices of attachment `a` (first = moving part).
    pub fn att_parts(&self, a: usize) -> &[u32] {
        &self.parts[self.start[a] as usize..self.start[a + 1] as usize]
    }
}

fn invalid(message: String, loc: Option<Location>) -> PlanError {
    PlanError::InvalidProblem { message, loc }
}

/// Appends the part indices of `a` to `out`.
fn resolve_parts(
    a: &super::Attachment,
    index: &PartIndex,
    out: &mut Vec<u32>,
) -> Result<(), PlanError> {
    if a.parts.is_empty() {
        return Err(invalid(
            format!("attachment `{}` joins no part", a.id),
            Some(a.loc.clone()),
        ));
    }
    for name in &a.parts {
        let i = index.get(name.as_str()).copied().ok_or_else(|| {
            invalid(
                format!("attachment `{}` names unknown part `{name}`", a.id),
                Some(a.loc.clone()),
            )
        })?;
        out.push(i);
    }
    Ok(())
}

fn check_indices(p: &PlanProblem) -> Result<(), PlanError> {
    let n = p.attachments.len();
    for e in &p.must_precede {
        if e.before >= n || e.after >= n || e.blocked >= n {
            return Err(invalid(
                format!(
                    "must-precede link {} -> {} (blocked {}) names an attachment index out of range (there are {n})",
                    e.before, e.after, e.blocked
                ),
                Some(e.loc.clone()),
            ));
        }
    }
    for g in p.stability_groups.iter().chain(&p.same_motion) {
        if let Some(m) = g.members.iter().find(|&&m| m >= n) {
            return Err(invalid(
                format!("group member index {m} is out of range (there are {n} attachments)"),
                Some(g.loc.clone()),
            ));
        }
    }
    Ok(())
}

/// What to plan: the attachments still to make, those re-grounded (their blocked-by
/// links dropped) and those already made.
pub(crate) struct Scope {
    pub active: Vec<bool>,
    pub regrounded: Vec<bool>,
    /// Already made, in the order done (they join parts before the plan starts).
    pub made: Vec<usize>,
}

impl Scope {
    pub fn nominal(p: &PlanProblem) -> Self {
        let n = p.attachments.len();
        Scope {
            active: vec![true; n],
            regrounded: vec![false; n],
            made: Vec::new(),
        }
    }
}

/// Why one node precedes another.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Why {
    /// Must-precede links: the range `start..end` of the graph's `precs` (indices into
    /// `must_precede`).
    Precs(u32, u32),
    Placement,
    Executed,
    Undo,
}

/// A link of the step graph.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Edge {
    pub from: usize,
    pub to: usize,
    pub why: Why,
}

/// A step's attachment indices: almost always one or two, held inline (a heap list
/// per step was a fifth of the plan's allocations).
pub(crate) type Atts = smallvec::SmallVec<[usize; 2]>;

/// A step before ordering.
#[derive(Debug, Clone)]
pub(crate) struct Node {
    pub kind: StepKind,
    /// Attachment indices in file order.
    pub atts: Atts,
    /// For placements: the passive parts.
    pub parts: Vec<u32>,
    /// Tie-break key: the earliest attachment (of the prepared step for a placement).
    pub key: usize,
}

/// A surviving same-motion complex: the group and its members in motion order.
#[derive(Debug, Clone)]
pub(crate) struct Motion {
    pub group: usize,
    pub members: Vec<usize>,
}

/// The precedence graph between steps (a DAG).
pub(crate) struct StepGraph {
    pub nodes: Vec<Node>,
    pub edges: Vec<Edge>,
    /// The must-precede links behind the edges (see [`Why::Precs`]).
    pub precs: Vec<usize>,
    pub motions: Vec<Motion>,
}

/// Builds the step graph of `scope`, or the first precedence cycle found.
pub(crate) fn build(ctx: &Ctx, scope: &Scope) -> Result<StepGraph, PlanError> {
    let act: Vec<usize> = (0..ctx.att_count()).filter(|&a| scope.active[a]).collect();
    let mut local = vec![u32::MAX; ctx.att_count()];
    for (i, &a) in act.iter().enumerate() {
        local[a] = i as u32;
    }
    let precs: Vec<usize> = (0..ctx.p.must_precede.len())
        .filter(|&i| {
            let e = &ctx.p.must_precede[i];
            scope.active[e.before] && scope.active[e.after] && !scope.regrounded[e.blocked]
        })
        .collect();
    let stab = stability_complexes(ctx, &act, &local);
    check_inner_cycle(ctx, &act, &local, &precs, &stab)?;
    let cond = condense(ctx, &local, &precs, &stab, stab.count);
    let topo = cond
        .topo_or_cycle()
        .map_err(|cycle| stability_cycle(ctx, &cond, &cycle, &local, &stab))?;
    let motion = same_motion(ctx, scope, &local, &stab, &cond, topo);
    let merged = motion.graph.as_ref().unwrap_or(&cond);
    let nodes = complex_nodes(&act, &stab.of, &motion.merged_of, motion.merged_count);
    Ok(with_placements(
        ctx,
        scope,
        nodes,
        merged,
        &motion.topo,
        motion.motions,
    ))
}

// ---------------------------------------------------------------------------------
// Cycles

/// Cycles inside one stability complex (the condensed graph cannot see them; every
/// other cycle shows in it).
fn check_inner_cycle(
    ctx: &Ctx,
    act: &[usize],
    local: &[u32],
    precs: &[usize],
    stab: &Complexes,
) -> Result<(), PlanError> {
    let complex = |a: usize| stab.of[local[a] as usize];
    let inner: Vec<usize> = precs
        .iter()
        .copied()
        .filter(|&i| {
            let e = &ctx.p.must_precede[i];
            complex(e.before) == complex(e.after)
        })
        .collect();
    if inner.is_empty() {
        return Ok(());
    }
    let mut g: DiGraph<(), usize> = DiGraph::with_capacity(act.len(), inner.len());
    for _ in act {
        g.add_node(());
    }
    for &i in &inner {
        let e = &ctx.p.must_precede[i];
        g.add_edge(
            NodeIndex::new(local[e.before] as usize),
            NodeIndex::new(local[e.after] as usize),
            i,
        );
    }
    match topo_or_cycle(&g) {
        Ok(_) => Ok(()),
        Err(cycle) => {
            let links = cycle.iter().map(|&e| blocked_link(ctx, g[e])).collect();
            Err(PlanError::Cycle { links })
        }
    }
}

fn blocked_link(ctx: &Ctx, prec: usize) -> CycleLink {
    let e = &ctx.p.must_precede[prec];
    let id = |a: usize| ctx.p.attachments[a].id.clone();
    CycleLink {
        from: id(e.before),
        to: id(e.after),
        reason: CycleReason::BlockedBy {
            blocked: id(e.blocked),
            part: e.part.clone(),
            loc: e.loc.clone(),
        },
    }
}

/// A topological order of `g`, or else a cycle (its edges in order). Deterministic:
/// the shortest cycle through the lowest node of the lowest cyclic component.
pub(crate) fn topo_or_cycle<N, E>(g: &DiGraph<N, E>) -> Result<Vec<NodeIndex>, Vec<EdgeIndex>> {
    match toposort(g, None) {
        Ok(order) => Ok(order),
        Err(_) => Err(find_cycle(g).unwrap_or_default()),
    }
}

fn find_cycle<N, E>(g: &DiGraph<N, E>) -> Option<Vec<EdgeIndex>> {
    let start_of = |scc: &Vec<NodeIndex>| scc.iter().copied().min();
    let cyclic = tarjan_scc(g)
        .into_iter()
        .filter(|scc| scc.len() > 1 || g.contains_edge(scc[0], scc[0]))
        .min_by_key(|scc| start_of(scc))?;
    let mut in_scc = vec![false; g.node_count()];
    for n in &cyclic {
        in_scc[n.index()] = true;
    }
    shortest_cycle_through(g, start_of(&cyclic)?, &in_scc)
}

fn shortest_cycle_through<N, E>(
    g: &DiGraph<N, E>,
    start: NodeIndex,
    allowed: &[bool],
) -> Option<Vec<EdgeIndex>> {
    let mut parent: Vec<Option<EdgeIndex>> = vec![None; g.node_count()];
    let mut queue = std::collections::VecDeque::from([start]);
    let mut seen = vec![false; g.node_count()];
    seen[start.index()] = true;
    while let Some(n) = queue.pop_front() {
        let mut out: Vec<_> = g.edges(n).collect();
        out.sort_by_key(|e| (e.target(), e.id()));
        for e in out {
            let t = e.target();
            if t == start {
                return Some(unwind(g, &parent, e.id(), start));
            }
            if allowed[t.index()] && !seen[t.index()] {
                seen[t.index()] = true;
                parent[t.index()] = Some(e.id());
                queue.push_back(t);
            }
        }
    }
    None
}

fn unwind<N, E>(
    g: &DiGraph<N, E>,
    parent: &[Option<EdgeIndex>],
    last: EdgeIndex,
    start: NodeIndex,
) -> Vec<EdgeIndex> {
    let mut path = vec![last];
    let mut at = g.edge_endpoints(last).map(|(s, _)| s);
    while let Some(n) = at.filter(|&n| n != start) {
        let Some(e) = parent[n.index()] else { break };
        path.push(e);
        at = g.edge_endpoints(e).map(|(s, _)| s);
    }
    path.reverse();
    path
}

fn stability_cycle(
    ctx: &Ctx,
    cond: &Condensed,
    cycle: &[EdgeIndex],
    local: &[u32],
    stab: &Complexes,
) -> PlanError {
    let reps: Vec<usize> = cycle
        .iter()
        .map(|&e| cond.precs[cond.start[cond.graph[e] as usize] as usize])
        .collect();
    let mut links = Vec::new();
    for (i, &r) in reps.iter().enumerate() {
        links.push(blocked_link(ctx, r));
        let entered = ctx.p.must_precede[r].after;
        let leaves = ctx.p.must_precede[reps[(i + 1) % reps.len()]].before;
        if entered != leaves {
            debug_assert_eq!(
                stab.of[local[entered] as usize],
                stab.of[local[leaves] as usize]
            );
            links.push(same_step_link(ctx, entered, leaves));
        }
    }
    PlanError::Cycle { links }
}

fn same_step_link(ctx: &Ctx, from: usize, to: usize) -> CycleLink {
    let groups = &ctx.p.stability_groups;
    let both = groups
        .iter()
        .find(|g| g.members.contains(&from) && g.members.contains(&to));
    let any = || groups.iter().find(|g| g.members.contains(&from));
    let loc = both
        .or_else(any)
        .map(|g| g.loc.clone())
        .unwrap_or_else(|| ctx.p.attachments[from].loc.clone());
    CycleLink {
        from: ctx.p.attachments[from].id.clone(),
        to: ctx.p.attachments[to].id.clone(),
        reason: CycleReason::SameStep { loc },
    }
}

// ---------------------------------------------------------------------------------
// Complexes

/// A partition of items into complexes numbered by their earliest item.
pub(crate) struct Complexes {
    pub of: Vec<u32>,
    pub count: usize,
}

fn number_roots(uf: &UnionFind<u32>, n: usize) -> Complexes {
    let mut id_of_root = vec![u32::MAX; n];
    let mut of = vec![0; n];
    let mut count = 0;
    for (i, slot) in of.iter_mut().enumerate() {
        let r = uf.find(i as u32) as usize;
        if id_of_root[r] == u32::MAX {
            id_of_root[r] = count as u32;
            count += 1;
        }
        *slot = id_of_root[r];
    }
    Complexes { of, count }
}

fn stability_complexes(ctx: &Ctx, act: &[usize], local: &[u32]) -> Complexes {
    let mut uf = UnionFind::<u32>::new(act.len());
    for g in &ctx.p.stability_groups {
        let mut members = g
            .members
            .iter()
            .map(|&m| local[m])
            .filter(|&l| l != u32::MAX);
        if let Some(first) = members.next() {
            for m in members {
                uf.union(first, m);
            }
        }
    }
    number_roots(&uf, act.len())
}

/// A graph over complexes; edge `k` (the weight of a graph edge) joins `ends[k]` and
/// stands for the must-precede links `precs[start[k]..start[k + 1]]`.
pub(crate) struct Condensed {
    pub graph: DiGraph<(), u32>,
    pub ends: Vec<(u32, u32)>,
    pub start: Vec<u32>,
    pub precs: Vec<usize>,
}

impl Condensed {
    fn links(&self, k: usize) -> &[usize] {
        &self.precs[self.start[k] as usize..self.start[k + 1] as usize]
    }

    /// A topological order ([`super::order::kahn`] over [`Condensed::ends`]), or else
    /// a cycle as [`topo_or_cycle`] finds it. petgraph's `toposort` walks the linked
    /// edge lists of the graph in both directions; at 100,000 steps those lists no
    /// longer fit in the cache and the walk was a tenth of the planner's time.
    fn topo_or_cycle(&self) -> Result<Vec<NodeIndex>, Vec<EdgeIndex>> {
        let n = self.graph.node_count();
        let ends = self.ends.iter().map(|&(u, v)| (u as usize, v as usize));
        let order = super::order::kahn(n, ends, |_, _| {});
        if order.len() == n {
            Ok(order
                .into_iter()
                .map(|v| NodeIndex::new(v as usize))
                .collect())
        } else {
            Err(find_cycle(&self.graph).unwrap_or_default())
        }
    }
}

fn condense(ctx: &Ctx, local: &[u32], precs: &[usize], stab: &Complexes, n: usize) -> Condensed {
    let raw: Vec<(u32, u32, usize)> = precs
        .iter()
        .map(|&i| {
            let e = &ctx.p.must_precede[i];
            let c = |a: usize| stab.of[local[a] as usize];
            (c(e.before), c(e.after), i)
        })
        .filter(|(u, v, _)| u != v)
        .collect();
    condensed_from(raw, n)
}

/// Groups `raw` by source (a counting sort), then by target and link.
fn sorted_by_source(raw: Vec<(u32, u32, usize)>, n: usize) -> Vec<(u32, u32, usize)> {
    let mut start = vec![0usize; n + 1];
    for &(u, _, _) in &raw {
        start[u as usize + 1] += 1;
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    let mut out = vec![(0, 0, 0); raw.len()];
    let mut at = start.clone();
    for e in raw {
        out[at[e.0 as usize]] = e;
        at[e.0 as usize] += 1;
    }
    for w in start.windows(2) {
        out[w[0]..w[1]].sort_unstable();
    }
    out
}

fn condensed_from(raw: Vec<(u32, u32, usize)>, n: usize) -> Condensed {
    let raw = sorted_by_source(raw, n);
    let mut ends: Vec<(u32, u32)> = Vec::new();
    let mut start: Vec<u32> = Vec::new();
    let mut precs = Vec::with_capacity(raw.len());
    for (u, v, i) in raw {
        if ends.last() != Some(&(u, v)) {
            ends.push((u, v));
            start.push(precs.len() as u32);
        }
        precs.push(i);
    }
    start.push(precs.len() as u32);
    let mut graph: DiGraph<(), u32> = DiGraph::with_capacity(n, ends.len());
    for _ in 0..n {
        graph.add_node(());
    }
    for (k, (u, v)) in ends.iter().enumerate() {
        graph.add_edge(
            NodeIndex::new(*u as usize),
            NodeIndex::new(*v as usize),
            k as u32,
        );
    }
    Condensed {
        graph,
        ends,
        start,
        precs,
    }
}

fn condense_complexes(cond: &Condensed, of: &[u32], n: usize) -> Condensed {
    let mut raw = Vec::with_capacity(cond.precs.len());
    for (k, (u, v)) in cond.ends.iter().enumerate() {
        let (mu, mv) = (of[*u as usize], of[*v as usize]);
        if mu != mv {
            raw.extend(cond.links(k).iter().map(|&i| (mu, mv, i)));
        }
    }
    condensed_from(raw, n)
}

struct MotionMerge {
    /// Merged complex of each stability complex.
    merged_of: Vec<u32>,
    merged_count: usize,
    motions: Vec<Motion>,
    /// The merged graph (`None`: nothing merged, the stability graph is it).
    graph: Option<Condensed>,
    /// A topological order of the merged graph.
    topo: Vec<NodeIndex>,
}

/// Merges same-motion groups whose members no precedence orders; a group ordered
/// inside (or closing a cycle with another merged group) is dissolved.
fn same_motion(
    ctx: &Ctx,
    scope: &Scope,
    local: &[u32],
    stab: &Complexes,
    cond: &Condensed,
    topo: Vec<NodeIndex>,
) -> MotionMerge {
    let pos = topo_positions(&topo, stab.count);
    let mut stamp = vec![0u32; stab.count];
    let mut accepted: Vec<(usize, Vec<u32>)> = Vec::new();
    for (gi, g) in ctx.p.same_motion.iter().enumerate() {
        let mut cids: Vec<u32> = Vec::new();
        for &m in &g.members {
            if scope.active[m] {
                let c = stab.of[local[m] as usize];
                if !cids.contains(&c) {
                    cids.push(c);
                }
            }
        }
        if cids.is_empty() || ordered(&cond.graph, &cids, &pos, &mut stamp, gi as u32 + 1) {
            continue;
        }
        accepted.push((gi, cids));
    }
    if accepted.iter().all(|(_, cids)| cids.len() < 2) {
        return MotionMerge {
            motions: motions_of(ctx, scope, &accepted),
            merged_of: (0..stab.count as u32).collect(),
            merged_count: stab.count,
            graph: None,
            topo,
        };
    }
    loop {
        let mut uf = UnionFind::<u32>::new(stab.count);
        for (_, cids) in &accepted {
            for &c in &cids[1..] {
                uf.union(cids[0], c);
            }
        }
        let merged = number_roots(&uf, stab.count);
        let test = condense_complexes(cond, &merged.of, merged.count);
        let bad = match conflict(cond, &merged, &test) {
            Ok(topo) => {
                return MotionMerge {
                    motions: motions_of(ctx, scope, &accepted),
                    merged_of: merged.of,
                    merged_count: merged.count,
                    graph: Some(test),
                    topo,
                };
            }
            Err(bad) => bad,
        };
        // Dissolve the last group merged into a complex that is ordered inside or on a cycle.
        let last = accepted
            .iter()
            .rposition(|(_, cids)| cids.len() > 1 && bad.contains(&merged.of[cids[0] as usize]));
        match last {
            Some(k) => {
                accepted.remove(k);
            }
            None => accepted.clear(),
        }
    }
}

/// A topological order of the merged graph, or the merged complexes that break the
/// order: one holding both ends of a must-precede link, or those on a cycle.
fn conflict(
    cond: &Condensed,
    merged: &Complexes,
    test: &Condensed,
) -> Result<Vec<NodeIndex>, Vec<u32>> {
    let inside = cond
        .ends
        .iter()
        .find(|(u, v)| merged.of[*u as usize] == merged.of[*v as usize]);
    if let Some((u, _)) = inside {
        return Err(vec![merged.of[*u as usize]]);
    }
    test.topo_or_cycle().map_err(|cycle| {
        cycle
            .iter()
            .filter_map(|&e| test.graph.edge_endpoints(e))
            .map(|(s, _)| s.index() as u32)
            .collect()
    })
}

fn motions_of(ctx: &Ctx, scope: &Scope, accepted: &[(usize, Vec<u32>)]) -> Vec<Motion> {
    accepted
        .iter()
        .map(|(gi, _)| Motion {
            group: *gi,
            members: ctx.p.same_motion[*gi]
                .members
                .iter()
                .copied()
                .filter(|&m| scope.active[m])
                .collect(),
        })
        .collect()
}

fn topo_positions(order: &[NodeIndex], n: usize) -> Vec<u32> {
    let mut pos = vec![0; n];
    for (i, v) in order.iter().enumerate() {
        pos[v.index()] = i as u32;
    }
    pos
}

/// Whether some member of `cids` reaches another (a DFS pruned by topological position).
fn ordered(g: &DiGraph<(), u32>, cids: &[u32], pos: &[u32], stamp: &mut [u32], tag: u32) -> bool {
    if cids.len() < 2 {
        return false;
    }
    let max = cids.iter().map(|&c| pos[c as usize]).max().unwrap_or(0);
    let is_member = |n: NodeIndex| cids.contains(&(n.index() as u32));
    let mut stack: Vec<NodeIndex> = cids.iter().map(|&c| NodeIndex::new(c as usize)).collect();
    while let Some(n) = stack.pop() {
        for t in g.neighbors(n) {
            if is_member(t) {
                return true;
            }
            if pos[t.index()] < max && stamp[t.index()] != tag {
                stamp[t.index()] = tag;
                stack.push(t);
            }
        }
    }
    false
}

fn complex_nodes(act: &[usize], stab_of: &[u32], merged_of: &[u32], n: usize) -> Vec<Node> {
    let mut nodes: Vec<Node> = (0..n)
        .map(|_| Node {
            kind: StepKind::Attach,
            atts: Atts::new(),
            parts: Vec::new(),
            key: usize::MAX,
        })
        .collect();
    for (l, &a) in act.iter().enumerate() {
        let node = &mut nodes[merged_of[stab_of[l] as usize] as usize];
        node.atts.push(a);
        node.key = node.key.min(a);
    }
    nodes
}

// ---------------------------------------------------------------------------------
// Placements

fn with_placements(
    ctx: &Ctx,
    scope: &Scope,
    mut nodes: Vec<Node>,
    merged: &Condensed,
    topo: &[NodeIndex],
    motions: Vec<Motion>,
) -> StepGraph {
    let node_of_att = attachment_nodes(ctx.att_count(), &nodes);
    let passive = passive_parts(ctx, scope, &nodes, &node_of_att, &motions);
    let needs = needs_placement(ctx, scope, &nodes, merged, topo, &passive);
    let mut edges: Vec<Edge> = merged
        .ends
        .iter()
        .enumerate()
        .map(|(k, &(u, v))| Edge {
            from: u as usize,
            to: v as usize,
            why: Why::Precs(merged.start[k], merged.start[k + 1]),
        })
        .collect();
    let mut place_of = vec![usize::MAX; nodes.len()];
    for (s, parts) in needs {
        place_of[s] = nodes.len();
        let key = nodes[s].key;
        nodes.push(Node {
            kind: StepKind::Place,
            atts: Atts::new(),
            parts,
            key,
        });
        edges.push(Edge {
            from: place_of[s],
            to: s,
            why: Why::Placement,
        });
    }
    for e in edges.iter_mut() {
        if place_of[e.to] != usize::MAX && e.why != Why::Placement {
            e.to = place_of[e.to];
        }
    }
    StepGraph {
        nodes,
        edges,
        precs: merged.precs.clone(),
        motions,
    }
}

fn attachment_nodes(n: usize, nodes: &[Node]) -> Vec<usize> {
    let mut of = vec![usize::MAX; n];
    for (i, node) in nodes.iter().enumerate() {
        for &a in &node.atts {
            of[a] = i;
        }
    }
    of
}

/// For each node made by a same-motion group not started yet: its passive parts (the
/// parts its members join other than their fasteners), when there are two or more.
fn passive_parts(
    ctx: &Ctx,
    scope: &Scope,
    nodes: &[Node],
    node_of_att: &[usize],
    motions: &[Motion],
) -> Vec<Vec<u32>> {
    let mut started = vec![false; ctx.att_count()];
    for &a in &scope.made {
        started[a] = true;
    }
    let mut movers: Vec<Vec<u32>> = vec![Vec::new(); nodes.len()];
    let mut joined: Vec<Vec<u32>> = vec![Vec::new(); nodes.len()];
    for m in motions {
        let group = &ctx.p.same_motion[m.group];
        if group.members.iter().any(|&a| started[a]) || m.members.is_empty() {
            continue;
        }
        let s = node_of_att[m.members[0]];
        for &a in &m.members {
            let parts = ctx.att_parts(a);
            movers[s].push(parts[0]);
            joined[s].extend_from_slice(&parts[1..]);
        }
    }
    joined
        .into_iter()
        .zip(movers)
        .map(|(mut j, mv)| {
            j.retain(|p| !mv.contains(p));
            j.sort_unstable();
            j.dedup();
            if j.len() < 2 { Vec::new() } else { j }
        })
        .collect()
}

/// The nodes that need a placement, with the parts to place: those whose passive parts
/// are not one subassembly after every step they necessarily follow.
fn needs_placement(
    ctx: &Ctx,
    scope: &Scope,
    nodes: &[Node],
    merged: &Condensed,
    topo: &[NodeIndex],
    passive: &[Vec<u32>],
) -> Vec<(usize, Vec<u32>)> {
    if passive.iter().all(Vec::is_empty) {
        return Vec::new();
    }
    let mut base = UnionFind::<u32>::new(ctx.p.parts.len());
    for &a in &scope.made {
        join(&mut base, ctx.att_parts(a));
    }
    let levels = super::order::levels_along(&merged.graph, topo);
    let order = super::order::total_order(nodes, &levels);
    let mut prefix = base.clone();
    let mut needs = Vec::new();
    for s in order {
        if !passive[s].is_empty()
            && (!connected(&prefix, &passive[s])
                || !connected_by_ancestors(ctx, &base, nodes, merged, s, &passive[s]))
        {
            needs.push((s, passive[s].clone()));
        }
        for &a in &nodes[s].atts {
            join(&mut prefix, ctx.att_parts(a));
        }
    }
    needs
}

pub(crate) fn join(uf: &mut UnionFind<u32>, parts: &[u32]) {
    for &p in &parts[1..] {
        uf.union(parts[0], p);
    }
}

fn connected(uf: &UnionFind<u32>, parts: &[u32]) -> bool {
    parts.iter().all(|&p| uf.equiv(parts[0], p))
}

fn connected_by_ancestors(
    ctx: &Ctx,
    base: &UnionFind<u32>,
    nodes: &[Node],
    merged: &Condensed,
    s: usize,
    parts: &[u32],
) -> bool {
    let mut uf = base.clone();
    let mut seen = vec![false; nodes.len()];
    let mut stack = vec![NodeIndex::new(s)];
    while let Some(n) = stack.pop() {
        for p in merged
            .graph
            .neighbors_directed(n, petgraph::Direction::Incoming)
        {
            if !seen[p.index()] {
                seen[p.index()] = true;
                stack.push(p);
                for &a in &nodes[p.index()].atts {
                    join(&mut uf, ctx.att_parts(a));
                }
            }
        }
    }
    connected(&uf, parts)
}
