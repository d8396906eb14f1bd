//! The default preset guided by render passes (albedo, normals; docs/algorithm.md
//! section 4), through the library: on the three fixtures that carry passes (Mitsuba's
//! checker with an `aov` integrator, Blender Cycles' room with its Denoising Data at
//! 256×192 and at 960×540), and on synthetic frames for the rules.

mod common;

use awam::eval::metrics::{score, Storage};
use awam::{Guides, Image, Params, Transfer};
use common::{fixture, Rng};
use exr::prelude::*;
use std::collections::HashMap;

/// Every channel of an EXR by its full name (`layer.channel` for named layers), as f32.
fn channels(scene: &str, name: &str) -> (usize, usize, HashMap<String, Vec<f32>>) {
    let img = read_all_flat_layers_from_file(fixture(scene, name)).unwrap();
    let mut map = HashMap::new();
    let mut size = (0, 0);
    for layer in &img.layer_data {
        size = (layer.size.0, layer.size.1);
        let prefix = layer
            .attributes
            .layer_name
            .as_ref()
            .map(|n| format!("{n}."))
            .unwrap_or_default();
        for ch in &layer.channel_data.list {
            map.insert(
                format!("{prefix}{}", ch.name),
                ch.sample_data.values_as_f32().collect(),
            );
        }
    }
    (size.0, size.1, map)
}

/// The three channels `group.a`, `group.b`, `group.c`.
fn group(map: &HashMap<String, Vec<f32>>, group: &str, names: [&str; 3]) -> Vec<Vec<f32>> {
    names
        .iter()
        .map(|c| {
            let key = if group.is_empty() {
                c.to_string()
            } else {
                format!("{group}.{c}")
            };
            map.get(&key)
                .unwrap_or_else(|| panic!("no channel {key}"))
                .clone()
        })
        .collect()
}

/// A fixture frame: the beauty and its passes, read by the names the renderer writes.
fn frame(scene: &str, name: &str) -> (Image, Guides) {
    if scene == "room_hd" {
        // the exr crate's flat-layer reader returns this file's one part without any
        // channels (cause not found); awam's reader finds the same Blender names in it
        let limits = awam::io::Limits::new(awam::io::DEFAULT_MAX_PIXELS, u64::MAX);
        let decoded = awam::io::read_with(&fixture(scene, name), &limits).unwrap();
        let passes = awam::io::read_passes(&decoded, &awam::io::PassSpec::AUTO, &limits).unwrap();
        return (decoded.image, passes.guides);
    }
    let (w, h, map) = channels(scene, name);
    let (beauty, albedo, normal) = match scene {
        "checker_aov" => ("", "albedo", "sh_normal"),
        _ => (
            "ViewLayer.Combined",
            "ViewLayer.Denoising Albedo",
            "ViewLayer.Denoising Normal",
        ),
    };
    let image = Image::new(
        w,
        h,
        group(&map, beauty, ["R", "G", "B"]),
        None,
        Transfer::Linear,
    )
    .unwrap();
    let guides = Guides {
        albedo: Some(group(&map, albedo, ["R", "G", "B"])),
        normal: Some(group(&map, normal, ["X", "Y", "Z"])),
        motion: None,
    };
    (image, guides)
}

/// Intel OIDN 2 (`hdr` filter) on the same frames, PSNR dB, as the team's peers script
/// measured it (README "Render passes"), per scene at 2–32 spp: without passes, with the
/// same albedo and normal, and the first sample count from which awam with passes must be
/// ahead of OIDN without them.
const OIDN: [(&str, [f64; 5], [f64; 5], u32); 3] = [
    (
        "checker_aov",
        [29.48, 31.33, 33.20, 35.06, 37.03],
        [32.28, 33.85, 35.78, 37.56, 39.41],
        2,
    ),
    (
        "room",
        [28.29, 30.25, 31.91, 33.66, 35.54],
        [30.54, 32.98, 35.46, 37.75, 39.74],
        2,
    ),
    (
        "room_hd",
        [34.08, 36.05, 37.92, 39.52, 41.17],
        [35.54, 38.04, 40.16, 41.99, 43.42],
        4,
    ),
];

