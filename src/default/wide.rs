//! The wide pass (docs/algorithm.md 4.4): with an albedo that carries information, the
//! second pass's result is smoothed further, out to 31 pixels away, by five edge-avoiding
//! à-trous iterations. Each iteration is a 3×3 kernel (¼, ½, ¼ in each direction) whose
//! taps lie `2^level` pixels apart, weighted by how well a tap matches the centre in colour
//! (relative to the centre's level, in z), in albedo and in normal. The render passes are
//! what guards the edges: a flat wall, whose albedo and normal do not change, is averaged
//! over 63×63 pixels, which removes the low-frequency grain a 9×9 window leaves; another
//! material or a change of surface stops it. An RGB beauty is divided by its filtered
//! albedo first and multiplied back after ([`Demodulation`]): the iterations average the
//! light, and a texture that varies smoothly no longer stops them.

use super::pass::{exp_neg, wide_row_on};
use super::planes::Padded;
use crate::cpu::Isa;
use rayon::prelude::*;

/// Iterations: taps 1, 2, 4, 8 and 16 pixels apart.
pub(crate) const LEVELS: usize = 5;
/// How far the wide pass reads: 1 + 2 + 4 + 8 + 16 pixels.
pub(crate) const REACH: usize = (1 << LEVELS) - 1;
/// The kernel's weights along each direction.
const TAPS: [f32; 3] = [0.25, 0.5, 0.25];
/// A tap's colour distance (L1 over the channels, in z) is divided by this fraction of the
/// centre's mean z (plus [`COLOUR_FLOOR`]): loose, since the passes guard the edges, and
/// relative, so that a bright light stays apart from its darker surroundings.
pub(crate) const COLOUR_TOLERANCE: f32 = 0.2;
/// See [`COLOUR_TOLERANCE`]; z is about 1 at the frame's median level.
pub(crate) const COLOUR_FLOOR: f32 = 0.02;
/// A tap's albedo distance (L1 over the three channels, in reflectance) is divided by this
/// where the values are not demodulated (a beauty that is not RGB): strict, since it is
/// what keeps texels apart.
pub(crate) const ALBEDO_TOLERANCE: f32 = 0.02;
/// ... and by this where they are: the texture is divided out, and the albedo need only
/// keep materials apart. 0.4 and 1.0 score within 0.1 dB of it at 2–16 spp on the three
/// fixtures with passes; with a floor of 0.02, 0.1 and 0.02 score up to 0.4 and 1.0 dB
/// below 0.4 (docs/algorithm.md 4.4).
pub(crate) const DEMODULATED_ALBEDO_TOLERANCE: f32 = 0.6;
/// The values of an RGB beauty are divided by the filtered albedo plus this (reflectance)
/// before the wide pass and multiplied by it after: 0.01 scores up to 0.13 dB lower, 0.02
/// up to 0.3.
pub(crate) const DEMODULATION_FLOOR: f32 = 0.005;
/// A tap's normal distance (L1 of unit vectors) is divided by this.
pub(crate) const NORMAL_TOLERANCE: f32 = 0.1;

/// A feature plane and what its L1 distance is multiplied by.
pub(crate) struct Guard<'a> {
    pub(crate) plane: &'a Padded,
    pub(crate) inv_tolerance: f32,
}

/// What the wide pass reads of the render passes.
pub(crate) struct Wide<'a> {
    pub(crate) guards: Vec<Guard<'a>>,
    /// The albedo the values are divided by, if they are.
    pub(crate) demodulate: Option<Demodulation<'a>>,
}

/// The albedo the values are divided by (each colour channel by its own channel, plus
/// [`DEMODULATION_FLOOR`]) before the wide pass and multiplied by after it: planes
/// (unpadded) that hold it divided by `scale`.
#[derive(Clone, Copy)]
pub(crate) struct Demodulation<'a> {
    pub(crate) albedo: &'a [Vec<f32>],
    pub(crate) scale: f32,
}

