//! Feature buffers a renderer writes beside the beauty (albedo, normals), which guide the
//! default preset's weights (docs/algorithm.md section 4), and its motion vectors, which
//! temporal filtering follows (section 5).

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
    /// Motion vectors, for temporal filtering ([`crate::denoise_temporal`]; a single frame
    /// ignores them): 4 planes, in pixels, x to the right and y down: `(dx, dy)` to the
    /// previous frame, then to the next one. Pixel p of this frame shows what the previous
    /// frame shows at p + (dx, dy) of the first pair, and the next frame at p + the second.
    /// Non-finite vectors are read as no motion.
    pub motion: Option<Vec<Vec<f32>>>,
}

impl Guides {
    /// No guides: the plain method.
    pub const NONE: Guides = Guides {
        albedo: None,
        normal: None,
        motion: None,
    };

    /// Whether any guide is given.
    pub fn is_empty(&self) -> bool {
        !self.has_features() && self.motion.is_none()
    }

    /// Whether an albedo or a normal pass is given: what weighs the second pass.
    pub fn has_features(&self) -> bool {
        self.albedo.is_some() || self.normal.is_some()
    }

    /// Checks that the albedo and normal have 3 planes, the motion 4, each of
    /// `width × height` finite-or-not samples.
    pub fn check(&self, width: usize, height: usize) -> Result<()> {
        for (name, planes, n) in [
            ("albedo", &self.albedo, 3),
            ("normal", &self.normal, 3),
            ("motion", &self.motion, 4),
        ] {
            if let Some(planes) = planes {
                if planes.len() != n {
                    return Err(Error::Mismatch(format!(
                        "the {name} pass has {} channels, not {n}",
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
