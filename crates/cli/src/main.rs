//! The `nrfl` binary.
fn main() -> std::process::ExitCode {
    nrfl_cli::run()
}
