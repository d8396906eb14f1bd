//! `awam denoise`: one frame or a whole batch. Frames are expanded by [`crate::batch`],
//! checked before any is read, and processed in parallel when they are small (several
//! frames at once, each row-parallel) or one after another when they are large, all on one
//! thread pool of `--threads` threads. A frame that fails is reported and the batch goes
//! on; the exit code says whether any failed.

use crate::batch::{self, Item};
use crate::cli::{build_pool, check_format, json_str, same_file, usage, DenoiseArgs};
use crate::io::{self, Format};
use crate::method::Method;
use anyhow::Context;
use rayon::prelude::*;
use std::collections::HashSet;
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Mutex;
use std::time::Instant;

/// Frames at least this large are processed one at a time (each row-parallel).
const LARGE_FRAME: usize = 2_000_000;

/// One frame's job.
struct Job {
    item: Item,
    output: PathBuf,
    /// The output's folder may be created (it came from --out-dir or a template).
    create_dir: bool,
    mask: Option<PathBuf>,
    firefly_mask: Option<PathBuf>,
}

/// How a frame ended.
enum Status {
    Done {
        report: crate::Report,
        layout: String,
        seconds: f64,
    },
    Skipped,
    Failed(String),
}

fn templated(value: &str, many: bool) -> bool {
    many || value.contains('{')
}

fn plan(args: &DenoiseArgs) -> anyhow::Result<Vec<Job>> {
    let frames = args
        .frames
        .as_deref()
        .map(batch::parse_frames)
        .transpose()
        .map_err(|e| usage(e.to_string()))?;
    let items = batch::expand(&args.inputs, frames.as_deref()).map_err(|e| usage(e.to_string()))?;
    let many = items.len() > 1;
    if let Some(o) = &args.output {
        if many && !o.contains('{') {
            return Err(usage(format!(
                "{} inputs but one --output file: give --out-dir DIR or a template such as --output '{{dir}}/{{stem}}_dn.{{ext}}'",
                items.len()
            )));
        }
    } else if args.out_dir.is_none() && !args.in_place {
        return Err(usage(
            "give -o FILE, --out-dir DIR, an --output template, or --in-place",
        ));
    }
    for (flag, value) in [
        ("--mask", &args.mask),
        ("--firefly-mask", &args.firefly_mask),
    ] {
        if let Some(v) = value {
            if many && !v.contains('{') {
                return Err(usage(format!(
                    "{flag} with {} inputs needs a template such as '{{stem}}_mask.png'",
                    items.len()
                )));
            }
        }
    }
    if args.in_place && args.skip_existing {
        return Err(usage(
            "--skip-existing with --in-place would skip every frame",
        ));
    }
    let out_dir = args.out_dir.as_deref();
    let create_dir =
        out_dir.is_some() || args.output.as_deref().is_some_and(|o| templated(o, many));
    let mut jobs = Vec::with_capacity(items.len());
    let mut seen = HashSet::new();
    for item in items {
        check_format(&item.input)?;
        let output = match (&args.output, out_dir) {
            (Some(o), _) if templated(o, many) => {
                batch::output_for(&item, Some(o), out_dir).map_err(|e| usage(e.to_string()))?
            }
            (Some(o), Some(d)) => d.join(o),
            (Some(o), None) => PathBuf::from(o),
            (None, Some(_)) => {
                batch::output_for(&item, None, out_dir).map_err(|e| usage(e.to_string()))?
            }
            (None, None) => item.input.clone(),
        };
        check_format(&output)?;
        if same_file(&item.input, &output) && !args.in_place {
            return Err(usage(format!(
                "{} would overwrite its input: pass --in-place to allow it",
                output.display()
            )));
        }
        let mask_path = |v: &Option<String>| -> anyhow::Result<Option<PathBuf>> {
            let Some(v) = v else { return Ok(None) };
            let p = if v.contains('{') {
                batch::output_for(&item, Some(v), out_dir).map_err(|e| usage(e.to_string()))?
            } else {
                PathBuf::from(v)
            };
            if check_format(&p)? != Format::Png {
                return Err(usage(format!(
                    "{}: masks are written as PNG, use a .png name",
                    p.display()
                )));
            }
            if same_file(&p, &item.input) || same_file(&p, &output) {
                return Err(usage(format!(
                    "{}: a mask can't be written over the input or the output",
                    p.display()
                )));
            }
            Ok(Some(p))
        };
        let (mask, firefly_mask) = (mask_path(&args.mask)?, mask_path(&args.firefly_mask)?);
        for p in std::iter::once(&output)
            .chain(mask.iter())
            .chain(firefly_mask.iter())
        {
            if !seen.insert(p.clone()) {
                return Err(usage(format!(
                    "two frames would write {}: make the output names differ",
                    p.display()
                )));
            }
        }
        jobs.push(Job {
            item,
            output,
            create_dir,
            mask,
            firefly_mask,
        });
    }
    Ok(jobs)
}

