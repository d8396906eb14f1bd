//! The memory estimate awam refuses and bands frames by, against the real peak of a run of
//! each method: at least that peak, and not so far above it that frames which fit are
//! banded or kept waiting in a batch.

mod common;
use awam::io;
use common::{awam_peak, expect_code, fixture, tiled_fixture};

/// The number after `"memory_estimate": ` in a JSON record.
fn estimate_of(record: &str) -> u64 {
    record
        .split("\"memory_estimate\": ")
        .nth(1)
        .and_then(|r| r.split([',', '}']).next())
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or_else(|| panic!("no memory_estimate in {record}"))
}

#[test]
fn the_memory_estimate_covers_the_real_peak_of_every_method() {
    let d = tempfile::tempdir().unwrap();
    // a 2048x1536 float frame (the cornell render tiled 8x8), and a 1024x768 one for the
    // slowest method
    let big = d.path().join("big.exr");
    io::write(
        &big,
        &tiled_fixture("cornell", "cornell_0016spp.exr", 8),
        None,
    )
    .unwrap();
    let small = d.path().join("small.exr");
    let image = tiled_fixture("cornell", "cornell_0016spp.exr", 4);
    io::write(&small, &image, None).unwrap();
    // the Blender room at 960x540: a half-float RGBA beauty with albedo, normal and depth
    let room = fixture("room_hd", "room_hd_0008spp.exr");
    let runs: [(&std::path::Path, &[&str]); 8] = [
        (&big, &["--aux", "none"]),
        (&big, &["--preset", "paper"]),
        (&big, &["--method", "bilateral"]),
        (&big, &["--method", "median", "--radius", "3"]),
        (&big, &["--method", "gaussian", "--sigma", "3"]),
        (&small, &["--method", "nlmeans"]),
        (&room, &[]),
        (&room, &["--preset", "paper"]),
    ];
    let out = d.path().join("o.exr");
    for (input, extra) in runs {
        let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> =
            vec![&"denoise", &input, &"-o", &out, &"--json"];
        args.extend(extra.iter().map(|a| a as &dyn AsRef<std::ffi::OsStr>));
        let (run, peak) = awam_peak(&args);
        expect_code(&run, 0);
        let estimate = estimate_of(&String::from_utf8_lossy(&run.stdout));
        let what = format!("{} {}", input.display(), extra.join(" "));
        assert!(
            peak <= estimate,
            "{what}: peak RSS {peak} above the estimate {estimate}"
        );
        // The largest phase, not the sum of reading, filtering and writing, which is 2.2
        // times the peak here with the default preset (2.4 times at 7680x4320). Measured:
        // 1.35-1.68 times the peak, and 1.83-2.14 for the paper preset, which holds less
        // than the four working planes a channel counted for either preset. The default
        // preset's own estimate leaves out the input's colour planes, which it lets go
        // before its peak, when it reads no render passes: 1.45 times on the big frame
        // (1.74-1.8 with them counted, once its peak fell); with passes (room_hd) 1.4.
        let paper = extra.contains(&"paper");
        let bound = if paper { 2.4 } else { 1.8 };
        assert!(
            (estimate as f64) < bound * peak as f64,
            "{what}: estimate {estimate} for a peak of {peak}"
        );
    }
}
