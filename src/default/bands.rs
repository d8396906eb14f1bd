//! The default preset in bands of rows (docs/algorithm.md 3.7): its image-wide statistics
//! measured on the whole frame, band by band, and then every band filtered with them.

use super::planes::Padded;
use super::{correlation, features, working, Globals, Working};
use crate::bands::{assemble, bands, halo, Band, Frame};
use crate::error::Result;
use crate::guides::Guides;
use crate::image::Image;
use crate::output::Denoised;
use crate::params::Params;

/// The default preset's output for `input` (lent or given, [`Frame`]) with its `guides`,
/// filtered in bands of `rows` rows: the whole frame's, bit for bit.
pub(crate) fn run(input: Frame, guides: &Guides, p: &Params, rows: usize) -> Result<Denoised> {
    let image = input.image();
    let bands = bands(image.height, rows, halo(p));
    let given = globals(image, guides, p, &bands);
    let clamped = guides.albedo.as_deref().map_or(0, features::clamped);
    assemble(input, guides, &bands, clamped, |image, guides| {
        let frame = super::prepare(image, guides, p, Some(&given))?;
        super::finish(image, super::Held::Given(Box::new(frame)), p)
    })
}

/// Rows `own` of each plane of `planes`.
fn own_rows<'a>(planes: &'a [Padded], own: &std::ops::Range<usize>) -> Vec<&'a [f32]> {
    planes
        .iter()
        .flat_map(|p| p.rows().into_iter().skip(own.start).take(own.len()))
        .collect()
}

/// The image-wide statistics of `input` (with `guides`) under `p`, measured over `bands`
/// (held with [`halo`] rows around) as [`super::prepare`] measures them on the whole frame:
/// each sums, or lists in raster order, what each band's own rows give.
pub(crate) fn globals(input: &Image, guides: &Guides, p: &Params, bands: &[Band]) -> Globals {
    let (w, h) = (input.width, input.height);
    let cut = |band: &Band| crate::bands::cut_image(input, &band.held);
    // 3.1: the exposure, a median's exponent: the histogram of every band's own rows
    let mut hist = [0u64; 256];
    for band in bands {
        let (linear, _) = working::linear_planes(&cut(band), 0);
        let part = working::exposure_histogram(&own_rows(&linear, &band.own()));
        hist.iter_mut().zip(part).for_each(|(a, b)| *a += b);
    }
    let scale = working::scale_of(&hist);
    // 3.2: the energies of the sampled pixels of every band's own rows, in raster order
    let mut pairs = Vec::new();
    for band in bands {
        let (_, entered) = Working::enter(&cut(band), 0, p.kappa, Some(scale));
        pairs.extend(correlation::sampled_energies(
            &entered.z,
            w,
            h,
            band.held.start,
            band.rows.clone(),
        ));
    }
    let rho = correlation::correlation_of(&pairs);
    drop(pairs);
    // 4.1: with render passes, the median noise level (before any loosening) of every
    // pixel, and how many pixels the albedo's spread reaches the full loosening at
    let (mut noise, mut albedo_carries) = (0.0, false);
    if guides.has_features() {
        let mut levels = Vec::with_capacity(w * h);
        let mut edges = 0;
        for band in bands {
            let image = cut(band);
            let own = band.own();
            let (_, mut entered) = Working::enter(&image, p.max_window / 2, p.kappa, Some(scale));
            let (bh, accumulated) = (image.height, false);
            let (_, _, inv_sigma) = super::cleaned(
                &mut entered.linear,
                &mut entered.z,
                (w, bh),
                p,
                rho,
                accumulated,
            );
            levels.extend_from_slice(&inv_sigma[own.start * w..own.end * w]);
            if let Some(albedo) = &guides.albedo {
                let albedo = crate::bands::cut_planes(albedo, w, &band.held);
                let spread = features::albedo_spread(&albedo, w, bh, p.max_window / 2);
                edges += features::edge_pixels(&spread[own.start * w..own.end * w]);
            }
        }
        noise = features::median_noise(&levels, p.sigma_i as f32);
        albedo_carries = guides.albedo.is_some() && features::carries(edges, w * h);
    }
    Globals {
        scale,
        rho,
        noise,
        albedo_carries,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::Transfer;

    /// A frame whose top half has noise blurred over 3×3 pixels (as a wide pixel filter
    /// makes it) and whose bottom half has white noise, with an albedo whose only edge is
    /// a short one near the top.
    fn two_halves() -> (Image, Guides) {
        let (w, h) = (80, 96);
        // the test planes' noise, less their gradient and outliers
        let white: Vec<f32> = crate::default::testing::planes(w, h, 1, 3)
            .swap_remove(0)
            .into_iter()
            .map(|v| v.min(1.0))
            .collect();
        let plane: Vec<f32> = (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                if y < h / 2 && (1..w - 1).contains(&x) && y > 0 {
                    let mut s = 0.0;
                    for dy in 0..3 {
                        for dx in 0..3 {
                            s += white[(y + dy - 1) * w + x + dx - 1];
                        }
                    }
                    0.2 + s / 9.0
                } else {
                    0.2 + white[i]
                }
            })
            .collect();
        let img = Image::new(w, h, vec![plane; 3], None, Transfer::Linear).unwrap();
        let albedo: Vec<f32> = (0..w * h)
            .map(|i| if i / w == 3 && i % w < 10 { 0.9 } else { 0.5 })
            .collect();
        let guides = Guides {
            albedo: Some(vec![albedo; 3]),
            ..Guides::NONE
        };
        (img, guides)
    }

    #[test]
    fn band_by_band_statistics_are_the_whole_frames() {
        let (img, guides) = two_halves();
        let p = Params::DEFAULT;
        let (w, h) = (img.width, img.height);
        let (space, mut entered) = Working::enter(&img, p.max_window / 2, p.kappa, None);
        let rho = correlation::noise_correlation(&entered.z, w, h);
        let (_, _, inv) =
            super::super::cleaned(&mut entered.linear, &mut entered.z, (w, h), &p, rho, false);
        let noise = features::median_noise(&inv, p.sigma_i as f32);
        let spread =
            features::albedo_spread(guides.albedo.as_ref().unwrap(), w, h, p.max_window / 2);
        let carries = features::carries(features::edge_pixels(&spread), w * h);
        assert!(carries && rho > 1.0, "rho {rho}");
        for rows in [1, 9, 50, h] {
            let g = globals(&img, &guides, &p, &bands(h, rows, halo(&p)));
            assert_eq!(g.scale, space.scale(), "{rows}");
            assert_eq!(g.rho, rho, "{rows}");
            assert_eq!(g.noise, noise, "{rows}");
            assert_eq!(g.albedo_carries, carries, "{rows}");
        }
        // a band alone would measure otherwise: its own correlation, and no albedo edge
        let bottom = Band {
            held: h / 2..h,
            rows: h / 2..h,
        };
        let cut = crate::bands::cut_image(&img, &bottom.held);
        let cut_guides = crate::bands::cut_guides(&guides, w, &bottom.held);
        let all = [Band {
            held: 0..cut.height,
            rows: 0..cut.height,
        }];
        let alone = globals(&cut, &cut_guides, &p, &all);
        assert_ne!(alone.rho, rho);
        assert!(!alone.albedo_carries);
    }
}
