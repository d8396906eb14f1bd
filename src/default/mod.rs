//! The `default` preset: AWAM-MC made a Monte Carlo denoiser (docs/algorithm.md section 3),
//! one stage per file, run in order by [`run`]:
//!
//! 1. [`working`] (3.1): into the working space — linear light, ÷ a power-of-two exposure,
//!    `z = √v` for detection and weights.
//! 2. [`correlation`] (3.2): how much the renderer's pixel filter correlated the noise.
//! 3. [`firefly`] (3.3): single and blob fireflies, graded, moved towards robust medians.
//! 4. [`noise`] (3.4): the local noise level that scales every photometric weight.
//! 5. [`pass`] (3.5): two filtering passes, a fixed 7×7 one whose result guides a second
//!    whose window grows by the effective count of its neighbours (without render passes
//!    the guide keeps, by [`detail`], the texture that stands above the noise); with render passes
//!    ([`features`], section 4) the second also weighs by albedo and normal and fits the
//!    colour to the albedo, read at the albedo filtered by [`albedo`].
//! 6. [`energy`] (3.3): where fireflies gather, the light the firefly stage took from them
//!    spread back over the output.
//! 7. [`working`] again: the second pass's result back to the input's values.
//!
//! [`planes`] and [`sort`] hold what several stages share.

mod albedo;
pub(crate) mod bands;
mod correlation;
mod detail;
mod energy;
mod features;
mod firefly;
mod noise;
mod nonlocal;
pub(crate) mod pass;
mod planes;
mod sort;
mod temporal;
#[cfg(test)]
mod testing;
mod wide;
mod working;

use crate::error::{Error, Result};
use crate::guides::Guides;
use crate::image::Image;
use crate::output::Denoised;
use crate::params::Params;
use features::Features;
use pass::{Outputs, PassInput};

use planes::Padded;
use rayon::prelude::*;
use std::borrow::Cow;
use working::Working;

pub use nonlocal::non_local;
pub(crate) use temporal::along_vectors;

/// The wide pass (4.4) over `values` (unpadded planes `width` wide), in place, guarded by
/// each unpadded plane of `guards` with its factor: for the benches. Each call also copies
/// the guards into the padded planes the pass reads (in the preset they are the feature
/// planes already made), one frame-sized copy a guard more than the preset's own call.
pub fn wide_pass(values: &mut [Vec<f32>], width: usize, height: usize, guards: &[(&[f32], f32)]) {
    let padded: Vec<planes::Padded> = guards
        .iter()
        .map(|(g, _)| planes::Padded::map(g, width, height, 0, |v| v))
        .collect();
    let guards: Vec<wide::Guard> = padded
        .iter()
        .zip(guards)
        .map(|(plane, &(_, inv_tolerance))| wide::Guard {
            plane,
            inv_tolerance,
        })
        .collect();
    wide::wide_pass(values, width, height, &guards);
}

/// The non-local means of the albedo (4.3) with strength `h` over albedo planes (unpadded,
/// `width` wide, held to [0, 1] as the passes read them): for the benches.
pub fn albedo_nl_means(albedo: &[Vec<f32>], width: usize, height: usize, h: f32) -> Vec<Vec<f32>> {
    albedo::nl_means(albedo, width, height, h, 1.0)
}

/// The first pass uses a fixed window of this side (or `--max-window`, if smaller); only
/// the second grows. Against 5×5, 7×7 gains 0.02–0.12 dB in nine of the ten box-filtered
/// fixture cells and 0.09–0.29 dB in every cell of a held-out scene.
const FIRST_PASS_WINDOW: usize = 7;
/// The first pass's guide is the box mean of `z` of this radius (3×3).
const FIRST_GUIDE_RADIUS: usize = 1;

/// Runs the default preset with `p` (already validated) on every colour channel of `input`
/// (alpha untouched).
pub(crate) fn run(input: &Image, guides: &Guides, p: &Params) -> Result<Denoised> {
    let frame = prepare(input, guides, p, None)?;
    finish(input, Held::Given(Box::new(frame)), p)
}

/// [`run`] of an `input` it may let go: its colour planes are freed as soon as the working
/// planes are made from them, so that the stages after hold a frame less, and `guides`,
/// where they are given, once the feature planes are made from them. The same output.
pub(crate) fn run_owned(
    mut input: Image,
    guides: std::borrow::Cow<Guides>,
    p: &Params,
) -> Result<Denoised> {
    let linear = linear(&input, p, None)?;
    // z is made in the input's planes: the frame holds two sets of planes here, not three
    let (space, entered) = linear.enter_into(std::mem::take(&mut input.color));
    // the guides go once the feature planes are made from them
    let frame = prepare_working(space, entered, guides, p, false, None)?;
    finish(&input, Held::Given(Box::new(frame)), p)
}

