//! Temporal filtering (docs/algorithm.md section 5): what a frame of a sequence takes from
//! its neighbours before its second pass.
//!
//! - [`along_vectors`] or [`motion`], then [`warped`]: each neighbour moved onto the frame,
//!   pixel by pixel along the renderer's motion vectors where every frame between them has
//!   them, else per 8×8 tile by the displacement that best matches the two frames'
//!   first-pass results.
//! - [`accumulated`]: the frame's working values (and render passes) averaged with its
//!   moved neighbours' where their first-pass results (and passes) match over a 3×3 patch,
//!   so that what moved, or was misplaced, adds nothing.
//! - [`block_penalty`]: where a neighbour's mismatch in the accumulation stands out over a
//!   region, its samples weigh less in the second pass too.
//! - [`merged_guide`]: the second pass's guide, the first-pass results merged alike. Each
//!   frame's first pass leaves its own residual; a guide from one frame alone makes
//!   samples from other frames look less alike than they are, and its residual passes into
//!   the output as flicker.

use super::firefly::Spark;
use super::pass::exp_neg;
use super::planes::{box_mean_into, Edges, Padded};
use rayon::prelude::*;

/// Row y of every plane of `planes` (of one size), for each y.
fn rows_across(planes: &mut [Padded]) -> Vec<Vec<&mut [f32]>> {
    let h = planes.first().map_or(0, |p| p.height);
    let mut rows: Vec<Vec<&mut [f32]>> = (0..h).map(|_| Vec::with_capacity(planes.len())).collect();
    for plane in planes.iter_mut() {
        for (y, r) in plane.rows_mut().into_iter().enumerate() {
            rows[y].push(r);
        }
    }
    rows
}

