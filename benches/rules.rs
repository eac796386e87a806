//! Rule engine benchmarks: transitive closure of a 1,000-node chain and of seeded
//! random graphs (2,000 nodes, 3,000 and 6,000 edges), and one explain on the chain's
//! closure. Each closure is also run by raw datafrog (`datafrog_*`, the same semi-naive
//! join written by hand over `(u32, u32)` tuples), the substrate asmkb's engine is
//! measured against (issue #26: within 1.5x its time and 2x its memory). Before the
//! timings the bench prints, for each closure, the peak heap of one evaluation and the
//! bytes per derived fact, asmkb's and raw datafrog's (the counting allocator of
//! `asmkb::allocator`).
//!
//! `cargo bench --bench rules`

#[global_allocator]
static GLOBAL: asmkb::allocator::Counting<mimalloc::MiMalloc> =
    asmkb::allocator::Counting(mimalloc::MiMalloc);

use asmkb::rules::{Database, Limits, Model, Origin, Pred, Program, Source, Term, evaluate};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use std::time::Duration;

const TC: &str = "path(?x,?y) :- edge(?x,?y).\npath(?x,?z) :- path(?x,?y), edge(?y,?z).\n";

fn database(edges: &[(i64, i64)]) -> Database {
    let mut db = Database::new();
    let o = db.add_origin(Origin {
        file: "bench".into(),
        line: None,
    });
    for &(a, b) in edges {
        db.add(&Pred::name("edge"), &[Term::Int(a), Term::Int(b)], o);
    }
    db
}

fn chain() -> Vec<(i64, i64)> {
    (0..999).map(|i| (i, i + 1)).collect()
}

/// `m` distinct random edges over 2,000 nodes (xorshift, fixed seed).
fn random_graph(m: usize) -> Vec<(i64, i64)> {
    let mut s: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut next = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s % 2000) as i64
    };
    let mut edges = std::collections::BTreeSet::new();
    while edges.len() < m {
        let (a, b) = (next(), next());
        if a != b {
            edges.insert((a, b));
        }
    }
    edges.into_iter().collect()
}

fn closure(program: &Program, edges: &[(i64, i64)]) -> Model {
    evaluate(program, database(edges), &Limits::default()).unwrap()
}

/// The closure by hand in datafrog: `path(x,z) :- path(x,y), edge(y,z)` with `path`
/// keyed by its last node and `edge` by its first.
fn datafrog_closure(edges: &[(u32, u32)]) -> datafrog::Relation<(u32, u32)> {
    let mut it = datafrog::Iteration::new();
    let edge_by_src: datafrog::Relation<(u32, u32)> = edges.iter().copied().collect();
    let path_by_dst = it.variable::<(u32, u32)>("path_by_dst");
    path_by_dst.extend(edges.iter().map(|&(x, y)| (y, x)));
    while it.changed() {
        path_by_dst.from_join(&path_by_dst, &edge_by_src, |_y, &x, &z| (z, x));
    }
    path_by_dst.complete()
}

fn narrow(edges: &[(i64, i64)]) -> Vec<(u32, u32)> {
    edges.iter().map(|&(a, b)| (a as u32, b as u32)).collect()
}

/// Peak heap of one closure by each engine, and bytes per derived fact.
fn memory(name: &str, program: &Program, edges: &[(i64, i64)]) {
    let path = Pred::name("path");
    let db = database(edges);
    let m = asmkb::allocator::Meter::start();
    let model = closure_db(program, db);
    let ours = m.read().peak;
    let facts = model.count(&path);
    drop(model);
    let e = narrow(edges);
    let m = asmkb::allocator::Meter::start();
    let rel = datafrog_closure(&e);
    let theirs = m.read().peak;
    assert_eq!(
        rel.len(),
        facts,
        "{name}: both engines derive the same facts"
    );
    eprintln!(
        "{name}: {facts} facts; peak heap asmkb {:.1} MB ({:.0} B/fact), datafrog {:.1} MB ({:.0} B/fact), ratio {:.1}x",
        ours as f64 / 1e6,
        ours as f64 / facts as f64,
        theirs as f64 / 1e6,
        theirs as f64 / facts as f64,
        ours as f64 / theirs.max(1) as f64
    );
}

fn closure_db(program: &Program, db: Database) -> Model {
    evaluate(program, db, &Limits::default()).unwrap()
}

fn bench(c: &mut Criterion) {
    // as the binary does: freed memory stays in the process (src/allocator.rs)
    asmkb::allocator::keep_freed_memory();
    let program = Program::parse(&[Source::new("tc.dl", TC)]).unwrap();
    let path = Pred::name("path");
    let chain = chain();
    assert_eq!(closure(&program, &chain).count(&path), 499_500);
    let graph = random_graph(3000);
    let dense = random_graph(6000);
    memory("tc_chain_1000", &program, &chain);
    memory("tc_random_2000_3000", &program, &graph);
    memory("tc_random_2000_6000", &program, &dense);
    let (chain32, graph32, dense32) = (narrow(&chain), narrow(&graph), narrow(&dense));

    let mut g = c.benchmark_group("rules");
    g.sample_size(10).measurement_time(Duration::from_secs(8));
    g.bench_function("tc_chain_1000", |b| {
        b.iter(|| black_box(closure(&program, &chain)))
    });
    g.bench_function("tc_random_2000_3000", |b| {
        b.iter(|| black_box(closure(&program, &graph)))
    });
    g.bench_function("tc_random_2000_6000", |b| {
        b.iter(|| black_box(closure(&program, &dense)))
    });
    g.bench_function("datafrog_tc_chain_1000", |b| {
        b.iter(|| black_box(datafrog_closure(&chain32)))
    });
    g.bench_function("datafrog_tc_random_2000_3000", |b| {
        b.iter(|| black_box(datafrog_closure(&graph32)))
    });
    g.bench_function("datafrog_tc_random_2000_6000", |b| {
        b.iter(|| black_box(datafrog_closure(&dense32)))
    });
    let model = closure(&program, &chain);
    g.bench_function("explain_chain_path_0_999", |b| {
        b.iter(|| {
            black_box(
                model
                    .explain(&path, &[Term::Int(0), Term::Int(999)])
                    .unwrap(),
            )
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