/// One frame taken through the default preset's stages up to its second pass: what the
/// second pass reads of the frame it filters and, in temporal filtering (section 5), of the
/// frames around it.
pub(crate) struct Prepared {
    space: Working,
    /// v^κ of the working values, padded.
    values: Vec<Padded>,
    /// z of the working values, unpadded; none at κ = 1, where the passes take √ of the
    /// values instead (the same bits).
    z: Vec<Vec<f32>>,
    inv_sigma: Vec<f32>,
    features: Features,
    /// The first pass's result in z, padded: the second pass's guide.
    guide: Vec<Padded>,
    /// The guide's measure of texture per pixel (3.5), without an albedo that carries
    /// information (for an accumulation, its centre frame's); empty with one. The
    /// non-local pass runs where it is not empty.
    texture: Vec<f32>,
    firefly_mask: Vec<u8>,
    /// The pixels of the firefly mask with their values before the firefly stage, v^κ:
    /// temporal filtering (section 5) puts back those that recur across frames.
    sparks: Vec<firefly::Spark>,
    /// What the firefly stage took from each pixel of the firefly mask (its index and,
    /// per channel, its linear working value before less after, at least 0), in the
    /// order of `sparks`: given back where fireflies gather ([`energy`]).
    taken: Vec<(usize, Vec<f32>)>,
    counts: crate::sanitize::Counts,
    width: usize,
    height: usize,
}

impl Prepared {
    pub(crate) fn width(&self) -> usize {
        self.width
    }

    pub(crate) fn height(&self) -> usize {
        self.height
    }

    /// Whether `other` can lend its samples to this frame's second pass: the same size,
    /// colour channels and render passes.
    pub(crate) fn matches(&self, other: &Prepared) -> bool {
        self.width == other.width
            && self.height == other.height
            && self.values.len() == other.values.len()
            && self.features.planes.len() == other.features.planes.len()
            && self.features.albedo_planes() == other.features.albedo_planes()
            && self.guide.first().map(|g| g.pad) == other.guide.first().map(|g| g.pad)
    }
}

/// Stages 3.1–3.5's first pass of `input`, with `p` (already validated): with the
/// image-wide statistics `given`, or its own.
pub(crate) fn prepare(
    input: &Image,
    guides: &Guides,
    p: &Params,
    given: Option<&Globals>,
) -> Result<Prepared> {
    let (space, entered) = linear(input, p, given)?.enter();
    prepare_working(space, entered, Cow::Borrowed(guides), p, false, given)
}

/// Stage 3.1 of `input`, the half that reads it: its linear values, padded for the
/// passes, and the working space with the exposure of `given`, or its own. Their
/// [`working::Linear::enter`] is the values ÷ the exposure and z = √ of them.
fn linear(input: &Image, p: &Params, given: Option<&Globals>) -> Result<working::Linear> {
    let nc = input.color.len();
    if !(1..=4).contains(&nc) {
        return Err(Error::Unsupported(format!(
            "the default preset takes 1 to 4 colour channels, not {nc}"
        )));
    }
    let pad = p.max_window / 2;
    Ok(Working::linear(input, pad, p.kappa, given.map(|g| g.scale)))
}

/// The statistics the default preset takes over the whole image (docs/algorithm.md 3.7):
/// a frame filtered in bands ([`bands`]) measures them on the whole frame and gives them
/// to every band, so that each band's stages work as the whole frame's do.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Globals {
    /// The exposure scale (3.1).
    pub(crate) scale: f32,
    /// The noise correlation (3.2).
    pub(crate) rho: f32,
    /// The median noise level the render passes' scales follow (4.1); unused without them.
    pub(crate) noise: f32,
    /// Whether the albedo carries information (4.4); unused without one.
    pub(crate) albedo_carries: bool,
}

