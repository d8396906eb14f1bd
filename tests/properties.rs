//! Invariants of both modes on random images (proptest): a constant image stays constant,
//! size, channel count and alpha are kept, the result does not depend on the thread count;
//! the paper preset changes only flagged pixels; the default preset is exposure-invariant.

use awam::{Image, Params, Preset, Transfer};
use proptest::prelude::*;

fn params(preset: Preset) -> impl Strategy<Value = Params> {
    (
        0usize..3,
        0.5f64..8.0,
        0.5f64..8.0,
        0usize..40,
        0usize..3,
        1.05f64..3.0,
        0.5f64..30.0,
        prop::sample::select(vec![1.0, 0.0, 2.0, -1.0, 0.5]),
    )
        .prop_map(move |(w, t, k, n, g, beta, sigma_i, kappa)| {
            let window = 3 + 2 * w;
            let max_window = window + 2 * g;
            let min_clean = if preset == Preset::Paper {
                n.min(max_window * max_window)
            } else {
                n
            };
            Params {
                preset,
                window,
                threshold: t,
                firefly_k: k,
                min_clean,
                max_window,
                beta,
                sigma_i,
                kappa,
            }
        })
}

fn any_params() -> impl Strategy<Value = Params> {
    prop_oneof![params(Preset::Paper), params(Preset::Default)]
}

fn image(transfer: Transfer) -> impl Strategy<Value = Image> {
    let hi = if transfer == Transfer::Linear {
        50.0f32
    } else {
        255.0
    };
    (1usize..24, 1usize..16, prop::bool::ANY, prop::bool::ANY).prop_flat_map(
        move |(w, h, rgb, alpha)| {
            let c = if rgb { 3 } else { 1 };
            (
                prop::collection::vec(prop::collection::vec(0f32..hi, w * h), c),
                prop::collection::vec(0f32..255.0, w * h),
            )
                .prop_map(move |(color, a)| {
                    Image::new(w, h, color, alpha.then_some(a), transfer).unwrap()
                })
        },
    )
}

fn any_image() -> impl Strategy<Value = Image> {
    prop_oneof![image(Transfer::Srgb255), image(Transfer::Linear)]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn constant_image_stays_constant(w in 1usize..20, h in 1usize..20, v in 0f32..1000.0, p in any_params()) {
        let img = Image::new(w, h, vec![vec![v; w * h]; 3], None, Transfer::Linear).unwrap();
        let out = awam::denoise(&img, &p).unwrap();
        for &o in out.image.color.iter().flatten() {
            prop_assert!((o - v).abs() <= 1e-5 * v.max(1.0), "{} became {}", v, o);
        }
    }

    #[test]
    fn shape_alpha_and_finiteness_are_kept(img in any_image(), p in any_params()) {
        let out = awam::denoise(&img, &p).unwrap();
        prop_assert_eq!((out.image.width, out.image.height), (img.width, img.height));
        prop_assert_eq!(out.image.color.len(), img.color.len());
        prop_assert_eq!(out.image.transfer, img.transfer);
        prop_assert_eq!(&out.image.alpha, &img.alpha);
        prop_assert!(out.image.color.iter().flatten().all(|v| v.is_finite() && *v >= 0.0));
        prop_assert_eq!(out.noisy_mask.len(), img.pixels());
    }

    #[test]
    fn paper_preset_changes_only_flagged_pixels(img in image(Transfer::Srgb255), p in params(Preset::Paper)) {
        let out = awam::denoise(&img, &p).unwrap();
        for (c, plane) in out.image.color.iter().enumerate() {
            for (i, &v) in plane.iter().enumerate() {
                if out.noisy_mask[i] == 0 && out.firefly_mask[i] == 0 {
                    prop_assert_eq!(v, img.color[c][i]);
                }
            }
        }
    }

    #[test]
    fn thread_count_does_not_change_the_result(img in any_image(), p in any_params()) {
        let run = |n: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap();
            pool.install(|| awam::denoise(&img, &p).unwrap())
        };
        let (a, b) = (run(1), run(3));
        prop_assert_eq!(a.image, b.image);
        prop_assert_eq!(a.noisy_mask, b.noisy_mask);
        prop_assert_eq!(a.firefly_mask, b.firefly_mask);
    }

    /// docs/algorithm.md section 3 / issue 4: for linear input, scaling by 2^k scales the output
    /// by 2^k within 1e-4 relative, for k from -8 to 8.
    #[test]
    fn default_preset_is_exposure_invariant(img in image(Transfer::Linear), k in -8i32..=8, p in params(Preset::Default)) {
        let scale = 2f32.powi(k);
        let scaled = Image { color: img.color.iter().map(|pl| pl.iter().map(|v| v * scale).collect()).collect(), ..img.clone() };
        let a = awam::denoise(&img, &p).unwrap();
        let b = awam::denoise(&scaled, &p).unwrap();
        for (x, y) in a.image.color.iter().flatten().zip(b.image.color.iter().flatten()) {
            let want = x * scale;
            prop_assert!((y - want).abs() <= 1e-4 * want.abs().max(1e-30), "{} * 2^{} = {} but got {}", x, k, want, y);
        }
        prop_assert_eq!(a.noisy_mask, b.noisy_mask);
    }
}

