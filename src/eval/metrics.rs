//! Image quality metrics (paper §3.3, docs/algorithm.md 1.8): MAE and PSNR over all channels on
//! the 0–255 scale, plus SSIM, and relMSE on linear values for EXR.
//!
//! Images are judged as their files store them: 8-bit PNG values as integers, 16-bit PNG
//! values rounded to 16 bits then put on the 0–255 scale, EXR values rounded to the file's
//! sample type, then passed through the sRGB curve, clamped and rounded to 8 bits (as
//! the OpenCV comparison in the README judges EXR frames). Every sum runs serially in a fixed order
//! in f64, so the numbers are exact for 8-bit data and identical run to run.

use crate::color::linear_to_srgb;
use crate::error::{Error, Result};
use crate::image::{Image, Transfer};
use crate::io::{exr::SampleType, Source};

/// How an image's values become what its file would hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Storage {
    /// 8-bit PNG: integers 0–255.
    Png8,
    /// 16-bit PNG: integers 0–65535, judged on the 0–255 scale.
    Png16,
    /// EXR with half-float colour channels.
    ExrHalf,
    /// EXR with 32-bit float colour channels.
    ExrFloat,
}

impl Storage {
    /// The storage of an input file (EXR: half when every beauty channel is half).
    pub fn of(source: &Source) -> Storage {
        match source {
            Source::Png { bit_depth: 16 } => Storage::Png16,
            Source::Png { .. } => Storage::Png8,
            Source::Exr(s) if s.sample_types().iter().all(|&t| t == SampleType::F16) => {
                Storage::ExrHalf
            }
            Source::Exr(_) => Storage::ExrFloat,
        }
    }
}

/// The colour planes on the 0–255 scale as the file would hold them.
pub fn judged(image: &Image, storage: Storage) -> Vec<Vec<f64>> {
    let img = match (image.transfer, storage) {
        (Transfer::Srgb255, Storage::ExrHalf | Storage::ExrFloat) => {
            image.to_transfer(Transfer::Linear)
        }
        (Transfer::Linear, Storage::Png8 | Storage::Png16) => image.to_transfer(Transfer::Srgb255),
        _ => image.clone(),
    };
    let f = |v: f32| -> f64 {
        match storage {
            Storage::Png8 => f64::from(crate::io::png::quantize8(v)),
            Storage::Png16 => f64::from(crate::io::png::quantize16(v)) * 255.0 / 65535.0,
            Storage::ExrHalf => srgb8(exr::prelude::f16::from_f32(v).to_f32()),
            Storage::ExrFloat => srgb8(v),
        }
    };
    img.color
        .iter()
        .map(|p| p.iter().map(|&v| f(v)).collect())
        .collect()
}

/// A linear value as an 8-bit sRGB code value (clamped, rounded), as a float.
pub fn srgb8(v: f32) -> f64 {
    (f64::from(linear_to_srgb(v)) * 255.0).round()
}

/// The scores of one image against its reference.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scores {
    /// Mean absolute error, 0–255 scale, over all colour samples.
    pub mae: f64,
    /// In dB; infinite for identical images.
    pub psnr: f64,
    /// SSIM ([`ssim_plane`]), the mean over colour channels.
    pub ssim: f64,
    /// Relative MSE on linear values, `mean((x − r)² / (r² + 0.01))`; EXR only.
    pub relmse: Option<f64>,
    /// The low-frequency residual ([`lowfreq_residual`]): the blotches grain removal
    /// leaves, 0–255 scale.
    pub lowfreq: f64,
}

/// MAE over all samples of two equally long sets of planes.
pub fn mae(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for (pa, pb) in a.iter().zip(b) {
        for (x, y) in pa.iter().zip(pb) {
            s += (x - y).abs();
            n += 1;
        }
    }
    s / n as f64
}

/// Mean squared error over all samples.
pub fn mse(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for (pa, pb) in a.iter().zip(b) {
        for (x, y) in pa.iter().zip(pb) {
            s += (x - y) * (x - y);
            n += 1;
        }
    }
    s / n as f64
}

/// Flicker of a sequence: the mean over consecutive pairs of frames of the RMS difference
/// of their samples (planes as [`judged`] gives them, 0–255 scale): how much a still
/// picture crawls from frame to frame. 0 for fewer than two frames.
pub fn flicker(frames: &[Vec<Vec<f64>>]) -> f64 {
    if frames.len() < 2 {
        return 0.0;
    }
    let pairs = frames.windows(2).map(|f| mse(&f[0], &f[1]).sqrt());
    pairs.sum::<f64>() / (frames.len() - 1) as f64
}

