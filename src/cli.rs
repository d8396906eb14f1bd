//! The command line: the only module that knows about argv. Clap structs are converted
//! once into [`Params`] and plain options; errors become exit codes here.
//!
//! Exit codes: 0 success, 1 a file could not be read or written, 2 usage error (bad flag
//! or parameter, refused before any file is read), 130 interrupted.

use crate::io::{self, Format};
use crate::params::{Params, Preset};
use anyhow::{anyhow, Context};
use clap::{Args, Parser, Subcommand, ValueEnum};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// Exit code for a usage error.
pub const EXIT_USAGE: u8 = 2;
/// Exit code when Ctrl-C stopped the run.
pub const EXIT_INTERRUPTED: u8 = 130;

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
    /// Denoise one image: statistical noise detection, firefly replacement and
    /// weighted power-mean reconstruction over an adaptive window.
    Denoise(DenoiseArgs),
}

#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum PresetArg {
    /// The paper's method read literally (ALGORITHM.md section 1).
    Paper,
}

#[derive(Args, Debug)]
#[command(
    after_help = "Parameters not given on the command line come from the preset. Paper preset: \
--window 3 --threshold 1.5 --firefly-k 6 --min-clean 4 --max-window 9 --beta 1.5 --sigma-i 20 --kappa 1.\n\
PNG values are on the 0-255 scale (16-bit: v*255/65535), EXR values are linear.\n\
Exit codes: 0 done, 1 a file could not be read or written, 2 usage error, 130 interrupted."
)]
pub struct DenoiseArgs {
    /// Input image (.png or .exr).
    pub input: PathBuf,
    /// Output image (.png or .exr; the format follows the extension).
    #[arg(short, long, value_name = "FILE", required_unless_present = "in_place")]
    pub output: Option<PathBuf>,
    /// Parameter preset.
    #[arg(long, value_enum, default_value = "paper")]
    pub preset: PresetArg,
    /// m: side of the detection window, odd, at least 3 [paper: 3].
    #[arg(long, value_name = "M")]
    pub window: Option<usize>,
    /// T: noisy when more than T local standard deviations from the local mean [paper: 1.5].
    #[arg(long, value_name = "T", allow_hyphen_values = true)]
    pub threshold: Option<f64>,
    /// K: firefly when above the local median by more than K local standard deviations [paper: 6].
    #[arg(long, value_name = "K", allow_hyphen_values = true)]
    pub firefly_k: Option<f64>,
    /// n: grow the window until it holds at least n clean pixels [paper: 4].
    #[arg(long, value_name = "N")]
    pub min_clean: Option<usize>,
    /// m_max: largest window side, odd, at least --window [paper: 9].
    #[arg(long, value_name = "M")]
    pub max_window: Option<usize>,
    /// beta > 1: spatial weight beta^(-distance) [paper: 1.5].
    #[arg(long, value_name = "B", allow_hyphen_values = true)]
    pub beta: Option<f64>,
    /// sigma_I > 0: photometric weight exp(-|difference|/sigma_I), 0-255 scale for PNG [paper: 20].
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    pub sigma_i: Option<f64>,
    /// kappa: power-mean exponent; 1 arithmetic, 0 geometric, 2 quadratic [paper: 1].
    #[arg(long, value_name = "K", allow_hyphen_values = true)]
    pub kappa: Option<f64>,
    /// Write the noise mask (255 where any channel is noisy) as an 8-bit PNG.
    #[arg(long, value_name = "FILE")]
    pub mask: Option<PathBuf>,
    /// Write the firefly mask (255 where any channel is a firefly) as an 8-bit PNG.
    #[arg(long, value_name = "FILE")]
    pub firefly_mask: Option<PathBuf>,
    /// Allow writing over the input (the default output when -o is not given).
    #[arg(long)]
    pub in_place: bool,
    /// Refuse images whose header declares more pixels than this.
    #[arg(long, value_name = "N", default_value_t = io::DEFAULT_MAX_PIXELS)]
    pub max_pixels: u64,
    /// Worker threads; 0 uses every core. The output is the same for every value.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub threads: usize,
    /// Do not print the summary line.
    #[arg(short, long)]
    pub quiet: bool,
}

/// A mistake in how awam was called: reported with exit code 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

fn usage(msg: impl Into<String>) -> anyhow::Error {
    UsageError(msg.into()).into()
}