/// The firefly stage (3.3, not for an `accumulated` image) and the noise level (3.4) of
/// working planes `linear` and their `z` (`w × h`) at noise correlation `rho`: the firefly
/// mask, the sparks (with their values before the stage) and `1 / (σ_I · level)`.
fn cleaned(
    linear: &mut [Padded],
    z: &mut [Vec<f32>],
    (w, h): (usize, usize),
    p: &Params,
    rho: f32,
    accumulated: bool,
) -> (Vec<u8>, Vec<firefly::Spark>, Vec<f32>) {
    // 3.3: a wide pixel filter spreads fireflies into blobs, so the blob test comes in with
    // the correlation
    let (k, blobs) = (p.firefly_k as f32, correlation::blob_weight(rho));
    // an accumulation (section 5) is of frames whose fireflies were replaced already; a
    // second replacement takes real light from the frames' mean (0.1 dB on both fixture
    // shots, and more flicker)
    let (firefly_mask, sparks) = if accumulated {
        (vec![0u8; w * h], Vec::new())
    } else {
        firefly::replace_fireflies(linear, z, w, h, k, blobs)
    };
    // 3.4: ... and damps the stride-one differences the noise level is measured by
    let gain = correlation::noise_gain(rho);
    let inv_sigma = noise::inverse_noise_sigma(z, w, h, p.sigma_i as f32, gain);
    (firefly_mask, sparks, inv_sigma)
}

/// Stages 3.2–3.5's first pass of an image already in the working `space`; of an
/// `accumulated` one (section 5) without the firefly stage.
fn prepare_working(
    space: Working,
    entered: working::Entered,
    guides: Cow<Guides>,
    p: &Params,
    accumulated: bool,
    given: Option<&Globals>,
) -> Result<Prepared> {
    let (mut linear, mut z) = (entered.linear, entered.z);
    let (w, h) = (linear[0].width, linear[0].height);
    let (nc, pad) = (linear.len(), linear[0].pad);
    // 3.2: one number for the whole image
    let rho = given.map_or_else(|| correlation::noise_correlation(&z, w, h), |g| g.rho);
    let (firefly_mask, sparks, mut inv_sigma) =
        cleaned(&mut linear, &mut z, (w, h), p, rho, accumulated);
    // the noise level is z's last reader but the first guide and the passes' centres: at
    // κ = 1 they take √ of the values instead, the same bits, and the frame holds no z
    let roots = space.kappa() == 1.0;
    if roots {
        z = Vec::new();
    }
    // 3.3: what the stage took from each firefly, given back where they gather
    let taken: Vec<(usize, Vec<f32>)> = sparks
        .iter()
        .map(|(i, before)| {
            let at = linear[0].at(i % w, i / w);
            let taken = before
                .iter()
                .zip(&linear)
                .map(|(&b, plane)| (b - plane.data[at]).max(0.0))
                .collect();
            (*i, taken)
        })
        .collect();
    let kappa = space.kappa();
    let sparks = sparks
        .into_iter()
        .map(|(i, v)| {
            (
                i,
                v.into_iter().map(|v| working::to_power(v, kappa)).collect(),
            )
        })
        .collect();
    // 4: the render passes as feature planes of the second pass, scaled by the noise; where
    // they guard the edges, the colour term may be looser
    // the passes read the feature planes, not the guides: given ones go as the feature
    // planes are made from them, before the first pass's planes are
    let features = if !guides.has_features() {
        drop(guides);
        Features::none()
    } else {
        let noise = given.map_or_else(
            || features::median_noise(&inv_sigma, p.sigma_i as f32),
            |g| g.noise,
        );
        let spread = guides.albedo.as_ref().map(|albedo| {
            // the loosening needs an albedo edge within the window the second pass reads
            let spread = features::albedo_spread(albedo, w, h, p.max_window / 2);
            features::loosen(&mut inv_sigma, noise, p.sigma_i as f32, &spread);
            spread
        });
        Features::new(
            guides,
            (w, h, nc),
            pad,
            noise,
            spread.as_deref(),
            given.map(|g| g.albedo_carries),
        )
    };
    // 3.1: the values the power mean aggregates, v^κ
    let values = space.to_power(linear);
    let first_guide = if roots {
        planes::box_means_of_roots(&values, FIRST_GUIDE_RADIUS, pad)
    } else {
        planes::box_means(&z, w, h, FIRST_GUIDE_RADIUS, pad)
    };
    // 3.5, pass 1: fixed window, guided by the 3×3 mean of z; its result, back in z, is
    // the guide of pass 2. It reads no feature planes: its guide is sharper where the
    // colour alone decides (up to 0.34 dB better, at 2–4 spp, on both fixtures with
    // passes, and faster)
    let first_input = PassInput {
        values: &values,
        z: &z,
        inv_sigma: &inv_sigma,
        features: &[],
        regression: None,
        target: &[],
        others: &[],
        width: w,
        height: h,
    };
    let first = FIRST_PASS_WINDOW.min(p.max_window);
    // without an albedo that carries information (4.4), the same pass's sharp result too
    // (3.5), towards which the guide moves where texture stands above the noise; with one,
    // the albedo guards the texture (a sharper guide lost up to 0.15 dB there). Normals
    // alone, or an albedo of one value, guard no texture: without the move they cost up
    // to 0.38 dB against no passes (checker_aov 32 spp). Not for an accumulation
    // (section 5): on the still Mitsuba shot its worst frame at --temporal 4 fell from
    // +1.02 to +0.98 dB over the spatial mode
    let sharp = !features.carries_albedo() && !accumulated;
    // the pass's results, the second pass's guide, take the first guide's planes (both
    // with a zero border); with the sharp result, the measure of texture the guide moves
    // by, and pass 3 gives way by, is made as the chunks are written (an accumulation
    // takes its centre frame's, denoise_temporal)
    let mut guide = first_guide;
    let to_z = |u| space.to_z(u);
    let texture = if sharp {
        let mut detail = detail::Detail::new(&inv_sigma, p.sigma_i as f32, w, h);
        pass::run_over_guide(
            &first_input,
            &mut guide,
            (first, first),
            p,
            Some(&mut detail),
            to_z,
        )?;
        detail.into_texture()
    } else {
        pass::run_over_guide(&first_input, &mut guide, (first, first), p, None, to_z)?;
        Vec::new()
    };
    Ok(Prepared {
        space,
        values,
        z,
        inv_sigma,
        features,
        guide,
        texture,
        firefly_mask,
        sparks,
        taken,
        counts: entered.counts,
        width: w,
        height: h,
    })
}

