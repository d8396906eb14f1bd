//! The filtering kernel (docs/algorithm.md 3.5): one row of a pass, `L` centres at a time,
//! in safe code generic over the group width `L`. The same operations run in the same
//! order for every `L` (no fused multiply-add), so every width gives the same bits;
//! [`super::dispatch`] builds it for each instruction set.

use super::exp::exp_neg;

/// A neighbour of a window: its place relative to the centre, in rows and columns and as
/// an index offset in the padded planes, its spatial weight β^(−d), and the sharper one of
/// a pass that also makes a sharp result, β^(−[`SHARP_DECAY`]·d).
#[derive(Clone, Copy)]
pub(crate) struct Offset {
    pub(crate) dy: isize,
    pub(crate) dx: isize,
    pub(crate) index: isize,
    pub(crate) alpha: f32,
    pub(crate) alpha_sharp: f32,
}

/// A pass's sharp result (docs/algorithm.md 3.5) weighs its neighbours by β^(−d) raised
/// to this power: at β = 1.4, 0.36 instead of 0.71 one pixel away and 0.05 instead of
/// 0.36 three away.
pub(crate) const SHARP_DECAY: f64 = 3.0;

impl Offset {
    /// The offset (dy, dx) in padded planes of `stride`, `dt` frames away, with the
    /// spatial weight β^(−√(dx² + dy² + dt²)).
    fn new(dy: isize, dx: isize, dt: usize, ln_beta: f64, stride: usize) -> Offset {
        let d = ((dy * dy + dx * dx) as f64 + (dt * dt) as f64).sqrt();
        Offset {
            dy,
            dx,
            index: dy * stride as isize + dx,
            alpha: (-d * ln_beta).exp() as f32,
            alpha_sharp: (-d * ln_beta * SHARP_DECAY).exp() as f32,
        }
    }
}

/// The rings of a window (Chebyshev distance 1, 2, …) for padded planes of `stride`.
pub(crate) fn rings(max_radius: usize, beta: f64, stride: usize) -> Vec<Vec<Offset>> {
    let ln_beta = beta.ln();
    (1..=max_radius as isize)
        .map(|r| {
            let mut ring = Vec::new();
            for dy in -r..=r {
                for dx in -r..=r {
                    if dy.abs().max(dx.abs()) == r {
                        ring.push(Offset::new(dy, dx, 0, ln_beta, stride));
                    }
                }
            }
            ring
        })
        .collect()
}

/// The offsets of a neighbouring frame's samples (docs/algorithm.md section 5): the 3×3 block
/// around the centre's place, each with the spatial weight of its distance in space and
/// time, β^(−√(dx² + dy² + dt²)), `dt` frames away (only the centre's place where the
/// window has no first ring, `max_radius` 0).
pub(crate) fn frame_offsets(dt: usize, beta: f64, stride: usize, max_radius: usize) -> Vec<Offset> {
    let ln_beta = beta.ln();
    let r = max_radius.min(1) as isize;
    let mut block = Vec::with_capacity(9);
    for dy in -r..=r {
        for dx in -r..=r {
            block.push(Offset::new(dy, dx, dt, ln_beta, stride));
        }
    }
    block
}

/// `L` consecutive samples of `s` from `i`.
#[inline(always)]
fn load<const L: usize>(s: &[f32], i: usize) -> [f32; L] {
    s[i..i + L].try_into().expect("L samples")
}

/// Up to `L` samples of `s` from `i` (`n` of them), the rest 0.
#[inline(always)]
fn load_part<const L: usize>(s: &[f32], i: usize, n: usize) -> [f32; L] {
    if n == L {
        load(s, i)
    } else {
        std::array::from_fn(|k| if k < n { s[i + k] } else { 0.0 })
    }
}

