//! The albedo the regression reads its fit at (docs/algorithm.md 4.3): the frame's albedo
//! (held to [0, 1]) filtered by non-local means. One pixel's albedo comes from the same
//! few samples as its colour; where a pixel straddles a texel edge, sees through glass or
//! mirrors something, those samples hit surfaces of different reflectance, and its albedo
//! is noisy. Reading the fit at that albedo would copy its noise into the output. Patches
//! of 3×3 compared over a 5×5 search window average pixels whose surroundings look alike
//! (along an edge, over a texel), which keeps the texture and takes out most of that
//! noise.

use super::features::unit_albedo;
use super::pass::{albedo_band_on, exp_neg};
use super::planes::{edge_replicated, for_each_band};
use crate::cpu::Isa;

/// Search radius: a 5×5 window. A 7×7 one scored within 0.03 dB of it in every fixture
/// cell (at a strength of 0.35 instead of 0.4), at twice the cost; 11×11 was worse.
pub(crate) const SEARCH: usize = 2;
/// Patch radius: 3×3 patches (a pixel alone, or 5×5 patches, were worse).
pub(crate) const PATCH: usize = 1;
/// How far outside the image the filter reads.
const PAD: usize = SEARCH + PATCH;
/// Output rows one task filters: each of its rows of patch distances serves three output
/// rows.
const BAND: usize = 16;

/// The albedo planes (unpadded, `width × height`), held to [0, 1] as the passes read them,
/// filtered by non-local means with strength `h`, times `scale`: each pixel the mean of its
/// 5×5 window, weighted by exp(−D / h), D the mean over the 3×3 patch of the L1 distance
/// (over the planes) between the neighbour's patch and the centre's; outside the image the
/// edge repeats.
pub(crate) fn nl_means(
    albedo: &[Vec<f32>],
    width: usize,
    height: usize,
    h: f32,
    scale: f32,
) -> Vec<Vec<f32>> {
    nl_means_on(Isa::detect(), albedo, width, height, h, scale)
}

/// [`nl_means`] with its row loop built for `isa`.
pub(crate) fn nl_means_on(
    isa: Isa,
    albedo: &[Vec<f32>],
    width: usize,
    height: usize,
    h: f32,
    scale: f32,
) -> Vec<Vec<f32>> {
    let nc = albedo.len();
    let mut out = vec![vec![0f32; width * height]; nc];
    if nc == 0 || width == 0 || height == 0 {
        return out;
    }
    let padded = Replicated::new(albedo, width, height);
    // every weight's exponent is the patch's summed distance times this
    let factors = Factors {
        distance: 1.0 / (9.0 * h),
        out: scale,
    };
    for_each_band(
        &mut out,
        width,
        BAND,
        || Scratch::new(nc),
        |scratch, y0, n, rows| albedo_band_on(isa, &padded, factors, y0, n, scratch, rows),
    );
    out
}

/// What a band multiplies by: every patch distance, and every result.
#[derive(Clone, Copy)]
pub(crate) struct Factors {
    distance: f32,
    out: f32,
}

/// The albedo planes, held to [0, 1], with [`PAD`] samples on every side repeating the
/// edge.
pub(crate) struct Replicated {
    data: Vec<Vec<f32>>,
    stride: usize,
    width: usize,
}

impl Replicated {
    fn new(planes: &[Vec<f32>], width: usize, height: usize) -> Replicated {
        let stride = width + 2 * PAD;
        let data = planes
            .iter()
            .map(|p| edge_replicated(p, width, height, PAD, unit_albedo))
            .collect();
        Replicated {
            data,
            stride,
            width,
        }
    }

    /// Row `y` (from −PAD) of plane `c`, from column −PAD.
    #[inline(always)]
    fn row(&self, c: usize, y: isize) -> &[f32] {
        let start = (y + PAD as isize) as usize * self.stride;
        &self.data[c][start..start + self.stride]
    }
}

/// Columns of a band taken at once, so that a tile's running sums stay in the nearest
/// caches while the 25 offsets are walked.
const TILE: usize = 256;

