//! The default mode: AWAM-MC made a Monte Carlo denoiser (docs/algorithm.md section 3).
//!
//! The paper's structure is kept: statistical detection, firefly replacement by a robust
//! local statistic, spatial × photometric weights, window growth, weighted power-mean
//! aggregation. What changes:
//! - **Exposure invariance.** Values are divided by a power of two taken from the median of
//!   the image's positive samples (exact in floating point), so scaling the input by 2^k
//!   gives bit-for-bit the same work and an output scaled by 2^k, and a few bright samples
//!   of any magnitude do not move it. Detection and weights use the range-compressed
//!   `z = √(x/s)`; aggregation is on linear values.
//! - **Locality.** The image-wide statistics (the exposure, the noise correlation) are
//!   robust to a few samples, so a changed sample changes the output at most
//!   [`influence_radius`] pixels away (11 at the defaults).
//! - **Fireflies** are judged leave-one-out: the centre against the median and MAD of its
//!   eight neighbours (in z, on luminance), so a firefly cannot inflate its own spread; the
//!   membership is graded and the replacement is the neighbours' per-channel median.
//! - **Correlated noise.** One number per image tells whether the renderer's pixel filter
//!   is wider than a pixel (`noise_correlation`); if so, fireflies spread into blobs are
//!   caught against the ring of a 5×5 window, and the noise level is raised.
//! - **Fuzzy noise membership.** Every pixel is filtered; the centre takes part in its own
//!   aggregate with the photometric membership of being "clean" (its distance to the guide).
//! - **Robust photometric reference.** Weights compare the neighbours of a pre-filtered
//!   guide (a 3×3 mean, then the first pass's result), not the noisy centre, with σ_I a
//!   multiple of the local noise level.
//! - **Growth by effective count.** The window grows ring by ring while (Σw)²/Σw² is below
//!   `min_clean`, up to `max_window`.
//! - Two passes (7×7, then 5×5 growing to 9×9); colour channels share one set of weights
//!   (L1 colour distance).

use crate::denoise::{Denoised, Report};
use crate::error::Result;
use crate::fastmath::exp_neg;
use crate::image::{Image, Transfer};
use crate::params::Params;
use crate::sanitize::{is_clean, sanitize, Counts};
use rayon::prelude::*;

/// Floor of the local noise level in z units (z is about 1 at the image's median level).
const NOISE_FLOOR: f32 = 1e-4;
/// The firefly test's spread is at least this fraction of the centre's z value.
const FIREFLY_RELATIVE_SPREAD: f32 = 0.15;
/// The blob firefly test's spread is at least this fraction of the centre's z value.
const BLOB_RELATIVE_SPREAD: f32 = 0.05;
/// The noise correlation (see [`noise_correlation`]) at which the blob firefly test starts
/// and at which it is fully on (the box-filtered fixtures give up to 1.21, Mitsuba's
/// default Gaussian pixel filter from 1.3).
const BLOB_CORRELATION: (f32, f32) = (1.2, 1.3);
/// The noise energy is multiplied by `1 + .1 · (correlation − .0)`, at most `.2`, for the
/// noise that a wide pixel filter correlates and the stride-one differences underrate.
/// Chosen on Gaussian-filter re-renders of the cornell and glossy scenes at 2–32 spp
/// (`fixtures/render.py --rfilter gaussian`; cornell at 4 and 16 spp is shipped as
/// `fixtures/cornell_gaussian`), where with the blob test it turns a 1–4 dB loss to the
/// tuned baselines into a small gain in every cell.
const CORRELATION_GAIN: (f32, f32, f32) = (1.2, 10.0, 6.0);
/// The first pass uses a fixed window of this side; only the second grows.
const FIRST_PASS_WINDOW: usize = 7;

/// The exposure: the power of two nearest below the median of the positive samples of all
/// colour planes (1 if there are none), that is 2^e for the f32 exponent e of the median.
///
/// It needs only the median's exponent, so it is read off a histogram of the 256 possible
/// exponent fields: O(n), exact, independent of the thread count (integer counts), and
/// scaling every sample by 2^k shifts every sample's exponent, and so the result, by k. A
/// rank statistic, it cannot be moved by the magnitude of a few samples: changing a handful
/// of samples shifts the median's rank by a handful, which changes the exponent only if the
/// median lies within that many ranks of a power of two. (The mean it replaces was moved
/// to any power of two by a single sample.) Clamped to 2^±120.
fn exposure_scale(planes: &[Padded]) -> f32 {
    let hist = planes
        .iter()
        .flat_map(|p| p.rows())
        .collect::<Vec<&[f32]>>()
        .into_par_iter()
        .fold(
            || [0u64; 256],
            |mut h, row| {
                for &v in row {
                    if v > 0.0 {
                        h[(v.to_bits() >> 23) as usize & 0xff] += 1;
                    }
                }
                h
            },
        )
        .reduce(
            || [0u64; 256],
            |mut a, b| {
                a.iter_mut().zip(b).for_each(|(a, b)| *a += b);
                a
            },
        );
    let n: u64 = hist.iter().sum();
    if n == 0 {
        return 1.0;
    }
    // the bucket of the lower median, rank (n − 1) / 2 from 0
    let rank = (n - 1) / 2;
    let mut seen = 0;
    let mut bucket = 0;
    for (b, &count) in hist.iter().enumerate() {
        seen += count;
        if seen > rank {
            bucket = b;
            break;
        }
    }
    // biased exponent b is 2^(b − 127); subnormals (b = 0) lie below 2^−126
    let e = (bucket as i32 - 127).clamp(-120, 120);
    2f32.powi(e)
}

/// Values are divided by the exposure and then held at most at this, 2^110, so that the
/// sums of squares, of a 255×255 window and of the noise estimate stay finite f32 (a
/// sample 10^33 times the image's median level is treated as that bright).
const VALUE_MAX: f32 = 1.298_074_2e33;

/// A plane with a border of `pad` pixels on every side, and [`MAX_LANES`] more columns on
/// the right so that a group of lanes may run past the last column.
struct Padded {
    data: Vec<f32>,
    width: usize,
    height: usize,
    stride: usize,
    pad: usize,
}

impl Padded {
    /// A zero plane.
    fn zeros(width: usize, height: usize, pad: usize) -> Padded {
        let stride = width + 2 * pad + MAX_LANES;
        Padded {
            data: vec![0f32; stride * (height + 2 * pad)],
            width,
            height,
            stride,
            pad,
        }
    }

    /// `f` of every sample of `plane`, with a zero border.
    fn map(
        plane: &[f32],
        width: usize,
        height: usize,
        pad: usize,
        f: impl Fn(f32) -> f32 + Sync,
    ) -> Padded {
        let mut p = Padded::zeros(width, height, pad);
        p.rows_mut()
            .into_par_iter()
            .zip(plane.par_chunks_exact(width))
            .for_each(|(o, s)| o.iter_mut().zip(s).for_each(|(o, &v)| *o = f(v)));
        p
    }

    /// The image's rows.
    fn rows(&self) -> Vec<&[f32]> {
        let (pad, width) = (self.pad, self.width);
        self.data
            .chunks_exact(self.stride)
            .skip(pad)
            .take(self.height)
            .map(|r| &r[pad..pad + width])
            .collect()
    }

    /// Index of pixel (x, y) in `data`.
    #[inline]
    fn at(&self, x: usize, y: usize) -> usize {
        (y + self.pad) * self.stride + x + self.pad
    }

