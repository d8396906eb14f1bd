//! `awam report LOG...`: the `--json` records of many batch runs (one log per farm task,
//! appended to again by a requeued task) gathered into one report for the shot.
//!
//! A frame is keyed by its output. Its runs are merged by what they prove, not by the
//! order the logs happen to be read in: a `done` record means the output was written
//! whole (a later failed or stopped run never replaces it, since every write is a rename
//! of a finished temporary file), `skipped` that a run found it complete, and only a frame
//! with neither is `failed` or `stopped`. Of several `done` records the last read wins.

use super::args::ReportArgs;
use super::batch;
use anyhow::{bail, Context};
use serde_json::{json, Map, Value};
use std::collections::BTreeMap;
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// The outcome of one frame, best first: what the merge keeps is the smallest.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum State {
    Done,
    Skipped,
    Failed,
    Stopped,
}

impl State {
    fn parse(s: &str) -> Option<State> {
        Some(match s {
            "done" => State::Done,
            "skipped" => State::Skipped,
            "failed" => State::Failed,
            "stopped" => State::Stopped,
            _ => return None,
        })
    }

    fn name(self) -> &'static str {
        match self {
            State::Done => "done",
            State::Skipped => "skipped",
            State::Failed => "failed",
            State::Stopped => "stopped",
        }
    }
}

/// What the report keeps of a frame: its best state and that record.
#[derive(Debug)]
struct Frame {
    state: State,
    record: Map<String, Value>,
    /// How many records name this frame (runs of it).
    runs: usize,
}

impl Frame {
    fn text(&self, key: &str) -> Option<&str> {
        self.record.get(key).and_then(Value::as_str)
    }
    fn number(&self, key: &str) -> Option<f64> {
        self.record.get(key).and_then(Value::as_f64)
    }
}

/// The log files named by `logs`: files, `-` (stdin), and quoted wildcards in the last
/// component, sorted by name.
fn expand(logs: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for log in logs {
        let name = log.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if !name.contains(['*', '?', '[']) {
            out.push(log.clone());
            continue;
        }
        let dir = match log.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let mut hits: Vec<PathBuf> = std::fs::read_dir(&dir)
            .with_context(|| format!("can't list {}", dir.display()))?
            .filter_map(|e| e.ok())
            .filter(|e| {
                e.file_name()
                    .to_str()
                    .is_some_and(|n| batch::wildcard(name, n))
            })
            .map(|e| e.path())
            .filter(|p| p.is_file())
            .collect();
        if hits.is_empty() {
            bail!("no file matches {}", log.display());
        }
        hits.sort();
        out.extend(hits);
    }
    Ok(out)
}

/// Everything read from the logs.
#[derive(Default)]
struct Gathered {
    frames: BTreeMap<String, Frame>,
    records: usize,
    /// `file:line: reason` of the lines that are not records (a task killed while it
    /// wrote one leaves half a line).
    unreadable: Vec<String>,
}

impl Gathered {
    fn add(&mut self, record: Map<String, Value>) -> Result<(), &'static str> {
        let state = record
            .get("status")
            .and_then(Value::as_str)
            .and_then(State::parse)
            .ok_or("no status done, skipped, failed or stopped")?;
        let key = ["output", "input"]
            .iter()
            .find_map(|k| record.get(*k).and_then(Value::as_str))
            .ok_or("no output or input")?
            .to_string();
        self.records += 1;
        match self.frames.get_mut(&key) {
            None => {
                self.frames.insert(
                    key,
                    Frame {
                        state,
                        record,
                        runs: 1,
                    },
                );
            }
            Some(f) => {
                f.runs += 1;
                if state <= f.state {
                    f.state = state;
                    f.record = record;
                }
            }
        }
        Ok(())
    }

    fn read(&mut self, name: &str, reader: impl BufRead) -> anyhow::Result<()> {
        for (i, line) in reader.split(b'\n').enumerate() {
            let line = line.with_context(|| format!("can't read {name}"))?;
            let text = String::from_utf8_lossy(&line);
            let text = text.trim();
            if text.is_empty() {
                continue;
            }
            let result = match serde_json::from_str::<Value>(text) {
                Ok(Value::Object(record)) => self.add(record),
                Ok(_) => Err("not a JSON object"),
                Err(_) => Err("not JSON (cut off?)"),
            };
            if let Err(why) = result {
                self.unreadable.push(format!("{name}:{}: {why}", i + 1));
            }
        }
        Ok(())
    }
}

