//! Scaling curves: every pipeline stage on generated missions of 10, 100, 1,000 and
//! 10,000 parts (`asmkb generate --shape layered --fasteners 1`, seed 1: tiles stacked in
//! layers, each screwed by its own screw), one criterion group per stage, one benchmark
//! per size (`BenchmarkId::from_parameter(parts)`):
//!
//! - `scale/load`: the shipped KB and the mission file into the store (`Workspace::load`);
//! - `scale/rules`: rule materialization over the loaded KB (`materialize`; the derived
//!   triples replace the previous run's, so every iteration does the same work);
//! - `scale/order`: the mission planner (`mission_planner::plan`);
//! - `scale/replan`: `mission_planner::replan` from a consistent state, the attachments
//!   of the first half of pi's steps done;
//! - `scale/tasks`: the HTN domain and task problem from the KB, and the task plan
//!   (`load_domain`, `task_problem`, `htn::plan_tasks`);
//! - `scale/bt`: tree synthesis (`bt::synthesize`);
//! - `scale/xml_write`, `scale/xml_read`: BehaviorTree.CPP XML out and back in;
//! - `scale/tick`: ONE tick of the built tree (`Tree::tick_once`) in the middle of the
//!   mission: a simulated world (`SimWorld`) in which half of the plan's primitives'
//!   worth of actions have run and the next action is RUNNING (a robot still moving),
//!   so each tick re-checks what a reactive tree re-checks and descends to that action.
//!   (With actions that succeed at once, one tick would run the whole mission: that is
//!   `asmkb bench`'s `ticks`.)
//!
//! Each size's inputs are prepared once, outside the timed closures. Run:
//! `cargo bench --bench scale` (all sizes, a few minutes), or restrict the sizes with
//! `ASMKB_SCALE_SIZES=10,100,1000 cargo bench --bench scale`; criterion's filters work
//! as usual (`cargo bench --bench scale -- scale/tick`). Then `asmkb bench-report
//! --out DIR` turns `target/criterion` into a table, the exponents and one chart per
//! stage. Before timing a size, each stage runs once under a heap meter
//! (`asmkb::allocator::Meter`); its peak goes to `scale_STAGE/PARTS/memory.json`, which
//! bench-report turns into the memory table and exponents.

#[global_allocator]
static GLOBAL: asmkb::allocator::Counting<mimalloc::MiMalloc> =
    asmkb::allocator::Counting(mimalloc::MiMalloc);

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::Duration;

use asmkb::bt::{self, BehaviorTreeDoc, Ports, RepairPolicy, SimWorld, Status, Tree, World};
use asmkb::generate::{GenSpec, Shape, generate};
use asmkb::htn::{self, HtnLimits, TaskPlan};
use asmkb::kb::reason::{RuleSources, load_rules};
use asmkb::kb::{KnowledgeBase, domain, policy};
use asmkb::mission_planner::{self, MissionPlan, PlanProblem};
use asmkb::rules::{Limits, Model, Program};
use asmkb::workspace::{MissionSource, Workspace};
use criterion::{
    BenchmarkGroup, BenchmarkId, Criterion, SamplingMode, criterion_group, criterion_main,
    measurement::WallTime,
};

const DEFAULT_SIZES: &[usize] = &[10, 100, 1000, 10_000];

/// The sizes to run: `ASMKB_SCALE_SIZES=10,100` or all of [`DEFAULT_SIZES`].
fn sizes() -> Vec<usize> {
    match std::env::var("ASMKB_SCALE_SIZES") {
        Ok(v) if !v.trim().is_empty() => v
            .split(',')
            .map(|s| match s.trim().parse::<usize>() {
                Ok(n) if n >= 2 => n,
                _ => panic!("ASMKB_SCALE_SIZES={v}: `{s}` is not a number of parts >= 2"),
            })
            .collect(),
        _ => DEFAULT_SIZES.to_vec(),
    }
}

fn home() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn workspace() -> Workspace {
    Workspace::shipped(home())
}

