//! Fireflies (docs/algorithm.md 3.3): two tests on the luminance of the compressed values,
//! each a graded membership, and the replacement they drive.
//!
//! - A single firefly is judged leave-one-out against its eight neighbours
//!   ([`firefly_score`]): the firefly cannot inflate the spread it is judged by.
//! - A blob firefly, one bright sample that a pixel filter wider than a pixel spread over
//!   up to 3×3 pixels, is judged against the 16-pixel ring of its 5×5 window
//!   ([`blob_score`]); the noise correlation (3.2) says how much this test counts.

use super::noise::NOISE_FLOOR;
use super::planes::Padded;
use super::sort::{median_small, sort16, sort8, sorted_median};
use rayon::prelude::*;

/// The spread of the single-pixel test is at least this fraction of the centre's z value,
/// so that the edges of very bright objects (lights), where the MAD of a mostly dark
/// neighbourhood is tiny, do not count as fireflies.
pub(crate) const FIREFLY_RELATIVE_SPREAD: f32 = 0.15;
/// The blob test's spread is at least this fraction of the centre's z value.
pub(crate) const BLOB_RELATIVE_SPREAD: f32 = 0.05;
/// The factor that makes a median absolute deviation a standard deviation for Gaussian
/// noise (1 / Φ⁻¹(3/4)).
const MAD_TO_SIGMA: f32 = 1.4826;
/// A membership rises from 0 at a score of K to 1 at K · (1 + this): graded, so that a
/// pixel just past the threshold moves only a little, while a firefly 16 times its
/// neighbourhood and brighter is replaced fully at the default K.
const RAMP_WIDTH: f32 = 0.25;
/// The cheap blob candidate test asks for a margin of this times the one [`blob_score`]
/// needs to exceed K, so that it is a necessary condition despite rounding and the floor.
const CANDIDATE_SLACK: f32 = 0.9;

/// The membership in "firefly" of a pixel with `score` against threshold `k`.
#[inline(always)]
fn ramp(score: f32, k: f32) -> f32 {
    ((score - k) / (RAMP_WIDTH * k)).clamp(0.0, 1.0)
}

