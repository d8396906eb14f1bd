//! Statistical noise test (docs/algorithm.md 1.3, paper §3.1, the mask `b`).
//!
//! On the firefly-corrected plane `A1`, a pixel is noisy when `|A1 − μ| > T·σ`, with `μ`
//! and `σ` the population mean and standard deviation of its m×m window (centre included,
//! cut to the image). The mask is computed once and not updated while filtering.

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
    debug_assert_eq!(a1.len(), width * height);
    mask.par_chunks_mut(width)
        .enumerate()
        .map_init(Vec::new, |buf: &mut Vec<f64>, (y, mrow)| {
            let mut count = 0;
            for (x, b) in mrow.iter_mut().enumerate() {
                gather(a1, width, height, x, y, m, buf);
                let (mu, sigma) = mean_std(buf);
                let noisy = (f64::from(a1[y * width + x]) - mu).abs() > t * sigma;
                *b = u8::from(noisy);
                count += usize::from(noisy);
            }
            count
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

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