    /// The image's rows, for writing.
    fn rows_mut(&mut self) -> Vec<&mut [f32]> {
        let (pad, width) = (self.pad, self.width);
        self.data
            .chunks_exact_mut(self.stride)
            .skip(pad)
            .take(self.height)
            .map(|r| &mut r[pad..pad + width])
            .collect()
    }
}

/// Row `y` of `plane` with its end samples repeated once on either side, into `out`
/// (`width + 2` long); `y` is clamped to the image.
fn replicated_row(plane: &[f32], width: usize, height: usize, y: isize, out: &mut [f32]) {
    let y = y.clamp(0, height as isize - 1) as usize;
    let src = &plane[y * width..(y + 1) * width];
    out[0] = src[0];
    out[1..=width].copy_from_slice(src);
    out[width + 1] = src[width - 1];
}

/// `f((Σ over the (2r+1)² window cut to the image) / count)` of `plane`, separably, into
/// the rows `out`; `tmp` is scratch of the plane's size.
fn box_mean_into(
    plane: &[f32],
    width: usize,
    height: usize,
    r: usize,
    tmp: &mut [f32],
    out: Vec<&mut [f32]>,
    f: impl Fn(f32) -> f32 + Sync,
) {
    tmp.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
        let src = &plane[y * width..(y + 1) * width];
        let edge = |x: usize| {
            let (a, b) = (x.saturating_sub(r), (x + r + 1).min(width));
            src[a..b].iter().sum::<f32>() / (b - a) as f32
        };
        if width <= 2 * r {
            row.iter_mut().enumerate().for_each(|(x, o)| *o = edge(x));
            return;
        }
        // the interior, one shifted row at a time: the same additions in the same order
        let inner = &mut row[r..width - r];
        inner.copy_from_slice(&src[..width - 2 * r]);
        for k in 1..=2 * r {
            inner
                .iter_mut()
                .zip(&src[k..width - 2 * r + k])
                .for_each(|(o, v)| *o += v);
        }
        let n = (2 * r + 1) as f32;
        inner.iter_mut().for_each(|o| *o /= n);
        for x in (0..r).chain(width - r..width) {
            row[x] = edge(x);
        }
    });
    let tmp = &*tmp;
    out.into_par_iter().enumerate().for_each(|(y, row)| {
        let (a, b) = (y.saturating_sub(r), (y + r + 1).min(height));
        // rows added in order, so each sum is the same as a per-pixel loop over a..b
        row.copy_from_slice(&tmp[a * width..(a + 1) * width]);
        for yy in a + 1..b {
            for (o, t) in row.iter_mut().zip(&tmp[yy * width..(yy + 1) * width]) {
                *o += t;
            }
        }
        let n = (b - a) as f32;
        row.iter_mut().for_each(|o| *o = f(*o / n));
    });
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

/// The firefly score of a centre `c` against its eight neighbours `v` (any order), both in
/// z: `r = d₂ / max(1.4826 MAD, 0.15 c)`, where d₂ is the distance from c to the
/// second-nearest neighbour value and MAD the neighbours' median absolute deviation, for a
/// centre above the neighbours' median (else 0). Leave-one-out, so that the firefly does
/// not inflate the spread it is judged by; the relative floor keeps the edges of very
/// bright objects (lights), where the MAD of a mostly dark neighbourhood is tiny, from
/// counting as fireflies.
#[inline(always)]
fn firefly_score(c: f32, mut v: [f32; 8]) -> f32 {
    sort8(&mut v);
    let med = 0.5 * (v[3] + v[4]);
    let mut d = v.map(|a| (a - med).abs());
    sort8(&mut d);
    let mad = 0.5 * (d[3] + d[4]);
    let spread = (1.4826 * mad).max(FIREFLY_RELATIVE_SPREAD * c) + NOISE_FLOOR;
    // Isolation: the distance to the second-nearest neighbour value, so that a pair of
    // fireflies cannot vouch for each other, while the pixels of a bright edge or line
    // (two or more similar neighbours) are left alone.
    let (mut d1, mut d2) = (f32::INFINITY, f32::INFINITY);
    for n in v {
        let e = (c - n).abs();
        d2 = d2.min(d1.max(e));
        d1 = d1.min(e);
    }
    if c > med {
        d2 / spread
    } else {
        0.0
    }
}

/// Border of the padded luminance the firefly tests read: the 5×5 window's ring.
const LUM_PAD: usize = 2;

/// Row `y` (clamped to the image) of the luminance, the mean of the `z` planes, with its
/// ends repeated [`LUM_PAD`] times, into `out` (`width + 2 LUM_PAD` long).
fn luminance_row(z: &[Vec<f32>], width: usize, height: usize, y: isize, out: &mut [f32]) {
    let y = y.clamp(0, height as isize - 1) as usize;
    let inner = &mut out[LUM_PAD..LUM_PAD + width];
    inner.fill(0.0);
    for p in z {
        for (o, v) in inner.iter_mut().zip(&p[y * width..(y + 1) * width]) {
            *o += v;
        }
    }
    let nc = z.len() as f32;
    inner.iter_mut().for_each(|o| *o /= nc);
    let (first, last) = (out[LUM_PAD], out[LUM_PAD + width - 1]);
    out[..LUM_PAD].fill(first);
    out[LUM_PAD + width..].fill(last);
}

/// (dy, dx) of the 16 pixels at Chebyshev distance 2: the ring of a 5×5 window.
const RING2: [(isize, isize); 16] = [
    (-2, -2),
    (-2, -1),
    (-2, 0),
    (-2, 1),
    (-2, 2),
    (-1, -2),
    (-1, 2),
    (0, -2),
    (0, 2),
    (1, -2),
    (1, 2),
    (2, -2),
    (2, -1),
    (2, 0),
    (2, 1),
    (2, 2),
];

