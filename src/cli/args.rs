//! The command line's flags (clap), converted once into the library's [`Params`] and
//! [`Method`]; nothing below the CLI sees a flag.

use super::exit::usage;
use super::resources::memory_limit;
use crate::io;
use crate::method::Method;
use crate::params::{Params, Preset};
use clap::{Args, Parser, Subcommand, ValueEnum};
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(
    name = "awam",
    version,
    about = "Denoise Monte Carlo renders with the fuzzy AWAM-MC model (PNG and OpenEXR)"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Denoise images, one frame or a batch: statistical noise detection, firefly
    /// replacement and weighted power-mean reconstruction over an adaptive window.
    Denoise(DenoiseArgs),
    /// Score images against a reference (MAE, PSNR, SSIM, relMSE), or compare denoising
    /// methods on them as the paper does (--methods).
    Eval(EvalArgs),
    /// Compare two images (MAE, PSNR, max abs error, differing pixels), with bounds that
    /// make it exit 1: for golden-image checks.
    Diff(DiffArgs),
    /// Show what a file holds and what awam would make of it: parts, channel groups with
    /// their sample types, size and compression, which group is the beauty and which render
    /// passes --aux auto would use. Reads headers only.
    Info(InfoArgs),
    /// Gather the --json records of batch runs (one file per farm task, say) into one
    /// report for the shot: frames done, skipped, failed or stopped, the failures with
    /// their reasons, time per frame, and the frames whose noise or fireflies stand out.
    Report(ReportArgs),
    /// Print a shell completion script for bash, zsh, fish, elvish or powershell.
    Completions(CompletionsArgs),
    /// Write the manual pages (roff), made from these same definitions: awam.1 to stdout,
    /// or one page per command into --dir.
    Man(ManArgs),
}

#[derive(Args, Debug)]
pub struct ReportArgs {
    /// JSON-lines files of `awam denoise --json` records, or quoted wildcards
    /// ('logs/*.jsonl'); '-' reads stdin.
    #[arg(required = true, value_name = "LOG")]
    pub logs: Vec<PathBuf>,
    /// Print the report as one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Every frame in this list is expected (as `denoise --frames`: 1001-1100, 1001-1100x2,
    /// 1001,1005): one with no record is reported missing.
    #[arg(long, value_name = "LIST")]
    pub frames: Option<String>,
    /// A frame stands out when its noisy share or firefly count lies more than this many
    /// robust spreads (1.4826 × the median absolute deviation) from the shot's median.
    #[arg(long, value_name = "K", default_value_t = 5.0, value_parser = parse_spread)]
    pub outlier_k: f64,
}

/// `--outlier-k`: finite, above 0.
fn parse_spread(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(k) if k.is_finite() && k > 0.0 => Ok(k),
        _ => Err(format!("'{text}' is not a number above 0")),
    }
}

#[derive(Args, Debug)]
pub struct CompletionsArgs {
    /// The shell. For bash: `awam completions bash > ~/.local/share/bash-completion/completions/awam`.
    #[arg(value_enum)]
    pub shell: clap_complete::Shell,
}

#[derive(Args, Debug)]
pub struct ManArgs {
    /// Write awam.1 and one page per command (awam-denoise.1, ...) into this folder
    /// (created if needed) instead of awam.1 to stdout.
    #[arg(long, value_name = "DIR")]
    pub dir: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct InfoArgs {
    /// Image files (.png or .exr).
    #[arg(required = true, value_name = "FILE")]
    pub files: Vec<PathBuf>,
    /// Show the beauty and passes as they would be with this --layer.
    #[arg(long, value_name = "NAME")]
    pub layer: Option<String>,
    /// Print one JSON record per file instead of text.
    #[arg(long)]
    pub json: bool,
}

/// How render passes are found: `--aux`.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum AuxArg {
    /// Find albedo, normal and depth in the input by the names renderers give them.
    Auto,
    /// Use no render pass.
    None,
}

