//! OpenEXR via the `exr` crate, used directly so that nothing is dropped: every layer,
//! channel and attribute of the input is kept, and only the beauty channels change.
//!
//! The beauty is chosen among the file's channel groups and parts by the rules of
//! [`super::layers`] (bare `R, G, B[, A]` or `Y` first, then Blender's `Noisy Image` and
//! `Combined`, then a `beauty` part), or named with `--layer`. Its samples may be half or
//! float. Writing an
//! image that came from an EXR keeps each beauty channel's sample type (half stays half),
//! the layer's compression (ZIP in place of a lossy one) and everything else in the file;
//! a finite value beyond half's range is written as ±65504, not infinity. An EXR made from
//! a PNG is one float layer with lossless ZIP compression (16 lines a block).

use super::blocks::Given;
use super::layers::{self, Group, PartView};
use super::passes::PassSpec;
use super::{atomic, check_size, Decoded, Footprint, Limits, Source};
use crate::error::{Error, Result};
use crate::image::{Image, Transfer};
use exr::meta::attribute::LevelMode;
use exr::prelude::{
    AnyChannel, AnyChannels, Blocks, Compression, Encoding, FlatSamples, Image as ExrImage, Layer,
    LayerAttributes, LineOrder, SmallVec,
};
use std::borrow::Cow;
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom, Write};
use std::path::Path;

type FlatImage = exr::image::FlatImage;

/// Sample precision of one channel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SampleType {
    /// 16-bit half float.
    F16,
    /// 32-bit float.
    F32,
}

/// An EXR input with its beauty planes taken out; what the writer needs to put it back.
#[derive(Clone, Debug)]
pub struct ExrSource {
    pub(crate) file: FlatImage,
    /// The part the beauty is in.
    pub(crate) layer: usize,
    /// Indices into the part's channel list: colour channels in R, G, B (or Y) order.
    color: Vec<usize>,
    alpha: Option<usize>,
    types: Vec<SampleType>,
    substitutions: Vec<Substitution>,
    /// The compressed blocks, as read, of the layers whose compression is written back
    /// unchanged (and is not `Uncompressed`, where they would be as large as the samples).
    compressed: Option<std::sync::Arc<super::blocks::Compressed>>,
    /// Per layer: its blocks are in `compressed`.
    kept: Vec<bool>,
    /// Per layer, per channel: its samples are decoded (else an empty list, the channel
    /// held only as the blocks of a kept layer, which [`write()`] writes that layer from).
    decoded: Vec<Vec<bool>>,
    /// The file's parts and channel groups, and which group is the beauty.
    pub(crate) parts: Vec<PartView>,
    pub(crate) groups: Vec<Group>,
    pub(crate) beauty: usize,
}

impl ExrSource {
    /// Sample type of each beauty channel: colour first, then alpha.
    pub fn sample_types(&self) -> &[SampleType] {
        &self.types
    }

    /// Compression the beauty layer is written with: the input's, unless that was lossy
    /// (see [`ExrSource::substitutions`]).
    pub fn compression(&self) -> Compression {
        self.file.layer_data[self.layer].encoding.compression
    }

    /// The layers whose lossy input compression is replaced by a lossless one on write, so
    /// that their untouched channels come back exactly as decoded.
    pub fn substitutions(&self) -> &[Substitution] {
        &self.substitutions
    }

    /// The channel groups of the file ([`super::layers`]).
    pub fn groups(&self) -> &[Group] {
        &self.groups
    }

    /// The name of the beauty's channel group (empty for bare channels in an unnamed part).
    pub fn beauty_name(&self) -> &str {
        &self.groups[self.beauty].name
    }

    /// The compressed blocks of layer `part`, if they were kept: what its channels that are
    /// not decoded ([`ExrSource::has_samples`]) are read and written from.
    pub(crate) fn held(&self, part: usize) -> Option<&super::blocks::Compressed> {
        let kept = self.kept.get(part).copied().unwrap_or(false);
        self.compressed.as_deref().filter(|_| kept)
    }

