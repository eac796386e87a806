//! Classification and repair choice by rules (rules/contingency.dl) for every fault of
//! the catalog, against the expected classes the ontology states (asm:expectedLevel,
//! asm:expectedOrder, asm:expectedAxis) and the repairs of the table; and the
//! escalation ladder when repairs are exhausted.

use std::collections::BTreeMap;
use std::path::PathBuf;

use asmkb::contingency::{Decide, Observation, Symptom};
use asmkb::kb::contingency::Reasoner;
use asmkb::rules::{Pred, Term};
use asmkb::workspace::{KbSettings, MissionSource, Workspace};

fn home() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn kb_args() -> KbSettings {
    KbSettings::shipped(home())
}

fn observation(fault: &str, symptom: Symptom) -> Observation {
    Observation {
        fault: fault.to_string(),
        node: "Main/test".into(),
        node_id: "Test".into(),
        symptom,
        skill: None,
        primitive: None,
        step: None,
        attachments: Vec::new(),
        part: None,
        observed_type: None,
        facts: Vec::new(),
        attempts: BTreeMap::new(),
    }
}

const ASM: &str = "https://w3id.org/asmkb/ontology#";

fn local(t: &Term) -> String {
    match t {
        Term::Iri(i) => i.rsplit('#').next().unwrap().to_string(),
        Term::Str(s) => s.to_string(),
        other => format!("{other:?}"),
    }
}

#[test]
fn every_catalog_fault_gets_its_expected_class_and_repair() {
    let r = Workspace::new(kb_args(), Default::default())
        .reason(Some(MissionSource::File(
            &home().join("examples/paper-example.yaml"),
        )))
        .ok()
        .unwrap();
    let mut reasoner = Reasoner::new(&r.kb, &r.model).unwrap();
    let facts = |p: &str| r.model.facts(&Pred::iri(&format!("{ASM}{p}")));
    let of = |p: &str, kind: &Term| -> Option<String> {
        facts(p)
            .into_iter()
            .find(|row| row[0] == *kind)
            .map(|row| local(&row[1]))
    };
    // The repair each fault should get first (the table), by strategy name.
    let expected_repair: BTreeMap<&str, &str> = [
        ("wrong-configuration", "replacePartSubgoal"),
        ("station-moved", "redetectStation"),
        ("part-not-in-hand", "retryPickUpSegment"),
        ("alignment-failed", "realignFromRegroundedPose"),
        ("not-detected", "moveCameraAndRetry"),
        ("grasp-failed", "retryGrasp"),
        ("driver-dropout", "resetDriverAndRetry"),
        ("sensor-noise", "detectNTimesLeastError"),
        ("part-dropped", "pickUpFromNewPose"),
        ("jammed", "stopSafelyReportCompliance"),
        ("part-substituted", "replanTaskWithNewType"),
    ]
    .into_iter()
    .collect();
    let mut seen = 0;
    for row in facts("faultName") {
        let kind = &row[0];
        let name = local(&row[1]);
        if name == "out-of-order" {
            continue; // classified per case by rules/mission-contingency.dl (tests/plan_cli.rs)
        }
        let symptom = match of("symptom", kind).as_deref() {
            Some("actionFailure") => Symptom::ActionFailure,
            Some("conditionFailure") => Symptom::ConditionFailure,
            Some("stateDeviation") => Symptom::StateDeviation,
            Some("platformFault") => Symptom::PlatformFault,
            other => panic!("{name}: symptom {other:?}"),
        };
        let d = reasoner.decide(&observation(&name, symptom)).unwrap();
        let level = of("expectedLevel", kind).unwrap();
        let level = level.trim_end_matches("Level");
        assert_eq!(d.level, level, "{name}");
        if level != "unclassified" {
            let order = of("expectedOrder", kind).unwrap();
            assert_eq!(
                d.order.as_deref(),
                Some(order.trim_end_matches("Order")),
                "{name}"
            );
            assert_eq!(d.axis, of("expectedAxis", kind), "{name}");
            assert!(
                d.class_proof.to_string().contains("monitoring-rule")
                    || d.class_proof["rule"]["name"].is_string(),
                "{name}"
            );
        }
        assert_eq!(
            d.repair.as_deref(),
            expected_repair.get(name.as_str()).copied(),
            "{name}"
        );
        assert!(
            d.repair_proof["rule"]["name"] == "chosen-repair",
            "{name}: {}",
            d.repair_proof
        );
        seen += 1;
    }
    assert_eq!(seen, 11);
}

