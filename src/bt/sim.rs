//! A nominal simulated world: a symbolic [`State`] on which actions apply their
//! primitive's add and delete effects when their preconditions hold (and fail otherwise),
//! and conditions read the state. Deterministic. Faults are injected through
//! [`FaultHook`]s consulted before each action and after each condition.

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::sync::Arc;

use crate::htn::plan::{PlannedPrimitive, TaskPlan};
use crate::logic::{Atom, Bindings, Cnf, State};

use super::engine::{Ports, Status, World};
use super::manifest::{NodeKind, Semantics, port_name};
use super::model::BehaviorTreeDoc;
use super::synth::{
    ActionTemplate, KEEP_LEAST_ERROR, MOVE_CAMERA, RECORD_DETECTION, RESET_DRIVER, RepairPolicy,
    action_id, primitive_ports,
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
    fn before_action(&mut self, action: &str, ports: &[(String, String)], state: &State) -> Fault {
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
    pub state: State,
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
}

/// The postcondition the last action promised (what `VerifyGrasp`-style nodes check).
enum LastPost {
    Primitive(usize),
    Owned(Cnf),
}

/// The key port names of an action ID, and the primitives each key value selects.
/// (Key values are joined by `KEY_SEP` into one string.)
type ActionIndex = (Vec<String>, HashMap<String, Vec<usize>>);

const KEY_SEP: char = '\u{1f}';

fn join_key<'a>(values: impl Iterator<Item = &'a str>) -> String {
    let mut k = String::new();
    for (i, v) in values.enumerate() {
        if i > 0 {
            k.push(KEY_SEP);
        }
        k.push_str(v);
    }
    k
}

/// What a simulated world acts as, built once per plan and shared by every world (and
/// every Monte Carlo trial) that runs it: the plan's primitives indexed by action ID and
/// key ports, the policy's achiever templates, and the conditions' semantics.
pub struct SimModel {
    primitives: Vec<PlannedPrimitive>,
    /// action ID -> (key port names, key -> primitive indices)
    actions: HashMap<String, ActionIndex>,
    templates: HashMap<String, ActionTemplate>,
    conditions: HashMap<String, Semantics>,
}

impl SimModel {
    pub fn new(plan: &TaskPlan, doc: &BehaviorTreeDoc, policy: &RepairPolicy) -> SimModel {
        let mut actions: HashMap<String, ActionIndex> = HashMap::new();
        for (i, p) in plan.primitives.iter().enumerate() {
            let (params, _) = primitive_ports(p);
            let e = actions.entry(action_id(&p.name)).or_insert_with(|| {
                (
                    params.iter().map(|(k, _)| k.clone()).collect(),
                    HashMap::new(),
                )
            });
            let key = join_key(e.0.iter().map(|k| {
                params
                    .iter()
                    .find(|(pk, _)| pk == k)
                    .map(|(_, v)| v.as_str())
                    .unwrap_or_default()
            }));
            e.1.entry(key).or_default().push(i);
        }
        let conditions = doc
            .models
            .iter()
            .filter(|m| m.kind == NodeKind::Condition)
            .filter_map(|m| Some((m.id.clone(), m.semantics.clone()?)))
            .collect();
        SimModel {
            primitives: plan.primitives.clone(),
            actions,
            templates: policy
                .achievers
                .iter()
                .map(|t| (action_id(&t.name), t.clone()))
                .collect(),
            conditions,
        }
    }

    fn find_primitive(
        &self,
        state: &State,
        id: &str,
        ports: &[(String, String)],
    ) -> Option<(Cow<'_, PlannedPrimitive>, Option<usize>, bool)> {
        let get = |k: &str| {
            ports
                .iter()
                .find(|(pk, _)| pk == k)
                .map(|(_, v)| v.as_str())
        };
        if let Some((keys, map)) = self.actions.get(id) {
            let key = join_key(keys.iter().map(|k| get(k).unwrap_or_default()));
            if let Some(cands) = map.get(&key) {
                // the first candidate whose precondition holds, else the first (it fails)
                let holds = cands
                    .iter()
                    .find(|&&i| state.cnf(&self.primitives[i].pre, &Bindings::new()) == Some(true));
                let pick = holds.or(cands.first())?;
                return Some((
                    Cow::Borrowed(&self.primitives[*pick]),
                    Some(*pick),
                    holds.is_some(),
                ));
            }
        }
        let t = self.templates.get(id)?;
        let mut b = Bindings::new();
        for p in &t.params {
            if let Some(v) = get(&port_name(p)) {
                b.insert(p.clone(), v.to_string());
            }
        }
        let arm = b.get("arm").cloned().unwrap_or_default();
        Some((Cow::Owned(t.ground(&b, &arm)), None, false))
    }
}

impl SimWorld {
    /// The world at the plan's initial state, acting as the plan's primitives (and the
    /// policy's achiever templates), with the conditions of `doc`'s manifests.
    pub fn new(plan: &TaskPlan, doc: &BehaviorTreeDoc, policy: &RepairPolicy) -> SimWorld {
        SimWorld::with_model(
            Arc::new(SimModel::new(plan, doc, policy)),
            plan.initial.clone(),
        )
    }

