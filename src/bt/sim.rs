//! A nominal simulated world: a symbolic state on which actions apply their primitive's
//! add and delete effects when their preconditions hold (and fail otherwise), and
//! conditions read the state. Deterministic. Faults are injected through [`FaultHook`]s
//! consulted before each action and after each condition.
//!
//! Built for many runs of one plan (Monte Carlo): a [`SimModel`] compiles the plan's
//! primitives and the conditions' semantics once over an interned numbering
//! ([`super::simstate`]), so a tick tests and flips bits of a [`SimState`] and reuses
//! its port buffer instead of searching and cloning string atoms.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::sync::Arc;

use crate::fxhash::FxHashMap;
use crate::htn::plan::{PlannedPrimitive, TaskPlan};
use crate::logic::{Atom, Bindings, Cnf, Name, State};

use super::engine::{Ports, Status, World};
use super::manifest::{NodeKind, NodeManifest, PortDirection, Semantics, port_name};
use super::model::BehaviorTreeDoc;
pub use super::simstate::SimState;
use super::simstate::{CCnf, Interner};
use super::synth::{
    ActionTemplate, KEEP_LEAST_ERROR, MOVE_CAMERA, RECORD_DETECTION, RESET_DRIVER, RepairPolicy,
    action_id, add_arm_port,
};

/// What a fault hook does to an action about to run.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum Fault {
    /// Run nominally.
    #[default]
    None,
    /// The action reports FAILURE without touching the state (an action-node failure).
    Fail,
    /// The action reports RUNNING this tick (it will be ticked again).
    Running,
    /// The state changes (`del`, then `add`), then the action runs nominally unless
    /// `fail` (e.g. a grasp that closes on nothing: succeeds, but `in-hand` is missing).
    Perturb {
        add: Vec<Atom>,
        del: Vec<Atom>,
        fail: bool,
        /// Skip the action's own effects (it "succeeds" without effect).
        skip_effects: bool,
    },
}

/// A fault-injection hook (the contingency engine's entry point).
pub trait FaultHook {
    /// Called before each action with its resolved ports.
    fn before_action(
        &mut self,
        action: &str,
        ports: &[(String, String)],
        state: &SimState,
    ) -> Fault {
        let _ = (action, ports, state);
        Fault::None
    }
    /// Whether [`FaultHook::observe_condition`] wants to see this condition with this
    /// value (a cheap filter: the world resolves ports only for hooks that watch).
    fn watches_condition(&self, condition: &str, value: bool) -> bool {
        let _ = (condition, value);
        true
    }
    /// Called after each condition; may change what the condition reports.
    fn observe_condition(
        &mut self,
        condition: &str,
        ports: &[(String, String)],
        value: bool,
    ) -> bool {
        let _ = (condition, ports);
        value
    }
}

/// One executed leaf, for tests and reports.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SimEvent {
    pub node: String,
    pub ports: Vec<(String, String)>,
    pub status: Status,
    /// Why it failed (`precondition in-hand(pB, right)`, `injected fault`, ...).
    pub reason: Option<String>,
}

/// The nominal world.
pub struct SimWorld {
    pub state: SimState,
    /// Every leaf ticked, in order.
    pub log: Vec<SimEvent>,
    /// Conditions are logged only when this is on (they are many).
    pub log_conditions: bool,
    /// Events are logged only when this is on (the default); [`SimWorld::recorded`]
    /// counts them either way (a Monte Carlo trial needs only the count).
    pub keep_log: bool,
    /// Events recorded (equal to `log.len()` while `keep_log` is on).
    pub recorded: usize,
    hooks: Vec<Box<dyn FaultHook>>,
    model: Arc<SimModel>,
    last_post: Option<LastPost>,
    detections: BTreeMap<String, u32>,
    /// Times each helper (MoveCamera, ResetDriver, ...) ran.
    pub helper_runs: BTreeMap<String, u32>,
    /// Check the world's physical invariants after every action ([`invariant_violations`]),
    /// on by default.
    pub check_invariants: bool,
    /// The invariant violations found, each with the action after which it appeared
    /// (an engine fault: a world that stays physical has none).
    pub violations: Vec<String>,
    /// The current leaf's resolved ports (`ports[..len]`; the strings are reused).
    ports: Vec<(String, String)>,
    /// The key of the current action's primitive lookup (reused).
    key: String,
}

