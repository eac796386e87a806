//! Hostile inputs through the binary: each is rejected with a clear error and a
//! non-zero exit, never a panic, a hang or an exhausted machine.

use std::path::Path;
use std::process::Output;

mod common;
use common::asmkb;

/// Asserts exit 1, the diagnostic code, and no panic.
fn rejected(o: &Output, code: &str) -> String {
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(!err.contains("panicked"), "panic: {err}");
    // README's exit codes: an I/O error exits 4, a limit 3, other input errors 1
    let want = match code {
        "io" => 4,
        "yaml-too-large" => 3,
        _ => 1,
    };
    assert_eq!(o.status.code(), Some(want), "{err}");
    assert!(
        err.contains(&format!("error[{code}]")),
        "wanted {code}: {err}"
    );
    err
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> String {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p.to_str().unwrap().to_string()
}

#[test]
fn yaml_alias_bomb() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = String::from(
        "parts: &a0 {x0: screw0, x1: screw0, x2: screw0, x3: screw0, x4: screw0, x5: screw0, x6: screw0, x7: screw0, x8: screw0, x9: screw0}\n",
    );
    for i in 1..12 {
        let p = i - 1;
        s.push_str(&format!(
            "l{i}: &a{i} [*a{p}, *a{p}, *a{p}, *a{p}, *a{p}, *a{p}, *a{p}, *a{p}, *a{p}, *a{p}]\n"
        ));
    }
    let f = write(dir.path(), "bomb.yaml", s.as_bytes());
    // a limit, not a syntax error: exit 3, naming the flag that raises it
    let err = exits(&asmkb(&["check", &f]), 3);
    assert!(err.contains("error[yaml-too-large]"), "{err}");
    assert!(
        err.contains("alias") && err.contains("--max-yaml-nodes"),
        "{err}"
    );
}

#[test]
fn deeply_nested_yaml() {
    let dir = tempfile::tempdir().unwrap();
    let s = format!("parts: {}{}\n", "[".repeat(100_000), "]".repeat(100_000));
    let f = write(dir.path(), "deep.yaml", s.as_bytes());
    rejected(&asmkb(&["check", &f]), "yaml-syntax");
}

