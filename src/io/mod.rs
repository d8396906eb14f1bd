//! File formats, at the edge: PNG and OpenEXR to and from the internal [`Image`].
//!
//! The format comes from the file name's extension; the content must agree (PNG bytes in a
//! `.exr` file are refused, not guessed at). Every write goes through [`atomic`], so a
//! failed or interrupted run never leaves a half-written or damaged file; a symbolic link
//! at the output is written through to its target and kept. Only regular files are read or
//! replaced (a FIFO, device or folder is refused before it is opened).
//!
//! Memory: [`footprint`] tells from a file's header alone what reading it and writing it
//! back takes (every channel of every EXR part, the float planes, the write's buffers), and
//! [`read_with`] refuses a file above [`Limits::max_bytes`] before decoding any pixel.
//!
//! EXR output is byte-identical from run to run (header attributes are written in name
//! order). Its blocks are decompressed and compressed on the current rayon pool, in order
//! (the `blocks` module), ZIP by libdeflate (the `zip` module). A layer whose input
//! compression is lossy (DWAA, DWAB, B44, B44A, PXR24 on float) is written as ZIP, so its
//! untouched channels come back exactly as decoded
//! ([`lossless_substitutions`]). Mip- and rip-mapped tiles (textures) and compressions the
//! exr crate cannot decode (HTJ2K, ZSTD) are refused as unsupported.
//!
//! PNG ↔ EXR: PNG holds sRGB-encoded values, EXR linear ones. Reading a PNG gives values on
//! the 0–255 scale; writing it to EXR applies the sRGB decoding curve (alpha is only
//! divided by 255). Writing linear values to PNG clamps them to 0–1 and applies the sRGB
//! encoding curve; values above 1 are lost, as in any display conversion.

pub mod atomic;
mod blocks;
pub mod exr;
pub mod layers;
pub mod passes;
pub mod png;
mod zip;

pub use passes::{read_passes, NormalRange, PassKind, PassSource, PassSpec, PassUse, Passes};

use crate::error::{Error, Result};
use crate::image::Image;
use std::fs::File;
use std::io::Read;
use std::path::Path;

/// The buffer every file is read (EXR) and written through. The exr crate reads and writes
/// a block's line number and size, then its bytes, as separate calls; with std's 8 KiB
/// buffers every block larger than that took two system calls each way (an uncompressed
/// 1920×1080 float RGB EXR, 22.5 KiB a line: 4320 calls, and its write, flush to disk
/// included, about twice as long as with this buffer).
pub(crate) const BUFFER: usize = 1 << 20;

/// A supported file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// PNG, 8 or 16 bits per sample.
    Png,
    /// OpenEXR.
    Exr,
}

impl Format {
    /// The format a file name asks for, from its extension (case-insensitive).
    pub fn from_path(path: &Path) -> Result<Format> {
        if path.as_os_str().as_encoded_bytes().ends_with(b"/") || path.is_dir() {
            return Err(Error::InvalidParameter(format!(
                "{} is a folder, not an image file name",
                path.display()
            )));
        }
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("png") => Ok(Format::Png),
            Some("exr") => Ok(Format::Exr),
            Some(other) => Err(Error::InvalidParameter(format!(
                "unsupported file extension '.{other}' in {} (awam reads and writes .png and .exr)",
                path.display()
            ))),
            None => Err(Error::InvalidParameter(format!(
                "{} has no file extension (awam reads and writes .png and .exr)",
                path.display()
            ))),
        }
    }

    /// The format of a file's first bytes, if it is one awam knows.
    pub fn sniff(head: &[u8]) -> Option<Format> {
        if head.starts_with(b"\x89PNG\r\n\x1a\n") {
            Some(Format::Png)
        } else if head.starts_with(&[0x76, 0x2f, 0x31, 0x01]) {
            Some(Format::Exr)
        } else {
            None
        }
    }

    /// The format's name, for messages.
    pub fn name(self) -> &'static str {
        match self {
            Format::Png => "PNG",
            Format::Exr => "OpenEXR",
        }
    }
}

/// What an input file was, so that its output can be written the same way.
#[derive(Clone, Debug)]
pub enum Source {
    /// A PNG of this bit depth (8 or 16).
    Png {
        /// 8 or 16.
        bit_depth: u8,
    },
    /// An EXR, with its other layers, channels, attributes, sample types and compression.
    Exr(Box<exr::ExrSource>),
}

impl Source {
    /// For an EXR, lets the decoded samples of the channels other than the beauty's go
    /// where their compressed blocks were kept ([`exr::ExrSource::release`]); [`write()`]
    /// writes the same bytes. Nothing for a PNG.
    pub fn release(&mut self) {
        if let Source::Exr(s) = self {
            s.release();
        }
    }
}

