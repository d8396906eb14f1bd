//! Golden images: the output of each preset for every noisy fixture is stored under
//! `tests/golden/<preset>/` and compared exactly (every decoded sample bit for bit).
//! `AWAM_REGENERATE=1 cargo test --test golden` rewrites them on purpose.

mod common;
use awam::io;
use common::root;
use std::path::{Path, PathBuf};

fn noisy_fixtures() -> Vec<PathBuf> {
    let mut v = Vec::new();
    for scene in ["cornell", "checker"] {
        for e in std::fs::read_dir(root().join("fixtures").join(scene)).unwrap() {
            let p = e.unwrap().path();
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            if name.contains("spp.") && (name.ends_with(".png") || name.ends_with(".exr")) {
                v.push(p);
            }
        }
    }
    v.sort();
    assert!(
        v.len() >= 24,
        "expected 2 scenes x 6 spp levels x 2 formats, found {}",
        v.len()
    );
    v
}

/// Every sample of every plane as raw bits, for an exact comparison.
fn sample_bits(path: &Path) -> (usize, usize, Vec<Vec<u32>>) {
    let d = io::read(path, u64::MAX).unwrap();
    let planes = d
        .image
        .color
        .iter()
        .chain(d.image.alpha.iter())
        .map(|p| p.iter().map(|v| v.to_bits()).collect())
        .collect();
    (d.image.width, d.image.height, planes)
}

fn check(preset: &str, params: &awam::Params) {
    let regenerate = std::env::var_os("AWAM_REGENERATE").is_some_and(|v| v == "1");
    let golden_dir = root().join("tests/golden").join(preset);
    std::fs::create_dir_all(&golden_dir).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let mut failures = Vec::new();
    for input in noisy_fixtures() {
        let name = input.file_name().unwrap();
        let mut decoded = io::read(&input, u64::MAX).unwrap();
        let out = awam::denoise(&decoded.image, params).unwrap();
        let produced = tmp.path().join(name);
        io::write(&produced, &out.image, Some(&mut decoded.source)).unwrap();
        let golden = golden_dir.join(name);
        if regenerate {
            std::fs::copy(&produced, &golden).unwrap();
            continue;
        }
        assert!(
            golden.exists(),
            "{} has no golden; run AWAM_REGENERATE=1 cargo test --test golden",
            golden.display()
        );
        if sample_bits(&produced) != sample_bits(&golden) {
            failures.push(name.to_string_lossy().into_owned());
        }
    }
    assert!(
        failures.is_empty(),
        "{preset}: outputs differ from their goldens: {failures:?}"
    );
}

#[test]
fn paper_preset_matches_the_goldens() {
    check("paper", &awam::Params::PAPER);
}

#[test]
fn default_preset_matches_the_goldens() {
    check("default", &awam::Params::DEFAULT);
}