/// The running sums of one group of pixels.
struct Sums<const N: usize, const L: usize> {
    w: [f32; L],
    w2: [f32; L],
    acc: [[f32; L]; N],
    /// With the albedo regression, per colour channel: Σ w·d, Σ w·d² and Σ w·d·x, d the
    /// neighbour's albedo (of that channel, in feature units) minus the centre's.
    d: [[f32; L]; N],
    dd: [[f32; L]; N],
    dx: [[f32; L]; N],
    /// With a sharp result: its Σ w and Σ w·x.
    sharp_w: [f32; L],
    sharp_acc: [[f32; L]; N],
}

/// One group of `L` centres of a row and what every offset is compared with.
struct Centre<'a, const N: usize, const M: usize, const L: usize> {
    /// Guide values of the centres.
    g: [[f32; L]; N],
    /// Feature values of the centres.
    f: [[f32; L]; M],
    /// 1 / (σ_I · noise) of the centres.
    inv_sigma: [f32; L],
    /// 1 while a centre's window still grows, else 0.
    active: [f32; L],
    /// Column and row of the first centre.
    x: usize,
    y: usize,
    /// Index of the first centre in the padded planes.
    index: usize,
    planes: &'a PassPlanes<'a, N, M>,
}

impl<const N: usize, const M: usize, const L: usize> Centre<'_, N, M, L> {
    /// Adds the offsets of one ring: `BORDER` drops neighbours outside the image, `GROW`
    /// the centres that have stopped growing; `SQUARES` sums the squared weights (needed
    /// only while a later ring may still be refused); `REGRESS` the albedo regression's
    /// sums; `SHARP` the sharp result's. `extra`, per centre, is added to every weight's
    /// exponent.
    // Lane loops index several arrays in step: that is the shape the compiler vectorises.
    #[allow(clippy::needless_range_loop)]
    #[inline(always)]
    fn ring<
        const BORDER: bool,
        const GROW: bool,
        const SQUARES: bool,
        const REGRESS: bool,
        const SHARP: bool,
    >(
        &self,
        src: &Sources<N, M>,
        ring: &[Offset],
        extra: Option<&[f32; L]>,
        s: &mut Sums<N, L>,
    ) {
        let p = self.planes;
        for o in ring {
            let j = self.index.wrapping_add_signed(o.index);
            let gn: [[f32; L]; N] = std::array::from_fn(|c| load(src.guide[c], j));
            let fn_: [[f32; L]; M] = std::array::from_fn(|c| load(src.features[c], j));
            let pn: [[f32; L]; N] = std::array::from_fn(|c| load(src.values[c], j));
            let valid: [f32; L] = if BORDER {
                let ny = self.y as isize + o.dy;
                let row_in = ny >= 0 && ny < p.height as isize;
                let nx = self.x as isize + o.dx;
                std::array::from_fn(|k| {
                    let col = nx + k as isize;
                    f32::from(u8::from(row_in && col >= 0 && col < p.width as isize))
                })
            } else {
                [1.0; L]
            };
            for k in 0..L {
                let mut d = 0f32;
                for c in 0..N {
                    d += (gn[c][k] - self.g[c][k]).abs();
                }
                let mut t = d * self.inv_sigma[k];
                if M > 0 {
                    // the features' distances, each plane already divided by its scale
                    let mut e = 0f32;
                    for c in 0..M {
                        e += (fn_[c][k] - self.f[c][k]).abs();
                    }
                    t += e;
                }
                if let Some(extra) = extra {
                    t += extra[k];
                }
                let e = exp_neg(t);
                let mut w = o.alpha * e;
                if BORDER {
                    w *= valid[k];
                }
                if GROW {
                    w *= self.active[k];
                }
                if SHARP {
                    let mut ws = o.alpha_sharp * e;
                    if BORDER {
                        ws *= valid[k];
                    }
                    if GROW {
                        ws *= self.active[k];
                    }
                    s.sharp_w[k] += ws;
                    for c in 0..N {
                        s.sharp_acc[c][k] += ws * pn[c][k];
                    }
                }
                s.w[k] += w;
                if SQUARES {
                    s.w2[k] += w * w;
                }
                for c in 0..N {
                    s.acc[c][k] += w * pn[c][k];
                }
                if REGRESS {
                    // colour channel c against albedo channel c (planes 0–2)
                    for c in 0..N {
                        let a = c.min(M.saturating_sub(1));
                        let d = fn_[a][k] - self.f[a][k];
                        let wd = w * d;
                        s.d[c][k] += wd;
                        s.dd[c][k] += wd * d;
                        s.dx[c][k] += wd * pn[c][k];
                    }
                }
            }
        }
    }
}

