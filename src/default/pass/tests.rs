//! The filtering pass against its slow twin: each pixel on its own, in f64, with the
//! standard library's `exp`; and the same bits on every instruction set.

use super::*;
use crate::default::testing::planes;

/// The slow twin of a pass: each pixel on its own, windows cut to the image, f64 sums
/// and the standard library's `exp`. Returns the result, the centre weights and the sharp
/// result (spatial weights β^(−3d), the same taps).
fn pass_reference(case: &Case, p: &Params) -> (Vec<Vec<f32>>, Vec<f32>, Vec<Vec<f32>>) {
    let Case {
        values,
        z,
        guide,
        inv_sigma,
        features,
        regression,
        target,
        others,
        size: (width, height),
        window: (window, max_window),
    } = case;
    let (width, height, window, max_window) = (*width, *height, *window, *max_window);
    let nc = values.len();
    let mut out = vec![vec![0f32; width * height]; nc];
    let mut sharp_out = vec![vec![0f32; width * height]; nc];
    let mut centre = vec![0f32; width * height];
    let sharp_beta = p.beta.powf(kernel::SHARP_DECAY);
    for y in 0..height {
        for x in 0..width {
            let i = y * width + x;
            let dist = |j: usize| -> f64 {
                (0..nc)
                    .map(|c| f64::from((guide[c][j] - guide[c][i]).abs()))
                    .sum()
            };
            let feature_dist = |j: usize| -> f64 {
                features
                    .iter()
                    .map(|f| f64::from((f[j] - f[i]).abs()))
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
            // the sharp result's Σ w and Σ w·x
            let mut sharp = (wc, acc.clone());
            // the regression's sums: Σ w·d, Σ w·d², Σ w·d·x per colour channel, and Σ w·d
            // over the centre and its first ring (the centre's own d is 0)
            let mut sd = vec![0f64; nc];
            let mut sdd = vec![0f64; nc];
            let mut sdx = vec![0f64; nc];
            let mut first_ring_d = vec![0f64; nc];
            // the other frames' 3×3 blocks, after the initial window (at least its first
            // ring) and before any growth
            let max_r = (max_window / 2) as isize;
            let others_at = ((window / 2).max(1) as isize).min(max_r);
            let add_others = |w: &mut f64,
                              w2: &mut f64,
                              acc: &mut [f64],
                              sharp: &mut (f64, Vec<f64>),
                              sd: &mut [f64],
                              sdd: &mut [f64],
                              sdx: &mut [f64]| {
                for o in others {
                    let r = max_r.min(1);
                    for dy in -r..=r {
                        for dx in -r..=r {
                            let (ny, nx) = (y as isize + dy, x as isize + dx);
                            if ny < 0 || nx < 0 || ny >= height as isize || nx >= width as isize {
                                continue;
                            }
                            let j = ny as usize * width + nx as usize;
                            let dist: f64 = (0..nc)
                                .map(|c| f64::from((o.guide[c][j] - guide[c][i]).abs()))
                                .sum();
                            let fdist: f64 = features
                                .iter()
                                .zip(&o.features)
                                .map(|(f, of)| f64::from((of[j] - f[i]).abs()))
                                .sum();
                            let d = ((dy * dy + dx * dx) as f64 + (o.dt * o.dt) as f64).sqrt();
                            let penalty = o.penalty.as_ref().map_or(0.0, |e| f64::from(e[i]));
                            let e = (-dist * s - fdist - penalty).exp();
                            let wn = p.beta.powf(-d) * e;
                            let ws = sharp_beta.powf(-d) * e;
                            *w += wn;
                            *w2 += wn * wn;
                            sharp.0 += ws;
                            for c in 0..nc {
                                acc[c] += wn * f64::from(o.values[c][j]);
                                sharp.1[c] += ws * f64::from(o.values[c][j]);
                                if regression.is_some() {
                                    let d = f64::from(o.features[c][j] - features[c][i]);
                                    sd[c] += wn * d;
                                    sdd[c] += wn * d * d;
                                    sdx[c] += wn * d * f64::from(o.values[c][j]);
                                }
                            }
                        }
                    }
                }
            };
            for r in 1..=max_r {
                if r == others_at + 1 {
                    add_others(
                        &mut w, &mut w2, &mut acc, &mut sharp, &mut sd, &mut sdd, &mut sdx,
                    );
                }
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
                        let e = (-dist(j) * s - feature_dist(j)).exp();
                        let wn = p.beta.powf(-d) * e;
                        let ws = sharp_beta.powf(-d) * e;
                        w += wn;
                        w2 += wn * wn;
                        sharp.0 += ws;
                        for c in 0..nc {
                            acc[c] += wn * f64::from(values[c][j]);
                            sharp.1[c] += ws * f64::from(values[c][j]);
                            if regression.is_some() {
                                let d = f64::from(features[c][j] - features[c][i]);
                                sd[c] += wn * d;
                                sdd[c] += wn * d * d;
                                sdx[c] += wn * d * f64::from(values[c][j]);
                            }
                        }
                    }
                }
                if r == 1 {
                    for c in 0..nc {
                        first_ring_d[c] = sd[c] / w;
                    }
                }
            }
            if others_at == max_r {
                add_others(
                    &mut w, &mut w2, &mut acc, &mut sharp, &mut sd, &mut sdd, &mut sdx,
                );
            }
            for c in 0..nc {
                sharp_out[c][i] = (sharp.1[c] / sharp.0) as f32;
                out[c][i] = match regression {
                    None => (acc[c] / w) as f32,
                    Some(r) => {
                        let (mean, d) = (acc[c] / w, sd[c] / w);
                        let var = (sdd[c] / w - d * d).max(0.0) + f64::from(r.ridge);
                        let slope = ((sdx[c] / w - mean * d) / var).max(0.0);
                        let t = f64::from(r.blend);
                        // the filtered albedo's offset from the centre's, if given
                        let to = target
                            .get(c)
                            .map_or(0.0, |p| f64::from(p[i]) - f64::from(features[c][i]));
                        let at = (1.0 - t) * to + t * first_ring_d[c];
                        (mean + slope * (at - d)).max(0.0) as f32
                    }
                };
            }
        }
    }
    (out, centre, sharp_out)
}

