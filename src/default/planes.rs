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

/// `f((Σ over the (2r+1)² window cut to the image) / count)` of `plane`, separably, into
/// the rows `out`; `tmp` is scratch of the plane's size.
pub(crate) fn box_mean_into(
    plane: &[f32],
    width: usize,
    height: usize,
    r: usize,
    tmp: &mut [f32],
    out: Vec<&mut [f32]>,
    f: impl Fn(f32) -> f32 + Sync,
) {
    tmp.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
        let src = &plane[y * width..(y + 1) * width];
        let edge = |x: usize| {
            let (a, b) = (x.saturating_sub(r), (x + r + 1).min(width));
            src[a..b].iter().sum::<f32>() / (b - a) as f32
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
    });
    let tmp = &*tmp;
    out.into_par_iter().enumerate().for_each(|(y, row)| {
        let (a, b) = (y.saturating_sub(r), (y + r + 1).min(height));
        // rows added in order, so each sum is the same as a per-pixel loop over a..b
        row.copy_from_slice(&tmp[a * width..(a + 1) * width]);
        for yy in a + 1..b {
            for (o, t) in row.iter_mut().zip(&tmp[yy * width..(yy + 1) * width]) {
                *o += t;
            }
        }
        let n = (b - a) as f32;
        row.iter_mut().for_each(|o| *o = f(*o / n));
    });
}

/// The `r`-radius box mean of each plane of `z` (windows cut to the image), as padded
/// planes with a border of `pad`.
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
            box_mean_into(plane, width, height, r, &mut tmp, g.rows_mut(), |v| v);
            g
        })
        .collect()
}
