//! The library's error type: one variant per kind of failure a caller can act on.
//!
//! The library never knows which file a buffer came from unless it opened it itself; the
//! binary adds that context (`can't read frame.exr: …`) at the call site.

use std::io;

/// Everything the library can fail with.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A parameter is out of its allowed range (a usage error: exit code 2 in the CLI).
    #[error("{0}")]
    InvalidParameter(String),

    /// The file's bytes are not a valid image of the format it claims to be.
    #[error("{0}")]
    Decode(String),

    /// The image is valid but uses something awam does not handle (deep EXR, U32 colour, …).
    #[error("unsupported: {0}")]
    Unsupported(String),

    /// The header declares more pixels than the configured limit; nothing was decoded.
    #[error("{width}x{height} is {pixels} pixels, more than the limit of {limit} (raise it with --max-pixels)")]
    TooLarge {
        /// The declared width.
        width: usize,
        /// The declared height.
        height: usize,
        /// width × height.
        pixels: u64,
        /// The limit it broke.
        limit: u64,
    },

    /// Decoding and writing the file back would take more memory than the limit allows;
    /// nothing was decoded.
    #[error("needs about {}, more than the {} available (set --max-memory)", human_bytes(*need), human_bytes(*limit))]
    NeedsMemory {
        /// The estimate, in bytes.
        need: u64,
        /// The limit it broke, in bytes.
        limit: u64,
    },

    /// Two images that must match (an output and its reference) do not.
    #[error("{0}")]
    Mismatch(String),

    /// Reading or writing failed at the operating-system level.
    #[error(transparent)]
    Io(#[from] io::Error),

    /// The work was cancelled (Ctrl-C) before it finished.
    #[error("interrupted")]
    Interrupted,
}

/// Shorthand used throughout the library.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// True for errors caused by how awam was called rather than by a file.
    pub fn is_usage(&self) -> bool {
        matches!(self, Error::InvalidParameter(_))
    }
}

/// A byte count in binary units with one decimal ("17.3 GiB", "512.0 MiB", "900 bytes").
pub fn human_bytes(n: u64) -> String {
    const UNITS: [&str; 6] = ["KiB", "MiB", "GiB", "TiB", "PiB", "EiB"];
    if n < 1024 {
        return format!("{n} bytes");
    }
    let mut v = n as f64 / 1024.0;
    let mut unit = 0;
    while v >= 1024.0 && unit + 1 < UNITS.len() {
        v /= 1024.0;
        unit += 1;
    }
    format!("{v:.1} {}", UNITS[unit])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn needs_memory_names_both_amounts_in_human_units() {
        let e = Error::NeedsMemory {
            need: 17_u64 << 30 | 300 << 20,
            limit: 8_375_000_000,
        };
        assert_eq!(
            e.to_string(),
            "needs about 17.3 GiB, more than the 7.8 GiB available (set --max-memory)"
        );
        assert_eq!(human_bytes(900), "900 bytes");
        assert_eq!(human_bytes(1536), "1.5 KiB");
        assert_eq!(human_bytes(u64::MAX), "16.0 EiB");
    }
}