    /// The beauty's plane that channel `channel` of layer `part` was read into, if it is
    /// one of the beauty's (its samples are then no longer in the file): in `image`, the
    /// image read with this source.
    pub(crate) fn beauty_plane<'i>(
        &self,
        image: &'i Image,
        part: usize,
        channel: usize,
    ) -> Option<&'i [f32]> {
        if part != self.layer {
            return None;
        }
        match self.color.iter().position(|&c| c == channel) {
            Some(k) => image.color.get(k).map(Vec::as_slice),
            None if self.alpha == Some(channel) => image.alpha.as_deref(),
            None => None,
        }
    }

    /// Whether channel `channel` of layer `part` has its samples decoded.
    pub(crate) fn has_samples(&self, part: usize, channel: usize) -> bool {
        self.decoded
            .get(part)
            .and_then(|d| d.get(channel))
            .copied()
            .unwrap_or(false)
    }

    /// Lets the decoded samples of every channel but the beauty's go, in the layers whose
    /// compressed blocks were kept when the file was read: [`write()`] then writes them
    /// back, the same bytes, from those blocks, which take the file's compressed size
    /// rather than the samples'. [`crate::io::read_passes`] reads a pass from those blocks
    /// too; anything else reading the decoded file afterwards finds those channels empty.
    pub fn release(&mut self) {
        for (i, layer) in self.file.layer_data.iter_mut().enumerate() {
            if !self.kept[i] {
                continue;
            }
            for (ci, ch) in layer.channel_data.list.iter_mut().enumerate() {
                let beauty =
                    i == self.layer && (self.color.contains(&ci) || self.alpha == Some(ci));
                if !beauty {
                    ch.sample_data = match ch.sample_data {
                        FlatSamples::F16(_) => FlatSamples::F16(Vec::new()),
                        FlatSamples::F32(_) => FlatSamples::F32(Vec::new()),
                        FlatSamples::U32(_) => FlatSamples::U32(Vec::new()),
                    };
                    self.decoded[i][ci] = false;
                }
            }
        }
    }
}

/// A layer written with another compression than its input's, and why.
#[derive(Clone, Debug, PartialEq)]
pub struct Substitution {
    /// The layer's name, if it has one.
    pub layer: Option<String>,
    /// The input's (lossy) compression.
    pub was: Compression,
    /// The lossless compression it is written with.
    pub now: Compression,
}

impl std::fmt::Display for Substitution {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if let Some(l) = &self.layer {
            write!(f, "layer '{l}': ")?;
        }
        write!(
            f,
            "{} is lossy; written as {} so the other channels stay exact",
            compression_name(self.was),
            compression_name(self.now)
        )
    }
}

/// The name OpenEXR's tools give a compression.
pub fn compression_name(c: Compression) -> &'static str {
    match c {
        Compression::Uncompressed => "NONE",
        Compression::RLE => "RLE",
        Compression::ZIP1 => "ZIPS",
        Compression::ZIP16 => "ZIP",
        Compression::PIZ => "PIZ",
        Compression::PXR24 => "PXR24",
        Compression::B44 => "B44",
        Compression::B44A => "B44A",
        Compression::DWAA(_) => "DWAA",
        Compression::DWAB(_) => "DWAB",
        Compression::HTJ2K32 => "HTJ2K32",
        Compression::HTJ2K256 => "HTJ2K256",
    }
}

pub(crate) fn exr_err(e: exr::error::Error) -> Error {
    match e {
        exr::error::Error::Io(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
            Error::Decode("the file is truncated".into())
        }
        exr::error::Error::Io(io) => Error::Io(io),
        exr::error::Error::NotSupported(m) => Error::Unsupported(format!("OpenEXR feature: {m}")),
        exr::error::Error::Invalid(m) => Error::Decode(invalid_message(&m)),
        exr::error::Error::Aborted => Error::Interrupted,
    }
}

/// The exr crate's wording of a damaged file, for a user.
fn invalid_message(m: &str) -> String {
    let plain = match m {
        "reference to missing bytes" | "chunk data" | "chunk size" | "decompressed data" => {
            "the pixel data is truncated or damaged"
        }
        "file identifier missing" => "not an OpenEXR file",
        m if m.starts_with("compressed ") => "the compressed pixel data is damaged",
        m if m.contains("offset") || m.contains("chunk") => {
            "the table of pixel blocks is damaged (truncated or corrupt file)"
        }
        _ => return format!("damaged OpenEXR file ({m})"),
    };
    format!("damaged OpenEXR file: {plain} ({m})")
}

/// The attributes of the headers at the start of an EXR file, as stored.
struct RawHeaders {
    /// The version field's flags (bit 0x1000: several parts).
    multipart: bool,
    headers: Vec<Vec<RawAttribute>>,
    /// Bytes from the start of the file to the end of the last header.
    end: u64,
}

struct RawAttribute {
    name: Vec<u8>,
    kind: Vec<u8>,
    value: Vec<u8>,
}

/// Largest attribute value read (a preview image is the largest real one).
const MAX_ATTRIBUTE: u64 = 256 << 20;

fn truncated() -> Error {
    Error::Decode("the file is truncated (it ends inside its header)".into())
}

fn read_byte(r: &mut impl Read, pos: &mut u64) -> Result<u8> {
    let mut b = [0u8; 1];
    r.read_exact(&mut b).map_err(|e| match e.kind() {
        std::io::ErrorKind::UnexpectedEof => truncated(),
        _ => Error::Io(e),
    })?;
    *pos += 1;
    Ok(b[0])
}

