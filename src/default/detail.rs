//! The guide's detail (docs/algorithm.md 3.5): without render passes, the first pass's
//! result (the second pass's guide) is moved towards a sharper estimate where the two
//! differ by more than the noise explains. The first pass averages a fixed 7×7 window
//! with spatial weight β^(−d); where the noise is low against the texture (brick, a wood
//! grain, a checker at 16–32 samples per pixel) that blurs texture out of the guide, and
//! the second pass, whose photometric weights read the guide, then blurs it out of the
//! image too. The sharp estimate is the same pass with spatial weight β^(−3d), made in
//! the same loop ([`super::pass::Outputs::sharp`]).

use super::pass::Chunks;
use super::planes::{box_column, box_row, Edges};
#[cfg(test)]
use super::planes::{box_mean_in_place, Padded};
use rayon::prelude::*;
use std::collections::VecDeque;

/// The squared difference of the two estimates is averaged over this radius (7×7, the
/// noise level's window, 3.4).
pub(crate) const DETAIL_RADIUS: usize = 3;
/// Below this mean squared difference, in units of the squared local noise level, the
/// guide stays as it is; from [`FULL_FROM`] on it is the sharp estimate, and linearly in
/// between. Where the difference is noise alone it is about 0.04–0.07 (measured on the
/// fixtures, Mitsuba's box filter and Cycles' Blackman-Harris alike).
pub(crate) const DETAIL_FROM: f32 = 0.1;
/// See [`DETAIL_FROM`].
pub(crate) const FULL_FROM: f32 = 0.25;

/// The measure of texture q per pixel (unpadded): the 7×7 mean (cut to the image) of the
/// squared difference of `guide` and `sharp` (padded, in z), averaged over the channels,
/// divided by the square of the pixel's noise level, `1 / (σ_I · ι)` with ι from
/// `inv_sigma` (unpadded); 0 where that is not a number (a σ_I too large for f32 makes ι 0
/// and σ_I infinite). [`keep_detail`] moves the guide by it, and the non-local pass (3.5)
/// gives way by it. The preset makes it chunk by chunk ([`Detail`]); this is its twin over
/// whole planes, for the tests.
#[cfg(test)]
pub(crate) fn texture(
    guide: &[Padded],
    sharp: &[Padded],
    inv_sigma: &[f32],
    sigma_i: f32,
) -> Vec<f32> {
    let Some(first) = guide.first() else {
        return Vec::new();
    };
    let (width, height) = (first.width, first.height);
    if width == 0 || height == 0 {
        return Vec::new();
    }
    let nc = guide.len() as f32;
    let mut d2 = vec![0f32; width * height];
    {
        let guide_rows: Vec<Vec<&[f32]>> = guide.iter().map(Padded::rows).collect();
        let sharp_rows: Vec<Vec<&[f32]>> = sharp.iter().map(Padded::rows).collect();
        d2.par_chunks_exact_mut(width)
            .enumerate()
            .for_each(|(y, row)| {
                for (g, s) in guide_rows.iter().zip(&sharp_rows) {
                    for ((o, g), s) in row.iter_mut().zip(g[y]).zip(s[y]) {
                        let e = g - s;
                        *o += e * e;
                    }
                }
                row.iter_mut().for_each(|o| *o /= nc);
            });
    }
    // the mean over d2's own plane: a plane less beside the first pass's planes, where
    // the frame's memory peaks
    let mut tmp = vec![0f32; width * height];
    box_mean_in_place(&mut d2, width, height, DETAIL_RADIUS, Edges::Cut, &mut tmp);
    drop(tmp);
    let mut mean = d2;
    mean.par_iter_mut()
        .zip(inv_sigma.par_iter())
        .for_each(|(m, &inv)| {
            let l = sigma_i * inv;
            let q = *m * l * l;
            *m = if q.is_nan() { 0.0 } else { q };
        });
    mean
}

/// Moves each pixel of `guide` (padded, in z) towards `sharp` (padded alike) by
/// `t = clamp((q − DETAIL_FROM) / (FULL_FROM − DETAIL_FROM), 0, 1)`, q from `texture`
/// ([`texture`] of the two). The preset does it chunk by chunk ([`Detail`]); this is its
/// twin over whole planes, for the tests.
#[cfg(test)]
pub(crate) fn keep_detail(guide: &mut [Padded], sharp: &[Padded], texture: &[f32]) {
    let Some(first) = guide.first() else {
        return;
    };
    let width = first.width;
    if width == 0 {
        return;
    }
    for (g, s) in guide.iter_mut().zip(sharp) {
        g.rows_mut()
            .into_par_iter()
            .zip(s.rows().into_par_iter())
            .enumerate()
            .for_each(|(y, (g, s))| {
                let q = &texture[y * width..][..width];
                for ((g, &s), &q) in g.iter_mut().zip(s).zip(q) {
                    let t = share(q);
                    *g += t * (s - *g);
                }
            });
    }
}