/// A neighbouring frame's planes in the centre's units: the same, unless its exposure
/// scale or albedo scale differ (then scaled copies).
struct InCentreUnits<'a> {
    values: Planes<'a>,
    guide: Planes<'a>,
    features: Planes<'a>,
    dt: usize,
}

/// A frame's own planes, or scaled copies of them.
enum Planes<'a> {
    Own(&'a [Padded]),
    Scaled(Vec<Padded>),
}

impl std::ops::Deref for Planes<'_> {
    type Target = [Padded];
    fn deref(&self) -> &[Padded] {
        match self {
            Planes::Own(p) => p,
            Planes::Scaled(p) => p,
        }
    }
}

impl<'a> InCentreUnits<'a> {
    fn new(centre: &Prepared, other: &'a Prepared, dt: usize) -> InCentreUnits<'a> {
        let scaled = |planes: &'a [Padded], f: f32| -> Planes<'a> {
            if f == 1.0 {
                Planes::Own(planes)
            } else {
                Planes::Scaled(planes.iter().map(|pl| pl.scaled(f)).collect())
            }
        };
        // linear values × r, r = s_other / s_centre (powers of two)
        let r = other.space.scale() / centre.space.scale();
        let values = scaled(&other.values, working::to_power(r, centre.space.kappa()));
        let guide = scaled(&other.guide, r.sqrt());
        let a = centre.features.albedo_ratio(&other.features);
        let features = if a == 1.0 {
            Planes::Own(&other.features.planes)
        } else {
            let n = other.features.albedo_planes();
            Planes::Scaled(
                other
                    .features
                    .planes
                    .iter()
                    .enumerate()
                    .map(|(i, pl)| pl.scaled(if i < n { a } else { 1.0 }))
                    .collect(),
            )
        };
        InCentreUnits {
            values,
            guide,
            features,
            dt,
        }
    }
}

/// A neighbouring frame of a frame being filtered temporally (section 5).
pub(crate) struct Neighbour<'a> {
    pub(crate) frame: &'a Prepared,
    /// The render passes it was prepared with.
    pub(crate) guides: &'a Guides,
    /// How many frames away it is.
    pub(crate) dt: usize,
    /// Where each pixel of the centre is in it, from the render's motion vectors
    /// ([`temporal::along_vectors`]); `None`: found by [`temporal::motion`].
    pub(crate) along: Option<temporal::Field>,
}

/// The albedo and normal planes of `guides`, in that order.
fn pass_planes(guides: &Guides) -> Vec<&Vec<f32>> {
    guides
        .albedo
        .iter()
        .chain(&guides.normal)
        .flat_map(|p| p.iter())
        .collect()
}

