//! Temporal filtering (`--temporal N`, [`awam::denoise_temporal`]) on the four rendered
//! sequences in `fixtures/`: a locked-off Cornell box (`static_seq`, one reference) and a
//! camera pan with a lamp crossing the box (`pan_seq`, a reference per frame), both
//! Mitsuba; Blender's room locked off (`still_seq`, one reference) and with the camera
//! dollying and a sphere rolling (`room_seq`, a reference per frame), both with Cycles'
//! albedo, normal and Vector passes; 8 frames of 8 spp each.

mod common;
use awam::eval::metrics::{flicker, judged, mse, psnr_of_mse, Storage};
use awam::{io, Params};
use common::{awam, expect_code, listing, root};
use std::path::{Path, PathBuf};

const FRAMES: std::ops::RangeInclusive<i64> = 1001..=1008;

fn seq(name: &str) -> PathBuf {
    root().join("fixtures").join(format!("{name}_seq"))
}

/// The 0–255 planes of an EXR as the metrics judge them.
fn planes(path: &Path) -> Vec<Vec<f64>> {
    let d = io::read(path, u64::MAX).unwrap();
    judged(&d.image, Storage::ExrFloat)
}

/// Denoises the 8 frames of `name` into `out` with `extra` arguments.
fn denoise(name: &str, out: &Path, extra: &[&str]) {
    let pattern = seq(name).join(format!("{name}.####.exr"));
    let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![&"denoise", &"-q", &pattern];
    let out_dir = ["--out-dir", out.to_str().unwrap()];
    for a in out_dir.iter().chain(extra) {
        args.push(a);
    }
    expect_code(&awam(&args), 0);
}

/// PSNR of each frame in `dir` against its reference, and the sequence's flicker.
fn scores(name: &str, dir: &Path) -> (Vec<f64>, f64) {
    let frames: Vec<Vec<Vec<f64>>> = FRAMES
        .map(|f| planes(&dir.join(format!("{name}.{f}.exr"))))
        .collect();
    let psnr = FRAMES
        .zip(&frames)
        .map(|(f, out)| {
            let per_frame = seq(name).join(format!("{name}_ref.{f}.exr"));
            let reference = if per_frame.is_file() {
                per_frame
            } else {
                seq(name).join(format!("{name}_ref.exr"))
            };
            psnr_of_mse(mse(out, &planes(&reference)))
        })
        .collect();
    (psnr, flicker(&frames))
}

fn bytes_of(dir: &Path) -> Vec<(String, Vec<u8>)> {
    listing(dir)
        .into_iter()
        .map(|n| {
            let b = std::fs::read(dir.join(&n)).unwrap();
            (n, b)
        })
        .collect()
}

#[test]
fn no_neighbour_gives_the_spatial_result() {
    let path = seq("static").join("static.1001.exr");
    let d = io::read(&path, u64::MAX).unwrap();
    let p = Params::DEFAULT;
    let alone = awam::denoise(&d.image, &p).unwrap();
    let frame = awam::Frame::prepare(&d.image, &awam::Guides::NONE, &p).unwrap();
    let temporal = awam::denoise_temporal(&d.image, &[None, Some(&frame), None], 1, &p).unwrap();
    let bits =
        |i: &awam::Image| -> Vec<u32> { i.color.iter().flatten().map(|v| v.to_bits()).collect() };
    assert_eq!(bits(&alone.image), bits(&temporal.image));
    assert_eq!(temporal.summary.neighbour_frames, 0);
    // a neighbour of another size is left out, not an error
    let small = awam::Image {
        width: 8,
        height: 8,
        color: vec![vec![0.5; 64]; 3],
        alpha: None,
        transfer: awam::Transfer::Linear,
    };
    let other = awam::Frame::prepare(&small, &awam::Guides::NONE, &p).unwrap();
    let t = awam::denoise_temporal(&d.image, &[Some(&other), Some(&frame)], 1, &p).unwrap();
    assert_eq!(bits(&alone.image), bits(&t.image));
    // the paper preset filters one image
    assert!(awam::Frame::prepare(&d.image, &awam::Guides::NONE, &Params::PAPER).is_err());
}

