//! Properties across the whole pipeline, on generated missions (`asmkb::generate`, the
//! library side of `asmkb generate`): KB + rules -> mission plan -> HTN task plan ->
//! behavior tree -> runs in the simulated world with faults injected.
//!
//! - every mission plan (and every replan from a prefix of it) respects every
//!   must-precede link of its problem, and every blocked-by relation of the mission;
//! - the HTN validator accepts every task plan the planner returns (the first one and
//!   the engine's replans from a prefix);
//! - writing, reading and writing a synthesized tree (with and without the precompiled
//!   repairs) gives the same bytes;
//! - in fault-injected runs (random rates and seeds, and an out-of-order attachment),
//!   read from the run's journal: no attachment is done while it is done (a redo only
//!   after an undo), an irreversible attachment is never undone, the journal's final
//!   state is the report's, and a run that reports success has every attachment done.
//!
//! Each case builds the pipeline through `asmkb::workspace::Workspace::pipeline`, as the binary does:
//! the KB (the store cannot be copied, so it is loaded per mission) and the rules are
//! the slow part, so the cases are few (`CASES`) and small (2-40 parts); the settings
//! and the built pipelines are kept per thread, so shrinking does not rebuild them.
//! Some generated placings are turned into gluings, the irreversible attachment type.

use std::cell::RefCell;
use std::collections::{BTreeSet, HashMap};
use std::hash::{Hash, Hasher};
use std::path::PathBuf;
use std::rc::Rc;
use std::sync::OnceLock;

use asmkb::bt::{self, RepairPolicy, read_xml, write_xml};
use asmkb::contingency::FaultSpec;
use asmkb::contingency::engine::{
    JournalEntry, JournalOptions, RunOptions, read_journal, run_journaled,
};
use asmkb::generate::{GenSpec, Shape, generate};
use asmkb::htn;
use asmkb::kb::contingency::Reasoner;
use asmkb::mission_planner::{self, MissionPlan, PlanProblem, StepKind};
use asmkb::workspace::{MissionSource, Pipeline, Workspace};
use proptest::prelude::*;

/// Cases per property: each builds a whole pipeline (about half a second in a debug
/// build). `PROPTEST_CASES=N` runs more.
const CASES: u32 = 16;

fn cases() -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(CASES)
}

/// A generated mission: the generator's settings, and which placings become gluings.
#[derive(Debug, Clone)]
struct Gen {
    spec: GenSpec,
    glued: Vec<bool>,
}

fn shape() -> impl Strategy<Value = Shape> {
    prop_oneof![
        Just(Shape::Chain),
        Just(Shape::Tree),
        Just(Shape::Layered),
        Just(Shape::Random),
    ]
}

fn gen_mission() -> impl Strategy<Value = Gen> {
    (
        2usize..=40,
        any::<u64>(),
        shape(),
        0usize..=2,
        proptest::collection::vec(proptest::bool::weighted(0.2), 40),
    )
        .prop_map(|(parts, seed, shape, fasteners, glued)| Gen {
            spec: GenSpec {
                parts,
                seed,
                shape,
                fasteners,
            },
            glued,
        })
}

impl Gen {
    /// The mission text: the generator's, with the chosen placings glued.
    fn text(&self) -> String {
        let mut k = 0;
        let mut out = String::new();
        for line in generate(&self.spec).lines() {
            if line.contains("type: placing") {
                let glue = self.glued.get(k).copied().unwrap_or(false);
                k += 1;
                if glue {
                    out += &line.replace("type: placing", "type: gluing");
                    out.push('\n');
                    continue;
                }
            }
            out += line;
            out.push('\n');
        }
        out
    }
}

/// The settings every case shares, made once.
fn settings() -> &'static (Workspace, PathBuf) {
    static S: OnceLock<(Workspace, PathBuf)> = OnceLock::new();
    S.get_or_init(|| {
        let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        let ws = Workspace::shipped(root);
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("pipeline_props");
        std::fs::create_dir_all(&dir).expect("tmp dir");
        (ws, dir)
    })
}

thread_local! {
    static BUILT: RefCell<HashMap<u64, Rc<Built>>> = RefCell::new(HashMap::new());
}

