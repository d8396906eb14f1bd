//! The checks behind the fuzz targets in fuzz/ and their regression test
//! (tests/fuzz_regressions.rs): each takes the fuzzer's bytes and panics when awam breaks a
//! promise, so a fuzzer finding and its replay in `cargo test` are the same code.
//!
//! - [`exr_decode`]: the bytes as an `.exr` file; what decodes must write back (into its own
//!   structure) and read again with the same beauty, bit for bit, and the same bytes when
//!   written from a second decode.
//! - [`png_decode`]: the same for `.png` (8 and 16 bits, gray/RGB, with or without alpha),
//!   plus a PNG → EXR conversion.
//! - [`denoise`]: a small image of arbitrary samples and any parameters of any method: what
//!   `validate` accepts must run, give finite colour samples, keep alpha bit for bit, and give
//!   the same bits on one thread as on three.
//! - [`batch_plan`]: frame lists, input expansion and output templates on a small folder.
//!
//! Included by `#[path]` from both places, so it uses nothing but awam, exr and rayon (all
//! dependencies of awam itself) and std.
#![allow(dead_code)]

use awam::cli::batch::{self, Item};
use awam::io::{self, exr::SampleType, Decoded, Source};
use awam::{Image, Method, Params, Preset, Transfer};
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::OnceLock;

/// Pixels a fuzzed header may declare before the reader must refuse it (16K × 16K, the
/// CLI's default).
pub const MAX_PIXELS: u64 = io::DEFAULT_MAX_PIXELS;
/// Bytes reading a fuzzed file and writing it back may take: what keeps a small file with
/// a huge header from taking the machine (the fuzzers run with a 2 GiB RSS limit).
pub const MAX_BYTES: u64 = 512 << 20;

/// Reads a file the way the fuzz targets do: within [`MAX_PIXELS`] and [`MAX_BYTES`].
pub fn read(path: &Path) -> awam::Result<Decoded> {
    io::read_with(path, &io::Limits::new(MAX_PIXELS, MAX_BYTES))
}

/// A folder of its own under /dev/shm (or the temp folder where there is none) for the
/// files a check writes; removed when dropped. One per fuzzing process or test.
pub struct Scratch {
    dir: PathBuf,
    plan_dir: OnceLock<PathBuf>,
}

static SCRATCH_COUNT: AtomicU64 = AtomicU64::new(0);

