//! KB load throughput: parse a generated Turtle file of 1,000,000 triples, check its
//! terms, and bulk-load it into the in-memory store (`KnowledgeBase::load`).
//!
//! Run: `cargo bench --bench load` (figures in BENCHMARKS.md).

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::fmt::Write as _;
use std::path::Path;

use asmkb::kb::{KbSources, KnowledgeBase};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

/// A catalog-shaped Turtle file: part types with features and dimensions, and
/// mission-like individuals, `n` triples in all.
fn generate(n: usize) -> String {
    let mut s = String::with_capacity(n * 80);
    s.push_str("@prefix ex: <http://example.org/gen#> .\n@prefix xsd: <http://www.w3.org/2001/XMLSchema#> .\n@prefix rdfs: <http://www.w3.org/2000/01/rdf-schema#> .\n");
    let mut i = 0usize;
    let mut written = 0usize;
    while written < n {
        let _ = writeln!(
            s,
            "ex:part{i} a ex:Type{t} ; rdfs:label \"part {i}\" ; ex:feature ex:f{i} .\nex:f{i} a ex:Bore ; ex:diameter {d}.{r} ; ex:length {l}.0 .",
            t = i % 97,
            d = 2 + i % 20,
            r = i % 10,
            l = 5 + i % 50
        );
        written += 6;
        i += 1;
    }
    s
}

fn bench_load(c: &mut Criterion) {
    // as the binary does: freed memory stays in the process (src/allocator.rs)
    asmkb::allocator::keep_freed_memory();
    let n = 1_000_002; // 6 triples per generated entity
    let dir = tempfile::tempdir().expect("temp dir");
    let file = dir.path().join("generated.ttl");
    std::fs::write(&file, generate(n)).expect("write");
    let mut sources = KbSources::new(Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf());
    sources.shipped = false;
    sources.extra = vec![file];
    let (kb, _) = KnowledgeBase::load(&sources).expect("loads");
    assert_eq!(kb.len(), n);
    drop(kb);

    let mut g = c.benchmark_group("kb_load");
    g.sample_size(10);
    g.throughput(Throughput::Elements(n as u64));
    g.bench_function("turtle_1m_triples", |b| {
        b.iter(|| KnowledgeBase::load(&sources).expect("loads"))
    });
    g.finish();
}

criterion_group!(benches, bench_load);
criterion_main!(benches);
