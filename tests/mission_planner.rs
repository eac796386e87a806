//! The mission planner on the paper's example (nominal plan, the undo case, pi-hat, no
//! plan), on the WRS 2020 belt drive, and its errors.

use asmkb::diag::{Diagnostic, Location};
use asmkb::mission::{Direction, parse_mission};
use asmkb::mission_planner::{
    Attachment, BlockRelation, ContingencyOrder, EdgeReason, Group, KnowledgeAxis, MissionPlan,
    PlanError, PlanProblem, Precedence, StepKind, plan, replan, to_strings,
};
use serde_json::{Value, json};

const PAPER: &str = "examples/paper-example.yaml";

fn at(line: usize, column: usize) -> Location {
    Location::new(PAPER, line, column)
}

fn attachment(id: &str, parts: &[&str], kind: &str, line: usize) -> Attachment {
    let screwing = kind == "screwing";
    Attachment {
        id: id.into(),
        parts: parts.iter().map(|p| p.to_string()).collect(),
        kind: Some(kind.into()),
        reversible: screwing,
        undo: screwing.then(|| "unscrewing".to_string()),
        approach: None,
        alternative_approach: screwing.then_some(Direction::PosZ),
        loc: at(line, 3),
    }
}

pub fn precede(before: usize, after: usize, part: &str, line: usize) -> Precedence {
    Precedence {
        before,
        after,
        blocked: before,
        part: part.into(),
        loc: at(line, 5),
    }
}

/// The paper's example as the rules layer derives it.
pub fn paper() -> PlanProblem {
    PlanProblem {
        mission: "paper-example".into(),
        parts: ["pA", "pB", "pC", "pD"].map(String::from).to_vec(),
        attachments: vec![
            attachment("a0", &["pA", "pC"], "gluing", 12),
            attachment("a1", &["pB", "pC"], "screwing", 13),
            attachment("a2", &["pB", "pD"], "screwing", 14),
        ],
        must_precede: vec![precede(1, 0, "pA", 17), precede(2, 0, "pA", 18)],
        stability_groups: vec![],
        same_motion: vec![Group {
            members: vec![1, 2],
            loc: at(13, 3),
        }],
    }
}

/// The plan's JSON without the extra fields (`edges`, `text`, steps' `done`).
fn core_json(plan: &MissionPlan) -> Value {
    let mut v = plan.to_json();
    let obj = v.as_object_mut().unwrap();
    obj.remove("edges");
    obj.remove("text");
    for step in obj["steps"].as_array_mut().unwrap() {
        step.as_object_mut().unwrap().remove("done");
    }
    v
}

#[test]
fn paper_nominal_order_text_and_json() {
    let plan = plan(&paper()).unwrap();
    assert_eq!(plan.to_text(), "[0] pC+pD -> [0] +pB -> [0] +pA");
    let expected = json!({"mission": "paper-example",
     "steps": [{"index": 0, "kind": "place", "attachments": [], "parts": ["pC", "pD"], "subassembly": ["pC", "pD"]},
               {"index": 1, "kind": "attach", "attachments": ["a1", "a2"], "parts": ["pB", "pC", "pD"], "subassembly": ["pB", "pC", "pD"]},
               {"index": 2, "kind": "attach", "attachments": ["a0"], "parts": ["pA", "pC"], "subassembly": ["pA", "pB", "pC", "pD"]}],
     "levels": [[0], [1], [2]],
     "contingency": null});
    assert_eq!(core_json(&plan), expected);
    assert!(plan.steps.iter().all(|s| !s.done));
    assert_eq!(plan.to_json()["text"], "[0] pC+pD -> [0] +pB -> [0] +pA");
}

#[test]
fn paper_edges_carry_blocked_by_reasons() {
    let plan = plan(&paper()).unwrap();
    assert_eq!(plan.edges.len(), 2);
    assert_eq!((plan.edges[0].from, plan.edges[0].to), (0, 1));
    assert_eq!(plan.edges[0].reasons.as_slice(), [EdgeReason::Placement]);
    assert_eq!((plan.edges[1].from, plan.edges[1].to), (1, 2));
    let texts: Vec<String> = plan.edges[1].reasons.iter().map(|r| r.text()).collect();
    assert_eq!(texts, ["a1 blocked-by pA", "a2 blocked-by pA"]);
}

