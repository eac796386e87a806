//! The contingency engine on the paper example: every catalog entry is classified and
//! repaired as Table I / ontology/contingency.ttl say, and the paper's six Section VI
//! cases reproduce.

mod contingency_support;
use contingency_support::*;

use asmkb::contingency::FaultSpec;
use asmkb::contingency::engine::RunOptions;

struct Want {
    fault: &'static str,
    level: &'static str,
    order: Option<&'static str>,
    axis: Option<&'static str>,
    repair: &'static str,
    outcome: &'static str,
}

fn check(p: &asmkb::workspace::Pipeline, w: &Want) -> asmkb::contingency::RunReport {
    let r = run(p, "paper-example.yaml", &[w.fault]);
    let c = r
        .contingencies
        .first()
        .unwrap_or_else(|| panic!("{}: no contingency observed\n{}", w.fault, r.to_text(true)));
    let name = w.fault.split(['@', ':']).next().unwrap();
    assert_eq!(c.name, name, "{}", w.fault);
    assert_eq!(c.decision.level, w.level, "{}: level", w.fault);
    if w.order.is_some() {
        assert_eq!(c.decision.order.as_deref(), w.order, "{}: order", w.fault);
    }
    if w.axis.is_some() {
        assert_eq!(c.decision.axis.as_deref(), w.axis, "{}: axis", w.fault);
    }
    assert_eq!(
        c.decision.repair.as_deref(),
        Some(w.repair),
        "{}: repair\n{}",
        w.fault,
        r.to_text(true)
    );
    assert_eq!(
        c.outcome,
        w.outcome,
        "{}: outcome\n{}",
        w.fault,
        r.to_text(true)
    );
    assert!(!c.node.is_empty(), "{}: node path", w.fault);
    let j = r.to_json();
    for k in [
        "name", "node", "level", "order", "axis", "repair", "outcome", "proof", "symptom",
        "rejected",
    ] {
        assert!(
            j["contingencies"][0].get(k).is_some(),
            "{}: json field {k}",
            w.fault
        );
    }
    r
}

const FIRST: &[Want] = &[
    Want {
        fault: "wrong-configuration@pC",
        level: "task",
        order: Some("first"),
        axis: Some("grounding"),
        repair: "replacePartSubgoal",
        outcome: "recovered",
    },
    Want {
        fault: "station-moved@pC",
        level: "task",
        order: Some("first"),
        axis: Some("grounding"),
        repair: "redetectStation",
        outcome: "recovered",
    },
    Want {
        fault: "part-not-in-hand@pB",
        level: "task",
        order: Some("first"),
        axis: Some("grounding"),
        repair: "retryPickUpSegment",
        outcome: "recovered",
    },
    Want {
        fault: "alignment-failed@pB",
        level: "task",
        order: Some("first"),
        axis: Some("grounding"),
        repair: "realignFromRegroundedPose",
        outcome: "recovered",
    },
    Want {
        fault: "not-detected@pC",
        level: "skill",
        order: Some("first"),
        axis: Some("grounding"),
        repair: "moveCameraAndRetry",
        outcome: "recovered",
    },
    Want {
        fault: "grasp-failed@pB",
        level: "skill",
        order: Some("first"),
        axis: Some("grounding"),
        repair: "retryGrasp",
        outcome: "recovered",
    },
    Want {
        fault: "part-dropped@pB",
        level: "skill",
        order: Some("first"),
        axis: Some("grounding"),
        repair: "pickUpFromNewPose",
        outcome: "recovered",
    },
    Want {
        fault: "driver-dropout@pB",
        level: "unclassified",
        order: None,
        axis: None,
        repair: "resetDriverAndRetry",
        outcome: "recovered",
    },
    Want {
        fault: "sensor-noise@pB",
        level: "unclassified",
        order: None,
        axis: None,
        repair: "detectNTimesLeastError",
        outcome: "recovered",
    },
];

