//! Criterion benches on the fixtures: each kernel, the whole paper pipeline, serial
//! against parallel, and a 1920x1080 frame tiled from a fixture.
//!
//!   cargo bench --bench denoise
//!
//! Throughput is reported in pixels per second (criterion's "elem/s").

use awam::{io, Guides, Image, Params};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::path::PathBuf;

mod common;
use common::tiled;

fn fixture(name: &str) -> Image {
    let scene = name.split('_').next().unwrap();
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(scene)
        .join(name);
    io::read(&p, u64::MAX).unwrap().image
}

fn pools() -> Vec<(usize, rayon::ThreadPool)> {
    let all = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut v = vec![1];
    if all > 1 {
        v.push(all);
    }
    v.into_iter()
        .map(|n| {
            (
                n,
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .build()
                    .unwrap(),
            )
        })
        .collect()
}

/// The paper preset's three stages on one channel of the 1920x1080 frame of [`pipeline`].
fn kernels(c: &mut Criterion) {
    let img = tiled(&fixture("checker_0016spp.exr"), 1920, 1080);
    let (w, h) = (img.width, img.height);
    let p = Params::PAPER;
    let plane = &img.color[0];
    let mut a1 = vec![0f32; w * h];
    let mut mask = vec![0u8; w * h];
    awam::bench::replace_fireflies(plane, w, h, p.window, p.firefly_k, &mut a1, &mut mask);
    // the noise mask the reconstruction reads, its own (the noise bench overwrites `mask`)
    let mut noisy = vec![0u8; w * h];
    awam::bench::noise_mask(&a1, w, h, p.window, p.threshold, &mut noisy);
    let mut g = c.benchmark_group("kernels-1920x1080");
    g.throughput(Throughput::Elements((w * h) as u64));
    for (n, pool) in pools() {
        g.bench_function(BenchmarkId::new("firefly", n), |b| {
            b.iter(|| {
                pool.install(|| {
                    awam::bench::replace_fireflies(
                        plane,
                        w,
                        h,
                        p.window,
                        p.firefly_k,
                        &mut a1,
                        &mut mask,
                    )
                })
            })
        });
        g.bench_function(BenchmarkId::new("noise", n), |b| {
            b.iter(|| {
                pool.install(|| {
                    awam::bench::noise_mask(&a1, w, h, p.window, p.threshold, &mut mask)
                })
            })
        });
        let mut out = vec![0f32; w * h];
        g.bench_function(BenchmarkId::new("reconstruct", n), |b| {
            b.iter(|| pool.install(|| awam::bench::reconstruct(&a1, &noisy, w, h, &p, &mut out)))
        });
    }
    g.finish();
}

/// The planes of `src` tiled like [`tiled`] to `w x h`.
fn tiled_planes(src: &[Vec<f32>], sw: usize, sh: usize, w: usize, h: usize) -> Vec<Vec<f32>> {
    let img = Image::new(sw, sh, src.to_vec(), None, awam::Transfer::Linear).unwrap();
    tiled(&img, w, h).color
}

