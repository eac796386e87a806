//! The contingency engine: runs the tree in the simulated world with faults injected,
//! turns every fault-caused node failure into an [`Observation`], asks [`Decide`] for
//! the class and the repair, and applies it on the escalation ladder:
//!
//! - rung 1, precompiled: the tree's decorator named after the repair encloses the
//!   failing node; the outcome is whether the tree recovered. When the root fails, the
//!   repair is exhausted (`attempts = maxAttempts`) and Decide is asked again.
//! - rung 1, not precompiled at that node (a sub-goal, re-detect, driver reset): the
//!   engine applies it (driver reset clears the dropout; the other repair steps are
//!   re-achieved by the tree, whose checks skip finished work) and resumes ticking,
//!   counting the attempt.
//! - rung 2, task replan: the remaining mission is replanned from the attachments done
//!   (HTN, synthesis) and a new tree runs from the re-observed state; for
//!   `part-substituted` the pipeline is rebuilt with the part's type changed.
//! - rung 3, mission replan: `mission_planner::replan` with the attachments done (undo
//!   and resume pi, or pi-hat), then tasks and tree as for rung 2.
//! - rung 4: stop safely and report.
//!
//! Simplification: after a rung-2/3 replan the world's state is the replanned plan's
//! initial state (the attachments done carry over; the robot is modelled as putting
//! back what it holds and re-observing), checked to agree on every `attached` fact.

use std::collections::{BTreeMap, HashMap, HashSet, VecDeque};
use std::path::Path;
use std::sync::{Arc, Condvar, Mutex, OnceLock, mpsc};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use super::faults::{FaultCatalog, FaultSpec, Fired, Injector, MixContext, SharedInjector};
use super::model::{Decide, Decision, Observation, Symptom};
use crate::bt::sim::SimModel;
use crate::bt::{
    self, BehaviorTreeDoc, Ports, RepairPolicy, SimState, SimWorld, Status, Tree, World,
};
use crate::diag::Diagnostic;
use crate::htn::{self, HtnLimits, TaskPlan};
use crate::kb::{self, domain};
use crate::logic::{Atom, Key};
use crate::mission_planner::{self, MissionPlan};
use crate::workspace::Pipeline;

/// Rebuilds the pipeline with parts' types changed (the substitutions `(part, new
/// type)` found so far, in order; the attachments done); used by
/// `replanTaskWithNewType`, on the control thread or, ahead of need, on the
/// anticipation worker (hence `Send + Sync`).
pub type Retype = dyn Fn(&[(String, String)], &[String]) -> Result<Pipeline, String> + Send + Sync;

/// A pipeline rebuilt with parts' types changed, which a run continues from: later
/// replans start from it (with its own [`Replanner`], made once).
pub struct Retyped {
    pub pipeline: Pipeline,
    /// The substitutions `(part, type)` in effect, in the order they were found.
    pub substitutions: Vec<(String, String)>,
    /// The look-alike types of its parts (`asm:mayTurnOutToBe` in the rebuilt model).
    look_alikes: Arc<LookAlikes>,
    replanner: OnceLock<Arc<Replanner>>,
}

impl Retyped {
    /// The replanner over the rebuilt pipeline, made on first use.
    fn replanner(&self) -> Result<Arc<Replanner>, String> {
        if let Some(r) = self.replanner.get() {
            return Ok(r.clone());
        }
        let r = Arc::new(Replanner::new(&self.pipeline)?);
        Ok(self.replanner.get_or_init(|| r).clone())
    }
}

const NO_RETYPE: &str = "no way to rebuild the pipeline with a new part type";

/// A retype and its replan: the rebuilt pipeline, and the plan prepared from it with
/// `policy` (the engine's: the repairs a run has on or off).
fn retype_now(
    rt: &Retype,
    policy: &RepairPolicy,
    substitutions: &[(String, String)],
    done: &[String],
) -> Result<(Prepared, Box<Retyped>), String> {
    let p = rt(substitutions, done)?;
    let prepared = prepare(p.task_plan.clone(), policy, Some(p.mission_plan.clone()))?;
    Ok((
        prepared,
        Box::new(Retyped {
            look_alikes: Arc::new(kb::contingency::look_alike_types(&p.reasoned.model)),
            pipeline: p,
            substitutions: substitutions.to_vec(),
            replanner: OnceLock::new(),
        }),
    ))
}

/// Options of one run.
#[derive(Clone, Debug)]
pub struct RunOptions {
    pub faults: Vec<FaultSpec>,
    /// Per-action probability of a random first-order fault.
    pub fault_rate: f64,
    pub seed: u64,
    /// Apply repairs (precompiled and escalation); off: the tree without precompiled
    /// repairs, stop at the first root failure.
    pub repairs: bool,
    pub max_ticks: usize,
    /// Decisions per contingency before giving up.
    pub max_decisions: usize,
    /// Without repairs: how many times a root failure is answered by ticking the root
    /// again (a generic retry, no ladder); 0 stops at the first root failure.
    pub retry_limit: usize,
    /// Stop at the first fault observed (the evaluation's `none` arm).
    pub stop_at_first_fault: bool,
    /// Weights of the random fault mix overriding the KB's (`--mix NAME=W`).
    pub mix: BTreeMap<String, f64>,
    /// Compute the replan from each new set of attachments done ahead of need, and the
    /// replans from it with one more attachment done early, on a worker thread (see
    /// [`Engine::set_anticipation`]); the report is the same.
    pub anticipate: bool,
    /// With `anticipate`: whenever the attachments done change (live, not while a
    /// journal is replayed), wait until the worker has computed what it was asked, as
    /// a robot's motions (seconds each) would let it, where the simulator's actions
    /// take no time. For measuring
    /// [`RunReport::repair_latencies`] at a robot's pace; the report is the same.
    pub worker_keeps_up: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            faults: Vec::new(),
            fault_rate: 0.0,
            seed: 0,
            repairs: true,
            max_ticks: 100_000,
            max_decisions: 64,
            retry_limit: 0,
            stop_at_first_fault: false,
            mix: BTreeMap::new(),
            anticipate: false,
            worker_keeps_up: false,
        }
    }
}

/// One explained contingency (one decision for it; an escalation adds another).
#[derive(Debug, Clone, PartialEq)]
pub struct Explained {
    pub name: String,
    pub instance: usize,
    /// Which contingency of the run it is (from 0): a contingency that climbs the
    /// ladder has one entry per decision, all with its number.
    pub contingency: usize,
    pub node: String,
    pub node_id: String,
    pub symptom: Symptom,
    pub skill: Option<String>,
    pub part: Option<String>,
    pub attachments: Vec<String>,
    pub observed_type: Option<String>,
    pub decision: Decision,
    /// `recovered`, `escalated`, `stopped`, `unresolved`.
    pub outcome: String,
    /// How many times it was observed under this decision.
    pub observations: u32,
    pub attempts: BTreeMap<String, u32>,
    /// What the engine did (the replan, the undo, ...).
    pub applied: Option<String>,
}

impl Explained {
    pub fn to_json(&self) -> Value {
        let d = &self.decision;
        json!({
            "contingency": self.contingency,
            "name": self.name,
            "node": self.node,
            "node_id": self.node_id,
            "symptom": self.symptom.local_name(),
            "skill": self.skill,
            "part": self.part,
            "attachments": self.attachments,
            "observed_type": self.observed_type,
            "level": d.level,
            "order": d.order,
            "axis": d.axis,
            "repair": d.repair,
            "rung": d.rung,
            "max_attempts": d.max_attempts,
            "missing_knowledge": d.missing_knowledge,
            "outcome": self.outcome,
            "observations": self.observations,
            "attempts": self.attempts,
            "applied": self.applied,
            "rejected": d.rejected.iter().map(|(r, why)| json!({"repair": r, "why": why})).collect::<Vec<_>>(),
            "proof": {"class": *d.class_proof, "repair": *d.repair_proof},
        })
    }
}

/// The result of a run with faults.
#[derive(Debug, Clone)]
pub struct RunReport {
    pub mission: String,
    /// `SUCCESS`, `FAILURE`, `STOPPED`, `CRASHED`.
    pub status: String,
    pub goal_reached: bool,
    pub ticks: usize,
    pub actions: usize,
    pub attachments_done: Vec<String>,
    pub contingencies: Vec<Explained>,
    /// Replans applied (rung 2 and 3).
    pub replans: usize,
    /// Why the run stopped, when it did not succeed.
    pub stop_reason: Option<String>,
    /// Journal: primitives replayed from it, primitives run live and journaled.
    pub replayed: usize,
    pub journaled: usize,
    /// Attachments completed live in this process (not replayed), in order.
    pub attachments_live: Vec<String>,
    /// For each decision, in the order they were made: the wall-clock time from the
    /// failure observed to the contingency classified and the tree ready to tick (for a
    /// rung-1 repair, precompiled in the tree, the decision; for a replan, the decision,
    /// the replan and the tree built or taken from anticipation). Not in the JSON
    /// report, which is deterministic.
    pub repair_latencies: Vec<Duration>,
    /// Of `replans`, those computed when the failure needed them, on the control
    /// thread (the others were cached, or computed ahead of need with `--anticipate`:
    /// taken ready, or waited for while the worker finished them);
    /// not in the JSON report, which is the same with or without anticipation.
    pub replans_at_need: usize,
    /// The simulated world's invariant violations (an engine fault: the run failed).
    pub world_violations: Vec<String>,
}

impl RunReport {
    pub fn success(&self) -> bool {
        self.status == "SUCCESS" && self.goal_reached
    }

    pub fn to_json(&self) -> Value {
        json!({
            "mission": self.mission,
            "status": self.status,
            "goal_reached": self.goal_reached,
            "ticks": self.ticks,
            "actions": self.actions,
            "attachments_done": self.attachments_done,
            "replans": self.replans,
            "stop_reason": self.stop_reason,
            "replayed": self.replayed,
            "journaled": self.journaled,
            "attachments_live": self.attachments_live,
            "world_violations": self.world_violations,
            "contingencies": self.contingencies.iter().map(Explained::to_json).collect::<Vec<_>>(),
        })
    }

