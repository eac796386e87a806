//! The HTN task planner on the paper's example, its dowel and mystery-part variants,
//! the WRS 2020 belt drive, a user skill file, malformed conditions and the validator.

use std::path::{Path, PathBuf};

use asmkb::diag::Diagnostic;
use asmkb::htn::{
    self, HtnError, HtnLimits, TaskPlan, ValidationError, plan_tasks, plan_tasks_owned, validate,
};
use asmkb::kb::domain::{load_domain, task_problem};
use asmkb::mission::parse_mission;
use asmkb::mission_planner::{self, Attachment, Group, MissionPlan, PlanProblem, Precedence};
use asmkb::workspace::{KbSettings, MissionSource, Workspace};

fn home() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The mission planner's problem the simple way: for each blocked-by (a, p), a precedes
/// every other attachment involving p; attachments sharing a moving part are one motion.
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
    let mut same_motion: Vec<Group> = Vec::new();
    for (i, a) in m.attachments.iter().enumerate() {
        let mover = &a.parts[0].value;
        let members: Vec<usize> = (0..m.attachments.len())
            .filter(|&j| &m.attachments[j].parts[0].value == mover)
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

fn kb_args(extra: &[&str]) -> KbSettings {
    KbSettings {
        kb: extra.iter().map(|e| home().join(e)).collect(),
        ..KbSettings::shipped(home())
    }
}

fn plan_for(mission: &str, extra: &[&str]) -> Result<TaskPlan, HtnError> {
    let path = home().join(mission);
    let r = Workspace::new(kb_args(extra), Default::default())
        .reason(Some(MissionSource::File(&path)))
        .unwrap_or_else(|_| panic!("reasoning over {mission} failed"));
    let domain = load_domain(&r.kb, &r.model).unwrap_or_else(|e| panic!("domain: {e:?}"));
    let problem = task_problem(&r.kb, &r.model, &mission_plan(&path)).unwrap();
    let plan = plan_tasks(&problem, &domain, &HtnLimits::default());
    // consuming the problem plans the same (or fails the same way)
    let owned = plan_tasks_owned(problem, &domain, &HtnLimits::default());
    assert_eq!(format!("{plan:?}"), format!("{owned:?}"), "{mission}");
    plan
}

fn names(plan: &TaskPlan, step: usize) -> Vec<String> {
    plan.primitives
        .iter()
        .filter(|p| p.step == step)
        .map(|p| p.name.to_string())
        .collect()
}

fn fasten_of(plan: &TaskPlan, step: usize) -> Vec<String> {
    plan.primitives
        .iter()
        .filter(|p| p.step == step && p.skill == "fasten")
        .map(|p| p.name.to_string())
        .collect()
}

#[test]
fn paper_place_c_on_d_is_pick_transport_align_release() {
    let plan = plan_for("examples/paper-example.yaml", &[]).unwrap();
    validate(&plan).unwrap();
    assert_eq!(plan.tasks.len(), 3);
    let place = &plan.tasks[0];
    assert_eq!(place.kind, "place");
    assert_eq!(place.label, "place pC on pD");
    assert_eq!(
        names(&plan, 0),
        [
            "detectObject",
            "computeGrasp",
            "grasp",
            "transport",
            "alignToFeature",
            "openGripper",
            "verifyPost"
        ]
    );
    let skills: Vec<&str> = place.skills.iter().map(|s| s.skill.as_str()).collect();
    assert_eq!(
        skills,
        ["detect", "pickUp", "move", "align", "release", "verify"]
    );
    let grasp = plan.primitives.iter().find(|p| p.name == "grasp").unwrap();
    assert_eq!(grasp.params.get("part").unwrap(), "pC");
    assert_eq!(grasp.arm, "left");
    assert!(grasp.poses.contains_key("station"));
    let t = plan
        .primitives
        .iter()
        .find(|p| p.name == "transport")
        .unwrap();
    assert_eq!(t.params.get("target").unwrap(), "pD");
    assert_eq!(t.params.get("feature").unwrap(), "tile-with-hole-top");
    // the target pose is the feature's pose in pD's frame (pD at the origin)
    let v = t.poses.get("target").unwrap().translation.vector;
    assert_eq!((v.x, v.y, v.z), (25.0, 25.0, 5.0));
    // B+C+D: one screw motion makes a1 and a2
    assert_eq!(plan.tasks[1].attachments, ["a1", "a2"]);
    assert_eq!(fasten_of(&plan, 1), ["screw"]);
    let screw = plan.primitives.iter().find(|p| p.name == "screw").unwrap();
    assert_eq!(screw.params.get("part").unwrap(), "pB");
    assert_eq!(screw.params.get("target").unwrap(), "pC");
    assert_eq!(screw.params.get("feature").unwrap(), "tile-with-hole-m3");
    assert_eq!(screw.params.get("attachment").unwrap(), "a1+a2");
    let m = plan.tasks[1]
        .skills
        .iter()
        .find(|s| s.skill == "fasten")
        .unwrap();
    assert_eq!(m.method, "fastenByScrewing");
    // A on C is glued: pressed in place
    assert_eq!(fasten_of(&plan, 2), ["press"]);
    let text = plan.to_text();
    assert!(text.contains("step 0 place: place pC on pD"), "{text}");
    assert!(text.contains("fasten [fastenByScrewing]"), "{text}");
    let j = plan.to_json();
    assert_eq!(j["tasks"][1]["skills"][4]["method"], "fastenByScrewing");
    assert_eq!(j["primitives"][0]["name"], "detectObject");
    assert_eq!(
        j["primitives"].as_array().unwrap().len(),
        plan.primitives.len()
    );
}

#[test]
fn a_dowel_for_pb_is_inserted() {
    let plan = plan_for("tests/fixtures/htn/paper-dowel.yaml", &[]).unwrap();
    validate(&plan).unwrap();
    assert_eq!(fasten_of(&plan, 1), ["insert"]);
    let m = plan.tasks[1]
        .skills
        .iter()
        .find(|s| s.skill == "fasten")
        .unwrap();
    assert_eq!(m.method, "fastenByInsertion");
}

#[test]
fn a_part_no_fasten_method_accepts_gives_no_plan_naming_the_preconditions() {
    let err = plan_for(
        "tests/fixtures/htn/mystery.yaml",
        &["tests/fixtures/htn/mystery.ttl"],
    )
    .unwrap_err();
    let HtnError::NoPlan { failure, .. } = &err else {
        panic!("expected no plan, got {err}");
    };
    assert!(
        failure.task.starts_with("fasten(part=pX"),
        "{}",
        failure.task
    );
    let by = |m: &str| {
        failure
            .methods
            .iter()
            .find(|f| f.method == m)
            .unwrap_or_else(|| panic!("{m} in {failure}"))
    };
    assert_eq!(
        by("fastenByScrewing").clause.as_deref(),
        Some("is-screw(pX) | is-bolt(pX) | is-nut(pX)")
    );
    assert_eq!(
        by("fastenByInsertion").clause.as_deref(),
        Some("applicable(a1, insert)")
    );
    assert_eq!(
        by("fastenInPlace").clause.as_deref(),
        Some("applicable(a1, openGripper)")
    );
    let d = Diagnostic::from(&err);
    assert_eq!(d.code, "no-task-plan");
    assert!(d.message.contains("is-screw(pX)"), "{}", d.message);
}

#[test]
fn wrs_belt_drive_plan_is_valid_and_uses_both_arms_at_the_idler() {
    let plan = plan_for("examples/wrs2020-belt-drive.yaml", &[]).unwrap();
    validate(&plan).unwrap();
    let step_of = |a: &str| {
        plan.tasks
            .iter()
            .find(|t| t.attachments.iter().any(|x| x == a))
            .unwrap()
            .step
    };
    assert_eq!(fasten_of(&plan, step_of("belt_on_pulleys")), ["mount"]);
    for a in [
        "motor_plate_screw1",
        "bearing_screw4",
        "motor_screw6",
        "end_cap_screw",
        "output_pulley_clamp2",
    ] {
        assert_eq!(fasten_of(&plan, step_of(a)), ["screw"], "{a}");
    }
    let idler = step_of("idler_nut_on_pin");
    assert_eq!(idler, step_of("idler_pin_in_slot"));
    let prims: Vec<_> = plan.primitives.iter().filter(|p| p.step == idler).collect();
    let hold = prims
        .iter()
        .position(|p| p.name == "hold")
        .expect("a hold primitive");
    let nut = prims
        .iter()
        .position(|p| p.name == "screw")
        .expect("the nut is screwed");
    assert!(hold < nut);
    assert_eq!(prims[hold].params.get("part").unwrap(), "idler_pin");
    assert_eq!(prims[nut].params.get("part").unwrap(), "nut");
    assert_ne!(
        prims[hold].arm, prims[nut].arm,
        "one arm holds, the other screws"
    );
    assert_eq!(prims[hold].arm, "right");
    // the pin is let go only after the nut is on
    let release = prims
        .iter()
        .rposition(|p| p.name == "openGripper" && p.params.get("part").unwrap() == "idler_pin")
        .expect("the pin is released");
    assert!(release > nut);
    let arms: std::collections::BTreeSet<&str> = prims
        .iter()
        .map(|p| p.arm.as_str())
        .filter(|a| !a.is_empty())
        .collect();
    assert_eq!(arms.len(), 2);
    // arms follow asm:assignedArm elsewhere: the bearing is inserted from the front
    let ins = plan
        .primitives
        .iter()
        .find(|p| p.step == step_of("bearing_in_plate") && p.name == "insert")
        .unwrap();
    assert_eq!(ins.arm, "right");
}

#[test]
fn a_user_skill_file_changes_the_plan_without_code() {
    let plan = plan_for(
        "examples/paper-example.yaml",
        &["tests/fixtures/htn/torque-screw.ttl"],
    )
    .unwrap();
    validate(&plan).unwrap();
    assert_eq!(fasten_of(&plan, 1), ["torqueScrew", "checkTorque"]);
    assert!(!plan.primitives.iter().any(|p| p.name == "screw"));
    let fasten = plan.tasks[1]
        .skills
        .iter()
        .find(|s| s.method == "fastenByTorqueScrewing")
        .unwrap();
    let names: Vec<&str> = fasten
        .primitives
        .iter()
        .map(|&i| plan.primitives[i].name.as_str())
        .collect();
    assert_eq!(names, ["torqueScrew", "checkTorque"]);
}

#[test]
fn a_malformed_condition_is_a_located_bad_condition() {
    let path = home().join("examples/paper-example.yaml");
    let r = Workspace::new(
        kb_args(&["tests/fixtures/htn/bad-condition.ttl"]),
        Default::default(),
    )
    .reason(Some(MissionSource::File(&path)))
    .unwrap_or_else(|_| panic!("reasoning failed"));
    let errs = load_domain(&r.kb, &r.model).unwrap_err();
    assert_eq!(errs.len(), 1);
    let d = Diagnostic::from(&errs[0]);
    assert_eq!(d.code, "bad-condition");
    let loc = d
        .location
        .clone()
        .unwrap_or_else(|| panic!("no location: {:?}", errs[0]));
    assert!(loc.file.ends_with("bad-condition.ttl"), "{}", loc.file);
    assert_eq!(loc.line, 9);
    assert!(d.message.contains("in-hand(?part ?arm)"), "{}", d.message);
}

#[test]
fn the_validator_rejects_a_removed_or_reordered_primitive() {
    let plan = plan_for("examples/paper-example.yaml", &[]).unwrap();
    validate(&plan).unwrap();
    // remove the grasp of pC: the transport after it finds pC not in hand
    let mut t = plan.clone();
    let g = t.primitives.iter().position(|p| p.name == "grasp").unwrap();
    t.primitives.remove(g);
    assert_eq!(
        validate(&t).unwrap_err(),
        ValidationError::Precondition {
            index: g,
            name: "transport".into(),
            clause: "in-hand(pC, left)".into()
        }
    );
    // swap align and transport
    let mut t = plan.clone();
    let a = t
        .primitives
        .iter()
        .position(|p| p.name == "transport")
        .unwrap();
    t.primitives.swap(a, a + 1);
    assert_eq!(
        validate(&t).unwrap_err(),
        ValidationError::Precondition {
            index: a,
            name: "alignToFeature".into(),
            clause: "near(pC, pD)".into()
        }
    );
    // drop the last primitive: the goal still holds? no: verify is gone but attached(a0) holds;
    // drop the press instead
    let mut t = plan.clone();
    let p = t.primitives.iter().position(|p| p.name == "press").unwrap();
    t.primitives.remove(p);
    let e = validate(&t).unwrap_err();
    assert!(
        matches!(&e, ValidationError::Precondition { index, .. } if *index >= p),
        "{e}"
    );
    assert!(e.to_string().contains("attached(a0)"), "{e}");
}

#[test]
fn limits_end_the_search() {
    let path = home().join("examples/wrs2020-belt-drive.yaml");
    let r = Workspace::new(kb_args(&[]), Default::default())
        .reason(Some(MissionSource::File(&path)))
        .unwrap_or_else(|_| panic!());
    let domain = load_domain(&r.kb, &r.model).unwrap();
    let problem = task_problem(&r.kb, &r.model, &mission_plan(&path)).unwrap();
    let limits = HtnLimits {
        max_expansions: 50,
        expansions_per_step: 0,
        ..HtnLimits::default()
    };
    let e = plan_tasks(&problem, &domain, &limits).unwrap_err();
    assert!(
        matches!(
            e,
            HtnError::Limit {
                kind: htn::LimitKind::Expansions,
                ..
            }
        ),
        "{e}"
    );
    assert_eq!(Diagnostic::from(&e).code, "htn-limit");
    // a method that recurses forever hits the depth limit
    let mut d = domain.clone();
    let fin = d.tasks.get_mut("finishStep").unwrap();
    fin.methods[1].subtasks.insert(
        0,
        htn::Subtask {
            name: "finishStep".into(),
            bind: vec![],
        },
    );
    fin.methods.swap(0, 1);
    let e = plan_tasks(&problem, &d, &HtnLimits::default()).unwrap_err();
    assert!(
        matches!(
            e,
            HtnError::Limit {
                kind: htn::LimitKind::Depth,
                ..
            }
        ),
        "{e}"
    );
}

/// A hand-built domain: `grab` binds `?arm` from the state (the first free gripper in
/// the atoms' string order: `arm10` before `arm9`), makes every attachment of the motion
/// (`attached(?attachment)` once per attachment), and a step with no free gripper fails
/// naming the clause as far as it is ground.
#[test]
fn free_variables_bind_in_string_order_and_failures_name_the_clause() {
    use asmkb::htn::{
        CompoundTask, Domain, Method, Motion, MotionBindings, MotionPoses, Operator, ProblemStep,
        TaskProblem,
    };
    use asmkb::logic::{Atom, Cnf, State, parse_clause};
    let cnf = |cs: &[&str]| Cnf(cs.iter().map(|c| parse_clause(c).unwrap()).collect());
    let lits = |c: &str| parse_clause(c).unwrap().0;
    let atom = |n: &str, a: &[&str]| Atom {
        name: n.into(),
        args: a.iter().map(|x| (*x).into()).collect(),
    };
    let mut d = Domain::default();
    d.operators.insert(
        "grab".into(),
        Operator {
            name: "grab".into(),
            skill: "pickUp".into(),
            pre: cnf(&["gripper-empty(?arm)", "part(?part) | tool(?part)"]),
            post: cnf(&["holding(?arm, ?part)", "attached(?attachment)"]),
            add: lits("holding(?arm, ?part)")
                .into_iter()
                .chain(lits("attached(?attachment)"))
                .collect(),
            del: lits("gripper-empty(?arm)"),
            computes: Vec::new(),
            source: None,
        },
    );
    d.tasks.insert(
        "attachMotion".into(),
        CompoundTask {
            name: "attachMotion".into(),
            is_skill: false,
            methods: vec![Method {
                name: "byGrabbing".into(),
                task: "attachMotion".into(),
                priority: 0,
                pre: cnf(&["!broken(?part)"]),
                subtasks: vec![htn::Subtask {
                    name: "grab".into(),
                    bind: vec![],
                }],
                post: Cnf::default(),
                source: None,
            }],
        },
    );
    let mut initial = State::default();
    for a in ["arm9", "arm10", "right"] {
        initial.add(atom("gripper-empty", &[a]));
    }
    let parts = ["p1", "p2", "p3", "p4"];
    let mut steps = Vec::new();
    for (i, p) in parts.iter().enumerate() {
        initial.add(atom("part", &[p]));
        let mut b = MotionBindings::new();
        b.insert("part".into(), p.to_string());
        let atts = vec![format!("a{i}x"), format!("a{i}y")];
        steps.push(ProblemStep {
            index: i,
            kind: "attach".into(),
            label: format!("attach {p}"),
            attachments: atts.clone(),
            done: false,
            after: if i > 0 { vec![i - 1] } else { vec![] },
            motions: vec![Motion {
                task: "attachMotion".into(),
                bindings: b,
                attachments: atts,
                poses: MotionPoses::new(),
                approach: None,
            }],
            finish: None,
        });
    }
    let mut problem = TaskProblem {
        mission: "hand-built".into(),
        initial,
        goal: Vec::new(),
        steps,
    };
    // three grippers for four parts: the fourth step has none left
    let e = plan_tasks(&problem, &d, &HtnLimits::default()).unwrap_err();
    let HtnError::NoPlan { step, failure, .. } = &e else {
        panic!("expected no plan, got {e}");
    };
    assert_eq!(*step, 3);
    assert_eq!(failure.task, "grab(part=p4, attachment=a3x+a3y)");
    assert_eq!(failure.methods.len(), 1);
    assert_eq!(failure.methods[0].reason, "precondition");
    assert_eq!(
        failure.methods[0].clause.as_deref(),
        Some("gripper-empty(?arm)")
    );
    problem.steps.pop();
    let plan = plan_tasks(&problem, &d, &HtnLimits::default()).unwrap();
    validate(&plan).unwrap();
    let arms: Vec<&str> = plan.primitives.iter().map(|p| p.arm.as_str()).collect();
    assert_eq!(arms, ["arm10", "arm9", "right"]);
    let p = &plan.primitives[1];
    assert_eq!(p.params.get("attachment").unwrap(), "a1x+a1y");
    assert_eq!(
        p.add().iter().map(|a| a.to_string()).collect::<Vec<_>>(),
        ["holding(arm9, p2)", "attached(a1x)", "attached(a1y)"]
    );
    assert_eq!(
        p.post().to_string(),
        "holding(arm9, p2) & attached(a1x) & attached(a1y)"
    );
    assert_eq!(
        p.pre().to_string(),
        "gripper-empty(arm9) & (part(p2) | tool(p2))"
    );
    assert_eq!(plan.tasks[1].skills[0].skill, "pickUp");
    assert_eq!(plan.tasks[1].skills[0].method, "byGrabbing");
}
