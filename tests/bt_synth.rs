//! Synthesis of behavior trees from hand-built task plans, run in the nominal world.

mod bt_common;

use std::collections::BTreeMap;

use asmkb::bt::{
    BehaviorTreeDoc, Builtin, Fault, FaultHook, Node, NodeKind, PrecompiledRepair, RepairKind,
    RepairPolicy, RepairScope, SimState, SimWorld, Status, Tree, read_xml, synthesize, to_dot,
    tree_to_svg, write_xml,
};
use bt_common::{atom, chain_plan, paper_plan, paper_policy, plan_is_sound};

fn run(
    plan: &asmkb::htn::plan::TaskPlan,
    policy: &RepairPolicy,
    world: Option<SimWorld>,
) -> (Status, SimWorld, BehaviorTreeDoc) {
    let doc = synthesize(plan, policy).unwrap();
    let mut tree = Tree::build(&doc).unwrap_or_else(|e| panic!("{e:#?}"));
    let mut w = world.unwrap_or_else(|| SimWorld::new(plan, &doc, policy));
    let s = tree.tick_while_running(&mut w, 100);
    (s, w, doc)
}

fn find<'a>(doc: &'a BehaviorTreeDoc, pred: &dyn Fn(&Node) -> bool) -> Vec<&'a Node> {
    let mut out = Vec::new();
    for t in &doc.trees {
        t.root.walk(&mut |n| {
            if pred(n) {
                out.push(n);
            }
        });
    }
    out
}

#[test]
fn hand_built_plans_are_sound() {
    plan_is_sound(&paper_plan()).unwrap();
    plan_is_sound(&chain_plan(12)).unwrap();
}

#[test]
fn paper_example_runs_to_success_and_makes_every_attachment() {
    let plan = paper_plan();
    let policy = paper_policy();
    let (s, w, _) = run(&plan, &policy, None);
    assert_eq!(s, Status::Success, "{:#?}", w.log);
    assert!(w.all_hold(&plan.goal), "{:?}", w.state);
    assert!(w.state.holds(&atom("placed(pC, pD)")));
    // the nominal run executes exactly the plan's primitives, in order
    let expected: Vec<String> = plan
        .tasks
        .iter()
        .flat_map(|t| t.skills.iter().flat_map(|s| s.primitives.iter()))
        .map(|&i| asmkb::bt::synth::action_id(&plan.primitives[i].name))
        .collect();
    assert_eq!(w.succeeded_actions(), expected);
    assert!(
        w.helper_runs.is_empty(),
        "no repair ran: {:?}",
        w.helper_runs
    );
}

#[test]
fn without_repairs_the_paper_example_also_runs() {
    let plan = paper_plan();
    let (s, w, doc) = run(&plan, &RepairPolicy::default(), None);
    assert_eq!(s, Status::Success);
    assert!(w.all_hold(&plan.goal));
    assert!(find(&doc, &|n| n.id == "RetryUntilSuccessful").is_empty());
}

#[test]
fn a_larger_plan_runs_to_success_and_reuses_skill_subtrees() {
    let plan = chain_plan(12);
    let (s, w, doc) = run(&plan, &paper_policy(), None);
    assert_eq!(
        s,
        Status::Success,
        "{:#?}",
        w.log.iter().rev().take(5).collect::<Vec<_>>()
    );
    assert!(w.all_hold(&plan.goal));
    let instances = find(&doc, &|n| n.id == "SubTree").len();
    assert!(instances >= 12 * 6, "{instances}");
    assert!(
        doc.trees.len() < 20,
        "skill trees are shared: {}",
        doc.trees.len()
    );
    // one tree per skill kind (variants only where the lifting differs)
    assert!(doc.tree("PickUp").is_some() && doc.tree("FastenByScrewing").is_some());
}

