//! Hostile and careless files: memory bounds from headers, byte-identical EXR output,
//! textures, lossy compression, half overflow, files that are not regular files, and
//! the wording of damaged-file messages.

mod common;
use awam::io::{self, Limits, Source};
use awam::Error;
use common::Rng;
use exr::math::RoundingMode;
use exr::prelude::*;
use std::fs;
use std::os::unix::fs::PermissionsExt;
use std::path::Path;

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

const GIB: u64 = 1 << 30;

// ---------------------------------------------------------------- hand-made EXR headers

fn attr(name: &str, ty: &str, value: &[u8]) -> Vec<u8> {
    let mut v = Vec::new();
    v.extend_from_slice(name.as_bytes());
    v.push(0);
    v.extend_from_slice(ty.as_bytes());
    v.push(0);
    v.extend_from_slice(&(value.len() as i32).to_le_bytes());
    v.extend_from_slice(value);
    v
}

fn box2i(x0: i32, y0: i32, x1: i32, y1: i32) -> Vec<u8> {
    [x0, y0, x1, y1]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect()
}

/// A scan-line EXR header with `channels` half channels (the first three R, G, B), the
/// given compression code and data window, followed by `offsets` zero offsets.
fn exr_header(channels: usize, compression: u8, window: (i32, i32, i32, i32)) -> Vec<u8> {
    let mut names: Vec<String> = vec!["B".into(), "G".into(), "R".into()];
    names.extend((3..channels).map(|i| format!("aov{i:03}")));
    names.sort();
    let mut chlist = Vec::new();
    for n in &names {
        chlist.extend_from_slice(n.as_bytes());
        chlist.push(0);
        chlist.extend_from_slice(&1i32.to_le_bytes()); // half
        chlist.extend_from_slice(&[0, 0, 0, 0]);
        chlist.extend_from_slice(&1i32.to_le_bytes());
        chlist.extend_from_slice(&1i32.to_le_bytes());
    }
    chlist.push(0);
    let mut f = vec![0x76, 0x2f, 0x31, 0x01, 2, 0, 0, 0];
    let (x0, y0, x1, y1) = window;
    f.extend(attr("channels", "chlist", &chlist));
    f.extend(attr("compression", "compression", &[compression]));
    f.extend(attr("dataWindow", "box2i", &box2i(x0, y0, x1, y1)));
    f.extend(attr("displayWindow", "box2i", &box2i(x0, y0, x1, y1)));
    f.extend(attr("lineOrder", "lineOrder", &[0]));
    f.extend(attr("pixelAspectRatio", "float", &1f32.to_le_bytes()));
    f.extend(attr("screenWindowCenter", "v2f", &[0; 8]));
    f.extend(attr("screenWindowWidth", "float", &1f32.to_le_bytes()));
    f.push(0);
    f
}

#[test]
fn a_tiny_header_declaring_64_channels_of_16k_is_refused_before_decoding() {
    let d = tmp();
    let p = d.path().join("huge.exr");
    let mut bytes = exr_header(64, 3, (0, 0, 16383, 16383));
    bytes.extend(std::iter::repeat_n(0u8, 1024 * 8)); // ZIP: 1024 blocks of 16 lines
    fs::write(&p, &bytes).unwrap();
    assert!(bytes.len() < 16 << 10);
    let fp = io::footprint(&p).unwrap();
    assert_eq!((fp.width, fp.height, fp.color_channels), (16384, 16384, 3));
    assert!(!fp.has_alpha);
    let stored = 16384u64 * 16384 * 64 * 2;
    let planes = 16384u64 * 16384 * 3 * 4;
    assert!(fp.decoded_bytes >= stored + planes, "{fp:?}");
    let limit = 8 * GIB;
    match io::read_with(&p, &Limits::new(u64::MAX, limit)) {
        Err(Error::NeedsMemory { need, limit: l }) => {
            assert_eq!(need, fp.decoded_bytes);
            assert_eq!(l, limit);
        }
        other => panic!("not refused: {:?}", other.map(|_| ())),
    }
    let msg = io::read_with(&p, &Limits::new(u64::MAX, limit))
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("GiB") && msg.contains("8.0 GiB") && msg.contains("--max-memory"),
        "{msg}"
    );
}

