//! The render passes as feature planes of the second filtering pass (docs/algorithm.md
//! section 4): albedo held to [0, 1], normals made unit length, each divided by a scale, so
//! that a neighbour's weight falls with its feature distance from the centre; and the
//! settings of that pass's albedo regression (4.3).
//!
//! The scale grows with the frame's noise: at low sample counts the passes are as noisy as
//! the beauty (they come from the same few samples), so they may only separate what
//! differs clearly; at high counts they are clean and keep fine texture apart.

use super::pass::Regression;
use super::planes::Padded;
use super::wide::{
    Demodulation, Guard, Wide, ALBEDO_TOLERANCE, DEMODULATED_ALBEDO_TOLERANCE, NORMAL_TOLERANCE,
};
use crate::guides::Guides;
use rayon::prelude::*;
use std::borrow::Cow;

/// The albedo's scale is this many times the frame's median noise level (in z units, about
/// 0.34 at 2 spp and 0.08 at 32 spp on the box-filtered checker fixture). It is loose
/// (twice what was best before the albedo regression of the second pass): the weights need
/// only keep clearly different materials apart, the regression brings back the texture
/// they average over.
const ALBEDO_PER_NOISE: f32 = 9.0;
/// The albedo's scale is at least this (reflectance, summed over the three channels).
const ALBEDO_MIN: f32 = 0.8;
/// ... and at most this.
const ALBEDO_MAX: f32 = 4.0;
/// The albedo regression's ridge, in squared reflectance: a window whose albedo varies by
/// much less than √ of it (0.03) is too flat for a slope.
const REGRESSION_RIDGE: f32 = 1e-3;
/// The centre's albedo in the regression is blended towards its first ring's mean by
/// `BLEND_SLOPE · (noise − BLEND_START)`, held to [0, BLEND_MAX]: at 2–4 spp one pixel's
/// albedo is as noisy as its colour (glass, metal, edges), and reading the fit at it would
/// copy that noise into the output. Chosen on the two fixtures with passes (+0.3 to +0.5 dB
/// at 2 spp; from 8 spp the blend is at most 0.06); the maximum raised from 0.5 to 0.7 with
/// the looser colour term of [`LOOSEN_START`] (+0.1 to +0.2 dB at 2 spp on the 256×192
/// fixtures, measured before the gate of [`LOOSEN_SPREAD`]).
const BLEND_START: f32 = 0.2;
/// See [`BLEND_START`].
const BLEND_SLOPE: f32 = 5.0;
/// See [`BLEND_START`].
const BLEND_MAX: f32 = 0.7;
/// The strength of the non-local means that give the albedo the regression reads its fit
/// at ([`super::albedo`]) is this many times the frame's median noise level: patches
/// whose mean L1 distance (over the three channels) is that much apart weigh e times less.
/// 0.4 and 0.5 gain more on the 960×540 room and the checker but lose up to 0.27 dB on
/// the pixel-scale brick of the 256×192 room at 16–32 spp and up to 0.11 dB on the
/// 160×120 Blender shot frames; 0.3 gains on all of them but the two rooms at 32 spp
/// (docs 4.3).
const TARGET_PER_NOISE: f32 = 0.3;
/// The normals' scale (L1 distance of unit vectors): loose, since normals change smoothly
/// over curved surfaces, which the passes should still average across.
const NORMAL_SCALE: f32 = 1.0;

/// The feature planes of one frame, ready for the passes.
pub(crate) struct Features {
    /// Albedo (3 planes, if given) then normals (3, if given), each divided by its scale,
    /// padded like the values.
    pub(crate) planes: Vec<Padded>,
    /// Albedo samples that were outside [0, 1] (or not finite).
    pub(crate) albedo_clamped: usize,
    /// The albedo the regression reads its fit at (3 planes, unpadded, divided by the
    /// albedo's scale, 4.3), if it makes one.
    pub(crate) target: Vec<Vec<f32>>,
    /// The albedo's scale, if there is an albedo.
    albedo_scale: Option<f32>,
    /// The frame's median noise level the scales follow.
    noise: f32,
    /// Whether the albedo carries information (4.4): the wide pass needs it.
    albedo_carries: bool,
}

impl Features {
    /// No feature planes.
    pub(crate) fn none() -> Features {
        Features {
            planes: Vec::new(),
            albedo_clamped: 0,
            target: Vec::new(),
            albedo_scale: None,
            noise: 0.0,
            albedo_carries: false,
        }
    }