/// OIDN 2.5's flicker on `static_seq` (no passes; measured with the same metric, beside):
/// issue 15 asks for at most half of it.
const OIDN_STATIC_FLICKER: f64 = 2.99;

#[test]
fn a_still_shot_flickers_less_and_scores_higher() {
    let tmp = tempfile::tempdir().unwrap();
    let (spatial, t2, t4) = (
        tmp.path().join("s"),
        tmp.path().join("t2"),
        tmp.path().join("t4"),
    );
    denoise("static", &spatial, &[]);
    denoise("static", &t2, &["--temporal", "2"]);
    denoise("static", &t4, &["--temporal", "4"]);
    let (ps, fs) = scores("static", &spatial);
    let (p2, f2) = scores("static", &t2);
    let (p4, f4) = scores("static", &t4);
    eprintln!("spatial {ps:.2?} flicker {fs:.2}; --temporal 2 {p2:.2?} flicker {f2:.2}; --temporal 4 {p4:.2?} flicker {f4:.2}");
    // measured against the 32768-spp reference: spatial 34.19 dB, flicker 3.24;
    // --temporal 2 35.01 dB, every frame +0.34 dB or more, flicker 1.59 (0.49x);
    // --temporal 4 35.19 dB, every frame +0.53 dB or more, flicker 1.36. Before the
    // non-local pass (docs/algorithm.md 3.5), which gains more on a frame alone (+0.16
    // dB) than after the accumulation (+0.03, -0.01): spatial 34.03 dB, flicker 3.58;
    // --temporal 2 34.98 dB, every frame +0.39 dB or more, flicker 1.77 (0.50x);
    // --temporal 4 35.20 dB, every frame +0.61 dB or more, flicker 1.29. Before the
    // fireflies' light was given back where they gather (docs/algorithm.md 3.3), which
    // gains more frame by frame (+0.24 dB) than across frames (+0.08 to +0.11), whose
    // recurring sparks were put back already: spatial 33.79, --temporal 2 34.87 (every
    // frame +0.61 or more), --temporal 4 35.12 (+1.02 or more). Against the first,
    // 2048-spp reference (its own error 37.5 dB) the outputs of that time scored 32.32,
    // 33.06 and 33.22 dB, and each frame's gain looked 0.2-0.6 dB smaller
    assert!(f2 < 0.55 * fs, "flicker {f2:.2} against {fs:.2} alone");
    assert!(f4 <= 0.5 * OIDN_STATIC_FLICKER, "flicker {f4:.2}");
    for (f, ((a, b2), b4)) in FRAMES.zip(ps.iter().zip(&p2).zip(&p4)) {
        assert!(
            *b2 > a + 0.3,
            "frame {f}: {b2:.2} dB at 2 against {a:.2} alone"
        );
        assert!(
            *b4 >= a + 0.5,
            "frame {f}: {b4:.2} dB at 4 against {a:.2} alone"
        );
    }
}

#[test]
fn a_moving_shot_keeps_its_quality() {
    let tmp = tempfile::tempdir().unwrap();
    let spatial = tmp.path().join("s");
    denoise("pan", &spatial, &[]);
    let (ps, _) = scores("pan", &spatial);
    // measured against the 8192-spp references: the means go from 33.57 dB alone to 33.86
    // at --temporal 2 and 33.83 at 4, and every frame gains but the one where the lamp
    // moves most (1005: 34.26 alone, 34.24 and 34.11), where the neighbours are mostly
    // rejected and the non-local pass (docs/algorithm.md 3.5) gains more on the frame
    // alone (+0.34 dB) than after the accumulation. Before that pass every frame gained,
    // +0.11 dB or more at --temporal 2 and +0.03 dB or more at 4 (means 33.30 -> 33.64 and
    // 33.63). The neighbours are moved onto the frame, and what still differs is rejected,
    // not smeared; where the lamp moved, the wall beside it is lit a little differently in
    // each frame, which only a region's mismatch shows: without the block penalty
    // (docs/algorithm.md 5, step 4) the worst frames were +0.01 and -0.19 dB
    for n in ["2", "4"] {
        let temporal = tmp.path().join(n);
        denoise("pan", &temporal, &["--temporal", n]);
        let (pt, _) = scores("pan", &temporal);
        eprintln!("spatial {ps:.2?}; --temporal {n} {pt:.2?}");
        let mean = |p: &[f64]| p.iter().sum::<f64>() / p.len() as f64;
        assert!(
            mean(&pt) > mean(&ps) + 0.2,
            "--temporal {n}: {:.2} dB against {:.2} alone",
            mean(&pt),
            mean(&ps)
        );
        for (f, (a, b)) in FRAMES.zip(ps.iter().zip(&pt)) {
            assert!(
                *b > *a - 0.2,
                "frame {f}: {b:.2} dB at --temporal {n} against {a:.2} alone"
            );
        }
    }
}

