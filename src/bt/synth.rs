//! Synthesis: a [`TaskPlan`] and a [`RepairPolicy`] become a [`BehaviorTreeDoc`].
//!
//! - Each primitive becomes a Postcondition-Precondition-Action subtree (Colledanchise and
//!   Ögren): `Fallback(post, Sequence(pre..., Action, verify?))`.
//! - A precondition clause that the plan prefix does not guarantee (regressed on the
//!   plan's add/delete effects from the initial state), or that names a predicate only
//!   perception can decide (a decision point, [`RepairPolicy::perceived`]), or that sits
//!   inside a retry scope (a retry may start from a perturbed state), is backchained:
//!   `Fallback(clause, PPA(achiever))`, the achiever being the plan's primitive that adds
//!   the atom (the latest before, else the first after), else a lifted
//!   [`ActionTemplate`] of the policy (e.g. re-orienting a part).
//! - Each skill of a task is a reusable `<BehaviorTree>` of the plan library, lifted over
//!   ports (the skill's parameter values become `{port}` references) and instantiated
//!   with `<SubTree ID=... port="value"/>`; equal liftings share one tree.
//! - Precompiled first-order repairs (Table I of the paper) wrap primitives or skill
//!   instances ([`RepairKind`]).
//! - Each task is `Fallback(task goal, Sequence(skill instances))` in the main tree.

use std::borrow::Cow;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::rc::Rc;

use crate::fxhash::FxHashMap;
use crate::htn::plan::{Formulas, PlannedPrimitive, SkillUse, TaskPlan};
use crate::logic::{Arg, Bindings, Clause, Cnf, Literal, Name};

use super::arena::{Arena, AtomIndex, EMPTY, Interner, Lists, NodeRef, Sym};
use super::error::BtError;
use super::manifest::{
    Builtin, NodeKind, NodeManifest, PortManifest, Semantics, camel_id, port_name, types,
};
use super::model::{BehaviorTreeDoc, Node, TreeDef};
use super::pose::format_pose;

/// The repairs and synthesis knowledge the tree is compiled with (compiled from the KB by
/// the caller; this layer never reads RDF).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RepairPolicy {
    pub repairs: Vec<PrecompiledRepair>,
    /// Verification condition nodes placed after the actions they check.
    pub verifiers: Vec<Verifier>,
    /// Predicates whose truth only perception can tell at run time (`in-configuration`):
    /// their precondition clauses always become condition-guarded branches.
    pub perceived: Vec<String>,
    /// Lifted actions backchaining may add when the plan has no achiever.
    pub achievers: Vec<ActionTemplate>,
}

/// One rung-1 repair, precompiled into the tree.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PrecompiledRepair {
    /// The repair strategy's name (e.g. `moveCameraAndRetry`); written as the `name` of
    /// the decorator so that traces name the repair.
    pub label: String,
    pub scope: RepairScope,
    pub kind: RepairKind,
    /// Only where every `key = value` holds in the primitive's (skill's) parameters.
    pub when: BTreeMap<String, String>,
}

/// What a repair wraps: every use of a skill (its whole plan segment) or of a primitive.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum RepairScope {
    Skill(String),
    Primitive(String),
}

/// The shapes of Table I's recoveries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RepairKind {
    /// `RetryUntilSuccessful(num_attempts)` over the PPA subtree (or the skill instance).
    Retry { attempts: u32 },
    /// `Fallback(X, RetryUntilSuccessful(attempts, Sequence(MoveCamera(station), X)))`.
    MoveCameraAndRetry { attempts: u32 },
    /// `Sequence(Repeat(n, ForceSuccess(Sequence(X, RecordDetection))), KeepLeastError)`.
    DetectNTimes { n: u32 },
    /// `RetryUntilSuccessful(attempts, Fallback(X, ForceFailure(ResetDriver(arm))))`.
    ResetDriverAndRetry { attempts: u32 },
    /// `RetryUntilSuccessful(attempts)` over the whole PickUp segment (a skill scope).
    RetryPickUpSegment { attempts: u32 },
}

/// `VerifyGrasp` after `grasp`: a condition checking the action's postcondition.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Verifier {
    pub primitive: String,
    pub condition: String,
}

impl Verifier {
    pub fn new(primitive: &str, condition: &str) -> Self {
        Verifier {
            primitive: primitive.to_string(),
            condition: condition.to_string(),
        }
    }
}

/// A lifted primitive (variables such as `?part`), e.g. `reorientPart(?part, ?configuration)`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ActionTemplate {
    pub name: String,
    /// Parameter (variable) names, which are also the action's port names.
    pub params: Vec<String>,
    pub pre: Cnf,
    pub post: Cnf,
    pub add: Vec<Literal>,
    pub del: Vec<Literal>,
}

impl ActionTemplate {
    /// Grounds the template under `b` into a primitive (unbound variables stay as `?v`).
    pub fn ground(&self, b: &Bindings, arm: &str) -> PlannedPrimitive {
        let cnf = |c: &Cnf| {
            Cnf(c
                .0
                .iter()
                .map(|cl| Clause(cl.0.iter().map(|l| l.substitute(b)).collect()))
                .collect())
        };
        let atoms = |ls: &[Literal]| {
            ls.iter()
                .filter_map(|l| l.substitute(b).atom())
                .collect::<Vec<_>>()
        };
        PlannedPrimitive {
            index: usize::MAX,
            step: usize::MAX,
            skill: Name::default(),
            name: Name::from(self.name.as_str()),
            arm: Name::from(b.get("arm").map_or(arm, String::as_str)),
            params: self
                .params
                .iter()
                .map(|p| {
                    (
                        Name::from(p.as_str()),
                        b.get(p)
                            .map(Name::from)
                            .unwrap_or_else(|| smol_str::format_smolstr!("?{p}")),
                    )
                })
                .collect(),
            poses: crate::htn::Poses::new(),
            formulas: Formulas::ground(
                cnf(&self.pre),
                cnf(&self.post),
                atoms(&self.add),
                atoms(&self.del),
            ),
            computes: Vec::new(),
        }
    }
}

/// Deepest backchaining (achiever of an achiever of ...).
pub const MAX_BACKCHAIN: usize = 3;
/// The ID of the main tree.
pub const MAIN_TREE: &str = "Main";

/// Helper Action IDs the repairs use, with their ports.
pub const MOVE_CAMERA: &str = "MoveCamera";
pub const RESET_DRIVER: &str = "ResetDriver";
pub const RECORD_DETECTION: &str = "RecordDetection";
pub const KEEP_LEAST_ERROR: &str = "KeepLeastError";

/// The Action ID of a primitive (`detectObject` -> `DetectObject`).
pub fn action_id(primitive: &str) -> String {
    camel_id(primitive)
}

/// The Condition ID of a predicate (`in-hand` -> `IsInHand`).
pub fn condition_id(predicate: &str) -> String {
    format!("Is{}", camel_id(predicate))
}

/// `(port, value)` pairs.
pub type PortList = Vec<(String, String)>;

/// The parameters of a primitive as `(port, value)` pairs (sorted; `arm` added when the
/// parameters lack it), and its poses as `(<name>_pose, x;y;z;qx;qy;qz;qw)`.
pub fn primitive_ports(p: &PlannedPrimitive) -> (PortList, PortList) {
    let poses = p
        .poses
        .iter()
        .map(|(k, v)| (format!("{}_pose", port_name(k)), format_pose(v)))
        .collect();
    (primitive_params(p), poses)
}

/// The first half of [`primitive_ports`]: the parameters alone (no pose formatted).
pub fn primitive_params(p: &PlannedPrimitive) -> PortList {
    let mut params: Vec<(String, String)> = p
        .params
        .iter()
        .map(|(k, v)| (port_name(k), v.to_string()))
        .collect();
    add_arm_port(p, &mut params);
    params
}

