//! Mates through the binary: the features each attachment joins, chosen by the rules'
//! candidates and the capacity matching, the target features of the task plan, and the
//! diagnostics of the assemblies that cannot be built (fixtures in tests/fixtures/mates).

use std::process::Output;

use serde_json::Value;

mod common;
use common::asmkb;

const PARTS: &str = "tests/fixtures/mates/parts.ttl";

fn fixture(name: &str) -> String {
    format!("tests/fixtures/mates/{name}.yaml")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `asmkb mates --json` of a fixture: attachment id -> [(moving, passive, kind, fit)].
fn mates(extra: &[&str], name: &str) -> (Value, Output) {
    let m = fixture(name);
    let mut args = vec!["mates", "--json", "--kb", PARTS];
    args.extend_from_slice(extra);
    args.push(&m);
    let o = asmkb(&args);
    let v: Value = serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("{name}: {e}: {}{}", stdout(&o), stderr(&o)));
    (v, o)
}

fn pairs(v: &Value, id: &str) -> Vec<(String, String, String, String)> {
    let att = v["attachments"]
        .as_array()
        .unwrap()
        .iter()
        .find(|a| a["id"] == id)
        .unwrap_or_else(|| panic!("no attachment {id}: {v}"));
    att["mates"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| {
            (
                m["moving"].as_str().unwrap().to_string(),
                m["passive"].as_str().unwrap().to_string(),
                m["kind"].as_str().unwrap().to_string(),
                m["fit"].as_str().unwrap().to_string(),
            )
        })
        .collect()
}

fn p(m: &str, pa: &str, k: &str, f: &str) -> (String, String, String, String) {
    (m.into(), pa.into(), k.into(), f.into())
}

/// The `check --json` diagnostics: (code, message, line) of each.
fn check_diags(extra: &[&str], name: &str) -> (Vec<(String, String, u64)>, Output) {
    let m = fixture(name);
    let mut args = vec!["check", "--json", "--kb", PARTS];
    args.extend_from_slice(extra);
    args.push(&m);
    let o = asmkb(&args);
    let v: Value =
        serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{e}: {}", stdout(&o)));
    let d = v["diagnostics"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| {
            (
                d["code"].as_str().unwrap_or_default().to_string(),
                format!(
                    "{} hint: {}",
                    d["message"].as_str().unwrap_or_default(),
                    d["hint"].as_str().unwrap_or_default()
                ),
                d["line"].as_u64().unwrap_or(0),
            )
        })
        .collect();
    (d, o)
}

#[test]
fn each_peg_goes_into_the_hole_of_its_diameter() {
    // the first hole by IRI is the 12 mm one: choosing by IRI would send every peg there
    let (v, o) = mates(&[], "board-pegs");
    assert!(o.status.success(), "{}", stderr(&o));
    for (a, d) in [("a12", "12"), ("a4", "4"), ("a6", "6"), ("a8", "8")] {
        assert_eq!(
            pairs(&v, a),
            [p(
                &format!("p{d}/peg-{d}-body"),
                &format!("board/task-board-hole-{d}"),
                "pegInHole",
                "clearanceFit"
            )],
            "{a}"
        );
    }
}

#[test]
fn the_task_plan_targets_each_mates_hole() {
    let m = fixture("board-pegs");
    let o = asmkb(&["plan", "--tasks", "--json", "--kb", PARTS, &m]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    // every motion of peg pN binds ?feature to the board's hole N
    let mut seen = 0;
    let text = v.to_string();
    for d in ["12", "4", "6", "8"] {
        assert!(
            text.contains(&format!("task-board-hole-{d}")),
            "hole {d} is no motion's target: {text}"
        );
    }
    fn walk(v: &Value, seen: &mut usize) {
        match v {
            Value::Object(o) => {
                if let (Some(Value::String(part)), Some(Value::String(f))) =
                    (o.get("part"), o.get("feature"))
                {
                    let d = part.trim_start_matches('p');
                    assert_eq!(f, &format!("task-board-hole-{d}"), "{o:?}");
                    *seen += 1;
                }
                o.values().for_each(|x| walk(x, seen));
            }
            Value::Array(a) => a.iter().for_each(|x| walk(x, seen)),
            _ => {}
        }
    }
    walk(&v, &mut seen);
    assert!(seen >= 4, "no motion bound part and feature: {text}");
}

#[test]
fn two_identical_shafts_get_one_bore_each() {
    let (v, o) = mates(&[], "twin-shafts");
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        pairs(&v, "in1"),
        [p(
            "s1/shaft-10-body",
            "plate/twin-plate-bore-a",
            "pegInHole",
            "clearanceFit"
        )]
    );
    assert_eq!(
        pairs(&v, "in2"),
        [p(
            "s2/shaft-10-body",
            "plate/twin-plate-bore-b",
            "pegInHole",
            "clearanceFit"
        )]
    );
}

