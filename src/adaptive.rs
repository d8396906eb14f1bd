//! The default mode: AWAM-MC made a Monte Carlo denoiser (ALGORITHM.md section 3).
//!
//! The paper's structure is kept: statistical detection, firefly replacement by a robust
//! local statistic, spatial × photometric weights, window growth, weighted power-mean
//! aggregation. What changes:
//! - **Exposure invariance.** Values are divided by a power of two taken from the image's
//!   mean (exact in floating point), so scaling the input by 2^k gives bit-for-bit the same
//!   work and an output scaled by 2^k. Detection and weights use the range-compressed
//!   `z = √(x/s)`; aggregation is on linear values.
//! - **Fireflies** are judged leave-one-out: the centre against the median and MAD of its
//!   eight neighbours (in z, on luminance), so a firefly cannot inflate its own spread; the
//!   membership is graded and the replacement is the neighbours' per-channel median.
//! - **Fuzzy noise membership.** Every pixel is filtered; the centre takes part in its own
//!   aggregate with the photometric membership of being "clean" (its distance to the guide).
//! - **Robust photometric reference.** Weights compare the neighbours of a pre-filtered
//!   guide (a 3×3 mean, then the first pass's result), not the noisy centre, with σ_I a
//!   multiple of the local noise level.
//! - **Growth by effective count.** The window grows ring by ring while (Σw)²/Σw² is below
//!   `min_clean`, up to `max_window`.
//! - Two passes; colour channels share one set of weights (L1 colour distance).

use crate::denoise::{Denoised, Report};
use crate::error::Result;
use crate::fastmath::exp_neg;
use crate::image::{Image, Transfer};
use crate::params::Params;
use crate::sanitize::{sanitize, Counts};
use rayon::prelude::*;

/// Floor of the local noise level in z units (z is about 1 at the image's mean).
const NOISE_FLOOR: f32 = 1e-4;
/// The firefly test's spread is at least this fraction of the centre's z value.
const FIREFLY_RELATIVE_SPREAD: f32 = 0.15;
/// The first pass uses a fixed window of this side; only the second grows.
const FIRST_PASS_WINDOW: usize = 5;
/// Columns per tile in the filtering passes, so that a tile's rows stay in L1 cache.
const TILE: usize = 256;

/// The power of two nearest below the mean of all samples (1 for a black image).
///
/// The sum is taken in f64 over fixed chunks, then over the chunks in order, so it does not
/// depend on the thread count; scaling every sample by 2^k scales every partial sum
/// exactly.
pub fn exposure_scale(planes: &[Vec<f32>]) -> f32 {
    let n: usize = planes.iter().map(Vec::len).sum();
    let partial: Vec<f64> = planes
        .iter()
        .flat_map(|p| {
            p.par_chunks(4096)
                .map(|c| c.iter().map(|&v| f64::from(v)).sum::<f64>())
                .collect::<Vec<f64>>()
        })
        .collect();
    let sum: f64 = partial.iter().sum();
    let mean = sum / n.max(1) as f64;
    if mean.is_nan() || mean <= 0.0 || !mean.is_finite() {
        return 1.0;
    }
    let e = mean.log2().floor().clamp(-120.0, 120.0) as i32;
    2f32.powi(e)
}

/// A plane with a border of `pad` pixels on every side.
struct Padded {
    data: Vec<f32>,
    stride: usize,
    pad: usize,
}

impl Padded {
    fn new(plane: &[f32], width: usize, height: usize, pad: usize, fill: f32) -> Padded {
        let stride = width + 2 * pad;
        let mut data = vec![fill; stride * (height + 2 * pad)];
        data.par_chunks_mut(stride)
            .enumerate()
            .skip(pad)
            .take(height)
            .for_each(|(y, row)| {
                row[pad..pad + width]
                    .copy_from_slice(&plane[(y - pad) * width..(y - pad + 1) * width]);
            });
        Padded { data, stride, pad }
    }

