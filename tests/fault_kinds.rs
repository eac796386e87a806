//! Faults are knowledge: a kind declared in a test's own Turtle file (`--kb`), with its
//! effect and persistence, is injected and classified without code, and one kind is
//! classified differently where it strikes (an action node: skill level; a condition
//! node: task level), since the level follows the observed symptom.

use std::process::Command;

mod contingency_support;
use contingency_support::{home, root};

fn asmkb(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_asmkb"))
        .args(args)
        .arg("--home")
        .arg(home())
        .current_dir(root())
        .output()
        .expect("run asmkb")
}

fn run_json(inject: &str) -> serde_json::Value {
    let out = asmkb(&[
        "run",
        "examples/paper-example.yaml",
        "--kb",
        "tests/fixtures/faults/gripper-slip.ttl",
        "--inject",
        inject,
        "--json",
    ]);
    assert!(
        out.status.code().is_some_and(|c| c <= 1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("json")
}

#[test]
fn a_kind_declared_in_turtle_is_injected_classified_and_repaired() {
    let v = run_json("gripper-slip@Transport");
    let c = &v["contingencies"][0];
    assert_eq!(c["name"], "gripper-slip", "{v:#}");
    assert_eq!(c["node_id"], "Transport");
    assert_eq!(c["symptom"], "actionFailure");
    assert_eq!(c["level"], "skill");
    assert_eq!(c["order"], "first", "persistence once: pi can be regained");
    assert_eq!(c["axis"], "grounding");
    assert_eq!(c["repair"], "replanAfterSlip");
    assert_eq!(v["status"], "SUCCESS", "{v:#}");
    assert_eq!(v["world_violations"].as_array().map(Vec::len), Some(0));
}

#[test]
fn one_kind_is_classified_by_where_it_strikes() {
    let at_condition = run_json("gripper-slip@IsAtStation");
    let c = &at_condition["contingencies"][0];
    assert_eq!(c["name"], "gripper-slip", "{at_condition:#}");
    assert_eq!(c["node_id"], "IsAtStation");
    assert_eq!(c["symptom"], "conditionFailure");
    assert_eq!(c["level"], "task");
    let at_action = run_json("gripper-slip@Transport");
    assert_eq!(at_action["contingencies"][0]["level"], "skill");
}

#[test]
fn an_unknown_kind_or_target_is_an_input_error_with_a_suggestion() {
    // without the file the kind does not exist
    let out = asmkb(&[
        "run",
        "examples/paper-example.yaml",
        "--inject",
        "gripper-slip",
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad-fault") && err.contains("unknown fault `gripper-slip`"),
        "{err}"
    );
    // a target that names nothing of the mission (#21 item 8)
    let out = asmkb(&[
        "run",
        "examples/paper-example.yaml",
        "--inject",
        "grasp-failed@pBB",
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad-fault") && err.contains("target `pBB`"),
        "{err}"
    );
    assert!(err.contains("did you mean"), "{err}");
    // a skill of the mission is a target
    let out = asmkb(&[
        "run",
        "examples/paper-example.yaml",
        "--inject",
        "grasp-failed@pickUp",
    ]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_malformed_kind_is_a_diagnostic_naming_its_file() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("bad.ttl");
    std::fs::write(
        &f,
        "@prefix asm: <https://w3id.org/asmkb/ontology#> .\n@prefix kb: <https://w3id.org/asmkb/kb#> .\n\
         kb:bad a asm:ContingencyKind ; asm:faultName \"bad\" ;\n  asm:symptom asm:actionFailure ; asm:strikesLeaf \"Grasp\" ;\n  asm:causeAdds \"in-hand(?part\" .\n",
    )
    .unwrap();
    let out = asmkb(&[
        "run",
        "examples/paper-example.yaml",
        "--kb",
        f.to_str().unwrap(),
        "--inject",
        "bad",
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad-fault-kind") && err.contains("bad.ttl"),
        "{err}"
    );
}

#[test]
fn run_explain_prints_the_class_and_repair_proofs_as_explain_does() {
    let out = asmkb(&[
        "run",
        "examples/paper-example.yaml",
        "--inject",
        "grasp-failed@pB",
        "--explain",
    ]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for want in [
        "level:",
        "order:",
        "axis:",
        "<- [monitoring-rule] rules/contingency.dl:",
        "<- [transient-cause-is-first-order] rules/contingency.dl:",
        "(fact, ontology/contingency.ttl:",
        "(fact, kb/repairs.ttl:",
        "(absent)",
        "attempts so far: none",
    ] {
        assert!(text.contains(want), "{want}:\n{text}");
    }
    for raw in ["{\"file\"", "[null]", "{}"] {
        assert!(!text.contains(raw), "raw JSON `{raw}` in:\n{text}");
    }
}
