//! Invariants of both modes on random images (proptest): a constant image stays constant,
//! size, channel count and alpha are kept, the result does not depend on the thread count;
//! the paper preset changes only flagged pixels; the default mode is exposure-invariant.

use awam::{Image, Mode, Params, Transfer};
use proptest::prelude::*;

fn params(mode: Mode) -> impl Strategy<Value = Params> {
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
            let min_clean = if mode == Mode::Paper {
                n.min(max_window * max_window)
            } else {
                n
            };
            Params {
                mode,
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
    prop_oneof![params(Mode::Paper), params(Mode::Adaptive)]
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
    fn paper_preset_changes_only_flagged_pixels(img in image(Transfer::Srgb255), p in params(Mode::Paper)) {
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

    /// ALGORITHM.md section 3 / issue 4: for linear input, scaling by 2^k scales the output
    /// by 2^k within 1e-4 relative, for k from -8 to 8.
    #[test]
    fn default_mode_is_exposure_invariant(img in image(Transfer::Linear), k in -8i32..=8, p in params(Mode::Adaptive)) {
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
