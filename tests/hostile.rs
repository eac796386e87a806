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
    assert_eq!(o.status.code(), Some(1), "{err}");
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
    let err = rejected(&asmkb(&["check", &f]), "yaml-syntax");
    assert!(err.contains("alias"), "{err}");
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