    /// The feature planes of `guides` for a `width × height` frame of `channels` colour
    /// channels with a border of `pad`, whose median noise level (in z units) is `noise`;
    /// whether the albedo carries information is `carries` if given (a band of a frame
    /// takes the whole frame's, [`carries`]), else found from its `spread`. Guides that
    /// are its own to let go it lets go as it goes: the albedo once its planes are made,
    /// before the normal's are (a frame's planes less at the peak with both passes).
    pub(crate) fn new(
        guides: Cow<Guides>,
        (width, height, channels): (usize, usize, usize),
        pad: usize,
        noise: f32,
        spread: Option<&[f32]>,
        carries: Option<bool>,
    ) -> Features {
        let mut planes = Vec::new();
        let mut target = Vec::new();
        let mut albedo_clamped = 0;
        let mut albedo_scale = None;
        if let Some(albedo) = &guides.albedo {
            albedo_clamped = clamped(albedo);
            let scale = (ALBEDO_PER_NOISE * noise).clamp(ALBEDO_MIN, ALBEDO_MAX);
            albedo_scale = Some(scale);
            let inv = 1.0 / scale;
            // the regression's (an RGB beauty's, fitted channel by channel) reading point,
            // first: the filter's own planes go before the feature planes are made
            if channels == 3 && albedo.len() == 3 {
                let h = TARGET_PER_NOISE * noise;
                // a frame without noise (or a level that is not a number) reads the fit at
                // the albedo itself
                target = if h > 0.0 {
                    super::albedo::nl_means(albedo, width, height, h, inv)
                } else {
                    albedo
                        .iter()
                        .map(|p| p.par_iter().map(|&v| inv * unit_albedo(v)).collect())
                        .collect()
                };
            }
            planes.extend(
                albedo
                    .iter()
                    .map(|p| Padded::map(p, width, height, pad, |v| inv * unit_albedo(v))),
            );
        }
        let mut guides = guides;
        if let Cow::Owned(given) = &mut guides {
            given.albedo = None;
        }
        if let Some(normal) = &guides.normal {
            planes.extend(unit_normals(
                normal,
                (width, height),
                pad,
                1.0 / NORMAL_SCALE,
            ));
        }
        // an albedo carries information if its spread reaches the loosening's full
        // strength somewhere: on at least one pixel in WIDE_CARRIES (a pass of one value
        // everywhere, a placeholder, reaches it nowhere)
        let albedo_carries = spread
            .is_some_and(|s| carries.unwrap_or_else(|| self::carries(edge_pixels(s), s.len())));
        Features {
            planes,
            albedo_clamped,
            target,
            albedo_scale,
            noise,
            albedo_carries,
        }
    }

    /// What the wide pass (4.4) reads of the passes for a beauty of `channels` colour
    /// channels: every feature plane as a guard, with the factor that takes its distance to
    /// the wide pass's units, and for an RGB beauty the filtered albedo its values are
    /// divided by; none (no wide pass) unless the frame has an albedo that carries
    /// information.
    pub(crate) fn wide(&self, channels: usize) -> Option<Wide<'_>> {
        let scale = self.albedo_scale.filter(|_| self.albedo_carries)?;
        let demodulate = self.demodulation(channels);
        // a demodulated frame has its texture divided out: the albedo need only keep
        // materials apart
        let albedo_tolerance = if demodulate.is_some() {
            DEMODULATED_ALBEDO_TOLERANCE
        } else {
            ALBEDO_TOLERANCE
        };
        let guards = self
            .planes
            .iter()
            .enumerate()
            .map(|(k, plane)| Guard {
                plane,
                inv_tolerance: if k < 3 {
                    scale / albedo_tolerance
                } else {
                    NORMAL_SCALE / NORMAL_TOLERANCE
                },
            })
            .collect();
        Some(Wide { guards, demodulate })
    }

    /// The filtered albedo the wide pass's values are divided by ([`Features::wide`]): for
    /// an RGB beauty (`channels`) with an albedo that carries information. It reads the
    /// albedo the regression reads its fit at, not the feature planes.
    pub(crate) fn demodulation(&self, channels: usize) -> Option<Demodulation<'_>> {
        let scale = self.albedo_scale.filter(|_| self.albedo_carries)?;
        // the regression's reading point is the filtered albedo, made for an RGB beauty
        (channels == 3 && self.target.len() == 3).then(|| Demodulation {
            albedo: &self.target[..],
            scale,
        })
    }

    /// Whether the frame has an albedo that carries information (its spread reaches the
    /// loosening's full strength on enough pixels): then it guards texture, and the wide
    /// pass runs.
    pub(crate) fn carries_albedo(&self) -> bool {
        self.albedo_carries
    }

    /// How many of the planes are the albedo's (3 or 0).
    pub(crate) fn albedo_planes(&self) -> usize {
        if self.albedo_scale.is_some() {
            3
        } else {
            0
        }
    }

    /// The factor that takes `other`'s albedo planes into this frame's units (1 if either
    /// has none).
    pub(crate) fn albedo_ratio(&self, other: &Features) -> f32 {
        match (self.albedo_scale, other.albedo_scale) {
            (Some(mine), Some(theirs)) => theirs / mine,
            _ => 1.0,
        }
    }

    /// The albedo regression of the second pass, for a beauty of `channels` colour
    /// channels: with an albedo and an RGB beauty (each colour channel is fitted against
    /// its own albedo channel), else none.
    pub(crate) fn regression(&self, channels: usize) -> Option<Regression> {
        let scale = self.albedo_scale?;
        (channels == 3).then(|| Regression {
            // the planes hold albedo / scale
            ridge: REGRESSION_RIDGE / (scale * scale),
            blend: (BLEND_SLOPE * (self.noise - BLEND_START)).clamp(0.0, BLEND_MAX),
        })
    }
}

