//! Render passes: the beauty chosen among an EXR's channel groups and parts, albedo and
//! normal found by name or given as a group or a file, [0, 1] normals recognised, every
//! other channel and attribute written back bit for bit; `awam info`; `awam eval` with
//! passes. Files are built here with the exr crate, with the names renderers give them.

mod common;
use awam::io::{self, PassKind, PassSource, PassSpec};
use common::{awam, expect_code, Rng};
use exr::prelude::*;
use std::path::{Path, PathBuf};

const W: usize = 16;
const H: usize = 12;

/// `awam denoise SRC -o OUT` with `extra` arguments.
fn denoise(src: &Path, out: &Path, extra: &[&dyn AsRef<std::ffi::OsStr>]) -> std::process::Output {
    let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![&"denoise", &src, &"-o", &out];
    args.extend_from_slice(extra);
    awam(&args)
}

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

/// A channel: its full name and samples.
type Ch = (&'static str, FlatSamples);

fn noisy(rng: &mut Rng, base: f32, n: usize) -> FlatSamples {
    FlatSamples::F32(
        (0..n)
            .map(|_| base * (0.2 + 1.6 * rng.unit() as f32))
            .collect(),
    )
}

fn constant(v: f32, n: usize) -> FlatSamples {
    FlatSamples::F32(vec![v; n])
}

fn half(v: f32, n: usize) -> FlatSamples {
    FlatSamples::F16(vec![f16::from_f32(v); n])
}

/// Unit normals that point every way (some components negative), per pixel.
fn signed_normals(n: usize) -> [Vec<f32>; 3] {
    let z: Vec<f32> = (0..n).map(|i| ((i % 7) as f32 / 7.0) * 2.0 - 1.0).collect();
    let r = |i: usize| (1.0 - z[i] * z[i]).sqrt();
    let x = (0..n).map(|i| r(i) * (i as f32 * 0.37).cos()).collect();
    let y = (0..n).map(|i| r(i) * (i as f32 * 0.37).sin()).collect();
    [x, y, z]
}

/// One part: its name, size and channels.
type Part = (Option<&'static str>, (usize, usize), Vec<Ch>);

/// A file of parts.
fn file(parts: Vec<Part>) -> exr::image::FlatImage {
    let mut layers: Layers<AnyChannels<FlatSamples>> = SmallVec::new();
    for (name, size, channels) in parts {
        let list: SmallVec<[AnyChannel<FlatSamples>; 4]> = channels
            .into_iter()
            .map(|(n, s)| AnyChannel::new(n, s))
            .collect();
        let mut attrs = match name {
            Some(n) => LayerAttributes::named(n),
            None => LayerAttributes::default(),
        };
        attrs.other.insert(
            Text::from("renderer/note"),
            exr::meta::attribute::AttributeValue::Text(Text::from("kept as is")),
        );
        layers.push(Layer::new(
            size,
            attrs,
            Encoding::FAST_LOSSLESS,
            AnyChannels::sort(list),
        ));
    }
    let bounds = IntegerBounds::from_dimensions(layers[0].size);
    exr::prelude::Image::from_layers(ImageAttributes::new(bounds), layers)
}

fn write(img: &exr::image::FlatImage, path: &Path) {
    img.write().to_file(path).unwrap();
}

/// A Cycles multilayer file: Combined, Denoising Albedo/Normal/Depth, the plain world-space
/// Normal and Depth, a Cryptomatte-like group; with `noisy_image` also Blender's
/// `Noisy Image` (then Combined is its denoised result).
fn blender(noisy_image: bool) -> exr::image::FlatImage {
    let n = W * H;
    let mut rng = Rng(11);
    let [nx, ny, nz] = signed_normals(n);
    let mut ch: Vec<Ch> = vec![
        ("ViewLayer.Combined.R", noisy(&mut rng, 0.5, n)),
        ("ViewLayer.Combined.G", noisy(&mut rng, 0.4, n)),
        ("ViewLayer.Combined.B", noisy(&mut rng, 0.3, n)),
        ("ViewLayer.Combined.A", constant(1.0, n)),
        ("ViewLayer.Denoising Albedo.R", constant(0.8, n)),
        ("ViewLayer.Denoising Albedo.G", constant(0.6, n)),
        ("ViewLayer.Denoising Albedo.B", constant(1.4, n)),
        ("ViewLayer.Denoising Normal.X", FlatSamples::F32(nx.clone())),
        ("ViewLayer.Denoising Normal.Y", FlatSamples::F32(ny.clone())),
        ("ViewLayer.Denoising Normal.Z", FlatSamples::F32(nz.clone())),
        ("ViewLayer.Denoising Depth.Z", constant(7.0, n)),
        ("ViewLayer.Normal.X", FlatSamples::F32(ny)),
        ("ViewLayer.Normal.Y", FlatSamples::F32(nx)),
        ("ViewLayer.Normal.Z", FlatSamples::F32(nz)),
        ("ViewLayer.Depth.Z", constant(3.0, n)),
        ("ViewLayer.CryptoObject00.r", noisy(&mut rng, 1e6, n)),
        ("ViewLayer.CryptoObject00.g", noisy(&mut rng, 1.0, n)),
        ("ViewLayer.CryptoObject00.b", noisy(&mut rng, -1e-3, n)),
        ("ViewLayer.CryptoObject00.a", half(0.25, n)),
    ];
    if noisy_image {
        ch.push(("ViewLayer.Noisy Image.R", noisy(&mut rng, 0.5, n)));
        ch.push(("ViewLayer.Noisy Image.G", noisy(&mut rng, 0.5, n)));
        ch.push(("ViewLayer.Noisy Image.B", noisy(&mut rng, 0.5, n)));
        ch.push(("ViewLayer.Noisy Image.A", constant(1.0, n)));
    }
    file(vec![(None, (W, H), ch)])
}

/// What Mitsuba 3's `aov` integrator writes: bare R, G, B, A beside `albedo.*` and
/// `sh_normal.*`.
fn mitsuba() -> exr::image::FlatImage {
    let n = W * H;
    let mut rng = Rng(5);
    let [nx, ny, nz] = signed_normals(n);
    file(vec![(
        None,
        (W, H),
        vec![
            ("R", noisy(&mut rng, 0.5, n)),
            ("G", noisy(&mut rng, 0.5, n)),
            ("B", noisy(&mut rng, 0.5, n)),
            ("A", constant(1.0, n)),
            ("albedo.R", constant(0.5, n)),
            ("albedo.G", constant(0.5, n)),
            ("albedo.B", constant(0.5, n)),
            ("sh_normal.X", FlatSamples::F32(nx)),
            ("sh_normal.Y", FlatSamples::F32(ny)),
            ("sh_normal.Z", FlatSamples::F32(nz)),
        ],
    )])
}

/// An appleseed-style multi-part file: a part per AOV (albedo first, to show that order
/// does not make it the beauty), normals encoded in [0, 1].
fn appleseed() -> exr::image::FlatImage {
    let n = W * H;
    let mut rng = Rng(9);
    let [nx, ny, nz] = signed_normals(n);
    let enc = |p: Vec<f32>| FlatSamples::F32(p.iter().map(|v| v * 0.5 + 0.5).collect());
    file(vec![
        (
            Some("albedo"),
            (W, H),
            vec![
                ("R", constant(0.3, n)),
                ("G", constant(0.3, n)),
                ("B", constant(0.3, n)),
            ],
        ),
        (
            Some("beauty"),
            (W, H),
            vec![
                ("R", noisy(&mut rng, 0.5, n)),
                ("G", noisy(&mut rng, 0.5, n)),
                ("B", noisy(&mut rng, 0.5, n)),
                ("A", constant(1.0, n)),
            ],
        ),
        (
            Some("normal"),
            (W, H),
            vec![("R", enc(nx)), ("G", enc(ny)), ("B", enc(nz))],
        ),
    ])
}

fn planes_of(img: &exr::image::FlatImage, part: usize, name: &str) -> Vec<f32> {
    let ch = img.layer_data[part]
        .channel_data
        .list
        .iter()
        .find(|c| c.name.eq(name))
        .unwrap_or_else(|| panic!("no channel {name}"));
    match &ch.sample_data {
        FlatSamples::F16(v) => v.iter().map(|s| s.to_f32()).collect(),
        FlatSamples::F32(v) => v.clone(),
        FlatSamples::U32(v) => v.iter().map(|&s| s as f32).collect(),
    }
}

/// Asserts that every channel of `out` not in `beauty` is `original`'s, bit for bit, and
/// that the beauty channels changed and kept their sample type; attributes are the same.
fn assert_only_beauty_changed(original: &Path, out: &Path, beauty: &[&str]) {
    let a = exr::prelude::read_all_flat_layers_from_file(original).unwrap();
    let b = exr::prelude::read_all_flat_layers_from_file(out).unwrap();
    assert_eq!(a.attributes, b.attributes);
    assert_eq!(a.layer_data.len(), b.layer_data.len());
    let mut changed = 0;
    for (la, lb) in a.layer_data.iter().zip(&b.layer_data) {
        assert_eq!(la.attributes, lb.attributes, "part attributes changed");
        assert_eq!(la.channel_data.list.len(), lb.channel_data.list.len());
        for (ca, cb) in la.channel_data.list.iter().zip(&lb.channel_data.list) {
            assert_eq!(ca.name, cb.name);
            let name = ca.name.to_string();
            let part = la.attributes.layer_name.as_ref().map(|n| n.to_string());
            let key = match part {
                Some(p) => format!("{p}:{name}"),
                None => name.clone(),
            };
            assert_eq!(
                std::mem::discriminant(&ca.sample_data),
                std::mem::discriminant(&cb.sample_data),
                "{key}: sample type changed"
            );
            if beauty.contains(&key.as_str()) {
                if ca.sample_data != cb.sample_data {
                    changed += 1;
                }
            } else {
                assert!(ca.sample_data == cb.sample_data, "{key} changed");
            }
        }
    }
    assert!(
        changed >= 3,
        "the beauty was not denoised ({changed} channels changed)"
    );
}

fn read(path: &Path) -> io::Decoded {
    io::read(path, u64::MAX).unwrap()
}

fn beauty_of(d: &io::Decoded) -> String {
    match &d.source {
        io::Source::Exr(s) => s.beauty_name().to_string(),
        io::Source::Png { .. } => panic!("not an EXR"),
    }
}

fn passes(d: &io::Decoded, spec: &PassSpec) -> awam::Result<io::Passes> {
    io::read_passes(d, spec, &io::Limits::new(u64::MAX, u64::MAX))
}

fn used(p: &io::Passes, kind: PassKind) -> Option<String> {
    p.used
        .iter()
        .find(|u| u.kind == kind)
        .map(|u| u.to_string())
}

fn s(p: &Path) -> PathBuf {
    p.to_path_buf()
}

#[test]
fn a_blender_file_is_denoised_with_its_passes_and_kept_bit_for_bit() {
    let d = tmp();
    let src = d.path().join("room_0008spp_layers.exr");
    write(&blender(false), &src);
    let decoded = read(&src);
    assert_eq!(beauty_of(&decoded), "ViewLayer.Combined");
    let orig = exr::prelude::read_all_flat_layers_from_file(&src).unwrap();
    assert_eq!(
        decoded.image.color[0],
        planes_of(&orig, 0, "ViewLayer.Combined.R")
    );
    assert!(decoded.image.alpha.is_some());

    let p = passes(&decoded, &PassSpec::AUTO).unwrap();
    assert_eq!(
        used(&p, PassKind::Albedo).as_deref(),
        Some("ViewLayer.Denoising Albedo")
    );
    // Denoising Normal is preferred over the plain world-space Normal
    assert_eq!(
        used(&p, PassKind::Normal).as_deref(),
        Some("ViewLayer.Denoising Normal")
    );
    assert_eq!(
        used(&p, PassKind::Depth).as_deref(),
        Some("ViewLayer.Denoising Depth")
    );
    let albedo = p.guides.albedo.as_ref().unwrap();
    assert_eq!(
        albedo[2][0], 1.4,
        "albedo above 1 is passed on for the library to clamp"
    );
    let normal = p.guides.normal.as_ref().unwrap();
    assert_eq!(
        normal[0],
        planes_of(&orig, 0, "ViewLayer.Denoising Normal.X")
    );
    assert!(p.notes.is_empty(), "{:?}", p.notes);

    let out = d.path().join("out.exr");
    let o = denoise(&src, &out, &[]);
    let err = expect_code(&o, 0);
    assert!(
        err.contains(": 16x12 ViewLayer.Combined RGBA, noisy"),
        "{err}"
    );
    // the albedo's B of 1.4, one sample a pixel, clamped by the library and counted
    assert!(
        err.contains("albedo clamped to [0, 1] in 192 samples"),
        "{err}"
    );
    assert!(
        err.contains("albedo: ViewLayer.Denoising Albedo")
            && err.contains("normal: ViewLayer.Denoising Normal")
            && err.contains("depth: ViewLayer.Denoising Depth (not used)"),
        "{err}"
    );
    assert_only_beauty_changed(
        &src,
        &out,
        &[
            "ViewLayer.Combined.R",
            "ViewLayer.Combined.G",
            "ViewLayer.Combined.B",
            "ViewLayer.Combined.A",
        ],
    );
}

#[test]
fn noisy_image_is_the_beauty_when_blender_denoised_combined() {
    let d = tmp();
    let src = d.path().join("in.exr");
    write(&blender(true), &src);
    assert_eq!(beauty_of(&read(&src)), "ViewLayer.Noisy Image");
    let by_layer =
        io::read_layer(&src, &io::Limits::new(u64::MAX, u64::MAX), Some("Combined")).unwrap();
    assert_eq!(beauty_of(&by_layer), "ViewLayer.Combined");
    let out = d.path().join("out.exr");
    expect_code(&denoise(&src, &out, &[&"--quiet"]), 0);
    let noisy = [
        "ViewLayer.Noisy Image.R",
        "ViewLayer.Noisy Image.G",
        "ViewLayer.Noisy Image.B",
        "ViewLayer.Noisy Image.A",
    ];
    // Combined comes back bit for bit: only the noisy image is denoised
    assert_only_beauty_changed(&src, &out, &noisy);
    let out2 = d.path().join("out2.exr");
    expect_code(
        &denoise(&src, &out2, &[&"--layer", &"ViewLayer.Combined", &"-q"]),
        0,
    );
    assert_only_beauty_changed(
        &src,
        &out2,
        &[
            "ViewLayer.Combined.R",
            "ViewLayer.Combined.G",
            "ViewLayer.Combined.B",
            "ViewLayer.Combined.A",
        ],
    );
    // a --layer that is not there names what is
    let o = denoise(&src, &out2, &[&"--layer", &"Beauty2"]);
    let err = expect_code(&o, 1);
    assert!(err.contains("ViewLayer.Noisy Image (A, B, G, R)"), "{err}");
    // nor one without colour channels
    let o = denoise(&src, &out2, &[&"--layer", &"Denoising Depth"]);
    let err = expect_code(&o, 1);
    assert!(err.contains("no R, G, B or Y channels"), "{err}");
}

#[test]
fn mitsuba_aovs_are_found() {
    let d = tmp();
    let src = d.path().join("checker_0004spp.exr");
    write(&mitsuba(), &src);
    let decoded = read(&src);
    assert_eq!(beauty_of(&decoded), "");
    let p = passes(&decoded, &PassSpec::AUTO).unwrap();
    assert_eq!(used(&p, PassKind::Albedo).as_deref(), Some("albedo"));
    assert_eq!(used(&p, PassKind::Normal).as_deref(), Some("sh_normal"));
    assert_eq!(used(&p, PassKind::Depth), None);
    let out = d.path().join("out.exr");
    let o = denoise(&src, &out, &[&"--json"]);
    expect_code(&o, 0);
    let json = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        json.contains(r#""passes": {"albedo": {"group": "albedo", "file": null}, "normal": {"group": "sh_normal", "file": null}}"#),
        "{json}"
    );
    assert!(json.contains(r#""albedo_clamped": 0"#), "{json}");
    assert_only_beauty_changed(&src, &out, &["R", "G", "B", "A"]);
}

#[test]
fn appleseed_parts_and_01_normals_are_recognised() {
    let d = tmp();
    let src = d.path().join("in.exr");
    write(&appleseed(), &src);
    let decoded = read(&src);
    assert_eq!(beauty_of(&decoded), "beauty");
    let p = passes(&decoded, &PassSpec::AUTO).unwrap();
    assert_eq!(used(&p, PassKind::Albedo).as_deref(), Some("albedo"));
    assert_eq!(used(&p, PassKind::Normal).as_deref(), Some("normal"));
    let n = p.guides.normal.as_ref().unwrap();
    let [x, _, z] = signed_normals(W * H);
    for i in 0..W * H {
        assert!((n[0][i] - x[i]).abs() < 1e-5 && (n[2][i] - z[i]).abs() < 1e-5);
    }
    assert!(
        p.notes.iter().any(|m| m.contains("stored in [0, 1]")),
        "{:?}",
        p.notes
    );
    // told to read them as stored, they are not remapped
    let spec = PassSpec {
        normal_range: io::NormalRange::Signed,
        ..PassSpec::AUTO
    };
    let as_stored = passes(&decoded, &spec).unwrap();
    assert!(as_stored.guides.normal.unwrap()[0][0] >= 0.0);

    let out = d.path().join("out.exr");
    let o = denoise(&src, &out, &[]);
    let err = expect_code(&o, 0);
    assert!(
        err.contains("normal: normal") && err.contains("read as 2n-1"),
        "{err}"
    );
    assert_only_beauty_changed(
        &src,
        &out,
        &["beauty:R", "beauty:G", "beauty:B", "beauty:A"],
    );
}

#[test]
fn normals_neither_signed_nor_01_are_refused_with_a_way_out() {
    let d = tmp();
    let src = d.path().join("in.exr");
    let n = W * H;
    let mut rng = Rng(1);
    let img = file(vec![(
        None,
        (W, H),
        vec![
            ("R", noisy(&mut rng, 0.5, n)),
            ("G", noisy(&mut rng, 0.5, n)),
            ("B", noisy(&mut rng, 0.5, n)),
            ("N.X", noisy(&mut rng, 0.2, n)),
            ("N.Y", noisy(&mut rng, 0.2, n)),
            ("N.Z", noisy(&mut rng, 0.2, n)),
        ],
    )]);
    write(&img, &src);
    let out = d.path().join("out.exr");
    let err = expect_code(&denoise(&src, &out, &[]), 1);
    assert!(
        err.contains("the normal pass (N)") && err.contains("--normal-range"),
        "{err}"
    );
    assert!(!out.exists());
    expect_code(
        &denoise(&src, &out, &[&"--normal-range", &"signed", &"-q"]),
        0,
    );
    expect_code(&denoise(&src, &out, &[&"--normal", &"none", &"-q"]), 0);
}

#[test]
fn passes_named_as_groups_or_files() {
    let d = tmp();
    let src = d.path().join("in.exr");
    write(&blender(false), &src);
    let decoded = read(&src);
    let group = |albedo: &str, normal: &str| PassSpec {
        albedo: PassSource::Group(albedo.into()),
        normal: PassSource::Group(normal.into()),
        ..PassSpec::NONE
    };
    // by full name, by last component, the plain world-space Normal on request
    let p = passes(&decoded, &group("ViewLayer.Denoising Albedo", "Normal")).unwrap();
    assert_eq!(
        used(&p, PassKind::Albedo).as_deref(),
        Some("ViewLayer.Denoising Albedo")
    );
    assert_eq!(
        used(&p, PassKind::Normal).as_deref(),
        Some("ViewLayer.Normal")
    );
    assert_eq!(used(&p, PassKind::Depth), None);

    // files: an EXR with bare X, Y, Z and an sRGB PNG
    let nfile = d.path().join("n.exr");
    let [x, y, z] = signed_normals(W * H);
    write(
        &file(vec![(
            None,
            (W, H),
            vec![
                ("X", FlatSamples::F32(z)),
                ("Y", FlatSamples::F32(x)),
                ("Z", FlatSamples::F32(y.clone())),
            ],
        )]),
        &nfile,
    );
    let afile = d.path().join("a.png");
    image::RgbImage::from_pixel(W as u32, H as u32, image::Rgb([188, 188, 255]))
        .save(&afile)
        .unwrap();
    let spec = PassSpec {
        albedo: PassSource::File(s(&afile)),
        normal: PassSource::File(s(&nfile)),
        ..PassSpec::NONE
    };
    let p = passes(&decoded, &spec).unwrap();
    assert_eq!(p.guides.normal.as_ref().unwrap()[2], y);
    let a = &p.guides.albedo.as_ref().unwrap();
    assert!(
        (a[0][0] - 0.5029).abs() < 1e-3 && a[2][0] == 1.0,
        "{}",
        a[0][0]
    );
    assert_eq!(
        used(&p, PassKind::Normal),
        Some(format!("file {}", nfile.display()))
    );

    let out = d.path().join("out.exr");
    let o = denoise(
        &src,
        &out,
        &[&"--normal", &nfile, &"--albedo", &"Denoising Albedo"],
    );
    let err = expect_code(&o, 0);
    assert!(
        err.contains(&format!("normal: file {}", nfile.display()))
            && err.contains("albedo: ViewLayer.Denoising Albedo"),
        "{err}"
    );
}

#[test]
fn a_missing_pass_names_the_groups_the_file_has() {
    let d = tmp();
    let src = d.path().join("in.exr");
    write(&blender(false), &src);
    let out = d.path().join("out.exr");
    let err = expect_code(&denoise(&src, &out, &[&"--albedo", &"Diffuse Color"]), 1);
    assert!(
        err.contains("--albedo 'Diffuse Color': no such channel group")
            && err.contains("ViewLayer.Denoising Albedo (B, G, R)")
            && err.contains("ViewLayer.CryptoObject00 (a, b, g, r)"),
        "{err}"
    );
    // a group without the channels of the pass
    let err = expect_code(&denoise(&src, &out, &[&"--normal", &"Depth"]), 1);
    assert!(
        err.contains("ViewLayer.Depth (Z)") && err.contains("X, Y, Z"),
        "{err}"
    );
    // a missing file
    let err = expect_code(&denoise(&src, &out, &[&"--normal", &"nowhere/n.exr"]), 1);
    assert!(err.contains("nowhere/n.exr"), "{err}");
    assert!(!out.exists());
}

#[test]
fn a_pass_of_another_size_is_an_error() {
    let d = tmp();
    let src = d.path().join("in.exr");
    write(&mitsuba(), &src);
    let small = d.path().join("small.png");
    image::RgbImage::from_pixel(4, 4, image::Rgb([100, 100, 100]))
        .save(&small)
        .unwrap();
    let out = d.path().join("out.exr");
    let err = expect_code(&denoise(&src, &out, &[&"--albedo", &small]), 1);
    assert!(err.contains("is 4x4; the image is 16x12"), "{err}");
    // a part of another size in the file itself
    let n = W * H;
    let mut rng = Rng(2);
    let img = file(vec![
        (
            Some("beauty"),
            (W, H),
            vec![
                ("R", noisy(&mut rng, 0.5, n)),
                ("G", noisy(&mut rng, 0.5, n)),
                ("B", noisy(&mut rng, 0.5, n)),
            ],
        ),
        (
            Some("albedo"),
            (8, 6),
            vec![
                ("R", constant(0.5, 48)),
                ("G", constant(0.5, 48)),
                ("B", constant(0.5, 48)),
            ],
        ),
    ]);
    write(&img, &src);
    let err = expect_code(&denoise(&src, &out, &[]), 1);
    assert!(err.contains("the albedo pass (albedo) is 8x6"), "{err}");
    // --aux none ignores it
    let err = expect_code(&denoise(&src, &out, &[&"--aux", &"none"]), 0);
    assert!(!err.contains("albedo"), "{err}");
}

#[test]
fn aux_none_uses_no_pass_and_conflicts_with_a_named_one() {
    let d = tmp();
    let src = d.path().join("in.exr");
    write(&blender(false), &src);
    let out = d.path().join("out.exr");
    let o = denoise(&src, &out, &[&"--aux", &"none", &"--json"]);
    expect_code(&o, 0);
    let json = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(json.contains(r#""passes": {}"#), "{json}");
    let err = expect_code(
        &denoise(&src, &out, &[&"--aux", &"none", &"--albedo", &"albedo"]),
        2,
    );
    assert!(err.contains("--aux none"), "{err}");
    // a baseline takes no pass; the paper preset ignores them, with a note
    let err = expect_code(
        &denoise(&src, &out, &[&"--method", &"median", &"--normal", &"N"]),
        2,
    );
    assert!(err.contains("--method awam"), "{err}");
    let err = expect_code(
        &denoise(&src, &out, &[&"--preset", &"paper", &"--normal", &"N"]),
        0,
    );
    assert!(
        err.contains("the paper preset uses no render passes: --normal N ignored"),
        "{err}"
    );
    assert!(!err.contains("normal: "), "{err}");
}

#[test]
fn a_file_without_a_beauty_lists_its_groups() {
    let d = tmp();
    let src = d.path().join("in.exr");
    let n = W * H;
    write(
        &file(vec![(
            None,
            (W, H),
            vec![
                ("N.X", constant(0.0, n)),
                ("N.Y", constant(0.0, n)),
                ("N.Z", constant(1.0, n)),
            ],
        )]),
        &src,
    );
    let err = expect_code(&denoise(&src, &d.path().join("o.exr"), &[]), 1);
    assert!(
        err.contains("N (X, Y, Z)") && err.contains("--layer"),
        "{err}"
    );
}

#[test]
fn batches_take_pass_files_from_templates_and_frame_patterns() {
    let d = tmp();
    let mut rng = Rng(4);
    let n = W * H;
    for f in [1, 2] {
        let img = file(vec![(
            None,
            (W, H),
            vec![
                ("R", noisy(&mut rng, 0.5, n)),
                ("G", noisy(&mut rng, 0.5, n)),
                ("B", noisy(&mut rng, 0.5, n)),
            ],
        )]);
        write(&img, &d.path().join(format!("shot.000{f}.exr")));
        image::RgbImage::from_pixel(W as u32, H as u32, image::Rgb([128, 128, 128]))
            .save(d.path().join(format!("shot.000{f}_albedo.png")))
            .unwrap();
        write(
            &file(vec![(
                None,
                (W, H),
                vec![
                    ("X", constant(0.0, n)),
                    ("Y", constant(-1.0, n)),
                    ("Z", constant(0.0, n)),
                ],
            )]),
            &d.path().join(format!("n.{f:04}.exr")),
        );
    }
    let pattern = d.path().join("shot.####.exr");
    let npattern = d.path().join("n.####.exr");
    let o = awam(&[
        &"denoise",
        &pattern,
        &"--out-dir",
        &d.path().join("out"),
        &"--albedo",
        &"{dir}/{stem}_albedo.png",
        &"--normal",
        &npattern,
        &"--json",
    ]);
    expect_code(&o, 0);
    let json = String::from_utf8_lossy(&o.stdout).into_owned();
    for f in [1, 2] {
        assert!(json.contains(&format!("shot.000{f}_albedo.png")), "{json}");
        assert!(json.contains(&format!("n.000{f}.exr")), "{json}");
    }
    // a frame pattern for an input that is not a frame
    let single = d.path().join("shot.0001.exr");
    let err = expect_code(
        &denoise(&single, &d.path().join("x.exr"), &[&"--normal", &npattern]),
        2,
    );
    assert!(err.contains("frame pattern"), "{err}");
}

#[test]
fn info_shows_groups_types_the_beauty_and_the_passes() {
    let d = tmp();
    let src = d.path().join("in.exr");
    write(&blender(true), &src);
    let o = awam(&[&"info", &src]);
    expect_code(&o, 0);
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    for want in [
        "part 0: 16x12, RLE, tiles 64x64",
        "ViewLayer.Noisy Image: A float, B float, G float, R float  <- beauty",
        "ViewLayer.Denoising Albedo: B float, G float, R float  <- albedo",
        "ViewLayer.Denoising Normal: X float, Y float, Z float  <- normal",
        "ViewLayer.CryptoObject00: a half, b float, g float, r float\n",
        "beauty: ViewLayer.Noisy Image",
        "passes (--aux auto): albedo ViewLayer.Denoising Albedo, normal ViewLayer.Denoising Normal, depth ViewLayer.Denoising Depth",
    ] {
        assert!(text.contains(want), "missing {want:?} in\n{text}");
    }
    let o = awam(&[&"info", &src, &"--layer", &"Combined", &"--json"]);
    expect_code(&o, 0);
    let json = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(json.contains(r#""beauty": "ViewLayer.Combined""#), "{json}");
    assert!(json.contains(r#"{"name": "a", "type": "half"}"#), "{json}");

    let apple = d.path().join("apple.exr");
    write(&appleseed(), &apple);
    let o = awam(&[&"info", &apple]);
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        text.contains("part 1 'beauty'")
            && text.contains("beauty: beauty")
            && text.contains("albedo albedo, normal normal"),
        "{text}"
    );
    let png = d.path().join("a.png");
    image::RgbImage::new(3, 2).save(&png).unwrap();
    let text = String::from_utf8_lossy(&awam(&[&"info", &png]).stdout).into_owned();
    assert!(
        text.contains("3x2, PNG, 8-bit") && text.contains("passes (--aux auto): none"),
        "{text}"
    );
}

/// A group named like a pass but without its channels (an `albedo` with only `R, G`) is
/// passed over with a note that names the input, and `awam info` marks it; the other
/// passes are still used.
#[test]
fn a_pass_group_without_its_channels_is_passed_over_with_a_note() {
    let d = tmp();
    let src = d.path().join("partial.exr");
    let n = W * H;
    let mut rng = Rng(9);
    let [nx, ny, nz] = signed_normals(n);
    write(
        &file(vec![(
            None,
            (W, H),
            vec![
                ("R", noisy(&mut rng, 0.5, n)),
                ("G", noisy(&mut rng, 0.5, n)),
                ("B", noisy(&mut rng, 0.5, n)),
                ("albedo.R", constant(0.5, n)),
                ("albedo.G", constant(0.5, n)),
                ("N.X", FlatSamples::F32(nx)),
                ("N.Y", FlatSamples::F32(ny)),
                ("N.Z", FlatSamples::F32(nz)),
            ],
        )]),
        &src,
    );
    let p = passes(&read(&src), &PassSpec::AUTO).unwrap();
    assert!(p.guides.albedo.is_none());
    assert_eq!(used(&p, PassKind::Albedo), None);
    assert_eq!(used(&p, PassKind::Normal).as_deref(), Some("N"));
    let want = "albedo (G, R) is named like an albedo pass but lacks its channels (R, G, B (or X, Y, Z)): denoised without it";
    assert_eq!(p.notes, vec![want.to_string()]);

    let out = d.path().join("out.exr");
    let err = expect_code(&denoise(&src, &out, &[]), 0);
    // the note is about the input file, and says so
    assert!(
        err.contains(&format!("awam: note: {}: {want}", src.display())),
        "{err}"
    );
    let text = String::from_utf8_lossy(&awam(&[&"info", &src]).stdout).into_owned();
    assert!(
        text.contains("albedo: G float, R float  <- not used as albedo: lacks its channels")
            && text.contains("passes (--aux auto): normal N"),
        "{text}"
    );
    let json = String::from_utf8_lossy(&awam(&[&"info", &src, &"--json"]).stdout).into_owned();
    assert!(
        json.contains(r#""passed_over": {"albedo": "albedo"}"#),
        "{json}"
    );
    // named, it is an error that says what is missing
    let err = expect_code(&denoise(&src, &out, &[&"--albedo", &"albedo"]), 1);
    assert!(
        err.contains("--albedo 'albedo': albedo (G, R) lacks the channels of an albedo pass"),
        "{err}"
    );
}

#[test]
fn eval_reads_the_same_layer_and_passes() {
    let d = tmp();
    let src = d.path().join("room_0008spp.exr");
    write(&blender(true), &src);
    let reference = d.path().join("ref.exr");
    write(&blender(false), &reference);
    let o = awam(&[
        &"eval",
        &src,
        &"-r",
        &reference,
        &"--methods",
        &"awam,median",
        &"--json",
    ]);
    expect_code(&o, 0);
    let json = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        json.contains(r#""method": "awam""#)
            && json.contains(r#""albedo": {"group": "ViewLayer.Denoising Albedo""#),
        "{json}"
    );
    let none = awam(&[
        &"eval",
        &src,
        &"-r",
        &reference,
        &"--methods",
        &"awam",
        &"--aux",
        &"none",
        &"--json",
    ]);
    expect_code(&none, 0);
    assert!(String::from_utf8_lossy(&none.stdout).contains(r#""passes": {}"#));
    // the reference is read with the same --layer: Combined against Combined scores perfectly
    let o = awam(&[&"eval", &src, &"-r", &reference, &"--layer", &"Combined"]);
    let table = String::from_utf8_lossy(&o.stdout).into_owned();
    expect_code(&o, 0);
    assert!(table.contains("inf"), "{table}");
    let err = expect_code(
        &awam(&[
            &"eval",
            &src,
            &"-r",
            &reference,
            &"--methods",
            &"awam",
            &"--normal",
            &"nope",
        ]),
        1,
    );
    assert!(
        err.contains("--normal 'nope': no such channel group"),
        "{err}"
    );
}

/// The beauty channels of a real Cycles frame (fixtures/room, rendered by
/// fixtures/render_blender.py).
const ROOM_BEAUTY: [&str; 4] = [
    "ViewLayer.Combined.R",
    "ViewLayer.Combined.G",
    "ViewLayer.Combined.B",
    "ViewLayer.Combined.A",
];

#[test]
fn a_real_blender_frame_is_read_with_its_passes_and_written_back() {
    let src = common::fixture("room", "room_0008spp.exr");
    let o = awam(&[&"info", &src]);
    expect_code(&o, 0);
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        text.contains("ViewLayer.Combined: A half, B half, G half, R half  <- beauty")
            && text.contains("passes (--aux auto): albedo ViewLayer.Denoising Albedo, normal ViewLayer.Denoising Normal"),
        "{text}"
    );
    let d = tmp();
    let out = d.path().join("out.exr");
    let err = expect_code(&denoise(&src, &out, &[]), 0);
    assert!(
        err.contains("albedo: ViewLayer.Denoising Albedo, normal: ViewLayer.Denoising Normal"),
        "{err}"
    );
    assert_only_beauty_changed(&src, &out, &ROOM_BEAUTY);
}

#[test]
fn a_real_mitsuba_aov_frame_is_read_with_its_passes_and_written_back() {
    let src = common::fixture("checker_aov", "checker_aov_0008spp.exr");
    let decoded = read(&src);
    assert_eq!(beauty_of(&decoded), "");
    let p = passes(&decoded, &PassSpec::AUTO).unwrap();
    assert_eq!(used(&p, PassKind::Albedo).as_deref(), Some("albedo"));
    assert_eq!(used(&p, PassKind::Normal).as_deref(), Some("sh_normal"));
    assert!(p.notes.is_empty(), "{:?}", p.notes);
    let d = tmp();
    let out = d.path().join("out.exr");
    expect_code(&denoise(&src, &out, &[&"-q"]), 0);
    assert_only_beauty_changed(&src, &out, &["R", "G", "B"]);
}

#[test]
fn arnold_and_pbrt_names_are_found() {
    let d = tmp();
    let n = W * H;
    let mut rng = Rng(8);
    let [x, y, z] = signed_normals(n);
    let src = d.path().join("arnold.exr");
    write(
        &file(vec![(
            None,
            (W, H),
            vec![
                ("R", noisy(&mut rng, 0.5, n)),
                ("G", noisy(&mut rng, 0.5, n)),
                ("B", noisy(&mut rng, 0.5, n)),
                ("A", constant(1.0, n)),
                ("Z", constant(4.0, n)),
                ("denoise_albedo.R", constant(0.5, n)),
                ("denoise_albedo.G", constant(0.5, n)),
                ("denoise_albedo.B", constant(0.5, n)),
                ("N.X", FlatSamples::F32(x.clone())),
                ("N.Y", FlatSamples::F32(y.clone())),
                ("N.Z", FlatSamples::F32(z.clone())),
            ],
        )]),
        &src,
    );
    let p = passes(&read(&src), &PassSpec::AUTO).unwrap();
    assert_eq!(
        used(&p, PassKind::Albedo).as_deref(),
        Some("denoise_albedo")
    );
    assert_eq!(used(&p, PassKind::Normal).as_deref(), Some("N"));
    assert_eq!(used(&p, PassKind::Depth).as_deref(), Some("Z"));
    assert_eq!(p.depth.unwrap()[0], 4.0);
    let text = String::from_utf8_lossy(&awam(&[&"info", &src]).stdout).into_owned();
    assert!(
        text.contains("passes (--aux auto): albedo denoise_albedo, normal N, depth Z\n"),
        "{text}"
    );

    // pbrt-v4: Albedo, and the shading normal Ns before the geometric N
    let src = d.path().join("pbrt.exr");
    write(
        &file(vec![(
            None,
            (W, H),
            vec![
                ("R", noisy(&mut rng, 0.5, n)),
                ("G", noisy(&mut rng, 0.5, n)),
                ("B", noisy(&mut rng, 0.5, n)),
                ("Albedo.R", constant(0.5, n)),
                ("Albedo.G", constant(0.5, n)),
                ("Albedo.B", constant(0.5, n)),
                ("N.X", FlatSamples::F32(x.clone())),
                ("N.Y", FlatSamples::F32(y.clone())),
                ("N.Z", FlatSamples::F32(z.clone())),
                ("Ns.X", FlatSamples::F32(y)),
                ("Ns.Y", FlatSamples::F32(x)),
                ("Ns.Z", FlatSamples::F32(z)),
            ],
        )]),
        &src,
    );
    let p = passes(&read(&src), &PassSpec::AUTO).unwrap();
    assert_eq!(used(&p, PassKind::Albedo).as_deref(), Some("Albedo"));
    assert_eq!(used(&p, PassKind::Normal).as_deref(), Some("Ns"));
}

#[test]
fn skip_existing_reads_the_output_with_the_same_layer() {
    let d = tmp();
    let n = W * H;
    let mut rng = Rng(6);
    // no beauty by the rules: only --layer finds it
    let img = file(vec![(
        None,
        (W, H),
        vec![
            ("DiffCol.R", noisy(&mut rng, 0.5, n)),
            ("DiffCol.G", noisy(&mut rng, 0.5, n)),
            ("DiffCol.B", noisy(&mut rng, 0.5, n)),
            ("albedo.R", constant(0.5, n)),
            ("albedo.G", constant(0.5, n)),
            ("albedo.B", constant(0.5, n)),
        ],
    )]);
    let src = d.path().join("in.exr");
    write(&img, &src);
    let out = d.path().join("out.exr");
    let err = expect_code(&denoise(&src, &out, &[]), 1);
    assert!(
        err.contains("DiffCol (B, G, R)") && err.contains("--layer"),
        "{err}"
    );
    let run = || denoise(&src, &out, &[&"--layer", &"DiffCol", &"--skip-existing"]);
    let err = expect_code(&run(), 0);
    assert!(err.contains("albedo: albedo"), "{err}");
    let err = expect_code(&run(), 0);
    assert!(err.contains("skipped"), "{err}");
}

/// The PSNR of `awam` in an `awam eval --json` run.
fn awam_psnr(json: &str) -> String {
    let at = json.find(r#""method": "awam""#).expect("an awam record");
    let rest = &json[at..];
    let p = rest.find(r#""psnr": "#).expect("a psnr") + 8;
    rest[p..].split(',').next().unwrap().to_string()
}

#[test]
fn the_passes_reach_the_denoiser_in_denoise_and_in_eval() {
    let src = common::fixture("room", "room_0008spp.exr");
    let reference = common::fixture("room", "room_ref.exr");
    let d = tmp();
    let (with, without) = (d.path().join("with.exr"), d.path().join("without.exr"));
    expect_code(&denoise(&src, &with, &[&"-q"]), 0);
    expect_code(&denoise(&src, &without, &[&"-q", &"--aux", &"none"]), 0);
    assert_ne!(
        std::fs::read(&with).unwrap(),
        std::fs::read(&without).unwrap()
    );
    let eval = |extra: &[&dyn AsRef<std::ffi::OsStr>]| {
        let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![
            &"eval",
            &src,
            &"-r",
            &reference,
            &"--methods",
            &"awam",
            &"--json",
        ];
        args.extend_from_slice(extra);
        let o = awam(&args);
        expect_code(&o, 0);
        awam_psnr(&String::from_utf8_lossy(&o.stdout))
    };
    assert_ne!(eval(&[]), eval(&[&"--aux", &"none"]));
}

/// Blender's `Vector` pass is read for temporal filtering only, into the library's
/// convention (X, −Y, −Z, W); a non-finite vector is no motion, with a note; a PNG motion
/// file and `--motion` without `--temporal` are refused; `awam info` lists it.
#[test]
fn blender_motion_vectors_are_read_for_temporal_filtering_only() {
    let n = W * H;
    let mut img = blender(false);
    let mut x: Vec<f32> = (0..n).map(|i| i as f32 * 0.01).collect();
    x[5] = f32::NAN;
    let vector: Vec<Ch> = vec![
        ("ViewLayer.Vector.X", FlatSamples::F32(x)),
        ("ViewLayer.Vector.Y", constant(1.5, n)),
        ("ViewLayer.Vector.Z", constant(-2.0, n)),
        ("ViewLayer.Vector.W", constant(0.25, n)),
    ];
    let mut list: Vec<AnyChannel<FlatSamples>> = img.layer_data[0].channel_data.list.to_vec();
    list.extend(vector.into_iter().map(|(n, s)| AnyChannel::new(n, s)));
    img.layer_data[0].channel_data = AnyChannels::sort(list.into_iter().collect());
    let d = tmp();
    let src = d.path().join("shot.1001.exr");
    write(&img, &src);
    let decoded = read(&src);

    // the library's reader: only when asked (the CLI asks with --temporal)
    let p = passes(&decoded, &PassSpec::AUTO).unwrap();
    assert_eq!(
        used(&p, PassKind::Motion).as_deref(),
        Some("ViewLayer.Vector")
    );
    let m = p.guides.motion.as_ref().expect("motion read");
    assert_eq!(m.len(), 4);
    assert_eq!(
        (m[0][7], m[1][7], m[2][7], m[3][7]),
        (7.0 * 0.01, -1.5, 2.0, 0.25)
    );
    // the NaN vector to the previous frame is no motion; the one to the next is kept
    assert_eq!((m[0][5], m[1][5], m[2][5], m[3][5]), (0.0, 0.0, 2.0, 0.25));
    assert!(
        p.notes.iter().any(|t| t.contains("1 non-finite vectors")),
        "{:?}",
        p.notes
    );
    let mut spec = PassSpec::AUTO;
    spec.motion = PassSource::Off;
    assert!(passes(&decoded, &spec).unwrap().guides.motion.is_none());

    // the CLI: not read for a single frame, read with --temporal, refused when named alone
    let out = d.path().join("out.exr");
    let err = expect_code(&denoise(&src, &out, &[]), 0);
    assert!(!err.contains("motion"), "{err}");
    // `awam denoise SRC --temporal 1 EXTRA --out-dir DIR`, its stderr once it exits with `code`
    let temporal = |extra: &[&dyn AsRef<std::ffi::OsStr>], dir: &str, code: i32| {
        let out_dir = d.path().join(dir);
        let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> =
            vec![&"denoise", &src, &"--temporal", &"1"];
        args.extend_from_slice(extra);
        args.extend_from_slice(&[&"--out-dir", &out_dir]);
        expect_code(&awam(&args), code)
    };
    let err = temporal(&[], "t", 0);
    assert!(err.contains("motion: ViewLayer.Vector"), "{err}");
    let err = expect_code(
        &denoise(&src, &d.path().join("o2.exr"), &[&"--motion", &"Vector"]),
        2,
    );
    assert!(err.contains("--motion Vector without --temporal"), "{err}");
    let png = d.path().join("m.png");
    image::RgbImage::new(W as u32, H as u32).save(&png).unwrap();
    let err = temporal(&[&"--motion", &png], "t2", 1);
    assert!(err.contains("a PNG can't hold motion vectors"), "{err}");
    let info = common::stdout(&awam(&[&"info", &src]));
    assert!(
        info.contains("motion ViewLayer.Vector (with --temporal)"),
        "{info}"
    );
}
