//! The command line: the only code that knows argv. `args` turns the flags into the
//! library's types once; one file per command runs it (`denoise_cmd`, `eval_cmd`,
//! `diff_cmd`, `info_cmd`, `report_cmd`, and `completions_cmd` for `completions` and
//! `man`); `passes` reads the render-pass flags, `signals` handles stop signals, `version`
//! makes `--version`; errors become exit codes (`exit`). Not part of the library's API:
//! public only for the binary (and `batch` for the fuzz targets).
//!
//! Exit codes: 0 success, 1 a file could not be read or written, 2 usage error (bad flag
//! or parameter, refused before any file is read), 130/143/129 stopped by SIGINT/SIGTERM/SIGHUP.

mod args;
pub mod batch;
mod completions_cmd;
mod denoise_cmd;
mod diff_cmd;
mod eval_cmd;
mod exit;
mod files;
mod info_cmd;
mod json;
mod passes;
mod report_cmd;
mod resources;
mod signals;
mod version;

use args::{Cli, Command};
use std::process::ExitCode;

/// Entry point of the binary: parses argv, runs, prints errors, maps them to exit codes.
pub fn main() -> ExitCode {
    use clap::FromArgMatches;
    let cli = match Cli::from_arg_matches(&args::command().get_matches()) {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    };
    signals::handle_signals();
    match run(cli) {
        Ok(code) => code,
        Err(err) => {
            eprintln!("awam: error: {err:#}");
            ExitCode::from(exit::exit_code(&err))
        }
    }
}

/// Runs a parsed command line.
fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Denoise(args) => denoise_cmd::run(&args),
        Command::Eval(args) => eval_cmd::run(&args),
        Command::Diff(args) => diff_cmd::run(&args),
        Command::Info(args) => info_cmd::run(&args),
        Command::Report(args) => report_cmd::run(&args),
        Command::Completions(args) => completions_cmd::completions(&args),
        Command::Man(args) => completions_cmd::man(&args),
    }
}
