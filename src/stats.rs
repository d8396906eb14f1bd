//! Local window statistics shared by the detection steps: the cut-to-image window
//! (docs/algorithm.md 1.1), its median (even count: mean of the two middle values) and its
//! population mean and standard deviation (divide by |W|, centre included).

/// The half-open index range of a window of half-size `r` centred on `c`, cut to `0..n`.
#[inline]
pub fn span(c: usize, r: usize, n: usize) -> (usize, usize) {
    (c.saturating_sub(r), (c + r + 1).min(n))
}

/// Copies the `m × m` window around `(x, y)` of `plane`, cut to the image, into `buf`
/// (cleared first) as `f64`.
pub fn gather(
    plane: &[f32],
    width: usize,
    height: usize,
    x: usize,
    y: usize,
    m: usize,
    buf: &mut Vec<f64>,
) {
    let r = m / 2;
    let (x0, x1) = span(x, r, width);
    let (y0, y1) = span(y, r, height);
    buf.clear();
    for yy in y0..y1 {
        let row = &plane[yy * width..(yy + 1) * width];
        buf.extend(row[x0..x1].iter().map(|&v| f64::from(v)));
    }
}

/// Median of `values` (reordered in place); the mean of the two middle values for an
/// even count. `values` must not be empty or hold NaN.
pub fn median(values: &mut [f64]) -> f64 {
    let n = values.len();
    debug_assert!(n > 0);
    let mid = n / 2;
    let (lower, upper_mid, _) = values.select_nth_unstable_by(mid, f64::total_cmp);
    let upper_mid = *upper_mid;
    if n % 2 == 1 {
        upper_mid
    } else {
        let lower_mid = lower.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        0.5 * (lower_mid + upper_mid)
    }
}

/// Population mean and standard deviation (two passes, for accuracy). Empty input gives
/// `(0, 0)`.
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    if values.is_empty() {
        return (0.0, 0.0);
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
    (mean, var.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn span_cuts_at_borders() {
        assert_eq!(span(0, 1, 5), (0, 2));
        assert_eq!(span(4, 1, 5), (3, 5));
        assert_eq!(span(2, 1, 5), (1, 4));
        assert_eq!(span(1, 3, 3), (0, 3));
    }

    #[test]
    fn median_odd_and_even() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
        assert_eq!(median(&mut [7.0]), 7.0);
        // median of the 4-pixel corner window of a 3x3 image
        assert_eq!(median(&mut [10.0, 200.0, 10.0, 12.0]), 11.0);
    }

    #[test]
    fn mean_std_is_population() {
        let (m, s) = mean_std(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]);
        assert_eq!(m, 5.0);
        assert_eq!(s, 2.0);
        assert_eq!(mean_std(&[]), (0.0, 0.0));
    }

    #[test]
    fn gather_cuts_the_window() {
        // 3x3 image 0..9; the corner window of a 3x3 window holds 4 pixels.
        let plane: Vec<f32> = (0..9).map(|v| v as f32).collect();
        let mut buf = Vec::new();
        gather(&plane, 3, 3, 0, 0, 3, &mut buf);
        assert_eq!(buf, vec![0.0, 1.0, 3.0, 4.0]);
        gather(&plane, 3, 3, 1, 1, 3, &mut buf);
        assert_eq!(buf.len(), 9);
        gather(&plane, 3, 3, 2, 1, 3, &mut buf);
        assert_eq!(buf, vec![1.0, 2.0, 4.0, 5.0, 7.0, 8.0]);
    }
}
