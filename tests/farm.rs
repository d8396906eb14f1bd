//! The README's "On a render farm" examples, run as written: the Slurm array job on a real
//! single-node Slurm cluster (one of its tasks stopped halfway by a requeue, as preemption
//! does), the OpenCue, Deadline, Tractor and GNU parallel command lines with the farm's
//! tokens filled in, and `awam report` over the logs they leave.
//!
//! The Slurm test needs Debian's `slurm-wlm` and `munge` (which `.ci/run` installs) and
//! root; without them it prints why it is skipped and passes.

mod common;
use awam::{io, Image};
use common::{fixture, listing};
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const FIRST: i64 = 1001;
const LAST: i64 = 1012;

/// The README section "On a render farm".
fn section() -> String {
    let readme = fs::read_to_string(common::root().join("README.md")).unwrap();
    let s = readme
        .split("## On a render farm")
        .nth(1)
        .expect("README has an 'On a render farm' section");
    s.split("\n## ").next().unwrap().to_string()
}

/// The section's code blocks fenced with ```lang.
fn blocks(lang: &str) -> Vec<String> {
    section()
        .split(&format!("```{lang}\n"))
        .skip(1)
        .map(|b| b.split("```").next().unwrap().to_string())
        .collect()
}

/// The README's Slurm array script.
fn sbatch_script() -> String {
    let b = blocks("bash");
    assert_eq!(b.len(), 1, "one Slurm script");
    assert!(b[0].starts_with("#!/bin/bash\n#SBATCH"), "{}", b[0]);
    b[0].clone()
}

/// The shot: the `cornell_shot` fixture frames as `renders/shot.NNNN.exr`, each tiled
/// `tiles` × `tiles` times (1: copied as they are). Tiled, a frame takes long enough to
/// denoise for a task to be stopped while it works.
fn shot(dir: &Path, tiles: usize) {
    let renders = dir.join("renders");
    fs::create_dir_all(&renders).unwrap();
    for n in FIRST..=LAST {
        let src = fixture("cornell_shot", &format!("cornell.{n}.exr"));
        let dst = renders.join(format!("shot.{n}.exr"));
        if tiles == 1 {
            fs::copy(&src, &dst).unwrap();
            continue;
        }
        let im = io::read(&src, io::DEFAULT_MAX_PIXELS).unwrap().image;
        let (w, h) = (im.width, im.height);
        let color = im
            .color
            .iter()
            .map(|p| {
                let mut out = Vec::with_capacity(w * h * tiles * tiles);
                for y in 0..h * tiles {
                    for _ in 0..tiles {
                        out.extend_from_slice(&p[(y % h) * w..(y % h + 1) * w]);
                    }
                }
                out
            })
            .collect();
        let big = Image::new(w * tiles, h * tiles, color, None, im.transfer).unwrap();
        io::write(&dst, &big, None).unwrap();
    }
}

/// `script` in `dir` (see [`common::shell`]) with `env` set.
fn sh(dir: &Path, script: &str, env: &[(&str, String)]) -> Command {
    let mut c = common::shell(dir, script);
    c.envs(env.iter().map(|(k, v)| (k, v)));
    c
}

