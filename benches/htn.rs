//! The HTN task planner: the paper's example and the WRS 2020 belt drive (domain and
//! problem compiled from the KB; planning timed), and a generated 1,000-attachment
//! mission (a chain of tiles, each glued onto the previous one and screwed by its own
//! screw) planned with the shipped domain. Target: a task plan in at most 100 ms.
//!
//! `htn/kb/task-problem-1000-parts`: the task problem read from the KB (`task_facts`,
//! then `problem`) of a generated 1,000-part layered mission (`asmkb generate --shape
//! layered`, seed 1), the KB reasoned over once.

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::Instant;

use asmkb::generate::{GenSpec, Shape, generate};
use asmkb::htn::{
    Domain, HtnLimits, Motion, MotionBindings, MotionPoses, ProblemStep, TaskProblem, plan_tasks,
    validate,
};
use asmkb::kb::domain::{default_station_pose, load_domain, task_facts, task_problem};
use asmkb::logic::{Atom, State};
use asmkb::mission::parse_mission;
use asmkb::mission_planner::{self, Attachment, Group, MissionPlan, PlanProblem, Precedence};
use asmkb::workspace::{KbSettings, MissionSource, Workspace};
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Isometry3;

fn home() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn mission_plan(file: &Path) -> MissionPlan {
    let text = std::fs::read_to_string(file).unwrap();
    let m = parse_mission(&file.display().to_string(), &text).unwrap();
    let index = |id: &str| m.attachments.iter().position(|a| a.id.value == id).unwrap();
    let mut must_precede = Vec::new();
    for b in &m.blocked_by {
        let a = index(&b.attachment.value);
        for (j, other) in m.attachments.iter().enumerate() {
            if j != a && other.parts.iter().any(|p| p.value == b.part.value) {
                must_precede.push(Precedence {
                    before: a,
                    after: j,
                    blocked: a,
                    part: b.part.value.clone(),
                    loc: b.part.loc.clone(),
                });
            }
        }
    }
    let mut same_motion = Vec::new();
    for (i, a) in m.attachments.iter().enumerate() {
        let members: Vec<usize> = (0..m.attachments.len())
            .filter(|&j| m.attachments[j].parts[0].value == a.parts[0].value)
            .collect();
        if members.len() > 1 && members[0] == i {
            same_motion.push(Group {
                members,
                loc: a.id.loc.clone(),
            });
        }
    }
    let p = PlanProblem {
        mission: m.name.clone(),
        parts: m.parts.iter().map(|p| p.id.value.clone()).collect(),
        attachments: m
            .attachments
            .iter()
            .map(|a| Attachment {
                id: a.id.value.clone(),
                parts: a.parts.iter().map(|p| p.value.clone()).collect(),
                kind: a.kind.as_ref().map(|k| k.value.clone()),
                reversible: true,
                undo: None,
                approach: a.approach.as_ref().map(|d| d.value),
                alternative_approach: None,
                loc: a.id.loc.clone(),
            })
            .collect(),
        must_precede,
        stability_groups: m
            .stability_groups
            .iter()
            .map(|g| Group {
                members: g.members.iter().map(|s| index(&s.value)).collect(),
                loc: g.loc.clone(),
            })
            .collect(),
        same_motion,
    };
    mission_planner::plan(&p).unwrap()
}

fn from_kb(mission: &str) -> (Domain, TaskProblem) {
    let args = KbSettings::shipped(home());
    let path = home().join(mission);
    let r = Workspace::new(args, Default::default())
        .reason(Some(MissionSource::File(&path)))
        .unwrap_or_else(|_| panic!("reason"));
    let d = load_domain(&r.kb, &r.model).unwrap();
    let p = task_problem(&r.kb, &r.model, &mission_plan(&path)).unwrap();
    (d, p)
}

fn atom(n: &str, a: &[&str]) -> Atom {
    Atom {
        name: n.into(),
        args: a.iter().map(|x| (*x).into()).collect(),
    }
}