#[test]
fn binary_garbage_everywhere() {
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = Vec::new();
    let mut x: u32 = 12345;
    for _ in 0..4096 {
        x = x.wrapping_mul(1_103_515_245).wrapping_add(12_345);
        bytes.push((x >> 16) as u8);
    }
    let yaml = write(dir.path(), "garbage.yaml", &bytes);
    let o = asmkb(&["check", &yaml]);
    assert_eq!(o.status.code(), Some(1));
    assert!(!String::from_utf8_lossy(&o.stderr).contains("panicked"));
    let ttl = write(dir.path(), "garbage.ttl", &bytes);
    rejected(&asmkb(&["check", "--kb", &ttl]), "rdf-syntax");
    let dl = write(dir.path(), "garbage.dl", &bytes);
    rejected(&asmkb(&["check", "--rules", &dl]), "invalid-utf8");
    let xml = write(dir.path(), "garbage.xml", &bytes);
    let o = asmkb(&[
        "run",
        "--tree",
        &xml,
        "--mission",
        "examples/paper-example.yaml",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(!String::from_utf8_lossy(&o.stderr).contains("panicked"));
}

#[test]
fn xml_entity_expansion_and_external_entities_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let laughs = r#"<?xml version="1.0"?>
<!DOCTYPE lolz [<!ENTITY lol "lol"><!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">]>
<root BTCPP_format="4"><BehaviorTree ID="Main"><Sequence name="&lol2;"/></BehaviorTree></root>
"#;
    let f = write(dir.path(), "laughs.xml", laughs.as_bytes());
    let err = rejected(
        &asmkb(&[
            "run",
            "--tree",
            &f,
            "--mission",
            "examples/paper-example.yaml",
        ]),
        "bt-doctype",
    );
    assert!(err.contains("laughs.xml:2"), "{err}");
    let external = r#"<?xml version="1.0"?>
<!DOCTYPE root [<!ENTITY x SYSTEM "file:///etc/passwd">]>
<root BTCPP_format="4"><BehaviorTree ID="Main"><Sequence name="&x;"/></BehaviorTree></root>
"#;
    let f = write(dir.path(), "external.xml", external.as_bytes());
    rejected(
        &asmkb(&[
            "run",
            "--tree",
            &f,
            "--mission",
            "examples/paper-example.yaml",
        ]),
        "bt-doctype",
    );
}

#[test]
fn deeply_nested_xml() {
    let dir = tempfile::tempdir().unwrap();
    let s = format!(
        "<root BTCPP_format=\"4\">\n<BehaviorTree ID=\"Main\">\n{}{}</BehaviorTree></root>\n",
        "<Sequence>".repeat(100_000),
        "</Sequence>".repeat(100_000)
    );
    let f = write(dir.path(), "deep.xml", s.as_bytes());
    rejected(
        &asmkb(&[
            "run",
            "--tree",
            &f,
            "--mission",
            "examples/paper-example.yaml",
        ]),
        "bt-too-deep",
    );
}

#[test]
fn deeply_nested_rule_expression() {
    let dir = tempfile::tempdir().unwrap();
    let s = format!(
        "p(?y) :- q(?x), ?y = {}?x{} .\n",
        "(".repeat(100_000),
        ")".repeat(100_000)
    );
    let f = write(dir.path(), "deep.dl", s.as_bytes());
    rejected(
        &asmkb(&["infer", "--no-kb", "--rules", &f]),
        "nesting-too-deep",
    );
}

#[test]
fn an_attachment_of_100000_parts_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = String::from("parts:\n");
    let mut list = Vec::new();
    for i in 0..100_000 {
        s.push_str(&format!("  p{i}: screw0\n"));
        list.push(format!("p{i}"));
    }
    s.push_str(&format!("attachments:\n  a0: {}\n", list.join(", ")));
    let f = write(dir.path(), "huge.yaml", s.as_bytes());
    let err = rejected(&asmkb(&["check", &f]), "mission-shape");
    assert!(err.contains("more than the limit"), "{err}");
}

#[test]
fn a_file_over_the_size_limit_is_not_read() {
    let dir = tempfile::tempdir().unwrap();
    // A sparse 1 GiB file: refused from its metadata, never read into memory.
    let p = dir.path().join("huge.ttl");
    let f = std::fs::File::create(&p).unwrap();
    f.set_len(1 << 30).unwrap();
    let err = rejected(
        &asmkb(&["check", "--kb", p.to_str().unwrap()]),
        "file-too-large",
    );
    assert!(err.contains("--max-file-size"), "{err}");
}

#[test]
fn invalid_utf8_in_turtle_and_rules() {
    let dir = tempfile::tempdir().unwrap();
    let ttl = write(
        dir.path(),
        "bad.ttl",
        b"@prefix ex: <http://e/> .\nex:a ex:b \"caf\xff\" .\n",
    );
    rejected(&asmkb(&["check", "--kb", &ttl]), "rdf-syntax");
    let dl = write(dir.path(), "bad.dl", b"p(1) .\nq(\"\xfe\") .\n");
    let err = rejected(&asmkb(&["check", "--rules", &dl]), "invalid-utf8");
    assert!(err.contains("bad.dl:2"), "{err}");
}

// ---------------------------------------------------------------------------------------
// Round two (issue 23): one test per line of the issue, each input made by the test.

use std::io::{Read, Write};
use std::process::{Command, Stdio};

/// Runs the binary with `args` from the source tree, without `--home` (for `generate`).
fn bare(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_asmkb"))
        .args(args)
        .current_dir(common::home())
        .output()
        .expect("run asmkb")
}

/// Asserts no panic, no abort, and the exit code; returns stderr.
fn exits(o: &Output, code: i32) -> String {
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(!err.contains("panicked"), "panic: {err}");
    assert_eq!(o.status.code(), Some(code), "stderr: {err}");
    err
}

/// Writes the lines of `f` into a file.
fn write_text(dir: &Path, name: &str, f: impl FnOnce(&mut String)) -> String {
    let mut s = String::new();
    f(&mut s);
    write(dir, name, s.as_bytes())
}

// 1. SPARQL nesting: refused before the parser's recursion, located; a long UNION chain
// (not nested) runs on the query thread's stack.
#[test]
fn sparql_nesting_is_refused_and_long_chains_run() {
    let dir = tempfile::tempdir().unwrap();
    let groups = write_text(dir.path(), "groups.rq", |s| {
        *s = format!(
            "SELECT * WHERE {}?s ?p ?o{}",
            "{".repeat(4000),
            "}".repeat(4000)
        )
    });
    let parens = write_text(dir.path(), "parens.rq", |s| {
        *s = format!(
            "SELECT * WHERE {{ ?s ?p ?o FILTER({}1{}) }}",
            "(".repeat(4000),
            ")".repeat(4000)
        )
    });
    for f in [&groups, &parens] {
        let err = rejected(&asmkb(&["query", "--no-kb", "-f", f]), "sparql-too-large");
        assert!(err.contains("<query>:1:"), "{err}");
        assert!(err.contains("128"), "{err}");
    }
    // brackets inside a string, an IRI and a comment do not count
    let quoted = format!(
        "ASK {{ ?s ?p \"{}\" # {}\n }}",
        "{".repeat(5000),
        "(".repeat(5000)
    );
    exits(&asmkb(&["query", "--no-kb", &quoted]), 0);
    // chains of 4,000 and 16,000 UNIONs: the right result (no solutions, empty store)
    for n in [4000, 16_000] {
        let chain = write_text(dir.path(), &format!("union{n}.rq"), |s| {
            *s = format!(
                "SELECT * WHERE {{ {} }}",
                vec!["{ ?s ?p ?o }"; n].join(" UNION ")
            )
        });
        let o = asmkb(&["query", "--no-kb", "-f", &chain, "--format", "json"]);
        exits(&o, 0);
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(v["results"]["bindings"].as_array().unwrap().len(), 0);
    }
    // past the token limit
    let long = write_text(dir.path(), "long.rq", |s| {
        *s = format!(
            "SELECT * WHERE {{ {} }}",
            vec!["{ ?s ?p ?o }"; 30_000].join(" UNION ")
        )
    });
    let err = rejected(
        &asmkb(&["query", "--no-kb", "-f", &long]),
        "sparql-too-large",
    );
    assert!(err.contains("100000 tokens"), "{err}");
}

// 2. SubTrees that call each other twice per level: 2^41 instances from a 4 KB file.
#[test]
fn subtree_instances_are_counted_before_building() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = String::from("<root BTCPP_format=\"4\" main_tree_to_execute=\"T0\">\n");
    for i in 0..41 {
        s.push_str(&format!(
            "<BehaviorTree ID=\"T{i}\"><Sequence><SubTree ID=\"T{n}\"/><SubTree ID=\"T{n}\"/></Sequence></BehaviorTree>\n",
            n = i + 1
        ));
    }
    s.push_str("<BehaviorTree ID=\"T41\"><AlwaysSuccess/></BehaviorTree>\n</root>\n");
    assert!(s.len() < 8192);
    let f = write(dir.path(), "bomb.xml", s.as_bytes());
    let o = asmkb(&[
        "run",
        "--tree",
        &f,
        "--mission",
        "examples/paper-example.yaml",
    ]);
    let err = exits(&o, 3);
    assert!(err.contains("error[tree-limit]"), "{err}");
    assert!(err.contains("SubTrees expanded"), "{err}");
    assert!(err.contains("--max-tree-nodes"), "{err}");
}

