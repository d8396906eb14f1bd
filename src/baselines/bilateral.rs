//! Bilateral filter as OpenCV's `bilateralFilter(src, d, σ_colour, σ_space)`: a disc of
//! radius `d/2` (or `round(1.5 σ_space)` when d ≤ 0), spatial weight `exp(−r²/2σ_s²)`,
//! colour weight `exp(−Δ²/2σ_c²)` with Δ the sum of the absolute channel differences
//! (L1 over the colour channels, as OpenCV does for 3-channel images), borders mirrored.

use super::{deinterleave, padded, reflect101};
use rayon::prelude::*;

/// The radius of the disc: `diameter / 2`, or `round(1.5 σ_space)` when the diameter is 0
/// or negative; at least 1.
pub fn radius(diameter: i32, sigma_space: f64) -> usize {
    if diameter <= 0 {
        (sigma_space * 1.5).round() as usize
    } else {
        (diameter / 2) as usize
    }
    .max(1)
}

/// Filters all colour planes jointly.
pub fn bilateral(
    planes: &[Vec<f32>],
    width: usize,
    height: usize,
    diameter: i32,
    sigma_color: f64,
    sigma_space: f64,
) -> Vec<Vec<f32>> {
    let radius = radius(diameter, sigma_space) as isize;
    let offsets: Vec<(isize, isize, f64)> = (-radius..=radius)
        .flat_map(|dy| (-radius..=radius).map(move |dx| (dy, dx)))
        .filter(|&(dy, dx)| ((dy * dy + dx * dx) as f64).sqrt() <= radius as f64)
        .map(|(dy, dx)| {
            let r2 = (dy * dy + dx * dx) as f64;
            // the centre's log weight is 0 even when 2σ² underflows to 0 (0/0 would be NaN)
            let ls = if r2 == 0.0 {
                0.0
            } else {
                -r2 / (2.0 * sigma_space * sigma_space)
            };
            (dy, dx, ls)
        })
        .collect();
    let pad = radius as usize;
    let padded_planes: Vec<Vec<f32>> = planes
        .iter()
        .map(|p| padded(p, width, height, pad, reflect101))
        .collect();
    let pw = width + 2 * pad;
    let gc = -0.5 / (sigma_color * sigma_color);
    let nc = planes.len();
    let mut rows: Vec<Vec<f32>> = vec![Vec::new(); height];
    rows.par_iter_mut().enumerate().for_each(|(y, row)| {
        row.resize(width * nc, 0.0);
        let mut acc = vec![0f64; nc];
        for x in 0..width {
            let ci = (y + pad) * pw + x + pad;
            acc.iter_mut().for_each(|a| *a = 0.0);
            let mut wsum = 0.0;
            for &(dy, dx, ls) in &offsets {
                let j = (ci as isize + dy * pw as isize + dx) as usize;
                let diff: f64 = padded_planes
                    .iter()
                    .map(|p| f64::from((p[j] - p[ci]).abs()))
                    .sum();
                // an equal colour costs nothing, even when gc is −∞ (tiny σ_colour)
                let lc = if diff == 0.0 { 0.0 } else { gc * diff * diff };
                let w = (ls + lc).exp();
                wsum += w;
                for (a, p) in acc.iter_mut().zip(&padded_planes) {
                    *a += w * f64::from(p[j]);
                }
            }
            for c in 0..nc {
                row[x * nc + c] = (acc[c] / wsum) as f32;
            }
        }
    });
    deinterleave(&rows, width, nc)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Slow twin: the formula with explicit mirrored indices.
    fn reference(
        planes: &[Vec<f32>],
        w: usize,
        h: usize,
        d: i32,
        sc: f64,
        ss: f64,
    ) -> Vec<Vec<f32>> {
        let r = (d / 2) as isize;
        let mut out = vec![vec![0.0; w * h]; planes.len()];
        for y in 0..h {
            for x in 0..w {
                let (mut num, mut den) = (vec![0.0; planes.len()], 0.0);
                for dy in -r..=r {
                    for dx in -r..=r {
                        if ((dy * dy + dx * dx) as f64).sqrt() > r as f64 {
                            continue;
                        }
                        let yy = reflect101(y as isize + dy, h);
                        let xx = reflect101(x as isize + dx, w);
                        let diff: f64 = planes
                            .iter()
                            .map(|p| (p[yy * w + xx] - p[y * w + x]).abs() as f64)
                            .sum();
                        let wt = (-((dy * dy + dx * dx) as f64) / (2.0 * ss * ss)).exp()
                            * (-diff * diff / (2.0 * sc * sc)).exp();
                        den += wt;
                        for (n, p) in num.iter_mut().zip(planes) {
                            *n += wt * p[yy * w + xx] as f64;
                        }
                    }
                }
                for c in 0..planes.len() {
                    out[c][y * w + x] = (num[c] / den) as f32;
                }
            }
        }
        out
    }

    #[test]
    fn matches_the_slow_twin() {
        let (w, h) = (12, 9);
        let planes: Vec<Vec<f32>> = (0..3)
            .map(|c| {
                (0..w * h)
                    .map(|i| ((i * 53 + c * 17) % 200) as f32)
                    .collect()
            })
            .collect();
        for (d, sc, ss) in [(5, 30.0, 2.0), (9, 80.0, 4.0), (3, 10.0, 1.0)] {
            let got = bilateral(&planes, w, h, d, sc, ss);
            let want = reference(&planes, w, h, d, sc, ss);
            for (g, r) in got.iter().flatten().zip(want.iter().flatten()) {
                assert!((g - r).abs() < 1e-3, "d{d}: {g} vs {r}");
            }
        }
    }

    #[test]
    fn keeps_a_strong_edge() {
        let (w, h) = (8, 4);
        let p: Vec<f32> = (0..w * h)
            .map(|i| if i % w < 4 { 10.0 } else { 200.0 })
            .collect();
        let out = bilateral(std::slice::from_ref(&p), w, h, 5, 20.0, 3.0);
        for (a, b) in out[0].iter().zip(&p) {
            assert!((a - b).abs() < 0.5, "{a} vs {b}");
        }
    }
}
