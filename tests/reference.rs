//! The paper preset checked against a slow, literal implementation of docs/algorithm.md
//! section 1, written separately from the crate (no shared code): nested loops, full sorts,
//! direct formulas. Random images with planted fireflies, random parameters.

mod common;
use awam::{Image, Params, Transfer};
use common::Rng;

/// Literal steps 1–5 on one plane.
fn reference_plane(a: &[f64], w: usize, h: usize, p: &Params) -> Vec<f64> {
    let window = |x: usize, y: usize, m: usize| -> Vec<(usize, usize)> {
        let r = (m / 2) as i64;
        let mut v = Vec::new();
        for yy in (y as i64 - r)..=(y as i64 + r) {
            for xx in (x as i64 - r)..=(x as i64 + r) {
                if xx >= 0 && yy >= 0 && (xx as usize) < w && (yy as usize) < h {
                    v.push((xx as usize, yy as usize));
                }
            }
        }
        v
    };
    let stats = |img: &[f64], x: usize, y: usize| -> (f64, f64, f64) {
        let vals: Vec<f64> = window(x, y, p.window)
            .iter()
            .map(|&(i, j)| img[j * w + i])
            .collect();
        let n = vals.len() as f64;
        let mean = vals.iter().sum::<f64>() / n;
        let sd = (vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        let mut s = vals.clone();
        s.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let k = s.len();
        let med = if k % 2 == 1 {
            s[k / 2]
        } else {
            (s[k / 2 - 1] + s[k / 2]) / 2.0
        };
        (mean, sd, med)
    };
    // step 2
    let mut a1 = a.to_vec();
    for y in 0..h {
        for x in 0..w {
            let (_, sd, med) = stats(a, x, y);
            if a[y * w + x] > med + p.firefly_k * sd {
                a1[y * w + x] = med;
            }
        }
    }
    // step 3
    let mut b = vec![false; w * h];
    for y in 0..h {
        for x in 0..w {
            let (mean, sd, _) = stats(&a1, x, y);
            b[y * w + x] = (a1[y * w + x] - mean).abs() > p.threshold * sd;
        }
    }
    // steps 4-5
    let mut out = a1.clone();
    for y in 0..h {
        for x in 0..w {
            if !b[y * w + x] {
                continue;
            }
            let mut m = p.window;
            let clean = |m: usize| -> Vec<(usize, usize)> {
                window(x, y, m)
                    .into_iter()
                    .filter(|&(i, j)| !b[j * w + i])
                    .collect()
            };
            let mut s = clean(m);
            while s.len() < p.min_clean && m < p.max_window {
                m += 2;
                s = clean(m);
            }
            if s.is_empty() {
                continue;
            }
            let c = a1[y * w + x];
            let raw: Vec<(f64, f64)> = s
                .iter()
                .map(|&(i, j)| {
                    let d = (((i as f64) - (x as f64)).powi(2) + ((j as f64) - (y as f64)).powi(2))
                        .sqrt();
                    let v = a1[j * w + i];
                    (v, p.beta.powf(-d) * (-(v - c).abs() / p.sigma_i).exp())
                })
                .collect();
            let total: f64 = raw.iter().map(|r| r.1).sum();
            let eps = 1e-6;
            out[y * w + x] = if p.kappa == 0.0 {
                raw.iter()
                    .map(|&(v, wt)| wt / total * v.max(eps).ln())
                    .sum::<f64>()
                    .exp()
            } else {
                let lo = if p.kappa < 0.0 { eps } else { 0.0 };
                raw.iter()
                    .map(|&(v, wt)| wt / total * v.max(lo).powf(p.kappa))
                    .sum::<f64>()
                    .powf(1.0 / p.kappa)
            };
        }
    }
    out
}

fn random_plane(rng: &mut Rng, w: usize, h: usize, integer: bool) -> Vec<f64> {
    (0..w * h)
        .map(|i| {
            let x = (i % w) as f64;
            let base = 60.0 + 40.0 * (x / w as f64) + 50.0 * ((i / w) % 7 > 3) as u8 as f64;
            let mut v = base + 30.0 * (rng.unit() - 0.5);
            if rng.unit() < 0.02 {
                v = 250.0; // planted firefly
            }
            if integer {
                v = v.round().clamp(0.0, 255.0);
            }
            v
        })
        .collect()
}

#[test]
fn paper_preset_matches_the_literal_reference() {
    let mut rng = Rng(7);
    for case in 0..24 {
        let (w, h) = (5 + rng.below(20), 4 + rng.below(14));
        let window = [3, 3, 5, 7][rng.below(4)];
        let p = Params {
            preset: awam::Preset::Paper,
            window,
            threshold: [0.5, 1.0, 1.5, 2.0, 3.0][rng.below(5)],
            firefly_k: [0.5, 1.0, 2.0, 2.5, 4.0, 6.0][rng.below(6)],
            min_clean: rng.below(12),
            max_window: window + 2 * rng.below(4),
            beta: 1.1 + 2.0 * rng.unit(),
            sigma_i: 2.0 + 40.0 * rng.unit(),
            kappa: [1.0, 0.0, 2.0, -1.0, 0.5][rng.below(5)],
        };
        let planes: Vec<Vec<f64>> = (0..3)
            .map(|_| random_plane(&mut rng, w, h, case % 2 == 0))
            .collect();
        let img = Image::new(
            w,
            h,
            planes
                .iter()
                .map(|p| p.iter().map(|&v| v as f32).collect())
                .collect(),
            None,
            Transfer::Srgb255,
        )
        .unwrap();
        let got = awam::denoise(&img, &p).unwrap();
        for (c, plane) in planes.iter().enumerate() {
            let want = reference_plane(
                &plane
                    .iter()
                    .map(|&v| f64::from(v as f32))
                    .collect::<Vec<_>>(),
                w,
                h,
                &p,
            );
            for (i, (&g, &r)) in got.image.color[c].iter().zip(&want).enumerate() {
                assert!(
                    (f64::from(g) - r).abs() <= 1e-3 * r.abs().max(1.0),
                    "case {case} {w}x{h} {p:?}: channel {c} pixel {i}: {g} vs {r}"
                );
            }
        }
    }
}