/// The neighbours of `others` that [`Prepared::matches`] `centre`, in its units and moved
/// onto it, each with its albedo and normal planes moved alike and whether it followed
/// motion vectors.
fn moved_neighbours<'a>(centre: &'a Prepared, others: &'a [Neighbour<'a>]) -> Vec<MovedNeighbour> {
    others
        .iter()
        .filter(|o| o.dt > 0 && centre.matches(o.frame))
        .map(|o| {
            let (moved, field) =
                InCentreUnits::new(centre, o.frame, o.dt).moved_onto(centre, o.along.as_ref());
            let (w, h) = (centre.width, centre.height);
            let passes = pass_planes(o.guides)
                .into_iter()
                .map(|p| temporal::warped_unpadded(p, w, h, &field))
                .collect();
            let r = o.frame.space.scale() / centre.space.scale();
            let scale = working::to_power(r, centre.space.kappa());
            let sparks =
                temporal::moved_sparks(&o.frame.sparks, &o.frame.firefly_mask, &field, w, h, scale);
            // in the order of its sparks, as the sparks are
            let taken =
                temporal::moved_sparks(&o.frame.taken, &o.frame.firefly_mask, &field, w, h, r);
            MovedNeighbour {
                planes: moved,
                passes,
                sparks,
                taken,
                along: o.along.is_some(),
            }
        })
        .collect()
}

/// A neighbour moved onto the centre and in its units: its planes, its render passes, its
/// sparks, and whether it followed motion vectors.
struct MovedNeighbour {
    planes: InCentreUnits<'static>,
    passes: Vec<Vec<f32>>,
    sparks: Vec<firefly::Spark>,
    /// What its firefly stage took from each of those sparks, in the centre's units.
    taken: Vec<(usize, Vec<f32>)>,
    along: bool,
}

/// Puts `sparks[k]` for each `k` of `which` back into the padded `planes`.
fn put_back(planes: &mut [Padded], sparks: &[firefly::Spark], which: &[usize]) {
    for &k in which {
        let (i, v) = &sparks[k];
        for (plane, &v) in planes.iter_mut().zip(v) {
            let at = plane.at(i % plane.width, i / plane.width);
            plane.data[at] = v;
        }
    }
}

/// Temporal filtering (section 5) of `centre`, a frame prepared from `input` and its
/// `guides`, with `others` that [`Prepared::matches`] it: each neighbour moved onto the
/// centre, the frames' working values and render passes accumulated where their
/// first-pass results (and passes) match, that accumulation taken through the stages
/// again, and, for a frame without passes, its second pass given the moved neighbours'
/// samples too. With no neighbour, [`finish`].
pub(crate) fn finish_temporal(
    input: &Image,
    guides: &Guides,
    centre: &Prepared,
    others: &[Neighbour],
    p: &Params,
) -> Result<Denoised> {
    let mut moved = moved_neighbours(centre, others);
    if moved.is_empty() {
        return finish(input, Held::Lent(centre), p);
    }
    // sparks that recur in the same place across the frames are light (a caustic, a small
    // highlight), not noise: each frame's are put back, so that the frames average them
    let (w, h) = (centre.width, centre.height);
    let recurring = {
        let lists: Vec<&[firefly::Spark]> = std::iter::once(&centre.sparks[..])
            .chain(moved.iter().map(|m| &m.sparks[..]))
            .collect();
        temporal::recurring_sparks(&lists, w * h)
    };
    let centre_values = if recurring[0].is_empty() {
        Planes::Own(&centre.values)
    } else {
        // a copy (× 1 is exact) with the sparks put back
        let mut v: Vec<Padded> = centre.values.iter().map(|pl| pl.scaled(1.0)).collect();
        put_back(&mut v, &centre.sparks, &recurring[0]);
        Planes::Scaled(v)
    };
    for (m, which) in moved.iter_mut().zip(&recurring[1..]) {
        if let Planes::Scaled(values) = &mut m.planes.values {
            put_back(values, &m.sparks, which);
        }
    }
    let own: Vec<&[f32]> = pass_planes(guides).into_iter().map(|p| &p[..]).collect();
    let neighbours: Vec<temporal::Moved> = moved
        .iter()
        .map(|m| temporal::Moved {
            values: &m.planes.values,
            guide: &m.planes.guide,
            features: &m.planes.features,
            passes: m.passes.iter().map(|p| &p[..]).collect(),
            dt: m.planes.dt,
        })
        .collect();
    let temporal::Accumulation {
        values: linear,
        mut passes,
        mismatch,
    } = temporal::accumulated(
        centre,
        &centre_values,
        &own,
        &neighbours,
        centre.space.kappa(),
    );
    drop(centre_values);
    drop(neighbours);
    let z = linear.iter().map(Padded::sqrt_unpadded).collect();
    let entered = working::Entered {
        linear,
        z,
        counts: centre.counts,
    };
    // the accumulation's passes, in the order of pass_planes
    let normal = guides
        .normal
        .as_ref()
        .map(|_| passes.split_off(passes.len() - 3));
    let albedo = guides.albedo.as_ref().map(|_| passes);
    let accumulated = Guides {
        albedo,
        normal,
        motion: None,
    };
    let accumulated = Cow::Owned(accumulated);
    let mut acc = prepare_working(centre.space.clone(), entered, accumulated, p, true, None)?;
    // pass 3 (3.5) gives way where the centre frame alone shows texture: with a measure
    // of the accumulation's own (its first pass's two results against its own noise
    // level) the still Mitsuba shot lost 0.14 and 0.21 dB at --temporal 2 and 4 against
    // no pass 3, with the centre's it scores +0.03 and -0.01
    acc.texture.clone_from(&centre.texture);
    // the firefly mask shows what was taken out: not the sparks that were put back; and
    // what was taken from the others is given back where they gather (3.3)
    acc.firefly_mask = centre.firefly_mask.clone();
    for &k in &recurring[0] {
        acc.firefly_mask[centre.sparks[k].0] = 0;
    }
    let given = {
        let not_recurring = |taken: &[(usize, Vec<f32>)], which: &[usize]| {
            let mut which = which.to_vec();
            which.sort_unstable();
            taken
                .iter()
                .enumerate()
                .filter(|(k, _)| which.binary_search(k).is_err())
                .map(|(_, t)| t.clone())
                .collect::<Vec<_>>()
        };
        let frames: Vec<Vec<(usize, Vec<f32>)>> = std::iter::once(&centre.taken[..])
            .chain(moved.iter().map(|m| &m.taken[..]))
            .zip(&recurring)
            .map(|(t, which)| not_recurring(t, which))
            .collect();
        energy::given_back(&frames, centre.values.len(), w, h)
    };
    let along_vectors = moved.iter().filter(|m| m.along).count();
    let converted: Vec<InCentreUnits> = moved.into_iter().map(|m| m.planes).collect();
    // the moved neighbours' own samples, beside the accumulation's, only without render
    // passes: with them, the accumulation alone is about 2 dB better on both Blender shots
    // at --temporal 3, where without passes the samples gain 0.2-0.4 dB
    let (blocks, penalties) = if acc.features.planes.is_empty() {
        // each block's samples also carry how badly its frame matched the accumulation
        // around the pixel: a change the second pass's own weights miss (step 4)
        let penalties: Vec<Vec<f32>> = mismatch
            .iter()
            .map(|m| temporal::block_penalty(m, w, h))
            .collect();
        (&converted[..], penalties)
    } else {
        (&[][..], Vec::new())
    };
    drop(mismatch);
    let acc = Held::Given(Box::new(acc));
    let mut out = second_pass(input, acc, blocks, &penalties, given.as_ref(), p)?;
    out.summary.neighbour_frames = converted.len();
    out.summary.motion_vectors = along_vectors;
    Ok(out)
}

