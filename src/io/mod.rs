//! File formats, at the edge: PNG and OpenEXR to and from the internal [`Image`].
//!
//! The format comes from the file name's extension; the content must agree (PNG bytes in a
//! `.exr` file are refused, not guessed at). Every write goes through [`atomic`], so a
//! failed or interrupted run never leaves a half-written or damaged file.
//!
//! PNG ↔ EXR: PNG holds sRGB-encoded values, EXR linear ones. Reading a PNG gives values on
//! the 0–255 scale; writing it to EXR applies the sRGB decoding curve (alpha is only
//! divided by 255). Writing linear values to PNG clamps them to 0–1 and applies the sRGB
//! encoding curve; values above 1 are lost, as in any display conversion.

pub mod atomic;
pub mod exr;
pub mod png;

use crate::error::{Error, Result};
use crate::image::Image;
use std::fs::File;
use std::io::Read;
use std::path::Path;

/// A supported file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Png,
    Exr,
}

impl Format {
    /// The format a file name asks for, from its extension (case-insensitive).
    pub fn from_path(path: &Path) -> Result<Format> {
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
    Png { bit_depth: u8 },
    /// An EXR, with its other layers, channels, attributes, sample types and compression.
    Exr(Box<exr::ExrSource>),
}

/// An image read from a file, with what the file was.
#[derive(Clone, Debug)]
pub struct Decoded {
    pub image: Image,
    pub source: Source,
}

/// Default for `--max-pixels`: a 16K square frame (16384 × 16384).
pub const DEFAULT_MAX_PIXELS: u64 = 16384 * 16384;

/// Reads a PNG or EXR file, refusing images whose header declares more than `max_pixels`
/// pixels before any pixel is decoded.
pub fn read(path: &Path, max_pixels: u64) -> Result<Decoded> {
    let want = Format::from_path(path)?;
    let mut head = [0u8; 8];
    let got = {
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
        Format::sniff(&head[..n])
    };
    match got {
        None => {
            return Err(Error::Decode(format!(
                "not a {} file (the content is not an image format awam knows)",
                want.name()
            )))
        }
        Some(g) if g != want => {
            return Err(Error::Decode(format!(
                "the name says {} but the content is {}: rename the file or convert it",
                want.name(),
                g.name()
            )))
        }
        Some(_) => {}
    }
    match want {
        Format::Png => png::read(path, max_pixels),
        Format::Exr => exr::read(path, max_pixels),
    }
}

/// Writes `image` to `path` in the format of its extension, atomically. With the `source`
/// of the input, an EXR keeps the input's layers, sample types and compression and a PNG
/// keeps the input's bit depth.
pub fn write(path: &Path, image: &Image, source: Option<&Source>) -> Result<()> {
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
                Some(Source::Exr(s)) => Some(s.as_ref()),
                _ => None,
            };
            exr::write(path, image, src)
        }
    }
}

/// The width and height a file's header declares, without decoding its pixels.
pub fn dimensions(path: &Path) -> Result<(usize, usize)> {
    match Format::from_path(path)? {
        Format::Png => {
            let decoder =
                image::codecs::png::PngDecoder::new(std::io::BufReader::new(File::open(path)?))
                    .map_err(|e| Error::Decode(e.to_string()))?;
            let (w, h) = image::ImageDecoder::dimensions(&decoder);
            Ok((w as usize, h as usize))
        }
        Format::Exr => {
            let meta = ::exr::meta::MetaData::read_from_file(path, false)
                .map_err(|e| Error::Decode(e.to_string()))?;
            let h = meta
                .headers
                .first()
                .ok_or_else(|| Error::Decode("no header".into()))?;
            Ok((h.layer_size.0, h.layer_size.1))
        }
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
