//! How a run ends: the exit codes, and the one kind of error the CLI adds to the library's.

/// Exit code for a usage error.
pub const EXIT_USAGE: u8 = 2;
/// Exit code when Ctrl-C (SIGINT) stopped the run; SIGTERM gives 143 and SIGHUP 129
/// (128 + the signal's number, as shells report a process killed by it).
pub const EXIT_INTERRUPTED: u8 = 130;

/// A mistake in how awam was called: reported with exit code 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

pub(crate) fn usage(msg: impl Into<String>) -> anyhow::Error {
    UsageError(msg.into()).into()
}

/// The exit code for an error: 2 for usage errors, 130 for interrupts, else 1.
pub(crate) fn exit_code(err: &anyhow::Error) -> u8 {
    if err.downcast_ref::<UsageError>().is_some() {
        return EXIT_USAGE;
    }
    match err.downcast_ref::<crate::Error>() {
        Some(e) if e.is_usage() => EXIT_USAGE,
        Some(crate::Error::Interrupted) => EXIT_INTERRUPTED,
        _ => 1,
    }
}