/// Adds `p`'s arm as its `arm` port, unless a parameter already names one, to its
/// parameter ports (keeping them sorted by name): for owned ports
/// ([`primitive_params`]) and borrowed ones (the simulated world's index).
pub(crate) fn add_arm_port<'a, S: From<&'a str> + Ord>(
    p: &'a PlannedPrimitive,
    ports: &mut Vec<(S, S)>,
) {
    if !p.params.contains_key("arm") && !p.arm.is_empty() {
        ports.push((S::from("arm"), S::from(p.arm.as_str())));
        ports.sort();
    }
}

/// Builds the behavior tree of a plan.
pub fn synthesize(plan: &TaskPlan, repairs: &RepairPolicy) -> Result<BehaviorTreeDoc, BtError> {
    Ok(Synth::new(plan, repairs)?.run()?.finish())
}

/// [`synthesize`] in two steps: the tree with its task nodes still in a compact arena
/// (a tenth of their size as [`Node`]s), which borrows nothing from the plan, and then
/// [`Synthesized::finish`]. A caller that drops the plan in between never holds the
/// task plan and the finished tree at once (`asmkb bt`; at 10,000 parts they are 116
/// and 42 MB).
pub fn synthesize_staged(plan: &TaskPlan, repairs: &RepairPolicy) -> Result<Synthesized, BtError> {
    Synth::new(plan, repairs)?.run()
}

/// A synthesized document whose main tree's task nodes are still arena nodes
/// ([`synthesize_staged`]).
pub struct Synthesized {
    s: Interner,
    /// The task nodes, copied out of the per-task scratch arena.
    kept: Arena,
    roots: Vec<NodeRef>,
    mission: String,
    trees: Vec<TreeDef>,
    models: Vec<NodeManifest>,
}

impl Synthesized {
    /// The document's node manifests (what a simulated world reads of it).
    pub fn models(&self) -> &[NodeManifest] {
        &self.models
    }

    /// The document, its task nodes made [`Node`]s.
    pub fn finish(self) -> BehaviorTreeDoc {
        let Synthesized {
            s,
            kept,
            roots,
            mission,
            mut trees,
            models,
        } = self;
        let task_nodes: Vec<Node> = roots
            .iter()
            .map(|&r| kept.to_node(r, &s, &|_, v| v))
            .collect();
        drop((kept, s));
        let main_root = if task_nodes.is_empty() {
            Node::new("AlwaysSuccess")
        } else {
            Node::sequence(task_nodes).named(&mission)
        };
        trees.insert(
            0,
            TreeDef {
                id: MAIN_TREE.to_string(),
                root: main_root,
                at: None,
            },
        );
        BehaviorTreeDoc {
            main_tree: MAIN_TREE.to_string(),
            trees,
            models,
        }
    }
}

/// Flags of a symbol used as a node ID: which kind of custom node it was registered as
/// (the lifting rewrites the values of custom nodes only; the binder reads actions' and
/// helpers').
const ACTION: u8 = 1;
const HELPER: u8 = 2;
const CONDITION: u8 = 4;
const VERIFIER: u8 = 8;

/// The symbols synthesis writes itself.
struct Known {
    name: Sym,
    id: Sym,
    sequence: Sym,
    fallback: Sym,
    inverter: Sym,
    force_success: Sym,
    force_failure: Sym,
    retry: Sym,
    repeat: Sym,
    subtree: Sym,
    num_attempts: Sym,
    num_cycles: Sym,
    station: Sym,
    part: Sym,
    driver: Sym,
}

impl Known {
    fn new(s: &mut Interner) -> Known {
        Known {
            name: s.intern("name"),
            id: s.intern("ID"),
            sequence: s.intern(Builtin::Sequence.id()),
            fallback: s.intern(Builtin::Fallback.id()),
            inverter: s.intern(Builtin::Inverter.id()),
            force_success: s.intern(Builtin::ForceSuccess.id()),
            force_failure: s.intern(Builtin::ForceFailure.id()),
            retry: s.intern(Builtin::RetryUntilSuccessful.id()),
            repeat: s.intern(Builtin::Repeat.id()),
            subtree: s.intern(Builtin::SubTree.id()),
            num_attempts: s.intern("num_attempts"),
            num_cycles: s.intern("num_cycles"),
            station: s.intern("station"),
            part: s.intern("part"),
            driver: s.intern("driver"),
        }
    }
}

/// A custom Action's ports over its uses: `(port, type, uses with the port)`.
struct ActionModel {
    ports: Vec<(Sym, &'static str, usize)>,
    uses: usize,
    /// Ports the action writes (the poses its primitive computes): `inout_port`s, read
    /// as the planned value and written as the computed one.
    writes: Vec<Sym>,
}

impl ActionModel {
    fn count(&mut self, port: Sym, ty: &'static str) {
        match self.ports.iter_mut().find(|(p, _, _)| *p == port) {
            Some(e) => e.2 += 1,
            None => self.ports.push((port, ty, 1)),
        }
    }
}

/// What synthesis reads of one primitive, interned once: its name, Action ID and
/// [`primitive_ports`], in one shared allocation (one per primitive of the plan, and
/// as vectors they were a tenth of synthesis's heap): `[name, action, number of
/// params, number of poses, the params' (port, value) pairs, the poses' pairs, the
/// ports it writes]`.
#[derive(Clone)]
struct PrimInfo(Rc<[Sym]>);

impl PrimInfo {
    fn new(
        name: Sym,
        action: Sym,
        params: &[[Sym; 2]],
        poses: &[[Sym; 2]],
        writes: &[Sym],
    ) -> Self {
        let mut v = Vec::with_capacity(4 + 2 * (params.len() + poses.len()) + writes.len());
        v.extend([name, action, params.len() as Sym, poses.len() as Sym]);
        v.extend(params.iter().chain(poses).flatten());
        v.extend_from_slice(writes);
        PrimInfo(v.into())
    }

    fn name(&self) -> Sym {
        self.0[0]
    }

    fn action(&self) -> Sym {
        self.0[1]
    }

    fn pairs(&self, from: usize, n: usize) -> &[[Sym; 2]] {
        self.0[from..from + 2 * n].as_chunks::<2>().0
    }

    /// The (port, value) pairs of its parameters.
    fn params(&self) -> &[[Sym; 2]] {
        self.pairs(4, self.0[2] as usize)
    }

    /// The (port, pose text) pairs of its poses.
    fn poses(&self) -> &[[Sym; 2]] {
        self.pairs(4 + 2 * self.0[2] as usize, self.0[3] as usize)
    }

