//! `cargo +nightly fuzz run denoise`: see fuzz/README.md; the check is
//! `fuzz_checks::denoise` in tests/fuzz_checks/mod.rs, which tests/fuzz_regressions.rs replays.
#![no_main]

#[path = "../../tests/fuzz_checks/mod.rs"]
mod fuzz_checks;

use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

static SCRATCH: OnceLock<fuzz_checks::Scratch> = OnceLock::new();

fuzz_target!(|data: &[u8]| {
    let scratch = SCRATCH.get_or_init(|| fuzz_checks::Scratch::new("denoise"));
    fuzz_checks::denoise(scratch, data);
});