#[test]
fn every_first_order_and_unclassified_fault_is_classified_repaired_and_the_run_succeeds() {
    let p = build("paper-example.yaml");
    for w in FIRST {
        let r = check(&p, w);
        assert!(
            r.success(),
            "{}: run should succeed\n{}",
            w.fault,
            r.to_text(true)
        );
        assert_eq!(r.attachments_done, ["a0", "a1", "a2"]);
    }
}

#[test]
fn jammed_stops_safely_and_reports_missing_compliance() {
    let p = build("paper-example.yaml");
    let r = check(
        &p,
        &Want {
            fault: "jammed",
            level: "skill",
            order: Some("higher"),
            axis: Some("procedural"),
            repair: "stopSafelyReportCompliance",
            outcome: "stopped",
        },
    );
    assert_eq!(r.status, "STOPPED");
    assert!(!r.goal_reached);
    assert_eq!(
        r.contingencies[0].decision.missing_knowledge.as_deref(),
        Some("compliance")
    );
    assert!(r.to_text(true).contains("compliance"));
}

#[test]
fn part_substituted_replans_the_task_with_insertion() {
    let p = build("paper-example.yaml");
    let r = check(
        &p,
        &Want {
            fault: "part-substituted:dowel",
            level: "task",
            order: Some("higher"),
            axis: Some("elemental"),
            repair: "replanTaskWithNewType",
            outcome: "recovered",
        },
    );
    assert!(r.success(), "{}", r.to_text(true));
    let applied = r.contingencies[0].applied.clone().unwrap_or_default();
    assert!(applied.contains("pB is a dowel"), "{applied}");
    let prims = applied.split("primitives: ").nth(1).unwrap_or_default();
    assert!(
        prims.contains("insert") && !prims.contains("screw"),
        "replanned with insert, not screw: {applied}"
    );
}

#[test]
fn out_of_order_a2_is_undone_and_pi_resumed() {
    let p = build("paper-example.yaml");
    let r = check(
        &p,
        &Want {
            fault: "out-of-order@a2",
            level: "mission",
            order: None,
            axis: None,
            repair: "undoAndResume",
            outcome: "recovered",
        },
    );
    assert!(r.success(), "{}", r.to_text(true));
    let applied = r.contingencies[0].applied.clone().unwrap_or_default();
    assert!(applied.contains("undo a2"), "{applied}");
}

/// a1 (B into C) done early leaves the motion of B half made: the state is consistent
/// with pi, which goes on, and the task planner finishes a2 with B where it is (grasped
/// in place, screwed on into D) instead of detecting it at a station it has left.
#[test]
fn out_of_order_a1_resumes_pi_finishing_the_screw_in_place() {
    let p = build("paper-example.yaml");
    let r = check(
        &p,
        &Want {
            fault: "out-of-order@a1",
            level: "mission",
            order: Some("first"),
            axis: None,
            repair: "undoAndResume",
            outcome: "recovered",
        },
    );
    assert!(r.success(), "{}", r.to_text(true));
    assert_eq!(r.attachments_done.len(), 3, "{:?}", r.attachments_done);
    let applied = r.contingencies[0].applied.clone().unwrap_or_default();
    let prims = applied.split("primitives: ").nth(1).unwrap_or_default();
    let prims: Vec<&str> = prims.split(',').collect();
    // B: regrasped in place and screwed once (a2); only A is detected at its station
    assert_eq!(prims.first(), Some(&"regraspInPlace"), "{applied}");
    assert_eq!(
        prims.iter().filter(|p| **p == "screw").count(),
        1,
        "{applied}"
    );
    assert_eq!(
        prims.iter().filter(|p| **p == "detectObject").count(),
        1,
        "{applied}"
    );
}

#[test]
fn out_of_order_a0_plans_pi_hat() {
    let p = build("paper-example.yaml");
    let r = check(
        &p,
        &Want {
            fault: "out-of-order@a0",
            level: "mission",
            order: None,
            axis: None,
            repair: "planPiHat",
            outcome: "recovered",
        },
    );
    assert!(r.success(), "{}", r.to_text(true));
    let applied = r.contingencies[0].applied.clone().unwrap_or_default();
    assert!(applied.contains("pi-hat re-grounds"), "{applied}");
}

