//! Planes as the default preset's stages hold them: padded for the filtering passes'
//! windows, and the separable box mean two stages take of them.

use crate::cpu::MAX_LANES;
use rayon::prelude::*;

/// A plane with a border of `pad` pixels on every side, and [`MAX_LANES`] more columns on
/// the right so that a group of lanes may run past the last column.
pub(crate) struct Padded {
    pub(crate) data: Vec<f32>,
    pub(crate) width: usize,
    pub(crate) height: usize,
    pub(crate) stride: usize,
    pub(crate) pad: usize,
}

impl Padded {
    /// A zero plane.
    pub(crate) fn zeros(width: usize, height: usize, pad: usize) -> Padded {
        let stride = width + 2 * pad + MAX_LANES;
        Padded {
            data: vec![0f32; stride * (height + 2 * pad)],
            width,
            height,
            stride,
            pad,
        }
    }

    /// `f` of every sample of `plane`, with a zero border.
    pub(crate) fn map(
        plane: &[f32],
        width: usize,
        height: usize,
        pad: usize,
        f: impl Fn(f32) -> f32 + Sync,
    ) -> Padded {
        let mut p = Padded::zeros(width, height, pad);
        p.rows_mut()
            .into_par_iter()
            .zip(plane.par_chunks_exact(width))
            .for_each(|(o, s)| o.iter_mut().zip(s).for_each(|(o, &v)| *o = f(v)));
        p
    }

    /// A copy with every sample times `f`.
    pub(crate) fn scaled(&self, f: f32) -> Padded {
        Padded {
            data: self.data.par_iter().map(|v| v * f).collect(),
            ..*self
        }
    }

    /// √ of every sample (negatives as 0), without the padding.
    pub(crate) fn sqrt_unpadded(&self) -> Vec<f32> {
        let mut out = vec![0f32; self.width * self.height];
        out.par_chunks_exact_mut(self.width)
            .zip(self.rows().into_par_iter())
            .for_each(|(o, r)| {
                o.iter_mut()
                    .zip(r)
                    .for_each(|(o, &v)| *o = v.max(0.0).sqrt())
            });
        out
    }

    /// The image's rows.
    pub(crate) fn rows(&self) -> Vec<&[f32]> {
        let (pad, width) = (self.pad, self.width);
        self.data
            .chunks_exact(self.stride)
            .skip(pad)
            .take(self.height)
            .map(|r| &r[pad..pad + width])
            .collect()
    }

    /// The plane's interior, unpadded (`width × height`), in its own buffer: each row
    /// moved forward to its place (rows in order, so that none is overwritten before it
    /// has moved), the rest let go.
    pub(crate) fn into_unpadded(self) -> Vec<f32> {
        let Padded {
            mut data,
            width,
            height,
            stride,
            pad,
        } = self;
        for y in 0..height {
            let from = (y + pad) * stride + pad;
            data.copy_within(from..from + width, y * width);
        }
        data.truncate(width * height);
        data.shrink_to_fit();
        data
    }

    /// Index of pixel (x, y) in `data`.
    #[inline]
    pub(crate) fn at(&self, x: usize, y: usize) -> usize {
        (y + self.pad) * self.stride + x + self.pad
    }

    /// The image's rows, for writing.
    pub(crate) fn rows_mut(&mut self) -> Vec<&mut [f32]> {
        let (pad, width) = (self.pad, self.width);
        self.data
            .chunks_exact_mut(self.stride)
            .skip(pad)
            .take(self.height)
            .map(|r| &mut r[pad..pad + width])
            .collect()
    }
}

