//! Mission planner benchmarks on seeded random acyclic missions (a random DAG over the
//! attachments: links only go forward in a random permutation).
//!
//! - `order/10000`: [`order`] (cycle checks, complexes, placements, levels, total
//!   order; by indices) on 10,000 attachments in modules of 20 parts (each module a tree
//!   of two-part attachments), 3 random must-precede links per attachment (30,000), 1%
//!   in stability runs, 50 same-motion pairs.
//! - `plan/10000`: [`plan`] on the same: the ordering plus the named steps, their
//!   subassemblies and the 30,000 labelled edges.
//! - `plan_one_product/10000`: the same, but all parts form one product, so the
//!   subassemblies in the output grow to the whole product (output size is quadratic).
//! - `replan/1000/*`: a 1,000-attachment mission (modules of 20 parts) from a
//!   consistent state (half of pi done), from a reversible deviation (undo) and from an
//!   irreversible one (pi-hat); `replan_one_product/1000/*` the same on one product.
//!
//! Run: `cargo bench --bench mission_planner`. On a busy machine wall-clock figures
//! mostly measure the other processes; `MISSION_PLANNER_CPU=1 cargo bench --bench
//! mission_planner` prints the CPU time this thread spends per call instead (median of
//! 30 runs, from `/proc/thread-self/schedstat`, Linux only); `MISSION_PLANNER_CPU=order`
//! runs only the figures whose name contains `order`.

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::hint::black_box;

use asmkb::diag::Location;
use asmkb::mission::Direction;
use asmkb::mission_planner::{Attachment, Group, PlanProblem, Precedence, order, plan, replan};
use criterion::{Criterion, criterion_group};

/// splitmix64: a small seeded generator (no dependency needed).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }

    fn permutation(&mut self, n: usize) -> Vec<usize> {
        let mut p: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            p.swap(i, self.below(i + 1));
        }
        p
    }
}

const MODULE: usize = 20;

/// A random acyclic mission with `n` attachments.
fn mission(n: usize, seed: u64, one_product: bool) -> PlanProblem {
    let mut rng = Rng(seed);
    let loc = |line: usize| Location::new("bench.yaml", line, 1);
    let parts: Vec<String> = (0..=n).map(|p| format!("p{p}")).collect();
    let attachments: Vec<Attachment> = (0..n)
        .map(|i| {
            let new = i + 1;
            let start = if one_product {
                0
            } else {
                new / MODULE * MODULE
            };
            let base = match (new - start, new < n) {
                (0, true) => new + 1,
                (0, false) => new - 1,
                (k, _) => start + rng.below(k),
            };
            Attachment {
                id: format!("a{i}"),
                parts: vec![parts[new].clone(), parts[base].clone()],
                kind: Some("screwing".into()),
                reversible: i % 3 != 0,
                undo: (i % 3 != 0).then(|| "unscrewing".into()),
                approach: Some(Direction::NegZ),
                alternative_approach: (i % 2 == 0).then_some(Direction::PosZ),
                loc: loc(i + 1),
            }
        })
        .collect();
    let perm = rng.permutation(n);
    let mut must_precede = Vec::with_capacity(3 * n);
    for i in 0..n.saturating_sub(1) {
        for _ in 0..3 {
            let j = i + 1 + rng.below(n - i - 1);
            let (before, after) = (perm[i], perm[j]);
            must_precede.push(Precedence {
                before,
                after,
                blocked: before,
                part: attachments[after].parts[0].clone(),
                loc: loc(n + i + 1),
            });
        }
    }
    let stability_groups = (0..n / 300)
        .map(|k| {
            let start = k * 300 + rng.below(290);
            Group {
                members: perm[start..start + 3].to_vec(),
                loc: loc(5 * n + k),
            }
        })
        .collect();
    let same_motion = (0..50.min(n / 200))
        .map(|k| {
            let start = k * 200 + 150 + rng.below(40);
            Group {
                members: perm[start..start + 2].to_vec(),
                loc: loc(6 * n + k),
            }
        })
        .collect();
    PlanProblem {
        mission: "bench".into(),
        parts,
        attachments,
        must_precede,
        stability_groups,
        same_motion,
    }
}

/// A deviation: an attachment done while an attachment that must precede it is not.
fn deviation(p: &PlanProblem, reversible: bool) -> usize {
    p.must_precede
        .iter()
        .map(|e| e.after)
        .find(|&a| p.attachments[a].reversible == reversible)
        .expect("a deviation")
}

fn bench_plan(c: &mut Criterion) {
    let p = mission(10_000, 7, false);
    c.bench_function("order/10000", |b| b.iter(|| order(black_box(&p)).unwrap()));
    c.bench_function("plan/10000", |b| b.iter(|| plan(black_box(&p)).unwrap()));
    let p = mission(10_000, 7, true);
    c.bench_function("plan_one_product/10000", |b| {
        b.iter(|| plan(black_box(&p)).unwrap())
    });
}