/// An albedo sample as the passes read it: NaN to 0, the rest held to [0, 1].
pub(crate) fn unit_albedo(v: f32) -> f32 {
    if v >= 0.0 {
        v.min(1.0)
    } else {
        0.0
    }
}

/// Normals of unit length, times `scale`, padded by `pad`; a zero, non-finite or vanishing
/// vector (a miss) becomes 0.
fn unit_normals(
    normal: &[Vec<f32>],
    (width, height): (usize, usize),
    pad: usize,
    scale: f32,
) -> [Padded; 3] {
    let mut out = [(); 3].map(|_| Padded::zeros(width, height, pad));
    let [x, y, z] = &mut out;
    x.rows_mut()
        .into_par_iter()
        .zip(y.rows_mut())
        .zip(z.rows_mut())
        .enumerate()
        .for_each(|(row, ((x, y), z))| {
            for col in 0..width {
                let i = row * width + col;
                let v = [normal[0][i], normal[1][i], normal[2][i]];
                let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                if len.is_finite() && len > 1e-6 {
                    x[col] = v[0] / len * scale;
                    y[col] = v[1] / len * scale;
                    z[col] = v[2] / len * scale;
                }
            }
        });
    out
}

/// The median noise level is a multiple of 1/this: a few changed samples move the median
/// by a few ranks, which changes the rounded value only if it lies very near a step, so
/// the passes' scales keep the locality of docs/algorithm.md 3.7 (as the noise
/// correlation's rounding does).
const NOISE_STEPS: f32 = 256.0;

/// The median noise level of a frame, in z units, from the passes' `1 / (σ_I · level)`,
/// rounded to a multiple of 1/[`NOISE_STEPS`].
pub(crate) fn median_noise(inv_sigma: &[f32], sigma_i: f32) -> f32 {
    let levels: Vec<f32> = inv_sigma.par_iter().map(|v| 1.0 / (v * sigma_i)).collect();
    if levels.is_empty() {
        return 0.0;
    }
    let m = super::sort::nth_smallest(&levels, levels.len() / 2);
    (m * NOISE_STEPS).round() / NOISE_STEPS
}

/// With an albedo, σ_I is multiplied by `1 + LOOSEN_SLOPE · (noise − LOOSEN_START)`, held to
/// [1, LOOSEN_MAX]: the albedo guards texture edges better than the noisy colour can (and
/// the second pass's albedo regression restores the texture both passes average over), so
/// the colour term may let more neighbours in. Chosen on the three fixtures with passes:
/// the multiplier is 2.5 (its maximum) at 2–4 spp, 2.1–2.5 at 8 spp, 1.2–2.4 at 16 spp
/// and 1 at 32 spp (except on the 256×192 room, 2.15, whose level pixel-scale texture
/// raises). Starting at 0.17 with slope 8, as before, is 0.2–0.75 dB worse at 8 spp and
/// up to 0.33 dB at 16 spp (both with the gate of [`LOOSEN_SPREAD`]).
const LOOSEN_START: f32 = 0.08;
/// See [`LOOSEN_START`].
const LOOSEN_SLOPE: f32 = 12.0;
/// See [`LOOSEN_START`].
const LOOSEN_MAX: f32 = 2.5;