/// A valid 16384² all-zero half RGB EXR (ZIP), about 1.6 MB: one compressed block made by
/// the exr crate, repeated for every 16 lines.
fn zero_exr_16k(path: &Path) {
    let w = 16384usize;
    let mut list: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
    for n in ["B", "G", "R"] {
        list.push(AnyChannel::new(
            n,
            FlatSamples::F16(vec![f16::ZERO; w * 16]),
        ));
    }
    let enc = Encoding {
        compression: Compression::ZIP16,
        blocks: Blocks::ScanLines,
        line_order: LineOrder::Increasing,
    };
    let layer = Layer::new(
        (w, 16),
        LayerAttributes::default(),
        enc,
        AnyChannels::sort(list),
    );
    let mut small = Vec::new();
    exr::prelude::Image::from_layer(layer)
        .write()
        .to_buffered(std::io::Cursor::new(&mut small))
        .unwrap();
    let u64_at = |p: usize| u64::from_le_bytes(small[p - 8..p].try_into().unwrap());
    let chunk = (16..small.len())
        .find(|&p| u64_at(p) == p as u64 && small[p..p + 4] == [0; 4])
        .unwrap();
    let mut header = small[..chunk - 8].to_vec();
    for name in [&b"dataWindow\0box2i\0"[..], &b"displayWindow\0box2i\0"[..]] {
        let at = header.windows(name.len()).position(|x| x == name).unwrap() + name.len() + 4;
        header[at..at + 16].copy_from_slice(&box2i(0, 0, 16383, 16383));
    }
    let name = &b"chunkCount\0int\0"[..];
    if let Some(at) = header.windows(name.len()).position(|x| x == name) {
        let at = at + name.len() + 4;
        header[at..at + 4].copy_from_slice(&1024i32.to_le_bytes());
    }
    let data = &small[chunk + 8..];
    let blocks = 16384 / 16;
    let block_len = 8 + data.len();
    let mut out = header.clone();
    let first = header.len() + 8 * blocks;
    for i in 0..blocks {
        out.extend_from_slice(&((first + i * block_len) as u64).to_le_bytes());
    }
    for i in 0..blocks {
        out.extend_from_slice(&((16 * i) as i32).to_le_bytes());
        out.extend_from_slice(&(data.len() as i32).to_le_bytes());
        out.extend_from_slice(data);
    }
    fs::write(path, out).unwrap();
}

#[test]
fn an_all_zero_16k_half_exr_is_refused_under_a_memory_limit() {
    let d = tmp();
    let p = d.path().join("zero.exr");
    zero_exr_16k(&p);
    assert!(fs::metadata(&p).unwrap().len() < 4 << 20);
    let meta = exr::meta::MetaData::read_from_file(&p, true).unwrap();
    assert_eq!(meta.headers[0].layer_size, Vec2(16384, 16384));
    let fp = io::footprint(&p).unwrap();
    let px = 16384u64 * 16384;
    // every channel as stored (half) and the beauty as floats
    assert!(fp.decoded_bytes >= px * 3 * (2 + 4), "{fp:?}");
    let err = io::read_with(&p, &Limits::new(u64::MAX, fp.decoded_bytes - 1)).expect_err("refused");
    assert!(matches!(err, Error::NeedsMemory { .. }), "{err}");
}

// ------------------------------------------------------------------- hand-made PNG

fn crc32(data: &[u8]) -> u32 {
    let mut table = [0u32; 256];
    for (i, t) in table.iter_mut().enumerate() {
        let mut c = i as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
        *t = c;
    }
    let mut c = !0u32;
    for &b in data {
        c = table[((c ^ u32::from(b)) & 0xff) as usize] ^ (c >> 8);
    }
    !c
}

struct Bits {
    out: Vec<u8>,
    acc: u64,
    n: u32,
}

impl Bits {
    /// `len` bits of `v`, least significant first.
    fn put(&mut self, v: u64, len: u32) {
        self.acc |= v << self.n;
        self.n += len;
        while self.n >= 8 {
            self.out.push(self.acc as u8);
            self.acc >>= 8;
            self.n -= 8;
        }
    }
    /// A Huffman code, most significant bit first.
    fn code(&mut self, code: u64, len: u32) {
        let rev = (0..len).fold(0, |r, i| r | ((code >> i) & 1) << (len - 1 - i));
        self.put(rev, len);
    }
}

/// A valid `w`×`h` 8-bit RGB PNG of zeros, with a hand-made fixed-Huffman zlib stream.
fn zero_png(path: &Path, w: u32, h: u32) {
    let n = u64::from(h) * (1 + 3 * u64::from(w));
    let mut b = Bits {
        out: vec![0x78, 0x01],
        acc: 0,
        n: 0,
    };
    b.put(1, 1); // final block
    b.put(1, 2); // fixed Huffman
    b.code(0x30, 8); // literal 0
    let mut left = n - 1;
    while left >= 258 {
        b.code(0b1100_0101, 8); // length 258
        b.code(0, 5); // distance 1
        left -= 258;
    }
    for _ in 0..left {
        b.code(0x30, 8);
    }
    b.code(0, 7); // end of block
    if b.n > 0 {
        b.put(0, 8 - b.n);
    }
    let mut z = b.out;
    let adler = ((n % 65521) << 16 | 1) as u32;
    z.extend_from_slice(&adler.to_be_bytes());
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut chunk = |ty: &[u8], data: &[u8]| {
        png.extend_from_slice(&(data.len() as u32).to_be_bytes());
        let mut c = ty.to_vec();
        c.extend_from_slice(data);
        png.extend_from_slice(&c);
        png.extend_from_slice(&crc32(&c).to_be_bytes());
    };
    let mut ihdr = Vec::new();
    ihdr.extend_from_slice(&w.to_be_bytes());
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
    chunk(b"IHDR", &ihdr);
    chunk(b"IDAT", &z);
    chunk(b"IEND", &[]);
    fs::write(path, png).unwrap();
}

