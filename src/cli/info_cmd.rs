//! `awam info`: what a file holds and what `awam denoise` would make of it, from its
//! headers alone, so that a batch can be checked before it runs.

use super::args::InfoArgs;
use super::files::check_format;
use super::json::json_str;
use crate::io::{self, FileInfo};
use anyhow::Context;
use std::fmt::Write as _;
use std::path::Path;
use std::process::ExitCode;

fn group_name(name: &str) -> String {
    if name.is_empty() {
        "(bare channels)".into()
    } else {
        name.to_string()
    }
}

/// The text of one file's report.
fn text(path: &Path, info: &FileInfo) -> String {
    let mut s = format!("{}: {}\n", path.display(), info.format.name());
    for (i, p) in info.parts.iter().enumerate() {
        let name = p
            .name
            .as_deref()
            .map_or_else(String::new, |n| format!(" '{n}'"));
        let _ = writeln!(
            s,
            "  part {i}{name}: {}x{}, {}, {}",
            p.width, p.height, p.compression, p.blocks
        );
        for g in info.groups.iter().filter(|g| g.part == i) {
            let beauty = info.beauty.as_deref().is_ok_and(|b| b == g.name);
            let role = if beauty {
                "  <- beauty".to_string()
            } else {
                let used = info.passes.iter().find(|(_, n)| *n == g.name);
                let over = info.passed_over.iter().find(|(_, n)| *n == g.name);
                match (used, over) {
                    (Some((k, _)), _) => format!("  <- {}", k.name()),
                    (None, Some((k, _))) => {
                        format!("  <- not used as {}: lacks its channels", k.name())
                    }
                    (None, None) => String::new(),
                }
            };
            let ch: Vec<String> = g.channels.iter().map(|(c, t)| format!("{c} {t}")).collect();
            let _ = writeln!(s, "    {}: {}{role}", group_name(&g.name), ch.join(", "));
        }
    }
    match &info.beauty {
        Ok(b) => {
            let _ = writeln!(s, "  beauty: {}", group_name(b));
        }
        Err(e) => {
            let _ = writeln!(s, "  beauty: none ({e})");
        }
    }
    let passes: Vec<String> = info
        .passes
        .iter()
        .map(|(k, g)| {
            let when = if *k == crate::io::PassKind::Motion {
                " (with --temporal)"
            } else {
                ""
            };
            format!("{} {}{when}", k.name(), group_name(g))
        })
        .collect();
    let _ = writeln!(
        s,
        "  passes (--aux auto): {}",
        if passes.is_empty() {
            "none".to_string()
        } else {
            passes.join(", ")
        }
    );
    s
}

/// The JSON record of one file's report.
fn json(path: &Path, info: &FileInfo) -> String {
    let parts: Vec<String> = info
        .parts
        .iter()
        .map(|p| {
            format!(
                "{{\"name\": {}, \"width\": {}, \"height\": {}, \"compression\": {}, \"blocks\": {}}}",
                p.name.as_deref().map_or("null".into(), json_str),
                p.width,
                p.height,
                json_str(&p.compression),
                json_str(&p.blocks)
            )
        })
        .collect();
    let groups: Vec<String> = info
        .groups
        .iter()
        .map(|g| {
            let ch: Vec<String> = g
                .channels
                .iter()
                .map(|(c, t)| format!("{{\"name\": {}, \"type\": {}}}", json_str(c), json_str(t)))
                .collect();
            format!(
                "{{\"name\": {}, \"part\": {}, \"channels\": [{}]}}",
                json_str(&g.name),
                g.part,
                ch.join(", ")
            )
        })
        .collect();
    let (beauty, error) = match &info.beauty {
        Ok(b) => (json_str(b), "null".to_string()),
        Err(e) => ("null".to_string(), json_str(e)),
    };
    format!(
        "{{\"file\": {}, \"format\": {}, \"parts\": [{}], \"groups\": [{}], \"beauty\": {beauty}, \"beauty_error\": {error}, \"passes\": {}, \"passed_over\": {}}}",
        json_str(&path.display().to_string()),
        json_str(info.format.name()),
        parts.join(", "),
        groups.join(", "),
        by_kind(&info.passes),
        by_kind(&info.passed_over)
    )
}

/// A JSON object of pass kind → group name: `{"albedo": "albedo", "normal": "N"}`.
fn by_kind(list: &[(crate::io::PassKind, String)]) -> String {
    let entries: Vec<String> = list
        .iter()
        .map(|(k, g)| format!("{}: {}", json_str(k.name()), json_str(g)))
        .collect();
    format!("{{{}}}", entries.join(", "))
}

pub(super) fn run(args: &InfoArgs) -> anyhow::Result<ExitCode> {
    for f in &args.files {
        check_format(f)?;
    }
    let mut failed = false;
    for (i, f) in args.files.iter().enumerate() {
        match io::info(f, args.layer.as_deref())
            .with_context(|| format!("can't read {}", f.display()))
        {
            Ok(info) if args.json => println!("{}", json(f, &info)),
            Ok(info) => {
                if i > 0 {
                    println!();
                }
                print!("{}", text(f, &info));
            }
            Err(e) if args.files.len() == 1 => return Err(e),
            Err(e) => {
                eprintln!("awam: error: {e:#}");
                failed = true;
            }
        }
    }
    Ok(if failed {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}
