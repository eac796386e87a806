//! The counting allocator behind `asmkb bench`'s memory per stage: what a `Meter`
//! reports must follow what the code really holds.

#[global_allocator]
static GLOBAL: asmkb::allocator::Counting<std::alloc::System> =
    asmkb::allocator::Counting(std::alloc::System);

use asmkb::allocator::Meter;
use std::hint::black_box;

// One test function: a meter measures the whole process, so two tests running at once
// on two threads would read each other's allocations.
#[test]
fn a_meter_follows_what_the_code_holds() {
    a_meter_sees_the_peak_and_what_is_still_held();
    growing_a_vector_counts_its_final_size_once();
}

fn a_meter_sees_the_peak_and_what_is_still_held() {
    let m = Meter::start();
    let big: Vec<u8> = black_box(vec![1u8; 8 << 20]);
    let held: Vec<u64> = black_box(vec![7u64; 1 << 18]); // 2 MiB
    drop(big);
    let u = m.read();
    assert!(u.peak >= (8 << 20) + (2 << 20), "peak {} too small", u.peak);
    // the 8 MiB are freed, the 2 MiB are held
    assert!(u.retained >= 2 << 20, "retained {}", u.retained);
    assert!(
        u.retained < 8 << 20,
        "retained {} counts freed memory",
        u.retained
    );
    black_box(&held);
}

fn growing_a_vector_counts_its_final_size_once() {
    let m = Meter::start();
    let mut v: Vec<u32> = Vec::new();
    for i in 0..1_000_000u32 {
        v.push(black_box(i));
    }
    let u = m.read();
    let cap = v.capacity() * 4;
    assert!(
        u.retained >= cap as u64,
        "retained {} < capacity {cap}",
        u.retained
    );
    // the reallocations' old buffers were freed: nowhere near the sum of all sizes
    assert!(
        u.retained < 3 * cap as u64,
        "retained {} for capacity {cap}",
        u.retained
    );
    black_box(&v);
}
