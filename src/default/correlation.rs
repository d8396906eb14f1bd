//! How much the renderer's pixel filter correlated the noise (docs/algorithm.md 3.2): one
//! number per image, and the two things it switches on.
//!
//! Most renderers reconstruct a pixel with a filter wider than a pixel (Gaussian,
//! Blackman-Harris), which correlates the noise of neighbours: the stride-one differences
//! that measure the noise level (3.4) then underrate it, and a firefly becomes a blob that
//! its neighbours vouch for (3.3).

use rayon::prelude::*;

/// [`noise_correlation`] is a multiple of 1/this (see the rounding there for why).
const CORRELATION_STEPS: f32 = 128.0;

/// The correlation at which the blob firefly test starts to count, and at which it counts
/// fully: the box-filtered fixtures give up to 1.04, Cycles' Blackman-Harris filter up to
/// 1.12 (1.18 on the textured room at 128 spp), Mitsuba's default Gaussian pixel filter
/// 1.22–1.28 (fully on for all of those).
const BLOB_START: f32 = 1.19;
/// See [`BLOB_START`].
const BLOB_FULL: f32 = 1.215;

/// The noise energy is multiplied by `1 + GAIN_SLOPE · (correlation − GAIN_START)`, at
/// most [`GAIN_MAX`], for the noise that a wide pixel filter correlates and the stride-one
/// differences underrate. The three were chosen on Gaussian-filter re-renders of the
/// cornell and glossy scenes at 2–32 spp (`fixtures/render.py --rfilter gaussian`; cornell
/// at 4 and 16 spp is shipped as `fixtures/cornell_gaussian`), where with the blob test
/// they turn a 1–4 dB loss to the tuned baselines into a gain in every cell. Steep, in the
/// gap between the filters: the Gaussian filter's noise wants the largest gain, and the
/// Blackman-Harris frames, up to 1.18, none.
const GAIN_START: f32 = 1.19;
/// See [`GAIN_START`].
const GAIN_SLOPE: f32 = 100.0;
/// See [`GAIN_START`].
const GAIN_MAX: f32 = 6.0;

/// How much the blob firefly test counts at correlation `rho`: 0 up to [`BLOB_START`],
/// rising linearly to 1 at [`BLOB_FULL`].
pub(crate) fn blob_weight(rho: f32) -> f32 {
    ((rho - BLOB_START) / (BLOB_FULL - BLOB_START)).clamp(0.0, 1.0)
}

/// The factor on the noise energy at correlation `rho` (see [`GAIN_START`]).
pub(crate) fn noise_gain(rho: f32) -> f32 {
    (1.0 + GAIN_SLOPE * (rho - GAIN_START).max(0.0)).min(GAIN_MAX)
}

/// How much the noise is correlated between neighbouring pixels: at every pixel at least
/// two from the border (on a large frame, at every [`sample_step`]-th pixel of every
/// step-th row, at least [`SAMPLES`] of them), the second-difference energies at a stride
/// of one and two pixels along the one direction (of four) where their sum is smallest,
/// and the ratio of the stride-two sum to the stride-one sum over the half of the pixels
/// with the lowest total (the flattest, where noise rather than texture makes the
/// differences); at least 1. Both the direction and the half are chosen by the sum,
/// symmetric in the two energies, so white noise stays near 1. The box-filtered fixtures
/// give 1.0–1.04, Cycles' Blackman-Harris filter 1.03–1.12 (texture raising it with the
/// sample count), Mitsuba's default Gaussian pixel filter, which spreads each sample over
/// about 3×3 pixels and damps the stride-one differences, 1.22–1.28.
pub(crate) fn noise_correlation(z: &[Vec<f32>], width: usize, height: usize) -> f32 {
    correlation_of(&sampled_energies(z, width, height, 0, 0..height))
}

/// Distance of the sampled pixels from every border: their energies reach two pixels out.
const MARGIN: usize = 2;