impl Scratch {
    pub fn new(tag: &str) -> Scratch {
        let shm = Path::new("/dev/shm");
        let root = if shm.is_dir() {
            shm.to_path_buf()
        } else {
            std::env::temp_dir()
        };
        remove_stale(&root);
        let n = SCRATCH_COUNT.fetch_add(1, Ordering::Relaxed);
        let dir = root.join(format!("awam-fuzz-{}-{tag}-{n}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).expect("create the scratch folder");
        Scratch {
            dir,
            plan_dir: OnceLock::new(),
        }
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// The folder [`batch_plan`] expands patterns in, made on first use (see [`plan_files`]).
    fn plan_dir(&self) -> &Path {
        self.plan_dir.get_or_init(|| {
            let d = self.dir.join("plan");
            make_plan_dir(&d);
            d
        })
    }
}

/// Removes the scratch folders of processes that have ended: a fuzzer's child process
/// exits without running destructors, and fork mode starts many.
fn remove_stale(root: &Path) {
    if !Path::new("/proc/self").exists() {
        return;
    }
    let Ok(entries) = fs::read_dir(root) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = name
            .strip_prefix("awam-fuzz-")
            .and_then(|rest| rest.split('-').next())
            .filter(|pid| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
        else {
            continue;
        };
        if !Path::new("/proc").join(pid).exists() {
            let _ = fs::remove_dir_all(e.path());
        }
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = fs::remove_dir_all(&self.dir);
    }
}

/// Removes the files a check wrote, also when the check panics.
struct Cleanup(Vec<PathBuf>);

impl Drop for Cleanup {
    fn drop(&mut self) {
        for p in &self.0 {
            let _ = fs::remove_file(p);
        }
    }
}

/// Shape rules every decoded image obeys.
fn check_shape(img: &Image, transfer: Transfer) {
    assert!(img.width >= 1 && img.height >= 1, "empty image decoded");
    assert!(
        img.color.len() == 1 || img.color.len() == 3,
        "{} colour planes",
        img.color.len()
    );
    let n = img.width * img.height;
    for p in img.color.iter().chain(img.alpha.iter()) {
        assert_eq!(p.len(), n, "plane length");
    }
    assert_eq!(img.transfer, transfer);
}

fn same_shape(a: &Image, b: &Image, what: &str) {
    assert_eq!(
        (
            a.width,
            a.height,
            a.color.len(),
            a.alpha.is_some(),
            a.transfer
        ),
        (
            b.width,
            b.height,
            b.color.len(),
            b.alpha.is_some(),
            b.transfer
        ),
        "{what}: the shape changed"
    );
}

/// Bit-identical planes (NaN payloads included).
fn same_bits(a: &[f32], b: &[f32], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: length");
    if let Some(i) = (0..a.len()).find(|&i| a[i].to_bits() != b[i].to_bits()) {
        panic!(
            "{what}: sample {i} was {:?} ({:#010x}), came back {:?} ({:#010x})",
            a[i],
            a[i].to_bits(),
            b[i],
            b[i].to_bits()
        );
    }
}

fn planes(img: &Image) -> Vec<&[f32]> {
    img.color
        .iter()
        .chain(img.alpha.iter())
        .map(Vec::as_slice)
        .collect()
}

/// The value a sample must have after being stored with `ty`.
fn stored(v: f32, ty: SampleType) -> f32 {
    match ty {
        SampleType::F32 => v,
        SampleType::F16 => exr::prelude::f16::from_f32(v).to_f32(),
    }
}

/// Every layer and channel of an EXR file as the exr crate decodes it (as awam reads it).
fn exr_layers(path: &Path) -> exr::image::FlatImage {
    use exr::prelude::{ReadChannels, ReadLayers};
    exr::prelude::read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .all_layers()
        .all_attributes()
        .pedantic()
        .from_file(path)
        .unwrap_or_else(|e| panic!("the exr crate refuses what awam read: {e}"))
}

/// The beauty layer's index and channel names, by awam's rule: the first layer with R, G
/// and B (and A), or else the first with Y (and A).
fn beauty_of(file: &exr::image::FlatImage) -> (usize, Vec<&'static str>) {
    let has = |l: &exr::prelude::Layer<exr::prelude::AnyChannels<exr::prelude::FlatSamples>>,
               n: &str| l.channel_data.list.iter().any(|c| c.name.eq(n));
    let layers = &file.layer_data;
    let (li, mut names) = match layers
        .iter()
        .position(|l| has(l, "R") && has(l, "G") && has(l, "B"))
    {
        Some(li) => (li, vec!["R", "G", "B"]),
        None => (
            layers
                .iter()
                .position(|l| has(l, "Y"))
                .expect("a beauty layer"),
            vec!["Y"],
        ),
    };
    if has(&layers[li], "A") {
        names.push("A");
    }
    (li, names)
}

fn flat_bits(s: &exr::prelude::FlatSamples) -> Vec<u32> {
    use exr::prelude::FlatSamples;
    match s {
        FlatSamples::F16(v) => v.iter().map(|x| u32::from(x.to_bits())).collect(),
        FlatSamples::F32(v) => v.iter().map(|x| x.to_bits()).collect(),
        FlatSamples::U32(v) => v.clone(),
    }
}

/// Every channel outside the beauty comes back with the same name, type and bits, and no
/// layer is added, lost or resized.
fn untouched_channels_kept(input: &Path, output: &Path) {
    let (a, b) = (exr_layers(input), exr_layers(output));
    assert_eq!(
        a.layer_data.len(),
        b.layer_data.len(),
        "the layer count changed"
    );
    let (beauty, names) = beauty_of(&a);
    for (li, (la, lb)) in a.layer_data.iter().zip(&b.layer_data).enumerate() {
        assert_eq!(la.size, lb.size, "layer {li} changed size");
        assert_eq!(
            la.attributes.layer_name, lb.attributes.layer_name,
            "layer {li} changed name"
        );
        let (ca, cb) = (&la.channel_data.list, &lb.channel_data.list);
        assert_eq!(ca.len(), cb.len(), "layer {li} changed its channel count");
        for (x, y) in ca.iter().zip(cb) {
            assert_eq!(x.name, y.name, "layer {li}: channel order or name changed");
            if li == beauty && names.iter().any(|n| x.name.eq(n)) {
                continue;
            }
            assert!(
                flat_bits(&x.sample_data) == flat_bits(&y.sample_data)
                    && std::mem::discriminant(&x.sample_data)
                        == std::mem::discriminant(&y.sample_data),
                "layer {li} channel {}: samples changed",
                x.name
            );
        }
    }
}

/// `data` as an `.exr` file: decoding must not panic; a decoded image must write back into
/// its own structure, read again with the same beauty (bit for bit in its sample types)
/// and every other channel unchanged, and a second decode of the input must write the same
/// bytes.
pub fn exr_decode(s: &Scratch, data: &[u8]) {
    let input = s.path("in.exr");
    let out = s.path("out.exr");
    let out2 = s.path("out2.exr");
    let _clean = Cleanup(vec![input.clone(), out.clone(), out2.clone()]);
    fs::write(&input, data).expect("write the input");
    let Ok(mut first) = read(&input) else { return };
    check_shape(&first.image, Transfer::Linear);
    let Source::Exr(src) = &first.source else {
        panic!("an EXR decoded with a non-EXR source")
    };
    let types = src.sample_types().to_vec();
    assert_eq!(
        types.len(),
        planes(&first.image).len(),
        "one sample type per beauty plane"
    );
    io::write(&out, &first.image, Some(&mut first.source))
        .unwrap_or_else(|e| panic!("a decoded EXR must write back: {e}"));
    {
        let second = read(&out).unwrap_or_else(|e| panic!("awam's own EXR must read back: {e}"));
        same_shape(&first.image, &second.image, "EXR round trip");
        let Source::Exr(src2) = &second.source else {
            panic!("an EXR decoded with a non-EXR source")
        };
        assert_eq!(src2.sample_types(), &types[..], "sample types changed");
        for (i, (a, b)) in planes(&first.image)
            .into_iter()
            .zip(planes(&second.image))
            .enumerate()
        {
            let want: Vec<f32> = a.iter().map(|&v| stored(v, types[i])).collect();
            same_bits(&want, b, &format!("EXR beauty plane {i} ({:?})", types[i]));
        }
    }
    drop(first);
    untouched_channels_kept(&input, &out);
    // The same file decoded again must give the same output bytes (no order taken from a
    // hash map's per-process seed).
    let mut again = read(&input).unwrap_or_else(|e| panic!("a second decode failed: {e}"));
    io::write(&out2, &again.image, Some(&mut again.source))
        .unwrap_or_else(|e| panic!("a second write failed: {e}"));
    drop(again);
    let (a, b) = (fs::read(&out).unwrap(), fs::read(&out2).unwrap());
    assert!(a == b, "two decodes of one EXR wrote different bytes");
}

/// `data` as a `.png` file: decoding must not panic; a decoded image holds 0–255 values,
/// writes back at its bit depth with the same samples, and converts to an EXR that holds
/// exactly its linear values.
pub fn png_decode(s: &Scratch, data: &[u8]) {
    let input = s.path("in.png");
    let out = s.path("out.png");
    let exr_out = s.path("out.exr");
    let _clean = Cleanup(vec![input.clone(), out.clone(), exr_out.clone()]);
    fs::write(&input, data).expect("write the input");
    let Ok(mut first) = read(&input) else { return };
    check_shape(&first.image, Transfer::Srgb255);
    let Source::Png { bit_depth } = first.source else {
        panic!("a PNG decoded with a non-PNG source")
    };
    assert!(bit_depth == 8 || bit_depth == 16, "bit depth {bit_depth}");
    for p in planes(&first.image) {
        if let Some(v) = p.iter().find(|v| !(0.0..=255.0).contains(*v)) {
            panic!("a PNG sample decoded to {v}");
        }
    }
    io::write(&out, &first.image, Some(&mut first.source))
        .unwrap_or_else(|e| panic!("a decoded PNG must write back: {e}"));
    let second = read(&out).unwrap_or_else(|e| panic!("awam's own PNG must read back: {e}"));
    same_shape(&first.image, &second.image, "PNG round trip");
    assert!(
        matches!(second.source, Source::Png { bit_depth: d } if d == bit_depth),
        "bit depth changed"
    );
    for (i, (a, b)) in planes(&first.image)
        .into_iter()
        .zip(planes(&second.image))
        .enumerate()
    {
        same_bits(a, b, &format!("PNG plane {i} ({bit_depth}-bit)"));
    }
    io::write(&exr_out, &first.image, None)
        .unwrap_or_else(|e| panic!("a decoded PNG must convert to EXR: {e}"));
    let exr = read(&exr_out).unwrap_or_else(|e| panic!("awam's own EXR must read back: {e}"));
    let linear = first.image.to_transfer(Transfer::Linear);
    same_shape(&linear, &exr.image, "PNG to EXR");
    for (i, (a, b)) in planes(&linear)
        .into_iter()
        .zip(planes(&exr.image))
        .enumerate()
    {
        same_bits(a, b, &format!("PNG to EXR plane {i}"));
    }
}

/// Reads the fuzzer's bytes as numbers; past the end every read gives 0.
pub struct Bytes<'a>(&'a [u8]);

impl<'a> Bytes<'a> {
    pub fn new(data: &'a [u8]) -> Self {
        Bytes(data)
    }
    pub fn u8(&mut self) -> u8 {
        match self.0.split_first() {
            Some((&b, rest)) => {
                self.0 = rest;
                b
            }
            None => 0,
        }
    }
    fn array<const N: usize>(&mut self) -> [u8; N] {
        let mut a = [0u8; N];
        for b in &mut a {
            *b = self.u8();
        }
        a
    }
    pub fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.array())
    }
    pub fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.array())
    }
    pub fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.array())
    }
}