    /// A world over a shared model, starting in `state` (cheap: nothing is rebuilt).
    pub fn with_model(model: Arc<SimModel>, state: State) -> SimWorld {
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
        }
    }

    pub fn add_hook(&mut self, hook: Box<dyn FaultHook>) {
        self.hooks.push(hook);
    }

    /// Whether every atom holds.
    pub fn all_hold(&self, atoms: &[Atom]) -> bool {
        atoms.iter().all(|a| self.state.holds(a))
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

    fn resolve(ports: &Ports<'_>) -> Vec<(String, String)> {
        let mut v: Vec<(String, String)> = ports
            .iter()
            .filter_map(|(k, v)| Some((k.to_string(), v?.to_string())))
            .collect();
        v.sort();
        v
    }

    fn record(
        &mut self,
        node: &str,
        ports: Vec<(String, String)>,
        status: Status,
        reason: Option<String>,
    ) {
        self.recorded += 1;
        if self.keep_log {
            self.log.push(SimEvent {
                node: node.to_string(),
                ports,
                status,
                reason,
            });
        }
    }

    fn helper(&mut self, id: &str, ports: &[(String, String)]) -> Option<Status> {
        let get = |k: &str| ports.iter().find(|(pk, _)| pk == k).map(|(_, v)| v.clone());
        let s = match id {
            MOVE_CAMERA => {
                if let Some(st) = get("station") {
                    self.state.add(Atom {
                        name: "camera-aimed".into(),
                        args: vec![st],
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
                    .remove(&get("part").unwrap_or_default())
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
}

impl World for SimWorld {
    fn tick_action(&mut self, id: &str, ports: &mut Ports<'_>) -> Status {
        let resolved = Self::resolve(ports);
        let mut fault = Fault::None;
        for h in &mut self.hooks {
            fault = h.before_action(id, &resolved, &self.state);
            if fault != Fault::None {
                break;
            }
        }
        let mut skip_effects = false;
        match fault {
            Fault::None => {}
            Fault::Fail => {
                self.record(id, resolved, Status::Failure, Some("injected fault".into()));
                return Status::Failure;
            }
            Fault::Running => {
                self.record(id, resolved, Status::Running, None);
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
                for a in add {
                    self.state.add(a);
                }
                if fail {
                    self.record(id, resolved, Status::Failure, Some("injected fault".into()));
                    return Status::Failure;
                }
                skip_effects = skip;
            }
        }
        if let Some(s) = self.helper(id, &resolved) {
            self.record(id, resolved, s, None);
            return s;
        }
        let model = self.model.clone();
        let Some((p, index, known_to_hold)) = model.find_primitive(&self.state, id, &resolved)
        else {
            self.record(id, resolved, Status::Failure, Some("unknown action".into()));
            return Status::Failure;
        };
        if !known_to_hold && self.state.cnf(&p.pre, &Bindings::new()) != Some(true) {
            let failed = p
                .pre
                .0
                .iter()
                .find(|c| self.state.clause(c, &Bindings::new()) != Some(true))
                .map(|c| c.to_string())
                .unwrap_or_default();
            self.record(
                id,
                resolved,
                Status::Failure,
                Some(format!("precondition {failed}")),
            );
            return Status::Failure;
        }
        if !skip_effects {
            for a in &p.del {
                self.state.remove(a);
            }
            for a in &p.add {
                self.state.add(a.clone());
            }
        }
        self.last_post = Some(match (index, p) {
            (Some(i), _) => LastPost::Primitive(i),
            (None, p) => LastPost::Owned(p.into_owned().post),
        });
        self.record(id, resolved, Status::Success, None);
        Status::Success
    }

    fn check_condition(&mut self, id: &str, ports: &Ports<'_>) -> bool {
        let mut value = match self.model.conditions.get(id) {
            Some(Semantics::Cnf(cnf)) => {
                let lookup = |k: &str| ports.get(k);
                self.state.cnf_with(cnf, &lookup) == Some(true)
            }
            Some(Semantics::PostOfLastAction) => {
                let post = match &self.last_post {
                    Some(LastPost::Primitive(i)) => Some(&self.model.primitives[*i].post),
                    Some(LastPost::Owned(c)) => Some(c),
                    None => None,
                };
                post.is_some_and(|c| self.state.cnf(c, &Bindings::new()) == Some(true))
            }
            None => false,
        };
        let watched = self.hooks.iter().any(|h| h.watches_condition(id, value));
        if watched || self.log_conditions {
            let resolved = Self::resolve(ports);
            for h in &mut self.hooks {
                if h.watches_condition(id, value) {
                    value = h.observe_condition(id, &resolved, value);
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
        }
        value
    }

    fn halt(&mut self, id: &str, ports: &Ports<'_>) {
        let resolved = Self::resolve(ports);
        self.record(id, resolved, Status::Idle, Some("halted".into()));
    }
}
