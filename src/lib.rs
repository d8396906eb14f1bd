//! awam: a denoiser for Monte Carlo renders after the fuzzy AWAM-MC model ("fuzzy model for
//! noise removal in Monte Carlo rendering, based on aggregation functions and an adaptive
//! window size").
//!
//! Two presets run the model ([`Preset`]): `paper`, the method read literally, and
//! `default`, the model made a Monte Carlo denoiser. `docs/algorithm.md` in the repository
//! explains both, stage by stage; each stage is a file named after it, in `src/paper/` and
//! `src/default/`.
//!
//! ```no_run
//! use awam::{io, Params};
//! # fn main() -> awam::Result<()> {
//! let mut decoded = io::read(std::path::Path::new("frame.exr"), io::DEFAULT_MAX_PIXELS)?;
//! let out = awam::denoise(&decoded.image, &Params::DEFAULT)?;
//! println!("{} noisy pixels", out.summary.noisy_pixels);
//! io::write(std::path::Path::new("clean.exr"), &out.image, Some(&mut decoded.source))?;
//! # Ok(())
//! # }
//! ```
//!
//! The public API: [`denoise`] with [`Params`] and [`Preset`], [`denoise_guided`] with a
//! renderer's [`Guides`] (albedo, normals), [`denoise_in_bands`] for a frame too large
//! to filter whole (the same output), [`denoise_temporal`] with the [`Frame`]s
//! around one of a sequence, [`Image`], [`io`] (PNG and OpenEXR read and
//! write, the only code that knows file formats: [`io::read_layer`] picks the beauty of a
//! multilayer EXR, [`io::read_passes`] its render passes), [`Method`] (awam and the four
//! classical baselines behind one call) and [`eval`] (the paper's metrics and the method
//! comparison `awam eval` prints). Everything else is private.
#![deny(unsafe_code)]
#![warn(missing_docs)]

mod bands;
mod baselines;
mod color;
mod cpu;
mod default;
mod error;
pub mod eval;
mod guides;
mod image;
pub mod io;
mod method;
mod output;
mod paper;
mod params;
mod sanitize;
mod stats;

#[cfg(feature = "cli")]
#[doc(hidden)]
pub mod cli;

#[doc(hidden)]
pub mod bench;

pub use crate::error::{Error, Result};
pub use crate::guides::Guides;
pub use crate::image::{Image, Transfer};
pub use crate::method::Method;
pub use crate::output::{Denoised, Summary};
pub use crate::params::{Params, Preset};

/// Denoises every colour channel of `input` with `params` (alpha passes through): the
/// paper's method for [`Preset::Paper`], the default preset's pipeline for
/// [`Preset::Default`]. Fails only on invalid parameters, or on a colour layout a preset
/// does not take (the default preset takes 1 to 4 colour channels). An image of no pixels
/// (0 wide or 0 high) comes back as it is, with empty masks.
///
/// The output is the same, bit for bit, for any number of rayon threads and on every
/// instruction set.
pub fn denoise(input: &Image, params: &Params) -> Result<Denoised> {
    denoise_guided(input, &Guides::NONE, params)
}

/// [`denoise`] guided by a renderer's feature buffers ([`Guides`]: albedo, normals), which
/// the default preset uses where they help; the paper preset's method has none and ignores
/// them. Fails also when a guide's size differs from the image's.
pub fn denoise_guided(input: &Image, guides: &Guides, params: &Params) -> Result<Denoised> {
    params.validate()?;
    guides.check(input.width, input.height)?;
    if let Some(empty) = nothing_to_filter(input) {
        return Ok(empty);
    }
    match params.preset {
        Preset::Paper => paper::run(input, params),
        Preset::Default => default::run(input, guides, params),
    }
}

/// The result for an image of no pixels (0 wide or 0 high), which every stage would have
/// to treat apart: the image itself, with empty masks.
fn nothing_to_filter(input: &Image) -> Option<Denoised> {
    (input.pixels() == 0).then(|| {
        let counts = sanitize::Counts::default();
        Denoised::new(input, input.color.clone(), Vec::new(), Vec::new(), counts)
    })
}

