//! Batch inputs for `awam denoise`: files, folders, wildcards and frame patterns, frame
//! ranges, and output names from a template.
//!
//! - A folder stands for the `.png` and `.exr` files directly inside it, sorted by name.
//! - A file name with `*`, `?` or `[…]` is matched against its folder's files (the folder
//!   part is taken literally), for shells and farm schedulers that pass patterns quoted.
//! - A frame pattern has a run of `#` (`shot.####.exr`, one `#` per digit) or a printf
//!   field `%04d` (`%d` for no padding). With `--frames` every listed frame is expected,
//!   and a missing one is a failed frame; without it, the frames that exist are used, in
//!   frame order.
//! - Frame lists: `1001-1100`, `1001-1100x2` (every second frame), `1001`, and
//!   comma-separated combinations (`1001-1010,1050`).

use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// One frame of a batch.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Item {
    pub input: PathBuf,
    /// The frame number, for inputs that came from a frame pattern.
    pub frame: Option<i64>,
}

fn usage(msg: String) -> Error {
    Error::InvalidParameter(msg)
}

/// Parses a frame list such as `1001-1100x2,1200`.
pub fn parse_frames(spec: &str) -> Result<Vec<i64>> {
    let bad = || {
        usage(format!(
            "--frames '{spec}': expected a list like 1001-1100, 1001-1100x2 or 1,5,9"
        ))
    };
    let mut out = Vec::new();
    for part in spec.split(',').map(str::trim) {
        if part.is_empty() {
            return Err(bad());
        }
        let (range, step) = match part.split_once('x') {
            Some((r, s)) => (r, s.parse::<i64>().map_err(|_| bad())?),
            None => (part, 1),
        };
        if step < 1 {
            return Err(bad());
        }
        // a leading '-' is a negative frame number, not a range separator
        let split = range
            .char_indices()
            .skip(1)
            .find(|&(_, c)| c == '-')
            .map(|(i, _)| i);
        let (a, b) = match split {
            Some(i) => (
                range[..i].parse::<i64>().map_err(|_| bad())?,
                range[i + 1..].parse::<i64>().map_err(|_| bad())?,
            ),
            None => {
                let v = range.parse::<i64>().map_err(|_| bad())?;
                (v, v)
            }
        };
        if b < a {
            return Err(bad());
        }
        if (b - a) / step > 10_000_000 {
            return Err(usage(format!(
                "--frames '{spec}' lists more than ten million frames"
            )));
        }
        out.extend((a..=b).step_by(step as usize));
    }
    Ok(out)
}

/// A frame pattern split around its number field.
#[derive(Clone, Debug, PartialEq, Eq)]
struct FramePattern {
    prefix: String,
    suffix: String,
    /// Minimum number of digits (zero-padded).
    width: usize,
}

impl FramePattern {
    fn parse(name: &str) -> Option<FramePattern> {
        if let Some(start) = name.find('#') {
            let width = name[start..].chars().take_while(|&c| c == '#').count();
            return Some(FramePattern {
                prefix: name[..start].into(),
                suffix: name[start + width..].into(),
                width,
            });
        }
        let start = name.find('%')?;
        let rest = &name[start + 1..];
        let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
        if !rest[digits.len()..].starts_with('d') {
            return None;
        }
        let width = if digits.is_empty() {
            1
        } else {
            digits.parse().ok()?
        };
        Some(FramePattern {
            prefix: name[..start].into(),
            suffix: rest[digits.len() + 1..].into(),
            width,
        })
    }

    fn name(&self, frame: i64) -> String {
        let digits = if frame < 0 {
            format!("-{:0w$}", -frame, w = self.width)
        } else {
            format!("{frame:0w$}", w = self.width)
        };
        format!("{}{digits}{}", self.prefix, self.suffix)
    }

    /// The frame number a file name stands for, if it matches.
    fn frame_of(&self, name: &str) -> Option<i64> {
        let mid = name
            .strip_prefix(&self.prefix)?
            .strip_suffix(&self.suffix)?;
        let digits = mid.strip_prefix('-').unwrap_or(mid);
        if digits.len() < self.width
            || digits.is_empty()
            || !digits.chars().all(|c| c.is_ascii_digit())
        {
            return None;
        }
        mid.parse().ok()
    }
}

