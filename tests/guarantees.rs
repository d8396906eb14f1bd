//! The README's "Guarantees", held by the real binary: what a batch never overwrites, what
//! `--skip-existing` takes for done, what a signal leaves behind, and the exit codes.

mod common;
use awam::io;
use common::{awam, expect_code, fixture, listing};
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

const EXR16: &str = "cornell_0016spp.exr";

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

fn bytes(p: &Path) -> Vec<u8> {
    fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// Two inputs in `dir/r`: `a.exr` (cornell) and `a_dn.exr` (checker), named so that the
/// first one's templated output is the second one's name.
fn two_inputs(dir: &Path) -> (PathBuf, PathBuf) {
    let r = dir.join("r");
    fs::create_dir_all(&r).unwrap();
    let (a, b) = (r.join("a.exr"), r.join("a_dn.exr"));
    fs::copy(fixture("cornell", EXR16), &a).unwrap();
    fs::copy(fixture("checker", "checker_0016spp.exr"), &b).unwrap();
    (a, b)
}

#[test]
fn a_batch_never_writes_over_another_frames_input() {
    let d = tmp();
    let (a, b) = two_inputs(d.path());
    let before = (bytes(&a), bytes(&b));
    let o = awam(&[&"denoise", &a, &b, &"--output", &"{dir}/{stem}_dn.{ext}"]);
    let err = expect_code(&o, 2);
    assert!(err.contains("another input"), "{err}");
    // and a mask template that lands on another input
    let m = d.path().join("r/a_m.png");
    fs::copy(fixture("cornell", "cornell_0016spp.png"), &m).unwrap();
    let m_before = bytes(&m);
    let o = awam(&[
        &"denoise",
        &a,
        &m,
        &"--out-dir",
        &d.path().join("o"),
        &"--mask",
        &"{dir}/{stem}_m.png",
    ]);
    let err = expect_code(&o, 2);
    assert!(err.contains("another input"), "{err}");
    // nothing was touched, nothing was created
    assert_eq!((bytes(&a), bytes(&b)), before);
    assert_eq!(bytes(&m), m_before);
    assert!(!d.path().join("o").exists());
    assert_eq!(
        listing(&d.path().join("r")),
        ["a.exr", "a_dn.exr", "a_m.png"]
    );
}

#[test]
fn two_spellings_of_one_output_are_caught() {
    let d = tmp();
    let (a, b) = two_inputs(d.path());
    let r = d.path().join("r");
    let dotted = r.join("..").join("r").join("a_dn.exr");
    std::os::unix::fs::symlink(&r, d.path().join("link")).unwrap();
    let linked = d.path().join("link").join("a_dn.exr");
    for other in [&dotted, &linked] {
        let o = awam(&[&"denoise", &a, other, &"--output", &"{dir}/same.exr"]);
        let err = expect_code(&o, 2);
        assert!(
            err.contains("same file") || err.contains("two frames"),
            "{err}"
        );
    }
    // an output folder that does not exist yet, spelt two ways
    let o = awam(&[
        &"denoise",
        &a,
        &b,
        &"--output",
        &format!("{}/new/{{frame}}x.exr", d.path().display()),
    ]);
    let err = expect_code(&o, 2);
    assert!(err.contains("two frames"), "{err}");
    let o = awam(&[&"denoise", &a, &"-o", &d.path().join("new/../r/a.exr")]);
    let err = expect_code(&o, 2);
    assert!(err.contains("would overwrite its input"), "{err}");
    assert!(!d.path().join("r/same.exr").exists());
}

#[test]
fn folder_outputs_are_usage_errors() {
    let d = tmp();
    let input = fixture("cornell", EXR16);
    fs::create_dir_all(d.path().join("x.exr")).unwrap();
    for out in [
        format!("{}/", d.path().join("out.exr").display()),
        d.path().join("x.exr").display().to_string(),
    ] {
        let err = expect_code(&awam(&[&"denoise", &input, &"-o", &out]), 2);
        assert!(err.contains("folder"), "{out}: {err}");
    }
    let file = d.path().join("plain");
    fs::write(&file, b"").unwrap();
    let err = expect_code(&awam(&[&"denoise", &input, &"--out-dir", &file]), 2);
    assert!(err.contains("not a folder"), "{err}");
}

/// A batch of `n` copies of the cornell EXR in `dir/in`, as a frame sequence.
fn shot(dir: &Path, n: usize) -> PathBuf {
    let input = dir.join("in");
    fs::create_dir_all(&input).unwrap();
    for f in 1..=n {
        fs::copy(
            fixture("cornell", EXR16),
            input.join(format!("shot.{f:04}.exr")),
        )
        .unwrap();
    }
    input.join("shot.####.exr")
}

#[test]
fn skip_existing_redoes_frames_that_are_not_complete() {
    let d = tmp();
    let pattern = shot(d.path(), 6);
    let out = d.path().join("out");
    let run = |extra: &[&str]| {
        let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![
            &"denoise",
            &pattern,
            &"--out-dir",
            &out,
            &"--mask",
            &"{stem}_mask.png",
            &"--threads",
            &"2",
        ];
        for e in extra {
            args.push(e);
        }
        awam(&args)
    };
    expect_code(&run(&[]), 0);
    let good = bytes(&out.join("shot.0001.exr"));
    // frame 2: empty; 3: truncated; 4: garbage; 5: an image without its mask; 6: done
    fs::write(out.join("shot.0002.exr"), b"").unwrap();
    let f3 = out.join("shot.0003.exr");
    fs::write(&f3, &bytes(&f3)[..good.len() / 2]).unwrap();
    fs::write(out.join("shot.0004.exr"), b"not an image at all").unwrap();
    fs::remove_file(out.join("shot.0005_mask.png")).unwrap();
    fs::remove_file(out.join("shot.0001.exr")).unwrap();
    let done6 = fs::metadata(out.join("shot.0006.exr"))
        .unwrap()
        .modified()
        .unwrap();
    let err = expect_code(&run(&["--skip-existing"]), 0);
    assert!(err.contains("5 done, 1 skipped, 0 failed"), "{err}");
    for f in 1..=6 {
        let p = out.join(format!("shot.{f:04}.exr"));
        assert_eq!(bytes(&p), good, "frame {f}");
        assert!(out.join(format!("shot.{f:04}_mask.png")).is_file());
    }
    let again = fs::metadata(out.join("shot.0006.exr"))
        .unwrap()
        .modified()
        .unwrap();
    assert_eq!(done6, again, "the complete frame was left alone");
}

fn temp_files(dir: &Path) -> Vec<String> {
    let mut found = Vec::new();
    for e in fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            found.extend(temp_files(&p));
        } else if p.to_string_lossy().contains("awam-tmp") {
            found.push(p.display().to_string());
        }
    }
    found
}

