//! The denoising methods behind `--method`: AWAM-MC and the paper's four baselines, each
//! with its parameters, behind one call that takes and returns an [`Image`].

use crate::baselines::{bilateral, gaussian, median, nlmeans};
use crate::color::{linear_to_srgb, srgb_to_linear};
use crate::error::{Error, Result};
use crate::guides::Guides;
use crate::image::{Image, Transfer};
use crate::params::{show, Params};

/// One method with its parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Method {
    /// AWAM-MC, either preset ([`crate::denoise`]).
    Awam(Params),
    /// The median of the (2r+1)² window, per channel.
    Median {
        /// r, 1 to 50.
        radius: usize,
    },
    /// Gaussian blur.
    Gaussian {
        /// Standard deviation in pixels, in (0, 40].
        sigma: f64,
    },
    /// The bilateral filter, as OpenCV's `bilateralFilter`.
    Bilateral {
        /// Neighbourhood diameter, 0 to 101; 0 derives it from `sigma_space`.
        diameter: i32,
        /// Colour σ on the 0–255 scale.
        sigma_color: f64,
        /// Space σ in pixels.
        sigma_space: f64,
    },
    /// Non-local means, as OpenCV's `fastNlMeansDenoisingColored`.
    NlMeans {
        /// Filter strength on the 0–255 scale.
        h: f64,
        /// Patch side, odd.
        patch: usize,
        /// Search window side, odd.
        search: usize,
    },
}

/// The largest Gaussian σ accepted: its kernel (`round(6σ + 1) | 1` taps) is 241 wide.
pub const MAX_SIGMA: f64 = 40.0;

/// The largest bilateral σ_space accepted with `--diameter 0`: the derived radius
/// `round(1.5 σ)` is then at most 50, as with the largest diameter (101).
pub const MAX_SIGMA_SPACE: f64 = 33.0;

/// The method names `--method` and `--methods` accept, in table order.
pub const NAMES: [&str; 5] = ["awam", "median", "gaussian", "bilateral", "nlmeans"];

impl Method {
    /// The largest [`Method::reach`] of an accepted method: AWAM-MC's largest window (255)
    /// has radius 127; the baselines' windows are capped below it.
    pub const MAX_REACH: usize = crate::params::MAX_WINDOW / 2;

    /// Median with radius 1 (3×3).
    pub const MEDIAN: Method = Method::Median { radius: 1 };
    /// Gaussian with σ = 1.
    pub const GAUSSIAN: Method = Method::Gaussian { sigma: 1.0 };
    /// Bilateral with d = 9, σ_colour = 40, σ_space = 4.
    pub const BILATERAL: Method = Method::Bilateral {
        diameter: 9,
        sigma_color: 40.0,
        sigma_space: 4.0,
    };
    /// NL-means with h = 10, 7×7 patches, 21×21 search (OpenCV's defaults for the windows).
    pub const NLMEANS: Method = Method::NlMeans {
        h: 10.0,
        patch: 7,
        search: 21,
    };