fn program() -> Program {
    load_rules(&RuleSources {
        home: home(),
        shipped: true,
        extra: Vec::new(),
        max_file_size: asmkb::kb::DEFAULT_MAX_FILE_SIZE,
    })
    .expect("the shipped rules load")
}

/// A world that acts as `inner` for `budget` more actions, after which every action
/// reports RUNNING (and changes nothing).
struct Paused {
    inner: SimWorld,
    budget: usize,
}

impl World for Paused {
    fn tick_action(&mut self, id: &str, ports: &mut Ports<'_>) -> Status {
        if self.budget == 0 {
            return Status::Running;
        }
        self.budget -= 1;
        self.inner.tick_action(id, ports)
    }
    fn check_condition(&mut self, id: &str, ports: &Ports<'_>) -> bool {
        self.inner.check_condition(id, ports)
    }
    fn halt(&mut self, id: &str, ports: &Ports<'_>) {
        self.inner.halt(id, ports)
    }
}

/// Every stage's input for one size.
struct Prepared {
    parts: usize,
    mission: PathBuf,
    kb: KnowledgeBase,
    model: Model,
    problem: PlanProblem,
    done: Vec<usize>,
    mission_plan: MissionPlan,
    task_plan: TaskPlan,
    policy: RepairPolicy,
    doc: BehaviorTreeDoc,
    xml: String,
    tree: Tree,
    world: Paused,
}

fn prepare(dir: &Path, parts: usize, program: &Program, limits: &Limits) -> Prepared {
    let mission = dir.join(format!("scale-{parts}.yaml"));
    let text = generate(&GenSpec {
        parts,
        seed: 1,
        shape: Shape::Layered,
        fasteners: 1,
    });
    std::fs::write(&mission, text).expect("write the generated mission");
    let (mut kb, _) = workspace()
        .load(Some(MissionSource::File(&mission)))
        .unwrap_or_else(|_| panic!("the generated {parts}-part mission loads"));
    let model = kb.materialize(program, limits).expect("materialize");
    let problem = kb.plan_problem(&model).expect("plan problem");
    let mission_plan = mission_planner::plan(&problem).expect("plan");
    let index = |id: &str| {
        problem
            .attachments
            .iter()
            .position(|a| a.id == id)
            .expect("a step's attachment is in the problem")
    };
    let done: Vec<usize> = mission_plan.steps[..mission_plan.steps.len() / 2]
        .iter()
        .flat_map(|s| s.attachments.iter().map(|a| index(a)))
        .collect();
    let replanned = mission_planner::replan(&problem, &done).expect("replan");
    assert!(
        replanned.contingency.is_none(),
        "a prefix of pi is a consistent state"
    );
    let dom = domain::load_domain(&kb, &model).expect("domain");
    let tp = domain::task_problem(&kb, &model, &mission_plan).expect("task problem");
    let task_plan = htn::plan_tasks(&tp, &dom, &HtnLimits::default()).expect("task plan");
    let policy = policy::repair_policy(&model).expect("repair policy");
    let doc = bt::synthesize(&task_plan, &policy).expect("synthesize");
    let xml = bt::write_xml(&doc);
    let back = bt::read_xml(&xml).expect("read the written XML");
    let mut tree = Tree::build_validated(&back).expect("build the tree");
    let mut world = Paused {
        inner: SimWorld::new(&task_plan, &back, &policy),
        budget: task_plan.primitives.len() / 2,
    };
    assert_eq!(tree.tick_once(&mut world), Status::Running);
    assert_eq!(world.budget, 0, "the mission is paused half-way");
    assert_eq!(tree.tick_once(&mut world), Status::Running);
    Prepared {
        parts,
        mission,
        kb,
        model,
        problem,
        done,
        mission_plan,
        task_plan,
        policy,
        doc,
        xml,
        tree,
        world,
    }
}

