//! Reconstruction of noisy pixels with adaptive window growth (docs/algorithm.md 1.4–1.5,
//! paper §3.2).
//!
//! Only pixels the mask flags change. For such a pixel, `S` is the set of clean pixels of
//! its m×m window (cut to the image; the centre is noisy so never in `S`). While `|S| < n`
//! and the window is smaller than `m_max`, the window grows by 2 and `S` is recomputed. An
//! empty `S` leaves the pixel at its `A1` value; otherwise it becomes the weighted power
//! mean of `S` with spatial × photometric weights against the centre's `A1` value.

use super::aggregate::{at_least, normalize_log_weights, photometric, power_mean};
use super::exp::exp_nonpositive;
use crate::cpu::Isa;
use crate::default::pass::reconstruct_row_on;
use crate::params::Params;
use crate::stats::span;
use rayon::prelude::*;

/// Scratch for one noisy pixel, reused across a row.
#[derive(Default)]
pub(crate) struct Scratch {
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
    reconstruct_on(Isa::detect(), a1, noisy, width, height, p, out);
}

/// [`reconstruct`] with its rows built for `isa`.
fn reconstruct_on(
    isa: Isa,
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
            reconstruct_row_on(isa, a1, noisy, width, height, y, p, &spatial, s, orow);
        });
}

/// Row `y` of [`reconstruct`]. The noisy interior pixels whose 3×3 windows need no growth
/// (the paper preset's common case) go through [`Ring`] sixteen at a time; every other one
/// through [`reconstruct_pixel`]. Both take the same steps in the same order, so which one a
/// pixel goes through does not change its bits (the tests check it).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn row(
    a1: &[f32],
    noisy: &[u8],
    width: usize,
    height: usize,
    y: usize,
    p: &Params,
    spatial: &Spatial,
    s: &mut Scratch,
    orow: &mut [f32],
) {
    // every pixel keeps its A1 value but the noisy ones
    orow.copy_from_slice(&a1[y * width..][..width]);
    let interior_row = p.window == 3 && y > 0 && y + 1 < height;
    let mut ring = Ring::new(spatial);
    for (x, _) in noisy[y * width..][..width]
        .iter()
        .enumerate()
        .filter(|(_, &b)| b != 0)
    {
        if interior_row && x > 0 && x + 1 < width {
            match ring.take(a1, noisy, width, x, y, p) {
                Taken::Held => {
                    if ring.n == GROUP {
                        ring.flush(p, s, orow);
                    }
                    continue;
                }
                // S is empty and stays so: the pixel keeps its A1 value
                Taken::Empty => continue,
                Taken::Grows => {}
            }
        }
        orow[x] = reconstruct_pixel(a1, noisy, width, height, x, y, p, spatial, s);
    }
    ring.flush(p, s, orow);
}

/// The pixels [`Ring`] filters together.
const GROUP: usize = 16;

/// The 3×3 neighbours of a pixel in raster order, as (dx + 1, dy + 1).
const RING3: [(usize, usize); 8] = [
    (0, 0),
    (1, 0),
    (2, 0),
    (0, 1),
    (2, 1),
    (0, 2),
    (1, 2),
    (2, 2),
];

/// What [`Ring::take`] did with a noisy pixel.
enum Taken {
    /// Added to the group.
    Held,
    /// No clean neighbour, and the window cannot grow.
    Empty,
    /// Fewer than n clean neighbours: its window grows, [`reconstruct_pixel`]'s work.
    Grows,
}

/// Up to [`GROUP`] noisy pixels whose whole 3×3 windows are inside the image and need no
/// growth, filtered together: [`reconstruct_pixel`]'s steps, with the eight neighbours of
/// every pixel in fixed slots and the pixels in the lanes of each slot, so that every step
/// is a loop across the pixels, which vectorises, and no step mixes lanes. A noisy
/// neighbour's slot is left out of the largest exponent and adds −0.0, the identity of IEEE
/// addition, to the sums: each sum is the one over the clean neighbours alone, in the same
/// order.
struct Ring {
    spatial: [f64; 8],
    values: [[f64; GROUP]; 8],
    clean: [[bool; GROUP]; 8],
    centre: [f64; GROUP],
    x: [usize; GROUP],
    n: usize,
}

