//! The whole paper pipeline on one image (docs/algorithm.md 1.1–1.6): per colour channel,
//! input hygiene ([`crate::sanitize`]), firefly replacement ([`crate::firefly`]), the noise
//! mask ([`crate::noise`]) and reconstruction ([`crate::filter`]). Alpha passes through.
//!
//! Every step hands out output rows to rayon and computes each pixel from the input alone,
//! so the result does not depend on the number of threads.

use crate::error::Result;
use crate::image::Image;
use crate::params::Params;
use crate::sanitize::Counts;
use crate::{filter, firefly, noise, sanitize};

/// What a run found, for the summary line and for scripts.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Report {
    pub width: usize,
    pub height: usize,
    /// Pixels where at least one channel was flagged noisy.
    pub noisy_pixels: usize,
    /// Pixels where at least one channel was a firefly.
    pub firefly_pixels: usize,
    /// Samples (pixel × channel) that were NaN or ±Inf.
    pub non_finite: usize,
    /// Finite samples below 0.
    pub negative: usize,
}

impl Report {
    /// The report of a run from its 0/255 masks and the hygiene counts.
    pub fn from_masks(
        width: usize,
        height: usize,
        noisy_mask: &[u8],
        firefly_mask: &[u8],
        counts: Counts,
    ) -> Report {
        let count = |m: &[u8]| m.iter().filter(|&&b| b != 0).count();
        Report {
            width,
            height,
            noisy_pixels: count(noisy_mask),
            firefly_pixels: count(firefly_mask),
            non_finite: counts.non_finite,
            negative: counts.negative,
        }
    }

    /// Share of noisy pixels, in percent.
    pub fn noisy_percent(&self) -> f64 {
        let n = self.width * self.height;
        if n == 0 {
            0.0
        } else {
            100.0 * self.noisy_pixels as f64 / n as f64
        }
    }
}

/// The output of [`denoise`].
#[derive(Clone, Debug)]
pub struct Denoised {
    pub image: Image,
    /// 255 where any channel was noisy, else 0; row-major, one byte per pixel.
    pub noisy_mask: Vec<u8>,
    /// 255 where any channel was a firefly, else 0.
    pub firefly_mask: Vec<u8>,
    pub report: Report,
}

/// Runs the model with `params` on every colour channel of `input`: the paper's method for
/// [`crate::params::Mode::Paper`], the default mode ([`crate::adaptive`]) otherwise.
pub fn denoise(input: &Image, params: &Params) -> Result<Denoised> {
    if params.mode == crate::params::Mode::Adaptive {
        return crate::adaptive::denoise(input, params);
    }
    params.validate()?;
    let (w, h) = (input.width, input.height);
    let n = w * h;
    let mut noisy_mask = vec![0u8; n];
    let mut firefly_mask = vec![0u8; n];
    let mut counts = Counts::default();
    let mut clean = vec![0f32; n];
    let mut a1 = vec![0f32; n];
    let mut channel_mask = vec![0u8; n];
    let mut color = Vec::with_capacity(input.color.len());
    for plane in &input.color {
        counts += sanitize::sanitize(plane, w, h, params.window, &mut clean);
        firefly::replace_fireflies(
            &clean,
            w,
            h,
            params.window,
            params.firefly_k,
            &mut a1,
            &mut channel_mask,
        );
        merge(&mut firefly_mask, &channel_mask);
        noise::noise_mask(
            &a1,
            w,
            h,
            params.window,
            params.threshold,
            &mut channel_mask,
        );
        merge(&mut noisy_mask, &channel_mask);
        let mut out = vec![0f32; n];
        filter::reconstruct(&a1, &channel_mask, w, h, params, &mut out);
        color.push(out);
    }
    let report = Report::from_masks(w, h, &noisy_mask, &firefly_mask, counts);
    let image = Image {
        color,
        ..input.clone_without_color()
    };
    Ok(Denoised {
        image,
        noisy_mask,
        firefly_mask,
        report,
    })
}

fn merge(acc: &mut [u8], channel: &[u8]) {
    for (a, &c) in acc.iter_mut().zip(channel) {
        if c != 0 {
            *a = 255;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::Transfer;

    #[test]
    fn constant_image_is_unchanged() {
        let img = Image::new(
            7,
            5,
            vec![vec![77.0; 35]; 3],
            Some(vec![128.0; 35]),
            Transfer::Srgb255,
        )
        .unwrap();
        let d = denoise(&img, &Params::PAPER).unwrap();
        assert_eq!(d.image, img);
        assert_eq!(d.report.noisy_pixels, 0);
        assert_eq!(d.report.firefly_pixels, 0);
    }

    #[test]
    fn alpha_passes_through_and_masks_merge_channels() {
        let mut r = vec![10.0; 25];
        r[12] = 200.0;
        let g = vec![10.0; 25];
        let alpha: Vec<f32> = (0..25).map(|v| v as f32).collect();
        let img = Image::new(
            5,
            5,
            vec![r, g.clone(), g],
            Some(alpha.clone()),
            Transfer::Srgb255,
        )
        .unwrap();
        let d = denoise(&img, &Params::PAPER).unwrap();
        assert_eq!(d.image.alpha.as_deref(), Some(&alpha[..]));
        assert_eq!(d.noisy_mask[12], 255);
        assert_eq!(d.report.noisy_pixels, 1);
        // the noisy centre becomes the mean of its clean neighbours
        assert_eq!(d.image.color[0][12], 10.0);
        assert_eq!(d.image.color[1], vec![10.0; 25]);
    }

    #[test]
    fn invalid_params_are_refused() {
        let img = Image::new(1, 1, vec![vec![1.0]], None, Transfer::Linear).unwrap();
        let p = Params {
            window: 4,
            ..Params::PAPER
        };
        assert!(denoise(&img, &p).unwrap_err().is_usage());
    }
}
