//! The paper preset's window statistics along the interior of a row, where every window
//! is whole.
//!
//! Per pixel, [`crate::stats::gather`], [`crate::stats::mean_std`] and
//! [`crate::stats::median`] define them, and they stay the path near the image's borders
//! and for windows other than 3×3, 5×5 and 7×7. Between the borders, row `y`'s pixels
//! `r..width − r` all have whole m×m windows, and [`Windows`] hands out each pixel's
//! window values at fixed offsets, so that one loop over the pixels does the same
//! operations for each: the compiler vectorises it across neighbouring pixels. Each
//! pixel's operations are those of the per-pixel path in the same order (f64 sums over the window row by row, left to right, beginning with the
//! first value, as `Sum` does from −0.0), so the results are the same bits. The median of
//! a 3×3 window is a sorting network of compare-exchanges, which picks the value
//! `select_nth_unstable_by(total_cmp)` picks where the plane holds no NaN and no −0.0
//! (where the two zeros would compare equal; [`has_negative_zero`]).

/// The m×m windows (m = `M`) of the interior pixels of one row: `cols[dy][dx][i]` is the
/// value at (dx − M/2, dy − M/2) from pixel `M/2 + i`.
pub(crate) struct Windows<'a, const M: usize> {
    cols: [[&'a [f32]; M]; M],
}

impl<'a, const M: usize> Windows<'a, M> {
    /// Row `y`'s interior windows, or `None` when the row has no pixel whose window is
    /// whole (`y` within M/2 of the top or bottom, or the image narrower than `M`).
    #[inline(always)]
    pub(crate) fn of(plane: &'a [f32], width: usize, height: usize, y: usize) -> Option<Self> {
        let r = M / 2;
        if y < r || y + r >= height || width < M {
            return None;
        }
        let n = width - 2 * r;
        Some(Windows {
            cols: std::array::from_fn(|dy| {
                std::array::from_fn(|dx| &plane[(y + dy - r) * width + dx..][..n])
            }),
        })
    }

    /// The number of interior pixels (`width − 2·(M/2)`), the first being column `M/2`.
    #[inline(always)]
    pub(crate) fn len(&self) -> usize {
        self.cols[0][0].len()
    }

    /// The interior pixels' own values.
    #[inline(always)]
    pub(crate) fn centres(&self) -> &'a [f32] {
        self.cols[M / 2][M / 2]
    }

    /// The population mean and standard deviation of interior pixel `i`'s window.
    #[inline(always)]
    pub(crate) fn mean_std(&self, i: usize) -> (f64, f64) {
        let at = |dy: usize, dx: usize| f64::from(self.cols[dy][dx][i]);
        let n = (M * M) as f64;
        let mut sum = at(0, 0);
        for dy in 0..M {
            for dx in usize::from(dy == 0)..M {
                sum += at(dy, dx);
            }
        }
        let mean = sum / n;
        let mut var = (at(0, 0) - mean) * (at(0, 0) - mean);
        for dy in 0..M {
            for dx in usize::from(dy == 0)..M {
                var += (at(dy, dx) - mean) * (at(dy, dx) - mean);
            }
        }
        (mean, (var / n).sqrt())
    }
}

impl Windows<'_, 3> {
    /// The median of interior pixel `i`'s 3×3 window, by the 19-exchange median network
    /// (Paeth, Graphics Gems; Devillard's `opt_med9`). The plane must hold no NaN and no
    /// −0.0.
    #[inline(always)]
    pub(crate) fn median(&self, i: usize) -> f32 {
        let c = &self.cols;
        let mut p = [
            c[0][0][i], c[0][1][i], c[0][2][i], c[1][0][i], c[1][1][i], c[1][2][i], c[2][0][i],
            c[2][1][i], c[2][2][i],
        ];
        let mut s = |a: usize, b: usize| {
            let (u, v) = (p[a], p[b]);
            let swap = v < u;
            // without NaN and -0.0, equal values are the same bits
            p[a] = if swap { v } else { u };
            p[b] = if swap { u } else { v };
        };
        s(1, 2);
        s(4, 5);
        s(7, 8);
        s(0, 1);
        s(3, 4);
        s(6, 7);
        s(1, 2);
        s(4, 5);
        s(7, 8);
        s(0, 3);
        s(5, 8);
        s(4, 7);
        s(3, 6);
        s(1, 4);
        s(2, 5);
        s(4, 7);
        s(4, 2);
        s(6, 4);
        s(4, 2);
        p[4]
    }
}