#[test]
fn the_hand_made_png_is_valid() {
    let d = tmp();
    let p = d.path().join("z.png");
    zero_png(&p, 300, 7);
    let img = image::open(&p).unwrap();
    assert_eq!((img.width(), img.height()), (300, 7));
    assert!(img.as_bytes().iter().all(|&v| v == 0));
    let fp = io::footprint(&p).unwrap();
    let back = io::read_with(&p, &Limits::new(u64::MAX, fp.decoded_bytes)).unwrap();
    assert_eq!(back.image.width, 300);
}

#[test]
fn a_16k_png_is_refused_under_a_memory_limit() {
    let d = tmp();
    let p = d.path().join("big.png");
    zero_png(&p, 16384, 16384);
    assert!(fs::metadata(&p).unwrap().len() < 8 << 20);
    let fp = io::footprint(&p).unwrap();
    assert_eq!((fp.width, fp.height, fp.color_channels), (16384, 16384, 3));
    let raw = 16384u64 * 16384 * 3;
    assert!(fp.decoded_bytes >= raw + raw * 4, "{fp:?}");
    let err = io::read_with(&p, &Limits::new(u64::MAX, GIB)).expect_err("refused");
    assert!(matches!(err, Error::NeedsMemory { .. }), "{err}");
}

#[test]
fn available_memory_is_positive_and_bounded_by_meminfo() {
    let m = io::available_memory();
    assert!(m > 0);
    if let Ok(s) = fs::read_to_string("/proc/meminfo") {
        let total: u64 = s
            .lines()
            .find(|l| l.starts_with("MemTotal:"))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse().ok())
            .unwrap();
        assert!(m <= total * 1024);
    }
}

// ------------------------------------------------------------ EXR bytes and contents

fn rgb_layer(
    w: usize,
    h: usize,
    half: bool,
    compression: Compression,
    extra: &[&str],
    seed: u64,
) -> Layer<AnyChannels<FlatSamples>> {
    let mut rng = Rng(seed);
    let mut list: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
    for name in ["R", "G", "B"].iter().chain(extra) {
        let v: Vec<f32> = (0..w * h).map(|_| (rng.unit() * 3.0) as f32).collect();
        let s = if half {
            FlatSamples::F16(v.into_iter().map(f16::from_f32).collect())
        } else {
            FlatSamples::F32(v)
        };
        list.push(AnyChannel::new(*name, s));
    }
    let enc = Encoding {
        compression,
        blocks: Blocks::ScanLines,
        line_order: LineOrder::Increasing,
    };
    Layer::new(
        (w, h),
        LayerAttributes::default(),
        enc,
        AnyChannels::sort(list),
    )
}

#[test]
fn renderer_attributes_come_back_in_the_same_bytes_every_time() {
    let d = tmp();
    let src = d.path().join("blender.exr");
    let mut layer = rgb_layer(16, 9, true, Compression::ZIP16, &[], 4);
    let custom = [
        (
            "Date",
            AttributeValue::Text(Text::from("2026/12/14 10:00:00")),
        ),
        ("RenderTime", AttributeValue::Text(Text::from("00:12.34"))),
        ("Time", AttributeValue::Text(Text::from("00:00:00:01"))),
        ("Frame", AttributeValue::Text(Text::from("1"))),
        ("File", AttributeValue::Text(Text::from("scene.blend"))),
        ("Scene", AttributeValue::Text(Text::from("Scene"))),
        ("Camera", AttributeValue::Text(Text::from("Camera"))),
        ("Note", AttributeValue::Text(Text::from("test"))),
        (
            "cycles.ViewLayer.samples",
            AttributeValue::Text(Text::from("128")),
        ),
        (
            "cycles.ViewLayer.total_time",
            AttributeValue::Text(Text::from("12.3")),
        ),
        (
            "cycles.ViewLayer.render_time",
            AttributeValue::Text(Text::from("11.0")),
        ),
        (
            "cycles.ViewLayer.synchronization_time",
            AttributeValue::F32(0.25),
        ),
        ("BlenderMultiChannel", AttributeValue::I32(1)),
    ];
    for (k, v) in custom.iter() {
        layer.attributes.other.insert(Text::from(*k), v.clone());
    }
    exr::prelude::Image::from_layer(layer)
        .write()
        .to_file(&src)
        .unwrap();
    let mut outputs = Vec::new();
    for i in 0..6 {
        let mut decoded = io::read(&src, u64::MAX).unwrap();
        let out = d.path().join(format!("out{i}.exr"));
        io::write(&out, &decoded.image, Some(&mut decoded.source)).unwrap();
        outputs.push(fs::read(&out).unwrap());
    }
    for (i, o) in outputs.iter().enumerate() {
        assert!(o == &outputs[0], "output {i} has other bytes than output 0");
    }
    let back = exr::prelude::read_all_flat_layers_from_file(d.path().join("out0.exr")).unwrap();
    let attrs = &back.layer_data[0].attributes.other;
    for (k, v) in custom.iter() {
        assert_eq!(attrs.get(&Text::from(*k)), Some(v), "{k}");
    }
    let orig = exr::prelude::read_all_flat_layers_from_file(&src).unwrap();
    assert_eq!(
        back.layer_data[0].channel_data,
        orig.layer_data[0].channel_data
    );
}