    pub fn to_text(&self, explain: bool) -> String {
        let mut s = String::new();
        for (i, c) in self.contingencies.iter().enumerate() {
            let d = &c.decision;
            s += &format!(
                "contingency {}: {} at {} ({}): {} level{}{} -> repair {} (rung {}): {}\n",
                i + 1,
                c.name,
                if c.node.is_empty() { "-" } else { &c.node },
                c.symptom.local_name(),
                d.level,
                d.order
                    .as_deref()
                    .map(|o| format!(", {o} order"))
                    .unwrap_or_default(),
                d.axis
                    .as_deref()
                    .map(|a| format!(", {a} axis"))
                    .unwrap_or_default(),
                d.repair.as_deref().unwrap_or("none"),
                d.rung.map(|r| r.to_string()).unwrap_or_else(|| "-".into()),
                c.outcome,
            );
            if explain {
                s += &format!(
                    "  symptom: {} at node {} ({}), observed {} time(s); attempts so far: {}\n",
                    c.symptom.local_name(),
                    c.node,
                    c.node_id,
                    c.observations,
                    attempts_text(&c.attempts)
                );
                s += "  class (level, order, axis), because:\n";
                s += &indent(&proof_text(&d.class_proof, 0), "    ");
                s += &format!(
                    "  repair {}, because:\n",
                    d.repair.as_deref().unwrap_or("none")
                );
                s += &indent(&proof_text(&d.repair_proof, 0), "    ");
                for (r, why) in &d.rejected {
                    s += &format!("  rejected {r}: {why}\n");
                }
                if let Some(m) = &d.missing_knowledge {
                    s += &format!("  missing knowledge: {m}\n");
                }
                if let Some(a) = &c.applied {
                    s += &format!("  applied: {a}\n");
                }
                s += &format!("  outcome: {}\n", c.outcome);
            }
        }
        s += &format!(
            "{} after {}, {}; {} done; goal {}{}\n",
            self.status,
            crate::diag::count(self.ticks, "tick"),
            crate::diag::count(self.actions, "action"),
            crate::diag::count(self.attachments_done.len(), "attachment"),
            if self.goal_reached {
                "reached"
            } else {
                "NOT reached"
            },
            self.stop_reason
                .as_deref()
                .map(|r| format!(" ({r})"))
                .unwrap_or_default()
        );
        s
    }
}

fn indent(text: &str, pre: &str) -> String {
    text.lines().map(|l| format!("{pre}{l}\n")).collect()
}

/// Renders a proof-tree JSON (the shape of `rules::Proof::to_json`) in the tree format
/// of `asmkb explain`: each fact, `<- [rule] file:line` for a derived one, `(fact,
/// file:line)` for a base fact, `not ... (absent)` and `check ...` under it. An object
/// of proofs by name (`{"level": .., "order": .., "axis": ..}`) prints each under its
/// name.
pub fn proof_text(v: &Value, depth: usize) -> String {
    let pad = "  ".repeat(depth);
    let Value::Object(m) = v else {
        return match v {
            Value::Null => format!("{pad}(no proof)\n"),
            Value::Array(xs) => xs.iter().map(|x| proof_text(x, depth)).collect(),
            other => format!(
                "{pad}{}\n",
                other
                    .as_str()
                    .map_or_else(|| other.to_string(), str::to_string)
            ),
        };
    };
    let Some(fact) = m.get("fact").and_then(Value::as_str) else {
        // proofs by name
        let mut s = String::new();
        for (k, x) in m {
            s += &format!("{pad}{k}:\n");
            s += &proof_text(x, depth + 1);
        }
        return s;
    };
    let str_of = |x: &Value, k: &str| x.get(k).and_then(Value::as_str).map(str::to_string);
    let line_of = |x: &Value| x.get("line").and_then(Value::as_u64);
    let mut s = format!("{pad}{fact}");
    match (
        m.get("rule").filter(|r| r.is_object()),
        m.get("origin").filter(|o| o.is_object()),
    ) {
        (Some(r), _) => {
            let file = str_of(r, "file").unwrap_or_default();
            let at = match line_of(r) {
                Some(l) => format!("{file}:{l}"),
                None => file,
            };
            match str_of(r, "name") {
                Some(n) if n != at => s += &format!("    <- [{n}] {at}\n"),
                _ => s += &format!("    <- {at}\n"),
            }
        }
        (None, Some(o)) => {
            let file = str_of(o, "file").unwrap_or_default();
            match line_of(o) {
                Some(l) => s += &format!("    (fact, {file}:{l})\n"),
                None => s += &format!("    (fact, {file})\n"),
            }
        }
        _ => s += "\n",
    }
    if let Some(Value::Array(xs)) = m.get("premises") {
        for x in xs {
            s += &proof_text(x, depth + 1);
        }
    }
    for a in m
        .get("absent")
        .and_then(Value::as_array)
        .into_iter()
        .flatten()
    {
        s += &format!(
            "{pad}  not {}    (absent)\n",
            a.as_str().unwrap_or_default()
        );
    }
    for c in m
        .get("checks")
        .and_then(Value::as_array)
        .into_iter()
        .flatten()
    {
        s += &format!("{pad}  check {}\n", c.as_str().unwrap_or_default());
    }
    s
}

/// `retryGrasp 3, taskReplan 1`, or `none`.
fn attempts_text(a: &BTreeMap<String, u32>) -> String {
    if a.is_empty() {
        return "none".into();
    }
    a.iter()
        .map(|(k, n)| format!("{k} {n}"))
        .collect::<Vec<_>>()
        .join(", ")
}

// ---------------------------------------------------------------------------
// Replanning
// ---------------------------------------------------------------------------

/// A plan ready to run: task plan, tree document and built tree (and, once asked for,
/// the simulated world's model of it). Cheap to clone: everything but the tree's
/// run-time state is shared, so a Monte Carlo trial starts from a clone without
/// rebuilding anything.
#[derive(Clone)]
pub struct Prepared {
    pub plan: Arc<TaskPlan>,
    pub doc: Arc<BehaviorTreeDoc>,
    pub tree: Tree,
    pub mission_plan: Option<Arc<MissionPlan>>,
    /// The simulated world's model of the plan, made by [`Prepared::sim`] on first use
    /// and shared by every clone. It is the simulator's, not the engine's: a robot
    /// running the tree has no use for it, so a repaired tree is ready to tick without
    /// it (the simulated world makes it when it starts on the plan).
    sim: Arc<OnceLock<Arc<SimModel>>>,
}

impl Prepared {
    /// The simulated world's model of this plan under `policy` (the policy the tree was
    /// synthesized with), made on first use: later calls share it whatever policy they
    /// pass.
    pub fn sim(&self, policy: &RepairPolicy) -> Arc<SimModel> {
        self.sim
            .get_or_init(|| Arc::new(SimModel::shared(self.plan.clone(), &self.doc, policy)))
            .clone()
    }
}

fn diags(ds: &[Diagnostic]) -> String {
    ds.iter()
        .map(|d| d.to_string())
        .collect::<Vec<_>>()
        .join("; ")
}

/// Synthesizes and builds the tree for `plan`.
pub fn prepare(
    plan: TaskPlan,
    policy: &RepairPolicy,
    mission_plan: Option<MissionPlan>,
) -> Result<Prepared, String> {
    let doc = bt::synthesize(&plan, policy)
        .map_err(|e| format!("synthesis: {}", Diagnostic::from(&e)))?;
    let tree = Tree::build_validated(&doc).map_err(|es| {
        format!(
            "tree: {}",
            es.iter()
                .map(|e| Diagnostic::from(e).to_string())
                .collect::<Vec<_>>()
                .join("; ")
        )
    })?;
    Ok(Prepared {
        plan: Arc::new(plan),
        doc: Arc::new(doc),
        tree,
        mission_plan: mission_plan.map(Arc::new),
        sim: Arc::default(),
    })
}

/// Replans the remaining mission of `p` from the attachments `done` (in done order):
/// mission plan (pi continued, undo, or pi-hat), HTN tasks, tree. A one-off: an engine
/// keeps a [`Replanner`], which reads the KB once.
pub fn replan(p: &Pipeline, policy: &RepairPolicy, done: &[String]) -> Result<Prepared, String> {
    Replanner::new(p)?.replan(policy, done)
}

/// What a replan needs from the KB, read once: the mission planner's problem, the HTN
/// domain and the task facts. A replan is then in-memory work only (mission planner, HTN
/// over the remaining steps, synthesis and build of the tree), which is what the
/// failure-to-repaired-tree latency is made of.
pub struct Replanner {
    problem: mission_planner::PlanProblem,
    /// Attachment id -> index into `problem.attachments`.
    index: HashMap<String, usize>,
    domain: htn::Domain,
    facts: domain::TaskFacts,
}

impl Replanner {
    /// Reads the pipeline's KB (its mission loaded, its rules materialized).
    pub fn new(p: &Pipeline) -> Result<Replanner, String> {
        let kb = &p.reasoned.kb;
        let problem = kb
            .plan_problem(&p.reasoned.model)
            .map_err(|ds| diags(&ds))?;
        let index = problem
            .attachments
            .iter()
            .enumerate()
            .map(|(i, a)| (a.id.clone(), i))
            .collect();
        let domain = domain::load_domain(kb, &p.reasoned.model).map_err(|es| {
            es.iter()
                .map(|e| Diagnostic::from(e).to_string())
                .collect::<Vec<_>>()
                .join("; ")
        })?;
        let facts = domain::task_facts_with(kb, &p.reasoned.model, &p.reasoned.mates)
            .map_err(|e| Diagnostic::from(&e).to_string())?;
        Ok(Replanner {
            problem,
            index,
            domain,
            facts,
        })
    }

    /// Replans from the attachments `done` (in done order).
    pub fn replan(&self, policy: &RepairPolicy, done: &[String]) -> Result<Prepared, String> {
        let idx = done
            .iter()
            .map(|id| {
                self.index
                    .get(id)
                    .copied()
                    .ok_or_else(|| format!("attachment `{id}` is not in the mission"))
            })
            .collect::<Result<Vec<usize>, String>>()?;
        let mp = if idx.is_empty() {
            mission_planner::plan(&self.problem)
        } else {
            mission_planner::replan(&self.problem, &idx)
        }
        .map_err(|e| Diagnostic::from(&e).to_string())?;
        let tp = self
            .facts
            .problem(&mp)
            .map_err(|e| Diagnostic::from(&e).to_string())?;
        let plan = htn::plan_tasks_owned(tp, &self.domain, &HtnLimits::default())
            .map_err(|e| Diagnostic::from(&e).to_string())?;
        prepare(plan, policy, Some(mp))
    }
}