impl Demodulation<'_> {
    /// What channel `c`'s sample `i` is divided by.
    #[inline(always)]
    pub(crate) fn divisor(&self, c: usize, i: usize) -> f32 {
        (self.albedo[c][i] * self.scale).max(0.0) + DEMODULATION_FLOOR
    }

    /// Divides every plane of `values` by its albedo channel, in place.
    pub(crate) fn divide(&self, values: &mut [Vec<f32>]) {
        self.each(values, |v, d| *v /= d);
    }

    /// Multiplies every plane of `values` by its albedo channel, in place: undoes
    /// [`Demodulation::divide`].
    pub(crate) fn multiply(&self, values: &mut [Vec<f32>]) {
        self.each(values, |v, d| *v *= d);
    }

    /// `op` on every sample of `values` with its [`Demodulation::divisor`].
    fn each(&self, values: &mut [Vec<f32>], op: impl Fn(&mut f32, f32) + Sync) {
        for (c, plane) in values.iter_mut().enumerate() {
            plane
                .par_iter_mut()
                .enumerate()
                .for_each(|(i, v)| op(v, self.divisor(c, i)));
        }
    }
}

/// The wide pass over `values` (linear working values, one plane per colour channel,
/// unpadded), in place, guarded by `guards`.
pub(crate) fn wide_pass(values: &mut [Vec<f32>], width: usize, height: usize, guards: &[Guard]) {
    wide_pass_on(Isa::detect(), values, width, height, guards);
}

/// [`wide_pass`] with its row loop built for `isa`.
fn wide_pass_on(isa: Isa, values: &mut [Vec<f32>], width: usize, height: usize, guards: &[Guard]) {
    let guards = Guards::new(guards, width, height);
    guarded_on(isa, values, width, height, &guards);
}

/// The guards of a wide pass in the bordered form its iterations read: a copy, so that
/// the feature planes they come from may go before the iterations run.
pub(crate) struct Guards {
    planes: Extended,
    inv_tolerance: Vec<f32>,
}

impl Guards {
    /// The copy of `guards`, planes `width × height` (their interiors).
    pub(crate) fn new(guards: &[Guard], width: usize, height: usize) -> Guards {
        let inv_tolerance = guards.iter().map(|g| g.inv_tolerance).collect();
        Guards::copied(guards.iter().map(|g| g.plane), inv_tolerance, width, height)
    }

    /// [`Guards::new`] of feature planes it is given (`width × height` interiors), with
    /// each guard's factor: each plane goes once it is copied, before the next is, so the
    /// copy's pages come in as the planes' go.
    pub(crate) fn of_planes(
        planes: Vec<Padded>,
        inv_tolerance: Vec<f32>,
        width: usize,
        height: usize,
    ) -> Guards {
        Guards::copied(planes.into_iter(), inv_tolerance, width, height)
    }

    /// The bordered copy of `planes`, one plane at a time (an owned plane goes once
    /// copied), with their factors.
    fn copied<P: std::borrow::Borrow<Padded>>(
        planes: impl ExactSizeIterator<Item = P>,
        inv_tolerance: Vec<f32>,
        width: usize,
        height: usize,
    ) -> Guards {
        debug_assert_eq!(planes.len(), inv_tolerance.len());
        if width == 0 || height == 0 {
            // nothing to filter ([`guarded_on`] returns at once)
            let planes = Extended::zeros(planes.len(), width, 0);
            return Guards {
                planes,
                inv_tolerance,
            };
        }
        let n = planes.len();
        let mut e = Extended::zeros(n, width, height);
        for (k, plane) in planes.enumerate() {
            e.copy_plane(k, &plane.borrow().rows(), width, height);
        }
        // (no guards: no rows to repeat)
        if n > 0 {
            e.repeat_end_rows(height);
        }
        Guards {
            planes: e,
            inv_tolerance,
        }
    }
}

/// [`wide_pass`] guarded by a copy made before ([`Guards::new`]).
pub(crate) fn wide_pass_guarded(
    values: &mut [Vec<f32>],
    width: usize,
    height: usize,
    guards: &Guards,
) {
    guarded_on(Isa::detect(), values, width, height, guards);
}