fn bench_replan(c: &mut Criterion) {
    replan_group(c, "replan/1000", mission(1_000, 11, false));
    replan_group(c, "replan_one_product/1000", mission(1_000, 11, true));
}

fn replan_group(c: &mut Criterion, name: &str, p: PlanProblem) {
    let pi = plan(&p).unwrap();
    let index = |id: &str| p.attachments.iter().position(|a| a.id == id).unwrap();
    let prefix: Vec<usize> = pi.steps[..pi.steps.len() / 2]
        .iter()
        .flat_map(|s| s.attachments.iter().map(|a| index(a)))
        .collect();
    c.bench_function(&format!("{name}/consistent"), |b| {
        b.iter(|| replan(black_box(&p), black_box(&prefix)).unwrap())
    });
    let undo = [deviation(&p, true)];
    let r = replan(&p, &undo).unwrap();
    assert!(r.contingency.is_some());
    c.bench_function(&format!("{name}/undo"), |b| {
        b.iter(|| replan(black_box(&p), black_box(&undo)).unwrap())
    });
    let mut q = p.clone();
    for a in q.attachments.iter_mut() {
        a.alternative_approach = Some(Direction::PosZ);
    }
    let hat = [deviation(&q, false)];
    let r = replan(&q, &hat).unwrap();
    assert!(r.contingency.is_some());
    c.bench_function(&format!("{name}/pi-hat"), |b| {
        b.iter(|| replan(black_box(&q), black_box(&hat)).unwrap())
    });
}

criterion_group!(benches, bench_plan, bench_replan);

/// CPU nanoseconds this thread has run (the yield makes the kernel account the
/// running slice first).
fn thread_cpu_ns() -> Option<u64> {
    std::thread::yield_now();
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    text.split_whitespace().next()?.parse().ok()
}

fn cpu_median(name: &str, mut f: impl FnMut()) {
    let filter = std::env::var("MISSION_PLANNER_CPU").unwrap_or_default();
    if !name.contains(filter.as_str()) && filter != "1" {
        return;
    }
    f();
    let mut runs: Vec<u64> = (0..30)
        .filter_map(|_| {
            let t0 = thread_cpu_ns()?;
            f();
            Some(thread_cpu_ns()? - t0)
        })
        .collect();
    runs.sort_unstable();
    match runs.get(runs.len() / 2) {
        Some(ns) => println!("{name:32} {:8.3} ms CPU", *ns as f64 / 1e6),
        None => println!("{name:32} (no /proc/thread-self/schedstat)"),
    }
}

fn cpu_report() {
    let p = mission(10_000, 7, false);
    cpu_median("calibrate: petgraph 10k/30k+toposort", || {
        let mut g = petgraph::graph::DiGraph::<(), ()>::with_capacity(10_000, 30_000);
        let nodes: Vec<_> = (0..10_000).map(|_| g.add_node(())).collect();
        for e in &p.must_precede {
            g.add_edge(nodes[e.before], nodes[e.after], ());
        }
        black_box(petgraph::algo::toposort(&g, None).unwrap());
    });
    cpu_median("order/10000", || drop(black_box(order(&p).unwrap())));
    cpu_median("plan/10000", || drop(black_box(plan(&p).unwrap())));
    let q = mission(10_000, 7, true);
    cpu_median("plan_one_product/10000", || {
        drop(black_box(plan(&q).unwrap()))
    });
    for (name, one) in [("replan/1000", false), ("replan_one_product/1000", true)] {
        let p = mission(1_000, 11, one);
        let pi = plan(&p).unwrap();
        let index = |id: &str| p.attachments.iter().position(|a| a.id == id).unwrap();
        let prefix: Vec<usize> = pi.steps[..pi.steps.len() / 2]
            .iter()
            .flat_map(|s| s.attachments.iter().map(|a| index(a)))
            .collect();
        cpu_median(&format!("{name}/consistent"), || {
            drop(black_box(replan(&p, &prefix).unwrap()))
        });
        let undo = [deviation(&p, true)];
        cpu_median(&format!("{name}/undo"), || {
            drop(black_box(replan(&p, &undo).unwrap()))
        });
        let mut q = p.clone();
        q.attachments
            .iter_mut()
            .for_each(|a| a.alternative_approach = Some(Direction::PosZ));
        let hat = [deviation(&q, false)];
        cpu_median(&format!("{name}/pi-hat"), || {
            drop(black_box(replan(&q, &hat).unwrap()))
        });
    }
}

fn main() {
    // as the binary does: freed memory stays in the process (src/allocator.rs)
    asmkb::allocator::keep_freed_memory();
    if std::env::var_os("MISSION_PLANNER_CPU").is_some() {
        cpu_report();
        return;
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}
