//! The render passes as feature planes of the filtering passes (docs/algorithm.md section 4):
//! albedo held to [0, 1], normals made unit length, each divided by a scale, so that a
//! neighbour's weight falls with its feature distance from the centre.
//!
//! The scale grows with the frame's noise: at low sample counts the passes are as noisy as
//! the beauty (they come from the same few samples), so they may only separate what
//! differs clearly; at high counts they are clean and keep fine texture apart.

use super::planes::Padded;
use crate::guides::Guides;

/// The albedo's scale is this many times the frame's median noise level (in z units, about
/// 0.34 at 2 spp and 0.08 at 32 spp on the box-filtered checker fixture).
const ALBEDO_PER_NOISE: f32 = 4.5;
/// The albedo's scale is at least this (reflectance, summed over the three channels).
const ALBEDO_MIN: f32 = 0.4;
/// ... and at most this.
const ALBEDO_MAX: f32 = 2.0;
/// The normals' scale (L1 distance of unit vectors): loose, since normals change smoothly
/// over curved surfaces, which the passes should still average across.
const NORMAL_SCALE: f32 = 1.0;

/// The feature planes of one frame, ready for the passes.
pub(crate) struct Features {
    /// Albedo (3 planes, if given) then normals (3, if given), each divided by its scale,
    /// padded like the values.
    pub(crate) planes: Vec<Padded>,
    /// Albedo samples that were outside [0, 1] (or not finite).
    pub(crate) albedo_clamped: usize,
}

impl Features {
    /// No feature planes.
    pub(crate) fn none() -> Features {
        Features {
            planes: Vec::new(),
            albedo_clamped: 0,
        }
    }

    /// The feature planes of `guides` for a `width × height` frame with a border of `pad`,
    /// whose median noise level (in z units) is `noise`.
    pub(crate) fn new(
        guides: &Guides,
        (width, height): (usize, usize),
        pad: usize,
        noise: f32,
    ) -> Features {
        let mut planes = Vec::new();
        let mut albedo_clamped = 0;
        if let Some(albedo) = &guides.albedo {
            albedo_clamped = albedo
                .iter()
                .flatten()
                .filter(|v| !(0.0..=1.0).contains(*v))
                .count();
            let scale = (ALBEDO_PER_NOISE * noise).clamp(ALBEDO_MIN, ALBEDO_MAX);
            let inv = 1.0 / scale;
            planes.extend(albedo.iter().map(|p| {
                Padded::map(p, width, height, pad, |v| {
                    // NaN to 0, the rest held to [0, 1]
                    inv * if v >= 0.0 { v.min(1.0) } else { 0.0 }
                })
            }));
        }
        if let Some(normal) = &guides.normal {
            let inv = 1.0 / NORMAL_SCALE;
            let unit = unit_normals(normal, width * height);
            planes.extend(
                unit.iter()
                    .map(|p| Padded::map(p, width, height, pad, |v| v * inv)),
            );
        }
        Features {
            planes,
            albedo_clamped,
        }
    }
}

/// Normals of unit length; a zero, non-finite or vanishing vector (a miss) becomes 0.
fn unit_normals(normal: &[Vec<f32>], n: usize) -> Vec<Vec<f32>> {
    let mut out = vec![vec![0f32; n]; 3];
    for i in 0..n {
        let v = [normal[0][i], normal[1][i], normal[2][i]];
        let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if len.is_finite() && len > 1e-6 {
            for (o, v) in out.iter_mut().zip(v) {
                o[i] = v / len;
            }
        }
    }
    out
}

/// The median noise level of a frame, in z units, from the passes' `1 / (σ_I · level)`.
pub(crate) fn median_noise(inv_sigma: &[f32], sigma_i: f32) -> f32 {
    let mut levels: Vec<f32> = inv_sigma.iter().map(|v| 1.0 / (v * sigma_i)).collect();
    if levels.is_empty() {
        return 0.0;
    }
    let mid = levels.len() / 2;
    let (_, m, _) = levels.select_nth_unstable_by(mid, f32::total_cmp);
    *m
}