/// The postcondition the last action promised (what `VerifyGrasp`-style nodes check).
enum LastPost {
    Primitive(usize),
    Owned(CCnf),
}

/// The key port names of an action ID, and the primitives each key value selects.
/// (Key values are joined by `KEY_SEP` into one string.)
type ActionIndex = (Vec<String>, FxHashMap<String, Vec<usize>>);

const KEY_SEP: char = '\u{1f}';

fn join_key<'a>(k: &mut String, values: impl Iterator<Item = &'a str>) {
    k.clear();
    for (i, v) in values.enumerate() {
        if i > 0 {
            k.push(KEY_SEP);
        }
        k.push_str(v);
    }
}

fn port<'a>(ports: &'a [(String, String)], k: &str) -> Option<&'a str> {
    ports
        .iter()
        .find(|(pk, _)| pk == k)
        .map(|(_, v)| v.as_str())
}

/// No variables: primitives are ground.
fn unbound(_: &str) -> Option<&'static str> {
    None
}

/// A primitive compiled over the plan's numbering.
struct Compiled {
    pre: CCnf,
    post: CCnf,
    add: Vec<u32>,
    del: Vec<u32>,
}

/// A condition's compiled semantics.
enum Condition {
    Cnf(CCnf),
    PostOfLastAction,
}

/// What an action ID with its ports acts as.
enum Found {
    /// A plan primitive; `holds`: its precondition holds (else it is the first candidate,
    /// whose precondition fails).
    Primitive { index: usize, holds: bool },
    /// An achiever template grounded by the ports.
    Template(Box<PlannedPrimitive>),
}

/// Where a model reads the preconditions it quotes: a shared plan, or its own copy
/// (for a caller holding the plan by reference, a copy of the preconditions is much
/// less than a copy of the plan).
enum Pres {
    Shared(Arc<TaskPlan>),
    Copied(Vec<Cnf>),
}

impl Pres {
    fn get(&self, i: usize) -> std::borrow::Cow<'_, Cnf> {
        match self {
            Pres::Shared(plan) => std::borrow::Cow::Owned(plan.primitives[i].pre()),
            Pres::Copied(v) => std::borrow::Cow::Borrowed(&v[i]),
        }
    }
}

/// What a simulated world acts as, built once per plan and shared by every world (and
/// every Monte Carlo trial) that runs it: the plan's primitives indexed by action ID and
/// key ports and compiled over the plan's numbering, the policy's achiever templates,
/// the conditions' compiled semantics, and the initial state's atoms.
pub struct SimModel {
    /// Each primitive's precondition as written, for failure reasons.
    pres: Pres,
    compiled: Vec<Compiled>,
    /// action ID -> (key port names, key -> primitive indices)
    actions: FxHashMap<String, ActionIndex>,
    templates: HashMap<String, ActionTemplate>,
    conditions: FxHashMap<String, Condition>,
    interner: Arc<Interner>,
    initial: Vec<u32>,
    /// action ID -> the ports it writes (output and inout ports of its model): the
    /// world writes each the value it computes, which in simulation is the planned one.
    writes: FxHashMap<String, Vec<String>>,
}

impl SimModel {
    /// The model of `plan`, keeping a copy of its preconditions.
    pub fn new(plan: &TaskPlan, doc: &BehaviorTreeDoc, policy: &RepairPolicy) -> SimModel {
        SimModel::with_manifests(plan, &doc.models, policy)
    }

    /// [`SimModel::new`] from the document's node manifests alone (what it reads of the
    /// document), which a staged synthesis has before its tree is made of nodes.
    pub fn with_manifests(
        plan: &TaskPlan,
        models: &[NodeManifest],
        policy: &RepairPolicy,
    ) -> SimModel {
        let pres = Pres::Copied(plan.primitives.iter().map(|p| p.pre()).collect());
        SimModel::build(plan, pres, models, policy)
    }

    /// [`SimModel::new`] over a plan already shared: kept for its preconditions instead
    /// of copying them.
    pub fn shared(plan: Arc<TaskPlan>, doc: &BehaviorTreeDoc, policy: &RepairPolicy) -> SimModel {
        let pres = Pres::Shared(plan.clone());
        SimModel::build(&plan, pres, &doc.models, policy)
    }

