//! Golden images: the output of each preset for every noisy fixture is stored under
//! `tests/golden/<preset>/` and compared exactly (every decoded sample bit for bit).
//! With render passes, the default preset's output for each fixture that has them is
//! pinned by a 64-bit hash of its samples' bits in `tests/golden/passes.txt` (the outputs
//! themselves would be several MB). `AWAM_REGENERATE=1 cargo test --test golden` rewrites
//! them on purpose.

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

/// FNV-1a over the bits of every sample, plane after plane, with the size first.
fn fnv1a(width: usize, height: usize, planes: &[&[f32]]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let words = [width as u32, height as u32, planes.len() as u32]
        .into_iter()
        .chain(planes.iter().flat_map(|p| p.iter()).map(|v| v.to_bits()));
    for w in words {
        for b in w.to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

#[test]
fn the_default_preset_with_render_passes_matches_the_golden_hashes() {
    let regenerate = std::env::var_os("AWAM_REGENERATE").is_some_and(|v| v == "1");
    let golden = root().join("tests/golden/passes.txt");
    let limits = io::Limits::new(io::DEFAULT_MAX_PIXELS, u64::MAX);
    let mut lines = Vec::new();
    for scene in ["checker_aov", "room"] {
        let mut inputs: Vec<PathBuf> = std::fs::read_dir(root().join("fixtures").join(scene))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.to_string_lossy().ends_with("spp.exr"))
            .collect();
        inputs.sort();
        assert_eq!(inputs.len(), 5, "{scene}: 2-32 spp");
        for input in inputs {
            let decoded = io::read_with(&input, &limits).unwrap();
            let passes = io::read_passes(&decoded, &io::PassSpec::AUTO, &limits).unwrap();
            assert!(passes.guides.albedo.is_some() && passes.guides.normal.is_some());
            let out = awam::denoise_guided(&decoded.image, &passes.guides, &awam::Params::DEFAULT)
                .unwrap();
            let img = &out.image;
            let planes: Vec<&[f32]> = img.color.iter().chain(&img.alpha).map(|p| &p[..]).collect();
            let name = input.file_name().unwrap().to_string_lossy().into_owned();
            lines.push(format!(
                "{name} {:016x}",
                fnv1a(img.width, img.height, &planes)
            ));
        }
    }
    let got = lines.join("\n") + "\n";
    if regenerate {
        std::fs::write(&golden, &got).unwrap();
        return;
    }
    let want = std::fs::read_to_string(&golden).unwrap_or_else(|_| {
        panic!(
            "{} is missing; run AWAM_REGENERATE=1 cargo test --test golden",
            golden.display()
        )
    });
    assert_eq!(
        got, want,
        "outputs with render passes differ from their golden hashes"
    );
}