    /// The pose ports of the poses it computes (`asm:computesPose`).
    fn writes(&self) -> &[Sym] {
        &self.0[4 + 2 * (self.0[2] + self.0[3]) as usize..]
    }
}

/// The type of a lifted port, as written in the code of a lifting.
fn type_code(ty: &'static str) -> u32 {
    if ty == types::POSE { 1 } else { 0 }
}

/// One argument of a condition leaf: a constant, or a variable (written `{v}`).
#[derive(Clone, Copy)]
enum ArgStr<'x> {
    Const(&'x str),
    Var(&'x str),
}

impl<'x> ArgStr<'x> {
    fn of(a: &'x Arg) -> Self {
        match a {
            Arg::Const(c) => ArgStr::Const(c),
            Arg::Var(v) => ArgStr::Var(v),
        }
    }
    fn text(self) -> &'x str {
        match self {
            ArgStr::Const(c) | ArgStr::Var(c) => c,
        }
    }
}

struct Synth<'a> {
    plan: &'a TaskPlan,
    policy: &'a RepairPolicy,
    s: Interner,
    k: Known,
    /// The current task's nodes (cleared per task; its tree is copied out as a [`Node`]).
    a: Arena,
    /// Per symbol, the [`ACTION`] ... [`VERIFIER`] kinds it was registered as.
    flags: Vec<u8>,
    /// The atoms of the plan's effects (the only ones the plan prefix changes).
    atoms: AtomIndex,
    /// By atom id: the primitives adding (deleting) it, ascending.
    adders: Lists,
    deleters: Lists,
    /// By primitive: its delete effects then its add effects, as atom ids.
    effect_ids: Vec<u32>,
    /// By primitive: where its effects start in `effect_ids`, and where its adds do.
    effect_at: Vec<(u32, u32)>,
    /// The plan prefix's state, by atom id (an atom no effect names holds as initially).
    state: Vec<bool>,
    /// (predicate, arity) -> index into `cond_shapes`.
    cond_ports: FxHashMap<(Sym, usize), usize>,
    /// (predicate, arity) -> a port name per position, from the first primitive whose
    /// pre- or postcondition names that position by one of its parameters
    /// (`attached(?attachment)`), so that a condition first used where no primitive
    /// names its arguments (a step's guard) still gets meaningful ports.
    port_names: FxHashMap<(Sym, usize), Vec<Option<Sym>>>,
    /// (condition ID, port names).
    cond_shapes: Vec<(Sym, Vec<Sym>)>,
    cond_models: BTreeMap<String, NodeManifest>,
    action_models: FxHashMap<Sym, ActionModel>,
    verifier_models: FxHashMap<Sym, Vec<Sym>>,
    helpers: BTreeSet<&'static str>,
    trees: Vec<TreeDef>,
    ifaces: Vec<NodeManifest>,
    /// The code of a lifting (base name, port signature, tree; see [`Synth::skill_tree`])
    /// -> its tree's ID.
    lifted: FxHashMap<Vec<u32>, Sym>,
    used_ids: HashMap<String, usize>,
    /// Port -> its `{port}` reference.
    refs: FxHashMap<Sym, Sym>,
    /// The plan's primitives' [`PrimInfo`], by index, made on first use.
    prims: Vec<Option<PrimInfo>>,
    /// A param key -> its port name (`port_name`), and `<port>_pose` of a pose key.
    param_ports: FxHashMap<Sym, Sym>,
    pose_ports: FxHashMap<Sym, Sym>,
    /// A pose's seven numbers (bits) -> its `format_pose` text.
    pose_texts: FxHashMap<[u64; 7], Sym>,
    /// A primitive name -> its Action ID; a skill (method) name -> its tree's base name;
    /// by verifier, its condition ID.
    action_ids: FxHashMap<Sym, Sym>,
    base_ids: FxHashMap<&'a str, Sym>,
    verifier_ids: Vec<Option<Sym>>,
    /// `(port, k)` -> `port_k` (a port name a skill instance repeats).
    suffixed: FxHashMap<(Sym, u32), Sym>,
    /// The [`Binder`]'s value table, kept between skill instances (all [`EMPTY`] there).
    bound: Vec<Sym>,
    /// The code of the current lifting (a buffer reused across skill instances).
    code: Vec<u32>,
    /// A repair's count -> its text.
    counts: FxHashMap<u32, Sym>,
}

/// Primitive `i`'s delete effects and add effects in [`Synth`]'s `effect_ids`.
fn effects_of<'e>(at: &[(u32, u32)], ids: &'e [u32], i: usize) -> (&'e [u32], &'e [u32]) {
    let (start, adds) = at[i];
    let end = at.get(i + 1).map_or(ids.len(), |e| e.0 as usize);
    (
        &ids[start as usize..adds as usize],
        &ids[adds as usize..end],
    )
}

/// Whether a repair's scope is the skill `skill` (without building a scope to compare).
fn scoped_to_skill(r: &PrecompiledRepair, skill: &str) -> bool {
    matches!(&r.scope, RepairScope::Skill(s) if s == skill)
}

/// Whether a repair's scope is the primitive `name`.
fn scoped_to_primitive(r: &PrecompiledRepair, name: &str) -> bool {
    matches!(&r.scope, RepairScope::Primitive(s) if s == name)
}

/// Value -> port of one skill instance.
struct Binder {
    /// By value symbol: its port ([`EMPTY`]: unbound), then (after [`Binder::finish`])
    /// its `{port}`. A dense table reused across instances ([`Binder::release`]).
    by_value: Vec<Sym>,
    /// `(port, type, value)` in binding order (the values bound are exactly these).
    ports: Vec<(Sym, &'static str, Sym)>,
}

impl Binder {
    /// A binder over `table` (all [`EMPTY`]).
    fn new(table: Vec<Sym>) -> Self {
        Binder {
            by_value: table,
            ports: Vec::new(),
        }
    }

    /// What `value` is bound to, if it is.
    fn get(&self, value: Sym) -> Option<Sym> {
        self.by_value
            .get(value as usize)
            .copied()
            .filter(|&p| p != EMPTY)
    }

    fn bind(
        &mut self,
        s: &mut Interner,
        suffixed: &mut FxHashMap<(Sym, u32), Sym>,
        port: Sym,
        ty: &'static str,
        value: Sym,
    ) {
        if value == EMPTY || self.get(value).is_some() {
            return;
        }
        let mut name = port;
        let mut k = 2;
        while self.ports.iter().any(|(p, _, _)| *p == name) {
            name = match suffixed.get(&(port, k)) {
                Some(&x) => x,
                None => {
                    let text = format!("{}_{k}", s.str(port));
                    let x = s.intern(&text);
                    suffixed.insert((port, k), x);
                    x
                }
            };
            k += 1;
        }
        if self.by_value.len() <= value as usize {
            self.by_value.resize(s.len().max(value as usize + 1), EMPTY);
        }
        self.by_value[value as usize] = name;
        self.ports.push((name, ty, value));
    }

    /// Turns the value -> port map into value -> `{port}` (the lifting's rewrite).
    fn finish(&mut self, s: &mut Interner, refs: &mut FxHashMap<Sym, Sym>) {
        for &(p, _, v) in &self.ports {
            self.by_value[v as usize] = *refs.entry(p).or_insert_with(|| {
                let text = format!("{{{}}}", s.str(p));
                s.intern(&text)
            });
        }
    }

    /// The value table, all [`EMPTY`] again.
    fn release(mut self) -> Vec<Sym> {
        for &(_, _, v) in &self.ports {
            self.by_value[v as usize] = EMPTY;
        }
        self.by_value
    }
}

impl<'a> Synth<'a> {
    fn new(plan: &'a TaskPlan, policy: &'a RepairPolicy) -> Result<Self, BtError> {
        for t in &plan.tasks {
            for s in &t.skills {
                if let Some(&bad) = s.primitives.iter().find(|&&i| i >= plan.primitives.len()) {
                    return Err(BtError::Synthesis {
                        message: format!(
                            "task `{}`, skill `{}` refers to primitive {bad}, but the plan has {}",
                            t.label,
                            s.skill,
                            plan.primitives.len()
                        ),
                    });
                }
            }
        }
        let mut s = Interner::default();
        let k = Known::new(&mut s);
        let mut me = Synth {
            plan,
            policy,
            s,
            k,
            a: Arena::default(),
            flags: Vec::new(),
            atoms: AtomIndex::default(),
            adders: Lists::default(),
            deleters: Lists::default(),
            effect_ids: Vec::new(),
            effect_at: Vec::with_capacity(plan.primitives.len()),
            state: Vec::new(),
            cond_ports: FxHashMap::default(),
            port_names: FxHashMap::default(),
            cond_shapes: Vec::new(),
            cond_models: BTreeMap::new(),
            action_models: FxHashMap::default(),
            verifier_models: FxHashMap::default(),
            helpers: BTreeSet::new(),
            trees: Vec::new(),
            ifaces: Vec::new(),
            lifted: FxHashMap::default(),
            used_ids: HashMap::new(),
            refs: FxHashMap::default(),
            prims: vec![None; plan.primitives.len()],
            param_ports: FxHashMap::default(),
            pose_ports: FxHashMap::default(),
            pose_texts: FxHashMap::default(),
            action_ids: FxHashMap::default(),
            base_ids: FxHashMap::default(),
            verifier_ids: vec![None; policy.verifiers.len()],
            suffixed: FxHashMap::default(),
            bound: Vec::new(),
            code: Vec::new(),
            counts: FxHashMap::default(),
        };
        for p in &plan.primitives {
            let start = me.effect_ids.len() as u32;
            for a in &p.del() {
                let id = me.atoms.insert(&mut me.s, a).0;
                me.effect_ids.push(id);
            }
            let adds = me.effect_ids.len() as u32;
            for a in &p.add() {
                let id = me.atoms.insert(&mut me.s, a).0;
                me.effect_ids.push(id);
            }
            me.effect_at.push((start, adds));
        }
        me.effect_ids.shrink_to_fit();
        let n = me.atoms.len();
        me.adders = Lists::new(n, me.effect_pairs(true));
        me.deleters = Lists::new(n, me.effect_pairs(false));
        // the initial state, read once (a lookup in its ordered set per effect atom was
        // most of this constructor)
        me.state = vec![false; n];
        for a in &plan.initial.0 {
            if let Some(i) = me
                .atoms
                .find(&me.s, &a.name, a.args.iter().map(Name::as_str))
            {
                me.state[i as usize] = true;
            }
        }
        Ok(me)
    }