impl InCentreUnits<'_> {
    /// The neighbour moved onto the centre: every plane warped along `along` (from motion
    /// vectors) if given, else by the motion its first-pass result shows against the
    /// centre's.
    fn moved_onto<'f>(
        self,
        centre: &Prepared,
        along: Option<&'f temporal::Field>,
    ) -> (InCentreUnits<'static>, Cow<'f, temporal::Field>) {
        let field = match along {
            Some(f) => Cow::Borrowed(f),
            None => {
                let m = temporal::motion(&centre.guide, &self.guide, self.dt);
                Cow::Owned(temporal::per_pixel(&m, centre.width, centre.height))
            }
        };
        let warp = |planes: &[Padded]| {
            Planes::Scaled(
                planes
                    .iter()
                    .map(|pl| temporal::warped(pl, &field))
                    .collect(),
            )
        };
        let moved = InCentreUnits {
            values: warp(&self.values),
            guide: warp(&self.guide),
            features: warp(&self.features),
            dt: self.dt,
        };
        (moved, field)
    }
}

/// The second pass (3.5) of `centre`, a frame prepared from `input`, alone; the result
/// back to the input's values.
pub(crate) fn finish(input: &Image, centre: Held, p: &Params) -> Result<Denoised> {
    let (nc, w, h) = (centre.values.len(), centre.width, centre.height);
    let given = energy::given_back(std::slice::from_ref(&centre.taken), nc, w, h);
    second_pass(input, centre, &[], &[], given.as_ref(), p)
}

/// The frame a second pass filters: lent, when it also serves the frames around it
/// (temporal filtering) and so stays whole, or given, when its working planes (the
/// values, their z and the guide: about nine float planes of an RGB frame) can go as soon
/// as the pass has read them, before the non-local or wide pass and the output's
/// conversion run beside what the pass made. Either way the result is the same.
pub(crate) enum Held<'a> {
    Lent(&'a Prepared),
    Given(Box<Prepared>),
}

