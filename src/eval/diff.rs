//! How two images differ sample by sample, for `awam diff` and golden-image checks, and a
//! false-colour picture of where.

use crate::error::{Error, Result};
use crate::image::{Image, Transfer};

/// How two images differ, for `awam diff` and golden-image checks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Difference {
    /// Mean absolute difference over every sample.
    pub mae: f64,
    /// PSNR against `peak`; infinite for identical images.
    pub psnr: f64,
    /// The largest absolute difference of any sample.
    pub max_abs: f64,
    /// Pixels where any colour or alpha sample differs at all.
    pub differing: usize,
    /// Pixels compared.
    pub pixels: usize,
    /// 1 for linear EXR values, 255 for the 0–255 scale.
    pub peak: f64,
}

/// Compares `a` with `b` sample by sample, alpha included: both EXR (linear) on linear
/// values with peak 1; otherwise on the 0–255 scale (PNG values as stored; linear values
/// sRGB-encoded) with peak 255. Also returns the per-pixel largest absolute difference.
pub fn difference(a: &Image, b: &Image) -> Result<(Difference, Vec<f64>)> {
    if (a.width, a.height, a.color.len(), a.alpha.is_some())
        != (b.width, b.height, b.color.len(), b.alpha.is_some())
    {
        return Err(Error::Mismatch(format!(
            "the images differ in shape: {}x{} {} against {}x{} {}",
            a.width,
            a.height,
            a.layout_name(),
            b.width,
            b.height,
            b.layout_name()
        )));
    }
    let linear = a.transfer == Transfer::Linear && b.transfer == Transfer::Linear;
    let (a, b, peak) = if linear {
        (a.clone(), b.clone(), 1.0)
    } else {
        (
            a.to_transfer(Transfer::Srgb255),
            b.to_transfer(Transfer::Srgb255),
            255.0,
        )
    };
    let n = a.pixels();
    let mut per_pixel = vec![0f64; n];
    let (mut abs_sum, mut sq_sum, mut count) = (0f64, 0f64, 0usize);
    for (pa, pb) in a
        .color
        .iter()
        .chain(a.alpha.iter())
        .zip(b.color.iter().chain(b.alpha.iter()))
    {
        for (i, (&x, &y)) in pa.iter().zip(pb).enumerate() {
            // Equal samples (a NaN against a NaN, an Inf against the same Inf included)
            // don't differ; any other pair with a non-finite side differs infinitely.
            let d = if x == y || (x.is_nan() && y.is_nan()) {
                0.0
            } else {
                let d = (f64::from(x) - f64::from(y)).abs();
                if d.is_nan() {
                    f64::INFINITY
                } else {
                    d
                }
            };
            abs_sum += d;
            sq_sum += d * d;
            count += 1;
            per_pixel[i] = per_pixel[i].max(d);
        }
    }
    let mse = sq_sum / count as f64;
    let psnr = if mse == 0.0 {
        f64::INFINITY
    } else {
        10.0 * (peak * peak / mse).log10()
    };
    let max_abs = per_pixel.iter().copied().fold(0.0, f64::max);
    let differing = per_pixel.iter().filter(|&&d| d > 0.0).count();
    Ok((
        Difference {
            mae: abs_sum / count as f64,
            psnr,
            max_abs,
            differing,
            pixels: n,
            peak,
        },
        per_pixel,
    ))
}

/// A false-colour map of per-pixel differences: black where equal, then blue, cyan, green,
/// yellow and red as the difference grows to `scale` (and beyond).
pub fn false_colour(per_pixel: &[f64], width: usize, height: usize, scale: f64) -> Image {
    let stops: [(f64, [f32; 3]); 5] = [
        (0.0, [0.0, 0.0, 255.0]),
        (0.25, [0.0, 255.0, 255.0]),
        (0.5, [0.0, 255.0, 0.0]),
        (0.75, [255.0, 255.0, 0.0]),
        (1.0, [255.0, 0.0, 0.0]),
    ];
    let mut planes = vec![vec![0f32; width * height]; 3];
    for (i, &d) in per_pixel.iter().enumerate() {
        if d == 0.0 {
            continue;
        }
        let t = if scale > 0.0 {
            (d / scale).min(1.0)
        } else {
            1.0
        };
        let k = stops.iter().position(|s| s.0 >= t).unwrap_or(4).max(1);
        let (t0, c0) = stops[k - 1];
        let (t1, c1) = stops[k];
        let f = ((t - t0) / (t1 - t0)) as f32;
        for c in 0..3 {
            planes[c][i] = c0[c] + f * (c1[c] - c0[c]);
        }
    }
    Image {
        width,
        height,
        color: planes,
        alpha: None,
        transfer: Transfer::Srgb255,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn difference_by_hand() {
        let a = Image::new(2, 1, vec![vec![10.0, 20.0]], None, Transfer::Srgb255).unwrap();
        let b = Image::new(2, 1, vec![vec![10.0, 23.0]], None, Transfer::Srgb255).unwrap();
        let (d, per) = difference(&a, &b).unwrap();
        assert_eq!(
            (d.mae, d.max_abs, d.differing, d.pixels, d.peak),
            (1.5, 3.0, 1, 2, 255.0)
        );
        assert!((d.psnr - 10.0 * (65025.0f64 / 4.5).log10()).abs() < 1e-12);
        assert_eq!(per, vec![0.0, 3.0]);
        let (same, _) = difference(&a, &a).unwrap();
        assert_eq!((same.psnr, same.differing), (f64::INFINITY, 0));
        let c = Image::new(1, 2, vec![vec![10.0, 20.0]], None, Transfer::Srgb255).unwrap();
        assert!(difference(&a, &c).is_err());
    }

    #[test]
    fn false_colour_ramp() {
        let img = false_colour(&[0.0, 1.0, 2.0, 4.0], 4, 1, 4.0);
        assert_eq!(
            [img.color[0][0], img.color[1][0], img.color[2][0]],
            [0.0, 0.0, 0.0]
        );
        assert_eq!(
            [img.color[0][1], img.color[1][1], img.color[2][1]],
            [0.0, 255.0, 255.0]
        );
        assert_eq!(
            [img.color[0][2], img.color[1][2], img.color[2][2]],
            [0.0, 255.0, 0.0]
        );
        assert_eq!(
            [img.color[0][3], img.color[1][3], img.color[2][3]],
            [255.0, 0.0, 0.0]
        );
    }
}