fn run_job(job: &Job, method: &Method, args: &DenoiseArgs) -> Status {
    if args.skip_existing && job.output.exists() {
        return Status::Skipped;
    }
    let start = Instant::now();
    let result = (|| -> anyhow::Result<(crate::Report, String)> {
        let input = &job.item.input;
        let mut decoded = io::read(input, args.max_pixels)
            .with_context(|| format!("can't read {}", input.display()))?;
        let result = match method {
            Method::Awam(params) => crate::denoise(&decoded.image, params)?,
            baseline => {
                let image = baseline.apply(&decoded.image)?;
                let report = crate::Report {
                    width: image.width,
                    height: image.height,
                    ..Default::default()
                };
                crate::Denoised {
                    image,
                    noisy_mask: Vec::new(),
                    firefly_mask: Vec::new(),
                    report,
                }
            }
        };
        if job.create_dir {
            for p in std::iter::once(&job.output)
                .chain(job.mask.iter())
                .chain(job.firefly_mask.iter())
            {
                if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
                    std::fs::create_dir_all(dir)
                        .with_context(|| format!("can't create {}", dir.display()))?;
                }
            }
        }
        io::write(&job.output, &result.image, Some(&mut decoded.source))
            .with_context(|| format!("can't write {}", job.output.display()))?;
        let (w, h) = (result.image.width, result.image.height);
        for (path, mask) in [
            (&job.mask, &result.noisy_mask),
            (&job.firefly_mask, &result.firefly_mask),
        ] {
            if let Some(p) = path {
                io::write_mask(p, w, h, mask)
                    .with_context(|| format!("can't write {}", p.display()))?;
            }
        }
        Ok((result.report, decoded.image.layout_name()))
    })();
    match result {
        Ok((report, layout)) => Status::Done {
            report,
            layout,
            seconds: start.elapsed().as_secs_f64(),
        },
        Err(e) => Status::Failed(format!("{e:#}")),
    }
}

/// The JSON record of one frame.
fn record(job: &Job, status: &Status) -> String {
    let (kind, error) = match status {
        Status::Done { .. } => ("done", "null".to_string()),
        Status::Skipped => ("skipped", "null".to_string()),
        Status::Failed(e) => ("failed", json_str(e)),
    };
    let (w, h, noisy, ff, nf, neg, secs) = match status {
        Status::Done {
            report: r, seconds, ..
        } => (
            r.width.to_string(),
            r.height.to_string(),
            format!("{:.4}", r.noisy_percent()),
            r.firefly_pixels.to_string(),
            r.non_finite.to_string(),
            r.negative.to_string(),
            format!("{seconds:.4}"),
        ),
        _ => (
            "null".into(),
            "null".into(),
            "null".into(),
            "null".into(),
            "null".into(),
            "null".into(),
            "null".into(),
        ),
    };
    format!(
        "{{\"input\": {}, \"output\": {}, \"width\": {w}, \"height\": {h}, \"noisy_percent\": {noisy}, \"fireflies\": {ff}, \"non_finite\": {nf}, \"negative\": {neg}, \"seconds\": {secs}, \"status\": \"{kind}\", \"error\": {error}}}",
        json_str(&job.item.input.display().to_string()),
        json_str(&job.output.display().to_string())
    )
}

/// The human line of one frame (the summary line of a single-frame run).
fn line(job: &Job, status: &Status, method: &Method) -> String {
    let (input, output) = (job.item.input.display(), job.output.display());
    match status {
        Status::Done { report: r, layout, seconds } if method.name() == "awam" => format!(
            "awam: {input} -> {output}: {}x{} {layout}, noisy {:.1}% ({} px), fireflies {}, non-finite {}, negative {}, {seconds:.2} s",
            r.width,
            r.height,
            r.noisy_percent(),
            r.noisy_pixels,
            r.firefly_pixels,
            r.non_finite,
            r.negative
        ),
        Status::Done { report: r, layout, seconds } => {
            format!("awam: {input} -> {output}: {}x{} {layout}, {} ({}), {seconds:.2} s", r.width, r.height, method.name(), method.describe())
        }
        Status::Skipped => format!("awam: {input}: skipped, {output} exists"),
        Status::Failed(e) => format!("awam: error: {e}"),
    }
}

