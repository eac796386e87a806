// mimalloc: the pipeline allocates many small strings and vectors (terms, literals,
// tree nodes); it is about twice as fast as glibc's allocator on them (BENCHMARKS.md).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    asmkb::cli::run()
}
