//! `io::footprint` bounds what reading a file and writing it back really allocates, measured
//! with a counting allocator (a process of its own, one test, so nothing else allocates).

mod common;
use awam::io;
use common::Rng;
use exr::prelude::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

static CURRENT: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            let now = CURRENT.fetch_add(layout.size(), Ordering::SeqCst) + layout.size();
            PEAK.fetch_max(now, Ordering::SeqCst);
        }
        p
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        CURRENT.fetch_sub(layout.size(), Ordering::SeqCst);
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Bytes allocated at the peak of reading `path` (whole, or for the passes of `decode`,
/// [`io::read_for`]) and writing it back, above what was allocated before.
fn measured_peak(path: &Path, out: &Path, decode: Option<&io::PassSpec>) -> u64 {
    let base = CURRENT.load(Ordering::SeqCst);
    PEAK.store(base, Ordering::SeqCst);
    let mut decoded = match decode {
        None => io::read(path, u64::MAX).unwrap(),
        Some(spec) => io::read_for(path, &io::Limits::new(u64::MAX, u64::MAX), None, spec).unwrap(),
    };
    io::write(out, &decoded.image.clone(), Some(&mut decoded.source)).unwrap();
    drop(decoded);
    (PEAK.load(Ordering::SeqCst) - base) as u64
}

fn exr(path: &Path, w: usize, h: usize, half: bool, extra: &[&str], comp: Compression) {
    let mut rng = Rng(5);
    let mut list: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
    for name in ["R", "G", "B", "A"].iter().chain(extra) {
        let v: Vec<f32> = (0..w * h).map(|_| rng.unit() as f32).collect();
        let s = if half {
            FlatSamples::F16(v.into_iter().map(f16::from_f32).collect())
        } else {
            FlatSamples::F32(v)
        };
        list.push(AnyChannel::new(*name, s));
    }
    let enc = Encoding {
        compression: comp,
        blocks: Blocks::ScanLines,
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
fn the_footprint_bounds_the_real_peak_of_read_and_write() {
    let d = tempfile::tempdir().unwrap();
    let mut files = Vec::new();
    let p = d.path().join("half.exr");
    exr(
        &p,
        640,
        360,
        true,
        &["albedo.R", "albedo.G", "albedo.B", "Z", "crypto.R"],
        Compression::ZIP16,
    );
    files.push(p);
    let p = d.path().join("float.exr");
    exr(&p, 500, 300, false, &["N.X", "N.Y"], Compression::PIZ);
    files.push(p);
    let p = d.path().join("dwa.exr");
    exr(&p, 400, 256, true, &["albedo.R"], Compression::DWAB(None));
    files.push(p);
    let mut rng = Rng(2);
    let p = d.path().join("rgba8.png");
    let bytes: Vec<u8> = (0..600 * 400 * 4).map(|_| rng.below(256) as u8).collect();
    image::RgbaImage::from_raw(600, 400, bytes)
        .unwrap()
        .save(&p)
        .unwrap();
    files.push(p);
    let p = d.path().join("rgb16.png");
    let wide: Vec<u16> = (0..500 * 300 * 3).map(|_| rng.next_u64() as u16).collect();
    image::ImageBuffer::<image::Rgb<u16>, _>::from_raw(500, 300, wide)
        .unwrap()
        .save(&p)
        .unwrap();
    files.push(p);
    for f in &files {
        let ways = [
            ("whole", None),
            ("for no pass", Some(&io::PassSpec::NONE)),
            ("for the passes", Some(&io::PassSpec::AUTO)),
        ];
        for (how, decode) in ways {
            let fp = match decode {
                None => io::footprint(f).unwrap(),
                Some(spec) => io::footprint_for(f, None, spec).unwrap(),
            };
            let out = d
                .path()
                .join(format!("out-{}", f.file_name().unwrap().to_string_lossy()));
            // The image clone in `measured_peak` is the caller's, not the footprint's.
            let clone =
                (fp.width * fp.height * (fp.color_channels + usize::from(fp.has_alpha)) * 4) as u64;
            let peak = measured_peak(f, &out, decode) - clone;
            eprintln!(
                "{} {how}: footprint {} bytes, measured peak {} bytes ({:.2}x)",
                f.display(),
                fp.decoded_bytes,
                peak,
                fp.decoded_bytes as f64 / peak as f64
            );
            assert!(
                peak <= fp.decoded_bytes,
                "{} {how}: measured {peak} > footprint {}",
                f.display(),
                fp.decoded_bytes
            );
        }
    }
    // of the half-float ZIP frame, whose blocks are kept, reading for the passes decodes
    // all but the Cryptomatte channel, and for no pass the beauty alone
    let half = d.path().join("half.exr");
    let whole = io::footprint(&half).unwrap().decoded_bytes;
    let passes = io::footprint_for(&half, None, &io::PassSpec::AUTO)
        .unwrap()
        .decoded_bytes;
    let beauty = io::footprint_for(&half, None, &io::PassSpec::NONE)
        .unwrap()
        .decoded_bytes;
    let plane = 640 * 360 * 2;
    assert_eq!(whole - passes, plane as u64, "crypto.R");
    assert_eq!(passes - beauty, 4 * plane as u64, "albedo and Z");
}