/// How a normal pass is stored: `--normal-range`.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum NormalRangeArg {
    /// Decided from the values: [0,1] when no component is negative and 2n-1 has unit length.
    Auto,
    /// As stored (components in any range).
    Signed,
    /// Stored as n*0.5+0.5, read as 2n-1 (appleseed).
    Unsigned,
}

/// The beauty layer and the render passes, shared by `denoise` and `eval`.
#[derive(Args, Debug, Clone)]
#[command(next_help_heading = "Layers and render passes")]
pub struct PassArgs {
    /// The beauty of an EXR: a channel group ('ViewLayer.Combined', 'Noisy Image') or a
    /// part, by its full name or its last component [default: bare R,G,B or Y, else
    /// Blender's Noisy Image, else Combined, else a part named beauty; see awam info].
    #[arg(long, value_name = "NAME")]
    pub layer: Option<String>,
    /// Render passes for the default preset: auto finds the albedo, normal and depth (and
    /// with --temporal the motion vectors) the input holds by the names renderers give
    /// them (awam info FILE shows which); none uses none. The paper preset and the
    /// baseline methods use no passes.
    #[arg(long, value_enum, value_name = "MODE", default_value = "auto")]
    pub aux: AuxArg,
    /// Albedo pass: a channel group of the input ('ViewLayer.Denoising Albedo', albedo), a
    /// file (.exr or .png, sRGB decoded; in a batch a template like --output's, e.g.
    /// '{dir}/{stem}_albedo.exr', or a frame pattern), or none. Values outside [0,1] are
    /// clamped and counted in the summary.
    #[arg(long, value_name = "SOURCE")]
    pub albedo: Option<String>,
    /// Normal pass, given as --albedo is ('ViewLayer.Denoising Normal', N, n.exr, none):
    /// any space and length, a zero vector for no surface.
    #[arg(long, value_name = "SOURCE")]
    pub normal: Option<String>,
    /// Depth pass, given as --albedo is: read, checked and reported; not used by the
    /// denoiser.
    #[arg(long, value_name = "SOURCE")]
    pub depth: Option<String>,
    /// Motion vectors for --temporal, given as --albedo is (Blender's 'ViewLayer.Vector':
    /// X, Y from the previous frame, Z, W to the next, in pixels; an .exr file of them), or
    /// none: neighbouring frames are moved onto each frame along them instead of by the
    /// motion search. Read only with --temporal.
    #[arg(long, value_name = "SOURCE")]
    pub motion: Option<String>,
    /// How the normal pass is stored.
    #[arg(long, value_enum, value_name = "RANGE", default_value = "auto")]
    pub normal_range: NormalRangeArg,
}

/// What reading a file may take, shared by `denoise`, `eval` and `diff`.
#[derive(Args, Debug, Clone)]
pub struct LimitArgs {
    /// Refuse images whose header declares more pixels than this.
    #[arg(long, value_name = "N", default_value_t = io::DEFAULT_MAX_PIXELS)]
    pub max_pixels: u64,
    /// Memory awam may take, e.g. 8G, 512M, 1.5GiB or a byte count [default: what the
    /// machine (or the cgroup of a farm task) has available]. `denoise` filters a frame
    /// that would need more in bands of rows that fit (the same output, more time; not with
    /// --temporal) and refuses, before decoding it, one that not even that fits; `eval` and
    /// `diff` refuse a file that would need more. Frames in a batch run side by side only
    /// while they fit.
    #[arg(long, value_name = "SIZE", value_parser = parse_bytes, allow_hyphen_values = true)]
    pub max_memory: Option<u64>,
}

impl LimitArgs {
    /// The limits of reading a file: `--max-pixels`, and `--max-memory` or what the machine
    /// has available.
    pub fn limits(&self) -> io::Limits {
        io::Limits {
            max_pixels: self.max_pixels,
            max_bytes: memory_limit(self.max_memory),
        }
    }
}