/// [`wide_pass_guarded`] with its row loop built for `isa`. The values' own planes are
/// let go while the iterations run (they read and write bordered copies) and made again
/// for the result, once the iterations' second set of planes is freed.
fn guarded_on(isa: Isa, values: &mut [Vec<f32>], width: usize, height: usize, guards: &Guards) {
    let nc = values.len();
    if nc == 0 || width == 0 || height == 0 {
        return;
    }
    let (guard_planes, inv_tolerance) = (&guards.planes, &guards.inv_tolerance[..]);
    // two sets of planes made once, each iteration reading one and writing the other
    // (and the colour term's z taken from the values as it reads them), instead of two
    // fresh bordered copies and a result buffer at every iteration: in a fresh process
    // new pages cost about as much as the arithmetic done on them
    let value_rows: Vec<Vec<&[f32]>> = values.iter().map(|p| rows(p, width)).collect();
    let mut current = Extended::new(&value_rows, width, height);
    values.iter_mut().for_each(|p| *p = Vec::new());
    let mut next = Extended::zeros(nc, width, height);
    for level in 0..LEVELS {
        let level = Level {
            step: 1 << level,
            width,
            values: &current,
            guards: guard_planes,
            inv_tolerance,
        };
        let per_task = (height / (4 * rayon::current_num_threads())).clamp(1, TASK_ROWS);
        strided_tasks(next.rows_inside_mut(height).collect(), level.step, per_task)
            .into_par_iter()
            .for_each(|task| {
                for (y, out) in task {
                    wide_row_on(isa, &level, y, out);
                    repeat_sides(out, nc, width);
                }
            });
        next.repeat_end_rows(height);
        std::mem::swap(&mut current, &mut next);
    }
    drop(next);
    for (c, plane) in values.iter_mut().enumerate() {
        *plane = vec![0f32; width * height];
        plane
            .par_chunks_mut(width)
            .enumerate()
            .for_each(|(y, o)| o.copy_from_slice(&current.row(c, y as isize)[BORDER..][..width]));
    }
}

/// Rows one task of [`strided_tasks`] filters at most: fewer where the frame would
/// otherwise give fewer than four tasks a thread.
const TASK_ROWS: usize = 16;

/// The rows of an iteration whose taps lie `step` apart, numbered, in tasks of up to
/// `per_task` rows `step` apart (y, y + step, y + 2·step, ...): row y + step reads two
/// of the three rows row y read (y and y + step), which are then still in the cache. Taken
/// in raster order, a row is read again only `step` rows later, and at the widest steps a
/// frame's rows of values and guards do not stay in the cache that long. Each row's
/// arithmetic is the same in either order.
fn strided_tasks<T>(rows: Vec<T>, step: usize, per_task: usize) -> Vec<Vec<(usize, T)>> {
    let height = rows.len();
    let mut rows: Vec<Option<T>> = rows.into_iter().map(Some).collect();
    let mut tasks = Vec::with_capacity(height.div_ceil(per_task) + step);
    for first in 0..step.min(height) {
        let ys: Vec<usize> = (first..height).step_by(step).collect();
        for chunk in ys.chunks(per_task) {
            tasks.push(
                chunk
                    .iter()
                    .map(|&y| (y, rows[y].take().expect("each row is in one task")))
                    .collect(),
            );
        }
    }
    tasks
}

/// The rows of an unpadded plane `width` wide.
fn rows(plane: &[f32], width: usize) -> Vec<&[f32]> {
    plane.chunks_exact(width).collect()
}

/// The rows `dy` = −s, 0, s away from row `y` of every plane of `planes`.
fn tap_rows(planes: &Extended, y: isize, s: isize) -> [Vec<&[f32]>; 3] {
    [-s, 0, s].map(|dy| (0..planes.planes).map(|p| planes.row(p, y + dy)).collect())
}