/// Output of progress and records, from whichever thread finishes a frame.
struct Reporter {
    bar: Option<indicatif::ProgressBar>,
    json: bool,
    quiet: bool,
    lock: Mutex<()>,
}

impl Reporter {
    fn frame(&self, job: &Job, status: &Status, method: &Method) {
        let _guard = self.lock.lock().unwrap_or_else(|e| e.into_inner());
        if self.json {
            let mut out = std::io::stdout().lock();
            let _ = writeln!(out, "{}", record(job, status));
            let _ = out.flush();
        }
        let failed = matches!(status, Status::Failed(_));
        let show = failed || (!self.quiet && !self.json);
        match &self.bar {
            Some(bar) => {
                if failed {
                    bar.println(line(job, status, method));
                }
                bar.inc(1);
            }
            None if show => eprintln!("{}", line(job, status, method)),
            None => {}
        }
    }
}

pub fn denoise(args: &DenoiseArgs) -> anyhow::Result<ExitCode> {
    // Everything about the call is checked before any frame is read.
    let method = args.method()?;
    if method.name() != "awam" && (args.mask.is_some() || args.firefly_mask.is_some()) {
        return Err(usage("--mask and --firefly-mask need --method awam"));
    }
    let jobs = plan(args)?;
    build_pool(args.threads)?;
    let start = Instant::now();

    if jobs.len() == 1 {
        // One frame: its error is the command's error (exit 1), its line the summary.
        let status = run_job(&jobs[0], &method, args);
        return match status {
            Status::Failed(e) => {
                if args.json {
                    println!("{}", record(&jobs[0], &Status::Failed(e.clone())));
                }
                Err(anyhow::anyhow!(e))
            }
            s => {
                if args.json {
                    println!("{}", record(&jobs[0], &s));
                } else if !args.quiet {
                    eprintln!("{}", line(&jobs[0], &s, &method));
                }
                Ok(ExitCode::SUCCESS)
            }
        };
    }

    let bar = (!args.quiet && !args.json && std::io::stderr().is_terminal()).then(|| {
        let b = indicatif::ProgressBar::new(jobs.len() as u64);
        if let Ok(style) = indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} frames, {elapsed} elapsed, {eta} left",
        ) {
            b.set_style(style);
        }
        b
    });
    let reporter = Reporter {
        bar,
        json: args.json,
        quiet: args.quiet,
        lock: Mutex::new(()),
    };
    // Small frames several at a time; large ones one after another, each row-parallel.
    let large = jobs
        .iter()
        .find_map(|j| io::dimensions(&j.item.input).ok())
        .is_some_and(|(w, h)| w * h >= LARGE_FRAME);
    let work = |job: &Job| {
        let status = run_job(job, &method, args);
        reporter.frame(job, &status, &method);
        status
    };
    let statuses: Vec<Status> = if large {
        jobs.iter().map(work).collect()
    } else {
        jobs.par_iter().map(work).collect()
    };
    if let Some(b) = &reporter.bar {
        b.finish_and_clear();
    }
    let done = statuses
        .iter()
        .filter(|s| matches!(s, Status::Done { .. }))
        .count();
    let skipped = statuses
        .iter()
        .filter(|s| matches!(s, Status::Skipped))
        .count();
    let failed: Vec<&Job> = jobs
        .iter()
        .zip(&statuses)
        .filter(|(_, s)| matches!(s, Status::Failed(_)))
        .map(|(j, _)| j)
        .collect();
    if !args.quiet || !failed.is_empty() {
        let mut summary = format!(
            "awam: {} frames: {done} done, {skipped} skipped, {} failed, {:.2} s",
            jobs.len(),
            failed.len(),
            start.elapsed().as_secs_f64()
        );
        if !failed.is_empty() {
            let names: Vec<String> = failed
                .iter()
                .take(5)
                .map(|j| j.item.input.display().to_string())
                .collect();
            summary.push_str(&format!(
                " (failed: {}{})",
                names.join(", "),
                if failed.len() > 5 { ", …" } else { "" }
            ));
        }
        eprintln!("{summary}");
    }
    Ok(if failed.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