/// `f` of every sample of `plane` (`width × height`, `width` ≥ 1), with `pad` samples on
/// every side repeating the edge: `height + 2·pad` rows of `width + 2·pad`, made in
/// parallel rows (each row's values are the same whatever the thread count).
pub(crate) fn edge_replicated(
    plane: &[f32],
    width: usize,
    height: usize,
    pad: usize,
    f: impl Fn(f32) -> f32 + Sync,
) -> Vec<f32> {
    let stride = width + 2 * pad;
    let mut d = vec![0f32; stride * (height + 2 * pad)];
    d.par_chunks_exact_mut(stride)
        .enumerate()
        .for_each(|(yy, row)| {
            let y = (yy as isize - pad as isize).clamp(0, height as isize - 1);
            let src = &plane[y as usize * width..][..width];
            let inside = &mut row[pad..][..width];
            inside.iter_mut().zip(src).for_each(|(o, &v)| *o = f(v));
            let (first, last) = (inside[0], inside[width - 1]);
            row[..pad].iter_mut().for_each(|v| *v = first);
            row[pad + width..].iter_mut().for_each(|v| *v = last);
        });
    d
}

/// Fills `planes` (each `width` wide) a band of `rows` rows at a time, the bands in
/// parallel: `fill` gets a thread's scratch (made by `scratch`), the band's first row,
/// its number of rows, and the band of every plane, in plane order.
pub(crate) fn for_each_band<S>(
    planes: &mut [Vec<f32>],
    width: usize,
    rows: usize,
    scratch: impl Fn() -> S + Sync + Send,
    fill: impl Fn(&mut S, usize, usize, &mut [&mut [f32]]) + Sync + Send,
) {
    let height = planes.first().map_or(0, |p| p.len() / width.max(1));
    row_bands(planes, width, rows)
        .into_par_iter()
        .enumerate()
        .for_each_init(scratch, |s, (b, mut band)| {
            let y0 = b * rows;
            fill(s, y0, rows.min(height - y0), &mut band);
        });
}

/// `planes` (each `width` wide) cut into bands of `rows` rows: per band, the band of
/// every plane, in plane order.
fn row_bands(planes: &mut [Vec<f32>], width: usize, rows: usize) -> Vec<Vec<&mut [f32]>> {
    let height = planes.first().map_or(0, |p| p.len() / width.max(1));
    let mut bands: Vec<Vec<&mut [f32]>> = (0..height.div_ceil(rows)).map(|_| Vec::new()).collect();
    for plane in planes.iter_mut() {
        for (band, list) in plane.chunks_mut(rows * width).zip(bands.iter_mut()) {
            list.push(band);
        }
    }
    bands
}

/// Row `y` of `plane` with its end samples repeated once on either side, into `out`
/// (`width + 2` long); `y` is clamped to the image.
pub(crate) fn replicated_row(
    plane: &[f32],
    width: usize,
    height: usize,
    y: isize,
    out: &mut [f32],
) {
    let y = y.clamp(0, height as isize - 1) as usize;
    let src = &plane[y * width..(y + 1) * width];
    out[0] = src[0];
    out[1..=width].copy_from_slice(src);
    out[width + 1] = src[width - 1];
}

/// What a box mean does with the part of a window outside the image.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(crate) enum Edges {
    /// The window is cut to the image: the mean is over the samples that exist.
    Cut,
    /// Rows and columns outside the image repeat the image's edge.
    Repeat,
}

/// `f((Σ over the (2r+1)² window) / count)` of `plane`, separably, into the rows `out`,
/// the window's part outside the image treated as `edges` says; `tmp` is scratch of the
/// plane's size.
#[allow(clippy::too_many_arguments)]
pub(crate) fn box_mean_into(
    plane: &[f32],
    width: usize,
    height: usize,
    r: usize,
    edges: Edges,
    tmp: &mut [f32],
    out: Vec<&mut [f32]>,
    f: impl Fn(f32) -> f32 + Sync,
) {
    box_rows(plane, width, r, edges, tmp);
    box_columns(tmp, width, height, r, edges, out, f);
}

/// [`box_mean_into`] of `plane` written over `plane` itself, with `tmp` as scratch: the
/// same bits (the whole-plane twin of the texture measure's means, for the tests).
#[cfg(test)]
pub(crate) fn box_mean_in_place(
    plane: &mut [f32],
    width: usize,
    height: usize,
    r: usize,
    edges: Edges,
    tmp: &mut [f32],
) {
    box_rows(plane, width, r, edges, tmp);
    box_columns(
        tmp,
        width,
        height,
        r,
        edges,
        plane.chunks_exact_mut(width).collect(),
        |v| v,
    );
}

