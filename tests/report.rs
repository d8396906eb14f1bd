//! `awam report`: the records of many runs merged into one report for a shot, through the
//! real binary, on records written by real `awam denoise --json` runs.

mod common;
use common::{awam, expect_code, fixture, stdout};
use std::fs;
use std::path::Path;

/// Four shot frames as renders/shot.1001.exr ... 1004, with 1003 missing.
fn shot(dir: &Path) {
    fs::create_dir_all(dir.join("renders")).unwrap();
    for n in [1001, 1002, 1004] {
        fs::copy(
            fixture("cornell_shot", &format!("cornell.{n}.exr")),
            dir.join(format!("renders/shot.{n}.exr")),
        )
        .unwrap();
    }
}

fn denoise_json(dir: &Path, frames: &str, log: &str) -> i32 {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_awam"))
        .args(["denoise", "renders/shot.####.exr", "--frames", frames])
        .args(["--out-dir", "denoised", "--skip-existing", "--json"])
        .current_dir(dir)
        .output()
        .unwrap();
    let mut all = fs::read(dir.join(log)).unwrap_or_default();
    all.extend_from_slice(&o.stdout);
    fs::write(dir.join(log), all).unwrap();
    o.status.code().unwrap()
}

#[test]
fn a_shot_with_a_failure_then_fixed_and_rerun() {
    let d = tempfile::tempdir().unwrap();
    let dir = d.path();
    shot(dir);
    fs::create_dir(dir.join("logs")).unwrap();
    // task A: 1001-1002 done; task B: 1003 missing (failed), 1004 done
    assert_eq!(denoise_json(dir, "1001-1002", "logs/a.jsonl"), 0);
    assert_eq!(denoise_json(dir, "1003-1004", "logs/b.jsonl"), 1);
    let logs = dir.join("logs/*.jsonl");
    let o = awam(&[&"report", &logs, &"--frames", &"1001-1005"]);
    let text = stdout(&o);
    expect_code(&o, 1);
    assert!(
        text.contains(
            "4 frames in 4 records from 2 logs: 3 done, 0 skipped, 1 failed, 0 stopped, 1 missing"
        ),
        "{text}"
    );
    assert!(text.contains("failed: renders/shot.1003.exr: "), "{text}");
    assert!(text.contains("missing (no record): frames 1005"), "{text}");
    assert!(text.contains("time per frame: mean "), "{text}");
    assert!(text.contains("NOT complete"), "{text}");

    // the frame appears, task B is run again and appends to its log: now complete
    fs::copy(
        fixture("cornell_shot", "cornell.1003.exr"),
        dir.join("renders/shot.1003.exr"),
    )
    .unwrap();
    assert_eq!(denoise_json(dir, "1003-1004", "logs/b.jsonl"), 0);
    let o = awam(&[&"report", &logs, &"--frames", &"1001-1004", &"--json"]);
    expect_code(&o, 0);
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(v["frames"], 4);
    assert_eq!(v["records"], 6);
    assert_eq!(v["done"], 4, "1004's done outranks its later skip");
    assert_eq!(v["failed"], 0);
    assert_eq!(v["complete"], true);
    assert_eq!(v["missing"].as_array().unwrap().len(), 0);
    let f1004 = v["per_frame"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["output"] == "denoised/shot.1004.exr")
        .unwrap();
    assert_eq!(f1004["runs"], 2);
    assert!(f1004["seconds"].as_f64().unwrap() > 0.0);
    assert!(f1004["noisy_percent"].as_f64().is_some());
}

#[test]
fn stopped_frames_outliers_and_cut_off_lines() {
    let d = tempfile::tempdir().unwrap();
    let rec = |n: i64, status: &str, noisy: f64, ff: u32| {
        format!(
            "{{\"input\": \"r/shot.{n}.exr\", \"output\": \"d/shot.{n}.exr\", \"noisy_percent\": {noisy}, \"fireflies\": {ff}, \"non_finite\": 0, \"seconds\": 0.25, \"status\": \"{status}\", \"error\": null}}\n"
        )
    };
    let mut log = String::new();
    for n in 1001..=1010 {
        // frame 1007 has ten times the fireflies of the others
        let ff = if n == 1007 { 400 } else { 38 + (n % 3) as u32 };
        log.push_str(&rec(n, "done", 0.4 + 0.01 * (n % 4) as f64, ff));
    }
    log.push_str(&rec(1011, "stopped", 0.0, 0).replace(
        "null}",
        "\"terminated (SIGTERM) before the frame was finished\"}",
    ));
    log.push_str("{\"input\": \"r/shot.1012.exr\", \"outp");
    let p = d.path().join("task.jsonl");
    fs::write(&p, log).unwrap();
    let o = awam(&[&"report", &p]);
    let text = stdout(&o);
    expect_code(&o, 1);
    assert!(
        text.contains(
            "11 frames in 11 records from 1 log: 10 done, 0 skipped, 0 failed, 1 stopped"
        ),
        "{text}"
    );
    assert!(
        text.contains("stands out: d/shot.1007.exr: 400 fireflies (shot median 39)"),
        "{text}"
    );
    assert_eq!(text.matches("stands out").count(), 1, "{text}");
    assert!(
        text.contains("stopped: r/shot.1011.exr: terminated (SIGTERM)"),
        "{text}"
    );
    assert!(
        text.contains(&format!(
            "unreadable line: {}:12: not JSON (cut off?)",
            p.display()
        )),
        "{text}"
    );
    // stdin, and a wildcard that matches nothing
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_awam"))
        .args(["report", "-", "--json"])
        .stdin(fs::File::open(&p).unwrap())
        .output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(v["stopped"], 1);
    assert_eq!(v["outliers"][0]["field"], "fireflies");
    let err = expect_code(&awam(&[&"report", &d.path().join("nothing*.jsonl")]), 1);
    assert!(err.contains("no file matches"), "{err}");
    let err = expect_code(&awam(&[&"report", &p, &"--outlier-k", &"0"]), 2);
    assert!(err.contains("not a number above 0"), "{err}");
}