/// Median of a sorted slice (mean of the middle two for an even count).
fn sorted_median(v: &[f32]) -> f32 {
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Batcher's odd-even merge sort for 16 values (63 exchanges).
const SORT16: [(u8, u8); 63] = [
    (0, 1),
    (2, 3),
    (0, 2),
    (1, 3),
    (1, 2),
    (4, 5),
    (6, 7),
    (4, 6),
    (5, 7),
    (5, 6),
    (0, 4),
    (2, 6),
    (2, 4),
    (1, 5),
    (3, 7),
    (3, 5),
    (1, 2),
    (3, 4),
    (5, 6),
    (8, 9),
    (10, 11),
    (8, 10),
    (9, 11),
    (9, 10),
    (12, 13),
    (14, 15),
    (12, 14),
    (13, 15),
    (13, 14),
    (8, 12),
    (10, 14),
    (10, 12),
    (9, 13),
    (11, 15),
    (11, 13),
    (9, 10),
    (11, 12),
    (13, 14),
    (0, 8),
    (4, 12),
    (4, 8),
    (2, 10),
    (6, 14),
    (6, 10),
    (2, 4),
    (6, 8),
    (10, 12),
    (1, 9),
    (5, 13),
    (5, 9),
    (3, 11),
    (7, 15),
    (7, 11),
    (3, 5),
    (7, 9),
    (11, 13),
    (1, 2),
    (3, 4),
    (5, 6),
    (7, 8),
    (9, 10),
    (11, 12),
    (13, 14),
];

/// Sorts sixteen values with [`SORT16`], min/max only (no branches).
#[inline(always)]
fn sort16(v: &mut [f32; 16]) {
    for &(a, b) in &SORT16 {
        let (a, b) = (a as usize, b as usize);
        let (lo, hi) = (v[a].min(v[b]), v[a].max(v[b]));
        v[a] = lo;
        v[b] = hi;
    }
}

/// The score of a blob firefly: a local maximum `c` of the luminance whose 3×3 core stands
/// out from the 16-pixel ring around it, `(c − q) / max(1.4826 MAD, 0.15 c)` with q the
/// ring's second-largest value (so that one bright ring pixel, another firefly, does not
/// vouch for it, while an edge or a line through the window, which crosses the ring at
/// least twice, does). A reconstruction filter wider than a pixel (Gaussian,
/// Blackman-Harris) spreads one bright sample over up to 3×3 pixels, which the eight
/// neighbours of the leave-one-out test then vouch for; the ring does not.
fn blob_score(c: f32, mut ring: [f32; 16]) -> f32 {
    sort16(&mut ring);
    let q = ring[14];
    if c <= q {
        return 0.0;
    }
    let med = sorted_median(&ring);
    let mut dev = ring.map(|v| (v - med).abs());
    sort16(&mut dev);
    let spread = (1.4826 * sorted_median(&dev)).max(BLOB_RELATIVE_SPREAD * c) + NOISE_FLOOR;
    (c - q) / spread
}

/// The leave-one-out membership of each pixel of a row in "firefly", from the row and the
/// rows above and below (each `out.len() + 2` long, ends repeated).
fn single_scores(up: &[f32], mid: &[f32], down: &[f32], out: &mut [f32], k: f32) {
    let n = out.len();
    // the lengths, stated once, let the loop run without bounds checks and vectorise
    let (up, mid, down) = (&up[..n + 2], &mid[..n + 2], &down[..n + 2]);
    for (x, m) in out.iter_mut().enumerate() {
        let v = [
            up[x],
            up[x + 1],
            up[x + 2],
            mid[x],
            mid[x + 2],
            down[x],
            down[x + 1],
            down[x + 2],
        ];
        *m = ((firefly_score(mid[x + 1], v) - k) / (0.25 * k)).clamp(0.0, 1.0);
    }
}

/// 1 where a pixel of a row may be a blob firefly's centre, else 0: a local maximum of its
/// 3×3 whose 16-pixel ring has at most one value within `near · c` of its value c (a
/// necessary condition for [`blob_score`] to exceed K). `rows` are the rows y−2 … y+2,
/// each `out.len() + 4` long (ends repeated twice).
fn blob_candidates(rows: [&[f32]; 5], out: &mut [f32], near: f32) {
    let n = out.len();
    let rows = rows.map(|r| &r[..n + 4]);
    for (x, b) in out.iter_mut().enumerate() {
        let c = rows[2][x + 2];
        let mut local_max = true;
        for (dy, dx) in [
            (1, 1),
            (1, 2),
            (1, 3),
            (2, 1),
            (2, 3),
            (3, 1),
            (3, 2),
            (3, 3),
        ] {
            local_max &= rows[dy][x + dx] <= c;
        }
        let (mut q1, mut q2) = (f32::NEG_INFINITY, f32::NEG_INFINITY);
        for &(dy, dx) in &RING2 {
            let v = rows[(dy + 2) as usize][(x as isize + dx + 2) as usize];
            q2 = q2.max(q1.min(v));
            q1 = q1.max(v);
        }
        *b = if local_max && c - q2 > near * c {
            1.0
        } else {
            0.0
        };
    }
}

/// What the firefly tests found in one row: single pixels `(index, membership)` and blob
/// centres `(index, membership)`.
type RowMembers = (Vec<(usize, f32)>, Vec<(usize, f32)>);

/// The membership of each pixel in "firefly", from two scores of its luminance, each rising
/// from 0 at K to 1 at 1.25 K: the leave-one-out score against its eight neighbours
/// ([`firefly_score`]) and, for a local maximum, the blob score against the 5×5 ring
/// ([`blob_score`]). Returns, per row, the pixels and blob centres with a membership above 0.
fn firefly_members(
    z: &[Vec<f32>],
    width: usize,
    height: usize,
    k: f32,
    blobs: bool,
) -> Vec<RowMembers> {
    let stride = width + 2 * LUM_PAD;
    let ramp = |score: f32| ((score - k) / (0.25 * k)).clamp(0.0, 1.0);
    (0..height)
        .into_par_iter()
        .map_init(
            || {
                (
                    vec![0f32; width],
                    vec![0f32; width],
                    vec![0f32; (2 * LUM_PAD + 1) * stride],
                )
            },
            |(member, peak, lum), y| {
                // the luminance of rows y-2 … y+2 (y-1 … y+1 without the blob test)
                for (r, out) in lum.chunks_exact_mut(stride).enumerate() {
                    if blobs || (1..=3).contains(&r) {
                        luminance_row(z, width, height, y as isize + r as isize - 2, out);
                    }
                }
                let lum = &*lum;
                let at = |dy: isize, dx: isize, x: usize| {
                    lum[(LUM_PAD as isize + dy) as usize * stride
                        + ((x + LUM_PAD) as isize + dx) as usize]
                };
                let row = |dy: isize| {
                    let start = (LUM_PAD as isize + dy) as usize * stride + LUM_PAD - 1;
                    &lum[start..start + width + 2]
                };
                let (up, mid, down) = (row(-1), row(0), row(1));
                single_scores(up, mid, down, member, k);
                // Blob centres: a cheap necessary condition first, over the row (a local
                // maximum whose ring has at most one value within 0.9 · 0.15 K c of it),
                // then the full score where it holds.
                let near = 0.9 * BLOB_RELATIVE_SPREAD * k;
                if blobs {
                    let five: [&[f32]; 5] =
                        std::array::from_fn(|r| &lum[r * stride..(r + 1) * stride]);
                    blob_candidates(five, peak, near);
                } else {
                    peak.iter_mut().for_each(|b| *b = 0.0);
                }
                for (x, b) in peak.iter_mut().enumerate() {
                    if *b > 0.0 {
                        let ring = RING2.map(|(dy, dx)| at(dy, dx, x));
                        *b = ramp(blob_score(mid[x + 1], ring));
                    }
                }
                let list = |v: &[f32]| -> Vec<(usize, f32)> {
                    v.iter()
                        .enumerate()
                        .filter(|(_, &m)| m > 0.0)
                        .map(|(x, &m)| (y * width + x, m))
                        .collect()
                };
                (list(member), list(peak))
            },
        )
        .collect()
}

/// Firefly replacement on linear planes `lin` with compressed planes `z`: a single firefly
/// moves towards the per-channel median of its eight neighbours, and every sample of a blob
/// firefly's 3×3 core that is above the per-channel median of the blob's 16-pixel ring
/// moves towards it, both by their membership in "firefly" (where both apply, the lower
/// value wins). Returns the firefly mask (255 where a pixel moved with a membership of at
/// least 0.5).
fn replace_fireflies(
    lin: &mut [Padded],
    z: &mut [Vec<f32>],
    width: usize,
    height: usize,
    k: f32,
    blob_w: f32,
) -> Vec<u8> {
    let (singles, blobs): (Vec<_>, Vec<_>) = firefly_members(z, width, height, k, blob_w > 0.0)
        .into_iter()
        .unzip();
    let singles: Vec<(usize, f32)> = singles.into_iter().flatten().collect();
    let blobs: Vec<(usize, f32)> = blobs
        .into_iter()
        .flatten()
        .map(|(i, m)| (i, m * blob_w))
        .filter(|b| b.1 > 0.0)
        .collect();
    let lin_ro: &[Padded] = lin;
    // (pixel, membership, new value per channel), from the original values
    let mut moves: Vec<(usize, f32, Vec<f32>)> = singles
        .par_iter()
        .map(|&(i, m)| {
            let (x, y) = (i % width, i / width);
            let vals = lin_ro
                .iter()
                .map(|p| {
                    let mut nb = [0f32; 8];
                    let mut count = 0;
                    for yy in y.saturating_sub(1)..(y + 2).min(height) {
                        for xx in x.saturating_sub(1)..(x + 2).min(width) {
                            if yy != y || xx != x {
                                nb[count] = p.data[p.at(xx, yy)];
                                count += 1;
                            }
                        }
                    }
                    let med = median_small(&mut nb[..count]);
                    (1.0 - m) * p.data[p.at(x, y)] + m * med
                })
                .collect();
            (i, m, vals)
        })
        .collect();
    let blob_moves: Vec<Vec<(usize, f32, Vec<f32>)>> = blobs
        .par_iter()
        .map(|&(i, m)| {
            let (x, y) = ((i % width) as isize, (i / width) as isize);
            let clamp = |x: isize, y: isize| {
                (
                    x.clamp(0, width as isize - 1) as usize,
                    y.clamp(0, height as isize - 1) as usize,
                )
            };
            let medians: Vec<f32> = lin_ro
                .iter()
                .map(|p| {
                    let mut ring = RING2.map(|(dy, dx)| {
                        let (xx, yy) = clamp(x + dx, y + dy);
                        p.data[p.at(xx, yy)]
                    });
                    ring.sort_unstable_by(f32::total_cmp);
                    sorted_median(&ring)
                })
                .collect();
            let mut out = Vec::new();
            for yy in (y - 1).max(0)..(y + 2).min(height as isize) {
                for xx in (x - 1).max(0)..(x + 2).min(width as isize) {
                    let (xx, yy) = (xx as usize, yy as usize);
                    let vals: Vec<f32> = lin_ro
                        .iter()
                        .zip(&medians)
                        .map(|(p, &med)| {
                            let v = p.data[p.at(xx, yy)];
                            v - m * (v - med).max(0.0)
                        })
                        .collect();
                    out.push((yy * width + xx, m, vals));
                }
            }
            out
        })
        .collect();
    moves.extend(blob_moves.into_iter().flatten());
    // where several moves meet, the lowest value of each channel and the largest membership
    moves.sort_by_key(|mv| mv.0);
    let mut mask = vec![0u8; width * height];
    let mut j = 0;
    while j < moves.len() {
        let i = moves[j].0;
        let mut vals = moves[j].2.clone();
        let mut m = moves[j].1;
        let mut e = j + 1;
        while e < moves.len() && moves[e].0 == i {
            for (v, w) in vals.iter_mut().zip(&moves[e].2) {
                *v = v.min(*w);
            }
            m = m.max(moves[e].1);
            e += 1;
        }
        let (x, y) = (i % width, i / width);
        let mut moved = false;
        for (c, v) in vals.into_iter().enumerate() {
            let idx = lin[c].at(x, y);
            moved |= v != lin[c].data[idx];
            lin[c].data[idx] = v;
            z[c][i] = v.sqrt();
        }
        if moved && m >= 0.5 {
            mask[i] = 255;
        }
        j = e;
    }
    mask
}

/// How much the noise is correlated between neighbouring pixels: over a grid of every
/// fourth pixel, the smallest directional second-difference energy at a stride of two
/// pixels against the same at a stride of one, as the ratio of their sums over the half of
/// the samples with the lowest total (the flattest, where noise rather than texture makes
/// the differences; a selection symmetric in the two, so white noise stays near 1); at
/// least 1. The box-filtered fixtures give 1.0–1.21 (texture raises it a little);
/// Mitsuba's default Gaussian pixel filter, which spreads each sample over about 3×3 pixels
/// and damps the stride-one differences, 1.3–1.55.
fn noise_correlation(z: &[Vec<f32>], width: usize, height: usize) -> f32 {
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

/// [`noise_correlation`] is a multiple of 1/this.
const CORRELATION_STEPS: f32 = 128.0;

/// Local noise level in z units: the RMS over a 7×7 window of the smallest of the four
/// directional second differences (horizontal, vertical, both diagonals), borders
/// replicated. An edge or a line leaves at least one direction along it nearly flat, so
/// texture does not pass for noise; Monte Carlo noise raises all four. The energy is
/// multiplied by `gain` (for correlated noise, see [`CORRELATION_GAIN`]). Returns
/// `1 / (σ_I · (level + floor))` per pixel.
fn inverse_noise_sigma(
    z: &[Vec<f32>],
    width: usize,
    height: usize,
    sigma_i: f32,
    gain: f32,
) -> Vec<f32> {
    let nc = z.len() as f32;
    let mut e2 = vec![0f32; width * height];
    e2.par_chunks_mut(width).enumerate().for_each_init(
        || (vec![0f32; 4 * width], vec![0f32; 3 * (width + 2)]),
        |(acc, rows), (y, row)| {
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
            for (x, o) in row.iter_mut().enumerate() {
                let best = acc[x]
                    .min(acc[width + x])
                    .min(acc[2 * width + x])
                    .min(acc[3 * width + x]);
                *o = gain * best / nc;
            }
        },
    );
    let mut tmp = vec![0f32; width * height];
    let mut inv = vec![0f32; width * height];
    box_mean_into(
        &e2,
        width,
        height,
        3,
        &mut tmp,
        inv.chunks_exact_mut(width).collect(),
        |v| (1.0 / (sigma_i * (v.sqrt() + NOISE_FLOOR))).min(f32::MAX),
    );
    inv
}

/// What a filtering pass needs besides its guide.
struct PassInput<'a> {
    /// κ-transformed values (linear values for κ = 1), padded by the largest radius.
    values: &'a [Padded],
    /// The compressed values of the centres, for the centre's own membership.
    z: &'a [Vec<f32>],
    /// 1 / (σ_I · local noise level) per pixel.
    inv_sigma: &'a [f32],
    width: usize,
    height: usize,
}

/// A neighbour of a window: its place relative to the centre, in rows and columns and as
/// an index offset in the padded planes, and its spatial weight β^(−d).
#[derive(Clone, Copy)]
struct Offset {
    dy: isize,
    dx: isize,
    index: isize,
    alpha: f32,
}

/// The rings of a window (Chebyshev distance 1, 2, …) for padded planes of `stride`.
fn rings(max_radius: usize, beta: f64, stride: usize) -> Vec<Vec<Offset>> {
    let ln_beta = beta.ln();
    (1..=max_radius as isize)
        .map(|r| {
            let mut ring = Vec::new();
            for dy in -r..=r {
                for dx in -r..=r {
                    if dy.abs().max(dx.abs()) == r {
                        let d = ((dy * dy + dx * dx) as f64).sqrt();
                        ring.push(Offset {
                            dy,
                            dx,
                            index: dy * stride as isize + dx,
                            alpha: (-d * ln_beta).exp() as f32,
                        });
                    }
                }
            }
            ring
        })
        .collect()
}

/// Pixels handled together by the filtering passes' inner loop on every machine: one SSE2
/// or NEON register of f32, so that a pixel group's running sums stay in registers while
/// the loop runs over the window's offsets. With AVX2 or AVX-512 (detected at run time)
/// it is 8 or 16.
const LANES: usize = 4;
/// The widest group: the padded planes carry this many extra columns on the right.
const MAX_LANES: usize = 16;

/// `L` consecutive samples of `s` from `i`.
#[inline(always)]
fn load<const L: usize>(s: &[f32], i: usize) -> [f32; L] {
    s[i..i + L].try_into().expect("L samples")
}

/// Up to `L` samples of `s` from `i` (`n` of them), the rest 0.
#[inline(always)]
fn load_part<const L: usize>(s: &[f32], i: usize, n: usize) -> [f32; L] {
    if n == L {
        load(s, i)
    } else {
        std::array::from_fn(|k| if k < n { s[i + k] } else { 0.0 })
    }
}

/// The running sums of one group of pixels.
struct Sums<const N: usize, const L: usize> {
    w: [f32; L],
    w2: [f32; L],
    acc: [[f32; L]; N],
}

/// One group of `L` centres of a row and what every offset is compared with.
struct Centre<'a, const N: usize, const L: usize> {
    /// Guide values of the centres.
    g: [[f32; L]; N],
    /// 1 / (σ_I · noise) of the centres.
    inv_sigma: [f32; L],
    /// 1 while a centre's window still grows, else 0.
    active: [f32; L],
    /// Column and row of the first centre.
    x: usize,
    y: usize,
    /// Index of the first centre in the padded planes.
    index: usize,
    planes: &'a PassPlanes<'a, N>,
}