/// The frame number of a file name: the last run of digits in its stem.
fn frame_number(path: &str) -> Option<i64> {
    let stem = Path::new(path).file_stem()?.to_str()?;
    let end = stem.rfind(|c: char| c.is_ascii_digit())? + 1;
    let start = stem[..end]
        .rfind(|c: char| !c.is_ascii_digit())
        .map_or(0, |i| i + 1);
    stem[start..end].parse().ok()
}

fn median(sorted: &[f64]) -> f64 {
    let n = sorted.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        sorted[n / 2]
    } else {
        0.5 * (sorted[n / 2 - 1] + sorted[n / 2])
    }
}

fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

/// `field` of every done frame that records it, with the frame's key.
fn done_values<'a>(frames: &'a BTreeMap<String, Frame>, field: &str) -> Vec<(&'a String, f64)> {
    frames
        .iter()
        .filter(|(_, f)| f.state == State::Done)
        .filter_map(|(key, f)| f.number(field).map(|v| (key, v)))
        .collect()
}

/// The values of `pairs`, sorted.
fn values(pairs: &[(&String, f64)]) -> Vec<f64> {
    sorted(pairs.iter().map(|p| p.1).collect())
}

/// A frame's value that stands out from the shot's.
struct Outlier {
    key: String,
    field: &'static str,
    value: f64,
    median: f64,
}

/// The done frames whose `field` lies more than `k` robust spreads from the median. The
/// spread is 1.4826 × the median absolute deviation (the standard deviation, for normal
/// data), but at least 5% of the median and at least `floor`, so that a shot of nearly
/// equal frames does not flag a frame for a last-digit difference.
fn outliers(
    frames: &BTreeMap<String, Frame>,
    field: &'static str,
    floor: f64,
    k: f64,
) -> Vec<Outlier> {
    let pairs = done_values(frames, field);
    if pairs.len() < 3 {
        return Vec::new();
    }
    let med = median(&values(&pairs));
    let mad = median(&sorted(pairs.iter().map(|v| (v.1 - med).abs()).collect()));
    let spread = (1.4826 * mad).max(0.05 * med.abs()).max(floor);
    pairs
        .into_iter()
        .filter(|(_, v)| (v - med).abs() > k * spread)
        .map(|(key, value)| Outlier {
            key: key.clone(),
            field,
            value,
            median: med,
        })
        .collect()
}