// 3. Numeric flags: checked at parse time, exit 2 with the range.
#[test]
fn numeric_flags_are_checked_when_parsed() {
    let cases: &[(&[&str], &str)] = &[
        (&["check", "--max-facts", "0"], "from 1 to"),
        (&["check", "--timeout", "1e300"], "at most 1000000"),
        (&["check", "--timeout", "NaN"], "seconds"),
        (
            &["plan", "x.yaml", "--plan-timeout", "1e20"],
            "at most 1000000",
        ),
        (
            &["generate", "--parts", "18446744073709551615"],
            "from 2 to 1,000,000",
        ),
        (
            &["bench", "--sizes", "10,1000000000"],
            "from 2 to 1,000,000",
        ),
        (&["run", "x.yaml", "--max-ticks", "1e3"], "--max-ticks"),
        (&["run", "x.yaml", "--fault-rate", "2"], "probability"),
        (&["eval", "x.yaml", "--trials", "0"], "from 1 to"),
        (&["bt", "x.yaml", "--max-tree-nodes", "abc"], "whole number"),
    ];
    for (args, want) in cases {
        let o = if args[0] == "generate" {
            bare(args)
        } else {
            asmkb(args)
        };
        let err = exits(&o, 2);
        assert!(err.contains(want), "{args:?}: {err}");
    }
    // the smallest accepted value is a limit, not a crash
    let err = exits(&asmkb(&["check", "--max-facts", "1"]), 3);
    assert!(err.contains("--max-facts"), "{err}");
}

