//! Derived and declared blocked-by relations merged for the mission planner: the
//! `placement:` key of missions, the warnings where derived and declared disagree, the
//! derived relations as must-precede links (with the cast as origin), the `geometry` and
//! `check` commands, and missions without placements planning as before.

use std::collections::BTreeSet;
use std::path::PathBuf;

use asmkb::mission::{MissionError, Placement, parse_mission};
use serde_json::Value;

mod common;
use common::{asmkb, home};

fn fixture(name: &str) -> String {
    format!("tests/fixtures/geometry/{name}")
}

fn stdout(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stdout).to_string()
}

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

fn warnings(text: &str) -> Vec<&str> {
    text.lines().filter(|l| l.contains(": warning[")).collect()
}

/// Line and column (1-based) of the first `needle` in `file`.
fn at(file: &str, needle: &str) -> (usize, usize) {
    let text = std::fs::read_to_string(home().join(file)).unwrap();
    for (i, line) in text.lines().enumerate() {
        if let Some(c) = line.find(needle) {
            return (i + 1, line[..c].chars().count() + 1);
        }
    }
    panic!("`{needle}` not in {file}")
}

// ---------------------------------------------------------------------------------------
// The placement key

#[test]
fn placement_key_parses_in_both_forms() {
    let text = "name: t\nparts:\n  pA: {type: plain-tile, placement: {x: 1, y: -2.5, z: 10, qx: 0, qy: 0, qz: 0.6, qw: 0.8}}\n  pB: screw0\n  pC:\n    type: tile-with-hole\n    placement: {z: 5}\n  pD: tile-with-hole\nattachments:\n  a0: pA, pC\n  a1: pB, pD\nplacements:\n  pB: {x: 25, y: 25, z: 10}\n";
    let m = parse_mission("t.yaml", text).unwrap();
    let get = |id: &str| {
        m.parts
            .iter()
            .find(|p| p.id.value == id)
            .unwrap()
            .placement
            .clone()
    };
    let a = get("pA").expect("pA is placed");
    assert_eq!(a.values(), [1.0, -2.5, 10.0, 0.0, 0.0, 0.6, 0.8]);
    let line3 = text.lines().nth(2).unwrap();
    let col = |needle: &str| line3.find(needle).unwrap() + 1;
    assert_eq!((a.loc.line, a.loc.column), (3, col("{x: 1")));
    let z = a.components.iter().find(|(k, _)| *k == "z").unwrap();
    assert_eq!((z.1.loc.line, z.1.loc.column), (3, col("z: 10") + 3));
    // omitted components: 0, and the identity rotation
    assert_eq!(
        get("pC").unwrap().values(),
        [0.0, 0.0, 5.0, 0.0, 0.0, 0.0, 1.0]
    );
    assert_eq!(get("pC").unwrap().loc.line, 7);
    // the `placements:` section
    let b = get("pB").unwrap();
    assert_eq!(b.values()[..3], [25.0, 25.0, 10.0]);
    assert_eq!(b.loc.line, 13);
    assert!(get("pD").is_none());
    // the short form still reads as before
    assert_eq!(m.parts[1].part_type.value, "screw0");
    assert_eq!(Placement::KEYS.len(), 7);
}