/// Values a real-number parameter is drawn from, besides raw bits and ranges.
const SPECIAL_F64: [f64; 16] = [
    0.0,
    -0.0,
    1.0,
    f64::MIN_POSITIVE,
    5e-324,
    1e-300,
    f64::EPSILON,
    1.0 + f64::EPSILON,
    1.0 - f64::EPSILON / 2.0,
    1e6,
    1e15,
    1e308,
    f64::MAX,
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
];

/// A real parameter: the preset's value, raw bits (NaN, ±Inf, subnormal, huge), a small
/// value in steps of 1/8, a positive power of ten from 1e-32 to 1e32, a negative value, or
/// an edge value.
fn real(r: &mut Bytes, preset: f64) -> f64 {
    match r.u8() % 6 {
        0 => preset,
        1 => f64::from_bits(r.u64()),
        2 => f64::from(r.u8()) / 8.0,
        3 => 10f64.powf(f64::from(r.u8() as i8) / 4.0),
        4 => -f64::from(r.u8()) / 8.0,
        _ => SPECIAL_F64[usize::from(r.u8()) % SPECIAL_F64.len()],
    }
}

/// A size parameter: the preset's value, a byte, an odd byte, two bytes, or raw bits.
fn size(r: &mut Bytes, preset: usize) -> usize {
    match r.u8() % 5 {
        0 => preset,
        1 => usize::from(r.u8()),
        2 => usize::from(r.u8() | 1),
        3 => usize::from(r.u16()),
        _ => r.u64() as usize,
    }
}

