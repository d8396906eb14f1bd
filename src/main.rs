//! The `awam` binary: everything lives in the library; see `awam::cli`.
fn main() -> std::process::ExitCode {
    awam::cli::main()
}