#[test]
fn canonical_headers_survive_multi_part_files() {
    let d = tmp();
    let src = d.path().join("parts.exr");
    let mut a = rgb_layer(8, 5, true, Compression::PIZ, &["A"], 1);
    a.attributes.layer_name = Some("beauty".into());
    let mut b = rgb_layer(8, 5, false, Compression::RLE, &[], 2);
    b.attributes.layer_name = Some("aux".into());
    for i in 0..12 {
        a.attributes
            .other
            .insert(Text::from(format!("k{i}").as_str()), AttributeValue::I32(i));
        b.attributes.other.insert(
            Text::from(format!("q{i}").as_str()),
            AttributeValue::F32(i as f32),
        );
    }
    let mut layers: Layers<AnyChannels<FlatSamples>> = SmallVec::new();
    layers.push(a);
    layers.push(b);
    let img = exr::prelude::Image::from_layers(
        ImageAttributes::new(IntegerBounds::from_dimensions((8, 5))),
        layers,
    );
    img.write().to_file(&src).unwrap();
    let mut first = None;
    for i in 0..4 {
        let mut decoded = io::read(&src, u64::MAX).unwrap();
        let out = d.path().join(format!("o{i}.exr"));
        io::write(&out, &decoded.image, Some(&mut decoded.source)).unwrap();
        let bytes = fs::read(&out).unwrap();
        let back = exr::prelude::read_all_flat_layers_from_file(&out).unwrap();
        for (x, y) in back.layer_data.iter().zip(&img.layer_data) {
            assert_eq!(x.channel_data, y.channel_data);
            assert_eq!(x.attributes, y.attributes);
        }
        match &first {
            None => first = Some(bytes),
            Some(f) => assert!(f == &bytes, "output {i} differs"),
        }
    }
}

#[test]
fn half_beauty_values_beyond_65504_are_clamped_not_infinite() {
    let d = tmp();
    let src = d.path().join("h.exr");
    exr::prelude::Image::from_layer(rgb_layer(6, 4, true, Compression::ZIP1, &[], 7))
        .write()
        .to_file(&src)
        .unwrap();
    let mut decoded = io::read(&src, u64::MAX).unwrap();
    decoded.image.color[0][0] = 1.0e6;
    decoded.image.color[1][1] = -3.0e38;
    decoded.image.color[2][2] = 65519.0;
    let out = d.path().join("o.exr");
    let img = decoded.image.clone();
    io::write(&out, &img, Some(&mut decoded.source)).unwrap();
    let back = exr::prelude::read_all_flat_layers_from_file(&out).unwrap();
    let ch = |n: &str| {
        let c = back.layer_data[0]
            .channel_data
            .list
            .iter()
            .find(|c| c.name.eq(n))
            .unwrap();
        match &c.sample_data {
            FlatSamples::F16(v) => v.iter().map(|h| h.to_f32()).collect::<Vec<f32>>(),
            _ => panic!("not half"),
        }
    };
    assert_eq!(ch("R")[0], 65504.0);
    assert_eq!(ch("G")[1], -65504.0);
    assert_eq!(ch("B")[2], 65504.0);
    assert!(["R", "G", "B"]
        .iter()
        .all(|n| ch(n).iter().all(|v| v.is_finite())));
}

#[test]
fn lossy_input_compression_keeps_the_other_channels_exact() {
    let d = tmp();
    let cases = [
        (Compression::DWAA(None), true),
        (Compression::DWAB(None), true),
        (Compression::B44, true),
        (Compression::B44A, true),
        (Compression::PXR24, false),
    ];
    for (i, &(comp, half)) in cases.iter().enumerate() {
        let src = d.path().join(format!("in{i}.exr"));
        let layer = rgb_layer(
            40,
            36,
            half,
            comp,
            &["albedo.R", "albedo.G", "albedo.B"],
            11 + i as u64,
        );
        exr::prelude::Image::from_layer(layer)
            .write()
            .to_file(&src)
            .unwrap();
        let input = exr::prelude::read_all_flat_layers_from_file(&src).unwrap();
        let mut decoded = io::read(&src, u64::MAX).unwrap();
        let notes = io::lossless_substitutions(&decoded.source);
        assert_eq!(notes.len(), 1, "{comp:?}");
        let note = notes[0].to_string();
        assert!(note.contains("is lossy; written as ZIP"), "{note}");
        let p = awam::Params {
            threshold: 0.5,
            ..awam::Params::PAPER
        };
        let result = awam::denoise(&decoded.image, &p).unwrap();
        let out = d.path().join(format!("out{i}.exr"));
        io::write(&out, &result.image, Some(&mut decoded.source)).unwrap();
        let back = exr::prelude::read_all_flat_layers_from_file(&out).unwrap();
        assert_eq!(back.layer_data[0].encoding.compression, Compression::ZIP16);
        for name in ["albedo.R", "albedo.G", "albedo.B"] {
            let get = |img: &FlatImage| {
                img.layer_data[0]
                    .channel_data
                    .list
                    .iter()
                    .find(|c| c.name.eq(name))
                    .unwrap()
                    .sample_data
                    .clone()
            };
            assert_eq!(get(&back), get(&input), "{comp:?}: {name} changed");
        }
    }
}

