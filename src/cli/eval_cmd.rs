//! `awam eval`: scoring and the paper's comparison table, with its pictures. Only the
//! printing lives here; the work is in [`crate::eval`] (its metrics and figures).

use super::args::EvalArgs;
use super::batch::Item;
use super::exit::usage;
use super::files::check_format;
use super::json::json_str;
use super::passes::read_frame;
use super::resources::build_pool;
use crate::eval::figures::{psnr_chart, render_montage, Montage, Series};
use crate::eval::{all_methods, compare_guided, spp_of, Cell};
use crate::io::{self, Format};
use crate::method::{Method, NAMES};
use anyhow::Context;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// The results for one input.
struct Row {
    input: PathBuf,
    spp: Option<u32>,
    /// The render passes read for the input.
    passes: Vec<io::PassUse>,
    cells: Vec<Cell>,
}

fn methods(args: &EvalArgs) -> anyhow::Result<Vec<Method>> {
    let params = args.awam.params()?;
    let Some(list) = &args.methods else {
        return Ok(Vec::new());
    };
    if list.trim() == "all" {
        return Ok(all_methods(params));
    }
    let mut out: Vec<Method> = Vec::new();
    for name in list.split(',').map(str::trim).filter(|n| !n.is_empty()) {
        let m = Method::by_name(name, params).ok_or_else(|| {
            usage(format!(
                "unknown method '{name}' in --methods (known: {}, or all)",
                NAMES.join(", ")
            ))
        })?;
        if !out.iter().any(|o| o.name() == m.name()) {
            out.push(m);
        }
    }
    if out.is_empty() {
        return Err(usage("--methods names no method"));
    }
    Ok(out)
}

fn fmt_psnr(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.2}")
    } else {
        "inf".into()
    }
}

