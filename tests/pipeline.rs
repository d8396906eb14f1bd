//! Shell, batch and CI use through the real binary: many inputs, frame patterns, templates,
//! resuming, JSON records, failures in the middle of a sequence, Ctrl-C, and `awam diff`.

mod common;
use awam::io;
use common::{awam, expect_code, fixture, listing, stdout};
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

/// Copies small fixture frames into `dir` under `name(i)` for each frame number.
fn frames(dir: &Path, numbers: &[i64], name: impl Fn(i64) -> String) -> Vec<PathBuf> {
    let srcs = [
        "cornell_0002spp.png",
        "cornell_0004spp.png",
        "cornell_0008spp.png",
    ];
    numbers
        .iter()
        .enumerate()
        .map(|(i, &n)| {
            let p = dir.join(name(n));
            fs::copy(fixture("cornell", srcs[i % srcs.len()]), &p).unwrap();
            p
        })
        .collect()
}

#[test]
fn folder_to_out_dir_and_template_outputs() {
    let d = tmp();
    let src = d.path().join("renders");
    fs::create_dir(&src).unwrap();
    frames(&src, &[1, 2, 3], |n| format!("f{n}.png"));
    fs::write(src.join("notes.txt"), "not an image").unwrap();
    let out = d.path().join("dn");
    let err = expect_code(&awam(&[&"denoise", &src, &"--out-dir", &out]), 0);
    assert_eq!(listing(&out), vec!["f1.png", "f2.png", "f3.png"]);
    assert!(
        err.contains("3 frames: 3 done, 0 skipped, 0 failed"),
        "{err}"
    );
    // a template beside the inputs
    expect_code(
        &awam(&[
            &"denoise",
            &src,
            &"--output",
            &"{dir}/{stem}_dn.{ext}",
            &"-q",
        ]),
        0,
    );
    assert!(src.join("f2_dn.png").exists());
    // a quoted wildcard, expanded by awam, into EXR
    let exr = d.path().join("exr");
    expect_code(
        &awam(&[
            &"denoise",
            &src.join("f[12].png"),
            &"--out-dir",
            &exr,
            &"--output",
            &"{stem}.exr",
            &"-q",
        ]),
        0,
    );
    assert_eq!(listing(&exr), vec!["f1.exr", "f2.exr"]);
    // a template's folders are created, masks follow templates too
    let o = d.path().join("deep");
    expect_code(
        &awam(&[
            &"denoise",
            &src,
            &"--output",
            &format!("{}/{{stem}}/out.{{ext}}", o.display()),
            &"--mask",
            &format!("{}/{{stem}}/mask.png", o.display()),
            &"-q",
        ]),
        0,
    );
    assert_eq!(listing(&o.join("f3")), vec!["mask.png", "out.png"]);
}

#[test]
fn batch_usage_errors() {
    let d = tmp();
    let files = frames(d.path(), &[1, 2], |n| format!("a{n}.png"));
    let e = expect_code(
        &awam(&[
            &"denoise",
            &files[0],
            &files[1],
            &"-o",
            &d.path().join("x.png"),
        ]),
        2,
    );
    assert!(e.contains("--out-dir"), "{e}");
    let e = expect_code(
        &awam(&[
            &"denoise",
            &files[0],
            &files[1],
            &"--output",
            &d.path().join("same.png").display().to_string(),
        ]),
        2,
    );
    assert!(e.contains("--out-dir"), "{e}");
    let e = expect_code(
        &awam(&[
            &"denoise",
            &files[0],
            &files[1],
            &"--output",
            &"{dir}/out.png",
        ]),
        2,
    );
    assert!(e.contains("two frames would write"), "{e}");
    let e = expect_code(
        &awam(&[&"denoise", &files[0], &"--output", &"{bogus}.png"]),
        2,
    );
    assert!(e.contains("placeholder"), "{e}");
    let e = expect_code(
        &awam(&[
            &"denoise",
            &files[0],
            &"--frames",
            &"1-3",
            &"--out-dir",
            &d.path().join("o"),
        ]),
        2,
    );
    assert!(e.contains("frame pattern"), "{e}");
    let e = expect_code(
        &awam(&[
            &"denoise",
            &d.path().join("a#.png"),
            &"--frames",
            &"3-1",
            &"--out-dir",
            &d.path().join("o"),
        ]),
        2,
    );
    assert!(e.contains("--frames"), "{e}");
    let e = expect_code(
        &awam(&[
            &"denoise",
            &d.path().join("zz*.png"),
            &"--out-dir",
            &d.path().join("o"),
        ]),
        2,
    );
    assert!(e.contains("no file matches"), "{e}");
    let e = expect_code(
        &awam(&[
            &"denoise",
            &files[0],
            &files[1],
            &"--out-dir",
            &d.path().join("o"),
            &"--mask",
            &"m.png",
        ]),
        2,
    );
    assert!(e.contains("template"), "{e}");
    expect_code(&awam(&[&"denoise", &files[0], &files[1]]), 2);
    let e = expect_code(
        &awam(&[
            &"denoise",
            &files[0],
            &files[1],
            &"--in-place",
            &"--skip-existing",
        ]),
        2,
    );
    assert!(e.contains("--skip-existing"), "{e}");
    assert!(!d.path().join("o").exists());
}