/// The inputs of one pass, unpadded.
struct Case {
    values: Vec<Vec<f32>>,
    z: Vec<Vec<f32>>,
    guide: Vec<Vec<f32>>,
    inv_sigma: Vec<f32>,
    /// Feature planes, already divided by their scale.
    features: Vec<Vec<f32>>,
    /// The albedo regression (the first three feature planes are then the albedo).
    regression: Option<Regression>,
    /// With the regression, the albedo its fit is read at (one plane per colour channel),
    /// or none.
    target: Vec<Vec<f32>>,
    /// Neighbouring frames (temporal filtering).
    others: Vec<OtherCase>,
    size: (usize, usize),
    window: (usize, usize),
}

/// A case of `size` and `window` with planes from `seed`: three colour channels (z the
/// values' square roots), `m` feature planes, no regression and no other frames.
fn random_case(seed: u64, size: (usize, usize), window: (usize, usize), m: usize) -> Case {
    let (width, height) = size;
    let values = planes(width, height, 3, seed);
    Case {
        z: values
            .iter()
            .map(|v| v.iter().map(|v| v.sqrt()).collect())
            .collect(),
        values,
        guide: planes(width, height, 3, seed + 100),
        inv_sigma: planes(width, height, 1, seed + 200)[0]
            .iter()
            .map(|v| 1.0 + 4.0 * v.min(1.0))
            .collect(),
        features: planes(width, height, m, seed + 300),
        regression: None,
        target: Vec::new(),
        others: Vec::new(),
        size,
        window,
    }
}

/// A neighbouring frame's planes, unpadded, and how many frames away it is.
struct OtherCase {
    values: Vec<Vec<f32>>,
    guide: Vec<Vec<f32>>,
    features: Vec<Vec<f32>>,
    dt: usize,
    /// Added to the exponent of its samples' weights, per centre pixel.
    penalty: Option<Vec<f32>>,
}