/// The look-alike types of each part, by part id (`asm:mayTurnOutToBe`).
type LookAlikes = BTreeMap<String, Vec<String>>;

/// What to ask the worker for from `done`, along `plan`: the attachments that may be
/// done early (the next [`SPECULATE_AHEAD`] of the plan not done), and the
/// substitutions of the step in hand's parts by their look-alike types (`looks`; none
/// without a way to re-type), each with the substitutions in effect, `subs`, first.
fn speculation(
    plan: Option<&MissionPlan>,
    done: &[String],
    looks: Option<&LookAlikes>,
    subs: &[(String, String)],
) -> (Vec<String>, Vec<Vec<(String, String)>>) {
    let (mut early, mut retypes) = (Vec::new(), Vec::new());
    let Some(plan) = plan else {
        return (early, retypes);
    };
    let done: HashSet<&str> = done.iter().map(String::as_str).collect();
    let mut pending = plan
        .steps
        .iter()
        .filter(|s| !s.done && s.kind == mission_planner::StepKind::Attach)
        .filter(|s| s.attachments.iter().any(|x| !done.contains(x.as_str())));
    early.extend(
        pending
            .clone()
            .flat_map(|s| &s.attachments)
            .filter(|x| !done.contains(x.as_str()))
            .take(SPECULATE_AHEAD)
            .map(|x| x.to_string()),
    );
    // the step in hand: a part of it may turn out to be of a look-alike type
    if let (Some(looks), Some(step)) = (looks, pending.next()) {
        for part in &step.parts {
            for ty in looks.get(part.as_str()).into_iter().flatten() {
                let mut s = subs.to_vec();
                s.push((part.to_string(), ty.clone()));
                retypes.push(s);
            }
        }
    }
    (early, retypes)
}

/// Anticipation from inside a tick. A simulated tick runs many actions (a robot's
/// would run one step of one), so the engine lends the monitor its anticipator, with
/// what a request needs, for the tick's length: an attachment done in the middle of the
/// tick asks at once and, at a robot's pace (`wait`), the action that did it lasts
/// until the worker has computed what it was asked, as the robot's next motions would
/// let it. Neither changes what the tree does, so the report is the same.
struct Ahead {
    anticipator: Anticipator,
    replanner: Arc<Replanner>,
    retype: Option<Arc<Retype>>,
    plan: Option<Arc<MissionPlan>>,
    looks: Option<Arc<LookAlikes>>,
    subs: Vec<(String, String)>,
    /// The done lists whose replans the engine's cache holds.
    cached: HashSet<Vec<String>>,
    wait: bool,
    /// The monitor's `changes` when it last asked.
    asked: u64,
}

impl Ahead {
    fn ask(&mut self, done: &[String]) {
        let (early, retypes) = speculation(
            self.plan.as_deref(),
            done,
            self.looks.as_deref(),
            &self.subs,
        );
        let cached = &self.cached;
        self.anticipator.request(
            &self.replanner,
            self.retype.as_ref(),
            done,
            early,
            retypes,
            &|d| cached.contains(d),
        );
        if self.wait {
            self.anticipator.wait_idle();
        }
    }
}

/// Replans computed ahead of need on a worker thread. Whenever an attachment is done,
/// the engine (inside a tick, the monitor it lends the anticipator to: [`Ahead`]) asks
/// for the replan from the new set of attachments done, and then,
/// speculatively, for the replans from that set with one more attachment done behind
/// the plan's back (the next [`SPECULATE_AHEAD`] attachments of the plan not yet done:
/// an out-of-order contingency), and the pipeline rebuilt with each look-alike type of
/// the parts of the step in hand (`asm:mayTurnOutToBe`: a part-substituted
/// contingency). The robot's next motions take seconds, a replan a few milliseconds
/// (a rebuilt pipeline some tens), so when a failure then climbs to a replan (rung 2
/// or 3), an attachment turns out to be done early or a part of another type, its
/// tree is ready and the control loop does not wait. A replan nobody anticipated (two
/// attachments done early, a type that is no look-alike) is computed when it is
/// needed. Replans are deterministic, so a run's report is the same with or without
/// anticipation; only the latency differs.
struct Anticipator {
    shared: Arc<(Mutex<Queue>, Condvar)>,
    /// The replanner of the current request (the pipeline its replans continue).
    replanner: Option<Arc<Replanner>>,
    results: mpsc::Receiver<(Request, Outcome)>,
    /// The attachments done of the current request: every replan asked for is from
    /// them (with one more attachment, or with a substitution), so a replan is named
    /// by its [`Extra`] and a request does not copy the done list once per speculation.
    base: Arc<[String]>,
    /// The extras asked for and neither received nor withdrawn: waiting or being
    /// computed.
    pending: HashSet<Extra>,
    /// Received and not yet taken, by extra (results of an older request go to the
    /// worker to drop).
    ready: HashMap<Extra, Outcome>,
    worker: bool,
}

/// What a replan asked of the worker adds to its request's attachments done.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
enum Extra {
    /// Nothing: the replan from the attachments done.
    Base,
    /// One more attachment, done early (out-of-order).
    Early(String),
    /// A part of the step in hand found to be of a look-alike type (part-substituted):
    /// the pipeline rebuilt with the substitutions in effect and that one (the last),
    /// replanned from the attachments done.
    Retype(Vec<(String, String)>),
}

/// A replan asked of the worker: from the request's attachments done, plus an extra.
type Request = (Arc<[String]>, Extra);

/// What a queued replan is computed with: the replanner of the pipeline it continues
/// and, for a retype, how to rebuild the pipeline (the engine's when it asked).
type Work = (Arc<Replanner>, Option<Arc<Retype>>);

/// What the worker computed: the prepared plan, and for a retype the rebuilt pipeline.
type Outcome = Result<(Prepared, Option<Box<Retyped>>), String>;

/// How many attachments done early a request speculates on: the first ones not done in
/// the plan's order (the likeliest to be done early). On the WRS example (31
/// attachments) that is every one: 100–130 ms of a worker's time from the mission's
/// start on session 8's machine, against the seconds of a robot's first motion.
pub const SPECULATE_AHEAD: usize = 32;

/// The worker's queue, shared with the engine.
#[derive(Default)]
struct Queue {
    /// The replans to compute, the most urgent first, each with the replanner of the
    /// pipeline it continues (the engine's, or a retyped one) and the engine's retype.
    waiting: VecDeque<(Work, Request)>,
    /// Replans nobody will take, for the worker to drop (dropping a tree and its plan
    /// costs about a millisecond, which the control loop should not pay 30 times).
    trash: Vec<Outcome>,
    stop: bool,
}

impl Anticipator {
    fn new(policy: RepairPolicy) -> Anticipator {
        let shared = Arc::new((Mutex::new(Queue::default()), Condvar::new()));
        let (res_tx, res_rx) = mpsc::channel();
        let theirs = shared.clone();
        let worker = std::thread::Builder::new()
            .name("asmkb-anticipate".into())
            .spawn(move || {
                let (queue, wake) = &*theirs;
                loop {
                    let (next, trash) = {
                        let mut q = queue.lock().unwrap_or_else(|e| e.into_inner());
                        loop {
                            if q.stop {
                                return;
                            }
                            if !q.trash.is_empty() || !q.waiting.is_empty() {
                                break (q.waiting.pop_front(), std::mem::take(&mut q.trash));
                            }
                            q = wake.wait(q).unwrap_or_else(|e| e.into_inner());
                        }
                    };
                    drop(trash);
                    let Some(((replanner, retype), request)) = next else {
                        continue;
                    };
                    let r: Outcome = match &request.1 {
                        Extra::Base => replanner.replan(&policy, &request.0).map(|p| (p, None)),
                        Extra::Early(x) => {
                            let mut done = request.0.to_vec();
                            done.push(x.clone());
                            replanner.replan(&policy, &done).map(|p| (p, None))
                        }
                        Extra::Retype(subs) => match &retype {
                            // later replans continue from it: its KB is read here too (a
                            // failure is met again, and reported, when one is needed)
                            Some(rt) => {
                                retype_now(rt.as_ref(), &policy, subs, &request.0).map(|(p, r)| {
                                    let _ = r.replanner();
                                    (p, Some(r))
                                })
                            }
                            None => Err(NO_RETYPE.to_string()),
                        },
                    };
                    // the simulated world's model too, while nobody waits
                    if let Ok((p, _)) = &r {
                        p.sim(&policy);
                    }
                    if res_tx.send((request, r)).is_err() {
                        return;
                    }
                }
            })
            .is_ok();
        Anticipator {
            shared,
            results: res_rx,
            replanner: None,
            base: Arc::from(Vec::new()),
            pending: HashSet::new(),
            ready: HashMap::new(),
            worker,
        }
    }

    /// Asks for the replan from `done` with `replanner`, from `done` plus each of
    /// `early`, and for each of `retypes` (the substitutions in effect plus one), leaving
    /// out what `cache` holds. Earlier requests still waiting are withdrawn, and replans
    /// received for them and not taken go to the worker to drop; so do all of them when
    /// the replanner changes (a run continuing from a retyped pipeline).
    fn request(
        &mut self,
        replanner: &Arc<Replanner>,
        retype: Option<&Arc<Retype>>,
        done: &[String],
        early: Vec<String>,
        retypes: Vec<Vec<(String, String)>>,
        is_cached: &dyn Fn(&[String]) -> bool,
    ) {
        if !self.worker {
            return;
        }
        self.receive();
        let (queue, wake) = &*self.shared;
        let mut q = queue.lock().unwrap_or_else(|e| e.into_inner());
        for (_, (_, extra)) in q.waiting.drain(..) {
            self.pending.remove(&extra);
        }
        // what is still pending is being computed; a new list (a new pointer) tells
        // its results from this request's
        if !self.is_current(replanner) || *self.base != *done {
            self.replanner = Some(replanner.clone());
            self.base = Arc::from(done);
            self.pending.clear();
            q.trash.extend(self.ready.drain().map(|(_, r)| r));
        }
        let mut key = done.to_vec();
        // the replans before the retypes: a retype rebuilds the whole pipeline (tens of
        // milliseconds against a few for a replan)
        let extras = std::iter::once(Extra::Base)
            .chain(early.into_iter().map(Extra::Early))
            .chain(retypes.into_iter().map(Extra::Retype));
        for extra in extras {
            if self.ready.contains_key(&extra) || self.pending.contains(&extra) {
                continue;
            }
            key.truncate(done.len());
            let cached = match &extra {
                Extra::Base => is_cached(&key),
                Extra::Early(x) => {
                    key.push(x.clone());
                    is_cached(&key)
                }
                Extra::Retype(_) => false,
            };
            if cached {
                continue;
            }
            self.pending.insert(extra.clone());
            let work = (replanner.clone(), retype.cloned());
            q.waiting.push_back((work, (self.base.clone(), extra)));
        }
        drop(q);
        wake.notify_one();
    }

