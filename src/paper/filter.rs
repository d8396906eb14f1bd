//! Reconstruction of noisy pixels with adaptive window growth (docs/algorithm.md 1.4–1.5,
//! paper §3.2).
//!
//! Only pixels the mask flags change. For such a pixel, `S` is the set of clean pixels of
//! its m×m window (cut to the image; the centre is noisy so never in `S`). While `|S| < n`
//! and the window is smaller than `m_max`, the window grows by 2 and `S` is recomputed. An
//! empty `S` leaves the pixel at its `A1` value; otherwise it becomes the weighted power
//! mean of `S` with spatial × photometric weights against the centre's `A1` value.

use super::aggregate::{normalize_log_weights, photometric, power_mean};
use crate::params::Params;
use crate::stats::span;
use rayon::prelude::*;

/// Scratch for one noisy pixel, reused across a row.
#[derive(Default)]
struct Scratch {
    values: Vec<f64>,
    weights: Vec<f64>,
}

/// The final window side used for the noisy pixel at `(x, y)`: grows from `m` by 2 while
/// fewer than `n` clean pixels are inside and the side is below `m_max`.
pub fn grown_window(
    mask: &[u8],
    width: usize,
    height: usize,
    x: usize,
    y: usize,
    p: &Params,
) -> usize {
    let mut m = p.window;
    while clean_count(mask, width, height, x, y, m) < p.min_clean && m < p.max_window {
        m += 2;
    }
    m
}

fn clean_count(mask: &[u8], width: usize, height: usize, x: usize, y: usize, m: usize) -> usize {
    let r = m / 2;
    let (x0, x1) = span(x, r, width);
    let (y0, y1) = span(y, r, height);
    (y0..y1)
        .map(|yy| {
            mask[yy * width + x0..yy * width + x1]
                .iter()
                .filter(|&&b| b == 0)
                .count()
        })
        .sum()
}

/// Writes the filtered plane to `out`: `a1` where `noisy` is 0, the reconstruction elsewhere.
pub fn reconstruct(
    a1: &[f32],
    noisy: &[u8],
    width: usize,
    height: usize,
    p: &Params,
    out: &mut [f32],
) {
    debug_assert_eq!(a1.len(), width * height);
    let spatial = Spatial::new(p);
    out.par_chunks_mut(width)
        .enumerate()
        .for_each_init(Scratch::default, |s, (y, orow)| {
            // every pixel keeps its A1 value but the noisy ones
            orow.copy_from_slice(&a1[y * width..][..width]);
            for (x, _) in noisy[y * width..][..width]
                .iter()
                .enumerate()
                .filter(|(_, &b)| b != 0)
            {
                orow[x] = reconstruct_pixel(a1, noisy, width, height, x, y, p, &spatial, s);
            }
        });
}

/// The spatial half of every log weight, `−d·ln β`, for each offset of the largest window:
/// the same operations `super::aggregate::log_weight` (a test twin) does on the distance,
/// done once.
struct Spatial {
    side: usize,
    terms: Vec<f64>,
}

impl Spatial {
    fn new(p: &Params) -> Spatial {
        let (side, ln_beta) = (p.max_window, p.beta.ln());
        let r = (side / 2) as f64;
        let terms = (0..side * side)
            .map(|k| {
                let (dx, dy) = ((k % side) as f64 - r, (k / side) as f64 - r);
                let distance = (dx * dx + dy * dy).sqrt();
                -distance * ln_beta
            })
            .collect();
        Spatial { side, terms }
    }

    /// `−d·ln β` at offset (`xx − x`, `yy − y`), both within the largest window.
    #[inline]
    fn at(&self, xx: usize, x: usize, yy: usize, y: usize) -> f64 {
        let r = self.side / 2;
        self.terms[(yy + r - y) * self.side + (xx + r - x)]
    }
}