impl Ring {
    fn new(spatial: &Spatial) -> Ring {
        Ring {
            spatial: spatial.ring3,
            values: [[0.0; GROUP]; 8],
            clean: [[false; GROUP]; 8],
            centre: [0.0; GROUP],
            x: [0; GROUP],
            n: 0,
        }
    }

    /// Adds the noisy pixel (`x`, `y`) to the group if its 3×3 window (whole inside the
    /// image) holds at least n clean pixels, or cannot grow and holds some.
    #[inline(always)]
    fn take(
        &mut self,
        a1: &[f32],
        noisy: &[u8],
        width: usize,
        x: usize,
        y: usize,
        p: &Params,
    ) -> Taken {
        let rows = [
            (y - 1) * width + x - 1,
            y * width + x - 1,
            (y + 1) * width + x - 1,
        ];
        let mut count = 0;
        for (k, (dx, dy)) in RING3.into_iter().enumerate() {
            let clean = noisy[rows[dy] + dx] == 0;
            self.clean[k][self.n] = clean;
            count += usize::from(clean);
        }
        if count < p.min_clean && p.max_window > 3 {
            return Taken::Grows;
        }
        if count == 0 {
            return Taken::Empty;
        }
        for (k, (dx, dy)) in RING3.into_iter().enumerate() {
            self.values[k][self.n] = f64::from(a1[rows[dy] + dx]);
        }
        self.centre[self.n] = f64::from(a1[y * width + x]);
        self.x[self.n] = x;
        self.n += 1;
        Taken::Held
    }

    /// Filters the pixels held into `orow` and empties the group. Lanes past `n` hold what
    /// an earlier group left there; their results are not used.
    #[inline(always)]
    fn flush(&mut self, p: &Params, s: &mut Scratch, orow: &mut [f32]) {
        if self.n == 0 {
            return;
        }
        let (values, clean) = (&self.values, &self.clean);
        // log weights, then the largest of each pixel's (any order finds the same value:
        // no NaN here, and every log weight is below 0)
        let mut w = [[0.0; GROUP]; 8];
        let mut max = [f64::NEG_INFINITY; GROUP];
        for k in 0..8 {
            for j in 0..GROUP {
                let lw = self.spatial[k] - photometric(values[k][j], self.centre[j], p.sigma_i);
                w[k][j] = if clean[k][j] { lw } else { f64::NEG_INFINITY };
                max[j] = if max[j] >= w[k][j] { max[j] } else { w[k][j] };
            }
        }
        // normalize_log_weights
        let mut sum = [0.0; GROUP];
        for k in 0..8 {
            for j in 0..GROUP {
                let e = exp_nonpositive(w[k][j] - max[j]);
                w[k][j] = if clean[k][j] { e } else { -0.0 };
                sum[j] += w[k][j];
            }
        }
        for row in &mut w {
            for j in 0..GROUP {
                row[j] /= sum[j];
            }
        }
        if p.kappa == 1.0 {
            // power_mean's arithmetic branch
            let mut mean = [-0.0; GROUP];
            for k in 0..8 {
                for j in 0..GROUP {
                    let t = w[k][j] * at_least(values[k][j], 0.0);
                    mean[j] += if clean[k][j] { t } else { -0.0 };
                }
            }
            for j in 0..self.n {
                orow[self.x[j]] = mean[j] as f32;
            }
        } else {
            for j in 0..self.n {
                s.values.clear();
                s.weights.clear();
                for k in (0..8).filter(|&k| clean[k][j]) {
                    s.values.push(values[k][j]);
                    s.weights.push(w[k][j]);
                }
                orow[self.x[j]] = power_mean(&s.values, &s.weights, p.kappa) as f32;
            }
        }
        self.n = 0;
    }
}

/// The spatial half of every log weight, `−d·ln β`, for each offset of the largest window:
/// the same operations `super::aggregate::log_weight` (a test twin) does on the distance,
/// done once.
pub(crate) struct Spatial {
    side: usize,
    terms: Vec<f64>,
    /// The terms of the eight neighbours at distance 1 or √2, in [`RING3`]'s order.
    ring3: [f64; 8],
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
        let mut spatial = Spatial {
            side,
            terms,
            ring3: [0.0; 8],
        };
        // the window is at least 3×3 (`Params::validate`)
        spatial.ring3 = RING3.map(|(dx, dy)| spatial.at(dx + 1, 2, dy + 1, 2));
        spatial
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
    use crate::paper::interior::tests::plane;

