//! Property tests of the mission planner on random missions: acyclic ones are ordered
//! consistently (total order, antichain levels, one step per attachment, replanning from
//! a prefix continues pi); cyclic ones report a real cycle of the given links.

use std::collections::HashMap;

use asmkb::diag::Location;
use asmkb::mission::Direction;
use asmkb::mission_planner::{
    Attachment, CycleReason, Group, MissionPlan, PlanError, PlanProblem, Precedence, StepKind,
    plan, replan,
};
use proptest::prelude::*;

/// A random mission shape: each attachment's parts, a permutation (the hidden
/// topological order), edges as pairs of permutation positions, stability runs and
/// same-motion groups.
#[derive(Debug, Clone)]
struct Shape {
    parts: usize,
    atts: Vec<Vec<usize>>,
    perm: Vec<usize>,
    pairs: Vec<(usize, usize)>,
    runs: Vec<(usize, usize)>,
    motions: Vec<Vec<usize>>,
    reversible: Vec<bool>,
}

fn shape() -> impl Strategy<Value = Shape> {
    (2usize..12, 1usize..30).prop_flat_map(|(parts, n)| {
        let att = proptest::sample::subsequence((0..parts).collect::<Vec<_>>(), 2..=3.min(parts))
            .prop_shuffle();
        (
            Just(parts),
            proptest::collection::vec(att, n),
            Just((0..n).collect::<Vec<_>>()).prop_shuffle(),
            proptest::collection::vec((0..n, 0..n), 0..n * 3),
            proptest::collection::vec((0..n, 1usize..4), 0..3),
            proptest::collection::vec(proptest::collection::vec(0..n, 2..4), 0..3),
            proptest::collection::vec(any::<bool>(), n),
        )
            .prop_map(
                |(parts, atts, perm, pairs, runs, motions, reversible)| Shape {
                    parts,
                    atts,
                    perm,
                    pairs,
                    runs,
                    motions,
                    reversible,
                },
            )
    })
}

fn loc(line: usize) -> Location {
    Location::new("gen.yaml", line, 1)
}

/// Builds the problem; with `acyclic`, every link goes forward in the permutation and
/// stability groups are disjoint runs of consecutive permutation positions.
fn problem(s: &Shape, acyclic: bool) -> PlanProblem {
    let n = s.atts.len();
    let mut must_precede = Vec::new();
    for (k, &(i, j)) in s.pairs.iter().enumerate() {
        let (i, j) = if acyclic {
            (i.min(j), i.max(j))
        } else {
            (i, j)
        };
        if i == j {
            continue;
        }
        let (before, after) = (s.perm[i], s.perm[j]);
        must_precede.push(Precedence {
            before,
            after,
            blocked: before,
            part: format!("p{}", s.atts[after][0]),
            loc: loc(k + 1),
        });
    }
    let mut taken = vec![false; n];
    let mut stability_groups = Vec::new();
    for (k, &(start, len)) in s.runs.iter().enumerate() {
        let range = start..(start + len + 1).min(n);
        if range.len() < 2 || range.clone().any(|p| taken[p]) {
            continue;
        }
        range.clone().for_each(|p| taken[p] = true);
        stability_groups.push(Group {
            members: range.map(|p| s.perm[p]).collect(),
            loc: loc(1000 + k),
        });
    }
    let same_motion = s
        .motions
        .iter()
        .enumerate()
        .map(|(k, m)| {
            let mut members = m.clone();
            members.dedup();
            Group {
                members,
                loc: loc(2000 + k),
            }
        })
        .collect();
    PlanProblem {
        mission: "random".into(),
        parts: (0..s.parts).map(|p| format!("p{p}")).collect(),
        attachments: s
            .atts
            .iter()
            .enumerate()
            .map(|(i, parts)| Attachment {
                id: format!("a{i}"),
                parts: parts.iter().map(|p| format!("p{p}")).collect(),
                kind: None,
                reversible: s.reversible[i],
                undo: None,
                approach: None,
                alternative_approach: (i % 2 == 0).then_some(Direction::NegZ),
                loc: loc(500 + i),
            })
            .collect(),
        must_precede,
        stability_groups,
        same_motion,
    }
}

fn step_of_attachment(plan: &MissionPlan) -> HashMap<String, usize> {
    let mut of = HashMap::new();
    for s in &plan.steps {
        for a in &s.attachments {
            assert!(
                of.insert(a.to_string(), s.index).is_none(),
                "{a} appears twice"
            );
        }
    }
    of
}

fn level_of(plan: &MissionPlan) -> Vec<usize> {
    let mut level = vec![usize::MAX; plan.steps.len()];
    for (l, steps) in plan.levels.iter().enumerate() {
        for &s in steps {
            assert_eq!(level[s], usize::MAX, "step {s} in two levels");
            level[s] = l;
        }
    }
    assert!(level.iter().all(|&l| l != usize::MAX), "a step in no level");
    level
}

fn same_stability_group(p: &PlanProblem, a: usize, b: usize) -> bool {
    p.stability_groups
        .iter()
        .any(|g| g.members.contains(&a) && g.members.contains(&b))
}