// 4. A cartesian query: the row limit closes the JSON document, then exit 3; the time
// limit stops a query whose results are computed in memory.
#[test]
fn a_cartesian_query_is_stopped_by_its_limits() {
    let q = "SELECT * WHERE {?a ?b ?c . ?d ?e ?f . ?g ?h ?i}";
    let o = asmkb(&["query", q, "--format", "json", "--max-rows", "1000"]);
    let err = exits(&o, 3);
    assert!(
        err.contains("error[query-limit]") && err.contains("--max-rows"),
        "{err}"
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("well-formed JSON");
    assert_eq!(v["results"]["bindings"].as_array().unwrap().len(), 1000);
    // a table cannot be closed: nothing printed
    let o = asmkb(&["query", q, "--max-rows", "10"]);
    exits(&o, 3);
    assert!(o.stdout.is_empty());
    // CONSTRUCT as JSON (JSON-LD): the document closed, five triples in it
    let c = "CONSTRUCT { ?a ?b ?g } WHERE {?a ?b ?c . ?d ?e ?f . ?g ?h ?i}";
    let o = asmkb(&["query", c, "--format", "json", "--max-rows", "5"]);
    exits(&o, 3);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("well-formed JSON");
    let triples: usize = v
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|node| node.as_object().unwrap().iter())
        .filter(|(k, _)| !k.starts_with('@'))
        .map(|(_, vals)| vals.as_array().map_or(1, Vec::len))
        .sum();
    assert_eq!(triples, 5, "{v}");
    // the time limit: CSV streamed until it passes (rows are unbounded here)
    let mut child = Command::new(env!("CARGO_BIN_EXE_asmkb"))
        .args([
            "query",
            q,
            "--format",
            "csv",
            "--max-rows",
            "1000000000000",
            "--query-timeout",
            "0.5",
            "--home",
        ])
        .arg(common::home())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // drain stdout without keeping it
    let mut out = child.stdout.take().unwrap();
    let drain = std::thread::spawn(move || {
        let mut buf = vec![0u8; 1 << 16];
        while out.read(&mut buf).is_ok_and(|n| n > 0) {}
    });
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    let status = child.wait().unwrap();
    drain.join().unwrap();
    assert_eq!(status.code(), Some(3), "{err}");
    assert!(err.contains("--query-timeout"), "{err}");
    // sorting the product: oxigraph does not look at its cancellation while it sorts
    // what it holds; the process stops anyway, before any output
    let sorted = format!("{q} ORDER BY ?a");
    let o = asmkb(&[
        "query",
        &sorted,
        "--format",
        "json",
        "--query-timeout",
        "0.5",
    ]);
    let err = exits(&o, 3);
    assert!(err.contains("--query-timeout"), "{err}");
    assert!(o.stdout.is_empty(), "nothing written");
}