/// [`texture`] and [`keep_detail`] made chunk by chunk as the first pass writes its
/// results over its guide ([`super::pass::run_over_guide`]), with the same bits: a chunk's
/// squared differences when it is filtered, and its measure of texture and its move
/// towards the sharp estimate just before it is written, once the next chunk, which holds
/// the last rows its 7×7 means read, is filtered too. The frame then holds neither the
/// sharp result nor the differences as whole planes, only the chunks in flight.
pub(crate) struct Detail<'a> {
    inv_sigma: &'a [f32],
    sigma_i: f32,
    width: usize,
    height: usize,
    /// Per chunk whose rows a later chunk's 7×7 means still read, its first row and, per
    /// pixel, the squared difference of the two estimates averaged over the channels: at
    /// most three chunks, never the frame.
    d2: VecDeque<(usize, Vec<f32>)>,
    /// Buffers of chunks no longer read, for the next ones.
    spare: Vec<Vec<f32>>,
    /// The measure of texture per pixel, as rows are finished.
    texture: Vec<f32>,
}

impl<'a> Detail<'a> {
    /// For a frame `width × height` whose `1 / (σ_I · ι)` per pixel is `inv_sigma`.
    pub(crate) fn new(inv_sigma: &'a [f32], sigma_i: f32, width: usize, height: usize) -> Self {
        Detail {
            inv_sigma,
            sigma_i,
            width,
            height,
            d2: VecDeque::new(),
            spare: Vec::new(),
            texture: vec![0f32; width * height],
        }
    }

    /// The measure of texture, once every chunk is finished ([`texture`]).
    pub(crate) fn into_texture(self) -> Vec<f32> {
        self.texture
    }
}

impl Chunks for Detail<'_> {
    fn filtered(&mut self, y0: usize, rows: usize, results: &[Vec<f32>], sharp: &[Vec<f32>]) {
        let w = self.width;
        let nc = results.len() as f32;
        let mut d2 = self.spare.pop().unwrap_or_default();
        d2.clear();
        d2.resize(rows * w, 0.0);
        d2.par_chunks_exact_mut(w).enumerate().for_each(|(k, row)| {
            for (g, s) in results.iter().zip(sharp) {
                let (g, s) = (&g[k * w..][..w], &s[k * w..][..w]);
                for ((o, g), s) in row.iter_mut().zip(g).zip(s) {
                    let e = g - s;
                    *o += e * e;
                }
            }
            row.iter_mut().for_each(|o| *o /= nc);
        });
        self.d2.push_back((y0, d2));
    }

    fn finish(&mut self, y0: usize, rows: usize, results: &mut [Vec<f32>], sharp: &[Vec<f32>]) {
        let (w, h, r) = (self.width, self.height, DETAIL_RADIUS);
        // the row means of the rows the chunk's 7×7 means read
        let (a, b) = (y0.saturating_sub(r), (y0 + rows + r).min(h));
        let mut means = vec![0f32; (b - a) * w];
        let d2 = &self.d2;
        let d2_row = |yy: usize| -> &[f32] {
            let (c0, rows) = d2
                .iter()
                .find(|(c0, rows)| (*c0..c0 + rows.len() / w).contains(&yy))
                .expect("the chunks a chunk's means read are filtered and kept");
            &rows[(yy - c0) * w..][..w]
        };
        means
            .par_chunks_exact_mut(w)
            .enumerate()
            .for_each(|(k, row)| box_row(d2_row(a + k), r, Edges::Cut, row));
        let at = |yy: usize| &means[(yy - a) * w..][..w];
        let (inv_sigma, sigma_i) = (self.inv_sigma, self.sigma_i);
        let texture = &mut self.texture[y0 * w..(y0 + rows) * w];
        texture
            .par_chunks_exact_mut(w)
            .enumerate()
            .for_each(|(k, row)| {
                let y = y0 + k;
                box_column(at, y, h, r, Edges::Cut, row, |v| v);
                for (m, &inv) in row.iter_mut().zip(&inv_sigma[y * w..][..w]) {
                    let l = sigma_i * inv;
                    let q = *m * l * l;
                    *m = if q.is_nan() { 0.0 } else { q };
                }
            });
        let texture = &*texture;
        for (g, s) in results.iter_mut().zip(sharp) {
            g[..rows * w]
                .par_chunks_exact_mut(w)
                .zip(s[..rows * w].par_chunks_exact(w))
                .enumerate()
                .for_each(|(k, (g, s))| {
                    let q = &texture[k * w..][..w];
                    for ((g, &s), &q) in g.iter_mut().zip(s).zip(q) {
                        let t = share(q);
                        *g += t * (s - *g);
                    }
                });
        }
        // the next chunk's means read from r rows above it on
        let next_reads = (y0 + rows).saturating_sub(r);
        while let Some((c0, rows)) = self.d2.front() {
            if c0 + rows.len() / w.max(1) > next_reads {
                break;
            }
            let (_, rows) = self.d2.pop_front().expect("a front");
            self.spare.push(rows);
        }
    }
}