/// A 0-terminated string of at most 255 bytes (empty: the terminator came first).
fn read_text(r: &mut impl Read, pos: &mut u64) -> Result<Vec<u8>> {
    let mut text = Vec::new();
    loop {
        match read_byte(r, pos)? {
            0 => return Ok(text),
            b if text.len() < 255 => text.push(b),
            _ => {
                return Err(Error::Decode(
                    "damaged OpenEXR header: an attribute name is longer than 255 bytes".into(),
                ))
            }
        }
    }
}

/// Reads the magic number, version and headers, nothing else.
fn read_raw_headers(r: &mut impl Read) -> Result<RawHeaders> {
    let mut start = [0u8; 8];
    r.read_exact(&mut start).map_err(|_| truncated())?;
    if start[..4] != [0x76, 0x2f, 0x31, 0x01] {
        return Err(Error::Decode("not an OpenEXR file".into()));
    }
    let version = u32::from_le_bytes([start[4], start[5], start[6], start[7]]);
    let multipart = version & 0x1000 != 0;
    let mut pos = 8u64;
    let mut headers = Vec::new();
    loop {
        let mut attrs = Vec::new();
        loop {
            let name = read_text(r, &mut pos)?;
            if name.is_empty() {
                break;
            }
            let kind = read_text(r, &mut pos)?;
            let mut size = [0u8; 4];
            r.read_exact(&mut size).map_err(|_| truncated())?;
            pos += 4;
            let size = i32::from_le_bytes(size);
            if size < 0 || size as u64 > MAX_ATTRIBUTE {
                return Err(Error::Decode(format!(
                    "damaged OpenEXR header: attribute '{}' claims {size} bytes",
                    String::from_utf8_lossy(&name)
                )));
            }
            let mut value = Vec::new();
            r.by_ref().take(size as u64).read_to_end(&mut value)?;
            if value.len() != size as usize {
                return Err(truncated());
            }
            pos += size as u64;
            attrs.push(RawAttribute { name, kind, value });
        }
        // In a multi-part file, an empty header ends the list.
        if attrs.is_empty() && (multipart || headers.is_empty()) {
            if headers.is_empty() {
                return Err(Error::Decode(
                    "damaged OpenEXR file: the header has no attributes".into(),
                ));
            }
            break;
        }
        headers.push(attrs);
        if !multipart {
            break;
        }
    }
    Ok(RawHeaders {
        multipart,
        headers,
        end: pos,
    })
}

impl RawHeaders {
    /// The headers as bytes (after the first 8), each header's attributes sorted by name.
    fn canonical_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity((self.end - 8) as usize);
        for attrs in &self.headers {
            let mut sorted: Vec<&RawAttribute> = attrs.iter().collect();
            sorted.sort_by(|a, b| a.name.cmp(&b.name));
            for a in sorted {
                out.extend_from_slice(&a.name);
                out.push(0);
                out.extend_from_slice(&a.kind);
                out.push(0);
                out.extend_from_slice(&(a.value.len() as i32).to_le_bytes());
                out.extend_from_slice(&a.value);
            }
            out.push(0);
        }
        if self.multipart {
            out.push(0);
        }
        out
    }

    /// Refuses, with a plain message, what the exr crate would refuse cryptically or read
    /// wrongly: compressions it cannot decode and empty data windows.
    fn check(&self) -> Result<()> {
        for attrs in &self.headers {
            for a in attrs {
                // Every attribute has a type name; the exr crate reads one without and
                // writes a file it cannot read back (found by the exr_decode fuzz target).
                if a.kind.is_empty() {
                    return Err(Error::Decode(format!(
                        "damaged OpenEXR header: attribute '{}' has no type",
                        String::from_utf8_lossy(&a.name)
                    )));
                }
                match (a.name.as_slice(), a.value.as_slice()) {
                    (b"lineOrder", [order]) if *order > 2 => {
                        return Err(Error::Decode(format!(
                            "damaged OpenEXR header: line order {order} (0, 1 or 2 expected)"
                        )))
                    }
                    (b"compression", [code]) => match code {
                        0..=9 => {}
                        10 => return Err(Error::Unsupported("compression HTJ2K256".into())),
                        11 => return Err(Error::Unsupported("compression HTJ2K32".into())),
                        n => {
                            return Err(Error::Unsupported(format!(
                                "compression with code {n} (a newer method such as ZSTD; \
                                 awam reads NONE, RLE, ZIPS, ZIP, PIZ, PXR24, B44, B44A, DWAA and DWAB)"
                            )))
                        }
                    },
                    (b"dataWindow", v) if v.len() == 16 => {
                        let i = |k: usize| i32::from_le_bytes([v[k], v[k + 1], v[k + 2], v[k + 3]]);
                        let (x0, y0, x1, y1) = (i(0), i(4), i(8), i(12));
                        if x1 < x0 || y1 < y0 {
                            return Err(Error::Decode(format!(
                                "the image is empty (data window from ({x0}, {y0}) to ({x1}, {y1}))"
                            )));
                        }
                    }
                    _ => {}
                }
            }
        }
        Ok(())
    }
}