#[derive(Args, Debug)]
#[command(
    after_help = "Two EXR files are compared on linear values (PSNR peak 1); otherwise on the 0-255 scale \
(PNG values as stored, EXR values sRGB-encoded; PSNR peak 255). Alpha is compared too.\n\
Exit codes: 0 within every bound given, 1 a bound is broken or a file could not be read, 2 usage error."
)]
pub struct DiffArgs {
    /// The image under test.
    pub a: PathBuf,
    /// The reference (golden) image.
    pub b: PathBuf,
    /// Exit 1 when the mean absolute error is above this.
    #[arg(long, value_name = "X", allow_hyphen_values = true)]
    pub max_mae: Option<f64>,
    /// Exit 1 when the PSNR (dB) is below this.
    #[arg(long, value_name = "DB", allow_hyphen_values = true)]
    pub min_psnr: Option<f64>,
    /// Exit 1 when any sample differs by more than this (0 demands equality).
    #[arg(long, value_name = "X", allow_hyphen_values = true)]
    pub max_abs: Option<f64>,
    /// Write a false-colour map of the per-pixel difference (black where equal; red at
    /// --max-abs, or at the largest difference) as PNG.
    #[arg(long, value_name = "FILE.png")]
    pub diff_image: Option<PathBuf>,
    #[command(flatten)]
    pub limits: LimitArgs,
}

#[derive(Args, Debug)]
pub struct DenoiseArgs {
    /// Input images (.png or .exr): files, folders, wildcards ('*.exr') or frame patterns
    /// (shot.####.exr, shot.%04d.exr).
    #[arg(required = true, value_name = "INPUT")]
    pub inputs: Vec<PathBuf>,
    /// Output image, or for many inputs a template with {dir} {name} {stem} {ext} {frame}
    /// (e.g. '{dir}/{stem}_dn.{ext}'); the format follows the extension.
    #[arg(short, long, value_name = "FILE|TEMPLATE")]
    pub output: Option<String>,
    /// Write the outputs into this folder (created if missing); with --output, the template
    /// is relative to it. Without --output the names stay the inputs' names.
    #[arg(long, value_name = "DIR")]
    pub out_dir: Option<PathBuf>,
    /// Frames of the frame pattern(s): 1001-1100, 1001-1100x2, 1,5,9. Each listed frame is
    /// expected; a missing one fails. Without it, the frames that exist are used.
    #[arg(long, value_name = "LIST")]
    pub frames: Option<String>,
    /// Temporal filtering for shots: each frame also takes samples from up to N frames on
    /// each side (the frame pattern's neighbours, read even when --frames leaves them out;
    /// without a pattern, the neighbouring inputs), weighed by how well they match it, so
    /// what moved is left out. Reduces flicker; default preset only; 0 filters each frame
    /// alone.
    #[arg(long, value_name = "N", default_value_t = 0, value_parser = clap::value_parser!(u32).range(0..=8))]
    pub temporal: u32,
    /// Leave frames alone whose output (and masks) exist and decode completely, to resume
    /// a batch; an empty, truncated or foreign file in their place is written again.
    #[arg(long)]
    pub skip_existing: bool,
    /// Print one JSON record per frame on stdout.
    #[arg(long)]
    pub json: bool,
    /// Denoising method.
    #[arg(long, value_enum, default_value = "awam")]
    pub method: MethodArg,
    #[command(flatten)]
    pub awam: AwamArgs,
    #[command(flatten)]
    pub baseline: BaselineArgs,
    /// Write the noise mask (255 where a pixel is noisy) as an 8-bit PNG; for many inputs a
    /// template like --output's.
    #[arg(long, value_name = "FILE|TEMPLATE")]
    pub mask: Option<String>,
    /// Write the firefly mask (255 where a pixel is a firefly) as an 8-bit PNG; for many
    /// inputs a template like --output's.
    #[arg(long, value_name = "FILE|TEMPLATE")]
    pub firefly_mask: Option<String>,
    /// Allow writing over the inputs (the default output when neither -o nor --out-dir is given).
    #[arg(long)]
    pub in_place: bool,
    #[command(flatten)]
    pub limits: LimitArgs,
    /// Worker threads, at most 1024; 0 uses every core. The output is the same for every
    /// value.
    #[arg(long, value_name = "N", default_value_t = 0, value_parser = parse_threads, allow_hyphen_values = true)]
    pub threads: usize,
    /// Print only errors: no summary lines, no progress.
    #[arg(short, long)]
    pub quiet: bool,
    #[command(flatten)]
    pub passes: PassArgs,
}

