//! Feature buffers a renderer writes beside the beauty (albedo, normals), which guide the
//! default preset's weights (docs/algorithm.md section 4).

use crate::error::{Error, Result};

/// Feature buffers for one frame, each the beauty's size, row-major like [`crate::Image`]'s
/// planes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Guides {
    /// Albedo: 3 planes (R, G, B), linear reflectance; values outside [0, 1] are clamped
    /// (and counted in [`crate::Summary::albedo_clamped`]).
    pub albedo: Option<Vec<Vec<f32>>>,
    /// Normals: 3 planes (X, Y, Z) in any space, of any length; a zero vector means "no
    /// surface" (a miss).
    pub normal: Option<Vec<Vec<f32>>>,
}

impl Guides {
    /// No guides: the plain method.
    pub const NONE: Guides = Guides {
        albedo: None,
        normal: None,
    };

    /// Whether any guide is given.
    pub fn is_empty(&self) -> bool {
        self.albedo.is_none() && self.normal.is_none()
    }

    /// Checks that every guide has 3 planes of `width × height` finite-or-not samples.
    pub fn check(&self, width: usize, height: usize) -> Result<()> {
        for (name, planes) in [("albedo", &self.albedo), ("normal", &self.normal)] {
            if let Some(planes) = planes {
                if planes.len() != 3 {
                    return Err(Error::Mismatch(format!(
                        "the {name} pass has {} channels, not 3",
                        planes.len()
                    )));
                }
                if let Some(p) = planes.iter().find(|p| p.len() != width * height) {
                    return Err(Error::Mismatch(format!(
                        "the {name} pass has {} samples per channel; the image has {width}x{height}",
                        p.len()
                    )));
                }
            }
        }
        Ok(())
    }
}
