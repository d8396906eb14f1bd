//! Gaussian blur: a separable kernel `exp(−i²/2σ²)`, normalised, of OpenCV's automatic size
//! for 8-bit images (`round(6σ + 1) | 1` taps), borders mirrored (`BORDER_REFLECT_101`),
//! as `GaussianBlur(src, (0, 0), σ)`.

use super::reflect101;
use rayon::prelude::*;

/// The radius of the kernel for this σ: half of OpenCV's size `round(6σ + 1) | 1`.
pub fn radius(sigma: f64) -> usize {
    (((sigma * 3.0 * 2.0 + 1.0).round() as usize) | 1) / 2
}

/// The normalised 1-D kernel OpenCV uses for an 8-bit image and this σ.
pub fn kernel(sigma: f64) -> Vec<f64> {
    let size = 2 * radius(sigma) + 1;
    let c = (size / 2) as f64;
    let mut k: Vec<f64> = (0..size)
        .map(|i| {
            // the centre tap is 1 even when 2σ² underflows to 0 (0/0 would be NaN)
            let d = i as f64 - c;
            if d == 0.0 {
                1.0
            } else {
                (-d.powi(2) / (2.0 * sigma * sigma)).exp()
            }
        })
        .collect();
    let s: f64 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= s);
    k
}

/// Blurs one plane.
pub fn gaussian(plane: &[f32], width: usize, height: usize, sigma: f64, out: &mut [f32]) {
    let k = kernel(sigma);
    let r = (k.len() / 2) as isize;
    let mut tmp = vec![0f32; plane.len()];
    tmp.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
        let src = &plane[y * width..(y + 1) * width];
        for (x, o) in row.iter_mut().enumerate() {
            let s: f64 = k
                .iter()
                .enumerate()
                .map(|(i, &kv)| kv * f64::from(src[reflect101(x as isize + i as isize - r, width)]))
                .sum();
            *o = s as f32;
        }
    });
    out.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
        for (x, o) in row.iter_mut().enumerate() {
            let s: f64 = k
                .iter()
                .enumerate()
                .map(|(i, &kv)| {
                    kv * f64::from(tmp[reflect101(y as isize + i as isize - r, height) * width + x])
                })
                .sum();
            *o = s as f32;
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_size_follows_opencv() {
        assert_eq!(kernel(0.6).len(), 5);
        assert_eq!(kernel(0.9).len(), 7);
        assert_eq!(kernel(1.3).len(), 9);
        assert_eq!(kernel(2.0).len(), 13);
        assert!((kernel(1.0).iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }

    /// Slow twin: the full 2-D convolution with the outer-product kernel.
    #[test]
    fn matches_the_2d_convolution() {
        let (w, h) = (9, 7);
        let p: Vec<f32> = (0..w * h).map(|i| ((i * 37) % 101) as f32).collect();
        let sigma = 1.1;
        let k = kernel(sigma);
        let r = (k.len() / 2) as isize;
        let mut out = vec![0.0; w * h];
        gaussian(&p, w, h, sigma, &mut out);
        for y in 0..h {
            for x in 0..w {
                let mut s = 0.0;
                for (j, kj) in k.iter().enumerate() {
                    for (i, ki) in k.iter().enumerate() {
                        let yy = reflect101(y as isize + j as isize - r, h);
                        let xx = reflect101(x as isize + i as isize - r, w);
                        s += kj * ki * f64::from(p[yy * w + xx]);
                    }
                }
                assert!((f64::from(out[y * w + x]) - s).abs() < 1e-3, "{x},{y}");
            }
        }
    }

    #[test]
    fn constant_stays_constant() {
        let p = vec![42.0; 30];
        let mut out = vec![0.0; 30];
        gaussian(&p, 6, 5, 2.0, &mut out);
        assert!(out.iter().all(|&v| (v - 42.0).abs() < 1e-4));
    }
}