    /// The extra that makes `done` a replan's key in the current request: `Base` for
    /// the base itself, `Early(x)` for the base plus `x`, `None` otherwise.
    fn extra_of(&self, replanner: &Arc<Replanner>, done: &[String]) -> Option<Extra> {
        if !self.is_current(replanner) {
            return None;
        }
        let n = self.base.len();
        match done.len() {
            l if l == n && *done == *self.base => Some(Extra::Base),
            l if l == n + 1 && done[..n] == *self.base => Some(Extra::Early(done[n].clone())),
            _ => None,
        }
    }

    /// Whether the current request continues `replanner`'s pipeline.
    fn is_current(&self, replanner: &Arc<Replanner>) -> bool {
        self.replanner
            .as_ref()
            .is_some_and(|r| Arc::ptr_eq(r, replanner))
    }

    /// The key of the retype with `substitutions` from `done` with `replanner`, if that
    /// is the current request.
    fn retype_of(
        &self,
        replanner: &Arc<Replanner>,
        done: &[String],
        substitutions: Vec<(String, String)>,
    ) -> Option<Extra> {
        (self.extra_of(replanner, done)? == Extra::Base).then_some(Extra::Retype(substitutions))
    }

    /// Moves the replans the worker has finished into `ready` (those of an older
    /// request to the trash); with `until`, first blocks until that one has come (if
    /// it is pending) and returns it.
    fn receive_until(&mut self, until: Option<&Extra>) -> Option<Outcome> {
        let mut until = until.filter(|x| self.pending.contains(*x));
        let mut found = None;
        let mut stale = Vec::new();
        loop {
            let next = match until {
                Some(_) => self
                    .results
                    .recv()
                    .map_err(|_| mpsc::TryRecvError::Disconnected),
                None => self.results.try_recv(),
            };
            match next {
                Ok(((base, extra), r)) => {
                    if !Arc::ptr_eq(&base, &self.base) {
                        stale.push(r);
                        continue;
                    }
                    self.pending.remove(&extra);
                    if until == Some(&extra) {
                        found = Some(r);
                        until = None;
                    } else {
                        self.ready.insert(extra, r);
                    }
                }
                Err(mpsc::TryRecvError::Empty) => break,
                Err(mpsc::TryRecvError::Disconnected) => {
                    // the worker is gone (it panicked): nothing more will come
                    self.worker = false;
                    self.pending.clear();
                    break;
                }
            }
        }
        self.discard(stale);
        found
    }

    fn receive(&mut self) {
        self.receive_until(None);
    }

    fn discard(&self, stale: Vec<Outcome>) {
        if !stale.is_empty() {
            let (queue, wake) = &*self.shared;
            queue
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .trash
                .extend(stale);
            wake.notify_one();
        }
    }

    /// Blocks until every replan asked for has been received.
    fn wait_idle(&mut self) {
        self.receive();
        while let Some(extra) = self.pending.iter().next().cloned() {
            if let Some(r) = self.receive_until(Some(&extra)) {
                self.ready.insert(extra, r);
            }
        }
    }

    /// The replan from `done` if it was asked for: taken when ready, waited for when
    /// the worker is computing it, and withdrawn (None: the caller computes it) when
    /// the worker has not started it.
    fn take(&mut self, replanner: &Arc<Replanner>, done: &[String]) -> Option<Outcome> {
        let extra = self.extra_of(replanner, done)?;
        self.take_extra(extra)
    }

    /// [`Anticipator::take`] by key.
    fn take_extra(&mut self, extra: Extra) -> Option<Outcome> {
        self.receive();
        if let Some(r) = self.ready.remove(&extra) {
            return Some(r);
        }
        if !self.pending.contains(&extra) {
            return None;
        }
        {
            let mut q = self.shared.0.lock().unwrap_or_else(|e| e.into_inner());
            if let Some(k) = q.waiting.iter().position(|(_, (_, x))| *x == extra) {
                q.waiting.remove(k);
                self.pending.remove(&extra);
                return None;
            }
        }
        // picked up by the worker, so it comes: wait for it
        self.receive_until(Some(&extra))
    }

    /// Whether the replan of `extra` (if it is one of the current request) has been
    /// received and not taken.
    fn is_ready(&mut self, extra: Option<Extra>) -> bool {
        self.receive();
        extra.is_some_and(|x| self.ready.contains_key(&x))
    }
}

impl Drop for Anticipator {
    fn drop(&mut self) {
        // the waiting requests are dropped, the replans not taken go to the worker, and
        // the worker is not waited for: it stops after the replan it is on (it holds
        // only shared, read-only inputs), so dropping an engine never blocks on it
        let (queue, wake) = &*self.shared;
        {
            let mut q = queue.lock().unwrap_or_else(|e| e.into_inner());
            q.waiting.clear();
            q.trash.extend(self.ready.drain().map(|(_, r)| r));
            q.stop = true;
        }
        wake.notify_all();
    }
}

// ---------------------------------------------------------------------------
// Journal
// ---------------------------------------------------------------------------

/// One journal line.
#[derive(Debug, Clone, PartialEq)]
pub enum JournalEntry {
    Primitive {
        id: String,
        ports: Vec<(String, String)>,
        add: Vec<Atom>,
        del: Vec<Atom>,
    },
    Attachment(String),
}

fn atom_json(a: &Atom) -> Value {
    json!([a.name, a.args])
}

fn atom_from(v: &Value) -> Option<Atom> {
    let a = v.as_array()?;
    Some(Atom {
        name: a.first()?.as_str()?.into(),
        args: a
            .get(1)?
            .as_array()?
            .iter()
            .filter_map(|x| x.as_str().map(Into::into))
            .collect(),
    })
}

impl JournalEntry {
    pub(super) fn to_line(&self) -> String {
        let v = match self {
            JournalEntry::Primitive {
                id,
                ports,
                add,
                del,
            } => json!({
                "primitive": id,
                "ports": ports.iter().map(|(k, v)| json!([k, v])).collect::<Vec<_>>(),
                "add": add.iter().map(atom_json).collect::<Vec<_>>(),
                "del": del.iter().map(atom_json).collect::<Vec<_>>(),
            }),
            JournalEntry::Attachment(a) => json!({"attachment": a}),
        };
        v.to_string()
    }

    pub(super) fn parse(line: &str) -> Option<JournalEntry> {
        let v: Value = serde_json::from_str(line).ok()?;
        if let Some(a) = v.get("attachment") {
            return Some(JournalEntry::Attachment(a.as_str()?.to_string()));
        }
        let id = v.get("primitive")?.as_str()?.to_string();
        let ports = v
            .get("ports")?
            .as_array()?
            .iter()
            .filter_map(|p| {
                Some((
                    p.get(0)?.as_str()?.to_string(),
                    p.get(1)?.as_str()?.to_string(),
                ))
            })
            .collect();
        let atoms = |k: &str| -> Option<Vec<Atom>> {
            v.get(k)?.as_array()?.iter().map(atom_from).collect()
        };
        Some(JournalEntry::Primitive {
            id,
            ports,
            add: atoms("add")?,
            del: atoms("del")?,
        })
    }
}

/// Reads a journal's entries (bounded; its header and sequence numbers checked, a torn
/// last line, from a crash mid-write, dropped: see [`super::journal`]).
pub fn read_journal(path: &Path) -> Result<Vec<JournalEntry>, String> {
    super::journal::read(path).map(|j| j.entries.into_iter().map(|(_, e)| e).collect())
}

use super::journal::Journal;

/// Journal settings for [`run_journaled`].
pub struct JournalOptions<'p> {
    pub path: &'p Path,
    /// Replay the existing journal first, then append.
    pub resume: bool,
    /// Simulated crash: stop dead after this many live (journaled) primitives.
    pub crash_after: Option<usize>,
    /// Sleep after each journaled primitive (for kill tests).
    pub step_delay: Option<std::time::Duration>,
}

// ---------------------------------------------------------------------------
// The monitored world
// ---------------------------------------------------------------------------

const HELPERS: &[&str] = &[
    "MoveCamera",
    "ResetDriver",
    "RecordDetection",
    "KeepLeastError",
];

struct Monitor<'a> {
    sim: SimWorld,
    inj: SharedInjector,
    calls: usize,
    paused: bool,
    crashed: bool,
    actions: usize,
    /// Attachments observed done, in order.
    done_order: Vec<String>,
    /// The attachments seen to hold (done by the tree, or behind its back).
    held: HashSet<String>,
    /// How many times the attachments done changed (done, undone, done behind the
    /// tree's back, replaced by a replan): anticipation asks anew when it moves.
    changes: u64,
    attachments_live: Vec<String>,
    journal: Option<&'a mut Journal>,
    replay: std::collections::VecDeque<JournalEntry>,
    replayed: usize,
    crash_after: Option<usize>,
    live_primitives: usize,
    step_delay: Option<std::time::Duration>,
    error: Option<String>,
    /// The engine's anticipator, lent for the tick (see [`Ahead`]).
    ahead: Option<Ahead>,
}

fn resolve(ports: &Ports<'_>) -> Vec<(String, String)> {
    let mut v: Vec<(String, String)> = ports
        .iter()
        .filter_map(|(k, v)| Some((k.to_string(), v?.to_string())))
        .collect();
    v.sort();
    v
}