/// A built pipeline with its problem and the mission file it was read from.
struct Built {
    p: Pipeline,
    problem: PlanProblem,
    mission: PathBuf,
}

fn hash_of(text: &str) -> u64 {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    text.hash(&mut h);
    h.finish()
}

/// The pipeline of `g`, built once per thread.
fn build(g: &Gen) -> Rc<Built> {
    let text = g.text();
    let key = hash_of(&text);
    if let Some(b) = BUILT.with(|c| c.borrow().get(&key).cloned()) {
        return b;
    }
    let (ws, dir) = settings();
    let path = dir.join(format!("gen-{key:016x}.yaml"));
    std::fs::write(&path, &text).expect("write mission");
    let p = ws
        .pipeline(MissionSource::File(&path), &[])
        .unwrap_or_else(|f| panic!("the pipeline failed on\n{text}\n{f:?}"));
    let problem = p
        .reasoned
        .kb
        .plan_problem(&p.reasoned.model)
        .expect("problem");
    let b = Rc::new(Built {
        p,
        problem,
        mission: path,
    });
    BUILT.with(|c| c.borrow_mut().insert(key, b.clone()));
    b
}

// ---------------------------------------------------------------------------
// Mission plans
// ---------------------------------------------------------------------------

/// The step of each attachment (each in exactly one step).
fn step_of(plan: &MissionPlan) -> Result<HashMap<String, usize>, TestCaseError> {
    let mut of = HashMap::new();
    for s in &plan.steps {
        if s.kind == StepKind::Undo {
            continue;
        }
        for a in &s.attachments {
            prop_assert!(
                of.insert(a.to_string(), s.index).is_none(),
                "{} in two steps",
                a
            );
        }
    }
    Ok(of)
}

fn same_group(p: &PlanProblem, a: usize, b: usize) -> bool {
    p.stability_groups
        .iter()
        .chain(&p.same_motion)
        .any(|g| g.members.contains(&a) && g.members.contains(&b))
}

/// Every must-precede link between attachments still to do is respected, and every
/// blocked-by relation of the mission (`a` blocked by part `x`: `a` comes before every
/// other attachment involving `x`).
fn check_precedence(
    p: &PlanProblem,
    plan: &MissionPlan,
    done: &BTreeSet<usize>,
) -> Result<(), TestCaseError> {
    let of = step_of(plan)?;
    for (i, a) in p.attachments.iter().enumerate() {
        prop_assert!(
            of.contains_key(&a.id) || done.contains(&i),
            "{} is in no step",
            a.id
        );
    }
    for e in &p.must_precede {
        if done.contains(&e.before) || done.contains(&e.after) {
            continue;
        }
        let (b, a) = (
            of[&p.attachments[e.before].id],
            of[&p.attachments[e.after].id],
        );
        let (bid, aid) = (&p.attachments[e.before].id, &p.attachments[e.after].id);
        if b == a {
            prop_assert!(
                same_group(p, e.before, e.after),
                "{} and {} share step {} but no group",
                bid,
                aid,
                b
            );
        } else {
            prop_assert!(
                b < a,
                "{} (step {}) must precede {} (step {})",
                bid,
                b,
                aid,
                a
            );
        }
    }
    Ok(())
}

