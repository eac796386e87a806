//! Deriving blocked approaches for a generated assembly of 1,000 parts: 100 columns
//! (10 x 10, 30 mm apart) of 5 stacked 20 x 20 x 5 tiles, each tile but the first held
//! by a 2 x 8 pin through it into the tile below; every part comes down (-z) into place.
//! Target: at most 100 ms for the whole derivation (scene with BVH + 1,000 casts).

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::hint::black_box;
use std::time::Instant;

use asmkb::geometry::{ApproachQuery, Pose, Primitive, Scene, ShapeSpec, blocked_approaches};
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;

fn assembly() -> (Vec<(asmkb::geometry::Solid, Pose)>, Vec<ApproachQuery>) {
    let tile = ShapeSpec::new(Primitive::Cuboid {
        width: 20.0,
        length: 20.0,
        height: 5.0,
    })
    .build()
    .unwrap();
    let pin = ShapeSpec::new(Primitive::Cylinder {
        radius: 1.0,
        height: 8.0,
    })
    .build()
    .unwrap();
    let mut bodies = Vec::new();
    let mut queries = Vec::new();
    let down = Vector3::new(0.0, 0.0, -1.0);
    for i in 0..10 {
        for j in 0..10 {
            let (x, y) = (i as f64 * 30.0, j as f64 * 30.0);
            let mut below: Option<usize> = None;
            for k in 0..5 {
                let t = bodies.len();
                bodies.push((tile.clone(), Pose::translation(x, y, k as f64 * 5.0 + 2.5)));
                queries.push(ApproachQuery {
                    moving: t,
                    passive: below.into_iter().collect(),
                    direction: down,
                });
                // a pin through this tile into the one below (top flush with this tile)
                let p = bodies.len();
                bodies.push((
                    pin.clone(),
                    Pose::translation(x + 5.0, y + 5.0, k as f64 * 5.0 + 1.0),
                ));
                queries.push(ApproachQuery {
                    moving: p,
                    passive: vec![t],
                    direction: down,
                });
                below = Some(t);
            }
        }
    }
    (bodies, queries)
}

fn derive(bodies: &[(asmkb::geometry::Solid, Pose)], queries: &[ApproachQuery]) -> usize {
    let scene = Scene::new(bodies);
    blocked_approaches(&scene, queries)
        .iter()
        .map(|r| r.blockers.len())
        .sum()
}

fn bench(c: &mut Criterion) {
    // as the binary does: freed memory stays in the process (src/allocator.rs)
    asmkb::allocator::keep_freed_memory();
    let (bodies, queries) = assembly();
    assert_eq!(bodies.len(), 1000);
    let t = Instant::now();
    let blocks = derive(&bodies, &queries);
    eprintln!(
        "geometry: 1,000 parts, {} casts, {blocks} derived blocks in {:.1} ms (one run)",
        queries.len(),
        t.elapsed().as_secs_f64() * 1000.0
    );
    // per column: tile k is blocked by the 4-k tiles above and the pins k+2.. (pin k+1
    // already reaches into it, a mate); pin k likewise: 16 + 16
    assert_eq!(blocks, 3200);
    c.bench_function("geometry/blocked_approaches_1000_parts", |b| {
        b.iter(|| derive(black_box(&bodies), black_box(&queries)))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