/// The method and its parameters: AWAM from either preset with every field overridden
/// (its mode too), or a baseline with every field drawn.
pub fn method_from(r: &mut Bytes) -> Method {
    match r.u8() % 6 {
        k @ (0 | 1) => {
            let base = if k == 0 {
                Params::DEFAULT
            } else {
                Params::PAPER
            };
            let preset = match r.u8() % 3 {
                0 => base.preset,
                1 => Preset::Default,
                _ => Preset::Paper,
            };
            Method::Awam(Params {
                preset,
                window: size(r, base.window),
                threshold: real(r, base.threshold),
                firefly_k: real(r, base.firefly_k),
                min_clean: size(r, base.min_clean),
                max_window: size(r, base.max_window),
                beta: real(r, base.beta),
                sigma_i: real(r, base.sigma_i),
                kappa: real(r, base.kappa),
            })
        }
        2 => Method::Median { radius: size(r, 1) },
        3 => Method::Gaussian {
            sigma: real(r, 1.0),
        },
        4 => Method::Bilateral {
            diameter: match r.u8() % 4 {
                0 => 9,
                1 => i32::from(r.u8() as i8),
                2 => i32::from(r.u8()),
                _ => r.u32() as i32,
            },
            sigma_color: real(r, 40.0),
            sigma_space: real(r, 4.0),
        },
        _ => Method::NlMeans {
            h: real(r, 10.0),
            patch: size(r, 7),
            search: size(r, 21),
        },
    }
}