#[test]
fn frame_patterns_with_ranges_and_gaps() {
    let d = tmp();
    // frames 1001-1006 with 1004 missing
    frames(d.path(), &[1001, 1002, 1003, 1005, 1006], |n| {
        format!("shot.{n:04}.png")
    });
    let out = d.path().join("out");
    // without --frames: the frames that exist, in order
    let o = awam(&[
        &"denoise",
        &d.path().join("shot.####.png"),
        &"--out-dir",
        &out,
        &"--json",
    ]);
    expect_code(&o, 0);
    let inputs: Vec<String> = stdout(&o)
        .lines()
        .map(|l| {
            l.split("\"input\": \"")
                .nth(1)
                .unwrap()
                .split('"')
                .next()
                .unwrap()
                .to_string()
        })
        .collect();
    assert_eq!(inputs.len(), 5);
    assert_eq!(
        listing(&out),
        vec![
            "shot.1001.png",
            "shot.1002.png",
            "shot.1003.png",
            "shot.1005.png",
            "shot.1006.png"
        ]
    );
    // with --frames every listed frame is expected: the gap fails, the rest is done
    let out2 = d.path().join("out2");
    let o = awam(&[
        &"denoise",
        &d.path().join("shot.%04d.png"),
        &"--frames",
        &"1001-1006",
        &"--out-dir",
        &out2,
        &"--output",
        &"dn_{frame}.png",
    ]);
    let err = expect_code(&o, 1);
    assert!(
        err.contains("shot.1004.png") && err.contains("6 frames: 5 done, 0 skipped, 1 failed"),
        "{err}"
    );
    assert_eq!(
        listing(&out2),
        vec![
            "dn_1001.png",
            "dn_1002.png",
            "dn_1003.png",
            "dn_1005.png",
            "dn_1006.png"
        ]
    );
    // every second frame
    let out3 = d.path().join("out3");
    expect_code(
        &awam(&[
            &"denoise",
            &d.path().join("shot.####.png"),
            &"--frames",
            &"1001-1005x2",
            &"--out-dir",
            &out3,
            &"-q",
        ]),
        0,
    );
    assert_eq!(
        listing(&out3),
        vec!["shot.1001.png", "shot.1003.png", "shot.1005.png"]
    );
}

#[test]
fn a_corrupt_frame_in_the_middle_does_not_stop_the_batch() {
    let d = tmp();
    frames(d.path(), &[1, 2, 3, 4, 5], |n| format!("f.{n}.png"));
    fs::write(d.path().join("f.3.png"), b"\x89PNG\r\n\x1a\ntruncated").unwrap();
    let out = d.path().join("out");
    let o = awam(&[
        &"denoise",
        &d.path().join("f.#.png"),
        &"--out-dir",
        &out,
        &"--json",
        &"--threads",
        &"2",
    ]);
    let err = expect_code(&o, 1);
    assert!(
        err.contains("can't read") && err.contains("f.3.png"),
        "{err}"
    );
    assert!(
        err.contains("5 frames: 4 done, 0 skipped, 1 failed"),
        "{err}"
    );
    assert_eq!(
        listing(&out),
        vec!["f.1.png", "f.2.png", "f.4.png", "f.5.png"]
    );
    let records = stdout(&o);
    assert_eq!(records.lines().count(), 5);
    let bad = records.lines().find(|l| l.contains("f.3.png")).unwrap();
    assert!(
        bad.contains("\"status\": \"failed\"") && bad.contains("\"error\": \"can't read"),
        "{bad}"
    );
    let good = records.lines().find(|l| l.contains("f.1.png")).unwrap();
    for field in [
        "\"output\":",
        "\"width\": 256",
        "\"height\": 192",
        "\"noisy_percent\":",
        "\"fireflies\":",
        "\"non_finite\": 0",
        "\"seconds\":",
        "\"status\": \"done\"",
        "\"error\": null",
    ] {
        assert!(good.contains(field), "{field} missing: {good}");
    }
}