    fn build(
        plan: &TaskPlan,
        pres: Pres,
        models: &[NodeManifest],
        policy: &RepairPolicy,
    ) -> SimModel {
        let mut actions: FxHashMap<String, ActionIndex> = FxHashMap::default();
        // primitive name -> its action ID (made once per name)
        let mut ids: FxHashMap<&str, String> = FxHashMap::default();
        // param key -> its port name (made once per key)
        let mut port_names: FxHashMap<&str, String> = FxHashMap::default();
        for p in &plan.primitives {
            for k in p.params.keys() {
                port_names.entry(k).or_insert_with(|| port_name(k));
            }
        }
        let mut key = String::new();
        // `primitive_params(p)`, borrowed
        let mut params: Vec<(&str, &str)> = Vec::new();
        for (i, p) in plan.primitives.iter().enumerate() {
            params.clear();
            params.extend(
                p.params
                    .iter()
                    .map(|(k, v)| (port_names[k.as_str()].as_str(), v.as_str())),
            );
            add_arm_port(p, &mut params);
            let id = ids
                .entry(p.name.as_str())
                .or_insert_with(|| action_id(&p.name));
            let e = match actions.get_mut(id.as_str()) {
                Some(e) => e,
                None => actions.entry(id.clone()).or_insert_with(|| {
                    (
                        params.iter().map(|(k, _)| k.to_string()).collect(),
                        FxHashMap::default(),
                    )
                }),
            };
            join_key(
                &mut key,
                e.0.iter()
                    .map(|k| params.iter().find(|(pk, _)| pk == k).map_or("", |(_, v)| v)),
            );
            match e.1.get_mut(key.as_str()) {
                Some(v) => v.push(i),
                None => {
                    e.1.insert(key.clone(), vec![i]);
                }
            }
        }
        let mut interner = Interner::new();
        let initial = plan.initial.0.iter().map(|a| interner.atom(a)).collect();
        let compiled = plan
            .primitives
            .iter()
            .enumerate()
            .map(|(i, p)| Compiled {
                // a copied precondition is compiled as copied, not grounded again
                pre: interner.compile(&pres.get(i)),
                post: interner.compile(&p.post()),
                add: p.add().iter().map(|a| interner.atom(a)).collect(),
                del: p.del().iter().map(|a| interner.atom(a)).collect(),
            })
            .collect();
        let conditions = models
            .iter()
            .filter(|m| m.kind == NodeKind::Condition)
            .filter_map(|m| {
                let c = match m.semantics.as_ref()? {
                    Semantics::Cnf(cnf) => Condition::Cnf(interner.compile(cnf)),
                    Semantics::PostOfLastAction => Condition::PostOfLastAction,
                };
                Some((m.id.clone(), c))
            })
            .collect();
        SimModel {
            compiled,
            actions,
            templates: policy
                .achievers
                .iter()
                .map(|t| (action_id(&t.name), t.clone()))
                .collect(),
            conditions,
            interner: Arc::new(interner),
            initial,
            pres,
            writes: models
                .iter()
                .filter(|m| m.kind == NodeKind::Action)
                .map(|m| {
                    let w: Vec<String> = m
                        .ports
                        .iter()
                        .filter(|p| p.direction != PortDirection::Input)
                        .map(|p| p.name.clone())
                        .collect();
                    (m.id.clone(), w)
                })
                .filter(|(_, w)| !w.is_empty())
                .collect(),
        }
    }

    /// What action `id` with `ports` acts as: the first primitive of its key whose
    /// precondition holds in `state` (else the key's first), or an achiever template.
    /// `key` is a reused buffer.
    fn find(
        &self,
        state: &SimState,
        id: &str,
        ports: &[(String, String)],
        key: &mut String,
    ) -> Option<Found> {
        if let Some((keys, map)) = self.actions.get(id) {
            join_key(key, keys.iter().map(|k| port(ports, k).unwrap_or_default()));
            if let Some(cands) = map.get(key.as_str()) {
                let holds = cands
                    .iter()
                    .find(|&&i| state.cnf_holds(&self.compiled[i].pre, &unbound));
                let index = *holds.or(cands.first())?;
                return Some(Found::Primitive {
                    index,
                    holds: holds.is_some(),
                });
            }
        }
        let t = self.templates.get(id)?;
        let mut b = Bindings::new();
        for p in &t.params {
            if let Some(v) = port(ports, &port_name(p)) {
                b.insert(p.clone(), v.to_string());
            }
        }
        let arm = b.get("arm").cloned().unwrap_or_default();
        Some(Found::Template(Box::new(t.ground(&b, &arm))))
    }
}

