//! `awam denoise --temporal N`: the frames of a batch in order, each filtered with the
//! samples of up to N frames on each side (docs/algorithm.md section 5).
//!
//! - A frame's neighbours are the frames of its frame pattern N numbers before and after
//!   it, whether or not the batch lists them (a farm task's chunk reads the frames just
//!   beyond its ends, so chunks give the same bytes as one run); for inputs without a
//!   pattern, the inputs next to it in the batch's order.
//! - Each frame is read and prepared once and kept while a window needs it: at most
//!   2N + 1 frames are held, and the working copies of the frame being filtered (its
//!   neighbours moved onto it, its accumulation); the memory check counts twice 2N + 1
//!   frames' estimate.
//! - A neighbour that is missing or can't be read is left out (with a note on the frame
//!   that wanted it); the first and last frames get one-sided windows. A frame that can't
//!   be read fails alone.
//! - Frames run one at a time, each row-parallel, so the output is the same for any
//!   `--threads`.

use super::{deliver, finished, frame_need, load, status_of, Job, Loaded, Reporter, Status};
use crate::cli::args::DenoiseArgs;
use crate::{io, Frame, Method, Params};
use anyhow::Context;
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::Instant;

/// A frame read and prepared, or why it could not be.
type Entry = Result<(Loaded, Frame), String>;

/// The frames of the window around frame `index` of `jobs`: `(place, item)` for the
/// places −n..=n that have a frame to read.
fn window(jobs: &[Job], index: usize, n: usize) -> Vec<(usize, crate::cli::batch::Item)> {
    let item = &jobs[index].item;
    (0..=2 * n)
        .filter_map(|place| {
            let d = place as i64 - n as i64;
            if d == 0 {
                return Some((place, item.clone()));
            }
            let neighbour = match item.frame {
                Some(f) if item.pattern.is_some() => {
                    let frame = f.checked_add(d)?;
                    let input = item.frame_file(frame)?;
                    // a frame the batch does not list is read only if it is there
                    input.is_file().then(|| crate::cli::batch::Item {
                        input,
                        frame: Some(frame),
                        pattern: item.pattern.clone(),
                    })?
                }
                _ => {
                    let j = index.checked_add_signed(d as isize)?;
                    jobs.get(j)?.item.clone()
                }
            };
            Some((place, neighbour))
        })
        .collect()
}

/// Reads and prepares the frame of `item`.
fn prepare(
    item: &crate::cli::batch::Item,
    method: &Method,
    params: &Params,
    args: &DenoiseArgs,
    limits: &io::Limits,
) -> Entry {
    let loaded = load(item, method, args, limits).map_err(|e| format!("{e:#}"))?;
    let frame = Frame::prepare(&loaded.decoded.image, &loaded.passes.guides, params)
        .with_context(|| format!("can't denoise {}", item.input.display()))
        .map_err(|e| format!("{e:#}"))?;
    Ok((loaded, frame))
}

/// Runs the batch's frames in order, temporally, into `slots`.
#[allow(clippy::too_many_arguments)]
pub(super) fn run(
    jobs: &[Job],
    method: &Method,
    params: &Params,
    args: &DenoiseArgs,
    limits: &io::Limits,
    (max_memory, memory_source): (u64, &str),
    reporter: &Reporter,
    slots: &[Mutex<Option<Status>>],
) {
    let n = args.temporal as usize;
    let mut cache: HashMap<PathBuf, Entry> = HashMap::new();
    for (index, job) in jobs.iter().enumerate() {
        let set = |status: Status| {
            reporter.frame(index, job, &status, method);
            *slots[index].lock().unwrap_or_else(|e| e.into_inner()) = Some(status);
        };
        let places = window(jobs, index, n);
        // keep only what this window needs; later windows read the rest again
        cache.retain(|k, _| places.iter().any(|(_, it)| &it.input == k));
        if args.skip_existing && finished(job, limits, args.passes.layer.as_deref()) {
            set(Status::Skipped);
            continue;
        }
        // (whole frames: temporal filtering does not work in bands)
        let need = match frame_need(job, method, args, u64::MAX) {
            // the frames in flight, and as many working copies: each neighbour moved onto
            // the frame, and the frame's accumulation
            Ok(need) => need.bytes.saturating_mul(2 * places.len() as u64),
            Err(e) => {
                set(Status::Failed(format!("{e:#}")));
                continue;
            }
        };
        if need > max_memory {
            set(Status::Failed(format!(
                "can't denoise {} with --temporal {n}: its {} frames need about {} of memory, more than {} ({memory_source}; set --max-memory or a smaller --temporal)",
                job.item.input.display(),
                places.len(),
                crate::error::human_bytes(need),
                crate::error::human_bytes(max_memory)
            )));
            continue;
        }
        reporter.start(index);
        let start = Instant::now();
        for (_, item) in &places {
            if !cache.contains_key(&item.input) {
                let entry = prepare(item, method, params, args, limits);
                cache.insert(item.input.clone(), entry);
            }
        }
        // the centre out of the cache while it is written, its neighbours borrowed
        let (mut loaded, centre) = match cache.remove(&job.item.input) {
            Some(Ok(entry)) => entry,
            Some(Err(e)) => {
                set(Status::Failed(e.clone()));
                cache.insert(job.item.input.clone(), Err(e));
                continue;
            }
            None => {
                set(Status::Failed(format!(
                    "{} was not read",
                    job.item.input.display()
                )));
                continue;
            }
        };
        let mut frames: Vec<Option<&Frame>> = vec![None; 2 * n + 1];
        let mut notes = Vec::new();
        for (place, item) in &places {
            match cache.get(&item.input) {
                Some(Ok((_, f))) => frames[*place] = Some(f),
                Some(Err(e)) => notes.push(format!("neighbouring frame left out: {e}")),
                None => {}
            }
        }
        frames[n] = Some(&centre);
        let offered = frames.iter().flatten().count() - 1;
        let result = crate::denoise_temporal(&loaded.decoded.image, &frames, n, params)
            .with_context(|| format!("can't denoise {}", job.item.input.display()))
            .and_then(|result| {
                let used = result.summary.neighbour_frames;
                if used < offered {
                    notes.push(format!(
                        "{} of {offered} neighbouring frames left out: their size, channels or render passes differ",
                        offered - used
                    ));
                }
                loaded.notes.extend(notes);
                deliver(job, &mut loaded, result)
            });
        drop(frames);
        set(status_of(result, start, need));
        // back for the windows of the frames after it
        cache.insert(job.item.input.clone(), Ok((loaded, centre)));
    }
}
