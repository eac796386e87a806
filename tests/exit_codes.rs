//! README's exit-code table is the contract: one test per row.

use std::process::Output;

mod common;
use common::asmkb;

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn exits(o: &Output, code: i32) {
    assert!(!stderr(o).contains("panicked"), "{}", stderr(o));
    assert_eq!(o.status.code(), Some(code), "{}", stderr(o));
}

/// 0: success (for `run`: the assembly completed).
#[test]
fn row_0_success() {
    exits(&asmkb(&["check", "examples/paper-example.yaml"]), 0);
    let o = asmkb(&["run", "examples/paper-example.yaml"]);
    exits(&o, 0);
    assert!(String::from_utf8_lossy(&o.stdout).contains("goal reached"));
}

/// 1: invalid input, the diagnostics on stderr or with `--json` on stdout; for `run`
/// a safe stop with the report on stdout.
#[test]
fn row_1_invalid_input() {
    let f = "tests/fixtures/check/unknown-part-type.yaml";
    let o = asmkb(&["check", f]);
    exits(&o, 1);
    assert!(stderr(&o).contains("error[unknown-part-type]"));
    let o = asmkb(&["check", "--json", f]);
    exits(&o, 1);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    assert_eq!(v["diagnostics"][0]["code"], "unknown-part-type");
    let o = asmkb(&["run", "examples/paper-example.yaml", "--inject", "jammed"]);
    exits(&o, 1);
    assert!(String::from_utf8_lossy(&o.stdout).contains("STOPPED"));
}

/// 2: usage error (unknown flag, missing argument).
#[test]
fn row_2_usage() {
    let o = asmkb(&["check", "--no-such-flag", "examples/paper-example.yaml"]);
    exits(&o, 2);
    assert!(stderr(&o).contains("--no-such-flag"));
    let o = asmkb(&["plan"]);
    exits(&o, 2);
    assert!(stderr(&o).contains("<MISSION>"));
}

/// 3: a resource limit was reached.
#[test]
fn row_3_limit() {
    let o = asmkb(&["check", "--max-facts", "1", "examples/paper-example.yaml"]);
    exits(&o, 3);
    assert!(stderr(&o).contains("error[fact-limit]"));
    assert!(stderr(&o).contains("--max-facts"));
}

/// 4: internal or I/O error: a file that cannot be read, or written.
#[test]
fn row_4_io() {
    // a SPARQL store nobody runs (a loopback port just freed)
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .unwrap();
    let url = format!("http://127.0.0.1:{port}/query");
    let o = asmkb(&["check", "--kb-endpoint", &url]);
    exits(&o, 4);
    assert!(
        stderr(&o).contains(&format!("error[io]: cannot reach the store at {url}")),
        "{}",
        stderr(&o)
    );
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.yaml");
    let missing = missing.to_str().unwrap();
    let o = asmkb(&["check", missing]);
    exits(&o, 4);
    assert!(
        stderr(&o).contains("error[io]: cannot read"),
        "{}",
        stderr(&o)
    );
    let o = asmkb(&["check", "--json", missing]);
    exits(&o, 4);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    assert_eq!(v["diagnostics"][0]["code"], "io");
    let o = asmkb(&[
        "check",
        "--kb",
        dir.path().join("missing.ttl").to_str().unwrap(),
        "examples/paper-example.yaml",
    ]);
    exits(&o, 4);
    let out = dir.path().join("no-such-folder").join("tree.xml");
    let o = asmkb(&[
        "bt",
        "examples/paper-example.yaml",
        "-o",
        out.to_str().unwrap(),
    ]);
    exits(&o, 4);
    assert!(
        stderr(&o).contains("error[io]: cannot write"),
        "{}",
        stderr(&o)
    );
}