/// The firefly score of a centre `c` against its eight neighbours `v` (any order), both in
/// z: `r = d₂ / (max(1.4826 MAD, 0.15 c) + floor)`, where d₂ is the distance from c to the
/// second-nearest neighbour value and MAD the neighbours' median absolute deviation, for a
/// centre above the neighbours' median (else 0). Leave-one-out, so that the firefly does
/// not inflate the spread it is judged by; the relative floor keeps the edges of very
/// bright objects (lights), where the MAD of a mostly dark neighbourhood is tiny, from
/// counting as fireflies.
#[inline(always)]
pub(crate) fn firefly_score(c: f32, mut v: [f32; 8]) -> f32 {
    sort8(&mut v);
    let med = 0.5 * (v[3] + v[4]);
    let mut d = v.map(|a| (a - med).abs());
    sort8(&mut d);
    let mad = 0.5 * (d[3] + d[4]);
    let spread = (MAD_TO_SIGMA * mad).max(FIREFLY_RELATIVE_SPREAD * c) + NOISE_FLOOR;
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
pub(crate) const LUM_PAD: usize = 2;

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
pub(crate) const RING2: [(isize, isize); 16] = [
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

/// The score of a blob firefly: a local maximum `c` of the luminance whose 3×3 core stands
/// out from the 16-pixel ring around it, `(c − q) / (max(1.4826 MAD, 0.05 c) + floor)` with q the
/// ring's second-largest value (so that one bright ring pixel, another firefly, does not
/// vouch for it, while an edge or a line through the window, which crosses the ring at
/// least twice, does). A reconstruction filter wider than a pixel (Gaussian,
/// Blackman-Harris) spreads one bright sample over up to 3×3 pixels, which the eight
/// neighbours of the leave-one-out test then vouch for; the ring does not.
pub(crate) fn blob_score(c: f32, mut ring: [f32; 16]) -> f32 {
    sort16(&mut ring);
    let q = ring[14];
    if c <= q {
        return 0.0;
    }
    let med = sorted_median(&ring);
    let mut dev = ring.map(|v| (v - med).abs());
    sort16(&mut dev);
    let spread = (MAD_TO_SIGMA * sorted_median(&dev)).max(BLOB_RELATIVE_SPREAD * c) + NOISE_FLOOR;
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
        *m = ramp(firefly_score(mid[x + 1], v), k);
    }
}

/// (dy, dx) of the eight neighbours of a pixel.
const RING1: [(isize, isize); 8] = [
    (-1, -1),
    (-1, 0),
    (-1, 1),
    (0, -1),
    (0, 1),
    (1, -1),
    (1, 0),
    (1, 1),
];

/// A brighter neighbour vouches for a pixel only if the pixel's z is at least this
/// fraction of the neighbour's (a quarter of its linear value): a sample that caught a
/// light at the light's edge stays a firefly.
const SLOPE_RATIO: f32 = 0.5;

/// Whether the pixel at column `x` of the middle row of `at` (the luminance at (dy, dx)
/// from it, for dy and dx from −2 to 2) has at least two neighbours brighter than itself
/// whose own [`firefly_score`] is at most `k`: the corner pixel of a bright rectangle
/// (a light), which its dark neighbours outnumber, has three; a firefly beside one other
/// firefly has one.
fn on_a_slope(at: &impl Fn(isize, isize, usize) -> f32, x: usize, k: f32) -> bool {
    let c = at(0, 0, x);
    let mut vouching = 0;
    for (dy, dx) in RING1 {
        let n = at(dy, dx, x);
        if n > c && c >= SLOPE_RATIO * n {
            let around = RING1.map(|(ey, ex)| at(dy + ey, dx + ex, x));
            if firefly_score(n, around) <= k {
                vouching += 1;
                if vouching == 2 {
                    return true;
                }
            }
        }
    }
    false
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
                // the luminance of rows y-2 … y+2
                for (r, out) in lum.chunks_exact_mut(stride).enumerate() {
                    luminance_row(z, width, height, y as isize + r as isize - 2, out);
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
                // A pixel with at least two brighter neighbours that are not fireflies
                // themselves lies on the slope of something bright (the corner of a light),
                // not apart from its neighbourhood.
                for (x, m) in member.iter_mut().enumerate() {
                    if *m > 0.0 && on_a_slope(&at, x, k) {
                        *m = 0.0;
                    }
                }
                // Blob centres: a cheap necessary condition first, over the row (a local
                // maximum whose ring has at most one value within CANDIDATE_SLACK ·
                // BLOB_RELATIVE_SPREAD · K · c of it), then the full score where it holds.
                let near = CANDIDATE_SLACK * BLOB_RELATIVE_SPREAD * k;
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
                        *b = ramp(blob_score(mid[x + 1], ring), k);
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
/// least 0.5) and, for each pixel of the mask in the order of their indices, its linear
/// values before the move.
pub(crate) fn replace_fireflies(
    lin: &mut [Padded],
    z: &mut [Vec<f32>],
    width: usize,
    height: usize,
    k: f32,
    blob_w: f32,
) -> (Vec<u8>, Vec<Spark>) {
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
    let mut sparks = Vec::new();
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
        // the values before, kept only for what the mask will hold
        let before: Option<Vec<f32>> =
            (m >= 0.5).then(|| lin.iter().map(|p| p.data[p.at(x, y)]).collect());
        let mut moved = false;
        for (c, v) in vals.into_iter().enumerate() {
            let idx = lin[c].at(x, y);
            moved |= v != lin[c].data[idx];
            lin[c].data[idx] = v;
            z[c][i] = v.sqrt();
        }
        if let (true, Some(before)) = (moved, before) {
            mask[i] = 255;
            sparks.push((i, before));
        }
        j = e;
    }
    (mask, sparks)
}

/// A pixel the firefly stage moved (its index in the frame) and its values before.
pub(crate) type Spark = (usize, Vec<f32>);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::default::testing::planes;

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

    /// Replaces fireflies in a grey frame of `rows` (one channel repeated three times) and
    /// returns its linear values afterwards.
    fn replaced(rows: &[&[f32]]) -> Vec<f32> {
        let (w, h) = (rows[0].len(), rows.len());
        let flat: Vec<f32> = rows.iter().flat_map(|r| r.iter().copied()).collect();
        let mut lin: Vec<Padded> = (0..3).map(|_| Padded::map(&flat, w, h, 2, |v| v)).collect();
        let mut z: Vec<Vec<f32>> = (0..3)
            .map(|_| flat.iter().map(|v| v.sqrt()).collect())
            .collect();
        let _ = replace_fireflies(&mut lin, &mut z, w, h, 4.0, 1.0);
        (0..w * h)
            .map(|i| lin[0].data[lin[0].at(i % w, i / w)])
            .collect()
    }

    #[test]
    fn a_lights_corners_stay_and_a_sample_that_caught_its_edge_goes() {
        // the top-left corner of a light as a Gaussian pixel filter leaves it (from a
        // Mitsuba render): the corner pixel, 8.4, is outnumbered by dark neighbours but
        // has three brighter ones that are part of the light
        let light: [&[f32]; 6] = [
            &[0.1, 0.1, 0.1, 0.1, 0.1, 0.1],
            &[0.1, 0.1, 0.1, 0.1, 0.1, 0.1],
            &[0.1, 0.1, 52.0, 52.0, 52.0, 52.0],
            &[0.1, 0.1, 30.0, 52.0, 52.0, 52.0],
            &[0.1, 0.1, 8.4, 18.0, 18.0, 18.0],
            &[0.1, 0.1, 0.1, 0.1, 0.1, 0.1],
        ];
        let out = replaced(&light);
        assert_eq!(out[4 * 6 + 2], 8.4, "the corner moved");
        // a sample that hit a light of 52 from beside it (a box-filtered render at
        // 16 spp): 2.8, a twentieth of its brighter neighbours, is noise
        let edge: [&[f32]; 6] = [
            &[0.1, 0.1, 0.1, 52.0, 52.0, 52.0],
            &[0.1, 0.1, 0.1, 52.0, 52.0, 52.0],
            &[0.1, 0.1, 2.8, 52.0, 52.0, 52.0],
            &[0.1, 0.1, 0.1, 20.0, 52.0, 52.0],
            &[0.1, 0.1, 0.1, 0.1, 0.1, 0.1],
            &[0.1, 0.1, 0.1, 0.1, 0.1, 0.1],
        ];
        let out = replaced(&edge);
        assert!(
            out[2 * 6 + 2] < 0.5,
            "the edge sample kept {}",
            out[2 * 6 + 2]
        );
        // and a lone firefly beside another is replaced as before
        let pair: [&[f32]; 5] = [
            &[0.1, 0.1, 0.1, 0.1, 0.1],
            &[0.1, 0.1, 0.1, 0.1, 0.1],
            &[0.1, 0.1, 9.0, 30.0, 0.1],
            &[0.1, 0.1, 0.1, 0.1, 0.1],
            &[0.1, 0.1, 0.1, 0.1, 0.1],
        ];
        let out = replaced(&pair);
        assert!(
            out[2 * 5 + 2] < 0.5 && out[2 * 5 + 3] < 0.5,
            "{:?}",
            &out[10..15]
        );
    }
}