impl std::ops::Deref for Held<'_> {
    type Target = Prepared;

    fn deref(&self) -> &Prepared {
        match self {
            Held::Lent(p) => p,
            Held::Given(p) => p,
        }
    }
}

impl Held<'_> {
    /// The values' planes of a given frame, taken from it (none of a lent one).
    fn take_values(&mut self) -> Option<Vec<Padded>> {
        match self {
            Held::Given(p) => Some(std::mem::take(&mut p.values)),
            Held::Lent(_) => None,
        }
    }

    /// Lets the working planes of a given frame go (a lent one is kept).
    fn release(&mut self) {
        if let Held::Given(p) = self {
            p.values = Vec::new();
            p.z = Vec::new();
            p.guide = Vec::new();
        }
    }

    /// The feature planes of a given frame, taken from it (none of a lent one, which keeps
    /// them).
    fn take_features(&mut self) -> Option<Vec<Padded>> {
        match self {
            Held::Given(p) => Some(std::mem::take(&mut p.features.planes)),
            Held::Lent(_) => None,
        }
    }
}

/// The second pass of `centre`, taking samples also from `converted`, neighbouring frames
/// already in the centre's units (section 5), each with its [`temporal::block_penalty`]
/// in `penalties` (one per neighbour, or none); `given` is added to its result
/// ([`energy::given_back`]).
fn second_pass(
    input: &Image,
    mut centre: Held,
    converted: &[InCentreUnits],
    penalties: &[Vec<f32>],
    given: Option<&energy::Given>,
    p: &Params,
) -> Result<Denoised> {
    let (w, h) = (centre.width, centre.height);
    let nc = centre.values.len();
    let other_inputs: Vec<pass::OtherInput> = converted
        .iter()
        .enumerate()
        .map(|(k, o)| pass::OtherInput {
            values: &o.values,
            guide: &o.guide,
            features: &o.features,
            dt: o.dt,
            penalty: penalties.get(k).map(|m| &m[..]),
        })
        .collect();
    // a frame given to the pass lends it its values' planes for its results
    let mut values = centre.take_values();
    // 3.5, pass 2: the growing window, with the albedo regression (4.3) if there is an
    // albedo; its result back to the input's values
    let second_pass = PassInput {
        // (empty when taken)
        values: &centre.values,
        z: &centre.z,
        inv_sigma: &centre.inv_sigma,
        features: &centre.features.planes,
        regression: centre.features.regression(nc),
        target: &centre.features.target,
        others: &other_inputs,
        width: w,
        height: h,
    };
    let mut noisy_mask = vec![0u8; w * h];
    let windows = (p.window, p.max_window);
    let space = centre.space.clone();
    // 5: the guide, too, from every frame where it matches
    let mut merged = Vec::new();
    let guide = if other_inputs.is_empty() {
        &centre.guide[..]
    } else {
        let others: Vec<&[Padded]> = other_inputs.iter().map(|o| o.guide).collect();
        merged = temporal::merged_guide(&centre.guide, &others, &centre.inv_sigma);
        &merged[..]
    };
    // 3.5, pass 3: the non-local pass, where the texture it gives way to was measured
    let non_local = !centre.texture.is_empty();
    let wide = centre.features.wide(nc).is_some();
    // straight to the input's values when nothing follows the pass
    let direct = !wide && given.is_none() && !non_local;
    let noisy = &mut noisy_mask[..];
    let mut out = if direct {
        let finish = |u: f32| space.to_output(u);
        second_pass_into(&second_pass, guide, &mut values, windows, p, noisy, finish)?
    } else {
        let finish = |u: f32| space.to_linear(u);
        second_pass_into(&second_pass, guide, &mut values, windows, p, noisy, finish)?
    };
    drop(merged);
    centre.release();
    match centre.features.wide(nc) {
        _ if direct => {}
        None => {
            if non_local {
                let sigma_i = p.sigma_i as f32;
                let (inv, tex) = (&centre.inv_sigma, &centre.texture);
                nonlocal::non_local(&mut out, w, h, inv, sigma_i, tex);
            }
            give_back(&mut out, given, &space);
        }
        Some(wide) => {
            // 4.4: the wide pass on the linear working values (divided by the albedo, for
            // an RGB beauty), then back to the input's
            if let Some(d) = &wide.demodulate {
                d.divide(&mut out);
            }
            // its copy of the guards is all the iterations read of the feature planes: a
            // given frame's go into it one by one
            let guards = if let Held::Lent(_) = centre {
                wide::Guards::new(&wide.guards, w, h)
            } else {
                let inv_tolerance = wide.guards.iter().map(|g| g.inv_tolerance).collect();
                drop(wide);
                let planes = centre.take_features().unwrap_or_default();
                wide::Guards::of_planes(planes, inv_tolerance, w, h)
            };
            wide::wide_pass_guarded(&mut out, w, h, &guards);
            drop(guards);
            if let Some(d) = centre.features.demodulation(nc) {
                d.multiply(&mut out);
            }
            give_back(&mut out, given, &space);
        }
    }
    let firefly_mask = centre.firefly_mask.clone();
    let mut denoised = Denoised::new(input, out, noisy_mask, firefly_mask, centre.counts);
    denoised.summary.albedo_clamped = centre.features.albedo_clamped;
    denoised.summary.neighbour_frames = other_inputs.len();
    Ok(denoised)
}

