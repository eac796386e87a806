//! Allocator tuning for the binary and the benches, which use mimalloc as the global
//! allocator.
//!
//! By default mimalloc returns ("purges") freed memory to the OS 10 ms after it is
//! freed. The pipeline frees large structures between stages (the RDF store's
//! indexes, the fact tables, the task plan) and the next stage allocates as much
//! again, so every stage paid the kernel to fault in and zero fresh pages: at 10,000
//! parts a seventh of the run was `clear_page` (BENCHMARKS.md). `keep_freed_memory`
//! keeps freed pages in the process for reuse.
//!
//! Kept pages are reused only by blocks that fit in them, and a vector that doubles
//! leaves behind a run of freed blocks each too small for its next size: in `asmkb bt`
//! those stayed resident to the end (at 100,000 parts a resident peak of 2.16 GB for a
//! heap peak of 1.77 GB). [`BatchMemory`] maps mimalloc's pages above
//! [`HUGE_BLOCK_KIB`] (its medium, large and huge pages, which hold the blocks above
//! 8 KiB) from the OS while it lives, and they go back to the OS when freed, as glibc's
//! allocator does above its mmap threshold; small pages stay in the arena and are
//! kept. `asmkb bt` takes it for the whole pipeline: the resident peak fell to
//! 1.94 GB at 100,000 parts and from 244-270 to 218 MB at 10,000, for a page fault per
//! 4 KiB of those pages. The threshold grows with the input ([`huge_block_kib`]), so
//! that a larger mission does not map ever more of its blocks page by page. It is not
//! the process's setting because a loop that frees and allocates a large buffer then
//! faults its pages in every time: a 16,000-way SPARQL UNION took 58 s instead of 21 s
//! with 11 million page faults (BENCHMARKS.md, "Session 16").
//!
//! The same guard returns the small pages freed during a stage at its end: while it
//! lives, freed pages wait for a forced collection (a purge delay that never expires
//! by itself), and each stage boundary ([`mark`]) forces one. A stage then starts
//! from the pages its predecessors still use, not from every page they ever touched:
//! at 10,000 parts the resident peak fell from 161 to 148 MB, at 100,000 from 1.42 to
//! 1.33 GB, in the same time (BENCHMARKS.md, "Session 17"). Purging at stage
//! boundaries was tried in session 16 too, and lost then: the peaks were inside
//! stages whose own heap was larger.

/// mimalloc's `mi_option_purge_delay` (index 15 of `mi_option_e` in `mimalloc.h`, v2
/// and v3; libmimalloc-sys names no constant for it).
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// mimalloc v3's `mi_option_arena_max_object_size` (index 45 of `mi_option_e`), in KiB
/// when set by `mi_option_set` (its environment variable reads bytes unless given a
/// unit): larger pages come from the OS directly.
const MI_OPTION_ARENA_MAX_OBJECT_SIZE: libmimalloc_sys::mi_option_t = 45;

/// mimalloc pages above this many KiB are mapped from the OS and unmapped when freed,
/// while a [`BatchMemory`] lives, for an input up to this size (64 and 256 KiB kept
/// 225 MB resident at 10,000 parts, 1 MiB 218 MB, 4 MiB 248 MB). A larger input
/// raises it ([`huge_block_kib`]).
pub const HUGE_BLOCK_KIB: std::ffi::c_long = 1024;

/// The most [`huge_block_kib`] raises the threshold to (256 MiB).
const MAX_HUGE_BLOCK_KIB: std::ffi::c_long = 256 * 1024;