/// Row y of every plane of `planes` (unpadded, `width` × `height`), for each y.
fn unpadded_rows_across(
    planes: &mut [Vec<f32>],
    width: usize,
    height: usize,
) -> Vec<Vec<&mut [f32]>> {
    let mut rows: Vec<Vec<&mut [f32]>> = (0..height)
        .map(|_| Vec::with_capacity(planes.len()))
        .collect();
    for plane in planes.iter_mut() {
        for (y, r) in plane.chunks_exact_mut(width).enumerate() {
            rows[y].push(r);
        }
    }
    rows
}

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
    rows_across(&mut out)
        .into_par_iter()
        .enumerate()
        .for_each(|(y, mut row)| {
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

/// Side of the square tiles motion is estimated for, in pixels.
const TILE: usize = 8;
/// Downsampling factor of the coarse level of the motion search.
const COARSE: usize = 4;
/// How far the search reaches, per frame of distance and at most.
const REACH_PER_FRAME: usize = 3;
/// See [`REACH_PER_FRAME`].
const MAX_REACH: usize = 16;
/// A displacement is taken only where it matches at least this much better than none (its
/// cost below this fraction of no displacement's): in flat regions the first-pass residual
/// makes some displacement match slightly better by chance (58% of the tiles of the still
/// fixture shot at 0.98, 1% at 0.7), and each such jitter is flicker.
const STILL_BIAS: f32 = 0.7;
/// A displacement's cost is raised by this fraction per pixel of its length, so that of
/// near-equal matches the shortest wins.
const LENGTH_COST: f32 = 0.01;

/// The sum over colour channels of `planes` (padded alike), unpadded.
fn luma(planes: &[Padded]) -> Vec<f32> {
    let w = planes[0].width;
    let mut out = vec![0f32; w * planes[0].height];
    for p in planes {
        for (o, r) in out.chunks_exact_mut(w).zip(p.rows()) {
            o.iter_mut().zip(r).for_each(|(o, v)| *o += v);
        }
    }
    out
}

/// `img` (w × h) box-downsampled by `f` (the partial blocks at the right and bottom
/// averaged over what they hold), with its size.
fn downsampled(img: &[f32], w: usize, h: usize, f: usize) -> (Vec<f32>, usize, usize) {
    let (cw, ch) = (w.div_ceil(f), h.div_ceil(f));
    let mut sum = vec![0f32; cw * ch];
    let mut n = vec![0f32; cw * ch];
    for y in 0..h {
        for x in 0..w {
            sum[(y / f) * cw + x / f] += img[y * w + x];
            n[(y / f) * cw + x / f] += 1.0;
        }
    }
    sum.iter_mut().zip(&n).for_each(|(s, n)| *s /= n);
    (sum, cw, ch)
}

/// One image of a motion search: samples, width, height.
type Level<'a> = (&'a [f32], usize, usize);

/// Σ |a(p) − b(p + d)| over the square of side `side` with its corner at `at`, coordinates
/// clamped to the image; once the sum of whole rows reaches `bound`, that sum (the square
/// can no longer win).
fn cost(
    a: Level,
    b: &[f32],
    at: (isize, isize),
    side: isize,
    d: (isize, isize),
    bound: f32,
) -> f32 {
    let (a, w, h) = a;
    let inside =
        |x: isize, y: isize| x >= 0 && y >= 0 && x + side <= w as isize && y + side <= h as isize;
    let cl = |v: isize, n: usize| v.clamp(0, n as isize - 1) as usize;
    let mut c = 0f32;
    if inside(at.0, at.1) && inside(at.0 + d.0, at.1 + d.1) {
        let n = side as usize;
        for y in at.1..at.1 + side {
            let ra = &a[y as usize * w + at.0 as usize..][..n];
            let rb = &b[(y + d.1) as usize * w + (at.0 + d.0) as usize..][..n];
            // four lanes, so that the loop vectorises; the same order every time
            let mut lanes = [0f32; 4];
            for (i, (p, q)) in ra.iter().zip(rb).enumerate() {
                lanes[i % 4] += (p - q).abs();
            }
            c += (lanes[0] + lanes[1]) + (lanes[2] + lanes[3]);
            if c >= bound {
                return c;
            }
        }
        return c;
    }
    for y in at.1..at.1 + side {
        let (ya, yb) = (cl(y, h) * w, cl(y + d.1, h) * w);
        for x in at.0..at.0 + side {
            c += (a[ya + cl(x, w)] - b[yb + cl(x + d.0, w)]).abs();
        }
        if c >= bound {
            return c;
        }
    }
    c
}

/// The best of `candidates` for the square at `at`: the lowest cost, raised by
/// [`LENGTH_COST`] per pixel of length; no displacement unless one is clearly better
/// ([`STILL_BIAS`]).
fn best(
    a: Level,
    b: &[f32],
    at: (isize, isize),
    side: isize,
    candidates: impl Iterator<Item = (isize, isize)>,
) -> (isize, isize) {
    let mut top = (
        (0, 0),
        cost(a, b, at, side, (0, 0), f32::INFINITY) * STILL_BIAS,
    );
    for d in candidates {
        let raise = 1.0 + LENGTH_COST * (d.0.abs() + d.1.abs()) as f32;
        let c = cost(a, b, at, side, d, top.1 / raise) * raise;
        if c < top.1 {
            top = (d, c);
        }
    }
    top.0
}

/// The motion from the centre to a neighbouring frame `dt` frames away, per tile of
/// [`TILE`] pixels (row-major, `width.div_ceil(TILE)` tiles a row): the whole-pixel
/// displacement d that best matches the tile of the centre's first-pass result `centre`
/// at p with the neighbour's `other` at p + d. It is found on a 4× coarser level over the
/// 32-pixel square around the tile first, then refined at full resolution over the
/// 12-pixel square, within 4 pixels (one coarse step) of the coarse match or of no motion.
pub(crate) fn motion(centre: &[Padded], other: &[Padded], dt: usize) -> Vec<(isize, isize)> {
    let (w, h) = (centre[0].width, centre[0].height);
    let (a, b) = (luma(centre), luma(other));
    let (ca, cw, ch) = downsampled(&a, w, h, COARSE);
    let (cb, _, _) = downsampled(&b, w, h, COARSE);
    let reach = (REACH_PER_FRAME * dt + 1).min(MAX_REACH) as isize;
    let r = (reach + COARSE as isize - 1) / COARSE as isize;
    let (tw, th) = (w.div_ceil(TILE), h.div_ceil(TILE));
    let (c, t) = (COARSE as isize, TILE as isize);
    (0..tw * th)
        .into_par_iter()
        .map(|i| {
            let (x, y) = ((i % tw) as isize * t, (i / tw) as isize * t);
            // coarse: a 32-pixel square around the tile
            let around = (-r..=r).flat_map(|dy| (-r..=r).map(move |dx| (dx, dy)));
            let at = ((x - 12).div_euclid(c), (y - 12).div_euclid(c));
            let coarse = best((&ca, cw, ch), &cb, at, 32 / c, around);
            // fine: a 12-pixel square around the tile, within a coarse step of the coarse
            // match or of no motion (where repeated structure misled the coarse level)
            let (bx, by) = (coarse.0 * c, coarse.1 * c);
            let step = |d: (isize, isize), o: (isize, isize)| {
                (d.0 - o.0).abs() <= c && (d.1 - o.1).abs() <= c
            };
            let from_coarse =
                (-c..=c).flat_map(move |dy| (-c..=c).map(move |dx| (bx + dx, by + dy)));
            // around no motion: only what the coarse match's square does not hold
            let from_still = (-c..=c)
                .flat_map(move |dy| (-c..=c).map(move |dx| (dx, dy)))
                .filter(move |&d| !step(d, (bx, by)));
            let near = from_coarse
                .chain(from_still)
                .filter(|d| d.0.abs() <= reach && d.1.abs() <= reach);
            best((&a, w, h), &b, (x - 2, y - 2), t + 4, near)
        })
        .collect()
}

/// Where each pixel of a frame is in a neighbouring one: (dx, dy) per pixel, row-major.
pub(crate) type Field = Vec<(i32, i32)>;

/// The per-tile motion of [`motion`] as a [`Field`] of a `w × h` frame.
pub(crate) fn per_pixel(tiles: &[(isize, isize)], w: usize, h: usize) -> Field {
    let tw = w.div_ceil(TILE);
    (0..w * h)
        .map(|i| {
            let (dx, dy) = tiles[(i / w / TILE) * tw + (i % w) / TILE];
            (dx as i32, dy as i32)
        })
        .collect()
}

/// Where each pixel of a `w × h` frame is in the frame `steps.len()` frames away, following
/// motion vectors frame by frame, to the nearest whole pixel: `steps[k]` is the (dx, dy)
/// planes of the k-th frame on the way (the frame itself first), each pointing one frame
/// further. Each step reads the vector at the pixel nearest to where the path has got to
/// (clamped to the frame); a non-finite vector is no motion, one longer than the frame is
/// cut to its size. Whole pixels, not interpolation: a neighbour's samples are moved, not
/// mixed (bilinear interpolation measured 0.1 dB lower on the `room_seq` fixture).
pub(crate) fn along_vectors(steps: &[(&[f32], &[f32])], w: usize, h: usize) -> Field {
    let limit = (w + h) as f32;
    let step = |vx: f32, vy: f32| {
        if vx.is_finite() && vy.is_finite() {
            (vx.clamp(-limit, limit), vy.clamp(-limit, limit))
        } else {
            (0.0, 0.0)
        }
    };
    (0..w * h)
        .into_par_iter()
        .map(|i| {
            let (x0, y0) = ((i % w) as f32, (i / w) as f32);
            let (mut x, mut y) = (x0, y0);
            for (dx, dy) in steps {
                let xi = x.round().clamp(0.0, (w - 1) as f32) as usize;
                let yi = y.round().clamp(0.0, (h - 1) as f32) as usize;
                let (vx, vy) = step(dx[yi * w + xi], dy[yi * w + xi]);
                x += vx;
                y += vy;
            }
            ((x - x0).round() as i32, (y - y0).round() as i32)
        })
        .collect()
}

/// Where pixel (x, y) of a `w × h` frame takes its value from when moved by `d`: (x, y) + d,
/// clamped to the frame.
fn source(x: usize, y: usize, d: (i32, i32), w: usize, h: usize) -> (usize, usize) {
    let xs = (x as i64 + i64::from(d.0)).clamp(0, w as i64 - 1) as usize;
    let ys = (y as i64 + i64::from(d.1)).clamp(0, h as i64 - 1) as usize;
    (xs, ys)
}

/// A neighbour's sparks (the pixels its firefly stage moved, in the order of their
/// indices, with their values before, [`super::firefly::Spark`]; `mask` is 255 at each of
/// them) moved by `field` like its planes and × `scale`: every pixel of the `w × h` centre
/// whose source is a spark, with that spark's values.
pub(crate) fn moved_sparks(
    sparks: &[Spark],
    mask: &[u8],
    field: &[(i32, i32)],
    w: usize,
    h: usize,
    scale: f32,
) -> Vec<Spark> {
    if sparks.is_empty() {
        return Vec::new();
    }
    let mut out = Vec::new();
    for (p, d) in field.iter().enumerate() {
        let (xs, ys) = source(p % w, p / w, *d, w, h);
        let src = ys * w + xs;
        if mask[src] != 0 {
            if let Ok(k) = sparks.binary_search_by_key(&src, |s| s.0) {
                out.push((p, sparks[k].1.iter().map(|v| v * scale).collect()));
            }
        }
    }
    out
}

/// A spark counts as light rather than noise if the same pixel (after the neighbours are
/// moved onto the centre) holds a spark in at least this many of the window's frames, the
/// centre's included: a caustic or a highlight too small for one frame's samples, which
/// each frame shows as the same firefly. On the Mitsuba shots diffuse fireflies hit about
/// 1 pixel in 1000 per frame, so three in one place are rarely chance. Counting sparks
/// within one pixel instead also put back the scattered sparks of a dim caustic along the
/// frame's edge, which then flickered (1.88 against 1.32 at `--temporal 3` on the still
/// shot); four frames instead of three gained less and flickered more there.
pub(crate) const SPARK_FRAMES: u8 = 3;

/// Which sparks of each of `frames` (the centre's, then every moved neighbour's, all on the
/// centre's grid of `n` pixels, at most one per pixel in each) recur: those whose pixel
/// holds a spark in at least [`SPARK_FRAMES`] of the frames. Returns, per frame, the
/// indices into its list.
pub(crate) fn recurring_sparks(frames: &[&[Spark]], n: usize) -> Vec<Vec<usize>> {
    let mut count = vec![0u8; n];
    for sparks in frames {
        for (i, _) in sparks.iter() {
            count[*i] = count[*i].saturating_add(1);
        }
    }
    frames
        .iter()
        .map(|sparks| {
            (0..sparks.len())
                .filter(|&k| count[sparks[k].0] >= SPARK_FRAMES)
                .collect()
        })
        .collect()
}

/// `plane` moved by `field` ([`per_pixel`] or [`along_vectors`]): each pixel p takes the
/// value at p + d of its d, coordinates clamped to the image; the padding zero.
pub(crate) fn warped(plane: &Padded, field: &[(i32, i32)]) -> Padded {
    let (w, h, pad, stride) = (plane.width, plane.height, plane.pad, plane.stride);
    let mut out = Padded::zeros(w, h, pad);
    out.rows_mut()
        .into_par_iter()
        .enumerate()
        .for_each(|(y, row)| {
            for (x, o) in row.iter_mut().enumerate() {
                let (xs, ys) = source(x, y, field[y * w + x], w, h);
                *o = plane.data[(ys + pad) * stride + pad + xs];
            }
        });
    out
}

/// [`warped`] for an unpadded `w × h` plane.
pub(crate) fn warped_unpadded(plane: &[f32], w: usize, h: usize, field: &[(i32, i32)]) -> Vec<f32> {
    let mut out = vec![0f32; w * h];
    out.par_chunks_exact_mut(w)
        .enumerate()
        .for_each(|(y, row)| {
            for (x, o) in row.iter_mut().enumerate() {
                let (xs, ys) = source(x, y, field[y * w + x], w, h);
                *o = plane[ys * w + xs];
            }
        });
    out
}

/// A neighbouring frame moved onto the centre, in its units, for [`accumulated`].
pub(crate) struct Moved<'a> {
    /// Its values v^κ (padded).
    pub(crate) values: &'a [Padded],
    /// Its first-pass result (padded).
    pub(crate) guide: &'a [Padded],
    /// Its feature planes (padded), as many as the centre's.
    pub(crate) features: &'a [Padded],
    /// Its albedo and normal planes (unpadded), as many as the centre's passes.
    pub(crate) passes: Vec<&'a [f32]>,
    /// How many frames away it is.
    pub(crate) dt: usize,
}

