//! `--json` on `bt`, `generate` and `demo`: stable shapes, parsed here.

use serde_json::Value;

mod common;
use common::{asmkb, asmkb_bare};

fn json_of(o: &std::process::Output) -> Value {
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("not JSON ({e}): {}", String::from_utf8_lossy(&o.stdout)))
}

#[test]
fn bt_json_summarizes_the_tree_and_names_the_files() {
    let dir = tempfile::tempdir().expect("temp dir");
    let xml = dir.path().join("tree.xml");
    let svg = dir.path().join("tree.svg");
    let v = json_of(&asmkb(&[
        "bt",
        "examples/paper-example.yaml",
        "--json",
        "-o",
        xml.to_str().expect("utf-8"),
        "--svg",
        svg.to_str().expect("utf-8"),
    ]));
    assert_eq!(v["mission"], "paper-example");
    assert_eq!(v["file"], xml.display().to_string());
    assert_eq!(v["svg"], svg.display().to_string());
    let text = std::fs::read_to_string(&xml).expect("the XML was written");
    let trees = text.matches("<BehaviorTree ID=").count();
    assert_eq!(v["trees"].as_u64(), Some(trees as u64), "{v}");
    assert!(v["nodes"].as_u64().expect("nodes") > trees as u64);
    assert!(v["models"].as_u64().expect("models") > 0);
    assert!(svg.exists());
    // without -o: the summary alone on stdout, no XML anywhere
    let o = asmkb(&["bt", "examples/paper-example.yaml", "--json"]);
    let v2 = json_of(&o);
    assert_eq!(v2["file"], Value::Null);
    assert_eq!(v2["nodes"], v["nodes"]);
    // DOT and JSON would share stdout
    let o = asmkb(&["bt", "examples/paper-example.yaml", "--json", "--dot"]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn generate_json_counts_what_the_file_holds() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("g.yaml");
    let path = out.to_str().expect("utf-8");
    let v = json_of(&asmkb_bare(&[
        "generate",
        "--parts",
        "300",
        "--shape",
        "tree",
        "--fasteners",
        "2",
        "--seed",
        "5",
        "-o",
        path,
        "--json",
    ]));
    assert_eq!(v["file"], path);
    assert_eq!(v["shape"], "tree");
    assert_eq!(v["seed"], 5);
    assert_eq!(v["fasteners"], 2);
    assert_eq!(v["tiles"], 100);
    // the file says the same: check it
    let c = json_of(&asmkb(&["check", "--json", path]));
    let m = &c["summary"]["mission"];
    assert_eq!(m["parts"], v["parts"], "{c}");
    assert_eq!(m["attachments"], v["attachments"], "{c}");
    assert_eq!(m["name"], v["name"], "{c}");
    // stdout holds the YAML without -o, so --json needs -o
    let o = asmkb_bare(&["generate", "--parts", "10", "--json"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--output"));
    let o = asmkb_bare(&["generate", "--parts", "10"]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("attachments:"));
}

#[test]
fn demo_json_has_one_summary_per_example() {
    let v = json_of(&asmkb(&["demo", "--json"]));
    let examples = v.as_array().expect("an array");
    assert_eq!(examples.len(), 2);
    for e in examples {
        for key in [
            "file",
            "summary",
            "query",
            "skills",
            "why_a1_is_screwed",
            "mission_order",
            "contingencies",
            "task_plan",
            "tree",
            "nominal_run",
            "faults",
        ] {
            assert!(e.get(key).is_some(), "no {key} in {e}");
        }
        assert_eq!(e["nominal_run"]["status"], "SUCCESS", "{e}");
        assert!(e["tree"]["nodes"].as_u64().expect("nodes") > 0);
        assert!(e["summary"]["mission"]["parts"].as_u64().expect("parts") > 0);
        assert!(
            !e["query"]["results"]["results"]["bindings"]
                .as_array()
                .expect("SPARQL JSON")
                .is_empty()
        );
    }
    let paper = &examples[0];
    assert!(
        paper["file"]
            .as_str()
            .expect("file")
            .ends_with("paper-example.yaml")
    );
    assert_eq!(paper["mission_order"]["steps"], 3);
    assert_eq!(paper["contingencies"].as_array().map(Vec::len), Some(2));
    let faults = paper["faults"].as_array().expect("faults");
    assert_eq!(faults.len(), 3);
    assert_eq!(faults[0]["inject"], "not-detected@pC");
    assert_eq!(faults[0]["contingencies"][0]["level"], "skill");
    assert!(
        paper["skills"]["a1"]
            .as_array()
            .expect("a1's skills")
            .iter()
            .any(|s| s == "asm:screw")
    );
    // the belt drive runs no faults in the demo
    assert_eq!(examples[1]["faults"].as_array().map(Vec::len), Some(0));
}