/// The threshold of [`BatchMemory`] for an input of `bytes`: the input's size, and at
/// least [`HUGE_BLOCK_KIB`] (at most 256 MiB). A pipeline's large blocks grow with its
/// input, and a fixed threshold maps ever more of them from the OS, each faulted in
/// page by page when written and unmapped when freed: a 100,000-part mission (11.8 MB)
/// took 1.09 million page faults with 1 MiB for a peak of 1.22 GB resident, and 0.57
/// million with 11.25 MiB for 1.25 GB; a 10,000-part one (1.1 MB) keeps 1 MiB and its
/// 145 MB (BENCHMARKS.md, "Session 20").
pub fn huge_block_kib(bytes: u64) -> std::ffi::c_long {
    let kib = std::ffi::c_long::try_from(bytes / 1024).unwrap_or(MAX_HUGE_BLOCK_KIB);
    kib.clamp(HUGE_BLOCK_KIB, MAX_HUGE_BLOCK_KIB)
}

/// Never purge freed memory back to the OS (mimalloc's `purge_delay = -1`). Call it
/// first thing in `main`; it is harmless when mimalloc is not the global allocator.
pub fn keep_freed_memory() {
    // SAFETY: `mi_option_set` writes one option word; any value is valid for this
    // option, and it is called before the process starts other threads.
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1) }
}

/// The purge delay while a [`BatchMemory`] lives, in milliseconds: longer than any
/// run, so freed pages wait for the forced collection at the next stage boundary.
const PURGE_AT_STAGES_MS: std::ffi::c_long = 1_000_000_000;

/// Whether a [`BatchMemory`] lives (then [`mark`] returns the freed pages).
static BATCH: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// While it lives, mimalloc maps its pages above a threshold ([`huge_block_kib`]) from
/// the OS and unmaps them when they are freed, and each stage boundary ([`mark`])
/// returns the pages freed since the previous one; dropping it restores both settings.
/// For a batch pipeline whose stages free what the next does not need (`asmkb bt`, a
/// nominal `asmkb run`), not for a server: the options are the process's, not the
/// thread's.
pub struct BatchMemory {
    previous_size: std::ffi::c_long,
    previous_delay: std::ffi::c_long,
}

impl BatchMemory {
    /// The guard for a batch over an input of `input_bytes` (the mission file's size).
    pub fn enable(input_bytes: u64) -> BatchMemory {
        let threshold = huge_block_kib(input_bytes);
        // SAFETY: reads and writes option words; any value is valid for them.
        let (previous_size, previous_delay) = unsafe {
            let size = libmimalloc_sys::mi_option_get(MI_OPTION_ARENA_MAX_OBJECT_SIZE);
            let delay = libmimalloc_sys::mi_option_get(MI_OPTION_PURGE_DELAY);
            libmimalloc_sys::mi_option_set(MI_OPTION_ARENA_MAX_OBJECT_SIZE, threshold);
            libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, PURGE_AT_STAGES_MS);
            (size, delay)
        };
        BATCH.store(true, std::sync::atomic::Ordering::Relaxed);
        BatchMemory {
            previous_size,
            previous_delay,
        }
    }
}

impl Drop for BatchMemory {
    fn drop(&mut self) {
        BATCH.store(false, std::sync::atomic::Ordering::Relaxed);
        // SAFETY: writes option words back.
        unsafe {
            libmimalloc_sys::mi_option_set(MI_OPTION_ARENA_MAX_OBJECT_SIZE, self.previous_size);
            libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, self.previous_delay);
        }
    }
}