impl Monitor<'_> {
    /// Notes `a` as done now (last in the done order) unless it already held; whether
    /// it is new.
    fn mark_done(&mut self, a: &str) -> bool {
        if !self.held.insert(a.to_string()) {
            return false;
        }
        self.changes += 1;
        self.done_order.retain(|d| d != a);
        self.done_order.push(a.to_string());
        true
    }

    /// The attachments done that still hold, in done order.
    fn done_now(&self) -> Vec<String> {
        self.done_order
            .iter()
            .filter(|a| {
                self.sim
                    .state
                    .holds_key(&Key::new("attached", &[a.as_str()]))
            })
            .cloned()
            .collect()
    }

    /// The attachments named by an action's `attachment` port that it has just done:
    /// they hold now and did not when last seen (so one undone and done again counts
    /// again, and moves to the end of the done order). Attachments it names that no
    /// longer hold (an undo) are forgotten.
    fn note_attachments(&mut self, ports: &[(String, String)], live: bool) -> Vec<String> {
        let mut new = Vec::new();
        if let Some((_, atts)) = ports.iter().find(|(k, _)| k == "attachment") {
            for a in atts.split('+').filter(|a| !a.is_empty()) {
                let holds = self.sim.state.holds_key(&Key::new("attached", &[a]));
                if !holds {
                    if self.held.remove(a) {
                        self.changes += 1;
                    }
                } else if self.mark_done(a) {
                    if live {
                        self.attachments_live.push(a.to_string());
                    }
                    new.push(a.to_string());
                }
            }
        }
        new
    }
}

impl Monitor<'_> {
    /// Asks for anticipation if the attachments done changed since it last asked.
    fn ask_ahead(&mut self) {
        // a journal being replayed redoes what was done before the crash: no motion
        // gives the worker time, and the request after the tick covers the state
        if !self.replay.is_empty() {
            return;
        }
        if self.ahead.as_ref().is_some_and(|a| a.asked != self.changes) {
            let done = self.done_now();
            let changes = self.changes;
            if let Some(a) = self.ahead.as_mut() {
                a.asked = changes;
                a.ask(&done);
            }
        }
    }
}

impl World for Monitor<'_> {
    fn tick_action(&mut self, id: &str, ports: &mut Ports<'_>) -> Status {
        let s = self.act(id, ports);
        self.ask_ahead();
        s
    }

    fn check_condition(&mut self, id: &str, ports: &Ports<'_>) -> bool {
        self.inj.0.borrow_mut().calls = self.calls;
        self.calls += 1;
        let v = self.sim.check_condition(id, ports);
        if !self.inj.0.borrow().fired.is_empty() {
            self.paused = true;
        }
        v
    }

    fn halt(&mut self, id: &str, ports: &Ports<'_>) {
        self.sim.halt(id, ports)
    }
}

impl Monitor<'_> {
    /// An action ticked in the simulated world: injected faults, the attachments it
    /// did, the journal.
    fn act(&mut self, id: &str, ports: &mut Ports<'_>) -> Status {
        if self.paused || self.crashed || self.error.is_some() {
            self.calls += 1;
            return Status::Running;
        }
        self.inj.0.borrow_mut().calls = self.calls;
        self.calls += 1;
        let journaling = self.journal.is_some();
        let before = if journaling {
            // a copy of the bit set, diffed below: not two whole `State`s per primitive
            // (a 2,000-part run with a journal took 12 minutes instead of 1.5 s)
            Some(self.sim.state.clone())
        } else {
            None
        };
        let s = self.sim.tick_action(id, ports);
        self.actions += 1;
        self.inj.after_action(id, s);
        if !self.inj.0.borrow().fired.is_empty() {
            self.paused = true;
        }
        if s == Status::Success {
            let Some(before) = before else {
                // not journaling: only an attaching action needs its ports resolved
                if !HELPERS.contains(&id) && ports.get("attachment").is_some() {
                    let r = resolve(ports);
                    self.note_attachments(&r, true);
                }
                return s;
            };
            let r = resolve(ports);
            let replaying = !self.replay.is_empty();
            {
                let (add, del) = self.sim.state.changes_since(&before);
                let entry = JournalEntry::Primitive {
                    id: id.to_string(),
                    ports: r.clone(),
                    add,
                    del,
                };
                if replaying {
                    let remaining = self.replay.len();
                    let want = self.replay.pop_front();
                    if want.as_ref() != Some(&entry) {
                        let j = self.journal.as_ref().expect("journaling");
                        self.error = Some(j.mismatch(remaining, want.as_ref(), &entry));
                        return Status::Running;
                    }
                    self.replayed += 1;
                    let new = self.note_attachments(&r, false);
                    for a in new {
                        if self.replay.front() == Some(&JournalEntry::Attachment(a.clone())) {
                            self.replay.pop_front();
                        } else if !self.replay.is_empty() {
                            // the journal goes on without this attachment's record
                            let j = self.journal.as_ref().expect("journaling");
                            self.error = Some(j.missing_attachment(
                                self.replay.len(),
                                self.replay.front(),
                                &a,
                            ));
                            return Status::Running;
                        } else {
                            // the crash fell between the primitive's line and its
                            // attachment's: record the attachment now (it is done, once)
                            let j = self.journal.as_mut().expect("journaling");
                            if let Err(e) = j.append(&JournalEntry::Attachment(a)) {
                                self.error = Some(e);
                            }
                        }
                    }
                } else {
                    let j = self.journal.as_mut().expect("journaling");
                    if let Err(e) = j.append(&entry) {
                        self.error = Some(e);
                        return Status::Running;
                    }
                    let new = self.note_attachments(&r, true);
                    for a in new {
                        if let Err(e) = self
                            .journal
                            .as_mut()
                            .expect("journaling")
                            .append(&JournalEntry::Attachment(a))
                        {
                            self.error = Some(e);
                        }
                    }
                    if let Some(d) = self.step_delay {
                        std::thread::sleep(d);
                    }
                    self.live_primitives += 1;
                    if let Some(k) = self.crash_after
                        && self.live_primitives >= k
                    {
                        self.crashed = true;
                    }
                }
            }
        }
        s
    }
}

// ---------------------------------------------------------------------------
// The run loop
// ---------------------------------------------------------------------------

/// Per-contingency bookkeeping. A contingency is one kind striking one part (or one
/// set of attachments done early) in one step: a fault that keeps recurring there is
/// the same contingency, whose attempts carry over from rung to rung, until the step it
/// struck completes or the plan changes for another contingency.
struct Open {
    attempts: BTreeMap<String, u32>,
    entry: usize,
    last: Observation,
    node: Option<u32>,
    decisions: usize,
    /// The injection instance first seen (reported as the contingency's instance).
    instance: usize,
    /// Its number in the run.
    serial: usize,
    /// A rung-2/3 repair applied (a replan) and not yet seen to fail: its attempt is
    /// counted when the contingency recurs.
    applied: Option<String>,
    /// The attachments of the step it struck (all holding: the world moved past it).
    step: Vec<String>,
    /// The attachments that held when it opened (a step with no attachment of its own,
    /// a placement, is past when any new one holds).
    held_at_open: HashSet<String>,
}

impl Open {
    /// Whether the step it struck has completed.
    fn is_past(&self, held: &HashSet<String>) -> bool {
        if self.step.is_empty() {
            held.iter().any(|a| !self.held_at_open.contains(a))
        } else {
            self.step.iter().all(|a| held.contains(a))
        }
    }
}

/// The identity of a contingency: its kind, the part it struck and the attachments it
/// involves (the step is checked by [`Open::is_past`]).
fn contingency_key(f: &Fired) -> String {
    format!(
        "{}|{}|{}",
        f.name,
        f.part.as_deref().unwrap_or(""),
        f.attachments.join("+")
    )
}

/// The attachments of the step `obs` struck in `plan` (by its `step` port, else the
/// first pending step touching its part).
fn struck_step(
    plan: Option<&MissionPlan>,
    obs: &Observation,
    held: &HashSet<String>,
) -> Vec<String> {
    let Some(plan) = plan else {
        return Vec::new();
    };
    let by_index = obs
        .step
        .and_then(|k| plan.steps.iter().find(|s| s.index == k));
    let step = by_index.or_else(|| {
        let part = obs.part.as_deref()?;
        plan.steps.iter().find(|s| {
            !s.done
                && s.parts.iter().any(|p| p == part)
                && s.attachments.iter().any(|a| !held.contains(a.as_str()))
        })
    });
    step.map(|s| s.attachments.iter().map(|a| a.to_string()).collect())
        .unwrap_or_default()
}

/// Whether `node` lies inside a precompiled repair's decorator of `tree` (a label of
/// `policy`'s repairs): that repair keeps its budget, and the engine escalates only
/// when the failure reaches the root.
fn inside_precompiled(tree: &Tree, node: Option<u32>, policy: &RepairPolicy) -> bool {
    let mut cur = node.and_then(|n| tree.parent(n));
    while let Some(n) = cur {
        let l = tree.label(n);
        if policy.repairs.iter().any(|r| r.label == l) {
            return true;
        }
        cur = tree.parent(n);
    }
    false
}

fn is_covered(tree: &Tree, node: Option<u32>, repair: &str) -> bool {
    let mut cur = node;
    while let Some(n) = cur {
        if tree.label(n) == repair {
            return true;
        }
        cur = tree.parent(n);
    }
    false
}

/// The reusable parts of a run: for Monte Carlo, built once.
pub struct Engine<'p> {
    pub base: &'p Pipeline,
    pub policy: RepairPolicy,
    pub initial: Prepared,
    /// Replans by attachments done (deterministic, so cached).
    cache: HashMap<Vec<String>, Prepared>,
    /// The KB read for replanning: read when the engine is made (with repairs), so a
    /// repair's replan is in-memory work only.
    replanner: Option<Arc<Replanner>>,
    /// Replans computed ahead, when anticipation is on.
    anticipator: Option<Anticipator>,
    /// How to rebuild the pipeline with a part's type changed (`part-substituted`).
    pub retype: Option<Arc<Retype>>,
    /// The look-alike types each part may turn out to be (`asm:mayTurnOutToBe`): the
    /// retypes anticipated while the part's step is in hand.
    look_alikes: Arc<LookAlikes>,
    /// The pipeline the run continues from after a part substitution (none: `base`).
    retyped: Option<Retyped>,
    /// Replans and retypes computed at need (not cached, not anticipated).
    at_need: usize,
    repairs: bool,
    /// The fault kinds the KB declares (what the injector can inject).
    pub catalog: Arc<FaultCatalog>,
    /// The mission's attachments (random out-of-order draws).
    attachments: Vec<String>,
}

