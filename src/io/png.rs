//! PNG via the `image` crate: 8- and 16-bit gray, gray+alpha, RGB and RGBA (palette and
//! low-bit-depth files are expanded to 8 bits by the decoder).
//!
//! Values are put on the 0–255 scale the algorithm expects (ALGORITHM.md 1.7): 8-bit `v`,
//! 16-bit `v·255/65535`; alpha likewise. Writing rounds back to the integer range.

use super::{atomic, check_size, Decoded, Source};
use crate::error::{Error, Result};
use crate::image::{Image, Transfer};
use image::codecs::png::{CompressionType, FilterType, PngDecoder, PngEncoder};
use image::{DynamicImage, ExtendedColorType, ImageDecoder, ImageEncoder, Limits};
use std::fs::File;
use std::io::BufReader;
use std::path::Path;

fn decode_err(e: image::ImageError) -> Error {
    match e {
        image::ImageError::IoError(io) => Error::Io(io),
        other => Error::Decode(other.to_string()),
    }
}

/// Reads a PNG file into an [`Image`] on the 0–255 scale.
pub fn read(path: &Path, max_pixels: u64) -> Result<Decoded> {
    let file = BufReader::new(File::open(path)?);
    let mut decoder = PngDecoder::with_limits(file, Limits::no_limits()).map_err(decode_err)?;
    let (w, h) = decoder.dimensions();
    check_size(w as usize, h as usize, max_pixels)?;
    decoder
        .set_limits(Limits::no_limits())
        .map_err(decode_err)?;
    let img = DynamicImage::from_decoder(decoder).map_err(decode_err)?;
    from_dynamic(img)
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
    let samples: Vec<f32> = if bit_depth == 8 {
        img.as_bytes().iter().map(|&v| f32::from(v)).collect()
    } else {
        let scale = 255.0 / 65535.0;
        let data: &[u16] = match &img {
            DynamicImage::ImageLuma16(b) => b.as_raw(),
            DynamicImage::ImageLumaA16(b) => b.as_raw(),
            DynamicImage::ImageRgb16(b) => b.as_raw(),
            DynamicImage::ImageRgba16(b) => b.as_raw(),
            _ => unreachable!("bit depth 16 is only set for 16-bit buffers"),
        };
        data.iter()
            .map(|&v| (f64::from(v) * scale) as f32)
            .collect()
    };
    let planes: Vec<Vec<f32>> = (0..channels)
        .map(|c| samples.iter().skip(c).step_by(channels).copied().collect())
        .collect();
    let mut planes = planes;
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
    let img = image.to_transfer(Transfer::Srgb255);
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