/// Fills the border of one row of every plane of an [`Extended`] (`block`, the planes'
/// rows one after the other) from its end samples, as [`Extended`] describes.
fn repeat_sides(block: &mut [f32], planes: usize, width: usize) {
    let stride = block.len() / planes;
    for row in block.chunks_exact_mut(stride) {
        let (first, last) = (row[BORDER], row[BORDER + width - 1]);
        let (left, rest) = row.split_at_mut(BORDER);
        left.iter_mut().for_each(|v| *v = first);
        rest[width..].iter_mut().for_each(|v| *v = last);
    }
}

/// Planes with [`BORDER`] samples on every side (and [`CHUNK`] more on the right) that
/// repeat their border, so that a tap up to 16 pixels outside the image reads the nearest
/// sample inside, as a clamp would. The planes' rows are interleaved (row y of every
/// plane, then row y + 1 of every plane), so that the rows a tap reads do not all fall on
/// the same cache sets, as the same offset into separate page-aligned planes would.
pub(crate) struct Extended {
    data: Vec<f32>,
    stride: usize,
    planes: usize,
}

/// The border of an [`Extended`] plane: at least the largest step.
const BORDER: usize = 1 << (LEVELS - 1);

impl Extended {
    /// `planes` planes for an image `width × height`, all zero.
    fn zeros(planes: usize, width: usize, height: usize) -> Extended {
        // CHUNK more on the right, so that the last chunk of a row may read a whole chunk
        let stride = width + 2 * BORDER + CHUNK;
        Extended {
            data: vec![0f32; stride * planes * (height + 2 * BORDER)],
            stride,
            planes,
        }
    }

    /// The planes whose rows are `rows[plane]`, `width` long, `height` of them.
    fn new(rows: &[Vec<&[f32]>], width: usize, height: usize) -> Extended {
        let mut e = Extended::zeros(rows.len(), width, height);
        if rows.is_empty() {
            return e;
        }
        e.rows_inside_mut(height)
            .enumerate()
            .for_each(|(y, block)| {
                let stride = block.len() / rows.len();
                for (out, p) in block.chunks_exact_mut(stride).zip(rows) {
                    out[BORDER..][..width].copy_from_slice(p[y]);
                }
                repeat_sides(block, rows.len(), width);
            });
        e.repeat_end_rows(height);
        e
    }

    /// Plane `k`'s rows `rows` (`width` long, `height` of them), its sides repeated, as
    /// [`Extended::new`] makes them; the rows above and below are left to
    /// [`Extended::repeat_end_rows`].
    fn copy_plane(&mut self, k: usize, rows: &[&[f32]], width: usize, height: usize) {
        let planes = self.planes;
        self.rows_inside_mut(height)
            .enumerate()
            .for_each(|(y, block)| {
                let stride = block.len() / planes;
                let row = &mut block[k * stride..][..stride];
                row[BORDER..][..width].copy_from_slice(rows[y]);
                repeat_sides(row, 1, width);
            });
    }

    /// Rows 0 to `height` − 1, each the block of every plane's row.
    fn rows_inside_mut(&mut self, height: usize) -> rayon::slice::ChunksExactMut<'_, f32> {
        let block = self.stride * self.planes;
        self.data[BORDER * block..(BORDER + height) * block].par_chunks_exact_mut(block)
    }

    /// Fills the rows above and below the image (`height` rows) with its first and last.
    fn repeat_end_rows(&mut self, height: usize) {
        let block = self.stride * self.planes;
        let (above, rest) = self.data.split_at_mut(BORDER * block);
        let (inside, below) = rest.split_at_mut(height * block);
        let (first, last) = (&inside[..block], &inside[(height - 1) * block..]);
        above
            .chunks_exact_mut(block)
            .for_each(|r| r.copy_from_slice(first));
        below
            .chunks_exact_mut(block)
            .for_each(|r| r.copy_from_slice(last));
    }

    /// Row `y` (from −[`BORDER`] to height − 1 + BORDER) of plane `p`, from column −BORDER.
    #[inline(always)]
    fn row(&self, p: usize, y: isize) -> &[f32] {
        let start = ((y + BORDER as isize) as usize * self.planes + p) * self.stride;
        &self.data[start..start + self.stride]
    }
}

