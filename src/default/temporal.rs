//! Temporal filtering's guide (docs/algorithm.md section 5): the second pass of a frame of a
//! sequence compares every sample, its own frame's and its neighbours', with a guide
//! that is the mean of the frames' first-pass results where they match the centre's.
//!
//! Each frame's first pass leaves its own residual, independent of its neighbours'; a
//! guide from one frame alone makes samples from other frames look less alike than they
//! are, and its residual passes into the output as flicker. Merged where they match (the
//! same photometric weight as the passes', exp(−L1 distance / (σ_I · noise))), the guide
//! is cleaner on what stands still and stays the centre's own where something moved.

use super::pass::exp_neg;
use super::planes::Padded;
use rayon::prelude::*;

/// The centre's first-pass result `centre` merged with its neighbours' (`others`, each as
/// many planes as `centre`, padded alike) pixel by pixel: each neighbour weighs
/// exp(−Σ_c |g_o − g| · inv_sigma), the centre 1. The padding stays zero.
pub(crate) fn merged_guide(
    centre: &[Padded],
    others: &[&[Padded]],
    inv_sigma: &[f32],
) -> Vec<Padded> {
    let (w, h, pad) = (centre[0].width, centre[0].height, centre[0].pad);
    let nc = centre.len();
    let mut out: Vec<Padded> = (0..nc).map(|_| Padded::zeros(w, h, pad)).collect();
    let stride = centre[0].stride;
    let mut rows: Vec<Vec<&mut [f32]>> = (0..h).map(|_| Vec::with_capacity(nc)).collect();
    for plane in out.iter_mut() {
        for (y, r) in plane.rows_mut().into_iter().enumerate() {
            rows[y].push(r);
        }
    }
    rows.into_par_iter().enumerate().for_each(|(y, mut row)| {
        let base = (y + pad) * stride + pad;
        let mut sum = vec![0f32; nc];
        for x in 0..w {
            let i = base + x;
            let s = inv_sigma[y * w + x];
            for (c, v) in sum.iter_mut().enumerate() {
                *v = centre[c].data[i];
            }
            let mut total = 1f32;
            for o in others {
                let mut d = 0f32;
                for c in 0..nc {
                    d += (o[c].data[i] - centre[c].data[i]).abs();
                }
                let wt = exp_neg(d * s);
                total += wt;
                for (c, v) in sum.iter_mut().enumerate() {
                    *v += wt * o[c].data[i];
                }
            }
            for (c, r) in row.iter_mut().enumerate() {
                r[x] = sum[c] / total;
            }
        }
    });
    out
}
