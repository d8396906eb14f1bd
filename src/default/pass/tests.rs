//! The filtering pass against its slow twin: each pixel on its own, in f64, with the
//! standard library's `exp`; and the same bits on every instruction set.

use super::*;
use crate::default::testing::planes;

/// The slow twin of a pass: each pixel on its own, windows cut to the image, f64 sums
/// and the standard library's `exp`.
fn pass_reference(
    values: &[Vec<f32>],
    z: &[Vec<f32>],
    guide: &[Vec<f32>],
    inv_sigma: &[f32],
    (width, height): (usize, usize),
    (window, max_window): (usize, usize),
    p: &Params,
) -> (Vec<Vec<f32>>, Vec<f32>) {
    let nc = values.len();
    let mut out = vec![vec![0f32; width * height]; nc];
    let mut centre = vec![0f32; width * height];
    for y in 0..height {
        for x in 0..width {
            let i = y * width + x;
            let dist = |j: usize| -> f64 {
                (0..nc)
                    .map(|c| f64::from((guide[c][j] - guide[c][i]).abs()))
                    .sum()
            };
            let dz: f64 = (0..nc)
                .map(|c| f64::from((z[c][i] - guide[c][i]).abs()))
                .sum();
            let s = f64::from(inv_sigma[i]);
            let wc = (-dz * s / p.threshold).exp();
            centre[i] = wc as f32;
            let (mut w, mut w2) = (wc, wc * wc);
            let mut acc: Vec<f64> = (0..nc).map(|c| wc * f64::from(values[c][i])).collect();
            for r in 1..=(max_window / 2) as isize {
                if r > (window / 2) as isize && w * w >= p.min_clean as f64 * w2 {
                    break;
                }
                for dy in -r..=r {
                    for dx in -r..=r {
                        let (ny, nx) = (y as isize + dy, x as isize + dx);
                        if dy.abs().max(dx.abs()) != r
                            || ny < 0
                            || nx < 0
                            || ny >= height as isize
                            || nx >= width as isize
                        {
                            continue;
                        }
                        let j = ny as usize * width + nx as usize;
                        let d = ((dy * dy + dx * dx) as f64).sqrt();
                        let wn = p.beta.powf(-d) * (-dist(j) * s).exp();
                        w += wn;
                        w2 += wn * wn;
                        for c in 0..nc {
                            acc[c] += wn * f64::from(values[c][j]);
                        }
                    }
                }
            }
            for c in 0..nc {
                out[c][i] = (acc[c] / w) as f32;
            }
        }
    }
    (out, centre)
}

/// Runs a pass on `isa`, returning the planes (unfinished) and the noisy mask.
#[allow(clippy::too_many_arguments)]
fn run_pass(
    isa: Isa,
    values: &[Vec<f32>],
    z: &[Vec<f32>],
    guide: &[Vec<f32>],
    inv_sigma: &[f32],
    (width, height): (usize, usize),
    (window, max_window): (usize, usize),
    p: &Params,
) -> (Vec<Vec<f32>>, Vec<u8>) {
    let pad = max_window / 2;
    let values: Vec<Padded> = values
        .iter()
        .map(|v| Padded::map(v, width, height, pad, |v| v))
        .collect();
    let guide: Vec<Padded> = guide
        .iter()
        .map(|v| Padded::map(v, width, height, pad, |v| v))
        .collect();
    let input = PassInput {
        values: &values,
        z,
        inv_sigma,
        width,
        height,
    };
    let mut out = vec![vec![0f32; width * height]; 3];
    let mut noisy = vec![0u8; width * height];
    pass_n::<3, _>(
        isa,
        &input,
        &guide,
        window,
        max_window,
        p,
        out.iter_mut()
            .map(|o| o.chunks_exact_mut(width).collect())
            .collect(),
        Some(&mut noisy),
        |v| v,
    );
    (out, noisy)
}

#[test]
fn pass_matches_slow_twin_on_every_instruction_set() {
    for (seed, (width, height), (window, max_window), n_eff) in [
        (1, (37, 23), (5, 9), 48),
        (2, (20, 31), (3, 7), 6),
        (3, (5, 4), (3, 9), 20),
        (4, (64, 17), (5, 5), 48),
    ] {
        let p = Params {
            min_clean: n_eff,
            ..Params::DEFAULT
        };
        let values = planes(width, height, 3, seed);
        let z: Vec<Vec<f32>> = values
            .iter()
            .map(|v| v.iter().map(|v| v.sqrt()).collect())
            .collect();
        let guide = planes(width, height, 3, seed + 100);
        let inv_sigma: Vec<f32> = planes(width, height, 1, seed + 200)[0]
            .iter()
            .map(|v| 1.0 + 4.0 * v.min(1.0))
            .collect();
        let size = (width, height);
        let win = (window, max_window);
        let (want, centre) = pass_reference(&values, &z, &guide, &inv_sigma, size, win, &p);
        let base = run_pass(Isa::Base, &values, &z, &guide, &inv_sigma, size, win, &p);
        for (c, (got, want)) in base.0.iter().zip(&want).enumerate() {
            for (i, (g, w)) in got.iter().zip(want).enumerate() {
                assert!(
                    (g - w).abs() <= 1e-4 * w.abs().max(1e-3),
                    "seed {seed} plane {c} pixel {i}: {g} against {w}"
                );
            }
        }
        for (i, (&m, &c)) in base.1.iter().zip(&centre).enumerate() {
            if (c - 0.5).abs() > 1e-4 {
                assert_eq!(
                    m == 255,
                    c < 0.5,
                    "seed {seed} pixel {i}: centre weight {c}"
                );
            }
        }
        for isa in Isa::all() {
            let got = run_pass(isa, &values, &z, &guide, &inv_sigma, size, win, &p);
            let bits =
                |v: &[Vec<f32>]| -> Vec<u32> { v.iter().flatten().map(|v| v.to_bits()).collect() };
            assert_eq!(bits(&got.0), bits(&base.0), "{isa:?}, seed {seed}");
            assert_eq!(got.1, base.1, "{isa:?}, seed {seed}");
        }
    }
}