/// An image read from a file, with what the file was.
#[derive(Clone, Debug)]
pub struct Decoded {
    /// The beauty image, as the algorithm sees it.
    pub image: Image,
    /// Everything else the file held, for [`write()`] to write back.
    pub source: Source,
}

/// Default for `--max-pixels`: a 16K square frame (16384 × 16384).
pub const DEFAULT_MAX_PIXELS: u64 = 16384 * 16384;

/// Limits on what reading a file may take, checked from its header before any pixel is
/// decoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    /// Most pixels an image (or all parts of an EXR together) may have.
    pub max_pixels: u64,
    /// Most bytes reading the file and writing it back may take ([`Footprint`]).
    pub max_bytes: u64,
}

impl Limits {
    /// Limits of `max_pixels` pixels and `max_bytes` bytes.
    pub fn new(max_pixels: u64, max_bytes: u64) -> Limits {
        Limits {
            max_pixels,
            max_bytes,
        }
    }

    /// Refuses a need above `max_bytes`.
    pub(crate) fn check(&self, need: u64) -> Result<()> {
        if need > self.max_bytes {
            return Err(Error::NeedsMemory {
                need,
                limit: self.max_bytes,
            });
        }
        Ok(())
    }
}

/// What a file's header says about its beauty image and the memory it takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Footprint {
    /// Width of the beauty image.
    pub width: usize,
    /// Height of the beauty image.
    pub height: usize,
    /// 3 for RGB, 1 for gray.
    pub color_channels: usize,
    /// Whether the beauty image has alpha.
    pub has_alpha: bool,
    /// Peak bytes [`read`] holds for the file (for an EXR every channel of every part as
    /// stored, or with [`footprint_for`] those [`read_for`] decodes, and the compressed
    /// blocks it keeps, at most the file's size, for a PNG the decoded buffer, plus the
    /// float planes of the beauty image), plus what [`write()`] needs on top to write the
    /// same file back.
    pub decoded_bytes: u64,
    /// What [`read`] still holds once it is done: the beauty as float planes, and for an
    /// EXR every other channel it decoded as stored and the compressed blocks kept.
    pub held_bytes: u64,
    /// [`Footprint::held_bytes`] once the channels other than the beauty's are let go
    /// ([`Source::release`]): the beauty as float planes, the compressed blocks kept for
    /// those channels, and the channels of the parts that keep none, as stored.
    pub released_bytes: u64,
    /// What [`write()`] needs beyond the image it is given and what [`read`] still holds:
    /// the blocks (or stream) in flight, and for a PNG the image converted to its samples.
    pub write_bytes: u64,
}

/// What the process may still allocate: the kernel's `MemAvailable`, lowered by the
/// memory limit of the process's cgroup (v2 `memory.max` − `memory.current`, or v1
/// `memory.limit_in_bytes` − `memory.usage_in_bytes`, for its group and every group
/// above it). 4 GiB where none of these can be read.
pub fn available_memory() -> u64 {
    let mem = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|s| meminfo_available(&s));
    let cgroup = cgroup_available();
    match (mem, cgroup) {
        (Some(m), Some(c)) => m.min(c),
        (Some(m), None) => m,
        (None, Some(c)) => c,
        (None, None) => 4 << 30,
    }
}

fn meminfo_available(meminfo: &str) -> Option<u64> {
    let line = meminfo.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let mut it = line.split_whitespace().skip(1);
    let v: u64 = it.next()?.parse().ok()?;
    match it.next() {
        Some("kB") | None => Some(v.saturating_mul(1024)),
        _ => None,
    }
}

fn read_u64(path: &Path) -> Option<u64> {
    std::fs::read_to_string(path).ok()?.trim().parse().ok()
}

