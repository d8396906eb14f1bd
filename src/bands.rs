//! Filtering a frame in bands of rows (docs/algorithm.md 3.7): each band is filtered with
//! the rows around it that its pixels read, and gives back only its own rows, so the
//! working memory follows the band's height rather than the frame's.
//!
//! Every stage of both presets reads a bounded neighbourhood ([`halo`]), so a pixel
//! farther than the halo from a band's cut edges cannot tell the band from the frame; the
//! image-wide statistics of the default preset are measured on the whole frame first
//! (`default::bands`). The result is the whole frame's, bit for bit.

use crate::error::{Error, Result};
use crate::guides::Guides;
use crate::image::Image;
use crate::output::Denoised;
use crate::params::{Params, Preset};
use crate::sanitize::Counts;
use std::ops::Range;

/// The rows of a frame one band holds: `held`, the band's own `rows` with up to `halo`
/// rows on either side (as far as the frame has them).
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct Band {
    pub(crate) held: Range<usize>,
    pub(crate) rows: Range<usize>,
}

impl Band {
    /// The band's own rows, counted from the first row it holds.
    pub(crate) fn own(&self) -> Range<usize> {
        self.rows.start - self.held.start..self.rows.end - self.held.start
    }
}

/// The bands of `rows` rows (the last may be shorter) that cover `height` rows, each held
/// with `halo` rows around.
pub(crate) fn bands(height: usize, rows: usize, halo: usize) -> Vec<Band> {
    let rows = rows.max(1);
    (0..height)
        .step_by(rows)
        .map(|y0| {
            let y1 = (y0 + rows).min(height);
            Band {
                held: y0.saturating_sub(halo)..(y1 + halo).min(height),
                rows: y0..y1,
            }
        })
        .collect()
}

/// Rows `held` of every plane of `planes` (each `width` wide).
pub(crate) fn cut_planes(planes: &[Vec<f32>], width: usize, held: &Range<usize>) -> Vec<Vec<f32>> {
    planes
        .iter()
        .map(|p| p[held.start * width..held.end * width].to_vec())
        .collect()
}

/// Rows `held` of `input`.
pub(crate) fn cut_image(input: &Image, held: &Range<usize>) -> Image {
    let w = input.width;
    Image {
        width: w,
        height: held.len(),
        color: cut_planes(&input.color, w, held),
        alpha: input
            .alpha
            .as_ref()
            .map(|a| a[held.start * w..held.end * w].to_vec()),
        transfer: input.transfer,
    }
}

/// Rows `held` of the albedo and normal passes of `guides` (a frame filtered alone reads
/// no motion vectors).
pub(crate) fn cut_guides(guides: &Guides, width: usize, held: &Range<usize>) -> Guides {
    Guides {
        albedo: guides.albedo.as_ref().map(|p| cut_planes(p, width, held)),
        normal: guides.normal.as_ref().map(|p| cut_planes(p, width, held)),
        motion: None,
    }
}

/// How many rows above and below its own a band must hold for its rows to come out as the
/// whole frame's under `p`: the distance the preset's stages read, chained (3.7).
pub(crate) fn halo(p: &Params) -> usize {
    match p.preset {
        // the input's cleaning, the firefly test and the noise mask each read the m×m
        // window (m = --window), and the reconstruction up to --max-window
        Preset::Paper => 3 * (p.window / 2) + p.max_window / 2,
        Preset::Default => crate::default::influence_radius(p, false)
            .max(crate::default::influence_radius(p, true)),
    }
}

/// The frame a band filter reads its bands from: lent, or given to it, whose colour planes
/// then take the result in their rows once no later band reads them.
pub(crate) enum Frame<'a> {
    Lent(&'a Image),
    Given(Image),
}

impl Frame<'_> {
    pub(crate) fn image(&self) -> &Image {
        match self {
            Frame::Lent(image) => image,
            Frame::Given(image) => image,
        }
    }
}