#[test]
fn a_third_shaft_for_two_bores_is_refused_naming_the_holders() {
    let (d, o) = check_diags(&[], "three-shafts");
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(d.len(), 1, "{d:?}");
    let (code, msg, line) = &d[0];
    assert_eq!(code, "mate-taken");
    assert_eq!(*line, 11);
    assert!(
        msg.contains("`in3`") && msg.contains("`in1`") && msg.contains("`in2`"),
        "{msg}"
    );
    // plan, bt and run refuse it the same way
    let m = fixture("three-shafts");
    for cmd in ["plan", "bt", "run"] {
        let o = asmkb(&[cmd, "--kb", PARTS, &m]);
        assert_eq!(o.status.code(), Some(1), "{cmd}");
        assert!(
            stderr(&o).contains("error[mate-taken]"),
            "{cmd}: {}",
            stderr(&o)
        );
    }
}

#[test]
fn a_peg_too_large_for_the_hole_is_refused_with_the_hole_that_would_fit() {
    let (d, o) = check_diags(&[], "peg-too-large");
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(d.len(), 1, "{d:?}");
    let (code, msg, line) = &d[0];
    assert_eq!(code, "no-mate");
    assert_eq!(*line, 8);
    assert!(msg.contains("`peg-12-body` Ø12"), "{msg}");
    assert!(msg.contains("`small-board-hole-8` Ø8"), "{msg}");
    assert!(msg.contains("at least as large as the peg"), "{msg}");
    // the hint names the other board's 12 mm hole
    assert!(msg.contains("task-board-hole-12"), "{msg}");
    assert!(msg.contains("of `other`"), "{msg}");
}

#[test]
fn threads_mate_by_diameter_and_pitch() {
    let (v, o) = mates(&[], "threads");
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        pairs(&v, "on"),
        [p(
            "nut/nut-m8-thread",
            "bolt/bolt-m8-thread",
            "nutOntoThread",
            "threadFit"
        )]
    );
    let (d, o) = check_diags(&[], "nut-on-smaller-bolt");
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(d[0].0, "no-mate", "{d:?}");
    assert!(d[0].1.contains("same nominal diameter"), "{d:?}");
    assert!(
        d[0].1.contains("M8x1.25") && d[0].1.contains("M6x1"),
        "{d:?}"
    );
    let (d, o) = check_diags(&[], "fine-nut-on-coarse-bolt");
    assert_eq!(o.status.code(), Some(1));
    assert!(d[0].1.contains("same pitch"), "{d:?}");
    let (d, o) = check_diags(&[], "nut-without-bolt");
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(d[0].0, "no-mate", "{d:?}");
    assert!(d[0].1.contains("`plate` (twin-plate)"), "{d:?}");
}

#[test]
fn a_stepped_shaft_presses_one_end_and_slides_on_the_other() {
    let (v, o) = mates(&[], "stepped-shaft");
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        pairs(&v, "press"),
        [p(
            "shaft/stepped-shaft-press-end",
            "hub/hub-bore",
            "pegInHole",
            "interferenceFit"
        )]
    );
    assert_eq!(
        pairs(&v, "seat"),
        [p(
            "bearing/ring-bearing-bore",
            "shaft/stepped-shaft-seat",
            "holeOntoPeg",
            "clearanceFit"
        )]
    );
    // the press fit takes the press, the clearance fit the plain insertion
    let m = fixture("stepped-shaft");
    let o = asmkb(&["skills", "--kb", PARTS, &m]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    let line = |a: &str| {
        out.lines()
            .find(|l| l.starts_with(&format!("{a}:")))
            .unwrap()
            .to_string()
    };
    assert!(line("press").contains("asm:pressInsert"), "{out}");
    assert!(
        !line("press").contains("asm:insert,") && !line("press").ends_with("asm:insert"),
        "{out}"
    );
    assert!(
        line("seat").contains("asm:insert") && !line("seat").contains("pressInsert"),
        "{out}"
    );
    let o = asmkb(&["plan", "--tasks", "--kb", PARTS, &m]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("pressInsert"), "{}", stdout(&o));
}

#[test]
fn a_gear_goes_onto_a_shaft_tip_and_bore_only_parts_admit_insertion() {
    let (v, o) = mates(&[], "gear-on-tip");
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        pairs(&v, "gear_on"),
        [p(
            "gear/gear-6-bore",
            "motor/small-motor-tip",
            "holeOntoPeg",
            "clearanceFit"
        )]
    );
    let m = fixture("gear-on-tip");
    let o = asmkb(&["plan", "--tasks", "--kb", PARTS, &m]);
    assert!(o.status.success(), "{}", stderr(&o));
    for t in ["gear-6", "collar-6"] {
        let o = asmkb(&["skills", "--kb", PARTS, "--part-type", t]);
        assert!(o.status.success(), "{}", stderr(&o));
        assert!(stdout(&o).contains("asm:insert"), "{t}: {}", stdout(&o));
    }
}

