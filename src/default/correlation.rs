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
/// fully: the box-filtered fixtures give up to 1.21, Mitsuba's default Gaussian pixel
/// filter from 1.3.
const BLOB_START: f32 = 1.2;
/// See [`BLOB_START`].
const BLOB_FULL: f32 = 1.3;

/// The noise energy is multiplied by `1 + GAIN_SLOPE · (correlation − GAIN_START)`, at
/// most [`GAIN_MAX`], for the noise that a wide pixel filter correlates and the stride-one
/// differences underrate. The three were chosen on Gaussian-filter re-renders of the
/// cornell and glossy scenes at 2–32 spp (`fixtures/render.py --rfilter gaussian`; cornell
/// at 4 and 16 spp is shipped as `fixtures/cornell_gaussian`), where with the blob test
/// they turn a 1–4 dB loss to the tuned baselines into a small gain in every cell.
const GAIN_START: f32 = 1.2;
/// See [`GAIN_START`].
const GAIN_SLOPE: f32 = 10.0;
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

/// How much the noise is correlated between neighbouring pixels: over a grid of every
/// fourth pixel, the smallest directional second-difference energy at a stride of two
/// pixels against the same at a stride of one, as the ratio of their sums over the half of
/// the samples with the lowest total (the flattest, where noise rather than texture makes
/// the differences; a selection symmetric in the two, so white noise stays near 1); at
/// least 1. The box-filtered fixtures give 1.0–1.21 (texture raises it a little);
/// Mitsuba's default Gaussian pixel filter, which spreads each sample over about 3×3 pixels
/// and damps the stride-one differences, 1.3–1.55.
pub(crate) fn noise_correlation(z: &[Vec<f32>], width: usize, height: usize) -> f32 {
    const STEP: usize = 4;
    if width < 5 || height < 5 {
        return 1.0;
    }
    let energy = |x: usize, y: usize, s: usize| -> f32 {
        let mut best = f32::INFINITY;
        for (dy, dx) in [(0isize, 1isize), (1, 0), (1, 1), (1, -1)] {
            let (dy, dx) = (dy * s as isize, dx * s as isize);
            let (xa, ya) = ((x as isize - dx) as usize, (y as isize - dy) as usize);
            let (xb, yb) = ((x as isize + dx) as usize, (y as isize + dy) as usize);
            let mut e = 0f32;
            for p in z {
                let d = p[y * width + x] - 0.5 * (p[ya * width + xa] + p[yb * width + xb]);
                e += d * d;
            }
            best = best.min(e);
        }
        best
    };
    let rows: Vec<usize> = (2..height - 2).step_by(STEP).collect();
    let mut pairs: Vec<(f32, f32)> = rows
        .par_iter()
        .flat_map_iter(|&y| {
            (2..width - 2)
                .step_by(STEP)
                .map(move |x| (energy(x, y, 1), energy(x, y, 2)))
        })
        .collect();
    let keep = (pairs.len() / 2).max(1);
    pairs.select_nth_unstable_by(keep - 1, |a, b| (a.0 + a.1).total_cmp(&(b.0 + b.1)));
    let (one, two) = pairs[..keep].iter().fold((0f64, 0f64), |(a, b), p| {
        (a + f64::from(p.0), b + f64::from(p.1))
    });
    if one.is_nan() || one <= 0.0 {
        return 1.0;
    }
    // Rounded to a step of 1/128, so that a few changed samples change nothing unless the
    // ratio lies very near a rounding boundary. A changed sample touches the energies of at
    // most a few grid points (and moves the flattest half's edge by as many): measured on
    // the fixtures (about 50,000 pixels), one bright sample of any magnitude moved the
    // unrounded ratio by 0 in every trial, five of them by up to 3.6e-3 (an effect that
    // shrinks with the frame's area). The step is a compromise: the blob test and the noise
    // gain are steep in the ratio (1/64 costs cornell_gaussian 16 spp PNG 0.28 dB).
    let ratio = ((two / one) as f32).clamp(1.0, 4.0);
    (ratio * CORRELATION_STEPS).round() / CORRELATION_STEPS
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
        assert!(rw < 1.2, "white noise: {rw}");
        assert!(rb > BLOB_FULL, "filtered noise: {rb}");
        assert_eq!(noise_correlation(&white, 4, 4), 1.0);
    }
}
