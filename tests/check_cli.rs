//! `asmkb check` and `asmkb query` through the binary: the good inputs, and one
//! fixture per diagnostic with its code, location and exit code.

use std::path::Path;
use std::process::Output;

mod common;
use common::{asmkb, home};

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn fixture(name: &str) -> String {
    Path::new("tests/fixtures/check")
        .join(name)
        .display()
        .to_string()
}

#[test]
fn shipped_kb_and_examples_check_clean() {
    for m in [
        "examples/paper-example.yaml",
        "examples/wrs2020-belt-drive.yaml",
    ] {
        let o = asmkb(&["check", m]);
        assert!(o.status.success(), "{m}: {}", stderr(&o));
        let out = stdout(&o);
        assert!(out.starts_with("ok: "), "{out}");
        assert!(out.contains("attachments"), "{out}");
    }
}

#[test]
fn paper_example_query_returns_four_parts_with_types() {
    // Direct types only: with the RDFS rules a part is also an asm:Tile, asm:Part, ...
    let q = "SELECT ?id ?type WHERE { ?p asm:partId ?id ; a ?type . ?type rdfs:subClassOf+ asm:Part FILTER(STRSTARTS(STR(?type), STR(kb:))) } ORDER BY ?id";
    let o = asmkb(&[
        "query",
        "--mission",
        "examples/paper-example.yaml",
        q,
        "--format",
        "csv",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let rows: Vec<String> = stdout(&o).lines().skip(1).map(str::to_string).collect();
    assert_eq!(
        rows,
        [
            "pA,https://w3id.org/asmkb/kb#plain-tile",
            "pB,https://w3id.org/asmkb/kb#screw0",
            "pC,https://w3id.org/asmkb/kb#tile-with-hole",
            "pD,https://w3id.org/asmkb/kb#tile-with-hole",
        ]
    );
}

#[test]
fn query_json_is_sparql_results_json() {
    let o = asmkb(&[
        "query",
        "--mission",
        "examples/paper-example.yaml",
        "SELECT ?a WHERE { ?a asm:blockedBy m:pA } ORDER BY ?a",
        "--format",
        "json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).expect("valid JSON");
    assert_eq!(v["head"]["vars"], serde_json::json!(["a"]));
    let bindings = v["results"]["bindings"].as_array().unwrap();
    let iris: Vec<&str> = bindings
        .iter()
        .map(|b| b["a"]["value"].as_str().unwrap())
        .collect();
    assert_eq!(
        iris,
        [
            "https://w3id.org/asmkb/mission/paper-example#a1",
            "https://w3id.org/asmkb/mission/paper-example#a2"
        ]
    );
}

#[test]
fn ask_and_construct_queries() {
    let o = asmkb(&[
        "query",
        "--mission",
        "examples/paper-example.yaml",
        "ASK { m:a1 asm:involves m:pB }",
    ]);
    assert_eq!(stdout(&o).trim(), "true", "{}", stderr(&o));
    let o = asmkb(&[
        "query",
        "--mission",
        "examples/paper-example.yaml",
        "CONSTRUCT { ?a asm:involves m:pB } WHERE { ?a asm:involves m:pB }",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.contains("m:a1") && out.contains("m:a2"), "{out}");
}

#[test]
fn wrs_query_finds_every_part_with_a_threaded_hole() {
    let q = "SELECT DISTINCT ?id WHERE { ?p asm:partId ?id ; a ?t . ?t asm:hasFeature ?f . ?f a asm:ThreadedHole } ORDER BY ?id";
    let o = asmkb(&[
        "query",
        "--mission",
        "examples/wrs2020-belt-drive.yaml",
        q,
        "--format",
        "tsv",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let ids: Vec<String> = stdout(&o)
        .lines()
        .skip(1)
        .map(|l| l.trim_matches('"').to_string())
        .collect();
    // Every part whose type has a threaded hole, computed independently of SPARQL:
    // read the mission's part types and the catalog's declarations.
    let mission = std::fs::read_to_string(home().join("examples/wrs2020-belt-drive.yaml")).unwrap();
    let catalog = std::fs::read_to_string(home().join("kb/catalog.ttl")).unwrap();
    let threaded_types = catalog_types_with_threaded_hole(&catalog);
    assert!(!threaded_types.is_empty());
    let m = asmkb::mission::parse_mission("wrs.yaml", &mission).unwrap();
    let mut expected: Vec<String> = m
        .parts
        .iter()
        .filter(|p| threaded_types.contains(&p.part_type.value))
        .map(|p| p.id.value.clone())
        .collect();
    expected.sort();
    assert!(expected.len() >= 3, "{expected:?}");
    assert_eq!(ids, expected);
}

/// Local names of the catalog's part types that have an `asm:ThreadedHole` feature,
/// read from the catalog file alone (not through asmkb's loader and mission graph).
fn catalog_types_with_threaded_hole(ttl: &str) -> Vec<String> {
    let store = oxigraph::store::Store::new().unwrap();
    store
        .load_from_reader(oxigraph::io::RdfFormat::Turtle, ttl.as_bytes())
        .unwrap();
    let q = "PREFIX asm: <https://w3id.org/asmkb/ontology#> SELECT DISTINCT ?t WHERE { ?t asm:hasFeature ?f . ?f a asm:ThreadedHole }";
    let mut out = Vec::new();
    if let oxigraph::sparql::QueryResults::Solutions(s) = oxigraph::sparql::SparqlEvaluator::new()
        .parse_query(q)
        .unwrap()
        .on_store(&store)
        .execute()
        .unwrap()
    {
        for row in s {
            let row = row.unwrap();
            if let Some(oxigraph::model::Term::NamedNode(n)) = row.get("t") {
                out.push(n.as_str().rsplit('#').next().unwrap().to_string());
            }
        }
    }
    out
}

#[test]
fn user_part_type_is_queryable_and_its_mission_checks_clean() {
    let o = asmkb(&[
        "query",
        "--kb",
        "tests/fixtures/kb/taper-pin.ttl",
        "SELECT ?d WHERE { ?t rdfs:label \"taper-pin\" ; asm:hasFeature ?f . ?f asm:diameter ?d }",
        "--format",
        "csv",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let d: f64 = stdout(&o).lines().nth(1).unwrap_or("").parse().unwrap();
    assert_eq!(d, 6.0);
    let o = asmkb(&[
        "check",
        "--kb",
        "tests/fixtures/kb/taper-pin.ttl",
        "tests/fixtures/kb/taper-pin-mission.yaml",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    // Without the user's file the same mission is rejected.
    let o = asmkb(&["check", "tests/fixtures/kb/taper-pin-mission.yaml"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("unknown-part-type"), "{}", stderr(&o));
}

/// (fixture, code, line, column, a phrase of the message or hint)
const BAD: &[(&str, &str, usize, usize, &str)] = &[
    ("yaml-syntax.yaml", "yaml-syntax", 6, 5, "YAML syntax"),
    (
        "unknown-part-type.yaml",
        "unknown-part-type",
        3,
        7,
        "did you mean `screw0`?",
    ),
    (
        "undeclared-part.yaml",
        "unknown-part",
        6,
        7,
        "`pB`, which is not declared",
    ),
    (
        "too-few-parts.yaml",
        "too-few-parts",
        6,
        7,
        "needs at least two",
    ),
    (
        "blocked-by-unknown-attachment.yaml",
        "unknown-attachment",
        8,
        5,
        "`a7`",
    ),
    (
        "blocked-by-unknown-part.yaml",
        "unknown-part",
        8,
        14,
        "`pQ`",
    ),
    (
        "stability-unknown-attachment.yaml",
        "unknown-attachment",
        10,
        12,
        "`a9`",
    ),
    (
        "duplicate-part.yaml",
        "duplicate-id",
        4,
        3,
        "first declared at",
    ),
    (
        "duplicate-attachment.yaml",
        "duplicate-id",
        6,
        3,
        "duplicate attachment `a0`",
    ),
    (
        "unknown-attachment-type.yaml",
        "unknown-attachment-type",
        5,
        31,
        "did you mean `gluing`?",
    ),
    (
        "unknown-direction.yaml",
        "unknown-direction",
        5,
        35,
        "`sideways`",
    ),
    (
        "unknown-key.yaml",
        "unknown-key",
        4,
        1,
        "did you mean `attachments`?",
    ),
    (
        "invalid-utf8.yaml",
        "invalid-utf8",
        3,
        12,
        "not valid UTF-8",
    ),
    ("empty.yaml", "mission-shape", 1, 1, "empty"),
    ("repeated-part.yaml", "repeated-part", 6, 11, "twice"),
];

#[test]
fn every_bad_mission_is_reported_with_code_location_and_exit_1() {
    let mut failures = Vec::new();
    for (file, code, line, col, phrase) in BAD {
        let path = fixture(file);
        let o = asmkb(&["check", &path]);
        let err = stderr(&o);
        let want = format!("{path}:{line}:{col}: error[{code}]");
        if o.status.code() != Some(1) || !err.contains(&want) || !err.contains(phrase) {
            failures.push(format!(
                "{file}: exit {:?}, wanted `{want}` and `{phrase}` in:\n{err}",
                o.status.code()
            ));
        }
        assert!(!err.contains("panicked"), "{file} panicked: {err}");
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn bad_turtle_files_are_located() {
    let path = fixture("rdf-syntax.ttl");
    let o = asmkb(&["check", "--kb", &path]);
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert!(
        err.contains(&format!("{path}:4:14: error[rdf-syntax]")),
        "{err}"
    );
    assert!(err.contains("owl:"), "{err}");

    let path = fixture("unknown-term.ttl");
    let o = asmkb(&["check", "--kb", &path]);
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert!(
        err.contains(&format!("{path}:9:19: error[unknown-term]")),
        "{err}"
    );
    assert!(err.contains("did you mean `asm:CylindricalBody`?"), "{err}");
}

#[test]
fn errors_in_several_inputs_are_reported_in_one_run() {
    let ttl = fixture("rdf-syntax.ttl");
    let yaml = fixture("duplicate-part.yaml");
    let o = asmkb(&["check", "--kb", &ttl, &yaml]);
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert!(
        err.contains("error[rdf-syntax]") && err.contains("error[duplicate-id]"),
        "{err}"
    );
}

#[test]
fn check_json_has_a_stable_shape() {
    let o = asmkb(&["check", "--json", "examples/paper-example.yaml"]);
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(v["ok"], true);
    assert_eq!(v["summary"]["mission"]["attachments"], 3);
    assert_eq!(v["summary"]["mission"]["parts"], 4);

    let path = fixture("undeclared-part.yaml");
    let o = asmkb(&["check", "--json", &path]);
    assert_eq!(o.status.code(), Some(1));
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(v["ok"], false);
    assert_eq!(v["diagnostics"][0]["code"], "unknown-part");
    assert_eq!(v["diagnostics"][0]["line"], 6);
    assert_eq!(v["diagnostics"][0]["column"], 7);
}

#[test]
fn sparql_syntax_error_is_located() {
    let o = asmkb(&["query", "SELECT ?x WHERE { ?x a }"]);
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert!(err.contains("<query>:1:"), "{err}");
    assert!(err.contains("error[sparql-syntax]"), "{err}");
}

#[test]
fn usage_errors_exit_2_and_missing_files_exit_4() {
    let o = asmkb(&["query"]);
    assert_eq!(o.status.code(), Some(2));
    let o = asmkb(&["check", "no/such/mission.yaml"]);
    assert_eq!(o.status.code(), Some(4));
    assert!(stderr(&o).contains("no/such/mission.yaml"));
    let o = asmkb(&["check", "--kb", "no/such/dir"]);
    assert_eq!(o.status.code(), Some(4));
}

#[test]
fn oversized_files_are_refused_before_reading() {
    let o = asmkb(&[
        "check",
        "--max-file-size",
        "10",
        "examples/paper-example.yaml",
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert!(err.contains("error[file-too-large]"), "{err}");
    assert!(err.contains("--max-file-size"), "{err}");
}

/// Four structural errors, a misspelled attachment type and a misspelled part type: all
/// six in one run, the types resolved on what could be read of the mission, and the
/// hint of the unknown attachment lists every declared one (`a0` has an error of its
/// own and is declared all the same).
#[test]
fn every_error_of_a_mission_is_reported_in_one_run() {
    let f = fixture("all-at-once.yaml");
    let o = asmkb(&["check", &f]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    for (line_col, code) in [
        ("8:7", "unknown-part-type"),
        ("10:7", "too-few-parts"),
        ("11:31", "unknown-attachment-type"),
        ("12:11", "unknown-part"),
        ("16:5", "unknown-attachment"),
        ("17:3", "unknown-key"),
    ] {
        let want = format!("{f}:{line_col}: error[{code}]");
        assert!(err.contains(&want), "no {want} in\n{err}");
    }
    assert!(err.contains("6 errors found"), "{err}");
    assert!(err.contains("attachment `a0` relates 1 part;"), "{err}");
    assert!(err.contains("did you mean one of `screwing`"), "{err}");
    assert!(
        err.contains("declared attachments: `a0`, `a1`, `a2`"),
        "{err}"
    );
    // the same through --json, in file order
    let o = asmkb(&["check", "--json", &f]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    let codes: Vec<&str> = v["diagnostics"]
        .as_array()
        .expect("diagnostics")
        .iter()
        .filter_map(|d| d["code"].as_str())
        .collect();
    assert_eq!(
        codes,
        [
            "unknown-part-type",
            "too-few-parts",
            "unknown-attachment-type",
            "unknown-part",
            "unknown-attachment",
            "unknown-key"
        ]
    );
}

/// A reference to a declared part whose own declaration is wrong is not "unknown":
/// the one error is the declaration's.
#[test]
fn a_reference_to_a_declared_but_broken_part_is_not_unknown() {
    let dir = tempfile::tempdir().expect("temp dir");
    let m = dir.path().join("m.yaml");
    std::fs::write(
        &m,
        "parts:\n  pA: plain-tile\n  pB: {placement: {x: 0}}\nattachments:\n  a0: pA, pB\n",
    )
    .expect("write");
    let o = asmkb(&["check", m.to_str().expect("utf-8")]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("part `pB` has no `type:`"), "{err}");
    assert!(!err.contains("unknown-part]"), "{err}");
    assert!(err.contains("1 error found"), "{err}");
}

/// An unknown prefix's hint lists every declared prefix (or the closest).
#[test]
fn an_unknown_prefix_lists_the_declared_ones() {
    let o = asmkb(&["infer", "--print", "zz:foo"]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains(
            "declared prefixes: `asm:`, `ep:`, `kb:`, `owl:`, `prov:`, `rdf:`, `rdfs:`, `xsd:`"
        ),
        "{err}"
    );
    let o = asmkb(&["infer", "--print", "asn:foo"]);
    assert!(
        stderr(&o).contains("did you mean `asm:`?"),
        "{}",
        stderr(&o)
    );
}