/// [`denoise_guided`] of an `input` and `guides` it may let go, with the same output: the
/// default preset frees the input's colour planes as soon as it has made its working
/// planes from them, a frame less at its peak, and the guides once it has made its
/// feature planes from them (the paper preset reads the input to its last stage). For a
/// caller that does not need them after filtering, as the command line.
pub fn denoise_owned(input: Image, guides: Guides, params: &Params) -> Result<Denoised> {
    owned(input, std::borrow::Cow::Owned(guides), params)
}

/// [`denoise_owned`] with guides lent or given.
fn owned(input: Image, guides: std::borrow::Cow<Guides>, params: &Params) -> Result<Denoised> {
    params.validate()?;
    guides.check(input.width, input.height)?;
    if let Some(empty) = nothing_to_filter(&input) {
        return Ok(empty);
    }
    match params.preset {
        Preset::Paper => paper::run(&input, params),
        Preset::Default => default::run_owned(input, guides, params),
    }
}

/// [`denoise_guided`] a band of `rows` rows at a time: the same output, bit for bit, for
/// any `rows` (at least 1), in working memory that follows `rows` plus twice
/// [`band_halo`] rather than the frame's height. Each band is filtered with the
/// [`band_halo`] rows above and below it that its pixels read, so smaller bands redo more
/// work: this is for frames whose working planes would not fit whole (a 16384×16384
/// frame). The default preset first measures its image-wide statistics (exposure, noise
/// correlation and, with render passes, the median noise level) on the whole frame, band
/// by band. Fails as [`denoise_guided`] does, and for `rows` = 0.
pub fn denoise_in_bands(
    input: &Image,
    guides: &Guides,
    params: &Params,
    rows: usize,
) -> Result<Denoised> {
    in_bands(bands::Frame::Lent(input), guides, params, rows)
}

/// [`denoise_in_bands`] of an `input` it may let go, with the same output: each band's
/// result goes into the input's own colour planes once no later band reads those rows,
/// so the frame's result takes no planes of its own (a frame less at the peak). For a
/// caller that does not need the input after filtering it, as the command line.
pub fn denoise_in_bands_owned(
    input: Image,
    guides: &Guides,
    params: &Params,
    rows: usize,
) -> Result<Denoised> {
    in_bands(bands::Frame::Given(input), guides, params, rows)
}

fn in_bands(
    input: bands::Frame,
    guides: &Guides,
    params: &Params,
    rows: usize,
) -> Result<Denoised> {
    let image = input.image();
    params.validate()?;
    guides.check(image.width, image.height)?;
    if rows == 0 {
        return Err(Error::InvalidParameter(
            "a band needs at least one row".into(),
        ));
    }
    if rows >= image.height || image.pixels() == 0 {
        return match input {
            bands::Frame::Lent(image) => denoise_guided(image, guides, params),
            bands::Frame::Given(image) => owned(image, std::borrow::Cow::Borrowed(guides), params),
        };
    }
    match params.preset {
        Preset::Paper => {
            let bands = bands::bands(image.height, rows, bands::halo(params));
            bands::assemble(input, &Guides::NONE, &bands, 0, |image, _| {
                paper::run(image, params)
            })
        }
        Preset::Default => default::bands::run(input, guides, params, rows),
    }
}

/// How many rows above and below its own each band of [`denoise_in_bands`] reads under
/// `params`: how far the change of one sample can travel (docs/algorithm.md 3.7).
pub fn band_halo(params: &Params) -> usize {
    bands::halo(params)
}

/// One frame of a sequence made ready for temporal filtering ([`denoise_temporal`]): the
/// default preset's stages up to its second pass, which reads this frame's samples when
/// it filters this frame or one near it.
pub struct Frame {
    prepared: default::Prepared,
    /// The render passes it was prepared with: its accumulation is prepared with them again.
    guides: Guides,
    params: Params,
}

