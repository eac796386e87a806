// mimalloc: the pipeline allocates many small strings and vectors (terms, literals,
// tree nodes); it halved Monte Carlo time against glibc's allocator (BENCHMARKS.md).
// `Counting` lets `asmkb bench` measure the heap per stage; it counts nothing otherwise.
#[global_allocator]
static GLOBAL: asmkb::allocator::Counting<mimalloc::MiMalloc> =
    asmkb::allocator::Counting(mimalloc::MiMalloc);

fn main() -> std::process::ExitCode {
    quiet_broken_pipe();
    asmkb::allocator::keep_freed_memory();
    asmkb::allocator::mark("main");
    asmkb::cli::run()
}

/// A closed standard output (`asmkb skills --json | head -1`) ends the process quietly,
/// as it does `cat` or `grep`: by SIGPIPE's default action (the shell's 141), not by a
/// panic of `print!` (exit 101). Rust sets SIGPIPE to "ignore" before `main`; the
/// default is restored here, in the binary only (a library leaves signals alone).
fn quiet_broken_pipe() {
    #[cfg(unix)]
    // SAFETY: called first in main, before any thread starts; SIG_DFL is a valid
    // disposition for SIGPIPE.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}
