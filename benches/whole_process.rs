//! The whole `awam denoise` process on frames from 512×512 to 7680×4320 (and 16384×16384
//! with `AWAM_SIZES=16k`): wall time, CPU time and peak resident memory of the real
//! binary, the median of three runs per size.
//!
//!   cargo bench --bench whole_process
//!   AWAM_SIZES=8k,16k AWAM_ARGS="--max-memory 9G" cargo bench --bench whole_process
//!
//! Each frame is the checker fixture at 16 spp mirrored to size (as `benches/denoise.rs`
//! makes its 1920×1080 frame), written as a float RGB ZIP EXR into a temporary folder;
//! `AWAM_ARGS` adds arguments to every run (default `--aux none`). Not a criterion bench:
//! criterion times a function in this process, and what this measures is a whole other
//! process, reading and writing included.

use awam::io;

mod common;
use common::tiled;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

/// What the children waited for so far used: (user + system CPU seconds, peak RSS bytes).
fn children_usage() -> (f64, u64) {
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: getrusage fills the struct it is given and keeps no pointer to it.
    assert_eq!(unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut u) }, 0);
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    (
        secs(u.ru_utime) + secs(u.ru_stime),
        u.ru_maxrss as u64 * 1024,
    )
}

/// One run of `awam denoise input -o output args`: (wall seconds, CPU seconds).
fn run(input: &Path, output: &Path, args: &[String]) -> (f64, f64) {
    let _ = std::fs::remove_file(output);
    let (cpu0, _) = children_usage();
    let start = Instant::now();
    let status = Command::new(env!("CARGO_BIN_EXE_awam"))
        .arg("denoise")
        .arg(input)
        .arg("-o")
        .arg(output)
        .arg("-q")
        .args(args)
        .status()
        .expect("awam runs");
    let wall = start.elapsed().as_secs_f64();
    assert!(status.success(), "awam failed on {}", input.display());
    (wall, children_usage().0 - cpu0)
}

fn main() {
    // `cargo bench` passes `--bench`; `cargo test --all-targets` runs this without it, and
    // then it only checks, on the smallest frame once, that the measurement works
    let measuring = std::env::args().any(|a| a == "--bench");
    let sizes: Vec<(&str, usize, usize)> = [
        ("512", 512, 512),
        ("1k", 1024, 1024),
        ("1080p", 1920, 1080),
        ("4k", 3840, 2160),
        ("8k", 7680, 4320),
        ("16k", 16384, 16384),
    ]
    .into_iter()
    .collect();
    let wanted = match std::env::var("AWAM_SIZES") {
        Ok(v) if measuring => v,
        _ if measuring => "512,1k,1080p,4k,8k".into(),
        _ => "512".into(),
    };
    let repeats = if measuring { 3 } else { 1 };
    let args: Vec<String> = std::env::var("AWAM_ARGS")
        .unwrap_or_else(|_| "--aux none".into())
        .split_whitespace()
        .map(String::from)
        .collect();
    let src = io::read(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures/checker/checker_0016spp.exr"),
        u64::MAX,
    )
    .unwrap()
    .image;
    let dir = tempfile::tempdir().unwrap();
    println!("awam denoise {} (median of {repeats} runs)", args.join(" "));
    println!("| frame | megapixels | wall | MP/s | CPU / wall | peak RSS | RSS / beauty |");
    println!("|---|---|---|---|---|---|---|");
    // ascending sizes: the children's peak RSS so far is the latest frame's
    for (name, w, h) in sizes
        .into_iter()
        .filter(|(n, _, _)| wanted.split(',').any(|x| x.trim() == *n))
    {
        let input = dir.path().join(format!("{name}.exr"));
        let image = tiled(&src, w, h);
        io::write(&input, &image, None).unwrap();
        drop(image);
        let output = dir.path().join("out.exr");
        let mut runs: Vec<(f64, f64)> = (0..repeats).map(|_| run(&input, &output, &args)).collect();
        runs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (wall, cpu) = runs[runs.len() / 2];
        let (_, peak) = children_usage();
        let mp = (w * h) as f64 / 1e6;
        let beauty = (w * h * 12) as f64;
        println!(
            "| {w}×{h} | {mp:.2} | {wall:.2} s | {:.1} | {:.2} | {:.0} MB | {:.2} |",
            mp / wall,
            cpu / wall,
            peak as f64 / 1e6,
            peak as f64 / beauty
        );
        let _ = std::fs::remove_file(&input);
    }
}