/// The planes a pass reads its neighbours' samples from: the centre's own frame or a
/// neighbouring one, padded alike.
#[derive(Clone, Copy)]
pub(crate) struct Sources<'a, const N: usize, const M: usize> {
    pub(crate) guide: [&'a [f32]; N],
    pub(crate) features: [&'a [f32]; M],
    pub(crate) values: [&'a [f32]; N],
}

/// A neighbouring frame of the centre's, and the offsets taken from it.
pub(crate) struct OtherFrame<'a, const N: usize, const M: usize> {
    pub(crate) sources: Sources<'a, N, M>,
    pub(crate) offsets: Vec<Offset>,
    /// Per centre pixel (unpadded), added to the exponent of the weight of every sample
    /// taken from this frame for that centre (section 5, step 4).
    pub(crate) penalty: Option<&'a [f32]>,
}

/// The planes and settings one pass reads.
pub(crate) struct PassPlanes<'a, const N: usize, const M: usize> {
    /// The guide, padded like the values.
    pub(crate) guide: [&'a [f32]; N],
    /// The feature planes (albedo, normals), each divided by its scale, padded like the
    /// values.
    pub(crate) features: [&'a [f32]; M],
    pub(crate) values: [&'a [f32]; N],
    /// z of the centres (unpadded); none: √ of the centre's value, which is z bit for bit
    /// when κ = 1 (the values are then the linear ones, and z is their square root).
    pub(crate) z: Option<[&'a [f32]; N]>,
    pub(crate) inv_sigma: &'a [f32],
    pub(crate) rings: Vec<Vec<Offset>>,
    pub(crate) width: usize,
    pub(crate) height: usize,
    pub(crate) pad: usize,
    pub(crate) stride: usize,
    /// Rings always taken (the initial window's radius).
    pub(crate) r0: usize,
    /// Neighbouring frames (temporal filtering): their samples are taken after the
    /// initial window's rings and before the window grows.
    pub(crate) others: Vec<OtherFrame<'a, N, M>>,
    pub(crate) n_eff: f32,
    pub(crate) inv_t: f32,
    /// The albedo regression, if this pass makes one (the first three feature planes are
    /// then the albedo, and `N` is 3).
    pub(crate) regression: Option<Regression>,
    /// With the regression: per colour channel, the albedo (in feature units, unpadded)
    /// the fit is read at; none: the centre's own.
    pub(crate) target: Option<[&'a [f32]; N]>,
    /// Whether the pass also makes a sharp result, with the spatial weights
    /// [`Offset::alpha_sharp`] (only without feature planes).
    pub(crate) sharp: bool,
}

/// The albedo regression of a pass (docs/algorithm.md 4.3): each colour channel is fitted
/// over the window's weights as a linear function of its albedo channel, and the fit is
/// read at the centre's albedo, so texture the weights averaged over comes back.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Regression {
    /// Added to the albedo's weighted variance (feature units squared) before the slope
    /// is taken: where the albedo hardly varies, the slope fades to 0 rather than amplify
    /// noise.
    pub(crate) ridge: f32,
    /// How far the centre's albedo is moved towards the weighted mean of itself and its
    /// first ring (0 to 1): at low sample counts the albedo of one pixel is noisy too.
    pub(crate) blend: f32,
}

/// Filters row `y` into `out` (one row per plane; each value `finish`ed), the sharp
/// result into `sharp` if the pass makes one, and writes 255 into `noisy` where the
/// centre's own weight is below 0.5, `L` pixels at a time.
#[allow(clippy::needless_range_loop)]
#[inline(always)]
pub(crate) fn filter_row<const N: usize, const M: usize, const L: usize, F: Fn(f32) -> f32>(
    p: &PassPlanes<N, M>,
    y: usize,
    out: &mut [&mut [f32]; N],
    mut sharp_out: Option<&mut [&mut [f32]; N]>,
    mut noisy: Option<&mut [u8]>,
    finish: &F,
) {
    let (width, height, pad, stride) = (p.width, p.height, p.pad, p.stride);
    let radius = p.rings.len();
    let rows_inside = y >= radius && y + radius < height;
    for x in (0..width).step_by(L) {
        let n = L.min(width - x);
        let i = y * width + x;
        let inside = rows_inside && x >= radius && x + L + radius <= width;
        let index = (y + pad) * stride + x + pad;
        let g: [[f32; L]; N] = std::array::from_fn(|c| load(p.guide[c], index));
        let f: [[f32; L]; M] = std::array::from_fn(|c| load(p.features[c], index));
        let inv_sigma = load_part(p.inv_sigma, i, n);
        // the centre, with its own membership in "clean"
        let mut s = Sums::<N, L> {
            w: [0.0; L],
            w2: [0.0; L],
            acc: [[0.0; L]; N],
            d: [[0.0; L]; N],
            dd: [[0.0; L]; N],
            dx: [[0.0; L]; N],
            sharp_w: [0.0; L],
            sharp_acc: [[0.0; L]; N],
        };
        let pc: [[f32; L]; N] = std::array::from_fn(|c| load(p.values[c], index));
        let zc: [[f32; L]; N] = match p.z {
            Some(z) => std::array::from_fn(|c| load_part(z[c], i, n)),
            None => pc.map(|v| v.map(f32::sqrt)),
        };
        for k in 0..L {
            let mut d = 0f32;
            for c in 0..N {
                d += (zc[c][k] - g[c][k]).abs();
            }
            let w = exp_neg(d * inv_sigma[k] * p.inv_t);
            s.w[k] = w;
            s.w2[k] = w * w;
            s.sharp_w[k] = w;
            for c in 0..N {
                s.acc[c][k] = w * pc[c][k];
                s.sharp_acc[c][k] = w * pc[c][k];
            }
        }
        if let Some(noisy) = noisy.as_deref_mut() {
            for (k, m) in noisy[x..x + n].iter_mut().enumerate() {
                *m = if s.w[k] < 0.5 { 255 } else { 0 };
            }
        }
        let mut centre = Centre {
            g,
            f,
            inv_sigma,
            active: [1.0; L],
            x,
            y,
            index,
            planes: p,
        };
        let regress = M >= 3 && p.regression.is_some();
        let sharp = M == 0 && p.sharp;
        // the mean albedo difference over the centre and its first ring
        let mut first_ring_d = [[0f32; L]; N];
        let own = Sources {
            guide: p.guide,
            features: p.features,
            values: p.values,
        };
        // the other frames come after the initial window (and its first ring, whatever
        // the window), before any growth; squared weights count if the window may grow
        let others_at = p.r0.max(1).min(p.rings.len());
        let squares_after_others = p.rings.len() > others_at;
        macro_rules! go {
            ($src:expr, $ring:expr, $extra:expr, $b:literal, $g:literal, $s:literal) => {
                if regress {
                    centre.ring::<$b, $g, $s, true, false>($src, $ring, $extra, &mut s)
                } else if sharp {
                    centre.ring::<$b, $g, $s, false, true>($src, $ring, $extra, &mut s)
                } else {
                    centre.ring::<$b, $g, $s, false, false>($src, $ring, $extra, &mut s)
                }
            };
        }
        macro_rules! others {
            () => {
                for other in &p.others {
                    let o = &other.offsets[..];
                    let extra: Option<[f32; L]> = other.penalty.map(|e| load_part(e, i, n));
                    let e = extra.as_ref();
                    match (inside, squares_after_others) {
                        (true, false) => go!(&other.sources, o, e, false, false, false),
                        (true, true) => go!(&other.sources, o, e, false, false, true),
                        (false, false) => go!(&other.sources, o, e, true, false, false),
                        (false, true) => go!(&other.sources, o, e, true, false, true),
                    }
                }
            };
        }
        for (ri, ring) in p.rings.iter().enumerate() {
            if ri == others_at {
                others!();
            }
            let growing = ri + 1 > p.r0;
            if growing {
                // grow only where the effective count is still too small
                for k in 0..L {
                    let grow = centre.active[k] > 0.0 && s.w[k] * s.w[k] < p.n_eff * s.w2[k];
                    centre.active[k] = if grow { 1.0 } else { 0.0 };
                }
                if centre.active[..n].iter().all(|&a| a == 0.0) {
                    break;
                }
            }
            // the activity mask matters only once some centre of the group has stopped
            let masked = growing && centre.active[..n].contains(&0.0);
            // squared weights count only if the effective count is checked after this ring
            let squares = ri + 1 < p.rings.len() && p.rings.len() > p.r0;
            match (inside, masked, squares) {
                (true, false, false) => go!(&own, ring, None, false, false, false),
                (true, false, true) => go!(&own, ring, None, false, false, true),
                (true, true, false) => go!(&own, ring, None, false, true, false),
                (true, true, true) => go!(&own, ring, None, false, true, true),
                (false, false, false) => go!(&own, ring, None, true, false, false),
                (false, false, true) => go!(&own, ring, None, true, false, true),
                (false, true, false) => go!(&own, ring, None, true, true, false),
                (false, true, true) => go!(&own, ring, None, true, true, true),
            }
            if regress && ri == 0 {
                for c in 0..N {
                    for k in 0..L {
                        first_ring_d[c][k] = s.d[c][k] / s.w[k];
                    }
                }
            }
        }
        if others_at == p.rings.len() {
            // a window that never grows
            others!();
        }
        if let (true, Some(r)) = (regress, p.regression) {
            // the reading point's albedo relative to the centre's, per channel
            let target: [[f32; L]; N] = match p.target {
                Some(t) => std::array::from_fn(|c| {
                    let t: [f32; L] = load_part(t[c], i, n);
                    std::array::from_fn(|k| t[k] - centre.f[c][k])
                }),
                None => [[0.0; L]; N],
            };
            for (c, o) in out.iter_mut().enumerate() {
                for (k, o) in o[x..x + n].iter_mut().enumerate() {
                    let iw = 1.0 / s.w[k];
                    let mean = s.acc[c][k] * iw;
                    let d = s.d[c][k] * iw;
                    let var = (s.dd[c][k] * iw - d * d).max(0.0) + r.ridge;
                    let cov = s.dx[c][k] * iw - mean * d;
                    // more albedo never means less light: a negative slope is noise
                    let slope = (cov / var).max(0.0);
                    // the fit at the filtered albedo (or the centre's, d = 0), blended
                    // towards the first ring's mean
                    let at = (1.0 - r.blend) * target[c][k] + r.blend * first_ring_d[c][k];
                    *o = finish((mean + slope * (at - d)).max(0.0));
                }
            }
        } else {
            for (c, o) in out.iter_mut().enumerate() {
                for (k, o) in o[x..x + n].iter_mut().enumerate() {
                    *o = finish(s.acc[c][k] / s.w[k]);
                }
            }
        }
        if let (true, Some(sharp_out)) = (sharp, sharp_out.as_deref_mut()) {
            for (c, o) in sharp_out.iter_mut().enumerate() {
                for (k, o) in o[x..x + n].iter_mut().enumerate() {
                    *o = finish(s.sharp_acc[c][k] / s.sharp_w[k]);
                }
            }
        }
    }
}
