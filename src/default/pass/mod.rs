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
    /// The compressed values of the centres, for the centre's own membership; empty: √ of
    /// the centres' values, z itself when κ = 1 ([`kernel::PassPlanes::z`]).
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
    windows: (usize, usize),
    p: &Params,
    out: Outputs,
    finish: F,
) -> Result<()> {
    dispatch(
        input,
        guide.len(),
        p,
        Target::Planes(guide, out),
        windows,
        finish,
    )
}

/// [`run`] whose results are written over its `guide` (padded; its border is left as it
/// is) rather than into planes of their own, which the caller then does not hold: the
/// rows are filtered [`CHUNK_ROWS`] at a time, and a chunk's results are written over the
/// guide only once the next chunk, the last to read those rows of it, is done. The same
/// bits as [`run`]. With `chunks`, the pass also makes its sharp result, and each chunk's
/// results and sharp results go to it before they are written ([`Chunks`]).
pub(crate) fn run_over_guide<F: Fn(f32) -> f32 + Sync>(
    input: &PassInput,
    guide: &mut [Padded],
    windows: (usize, usize),
    p: &Params,
    chunks: Option<&mut dyn Chunks>,
    finish: F,
) -> Result<()> {
    let n = guide.len();
    dispatch(input, n, p, Target::Guide(guide, chunks), windows, finish)
}

/// What a pass over its guide ([`run_over_guide`]) does with each chunk of its results:
/// the rows of a chunk are given to [`Chunks::filtered`] when they are filtered, and to
/// [`Chunks::finish`], which may change the results, just before they are written, by
/// then with the next chunk filtered too. Each call has a chunk's first row `y0`, its
/// number of rows, and per plane its results and sharp results, rows of the image's width
/// from `y0` (the buffers may be longer).
pub(crate) trait Chunks {
    fn filtered(&mut self, y0: usize, rows: usize, results: &[Vec<f32>], sharp: &[Vec<f32>]);
    fn finish(&mut self, y0: usize, rows: usize, results: &mut [Vec<f32>], sharp: &[Vec<f32>]);
}

/// [`Chunks`] that leave the results as they are.
struct Unchanged;

impl Chunks for Unchanged {
    fn filtered(&mut self, _: usize, _: usize, _: &[Vec<f32>], _: &[Vec<f32>]) {}
    fn finish(&mut self, _: usize, _: usize, _: &mut [Vec<f32>], _: &[Vec<f32>]) {}
}

/// [`run`] whose results are written over the interior of its `values` (padded) rather
/// than into planes of their own, as [`run_over_guide`] writes over its guide: the caller
/// then takes the results out of those planes ([`Padded::into_unpadded`]). `input`'s own
/// values are not read (they may be empty). The same bits as [`run`].
pub(crate) fn run_over_values<F: Fn(f32) -> f32 + Sync>(
    input: &PassInput,
    guide: &[Padded],
    values: &mut [Padded],
    windows: (usize, usize),
    p: &Params,
    noisy: Option<&mut [u8]>,
    finish: F,
) -> Result<()> {
    let n = guide.len();
    dispatch(
        input,
        n,
        p,
        Target::Values(guide, values, noisy),
        windows,
        finish,
    )
}

/// Rows a pass over its own guide ([`run_over_guide`]) filters between writes: at least
/// the window's radius, so that a chunk's rows are read by the next chunk at most.
pub(crate) const CHUNK_ROWS: usize = 32;

