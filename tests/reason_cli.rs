//! The shipped rules through the binary: skills, explanations, a new part type with
//! no code, rule-file errors, and the evaluation limits.

use std::process::Output;

mod common;
use common::{asmkb, home};

fn out(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn err(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn json(o: &Output) -> serde_json::Value {
    assert!(o.status.success(), "{}", err(o));
    serde_json::from_str(&out(o)).expect("valid JSON")
}

/// The mission's attachments as (id, type, skills, arm) from `skills --json`.
fn skills_of(args: &[&str]) -> Vec<(String, String, Vec<String>, String)> {
    let mut a = vec!["skills", "--json"];
    a.extend_from_slice(args);
    let v = json(&asmkb(&a));
    v["attachments"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| {
            (
                x["id"].as_str().unwrap().to_string(),
                x["type"].as_str().unwrap_or("-").to_string(),
                x["skills"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|s| s["skill"].as_str().unwrap().to_string())
                    .collect(),
                x["arm"].as_str().unwrap_or("-").to_string(),
            )
        })
        .collect()
}

/// Every rule name cited anywhere in a JSON proof.
fn rules_in(proof: &serde_json::Value, out: &mut Vec<String>) {
    if let Some(name) = proof["rule"]["name"].as_str() {
        out.push(name.to_string());
    }
    for p in proof["premises"].as_array().into_iter().flatten() {
        rules_in(p, out);
    }
}

/// Every base-fact origin file cited in a JSON proof.
fn origins_in(proof: &serde_json::Value, out: &mut Vec<String>) {
    if let Some(f) = proof["origin"]["file"].as_str() {
        out.push(f.to_string());
    }
    for p in proof["premises"].as_array().into_iter().flatten() {
        origins_in(p, out);
    }
}

#[test]
fn paper_example_a1_a2_are_screwing_and_a0_gluing() {
    let s = skills_of(&["examples/paper-example.yaml"]);
    let find = |id: &str| s.iter().find(|x| x.0 == id).unwrap().clone();
    assert_eq!(find("a0").1, "asm:gluing");
    for id in ["a1", "a2"] {
        let (_, ty, skills, _) = find(id);
        assert_eq!(ty, "asm:screwing");
        assert_eq!(skills, ["asm:screw"]);
    }
}

#[test]
fn explain_names_rules_and_cites_the_mission_lines() {
    // a1's type is inferred (the mission does not declare it), and only by the thread
    // mate of its parts' features, so its proof must go through those rules
    let o = asmkb(&[
        "explain",
        "asm:attachmentType(m:a1, asm:screwing)",
        "--mission",
        "examples/paper-example.yaml",
        "--json",
    ]);
    let proof = json(&o);
    assert_eq!(proof["fact"], "asm:attachmentType(m:a1, asm:screwing)");
    let mut rules = Vec::new();
    rules_in(&proof, &mut rules);
    for r in [
        "inferred-type",
        "infer-type-from-mates",
        "type-implied-by-mate",
        "thread-matches",
    ] {
        assert!(rules.contains(&r.to_string()), "{r} not in {rules:?}");
    }
    let mut origins = Vec::new();
    origins_in(&proof, &mut origins);
    assert!(
        origins.iter().any(|f| f == "examples/paper-example.yaml"),
        "{origins:?}"
    );
    assert!(origins.iter().any(|f| f == "kb/catalog.ttl"), "{origins:?}");

    // The text form is an indented tree with the rule names.
    let o = asmkb(&[
        "explain",
        "asm:applicableSkill(m:a1, asm:screw)",
        "--mission",
        "examples/paper-example.yaml",
    ]);
    let text = out(&o);
    assert!(
        text.lines()
            .next()
            .unwrap()
            .starts_with("asm:applicableSkill(m:a1, asm:screw)")
    );
    assert!(text.contains("\n  "), "{text}");
    assert!(text.contains("paper-example.yaml:13"), "{text}");
}

#[test]
fn explaining_a_fact_that_does_not_hold_is_an_error() {
    let o = asmkb(&[
        "explain",
        "asm:applicableSkill(m:a1, asm:mount)",
        "--mission",
        "examples/paper-example.yaml",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(err(&o).contains("error[not-derived]"), "{}", err(&o));
    let o = asmkb(&[
        "explain",
        "asm:applicableSkill(m:a1",
        "--mission",
        "examples/paper-example.yaml",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(err(&o).contains("<fact>:1:"), "{}", err(&o));
}

#[test]
fn replacing_screw0_by_a_dowel_gives_insertion() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(home().join("examples/paper-example.yaml"))
        .unwrap()
        .replace("pB: screw0", "pB: dowel");
    let path = dir.path().join("dowel.yaml");
    std::fs::write(&path, text).unwrap();
    let s = skills_of(&[path.to_str().unwrap()]);
    for id in ["a1", "a2"] {
        let (_, ty, skills, _) = s.iter().find(|x| x.0 == id).unwrap().clone();
        assert_eq!(ty, "asm:cylindricalInsertion");
        assert_eq!(skills, ["asm:insert"]);
    }
}

#[test]
fn a_new_part_type_without_code_gets_cylindrical_insertion_with_a_proof() {
    let kb = "tests/fixtures/kb/taper-pin.ttl";
    let mission = "tests/fixtures/kb/taper-pin-mission.yaml";
    let s = skills_of(&["--kb", kb, mission]);
    assert_eq!(s.len(), 1);
    assert_eq!(s[0].1, "asm:cylindricalInsertion");
    assert_eq!(s[0].2, ["asm:insert"]);
    let o = asmkb(&[
        "explain",
        "--kb",
        kb,
        "--mission",
        mission,
        "--json",
        "asm:fitsInto(m:pin, m:plate)",
    ]);
    let proof = json(&o);
    let mut rules = Vec::new();
    rules_in(&proof, &mut rules);
    assert!(rules.contains(&"peg-fits-hole".to_string()), "{rules:?}");
    let mut origins = Vec::new();
    origins_in(&proof, &mut origins);
    assert!(origins.iter().any(|f| f == kb), "{origins:?}");
}

#[test]
fn a_6mm_pin_does_not_fit_a_5_9mm_hole() {
    let dir = tempfile::tempdir().unwrap();
    let ttl = std::fs::read_to_string(home().join("tests/fixtures/kb/taper-pin.ttl"))
        .unwrap()
        .replace(
            "asm:diameter 6.0 ;\n    asm:depth 5.0",
            "asm:diameter 5.9 ;\n    asm:depth 5.0",
        );
    assert!(ttl.contains("5.9"));
    let kb = dir.path().join("small-hole.ttl");
    std::fs::write(&kb, ttl).unwrap();
    let s = skills_of(&[
        "--kb",
        kb.to_str().unwrap(),
        "tests/fixtures/kb/taper-pin-mission.yaml",
    ]);
    assert_ne!(s[0].1, "asm:cylindricalInsertion");
    let o = asmkb(&[
        "infer",
        "--kb",
        kb.to_str().unwrap(),
        "--mission",
        "tests/fixtures/kb/taper-pin-mission.yaml",
        "--count",
        "asm:fitsInto",
    ]);
    assert_eq!(out(&o).trim(), "0", "{}", err(&o));
}

#[test]
fn part_type_skills_from_category_and_geometry() {
    let v = json(&asmkb(&["skills", "--part-type", "screw0", "--json"]));
    let skills: Vec<&str> = v["skills"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["skill"].as_str().unwrap())
        .collect();
    assert!(skills.contains(&"asm:screw"), "{skills:?}");
    assert!(!skills.contains(&"asm:mount"), "{skills:?}");
    let v = json(&asmkb(&["skills", "--part-type", "round-belt", "--json"]));
    let skills: Vec<&str> = v["skills"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["skill"].as_str().unwrap())
        .collect();
    assert!(skills.contains(&"asm:mount"), "{skills:?}");
    let o = asmkb(&["skills", "--part-type", "dowl"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(err(&o).contains("did you mean `dowel`?"), "{}", err(&o));
}

#[test]
fn wrs_belt_uses_mount_front_approaches_use_the_right_arm() {
    let s = skills_of(&["examples/wrs2020-belt-drive.yaml"]);
    assert_eq!(s.len(), 31);
    let belt = s.iter().find(|x| x.0 == "belt_on_pulleys").unwrap();
    assert_eq!(belt.2, ["asm:mount"]);
    // Arms follow the declared approach: read the approaches from the mission file.
    let text = std::fs::read_to_string(home().join("examples/wrs2020-belt-drive.yaml")).unwrap();
    let m = asmkb::mission::parse_mission("wrs.yaml", &text).unwrap();
    for a in &m.attachments {
        let front = a
            .approach
            .as_ref()
            .is_some_and(|d| d.value == asmkb::mission::Direction::PosY);
        let arm = &s.iter().find(|x| x.0 == a.id.value).unwrap().3;
        assert_eq!(
            arm,
            if front { "asm:rightArm" } else { "asm:leftArm" },
            "{}",
            a.id.value
        );
    }
    // Every screwing attachment's moving part is a screw or a nut and uses `screw`.
    for (id, ty, skills, _) in &s {
        if ty == "asm:screwing" {
            assert!(
                skills.contains(&"asm:screw".to_string()),
                "{id}: {skills:?}"
            );
        }
    }
}

#[test]
fn must_precede_follows_blocked_by() {
    let o = asmkb(&[
        "infer",
        "--mission",
        "examples/paper-example.yaml",
        "--print",
        "asm:mustPrecede",
    ]);
    let mut lines: Vec<String> = out(&o).lines().map(str::to_string).collect();
    lines.sort();
    assert_eq!(
        lines,
        ["asm:mustPrecede(m:a1, m:a0)", "asm:mustPrecede(m:a2, m:a0)"]
    );
}

#[test]
fn inferred_triples_are_visible_to_sparql() {
    // `query` runs the rules too: the inferred graph answers SPARQL.
    let o = asmkb(&[
        "query",
        "--mission",
        "examples/paper-example.yaml",
        "SELECT ?t WHERE { m:a0 asm:attachmentType ?t }",
        "--format",
        "csv",
    ]);
    assert!(o.status.success(), "{}", err(&o));
    assert_eq!(
        out(&o).lines().nth(1),
        Some("https://w3id.org/asmkb/ontology#gluing")
    );
}

#[test]
fn transitive_closure_without_the_kb() {
    let dir = tempfile::tempdir().unwrap();
    let mut prog = String::from(
        "path(?x, ?y) :- edge(?x, ?y) .\npath(?x, ?z) :- path(?x, ?y), edge(?y, ?z) .\n",
    );
    for i in 0..50 {
        prog.push_str(&format!("edge({i}, {}) .\n", i + 1));
    }
    let f = dir.path().join("chain.dl");
    std::fs::write(&f, prog).unwrap();
    let o = asmkb(&[
        "infer",
        "--no-kb",
        "--rules",
        f.to_str().unwrap(),
        "--count",
        "path",
    ]);
    assert_eq!(out(&o).trim(), (50 * 51 / 2).to_string(), "{}", err(&o));
}

#[test]
fn runaway_rules_stop_at_the_fact_limit_with_exit_3() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("runaway.dl");
    std::fs::write(&f, "n(0) .\nn(?y) :- n(?x), ?y = ?x + 1 .\n").unwrap();
    let o = asmkb(&[
        "infer",
        "--no-kb",
        "--rules",
        f.to_str().unwrap(),
        "--count",
        "n",
        "--max-facts",
        "10000",
    ]);
    assert_eq!(o.status.code(), Some(3), "{}", err(&o));
    assert!(err(&o).contains("--max-facts"), "{}", err(&o));
}

#[test]
fn rule_errors_are_located_and_reported_with_kb_errors() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("bad.dl");
    std::fs::write(&f, "p(?x) :- q(?y) .\nr(?x) :- nope:s(?x, ?x) .\n").unwrap();
    let name = f.to_str().unwrap();
    let o = asmkb(&[
        "check",
        "--rules",
        name,
        "tests/fixtures/check/undeclared-part.yaml",
    ]);
    assert_eq!(o.status.code(), Some(1));
    let e = err(&o);
    assert!(e.contains(&format!("{name}:1:")), "{e}");
    assert!(e.contains("error[unsafe-variable]"), "{e}");
    assert!(e.contains(&format!("{name}:2:")), "{e}");
    assert!(e.contains("error[unknown-prefix]"), "{e}");
    assert!(e.contains("error[unknown-part]"), "{e}");
}