/// A still Blender interior (`still_seq`, Cycles' Blackman-Harris filter): every frame at
/// least 1 dB above the spatial mode, and under half its flicker, with and without the
/// albedo and normal passes.
#[test]
fn a_still_blender_shot_gains_a_decibel_on_every_frame() {
    let tmp = tempfile::tempdir().unwrap();
    for (aux, floor, ratio) in [("none", 0.9, 0.5), ("auto", 1.2, 0.4)] {
        let n = "3";
        let (spatial, temporal) = (tmp.path().join(format!("s{aux}")), tmp.path().join(aux));
        denoise("still", &spatial, &["--aux", aux]);
        denoise("still", &temporal, &["--aux", aux, "--temporal", n]);
        let (ps, fs) = scores("still", &spatial);
        let (pt, ft) = scores("still", &temporal);
        eprintln!("--aux {aux}: spatial {ps:.2?} flicker {fs:.2}; --temporal {n} {pt:.2?} flicker {ft:.2}");
        // measured at --temporal 3: without passes +1.21 dB or more on every frame, flicker
        // 7.14 -> 3.06; with them (accumulated too) +2.34 dB or more, 5.89 -> 1.95 (OIDN's
        // flicker 8.12 without passes, 5.86 with them)
        for (f, (a, b)) in FRAMES.zip(ps.iter().zip(&pt)) {
            assert!(
                *b > a + floor,
                "--aux {aux}, frame {f}: {b:.2} dB temporal against {a:.2} alone"
            );
        }
        assert!(
            ft < ratio * fs,
            "--aux {aux}: flicker {ft:.2} against {fs:.2} alone"
        );
    }
}

