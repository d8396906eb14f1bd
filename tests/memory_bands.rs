//! A frame whose working planes do not fit in `--max-memory` is filtered in bands of rows:
//! the run stays under the limit and gives the whole frame's output. Its own test binary,
//! so that the peak `getrusage` reports for the children is this test's child's alone.

mod common;
use awam::io;
use common::{awam, children_peak_rss, expect_code, tiled_fixture};

/// The number after `"key": ` in a JSON record.
fn field(record: &str, key: &str) -> u64 {
    record
        .split(&format!("\"{key}\": "))
        .nth(1)
        .and_then(|r| r.split([',', '}']).next())
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or_else(|| panic!("no {key} in {record}"))
}

#[test]
fn a_frame_too_large_for_the_limit_is_filtered_in_bands_within_it() {
    let d = tempfile::tempdir().unwrap();
    let big = d.path().join("big.exr");
    // a 2048x1536 float frame: the checker render tiled 8x8
    let image = tiled_fixture("checker", "checker_0004spp.exr", 8);
    let (w, h) = (image.width, image.height);
    io::write(&big, &image, None).unwrap();
    // a limit that not even one row fits is refused before the frame is read
    let probe = awam(&[
        &"denoise",
        &big,
        &"-o",
        &d.path().join("p.exr"),
        &"--json",
        &"--aux",
        &"none",
        &"--max-memory",
        &"1",
    ]);
    expect_code(&probe, 1);
    let probe = String::from_utf8_lossy(&probe.stdout).into_owned();
    assert!(probe.contains("even in bands of one row"), "{probe}");
    // a file with no render passes needs no room for them, whatever --aux says
    let auto = awam(&[
        &"denoise",
        &big,
        &"-o",
        &d.path().join("p.exr"),
        &"--json",
        &"--max-memory",
        &"1",
    ]);
    expect_code(&auto, 1);
    let need = |record: &str| {
        record
            .split("needs about ")
            .nth(1)
            .map(|r| r.split(' ').next().unwrap_or("").to_string())
    };
    assert_eq!(
        need(&String::from_utf8_lossy(&auto.stdout)),
        need(&probe),
        "{probe}"
    );

    // the whole frame's estimate is 191 MB (229 MB while it counted the input's colour
    // planes, which the default preset lets go): a limit below it bands the frame
    let limit = 170u64 << 20;
    let out = d.path().join("o.exr");
    let run = awam(&[
        &"denoise",
        &big,
        &"-o",
        &out,
        &"--json",
        &"--aux",
        &"none",
        &"--max-memory",
        &limit.to_string(),
    ]);
    let err = expect_code(&run, 0);
    let record = String::from_utf8_lossy(&run.stdout).into_owned();
    assert!(record.contains("filtered in bands of"), "{record}\n{err}");
    let estimate = field(&record, "memory_estimate");
    assert!(
        estimate <= limit,
        "estimate {estimate} above the limit {limit}"
    );
    let peak = children_peak_rss();
    assert!(
        peak <= estimate,
        "peak RSS {peak} above the estimate {estimate}"
    );

    // the whole frame's output, bit for bit
    let whole = awam::denoise(&image, &awam::Params::DEFAULT).unwrap().image;
    let got = io::read(&out, u64::MAX).unwrap().image;
    assert_eq!((got.width, got.height), (w, h));
    for (a, b) in got.color.iter().zip(&whole.color) {
        let differ = a
            .iter()
            .zip(b)
            .filter(|(a, b)| a.to_bits() != b.to_bits())
            .count();
        assert_eq!(differ, 0, "{differ} samples differ from the whole frame's");
    }
}
