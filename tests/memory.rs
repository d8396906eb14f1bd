//! The memory estimate awam refuses frames by, against the real peak of a run. Its own
//! test binary, so that the children whose peak `getrusage` reports are this test's alone.

mod common;
use awam::io;
use common::{awam, children_peak_rss, expect_code, tiled_fixture};

#[test]
fn the_memory_estimate_covers_the_real_peak() {
    // One child per size and method, each alone in its own test process so that
    // RUSAGE_CHILDREN's maximum is that child's: the estimate awam refuses by must be
    // at least what the run really took.
    let d = tempfile::tempdir().unwrap();
    let big = d.path().join("big.exr");
    // a 2048x1536 float frame: the cornell render tiled 8x8
    let image = tiled_fixture("cornell", "cornell_0016spp.exr", 8);
    io::write(&big, &image, None).unwrap();
    let out = d.path().join("o.exr");
    let json = awam(&[&"denoise", &big, &"-o", &out, &"--json"]);
    expect_code(&json, 0);
    let record = String::from_utf8_lossy(&json.stdout).into_owned();
    let estimate: u64 = record
        .split("\"memory_estimate\": ")
        .nth(1)
        .and_then(|r| r.split([',', '}']).next())
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or_else(|| panic!("no memory_estimate in {record}"));
    let peak = children_peak_rss();
    assert!(
        peak <= estimate,
        "peak RSS {peak} above the estimate {estimate}"
    );
    // and not a wild overestimate that would refuse frames that fit
    assert!(
        estimate < 4 * peak,
        "estimate {estimate} for a peak of {peak}"
    );
}
