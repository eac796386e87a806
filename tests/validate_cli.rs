//! The vocabulary checked where it is written (`ontology/shacl/shapes.ttl` at load
//! time), the rule-body predicate check, the unknown part type's reason, and
//! `asmkb explain --why-not`: one fixture per bad input, each with its code, message,
//! location and exit code through the binary.

use std::process::Output;

mod common;
use common::asmkb;

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn fixture(name: &str) -> String {
    format!("tests/fixtures/validate/{name}")
}

/// `asmkb check --kb FIXTURE`.
fn check(name: &str) -> Output {
    asmkb(&["check", "--kb", &fixture(name)])
}

/// Asserts that `out` has a line starting `file:loc: severity[code]: ` containing every
/// one of `words`.
fn assert_diag(out: &str, name: &str, loc: &str, severity: &str, code: &str, words: &[&str]) {
    let head = format!("{}:{loc}: {severity}[{code}]: ", fixture(name));
    let line = out
        .lines()
        .find(|l| l.starts_with(&head))
        .unwrap_or_else(|| panic!("no `{head}` in:\n{out}"));
    for w in words {
        assert!(line.contains(w), "`{w}` not in `{line}`");
    }
}

fn assert_error(name: &str, loc: &str, code: &str, words: &[&str]) {
    let o = check(name);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{name}: {err}");
    assert_diag(&err, name, loc, "error", code, words);
}