impl<const N: usize, const L: usize> Centre<'_, N, L> {
    /// Adds the offsets of one ring: `BORDER` drops neighbours outside the image, `GROW`
    /// the centres that have stopped growing; `SQUARES` sums the squared weights (needed
    /// only while a later ring may still be refused).
    // Lane loops index several arrays in step: that is the shape the compiler vectorises.
    #[allow(clippy::needless_range_loop)]
    #[inline(always)]
    fn ring<const BORDER: bool, const GROW: bool, const SQUARES: bool>(
        &self,
        ring: &[Offset],
        s: &mut Sums<N, L>,
    ) {
        let p = self.planes;
        for o in ring {
            let j = self.index.wrapping_add_signed(o.index);
            let gn: [[f32; L]; N] = std::array::from_fn(|c| load(p.guide[c], j));
            let pn: [[f32; L]; N] = std::array::from_fn(|c| load(p.values[c], j));
            let valid: [f32; L] = if BORDER {
                let ny = self.y as isize + o.dy;
                let row_in = ny >= 0 && ny < p.height as isize;
                let nx = self.x as isize + o.dx;
                std::array::from_fn(|k| {
                    let col = nx + k as isize;
                    f32::from(u8::from(row_in && col >= 0 && col < p.width as isize))
                })
            } else {
                [1.0; L]
            };
            for k in 0..L {
                let mut d = 0f32;
                for c in 0..N {
                    d += (gn[c][k] - self.g[c][k]).abs();
                }
                let mut w = o.alpha * exp_neg(d * self.inv_sigma[k]);
                if BORDER {
                    w *= valid[k];
                }
                if GROW {
                    w *= self.active[k];
                }
                s.w[k] += w;
                if SQUARES {
                    s.w2[k] += w * w;
                }
                for c in 0..N {
                    s.acc[c][k] += w * pn[c][k];
                }
            }
        }
    }
}

