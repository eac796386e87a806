//! Issue #22 item 6: proofs a person can read. Every premise names its file and line,
//! Turtle facts included (checked against the file's text, not against numbers copied
//! from a run); the contingency class proof shows level, order and axis; `run --explain`
//! prints the tree format of `asmkb explain` and `--json` its structure.

use std::process::Command;

use serde_json::Value;

mod contingency_support;
use contingency_support::{home, root};

fn asmkb(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_asmkb"))
        .args(args)
        .arg("--home")
        .arg(home())
        .current_dir(root())
        .output()
        .expect("run asmkb");
    assert_eq!(
        out.status.code(),
        Some(0),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// The local name of a compact term (`asm:usesPrimitive` -> `usesPrimitive`).
fn local(t: &str) -> &str {
    t.trim().rsplit([':', '#', '/']).next().unwrap_or(t)
}

/// Checks a base fact `pred(s, o)` from `file` is written at `line` of the file: the
/// line names the predicate (`a` for rdf:type) or the object.
fn check_at(fact: &str, file: &str, line: usize) {
    let text = std::fs::read_to_string(home().join(file)).unwrap();
    let at = text.lines().nth(line - 1).unwrap_or_default();
    let (pred, args) = fact.split_once('(').unwrap();
    let args = args.trim_end_matches(')');
    let object = args.rsplit(", ").next().unwrap().trim_matches('"');
    let names_pred = if pred == "rdf:type" {
        at.contains(" a ")
    } else {
        at.contains(local(pred))
    };
    assert!(
        names_pred || at.contains(local(object)),
        "{fact} said to be at {file}:{line}, which reads {at:?}"
    );
}

/// Every base fact of a proof in JSON: from a Turtle file it has a line, and the line
/// is the fact's; the node has explain's keys. Returns how many Turtle facts were seen.
fn walk(p: &Value) -> usize {
    for k in ["fact", "rule", "origin", "premises", "absent", "checks"] {
        assert!(p.get(k).is_some(), "proof node without `{k}`: {p}");
    }
    let mut n = 0;
    if let Some(o) = p["origin"].as_object() {
        let file = o["file"].as_str().unwrap();
        if file.ends_with(".ttl") {
            let line = o["line"].as_u64().unwrap_or_else(|| panic!("no line: {p}"));
            check_at(p["fact"].as_str().unwrap(), file, line as usize);
            n += 1;
        }
    }
    n + p["premises"]
        .as_array()
        .unwrap()
        .iter()
        .map(walk)
        .sum::<usize>()
}

/// Every `(fact, FILE.ttl...)` of a text proof has `:LINE`, and it is the fact's line.
fn check_text(text: &str) -> usize {
    let mut n = 0;
    for l in text.lines() {
        let Some((fact, origin)) = l.split_once("    (fact, ") else {
            continue;
        };
        let origin = origin.trim_end_matches(')');
        if !origin.contains(".ttl") {
            continue;
        }
        let (file, line) = origin
            .rsplit_once(':')
            .unwrap_or_else(|| panic!("no line in {l:?}"));
        check_at(fact.trim(), file, line.parse().expect("a line number"));
        n += 1;
    }
    n
}

#[test]
fn explain_gives_turtle_facts_their_lines() {
    let fact = "asm:applicableSkill(m:a1, asm:screw)";
    let m = "examples/paper-example.yaml";
    let text = asmkb(&["explain", fact, "--mission", m]);
    assert!(check_text(&text) >= 3, "{text}");
    let json: Value =
        serde_json::from_str(&asmkb(&["explain", fact, "--mission", m, "--json"])).expect("json");
    assert!(walk(&json) >= 3, "{json:#}");
}

#[test]
fn run_explain_prints_explains_format_with_lines_and_the_whole_class() {
    let m = "examples/paper-example.yaml";
    let text = asmkb(&["run", m, "--inject", "not-detected@pC", "--explain"]);
    for bad in ["[{\"file\"", "{\"file\"", "attempts so far {}", "null"] {
        assert!(!text.contains(bad), "raw JSON `{bad}` in\n{text}");
    }
    for part in ["level:", "order:", "axis:"] {
        assert!(text.contains(part), "class part {part}\n{text}");
    }
    assert!(check_text(&text) >= 4, "{text}");
    // the same tree lines as `asmkb explain` prints for the same kind of fact (the
    // rule line format `fact    <- [rule] file:line`)
    assert!(
        text.lines()
            .any(|l| l.contains("<- [monitoring-rule] rules/contingency.dl:")),
        "{text}"
    );

    let json: Value =
        serde_json::from_str(&asmkb(&["run", m, "--inject", "not-detected@pC", "--json"]))
            .expect("json");
    let proof = &json["contingencies"][0]["proof"];
    let mut turtle = 0;
    for part in ["level", "order", "axis"] {
        turtle += walk(&proof["class"][part]);
    }
    turtle += walk(&proof["repair"]);
    assert!(turtle >= 4, "{proof:#}");
}