/// A pixel's level is loosened to at most `LOOSEN_CAP · m · noise` (see [`loosen`]): 1.5
/// keeps a 2×2 light at 20× its background within 10% of its energy at 2–8 spp; 2 let one
/// at 50× lose 14% at 2 spp, where the multiplier is at its maximum. Against no cap, on the
/// fixtures with passes, it cost up to 0.2 dB on the checker and room_hd and gained up to
/// 0.2 dB on the room (measured before the gate of [`LOOSEN_SPREAD`]).
const LOOSEN_CAP: f32 = 1.5;

/// A pixel is loosened fully where some albedo channel spans at least this much over the
/// second pass's window ([`albedo_spread`]), in proportion below it, and not at all where
/// the albedo is flat: only an albedo edge can guard what the looser colour term lets in.
/// With a constant albedo (a pass that carries nothing) the loosening everywhere cost up to
/// 1.9 dB against no passes at all; gated, a constant albedo scores −0.06 to +0.12 dB
/// against no passes. On the fixtures the gate costs up to 0.3 dB at 2 spp (their flat
/// walls gained from the loosening) and up to 0.2 dB at 8 spp.
const LOOSEN_SPREAD: f32 = 0.1;
/// The wide pass (4.4) runs if at least one pixel in this many has an albedo spread of
/// [`LOOSEN_SPREAD`] or more.
const WIDE_CARRIES: usize = 1000;

/// How many samples of the `albedo` planes lie outside [0, 1] (and are clamped).
pub(crate) fn clamped(albedo: &[Vec<f32>]) -> usize {
    albedo
        .par_iter()
        .map(|p| p.iter().filter(|v| !(0.0..=1.0).contains(*v)).count())
        .sum()
}

/// How many pixels of an albedo's `spread` ([`albedo_spread`]) reach the loosening's full
/// strength: summed over the bands of a frame, the whole frame's.
pub(crate) fn edge_pixels(spread: &[f32]) -> usize {
    spread.par_iter().filter(|&&v| v >= LOOSEN_SPREAD).count()
}

/// Whether an albedo carries information: its spread reaches the loosening's full strength
/// on `edges` of its `pixels`, at least one in [`WIDE_CARRIES`] (a pass of one value
/// everywhere, a placeholder, reaches it nowhere).
pub(crate) fn carries(edges: usize, pixels: usize) -> bool {
    edges * WIDE_CARRIES >= pixels && edges > 0
}

/// Divides the passes' `1 / (σ_I · level)` by a pixel's σ_I multiplier `mₚ = 1 + (m − 1) ·
/// min(1, spread / LOOSEN_SPREAD)`, `m` that of a frame of median noise level `noise`
/// ([`LOOSEN_START`]) and `spread` the pixel's [`albedo_spread`] ([`LOOSEN_SPREAD`]), but
/// never loosens a pixel's level past [`LOOSEN_CAP`]` · mₚ · noise`: a level well above the
/// frame's median is raised by structure the albedo does not guard (a small light or
/// highlight on a surface of one albedo raises all four second differences around it), and
/// loosening it there spread a 2×2 light into its surroundings (a quarter to a third of its
/// energy at 2 spp). So the level becomes `max(level, min(mₚ · level, LOOSEN_CAP · mₚ ·
/// noise))`.
pub(crate) fn loosen(inv_sigma: &mut [f32], noise: f32, sigma_i: f32, spread: &[f32]) {
    let m = (1.0 + LOOSEN_SLOPE * (noise - LOOSEN_START)).clamp(1.0, LOOSEN_MAX);
    inv_sigma.par_iter_mut().zip(spread).for_each(|(v, s)| {
        // the multiplier where the albedo varies by LOOSEN_SPREAD or more, 1 where flat
        let mp = 1.0 + (m - 1.0) * (s / LOOSEN_SPREAD).min(1.0);
        // 1 / (σ_I · the largest level loosening may reach)
        let at_cap = 1.0 / (sigma_i * LOOSEN_CAP * mp * noise);
        *v = v.min((*v / mp).max(at_cap));
    });
}

