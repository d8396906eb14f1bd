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
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// One frame of a batch.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Item {
    pub input: PathBuf,
    /// The frame number, for inputs that came from a frame pattern.
    pub frame: Option<i64>,
    /// The frame pattern it came from, for the files of other frames.
    pub pattern: Option<Arc<Siblings>>,
}

/// The files of a frame pattern: its folder and the pattern.
#[derive(Debug, PartialEq, Eq)]
pub struct Siblings {
    dir: PathBuf,
    pattern: FramePattern,
}

impl Item {
    /// The file of frame `frame` of the pattern this item came from, if it came from one.
    pub fn frame_file(&self, frame: i64) -> Option<PathBuf> {
        let s = self.pattern.as_ref()?;
        Some(s.dir.join(s.pattern.name(frame)))
    }
}

fn usage(msg: String) -> Error {
    Error::InvalidParameter(msg)
}

/// Most frames one `--frames` list may name, over all its parts.
pub const MAX_FRAMES: u64 = 10_000_000;

/// Parses a frame list such as `1001-1100x2,1200`.
pub fn parse_frames(spec: &str) -> Result<Vec<i64>> {
    let bad = || {
        usage(format!(
            "--frames '{spec}': expected a list like 1001-1100, 1001-1100x2 or 1,5,9"
        ))
    };
    let too_many = || {
        usage(format!(
            "--frames '{spec}' lists more than {MAX_FRAMES} frames"
        ))
    };
    // First the parts and their sizes (in i128, so no range can overflow), then the list.
    let mut parts = Vec::new();
    let mut total: u128 = 0;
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
        let count = ((i128::from(b) - i128::from(a)) / i128::from(step) + 1) as u128;
        total += count;
        if total > u128::from(MAX_FRAMES) {
            return Err(too_many());
        }
        parts.push((a, b, step));
    }
    let mut out = Vec::with_capacity(total as usize);
    for (a, b, step) in parts {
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

/// The widest frame number field a pattern may have: an `i64` has at most 19 digits.
const MAX_FRAME_DIGITS: usize = 19;

impl FramePattern {
    /// The frame pattern in a file name, if it has one; a field wider than any frame
    /// number is refused.
    fn parse(name: &str) -> Result<Option<FramePattern>> {
        let found = if let Some(start) = name.find('#') {
            let width = name[start..].chars().take_while(|&c| c == '#').count();
            Some(FramePattern {
                prefix: name[..start].into(),
                suffix: name[start + width..].into(),
                width,
            })
        } else if let Some(start) = name.find('%') {
            let rest = &name[start + 1..];
            let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
            if !rest[digits.len()..].starts_with('d') {
                None
            } else {
                // a width too large for usize is as wrong as one above the maximum
                let width = if digits.is_empty() {
                    1
                } else {
                    digits.parse().unwrap_or(usize::MAX)
                };
                Some(FramePattern {
                    prefix: name[..start].into(),
                    suffix: rest[digits.len() + 1..].into(),
                    width,
                })
            }
        } else {
            None
        };
        match found {
            Some(p) if p.width > MAX_FRAME_DIGITS => Err(usage(format!(
                "frame pattern {name}: a frame number has at most {MAX_FRAME_DIGITS} digits"
            ))),
            found => Ok(found),
        }
    }

    fn name(&self, frame: i64) -> String {
        let digits = if frame < 0 {
            format!("-{:0w$}", frame.unsigned_abs(), w = self.width)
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
///
/// Greedy with one backtrack point (the last `*`), so the time is at most the product of
/// the two lengths, however many stars the pattern holds.
pub fn wildcard(pattern: &str, name: &str) -> bool {
    let p: Vec<char> = pattern.chars().collect();
    let n: Vec<char> = name.chars().collect();
    // The length of the class starting at p[i] (`[` to `]`), if it is one, and whether
    // it holds c.
    let class = |i: usize, c: char| -> Option<(usize, bool)> {
        let close = p[i + 1..].iter().position(|&x| x == ']')? + i + 1;
        let set = &p[i + 1..close];
        let (neg, set) = match set.first() {
            Some('!') | Some('^') => (true, &set[1..]),
            _ => (false, set),
        };
        let mut hit = false;
        let mut k = 0;
        while k < set.len() {
            if k + 2 < set.len() && set[k + 1] == '-' {
                hit |= set[k] <= c && c <= set[k + 2];
                k += 3;
            } else {
                hit |= set[k] == c;
                k += 1;
            }
        }
        Some((close + 1 - i, hit != neg))
    };
    // One step of p at pi against n[ni]: the pattern length consumed, if it matches.
    let step = |pi: usize, c: char| -> Option<usize> {
        match p[pi] {
            '?' => Some(1),
            '[' => match class(pi, c) {
                Some((len, true)) => Some(len),
                Some((_, false)) => None,
                // an unclosed '[' is a literal
                None => (c == '[').then_some(1),
            },
            x => (x == c).then_some(1),
        }
    };
    let (mut pi, mut ni) = (0, 0);
    let mut star: Option<(usize, usize)> = None;
    while ni < n.len() {
        if pi < p.len() && p[pi] == '*' {
            star = Some((pi + 1, ni));
            pi += 1;
        } else if let Some(len) = (pi < p.len()).then(|| step(pi, n[ni])).flatten() {
            pi += len;
            ni += 1;
        } else if let Some((sp, sn)) = star {
            // let the last star take one more character
            pi = sp;
            ni = sn + 1;
            star = Some((sp, sn + 1));
        } else {
            return false;
        }
    }
    p[pi..].iter().all(|&c| c == '*')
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

/// A folder entry: its name as text (for matching) and as the file system spells it
/// (which need not be UTF-8, and is what the path is built from).
struct Entry {
    text: String,
    name: OsString,
}

fn list_dir(dir: &Path) -> Result<Vec<Entry>> {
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
            let name = entry.file_name();
            names.push(Entry {
                text: name.to_string_lossy().into_owned(),
                name,
            });
        }
    }
    names.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(names)
}

/// Expands the command line's inputs into frames, in order. `frames` is the parsed
/// `--frames` list; giving it without a frame pattern is a usage error.
pub fn expand(inputs: &[PathBuf], frames: Option<&[i64]>) -> Result<Vec<Item>> {
    let mut items = Vec::new();
    let mut used_frames = false;
    for input in inputs {
        let (dir, name) = split(input);
        // Patterns are read from names that are text; any other name is taken literally.
        let text_name = input.file_name().is_some_and(|n| n.to_str().is_some());
        let pattern = if text_name {
            FramePattern::parse(&name)?
        } else {
            None
        };
        if let Some(pat) = pattern {
            used_frames = true;
            let siblings = Arc::new(Siblings {
                dir: dir.clone(),
                pattern: pat.clone(),
            });
            match frames {
                Some(list) => {
                    if items.len() + list.len() > MAX_FRAMES as usize {
                        return Err(usage(format!(
                            "the inputs name more than {MAX_FRAMES} frames"
                        )));
                    }
                    items.extend(list.iter().map(|&f| Item {
                        input: dir.join(pat.name(f)),
                        frame: Some(f),
                        pattern: Some(Arc::clone(&siblings)),
                    }))
                }
                None => {
                    let mut found: Vec<(i64, OsString)> = list_dir(&dir)?
                        .into_iter()
                        .filter_map(|e| pat.frame_of(&e.text).map(|f| (f, e.name)))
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
                        pattern: Some(Arc::clone(&siblings)),
                    }));
                }
            }
        } else if text_name && name.contains(['*', '?', '[']) {
            let found: Vec<OsString> = list_dir(&dir)?
                .into_iter()
                .filter(|e| wildcard(&name, &e.text))
                .map(|e| e.name)
                .collect();
            if found.is_empty() {
                return Err(usage(format!("no file matches {}", input.display())));
            }
            items.extend(found.into_iter().map(|n| Item {
                input: dir.join(n),
                frame: None,
                pattern: None,
            }));
        } else if input.is_dir() {
            let found: Vec<PathBuf> = list_dir(input)?
                .into_iter()
                .map(|e| input.join(e.name))
                .filter(|p| is_image(p))
                .collect();
            if found.is_empty() {
                return Err(usage(format!(
                    "{} holds no .png or .exr file",
                    input.display()
                )));
            }
            items.extend(found.into_iter().map(|input| Item {
                input,
                frame: None,
                pattern: None,
            }));
        } else {
            items.push(Item {
                input: input.clone(),
                frame: None,
                pattern: None,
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

/// The output path of `item` from a template and/or an output folder. The values put in
/// are the input's own bytes, so names that are not UTF-8 survive.
pub fn output_for(item: &Item, template: Option<&str>, out_dir: Option<&Path>) -> Result<PathBuf> {
    named_for(item, template, out_dir, "--output")
}

/// The file of a render pass (`--albedo`, `--normal`, `--depth`) for `item`: a template
/// with the placeholders of `--output` (`{dir}/{stem}_albedo.exr`), a frame pattern
/// (`albedo.####.exr`, `albedo.%04d.exr`: the item's frame number), or a plain name.
pub fn pass_file_for(item: &Item, source: &str, flag: &str) -> Result<PathBuf> {
    if source.contains('{') {
        return named_for(item, Some(source), None, flag);
    }
    let path = Path::new(source);
    let (dir, name) = split(path);
    match FramePattern::parse(&name)? {
        Some(pat) => match item.frame {
            Some(f) => Ok(
                if path.parent().is_some_and(|p| !p.as_os_str().is_empty()) {
                    dir.join(pat.name(f))
                } else {
                    PathBuf::from(pat.name(f))
                },
            ),
            None => Err(usage(format!(
                "{flag} '{source}' is a frame pattern, but {} is not a frame of one",
                item.input.display()
            ))),
        },
        None => Ok(path.to_path_buf()),
    }
}

fn named_for(
    item: &Item,
    template: Option<&str>,
    out_dir: Option<&Path>,
    flag: &str,
) -> Result<PathBuf> {
    let dir = item
        .input
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .map_or_else(|| OsString::from("."), |p| p.as_os_str().to_owned());
    let name = item.input.file_name().unwrap_or_default().to_owned();
    let p = Path::new(&name);
    let stem = p.file_stem().unwrap_or_default().to_owned();
    let ext = p.extension().unwrap_or_default().to_owned();
    let frame = item.frame.map(|f| {
        // the digits as they appear in the file name
        let stem = stem.to_string_lossy();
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
            let mut out = OsString::new();
            let mut rest = t;
            while let Some(i) = rest.find('{') {
                out.push(&rest[..i]);
                let tail = &rest[i..];
                let Some(ph) = PLACEHOLDERS.iter().find(|ph| tail.starts_with(**ph)) else {
                    if tail.contains('}') {
                        return Err(usage(format!(
                            "{flag} '{t}': unknown placeholder (known: {})",
                            PLACEHOLDERS.join(" ")
                        )));
                    }
                    out.push("{");
                    rest = &tail[1..];
                    continue;
                };
                match *ph {
                    "{dir}" => out.push(&dir),
                    "{name}" => out.push(&name),
                    "{stem}" => out.push(&stem),
                    "{ext}" => out.push(&ext),
                    _ => out.push(frame.as_deref().unwrap_or_default()),
                }
                rest = &tail[ph.len()..];
            }
            out.push(rest);
            PathBuf::from(out)
        }
        None => PathBuf::from(&name),
    };
    if out.as_os_str().is_empty() {
        return Err(usage(format!(
            "the output name for {} is empty",
            item.input.display()
        )));
    }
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
        // the whole i64 range: its length overflows i64, and it is far too many frames
        let err = parse_frames("-9223372036854775808-9223372036854775807").unwrap_err();
        assert!(err.to_string().contains("more than"), "{err}");
        assert_eq!(
            parse_frames("9223372036854775806-9223372036854775807x5").unwrap(),
            vec![9223372036854775806]
        );
        // the cap is on the whole list, not on each part
        assert!(parse_frames("1-6000000,6000001-12000000").is_err());
        assert_eq!(
            parse_frames("1-5000000,5000001-10000000").unwrap().len(),
            10_000_000
        );
    }

    #[test]
    fn names_that_are_not_utf8_survive_expansion_and_templates() {
        use std::os::unix::ffi::OsStrExt;
        let d = std::env::temp_dir().join(format!("awam-batch-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let raw = std::ffi::OsStr::from_bytes(b"caf\xe9.0001.exr");
        std::fs::write(d.join(raw), b"").unwrap();
        for input in [d.clone(), d.join("*.exr")] {
            let items = expand(std::slice::from_ref(&input), None).unwrap();
            assert_eq!(items.len(), 1, "{input:?}");
            assert!(items[0].input.exists(), "{input:?}: {:?}", items[0].input);
            let out = output_for(&items[0], Some("{dir}/{stem}_dn.{ext}"), None).unwrap();
            assert_eq!(out.file_name().unwrap().as_bytes(), b"caf\xe9.0001_dn.exr");
        }
        // a frame pattern in a folder whose name is not UTF-8
        let sub = d.join(std::ffi::OsStr::from_bytes(b"r\xe9nders"));
        std::fs::create_dir_all(&sub).unwrap();
        std::fs::write(sub.join("shot.0001.exr"), b"").unwrap();
        let items = expand(&[sub.join("shot.####.exr")], None).unwrap();
        assert_eq!(items.len(), 1);
        assert!(items[0].input.exists());
        let out = output_for(&items[0], Some("{dir}/dn.{frame}.{ext}"), None).unwrap();
        assert_eq!(out, sub.join("dn.0001.exr"));
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn frame_patterns() {
        let p = FramePattern::parse("shot.####.exr").unwrap().unwrap();
        assert_eq!(p.name(42), "shot.0042.exr");
        assert_eq!(p.frame_of("shot.1001.exr"), Some(1001));
        assert_eq!(p.frame_of("shot.10001.exr"), Some(10001));
        assert_eq!(p.frame_of("shot.101.exr"), None);
        assert_eq!(p.frame_of("shot.abcd.exr"), None);
        let q = FramePattern::parse("f_%04d.png").unwrap().unwrap();
        assert_eq!(q.name(7), "f_0007.png");
        let r = FramePattern::parse("f_%d.png").unwrap().unwrap();
        assert_eq!(r.name(7), "f_7.png");
        assert_eq!(r.frame_of("f_123.png"), Some(123));
        assert!(FramePattern::parse("plain.exr").unwrap().is_none());
        assert!(FramePattern::parse("100%.png").unwrap().is_none());
        // wider than any frame number: refused, not a panic in the formatter
        assert!(FramePattern::parse("shot.%99999d.exr").is_err());
        assert!(FramePattern::parse("shot.%99999999999999999999999d.exr").is_err());
        assert!(FramePattern::parse(&format!("s.{}.exr", "#".repeat(20))).is_err());
        assert_eq!(p.name(i64::MIN), "shot.-9223372036854775808.exr");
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
        assert!(wildcard("a*b*c", "aXXbYYc"));
        assert!(!wildcard("a*b*c", "aXXbYY"));
        assert!(wildcard("[ab]*.exr", "b1.exr"));
        assert!(wildcard("f[.exr", "f[.exr"));
        assert!(wildcard("*a*a*", "banana"));
        // many stars against a long name that does not match: linear, not exponential
        let name = "a".repeat(200);
        assert!(!wildcard(&format!("{}b", "*a".repeat(40)), &name));
    }

    #[test]
    fn output_templates() {
        let item = Item {
            input: PathBuf::from("renders/shot.1001.exr"),
            frame: Some(1001),
            pattern: None,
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