/// Runs a pass on `isa`, returning the planes (unfinished), the noisy mask and, without
/// feature planes, the sharp result (else no planes).
fn run_pass(isa: Isa, case: &Case, p: &Params) -> (Vec<Vec<f32>>, Vec<u8>, Vec<Vec<f32>>) {
    run_pass_with(isa, case, p, &case.z, Into::Planes)
}

/// Where a test's pass writes its results.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Into {
    /// Planes of their own ([`run`]).
    Planes,
    /// Over the guide ([`run_over_guide`]).
    Guide,
    /// Over the values ([`run_over_values`]).
    Values,
}

/// [`Chunks`] that copy each chunk's sharp results into whole planes.
struct Collect {
    sharp: Vec<Vec<f32>>,
    width: usize,
}

impl Chunks for Collect {
    fn filtered(&mut self, y0: usize, rows: usize, _: &[Vec<f32>], sharp: &[Vec<f32>]) {
        let w = self.width;
        for (plane, s) in self.sharp.iter_mut().zip(sharp) {
            plane[y0 * w..(y0 + rows) * w].copy_from_slice(&s[..rows * w]);
        }
    }
    fn finish(&mut self, _: usize, _: usize, _: &mut [Vec<f32>], _: &[Vec<f32>]) {}
}

/// [`run_pass`] with the centres' z planes `z` (none: √ of their values), the results
/// written `into`. Written over a plane, the results are taken from its interior, and its
/// border must be as it was.
fn run_pass_with(
    isa: Isa,
    case: &Case,
    p: &Params,
    z: &[Vec<f32>],
    into: Into,
) -> (Vec<Vec<f32>>, Vec<u8>, Vec<Vec<f32>>) {
    let ((width, height), (window, max_window)) = (case.size, case.window);
    let pad = max_window / 2;
    let padded = |planes: &[Vec<f32>]| -> Vec<Padded> {
        planes
            .iter()
            .map(|v| Padded::map(v, width, height, pad, |v| v))
            .collect()
    };
    let (values, mut guide, features) = (
        padded(&case.values),
        padded(&case.guide),
        padded(&case.features),
    );
    // the values a pass over its values writes over (the input then holds none)
    let mut own_values = padded(&case.values);
    let others: Vec<[Vec<Padded>; 3]> = case
        .others
        .iter()
        .map(|o| [padded(&o.values), padded(&o.guide), padded(&o.features)])
        .collect();
    let other_inputs: Vec<OtherInput> = others
        .iter()
        .zip(&case.others)
        .map(|([values, guide, features], o)| OtherInput {
            values,
            guide,
            features,
            dt: o.dt,
            penalty: o.penalty.as_deref(),
        })
        .collect();
    let mut out = vec![vec![0f32; width * height]; 3];
    let mut sharp = if features.is_empty() {
        vec![vec![0f32; width * height]; 3]
    } else {
        Vec::new()
    };
    let mut noisy = vec![0u8; width * height];
    let go = match features.len() {
        0 => pass_n::<3, 0, fn(f32) -> f32>,
        3 => pass_n::<3, 3, fn(f32) -> f32>,
        _ => pass_n::<3, 6, fn(f32) -> f32>,
    };
    let sharp_rows = (!sharp.is_empty()).then(|| {
        sharp
            .iter_mut()
            .map(|o| o.chunks_exact_mut(width).collect())
            .collect()
    });
    let before =
        |planes: &[Padded]| -> Vec<Vec<f32>> { planes.iter().map(|p| p.data.clone()).collect() };
    let (values_before, guide_before) = (before(&own_values), before(&guide));
    let no_values: Vec<Padded> = Vec::new();
    let input = PassInput {
        regression: case.regression,
        target: &case.target,
        values: if into == Into::Values {
            &no_values
        } else {
            &values
        },
        z,
        inv_sigma: &case.inv_sigma,
        features: &features,
        others: &other_inputs,
        width,
        height,
    };
    // over the guide, the sharp result comes by chunks
    let mut collect = Collect {
        sharp: vec![vec![0f32; width * height]; 3],
        width,
    };
    let chunks: Option<&mut dyn Chunks> = features.is_empty().then_some(&mut collect as _);
    let target = match into {
        Into::Planes => Target::Planes(
            &guide,
            Outputs {
                planes: out
                    .iter_mut()
                    .map(|o| o.chunks_exact_mut(width).collect())
                    .collect(),
                sharp: sharp_rows,
                noisy: Some(&mut noisy),
            },
        ),
        Into::Guide => Target::Guide(&mut guide, chunks),
        Into::Values => Target::Values(&guide, &mut own_values, Some(&mut noisy)),
    };
    go(isa, &input, target, window, max_window, p, |v| v);
    if into == Into::Guide && features.is_empty() {
        sharp = collect.sharp;
    }
    let written = match into {
        Into::Planes => None,
        Into::Guide => Some((guide, guide_before)),
        Into::Values => Some((own_values, values_before)),
    };
    if let Some((planes, before)) = written {
        for (plane, before) in planes.iter().zip(&before) {
            // the border as it was, and the interior the results
            for (i, (&v, &b)) in plane.data.iter().zip(before).enumerate() {
                let (x, y) = (i % plane.stride, i / plane.stride);
                let inside = (pad..pad + width).contains(&x) && (pad..pad + height).contains(&y);
                if !inside {
                    assert_eq!(v.to_bits(), b.to_bits(), "{into:?}: border sample {i}");
                }
            }
        }
        out = planes.into_iter().map(Padded::into_unpadded).collect();
    }
    (out, noisy, sharp)
}