impl DenoiseArgs {
    /// The preset with every given flag applied, validated.
    pub fn params(&self) -> anyhow::Result<Params> {
        let mut p = Params::preset(match self.preset {
            PresetArg::Paper => Preset::Paper,
        });
        macro_rules! set {
            ($($f:ident),*) => { $( if let Some(v) = self.$f { p.$f = v; } )* };
        }
        set!(window, threshold, firefly_k, min_clean, max_window, beta, sigma_i, kappa);
        p.validate().map_err(|e| usage(e.to_string()))?;
        Ok(p)
    }
}

/// Entry point of the binary: parses argv, runs, prints errors, maps them to exit codes.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let _ = ctrlc::set_handler(|| {
        io::atomic::remove_pending();
        eprintln!("awam: interrupted");
        std::process::exit(i32::from(EXIT_INTERRUPTED));
    });
    match run(cli) {
        Ok(code) => code,
        Err(err) => {
            eprintln!("awam: error: {err:#}");
            ExitCode::from(exit_code(&err))
        }
    }
}

/// The exit code for an error: 2 for usage errors, 130 for interrupts, else 1.
pub fn exit_code(err: &anyhow::Error) -> u8 {
    if err.downcast_ref::<UsageError>().is_some() {
        return EXIT_USAGE;
    }
    match err.downcast_ref::<crate::Error>() {
        Some(e) if e.is_usage() => EXIT_USAGE,
        Some(crate::Error::Interrupted) => EXIT_INTERRUPTED,
        _ => 1,
    }
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Denoise(args) => denoise(&args),
    }
}

fn check_format(path: &Path) -> anyhow::Result<Format> {
    Format::from_path(path).map_err(|e| usage(e.to_string()))
}

/// True when `a` and `b` name the same file (b need not exist).
fn same_file(a: &Path, b: &Path) -> bool {
    let canon = |p: &Path| -> Option<PathBuf> {
        if let Ok(c) = p.canonicalize() {
            return Some(c);
        }
        let parent = p
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        Some(parent.canonicalize().ok()?.join(p.file_name()?))
    };
    matches!((canon(a), canon(b)), (Some(x), Some(y)) if x == y)
}

fn build_pool(threads: usize) -> anyhow::Result<()> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global()
        .or_else(|e| {
            if threads == 0 {
                Ok(())
            } else {
                Err(anyhow!("can't start {threads} threads: {e}"))
            }
        })
}

fn denoise(args: &DenoiseArgs) -> anyhow::Result<ExitCode> {
    // Everything about the call is checked before any file is read.
    let params = args.params()?;
    check_format(&args.input)?;
    let output = args.output.clone().unwrap_or_else(|| args.input.clone());
    check_format(&output)?;
    if same_file(&args.input, &output) && !args.in_place {
        return Err(usage(format!(
            "{} would overwrite the input: pass --in-place to allow it",
            output.display()
        )));
    }
    for mask in [&args.mask, &args.firefly_mask].into_iter().flatten() {
        if check_format(mask)? != Format::Png {
            return Err(usage(format!(
                "{}: masks are written as PNG, use a .png name",
                mask.display()
            )));
        }
        if same_file(mask, &args.input) || same_file(mask, &output) {
            return Err(usage(format!(
                "{}: a mask can't be written over the input or the output",
                mask.display()
            )));
        }
    }
    build_pool(args.threads)?;

    let start = Instant::now();
    let input = &args.input;
    let decoded = io::read(input, args.max_pixels)
        .with_context(|| format!("can't read {}", input.display()))?;
    let result = crate::denoise(&decoded.image, &params)?;
    io::write(&output, &result.image, Some(&decoded.source))
        .with_context(|| format!("can't write {}", output.display()))?;
    if let Some(m) = &args.mask {
        io::write_mask(
            m,
            result.image.width,
            result.image.height,
            &result.noisy_mask,
        )
        .with_context(|| format!("can't write {}", m.display()))?;
    }
    if let Some(m) = &args.firefly_mask {
        io::write_mask(
            m,
            result.image.width,
            result.image.height,
            &result.firefly_mask,
        )
        .with_context(|| format!("can't write {}", m.display()))?;
    }
    if !args.quiet {
        let r = &result.report;
        eprintln!(
            "awam: {} -> {}: {}x{} {}, noisy {:.1}% ({} px), fireflies {}, non-finite {}, negative {}, {:.2} s",
            input.display(),
            output.display(),
            r.width,
            r.height,
            decoded.image.layout_name(),
            r.noisy_percent(),
            r.noisy_pixels,
            r.firefly_pixels,
            r.non_finite,
            r.negative,
            start.elapsed().as_secs_f64()
        );
    }
    Ok(ExitCode::SUCCESS)
}