/// The mission's blocked-by relations, read from the text: (attachment, part).
fn blocked_by(text: &str) -> Vec<(String, String)> {
    let m = asmkb::mission::parse_mission("gen.yaml", text).expect("parse");
    m.blocked_by
        .iter()
        .map(|b| (b.attachment.value.clone(), b.part.value.clone()))
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases()))]

    #[test]
    fn every_mission_plan_respects_every_precedence(g in gen_mission(), cut in 0usize..100) {
        let b = build(&g);
        let p = &b.problem;
        let plan = &b.p.mission_plan;
        check_precedence(p, plan, &BTreeSet::new())?;
        // the mission's own words, independently of the rules that derived the links
        let of = step_of(plan)?;
        let index: HashMap<&str, usize> =
            p.attachments.iter().enumerate().map(|(i, a)| (a.id.as_str(), i)).collect();
        for (a, x) in blocked_by(&g.text()) {
            for (j, other) in p.attachments.iter().enumerate() {
                if other.id == a || !other.parts.contains(&x) || same_group(p, index[a.as_str()], j) {
                    continue;
                }
                prop_assert!(
                    of[&a] < of[&other.id],
                    "{} is blocked by {}, yet {} (involving {}) comes first", a, x, other.id, x
                );
            }
        }
        // replanning from a prefix of the plan continues it and keeps the links
        let order: Vec<usize> = plan
            .steps
            .iter()
            .flat_map(|s| s.attachments.iter().map(|a| index[a.as_str()]))
            .collect();
        let k = cut % (order.len() + 1);
        let done: Vec<usize> = order[..k].to_vec();
        let re = mission_planner::replan(p, &done).expect("replan from a prefix of pi");
        prop_assert!(re.contingency.is_none(), "a prefix of pi is not a contingency");
        check_precedence(p, &re, &done.iter().copied().collect())?;
    }

    #[test]
    fn the_validator_accepts_every_task_plan(g in gen_mission(), cut in 0usize..100) {
        let b = build(&g);
        let tp = &b.p.task_plan;
        prop_assert!(htn::validate(tp).is_ok(), "{:?}", htn::validate(tp).err());
        prop_assert_eq!(tp.tasks.len(), b.p.mission_plan.steps.len());
        // the engine's replan from a prefix of the attachments done
        let order: Vec<String> = b
            .p
            .mission_plan
            .steps
            .iter()
            .flat_map(|s| s.attachments.iter().map(|a| a.to_string()))
            .collect();
        let k = cut % (order.len() + 1);
        let re = asmkb::contingency::engine::replan(&b.p, &b.p.policy, &order[..k])
            .map_err(TestCaseError::fail)?;
        prop_assert!(htn::validate(&re.plan).is_ok(), "replan from {:?}: {:?}", &order[..k], htn::validate(&re.plan).err());
    }

    #[test]
    fn writing_a_read_tree_gives_the_same_bytes(g in gen_mission()) {
        let b = build(&g);
        let bare = RepairPolicy { repairs: Vec::new(), ..b.p.policy.clone() };
        for (what, policy) in [("with repairs", &b.p.policy), ("without repairs", &bare)] {
            let doc = bt::synthesize(&b.p.task_plan, policy).expect("synthesis");
            let xml = write_xml(&doc);
            let back = read_xml(&xml).map_err(|e| TestCaseError::fail(format!("{what}: {e:?}")))?;
            prop_assert_eq!(back.node_count(), doc.node_count(), "{}", what);
            let again = write_xml(&back);
            prop_assert!(again == xml, "{}: write(read(write(tree))) differs", what);
        }
    }
}

// ---------------------------------------------------------------------------
// Fault-injected runs
// ---------------------------------------------------------------------------

/// One fault-injected run: the rate, the seed, and an attachment (by index, modulo the
/// mission's) done out of order at the first action, or none.
#[derive(Debug, Clone)]
struct Faults {
    rate: f64,
    seed: u64,
    out_of_order: Option<usize>,
}

fn faults() -> impl Strategy<Value = Faults> {
    (
        prop_oneof![1 => Just(0.0), 3 => 0.0f64..0.3],
        any::<u64>(),
        proptest::option::weighted(0.5, 0usize..1000),
    )
        .prop_map(|(rate, seed, out_of_order)| Faults {
            rate,
            seed,
            out_of_order,
        })
}

/// Where the runs' journals go: a RAM disk when there is one (the journal syncs every
/// line, which is all the run's time on a disk).
fn journal_dir() -> PathBuf {
    let shm = PathBuf::from("/dev/shm");
    if shm.is_dir() {
        shm
    } else {
        settings().1.clone()
    }
}