impl Frame {
    /// Takes `input` (with its `guides`) through the default preset's stages before its
    /// second pass. Fails as [`denoise_guided`] does, for any preset but the default (the
    /// paper's method filters one image), and for an image of no pixels.
    pub fn prepare(input: &Image, guides: &Guides, params: &Params) -> Result<Frame> {
        params.validate()?;
        guides.check(input.width, input.height)?;
        if params.preset != Preset::Default {
            return Err(Error::InvalidParameter(
                "temporal filtering needs the default preset (the paper's method filters one image)"
                    .into(),
            ));
        }
        if input.pixels() == 0 {
            return Err(Error::InvalidParameter(
                "an image of no pixels has no frame to prepare".into(),
            ));
        }
        Ok(Frame {
            prepared: default::prepare(input, guides, params, None)?,
            guides: guides.clone(),
            params: *params,
        })
    }
}

/// Where each pixel of `frames[from]` is in `frames[to]`, following the motion vectors of
/// every frame on the way ([`Guides::motion`]); `None` where one of them is missing, has
/// none, or is of another size.
fn along_vectors<'a>(
    frames: &[Option<&'a Frame>],
    from: usize,
    to: usize,
    params: &Params,
) -> Option<Vec<(i32, i32)>> {
    let usable = |f: Option<&'a Frame>| f.filter(|f| f.params == *params);
    let me = usable(frames.get(from).copied().flatten())?;
    let size = (me.prepared.width(), me.prepared.height());
    let forward = to > from;
    let places: Vec<usize> = if forward {
        (from..to).collect()
    } else {
        (to + 1..=from).rev().collect()
    };
    // forward the vectors to the next frame, backward those to the previous
    let (x, y) = if forward { (2, 3) } else { (0, 1) };
    let mut steps = Vec::with_capacity(places.len());
    for place in places {
        let f = usable(frames.get(place).copied().flatten())?;
        if (f.prepared.width(), f.prepared.height()) != size {
            return None;
        }
        let motion = f.guides.motion.as_ref()?;
        steps.push((&motion[x][..], &motion[y][..]));
    }
    Some(default::along_vectors(&steps, size.0, size.1))
}

/// Denoises `input`, a frame of a sequence, with samples from the frames around it
/// (docs/algorithm.md section 5): `frames[centre]` is `input` [prepared](Frame::prepare),
/// and each other entry the frame that many places away in the sequence, or `None` where
/// there is none (before the first frame, after the last, or one that could not be read).
/// Each neighbour is moved onto the frame along the motion vectors of the frames between
/// them ([`Guides::motion`]) where each of them has them, else by the motion its picture
/// shows, averaged in
/// where it then matches, and lends its samples to the second pass weighed like the
/// window's own, so what moved is not averaged in. A neighbour whose
/// size, colour channels, render passes or parameters differ from `input`'s is left out;
/// [`Summary::neighbour_frames`] says how many were used, [`Summary::motion_vectors`] how
/// many of them followed motion vectors. With no neighbour the result
/// is [`denoise_guided`]'s, bit for bit.
///
/// Fails when `frames[centre]` is missing or was prepared with other parameters than
/// `params`, or is not `input`'s size.
pub fn denoise_temporal(
    input: &Image,
    frames: &[Option<&Frame>],
    centre: usize,
    params: &Params,
) -> Result<Denoised> {
    params.validate()?;
    let me = frames.get(centre).copied().flatten().ok_or_else(|| {
        Error::InvalidParameter(format!("the frame at place {centre} is missing"))
    })?;
    if me.params != *params {
        return Err(Error::InvalidParameter(
            "the frame was prepared with other parameters".into(),
        ));
    }
    if (input.width, input.height) != (me.prepared.width(), me.prepared.height()) {
        return Err(Error::Mismatch(format!(
            "the frame was prepared from a {}x{} image, not {}x{}",
            me.prepared.width(),
            me.prepared.height(),
            input.width,
            input.height
        )));
    }
    let others: Vec<default::Neighbour> = frames
        .iter()
        .enumerate()
        .filter_map(|(i, f)| {
            let f = f.filter(|f| f.params == *params)?;
            (i != centre).then(|| default::Neighbour {
                frame: &f.prepared,
                guides: &f.guides,
                dt: i.abs_diff(centre),
                along: along_vectors(frames, centre, i, params),
            })
        })
        .collect();
    default::finish_temporal(input, &me.guides, &me.prepared, &others, params)
}