/// The (E1, E2) pairs of [`noise_correlation`] of a frame `height` rows high whose rows
/// `top..` the planes `z` (`width` wide) hold, at the sampled pixels of its `rows`, in
/// raster order: the whole frame's are those of its bands, one after the other, as long as
/// each band's planes hold the two rows around its own.
pub(crate) fn sampled_energies(
    z: &[Vec<f32>],
    width: usize,
    height: usize,
    top: usize,
    rows: std::ops::Range<usize>,
) -> Vec<(f32, f32)> {
    if width < 2 * MARGIN + 1 || height < 2 * MARGIN + 1 {
        return Vec::new();
    }
    let step = sample_step(width - 2 * MARGIN, height - 2 * MARGIN);
    (MARGIN..height - MARGIN)
        .into_par_iter()
        .step_by(step)
        .filter(|y| rows.contains(y))
        .flat_map_iter(|y| {
            (MARGIN..width - MARGIN)
                .step_by(step)
                .map(move |x| directional_energies(z, width, x, y - top))
        })
        .collect()
}

/// [`noise_correlation`] from the energies of its sampled pixels ([`sampled_energies`]):
/// 1 without any.
pub(crate) fn correlation_of(pairs: &[(f32, f32)]) -> f32 {
    if pairs.is_empty() {
        return 1.0;
    }
    let keep = (pairs.len() / 2).max(1);
    let mut keys: Vec<f32> = pairs.par_iter().map(|p| p.0 + p.1).collect();
    let (_, &mut edge, _) = keys.select_nth_unstable_by(keep - 1, f32::total_cmp);
    // the pixels below the edge, then as many at it as make up the half, in raster order
    let below = pairs
        .iter()
        .filter(|p| (p.0 + p.1).total_cmp(&edge).is_lt());
    let at = pairs
        .iter()
        .filter(|p| (p.0 + p.1).total_cmp(&edge).is_eq());
    let (one, two) = below.chain(at).take(keep).fold((0f64, 0f64), |(a, b), p| {
        (a + f64::from(p.0), b + f64::from(p.1))
    });
    if one.is_nan() || one <= 0.0 {
        return 1.0;
    }
    // Rounded to a step of 1/128, so that a few changed samples change nothing unless the
    // ratio lies very near a rounding boundary: a changed sample touches the energies of
    // the 17 pixels within two of it along the four directions (and moves the flattest
    // half's edge by as many), a small share of a frame's. The step is a compromise: the
    // blob test and the noise gain are steep in the ratio.
    let ratio = ((two / one) as f32).clamp(1.0, 4.0);
    (ratio * CORRELATION_STEPS).round() / CORRELATION_STEPS
}

/// [`noise_correlation`] takes at least this many pixels (all of a smaller frame's).
const SAMPLES: usize = 1 << 16;

/// The step, in rows and columns, of a grid over `width × height` pixels with at least
/// [`SAMPLES`] points (1: every pixel): fewer than 4 · SAMPLES, whatever the frame's size.
fn sample_step(width: usize, height: usize) -> usize {
    let mut step = 1;
    while width.div_ceil(step + 1) * height.div_ceil(step + 1) >= SAMPLES {
        step += 1;
    }
    step
}

