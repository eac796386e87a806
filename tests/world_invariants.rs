//! The simulated world stays physical: over many random trials of both examples, in
//! every arm of the evaluation (no repairs, a generic retry, the repairs and the
//! ladder), no action leaves a gripper with two parts, a part in hand with the gripper
//! empty, a part in two places, or a part of the assembly at a station; and the
//! invariant check itself catches a world that breaks them.

use std::sync::OnceLock;

use asmkb::bt::SimState;
use asmkb::bt::sim::invariant_violations;
use asmkb::contingency::engine::{Engine, RunOptions};
use asmkb::contingency::eval::trial_seed;
use proptest::prelude::*;

mod contingency_support;
use contingency_support::{build, reasoner};

fn pipelines() -> &'static [asmkb::workspace::Pipeline; 2] {
    static P: OnceLock<[asmkb::workspace::Pipeline; 2]> = OnceLock::new();
    P.get_or_init(|| {
        [
            build("paper-example.yaml"),
            build("wrs2020-belt-drive.yaml"),
        ]
    })
}

/// Runs `trials` trials of every arm at `rate` from `seed`; the violations found.
fn violations(which: usize, seed: u64, rate: f64, trials: usize) -> Vec<String> {
    let p = &pipelines()[which];
    let mut d = reasoner(p);
    let mut out = Vec::new();
    for (repairs, retry_limit, stop) in [(false, 0, true), (false, 3, false), (true, 0, false)] {
        let mut e = Engine::new(p, repairs).expect("engine");
        for i in 0..trials {
            let r = e.run(
                &RunOptions {
                    fault_rate: rate,
                    seed: trial_seed(seed, i),
                    repairs,
                    retry_limit,
                    stop_at_first_fault: stop,
                    max_ticks: 20_000,
                    ..RunOptions::default()
                },
                &mut d,
            );
            for v in &r.world_violations {
                out.push(format!(
                    "{} seed {seed} trial {i} rate {rate} repairs {repairs} retry {retry_limit}: {v}",
                    r.mission
                ));
            }
        }
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]
    #[test]
    fn no_trial_of_any_arm_breaks_a_world_invariant(
        which in 0usize..2,
        seed in any::<u64>(),
        rate in 0.01f64..0.4,
    ) {
        let v = violations(which, seed, rate, 4);
        prop_assert!(v.is_empty(), "{}", v.join("\n"));
    }
}

/// The paper example's simulated world at its start.
fn paper_world_at_start() -> asmkb::bt::SimWorld {
    let p = &pipelines()[0];
    let engine = Engine::new(p, true).expect("engine");
    asmkb::bt::SimWorld::at_start(engine.initial.sim(&engine.policy))
}

fn atom(n: &str, a: &[&str]) -> asmkb::logic::Atom {
    asmkb::logic::Atom {
        name: n.into(),
        args: a.iter().map(|s| (*s).into()).collect(),
    }
}

#[test]
fn the_invariants_catch_an_impossible_world() {
    let mut w = paper_world_at_start();
    assert!(
        invariant_violations(&w.state).is_empty(),
        "the start is physical"
    );
    let s: &mut SimState = &mut w.state;
    s.add(&atom("in-hand", &["pB", "left"]));
    s.add(&atom("in-hand", &["pC", "left"]));
    let v = invariant_violations(s);
    assert!(v.iter().any(|m| m.contains("holds 2 parts")), "{v:?}");
    assert!(v.iter().any(|m| m.contains("gripper-empty(left)")), "{v:?}");
    assert!(v.iter().any(|m| m.contains("both in hand")), "{v:?}");
}

#[test]
fn the_check_after_an_action_sees_what_the_action_changed() {
    // the incremental check a run makes after each action finds the same violations as
    // the whole check, from the changed atoms alone
    use asmkb::bt::sim::invariant_violations_around;
    let mut w = paper_world_at_start();
    let mut before = Vec::new();
    w.state.snapshot_into(&mut before);
    assert!(invariant_violations_around(&w.state, &[]).is_empty());
    let s: &mut SimState = &mut w.state;
    s.add(&atom("in-hand", &["pB", "left"]));
    s.add(&atom("in-hand", &["pC", "left"]));
    let changed = s.changed_since(&before);
    assert_eq!(changed.len(), 2, "{changed:?}");
    let v = invariant_violations_around(s, &changed);
    assert!(v.iter().any(|m| m.contains("holds 2 parts")), "{v:?}");
    assert!(v.iter().any(|m| m.contains("gripper-empty(left)")), "{v:?}");
    assert!(v.iter().any(|m| m.contains("both in hand")), "{v:?}");
    // one part put down again (outside an action): the arm holds one, still not empty
    s.snapshot_into(&mut before);
    s.remove(&atom("in-hand", &["pC", "left"]));
    s.remove(&atom("gripper-empty", &["left"]));
    let changed = s.changed_since(&before);
    let v = invariant_violations_around(s, &changed);
    assert!(!v.iter().any(|m| m.contains("holds 2 parts")), "{v:?}");
    assert!(
        !v.iter().any(|m| m.contains("gripper-empty(left)")),
        "{v:?}"
    );
}

#[test]
fn changes_since_a_mark_are_the_changes_of_a_snapshot() {
    // the run's per-action check records changed words instead of copying the state:
    // it must report exactly what a snapshot comparison reports, a bit set and unset
    // again counting as no change
    let mut w = paper_world_at_start();
    let s: &mut SimState = &mut w.state;
    let mut before = Vec::new();
    s.snapshot_into(&mut before);
    s.mark_changes();
    s.add(&atom("in-hand", &["pB", "left"]));
    s.remove(&atom("gripper-empty", &["left"]));
    s.add(&atom("in-hand", &["pC", "right"]));
    s.remove(&atom("in-hand", &["pC", "right"]));
    let marked = s.changes_since_mark();
    let snap = s.changed_since(&before);
    let key = |v: &[asmkb::logic::Atom]| {
        let mut k: Vec<String> = v.iter().map(|a| a.to_string()).collect();
        k.sort();
        k
    };
    assert_eq!(key(&marked), key(&snap));
    assert_eq!(marked.len(), 2, "{marked:?}");
    // recording stopped: later changes are not reported by a new mark's first read
    s.add(&atom("in-hand", &["pA", "right"]));
    s.mark_changes();
    assert!(s.changes_since_mark().is_empty());
}