#[cfg(test)]
mod tests {
    /// The purge delay is "never" after `keep_freed_memory`; while a batch guard lives,
    /// large pages come from the OS and freed pages wait for a stage boundary; dropping
    /// it restores both. (One test: the options are the process's, and tests run in
    /// parallel threads.)
    #[test]
    fn the_batch_guard_sets_and_restores_the_options() {
        super::keep_freed_memory();
        // SAFETY: reads one option word.
        let get = |o| unsafe { libmimalloc_sys::mi_option_get(o) };
        assert_eq!(get(super::MI_OPTION_PURGE_DELAY), -1);
        let before = get(super::MI_OPTION_ARENA_MAX_OBJECT_SIZE);
        {
            let _g = super::BatchMemory::enable(12 << 20);
            assert_eq!(get(super::MI_OPTION_ARENA_MAX_OBJECT_SIZE), 12 << 10);
            assert_eq!(get(super::MI_OPTION_PURGE_DELAY), super::PURGE_AT_STAGES_MS);
            // a block on a page from the OS is mimalloc's, writable, and freed; a stage
            // boundary then collects
            // SAFETY: an 8 MiB block is allocated, written within its size and freed once.
            unsafe {
                let p = libmimalloc_sys::mi_malloc(8 << 20).cast::<u8>();
                assert!(!p.is_null());
                p.write_bytes(7, 8 << 20);
                assert_eq!(*p.add((8 << 20) - 1), 7);
                assert!(libmimalloc_sys::mi_is_in_heap_region(p.cast()));
                libmimalloc_sys::mi_free(p.cast());
            }
            assert!(super::BATCH.load(std::sync::atomic::Ordering::Relaxed));
            super::mark("test");
        }
        assert!(!super::BATCH.load(std::sync::atomic::Ordering::Relaxed));
        assert_eq!(get(super::MI_OPTION_ARENA_MAX_OBJECT_SIZE), before);
        assert_eq!(get(super::MI_OPTION_PURGE_DELAY), -1);
    }

    /// The threshold is the input's size in KiB, between 1 MiB and 256 MiB.
    #[test]
    fn the_huge_block_threshold_scales_with_the_input() {
        use super::{HUGE_BLOCK_KIB, huge_block_kib};
        assert_eq!(huge_block_kib(0), HUGE_BLOCK_KIB);
        assert_eq!(huge_block_kib(1_109_424), 1083);
        assert_eq!(huge_block_kib(11_794_423), 11_517);
        assert_eq!(huge_block_kib(1 << 40), 256 * 1024);
        assert_eq!(huge_block_kib(u64::MAX), 256 * 1024);
    }
}

// ---------------------------------------------------------------------------------------
// Counting: live and peak heap bytes, for `asmkb bench`'s memory per stage.

use std::alloc::{GlobalAlloc, Layout};
use std::sync::atomic::{AtomicBool, AtomicIsize, Ordering::Relaxed};

static COUNTING: AtomicBool = AtomicBool::new(false);
static LIVE: AtomicIsize = AtomicIsize::new(0);
static PEAK: AtomicIsize = AtomicIsize::new(0);

/// A global allocator that counts the bytes it hands out while a [`Meter`] is running
/// (the binary's and the benches' allocator is `Counting<MiMalloc>`). Off, it costs
/// one relaxed load per call; on, two relaxed atomic adds and a compare.
pub struct Counting<A>(pub A);

impl<A> Counting<A> {
    #[inline]
    fn grew(by: usize) {
        if COUNTING.load(Relaxed) {
            let now = LIVE.fetch_add(by as isize, Relaxed) + by as isize;
            if now > PEAK.load(Relaxed) {
                PEAK.fetch_max(now, Relaxed);
            }
        }
    }

    #[inline]
    fn shrank(by: usize) {
        if COUNTING.load(Relaxed) {
            LIVE.fetch_sub(by as isize, Relaxed);
        }
    }
}

// SAFETY: every call is forwarded unchanged to the wrapped allocator; the counters are
// plain atomics that never allocate.
unsafe impl<A: GlobalAlloc> GlobalAlloc for Counting<A> {
    #[inline]
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: forwarded with the caller's layout.
        let p = unsafe { self.0.alloc(layout) };
        if !p.is_null() {
            Self::grew(layout.size());
        }
        p
    }

    #[inline]
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: forwarded with the caller's layout.
        let p = unsafe { self.0.alloc_zeroed(layout) };
        if !p.is_null() {
            Self::grew(layout.size());
        }
        p
    }

    #[inline]
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded with the caller's pointer and layout.
        unsafe { self.0.dealloc(ptr, layout) };
        Self::shrank(layout.size());
    }

    #[inline]
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: forwarded with the caller's pointer, layout and size.
        let p = unsafe { self.0.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            if new_size >= layout.size() {
                Self::grew(new_size - layout.size());
            } else {
                Self::shrank(layout.size() - new_size);
            }
        }
        p
    }
}

