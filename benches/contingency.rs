//! Contingency engine benchmarks on the WRS 2020 belt drive:
//!
//! 1. failure -> classified and repaired tree: from an observation to the decision (cold:
//!    rules evaluated, not memoized) plus, for rung-2/3 repairs, the replanned tree (with
//!    the engine's `Replanner`, which read the KB when the engine was made). A sample of
//!    1,000 observations over the first-order catalog; p50/p99 printed.
//! 2. Monte Carlo: 1,000 trials (with and without repairs) at a 10% per-action rate,
//!    extrapolated to 10,000.
//!
//! 3. criterion: `contingency/replan_wrs` (the rung-2/3 repaired tree alone),
//!    `contingency/decide_cold_wrs`, `contingency/monte_carlo_100_trials_wrs`.
//!
//! `cargo bench --bench contingency` (set ASMKB_HOME to use another KB folder;
//! ASMKB_BENCH_NO_SAMPLES=1 skips the printed samples 1 and 2).

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use asmkb::contingency::engine::{Engine, Replanner, RunOptions};
use asmkb::contingency::eval::{Arm, EvalOptions, eval};
use asmkb::contingency::faults::Persistence;
use asmkb::contingency::setup::retyper;
use asmkb::contingency::{Decide, FaultCatalog, Observation, Symptom};
use asmkb::kb::contingency::{Reasoner, look_alike_types};
use asmkb::logic::Atom;
use asmkb::workspace::{MissionSource, Pipeline, Workspace};
use criterion::{Criterion, criterion_group, criterion_main};

fn workspace() -> Workspace {
    let home = std::env::var_os("ASMKB_HOME")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")));
    Workspace::shipped(home)
}

fn wrs() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/wrs2020-belt-drive.yaml")
}

fn build() -> Pipeline {
    workspace()
        .pipeline(MissionSource::File(&wrs()), &[])
        .expect("pipeline")
}

/// The fault kinds of the shipped KB, read once.
fn catalog() -> &'static FaultCatalog {
    static CATALOG: std::sync::OnceLock<FaultCatalog> = std::sync::OnceLock::new();
    CATALOG.get_or_init(|| {
        asmkb::kb::contingency::fault_catalog(&build().reasoned.model).expect("catalog")
    })
}

fn observation(i: usize) -> Observation {
    let first: Vec<_> = catalog()
        .kinds()
        .iter()
        .filter(|e| e.persistence != Persistence::Permanent && e.symptom != Symptom::StateDeviation)
        .collect();
    let e = first[i % first.len()];
    let mut attempts = BTreeMap::new();
    // vary the record so the reasoner's memo does not answer (a cold decision); every
    // few, an exhausted local repair, so the ladder climbs to a replan
    attempts.insert(format!("benchProbe{i}"), 1);
    if i % 5 == 4 {
        for r in [
            "retryGrasp",
            "moveCameraAndRetry",
            "retryPickUpSegment",
            "pickUpFromNewPose",
            "realignFromRegroundedPose",
            "replacePartSubgoal",
            "redetectStation",
            "detectNTimesLeastError",
            "resetDriverAndRetry",
        ] {
            attempts.insert(r.to_string(), 99);
        }
    }
    Observation {
        fault: e.name.clone(),
        node: String::new(),
        node_id: e.leaves[0].clone(),
        symptom: e.symptom,
        skill: e.skill.clone(),
        primitive: None,
        step: None,
        attachments: Vec::new(),
        part: None,
        observed_type: None,
        facts: Vec::new(),
        attempts,
    }
}