/// The AWAM-MC parameters, shared by `denoise` and `eval`.
#[derive(Args, Debug, Clone)]
pub struct AwamArgs {
    /// Parameter preset: default (the Monte Carlo denoiser, guided by the render passes) or
    /// paper (the paper's method read literally; it ignores render passes).
    #[arg(long, value_name = "NAME", default_value = "default", value_parser = preset_parser())]
    pub preset: Preset,
    /// m: window side, odd, 3 to 255 (paper: detection window; default: the window before growth).
    #[arg(long, value_name = "M")]
    pub window: Option<usize>,
    /// T ≥ 0: noise threshold (paper: noisy when more than T local sigma from the local mean; default: the centre's membership is exp(-distance/(T sigma_I)), 0 never trusts the centre).
    #[arg(long, value_name = "T", allow_hyphen_values = true)]
    pub threshold: Option<f64>,
    /// K ≥ 0: firefly threshold (paper: above the median by K local sigma; default: isolated by K robust spreads, leave-one-out).
    #[arg(long, value_name = "K", allow_hyphen_values = true)]
    pub firefly_k: Option<f64>,
    /// n: grow the window until it holds n clean pixels (default: an effective count of n).
    #[arg(long, value_name = "N")]
    pub min_clean: Option<usize>,
    /// m_max: largest window side, odd, from --window to 255.
    #[arg(long, value_name = "M")]
    pub max_window: Option<usize>,
    /// beta > 1 (finite): spatial weight beta^(-distance).
    #[arg(long, value_name = "B", allow_hyphen_values = true)]
    pub beta: Option<f64>,
    /// sigma_I ≥ 1e-6 (finite): photometric weight exp(-|difference|/sigma_I) (paper: 0-255 scale for PNG, linear for EXR; default: a multiple of the local noise level).
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    pub sigma_i: Option<f64>,
    /// kappa: power-mean exponent; 1 arithmetic, 0 geometric, 2 quadratic (paper: any finite number; default: -4 to 4, on linear values).
    #[arg(long, value_name = "K", allow_hyphen_values = true)]
    pub kappa: Option<f64>,
}

#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum MethodArg {
    /// AWAM-MC (the --preset and its parameters).
    Awam,
    /// Median filter (--radius).
    Median,
    /// Gaussian blur (--sigma).
    Gaussian,
    /// Bilateral filter (--diameter, --sigma-color, --sigma-space).
    Bilateral,
    /// Non-local means (--h, --patch, --search).
    Nlmeans,
}

/// Parameters of the baseline filters (`--method median|gaussian|bilateral|nlmeans`).
#[derive(Args, Debug, Clone)]
#[command(next_help_heading = "Baseline parameters")]
pub struct BaselineArgs {
    /// median: window radius, 1 to 50; the window is (2r+1)² [default: 1].
    #[arg(long, value_name = "R")]
    pub radius: Option<usize>,
    /// gaussian: standard deviation in pixels, greater than 0 and at most 40 [default: 1].
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    pub sigma: Option<f64>,
    /// bilateral: neighbourhood diameter, 0 to 101; 0 derives it from --sigma-space (3 sigma) [default: 9].
    #[arg(long, value_name = "D", allow_hyphen_values = true)]
    pub diameter: Option<i32>,
    /// bilateral: colour sigma, 0-255 scale, greater than 0 [default: 40].
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    pub sigma_color: Option<f64>,
    /// bilateral: space sigma in pixels, greater than 0 (at most 33 with --diameter 0) [default: 4].
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    pub sigma_space: Option<f64>,
    /// nlmeans: filter strength h, 0-255 scale, greater than 0 [default: 10].
    #[arg(long, value_name = "H", allow_hyphen_values = true)]
    pub h: Option<f64>,
    /// nlmeans: patch side, odd, 1 to 51 [default: 7].
    #[arg(long, value_name = "N")]
    pub patch: Option<usize>,
    /// nlmeans: search window side, odd, 1 to 51 [default: 21].
    #[arg(long, value_name = "N")]
    pub search: Option<usize>,
}