/// Whether `plane` holds a −0.0, which [`Windows::median`]'s comparisons would not tell
/// from +0.0 (`f32::total_cmp` puts it below).
pub(crate) fn has_negative_zero(plane: &[f32]) -> bool {
    plane.chunks(4096).any(|c| {
        c.iter()
            .fold(false, |any, v| any | (v.to_bits() == 0x8000_0000))
    })
}

/// The columns of a row outside the interior of windows of half-size `r` (all of them
/// when the row is narrower than the window).
pub(crate) fn borders(width: usize, r: usize) -> impl Iterator<Item = usize> {
    let left = r.min(width);
    (0..left).chain(width.saturating_sub(r).max(left)..width)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::stats;

    /// Planes whose values collide often, with +0.0 and `f32::MAX` among them, and −0.0
    /// and negative values unless `plain`.
    pub(crate) fn plane(width: usize, height: usize, seed: u64, plain: bool) -> Vec<f32> {
        let mut s = seed;
        (0..width * height)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                match (s >> 60) as u32 {
                    0 => 0.0,
                    1 if !plain => -0.0,
                    2 if !plain => -(((s >> 40) as u32 % 5) as f32),
                    3 => f32::MAX,
                    _ => ((s >> 33) as u32 % 17) as f32 * 0.37,
                }
            })
            .collect()
    }

    fn check<const M: usize>(a: &[f32], width: usize, height: usize) {
        let mut buf = Vec::new();
        let r = M / 2;
        for y in 0..height {
            let Some(w) = Windows::<M>::of(a, width, height, y) else {
                assert!(y < r || y + r >= height || width < M);
                continue;
            };
            assert_eq!(w.len(), width - 2 * r);
            for i in 0..w.len() {
                stats::gather(a, width, height, r + i, y, M, &mut buf);
                let (mean, std) = stats::mean_std(&buf);
                assert_eq!(w.centres()[i], a[y * width + r + i]);
                assert_eq!(
                    w.mean_std(i).0.to_bits(),
                    mean.to_bits(),
                    "M {M} ({}, {y})",
                    r + i
                );
                assert_eq!(w.mean_std(i).1.to_bits(), std.to_bits());
            }
        }
    }

    #[test]
    fn interior_statistics_are_the_per_pixel_ones_bit_for_bit() {
        for (width, height) in [(37, 11), (7, 7), (3, 3), (9, 2)] {
            for plain in [false, true] {
                let a = plane(width, height, (width * height) as u64, plain);
                check::<3>(&a, width, height);
                check::<5>(&a, width, height);
                check::<7>(&a, width, height);
            }
        }
    }

    #[test]
    fn the_median_network_is_the_median_without_negative_zeros() {
        let mut buf = Vec::new();
        let (width, height) = (40, 9);
        for seed in 0..20 {
            let a = plane(width, height, seed, true);
            assert!(!has_negative_zero(&a));
            for y in 1..height - 1 {
                let w = Windows::<3>::of(&a, width, height, y).unwrap();
                for i in 0..w.len() {
                    stats::gather(&a, width, height, 1 + i, y, 3, &mut buf);
                    let m = stats::median(&mut buf);
                    assert_eq!(f64::from(w.median(i)).to_bits(), m.to_bits());
                }
            }
        }
        let mut a = vec![1.0; 10000];
        a[7777] = -0.0;
        assert!(has_negative_zero(&a));
        assert!(has_negative_zero(&plane(40, 9, 1, false)));
    }

    #[test]
    fn borders_are_the_columns_outside_the_interior() {
        assert_eq!(borders(10, 1).collect::<Vec<_>>(), vec![0, 9]);
        assert_eq!(borders(10, 0).count(), 0);
        assert_eq!(borders(5, 2).collect::<Vec<_>>(), vec![0, 1, 3, 4]);
        assert_eq!(borders(3, 2).collect::<Vec<_>>(), vec![0, 1, 2]);
        assert_eq!(borders(1, 1).collect::<Vec<_>>(), vec![0]);
    }
}