#[test]
fn shipped_kb_conforms_to_the_shapes() {
    let o = asmkb(&["check"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!stderr(&o).contains("warning"), "{}", stderr(&o));
}

#[test]
fn a_diameter_written_as_a_string_is_an_error_at_its_value() {
    assert_error(
        "dim-string.ttl",
        "13:18",
        "bad-dimension",
        &["asm:diameter \"8.0\"", "kb:test-peg-body", "millimetres"],
    );
    let o = check("dim-string.ttl");
    assert!(
        stderr(&o).contains("hint: write a decimal number"),
        "{}",
        stderr(&o)
    );
    // the error is not doubled by the unit warning on the same value
    assert!(!stderr(&o).contains("dimension-unit"), "{}", stderr(&o));
}

#[test]
fn negative_zero_nan_infinite_huge_and_malformed_dimensions_are_errors() {
    assert_error(
        "dim-negative.ttl",
        "13:18",
        "bad-dimension",
        &["asm:diameter -8.0"],
    );
    assert_error(
        "dim-zero.ttl",
        "13:18",
        "bad-dimension",
        &["asm:diameter 0 "],
    );
    assert_error(
        "dim-nan.ttl",
        "13:18",
        "bad-dimension",
        &["\"NaN\"^^xsd:double"],
    );
    assert_error(
        "dim-inf.ttl",
        "13:16",
        "bad-dimension",
        &["asm:length \"INF\"^^xsd:double"],
    );
    assert_error(
        "dim-huge.ttl",
        "13:18",
        "bad-dimension",
        &["asm:diameter 1e308"],
    );
    assert_error(
        "dim-abc.ttl",
        "13:18",
        "bad-dimension",
        &["\"abc\"^^xsd:double"],
    );
    assert_error("dim-six.ttl", "13:18", "bad-dimension", &["\"six\""]);
}

#[test]
fn a_dimension_in_metres_is_a_warning_naming_the_unit() {
    let o = check("dim-metres.ttl");
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert_diag(
        &err,
        "dim-metres.ttl",
        "13:18",
        "warning",
        "dimension-unit",
        &["asm:diameter 0.008", "millimetres"],
    );
    assert!(stdout(&o).starts_with("ok: "), "{}", stdout(&o));
}

#[test]
fn deviations_are_signed_but_finite() {
    let o = check("deviation.ttl");
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert_diag(
        &err,
        "deviation.ttl",
        "13:49",
        "error",
        "bad-deviation",
        &["asm:lowerDeviation"],
    );
    assert!(!err.contains("upperDeviation"), "{err}");
    assert!(!err.contains("dimension-unit"), "{err}");
}

#[test]
fn a_feature_with_a_radius_is_told_to_use_a_diameter() {
    assert_error(
        "radius.ttl",
        "13:5",
        "feature-radius",
        &["kb:test-peg-body", "asm:radius", "asm:diameter"],
    );
    assert!(stderr(&check("radius.ttl")).contains("did you mean `asm:diameter`?"));
}

#[test]
fn a_feature_needs_a_class_and_has_feature_a_feature() {
    assert_error(
        "feature-no-class.ttl",
        "10:20",
        "feature-without-class",
        &["kb:test-peg-body", "no feature class"],
    );
    let o = check("has-feature-class.ttl");
    assert_eq!(o.status.code(), Some(1));
    assert_diag(
        &stderr(&o),
        "has-feature-class.ttl",
        "10:20",
        "error",
        "has-feature-class",
        &["the class asm:Thread"],
    );
    assert!(
        !stderr(&o).contains("feature-without-class"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn a_part_type_with_features_needs_a_category() {
    assert_error(
        "no-category.ttl",
        "10:5",
        "part-type-without-category",
        &["kb:test-widget", "asm:Part"],
    );
}

#[test]
fn check_json_reports_the_shape_errors() {
    let o = asmkb(&["check", "--json", "--kb", &fixture("dim-negative.ttl")]);
    assert_eq!(o.status.code(), Some(1));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let d = &v["diagnostics"][0];
    assert_eq!(d["code"], "bad-dimension");
    assert_eq!(d["line"], 13);
    assert_eq!(d["column"], 18);
}

#[test]
fn no_value_that_cannot_be_a_dimension_reaches_the_rules() {
    // the load fails, so no command reasons over the bad value
    for cmd in [
        vec!["infer", "--count", "asm:diameter"],
        vec!["skills", "--part-type", "test-peg"],
    ] {
        let mut args = cmd.clone();
        args.extend(["--kb", "tests/fixtures/validate/dim-nan.ttl"]);
        let o = asmkb(&args);
        assert_eq!(o.status.code(), Some(1), "{cmd:?}: {}", stdout(&o));
        assert!(stderr(&o).contains("bad-dimension"), "{}", stderr(&o));
    }
}

#[test]
fn an_unknown_part_type_says_why_when_the_kb_names_it() {
    let o = asmkb(&[
        "check",
        "--kb",
        &fixture("unusable-types.ttl"),
        &fixture("unusable-types.yaml"),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert_diag(
        &err,
        "unusable-types.yaml",
        "2:7",
        "error",
        "unknown-part-type",
        &[
            "`test-blob`",
            "kb:test-blob",
            "no category",
            "not below asm:Part",
        ],
    );
    assert_diag(
        &err,
        "unusable-types.yaml",
        "3:7",
        "error",
        "unknown-part-type",
        &["`test-thing`", "individual (a asm:Pin)", "not as a class"],
    );
    assert!(err.contains("rdfs:subClassOf asm:Pin"), "{err}");
    // a name the KB does not know keeps the old message and its suggestion
    let o = asmkb(&["check", "tests/fixtures/check/unknown-part-type.yaml"]);
    assert!(
        stderr(&o).contains("did you mean `screw0`?"),
        "{}",
        stderr(&o)
    );
    // and so does skills --part-type
    let o = asmkb(&[
        "skills",
        "--kb",
        &fixture("unusable-types.ttl"),
        "--part-type",
        "test-thing",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("declared as an individual"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn a_misspelled_rule_body_predicate_is_a_warning_with_a_suggestion() {
    let o = asmkb(&["check", "--rules", &fixture("misspelled.dl")]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert_diag(
        &err,
        "misspelled.dl",
        "3:24",
        "warning",
        "undefined-predicate",
        &["`asm:movingPrt`", "no rule defines it"],
    );
    assert!(err.contains("did you mean `asm:movingPart`?"), "{err}");
    // the shipped rules have none
    assert!(!stderr(&asmkb(&["check"])).contains("undefined-predicate"));
}

// ---------------------------------------------------------------------------------------
// explain --why-not, on the fixture's own rules (independent of the shipped ones)

fn why_not(fact: &str, json: bool) -> Output {
    let rules = fixture("whynot.dl");
    let mut args = vec!["explain", "--no-kb", "--rules", &rules, "--why-not", fact];
    if json {
        args.push("--json");
    }
    asmkb(&args)
}

#[test]
fn why_not_shows_the_failing_check_of_a_peg_too_big_for_its_hole() {
    let o = why_not("insertable(kb:p1, kb:h1)", false);
    let out = stdout(&o);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines[0], "insertable(kb:p1, kb:h1) does not hold", "{out}");
    assert!(
        lines[1].starts_with("  [insertable] tests/fixtures/validate/whynot.dl:8: premise 1 fails (no fact matches): fits(kb:p1, kb:h1)"),
        "{out}"
    );
    assert!(
        out.contains("    fits(kb:p1, kb:h1) does not hold"),
        "{out}"
    );
    assert!(
        out.contains("[fits] tests/fixtures/validate/whynot.dl:6: premise 4 fails (the check is false): -2.0 >= 0.0"),
        "{out}"
    );
    assert!(
        out.contains("with ?p = kb:p1, ?d = 8.0, ?h = kb:h1, ?b = 6.0, ?gap = -2.0"),
        "{out}"
    );
    assert!(out.contains("held: peg(kb:p1, 8.0)"), "{out}");
}

#[test]
fn why_not_names_the_negated_fact_that_holds() {
    let o = why_not("insertable(kb:p1, kb:h2)", false);
    let out = stdout(&o);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        out.contains("premise 2 fails (the negated fact holds): ~blocked(kb:h2)"),
        "{out}"
    );
    assert!(
        out.contains("blocked(kb:h2)    (fact, tests/fixtures/validate/whynot.dl:4)"),
        "{out}"
    );
    let o = why_not("insertable(kb:p1, kb:h2)", true);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let a = &v["attempts"][0];
    assert_eq!(v["holds"], false);
    assert_eq!(a["rule"]["name"], "insertable");
    assert_eq!(a["rule"]["line"], 8);
    assert_eq!(a["failed"]["index"], 2);
    assert_eq!(a["failed"]["reason"], "negated-fact-holds");
    assert_eq!(a["failed"]["holds"]["fact"], "blocked(kb:h2)");
    assert_eq!(a["bindings"]["?h"], "kb:h2");
}

#[test]
fn why_not_json_recurses_into_derived_premises_to_the_depth_limit() {
    let o = why_not("insertable(kb:p1, kb:h1)", true);
    assert_eq!(o.status.code(), Some(0));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let inner = &v["attempts"][0]["failed"]["why_not"];
    assert_eq!(inner["fact"], "fits(kb:p1, kb:h1)");
    assert_eq!(inner["attempts"][0]["failed"]["reason"], "check-false");
    assert_eq!(inner["attempts"][0]["bindings"]["?gap"], "-2.0");
    let rules = fixture("whynot.dl");
    let o = asmkb(&[
        "explain",
        "--no-kb",
        "--rules",
        &rules,
        "--why-not",
        "--depth",
        "1",
        "insertable(kb:p1, kb:h1)",
    ]);
    assert!(
        stdout(&o).contains("depth limit 1 reached"),
        "{}",
        stdout(&o)
    );
}

#[test]
fn skills_explain_says_why_an_attachment_got_no_type() {
    let kb = fixture("featureless.ttl");
    let mission = fixture("featureless.yaml");
    let o = asmkb(&["skills", "--kb", &kb, &mission, "--explain"]);
    let out = stdout(&o);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(out.starts_with("a1: type -;"), "{out}");
    assert!(
        out.contains("asm:attachmentType(m:a1, asm:gluing) does not hold"),
        "{out}"
    );
    assert!(out.contains(": premise "), "{out}");
    // without --explain the output is as before
    let o = asmkb(&["skills", "--kb", &kb, &mission]);
    assert_eq!(stdout(&o).lines().count(), 1, "{}", stdout(&o));
    let o = asmkb(&["skills", "--kb", &kb, &mission, "--explain", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let why = v["attachments"][0]["why_no_type"].as_array().unwrap();
    assert!(!why.is_empty());
    assert_eq!(why[0]["holds"], false);
    assert!(
        why[0]["attempts"][0]["failed"]["premise"].is_string(),
        "{v}"
    );
}

#[test]
fn why_not_of_a_fact_that_holds_exits_1_with_its_proof() {
    let o = why_not("insertable(kb:p2, kb:h1)", false);
    assert_eq!(o.status.code(), Some(1));
    let out = stdout(&o);
    assert!(
        out.starts_with("insertable(kb:p2, kb:h1) holds:\n"),
        "{out}"
    );
    assert!(out.contains("<- [insertable]"), "{out}");
    let o = why_not("insertable(kb:p2, kb:h1)", true);
    assert_eq!(o.status.code(), Some(1));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["holds"], true);
    assert_eq!(v["proof"]["rule"]["name"], "insertable");
}

#[test]
fn why_not_of_a_base_relation_and_of_an_unknown_predicate() {
    let o = why_not("peg(kb:p9, 1.0)", false);
    assert_eq!(o.status.code(), Some(0));
    assert!(
        stdout(&o).contains("no rule derives `peg` and no loaded fact matches"),
        "{}",
        stdout(&o)
    );
    let o = why_not("nothing(kb:p1)", false);
    assert_eq!(o.status.code(), Some(0));
    assert!(
        stdout(&o).contains("no rule derives `nothing`"),
        "{}",
        stdout(&o)
    );
}

#[test]
fn many_bad_values_are_reported_up_to_a_bound() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("many.ttl");
    let mut text = String::from(
        "@prefix asm: <https://w3id.org/asmkb/ontology#> .\n@prefix kb: <https://w3id.org/asmkb/kb#> .\n",
    );
    for i in 0..150 {
        text.push_str(&format!(
            "kb:many-f{i} a asm:CylindricalBody ; asm:diameter -1.0 .\n"
        ));
    }
    std::fs::write(&file, text).unwrap();
    let o = asmkb(&["check", "--kb", file.to_str().unwrap()]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(err.matches("error[bad-dimension]").count(), 100, "{err}");
    assert!(err.contains("error[shape-violation]: more shape results not shown (at most 100 are reported, 50 left)"), "{err}");
    // each at its line and the column of its value
    for i in 0..150 {
        let name = format!("kb:many-f{i}");
        let at = format!(
            "many.ttl:{}:{}: error[bad-dimension]: asm:diameter -1.0 of {name} ",
            i + 3,
            name.len() + 39
        );
        let shown = err.lines().any(|l| l.contains(&format!("of {name} ")));
        assert_eq!(shown, err.contains(&at), "{at}\n{err}");
    }
}
