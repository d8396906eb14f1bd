//! The real binary in temporary folders: success, every error path, masks, atomic writes,
//! determinism across thread counts and instruction sets.

mod common;
use awam::io;
use common::{awam, expect_code, fixture, listing};
use std::fs;
use std::path::Path;

const PNG16: &str = "cornell_0016spp.png";
const EXR16: &str = "cornell_0016spp.exr";

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

#[test]
fn denoises_png_and_exr_and_prints_a_summary() {
    let d = tmp();
    for name in [PNG16, EXR16] {
        let out = d.path().join(name);
        let o = awam(&[&"denoise", &fixture("cornell", name), &"-o", &out]);
        let err = expect_code(&o, 0);
        assert!(
            err.contains("256x192 RGB") && err.contains("noisy") && err.contains("fireflies"),
            "{err}"
        );
        assert_eq!(err.lines().count(), 1, "{err}");
        let back = io::read(&out, u64::MAX).unwrap();
        assert_eq!((back.image.width, back.image.height), (256, 192));
    }
}

#[test]
fn quiet_prints_nothing() {
    let d = tmp();
    let o = awam(&[
        &"denoise",
        &fixture("cornell", PNG16),
        &"-o",
        &d.path().join("o.png"),
        &"--quiet",
    ]);
    assert_eq!(expect_code(&o, 0), "");
    assert!(o.stdout.is_empty());
}

#[test]
fn invalid_parameters_exit_2_before_reading_any_file() {
    let d = tmp();
    // The input does not exist: reading it would give exit code 1, so exit code 2 shows
    // that the parameters were refused first.
    let missing = d.path().join("missing.png");
    let out = d.path().join("o.png");
    let cases: &[(&[&str], &str)] = &[
        (&["--window", "4"], "--window"),
        (&["--window", "1"], "--window"),
        (&["--max-window", "7", "--window", "9"], "--max-window"),
        (&["--max-window", "10"], "--max-window"),
        (&["--beta", "1"], "--beta"),
        (&["--beta", "0.5"], "--beta"),
        (&["--sigma-i", "0"], "--sigma-i"),
        (&["--sigma-i", "-3"], "--sigma-i"),
        (&["--threshold", "nan"], "--threshold"),
        (&["--kappa", "inf"], "--kappa"),
        (&["--firefly-k", "-inf"], "--firefly-k"),
        (&["--beta", "NaN"], "--beta"),
        (&["--window", "abc"], "--window"),
        (&["--preset", "nope"], "--preset"),
    ];
    for (flags, name) in cases {
        let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![&"denoise", &missing, &"-o", &out];
        for f in flags.iter() {
            args.push(f);
        }
        let err = expect_code(&awam(&args), 2);
        assert!(err.contains(name), "{flags:?}: {err}");
    }
    assert!(listing(d.path()).is_empty());
}

#[test]
fn unsupported_extensions_are_usage_errors() {
    let d = tmp();
    let err = expect_code(
        &awam(&[
            &"denoise",
            &fixture("cornell", PNG16),
            &"-o",
            &d.path().join("o.tif"),
        ]),
        2,
    );
    assert!(err.contains(".tif"), "{err}");
    let err = expect_code(
        &awam(&[
            &"denoise",
            &d.path().join("in.jpg"),
            &"-o",
            &d.path().join("o.png"),
        ]),
        2,
    );
    assert!(err.contains(".jpg"), "{err}");
    let err = expect_code(
        &awam(&[
            &"denoise",
            &fixture("cornell", PNG16),
            &"-o",
            &d.path().join("o.png"),
            &"--mask",
            &d.path().join("m.exr"),
        ]),
        2,
    );
    assert!(err.contains("PNG"), "{err}");
    expect_code(&awam(&[&"denoise", &fixture("cornell", PNG16)]), 2);
}