    /// A padded copy whose border repeats the nearest edge sample.
    fn new_replicated(plane: &[f32], width: usize, height: usize, pad: usize) -> Padded {
        let stride = width + 2 * pad;
        let mut data = Vec::with_capacity(stride * (height + 2 * pad));
        for y in 0..height + 2 * pad {
            let sy = (y as isize - pad as isize).clamp(0, height as isize - 1) as usize;
            for x in 0..stride {
                let sx = (x as isize - pad as isize).clamp(0, width as isize - 1) as usize;
                data.push(plane[sy * width + sx]);
            }
        }
        Padded { data, stride, pad }
    }

    /// The `width` samples of row `y` starting at column `x` (both may be negative, down to −pad).
    #[inline]
    fn row(&self, y: isize, x: isize, width: usize) -> &[f32] {
        let start =
            ((y + self.pad as isize) as usize) * self.stride + (x + self.pad as isize) as usize;
        &self.data[start..start + width]
    }
}

/// `(Σ over the (2r+1)² window cut to the image) / count`, separably.
fn box_mean(plane: &[f32], width: usize, height: usize, r: usize) -> Vec<f32> {
    let mut tmp = vec![0f32; plane.len()];
    tmp.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
        let src = &plane[y * width..(y + 1) * width];
        for (x, o) in row.iter_mut().enumerate() {
            let (a, b) = (x.saturating_sub(r), (x + r + 1).min(width));
            *o = src[a..b].iter().sum::<f32>() / (b - a) as f32;
        }
    });
    let mut out = vec![0f32; plane.len()];
    out.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
        let (a, b) = (y.saturating_sub(r), (y + r + 1).min(height));
        // rows added in order, so each sum is the same as a per-pixel loop over a..b
        row.copy_from_slice(&tmp[a * width..(a + 1) * width]);
        for yy in a + 1..b {
            for (o, t) in row.iter_mut().zip(&tmp[yy * width..(yy + 1) * width]) {
                *o += t;
            }
        }
        let n = (b - a) as f32;
        row.iter_mut().for_each(|o| *o /= n);
    });
    out
}