#[test]
fn paper_dot_and_svg() {
    let plan = plan(&paper()).unwrap();
    let dot = plan.to_dot();
    assert!(dot.starts_with("digraph \"paper-example\" {"), "{dot}");
    assert!(
        dot.contains("s1 [label=\"1: attach a1, a2\\nparts: pB, pC, pD\"]"),
        "{dot}"
    );
    assert!(
        dot.contains("s1 -> s2 [label=\"a1 blocked-by pA\\na2 blocked-by pA\""),
        "{dot}"
    );
    assert!(dot.contains("s0 -> s1 [label=\"placement\"]"), "{dot}");
    let svg = plan.to_svg().unwrap();
    assert!(svg.contains("<svg"), "{svg}");
    assert!(svg.contains("a1 blocked-by pA"), "{svg}");
    assert!(svg.contains(">parts: pB, pC, pD<"), "{svg}");
    assert!(!svg.contains("pB+pC+pD"), "{svg}");
}

#[test]
fn paper_undo_case_first_order_procedural() {
    // B screwed into D alone: C can no longer be placed on D.
    let plan = replan(&paper(), &[2]).unwrap();
    assert_eq!(
        plan.to_text(),
        "[0] pB+pD -> undo a2 -> [2] pC+pD -> [2] +pB -> [2] +pA"
    );
    let c = plan.contingency.as_ref().unwrap();
    assert_eq!(c.level, "mission");
    assert_eq!(c.order, ContingencyOrder::First);
    assert_eq!(c.axis, KnowledgeAxis::Procedural);
    assert_eq!(c.done_attachment, "a2");
    assert_eq!(c.blocked_attachments, ["a1"]);
    assert_eq!(c.blocks[0].relation, BlockRelation::SameMotion);
    assert_eq!(c.blocks[0].part, "pC");
    assert_eq!(c.undone, ["a2"]);
    assert!(c.regrounded.is_empty());
    assert!(c.reason.contains("undo `a2` (unscrewing)"), "{}", c.reason);
    let v = plan.to_json();
    let expected = json!([
        {"index": 0, "kind": "attach", "attachments": ["a2"], "parts": ["pB", "pD"], "subassembly": ["pB", "pD"], "done": true},
        {"index": 1, "kind": "undo", "attachments": ["a2"], "parts": ["pB", "pD"], "subassembly": ["pD"], "done": false},
        {"index": 2, "kind": "place", "attachments": [], "parts": ["pC", "pD"], "subassembly": ["pC", "pD"], "done": false},
        {"index": 3, "kind": "attach", "attachments": ["a1", "a2"], "parts": ["pB", "pC", "pD"], "subassembly": ["pB", "pC", "pD"], "done": false},
        {"index": 4, "kind": "attach", "attachments": ["a0"], "parts": ["pA", "pC"], "subassembly": ["pA", "pB", "pC", "pD"], "done": false}
    ]);
    assert_eq!(v["steps"], expected);
    assert_eq!(v["levels"], json!([[0], [1], [2], [3], [4]]));
    assert_eq!(v["contingency"]["order"], "first");
    assert_eq!(v["contingency"]["axis"], "procedural");
    assert_eq!(v["contingency"]["undone"], json!(["a2"]));
    assert_eq!(v["contingency"]["blocks"][0]["relation"], "same-motion");
    assert_eq!(plan.steps[1].kind, StepKind::Undo);
}

#[test]
fn paper_glued_first_gives_pi_hat() {
    // A glued onto C first: irreversible; screw from the other side, through D.
    let plan = replan(&paper(), &[0]).unwrap();
    assert_eq!(plan.to_text(), "[0] pA+pC -> [0] +pD -> [0] +pB");
    let v = plan.to_json();
    let expected_steps = json!([
        {"index": 0, "kind": "attach", "attachments": ["a0"], "parts": ["pA", "pC"], "subassembly": ["pA", "pC"], "done": true},
        {"index": 1, "kind": "place", "attachments": [], "parts": ["pC", "pD"], "subassembly": ["pA", "pC", "pD"], "done": false},
        {"index": 2, "kind": "attach", "attachments": ["a1", "a2"], "parts": ["pB", "pC", "pD"], "subassembly": ["pA", "pB", "pC", "pD"], "done": false}
    ]);
    assert_eq!(v["steps"], expected_steps);
    assert_eq!(v["levels"], json!([[0], [1], [2]]));
    let c = &v["contingency"];
    assert_eq!(c["level"], "mission");
    assert_eq!(c["order"], "higher");
    assert_eq!(c["axis"], "grounding");
    assert_eq!(c["done_attachment"], "a0");
    assert_eq!(c["blocked_attachments"], json!(["a1", "a2"]));
    assert_eq!(
        c["regrounded"],
        json!([{"attachment": "a1", "from": null, "to": "+z"}, {"attachment": "a2", "from": null, "to": "+z"}])
    );
    assert_eq!(c["undone"], json!([]));
    assert_eq!(
        c["blocks"][0],
        json!({"blocked": "a1", "done": "a0", "done_reversible": false, "part": "pA",
               "relation": "blocked-by", "at": "examples/paper-example.yaml:17:5"})
    );
    let reason = c["reason"].as_str().unwrap();
    assert!(reason.contains("irreversible"), "{reason}");
}