    /// The method's name, as `--method` spells it.
    pub fn name(&self) -> &'static str {
        match self {
            Method::Awam(_) => "awam",
            Method::Median { .. } => "median",
            Method::Gaussian { .. } => "gaussian",
            Method::Bilateral { .. } => "bilateral",
            Method::NlMeans { .. } => "nlmeans",
        }
    }

    /// The method's default parameters by name (`awam` takes `params`).
    pub fn by_name(name: &str, params: Params) -> Option<Method> {
        Some(match name {
            "awam" => Method::Awam(params),
            "median" => Method::MEDIAN,
            "gaussian" => Method::GAUSSIAN,
            "bilateral" => Method::BILATERAL,
            "nlmeans" => Method::NLMEANS,
            _ => return None,
        })
    }

    /// Its parameters in the CLI's words, e.g. `radius 2`.
    pub fn describe(&self) -> String {
        match self {
            Method::Awam(p) => format!(
                "window {} threshold {} firefly-k {} min-clean {} max-window {} beta {} sigma-i {} kappa {}",
                p.window, p.threshold, p.firefly_k, p.min_clean, p.max_window, p.beta, p.sigma_i, p.kappa
            ),
            Method::Median { radius } => format!("radius {radius}"),
            Method::Gaussian { sigma } => format!("sigma {sigma}"),
            Method::Bilateral { diameter, sigma_color, sigma_space } => {
                format!("diameter {diameter} sigma-color {sigma_color} sigma-space {sigma_space}")
            }
            Method::NlMeans { h, patch, search } => format!("h {h} patch {patch} search {search}"),
        }
    }

    /// How far from a pixel the method reads, in pixels (Chebyshev distance): the radius of
    /// its largest window or kernel, as the filters derive it from the parameters. The work
    /// per pixel and the padding grow with it.
    pub fn reach(&self) -> usize {
        match *self {
            Method::Awam(p) => p.reach(),
            Method::Median { radius } => radius,
            Method::Gaussian { sigma } => gaussian::radius(sigma),
            Method::Bilateral {
                diameter,
                sigma_space,
                ..
            } => bilateral::radius(diameter, sigma_space),
            Method::NlMeans { patch, search, .. } => patch / 2 + search / 2,
        }
    }

    /// Checks the parameters; messages name the CLI flag.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::InvalidParameter(m));
        let pos = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                bad(format!(
                    "--{name} must be a finite number greater than 0 (got {v})"
                ))
            }
        };
        match *self {
            Method::Awam(p) => p.validate(),
            Method::Median { radius } if radius == 0 || radius > 50 => {
                bad(format!("--radius must be from 1 to 50 (got {radius})"))
            }
            Method::Median { .. } => Ok(()),
            Method::Gaussian { sigma } => {
                pos("sigma", sigma)?;
                if sigma > MAX_SIGMA {
                    return bad(format!(
                        "--sigma must be at most {MAX_SIGMA} (got {}): the kernel would be \
                         wider than {} pixels",
                        show(sigma),
                        2 * Method::MAX_REACH + 1
                    ));
                }
                Ok(())
            }
            Method::Bilateral {
                diameter,
                sigma_color,
                sigma_space,
            } => {
                if !(0..=101).contains(&diameter) {
                    return bad(format!(
                        "--diameter must be from 0 (from --sigma-space) to 101 (got {diameter})"
                    ));
                }
                pos("sigma-color", sigma_color)?;
                pos("sigma-space", sigma_space)?;
                if diameter == 0 && sigma_space > MAX_SIGMA_SPACE {
                    return bad(format!(
                        "--sigma-space must be at most {MAX_SIGMA_SPACE} with --diameter 0 \
                         (got {}): the derived diameter 3 sigma would pass 101",
                        show(sigma_space)
                    ));
                }
                Ok(())
            }
            Method::NlMeans { h, patch, search } => {
                pos("h", h)?;
                for (name, v) in [("patch", patch), ("search", search)] {
                    if v % 2 == 0 || !(1..=51).contains(&v) {
                        return bad(format!(
                            "--{name} must be an odd number from 1 to 51 (got {v})"
                        ));
                    }
                }
                Ok(())
            }
        }
    }

    /// Runs the method. AWAM-MC goes through [`crate::denoise`]; the baselines run on the
    /// sRGB-encoded 0–255 values an 8-bit frame would hold (see `src/baselines/`), so on
    /// EXR input they clip values above 1, as they do in OpenCV. Alpha is never filtered.
    pub fn apply(&self, input: &Image) -> Result<Image> {
        self.apply_guided(input, &Guides::NONE)
    }

    /// [`Method::apply`] with a renderer's feature buffers: AWAM-MC goes through
    /// [`crate::denoise_guided`]; the baselines have no use for them.
    pub fn apply_guided(&self, input: &Image, guides: &Guides) -> Result<Image> {
        self.validate()?;
        if let Method::Awam(p) = self {
            return Ok(crate::denoise_guided(input, guides, p)?.image);
        }
        if input.pixels() == 0 {
            return Ok(input.clone());
        }
        let (w, h) = (input.width, input.height);
        // The 0-255 values an 8-bit frame can hold: out-of-range samples clipped, NaN as 0
        // (as `linear_to_srgb` does for linear input).
        let planes: Vec<Vec<f32>> = match input.transfer {
            Transfer::Srgb255 => input
                .color
                .iter()
                .map(|p| {
                    p.iter()
                        .map(|&v| if v.is_nan() { 0.0 } else { v.clamp(0.0, 255.0) })
                        .collect()
                })
                .collect(),
            Transfer::Linear => input
                .color
                .iter()
                .map(|p| p.iter().map(|&v| 255.0 * linear_to_srgb(v)).collect())
                .collect(),
        };
        let filtered: Vec<Vec<f32>> = match *self {
            Method::Awam(_) => unreachable!("handled above"),
            Method::Median { radius } => planes
                .iter()
                .map(|p| {
                    let mut o = vec![0.0; p.len()];
                    median::median(p, w, h, radius, &mut o);
                    o
                })
                .collect(),
            Method::Gaussian { sigma } => planes
                .iter()
                .map(|p| {
                    let mut o = vec![0.0; p.len()];
                    gaussian::gaussian(p, w, h, sigma, &mut o);
                    o
                })
                .collect(),
            Method::Bilateral {
                diameter,
                sigma_color,
                sigma_space,
            } => bilateral::bilateral(&planes, w, h, diameter, sigma_color, sigma_space),
            Method::NlMeans {
                h: hh,
                patch,
                search,
            } => nlmeans::nlmeans(&planes, w, h, hh, patch, search),
        };
        let color = match input.transfer {
            Transfer::Srgb255 => filtered,
            Transfer::Linear => filtered
                .iter()
                .map(|p| p.iter().map(|&v| srgb_to_linear(v / 255.0)).collect())
                .collect(),
        };
        Ok(Image {
            color,
            ..input.clone_without_color()
        })
    }
}
