//! The default preset's promises (issue 4), on the real fixtures and on synthetic images:
//! fireflies removed, no halos, flat stays flat, no colour shift, exposure invariance, and
//! the quality target against every tuned baseline.

mod common;
use awam::eval::{all_methods, compare};
use awam::{io, Image, Params, Transfer};
use common::{fixture, Rng};

fn noisy_fixtures(ext: &str) -> Vec<(String, String)> {
    let mut v = Vec::new();
    for scene in ["cornell", "checker"] {
        for spp in [2, 4, 8, 16, 32] {
            v.push((scene.to_string(), format!("{scene}_{spp:04}spp.{ext}")));
        }
    }
    v
}

fn read(scene: &str, name: &str) -> io::Decoded {
    io::read(&fixture(scene, name), u64::MAX).unwrap()
}

/// The mean of the 8 neighbours of (x, y), which must not be on the border.
fn neighbour_mean(plane: &[f32], w: usize, x: usize, y: usize) -> f32 {
    let mut s = 0.0;
    for dy in -1i32..=1 {
        for dx in -1i32..=1 {
            if dx != 0 || dy != 0 {
                s += plane[(y as i32 + dy) as usize * w + (x as i32 + dx) as usize];
            }
        }
    }
    s / 8.0
}

/// Inserts an isolated firefly, 20x the mean of its 8 neighbours in linear light, at each
/// of `spots`, into a linear copy of `img`.
fn with_fireflies(img: &Image, spots: &[(usize, usize)]) -> Image {
    let mut lin = img.to_transfer(Transfer::Linear);
    let w = lin.width;
    for &(x, y) in spots {
        for plane in lin.color.iter_mut() {
            plane[y * w + x] = 20.0 * neighbour_mean(plane, w, x, y).max(0.01);
        }
    }
    lin
}

#[test]
fn inserted_fireflies_are_removed_in_every_fixture() {
    // 40 fireflies per frame, each 20x the mean of its 8 neighbours. "Removed" means that
    // at most a small fraction of the energy they add survives at their pixel (a firefly
    // left alone keeps all of it). Measured at the defaults: mean at most 1.9%, worst 12.8%;
    // with the firefly stage switched off (K = 1000) a frame reaches a 3.7% mean, and the
    // paper preset leaves some fireflies whole (worst 100%).
    let mut rng = Rng(2024);
    for ext in ["exr", "png"] {
        for (scene, name) in noisy_fixtures(ext) {
            let img = read(&scene, &name).image.to_transfer(Transfer::Linear);
            let spots: Vec<(usize, usize)> = (0..40)
                .map(|_| (3 + rng.below(img.width - 6), 3 + rng.below(img.height - 6)))
                .collect();
            let clean = awam::denoise(&img, &Params::DEFAULT).unwrap().image;
            let hit = with_fireflies(&img, &spots);
            let out = awam::denoise(&hit, &Params::DEFAULT).unwrap();
            let (mut worst, mut sum, mut n) = (0f32, 0f32, 0);
            for &(x, y) in &spots {
                let i = y * img.width + x;
                for c in 0..3 {
                    let added = hit.color[c][i] - img.color[c][i];
                    if added <= 0.0 {
                        continue;
                    }
                    let survived = ((out.image.color[c][i] - clean.color[c][i]) / added).max(0.0);
                    worst = worst.max(survived);
                    sum += survived;
                    n += 1;
                }
            }
            let mean = sum / n as f32;
            assert!(
                mean <= 0.025 && worst <= 0.15,
                "{name}: fireflies survived: mean {:.1}%, worst {:.1}%",
                100.0 * mean,
                100.0 * worst
            );
            assert!(
                out.summary.firefly_pixels >= spots.len() * 3 / 4,
                "{name}: only {} fireflies reported",
                out.summary.firefly_pixels
            );
        }
    }
}

