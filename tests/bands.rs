//! Filtering in bands of rows (`awam::denoise_in_bands`, docs/algorithm.md 3.7) gives the
//! whole frame's output bit for bit: both presets, with and without render passes, PNG
//! and EXR, bands from a single row to most of the frame, and a frame whose image-wide
//! statistics (exposure, noise correlation, median noise level) a band alone would
//! measure differently. And an image given to the filter (`awam::denoise_owned`, which
//! frees its planes early, and `awam::denoise_in_bands_owned`, which takes the result in
//! them) comes out as one lent to it.

mod common;

use awam::io::{self, Limits, PassSpec};
use awam::{Denoised, Guides, Image, Params, Transfer};
use common::fixture;

/// A fixture frame with the render passes `--aux auto` finds in it.
fn frame(scene: &str, name: &str) -> (Image, Guides) {
    let limits = Limits::new(io::DEFAULT_MAX_PIXELS, u64::MAX);
    let decoded = io::read_with(&fixture(scene, name), &limits).unwrap();
    let passes = io::read_passes(&decoded, &PassSpec::AUTO, &limits).unwrap();
    (decoded.image, passes.guides)
}

/// Panics unless `got` is `want`, bit for bit: every colour and alpha sample, both masks
/// and the summary.
fn assert_same(got: &Denoised, want: &Denoised, what: &str) {
    assert_eq!(got.summary, want.summary, "{what}: summary");
    let bits = |img: &Image| -> Vec<u32> {
        img.color
            .iter()
            .chain(img.alpha.iter())
            .flatten()
            .map(|v| v.to_bits())
            .collect()
    };
    let (a, b) = (bits(&got.image), bits(&want.image));
    let differ = a.iter().zip(&b).filter(|(a, b)| a != b).count();
    assert_eq!(differ, 0, "{what}: {differ} samples differ");
    assert_eq!(a.len(), b.len(), "{what}: sizes");
    assert_eq!(got.image.transfer, want.image.transfer, "{what}: transfer");
    assert!(got.noisy_mask == want.noisy_mask, "{what}: noisy mask");
    assert!(
        got.firefly_mask == want.firefly_mask,
        "{what}: firefly mask"
    );
}

/// Each band height of `rows` gives `img`'s whole-frame output under `p`, the image lent
/// to the filter or given to it (`awam::denoise_in_bands_owned`, which writes each band's
/// rows over the input's once no later band reads them).
fn check(img: &Image, guides: &Guides, p: &Params, rows: &[usize], what: &str) {
    let whole = awam::denoise_guided(img, guides, p).unwrap();
    for &r in rows {
        let banded = awam::denoise_in_bands(img, guides, p, r).unwrap();
        assert_same(&banded, &whole, &format!("{what}, bands of {r} rows"));
        let given = awam::denoise_in_bands_owned(img.clone(), guides, p, r).unwrap();
        assert_same(&given, &whole, &format!("{what}, given, bands of {r} rows"));
    }
}

#[test]
fn the_default_preset_in_bands_is_the_whole_frame() {
    let halo = awam::band_halo(&Params::DEFAULT);
    assert_eq!(halo, 51);
    for (scene, name) in [
        ("cornell", "cornell_0004spp.exr"),
        ("cornell", "cornell_0016spp.png"),
        ("cornell_gaussian", "cornell_gaussian_0004spp.exr"),
        ("checker", "checker_0002spp.exr"),
    ] {
        let (img, _) = frame(scene, name);
        // one row (every band far smaller than what it reads), a band a little wider than
        // the halo, and one that leaves a short last band
        check(&img, &Guides::NONE, &Params::DEFAULT, &[1, 60, 150], name);
    }
}

#[test]
fn the_default_preset_with_render_passes_in_bands_is_the_whole_frame() {
    for (scene, name) in [
        ("checker_aov", "checker_aov_0004spp.exr"),
        ("room", "room_0008spp.exr"),
    ] {
        let (img, guides) = frame(scene, name);
        assert!(guides.albedo.is_some() && guides.normal.is_some(), "{name}");
        check(&img, &guides, &Params::DEFAULT, &[7, 100], name);
        // the normals alone: no wide pass, the guide's detail step and the non-local pass
        let normal = Guides {
            normal: guides.normal.clone(),
            ..Guides::NONE
        };
        check(
            &img,
            &normal,
            &Params::DEFAULT,
            &[33],
            &format!("{name}, normals"),
        );
    }
}

