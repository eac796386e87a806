//! The resource limits of the command line (README, "Limits"): each flag's limit is
//! enforced, with exit code 3 and a message naming the limit and the flag to raise it.

mod common;

use common::asmkb;

const PAPER: &str = "examples/paper-example.yaml";

/// Runs `args`, expects exit 3, returns stderr.
fn limited(args: &[&str]) -> String {
    let o = asmkb(args);
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(!err.contains("panicked"), "panic: {err}");
    assert_eq!(o.status.code(), Some(3), "{args:?}: {err}");
    err
}

#[test]
fn task_planner_expansions() {
    let err = limited(&["plan", PAPER, "--tasks", "--max-expansions", "5"]);
    assert!(err.contains("error[htn-limit]"), "{err}");
    assert!(err.contains("expansions limit (5)"), "{err}");
    assert!(err.contains("--max-expansions"), "{err}");
}

#[test]
fn task_planner_depth() {
    let err = limited(&["plan", PAPER, "--tasks", "--max-plan-depth", "1"]);
    assert!(err.contains("depth limit (1)"), "{err}");
    assert!(err.contains("--max-plan-depth"), "{err}");
}

#[test]
fn task_planner_time() {
    let dir = tempfile::tempdir().unwrap();
    let m = dir.path().join("m.yaml");
    let text = asmkb::generate::generate(&asmkb::generate::GenSpec {
        parts: 300,
        seed: 1,
        shape: asmkb::generate::Shape::Random,
        fasteners: 1,
    });
    std::fs::write(&m, text).unwrap();
    let m = m.to_str().unwrap();
    let err = limited(&["plan", m, "--tasks", "--plan-timeout", "0.0001"]);
    assert!(err.contains("time limit (0.000 s)"), "{err}");
    assert!(err.contains("--plan-timeout"), "{err}");
    // not a positive number of seconds: a usage error, found when the flags are parsed
    let o = asmkb(&["plan", m, "--tasks", "--plan-timeout", "0"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&o.stderr)
            .contains("0 is out of range; expected a number of seconds above 0")
    );
}

#[test]
fn tree_size_synthesized_and_read() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tree.xml");
    std::fs::write(&out, "old").unwrap();
    let o = out.to_str().unwrap();
    let err = limited(&["bt", PAPER, "-o", o, "--max-tree-nodes", "10"]);
    assert!(err.contains("error[tree-limit]"), "{err}");
    // the nodes of the built tree: every SubTree instance with its body (370 before the
    // fasten's preconditions got their backchained achievers and re-checks, #22 item 4)
    assert!(
        err.contains(
            "the synthesized tree has 424 nodes with its SubTrees expanded, more than the limit of 10"
        ),
        "{err}"
    );
    assert!(err.contains("--max-tree-nodes"), "{err}");
    assert_eq!(
        std::fs::read_to_string(&out).unwrap(),
        "old",
        "nothing written"
    );
    let err = limited(&["run", PAPER, "--max-tree-nodes", "10"]);
    assert!(err.contains("error[tree-limit]"), "{err}");
    // a tree read with --tree
    assert!(asmkb(&["bt", PAPER, "-o", o]).status.success());
    let err = limited(&[
        "run",
        "--tree",
        o,
        "--mission",
        PAPER,
        "--max-tree-nodes",
        "5",
    ]);
    // refused while it is read, at the first node past the limit
    assert!(
        err.contains("error[tree-limit]: the document has more than 5 nodes"),
        "{err}"
    );
    assert!(err.contains("--max-tree-nodes"), "{err}");
    assert!(
        asmkb(&["run", "--tree", o, "--mission", PAPER])
            .status
            .success()
    );
}

#[test]
fn ticks_of_a_run() {
    // a fault the first tick does not get past
    let err = limited(&[
        "run",
        PAPER,
        "--inject",
        "not-detected@pC",
        "--max-ticks",
        "1",
    ]);
    assert!(err.contains("error[tick-limit]"), "{err}");
    assert!(err.contains("stopped after 1 tick of"), "{err}");
    assert!(err.contains("--max-ticks"), "{err}");
    let err = limited(&["run", PAPER, "--max-ticks", "0"]);
    assert!(err.contains("stopped after 0 ticks"), "{err}");
}

/// The limits that count work grow with the mission unless a flag fixes them (#26):
/// a 100,000-part mission plans and builds its tree with the defaults, while a small
/// mission's runaway is still stopped where it was.
#[test]
fn work_limits_scale_with_the_mission_unless_given() {
    use asmkb::htn::HtnLimits;
    use asmkb::workspace::PlanLimits;
    let d = HtnLimits::default();
    // small missions keep the fixed floor, large ones get a per-step allowance
    assert_eq!(d.for_steps(10).max_expansions, d.max_expansions);
    assert_eq!(d.for_steps(100_000).max_expansions, 500 * 100_000);
    assert_eq!(d.for_steps(10).timeout, d.timeout);
    assert_eq!(
        d.for_steps(100_000).timeout,
        std::time::Duration::from_secs(100)
    );
    // a bound given is fixed: no allowance per step
    let fixed = HtnLimits {
        max_expansions: 50,
        expansions_per_step: 0,
        ..HtnLimits::default()
    };
    assert_eq!(fixed.for_steps(100_000).max_expansions, 50);
    // trees: 16 expanded nodes per node as written, above the floor
    let p = PlanLimits::default();
    assert_eq!(p.tree_node_limit(1_000), p.max_tree_nodes);
    assert_eq!(p.tree_node_limit(1_300_171), 16 * 1_300_171);
    let fixed = PlanLimits {
        tree_growth: 0,
        ..PlanLimits::default()
    };
    assert_eq!(fixed.tree_node_limit(1_300_171), fixed.max_tree_nodes);
    // on the command line, a flag given fixes the bound: the paper example's 3 steps
    // with --max-expansions 5 stop at 5, not at 5 or 500 per step
    let err = limited(&["plan", PAPER, "--tasks", "--max-expansions", "5"]);
    assert!(err.contains("expansions limit (5)"), "{err}");
    // and the help says how the defaults grow
    let o = asmkb(&["plan", "--help"]);
    let help = String::from_utf8_lossy(&o.stdout);
    assert!(help.contains("or 500 per mission step when more"), "{help}");
    let o = asmkb(&["bt", "--help"]);
    let help = String::from_utf8_lossy(&o.stdout);
    assert!(help.contains("or 16 per node"), "{help}");
}
