//! The local noise level (docs/algorithm.md 3.4), which sets every photometric weight's
//! scale: σ_I is a multiple of it.

use super::planes::{box_columns, box_row, replicated_row, Edges};
use rayon::prelude::*;

/// Floor of the local noise level in z units (z is about 1 at the image's median level),
/// so that a perfectly flat region still has a finite weight scale.
pub(crate) const NOISE_FLOOR: f32 = 1e-4;

/// Radius of the window the noise energy is averaged over: 7×7.
const NOISE_RADIUS: usize = 3;

/// Local noise level in z units: the RMS over a 7×7 window of the smallest of the four
/// directional second differences (horizontal, vertical, both diagonals), borders
/// replicated. An edge or a line leaves at least one direction along it nearly flat, so
/// texture does not pass for noise; Monte Carlo noise raises all four. The energy is
/// multiplied by `gain` (for correlated noise, [`super::correlation::noise_gain`]). Returns
/// `1 / (σ_I · (level + floor))` per pixel.
pub(crate) fn inverse_noise_sigma(
    z: &[Vec<f32>],
    width: usize,
    height: usize,
    sigma_i: f32,
    gain: f32,
) -> Vec<f32> {
    let nc = z.len() as f32;
    // each row's energy is only read by its own row's means along the row: it is made
    // row by row into scratch, and only those means make a plane
    let mut row_means = vec![0f32; width * height];
    row_means.par_chunks_mut(width).enumerate().for_each_init(
        || {
            let rows = vec![0f32; 3 * (width + 2)];
            (vec![0f32; 4 * width], rows, vec![0f32; width])
        },
        |(acc, rows, e2), (y, means)| {
            acc.iter_mut().for_each(|v| *v = 0.0);
            for p in z {
                for (r, out) in rows.chunks_exact_mut(width + 2).enumerate() {
                    replicated_row(p, width, height, y as isize + r as isize - 1, out);
                }
                let (up, rest) = rows.split_at(width + 2);
                let (c, down) = rest.split_at(width + 2);
                let c = &c[1..=width];
                // (a, b): the two ends of each direction, in the order horizontal,
                // vertical, main diagonal, anti-diagonal
                let ends: [(&[f32], &[f32]); 4] = [
                    (&rows[width + 2..], &rows[width + 4..]),
                    (&up[1..], &down[1..]),
                    (up, &down[2..]),
                    (&up[2..], down),
                ];
                for (k, (a, b)) in ends.into_iter().enumerate() {
                    let e = &mut acc[k * width..(k + 1) * width];
                    for (x, e) in e.iter_mut().enumerate() {
                        let d = c[x] - 0.5 * (a[x] + b[x]);
                        *e += d * d;
                    }
                }
            }
            for (x, o) in e2.iter_mut().enumerate() {
                let best = acc[x]
                    .min(acc[width + x])
                    .min(acc[2 * width + x])
                    .min(acc[3 * width + x]);
                *o = gain * best / nc;
            }
            box_row(e2, NOISE_RADIUS, Edges::Cut, means);
        },
    );
    // the 7×7 mean's second half, down the columns
    let mut inv = vec![0f32; width * height];
    box_columns(
        &row_means,
        width,
        height,
        NOISE_RADIUS,
        Edges::Cut,
        inv.chunks_exact_mut(width).collect(),
        |v| (1.0 / (sigma_i * (v.sqrt() + NOISE_FLOOR))).min(f32::MAX),
    );
    inv
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::default::testing::planes;

    #[test]
    fn noise_sigma_matches_slow_twin() {
        let (width, height) = (23, 17);
        let z = planes(width, height, 3, 11);
        let got = inverse_noise_sigma(&z, width, height, 2.0, 1.5);
        let at = |p: &[f32], x: isize, y: isize| {
            p[y.clamp(0, height as isize - 1) as usize * width
                + x.clamp(0, width as isize - 1) as usize]
        };
        let e2 = |x: isize, y: isize| -> f64 {
            let dirs = [(0, 1), (1, 0), (1, 1), (1, -1)];
            dirs.iter()
                .map(|&(dy, dx)| {
                    z.iter()
                        .map(|p| {
                            let d = f64::from(at(p, x, y))
                                - 0.5 * f64::from(at(p, x - dx, y - dy) + at(p, x + dx, y + dy));
                            d * d
                        })
                        .sum::<f64>()
                        / 3.0
                })
                .fold(f64::INFINITY, f64::min)
        };
        for y in 0..height as isize {
            for x in 0..width as isize {
                let (mut sum, mut count) = (0.0, 0.0);
                for yy in (y - 3).max(0)..(y + 4).min(height as isize) {
                    for xx in (x - 3).max(0)..(x + 4).min(width as isize) {
                        sum += e2(xx, yy);
                        count += 1.0;
                    }
                }
                let want = 1.0 / (2.0 * ((1.5 * sum / count).sqrt() + f64::from(NOISE_FLOOR)));
                let g = f64::from(got[y as usize * width + x as usize]);
                assert!(
                    (g - want).abs() <= 1e-5 * want,
                    "({x}, {y}): {g} against {want}"
                );
            }
        }
    }
}
