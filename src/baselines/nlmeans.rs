//! Non-local means (Buades et al.), after OpenCV's `fastNlMeansDenoisingColored` with
//! `templateWindowSize` = patch and `searchWindowSize` = search: each pixel becomes the
//! weighted mean of the pixels in its search window, with weight
//! `exp(−d² / h²)`, where d² is the squared difference of the two patches averaged over the
//! patch's pixels and the colour channels; weights below 0.001 are dropped, borders are
//! mirrored. Unlike OpenCV, which converts to CIELAB and filters L with h and a, b with
//! hColor, this works on the colour channels jointly with one h; the tuned best results are
//! comparable, the h values are not interchangeable.

use super::{deinterleave, padded, reflect101};
use rayon::prelude::*;

/// OpenCV's weight threshold: smaller weights count as 0.
const WEIGHT_THRESHOLD: f64 = 0.001;

/// Filters all colour planes jointly. `patch` and `search` are odd window sides.
pub fn nlmeans(
    planes: &[Vec<f32>],
    width: usize,
    height: usize,
    h: f64,
    patch: usize,
    search: usize,
) -> Vec<Vec<f32>> {
    let (pr, sr) = (patch / 2, search / 2);
    let pad = pr + sr;
    let pw = width + 2 * pad;
    let padded_planes: Vec<Vec<f32>> = planes
        .iter()
        .map(|p| padded(p, width, height, pad, reflect101))
        .collect();
    let nc = planes.len();
    let norm = 1.0 / ((patch * patch * nc) as f64 * h * h);
    let cols = width + 2 * pr;
    let mut rows: Vec<Vec<f32>> = vec![Vec::new(); height];
    rows.par_iter_mut().enumerate().for_each(|(y, row)| {
        let mut col = vec![0f64; cols];
        let mut acc = vec![0f64; width * nc];
        let mut wsum = vec![0f64; width];
        for dy in -(sr as isize)..=sr as isize {
            for dx in -(sr as isize)..=sr as isize {
                // column sums of squared differences over the patch's rows
                for (cx, c) in col.iter_mut().enumerate() {
                    let mut s = 0f64;
                    for py in 0..patch {
                        let a = (y + sr + py) * pw + cx + sr;
                        let b = (a as isize + dy * pw as isize + dx) as usize;
                        for p in &padded_planes {
                            let d = f64::from(p[a] - p[b]);
                            s += d * d;
                        }
                    }
                    *c = s;
                }
                let mut window: f64 = col[..patch].iter().sum();
                for x in 0..width {
                    if x > 0 {
                        window += col[x + patch - 1] - col[x - 1];
                    }
                    // identical patches weigh 1, even when norm is ∞ (tiny h)
                    let d = window.max(0.0);
                    let w = if d == 0.0 { 1.0 } else { (-d * norm).exp() };
                    if w < WEIGHT_THRESHOLD {
                        continue;
                    }
                    let j =
                        (((y + pad) as isize + dy) as usize * pw + x + pad).wrapping_add_signed(dx);
                    wsum[x] += w;
                    for (c, p) in padded_planes.iter().enumerate() {
                        acc[x * nc + c] += w * f64::from(p[j]);
                    }
                }
            }
        }
        *row = (0..width * nc)
            .map(|i| (acc[i] / wsum[i / nc]) as f32)
            .collect();
    });
    deinterleave(&rows, width, nc)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Slow twin: explicit patches with mirrored indices.
    fn reference(
        planes: &[Vec<f32>],
        w: usize,
        h: usize,
        hh: f64,
        patch: usize,
        search: usize,
    ) -> Vec<Vec<f32>> {
        let (pr, sr) = ((patch / 2) as isize, (search / 2) as isize);
        let at =
            |p: &Vec<f32>, x: isize, y: isize| p[reflect101(y, h) * w + reflect101(x, w)] as f64;
        let mut out = vec![vec![0.0; w * h]; planes.len()];
        for y in 0..h as isize {
            for x in 0..w as isize {
                let (mut num, mut den) = (vec![0.0; planes.len()], 0.0);
                for dy in -sr..=sr {
                    for dx in -sr..=sr {
                        let mut d2 = 0.0;
                        for py in -pr..=pr {
                            for px in -pr..=pr {
                                for p in planes {
                                    let d = at(p, x + px, y + py) - at(p, x + dx + px, y + dy + py);
                                    d2 += d * d;
                                }
                            }
                        }
                        d2 /= (patch * patch * planes.len()) as f64;
                        let wt = (-d2 / (hh * hh)).exp();
                        if wt < WEIGHT_THRESHOLD {
                            continue;
                        }
                        den += wt;
                        for (n, p) in num.iter_mut().zip(planes) {
                            *n += wt * at(p, x + dx, y + dy);
                        }
                    }
                }
                for c in 0..planes.len() {
                    out[c][(y * w as isize + x) as usize] = (num[c] / den) as f32;
                }
            }
        }
        out
    }

    #[test]
    fn matches_the_slow_twin() {
        let (w, h) = (11, 8);
        let planes: Vec<Vec<f32>> = (0..3)
            .map(|c| {
                (0..w * h)
                    .map(|i| ((i * 71 + c * 29) % 180) as f32)
                    .collect()
            })
            .collect();
        for (hh, patch, search) in [(20.0, 3, 5), (45.0, 5, 7), (10.0, 3, 9)] {
            let got = nlmeans(&planes, w, h, hh, patch, search);
            let want = reference(&planes, w, h, hh, patch, search);
            for (g, r) in got.iter().flatten().zip(want.iter().flatten()) {
                assert!((g - r).abs() < 1e-3, "h{hh} p{patch} s{search}: {g} vs {r}");
            }
        }
    }
}