#[test]
fn the_paper_preset_in_bands_is_the_whole_frame() {
    for (scene, name) in [
        ("cornell", "cornell_0004spp.png"),
        ("checker", "checker_0016spp.exr"),
    ] {
        let (img, _) = frame(scene, name);
        check(&img, &Guides::NONE, &Params::PAPER, &[1, 40], name);
    }
    // a window that grows far: the halo follows --max-window
    let (img, _) = frame("cornell", "cornell_0004spp.png");
    let p = Params {
        max_window: 31,
        ..Params::PAPER
    };
    assert_eq!(awam::band_halo(&p), 3 + 15);
    check(&img, &Guides::NONE, &p, &[25], "paper, --max-window 31");
}

/// A frame whose top and bottom halves differ in exposure, noise correlation and noise
/// level, with NaN, infinite and negative samples: a band alone would measure its own
/// statistics, and count its halo's samples twice.
#[test]
fn image_wide_statistics_come_from_the_whole_frame() {
    let (w, h) = (64, 96);
    let mut rng = common::Rng(7);
    let planes: Vec<Vec<f32>> = (0..3)
        .map(|_| {
            (0..w * h)
                .map(|i| {
                    let (x, y) = (i % w, i / w);
                    let noise = rng.unit() as f32;
                    if y < h / 2 {
                        // dim and smooth
                        0.01 * (1.0 + 0.2 * noise) + 0.001 * x as f32
                    } else {
                        // bright and grainy
                        40.0 * noise * noise + 0.5 * y as f32
                    }
                })
                .collect()
        })
        .collect();
    let mut img = Image::new(w, h, planes, Some(vec![0.5; w * h]), Transfer::Linear).unwrap();
    for (k, v) in [f32::NAN, f32::INFINITY, -3.0, 1e30]
        .into_iter()
        .enumerate()
    {
        img.color[k % 3][(10 + 20 * k) * w + 5 + 9 * k] = v;
    }
    let whole = awam::denoise(&img, &Params::DEFAULT).unwrap();
    assert_eq!(whole.summary.non_finite, 2);
    assert_eq!(whole.summary.negative, 1);
    for rows in [1, 5, 48, 95] {
        let banded = awam::denoise_in_bands(&img, &Guides::NONE, &Params::DEFAULT, rows).unwrap();
        assert_same(&banded, &whole, &format!("synthetic, bands of {rows} rows"));
    }
    // one channel (a gray frame) and four (no alpha) go the same way
    for planes in [1, 4] {
        let img = Image::new(
            w,
            h,
            img.color.iter().cycle().take(planes).cloned().collect(),
            None,
            Transfer::Linear,
        )
        .unwrap();
        let whole = awam::denoise(&img, &Params::DEFAULT).unwrap();
        let banded = awam::denoise_in_bands(&img, &Guides::NONE, &Params::DEFAULT, 11).unwrap();
        assert_same(
            &banded,
            &whole,
            &format!("{planes} channels, bands of 11 rows"),
        );
    }
    // the statistics matter: the bottom half alone comes out otherwise than in the frame
    let bottom = Image::new(
        w,
        h / 2,
        img.color.iter().map(|p| p[w * h / 2..].to_vec()).collect(),
        None,
        Transfer::Linear,
    )
    .unwrap();
    let alone = awam::denoise(&bottom, &Params::DEFAULT).unwrap();
    let in_frame = &whole.image.color[1][w * (h / 2 + h / 4)..w * (h / 2 + h / 4 + 1)];
    let by_itself = &alone.image.color[1][w * (h / 4)..w * (h / 4 + 1)];
    assert_ne!(in_frame, by_itself);
}

#[test]
fn a_band_of_no_rows_is_refused() {
    let img = Image::new(4, 4, vec![vec![1.0; 16]], None, Transfer::Linear).unwrap();
    let err = awam::denoise_in_bands(&img, &Guides::NONE, &Params::DEFAULT, 0).unwrap_err();
    assert!(err.to_string().contains("at least one row"), "{err}");
}

#[test]
fn an_image_given_to_the_filter_comes_out_as_one_lent_to_it() {
    let (cornell, _) = frame("cornell", "cornell_0004spp.exr");
    let (room, room_guides) = frame("room", "room_0004spp.exr");
    // κ = 1 takes z from the values, other κ keep z's planes
    let kappa = |k: f64| Params {
        kappa: k,
        ..Params::DEFAULT
    };
    for (img, guides, what) in [
        (&cornell, &Guides::NONE, "cornell"),
        (&room, &room_guides, "room with passes"),
    ] {
        for (p, preset) in [
            (Params::DEFAULT, "default"),
            (kappa(0.5), "default, kappa 0.5"),
            (Params::PAPER, "paper"),
        ] {
            let lent = awam::denoise_guided(img, guides, &p).unwrap();
            let given = awam::denoise_owned(img.clone(), guides.clone(), &p).unwrap();
            assert_same(&given, &lent, &format!("{what}, {preset}"));
        }
    }
}