/// The second pass's results, `finish` of each: over the `values` of a frame given to the
/// pass (taken out of them), or into planes of their own for a lent frame (`None`).
fn second_pass_into<F: Fn(f32) -> f32 + Sync>(
    input: &PassInput,
    guide: &[Padded],
    values: &mut Option<Vec<Padded>>,
    windows: (usize, usize),
    p: &Params,
    noisy: &mut [u8],
    finish: F,
) -> Result<Vec<Vec<f32>>> {
    let (w, h) = (input.width, input.height);
    match values {
        Some(values) => {
            pass::run_over_values(input, guide, values, windows, p, Some(noisy), finish)?;
            Ok(std::mem::take(values)
                .into_par_iter()
                .map(Padded::into_unpadded)
                .collect())
        }
        None => {
            let mut out: Vec<Vec<f32>> = vec![vec![0f32; w * h]; guide.len()];
            let outputs = Outputs {
                planes: out
                    .iter_mut()
                    .map(|o| o.chunks_exact_mut(w).collect())
                    .collect(),
                sharp: None,
                noisy: Some(noisy),
            };
            pass::run(input, guide, windows, p, outputs, finish)?;
            Ok(out)
        }
    }
}

/// Adds to each linear working value of `out` what `given` gives it
/// ([`energy::add`]), and takes it to the input's values.
fn give_back(out: &mut [Vec<f32>], given: Option<&energy::Given>, space: &Working) {
    for (c, plane) in out.iter_mut().enumerate() {
        let given = given.map(|g| g.plane(c));
        let given = given.as_deref();
        plane.par_iter_mut().enumerate().for_each(|(i, v)| {
            let linear = match given {
                Some(g) => energy::add(*v, g[i]),
                None => *v,
            };
            *v = space.linear_to_output(linear);
        });
    }
}

/// How far the change of one input sample can travel in the default preset (docs/algorithm.md 3.7), in pixels
/// (Chebyshev distance), as long as the image-wide statistics (the exposure and the noise
/// correlation, both made robust to a few samples) do not change: the firefly stage moves
/// pixels up to 3 away (a blob centre 2 away moves its 3×3 core); the noise level reads
/// second differences (1) averaged over 7×7 (3) of those, so up to 7; the first guide is a
/// 3×3 mean (4); the first pass (window 7) reads guide and values 3 away and its centre's
/// noise level, so its result moves up to max(7, 4 + 3) = 7; the second pass reads that
/// result `max_window / 2` away: 7 + 4 = 11 at the defaults (a 23×23 window). Without
/// render passes the guide is the first pass's result moved towards its sharp one by a
/// 7×7 mean of their difference (3 more): 14 at the defaults, also with a normal pass
/// alone or an albedo that carries no information (4.4), and the non-local pass reads the
/// second pass's result 7 further (offsets up to 4, patches of radius 3): 21. With an
/// `albedo` that carries
/// information there is no such move, and the wide pass reads
/// the second pass's result 31 (1 + 2 + 4 + 8 + 16) further: 42 at the defaults. Where
/// fireflies gather, the light they lost comes back spread over 24 pixels, in a share
/// counted from the fireflies up to 24 pixels around each (3.3): a sample's change moves
/// the fireflies up to 3 away, their count up to 27 away, and so what comes back up to 51
/// away, the radius in either case.
pub fn influence_radius(p: &Params, albedo: bool) -> usize {
    let noise = 3 + 1 + 3;
    let first = (noise).max(4 + FIRST_PASS_WINDOW.min(p.max_window) / 2);
    let guide = if albedo {
        first
    } else {
        first + detail::DETAIL_RADIUS
    };
    let second = noise.max(guide + p.max_window / 2);
    let filtered = if albedo {
        second + wide::REACH
    } else {
        second + nonlocal::REACH
    };
    filtered.max(3 + 2 * energy::RADIUS)
}