/// The rung and outcome of each entry of the report, in order.
fn ladder(r: &asmkb::contingency::RunReport) -> Vec<(u32, &str)> {
    r.contingencies
        .iter()
        .map(|c| (c.decision.rung.unwrap_or(0), c.outcome.as_str()))
        .collect()
}

#[test]
fn a_grasp_that_keeps_failing_climbs_every_rung_to_the_operator_in_one_run() {
    let p = build("wrs2020-belt-drive.yaml");
    let r = run(
        &p,
        "wrs2020-belt-drive.yaml",
        &["grasp-failed@screw_m1:100"],
    );
    assert_eq!(
        ladder(&r),
        [
            (1, "escalated"),
            (2, "escalated"),
            (3, "escalated"),
            (4, "stopped")
        ],
        "{}",
        r.to_text(true)
    );
    assert_eq!(r.status, "STOPPED", "{}", r.to_text(true));
    assert!(!r.success());
    // one contingency, whose attempts carried over from rung to rung
    assert!(r.contingencies.iter().all(|c| c.contingency == 0));
    let last = r.contingencies.last().unwrap();
    assert_eq!(
        last.decision.repair.as_deref(),
        Some("operatorIntervention")
    );
    assert!(last.attempts["retryGrasp"] >= 3, "{:?}", last.attempts);
    assert_eq!(last.attempts["taskReplan"], 1, "{:?}", last.attempts);
    assert_eq!(last.attempts["missionReplan"], 1, "{:?}", last.attempts);
    assert_eq!(
        r.replans, 2,
        "a task replan and a mission replan were applied"
    );
    assert!(
        r.stop_reason
            .as_deref()
            .unwrap_or("")
            .contains("operatorIntervention"),
        "{:?}",
        r.stop_reason
    );
    assert!(r.world_violations.is_empty(), "{:?}", r.world_violations);
}

#[test]
fn exhausted_precompiled_retries_escalate_to_a_task_replan_that_recovers() {
    // four failed grasps spend retryGrasp's three attempts (and the outer retries the
    // tree carries); the task replan's tree then grasps with the fault gone
    let p = build("paper-example.yaml");
    let r = run(&p, "paper-example.yaml", &["grasp-failed@pB:12"]);
    let l = ladder(&r);
    assert_eq!(l.first(), Some(&(1, "escalated")), "{}", r.to_text(true));
    assert!(
        l.iter().all(|(_, o)| *o != "stopped") && r.success(),
        "{}",
        r.to_text(true)
    );
    assert_eq!(
        l.last().map(|x| x.1),
        Some("recovered"),
        "{}",
        r.to_text(true)
    );
    assert!(l.iter().any(|x| x.0 == 2), "climbed to rung 2: {l:?}");
    assert!(r.contingencies[1].attempts["retryGrasp"] >= 3);
}

#[test]
fn a_recurring_fault_is_one_contingency_and_a_new_step_starts_afresh() {
    // two grasps fail at pB's step: one contingency seen twice, not two
    let p = build("paper-example.yaml");
    let r = run(&p, "paper-example.yaml", &["grasp-failed@pB:2"]);
    assert!(r.success(), "{}", r.to_text(true));
    assert_eq!(r.contingencies.len(), 1, "{}", r.to_text(true));
    assert_eq!(r.contingencies[0].observations, 2);
    assert_eq!(r.contingencies[0].outcome, "recovered");
    // faults at two different parts' steps are two contingencies, each from zero
    let r = run(
        &p,
        "paper-example.yaml",
        &["grasp-failed@pB", "grasp-failed@pA"],
    );
    assert!(r.success(), "{}", r.to_text(true));
    let ids: Vec<usize> = r.contingencies.iter().map(|c| c.contingency).collect();
    assert_eq!(ids, [0, 1], "{}", r.to_text(true));
    assert!(r.contingencies.iter().all(|c| c.attempts.is_empty()));
}

