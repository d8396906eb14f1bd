//! `awam completions SHELL` and `awam man`: made from the same clap definitions as the
//! parser, so they cannot drift from the flags.

use super::args::{CompletionsArgs, ManArgs};
use anyhow::Context;
use std::io::Write;
use std::process::ExitCode;

pub(super) fn completions(args: &CompletionsArgs) -> anyhow::Result<ExitCode> {
    let mut cmd = super::args::command();
    let mut out = Vec::new();
    clap_complete::generate(args.shell, &mut cmd, "awam", &mut out);
    write_stdout(&out)
}

pub(super) fn man(args: &ManArgs) -> anyhow::Result<ExitCode> {
    // the page describes the program, not this machine: no instruction set in its version
    let cmd = super::args::command().version(env!("CARGO_PKG_VERSION"));
    match &args.dir {
        None => {
            let mut out = Vec::new();
            clap_mangen::Man::new(cmd).render(&mut out)?;
            write_stdout(&out)
        }
        Some(dir) => {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("can't create {}", dir.display()))?;
            clap_mangen::generate_to(cmd, dir)
                .with_context(|| format!("can't write the manual pages into {}", dir.display()))?;
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// Writes `bytes` to stdout; a closed pipe (`awam man | head`) is not an error.
fn write_stdout(bytes: &[u8]) -> anyhow::Result<ExitCode> {
    let mut out = std::io::stdout().lock();
    match out.write_all(bytes).and_then(|()| out.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => {
            Err(e).context("can't write to stdout")
        }
        _ => Ok(ExitCode::SUCCESS),
    }
}
