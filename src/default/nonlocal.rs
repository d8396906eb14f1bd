//! The non-local pass (docs/algorithm.md 3.5): without an albedo that carries information,
//! the second pass's result is averaged once more, over pixels up to 4 away whose 7×7
//! surroundings look alike in it. The second pass reads at most a 9×9 window, and on a
//! flat wall lit indirectly its result keeps the noise its window could not average away;
//! a patch of that result is a far better witness of what a pixel should be than the
//! noisy pixel itself, so patches that match within the noise left take each other's
//! values. Where the guide's detail step (3.5) found texture standing above the noise,
//! the pass steps aside: there a patch shifted by a texel matches well enough to blur it.

use super::detail::ramp;
use super::pass::{exp_neg, nonlocal_band_on};
use super::planes::for_each_band;
use crate::cpu::Isa;
use rayon::prelude::*;

/// Offsets are taken this many pixels apart: neighbours one pixel off share the pixel
/// filter's footprint and their noise, and every other pixel out to [`SEARCH`] reached
/// further at half the offsets (on the 960×540 room +0.78 dB at 2 spp against +0.61 for
/// every pixel out to 3, measured on a prototype, docs/algorithm.md 3.5).
pub(crate) const STEP: usize = 2;
/// Search radius: offsets −4, −2, 0, 2, 4 along each axis, 24 neighbours.
pub(crate) const SEARCH: usize = 4;
/// Patch radius: 7×7 patches.
pub(crate) const PATCH: usize = 3;
/// How far outside the image the pass reads.
const PAD: usize = SEARCH + PATCH;
/// The noise a patch of the second pass's result is taken to keep, as a fraction of the
/// pixel's noise level (3.4): patches whose mean squared difference (in z) is within
/// twice its square count fully.
pub(crate) const TOLERANCE: f32 = 0.3;
/// The detail step's measure q (its mean squared difference in squared noise levels,
/// [`super::detail::texture`]) from which the pass gives way, fully from
/// [`TEXTURE_FULL`]: where the difference is noise alone it is about 0.04–0.07.
pub(crate) const TEXTURE_FROM: f32 = 0.045;
/// See [`TEXTURE_FROM`].
pub(crate) const TEXTURE_FULL: f32 = 0.09;
/// How far the pass reads from a pixel: its neighbours' patches.
pub(crate) const REACH: usize = SEARCH + PATCH;
/// Output rows one task filters.
const BAND: usize = 16;
/// Columns of a band taken at once, so that a tile's sums stay in the nearest caches
/// while the offsets are walked.
const TILE: usize = 256;

/// The non-local pass over `values` (linear working values, one plane per channel,
/// unpadded), in place. `inv_level` is 1 / (σ_I · the noise level) per pixel (the passes'
/// ι, with `sigma_i` its σ_I), `texture` the detail step's q per pixel.
///
/// Each pixel p becomes the weighted mean of itself and its 24 neighbours p + δ,
/// δ ∈ {−4, −2, 0, 2, 4}² \ {0}: with D the mean over the 7×7 patch of the squared
/// difference of the luminance z (the mean over the channels of √value) between the
/// patches around p + δ and p, and σ = `TOLERANCE` (0.3) × the level,
/// `w = exp(−max(D / (2σ²) − 1, 0))`; p itself weighs 1, as much as a patch that
/// matches within the noise.
/// That mean then replaces p by the share `1 − clamp((q − TEXTURE_FROM) /
/// (TEXTURE_FULL − TEXTURE_FROM), 0, 1)`. Outside the image the edge repeats. (Public for
/// the benches, through `awam::bench`.)
pub fn non_local(
    values: &mut [Vec<f32>],
    width: usize,
    height: usize,
    inv_level: &[f32],
    sigma_i: f32,
    texture: &[f32],
) {
    non_local_on(
        Isa::detect(),
        values,
        width,
        height,
        inv_level,
        sigma_i,
        texture,
    );
}