#[derive(Args, Debug)]
#[command(
    after_help = "Without --methods, each INPUT is scored as it is. With --methods, each INPUT is \
denoised by each method and the paper's table is printed: PSNR / MAE per method, then seconds.\n\
Scores are on the 0-255 scale over all colour channels; EXR is judged after the sRGB curve, clamped and \
rounded to 8 bits. relMSE is on linear values (EXR only).\n\
--tune grids: median radius 1,2; gaussian sigma 0.6,0.9,1.3,2; bilateral d 9, sigma-color 20,40,70,110,160, \
sigma-space 2,4; nlmeans h 6,10,15,22,32,45 (patch 7, search 21). AWAM-MC is never tuned."
)]
pub struct EvalArgs {
    /// Images to score (the spp level is read from names like shot_0016spp.exr); with
    /// --temporal, the frames of one sequence (files, folders, frame patterns).
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// The reference (ground-truth) image; with --temporal also a frame pattern or a
    /// template (one reference per frame).
    #[arg(long, short = 'r', value_name = "FILE")]
    pub reference: PathBuf,
    /// Score the inputs as one sequence, in order: each frame's PSNR and the flicker (mean
    /// RMS difference of consecutive frames, 8-bit sRGB) of the noisy frames, of awam
    /// frame by frame, and of awam with --temporal N.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=8),
          conflicts_with_all = ["methods", "tune", "csv", "plot", "montage"])]
    pub temporal: Option<u32>,
    /// Denoise each input with these methods (comma-separated, or 'all').
    #[arg(long, value_name = "LIST")]
    pub methods: Option<String>,
    /// Search each baseline's grid and keep its best PSNR per input.
    #[arg(long)]
    pub tune: bool,
    #[command(flatten)]
    pub awam: AwamArgs,
    /// Print JSON records instead of the table.
    #[arg(long, conflicts_with = "csv")]
    pub json: bool,
    /// Print CSV instead of the table.
    #[arg(long)]
    pub csv: bool,
    /// Write PSNR against spp, one line per method, as SVG.
    #[arg(long, value_name = "FILE.svg")]
    pub plot: Option<PathBuf>,
    /// Write the paper's Figure 1: one crop per input as rows; noisy, each method and the
    /// reference as columns (PNG).
    #[arg(long, value_name = "FILE.png")]
    pub montage: Option<PathBuf>,
    /// The montage's crop, X,Y,W,H in pixels [default: the whole image].
    #[arg(long, value_name = "X,Y,W,H")]
    pub crop: Option<crate::eval::figures::Crop>,
    /// Montage magnification, 1 to 64 [default: 2 with --crop, else 1].
    #[arg(long, value_name = "N")]
    pub zoom: Option<usize>,
    #[command(flatten)]
    pub limits: LimitArgs,
    /// Worker threads, at most 1024; 0 uses every core.
    #[arg(long, value_name = "N", default_value_t = 0, value_parser = parse_threads, allow_hyphen_values = true)]
    pub threads: usize,
    #[command(flatten)]
    pub passes: PassArgs,
}