/// From a fresh engine (anticipating from the mission's start and given the time the
/// worker needs, which `ahead` gets, or not), the time from each attachment of `early`
/// found done at the first action to its classified contingency and repaired tree.
fn time_early(
    p: &Pipeline,
    r: &mut Reasoner,
    early: &[String],
    ahead: Option<&mut Vec<Duration>>,
    seed: usize,
) -> Vec<Duration> {
    let mut engine = Engine::new(p, true).expect("engine");
    if let Some(ahead) = ahead {
        let t = Instant::now();
        engine.set_anticipation(true);
        engine.anticipate(&[]);
        engine.wait_for_anticipation();
        ahead.push(t.elapsed());
    }
    let mut times = Vec::new();
    for (i, x) in early.iter().enumerate() {
        let t = Instant::now();
        let d = r.decide(&early_observation(x, seed + i)).expect("decide");
        assert_eq!(d.rung, Some(3), "an attachment done early is replanned");
        let tree = engine
            .repaired_tree(std::slice::from_ref(x))
            .expect("replan");
        times.push(t.elapsed());
        std::hint::black_box(&tree);
    }
    times
}

/// The observation of attachment `x` found done at the first action (`i` varies the
/// record so that the decision is cold).
fn early_observation(x: &str, i: usize) -> Observation {
    let mut attempts = BTreeMap::new();
    attempts.insert(format!("benchProbe{i}"), 1);
    Observation {
        fault: "out-of-order".into(),
        node: String::new(),
        node_id: String::new(),
        symptom: Symptom::StateDeviation,
        skill: None,
        primitive: None,
        step: None,
        attachments: vec![x.to_string()],
        part: None,
        observed_type: None,
        facts: vec![Atom {
            name: "attached".into(),
            args: vec![x.into()],
        }],
        attempts,
    }
}

/// `p50 ..  p99 ..  max ..` of `times` (sorted in place).
fn spread(times: &mut [Duration]) -> String {
    times.sort();
    format!(
        "p50 {:.2?}  p99 {:.2?}  max {:.2?}",
        pct(times, 0.5),
        pct(times, 0.99),
        times[times.len() - 1]
    )
}

fn pct(sorted: &[Duration], q: f64) -> Duration {
    sorted[((sorted.len() as f64 * q).ceil() as usize)
        .saturating_sub(1)
        .min(sorted.len() - 1)]
}

/// The attachments of the plan's first `k` steps, in plan order.
fn done_after(p: &Pipeline, k: usize) -> Vec<String> {
    p.mission_plan.attachments_of_first(k)
}