/// A number from anywhere: the usual range, every order of magnitude of f64 with either
/// sign, and the special values (0, −0, the smallest subnormal, the largest finite, ±∞, NaN).
fn wide_f64(lo: f64, hi: f64) -> impl Strategy<Value = f64> {
    prop_oneof![
        24 => lo..hi,
        2 => (-330i32..=310, 1.0f64..10.0, prop::bool::ANY)
            .prop_map(|(e, m, neg)| if neg { -m } else { m } * 10f64.powi(e)),
        1 => prop::sample::select(vec![
            0.0,
            -0.0,
            5e-324,
            f64::MIN_POSITIVE,
            1e-300,
            1.0,
            f64::MAX,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ]),
    ]
}

/// A size or count: mostly small (so that a case stays cheap), sometimes at or past a limit.
fn wide_usize() -> impl Strategy<Value = usize> {
    prop_oneof![
        8 => 0usize..12,
        1 => 0usize..64,
        1 => prop::sample::select(vec![49, 50, 51, 52, 101, 127, 128, 254, 255, 256, 257, usize::MAX]),
    ]
}

/// An odd window side, sometimes any size.
fn wide_window() -> impl Strategy<Value = usize> {
    prop_oneof![8 => (1usize..6).prop_map(|k| 2 * k + 1), 1 => wide_usize()]
}

/// AWAM-MC parameters from (and just outside) every range, in either mode.
fn wide_params() -> impl Strategy<Value = Params> {
    (
        prop::bool::ANY,
        (
            wide_window(),
            prop_oneof![4 => (0usize..3).prop_map(|g| 2 * g), 1 => wide_usize()],
            prop_oneof![4 => 0usize..60, 1 => wide_usize()],
        ),
        wide_f64(0.0, 10.0),
        wide_f64(0.0, 10.0),
        wide_f64(0.9, 3.0),
        wide_f64(0.0, 30.0),
        wide_f64(-3.0, 3.0),
    )
        .prop_map(
            |(
                paper,
                (window, max_window, min_clean),
                threshold,
                firefly_k,
                beta,
                sigma_i,
                kappa,
            )| {
                Params {
                    preset: if paper {
                        Preset::Paper
                    } else {
                        Preset::Default
                    },
                    window,
                    // mostly near the window, so that more cases are accepted
                    max_window: if max_window < 8 {
                        window.saturating_add(max_window)
                    } else {
                        max_window
                    },
                    min_clean,
                    threshold,
                    firefly_k,
                    beta,
                    sigma_i,
                    kappa,
                }
            },
        )
}