/// Shell-style wildcard match of a whole file name: `*`, `?`, `[abc]`, `[a-z]`, `[!a]`.
pub fn wildcard(pattern: &str, name: &str) -> bool {
    fn go(p: &[char], n: &[char]) -> bool {
        match p.first() {
            None => n.is_empty(),
            Some('*') => (0..=n.len()).any(|i| go(&p[1..], &n[i..])),
            Some('?') => !n.is_empty() && go(&p[1..], &n[1..]),
            Some('[') => {
                let Some(close) = p.iter().skip(1).position(|&c| c == ']').map(|i| i + 1) else {
                    return n.first() == Some(&'[') && go(&p[1..], &n[1..]);
                };
                let Some(&c) = n.first() else { return false };
                let set = &p[1..close];
                let (neg, set) = match set.first() {
                    Some('!') | Some('^') => (true, &set[1..]),
                    _ => (false, set),
                };
                let mut hit = false;
                let mut i = 0;
                while i < set.len() {
                    if i + 2 < set.len() && set[i + 1] == '-' {
                        hit |= set[i] <= c && c <= set[i + 2];
                        i += 3;
                    } else {
                        hit |= set[i] == c;
                        i += 1;
                    }
                }
                hit != neg && go(&p[close + 1..], &n[1..])
            }
            Some(&c) => n.first() == Some(&c) && go(&p[1..], &n[1..]),
        }
    }
    let p: Vec<char> = pattern.chars().collect();
    let n: Vec<char> = name.chars().collect();
    go(&p, &n)
}

fn is_image(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("png") || e.eq_ignore_ascii_case("exr"))
}

fn split(path: &Path) -> (PathBuf, String) {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    (dir, name)
}

fn list_dir(dir: &Path) -> Result<Vec<String>> {
    let mut names = Vec::new();
    for entry in
        std::fs::read_dir(dir).map_err(|e| usage(format!("can't list {}: {e}", dir.display())))?
    {
        let entry = entry?;
        if entry
            .file_type()
            .map(|t| t.is_file() || t.is_symlink())
            .unwrap_or(false)
        {
            names.push(entry.file_name().to_string_lossy().into_owned());
        }
    }
    names.sort();
    Ok(names)
}

/// Expands the command line's inputs into frames, in order. `frames` is the parsed
/// `--frames` list; giving it without a frame pattern is a usage error.
pub fn expand(inputs: &[PathBuf], frames: Option<&[i64]>) -> Result<Vec<Item>> {
    let mut items = Vec::new();
    let mut used_frames = false;
    for input in inputs {
        let (dir, name) = split(input);
        if let Some(pat) = FramePattern::parse(&name) {
            used_frames = true;
            match frames {
                Some(list) => items.extend(list.iter().map(|&f| Item {
                    input: dir.join(pat.name(f)),
                    frame: Some(f),
                })),
                None => {
                    let mut found: Vec<(i64, String)> = list_dir(&dir)?
                        .into_iter()
                        .filter_map(|n| pat.frame_of(&n).map(|f| (f, n)))
                        .collect();
                    if found.is_empty() {
                        return Err(usage(format!(
                            "no file matches the frame pattern {}",
                            input.display()
                        )));
                    }
                    found.sort();
                    items.extend(found.into_iter().map(|(f, n)| Item {
                        input: dir.join(n),
                        frame: Some(f),
                    }));
                }
            }
        } else if name.contains(['*', '?', '[']) {
            let found: Vec<String> = list_dir(&dir)?
                .into_iter()
                .filter(|n| wildcard(&name, n))
                .collect();
            if found.is_empty() {
                return Err(usage(format!("no file matches {}", input.display())));
            }
            items.extend(found.into_iter().map(|n| Item {
                input: dir.join(n),
                frame: None,
            }));
        } else if input.is_dir() {
            let found: Vec<PathBuf> = list_dir(input)?
                .into_iter()
                .map(|n| input.join(n))
                .filter(|p| is_image(p))
                .collect();
            if found.is_empty() {
                return Err(usage(format!(
                    "{} holds no .png or .exr file",
                    input.display()
                )));
            }
            items.extend(found.into_iter().map(|input| Item { input, frame: None }));
        } else {
            items.push(Item {
                input: input.clone(),
                frame: None,
            });
        }
    }
    if frames.is_some() && !used_frames {
        return Err(usage(
            "--frames needs a frame pattern among the inputs (shot.####.exr or shot.%04d.exr)"
                .into(),
        ));
    }
    Ok(items)
}

/// Placeholders of `--output`: `{dir}` the input's folder, `{name}` its file name,
/// `{stem}` the name without extension, `{ext}` the extension (without the dot), `{frame}`
/// the frame number as written in the name (or empty).
pub const PLACEHOLDERS: [&str; 5] = ["{dir}", "{name}", "{stem}", "{ext}", "{frame}"];