#[test]
fn lossless_input_compression_is_kept() {
    let d = tmp();
    let src = d.path().join("piz.exr");
    exr::prelude::Image::from_layer(rgb_layer(9, 9, true, Compression::PIZ, &[], 3))
        .write()
        .to_file(&src)
        .unwrap();
    let decoded = io::read(&src, u64::MAX).unwrap();
    assert!(io::lossless_substitutions(&decoded.source).is_empty());
    let Source::Exr(s) = &decoded.source else {
        panic!()
    };
    assert_eq!(s.compression(), Compression::PIZ);
}

fn level_file(path: &Path, mip: bool) {
    let (w, h) = (16usize, 8usize);
    let level = |lw: usize, lh: usize| FlatSamples::F16(vec![f16::from_f32(0.5); lw * lh]);
    let mut list: SmallVec<[AnyChannel<Levels<FlatSamples>>; 4]> = SmallVec::new();
    for n in ["B", "G", "R"] {
        let levels = if mip {
            Levels::Mip {
                rounding_mode: RoundingMode::Up,
                level_data: vec![
                    level(16, 8),
                    level(8, 4),
                    level(4, 2),
                    level(2, 1),
                    level(1, 1),
                ],
            }
        } else {
            let mut maps = Vec::new();
            for ly in [8, 4, 2, 1] {
                for lx in [16, 8, 4, 2, 1] {
                    maps.push(level(lx, ly));
                }
            }
            Levels::Rip {
                rounding_mode: RoundingMode::Down,
                level_data: RipMaps {
                    map_data: maps,
                    level_count: Vec2(5, 4),
                },
            }
        };
        list.push(AnyChannel::new(n, levels));
    }
    let enc = Encoding {
        compression: Compression::ZIP1,
        blocks: Blocks::Tiles(Vec2(4, 4)),
        line_order: LineOrder::Increasing,
    };
    let layer = Layer::new(
        (w, h),
        LayerAttributes::default(),
        enc,
        AnyChannels::sort(list),
    );
    exr::prelude::Image::from_layer(layer)
        .write()
        .to_file(path)
        .unwrap();
}

#[test]
fn mip_and_rip_maps_are_refused_as_textures() {
    let d = tmp();
    for (mip, word) in [(true, "MIPMAP_LEVELS"), (false, "RIPMAP_LEVELS")] {
        let p = d.path().join(format!("{word}.exr"));
        level_file(&p, mip);
        let err = io::read(&p, u64::MAX).expect_err("refused");
        assert!(matches!(err, Error::Unsupported(_)), "{err}");
        let msg = err.to_string();
        assert!(msg.contains(word) && msg.contains("texture"), "{msg}");
    }
}

// ---------------------------------------------------------------- damaged files

fn small_exr(path: &Path) -> Vec<u8> {
    exr::prelude::Image::from_layer(rgb_layer(8, 8, true, Compression::ZIP16, &[], 5))
        .write()
        .to_file(path)
        .unwrap();
    fs::read(path).unwrap()
}

#[test]
fn damaged_exr_files_get_plain_messages() {
    let d = tmp();
    let p = d.path().join("x.exr");
    fs::write(&p, b"this is not an image at all").unwrap();
    let msg = io::read(&p, u64::MAX).unwrap_err().to_string();
    assert!(msg.contains("not an OpenEXR file"), "{msg}");

    let mut empty = exr_header(3, 3, (5, 0, 2, 9));
    empty.extend([0u8; 8]);
    fs::write(&p, &empty).unwrap();
    let msg = io::read(&p, u64::MAX).unwrap_err().to_string();
    assert!(msg.contains("the image is empty (data window"), "{msg}");

    for (code, name) in [(12u8, "code 12"), (10, "HTJ2K256"), (11, "HTJ2K32")] {
        let mut f = exr_header(3, code, (0, 0, 7, 7));
        f.extend([0u8; 64]);
        fs::write(&p, &f).unwrap();
        let err = io::read(&p, u64::MAX).unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, Error::Unsupported(_)), "{msg}");
        assert!(msg.contains("compression") && msg.contains(name), "{msg}");
    }

    let good = small_exr(&p);
    for cut in [5, 30, good.len() / 2, good.len() - 3] {
        fs::write(&p, &good[..cut]).unwrap();
        let err = io::read(&p, u64::MAX).expect_err("truncated file read");
        let msg = err.to_string();
        assert!(matches!(err, Error::Decode(_)), "cut {cut}: {msg}");
        assert!(
            msg.contains("truncated") || msg.contains("damaged"),
            "cut {cut}: {msg}"
        );
    }
    let mut garbage = good.clone();
    let n = garbage.len();
    let mut rng = Rng(1);
    for b in &mut garbage[n - 200..] {
        *b = rng.below(256) as u8;
    }
    fs::write(&p, &garbage).unwrap();
    if let Err(err) = io::read(&p, u64::MAX) {
        let msg = err.to_string();
        assert!(
            msg.contains("truncated") || msg.contains("damaged") || msg.contains("unsupported"),
            "{msg}"
        );
    }
}

