//! One filtering pass of the default preset (docs/algorithm.md 3.5) over a whole image:
//! the window geometry, the per-row work handed to rayon, and the kernel of
//! [`kernel::filter_row`] run on the widest instruction set the CPU has.

mod dispatch;
mod exp;
mod kernel;
#[cfg(test)]
mod tests;

use super::planes::Padded;
use crate::cpu::Isa;
use crate::error::Result;
use crate::params::Params;
use dispatch::filter_row_on;
pub(crate) use dispatch::{
    albedo_band_on, firefly_interior_on, noise_interior_on, nonlocal_band_on, reconstruct_row_on,
    wide_row_on,
};
pub(crate) use exp::exp_neg;
pub(crate) use kernel::Regression;
use kernel::{frame_offsets, rings, OtherFrame, PassPlanes, Sources};
use rayon::prelude::*;

/// What a filtering pass needs besides its guide.
#[derive(Clone, Copy)]
pub(crate) struct PassInput<'a> {
    /// κ-transformed values (linear values for κ = 1), padded by the largest radius.
    pub(crate) values: &'a [Padded],
    /// The compressed values of the centres, for the centre's own membership.
    pub(crate) z: &'a [Vec<f32>],
    /// 1 / (σ_I · local noise level) per pixel.
    pub(crate) inv_sigma: &'a [f32],
    /// Feature planes (none, 3 or 6), each divided by its scale, padded like the values.
    pub(crate) features: &'a [Padded],
    /// The albedo regression, if this pass makes one: the first three feature planes are
    /// then the albedo, and there are three colour channels.
    pub(crate) regression: Option<Regression>,
    /// With the regression: the albedo (in feature units, unpadded, one plane per colour
    /// channel) its fit is read at instead of the centre's own (4.3); none: the centre's.
    pub(crate) target: &'a [Vec<f32>],
    /// Neighbouring frames whose samples the pass also takes (temporal filtering).
    pub(crate) others: &'a [OtherInput<'a>],
    pub(crate) width: usize,
    pub(crate) height: usize,
}

/// A neighbouring frame's planes for a pass, in the centre frame's working space and
/// padded like its planes.
#[derive(Clone, Copy)]
pub(crate) struct OtherInput<'a> {
    pub(crate) values: &'a [Padded],
    pub(crate) guide: &'a [Padded],
    pub(crate) features: &'a [Padded],
    /// How many frames away from the centre's it is.
    pub(crate) dt: usize,
    /// Per pixel (unpadded), added to the exponent of the weight of every sample taken
    /// from this frame for that pixel.
    pub(crate) penalty: Option<&'a [f32]>,
}

/// Where a pass writes: per plane, its rows; per plane the rows of the sharp result, if
/// the pass makes one (only without feature planes: spatial weights β^(−3d) instead of
/// β^(−d), the same photometric weights); the noisy mask, if wanted.
pub(crate) struct Outputs<'a> {
    pub(crate) planes: Vec<Vec<&'a mut [f32]>>,
    pub(crate) sharp: Option<Vec<Vec<&'a mut [f32]>>>,
    pub(crate) noisy: Option<&'a mut [u8]>,
}

/// One filtering pass (the paper's steps 4–5 made fuzzy): every pixel becomes the weighted
/// mean of its window, with spatial weight β^(−d), photometric weight
/// exp(−(L1 guide distance) / (σ_I · noise)), and the centre's own weight
/// exp(−(L1 distance of its z to the guide) / (T · σ_I · noise)); feature planes, if the
/// input has them, add their L1 distance to the exponent (section 4.1). The window starts
/// at `window` and grows ring by ring while (Σw)²/Σw² < `n_eff`, up to `max_window`. With
/// the input's albedo regression (4.3) the result is the weighted linear fit in the albedo,
/// read at the centre's, instead of the weighted mean. Writes `finish` of each result into
/// `out` ([`Outputs`]).
pub(crate) fn run<F: Fn(f32) -> f32 + Sync>(
    input: &PassInput,
    guide: &[Padded],
    (window, max_window): (usize, usize),
    p: &Params,
    out: Outputs,
    finish: F,
) -> Result<()> {
    let isa = Isa::detect();
    macro_rules! go {
        ($n:literal, $m:literal) => {
            pass_n::<$n, $m, F>(isa, input, guide, window, max_window, p, out, finish)
        };
    }
    match (guide.len(), input.features.len()) {
        (1, 0) => go!(1, 0),
        (2, 0) => go!(2, 0),
        (3, 0) => go!(3, 0),
        (4, 0) => go!(4, 0),
        (1, 3) => go!(1, 3),
        (2, 3) => go!(2, 3),
        (3, 3) => go!(3, 3),
        (4, 3) => go!(4, 3),
        (1, 6) => go!(1, 6),
        (2, 6) => go!(2, 6),
        (3, 6) => go!(3, 6),
        (4, 6) => go!(4, 6),
        (n, m) => {
            return Err(crate::Error::Unsupported(format!(
                "the default preset takes 1 to 4 colour channels and 0, 3 or 6 feature \
                 planes, not {n} and {m}"
            )))
        }
    }
    Ok(())
}