/// One iteration of the wide pass: its taps `step` apart, the values it averages (one
/// plane per colour channel), and the guards with their factors.
pub(crate) struct Level<'a> {
    step: usize,
    width: usize,
    values: &'a Extended,
    guards: &'a Extended,
    inv_tolerance: &'a [f32],
}

/// Pixels of a row taken at once: a chunk's running sums stay in registers while the taps
/// are walked (four AVX-512 vectors, eight AVX2 ones, sixteen of SSE2).
const CHUNK: usize = 64;

/// The chunk of `row` that starts `offset` samples in.
#[inline(always)]
fn chunk(row: &[f32], offset: usize) -> &[f32; CHUNK] {
    row[offset..offset + CHUNK].try_into().unwrap()
}

/// What the colour term compares: √ of a working value (a negative one as 0).
#[inline(always)]
fn z_of(v: f32) -> f32 {
    v.max(0.0).sqrt()
}

/// Row `y` of one iteration, into `out` (the row of every plane of an [`Extended`] like
/// the level's values, written inside the image only). Taps outside the image read its
/// border (the planes are [`Extended`]). Every pixel's sums run over the taps, channels
/// and guards in one fixed order, with no fused multiply-add, whatever the instruction set
/// the loops over a chunk are vectorised for: the same bits on each. The last chunk of a
/// row computes lanes past its end too (from the border's samples) and keeps only those
/// inside.
#[inline(always)]
pub(crate) fn filter_row(level: &Level, y: usize, out: &mut [f32]) {
    let Level {
        step,
        width,
        values,
        guards,
        inv_tolerance,
    } = *level;
    let nc = values.planes;
    let inv_nc = 1.0 / nc as f32;
    let (y, s) = (y as isize, step as isize);
    let (vs, gs) = (tap_rows(values, y, s), tap_rows(guards, y, s));
    for x0 in (0..width).step_by(CHUNK) {
        let n = CHUNK.min(width - x0);
        // column x of the image is BORDER + x in an extended row
        let centre = BORDER + x0;
        let mut zc = [[0f32; CHUNK]; 4];
        for (zc, r) in zc.iter_mut().zip(&vs[1]) {
            for (z, &v) in zc.iter_mut().zip(chunk(r, centre)) {
                *z = z_of(v);
            }
        }
        let mut zbar = [0f32; CHUNK];
        for zc in &zc[..nc] {
            for (a, &v) in zbar.iter_mut().zip(zc) {
                *a += v;
            }
        }
        let inv_colour = zbar.map(|v| 1.0 / (COLOUR_TOLERANCE * (v * inv_nc + COLOUR_FLOOR)));
        let mut den = [0f32; CHUNK];
        let mut acc = [[0f32; CHUNK]; 4];
        for ky in 0..3 {
            for (kx, &tap) in TAPS.iter().enumerate() {
                let k = TAPS[ky] * tap;
                let at = centre + kx * step - step;
                if ky == 1 && kx == 1 {
                    // the centre's own tap: every distance is 0, and exp_neg(0) is exactly 1
                    den.iter_mut().for_each(|d| *d += k);
                    for (r, a) in vs[1].iter().zip(acc.iter_mut()) {
                        for (a, &v) in a.iter_mut().zip(chunk(r, centre)) {
                            *a += k * v;
                        }
                    }
                    continue;
                }
                let mut t = [0f32; CHUNK];
                for (r, zc) in vs[ky].iter().zip(&zc) {
                    for ((t, &a), &b) in t.iter_mut().zip(chunk(r, at)).zip(zc) {
                        *t += (z_of(a) - b).abs();
                    }
                }
                for (t, &i) in t.iter_mut().zip(&inv_colour) {
                    *t *= i;
                }
                for ((r, c), &inv) in gs[ky].iter().zip(&gs[1]).zip(inv_tolerance) {
                    for ((t, &a), &b) in t.iter_mut().zip(chunk(r, at)).zip(chunk(c, centre)) {
                        *t += (a - b).abs() * inv;
                    }
                }
                for (t, d) in t.iter_mut().zip(den.iter_mut()) {
                    *t = k * exp_neg(*t);
                    *d += *t;
                }
                for (r, a) in vs[ky].iter().zip(acc.iter_mut()) {
                    for ((a, &w), &v) in a.iter_mut().zip(&t).zip(chunk(r, at)) {
                        *a += w * v;
                    }
                }
            }
        }
        // the centre's own tap has weight ¼, so den ≥ ¼
        let stride = values.stride;
        for (o, a) in out.chunks_exact_mut(stride).zip(&acc) {
            let o = &mut o[BORDER + x0..][..n];
            for ((o, &a), &d) in o.iter_mut().zip(&a[..n]).zip(&den[..n]) {
                *o = a / d;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::default::testing::{matches_twin_on_every_isa, planes};

    /// The wide pass in f64 with the standard exp, pixel by pixel.
    fn slow(values: &[Vec<f32>], w: usize, h: usize, guards: &[(Vec<f32>, f64)]) -> Vec<Vec<f64>> {
        let mut v: Vec<Vec<f64>> = values
            .iter()
            .map(|p| p.iter().map(|&a| f64::from(a)).collect())
            .collect();
        let nc = v.len();
        for level in 0..LEVELS {
            let step = 1isize << level;
            let z: Vec<Vec<f64>> = v
                .iter()
                .map(|p| p.iter().map(|a| a.max(0.0).sqrt()).collect())
                .collect();
            let mut next = v.clone();
            for y in 0..h as isize {
                for x in 0..w as isize {
                    let i = (y * w as isize + x) as usize;
                    let zbar = z.iter().map(|p| p[i]).sum::<f64>() / nc as f64;
                    let tol = 0.2 * (zbar + 0.02);
                    let (mut acc, mut den) = (vec![0f64; nc], 0f64);
                    for ky in -1..=1isize {
                        for kx in -1..=1isize {
                            let yy = (y + ky * step).clamp(0, h as isize - 1);
                            let xx = (x + kx * step).clamp(0, w as isize - 1);
                            let j = (yy * w as isize + xx) as usize;
                            let mut t = z.iter().map(|p| (p[j] - p[i]).abs()).sum::<f64>() / tol;
                            for (g, inv) in guards {
                                t += (f64::from(g[j]) - f64::from(g[i])).abs() * inv;
                            }
                            let k = |d: isize| if d == 0 { 0.5 } else { 0.25 };
                            let wt = k(ky) * k(kx) * (-t.min(43.0)).exp();
                            den += wt;
                            for c in 0..nc {
                                acc[c] += wt * v[c][j];
                            }
                        }
                    }
                    for c in 0..nc {
                        next[c][i] = acc[c] / den;
                    }
                }
            }
            v = next;
        }
        v
    }

    #[test]
    fn wide_pass_matches_slow_twin() {
        // wide and narrow frames, so that the clamped taps of every level are met
        for (w, h) in [(40, 37), (5, 70), (1, 9), (9, 1)] {
            let values = planes(w, h, 3, 5);
            let guide = planes(w, h, 2, 9);
            let padded: Vec<Padded> = guide
                .iter()
                .map(|g| Padded::map(g, w, h, 4, |v| v))
                .collect();
            let guards = [
                Guard {
                    plane: &padded[0],
                    inv_tolerance: 3.0,
                },
                Guard {
                    plane: &padded[1],
                    inv_tolerance: 0.5,
                },
            ];
            let want = slow(
                &values,
                w,
                h,
                &[(guide[0].clone(), 3.0), (guide[1].clone(), 0.5)],
            );
            matches_twin_on_every_isa(&want, 1e-3, &format!("{w}×{h}"), |isa| {
                let mut got = values.clone();
                wide_pass_on(isa, &mut got, w, h, &guards);
                got
            });
        }
    }

    /// Guards made of planes given to them, each let go as it is copied, and of the same
    /// planes lent are the one-pass copy the wide pass makes of its values, bit for bit,
    /// borders and all.
    #[test]
    fn guards_of_given_planes_are_the_lent_planes_copy() {
        for (w, h, n) in [(40, 37, 6), (5, 70, 3), (1, 9, 2), (9, 1, 6)] {
            let guide = planes(w, h, n, 13);
            let pad = |g: &Vec<f32>| Padded::map(g, w, h, 11, |v| v);
            let padded: Vec<Padded> = guide.iter().map(pad).collect();
            let factors: Vec<f32> = (0..n).map(|k| 0.5 + k as f32).collect();
            let guards: Vec<Guard> = padded
                .iter()
                .zip(&factors)
                .map(|(plane, &inv_tolerance)| Guard {
                    plane,
                    inv_tolerance,
                })
                .collect();
            let lent = Guards::new(&guards, w, h);
            // both as the one-pass copy the wide pass makes of its values
            let rows: Vec<Vec<&[f32]>> = padded.iter().map(|p| p.rows()).collect();
            let whole = Extended::new(&rows, w, h);
            let given = Guards::of_planes(guide.iter().map(pad).collect(), factors.clone(), w, h);
            let bits =
                |g: &Guards| -> Vec<u32> { g.planes.data.iter().map(|v| v.to_bits()).collect() };
            let want: Vec<u32> = whole.data.iter().map(|v| v.to_bits()).collect();
            assert_eq!(bits(&given), want, "{w}×{h}, {n} planes, given");
            assert_eq!(bits(&lent), want, "{w}×{h}, {n} planes, lent");
            assert_eq!(given.inv_tolerance, lent.inv_tolerance);
            assert_eq!(given.planes.stride, lent.planes.stride);
        }
    }

    #[test]
    fn strided_tasks_hold_every_row_once_in_steps() {
        for (height, step, per_task) in [
            (0, 1, 16),
            (1, 16, 16),
            (5, 1, 16),
            (37, 4, 16),
            (100, 16, 16),
            (7, 16, 16),
            (1080, 16, 4),
            (9, 2, 1),
        ] {
            let tasks = strided_tasks((0..height).collect(), step, per_task);
            let mut seen: Vec<usize> = tasks
                .iter()
                .flatten()
                .map(|&(y, v)| {
                    assert_eq!(y, v);
                    y
                })
                .collect();
            seen.sort_unstable();
            assert_eq!(seen, (0..height).collect::<Vec<_>>());
            for task in &tasks {
                assert!(!task.is_empty() && task.len() <= per_task);
                assert!(task.windows(2).all(|w| w[1].0 == w[0].0 + step));
            }
        }
    }

    #[test]
    fn a_flat_frame_stays_flat_and_a_lone_value_keeps_its_place() {
        let (w, h) = (33, 21);
        let mut values = vec![vec![0.5f32; w * h]; 3];
        wide_pass(&mut values, w, h, &[]);
        assert!(values.iter().flatten().all(|&v| v == 0.5));
        // a bright 2×2 spot 50× its surroundings stays where it is: the colour term keeps
        // its taps apart from the background's
        let mut values = vec![vec![0.1f32; w * h]; 3];
        for (y, x) in [(10, 16), (10, 17), (11, 16), (11, 17)] {
            values.iter_mut().for_each(|p| p[y * w + x] = 5.0);
        }
        let before: f32 = values[0].iter().sum();
        wide_pass(&mut values, w, h, &[]);
        let spot: f32 = [(10, 16), (10, 17), (11, 16), (11, 17)]
            .iter()
            .map(|(y, x)| values[0][y * w + x] - 0.1)
            .sum();
        assert!(spot > 0.99 * 4.0 * 4.9, "the spot kept {spot}");
        let after: f32 = values[0].iter().sum();
        assert!((after - before).abs() < 1e-3 * before, "{before} → {after}");
    }
}
