//! `awam eval` and `awam denoise --method` through the real binary.

mod common;
use common::{awam, expect_code, fixture, stdout};

#[test]
fn scores_inputs_as_they_are() {
    let r = fixture("cornell", "cornell_ref.png");
    let o = awam(&[
        &"eval",
        &"--reference",
        &r,
        &fixture("cornell", "cornell_0002spp.png"),
        &r,
    ]);
    expect_code(&o, 0);
    let out = stdout(&o);
    let lines: Vec<&str> = out.lines().collect();
    assert!(
        lines[0].contains("MAE") && lines[0].contains("PSNR") && lines[0].contains("SSIM"),
        "{out}"
    );
    assert!(
        lines[1].starts_with("cornell_0002spp.png") && lines[1].contains(" 2 "),
        "{out}"
    );
    // the reference against itself: MAE 0, PSNR inf, SSIM 1
    assert!(
        lines[2].contains("0.000") && lines[2].contains("inf") && lines[2].contains("1.0000"),
        "{out}"
    );
}

#[test]
fn json_and_csv_agree_with_the_library() {
    let r = fixture("checker", "checker_ref.exr");
    let i = fixture("checker", "checker_0004spp.exr");
    let json = stdout(&awam(&[&"eval", &"--reference", &r, &i, &"--json"]));
    let csv = stdout(&awam(&[&"eval", &"--reference", &r, &i, &"--csv"]));
    let reference = awam::io::read(&r, u64::MAX).unwrap();
    let input = awam::io::read(&i, u64::MAX).unwrap();
    let s = awam::eval::metrics::score(
        &input.image,
        awam::eval::metrics::Storage::of(&input.source),
        &reference.image,
        awam::eval::metrics::Storage::of(&reference.source),
    )
    .unwrap();
    assert!(json.contains(&format!("\"psnr\": {}", s.psnr)), "{json}");
    assert!(
        json.contains(&format!("\"relmse\": {}", s.relmse.unwrap())),
        "{json}"
    );
    assert!(
        json.contains(&format!("\"lowfreq\": {}", s.lowfreq)),
        "{json}"
    );
    let row = csv.lines().nth(1).unwrap();
    assert!(
        row.contains(&format!(",noisy,,{},{},{},", s.mae, s.psnr, s.ssim)),
        "{row}"
    );
    assert!(
        row.contains(&format!(",{},{},", s.relmse.unwrap(), s.lowfreq)),
        "{row}"
    );
    assert!(csv.starts_with("input,spp,method,params,mae,psnr,ssim,relmse,lowfreq,seconds\n"));
}

#[test]
fn comparison_table_plot_and_montage() {
    let d = tempfile::tempdir().unwrap();
    let (plot, montage) = (d.path().join("p.svg"), d.path().join("m.png"));
    let r = fixture("cornell", "cornell_ref.png");
    let o = awam(&[
        &"eval",
        &"--reference",
        &r,
        &fixture("cornell", "cornell_0002spp.png"),
        &fixture("cornell", "cornell_0032spp.png"),
        &"--methods",
        &"awam,median,gaussian",
        &"--tune",
        &"--plot",
        &plot,
        &"--montage",
        &montage,
        &"--crop",
        &"100,100,40,30",
    ]);
    expect_code(&o, 0);
    let out = stdout(&o);
    assert!(
        out.contains("noisy")
            && out.contains("awam")
            && out.contains("median")
            && out.contains("gaussian"),
        "{out}"
    );
    assert!(
        out.contains("seconds per frame") && out.contains("radius"),
        "{out}"
    );
    let svg = std::fs::read_to_string(&plot).unwrap();
    assert_eq!(svg.matches("<polyline").count(), 4);
    let m = image::open(&montage).unwrap();
    // 5 columns (noisy, 3 methods, reference) of 80 px, 2 rows of 60 px at zoom 2
    assert!(
        m.width() > 5 * 80 && m.height() > 2 * 60,
        "{}x{}",
        m.width(),
        m.height()
    );
}

#[test]
fn eval_usage_errors() {
    let r = fixture("cornell", "cornell_ref.png");
    let i = fixture("cornell", "cornell_0002spp.png");
    let e = expect_code(
        &awam(&[
            &"eval",
            &"--reference",
            &r,
            &i,
            &"--methods",
            &"median,wavelet",
        ]),
        2,
    );
    assert!(e.contains("wavelet"), "{e}");
    expect_code(
        &awam(&[&"eval", &"--reference", &r, &i, &"--crop", &"1,2,3,4"]),
        2,
    );
    expect_code(
        &awam(&[&"eval", &"--reference", &r, &i, &"--json", &"--csv"]),
        2,
    );
    expect_code(
        &awam(&[&"eval", &"--reference", &r, &i, &"--plot", &"x.png"]),
        2,
    );
    let e = expect_code(
        &awam(&[
            &"eval",
            &"--reference",
            &fixture("checker", "checker_ref.png"),
            &i,
            &"--methods",
            &"median",
            &"--montage",
            &"/nonexistent/m.png",
            &"--crop",
            &"250,0,20,20",
        ]),
        2,
    );
    assert!(e.contains("--crop"), "{e}");
    // a reference of another size
    let d = tempfile::tempdir().unwrap();
    let small = d.path().join("small.png");
    image::RgbImage::new(8, 8).save(&small).unwrap();
    let e = expect_code(&awam(&[&"eval", &"--reference", &small, &i]), 1);
    assert!(e.contains("reference is 8x8"), "{e}");
}

#[test]
fn denoise_with_each_baseline() {
    let d = tempfile::tempdir().unwrap();
    let i = fixture("cornell", "cornell_0008spp.exr");
    for (m, flags) in [
        ("median", vec!["--radius", "2"]),
        ("gaussian", vec!["--sigma", "0.9"]),
        ("bilateral", vec!["--sigma-color", "70"]),
        ("nlmeans", vec!["--h", "15", "--search", "11"]),
    ] {
        let out = d.path().join(format!("{m}.exr"));
        let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> =
            vec![&"denoise", &i, &"-o", &out, &"--method", &m];
        for f in &flags {
            args.push(f);
        }
        let e = expect_code(&awam(&args), 0);
        assert!(e.contains(m), "{e}");
        assert!(awam::io::read(&out, u64::MAX).is_ok());
    }
    let out = d.path().join("x.png");
    let e = expect_code(
        &awam(&[
            &"denoise",
            &i,
            &"-o",
            &out,
            &"--method",
            &"median",
            &"--sigma",
            &"2",
        ]),
        2,
    );
    assert!(e.contains("--sigma"), "{e}");
    let e = expect_code(
        &awam(&[
            &"denoise",
            &i,
            &"-o",
            &out,
            &"--method",
            &"gaussian",
            &"--window",
            &"5",
        ]),
        2,
    );
    assert!(e.contains("--window"), "{e}");
    expect_code(
        &awam(&[
            &"denoise",
            &i,
            &"-o",
            &out,
            &"--method",
            &"gaussian",
            &"--sigma",
            &"0",
        ]),
        2,
    );
    expect_code(
        &awam(&[
            &"denoise",
            &i,
            &"-o",
            &out,
            &"--method",
            &"nlmeans",
            &"--patch",
            &"4",
        ]),
        2,
    );
    expect_code(
        &awam(&[
            &"denoise",
            &i,
            &"-o",
            &out,
            &"--method",
            &"median",
            &"--mask",
            &d.path().join("m.png"),
        ]),
        2,
    );
}
