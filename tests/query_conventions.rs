//! `asmkb query` speaks oxigraph CLI's names and formats (`--results-format`,
//! `--query-file`, `srj`, `ttl`, `nt`, `jsonld`, `rdf`, media types), SPARQL XML
//! results, a graph in the format asked (CSV on a CONSTRUCT is an error), `--json`,
//! the loaded files' prefixes, one-line syntax errors, and `--reason` / `--no-reason`.

use std::process::Output;

mod common;
use common::asmkb;

const PAPER: &str = "examples/paper-example.yaml";
const CONSTRUCT: &str = "CONSTRUCT { ?a asm:involves m:pB } WHERE { ?a asm:involves m:pB }";
const SELECT: &str = "SELECT ?a WHERE { ?a asm:blockedBy m:pA } ORDER BY ?a";
const A1: &str = "https://w3id.org/asmkb/mission/paper-example#a1";
const A2: &str = "https://w3id.org/asmkb/mission/paper-example#a2";

fn out(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn err(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn ok(args: &[&str]) -> String {
    let o = asmkb(args);
    assert!(o.status.success(), "{args:?}: {}", err(&o));
    out(&o)
}

fn json_vars_and_iris(text: &str) -> (serde_json::Value, Vec<String>) {
    let v: serde_json::Value = serde_json::from_str(text).expect("SPARQL results JSON");
    let iris = v["results"]["bindings"]
        .as_array()
        .expect("bindings")
        .iter()
        .map(|b| b["a"]["value"].as_str().unwrap().to_string())
        .collect();
    (v["head"]["vars"].clone(), iris)
}

#[test]
fn oxigraph_names_of_the_flags_and_the_result_formats() {
    // --results-format srj, a media type and --json are all SPARQL results JSON
    for args in [
        vec!["--results-format", "srj"],
        vec!["--format", "application/sparql-results+json"],
        vec!["--json"],
    ] {
        let mut a = vec!["query", "--mission", PAPER, SELECT];
        a.extend(args.iter().copied());
        let (vars, iris) = json_vars_and_iris(&ok(&a));
        assert_eq!(vars, serde_json::json!(["a"]), "{args:?}");
        assert_eq!(iris, [A1, A2], "{args:?}");
    }
    // --query-file and --query read the query as the argument does
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("q.rq");
    std::fs::write(&f, SELECT).unwrap();
    let by_file = ok(&[
        "query",
        "--mission",
        PAPER,
        "--query-file",
        f.to_str().unwrap(),
        "--format",
        "tsv",
    ]);
    let by_flag = ok(&[
        "query",
        "--mission",
        PAPER,
        "--query",
        SELECT,
        "--format",
        "tsv",
    ]);
    assert_eq!(by_file, by_flag);
    assert_eq!(by_file.lines().count(), 3, "{by_file}");
    assert!(by_file.contains("#a2>"), "{by_file}");
    // text/csv and text/tab-separated-values
    let csv = ok(&["query", "--mission", PAPER, SELECT, "--format", "text/csv"]);
    assert_eq!(csv.lines().collect::<Vec<_>>(), ["a", A1, A2]);
    let tsv = ok(&[
        "query",
        "--mission",
        PAPER,
        SELECT,
        "--format",
        "text/tab-separated-values",
    ]);
    assert_eq!(tsv, by_file);
    // an unknown value is a usage error naming the formats
    let o = asmkb(&["query", SELECT, "--format", "yaml"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(err(&o).contains("jsonld"), "{}", err(&o));
}

#[test]
fn sparql_xml_results() {
    for f in ["xml", "srx", "application/sparql-results+xml"] {
        let x = ok(&["query", "--mission", PAPER, SELECT, "--format", f]);
        assert!(x.starts_with("<?xml"), "{f}: {x}");
        assert!(
            x.contains("<head><variable name=\"a\"/></head>"),
            "{f}: {x}"
        );
        let a1 = x.find(&format!("<uri>{A1}</uri>")).expect(&x);
        let a2 = x.find(&format!("<uri>{A2}</uri>")).expect(&x);
        assert!(a1 < a2, "ORDER BY kept: {x}");
        assert!(x.ends_with("</sparql>\n"), "{x}");
    }
    let x = ok(&[
        "query",
        "--mission",
        PAPER,
        "ASK { m:a1 asm:involves m:pB }",
        "--format",
        "xml",
    ]);
    assert!(x.contains("<boolean>true</boolean>"), "{x}");
}

#[test]
fn construct_honours_the_graph_format() {
    let q = |f: &[&str]| {
        let mut a = vec!["query", "--mission", PAPER, CONSTRUCT];
        a.extend(f);
        ok(&a)
    };
    // the default and ttl: Turtle with the prefixes
    for ttl in [
        q(&[]),
        q(&["--format", "ttl"]),
        q(&["--format", "text/turtle"]),
    ] {
        assert!(ttl.contains("@prefix m: <"), "{ttl}");
        assert!(ttl.contains("m:a1 asm:involves m:pB ."), "{ttl}");
    }
    // N-Triples: one full line per triple
    let mut nt: Vec<String> = q(&["--format", "nt"]).lines().map(str::to_string).collect();
    nt.sort();
    let pb = "<https://w3id.org/asmkb/mission/paper-example#pB>";
    let inv = "<https://w3id.org/asmkb/ontology#involves>";
    assert_eq!(
        nt,
        [
            format!("<{A1}> {inv} {pb} ."),
            format!("<{A2}> {inv} {pb} .")
        ]
    );
    assert_eq!(
        q(&["--results-format", "application/n-triples"]),
        q(&["--format", "nt"])
    );
    // JSON-LD: --format jsonld, --format json and --json
    for args in [
        &["--format", "jsonld"][..],
        &["--format", "json"],
        &["--json"],
    ] {
        let v: serde_json::Value = serde_json::from_str(&q(args)).expect("JSON-LD");
        let mut ids: Vec<&str> = v
            .as_array()
            .expect("a JSON-LD array of nodes")
            .iter()
            .map(|n| {
                assert_eq!(
                    n["https://w3id.org/asmkb/ontology#involves"][0]["@id"],
                    "https://w3id.org/asmkb/mission/paper-example#pB"
                );
                n["@id"].as_str().unwrap()
            })
            .collect();
        ids.sort();
        assert_eq!(ids, [A1, A2], "{args:?}");
    }
    // RDF/XML
    for f in ["rdf", "application/rdf+xml"] {
        let x = q(&["--format", f]);
        assert!(x.starts_with("<?xml") && x.contains("<rdf:RDF"), "{x}");
        assert!(x.contains(&format!("rdf:about=\"{A1}\"")), "{x}");
        assert!(x.contains("<asm:involves rdf:resource="), "{x}");
    }
    // DESCRIBE is a graph too
    let d = ok(&[
        "query",
        "--mission",
        PAPER,
        "DESCRIBE m:a1",
        "--format",
        "nt",
    ]);
    assert!(d.lines().all(|l| l.starts_with(&format!("<{A1}> "))), "{d}");
    assert!(d.contains(inv), "{d}");
}

#[test]
fn a_results_format_on_a_graph_is_an_error_and_back() {
    for f in ["csv", "tsv", "text/csv"] {
        let o = asmkb(&["query", "--mission", PAPER, CONSTRUCT, "--format", f]);
        assert_eq!(o.status.code(), Some(1), "{f}");
        assert!(o.stdout.is_empty(), "{f}: nothing written: {}", out(&o));
        let e = err(&o);
        assert!(e.contains("error[query-format]"), "{e}");
        assert!(e.contains("CONSTRUCT"), "{e}");
        assert!(
            e.contains("ttl, nt, jsonld or rdf"),
            "the hint names the graph formats: {e}"
        );
    }
    let o = asmkb(&["query", "--mission", PAPER, SELECT, "--format", "nt"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        err(&o).contains("table, json, xml, csv or tsv"),
        "{}",
        err(&o)
    );
}

#[test]
fn prefixes_of_loaded_files_are_predeclared() {
    let dir = tempfile::tempdir().unwrap();
    let ttl = dir.path().join("extra.ttl");
    std::fs::write(
        &ttl,
        "@prefix ex: <http://example.org/ex#> .\nex:thing ex:weight 3 .\n",
    )
    .unwrap();
    let q = "SELECT ?w WHERE { ex:thing ex:weight ?w }";
    let o = asmkb(&["query", "--kb", ttl.to_str().unwrap(), q, "--format", "csv"]);
    assert!(o.status.success(), "{}", err(&o));
    assert_eq!(out(&o).lines().collect::<Vec<_>>(), ["w", "3"]);
    // without the file, ex: is not declared: one line, located at the name
    let o = asmkb(&["query", q]);
    assert_eq!(o.status.code(), Some(1));
    let e = err(&o);
    assert!(
        e.starts_with(
            "<query>:1:19: error[sparql-syntax]: SPARQL syntax: the prefix `ex:` is not declared\n"
        ),
        "{e}"
    );
    assert!(e.contains("PREFIX ex:"), "{e}");
}

#[test]
fn a_syntax_error_is_one_line_with_its_position_and_a_hint() {
    for (q, at, what) in [
        (
            "SELECT ?x WHERE {\n  ?x a \"unclosed .\n}",
            "<query>:2:",
            "unexpected end of the line",
        ),
        (
            "SELECT ?x WHERE { ?x a ?y } LIMIT x",
            "<query>:1:35:",
            "unexpected `x`",
        ),
        (
            "SELECT ?x WHERE { ?x a ?y",
            "<query>:1:",
            "unexpected end of the query",
        ),
    ] {
        let o = asmkb(&["query", q]);
        assert_eq!(o.status.code(), Some(1), "{q}");
        let e = err(&o);
        let lines: Vec<&str> = e.lines().collect();
        assert_eq!(lines.len(), 3, "error, hint, count: {e}");
        assert!(lines[0].starts_with(at), "{q}: {e}");
        assert!(
            lines[0].contains("error[sparql-syntax]") && lines[0].contains(what),
            "{e}"
        );
        assert!(
            !e.contains("expected one of") && !e.contains("\\u{"),
            "no grammar: {e}"
        );
        assert!(lines[1].starts_with("  hint: "), "{e}");
        assert!(lines[0].len() < 120, "{e}");
    }
}

#[test]
fn reason_and_no_reason() {
    // asm:attachmentType is derived: the default runs the rules
    let q = "SELECT ?t WHERE { m:a0 asm:attachmentType ?t }";
    let csv = |extra: &[&str]| {
        let mut a = vec!["query", "--mission", PAPER, q, "--format", "csv"];
        a.extend(extra);
        ok(&a).replace("\r\n", "\n")
    };
    let gluing = "t\nhttps://w3id.org/asmkb/ontology#gluing\n";
    assert_eq!(csv(&[]), gluing);
    assert_eq!(csv(&["--reason"]), gluing);
    assert_eq!(csv(&["--no-reason"]), "t\n");
    // a plain query without the rules, or forced to run them, sees the same files
    let p = "SELECT ?id WHERE { ?p asm:partId ?id } ORDER BY ?id";
    let mut a = vec!["query", "--mission", PAPER, p, "--format", "csv"];
    let plain = ok(&a).replace("\r\n", "\n");
    a.push("--reason");
    assert_eq!(ok(&a).replace("\r\n", "\n"), plain);
    assert_eq!(plain, "id\npA\npB\npC\npD\n");
    let o = asmkb(&["query", p, "--reason", "--no-reason"]);
    assert_eq!(o.status.code(), Some(2));
}
