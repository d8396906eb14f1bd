//! The paper's four comparison filters (paper §4): median, Gaussian, bilateral and
//! non-local means, with OpenCV's `medianBlur`, `GaussianBlur`, `bilateralFilter` and
//! `fastNlMeansDenoisingColored` as the behaviour to match.
//!
//! They run on sRGB-encoded values on the 0–255 scale, the space OpenCV filters 8-bit
//! frames in, so that their parameters (bilateral σ_colour, NL-means h) mean what they mean
//! there. EXR input is clamped to 0–1 and sRGB-encoded first (not quantised), filtered, and
//! decoded back: like the 8-bit filters they stand for, they clip highlights above 1.

pub mod bilateral;
pub mod gaussian;
pub mod median;
pub mod nlmeans;

/// Index `i` (may be outside `0..n`) mirrored without repeating the edge sample:
/// `… 2 1 | 0 1 2 … n-1 | n-2 …` (OpenCV's `BORDER_REFLECT_101`).
#[inline]
pub fn reflect101(i: isize, n: usize) -> usize {
    let n = n as isize;
    if n == 1 {
        return 0;
    }
    let period = 2 * (n - 1);
    let mut j = i.rem_euclid(period);
    if j >= n {
        j = period - j;
    }
    j as usize
}

/// Index `i` clamped to `0..n` (OpenCV's `BORDER_REPLICATE`).
#[inline]
pub fn replicate(i: isize, n: usize) -> usize {
    i.clamp(0, n as isize - 1) as usize
}

/// A plane padded by `pad` on every side with `border`, row-major, `(width + 2 pad)` wide.
pub fn padded(
    plane: &[f32],
    width: usize,
    height: usize,
    pad: usize,
    border: fn(isize, usize) -> usize,
) -> Vec<f32> {
    let pw = width + 2 * pad;
    let mut out = Vec::with_capacity(pw * (height + 2 * pad));
    for y in 0..height + 2 * pad {
        let sy = border(y as isize - pad as isize, height);
        for x in 0..pw {
            out.push(plane[sy * width + border(x as isize - pad as isize, width)]);
        }
    }
    out
}

/// Splits rows of interleaved samples (`rows[y][x * nc + c]`) into `nc` planes.
pub fn deinterleave(rows: &[Vec<f32>], width: usize, nc: usize) -> Vec<Vec<f32>> {
    let mut out = vec![vec![0f32; width * rows.len()]; nc];
    for (y, row) in rows.iter().enumerate() {
        for x in 0..width {
            for (c, o) in out.iter_mut().enumerate() {
                o[y * width + x] = row[x * nc + c];
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn borders_follow_opencv() {
        let r: Vec<usize> = (-3..8).map(|i| reflect101(i, 5)).collect();
        assert_eq!(r, vec![3, 2, 1, 0, 1, 2, 3, 4, 3, 2, 1]);
        let c: Vec<usize> = (-2..7).map(|i| replicate(i, 5)).collect();
        assert_eq!(c, vec![0, 0, 0, 1, 2, 3, 4, 4, 4]);
        assert_eq!(reflect101(-5, 1), 0);
    }
}