// the next chunk must hold every row a chunk's 7×7 means read below it
const _: () = assert!(super::pass::CHUNK_ROWS >= DETAIL_RADIUS);

/// How far towards the sharp estimate a pixel with the measure `q` moves.
#[inline(always)]
fn share(q: f32) -> f32 {
    ramp(q, DETAIL_FROM, FULL_FROM)
}

/// `clamp((q − from) / (full − from), 0, 1)`, and 0 where that is not a number.
#[inline(always)]
pub(crate) fn ramp(q: f32, from: f32, full: f32) -> f32 {
    let t = (q - from) / (full - from);
    if t > 0.0 {
        t.min(1.0)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::default::testing::planes;

    fn padded(planes: &[Vec<f32>], width: usize, height: usize) -> Vec<Padded> {
        planes
            .iter()
            .map(|p| Padded::map(p, width, height, 4, |v| v))
            .collect()
    }

    /// A guide, a sharp estimate and noise levels that put q on both sides of the ramp
    /// and on it, from `seed`.
    fn inputs(width: usize, height: usize, seed: u64) -> [Vec<Vec<f32>>; 3] {
        let inv = planes(width, height, 1, seed + 2)[0]
            .iter()
            .map(|v| 0.2 + 2.0 * v.min(1.0))
            .collect();
        [
            planes(width, height, 3, seed),
            planes(width, height, 3, seed + 1),
            vec![inv],
        ]
    }

    /// The slow twin: each pixel on its own, in f64.
    #[test]
    fn keep_detail_matches_slow_twin() {
        let (width, height) = (19, 13);
        let [g, s, inv] = inputs(width, height, 21);
        let inv = &inv[0];
        let sigma_i = 2.1f32;
        let mut guide = padded(&g, width, height);
        let sp = padded(&s, width, height);
        let measured = texture(&guide, &sp, inv, sigma_i);
        keep_detail(&mut guide, &sp, &measured);
        let (mut low, mut high, mut between) = (0, 0, 0);
        for y in 0..height {
            for x in 0..width {
                let (mut sum, mut count) = (0f64, 0f64);
                for yy in y.saturating_sub(3)..(y + 4).min(height) {
                    for xx in x.saturating_sub(3)..(x + 4).min(width) {
                        let j = yy * width + xx;
                        sum += (0..3)
                            .map(|c| (f64::from(g[c][j]) - f64::from(s[c][j])).powi(2))
                            .sum::<f64>()
                            / 3.0;
                        count += 1.0;
                    }
                }
                let i = y * width + x;
                let level = 1.0 / (f64::from(sigma_i) * f64::from(inv[i]));
                let q = sum / count / (level * level);
                let got = f64::from(measured[i]);
                assert!(
                    (got - q).abs() <= 1e-4 * q.max(1e-2),
                    "({x}, {y}): q {got} against {q}"
                );
                let t = ((q - 0.1) / 0.15).clamp(0.0, 1.0);
                if t == 0.0 {
                    low += 1;
                } else if t == 1.0 {
                    high += 1;
                } else {
                    between += 1;
                }
                for c in 0..3 {
                    let want = f64::from(g[c][i]) + t * (f64::from(s[c][i]) - f64::from(g[c][i]));
                    let got = f64::from(guide[c].data[guide[c].at(x, y)]);
                    assert!(
                        (got - want).abs() <= 1e-4 * want.abs().max(1e-2),
                        "({x}, {y}) plane {c}: {got} against {want}"
                    );
                }
            }
        }
        assert!(low > 0 && high > 0 && between > 0, "{low} {high} {between}");
    }

    /// [`Detail`] fed chunk by chunk, in the order a pass over its guide feeds it (a chunk
    /// finished once the next is filtered), gives the bits of [`texture`] and
    /// [`keep_detail`] over the whole planes, holding the differences of two chunks at a
    /// time between calls.
    #[test]
    fn detail_by_chunks_is_the_whole_planes_twin_bit_for_bit() {
        for (width, height) in [(19, 13), (7, 40), (5, 3), (1, 9)] {
            let [g, s, inv] = inputs(width, height, 31);
            let inv = &inv[0];
            let sigma_i = 2.1f32;
            let mut guide = padded(&g, width, height);
            let sp = padded(&s, width, height);
            let want_q = texture(&guide, &sp, inv, sigma_i);
            keep_detail(&mut guide, &sp, &want_q);
            let bits = |v: &[f32]| v.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            // chunks of one row up to more than the frame; at least the 7×7 means' radius
            // in the preset, so the ones below it only check the order of the calls
            for chunk in [DETAIL_RADIUS, 4, 5, 64] {
                let mut detail = Detail::new(inv, sigma_i, width, height);
                let rows = |planes: &[Vec<f32>], y0: usize, n: usize| -> Vec<Vec<f32>> {
                    planes
                        .iter()
                        .map(|p| p[y0 * width..(y0 + n) * width].to_vec())
                        .collect()
                };
                let mut got = vec![0f32; 3 * width * height];
                let mut pending: Option<(usize, usize)> = None;
                let mut finish = |detail: &mut Detail, (y0, n): (usize, usize)| {
                    let mut results = rows(&g, y0, n);
                    detail.finish(y0, n, &mut results, &rows(&s, y0, n));
                    // the chunk finished and the next are all it keeps of the differences
                    assert!(detail.d2.len() <= 2, "{} chunks kept", detail.d2.len());
                    for (c, r) in results.iter().enumerate() {
                        got[(c * height + y0) * width..][..n * width].copy_from_slice(r);
                    }
                };
                for y0 in (0..height).step_by(chunk) {
                    let n = chunk.min(height - y0);
                    detail.filtered(y0, n, &rows(&g, y0, n), &rows(&s, y0, n));
                    if let Some(done) = pending.take() {
                        finish(&mut detail, done);
                    }
                    pending = Some((y0, n));
                }
                if let Some(done) = pending {
                    finish(&mut detail, done);
                }
                let want: Vec<f32> = guide.iter().flat_map(|p| p.rows().concat()).collect();
                assert_eq!(
                    bits(&got),
                    bits(&want),
                    "{width}×{height}, chunks of {chunk}"
                );
                let q = detail.into_texture();
                assert_eq!(
                    bits(&q),
                    bits(&want_q),
                    "{width}×{height}, chunks of {chunk}"
                );
            }
        }
    }

    /// Where the two estimates differ by about the noise, the guide stays; where they
    /// differ by several noise levels (texture the smooth one blurred), it becomes the
    /// sharp one; the border samples are not touched.
    #[test]
    fn texture_goes_to_the_sharp_estimate_noise_does_not() {
        let (width, height) = (24, 16);
        let smooth = vec![vec![1.0f32; width * height]; 3];
        // left half: within 0.2 noise levels of the smooth guide; right half: 2 levels
        let level = 0.05f32;
        let sharp: Vec<Vec<f32>> = (0..3)
            .map(|c| {
                (0..width * height)
                    .map(|i| {
                        let (x, y) = (i % width, i / width);
                        let sign = if (x + y + c) % 2 == 0 { 1.0 } else { -1.0 };
                        1.0 + sign * level * if x < width / 2 { 0.2 } else { 2.0 }
                    })
                    .collect()
            })
            .collect();
        let sigma_i = 2.1;
        let inv = vec![1.0 / (sigma_i * level); width * height];
        let mut guide = padded(&smooth, width, height);
        let border_before = guide[0].data[0];
        let sp = padded(&sharp, width, height);
        let q = texture(&guide, &sp, &inv, sigma_i);
        keep_detail(&mut guide, &sp, &q);
        for y in 0..height {
            for (x, want) in [(2, 1.0), (width - 3, sharp[1][y * width + width - 3])] {
                let got = guide[1].data[guide[1].at(x, y)];
                assert_eq!(got, want, "({x}, {y})");
            }
        }
        assert_eq!(guide[0].data[0], border_before);
    }
}