/// [`non_local`] with its row loop built for `isa`.
pub(crate) fn non_local_on(
    isa: Isa,
    values: &mut [Vec<f32>],
    width: usize,
    height: usize,
    inv_level: &[f32],
    sigma_i: f32,
    texture: &[f32],
) {
    let nc = values.len();
    if nc == 0 || width == 0 || height == 0 {
        return;
    }
    let centre = Centre {
        inv_level,
        sigma_i,
        texture,
    };
    in_chunks(isa, CHUNK, values, width, height, &centre);
}

/// [`non_local_on`] of `centre` over `values`, `chunk` output rows at a time (at least
/// [`PAD`]; the bits do not depend on it).
fn in_chunks(
    isa: Isa,
    chunk: usize,
    values: &mut [Vec<f32>],
    width: usize,
    height: usize,
    centre: &Centre,
) {
    let nc = values.len();
    // each chunk's results wait until the next chunk's source holds the rows they replace
    let mut source = Source::empty(nc, width);
    let mut pending: Option<(usize, Vec<Vec<f32>>)> = None;
    let mut spare: Option<Vec<Vec<f32>>> = None;
    for y0 in (0..height).step_by(chunk) {
        let n = chunk.min(height - y0);
        source.hold(values, height, y0, n);
        if let Some((p0, done)) = pending.take() {
            write_back(values, width, p0, &done);
            spare = Some(done);
        }
        let mut out = spare
            .take()
            .unwrap_or_else(|| vec![vec![0f32; chunk * width]; nc]);
        out.iter_mut().for_each(|o| o.resize(n * width, 0.0));
        for_each_band(
            &mut out,
            width,
            BAND,
            || Scratch::new(nc),
            |scratch, b0, bn, rows| {
                nonlocal_band_on(isa, &source, centre, y0 + b0, bn, scratch, rows)
            },
        );
        pending = Some((y0, out));
    }
    if let Some((p0, done)) = pending {
        write_back(values, width, p0, &done);
    }
}

/// Output rows the pass filters at a time: it reads a chunk's values from a copy of the
/// rows the chunk reads ([`Source::hold`]), and writes its results back once the next
/// chunk's copy is made, so that the frame holds one chunk's copy and results beside
/// its planes, not a padded copy of every plane.
const CHUNK: usize = 8 * BAND;
// a chunk's results are read by the next chunk's copy at most
const _: () = assert!(CHUNK >= PAD);

/// `rows` (per plane, rows `width` long) over the planes `values` from row `y0`.
fn write_back(values: &mut [Vec<f32>], width: usize, y0: usize, rows: &[Vec<f32>]) {
    for (plane, rows) in values.iter_mut().zip(rows) {
        plane[y0 * width..][..rows.len()].copy_from_slice(rows);
    }
}

/// What the pass reads of each pixel as a centre, unpadded.
#[derive(Clone, Copy)]
pub(crate) struct Centre<'a> {
    inv_level: &'a [f32],
    sigma_i: f32,
    texture: &'a [f32],
}

/// The values and their luminance z of the rows one chunk of output rows reads, with
/// [`PAD`] samples on every side repeating the image's edge.
pub(crate) struct Source {
    values: Vec<Vec<f32>>,
    z: Vec<f32>,
    stride: usize,
    width: usize,
    /// The image row of the chunk's first output row: the copy's rows start [`PAD`] above.
    top: usize,
}

impl Source {
    /// A source for planes `width` wide that holds no rows yet.
    fn empty(nc: usize, width: usize) -> Source {
        Source {
            values: vec![Vec::new(); nc],
            z: Vec::new(),
            stride: width + 2 * PAD,
            width,
            top: 0,
        }
    }