/// The measured table: PSNR of the default preset with and without the passes, in every
/// cell of the three fixtures with passes (`cargo test --test guided -- --nocapture`
/// prints it). Passes must gain at least 1.9 dB in every cell (measured: at least +2.99
/// dB, room 2 spp); with them awam must be ahead of OIDN without passes (measured: by 1.26
/// dB or more, room 2 spp; on the 960×540 room from 4 spp, by 0.49 dB or more), and at
/// 8–32 spp within 1 dB of OIDN given the same passes (measured: 0.89 dB behind at most,
/// the 960×540 room at 8 spp; 1.12–1.18 dB on the room before the wide pass divided by the
/// albedo).
#[test]
fn passes_gain_in_every_cell_of_the_fixtures_with_passes() {
    let mut worst = f64::INFINITY;
    for (scene, oidn, oidn_passes, ahead_from) in OIDN {
        let (reference, _) = frame(scene, &format!("{scene}_ref.exr"));
        for (k, spp) in [2, 4, 8, 16, 32].into_iter().enumerate() {
            let (image, guides) = frame(scene, &format!("{scene}_{spp:04}spp.exr"));
            let psnr = |g: &Guides| {
                let out = awam::denoise_guided(&image, g, &Params::DEFAULT).unwrap();
                score(&out.image, Storage::ExrHalf, &reference, Storage::ExrHalf)
                    .unwrap()
                    .psnr
            };
            let (plain, with) = (psnr(&Guides::NONE), psnr(&guides));
            let gain = with - plain;
            let (oidn, oidn_passes) = (oidn[k], oidn_passes[k]);
            println!(
                "{scene} {spp:2} spp: {plain:.2} dB without passes, {with:.2} dB with \
                 ({gain:+.2} dB); OIDN {oidn:.2} without, {oidn_passes:.2} with"
            );
            if spp >= ahead_from {
                assert!(
                    with > oidn + 0.1,
                    "{scene} {spp} spp: {with:.2} dB with passes, OIDN without them {oidn:.2} dB"
                );
            }
            if spp >= 8 {
                assert!(
                    with > oidn_passes - 1.0,
                    "{scene} {spp} spp: {with:.2} dB with passes, OIDN with them {oidn_passes:.2} dB"
                );
            }
            worst = worst.min(gain);
        }
    }
    assert!(
        worst >= 1.9,
        "the passes gained only {worst:.2} dB in some cell"
    );
}

/// A textured frame: a fine checker albedo lit by a smooth gradient, with noise.
fn textured(seed: u64) -> (Image, Image, Guides) {
    let (w, h) = (48, 40);
    let mut rng = Rng(seed);
    let albedo: Vec<f32> = (0..w * h)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            if (x / 2 + y / 2) % 2 == 0 {
                0.8
            } else {
                0.1
            }
        })
        .collect();
    let clean: Vec<f32> = (0..w * h)
        .map(|i| albedo[i] * (0.5 + (i % w) as f32 / w as f32))
        .collect();
    let noisy: Vec<f32> = clean
        .iter()
        .map(|v| v * (0.4 + 1.2 * rng.unit() as f32))
        .collect();
    let img = |v: &Vec<f32>| Image::new(w, h, vec![v.clone(); 3], None, Transfer::Linear).unwrap();
    let guides = Guides {
        albedo: Some(vec![albedo.clone(); 3]),
        normal: Some(vec![vec![0.0; w * h], vec![0.0; w * h], vec![1.0; w * h]]),
        motion: None,
    };
    (img(&noisy), img(&clean), guides)
}

#[test]
fn an_albedo_keeps_the_texture_the_noise_hides() {
    let (noisy, clean, guides) = textured(7);
    let err = |g: &Guides| {
        let out = awam::denoise_guided(&noisy, g, &Params::DEFAULT)
            .unwrap()
            .image;
        out.color[0]
            .iter()
            .zip(&clean.color[0])
            .map(|(a, b)| f64::from((a - b).abs()))
            .sum::<f64>()
    };
    let (plain, with) = (err(&Guides::NONE), err(&guides));
    assert!(
        with < 0.5 * plain,
        "error {with} with the albedo, {plain} without"
    );
}

#[test]
fn the_paper_preset_ignores_the_passes() {
    let (noisy, _, guides) = textured(8);
    let a = awam::denoise(&noisy, &Params::PAPER).unwrap();
    let b = awam::denoise_guided(&noisy, &guides, &Params::PAPER).unwrap();
    assert_eq!(a.image, b.image);
    assert_eq!(a.summary, b.summary);
}

#[test]
fn passes_of_the_wrong_size_or_layout_are_refused() {
    let (noisy, _, guides) = textured(9);
    let mut short = guides.clone();
    short.albedo.as_mut().unwrap()[1].pop();
    let e = awam::denoise_guided(&noisy, &short, &Params::DEFAULT).unwrap_err();
    assert!(e.to_string().contains("albedo"), "{e}");
    let mut two = guides;
    two.normal.as_mut().unwrap().pop();
    let e = awam::denoise_guided(&noisy, &two, &Params::DEFAULT).unwrap_err();
    assert!(e.to_string().contains("normal pass has 2 channels"), "{e}");
}

