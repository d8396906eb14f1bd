//! Firefly test and median replacement (docs/algorithm.md 1.2, paper §3.1, `b_f`).
//!
//! A pixel is a firefly when `A > M + K·σ`, with `M` the median and `σ` the population
//! standard deviation of its m×m window (centre included, cut to the image). All fireflies
//! are replaced by their window median at once: the medians come from the uncorrected
//! input. As docs/algorithm.md section 2 notes, the centre inflates σ, so with K ≥ 4 the test
//! cannot fire at m = 3; the paper preset keeps that on purpose.

use super::interior::{borders, has_negative_zero, Windows};
use crate::cpu::Isa;
use crate::default::pass::firefly_interior_on;
use crate::output::count_set;
use crate::stats::{gather, mean_std, median};
use rayon::prelude::*;

/// Reads `a`, writes the corrected plane `A1` to `out` and `1` into `mask` where a firefly
/// was replaced (else `0`). Returns the number of fireflies.
pub fn replace_fireflies(
    a: &[f32],
    width: usize,
    height: usize,
    m: usize,
    k: f64,
    out: &mut [f32],
    mask: &mut [u8],
) -> usize {
    replace_fireflies_on(Isa::detect(), a, width, height, m, k, out, mask)
}

/// [`replace_fireflies`] with its interior rows built for `isa`.
#[allow(clippy::too_many_arguments)]
fn replace_fireflies_on(
    isa: Isa,
    a: &[f32],
    width: usize,
    height: usize,
    m: usize,
    k: f64,
    out: &mut [f32],
    mask: &mut [u8],
) -> usize {
    debug_assert_eq!(a.len(), width * height);
    // the sorting network cannot tell -0.0 from +0.0, total_cmp can
    let network = m == 3 && !has_negative_zero(a);
    out.par_chunks_mut(width)
        .zip(mask.par_chunks_mut(width))
        .enumerate()
        .map_init(Vec::new, |buf: &mut Vec<f64>, (y, (orow, mrow))| {
            let interior = network && firefly_interior_on(isa, a, width, height, y, k, orow, mrow);
            let mut pixel = |x: usize| {
                let v = a[y * width + x];
                gather(a, width, height, x, y, m, buf);
                let (_, sigma) = mean_std(buf);
                let med = median(buf);
                let firefly = f64::from(v) > med + k * sigma;
                orow[x] = if firefly { med as f32 } else { v };
                mrow[x] = u8::from(firefly);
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

/// The test for the pixels of row `y` whose 3×3 windows are whole, all in one vectorised
/// loop ([`Windows`], its median by a sorting network); `false` if the row has none. The
/// plane must hold no NaN and no −0.0.
#[inline(always)]
pub(crate) fn interior3(
    a: &[f32],
    width: usize,
    height: usize,
    y: usize,
    k: f64,
    orow: &mut [f32],
    mrow: &mut [u8],
) -> bool {
    let Some(w) = Windows::<3>::of(a, width, height, y) else {
        return false;
    };
    let n = w.len();
    let centres = w.centres();
    let (out, mask) = (&mut orow[1..][..n], &mut mrow[1..][..n]);
    for i in 0..n {
        let (_, sigma) = w.mean_std(i);
        let (v, med) = (centres[i], w.median(i));
        let firefly = f64::from(v) > f64::from(med) + k * sigma;
        out[i] = if firefly { med } else { v };
        mask[i] = u8::from(firefly);
    }
    true
}

/// The definition, pixel by pixel: the twin [`replace_fireflies`] is tested against.
#[cfg(test)]
pub(crate) fn replace_fireflies_slow(
    a: &[f32],
    width: usize,
    height: usize,
    m: usize,
    k: f64,
    out: &mut [f32],
    mask: &mut [u8],
) -> usize {
    let mut buf = Vec::new();
    let mut count = 0;
    for y in 0..height {
        for x in 0..width {
            let i = y * width + x;
            gather(a, width, height, x, y, m, &mut buf);
            let (_, sigma) = mean_std(&buf);
            let med = median(&mut buf);
            let firefly = f64::from(a[i]) > med + k * sigma;
            out[i] = if firefly { med as f32 } else { a[i] };
            mask[i] = u8::from(firefly);
            count += usize::from(firefly);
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
            for (seed, plain) in [(1, true), (2, false), (3, true)] {
                let a = plane(width, height, seed, plain);
                let k = if m == 3 { 1.0 } else { 2.0 };
                let (mut want, mut want_mask) = (vec![0.0; a.len()], vec![0; a.len()]);
                let n = replace_fireflies_slow(&a, width, height, m, k, &mut want, &mut want_mask);
                assert!(n > 0, "some fireflies to find");
                for isa in Isa::all() {
                    let (mut got, mut mask) = (vec![0.0; a.len()], vec![0; a.len()]);
                    let got_n =
                        replace_fireflies_on(isa, &a, width, height, m, k, &mut got, &mut mask);
                    assert_eq!(got_n, n, "{isa:?} {width}x{height} m {m}");
                    assert_eq!(mask, want_mask);
                    assert_eq!(
                        got.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                        want.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
                    );
                }
            }
        }
    }

    fn run(a: &[f32], w: usize, h: usize, m: usize, k: f64) -> (Vec<f32>, Vec<u8>, usize) {
        let mut out = vec![0.0; a.len()];
        let mut mask = vec![0; a.len()];
        let n = replace_fireflies(a, w, h, m, k, &mut out, &mut mask);
        (out, mask, n)
    }

    #[test]
    fn firefly_is_replaced_by_the_median() {
        // 5x5 of 10s with one 250 in the middle, m = 5: sigma = 240*sqrt(24)/25 = 47.03,
        // median 10, so 250 > 10 + 4 * 47.03 = 198.1 is a firefly at K = 4.
        let mut a = vec![10.0; 25];
        a[12] = 250.0;
        let (out, mask, n) = run(&a, 5, 5, 5, 4.0);
        assert_eq!(n, 1);
        assert_eq!(mask[12], 1);
        assert_eq!(out[12], 10.0);
        assert!(out.iter().all(|&v| v == 10.0));
    }

    #[test]
    fn lone_firefly_hides_itself_at_m3() {
        // The property docs/algorithm.md section 2 states: at m = 3 the outlier is at most
        // sqrt(8) = 2.83 sigma above the median, so K = 4 never fires.
        let mut a = vec![10.0; 9];
        a[4] = 1.0e6;
        let (out, _, n) = run(&a, 3, 3, 3, 4.0);
        assert_eq!(n, 0);
        assert_eq!(out[4], 1.0e6);
        // ...while K = 2.5 catches it.
        let (out, _, n) = run(&a, 3, 3, 3, 2.5);
        assert_eq!(n, 1);
        assert_eq!(out[4], 10.0);
    }

    #[test]
    fn medians_come_from_the_uncorrected_input() {
        // Two adjacent bright pixels in a 1-row image, m = 3, K = 0: each window's median
        // is taken before anything is replaced.
        let a = [0.0, 0.0, 9.0, 9.0, 0.0, 0.0];
        let (out, mask, _) = run(&a, 6, 1, 3, 0.0);
        // pixel 2: window [0, 9, 9] -> median 9, 9 > 9 + 0 is false: kept.
        assert_eq!(mask[2], 0);
        assert_eq!(out[2], 9.0);
        // border pixel 0: window [0, 0] -> sigma 0, 0 > 0 false.
        assert_eq!(mask[0], 0);
    }

    #[test]
    fn border_window_uses_only_existing_pixels() {
        // 3x3 with a bright corner: corner window is 4 pixels {100, 1, 1, 1}:
        // median 1, sigma = 99*sqrt(3)/4 = 42.87; 100 > 1 + 2 * 42.87 = 86.7 -> firefly at K = 2.
        let a = [100.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0];
        let (out, mask, n) = run(&a, 3, 3, 3, 2.0);
        assert_eq!((n, mask[0], out[0]), (1, 1, 1.0));
        // At K = 2.4 the corner is not (100 < 1 + 2.4 * 42.87 = 103.9).
        let (_, _, n) = run(&a, 3, 3, 3, 2.4);
        assert_eq!(n, 0);
    }
}