    /// Holds what output rows `y0` to `y0 + n` read of `planes` (`height` rows): rows
    /// `y0 − PAD` to `y0 + n + PAD`, each clamped to the image, and PAD columns on either
    /// side, repeating the edge (those rows of [`super::planes::edge_replicated`]).
    fn hold(&mut self, planes: &[Vec<f32>], height: usize, y0: usize, n: usize) {
        let (width, stride) = (self.width, self.stride);
        let rows = n + 2 * PAD;
        let copy = |plane: &[f32], row: &mut [f32], k: usize| {
            let y = (y0 as isize + k as isize - PAD as isize).clamp(0, height as isize - 1);
            let inside = &mut row[PAD..][..width];
            inside.copy_from_slice(&plane[y as usize * width..][..width]);
            let (first, last) = (inside[0], inside[width - 1]);
            row[..PAD].iter_mut().for_each(|v| *v = first);
            row[PAD + width..].iter_mut().for_each(|v| *v = last);
        };
        for (held, plane) in self.values.iter_mut().zip(planes) {
            held.resize(stride * rows, 0.0);
            held.par_chunks_exact_mut(stride)
                .enumerate()
                .for_each(|(k, row)| copy(plane, row, k));
        }
        let inv_nc = 1.0 / planes.len() as f32;
        let values = &self.values;
        self.z.resize(stride * rows, 0.0);
        self.z
            .par_chunks_exact_mut(stride)
            .enumerate()
            .for_each(|(yy, row)| {
                for (c, plane) in values.iter().enumerate() {
                    let src = &plane[yy * stride..][..stride];
                    if c == 0 {
                        row.iter_mut().zip(src).for_each(|(o, &v)| *o = z_of(v));
                    } else {
                        row.iter_mut().zip(src).for_each(|(o, &v)| *o += z_of(v));
                    }
                }
                row.iter_mut().for_each(|o| *o *= inv_nc);
            });
        self.top = y0;
    }

    /// Row `y` of the image (from −PAD, within the rows held) of `plane`, from column
    /// −PAD.
    #[inline(always)]
    fn row<'a>(&self, plane: &'a [f32], y: isize) -> &'a [f32] {
        let start = (y + PAD as isize - self.top as isize) as usize * self.stride;
        &plane[start..start + self.stride]
    }
}

/// What the patch distance compares: √ of a working value (a negative one as 0).
#[inline(always)]
fn z_of(v: f32) -> f32 {
    v.max(0.0).sqrt()
}

/// The sum of seven consecutive samples from `s[0]`, in one fixed order.
#[inline(always)]
fn sum7(s: &[f32; 7]) -> f32 {
    ((s[0] + s[1]) + (s[2] + s[3])) + ((s[4] + s[5]) + s[6])
}

/// One task's buffers, for one tile of a band.
pub(crate) struct Scratch {
    /// Per row of the band and the [`PATCH`] rows on either side: a row's squared
    /// differences summed over seven columns.
    sums: Vec<[f32; TILE]>,
    /// One row's squared differences, [`PATCH`] columns wider on either side.
    row: Vec<f32>,
    /// Per pixel of the tile: the factor of D in the weight's exponent, the share of the
    /// mean the pixel takes, the weights' sum and the weighted sums of each plane.
    factor: Vec<f32>,
    share: Vec<f32>,
    den: Vec<f32>,
    acc: Vec<Vec<f32>>,
}

impl Scratch {
    fn new(nc: usize) -> Scratch {
        Scratch {
            sums: vec![[0f32; TILE]; BAND + 2 * PATCH],
            row: vec![0f32; TILE + 2 * PATCH],
            factor: vec![0f32; BAND * TILE],
            share: vec![0f32; BAND * TILE],
            den: vec![0f32; BAND * TILE],
            acc: vec![vec![0f32; BAND * TILE]; nc],
        }
    }
}