#[test]
fn the_decision_cap_is_a_safe_stop_labelled_as_such_never_recovered() {
    let p = build("paper-example.yaml");
    let opts = RunOptions {
        faults: vec![FaultSpec::parse("grasp-failed@pB:100").unwrap()],
        max_decisions: 2,
        ..RunOptions::default()
    };
    let r = run_opts(&p, "paper-example.yaml", &opts);
    assert_eq!(r.status, "STOPPED", "{}", r.to_text(true));
    assert!(
        r.stop_reason
            .as_deref()
            .unwrap_or("")
            .starts_with("decision cap"),
        "{:?}",
        r.stop_reason
    );
    assert!(r.contingencies.iter().all(|c| c.outcome != "recovered"));
    assert_eq!(r.contingencies.last().unwrap().outcome, "stopped");
}

#[test]
fn fault_specs_parse_with_clear_errors() {
    let p = build("paper-example.yaml");
    let cat = asmkb::kb::contingency::fault_catalog(&p.reasoned.model).expect("catalog");
    let parse = |t: &str| FaultSpec::parse_in(t, &cat);
    let s = parse("grasp-failed@pB:5").unwrap();
    assert_eq!(
        (s.name.as_str(), s.target.as_deref(), s.count),
        ("grasp-failed", Some("pB"), 5)
    );
    let s = parse("part-substituted:dowel").unwrap();
    assert_eq!(s.observed_type.as_deref(), Some("dowel"));
    let e = parse("not-detcted@pC").unwrap_err();
    assert!(e.contains("did you mean `not-detected`"), "{e}");
    assert!(
        parse("grasp-failed:zero")
            .unwrap_err()
            .contains("failure count")
    );
    assert!(
        parse("grasp-failed:0")
            .unwrap_err()
            .contains("failure count")
    );
    assert!(parse("out-of-order").unwrap_err().contains("attachment"));
    assert!(parse("part-substituted").unwrap_err().contains("type"));
    assert!(parse("@pB").unwrap_err().contains("no fault name"));
    // every kind of the KB's catalog can be named, none is Rust
    assert!(cat.kinds().len() >= 12);
    for k in cat.kinds() {
        assert!(
            !k.leaves.is_empty() || k.name == "out-of-order",
            "{}",
            k.name
        );
    }
}

#[test]
fn anticipated_replans_give_the_same_report_as_replans_computed_on_failure() {
    // anticipation only moves when a replan is computed (a worker thread, ahead of
    // need); every report, escalations and pi-hat included, must be the same
    for (name, faults, rate, seed) in [
        ("paper-example.yaml", vec!["grasp-failed@pB:12"], 0.0, 1),
        ("paper-example.yaml", vec!["out-of-order@a0"], 0.0, 1),
        // undo and resume: an attachment undone, then done again
        ("paper-example.yaml", vec!["out-of-order@a2"], 0.0, 1),
        ("wrs2020-belt-drive.yaml", vec![], 0.3, 7),
        ("wrs2020-belt-drive.yaml", vec![], 0.3, 11),
        ("wrs2020-belt-drive.yaml", vec!["grasp-failed:9"], 0.0, 1),
        (
            "wrs2020-belt-drive.yaml",
            vec!["out-of-order@motor_screw3"],
            0.0,
            1,
        ),
        // a look-alike type and a type no look-alike names (the simulated tick runs
        // the whole step, so the retype asked for is still queued when the part turns
        // out to be of the other type: the engine withdraws it and computes it)
        ("paper-example.yaml", vec!["part-substituted:dowel"], 0.0, 1),
        (
            "wrs2020-belt-drive.yaml",
            vec!["part-substituted@screw_m1:screw-m4"],
            0.0,
            1,
        ),
        (
            "wrs2020-belt-drive.yaml",
            vec!["part-substituted@screw_m1:dowel"],
            0.0,
            1,
        ),
    ] {
        let p = build(name);
        let opts = RunOptions {
            faults: faults
                .iter()
                .map(|f| FaultSpec::parse(f).expect("spec"))
                .collect(),
            fault_rate: rate,
            seed,
            ..RunOptions::default()
        };
        let plain = run_opts(&p, name, &opts);
        let ahead = run_opts(
            &p,
            name,
            &RunOptions {
                anticipate: true,
                ..opts.clone()
            },
        );
        assert_eq!(
            plain.to_json(),
            ahead.to_json(),
            "{name} {faults:?} rate {rate} seed {seed}"
        );
        if faults.first() == Some(&"grasp-failed@pB:12") {
            assert!(plain.replans >= 1, "the case must replan");
        }
    }
}