/// The frame `input` filtered band by band: `filter` takes each band (its held rows of
/// the input and of `guides`) and gives back its result, whose own rows are put together:
/// in planes of their own for a lent frame, and for a given one in its own colour planes,
/// each band's rows once the next band, the last to read them when bands are at least
/// as tall as their halo, is filtered (a band's rows wait for as many bands as read them).
/// The masks are put together likewise, and the summary counted on the whole frame: the
/// hygiene counts of `input` and `albedo_clamped`.
pub(crate) fn assemble(
    mut input: Frame,
    guides: &Guides,
    bands: &[Band],
    albedo_clamped: usize,
    mut filter: impl FnMut(&Image, &Guides) -> Result<Denoised>,
) -> Result<Denoised> {
    let (w, n, nc) = {
        let image = input.image();
        (image.width, image.pixels(), image.color.len())
    };
    let mut counts = Counts::default();
    for plane in &input.image().color {
        counts += crate::sanitize::count(plane);
    }
    let mut color = match input {
        Frame::Lent(_) => vec![vec![0f32; n]; nc],
        Frame::Given(_) => Vec::new(),
    };
    let mut noisy = vec![0u8; n];
    let mut fireflies = vec![0u8; n];
    // the own rows of bands filtered but not yet written over a given frame: their first
    // row and, per plane, those rows
    let mut pending: std::collections::VecDeque<(Range<usize>, Vec<Vec<f32>>)> = Default::default();
    for (k, band) in bands.iter().enumerate() {
        let image = cut_image(input.image(), &band.held);
        let band_guides = cut_guides(guides, w, &band.held);
        let out = filter(&image, &band_guides)?;
        drop(image);
        let own = band.own();
        let (from, to) = (
            own.start * w..own.end * w,
            band.rows.start * w..band.rows.end * w,
        );
        if out.image.color.len() != nc {
            return Err(Error::Mismatch(
                "a band came back with another number of colour planes".into(),
            ));
        }
        noisy[to.clone()].copy_from_slice(&out.noisy_mask[from.clone()]);
        fireflies[to.clone()].copy_from_slice(&out.firefly_mask[from.clone()]);
        match &mut input {
            Frame::Lent(_) => {
                for (dst, src) in color.iter_mut().zip(&out.image.color) {
                    dst[to.clone()].copy_from_slice(&src[from.clone()]);
                }
            }
            Frame::Given(image) => {
                let rows = out.image.color.iter().map(|p| p[from.clone()].to_vec());
                pending.push_back((band.rows.clone(), rows.collect()));
                // rows above the next band's are read by no band after this one
                let read_from = bands.get(k + 1).map_or(usize::MAX, |b| b.held.start);
                while pending.front().is_some_and(|(r, _)| r.end <= read_from) {
                    let (rows, planes) = pending.pop_front().expect("a pending band");
                    for (dst, src) in image.color.iter_mut().zip(planes) {
                        dst[rows.start * w..rows.end * w].copy_from_slice(&src);
                    }
                }
            }
        }
    }
    if let Frame::Given(image) = &mut input {
        debug_assert!(pending.is_empty(), "every band written");
        color = std::mem::take(&mut image.color);
    }
    let mut out = Denoised::new(input.image(), color, noisy, fireflies, counts);
    out.summary.albedo_clamped = albedo_clamped;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bands_cover_every_row_once_with_their_halo() {
        for (height, rows, halo) in [(1, 1, 0), (10, 3, 2), (10, 10, 5), (10, 20, 5), (7, 1, 9)] {
            let b = bands(height, rows, halo);
            let own: Vec<usize> = b.iter().flat_map(|b| b.rows.clone()).collect();
            assert_eq!(own, (0..height).collect::<Vec<_>>());
            for b in &b {
                assert_eq!(b.held.start, b.rows.start.saturating_sub(halo));
                assert_eq!(b.held.end, (b.rows.end + halo).min(height));
                assert!(b.rows.len() <= rows);
            }
        }
        assert!(bands(0, 4, 2).is_empty());
    }
}