// ------------------------------------------------------ files that are not regular files

#[test]
fn a_fifo_input_is_refused_without_blocking() {
    use std::os::unix::fs::OpenOptionsExt;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    let d = tmp();
    let p = d.path().join("pipe.exr");
    assert!(std::process::Command::new("mkfifo")
        .arg(&p)
        .status()
        .unwrap()
        .success());
    // Should the reader open the FIFO, a writer opens and closes it, so that the test
    // fails instead of hanging.
    let done = Arc::new(AtomicBool::new(false));
    let writer = {
        let (p, done) = (p.clone(), done.clone());
        std::thread::spawn(move || {
            while !done.load(Ordering::SeqCst) {
                let w = fs::OpenOptions::new()
                    .write(true)
                    .custom_flags(0o4000) // O_NONBLOCK: fails while nobody reads
                    .open(&p);
                if w.is_ok() {
                    return;
                }
                std::thread::sleep(std::time::Duration::from_millis(5));
            }
        })
    };
    let r = io::read(&p, u64::MAX);
    done.store(true, Ordering::SeqCst);
    writer.join().unwrap();
    let msg = r.expect_err("a FIFO was read").to_string();
    assert!(msg.contains("not a regular file"), "{msg}");
}

#[test]
fn folders_as_input_or_output_get_clear_messages() {
    let d = tmp();
    let dir = d.path().join("frames.exr");
    fs::create_dir(&dir).unwrap();
    let msg = io::read(&dir, u64::MAX).unwrap_err().to_string();
    assert!(msg.contains("folder"), "{msg}");
    let img = awam::Image::new(2, 2, vec![vec![1.0; 4]], None, awam::Transfer::Linear).unwrap();
    let msg = io::write(&dir, &img, None).unwrap_err().to_string();
    assert!(msg.contains("is a folder"), "{msg}");
    assert!(dir.is_dir());
    let slash = d.path().join("out/");
    let msg = io::write(&slash, &img, None).unwrap_err().to_string();
    assert!(msg.contains("is a folder, not an image file name"), "{msg}");
    fs::create_dir(d.path().join("out")).unwrap();
    let msg = io::write(&slash, &img, None).unwrap_err().to_string();
    assert!(msg.contains("is a folder"), "{msg}");
    let missing = d.path().join("nope").join("o.exr");
    let msg = io::write(&missing, &img, None).unwrap_err().to_string();
    assert!(msg.contains("does not exist"), "{msg}");
    let file = d.path().join("plain");
    fs::write(&file, b"x").unwrap();
    let msg = io::write(&file.join("o.png"), &img, None)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("is not a folder"), "{msg}");
}

#[test]
fn a_symlinked_output_is_written_through_and_kept() {
    let d = tmp();
    let real = d.path().join("real");
    fs::create_dir(&real).unwrap();
    let target = real.join("t.png");
    fs::write(&target, b"old").unwrap();
    fs::set_permissions(&target, fs::Permissions::from_mode(0o640)).unwrap();
    let link = d.path().join("l.png");
    std::os::unix::fs::symlink("real/t.png", &link).unwrap();
    let img = awam::Image::new(2, 2, vec![vec![0.5; 4]], None, awam::Transfer::Linear).unwrap();
    io::write(&link, &img, None).unwrap();
    assert!(fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());
    assert_eq!(fs::read_link(&link).unwrap(), Path::new("real/t.png"));
    assert_eq!(image::open(&target).unwrap().width(), 2);
    assert_eq!(
        fs::metadata(&target).unwrap().permissions().mode() & 0o777,
        0o640
    );
    // A dangling link: the target is created.
    let dangling = d.path().join("new.png");
    std::os::unix::fs::symlink("real/new.png", &dangling).unwrap();
    io::write(&dangling, &img, None).unwrap();
    assert!(real.join("new.png").is_file());
    assert!(fs::symlink_metadata(&dangling)
        .unwrap()
        .file_type()
        .is_symlink());
    // No temporary files left in either folder.
    for dir in [d.path(), real.as_path()] {
        for e in fs::read_dir(dir).unwrap() {
            let name = e.unwrap().file_name();
            assert!(!name.to_string_lossy().contains("awam-tmp"), "{name:?}");
        }
    }
}

#[test]
fn a_link_to_a_device_is_refused_and_stays_a_link() {
    let d = tmp();
    let link = d.path().join("full.png");
    std::os::unix::fs::symlink("/dev/full", &link).unwrap();
    let img = awam::Image::new(2, 2, vec![vec![0.5; 4]], None, awam::Transfer::Linear).unwrap();
    let msg = io::write(&link, &img, None).unwrap_err().to_string();
    assert!(msg.contains("not a regular file"), "{msg}");
    assert!(fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());
    assert_eq!(fs::read_dir(d.path()).unwrap().count(), 1);
}