/// Rewrites the headers of the EXR file in `file` with each header's attributes in name
/// order, so that the same image gives the same bytes on every run (the exr crate keeps
/// custom attributes in a hash map). Only the header region is read and rewritten; its
/// length does not change, so the offset tables stay valid.
fn canonicalize_headers(file: &mut File) -> Result<()> {
    file.seek(SeekFrom::Start(0))?;
    let raw = read_raw_headers(&mut BufReader::with_capacity(16 << 10, &*file))?;
    let bytes = raw.canonical_bytes();
    if bytes.len() as u64 != raw.end - 8 {
        return Err(Error::Decode(
            "the written OpenEXR header could not be re-read".into(),
        ));
    }
    file.seek(SeekFrom::Start(8))?;
    file.write_all(&bytes)?;
    Ok(())
}

/// [`canonicalize_headers`] on a file in memory.
#[cfg(test)]
pub(super) fn canonicalize_header_bytes(bytes: &mut [u8]) {
    let raw = read_raw_headers(&mut &bytes[..]).unwrap();
    let canonical = raw.canonical_bytes();
    bytes[8..8 + canonical.len()].copy_from_slice(&canonical);
}

/// Reads and checks the headers: the raw attributes, then the exr crate's view of them.
fn read_meta(path: &Path) -> Result<exr::meta::MetaData> {
    let raw = read_raw_headers(&mut BufReader::new(File::open(path)?))?;
    raw.check()?;
    let meta = exr::meta::MetaData::read_from_file(path, false).map_err(exr_err)?;
    for h in meta.headers.iter() {
        if h.deep {
            return Err(Error::Unsupported("deep OpenEXR data".into()));
        }
        if let exr::meta::BlockDescription::Tiles(t) = h.blocks {
            let mode = match t.level_mode {
                LevelMode::Singular => None,
                LevelMode::MipMap => Some("MIPMAP_LEVELS"),
                LevelMode::RipMap => Some("RIPMAP_LEVELS"),
            };
            if let Some(mode) = mode {
                return Err(Error::Unsupported(format!(
                    "tiled {mode} (a texture with several resolution levels, not a render; \
                     awam would keep only the largest level)"
                )));
            }
        }
    }
    Ok(meta)
}

/// The parts of a file as the channel selection sees them.
pub(crate) fn part_views(meta: &exr::meta::MetaData) -> Vec<PartView> {
    meta.headers
        .iter()
        .map(|h| PartView {
            name: h.own_attributes.layer_name.as_ref().map(|n| n.to_string()),
            size: (h.layer_size.0, h.layer_size.1),
            channels: h.channels.list.iter().map(|c| c.name.to_string()).collect(),
        })
        .collect()
}

/// Bytes every channel of every part takes as stored, and the block buffers reading or
/// writing the file holds besides.
fn stored_bytes(meta: &exr::meta::MetaData) -> (u64, u64) {
    let threads = rayon::current_num_threads() as u64;
    let mut stored: u64 = 0;
    let mut overhead: u64 = 0;
    for h in meta.headers.iter() {
        let (w, hh) = (h.layer_size.0 as u64, h.layer_size.1 as u64);
        for c in h.channels.list.iter() {
            let (sx, sy) = (c.sampling.0.max(1) as u64, c.sampling.1.max(1) as u64);
            let n = w.div_ceil(sx).saturating_mul(hh.div_ceil(sy));
            stored =
                stored.saturating_add(n.saturating_mul(c.sample_type.bytes_per_sample() as u64));
        }
        // The offset table, and the blocks being decompressed or compressed in parallel
        // (raw and compressed, several queued per thread), plus each thread's codec tables
        // (PIZ's and DWA's Huffman tables are near 1 MiB).
        overhead = overhead
            .saturating_add((h.chunk_count as u64).saturating_mul(8))
            .saturating_add((h.max_block_byte_size() as u64).saturating_mul(4 * (threads + 2)))
            .saturating_add((threads + 1) << 20);
    }
    (stored, overhead)
}

/// Per part of a file: whether reading it keeps its compressed blocks, for the channels
/// other than the beauty's (`b`) to be let go, or never decoded, and written back from
/// them ([`ExrSource::release`]): where its compression is written back as it was and it
/// has such channels.
fn kept_parts(meta: &exr::meta::MetaData, b: &layers::Beauty) -> Vec<bool> {
    let beauty = b.color.len() + usize::from(b.alpha.is_some());
    meta.headers
        .iter()
        .enumerate()
        .map(|(i, h)| written_as_read(h) && (i != b.part || h.channels.list.len() > beauty))
        .collect()
}