impl SimWorld {
    /// The world at the plan's initial state, acting as the plan's primitives (and the
    /// policy's achiever templates), with the conditions of `doc`'s manifests.
    pub fn new(plan: &TaskPlan, doc: &BehaviorTreeDoc, policy: &RepairPolicy) -> SimWorld {
        SimWorld::at_start(Arc::new(SimModel::new(plan, doc, policy)))
    }

    /// [`SimWorld::new`] from the document's node manifests alone
    /// ([`SimModel::with_manifests`]).
    pub fn with_manifests(
        plan: &TaskPlan,
        models: &[NodeManifest],
        policy: &RepairPolicy,
    ) -> SimWorld {
        SimWorld::at_start(Arc::new(SimModel::with_manifests(plan, models, policy)))
    }

    /// A world over a shared model, starting in `state`.
    pub fn with_model(model: Arc<SimModel>, state: &State) -> SimWorld {
        let state = SimState::from_state(model.interner.clone(), state);
        SimWorld::starting(model, state)
    }

    /// A world over a shared model, at its plan's initial state (cheap: nothing is
    /// rebuilt or looked up).
    pub fn at_start(model: Arc<SimModel>) -> SimWorld {
        let state = SimState::with_atoms(model.interner.clone(), &model.initial);
        SimWorld::starting(model, state)
    }

    fn starting(model: Arc<SimModel>, mut state: SimState) -> SimWorld {
        // what `settle` and the invariant check ask after every action
        state.watch("in-hand");
        state.watch("gripper-empty");
        SimWorld {
            state,
            log: Vec::new(),
            log_conditions: false,
            keep_log: true,
            recorded: 0,
            hooks: Vec::new(),
            model,
            last_post: None,
            detections: BTreeMap::new(),
            helper_runs: BTreeMap::new(),
            check_invariants: true,
            violations: Vec::new(),
            ports: Vec::new(),
            key: String::new(),
        }
    }

    pub fn add_hook(&mut self, hook: Box<dyn FaultHook>) {
        self.hooks.push(hook);
    }

    /// Whether every atom holds.
    pub fn all_hold(&self, atoms: &[Atom]) -> bool {
        atoms.iter().all(|a| self.state.holds(a))
    }

    /// The attachments done (the `attached` atoms that hold), sorted.
    pub fn attachments_done(&self) -> Vec<String> {
        let mut done: Vec<String> = self
            .state
            .atoms_named("attached")
            .into_iter()
            .filter_map(|a| a.args.into_iter().next().map(String::from))
            .collect();
        done.sort();
        done
    }

    /// The actions that succeeded, in order (`DetectObject`, ...).
    pub fn succeeded_actions(&self) -> Vec<&str> {
        self.log
            .iter()
            .filter(|e| e.status == Status::Success && self.actions_known(&e.node))
            .map(|e| e.node.as_str())
            .collect()
    }

    fn actions_known(&self, id: &str) -> bool {
        self.model.actions.contains_key(id) || self.model.templates.contains_key(id)
    }

    /// Resolves the set ports into the reused buffer, sorted; returns it (taken out of
    /// the world, to be given back by [`SimWorld::give_back`]) and its length.
    fn take_ports(&mut self, ports: &Ports<'_>) -> (Vec<(String, String)>, usize) {
        let mut buf = std::mem::take(&mut self.ports);
        let mut n = 0;
        for (k, v) in ports.iter() {
            let Some(v) = v else { continue };
            match buf.get_mut(n) {
                Some((bk, bv)) => {
                    bk.clear();
                    bk.push_str(k);
                    bv.clear();
                    bv.push_str(v);
                }
                None => buf.push((k.to_string(), v.to_string())),
            }
            n += 1;
        }
        buf[..n].sort_unstable();
        (buf, n)
    }

    fn give_back(&mut self, buf: Vec<(String, String)>) {
        self.ports = buf;
    }

    fn record(
        &mut self,
        node: &str,
        ports: &[(String, String)],
        status: Status,
        reason: Option<String>,
    ) {
        self.recorded += 1;
        if self.keep_log {
            self.log.push(SimEvent {
                node: node.to_string(),
                ports: ports.to_vec(),
                status,
                reason,
            });
        }
    }

