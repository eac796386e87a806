//! `asmkb plan` through the binary: the paper's nominal order, its two mission-level
//! contingencies (undo, pi-hat), classification by the rules, and errors.

use serde_json::{Value, json};

mod common;
use common::{asmkb, home};

fn plan_json(args: &[&str]) -> Value {
    let mut a = vec!["plan", "examples/paper-example.yaml", "--json"];
    a.extend_from_slice(args);
    let o = asmkb(&a);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).expect("JSON")
}

/// The issue's shape: only these keys of each step.
fn core_steps(v: &Value) -> Value {
    Value::Array(
        v["steps"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| {
                json!({
                    "index": s["index"], "kind": s["kind"], "attachments": s["attachments"],
                    "parts": s["parts"], "subassembly": s["subassembly"],
                })
            })
            .collect(),
    )
}

#[test]
fn nominal_order_of_the_paper_example() {
    let v = plan_json(&[]);
    assert_eq!(v["mission"], "paper-example");
    assert_eq!(
        core_steps(&v),
        json!([
            {"index": 0, "kind": "place", "attachments": [], "parts": ["pC", "pD"], "subassembly": ["pC", "pD"]},
            {"index": 1, "kind": "attach", "attachments": ["a1", "a2"], "parts": ["pB", "pC", "pD"], "subassembly": ["pB", "pC", "pD"]},
            {"index": 2, "kind": "attach", "attachments": ["a0"], "parts": ["pA", "pC"], "subassembly": ["pA", "pB", "pC", "pD"]}
        ])
    );
    assert_eq!(v["levels"], json!([[0], [1], [2]]));
    assert_eq!(v["contingency"], Value::Null);
    let o = asmkb(&["plan", "examples/paper-example.yaml"]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(text.lines().next(), Some("[0] pC+pD -> [0] +pB -> [0] +pA"));
}

#[test]
fn screwing_b_into_d_first_is_undone_first_order_procedural() {
    let v = plan_json(&["--done", "a2"]);
    let steps = v["steps"].as_array().unwrap();
    let kinds: Vec<&str> = steps.iter().map(|s| s["kind"].as_str().unwrap()).collect();
    assert_eq!(kinds, ["attach", "undo", "place", "attach", "attach"]);
    assert_eq!(steps[0]["done"], true);
    assert_eq!(steps[1]["attachments"], json!(["a2"]));
    // After the undo, pi exactly.
    let rest: Vec<&Value> = steps[2..].iter().map(|s| &s["subassembly"]).collect();
    assert_eq!(
        rest,
        [
            &json!(["pC", "pD"]),
            &json!(["pB", "pC", "pD"]),
            &json!(["pA", "pB", "pC", "pD"])
        ]
    );
    let c = &v["contingency"];
    assert_eq!(c["level"], "mission");
    assert_eq!(c["order"], "first");
    assert_eq!(c["axis"], "procedural");
    assert!(c["reason"].as_str().unwrap().contains("a2"));
}

#[test]
fn gluing_a_onto_c_first_gives_pi_hat_higher_order_grounding() {
    let v = plan_json(&["--done", "a0", "--explain"]);
    assert_eq!(v["text"], "[0] pA+pC -> [0] +pD -> [0] +pB");
    let c = &v["contingency"];
    assert_eq!(c["level"], "mission");
    assert_eq!(c["order"], "higher");
    assert_eq!(c["axis"], "grounding");
    let regrounded: Vec<&str> = c["regrounded"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["attachment"].as_str().unwrap())
        .collect();
    assert_eq!(regrounded, ["a1", "a2"]);
    assert_eq!(c["regrounded"][0]["to"], "+z");
    // The classification's proof names the rule and the fact that a0 is not reversible.
    let proof = c["proof"].to_string();
    assert!(
        proof.contains("irreversible-block-is-higher-order"),
        "{proof}"
    );
    assert!(proof.contains("reversible(m:a0)"), "{proof}");
}

#[test]
fn consistent_progress_continues_pi_without_contingency() {
    let o = asmkb(&[
        "plan",
        "examples/paper-example.yaml",
        "--done",
        "a1,a2",
        "--json",
    ]);
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["contingency"], Value::Null, "{v}");
    assert_eq!(v["text"], "[0] pC+pD -> [0] +pB -> [0] +pA");
}

