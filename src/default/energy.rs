//! The fireflies' light given back (docs/algorithm.md 3.3, "Their light given back"): the
//! firefly stage takes a firefly's light away, and where fireflies gather (a caustic, a
//! small light seen through glass) that light is real: without it the frame comes out
//! darker there than the render converges to. What the stage took from each firefly is spread again over a
//! Gaussian of [`SIGMA`] pixels and added to the output, at most [`CAP`] times the output's
//! own value. A firefly's share of its light that comes back follows how many fireflies lie
//! around it (the firefly mask under the same Gaussian, counted in lone fireflies): none
//! for a firefly alone ([`FLOOR_FIREFLIES`]), all from [`FULL_FIREFLIES`] on. Spread that
//! wide, a caustic's light comes back as the glow it converges to; a lone firefly of a few
//! samples, whose light would show as a blob, does not come back.

use rayon::prelude::*;

/// The Gaussian the energy is spread over, and the one the fireflies around a firefly are
/// counted with, in pixels.
pub(crate) const SIGMA: f64 = 8.0;
/// The Gaussian's radius: 3σ.
pub(crate) const RADIUS: usize = 24;
/// Up to this many fireflies' worth around a firefly (its own included, a lone firefly
/// being 1), none of its light comes back: 1.2, so that a lone one and one with a single
/// neighbour far off give nothing back.
pub(crate) const FLOOR_FIREFLIES: f32 = 1.2;
/// From this many fireflies' worth around a firefly, all its light comes back; between
/// the floor and this, in proportion.
pub(crate) const FULL_FIREFLIES: f32 = 6.0;
/// What is added to a pixel is at most this times its value.
pub(crate) const CAP: f32 = 0.15;

/// The normalised Gaussian weights from −[`RADIUS`] to [`RADIUS`].
fn kernel() -> [f32; 2 * RADIUS + 1] {
    let g: Vec<f64> = (0..=2 * RADIUS)
        .map(|k| {
            let d = k as f64 - RADIUS as f64;
            (-0.5 * d * d / (SIGMA * SIGMA)).exp()
        })
        .collect();
    let sum: f64 = g.iter().sum();
    std::array::from_fn(|k| (g[k] / sum) as f32)
}

/// The index `i + d` of a row or column `n` long, reflected at its ends (… 1 0 | 0 1 … n−1
/// | n−1 n−2 …) as many times as it takes: the Gaussian's weight that falls outside the
/// image folds back into it, so that spreading keeps the total.
#[inline]
fn reflect(i: usize, d: isize, n: usize) -> usize {
    let period = 2 * n as isize;
    let j = (i as isize + d).rem_euclid(period);
    if j < n as isize {
        j as usize
    } else {
        (period - 1 - j) as usize
    }
}

/// Points of a frame `width × height` (each an index and a value) spread along their rows
/// by the Gaussian (reflected at the ends): per row, the row blurred, each point added in
/// the order given, or none where no point lies. The points are few (fireflies): this
/// costs a Gaussian's taps a point, not a pixel, and holds only the rows that have points
/// (a whole plane of them had set the default preset's peak at 3840×2160, 33 MB).
fn across(points: &[(usize, f32)], width: usize, height: usize) -> Vec<Option<Vec<f32>>> {
    let g = kernel();
    let mut out: Vec<Option<Vec<f32>>> = vec![None; height];
    for &(i, v) in points {
        if v == 0.0 {
            continue;
        }
        let (x, y) = (i % width, i / width);
        let row = out[y].get_or_insert_with(|| vec![0f32; width]);
        for (k, &gk) in g.iter().enumerate() {
            row[reflect(x, k as isize - RADIUS as isize, width)] += gk * v;
        }
    }
    out
}

/// The Gaussian down the columns of `rows` (from [`across`]) at every pixel, each sum over
/// the rows in one fixed order, rows that hold nothing skipped.
fn down(rows: &[Option<Vec<f32>>], width: usize, height: usize) -> Vec<f32> {
    let g = kernel();
    let mut out = vec![0f32; width * height];
    out.par_chunks_mut(width).enumerate().for_each(|(y, out)| {
        for (k, &gk) in g.iter().enumerate() {
            let yy = reflect(y, k as isize - RADIUS as isize, height);
            if let Some(row) = &rows[yy] {
                for (o, &v) in out.iter_mut().zip(row) {
                    *o += gk * v;
                }
            }
        }
    });
    out
}

/// [`down`] with the weights `g` ([`kernel`]) at the one pixel `i`, in the same order.
fn down_at(g: &[f32], rows: &[Option<Vec<f32>>], width: usize, height: usize, i: usize) -> f32 {
    let (x, y) = (i % width, i / width);
    let mut s = 0f32;
    for (k, &gk) in g.iter().enumerate() {
        let yy = reflect(y, k as isize - RADIUS as isize, height);
        if let Some(row) = &rows[yy] {
            s += gk * row[x];
        }
    }
    s
}