#[test]
fn paper_consistent_states_continue_pi() {
    let pi = plan(&paper()).unwrap();
    let done = replan(&paper(), &[]).unwrap();
    assert_eq!(done, pi);

    let plan = replan(&paper(), &[1, 2]).unwrap();
    assert!(plan.contingency.is_none());
    assert_eq!(plan.to_text(), pi.to_text());
    let flags: Vec<bool> = plan.steps.iter().map(|s| s.done).collect();
    assert_eq!(flags, [true, true, false]);

    // B through C, not yet into D: the step is partially done after its placement.
    let plan = replan(&paper(), &[1]).unwrap();
    assert!(plan.contingency.is_none());
    let flags: Vec<bool> = plan.steps.iter().map(|s| s.done).collect();
    assert_eq!(flags, [true, false, false]);
    assert_eq!(plan.steps[1].done_attachments, ["a1"]);
    assert_eq!(
        plan.to_json()["steps"][1]["done_attachments"],
        json!(["a1"])
    );

    let plan = replan(&paper(), &[1, 2, 0]).unwrap();
    assert!(plan.contingency.is_none());
    assert!(plan.steps.iter().all(|s| s.done));
}

#[test]
fn no_alternative_approach_means_no_plan() {
    let mut p = paper();
    p.attachments[1].alternative_approach = None;
    let err = replan(&p, &[0]).unwrap_err();
    let PlanError::NoPlan { blocks } = &err else {
        panic!("expected NoPlan, got {err:?}");
    };
    assert_eq!(blocks.len(), 1);
    assert_eq!(blocks[0].blocked, "a1");
    assert_eq!(blocks[0].done, "a0");
    assert_eq!(blocks[0].part, "pA");
    let msg = err.to_string();
    assert!(msg.contains("`a1` can no longer be made"), "{msg}");
    assert!(msg.contains("examples/paper-example.yaml:17:5"), "{msg}");
    assert!(msg.contains("no alternative approach"), "{msg}");
    let d = Diagnostic::from(&err);
    assert_eq!(d.code, "no-plan");
    assert_eq!(d.location, Some(at(17, 5)));
}

#[test]
fn irreversible_same_motion_block_has_no_plan() {
    let mut p = paper();
    p.attachments[2].reversible = false;
    p.attachments[2].undo = None;
    let err = replan(&p, &[2]).unwrap_err();
    let PlanError::NoPlan { blocks } = &err else {
        panic!("expected NoPlan, got {err:?}");
    };
    assert_eq!(blocks[0].relation, BlockRelation::SameMotion);
    assert!(err.to_string().contains("same-motion"), "{err}");
}

#[test]
fn done_list_is_validated() {
    let err = replan(&paper(), &[7]).unwrap_err();
    assert_eq!(err, PlanError::UnknownDone { index: 7, count: 3 });
    assert!(err.to_string().contains("#7 does not exist"), "{err}");
    let err = replan(&paper(), &[1, 2, 1]).unwrap_err();
    assert!(
        matches!(
            err,
            PlanError::DoneTwice {
                first: 0,
                second: 2,
                ..
            }
        ),
        "{err:?}"
    );
    assert!(
        err.to_string().contains("`a1` is listed as done twice"),
        "{err}"
    );
    assert_eq!(Diagnostic::from(&err).code, "done-twice");
}

