//! Input hygiene before the paper's steps: non-finite and negative samples.
//!
//! The paper assumes finite, non-negative radiance. EXR frames can hold NaN or ±Inf (a
//! broken shader, a division by zero) and small negative values (negative-lobed
//! reconstruction filters). The rule, documented in the README:
//! - a non-finite sample is treated as a firefly and replaced by the median of the
//!   finite samples in its m×m window (0 if the window holds none);
//! - a negative sample is set to 0.
//!
//! Both are counted and reported. PNG input can hold neither.

use crate::stats::{median, span};
use rayon::prelude::*;

/// How many samples of a plane the hygiene rule changed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    pub non_finite: usize,
    pub negative: usize,
}

impl std::ops::AddAssign for Counts {
    fn add_assign(&mut self, o: Counts) {
        self.non_finite += o.non_finite;
        self.negative += o.negative;
    }
}

/// Whether every sample is finite and non-negative (so that [`sanitize`] has nothing to do),
/// checked in parallel.
pub fn is_clean(plane: &[f32]) -> bool {
    plane
        .par_chunks(1 << 14)
        .all(|c| c.iter().fold(0u32, |bad, v| bad | u32::from(!clean(*v))) == 0)
}

/// Whether `v` is finite and not below 0 (−0.0 included), in integer compares on its bits,
/// which vectorise where the float tests folded into a `bool` did not.
#[inline(always)]
fn clean(v: f32) -> bool {
    let bits = v.to_bits();
    (bits < f32::INFINITY.to_bits()) | (bits == (-0.0f32).to_bits())
}

/// What [`sanitize`] would change in `src`, counted without cleaning it: its non-finite
/// samples, and the finite ones below 0 (a frame in bands counts its whole frame so).
pub fn count(src: &[f32]) -> Counts {
    src.par_chunks(1 << 14)
        .map(|c| {
            let mut n = Counts::default();
            for v in c {
                if !v.is_finite() {
                    n.non_finite += 1;
                } else if *v < 0.0 {
                    n.negative += 1;
                }
            }
            n
        })
        .reduce(Counts::default, |mut a, b| {
            a += b;
            a
        })
}

/// Writes the cleaned `src` into `out` (same length) and returns what it changed.
pub fn sanitize(src: &[f32], width: usize, height: usize, m: usize, out: &mut [f32]) -> Counts {
    debug_assert_eq!(src.len(), width * height);
    debug_assert_eq!(out.len(), src.len());
    if is_clean(src) {
        out.copy_from_slice(src);
        return Counts::default();
    }
    let r = m / 2;
    out.par_chunks_mut(width)
        .enumerate()
        .map_init(Vec::new, |buf: &mut Vec<f64>, (y, row)| {
            let mut c = Counts::default();
            for (x, o) in row.iter_mut().enumerate() {
                let v = src[y * width + x];
                *o = if v.is_finite() {
                    if v < 0.0 {
                        c.negative += 1;
                        0.0
                    } else {
                        v
                    }
                } else {
                    c.non_finite += 1;
                    let (x0, x1) = span(x, r, width);
                    let (y0, y1) = span(y, r, height);
                    buf.clear();
                    for yy in y0..y1 {
                        buf.extend(
                            src[yy * width + x0..yy * width + x1]
                                .iter()
                                .filter(|v| v.is_finite())
                                .map(|&v| f64::from(v)),
                        );
                    }
                    if buf.is_empty() {
                        0.0
                    } else {
                        (median(buf) as f32).max(0.0)
                    }
                };
            }
            c
        })
        .reduce(Counts::default, |mut a, b| {
            a += b;
            a
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn is_clean_is_finite_and_not_below_zero() {
        let specials = [
            0.0,
            -0.0,
            f32::MIN_POSITIVE,
            1e-45,
            -1e-45,
            1.0,
            -1.0,
            f32::MAX,
            f32::MIN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            -f32::NAN,
            f32::from_bits(0x7f80_0001),
            f32::from_bits(0xff80_0001),
            f32::from_bits(0x8000_0001),
        ];
        for v in specials {
            let want = v.is_finite() && v >= 0.0;
            assert_eq!(clean(v), want, "{v:?} ({:#x})", v.to_bits());
            // alone in a plane larger than a parallel chunk, at either end
            let mut plane = vec![1.0f32; (1 << 14) + 5];
            let n = plane.len();
            plane[n - 1] = v;
            assert_eq!(is_clean(&plane), want, "{v:?} last");
            plane[n - 1] = 1.0;
            plane[0] = v;
            assert_eq!(is_clean(&plane), want, "{v:?} first");
        }
        assert!(is_clean(&[]));
    }

    #[test]
    fn count_is_what_the_cleaning_changes() {
        let plane = [
            1.0,
            f32::NAN,
            -2.0,
            f32::INFINITY,
            0.0,
            -0.0,
            f32::NEG_INFINITY,
            3.0,
            -1e-30,
        ];
        let mut out = [0f32; 9];
        let changed = sanitize(&plane, 3, 3, 3, &mut out);
        assert_eq!(count(&plane), changed);
        assert_eq!(
            changed,
            Counts {
                non_finite: 3,
                negative: 2
            }
        );
    }

    #[test]
    fn clean_input_is_copied() {
        let src = [1.0, 2.0, 3.0, 4.0];
        let mut out = [0.0; 4];
        assert_eq!(sanitize(&src, 2, 2, 3, &mut out), Counts::default());
        assert_eq!(out, src);
    }

    #[test]
    fn non_finite_becomes_median_of_finite_neighbours() {
        // 3x3, NaN in the centre, +Inf in a corner, one negative value.
        let src = [1.0, 2.0, f32::INFINITY, 4.0, f32::NAN, 6.0, 7.0, 8.0, -0.5];
        let mut out = [0.0; 9];
        let c = sanitize(&src, 3, 3, 3, &mut out);
        assert_eq!(
            c,
            Counts {
                non_finite: 2,
                negative: 1
            }
        );
        // centre: finite values 1,2,4,6,7,8,-0.5 -> median 4
        assert_eq!(out[4], 4.0);
        // corner (2,0): window holds 2, inf, nan, 6 -> finite 2,6 -> 4
        assert_eq!(out[2], 4.0);
        assert_eq!(out[8], 0.0);
        assert_eq!(out[0], 1.0);
    }

    #[test]
    fn all_non_finite_window_gives_zero() {
        let src = [f32::NAN; 4];
        let mut out = [1.0; 4];
        assert_eq!(sanitize(&src, 2, 2, 3, &mut out).non_finite, 4);
        assert_eq!(out, [0.0; 4]);
    }
}