    fn helper(&mut self, id: &str, ports: &[(String, String)]) -> Option<Status> {
        let get = |k: &str| port(ports, k).map(str::to_string);
        let s = match id {
            MOVE_CAMERA => {
                if let Some(st) = get("station") {
                    self.state.add(&Atom {
                        name: "camera-aimed".into(),
                        args: vec![st.into()],
                    });
                }
                Status::Success
            }
            RESET_DRIVER => Status::Success,
            RECORD_DETECTION => {
                *self
                    .detections
                    .entry(get("part").unwrap_or_default())
                    .or_default() += 1;
                Status::Success
            }
            KEEP_LEAST_ERROR => {
                if self
                    .detections
                    .remove(port(ports, "part").unwrap_or_default())
                    .unwrap_or(0)
                    > 0
                {
                    Status::Success
                } else {
                    Status::Failure
                }
            }
            _ => return None,
        };
        *self.helper_runs.entry(id.to_string()).or_default() += 1;
        Some(s)
    }

    /// Ticks action `id` with its resolved ports.
    fn act(&mut self, id: &str, ports: &[(String, String)]) -> Status {
        let mut fault = Fault::None;
        for h in &mut self.hooks {
            fault = h.before_action(id, ports, &self.state);
            if fault != Fault::None {
                break;
            }
        }
        let mut skip_effects = false;
        match fault {
            Fault::None => {}
            Fault::Fail => {
                self.record(id, ports, Status::Failure, Some("injected fault".into()));
                return Status::Failure;
            }
            Fault::Running => {
                self.record(id, ports, Status::Running, None);
                return Status::Running;
            }
            Fault::Perturb {
                add,
                del,
                fail,
                skip_effects: skip,
            } => {
                for a in &del {
                    self.state.remove(a);
                }
                for a in &add {
                    self.state.add(a);
                }
                if fail {
                    self.record(id, ports, Status::Failure, Some("injected fault".into()));
                    return Status::Failure;
                }
                skip_effects = skip;
            }
        }
        if let Some(s) = self.helper(id, ports) {
            self.record(id, ports, s, None);
            return s;
        }
        let failed = match self.model.find(&self.state, id, ports, &mut self.key) {
            None => Some("unknown action".to_string()),
            Some(Found::Primitive { index, holds }) => {
                let model = &*self.model;
                let c = &model.compiled[index];
                if holds {
                    if !skip_effects {
                        for &a in &c.del {
                            self.state.set(a, false);
                        }
                        for &a in &c.add {
                            self.state.set(a, true);
                        }
                    }
                    self.last_post = Some(LastPost::Primitive(index));
                    None
                } else {
                    let k = self.state.first_failing(&c.pre, &unbound);
                    Some(precondition(&model.pres.get(index), k))
                }
            }
            Some(Found::Template(p)) => {
                let p_pre = p.pre();
                let pre = self.state.compile(&p_pre);
                if self.state.cnf_holds(&pre, &unbound) {
                    if !skip_effects {
                        for a in &p.del() {
                            self.state.remove(a);
                        }
                        for a in &p.add() {
                            self.state.add(a);
                        }
                    }
                    self.last_post = Some(LastPost::Owned(self.state.compile(&p.post())));
                    None
                } else {
                    let k = self.state.first_failing(&pre, &unbound);
                    Some(precondition(&p_pre, k))
                }
            }
        };
        match failed {
            Some(reason) => {
                self.record(id, ports, Status::Failure, Some(reason));
                Status::Failure
            }
            None => {
                self.record(id, ports, Status::Success, None);
                Status::Success
            }
        }
    }
}

/// The world's physics after an action: an open gripper holds nothing, whatever the
/// action's effects named (a release written for one part that finds another in the
/// hand drops that one: it is no longer held, its pose is no longer known, and it must
/// be detected again).
fn settle(state: &mut SimState) {
    let empty: Vec<Name> = state
        .atoms_named("gripper-empty")
        .into_iter()
        .filter_map(|a| a.args.into_iter().next())
        .collect();
    if empty.is_empty() {
        return;
    }
    for a in state.atoms_named("in-hand") {
        if let [p, arm] = &a.args[..]
            && empty.contains(arm)
        {
            state.remove(&a);
            for name in ["pose-known", "detected"] {
                state.remove(&Atom {
                    name: name.into(),
                    args: vec![p.clone()],
                });
            }
        }
    }
}

