//! Median filter: the median of the (2r+1)² window of each channel, borders replicated
//! (OpenCV `medianBlur` with ksize = 2r+1). On 8-bit input every median is an input value,
//! so the result equals OpenCV's exactly.

use super::{padded, replicate};
use rayon::prelude::*;

/// Filters one plane with a (2·radius+1)² median.
pub fn median(plane: &[f32], width: usize, height: usize, radius: usize, out: &mut [f32]) {
    let pad = padded(plane, width, height, radius, replicate);
    let pw = width + 2 * radius;
    let k = 2 * radius + 1;
    out.par_chunks_mut(width).enumerate().for_each_init(
        || Vec::with_capacity(k * k),
        |buf, (y, row)| {
            for (x, o) in row.iter_mut().enumerate() {
                buf.clear();
                for yy in y..y + k {
                    buf.extend_from_slice(&pad[yy * pw + x..yy * pw + x + k]);
                }
                let mid = buf.len() / 2;
                *o = *buf.select_nth_unstable_by(mid, f32::total_cmp).1;
            }
        },
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Slow twin: explicit clamped indices and a full sort.
    fn reference(p: &[f32], w: usize, h: usize, r: usize) -> Vec<f32> {
        let mut out = vec![0.0; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut v = Vec::new();
                for dy in -(r as isize)..=r as isize {
                    for dx in -(r as isize)..=r as isize {
                        let yy = (y as isize + dy).clamp(0, h as isize - 1) as usize;
                        let xx = (x as isize + dx).clamp(0, w as isize - 1) as usize;
                        v.push(p[yy * w + xx]);
                    }
                }
                v.sort_by(|a, b| a.partial_cmp(b).unwrap());
                out[y * w + x] = v[v.len() / 2];
            }
        }
        out
    }

    #[test]
    fn matches_the_slow_twin() {
        let mut s = 12345u64;
        let (w, h) = (17, 11);
        let p: Vec<f32> = (0..w * h)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((s >> 33) % 256) as f32
            })
            .collect();
        for r in 1..=3 {
            let mut out = vec![0.0; w * h];
            median(&p, w, h, r, &mut out);
            assert_eq!(out, reference(&p, w, h, r), "radius {r}");
        }
    }

    #[test]
    fn removes_an_impulse() {
        let mut p = vec![5.0; 25];
        p[12] = 255.0;
        let mut out = vec![0.0; 25];
        median(&p, 5, 5, 1, &mut out);
        assert_eq!(out, vec![5.0; 25]);
    }
}