/// One sample in the image's encoding: raw `f32` bits, a byte, two bytes scaled to
/// [0, 16), or a tag byte choosing raw bits (1 in 16) or the tag's value.
fn sample(r: &mut Bytes, encoding: u8) -> f32 {
    match encoding {
        0 => f32::from_bits(r.u32()),
        1 => f32::from(r.u8()),
        2 => f32::from(r.u16()) / 4096.0,
        _ => match r.u8() {
            0..=15 => f32::from_bits(r.u32()),
            t => f32::from(t),
        },
    }
}

/// An image of 1..=24 × 1..=24 pixels, gray or RGB, with or without alpha, linear or
/// 0–255, its samples drawn by [`sample`] (zero once the bytes run out).
pub fn image_from(r: &mut Bytes) -> Image {
    let w = 1 + usize::from(r.u8()) % 24;
    let h = 1 + usize::from(r.u8()) % 24;
    let flags = r.u8();
    let channels = if flags & 1 == 0 { 1 } else { 3 };
    let alpha = flags & 2 != 0;
    let transfer = if flags & 4 == 0 {
        Transfer::Linear
    } else {
        Transfer::Srgb255
    };
    let encoding = (flags >> 3) & 3;
    let mut plane = || -> Vec<f32> { (0..w * h).map(|_| sample(r, encoding)).collect() };
    let color: Vec<Vec<f32>> = (0..channels).map(|_| plane()).collect();
    let alpha = alpha.then(&mut plane);
    Image::new(w, h, color, alpha, transfer).expect("a well-formed image")
}

fn pool(threads: usize) -> &'static rayon::ThreadPool {
    static POOLS: [OnceLock<rayon::ThreadPool>; 2] = [OnceLock::new(), OnceLock::new()];
    POOLS[usize::from(threads > 1)].get_or_init(|| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("a thread pool")
    })
}

/// The colour planes and the masks (AWAM) of one run.
type Run = (Image, Option<(Vec<u8>, Vec<u8>)>);

fn run(method: &Method, img: &Image) -> Run {
    match method {
        Method::Awam(p) => {
            let d = awam::denoise(img, p)
                .unwrap_or_else(|e| panic!("accepted parameters {p:?} failed: {e}"));
            let n = img.width * img.height;
            assert_eq!(d.noisy_mask.len(), n, "noisy mask length");
            assert_eq!(d.firefly_mask.len(), n, "firefly mask length");
            assert!(
                d.noisy_mask
                    .iter()
                    .chain(&d.firefly_mask)
                    .all(|&b| b == 0 || b == 255),
                "a mask holds a value other than 0 and 255"
            );
            assert_eq!((d.summary.width, d.summary.height), (img.width, img.height));
            (d.image, Some((d.noisy_mask, d.firefly_mask)))
        }
        m => (
            m.apply(img)
                .unwrap_or_else(|e| panic!("accepted parameters {m:?} failed: {e}")),
            None,
        ),
    }
}

