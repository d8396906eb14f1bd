//! Validated parameters of the AWAM-MC model (docs/algorithm.md section 1) and their presets.
//!
//! The CLI converts its flags into [`Params`] once; everything below the CLI takes this
//! plain struct. [`Params::validate`] is the single place that knows the allowed ranges.

use crate::error::{Error, Result};

/// Largest window (and maximum window) accepted: beyond this the O(m²) windows are
/// pointless on any real frame and would only make a typo look like a hang.
pub const MAX_WINDOW: usize = 255;

/// A parameter value for a message: plain for everyday magnitudes, in scientific notation
/// for the others (`1e308`, not 309 digits).
pub(crate) fn show(v: f64) -> String {
    if v == 0.0 || !v.is_finite() || (1e-4..1e9).contains(&v.abs()) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

/// Smallest σ_I accepted (both modes).
pub const MIN_SIGMA_I: f64 = 1e-6;

/// Every parameter of the model, under the names the CLI uses. What each means in the
/// default preset is documented on [`Params::DEFAULT`] (and docs/algorithm.md 3.6).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    /// The algorithm: the preset the other values are read by.
    pub preset: Preset,
    /// `--window`, m: side of the detection window (odd, ≥ 3).
    pub window: usize,
    /// `--threshold`, T: a pixel is noisy when it is more than T local σ from the local mean.
    pub threshold: f64,
    /// `--firefly-k`, K: a pixel is a firefly when it exceeds the local median by K local σ.
    pub firefly_k: f64,
    /// `--min-clean`, n: the window grows until it holds at least n clean pixels.
    pub min_clean: usize,
    /// `--max-window`, m_max: the window never grows beyond this side (odd, ≥ m).
    pub max_window: usize,
    /// `--beta`, β > 1: spatial weight β^(−d).
    pub beta: f64,
    /// `--sigma-i`, σ_I > 0: photometric weight exp(−|Δ|/σ_I), on the 0–255 scale for PNG.
    pub sigma_i: f64,
    /// `--kappa`, κ: exponent of the weighted power mean (1 arithmetic, 0 geometric).
    pub kappa: f64,
}

/// The two presets: each is an algorithm and its parameter values ([`Params::DEFAULT`],
/// [`Params::PAPER`]). `--preset` names them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preset {
    /// The product: AWAM-MC made a Monte Carlo denoiser (docs/algorithm.md section 3).
    Default,
    /// The paper's method read literally (docs/algorithm.md section 1).
    Paper,
}

impl Preset {
    /// Both, in the order `--help` lists them.
    pub const ALL: [Preset; 2] = [Preset::Default, Preset::Paper];

    /// The name `--preset` takes.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Default => "default",
            Preset::Paper => "paper",
        }
    }

    /// The preset called `name` (as [`Preset::name`] spells it).
    pub fn from_name(name: &str) -> Option<Preset> {
        Preset::ALL.into_iter().find(|p| p.name() == name)
    }

    /// The preset's parameters.
    pub fn params(self) -> Params {
        match self {
            Preset::Default => Params::DEFAULT,
            Preset::Paper => Params::PAPER,
        }
    }
}

impl Params {
    /// The `paper` preset: the paper's ranges where it gives them (T ∈ [1.5, 3], K ∈ [4, 8]),
    /// and for the values it leaves open the ones docs/algorithm.md section 2 measured with.
    pub const PAPER: Params = Params {
        preset: Preset::Paper,
        window: 3,
        threshold: 1.5,
        firefly_k: 6.0,
        min_clean: 4,
        max_window: 9,
        beta: 1.5,
        sigma_i: 20.0,
        kappa: 1.0,
    };

    /// The `default` preset (docs/algorithm.md section 3). The same names, read so:
    /// `window` the window every pixel uses before any growth; `threshold` T scales the
    /// centre's own membership (a larger T trusts the centre more); `firefly_k` K the
    /// leave-one-out firefly threshold in robust σ (MAD) units; `min_clean` the effective
    /// number of neighbours the window grows to; `max_window` the largest window; `beta` the
    /// spatial decay; `sigma_i` σ_I as a multiple of the local noise level; `kappa` the
    /// power-mean exponent on linear values.
    pub const DEFAULT: Params = Params {
        preset: Preset::Default,
        window: 5,
        threshold: 7.0,
        firefly_k: 4.0,
        min_clean: 48,
        max_window: 9,
        beta: 1.4,
        sigma_i: 2.1,
        kappa: 1.0,
    };

    /// How far from a pixel the model reads, in pixels: the largest window's radius.
    pub fn reach(&self) -> usize {
        self.max_window / 2
    }