fn assert_read_error(input: &Path, what: &str) {
    let d = tmp();
    let out = d.path().join(format!(
        "o.{}",
        input.extension().unwrap().to_str().unwrap()
    ));
    let err = expect_code(&awam(&[&"denoise", &input, &"-o", &out]), 1);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains(&input.display().to_string()), "{err}");
    assert!(
        err.to_lowercase().contains(what),
        "expected '{what}': {err}"
    );
    assert!(listing(d.path()).is_empty(), "left {:?}", listing(d.path()));
}

#[test]
fn bad_files_give_one_line_and_exit_1() {
    let d = tmp();
    assert_read_error(&d.path().join("missing.png"), "no such file");
    assert_read_error(&d.path().join("missing.exr"), "no such file");

    let png = fs::read(fixture("cornell", PNG16)).unwrap();
    let exr = fs::read(fixture("cornell", EXR16)).unwrap();
    let write = |name: &str, bytes: &[u8]| {
        let p = d.path().join(name);
        fs::write(&p, bytes).unwrap();
        p
    };
    assert_read_error(&write("png-bytes.exr", &png), "content is png");
    assert_read_error(&write("exr-bytes.png", &exr), "content is openexr");
    assert_read_error(&write("text.png", b"hello, world"), "not a png");
    assert_read_error(&write("empty.exr", b""), "empty");
    assert_read_error(&write("trunc.png", &png[..png.len() / 2]), "end of file");
    assert_read_error(&write("trunc-header.exr", &exr[..200]), "");
    assert_read_error(&write("trunc.exr", &exr[..exr.len() / 2]), "");
    let mut garbled = exr.clone();
    for b in garbled[400..].iter_mut().step_by(7) {
        *b ^= 0x5a;
    }
    assert_read_error(&write("garbled.exr", &garbled), "");

    // a folder is a batch of the images inside it; one without any is a usage error
    let dir = d.path().join("dir.png");
    fs::create_dir(&dir).unwrap();
    let err = expect_code(
        &awam(&[&"denoise", &dir, &"--out-dir", &d.path().join("out")]),
        2,
    );
    assert!(err.contains("holds no .png or .exr"), "{err}");
}

#[test]
fn max_pixels_refuses_large_headers() {
    let d = tmp();
    for name in [PNG16, EXR16] {
        let out = d.path().join(name);
        let err = expect_code(
            &awam(&[
                &"denoise",
                &fixture("cornell", name),
                &"-o",
                &out,
                &"--max-pixels",
                &"49151",
            ]),
            1,
        );
        assert!(
            err.contains("49152 pixels") && err.contains("--max-pixels"),
            "{err}"
        );
        expect_code(
            &awam(&[
                &"denoise",
                &fixture("cornell", name),
                &"-o",
                &out,
                &"--max-pixels",
                &"49152",
                &"-q",
            ]),
            0,
        );
    }
}

#[test]
fn writing_over_the_input_needs_in_place() {
    let d = tmp();
    let input = d.path().join("frame.png");
    fs::copy(fixture("cornell", PNG16), &input).unwrap();
    let before = fs::read(&input).unwrap();
    let err = expect_code(&awam(&[&"denoise", &input, &"-o", &input]), 2);
    assert!(err.contains("--in-place"), "{err}");
    // the same file under another spelling
    let other = d.path().join(".").join("frame.png");
    expect_code(&awam(&[&"denoise", &input, &"-o", &other]), 2);
    assert_eq!(fs::read(&input).unwrap(), before);
    expect_code(&awam(&[&"denoise", &input, &"--in-place", &"-q"]), 0);
    assert_ne!(fs::read(&input).unwrap(), before);
    assert_eq!(listing(d.path()), vec!["frame.png"]);
}