#[test]
fn each_bad_placement_gives_its_located_error() {
    let file = fixture("bad-placements.yaml");
    let text = std::fs::read_to_string(home().join(&file)).unwrap();
    let errs = parse_mission(&file, &text).unwrap_err();
    let find = |code: &str, needle: &str| -> &MissionError {
        errs.iter()
            .find(|e| {
                asmkb::diag::Diagnostic::from(*e).code == code && e.to_string().contains(needle)
            })
            .unwrap_or_else(|| panic!("no {code} about {needle}: {errs:#?}"))
    };
    let loc = |e: &MissionError| (e.location().line, e.location().column);
    let hint = |e: &MissionError| asmkb::diag::Diagnostic::from(e).hint.unwrap_or_default();

    let e = find(
        "bad-placement",
        "`x` of the placement of `pA` is not a number: `ten`",
    );
    assert_eq!(loc(e), at(&file, "ten"));
    assert!(hint(e).contains("number of millimetres"), "{}", hint(e));

    let e = find("bad-placement", "not a unit quaternion");
    assert!(e.to_string().contains("`pB`"), "{e}");
    assert_eq!(loc(e), at(&file, "0.5"));
    assert!(
        hint(e).contains("qz: 0.7071068, qw: 0.7071068"),
        "{}",
        hint(e)
    );

    let e = find("unknown-key", "`rx`");
    assert_eq!(loc(e), at(&file, "rx"));
    assert!(hint(e).contains("known keys"), "{}", hint(e));

    let e = find("bad-placement", "the placement of `pD` must be a map");
    let (l, c) = at(&file, "placement: 10");
    assert_eq!(loc(e), (l, c + "placement: ".len()));
    assert!(hint(e).contains("{x: 0, y: 0, z: 10"), "{}", hint(e));

    let e = find("bad-placement", "part `pE` is placed twice");
    assert!(hint(e).contains("one placement per part"), "{}", hint(e));
    assert_eq!(loc(e), at(&file, "pE: {z: 1}"));
    assert!(e.to_string().contains("bad-placements.yaml:7:"), "{e}");

    let e = find("unknown-part", "`pF`");
    assert_eq!(loc(e), at(&file, "pF"));

    assert_eq!(errs.len(), 6, "{errs:#?}");

    // a translation beyond 1 km is refused too (parry works in f32)
    let far = "parts:\n  pA: {type: plain-tile, placement: {x: 1e9}}\n  pB: screw0\nattachments:\n  a0: pA, pB\n";
    let errs = parse_mission("far.yaml", far).unwrap_err();
    assert_eq!(errs.len(), 1, "{errs:#?}");
    assert!(
        errs[0].to_string().contains("beyond the limit"),
        "{}",
        errs[0]
    );
    assert_eq!(errs[0].location().line, 2);

    // through the binary: every error at once, each with file:line:column and a hint
    let o = asmkb(&["check", &file]);
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    let (l, c) = at(&file, "ten");
    assert!(
        err.contains(&format!("{file}:{l}:{c}: error[bad-placement]")),
        "{err}"
    );
    assert!(err.contains("6 errors found"), "{err}");
    assert_eq!(err.matches("  hint: ").count(), 6, "{err}");
}

// ---------------------------------------------------------------------------------------
// Disagreement

#[test]
fn declared_order_contradicting_geometry_is_warned_naming_both_origins() {
    let file = fixture("order-conflict.yaml");
    let o = asmkb(&["check", &file]);
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    let w = warnings(&err);
    let conflicts: Vec<&&str> = w
        .iter()
        .filter(|l| l.contains("warning[geometry-order-conflict]"))
        .collect();
    assert_eq!(conflicts.len(), 2, "{err}");
    let (l, c) = at(&file, "a0: pB");
    let declared_at = format!("{file}:{l}:{}", c + 4);
    for (line, a) in conflicts.iter().zip(["a1", "a2"]) {
        // located at the declared relation, naming it and the cast
        assert!(
            line.starts_with(&format!("{declared_at}: warning")),
            "{line}"
        );
        assert!(
            line.contains(&format!("geometry derives `{a}` blocked-by `pA` (geometry: cast of pB (kb:screw0: cylinder radius 1.5 height 10 at kb/shapes.ttl:")),
            "{line}"
        );
        assert!(
            line.contains("along -z into its placement hits pA"),
            "{line}"
        );
        assert!(
            line.contains(&format!("placed at {file}:{}:", at(&file, "pB: {type").0)),
            "{line}"
        );
        assert!(
            line.contains(&format!("`a0` blocked-by `pB` (written at {declared_at})")),
            "{line}"
        );
    }
    // the declared relation itself is not confirmed either: A comes down onto B's top
    assert!(
        w.iter()
            .any(|l| l.contains("warning[geometry-blocked-by-unconfirmed]")
                && l.contains("`a0` blocked-by `pB` is declared at")),
        "{err}"
    );

    // The planner uses both, so the plan has a cycle naming where each link came from.
    let o = asmkb(&["plan", &file]);
    assert_eq!(o.status.code(), Some(1), "{}", stdout(&o));
    let err = stderr(&o);
    assert!(err.contains("error[precedence-cycle]"), "{err}");
    assert!(
        err.contains(&format!("a0 blocked-by pB (written at {declared_at})")),
        "{err}"
    );
    assert!(
        err.contains("blocked-by pA (written at geometry: cast of pB"),
        "{err}"
    );
    assert!(!warnings(&err).is_empty(), "plan warns too: {err}");
}