/// Flat sampling (every sample the same number of iterations, so a stage takes about
/// its measurement time), small samples and short measurements for the large sizes (a
/// 10,000-part stage takes seconds: criterion then runs it its minimum of 10 samples,
/// once each, after one warm-up run).
fn configure(g: &mut BenchmarkGroup<'_, WallTime>, parts: usize) {
    g.sampling_mode(SamplingMode::Flat);
    if parts >= 1000 {
        g.sample_size(10)
            .warm_up_time(Duration::from_millis(if parts >= 10_000 {
                10
            } else {
                500
            }))
            .measurement_time(Duration::from_secs(3));
    } else {
        g.sample_size(20)
            .warm_up_time(Duration::from_millis(500))
            .measurement_time(Duration::from_secs(2));
    }
}

/// Where criterion writes (`CRITERION_HOME`, else `TARGET/criterion`).
fn criterion_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("CRITERION_HOME") {
        return PathBuf::from(d);
    }
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| home().join("target"));
    target.join("criterion")
}

/// Benchmarks `work` at every size, after one call of it under a heap meter whose peak
/// goes to `scale_NAME/PARTS/memory.json` (`{"peak_bytes", "retained_bytes"}`) beside
/// criterion's own results, for `asmkb bench-report`'s memory table.
fn stage<R>(
    c: &mut Criterion,
    name: &str,
    prepared: &mut [Prepared],
    mut work: impl FnMut(&mut Prepared) -> R,
) {
    let mut g = c.benchmark_group(format!("scale/{name}"));
    for p in prepared.iter_mut() {
        let m = asmkb::allocator::Meter::start();
        let out = work(p);
        let u = m.read();
        drop(out);
        let dir = criterion_dir()
            .join(format!("scale_{name}"))
            .join(p.parts.to_string());
        if std::fs::create_dir_all(&dir).is_ok() {
            let _ = std::fs::write(
                dir.join("memory.json"),
                format!(
                    "{{\"peak_bytes\": {}, \"retained_bytes\": {}}}\n",
                    u.peak, u.retained
                ),
            );
        }
        configure(&mut g, p.parts);
        g.bench_function(BenchmarkId::from_parameter(p.parts), |b| b.iter(|| work(p)));
    }
    g.finish();
}

fn scale(c: &mut Criterion) {
    // as the binary does: freed memory stays in the process (src/allocator.rs)
    asmkb::allocator::keep_freed_memory();
    let dir = tempfile::tempdir().expect("a temporary folder");
    let program = program();
    let limits = asmkb::rules::Limits::default();
    let mut prepared: Vec<Prepared> = sizes()
        .into_iter()
        .map(|n| {
            eprintln!("scale: preparing {n} parts ...");
            prepare(dir.path(), n, &program, &limits)
        })
        .collect();
    let ws = workspace();
    stage(c, "load", &mut prepared, |p| {
        ws.load(Some(MissionSource::File(black_box(&p.mission))))
            .unwrap_or_else(|_| panic!("load {}", p.mission.display()))
    });
    stage(c, "rules", &mut prepared, |p| {
        p.kb.materialize(&program, &limits).expect("materialize")
    });
    stage(c, "order", &mut prepared, |p| {
        mission_planner::plan(black_box(&p.problem)).expect("plan")
    });
    stage(c, "replan", &mut prepared, |p| {
        mission_planner::replan(black_box(&p.problem), &p.done).expect("replan")
    });
    stage(c, "tasks", &mut prepared, |p| {
        let dom = domain::load_domain(&p.kb, &p.model).expect("domain");
        let tp = domain::task_problem(&p.kb, &p.model, &p.mission_plan).expect("task problem");
        htn::plan_tasks(&tp, &dom, &HtnLimits::default()).expect("task plan")
    });
    stage(c, "bt", &mut prepared, |p| {
        bt::synthesize(black_box(&p.task_plan), &p.policy).expect("synthesize")
    });
    stage(c, "xml_write", &mut prepared, |p| {
        bt::write_xml(black_box(&p.doc))
    });
    stage(c, "xml_read", &mut prepared, |p| {
        bt::read_xml(black_box(&p.xml)).expect("read XML")
    });
    stage(c, "tick", &mut prepared, |p| {
        let s = p.tree.tick_once(&mut p.world);
        debug_assert_eq!(s, Status::Running);
        s
    });
}

criterion_group!(benches, scale);
criterion_main!(benches);