fn latency_sample(p: &Pipeline) {
    let mut r = Reasoner::new(&p.reasoned.kb, &p.reasoned.model).unwrap();
    let done = done_after(p, 3);
    // the engine reads the KB for replanning once, when it is made
    let t = Instant::now();
    let replanner = Replanner::new(p).expect("replanner");
    println!(
        "replanner set-up (KB read once per engine): {:.2?}",
        t.elapsed()
    );
    let mut all = Vec::new();
    let mut replans = Vec::new();
    for i in 0..1000 {
        let obs = observation(i);
        let t = Instant::now();
        let d = r.decide(&obs).expect("decide");
        if d.rung.unwrap_or(4) >= 2 && d.rung.unwrap_or(4) <= 3 {
            let prepared = replanner.replan(&p.policy, &done).expect("replan");
            std::hint::black_box(&prepared);
            replans.push(t.elapsed());
        }
        all.push(t.elapsed());
    }
    all.sort();
    replans.sort();
    println!(
        "failure -> classified + repaired tree (WRS, 1000 cold observations): p50 {:.2?}  p99 {:.2?}  max {:.2?}",
        pct(&all, 0.5),
        pct(&all, 0.99),
        all[all.len() - 1]
    );
    if !replans.is_empty() {
        println!(
            "  of which {} needed a replan (rung 2/3): p50 {:.2?}  p99 {:.2?}",
            replans.len(),
            pct(&replans, 0.5),
            pct(&replans, 0.99)
        );
    }
    // anticipated: a fresh engine per sample (so nothing is cached), the replans from
    // the attachments done asked for when the last one was done (with the speculative
    // ones), the time the worker needs for them (a robot's next motion takes seconds),
    // then the failure
    let steps = p.mission_plan.steps.len();
    let mut anticipated = Vec::new();
    let mut deciding = Vec::new();
    for i in (0..1000).filter(|i| i % 5 == 4).take(100) {
        let done = done_after(p, i % steps);
        let mut engine = Engine::new(p, true).expect("engine");
        engine.set_anticipation(true);
        engine.anticipate(&done);
        engine.wait_for_anticipation();
        // not seen before, so the decision is cold too
        let obs = observation(i + 1000);
        let t = Instant::now();
        let d = r.decide(&obs).expect("decide");
        if !matches!(d.rung, Some(2 | 3)) {
            continue;
        }
        deciding.push(t.elapsed());
        let tree = engine.repaired_tree(&done).expect("replan");
        anticipated.push(t.elapsed());
        std::hint::black_box(&tree);
    }
    println!(
        "  anticipated (engine with --anticipate, {} replans): {}; the decision alone: {}",
        anticipated.len(),
        spread(&mut anticipated),
        spread(&mut deciding),
    );
    // out of order: an attachment found done at the first action (a cold decision, the
    // replan from it). The engine starts the replans from each attachment done early
    // when the mission starts; the robot's first motion (seconds) gives the worker the
    // time to finish them, which is measured too.
    let early: Vec<String> = done_after(p, steps);
    let mut out_of_order = Vec::new();
    let mut cold = Vec::new();
    let mut worker = Vec::new();
    for round in 0..4 {
        out_of_order.extend(time_early(
            p,
            &mut r,
            &early,
            Some(&mut worker),
            round * 1000,
        ));
        cold.extend(time_early(p, &mut r, &early, None, round * 1000 + 500));
    }
    println!(
        "  out of order at the first action ({} cases), anticipated with the mission's start: {}; not anticipated: {}; the worker's time from the start until all {} are ready: {}",
        out_of_order.len(),
        spread(&mut out_of_order),
        spread(&mut cold),
        early.len() + 1,
        spread(&mut worker),
    );
    // warm (memoized) decisions
    let obs = observation(0);
    let t = Instant::now();
    for _ in 0..10_000 {
        std::hint::black_box(r.decide(&obs).unwrap());
    }
    println!("  memoized decision: {:.2?} each", t.elapsed() / 10_000);
}

/// Part substitution (`part-substituted`, rung 2: the pipeline rebuilt with the new
/// type): for each step of the plan with a part that has look-alike types
/// (`asm:mayTurnOutToBe`), and each such type, from the part found to be of it to the
/// classified contingency and the repaired tree, rebuilt at need or anticipated while
/// the step is in hand (the worker given the time it needs, which is measured too).
fn substitution_sample(p: &Pipeline) {
    let mut r = Reasoner::new(&p.reasoned.kb, &p.reasoned.model).unwrap();
    let looks = look_alike_types(&p.reasoned.model);
    let rt = retyper(&workspace(), &wrs());
    let entry = catalog().get("part-substituted").expect("catalog");
    let (mut cold, mut ahead, mut worker) = (Vec::new(), Vec::new(), Vec::new());
    let mut i = 0;
    for (k, step) in p.mission_plan.steps.iter().enumerate() {
        let done = done_after(p, k);
        for part in &step.parts {
            for ty in looks.get(part.as_str()).into_iter().flatten() {
                for anticipate in [false, true] {
                    i += 1;
                    let mut engine = Engine::new(p, true).expect("engine");
                    engine.retype = Some(rt.clone());
                    if anticipate {
                        let t = Instant::now();
                        engine.set_anticipation(true);
                        engine.anticipate(&done);
                        engine.wait_for_anticipation();
                        worker.push(t.elapsed());
                    }
                    let mut attempts = BTreeMap::new();
                    attempts.insert(format!("benchProbe{i}"), 1);
                    let obs = Observation {
                        fault: entry.name.clone(),
                        node: String::new(),
                        node_id: entry.leaves[0].clone(),
                        symptom: entry.symptom,
                        skill: entry.skill.clone(),
                        primitive: None,
                        step: None,
                        attachments: Vec::new(),
                        part: Some(part.to_string()),
                        observed_type: Some(ty.clone()),
                        facts: Vec::new(),
                        attempts,
                    };
                    let t = Instant::now();
                    let d = r.decide(&obs).expect("decide");
                    assert_eq!(d.repair.as_deref(), Some("replanTaskWithNewType"));
                    let tree = engine.substitute(part, ty, &done);
                    let dt = t.elapsed();
                    std::hint::black_box(&tree);
                    if anticipate {
                        ahead.push(dt);
                    } else {
                        cold.push(dt);
                    }
                }
            }
        }
    }
    println!(
        "  part substituted by a look-alike ({} cases), anticipated while the step is in hand: {}; rebuilt at need: {}; the worker's time until the step's replans and retypes are ready: {}",
        ahead.len(),
        spread(&mut ahead),
        spread(&mut cold),
        spread(&mut worker),
    );
}

