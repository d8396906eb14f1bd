//! awam: a denoiser for Monte Carlo renders after the fuzzy AWAM-MC model
//! ("fuzzy model for noise removal in Monte Carlo rendering, based on aggregation functions
//! and an adaptive window size"; `docs/algorithm.md` restates it).
//!
//! The pipeline, by module: [`sanitize`] (non-finite and negative samples), [`firefly`]
//! (firefly test and median replacement), [`noise`] (statistical noise mask), [`filter`]
//! (window growth and reconstruction) with [`aggregate`] (weights and power mean), all run
//! by [`denoise`]. [`io`] reads and writes PNG and OpenEXR at the edge; the algorithm only
//! sees [`Image`].
#![deny(unsafe_code)]

pub mod adaptive;
pub mod aggregate;
pub mod baselines;
pub mod batch;
pub mod cli;
pub mod cli_denoise;
pub mod cli_diff;
pub mod cli_eval;
pub mod color;
pub mod denoise;
pub mod error;
pub mod eval;
pub mod fastmath;
pub mod filter;
pub mod firefly;
pub mod font;
pub mod image;
pub mod io;
pub mod method;
pub mod metrics;
pub mod noise;
pub mod params;
pub mod report;
pub mod sanitize;
pub mod stats;

pub use crate::denoise::{denoise, Denoised, Report};
pub use crate::error::{Error, Result};
pub use crate::image::{Image, Transfer};
pub use crate::method::Method;
pub use crate::params::{Mode, Params, Preset};