#[test]
fn jammed_reports_the_missing_knowledge() {
    let r = Workspace::new(kb_args(), Default::default())
        .reason(Some(MissionSource::File(
            &home().join("examples/paper-example.yaml"),
        )))
        .ok()
        .unwrap();
    let mut reasoner = Reasoner::new(&r.kb, &r.model).unwrap();
    let d = reasoner
        .decide(&observation("jammed", Symptom::ActionFailure))
        .unwrap();
    assert_eq!(
        (d.level.as_str(), d.order.as_deref(), d.axis.as_deref()),
        ("skill", Some("higher"), Some("procedural"))
    );
    assert_eq!(d.rung, Some(4));
    assert_eq!(d.missing_knowledge.as_deref(), Some("compliance"));
}

#[test]
fn exhausted_repairs_escalate_rung_by_rung() {
    let r = Workspace::new(kb_args(), Default::default())
        .reason(Some(MissionSource::File(
            &home().join("examples/paper-example.yaml"),
        )))
        .ok()
        .unwrap();
    let mut reasoner = Reasoner::new(&r.kb, &r.model).unwrap();
    let mut obs = observation("grasp-failed", Symptom::ActionFailure);
    let mut ladder = Vec::new();
    for _ in 0..6 {
        let d = reasoner.decide(&obs).unwrap();
        let Some(repair) = d.repair.clone() else {
            break;
        };
        ladder.push((repair.clone(), d.rung.unwrap()));
        // Use up this repair's attempts.
        obs.attempts.insert(repair, d.max_attempts.unwrap());
        if d.rung == Some(4) {
            // The last rung's alternatives say why the others were rejected.
            assert!(
                d.rejected
                    .iter()
                    .any(|(r, why)| r == "retryGrasp" && why.contains("exhausted")),
                "{:?}",
                d.rejected
            );
            break;
        }
    }
    let rungs: Vec<u32> = ladder.iter().map(|(_, g)| *g).collect();
    assert_eq!(ladder[0].0, "retryGrasp");
    assert_eq!(rungs, [1, 2, 3, 4], "{ladder:?}");
}

#[test]
fn unknown_faults_are_errors_with_a_suggestion() {
    let r = Workspace::new(kb_args(), Default::default())
        .reason(Some(MissionSource::File(
            &home().join("examples/paper-example.yaml"),
        )))
        .ok()
        .unwrap();
    let mut reasoner = Reasoner::new(&r.kb, &r.model).unwrap();
    let e = reasoner
        .decide(&observation("not-detectd", Symptom::ActionFailure))
        .unwrap_err();
    assert!(e.contains("did you mean `not-detected`?"), "{e}");
}

#[test]
fn out_of_order_is_classified_by_the_reversibility_of_the_early_attachment() {
    let r = Workspace::new(kb_args(), Default::default())
        .reason(Some(MissionSource::File(
            &home().join("examples/paper-example.yaml"),
        )))
        .ok()
        .unwrap();
    let mut reasoner = Reasoner::new(&r.kb, &r.model).unwrap();
    let mut early = |a: &str| {
        let mut o = observation("out-of-order", Symptom::StateDeviation);
        o.attachments = vec![a.to_string()];
        reasoner.decide(&o).unwrap()
    };
    let screwed = early("a2");
    assert_eq!(
        (
            screwed.level.as_str(),
            screwed.order.as_deref(),
            screwed.axis.as_deref()
        ),
        ("mission", Some("first"), Some("procedural"))
    );
    assert_eq!(screwed.repair.as_deref(), Some("undoAndResume"));
    let glued = early("a0");
    assert_eq!(
        (
            glued.level.as_str(),
            glued.order.as_deref(),
            glued.axis.as_deref()
        ),
        ("mission", Some("higher"), Some("grounding"))
    );
    assert_eq!(glued.repair.as_deref(), Some("planPiHat"));
    assert!(
        glued
            .class_proof
            .to_string()
            .contains("early-irreversible-is-higher-order")
    );
}