/// How strongly the accumulation of the render passes rejects a neighbour whose feature
/// planes (the passes divided by their scales) differ over the 3×3 patch: the weight of its
/// pass samples is its values' weight × exp(−this × mean L1 distance). A neighbour moved by
/// whole pixels onto moving texture brings a shifted albedo, which the albedo regression
/// would then read as the texture; at 8 the Blender shot without its vectors keeps its
/// worst frame within 0.1 dB of the spatial mode at `--temporal 2` (−0.9 dB with the
/// passes taken like the values), and where the neighbours are aligned their passes still
/// average in (2, 5 and 12 measured within 0.1 dB of 8 there).
const PASS_MATCH: f32 = 8.0;

/// The centre's working values (`centre_values`, v^κ, padded; its own, or with sparks put
/// back) as linear values accumulated with its neighbours' (`others`,
/// moved onto the centre and in its units) pixel by pixel, and its render passes `passes`
/// (unpadded albedo and normal planes) with theirs. A neighbour dt frames away weighs
/// exp(−dt · D · inv_sigma), D the mean over the 3×3 patch around the pixel of the L1
/// distance of its first-pass result to the centre's (a patch, not a pixel: it tells a
/// misplaced or moving neighbour from the residual better; dt: the farther, the likelier a
/// match is chance); the centre weighs 1. A neighbour's pass samples weigh that times
/// exp(−[`PASS_MATCH`] · F), F the same patch distance of the feature planes. The values'
/// padding stays zero. Each neighbour's exponent dt · D · inv_sigma is kept too, for
/// [`block_penalty`].
pub(crate) fn accumulated(
    centre: &super::Prepared,
    centre_values: &[Padded],
    passes: &[&[f32]],
    others: &[Moved],
    kappa: f64,
) -> Accumulation {
    let guide = &centre.guide;
    let features = &centre.features.planes;
    let (w, h, pad, stride) = (
        guide[0].width,
        guide[0].height,
        guide[0].pad,
        guide[0].stride,
    );
    let (nc, np) = (guide.len(), passes.len());
    let inv_sigma = &centre.inv_sigma;
    let lin = |v: f32| super::working::from_power(v, kappa);
    let patch = [
        0,
        1,
        2,
        stride,
        stride + 1,
        stride + 2,
        2 * stride,
        2 * stride + 1,
        2 * stride + 2,
    ];
    // the L1 distance of two sets of planes over the patch with its corner at `corner`
    let distance = |a: &[Padded], b: &[Padded], corner: usize| {
        let mut d = 0f32;
        for o in patch {
            for (a, b) in a.iter().zip(b) {
                d += (a.data[corner + o] - b.data[corner + o]).abs();
            }
        }
        d / 9.0
    };
    let mut out: Vec<Padded> = (0..nc).map(|_| Padded::zeros(w, h, pad)).collect();
    let mut mismatch: Vec<Vec<f32>> = vec![vec![0f32; w * h]; others.len()];
    let mismatch_rows = unpadded_rows_across(&mut mismatch, w, h);
    let mut carried: Vec<Vec<f32>> = vec![vec![0f32; w * h]; np];
    let carried_rows = unpadded_rows_across(&mut carried, w, h);
    rows_across(&mut out)
        .into_par_iter()
        .zip(carried_rows)
        .zip(mismatch_rows)
        .enumerate()
        .for_each(|(y, ((mut row, mut pass_row), mut mismatch_row))| {
            let base = (y + pad) * stride + pad;
            let (mut sum, mut pass_sum) = (vec![0f32; nc], vec![0f32; np]);
            for x in 0..w {
                let (i, j) = (base + x, y * w + x);
                // the patch's top left corner (the padding is at least 1: --max-window ≥ 3)
                let corner = i - stride - 1;
                for (c, v) in sum.iter_mut().enumerate() {
                    *v = lin(centre_values[c].data[i]);
                }
                for (k, v) in pass_sum.iter_mut().enumerate() {
                    *v = passes[k][j];
                }
                let (mut total, mut pass_total) = (1f32, 1f32);
                for (o, m) in others.iter().zip(mismatch_row.iter_mut()) {
                    let e = distance(o.guide, guide, corner) * inv_sigma[j] * o.dt as f32;
                    m[x] = e;
                    let wt = exp_neg(e);
                    total += wt;
                    for (c, v) in sum.iter_mut().enumerate() {
                        *v += wt * lin(o.values[c].data[i]);
                    }
                    if np > 0 {
                        let pw = wt * exp_neg(PASS_MATCH * distance(o.features, features, corner));
                        pass_total += pw;
                        for (k, v) in pass_sum.iter_mut().enumerate() {
                            *v += pw * o.passes[k][j];
                        }
                    }
                }
                for (c, r) in row.iter_mut().enumerate() {
                    r[x] = sum[c] / total;
                }
                for (k, r) in pass_row.iter_mut().enumerate() {
                    r[x] = pass_sum[k] / pass_total;
                }
            }
        });
    Accumulation {
        values: out,
        passes: carried,
        mismatch,
    }
}