#[test]
fn albedo_outside_the_unit_range_is_clamped_and_counted() {
    let (noisy, _, mut guides) = textured(10);
    let a = guides.albedo.as_mut().unwrap();
    a[0][0] = 1.5;
    a[1][3] = -0.25;
    a[2][5] = f32::NAN;
    a[2][6] = f32::INFINITY;
    let out = awam::denoise_guided(&noisy, &guides, &Params::DEFAULT).unwrap();
    assert_eq!(out.summary.albedo_clamped, 4);
    assert!(out.image.color.iter().flatten().all(|v| v.is_finite()));
    // clamping is what happens: the same as albedo held to [0, 1] (NaN as 0)
    let a = guides.albedo.as_mut().unwrap();
    (a[0][0], a[1][3], a[2][5], a[2][6]) = (1.0, 0.0, 0.0, 1.0);
    let held = awam::denoise_guided(&noisy, &guides, &Params::DEFAULT).unwrap();
    assert_eq!(out.image, held.image);
    assert_eq!(held.summary.albedo_clamped, 0);
}

#[test]
fn normals_of_any_length_mean_the_same() {
    let (noisy, _, mut guides) = textured(11);
    let a = awam::denoise_guided(&noisy, &guides, &Params::DEFAULT).unwrap();
    for p in guides.normal.as_mut().unwrap() {
        p.iter_mut().for_each(|v| *v *= 7.5);
    }
    let b = awam::denoise_guided(&noisy, &guides, &Params::DEFAULT).unwrap();
    assert_eq!(a.image, b.image);
}

#[test]
fn guided_output_is_the_same_for_every_thread_count() {
    let (image, guides) = frame("room", "room_0004spp.exr");
    let run = |n: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
            .install(|| awam::denoise_guided(&image, &guides, &Params::DEFAULT).unwrap())
    };
    let one = run(1);
    for n in [2, 3, 8] {
        assert_eq!(run(n).image, one.image, "{n} threads");
    }
}

/// Asserts that the passes `make` builds from a fixture frame's own (and its pixel count)
/// cost less than 0.2 dB against no passes, in both fixtures at 2, 8 and 32 spp.
fn costs_nothing(what: &str, make: impl Fn(Guides, usize) -> Guides) {
    for scene in ["checker_aov", "room"] {
        let (reference, _) = frame(scene, &format!("{scene}_ref.exr"));
        for spp in [2, 8, 32] {
            let (image, guides) = frame(scene, &format!("{scene}_{spp:04}spp.exr"));
            let made = make(guides, image.width * image.height);
            let psnr = |g: &Guides| {
                let out = awam::denoise_guided(&image, g, &Params::DEFAULT).unwrap();
                score(&out.image, Storage::ExrHalf, &reference, Storage::ExrHalf)
                    .unwrap()
                    .psnr
            };
            let change = psnr(&made) - psnr(&Guides::NONE);
            eprintln!("{scene} {spp} spp: {what} {change:+.3} dB against no passes");
            assert!(change > -0.2, "{scene} {spp} spp: {what} {change:+.2} dB");
        }
    }
}

/// Normals alone (no albedo) do not guard texture: they must not cost what the looser
/// colour term would (up to −0.9 dB with it), nor what skipping the guide's detail step
/// would (up to −0.38 dB). Measured: −0.02 to +0.12 dB.
#[test]
fn normals_alone_cost_nothing() {
    costs_nothing("normals alone", |guides, _| Guides {
        albedo: None,
        normal: guides.normal,
        motion: None,
    });
}

/// An albedo that carries nothing (one value everywhere, as a broken pass or a renderer
/// that writes a placeholder would give) must cost nothing against no passes: the looser
/// colour term needs albedo edges to guard (before the loosening was gated by the
/// albedo's spread, up to −1.9 dB), and the guide's detail step still runs. Measured:
/// −0.02 to +0.12 dB, the same as normals alone (a constant plane adds no distance).
#[test]
fn a_constant_albedo_costs_nothing() {
    costs_nothing("a constant albedo", |guides, n| Guides {
        albedo: Some(vec![vec![0.5; n]; 3]),
        normal: guides.normal,
        motion: None,
    });
}