#[test]
fn two_runs_of_the_binary_write_the_same_exr_bytes() {
    let d = tmp();
    let src = d.path().join("attrs.exr");
    let mut layer = rgb_layer(24, 16, true, Compression::ZIP16, &["albedo.R"], 8);
    for i in 0..12 {
        layer.attributes.other.insert(
            Text::from(format!("cycles.ViewLayer.k{i}").as_str()),
            AttributeValue::I32(i),
        );
    }
    exr::prelude::Image::from_layer(layer)
        .write()
        .to_file(&src)
        .unwrap();
    let mut outs = Vec::new();
    for i in 0..2 {
        let out = d.path().join(format!("run{i}.exr"));
        let status = std::process::Command::new(env!("CARGO_BIN_EXE_awam"))
            .arg("denoise")
            .arg(&src)
            .arg("-o")
            .arg(&out)
            .arg("--quiet")
            .status()
            .unwrap();
        assert!(status.success());
        outs.push(fs::read(&out).unwrap());
    }
    assert!(outs[0] == outs[1], "two runs wrote different bytes");
}

/// Found by the exr_decode fuzz target: the exr crate reads an attribute with no type
/// name and writes a file it cannot read back. Such a header is refused as damaged.
#[test]
fn an_attribute_without_a_type_is_refused_as_damaged() {
    let d = tmp();
    let p = d.path().join("x.exr");
    let mut f = exr_header(3, 3, (0, 0, 7, 7));
    f.pop();
    f.extend(attr("scre", "", &[]));
    f.push(0);
    f.extend([0u8; 64]);
    fs::write(&p, &f).unwrap();
    let msg = io::read(&p, u64::MAX).unwrap_err().to_string();
    assert!(msg.contains("attribute 'scre' has no type"), "{msg}");
    // and a line order outside 0..=2
    let mut f = exr_header(3, 3, (0, 0, 7, 7));
    let at = f.windows(10).position(|w| w == b"lineOrder\0").unwrap();
    let value = at + b"lineOrder\0lineOrder\0".len() + 4;
    f[value] = 43;
    f.extend([0u8; 64]);
    fs::write(&p, &f).unwrap();
    let msg = io::read(&p, u64::MAX).unwrap_err().to_string();
    assert!(msg.contains("line order 43"), "{msg}");
}

/// Found by the exr_decode fuzz target: the exr crate writes the tiles of a random-order
/// (RANDOM_Y) layer as they finish compressing, so two writes differed; awam writes them
/// in order.
#[test]
fn a_random_order_tiled_file_is_written_the_same_every_time() {
    let d = tmp();
    let src = d.path().join("random.exr");
    let mut layer = rgb_layer(64, 48, true, Compression::ZIP1, &["Z"], 9);
    layer.encoding = Encoding {
        compression: Compression::ZIP1,
        blocks: Blocks::Tiles(Vec2(4, 4)),
        line_order: LineOrder::Unspecified,
    };
    exr::prelude::Image::from_layer(layer)
        .write()
        .to_file(&src)
        .unwrap();
    let mut outs = Vec::new();
    for i in 0..6 {
        let out = d.path().join(format!("o{i}.exr"));
        let mut decoded = io::read(&src, u64::MAX).unwrap();
        let image = decoded.image.clone();
        io::write(&out, &image, Some(&mut decoded.source)).unwrap();
        outs.push(fs::read(&out).unwrap());
    }
    assert!(outs.windows(2).all(|w| w[0] == w[1]));
}

/// Writes `layers` as one file (several parts when more than one, each named).
fn parts_file(path: &Path, mut layers: Vec<Layer<AnyChannels<FlatSamples>>>) {
    let size = layers[0].size;
    if layers.len() > 1 {
        for (i, l) in layers.iter_mut().enumerate() {
            l.attributes.layer_name = Some(Text::from(format!("part{i}").as_str()));
        }
    }
    let layers: Layers<AnyChannels<FlatSamples>> = layers.into_iter().collect();
    exr::prelude::Image::from_layers(
        ImageAttributes::new(IntegerBounds::from_dimensions(size)),
        layers,
    )
    .write()
    .to_file(path)
    .unwrap();
}