/// Where a pass reads its guide and writes its results.
enum Target<'g, 'o> {
    /// The guide read, the results into planes of their own.
    Planes(&'g [Padded], Outputs<'o>),
    /// The results over the guide, each chunk through the [`Chunks`] if any (and with a
    /// sharp result for them).
    Guide(&'g mut [Padded], Option<&'o mut dyn Chunks>),
    /// The guide read, the results over the values (read from here, not from the
    /// input); the noisy mask.
    Values(&'g [Padded], &'g mut [Padded], Option<&'o mut [u8]>),
}

/// [`pass_n`] for the number of colour channels (`n`, the guide's planes) and of feature
/// planes of `input`.
fn dispatch<F: Fn(f32) -> f32 + Sync>(
    input: &PassInput,
    n: usize,
    p: &Params,
    target: Target,
    (window, max_window): (usize, usize),
    finish: F,
) -> Result<()> {
    let isa = Isa::detect();
    macro_rules! go {
        ($n:literal, $m:literal) => {
            pass_n::<$n, $m, F>(isa, input, target, window, max_window, p, finish)
        };
    }
    match (n, input.features.len()) {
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

/// What a pass reads: `input` with `guide` and `values` (for `input.values`) as
/// [`PassPlanes`], the window's rings and the other frames' offsets made for `max_window`
/// and `p`.
fn pass_planes<'a, const N: usize, const M: usize>(
    input: &PassInput<'a>,
    guide: &'a [Padded],
    values: &'a [Padded],
    (window, max_window): (usize, usize),
    p: &Params,
    sharp: bool,
) -> PassPlanes<'a, N, M> {
    let (width, height) = (input.width, input.height);
    let (pad, stride) = (guide[0].pad, guide[0].stride);
    let radius = max_window / 2;
    debug_assert!(radius <= pad);
    debug_assert!(values.iter().all(|v| v.stride == stride && v.pad == pad));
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
    PassPlanes::<N, M> {
        guide: std::array::from_fn(|c| guide[c].data.as_slice()),
        features: std::array::from_fn(|c| input.features[c].data.as_slice()),
        values: std::array::from_fn(|c| values[c].data.as_slice()),
        z: (!input.z.is_empty()).then(|| std::array::from_fn(|c| input.z[c].as_slice())),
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
        sharp,
    }
}

/// Per plane, an iterator over its rows.
type Rows<'a> = Vec<std::vec::IntoIter<&'a mut [f32]>>;

/// The next `count` rows of the output planes, of the sharp result's planes (if any) and
/// of the noisy mask (if any), row by row.
fn output_rows<'a, 'n: 'a, const N: usize>(
    planes: &mut Rows<'a>,
    mut sharp: Option<&mut Rows<'a>>,
    mut noisy: Option<&mut std::slice::ChunksExactMut<'n, u8>>,
    count: usize,
) -> Vec<OutputRow<'a, N>> {
    let next = |rows: &mut Rows<'a>| -> [&'a mut [f32]; N] {
        std::array::from_fn(|c| rows[c].next().expect("one row per plane"))
    };
    (0..count)
        .map(|_| {
            let orow = next(planes);
            let srow = sharp.as_deref_mut().map(next);
            let noisy = noisy.as_deref_mut().and_then(Iterator::next);
            (orow, srow, noisy)
        })
        .collect()
}

#[allow(clippy::too_many_arguments)]
fn pass_n<const N: usize, const M: usize, F: Fn(f32) -> f32 + Sync>(
    isa: Isa,
    input: &PassInput,
    target: Target,
    window: usize,
    max_window: usize,
    p: &Params,
    finish: F,
) {
    let (width, height) = (input.width, input.height);
    let windows = (window, max_window);
    match target {
        Target::Planes(guide, out) => {
            debug_assert!(
                M == 0 || out.sharp.is_none(),
                "a sharp result only without features"
            );
            let sharp = out.sharp.is_some();
            let planes = pass_planes::<N, M>(input, guide, input.values, windows, p, sharp);
            let mut planes_rows: Rows = out.planes.into_iter().map(Vec::into_iter).collect();
            let mut sharp_rows: Option<Rows> = out
                .sharp
                .map(|s| s.into_iter().map(Vec::into_iter).collect());
            let mut noisy_rows = out.noisy.map(|m| m.chunks_exact_mut(width));
            let mut rows: Vec<OutputRow<N>> = output_rows(
                &mut planes_rows,
                sharp_rows.as_mut(),
                noisy_rows.as_mut(),
                height,
            );
            filter_rows(isa, &planes, 0, &mut rows, &finish);
        }
        Target::Guide(guide, chunks) => {
            debug_assert!(
                M == 0 || chunks.is_none(),
                "a sharp result only without features"
            );
            let sharp = chunks.is_some();
            let read = |guide: &[Padded], y: usize, rows: &mut [OutputRow<N>]| {
                let planes = pass_planes::<N, M>(input, guide, input.values, windows, p, sharp);
                filter_rows(isa, &planes, y, rows, &finish);
            };
            let mut unchanged = Unchanged;
            let chunks = chunks.unwrap_or(&mut unchanged);
            let geometry = ((width, height), max_window / 2, sharp);
            over(guide, geometry, None, chunks, read);
        }
        Target::Values(guide, values, noisy) => {
            let read = |values: &[Padded], y: usize, rows: &mut [OutputRow<N>]| {
                let planes = pass_planes::<N, M>(input, guide, values, windows, p, false);
                filter_rows(isa, &planes, y, rows, &finish);
            };
            let geometry = ((width, height), max_window / 2, false);
            over(values, geometry, noisy, &mut Unchanged, read);
        }
    }
}

