//! PNG and EXR round trips: bit depth, half precision, alpha, extra layers and compression
//! survive; PNG <-> EXR conversion follows the sRGB transfer.

mod common;
use awam::io::{self, exr::SampleType, Source};
use awam::{Image, Transfer};
use common::{fixture, Rng};
use exr::prelude::*;

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

fn random_u8(rng: &mut Rng, n: usize) -> Vec<u8> {
    (0..n).map(|_| rng.below(256) as u8).collect()
}

#[test]
fn png_8_and_16_bit_all_layouts_round_trip_exactly() {
    let d = tmp();
    let mut rng = Rng(3);
    let (w, h) = (13u32, 7u32);
    let n = (w * h) as usize;
    let eight: Vec<(image::DynamicImage, usize, bool)> = vec![
        (
            image::GrayImage::from_raw(w, h, random_u8(&mut rng, n))
                .unwrap()
                .into(),
            1,
            false,
        ),
        (
            image::GrayAlphaImage::from_raw(w, h, random_u8(&mut rng, 2 * n))
                .unwrap()
                .into(),
            1,
            true,
        ),
        (
            image::RgbImage::from_raw(w, h, random_u8(&mut rng, 3 * n))
                .unwrap()
                .into(),
            3,
            false,
        ),
        (
            image::RgbaImage::from_raw(w, h, random_u8(&mut rng, 4 * n))
                .unwrap()
                .into(),
            3,
            true,
        ),
    ];
    let mut sixteen =
        |c: usize| -> Vec<u16> { (0..c * n).map(|_| rng.next_u64() as u16).collect() };
    let (g16, ga16, rgb16, rgba16) = (sixteen(1), sixteen(2), sixteen(3), sixteen(4));
    let wide: Vec<(image::DynamicImage, usize, bool)> = vec![
        (
            image::ImageBuffer::<image::Luma<u16>, _>::from_raw(w, h, g16)
                .unwrap()
                .into(),
            1,
            false,
        ),
        (
            image::ImageBuffer::<image::LumaA<u16>, _>::from_raw(w, h, ga16)
                .unwrap()
                .into(),
            1,
            true,
        ),
        (
            image::ImageBuffer::<image::Rgb<u16>, _>::from_raw(w, h, rgb16)
                .unwrap()
                .into(),
            3,
            false,
        ),
        (
            image::ImageBuffer::<image::Rgba<u16>, _>::from_raw(w, h, rgba16)
                .unwrap()
                .into(),
            3,
            true,
        ),
    ];
    for (i, (img, channels, alpha)) in eight.into_iter().chain(wide).enumerate() {
        let src = d.path().join(format!("in{i}.png"));
        img.save(&src).unwrap();
        let mut decoded = io::read(&src, u64::MAX).unwrap();
        assert_eq!(decoded.image.color.len(), channels);
        assert_eq!(decoded.image.alpha.is_some(), alpha);
        assert!(decoded
            .image
            .color
            .iter()
            .flatten()
            .all(|&v| (0.0..=255.0).contains(&v)));
        let out = d.path().join(format!("out{i}.png"));
        io::write(&out, &decoded.image, Some(&mut decoded.source)).unwrap();
        let back = image::open(&out).unwrap();
        assert_eq!(back.color(), img.color(), "layout {i}");
        assert_eq!(back.as_bytes(), img.as_bytes(), "layout {i}");
    }
}

fn exr_file(
    sample: SampleType,
    compression: Compression,
    alpha: bool,
    extra_layer: bool,
) -> FlatImage {
    let (w, h) = (11usize, 6usize);
    let mut rng = Rng(9);
    let mut plane = || -> FlatSamples {
        let v: Vec<f32> = (0..w * h).map(|_| (rng.unit() * 4.0) as f32).collect();
        match sample {
            SampleType::F16 => FlatSamples::F16(v.into_iter().map(f16::from_f32).collect()),
            SampleType::F32 => FlatSamples::F32(v),
        }
    };
    let mut list: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
    for name in ["R", "G", "B"] {
        list.push(AnyChannel::new(name, plane()));
    }
    if alpha {
        list.push(AnyChannel::new("A", plane()));
    }
    list.push(AnyChannel::new(
        "Z",
        FlatSamples::F32((0..w * h).map(|i| i as f32).collect()),
    ));
    let enc = Encoding {
        compression,
        blocks: Blocks::ScanLines,
        line_order: LineOrder::Increasing,
    };
    let beauty = Layer::new(
        (w, h),
        LayerAttributes::default(),
        enc,
        AnyChannels::sort(list),
    );
    let mut layers: Layers<AnyChannels<FlatSamples>> = SmallVec::new();
    layers.push(beauty);
    if extra_layer {
        let mut l: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
        l.push(AnyChannel::new(
            "albedo.R",
            FlatSamples::F16(vec![f16::from_f32(0.5); w * h]),
        ));
        layers.push(Layer::new(
            (w, h),
            LayerAttributes::named("aux"),
            Encoding::FAST_LOSSLESS,
            AnyChannels::sort(l),
        ));
        layers[0].attributes.layer_name = Some("beauty".into());
    }
    let bounds = IntegerBounds::from_dimensions((w, h));
    exr::prelude::Image::from_layers(ImageAttributes::new(bounds), layers)
}