#[test]
fn cycle_error_names_attachments_and_relation_locations() {
    let mut p = paper();
    // a0 blocked-by pB: a0 before a1 and a2, contradicting a1 blocked-by pA.
    p.must_precede.push(precede(0, 1, "pB", 16));
    p.must_precede.push(precede(0, 2, "pB", 16));
    let err = plan(&p).unwrap_err();
    let PlanError::Cycle { links } = &err else {
        panic!("expected a cycle, got {err:?}");
    };
    assert_eq!(links.len(), 2);
    assert_eq!((links[0].from.as_str(), links[0].to.as_str()), ("a0", "a1"));
    assert_eq!((links[1].from.as_str(), links[1].to.as_str()), ("a1", "a0"));
    let msg = err.to_string();
    assert!(msg.starts_with("precedence cycle: a0 -> a1 -> a0"), "{msg}");
    assert!(
        msg.contains("a0 blocked-by pB (written at examples/paper-example.yaml:16:5)"),
        "{msg}"
    );
    assert!(
        msg.contains("a1 blocked-by pA (written at examples/paper-example.yaml:17:5)"),
        "{msg}"
    );
    let d = Diagnostic::from(&err);
    assert_eq!(d.code, "precedence-cycle");
    assert_eq!(d.location, Some(at(16, 5)));
    assert!(replan(&p, &[0]).is_err());
}

#[test]
fn cycle_through_a_stability_group_is_reported() {
    let mut p = paper();
    p.same_motion.clear();
    // a1 and a2 in one step, but a1 -> a0 -> a2.
    p.must_precede = vec![precede(1, 0, "pA", 17), precede(0, 2, "pC", 19)];
    p.stability_groups.push(Group {
        members: vec![1, 2],
        loc: at(21, 7),
    });
    let err = plan(&p).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("one stability-dependence step (written at examples/paper-example.yaml:21:7)"),
        "{msg}"
    );
    let PlanError::Cycle { links } = &err else {
        panic!("{err:?}")
    };
    assert_eq!(links.len(), 3);
    for w in links.windows(2) {
        assert_eq!(w[0].to, w[1].from);
    }
    assert_eq!(links.last().unwrap().to, links[0].from);
}

#[test]
fn ordered_same_motion_group_is_split() {
    let mut p = paper();
    p.must_precede.push(precede(1, 2, "pC", 19));
    let plan = plan(&p).unwrap();
    let atts: Vec<Vec<String>> = plan
        .steps
        .iter()
        .map(|s| to_strings(&s.attachments))
        .collect();
    assert_eq!(atts, [vec!["a1"], vec!["a2"], vec!["a0"]]);
    assert!(plan.steps.iter().all(|s| s.kind == StepKind::Attach));
}

#[test]
fn invalid_problems_are_errors() {
    let mut p = paper();
    p.attachments[0].parts.push("pZ".into());
    let err = plan(&p).unwrap_err();
    assert!(err.to_string().contains("unknown part `pZ`"), "{err}");
    let mut p = paper();
    p.must_precede[0].after = 9;
    assert_eq!(
        Diagnostic::from(&plan(&p).unwrap_err()).code,
        "invalid-plan-problem"
    );
}

// ---------------------------------------------------------------------------------
// WRS 2020 belt drive

/// The problem the simple way: for each blocked-by (a, p), a must precede every other
/// attachment involving p; no same-motion groups; stability groups from the file.
pub fn wrs() -> PlanProblem {
    let file = "examples/wrs2020-belt-drive.yaml";
    let text = std::fs::read_to_string(file).unwrap();
    let m = parse_mission(file, &text).unwrap();
    let index = |id: &str| m.attachments.iter().position(|a| a.id.value == id).unwrap();
    let mut must_precede = Vec::new();
    for b in &m.blocked_by {
        let a = index(&b.attachment.value);
        for (j, other) in m.attachments.iter().enumerate() {
            if j != a && other.parts.iter().any(|p| p.value == b.part.value) {
                must_precede.push(Precedence {
                    before: a,
                    after: j,
                    blocked: a,
                    part: b.part.value.clone(),
                    loc: b.part.loc.clone(),
                });
            }
        }
    }
    PlanProblem {
        mission: m.name.clone(),
        parts: m.parts.iter().map(|p| p.id.value.clone()).collect(),
        attachments: m
            .attachments
            .iter()
            .map(|a| Attachment {
                id: a.id.value.clone(),
                parts: a.parts.iter().map(|p| p.value.clone()).collect(),
                kind: a.kind.as_ref().map(|k| k.value.clone()),
                reversible: true,
                undo: None,
                approach: a.approach.as_ref().map(|d| d.value),
                alternative_approach: None,
                loc: a.id.loc.clone(),
            })
            .collect(),
        must_precede,
        stability_groups: m
            .stability_groups
            .iter()
            .map(|g| Group {
                members: g.members.iter().map(|s| index(&s.value)).collect(),
                loc: g.loc.clone(),
            })
            .collect(),
        same_motion: vec![],
    }
}