impl<'p> Engine<'p> {
    /// Prepares the pipeline's plan (with or without the precompiled repairs).
    pub fn new(base: &'p Pipeline, repairs: bool) -> Result<Engine<'p>, String> {
        let policy = if repairs {
            base.policy.clone()
        } else {
            RepairPolicy {
                repairs: Vec::new(),
                ..base.policy.clone()
            }
        };
        let initial = prepare(
            base.task_plan.clone(),
            &policy,
            Some(base.mission_plan.clone()),
        )?;
        Ok(Engine {
            base,
            policy,
            initial,
            cache: HashMap::new(),
            replanner: if repairs {
                Some(Arc::new(Replanner::new(base)?))
            } else {
                None
            },
            anticipator: None,
            retype: None,
            look_alikes: Arc::new(kb::contingency::look_alike_types(&base.reasoned.model)),
            retyped: None,
            at_need: 0,
            repairs,
            catalog: Arc::new(
                kb::contingency::fault_catalog(&base.reasoned.model).map_err(|ds| diags(&ds))?,
            ),
            attachments: base
                .mission_plan
                .steps
                .iter()
                .flat_map(|s| s.attachments.iter().map(|a| a.to_string()))
                .collect(),
        })
    }

    /// Turns anticipation on or off (see `Anticipator`): with it on, each attachment
    /// done starts, on a worker thread, the replan from the new set of attachments done,
    /// the replans from it with one of the next attachments done early and, when the
    /// engine has a [`Engine::retype`], the pipeline rebuilt with each look-alike type
    /// of the step in hand's parts (each request takes the retype the engine has then).
    /// Off by default (a Monte Carlo trial gains nothing from it: its replans are cached
    /// across trials). Without repairs there is nothing to anticipate.
    pub fn set_anticipation(&mut self, on: bool) {
        self.anticipator = match (&self.replanner, on) {
            (Some(_), true) => Some(
                self.anticipator
                    .take()
                    .unwrap_or_else(|| Anticipator::new(self.policy.clone())),
            ),
            _ => None,
        };
    }

    /// Asks for the replan from `done` ahead of need, for the replans from `done` with
    /// one more attachment done early and for the substitutions of the step in hand
    /// (see `Anticipator`), taking the candidates and the step in the order of the
    /// engine's initial plan (a run takes them along the plan it is executing). A no-op
    /// without anticipation.
    pub fn anticipate(&mut self, done: &[String]) {
        let plan = self.initial.mission_plan.clone();
        self.anticipate_along(done, plan);
    }

    /// The replanner of the pipeline the run continues from: the base's (made on first
    /// use when the engine has none), or the retyped pipeline's.
    fn current_replanner(&mut self) -> Result<Arc<Replanner>, String> {
        if let Some(r) = &self.retyped {
            return r.replanner();
        }
        match &self.replanner {
            Some(r) => Ok(r.clone()),
            None => {
                let r = Arc::new(Replanner::new(self.base)?);
                self.replanner = Some(r.clone());
                Ok(r)
            }
        }
    }

    /// The substitutions in effect plus `part` of type `ty`.
    fn substitutions_with(&self, part: &str, ty: &str) -> Vec<(String, String)> {
        let mut subs = self.substitutions();
        subs.push((part.to_string(), ty.to_string()));
        subs
    }

    /// [`Engine::anticipate`] with the candidates for an early attachment taken along
    /// `plan` (the plan being executed).
    fn anticipate_along(&mut self, done: &[String], plan: Option<Arc<MissionPlan>>) {
        // the same request the monitor makes inside a tick, made now
        if let Some(mut ahead) = self.lend(plan, false, 0) {
            ahead.ask(done);
            self.anticipator = Some(ahead.anticipator);
        }
    }

    /// The look-alike types of the pipeline the run continues from.
    fn current_looks(&self) -> Arc<LookAlikes> {
        match &self.retyped {
            Some(r) => r.look_alikes.clone(),
            None => self.look_alikes.clone(),
        }
    }

    /// The substitutions in effect.
    fn substitutions(&self) -> Vec<(String, String)> {
        self.retyped
            .as_ref()
            .map(|r| r.substitutions.clone())
            .unwrap_or_default()
    }

    /// Lends the anticipator, with what a request needs, to the monitor for a tick
    /// (see [`Ahead`]), or to [`Engine::anticipate_along`] for one request; `None`
    /// without anticipation (or without a replanner).
    fn lend(&mut self, plan: Option<Arc<MissionPlan>>, wait: bool, asked: u64) -> Option<Ahead> {
        self.anticipator.as_ref()?;
        let replanner = self.current_replanner().ok()?;
        let anticipator = self.anticipator.take()?;
        // what the engine's cache holds is not asked for (the base pipeline's only)
        let cached = if self.retyped.is_none() {
            self.cache.keys().cloned().collect()
        } else {
            HashSet::new()
        };
        Some(Ahead {
            anticipator,
            replanner,
            cached,
            retype: self.retype.clone(),
            plan,
            looks: self.retype.as_ref().map(|_| self.current_looks()),
            subs: self.substitutions(),
            wait,
            asked,
        })
    }

    /// Blocks until every replan asked for ahead of need has been computed (a no-op
    /// without anticipation): what a robot's motions give the worker time for, which a
    /// simulated run does not.
    pub fn wait_for_anticipation(&mut self) {
        if let Some(a) = self.anticipator.as_mut() {
            a.wait_idle();
        }
    }

    /// Whether the replan from `done` has been computed ahead of need and not taken.
    pub fn is_anticipated(&mut self, done: &[String]) -> bool {
        self.is_ready(|a, r| a.extra_of(r, done))
    }

    /// Whether the substitution of `part` by type `ty` (with those in effect) from
    /// `done` has been computed ahead of need and not taken.
    pub fn is_substitution_anticipated(&mut self, part: &str, ty: &str, done: &[String]) -> bool {
        let subs = self.substitutions_with(part, ty);
        self.is_ready(|a, r| a.retype_of(r, done, subs))
    }

    /// Whether the replan that `key` names in the current request (given the current
    /// pipeline's replanner) is ready.
    fn is_ready(
        &mut self,
        key: impl FnOnce(&Anticipator, &Arc<Replanner>) -> Option<Extra>,
    ) -> bool {
        let Ok(r) = self.current_replanner() else {
            return false;
        };
        self.anticipator.as_mut().is_some_and(|a| {
            let x = key(a, &r);
            a.is_ready(x)
        })
    }

    /// The pipeline the run continues from after a part substitution, if one happened.
    pub fn retyped(&self) -> Option<&Retyped> {
        self.retyped.as_ref()
    }

    /// The repaired tree of `replanTaskWithNewType`: the pipeline rebuilt with `part`
    /// of type `ty` (and the substitutions already in effect) and replanned from `done`
    /// (anticipated, waited for if still being computed, or computed now). The engine
    /// then continues from the rebuilt pipeline: later replans start from it.
    pub fn substitute(
        &mut self,
        part: &str,
        ty: &str,
        done: &[String],
    ) -> Result<Prepared, String> {
        let subs = self.substitutions_with(part, ty);
        let replanner = self.current_replanner().ok();
        let ahead = match (self.anticipator.as_mut(), &replanner) {
            (Some(a), Some(r)) => a
                .retype_of(r, done, subs.clone())
                .and_then(|x| a.take_extra(x)),
            _ => None,
        };
        let (prepared, retyped) = match ahead {
            Some(r) => {
                let (p, retyped) = r?;
                let retyped =
                    retyped.ok_or_else(|| "a retype came back without its pipeline".to_string())?;
                (p, retyped)
            }
            None => match &self.retype {
                None => return Err(NO_RETYPE.to_string()),
                Some(rt) => {
                    let r = retype_now(rt.as_ref(), &self.policy, &subs, done)?;
                    self.at_need += 1;
                    r
                }
            },
        };
        self.retyped = Some(*retyped);
        Ok(prepared)
    }

    /// The repaired tree of a rung-2/3 repair: the replan from the attachments `done`
    /// (in done order) of the pipeline the run continues from: cached, anticipated
    /// (waited for if still being computed) or computed now.
    pub fn repaired_tree(&mut self, done: &[String]) -> Result<Prepared, String> {
        let replanner = self.current_replanner()?;
        let base = self.retyped.is_none();
        if base && let Some(p) = self.cache.get(done) {
            return Ok(p.clone());
        }
        let ahead = self
            .anticipator
            .as_mut()
            .and_then(|a| a.take(&replanner, done));
        let p = match ahead {
            Some(r) => r?.0,
            None => {
                let p = replanner.replan(&self.policy, done)?;
                self.at_need += 1;
                p
            }
        };
        if base {
            self.cache.insert(done.to_vec(), p.clone());
        }
        Ok(p)
    }

    /// Runs once with `opts`' faults, deciding with `decide`.
    pub fn run(&mut self, opts: &RunOptions, decide: &mut dyn Decide) -> RunReport {
        self.run_inner(opts, decide, None)
    }

    fn run_inner(
        &mut self,
        opts: &RunOptions,
        decide: &mut dyn Decide,
        jopts: Option<(&mut Journal, Vec<JournalEntry>, &JournalOptions<'_>)>,
    ) -> RunReport {
        let mix = MixContext {
            attachments: self.attachments.clone(),
            look_alikes: (*self.look_alikes).clone(),
            weights: opts.mix.clone(),
        };
        let inj = Injector::new(
            self.catalog.clone(),
            &opts.faults,
            opts.fault_rate,
            opts.seed,
            mix,
        )
        .shared();
        let mut cur = self.initial.clone();
        self.retyped = None;
        let (journal, replay, crash_after, step_delay) = match jopts {
            Some((j, r, o)) => (Some(j), r, o.crash_after, o.step_delay),
            None => (None, Vec::new(), None, None),
        };
        let mut sim = SimWorld::at_start(cur.sim(&self.policy));
        sim.keep_log = false;
        sim.add_hook(Box::new(inj.clone()));
        let mut mon = Monitor {
            sim,
            inj: inj.clone(),
            calls: 0,
            paused: false,
            crashed: false,
            actions: 0,
            done_order: Vec::new(),
            held: HashSet::new(),
            changes: 0,
            attachments_live: Vec::new(),
            journal,
            replay: replay.into(),
            replayed: 0,
            crash_after,
            live_primitives: 0,
            step_delay,
            error: None,
            ahead: None,
        };
        let mut report = RunReport {
            mission: self.base.mission_plan.mission.clone(),
            status: "RUNNING".into(),
            goal_reached: false,
            ticks: 0,
            actions: 0,
            attachments_done: Vec::new(),
            contingencies: Vec::new(),
            replans: 0,
            stop_reason: None,
            replayed: 0,
            journaled: 0,
            attachments_live: Vec::new(),
            repair_latencies: Vec::new(),
            replans_at_need: 0,
            world_violations: Vec::new(),
        };
        let at_need_before = self.at_need;
        // when the decision being applied (rung 2 and up) began
        let mut applying: Option<Instant> = None;
        let mut open: HashMap<String, Open> = HashMap::new();
        // root failures answered by a generic retry (no repairs)
        let mut retries = 0usize;
        // contingencies opened so far
        let mut serial = 0usize;
        let mut last_open: Option<String> = None;
        cur.tree.set_trace(true);
        let goal: Vec<Atom> = self.base.task_plan.goal.clone();
        let mut final_status: Option<(&str, Option<String>)> = None;
        if opts.anticipate && self.repairs && self.anticipator.is_none() {
            self.set_anticipation(true);
        }
        // `mon.changes` when the last replan was anticipated
        let mut anticipated: Option<u64> = None;
        while report.ticks < opts.max_ticks {
            if self.anticipator.is_some() && anticipated != Some(mon.changes) {
                anticipated = Some(mon.changes);
                let done = mon.done_now();
                let plan = cur.mission_plan.clone();
                self.anticipate_along(&done, plan);
                if opts.worker_keeps_up {
                    self.wait_for_anticipation();
                }
            }
            let base_call = mon.calls;
            mon.ahead = self.lend(cur.mission_plan.clone(), opts.worker_keeps_up, mon.changes);
            let status = cur.tree.tick_once(&mut mon);
            if let Some(a) = mon.ahead.take() {
                anticipated = Some(a.asked);
                self.anticipator = Some(a.anticipator);
            }
            report.ticks += 1;
            let trace = cur.tree.take_trace();
            if let Some(e) = mon.error.take() {
                cur.tree.halt(&mut mon);
                final_status = Some(("FAILURE", Some(e)));
                break;
            }
            if mon.crashed {
                final_status = Some(("CRASHED", Some("simulated crash".into())));
                break;
            }
            if !mon.sim.violations.is_empty() {
                // the simulated world became physically impossible: an engine fault,
                // which ends the run as failed (never as recovered)
                report.world_violations.append(&mut mon.sim.violations);
                cur.tree.halt(&mut mon);
                final_status = Some((
                    "FAILURE",
                    Some(format!(
                        "world invariant violated {}",
                        report.world_violations[0]
                    )),
                ));
                break;
            }
            mon.paused = false;
            // the world moved past the steps some contingencies struck: they are over
            open.retain(|k, o| {
                if !o.is_past(&mon.held) {
                    return true;
                }
                let c = &mut report.contingencies[o.entry];
                if c.outcome == "pending" {
                    c.outcome = "recovered".into();
                }
                if last_open.as_deref() == Some(k.as_str()) {
                    last_open = None;
                }
                false
            });
            let fired = inj.take_fired();
            // the action to take after this tick: None, resume, or a decision to apply
            let mut apply: Option<(String, Decision)> = None;
            if !fired.is_empty() {
                let leaves: Vec<u32> = trace
                    .iter()
                    .filter(|e| e.status != Status::Idle && cur.tree.leaf_id(e.node).is_some())
                    .map(|e| e.node)
                    .collect();
                for f in fired {
                    // a state deviation: attachments done behind the plan's back
                    for a in &f.attachments {
                        mon.mark_done(a);
                    }
                    let node = f
                        .call
                        .checked_sub(base_call)
                        .and_then(|k| leaves.get(k).copied());
                    let obs = observation(&f, node, &cur.tree, &mon.sim.state);
                    let key = contingency_key(&f);
                    let o = open.entry(key.clone()).or_insert_with(|| Open {
                        attempts: BTreeMap::new(),
                        entry: usize::MAX,
                        step: struck_step(cur.mission_plan.as_deref(), &obs, &mon.held),
                        held_at_open: mon.held.clone(),
                        last: obs.clone(),
                        node,
                        decisions: 0,
                        instance: f.instance,
                        serial: {
                            serial += 1;
                            serial - 1
                        },
                        applied: None,
                    });
                    // it recurred after a replan: the replan did not clear it. (A
                    // rung-1 repair is the tree's own: it runs its attempts, and is
                    // spent when the failure reaches the root, counted there.)
                    if let Some(r) = o.applied.take() {
                        *o.attempts.entry(r).or_default() += 1;
                    }
                    o.node = node;
                    o.last = Observation {
                        attempts: o.attempts.clone(),
                        ..obs
                    };
                    last_open = Some(key.clone());
                    let t = Instant::now();
                    let decided = self.decide_for(decide, &mut report, o, &f, opts.max_decisions);
                    match decided {
                        Err(e) => {
                            final_status = Some(("STOPPED", Some(e)));
                            break;
                        }
                        Ok(d) if opts.stop_at_first_fault => {
                            let _ = d;
                            report.repair_latencies.push(t.elapsed());
                            final_status = Some((
                                "FAILURE",
                                Some(format!(
                                    "{} observed (no repairs: the first failure ends the run)",
                                    f.name
                                )),
                            ));
                            break;
                        }
                        Ok(d) => {
                            let rung = d.rung.unwrap_or(4);
                            // a replan waits while a precompiled repair around the
                            // failing node still has its budget (the failure reaching
                            // the root says it is spent); a stop does not wait
                            // (a state deviation failed no node: nothing retries it)
                            let deferred = rung < 4
                                && d.repair.is_some()
                                && f.symptom != Symptom::StateDeviation
                                && inside_precompiled(&cur.tree, node, &self.policy);
                            if self.repairs && rung >= 2 && !deferred && apply.is_none() {
                                applying = Some(t);
                            } else {
                                report.repair_latencies.push(t.elapsed());
                            }
                            if !self.repairs {
                                continue;
                            }
                            if rung >= 2 && !deferred && apply.is_none() {
                                apply = Some((key.clone(), d));
                            } else if rung == 1
                                && d.repair.as_deref() == Some("resetDriverAndRetry")
                                && !is_covered(&cur.tree, node, "resetDriverAndRetry")
                            {
                                // not precompiled here (a transport inside another
                                // repair's subtree): the engine resets the driver now, so
                                // the enclosing retry does not meet the dropout again
                                inj.clear_by(crate::bt::synth::RESET_DRIVER);
                                let e = report.contingencies.len() - 1;
                                report.contingencies[e].applied = Some(
                                    "resetDriverAndRetry: driver reset by the engine, tree resumed"
                                        .into(),
                                );
                            }
                        }
                    }
                }
                if final_status.is_some() {
                    break;
                }
            }
            if apply.is_none() && status == Status::Failure {
                if !self.repairs {
                    if retries < opts.retry_limit {
                        // the generic retry: tick the root again, no ladder
                        retries += 1;
                        continue;
                    }
                    final_status = Some((
                        "FAILURE",
                        Some(if opts.retry_limit > 0 {
                            format!(
                                "the tree failed after {} generic retries (no repairs)",
                                opts.retry_limit
                            )
                        } else {
                            "the tree failed (repairs off)".into()
                        }),
                    ));
                    break;
                }
                let Some(key) = last_open.clone().filter(|k| open.contains_key(k)) else {
                    final_status = Some((
                        "FAILURE",
                        Some("the tree failed with no observed contingency".into()),
                    ));
                    break;
                };
                let o = open.get_mut(&key).expect("open");
                let prev = report.contingencies[o.entry].clone();
                // the rung-1 repair did not hold: exhausted if precompiled here, else one attempt used
                if let (Some(1), Some(r)) = (prev.decision.rung, &prev.decision.repair) {
                    let max = prev.decision.max_attempts.unwrap_or(1);
                    let covered = is_covered(&cur.tree, o.node, r);
                    let a = o.attempts.entry(r.clone()).or_default();
                    if covered {
                        // the precompiled retry ran out: its attempts are spent
                        *a = (*a).max(max);
                    } else {
                        *a += 1
                    }
                } else if let Some(r) = o.applied.take() {
                    // a replan whose tree failed again
                    *o.attempts.entry(r).or_default() += 1;
                }
                o.last.attempts = o.attempts.clone();
                let mut f = fired_of(&prev);
                f.instance = o.instance;
                let t = Instant::now();
                let decided = self.decide_for(decide, &mut report, o, &f, opts.max_decisions);
                match &decided {
                    Ok(d) if d.rung.unwrap_or(4) >= 2 => applying = Some(t),
                    _ => report.repair_latencies.push(t.elapsed()),
                }
                match decided {
                    Err(e) => {
                        final_status = Some(("STOPPED", Some(e)));
                        break;
                    }
                    Ok(d) if d.rung == Some(1) => {
                        // engine-applied local repair, then resume
                        let r = d.repair.clone().unwrap_or_default();
                        if r == "resetDriverAndRetry" {
                            inj.clear_by(crate::bt::synth::RESET_DRIVER);
                        }
                        let e = report.contingencies.len() - 1;
                        report.contingencies[e].applied =
                            Some(format!("{r}: repair steps re-achieved, tree resumed"));
                        continue;
                    }
                    Ok(d) => apply = Some((key, d)),
                }
            }
            if let Some((key, d)) = apply {
                cur.tree.halt(&mut mon);
                let e = open[&key].entry;
                let rung = d.rung.unwrap_or(4);
                let repair = d.repair.clone().unwrap_or_default();
                if rung >= 4 || d.repair.is_none() {
                    if let Some(t) = applying.take() {
                        report.repair_latencies.push(t.elapsed());
                    }
                    report.contingencies[e].outcome = "stopped".into();
                    report.contingencies[e].applied = Some(match &d.missing_knowledge {
                        Some(m) => format!("stopped safely; missing knowledge reported: {m}"),
                        None => "stopped safely; handed to the operator".into(),
                    });
                    final_status = Some((
                        "STOPPED",
                        Some(format!("{}: {}", report.contingencies[e].name, repair)),
                    ));
                    break;
                }
                let done = mon.done_now();
                let obs = open[&key].last.clone();
                let next = if repair == "replanTaskWithNewType" {
                    let (Some(part), Some(ty)) = (obs.part.clone(), obs.observed_type.clone())
                    else {
                        final_status = Some((
                            "STOPPED",
                            Some("part-substituted without part or type".into()),
                        ));
                        break;
                    };
                    let r = self.substitute(&part, &ty, &done);
                    if r.is_ok() {
                        inj.adopt_type(&part);
                    }
                    r
                } else {
                    self.repaired_tree(&done)
                };
                if let Some(t) = applying.take() {
                    // the tree is ready to tick (the simulated world's restart below is
                    // the simulator's, not the robot's)
                    report.repair_latencies.push(t.elapsed());
                }
                match next {
                    Err(err) => {
                        report.contingencies[e].outcome = "stopped".into();
                        final_status = Some(("STOPPED", Some(format!("{repair} failed: {err}"))));
                        break;
                    }
                    Ok(p) => {
                        report.replans += 1;
                        let what = describe(
                            &repair,
                            &p,
                            &done,
                            obs.observed_type.as_deref(),
                            obs.part.as_deref(),
                        );
                        report.contingencies[e].applied = Some(what);
                        // the plan changed: the other contingencies are over (this one
                        // recurs in the new tree or its step completes)
                        open.retain(|k, _| *k == key);
                        if let Some(o) = open.get_mut(&key) {
                            o.applied = Some(repair.clone());
                            o.held_at_open = done.iter().cloned().collect();
                            o.step =
                                struck_step(p.mission_plan.as_deref(), &o.last, &o.held_at_open);
                        }
                        cur = p;
                        cur.tree.set_trace(true);
                        let mut sim = SimWorld::at_start(cur.sim(&self.policy));
                        sim.keep_log = false;
                        sim.add_hook(Box::new(inj.clone()));
                        let old = std::mem::replace(&mut mon.sim, sim);
                        report.actions += old.recorded;
                        mon.held = done.iter().cloned().collect();
                        mon.done_order = done;
                        mon.changes += 1;
                    }
                }
                continue;
            }
            match status {
                Status::Success => {
                    final_status = Some(("SUCCESS", None));
                    break;
                }
                Status::Failure => unreachable!("handled above"),
                _ => {}
            }
        }
        let (st, why) = final_status.unwrap_or((
            "FAILURE",
            Some(format!(
                "no result after {}",
                crate::diag::count(opts.max_ticks, "tick")
            )),
        ));
        report.status = st.to_string();
        report.stop_reason = why;
        report.replans_at_need = self.at_need - at_need_before;
        report.actions += mon.sim.recorded;
        report.goal_reached = mon.sim.all_hold(&goal);
        if report.status == "SUCCESS" && !report.goal_reached {
            report.status = "FAILURE".into();
            report.stop_reason = Some("the tree succeeded but the goal does not hold".into());
        }
        report.attachments_done = mon.sim.attachments_done();
        for c in &mut report.contingencies {
            if c.outcome == "pending" {
                c.outcome = if report.status == "SUCCESS" {
                    "recovered".into()
                } else {
                    "unresolved".into()
                };
            }
        }
        if let Some(j) = mon.journal.as_ref()
            && !mon.replay.is_empty()
            && report.status != "CRASHED"
            && (report.status == "SUCCESS" || report.stop_reason.is_none())
        {
            // the run ended before its journal did: not this run's journal
            report.status = "FAILURE".into();
            report.stop_reason = Some(j.past_the_end(mon.replay.len()));
        }
        report.replayed = mon.replayed;
        report.journaled = mon.journal.as_ref().map(|j| j.written).unwrap_or(0);
        report.attachments_live = std::mem::take(&mut mon.attachments_live);
        report
    }

    fn decide_for(
        &self,
        decide: &mut dyn Decide,
        report: &mut RunReport,
        o: &mut Open,
        f: &Fired,
        max_decisions: usize,
    ) -> Result<Decision, String> {
        o.decisions += 1;
        if o.decisions > max_decisions {
            // a safe stop, labelled as such: the ladder did not end it
            if o.entry != usize::MAX {
                report.contingencies[o.entry].outcome = "stopped".into();
                report.contingencies[o.entry].applied = Some(format!(
                    "stopped safely at the decision cap ({max_decisions} decisions)"
                ));
            }
            return Err(format!(
                "decision cap: more than {max_decisions} decisions for {} (safe stop; RunOptions::max_decisions)",
                f.name
            ));
        }
        let d = decide
            .decide(&o.last)
            .map_err(|e| format!("cannot decide on {}: {e}", f.name))?;
        if o.entry != usize::MAX && report.contingencies[o.entry].decision.repair == d.repair {
            report.contingencies[o.entry].observations += 1;
            report.contingencies[o.entry].attempts = o.attempts.clone();
            return Ok(d);
        }
        if o.entry != usize::MAX {
            report.contingencies[o.entry].outcome = "escalated".into();
        }
        report.contingencies.push(Explained {
            name: f.name.clone(),
            instance: o.instance,
            contingency: o.serial,
            node: o.last.node.clone(),
            node_id: o.last.node_id.clone(),
            symptom: o.last.symptom,
            skill: o.last.skill.clone(),
            part: o.last.part.clone(),
            attachments: o.last.attachments.clone(),
            observed_type: o.last.observed_type.clone(),
            decision: d.clone(),
            outcome: "pending".into(),
            observations: 1,
            attempts: o.attempts.clone(),
            applied: None,
        });
        o.entry = report.contingencies.len() - 1;
        Ok(d)
    }
}

fn fired_of(e: &Explained) -> Fired {
    Fired {
        instance: e.instance,
        name: e.name.clone(),
        symptom: e.symptom,
        skill: e.skill.clone().unwrap_or_default(),
        leaf: e.node_id.clone(),
        ports: Vec::new(),
        part: e.part.clone(),
        attachments: e.attachments.clone(),
        observed_type: e.observed_type.clone(),
        call: 0,
    }
}

fn describe(
    repair: &str,
    p: &Prepared,
    done: &[String],
    ty: Option<&str>,
    part: Option<&str>,
) -> String {
    let steps: Vec<String> = p.plan.tasks.iter().map(|t| t.label.clone()).collect();
    let mut s = match repair {
        "replanTaskWithNewType" => format!(
            "{} is a {}: replanned the remaining tasks with the new type",
            part.unwrap_or("?"),
            ty.unwrap_or("?")
        ),
        _ => format!("{repair}: replanned from done [{}]", done.join(", ")),
    };
    if let Some(c) = p.mission_plan.as_ref().and_then(|m| m.contingency.as_ref()) {
        if !c.undone.is_empty() {
            s += &format!("; undo {}", c.undone.join(", "));
        }
        if !c.regrounded.is_empty() {
            s += &format!(
                "; pi-hat re-grounds {}",
                c.regrounded
                    .iter()
                    .map(|r| r.attachment.clone())
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
    }
    let skills: Vec<String> = p
        .plan
        .primitives
        .iter()
        .map(|x| x.name.to_string())
        .collect();
    s += &format!(
        "; steps: {}; primitives: {}",
        steps.join(" -> "),
        skills.join(",")
    );
    s
}

fn observation(f: &Fired, node: Option<u32>, tree: &Tree, state: &SimState) -> Observation {
    let step = f
        .ports
        .iter()
        .find(|(k, _)| k == "step")
        .and_then(|(_, v)| v.strip_prefix('s')?.parse().ok());
    let mut facts: Vec<Atom> = Vec::new();
    if let Some(part) = &f.part {
        facts = state.atoms_mentioning(part);
    }
    for a in &f.attachments {
        if state.holds_key(&Key::new("attached", &[a.as_str()])) {
            facts.push(Atom {
                name: "attached".into(),
                args: vec![a.into()],
            });
        }
    }
    Observation {
        fault: f.name.clone(),
        node: node.map(|n| tree.path(n)).unwrap_or_default(),
        node_id: node
            .and_then(|n| tree.leaf_id(n))
            .unwrap_or(&f.leaf)
            .to_string(),
        symptom: f.symptom,
        skill: (!f.skill.is_empty()).then(|| f.skill.clone()),
        primitive: crate::bt::synth::action_id(&f.leaf)
            .get(..0)
            .map(|_| lower_first(&f.leaf)),
        step,
        attachments: f.attachments.clone(),
        part: f.part.clone(),
        observed_type: f.observed_type.clone(),
        facts,
        attempts: BTreeMap::new(),
    }
}

fn lower_first(s: &str) -> String {
    let mut c = s.chars();
    match c.next() {
        Some(f) => f.to_lowercase().collect::<String>() + c.as_str(),
        None => String::new(),
    }
}

/// Runs the pipeline's plan with faults, deciding with `decide`.
pub fn run_with_faults(
    p: &Pipeline,
    opts: &RunOptions,
    decide: &mut dyn Decide,
    retype: Option<Arc<Retype>>,
) -> Result<RunReport, String> {
    let mut e = Engine::new(p, opts.repairs)?;
    e.retype = retype;
    Ok(e.run(opts, decide))
}

/// Runs with a journal: every finished primitive and attachment is appended and synced
/// before the next begins; with `resume`, the journal is replayed first (the simulated
/// primitives re-run and are checked against it; they are not journaled again), and the
/// run continues live after its end.
pub fn run_journaled(
    p: &Pipeline,
    opts: &RunOptions,
    decide: &mut dyn Decide,
    retype: Option<Arc<Retype>>,
    j: &JournalOptions<'_>,
) -> Result<RunReport, String> {
    let how = super::journal::JournalOpen {
        resume: j.resume,
        overwrite: true,
        identity: None,
    };
    run_journaled_with(p, opts, decide, retype, j, &how).map_err(|e| e.to_string())
}

/// [`run_journaled`] with the journal opened as `how` says (locked; a non-empty one
/// refused unless `how.overwrite`; its identity written or checked): the journal's
/// refusals are [`super::journal::OpenError`]s, the rest strings.
pub fn run_journaled_with(
    p: &Pipeline,
    opts: &RunOptions,
    decide: &mut dyn Decide,
    retype: Option<Arc<Retype>>,
    j: &JournalOptions<'_>,
    how: &super::journal::JournalOpen,
) -> Result<RunReport, super::journal::OpenError> {
    let how = super::journal::JournalOpen {
        resume: j.resume,
        ..how.clone()
    };
    let (mut journal, replay) = super::journal::open(j.path, &how)?;
    let internal = |message: String| super::journal::OpenError {
        message,
        hint: None,
        user: false,
    };
    let mut e = Engine::new(p, opts.repairs).map_err(internal)?;
    e.retype = retype;
    let r = e.run_inner(opts, decide, Some((&mut journal, replay, j)));
    Ok(r)
}
