//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A small deterministic generator (SplitMix64), so tests need no RNG crate.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
}

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A fixture file by scene and name, e.g. `fixture("cornell", "cornell_0016spp.png")`.
pub fn fixture(scene: &str, name: &str) -> PathBuf {
    root().join("fixtures").join(scene).join(name)
}

/// Runs the real `awam` binary.
pub fn awam(args: &[&dyn AsRef<std::ffi::OsStr>]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_awam"))
        .args(args.iter().map(|a| a.as_ref()))
        .output()
        .expect("run awam")
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// `bash -euo pipefail -c script` in `dir`, with the tested `awam` first on the PATH: how
/// the README's shell examples are run.
pub fn shell(dir: &Path, script: &str) -> Command {
    let bin = Path::new(env!("CARGO_BIN_EXE_awam")).parent().unwrap();
    let path = format!(
        "{}:{}",
        bin.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let mut c = Command::new("bash");
    c.args(["-euo", "pipefail", "-c", script])
        .current_dir(dir)
        .env("PATH", path);
    c
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Asserts the exit code and that nothing panicked; returns stderr.
pub fn expect_code(o: &Output, code: i32) -> String {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(code), "stderr: {err}");
    assert!(!err.contains("panicked"), "panic: {err}");
    err
}

/// Files in a directory, sorted.
pub fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// Peak resident memory of the largest child process waited for so far, in bytes: a test
/// binary that runs one child alone learns that child's peak.
pub fn children_peak_rss() -> u64 {
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: getrusage fills the struct it is given and keeps no pointer to it.
    assert_eq!(
        unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut usage) },
        0
    );
    usage.ru_maxrss as u64 * 1024
}

/// Runs the real `awam` binary, and learns the peak resident memory of that child alone
/// (`wait4`'s usage, in bytes), whatever other children the test has run: its output and
/// that peak.
// the child is waited for by `wait4`, which gives its own usage (`Child::wait` does not)
#[allow(clippy::zombie_processes)]
pub fn awam_peak(args: &[&dyn AsRef<std::ffi::OsStr>]) -> (Output, u64) {
    use std::io::{Read, Seek};
    use std::os::unix::process::ExitStatusExt;
    let mut stderr_file = tempfile::tempfile().expect("a file for stderr");
    let mut child = Command::new(env!("CARGO_BIN_EXE_awam"))
        .args(args.iter().map(|a| a.as_ref()))
        .stdout(std::process::Stdio::piped())
        .stderr(stderr_file.try_clone().expect("a file for stderr"))
        .spawn()
        .expect("run awam");
    let mut stdout = Vec::new();
    child
        .stdout
        .take()
        .expect("piped")
        .read_to_end(&mut stdout)
        .expect("read awam's output");
    let mut status = 0;
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: wait4 fills the status and the struct it is given and keeps no pointer to
    // them; the child is ours and not yet waited for (Child::wait is never called on it).
    let pid = unsafe { libc::wait4(child.id() as libc::pid_t, &mut status, 0, &mut usage) };
    assert_eq!(pid, child.id() as libc::pid_t, "wait4");
    let mut stderr = Vec::new();
    stderr_file.rewind().expect("rewind stderr");
    stderr_file.read_to_end(&mut stderr).expect("read stderr");
    let output = Output {
        status: std::process::ExitStatus::from_raw(status),
        stdout,
        stderr,
    };
    (output, usage.ru_maxrss as u64 * 1024)
}

/// The fixture frame `scene/name` (its beauty) repeated `k × k` times: a large float frame.
pub fn tiled_fixture(scene: &str, name: &str, k: usize) -> awam::Image {
    let src = awam::io::read(&fixture(scene, name), u64::MAX)
        .unwrap()
        .image;
    let (sw, sh) = (src.width, src.height);
    let (w, h) = (sw * k, sh * k);
    let tile = |p: &Vec<f32>| -> Vec<f32> {
        (0..w * h)
            .map(|i| p[(i / w % sh) * sw + i % w % sw])
            .collect()
    };
    awam::Image::new(
        w,
        h,
        src.color.iter().map(tile).collect(),
        None,
        awam::Transfer::Linear,
    )
    .unwrap()
}