/// The least room left under any cgroup memory limit that applies to this process.
fn cgroup_available() -> Option<u64> {
    let groups = std::fs::read_to_string("/proc/self/cgroup").unwrap_or_default();
    let mut best: Option<u64> = None;
    let take = |best: &mut Option<u64>, limit: Option<u64>, used: Option<u64>| {
        // v2 says "max" (no number) for no limit, v1 a huge page-rounded number.
        if let (Some(l), Some(u)) = (limit, used) {
            if l < (1u64 << 62) {
                let room = l.saturating_sub(u);
                *best = Some(best.map_or(room, |b| b.min(room)));
            }
        }
    };
    let root = Path::new("/sys/fs/cgroup");
    for line in groups.lines() {
        let mut parts = line.splitn(3, ':');
        let (_, controllers, rel) = match (parts.next(), parts.next(), parts.next()) {
            (Some(a), Some(b), Some(c)) => (a, b, c),
            _ => continue,
        };
        let rel = rel.trim_start_matches('/');
        let (base, max_file, cur_file) = if controllers.is_empty() {
            // v2 alone at the root, or beside v1 under `unified` (hybrid hierarchy).
            let v2 = if root.join("cgroup.controllers").exists() {
                root.to_path_buf()
            } else {
                root.join("unified")
            };
            (v2, "memory.max", "memory.current")
        } else if controllers.split(',').any(|c| c == "memory") {
            (
                root.join("memory"),
                "memory.limit_in_bytes",
                "memory.usage_in_bytes",
            )
        } else {
            continue;
        };
        // The group and each group above it (inside a container only some are visible).
        let mut dir = base.join(rel);
        loop {
            take(
                &mut best,
                read_u64(&dir.join(max_file)),
                read_u64(&dir.join(cur_file)),
            );
            if dir == base || !dir.pop() {
                break;
            }
        }
    }
    if best.is_none() {
        // A container that shows its own group as the root.
        take(
            &mut best,
            read_u64(&root.join("memory.max")),
            read_u64(&root.join("memory.current")),
        );
    }
    best
}

/// Refuses what is not a regular file before it is opened (a FIFO would block forever).
fn check_regular(path: &Path) -> Result<()> {
    let meta = std::fs::metadata(path)?;
    if meta.is_dir() {
        return Err(Error::Io(std::io::Error::new(
            std::io::ErrorKind::IsADirectory,
            "it is a folder, not an image file",
        )));
    }
    if !meta.is_file() {
        return Err(Error::Io(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "not a regular file (a FIFO, device or socket); awam reads image files",
        )));
    }
    Ok(())
}

/// Checks that `path` is a regular file whose content is the format its name says.
pub(crate) fn check_input(path: &Path) -> Result<Format> {
    let want = Format::from_path(path)?;
    check_regular(path)?;
    let mut head = [0u8; 8];
    let mut f = File::open(path)?;
    let mut n = 0;
    while n < head.len() {
        let k = f.read(&mut head[n..])?;
        if k == 0 {
            break;
        }
        n += k;
    }
    if n == 0 {
        return Err(Error::Decode("the file is empty".into()));
    }
    match Format::sniff(&head[..n]) {
        None => Err(Error::Decode(format!(
            "not {} {} file (the content is not an image format awam knows)",
            if want == Format::Exr { "an" } else { "a" },
            want.name()
        ))),
        Some(g) if g != want => Err(Error::Decode(format!(
            "the name says {} but the content is {}: rename the file or convert it",
            want.name(),
            g.name()
        ))),
        Some(_) => Ok(want),
    }
}

/// Reads a PNG or EXR file, refusing images whose header declares more than `max_pixels`
/// pixels, or more memory than [`available_memory`], before any pixel is decoded.
pub fn read(path: &Path, max_pixels: u64) -> Result<Decoded> {
    read_with(path, &Limits::new(max_pixels, available_memory()))
}

/// Reads a PNG or EXR file, refusing before any pixel is decoded when its header declares
/// more than `limits.max_pixels` pixels ([`Error::TooLarge`]) or its [`Footprint`] is above
/// `limits.max_bytes` ([`Error::NeedsMemory`]).
pub fn read_with(path: &Path, limits: &Limits) -> Result<Decoded> {
    read_layer(path, limits, None)
}

/// [`read_with`], with the beauty of an EXR named by `layer`: a channel group (by its full
/// name or its last component) or a part ([`layers`]); `None` chooses it by the rules of
/// [`layers`]. A PNG has one layer; naming one is an error.
pub fn read_layer(path: &Path, limits: &Limits, layer: Option<&str>) -> Result<Decoded> {
    match check_input(path)? {
        Format::Png => {
            no_layer_in_png(layer)?;
            png::read_with(path, limits)
        }
        Format::Exr => exr::read_layer(path, limits, layer),
    }
}

