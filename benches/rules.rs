//! Rule engine benchmarks: transitive closure of a 1,000-node chain and of a seeded
//! random graph (2,000 nodes, 3,000 edges), and one explain on the chain's closure.
//!
//! `cargo bench --bench rules`

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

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

/// 3,000 distinct random edges over 2,000 nodes (xorshift, fixed seed).
fn random_graph() -> Vec<(i64, i64)> {
    let mut s: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut next = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s % 2000) as i64
    };
    let mut edges = std::collections::BTreeSet::new();
    while edges.len() < 3000 {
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

fn bench(c: &mut Criterion) {
    // as the binary does: freed memory stays in the process (src/allocator.rs)
    asmkb::allocator::keep_freed_memory();
    let program = Program::parse(&[Source::new("tc.dl", TC)]).unwrap();
    let path = Pred::name("path");
    let chain = chain();
    assert_eq!(closure(&program, &chain).count(&path), 499_500);
    let graph = random_graph();
    let n = closure(&program, &graph).count(&path);
    eprintln!("random graph closure: {n} facts");

    let mut g = c.benchmark_group("rules");
    g.sample_size(10).measurement_time(Duration::from_secs(8));
    g.bench_function("tc_chain_1000", |b| {
        b.iter(|| black_box(closure(&program, &chain)))
    });
    g.bench_function("tc_random_2000_3000", |b| {
        b.iter(|| black_box(closure(&program, &graph)))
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
