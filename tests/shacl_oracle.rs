//! pySHACL as the oracle of asmkb's SHACL Core validator: on the shipped ontology and KB
//! plus the bad-input fixtures of tests/fixtures/validate, both must find the same
//! (focus node, result path, severity) triples for `ontology/shacl/shapes.ttl`.
//!
//! Needs `python3 -m pyshacl` (`.ci/run` installs it). With `CI` set, a missing pySHACL
//! fails the test; elsewhere the test prints why it is skipped and passes.

use std::collections::BTreeSet;
use std::path::PathBuf;
use std::process::Command;

use asmkb::kb::KbSources;
use asmkb::kb::shacl::validate_sources;

const ASM: &str = "https://w3id.org/asmkb/ontology#";
const KB: &str = "https://w3id.org/asmkb/kb#";
const SH: &str = "http://www.w3.org/ns/shacl#";

/// pySHACL 0.40.1 raises on an `xsd:double` NaN compared with a decimal bound
/// (`decimal.InvalidOperation`), so the NaN fixtures are left to tests/validate_cli.rs.
const SKIPPED: &[&str] = &["dim-nan.ttl", "deviation.ttl"];

fn compact(iri: &str) -> String {
    iri.replace(ASM, "asm:").replace(KB, "kb:")
}

fn pyshacl_available() -> bool {
    Command::new("python3")
        .args(["-m", "pyshacl", "--version"])
        .output()
        .is_ok_and(|o| o.status.success())
}

type Row = (String, Option<String>, String);

/// Drops the warnings about a (focus, path) that also has a violation (asmkb does not
/// report them, and pySHACL skips some on values it cannot compare).
fn normalize(rows: BTreeSet<Row>) -> BTreeSet<Row> {
    let errors: BTreeSet<(String, Option<String>)> = rows
        .iter()
        .filter(|r| r.2 == "Violation")
        .map(|r| (r.0.clone(), r.1.clone()))
        .collect();
    rows.into_iter()
        .filter(|r| r.2 == "Violation" || !errors.contains(&(r.0.clone(), r.1.clone())))
        .collect()
}

#[test]
fn asmkb_and_pyshacl_find_the_same_violations() {
    if !pyshacl_available() {
        if std::env::var_os("CI").is_some() {
            panic!("pySHACL is missing: `python3 -m pip install pyshacl==0.40.1` (.ci/run does)");
        }
        eprintln!("skipped: pySHACL is not installed (python3 -m pip install pyshacl==0.40.1)");
        return;
    }
    let home = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    // Each fixture's own names get its file's stem, so that all fit in one data graph.
    let mut data = String::new();
    for dir_name in ["ontology", "kb"] {
        let mut files: Vec<PathBuf> = std::fs::read_dir(home.join(dir_name))
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|e| e == "ttl"))
            .collect();
        files.sort();
        for f in files {
            data.push_str(&std::fs::read_to_string(f).unwrap());
            data.push('\n');
        }
    }
    let mut fixtures: Vec<PathBuf> = std::fs::read_dir(home.join("tests/fixtures/validate"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "ttl"))
        .filter(|p| !SKIPPED.contains(&p.file_name().unwrap().to_str().unwrap()))
        .collect();
    fixtures.sort();
    assert!(fixtures.len() >= 10, "{fixtures:?}");
    let mut extra = Vec::new();
    for f in &fixtures {
        let stem = f.file_stem().unwrap().to_str().unwrap();
        let text = std::fs::read_to_string(f)
            .unwrap()
            .replace("kb:test-", &format!("kb:{stem}-test-"));
        let copy = dir.path().join(f.file_name().unwrap());
        std::fs::write(&copy, &text).unwrap();
        extra.push(copy);
        data.push_str(&text);
        data.push('\n');
    }
    let data_file = dir.path().join("data.ttl");
    std::fs::write(&data_file, &data).unwrap();

    // asmkb
    let mut sources = KbSources::new(home.clone());
    sources.extra = extra;
    let ours: BTreeSet<Row> = validate_sources(&sources)
        .unwrap_or_else(|d| panic!("{d:?}"))
        .iter()
        .map(|r| {
            (
                compact(&r.focus_text()),
                r.path.clone(),
                match r.severity {
                    asmkb::diag::Severity::Error => "Violation".to_string(),
                    asmkb::diag::Severity::Warning => "Warning".to_string(),
                },
            )
        })
        .collect();

    // pySHACL, its report as N-Triples
    let out = Command::new("python3")
        .args(["-m", "pyshacl", "-s"])
        .arg(home.join("ontology/shacl/shapes.ttl"))
        .args(["-sf", "turtle", "-df", "turtle", "-f", "nt"])
        .arg(&data_file)
        .output()
        .unwrap();
    let report = String::from_utf8_lossy(&out.stdout);
    assert!(
        report.contains(SH),
        "pySHACL gave no report: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let theirs = parse_report(&report);

    let (ours, theirs) = (normalize(ours), normalize(theirs));
    assert_eq!(ours, theirs, "asmkb (left) and pySHACL (right) differ");
    // every fixture of a bad input is caught (unusable-types.ttl is valid Turtle whose
    // names a mission cannot use, featureless.ttl a valid part type: tests/validate_cli.rs)
    for f in &fixtures {
        let stem = f.file_stem().unwrap().to_str().unwrap();
        if stem == "unusable-types" || stem == "featureless" {
            continue;
        }
        assert!(
            ours.iter().any(|r| r.0.contains(&format!("{stem}-test-"))
                || (stem == "has-feature-class" && r.0 == "asm:Thread")),
            "nothing found in {stem}: {ours:?}"
        );
    }
}

/// (focus, path, severity) of each sh:ValidationResult of an N-Triples report.
fn parse_report(nt: &str) -> BTreeSet<Row> {
    use std::collections::HashMap;
    let mut by_subject: HashMap<String, HashMap<String, String>> = HashMap::new();
    for line in nt.lines() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let mut parts = line.splitn(3, ' ');
        let (Some(s), Some(p), Some(o)) = (parts.next(), parts.next(), parts.next()) else {
            continue;
        };
        let o = o.trim_end_matches('.').trim();
        let unwrap = |t: &str| t.trim_start_matches('<').trim_end_matches('>').to_string();
        by_subject
            .entry(s.to_string())
            .or_default()
            .insert(unwrap(p), unwrap(o));
    }
    let sh = |l: &str| format!("{SH}{l}");
    by_subject
        .values()
        .filter(|m| m.get(&sh("resultSeverity")).is_some())
        .map(|m| {
            (
                compact(&m[&sh("focusNode")]),
                m.get(&sh("resultPath")).map(|p| compact(p)),
                m[&sh("resultSeverity")].trim_start_matches(SH).to_string(),
            )
        })
        .collect()
}
