//! Writes the hand-made seeds of the fuzz corpus: `cargo run --example make_seeds` in fuzz/
//! (then `cargo +nightly fuzz cmin <target>` keeps those that add coverage; see README.md).
//!
//! EXR: tiny files of every compression the exr crate writes, half and float, RGB, RGBA,
//! Y and Y+A, an extra layer, custom attributes, a shifted data window, tiles with mip and
//! rip levels, several parts, and a crop of a fixture. PNG: every colour type and bit depth
//! the format has (palette with transparency, 1/2/4-bit gray included), interlaced too, and
//! a crop of a fixture. denoise and batch_plan: byte strings in their checks' layouts
//! (tests/fuzz_checks/mod.rs).

use exr::math::RoundingMode;
use exr::meta::{mip_map_levels, rip_map_indices, rip_map_levels};
use exr::prelude::*;
use std::fs;
use std::path::{Path, PathBuf};

fn dir(target: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("corpus")
        .join(target);
    fs::create_dir_all(&d).unwrap();
    d
}

/// SplitMix64, so the seeds are the same on every run.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn unit(&mut self) -> f32 {
        (self.next() >> 40) as f32 / (1u64 << 24) as f32
    }
}

fn plane(rng: &mut Rng, n: usize, half: bool) -> FlatSamples {
    let v: Vec<f32> = (0..n).map(|_| rng.unit() * 4.0).collect();
    if half {
        FlatSamples::F16(v.into_iter().map(f16::from_f32).collect())
    } else {
        FlatSamples::F32(v)
    }
}

fn layer(
    rng: &mut Rng,
    (w, h): (usize, usize),
    names: &[&str],
    half: bool,
    encoding: Encoding,
) -> Layer<AnyChannels<FlatSamples>> {
    let mut list: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
    for name in names {
        list.push(AnyChannel::new(*name, plane(rng, w * h, half)));
    }
    Layer::new(
        (w, h),
        LayerAttributes::default(),
        encoding,
        AnyChannels::sort(list),
    )
}

fn scan(compression: Compression) -> Encoding {
    Encoding {
        compression,
        blocks: Blocks::ScanLines,
        line_order: LineOrder::Increasing,
    }
}