/// A method and an image from `data`: when the parameters validate, the run must succeed
/// with finite colour samples, unchanged alpha and the same bits on one and three threads;
/// when they do not, the run must refuse them with a usage error.
pub fn denoise(_s: &Scratch, data: &[u8]) {
    let mut r = Bytes::new(data);
    let method = method_from(&mut r);
    let img = image_from(&mut r);
    if let Err(e) = method.validate() {
        assert!(e.is_usage(), "validate gave a non-usage error: {e}");
        let refused = match method {
            Method::Awam(p) => awam::denoise(&img, &p).err(),
            m => m.apply(&img).err(),
        };
        assert!(
            refused.is_some_and(|e| e.is_usage()),
            "{method:?}: refused by validate, not by the run"
        );
        return;
    }
    let one = pool(1).install(|| run(&method, &img));
    let (out, _) = &one;
    same_shape(&img, out, "denoise");
    for (c, p) in out.color.iter().enumerate() {
        if let Some(i) = p.iter().position(|v| !v.is_finite()) {
            panic!(
                "{method:?} on a {}x{} image: colour {c} sample {i} is {}",
                img.width, img.height, p[i]
            );
        }
    }
    match (&img.alpha, &out.alpha) {
        (Some(a), Some(b)) => same_bits(a, b, "alpha"),
        (None, None) => {}
        _ => panic!("alpha appeared or vanished"),
    }
    let three = pool(3).install(|| run(&method, &img));
    for (c, (a, b)) in one.0.color.iter().zip(&three.0.color).enumerate() {
        same_bits(a, b, &format!("colour {c}, 1 vs 3 threads"));
    }
    assert!(one.1 == three.1, "the masks differ between 1 and 3 threads");
}

/// The files of the folder [`batch_plan`] works in: frame numbers with and without
/// padding, negative, long, odd characters, a name that is not UTF-8, a very long name
/// (for wildcard backtracking), a sub-folder and a symlink.
pub fn plan_files() -> Vec<Vec<u8>> {
    let mut names: Vec<Vec<u8>> = [
        "shot.0001.exr",
        "shot.0002.exr",
        "shot.0010.exr",
        "shot.10000.exr",
        "shot.-003.exr",
        "shot.0001.png",
        "f_1.png",
        "f_22.png",
        "a.exr",
        "b.png",
        "x y.exr",
        "[a].exr",
        "#.exr",
        "%d.png",
        "\u{fc}.exr",
        "notes.txt",
        "sub/c.exr",
        "sub/shot.0001.exr",
    ]
    .iter()
    .map(|s| s.as_bytes().to_vec())
    .collect();
    names.push(b"bad\xff.exr".to_vec());
    let mut long = vec![b'a'; 200];
    long.extend_from_slice(b".exr");
    names.push(long);
    names
}

#[cfg(unix)]
fn os(bytes: &[u8]) -> &std::ffi::OsStr {
    std::os::unix::ffi::OsStrExt::from_bytes(bytes)
}

#[cfg(not(unix))]
fn os(bytes: &[u8]) -> &std::ffi::OsStr {
    // Non-UTF-8 bytes become U+FFFD elsewhere; leak the few strings this makes.
    std::ffi::OsStr::new(Box::leak(
        String::from_utf8_lossy(bytes).into_owned().into_boxed_str(),
    ))
}

fn make_plan_dir(d: &Path) {
    let _ = fs::remove_dir_all(d);
    fs::create_dir_all(d.join("sub")).expect("create the plan folder");
    for name in plan_files() {
        fs::write(d.join(os(&name)), b"").expect("create a plan file");
    }
    #[cfg(unix)]
    std::os::unix::fs::symlink("a.exr", d.join("link.exr")).expect("create a symlink");
}

/// Longest frame list a frame specification may give (`--frames` refuses more).
pub const FRAME_CAP: usize = 10_000_001;
/// Frames of a parsed list handed on to `expand` (it is linear in them).
const EXPAND_FRAMES: usize = 1000;
/// Items whose output names are worked out.
const OUTPUT_ITEMS: usize = 200;
/// Longest field taken from the bytes.
const FIELD: usize = 64;

/// A field from the bytes as text, at most [`FIELD`] bytes of it.
fn text(f: Option<&[u8]>) -> String {
    let f = f.unwrap_or(&[]);
    String::from_utf8_lossy(&f[..f.len().min(FIELD)]).into_owned()
}

/// A name from the bytes, kept inside the plan folder: no `..`, not absolute.
fn confined(dir: &Path, bytes: &[u8]) -> PathBuf {
    let mut b: Vec<u8> = bytes.iter().copied().take(FIELD).collect();
    while let Some(i) = b.windows(2).position(|w| w == b"..") {
        b[i] = b'_';
    }
    let start = b.iter().position(|&c| c != b'/').unwrap_or(b.len());
    dir.join(os(&b[start..]))
}

