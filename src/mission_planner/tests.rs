//! The shared subassemblies against a naive recomputation, on generated missions.

use std::collections::{HashMap, HashSet};

use petgraph::unionfind::UnionFind;

use super::subassembly::Components;
use super::{
    Attachment, Group, MissionPlan, PlanProblem, Precedence, StepKind, Subassembly, plan, replan,
    to_strings,
};
use crate::generate::{GenSpec, Shape, generate};
use crate::mission::{Direction, parse_mission};

/// An attachment before indexing: id, parts, type.
type Decl = (String, Vec<String>, String);

/// A generated mission as a plan problem, the simple way: for each blocked-by (a, p), a
/// must precede every other attachment involving p; stability groups from the file.
/// `edit` may change the attachments (e.g. split one into a same-motion group) first.
fn generated(
    shape: Shape,
    parts: usize,
    fasteners: usize,
    edit: impl FnOnce(&mut Vec<Decl>, &mut Vec<Vec<String>>),
) -> PlanProblem {
    let file = "generated.yaml";
    let text = generate(&GenSpec {
        parts,
        seed: 3,
        shape,
        fasteners,
    });
    let m = parse_mission(file, &text).expect("a generated mission parses");
    let mut decls: Vec<Decl> = m
        .attachments
        .iter()
        .map(|a| {
            let parts = a.parts.iter().map(|p| p.value.clone()).collect();
            let kind = a.kind.as_ref().map_or(String::new(), |k| k.value.clone());
            (a.id.value.clone(), parts, kind)
        })
        .collect();
    let mut same_motion: Vec<Vec<String>> = Vec::new();
    edit(&mut decls, &mut same_motion);
    let index = |id: &str| decls.iter().position(|d| d.0 == id);
    let loc = |line: usize| crate::diag::Location::new(file, line, 1);
    let mut must_precede = Vec::new();
    for b in &m.blocked_by {
        let blocked: Vec<usize> = match index(&b.attachment.value) {
            Some(a) => vec![a],
            // split into a same-motion group: every member is blocked
            None => (0..decls.len())
                .filter(|&j| decls[j].0.starts_with(&format!("{}.", b.attachment.value)))
                .collect(),
        };
        for &a in &blocked {
            for (j, other) in decls.iter().enumerate() {
                if j != a && other.1.contains(&b.part.value) {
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
    }
    let group = |members: &[String], line| Group {
        members: members.iter().filter_map(|m| index(m)).collect(),
        loc: loc(line),
    };
    PlanProblem {
        mission: m.name.clone(),
        parts: m.parts.iter().map(|p| p.id.value.clone()).collect(),
        attachments: decls
            .iter()
            .enumerate()
            .map(|(i, (id, parts, kind))| {
                let screwing = kind == "screwing";
                Attachment {
                    id: id.clone(),
                    parts: parts.clone(),
                    kind: Some(kind.clone()),
                    reversible: screwing,
                    undo: screwing.then(|| "unscrewing".to_string()),
                    approach: Some(Direction::NegZ),
                    alternative_approach: None,
                    loc: loc(i + 1),
                }
            })
            .collect(),
        must_precede,
        stability_groups: m
            .stability_groups
            .iter()
            .map(|g| {
                let members: Vec<String> = g.members.iter().map(|s| s.value.clone()).collect();
                group(&members, g.loc.line)
            })
            .collect(),
        same_motion: same_motion
            .iter()
            .enumerate()
            .map(|(k, g)| group(g, 100_000 + k))
            .collect(),
    }
}

/// Every fifth tile's screw driven through the tile into the one below as two
/// attachments of one motion, without the tile's placing (so a placement is needed).
fn with_motions(decls: &mut Vec<Decl>, same_motion: &mut Vec<Vec<String>>) {
    let mut out = Vec::with_capacity(decls.len());
    for (id, parts, kind) in decls.drain(..) {
        let tile: Option<usize> = id
            .strip_prefix('f')
            .or_else(|| id.strip_prefix('p'))
            .and_then(|rest| rest.split('_').next())
            .and_then(|n| n.parse().ok());
        match tile {
            Some(t) if t % 5 == 0 && id.starts_with('p') => {}
            Some(t) if t % 5 == 0 && id.ends_with("_0") && parts.len() == 3 => {
                let (a, b) = (format!("{id}.1"), format!("{id}.2"));
                out.push((
                    a.clone(),
                    vec![parts[0].clone(), parts[1].clone()],
                    kind.clone(),
                ));
                out.push((b.clone(), vec![parts[0].clone(), parts[2].clone()], kind));
                same_motion.push(vec![a, b]);
            }
            _ => out.push((id, parts, kind)),
        }
    }
    *decls = out;
}

/// The subassemblies of `plan`'s steps recomputed from scratch at every step: a
/// union-find over the attachments made and the placements done by then.
fn naive_subassemblies(p: &PlanProblem, plan: &MissionPlan) -> Vec<Vec<String>> {
    let index: HashMap<&str, usize> = p
        .parts
        .iter()
        .enumerate()
        .map(|(i, q)| (q.as_str(), i))
        .collect();
    let part = |name: &String| index[name.as_str()];
    let att = |id: &str| p.attachments.iter().find(|a| a.id == id).unwrap();
    let mut made: HashSet<String> = HashSet::new();
    let mut placed: Vec<Vec<String>> = Vec::new();
    let mut out = Vec::new();
    for step in &plan.steps {
        let around: Vec<String> = match step.kind {
            StepKind::Attach => {
                made.extend(step.attachments.iter().map(|a| a.to_string()));
                to_strings(&step.parts)
            }
            StepKind::Place => {
                placed.push(to_strings(&step.parts));
                to_strings(&step.parts)
            }
            StepKind::Undo => {
                step.attachments.iter().for_each(|a| {
                    made.remove(a.as_str());
                });
                let rest = step.attachments.iter();
                rest.flat_map(|a| att(a).parts[1..].to_vec()).collect()
            }
        };
        let mut uf = UnionFind::<usize>::new(p.parts.len());
        let joined = p.attachments.iter().filter(|a| made.contains(&a.id));
        for parts in joined.map(|a| &a.parts).chain(&placed) {
            for q in &parts[1..] {
                uf.union(part(&parts[0]), part(q));
            }
        }
        let roots: HashSet<usize> = around.iter().map(|q| uf.find(part(q))).collect();
        let mut members: Vec<String> = (0..p.parts.len())
            .filter(|&q| roots.contains(&uf.find(q)))
            .map(|q| p.parts[q].clone())
            .collect();
        members.sort();
        out.push(members);
    }
    out
}

/// Every step's subassembly is the naive one, through every accessor.
fn check(p: &PlanProblem, plan: &MissionPlan) {
    let naive = naive_subassemblies(p, plan);
    assert_eq!(naive.len(), plan.steps.len());
    for (step, want) in plan.steps.iter().zip(&naive) {
        let got = &step.subassembly;
        let at = format!(
            "step {} ({:?} {:?})",
            step.index, step.kind, step.attachments
        );
        assert_eq!(&got.to_vec(), want, "{at}");
        assert_eq!(got.len(), want.len(), "{at}");
        assert_eq!(got.is_empty(), want.is_empty(), "{at}");
        assert!(got.iter().eq(want.iter().map(String::as_str)), "{at}");
        assert_eq!(got.join("+"), want.join("+"), "{at}");
        assert_eq!(*got, Subassembly::from_names(want.iter().cloned()), "{at}");
        assert_eq!(got.clone(), *got, "{at}");
        for q in want.iter().take(3).chain(want.last()) {
            assert!(got.contains(q), "{at}: {q}");
        }
        let outside = (want.len() < p.parts.len()).then(|| {
            let inside: HashSet<&String> = want.iter().collect();
            p.parts.iter().find(|q| !inside.contains(q))
        });
        if let Some(Some(q)) = outside {
            assert!(!got.contains(q), "{at}: {q}");
        }
    }
}

/// The attachments of the first `k` steps of `plan`, in order.
fn prefix(p: &PlanProblem, plan: &MissionPlan, k: usize) -> Vec<usize> {
    let index = |id: &str| p.attachments.iter().position(|a| a.id == id).unwrap();
    plan.attachments_of_first(k)
        .iter()
        .map(|a| index(a))
        .collect()
}

#[test]
fn the_attachments_of_the_first_steps_are_in_plan_order() {
    let p = generated(Shape::Tree, 40, 1, |_, _| {});
    let pi = plan(&p).unwrap();
    assert!(pi.attachments_of_first(0).is_empty());
    let all = pi.attachments_of_first(pi.steps.len());
    assert_eq!(all.len(), p.attachments.len(), "every attachment once");
    assert_eq!(
        all,
        pi.attachments_of_first(pi.steps.len() + 5),
        "k past the end"
    );
    let two = pi.attachments_of_first(2);
    let first = &pi.steps[0].attachments;
    assert_eq!(two.len(), first.len() + pi.steps[1].attachments.len());
    assert!(
        two.iter().zip(first).all(|(a, b)| a == b.as_str()),
        "step 0's first"
    );
    assert_eq!(all[..two.len()], two[..], "a prefix of the whole");
}

#[test]
fn chain_plan_subassemblies_are_the_naive_ones() {
    let p = generated(Shape::Chain, 400, 1, |_, _| {});
    assert!(p.attachments.len() > 300);
    let pi = plan(&p).unwrap();
    assert_eq!(pi.steps.last().unwrap().subassembly.len(), p.parts.len());
    check(&p, &pi);
    // consistent states: pi with the done steps marked
    for k in [1, pi.steps.len() / 2, pi.steps.len()] {
        let r = replan(&p, &prefix(&p, &pi, k)).unwrap();
        assert!(r.contingency.is_none());
        check(&p, &r);
    }
}

#[test]
fn chain_replan_with_a_run_of_undos_has_the_naive_subassemblies() {
    let p = generated(Shape::Chain, 400, 1, |_, _| {});
    let pi = plan(&p).unwrap();
    // the attachments of the first ten steps, then screws ahead of their tiles'
    // placings: each is undone
    let index = |id: &str| p.attachments.iter().position(|a| a.id == id).unwrap();
    let mut done = prefix(&p, &pi, 10);
    done.extend([40, 7, 90, 91, 150].map(|t| index(&format!("f{t}_0"))));
    let r = replan(&p, &done).unwrap();
    let c = r.contingency.as_ref().expect("a contingency");
    assert!(c.undone.len() >= 4, "{:?}", c.undone);
    let undos = r.steps.iter().filter(|s| s.kind == StepKind::Undo).count();
    assert_eq!(undos, c.undone.len());
    check(&p, &r);
}

#[test]
fn chain_pi_hat_has_the_naive_subassemblies() {
    let mut p = generated(Shape::Chain, 400, 1, |_, _| {});
    p.attachments
        .iter_mut()
        .for_each(|a| a.alternative_approach = Some(Direction::PosZ));
    let pi = plan(&p).unwrap();
    let index = |id: &str| p.attachments.iter().position(|a| a.id == id).unwrap();
    let mut done = prefix(&p, &pi, 6);
    done.extend([index("p30"), index("f60_0")]);
    let r = replan(&p, &done).unwrap();
    assert!(r.contingency.is_some());
    check(&p, &r);
}

#[test]
fn placements_stability_groups_and_trees_have_the_naive_subassemblies() {
    for shape in [Shape::Chain, Shape::Tree, Shape::Layered, Shape::Random] {
        let p = generated(shape, 240, 2, with_motions);
        assert!(!p.same_motion.is_empty() && !p.stability_groups.is_empty());
        let pi = plan(&p).unwrap();
        assert!(
            pi.steps.iter().any(|s| s.kind == StepKind::Place),
            "{shape:?}"
        );
        check(&p, &pi);
        let r = replan(&p, &prefix(&p, &pi, pi.steps.len() / 3)).unwrap();
        check(&p, &r);
        // the second attachment of a motion done before the first, and a screw done
        // before its tile's placing: both undone
        let index = |id: &str| p.attachments.iter().position(|a| a.id == id).unwrap();
        let mut done = prefix(&p, &pi, 4);
        done.extend([index("f20_0.2"), index("f33_1")]);
        let r = replan(&p, &done).unwrap();
        assert_eq!(r.contingency.as_ref().unwrap().undone.len(), 2, "{shape:?}");
        check(&p, &r);
    }
}

#[test]
fn subassemblies_compare_as_part_sets() {
    let a = Subassembly::from_names(["pC", "pA", "pB", "pA"]);
    assert_eq!(a.to_vec(), ["pA", "pB", "pC"]);
    assert_eq!(a.join("+"), "pA+pB+pC");
    assert_eq!(format!("{a:?}"), r#"Subassembly["pA", "pB", "pC"]"#);
    assert_eq!(a, Subassembly::from_names(["pB", "pC", "pA"]));
    assert_ne!(a, Subassembly::from_names(["pB", "pC", "pD"]));
    assert_ne!(a, Subassembly::from_names(["pB", "pC"]));
    let empty = Subassembly::from_names(Vec::<String>::new());
    assert!(empty.is_empty() && empty.iter().next().is_none() && empty.join("+").is_empty());
    // the same set from one table, built two ways
    let names: Vec<String> = (0..100).map(|i| format!("p{i:03}")).collect();
    let mut one = Components::new(&names);
    let mut two = Components::new(&names);
    let all: Vec<u32> = (0..100).collect();
    for i in 1..100 {
        one.join(&[0, i]);
        one.subassembly(&[0]);
        two.join(&[99 - i, 99]);
    }
    assert_eq!(one.subassembly(&[5]), two.subassembly(&all));
    assert_eq!(one.subassembly(&[5]).to_vec(), names);
}

#[test]
fn a_long_chain_of_pieces_drops_and_lists_without_recursion() {
    // 200,000 nested pieces would overflow a test thread's stack if dropping or listing
    // recursed
    let n = 200_000;
    let names: Vec<String> = (0..n).map(|i| format!("p{i}")).collect();
    let mut c = Components::new(&names);
    let mut last = None;
    for i in 1..n as u32 {
        c.join(&[i - 1, i]);
        last = Some(c.subassembly(&[i]));
    }
    let last = last.unwrap();
    assert_eq!(last.len(), n);
    assert_eq!(last.iter().count(), n);
    drop(c);
    drop(last);
}

/// Each edge's blocked-by reasons, recomputed naively: every must-precede link between
/// two steps gives one reason to the edge from the step of its `before` to the step of
/// its `after` (or to that step's placement), in link order.
fn naive_reasons(p: &PlanProblem, plan: &MissionPlan) -> HashMap<(usize, usize), Vec<String>> {
    let mut step_of: HashMap<&str, usize> = HashMap::new();
    for s in &plan.steps {
        for a in &s.attachments {
            step_of.insert(a.as_str(), s.index);
        }
    }
    let placement: HashMap<usize, usize> = plan
        .edges
        .iter()
        .filter(|e| e.reasons.as_slice() == [super::EdgeReason::Placement])
        .map(|e| (e.to, e.from))
        .collect();
    let mut want: HashMap<(usize, usize), Vec<String>> = HashMap::new();
    for e in &p.must_precede {
        let (from, to) = (
            step_of[p.attachments[e.before].id.as_str()],
            step_of[p.attachments[e.after].id.as_str()],
        );
        if from != to {
            let to = placement.get(&to).copied().unwrap_or(to);
            let why = format!("{} {} {}", p.attachments[e.blocked].id, e.part, e.loc);
            want.entry((from, to)).or_default().push(why);
        }
    }
    want
}

fn check_reasons(p: &PlanProblem, plan: &MissionPlan) {
    let mut got: HashMap<(usize, usize), Vec<String>> = HashMap::new();
    for e in &plan.edges {
        for r in &e.reasons {
            if let super::EdgeReason::BlockedBy { blocked, part, loc } = r {
                let why = format!("{blocked} {part} {loc}");
                got.entry((e.from, e.to)).or_default().push(why);
            }
        }
    }
    assert_eq!(got, naive_reasons(p, plan));
}

#[test]
fn edge_reasons_are_the_naive_ones_whatever_the_order_of_the_links() {
    for shape in [Shape::Layered, Shape::Random, Shape::Tree] {
        let mut p = generated(shape, 300, 1, with_motions);
        assert!(p.must_precede.len() > 100, "{shape:?}: enough links");
        check_reasons(&p, &plan(&p).unwrap());
        // the links in another order than the steps': reversed, then interleaved
        p.must_precede.reverse();
        check_reasons(&p, &plan(&p).unwrap());
        let n = p.must_precede.len();
        let mut shuffled = Vec::with_capacity(n);
        for k in 0..n.div_ceil(2) {
            shuffled.push(p.must_precede[k].clone());
            if k + n.div_ceil(2) < n {
                shuffled.push(p.must_precede[k + n.div_ceil(2)].clone());
            }
        }
        p.must_precede = shuffled;
        check_reasons(&p, &plan(&p).unwrap());
    }
}