#[test]
fn a_lone_firefly_in_a_flat_image_cannot_hide_itself() {
    // The paper's test misses this at m = 3 (docs/algorithm.md section 2); leave-one-out does not.
    for v in [0.01f32, 0.5, 40.0] {
        let mut plane = vec![v; 15 * 15];
        plane[7 * 15 + 7] = 20.0 * v;
        let img = Image::new(
            15,
            15,
            vec![plane.clone(), plane.clone(), plane],
            None,
            Transfer::Linear,
        )
        .unwrap();
        let out = awam::denoise(&img, &Params::DEFAULT).unwrap();
        assert_eq!(out.firefly_mask[7 * 15 + 7], 255);
        for c in 0..3 {
            assert!(
                (out.image.color[c][7 * 15 + 7] - v).abs() <= 1e-4 * v,
                "{v}: {}",
                out.image.color[c][7 * 15 + 7]
            );
        }
    }
}

fn noisy_step(w: usize, h: usize, lo: f32, hi: f32, noise: f32, seed: u64) -> (Image, Vec<f32>) {
    let mut rng = Rng(seed);
    let truth: Vec<f32> = (0..w * h)
        .map(|i| if i % w < w / 2 { lo } else { hi })
        .collect();
    let planes: Vec<Vec<f32>> = (0..3)
        .map(|_| {
            truth
                .iter()
                .map(|&t| (t * (1.0 + noise * (2.0 * rng.unit() as f32 - 1.0))).max(0.0))
                .collect()
        })
        .collect();
    (
        Image::new(w, h, planes, None, Transfer::Linear).unwrap(),
        truth,
    )
}

#[test]
fn flat_regions_get_flatter_and_keep_their_mean() {
    let (img, _) = noisy_step(64, 48, 0.3, 0.3, 0.5, 1);
    let out = awam::denoise(&img, &Params::DEFAULT).unwrap();
    for c in 0..3 {
        let stats = |p: &[f32]| {
            let n = p.len() as f64;
            let m = p.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
            (
                m,
                (p.iter().map(|&v| (f64::from(v) - m).powi(2)).sum::<f64>() / n).sqrt(),
            )
        };
        let (mi, si) = stats(&img.color[c]);
        let (mo, so) = stats(&out.image.color[c]);
        assert!(so < si / 4.0, "channel {c}: std {si} -> {so}");
        assert!(
            (mo - mi).abs() < 0.01 * mi,
            "channel {c}: mean {mi} -> {mo}"
        );
    }
}

#[test]
fn edges_gain_no_halo() {
    // A step from 0.05 to 4.0 (an HDR edge): three pixels away from it, each side keeps
    // its level within its noise; nothing overshoots the input range.
    let (w, h) = (64, 48);
    let (img, _) = noisy_step(w, h, 0.05, 4.0, 0.3, 2);
    let out = awam::denoise(&img, &Params::DEFAULT).unwrap();
    for c in 0..3 {
        let col_mean =
            |p: &[f32], x: usize| (0..h).map(|y| f64::from(p[y * w + x])).sum::<f64>() / h as f64;
        for (x, level) in [(w / 2 - 4, 0.05), (w / 2 + 3, 4.0)] {
            let m = col_mean(&out.image.color[c], x);
            assert!(
                (m - level).abs() < 0.1 * level,
                "channel {c} column {x}: mean {m}, level {level}"
            );
        }
        let max_in = img.color[c].iter().copied().fold(0.0, f32::max);
        assert!(out.image.color[c].iter().all(|&v| v <= max_in * 1.0001));
    }
}

#[test]
fn large_flat_patch_keeps_the_reference_colour() {
    // The back wall of the Cornell box (rows 40-100, columns 100-156): the mean of the
    // output stays within the noise of the reference mean.
    let reference = read("cornell", "cornell_ref.exr").image;
    for spp in [2, 8, 32] {
        let noisy = read("cornell", &format!("cornell_{spp:04}spp.exr")).image;
        let out = awam::denoise(&noisy, &Params::DEFAULT).unwrap().image;
        for c in 0..3 {
            let patch = |p: &[f32]| -> Vec<f64> {
                (40..100)
                    .flat_map(|y| (100..156).map(move |x| (y, x)))
                    .map(|(y, x)| f64::from(p[y * 256 + x]))
                    .collect()
            };
            let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
            let n = patch(&noisy.color[c]);
            let sd =
                (n.iter().map(|v| (v - mean(&n)).powi(2)).sum::<f64>() / n.len() as f64).sqrt();
            let tolerance =
                3.0 * sd / (n.len() as f64).sqrt() + 0.01 * mean(&patch(&reference.color[c]));
            let (mo, mr) = (
                mean(&patch(&out.color[c])),
                mean(&patch(&reference.color[c])),
            );
            assert!(
                (mo - mr).abs() < tolerance,
                "{spp} spp channel {c}: output mean {mo}, reference {mr}, tolerance {tolerance}"
            );
        }
    }
}