#[test]
fn a_failed_run_keeps_the_existing_output() {
    let d = tmp();
    let out = d.path().join("o.png");
    fs::write(&out, b"precious").unwrap();
    let bad = d.path().join("bad.png");
    fs::write(&bad, b"\x89PNG\r\n\x1a\nnot really").unwrap();
    expect_code(&awam(&[&"denoise", &bad, &"-o", &out]), 1);
    assert_eq!(fs::read(&out).unwrap(), b"precious");
    assert_eq!(listing(d.path()), vec!["bad.png", "o.png"]);
    // a folder that does not exist: nothing written anywhere
    let err = expect_code(
        &awam(&[
            &"denoise",
            &fixture("cornell", PNG16),
            &"-o",
            &d.path().join("no/such/dir/o.png"),
        ]),
        1,
    );
    assert!(err.contains("can't write"), "{err}");
}

#[test]
fn masks_are_8bit_binary_pngs() {
    let d = tmp();
    let (m, f) = (d.path().join("mask.png"), d.path().join("ff.png"));
    // K = 2 makes the firefly test fire at m = 3 so both masks have content.
    let o = awam(&[
        &"denoise",
        &fixture("cornell", PNG16),
        &"-o",
        &d.path().join("o.png"),
        &"--mask",
        &m,
        &"--firefly-mask",
        &f,
        &"--firefly-k",
        &"2",
    ]);
    let err = expect_code(&o, 0);
    for p in [&m, &f] {
        let img = image::open(p).unwrap();
        assert_eq!(img.color(), image::ColorType::L8);
        assert_eq!((img.width(), img.height()), (256, 192));
        let bytes = img.as_bytes();
        assert!(bytes.iter().all(|&b| b == 0 || b == 255));
        assert!(bytes.contains(&255));
    }
    let noisy = image::open(&m)
        .unwrap()
        .as_bytes()
        .iter()
        .filter(|&&b| b == 255)
        .count();
    assert!(err.contains(&format!("({noisy} px)")), "{err}");
}

/// Runs `run(variant, fixture, output)` for each variant on the PNG and the EXR fixture and
/// asserts that every variant wrote the same bytes.
fn assert_same_bytes_across(
    what: &str,
    variants: &[&str],
    run: impl Fn(&str, &Path, &Path) -> std::process::Output,
) {
    assert_same_bytes_on(
        &[("cornell", PNG16), ("cornell", EXR16)],
        what,
        variants,
        run,
    );
}

/// [`assert_same_bytes_across`] on the fixture frames `inputs` (scene, file name).
fn assert_same_bytes_on(
    inputs: &[(&str, &str)],
    what: &str,
    variants: &[&str],
    run: impl Fn(&str, &Path, &Path) -> std::process::Output,
) {
    let d = tmp();
    for &(scene, name) in inputs {
        let ext = Path::new(name).extension().unwrap().to_str().unwrap();
        let outs: Vec<Vec<u8>> = variants
            .iter()
            .map(|v| {
                let out = d.path().join(format!("{v}.{ext}"));
                expect_code(&run(v, &fixture(scene, name), &out), 0);
                fs::read(&out).unwrap()
            })
            .collect();
        assert!(
            outs.windows(2).all(|w| w[0] == w[1]),
            "{name}: outputs differ across {what}"
        );
    }
}

#[test]
fn output_is_byte_identical_for_every_thread_count() {
    assert_same_bytes_across("thread counts", &["1", "2", "3", "0"], |t, input, out| {
        awam(&[
            &"denoise",
            &input,
            &"-o",
            &out,
            &"--threads",
            &t,
            &"-q",
            &"--firefly-k",
            &"2.5",
        ])
    });
}

/// The default preset's filtering kernel is built for several instruction sets (4, 8 and 16
/// lanes) and picks the widest at run time; `AWAM_MAX_ISA` caps it. Every build must give
/// the same bytes (on a machine without AVX2 or AVX-512 the caps change nothing and the
/// test still passes).
#[test]
fn output_is_byte_identical_for_every_instruction_set() {
    assert_same_bytes_across(
        "instruction sets",
        &["base", "avx2", "avx512"],
        denoise_on_isa,
    );
}

