//! Statistical noise test (docs/algorithm.md 1.3, paper §3.1, the mask `b`).
//!
//! On the firefly-corrected plane `A1`, a pixel is noisy when `|A1 − μ| > T·σ`, with `μ`
//! and `σ` the population mean and standard deviation of its m×m window (centre included,
//! cut to the image). The mask is computed once and not updated while filtering.

use super::interior::{borders, Windows};
use crate::cpu::Isa;
use crate::default::pass::noise_interior_on;
use crate::output::count_set;
use crate::stats::{gather, mean_std};
use rayon::prelude::*;

/// Writes `1` into `mask` where the pixel of `a1` is noisy, else `0`; returns the count.
pub fn noise_mask(
    a1: &[f32],
    width: usize,
    height: usize,
    m: usize,
    t: f64,
    mask: &mut [u8],
) -> usize {
    noise_mask_on(Isa::detect(), a1, width, height, m, t, mask)
}

/// [`noise_mask`] with its interior rows built for `isa`.
fn noise_mask_on(
    isa: Isa,
    a1: &[f32],
    width: usize,
    height: usize,
    m: usize,
    t: f64,
    mask: &mut [u8],
) -> usize {
    debug_assert_eq!(a1.len(), width * height);
    mask.par_chunks_mut(width)
        .enumerate()
        .map_init(Vec::new, |buf: &mut Vec<f64>, (y, mrow)| {
            let interior = noise_interior_on(isa, a1, width, height, y, m, t, mrow);
            let mut pixel = |x: usize| {
                gather(a1, width, height, x, y, m, buf);
                let (mu, sigma) = mean_std(buf);
                mrow[x] = u8::from((f64::from(a1[y * width + x]) - mu).abs() > t * sigma);
            };
            if interior {
                borders(width, m / 2).for_each(&mut pixel);
            } else {
                (0..width).for_each(&mut pixel);
            }
            count_set(mrow)
        })
        .sum()
}

/// The test for the pixels of row `y` whose m×m windows are whole, all in one vectorised
/// loop ([`Windows`]); `false` if the row has none, or if `m` is not 3, 5 or 7.
#[inline(always)]
pub(crate) fn interior(
    a1: &[f32],
    width: usize,
    height: usize,
    y: usize,
    m: usize,
    t: f64,
    mrow: &mut [u8],
) -> bool {
    match m {
        3 => interior_of::<3>(a1, width, height, y, t, mrow),
        5 => interior_of::<5>(a1, width, height, y, t, mrow),
        7 => interior_of::<7>(a1, width, height, y, t, mrow),
        _ => false,
    }
}

#[inline(always)]
fn interior_of<const M: usize>(
    a1: &[f32],
    width: usize,
    height: usize,
    y: usize,
    t: f64,
    mrow: &mut [u8],
) -> bool {
    let Some(w) = Windows::<M>::of(a1, width, height, y) else {
        return false;
    };
    let n = w.len();
    let (centres, out) = (w.centres(), &mut mrow[M / 2..][..n]);
    for i in 0..n {
        let (mu, sigma) = w.mean_std(i);
        out[i] = u8::from((f64::from(centres[i]) - mu).abs() > t * sigma);
    }
    true
}

/// The definition, pixel by pixel: the twin [`noise_mask`] is tested against.
#[cfg(test)]
pub(crate) fn noise_mask_slow(
    a1: &[f32],
    width: usize,
    height: usize,
    m: usize,
    t: f64,
    mask: &mut [u8],
) -> usize {
    let mut buf = Vec::new();
    let mut count = 0;
    for y in 0..height {
        for x in 0..width {
            gather(a1, width, height, x, y, m, &mut buf);
            let (mu, sigma) = mean_std(&buf);
            let noisy = (f64::from(a1[y * width + x]) - mu).abs() > t * sigma;
            mask[y * width + x] = u8::from(noisy);
            count += usize::from(noisy);
        }
    }
    count
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::paper::interior::tests::plane;

    #[test]
    fn matches_the_per_pixel_definition_on_every_isa() {
        for (width, height, m) in [(61, 23, 3), (40, 9, 5), (30, 12, 7), (20, 20, 9), (9, 3, 3)] {
            for (seed, plain) in [(1, true), (2, false)] {
                let a = plane(width, height, seed, plain);
                let mut want = vec![0; a.len()];
                let n = noise_mask_slow(&a, width, height, m, 1.5, &mut want);
                assert!(n > 0 && n < a.len(), "some noisy pixels, not all");
                for isa in Isa::all() {
                    let mut got = vec![9; a.len()];
                    assert_eq!(noise_mask_on(isa, &a, width, height, m, 1.5, &mut got), n);
                    assert_eq!(got, want, "{isa:?} {width}x{height} m {m}");
                }
            }
        }
    }

    #[test]
    fn constant_image_has_no_noise() {
        let a = vec![42.0; 30];
        let mut mask = vec![9; 30];
        assert_eq!(noise_mask(&a, 6, 5, 3, 1.5, &mut mask), 0);
        assert!(mask.iter().all(|&b| b == 0));
    }

    #[test]
    fn hand_computed_mask() {
        // 3x3: centre 20 among 10s. Centre window: mu = 100/9 = 11.11, sigma = 10*sqrt(8)/9
        // = 3.143; |20 - 11.11| = 8.89 > 1.5 * 3.143 -> noisy, and > 2.8 * 3.143 = 8.80 too,
        // but not > 2.83 * 3.143 = 8.894 (the sqrt(N-1) bound of docs/algorithm.md section 2).
        // Corner (0,0): window {10,10,10,20}: mu 12.5, sigma 4.33; |10-12.5| = 2.5 < 6.5.
        let mut a = vec![10.0; 9];
        a[4] = 20.0;
        let mut mask = vec![0; 9];
        assert_eq!(noise_mask(&a, 3, 3, 3, 1.5, &mut mask), 1);
        assert_eq!(mask, vec![0, 0, 0, 0, 1, 0, 0, 0, 0]);
        assert_eq!(noise_mask(&a, 3, 3, 3, 2.8, &mut mask), 1);
        assert_eq!(noise_mask(&a, 3, 3, 3, 2.83, &mut mask), 0);
    }

    #[test]
    fn edge_pixels_against_their_cut_window() {
        // A 1-row ramp 0,0,0,30: pixel 3's window {0, 30}: mu 15, sigma 15, |30-15| = 15,
        // not > 1.5*15; pixel 2's window {0,0,30}: mu 10, sigma 14.14: |0 - 10| = 10 < 21.2.
        let a = [0.0, 0.0, 0.0, 30.0];
        let mut mask = vec![0; 4];
        assert_eq!(noise_mask(&a, 4, 1, 3, 1.5, &mut mask), 0);
        // With T = 0.9, pixel 3 (15 > 13.5) and pixel 2 (10 > 12.7? no) -> only pixel 3.
        assert_eq!(noise_mask(&a, 4, 1, 3, 0.9, &mut mask), 1);
        assert_eq!(mask, vec![0, 0, 0, 1]);
    }
}
