//! Allocator tuning for the binary and the benches, which use mimalloc as the global
//! allocator.
//!
//! By default mimalloc returns ("purges") freed memory to the OS 10 ms after it is
//! freed. The pipeline frees large structures between stages (the RDF store's
//! indexes, the fact tables, the task plan) and the next stage allocates as much
//! again, so every stage paid the kernel to fault in and zero fresh pages: at 10,000
//! parts a seventh of the run was `clear_page` (BENCHMARKS.md). `keep_freed_memory`
//! keeps freed pages in the process for reuse; peak memory is unchanged, the process
//! just does not shrink before it exits.

/// mimalloc's `mi_option_purge_delay` (index 15 of `mi_option_e` in `mimalloc.h`, v2
/// and v3; libmimalloc-sys names no constant for it).
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// Never purge freed memory back to the OS (mimalloc's `purge_delay = -1`). Call it
/// first thing in `main`; it is harmless when mimalloc is not the global allocator.
pub fn keep_freed_memory() {
    // SAFETY: `mi_option_set` writes one option word; any value is valid for this
    // option, and it is called before the process starts other threads.
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1) }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_purge_delay_is_set_to_never() {
        super::keep_freed_memory();
        // SAFETY: reads one option word.
        let v = unsafe { libmimalloc_sys::mi_option_get(super::MI_OPTION_PURGE_DELAY) };
        assert_eq!(v, -1);
    }
}