/// The `n` output rows from `y0` into `rows` (per plane, those rows one after the other),
/// a tile of columns at a time. Every pixel's sums run over the offsets in one fixed
/// order, and each of its terms is computed the same way whatever the band, the tile or
/// the instruction set the loops are vectorised for: the same bits on each.
#[inline(always)]
pub(crate) fn filter_band(
    s: &Source,
    centre: &Centre,
    y0: usize,
    n: usize,
    scratch: &mut Scratch,
    rows: &mut [&mut [f32]],
) {
    let width = s.width;
    let patch = ((2 * PATCH + 1) * (2 * PATCH + 1)) as f32;
    // exp(−max(D / (2σ²) − 1, 0)), σ = TOLERANCE / (σ_I ι), D a sum over the patch
    let half_inv_tol2 = 1.0 / (2.0 * TOLERANCE * TOLERANCE * patch);
    for x0 in (0..width).step_by(TILE) {
        let tw = TILE.min(width - x0);
        for r in 0..n {
            let at = (y0 + r) * width + x0;
            let (inv, q) = (&centre.inv_level[at..][..tw], &centre.texture[at..][..tw]);
            let f = &mut scratch.factor[r * TILE..][..tw];
            for (f, &inv) in f.iter_mut().zip(inv) {
                let l = centre.sigma_i * inv;
                // ι may be 0 (σ_I beyond f32) or held at f32::MAX: keep the factor finite
                *f = (l * l * half_inv_tol2).min(f32::MAX);
            }
            let share = &mut scratch.share[r * TILE..][..tw];
            for (t, &q) in share.iter_mut().zip(q) {
                *t = 1.0 - ramp(q, TEXTURE_FROM, TEXTURE_FULL);
            }
        }
        filter_tile(s, (y0, n), (x0, tw), scratch);
        let Scratch {
            acc, den, share, ..
        } = &*scratch;
        for (c, out) in rows.iter_mut().enumerate() {
            let plane = &s.values[c];
            for r in 0..n {
                let y = (y0 + r) as isize;
                let own = &s.row(plane, y)[PAD + x0..][..tw];
                let o = &mut out[r * width + x0..][..tw];
                let at = r * TILE;
                let (a, d, t) = (&acc[c][at..][..tw], &den[at..][..tw], &share[at..][..tw]);
                for ((((o, &v), &a), &d), &t) in o.iter_mut().zip(own).zip(a).zip(d).zip(t) {
                    // the centre weighs 1
                    let mean = (a + v) / (d + 1.0);
                    *o = v + t * (mean - v);
                }
            }
        }
    }
}