/// End to end, as the engine runs: random first-order faults at a per-action rate,
/// 100 runs (seeds 1..=100), each with a fresh engine (no anticipation) and a fresh
/// reasoner (so each run's first decision of a kind is cold, as in a new process);
/// every decision's time from the failure to the tree ready to tick, as the run loop
/// measures it (`RunReport::repair_latencies`).
fn end_to_end_sample(p: &Pipeline) {
    for rate in [0.1, 0.3] {
        let mut times = Vec::new();
        let mut replans = 0;
        for seed in 1..=100 {
            let mut r = Reasoner::new(&p.reasoned.kb, &p.reasoned.model).unwrap();
            let mut engine = Engine::new(p, true).expect("engine");
            let report = engine.run(
                &RunOptions {
                    fault_rate: rate,
                    seed,
                    ..RunOptions::default()
                },
                &mut r,
            );
            replans += report.replans;
            times.extend(report.repair_latencies);
        }
        let over = times.iter().filter(|t| t.as_micros() > 1000).count();
        println!(
            "end to end, 100 runs at {:.0}% random first-order faults ({} decisions, {} replans, {} over 1 ms): {}",
            rate * 100.0,
            times.len(),
            replans,
            over,
            spread(&mut times)
        );
    }
}

/// End to end at a robot's pace: runs with `--anticipate` where the worker is given
/// the time a robot's motions would (`worker_keeps_up`), each of the faults that climb
/// to a replan (a task replan, an attachment done early, a look-alike substitution),
/// then random faults; every decision's time from the failure to the tree ready.
fn paced_sample(p: &Pipeline) {
    let rt = retyper(&workspace(), &wrs());
    let mut times = Vec::new();
    let (mut replans, mut at_need, mut stopped) = (0, 0, 0);
    let mut runs: Vec<RunOptions> = [
        "grasp-failed:9",
        "out-of-order@motor_screw3",
        "out-of-order@bearing_screw2",
        // look-alikes that still mate (an M4 screw in an M3 hole is refused, and the
        // run stops safely: tests/contingency.rs)
        "part-substituted@screw_m1:set-screw-m3",
        "part-substituted@set_screw:screw-m3",
    ]
    .iter()
    .map(|f| RunOptions {
        faults: vec![asmkb::contingency::FaultSpec::parse(f).expect("spec")],
        ..RunOptions::default()
    })
    .collect();
    runs.extend((1..=4).map(|seed| RunOptions {
        fault_rate: 0.3,
        seed,
        ..RunOptions::default()
    }));
    let t = Instant::now();
    for opts in &runs {
        let mut r = Reasoner::new(&p.reasoned.kb, &p.reasoned.model).unwrap();
        let mut engine = Engine::new(p, true).expect("engine");
        engine.retype = Some(rt.clone());
        let report = engine.run(
            &RunOptions {
                anticipate: true,
                worker_keeps_up: true,
                ..opts.clone()
            },
            &mut r,
        );
        // the named faults are repaired; a random run may end in a safe stop (a fault
        // that persists past its ladder), which is counted, not hidden
        if opts.faults.is_empty() {
            stopped += usize::from(!report.success());
        } else {
            assert!(report.success(), "{:?}", report.stop_reason);
        }
        replans += report.replans;
        at_need += report.replans_at_need;
        times.extend(report.repair_latencies);
    }
    println!(
        "end to end at a robot's pace ({} runs, {stopped} of them safe stops, in {:.1?}, {} decisions, {} replans, {} computed at need): {}",
        runs.len(),
        t.elapsed(),
        times.len(),
        replans,
        at_need,
        spread(&mut times)
    );
}