#[test]
fn wrs_total_order_respects_every_must_precede_link() {
    let p = wrs();
    assert!(p.must_precede.len() > 40);
    let plan = plan(&p).unwrap();
    let step_of = |id: &str| {
        plan.steps
            .iter()
            .position(|s| s.attachments.iter().any(|a| a == id))
            .unwrap()
    };
    let mut covered = 0;
    for e in &p.must_precede {
        let (b, a) = (
            step_of(&p.attachments[e.before].id),
            step_of(&p.attachments[e.after].id),
        );
        assert!(
            b <= a,
            "{} must precede {}",
            p.attachments[e.before].id,
            p.attachments[e.after].id
        );
        covered += usize::from(b < a);
    }
    assert!(covered > 40);
    let total: usize = plan.steps.iter().map(|s| s.attachments.len()).sum();
    assert_eq!(total, p.attachments.len());
    assert_eq!(
        plan.steps.first().unwrap().attachments[0],
        "motor_plate_on_base"
    );
    assert_eq!(plan.steps.last().unwrap().attachments, ["belt_on_pulleys"]);
    assert_eq!(
        plan.steps.last().unwrap().subassembly.len(),
        p.parts.len(),
        "the last step completes the product"
    );
}

#[test]
fn wrs_idler_stability_group_is_one_step() {
    let p = wrs();
    let plan = plan(&p).unwrap();
    let idler: Vec<_> = plan
        .steps
        .iter()
        .filter(|s| s.attachments.iter().any(|a| a.starts_with("idler_")))
        .collect();
    assert_eq!(idler.len(), 1, "{idler:?}");
    assert_eq!(
        idler[0].attachments,
        [
            "idler_pin_in_slot",
            "idler_washer_on_pin",
            "idler_nut_on_pin"
        ]
    );
    assert_eq!(idler[0].kind, StepKind::Attach);
    for part in [
        "idler_pin",
        "washer",
        "nut",
        "bearing_plate",
        "idler_pulley",
    ] {
        assert!(idler[0].parts.iter().any(|x| x == part), "{part}");
    }
    // Levels are antichains over the edges.
    let mut level_of = vec![0; plan.steps.len()];
    for (l, steps) in plan.levels.iter().enumerate() {
        for &s in steps {
            level_of[s] = l;
        }
    }
    for e in &plan.edges {
        assert!(level_of[e.from] < level_of[e.to]);
        assert!(e.from < e.to);
    }
    assert!(plan.to_svg().unwrap().contains("<svg"));
}

#[test]
fn overlapping_same_motion_groups_do_not_swallow_an_order() {
    // Found by proptest: [a1, a2] and [a0, a1] would merge a0 and a2, which a0 -> a2 orders.
    let mut p = paper();
    p.must_precede = vec![precede(0, 2, "pA", 17)];
    p.same_motion = vec![
        Group {
            members: vec![1, 2],
            loc: at(13, 3),
        },
        Group {
            members: vec![0, 1],
            loc: at(12, 3),
        },
    ];
    let plan = plan(&p).unwrap();
    let step = |id: &str| {
        plan.steps
            .iter()
            .position(|s| s.attachments.iter().any(|a| a == id))
            .unwrap()
    };
    assert!(step("a0") < step("a2"), "{}", plan.to_text());
}

/// The streamed JSON (`MissionPlan::json`, what the CLI prints) writes its keys in the
/// order a `serde_json::Value` prints them, so both are the same bytes; with a
/// contingency, an undo step, a partly done step and a replaced contingency object.
#[test]
fn streamed_json_and_text_are_the_value_forms() {
    let p = paper();
    let plans = [
        plan(&p).unwrap(),
        replan(&p, &[2]).unwrap(),
        replan(&p, &[1]).unwrap(),
        replan(&p, &[0]).unwrap(),
    ];
    let mut partial = false;
    for pl in &plans {
        partial |= pl.steps.iter().any(|s| !s.done_attachments.is_empty());
        let value = serde_json::to_string_pretty(&pl.to_json()).unwrap();
        let streamed = serde_json::to_string_pretty(&pl.json(None)).unwrap();
        assert_eq!(streamed, value);
        assert_eq!(pl.text().to_string(), pl.to_text());
        let class = json!({"level": "mission", "order": "first"});
        let mut replaced = pl.to_json();
        replaced["contingency"] = class.clone();
        assert_eq!(
            serde_json::to_string_pretty(&pl.json(Some(&class))).unwrap(),
            serde_json::to_string_pretty(&replaced).unwrap()
        );
    }
    assert!(partial, "one plan has a partly done step");
    assert!(plans.iter().any(|p| p.contingency.is_some()));
}