/// [`read_layer`] for a frame whose render passes [`read_passes`] then reads with `spec`.
///
/// Where an EXR part's compressed blocks are kept (its compression is written back as it
/// was and is not `NONE`), only the beauty's channels and those of the passes `spec` finds
/// in the file are decoded: every other channel of that part is held as the file's
/// compressed blocks alone, which [`write()`] writes it back from (the same bytes) and
/// [`read_passes`] reads a pass from (one decompression of the part for all the passes
/// not decoded). Call [`Source::release`] once the passes are read to let their decoded
/// samples go too. [`footprint_for`] is what this takes.
pub fn read_for(
    path: &Path,
    limits: &Limits,
    layer: Option<&str>,
    spec: &PassSpec,
) -> Result<Decoded> {
    match check_input(path)? {
        Format::Png => {
            no_layer_in_png(layer)?;
            png::read_with(path, limits)
        }
        Format::Exr => exr::read_planned(path, limits, layer, exr::Decode::Passes(spec)),
    }
}

/// [`footprint_layer`] for [`read_for`] with `spec`.
pub fn footprint_for(path: &Path, layer: Option<&str>, spec: &PassSpec) -> Result<Footprint> {
    match check_input(path)? {
        Format::Png => {
            no_layer_in_png(layer)?;
            png::footprint(path)
        }
        Format::Exr => exr::footprint_planned(path, layer, exr::Decode::Passes(spec)),
    }
}

fn no_layer_in_png(layer: Option<&str>) -> Result<()> {
    match layer {
        Some(l) => Err(Error::Mismatch(format!(
            "--layer '{l}': a PNG has one layer and no channel groups"
        ))),
        None => Ok(()),
    }
}

/// The beauty image's size and layout, and the memory reading and writing back the file
/// takes, from its header alone.
pub fn footprint(path: &Path) -> Result<Footprint> {
    footprint_layer(path, None)
}

/// [`footprint`] with the beauty named by `layer` (see [`read_layer`]).
pub fn footprint_layer(path: &Path, layer: Option<&str>) -> Result<Footprint> {
    match check_input(path)? {
        Format::Png => {
            no_layer_in_png(layer)?;
            png::footprint(path)
        }
        Format::Exr => exr::footprint_layer(path, layer),
    }
}

/// One part of a file, for [`info`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PartInfo {
    /// The part's name, if it has one.
    pub name: Option<String>,
    /// Width of its data window.
    pub width: usize,
    /// Height of its data window.
    pub height: usize,
    /// Its compression (`ZIP`, `PIZ`, …; `PNG` for a PNG).
    pub compression: String,
    /// `scan lines`, `tiles 64x64`, or for a PNG its bit depth.
    pub blocks: String,
}

/// One channel group of a file, for [`info`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GroupInfo {
    /// Its name ([`layers::Group::name`]).
    pub name: String,
    /// Index of its part in [`FileInfo::parts`].
    pub part: usize,
    /// Its channels: the name after the group's prefix, and the sample type (`half`,
    /// `float`, `uint`, or `8-bit`/`16-bit` for a PNG).
    pub channels: Vec<(String, String)>,
}

/// What a file holds and what awam would make of it, from its header alone: `awam info`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FileInfo {
    /// The file's format.
    pub format: Format,
    /// Its parts (one for a single-part EXR and for a PNG).
    pub parts: Vec<PartInfo>,
    /// Its channel groups, in file order.
    pub groups: Vec<GroupInfo>,
    /// The beauty's group name, or why none can be chosen.
    pub beauty: std::result::Result<String, String>,
    /// The passes [`PassSource::Auto`] would read, with their group names (a channel's full
    /// name for one channel of a larger group, as a bare `Z`).
    pub passes: Vec<(PassKind, String)>,
    /// Groups named like a pass that [`PassSource::Auto`] finds no other group for, passed
    /// over because they lack its channels, with their group names.
    pub passed_over: Vec<(PassKind, String)>,
}