#[test]
fn a_stop_signal_leaves_complete_frames_only_and_exits_128_plus_its_number() {
    let d = tmp();
    let pattern = shot(d.path(), 24);
    let mut stopped = 0;
    for (trial, (signal, code)) in [("TERM", 143), ("INT", 130), ("HUP", 129), ("TERM", 143)]
        .into_iter()
        .enumerate()
    {
        let out = d.path().join(format!("out{trial}"));
        let child = Command::new(env!("CARGO_BIN_EXE_awam"))
            .args([
                "denoise",
                "--threads",
                "2",
                "--mask",
                "{stem}_m.png",
                "--json",
            ])
            .arg(&pattern)
            .arg("--out-dir")
            .arg(&out)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // a different moment each trial, while frames are being written
        std::thread::sleep(Duration::from_millis(150 + 90 * trial as u64));
        let status = Command::new("kill")
            .args([format!("-{signal}"), child.id().to_string()])
            .status()
            .unwrap();
        assert!(status.success());
        let o = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!err.contains("panicked"), "{err}");
        if o.status.code() == Some(0) {
            // finished before the signal: nothing to check about stopping
            continue;
        }
        assert_eq!(o.status.code(), Some(code), "SIG{signal}: {err}");
        stopped += 1;
        // what was done is recorded: a record per finished frame and per stopped one, and
        // a line whose counts agree with them
        let records = String::from_utf8_lossy(&o.stdout);
        let count = |s: &str| records.matches(&format!("\"status\": \"{s}\"")).count();
        let why = match signal {
            "TERM" => "terminated (SIGTERM)",
            "INT" => "interrupted",
            _ => "hung up (SIGHUP)",
        };
        let line = format!(
            "awam: {why}: 24 frames: {} done, 0 skipped, 0 failed, {} stopped, ",
            count("done"),
            count("stopped")
        );
        assert!(err.contains(&line), "{line}\n{err}\n{records}");
        assert_eq!(records.lines().count(), count("done") + count("stopped"));
        for r in records
            .lines()
            .filter(|r| r.contains("\"status\": \"done\""))
        {
            let output = r
                .split("\"output\": \"")
                .nth(1)
                .unwrap()
                .split('"')
                .next()
                .unwrap();
            io::read(Path::new(output), u64::MAX).unwrap();
        }
        if out.exists() {
            assert_eq!(temp_files(&out), Vec::<String>::new(), "SIG{signal}");
            for e in fs::read_dir(&out).unwrap() {
                let p = e.unwrap().path();
                let name = p.file_name().unwrap().to_string_lossy().into_owned();
                if let Some(stem) = name.strip_suffix(".exr") {
                    // an image is written last: its mask is there, and both are whole
                    io::read(&p, u64::MAX).unwrap();
                    io::read(&out.join(format!("{stem}_m.png")), u64::MAX).unwrap();
                }
            }
        }
    }
    assert!(
        stopped >= 2,
        "only {stopped} of 4 runs were still going when signalled"
    );
}