/// `n` attachments: tile t_k glued onto t_{k-1} (k odd steps), screw s_k into t_k.
fn synthetic(n: usize) -> TaskProblem {
    let mut st = State::default();
    for arm in ["left", "right"] {
        st.add(atom("arm", &[arm]));
        st.add(atom("gripper-empty", &[arm]));
    }
    let mut steps = Vec::new();
    let mut goal = Vec::new();
    let part = |st: &mut State, id: &str, cat: &str| {
        let station = format!("station-{id}");
        st.add(atom("part", &[id]));
        st.add(atom(cat, &[id]));
        st.add(atom("at-station", &[id, &station]));
        st.add(atom("camera-aimed", &[&station]));
    };
    part(&mut st, "t0", "is-tile");
    for i in 0..n {
        let k = i / 2 + 1;
        let (moving, target, prim, cat) = if i % 2 == 0 {
            (
                format!("t{k}"),
                format!("t{}", k - 1),
                "openGripper",
                "is-tile",
            )
        } else {
            (format!("s{k}"), format!("t{k}"), "screw", "is-screw")
        };
        part(&mut st, &moving, cat);
        let a = format!("a{i}");
        st.add(atom("applicable", &[&a, prim]));
        let motion = format!("s{i}m0");
        let arm = if i % 3 == 0 { "right" } else { "left" };
        st.add(atom("assigned-arm", &[&motion, arm]));
        goal.push(atom("attached", &[&a]));
        let mut b = MotionBindings::new();
        b.insert("step".into(), format!("s{i}"));
        b.insert("motion".into(), motion);
        b.insert("part".into(), moving.clone());
        b.insert("target".into(), target);
        b.insert("station".into(), format!("station-{moving}"));
        let sp = default_station_pose(i);
        let mut poses = MotionPoses::new();
        poses.insert("station".to_string(), ("station".to_string(), sp));
        poses.insert("grasp".to_string(), ("part".to_string(), sp));
        poses.insert(
            "target".to_string(),
            (
                "target".to_string(),
                Isometry3::translation(0.0, 0.0, 5.0 * k as f64),
            ),
        );
        let mut fb = MotionBindings::new();
        fb.insert("step".into(), format!("s{i}"));
        steps.push(ProblemStep {
            index: i,
            kind: "attach".into(),
            label: format!("attach {a} ({moving})"),
            attachments: vec![a.clone()],
            done: false,
            after: if i > 0 { vec![i - 1] } else { vec![] },
            motions: vec![Motion {
                task: "attachMotion".into(),
                bindings: b,
                attachments: vec![a.clone()],
                poses,
                approach: None,
            }],
            finish: Some(Motion {
                task: "finishStep".into(),
                bindings: fb,
                attachments: vec![a],
                poses: MotionPoses::new(),
                approach: None,
            }),
        });
    }
    TaskProblem {
        mission: format!("synthetic-{n}"),
        initial: st,
        goal,
        steps,
    }
}

fn bench(c: &mut Criterion) {
    // as the binary does: freed memory stays in the process (src/allocator.rs)
    asmkb::allocator::keep_freed_memory();
    let limits = HtnLimits::default();
    for (name, file) in [
        ("paper", "examples/paper-example.yaml"),
        ("wrs2020", "examples/wrs2020-belt-drive.yaml"),
    ] {
        let (d, p) = from_kb(file);
        let plan = plan_tasks(&p, &d, &limits).unwrap();
        validate(&plan).unwrap();
        eprintln!(
            "{name}: {} steps, {} primitives",
            plan.tasks.len(),
            plan.primitives.len()
        );
        c.bench_function(&format!("htn/plan/{name}"), |b| {
            b.iter(|| plan_tasks(black_box(&p), &d, &limits).unwrap())
        });
    }
    let (d, _) = from_kb("examples/paper-example.yaml");
    let p = synthetic(1000);
    let t = Instant::now();
    let plan = plan_tasks(&p, &d, &limits).unwrap();
    eprintln!(
        "synthetic-1000: {} steps, {} primitives, first run {:?}",
        plan.tasks.len(),
        plan.primitives.len(),
        t.elapsed()
    );
    validate(&plan).unwrap();
    let mut g = c.benchmark_group("htn/synthetic");
    g.sample_size(10);
    g.bench_function("plan-1000-attachments", |b| {
        b.iter(|| plan_tasks(black_box(&p), &d, &limits).unwrap())
    });
    g.bench_function("validate-1000-attachments", |b| {
        b.iter(|| validate(black_box(&plan)).unwrap())
    });
    g.finish();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("layered-1000.yaml");
    let text = generate(&GenSpec {
        parts: 1000,
        seed: 1,
        shape: Shape::Layered,
        fasteners: 1,
    });
    std::fs::write(&path, text).unwrap();
    let r = Workspace::new(KbSettings::shipped(home()), Default::default())
        .reason(Some(MissionSource::File(&path)))
        .unwrap_or_else(|_| panic!("reason"));
    let mp = mission_planner::plan(&r.kb.plan_problem(&r.model).unwrap()).unwrap();
    let mut g = c.benchmark_group("htn/kb");
    g.sample_size(20);
    g.bench_function("task-problem-1000-parts", |b| {
        b.iter(|| {
            task_facts(black_box(&r.kb), &r.model)
                .unwrap()
                .problem(&mp)
                .unwrap()
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