/// Measures the heap between two points: the peak of live bytes above the level at
/// [`Meter::start`] and the bytes still live when [`Meter::read`] is called. Meters do not nest
/// (one peak counter); they measure the whole process, every thread.
pub struct Meter {
    base: isize,
}

/// What a [`Meter`] saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct HeapUse {
    /// The most bytes live at once above the start level.
    pub peak: u64,
    /// Bytes live at the stop above the start level (0 if fewer).
    pub retained: u64,
}

impl Meter {
    /// Starts counting (if the global allocator is a [`Counting`]: otherwise every
    /// figure stays 0).
    pub fn start() -> Meter {
        COUNTING.store(true, Relaxed);
        let base = LIVE.load(Relaxed);
        PEAK.store(base, Relaxed);
        Meter { base }
    }

    /// The figures so far; counting goes on.
    pub fn read(&self) -> HeapUse {
        let d = |v: isize| (v - self.base).max(0) as u64;
        HeapUse {
            peak: d(PEAK.load(Relaxed)),
            retained: d(LIVE.load(Relaxed)),
        }
    }
}

/// A stage boundary: while a [`BatchMemory`] lives, returns the pages freed since the
/// previous boundary to the OS.
///
/// With `ASMKB_HEAP_TRACE` set, prints to stderr the heap live at a stage boundary and
/// the most that was live since the previous one (`asmkb bt` and the workspace's
/// pipeline mark their stages; BENCHMARKS.md's heap by phase is read this way). The
/// first mark starts counting (`main` marks at once); without the variable it prints
/// nothing. A mark restarts the peak a [`Meter`] reads, so `asmkb bench`'s heap
/// figures are not to be read with the variable set. With `ASMKB_HEAP_STOP=STAGE` as
/// well, the process exits at that stage's mark, so a heap profiler's peak is the
/// peak up to it (`ASMKB_HEAP_TRACE=1 ASMKB_HEAP_STOP=loaded heaptrack asmkb bt ...`).
pub fn mark(stage: &str) {
    if BATCH.load(Relaxed) {
        // SAFETY: a forced collection of mimalloc's heap, on the thread that uses it.
        unsafe { libmimalloc_sys::mi_collect(true) }
    }
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    if !*ON.get_or_init(|| std::env::var_os("ASMKB_HEAP_TRACE").is_some()) {
        return;
    }
    if !COUNTING.swap(true, Relaxed) {
        LIVE.store(0, Relaxed);
    }
    let live = LIVE.load(Relaxed);
    let peak = PEAK.swap(live, Relaxed).max(live);
    eprintln!(
        "heap {stage:>14}: {:>9.1} MB live, {:>9.1} MB at most since the last mark; {}",
        live as f64 / 1e6,
        peak as f64 / 1e6,
        resident()
    );
    // a heap profiler (heaptrack) reports the peak of the whole run; stopping at a
    // stage makes that the peak up to the stage
    if std::env::var_os("ASMKB_HEAP_STOP").is_some_and(|s| s == stage) {
        eprintln!("heap: stopped at {stage} (ASMKB_HEAP_STOP)");
        std::process::exit(0);
    }
}

/// The process's resident and peak resident memory, from `/proc/self/status` (Linux;
/// elsewhere, say so).
fn resident() -> String {
    let Ok(status) = std::fs::read_to_string("/proc/self/status") else {
        return "resident memory unknown".into();
    };
    let kb = |key: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(key))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
            .map_or_else(|| "?".to_string(), |v| format!("{:.1}", v / 1e3))
    };
    format!(
        "resident {} MB ({} MB of it the heap's pages), peak {} MB",
        kb("VmRSS:"),
        kb("RssAnon:"),
        kb("VmHWM:")
    )
}