#[test]
fn state_file_and_unknown_attachments() {
    let dir = tempfile::tempdir().unwrap();
    let state = dir.path().join("state.json");
    std::fs::write(&state, r#"{"done": ["a0"]}"#).unwrap();
    let v = plan_json(&["--state", state.to_str().unwrap()]);
    assert_eq!(v["contingency"]["order"], "higher");

    let o = asmkb(&["plan", "examples/paper-example.yaml", "--done", "a9"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("error[unknown-attachment]"));

    std::fs::write(&state, "{\"done\": [\n  \"a0\",\n").unwrap();
    let o = asmkb(&[
        "plan",
        "examples/paper-example.yaml",
        "--state",
        state.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("error[state-json]") && err.contains("state.json:3:"),
        "{err}"
    );
}

#[test]
fn wrs_order_respects_every_must_precede_and_groups_the_idler() {
    let o = asmkb(&["plan", "examples/wrs2020-belt-drive.yaml", "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    let steps = v["steps"].as_array().unwrap();
    let mut step_of = std::collections::HashMap::new();
    for s in steps {
        for a in s["attachments"].as_array().unwrap() {
            step_of.insert(
                a.as_str().unwrap().to_string(),
                s["index"].as_u64().unwrap(),
            );
        }
    }
    // must-precede from the mission file itself: a blocked-by p precedes every other
    // attachment involving p.
    let text = std::fs::read_to_string(home().join("examples/wrs2020-belt-drive.yaml")).unwrap();
    let m = asmkb::mission::parse_mission("wrs.yaml", &text).unwrap();
    assert_eq!(step_of.len(), m.attachments.len());
    let mut checked = 0;
    for b in &m.blocked_by {
        for other in &m.attachments {
            if other.id.value != b.attachment.value
                && other.parts.iter().any(|p| p.value == b.part.value)
            {
                let (x, y) = (step_of[&b.attachment.value], step_of[&other.id.value]);
                // Inside one complex step (a stability group) the link orders the members.
                let grouped = m.stability_groups.iter().any(|g| {
                    g.members.iter().any(|a| a.value == b.attachment.value)
                        && g.members.iter().any(|a| a.value == other.id.value)
                });
                assert!(
                    x < y || (grouped && x == y),
                    "{} must precede {}",
                    b.attachment.value,
                    other.id.value
                );
                checked += 1;
            }
        }
    }
    assert!(checked > 30);
    let group = &m.stability_groups[0];
    let steps_of_group: std::collections::HashSet<u64> =
        group.members.iter().map(|a| step_of[&a.value]).collect();
    assert_eq!(
        steps_of_group.len(),
        1,
        "the idler group is one complex step"
    );
}

#[test]
fn dot_and_svg_pictures() {
    let o = asmkb(&["plan", "examples/paper-example.yaml", "--dot"]);
    let dot = String::from_utf8_lossy(&o.stdout);
    assert!(dot.starts_with("digraph"), "{dot}");
    assert!(dot.contains("blocked-by pA"), "{dot}");
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("plan.svg");
    let o = asmkb(&[
        "plan",
        "examples/paper-example.yaml",
        "--svg",
        svg.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.contains("<svg"), "{text}");
}

#[test]
fn a_cycle_is_an_error_naming_the_relations() {
    let dir = tempfile::tempdir().unwrap();
    let m = dir.path().join("cycle.yaml");
    std::fs::write(
        &m,
        "parts:\n  pA: plain-tile\n  pB: screw0\n  pC: tile-with-hole\nattachments:\n  a0: pA, pC\n  a1: pB, pC\nrelations:\n  blocked-by:\n    a0: pB\n    a1: pA\n",
    )
    .unwrap();
    let o = asmkb(&["plan", m.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("error[precedence-cycle]"), "{err}");
    assert!(err.contains("a0") && err.contains("a1"), "{err}");
    assert!(
        err.contains("cycle.yaml:10:") && err.contains("cycle.yaml:11:"),
        "{err}"
    );
}