/// The batch planner on `data`, read as NUL-separated fields: flags, a `--frames` list,
/// an `--output` template, an `--out-dir`, then up to four inputs relative to the plan
/// folder (an empty one is the folder itself). Flag bits: 1 use the frame list, 2 use the
/// template, 4 and 8 the out-dir (none, the field, "out", or a folder inside the plan one).
///
/// Nothing may panic; a frame list holds at most [`FRAME_CAP`] frames and reads back from
/// its own printout; a file found by listing a folder exists under the name given; every
/// frame of a pattern is one of the frames asked for; with no template and no out-dir an
/// output is named as its input.
pub fn batch_plan(s: &Scratch, data: &[u8]) {
    let dir = s.plan_dir();
    let mut fields = data.split(|&b| b == 0);
    let flags = fields.next().and_then(|f| f.first().copied()).unwrap_or(0);
    let spec = text(fields.next());
    let template = text(fields.next());
    let out_field = text(fields.next());
    let inputs: Vec<PathBuf> = fields.take(4).map(|f| confined(dir, f)).collect();
    let inputs = if inputs.is_empty() {
        vec![dir.to_path_buf()]
    } else {
        inputs
    };

    let frames = if flags & 1 != 0 {
        match batch::parse_frames(&spec) {
            Ok(list) => {
                assert!(!list.is_empty(), "'{spec}' parsed to no frames");
                assert!(
                    list.len() <= FRAME_CAP,
                    "'{spec}' gave {} frames, more than the cap",
                    list.len()
                );
                if list.len() <= 64 {
                    let printed: Vec<String> = list.iter().map(i64::to_string).collect();
                    let printed = printed.join(",");
                    let back = batch::parse_frames(&printed)
                        .unwrap_or_else(|e| panic!("'{printed}' (from '{spec}'): {e}"));
                    assert_eq!(back, list, "'{printed}' (from '{spec}') reads differently");
                }
                Some(list)
            }
            Err(e) => {
                assert!(e.is_usage(), "--frames '{spec}': not a usage error: {e}");
                None
            }
        }
    } else {
        None
    };
    let template = (flags & 2 != 0).then_some(template.as_str());
    let out_dir = match (flags >> 2) & 3 {
        0 => None,
        1 => Some(PathBuf::from(&out_field)),
        2 => Some(PathBuf::from("out")),
        _ => Some(dir.join("o")),
    };

    let mut items = Vec::new();
    for input in &inputs {
        if let Ok(found) = batch::expand(std::slice::from_ref(input), None) {
            for item in &found {
                if &item.input != input {
                    assert!(
                        fs::symlink_metadata(&item.input).is_ok(),
                        "{} (from {}) does not exist",
                        item.input.display(),
                        input.display()
                    );
                }
            }
            items.extend(found);
        }
    }
    if let Some(list) = &frames {
        let asked = &list[..list.len().min(EXPAND_FRAMES)];
        if let Ok(found) = batch::expand(&inputs, Some(asked)) {
            for item in &found {
                if let Some(f) = item.frame {
                    assert!(asked.contains(&f), "frame {f} was not asked for");
                }
            }
            items.extend(found);
        }
        // frame numbers of any size in names that have digits and names that do not
        for &f in [asked.first(), asked.last()].into_iter().flatten() {
            for name in ["shot.0001.exr", "plain.exr"] {
                items.push(Item {
                    input: dir.join(name),
                    frame: Some(f),
                    pattern: None,
                });
            }
        }
    }
    for item in items.iter().take(OUTPUT_ITEMS) {
        let got = batch::output_for(item, template, out_dir.as_deref());
        if template.is_none() {
            let out = got.unwrap_or_else(|e| panic!("no template, yet: {e}"));
            if out_dir.is_none() {
                assert_eq!(
                    out.file_name(),
                    item.input.file_name(),
                    "renamed without a template"
                );
            }
        } else if let Err(e) = got {
            assert!(e.is_usage(), "--output: not a usage error: {e}");
        }
    }
}
