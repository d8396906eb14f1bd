//! Prints what a fuzz input stands for, to read a finding:
//! `cargo run --example show_input -- <target> <file>` in fuzz/.
//!
//! denoise: the method and the image (size, layout, transfer, how many samples are not
//! finite, negative or above 1e30); exr_decode/png_decode: what awam decodes; batch_plan:
//! the NUL-separated fields.

#[path = "../../tests/fuzz_checks/mod.rs"]
mod fuzz_checks;

use fuzz_checks::Bytes;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let [_, target, file] = &args[..] else {
        eprintln!("usage: show_input <target> <file>");
        std::process::exit(2);
    };
    let data = std::fs::read(file).expect("read the input");
    match target.as_str() {
        "denoise" => {
            let mut r = Bytes::new(&data);
            let method = fuzz_checks::method_from(&mut r);
            let img = fuzz_checks::image_from(&mut r);
            println!("{method:?}\nvalidate: {:?}", method.validate());
            println!(
                "{}x{} {} {:?}",
                img.width,
                img.height,
                img.layout_name(),
                img.transfer
            );
            for (name, p) in img
                .color
                .iter()
                .enumerate()
                .map(|(c, p)| (format!("colour {c}"), p))
                .chain(img.alpha.iter().map(|p| ("alpha".to_string(), p)))
            {
                let count = |f: fn(f32) -> bool| p.iter().filter(|&&v| f(v)).count();
                println!(
                    "{name}: non-finite {} negative {} above 1e30 {} subnormal {}",
                    count(|v| !v.is_finite()),
                    count(|v| v < 0.0),
                    count(|v| v.abs() > 1e30 && v.is_finite()),
                    count(|v| v.is_subnormal())
                );
            }
        }
        "exr_decode" | "png_decode" => {
            let ext = if target == "exr_decode" { "exr" } else { "png" };
            let path = std::env::temp_dir().join(format!("show_input.{ext}"));
            std::fs::write(&path, &data).unwrap();
            match fuzz_checks::read(&path) {
                Ok(d) => {
                    let img = &d.image;
                    println!(
                        "{}x{} {} {:?}",
                        img.width,
                        img.height,
                        img.layout_name(),
                        img.transfer
                    );
                    match &d.source {
                        awam::io::Source::Exr(s) => println!(
                            "EXR, sample types {:?}, compression {:?}",
                            s.sample_types(),
                            s.compression()
                        ),
                        awam::io::Source::Png { bit_depth } => println!("PNG, {bit_depth}-bit"),
                    }
                    if let Ok(meta) = exr::meta::MetaData::read_from_file(&path, false) {
                        for (i, h) in meta.headers.iter().enumerate() {
                            println!(
                                "part {i}: {:?} {:?} channels {:?} custom attributes {}",
                                h.layer_size,
                                h.blocks,
                                h.channels
                                    .list
                                    .iter()
                                    .map(|c| (c.name.to_string(), c.sample_type))
                                    .collect::<Vec<_>>(),
                                h.own_attributes.other.len() + h.shared_attributes.other.len()
                            );
                        }
                    }
                }
                Err(e) => println!("refused: {e}"),
            }
            let _ = std::fs::remove_file(&path);
        }
        _ => {
            for (i, f) in data.split(|&b| b == 0).enumerate() {
                println!("field {i}: {:?}", String::from_utf8_lossy(f));
            }
        }
    }
}
