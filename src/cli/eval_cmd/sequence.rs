//! `awam eval --temporal N`: a sequence's frames scored one by one and as a sequence
//! (flicker), for the noisy frames, awam frame by frame and awam with `--temporal N`.

use super::super::args::EvalArgs;
use super::super::batch::{self, Item};
use super::super::exit::usage;
use super::super::json::json_str;
use super::super::passes::read_frame;
use super::super::resources::build_pool;
use super::json_num;
use crate::eval::metrics::{flicker, judged, score, Storage};
use crate::io;
use crate::{Frame, Image, Preset};
use anyhow::Context;
use std::fmt::Write as _;
use std::process::ExitCode;

/// One way of making the frames, and its scores.
struct Row {
    name: String,
    psnr: Vec<f64>,
    flicker: f64,
}

/// A frame of the sequence as read, with its reference.
struct Read {
    item: Item,
    decoded: io::Decoded,
    passes: io::Passes,
    reference: io::Decoded,
}

fn row(name: String, frames: &[(Image, Storage)], read: &[Read]) -> anyhow::Result<Row> {
    let mut psnr = Vec::new();
    for ((image, storage), r) in frames.iter().zip(read) {
        let s = score(
            image,
            *storage,
            &r.reference.image,
            Storage::of(&r.reference.source),
        )
        .with_context(|| format!("can't score {}", r.item.input.display()))?;
        psnr.push(s.psnr);
    }
    let planes: Vec<Vec<Vec<f64>>> = frames.iter().map(|(i, s)| judged(i, *s)).collect();
    Ok(Row {
        name,
        psnr,
        flicker: flicker(&planes),
    })
}

pub(super) fn run(args: &EvalArgs, n: usize) -> anyhow::Result<ExitCode> {
    let params = args.awam.params()?;
    if params.preset != Preset::Default {
        return Err(usage("--temporal needs the default preset"));
    }
    args.passes.check(true)?;
    build_pool(args.threads)?;
    let items = batch::expand(&args.inputs, None).map_err(|e| usage(e.to_string()))?;
    if items.len() < 2 {
        return Err(usage(
            "--temporal scores a sequence: give at least two frames",
        ));
    }
    let limits = args.limits.limits();
    let layer = args.passes.layer.as_deref();
    let reference = args.reference.to_str().ok_or_else(|| {
        usage(format!(
            "--reference {}: not a UTF-8 name",
            args.reference.display()
        ))
    })?;
    let mut read = Vec::new();
    for item in items {
        let input = &item.input;
        // only the beauty and the passes are decoded (no file is written)
        let spec = args.passes.spec(&item, true)?;
        let (decoded, passes) = read_frame(input, &limits, layer, Some(&spec))?;
        let ref_path = batch::pass_file_for(&item, reference, "--reference")
            .map_err(|e| usage(e.to_string()))?;
        let reference = io::read_for(&ref_path, &limits, layer, &io::PassSpec::NONE)
            .with_context(|| format!("can't read {}", ref_path.display()))?;
        read.push(Read {
            item,
            decoded,
            passes,
            reference,
        });
    }
    let storage = |r: &Read| Storage::of(&r.decoded.source);
    let noisy: Vec<(Image, Storage)> = read
        .iter()
        .map(|r| (r.decoded.image.clone(), storage(r)))
        .collect();
    let mut alone = Vec::new();
    let mut prepared = Vec::new();
    for r in &read {
        let frame = Frame::prepare(&r.decoded.image, &r.passes.guides, &params)
            .with_context(|| format!("can't denoise {}", r.item.input.display()))?;
        // a frame with no neighbour is denoise_guided's result, bit for bit
        let out = crate::denoise_temporal(&r.decoded.image, &[Some(&frame)], 0, &params)?;
        alone.push((out.image, storage(r)));
        prepared.push(frame);
    }
    let mut temporal = Vec::new();
    for (i, r) in read.iter().enumerate() {
        let frames: Vec<Option<&Frame>> = (0..=2 * n)
            .map(|place| (i + place).checked_sub(n).and_then(|j| prepared.get(j)))
            .collect();
        let out = crate::denoise_temporal(&r.decoded.image, &frames, n, &params)?;
        temporal.push((out.image, storage(r)));
    }
    let rows = [
        row("noisy".into(), &noisy, &read)?,
        row("awam".into(), &alone, &read)?,
        row(format!("awam --temporal {n}"), &temporal, &read)?,
    ];
    let text = if args.json {
        json(&rows)
    } else {
        table(&rows, read.len())
    };
    print!("{text}");
    Ok(ExitCode::SUCCESS)
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn min(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::INFINITY, f64::min)
}

fn table(rows: &[Row], frames: usize) -> String {
    let mut s = format!("{frames} frames; PSNR in dB, flicker as 8-bit sRGB RMS\n");
    let w = rows.iter().map(|r| r.name.len()).max().unwrap_or(0);
    let _ = writeln!(s, "{:w$}  mean PSNR  lowest PSNR  flicker", "");
    for r in rows {
        let _ = writeln!(
            s,
            "{:w$}  {:9.2}  {:11.2}  {:7.2}",
            r.name,
            mean(&r.psnr),
            min(&r.psnr),
            r.flicker
        );
    }
    s
}

fn json(rows: &[Row]) -> String {
    let items: Vec<String> = rows
        .iter()
        .map(|r| {
            let psnr: Vec<String> = r.psnr.iter().map(|&v| json_num(v)).collect();
            format!(
                "{{\"method\": {}, \"psnr\": [{}], \"mean_psnr\": {}, \"flicker\": {}}}",
                json_str(&r.name),
                psnr.join(", "),
                json_num(mean(&r.psnr)),
                json_num(r.flicker)
            )
        })
        .collect();
    format!("[{}]\n", items.join(", "))
}
