//! The paper's experiment (paper §4): each input denoised by each method, scored against a
//! reference. With tuning, every baseline is run over a small documented grid and reported
//! at its best PSNR (an oracle choice, as a fair reviewer would insist); AWAM-MC is never
//! tuned per image.

pub mod diff;
#[cfg(feature = "cli")]
pub(crate) mod figures;
#[cfg(feature = "cli")]
mod font;
pub mod metrics;

use crate::error::Result;
use crate::guides::Guides;
use crate::image::Image;
use crate::io::Decoded;
use crate::method::Method;
use crate::params::Params;
use metrics::{score, Scores, Storage};
use std::path::Path;
use std::time::Instant;

/// One scored (input, method) cell.
#[derive(Clone, Debug)]
pub struct Cell {
    /// `noisy` for the input itself, else a method name.
    pub method: String,
    /// The parameters used (the best ones when tuned).
    pub params: String,
    /// Its scores against the reference.
    pub scores: Scores,
    /// Wall-clock seconds of the denoising (0 for `noisy`).
    pub seconds: f64,
    /// The output, for pictures.
    pub output: Image,
}

/// The samples per pixel a file name states (`…_0016spp.exr` → 16).
pub fn spp_of(path: &Path) -> Option<u32> {
    let name = path.file_stem()?.to_str()?.to_ascii_lowercase();
    let end = name.rfind("spp")?;
    let digits: String = name[..end]
        .chars()
        .rev()
        .take_while(|c| c.is_ascii_digit())
        .collect();
    digits.chars().rev().collect::<String>().parse().ok()
}

/// The tuning grid of a method (`--tune`); without tuning, its defaults alone.
///
/// | method | grid |
/// |---|---|
/// | median | radius 1, 2 |
/// | gaussian | σ 0.6, 0.9, 1.3, 2.0 |
/// | bilateral | d 9; σ_colour 20, 40, 70, 110, 160; σ_space 2, 4 |
/// | nlmeans | h 6, 10, 15, 22, 32, 45; patch 7; search 21 |
///
/// The same grids as the OpenCV comparison in the README ("Reproducing the paper"). AWAM-MC
/// is not tuned.
pub fn grid(method: &Method, tune: bool) -> Vec<Method> {
    if !tune {
        return vec![*method];
    }
    match method {
        Method::Awam(_) => vec![*method],
        Method::Median { .. } => (1..=2).map(|radius| Method::Median { radius }).collect(),
        Method::Gaussian { .. } => [0.6, 0.9, 1.3, 2.0]
            .into_iter()
            .map(|sigma| Method::Gaussian { sigma })
            .collect(),
        Method::Bilateral { .. } => [20.0, 40.0, 70.0, 110.0, 160.0]
            .into_iter()
            .flat_map(|sigma_color| {
                [2.0, 4.0]
                    .into_iter()
                    .map(move |sigma_space| Method::Bilateral {
                        diameter: 9,
                        sigma_color,
                        sigma_space,
                    })
            })
            .collect(),
        Method::NlMeans { .. } => [6.0, 10.0, 15.0, 22.0, 32.0, 45.0]
            .into_iter()
            .map(|h| Method::NlMeans {
                h,
                patch: 7,
                search: 21,
            })
            .collect(),
    }
}

/// Scores the input itself and then each method (over its grid when `tune`), in order.
pub fn compare(
    input: &Decoded,
    reference: &Decoded,
    methods: &[Method],
    tune: bool,
) -> Result<Vec<Cell>> {
    compare_guided(input, &Guides::NONE, reference, methods, tune)
}

/// [`compare`] with the input's render passes, which AWAM-MC uses ([`crate::Guides`]).
pub fn compare_guided(
    input: &Decoded,
    guides: &Guides,
    reference: &Decoded,
    methods: &[Method],
    tune: bool,
) -> Result<Vec<Cell>> {
    let storage = Storage::of(&input.source);
    let ref_storage = Storage::of(&reference.source);
    let mut cells = vec![Cell {
        method: "noisy".into(),
        params: String::new(),
        scores: score(&input.image, storage, &reference.image, ref_storage)?,
        seconds: 0.0,
        output: input.image.clone(),
    }];
    for m in methods {
        let mut best: Option<Cell> = None;
        for candidate in grid(m, tune) {
            let t = Instant::now();
            let output = candidate.apply_guided(&input.image, guides)?;
            let seconds = t.elapsed().as_secs_f64();
            let scores = score(&output, storage, &reference.image, ref_storage)?;
            if best.as_ref().is_none_or(|b| scores.psnr > b.scores.psnr) {
                best = Some(Cell {
                    method: m.name().into(),
                    params: candidate.describe(),
                    scores,
                    seconds,
                    output,
                });
            }
        }
        cells.extend(best);
    }
    Ok(cells)
}

/// Every method by name, with AWAM-MC at `params`.
pub fn all_methods(params: Params) -> Vec<Method> {
    crate::method::NAMES
        .iter()
        .filter_map(|n| Method::by_name(n, params))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::Transfer;
    use crate::io::Source;

    #[test]
    fn spp_from_names() {
        assert_eq!(spp_of(Path::new("a/cornell_0016spp.exr")), Some(16));
        assert_eq!(spp_of(Path::new("shot_4SPP.png")), Some(4));
        assert_eq!(spp_of(Path::new("frame.png")), None);
        assert_eq!(spp_of(Path::new("spp.png")), None);
    }

    #[test]
    fn tuning_keeps_the_best_psnr() {
        // A noisy step edge: tuning must pick a grid point at least as good as the default.
        let (w, h) = (24, 16);
        let clean: Vec<f32> = (0..w * h)
            .map(|i| if i % w < 12 { 40.0 } else { 200.0 })
            .collect();
        let noisy: Vec<f32> = clean
            .iter()
            .enumerate()
            .map(|(i, v)| v + if (i * 7919) % 5 < 2 { 25.0 } else { -15.0 })
            .collect();
        let mk = |v: Vec<f32>| Decoded {
            image: Image::new(w, h, vec![v], None, Transfer::Srgb255).unwrap(),
            source: Source::Png { bit_depth: 8 },
        };
        let (input, reference) = (mk(noisy), mk(clean));
        for m in [Method::GAUSSIAN, Method::BILATERAL, Method::MEDIAN] {
            let plain = compare(&input, &reference, &[m], false).unwrap();
            let tuned = compare(&input, &reference, &[m], true).unwrap();
            assert_eq!(plain[0].method, "noisy");
            assert!(
                tuned[1].scores.psnr >= plain[1].scores.psnr - 1e-12,
                "{}",
                m.name()
            );
            let all: Vec<f64> = grid(&m, true)
                .iter()
                .map(|g| {
                    score(
                        &g.apply(&input.image).unwrap(),
                        Storage::Png8,
                        &reference.image,
                        Storage::Png8,
                    )
                    .unwrap()
                    .psnr
                })
                .collect();
            let max = all.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            assert_eq!(tuned[1].scores.psnr, max);
        }
    }
}
