//! The YAML node limit of a mission names itself: its own code (`yaml-too-large`), the
//! limit, the flag that raises it (`--max-yaml-nodes`), exit 3; the generator's own
//! 100,000-part output loads with the defaults (the default scales with the file).

use std::process::Output;

use asmkb::generate::{GenSpec, Shape, generate};

mod common;
use common::asmkb;

fn err(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn a_generated_100000_part_mission_reads_with_the_defaults() {
    let text = generate(&GenSpec {
        parts: 100_000,
        seed: 1,
        shape: Shape::Chain,
        fasteners: 0,
    });
    // more than the fixed limit of old (1,000,000 nodes) ...
    assert!(text.len() > 10_000_000, "{} bytes", text.len());
    let t = std::time::Instant::now();
    let m = asmkb::mission::parse_mission("gen.yaml", &text)
        .unwrap_or_else(|e| panic!("the generator's output is refused: {:?}", &e[..1]));
    assert_eq!(m.parts.len(), 100_000);
    assert!(m.attachments.len() >= 99_998, "{}", m.attachments.len());
    eprintln!("parsed 100,000 parts in {:?}", t.elapsed());

    // ... which the flag still sets: a limit, not a syntax error
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("gen.yaml");
    std::fs::write(&f, &text).unwrap();
    let o = asmkb(&["check", f.to_str().unwrap(), "--max-yaml-nodes", "1000000"]);
    let e = err(&o);
    assert_eq!(o.status.code(), Some(3), "{e}");
    assert!(
        e.contains(
            "error[yaml-too-large]: YAML too large: the document has more than 1000000 nodes"
        ),
        "{e}"
    );
    assert!(e.contains("--max-yaml-nodes"), "{e}");
    assert!(
        !e.contains("yaml-syntax") && !e.contains("indentation"),
        "{e}"
    );
    assert!(e.contains("gen.yaml:"), "located: {e}");
}

#[test]
fn every_command_that_reads_a_mission_takes_the_flag() {
    let paper = "examples/paper-example.yaml";
    for args in [
        vec!["check", paper],
        vec!["plan", paper],
        vec!["bt", paper],
        vec!["run", paper],
        vec!["skills", paper],
        vec!["mates", paper],
        vec!["geometry", paper],
        vec!["infer", "--mission", paper, "--count", "asm:mustPrecede"],
        vec!["query", "--mission", paper, "ASK {}"],
        vec!["explain", "asm:mustPrecede(m:a1, m:a0)", "--mission", paper],
    ] {
        let mut a = args.clone();
        a.extend(["--max-yaml-nodes", "20"]);
        let o = asmkb(&a);
        let e = err(&o);
        assert_eq!(o.status.code(), Some(3), "{args:?}: {e}");
        assert!(
            e.contains("error[yaml-too-large]") && e.contains("more than 20 nodes"),
            "{args:?}: {e}"
        );
        // and the default reads it
        let o = asmkb(&args);
        assert!(!err(&o).contains("yaml-too-large"), "{args:?}: {}", err(&o));
    }
    let o = asmkb(&["check", paper, "--max-yaml-nodes", "0"]);
    assert_eq!(o.status.code(), Some(2), "0 is a usage error: {}", err(&o));
}