fn check_plan(p: &PlanProblem, plan: &MissionPlan) {
    let of = step_of_attachment(plan);
    assert_eq!(
        of.len(),
        p.attachments.len(),
        "every attachment in one step"
    );
    let level = level_of(plan);
    for (i, s) in plan.steps.iter().enumerate() {
        assert_eq!(s.index, i);
        if i > 0 {
            assert!(level[i - 1] <= level[i], "total order sorted by level");
        }
    }
    for e in &p.must_precede {
        let (b, a) = (
            of[&p.attachments[e.before].id],
            of[&p.attachments[e.after].id],
        );
        if b == a {
            assert!(same_stability_group(p, e.before, e.after));
        } else {
            assert!(b < a, "total order breaks {} -> {}", e.before, e.after);
            assert!(level[b] < level[a], "a level is not an antichain");
        }
    }
    for e in &plan.edges {
        assert!(level[e.from] < level[e.to], "edge inside a level");
    }
    for s in plan.steps.iter().filter(|s| s.kind == StepKind::Place) {
        assert!(
            plan.edges
                .iter()
                .any(|e| e.from == s.index && plan.steps[e.to].kind == StepKind::Attach)
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn acyclic_missions_are_ordered(s in shape()) {
        let p = problem(&s, true);
        let plan = plan(&p).unwrap();
        check_plan(&p, &plan);
    }

    #[test]
    fn replanning_from_a_prefix_of_pi_continues_pi(s in shape(), cut in 0usize..40) {
        let p = problem(&s, true);
        let pi = plan(&p).unwrap();
        let index: HashMap<&str, usize> =
            p.attachments.iter().enumerate().map(|(i, a)| (a.id.as_str(), i)).collect();
        // Whole steps of pi, in pi's order.
        let done: Vec<usize> = pi.steps.iter()
            .take(cut)
            .flat_map(|s| s.attachments.iter().map(|a| index[a.as_str()]))
            .collect();
        let again = replan(&p, &done).unwrap();
        prop_assert!(again.contingency.is_none(), "{:?}", again.contingency);
        prop_assert_eq!(again.to_text(), pi.to_text());
        prop_assert_eq!(&again.levels, &pi.levels);
    }

    #[test]
    fn replanning_from_any_state_is_a_plan_or_no_plan(s in shape(), picks in proptest::collection::vec(0usize..30, 0..8)) {
        let p = problem(&s, true);
        let mut done: Vec<usize> = Vec::new();
        for a in picks.into_iter().map(|a| a % p.attachments.len()) {
            if !done.contains(&a) {
                done.push(a);
            }
        }
        match replan(&p, &done) {
            Ok(plan) => {
                let of = step_of_attachment_pending(&plan);
                for (i, a) in p.attachments.iter().enumerate() {
                    let pending = of.get(a.id.as_str()).copied().unwrap_or(0);
                    let undone = plan.steps.iter().any(|s| s.kind == StepKind::Undo && s.attachments.iter().any(|x| *x == a.id));
                    let expected = usize::from(!done.contains(&i) || undone);
                    prop_assert_eq!(pending, expected, "{} pending {} times", a.id, pending);
                }
                let _ = level_of(&plan);
            }
            Err(PlanError::NoPlan { blocks }) => prop_assert!(!blocks.is_empty()),
            Err(e) => prop_assert!(false, "unexpected {e}"),
        }
    }

    #[test]
    fn cyclic_missions_report_a_real_cycle(s in shape(), ring in proptest::collection::vec(0usize..30, 2..5)) {
        let mut p = problem(&s, false);
        p.stability_groups.clear();
        p.same_motion.clear();
        let n = p.attachments.len();
        let mut ring: Vec<usize> = ring.into_iter().map(|a| a % n).collect();
        ring.dedup();
        prop_assume!(ring.len() >= 2 && ring[0] != *ring.last().unwrap());
        for k in 0..ring.len() {
            let (before, after) = (ring[k], ring[(k + 1) % ring.len()]);
            p.must_precede.push(Precedence {
                before, after, blocked: before, part: "p0".into(), loc: loc(900 + k),
            });
        }
        let err = plan(&p).unwrap_err();
        let PlanError::Cycle { links } = &err else {
            return Err(TestCaseError::fail(format!("expected a cycle, got {err:?}")));
        };
        prop_assert!(!links.is_empty());
        for k in 0..links.len() {
            prop_assert_eq!(&links[k].to, &links[(k + 1) % links.len()].from);
            let CycleReason::BlockedBy { blocked, part, loc } = &links[k].reason else {
                return Err(TestCaseError::fail("not a blocked-by link"));
            };
            prop_assert_eq!(blocked, &links[k].from);
            let real = p.must_precede.iter().any(|e| {
                p.attachments[e.before].id == links[k].from
                    && p.attachments[e.after].id == links[k].to
                    && &e.part == part && &e.loc == loc
            });
            prop_assert!(real, "link {:?} is not a given relation", links[k]);
        }
        let msg = err.to_string();
        prop_assert!(msg.contains(&links[0].from), "{}", msg);
        prop_assert!(msg.contains("written at gen.yaml:"), "{}", msg);
    }
}

/// How many not-done attach steps each attachment appears in.
fn step_of_attachment_pending(plan: &MissionPlan) -> HashMap<&str, usize> {
    let mut of = HashMap::new();
    for s in plan
        .steps
        .iter()
        .filter(|s| s.kind == StepKind::Attach && !s.done)
    {
        for a in s
            .attachments
            .iter()
            .filter(|a| !s.done_attachments.contains(a))
        {
            *of.entry(a.as_str()).or_insert(0) += 1;
        }
    }
    of
}