/// PSNR = 10 log10(255² / MSE); infinite when MSE = 0.
pub fn psnr_of_mse(mse: f64) -> f64 {
    if mse == 0.0 {
        f64::INFINITY
    } else {
        10.0 * (255.0f64 * 255.0 / mse).log10()
    }
}

fn gaussian_window() -> [f64; 11] {
    let mut k = [0.0; 11];
    for (i, v) in k.iter_mut().enumerate() {
        let d = i as f64 - 5.0;
        *v = (-d * d / (2.0 * 1.5 * 1.5)).exp();
    }
    let s: f64 = k.iter().sum();
    k.map(|v| v / s)
}

/// 'Valid' separable filtering with the 11-tap window: (w−10) × (h−10) outputs.
fn filter_valid(p: &[f64], w: usize, h: usize, k: &[f64; 11]) -> Vec<f64> {
    let (ow, oh) = (w - 10, h - 10);
    let mut tmp = vec![0.0; ow * h];
    for y in 0..h {
        for x in 0..ow {
            tmp[y * ow + x] = (0..11).map(|i| k[i] * p[y * w + x + i]).sum();
        }
    }
    let mut out = vec![0.0; ow * oh];
    for y in 0..oh {
        for x in 0..ow {
            out[y * ow + x] = (0..11).map(|i| k[i] * tmp[(y + i) * ow + x]).sum();
        }
    }
    out
}

/// SSIM (Wang et al. 2004) of one plane pair on the 0–255 scale: 11×11 Gaussian window,
/// σ = 1.5, K1 = 0.01, K2 = 0.03, mean over the valid region. Images smaller than the window
/// are scored with one window covering the whole image.
pub fn ssim_plane(a: &[f64], b: &[f64], w: usize, h: usize) -> f64 {
    let c1 = (0.01f64 * 255.0).powi(2);
    let c2 = (0.03f64 * 255.0).powi(2);
    let formula = |ma: f64, mb: f64, va: f64, vb: f64, cov: f64| {
        ((2.0 * ma * mb + c1) * (2.0 * cov + c2)) / ((ma * ma + mb * mb + c1) * (va + vb + c2))
    };
    if w < 11 || h < 11 {
        let n = a.len() as f64;
        let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
        let va = a.iter().map(|x| (x - ma).powi(2)).sum::<f64>() / n;
        let vb = b.iter().map(|x| (x - mb).powi(2)).sum::<f64>() / n;
        let cov = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - ma) * (y - mb))
            .sum::<f64>()
            / n;
        return formula(ma, mb, va, vb, cov);
    }
    let k = gaussian_window();
    let prod = |f: &dyn Fn(f64, f64) -> f64| -> Vec<f64> {
        a.iter().zip(b).map(|(&x, &y)| f(x, y)).collect()
    };
    let mu_a = filter_valid(a, w, h, &k);
    let mu_b = filter_valid(b, w, h, &k);
    let aa = filter_valid(&prod(&|x, _| x * x), w, h, &k);
    let bb = filter_valid(&prod(&|_, y| y * y), w, h, &k);
    let ab = filter_valid(&prod(&|x, y| x * y), w, h, &k);
    let mut s = 0.0;
    for i in 0..mu_a.len() {
        let (ma, mb) = (mu_a[i], mu_b[i]);
        s += formula(ma, mb, aa[i] - ma * ma, bb[i] - mb * mb, ab[i] - ma * mb);
    }
    s / mu_a.len() as f64
}

/// The side of the box blur of [`lowfreq_residual`].
pub const LOWFREQ_BOX: usize = 15;

/// The low-frequency residual: the RMS, over all pixels and colour planes, of the error
/// `a − b` (planes on the 0–255 scale, `width × height` each) after a
/// [`LOWFREQ_BOX`]×[`LOWFREQ_BOX`] box blur (each pixel the mean of the window cut to the
/// image). Grain averages out under the blur; what is left is the error that varies slowly
/// over the frame — the stains and blotches one sees on a flat wall — and any shift of
/// colour or brightness.
pub fn lowfreq_residual(a: &[Vec<f64>], b: &[Vec<f64>], width: usize, height: usize) -> f64 {
    let r = LOWFREQ_BOX / 2;
    let (mut s, mut n) = (0.0, 0usize);
    for (pa, pb) in a.iter().zip(b) {
        // the error, then its box sums along rows, then along columns, in a fixed order
        let e: Vec<f64> = pa.iter().zip(pb).map(|(x, y)| x - y).collect();
        let mut rows = vec![0.0; width * height];
        let mut prefix = vec![0.0; width.max(height) + 1];
        for y in 0..height {
            let line = &e[y * width..(y + 1) * width];
            for x in 0..width {
                prefix[x + 1] = prefix[x] + line[x];
            }
            for x in 0..width {
                let (lo, hi) = (x.saturating_sub(r), (x + r + 1).min(width));
                rows[y * width + x] = (prefix[hi] - prefix[lo]) / (hi - lo) as f64;
            }
        }
        for x in 0..width {
            for y in 0..height {
                prefix[y + 1] = prefix[y] + rows[y * width + x];
            }
            for y in 0..height {
                let (lo, hi) = (y.saturating_sub(r), (y + r + 1).min(height));
                let m = (prefix[hi] - prefix[lo]) / (hi - lo) as f64;
                s += m * m;
                n += 1;
            }
        }
    }
    if n == 0 {
        0.0
    } else {
        (s / n as f64).sqrt()
    }
}