/// `--preset`: the names of [`Preset::ALL`], parsed into the library's [`Preset`].
fn preset_parser() -> impl clap::builder::TypedValueParser<Value = Preset> {
    use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
    PossibleValuesParser::new(Preset::ALL.map(|p| PossibleValue::new(p.name())))
        .map(|name| Preset::from_name(&name).expect("one of the possible values"))
}

impl AwamArgs {
    /// The preset with every given flag applied, validated.
    pub fn params(&self) -> anyhow::Result<Params> {
        let mut p = self.preset.params();
        macro_rules! set {
            ($($f:ident),*) => { $( if let Some(v) = self.$f { p.$f = v; } )* };
        }
        set!(window, threshold, firefly_k, min_clean, max_window, beta, sigma_i, kappa);
        p.validate().map_err(|e| usage(e.to_string()))?;
        Ok(p)
    }
}

impl BaselineArgs {
    /// Flags given that `method` does not take.
    fn foreign(&self, method: MethodArg) -> Vec<&'static str> {
        let given = [
            ("--radius", self.radius.is_some(), MethodArg::Median),
            ("--sigma", self.sigma.is_some(), MethodArg::Gaussian),
            ("--diameter", self.diameter.is_some(), MethodArg::Bilateral),
            (
                "--sigma-color",
                self.sigma_color.is_some(),
                MethodArg::Bilateral,
            ),
            (
                "--sigma-space",
                self.sigma_space.is_some(),
                MethodArg::Bilateral,
            ),
            ("--h", self.h.is_some(), MethodArg::Nlmeans),
            ("--patch", self.patch.is_some(), MethodArg::Nlmeans),
            ("--search", self.search.is_some(), MethodArg::Nlmeans),
        ];
        given
            .iter()
            .filter(|(_, set, owner)| *set && *owner != method)
            .map(|(n, _, _)| *n)
            .collect()
    }
}

impl AwamArgs {
    /// AWAM-MC flags given explicitly (they make no sense with a baseline method).
    fn given(&self) -> Vec<&'static str> {
        let flags = [
            ("--window", self.window.is_some()),
            ("--threshold", self.threshold.is_some()),
            ("--firefly-k", self.firefly_k.is_some()),
            ("--min-clean", self.min_clean.is_some()),
            ("--max-window", self.max_window.is_some()),
            ("--beta", self.beta.is_some()),
            ("--sigma-i", self.sigma_i.is_some()),
            ("--kappa", self.kappa.is_some()),
        ];
        flags.iter().filter(|f| f.1).map(|f| f.0).collect()
    }
}

impl DenoiseArgs {
    /// The method with its validated parameters.
    pub fn method(&self) -> anyhow::Result<Method> {
        let b = &self.baseline;
        let foreign = b.foreign(self.method);
        if let Some(f) = foreign.first() {
            return Err(usage(format!(
                "{f} does not apply to --method {}",
                self.method_name()
            )));
        }
        if self.method != MethodArg::Awam {
            if let Some(f) = self.awam.given().first() {
                return Err(usage(format!(
                    "{f} applies to --method awam, not {}",
                    self.method_name()
                )));
            }
        }
        let m = match self.method {
            MethodArg::Awam => Method::Awam(self.awam.params()?),
            MethodArg::Median => Method::Median {
                radius: b.radius.unwrap_or(1),
            },
            MethodArg::Gaussian => Method::Gaussian {
                sigma: b.sigma.unwrap_or(1.0),
            },
            MethodArg::Bilateral => {
                let Method::Bilateral {
                    diameter,
                    sigma_color,
                    sigma_space,
                } = Method::BILATERAL
                else {
                    unreachable!()
                };
                Method::Bilateral {
                    diameter: b.diameter.unwrap_or(diameter),
                    sigma_color: b.sigma_color.unwrap_or(sigma_color),
                    sigma_space: b.sigma_space.unwrap_or(sigma_space),
                }
            }
            MethodArg::Nlmeans => {
                let Method::NlMeans { h, patch, search } = Method::NLMEANS else {
                    unreachable!()
                };
                Method::NlMeans {
                    h: b.h.unwrap_or(h),
                    patch: b.patch.unwrap_or(patch),
                    search: b.search.unwrap_or(search),
                }
            }
        };
        m.validate().map_err(|e| usage(e.to_string()))?;
        Ok(m)
    }