pub(super) fn run(args: &ReportArgs) -> anyhow::Result<ExitCode> {
    let expected = match &args.frames {
        Some(spec) => Some(batch::parse_frames(spec)?),
        None => None,
    };
    let files = expand(&args.logs)?;
    let mut g = Gathered::default();
    for file in &files {
        if file.as_os_str() == "-" {
            g.read("stdin", std::io::stdin().lock())?;
        } else {
            let f = std::fs::File::open(file)
                .with_context(|| format!("can't read {}", file.display()))?;
            g.read(&file.display().to_string(), std::io::BufReader::new(f))?;
        }
    }
    let count = |s: State| g.frames.values().filter(|f| f.state == s).count();
    let (done, skipped, failed, stopped) = (
        count(State::Done),
        count(State::Skipped),
        count(State::Failed),
        count(State::Stopped),
    );
    let missing: Vec<i64> = match &expected {
        Some(list) => {
            let seen: std::collections::HashSet<i64> = g
                .frames
                .iter()
                .filter_map(|(key, f)| frame_number(f.text("input").unwrap_or(key)))
                .collect();
            list.iter().copied().filter(|n| !seen.contains(n)).collect()
        }
        None => Vec::new(),
    };
    let timed = done_values(&g.frames, "seconds");
    let seconds = values(&timed);
    let slowest = timed.into_iter().max_by(|a, b| a.1.total_cmp(&b.1));
    let mut flagged = outliers(&g.frames, "noisy_percent", 0.05, args.outlier_k);
    flagged.extend(outliers(&g.frames, "fireflies", 2.0, args.outlier_k));
    let non_finite: Vec<&String> = g
        .frames
        .iter()
        .filter(|(_, f)| f.number("non_finite").is_some_and(|n| n > 0.0))
        .map(|(k, _)| k)
        .collect();
    let complete = g.records > 0 && failed == 0 && stopped == 0 && missing.is_empty();

    let mut text = String::new();
    if args.json {
        let per_frame: Vec<Value> = g
            .frames
            .iter()
            .map(|(key, f)| {
                let field = |k: &str| f.record.get(k).cloned().unwrap_or(Value::Null);
                json!({
                    "input": field("input"),
                    "output": key,
                    "status": f.state.name(),
                    "runs": f.runs,
                    "seconds": field("seconds"),
                    "noisy_percent": field("noisy_percent"),
                    "fireflies": field("fireflies"),
                    "non_finite": field("non_finite"),
                    "negative": field("negative"),
                    "error": field("error"),
                })
            })
            .collect();
        let report = json!({
            "logs": files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>(),
            "records": g.records,
            "unreadable_lines": g.unreadable,
            "frames": g.frames.len(),
            "done": done,
            "skipped": skipped,
            "failed": failed,
            "stopped": stopped,
            "missing": missing,
            "complete": complete,
            "seconds": {
                "total": seconds.iter().sum::<f64>(),
                "mean": if seconds.is_empty() { Value::Null } else { json!(seconds.iter().sum::<f64>() / seconds.len() as f64) },
                "median": if seconds.is_empty() { Value::Null } else { json!(median(&seconds)) },
                "max": slowest.map(|s| json!({"output": s.0, "seconds": s.1})),
            },
            "outliers": flagged.iter().map(|o| json!({"output": o.key, "field": o.field, "value": o.value, "median": o.median})).collect::<Vec<_>>(),
            "non_finite_frames": non_finite,
            "failures": g.frames.iter().filter(|(_, f)| matches!(f.state, State::Failed | State::Stopped)).map(|(k, f)| json!({"output": k, "input": f.text("input"), "status": f.state.name(), "error": f.text("error")})).collect::<Vec<_>>(),
            "per_frame": per_frame,
        });
        text = serde_json::to_string_pretty(&report)? + "\n";
    } else {
        use std::fmt::Write as _;
        let _ = writeln!(
            text,
            "{} frames in {} records from {} log{}: {done} done, {skipped} skipped, {failed} failed, {stopped} stopped{}",
            g.frames.len(),
            g.records,
            files.len(),
            if files.len() == 1 { "" } else { "s" },
            if expected.is_some() { format!(", {} missing", missing.len()) } else { String::new() }
        );
        if !seconds.is_empty() {
            let total: f64 = seconds.iter().sum();
            let _ = writeln!(
                text,
                "time per frame: mean {:.3} s, median {:.3} s, max {:.3} s ({}); {total:.1} s in all",
                total / seconds.len() as f64,
                median(&seconds),
                slowest.map_or(0.0, |s| s.1),
                slowest.map_or("", |s| s.0.as_str())
            );
        }
        let n = values(&done_values(&g.frames, "noisy_percent"));
        let f = values(&done_values(&g.frames, "fireflies"));
        if !n.is_empty() {
            let _ = writeln!(
                text,
                "noisy pixels: median {:.2}% (from {:.2}% to {:.2}%); fireflies: median {} (from {} to {})",
                median(&n), n[0], n[n.len() - 1], median(&f), f.first().copied().unwrap_or(0.0), f.last().copied().unwrap_or(0.0)
            );
        }
        for o in &flagged {
            let (what, med) = if o.field == "fireflies" {
                (format!("{} fireflies", o.value), format!("{}", o.median))
            } else {
                (
                    format!("noisy {:.2}%", o.value),
                    format!("{:.2}%", o.median),
                )
            };
            let _ = writeln!(text, "stands out: {}: {what} (shot median {med})", o.key);
        }
        for k in &non_finite {
            let _ = writeln!(text, "non-finite input samples: {k} (see its record)");
        }
        for (key, f) in g
            .frames
            .iter()
            .filter(|(_, f)| matches!(f.state, State::Failed | State::Stopped))
        {
            let _ = writeln!(
                text,
                "{}: {}: {}",
                f.state.name(),
                f.text("input").unwrap_or(key),
                f.text("error").unwrap_or("no reason recorded")
            );
        }
        if !missing.is_empty() {
            let list: Vec<String> = missing.iter().take(20).map(|n| n.to_string()).collect();
            let _ = writeln!(
                text,
                "missing (no record): frames {}{}",
                list.join(", "),
                if missing.len() > 20 { ", …" } else { "" }
            );
        }
        for u in &g.unreadable {
            let _ = writeln!(text, "unreadable line: {u}");
        }
        let _ = writeln!(
            text,
            "{}",
            if complete {
                "complete: every frame is done or skipped"
            } else {
                "NOT complete"
            }
        );
    }
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => {
            return Err(e).context("can't write to stdout")
        }
        _ => {}
    }
    Ok(if complete {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(output: &str, status: &str, noisy: f64) -> Map<String, Value> {
        match json!({"input": output.replace("out", "in"), "output": output, "status": status, "noisy_percent": noisy, "seconds": 0.5})
        {
            Value::Object(m) => m,
            _ => unreachable!(),
        }
    }

    #[test]
    fn a_done_run_outranks_later_failed_and_stopped_runs_in_any_order() {
        for order in [
            ["stopped", "done", "skipped"],
            ["done", "stopped", "failed"],
            ["skipped", "failed", "done"],
        ] {
            let mut g = Gathered::default();
            for (i, s) in order.iter().enumerate() {
                g.add(record("out/a.1001.exr", s, i as f64)).unwrap();
            }
            let f = &g.frames["out/a.1001.exr"];
            assert_eq!((f.state, f.runs), (State::Done, 3), "{order:?}");
        }
        let mut g = Gathered::default();
        g.add(record("out/b.exr", "stopped", 0.0)).unwrap();
        g.add(record("out/b.exr", "failed", 0.0)).unwrap();
        assert_eq!(g.frames["out/b.exr"].state, State::Failed);
        assert!(g.add(record("out/c.exr", "running", 0.0)).is_err());
    }

    #[test]
    fn cut_off_lines_are_counted_not_fatal() {
        let mut g = Gathered::default();
        let log = "{\"output\": \"o.exr\", \"status\": \"done\"}\n\n[1, 2]\n{\"output\": \"p.exr\", \"sta";
        g.read("log", log.as_bytes()).unwrap();
        assert_eq!(g.records, 1);
        assert_eq!(
            g.unreadable,
            vec!["log:3: not a JSON object", "log:4: not JSON (cut off?)"]
        );
    }

    #[test]
    fn frame_numbers_and_outliers() {
        assert_eq!(frame_number("r/shot.1004.exr"), Some(1004));
        assert_eq!(frame_number("r/shot_0012_beauty.exr"), Some(12));
        assert_eq!(frame_number("r/shot.exr"), None);
        let mut frames = BTreeMap::new();
        for (i, noisy) in [1.0, 1.1, 0.9, 1.05, 6.0, 0.95].iter().enumerate() {
            frames.insert(
                format!("f{i}"),
                Frame {
                    state: State::Done,
                    record: record(&format!("f{i}"), "done", *noisy),
                    runs: 1,
                },
            );
        }
        let o = outliers(&frames, "noisy_percent", 0.05, 5.0);
        assert_eq!(o.len(), 1);
        assert_eq!((o[0].key.as_str(), o[0].value), ("f4", 6.0));
        // equal frames flag nothing, however small their spread
        for f in frames.values_mut() {
            f.record.insert("noisy_percent".into(), json!(1.0));
        }
        assert!(outliers(&frames, "noisy_percent", 0.05, 5.0).is_empty());
    }
}
