//! Replays every committed fuzz input through the fuzz targets' own checks
//! (tests/fuzz_checks/mod.rs): the corpus seeds under fuzz/corpus/<target>/ and the
//! minimised findings under fuzz/regressions/<target>/, which must all pass. Findings not
//! fixed yet wait in fuzz/open/<target>/, replayed by the ignored `open_findings`
//! (`cargo test --test fuzz_regressions -- --ignored`), which names those that pass now.
//! CI runs this, not the fuzzer; see fuzz/README.md for running the fuzzers.

#[path = "fuzz_checks/mod.rs"]
mod fuzz_checks;

use fuzz_checks::Scratch;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;

/// A target's check.
type Check = fn(&Scratch, &[u8]);

const TARGETS: [(&str, Check); 4] = [
    ("exr_decode", fuzz_checks::exr_decode),
    ("png_decode", fuzz_checks::png_decode),
    ("denoise", fuzz_checks::denoise),
    ("batch_plan", fuzz_checks::batch_plan),
];

/// The files of fuzz/<kind>/<target>/ for each kind, sorted.
fn inputs(kinds: &[&str], target: &str) -> Vec<PathBuf> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fuzz");
    let mut files = Vec::new();
    for kind in kinds {
        let Ok(entries) = std::fs::read_dir(root.join(kind).join(target)) else {
            continue;
        };
        for e in entries {
            let p = e.expect("list a fuzz folder").path();
            if p.is_file() {
                files.push(p);
            }
        }
    }
    files.sort();
    files
}

/// The inputs among `files` on which `check` panics.
fn failing(target: &str, check: Check, files: &[PathBuf]) -> Vec<String> {
    let scratch = Scratch::new(target);
    files
        .iter()
        .filter_map(|f| {
            let data = std::fs::read(f).expect("read a fuzz input");
            catch_unwind(AssertUnwindSafe(|| check(&scratch, &data)))
                .err()
                .map(|_| f.display().to_string())
        })
        .collect()
}

/// Runs `check` on every corpus and regression input of `target`; fails naming every
/// input that panicked.
fn replay(target: &str, check: Check) {
    let files = inputs(&["corpus", "regressions"], target);
    assert!(!files.is_empty(), "no fuzz inputs for {target}");
    let failed = failing(target, check, &files);
    assert!(
        failed.is_empty(),
        "{} of {} {target} inputs failed (messages above):\n{}",
        failed.len(),
        files.len(),
        failed.join("\n")
    );
}

#[test]
fn exr_decode() {
    replay("exr_decode", fuzz_checks::exr_decode);
}

#[test]
fn png_decode() {
    replay("png_decode", fuzz_checks::png_decode);
}

#[test]
fn denoise() {
    replay("denoise", fuzz_checks::denoise);
}

#[test]
fn batch_plan() {
    replay("batch_plan", fuzz_checks::batch_plan);
}

/// The findings not fixed yet: fails while any still fails, and names those that pass
/// (move them to fuzz/regressions/<target>/).
#[test]
#[ignore = "open findings: run with --ignored"]
fn open_findings() {
    let mut still = Vec::new();
    for (target, check) in TARGETS {
        let files = inputs(&["open"], target);
        let failed = failing(target, check, &files);
        for f in &files {
            let f = f.display().to_string();
            if !failed.contains(&f) {
                eprintln!("passes now, move to fuzz/regressions/{target}/: {f}");
            }
        }
        still.extend(failed);
    }
    assert!(still.is_empty(), "still failing:\n{}", still.join("\n"));
}