#[test]
fn an_anticipated_repaired_tree_equals_the_one_computed_on_failure() {
    use asmkb::bt::write_xml;
    use asmkb::contingency::engine::{Engine, Replanner, SPECULATE_AHEAD};
    let p = build("wrs2020-belt-drive.yaml");
    let replanner = Replanner::new(&p).expect("replanner");
    let mut engine = Engine::new(&p, true).expect("engine");
    engine.set_anticipation(true);
    let mut done: Vec<String> = Vec::new();
    for step in p.mission_plan.steps.iter().take(4) {
        done.extend(step.attachments.iter().map(|a| a.to_string()));
        engine.anticipate(&done);
    }
    // the latest request is computed (the earlier ones may be skipped as superseded)
    for k in [done.len(), 1, 0] {
        let d = &done[..k];
        let ahead = engine.repaired_tree(d).expect("anticipated");
        let now = replanner.replan(&p.policy, d).expect("replan");
        assert_eq!(write_xml(&ahead.doc), write_xml(&now.doc), "done {d:?}");
        assert_eq!(ahead.plan, now.plan);
    }
    // speculation: given the time, the worker computes the replan from the attachments
    // done and from them plus each attachment of the plan not done, and those are the
    // trees a failure takes; two attachments done early are not speculated on
    let mut engine = Engine::new(&p, true).expect("engine");
    engine.set_anticipation(true);
    engine.anticipate(&done);
    engine.wait_for_anticipation();
    assert!(engine.is_anticipated(&done));
    let early: Vec<String> = p
        .mission_plan
        .steps
        .iter()
        .flat_map(|s| s.attachments.iter().map(|a| a.to_string()))
        .filter(|a| !done.contains(a))
        .collect();
    assert!(
        early.len() > 20 && early.len() <= SPECULATE_AHEAD,
        "{}",
        early.len()
    );
    let two = [done.clone(), early[..2].to_vec()].concat();
    assert!(!engine.is_anticipated(&two));
    for x in &early {
        let d = [done.clone(), vec![x.clone()]].concat();
        assert!(engine.is_anticipated(&d), "done {d:?} was speculated on");
        let ahead = engine.repaired_tree(&d).expect("speculated");
        assert!(!engine.is_anticipated(&d), "taken");
        let now = replanner.replan(&p.policy, &d).expect("replan");
        assert_eq!(write_xml(&ahead.doc), write_xml(&now.doc), "done {d:?}");
        assert_eq!(ahead.mission_plan, now.mission_plan);
    }
    match engine.repaired_tree(&["no-such-attachment".to_string()]) {
        Err(err) => assert!(err.contains("no-such-attachment"), "{err}"),
        Ok(_) => panic!("a replan from an unknown attachment must fail"),
    }
}