/// The points blurred by the Gaussian, rows then columns (reflected at the edges, so that
/// the total is kept).
fn blur(points: &[(usize, f32)], width: usize, height: usize) -> Vec<f32> {
    down(&across(points, width, height), width, height)
}

/// What [`given_back`] gives back: per colour channel the points (an index and a value)
/// whose Gaussian it adds. Kept as points, a few per firefly, and blurred into a plane one
/// channel at a time by [`Given::plane`] when the output takes it: a frame's planes of it
/// would be a whole frame more memory beside the second pass's planes.
pub(crate) struct Given {
    points: Vec<Vec<(usize, f32)>>,
    width: usize,
    height: usize,
}

impl Given {
    /// What to give back to each pixel of colour channel `c` (linear working values,
    /// unpadded).
    pub(crate) fn plane(&self, c: usize) -> Vec<f32> {
        blur(&self.points[c], self.width, self.height)
    }
}

/// What to give back to each pixel, per colour channel (linear working values, unpadded),
/// from what the firefly stage took from each firefly of each of `frames` (one entry per
/// firefly, in the order of their indices: its index and, per channel, its value before
/// the stage less its value after, at least 0), averaged over the frames (one frame, or
/// in temporal filtering the centre and its neighbours moved onto it); `None` if nothing
/// was taken.
pub(crate) fn given_back(
    frames: &[Vec<(usize, Vec<f32>)>],
    channels: usize,
    width: usize,
    height: usize,
) -> Option<Given> {
    if frames
        .iter()
        .flatten()
        .all(|(_, t)| t.iter().all(|&v| v <= 0.0))
    {
        return None;
    }
    let per_frame = 1.0 / frames.len() as f32;
    // the fireflies, 1 each (a frame's mean), under the Gaussian, in lone fireflies: a
    // firefly alone counts its own weight at the centre, 1 / (2πσ²) (in the normalised
    // kernel, squared)
    let marks: Vec<(usize, f32)> = frames
        .iter()
        .flatten()
        .map(|(i, _)| (*i, per_frame))
        .collect();
    let mut at = std::collections::BTreeMap::new();
    for &(i, m) in &marks {
        *at.entry(i).or_insert(0f32) += m;
    }
    let g = kernel();
    let lone = g[RADIUS] * g[RADIUS];
    // reflected at the edges, so that fireflies along an edge count as many as inside;
    // but a firefly's own reflections are not other fireflies: its own weight, folded
    // back by the reflection near an edge or in a frame smaller than the Gaussian, is
    // taken as the unfolded one, so that a lone firefly counts 1 anywhere
    let fold = |i: usize, n: usize| -> f32 {
        g.iter()
            .enumerate()
            .filter(|&(k, _)| reflect(i, k as isize - RADIUS as isize, n) == i)
            .map(|(_, &gk)| gk)
            .sum()
    };
    let rows = across(&marks, width, height);
    // each firefly's share on its own (in parallel, collected in order)
    let all: Vec<&(usize, Vec<f32>)> = frames.iter().flatten().collect();
    let shares: Vec<f32> = all
        .par_iter()
        .map(|(i, _)| {
            let own = fold(i % width, width) * fold(i / width, height);
            let density = down_at(&g, &rows, width, height, *i);
            let count = (density - at[i] * (own - lone)) / lone;
            ((count - FLOOR_FIREFLIES) / (FULL_FIREFLIES - FLOOR_FIREFLIES)).clamp(0.0, 1.0)
        })
        .collect();
    let mut shared: Vec<Vec<(usize, f32)>> = vec![Vec::new(); channels];
    for ((i, t), &share) in all.into_iter().zip(&shares) {
        if share > 0.0 {
            for (points, &v) in shared.iter_mut().zip(t) {
                points.push((*i, per_frame * share * v.max(0.0)));
            }
        }
    }
    if shared.iter().all(Vec::is_empty) {
        return None;
    }
    Some(Given {
        points: shared,
        width,
        height,
    })
}