// 5. 200,000 attributes on one element: refused at once; 200,000 siblings on one line:
// read in linear time (the limit below refuses at the 1,001st, located by column).
#[test]
fn xml_with_many_attributes_or_siblings() {
    let dir = tempfile::tempdir().unwrap();
    let attrs = write_text(dir.path(), "attrs.xml", |s| {
        s.push_str("<root BTCPP_format=\"4\"><BehaviorTree ID=\"Main\"><AlwaysSuccess");
        for i in 0..200_000 {
            s.push_str(&format!(" a{i}=\"x\""));
        }
        s.push_str("/></BehaviorTree></root>\n");
    });
    let m = "examples/paper-example.yaml";
    let err = rejected(
        &asmkb(&["run", "--tree", &attrs, "--mission", m]),
        "bt-too-many-attributes",
    );
    assert!(
        err.contains("attrs.xml:1:48") && err.contains("1024"),
        "{err}"
    );
    let head = "<root BTCPP_format=\"4\"><BehaviorTree ID=\"Main\"><Sequence>";
    let sib = write_text(dir.path(), "siblings.xml", |s| {
        s.push_str(head);
        for _ in 0..200_000 {
            s.push_str("<AlwaysSuccess/>");
        }
        s.push_str("</Sequence></BehaviorTree></root>\n");
    });
    let o = asmkb(&[
        "run",
        "--tree",
        &sib,
        "--mission",
        m,
        "--max-tree-nodes",
        "1000",
    ]);
    let err = exits(&o, 3);
    // the Sequence is node 1; the 1,000th leaf is node 1,001
    let col = head.len() - "<Sequence>".len() + "<Sequence>".len() + 999 * 16 + 1;
    assert!(
        err.contains(&format!("siblings.xml:1:{col}: error[tree-limit]")),
        "{col}: {err}"
    );
    // within the limit it runs (the tree succeeds; the mission's goal is not reached)
    let o = asmkb(&["run", "--tree", &sib, "--mission", m, "--json"]);
    let err = exits(&o, 1);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect(&err);
    assert_eq!(v["status"], "SUCCESS");
}

// 6. Many ungrounded parts and one attachment: no scan of the parts per part.
#[test]
fn a_mission_of_many_parts_and_one_attachment_checks() {
    let dir = tempfile::tempdir().unwrap();
    let f = write_text(dir.path(), "wide.yaml", |s| {
        // one screw into one tile (its thread mates the tile's tapped hole), and
        // 19,998 more screws that take part in nothing
        s.push_str("parts:\n  p0: tile-with-hole\n");
        for i in 1..20_000 {
            s.push_str(&format!("  p{i}: screw0\n"));
        }
        s.push_str("attachments:\n  a0: p1, p0\n");
    });
    let o = asmkb(&["check", &f]);
    exits(&o, 0);
    assert!(String::from_utf8_lossy(&o.stdout).contains("20000 parts"));
}

// 7. Many rules with distinct heads: each component pays for its own predicates only.
#[test]
fn many_rules_with_distinct_heads() {
    let dir = tempfile::tempdir().unwrap();
    let f = write_text(dir.path(), "many.dl", |s| {
        for i in 0..20_000 {
            s.push_str(&format!("h{i}(?x) :- base(?x) .\n"));
        }
        s.push_str("base(1) .\nbase(2) .\n");
    });
    let o = asmkb(&["infer", "--no-kb", "--rules", &f, "--count", "h19999"]);
    exits(&o, 0);
    assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), "2");
}

// 8. A journaled run of a generated mission: the same run as without the journal (the
// journal diffs the world's bit sets, not two whole states per primitive).
#[test]
fn a_journaled_generated_run_is_the_plain_run() {
    let dir = tempfile::tempdir().unwrap();
    let m = dir.path().join("gen.yaml");
    let m = m.to_str().unwrap();
    exits(
        &bare(&["generate", "--parts", "120", "--seed", "3", "-o", m]),
        0,
    );
    let plain = asmkb(&["run", m, "--json", "--inject", "grasp-failed"]);
    exits(&plain, 0);
    let j = dir.path().join("gen.journal");
    let journaled = asmkb(&[
        "run",
        m,
        "--json",
        "--inject",
        "grasp-failed",
        "--journal",
        j.to_str().unwrap(),
    ]);
    exits(&journaled, 0);
    let a: serde_json::Value = serde_json::from_slice(&plain.stdout).unwrap();
    let b: serde_json::Value = serde_json::from_slice(&journaled.stdout).unwrap();
    assert_eq!(a["attachments_done"], b["attachments_done"]);
    assert_eq!(a["contingencies"], b["contingencies"]);
}