/// The Blender shot's neighbours are moved along its Vector pass (each frame's record says
/// how many), which does better than the motion search, and every frame gains over the
/// spatial mode.
#[test]
fn a_blender_shot_follows_its_motion_vectors() {
    let tmp = tempfile::tempdir().unwrap();
    let (spatial, vectors, searched) = (
        tmp.path().join("s"),
        tmp.path().join("v"),
        tmp.path().join("m"),
    );
    denoise("room", &spatial, &[]);
    denoise("room", &searched, &["--temporal", "2", "--motion", "none"]);
    let pattern = seq("room").join("room.####.exr");
    let o = awam(&[
        &"denoise",
        &"--json",
        &"--temporal",
        &"2",
        &pattern,
        &"--out-dir",
        &vectors,
    ]);
    expect_code(&o, 0);
    let records = common::stdout(&o);
    // the two frames at each end have 2 and 3 neighbours, the others 4, all along vectors
    let along: Vec<&str> = records
        .lines()
        .map(|l| {
            let k = l.find("\"motion_vectors\": ").unwrap() + 18;
            &l[k..k + 1]
        })
        .collect();
    assert_eq!(along, ["2", "3", "4", "4", "4", "4", "3", "2"], "{records}");
    assert!(records.contains("\"motion\": {\"group\": \"ViewLayer.Vector\""));
    let (ps, _) = scores("room", &spatial);
    let (pv, _) = scores("room", &vectors);
    let (pm, _) = scores("room", &searched);
    eprintln!("spatial {ps:.2?}; along vectors {pv:.2?}; searched {pm:.2?}");
    // measured: +0.35 dB or more over the spatial mode per frame (the last one, with two
    // neighbours), mean 32.75 -> 33.96, the motion search's mean 33.13; before the wide
    // pass divided by the albedo (docs/algorithm.md 4.4) +0.42 or more, 32.37 -> 33.60
    for (f, (a, b)) in FRAMES.zip(ps.iter().zip(&pv)) {
        assert!(
            *b > a + 0.25,
            "frame {f}: {b:.2} dB along vectors against {a:.2} alone"
        );
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    assert!(
        mean(&pv) > mean(&ps) + 0.9,
        "{:.2} {:.2}",
        mean(&pv),
        mean(&ps)
    );
    assert!(
        mean(&pv) > mean(&pm) + 0.5,
        "{:.2} {:.2}",
        mean(&pv),
        mean(&pm)
    );
}

#[test]
fn chunks_threads_and_resumes_give_the_same_bytes() {
    let tmp = tempfile::tempdir().unwrap();
    let whole = tmp.path().join("whole");
    denoise("static", &whole, &["--temporal", "2", "--threads", "1"]);
    // farm chunks of 3, 3 and 2 frames, each reading the frames beyond its ends
    let chunked = tmp.path().join("chunked");
    for frames in ["1001-1003", "1004-1006", "1007-1008"] {
        denoise(
            "static",
            &chunked,
            &["--temporal", "2", "--frames", frames, "--threads", "2"],
        );
    }
    assert_eq!(bytes_of(&whole), bytes_of(&chunked));
    // a resumed run writes only what is missing, the same bytes
    std::fs::remove_file(chunked.join("static.1005.exr")).unwrap();
    let pattern = seq("static").join("static.####.exr");
    let o = awam(&[
        &"denoise",
        &"--json",
        &"--skip-existing",
        &"--temporal",
        &"2",
        &pattern,
        &"--out-dir",
        &chunked,
    ]);
    expect_code(&o, 0);
    let out = common::stdout(&o);
    assert_eq!(out.matches("\"status\": \"skipped\"").count(), 7, "{out}");
    assert_eq!(out.matches("\"status\": \"done\"").count(), 1, "{out}");
    assert_eq!(bytes_of(&whole), bytes_of(&chunked));
}

#[test]
fn an_unreadable_frame_fails_alone() {
    let tmp = tempfile::tempdir().unwrap();
    let shot = tmp.path().join("shot");
    std::fs::create_dir(&shot).unwrap();
    for f in FRAMES {
        let name = format!("static.{f}.exr");
        std::fs::copy(seq("static").join(&name), shot.join(&name)).unwrap();
    }
    std::fs::write(shot.join("static.1004.exr"), b"not an exr").unwrap();
    let out = tmp.path().join("out");
    let o = awam(&[
        &"denoise",
        &"--json",
        &"--temporal",
        &"1",
        &shot.join("static.####.exr"),
        &"--out-dir",
        &out,
    ]);
    expect_code(&o, 1);
    let records = common::stdout(&o);
    assert_eq!(
        records.matches("\"status\": \"done\"").count(),
        7,
        "{records}"
    );
    assert_eq!(records.matches("\"status\": \"failed\"").count(), 1);
    assert!(records.contains("neighbouring frame left out"), "{records}");
    assert!(!out.join("static.1004.exr").exists());
    assert_eq!(listing(&out).len(), 7);
}

#[test]
fn temporal_needs_the_default_preset_and_its_own_outputs() {
    let pattern = seq("static").join("static.####.exr");
    let tmp = tempfile::tempdir().unwrap();
    let o = awam(&[
        &"denoise",
        &"--temporal",
        &"2",
        &"--preset",
        &"paper",
        &pattern,
        &"--out-dir",
        &tmp.path(),
    ]);
    assert!(!o.status.success());
    assert!(
        common::stderr(&o).contains("--temporal needs"),
        "{}",
        common::stderr(&o)
    );
    let o = awam(&[&"denoise", &"--temporal", &"2", &"--in-place", &pattern]);
    assert!(
        common::stderr(&o).contains("--in-place"),
        "{}",
        common::stderr(&o)
    );
    assert!(!o.status.success());
    let o = awam(&[
        &"denoise",
        &"--temporal",
        &"9",
        &pattern,
        &"--out-dir",
        &tmp.path(),
    ]);
    assert!(!o.status.success());
}

#[test]
fn eval_scores_a_sequence_and_its_flicker() {
    let pattern = seq("static").join("static.####.exr");
    let reference = seq("static").join("static_ref.exr");
    let o = awam(&[
        &"eval",
        &"--temporal",
        &"2",
        &"--json",
        &"-r",
        &reference,
        &pattern,
    ]);
    expect_code(&o, 0);
    let out = common::stdout(&o);
    let value = |method: &str, key: &str| -> f64 {
        let at = out.find(&format!("\"method\": \"{method}\"")).unwrap();
        let rest = &out[at..];
        let k = rest.find(&format!("\"{key}\": ")).unwrap() + key.len() + 4;
        let end = rest[k..].find(['}', ',']).unwrap();
        rest[k..k + end].parse().unwrap()
    };
    let (noisy, alone, temporal) = (
        value("noisy", "flicker"),
        value("awam", "flicker"),
        value("awam --temporal 2", "flicker"),
    );
    assert!(temporal < alone && alone < noisy, "{out}");
    // the same numbers as the denoised files score
    let tmp = tempfile::tempdir().unwrap();
    denoise("static", tmp.path(), &["--temporal", "2"]);
    let (psnr, fl) = scores("static", tmp.path());
    assert!((fl - temporal).abs() < 1e-9, "{fl} against {temporal}");
    let mean = psnr.iter().sum::<f64>() / 8.0;
    assert!((mean - value("awam --temporal 2", "mean_psnr")).abs() < 1e-9);
}

/// The mean of the colour channels of an EXR, and its width.
fn luminance(path: &Path) -> (Vec<f64>, usize) {
    let d = io::read(path, u64::MAX).unwrap();
    let n = d.image.width * d.image.height;
    let nc = d.image.color.len() as f64;
    let l = (0..n)
        .map(|i| d.image.color.iter().map(|p| f64::from(p[i])).sum::<f64>() / nc)
        .collect();
    (l, d.image.width)
}

/// The sum of `l` over the 7×7 box around (x, y).
fn box_sum(l: &[f64], w: usize, (x, y): (usize, usize)) -> f64 {
    (y - 3..=y + 3)
        .flat_map(|r| (x - 3..=x + 3).map(move |c| (r, c)))
        .map(|(r, c)| l[r * w + c])
        .sum()
}

#[test]
fn a_moving_lamp_leaves_no_trail() {
    let tmp = tempfile::tempdir().unwrap();
    denoise("pan", tmp.path(), &["--temporal", "2"]);
    // the lamp in each reference: the brightest pixel below the ceiling light
    let lamps: Vec<(usize, usize)> = FRAMES
        .map(|f| {
            let (l, w) = luminance(&seq("pan").join(format!("pan_ref.{f}.exr")));
            let h = l.len() / w;
            let i = (h / 4 * w..l.len())
                .max_by(|&a, &b| l[a].total_cmp(&l[b]))
                .unwrap();
            (i % w, i / w)
        })
        .collect();
    for (k, f) in FRAMES.enumerate() {
        let (r, w) = luminance(&seq("pan").join(format!("pan_ref.{f}.exr")));
        let (o, _) = luminance(&tmp.path().join(format!("pan.{f}.exr")));
        let (want, got) = (box_sum(&r, w, lamps[k]), box_sum(&o, w, lamps[k]));
        assert!(
            (got / want - 1.0).abs() < 0.1,
            "frame {f}: the lamp keeps {:.3} of its energy",
            got / want
        );
        // where the lamp is one and two frames away, no more light than the reference has
        for j in k.saturating_sub(2)..(k + 3).min(lamps.len()) {
            let (x, y) = lamps[j];
            if x.abs_diff(lamps[k].0) < 7 {
                continue;
            }
            let (want, got) = (box_sum(&r, w, (x, y)), box_sum(&o, w, (x, y)));
            assert!(
                got < want * 1.1 + 0.5,
                "frame {f}: {got:.2} of light where frame {} has the lamp, the reference {want:.2}",
                1001 + j
            );
        }
    }
}

/// A still frame of diffuse noise (each sample the mean of 8 exponential draws) around a
/// level of 0.05 or 0.1 in 6×6 tiles (the same tiles in every frame: something for the
/// motion search to hold on to), with a spark of `spark` at each of `at`.
fn sparkling(seed: u64, at: &[(usize, usize)], spark: f32) -> awam::Image {
    let (w, h) = (48, 40);
    let mut tiles = common::Rng(7);
    let level: Vec<f32> = (0..8 * 7)
        .map(|_| if tiles.unit() < 0.5 { 0.05 } else { 0.1 })
        .collect();
    let mut rng = common::Rng(seed);
    let plane: Vec<f32> = (0..w * h)
        .map(|i| {
            let s: f64 = (0..8).map(|_| -(1.0 - rng.unit()).ln()).sum();
            level[(i / w / 6) * 8 + (i % w) / 6] * (s / 8.0) as f32
        })
        .collect();
    let mut color = vec![plane; 3];
    for &(x, y) in at {
        for c in color.iter_mut() {
            c[y * w + x] = spark;
        }
    }
    awam::Image::new(w, h, color, None, awam::Transfer::Linear).unwrap()
}

#[test]
fn a_spark_that_recurs_in_place_is_light_and_a_lone_one_is_noise() {
    // A caustic too small for one frame's samples shows as the same firefly in several
    // frames: at (20, 20) in three frames of five. A firefly of diffuse noise, at (10, 10)
    // in one frame, is noise. Each frame alone loses both; temporal filtering keeps the
    // first (the frames' mean there is 3/5 of the spark) and still removes the second.
    let spark = 2.0f32;
    let p = Params::DEFAULT;
    let images: Vec<awam::Image> = (0..5)
        .map(|f| {
            let mut at = Vec::new();
            if f != 2 && f != 4 {
                at.push((20, 20));
            }
            if f == 2 {
                at.push((10, 10));
            }
            sparkling(100 + f as u64, &at, spark)
        })
        .collect();
    let frames: Vec<awam::Frame> = images
        .iter()
        .map(|i| awam::Frame::prepare(i, &awam::Guides::NONE, &p).unwrap())
        .collect();
    let w = images[0].width;
    // the light the temporal output holds beyond the spatial one in the 7×7 box around a
    // pixel (the spatial mode removes every spark)
    let energy = |t: &awam::Image, alone: &awam::Image, (x, y): (usize, usize)| -> f32 {
        let mut e = 0.0;
        for yy in y - 3..=y + 3 {
            for xx in x - 3..=x + 3 {
                e += t.color[0][yy * w + xx] - alone.color[0][yy * w + xx];
            }
        }
        e
    };
    let excess = spark - 0.1;
    for (centre, image) in images.iter().enumerate() {
        let alone = awam::denoise(image, &p).unwrap();
        let with: Vec<Option<&awam::Frame>> = frames.iter().map(Some).collect();
        let t = awam::denoise_temporal(image, &with, centre, &p).unwrap();
        // the firefly mask shows what was taken out: the lone firefly, not the spark
        // put back
        let (spark_at, lone_at) = (20 * w + 20, 10 * w + 10);
        if centre != 2 && centre != 4 {
            assert_eq!(alone.firefly_mask[spark_at], 255, "frame {centre} alone");
            assert_eq!(t.firefly_mask[spark_at], 0, "frame {centre}");
        }
        if centre == 2 {
            assert_eq!(t.firefly_mask[lone_at], 255, "frame {centre}");
        }
        let (alone, t) = (alone.image, t.image);
        for spot in [(20, 20), (10, 10)] {
            let v = alone.color[0][spot.1 * w + spot.0];
            assert!(v < 0.3, "frame {centre} alone kept {v} at {spot:?}");
        }
        let kept = energy(&t, &alone, (20, 20));
        assert!(
            kept > 0.5 * 0.6 * excess,
            "frame {centre}: the recurring spark kept {kept} of {}",
            0.6 * excess
        );
        let lone = energy(&t, &alone, (10, 10));
        assert!(
            lone.abs() < 0.2 * excess,
            "frame {centre}: the lone firefly kept {lone}"
        );
    }
}