fn run(dir: &Path, script: &str, env: &[(&str, String)]) -> Output {
    let o = sh(dir, script, env).output().unwrap();
    assert!(
        o.status.success(),
        "failed:\n{script}\nstdout: {}\nstderr: {}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn names(range: std::ops::RangeInclusive<i64>) -> Vec<String> {
    range.map(|n| format!("shot.{n}.exr")).collect()
}

/// Every frame in `a` has the same bytes as in `b`, and `a` holds nothing else.
fn same_frames(a: &Path, b: &Path, range: std::ops::RangeInclusive<i64>) {
    assert_eq!(listing(a), names(range.clone()), "{}", a.display());
    for name in names(range) {
        let x = fs::read(a.join(&name)).unwrap();
        assert_eq!(x, fs::read(b.join(&name)).unwrap(), "{name} differs");
        io::read(&a.join(&name), io::DEFAULT_MAX_PIXELS).expect("decodes");
    }
}

/// The single-process result over the whole shot, in `dir/single`.
fn single_process(dir: &Path) -> PathBuf {
    run(
        dir,
        "awam denoise 'renders/shot.####.exr' --out-dir single --quiet",
        &[],
    );
    dir.join("single")
}

/// The sbatch script run by hand for every task, the way Slurm would, and the README's
/// `awam report` over its logs; then the OpenCue, Deadline, Deadline Cloud, Tractor and
/// GNU parallel examples with the farm's tokens filled in.
#[test]
fn readme_farm_examples_work() {
    let d = tempfile::tempdir().unwrap();
    shot(d.path(), 1);
    let single = single_process(d.path());

    // the array script, task by task, then the report example
    let dir = d.path().join("slurm_by_hand");
    fs::create_dir_all(dir.join("logs")).unwrap();
    fs::write(dir.join("denoise.sbatch"), sbatch_script()).unwrap();
    std::os::unix::fs::symlink(d.path().join("renders"), dir.join("renders")).unwrap();
    let array = sbatch_script()
        .lines()
        .find_map(|l| l.strip_prefix("#SBATCH --array=0-"))
        .map(|n| n.trim().parse::<i64>().unwrap())
        .expect("an --array line");
    for task in 0..=array {
        let env = [
            ("SLURM_ARRAY_TASK_ID", task.to_string()),
            ("SLURM_CPUS_PER_TASK", "2".to_string()),
        ];
        run(&dir, "bash denoise.sbatch", &env);
    }
    same_frames(&dir.join("denoised"), &single, FIRST..=LAST);
    let report = blocks("sh")
        .into_iter()
        .find(|b| b.contains("awam report") && b.contains("--json"))
        .expect("a report example");
    run(&dir, &report, &[]);
    let json = fs::read_to_string(dir.join("shot_report.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["frames"], 12, "{json}");
    assert_eq!(v["done"], 12, "{json}");
    assert_eq!(v["complete"], true, "{json}");
    assert_eq!(v["per_frame"].as_array().unwrap().len(), 12);

    // one chunk through each farm's command line, its tokens as the farm fills them in
    let tokens = [
        ("#FRAMESPEC#", "1001-1003"),
        ("<STARTFRAME>", "1001"),
        ("<ENDFRAME>", "1003"),
        ("{{Task.Param.Frame}}", "1001-1003"),
    ];
    let mut farms = 0;
    for block in blocks("sh") {
        if !tokens.iter().any(|(t, _)| block.contains(t)) {
            continue;
        }
        farms += 1;
        let dir = d.path().join(format!("farm{farms}"));
        fs::create_dir_all(dir.join("logs")).unwrap();
        std::os::unix::fs::symlink(d.path().join("renders"), dir.join("renders")).unwrap();
        let mut cmd = block.clone();
        for (t, v) in tokens {
            cmd = cmd.replace(t, v);
        }
        run(&dir, &cmd, &[]);
        same_frames(&dir.join("denoised"), &single, 1001..=1003);
        // run again, as a requeued task would: nothing is redone
        run(&dir, &cmd, &[]);
        let logs = listing(&dir.join("logs"));
        assert_eq!(logs.len(), 1, "{logs:?}");
        let log = fs::read_to_string(dir.join("logs").join(&logs[0])).unwrap();
        assert_eq!(log.matches("\"status\": \"done\"").count(), 3, "{log}");
        assert_eq!(log.matches("\"status\": \"skipped\"").count(), 3, "{log}");
    }
    assert_eq!(farms, 3, "OpenCue, Deadline and Deadline Cloud examples");

    // Tractor: the job script's RemoteCmd
    let tcl = blocks("tcl");
    assert_eq!(tcl.len(), 1);
    let cmd = tcl[0]
        .split("RemoteCmd {")
        .nth(1)
        .and_then(|s| s.split('}').next())
        .expect("a RemoteCmd")
        .to_string();
    let dir = d.path().join("tractor");
    fs::create_dir_all(&dir).unwrap();
    std::os::unix::fs::symlink(d.path().join("renders"), dir.join("renders")).unwrap();
    // Tractor runs the command without a shell: the pattern reaches awam unquoted
    let words: Vec<&str> = cmd.split_whitespace().collect();
    assert_eq!(words[0], "awam");
    let o = Command::new(env!("CARGO_BIN_EXE_awam"))
        .args(&words[1..])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    same_frames(&dir.join("denoised"), &single, 1001..=1003);

    // GNU parallel over the hosts of nodes.txt: here only this machine
    if Command::new("parallel").arg("--version").output().is_ok() {
        let block = blocks("sh")
            .into_iter()
            .find(|b| b.contains("--sshloginfile nodes.txt"))
            .expect("a GNU parallel example");
        let dir = d.path().join("parallel");
        fs::create_dir_all(&dir).unwrap();
        std::os::unix::fs::symlink(d.path().join("renders"), dir.join("renders")).unwrap();
        fs::write(dir.join("nodes.txt"), ":\n").unwrap();
        run(&dir, &block, &[]);
        same_frames(&dir.join("denoised"), &single, FIRST..=LAST);
    } else {
        eprintln!("GNU parallel example skipped: no `parallel` (.ci/run installs it)");
    }
}

/// The daemons of a single-node Slurm cluster (tests/farm/cluster.sh), stopped on drop.
struct Cluster {
    dir: PathBuf,
    env: Vec<(&'static str, String)>,
}

impl Cluster {
    fn start(dir: &Path) -> Cluster {
        let helper = common::root().join("tests/farm/cluster.sh");
        let o = Command::new("bash")
            .arg("-c")
            .arg(format!(
                "source '{}' && cluster_start '{}'",
                helper.display(),
                dir.display()
            ))
            .stdin(Stdio::null())
            .output()
            .unwrap();
        let cluster = Cluster {
            dir: dir.to_path_buf(),
            env: vec![
                ("SLURM_CONF", dir.join("slurm.conf").display().to_string()),
                (
                    "MUNGE_SOCKET",
                    dir.join("munge/socket").display().to_string(),
                ),
            ],
        };
        assert!(
            o.status.success(),
            "the Slurm cluster did not start:\n{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        cluster
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        for pid in ["slurmd.pid", "slurmctld.pid", "munge/munged.pid"] {
            if let Ok(p) = fs::read_to_string(self.dir.join(pid)) {
                let _ = Command::new("kill").arg(p.trim()).status();
            }
        }
        std::thread::sleep(Duration::from_secs(1));
    }
}

/// Why the Slurm test cannot run here, if it cannot.
fn slurm_missing() -> Option<String> {
    for tool in ["sbatch", "slurmctld", "slurmd", "munged", "scontrol"] {
        let found = Command::new("sh")
            .args(["-c", &format!("command -v {tool}")])
            .output()
            .is_ok_and(|o| o.status.success());
        if !found {
            return Some(format!(
                "no {tool} (Debian's slurm-wlm and munge, which .ci/run installs)"
            ));
        }
    }
    let uid = Command::new("id").arg("-u").output().unwrap();
    if String::from_utf8_lossy(&uid.stdout).trim() != "0" {
        return Some("not root (the single-node cluster's daemons run as root)".into());
    }
    None
}

fn wait_for(what: &str, limit: Duration, mut done: impl FnMut() -> bool) {
    let start = Instant::now();
    while !done() {
        assert!(start.elapsed() < limit, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The README's array job on a real Slurm cluster; one task is requeued (SIGTERM, then
/// back into the queue) while it is halfway through its chunk, as preemption does. Every
/// frame must then exist, decode and equal the single-process result, no temporary file
/// may be left, and `awam report` must find the shot complete.
#[test]
fn slurm_array_job_survives_a_requeue() {
    if let Some(why) = slurm_missing() {
        eprintln!("Slurm test skipped: {why}");
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let shotdir = d.path().join("shot");
    // 8 × 8 tiles: 1024 × 768 frames, about a second per chunk of three
    shot(&shotdir, 8);
    let single = single_process(&shotdir);
    fs::write(shotdir.join("denoise.sbatch"), sbatch_script()).unwrap();
    let submit = blocks("sh")
        .into_iter()
        .find(|b| b.contains("sbatch --wait denoise.sbatch"))
        .expect("the README's submit example");

    let cluster = Cluster::start(&d.path().join("cluster"));
    let out = fs::File::create(d.path().join("submit.out")).unwrap();
    let mut child = sh(&shotdir, &submit, &cluster.env)
        .stdout(out)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // task 1 (frames 1004-1006): requeued once it has finished one frame of its three
    let log = shotdir.join("logs/denoise_1.jsonl");
    wait_for("task 1's first frame", Duration::from_secs(300), || {
        fs::read_to_string(&log).is_ok_and(|l| l.contains("\"status\": \"done\""))
    });
    let job = fs::read_to_string(d.path().join("submit.out"))
        .unwrap()
        .split_whitespace()
        .find_map(|w| w.parse::<u64>().ok())
        .expect("sbatch printed the job id");
    let rq = Command::new("scontrol")
        .args(["requeue", &format!("{job}_1")])
        .envs(cluster.env.iter().map(|(k, v)| (k, v)))
        .output()
        .unwrap();
    assert!(
        rq.status.success(),
        "{}",
        String::from_utf8_lossy(&rq.stderr)
    );
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "the job never ended"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    let mut err = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
    let report = fs::read_to_string(d.path().join("submit.out")).unwrap();
    assert!(status.success(), "submit example failed: {report}\n{err}");
    drop(cluster);

    // the requeue stopped task 1 halfway, and its rerun finished only what was left
    let text = fs::read_to_string(&log).unwrap();
    let task_log = fs::read_to_string(shotdir.join("logs/denoise_1.log")).unwrap();
    assert!(
        task_log.contains("terminated (SIGTERM)"),
        "task 1 was not stopped while it ran:\n{task_log}"
    );
    assert!(text.contains("\"status\": \"stopped\""), "{text}");
    let first_run_done = text
        .split("\"status\": \"stopped\"")
        .next()
        .unwrap()
        .matches("\"status\": \"done\"")
        .count();
    assert!((1..3).contains(&first_run_done), "{text}");
    assert_eq!(
        text.matches("\"status\": \"skipped\"").count(),
        first_run_done,
        "the rerun skips exactly the frames the first run finished:\n{text}"
    );
    // every frame, whole, the same bytes as one process makes, and nothing else
    same_frames(&shotdir.join("denoised"), &single, FIRST..=LAST);
    assert!(report.contains("12 frames"), "{report}");
    assert!(
        report.contains("complete: every frame is done or skipped"),
        "{report}"
    );
    // task 1's first-run frames count as done: a done run outranks the rerun's skip
    assert!(
        report.contains(": 12 done, 0 skipped, 0 failed, 0 stopped, 0 missing"),
        "{report}"
    );
}