/// Makes a FIFO (named pipe) at `p`.
fn mkfifo(p: &Path) {
    let ok = Command::new("mkfifo").arg(p).status().expect("mkfifo");
    assert!(ok.success());
}

// 9. `-o` onto a FIFO writes through it; onto a symbolic link replaces the target
// through the link (the link stays); onto a socket or a folder is refused; nothing is
// renamed over a file that is not a regular file.
#[cfg(unix)]
#[test]
fn output_onto_files_that_are_not_files() {
    use std::os::unix::fs::FileTypeExt;
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("out.fifo");
    mkfifo(&fifo);
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || std::fs::read(&fifo).unwrap())
    };
    exits(
        &bare(&["generate", "--parts", "6", "-o", fifo.to_str().unwrap()]),
        0,
    );
    let got = reader.join().unwrap();
    assert!(String::from_utf8_lossy(&got).contains("parts:"));
    let ft = std::fs::symlink_metadata(&fifo).unwrap().file_type();
    assert!(ft.is_fifo(), "the FIFO is still a FIFO");
    // a link: its target replaced, the link kept
    let real = dir.path().join("real.yaml");
    std::fs::write(&real, "old").unwrap();
    let link = dir.path().join("link.yaml");
    std::os::unix::fs::symlink(&real, &link).unwrap();
    exits(
        &bare(&["generate", "--parts", "6", "-o", link.to_str().unwrap()]),
        0,
    );
    assert!(
        std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink()
    );
    assert!(std::fs::read_to_string(&real).unwrap().contains("parts:"));
    // a socket and a folder: refused, untouched
    let sock = dir.path().join("s.sock");
    let _listener = std::os::unix::net::UnixListener::bind(&sock).unwrap();
    let err = rejected(
        &bare(&["generate", "--parts", "6", "-o", sock.to_str().unwrap()]),
        "io",
    );
    assert!(err.contains("a socket"), "{err}");
    assert!(
        std::fs::symlink_metadata(&sock)
            .unwrap()
            .file_type()
            .is_socket()
    );
    let err = rejected(
        &bare(&[
            "generate",
            "--parts",
            "6",
            "-o",
            dir.path().to_str().unwrap(),
        ]),
        "io",
    );
    assert!(err.contains("folder"), "{err}");
    assert!(dir.path().is_dir());
}

// 10. An endless input (a device, a FIFO fed forever) is read only up to the limit, for
// every kind of input. /dev/zero is used as an input only.
#[cfg(unix)]
#[test]
fn endless_inputs_stop_at_the_size_limit() {
    let zero = "/dev/zero";
    let m = "examples/paper-example.yaml";
    let max = ["--max-file-size", "1000000"];
    let cases: Vec<Vec<&str>> = vec![
        vec!["check", zero],
        vec!["check", "--kb", "/dev/zero"],
        vec!["check", "--rules", zero],
        vec!["query", "--file", zero],
        vec!["run", "--tree", zero, "--mission", m],
    ];
    for mut args in cases {
        args.extend(max);
        let err = rejected(&asmkb(&args), "file-too-large");
        assert!(
            err.contains("1000000") && err.contains("--max-file-size"),
            "{args:?}: {err}"
        );
    }
    // a FIFO fed by a thread that never stops writing
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("endless.yaml");
    mkfifo(&fifo);
    let feeder = {
        let fifo = fifo.clone();
        std::thread::spawn(move || {
            let mut f = std::fs::OpenOptions::new().write(true).open(&fifo).unwrap();
            let chunk = vec![b'#'; 1 << 16];
            // ends when the reader closes its end (EPIPE)
            while f.write_all(&chunk).is_ok() {}
        })
    };
    let mut args = vec!["check", fifo.to_str().unwrap()];
    args.extend(max);
    rejected(&asmkb(&args), "file-too-large");
    feeder.join().unwrap();
    // --resume of a journal that never ends
    let err = exits(
        &asmkb(&["run", m, "--resume", zero, "--max-file-size", "1000000"]),
        1,
    );
    assert!(err.contains("journal"), "{err}");
}