#[test]
fn declared_mates_are_checked_not_chosen() {
    let (v, o) = mates(&[], "declared-mates");
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        pairs(&v, "a4"),
        [p(
            "p4/peg-4-body",
            "board/task-board-hole-4",
            "pegInHole",
            "clearanceFit"
        )]
    );
    let (d, o) = check_diags(&[], "declared-mate-wrong");
    assert_eq!(o.status.code(), Some(1));
    let codes: Vec<(&str, u64)> = d.iter().map(|(c, _, l)| (c.as_str(), *l)).collect();
    assert_eq!(
        codes,
        [("mate-rejected", 8), ("unknown-feature", 9)],
        "{d:?}"
    );
    assert!(d[0].1.contains("sit loose"), "{d:?}");
    assert!(
        d[1].1.contains("task-board-hole-8"),
        "the hint lists the features: {d:?}"
    );
}

#[test]
fn a_declared_type_the_features_contradict_is_refused_with_the_implied_type() {
    let (d, o) = check_diags(&[], "type-contradicted");
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(d.len(), 1, "{d:?}");
    assert_eq!(d[0].0, "type-contradicted");
    assert_eq!(d[0].2, 7);
    assert!(d[0].1.contains("`type: cylindrical-insertion`"), "{d:?}");
}

#[test]
fn a_new_category_with_its_own_mate_rule_needs_no_code() {
    let m = fixture("connector");
    let args = [
        "--kb",
        "tests/fixtures/mates/connector.ttl",
        "--rules",
        "tests/fixtures/mates/connector.dl",
    ];
    let mut a = vec!["mates", "--json"];
    a.extend_from_slice(&args);
    a.push(&m);
    let o = asmkb(&a);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        pairs(&v, "plug_in"),
        [p(
            "cable/usb-plug-plug",
            "board/board-5-pin-b-socket4",
            "plugInSocket",
            "clearanceFit"
        )]
    );
    let att = &v["attachments"][0];
    assert_eq!(att["type"], "plugging");
    let mut a = vec!["plan", "--tasks", "--json"];
    a.extend_from_slice(&args);
    a.push(&m);
    let o = asmkb(&a);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("board-5-pin-b-socket4"),
        "{}",
        stdout(&o)
    );
}

#[test]
fn the_examples_keep_their_mates_and_each_screw_its_own_holes() {
    let o = asmkb(&["mates", "--json", "examples/wrs2020-belt-drive.yaml"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    // the six motor screws: six different clearance holes and six different tapped holes
    let mut through = Vec::new();
    let mut tapped = Vec::new();
    for i in 1..=6 {
        let ms = pairs(&v, &format!("motor_screw{i}"));
        assert_eq!(ms.len(), 2, "{ms:?}");
        through.push(ms[0].1.clone());
        tapped.push(ms[1].1.clone());
        assert_eq!(ms[1].2, "threadInHole");
    }
    through.sort();
    through.dedup();
    tapped.sort();
    tapped.dedup();
    assert_eq!((through.len(), tapped.len()), (6, 6));
    // the belt lies in the three pulleys' grooves
    assert_eq!(pairs(&v, "belt_on_pulleys").len(), 3);
    let o = asmkb(&["mates", "--json", "examples/paper-example.yaml"]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn an_undone_part_is_detected_and_carried_again() {
    // the motor pulley was put on out of order: the replan undoes it (extraction, put
    // back at its station), and the later re-attachment detects and grasps it there
    // instead of regrasping it in place
    let o = asmkb(&[
        "plan",
        "examples/wrs2020-belt-drive.yaml",
        "--done",
        "motor_pulley_on_shaft",
        "--tasks",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    let prims = v["primitives"].as_array().unwrap();
    let of_part = |name: &str| -> Vec<usize> {
        prims
            .iter()
            .enumerate()
            .filter(|(_, p)| p["name"] == name && p["params"]["part"] == "motor_pulley")
            .map(|(i, _)| i)
            .collect()
    };
    let put_back = of_part("putBack");
    assert_eq!(put_back.len(), 1, "{put_back:?}");
    let detects = of_part("detectObject");
    assert!(
        detects.iter().any(|&d| d > put_back[0]),
        "no detection after the put-back: {detects:?}"
    );
    assert!(of_part("regraspInPlace").is_empty());
}