/// Replays the journal's state changes and checks the attachment invariants; returns
/// the attachments done at the end.
fn check_journal(
    b: &Built,
    journal: &[JournalEntry],
    attaching: &BTreeSet<String>,
) -> Result<BTreeSet<String>, TestCaseError> {
    let reversible: HashMap<&str, bool> = b
        .problem
        .attachments
        .iter()
        .map(|a| (a.id.as_str(), a.reversible))
        .collect();
    let mut attached: BTreeSet<String> =
        b.p.task_plan
            .initial
            .0
            .iter()
            .filter(|a| a.name == "attached")
            .filter_map(|a| a.args.first().map(|x| x.to_string()))
            .collect();
    let mut dones: HashMap<String, usize> = HashMap::new();
    let mut undos: HashMap<String, usize> = HashMap::new();
    for (n, e) in journal.iter().enumerate() {
        let JournalEntry::Primitive {
            id,
            ports,
            add,
            del,
        } = e
        else {
            continue;
        };
        if attaching.contains(id) {
            let atts = ports
                .iter()
                .find(|(k, _)| k == "attachment")
                .map(|(_, v)| v.as_str())
                .unwrap_or("");
            for a in atts.split('+').filter(|a| !a.is_empty()) {
                prop_assert!(
                    !attached.contains(a),
                    "entry {}: {} ran for {}, which was already done",
                    n + 1,
                    id,
                    a
                );
            }
        }
        for d in del.iter().filter(|d| d.name == "attached") {
            let a = d.args[0].as_str();
            prop_assert!(
                reversible.get(a).copied().unwrap_or(false),
                "entry {}: irreversible {} undone by {}",
                n + 1,
                a,
                id
            );
            attached.remove(a);
            *undos.entry(a.to_string()).or_default() += 1;
        }
        for x in add.iter().filter(|x| x.name == "attached") {
            let a = &x.args[0];
            prop_assert!(
                attached.insert(a.to_string()),
                "entry {}: {} added twice",
                n + 1,
                a
            );
            *dones.entry(a.to_string()).or_default() += 1;
        }
    }
    for (a, n) in &dones {
        let u = undos.get(a).copied().unwrap_or(0);
        prop_assert!(*n <= 1 + u, "{} done {} times, undone {} times", a, n, u);
    }
    Ok(attached)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases()))]

    #[test]
    fn fault_runs_never_redo_an_attachment_nor_undo_an_irreversible_one(
        g in gen_mission(),
        f in faults(),
    ) {
        let b = build(&g);
        let all: BTreeSet<String> = b.problem.attachments.iter().map(|a| a.id.clone()).collect();
        let mut specs = Vec::new();
        if let Some(k) = f.out_of_order {
            let a = &b.problem.attachments[k % b.problem.attachments.len()].id;
            specs.push(FaultSpec::parse(&format!("out-of-order@{a}")).expect("spec"));
        }
        let opts = RunOptions {
            faults: specs,
            fault_rate: f.rate,
            seed: f.seed,
            ..RunOptions::default()
        };
        // the primitives whose effects attach (screw, press, ...), by action ID
        let attaching: BTreeSet<String> = b
            .p
            .task_plan
            .primitives
            .iter()
            .filter(|p| p.add().iter().any(|a| a.name == "attached"))
            .map(|p| bt::synth::action_id(&p.name))
            .collect();
        let (ws, _) = settings();
        let journal = journal_dir().join(format!(
            "run-{:016x}-{:?}.journal",
            hash_of(&format!("{g:?}{f:?}")),
            std::thread::current().id()
        ));
        let mut decide = Reasoner::new(&b.p.reasoned.kb, &b.p.reasoned.model).expect("reasoner");
        let rt = asmkb::contingency::setup::retyper(ws, &b.mission);
        let j = JournalOptions { path: &journal, resume: false, crash_after: None, step_delay: None };
        let report = run_journaled(&b.p, &opts, &mut decide, Some(rt.clone()), &j)
            .map_err(TestCaseError::fail)?;
        let entries = read_journal(&journal).map_err(TestCaseError::fail)?;
        let _ = std::fs::remove_file(&journal);
        let end = check_journal(&b, &entries, &attaching)?;
        let reported: BTreeSet<String> = report.attachments_done.iter().cloned().collect();
        prop_assert_eq!(&end, &reported, "the journal's final state is the report's");
        if report.success() {
            prop_assert_eq!(&reported, &all, "a successful run has every attachment done");
        }
        // and without journaling, the same run ends the same way
        let mut decide = Reasoner::new(&b.p.reasoned.kb, &b.p.reasoned.model).expect("reasoner");
        let plain = asmkb::contingency::engine::run_with_faults(&b.p, &opts, &mut decide, Some(rt))
            .map_err(TestCaseError::fail)?;
        prop_assert_eq!(&plain.status, &report.status);
        prop_assert_eq!(&plain.attachments_done, &report.attachments_done);
    }
}