#[test]
fn a_new_exr_takes_one_or_three_colour_channels_and_refuses_others() {
    let d = tmp();
    let (w, h) = (5, 4);
    for (n, alpha) in [
        (1, false),
        (1, true),
        (3, false),
        (3, true),
        (2, false),
        (4, true),
    ] {
        let color: Vec<Vec<f32>> = (0..n)
            .map(|c| (0..w * h).map(|i| (i * 3 + c) as f32 * 0.25).collect())
            .collect();
        let a = alpha.then(|| vec![0.5; w * h]);
        let img = Image::new(w, h, color, a, Transfer::Linear).unwrap();
        let out = d.path().join(format!("new_{n}_{alpha}.exr"));
        let result = io::write(&out, &img, None);
        if n == 2 || n == 4 {
            let err = result.unwrap_err();
            assert!(
                err.to_string().contains(&format!("{n} colour channels")),
                "{err}"
            );
            assert!(!out.exists());
            continue;
        }
        result.unwrap();
        let back = io::read(&out, u64::MAX).unwrap();
        assert_eq!(back.image.color, img.color, "{n} channels, alpha {alpha}");
        assert_eq!(back.image.alpha, img.alpha);
    }
}

#[test]
fn an_image_whose_alpha_does_not_match_its_exr_source_is_refused() {
    // the source's beauty samples were taken out when it was read: an image without the
    // alpha it came with (or with one it did not) cannot be put back into it
    let d = tmp();
    for alpha in [true, false] {
        let src = d.path().join(format!("in_{alpha}.exr"));
        exr_file(SampleType::F16, Compression::ZIP16, alpha, true)
            .write()
            .to_file(&src)
            .unwrap();
        let mut decoded = io::read(&src, u64::MAX).unwrap();
        let im = &decoded.image;
        let other_alpha = match &im.alpha {
            Some(_) => None,
            None => Some(vec![1.0; im.width * im.height]),
        };
        let changed = Image::new(
            im.width,
            im.height,
            im.color.clone(),
            other_alpha,
            im.transfer,
        )
        .unwrap();
        let out = d.path().join("out.exr");
        let err = io::write(&out, &changed, Some(&mut decoded.source)).unwrap_err();
        assert!(err.to_string().contains("no longer matches"), "{err}");
        assert!(!out.exists());
        // the source is still whole: the image it came with writes
        io::write(&out, &decoded.image, Some(&mut decoded.source)).unwrap();
        assert!(out.exists());
        std::fs::remove_file(&out).unwrap();
    }
}

#[test]
fn exr_keeps_sample_type_compression_alpha_and_other_channels() {
    let d = tmp();
    let cases = [
        (SampleType::F16, Compression::PIZ, true, false),
        (SampleType::F32, Compression::ZIP16, false, true),
        (SampleType::F16, Compression::RLE, false, true),
        (SampleType::F32, Compression::Uncompressed, true, false),
    ];
    for (i, &(ty, comp, alpha, extra)) in cases.iter().enumerate() {
        let src = d.path().join(format!("in{i}.exr"));
        let original = exr_file(ty, comp, alpha, extra);
        original.write().to_file(&src).unwrap();
        let mut decoded = io::read(&src, u64::MAX).unwrap();
        let Source::Exr(s) = &decoded.source else {
            panic!("not an EXR source")
        };
        assert!(s.sample_types().iter().all(|&t| t == ty));
        assert_eq!(s.compression(), comp);
        assert_eq!(decoded.image.alpha.is_some(), alpha);
        assert_eq!(decoded.image.transfer, Transfer::Linear);
        let out = d.path().join(format!("out{i}.exr"));
        io::write(&out, &decoded.image, Some(&mut decoded.source)).unwrap();
        let back = exr::prelude::read_all_flat_layers_from_file(&out).unwrap();
        assert_eq!(back.layer_data.len(), original.layer_data.len());
        for (a, b) in back.layer_data.iter().zip(&original.layer_data) {
            assert_eq!(a.encoding.compression, b.encoding.compression);
            assert_eq!(a.attributes.layer_name, b.attributes.layer_name);
            assert_eq!(
                a.channel_data, b.channel_data,
                "case {i}: samples changed in a plain round trip"
            );
        }
    }
}