    /// Checks every range; the message names the CLI flag.
    pub fn validate(&self) -> Result<()> {
        let bad = |msg: String| Err(Error::InvalidParameter(msg));
        let odd_window = |name: &str, v: usize| -> Result<()> {
            if v < 3 || v % 2 == 0 {
                return bad(format!(
                    "--{name} must be an odd number of at least 3 (got {v})"
                ));
            }
            if v > MAX_WINDOW {
                return bad(format!("--{name} must be at most {MAX_WINDOW} (got {v})"));
            }
            Ok(())
        };
        odd_window("window", self.window)?;
        odd_window("max-window", self.max_window)?;
        if self.max_window < self.window {
            return bad(format!(
                "--max-window ({}) must not be smaller than --window ({})",
                self.max_window, self.window
            ));
        }
        let finite = |name: &str, v: f64| -> Result<()> {
            if v.is_finite() {
                Ok(())
            } else {
                bad(format!("--{name} must be a finite number (got {v})"))
            }
        };
        finite("threshold", self.threshold)?;
        finite("firefly-k", self.firefly_k)?;
        finite("beta", self.beta)?;
        finite("sigma-i", self.sigma_i)?;
        finite("kappa", self.kappa)?;
        if self.threshold < 0.0 {
            return bad(format!(
                "--threshold must not be negative (got {})",
                self.threshold
            ));
        }
        if self.firefly_k < 0.0 {
            return bad(format!(
                "--firefly-k must not be negative (got {})",
                self.firefly_k
            ));
        }
        if self.beta <= 1.0 {
            return bad(format!("--beta must be greater than 1 (got {})", self.beta));
        }
        if self.sigma_i < MIN_SIGMA_I {
            return bad(format!(
                "--sigma-i must be at least {} (got {}): below it the photometric weights \
                 of every neighbour underflow to 0",
                show(MIN_SIGMA_I),
                show(self.sigma_i)
            ));
        }
        if self.preset == Preset::Default && self.kappa.abs() > MAX_DEFAULT_KAPPA {
            return bad(format!(
                "--kappa must be from -{m} to {m} in the default preset (got {}): its power \
                 means are taken in single precision, where v^kappa of a frame's range of \
                 values overflows beyond that",
                show(self.kappa),
                m = MAX_DEFAULT_KAPPA
            ));
        }
        // In the default preset min_clean is an effective count: a target the largest
        // window cannot reach just means "always grow to max_window".
        if self.preset == Preset::Paper && self.min_clean > self.max_window * self.max_window {
            return bad(format!(
                "--min-clean ({}) can never be met in a {}x{} window",
                self.min_clean, self.max_window, self.max_window
            ));
        }
        Ok(())
    }
}

/// The largest `|κ|` of the default preset: v^κ stays within single precision for values
/// from 2^-30 to 2^30 times the frame's median level.
pub const MAX_DEFAULT_KAPPA: f64 = 4.0;

impl Default for Params {
    fn default() -> Self {
        Params::DEFAULT
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with(f: impl FnOnce(&mut Params)) -> Result<()> {
        let mut p = Params::PAPER;
        f(&mut p);
        p.validate()
    }

    #[test]
    fn presets_are_valid() {
        Params::PAPER.validate().unwrap();
        Params::DEFAULT.validate().unwrap();
    }

    #[test]
    fn ranges_are_enforced() {
        assert!(with(|p| p.window = 4).is_err());
        assert!(with(|p| p.window = 1).is_err());
        assert!(with(|p| p.max_window = 8).is_err());
        assert!(with(|p| {
            p.window = 7;
            p.max_window = 5
        })
        .is_err());
        assert!(with(|p| p.beta = 1.0).is_err());
        assert!(with(|p| p.sigma_i = 0.0).is_err());
        assert!(with(|p| p.sigma_i = 9e-7).is_err());
        assert!(with(|p| p.sigma_i = 1e-6).is_ok());
        assert!(with(|p| p.sigma_i = f64::NAN).is_err());
        assert!(with(|p| p.kappa = f64::INFINITY).is_err());
        assert!(with(|p| p.threshold = -1.0).is_err());
        assert!(with(|p| p.min_clean = 82).is_err());
        assert!(with(|p| p.min_clean = 81).is_ok());
        assert!(with(|p| p.kappa = -2.0).is_ok());
        // the paper preset takes any finite kappa; the default one at most 4 either way
        assert!(with(|p| p.kappa = -50.0).is_ok());
        let default_preset = |k: f64| {
            let mut p = Params::DEFAULT;
            p.kappa = k;
            p.validate()
        };
        assert!(
            default_preset(4.0).is_ok()
                && default_preset(-4.0).is_ok()
                && default_preset(0.0).is_ok()
        );
        assert!(default_preset(4.5).is_err() && default_preset(-50.0).is_err());
    }

    #[test]
    fn messages_name_the_flag() {
        let e = with(|p| p.window = 4).unwrap_err().to_string();
        assert!(e.contains("--window"), "{e}");
        let e = with(|p| p.beta = 0.5).unwrap_err().to_string();
        assert!(e.contains("--beta"), "{e}");
        let e = with(|p| p.sigma_i = 1e-300).unwrap_err().to_string();
        assert!(
            e.contains("--sigma-i must be at least 1e-6 (got 1e-300)"),
            "{e}"
        );
    }
}