/// Every method, with parameters from (and just outside) every range.
fn wide_method() -> impl Strategy<Value = awam::Method> {
    use awam::Method;
    prop_oneof![
        3 => wide_params().prop_map(Method::Awam),
        1 => prop_oneof![4 => 1usize..4, 1 => wide_usize()].prop_map(|radius| Method::Median { radius }),
        1 => wide_f64(0.0, 5.0).prop_map(|sigma| Method::Gaussian { sigma }),
        1 => (
            prop_oneof![4 => -2i32..12, 1 => prop::sample::select(vec![i32::MIN, 0, 100, 101, 102, i32::MAX])],
            wide_f64(0.0, 200.0),
            wide_f64(0.0, 10.0),
        )
            .prop_map(|(diameter, sigma_color, sigma_space)| Method::Bilateral {
                diameter,
                sigma_color,
                sigma_space,
            }),
        1 => (wide_f64(0.0, 50.0), wide_window(), wide_window())
            .prop_map(|(h, patch, search)| Method::NlMeans { h, patch, search }),
    ]
}

/// A sample of any kind a file or a caller can hand in.
fn wild_sample(hi: f32) -> impl Strategy<Value = f32> {
    prop_oneof![
        6 => 0f32..hi,
        2 => (-45i32..=38, 1.0f32..3.4).prop_map(|(e, m)| m * 10f32.powi(e)),
        1 => prop::sample::select(vec![
            0.0,
            -0.0,
            1e-45,
            1e-40,
            f32::MIN_POSITIVE,
            -1.0,
            -f32::MAX,
            1e15,
            1e30,
            f32::MAX,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
        ]),
    ]
}

/// Small images of wild content: mixed samples, or every sample the same wild value.
fn wild_image() -> impl Strategy<Value = Image> {
    (
        1usize..=24,
        1usize..=24,
        prop::bool::ANY,
        prop::bool::ANY,
        prop::bool::ANY,
        prop::bool::ANY,
    )
        .prop_flat_map(|(w, h, rgb, alpha, linear, uniform)| {
            let c = if rgb { 3 } else { 1 };
            let transfer = if linear {
                Transfer::Linear
            } else {
                Transfer::Srgb255
            };
            let hi = if linear { 4.0 } else { 255.0 };
            let n = w * h;
            (
                prop::collection::vec(prop::collection::vec(wild_sample(hi), n), c),
                wild_sample(hi),
                prop::collection::vec(0f32..1.0, n),
            )
                .prop_map(move |(mut color, v, a)| {
                    if uniform {
                        color.iter_mut().for_each(|p| p.fill(v));
                    }
                    Image::new(w, h, color, alpha.then_some(a), transfer).unwrap()
                })
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 160, ..ProptestConfig::default() })]

    /// Issue 9: every parameter is either refused, or gives a finite result (whatever the
    /// input holds) while reading at most `MAX_REACH` pixels away, which bounds the time
    /// and the memory per pixel.
    #[test]
    fn every_accepted_parameter_gives_a_finite_result(method in wide_method(), img in wild_image()) {
        if method.validate().is_err() {
            return Ok(());
        }
        prop_assert!(method.reach() <= awam::Method::MAX_REACH, "{:?} reaches {}", method, method.reach());
        let out = method.apply(&img);
        prop_assert!(out.is_ok(), "{:?}: {:?}", method, out.err());
        let out = out.unwrap();
        let bad = out.color.iter().flatten().filter(|v| !v.is_finite()).count();
        prop_assert_eq!(bad, 0, "{:?} gave {} non-finite samples", method, bad);
        prop_assert_eq!(&out.alpha, &img.alpha);
    }
}