#[test]
fn an_anticipated_retype_equals_the_one_computed_on_failure() {
    use asmkb::bt::write_xml;
    use asmkb::kb::contingency::look_alike_types;
    let name = "wrs2020-belt-drive.yaml";
    let p = build(name);
    // the catalog's look-alikes reach the mission's parts through the rules
    let looks = look_alike_types(&p.reasoned.model);
    assert_eq!(
        looks.get("screw_m1").map(Vec::as_slice),
        Some(&["screw-m4".to_string(), "set-screw-m3".to_string()][..])
    );
    assert!(
        !looks.contains_key("motor"),
        "no look-alike declared for a motor"
    );
    // the step in hand after the first four: its parts' look-alikes are prepared
    let done = done_after(&p, 4);
    let step = &p.mission_plan.steps[4];
    let retypes: Vec<(String, String)> = step
        .parts
        .iter()
        .flat_map(|x| {
            looks
                .get(x.as_str())
                .into_iter()
                .flatten()
                .map(move |t| (x.to_string(), t.clone()))
        })
        .collect();
    assert!(
        !retypes.is_empty(),
        "step {:?} has a look-alike part",
        step.parts
    );
    let mut rebuilt = 0;
    for (part, ty) in &retypes {
        let mut engine = engine_with_retype(&p, name);
        engine.set_anticipation(true);
        engine.anticipate(&done);
        engine.wait_for_anticipation();
        assert!(
            engine.is_substitution_anticipated(part, ty, &done),
            "{part}: {ty}"
        );
        // a type that is not a look-alike is not prepared, nor from other attachments
        assert!(!engine.is_substitution_anticipated(part, "dowel", &done));
        assert!(!engine.is_substitution_anticipated(part, ty, &done[..1]));
        let ahead = engine.substitute(part, ty, &done);
        let mut cold = engine_with_retype(&p, name);
        let now = cold.substitute(part, ty, &done);
        // a look-alike that no longer mates is refused the same way, ahead or not
        let (ahead, now) = match (ahead, now) {
            (Ok(a), Ok(n)) => (a, n),
            (Err(a), Err(n)) => {
                assert_eq!(a, n, "{part}: {ty}");
                assert!(
                    n.contains("error[no-mate]") || n.contains("error[mate-taken]"),
                    "{n}"
                );
                continue;
            }
            (a, n) => panic!(
                "{part}: {ty}: ahead {:?}, at need {:?}",
                a.is_ok(),
                n.is_ok()
            ),
        };
        rebuilt += 1;
        assert_eq!(write_xml(&ahead.doc), write_xml(&now.doc), "{part}: {ty}");
        assert_eq!(ahead.plan, now.plan);
        let (ra, rn) = (
            engine.retyped().expect("switched"),
            cold.retyped().expect("switched"),
        );
        assert_eq!(ra.pipeline.mission_plan, rn.pipeline.mission_plan);
        assert_eq!(ra.substitutions, vec![(part.clone(), ty.clone())]);
        // the new type changed the plan: the part's task is replanned
        assert_ne!(now.plan.primitives, engine.initial.plan.primitives);
        // and the next replan continues from the rebuilt pipeline, anticipated too
        engine.anticipate(&done);
        engine.wait_for_anticipation();
        assert!(engine.is_anticipated(&done));
        let next = engine.repaired_tree(&done).expect("replan");
        let again = cold.repaired_tree(&done).expect("replan");
        assert_eq!(write_xml(&next.doc), write_xml(&again.doc));
        assert_eq!(next.plan, now.plan, "a replan from the same attachments");
    }
    assert!(rebuilt >= 1, "no look-alike of {retypes:?} mates");
    // an unknown part is an error, not a panic
    let mut cold = engine_with_retype(&p, name);
    match cold.substitute("no-such-part", "dowel", &done) {
        Err(err) => assert!(err.contains("no-such-part"), "{err}"),
        Ok(_) => panic!("a retype of an unknown part must fail"),
    }
}