    /// Primitive `i`'s delete effects and add effects, as atom ids.
    fn effects(&self, i: usize) -> (&[u32], &[u32]) {
        effects_of(&self.effect_at, &self.effect_ids, i)
    }

    /// `(atom, primitive)` of every add (or delete) effect, in plan order.
    fn effect_pairs(&self, adds: bool) -> impl Iterator<Item = (u32, u32)> + Clone + '_ {
        (0..self.effect_at.len()).flat_map(move |i| {
            let (del, add) = self.effects(i);
            (if adds { add } else { del })
                .iter()
                .map(move |&a| (a, i as u32))
        })
    }

    /// The effect atom a literal names: `None` if it is not ground, `Some(None)` if no
    /// effect names it (so the plan never changes it and no primitive achieves it).
    fn literal_atom(&self, l: &Literal) -> Option<Option<u32>> {
        if l.args.iter().any(|a| matches!(a, Arg::Var(_))) {
            return None;
        }
        let args = l.args.iter().map(|a| match a {
            Arg::Const(c) | Arg::Var(c) => c.as_str(),
        });
        Some(self.atoms.find(&self.s, &l.name, args))
    }

    /// Whether the state guarantees a ground clause (as `State::clause == Some(true)`:
    /// a literal that is not ground before any that holds makes it unknown).
    fn guaranteed(&self, c: &Clause) -> bool {
        for l in &c.0 {
            let Some(atom) = self.literal_atom(l) else {
                return false;
            };
            let holds = match atom {
                Some(i) => self.state[i as usize],
                // ground: `literal` answers, negation applied
                None => self.plan.initial.literal(l).is_some_and(|v| v != l.negated),
            };
            if holds != l.negated {
                return true;
            }
        }
        false
    }

    fn flag(&mut self, x: Sym, f: u8) {
        if self.flags.len() <= x as usize {
            self.flags.resize(self.s.len().max(x as usize + 1), 0);
        }
        self.flags[x as usize] |= f;
    }

    fn has(flags: &[u8], x: Sym, mask: u8) -> bool {
        flags.get(x as usize).is_some_and(|f| f & mask != 0)
    }

    /// The [`PrimInfo`] of `p`, the plan's primitive `at` when given (then cached).
    fn info(&mut self, p: &PlannedPrimitive, at: Option<usize>) -> PrimInfo {
        if let Some(Some(info)) = at.and_then(|i| self.prims.get(i)) {
            return info.clone();
        }
        // `primitive_ports`, with each port name and pose text made once per synthesis
        let mut params: Vec<[Sym; 2]> = Vec::with_capacity(p.params.len() + 1);
        for (k, v) in &p.params {
            let k = self.s.intern(k);
            let port = match self.param_ports.get(&k) {
                Some(&x) => x,
                None => {
                    let text = port_name(self.s.str(k));
                    let x = self.s.intern(&text);
                    *self.param_ports.entry(k).or_insert(x)
                }
            };
            params.push([port, self.s.intern(v)]);
        }
        if !p.params.contains_key("arm") && !p.arm.is_empty() {
            let arm = self.s.intern("arm");
            params.push([arm, self.s.intern(&p.arm)]);
            let s = &self.s;
            params.sort_by(|a, b| (s.str(a[0]), s.str(a[1])).cmp(&(s.str(b[0]), s.str(b[1]))));
        }
        let mut poses: Vec<[Sym; 2]> = Vec::with_capacity(p.poses.len());
        let mut writes: Vec<Sym> = Vec::new();
        for (name, v) in &p.poses {
            let k = self.s.intern(name);
            let port = match self.pose_ports.get(&k) {
                Some(&x) => x,
                None => {
                    let text = format!("{}_pose", port_name(self.s.str(k)));
                    let x = self.s.intern(&text);
                    *self.pose_ports.entry(k).or_insert(x)
                }
            };
            let t = v.translation.vector;
            let q = v.rotation.quaternion().coords;
            let bits = [t.x, t.y, t.z, q[0], q[1], q[2], q[3]].map(f64::to_bits);
            let text = match self.pose_texts.get(&bits) {
                Some(&x) => x,
                None => {
                    let x = self.s.intern(&format_pose(v));
                    *self.pose_texts.entry(bits).or_insert(x)
                }
            };
            poses.push([port, text]);
            if p.computes.iter().any(|c| c == name) {
                writes.push(port);
            }
        }
        let name = self.s.intern(&p.name);
        let action = match self.action_ids.get(&name) {
            Some(&x) => x,
            None => {
                let x = self.s.intern(&action_id(&p.name));
                self.action_ids.insert(name, x);
                x
            }
        };
        let info = PrimInfo::new(name, action, &params, &poses, &writes);
        if let Some(slot) = at.and_then(|i| self.prims.get_mut(i)) {
            *slot = Some(info.clone());
        }
        info
    }

    /// Port names per condition position from the primitives' conditions (see
    /// `port_names`).
    fn learn_port_names(&mut self) {
        let plan = self.plan;
        for (i, p) in plan.primitives.iter().enumerate() {
            let info = self.info(p, Some(i));
            for c in p.pre().0.iter().chain(&p.post().0) {
                for l in &c.0 {
                    let key = (self.s.intern(&l.name), l.args.len());
                    let names = self
                        .port_names
                        .entry(key)
                        .or_insert_with(|| vec![None; l.args.len()]);
                    for (j, a) in l.args.iter().enumerate() {
                        if names[j].is_some() {
                            continue;
                        }
                        let v = self.s.get(ArgStr::of(a).text());
                        names[j] = info
                            .params()
                            .iter()
                            .find(|[_, pv]| Some(*pv) == v)
                            .map(|&[k, _]| k);
                    }
                }
            }
        }
    }

    fn run(mut self) -> Result<Synthesized, BtError> {
        self.learn_port_names();
        let plan = self.plan;
        let mut kept = Arena::default();
        let mut roots = Vec::with_capacity(plan.tasks.len());
        // goal atoms by the constants they mention (a task's goal is the goal atoms that
        // mention one of its attachments), so that no task scans the whole goal
        let mut goal_by_arg: FxHashMap<&str, Vec<usize>> = FxHashMap::default();
        for (i, a) in plan.goal.iter().enumerate() {
            for x in &a.args {
                goal_by_arg.entry(x.as_str()).or_default().push(i);
            }
        }
        let k_name = self.k.name;
        for task in &plan.tasks {
            self.a.clear();
            let mut instances = Vec::new();
            for su in &task.skills {
                if su.primitives.is_empty() {
                    continue;
                }
                if let Some(inst) = self.skill_instance(su)? {
                    instances.push(inst);
                }
            }
            if instances.is_empty() {
                continue;
            }
            let label = self.s.intern(&task.label);
            let body = self.a.node(self.k.sequence, [(k_name, label)], &instances);
            // An attach task is skipped when its attachments already hold; an undo task
            // exists precisely because they hold, so it is never guarded by them.
            let mut goal_ix: Vec<usize> = if task.kind == "undo" {
                Vec::new()
            } else {
                task.attachments
                    .iter()
                    .filter_map(|x| goal_by_arg.get(x.as_str()))
                    .flatten()
                    .copied()
                    .collect()
            };
            goal_ix.sort_unstable();
            goal_ix.dedup();
            // a task with no goal of its own (a placement) is guarded by the
            // postcondition of its last primitive (PPA): ticked again after a failure,
            // the tree skips it once it is done instead of doing it again
            let mut guard: Vec<crate::logic::Atom> =
                goal_ix.iter().map(|&i| plan.goal[i].clone()).collect();
            if guard.is_empty() && task.kind != "undo" {
                let last = task
                    .skills
                    .iter()
                    .rev()
                    .find_map(|su| su.primitives.last())
                    .and_then(|&i| plan.primitives.get(i));
                if let Some(last) = last {
                    // its unit, positive, ground clauses
                    guard.extend(last.post().0.iter().filter_map(|c| match &c.0[..] {
                        [l] if !l.negated => l.atom(),
                        _ => None,
                    }));
                }
            }
            let node = if guard.is_empty() {
                body
            } else {
                let conds: Vec<NodeRef> = guard
                    .iter()
                    .map(|a| {
                        self.cond_leaf(
                            false,
                            &a.name,
                            a.args.len(),
                            |j| ArgStr::Const(&a.args[j]),
                            None,
                        )
                    })
                    .collect();
                let g = if conds.len() == 1 {
                    conds[0]
                } else {
                    self.a.node(self.k.sequence, [], &conds)
                };
                self.a.node(self.k.fallback, [(k_name, label)], &[g, body])
            };
            roots.push(self.a.copy_into(node, &mut kept));
        }
        let models = self.models();
        Ok(Synthesized {
            s: self.s,
            kept,
            roots,
            mission: plan.mission.clone(),
            trees: self.trees,
            models,
        })
    }

