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

use crate::htn::plan::{PlannedPrimitive, TaskPlan};
use crate::logic::{Arg, Atom, Bindings, Clause, Cnf, Literal, State};

use super::error::BtError;
use super::manifest::{
    NodeKind, NodeManifest, PortManifest, Semantics, camel_id, port_name, types,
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
            skill: String::new(),
            name: self.name.clone(),
            arm: b.get("arm").cloned().unwrap_or_else(|| arm.to_string()),
            params: self
                .params
                .iter()
                .map(|p| {
                    (
                        p.clone(),
                        b.get(p).cloned().unwrap_or_else(|| format!("?{p}")),
                    )
                })
                .collect(),
            poses: BTreeMap::new(),
            pre: cnf(&self.pre),
            post: cnf(&self.post),
            add: atoms(&self.add),
            del: atoms(&self.del),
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
    let mut params: Vec<(String, String)> = p
        .params
        .iter()
        .map(|(k, v)| (port_name(k), v.clone()))
        .collect();
    if !p.params.contains_key("arm") && !p.arm.is_empty() {
        params.push(("arm".into(), p.arm.clone()));
        params.sort();
    }
    let poses = p
        .poses
        .iter()
        .map(|(k, v)| (format!("{}_pose", port_name(k)), format_pose(v)))
        .collect();
    (params, poses)
}

/// Builds the behavior tree of a plan.
pub fn synthesize(plan: &TaskPlan, repairs: &RepairPolicy) -> Result<BehaviorTreeDoc, BtError> {
    Synth::new(plan, repairs)?.run()
}