/// `v` (a linear working value of the output) with what [`given_back`] gives it, at most
/// [`CAP`] times its value.
#[inline]
pub(crate) fn add(v: f32, given: f32) -> f32 {
    v + given.min(CAP * v.max(0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every channel's plane of `given`.
    fn planes(given: Given) -> Vec<Vec<f32>> {
        (0..given.points.len()).map(|c| given.plane(c)).collect()
    }

    /// The blur in f64, straight from its definition.
    fn slow_blur(plane: &[f32], w: usize, h: usize) -> Vec<f64> {
        let g: Vec<f64> = kernel().iter().map(|&v| f64::from(v)).collect();
        let r = RADIUS as isize;
        let mut out = vec![0f64; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut s = 0f64;
                for dy in -r..=r {
                    for dx in -r..=r {
                        let (yy, xx) = (reflect(y, dy, h), reflect(x, dx, w));
                        s += g[(dy + r) as usize]
                            * g[(dx + r) as usize]
                            * f64::from(plane[yy * w + xx]);
                    }
                }
                out[y * w + x] = s;
            }
        }
        out
    }

    #[test]
    fn blur_matches_its_slow_twin_and_keeps_the_total() {
        // sizes below, at and above the radius, where the reflection folds more than once
        for &(w, h) in &[(1, 1), (3, 70), (40, 9), (61, 53)] {
            let mut plane = vec![0f32; w * h];
            let mut seed = 7u32;
            for (i, v) in plane.iter_mut().enumerate() {
                seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                if seed >> 28 == 0 || i == 0 {
                    *v = (seed >> 8) as f32 / (1u32 << 24) as f32 * 100.0;
                }
            }
            let points: Vec<(usize, f32)> = plane
                .iter()
                .enumerate()
                .filter(|(_, &v)| v != 0.0)
                .map(|(i, &v)| (i, v))
                .collect();
            let fast = blur(&points, w, h);
            let slow = slow_blur(&plane, w, h);
            for (i, (&a, &b)) in fast.iter().zip(&slow).enumerate() {
                assert!(
                    (f64::from(a) - b).abs() <= 1e-4 * (1.0 + b.abs()),
                    "{w}x{h} at {i}: {a} against {b}"
                );
            }
            let (before, after): (f64, f64) = (
                plane.iter().map(|&v| f64::from(v)).sum(),
                fast.iter().map(|&v| f64::from(v)).sum(),
            );
            assert!(
                (before - after).abs() <= 1e-4 * before,
                "{w}x{h}: total {before} became {after}"
            );
        }
    }

    #[test]
    fn energy_comes_back_in_full_where_fireflies_gather_and_less_where_one_is_alone() {
        let (w, h) = (120, 60);
        let mut taken = Vec::new();
        // a cluster: every third pixel of a 15×15 patch around (30, 30)
        for y in 23..38 {
            for x in 23..38 {
                if (x + y) % 3 == 0 {
                    taken.push((y * w + x, vec![1.0, 2.0, 0.0]));
                }
            }
        }
        // one firefly alone at (95, 30)
        taken.push((30 * w + 95, vec![1.0, 2.0, 0.0]));
        taken.sort_by_key(|t| t.0);
        let given = planes(given_back(&[taken.clone()], 3, w, h).unwrap());
        let sum = |c: usize, x0: usize, x1: usize| -> f32 {
            (0..h)
                .flat_map(|y| (x0..x1).map(move |x| y * w + x))
                .map(|i| given[c][i])
                .sum()
        };
        let cluster = taken.len() - 1;
        // the cluster's light comes back whole (its own half of the frame), the lone
        // firefly's not at all, and channel 2 took nothing and gets nothing
        assert!((sum(0, 0, 60) - cluster as f32).abs() < 0.01 * cluster as f32);
        assert!((sum(1, 0, 60) - 2.0 * cluster as f32).abs() < 0.02 * cluster as f32);
        assert_eq!(sum(0, 70, 120), 0.0);
        // two fireflies close together count as about two: some of their light comes back
        let pair: Vec<(usize, Vec<f32>)> = [30 * w + 80, 30 * w + 81]
            .map(|i| (i, vec![1.0, 1.0, 1.0]))
            .into();
        let back: f32 = given_back(&[pair], 3, w, h).unwrap().plane(0).iter().sum();
        assert!(back > 0.05 && back < 0.5, "{back}");
        // frames are averaged: the same fireflies in two frames give what one gives, and
        // beside a frame without any, half
        let one = planes(given_back(&[taken.clone()], 3, w, h).unwrap());
        let same = planes(given_back(&[taken.clone(), taken.clone()], 3, w, h).unwrap());
        let half = planes(given_back(&[taken.clone(), Vec::new()], 3, w, h).unwrap());
        let total = |g: &[Vec<f32>]| -> f32 { g[1].iter().sum() };
        assert!((total(&same) - total(&one)).abs() < 1e-3 * total(&one));
        let (h1, o1) = (total(&half), total(&one));
        assert!(h1 <= 0.501 * o1 && h1 > 0.4 * o1, "{h1} against {o1}");
        assert!(given[2].iter().all(|&v| v == 0.0));
        assert!(given_back(&[Vec::new()], 3, w, h).is_none());
    }

    #[test]
    fn a_lone_firefly_in_a_small_frame_still_counts_one() {
        // in frames smaller than the Gaussian, and at an edge or a corner of a larger one,
        // where its own reflections lie close
        for (w, h, x, y) in [
            (1, 1, 0, 0),
            (15, 15, 7, 7),
            (5, 60, 2, 30),
            (80, 60, 0, 0),
            (80, 60, 79, 30),
        ] {
            let taken = vec![(y * w + x, vec![5.0, 5.0, 5.0])];
            assert!(
                given_back(&[taken], 3, w, h).is_none(),
                "{w}x{h} at ({x}, {y})"
            );
        }
    }

    #[test]
    fn what_is_added_is_capped_by_the_value() {
        assert_eq!(add(1.0, 0.05), 1.05);
        assert_eq!(add(1.0, 5.0), 1.0 + CAP);
        assert_eq!(add(0.0, 5.0), 0.0);
        assert_eq!(add(-1.0, 5.0), -1.0);
    }
}