/// With passes, as without, one bright sample changes nothing outside its neighbourhood:
/// the passes' scales come from a rounded median, which a single sample cannot move. With
/// normals alone (no wide pass, but the guide's detail step) the bound is the one without
/// an albedo.
#[test]
fn one_bright_sample_stays_local_with_passes() {
    for (scene, albedo) in [
        ("checker_aov", true),
        ("room", true),
        ("checker_aov", false),
        ("room", false),
    ] {
        let radius = awam::bench::influence_radius(&Params::DEFAULT, albedo);
        let (image, mut guides) = frame(scene, &format!("{scene}_{:04}spp.exr", 8));
        if !albedo {
            guides.albedo = None;
        }
        let base = awam::denoise_guided(&image, &guides, &Params::DEFAULT).unwrap();
        let (w, h) = (image.width, image.height);
        for (x, y, v) in [(40, 30, 1e6f32), (200, 150, 1e20), (0, 0, 1e3)] {
            let mut bright = image.clone();
            for p in &mut bright.color {
                p[y * w + x] = v;
            }
            let out = awam::denoise_guided(&bright, &guides, &Params::DEFAULT).unwrap();
            for yy in 0..h {
                for xx in 0..w {
                    if xx.abs_diff(x) <= radius && yy.abs_diff(y) <= radius {
                        continue;
                    }
                    let i = yy * w + xx;
                    for c in 0..3 {
                        assert_eq!(
                            out.image.color[c][i].to_bits(),
                            base.image.color[c][i].to_bits(),
                            "{scene}: a sample of {v} at ({x}, {y}) changed ({xx}, {yy})"
                        );
                    }
                }
            }
        }
    }
}

/// The albedo regression extrapolates from the window's mean to the centre's albedo: with
/// the largest samples the format allows, zeros, and an albedo of hard 0/1 texture (and a
/// NaN), every output stays finite and non-negative.
#[test]
fn the_regression_stays_finite_on_extreme_samples() {
    let (w, h) = (40, 32);
    let mut rng = Rng(11);
    let albedo: Vec<f32> = (0..w * h)
        .map(|i| {
            if ((i % w) / 2 + (i / w) / 2) % 2 == 0 {
                1.0
            } else {
                0.0
            }
        })
        .collect();
    let mut albedo = vec![albedo; 3];
    albedo[1][5] = f32::NAN;
    let color: Vec<Vec<f32>> = (0..3)
        .map(|c| {
            (0..w * h)
                .map(|i| match (i + c) % 7 {
                    0 => f32::MAX,
                    1 => 0.0,
                    _ => rng.unit() as f32 * albedo[c][i].max(0.0) * 1e30,
                })
                .collect()
        })
        .collect();
    let image = Image::new(w, h, color, None, Transfer::Linear).unwrap();
    let guides = Guides {
        albedo: Some(albedo),
        normal: None,
        motion: None,
    };
    let out = awam::denoise_guided(&image, &guides, &Params::DEFAULT).unwrap();
    for p in &out.image.color {
        assert!(p.iter().all(|v| v.is_finite() && *v >= 0.0));
    }
}

/// Frames of one pixel, one row, one column, two rows and other shapes with a side shorter
/// than the wide pass's reach (4.4: its taps lie up to 16 pixels apart, and its rows are
/// taken in tasks a step apart), with an albedo of random texture, so that the wide pass
/// runs on all but the single pixel, and normals with a zero, an infinite and a NaN
/// component: every output is finite and the same for every thread count.
#[test]
fn guided_frames_of_every_small_shape_stay_finite_and_deterministic() {
    let mut rng = Rng(23);
    let pools: Vec<rayon::ThreadPool> = [1, 2, 3]
        .map(|n| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .unwrap()
        })
        .into();
    for (w, h) in [
        (1, 1),
        (1, 40),
        (40, 1),
        (2, 33),
        (17, 2),
        (70, 5),
        (33, 17),
    ] {
        let n = w * h;
        let mut plane =
            |scale: f64| -> Vec<f32> { (0..n).map(|_| (scale * rng.unit()) as f32).collect() };
        let color = vec![plane(2.0), plane(1.0), plane(0.5)];
        let albedo = vec![plane(1.0), plane(1.0), plane(1.0)];
        let mut normal = vec![plane(2.0), plane(2.0), plane(2.0)];
        normal.iter_mut().flatten().for_each(|v| *v -= 1.0);
        normal[0][0] = 0.0;
        normal[1][n / 2] = f32::INFINITY;
        normal[2][n - 1] = f32::NAN;
        let image = Image::new(w, h, color, None, Transfer::Linear).unwrap();
        let guides = Guides {
            albedo: Some(albedo),
            normal: Some(normal),
            motion: None,
        };
        let outs: Vec<Image> = pools
            .iter()
            .map(|p| {
                p.install(|| awam::denoise_guided(&image, &guides, &Params::DEFAULT))
                    .unwrap()
                    .image
            })
            .collect();
        for p in &outs[0].color {
            assert!(p.iter().all(|v| v.is_finite()), "{w}x{h}");
        }
        for (k, o) in outs.iter().enumerate().skip(1) {
            assert_eq!(o, &outs[0], "{w}x{h}, pool {k}");
        }
    }
}