/// `awam denoise -q INPUT -o OUT` with the instruction set capped at `isa`.
fn denoise_on_isa(isa: &str, input: &Path, out: &Path) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_awam"))
        .args(["denoise", "-q"])
        .arg(input)
        .arg("-o")
        .arg(out)
        .env("AWAM_MAX_ISA", isa)
        .output()
        .unwrap()
}

/// With render passes the second pass reads feature planes and the wide pass runs
/// (docs/algorithm.md 4.4), each built for every instruction set too: the same bytes on
/// each, for a Mitsuba and a Blender frame.
#[test]
fn guided_output_is_byte_identical_for_every_instruction_set() {
    assert_same_bytes_on(
        &[
            ("checker_aov", "checker_aov_0004spp.exr"),
            ("room", "room_0008spp.exr"),
        ],
        "instruction sets",
        &["base", "avx2", "avx512"],
        denoise_on_isa,
    );
}

#[test]
fn non_finite_and_negative_exr_values_are_counted_and_replaced() {
    let d = tmp();
    let input = d.path().join("bad.exr");
    let mut img = io::read(&fixture("cornell", EXR16), u64::MAX).unwrap();
    img.image.color[0][1000] = f32::NAN;
    img.image.color[1][2000] = f32::INFINITY;
    img.image.color[2][3000] = f32::NEG_INFINITY;
    img.image.color[2][4000] = -0.25;
    io::write(&input, &img.image, Some(&mut img.source)).unwrap();
    let out = d.path().join("o.exr");
    let err = expect_code(&awam(&[&"denoise", &input, &"-o", &out]), 0);
    assert!(
        err.contains("non-finite 3") && err.contains("negative 1"),
        "{err}"
    );
    let back = io::read(&out, u64::MAX).unwrap();
    assert!(back
        .image
        .color
        .iter()
        .flatten()
        .all(|v| v.is_finite() && *v >= 0.0));
}

#[test]
fn help_shows_every_parameter_and_its_default() {
    let o = awam(&[&"denoise", &"--help"]);
    let text = String::from_utf8_lossy(&o.stdout)
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ");
    for flag in [
        "--window",
        "--threshold",
        "--firefly-k",
        "--min-clean",
        "--max-window",
        "--beta",
        "--sigma-i",
        "--kappa",
        "--mask",
        "--firefly-mask",
        "--threads",
        "--in-place",
        "--max-pixels",
        "--quiet",
        "--preset",
    ] {
        assert!(text.contains(flag), "{flag} missing from help");
    }
    let row = |p: &awam::Params| {
        format!(
            "--window {} --threshold {} --firefly-k {} --min-clean {} --max-window {} --beta {} --sigma-i {} --kappa {}",
            p.window, p.threshold, p.firefly_k, p.min_clean, p.max_window, p.beta, p.sigma_i, p.kappa
        )
    };
    assert!(
        text.contains(&format!("default {}", row(&awam::Params::DEFAULT))),
        "{text}"
    );
    assert!(
        text.contains(&format!("paper {}", row(&awam::Params::PAPER))),
        "{text}"
    );
}

#[test]
fn version_names_the_kernels_instruction_set() {
    let o = awam(&[&"-V"]);
    expect_code(&o, 0);
    let short = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        short.starts_with(&format!("awam {} (", env!("CARGO_PKG_VERSION"))),
        "{short}"
    );
    assert_eq!(short.lines().count(), 1, "{short}");
    let long = String::from_utf8_lossy(&awam(&[&"--version"]).stdout).into_owned();
    for line in [
        "filtering kernel: ",
        "kernels in this build: base (",
        "this CPU runs: base (",
        "target: ",
    ] {
        assert!(long.contains(line), "{line}: {long}");
    }
    // the cap is seen, and names the kernel that runs
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_awam"))
        .arg("--version")
        .env("AWAM_MAX_ISA", "base")
        .output()
        .unwrap();
    let capped = String::from_utf8_lossy(&o.stdout);
    assert!(capped.contains("filtering kernel: base ("), "{capped}");
    assert!(capped.contains("AWAM_MAX_ISA=base"), "{capped}");
}