/// Median of up to 8 values (mean of the middle two for an even count).
fn median_small(v: &mut [f32]) -> f32 {
    v.sort_unstable_by(f32::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Sorts eight values with the 19-exchange optimal network (Knuth, TAOCP 5.3.4), min/max
/// only, so that it vectorises across a row.
#[inline(always)]
fn sort8(p: &mut [f32; 8]) {
    let mut s = |a: usize, b: usize| {
        let (lo, hi) = (p[a].min(p[b]), p[a].max(p[b]));
        p[a] = lo;
        p[b] = hi;
    };
    s(0, 2);
    s(1, 3);
    s(4, 6);
    s(5, 7);
    s(0, 4);
    s(1, 5);
    s(2, 6);
    s(3, 7);
    s(0, 1);
    s(2, 3);
    s(4, 5);
    s(6, 7);
    s(2, 4);
    s(3, 5);
    s(1, 4);
    s(3, 6);
    s(1, 2);
    s(3, 4);
    s(5, 6);
}

/// The membership of each pixel in "firefly", from its luminance `lum` (in z) and its eight
/// neighbours (borders replicated), leave-one-out so that the firefly does not inflate the
/// spread it is judged by: `r = d₂ / max(1.4826 MAD, 0.15 c)`, where d₂ is the distance
/// from the centre c to the second-nearest neighbour value and MAD the neighbours' median
/// absolute deviation, for a centre above the neighbours' median (else 0). The relative
/// floor keeps the edges of very bright objects (lights), where the MAD of a mostly dark
/// neighbourhood is tiny, from counting as fireflies. The membership rises from 0 at
/// r = K to 1 at r = 1.5 K.
pub fn firefly_membership(lum: &[f32], width: usize, height: usize, k: f32) -> Vec<f32> {
    let pad = Padded::new_replicated(lum, width, height, 1);
    let mut member = vec![0f32; lum.len()];
    member
        .par_chunks_mut(width)
        .enumerate()
        .for_each(|(y, row)| {
            let yi = y as isize;
            let r: [&[f32]; 8] = [
                pad.row(yi - 1, -1, width),
                pad.row(yi - 1, 0, width),
                pad.row(yi - 1, 1, width),
                pad.row(yi, -1, width),
                pad.row(yi, 1, width),
                pad.row(yi + 1, -1, width),
                pad.row(yi + 1, 0, width),
                pad.row(yi + 1, 1, width),
            ];
            let centre = pad.row(yi, 0, width);
            for (x, m) in row.iter_mut().enumerate() {
                let mut v = [
                    r[0][x], r[1][x], r[2][x], r[3][x], r[4][x], r[5][x], r[6][x], r[7][x],
                ];
                sort8(&mut v);
                let med = 0.5 * (v[3] + v[4]);
                let mut d = v.map(|a| (a - med).abs());
                sort8(&mut d);
                let mad = 0.5 * (d[3] + d[4]);
                let c = centre[x];
                let spread = (1.4826 * mad).max(FIREFLY_RELATIVE_SPREAD * c) + NOISE_FLOOR;
                // Isolation: the distance to the second-nearest neighbour value, so that a pair
                // of fireflies cannot vouch for each other, while the pixels of a bright edge
                // or line (two or more similar neighbours) are left alone.
                let mut dist = v.map(|n| (c - n).abs());
                sort8(&mut dist);
                let score = if c > med { dist[1] / spread } else { 0.0 };
                *m = ((score - k) / (0.25 * k)).clamp(0.0, 1.0);
            }
        });
    member
}

/// Leave-one-out firefly replacement on linear planes `lin` with compressed planes `z`.
/// Returns the membership (0–1) of each pixel in "firefly" and replaces in place: a pixel
/// moves towards the per-channel median of its eight neighbours by its membership.
fn replace_fireflies(
    lin: &mut [Vec<f32>],
    z: &mut [Vec<f32>],
    width: usize,
    height: usize,
    k: f32,
) -> Vec<f32> {
    let n = width * height;
    let nc = lin.len();
    let lum: Vec<f32> = (0..n)
        .into_par_iter()
        .map(|i| z.iter().map(|p| p[i]).sum::<f32>() / nc as f32)
        .collect();
    let member = firefly_membership(&lum, width, height, k);
    let replaced: Vec<(usize, Vec<f32>)> = member
        .par_iter()
        .enumerate()
        .filter(|(_, &m)| m > 0.0)
        .map(|(i, &m)| {
            let (x, y) = (i % width, i / width);
            let mut vals = Vec::with_capacity(nc);
            let mut nb = [0f32; 8];
            for p in lin.iter() {
                let mut count = 0;
                for yy in y.saturating_sub(1)..(y + 2).min(height) {
                    for xx in x.saturating_sub(1)..(x + 2).min(width) {
                        if yy != y || xx != x {
                            nb[count] = p[yy * width + xx];
                            count += 1;
                        }
                    }
                }
                let med = median_small(&mut nb[..count]);
                vals.push((1.0 - m) * p[i] + m * med);
            }
            (i, vals)
        })
        .collect();
    for (i, vals) in replaced {
        for (c, v) in vals.into_iter().enumerate() {
            lin[c][i] = v;
            z[c][i] = v.sqrt();
        }
    }
    member
}

/// What a filtering pass needs besides its guide.
struct PassInput<'a> {
    /// κ-transformed values (linear values for κ = 1), padded by the largest radius.
    values: &'a [Padded],
    /// 1 inside the image, 0 in the padding: windows are cut to the image.
    valid: &'a Padded,
    /// The compressed values of the centres, for the centre's own membership.
    z: &'a [Vec<f32>],
    /// 1 / (σ_I · local noise level) per pixel.
    inv_sigma: &'a [f32],
    width: usize,
    height: usize,
}

/// The rings of a window (Chebyshev distance 1, 2, …), each offset with its spatial weight.
fn rings(max_radius: usize, beta: f64) -> Vec<Vec<(isize, isize, f32)>> {
    let ln_beta = beta.ln();
    (1..=max_radius as isize)
        .map(|r| {
            let mut ring = Vec::new();
            for dy in -r..=r {
                for dx in -r..=r {
                    if dy.abs().max(dx.abs()) == r {
                        let d = ((dy * dy + dx * dx) as f64).sqrt();
                        ring.push((dy, dx, (-d * ln_beta).exp() as f32));
                    }
                }
            }
            ring
        })
        .collect()
}

/// Per-tile scratch of a pass, reused across rows.
struct Scratch {
    wsum: Vec<f32>,
    w2sum: Vec<f32>,
    acc: Vec<f32>,
    active: Vec<f32>,
    isig: Vec<f32>,
}

/// One filtering pass (the paper's steps 4–5 made fuzzy): every pixel becomes the weighted
/// mean of its window, with spatial weight β^(−d), photometric weight
/// exp(−(L1 guide distance) / (σ_I · noise)), and the centre's own weight
/// exp(−(L1 distance of its z to the guide) / (T · σ_I · noise)). The window starts at
/// `window` and grows ring by ring while (Σw)²/Σw² < `n_eff`, up to `max_window`.
/// Returns the filtered values and the centre weights.
fn pass(
    input: &PassInput,
    guide: &[Vec<f32>],
    window: usize,
    max_window: usize,
    p: &Params,
) -> Result<(Vec<Vec<f32>>, Vec<f32>)> {
    match guide.len() {
        1 => Ok(pass_n::<1>(input, guide, window, max_window, p)),
        2 => Ok(pass_n::<2>(input, guide, window, max_window, p)),
        3 => Ok(pass_n::<3>(input, guide, window, max_window, p)),
        4 => Ok(pass_n::<4>(input, guide, window, max_window, p)),
        n => Err(crate::Error::Unsupported(format!(
            "the default mode takes 1 to 4 colour channels, not {n}"
        ))),
    }
}

fn pass_n<const N: usize>(
    input: &PassInput,
    guide: &[Vec<f32>],
    window: usize,
    max_window: usize,
    p: &Params,
) -> (Vec<Vec<f32>>, Vec<f32>) {
    let (width, height) = (input.width, input.height);
    let pad = input.valid.pad;
    let rings = rings(max_window / 2, p.beta);
    let r0 = window / 2;
    let n_eff = p.min_clean as f32;
    let inv_t = 1.0 / p.threshold as f32;
    let pg: Vec<Padded> = guide
        .iter()
        .map(|g| Padded::new(g, width, height, pad, 0.0))
        .collect();
    let mut out: Vec<Vec<f32>> = vec![vec![0f32; width * height]; N];
    let mut centre_w = vec![0f32; width * height];
    let tile = TILE.min(width);
    // One entry per row: that row of every output plane and of the centre weights.
    let mut planes: Vec<std::slice::ChunksExactMut<f32>> =
        out.iter_mut().map(|p| p.chunks_exact_mut(width)).collect();
    let row_outputs: Vec<([&mut [f32]; N], &mut [f32])> = centre_w
        .chunks_exact_mut(width)
        .map(|c| {
            (
                std::array::from_fn(|i| planes[i].next().expect("one row per plane")),
                c,
            )
        })
        .collect();
    row_outputs.into_par_iter().enumerate().for_each_init(
        || Scratch {
            wsum: vec![0.0; tile],
            w2sum: vec![0.0; tile],
            acc: vec![0.0; tile * N],
            active: vec![0.0; tile],
            isig: vec![0.0; tile],
        },
        |sc, (y, (mut orow, crow))| {
            let yi = y as isize;
            let mut x0 = 0;
            while x0 < width {
                let tw = tile.min(width - x0);
                let xi = x0 as isize;
                let row = y * width + x0;
                let (wsum, w2sum, active, isig) = (
                    &mut sc.wsum[..tw],
                    &mut sc.w2sum[..tw],
                    &mut sc.active[..tw],
                    &mut sc.isig[..tw],
                );
                let acc = &mut sc.acc[..tw * N];
                isig.copy_from_slice(&input.inv_sigma[row..row + tw]);
                let gc: [&[f32]; N] = std::array::from_fn(|c| pg[c].row(yi, xi, tw));
                let pc: [&[f32]; N] = std::array::from_fn(|c| input.values[c].row(yi, xi, tw));
                // the centre, with its own membership in "clean"
                for x in 0..tw {
                    let d: f32 = input
                        .z
                        .iter()
                        .zip(&gc)
                        .map(|(z, g)| (z[row + x] - g[x]).abs())
                        .sum();
                    let w = exp_neg(d * isig[x] * inv_t);
                    crow[x0 + x] = w;
                    wsum[x] = w;
                    w2sum[x] = w * w;
                    for c in 0..N {
                        acc[c * tw + x] = w * pc[c][x];
                    }
                    active[x] = 1.0;
                }
                for (ri, ring) in rings.iter().enumerate() {
                    if ri + 1 > r0 {
                        // grow only where the effective count is still too small
                        let mut any = false;
                        for x in 0..tw {
                            let grow = active[x] > 0.0 && wsum[x] * wsum[x] < n_eff * w2sum[x];
                            active[x] = if grow { 1.0 } else { 0.0 };
                            any |= grow;
                        }
                        if !any {
                            break;
                        }
                    }
                    // Tiles whose ring lies inside the image need no validity mask; rings
                    // before any growth need no activity mask.
                    let r = (ri + 1) as isize;
                    let inside = yi >= r
                        && yi + r < height as isize
                        && xi >= r
                        && xi + tw as isize + r <= width as isize;
                    let growing = ri + 1 > r0;
                    for &(dy, dx, alpha) in ring {
                        let gn: [&[f32]; N] =
                            std::array::from_fn(|c| pg[c].row(yi + dy, xi + dx, tw));
                        let pn: [&[f32]; N] =
                            std::array::from_fn(|c| input.values[c].row(yi + dy, xi + dx, tw));
                        let vn = input.valid.row(yi + dy, xi + dx, tw);
                        let a = Accum {
                            alpha,
                            gn,
                            gc,
                            pn,
                            valid: vn,
                            isig,
                            active,
                        };
                        match (inside, growing) {
                            (true, false) => a.run::<false, false>(wsum, w2sum, acc),
                            (true, true) => a.run::<false, true>(wsum, w2sum, acc),
                            (false, false) => a.run::<true, false>(wsum, w2sum, acc),
                            (false, true) => a.run::<true, true>(wsum, w2sum, acc),
                        }
                    }
                }
                for (c, o) in orow.iter_mut().enumerate() {
                    for x in 0..tw {
                        o[x0 + x] = acc[c * tw + x] / wsum[x];
                    }
                }
                x0 += tw;
            }
        },
    );
    drop(planes);
    (out, centre_w)
}

/// The inner loop of a pass: one neighbour offset over a tile of a row.
struct Accum<'a, const N: usize> {
    alpha: f32,
    gn: [&'a [f32]; N],
    gc: [&'a [f32]; N],
    pn: [&'a [f32]; N],
    valid: &'a [f32],
    isig: &'a [f32],
    active: &'a [f32],
}

impl<const N: usize> Accum<'_, N> {
    /// `BORDER`: multiply by the validity mask; `GROW`: multiply by the activity mask.
    #[inline(always)]
    fn run<const BORDER: bool, const GROW: bool>(
        &self,
        wsum: &mut [f32],
        w2sum: &mut [f32],
        acc: &mut [f32],
    ) {
        let n = wsum.len();
        let gn: [&[f32]; N] = self.gn.map(|s| &s[..n]);
        let gc: [&[f32]; N] = self.gc.map(|s| &s[..n]);
        let pn: [&[f32]; N] = self.pn.map(|s| &s[..n]);
        let (valid, isig, active, w2sum) = (
            &self.valid[..n],
            &self.isig[..n],
            &self.active[..n],
            &mut w2sum[..n],
        );
        let mut planes = acc.chunks_exact_mut(n);
        let a: [&mut [f32]; N] =
            std::array::from_fn(|_| planes.next().expect("one accumulator per channel"));
        for x in 0..n {
            let mut d = 0f32;
            for c in 0..N {
                d += (gn[c][x] - gc[c][x]).abs();
            }
            let mut w = self.alpha * exp_neg(d * isig[x]);
            if BORDER {
                w *= valid[x];
            }
            if GROW {
                w *= active[x];
            }
            wsum[x] += w;
            w2sum[x] += w * w;
            for c in 0..N {
                a[c][x] += w * pn[c][x];
            }
        }
    }
}

/// Local noise level in z units: the RMS over a 7×7 window of the smallest of the four
/// directional second differences (horizontal, vertical, both diagonals). An edge or a
/// line leaves at least one direction along it nearly flat, so texture does not pass for
/// noise; Monte Carlo noise raises all four.
fn noise_level(z: &[Vec<f32>], width: usize, height: usize) -> Vec<f32> {
    let nc = z.len() as f32;
    let pads: Vec<Padded> = z
        .iter()
        .map(|p| Padded::new_replicated(p, width, height, 1))
        .collect();
    // (dy, dx) of one end of each direction; the other end is the mirror image
    const DIRS: [(isize, isize); 4] = [(0, -1), (-1, 0), (-1, -1), (-1, 1)];
    let mut e2 = vec![0f32; width * height];
    e2.par_chunks_mut(width).enumerate().for_each_init(
        || vec![0f32; 4 * width],
        |acc, (y, row)| {
            let yi = y as isize;
            acc.iter_mut().for_each(|v| *v = 0.0);
            for pad in &pads {
                let c = pad.row(yi, 0, width);
                for (k, &(dy, dx)) in DIRS.iter().enumerate() {
                    let (a, b) = (pad.row(yi + dy, dx, width), pad.row(yi - dy, -dx, width));
                    for (x, e) in acc[k * width..(k + 1) * width].iter_mut().enumerate() {
                        let d = c[x] - 0.5 * (a[x] + b[x]);
                        *e += d * d;
                    }
                }
            }
            for (x, o) in row.iter_mut().enumerate() {
                let best = acc[x]
                    .min(acc[width + x])
                    .min(acc[2 * width + x])
                    .min(acc[3 * width + x]);
                *o = best / nc;
            }
        },
    );
    let mut level = box_mean(&e2, width, height, 3);
    level
        .par_iter_mut()
        .for_each(|v| *v = v.sqrt() + NOISE_FLOOR);
    level
}

/// `v^κ` (ln v for κ = 0), with the paper's clamping, for aggregation as a power mean.
fn to_power(v: f32, kappa: f64) -> f32 {
    if kappa == 1.0 {
        v
    } else if kappa.abs() < 1e-9 {
        v.max(1e-6).ln()
    } else if kappa < 0.0 {
        v.max(1e-6).powf(kappa as f32)
    } else {
        v.max(0.0).powf(kappa as f32)
    }
}

/// Inverse of [`to_power`].
fn from_power(v: f32, kappa: f64) -> f32 {
    if kappa == 1.0 {
        v
    } else if kappa.abs() < 1e-9 {
        v.exp()
    } else {
        v.max(0.0).powf((1.0 / kappa) as f32)
    }
}

fn map_planes(planes: &mut [Vec<f32>], f: impl Fn(f32) -> f32 + Sync) {
    for p in planes.iter_mut() {
        p.par_iter_mut().for_each(|v| *v = f(*v));
    }
}

/// Runs the default mode with `p` on every colour channel of `input` (alpha untouched).
pub fn denoise(input: &Image, p: &Params) -> Result<Denoised> {
    p.validate()?;
    let (w, h) = (input.width, input.height);
    let n = w * h;
    // Linear values (PNG decoded, which can hold neither NaN nor negatives; EXR cleaned).
    let mut counts = Counts::default();
    let mut lin: Vec<Vec<f32>> = input
        .color
        .iter()
        .map(|plane| match input.transfer {
            Transfer::Srgb255 => plane
                .par_iter()
                .map(|&v| crate::color::srgb_to_linear(v / 255.0))
                .collect(),
            Transfer::Linear => {
                let mut out = vec![0f32; n];
                counts += sanitize(plane, w, h, 3, &mut out);
                out
            }
        })
        .collect();
    // Exposure: a power of two, so that the division is exact and 2^k·input gives the same
    // work bit for bit.
    let s = exposure_scale(&lin);
    let mut z: Vec<Vec<f32>> = Vec::with_capacity(lin.len());
    for plane in lin.iter_mut() {
        let mut zp = vec![0f32; n];
        plane
            .par_iter_mut()
            .zip(zp.par_iter_mut())
            .for_each(|(v, z)| {
                *v /= s;
                *z = v.sqrt();
            });
        z.push(zp);
    }
    let firefly = replace_fireflies(&mut lin, &mut z, w, h, p.firefly_k as f32);

    let sigma = noise_level(&z, w, h);
    let inv_sigma: Vec<f32> = sigma
        .par_iter()
        .map(|s| 1.0 / (p.sigma_i as f32 * s))
        .collect();
    let pad = p.max_window / 2;
    let values: Vec<Padded> = lin
        .iter()
        .map(|plane| {
            let q: Vec<f32> = plane.par_iter().map(|&v| to_power(v, p.kappa)).collect();
            Padded::new(&q, w, h, pad, 0.0)
        })
        .collect();
    let valid = Padded::new(&vec![1.0; n], w, h, pad, 0.0);
    let input_pass = PassInput {
        values: &values,
        valid: &valid,
        z: &z,
        inv_sigma: &inv_sigma,
        width: w,
        height: h,
    };

    // pass 1: guide = 3x3 mean of z, fixed window
    let guide: Vec<Vec<f32>> = z.iter().map(|pl| box_mean(pl, w, h, 1)).collect();
    let first = FIRST_PASS_WINDOW.min(p.max_window);
    let (mut out, _) = pass(&input_pass, &guide, first, first, p)?;
    // pass 2: guide = the first pass's result, growing window
    map_planes(&mut out, |v| from_power(v, p.kappa).max(0.0).sqrt());
    let (mut out, centre) = pass(&input_pass, &out, p.window, p.max_window, p)?;
    map_planes(&mut out, |v| from_power(v, p.kappa) * s);

    let noisy_mask: Vec<u8> = centre
        .iter()
        .map(|&c| if c < 0.5 { 255 } else { 0 })
        .collect();
    let firefly_mask: Vec<u8> = firefly
        .iter()
        .map(|&m| if m >= 0.5 { 255 } else { 0 })
        .collect();
    let report = Report::from_masks(w, h, &noisy_mask, &firefly_mask, counts);
    if input.transfer == Transfer::Srgb255 {
        map_planes(&mut out, |v| 255.0 * crate::color::linear_to_srgb(v));
    }
    let image = Image {
        color: out,
        ..input.clone_without_color()
    };
    Ok(Denoised {
        image,
        noisy_mask,
        firefly_mask,
        report,
    })
}
