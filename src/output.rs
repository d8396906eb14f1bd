//! What a run gives back, whichever preset ran: the image, its masks and a [`Summary`].

use crate::image::Image;
use crate::sanitize::Counts;

/// What a run found, for the summary line and for scripts.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Summary {
    /// Width of the image.
    pub width: usize,
    /// Height of the image.
    pub height: usize,
    /// Pixels where at least one channel was flagged noisy.
    pub noisy_pixels: usize,
    /// Pixels where at least one channel was a firefly.
    pub firefly_pixels: usize,
    /// Samples (pixel × channel) that were NaN or ±Inf.
    pub non_finite: usize,
    /// Finite samples below 0.
    pub negative: usize,
    /// Albedo samples outside [0, 1], clamped ([`crate::Guides`]).
    pub albedo_clamped: usize,
    /// Neighbouring frames whose samples were taken (temporal filtering,
    /// [`crate::denoise_temporal`]); 0 for a frame filtered alone.
    pub neighbour_frames: usize,
    /// Of those, the ones moved onto the frame along the render's motion vectors
    /// ([`crate::Guides::motion`]) rather than by the motion search.
    pub motion_vectors: usize,
}

impl Summary {
    /// The summary of a run from its 0/255 masks and the hygiene counts.
    pub(crate) fn from_masks(
        width: usize,
        height: usize,
        noisy_mask: &[u8],
        firefly_mask: &[u8],
        counts: Counts,
    ) -> Summary {
        Summary {
            width,
            height,
            noisy_pixels: count_set(noisy_mask),
            firefly_pixels: count_set(firefly_mask),
            non_finite: counts.non_finite,
            negative: counts.negative,
            albedo_clamped: 0,
            neighbour_frames: 0,
            motion_vectors: 0,
        }
    }

    /// Share of noisy pixels, in percent.
    pub fn noisy_percent(&self) -> f64 {
        let n = self.width * self.height;
        if n == 0 {
            0.0
        } else {
            100.0 * self.noisy_pixels as f64 / n as f64
        }
    }
}

/// The output of [`crate::denoise`].
#[derive(Clone, Debug)]
pub struct Denoised {
    /// The denoised image: the input's layout, transfer and alpha.
    pub image: Image,
    /// 255 where any channel was noisy, else 0; row-major, one byte per pixel.
    pub noisy_mask: Vec<u8>,
    /// 255 where any channel was a firefly, else 0.
    pub firefly_mask: Vec<u8>,
    /// What the run found.
    pub summary: Summary,
}

impl Denoised {
    /// The output of a run on `input`: its colour planes replaced by `color` (alpha and
    /// transfer kept), with the masks and the summary they give.
    pub(crate) fn new(
        input: &Image,
        color: Vec<Vec<f32>>,
        noisy_mask: Vec<u8>,
        firefly_mask: Vec<u8>,
        counts: Counts,
    ) -> Denoised {
        let summary = Summary::from_masks(
            input.width,
            input.height,
            &noisy_mask,
            &firefly_mask,
            counts,
        );
        Denoised {
            image: Image {
                color,
                ..input.clone_without_color()
            },
            noisy_mask,
            firefly_mask,
            summary,
        }
    }
}

/// How many bytes of `mask` are not 0. Counted in bytes, 255 at a time: as a `usize` per
/// byte the count took about a cycle a byte (two bytes to a vector on the baseline x86 build).
pub(crate) fn count_set(mask: &[u8]) -> usize {
    mask.chunks(255)
        .map(|c| usize::from(c.iter().fold(0u8, |n, &b| n + u8::from(b != 0))))
        .sum()
}

/// Sets `acc` to 255 wherever `channel` is non-zero: the per-pixel union of per-channel masks.
pub(crate) fn merge_mask(acc: &mut [u8], channel: &[u8]) {
    // branch-free (`acc` holds 0 or 255), so that the loop vectorises: a frame's masks are
    // merged on one thread
    for (a, &c) in acc.iter_mut().zip(channel) {
        *a |= u8::from(c != 0).wrapping_neg();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn count_set_counts_every_non_zero_byte() {
        // mixed byte values and zeros, in lengths on and across the 255-byte chunks' edges
        for len in [0, 1, 254, 255, 256, 510, 511, 4099] {
            for seed in 0..4u32 {
                let mask: Vec<u8> = (0..len as u32)
                    .map(|i| {
                        let h = (i ^ seed.wrapping_mul(0x9e37_79b9)).wrapping_mul(0x85eb_ca6b);
                        if (h >> 7) % 3 == 0 {
                            0
                        } else {
                            (h >> 20) as u8
                        }
                    })
                    .collect();
                let slow = mask.iter().filter(|&&b| b != 0).count();
                assert_eq!(count_set(&mask), slow, "len {len} seed {seed}");
            }
        }
        assert_eq!(count_set(&[255; 1000]), 1000);
        assert_eq!(count_set(&[1; 255]), 255);
        // every byte value once: all but the 0
        assert_eq!(count_set(&(0..=255u8).collect::<Vec<_>>()), 255);
    }
}
