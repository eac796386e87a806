//! A nominal simulated world: a symbolic [`State`] on which actions apply their
//! primitive's add and delete effects when their preconditions hold (and fail otherwise),
//! and conditions read the state. Deterministic. Faults are injected through
//! [`FaultHook`]s consulted before each action and after each condition.

use std::collections::{BTreeMap, HashMap};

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
    hooks: Vec<Box<dyn FaultHook>>,
    primitives: Vec<PlannedPrimitive>,
    /// action ID -> (key port names, key -> primitive indices)
    actions: HashMap<String, ActionIndex>,
    templates: HashMap<String, ActionTemplate>,
    conditions: HashMap<String, Semantics>,
    last_post: Option<Cnf>,
    detections: BTreeMap<String, u32>,
    /// Times each helper (MoveCamera, ResetDriver, ...) ran.
    pub helper_runs: BTreeMap<String, u32>,
}

/// The key port names of an action ID, and the primitives each key value selects.
type ActionIndex = (Vec<String>, HashMap<Vec<String>, Vec<usize>>);

impl SimWorld {
    /// The world at the plan's initial state, acting as the plan's primitives (and the
    /// policy's achiever templates), with the conditions of `doc`'s manifests.
    pub fn new(plan: &TaskPlan, doc: &BehaviorTreeDoc, policy: &RepairPolicy) -> SimWorld {
        let mut actions: HashMap<String, ActionIndex> = HashMap::new();
        for (i, p) in plan.primitives.iter().enumerate() {
            let (params, _) = primitive_ports(p);
            let e = actions.entry(action_id(&p.name)).or_insert_with(|| {
                (
                    params.iter().map(|(k, _)| k.clone()).collect(),
                    HashMap::new(),
                )
            });
            let key: Vec<String> =
                e.0.iter()
                    .map(|k| {
                        params
                            .iter()
                            .find(|(pk, _)| pk == k)
                            .map(|(_, v)| v.clone())
                            .unwrap_or_default()
                    })
                    .collect();
            e.1.entry(key).or_default().push(i);
        }
        let conditions = doc
            .models
            .iter()
            .filter(|m| m.kind == NodeKind::Condition)
            .filter_map(|m| Some((m.id.clone(), m.semantics.clone()?)))
            .collect();
        SimWorld {
            state: plan.initial.clone(),
            log: Vec::new(),
            log_conditions: false,
            hooks: Vec::new(),
            primitives: plan.primitives.clone(),
            actions,
            templates: policy
                .achievers
                .iter()
                .map(|t| (action_id(&t.name), t.clone()))
                .collect(),
            conditions,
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
        self.actions.contains_key(id) || self.templates.contains_key(id)
    }

    fn resolve(ports: &Ports<'_>) -> Vec<(String, String)> {
        let mut v: Vec<(String, String)> = ports
            .iter()
            .filter_map(|(k, v)| Some((k.to_string(), v?.to_string())))
            .collect();
        v.sort();
        v
    }

    fn find_primitive(&self, id: &str, ports: &[(String, String)]) -> Option<PlannedPrimitive> {
        let get = |k: &str| ports.iter().find(|(pk, _)| pk == k).map(|(_, v)| v.clone());
        if let Some((keys, map)) = self.actions.get(id) {
            let key: Vec<String> = keys.iter().map(|k| get(k).unwrap_or_default()).collect();
            if let Some(cands) = map.get(&key) {
                let pick = cands
                    .iter()
                    .find(|&&i| {
                        self.state.cnf(&self.primitives[i].pre, &Bindings::new()) == Some(true)
                    })
                    .or(cands.first())?;
                return Some(self.primitives[*pick].clone());
            }
        }
        let t = self.templates.get(id)?;
        let mut b = Bindings::new();
        for p in &t.params {
            if let Some(v) = get(&port_name(p)) {
                b.insert(p.clone(), v);
            }
        }
        let arm = b.get("arm").cloned().unwrap_or_default();
        Some(t.ground(&b, &arm))
    }

    fn record(
        &mut self,
        node: &str,
        ports: Vec<(String, String)>,
        status: Status,
        reason: Option<String>,
    ) {
        self.log.push(SimEvent {
            node: node.to_string(),
            ports,
            status,
            reason,
        });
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
        let Some(p) = self.find_primitive(id, &resolved) else {
            self.record(id, resolved, Status::Failure, Some("unknown action".into()));
            return Status::Failure;
        };
        if self.state.cnf(&p.pre, &Bindings::new()) != Some(true) {
            let failed = p
                .pre
                .0
                .iter()
                .find(|c| self.state.cnf(&Cnf(vec![(*c).clone()]), &Bindings::new()) != Some(true))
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
        self.last_post = Some(p.post.clone());
        self.record(id, resolved, Status::Success, None);
        Status::Success
    }

    fn check_condition(&mut self, id: &str, ports: &Ports<'_>) -> bool {
        let mut value = match self.conditions.get(id) {
            Some(Semantics::Cnf(cnf)) => {
                let b: Bindings = ports
                    .iter()
                    .filter_map(|(k, v)| Some((k.to_string(), v?.to_string())))
                    .collect();
                self.state.cnf(cnf, &b) == Some(true)
            }
            Some(Semantics::PostOfLastAction) => self
                .last_post
                .as_ref()
                .is_some_and(|c| self.state.cnf(c, &Bindings::new()) == Some(true)),
            None => false,
        };
        if !self.hooks.is_empty() || self.log_conditions {
            let resolved = Self::resolve(ports);
            for h in &mut self.hooks {
                value = h.observe_condition(id, &resolved, value);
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