#[test]
fn a_derived_relation_not_declared_orders_the_plan() {
    let file = fixture("undeclared.yaml");
    let o = asmkb(&["plan", &file, "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    let w: Vec<&str> = warnings(&err);
    assert_eq!(w.len(), 2, "{err}");
    for (line, a) in w.iter().zip(["a1", "a2"]) {
        let (l, c) = at(&file, &format!("{a}: pB"));
        assert!(
            line.starts_with(&format!(
                "{file}:{l}:{c}: warning[geometry-blocked-by-undeclared]"
            )),
            "{line}"
        );
        assert!(
            line.contains(&format!(
                "geometry derives `{a}` blocked-by `pA` (geometry: cast of pB"
            )),
            "{line}"
        );
        assert!(
            line.contains(&format!("the planner now orders `{a}` before `a0`")),
            "{line}"
        );
    }
    // must-precede honoured: the screw's step before the tile's
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    let order: Vec<Vec<String>> = v["steps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            s["attachments"]
                .as_array()
                .unwrap()
                .iter()
                .map(|a| a.as_str().unwrap().to_string())
                .collect()
        })
        .filter(|a: &Vec<String>| !a.is_empty())
        .collect();
    assert_eq!(order, [vec!["a1", "a2"], vec!["a0"]], "{v}");
    let text = stdout(&asmkb(&["plan", &file]));
    assert_eq!(text.lines().next(), Some("[0] pC+pD -> [0] +pB -> [0] +pA"));

    // Without the placements, nothing orders them: A goes first.
    let dir = tempfile::tempdir().unwrap();
    let bare = std::fs::read_to_string(home().join(&file)).unwrap();
    let bare = &bare[..bare.find("placements:").unwrap()];
    let path: PathBuf = dir.path().join("bare.yaml");
    std::fs::write(&path, bare).unwrap();
    let o = asmkb(&["plan", path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(warnings(&stderr(&o)).is_empty(), "{}", stderr(&o));
    assert_ne!(
        stdout(&o).lines().next(),
        Some("[0] pC+pD -> [0] +pB -> [0] +pA")
    );

    // The derived link's origin is the cast: explanations cite it.
    let o = asmkb(&["explain", "asm:mustPrecede(m:a1, m:a0)", "--mission", &file]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(
        text.contains("[derived-blocked-by-precedes] rules/geometry.dl"),
        "{text}"
    );
    assert!(
        text.contains("asm:derivedBlockedBy(m:a1, m:pA)    (fact, geometry: cast of pB"),
        "{text}"
    );
}

#[test]
fn the_bundled_examples_derive_what_they_declare_without_warnings() {
    for m in [
        "examples/paper-example.yaml",
        "examples/wrs2020-belt-drive.yaml",
    ] {
        for cmd in ["check", "plan"] {
            let o = asmkb(&[cmd, m]);
            assert!(o.status.success(), "{cmd} {m}: {}", stderr(&o));
            assert!(!stderr(&o).contains("warning"), "{cmd} {m}: {}", stderr(&o));
        }
    }
    let v = geometry_json("examples/paper-example.yaml");
    let pairs: Vec<(&str, &str, bool)> = v["blocked_by"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| {
            (
                b["attachment"].as_str().unwrap(),
                b["part"].as_str().unwrap(),
                b["declared"].as_bool().unwrap(),
            )
        })
        .collect();
    assert_eq!(pairs, [("a1", "pA", true), ("a2", "pA", true)]);
    assert_eq!(v["ungrounded"], serde_json::json!([]));
    assert_eq!(v["diagnostics"], serde_json::json!([]));
}

// ---------------------------------------------------------------------------------------
// The commands

fn geometry_json(mission: &str) -> Value {
    let o = asmkb(&["geometry", mission, "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_slice(&o.stdout).expect("JSON")
}

fn keys(v: &Value) -> BTreeSet<&str> {
    v.as_object()
        .unwrap_or_else(|| panic!("not an object: {v}"))
        .keys()
        .map(String::as_str)
        .collect()
}

fn set<'a>(k: &[&'a str]) -> BTreeSet<&'a str> {
    k.iter().copied().collect()
}

#[test]
fn geometry_json_has_stable_keys() {
    let v = geometry_json(&fixture("order-conflict.yaml"));
    assert_eq!(
        keys(&v),
        set(&[
            "mission",
            "features",
            "fits",
            "casts",
            "blocked_by",
            "ungrounded",
            "diagnostics"
        ])
    );
    assert_eq!(v["mission"], "order-conflict");
    let casts = v["casts"].as_array().unwrap();
    assert_eq!(casts.len(), 5);
    for c in casts {
        assert_eq!(
            keys(c),
            set(&[
                "attachment",
                "moving",
                "direction",
                "approach",
                "blockers",
                "mates",
                "computation"
            ])
        );
    }
    let b = &v["blocked_by"][0];
    assert_eq!(
        keys(b),
        set(&[
            "attachment",
            "part",
            "moving",
            "approach",
            "declared",
            "computation"
        ])
    );
    assert_eq!(
        (
            &b["attachment"],
            &b["part"],
            &b["moving"],
            &b["approach"],
            &b["declared"]
        ),
        (
            &Value::from("a1"),
            &Value::from("pA"),
            &Value::from("pB"),
            &Value::from("-z"),
            &Value::from(false)
        )
    );
    let d = &v["diagnostics"].as_array().unwrap();
    assert!(!d.is_empty());
    assert!(
        d.iter()
            .any(|d| d["code"] == "geometry-order-conflict" && d["severity"] == "warning"),
        "{d:?}"
    );
    // a mission without placements: nothing cast, everything ungrounded
    let v = geometry_json(&fixture("listing-1.yaml"));
    assert_eq!(v["casts"], serde_json::json!([]));
    assert_eq!(v["blocked_by"], serde_json::json!([]));
    assert_eq!(v["ungrounded"], serde_json::json!(["pA", "pB", "pC", "pD"]));
}

#[test]
fn check_reports_a_bad_shape_with_its_line() {
    let kb = fixture("bad-shapes.ttl");
    let o = asmkb(&["check", "--kb", &kb, "examples/paper-example.yaml"]);
    assert_eq!(o.status.code(), Some(1), "{}", stdout(&o));
    let err = stderr(&o);
    let (l, _) = at(&kb, "asm:radius -1.5");
    assert!(err.contains(&format!(":{l}:")), "{err}");
    assert!(err.contains("error[bad-shape]"), "{err}");
    assert!(
        err.contains("radius of the cylinder must be a positive number"),
        "{err}"
    );
    assert!(err.contains("the cuboid has no asm:height"), "{err}");
    assert!(err.contains("hint: give every dimension"), "{err}");
}

#[test]
fn missions_without_placements_plan_as_before() {
    let file = fixture("listing-1.yaml");
    let o = asmkb(&["check", &file]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).is_empty(), "{}", stderr(&o));
    let placed = asmkb(&["plan", "examples/paper-example.yaml", "--json"]);
    let bare = asmkb(&["plan", &file, "--json"]);
    assert!(stderr(&bare).is_empty(), "{}", stderr(&bare));
    let (p, b): (Value, Value) = (
        serde_json::from_slice(&placed.stdout).unwrap(),
        serde_json::from_slice(&bare.stdout).unwrap(),
    );
    // the same plan, and the declared relations keep their place in the file
    assert_eq!(p["steps"], b["steps"]);
    assert_eq!(p["levels"], b["levels"]);
    let o = asmkb(&[
        "infer",
        "--mission",
        &file,
        "--print",
        "asm:derivedBlockedBy",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        !stdout(&o).contains("derivedBlockedBy(m:"),
        "{}",
        stdout(&o)
    );
    // the contingency's blocking relation is still the declared one, at its line
    for m in [file.as_str(), "examples/paper-example.yaml"] {
        let o = asmkb(&["plan", m, "--done", "a0", "--json"]);
        assert!(o.status.success(), "{}", stderr(&o));
        let v: Value = serde_json::from_slice(&o.stdout).unwrap();
        let (l, c) = at(m, "a1: pA");
        assert_eq!(
            v["contingency"]["blocks"][0]["at"],
            format!("{m}:{l}:{}", c + 4),
            "{v}"
        );
    }
}