/// The first half of [`box_mean_into`]: each row's means along the row, into `tmp`.
fn box_rows(plane: &[f32], width: usize, r: usize, edges: Edges, tmp: &mut [f32]) {
    tmp.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
        box_row(&plane[y * width..(y + 1) * width], r, edges, row);
    });
}

/// The means of one row `src` along the row, radius `r`, into `row` (as long).
pub(crate) fn box_row(src: &[f32], r: usize, edges: Edges, row: &mut [f32]) {
    let width = src.len();
    let edge = |x: usize| match edges {
        Edges::Cut => {
            let (a, b) = (x.saturating_sub(r), (x + r + 1).min(width));
            src[a..b].iter().sum::<f32>() / (b - a) as f32
        }
        Edges::Repeat => {
            let mut sum = 0f32;
            for xx in x as isize - r as isize..=(x + r) as isize {
                sum += src[xx.clamp(0, width as isize - 1) as usize];
            }
            sum / (2 * r + 1) as f32
        }
    };
    if width <= 2 * r {
        row.iter_mut().enumerate().for_each(|(x, o)| *o = edge(x));
        return;
    }
    // the interior, one shifted row at a time: the same additions in the same order
    let inner = &mut row[r..width - r];
    inner.copy_from_slice(&src[..width - 2 * r]);
    for k in 1..=2 * r {
        inner
            .iter_mut()
            .zip(&src[k..width - 2 * r + k])
            .for_each(|(o, v)| *o += v);
    }
    let n = (2 * r + 1) as f32;
    inner.iter_mut().for_each(|o| *o /= n);
    for x in (0..r).chain(width - r..width) {
        row[x] = edge(x);
    }
}

/// The second half of [`box_mean_into`]: `f` of the means of `tmp`'s row means down the
/// columns, into the rows `out`.
pub(crate) fn box_columns(
    tmp: &[f32],
    width: usize,
    height: usize,
    r: usize,
    edges: Edges,
    out: Vec<&mut [f32]>,
    f: impl Fn(f32) -> f32 + Sync,
) {
    let at = |yy: usize| &tmp[yy * width..(yy + 1) * width];
    out.into_par_iter().enumerate().for_each(|(y, row)| {
        box_column(at, y, height, r, edges, row, &f);
    });
}

/// Row `y` of an image `height` rows tall: `f` of the means down the columns, radius `r`,
/// of the row means `at(yy)` gives for row `yy`, into `row`.
pub(crate) fn box_column<'t>(
    at: impl Fn(usize) -> &'t [f32],
    y: usize,
    height: usize,
    r: usize,
    edges: Edges,
    row: &mut [f32],
    f: impl Fn(f32) -> f32,
) {
    // the rows of the window, added in order, so each sum is the same as a per-pixel
    // loop over them
    let (a, b) = match edges {
        Edges::Cut => (
            y.saturating_sub(r) as isize,
            (y + r + 1).min(height) as isize,
        ),
        Edges::Repeat => (y as isize - r as isize, (y + r + 1) as isize),
    };
    let at = |yy: isize| at(yy.clamp(0, height as isize - 1) as usize);
    row.copy_from_slice(at(a));
    for yy in a + 1..b {
        for (o, t) in row.iter_mut().zip(at(yy)) {
            *o += t;
        }
    }
    let n = (b - a) as f32;
    row.iter_mut().for_each(|o| *o = f(*o / n));
}

/// The `r`-radius box mean of each plane of `z` (outside the image, its edges repeat), as
/// padded planes with a border of `pad`.
pub(crate) fn box_means(
    z: &[Vec<f32>],
    width: usize,
    height: usize,
    r: usize,
    pad: usize,
) -> Vec<Padded> {
    let mut tmp = vec![0f32; width * height];
    z.iter()
        .map(|plane| {
            let mut g = Padded::zeros(width, height, pad);
            box_mean_into(
                plane,
                width,
                height,
                r,
                Edges::Repeat,
                &mut tmp,
                g.rows_mut(),
                |v| v,
            );
            g
        })
        .collect()
}

