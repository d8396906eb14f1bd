//! Invariants of the pipeline on random images (proptest): a constant image stays
//! constant, size and channel count are kept, the result does not depend on the thread
//! count, and clean pixels are never changed by the paper preset.

use awam::{Image, Params, Transfer};
use proptest::prelude::*;

fn params() -> impl Strategy<Value = Params> {
    (
        0usize..3,
        0.5f64..3.0,
        0.5f64..8.0,
        0usize..10,
        0usize..3,
        1.05f64..3.0,
        1.0f64..50.0,
        prop::sample::select(vec![1.0, 0.0, 2.0, -1.0]),
    )
        .prop_map(|(w, t, k, n, g, beta, sigma_i, kappa)| {
            let window = 3 + 2 * w;
            Params {
                window,
                threshold: t,
                firefly_k: k,
                min_clean: n,
                max_window: window + 2 * g,
                beta,
                sigma_i,
                kappa,
            }
        })
}

fn image() -> impl Strategy<Value = Image> {
    (1usize..24, 1usize..16, prop::bool::ANY, prop::bool::ANY).prop_flat_map(
        |(w, h, rgb, alpha)| {
            let c = if rgb { 3 } else { 1 };
            (
                prop::collection::vec(prop::collection::vec(0f32..255.0, w * h), c),
                prop::collection::vec(0f32..255.0, w * h),
            )
                .prop_map(move |(color, a)| {
                    Image::new(w, h, color, alpha.then_some(a), Transfer::Srgb255).unwrap()
                })
        },
    )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn constant_image_stays_constant(w in 1usize..20, h in 1usize..20, v in 0f32..1000.0, p in params()) {
        let img = Image::new(w, h, vec![vec![v; w * h]; 3], None, Transfer::Linear).unwrap();
        let out = awam::denoise(&img, &p).unwrap();
        prop_assert_eq!(out.image, img);
    }

    #[test]
    fn shape_is_kept_and_alpha_untouched(img in image(), p in params()) {
        let out = awam::denoise(&img, &p).unwrap();
        prop_assert_eq!((out.image.width, out.image.height), (img.width, img.height));
        prop_assert_eq!(out.image.color.len(), img.color.len());
        prop_assert_eq!(&out.image.alpha, &img.alpha);
        prop_assert!(out.image.color.iter().flatten().all(|v| v.is_finite()));
        // only noisy pixels change, and fireflies become their median
        for (c, plane) in out.image.color.iter().enumerate() {
            for (i, &v) in plane.iter().enumerate() {
                if out.noisy_mask[i] == 0 && out.firefly_mask[i] == 0 {
                    prop_assert_eq!(v, img.color[c][i]);
                }
            }
        }
    }

    #[test]
    fn thread_count_does_not_change_the_result(img in image(), p in params()) {
        let run = |n: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap();
            pool.install(|| awam::denoise(&img, &p).unwrap())
        };
        let (a, b) = (run(1), run(3));
        prop_assert_eq!(a.image, b.image);
        prop_assert_eq!(a.noisy_mask, b.noisy_mask);
    }
}
