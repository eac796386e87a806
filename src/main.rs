// mimalloc: the pipeline allocates many small strings and vectors (terms, literals,
// tree nodes); it halved Monte Carlo time against glibc's allocator (BENCHMARKS.md).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    asmkb::allocator::keep_freed_memory();
    asmkb::cli::run()
}