#[test]
fn every_written_node_is_builtin_or_modelled_with_its_ports() {
    for plan in [paper_plan(), chain_plan(9)] {
        let doc = synthesize(&plan, &paper_policy()).unwrap();
        let xml = write_xml(&doc);
        let back = read_xml(&xml).unwrap_or_else(|e| panic!("{e:#?}"));
        assert_eq!(back, doc);
        assert!(xml.starts_with("<?xml"));
        assert!(xml.contains("<root BTCPP_format=\"4\" main_tree_to_execute=\"Main\">"));
        for t in &back.trees {
            t.root.walk(&mut |n| {
                if let Some(b) = Builtin::from_id(&n.id) {
                    for (k, _) in &n.attrs {
                        let ok = k == "name"
                            || b.manifest().port(k).is_some()
                            || (b == Builtin::SubTree
                                && (k == "ID"
                                    || back.models.iter().any(|m| {
                                        m.kind == NodeKind::SubTree
                                            && Some(m.id.as_str()) == n.attr("ID")
                                            && m.port(k).is_some()
                                    })));
                        assert!(ok, "{} uses undeclared `{k}`", n.id);
                    }
                } else {
                    let m = back
                        .models
                        .iter()
                        .find(|m| {
                            m.id == n.id && matches!(m.kind, NodeKind::Action | NodeKind::Condition)
                        })
                        .unwrap_or_else(|| panic!("`{}` is not in <TreeNodesModel>", n.id));
                    for (k, _) in &n.attrs {
                        assert!(k == "name" || m.port(k).is_some(), "{}.{k}", n.id);
                    }
                    for p in &m.ports {
                        assert!(
                            !p.required() || n.attr(&p.name).is_some(),
                            "{}.{}",
                            n.id,
                            p.name
                        );
                        assert!(!p.type_name.is_empty());
                    }
                }
            });
        }
        assert!(back.validate().is_empty());
    }
}

#[test]
fn the_paper_tree_matches_the_fixture() {
    let xml = write_xml(&synthesize(&paper_plan(), &paper_policy()).unwrap());
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/bt/paper-example.xml"
    );
    if std::env::var_os("BLESS").is_some() {
        std::fs::write(path, &xml).unwrap();
    }
    let expected = std::fs::read_to_string(path).unwrap();
    assert_eq!(xml, expected, "re-run with BLESS=1 to update the fixture");
    // deterministic
    assert_eq!(
        xml,
        write_xml(&synthesize(&paper_plan(), &paper_policy()).unwrap())
    );
}

