//! The text plan writes what each step adds and names the subassembly it makes
//! (`[k]`, the step that began it), so it grows linearly with the plan; the JSON keeps
//! the full `subassembly` lists, and the text rebuilds exactly those.

use std::collections::{BTreeSet, HashMap};
use std::path::Path;

use asmkb::generate::{GenSpec, Shape, generate};

mod common;
use common::asmkb;

fn generated(dir: &Path, parts: usize, shape: Shape) -> String {
    let f = dir.join(format!("gen-{shape:?}-{parts}.yaml"));
    let text = generate(&GenSpec {
        parts,
        seed: 1,
        shape,
        fasteners: 1,
    });
    std::fs::write(&f, text).unwrap();
    f.to_str().unwrap().to_string()
}

fn plan_text(mission: &str) -> String {
    let o = asmkb(&["plan", mission]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).unwrap()
}

/// Replays the text's steps and checks each made subassembly against the JSON's.
fn replay_matches_json(mission: &str) {
    let o = asmkb(&["plan", mission, "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let text = v["text"].as_str().unwrap();
    let steps = v["steps"].as_array().unwrap();
    let texts: Vec<&str> = text.split(" -> ").collect();
    assert_eq!(texts.len(), steps.len(), "{text}");
    let mut subs: HashMap<usize, BTreeSet<String>> = HashMap::new();
    for (i, (t, step)) in texts.iter().zip(steps).enumerate() {
        if t.starts_with("undo ") {
            continue;
        }
        let (name, rest) = t.split_once(' ').unwrap();
        let made: usize = name
            .trim_start_matches('[')
            .trim_end_matches(']')
            .parse()
            .unwrap();
        let mut set = if let Some(added) = rest.strip_prefix('+') {
            let mut set = subs
                .get(&made)
                .cloned()
                .unwrap_or_else(|| panic!("{t}: [{made}] unknown"));
            for piece in added.split('+') {
                match piece.strip_prefix('[') {
                    Some(k) => {
                        let k: usize = k.trim_end_matches(']').parse().unwrap();
                        set.extend(subs.remove(&k).unwrap_or_else(|| panic!("{t}: [{k}]")));
                    }
                    None => {
                        set.insert(piece.to_string());
                    }
                }
            }
            set
        } else if rest.starts_with('(') {
            subs[&made].clone()
        } else {
            assert_eq!(made, i, "a new subassembly is named by its step: {t}");
            rest.split('+').map(str::to_string).collect()
        };
        let want: BTreeSet<String> = step["subassembly"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p.as_str().unwrap().to_string())
            .collect();
        assert_eq!(set, want, "step {i}: {t}");
        subs.insert(made, std::mem::take(&mut set));
    }
}

#[test]
fn the_text_plan_grows_linearly() {
    let dir = tempfile::tempdir().unwrap();
    let small = plan_text(&generated(dir.path(), 1_000, Shape::Chain));
    let large = plan_text(&generated(dir.path(), 3_000, Shape::Chain));
    let ratio = large.len() as f64 / small.len() as f64;
    // a text listing each step's whole subassembly grew about 9x here (3^2)
    assert!(
        ratio < 4.5,
        "{} -> {} bytes: x{ratio:.2}",
        small.len(),
        large.len()
    );
    assert!(large.len() < 200_000, "{} bytes", large.len());
}

#[test]
fn the_text_rebuilds_the_json_subassemblies() {
    replay_matches_json("examples/paper-example.yaml");
    replay_matches_json("examples/wrs2020-belt-drive.yaml");
    let dir = tempfile::tempdir().unwrap();
    for shape in [Shape::Tree, Shape::Layered, Shape::Random] {
        replay_matches_json(&generated(dir.path(), 300, shape));
    }
}

#[test]
fn a_step_that_joins_two_subassemblies_names_both() {
    use asmkb::mission_planner::{MissionPlan, SmolStr, Step, StepKind, Subassembly};
    let step = |index: usize, kind: StepKind, atts: &[&str], parts: &[&str], sub: &[&str]| Step {
        index,
        kind,
        attachments: atts.iter().map(SmolStr::new).collect(),
        parts: parts.iter().map(SmolStr::new).collect(),
        subassembly: Subassembly::from_names(sub.iter().copied()),
        done: false,
        done_attachments: Vec::new(),
    };
    let plan = MissionPlan {
        mission: "m".into(),
        steps: vec![
            step(0, StepKind::Attach, &["a0"], &["pA", "pB"], &["pA", "pB"]),
            step(1, StepKind::Attach, &["a1"], &["pC", "pD"], &["pC", "pD"]),
            step(
                2,
                StepKind::Attach,
                &["a2"],
                &["pB", "pE"],
                &["pA", "pB", "pE"],
            ),
            step(
                3,
                StepKind::Attach,
                &["a3", "a4"],
                &["pD", "pE", "pF"],
                &["pA", "pB", "pC", "pD", "pE", "pF"],
            ),
            step(
                4,
                StepKind::Attach,
                &["a5"],
                &["pA", "pC"],
                &["pA", "pB", "pC", "pD", "pE", "pF"],
            ),
            step(
                5,
                StepKind::Undo,
                &["a5"],
                &["pF"],
                &["pA", "pB", "pC", "pD", "pE"],
            ),
            step(6, StepKind::Attach, &["a6"], &["pF", "pG"], &["pF", "pG"]),
        ],
        levels: Vec::new(),
        edges: Vec::new(),
        contingency: None,
    };
    assert_eq!(
        plan.to_text(),
        "[0] pA+pB -> [1] pC+pD -> [0] +pE -> [0] +[1]+pF -> [0] (a5) -> undo a5 -> [6] pF+pG"
    );
}