/// `asmkb run EXAMPLE` journaled to `j`, with `extra` arguments, as a child process.
fn journaled_run(j: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_asmkb"));
    c.args(["run", "examples/paper-example.yaml", "--home"])
        .arg(common::home())
        .current_dir(common::home())
        .args(extra)
        .arg(j);
    c
}

// 11. Two writers on one journal: the second is refused naming the lock file.
#[test]
fn a_second_writer_of_a_journal_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let j = dir.path().join("run.journal");
    let mut first = journaled_run(&j, &["--journal"])
        .env("ASMKB_STEP_DELAY_MS", "200")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // the first run holds the lock once it wrote its header
    let t0 = std::time::Instant::now();
    while std::fs::read_to_string(&j).map_or(true, |s| !s.contains('\n'))
        && t0.elapsed() < std::time::Duration::from_secs(120)
    {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let o = journaled_run(&j, &["--resume"]).output().unwrap();
    let _ = first.kill();
    let _ = first.wait();
    let err = rejected(&o, "journal");
    assert!(
        err.contains("locked") && err.contains(j.to_str().unwrap()),
        "{err}"
    );
    // killed, the first run's lock is gone: the resume runs to the end
    let o = journaled_run(&j, &["--resume"]).output().unwrap();
    exits(&o, 0);
}

// 12. An existing journal is not truncated without --overwrite.
#[test]
fn an_existing_journal_is_not_overwritten() {
    let dir = tempfile::tempdir().unwrap();
    let j = dir.path().join("run.journal");
    exits(&journaled_run(&j, &["--journal"]).output().unwrap(), 0);
    let before = std::fs::read(&j).unwrap();
    let err = rejected(
        &journaled_run(&j, &["--journal"]).output().unwrap(),
        "journal",
    );
    assert!(
        err.contains("--resume") && err.contains("--overwrite"),
        "{err}"
    );
    assert_eq!(std::fs::read(&j).unwrap(), before, "untouched");
    exits(
        &journaled_run(&j, &["--overwrite", "--journal"])
            .output()
            .unwrap(),
        0,
    );
}

// 13. A journal edited, cut or of another run is refused at its line with what the run
// expected there.
#[test]
fn a_journal_that_is_not_this_run_is_refused_at_its_line() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full.journal");
    exits(&journaled_run(&full, &["--journal"]).output().unwrap(), 0);
    let text = std::fs::read_to_string(&full).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert!(lines[0].contains("\"identity\""), "{}", lines[0]);
    let with = |name: &str, ls: &[&str]| {
        let p = dir.path().join(name);
        std::fs::write(&p, format!("{}\n", ls.join("\n"))).unwrap();
        p
    };
    // entries past the end of the run: the last entry repeated with the next number
    let last: serde_json::Value = serde_json::from_str(lines[lines.len() - 1]).unwrap();
    let mut extra = last.clone();
    extra["seq"] = serde_json::json!(lines.len());
    let extra = extra.to_string();
    let mut past = lines.clone();
    past.push(&extra);
    let p = with("past.journal", &past);
    let o = journaled_run(&p, &["--resume"]).output().unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{out}");
    assert!(
        out.contains(&format!("past.journal:{}", lines.len() + 1)) && out.contains("past the end"),
        "{out}"
    );
    // an attachment record taken out (and the numbers made consecutive again)
    let k = lines
        .iter()
        .position(|l| l.contains("\"attachment\":") && !l.contains("primitive"))
        .expect("an attachment record");
    let mut cut: Vec<String> = Vec::new();
    for (i, l) in lines.iter().enumerate() {
        if i == k {
            continue;
        }
        let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
        if i > k {
            v["seq"] = serde_json::json!(v["seq"].as_u64().unwrap() - 1);
        }
        cut.push(v.to_string());
    }
    let cut: Vec<&str> = cut.iter().map(String::as_str).collect();
    let p = with("cut.journal", &cut);
    let o = journaled_run(&p, &["--resume"]).output().unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{out}");
    assert!(
        out.contains(&format!("cut.journal:{}", k + 1)) && out.contains("the attachment record of"),
        "{out}"
    );
    // a line lost: its sequence number says so
    let mut lost = lines.clone();
    lost.remove(3);
    let p = with("lost.journal", &lost);
    let err = rejected(
        &journaled_run(&p, &["--resume"]).output().unwrap(),
        "journal",
    );
    assert!(
        err.contains("lost.journal:4") && err.contains("entry 3"),
        "{err}"
    );
    // another run's options (another seed): the identity differs
    let p = with("other.journal", &lines);
    let o = journaled_run(&p, &["--seed", "7", "--resume"])
        .output()
        .unwrap();
    let err = rejected(&o, "journal");
    assert!(
        err.contains("other.journal:1") && err.contains("options"),
        "{err}"
    );
}