/// One row of every output plane, of the sharp result's if there is one, and of the
/// noisy mask if there is one.
type OutputRow<'a, const N: usize> = (
    [&'a mut [f32]; N],
    Option<[&'a mut [f32]; N]>,
    Option<&'a mut [u8]>,
);

#[allow(clippy::too_many_arguments)]
fn pass_n<const N: usize, const M: usize, F: Fn(f32) -> f32 + Sync>(
    isa: Isa,
    input: &PassInput,
    guide: &[Padded],
    window: usize,
    max_window: usize,
    p: &Params,
    out: Outputs,
    finish: F,
) {
    debug_assert!(
        M == 0 || out.sharp.is_none(),
        "a sharp result only without features"
    );
    let (width, height) = (input.width, input.height);
    let (pad, stride) = (guide[0].pad, guide[0].stride);
    let radius = max_window / 2;
    debug_assert!(radius <= pad);
    debug_assert!(input
        .values
        .iter()
        .all(|v| v.stride == stride && v.pad == pad));
    debug_assert!(input
        .features
        .iter()
        .all(|v| v.stride == stride && v.pad == pad));
    let others = input
        .others
        .iter()
        .map(|o| {
            debug_assert!(o.values.len() == N && o.guide.len() == N && o.features.len() == M);
            debug_assert!(o.values.iter().chain(o.guide).chain(o.features).all(|v| {
                v.stride == stride && v.pad == pad && v.width == width && v.height == height
            }));
            OtherFrame {
                sources: Sources {
                    guide: std::array::from_fn(|c| o.guide[c].data.as_slice()),
                    features: std::array::from_fn(|c| o.features[c].data.as_slice()),
                    values: std::array::from_fn(|c| o.values[c].data.as_slice()),
                },
                offsets: frame_offsets(o.dt, p.beta, stride, radius),
                penalty: o.penalty,
            }
        })
        .collect();
    let planes = PassPlanes::<N, M> {
        guide: std::array::from_fn(|c| guide[c].data.as_slice()),
        features: std::array::from_fn(|c| input.features[c].data.as_slice()),
        values: std::array::from_fn(|c| input.values[c].data.as_slice()),
        z: std::array::from_fn(|c| input.z[c].as_slice()),
        inv_sigma: input.inv_sigma,
        rings: rings(radius, p.beta, stride),
        width,
        height,
        pad,
        stride,
        r0: window / 2,
        others,
        n_eff: p.min_clean as f32,
        // T = 0 (also written −0) never trusts the centre: 1/T is the largest finite
        // factor, not ∞, so that a zero distance gives weight 1 rather than 0 · ∞
        regression: if M >= 3 { input.regression } else { None },
        target: (M >= 3 && input.target.len() == N)
            .then(|| std::array::from_fn(|c| input.target[c].as_slice())),
        inv_t: if p.threshold > 0.0 {
            (1.0 / p.threshold).min(f64::from(f32::MAX)) as f32
        } else {
            f32::MAX
        },
        sharp: out.sharp.is_some(),
    };
    // One entry per row: that row of every output plane, of the sharp result's and of the
    // noisy mask.
    let mut planes_rows: Vec<std::vec::IntoIter<&mut [f32]>> =
        out.planes.into_iter().map(Vec::into_iter).collect();
    let mut sharp_rows: Option<Vec<std::vec::IntoIter<&mut [f32]>>> = out
        .sharp
        .map(|s| s.into_iter().map(Vec::into_iter).collect());
    let mut noisy_rows = out.noisy.map(|m| m.chunks_exact_mut(width));
    let rows: Vec<OutputRow<N>> = (0..height)
        .map(|_| {
            (
                std::array::from_fn(|c| planes_rows[c].next().expect("one row per plane")),
                sharp_rows
                    .as_mut()
                    .map(|s| std::array::from_fn(|c| s[c].next().expect("one row per plane"))),
                noisy_rows.as_mut().and_then(Iterator::next),
            )
        })
        .collect();
    rows.into_par_iter()
        .enumerate()
        .for_each(|(y, (mut orow, mut srow, noisy))| {
            filter_row_on(isa, &planes, y, &mut orow, srow.as_mut(), noisy, &finish);
        });
}