#[test]
fn completions_and_man_pages_cover_every_command() {
    let bash = awam(&[&"completions", &"bash"]);
    expect_code(&bash, 0);
    let script = String::from_utf8_lossy(&bash.stdout).into_owned();
    for word in [
        "denoise",
        "report",
        "--skip-existing",
        "--albedo",
        "--frames",
    ] {
        assert!(script.contains(word), "bash completion lacks {word}");
    }
    let d = tempfile::tempdir().unwrap();
    let file = d.path().join("awam.bash");
    std::fs::write(&file, &script).unwrap();
    let syntax = std::process::Command::new("bash")
        .arg("-n")
        .arg(&file)
        .output()
        .unwrap();
    assert!(
        syntax.status.success(),
        "{}",
        String::from_utf8_lossy(&syntax.stderr)
    );
    for shell in ["zsh", "fish", "elvish", "powershell"] {
        let o = awam(&[&"completions", &shell]);
        expect_code(&o, 0);
        assert!(
            String::from_utf8_lossy(&o.stdout).contains("skip-existing"),
            "{shell}"
        );
    }
    expect_code(&awam(&[&"completions", &"tcsh"]), 2);

    let page = awam(&[&"man"]);
    expect_code(&page, 0);
    let roff = String::from_utf8_lossy(&page.stdout).into_owned();
    assert!(
        roff.contains(&format!(
            ".TH awam 1  \"awam {}\"",
            env!("CARGO_PKG_VERSION")
        )),
        "{}",
        &roff[..200.min(roff.len())]
    );
    let pages = d.path().join("man");
    expect_code(&awam(&[&"man", &"--dir", &pages]), 0);
    let mut names = common::listing(&pages);
    names.sort();
    assert_eq!(
        names,
        [
            "awam-completions.1",
            "awam-denoise.1",
            "awam-diff.1",
            "awam-eval.1",
            "awam-info.1",
            "awam-man.1",
            "awam-report.1",
            "awam.1"
        ]
    );
    let denoise = std::fs::read_to_string(pages.join("awam-denoise.1")).unwrap();
    assert!(
        denoise.contains("skip\\-existing"),
        "the denoise page has its flags"
    );
}

/// `--threads N` bounds the whole process: N workers beside the main thread and the one
/// that waits for signals, decoding and encoding the EXR included (the exr crate's own
/// parallel reader and writer would each start a pool as large as the machine). The
/// threads of the running process are counted from /proc as it runs.
#[cfg(target_os = "linux")]
#[test]
fn threads_bound_the_whole_process() {
    use std::process::Command;
    let d = tmp();
    let big = d.path().join("big.exr");
    // a 1024x768 float ZIP frame: long enough to decode and encode to be seen
    io::write(&big, &common::tiled_fixture("cornell", EXR16, 8), None).unwrap();
    let out = d.path().join("o.exr");
    for n in [1usize, 3] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_awam"))
            .args([
                "denoise",
                "-q",
                "--preset",
                "paper",
                "--threads",
                &n.to_string(),
            ])
            .arg(&big)
            .arg("-o")
            .arg(&out)
            .spawn()
            .unwrap();
        let tasks = format!("/proc/{}/task", child.id());
        let mut most = 0;
        let status = loop {
            if let Some(status) = child.try_wait().unwrap() {
                break status;
            }
            if let Ok(dir) = fs::read_dir(&tasks) {
                most = most.max(dir.count());
            }
            std::thread::sleep(std::time::Duration::from_micros(100));
        };
        assert!(status.success(), "--threads {n}: {status}");
        assert!(most > n, "--threads {n}: only {most} threads seen");
        assert!(most <= n + 2, "--threads {n}: {most} threads at once");
    }
}