/// Per pixel, the largest range (max − min) of any albedo channel, each held to [0, 1]
/// (NaN to 0), over the `(2r + 1)²` window around it (cut at the image's border).
pub(crate) fn albedo_spread(
    albedo: &[Vec<f32>],
    width: usize,
    height: usize,
    r: usize,
) -> Vec<f32> {
    let mut out = vec![0f32; width * height];
    if out.is_empty() {
        return out;
    }
    // row by row, each with its own scratch: the minimum and maximum down the columns
    // over [y − r, y + r], then along the row over [x − r, x + r] (min and max are exact,
    // so the order gives the same values), with no frame-sized temporaries
    let scratch = || [(); 4].map(|_| vec![0f32; width]);
    out.par_chunks_mut(width).enumerate().for_each_init(
        scratch,
        |[col_lo, col_hi, lo, hi], (y, o)| {
            let rows = y.saturating_sub(r)..(y + r + 1).min(height);
            for a in albedo {
                let mut rows = rows.clone().map(|yy| &a[yy * width..(yy + 1) * width]);
                let first = rows.next().expect("the window holds row y");
                for ((l, h), &v) in col_lo.iter_mut().zip(col_hi.iter_mut()).zip(first) {
                    (*l, *h) = (spread_albedo(v), spread_albedo(v));
                }
                for row in rows {
                    for ((l, h), &v) in col_lo.iter_mut().zip(col_hi.iter_mut()).zip(row) {
                        let v = spread_albedo(v);
                        (*l, *h) = (lower(*l, v), higher(*h, v));
                    }
                }
                lo.copy_from_slice(col_lo);
                hi.copy_from_slice(col_hi);
                for k in 1..=r.min(width - 1) {
                    // the column k to the right, then the one k to the left
                    let right = col_lo[k..].iter().zip(&col_hi[k..]);
                    for ((l, h), (&a, &b)) in lo.iter_mut().zip(hi.iter_mut()).zip(right) {
                        (*l, *h) = (lower(*l, a), higher(*h, b));
                    }
                    let left = col_lo.iter().zip(col_hi.iter());
                    for ((l, h), (&a, &b)) in lo[k..].iter_mut().zip(&mut hi[k..]).zip(left) {
                        (*l, *h) = (lower(*l, a), higher(*h, b));
                    }
                }
                for ((o, &l), &h) in o.iter_mut().zip(lo.iter()).zip(hi.iter()) {
                    *o = higher(*o, h - l);
                }
            }
        },
    );
    out
}

/// [`unit_albedo`] for [`albedo_spread`], with −0 as +0 too (adding +0 changes only
/// that): the spread's minima and maxima then meet no NaN and no signed zero, so the plain
/// comparisons of [`lower`] and [`higher`], cheaper than `f32::min`'s handling of NaN,
/// give exactly the values `f32::min` and `max` would.
#[inline(always)]
fn spread_albedo(v: f32) -> f32 {
    unit_albedo(v) + 0.0
}

/// The smaller of two numbers that are not NaN.
#[inline(always)]
fn lower(a: f32, b: f32) -> f32 {
    if b < a {
        b
    } else {
        a
    }
}

/// The larger of two numbers that are not NaN.
#[inline(always)]
fn higher(a: f32, b: f32) -> f32 {
    if b > a {
        b
    } else {
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::default::testing::planes;

    #[test]
    fn albedo_spread_is_the_windows_largest_channel_range() {
        // several window sizes, and frames narrower and shorter than the window
        for (width, height, r) in [
            (23, 17, 3),
            (23, 17, 4),
            (5, 3, 4),
            (1, 9, 2),
            (40, 2, 0),
            (17, 11, 6),
        ] {
            spread_matches_its_twin(width, height, r);
        }
    }

    fn spread_matches_its_twin(width: usize, height: usize, r: usize) {
        let mut albedo = planes(width, height, 3, 5 + r as u64);
        let n = width * height;
        albedo[1][40 % n] = f32::NAN;
        albedo[2][100 % n] = 7.0;
        albedo[0][7 % n] = -1.0;
        albedo[2][3 % n] = -0.0;
        let spread = albedo_spread(&albedo, width, height, r);
        for y in 0..height {
            for x in 0..width {
                let mut best = 0f32;
                for a in &albedo {
                    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
                    for yy in y.saturating_sub(r)..(y + r + 1).min(height) {
                        for xx in x.saturating_sub(r)..(x + r + 1).min(width) {
                            let v = unit_albedo(a[yy * width + xx]);
                            lo = lo.min(v);
                            hi = hi.max(v);
                        }
                    }
                    best = best.max(hi - lo);
                }
                assert_eq!(
                    spread[y * width + x].to_bits(),
                    best.to_bits(),
                    "({x}, {y}) of {width}x{height}, r {r}"
                );
            }
        }
    }

    #[test]
    fn a_constant_albedo_has_no_spread() {
        assert!(
            albedo_spread(&[vec![0.5; 6], vec![0.5; 6], vec![0.5; 6]], 3, 2, 4)
                .iter()
                .all(|&s| s == 0.0)
        );
    }
}