/// The physical invariants of the simulated world that `state` breaks, as sentences:
///
/// - a gripper holds at most one part (`in-hand(?p, ?arm)` for one `?p` per arm);
/// - `in-hand(?p, ?arm)` and `gripper-empty(?arm)` exclude each other;
/// - a part is in one place: in one hand at most, not in a hand and at a station, at
///   one station at most, not in the assembly and at a station;
/// - attached parts move together: a part in the assembly is in no hand unless the
///   step that holds it is under way (`in-hand` of an `in-assembly` part is allowed
///   only with `must-hold` or while it is being fastened, so it is not checked), and
///   no part of the assembly lies at a station.
///
/// A part whose pose is unknown cannot be grasped: that is a precondition of the
/// grasp (an action failure), not an invariant.
pub fn invariant_violations(state: &SimState) -> Vec<String> {
    let atoms: Vec<crate::logic::Atom> = INVARIANT_PREDICATES
        .iter()
        .flat_map(|p| state.atoms_named(p))
        .collect();
    violations_of(&atoms)
}

/// The predicates the invariants are about.
const INVARIANT_PREDICATES: [&str; 4] = ["in-hand", "gripper-empty", "at-station", "in-assembly"];

/// [`invariant_violations`] after an action that changed the atoms `changed` (either
/// way): the arms and parts those atoms name are the only ones the action can have put
/// in a new violation. An arm's parts in hand are read from the state's `in-hand`
/// atoms that hold, which a simulated world keeps in a set ([`SimState::watch`]), so
/// the check costs the action's changes and what the hands hold, not the world's size
/// (the whole check after every action made a run quadratic in the parts).
pub fn invariant_violations_around(
    state: &SimState,
    changed: &[crate::logic::Atom],
) -> Vec<String> {
    let mut arms: BTreeSet<&str> = BTreeSet::new();
    let mut parts: BTreeSet<&str> = BTreeSet::new();
    for a in changed {
        match (a.name.as_str(), &a.args[..]) {
            ("in-hand", [p, arm]) => {
                arms.insert(arm);
                parts.insert(p);
            }
            ("gripper-empty", [arm]) => {
                arms.insert(arm);
            }
            ("at-station", [p, _]) | ("in-assembly", [p]) => {
                parts.insert(p);
            }
            _ => {}
        }
    }
    let mut out = Vec::new();
    let in_hand = if arms.is_empty() {
        Vec::new()
    } else {
        state.atoms_named("in-hand")
    };
    for arm in arms {
        let ps: Vec<&str> = in_hand
            .iter()
            .filter_map(|a| match &a.args[..] {
                [p, a] if a == arm => Some(p.as_str()),
                _ => None,
            })
            .collect();
        if ps.len() > 1 {
            out.push(format!(
                "gripper `{arm}` holds {} parts at once ({})",
                ps.len(),
                ps.join(", ")
            ));
        }
        let empty = crate::logic::Atom {
            name: "gripper-empty".into(),
            args: vec![arm.into()],
        };
        if let Some(p) = ps.first()
            && state.holds(&empty)
        {
            out.push(format!(
                "in-hand({p}, {arm}) and gripper-empty({arm}) both hold"
            ));
        }
    }
    let atoms: Vec<crate::logic::Atom> = parts
        .iter()
        .flat_map(|c| state.atoms_mentioning(c))
        .filter(|a| {
            matches!(a.name.as_str(), "in-hand" | "at-station" | "in-assembly")
                && a.args.first().is_some_and(|p| parts.contains(p.as_str()))
        })
        .collect();
    // the part checks only: the arms' were made above
    out.extend(
        violations_of(&atoms)
            .into_iter()
            .filter(|v| !v.starts_with("gripper ") && !v.starts_with("in-hand(")),
    );
    out
}