#[test]
fn exposure_invariance_on_a_real_frame() {
    let img = read("checker", "checker_0004spp.exr").image;
    let base = awam::denoise(&img, &Params::DEFAULT).unwrap();
    for k in [-8, -3, 5, 8] {
        let s = 2f32.powi(k);
        let scaled = Image {
            color: img
                .color
                .iter()
                .map(|p| p.iter().map(|v| v * s).collect())
                .collect(),
            ..img.clone()
        };
        let out = awam::denoise(&scaled, &Params::DEFAULT).unwrap();
        for (a, b) in base
            .image
            .color
            .iter()
            .flatten()
            .zip(out.image.color.iter().flatten())
        {
            assert!(
                (b - a * s).abs() <= 1e-4 * (a * s).abs(),
                "2^{k}: {b} vs {}",
                a * s
            );
        }
    }
}

/// awam's scores in one row of `compare`, the best baseline PSNR and the lowest baseline MAE.
fn awam_and_best_baseline(cells: &[awam::eval::Cell]) -> (awam::eval::metrics::Scores, f64, f64) {
    let awam = cells.iter().find(|c| c.method == "awam").unwrap().scores;
    let baselines = cells
        .iter()
        .filter(|c| c.method != "awam" && c.method != "noisy");
    let best = baselines
        .clone()
        .map(|c| c.scores.psnr)
        .fold(f64::NEG_INFINITY, f64::max);
    let best_mae = baselines
        .map(|c| c.scores.mae)
        .fold(f64::INFINITY, f64::min);
    (awam, best, best_mae)
}

/// At the default parameters: PSNR above the best of the four baselines, each tuned over its
/// grid (the grids of the README's OpenCV comparison), and a lower MAE, in every (scene, spp) cell, for EXR and
/// PNG input, by at least issue 4's 1.0 dB; prints the whole table
/// (`cargo test --test default_preset -- --nocapture`).
#[test]
fn beats_every_tuned_baseline_in_every_cell() {
    const MARGIN_DB: f64 = 1.0;
    let mut failures = Vec::new();
    for ext in ["exr", "png"] {
        for scene in ["cornell", "checker"] {
            let reference = read(scene, &format!("{scene}_ref.{ext}"));
            for spp in [2, 4, 8, 16, 32] {
                let name = format!("{scene}_{spp:04}spp.{ext}");
                let input = read(scene, &name);
                let cells =
                    compare(&input, &reference, &all_methods(Params::DEFAULT), true).unwrap();
                let (awam, best, best_mae) = awam_and_best_baseline(&cells);
                println!("{name}: awam {:.2} dB / {:.3}, best baseline {best:.2} dB, lowest MAE {best_mae:.3}, margin {:+.2} dB", awam.psnr, awam.mae, awam.psnr - best);
                if awam.psnr < best + MARGIN_DB || awam.mae >= best_mae {
                    failures.push(format!(
                        "{name}: {:.2} dB vs {best:.2} + {MARGIN_DB}, MAE {:.3} vs {best_mae:.3}",
                        awam.psnr, awam.mae
                    ));
                }
            }
        }
    }
    assert!(
        failures.is_empty(),
        "cells missing the target: {failures:#?}"
    );
}

