//! Behavior-tree benchmarks: one tick of a 1,000-leaf Sequence, parse+build of a
//! 1,000-node XML, synthesis of a ~200-primitive plan.

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::hint::black_box;

use asmkb::bt::{Ports, Status, Tree, World, read_xml, synthesize};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

#[path = "../tests/bt_common/mod.rs"]
mod bt_common;

struct Nop(u64);

impl World for Nop {
    fn tick_action(&mut self, _: &str, _: &mut Ports<'_>) -> Status {
        self.0 += 1;
        Status::Success
    }
    fn check_condition(&mut self, _: &str, _: &Ports<'_>) -> bool {
        true
    }
}

fn flat_xml(leaves: usize) -> String {
    let mut body = String::from("  <BehaviorTree ID=\"Main\">\n    <Sequence>\n");
    for i in 0..leaves {
        body.push_str(&format!("      <A key=\"k{i}\"/>\n"));
    }
    body.push_str("    </Sequence>\n  </BehaviorTree>");
    bt_common::test_xml(&body)
}

/// About `nodes` nodes: Fallback(C1, Sequence(A, B)) groups under one Sequence.
fn mixed_xml(nodes: usize) -> String {
    let mut body = String::from("  <BehaviorTree ID=\"Main\">\n    <Sequence>\n");
    for i in 0..nodes / 5 {
        body.push_str(&format!(
            "      <Fallback name=\"g{i}\">\n        <C1 key=\"c{i}\"/>\n        <Sequence>\n          <A key=\"{{a{i}}}\"/>\n          <B key=\"b{i}\"/>\n        </Sequence>\n      </Fallback>\n"
        ));
    }
    body.push_str("    </Sequence>\n  </BehaviorTree>");
    bt_common::test_xml(&body)
}

fn bench(c: &mut Criterion) {
    // as the binary does: freed memory stays in the process (src/allocator.rs)
    asmkb::allocator::keep_freed_memory();
    let doc = read_xml(&flat_xml(1000)).unwrap();
    let mut tree = Tree::build(&doc).unwrap();
    let mut w = Nop(0);
    let mut g = c.benchmark_group("bt");
    g.throughput(Throughput::Elements(1000));
    g.bench_function("tick_sequence_1000_leaves", |b| {
        b.iter(|| black_box(tree.tick_once(&mut w)))
    });
    g.finish();

    let xml = mixed_xml(1000);
    let n = read_xml(&xml).unwrap().node_count();
    assert!((990..=1010).contains(&n), "{n}");
    c.bench_function("parse_build_1000_node_xml", |b| {
        b.iter(|| {
            let doc = read_xml(black_box(&xml)).unwrap();
            black_box(Tree::build_validated(&doc).unwrap())
        })
    });

    let plan = bt_common::chain_plan(27);
    assert!(plan.primitives.len() >= 195, "{}", plan.primitives.len());
    let policy = bt_common::paper_policy();
    c.bench_function("synthesize_200_primitive_plan", |b| {
        b.iter(|| black_box(synthesize(black_box(&plan), &policy).unwrap()))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