/// Which channels reading decodes in the parts whose compressed blocks are kept
/// ([`kept_parts`]); every other part's are decoded whole.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Decode<'a> {
    /// Every channel.
    All,
    /// The beauty's and those of the passes `spec` reads from the file's channel groups
    /// ([`super::passes::input_channels`]); the others are held only as those blocks.
    Passes(&'a PassSpec),
}

/// What reading the file (`file_len` bytes) and writing it back takes, from its headers,
/// with the beauty chosen as [`layers::beauty`] does (`layer` names it), and how each part
/// is read ([`super::blocks::Plan`]: which keep their compressed blocks, [`kept_parts`],
/// and which of their channels are decoded, `decode`).
fn footprint_of(
    meta: &exr::meta::MetaData,
    layer: Option<&str>,
    file_len: u64,
    decode: Decode,
) -> Result<(Footprint, Vec<Option<Vec<bool>>>)> {
    let (stored, overhead) = stored_bytes(meta);
    let parts = part_views(meta);
    let groups = layers::groups(&parts);
    let b = layers::beauty(&parts, &groups, layer)?;
    let h = &meta.headers[b.part];
    let list = &h.channels.list;
    let (width, height) = (h.layer_size.0, h.layer_size.1);
    let beauty_stored: u64 = b
        .color
        .iter()
        .chain(b.alpha.iter())
        .map(|&i| list[i].sample_type.bytes_per_sample() as u64)
        .sum::<u64>()
        * width as u64
        * height as u64;
    let (color_channels, has_alpha) = (b.color.len(), b.alpha.is_some());
    let planes = (color_channels + usize::from(has_alpha)) as u64;
    let beauty_f32 = planes.saturating_mul(4 * width as u64 * height as u64);
    let is_beauty =
        |part: usize, c: usize| part == b.part && (b.color.contains(&c) || b.alpha == Some(c));
    let kept = kept_parts(meta, &b);
    let passes = match decode {
        Decode::All => Vec::new(),
        Decode::Passes(spec) => super::passes::input_channels(spec, &parts, &groups, b.group),
    };
    let plan: Vec<Option<Vec<bool>>> = meta
        .headers
        .iter()
        .enumerate()
        .map(|(i, h)| {
            kept[i].then(|| {
                (0..h.channels.list.len())
                    .map(|c| {
                        matches!(decode, Decode::All) || is_beauty(i, c) || passes.contains(&(i, c))
                    })
                    .collect()
            })
        })
        .collect();
    // the compressed blocks kept, at most the file's own bytes, and the samples of the
    // parts they belong to (the beauty's own not among them), decoded or not
    let blocks = if kept.iter().any(|&k| k) { file_len } else { 0 };
    let (mut kept_decoded, mut kept_skipped) = (0u64, 0u64);
    for (i, h) in meta.headers.iter().enumerate() {
        let Some(decoded) = &plan[i] else { continue };
        let one = h.layer_size.0 as u64 * h.layer_size.1 as u64;
        for (c, ch) in h.channels.list.iter().enumerate() {
            let bytes = one.saturating_mul(ch.sample_type.bytes_per_sample() as u64);
            match (is_beauty(i, c), decoded[c]) {
                (true, _) => {}
                (false, true) => kept_decoded = kept_decoded.saturating_add(bytes),
                (false, false) => kept_skipped = kept_skipped.saturating_add(bytes),
            }
        }
    }
    let stored = stored.saturating_sub(kept_skipped);
    let held = (stored - beauty_stored.min(stored))
        .saturating_add(beauty_f32)
        .saturating_add(blocks);
    // Reading holds every channel it decodes as stored plus the float beauty planes and
    // the blocks kept; writing adds the blocks in flight (the beauty's samples go back to
    // their stored type a line at a time, from the image's planes).
    let decoded_bytes = stored
        .saturating_add(beauty_f32)
        .saturating_add(blocks)
        .saturating_add(overhead.saturating_mul(2));
    let fp = Footprint {
        width,
        height,
        color_channels,
        has_alpha,
        decoded_bytes,
        held_bytes: held,
        released_bytes: held.saturating_sub(kept_decoded),
        write_bytes: overhead,
    };
    Ok((fp, plan))
}

/// The memory `read` and `write` need for an EXR file, from its headers.
pub fn footprint(path: &Path) -> Result<Footprint> {
    footprint_layer(path, None)
}

/// [`footprint`] with the beauty named by `layer` (a channel group or part).
pub fn footprint_layer(path: &Path, layer: Option<&str>) -> Result<Footprint> {
    footprint_planned(path, layer, Decode::All)
}