/// The sums of the tile of `tw` columns from `x0` and `n` rows from `y0`, into `scratch`.
#[inline(always)]
fn filter_tile(
    s: &Source,
    (y0, n): (usize, usize),
    (x0, tw): (usize, usize),
    scratch: &mut Scratch,
) {
    let Scratch {
        sums,
        row,
        factor,
        den,
        acc,
        ..
    } = scratch;
    let row = &mut row[..tw + 2 * PATCH];
    acc.iter_mut().for_each(|p| p[..n * TILE].fill(0.0));
    den[..n * TILE].fill(0.0);
    let (reach, step, p) = (SEARCH as isize, STEP, PATCH as isize);
    for dy in (-reach..=reach).step_by(step) {
        for dx in (-reach..=reach).step_by(step) {
            if dy == 0 && dx == 0 {
                continue;
            }
            // the squared differences of the rows y0 − 3 to y0 + n + 2, summed over
            // seven columns
            for (r, sum) in sums[..n + 2 * PATCH].iter_mut().enumerate() {
                let y = y0 as isize + r as isize - p;
                let first = PAD - PATCH + x0;
                let here = &s.row(&s.z, y)[first..][..tw + 2 * PATCH];
                let other =
                    &s.row(&s.z, y + dy)[(first as isize + dx) as usize..][..tw + 2 * PATCH];
                for ((d, &a), &b) in row.iter_mut().zip(here).zip(other) {
                    let e = b - a;
                    *d = e * e;
                }
                let taps: [&[f32]; 7] = std::array::from_fn(|k| &row[k..k + tw]);
                for (x, o) in sum[..tw].iter_mut().enumerate() {
                    *o = sum7(&taps.map(|t| t[x]));
                }
            }
            for r in 0..n {
                let y = (y0 + r) as isize + dy;
                let at = r * TILE;
                let (f, den) = (&factor[at..][..tw], &mut den[at..][..tw]);
                let mut w = [0f32; TILE];
                let w = &mut w[..tw];
                let taps: [&[f32]; 7] = std::array::from_fn(|k| &sums[r + k][..tw]);
                for (x, ((w, &f), d)) in w.iter_mut().zip(f).zip(den.iter_mut()).enumerate() {
                    let t = sum7(&taps.map(|t| t[x])) * f - 1.0;
                    *w = exp_neg(if t > 0.0 { t } else { 0.0 });
                    *d += *w;
                }
                for (c, plane) in s.values.iter().enumerate() {
                    let src = &s.row(plane, y)[(PAD as isize + dx) as usize + x0..][..tw];
                    let acc = &mut acc[c][at..][..tw];
                    for ((o, &v), &wt) in acc.iter_mut().zip(src).zip(w.iter()) {
                        *o += wt * v;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::default::testing::{matches_twin_on_every_isa, planes};

    /// The pass in f64 with the standard exp, pixel by pixel, clamping every coordinate
    /// to the image.
    fn slow(
        v: &[Vec<f32>],
        w: usize,
        h: usize,
        inv: &[f32],
        sigma_i: f64,
        q: &[f32],
    ) -> Vec<Vec<f64>> {
        let at = |c: usize, y: isize, x: isize| -> f64 {
            let y = y.clamp(0, h as isize - 1) as usize;
            let x = x.clamp(0, w as isize - 1) as usize;
            f64::from(v[c][y * w + x])
        };
        let lum = |y: isize, x: isize| -> f64 {
            (0..v.len())
                .map(|c| at(c, y, x).max(0.0).sqrt())
                .sum::<f64>()
                / v.len() as f64
        };
        let (s, p) = (SEARCH as isize, PATCH as isize);
        let mut out = vec![vec![0f64; w * h]; v.len()];
        for y in 0..h as isize {
            for x in 0..w as isize {
                let i = (y * w as isize + x) as usize;
                let sigma = f64::from(TOLERANCE) / (sigma_i * f64::from(inv[i]));
                let (mut acc, mut den) = (vec![0f64; v.len()], 0f64);
                for dy in (-s..=s).step_by(STEP) {
                    for dx in (-s..=s).step_by(STEP) {
                        if dy == 0 && dx == 0 {
                            continue;
                        }
                        let mut d = 0f64;
                        for py in -p..=p {
                            for px in -p..=p {
                                let e = lum(y + py + dy, x + px + dx) - lum(y + py, x + px);
                                d += e * e;
                            }
                        }
                        d /= ((2 * p + 1) * (2 * p + 1)) as f64;
                        let t = (d / (2.0 * sigma * sigma) - 1.0).clamp(0.0, 43.0);
                        let wt = (-t).exp();
                        den += wt;
                        for (c, acc) in acc.iter_mut().enumerate() {
                            *acc += wt * at(c, y + dy, x + dx);
                        }
                    }
                }
                let keep = ((f64::from(q[i]) - f64::from(TEXTURE_FROM))
                    / f64::from(TEXTURE_FULL - TEXTURE_FROM))
                .clamp(0.0, 1.0);
                for (c, o) in out.iter_mut().enumerate() {
                    let own = at(c, y, x);
                    let mean = (acc[c] + own) / (den + 1.0);
                    o[i] = own + (1.0 - keep) * (mean - own);
                }
            }
        }
        out
    }

    #[test]
    fn non_local_matches_slow_twin_on_every_isa() {
        // frames narrower and shorter than the search window, bands and tiles cut short,
        // one to four channels
        for (w, h, nc) in [
            (23, 37, 3),
            (5, 3, 3),
            (1, 9, 1),
            (9, 1, 4),
            (40, 17, 2),
            (TILE + 45, 4, 3),
            // more than two chunks, the last cut short
            (11, 2 * CHUNK + 5, 3),
        ] {
            let v = planes(w, h, nc, 31);
            // noise levels from small to large against the planes' differences, and
            // measures on both sides of the ramp and on it
            let inv: Vec<f32> = planes(w, h, 1, 32)[0]
                .iter()
                .map(|x| 1.0 + 20.0 * x.min(1.0))
                .collect();
            let q: Vec<f32> = planes(w, h, 1, 33)[0]
                .iter()
                .map(|x| 0.12 * x.min(1.0))
                .collect();
            let want = slow(&v, w, h, &inv, 2.1, &q);
            matches_twin_on_every_isa(&want, 1e-2, &format!("{w}×{h}×{nc}"), |isa| {
                let mut got = v.clone();
                non_local_on(isa, &mut got, w, h, &inv, 2.1, &q);
                got
            });
        }
    }

    /// The chunks the pass is cut into change no bit: a frame in one chunk (the whole
    /// frame's copy), in chunks of the least height, of a band, and of the pass's own,
    /// on frames a chunk tall, one row more, and several chunks tall.
    #[test]
    fn non_local_gives_the_same_bits_in_any_chunks() {
        for (w, h, nc) in [
            (13, CHUNK, 3),
            (7, CHUNK + 1, 1),
            (20, 2 * CHUNK + 9, 3),
            (6, 19, 4),
        ] {
            let v = planes(w, h, nc, 47);
            let inv: Vec<f32> = planes(w, h, 1, 48)[0]
                .iter()
                .map(|x| 4.0 + 8.0 * x)
                .collect();
            let tex: Vec<f32> = planes(w, h, 1, 49)[0].iter().map(|x| 0.1 * x).collect();
            let centre = Centre {
                inv_level: &inv,
                sigma_i: 2.1,
                texture: &tex,
            };
            let run = |chunk: usize| {
                let mut out = v.clone();
                in_chunks(Isa::detect(), chunk, &mut out, w, h, &centre);
                out.iter()
                    .flatten()
                    .map(|v| v.to_bits())
                    .collect::<Vec<_>>()
            };
            let whole = run(h);
            assert_ne!(
                whole,
                v.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>()
            );
            for chunk in [PAD, BAND, CHUNK] {
                assert_eq!(run(chunk), whole, "{w}×{h}, chunks of {chunk}");
            }
        }
    }

    #[test]
    fn a_flat_frame_stays_flat_and_texture_is_left_alone() {
        let (w, h) = (30, 20);
        let inv = vec![1.0 / (2.1 * 0.05); w * h];
        let mut flat = vec![vec![0.4f32; w * h]; 3];
        non_local(&mut flat, w, h, &inv, 2.1, &vec![0.0; w * h]);
        assert!(flat.iter().flatten().all(|&v| (v - 0.4).abs() < 1e-6));
        // a checker of 0.2 and 0.8: where the detail step saw texture, nothing moves
        let checker: Vec<Vec<f32>> = (0..3)
            .map(|_| {
                (0..w * h)
                    .map(|i| if (i % w + i / w) % 2 == 0 { 0.2 } else { 0.8 })
                    .collect()
            })
            .collect();
        let mut got = checker.clone();
        non_local(&mut got, w, h, &inv, 2.1, &vec![TEXTURE_FULL; w * h]);
        assert_eq!(got, checker);
    }

    #[test]
    fn noise_on_a_flat_wall_is_averaged_and_a_step_stays_sharp() {
        let (w, h) = (40, 30);
        // a step from 0.25 to 1.0 at x = 20, with noise of ±0.01 (in z about ±0.01 and
        // ±0.005, against a tolerance of 0.3 × a level of 0.05)
        let noise = |i: usize| ((i * 2_654_435_761) % 1000) as f32 / 1000.0 - 0.5;
        let noisy: Vec<Vec<f32>> = (0..3)
            .map(|c| {
                (0..w * h)
                    .map(|i| {
                        let base = if i % w < 20 { 0.25 } else { 1.0 };
                        base + 0.02 * noise(i * 3 + c)
                    })
                    .collect()
            })
            .collect();
        let inv = vec![1.0 / (2.1 * 0.05); w * h];
        let mut got = noisy.clone();
        non_local(&mut got, w, h, &inv, 2.1, &vec![0.0; w * h]);
        let spread = |planes: &[Vec<f32>], x: usize| -> f32 {
            let col: Vec<f32> = (0..h).map(|y| planes[0][y * w + x]).collect();
            let mean = col.iter().sum::<f32>() / h as f32;
            col.iter().map(|v| (v - mean).abs()).sum::<f32>() / h as f32
        };
        let (after, before) = (spread(&got, 8), spread(&noisy, 8));
        assert!(after < 0.3 * before, "{after} against {before}");
        for y in 0..h {
            assert!((got[0][y * w + 19] - 0.25).abs() < 0.01, "row {y}");
            assert!((got[0][y * w + 20] - 1.0).abs() < 0.01, "row {y}");
        }
    }
}
