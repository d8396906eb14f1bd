//! PNG via the `image` crate: 8- and 16-bit gray, gray+alpha, RGB and RGBA (palette and
//! low-bit-depth files are expanded to 8 bits by the decoder).
//!
//! Values are put on the 0–255 scale the algorithm expects : 8-bit `v`,
//! 16-bit `v·255/65535`; alpha likewise. Writing rounds back to the integer range.

use super::{atomic, check_size, Decoded, Footprint, Limits, Source};
use crate::error::{Error, Result};
use crate::image::{Image, Transfer};
use image::codecs::png::{CompressionType, FilterType, PngDecoder, PngEncoder};
use image::{DynamicImage, ExtendedColorType, ImageDecoder, ImageEncoder, Limits as ImageLimits};
use std::borrow::Cow;
use std::fs::File;
use std::io::BufReader;
use std::path::Path;

fn decode_err(e: image::ImageError) -> Error {
    match e {
        image::ImageError::IoError(io) => Error::Io(io),
        other => Error::Decode(other.to_string()),
    }
}

fn decoder(path: &Path) -> Result<PngDecoder<BufReader<File>>> {
    let file = BufReader::new(File::open(path)?);
    PngDecoder::with_limits(file, ImageLimits::no_limits()).map_err(decode_err)
}

fn footprint_of(decoder: &PngDecoder<BufReader<File>>) -> Footprint {
    let (w, h) = decoder.dimensions();
    let color = decoder.color_type();
    let channels = u64::from(color.channel_count());
    let raw = (u64::from(w) * u64::from(h)).saturating_mul(u64::from(color.bytes_per_pixel()));
    let planes = (w as u64 * h as u64).saturating_mul(channels * 4);
    // Reading holds the decoded buffer and the float planes; writing back adds the
    // interleaved integer samples and the compressed stream, which is built in memory (at
    // most about as large as the samples, in a buffer grown by doubling), and row buffers.
    let decoded_bytes = raw
        .saturating_add(planes)
        .saturating_add(raw.saturating_mul(4))
        .saturating_add(1 << 20);
    // 16-bit samples are byte-swapped into a copy once when decoding and once when encoding.
    let wide = color.bytes_per_pixel() > color.channel_count();
    let decoded_bytes = if wide {
        decoded_bytes.saturating_add(raw.saturating_mul(2))
    } else {
        decoded_bytes
    };
    Footprint {
        width: w as usize,
        height: h as usize,
        color_channels: if color.has_color() { 3 } else { 1 },
        has_alpha: color.has_alpha(),
        decoded_bytes,
        held_bytes: planes,
        released_bytes: planes,
        write_bytes: decoded_bytes - raw - planes,
    }
}

/// The channel names (`R, G, B[, A]` or `Y[, A]`) and bits per sample of a PNG file,
/// from its header.
pub(crate) fn layout(path: &Path) -> Result<(Vec<&'static str>, u8)> {
    let d = decoder(path)?;
    let color = d.color_type();
    let names = match (color.has_color(), color.has_alpha()) {
        (true, true) => vec!["R", "G", "B", "A"],
        (true, false) => vec!["R", "G", "B"],
        (false, true) => vec!["Y", "A"],
        (false, false) => vec!["Y"],
    };
    let bits = 8 * color.bytes_per_pixel() / color.channel_count();
    Ok((names, bits))
}

/// The memory `read` and `write` need for a PNG file, from its header.
pub fn footprint(path: &Path) -> Result<Footprint> {
    Ok(footprint_of(&decoder(path)?))
}

/// Reads a PNG file into an [`Image`] on the 0–255 scale, refusing before decoding when it
/// exceeds `limits`.
pub fn read_with(path: &Path, limits: &Limits) -> Result<Decoded> {
    let mut decoder = decoder(path)?;
    let (w, h) = decoder.dimensions();
    check_size(w as usize, h as usize, limits.max_pixels)?;
    limits.check(footprint_of(&decoder).decoded_bytes)?;
    decoder
        .set_limits(ImageLimits::no_limits())
        .map_err(decode_err)?;
    let img = DynamicImage::from_decoder(decoder).map_err(decode_err)?;
    from_dynamic(img)
}

/// Reads a PNG file (see [`read_with`]), with a pixel limit only.
pub fn read(path: &Path, max_pixels: u64) -> Result<Decoded> {
    read_with(path, &Limits::new(max_pixels, u64::MAX))
}