/// The default preset on a 1920x1080 frame tiled from the checker fixture with passes,
/// with and without them (the same frame), to see what the feature terms cost; and the
/// wide pass alone on that frame, which costs about as much as the second pass's feature
/// terms (its time includes one copy of the six guard planes, which the preset does not
/// make); and the albedo's non-local means alone.
fn guided(c: &mut Criterion) {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/checker_aov/checker_aov_0016spp.exr");
    let limits = io::Limits::new(io::DEFAULT_MAX_PIXELS, u64::MAX);
    let decoded = io::read_with(&p, &limits).unwrap();
    let passes = io::read_passes(&decoded, &io::PassSpec::AUTO, &limits).unwrap();
    let (sw, sh) = (decoded.image.width, decoded.image.height);
    let (w, h) = (1920, 1080);
    let img = tiled(&decoded.image, w, h);
    let guides = Guides {
        albedo: passes
            .guides
            .albedo
            .as_ref()
            .map(|a| tiled_planes(a, sw, sh, w, h)),
        normal: passes
            .guides
            .normal
            .as_ref()
            .map(|n| tiled_planes(n, sw, sh, w, h)),
        motion: None,
    };
    // the wide pass alone (docs/algorithm.md 4.4), on the frame's colour, guarded by the
    // passes with the factors the default preset gives them in effect for an RGB beauty:
    // 1 / 0.6 on the albedo, 1 / 0.1 on the unit normals (Mitsuba's are unit already); the
    // division by the albedo before it and the product after are not in this bench
    let guard_planes: Vec<(&[f32], f32)> = guides
        .albedo
        .iter()
        .flatten()
        .map(|p| (&p[..], 1.0 / 0.6))
        .chain(guides.normal.iter().flatten().map(|p| (&p[..], 10.0)))
        .collect();
    let mut g = c.benchmark_group("guided");
    g.sample_size(10);
    g.throughput(Throughput::Elements((w * h) as u64));
    for (n, pool) in pools() {
        g.bench_function(BenchmarkId::new("wide-pass-1920x1080", n), |b| {
            b.iter_batched_ref(
                || img.color.clone(),
                |values| pool.install(|| awam::bench::wide_pass(values, w, h, &guard_planes)),
                criterion::BatchSize::LargeInput,
            )
        });
        // the albedo's non-local means (docs/algorithm.md 4.3) at the strength the preset
        // gives it at 16 spp (0.4 times a median noise level of about 0.14)
        if let Some(albedo) = &guides.albedo {
            g.bench_function(BenchmarkId::new("albedo-nl-means-1920x1080", n), |b| {
                b.iter(|| pool.install(|| awam::bench::albedo_nl_means(albedo, w, h, 0.056)))
            });
        }
        // the non-local pass (docs/algorithm.md 3.5) alone, on the frame's colour, at a
        // level of 0.15 (about the median of this frame's) and no texture measured: every
        // pixel weighs all 24 neighbours
        g.bench_function(BenchmarkId::new("non-local-pass-1920x1080", n), |b| {
            let inv = vec![1.0 / (2.1 * 0.15); w * h];
            let texture = vec![0.0; w * h];
            b.iter_batched_ref(
                || img.color.clone(),
                |values| pool.install(|| awam::bench::non_local(values, w, h, &inv, 2.1, &texture)),
                criterion::BatchSize::LargeInput,
            )
        });
        g.bench_function(BenchmarkId::new("default-1920x1080-no-passes", n), |b| {
            b.iter(|| pool.install(|| awam::denoise(&img, &Params::DEFAULT).unwrap()))
        });
        g.bench_function(BenchmarkId::new("default-1920x1080-passes", n), |b| {
            b.iter(|| {
                pool.install(|| awam::denoise_guided(&img, &guides, &Params::DEFAULT).unwrap())
            })
        });
    }
    g.finish();
}

fn pipeline(c: &mut Criterion) {
    let small = fixture("cornell_0016spp.png");
    let hd = tiled(&fixture("checker_0016spp.exr"), 1920, 1080);
    let mut g = c.benchmark_group("pipeline");
    g.sample_size(10);
    for (label, img, params) in [
        ("default-256x192", &small, Params::DEFAULT),
        ("default-1920x1080", &hd, Params::DEFAULT),
        ("paper-256x192", &small, Params::PAPER),
        ("paper-1920x1080", &hd, Params::PAPER),
    ] {
        g.throughput(Throughput::Elements(img.pixels() as u64));
        for (n, pool) in pools() {
            g.bench_function(BenchmarkId::new(label, n), |b| {
                b.iter(|| pool.install(|| awam::denoise(img, &params).unwrap()))
            });
        }
    }
    g.finish();
}

/// awam's own reading and writing of a 1920x1080 float RGB EXR, uncompressed and ZIP
/// (`io::read`, then `io::write` back into the file's own structure), with no filtering:
/// what the whole process spends besides denoising.
fn exr_io(c: &mut Criterion) {
    use exr::prelude::*;
    let hd = tiled(&fixture("checker_0016spp.exr"), 1920, 1080);
    let dir = tempfile::tempdir().unwrap();
    let mut g = c.benchmark_group("io");
    g.sample_size(10);
    g.throughput(Throughput::Elements(hd.pixels() as u64));
    for (label, encoding) in [
        ("read-write-1920x1080-uncompressed", Encoding::UNCOMPRESSED),
        ("read-write-1920x1080-zip", Encoding::SMALL_LOSSLESS),
    ] {
        let path = dir.path().join(format!("{label}.exr"));
        let channels = ["R", "G", "B"]
            .iter()
            .zip(&hd.color)
            .map(|(name, p)| AnyChannel::new(*name, FlatSamples::F32(p.clone())))
            .collect();
        let layer = Layer::new(
            (hd.width, hd.height),
            LayerAttributes::default(),
            encoding,
            AnyChannels::sort(channels),
        );
        exr::image::Image::from_layer(layer)
            .write()
            .to_file(&path)
            .unwrap();
        let out = dir.path().join("out.exr");
        g.bench_function(label, |b| {
            b.iter(|| {
                let mut decoded = io::read(&path, u64::MAX).unwrap();
                io::write(&out, &decoded.image, Some(&mut decoded.source)).unwrap();
            })
        });
    }
    g.finish();
}

criterion_group!(benches, kernels, pipeline, guided, exr_io);
criterion_main!(benches);