/// One task's buffers, for one tile of a band: the patch distances' row sums for the
/// band's rows and the rows around them, one row of distances, the weights of one row
/// and the running sums.
pub(crate) struct Scratch {
    sums: Vec<[f32; TILE]>,
    distance: Vec<f32>,
    weights: [f32; TILE],
    acc: Vec<Vec<f32>>,
    den: Vec<f32>,
}

impl Scratch {
    fn new(nc: usize) -> Scratch {
        Scratch {
            sums: vec![[0f32; TILE]; BAND + 2],
            distance: vec![0f32; TILE + 2],
            weights: [0f32; TILE],
            acc: vec![vec![0f32; BAND * TILE]; nc],
            den: vec![0f32; BAND * TILE],
        }
    }
}

/// The `n` output rows from `y0` into `rows` (per plane, those rows one after the other),
/// a tile of columns at a time. Every pixel's sums run over the offsets in one fixed
/// order, and each of its terms is computed the same way whatever the band, the tile or
/// the instruction set the loops are vectorised for: the same bits on each.
#[inline(always)]
pub(crate) fn filter_band(
    a: &Replicated,
    factors: Factors,
    y0: usize,
    n: usize,
    scratch: &mut Scratch,
    rows: &mut [&mut [f32]],
) {
    let width = a.width;
    for x0 in (0..width).step_by(TILE) {
        let tw = TILE.min(width - x0);
        filter_tile(a, factors.distance, (y0, n), (x0, tw), scratch);
        let Scratch { acc, den, .. } = &*scratch;
        for (c, out) in rows.iter_mut().enumerate() {
            for r in 0..n {
                let o = &mut out[r * width + x0..][..tw];
                let (s, d) = (&acc[c][r * TILE..][..tw], &den[r * TILE..][..tw]);
                for ((o, &s), &d) in o.iter_mut().zip(s).zip(d) {
                    *o = s / d * factors.out;
                }
            }
        }
    }
}