/// At pixel (`x`, `y`) of the planes `z` (`width` wide, at least two pixels from every
/// border): the second-difference energies, summed over the planes, at a stride of one and
/// of two pixels, along the direction of (0, 1), (1, 0), (1, 1) and (1, −1) where their
/// sum is smallest (the first such, in that order).
fn directional_energies(z: &[Vec<f32>], width: usize, x: usize, y: usize) -> (f32, f32) {
    let energy = |dy: isize, dx: isize, s: isize| -> f32 {
        let (dy, dx) = (dy * s, dx * s);
        let a = ((y as isize - dy) as usize) * width + (x as isize - dx) as usize;
        let b = ((y as isize + dy) as usize) * width + (x as isize + dx) as usize;
        let c = y * width + x;
        let mut e = 0f32;
        for p in z {
            let d = p[c] - 0.5 * (p[a] + p[b]);
            e += d * d;
        }
        e
    };
    let dirs = [(0isize, 1isize), (1, 0), (1, 1), (1, -1)];
    let pair = |(dy, dx): (isize, isize)| (energy(dy, dx, 1), energy(dy, dx, 2));
    let mut best = pair(dirs[0]);
    for &d in &dirs[1..] {
        let p = pair(d);
        if p.0 + p.1 < best.0 + best.1 {
            best = p;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::default::testing::planes;

    #[test]
    fn noise_correlation_tells_white_from_filtered_noise() {
        let (width, height) = (96, 80);
        let white = planes(width, height, 3, 21);
        // the same noise through a 3x3 binomial filter, as a wide pixel filter would
        let blurred: Vec<Vec<f32>> = white
            .iter()
            .map(|p| {
                let at = |x: isize, y: isize| {
                    p[y.clamp(0, height as isize - 1) as usize * width
                        + x.clamp(0, width as isize - 1) as usize]
                };
                (0..width * height)
                    .map(|i| {
                        let (x, y) = ((i % width) as isize, (i / width) as isize);
                        let mut s = 0.0;
                        for dy in -1..=1isize {
                            for dx in -1..=1isize {
                                let w = [1.0, 2.0, 1.0][(dx + 1) as usize]
                                    * [1.0, 2.0, 1.0][(dy + 1) as usize];
                                s += w * at(x + dx, y + dy);
                            }
                        }
                        s / 16.0
                    })
                    .collect()
            })
            .collect();
        let (rw, rb) = (
            noise_correlation(&white, width, height),
            noise_correlation(&blurred, width, height),
        );
        assert!(rw < 1.05, "white noise: {rw}");
        assert!(rb > BLOB_FULL, "filtered noise: {rb}");
        assert_eq!(noise_correlation(&white, 4, 4), 1.0);
    }

    /// Texture is not taken for correlated noise: white noise over a texture whose period
    /// (8 by 6 pixels) makes the stride-two differences larger than the stride-one ones
    /// stays below the blob test and the gain (it reads 1.11). The earlier measure, with the
    /// energies taken in separate directions at each stride on a grid of every fourth
    /// pixel, read 1.34 here (1.26 at two thirds of the texture's amplitude).
    #[test]
    fn texture_under_white_noise_reads_as_white_noise() {
        let (width, height) = (96, 80);
        let noise = planes(width, height, 3, 5);
        let tau = std::f32::consts::TAU;
        let z: Vec<Vec<f32>> = noise
            .iter()
            .map(|p| {
                p.iter()
                    .enumerate()
                    .map(|(i, &n)| {
                        let (x, y) = ((i % width) as f32, (i / width) as f32);
                        // planes' noise is uniform on [0.5, 1.5) × a gradient, with rare
                        // outliers: centred and held to a small amplitude
                        let n = (n.min(2.0) - 0.5).clamp(-1.0, 1.0) * 0.1;
                        1.0 + 0.03 * (tau * x / 8.0).sin() * (tau * y / 6.0).sin() + n
                    })
                    .collect()
            })
            .collect();
        let rho = noise_correlation(&z, width, height);
        assert!(rho < BLOB_START, "textured white noise: {rho}");
        assert_eq!(noise_gain(rho), 1.0);
        assert_eq!(blob_weight(rho), 0.0);
    }

    #[test]
    fn large_frames_are_sampled_on_a_grid_of_at_least_the_minimum_count() {
        assert_eq!(sample_step(252, 188), 1);
        assert_eq!(sample_step(956, 536), 2);
        assert_eq!(sample_step(1916, 1076), 5);
        assert_eq!(sample_step(3836, 2156), 11);
        for (w, h) in [
            (1, 1),
            (700, 300),
            (1916, 1076),
            (7676, 4316),
            (16380, 16380),
            (50_000, 3),
        ] {
            let s = sample_step(w, h);
            let points = w.div_ceil(s) * h.div_ceil(s);
            assert!(
                points >= SAMPLES.min(w * h),
                "{w}×{h}: step {s}, {points} points"
            );
            let coarser = w.div_ceil(s + 1) * h.div_ceil(s + 1);
            assert!(coarser < SAMPLES, "{w}×{h}: step {s} could be {}", s + 1);
        }
    }
}