/// The planes and settings one pass reads.
struct PassPlanes<'a, const N: usize> {
    /// The guide, padded like the values.
    guide: [&'a [f32]; N],
    values: [&'a [f32]; N],
    z: [&'a [f32]; N],
    inv_sigma: &'a [f32],
    rings: Vec<Vec<Offset>>,
    width: usize,
    height: usize,
    pad: usize,
    stride: usize,
    /// Rings always taken (the initial window's radius).
    r0: usize,
    n_eff: f32,
    inv_t: f32,
}

/// Filters row `y` into `out` (one row per plane; each value `finish`ed) and writes
/// 255 into `noisy` where the centre's own weight is below 0.5, `L` pixels at a time.
#[allow(clippy::needless_range_loop)]
#[inline(always)]
fn filter_row<const N: usize, const L: usize, F: Fn(f32) -> f32>(
    p: &PassPlanes<N>,
    y: usize,
    out: &mut [&mut [f32]; N],
    mut noisy: Option<&mut [u8]>,
    finish: &F,
) {
    let (width, height, pad, stride) = (p.width, p.height, p.pad, p.stride);
    let radius = p.rings.len();
    let rows_inside = y >= radius && y + radius < height;
    for x in (0..width).step_by(L) {
        let n = L.min(width - x);
        let i = y * width + x;
        let inside = rows_inside && x >= radius && x + L + radius <= width;
        let index = (y + pad) * stride + x + pad;
        let g: [[f32; L]; N] = std::array::from_fn(|c| load(p.guide[c], index));
        let inv_sigma = load_part(p.inv_sigma, i, n);
        // the centre, with its own membership in "clean"
        let mut s = Sums::<N, L> {
            w: [0.0; L],
            w2: [0.0; L],
            acc: [[0.0; L]; N],
        };
        let zc: [[f32; L]; N] = std::array::from_fn(|c| load_part(p.z[c], i, n));
        let pc: [[f32; L]; N] = std::array::from_fn(|c| load(p.values[c], index));
        for k in 0..L {
            let mut d = 0f32;
            for c in 0..N {
                d += (zc[c][k] - g[c][k]).abs();
            }
            let w = exp_neg(d * inv_sigma[k] * p.inv_t);
            s.w[k] = w;
            s.w2[k] = w * w;
            for c in 0..N {
                s.acc[c][k] = w * pc[c][k];
            }
        }
        if let Some(noisy) = noisy.as_deref_mut() {
            for (k, m) in noisy[x..x + n].iter_mut().enumerate() {
                *m = if s.w[k] < 0.5 { 255 } else { 0 };
            }
        }
        let mut centre = Centre {
            g,
            inv_sigma,
            active: [1.0; L],
            x,
            y,
            index,
            planes: p,
        };
        for (ri, ring) in p.rings.iter().enumerate() {
            let growing = ri + 1 > p.r0;
            if growing {
                // grow only where the effective count is still too small
                for k in 0..L {
                    let grow = centre.active[k] > 0.0 && s.w[k] * s.w[k] < p.n_eff * s.w2[k];
                    centre.active[k] = if grow { 1.0 } else { 0.0 };
                }
                if centre.active[..n].iter().all(|&a| a == 0.0) {
                    break;
                }
            }
            // the activity mask matters only once some centre of the group has stopped
            let masked = growing && centre.active[..n].contains(&0.0);
            // squared weights count only if the effective count is checked after this ring
            let squares = ri + 1 < p.rings.len() && p.rings.len() > p.r0;
            match (inside, masked, squares) {
                (true, false, false) => centre.ring::<false, false, false>(ring, &mut s),
                (true, false, true) => centre.ring::<false, false, true>(ring, &mut s),
                (true, true, false) => centre.ring::<false, true, false>(ring, &mut s),
                (true, true, true) => centre.ring::<false, true, true>(ring, &mut s),
                (false, false, false) => centre.ring::<true, false, false>(ring, &mut s),
                (false, false, true) => centre.ring::<true, false, true>(ring, &mut s),
                (false, true, false) => centre.ring::<true, true, false>(ring, &mut s),
                (false, true, true) => centre.ring::<true, true, true>(ring, &mut s),
            }
        }
        for (c, o) in out.iter_mut().enumerate() {
            for (k, o) in o[x..x + n].iter_mut().enumerate() {
                *o = finish(s.acc[c][k] / s.w[k]);
            }
        }
    }
}

/// The instruction sets [`filter_row`] is built for. Every pixel goes through the same
/// operations in the same order whatever the group width (no fused multiply-add), so the
/// output is bit for bit the same on all of them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Isa {
    /// 4 lanes: SSE2 on x86-64, NEON on AArch64, scalar elsewhere.
    Base,
    /// 8 lanes.
    #[cfg(target_arch = "x86_64")]
    Avx2,
    /// 16 lanes.
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Isa {
    /// The widest this CPU runs, capped by the environment variable `AWAM_MAX_ISA`
    /// (`base`, `avx2` or `avx512`; read once), for measuring the narrower builds on a wide
    /// machine. The output is the same whichever is used.
    fn detect() -> Isa {
        static CHOSEN: std::sync::OnceLock<Isa> = std::sync::OnceLock::new();
        *CHOSEN.get_or_init(|| {
            let cap = std::env::var("AWAM_MAX_ISA").unwrap_or_default();
            #[allow(unused_mut)]
            let mut isa = Isa::Base;
            #[cfg(target_arch = "x86_64")]
            {
                if cap != "base" && std::arch::is_x86_feature_detected!("avx2") {
                    isa = Isa::Avx2;
                }
                if cap != "base" && cap != "avx2" && std::arch::is_x86_feature_detected!("avx512f")
                {
                    isa = Isa::Avx512;
                }
            }
            let _ = cap;
            isa
        })
    }

    /// All those this CPU runs.
    #[cfg(test)]
    fn available() -> Vec<Isa> {
        let mut v = vec![Isa::Base];
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                v.push(Isa::Avx2);
            }
            if std::arch::is_x86_feature_detected!("avx512f") {
                v.push(Isa::Avx512);
            }
        }
        v
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn filter_row_avx2<const N: usize, F: Fn(f32) -> f32>(
    p: &PassPlanes<N>,
    y: usize,
    out: &mut [&mut [f32]; N],
    noisy: Option<&mut [u8]>,
    finish: &F,
) {
    filter_row::<N, 8, F>(p, y, out, noisy, finish);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn filter_row_avx512<const N: usize, F: Fn(f32) -> f32>(
    p: &PassPlanes<N>,
    y: usize,
    out: &mut [&mut [f32]; N],
    noisy: Option<&mut [u8]>,
    finish: &F,
) {
    filter_row::<N, 16, F>(p, y, out, noisy, finish);
}

/// [`filter_row`] built for `isa`.
// The crate's one `unsafe`: calling a function built for an instruction set.
#[allow(unsafe_code)]
fn filter_row_on<const N: usize, F: Fn(f32) -> f32>(
    isa: Isa,
    p: &PassPlanes<N>,
    y: usize,
    out: &mut [&mut [f32]; N],
    noisy: Option<&mut [u8]>,
    finish: &F,
) {
    match isa {
        Isa::Base => filter_row::<N, LANES, F>(p, y, out, noisy, finish),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => {
            debug_assert!(std::arch::is_x86_feature_detected!("avx2"));
            // SAFETY: `Isa::Avx2` is only made when the CPU reports AVX2 (`Isa::detect`,
            // `Isa::available`), the one feature `filter_row_avx2` is built for.
            unsafe { filter_row_avx2(p, y, out, noisy, finish) }
        }
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => {
            debug_assert!(std::arch::is_x86_feature_detected!("avx512f"));
            // SAFETY: `Isa::Avx512` is only made when the CPU reports AVX-512F, the one
            // feature `filter_row_avx512` is built for.
            unsafe { filter_row_avx512(p, y, out, noisy, finish) }
        }
    }
}

/// One filtering pass (the paper's steps 4–5 made fuzzy): every pixel becomes the weighted
/// mean of its window, with spatial weight β^(−d), photometric weight
/// exp(−(L1 guide distance) / (σ_I · noise)), and the centre's own weight
/// exp(−(L1 distance of its z to the guide) / (T · σ_I · noise)). The window starts at
/// `window` and grows ring by ring while (Σw)²/Σw² < `n_eff`, up to `max_window`.
/// Writes `finish` of each result into `out` (per plane, its rows) and, if given, the
/// noisy mask (centre weight below 0.5).
#[allow(clippy::too_many_arguments)]
fn pass<F: Fn(f32) -> f32 + Sync>(
    input: &PassInput,
    guide: &[Padded],
    window: usize,
    max_window: usize,
    p: &Params,
    out: Vec<Vec<&mut [f32]>>,
    noisy: Option<&mut [u8]>,
    finish: F,
) -> Result<()> {
    let isa = Isa::detect();
    match guide.len() {
        1 => pass_n::<1, F>(isa, input, guide, window, max_window, p, out, noisy, finish),
        2 => pass_n::<2, F>(isa, input, guide, window, max_window, p, out, noisy, finish),
        3 => pass_n::<3, F>(isa, input, guide, window, max_window, p, out, noisy, finish),
        4 => pass_n::<4, F>(isa, input, guide, window, max_window, p, out, noisy, finish),
        n => {
            return Err(crate::Error::Unsupported(format!(
                "the default mode takes 1 to 4 colour channels, not {n}"
            )))
        }
    }
    Ok(())
}

/// One row of every output plane, and of the noisy mask if there is one.
type OutputRow<'a, const N: usize> = ([&'a mut [f32]; N], Option<&'a mut [u8]>);

#[allow(clippy::too_many_arguments)]
fn pass_n<const N: usize, F: Fn(f32) -> f32 + Sync>(
    isa: Isa,
    input: &PassInput,
    guide: &[Padded],
    window: usize,
    max_window: usize,
    p: &Params,
    out: Vec<Vec<&mut [f32]>>,
    noisy: Option<&mut [u8]>,
    finish: F,
) {
    let (width, height) = (input.width, input.height);
    let (pad, stride) = (guide[0].pad, guide[0].stride);
    let radius = max_window / 2;
    debug_assert!(radius <= pad);
    debug_assert!(input
        .values
        .iter()
        .all(|v| v.stride == stride && v.pad == pad));
    let planes = PassPlanes::<N> {
        guide: std::array::from_fn(|c| guide[c].data.as_slice()),
        values: std::array::from_fn(|c| input.values[c].data.as_slice()),
        z: std::array::from_fn(|c| input.z[c].as_slice()),
        inv_sigma: input.inv_sigma,
        rings: rings(radius, p.beta, stride),
        width,
        height,
        pad,
        stride,
        r0: window / 2,
        n_eff: p.min_clean as f32,
        // T = 0 (never trust the centre) as the largest finite factor, not ∞, so that a
        // zero distance gives weight 1 rather than 0 · ∞
        // T = 0 (also written −0) never trusts the centre: the largest finite 1/T
        inv_t: if p.threshold > 0.0 {
            (1.0 / p.threshold).min(f64::from(f32::MAX)) as f32
        } else {
            f32::MAX
        },
    };
    // One entry per row: that row of every output plane and of the noisy mask.
    let mut planes_rows: Vec<std::vec::IntoIter<&mut [f32]>> =
        out.into_iter().map(Vec::into_iter).collect();
    let mut noisy_rows = noisy.map(|m| m.chunks_exact_mut(width));
    let rows: Vec<OutputRow<N>> = (0..height)
        .map(|_| {
            (
                std::array::from_fn(|c| planes_rows[c].next().expect("one row per plane")),
                noisy_rows.as_mut().and_then(Iterator::next),
            )
        })
        .collect();
    rows.into_par_iter()
        .enumerate()
        .for_each(|(y, (mut orow, noisy))| {
            filter_row_on(isa, &planes, y, &mut orow, noisy, &finish);
        });
}

/// |κ| below this is taken as the geometric mean (κ → 0): in f32, `u^(1/κ)` multiplies the
/// relative rounding error of `u = v^κ` by 1/κ, which is past 1% below 1e-5.
const KAPPA_ZERO: f64 = 1e-3;

/// `v^κ` (ln v for κ = 0), with the paper's clamping, for aggregation as a power mean;
/// held within [0, VALUE_MAX] so that the window sums stay finite.
fn to_power(v: f32, kappa: f64) -> f32 {
    if kappa == 1.0 {
        v
    } else if kappa.abs() < KAPPA_ZERO {
        v.max(1e-6).ln()
    } else if kappa < 0.0 {
        v.max(1e-6).powf(kappa as f32).min(VALUE_MAX)
    } else {
        v.max(0.0).powf(kappa as f32).min(VALUE_MAX)
    }
}

/// Inverse of [`to_power`], held within [0, VALUE_MAX] (the range of the values the mean
/// is taken of: a κ < 0 mean of values so large that their powers all underflowed to 0
/// is ∞ before the hold).
fn from_power(v: f32, kappa: f64) -> f32 {
    if kappa == 1.0 {
        v
    } else if kappa.abs() < KAPPA_ZERO {
        v.exp().min(VALUE_MAX)
    } else {
        v.max(0.0).powf((1.0 / kappa) as f32).min(VALUE_MAX)
    }
}

/// How far the change of one input sample can travel in the default mode, in pixels
/// (Chebyshev distance), as long as the image-wide statistics (the exposure and the noise
/// correlation, both made robust to a few samples) do not change: the firefly stage moves
/// pixels up to 3 away (a blob centre 2 away moves its 3×3 core); the noise level reads
/// second differences (1) averaged over 7×7 (3) of those, so up to 7; the first guide is a
/// 3×3 mean (4); the first pass (window 7) reads guide and values 3 away and its centre's
/// noise level, so its result moves up to max(7, 4 + 3) = 7; the second pass reads that
/// result `max_window / 2` away: 7 + 4 = 11 at the defaults (a 23×23 window).
pub fn influence_radius(p: &Params) -> usize {
    let noise = 3 + 1 + 3;
    let first = (noise).max(4 + FIRST_PASS_WINDOW.min(p.max_window) / 2);
    noise.max(first + p.max_window / 2)
}

/// Runs the default mode with `p` on every colour channel of `input` (alpha untouched).
pub fn denoise(input: &Image, p: &Params) -> Result<Denoised> {
    p.validate()?;
    let (w, h) = (input.width, input.height);
    let n = w * h;
    let nc = input.color.len();
    if !(1..=4).contains(&nc) {
        return Err(crate::Error::Unsupported(format!(
            "the default mode takes 1 to 4 colour channels, not {nc}"
        )));
    }
    let pad = p.max_window / 2;
    let kappa = p.kappa;
    // Linear values (PNG decoded, which can hold neither NaN nor negatives; EXR cleaned),
    // padded for the passes.
    let mut counts = Counts::default();
    let mut lin: Vec<Padded> = input
        .color
        .iter()
        .map(|plane| {
            // NaN, ±Inf and negative samples (which a decoded PNG cannot hold) cleaned
            let mut clean = Vec::new();
            let plane = if is_clean(plane) {
                plane
            } else {
                clean.resize(n, 0f32);
                counts += sanitize(plane, w, h, 3, &mut clean);
                &clean
            };
            match input.transfer {
                Transfer::Srgb255 => Padded::map(plane, w, h, pad, |v| {
                    crate::color::srgb_to_linear(v / 255.0)
                }),
                Transfer::Linear => Padded::map(plane, w, h, pad, |v| v),
            }
        })
        .collect();
    // Exposure: a power of two, so that the division is exact and 2^k·input gives the same
    // work bit for bit.
    let s = exposure_scale(&lin);
    let mut z: Vec<Vec<f32>> = Vec::with_capacity(nc);
    for plane in lin.iter_mut() {
        let mut zp = vec![0f32; n];
        plane
            .rows_mut()
            .into_par_iter()
            .zip(zp.par_chunks_exact_mut(w))
            .for_each(|(v, z)| {
                for (v, z) in v.iter_mut().zip(z) {
                    *v = (*v / s).min(VALUE_MAX);
                    *z = v.sqrt();
                }
            });
        z.push(zp);
    }
    let rho = noise_correlation(&z, w, h);
    // A wide pixel filter spreads fireflies into blobs: the blob test comes in with the
    // correlation, from none at BLOB_CORRELATION.0 to full at .1.
    let blob_w =
        ((rho - BLOB_CORRELATION.0) / (BLOB_CORRELATION.1 - BLOB_CORRELATION.0)).clamp(0.0, 1.0);
    let firefly_mask = replace_fireflies(&mut lin, &mut z, w, h, p.firefly_k as f32, blob_w);
    // ... and damps the stride-one differences the noise level is measured by.
    let gain =
        (1.0 + CORRELATION_GAIN.1 * (rho - CORRELATION_GAIN.0).max(0.0)).min(CORRELATION_GAIN.2);
    let inv_sigma = inverse_noise_sigma(&z, w, h, p.sigma_i as f32, gain);
    // the values the power mean aggregates: v^κ
    let mut values = lin;
    if kappa != 1.0 {
        for plane in values.iter_mut() {
            plane
                .rows_mut()
                .into_par_iter()
                .for_each(|r| r.iter_mut().for_each(|v| *v = to_power(*v, kappa)));
        }
    }
    let input_pass = PassInput {
        values: &values,
        z: &z,
        inv_sigma: &inv_sigma,
        width: w,
        height: h,
    };

    // pass 1: guide = 3x3 mean of z, fixed window; its result, back in z, is the guide of
    // pass 2
    let mut tmp = vec![0f32; n];
    let guide: Vec<Padded> = z
        .iter()
        .map(|plane| {
            let mut g = Padded::zeros(w, h, pad);
            box_mean_into(plane, w, h, 1, &mut tmp, g.rows_mut(), |v| v);
            g
        })
        .collect();
    drop(tmp);
    let first = FIRST_PASS_WINDOW.min(p.max_window);
    let mut second: Vec<Padded> = (0..nc).map(|_| Padded::zeros(w, h, pad)).collect();
    pass(
        &input_pass,
        &guide,
        first,
        first,
        p,
        second.iter_mut().map(Padded::rows_mut).collect(),
        None,
        |v| from_power(v, kappa).max(0.0).sqrt(),
    )?;
    drop(guide);
    // pass 2: growing window; results back to linear, the exposure and the transfer
    let mut out: Vec<Vec<f32>> = vec![vec![0f32; n]; nc];
    let mut noisy_mask = vec![0u8; n];
    let srgb = input.transfer == Transfer::Srgb255;
    pass(
        &input_pass,
        &second,
        p.window,
        p.max_window,
        p,
        out.iter_mut()
            .map(|o| o.chunks_exact_mut(w).collect())
            .collect(),
        Some(&mut noisy_mask),
        |v| {
            // a weighted mean of samples ≤ f32::MAX: only rounding can take it past that
            let v = from_power(v, kappa) * s;
            let v = if v > f32::MAX { f32::MAX } else { v };
            if srgb {
                255.0 * crate::color::linear_to_srgb(v)
            } else {
                v
            }
        },
    )?;

    let report = Report::from_masks(w, h, &noisy_mask, &firefly_mask, counts);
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A seeded image of `nc` planes: a smooth gradient, noise, and some bright outliers.
    fn planes(width: usize, height: usize, nc: usize, seed: u64) -> Vec<Vec<f32>> {
        let mut state = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        (0..nc)
            .map(|c| {
                (0..width * height)
                    .map(|i| {
                        let (x, y) = ((i % width) as f32, (i / width) as f32);
                        let base = 0.2 + 0.1 * c as f32 + 0.01 * x + 0.005 * y;
                        let v = base * (0.5 + next());
                        if next() < 0.01 {
                            v * 30.0
                        } else {
                            v
                        }
                    })
                    .collect()
            })
            .collect()
    }

    /// The slow twin of a pass: each pixel on its own, windows cut to the image, f64 sums
    /// and the standard library's `exp`.
    fn pass_reference(
        values: &[Vec<f32>],
        z: &[Vec<f32>],
        guide: &[Vec<f32>],
        inv_sigma: &[f32],
        (width, height): (usize, usize),
        (window, max_window): (usize, usize),
        p: &Params,
    ) -> (Vec<Vec<f32>>, Vec<f32>) {
        let nc = values.len();
        let mut out = vec![vec![0f32; width * height]; nc];
        let mut centre = vec![0f32; width * height];
        for y in 0..height {
            for x in 0..width {
                let i = y * width + x;
                let dist = |j: usize| -> f64 {
                    (0..nc)
                        .map(|c| f64::from((guide[c][j] - guide[c][i]).abs()))
                        .sum()
                };
                let dz: f64 = (0..nc)
                    .map(|c| f64::from((z[c][i] - guide[c][i]).abs()))
                    .sum();
                let s = f64::from(inv_sigma[i]);
                let wc = (-dz * s / p.threshold).exp();
                centre[i] = wc as f32;
                let (mut w, mut w2) = (wc, wc * wc);
                let mut acc: Vec<f64> = (0..nc).map(|c| wc * f64::from(values[c][i])).collect();
                for r in 1..=(max_window / 2) as isize {
                    if r > (window / 2) as isize && w * w >= p.min_clean as f64 * w2 {
                        break;
                    }
                    for dy in -r..=r {
                        for dx in -r..=r {
                            let (ny, nx) = (y as isize + dy, x as isize + dx);
                            if dy.abs().max(dx.abs()) != r
                                || ny < 0
                                || nx < 0
                                || ny >= height as isize
                                || nx >= width as isize
                            {
                                continue;
                            }
                            let j = ny as usize * width + nx as usize;
                            let d = ((dy * dy + dx * dx) as f64).sqrt();
                            let wn = p.beta.powf(-d) * (-dist(j) * s).exp();
                            w += wn;
                            w2 += wn * wn;
                            for c in 0..nc {
                                acc[c] += wn * f64::from(values[c][j]);
                            }
                        }
                    }
                }
                for c in 0..nc {
                    out[c][i] = (acc[c] / w) as f32;
                }
            }
        }
        (out, centre)
    }

    /// Runs a pass on `isa`, returning the planes (unfinished) and the noisy mask.
    #[allow(clippy::too_many_arguments)]
    fn run_pass(
        isa: Isa,
        values: &[Vec<f32>],
        z: &[Vec<f32>],
        guide: &[Vec<f32>],
        inv_sigma: &[f32],
        (width, height): (usize, usize),
        (window, max_window): (usize, usize),
        p: &Params,
    ) -> (Vec<Vec<f32>>, Vec<u8>) {
        let pad = max_window / 2;
        let values: Vec<Padded> = values
            .iter()
            .map(|v| Padded::map(v, width, height, pad, |v| v))
            .collect();
        let guide: Vec<Padded> = guide
            .iter()
            .map(|v| Padded::map(v, width, height, pad, |v| v))
            .collect();
        let input = PassInput {
            values: &values,
            z,
            inv_sigma,
            width,
            height,
        };
        let mut out = vec![vec![0f32; width * height]; 3];
        let mut noisy = vec![0u8; width * height];
        pass_n::<3, _>(
            isa,
            &input,
            &guide,
            window,
            max_window,
            p,
            out.iter_mut()
                .map(|o| o.chunks_exact_mut(width).collect())
                .collect(),
            Some(&mut noisy),
            |v| v,
        );
        (out, noisy)
    }

    #[test]
    fn pass_matches_slow_twin_on_every_instruction_set() {
        for (seed, (width, height), (window, max_window), n_eff) in [
            (1, (37, 23), (5, 9), 48),
            (2, (20, 31), (3, 7), 6),
            (3, (5, 4), (3, 9), 20),
            (4, (64, 17), (5, 5), 48),
        ] {
            let p = Params {
                min_clean: n_eff,
                ..Params::DEFAULT
            };
            let values = planes(width, height, 3, seed);
            let z: Vec<Vec<f32>> = values
                .iter()
                .map(|v| v.iter().map(|v| v.sqrt()).collect())
                .collect();
            let guide = planes(width, height, 3, seed + 100);
            let inv_sigma: Vec<f32> = planes(width, height, 1, seed + 200)[0]
                .iter()
                .map(|v| 1.0 + 4.0 * v.min(1.0))
                .collect();
            let size = (width, height);
            let win = (window, max_window);
            let (want, centre) = pass_reference(&values, &z, &guide, &inv_sigma, size, win, &p);
            let base = run_pass(Isa::Base, &values, &z, &guide, &inv_sigma, size, win, &p);
            for (c, (got, want)) in base.0.iter().zip(&want).enumerate() {
                for (i, (g, w)) in got.iter().zip(want).enumerate() {
                    assert!(
                        (g - w).abs() <= 1e-4 * w.abs().max(1e-3),
                        "seed {seed} plane {c} pixel {i}: {g} against {w}"
                    );
                }
            }
            for (i, (&m, &c)) in base.1.iter().zip(&centre).enumerate() {
                if (c - 0.5).abs() > 1e-4 {
                    assert_eq!(
                        m == 255,
                        c < 0.5,
                        "seed {seed} pixel {i}: centre weight {c}"
                    );
                }
            }
            for isa in Isa::available() {
                let got = run_pass(isa, &values, &z, &guide, &inv_sigma, size, win, &p);
                let bits = |v: &[Vec<f32>]| -> Vec<u32> {
                    v.iter().flatten().map(|v| v.to_bits()).collect()
                };
                assert_eq!(bits(&got.0), bits(&base.0), "{isa:?}, seed {seed}");
                assert_eq!(got.1, base.1, "{isa:?}, seed {seed}");
            }
        }
    }

    #[test]
    fn firefly_score_matches_its_definition() {
        let mut v = planes(9, 9, 1, 7).remove(0);
        v[40] = 50.0;
        for i in 0..v.len() - 8 {
            let c = v[(i + 4) % v.len()];
            let nb: [f32; 8] = v[i..i + 8].try_into().unwrap();
            let mut s = nb;
            s.sort_by(f32::total_cmp);
            let med = 0.5 * (s[3] + s[4]);
            let mut dev: Vec<f32> = s.iter().map(|a| (a - med).abs()).collect();
            dev.sort_by(f32::total_cmp);
            let mad = 0.5 * (dev[3] + dev[4]);
            let mut dist: Vec<f32> = nb.iter().map(|n| (c - n).abs()).collect();
            dist.sort_by(f32::total_cmp);
            let spread = (1.4826 * mad).max(FIREFLY_RELATIVE_SPREAD * c) + NOISE_FLOOR;
            let want = if c > med { dist[1] / spread } else { 0.0 };
            assert_eq!(firefly_score(c, nb), want, "window at {i}");
        }
    }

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
        assert!(rb > BLOB_CORRELATION.1, "filtered noise: {rb}");
        assert_eq!(noise_correlation(&white, 4, 4), 1.0);
    }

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