/// What [`accumulated`] makes of a frame and its neighbours.
pub(crate) struct Accumulation {
    /// The accumulated linear values, padded like the centre's.
    pub(crate) values: Vec<Padded>,
    /// The accumulated render passes, unpadded, in the order given.
    pub(crate) passes: Vec<Vec<f32>>,
    /// Per neighbour, unpadded: the exponent of its weight at each pixel,
    /// dt · D · inv_sigma (0 where it matched exactly).
    pub(crate) mismatch: Vec<Vec<f32>>,
}

/// How far (in pixels, a (2r+1)² box) a neighbour's accumulation mismatch is averaged
/// before [`block_penalty`] reads it: a single pixel's is mostly the residual's noise, a
/// region's tells what changed (light that moved with its source).
const MISMATCH_RADIUS: usize = 2;
/// A neighbour's averaged mismatch counts only above this many times its median over the
/// frame, which is about what the residual's noise alone gives; so that on a still shot,
/// where nothing changed, the penalty is almost nowhere.
const MISMATCH_OVER_MEDIAN: f32 = 2.0;
/// The penalty is this times the averaged mismatch's excess over that level.
const MISMATCH_GAIN: f32 = 4.0;

/// The penalty, per pixel (`width` × `height`, unpadded), added to the exponent of the
/// weight of every sample the second pass takes from a neighbour's own 3×3 block (step 4)
/// for that pixel, from the neighbour's accumulation `mismatch`: its box mean over
/// [`MISMATCH_RADIUS`], less [`MISMATCH_OVER_MEDIAN`] times that mean's median over the
/// frame, times [`MISMATCH_GAIN`], and never below 0. Where the accumulation found a
/// region of the neighbour changed, its samples are then not taken back through the
/// second pass's own weights, which compare single pixels against a guide merged from the
/// frames and miss a change of a few percent (the light a moving lamp throws on a wall).
pub(crate) fn block_penalty(mismatch: &[f32], width: usize, height: usize) -> Vec<f32> {
    let mut mean = vec![0f32; width * height];
    if mean.is_empty() {
        return mean;
    }
    let mut tmp = vec![0f32; width * height];
    box_mean_into(
        mismatch,
        width,
        height,
        MISMATCH_RADIUS,
        Edges::Cut,
        &mut tmp,
        mean.chunks_exact_mut(width).collect(),
        |v| v,
    );
    let median = super::sort::nth_smallest(&mean, mean.len() / 2);
    let level = MISMATCH_OVER_MEDIAN * median;
    mean.par_iter_mut()
        .for_each(|m| *m = MISMATCH_GAIN * (*m - level).max(0.0));
    mean
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::default::testing::planes;
    use crate::{Guides, Image, Params, Transfer};

    /// A textured image: every tile has structure a shift shows.
    fn texture(w: usize, h: usize, shift: (isize, isize)) -> Vec<f32> {
        (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as isize - shift.0, (i / w) as isize - shift.1);
                let (x, y) = (x as f32, y as f32);
                // chirps (no period a shift could be mistaken for) of wavelengths from 30
                // to 100 pixels: smooth at the scale of the coarse level, as a first-pass
                // result's structure mostly is (where fine repeated texture misleads the
                // search, the accumulation's weights reject the mismatch)
                1.0 + 0.5 * (0.06 * x + 0.001 * x * x).sin() * (0.08 * y + 0.0015 * y * y).cos()
                    + 0.3 * (0.002 * x * y).sin()
            })
            .collect()
    }

    fn padded(plane: &[f32], w: usize, h: usize, pad: usize) -> Vec<Padded> {
        vec![Padded::map(plane, w, h, pad, |v| v)]
    }

    #[test]
    fn sparks_recur_only_where_three_frames_hold_one_and_move_with_their_frame() {
        let v = |a: f32| vec![a, a, a];
        let centre = vec![(5, v(1.0)), (9, v(2.0))];
        let a = vec![(5, v(3.0)), (7, v(1.0))];
        let b = vec![(5, v(4.0)), (7, v(1.0)), (9, v(1.0))];
        let got = recurring_sparks(&[&centre, &a, &b], 16);
        // pixel 5 in all three; 7 and 9 in two each
        assert_eq!(got, vec![vec![0], vec![0], vec![0]]);
        let d = vec![(9, v(1.0))];
        let got = recurring_sparks(&[&centre, &a, &b, &d], 16);
        assert_eq!(got, vec![vec![0, 1], vec![0], vec![0, 2], vec![0]]);
        // a 4×4 neighbour moved one pixel: each centre pixel takes (x + 1, y)
        let field = vec![(1, 0); 16];
        let mask = |at: usize| {
            let mut m = vec![0u8; 16];
            m[at] = 255;
            m
        };
        let moved = moved_sparks(&[(6, v(2.0))], &mask(6), &field, 4, 4, 0.5);
        assert_eq!(moved, vec![(5, v(1.0))]);
        // at the right edge the source is clamped, as the planes' are
        let moved = moved_sparks(&[(7, v(2.0))], &mask(7), &field, 4, 4, 1.0);
        assert_eq!(moved, vec![(6, v(2.0)), (7, v(2.0))]);
    }

    #[test]
    fn the_motion_search_finds_a_shift_and_keeps_a_still_frame_still() {
        let (w, h) = (64, 48);
        let centre = padded(&texture(w, h, (0, 0)), w, h, 4);
        // the neighbour holds at p + d what the centre holds at p
        for d in [(3, -2), (-7, 5), (0, 0)] {
            let other = padded(&texture(w, h, d), w, h, 4);
            let m = motion(&centre, &other, 3);
            let tw = w.div_ceil(TILE);
            for (i, got) in m.iter().enumerate() {
                let (tx, ty) = (i % tw, i / tw);
                // tiles whose search squares stay inside the image
                if (1..tw - 1).contains(&tx) && (1..h.div_ceil(TILE) - 1).contains(&ty) {
                    assert_eq!(*got, d, "tile {tx},{ty}");
                }
            }
            // moved back, the neighbour is the centre
            let back = warped(&other[0], &per_pixel(&m, w, h));
            for y in 8..h - 8 {
                for x in 8..w - 8 {
                    let i = (y + 4) * back.stride + 4 + x;
                    assert_eq!(back.data[i], centre[0].data[i], "at {x},{y}");
                }
            }
        }
        // a flat frame with independent residual noise does not move
        let flat = |seed| {
            let n = &planes(w, h, 1, seed)[0];
            padded(
                &n.iter()
                    .map(|v| 1.0 + 0.01 * v.min(1.0))
                    .collect::<Vec<_>>(),
                w,
                h,
                4,
            )
        };
        let m = motion(&flat(1), &flat(2), 2);
        let moved = m.iter().filter(|d| **d != (0, 0)).count();
        assert!(moved * 20 <= m.len(), "{moved} of {} tiles moved", m.len());
        // the reach grows with the distance in frames and is capped
        let far = padded(&texture(w, h, (12, 0)), w, h, 4);
        let m1 = motion(&centre, &far, 1);
        assert!(m1.iter().all(|d| d.0.abs() <= 4 && d.1.abs() <= 4));
        let m4 = motion(&centre, &far, 4);
        assert_eq!(m4[tw_index(w, 2, 2)], (12, 0));
    }

    #[test]
    fn motion_vectors_are_followed_frame_by_frame() {
        let (w, h) = (20, 10);
        // the first frame moves everything by (1.4, -0.6) to the next; the next frame its
        // left half by (2, 0), its right half by (-1, 1)
        let (ax, ay) = (vec![1.4f32; w * h], vec![-0.6f32; w * h]);
        let left = |i: usize| i % w < 10;
        let bx: Vec<f32> = (0..w * h)
            .map(|i| if left(i) { 2.0 } else { -1.0 })
            .collect();
        let mut by: Vec<f32> = (0..w * h)
            .map(|i| if left(i) { 0.0 } else { 1.0 })
            .collect();
        let one = along_vectors(&[(&ax, &ay)], w, h);
        assert!(one.iter().all(|&d| d == (1, -1)), "{one:?}");
        // a non-finite vector is no motion, one longer than the frame is cut to w + h
        by[3] = f32::NAN;
        let mut far = bx.clone();
        far[4] = 1e30;
        let two = along_vectors(&[(&ax, &ay), (&far, &by)], w, h);
        for (i, got) in two.iter().enumerate() {
            let (x, y) = ((i % w) as f32, (i / w) as f32);
            // where the first step lands, to the nearest pixel, clamped to the frame
            let xi = (x + 1.4).round().clamp(0.0, (w - 1) as f32) as usize;
            let yi = (y - 0.6).round().clamp(0.0, (h - 1) as f32) as usize;
            let j = yi * w + xi;
            let (vx, vy) = match j {
                3 => (0.0, 0.0),
                4 => (30.0, by[4]),
                _ => (far[j], by[j]),
            };
            let want = ((1.4 + vx).round() as i32, (-0.6 + vy).round() as i32);
            assert_eq!(*got, want, "pixel {x},{y}");
        }
        // moved along a field, each pixel takes the value where its vector points
        let plane = Padded::map(&texture(w, h, (0, 0)), w, h, 2, |v| v);
        let moved = warped(&plane, &two);
        for (i, &(dx, dy)) in two.iter().enumerate() {
            let xs = ((i % w) as i32 + dx).clamp(0, w as i32 - 1) as usize;
            let ys = ((i / w) as i32 + dy).clamp(0, h as i32 - 1) as usize;
            let at = |p: &Padded, x: usize, y: usize| p.data[(y + 2) * p.stride + 2 + x];
            assert_eq!(at(&moved, i % w, i / w), at(&plane, xs, ys));
        }
        let unpadded = texture(w, h, (0, 0));
        assert_eq!(
            warped_unpadded(&unpadded, w, h, &two),
            moved.rows().concat()
        );
    }

    fn tw_index(w: usize, tx: usize, ty: usize) -> usize {
        ty * w.div_ceil(TILE) + tx
    }

    /// The slow twin's values and passes (unpadded), and each neighbour's exponent.
    type SlowAccumulation = (Vec<Vec<f32>>, Vec<Vec<f32>>, Vec<Vec<f64>>);

    /// The accumulation read literally: per pixel, per neighbour, the 3×3 patch distance,
    /// exp of it, and the weighted mean.
    /// [`accumulated`] as its documentation says it, in f64, unpadded.
    fn accumulated_slow(
        centre: &super::super::Prepared,
        passes: &[&[f32]],
        others: &[Moved],
    ) -> SlowAccumulation {
        let g = &centre.guide;
        let (w, h, pad, stride) = (g[0].width, g[0].height, g[0].pad, g[0].stride);
        let at = |p: &Padded, x: isize, y: isize| {
            p.data[(y + pad as isize) as usize * stride + (x + pad as isize) as usize] as f64
        };
        let patch = |a: &[Padded], b: &[Padded], x: isize, y: isize| {
            let mut d = 0f64;
            for dy in -1..=1 {
                for dx in -1..=1 {
                    for (a, b) in a.iter().zip(b) {
                        d += (at(a, x + dx, y + dy) - at(b, x + dx, y + dy)).abs();
                    }
                }
            }
            d / 9.0
        };
        let (nc, np) = (g.len(), passes.len());
        let mut out = vec![vec![0f32; w * h]; nc];
        let mut carried = vec![vec![0f32; w * h]; np];
        let mut exponents = vec![vec![0f64; w * h]; others.len()];
        for y in 0..h as isize {
            for x in 0..w as isize {
                let j = y as usize * w + x as usize;
                let mut sum: Vec<f64> = (0..nc).map(|c| at(&centre.values[c], x, y)).collect();
                let mut psum: Vec<f64> = passes.iter().map(|p| p[j] as f64).collect();
                let (mut total, mut ptotal) = (1f64, 1f64);
                for (o, e) in others.iter().zip(exponents.iter_mut()) {
                    let s = centre.inv_sigma[j] as f64;
                    e[j] = patch(o.guide, g, x, y) * s * o.dt as f64;
                    let wt = (-e[j]).exp();
                    total += wt;
                    for (c, v) in sum.iter_mut().enumerate() {
                        *v += wt * at(&o.values[c], x, y);
                    }
                    let f = patch(o.features, &centre.features.planes, x, y);
                    let pw = wt * (-(PASS_MATCH as f64) * f).exp();
                    ptotal += pw;
                    for (k, v) in psum.iter_mut().enumerate() {
                        *v += pw * o.passes[k][j] as f64;
                    }
                }
                for c in 0..nc {
                    out[c][j] = (sum[c] / total) as f32;
                }
                for k in 0..np {
                    carried[k][j] = (psum[k] / ptotal) as f32;
                }
            }
        }
        (out, carried, exponents)
    }

    #[test]
    fn the_accumulation_matches_its_slow_twin() {
        let (w, h) = (29, 21);
        let p = Params::DEFAULT;
        // frames with an albedo (of their own noise) and normals, so that the passes are
        // accumulated too
        let guides = |seed| {
            let albedo: Vec<Vec<f32>> = planes(w, h, 3, seed + 10)
                .into_iter()
                .map(|p| p.iter().map(|v| 0.3 + 0.1 * v.min(4.0)).collect())
                .collect();
            let normal = planes(w, h, 3, seed + 20);
            Guides {
                albedo: Some(albedo),
                normal: Some(normal),
                motion: None,
            }
        };
        let frame = |seed| {
            let image = Image {
                width: w,
                height: h,
                color: planes(w, h, 3, seed),
                alpha: None,
                transfer: Transfer::Linear,
            };
            let g = guides(seed);
            (super::super::prepare(&image, &g, &p, None).unwrap(), g)
        };
        let ((c, cg), (a, ag), (b, bg)) = (frame(1), frame(2), frame(3));
        let flat = |g: &Guides| -> Vec<Vec<f32>> {
            g.albedo
                .iter()
                .chain(&g.normal)
                .flatten()
                .cloned()
                .collect()
        };
        let (cp, ap, bp) = (flat(&cg), flat(&ag), flat(&bg));
        fn refs(v: &[Vec<f32>]) -> Vec<&[f32]> {
            v.iter().map(|p| &p[..]).collect()
        }
        fn moved<'a>(
            f: &'a super::super::Prepared,
            passes: &'a [Vec<f32>],
            dt: usize,
        ) -> Moved<'a> {
            Moved {
                values: &f.values,
                guide: &f.guide,
                features: &f.features.planes,
                passes: refs(passes),
                dt,
            }
        }
        let others = [moved(&a, &ap, 1), moved(&b, &bp, 2)];
        let Accumulation {
            values: got,
            passes: got_passes,
            mismatch,
        } = accumulated(&c, &c.values, &refs(&cp), &others, 1.0);
        let (want, want_passes, want_mismatch) = accumulated_slow(&c, &refs(&cp), &others);
        // per neighbour, the exponent of its weight: its (3x3 patch) distance, dt times
        assert_eq!(mismatch.len(), 2);
        for (k, (g, v)) in mismatch.iter().zip(&want_mismatch).enumerate() {
            for (i, (g, v)) in g.iter().zip(v).enumerate() {
                assert!(
                    (f64::from(*g) - v).abs() <= 1e-4 * v.abs().max(1.0),
                    "neighbour {k} sample {i}: mismatch {g} against {v}"
                );
            }
        }
        for ch in 0..3 {
            for (i, (g, v)) in got[ch].rows().concat().iter().zip(&want[ch]).enumerate() {
                assert!(
                    (g - v).abs() <= 1e-4 * v.abs().max(1.0),
                    "channel {ch} sample {i}: {g} against {v}"
                );
            }
        }
        assert_eq!(got_passes.len(), 6);
        for (k, (g, v)) in got_passes.iter().zip(&want_passes).enumerate() {
            for (i, (g, v)) in g.iter().zip(v).enumerate() {
                assert!(
                    (g - v).abs() <= 1e-4 * v.abs().max(1.0),
                    "pass plane {k} sample {i}: {g} against {v}"
                );
            }
        }
        // the passes are averaged where the neighbours' match, not everywhere
        let moved_some = got_passes[0]
            .iter()
            .zip(&cp[0])
            .filter(|(g, c)| g != c)
            .count();
        assert!(
            moved_some > w * h / 2,
            "{moved_some} of {} albedo samples changed",
            w * h
        );
        // the same frame twice is itself; a frame unlike it adds nothing
        let same = accumulated(&c, &c.values, &refs(&cp), &[moved(&c, &cp, 1)], 1.0);
        assert_eq!(same.values[0].data, c.values[0].data);
        assert_eq!(same.passes, cp);
        assert!(same.mismatch[0].iter().all(|&e| e == 0.0));
        let far: Vec<Padded> = c.guide.iter().map(|g| g.scaled(1e6)).collect();
        let unlike = Moved {
            guide: &far,
            ..moved(&a, &ap, 1)
        };
        let unlike = accumulated(&c, &c.values, &refs(&cp), &[unlike], 1.0);
        assert_eq!(unlike.values[1].data, c.values[1].data);
        assert_eq!(unlike.passes, cp);
        assert!(unlike.mismatch[0].iter().all(|&e| e > 40.0));
        // without passes, only the values
        let none = accumulated(
            &c,
            &c.values,
            &[],
            &[Moved {
                passes: Vec::new(),
                ..moved(&a, &ap, 1)
            }],
            1.0,
        );
        assert!(none.passes.is_empty());
    }

    /// [`block_penalty`] pixel by pixel in f64: the box mean cut to the image, the median
    /// of a sorted copy.
    fn slow_penalty(m: &[f32], w: usize, h: usize) -> Vec<f64> {
        let r = MISMATCH_RADIUS as isize;
        let mean: Vec<f64> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as isize, (i / w) as isize);
                let (mut sum, mut n) = (0f64, 0f64);
                for yy in (y - r).max(0)..=(y + r).min(h as isize - 1) {
                    for xx in (x - r).max(0)..=(x + r).min(w as isize - 1) {
                        sum += f64::from(m[yy as usize * w + xx as usize]);
                        n += 1.0;
                    }
                }
                sum / n
            })
            .collect();
        let mut sorted = mean.clone();
        sorted.sort_by(f64::total_cmp);
        let level = f64::from(MISMATCH_OVER_MEDIAN) * sorted[sorted.len() / 2];
        mean.iter()
            .map(|v| f64::from(MISMATCH_GAIN) * (v - level).max(0.0))
            .collect()
    }

    #[test]
    fn a_block_penalty_falls_on_a_changed_region_and_nowhere_on_noise() {
        let (w, h) = (37, 23);
        // residual noise everywhere (0 to 0.5), and a region 8 pixels square that changed
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let noise: Vec<f32> = (0..w * h)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                (state >> 40) as f32 / (1u64 << 24) as f32
            })
            .collect();
        let mut m: Vec<f32> = noise.iter().map(|v| 0.5 * v).collect();
        for y in 5..13 {
            for x in 20..28 {
                m[y * w + x] += 3.0;
            }
        }
        let got = block_penalty(&m, w, h);
        let want = slow_penalty(&m, w, h);
        for (i, (g, e)) in got.iter().zip(&want).enumerate() {
            assert!(
                (f64::from(*g) - e).abs() < 1e-4,
                "pixel {i}: {g} against {e}"
            );
        }
        // inside the region the penalty is large, far from it 0
        assert!(got[9 * w + 24] > 8.0, "{}", got[9 * w + 24]);
        let far = (0..w * h).filter(|i| {
            let (x, y) = (i % w, i / w);
            !(2..16).contains(&y) || !(17..31).contains(&x)
        });
        for i in far {
            assert!(got[i] == 0.0, "pixel ({}, {}): {}", i % w, i / w, got[i]);
        }
        // a still shot: noise alone, nowhere more than twice its median after the mean
        assert!(block_penalty(&noise, w, h).iter().all(|&v| v == 0.0));
        assert!(block_penalty(&[], 0, 0).is_empty());
    }
}
