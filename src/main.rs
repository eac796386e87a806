fn main() -> std::process::ExitCode {
    asmkb::cli::run()
}