struct ActionModel {
    /// port -> (type, occurrences)
    ports: BTreeMap<String, (&'static str, usize)>,
    uses: usize,
}

/// A lifted skill tree's identity: skill, its port kinds, and its body.
type LiftKey = (String, Vec<(String, &'static str)>, Node);

struct Synth<'a> {
    plan: &'a TaskPlan,
    policy: &'a RepairPolicy,
    adders: HashMap<&'a Atom, Vec<usize>>,
    deleters: HashMap<&'a Atom, Vec<usize>>,
    /// (predicate, arity) -> (condition ID, port names)
    cond_ports: HashMap<(String, usize), (String, Vec<String>)>,
    cond_models: BTreeMap<String, NodeManifest>,
    action_models: BTreeMap<String, ActionModel>,
    verifier_models: BTreeMap<String, BTreeSet<String>>,
    helpers: BTreeSet<&'static str>,
    trees: Vec<TreeDef>,
    ifaces: Vec<NodeManifest>,
    lifted: HashMap<LiftKey, String>,
    used_ids: HashMap<String, usize>,
    /// `primitive_ports` of the plan's primitives, by index (formatting poses is dear).
    ports: Vec<Option<Rc<(PortList, PortList)>>>,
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
#[derive(Default)]
struct Binder {
    by_value: HashMap<String, String>,
    ports: Vec<(String, &'static str, String)>,
}

impl Binder {
    fn bind(&mut self, port: &str, ty: &'static str, value: &str) {
        if value.is_empty() || self.by_value.contains_key(value) {
            return;
        }
        let mut name = port.to_string();
        let mut k = 2;
        while self.ports.iter().any(|(p, _, _)| *p == name) {
            name = format!("{port}_{k}");
            k += 1;
        }
        self.by_value.insert(value.to_string(), name.clone());
        self.ports.push((name, ty, value.to_string()));
    }
}

impl<'a> Synth<'a> {
    fn new(plan: &'a TaskPlan, policy: &'a RepairPolicy) -> Result<Self, BtError> {
        let mut adders: HashMap<&Atom, Vec<usize>> = HashMap::new();
        let mut deleters: HashMap<&Atom, Vec<usize>> = HashMap::new();
        for (i, p) in plan.primitives.iter().enumerate() {
            for a in &p.add {
                adders.entry(a).or_default().push(i);
            }
            for a in &p.del {
                deleters.entry(a).or_default().push(i);
            }
        }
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
        Ok(Synth {
            plan,
            policy,
            adders,
            deleters,
            cond_ports: HashMap::new(),
            cond_models: BTreeMap::new(),
            action_models: BTreeMap::new(),
            verifier_models: BTreeMap::new(),
            helpers: BTreeSet::new(),
            trees: Vec::new(),
            ifaces: Vec::new(),
            lifted: HashMap::new(),
            used_ids: HashMap::new(),
            ports: vec![None; plan.primitives.len()],
        })
    }

    /// The ports of `p`, the plan's primitive `at` when given (then cached).
    fn ports_of(&mut self, p: &PlannedPrimitive, at: Option<usize>) -> Rc<(PortList, PortList)> {
        match at {
            Some(i) if i < self.ports.len() => self.ports[i]
                .get_or_insert_with(|| Rc::new(primitive_ports(p)))
                .clone(),
            _ => Rc::new(primitive_ports(p)),
        }
    }

    fn run(mut self) -> Result<BehaviorTreeDoc, BtError> {
        let plan = self.plan;
        let mut state = plan.initial.clone();
        let mut task_nodes = Vec::new();
        // goal atoms by the constants they mention (a task's goal is the goal atoms that
        // mention one of its attachments), so that no task scans the whole goal
        let mut goal_by_arg: HashMap<&str, Vec<usize>> = HashMap::new();
        for (i, a) in plan.goal.iter().enumerate() {
            for x in &a.args {
                goal_by_arg.entry(x.as_str()).or_default().push(i);
            }
        }
        for task in &plan.tasks {
            let mut instances = Vec::new();
            for su in &task.skills {
                if su.primitives.is_empty() {
                    continue;
                }
                let prims: Vec<&PlannedPrimitive> =
                    su.primitives.iter().map(|&i| &plan.primitives[i]).collect();
                let skill_scoped: Vec<&PrecompiledRepair> = self
                    .policy
                    .repairs
                    .iter()
                    .filter(|r| {
                        scoped_to_skill(r, &su.skill)
                            && prims.iter().any(|p| params_match(&r.when, p))
                    })
                    .collect();
                let mut body = Vec::new();
                for &i in &su.primitives {
                    let p = &plan.primitives[i];
                    let in_scope =
                        !skill_scoped.is_empty()
                            || self.policy.repairs.iter().any(|r| {
                                scoped_to_primitive(r, &p.name) && params_match(&r.when, p)
                            });
                    let mut visiting = vec![Some(i)];
                    let node = self.ppa(p, Some(i), &state, 0, in_scope, true, &mut visiting)?;
                    body.push(node);
                    for a in &p.del {
                        state.remove(a);
                    }
                    for a in &p.add {
                        state.add(a.clone());
                    }
                }
                // lift the skill body over its parameter values
                let mut binder = Binder::default();
                for (&i, p) in su.primitives.iter().zip(&prims) {
                    let ports = self.ports_of(p, Some(i));
                    for (k, v) in &ports.0 {
                        binder.bind(k, types::STRING, v);
                    }
                    for (k, v) in &ports.1 {
                        binder.bind(k, types::POSE, v);
                    }
                }
                // values the backchained achievers and repairs bring in become ports too
                for n in &body {
                    n.walk(&mut |n| {
                        if self.action_models.contains_key(&n.id)
                            || self.helpers.iter().any(|h| *h == n.id)
                        {
                            for (k, v) in &n.attrs {
                                if k == "name" {
                                    continue;
                                }
                                let ty = if k.ends_with("_pose") {
                                    types::POSE
                                } else {
                                    types::STRING
                                };
                                binder.bind(k, ty, v);
                            }
                        }
                    });
                }
                let root = if body.len() == 1 {
                    body.pop().unwrap_or_default()
                } else {
                    Node::sequence(body)
                };
                let lifted = self.lift(root, &binder);
                let base = camel_id(if su.method.is_empty() {
                    &su.skill
                } else {
                    &su.method
                });
                let tree_id = self.skill_tree(&base, lifted, &binder);
                let mut inst = Node::subtree(
                    &tree_id,
                    binder.ports.iter().map(|(p, _, v)| (p.clone(), v.clone())),
                );
                for r in skill_scoped {
                    let ctx = Ctx::of(&prims);
                    inst = self.wrap(r, inst, &ctx, true)?;
                }
                instances.push(inst);
            }
            if instances.is_empty() {
                continue;
            }
            let body = Node::sequence(instances).named(&task.label);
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
            let goal: Vec<&Atom> = goal_ix.iter().map(|&i| &plan.goal[i]).collect();
            let node = if goal.is_empty() {
                body
            } else {
                let mut conds: Vec<Node> = goal
                    .iter()
                    .map(|a| {
                        let lit = Literal {
                            negated: false,
                            name: a.name.clone(),
                            args: a.args.iter().map(|x| Arg::Const(x.clone())).collect(),
                        };
                        self.literal_node(&lit, None)
                    })
                    .collect();
                let g = if conds.len() == 1 {
                    conds.pop().unwrap_or_default()
                } else {
                    Node::sequence(conds)
                };
                Node::fallback(vec![g, body]).named(&task.label)
            };
            task_nodes.push(node);
        }
        let main_root = if task_nodes.is_empty() {
            Node::new("AlwaysSuccess")
        } else {
            Node::sequence(task_nodes).named(&plan.mission)
        };
        let mut trees = vec![TreeDef {
            id: MAIN_TREE.to_string(),
            root: main_root,
            at: None,
        }];
        trees.append(&mut self.trees);
        Ok(BehaviorTreeDoc {
            main_tree: MAIN_TREE.to_string(),
            trees,
            models: self.models(),
        })
    }

    fn models(&mut self) -> Vec<NodeManifest> {
        let mut out = Vec::new();
        for (id, m) in &self.action_models {
            out.push(NodeManifest::new(
                id,
                NodeKind::Action,
                m.ports
                    .iter()
                    .map(|(p, (ty, n))| {
                        let pm = PortManifest::input(p, ty, "");
                        if *n < m.uses { pm.with_default("") } else { pm }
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
        for (id, ports) in &self.verifier_models {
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

    fn skill_tree(&mut self, base: &str, lifted: Node, binder: &Binder) -> String {
        let sig: Vec<(String, &'static str)> = binder
            .ports
            .iter()
            .map(|(p, t, _)| (p.clone(), *t))
            .collect();
        let key = (base.to_string(), sig, lifted);
        if let Some(id) = self.lifted.get(&key) {
            return id.clone();
        }
        let n = self.used_ids.entry(base.to_string()).or_insert(0);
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
            root: key.2.clone(),
            at: None,
        });
        self.ifaces.push(NodeManifest::new(
            &id,
            NodeKind::SubTree,
            binder
                .ports
                .iter()
                .map(|(p, t, _)| PortManifest::input(p, t, ""))
                .collect(),
        ));
        self.lifted.insert(key, id.clone());
        id
    }

    /// Replaces the skill's parameter values in custom leaves by `{port}` references.
    fn lift(&self, mut n: Node, b: &Binder) -> Node {
        let custom = self.action_models.contains_key(&n.id)
            || self.cond_models.contains_key(&n.id)
            || self.verifier_models.contains_key(&n.id)
            || self.helpers.iter().any(|h| *h == n.id);
        if custom {
            for (_, v) in n.attrs.iter_mut() {
                if let Some(p) = b.by_value.get(v.as_str()) {
                    *v = format!("{{{p}}}");
                }
            }
        }
        n.children = std::mem::take(&mut n.children)
            .into_iter()
            .map(|c| self.lift(c, b))
            .collect();
        n
    }

    /// Port names for a predicate's positions, fixed by its first use.
    fn cond_shape(&mut self, lit: &Literal, p: Option<&PlannedPrimitive>) -> (String, Vec<String>) {
        let key = (lit.name.clone(), lit.args.len());
        if let Some(s) = self.cond_ports.get(&key) {
            return s.clone();
        }
        let params = p.map(|p| primitive_ports(p).0).unwrap_or_default();
        let mut names: Vec<String> = Vec::new();
        for (j, a) in lit.args.iter().enumerate() {
            let v = match a {
                Arg::Const(c) => c.as_str(),
                Arg::Var(v) => v.as_str(),
            };
            let mut name = params
                .iter()
                .find(|(_, pv)| pv == v)
                .map(|(k, _)| k.clone())
                .unwrap_or_else(|| format!("arg{}", j + 1));
            let base = name.clone();
            let mut k = 2;
            while names.contains(&name) {
                name = format!("{base}_{k}");
                k += 1;
            }
            names.push(name);
        }
        let mut id = condition_id(&lit.name);
        if self
            .cond_ports
            .iter()
            .any(|((n, ar), _)| *n == lit.name && *ar != lit.args.len())
        {
            id = format!("{id}_{}", lit.args.len());
        }
        let sem = Literal {
            negated: false,
            name: lit.name.clone(),
            args: names.iter().map(|n| Arg::Var(n.clone())).collect(),
        };
        let mut m = NodeManifest::new(
            &id,
            NodeKind::Condition,
            names
                .iter()
                .map(|n| PortManifest::input(n, types::STRING, ""))
                .collect(),
        );
        m.semantics = Some(Semantics::Cnf(Cnf(vec![Clause(vec![sem])])));
        self.cond_models.insert(id.clone(), m);
        self.cond_ports.insert(key, (id.clone(), names.clone()));
        (id, names)
    }

    fn literal_node(&mut self, lit: &Literal, p: Option<&PlannedPrimitive>) -> Node {
        let (id, names) = self.cond_shape(lit, p);
        let n = Node::leaf(
            &id,
            names.into_iter().zip(lit.args.iter().map(|a| match a {
                Arg::Const(c) => c.clone(),
                Arg::Var(v) => format!("{{{v}}}"),
            })),
        );
        if lit.negated { Node::inverter(n) } else { n }
    }

    fn clause_node(&mut self, c: &Clause, p: Option<&PlannedPrimitive>) -> Node {
        if c.0.len() == 1 {
            self.literal_node(&c.0[0], p)
        } else {
            Node::fallback(c.0.iter().map(|l| self.literal_node(l, p)).collect())
        }
    }

    fn cnf_node(&mut self, cnf: &Cnf, p: Option<&PlannedPrimitive>) -> Option<Node> {
        match cnf.0.len() {
            0 => None,
            1 => Some(self.clause_node(&cnf.0[0], p)),
            _ => Some(Node::sequence(
                cnf.0.iter().map(|c| self.clause_node(c, p)).collect(),
            )),
        }
    }

    fn action_node(&mut self, p: &PlannedPrimitive, at: Option<usize>) -> Node {
        let id = action_id(&p.name);
        let ports = self.ports_of(p, at);
        let (params, poses) = &*ports;
        let m = self.action_models.entry(id.clone()).or_insert(ActionModel {
            ports: BTreeMap::new(),
            uses: 0,
        });
        m.uses += 1;
        for (k, _) in params {
            match m.ports.get_mut(k) {
                Some(e) => e.1 += 1,
                None => {
                    m.ports.insert(k.clone(), (types::STRING, 1));
                }
            }
        }
        for (k, _) in poses {
            match m.ports.get_mut(k) {
                Some(e) => e.1 += 1,
                None => {
                    m.ports.insert(k.clone(), (types::POSE, 1));
                }
            }
        }
        Node::leaf(&id, params.iter().chain(poses).cloned())
    }

    /// An achiever for one literal of a clause that the state does not guarantee.
    fn achiever(
        &self,
        lit: &Literal,
        needer: &PlannedPrimitive,
        at: Option<usize>,
        visiting: &[Option<usize>],
    ) -> Option<(Cow<'a, PlannedPrimitive>, Option<usize>)> {
        let atom = lit.atom()?;
        let index = if lit.negated {
            &self.deleters
        } else {
            &self.adders
        };
        if let Some(cands) = index.get(&atom) {
            // `cands` is ascending (indices pushed in plan order): search from where `at`
            // would go, so that an atom many primitives add costs no scan
            let ok = |j: &&usize| !visiting.contains(&Some(**j));
            let split = at.map_or(0, |i| cands.partition_point(|&j| j < i));
            let before = at.and_then(|_| cands[..split].iter().rev().find(ok));
            let after = cands[split..]
                .iter()
                .filter(ok)
                .find(|&&j| at.is_none_or(|i| j > i));
            if let Some(&j) = before.or(after) {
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
                if a.negated || a.name != atom.name || a.args.len() != atom.args.len() {
                    continue;
                }
                let mut b = Bindings::new();
                let mut ok = true;
                for (x, v) in a.args.iter().zip(&atom.args) {
                    match x {
                        Arg::Const(c) => ok &= c == v,
                        Arg::Var(name) => {
                            if let Some(prev) = b.insert(name.clone(), v.clone()) {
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
                        if let Some(x) = needer.params.get(v) {
                            b.insert(v.clone(), x.clone());
                        } else if v == "arm" {
                            b.insert(v.clone(), needer.arm.clone());
                        }
                    }
                }
                return Some((Cow::Owned(t.ground(&b, &needer.arm)), None));
            }
        }
        None
    }

    #[allow(clippy::too_many_arguments)]
    fn ppa(
        &mut self,
        p: &PlannedPrimitive,
        at: Option<usize>,
        state: &State,
        depth: usize,
        in_scope: bool,
        top: bool,
        visiting: &mut Vec<Option<usize>>,
    ) -> Result<Node, BtError> {
        let mut seq = Vec::new();
        for c in &p.pre.0 {
            let base = self.clause_node(c, Some(p));
            let guaranteed = state.clause(c, &Bindings::new()) == Some(true);
            let perceived = c.0.iter().any(|l| self.policy.perceived.contains(&l.name));
            // an achiever's own preconditions are judged in a state we do not know (the
            // one where its effect is missing), so below the first level only decision
            // points are expanded
            let want = perceived || (depth == 0 && (!guaranteed || in_scope));
            let mut node = base;
            if want && depth < MAX_BACKCHAIN {
                let found = c.0.iter().find_map(|l| self.achiever(l, p, at, visiting));
                if let Some((ach, j)) = found {
                    visiting.push(j);
                    let sub = self.ppa(&ach, j, state, depth + 1, false, false, visiting)?;
                    visiting.pop();
                    // the achiever's PPA already starts by checking the clause
                    node = if sub.id == "Fallback" && sub.children.first() == Some(&node) {
                        sub
                    } else {
                        Node::fallback(vec![node, sub])
                    };
                }
            }
            seq.push(node);
        }
        let mut act = self.action_node(p, at);
        if top {
            let reps: Vec<PrecompiledRepair> = self
                .policy
                .repairs
                .iter()
                .filter(|r| scoped_to_primitive(r, &p.name) && params_match(&r.when, p))
                .filter(|r| {
                    !matches!(
                        r.kind,
                        RepairKind::Retry { .. } | RepairKind::RetryPickUpSegment { .. }
                    )
                })
                .cloned()
                .collect();
            let ctx = Ctx::of(&[p]);
            for r in &reps {
                act = self.wrap(r, act, &ctx, false)?;
            }
        }
        seq.push(act);
        if let Some(v) = self.policy.verifiers.iter().find(|v| v.primitive == p.name)
            && !p.post.0.is_empty()
        {
            let id = camel_id(&v.condition);
            let ports_of = self.ports_of(p, at);
            let params = &ports_of.0;
            let mut ports: Vec<(String, String)> = Vec::new();
            for c in &p.post.0 {
                for l in &c.0 {
                    for a in &l.args {
                        if let Arg::Const(x) = a
                            && let Some((k, _)) = params.iter().find(|(_, pv)| pv == x)
                            && !ports.iter().any(|(pk, _)| pk == k)
                        {
                            ports.push((k.clone(), x.clone()));
                        }
                    }
                }
            }
            ports.sort();
            self.verifier_models
                .entry(id.clone())
                .or_default()
                .extend(ports.iter().map(|(k, _)| k.clone()));
            seq.push(Node::leaf(&id, ports));
        }
        let body = Node::sequence(seq);
        let mut node = match self.cnf_node(&p.post, Some(p)) {
            Some(post) => Node::fallback(vec![post, body]),
            None => body,
        }
        .named(&p.name);
        if top {
            let reps: Vec<PrecompiledRepair> = self
                .policy
                .repairs
                .iter()
                .filter(|r| scoped_to_primitive(r, &p.name) && params_match(&r.when, p))
                .filter(|r| {
                    matches!(
                        r.kind,
                        RepairKind::Retry { .. } | RepairKind::RetryPickUpSegment { .. }
                    )
                })
                .cloned()
                .collect();
            let ctx = Ctx::of(&[p]);
            for r in &reps {
                node = self.wrap(r, node, &ctx, false)?;
            }
        }
        Ok(node)
    }

    fn wrap(
        &mut self,
        r: &PrecompiledRepair,
        x: Node,
        ctx: &Ctx,
        skill: bool,
    ) -> Result<Node, BtError> {
        let where_ = || match &r.scope {
            RepairScope::Skill(s) => format!("skill `{s}`"),
            RepairScope::Primitive(p) => format!("primitive `{p}`"),
        };
        let need = |v: &Option<String>, what: &str| {
            v.clone().ok_or_else(|| BtError::Synthesis {
                message: format!(
                    "repair `{}` on {} needs a `{what}` parameter",
                    r.label,
                    where_()
                ),
            })
        };
        let _ = skill;
        Ok(match r.kind {
            RepairKind::Retry { attempts } | RepairKind::RetryPickUpSegment { attempts } => {
                Node::retry(attempts as i64, x).named(&r.label)
            }
            RepairKind::MoveCameraAndRetry { attempts } => {
                let station = need(&ctx.station.clone().or(ctx.part.clone()), "station")?;
                self.helpers.insert(MOVE_CAMERA);
                let again = Node::sequence(vec![
                    Node::leaf(MOVE_CAMERA, [("station".to_string(), station)]),
                    x.clone(),
                ]);
                Node::fallback(vec![x, Node::retry(attempts as i64, again)]).named(&r.label)
            }
            RepairKind::DetectNTimes { n } => {
                let part = need(&ctx.part, "part")?;
                self.helpers.insert(RECORD_DETECTION);
                self.helpers.insert(KEEP_LEAST_ERROR);
                let once = Node::force_success(Node::sequence(vec![
                    x,
                    Node::leaf(RECORD_DETECTION, [("part".to_string(), part.clone())]),
                ]));
                Node::sequence(vec![
                    Node::repeat(n as i64, once),
                    Node::leaf(KEEP_LEAST_ERROR, [("part".to_string(), part)]),
                ])
                .named(&r.label)
            }
            RepairKind::ResetDriverAndRetry { attempts } => {
                let arm = need(&ctx.arm, "arm")?;
                self.helpers.insert(RESET_DRIVER);
                Node::retry(
                    attempts as i64,
                    Node::fallback(vec![
                        x,
                        Node::force_failure(Node::leaf(
                            RESET_DRIVER,
                            [("driver".to_string(), arm)],
                        )),
                    ]),
                )
                .named(&r.label)
            }
        })
    }
}

/// The parameter values a repair wrapper needs.
struct Ctx {
    station: Option<String>,
    part: Option<String>,
    arm: Option<String>,
}

impl Ctx {
    fn of(prims: &[&PlannedPrimitive]) -> Ctx {
        let find = |k: &str| prims.iter().find_map(|p| p.params.get(k).cloned());
        Ctx {
            station: find("station"),
            part: find("part"),
            arm: find("arm").or_else(|| {
                prims
                    .first()
                    .map(|p| p.arm.clone())
                    .filter(|a| !a.is_empty())
            }),
        }
    }
}

fn params_match(when: &BTreeMap<String, String>, p: &PlannedPrimitive) -> bool {
    when.iter()
        .all(|(k, v)| p.params.get(k) == Some(v) || (k == "arm" && p.arm == *v))
}