    /// One skill use: the PPA subtrees of its primitives (advancing the state), lifted
    /// into a skill tree, instantiated by a `SubTree` wrapped in the skill's repairs.
    fn skill_instance(&mut self, su: &'a SkillUse) -> Result<Option<NodeRef>, BtError> {
        let plan = self.plan;
        let prims: Vec<&'a PlannedPrimitive> =
            su.primitives.iter().map(|&i| &plan.primitives[i]).collect();
        let skill_scoped: Vec<&'a PrecompiledRepair> = self
            .policy
            .repairs
            .iter()
            .filter(|r| {
                scoped_to_skill(r, &su.skill) && prims.iter().any(|p| params_match(&r.when, p))
            })
            .collect();
        let mut body = Vec::with_capacity(prims.len());
        let first = self.a.len();
        for (&i, p) in su.primitives.iter().zip(&prims) {
            let in_scope = !skill_scoped.is_empty()
                || self
                    .policy
                    .repairs
                    .iter()
                    .any(|r| scoped_to_primitive(r, &p.name) && params_match(&r.when, p));
            let mut visiting = vec![Some(i)];
            body.push(self.ppa(p, Some(i), 0, in_scope, true, &mut visiting)?);
            let (del, add) = effects_of(&self.effect_at, &self.effect_ids, i);
            for &a in del {
                self.state[a as usize] = false;
            }
            for &a in add {
                self.state[a as usize] = true;
            }
        }
        // lift the skill body over its parameter values
        let mut binder = Binder::new(std::mem::take(&mut self.bound));
        for (&i, p) in su.primitives.iter().zip(&prims) {
            let info = self.info(p, Some(i));
            for &[k, v] in info.params() {
                binder.bind(&mut self.s, &mut self.suffixed, k, types::STRING, v);
            }
            for &[k, v] in info.poses() {
                binder.bind(&mut self.s, &mut self.suffixed, k, types::POSE, v);
            }
        }
        // values the backchained achievers and repairs bring in become ports too: the
        // body's action and helper leaves, read in the order they were made (the order
        // they first occur in a walk of the body: every node is made after its children,
        // children left to right, and the leaves made but left out are conditions)
        let mut found = Vec::new();
        for n in first..self.a.len() {
            if Self::has(&self.flags, self.a.id(n), ACTION | HELPER) {
                found.extend(self.a.attrs(n).iter().filter(|(k, _)| *k != self.k.name));
            }
        }
        for (k, v) in found {
            let ty = if self.s.str(k).ends_with("_pose") {
                types::POSE
            } else {
                types::STRING
            };
            binder.bind(&mut self.s, &mut self.suffixed, k, ty, v);
        }
        binder.finish(&mut self.s, &mut self.refs);
        let root = if body.len() == 1 {
            body[0]
        } else {
            self.a.node(self.k.sequence, [], &body)
        };
        let base_name: &'a str = if su.method.is_empty() {
            &su.skill
        } else {
            &su.method
        };
        let base = match self.base_ids.get(base_name) {
            Some(&x) => x,
            None => {
                let x = self.s.intern(&camel_id(base_name));
                self.base_ids.insert(base_name, x);
                x
            }
        };
        let tree_id = self.skill_tree(base, root, &binder);
        let mut inst = self.a.node(
            self.k.subtree,
            std::iter::once((self.k.id, tree_id))
                .chain(binder.ports.iter().map(|&(p, _, v)| (p, v))),
            &[],
        );
        self.bound = binder.release();
        if !skill_scoped.is_empty() {
            let ctx = Ctx::of(&prims);
            for r in skill_scoped {
                inst = self.wrap(r, inst, &ctx)?;
            }
        }
        Ok(Some(inst))
    }

    fn models(&mut self) -> Vec<NodeManifest> {
        let mut out = Vec::new();
        let s = &self.s;
        let mut actions: Vec<(&str, &ActionModel)> = self
            .action_models
            .iter()
            .map(|(&id, m)| (s.str(id), m))
            .collect();
        actions.sort_by(|a, b| a.0.cmp(b.0));
        for (id, m) in actions {
            let mut ports: Vec<(&str, &'static str, usize, bool)> = m
                .ports
                .iter()
                .map(|&(p, ty, n)| (s.str(p), ty, n, m.writes.contains(&p)))
                .collect();
            ports.sort_by(|a, b| a.0.cmp(b.0));
            out.push(NodeManifest::new(
                id,
                NodeKind::Action,
                ports
                    .into_iter()
                    .map(|(p, ty, n, writes)| {
                        let mut pm = PortManifest::input(p, ty, "");
                        if writes {
                            pm.direction = super::manifest::PortDirection::InOut;
                            pm.description =
                                "read as the planned value, written as the computed one".into();
                        }
                        if n < m.uses { pm.with_default("") } else { pm }
                    })
                    .collect(),
            ));
        }
        for h in &self.helpers {
            let (port, desc) = match *h {
                MOVE_CAMERA => ("station", "the part station the camera stays aimed at"),
                RESET_DRIVER => ("driver", "the driver (arm) to reset"),
                _ => ("part", "the detected part"),
            };
            out.push(NodeManifest::new(
                h,
                NodeKind::Action,
                vec![PortManifest::input(port, types::STRING, desc)],
            ));
        }
        out.sort_by(|a, b| a.id.cmp(&b.id));
        let mut conds: Vec<NodeManifest> = self.cond_models.values().cloned().collect();
        let mut verifiers: Vec<(&str, Vec<&str>)> = self
            .verifier_models
            .iter()
            .map(|(&id, ports)| {
                let mut ports: Vec<&str> = ports.iter().map(|&p| s.str(p)).collect();
                ports.sort_unstable();
                ports.dedup();
                (s.str(id), ports)
            })
            .collect();
        verifiers.sort_by(|a, b| a.0.cmp(b.0));
        for (id, ports) in verifiers {
            let mut m = NodeManifest::new(
                id,
                NodeKind::Condition,
                ports
                    .iter()
                    .map(|p| PortManifest::input(p, types::STRING, ""))
                    .collect(),
            );
            m.semantics = Some(Semantics::PostOfLastAction);
            conds.push(m);
        }
        conds.sort_by(|a, b| a.id.cmp(&b.id));
        out.extend(conds);
        out.append(&mut self.ifaces);
        out
    }

    /// The ID of the skill tree that `root` lifted by `binder` is: an existing one if an
    /// equal lifting (same base name, port signature and body) was made before, else a
    /// new tree (and its interface).
    fn skill_tree(&mut self, base: Sym, root: NodeRef, binder: &Binder) -> Sym {
        let flags = &self.flags;
        let lift = |id: Sym, v: Sym| {
            if Self::has(flags, id, ACTION | CONDITION | VERIFIER | HELPER) {
                binder.get(v).unwrap_or(v)
            } else {
                v
            }
        };
        let mut code = std::mem::take(&mut self.code);
        code.clear();
        code.push(base);
        code.push(binder.ports.len() as u32);
        for &(p, t, _) in &binder.ports {
            code.push(p);
            code.push(type_code(t));
        }
        self.a.encode(root, &lift, &mut code);
        if let Some(&id) = self.lifted.get(code.as_slice()) {
            self.code = code;
            return id;
        }
        let base = self.s.str(base).to_string();
        let n = self.used_ids.entry(base.clone()).or_insert(0);
        *n += 1;
        let mut id = if *n == 1 {
            base.to_string()
        } else {
            format!("{base}_{n}")
        };
        if id == MAIN_TREE {
            id = format!("{id}Skill");
        }
        self.trees.push(TreeDef {
            id: id.clone(),
            root: self.a.to_node(root, &self.s, &lift),
            at: None,
        });
        let mut iface = NodeManifest::new(
            &id,
            NodeKind::SubTree,
            binder
                .ports
                .iter()
                .map(|&(p, t, _)| PortManifest::input(self.s.str(p), t, ""))
                .collect(),
        );
        // a numbered variant is the same skill with another body: more ports (an
        // achiever's or a repair's own part and step) or other subtrees in it
        if *n > 1 {
            iface.metadata.push(("variant_of".into(), base.clone()));
            iface.metadata.push((
                "description".into(),
                format!(
                    "skill {base}, body {n}: it differs from body 1 ({base}) in its ports or nodes (an achiever's or a repair's own part and step), so it is a tree of its own"
                ),
            ));
        }
        self.ifaces.push(iface);
        let sym = self.s.intern(&id);
        self.lifted.insert(code.clone(), sym);
        self.code = code;
        sym
    }

    /// Port names for a predicate's positions, fixed by its first use; the index of its
    /// shape in `cond_shapes`.
    fn cond_shape<'x>(
        &mut self,
        name: &str,
        arity: usize,
        arg: &impl Fn(usize) -> ArgStr<'x>,
        p: Option<&PrimInfo>,
    ) -> usize {
        let name_sym = self.s.intern(name);
        if let Some(&i) = self.cond_ports.get(&(name_sym, arity)) {
            return i;
        }
        let mut names: Vec<Sym> = Vec::with_capacity(arity);
        for j in 0..arity {
            let v = self.s.get(arg(j).text());
            let named = self
                .port_names
                .get(&(name_sym, arity))
                .and_then(|n| n.get(j).copied().flatten());
            let mut port = p
                .and_then(|p| p.params().iter().find(|[_, pv]| Some(*pv) == v))
                .map(|&[k, _]| k)
                .or(named)
                .unwrap_or_else(|| self.s.intern(&format!("arg{}", j + 1)));
            let base = port;
            let mut k = 2;
            while names.contains(&port) {
                let text = format!("{}_{k}", self.s.str(base));
                port = self.s.intern(&text);
                k += 1;
            }
            names.push(port);
        }
        let mut id = condition_id(name);
        if self
            .cond_ports
            .keys()
            .any(|&(n, ar)| n == name_sym && ar != arity)
        {
            id = format!("{id}_{arity}");
        }
        let sem = Literal {
            negated: false,
            name: name.into(),
            args: names
                .iter()
                .map(|&n| Arg::Var(self.s.str(n).into()))
                .collect(),
        };
        let mut m = NodeManifest::new(
            &id,
            NodeKind::Condition,
            names
                .iter()
                .map(|&n| PortManifest::input(self.s.str(n), types::STRING, ""))
                .collect(),
        );
        m.semantics = Some(Semantics::Cnf(Cnf(vec![Clause(vec![sem])])));
        let id_sym = self.s.intern(&id);
        self.flag(id_sym, CONDITION);
        self.cond_models.insert(id, m);
        self.cond_shapes.push((id_sym, names));
        let i = self.cond_shapes.len() - 1;
        self.cond_ports.insert((name_sym, arity), i);
        i
    }

    /// A condition leaf `name(args)` (under an Inverter when negated).
    fn cond_leaf<'x>(
        &mut self,
        negated: bool,
        name: &str,
        arity: usize,
        arg: impl Fn(usize) -> ArgStr<'x>,
        p: Option<&PrimInfo>,
    ) -> NodeRef {
        let shape = self.cond_shape(name, arity, &arg, p);
        let (id, ports) = &self.cond_shapes[shape];
        let s = &mut self.s;
        let attrs = ports.iter().enumerate().map(|(j, &port)| {
            let v = match arg(j) {
                ArgStr::Const(c) => s.intern(c),
                ArgStr::Var(v) => s.intern(&format!("{{{v}}}")),
            };
            (port, v)
        });
        let n = self.a.node(*id, attrs, &[]);
        if negated {
            self.a.node(self.k.inverter, [], &[n])
        } else {
            n
        }
    }

    fn literal_node(&mut self, lit: &Literal, p: Option<&PrimInfo>) -> NodeRef {
        self.cond_leaf(
            lit.negated,
            &lit.name,
            lit.args.len(),
            |j| ArgStr::of(&lit.args[j]),
            p,
        )
    }

    fn clause_node(&mut self, c: &Clause, p: Option<&PrimInfo>) -> NodeRef {
        if c.0.len() == 1 {
            self.literal_node(&c.0[0], p)
        } else {
            let kids: Vec<NodeRef> = c.0.iter().map(|l| self.literal_node(l, p)).collect();
            self.a.node(self.k.fallback, [], &kids)
        }
    }

    fn cnf_node(&mut self, cnf: &Cnf, p: Option<&PrimInfo>) -> Option<NodeRef> {
        match cnf.0.len() {
            0 => None,
            1 => Some(self.clause_node(&cnf.0[0], p)),
            _ => {
                let kids: Vec<NodeRef> = cnf.0.iter().map(|c| self.clause_node(c, p)).collect();
                Some(self.a.node(self.k.sequence, [], &kids))
            }
        }
    }

    fn action_node(&mut self, info: &PrimInfo) -> NodeRef {
        let m = self
            .action_models
            .entry(info.action())
            .or_insert(ActionModel {
                ports: Vec::new(),
                uses: 0,
                writes: Vec::new(),
            });
        m.uses += 1;
        for &w in info.writes() {
            if !m.writes.contains(&w) {
                m.writes.push(w);
            }
        }
        for &[k, _] in info.params() {
            m.count(k, types::STRING);
        }
        for &[k, _] in info.poses() {
            m.count(k, types::POSE);
        }
        self.flag(info.action(), ACTION);
        self.a.node(
            info.action(),
            info.params()
                .iter()
                .chain(info.poses())
                .map(|&[k, v]| (k, v)),
            &[],
        )
    }

    /// An achiever for one literal of a clause that the state does not guarantee.
    fn achiever(
        &self,
        lit: &Literal,
        needer: &PlannedPrimitive,
        at: Option<usize>,
        visiting: &[Option<usize>],
    ) -> Option<(Cow<'a, PlannedPrimitive>, Option<usize>)> {
        let atom = self.literal_atom(lit)?;
        let index = if lit.negated {
            &self.deleters
        } else {
            &self.adders
        };
        if let Some(cands) = atom.map(|a| index.get(a)) {
            // `cands` is ascending (indices pushed in plan order): search from where `at`
            // would go, so that an atom many primitives add costs no scan
            let ok = |j: &&u32| !visiting.contains(&Some(**j as usize));
            let split = at.map_or(0, |i| cands.partition_point(|&j| (j as usize) < i));
            let before = at.and_then(|_| cands[..split].iter().rev().find(ok));
            let after = cands[split..]
                .iter()
                .filter(ok)
                .find(|&&j| at.is_none_or(|i| j as usize > i));
            if let Some(&j) = before.or(after) {
                let j = j as usize;
                return Some((Cow::Borrowed(&self.plan.primitives[j]), Some(j)));
            }
        }
        if lit.negated {
            return None;
        }
        for t in &self.policy.achievers {
            if visiting.contains(&None) {
                break;
            }
            for a in &t.add {
                if a.negated || a.name != lit.name || a.args.len() != lit.args.len() {
                    continue;
                }
                let mut b = Bindings::new();
                let mut ok = true;
                for (x, v) in a.args.iter().zip(&lit.args) {
                    // `lit` is ground (`literal_atom` said so)
                    let Arg::Const(v) = v else {
                        return None;
                    };
                    match x {
                        Arg::Const(c) => ok &= c == v,
                        Arg::Var(name) => {
                            if let Some(prev) = b.insert(name.to_string(), v.to_string()) {
                                ok &= prev == *v;
                            }
                        }
                    }
                }
                if !ok {
                    continue;
                }
                for v in &t.params {
                    if !b.contains_key(v) {
                        if let Some(x) = needer.params.get(v.as_str()) {
                            b.insert(v.clone(), x.to_string());
                        } else if v == "arm" {
                            b.insert(v.clone(), needer.arm.to_string());
                        }
                    }
                }
                return Some((Cow::Owned(t.ground(&b, &needer.arm)), None));
            }
        }
        None
    }

    /// The primitive-scoped repairs of `p` that are (or, with `retries == false`, are
    /// not) retries of the whole PPA subtree.
    fn primitive_repairs(&self, p: &PlannedPrimitive, retries: bool) -> Vec<&'a PrecompiledRepair> {
        self.policy
            .repairs
            .iter()
            .filter(|r| scoped_to_primitive(r, &p.name) && params_match(&r.when, p))
            .filter(|r| {
                matches!(
                    r.kind,
                    RepairKind::Retry { .. } | RepairKind::RetryPickUpSegment { .. }
                ) == retries
            })
            .collect()
    }

    #[allow(clippy::too_many_arguments)]
    fn ppa(
        &mut self,
        p: &PlannedPrimitive,
        at: Option<usize>,
        depth: usize,
        in_scope: bool,
        top: bool,
        visiting: &mut Vec<Option<usize>>,
    ) -> Result<NodeRef, BtError> {
        let info = self.info(p, at);
        let (pre, post) = (p.pre(), p.post());
        let mut seq = Vec::with_capacity(pre.0.len() + 2);
        for c in &pre.0 {
            let base = self.clause_node(c, Some(&info));
            let perceived =
                c.0.iter()
                    .any(|l| self.policy.perceived.iter().any(|p| *p == l.name));
            // an achiever's own preconditions are judged in a state we do not know (the
            // one where its effect is missing), so below the first level only decision
            // points are expanded
            let want = perceived || (depth == 0 && (in_scope || !self.guaranteed(c)));
            let mut node = base;
            if want && depth < MAX_BACKCHAIN {
                let found = c.0.iter().find_map(|l| self.achiever(l, p, at, visiting));
                if let Some((ach, j)) = found {
                    visiting.push(j);
                    let sub = self.ppa(&ach, j, depth + 1, false, false, visiting)?;
                    visiting.pop();
                    // the achiever's PPA already starts by checking the clause
                    let merged = self.a.id(sub) == self.k.fallback
                        && self
                            .a
                            .kids(sub)
                            .first()
                            .is_some_and(|&f| self.a.same(f, node));
                    // inside a retry scope the state may be perturbed: the clause is
                    // checked again after its achiever (a cause that persists makes the
                    // check fail, so the retry or the ladder takes over, instead of the
                    // action running on a precondition that does not hold)
                    let sub = if in_scope && depth == 0 {
                        self.recheck(sub, merged, base)
                    } else {
                        sub
                    };
                    node = if merged {
                        sub
                    } else {
                        self.a.node(self.k.fallback, [], &[node, sub])
                    };
                }
            }
            seq.push(node);
        }
        let mut act = self.action_node(&info);
        if top {
            let reps = self.primitive_repairs(p, false);
            if !reps.is_empty() {
                let ctx = Ctx::of(&[p]);
                for r in reps {
                    act = self.wrap(r, act, &ctx)?;
                }
            }
        }
        seq.push(act);
        if let Some(vi) = self
            .policy
            .verifiers
            .iter()
            .position(|v| v.primitive == p.name)
            && !post.0.is_empty()
        {
            let id = match self.verifier_ids[vi] {
                Some(x) => x,
                None => {
                    let x = self
                        .s
                        .intern(&camel_id(&self.policy.verifiers[vi].condition));
                    self.verifier_ids[vi] = Some(x);
                    x
                }
            };
            let mut ports: Vec<(Sym, Sym)> = Vec::new();
            for c in &post.0 {
                for l in &c.0 {
                    for a in &l.args {
                        if let Arg::Const(x) = a
                            && let Some(x) = self.s.get(x)
                            && let Some(&[k, _]) = info.params().iter().find(|[_, pv]| *pv == x)
                            && !ports.iter().any(|(pk, _)| *pk == k)
                        {
                            ports.push((k, x));
                        }
                    }
                }
            }
            let s = &self.s;
            ports.sort_by(|a, b| (s.str(a.0), s.str(a.1)).cmp(&(s.str(b.0), s.str(b.1))));
            self.verifier_models
                .entry(id)
                .or_default()
                .extend(ports.iter().map(|&(k, _)| k));
            self.flag(id, VERIFIER);
            seq.push(self.a.node(id, ports, &[]));
        }
        let named = [(self.k.name, info.name())];
        let mut node = match self.cnf_node(&post, Some(&info)) {
            Some(post) => {
                let body = self.a.node(self.k.sequence, [], &seq);
                self.a.node(self.k.fallback, named, &[post, body])
            }
            None => self.a.node(self.k.sequence, named, &seq),
        };
        if top {
            let reps = self.primitive_repairs(p, true);
            if !reps.is_empty() {
                let ctx = Ctx::of(&[p]);
                for r in reps {
                    node = self.wrap(r, node, &ctx)?;
                }
            }
        }
        Ok(node)
    }

    /// The achiever subtree `sub` followed by the clause `cond` checked again: for a
    /// `merged` `Fallback(cond, Sequence(...))`, `Fallback(cond, Sequence(..., cond))`;
    /// else `Sequence(sub, cond)`.
    fn recheck(&mut self, sub: NodeRef, merged: bool, cond: NodeRef) -> NodeRef {
        if merged {
            let kids = self.a.kids(sub).to_vec();
            let attrs = self.a.attrs(sub).to_vec();
            if let [first, body] = kids[..] {
                let mut steps = if self.a.id(body) == self.k.sequence {
                    self.a.kids(body).to_vec()
                } else {
                    vec![body]
                };
                steps.push(cond);
                let seq = self.a.node(self.k.sequence, [], &steps);
                return self.a.node(self.k.fallback, attrs, &[first, seq]);
            }
        }
        self.a.node(self.k.sequence, [], &[sub, cond])
    }

    /// A custom helper leaf with one port (registers the helper).
    fn helper(&mut self, id: &'static str, port: Sym, value: &str) -> NodeRef {
        self.helpers.insert(id);
        let id = self.s.intern(id);
        self.flag(id, HELPER);
        let value = self.s.intern(value);
        self.a.node(id, [(port, value)], &[])
    }

    /// The text of a repair's count.
    fn count(&mut self, n: u32) -> Sym {
        match self.counts.get(&n) {
            Some(&x) => x,
            None => {
                let x = self.s.intern(&(n as i64).to_string());
                self.counts.insert(n, x);
                x
            }
        }
    }

    fn wrap(&mut self, r: &PrecompiledRepair, x: NodeRef, ctx: &Ctx) -> Result<NodeRef, BtError> {
        let where_ = || match &r.scope {
            RepairScope::Skill(s) => format!("skill `{s}`"),
            RepairScope::Primitive(p) => format!("primitive `{p}`"),
        };
        let need = |v: Option<&str>, what: &str| {
            v.map(str::to_string).ok_or_else(|| BtError::Synthesis {
                message: format!(
                    "repair `{}` on {} needs a `{what}` parameter",
                    r.label,
                    where_()
                ),
            })
        };
        let k = &self.k;
        let (name, num_attempts, num_cycles) = (k.name, k.num_attempts, k.num_cycles);
        let label = self.s.intern(&r.label);
        Ok(match r.kind {
            RepairKind::Retry { attempts } | RepairKind::RetryPickUpSegment { attempts } => {
                let n = self.count(attempts);
                self.a
                    .node(self.k.retry, [(name, label), (num_attempts, n)], &[x])
            }
            RepairKind::MoveCameraAndRetry { attempts } => {
                let station = need(ctx.station.or(ctx.part), "station")?;
                let cam = self.helper(MOVE_CAMERA, self.k.station, &station);
                let again = self.a.node(self.k.sequence, [], &[cam, x]);
                let n = self.count(attempts);
                let retry = self.a.node(self.k.retry, [(num_attempts, n)], &[again]);
                self.a.node(self.k.fallback, [(name, label)], &[x, retry])
            }
            RepairKind::DetectNTimes { n } => {
                let part = need(ctx.part, "part")?;
                let record = self.helper(RECORD_DETECTION, self.k.part, &part);
                let keep = self.helper(KEEP_LEAST_ERROR, self.k.part, &part);
                let seq = self.a.node(self.k.sequence, [], &[x, record]);
                let once = self.a.node(self.k.force_success, [], &[seq]);
                let n = self.count(n);
                let rep = self.a.node(self.k.repeat, [(num_cycles, n)], &[once]);
                self.a.node(self.k.sequence, [(name, label)], &[rep, keep])
            }
            RepairKind::ResetDriverAndRetry { attempts } => {
                let arm = need(ctx.arm, "arm")?;
                let reset = self.helper(RESET_DRIVER, self.k.driver, &arm);
                let ff = self.a.node(self.k.force_failure, [], &[reset]);
                let fb = self.a.node(self.k.fallback, [], &[x, ff]);
                let n = self.count(attempts);
                self.a
                    .node(self.k.retry, [(name, label), (num_attempts, n)], &[fb])
            }
        })
    }
}

