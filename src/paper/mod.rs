//! The `paper` preset: the method read literally (docs/algorithm.md section 1), one step per
//! file. Per colour channel: input hygiene ([`crate::sanitize`]), firefly replacement
//! ([`firefly`]), the noise mask ([`noise`]), and reconstruction ([`filter`]: window growth)
//! with the weights and power mean of [`aggregate`]. Alpha passes through.
//!
//! Every step hands out output rows to rayon and computes each pixel from the input alone,
//! so the result does not depend on the number of threads.

pub(crate) mod aggregate;
pub(crate) mod exp;
pub(crate) mod filter;
pub(crate) mod firefly;
pub(crate) mod interior;
pub(crate) mod noise;

use crate::error::Result;
use crate::image::Image;
use crate::output::{merge_mask, Denoised};
use crate::params::Params;
use crate::sanitize::{self, Counts};

/// Runs the paper's method with `params` (already validated) on every colour channel of
/// `input`.
pub(crate) fn run(input: &Image, params: &Params) -> Result<Denoised> {
    let (w, h) = (input.width, input.height);
    let n = w * h;
    let mut noisy_mask = vec![0u8; n];
    let mut firefly_mask = vec![0u8; n];
    let mut counts = Counts::default();
    let mut clean = Vec::new();
    let mut a1 = vec![0f32; n];
    let mut channel_mask = vec![0u8; n];
    let mut color = Vec::with_capacity(input.color.len());
    for plane in &input.color {
        // a plane with nothing to clean is read as it is, not copied
        let plane = if sanitize::is_clean(plane) {
            plane
        } else {
            clean.resize(n, 0f32);
            counts += sanitize::sanitize(plane, w, h, params.window, &mut clean);
            &clean
        };
        firefly::replace_fireflies(
            plane,
            w,
            h,
            params.window,
            params.firefly_k,
            &mut a1,
            &mut channel_mask,
        );
        merge_mask(&mut firefly_mask, &channel_mask);
        noise::noise_mask(
            &a1,
            w,
            h,
            params.window,
            params.threshold,
            &mut channel_mask,
        );
        merge_mask(&mut noisy_mask, &channel_mask);
        let mut out = vec![0f32; n];
        filter::reconstruct(&a1, &channel_mask, w, h, params, &mut out);
        color.push(out);
    }
    Ok(Denoised::new(
        input,
        color,
        noisy_mask,
        firefly_mask,
        counts,
    ))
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
        let d = crate::denoise(&img, &Params::PAPER).unwrap();
        assert_eq!(d.image, img);
        assert_eq!(d.summary.noisy_pixels, 0);
        assert_eq!(d.summary.firefly_pixels, 0);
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
        let d = crate::denoise(&img, &Params::PAPER).unwrap();
        assert_eq!(d.image.alpha.as_deref(), Some(&alpha[..]));
        assert_eq!(d.noisy_mask[12], 255);
        assert_eq!(d.summary.noisy_pixels, 1);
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
        assert!(crate::denoise(&img, &p).unwrap_err().is_usage());
    }
}