#[test]
fn a_second_substitution_keeps_the_first() {
    use asmkb::rules::{Pred, Term};
    let name = "wrs2020-belt-drive.yaml";
    let p = build(name);
    let mut engine = engine_with_retype(&p, name);
    engine
        .substitute("screw_m1", "set-screw-m3", &[])
        .expect("first");
    engine
        .substitute("screw_m2", "set-screw-m3", &[])
        .expect("second");
    let r = engine.retyped().expect("retyped");
    assert_eq!(
        r.substitutions,
        vec![
            ("screw_m1".to_string(), "set-screw-m3".to_string()),
            ("screw_m2".to_string(), "set-screw-m3".to_string())
        ]
    );
    let model = &r.pipeline.reasoned.model;
    let ns = asmkb::vocab::mission_ns("wrs2020-belt-drive");
    let is = |part: &str, ty: &str| {
        model.contains(
            &Pred::iri(asmkb::vocab::RDF_TYPE),
            &[
                Term::iri(&format!("{ns}{part}")),
                Term::iri(&format!("{}{ty}", asmkb::vocab::KB)),
            ],
        )
    };
    assert!(
        is("screw_m1", "set-screw-m3"),
        "the first substitution is kept"
    );
    assert!(is("screw_m2", "set-screw-m3"));
    assert!(!is("screw_m1", "screw-m3"), "the old type is gone");
    assert!(is("screw_m3", "screw-m3"), "other parts keep theirs");
    // the rebuilt plan's locations name the user's mission, not a copy of it
    let files: std::collections::BTreeSet<String> = r
        .pipeline
        .mission_plan
        .edges
        .iter()
        .flat_map(|e| &e.reasons)
        .filter_map(|x| match x {
            asmkb::mission_planner::EdgeReason::BlockedBy { loc, .. } => Some(loc.file.to_string()),
            _ => None,
        })
        .collect();
    // (a relation derived by geometry names its cast instead, citing the mission too)
    let path = mission(name).display().to_string();
    assert!(files.contains(&path), "{files:?}");
    assert!(
        files
            .iter()
            .all(|f| *f == path || (f.starts_with("geometry:") && f.contains(&path))),
        "{files:?}"
    );
}

#[test]
fn anticipated_substitutions_follow_the_engine_s_retype_and_its_current_types() {
    use asmkb::contingency::engine::Engine;
    use asmkb::contingency::setup::retyper;
    let name = "wrs2020-belt-drive.yaml";
    let p = build(name);
    let done = done_after(&p, 4);
    assert!(
        p.mission_plan.steps[4]
            .parts
            .iter()
            .any(|x| x == "screw_bp1")
    );
    let mut engine = Engine::new(&p, true).expect("engine");
    // anticipation on before the engine is given its retype: each request takes the
    // retype the engine has when it asks
    engine.set_anticipation(true);
    engine.retype = Some(retyper(&workspace(), &mission(name)));
    engine.anticipate(&done);
    engine.wait_for_anticipation();
    assert!(engine.is_substitution_anticipated("screw_bp1", "screw-m3", &done));
    assert!(engine.is_substitution_anticipated("screw_bp1", "screw-m4x16", &done));
    // an M3 screw does not mate the M4 holes: refused with the mates' reason
    match engine.substitute("screw_bp1", "screw-m3", &done) {
        Err(e) => assert!(e.contains("error[no-mate]"), "{e}"),
        Ok(_) => panic!("an M3 screw must not replace an M4 one"),
    }
    engine
        .substitute("screw_bp1", "screw-m4x16", &done)
        .expect("anticipated substitution");
    // screw_bp1 is a screw-m4x16 now: its look-alikes are those of a screw-m4x16, read
    // from the rebuilt pipeline, and not the type it has
    engine.anticipate(&done);
    engine.wait_for_anticipation();
    assert!(engine.is_substitution_anticipated("screw_bp1", "screw-m4", &done));
    assert!(!engine.is_substitution_anticipated("screw_bp1", "screw-m4x16", &done));
    engine
        .substitute("screw_bp1", "screw-m4", &done)
        .expect("back to its type");
    assert_eq!(
        engine.retyped().expect("retyped").substitutions,
        vec![
            ("screw_bp1".to_string(), "screw-m4x16".to_string()),
            ("screw_bp1".to_string(), "screw-m4".to_string())
        ]
    );
    // the plan back to the mission's type is the original one
    let back = engine.repaired_tree(&done).expect("replan");
    let mut plain = Engine::new(&p, true).expect("engine");
    let orig = plain.repaired_tree(&done).expect("replan");
    assert_eq!(back.plan, orig.plan);
}