/// The sums of the tile of `tw` columns from `x0` and `n` rows from `y0`, into `scratch`.
#[inline(always)]
fn filter_tile(
    a: &Replicated,
    scale: f32,
    (y0, n): (usize, usize),
    (x0, tw): (usize, usize),
    scratch: &mut Scratch,
) {
    let nc = a.data.len();
    let Scratch {
        sums,
        distance,
        weights,
        acc,
        den,
    } = scratch;
    let (distance, weights) = (&mut distance[..tw + 2], &mut weights[..tw]);
    acc.iter_mut().for_each(|p| p[..n * TILE].fill(0.0));
    den[..n * TILE].fill(0.0);
    let s = SEARCH as isize;
    for dy in -s..=s {
        for dx in -s..=s {
            // the L1 distances of the rows y0 − 1 to y0 + n, summed over three columns
            for (r, sum) in sums[..n + 2].iter_mut().enumerate() {
                let y = y0 as isize + r as isize - 1;
                for c in 0..nc {
                    let centre = &a.row(c, y)[PAD - 1 + x0..][..tw + 2];
                    let at = (PAD as isize - 1 + dx) as usize + x0;
                    let other = &a.row(c, y + dy)[at..][..tw + 2];
                    let pairs = distance.iter_mut().zip(centre).zip(other);
                    if c == 0 {
                        pairs.for_each(|((d, &p), &q)| *d = (q - p).abs());
                    } else {
                        pairs.for_each(|((d, &p), &q)| *d += (q - p).abs());
                    }
                }
                let (left, mid, right) = (&distance[..tw], &distance[1..], &distance[2..]);
                for (((o, &l), &m), &r) in sum.iter_mut().zip(left).zip(mid).zip(right) {
                    *o = (l + m) + r;
                }
            }
            for r in 0..n {
                let (above, here, below) = (&sums[r], &sums[r + 1], &sums[r + 2]);
                let y = (y0 + r) as isize + dy;
                let den = &mut den[r * TILE..][..tw];
                let rows3 = above.iter().zip(here).zip(below);
                for ((w, d), ((&a, &b), &c)) in weights.iter_mut().zip(den.iter_mut()).zip(rows3) {
                    *w = exp_neg(((a + b) + c) * scale);
                    *d += *w;
                }
                for c in 0..nc {
                    let src = &a.row(c, y)[(PAD as isize + dx) as usize + x0..][..tw];
                    let acc = &mut acc[c][r * TILE..][..tw];
                    for ((o, &v), &wt) in acc.iter_mut().zip(src).zip(weights.iter()) {
                        *o += wt * v;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::default::testing::{matches_twin_on_every_isa, planes};

    /// Non-local means in f64 with the standard exp, pixel by pixel, clamping every
    /// coordinate to the image.
    fn slow(a: &[Vec<f32>], w: usize, h: usize, strength: f64) -> Vec<Vec<f64>> {
        let at = |c: usize, y: isize, x: isize| -> f64 {
            let y = y.clamp(0, h as isize - 1) as usize;
            let x = x.clamp(0, w as isize - 1) as usize;
            f64::from(a[c][y * w + x])
        };
        let (s, p) = (SEARCH as isize, PATCH as isize);
        let mut out = vec![vec![0f64; w * h]; a.len()];
        for y in 0..h as isize {
            for x in 0..w as isize {
                let (mut acc, mut den) = (vec![0f64; a.len()], 0f64);
                for dy in -s..=s {
                    for dx in -s..=s {
                        let mut d = 0f64;
                        for py in -p..=p {
                            for px in -p..=p {
                                for c in 0..a.len() {
                                    let q = at(c, y + py + dy, x + px + dx);
                                    d += (q - at(c, y + py, x + px)).abs();
                                }
                            }
                        }
                        let wt = (-(d / 9.0 / strength).min(43.0)).exp();
                        den += wt;
                        for (c, acc) in acc.iter_mut().enumerate() {
                            *acc += wt * at(c, y + dy, x + dx);
                        }
                    }
                }
                for (c, o) in out.iter_mut().enumerate() {
                    o[(y * w as isize + x) as usize] = acc[c] / den;
                }
            }
        }
        out
    }

    #[test]
    fn nl_means_matches_slow_twin_on_every_isa() {
        // frames narrower and shorter than the search window, bands and tiles cut short
        for (w, h) in [(23, 37), (5, 3), (1, 9), (9, 1), (40, 17), (TILE + 45, 4)] {
            let a: Vec<Vec<f32>> = planes(w, h, 3, 11)
                .into_iter()
                .map(|p| p.into_iter().map(|v| (v * 0.8).min(1.0)).collect())
                .collect();
            let want = slow(&a, w, h, 0.05);
            matches_twin_on_every_isa(&want, 1e-2, &format!("{w}×{h}"), |isa| {
                nl_means_on(isa, &a, w, h, 0.05, 1.0)
            });
        }
    }

    #[test]
    fn an_edge_stays_sharp_and_a_flat_albedo_stays_flat() {
        let (w, h) = (30, 20);
        let flat = vec![vec![0.4f32; w * h]; 3];
        // every weight is 1 and the mean of 25 equal values rounds to within an ulp or two
        assert!(nl_means(&flat, w, h, 0.1, 1.0)
            .iter()
            .flatten()
            .all(|&v| (v - 0.4).abs() < 1e-6));
        // a step from 0.2 to 0.8: every pixel's patches on the other side differ by far
        // more than h, so the step keeps its two levels
        let step: Vec<Vec<f32>> = (0..3)
            .map(|_| {
                (0..w * h)
                    .map(|i| if i % w < 15 { 0.2 } else { 0.8 })
                    .collect()
            })
            .collect();
        let out = nl_means(&step, w, h, 0.02, 1.0);
        for (i, &v) in out[0].iter().enumerate() {
            let want = if i % w < 15 { 0.2 } else { 0.8 };
            assert!((v - want).abs() < 1e-3, "pixel {i}: {v}");
        }
    }
}
