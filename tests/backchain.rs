//! Issue #22 item 4: the preconditions of a fasten get achievers in the synthesized tree
//! by backchaining (PPA: a condition `C` becomes `Fallback(C, achiever whose
//! postcondition is C)`), found from the KB's primitive postconditions, so that a wrong
//! configuration is repaired inside the tree, without the engine re-ticking or
//! replanning.

use std::collections::{BTreeMap, BTreeSet};
use std::process::Command;

use asmkb::bt::synth::{action_id, condition_id};
use asmkb::bt::{Node, read_xml};

mod contingency_support;
use contingency_support::{home, root};

fn asmkb(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_asmkb"))
        .args(args)
        .arg("--home")
        .arg(home())
        .current_dir(root())
        .output()
        .expect("run asmkb");
    assert!(
        out.status.code().is_some_and(|c| c <= 1),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// `(subject local name, value)` rows of a two-column SELECT, as CSV.
fn rows(query: &str) -> Vec<(String, String)> {
    let out = asmkb(&["query", "--format", "csv", query]);
    let text = String::from_utf8(out.stdout).unwrap();
    text.lines()
        .skip(1)
        .filter_map(|l| {
            let (s, v) = l.split_once(',')?;
            let s = s.rsplit(['#', '/']).next()?.to_string();
            Some((s, v.trim_matches('"').to_string()))
        })
        .collect()
}

/// The predicate of a condition string (`in-hand(?part, ?arm)` -> `in-hand`).
fn predicate(c: &str) -> &str {
    c.split('(').next().unwrap().trim().trim_start_matches('!')
}

/// Calls `f(parent, index)` for every node with a parent.
fn each_child<'a>(n: &'a Node, f: &mut impl FnMut(&'a Node, usize)) {
    for (i, c) in n.children.iter().enumerate() {
        f(n, i);
        each_child(c, f);
    }
}

fn contains_action(n: &Node, ids: &BTreeSet<String>) -> bool {
    let mut found = false;
    n.walk(&mut |x| found |= x.children.is_empty() && ids.contains(x.id.as_str()));
    found
}

#[test]
fn fasten_preconditions_have_achievers_from_the_kbs_postconditions() {
    // the fasten primitives and their preconditions, and the achievers of each
    // predicate (the primitives whose postcondition it is), all read from the KB
    let mut pre: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for (p, c) in rows(
        "SELECT ?p ?c WHERE { ?p a asm:SkillPrimitive ; asm:primitiveOf asm:fasten ; asm:precondition ?c }",
    ) {
        pre.entry(action_id(&p)).or_default().push(c);
    }
    let mut achievers: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (p, c) in rows("SELECT ?p ?c WHERE { ?p a asm:SkillPrimitive ; asm:postcondition ?c }") {
        achievers
            .entry(predicate(&c).to_string())
            .or_default()
            .insert(action_id(&p));
    }
    assert!(pre.contains_key("Screw"), "{pre:?}");

    let out = asmkb(&["bt", "examples/wrs2020-belt-drive.yaml"]);
    let doc = read_xml(&String::from_utf8(out.stdout).unwrap()).expect("xml");
    let mut fastens = 0;
    let mut guarded = BTreeSet::new();
    for t in &doc.trees {
        each_child(&t.root, &mut |parent, i| {
            let n = &parent.children[i];
            let Some(conds) = pre.get(n.id.as_str()).filter(|_| n.children.is_empty()) else {
                return;
            };
            fastens += 1;
            // every precondition is a sibling before the action: Fallback(C, achiever)
            for c in conds {
                let pred = predicate(c);
                let cond = condition_id(pred);
                let ach = &achievers[pred];
                let ok = parent.children[..i].iter().any(|s| {
                    s.id == "Fallback"
                        && s.children.len() == 2
                        && s.children[0].id == cond
                        && contains_action(&s.children[1], ach)
                });
                assert!(
                    ok,
                    "tree {}: {} has no Fallback({cond}, one of {ach:?}) before it",
                    t.id, n.id
                );
                guarded.insert(cond);
            }
        });
    }
    assert!(
        fastens >= 3,
        "the WRS example fastens by several primitives"
    );
    for c in ["IsAligned", "IsInHand"] {
        assert!(guarded.contains(c), "{guarded:?}");
    }
    // the fasten skill instances sit in the repair's decorator, named after it
    let main = doc.trees.iter().find(|t| t.id == doc.main_tree).unwrap();
    let mut wrapped = 0;
    main.root.walk(&mut |n| {
        if n.id == "RetryUntilSuccessful"
            && n.attrs
                .iter()
                .any(|(k, v)| k == "name" && v == "replacePartSubgoal")
        {
            wrapped += 1;
            assert!(n.children[0].id == "SubTree", "{n:?}");
        }
    });
    assert!(wrapped > 0);
}

fn run_json(mission: &str, inject: &[&str]) -> serde_json::Value {
    let mut args = vec!["run", mission, "--json"];
    for i in inject {
        args.extend(["--inject", i]);
    }
    serde_json::from_slice(&asmkb(&args).stdout).expect("json")
}

#[test]
fn a_wrong_configuration_is_repaired_inside_the_tree() {
    for (mission, fault) in [
        ("examples/paper-example.yaml", "wrong-configuration@pC"),
        ("examples/wrs2020-belt-drive.yaml", "wrong-configuration"),
    ] {
        let nominal = run_json(mission, &[]);
        let v = run_json(mission, &[fault]);
        assert_eq!(v["status"], "SUCCESS", "{mission}: {v:#}");
        assert_eq!(v["world_violations"], serde_json::json!([]), "{mission}");
        assert_eq!(v["replans"], 0, "{mission}: no task or mission replan");
        let cs = v["contingencies"].as_array().unwrap();
        assert_eq!(cs.len(), 1, "{mission}: {v:#}");
        let c = &cs[0];
        assert_eq!(c["name"], "wrong-configuration");
        assert_eq!(c["repair"], "replacePartSubgoal");
        assert_eq!(c["rung"], 1);
        assert_eq!(c["outcome"], "recovered");
        // the tree repaired it: the engine applied nothing (before the achievers were in
        // the tree, the root failed and the engine re-ticked it, "repair steps
        // re-achieved, tree resumed")
        assert!(c["applied"].is_null(), "{mission}: {c:#}");
        // struck under the backchained achiever of the fasten's precondition
        let node = c["node"].as_str().unwrap();
        assert!(
            node.contains("/replacePartSubgoal/") && node.ends_with("/alignToFeature/IsAligned"),
            "{node}"
        );
        // exactly one more action than the nominal run: the achiever (re-aligning)
        assert_eq!(
            v["actions"].as_u64().unwrap(),
            nominal["actions"].as_u64().unwrap() + 1,
            "{mission}"
        );
    }
}
