//! The working space of the default preset (docs/algorithm.md 3.1): the transforms into it,
//! and their inverses, together.
//!
//! Forward, in this order: the input's values to linear light (PNG through the sRGB curve;
//! non-finite and negative EXR samples cleaned), ÷ the exposure scale `s` (a power of two,
//! so exact), held at [`VALUE_MAX`]; then `z = √v` for detection and weights, and `v^κ` for
//! the power mean. Back: a pass's power mean `u` becomes `√(u^(1/κ))` for the next guide
//! ([`Working::to_z`]), or `u^(1/κ) · s` through the sRGB curve for the output
//! ([`Working::to_output`]).

use super::planes::Padded;
use crate::color::{linear_to_srgb, srgb_to_linear};
use crate::image::{Image, Transfer};
use crate::sanitize::{is_clean, sanitize, Counts};
use rayon::prelude::*;

/// The window side over which a non-finite sample is replaced by the median of the finite
/// ones (the paper preset's default window).
const SANITIZE_WINDOW: usize = 3;

/// The working space of one image.
#[derive(Clone)]
pub(crate) struct Working {
    /// The exposure scale: linear values are divided by it.
    scale: f32,
    /// The power mean's exponent κ.
    kappa: f64,
    /// Whether the input (and so the output) is sRGB-encoded on the 0–255 scale.
    srgb: bool,
}

/// An image in working space.
pub(crate) struct Entered {
    /// The linear values ÷ the exposure scale, padded for the filtering passes.
    pub(crate) linear: Vec<Padded>,
    /// `z = √v` of the same values, unpadded.
    pub(crate) z: Vec<Vec<f32>>,
    /// What input hygiene cleaned.
    pub(crate) counts: Counts,
}

/// An image's linear planes and its working space, not yet divided by the exposure:
/// [`Working::linear`], which [`Linear::enter`] takes into the working space.
pub(crate) struct Linear {
    space: Working,
    planes: Vec<Padded>,
    counts: Counts,
}

impl Linear {
    /// The planes ÷ the exposure scale, held at [`VALUE_MAX`], and their `z = √v`.
    pub(crate) fn enter(self) -> (Working, Entered) {
        self.enter_into(Vec::new())
    }

    /// [`Linear::enter`] with z made in `planes` (cleared), as far as there are planes
    /// given: those of an input let go, rather than new ones, which the C library would
    /// take from memory kept for the next, larger request (its threshold for mapping a
    /// request from the system rises with each mapped block freed), so the process peaked
    /// higher (93 against 84 MB at 1920×1080).
    pub(crate) fn enter_into(self, planes: Vec<Vec<f32>>) -> (Working, Entered) {
        let Linear {
            space,
            planes: mut lin,
            counts,
        } = self;
        let s = space.scale;
        let w = lin.first().map_or(0, |p| p.width);
        let n = lin.first().map_or(0, |p| p.width * p.height);
        let mut z: Vec<Vec<f32>> = Vec::with_capacity(lin.len());
        let mut given = planes.into_iter();
        for plane in lin.iter_mut() {
            let mut zp = given.next().unwrap_or_default();
            zp.clear();
            zp.resize(n, 0.0);
            plane
                .rows_mut()
                .into_par_iter()
                .zip(zp.par_chunks_exact_mut(w.max(1)))
                .for_each(|(v, z)| {
                    for (v, z) in v.iter_mut().zip(z) {
                        *v = (*v / s).min(VALUE_MAX);
                        *z = v.sqrt();
                    }
                });
            z.push(zp);
        }
        let entered = Entered {
            linear: lin,
            z,
            counts,
        };
        (space, entered)
    }
}

impl Working {
    /// Takes `input` into the working space, its planes padded by `pad` (`κ` kept for
    /// [`Working::to_power`] and the inverses), divided by the exposure `scale` if given (a
    /// band of a frame takes the whole frame's), else by `input`'s own.
    pub(crate) fn enter(
        input: &Image,
        pad: usize,
        kappa: f64,
        scale: Option<f32>,
    ) -> (Working, Entered) {
        Working::linear(input, pad, kappa, scale).enter()
    }

    /// The half of [`Working::enter`] that reads `input`: its linear planes and the
    /// working space. [`Linear::enter`] makes the rest from them alone, so that an input
    /// the caller may let go can go before the second half's planes are made.
    pub(crate) fn linear(input: &Image, pad: usize, kappa: f64, scale: Option<f32>) -> Linear {
        let (planes, counts) = linear_planes(input, pad);
        // Exposure: a power of two, so that the division is exact and 2^k·input gives the
        // same work bit for bit.
        let scale = scale.unwrap_or_else(|| exposure_scale(&planes));
        let space = Working {
            scale,
            kappa,
            srgb: input.transfer == Transfer::Srgb255,
        };
        Linear {
            space,
            planes,
            counts,
        }
    }

    /// The exposure scale linear values are divided by.
    pub(crate) fn scale(&self) -> f32 {
        self.scale
    }

    /// The power mean's exponent κ.
    pub(crate) fn kappa(&self) -> f64 {
        self.kappa
    }