#[test]
fn ppa_shape_verification_nodes_and_repairs_are_in_the_tree() {
    let doc = synthesize(&paper_plan(), &paper_policy()).unwrap();
    let pick = doc.tree("PickUp").expect("PickUp skill tree");
    // PPA: Fallback(post, Sequence(pre..., action, verify))
    let grasp = find(&doc, &|n| n.name() == Some("grasp") && n.id == "Fallback");
    assert!(!grasp.is_empty());
    let g = grasp[0];
    assert_eq!(g.children[0].id, "IsInHand");
    let seq = &g.children[1];
    assert_eq!(seq.id, "Sequence");
    let ids: Vec<&str> = seq.children.iter().map(|c| c.id.as_str()).collect();
    assert_eq!(ids.last(), Some(&"VerifyGrasp"));
    assert_eq!(ids[ids.len() - 2], "Grasp");
    // ports are lifted to the skill's interface
    let mut lifted = false;
    pick.root
        .walk(&mut |n| lifted |= n.id == "Grasp" && n.attr("part") == Some("{part}"));
    assert!(lifted);
    assert!(find(&doc, &|n| n.id == "VerifyPose").len() >= 2);
    // retry grasp 3, PickUp segment retried 3 times around the SubTree instance
    let retry_grasp = find(&doc, &|n| n.name() == Some("retryGrasp"));
    assert_eq!(retry_grasp[0].attr("num_attempts"), Some("3"));
    let seg = find(&doc, &|n| n.name() == Some("retryPickUpSegment"));
    assert_eq!(seg.len(), 3);
    assert_eq!(seg[0].children[0].id, "SubTree");
    // move the camera aimed at the station and retry the detection
    let mc = find(&doc, &|n| n.name() == Some("moveCameraAndRetry"));
    assert_eq!(mc[0].id, "Fallback");
    assert_eq!(mc[0].children[0].id, "DetectObject");
    let r = &mc[0].children[1];
    assert_eq!(
        (r.id.as_str(), r.attr("num_attempts")),
        ("RetryUntilSuccessful", Some("4"))
    );
    assert_eq!(r.children[0].children[0].id, "MoveCamera");
    assert_eq!(r.children[0].children[0].attr("station"), Some("{station}"));
    // reset the driver and retry
    let rd = find(&doc, &|n| n.name() == Some("resetDriverAndRetry"));
    assert_eq!(rd[0].children[0].children[1].children[0].id, "ResetDriver");
    // decision point: a condition-guarded re-orient branch
    let dp = find(&doc, &|n| {
        n.id == "Fallback" && n.children.len() == 2 && n.children[0].id == "IsInConfiguration"
    });
    assert!(!dp.is_empty());
    let mut reorient = false;
    dp[0].children[1].walk(&mut |n| reorient |= n.id == "ReorientPart");
    assert!(reorient);
    // task goals guard each attaching task
    let tasks = find(&doc, &|n| n.name() == Some("attach a1+a2 (screw pB)"));
    assert_eq!(tasks[0].id, "Fallback");
    assert_eq!(tasks[0].children[0].id, "Sequence");
    assert_eq!(tasks[0].children[0].children[0].id, "IsAttached");
}

#[test]
fn an_unguaranteed_precondition_is_backchained_to_its_achiever() {
    // drop the detect skill of the screw task: pose-known(pB) is no longer guaranteed
    let mut plan = paper_plan();
    plan.tasks[1].skills.retain(|s| s.skill != "detect");
    assert!(plan_is_sound(&plan).is_err());
    let policy = RepairPolicy::default();
    let doc = synthesize(&plan, &policy).unwrap();
    let xml = write_xml(&doc);
    assert!(xml.contains("<IsPoseKnown part=\"{part}\"/>"));
    let (s, w, _) = run(&plan, &policy, None);
    assert_eq!(s, Status::Success, "{:#?}", w.log);
    assert!(w.all_hold(&plan.goal));
    assert!(w.log.iter().any(|e| e.node == "DetectObject"
        && e.ports.contains(&("part".into(), "pB".into()))
        && e.status == Status::Success));
}

#[test]
fn a_part_in_the_wrong_configuration_takes_the_reorient_branch() {
    let plan = paper_plan();
    let policy = paper_policy();
    let doc = synthesize(&plan, &policy).unwrap();
    let mut w = SimWorld::new(&plan, &doc, &policy);
    w.state.remove(&atom("in-configuration(pC, horizontal)"));
    let (s, w, _) = run(&plan, &policy, Some(w));
    assert_eq!(s, Status::Success, "{:#?}", w.log);
    assert!(
        w.log
            .iter()
            .any(|e| e.node == "ReorientPart" && e.status == Status::Success)
    );
    assert!(w.all_hold(&plan.goal));
}

/// Fails the first `n` ticks of an action (optionally only for one part).
struct FailFirst {
    action: &'static str,
    n: usize,
    part: Option<&'static str>,
}

impl FaultHook for FailFirst {
    fn before_action(&mut self, action: &str, ports: &[(String, String)], _: &SimState) -> Fault {
        let part_ok = self
            .part
            .is_none_or(|p| ports.iter().any(|(k, v)| k == "part" && v == p));
        if action == self.action && part_ok && self.n > 0 {
            self.n -= 1;
            Fault::Fail
        } else {
            Fault::None
        }
    }
}

