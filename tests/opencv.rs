//! The baselines against OpenCV 5.1's own outputs on an 8-bit fixture, stored in
//! `tests/opencv/` by `tools/check_opencv.py --write-vectors tests/opencv`. The median must
//! be equal everywhere (both replicate the border); OpenCV's Gaussian and bilateral use
//! fixed-point arithmetic on 8-bit images, so they may differ by one level.

mod common;
use awam::{io, Method};
use common::{fixture, root};

fn compare(method: Method, vector: &str) -> (usize, u8) {
    let input = io::read(&fixture("checker", "checker_0008spp.png"), u64::MAX).unwrap();
    let ours = method.apply(&input.image).unwrap();
    let cv = io::read(&root().join("tests/opencv").join(vector), u64::MAX)
        .unwrap()
        .image;
    let mut differing = 0;
    let mut max = 0u8;
    for (a, b) in ours.color.iter().flatten().zip(cv.color.iter().flatten()) {
        let d = io::png::quantize8(*a).abs_diff(*b as u8);
        differing += usize::from(d != 0);
        max = max.max(d);
    }
    (differing, max)
}

#[test]
fn median_equals_opencv_median_blur() {
    assert_eq!(
        compare(Method::Median { radius: 1 }, "checker_0008spp_median3.png"),
        (0, 0)
    );
    assert_eq!(
        compare(Method::Median { radius: 2 }, "checker_0008spp_median5.png"),
        (0, 0)
    );
}

#[test]
fn gaussian_and_bilateral_are_within_one_level_of_opencv() {
    let n = 256 * 192 * 3;
    let (diff, max) = compare(
        Method::Gaussian { sigma: 1.3 },
        "checker_0008spp_gaussian1.3.png",
    );
    assert!(max <= 1 && diff < n / 10, "{diff} differing, max {max}");
    let (diff, max) = compare(
        Method::Bilateral {
            diameter: 9,
            sigma_color: 40.0,
            sigma_space: 4.0,
        },
        "checker_0008spp_bilateral9-40-4.png",
    );
    assert!(max <= 1 && diff < n / 100, "{diff} differing, max {max}");
}