/// The output path of `item` from a template and/or an output folder.
pub fn output_for(item: &Item, template: Option<&str>, out_dir: Option<&Path>) -> Result<PathBuf> {
    let (dir, name) = split(&item.input);
    let p = Path::new(&name);
    let stem = p
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = p
        .extension()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let frame = item.frame.map(|f| {
        // the digits as they appear in the file name
        let digits: String = stem
            .chars()
            .rev()
            .take_while(|c| c.is_ascii_digit())
            .collect::<Vec<_>>()
            .into_iter()
            .rev()
            .collect();
        if digits.is_empty() {
            f.to_string()
        } else {
            digits
        }
    });
    let out = match template {
        Some(t) => {
            let mut rest = t.to_string();
            for ph in PLACEHOLDERS {
                let value = match ph {
                    "{dir}" => dir.display().to_string(),
                    "{name}" => name.clone(),
                    "{stem}" => stem.clone(),
                    "{ext}" => ext.clone(),
                    _ => frame.clone().unwrap_or_default(),
                };
                rest = rest.replace(ph, &value);
            }
            if let Some(i) = rest.find('{') {
                if rest[i..].contains('}') {
                    return Err(usage(format!(
                        "--output '{t}': unknown placeholder (known: {})",
                        PLACEHOLDERS.join(" ")
                    )));
                }
            }
            PathBuf::from(rest)
        }
        None => PathBuf::from(&name),
    };
    Ok(match out_dir {
        Some(d) if out.is_relative() => d.join(out),
        _ => out,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_lists() {
        assert_eq!(
            parse_frames("1001-1004").unwrap(),
            vec![1001, 1002, 1003, 1004]
        );
        assert_eq!(parse_frames("1-9x4").unwrap(), vec![1, 5, 9]);
        assert_eq!(parse_frames("7").unwrap(), vec![7]);
        assert_eq!(
            parse_frames("1-2,10,20-22x2").unwrap(),
            vec![1, 2, 10, 20, 22]
        );
        assert_eq!(parse_frames("-2-1").unwrap(), vec![-2, -1, 0, 1]);
        for bad in ["", "a-b", "5-1", "1-5x0", "1,,2", "1-5x-1"] {
            assert!(parse_frames(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn frame_patterns() {
        let p = FramePattern::parse("shot.####.exr").unwrap();
        assert_eq!(p.name(42), "shot.0042.exr");
        assert_eq!(p.frame_of("shot.1001.exr"), Some(1001));
        assert_eq!(p.frame_of("shot.10001.exr"), Some(10001));
        assert_eq!(p.frame_of("shot.101.exr"), None);
        assert_eq!(p.frame_of("shot.abcd.exr"), None);
        let q = FramePattern::parse("f_%04d.png").unwrap();
        assert_eq!(q.name(7), "f_0007.png");
        let r = FramePattern::parse("f_%d.png").unwrap();
        assert_eq!(r.name(7), "f_7.png");
        assert_eq!(r.frame_of("f_123.png"), Some(123));
        assert!(FramePattern::parse("plain.exr").is_none());
        assert!(FramePattern::parse("100%.png").is_none());
    }

    #[test]
    fn wildcards() {
        assert!(wildcard("*.exr", "a.exr"));
        assert!(!wildcard("*.exr", "a.png"));
        assert!(wildcard("shot_??.png", "shot_01.png"));
        assert!(!wildcard("shot_??.png", "shot_1.png"));
        assert!(wildcard("f[0-2].png", "f1.png"));
        assert!(!wildcard("f[!0-2].png", "f1.png"));
        assert!(wildcard("*", ""));
    }

    #[test]
    fn output_templates() {
        let item = Item {
            input: PathBuf::from("renders/shot.1001.exr"),
            frame: Some(1001),
        };
        let out =
            |t: Option<&str>, d: Option<&str>| output_for(&item, t, d.map(Path::new)).unwrap();
        assert_eq!(
            out(Some("{dir}/{stem}_dn.{ext}"), None),
            PathBuf::from("renders/shot.1001_dn.exr")
        );
        assert_eq!(out(None, Some("dn")), PathBuf::from("dn/shot.1001.exr"));
        assert_eq!(
            out(Some("{stem}.png"), Some("dn")),
            PathBuf::from("dn/shot.1001.png")
        );
        assert_eq!(
            out(Some("out/f{frame}.{ext}"), None),
            PathBuf::from("out/f1001.exr")
        );
        assert!(output_for(&item, Some("{nope}.exr"), None).is_err());
    }
}