fn save(layers: Vec<Layer<AnyChannels<FlatSamples>>>, path: PathBuf) {
    let (w, h) = layers[0].size.into();
    let mut list: Layers<AnyChannels<FlatSamples>> = SmallVec::new();
    list.extend(layers);
    let img = Image::from_layers(
        ImageAttributes::new(IntegerBounds::from_dimensions((w, h))),
        list,
    );
    img.write()
        .to_file(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
}

fn exr_seeds() {
    let d = dir("exr_decode");
    let mut rng = Rng(1);
    let compressions = [
        ("none", Compression::Uncompressed),
        ("rle", Compression::RLE),
        ("zip1", Compression::ZIP1),
        ("zip16", Compression::ZIP16),
        ("piz", Compression::PIZ),
        ("pxr24", Compression::PXR24),
        ("b44", Compression::B44),
        ("b44a", Compression::B44A),
        ("dwaa", Compression::DWAA(None)),
        ("dwab", Compression::DWAB(None)),
    ];
    for (i, (name, c)) in compressions.into_iter().enumerate() {
        for half in [true, false] {
            let ty = if half { "half" } else { "float" };
            let names: &[&str] = if i % 2 == 0 {
                &["R", "G", "B"]
            } else {
                &["R", "G", "B", "A"]
            };
            let l = layer(&mut rng, (5, 3), names, half, scan(c));
            save(vec![l], d.join(format!("{name}-{ty}.exr")));
        }
    }
    let l = layer(&mut rng, (4, 4), &["Y"], true, scan(Compression::ZIP1));
    save(vec![l], d.join("gray.exr"));
    let l = layer(&mut rng, (4, 2), &["Y", "A"], false, scan(Compression::RLE));
    save(vec![l], d.join("gray-alpha.exr"));
    // beauty with depth, and an extra named layer with a custom attribute
    let mut beauty = layer(
        &mut rng,
        (3, 3),
        &["R", "G", "B", "Z"],
        true,
        scan(Compression::ZIP16),
    );
    beauty.attributes.layer_name = Some("beauty".into());
    beauty.attributes.other.insert(
        Text::from("renderTime"),
        AttributeValue::Text(Text::from("12.5 s")),
    );
    beauty
        .attributes
        .other
        .insert(Text::from("cycles.samples"), AttributeValue::I32(16));
    beauty.attributes.other.insert(
        Text::from("owner.note"),
        AttributeValue::Text(Text::from("fuzz seed")),
    );
    let mut aux = layer(
        &mut rng,
        (3, 3),
        &["albedo.R", "albedo.G", "albedo.B"],
        true,
        scan(Compression::PIZ),
    );
    aux.attributes.layer_name = Some("aux".into());
    save(vec![beauty, aux], d.join("layers-attributes.exr"));
    // a data window away from the origin
    let mut shifted = layer(
        &mut rng,
        (3, 2),
        &["R", "G", "B"],
        false,
        scan(Compression::Uncompressed),
    );
    shifted.attributes.layer_position = Vec2(-7, 5);
    save(vec![shifted], d.join("shifted-window.exr"));
    // tiles, with and without levels
    let tiles = Encoding {
        compression: Compression::ZIP1,
        blocks: Blocks::Tiles(Vec2(2, 2)),
        line_order: LineOrder::Increasing,
    };
    let l = layer(&mut rng, (5, 3), &["R", "G", "B"], true, tiles);
    save(vec![l], d.join("tiles.exr"));
    let size = Vec2(5, 3);
    for (name, rip, rounding_mode) in [
        ("mipmap", false, RoundingMode::Down),
        ("ripmap-up", true, RoundingMode::Up),
    ] {
        let levels = |v: f32| -> Levels<FlatSamples> {
            let flat = |s: Vec2<usize>| FlatSamples::F16(vec![f16::from_f32(v); s.area()]);
            if rip {
                Levels::Rip {
                    rounding_mode,
                    level_data: RipMaps {
                        map_data: rip_map_levels(rounding_mode, size)
                            .map(|(_, s)| flat(s))
                            .collect(),
                        level_count: rip_map_indices(rounding_mode, size)
                            .last()
                            .map(|i| i + Vec2(1, 1))
                            .unwrap(),
                    },
                }
            } else {
                Levels::Mip {
                    rounding_mode,
                    level_data: mip_map_levels(rounding_mode, size)
                        .map(|(_, s)| flat(s))
                        .collect(),
                }
            }
        };
        let mut list: SmallVec<[AnyChannel<Levels<FlatSamples>>; 4]> = SmallVec::new();
        for (n, v) in [("R", 0.25), ("G", 0.5), ("B", 1.0)] {
            list.push(AnyChannel::new(n, levels(v)));
        }
        let layer = Layer::new(
            size,
            LayerAttributes::default(),
            tiles,
            AnyChannels::sort(list),
        );
        Image::from_layer(layer)
            .write()
            .to_file(d.join(format!("{name}.exr")))
            .unwrap();
    }
    // a crop of a fixture, with its own header attributes
    let fixture =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/cornell/cornell_0016spp.exr");
    let mut img = exr::prelude::read_all_flat_layers_from_file(&fixture).unwrap();
    for l in img.layer_data.iter_mut() {
        let (w, _) = l.size.into();
        let (cw, ch) = (6usize, 4usize);
        for c in l.channel_data.list.iter_mut() {
            c.sample_data = match &c.sample_data {
                FlatSamples::F16(v) => FlatSamples::F16(
                    (0..ch)
                        .flat_map(|y| v[y * w..y * w + cw].to_vec())
                        .collect(),
                ),
                FlatSamples::F32(v) => FlatSamples::F32(
                    (0..ch)
                        .flat_map(|y| v[y * w..y * w + cw].to_vec())
                        .collect(),
                ),
                FlatSamples::U32(v) => FlatSamples::U32(
                    (0..ch)
                        .flat_map(|y| v[y * w..y * w + cw].to_vec())
                        .collect(),
                ),
            };
        }
        l.size = Vec2(cw, ch);
    }
    img.attributes.display_window = IntegerBounds::from_dimensions((6, 4));
    img.write().to_file(d.join("cornell-crop.exr")).unwrap();
}

fn png(
    path: PathBuf,
    (w, h): (u32, u32),
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
    setup: impl FnOnce(&mut png::Encoder<'_, &mut Vec<u8>>),
) {
    let mut out = Vec::new();
    {
        let mut e = png::Encoder::new(&mut out, w, h);
        e.set_color(color);
        e.set_depth(depth);
        setup(&mut e);
        let mut wr = e.write_header().unwrap();
        wr.write_image_data(data).unwrap();
    }
    fs::write(path, out).unwrap();
}

fn png_seeds() {
    use png::{BitDepth as B, ColorType as C};
    let d = dir("png_decode");
    let mut rng = Rng(2);
    let (w, h) = (3u32, 2u32);
    let mut bytes = |n: usize| -> Vec<u8> { (0..n).map(|_| rng.next() as u8).collect() };
    for (name, color, depth, per_pixel) in [
        ("gray8", C::Grayscale, B::Eight, 1),
        ("gray-alpha8", C::GrayscaleAlpha, B::Eight, 2),
        ("rgb8", C::Rgb, B::Eight, 3),
        ("rgba8", C::Rgba, B::Eight, 4),
        ("gray16", C::Grayscale, B::Sixteen, 2),
        ("gray-alpha16", C::GrayscaleAlpha, B::Sixteen, 4),
        ("rgb16", C::Rgb, B::Sixteen, 6),
        ("rgba16", C::Rgba, B::Sixteen, 8),
    ] {
        let data = bytes(per_pixel * (w * h) as usize);
        png(
            d.join(format!("{name}.png")),
            (w, h),
            color,
            depth,
            &data,
            |_| {},
        );
    }
    // low bit depths: rows are packed into whole bytes
    for (name, depth, row) in [
        ("gray1", B::One, 1),
        ("gray2", B::Two, 1),
        ("gray4", B::Four, 2),
    ] {
        let data = bytes(row * h as usize);
        png(
            d.join(format!("{name}.png")),
            (w, h),
            C::Grayscale,
            depth,
            &data,
            |_| {},
        );
    }
    // palette with transparency, and gray with a transparent colour
    png(
        d.join("palette-trns.png"),
        (w, h),
        C::Indexed,
        B::Eight,
        &[0, 1, 2, 2, 1, 0],
        |e| {
            e.set_palette(vec![255, 0, 0, 0, 255, 0, 0, 0, 255]);
            e.set_trns(vec![255, 128, 0]);
        },
    );
    png(
        d.join("gray-trns.png"),
        (w, h),
        C::Grayscale,
        B::Eight,
        &[0, 7, 9, 7, 0, 255],
        |e| {
            e.set_trns(vec![0, 7]);
        },
    );
    png(
        d.join("rgb8-gamma.png"),
        (w, h),
        C::Rgb,
        B::Eight,
        &bytes(18),
        |e| {
            e.set_source_gamma(png::ScaledFloat::new(0.45455));
            e.add_text_chunk("Software".into(), "fuzz seed".into())
                .unwrap();
        },
    );
    // a crop of a fixture
    let fixture =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/cornell/cornell_0016spp.png");
    let decoded = awam::io::read(&fixture, u64::MAX).unwrap();
    let img = &decoded.image;
    let (cw, ch) = (8usize, 6usize);
    let mut data = Vec::new();
    for y in 0..ch {
        for x in 0..cw {
            for p in &img.color {
                data.push(p[y * img.width + x] as u8);
            }
        }
    }
    png(
        d.join("cornell-crop.png"),
        (cw as u32, ch as u32),
        C::Rgb,
        B::Eight,
        &data,
        |_| {},
    );
}

fn denoise_seeds() {
    let d = dir("denoise");
    let mut rng = Rng(3);
    // method byte, then one tag byte per parameter (0 keeps the preset's value), then
    // width, height, flags (bit 0 RGB, 1 alpha, 2 0-255, bits 3-4 sample encoding), samples
    let params = [9usize, 9, 1, 1, 3, 3];
    for method in 0..6u8 {
        for (k, flags) in [0u8, 0b0_0111, 0b1_0101, 0b1_1011].into_iter().enumerate() {
            let mut s = vec![method];
            s.extend(std::iter::repeat_n(0u8, params[usize::from(method)]));
            let (w, h) = (3 + 4 * k as u8, 2 + 5 * k as u8);
            s.extend([w - 1, h - 1, flags]);
            let n = usize::from(w) * usize::from(h) * 4;
            s.extend((0..n).map(|_| rng.next() as u8));
            fs::write(d.join(format!("method{method}-{k}.bin")), s).unwrap();
        }
    }
    // AWAM paper preset with a small window and a low threshold, linear RGB of raw floats
    let mut s = vec![1u8, 0, 2, 3, 2, 8, 0, 0, 0, 0, 0, 0, 9, 9, 0b0_0001];
    s.extend((0..100 * 4 * 3).map(|_| rng.next() as u8));
    fs::write(d.join("paper-raw.bin"), s).unwrap();
}

fn batch_seeds() {
    let d = dir("batch_plan");
    // flags \0 frames \0 template \0 out-dir \0 inputs (NUL-separated)
    let seeds: [(&str, &[u8]); 12] = [
        ("frames-hash", b"\x01\x001-5\x00\x00\x00shot.####.exr"),
        (
            "frames-printf",
            b"\x03\x001001-1010x2,7\x00{dir}/{stem}_dn.{ext}\x00\x00shot.%04d.exr",
        ),
        ("frames-negative", b"\x01\x00-2-1,-5\x00\x00\x00f_%d.png"),
        ("found-hash", b"\x00\x00\x00\x00\x00shot.####.exr"),
        ("wildcard", b"\x00\x00\x00\x00\x00*.exr"),
        (
            "wildcard-set",
            b"\x00\x00\x00\x00\x00sub/[a-c].exr\x00[!a]*.png\x00?.exr",
        ),
        (
            "template-frame",
            b"\x02\x00\x00out/f{frame}.{ext}\x00\x00shot.####.exr",
        ),
        ("out-dir-field", b"\x04\x00\x00\x00dn\x00"),
        (
            "out-dir-named",
            b"\x0a\x00\x00{name}\x00\x00a.exr\x00link.exr",
        ),
        (
            "out-dir-inside",
            b"\x0e\x00\x00{stem}.png\x00\x00sub\x00b.png",
        ),
        (
            "unknown-placeholder",
            b"\x02\x00\x00{nope}.exr\x00\x00a.exr",
        ),
        ("frames-plain", b"\x01\x007\x00\x00\x00a.exr"),
    ];
    for (name, bytes) in seeds {
        fs::write(d.join(format!("{name}.bin")), bytes).unwrap();
    }
}

fn main() {
    exr_seeds();
    png_seeds();
    denoise_seeds();
    batch_seeds();
}