    /// The values the power mean aggregates: `v^κ` of the linear planes, in place.
    pub(crate) fn to_power(&self, mut planes: Vec<Padded>) -> Vec<Padded> {
        let kappa = self.kappa;
        if kappa != 1.0 {
            for plane in planes.iter_mut() {
                plane
                    .rows_mut()
                    .into_par_iter()
                    .for_each(|r| r.iter_mut().for_each(|v| *v = to_power(*v, kappa)));
            }
        }
        planes
    }

    /// A power mean back to `z`: the first pass's result as the second pass's guide.
    #[inline(always)]
    pub(crate) fn to_z(&self, u: f32) -> f32 {
        from_power(u, self.kappa).max(0.0).sqrt()
    }

    /// A power mean back to the input's values: linear, × the exposure scale, through the
    /// sRGB curve for sRGB input.
    #[inline(always)]
    pub(crate) fn to_output(&self, u: f32) -> f32 {
        self.linear_to_output(self.to_linear(u))
    }

    /// A power mean back to a linear working value.
    #[inline(always)]
    pub(crate) fn to_linear(&self, u: f32) -> f32 {
        from_power(u, self.kappa)
    }

    /// A linear working value back to the input's values: × the exposure scale, through
    /// the sRGB curve for sRGB input.
    #[inline(always)]
    pub(crate) fn linear_to_output(&self, v: f32) -> f32 {
        // a weighted mean of samples ≤ f32::MAX: only rounding can take it past that
        let v = v * self.scale;
        let v = if v > f32::MAX { f32::MAX } else { v };
        if self.srgb {
            srgb_255(v)
        } else {
            v
        }
    }
}

/// The linear values of `input`'s colour planes (PNG decoded, which can hold neither NaN
/// nor negatives; EXR cleaned by [`sanitize`]), padded by `pad`, with what the cleaning
/// changed.
pub(crate) fn linear_planes(input: &Image, pad: usize) -> (Vec<Padded>, Counts) {
    let (w, h) = (input.width, input.height);
    let n = w * h;
    let mut counts = Counts::default();
    let lin = input
        .color
        .iter()
        .map(|plane| {
            let mut clean = Vec::new();
            let plane = if is_clean(plane) {
                plane
            } else {
                clean.resize(n, 0f32);
                counts += sanitize(plane, w, h, SANITIZE_WINDOW, &mut clean);
                &clean
            };
            match input.transfer {
                Transfer::Srgb255 => Padded::map(plane, w, h, pad, |v| srgb_to_linear(v / 255.0)),
                Transfer::Linear => Padded::map(plane, w, h, pad, |v| v),
            }
        })
        .collect();
    (lin, counts)
}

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
pub(crate) fn exposure_scale(planes: &[Padded]) -> f32 {
    let rows: Vec<&[f32]> = planes.iter().flat_map(|p| p.rows()).collect();
    scale_of(&exposure_histogram(&rows))
}

/// How many positive samples of `rows` fall in each of the 256 values of the f32 exponent
/// field: [`exposure_scale`]'s histogram, which adds up over the bands of a frame.
pub(crate) fn exposure_histogram(rows: &[&[f32]]) -> [u64; 256] {
    rows.par_iter()
        .fold(
            || [0u64; 256],
            |mut h, row| {
                for &v in row.iter() {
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
        )
}

/// [`exposure_scale`] from its histogram ([`exposure_histogram`]).
pub(crate) fn scale_of(hist: &[u64; 256]) -> f32 {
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
/// sums over a 255×255 window (below 2^126) and the squared differences of z = √v in the
/// noise estimate (below 2^112) stay finite f32: a sample 10^33 times the image's median
/// level is treated as that bright.
pub(crate) const VALUE_MAX: f32 = 1.298_074_2e33;

/// |κ| below this is taken as the geometric mean (κ → 0): in f32, `u^(1/κ)` multiplies the
/// relative rounding error of `u = v^κ` by 1/κ, which is past 1% below 1e-5.
const KAPPA_ZERO: f64 = 1e-3;

/// `v^κ` (ln v for κ = 0), with the paper's clamping, for aggregation as a power mean;
/// held within [0, VALUE_MAX] so that the window sums stay finite.
pub(crate) fn to_power(v: f32, kappa: f64) -> f32 {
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
#[inline(always)]
pub(crate) fn from_power(v: f32, kappa: f64) -> f32 {
    if kappa == 1.0 {
        v
    } else {
        from_other_power(v, kappa)
    }
}

/// [`from_power`] for κ ≠ 1, out of line: inlined, its `exp` and `powf` were computed for
/// every value and then discarded at κ = 1 (the compiler may evaluate both sides of a
/// branch of pure arithmetic), a tenth of the default preset's time at 1920×1080.
#[inline(never)]
fn from_other_power(v: f32, kappa: f64) -> f32 {
    if kappa.abs() < KAPPA_ZERO {
        v.exp().min(VALUE_MAX)
    } else {
        v.max(0.0).powf((1.0 / kappa) as f32).min(VALUE_MAX)
    }
}

/// 255 × the sRGB curve of `v`, out of line for the reason [`from_other_power`] is.
#[inline(never)]
fn srgb_255(v: f32) -> f32 {
    255.0 * linear_to_srgb(v)
}