/// [`footprint_layer`] for reading as `decode` says ([`read_planned`]).
pub(crate) fn footprint_planned(
    path: &Path,
    layer: Option<&str>,
    decode: Decode,
) -> Result<Footprint> {
    let meta = read_meta(path)?;
    footprint_of(&meta, layer, file_len(path), decode).map(|(fp, _)| fp)
}

/// The length of the file at `path` (0 if it can't be read: reading it then fails).
fn file_len(path: &Path) -> u64 {
    std::fs::metadata(path).map_or(0, |m| m.len())
}

/// The headers of an EXR file, checked (see [`read_with`]): what `awam info` shows.
pub(crate) fn header(path: &Path) -> Result<exr::meta::MetaData> {
    read_meta(path)
}

/// Reads an EXR file, refusing before any pixel is decoded when it exceeds `limits`.
pub fn read_with(path: &Path, limits: &Limits) -> Result<Decoded> {
    read_layer(path, limits, None)
}

/// Checks the pixel limit over every part of a file.
fn check_pixels(meta: &exr::meta::MetaData, limits: &Limits) -> Result<()> {
    let mut total: u64 = 0;
    for h in meta.headers.iter() {
        check_size(h.layer_size.0, h.layer_size.1, limits.max_pixels)?;
        total = total.saturating_add(h.layer_size.0 as u64 * h.layer_size.1 as u64);
    }
    if total > limits.max_pixels {
        let h = &meta.headers[0];
        return Err(Error::TooLarge {
            width: h.layer_size.0,
            height: h.layer_size.1,
            pixels: total,
            limit: limits.max_pixels,
        });
    }
    Ok(())
}

/// Reads an EXR file with the beauty named by `layer` (a channel group or part; `None`:
/// by the rules of [`super::layers`]), refusing before any pixel is decoded when it exceeds
/// `limits`.
pub fn read_layer(path: &Path, limits: &Limits, layer: Option<&str>) -> Result<Decoded> {
    read_planned(path, limits, layer, Decode::All)
}

/// [`read_layer`], decoding in the parts whose compressed blocks are kept only the
/// channels `decode` names: the others are held as those blocks alone, as once let go
/// ([`ExrSource::release`]).
pub(crate) fn read_planned(
    path: &Path,
    limits: &Limits,
    layer: Option<&str>,
    decode: Decode,
) -> Result<Decoded> {
    let meta = read_meta(path)?;
    check_pixels(&meta, limits)?;
    let (fp, plan) = footprint_of(&meta, layer, file_len(path), decode)?;
    limits.check(fp.decoded_bytes)?;
    drop(meta);
    let file = File::open(path).map_err(|e| exr_err(e.into()))?;
    let file = BufReader::with_capacity(super::BUFFER, file);
    let (flat, compressed) = super::blocks::decode_keeping(file, &plan).map_err(exr_err)?;
    from_flat(flat, compressed, &plan, layer)
}

/// Whether a layer's compressed blocks can be written back as they were read: its
/// compression is kept on writing (lossless for every channel) and is one.
fn written_as_read(h: &exr::meta::header::Header) -> bool {
    let c = h.compression;
    c != Compression::Uncompressed
        && h.channels
            .list
            .iter()
            .all(|ch| c.is_lossless_for(ch.sample_type))
}

/// Every channel of every part of a file, as stored, for reading a render pass from a file
/// of its own; refused before decoding when it exceeds `limits`.
pub(crate) fn read_all(path: &Path, limits: &Limits) -> Result<FlatImage> {
    let meta = read_meta(path)?;
    check_pixels(&meta, limits)?;
    let (stored, overhead) = stored_bytes(&meta);
    limits.check(stored.saturating_add(overhead))?;
    drop(meta);
    decode(path)
}

fn decode(path: &Path) -> Result<FlatImage> {
    let file = File::open(path).map_err(|e| exr_err(e.into()))?;
    super::blocks::decode(BufReader::with_capacity(super::BUFFER, file)).map_err(exr_err)
}

/// Reads an EXR file (see [`read_with`]), with a pixel limit only.
pub fn read(path: &Path, max_pixels: u64) -> Result<Decoded> {
    read_with(
        path,
        &Limits {
            max_pixels,
            max_bytes: u64::MAX,
        },
    )
}

/// The parts of a decoded file as the channel selection sees them.
pub(crate) fn flat_views(file: &FlatImage) -> Vec<PartView> {
    file.layer_data
        .iter()
        .map(|l| PartView {
            name: l.attributes.layer_name.as_ref().map(|n| n.to_string()),
            size: (l.size.0, l.size.1),
            channels: l
                .channel_data
                .list
                .iter()
                .map(|c| c.name.to_string())
                .collect(),
        })
        .collect()
}