    /// [`reconstruct`] as it reads: every noisy pixel through [`reconstruct_pixel`].
    fn reconstruct_slow(
        a1: &[f32],
        noisy: &[u8],
        width: usize,
        height: usize,
        p: &Params,
    ) -> Vec<f32> {
        let spatial = Spatial::new(p);
        let mut s = Scratch::default();
        let mut out = a1.to_vec();
        for y in 0..height {
            for x in 0..width {
                if noisy[y * width + x] != 0 {
                    out[y * width + x] =
                        reconstruct_pixel(a1, noisy, width, height, x, y, p, &spatial, &mut s);
                }
            }
        }
        out
    }

    /// A mask with about one pixel in `every` noisy (all of them for 1).
    fn mask(n: usize, every: u64, seed: u64) -> Vec<u8> {
        let mut s = seed ^ 0x9e37_79b9_7f4a_7c15;
        (0..n)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                u8::from((s >> 33) % every == 0)
            })
            .collect()
    }

    #[test]
    fn every_isa_gives_the_per_pixel_bits() {
        let variants = [
            Params::PAPER,
            Params {
                kappa: 0.0,
                ..Params::PAPER
            },
            Params {
                kappa: 2.0,
                ..Params::PAPER
            },
            Params {
                kappa: -1.5,
                ..Params::PAPER
            },
            Params {
                min_clean: 8,
                ..Params::PAPER
            },
            Params {
                min_clean: 1,
                max_window: 3,
                ..Params::PAPER
            },
            Params {
                sigma_i: 0.3,
                beta: 1.05,
                ..Params::PAPER
            },
            Params {
                window: 5,
                ..Params::PAPER
            },
        ];
        let mut through_ring = 0;
        for (width, height) in [(37, 23), (3, 3), (2, 9), (64, 5)] {
            for seed in 1..4 {
                let a = plane(width, height, seed, seed == 1);
                for every in [1, 3, 12] {
                    let noisy = mask(a.len(), every, seed);
                    for p in &variants {
                        let want = reconstruct_slow(&a, &noisy, width, height, p);
                        for isa in Isa::all() {
                            let mut got = vec![f32::NAN; a.len()];
                            reconstruct_on(isa, &a, &noisy, width, height, p, &mut got);
                            let (g, w): (Vec<u32>, Vec<u32>) = (
                                got.iter().map(|v| v.to_bits()).collect(),
                                want.iter().map(|v| v.to_bits()).collect(),
                            );
                            assert_eq!(
                                g, w,
                                "{isa:?} {width}x{height} seed {seed} 1/{every} {p:?}"
                            );
                        }
                        let spatial = Spatial::new(p);
                        let mut ring = Ring::new(&spatial);
                        through_ring += (1..height.saturating_sub(1))
                            .flat_map(|y| (1..width.saturating_sub(1)).map(move |x| (x, y)))
                            .filter(|&(x, y)| noisy[y * width + x] != 0 && p.window == 3)
                            .filter(|&(x, y)| {
                                ring.n = 0;
                                matches!(ring.take(&a, &noisy, width, x, y, p), Taken::Held)
                            })
                            .count();
                    }
                }
            }
        }
        assert!(
            through_ring > 1000,
            "the vectorised path ran for {through_ring} pixels"
        );
    }

    #[test]
    fn noisy_neighbours_add_nothing_not_even_a_zeros_sign() {
        // clean neighbours of -0.0 among noisy ones: every sum over the ring holds -0.0
        // lanes; the result's bits are those of the clean pixels' own sums
        let mut a1 = [-0.0f32; 9];
        let mut noisy = [0u8; 9];
        for k in [0, 2, 4, 6, 8] {
            a1[k] = 5.0;
            noisy[k] = 1;
        }
        for kappa in [1.0, 2.0, 0.0] {
            let p = Params {
                kappa,
                min_clean: 1,
                ..Params::PAPER
            };
            let want = reconstruct_slow(&a1, &noisy, 3, 3, &p);
            for isa in Isa::all() {
                let mut got = [f32::NAN; 9];
                reconstruct_on(isa, &a1, &noisy, 3, 3, &p, &mut got);
                assert_eq!(got[4].to_bits(), want[4].to_bits(), "{isa:?} kappa {kappa}");
            }
        }
    }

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