/// The violations among `atoms` (the invariant predicates' atoms that hold).
fn violations_of(atoms: &[crate::logic::Atom]) -> Vec<String> {
    let named = |n: &'static str| atoms.iter().filter(move |a| a.name == n);
    let mut out = Vec::new();
    let in_hand: Vec<&crate::logic::Atom> = named("in-hand").collect();
    let mut by_arm: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    let mut by_part: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    for a in &in_hand {
        if let [p, arm] = &a.args[..] {
            by_arm.entry(arm).or_default().push(p);
            by_part.entry(p).or_default().push(arm);
        }
    }
    for (arm, parts) in &by_arm {
        if parts.len() > 1 {
            out.push(format!(
                "gripper `{arm}` holds {} parts at once ({})",
                parts.len(),
                parts.join(", ")
            ));
        }
        for e in named("gripper-empty") {
            if e.args.first().map(smol_str::SmolStr::as_str) == Some(*arm) {
                out.push(format!(
                    "in-hand({}, {arm}) and gripper-empty({arm}) both hold",
                    parts[0]
                ));
            }
        }
    }
    for (part, arms) in &by_part {
        if arms.len() > 1 {
            out.push(format!(
                "part `{part}` is in two hands ({})",
                arms.join(", ")
            ));
        }
    }
    let mut stations: BTreeMap<Name, Vec<Name>> = BTreeMap::new();
    for a in named("at-station") {
        if let [p, st] = &a.args[..] {
            stations.entry(p.clone()).or_default().push(st.clone());
        }
    }
    for (part, sts) in &stations {
        if sts.len() > 1 {
            out.push(format!(
                "part `{part}` is at {} stations ({})",
                sts.len(),
                sts.join(", ")
            ));
        }
        if let Some(arms) = by_part.get(part.as_str()) {
            out.push(format!(
                "part `{part}` is both in hand ({}) and at station {}",
                arms.join(", "),
                sts[0]
            ));
        }
    }
    for a in named("in-assembly") {
        if let Some(p) = a.args.first()
            && let Some(sts) = stations.get(p)
        {
            out.push(format!(
                "part `{p}` is both in the assembly and at station {}",
                sts[0]
            ));
        }
    }
    out
}

/// `precondition CLAUSE`: why an action failed (clause `k` of `pre` does not hold).
fn precondition(pre: &crate::logic::Cnf, k: Option<usize>) -> String {
    let failed = k
        .and_then(|k| pre.0.get(k))
        .map(|c| c.to_string())
        .unwrap_or_default();
    format!("precondition {failed}")
}

impl World for SimWorld {
    fn tick_action(&mut self, id: &str, ports: &mut Ports<'_>) -> Status {
        let (buf, n) = self.take_ports(ports);
        if self.check_invariants {
            self.state.mark_changes();
        }
        let s = self.act(id, &buf[..n]);
        if s == Status::Success
            && let Some(w) = self.model.writes.get(id)
        {
            // the computed value goes to the blackboard, where the nodes after it read it
            for port in w {
                if let Some((_, v)) = buf[..n].iter().find(|(k, _)| k == port) {
                    ports.set(port, v);
                }
            }
        }
        settle(&mut self.state);
        if self.check_invariants {
            let changed = self.state.changes_since_mark();
            for v in invariant_violations_around(&self.state, &changed) {
                let args: Vec<String> = buf[..n].iter().map(|(k, v)| format!("{k}={v}")).collect();
                self.violations
                    .push(format!("after {id}({}): {v}", args.join(", ")));
            }
        }
        self.give_back(buf);
        s
    }

    fn check_condition(&mut self, id: &str, ports: &Ports<'_>) -> bool {
        let model = &*self.model;
        let mut value = match model.conditions.get(id) {
            Some(Condition::Cnf(cnf)) => {
                let lookup = |k: &str| ports.get(k);
                self.state.cnf_holds(cnf, &lookup)
            }
            Some(Condition::PostOfLastAction) => {
                let post = match &self.last_post {
                    Some(LastPost::Primitive(i)) => Some(&model.compiled[*i].post),
                    Some(LastPost::Owned(c)) => Some(c),
                    None => None,
                };
                post.is_some_and(|c| self.state.cnf_holds(c, &unbound))
            }
            None => false,
        };
        let watched = self.hooks.iter().any(|h| h.watches_condition(id, value));
        if watched || self.log_conditions {
            let (buf, n) = self.take_ports(ports);
            let resolved = &buf[..n];
            for h in &mut self.hooks {
                if h.watches_condition(id, value) {
                    value = h.observe_condition(id, resolved, value);
                }
            }
            if self.log_conditions {
                let s = if value {
                    Status::Success
                } else {
                    Status::Failure
                };
                self.record(id, resolved, s, None);
            }
            self.give_back(buf);
        }
        value
    }

    fn halt(&mut self, id: &str, ports: &Ports<'_>) {
        let (buf, n) = self.take_ports(ports);
        self.record(id, &buf[..n], Status::Idle, Some("halted".into()));
        self.give_back(buf);
    }
}