fn with_fault(hook: FailFirst, policy: &RepairPolicy) -> SimWorld {
    let plan = paper_plan();
    let doc = synthesize(&plan, policy).unwrap();
    let mut w = SimWorld::new(&plan, &doc, policy);
    w.add_hook(Box::new(hook));
    w
}

#[test]
fn precompiled_repairs_recover_from_injected_faults() {
    let plan = paper_plan();
    let policy = paper_policy();
    // detection fails twice: the camera moves and the detection is retried
    let w = with_fault(
        FailFirst {
            action: "DetectObject",
            n: 2,
            part: Some("pB"),
        },
        &policy,
    );
    let (s, w, _) = run(&plan, &policy, Some(w));
    assert_eq!(s, Status::Success);
    assert_eq!(w.helper_runs.get("MoveCamera"), Some(&2));
    // grasp fails twice: RetryUntilSuccessful(3) recovers
    let w = with_fault(
        FailFirst {
            action: "Grasp",
            n: 2,
            part: None,
        },
        &policy,
    );
    let (s, w, _) = run(&plan, &policy, Some(w));
    assert_eq!(s, Status::Success, "{:#?}", w.log);
    // transport drops out once: the driver is reset and the transport retried
    let w = with_fault(
        FailFirst {
            action: "Transport",
            n: 1,
            part: None,
        },
        &policy,
    );
    let (s, w, _) = run(&plan, &policy, Some(w));
    assert_eq!(s, Status::Success);
    assert_eq!(w.helper_runs.get("ResetDriver"), Some(&1));
    // without repairs the same fault fails the mission
    let none = RepairPolicy::default();
    let w = with_fault(
        FailFirst {
            action: "Transport",
            n: 1,
            part: None,
        },
        &none,
    );
    let (s, _, _) = run(&plan, &none, Some(w));
    assert_eq!(s, Status::Failure);
}

#[test]
fn grasp_that_closes_on_nothing_is_repaired_by_retrying_the_pickup_segment() {
    // the grasp "succeeds" without effect and leaves the gripper closed: VerifyGrasp fails
    struct EmptyGrasp(usize);
    impl FaultHook for EmptyGrasp {
        fn before_action(
            &mut self,
            action: &str,
            ports: &[(String, String)],
            _: &SimState,
        ) -> Fault {
            if action == "Grasp" && self.0 > 0 {
                self.0 -= 1;
                let arm = ports
                    .iter()
                    .find(|(k, _)| k == "arm")
                    .map(|(_, v)| v.clone())
                    .unwrap();
                return Fault::Perturb {
                    add: vec![atom(&format!("gripper-closed({arm})"))],
                    del: vec![atom(&format!("gripper-empty({arm})"))],
                    fail: false,
                    skip_effects: true,
                };
            }
            Fault::None
        }
    }
    let plan = paper_plan();
    let mut policy = paper_policy();
    policy.repairs.retain(|r| r.label == "retryPickUpSegment");
    let doc = synthesize(&plan, &policy).unwrap();
    let mut w = SimWorld::new(&plan, &doc, &policy);
    w.add_hook(Box::new(EmptyGrasp(1)));
    let (s, w, _) = run(&plan, &policy, Some(w));
    assert_eq!(s, Status::Success, "{:#?}", w.log);
    // the retried segment opened the gripper (backchained) before grasping again
    assert!(
        w.log
            .iter()
            .any(|e| e.node == "OpenGripper" && e.ports.contains(&("part".into(), "pC".into())))
    );
    assert!(w.all_hold(&plan.goal));
}

