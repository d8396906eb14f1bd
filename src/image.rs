//! The one internal image type: planar `f32`, any number of colour channels, optional alpha.
//!
//! Every algorithm works on this type and never sees a file format. Values are either
//! display-encoded on the 0–255 scale (what PNG stores, docs/algorithm.md 1.7) or linear
//! radiance (what EXR stores); [`Transfer`] says which, and the writers convert between them.

use crate::error::{Error, Result};

/// How the values of the colour planes relate to light.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Transfer {
    /// sRGB-encoded values on the 0–255 scale (8-bit `v`, 16-bit `v·255/65535`); alpha is on
    /// the same 0–255 scale.
    Srgb255,
    /// Linear values as stored in an EXR file; alpha is on the 0–1 scale.
    Linear,
}

/// A per-sample conversion.
type ValueMap = fn(f32) -> f32;

/// A planar image: `color[c][y * width + x]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Pixels per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// One plane per colour channel (1 for gray, 3 for RGB), each `width * height` long.
    pub color: Vec<Vec<f32>>,
    /// Alpha, carried beside the colour and never filtered.
    pub alpha: Option<Vec<f32>>,
    /// How the values encode light.
    pub transfer: Transfer,
}

impl Image {
    /// Builds an image, checking that every plane has `width * height` values.
    pub fn new(
        width: usize,
        height: usize,
        color: Vec<Vec<f32>>,
        alpha: Option<Vec<f32>>,
        transfer: Transfer,
    ) -> Result<Self> {
        let n = width
            .checked_mul(height)
            .ok_or_else(|| Error::InvalidParameter(format!("{width}x{height} overflows")))?;
        if color.is_empty() {
            return Err(Error::InvalidParameter(
                "an image needs at least one colour channel".into(),
            ));
        }
        if color.iter().chain(alpha.iter()).any(|p| p.len() != n) {
            return Err(Error::InvalidParameter(format!(
                "every plane of a {width}x{height} image must hold {n} values"
            )));
        }
        Ok(Image {
            width,
            height,
            color,
            alpha,
            transfer,
        })
    }

    /// The same size, alpha and transfer with no colour planes, for building a result.
    pub fn clone_without_color(&self) -> Image {
        Image {
            width: self.width,
            height: self.height,
            color: Vec::new(),
            alpha: self.alpha.clone(),
            transfer: self.transfer,
        }
    }

    /// Number of pixels (`width * height`).
    pub fn pixels(&self) -> usize {
        self.width * self.height
    }

    /// A short name for the channel layout, for messages: `gray`, `gray+alpha`, `RGB`, `RGBA`.
    pub fn layout_name(&self) -> String {
        let base = match self.color.len() {
            1 => "gray".to_string(),
            3 => "RGB".to_string(),
            n => format!("{n}-channel"),
        };
        match (&self.alpha, self.color.len()) {
            (None, _) => base,
            (Some(_), 3) => "RGBA".into(),
            (Some(_), _) => format!("{base}+alpha"),
        }
    }

    /// The same picture with its values expressed in `transfer`.
    ///
    /// `Srgb255 → Linear` applies the sRGB decoding curve to `v/255`; `Linear → Srgb255`
    /// clamps to 0–1 and applies the sRGB encoding curve, times 255. Alpha is only rescaled.
    pub fn to_transfer(&self, transfer: Transfer) -> Image {
        if transfer == self.transfer {
            return self.clone();
        }
        let (color_fn, alpha_fn): (ValueMap, ValueMap) = match transfer {
            Transfer::Linear => (|v| crate::color::srgb_to_linear(v / 255.0), |a| a / 255.0),
            Transfer::Srgb255 => (
                |v| crate::color::linear_to_srgb(v) * 255.0,
                |a| a.clamp(0.0, 1.0) * 255.0,
            ),
        };
        Image {
            width: self.width,
            height: self.height,
            color: self
                .color
                .iter()
                .map(|p| p.iter().map(|&v| color_fn(v)).collect())
                .collect(),
            alpha: self
                .alpha
                .as_ref()
                .map(|p| p.iter().map(|&v| alpha_fn(v)).collect()),
            transfer,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn new_checks_plane_lengths() {
        assert!(Image::new(2, 2, vec![vec![0.0; 4]], None, Transfer::Linear).is_ok());
        assert!(Image::new(2, 2, vec![vec![0.0; 3]], None, Transfer::Linear).is_err());
        assert!(Image::new(
            2,
            2,
            vec![vec![0.0; 4]],
            Some(vec![1.0; 5]),
            Transfer::Linear
        )
        .is_err());
        assert!(Image::new(2, 2, vec![], None, Transfer::Linear).is_err());
    }

    #[test]
    fn transfer_round_trip_keeps_8bit_values() {
        let vals: Vec<f32> = (0..=255).map(|v| v as f32).collect();
        let img = Image::new(
            256,
            1,
            vec![vals.clone()],
            Some(vals.clone()),
            Transfer::Srgb255,
        )
        .unwrap();
        let back = img
            .to_transfer(Transfer::Linear)
            .to_transfer(Transfer::Srgb255);
        for (a, b) in vals.iter().zip(&back.color[0]) {
            assert!((a - b).abs() < 1e-3, "{a} vs {b}");
        }
        assert_eq!(img.to_transfer(Transfer::Linear).alpha.unwrap()[255], 1.0);
    }
}