// 13 (crash safety). SIGKILL at random points of a journaled run with faults, then
// resume: the attachments of the uninterrupted run, none twice, none lost.
#[test]
fn sigkill_a_journaled_run_with_faults_then_resume() {
    let dir = tempfile::tempdir().unwrap();
    let faults = ["--inject", "grasp-failed@pB", "--inject", "not-detected@pC"];
    let whole = dir.path().join("whole.journal");
    let mut args: Vec<&str> = faults.to_vec();
    args.extend(["--json", "--journal"]);
    let o = journaled_run(&whole, &args).output().unwrap();
    exits(&o, 0);
    let want: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let lines = std::fs::read_to_string(&whole).unwrap().lines().count();
    let mut seed: u64 = 0x9e37_79b9_7f4a_7c15;
    for round in 0..6 {
        let j = dir.path().join(format!("kill-{round}.journal"));
        let mut live: Vec<String> = Vec::new();
        for kill in 0..3 {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            let at = 1 + (seed as usize) % lines;
            let mut args: Vec<&str> = faults.to_vec();
            args.push("--json");
            args.push(if j.exists() { "--resume" } else { "--journal" });
            let mut child = journaled_run(&j, &args)
                .env("ASMKB_STEP_DELAY_MS", "3")
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap();
            let t0 = std::time::Instant::now();
            while child.try_wait().unwrap().is_none()
                && std::fs::read_to_string(&j).map_or(0, |s| s.lines().count()) < at
                && t0.elapsed() < std::time::Duration::from_secs(120)
            {
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            let _ = child.kill(); // SIGKILL
            let _ = child.wait();
            let _ = kill;
        }
        let mut args: Vec<&str> = faults.to_vec();
        args.push("--json");
        args.push(if j.exists() { "--resume" } else { "--journal" });
        let o = journaled_run(&j, &args).output().unwrap();
        let err = exits(&o, 0);
        let got: serde_json::Value = serde_json::from_slice(&o.stdout).expect(&err);
        assert_eq!(
            got["attachments_done"], want["attachments_done"],
            "round {round}"
        );
        // each attachment recorded once in the journal
        let text = std::fs::read_to_string(&j).unwrap();
        for l in text.lines().skip(1) {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            if let Some(a) = v.get("attachment").and_then(|a| a.as_str())
                && v.get("primitive").is_none()
            {
                live.push(a.to_string());
            }
        }
        let mut sorted = live.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted.len(), live.len(), "round {round}: twice: {live:?}");
        let mut all: Vec<String> = want["attachments_done"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| a.as_str().unwrap().to_string())
            .collect();
        all.sort();
        assert_eq!(sorted, all, "round {round}: none lost");
    }
}

// 15. A part type named with terminal escapes: quoted escaped.
#[test]
fn terminal_escapes_in_input_are_escaped_in_messages() {
    let dir = tempfile::tempdir().unwrap();
    let f = write(
        dir.path(),
        "esc.yaml",
        b"parts:\n  pA: \"\\e[2J\\e]0;pwned\\a\"\n  pB: screw0\nattachments:\n  a1: pA, pB\n",
    );
    let o = asmkb(&["check", &f]);
    let err = exits(&o, 1);
    assert!(!err.contains('\u{1b}') && !err.contains('\u{7}'), "{err:?}");
    assert!(err.contains("\\e[2J"), "{err}");
}