    fn method_name(&self) -> &'static str {
        match self.method {
            MethodArg::Awam => "awam",
            MethodArg::Median => "median",
            MethodArg::Gaussian => "gaussian",
            MethodArg::Bilateral => "bilateral",
            MethodArg::Nlmeans => "nlmeans",
        }
    }
}

/// The presets' values, for `awam denoise --help` (made from [`Params`], so it cannot go stale).
pub(crate) fn preset_table() -> String {
    let row = |name: &str, p: &Params| {
        format!(
            "  {name:8} --window {} --threshold {} --firefly-k {} --min-clean {} --max-window {} --beta {} --sigma-i {} --kappa {}\n",
            p.window, p.threshold, p.firefly_k, p.min_clean, p.max_window, p.beta, p.sigma_i, p.kappa
        )
    };
    format!(
        "Parameters not given on the command line come from the preset:\n{}{}\
         Exit codes: 0 done, 1 a file could not be read or written (in a batch: some frame failed), \
         2 usage error, 129/130/143 stopped by SIGHUP/SIGINT/SIGTERM (no partial file is left).",
        row("default", &Params::DEFAULT),
        row("paper", &Params::PAPER)
    )
}

/// The clap command with the help texts that are computed at run time.
pub(crate) fn command() -> clap::Command {
    use clap::CommandFactory;
    Cli::command()
        .version(super::version::short())
        .long_version(super::version::long())
        .mut_subcommand("denoise", |c| c.after_help(preset_table()))
}

/// Parses a memory size: a byte count, or a number with K, M, G or T (powers of 1024;
/// `KB`, `KiB` and the like are read the same way).
pub fn parse_bytes(text: &str) -> Result<u64, String> {
    let t = text.trim();
    let split = t
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(t.len());
    let (number, unit) = t.split_at(split);
    let value: f64 = number
        .parse()
        .map_err(|_| format!("'{text}' is not a size (e.g. 8G, 512M, 2000000000)"))?;
    let shift = match unit.trim().to_ascii_lowercase().as_str() {
        "" | "b" => 0,
        "k" | "kb" | "kib" => 10,
        "m" | "mb" | "mib" => 20,
        "g" | "gb" | "gib" => 30,
        "t" | "tb" | "tib" => 40,
        _ => return Err(format!("'{text}': unknown unit (use K, M, G or T)")),
    };
    let bytes = value * (1u64 << shift) as f64;
    if !(1.0..1.8e19).contains(&bytes) {
        return Err(format!("'{text}' is not a usable memory size"));
    }
    Ok(bytes as u64)
}

/// The most worker threads `--threads` may ask for.
pub const MAX_THREADS: usize = 1024;

/// Parses `--threads`: 0 (every core) to [`MAX_THREADS`].
pub fn parse_threads(text: &str) -> Result<usize, String> {
    match text.trim().parse::<usize>() {
        Ok(n) if n <= MAX_THREADS => Ok(n),
        _ => Err(format!(
            "'{text}' is not a thread count from 0 (every core) to {MAX_THREADS}"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse() {
        assert_eq!(parse_bytes("8G"), Ok(8 << 30));
        assert_eq!(parse_bytes("512M"), Ok(512 << 20));
        assert_eq!(parse_bytes("1.5GiB"), Ok(3 << 29));
        assert_eq!(parse_bytes("2000000000"), Ok(2_000_000_000));
        assert_eq!(parse_bytes("64 kb"), Ok(64 << 10));
        for bad in ["", "G", "-1G", "0", "1X", "1e400", "99999999T", "nan"] {
            assert!(parse_bytes(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn help_texts_are_consistent() {
        command().debug_assert();
    }
}