#[test]
fn pass_matches_slow_twin_on_every_instruction_set() {
    for (seed, size, window, n_eff) in [
        (1, (37, 23), (5, 9), 48),
        (2, (20, 31), (3, 7), 6),
        (3, (5, 4), (3, 9), 20),
        (4, (64, 17), (5, 5), 48),
    ] {
        let p = Params {
            min_clean: n_eff,
            ..Params::DEFAULT
        };
        let (width, height) = size;
        let regression = Some(Regression {
            ridge: 0.05,
            blend: 0.4,
        });
        // (feature planes, regression, whether the fit is read at a filtered albedo)
        let cases = [
            (0, None, false),
            (3, None, false),
            (6, None, false),
            (3, regression, false),
            (3, regression, true),
            (6, regression, true),
        ];
        for (frames, (m, regression, targeted)) in
            [0, 2].into_iter().flat_map(|f| cases.map(|c| (f, c)))
        {
            let others = (1..=frames)
                .map(|k| OtherCase {
                    values: planes(width, height, 3, seed + 400 + k as u64),
                    guide: planes(width, height, 3, seed + 500 + k as u64),
                    features: planes(width, height, m, seed + 600 + k as u64),
                    dt: k,
                    // the second frame's samples with a penalty (0 to 3) per centre
                    penalty: (k == 2).then(|| {
                        planes(width, height, 1, seed + 700)[0]
                            .iter()
                            .map(|v| 3.0 * v.min(1.0))
                            .collect()
                    }),
                })
                .collect();
            let case = Case {
                regression,
                target: if targeted {
                    planes(width, height, 3, seed + 800)
                } else {
                    Vec::new()
                },
                others,
                ..random_case(seed, size, window, m)
            };
            let (want, centre, want_sharp) = pass_reference(&case, &p);
            let base = run_pass(Isa::Base, &case, &p);
            assert_eq!(base.2.len(), if m == 0 { 3 } else { 0 });
            for (c, (got, want)) in base.2.iter().zip(&want_sharp).enumerate() {
                for (i, (g, w)) in got.iter().zip(want).enumerate() {
                    assert!(
                        (g - w).abs() <= 1e-4 * w.abs().max(1e-3),
                        "sharp: seed {seed}, {frames} other frames, plane {c} pixel {i}: {g} against {w}"
                    );
                }
            }
            for (c, (got, want)) in base.0.iter().zip(&want).enumerate() {
                for (i, (g, w)) in got.iter().zip(want).enumerate() {
                    assert!(
                        (g - w).abs() <= 1e-4 * w.abs().max(1e-3),
                        "seed {seed}, {frames} other frames, {m} features, {regression:?}, plane {c} pixel {i}: {g} against {w}"
                    );
                }
            }
            for (i, (&mask, &c)) in base.1.iter().zip(&centre).enumerate() {
                if (c - 0.5).abs() > 1e-4 {
                    assert_eq!(
                        mask == 255,
                        c < 0.5,
                        "seed {seed} pixel {i}: centre weight {c}"
                    );
                }
            }
            for isa in Isa::all() {
                let got = run_pass(isa, &case, &p);
                let bits = |v: &[Vec<f32>]| -> Vec<u32> {
                    v.iter().flatten().map(|v| v.to_bits()).collect()
                };
                assert_eq!(
                    bits(&got.0),
                    bits(&base.0),
                    "{isa:?}, seed {seed}, {m} features, {regression:?}"
                );
                assert_eq!(
                    got.1, base.1,
                    "{isa:?}, seed {seed}, {m} features, {regression:?}"
                );
                assert_eq!(bits(&got.2), bits(&base.2), "{isa:?}, seed {seed}, sharp");
                // with no z planes the pass takes √ of the centres' values, which is what
                // z is here (and in the preset at κ = 1): the same bits
                let root = run_pass_with(isa, &case, &p, &[], Into::Planes);
                assert_eq!(
                    bits(&root.0),
                    bits(&base.0),
                    "{isa:?}, seed {seed}, √ values"
                );
                assert_eq!(root.1, base.1, "{isa:?}, seed {seed}, √ values");
                assert_eq!(
                    bits(&root.2),
                    bits(&base.2),
                    "{isa:?}, seed {seed}, √ values"
                );
            }
        }
    }
}

