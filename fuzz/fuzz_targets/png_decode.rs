//! `cargo +nightly fuzz run png_decode`: see fuzz/README.md; the check is
//! `fuzz_checks::png_decode` in tests/fuzz_checks/mod.rs, which tests/fuzz_regressions.rs replays.
#![no_main]

#[path = "../../tests/fuzz_checks/mod.rs"]
mod fuzz_checks;

use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

static SCRATCH: OnceLock<fuzz_checks::Scratch> = OnceLock::new();

fuzz_target!(|data: &[u8]| {
    let scratch = SCRATCH.get_or_init(|| fuzz_checks::Scratch::new("png_decode"));
    fuzz_checks::png_decode(scratch, data);
});