fn stored_type(s: &FlatSamples) -> exr::meta::attribute::SampleType {
    match s {
        FlatSamples::F16(_) => exr::meta::attribute::SampleType::F16,
        FlatSamples::F32(_) => exr::meta::attribute::SampleType::F32,
        FlatSamples::U32(_) => exr::meta::attribute::SampleType::U32,
    }
}

/// Half-float samples as floats (exactly), in parallel pieces, each converted by the
/// `half` crate's slice conversion (F16C where the CPU has it): one sample at a time,
/// the conversion of a 1920×1080 half RGB beauty took 17 ms on one thread while the
/// other waited.
pub(super) fn floats_of_halves(halves: &[exr::prelude::f16]) -> Vec<f32> {
    use half::slice::HalfFloatSliceExt;
    use rayon::prelude::*;
    const PIECE: usize = 1 << 16;
    let mut floats = vec![0f32; halves.len()];
    floats
        .par_chunks_mut(PIECE)
        .zip(halves.par_chunks(PIECE))
        .for_each(|(f, h)| h.convert_to_f32_slice(f));
    floats
}

/// Takes the beauty planes out of a decoded EXR, read with its `compressed` blocks.
fn from_flat(
    mut file: FlatImage,
    compressed: super::blocks::Compressed,
    plan: &super::blocks::Plan,
    layer_name: Option<&str>,
) -> Result<Decoded> {
    let mut substitutions = Vec::new();
    for layer in file.layer_data.iter_mut() {
        // The exr crate writes the blocks of a random-order layer as they finish
        // compressing, so its bytes would differ from run to run: write them in order
        // (a valid random order, and the same bytes every time).
        if layer.encoding.line_order == LineOrder::Unspecified {
            layer.encoding.line_order = LineOrder::Increasing;
        }
        let was = layer.encoding.compression;
        let lossy = layer
            .channel_data
            .list
            .iter()
            .any(|c| !was.is_lossless_for(stored_type(&c.sample_data)));
        if lossy {
            let now = Compression::ZIP16;
            layer.encoding.compression = now;
            substitutions.push(Substitution {
                layer: layer.attributes.layer_name.as_ref().map(|n| n.to_string()),
                was,
                now,
            });
        }
    }
    let parts = flat_views(&file);
    let groups = layers::groups(&parts);
    let pick = layers::beauty(&parts, &groups, layer_name)?;
    let (layer, color, alpha) = (pick.part, pick.color, pick.alpha);
    let l = &mut file.layer_data[layer];
    let (w, h) = (l.size.0, l.size.1);
    let mut types = Vec::new();
    let mut take = |ci: usize| -> Result<Vec<f32>> {
        let ch = &mut l.channel_data.list[ci];
        if ch.sampling != exr::math::Vec2(1, 1) {
            return Err(Error::Unsupported(format!(
                "subsampled channel {}",
                ch.name
            )));
        }
        let data = std::mem::replace(&mut ch.sample_data, FlatSamples::F32(Vec::new()));
        match data {
            FlatSamples::F16(v) => {
                types.push(SampleType::F16);
                Ok(floats_of_halves(&v))
            }
            FlatSamples::F32(v) => {
                types.push(SampleType::F32);
                Ok(v)
            }
            FlatSamples::U32(_) => Err(Error::Unsupported(format!(
                "32-bit integer colour channel {}",
                ch.name
            ))),
        }
    };
    let planes = color.iter().map(|&c| take(c)).collect::<Result<Vec<_>>>()?;
    let alpha_plane = alpha.map(&mut take).transpose()?;
    let image = Image::new(w, h, planes, alpha_plane, Transfer::Linear)?;
    let decoded: Vec<Vec<bool>> = file
        .layer_data
        .iter()
        .enumerate()
        .map(|(i, l)| match plan.get(i) {
            Some(Some(chosen)) => chosen.clone(),
            _ => vec![true; l.channel_data.list.len()],
        })
        .collect();
    let kept: Vec<bool> = (0..file.layer_data.len())
        .map(|i| matches!(plan.get(i), Some(Some(_))))
        .collect();
    let compressed = (!compressed.blocks.is_empty()).then(|| std::sync::Arc::new(compressed));
    Ok(Decoded {
        image,
        source: Source::Exr(Box::new(ExrSource {
            file,
            layer,
            color,
            alpha,
            types,
            substitutions,
            compressed,
            kept,
            decoded,
            parts,
            groups,
            beauty: pick.group,
        })),
    })
}

/// An empty list of samples of type `ty`: what a channel written from a plane of its own
/// holds while it is written ([`super::blocks::Given`]), for its header's sample type.
fn empty_samples(ty: SampleType) -> FlatSamples {
    match ty {
        SampleType::F16 => FlatSamples::F16(Vec::new()),
        SampleType::F32 => FlatSamples::F32(Vec::new()),
    }
}