/// The parameter values a repair wrapper needs.
struct Ctx<'p> {
    station: Option<&'p str>,
    part: Option<&'p str>,
    arm: Option<&'p str>,
}

impl<'p> Ctx<'p> {
    fn of(prims: &[&'p PlannedPrimitive]) -> Ctx<'p> {
        let find = |k: &str| prims.iter().find_map(|p| p.params.get(k).map(Name::as_str));
        Ctx {
            station: find("station"),
            part: find("part"),
            arm: find("arm").or_else(|| {
                prims
                    .first()
                    .map(|p| p.arm.as_str())
                    .filter(|a| !a.is_empty())
            }),
        }
    }
}

fn params_match(when: &BTreeMap<String, String>, p: &PlannedPrimitive) -> bool {
    when.iter().all(|(k, v)| {
        p.params.get(k.as_str()).is_some_and(|x| x == v) || (k == "arm" && p.arm == *v)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::logic::{Atom, State, parse_clause};

    fn atom(name: &str, args: &[&str]) -> Atom {
        Atom {
            name: name.into(),
            args: args.iter().map(|&a| a.into()).collect(),
        }
    }

    fn prim(i: usize, add: Vec<Atom>, del: Vec<Atom>) -> PlannedPrimitive {
        PlannedPrimitive {
            index: i,
            step: 0,
            skill: "pickUp".into(),
            name: "grasp".into(),
            arm: "left".into(),
            params: [("part".into(), smol_str::format_smolstr!("p{i}"))]
                .into_iter()
                .collect(),
            poses: [("grasp".into(), nalgebra::Isometry3::identity())]
                .into_iter()
                .collect(),
            formulas: Formulas::ground(Cnf::default(), Cnf::default(), add, del),
            computes: Vec::new(),
        }
    }

    fn plan() -> TaskPlan {
        TaskPlan {
            mission: "m".into(),
            tasks: Vec::new(),
            primitives: vec![
                prim(
                    0,
                    vec![atom("in-hand", &["p0", "left"])],
                    vec![atom("free", &["left"])],
                ),
                prim(
                    1,
                    vec![atom("free", &["left"])],
                    vec![atom("in-hand", &["p0", "left"])],
                ),
                prim(2, vec![atom("at", &["p0", "t"])], vec![]),
            ],
            initial: State([atom("free", &["left"]), atom("at", &["p1", "s"])].into()),
            goal: Vec::new(),
        }
    }

    /// The atom-id state answers every clause as `State::clause` does on the plain state,
    /// before and after each primitive's effects.
    #[test]
    fn interned_state_agrees_with_the_plain_state() {
        let plan = plan();
        let policy = RepairPolicy::default();
        let mut s = Synth::new(&plan, &policy).unwrap();
        let clauses: Vec<Clause> = [
            "free(left)",
            "!free(left)",
            "in-hand(p0, left)",
            "!in-hand(p0, left) | at(p0, t)",
            "at(p1, s)",
            "at(p1, nowhere)",
            "!unknown(x)",
            "unknown(x) | free(left)",
            "at(?p, s) | free(left)",
            "free(left) | at(?p, s)",
        ]
        .iter()
        .map(|c| parse_clause(c).unwrap())
        .collect();
        let mut state = plan.initial.clone();
        for i in 0..=plan.primitives.len() {
            for c in &clauses {
                assert_eq!(
                    s.guaranteed(c),
                    state.clause(c, &Bindings::new()) == Some(true),
                    "{c} before primitive {i}"
                );
            }
            let Some(p) = plan.primitives.get(i) else {
                break;
            };
            let (del, add) = s.effects(i);
            let (del, add) = (del.to_vec(), add.to_vec());
            for a in del {
                s.state[a as usize] = false;
            }
            for a in add {
                s.state[a as usize] = true;
            }
            for a in &p.del() {
                state.remove(a);
            }
            for a in p.add() {
                state.add(a);
            }
        }
        // adders and deleters index the plan's effects
        let added = s.literal_atom(&parse_clause("free(left)").unwrap().0[0]);
        let free = added.flatten().unwrap();
        assert_eq!(s.adders.get(free), [1]);
        assert_eq!(s.deleters.get(free), [0]);
    }

    /// The cached primitive info is `primitive_ports`, interned.
    #[test]
    fn primitive_info_is_primitive_ports() {
        let plan = plan();
        let policy = RepairPolicy::default();
        let mut s = Synth::new(&plan, &policy).unwrap();
        for (i, p) in plan.primitives.iter().enumerate() {
            for _ in 0..2 {
                let info = s.info(p, Some(i));
                let (params, poses) = primitive_ports(p);
                let text = |l: &[[Sym; 2]]| -> PortList {
                    l.iter()
                        .map(|&[k, v]| (s.s.str(k).to_string(), s.s.str(v).to_string()))
                        .collect()
                };
                assert_eq!(text(info.params()), params);
                assert_eq!(text(info.poses()), poses);
                assert_eq!(s.s.str(info.action()), action_id(&p.name));
                assert_eq!(s.s.str(info.name()), p.name);
            }
        }
    }

    /// A primitive's info reads back the name, action, pairs and writes it was made of,
    /// whatever their numbers.
    #[test]
    fn primitive_info_reads_back_its_parts() {
        for (np, nq, nw) in [(0, 0, 0), (1, 0, 2), (3, 2, 1), (0, 4, 0)] {
            let params: Vec<[Sym; 2]> = (0..np).map(|i| [10 + i, 20 + i]).collect();
            let poses: Vec<[Sym; 2]> = (0..nq).map(|i| [30 + i, 40 + i]).collect();
            let writes: Vec<Sym> = (0..nw).map(|i| 50 + i).collect();
            let info = PrimInfo::new(7, 8, &params, &poses, &writes);
            assert_eq!((info.name(), info.action()), (7, 8));
            assert_eq!(info.params(), &params[..]);
            assert_eq!(info.poses(), &poses[..]);
            assert_eq!(info.writes(), &writes[..]);
        }
    }
}