#[test]
fn skip_existing_resumes_a_batch() {
    let d = tmp();
    frames(d.path(), &[1, 2, 3], |n| format!("s{n}.png"));
    let out = d.path().join("out");
    fs::create_dir(&out).unwrap();
    // a complete earlier output is kept; a foreign file in an output's place is not
    // taken for a finished frame (tests/guarantees.rs has the other cases)
    fs::copy(
        fixture("cornell", "cornell_0004spp.png"),
        out.join("s2.png"),
    )
    .unwrap();
    fs::write(out.join("s3.png"), b"not a frame").unwrap();
    let kept = fs::read(out.join("s2.png")).unwrap();
    let o = awam(&[
        &"denoise",
        &d.path().join("s?.png"),
        &"--out-dir",
        &out,
        &"--skip-existing",
        &"--json",
    ]);
    let err = expect_code(&o, 0);
    assert!(
        err.contains("3 frames: 2 done, 1 skipped, 0 failed"),
        "{err}"
    );
    assert_eq!(fs::read(out.join("s2.png")).unwrap(), kept);
    assert!(io::read(&out.join("s3.png"), u64::MAX).is_ok());
    assert!(stdout(&o)
        .lines()
        .any(|l| l.contains("s2.png") && l.contains("\"status\": \"skipped\"")));
}