#[test]
fn diff_of_a_file_with_itself_is_zero_even_when_it_holds_nan() {
    use exr::prelude::*;
    let d = tmp();
    let p = d.path().join("nan.exr");
    let n = f32::NAN;
    write_rgb_file(&p, 8, 8, |_, y| {
        if y < 4 {
            (n, n, n)
        } else {
            (f32::INFINITY, 1.0, n)
        }
    })
    .unwrap();
    let o = awam(&[&"diff", &p, &p, &"--max-abs", &"0"]);
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    expect_code(&o, 0);
    assert!(
        out.contains("MAE 0.000000") && out.contains("PSNR inf"),
        "{out}"
    );
}

#[test]
fn a_frame_that_would_need_more_memory_than_allowed_is_refused_before_decoding() {
    let d = tmp();
    let out = d.path().join("o.exr");
    let o = awam(&[
        &"denoise",
        &fixture("cornell", EXR16),
        &"-o",
        &out,
        &"--max-memory",
        &"20M",
    ]);
    let err = expect_code(&o, 1);
    assert!(
        err.contains("needs about") && err.contains("--max-memory"),
        "{err}"
    );
    assert!(!out.exists());
    // the same frame fits in the default limit and in an explicit larger one
    expect_code(
        &awam(&[
            &"denoise",
            &fixture("cornell", EXR16),
            &"-o",
            &out,
            &"--max-memory",
            &"1G",
        ]),
        0,
    );
    fs::remove_file(&out).unwrap();
    refused(&out, "--max-memory", &["0", "lots", "-5M"]);
}

/// Each value of `flag` is a usage error that names the flag, and nothing is written.
fn refused(out: &Path, flag: &str, values: &[&str]) {
    for bad in values {
        let err = expect_code(
            &awam(&[
                &"denoise",
                &fixture("cornell", EXR16),
                &"-o",
                &out,
                &flag,
                bad,
            ]),
            2,
        );
        assert!(err.contains(flag), "{bad}: {err}");
    }
    assert!(!out.exists());
}

#[test]
fn thread_counts_are_bounded() {
    let d = tmp();
    let out = d.path().join("o.exr");
    refused(
        &out,
        "--threads",
        &["1000000", "18446744073709551616", "-1", "many"],
    );
}

#[test]
fn an_image_of_no_pixels_comes_back_as_it_is_from_every_method() {
    for (w, h) in [(0, 0), (0, 5), (5, 0)] {
        let image =
            awam::Image::new(w, h, vec![Vec::new(); 3], None, awam::Transfer::Linear).unwrap();
        let what = format!("{w}x{h}");
        for p in [awam::Params::DEFAULT, awam::Params::PAPER] {
            let lent = awam::denoise(&image, &p).unwrap();
            let given = awam::denoise_owned(image.clone(), awam::Guides::NONE, &p).unwrap();
            let banded = awam::denoise_in_bands_owned(image.clone(), &awam::Guides::NONE, &p, 1);
            for out in [lent, given, banded.unwrap()] {
                assert_eq!((out.image.width, out.image.height), (w, h), "{what}");
                assert_eq!(out.image.color.len(), 3, "{what}");
                assert!(
                    out.noisy_mask.is_empty() && out.firefly_mask.is_empty(),
                    "{what}"
                );
            }
        }
        for m in [
            awam::Method::MEDIAN,
            awam::Method::GAUSSIAN,
            awam::Method::BILATERAL,
            awam::Method::NLMEANS,
        ] {
            let out = m.apply(&image).unwrap();
            assert_eq!((out.width, out.height), (w, h), "{what} {}", m.name());
        }
        // temporal filtering says why it can't prepare such a frame
        let err = awam::Frame::prepare(&image, &awam::Guides::NONE, &awam::Params::DEFAULT)
            .err()
            .expect("refused");
        assert!(err.to_string().contains("no pixels"), "{err}");
    }
}
