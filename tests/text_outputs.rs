//! Human-readable outputs: counts with their plurals right ("1 tick", "1 attachment"),
//! and `plan --tasks` without overlong lines or empty fields.

mod common;
use common::asmkb;

fn stdout(args: &[&str]) -> String {
    let o = asmkb(args);
    assert!(
        !String::from_utf8_lossy(&o.stderr).contains("panicked"),
        "{args:?}"
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn counts_of_one_are_singular() {
    let out = stdout(&["run", "examples/paper-example.yaml", "--inject", "jammed"]);
    assert!(out.contains("after 1 tick, "), "{out}");
    assert!(out.contains("0 attachments done"), "{out}");
    let out = stdout(&[
        "check",
        "--kb",
        "tests/fixtures/kb/taper-pin.ttl",
        "tests/fixtures/kb/taper-pin-mission.yaml",
    ]);
    assert!(
        out.contains(": 2 parts, 1 attachment, 0 blocked-by relations, 0 stability groups"),
        "{out}"
    );
    let out = stdout(&["run", "examples/paper-example.yaml"]);
    assert!(out.contains("3 attachments done"), "{out}");
    for (text, args) in [
        (&out, "run"),
        (&stdout(&["check", "examples/paper-example.yaml"]), "check"),
        (&stdout(&["demo"]), "demo"),
    ] {
        for bad in [
            " 1 ticks",
            " 1 attachments",
            " 1 actions",
            " 1 steps",
            " 1 levels",
            " 1 trees",
            " 1 files",
            " 1 rules",
        ] {
            assert!(!text.contains(bad), "{args}: `{bad}` in {text}");
        }
    }
}

#[test]
fn task_plans_have_short_lines_and_no_empty_fields() {
    for m in ["paper-example", "wrs2020-belt-drive"] {
        let out = stdout(&["plan", &format!("examples/{m}.yaml"), "--tasks"]);
        assert!(out.starts_with("mission plan: "), "{m}: {out}");
        assert!(out.contains("plan valid"), "{m}");
        for (i, line) in out.lines().enumerate() {
            assert!(
                line.chars().count() <= 200,
                "{m}: line {} has {} characters",
                i + 1,
                line.chars().count()
            );
            assert!(
                line.trim_end() == line,
                "{m}: line {} ends in a blank: `{line}`",
                i + 1
            );
            assert!(!line.ends_with(" arm"), "{m}: line {}: `{line}`", i + 1);
        }
        // the primitive no arm performs says no arm
        assert!(out.contains("verifyPost(attachment="), "{m}");
        assert!(
            out.lines()
                .filter(|l| l.contains("verifyPost("))
                .all(|l| !l.contains(" arm")),
            "{m}"
        );
    }
}
