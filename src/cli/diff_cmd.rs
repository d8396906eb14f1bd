//! `awam diff A B`: how two images differ, with bounds for golden-image checks in CI.

use super::args::DiffArgs;
use super::exit::usage;
use super::files::check_format;
use crate::eval::diff::{difference, false_colour};
use crate::io::{self, Format};
use anyhow::Context;
use std::process::ExitCode;

/// Runs `awam diff`.
pub(super) fn run(args: &DiffArgs) -> anyhow::Result<ExitCode> {
    check_format(&args.a)?;
    check_format(&args.b)?;
    for (flag, v) in [
        ("--max-mae", args.max_mae),
        ("--min-psnr", args.min_psnr),
        ("--max-abs", args.max_abs),
    ] {
        if let Some(v) = v {
            if v.is_nan() || (flag != "--min-psnr" && v < 0.0) {
                return Err(usage(format!(
                    "{flag} must be a number{} (got {v})",
                    if flag == "--min-psnr" {
                        ""
                    } else {
                        " of at least 0"
                    }
                )));
            }
        }
    }
    if let Some(p) = &args.diff_image {
        if check_format(p)? != Format::Png {
            return Err(usage(format!(
                "{}: the difference image is written as PNG, use a .png name",
                p.display()
            )));
        }
    }
    let limits = args.limits.limits();
    let a = io::read_with(&args.a, &limits)
        .with_context(|| format!("can't read {}", args.a.display()))?;
    let b = io::read_with(&args.b, &limits)
        .with_context(|| format!("can't read {}", args.b.display()))?;
    let (d, per_pixel) = difference(&a.image, &b.image).with_context(|| {
        format!(
            "can't compare {} with {}",
            args.a.display(),
            args.b.display()
        )
    })?;
    let scale = if d.peak == 1.0 {
        "linear values"
    } else {
        "0-255 scale"
    };
    let psnr = if d.psnr.is_finite() {
        format!("{:.3} dB", d.psnr)
    } else if d.psnr > 0.0 {
        "inf dB".into()
    } else {
        "-inf dB".into()
    };
    println!(
        "MAE {:.6}  PSNR {psnr}  max abs {:.6}  differing {} of {} pixels ({:.3}%)  [{scale}]",
        d.mae,
        d.max_abs,
        d.differing,
        d.pixels,
        100.0 * d.differing as f64 / d.pixels as f64
    );
    if let Some(p) = &args.diff_image {
        let map = false_colour(
            &per_pixel,
            a.image.width,
            a.image.height,
            args.max_abs.filter(|&m| m > 0.0).unwrap_or(d.max_abs),
        );
        io::png::write(p, &map, 8).with_context(|| format!("can't write {}", p.display()))?;
    }
    let mut broken = Vec::new();
    if let Some(m) = args.max_mae {
        if d.mae > m {
            broken.push(format!("MAE {:.6} is above --max-mae {m}", d.mae));
        }
    }
    if let Some(m) = args.min_psnr {
        if d.psnr < m {
            broken.push(format!("PSNR {psnr} is below --min-psnr {m}"));
        }
    }
    if let Some(m) = args.max_abs {
        if d.max_abs > m {
            broken.push(format!("max abs {:.6} is above --max-abs {m}", d.max_abs));
        }
    }
    for b in &broken {
        eprintln!("awam: diff: {b}");
    }
    Ok(if broken.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