/// [`filter_row_on`] of `rows`, the output rows of image rows `y0..`, in parallel.
fn filter_rows<const N: usize, const M: usize, F: Fn(f32) -> f32 + Sync>(
    isa: Isa,
    planes: &PassPlanes<N, M>,
    y0: usize,
    rows: &mut [OutputRow<N>],
    finish: &F,
) {
    rows.par_iter_mut()
        .enumerate()
        .for_each(|(k, (orow, srow, noisy))| {
            let noisy = noisy.as_deref_mut();
            filter_row_on(isa, planes, y0 + k, orow, srow.as_mut(), noisy, finish);
        });
}

/// A chunk's rows of results and, if the pass makes them, sharp results, per plane.
struct Staged {
    results: Vec<Vec<f32>>,
    sharp: Vec<Vec<f32>>,
}

/// Filters the rows of an image `width × height` [`CHUNK_ROWS`] at a time (at least
/// `radius`, the farthest row a pixel's result reads), with the sharp result if `sharp`,
/// by `read`, which takes the `planes` it writes over, a chunk's first row and its output
/// rows: each chunk's results go through `chunks` ([`Chunks`]) and are written over the
/// interior of `planes` once the next chunk, the last to read those rows, is done. The
/// noisy mask's rows, if any, are handed out to the chunks in order.
fn over<const N: usize>(
    planes: &mut [Padded],
    ((width, height), radius, sharp): ((usize, usize), usize, bool),
    noisy: Option<&mut [u8]>,
    chunks: &mut dyn Chunks,
    read: impl Fn(&[Padded], usize, &mut [OutputRow<N>]),
) {
    let mut noisy_rows = noisy.map(|m| m.chunks_exact_mut(width));
    let chunk = CHUNK_ROWS.max(radius).max(1);
    let new = || Staged {
        results: vec![vec![0f32; chunk * width]; N],
        sharp: if sharp {
            vec![vec![0f32; chunk * width]; N]
        } else {
            Vec::new()
        },
    };
    // the chunk done last, not yet written: its first row, its number of rows and its rows
    let mut pending: Option<(usize, usize, Staged)> = None;
    let mut spare: Option<Staged> = None;
    for y0 in (0..height).step_by(chunk) {
        let n = (y0 + chunk).min(height) - y0;
        let mut staged = spare.take().unwrap_or_else(new);
        {
            let mut out = rows_of(&mut staged.results, width);
            let mut sharp_out = sharp.then(|| rows_of(&mut staged.sharp, width));
            let mut rows: Vec<OutputRow<N>> =
                output_rows(&mut out, sharp_out.as_mut(), noisy_rows.as_mut(), n);
            read(planes, y0, &mut rows);
        }
        chunks.filtered(y0, n, &staged.results, &staged.sharp);
        // the chunk before this one is read by no chunk after it
        if let Some((p0, pn, mut done)) = pending.take() {
            chunks.finish(p0, pn, &mut done.results, &done.sharp);
            write_rows(planes, p0, &done.results, pn);
            spare = Some(done);
        }
        pending = Some((y0, n, staged));
    }
    if let Some((p0, pn, mut done)) = pending {
        chunks.finish(p0, pn, &mut done.results, &done.sharp);
        write_rows(planes, p0, &done.results, pn);
    }
}

/// Per plane of `planes`, an iterator over its rows `width` long.
fn rows_of(planes: &mut [Vec<f32>], width: usize) -> Rows<'_> {
    planes
        .iter_mut()
        .map(|s| s.chunks_exact_mut(width).collect::<Vec<_>>().into_iter())
        .collect()
}

/// Writes `rows` (per plane, up to `count` rows of the planes' width, from row `y0`) over
/// the interior of `planes`, as far as the planes have rows.
fn write_rows(planes: &mut [Padded], y0: usize, rows: &[Vec<f32>], count: usize) {
    for (plane, rows) in planes.iter_mut().zip(rows) {
        let (w, h) = (plane.width, plane.height);
        for (k, dst) in plane
            .rows_mut()
            .into_iter()
            .skip(y0)
            .take(count.min(h - y0))
            .enumerate()
        {
            dst.copy_from_slice(&rows[k * w..][..w]);
        }
    }
}