#[test]
fn passes_over_their_guide_or_their_values_give_the_same_bits() {
    // frames of more than one chunk (CHUNK_ROWS), and of a row; windows that read up to
    // 12 rows away
    for (seed, size, window) in [
        (11, (9, 150), (3, 9)),
        (12, (5, 129), (7, 7)),
        (13, (13, 64), (5, 25)),
        (14, (6, 65), (3, 5)),
        (15, (7, 1), (3, 9)),
    ] {
        let regression = Some(Regression {
            ridge: 0.05,
            blend: 0.4,
        });
        for (m, regression) in [(0, None), (3, regression), (6, None)] {
            let case = Case {
                regression,
                ..random_case(seed, size, window, m)
            };
            let p = Params::DEFAULT;
            for isa in Isa::all() {
                let bits = |v: &[Vec<f32>]| -> Vec<u32> {
                    v.iter().flatten().map(|v| v.to_bits()).collect()
                };
                let base = run_pass(isa, &case, &p);
                // the first sample that differs, if any
                let first = |a: Vec<u32>, b: Vec<u32>| a.iter().zip(&b).position(|(a, b)| a != b);
                for into in [Into::Guide, Into::Values] {
                    let got = run_pass_with(isa, &case, &p, &case.z, into);
                    let what = format!("{isa:?}, seed {seed}, {m} features, over the {into:?}");
                    let d = first(bits(&got.0), bits(&base.0));
                    assert_eq!(d, None, "{what}: the results differ from sample {d:?}");
                    // (a pass over its guide, the first, makes no noisy mask)
                    if into == Into::Values {
                        let d = got.1.iter().zip(&base.1).position(|(a, b)| a != b);
                        assert_eq!(d, None, "{what}: the noisy masks differ from pixel {d:?}");
                    }
                    // (a pass over its values, the second, makes no sharp result)
                    if into == Into::Guide {
                        let d = first(bits(&got.2), bits(&base.2));
                        assert_eq!(
                            d, None,
                            "{what}: the sharp results differ from sample {d:?}"
                        );
                    }
                }
            }
        }
    }
}