/// A render through a pixel filter wider than a pixel (`fixtures/cornell_gaussian`:
/// Mitsuba's default Gaussian) has correlated noise and fireflies spread into blobs. The
/// default preset must still beat every tuned baseline there (by any margin: issue 4's 1 dB
/// is for the box-filtered fixtures) and have the lowest MAE.
#[test]
fn wide_pixel_filter_render_beats_every_tuned_baseline() {
    let scene = "cornell_gaussian";
    let reference = read(scene, "cornell_gaussian_ref.exr");
    let mut failures = Vec::new();
    for spp in [4, 16] {
        let name = format!("{scene}_{spp:04}spp.exr");
        let input = read(scene, &name);
        let cells = compare(&input, &reference, &all_methods(Params::DEFAULT), true).unwrap();
        let (awam, best, best_mae) = awam_and_best_baseline(&cells);
        println!(
            "{name}: awam {:.2} dB / {:.3}, best baseline {best:.2} dB, lowest MAE {best_mae:.3}, margin {:+.2} dB",
            awam.psnr,
            awam.mae,
            awam.psnr - best
        );
        if awam.psnr <= best || awam.mae >= best_mae {
            failures.push(format!(
                "{name}: {:.2} dB vs {best:.2}, MAE {:.3} vs {best_mae:.3}",
                awam.psnr, awam.mae
            ));
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

/// Fireflies spread by a Gaussian pixel filter (a 20x peak and its 3x3 footprint) into the
/// Gaussian-filtered fixture are removed: on average at most 10% of the inserted energy
/// survives in the footprint.
#[test]
fn blob_fireflies_are_removed_in_the_wide_filter_fixture() {
    let input = read("cornell_gaussian", "cornell_gaussian_0016spp.exr").image;
    let mut rng = Rng(7);
    let (w, h) = (input.width, input.height);
    let spots: Vec<(usize, usize)> = (0..40)
        .map(|_| (3 + rng.below(w - 6), 3 + rng.below(h - 6)))
        .collect();
    // footprint weights of one sample at a pixel centre through exp(-2 d^2)
    let weight = |dx: i32, dy: i32| (-2.0 * (dx * dx + dy * dy) as f32).exp();
    let mut with = input.clone();
    let mut inserted = vec![0f64; spots.len()];
    for (s, &(x, y)) in spots.iter().enumerate() {
        for plane in with.color.iter_mut() {
            let peak = 20.0 * neighbour_mean(plane, w, x, y).max(0.01);
            for dy in -1i32..=1 {
                for dx in -1i32..=1 {
                    let e = peak * weight(dx, dy);
                    plane[(y as i32 + dy) as usize * w + (x as i32 + dx) as usize] += e;
                    inserted[s] += f64::from(e);
                }
            }
        }
    }
    let base = awam::denoise(&input, &Params::DEFAULT).unwrap().image;
    let out = awam::denoise(&with, &Params::DEFAULT).unwrap().image;
    let mut shares = Vec::new();
    for (s, &(x, y)) in spots.iter().enumerate() {
        let mut left = 0f64;
        for (po, pb) in out.color.iter().zip(&base.color) {
            for dy in -1i32..=1 {
                for dx in -1i32..=1 {
                    let i = (y as i32 + dy) as usize * w + (x as i32 + dx) as usize;
                    left += f64::from(po[i] - pb[i]).max(0.0);
                }
            }
        }
        shares.push(left / inserted[s]);
    }
    let mean = shares.iter().sum::<f64>() / shares.len() as f64;
    let worst = shares.iter().cloned().fold(0.0, f64::max);
    println!("blob fireflies: mean surviving share {mean:.3}, worst {worst:.3}");
    assert!(
        mean <= 0.10,
        "mean surviving share {mean:.3} (worst {worst:.3})"
    );
}

/// The default preset's output with every colour sample of each pixel of `spots` set to `v`.
fn denoised_with(img: &Image, spots: &[(usize, usize)], v: f32) -> Image {
    let mut img = img.clone();
    let w = img.width;
    for &(x, y) in spots {
        for plane in img.color.iter_mut() {
            plane[y * w + x] = v;
        }
    }
    awam::denoise(&img, &Params::DEFAULT).unwrap().image
}

/// Issue 9: one bright but finite sample (a caustic path through a small light), or a
/// handful, of any magnitude changes nothing, bit for bit, farther than
/// `influence_radius` (51 at the defaults: the fireflies' light given back where they
/// gather, docs/algorithm.md 3.3; 14 for the filtering alone) from it: the exposure (a
/// median's exponent) and
/// the noise correlation (a ratio rounded to 1/128) are image-wide statistics that such
/// samples do not move. Before: 1e3 at one pixel of cornell 16 spp changed the whole frame.
#[test]
fn a_few_bright_samples_change_nothing_outside_their_neighbourhood() {
    let radius = awam::bench::influence_radius(&Params::DEFAULT, false);
    assert_eq!(radius, 51);
    let mut rng = Rng(99);
    for (scene, name) in [
        ("cornell", "cornell_0016spp.exr"),
        ("cornell", "cornell_0004spp.png"),
        ("checker", "checker_0016spp.exr"),
        ("checker", "checker_0002spp.png"),
        ("cornell_gaussian", "cornell_gaussian_0016spp.exr"),
        ("cornell_gaussian", "cornell_gaussian_0004spp.exr"),
    ] {
        // PNG input is on the 0-255 scale, which holds no bright samples: it goes in as a
        // linear frame
        let img = read(scene, name).image.to_transfer(Transfer::Linear);
        let (w, h) = (img.width, img.height);
        let clean_lin = awam::denoise(&img, &Params::DEFAULT).unwrap().image;
        let mut spot = || (rng.below(w), rng.below(h));
        let mut layouts: Vec<Vec<(usize, usize)>> = vec![
            vec![spot()],
            vec![spot()],
            vec![spot()],
            vec![(0, 0)],
            vec![(w - 1, h / 2)],
        ];
        // Five at once move the wide-filter frames' noise correlation (a ratio rounded to
        // 1/128) by up to 3.6e-3, which can cross a rounding boundary on these small frames
        // (cornell_gaussian 4 spp does): the handful is held on the box-filter scenes.
        if scene != "cornell_gaussian" {
            layouts.push((0..5).map(|_| spot()).collect());
        }
        for spots in &layouts {
            for v in [1e3, 1e6, 1e10, 1e15, 1e20, 1e30, f32::MAX] {
                let got = denoised_with(&img, spots, v);
                let mut changed_outside = 0;
                for (a, b) in got.color.iter().zip(&clean_lin.color) {
                    for (i, (a, b)) in a.iter().zip(b).enumerate() {
                        let (x, y) = (i % w, i / w);
                        let near = spots
                            .iter()
                            .any(|&(sx, sy)| sx.abs_diff(x) <= radius && sy.abs_diff(y) <= radius);
                        if !near && a.to_bits() != b.to_bits() {
                            changed_outside += 1;
                        }
                    }
                }
                assert_eq!(
                    changed_outside, 0,
                    "{name}: {v} at {spots:?} changed {changed_outside} samples farther than {radius}"
                );
                assert!(
                    got.color.iter().flatten().all(|v| v.is_finite()),
                    "{name}: {v}"
                );
            }
        }
    }
}

/// The size of [`small_light`]'s frames.
const LIGHT_W: usize = 96;
const LIGHT_H: usize = 72;

/// A dark noisy frame (each sample the mean of `spp` exponential draws around `bg`, as a
/// path tracer's diffuse pixels are) with a noiseless 2×2 light of level `light` whose top
/// left is `(lx, ly)`.
fn small_light(bg: f32, light: f32, spp: usize, (lx, ly): (usize, usize), seed: u64) -> Image {
    let (w, h) = (LIGHT_W, LIGHT_H);
    let mut rng = Rng(seed);
    let planes = (0..3)
        .map(|_| {
            (0..w * h)
                .map(|i| {
                    let (x, y) = (i % w, i / w);
                    if (lx..lx + 2).contains(&x) && (ly..ly + 2).contains(&y) {
                        light
                    } else {
                        let s: f64 = (0..spp).map(|_| -(1.0 - rng.unit()).ln()).sum();
                        bg * (s / spp as f64) as f32
                    }
                })
                .collect()
        })
        .collect();
    Image::new(w, h, planes, None, Transfer::Linear).unwrap()
}

#[test]
fn a_small_light_keeps_its_energy() {
    // The energy of a 2×2 light above the background, summed over the 10×10 box around it,
    // stays within 10% of the light's true energy, from 20× to 1000× the background at 2–8
    // spp, with and without render passes whose albedo marks the light as black or white
    // or does not mark it.
    // Before the loosening cap (features::LOOSEN_CAP), passes marking it black kept only
    // 66–75% of it at 2 spp. Fainter lights are not asserted: at 6–15× the background the box's
    // residual noise alone moves the sum by up to 25%.
    let normal = Some(vec![
        vec![0.0; LIGHT_W * LIGHT_H],
        vec![0.0; LIGHT_W * LIGHT_H],
        vec![1.0; LIGHT_W * LIGHT_H],
    ]);
    let mut seed = 7;
    for (bg, spp) in [(0.02f32, 2), (0.02, 4), (0.05, 8)] {
        for light in [1.0f32, 5.0, 20.0] {
            for at in [(40, 30), (61, 17)] {
                seed += 1;
                let img = small_light(bg, light, spp, at, seed);
                let albedo = |emitter: f32| {
                    let mut a = vec![0.5f32; LIGHT_W * LIGHT_H];
                    for y in at.1..at.1 + 2 {
                        for x in at.0..at.0 + 2 {
                            a[y * LIGHT_W + x] = emitter;
                        }
                    }
                    Some(vec![a.clone(), a.clone(), a])
                };
                // an albedo that marks nothing around the light but carries texture
                // elsewhere (a stripe of 0.2/0.8 texels at the left edge), so that the
                // wide pass (docs/algorithm.md 4.4) runs and only its colour term guards
                let unmarked = {
                    let a: Vec<f32> = (0..LIGHT_W * LIGHT_H)
                        .map(|i| match (i % LIGHT_W, i / LIGHT_W) {
                            (x, y) if x < 8 => [0.2, 0.8][(x + y) % 2],
                            _ => 0.5,
                        })
                        .collect();
                    Some(vec![a.clone(), a.clone(), a])
                };
                let runs = [
                    ("no passes", awam::Guides::NONE),
                    (
                        "unmarked albedo, textured elsewhere",
                        awam::Guides {
                            albedo: unmarked,
                            normal: normal.clone(),
                            motion: None,
                        },
                    ),
                    (
                        "black emitter albedo",
                        awam::Guides {
                            albedo: albedo(0.0),
                            normal: normal.clone(),
                            motion: None,
                        },
                    ),
                    (
                        "white emitter albedo",
                        awam::Guides {
                            albedo: albedo(1.0),
                            normal: normal.clone(),
                            motion: None,
                        },
                    ),
                ];
                for (label, guides) in runs {
                    let out = awam::denoise_guided(&img, &guides, &Params::DEFAULT).unwrap();
                    for c in 0..3 {
                        let mut energy = 0f64;
                        for y in at.1 - 4..at.1 + 6 {
                            for x in at.0 - 4..at.0 + 6 {
                                energy +=
                                    f64::from(out.image.color[c][y * LIGHT_W + x]) - f64::from(bg);
                            }
                        }
                        let truth = 4.0 * f64::from(light - bg);
                        let ratio = energy / truth;
                        assert!(
                            (0.9..=1.1).contains(&ratio),
                            "light {light} on {bg} at {spp} spp, {at:?}, {label}, channel {c}: \
                             {ratio:.3} of its energy"
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn a_light_at_the_frames_edge_keeps_its_corners_and_lights_nothing_beyond_it() {
    // A noiseless rectangular light one row below the top of the frame, its profile as a
    // Gaussian pixel filter leaves it (from a Mitsuba render): dim corners, outnumbered by
    // dark neighbours, beside brighter pixels of the light. Before, the corners were
    // replaced as fireflies (8.4 became 0.11), and the top row above the light took up to
    // 1.9, 19× its level: the first pass's 3×3 guide, cut to the image, was half light there.
    let (w, h) = (40, 24);
    let mut plane = vec![0.1f32; w * h];
    for (y, (left, inner, right)) in [
        (1, (18.0, 23.5, 18.0)),
        (2, (35.0, 52.3, 36.0)),
        (3, (30.0, 52.3, 29.0)),
        (4, (8.4, 17.5, 9.4)),
    ] {
        plane[y * w + 10] = left;
        plane[y * w + 11..y * w + 23].fill(inner);
        plane[y * w + 23] = right;
    }
    let img = Image::new(w, h, vec![plane.clone(); 3], None, Transfer::Linear).unwrap();
    let out = awam::denoise(&img, &Params::DEFAULT).unwrap().image;
    for c in 0..3 {
        let o = &out.color[c];
        for (x, v) in o[..w].iter().enumerate() {
            assert!(*v < 0.15, "channel {c}: the top row took {v} at x {x}");
        }
        for (x, y) in [(10, 4), (23, 4), (10, 1), (23, 1)] {
            let (got, was) = (o[y * w + x], plane[y * w + x]);
            assert!(
                (got / was - 1.0).abs() < 0.1,
                "channel {c}: the corner at ({x}, {y}) went from {was} to {got}"
            );
        }
    }
}