#[test]
fn detect_n_times_keeps_the_least_error_detection() {
    let plan = paper_plan();
    let policy = RepairPolicy {
        repairs: vec![PrecompiledRepair {
            label: "detectNTimesLeastError".into(),
            scope: RepairScope::Primitive("detectObject".into()),
            kind: RepairKind::DetectNTimes { n: 3 },
            when: BTreeMap::from([("part".to_string(), "pB".to_string())]),
        }],
        ..RepairPolicy::default()
    };
    let doc = synthesize(&plan, &policy).unwrap();
    let rep = find(&doc, &|n| n.id == "Repeat");
    assert_eq!(rep.len(), 1, "only the detection of pB is repeated");
    assert_eq!(rep[0].attr("num_cycles"), Some("3"));
    let (s, w, _) = run(&plan, &policy, None);
    assert_eq!(s, Status::Success);
    assert_eq!(w.helper_runs.get("RecordDetection"), Some(&3));
    assert_eq!(w.helper_runs.get("KeepLeastError"), Some(&1));
}

#[test]
fn a_plan_with_a_dangling_primitive_index_is_a_synthesis_error() {
    let mut plan = paper_plan();
    plan.tasks[0].skills[0].primitives.push(999);
    let e = synthesize(&plan, &RepairPolicy::default()).unwrap_err();
    assert_eq!(e.code(), "bt-synthesis");
    let d = asmkb::diag::Diagnostic::from(&e);
    assert!(d.message.contains("999"));
}

#[test]
fn pictures() {
    let doc = synthesize(&paper_plan(), &paper_policy()).unwrap();
    let dot = to_dot(&doc);
    assert!(dot.starts_with("digraph \"Main\""));
    assert!(dot.contains("SubTree PickUp"));
    assert_eq!(dot.matches("digraph").count(), doc.trees.len());
    let svg = tree_to_svg(&doc, "PickUp").expect("the PickUp tree is drawn");
    assert!(svg.contains("<svg"));
    assert!(svg.contains(">tree PickUp: "), "{svg}");
    assert!(tree_to_svg(&doc, "NoSuchTree").is_none());
}

/// `run_tree` (the CLI's nominal run) reports what a world keeping its event log
/// records, without keeping the log; a run stopped by the tick limit reports so.
#[test]
fn run_tree_counts_the_events_a_logging_world_records() {
    for (plan, policy) in [
        (paper_plan(), paper_policy()),
        (chain_plan(12), paper_policy()),
        (paper_plan(), RepairPolicy::default()),
    ] {
        let (s, logged, doc) = run(&plan, &policy, None);
        let (report, world) =
            asmkb::workspace::run_tree(&plan, &doc, &policy, 100).expect("the tree builds");
        assert_eq!(report.status, s);
        assert!(!logged.log.is_empty());
        assert_eq!(report.actions, logged.log.len());
        assert_eq!(report.attachments_done, logged.attachments_done());
        assert!(!report.attachments_done.is_empty());
        assert_eq!(report.goal_reached, logged.all_hold(&plan.goal));
        assert!(report.goal_reached);
        assert!(world.log.is_empty(), "the run keeps no log");
        assert_eq!(world.recorded, report.actions);
        // the world made from a staged synthesis's manifests, before the document:
        // the same run
        let staged = asmkb::bt::synthesize_staged(&plan, &policy).expect("synthesizes");
        let early = SimWorld::with_manifests(&plan, staged.models(), &policy);
        let doc2 = staged.finish();
        assert_eq!(doc2, doc);
        let (again, _) = asmkb::workspace::Run::in_world(&doc2, early, plan.goal.clone())
            .expect("the tree builds")
            .finish(100);
        assert_eq!(
            (
                again.status,
                again.ticks,
                again.actions,
                &again.attachments_done
            ),
            (
                report.status,
                report.ticks,
                report.actions,
                &report.attachments_done
            )
        );
        assert!(again.goal_reached);
        // no tick at all: still running, nothing done
        let (report, _) = asmkb::workspace::run_tree(&plan, &doc, &policy, 0).expect("builds");
        assert_eq!(
            (report.status, report.ticks, report.actions),
            (Status::Running, 0, 0)
        );
        assert!(!report.goal_reached && report.attachments_done.is_empty());
    }
}