/// [`box_means`] of the square roots of the interiors of `values` (padded alike): at κ = 1
/// z is √ of the values bit for bit, so this is the box means of z without z's planes.
pub(crate) fn box_means_of_roots(values: &[Padded], r: usize, pad: usize) -> Vec<Padded> {
    let Some(first) = values.first() else {
        return Vec::new();
    };
    let (width, height) = (first.width, first.height);
    let mut tmp = vec![0f32; width * height];
    values
        .iter()
        .map(|plane| {
            tmp.par_chunks_mut(width)
                .zip(plane.rows().into_par_iter())
                .for_each(|(row, src)| {
                    let z: Vec<f32> = src.iter().map(|v| v.sqrt()).collect();
                    box_row(&z, r, Edges::Repeat, row);
                });
            let mut g = Padded::zeros(width, height, pad);
            box_columns(&tmp, width, height, r, Edges::Repeat, g.rows_mut(), |v| v);
            g
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::default::testing::planes;

    /// The box mean pixel by pixel, in f64.
    fn slow(p: &[f32], w: usize, h: usize, r: usize, edges: Edges) -> Vec<f64> {
        let r = r as isize;
        let mut out = Vec::with_capacity(w * h);
        for y in 0..h as isize {
            for x in 0..w as isize {
                let (mut sum, mut n) = (0f64, 0f64);
                for yy in y - r..=y + r {
                    for xx in x - r..=x + r {
                        let inside = (0..h as isize).contains(&yy) && (0..w as isize).contains(&xx);
                        if edges == Edges::Repeat || inside {
                            let (cy, cx) =
                                (yy.clamp(0, h as isize - 1), xx.clamp(0, w as isize - 1));
                            sum += f64::from(p[(cy * w as isize + cx) as usize]);
                            n += 1.0;
                        }
                    }
                }
                out.push(sum / n);
            }
        }
        out
    }

    #[test]
    fn box_means_match_the_slow_twin_at_every_edge() {
        for (w, h) in [(17, 11), (3, 9), (1, 1), (6, 2)] {
            let p = planes(w, h, 1, 3).remove(0);
            for r in [1, 3] {
                for edges in [Edges::Cut, Edges::Repeat] {
                    let mut tmp = vec![0f32; w * h];
                    let mut out = vec![0f32; w * h];
                    box_mean_into(
                        &p,
                        w,
                        h,
                        r,
                        edges,
                        &mut tmp,
                        out.chunks_exact_mut(w).collect(),
                        |v| v,
                    );
                    for (k, (&a, b)) in out.iter().zip(slow(&p, w, h, r, edges)).enumerate() {
                        assert!(
                            (f64::from(a) - b).abs() < 1e-5 * b.abs().max(1.0),
                            "{w}×{h} r {r} sample {k}: {a} against {b}"
                        );
                    }
                    // of the square roots of padded values, the same bits as of z = √v
                    if edges == Edges::Repeat {
                        let z: Vec<f32> = p.iter().map(|v| v.sqrt()).collect();
                        let values = [Padded::map(&p, w, h, 2, |v| v)];
                        let of_z = box_means(&[z], w, h, r, 2);
                        let of_roots = box_means_of_roots(&values, r, 2);
                        let bits = |v: &[f32]| v.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                        assert_eq!(
                            bits(&of_roots[0].data),
                            bits(&of_z[0].data),
                            "{w}×{h} r {r}"
                        );
                    }
                    // over the plane itself, the same bits
                    let mut own = p.clone();
                    box_mean_in_place(&mut own, w, h, r, edges, &mut tmp);
                    let bits = |v: &[f32]| v.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(&own), bits(&out), "{w}×{h} r {r} in place");
                }
            }
        }
    }
}