/// Writes `image` as EXR: into the structure of `source` when the input was an EXR,
/// else as a new single-layer float file. The image's planes are written as they are,
/// with nothing copied into the source first (its beauty channels stand empty while the
/// file's blocks take their samples from the image).
pub fn write(path: &Path, image: &Image, source: Option<&mut ExrSource>) -> Result<()> {
    let img = if image.transfer == Transfer::Linear {
        Cow::Borrowed(image)
    } else {
        Cow::Owned(image.to_transfer(Transfer::Linear))
    };
    let Some(src) = source else {
        let (file, given) = new_file(&img)?;
        return write_file(path, &file, Some(&given), None);
    };
    let layer = &mut src.file.layer_data[src.layer];
    // the source's beauty samples were taken out when it was read: every one of them must
    // come back from the image (an alpha left out would be written from nothing)
    if layer.size.0 != img.width
        || layer.size.1 != img.height
        || src.color.len() != img.color.len()
        || src.alpha.is_some() != img.alpha.is_some()
    {
        return Err(Error::InvalidParameter(
            "the image no longer matches its EXR source".into(),
        ));
    }
    let alpha = src.alpha.zip(img.alpha.as_deref());
    let filled = src
        .color
        .iter()
        .copied()
        .zip(img.color.iter().map(|p| p.as_slice()));
    let mut planes = vec![None; layer.channel_data.list.len()];
    for ((ci, plane), &ty) in filled.chain(alpha).zip(&src.types) {
        layer.channel_data.list[ci].sample_data = empty_samples(ty);
        planes[ci] = Some((plane, ty));
    }
    let given = Given {
        layer: src.layer,
        planes,
    };
    // the layers with channels not decoded (let go, or never) go back from their blocks
    let from_blocks: Vec<bool> = src.decoded.iter().map(|d| d.contains(&false)).collect();
    let held = src
        .compressed
        .as_deref()
        .map(|compressed| super::blocks::Held {
            compressed,
            layers: &from_blocks,
        });
    let result = write_file(path, &src.file, Some(&given), held.as_ref());
    let layer = &mut src.file.layer_data[src.layer];
    for (ci, p) in given.planes.iter().enumerate() {
        if p.is_some() {
            layer.channel_data.list[ci].sample_data = FlatSamples::F32(Vec::new());
        }
    }
    result
}

fn write_file(
    path: &Path,
    file: &FlatImage,
    given: Option<&Given>,
    held: Option<&super::blocks::Held>,
) -> Result<()> {
    atomic::write_with_fixup(
        path,
        |out| super::blocks::encode(file, given, held, out).map_err(exr_err),
        canonicalize_headers,
    )
}

/// A new float file for `img` (channels `R, G, B` or `Y`, and `A`), its channels to be
/// written from the image's planes; an image of another number of colour channels is
/// refused rather than cut short.
fn new_file(img: &Image) -> Result<(FlatImage, Given<'_>)> {
    let names: &[&str] = match img.color.len() {
        1 => &["Y"],
        3 => &["R", "G", "B"],
        n => {
            return Err(Error::Unsupported(format!(
                "a new EXR of {n} colour channels (it takes 1, Y, or 3, R, G, B)"
            )))
        }
    };
    let mut named: Vec<(&str, &[f32])> = names
        .iter()
        .zip(&img.color)
        .map(|(n, p)| (*n, p.as_slice()))
        .collect();
    if let Some(a) = &img.alpha {
        named.push(("A", a));
    }
    let list: SmallVec<[AnyChannel<FlatSamples>; 4]> = named
        .iter()
        .map(|(name, _)| AnyChannel::new(*name, empty_samples(SampleType::F32)))
        .collect();
    let encoding = Encoding {
        compression: Compression::ZIP16,
        blocks: Blocks::ScanLines,
        line_order: LineOrder::Increasing,
    };
    let layer = Layer::new(
        (img.width, img.height),
        LayerAttributes::default(),
        encoding,
        AnyChannels::sort(list),
    );
    // the channels as the file lists them (by name), each with its plane
    let planes = layer
        .channel_data
        .list
        .iter()
        .map(|c| {
            let plane = named.iter().find(|(n, _)| c.name.eq(n)).map(|(_, p)| *p);
            plane.map(|p| (p, SampleType::F32))
        })
        .collect();
    let single = ExrImage::from_layer(layer);
    let mut layers: exr::image::Layers<AnyChannels<FlatSamples>> = SmallVec::new();
    layers.push(single.layer_data);
    Ok((
        ExrImage::from_layers(single.attributes, layers),
        Given { layer: 0, planes },
    ))
}