#[test]
fn ctrl_c_stops_promptly_and_leaves_no_partial_file() {
    let d = tmp();
    let numbers: Vec<i64> = (1..=60).collect();
    frames(d.path(), &numbers, |n| format!("c.{n:03}.png"));
    let out = d.path().join("out");
    let mut child = Command::new(env!("CARGO_BIN_EXE_awam"))
        .args([
            "denoise",
            &d.path().join("c.###.png").display().to_string(),
            "--out-dir",
            &out.display().to_string(),
            "--threads",
            "1",
            "--method",
            "nlmeans",
            "-q",
        ])
        .spawn()
        .unwrap();
    // wait for the first finished frame, then interrupt
    let t = std::time::Instant::now();
    while !out.exists() || listing(&out).iter().all(|n| n.ends_with(".awam-tmp")) {
        assert!(t.elapsed().as_secs() < 60, "no frame finished");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let sent = std::time::Instant::now();
    assert!(Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap()
        .success());
    let status = child.wait().unwrap();
    assert!(
        sent.elapsed().as_secs_f64() < 5.0,
        "took {:?} to stop",
        sent.elapsed()
    );
    assert_eq!(status.code(), Some(130));
    let names = listing(&out);
    assert!(
        names.iter().all(|n| !n.contains("awam-tmp")),
        "partial files left: {names:?}"
    );
    assert!(
        !names.is_empty() && names.len() < 60,
        "{} frames",
        names.len()
    );
    for n in &names {
        awam::io::read(&out.join(n), u64::MAX).unwrap_or_else(|e| panic!("{n} is damaged: {e}"));
    }
    // resuming finishes the rest
    expect_code(
        &awam(&[
            &"denoise",
            &d.path().join("c.###.png"),
            &"--out-dir",
            &out,
            &"--skip-existing",
            &"-q",
        ]),
        0,
    );
    assert_eq!(listing(&out).len(), 60);
}

#[test]
fn diff_reports_and_enforces_bounds() {
    let d = tmp();
    let a = fixture("cornell", "cornell_0016spp.png");
    let b = fixture("cornell", "cornell_0032spp.png");
    // identical: every bound holds, even equality
    let o = awam(&[
        &"diff",
        &a,
        &a,
        &"--max-abs",
        &"0",
        &"--max-mae",
        &"0",
        &"--min-psnr",
        &"100",
    ]);
    expect_code(&o, 0);
    assert!(
        stdout(&o)
            .contains("MAE 0.000000  PSNR inf dB  max abs 0.000000  differing 0 of 49152 pixels"),
        "{}",
        stdout(&o)
    );
    // different frames: the numbers, then each bound on both sides
    let o = awam(&[&"diff", &a, &b]);
    expect_code(&o, 0);
    let text = stdout(&o);
    let field = |name: &str| -> f64 {
        text.split(name)
            .nth(1)
            .unwrap()
            .split_whitespace()
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    let (mae, psnr, max_abs) = (field("MAE "), field("PSNR "), field("max abs "));
    assert!(
        mae > 0.5 && psnr > 20.0 && psnr < 40.0 && max_abs > 50.0,
        "{text}"
    );
    let run = |flag: &str, v: f64| awam(&[&"diff", &a, &b, &flag, &format!("{v}")]);
    expect_code(&run("--max-mae", mae + 0.01), 0);
    let e = expect_code(&run("--max-mae", mae - 0.01), 1);
    assert!(e.contains("--max-mae"), "{e}");
    expect_code(&run("--min-psnr", psnr - 0.01), 0);
    expect_code(&run("--min-psnr", psnr + 0.01), 1);
    expect_code(&run("--max-abs", max_abs), 0);
    expect_code(&run("--max-abs", max_abs - 1.0), 1);
    // a difference image, and errors
    let map = d.path().join("d.png");
    expect_code(&awam(&[&"diff", &a, &b, &"--diff-image", &map]), 0);
    let img = image::open(&map).unwrap();
    assert_eq!((img.width(), img.height()), (256, 192));
    expect_code(
        &awam(&[&"diff", &a, &fixture("cornell", "cornell_0016spp.exr")]),
        0,
    );
    expect_code(&awam(&[&"diff", &a, &d.path().join("missing.png")]), 1);
    expect_code(&awam(&[&"diff", &a, &b, &"--max-abs", &"-1"]), 2);
    expect_code(
        &awam(&[&"diff", &a, &b, &"--diff-image", &d.path().join("d.exr")]),
        2,
    );
}

/// Runs a README example with `awam` on the PATH, in `dir`.
fn sh(dir: &Path, script: &str) -> std::process::Output {
    common::shell(dir, script).output().unwrap()
}

/// The examples of the README's "In a pipeline" section, as they are written there.
#[test]
fn readme_pipeline_examples_work() {
    let readme = fs::read_to_string(common::root().join("README.md")).unwrap();
    let section = readme
        .split("## In a pipeline")
        .nth(1)
        .expect("README has an 'In a pipeline' section");
    let section = section.split("\n## ").next().unwrap();
    let blocks: Vec<&str> = section
        .split("```sh\n")
        .skip(1)
        .map(|b| b.split("```").next().unwrap())
        .collect();
    assert!(
        blocks.len() >= 4,
        "expected at least four examples, found {}",
        blocks.len()
    );
    for block in blocks {
        let d = tmp();
        fs::create_dir(d.path().join("renders")).unwrap();
        frames(&d.path().join("renders"), &[1001, 1002, 1003, 1004], |n| {
            format!("shot.{n:04}.png")
        });
        fs::create_dir(d.path().join("golden")).unwrap();
        fs::copy(
            common::root().join("tests/golden/default/cornell_0016spp.exr"),
            d.path().join("golden/cornell_0016spp.exr"),
        )
        .unwrap();
        fs::create_dir_all(d.path().join("fixtures/cornell")).unwrap();
        fs::copy(
            fixture("cornell", "cornell_0016spp.exr"),
            d.path().join("fixtures/cornell/cornell_0016spp.exr"),
        )
        .unwrap();
        let o = sh(d.path(), block);
        assert!(
            o.status.success(),
            "example failed:\n{block}\nstdout: {}\nstderr: {}",
            stdout(&o),
            String::from_utf8_lossy(&o.stderr)
        );
    }
}