/// Converts a decoded PNG into planes on the 0–255 scale.
pub fn from_dynamic(img: DynamicImage) -> Result<Decoded> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let (channels, has_alpha, bit_depth): (usize, bool, u8) = match &img {
        DynamicImage::ImageLuma8(_) => (1, false, 8),
        DynamicImage::ImageLumaA8(_) => (2, true, 8),
        DynamicImage::ImageRgb8(_) => (3, false, 8),
        DynamicImage::ImageRgba8(_) => (4, true, 8),
        DynamicImage::ImageLuma16(_) => (1, false, 16),
        DynamicImage::ImageLumaA16(_) => (2, true, 16),
        DynamicImage::ImageRgb16(_) => (3, false, 16),
        DynamicImage::ImageRgba16(_) => (4, true, 16),
        other => {
            return Err(Error::Unsupported(format!(
                "PNG pixel type {:?}",
                other.color()
            )))
        }
    };
    // Straight from the interleaved buffer into planes (no interleaved float copy).
    let mut planes: Vec<Vec<f32>> = if bit_depth == 8 {
        let data = img.as_bytes();
        (0..channels)
            .map(|c| {
                data.iter()
                    .skip(c)
                    .step_by(channels)
                    .map(|&v| f32::from(v))
                    .collect()
            })
            .collect()
    } else {
        let scale = 255.0 / 65535.0;
        let data: &[u16] = match &img {
            DynamicImage::ImageLuma16(b) => b.as_raw(),
            DynamicImage::ImageLumaA16(b) => b.as_raw(),
            DynamicImage::ImageRgb16(b) => b.as_raw(),
            DynamicImage::ImageRgba16(b) => b.as_raw(),
            _ => unreachable!("bit depth 16 is only set for 16-bit buffers"),
        };
        (0..channels)
            .map(|c| {
                data.iter()
                    .skip(c)
                    .step_by(channels)
                    .map(|&v| (f64::from(v) * scale) as f32)
                    .collect()
            })
            .collect()
    };
    drop(img);
    let alpha = if has_alpha { planes.pop() } else { None };
    let image = Image::new(w, h, planes, alpha, Transfer::Srgb255)?;
    Ok(Decoded {
        image,
        source: Source::Png { bit_depth },
    })
}

/// Rounds a 0–255 value to 8 bits.
pub fn quantize8(v: f32) -> u8 {
    v.round().clamp(0.0, 255.0) as u8
}

/// Rounds a 0–255 value to 16 bits.
pub fn quantize16(v: f32) -> u16 {
    (f64::from(v) * (65535.0 / 255.0))
        .round()
        .clamp(0.0, 65535.0) as u16
}

/// Writes `image` as an 8- or 16-bit PNG (converting linear values to sRGB first).
pub fn write(path: &Path, image: &Image, bit_depth: u8) -> Result<()> {
    let img = if image.transfer == Transfer::Srgb255 {
        Cow::Borrowed(image)
    } else {
        Cow::Owned(image.to_transfer(Transfer::Srgb255))
    };
    let mut planes: Vec<&[f32]> = img.color.iter().map(|p| p.as_slice()).collect();
    if let Some(a) = &img.alpha {
        planes.push(a);
    }
    let color_type = match (planes.len(), bit_depth) {
        (1, 8) => ExtendedColorType::L8,
        (2, 8) => ExtendedColorType::La8,
        (3, 8) => ExtendedColorType::Rgb8,
        (4, 8) => ExtendedColorType::Rgba8,
        (1, 16) => ExtendedColorType::L16,
        (2, 16) => ExtendedColorType::La16,
        (3, 16) => ExtendedColorType::Rgb16,
        (4, 16) => ExtendedColorType::Rgba16,
        (n, d) => {
            return Err(Error::Unsupported(format!(
                "PNG with {n} channels at {d} bits"
            )))
        }
    };
    let n = img.pixels() * planes.len();
    let bytes: Vec<u8> = if bit_depth == 8 {
        let mut out = Vec::with_capacity(n);
        for i in 0..img.pixels() {
            out.extend(planes.iter().map(|p| quantize8(p[i])));
        }
        out
    } else {
        // The encoder takes 16-bit samples as native-endian bytes.
        let mut out = Vec::with_capacity(2 * n);
        for i in 0..img.pixels() {
            for p in &planes {
                out.extend_from_slice(&quantize16(p[i]).to_ne_bytes());
            }
        }
        out
    };
    encode(path, &bytes, img.width, img.height, color_type)
}

/// Writes a one-byte-per-pixel gray image (masks).
pub fn write_gray8(path: &Path, width: usize, height: usize, data: &[u8]) -> Result<()> {
    encode(path, data, width, height, ExtendedColorType::L8)
}

fn encode(
    path: &Path,
    bytes: &[u8],
    width: usize,
    height: usize,
    color: ExtendedColorType,
) -> Result<()> {
    let (w, h) = (dim(width)?, dim(height)?);
    atomic::write_with(path, |out| {
        PngEncoder::new_with_quality(out, CompressionType::Fast, FilterType::Adaptive)
            .write_image(bytes, w, h, color)
            .map_err(decode_err)
    })
}

fn dim(v: usize) -> Result<u32> {
    u32::try_from(v).map_err(|_| Error::Unsupported(format!("PNG side of {v} pixels")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantizers_round_and_clamp() {
        assert_eq!(quantize8(12.5), 13);
        assert_eq!(quantize8(-3.0), 0);
        assert_eq!(quantize8(300.0), 255);
        assert_eq!(quantize8(f32::NAN), 0);
        for v in [0u16, 1, 2, 1000, 32768, 65534, 65535] {
            let x = (f64::from(v) * 255.0 / 65535.0) as f32;
            assert_eq!(quantize16(x), v);
        }
    }
}