fn monte_carlo(p: &Pipeline) {
    let mut r = Reasoner::new(&p.reasoned.kb, &p.reasoned.model).unwrap();
    let opts = EvalOptions {
        trials: 1000,
        fault_rate: 0.1,
        seed: 1,
        ..EvalOptions::default()
    };
    let t = Instant::now();
    let rep = eval(p, &mut r, &opts).unwrap();
    let el = t.elapsed();
    let rate = |a: Arm| rep.arm(a).map(|x| x.success_rate() * 100.0).unwrap_or(0.0);
    println!(
        "Monte Carlo WRS, 1000 trials x 3 arms at 10%: {:.2?} (extrapolated 10,000: {:.1?}); success {:.1}% none, {:.1}% retry, {:.1}% repairs",
        el,
        el * 10,
        rate(Arm::None),
        rate(Arm::Retry),
        rate(Arm::Repairs),
    );
    let t = Instant::now();
    let rep = eval(
        p,
        &mut r,
        &EvalOptions {
            arms: vec![Arm::Repairs],
            ..opts
        },
    )
    .unwrap();
    let el = t.elapsed();
    println!(
        "  with repairs only: {:.2?} (extrapolated 10,000: {:.1?}); {:.1}%",
        el,
        el * 10,
        rep.arm(Arm::Repairs)
            .map(|x| x.success_rate() * 100.0)
            .unwrap_or(0.0)
    );
}

fn benches(c: &mut Criterion) {
    // as the binary does: freed memory stays in the process (src/allocator.rs), so a
    // decision after an idle spell does not fault in pages the allocator gave back
    asmkb::allocator::keep_freed_memory();
    let p = build();
    if std::env::var_os("ASMKB_BENCH_NO_SAMPLES").is_none() {
        latency_sample(&p);
        substitution_sample(&p);
        end_to_end_sample(&p);
        paced_sample(&p);
        monte_carlo(&p);
    }
    let mut g = c.benchmark_group("contingency");
    g.sample_size(10);
    g.bench_function("replan_wrs", |b| {
        let replanner = Replanner::new(&p).unwrap();
        let done = done_after(&p, 3);
        b.iter(|| replanner.replan(&p.policy, &done).unwrap())
    });
    g.bench_function("decide_cold_wrs", |b| {
        let mut r = Reasoner::new(&p.reasoned.kb, &p.reasoned.model).unwrap();
        let mut i = 0;
        b.iter(|| {
            i += 1;
            r.decide(&observation(i)).unwrap()
        })
    });
    g.bench_function("monte_carlo_100_trials_wrs", |b| {
        let mut r = Reasoner::new(&p.reasoned.kb, &p.reasoned.model).unwrap();
        b.iter(|| {
            eval(
                &p,
                &mut r,
                &EvalOptions {
                    trials: 100,
                    fault_rate: 0.1,
                    seed: 1,
                    arms: vec![Arm::Repairs],
                    ..EvalOptions::default()
                },
            )
            .unwrap()
        })
    });
    g.finish();
}

criterion_group!(contingency, benches);
criterion_main!(contingency);
