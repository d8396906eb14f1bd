//! `--layer`, `--aux`, `--albedo`, `--normal`, `--depth`, `--motion` and `--normal-range`,
//! turned into the library's [`PassSpec`] for each frame, and the words the summary uses
//! for them.

use super::args::{AuxArg, NormalRangeArg, PassArgs};
use super::batch::{self, Item};
use super::exit::usage;
use super::json::json_str;
use crate::io::{self, NormalRange, PassKind, PassSource, PassSpec, PassUse};
use anyhow::Context;
use std::path::Path;

/// Reads `input` (its `layer`, if given) for filtering: its beauty and, with a `spec`, its
/// render passes; without one, none. Only those are decoded: the other channels are held
/// as the file's compressed blocks ([`io::read_for`]), and the passes' samples as decoded
/// go once they are copied into their planes.
pub(crate) fn read_frame(
    input: &Path,
    limits: &io::Limits,
    layer: Option<&str>,
    spec: Option<&PassSpec>,
) -> anyhow::Result<(io::Decoded, io::Passes)> {
    let mut decoded = io::read_for(input, limits, layer, spec.unwrap_or(&PassSpec::NONE))
        .with_context(|| format!("can't read {}", input.display()))?;
    let passes = match spec {
        Some(spec) => io::read_passes(&decoded, spec, limits)
            .with_context(|| format!("can't read the render passes of {}", input.display()))?,
        None => io::Passes::default(),
    };
    decoded.source.release();
    Ok((decoded, passes))
}

/// Whether a SOURCE names a file (a path, a template or an image name) rather than a
/// channel group.
fn is_file(source: &str) -> bool {
    let lower = source.to_ascii_lowercase();
    source.contains(['/', '{'])
        || lower.ends_with(".exr")
        || lower.ends_with(".png")
        || lower.ends_with(".{ext}")
}

impl PassArgs {
    fn given(&self) -> [(PassKind, Option<&str>); 4] {
        [
            (PassKind::Albedo, self.albedo.as_deref()),
            (PassKind::Normal, self.normal.as_deref()),
            (PassKind::Depth, self.depth.as_deref()),
            (PassKind::Motion, self.motion.as_deref()),
        ]
    }

    /// The passes named explicitly (a group or a file, not `none`), as their flags.
    pub fn explicit(&self) -> Vec<String> {
        self.given()
            .iter()
            .filter_map(|(k, v)| {
                v.filter(|v| !v.eq_ignore_ascii_case("none"))
                    .map(|v| format!("--{} {v}", k.name()))
            })
            .collect()
    }

    /// Refuses contradictory flags, before any file is read; `temporal`: whether the
    /// command filters temporally (motion vectors are for nothing else).
    pub fn check(&self, temporal: bool) -> anyhow::Result<()> {
        if !temporal {
            if let Some(m) = self
                .motion
                .as_deref()
                .filter(|m| !m.eq_ignore_ascii_case("none"))
            {
                return Err(usage(format!(
                    "--motion {m} without --temporal: motion vectors are used only by temporal filtering"
                )));
            }
        }
        if self.aux == AuxArg::None {
            if let Some(f) = self.explicit().first() {
                return Err(usage(format!("{f} with --aux none: give one or the other")));
            }
        }
        for (k, v) in self.given() {
            if v.is_some_and(|v| v.trim().is_empty()) {
                return Err(usage(format!(
                    "--{} needs a channel group, a file or none",
                    k.name()
                )));
            }
        }
        Ok(())
    }

    /// Whether any pass may be read (not `--aux none`).
    pub fn may_read(&self) -> bool {
        self.aux == AuxArg::Auto
    }

    /// The sources of the passes for one frame (file templates filled in for `item`); the
    /// motion vectors only if `temporal`.
    pub fn spec(&self, item: &Item, temporal: bool) -> anyhow::Result<PassSpec> {
        if self.aux == AuxArg::None {
            return Ok(PassSpec::NONE);
        }
        let source = |kind: PassKind, v: Option<&str>| -> anyhow::Result<PassSource> {
            Ok(match v {
                None => PassSource::Auto,
                Some(v) if v.eq_ignore_ascii_case("none") => PassSource::Off,
                Some(v) if is_file(v) => PassSource::File(
                    batch::pass_file_for(item, v, &format!("--{}", kind.name()))
                        .map_err(|e| usage(e.to_string()))?,
                ),
                Some(v) => PassSource::Group(v.to_string()),
            })
        };
        Ok(PassSpec {
            albedo: source(PassKind::Albedo, self.albedo.as_deref())?,
            normal: source(PassKind::Normal, self.normal.as_deref())?,
            depth: source(PassKind::Depth, self.depth.as_deref())?,
            motion: if temporal {
                source(PassKind::Motion, self.motion.as_deref())?
            } else {
                PassSource::Off
            },
            normal_range: match self.normal_range {
                NormalRangeArg::Auto => NormalRange::Auto,
                NormalRangeArg::Signed => NormalRange::Signed,
                NormalRangeArg::Unsigned => NormalRange::Unsigned,
            },
        })
    }
}

/// `albedo: ViewLayer.Denoising Albedo, normal: file n.exr`: the passes of the summary line.
pub fn summary(used: &[PassUse]) -> String {
    used.iter()
        .map(|u| {
            let unused = if u.kind == PassKind::Depth {
                " (not used)"
            } else {
                ""
            };
            format!("{}: {u}{unused}", u.kind.name())
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// `{"albedo": {"group": …, "file": …}, …}`: the passes of a JSON record.
pub fn json(used: &[PassUse]) -> String {
    let fields: Vec<String> = used
        .iter()
        .map(|u| {
            format!(
                "{}: {{\"group\": {}, \"file\": {}}}",
                json_str(u.kind.name()),
                json_str(&u.group),
                u.file
                    .as_ref()
                    .map_or("null".into(), |f| json_str(&f.display().to_string()))
            )
        })
        .collect();
    format!("{{{}}}", fields.join(", "))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sources_are_files_or_groups() {
        for f in ["n.exr", "N.PNG", "a/b", "{dir}/{stem}_n.exr", "x.{ext}"] {
            assert!(is_file(f), "{f}");
        }
        for g in ["N", "ViewLayer.Denoising Albedo", "albedo", "sh_normal"] {
            assert!(!is_file(g), "{g}");
        }
    }
}