#[test]
fn denoised_exr_changes_only_the_beauty_channels() {
    let d = tmp();
    let src = d.path().join("in.exr");
    let original = exr_file(SampleType::F16, Compression::ZIP1, true, true);
    original.write().to_file(&src).unwrap();
    let mut decoded = io::read(&src, u64::MAX).unwrap();
    let p = awam::Params {
        threshold: 0.5,
        ..awam::Params::PAPER
    };
    let result = awam::denoise(&decoded.image, &p).unwrap();
    assert_ne!(result.image.color, decoded.image.color);
    let out = d.path().join("out.exr");
    io::write(&out, &result.image, Some(&mut decoded.source)).unwrap();
    let back = exr::prelude::read_all_flat_layers_from_file(&out).unwrap();
    let find = |img: &FlatImage, layer: usize, name: &str| {
        img.layer_data[layer]
            .channel_data
            .list
            .iter()
            .find(|c| c.name.eq(name))
            .unwrap()
            .sample_data
            .clone()
    };
    assert_eq!(
        find(&back, 0, "A"),
        find(&original, 0, "A"),
        "alpha changed"
    );
    assert_eq!(
        find(&back, 0, "Z"),
        find(&original, 0, "Z"),
        "depth changed"
    );
    assert_eq!(
        find(&back, 1, "albedo.R"),
        find(&original, 1, "albedo.R"),
        "other layer changed"
    );
    assert!(
        matches!(find(&back, 0, "R"), FlatSamples::F16(_)),
        "half became float"
    );
    assert_ne!(find(&back, 0, "R"), find(&original, 0, "R"));
}

#[test]
fn png_to_exr_and_back_is_lossless_for_8_bit() {
    let d = tmp();
    let png = fixture("checker", "checker_0008spp.png");
    let mut decoded = io::read(&png, u64::MAX).unwrap();
    let exr_path = d.path().join("lin.exr");
    io::write(&exr_path, &decoded.image, Some(&mut decoded.source)).unwrap();
    let mut lin = io::read(&exr_path, u64::MAX).unwrap();
    assert_eq!(lin.image.transfer, Transfer::Linear);
    // sRGB 188 is linear 0.5029
    let i = decoded.image.color[0]
        .iter()
        .position(|&v| v == 188.0)
        .unwrap();
    assert!(
        (lin.image.color[0][i] - 0.502_886).abs() < 1e-4,
        "{}",
        lin.image.color[0][i]
    );
    let png2 = d.path().join("back.png");
    io::write(&png2, &lin.image, Some(&mut lin.source)).unwrap();
    assert_eq!(
        image::open(&png2).unwrap().as_bytes(),
        image::open(&png).unwrap().as_bytes()
    );
}

#[test]
fn exr_to_png_applies_the_srgb_curve() {
    let d = tmp();
    let img = Image::new(
        4,
        1,
        vec![vec![0.0, 0.18, 1.0, 7.5]],
        Some(vec![0.0, 0.5, 1.0, 1.0]),
        Transfer::Linear,
    )
    .unwrap();
    let p = d.path().join("g.png");
    io::write(&p, &img, None).unwrap();
    let back = image::open(&p).unwrap();
    assert_eq!(back.as_bytes(), &[0, 0, 118, 128, 255, 255, 255, 255]);
}

#[test]
fn mitsuba_fixture_is_half_rgb() {
    let decoded = io::read(&fixture("cornell", "cornell_0002spp.exr"), u64::MAX).unwrap();
    let Source::Exr(s) = &decoded.source else {
        panic!()
    };
    assert_eq!(s.sample_types(), &[SampleType::F16; 3]);
    assert_eq!(decoded.image.layout_name(), "RGB");
}