#[allow(clippy::too_many_arguments)]
fn reconstruct_pixel(
    a1: &[f32],
    noisy: &[u8],
    width: usize,
    height: usize,
    x: usize,
    y: usize,
    p: &Params,
    spatial: &Spatial,
    s: &mut Scratch,
) -> f32 {
    let m = grown_window(noisy, width, height, x, y, p);
    let r = m / 2;
    let (x0, x1) = span(x, r, width);
    let (y0, y1) = span(y, r, height);
    let centre = f64::from(a1[y * width + x]);
    s.values.clear();
    s.weights.clear();
    for yy in y0..y1 {
        let (arow, nrow) = (&a1[yy * width..][..width], &noisy[yy * width..][..width]);
        for xx in x0..x1 {
            if nrow[xx] != 0 {
                continue;
            }
            let v = f64::from(arow[xx]);
            s.values.push(v);
            s.weights
                .push(spatial.at(xx, x, yy, y) - photometric(v, centre, p.sigma_i));
        }
    }
    if s.values.is_empty() {
        return a1[y * width + x];
    }
    normalize_log_weights(&mut s.weights);
    power_mean(&s.values, &s.weights, p.kappa) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(window: usize, min_clean: usize, max_window: usize) -> Params {
        Params {
            window,
            min_clean,
            max_window,
            ..Params::PAPER
        }
    }

    #[test]
    fn the_spatial_table_is_the_log_weights_distance_term() {
        use super::super::aggregate::log_weight;
        for (max_window, beta) in [(9, 1.5), (3, 1.0001), (255, 7.0)] {
            let p = Params {
                max_window,
                beta,
                ..Params::PAPER
            };
            let t = Spatial::new(&p);
            let (r, c) = (max_window / 2, 300);
            for yy in c - r..=c + r {
                for xx in c - r..=c + r {
                    let d =
                        ((xx as f64 - c as f64).powi(2) + (yy as f64 - c as f64).powi(2)).sqrt();
                    let want = log_weight(d, beta.ln(), 3.25, 1.5, 20.0);
                    let got = t.at(xx, c, yy, c) - photometric(3.25, 1.5, 20.0);
                    assert_eq!(got.to_bits(), want.to_bits(), "({xx}, {yy})");
                }
            }
        }
    }

    #[test]
    fn window_grows_until_enough_clean_pixels() {
        // 9x9, everything noisy except a ring at Chebyshev distance 3 from the centre.
        let (w, h) = (9, 9);
        let mut mask = vec![1u8; w * h];
        for y in 0..h {
            for x in 0..w {
                if (x as i32 - 4).abs().max((y as i32 - 4).abs()) == 3 {
                    mask[y * w + x] = 0;
                }
            }
        }
        assert_eq!(grown_window(&mask, w, h, 4, 4, &params(3, 1, 9)), 7);
        // growth stops at m_max even when S stays empty
        assert_eq!(grown_window(&mask, w, h, 4, 4, &params(3, 1, 5)), 5);
        // enough clean pixels at once: no growth
        assert_eq!(
            grown_window(&vec![0u8; w * h], w, h, 4, 4, &params(3, 4, 9)),
            3
        );
        // n larger than what fits grows all the way to m_max
        assert_eq!(grown_window(&mask, w, h, 4, 4, &params(3, 25, 9)), 9);
    }

    #[test]
    fn clean_pixels_keep_their_value_and_empty_s_keeps_a1() {
        let a1 = [1.0, 2.0, 3.0, 4.0];
        let mut out = [0.0; 4];
        reconstruct(&a1, &[0, 0, 0, 0], 2, 2, &Params::PAPER, &mut out);
        assert_eq!(out, a1);
        reconstruct(&a1, &[1, 1, 1, 1], 2, 2, &Params::PAPER, &mut out);
        assert_eq!(out, a1);
    }

    /// 3x3 with a noisy centre; all eight neighbours clean.
    fn centre_case(kappa: f64) -> (f32, f64) {
        let a1 = [10.0f32, 20.0, 10.0, 20.0, 100.0, 20.0, 10.0, 20.0, 10.0];
        let mut mask = [0u8; 9];
        mask[4] = 1;
        let p = Params {
            kappa,
            beta: 2.0,
            sigma_i: 50.0,
            ..Params::PAPER
        };
        let mut out = [0.0; 9];
        reconstruct(&a1, &mask, 3, 3, &p, &mut out);
        // by hand: edge neighbours (20) at d = 1: alpha = 1/2, s = exp(-80/50);
        // corners (10) at d = sqrt 2: alpha = 2^-sqrt2, s = exp(-90/50).
        let we = 0.5 * (-1.6f64).exp();
        let wc = 2f64.powf(-2f64.sqrt()) * (-1.8f64).exp();
        let (we, wc) = (we / (4.0 * (we + wc)), wc / (4.0 * (we + wc)));
        let expect = if kappa == 0.0 {
            (4.0 * we * 20f64.ln() + 4.0 * wc * 10f64.ln()).exp()
        } else {
            (4.0 * we * 20f64.powf(kappa) + 4.0 * wc * 10f64.powf(kappa)).powf(1.0 / kappa)
        };
        assert!(out.iter().enumerate().all(|(i, &v)| i == 4 || v == a1[i]));
        (out[4], expect)
    }

    #[test]
    fn aggregation_by_hand_for_kappa_1_0_2() {
        for kappa in [1.0, 0.0, 2.0] {
            let (got, expect) = centre_case(kappa);
            assert!(
                (f64::from(got) - expect).abs() < 1e-4,
                "kappa {kappa}: {got} vs {expect}"
            );
        }
        // the three means are ordered geometric < arithmetic < quadratic
        let (g, a, q) = (centre_case(0.0).0, centre_case(1.0).0, centre_case(2.0).0);
        assert!(g < a && a < q, "{g} {a} {q}");
    }

    #[test]
    fn border_pixel_uses_the_cut_window() {
        // 3x3, noisy corner (0,0): its 3x3 window holds only (1,0), (0,1), (1,1).
        let a1 = [50.0f32, 10.0, 99.0, 10.0, 40.0, 99.0, 99.0, 99.0, 99.0];
        let mut mask = [0u8; 9];
        mask[0] = 1;
        let p = Params {
            beta: 2.0,
            sigma_i: 1e9,
            min_clean: 1,
            ..Params::PAPER
        };
        let mut out = [0.0; 9];
        reconstruct(&a1, &mask, 3, 3, &p, &mut out);
        let (we, wc) = (0.5, 2f64.powf(-2f64.sqrt()));
        let expect = (2.0 * we * 10.0 + wc * 40.0) / (2.0 * we + wc);
        assert!(
            (f64::from(out[0]) - expect).abs() < 1e-4,
            "{} vs {expect}",
            out[0]
        );
    }
}