/// Relative MSE on linear values.
pub fn relmse(a: &[Vec<f32>], reference: &[Vec<f32>]) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for (pa, pr) in a.iter().zip(reference) {
        for (&x, &r) in pa.iter().zip(pr) {
            let (x, r) = (f64::from(x), f64::from(r));
            s += (x - r).powi(2) / (r * r + 0.01);
            n += 1;
        }
    }
    s / n as f64
}

/// Scores `image` (stored as `storage`) against `reference` (stored as `ref_storage`).
pub fn score(
    image: &Image,
    storage: Storage,
    reference: &Image,
    ref_storage: Storage,
) -> Result<Scores> {
    if (image.width, image.height, image.color.len())
        != (reference.width, reference.height, reference.color.len())
    {
        return Err(Error::Mismatch(format!(
            "the image is {}x{} {} but the reference is {}x{} {}",
            image.width,
            image.height,
            image.layout_name(),
            reference.width,
            reference.height,
            reference.layout_name()
        )));
    }
    let a = judged(image, storage);
    let r = judged(reference, ref_storage);
    let ssim = a
        .iter()
        .zip(&r)
        .map(|(pa, pr)| ssim_plane(pa, pr, image.width, image.height))
        .sum::<f64>()
        / a.len() as f64;
    let linear = |s: Storage| matches!(s, Storage::ExrHalf | Storage::ExrFloat);
    let relmse = (linear(storage) && linear(ref_storage)).then(|| {
        relmse(
            &image.to_transfer(Transfer::Linear).color,
            &reference.to_transfer(Transfer::Linear).color,
        )
    });
    Ok(Scores {
        mae: mae(&a, &r),
        psnr: psnr_of_mse(mse(&a, &r)),
        ssim,
        relmse,
        lowfreq: lowfreq_residual(&a, &r, image.width, image.height),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn img(v: Vec<f32>, w: usize, h: usize) -> Image {
        Image::new(w, h, vec![v], None, Transfer::Srgb255).unwrap()
    }

    /// The slow twin of [`lowfreq_residual`]: every window summed directly.
    fn lowfreq_reference(a: &[Vec<f64>], b: &[Vec<f64>], w: usize, h: usize) -> f64 {
        let r = (LOWFREQ_BOX / 2) as isize;
        let (mut s, mut n) = (0.0, 0);
        for (pa, pb) in a.iter().zip(b) {
            for y in 0..h as isize {
                for x in 0..w as isize {
                    let (mut sum, mut count) = (0.0, 0);
                    for v in (y - r).max(0)..(y + r + 1).min(h as isize) {
                        for u in (x - r).max(0)..(x + r + 1).min(w as isize) {
                            let i = v as usize * w + u as usize;
                            sum += pa[i] - pb[i];
                            count += 1;
                        }
                    }
                    let m = sum / f64::from(count);
                    s += m * m;
                    n += 1;
                }
            }
        }
        (s / f64::from(n)).sqrt()
    }

    #[test]
    fn lowfreq_residual_matches_its_slow_twin_and_ignores_grain() {
        let (w, h) = (37, 23);
        let mut state = 7u64;
        let mut next = || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1);
            (state >> 40) as f64 / (1u64 << 24) as f64
        };
        let a: Vec<Vec<f64>> = (0..2)
            .map(|_| (0..w * h).map(|_| 255.0 * next()).collect())
            .collect();
        let b: Vec<Vec<f64>> = (0..2)
            .map(|_| (0..w * h).map(|_| 255.0 * next()).collect())
            .collect();
        let got = lowfreq_residual(&a, &b, w, h);
        let want = lowfreq_reference(&a, &b, w, h);
        assert!((got - want).abs() < 1e-9 * want, "{got} against {want}");
        // a constant error is all low frequency ...
        let shifted: Vec<Vec<f64>> = b
            .iter()
            .map(|p| p.iter().map(|v| v + 3.0).collect())
            .collect();
        assert!((lowfreq_residual(&shifted, &b, w, h) - 3.0).abs() < 1e-9);
        // ... a pixel-scale alternation of ±8 almost none (what a 15×15 mean leaves of it)
        let grain: Vec<Vec<f64>> = b
            .iter()
            .map(|p| {
                p.iter()
                    .enumerate()
                    .map(|(i, v)| v + if (i % w + i / w) % 2 == 0 { 8.0 } else { -8.0 })
                    .collect()
            })
            .collect();
        let g = lowfreq_residual(&grain, &b, w, h);
        assert!(g < 0.5, "grain left {g}");
        assert!((g - lowfreq_reference(&grain, &b, w, h)).abs() < 1e-9);
    }

    #[test]
    fn psnr_of_a_known_mse() {
        assert!((psnr_of_mse(255.0 * 255.0) - 0.0).abs() < 1e-12);
        assert!((psnr_of_mse(1.0) - 48.130_803_608_679_1).abs() < 1e-9);
        assert!((psnr_of_mse(65.025) - 30.0).abs() < 1e-9);
        assert_eq!(psnr_of_mse(0.0), f64::INFINITY);
    }

    #[test]
    fn mae_and_psnr_by_hand() {
        // errors 0, 2, 4, 6 -> MAE 3, MSE 14
        let a = img(vec![10.0, 12.0, 14.0, 16.0], 2, 2);
        let b = img(vec![10.0, 10.0, 10.0, 10.0], 2, 2);
        let s = score(&a, Storage::Png8, &b, Storage::Png8).unwrap();
        assert_eq!(s.mae, 3.0);
        assert!((s.psnr - 10.0 * (65025.0f64 / 14.0).log10()).abs() < 1e-12);
        assert_eq!(s.relmse, None);
    }

    #[test]
    fn ssim_of_identical_images_is_one() {
        let (w, h) = (20, 16);
        let v: Vec<f32> = (0..w * h).map(|i| ((i * 37) % 251) as f32).collect();
        let s = score(
            &img(v.clone(), w, h),
            Storage::Png8,
            &img(v, w, h),
            Storage::Png8,
        )
        .unwrap();
        assert!((s.ssim - 1.0).abs() < 1e-12);
        assert_eq!(s.psnr, f64::INFINITY);
        assert_eq!(s.mae, 0.0);
    }

    #[test]
    fn ssim_drops_with_noise_and_is_symmetric() {
        let (w, h) = (24, 24);
        let v: Vec<f64> = (0..w * h)
            .map(|i| 100.0 + 50.0 * ((i % w) as f64 / w as f64))
            .collect();
        let noisy: Vec<f64> = v
            .iter()
            .enumerate()
            .map(|(i, x)| x + if i % 2 == 0 { 20.0 } else { -20.0 })
            .collect();
        let s1 = ssim_plane(&v, &noisy, w, h);
        let s2 = ssim_plane(&noisy, &v, w, h);
        assert!(s1 < 0.9 && s1 > 0.0, "{s1}");
        assert!((s1 - s2).abs() < 1e-12);
        // a constant offset of c: luminance term (2 m (m+c) + C1) / (m² + (m+c)² + C1)
        let shifted: Vec<f64> = v.iter().map(|x| x + 10.0).collect();
        assert!(ssim_plane(&v, &shifted, w, h) > 0.99);
    }

    #[test]
    fn exr_is_judged_through_srgb8() {
        let lin = Image::new(3, 1, vec![vec![0.0, 0.18, 2.0]], None, Transfer::Linear).unwrap();
        let j = judged(&lin, Storage::ExrFloat);
        assert_eq!(j[0], vec![0.0, 118.0, 255.0]);
        let r = Image::new(3, 1, vec![vec![0.0, 0.2, 2.0]], None, Transfer::Linear).unwrap();
        let s = score(&lin, Storage::ExrFloat, &r, Storage::ExrFloat).unwrap();
        // relMSE: (0.02^2 / (0.04 + 0.01)) / 3
        assert!((s.relmse.unwrap() - 0.0004 / 0.05 / 3.0).abs() < 1e-6);
    }

    #[test]
    fn size_mismatch_is_an_error() {
        let a = img(vec![0.0; 4], 2, 2);
        let b = img(vec![0.0; 6], 3, 2);
        assert!(score(&a, Storage::Png8, &b, Storage::Png8).is_err());
    }
}
