//! `awam denoise`: one frame or a whole batch. Frames are expanded by [`super::batch`],
//! checked before any is read, and processed in parallel when they are small (several
//! frames at once, each row-parallel) or one after another when they are large, all on one
//! thread pool of `--threads` threads. A frame that fails is reported and the batch goes
//! on; the exit code says whether any failed.

use super::args::DenoiseArgs;
use super::batch::{self, Item};
use super::exit::usage;
use super::files::{check_format, FileId};
use super::json::json_str;
use super::passes::read_frame;
use super::resources::build_pool;
use crate::io::{self, Format};
use crate::method::Method;
use anyhow::Context;
use std::collections::HashMap;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::Instant;

mod temporal;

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
        report: crate::Summary,
        layout: String,
        seconds: f64,
        /// The memory the frame was estimated to need, in bytes.
        memory: u64,
        /// What the user should know about how the output was written.
        notes: Vec<String>,
        /// The render passes read, and where from.
        passes: Vec<io::PassUse>,
    },
    Skipped,
    Failed(String),
    /// Ended by a stop signal before its output was written (its partial files removed).
    Stopped(String),
    /// Its output was complete when a stop signal came, before its result was recorded: done,
    /// with this note in place of the numbers.
    Written(String),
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
    if let Some(d) = out_dir.filter(|d| d.exists() && !d.is_dir()) {
        return Err(usage(format!(
            "--out-dir {} is a file, not a folder",
            d.display()
        )));
    }
    let create_dir =
        out_dir.is_some() || args.output.as_deref().is_some_and(|o| templated(o, many));
    // Every output is checked against every input, not only its own, and outputs against
    // each other, by what the paths refer to (symlinks, `..` and hard links resolved).
    let inputs: HashMap<FileId, usize> = items
        .iter()
        .enumerate()
        .map(|(i, item)| (FileId::of(&item.input), i))
        .collect();
    let mut jobs = Vec::with_capacity(items.len());
    let mut written: HashMap<FileId, PathBuf> = HashMap::new();
    for (index, item) in items.into_iter().enumerate() {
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
        check_output_name(&output)?;
        check_format(&output)?;
        let mask_path = |v: &Option<String>| -> anyhow::Result<Option<PathBuf>> {
            let Some(v) = v else { return Ok(None) };
            let p = if v.contains('{') {
                batch::output_for(&item, Some(v), out_dir).map_err(|e| usage(e.to_string()))?
            } else {
                PathBuf::from(v)
            };
            check_output_name(&p)?;
            if check_format(&p)? != Format::Png {
                return Err(usage(format!(
                    "{}: masks are written as PNG, use a .png name",
                    p.display()
                )));
            }
            Ok(Some(p))
        };
        let (mask, firefly_mask) = (mask_path(&args.mask)?, mask_path(&args.firefly_mask)?);
        for (what, p) in std::iter::once(("output", &output))
            .chain(mask.iter().map(|m| ("mask", m)))
            .chain(firefly_mask.iter().map(|m| ("mask", m)))
        {
            let id = FileId::of(p);
            match inputs.get(&id) {
                Some(&i) if i == index && what == "output" && args.in_place => {}
                Some(&i) if i == index && what == "output" => {
                    return Err(usage(format!(
                        "{} would overwrite its input: pass --in-place to allow it",
                        p.display()
                    )));
                }
                Some(&i) if i == index => {
                    return Err(usage(format!(
                        "{}: a mask can't be written over its input",
                        p.display()
                    )));
                }
                Some(_) => {
                    return Err(usage(format!(
                        "the {what} {} of {} is another input of this batch: make the output names differ",
                        p.display(),
                        item.input.display()
                    )));
                }
                None => {}
            }
            if let Some(first) = written.insert(id, p.clone()) {
                return Err(usage(if first == *p {
                    format!(
                        "two frames would write {}: make the output names differ",
                        p.display()
                    )
                } else {
                    format!(
                        "two frames would write the same file, as {} and as {}: make the output names differ",
                        first.display(),
                        p.display()
                    )
                }));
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

/// Refuses output names that can only name a folder (`-o out/`, `-o .`) or an existing
/// folder, before anything is read.
fn check_output_name(path: &Path) -> anyhow::Result<()> {
    let text = path.as_os_str().as_encoded_bytes();
    if text.ends_with(b"/") || path.file_name().is_none() {
        return Err(usage(format!(
            "{} names a folder: give a file name, or use --out-dir for a folder",
            path.display()
        )));
    }
    if path.is_dir() {
        return Err(usage(format!(
            "{} is a folder: give a file name, or use --out-dir for a folder",
            path.display()
        )));
    }
    Ok(())
}

/// True when a frame's output and masks all exist and decode completely: what a frame
/// that an earlier run finished leaves. A missing, empty, truncated or foreign file (or a
/// folder) in any of those places means the frame is done again.
fn finished(job: &Job, limits: &io::Limits, layer: Option<&str>) -> bool {
    // the output's beauty is where --layer put it (a PNG output has only the one)
    let layer = layer.filter(|_| matches!(Format::from_path(&job.output), Ok(Format::Exr)));
    // every block is decompressed (and so checked) even where only the beauty is decoded
    let image =
        |p: &Path| p.is_file() && io::read_for(p, limits, layer, &io::PassSpec::NONE).is_ok();
    let mask = |p: &PathBuf| p.is_file() && io::read_with(p, limits).is_ok();
    image(&job.output) && job.mask.iter().chain(job.firefly_mask.iter()).all(mask)
}

/// Memory a frame's filtering takes besides what reading it leaves, in float planes per
/// colour channel: the filter's working planes and the output (alpha passes through, one
/// plane in the output). Chosen from the peak RSS of whole runs (README, Guarantees), where
/// the estimate is the largest of reading, filtering and writing: on a 4096x4096 float RGB
/// frame (beauty 0.20 GB) AWAM-MC holds at most about three planes a channel at any moment
/// (docs/algorithm.md 3.7; a fourth covers their borders and a band's halo), peaking at
/// 0.58 GB (default preset) and 0.53 GB (paper) against estimates of 0.87 and 1.07 GB (the
/// default preset's without the input's colour planes, [`frame_need`]). The baselines hold
/// up to four (the 0-255 values they filter, a bordered copy, the output's rows and
/// planes), and a fifth covers the bordered copy's margin at large radii and the
/// allocator's: the bilateral filter peaks at 1.01 GB, the median and Gaussian at 0.81 GB,
/// against 1.27 GB (non-local means 0.13 GB on a 1920x1080 frame against 0.19 GB).
fn working_planes(method: &Method) -> u64 {
    match method {
        Method::Awam(_) => 4,
        _ => 5,
    }
}

/// Whether `method` uses render passes: the default preset only.
fn uses_passes(method: &Method) -> bool {
    matches!(method, Method::Awam(p) if p.preset == crate::Preset::Default)
}

/// Float planes the render passes may take beside the beauty while the frame is filtered:
/// the feature planes of albedo and normal (3 each) and the filtered albedo (3). The
/// passes as read go once the feature planes are made, and the wide pass (with an albedo,
/// docs/algorithm.md 4.4) frees the feature planes and the working values for its own
/// bordered copies of them, so it holds no more. Depth is read only to be reported, and
/// its plane let go on reading. Measured (2026-12-25), the whole-frame estimate with
/// passes is 1.35–1.65 times the peak RSS (room renders from 960×540 to 3840×2880, and
/// `--temporal 2` at 1920×1080).
const PASS_PLANES: u64 = 9;
/// Float planes a motion pass takes (read with --temporal only): 4 as read, and 2 of the
/// displacement (whole pixels) of each neighbour moved along them.
const MOTION_PLANES: u64 = 6;

/// What a frame needs at its peak, and how it is filtered to stay within the memory limit.
struct Need {
    bytes: u64,
    pixels: u64,
    /// `Some(rows)`: the frame is filtered in bands of that many rows
    /// ([`crate::denoise_in_bands`]), its working planes being too large whole.
    band_rows: Option<usize>,
}

/// What a frame needs at its peak: the largest of what reading, filtering and writing it
/// hold, and a fixed allowance for the program itself. When that is more than
/// `max_memory`, AWAM-MC (either preset) filters it in the tallest bands of rows that fit.
fn frame_need(
    job: &Job,
    method: &Method,
    args: &DenoiseArgs,
    max_memory: u64,
) -> anyhow::Result<Need> {
    // read as `load` reads it (a spec the flags can't make fails there, with the reason)
    let layer = args.passes.layer.as_deref();
    let fp = match (
        uses_passes(method),
        args.passes.spec(&job.item, args.temporal > 0),
    ) {
        (false, _) => io::footprint_for(&job.item.input, layer, &io::PassSpec::NONE),
        (true, Ok(spec)) => io::footprint_for(&job.item.input, layer, &spec),
        (true, Err(_)) => io::footprint_layer(&job.item.input, layer),
    }
    .with_context(|| format!("can't read {}", job.item.input.display()))?;
    let pixels = fp.width as u64 * fp.height as u64;
    let planes = fp.color_channels as u64 + u64::from(fp.has_alpha);
    let passes = uses_passes(method) && args.passes.may_read() && may_hold_passes(job, args);
    let pass_planes = if passes {
        PASS_PLANES + if args.temporal > 0 { MOTION_PLANES } else { 0 }
    } else {
        0
    };
    // per pixel: the working planes of each colour channel, alpha's copy in the output
    // (it passes through every method), the passes', and the two masks
    let per_pixel = (4
        * (fp.color_channels as u64 * working_planes(method) + u64::from(fp.has_alpha)))
    .saturating_add(4 * pass_planes)
    .saturating_add(2);
    let beauty = pixels.saturating_mul(4 * planes);
    // A whole frame's phases follow one another, so its need is the largest of them, not
    // their sum: reading (every channel it decodes as stored, the compressed blocks kept,
    // the beauty as floats, and the passes' planes as they are copied out), filtering
    // (what reading leaves once the decoded channels other than the beauty's are let go
    // for those blocks, the working planes with the output, the passes, and masks) and
    // writing (what reading leaves, the output, the passes and masks, and the blocks in
    // flight). What reading leaves counts the input's beauty also where the filter lets it
    // go, and writing the passes, which are freed before it.
    let reading = fp
        .decoded_bytes
        .saturating_sub(fp.write_bytes)
        .saturating_add(if passes {
            // the passes' planes as they are copied out of the decoded file
            pixels.saturating_mul(4 * (READ_PASS_PLANES + if args.temporal > 0 { 4 } else { 0 }))
        } else {
            0
        });
    // the default preset lets the input's colour planes go as it makes its working planes,
    // before its peak; with render passes the planes made from them then join the
    // working ones, so the input counts there (measured, README "Memory and large frames")
    let let_go = if uses_passes(method) && !passes {
        pixels.saturating_mul(4 * fp.color_channels as u64)
    } else {
        0
    };
    let filtering = fp
        .released_bytes
        .saturating_sub(let_go)
        .saturating_add(pixels.saturating_mul(per_pixel));
    let writing = fp
        .released_bytes
        .saturating_add(beauty)
        .saturating_add(fp.write_bytes)
        .saturating_add(pixels.saturating_mul(4 * pass_planes + 2));
    let whole = reading
        .max(filtering)
        .max(writing)
        .saturating_add(PROGRAM_BYTES);
    let params = match method {
        Method::Awam(p) if whole > max_memory && args.temporal == 0 => p,
        _ => {
            return Ok(Need {
                bytes: whole,
                pixels,
                band_rows: None,
            })
        }
    };
    // In bands: what reading holds (the input's float planes then take the output, band by
    // band), masks, render passes (and with them the noise levels), and either one band's
    // working planes with its halo or what writing takes
    let width = fp.width as u64;
    let frame_wide = 2u64.saturating_add(if passes {
        4 * (BANDED_PASS_PLANES + 1)
    } else {
        0
    });
    let fixed = fp
        .released_bytes
        .saturating_add(PROGRAM_BYTES)
        .saturating_add(pixels.saturating_mul(frame_wide));
    // a band's rows also come as a copy of the input's and go as the band's own result (a
    // float plane per channel each), and one plane per channel more than [`working_planes`]
    // covers the working planes' borders, the halo's share of them and the allocator's
    // (measured: 7680x4320 RGB, 38 bytes a pixel at the whole frame's peak, everything
    // included); two more hold the own rows of the bands waiting to be written over the
    // input, fewer than the band's and its halo's rows twice
    let per_row = width
        .saturating_mul(per_pixel.saturating_add(20 * planes))
        .max(1);
    let halo = 2 * crate::band_halo(params) as u64;
    let writing = fp.write_bytes;
    let banded =
        |rows: u64| fixed.saturating_add(writing.max((rows + halo).saturating_mul(per_row)));
    // bands as tall as fit in all but a 32nd of the limit: the allocator's own share
    let room = (max_memory - max_memory / 32).saturating_sub(fixed) / per_row;
    let rows = room.saturating_sub(halo).clamp(1, fp.height.max(1) as u64);
    Ok(Need {
        bytes: banded(rows).max(reading.saturating_add(PROGRAM_BYTES)),
        pixels,
        band_rows: Some(rows as usize),
    })
}

/// Whether the frame of `job` may come with render passes: some are named by the flags,
/// or its header has a group `--aux auto` would read (motion vectors only with
/// `--temporal`). A header that can't be read says yes: the reading then fails with the
/// reason.
fn may_hold_passes(job: &Job, args: &DenoiseArgs) -> bool {
    if !args.passes.explicit().is_empty() {
        return true;
    }
    io::info(&job.item.input, args.passes.layer.as_deref()).map_or(true, |info| {
        info.passes
            .iter()
            .any(|(kind, _)| *kind != io::PassKind::Motion || args.temporal > 0)
    })
}

/// Float planes of the render passes a frame in bands holds whole: albedo and normal as
/// read.
const BANDED_PASS_PLANES: u64 = 6;

/// Float planes of the render passes as they are read: albedo, normal and depth (motion
/// vectors, 4 more, with --temporal).
const READ_PASS_PLANES: u64 = 7;

/// Memory the program takes before any frame (code, thread stacks, buffers).
const PROGRAM_BYTES: u64 = 32 << 20;

/// The memory frames in flight may take: frames are started while what they need fits.
struct Budget {
    limit: u64,
    used: Mutex<u64>,
    freed: std::sync::Condvar,
}

impl Budget {
    /// Waits until `need` fits beside the frames in flight and takes it. A frame as large
    /// as [`LARGE_FRAME`] takes everything: it runs alone, row-parallel.
    fn acquire(&self, need: u64, large: bool) -> u64 {
        let grant = if large {
            self.limit
        } else {
            need.min(self.limit)
        };
        let mut used = self.used.lock().unwrap_or_else(|e| e.into_inner());
        while *used > 0 && *used + grant > self.limit {
            used = self.freed.wait(used).unwrap_or_else(|e| e.into_inner());
        }
        *used += grant;
        grant
    }

    fn release(&self, grant: u64) {
        let mut used = self.used.lock().unwrap_or_else(|e| e.into_inner());
        *used -= grant;
        self.freed.notify_all();
    }
}

/// A frame read for denoising: the decoded file, its render passes, and what the user
/// should know about how they were read.
struct Loaded {
    decoded: io::Decoded,
    passes: io::Passes,
    notes: Vec<String>,
}

/// Reads the frame of `item` and, for a method that uses them, its render passes.
fn load(
    item: &Item,
    method: &Method,
    args: &DenoiseArgs,
    limits: &io::Limits,
) -> anyhow::Result<Loaded> {
    let spec = if uses_passes(method) {
        Some(args.passes.spec(item, args.temporal > 0)?)
    } else {
        None
    };
    // the channels the filter does not change are held as the file's compressed blocks,
    // which they go back from, and only the beauty's and the passes' are decoded
    let layer = args.passes.layer.as_deref();
    let (decoded, passes) = read_frame(&item.input, limits, layer, spec.as_ref())?;
    let mut notes = Vec::new();
    let explicit = args.passes.explicit();
    if spec.is_none() && !explicit.is_empty() {
        notes.push(format!(
            "the paper preset uses no render passes: {} ignored",
            explicit.join(", ")
        ));
    }
    notes.extend(passes.notes.iter().cloned());
    // depth is read to be reported (`--json`); no filter reads its plane
    let mut passes = passes;
    passes.depth = None;
    Ok(Loaded {
        decoded,
        passes,
        notes,
    })
}

/// What a frame's run gives when it succeeds.
type Outcome = (crate::Summary, String, Vec<String>, Vec<io::PassUse>);

/// Writes `result`, the denoised frame of `loaded`, to `job`'s output (masks first).
fn deliver(job: &Job, loaded: &mut Loaded, result: crate::Denoised) -> anyhow::Result<Outcome> {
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
    // The masks first and the image last: an image on disk means its frame is complete
    // (what --skip-existing relies on), even when a run is stopped between the writes.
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
    let decoded = &mut loaded.decoded;
    io::write(&job.output, &result.image, Some(&mut decoded.source))
        .with_context(|| format!("can't write {}", job.output.display()))?;
    let mut notes = std::mem::take(&mut loaded.notes);
    notes.extend(
        io::lossless_substitutions(&decoded.source)
            .iter()
            .map(|s| s.to_string()),
    );
    // the beauty's channel group, when it is not the bare R, G, B
    let layout = match &decoded.source {
        io::Source::Exr(s) if !s.beauty_name().is_empty() => {
            format!("{} {}", s.beauty_name(), result.image.layout_name())
        }
        _ => result.image.layout_name(),
    };
    Ok((result.summary, layout, notes, loaded.passes.used.clone()))
}

/// The status of a frame from its outcome.
fn status_of(result: anyhow::Result<Outcome>, start: Instant, memory: u64) -> Status {
    match result {
        Ok((report, layout, notes, passes)) => Status::Done {
            report,
            layout,
            seconds: start.elapsed().as_secs_f64(),
            memory,
            notes,
            passes,
        },
        Err(e) => Status::Failed(format!("{e:#}")),
    }
}

fn run_job(
    job: &Job,
    method: &Method,
    args: &DenoiseArgs,
    limits: &io::Limits,
    need: &Need,
) -> Status {
    if args.skip_existing && finished(job, limits, args.passes.layer.as_deref()) {
        return Status::Skipped;
    }
    let start = Instant::now();
    // A frame in bands was checked against the limit from its header, reading and writing
    // included (the reader's own check counts the write beside the whole frame's planes)
    let banded = io::Limits {
        max_bytes: u64::MAX,
        ..*limits
    };
    let read_limits = if need.band_rows.is_some() {
        &banded
    } else {
        limits
    };
    let result = (|| -> anyhow::Result<Outcome> {
        let mut loaded = load(&job.item, method, args, read_limits)?;
        // AWAM-MC is given the input, which it frees once it has read it (whole) or takes
        // the result in (in bands): a frame less at the peak; the output's size stays
        let take = |decoded: &mut crate::Image| {
            let shell = crate::Image {
                width: decoded.width,
                height: decoded.height,
                color: Vec::new(),
                alpha: None,
                transfer: decoded.transfer,
            };
            std::mem::replace(decoded, shell)
        };
        let result = match (method, need.band_rows) {
            (Method::Awam(params), Some(rows)) if rows < loaded.decoded.image.height => {
                loaded.notes.push(format!(
                    "filtered in bands of {rows} rows to fit the memory limit (the same output, more time)"
                ));
                let image = take(&mut loaded.decoded.image);
                crate::denoise_in_bands_owned(image, &loaded.passes.guides, params, rows)?
            }
            (Method::Awam(params), _) => {
                let image = take(&mut loaded.decoded.image);
                // and the passes, which it frees once it has made its own planes from them
                let guides = std::mem::take(&mut loaded.passes.guides);
                crate::denoise_owned(image, guides, params)?
            }
            (baseline, _) => {
                let image = baseline.apply(&loaded.decoded.image)?;
                let report = crate::Summary {
                    width: image.width,
                    height: image.height,
                    ..Default::default()
                };
                crate::Denoised {
                    image,
                    noisy_mask: Vec::new(),
                    firefly_mask: Vec::new(),
                    summary: report,
                }
            }
        };
        // the input's planes and passes are not written (the file's own channels are):
        // freed before the output is converted for writing
        loaded.decoded.image.color = Vec::new();
        loaded.decoded.image.alpha = None;
        loaded.passes.guides = crate::Guides::NONE;
        deliver(job, &mut loaded, result)
    })();
    status_of(result, start, need.bytes)
}

/// Runs the batch's frames each on its own, several at a time as memory allows, into
/// `slots`.
fn spatial(
    jobs: &[Job],
    method: &Method,
    args: &DenoiseArgs,
    limits: &io::Limits,
    (max_memory, memory_source): (u64, &str),
    reporter: &Reporter,
    slots: &[Mutex<Option<Status>>],
) {
    // Frames start in order while what they need fits in the memory limit (small ones
    // several at a time, each large one alone); a frame that can never fit fails alone.
    // The dispatching thread is not one of the pool's, so waiting here holds up no frame.
    let budget = Budget {
        limit: max_memory,
        used: Mutex::new(0),
        freed: std::sync::Condvar::new(),
    };
    rayon::in_place_scope(|scope| {
        for (index, (job, slot)) in jobs.iter().zip(slots).enumerate() {
            let need = frame_need(job, method, args, max_memory).and_then(|need| {
                if need.bytes > max_memory {
                    let how = if need.band_rows.is_some() { ", even in bands of one row" } else { "" };
                    Err(anyhow::anyhow!(
                        "can't denoise {}: it needs about {} of memory{how}, more than {} ({memory_source}; set --max-memory to change it)",
                        job.item.input.display(),
                        crate::error::human_bytes(need.bytes),
                        crate::error::human_bytes(max_memory)
                    ))
                } else {
                    Ok(need)
                }
            });
            let need = match need {
                Ok(n) => n,
                Err(e) => {
                    // a skipped frame is not read, so it needs no memory
                    let status = if args.skip_existing
                        && finished(job, limits, args.passes.layer.as_deref())
                    {
                        Status::Skipped
                    } else {
                        Status::Failed(format!("{e:#}"))
                    };
                    reporter.frame(index, job, &status, method);
                    *slot.lock().unwrap_or_else(|e| e.into_inner()) = Some(status);
                    continue;
                }
            };
            // a frame in bands runs alone: its bands are as tall as the whole limit allows
            let alone = need.pixels >= LARGE_FRAME as u64 || need.band_rows.is_some();
            let grant = budget.acquire(need.bytes, alone);
            let (budget, reporter, method, limits) = (&budget, reporter, method, limits);
            scope.spawn(move |_| {
                reporter.start(index);
                let status = run_job(job, method, args, limits, &need);
                budget.release(grant);
                reporter.frame(index, job, &status, method);
                *slot.lock().unwrap_or_else(|e| e.into_inner()) = Some(status);
            });
        }
    });
}

/// The JSON record of one frame.
fn record(job: &Job, status: &Status) -> String {
    record_of(&job.item.input, &job.output, status)
}

/// The JSON record of the frame from `input` to `output`.
fn record_of(input: &Path, output: &Path, status: &Status) -> String {
    let (kind, error) = match status {
        Status::Done { .. } => ("done", "null".to_string()),
        Status::Skipped => ("skipped", "null".to_string()),
        Status::Failed(e) => ("failed", json_str(e)),
        Status::Stopped(e) => ("stopped", json_str(e)),
        Status::Written(_) => ("done", "null".to_string()),
    };
    let fields: [String; 12] = match status {
        Status::Done {
            report: r,
            seconds,
            memory,
            passes,
            ..
        } => [
            r.width.to_string(),
            r.height.to_string(),
            format!("{:.4}", r.noisy_percent()),
            r.firefly_pixels.to_string(),
            r.non_finite.to_string(),
            r.negative.to_string(),
            format!("{seconds:.4}"),
            memory.to_string(),
            super::passes::json(passes),
            r.albedo_clamped.to_string(),
            r.neighbour_frames.to_string(),
            r.motion_vectors.to_string(),
        ],
        _ => std::array::from_fn(|_| "null".to_string()),
    };
    let [w, h, noisy, ff, nf, neg, secs, memory, passes, clamped, neighbours, vectors] = fields;
    let notes = match status {
        Status::Done { notes, .. } => notes.iter().map(|n| json_str(n)).collect::<Vec<_>>(),
        Status::Written(note) => vec![json_str(note)],
        _ => Vec::new(),
    };
    let notes = format!("[{}]", notes.join(", "));
    format!(
        "{{\"input\": {}, \"output\": {}, \"width\": {w}, \"height\": {h}, \"noisy_percent\": {noisy}, \"fireflies\": {ff}, \"non_finite\": {nf}, \"negative\": {neg}, \"passes\": {passes}, \"albedo_clamped\": {clamped}, \"neighbour_frames\": {neighbours}, \"motion_vectors\": {vectors}, \"seconds\": {secs}, \"memory_estimate\": {memory}, \"notes\": {notes}, \"status\": \"{kind}\", \"error\": {error}}}",
        json_str(&input.display().to_string()),
        json_str(&output.display().to_string())
    )
}

/// The human line of one frame (the summary line of a single-frame run).
fn line(job: &Job, status: &Status, method: &Method) -> String {
    let (input, output) = (job.item.input.display(), job.output.display());
    let mut text = match status {
        Status::Done { report: r, layout, seconds, .. } if method.name() == "awam" => format!(
            "awam: {input} -> {output}: {}x{} {layout}, noisy {:.1}% ({} px), fireflies {}, non-finite {}, negative {}, {seconds:.2} s",
            r.width,
            r.height,
            r.noisy_percent(),
            r.noisy_pixels,
            r.firefly_pixels,
            r.non_finite,
            r.negative
        ),
        Status::Done { report: r, layout, seconds, .. } => {
            format!("awam: {input} -> {output}: {}x{} {layout}, {} ({}), {seconds:.2} s", r.width, r.height, method.name(), method.describe())
        }
        Status::Skipped => format!("awam: {input}: skipped, {output} is complete"),
        Status::Failed(e) => format!("awam: error: {e}"),
        Status::Stopped(e) => format!("awam: {input}: {e}"),
        Status::Written(note) => format!("awam: {input} -> {output}: done; {note}"),
    };
    if let Status::Done {
        notes,
        passes,
        report,
        ..
    } = status
    {
        if !passes.is_empty() {
            text.push_str(&format!("; {}", super::passes::summary(passes)));
        }
        if report.neighbour_frames > 0 {
            text.push_str(&format!(
                ", with {} neighbouring frames",
                report.neighbour_frames
            ));
            if report.motion_vectors > 0 {
                text.push_str(&format!(
                    " ({} along motion vectors)",
                    report.motion_vectors
                ));
            }
        }
        if report.albedo_clamped > 0 {
            text.push_str(&format!(
                ", albedo clamped to [0, 1] in {} samples",
                report.albedo_clamped
            ));
        }
        for n in notes {
            text.push_str(&format!("\nawam: note: {input}: {n}"));
        }
    }
    text
}

/// Where each frame of the batch is, for the report a stop signal makes.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Phase {
    Waiting,
    Running,
    Done,
    Skipped,
    Failed,
}

/// The frames' phases and what a stop signal prints about them. Records and phases change
/// under one lock, so a stop never reports a frame twice or leaves one out.
struct Progress {
    phases: Mutex<Vec<Phase>>,
    /// Input and output of each frame.
    names: Vec<(PathBuf, PathBuf)>,
    json: bool,
}

impl Progress {
    /// On a stop signal (the temporary files already removed, and no output can be
    /// renamed into place any more): the records and the line of [`stop_report`], printed.
    /// The lock of the phases is kept until the process exits, so that a frame finishing
    /// meanwhile prints nothing more.
    fn stopped(&self, why: &str) {
        let phases = self.phases.lock().unwrap_or_else(|e| e.into_inner());
        let (records, line) =
            stop_report(&phases, &self.names, self.json, why, io::atomic::committed);
        let mut out = std::io::stdout().lock();
        let _ = out.write_all(records.as_bytes());
        let _ = out.flush();
        eprintln!("{line}");
        std::mem::forget(phases);
    }
}

/// What a stop signal says about a batch in `phases`: a record for each frame that was
/// running (with `json`), and the line for standard error. A running frame whose output is
/// `committed` (renamed into place before the signal) was finished, only not yet recorded:
/// it is reported done, as a rerun with `--skip-existing` will find it.
fn stop_report(
    phases: &[Phase],
    names: &[(PathBuf, PathBuf)],
    json: bool,
    why: &str,
    committed: impl Fn(&Path) -> bool,
) -> (String, String) {
    let reason = format!("{why} before the frame was finished; its partial files were removed");
    let mut phases = phases.to_vec();
    let mut records = String::new();
    for (phase, (input, output)) in phases.iter_mut().zip(names) {
        if *phase != Phase::Running {
            continue;
        }
        let status = if committed(output) {
            *phase = Phase::Done;
            Status::Written(format!(
                "{why} after the output was written, before its numbers were recorded"
            ))
        } else {
            Status::Stopped(reason.clone())
        };
        if json {
            records.push_str(&record_of(input, output, &status));
            records.push('\n');
        }
    }
    let count = |p: Phase| phases.iter().filter(|&&q| q == p).count();
    let line = if phases.len() == 1 && phases[0] == Phase::Done {
        format!("awam: {why} after {} was written", names[0].1.display())
    } else if phases.len() == 1 {
        format!("awam: {why}; no partial file is left")
    } else {
        format!(
            "awam: {why}: {} frames: {} done, {} skipped, {} failed, {} stopped, {} not started; no partial file is left (rerun with --skip-existing to finish)",
            phases.len(),
            count(Phase::Done),
            count(Phase::Skipped),
            count(Phase::Failed),
            count(Phase::Running),
            count(Phase::Waiting)
        )
    };
    (records, line)
}

/// Output of progress and records, from whichever thread finishes a frame.
struct Reporter {
    bar: Option<indicatif::ProgressBar>,
    quiet: bool,
    /// A single frame's outcome is the command's: printed by the caller.
    single: bool,
    progress: Arc<Progress>,
}

impl Reporter {
    fn start(&self, index: usize) {
        self.progress
            .phases
            .lock()
            .unwrap_or_else(|e| e.into_inner())[index] = Phase::Running;
    }

    fn frame(&self, index: usize, job: &Job, status: &Status, method: &Method) {
        let mut phases = self
            .progress
            .phases
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        phases[index] = match status {
            Status::Done { .. } | Status::Written(_) => Phase::Done,
            Status::Skipped => Phase::Skipped,
            Status::Failed(_) | Status::Stopped(_) => Phase::Failed,
        };
        if self.single {
            return;
        }
        if self.progress.json {
            let mut out = std::io::stdout().lock();
            let _ = writeln!(out, "{}", record(job, status));
            let _ = out.flush();
        }
        let failed = matches!(status, Status::Failed(_));
        let show = failed || (!self.quiet && !self.progress.json);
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

pub(super) fn run(args: &DenoiseArgs) -> anyhow::Result<ExitCode> {
    // Everything about the call is checked before any frame is read.
    let method = args.method()?;
    if method.name() != "awam" && (args.mask.is_some() || args.firefly_mask.is_some()) {
        return Err(usage("--mask and --firefly-mask need --method awam"));
    }
    args.passes.check(args.temporal > 0)?;
    if method.name() != "awam" {
        if let Some(f) = args.passes.explicit().first() {
            return Err(usage(format!(
                "{f} applies to --method awam, not {}",
                method.name()
            )));
        }
    }
    let temporal_params = match (&method, args.temporal) {
        (_, 0) => None,
        (Method::Awam(p), _) if p.preset == crate::Preset::Default => Some(*p),
        _ => {
            return Err(usage(
                "--temporal needs --method awam with the default preset (the paper's method filters one image)",
            ))
        }
    };
    if temporal_params.is_some() && args.in_place {
        return Err(usage(
            "--temporal can't write over its inputs (--in-place): a later frame reads them as neighbours; give --out-dir or --output",
        ));
    }
    let jobs = plan(args)?;
    for job in &jobs {
        // pass files named by templates or frame patterns, checked before any frame is read
        args.passes.spec(&job.item, args.temporal > 0)?;
    }
    build_pool(args.threads)?;
    let (max_memory, memory_source) = match args.limits.max_memory {
        Some(m) => (m, "--max-memory"),
        None => (io::available_memory(), "the memory available"),
    };
    let limits = io::Limits {
        max_pixels: args.limits.max_pixels,
        max_bytes: max_memory,
    };
    let start = Instant::now();
    let single = jobs.len() == 1;

    let bar =
        (!single && !args.quiet && !args.json && std::io::stderr().is_terminal()).then(|| {
            let b = indicatif::ProgressBar::new(jobs.len() as u64);
            if let Ok(style) = indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} frames, {elapsed} elapsed, {eta} left",
            ) {
                b.set_style(style);
            }
            b
        });
    let progress = Arc::new(Progress {
        phases: Mutex::new(vec![Phase::Waiting; jobs.len()]),
        names: jobs
            .iter()
            .map(|j| (j.item.input.clone(), j.output.clone()))
            .collect(),
        json: args.json,
    });
    let on_stop = Arc::clone(&progress);
    super::signals::on_stop(move |why| on_stop.stopped(why));
    let reporter = Reporter {
        bar,
        quiet: args.quiet,
        single,
        progress,
    };
    let slots: Vec<Mutex<Option<Status>>> = jobs.iter().map(|_| Mutex::new(None)).collect();
    if let Some(params) = &temporal_params {
        let memory = (max_memory, memory_source);
        temporal::run(
            &jobs, &method, params, args, &limits, memory, &reporter, &slots,
        );
    } else {
        spatial(
            &jobs,
            &method,
            args,
            &limits,
            (max_memory, memory_source),
            &reporter,
            &slots,
        );
    }
    let statuses: Vec<Status> = slots
        .into_iter()
        .map(|s| {
            s.into_inner()
                .unwrap_or_else(|e| e.into_inner())
                .unwrap_or_else(|| Status::Failed("not run".into()))
        })
        .collect();
    if let Some(b) = &reporter.bar {
        b.finish_and_clear();
    }
    if single {
        // One frame: its error is the command's error (exit 1), its line the summary.
        let job = &jobs[0];
        if args.json {
            println!("{}", record(job, &statuses[0]));
        }
        return match &statuses[0] {
            Status::Failed(e) => Err(anyhow::anyhow!(e.clone())),
            s => {
                if !args.json && !args.quiet {
                    eprintln!("{}", line(job, s, &method));
                }
                Ok(ExitCode::SUCCESS)
            }
        };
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stop_reports_a_running_frame_whose_output_is_complete_as_done() {
        let names: Vec<(PathBuf, PathBuf)> = (1..=4)
            .map(|i| (format!("in.{i}.exr").into(), format!("out.{i}.exr").into()))
            .collect();
        let phases = [Phase::Done, Phase::Running, Phase::Running, Phase::Waiting];
        let committed = |p: &Path| p == Path::new("out.1.exr") || p == Path::new("out.2.exr");
        let (records, line) = stop_report(&phases, &names, true, "terminated (SIGTERM)", committed);
        let records: Vec<&str> = records.lines().collect();
        assert_eq!(records.len(), 2, "{records:?}");
        assert!(
            records[0].contains("\"output\": \"out.2.exr\""),
            "{}",
            records[0]
        );
        assert!(
            records[0].contains("\"status\": \"done\""),
            "{}",
            records[0]
        );
        assert!(
            records[0].contains("after the output was written"),
            "{}",
            records[0]
        );
        assert!(
            records[1].contains("\"output\": \"out.3.exr\""),
            "{}",
            records[1]
        );
        assert!(
            records[1].contains("\"status\": \"stopped\""),
            "{}",
            records[1]
        );
        assert!(
            line.contains("4 frames: 2 done, 0 skipped, 0 failed, 1 stopped, 1 not started"),
            "{line}"
        );
        // without --json, only the line
        let (records, _) = stop_report(&phases, &names, false, "interrupted", committed);
        assert!(records.is_empty());
        // a single frame
        let one = &names[1..2];
        let (_, line) = stop_report(&[Phase::Running], one, false, "interrupted", committed);
        assert_eq!(line, "awam: interrupted after out.2.exr was written");
        let (_, line) = stop_report(
            &[Phase::Running],
            &names[2..3],
            false,
            "interrupted",
            committed,
        );
        assert_eq!(line, "awam: interrupted; no partial file is left");
    }

    #[test]
    fn the_summary_line_and_record_name_the_passes_and_the_clamp_count() {
        let job = Job {
            item: Item {
                input: PathBuf::from("in.exr"),
                frame: None,
                pattern: None,
            },
            output: PathBuf::from("out.exr"),
            create_dir: false,
            mask: None,
            firefly_mask: None,
        };
        let status = Status::Done {
            report: crate::Summary {
                width: 4,
                height: 2,
                albedo_clamped: 5,
                ..Default::default()
            },
            layout: "RGB".into(),
            seconds: 0.0,
            memory: 0,
            notes: Vec::new(),
            passes: vec![
                io::PassUse {
                    kind: io::PassKind::Albedo,
                    group: "ViewLayer.Denoising Albedo".into(),
                    file: None,
                },
                io::PassUse {
                    kind: io::PassKind::Normal,
                    group: String::new(),
                    file: Some(PathBuf::from("n.exr")),
                },
            ],
        };
        let method = Method::Awam(crate::Params::DEFAULT);
        let text = line(&job, &status, &method);
        assert!(
            text.ends_with(
                "; albedo: ViewLayer.Denoising Albedo, normal: file n.exr, albedo clamped to [0, 1] in 5 samples"
            ),
            "{text}"
        );
        let json = record(&job, &status);
        assert!(
            json.contains(r#""passes": {"albedo": {"group": "ViewLayer.Denoising Albedo", "file": null}, "normal": {"group": "", "file": "n.exr"}}, "albedo_clamped": 5"#),
            "{json}"
        );
    }
}