/// What `path` holds: its parts, channel groups with their sample types, the beauty
/// [`read_layer`] would choose with `layer`, and the passes [`PassSpec::AUTO`] would read.
pub fn info(path: &Path, layer: Option<&str>) -> Result<FileInfo> {
    match check_input(path)? {
        Format::Png => {
            let fp = png::footprint(path)?;
            let (names, bits) = png::layout(path)?;
            let bits = format!("{bits}-bit");
            Ok(FileInfo {
                format: Format::Png,
                parts: vec![PartInfo {
                    name: None,
                    width: fp.width,
                    height: fp.height,
                    compression: "PNG".into(),
                    blocks: bits.clone(),
                }],
                groups: vec![GroupInfo {
                    name: String::new(),
                    part: 0,
                    channels: names
                        .iter()
                        .map(|n| (n.to_string(), bits.clone()))
                        .collect(),
                }],
                beauty: no_layer_in_png(layer)
                    .map(|_| String::new())
                    .map_err(|e| e.to_string()),
                passes: Vec::new(),
                passed_over: Vec::new(),
            })
        }
        Format::Exr => {
            let meta = exr::header(path)?;
            let views = exr::part_views(&meta);
            let groups = layers::groups(&views);
            let beauty = layers::beauty(&views, &groups, layer);
            let b = beauty.as_ref().ok().map(|b| b.group);
            let mut passes = Vec::new();
            let mut passed_over = Vec::new();
            for k in PassKind::ALL {
                match passes::auto_group(k, &views, &groups, b) {
                    Some(g) => passes.push((k, passes::label(k, &groups[g], &views))),
                    None => passed_over.extend(
                        passes::auto_unusable(k, &groups, b).map(|g| (k, groups[g].name.clone())),
                    ),
                }
            }
            let parts = meta
                .headers
                .iter()
                .zip(&views)
                .map(|(h, v)| PartInfo {
                    name: v.name.clone(),
                    width: v.size.0,
                    height: v.size.1,
                    compression: exr::compression_name(h.compression).into(),
                    blocks: match h.blocks {
                        ::exr::meta::BlockDescription::ScanLines => "scan lines".into(),
                        ::exr::meta::BlockDescription::Tiles(t) => {
                            format!("tiles {}x{}", t.tile_size.0, t.tile_size.1)
                        }
                    },
                })
                .collect();
            let groups_info = groups
                .iter()
                .map(|g| GroupInfo {
                    name: g.name.clone(),
                    part: g.part,
                    channels: g
                        .channels
                        .iter()
                        .map(|(s, i)| {
                            let t = match meta.headers[g.part].channels.list[*i].sample_type {
                                ::exr::meta::attribute::SampleType::F16 => "half",
                                ::exr::meta::attribute::SampleType::F32 => "float",
                                ::exr::meta::attribute::SampleType::U32 => "uint",
                            };
                            (s.clone(), t.to_string())
                        })
                        .collect(),
                })
                .collect();
            Ok(FileInfo {
                format: Format::Exr,
                parts,
                groups: groups_info,
                beauty: beauty
                    .map(|b| groups[b.group].name.clone())
                    .map_err(|e| e.to_string()),
                passes,
                passed_over,
            })
        }
    }
}

/// Writes `image` to `path` in the format of its extension, atomically. With the `source`
/// of the input, an EXR keeps the input's layers, sample types and compression (a lossy
/// one becomes ZIP, see [`lossless_substitutions`]) and a PNG keeps the input's bit depth.
/// An EXR source's beauty channels are written from the image's planes (nothing is
/// copied into the source). A new EXR takes one colour channel (`Y`) or three (`R, G, B`),
/// and alpha; other counts are refused, as a PNG refuses what it cannot hold.
pub fn write(path: &Path, image: &Image, source: Option<&mut Source>) -> Result<()> {
    match Format::from_path(path)? {
        Format::Png => {
            let bit_depth = match source {
                Some(Source::Png { bit_depth }) => *bit_depth,
                _ => 8,
            };
            png::write(path, image, bit_depth)
        }
        Format::Exr => {
            let src = match source {
                Some(Source::Exr(s)) => Some(s.as_mut()),
                _ => None,
            };
            exr::write(path, image, src)
        }
    }
}

/// The layers of an EXR input whose lossy compression is written as a lossless one, so
/// that their untouched channels stay exact. Their `Display` is a note for the user
/// ("DWAA is lossy; written as ZIP so the other channels stay exact").
pub fn lossless_substitutions(source: &Source) -> Vec<exr::Substitution> {
    match source {
        Source::Exr(s) => s.substitutions().to_vec(),
        Source::Png { .. } => Vec::new(),
    }
}

/// Writes a one-byte-per-pixel mask as an 8-bit gray PNG, atomically.
pub fn write_mask(path: &Path, width: usize, height: usize, mask: &[u8]) -> Result<()> {
    png::write_gray8(path, width, height, mask)
}

/// Checks a pixel count against the limit.
pub(crate) fn check_size(width: usize, height: usize, limit: u64) -> Result<()> {
    let pixels = width as u64 * height as u64;
    if pixels > limit {
        return Err(Error::TooLarge {
            width,
            height,
            pixels,
            limit,
        });
    }
    if pixels == 0 {
        return Err(Error::Decode(format!(
            "the image is empty ({width}x{height})"
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn meminfo_available_is_read_in_bytes() {
        let s = "MemTotal:       32000000 kB\nMemFree:  100 kB\nMemAvailable:   23293064 kB\n";
        assert_eq!(meminfo_available(s), Some(23_293_064 * 1024));
        assert_eq!(meminfo_available("MemTotal: 5 kB\n"), None);
    }
}