fn name_of(p: &Path) -> String {
    p.file_name().map_or_else(
        || p.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

mod sequence;

pub(super) fn run(args: &EvalArgs) -> anyhow::Result<ExitCode> {
    if let Some(n) = args.temporal {
        return sequence::run(args, n as usize);
    }
    let methods = methods(args)?;
    check_format(&args.reference)?;
    for i in &args.inputs {
        check_format(i)?;
    }
    if let Some(p) = &args.plot {
        if !p.extension().is_some_and(|e| e.eq_ignore_ascii_case("svg")) {
            return Err(usage(format!(
                "{}: the plot is written as SVG, use a .svg name",
                p.display()
            )));
        }
    }
    if let Some(m) = &args.montage {
        if check_format(m)? != Format::Png {
            return Err(usage(format!(
                "{}: the montage is written as PNG, use a .png name",
                m.display()
            )));
        }
    }
    if args.crop.is_some() && args.montage.is_none() {
        return Err(usage("--crop goes with --montage"));
    }
    if let Some(z) = args.zoom {
        if !(1..=crate::eval::figures::MAX_ZOOM).contains(&z) {
            return Err(usage(format!(
                "--zoom must be from 1 to {} (got {z})",
                crate::eval::figures::MAX_ZOOM
            )));
        }
    }
    args.passes.check(false)?;
    build_pool(args.threads)?;

    let limits = args.limits.limits();
    let layer = args.passes.layer.as_deref();
    let reference = io::read_for(&args.reference, &limits, layer, &io::PassSpec::NONE)
        .with_context(|| format!("can't read {}", args.reference.display()))?;
    let mut rows = Vec::new();
    for input in &args.inputs {
        let item = Item {
            input: input.clone(),
            frame: None,
            pattern: None,
        };
        // only the default preset uses passes: for the others they are not read
        let guided = methods
            .iter()
            .any(|m| matches!(m, Method::Awam(p) if p.preset == crate::Preset::Default));
        let spec = if guided {
            Some(args.passes.spec(&item, false)?)
        } else {
            None
        };
        // only the beauty and the passes are decoded (no file is written)
        let (decoded, passes) = read_frame(input, &limits, layer, spec.as_ref())?;
        let cells = compare_guided(&decoded, &passes.guides, &reference, &methods, args.tune)
            .with_context(|| format!("can't score {}", input.display()))?;
        rows.push(Row {
            input: input.clone(),
            spp: spp_of(input),
            passes: passes.used,
            cells,
        });
    }
    let text = if args.json {
        json(&rows)
    } else if args.csv {
        csv(&rows)
    } else if methods.is_empty() {
        score_table(&rows)
    } else {
        comparison_table(&rows, &args.reference, args.tune)
    };
    print!("{text}");
    if let Some(p) = &args.plot {
        let series = chart_series(&rows);
        let title = format!("PSNR against {}", name_of(&args.reference));
        io::atomic::write_with(p, |w| {
            Ok(std::io::Write::write_all(
                w,
                psnr_chart(&title, &series).as_bytes(),
            )?)
        })
        .with_context(|| format!("can't write {}", p.display()))?;
    }
    if let Some(p) = &args.montage {
        write_montage(p, &rows, &reference.image, args)?;
    }
    Ok(ExitCode::SUCCESS)
}

fn chart_series(rows: &[Row]) -> Vec<Series> {
    let Some(first) = rows.first() else {
        return Vec::new();
    };
    first
        .cells
        .iter()
        .enumerate()
        .map(|(ci, c)| Series {
            name: c.method.clone(),
            points: rows
                .iter()
                .enumerate()
                .map(|(i, r)| {
                    (
                        f64::from(r.spp.unwrap_or(i as u32 + 1)),
                        r.cells[ci].scores.psnr,
                    )
                })
                .collect(),
        })
        .collect()
}

fn write_montage(
    path: &Path,
    rows: &[Row],
    reference: &crate::Image,
    args: &EvalArgs,
) -> anyhow::Result<()> {
    let crop = args.crop.unwrap_or(crate::eval::figures::Crop {
        x: 0,
        y: 0,
        w: reference.width,
        h: reference.height,
    });
    let zoom = args.zoom.unwrap_or(if args.crop.is_some() { 2 } else { 1 });
    let mut columns: Vec<String> = rows
        .first()
        .map(|r| r.cells.iter().map(|c| c.method.clone()).collect())
        .unwrap_or_default();
    columns.push("reference".into());
    let montage = Montage {
        columns,
        rows: rows
            .iter()
            .enumerate()
            .map(|(i, r)| {
                let label = r
                    .spp
                    .map_or_else(|| format!("#{}", i + 1), |s| format!("{s} spp"));
                let mut cells: Vec<&crate::Image> = r.cells.iter().map(|c| &c.output).collect();
                cells.push(reference);
                (label, cells)
            })
            .collect(),
    };
    let (w, h, buf) = render_montage(&montage, crop, zoom).map_err(|e| usage(e.to_string()))?;
    let img = crate::Image::new(
        w,
        h,
        (0..3)
            .map(|c| {
                buf.iter()
                    .skip(c)
                    .step_by(3)
                    .map(|&v| f32::from(v))
                    .collect()
            })
            .collect(),
        None,
        crate::Transfer::Srgb255,
    )?;
    io::png::write(path, &img, 8).with_context(|| format!("can't write {}", path.display()))?;
    Ok(())
}

/// The input's name and spp, padded, that start every table row.
fn row_label(r: &Row, width: usize) -> String {
    format!(
        "{:width$}  {:>5}",
        name_of(&r.input),
        r.spp.map_or("-".into(), |v| v.to_string())
    )
}

/// Width of the input-name column: the longest name, at least the header's.
fn name_width(rows: &[Row]) -> usize {
    rows.iter()
        .map(|r| name_of(&r.input).len())
        .max()
        .unwrap_or(5)
        .max(5)
}

fn score_table(rows: &[Row]) -> String {
    let width = name_width(rows);
    let mut s = format!(
        "{:width$}  {:>5}  {:>8}  {:>8}  {:>7}  {:>9}  {:>7}\n",
        "input", "spp", "MAE", "PSNR", "SSIM", "relMSE", "LF-res"
    );
    for r in rows {
        let c = &r.cells[0].scores;
        let _ = writeln!(
            s,
            "{}  {:>8.3}  {:>8}  {:>7.4}  {:>9}  {:>7.3}",
            row_label(r, width),
            c.mae,
            fmt_psnr(c.psnr),
            c.ssim,
            c.relmse.map_or("-".into(), |v| format!("{v:.5}")),
            c.lowfreq
        );
    }
    s
}

/// A table's header line: the input and spp columns, then one right-aligned column of
/// `col` characters per method name.
fn header(s: &mut String, width: usize, names: &[String], col: usize) {
    let _ = write!(s, "{:width$}  {:>5}", "input", "spp");
    for n in names {
        let _ = write!(s, "  {n:>col$}");
    }
    s.push('\n');
}

fn comparison_table(rows: &[Row], reference: &Path, tune: bool) -> String {
    let width = name_width(rows);
    let names: Vec<String> = rows[0].cells.iter().map(|c| c.method.clone()).collect();
    let mut s = format!(
        "PSNR (dB) / MAE against {}{}\n",
        name_of(reference),
        if tune {
            ", baselines tuned (best PSNR of their grid)"
        } else {
            ""
        }
    );
    header(&mut s, width, &names, 15);
    for r in rows {
        s.push_str(&row_label(r, width));
        let best = r
            .cells
            .iter()
            .skip(1)
            .map(|c| c.scores.psnr)
            .fold(f64::NEG_INFINITY, f64::max);
        for c in &r.cells {
            let mark = if c.method != "noisy" && c.scores.psnr == best {
                "*"
            } else {
                " "
            };
            let _ = write!(
                s,
                "  {:>6} /{:>6.3}{mark}",
                fmt_psnr(c.scores.psnr),
                c.scores.mae
            );
        }
        s.push('\n');
    }
    s.push_str("(* best PSNR in the row)\n\n");
    let _ = writeln!(
        s,
        "low-frequency residual (RMS of the 0-255 error after a {b}x{b} box blur; lower is better)",
        b = crate::eval::metrics::LOWFREQ_BOX
    );
    header(&mut s, width, &names, 10);
    for r in rows {
        s.push_str(&row_label(r, width));
        for c in &r.cells {
            let _ = write!(s, "  {:>10.3}", c.scores.lowfreq);
        }
        s.push('\n');
    }
    s.push_str("\nseconds per frame\n");
    header(&mut s, width, &names[1..], 10);
    for r in rows {
        s.push_str(&row_label(r, width));
        for c in r.cells.iter().skip(1) {
            let _ = write!(s, "  {:>10.3}", c.seconds);
        }
        s.push('\n');
    }
    s.push_str("\nparameters\n");
    for r in rows {
        let _ = writeln!(s, "{}:", name_of(&r.input));
        if !r.passes.is_empty() {
            let _ = writeln!(s, "  passes     {}", super::passes::summary(&r.passes));
        }
        for c in r.cells.iter().skip(1) {
            let _ = writeln!(s, "  {:10} {}", c.method, c.params);
        }
    }
    s
}

fn json_num(v: f64) -> String {
    if v.is_finite() {
        format!("{v}")
    } else {
        "null".into()
    }
}

fn json(rows: &[Row]) -> String {
    let mut recs = Vec::new();
    for r in rows {
        for c in &r.cells {
            recs.push(format!(
                "  {{\"input\": {}, \"spp\": {}, \"method\": {}, \"params\": {}, \"mae\": {}, \"psnr\": {}, \"ssim\": {}, \"relmse\": {}, \"lowfreq\": {}, \"seconds\": {}, \"passes\": {}}}",
                json_str(&r.input.display().to_string()),
                r.spp.map_or("null".into(), |v| v.to_string()),
                json_str(&c.method),
                json_str(&c.params),
                json_num(c.scores.mae),
                json_num(c.scores.psnr),
                json_num(c.scores.ssim),
                c.scores.relmse.map_or("null".into(), json_num),
                json_num(c.scores.lowfreq),
                json_num(c.seconds),
                super::passes::json(if c.method == "awam" { &r.passes } else { &[] })
            ));
        }
    }
    format!("[\n{}\n]\n", recs.join(",\n"))
}

fn csv_field(v: &str) -> String {
    if v.contains([',', '"', '\n']) {
        format!("\"{}\"", v.replace('"', "\"\""))
    } else {
        v.to_string()
    }
}

fn csv(rows: &[Row]) -> String {
    let mut s = String::from("input,spp,method,params,mae,psnr,ssim,relmse,lowfreq,seconds\n");
    for r in rows {
        for c in &r.cells {
            let _ = writeln!(
                s,
                "{},{},{},{},{},{},{},{},{},{}",
                csv_field(&r.input.display().to_string()),
                r.spp.map_or(String::new(), |v| v.to_string()),
                c.method,
                csv_field(&c.params),
                c.scores.mae,
                c.scores.psnr,
                c.scores.ssim,
                c.scores.relmse.map_or(String::new(), |v| v.to_string()),
                c.scores.lowfreq,
                c.seconds
            );
        }
    }
    s
}