/// The cases issue 9 names, each refused or finite, on a noisy 24×24 frame and on one whose
/// every sample is f32::MAX.
#[test]
fn the_cases_of_issue_9_are_refused_or_finite() {
    use awam::Method;
    let noisy: Vec<Vec<f32>> = (0..3)
        .map(|c| {
            (0..24 * 24)
                .map(|i| ((i * 7919 + c * 104_729) % 1000) as f32 / 400.0)
                .collect()
        })
        .collect();
    let frames = [
        Image::new(24, 24, noisy, None, Transfer::Linear).unwrap(),
        Image::new(24, 24, vec![vec![f32::MAX; 576]; 3], None, Transfer::Linear).unwrap(),
    ];
    let refused = [
        Method::Gaussian { sigma: 1e6 },
        Method::Gaussian { sigma: 1e308 },
        Method::Bilateral {
            diameter: 0,
            sigma_color: 40.0,
            sigma_space: 300.0,
        },
        Method::Bilateral {
            diameter: 0,
            sigma_color: 40.0,
            sigma_space: 1e308,
        },
        Method::Awam(Params {
            sigma_i: 1e-300,
            ..Params::DEFAULT
        }),
        Method::Awam(Params {
            sigma_i: 1e-300,
            ..Params::PAPER
        }),
    ];
    for m in refused {
        assert!(m.validate().unwrap_err().is_usage(), "{m:?}");
    }
    let mut finite = vec![
        Method::Gaussian { sigma: 1e-300 },
        Method::Gaussian { sigma: 40.0 },
        Method::Bilateral {
            diameter: 9,
            sigma_color: 1e-300,
            sigma_space: 4.0,
        },
        Method::Bilateral {
            diameter: 9,
            sigma_color: 40.0,
            sigma_space: 1e-300,
        },
        Method::Bilateral {
            diameter: 9,
            sigma_color: 40.0,
            sigma_space: 1e308,
        },
        Method::NlMeans {
            h: 1e-300,
            patch: 7,
            search: 21,
        },
    ];
    // the default preset's power means are single precision: |kappa| at most 4 there
    for k in [20.0, 100.0, -100.0, 4.5] {
        let m = Method::Awam(Params {
            kappa: k,
            ..Params::DEFAULT
        });
        assert!(m.validate().unwrap_err().is_usage(), "{m:?}");
    }
    for base in [Params::DEFAULT, Params::PAPER] {
        let far = if base.preset == awam::Preset::Paper {
            100.0
        } else {
            4.0
        };
        for (t, s, k) in [
            (0.0, base.sigma_i, 1.0),
            (-0.0, base.sigma_i, 1.0),
            (base.threshold, 1e-6, 1.0),
            (base.threshold, base.sigma_i, far / 5.0),
            (base.threshold, base.sigma_i, far),
            (base.threshold, base.sigma_i, -far),
        ] {
            finite.push(Method::Awam(Params {
                threshold: t,
                sigma_i: s,
                kappa: k,
                ..base
            }));
        }
    }
    for img in &frames {
        for m in &finite {
            let out = m.apply(img).unwrap();
            let bad = out
                .color
                .iter()
                .flatten()
                .filter(|v| !v.is_finite())
                .count();
            assert_eq!(bad, 0, "{m:?}");
        }
    }
}

/// Found by the `denoise` fuzz target: `--threshold -0` passed the range check (−0 is not
/// below 0) and its 1/T was −∞, so a centre equal to its guide (d = 0) gave 0·∞ = NaN.
#[test]
fn negative_zero_threshold_is_zero() {
    for ((w, h), v) in [(1, 1), (1, 9), (4, 4)]
        .into_iter()
        .flat_map(|s| [0.1f32, 0.25, 0.3, 0.7, 1.3, 3.7, 1e-3].map(|v| (s, v)))
    {
        let plane = (0..w * h).map(|i| v * (1.0 + 0.01 * i as f32)).collect();
        let img = awam::Image::new(w, h, vec![plane], None, awam::Transfer::Linear).unwrap();
        for base in [Params::DEFAULT, Params::PAPER] {
            let p = Params {
                threshold: -0.0,
                ..base
            };
            let zero = awam::denoise(
                &img,
                &Params {
                    threshold: 0.0,
                    ..base
                },
            )
            .unwrap();
            let out = awam::denoise(&img, &p).unwrap();
            assert_eq!(out.image, zero.image, "{w}x{h} {v} {:?}", base.preset);
        }
    }
}