#[test]
fn at_a_robot_s_pace_no_replan_waits_and_the_report_is_the_same() {
    // the worker given the time a robot's motions would (worker_keeps_up): a task
    // replan, an out-of-order attachment and a look-alike substitution each find their
    // tree computed ahead; a type that is no look-alike is rebuilt at need
    for (name, fault, ahead) in [
        ("wrs2020-belt-drive.yaml", "grasp-failed:9", true),
        ("wrs2020-belt-drive.yaml", "out-of-order@motor_screw3", true),
        (
            "wrs2020-belt-drive.yaml",
            "part-substituted@screw_m1:set-screw-m3",
            true,
        ),
        ("paper-example.yaml", "part-substituted:dowel", true),
        // (a screw of another type with the same thread: no look-alike, but it mates)
        ("paper-example.yaml", "part-substituted@pB:screw-m3", false),
    ] {
        let p = build(name);
        let opts = RunOptions {
            faults: vec![FaultSpec::parse(fault).expect("spec")],
            ..RunOptions::default()
        };
        let plain = run_opts(&p, name, &opts);
        let paced = run_opts(
            &p,
            name,
            &RunOptions {
                anticipate: true,
                worker_keeps_up: true,
                ..opts.clone()
            },
        );
        assert_eq!(plain.to_json(), paced.to_json(), "{name} {fault}");
        assert!(plain.success(), "{name} {fault}: {:?}", plain.stop_reason);
        assert!(paced.replans >= 1, "{name} {fault}: the case replans");
        assert!(
            plain.replans_at_need >= 1,
            "{name} {fault}: computed at need without it"
        );
        if ahead {
            assert_eq!(
                paced.replans_at_need, 0,
                "{name} {fault}: nothing computed at need"
            );
        } else {
            assert_eq!(paced.replans_at_need, 1, "{name} {fault}: not a look-alike");
        }
        // one latency per decision, whatever the pace
        assert_eq!(plain.repair_latencies.len(), paced.repair_latencies.len());
    }
}

#[test]
fn a_retype_of_a_mission_that_is_not_utf8_says_where() {
    use asmkb::contingency::setup::retyper;
    let dir = std::env::temp_dir().join(format!("asmkb-retype-utf8-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.yaml");
    std::fs::write(&path, b"name: bad\nparts:\n  p\xff: screw0\n").unwrap();
    let rt = retyper(&workspace(), &path);
    let err = match rt(&[("p".to_string(), "dowel".to_string())], &[]) {
        Err(e) => e,
        Ok(_) => panic!("a mission that is not UTF-8 must not rebuild"),
    };
    assert!(err.contains("invalid-utf8"), "{err}");
    assert!(
        err.contains("bad.yaml:3:4"),
        "at its line and column: {err}"
    );
    assert!(!err.contains('\n'), "one line: {err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_look_alike_that_no_longer_mates_ends_in_a_safe_stop_with_the_reason() {
    // an M4 screw where an M3 one belongs: the rebuilt pipeline finds no mate for it, so
    // the run stops safely instead of reporting the goal reached
    let name = "wrs2020-belt-drive.yaml";
    let p = build(name);
    let opts = RunOptions {
        faults: vec![FaultSpec::parse("part-substituted@screw_m1:screw-m4").expect("spec")],
        ..RunOptions::default()
    };
    let report = run_opts(&p, name, &opts);
    assert!(
        !report.success(),
        "goal reached with an M4 screw in an M3 hole"
    );
    let why = format!("{:?}", report.stop_reason);
    assert!(why.contains("no-mate"), "{why}");
    assert!(why.contains("M4x0.7") && why.contains("M3x0.5"), "{why}");
}
