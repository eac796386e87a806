//! Issue #22 item 5: pi-hat all the way down. When the mission planner re-grounds an
//! attachment from its alternative approach, the task plan's motion primitives of that
//! attachment carry the new approach and a target pose turned to it, and so do the
//! motion nodes of the synthesized tree (an `approach` port).

use std::process::Command;

use asmkb::bt::{Node, synthesize};
use asmkb::workspace::MissionSource;
use serde_json::Value;

mod contingency_support;
use contingency_support::{home, mission, root, workspace};

fn tasks_json(done: Option<&str>) -> Value {
    let mut args = vec!["plan", "examples/paper-example.yaml", "--tasks", "--json"];
    if let Some(d) = done {
        args.extend(["--done", d]);
    }
    let out = Command::new(env!("CARGO_BIN_EXE_asmkb"))
        .args(&args)
        .arg("--home")
        .arg(home())
        .current_dir(root())
        .output()
        .expect("run asmkb");
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("json")
}

/// The motion primitives (those with an approach) of the motion that makes `att`: the
/// same step and part as the primitive whose `attachment` names it.
fn motion_of(v: &Value, att: &str) -> Vec<Value> {
    let prims = v["primitives"].as_array().unwrap();
    let maker = prims
        .iter()
        .find(|p| {
            p["params"]["attachment"]
                .as_str()
                .is_some_and(|a| a.split('+').any(|x| x == att))
                && p["skill"] == "fasten"
        })
        .unwrap_or_else(|| panic!("no fasten of {att}"));
    let (step, part) = (&maker["params"]["step"], &maker["params"]["part"]);
    prims
        .iter()
        .filter(|p| &p["params"]["step"] == step && &p["params"]["part"] == part)
        .filter(|p| p["params"].get("approach").is_some())
        .cloned()
        .collect()
}

fn vector(dir: &str) -> [f64; 3] {
    let s = if dir.starts_with('-') { -1.0 } else { 1.0 };
    match dir.trim_start_matches(['+', '-']) {
        "x" => [s, 0.0, 0.0],
        "y" => [0.0, s, 0.0],
        "z" => [0.0, 0.0, s],
        d => panic!("direction {d}"),
    }
}

/// (w, x, y, z) of a pose's orientation.
fn quat(pose: &Value) -> [f64; 4] {
    ["qw", "qx", "qy", "qz"].map(|k| pose[k].as_f64().unwrap())
}

fn mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// `v` rotated by the unit quaternion `q`.
fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let conj = [q[0], -q[1], -q[2], -q[3]];
    let r = mul(mul(q, [0.0, v[0], v[1], v[2]]), conj);
    [r[1], r[2], r[3]]
}

#[test]
fn a_regrounded_attachment_is_approached_from_the_other_side() {
    let nominal = tasks_json(None);
    let replanned = tasks_json(Some("a0"));
    // the mission planner re-grounded a1 (from its approach to its alternative)
    let reg = replanned["mission_plan"]["contingency"]["regrounded"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["attachment"] == "a1")
        .cloned()
        .expect("a1 re-grounded");
    let (from, to) = (reg["from"].as_str().unwrap(), reg["to"].as_str().unwrap());
    assert_ne!(from, to);

    let before = motion_of(&nominal, "a1");
    let after = motion_of(&replanned, "a1");
    assert!(before.len() >= 3, "transport, align, fasten: {before:#?}");
    assert_eq!(before.len(), after.len());
    for (b, a) in before.iter().zip(&after) {
        assert_eq!(b["name"], a["name"]);
        assert_eq!(b["params"]["approach"], from, "{b:#}");
        assert_eq!(a["params"]["approach"], to, "{a:#}");
        // the other side: opposite travel directions
        let (u, w) = (vector(from), vector(to));
        assert!((0..3).all(|i| u[i] == -w[i]), "{from} vs {to}");
        // the target pose: the same point, turned so that what pointed along the old
        // approach points along the new one
        let (pb, pa) = (&b["poses"]["target"], &a["poses"]["target"]);
        for k in ["x", "y", "z"] {
            assert_eq!(pb[k], pa[k], "{k}");
        }
        let (qb, qa) = (quat(pb), quat(pa));
        let rel = mul(qa, [qb[0], -qb[1], -qb[2], -qb[3]]);
        let turned = rotate(rel, u);
        assert!(
            (0..3).all(|i| (turned[i] - w[i]).abs() < 1e-9),
            "{turned:?} should be {w:?}"
        );
    }
}

fn approaches_of(n: &Node, part: &str, out: &mut Vec<String>) {
    n.walk(&mut |x| {
        let get = |k: &str| x.attrs.iter().find(|(p, _)| p == k).map(|(_, v)| v.clone());
        if x.id == "SubTree"
            && get("part").as_deref() == Some(part)
            && let Some(a) = get("approach")
        {
            out.push(a.to_string());
        }
    });
}

#[test]
fn the_trees_motion_nodes_carry_the_regrounded_approach() {
    let path = mission("paper-example.yaml");
    let trees = [Vec::new(), vec!["a0".to_string()]].map(|done| {
        let p = workspace()
            .pipeline(MissionSource::File(&path), &done)
            .expect("pipeline");
        synthesize(&p.task_plan, &p.policy).expect("tree")
    });
    let approach = |doc: &asmkb::bt::BehaviorTreeDoc| {
        let main = doc.trees.iter().find(|t| t.id == doc.main_tree).unwrap();
        let mut out = Vec::new();
        approaches_of(&main.root, "pB", &mut out);
        out.sort();
        out.dedup();
        out
    };
    assert_eq!(approach(&trees[0]), ["-z"]);
    assert_eq!(approach(&trees[1]), ["+z"]);
    // inside the lifted skill trees the motion leaves read the port (a placement's
    // transport has no approach: the KB gives approaches to attachments only)
    let mut leaves = 0;
    for t in &trees[1].trees {
        t.root.walk(&mut |x| {
            if ["Transport", "AlignToFeature", "Screw"].contains(&x.id.as_str())
                && x.attrs
                    .iter()
                    .any(|(k, v)| k == "approach" && v == "{approach}")
            {
                leaves += 1;
            }
        });
    }
    assert!(leaves >= 3);
}