#[test]
fn channels_not_decoded_or_let_go_are_written_and_read_back_from_the_blocks_the_same() {
    let d = tmp();
    let with = |mut l: Layer<AnyChannels<FlatSamples>>, blocks: Blocks, order: LineOrder| {
        l.encoding.blocks = blocks;
        l.encoding.line_order = order;
        l
    };
    let scan = Blocks::ScanLines;
    let tiles = Blocks::Tiles(Vec2(16, 8));
    let (down, any) = (LineOrder::Decreasing, LineOrder::Unspecified);
    // an integer channel beside the beauty
    let mut ids = rgb_layer(37, 29, true, Compression::ZIP16, &["A", "Z"], 5);
    ids.channel_data.list.push(AnyChannel::new(
        "id",
        FlatSamples::U32((0..37 * 29).map(|i| i * 7919).collect()),
    ));
    ids.channel_data = AnyChannels::sort(ids.channel_data.list);
    let cases: Vec<(&str, Vec<Layer<AnyChannels<FlatSamples>>>)> = vec![
        (
            "zip, two parts",
            vec![
                rgb_layer(
                    37,
                    29,
                    true,
                    Compression::ZIP16,
                    &["A", "albedo.R", "albedo.G", "albedo.B", "Z"],
                    1,
                ),
                rgb_layer(
                    37,
                    29,
                    false,
                    Compression::RLE,
                    &["normal.X", "normal.Y", "normal.Z"],
                    2,
                ),
            ],
        ),
        (
            "piz, float",
            vec![rgb_layer(37, 29, false, Compression::PIZ, &["Z"], 3)],
        ),
        (
            "zips, decreasing",
            vec![with(
                rgb_layer(37, 29, true, Compression::ZIP1, &["Z"], 4),
                scan,
                down,
            )],
        ),
        (
            "tiles in random order",
            vec![with(
                rgb_layer(
                    37,
                    29,
                    true,
                    Compression::ZIP16,
                    &["Z", "normal.X", "normal.Y", "normal.Z"],
                    6,
                ),
                tiles,
                any,
            )],
        ),
        ("an integer channel", vec![ids]),
        // a lossy part is rewritten losslessly from its samples; the other from its blocks
        (
            "lossy beauty, zip part",
            vec![
                rgb_layer(37, 29, true, Compression::DWAA(None), &["Z"], 7),
                rgb_layer(37, 29, true, Compression::ZIP16, &["albedo.R"], 8),
            ],
        ),
        (
            "uncompressed",
            vec![rgb_layer(
                37,
                29,
                true,
                Compression::Uncompressed,
                &["Z"],
                9,
            )],
        ),
    ];
    let mut files: Vec<(String, std::path::PathBuf)> = Vec::new();
    for (i, (what, layers)) in cases.into_iter().enumerate() {
        let p = d.path().join(format!("in{i}.exr"));
        parts_file(&p, layers);
        files.push((what.to_string(), p));
    }
    // and renders: Blender's, with Cryptomatte and its passes, and Mitsuba's
    for (scene, name) in [
        ("room", "room_0008spp.exr"),
        ("cornell", "cornell_0016spp.exr"),
    ] {
        files.push((name.to_string(), common::fixture(scene, name)));
    }
    let limits = Limits::new(io::DEFAULT_MAX_PIXELS, u64::MAX);
    // the generated normals are random, not unit vectors
    let spec = io::PassSpec {
        normal_range: io::NormalRange::Signed,
        ..io::PassSpec::AUTO
    };
    // the normal group read as an albedo too: two passes sharing their channels
    let shared = io::PassSpec {
        albedo: io::PassSource::Group("normal".into()),
        ..spec.clone()
    };
    let no_normal = io::PassSpec {
        normal: io::PassSource::Off,
        ..spec.clone()
    };
    for (what, src) in &files {
        // read whole (`read_for` None), or with only the channels of `decode`'s passes
        // decoded; `release` lets the other channels go before the passes are read
        let write = |decode: Option<&io::PassSpec>, release: bool, passes: &io::PassSpec| {
            let mut decoded = match decode {
                None => io::read(src, u64::MAX).unwrap(),
                Some(decode) => io::read_for(src, &limits, None, decode).unwrap(),
            };
            // the beauty changed, as a filter changes it
            let mut image = decoded.image.clone();
            image
                .color
                .iter_mut()
                .flatten()
                .for_each(|v| *v = 0.5 * *v + 0.25);
            if release {
                decoded.source.release();
            }
            // the passes are read from the blocks where their channels were let go or
            // never decoded
            let passes = io::read_passes(&decoded, passes, &limits).unwrap();
            decoded.source.release();
            let out = d.path().join("out.exr");
            io::write(&out, &image, Some(&mut decoded.source)).unwrap();
            (fs::read(&out).unwrap(), passes)
        };
        let (whole, whole_passes) = write(None, false, &spec);
        let ways = [
            ("let go after reading", None, true),
            ("passes decoded", Some(&spec), false),
            ("no pass decoded", Some(&io::PassSpec::NONE), false),
            ("the normal from the blocks", Some(&no_normal), false),
        ];
        for (how, decode, release) in ways {
            let (bytes, passes) = write(decode, release, &spec);
            assert!(bytes == whole, "{what}, {how}: the bytes differ");
            assert!(passes == whole_passes, "{what}, {how}: the passes differ");
        }
        // the cases with passes have them
        if what.contains("parts") || what.contains("tiles") || what.contains("room") {
            assert!(whole_passes.guides.normal.is_some(), "{what}: no normal");
            assert!(whole_passes.depth.is_some(), "{what}: no depth");
        }
        if what.contains("parts") || what.contains("tiles") {
            let (_, expected) = write(None, false, &shared);
            for decode in [&shared, &io::PassSpec::NONE] {
                let (bytes, passes) = write(Some(decode), false, &shared);
                assert!(bytes == whole, "{what}, shared channels: the bytes differ");
                assert!(
                    passes == expected,
                    "{what}, shared channels: the passes differ"
                );
            }
            let guides = &expected.guides;
            assert_eq!(
                guides.albedo, guides.normal,
                "{what}: not the same channels"
            );
        }
    }
}
