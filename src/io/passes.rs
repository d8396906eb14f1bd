//! Render passes beside the beauty: albedo, normal, depth and motion vectors, from channel
//! groups of the input EXR or from files of their own (EXR or PNG), into the library's
//! [`Guides`].
//!
//! Where a pass comes from is a [`PassSource`]: found by name ([`PassSource::Auto`], the
//! names of [`super::layers::ALBEDO_NAMES`], [`super::layers::NORMAL_NAMES`] and
//! [`super::layers::DEPTH_NAMES`] and [`super::layers::MOTION_NAMES`], matched against each
//! group's last component), a group
//! named by the user, or a file. A group's channels are read as `R, G, B`, `X, Y, Z` or
//! their lower-case forms (normals try `X, Y, Z` first); depth is a group's one channel, or
//! its `Z`. A pass named explicitly that is not there is an error listing the file's groups;
//! a pass of another size than the beauty's is an error. A group [`PassSource::Auto`] passes
//! over because it lacks the channels its name promises is reported in [`Passes::notes`].
//!
//! Normals may be in any space and of any length; a zero vector means "no surface". A
//! normal pass stored in [0, 1] (appleseed writes n·0.5 + 0.5) is recognised when no
//! component anywhere is negative and at least 90% of the non-zero vectors have unit
//! length after 2n − 1 (within 0.05), more than have unit length as stored: it is read as
//! 2n − 1, and a note says so. A pass with no negative component that fits neither reading
//! is refused ([`NormalRange`] forces one). Non-finite normals become zero vectors (no
//! surface), with a note.
//!
//! Albedo is linear reflectance: an EXR's values are passed on as stored (the library
//! clamps them to [0, 1] and counts the clamped samples), a PNG's are decoded from sRGB;
//! NaN albedo samples become 0, with a note. A PNG normal map is read as values in [0, 1]
//! (no sRGB curve) and goes through the range rule above.
//!
//! Motion vectors are read as Blender writes its `Vector` pass: channels X, Y, Z, W in
//! pixels, (X, Y) the motion from the previous frame to this one and (Z, W) from this one
//! to the next, y up. Into [`Guides::motion`]'s convention (where this frame's pixel is in
//! the previous and the next frame, y down) that is (X, −Y) and (−Z, W), as measured on the
//! `room_seq` fixture (docs/algorithm.md 5.1). Non-finite vectors become no motion, with a
//! note; the pass is read only for temporal filtering.

use super::blocks::channels_from_blocks;
use super::exr::{exr_err, flat_views, read_all};
use super::layers::{self, Group, PartView, ALBEDO_NAMES, DEPTH_NAMES, MOTION_NAMES, NORMAL_NAMES};
use super::{check_input, Decoded, Format, Limits, Source};
use crate::error::{Error, Result};
use crate::guides::Guides;
use exr::prelude::FlatSamples;
use std::path::{Path, PathBuf};

/// Which pass.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PassKind {
    /// Albedo (3 channels).
    Albedo,
    /// Normal (3 channels).
    Normal,
    /// Depth (1 channel); read and reported, not used by the denoiser.
    Depth,
    /// Motion vectors (4 channels), for temporal filtering.
    Motion,
}

impl PassKind {
    /// All kinds, in the order they are reported.
    pub const ALL: [PassKind; 4] = [
        PassKind::Albedo,
        PassKind::Normal,
        PassKind::Depth,
        PassKind::Motion,
    ];

    /// `albedo`, `normal`, `depth` or `motion`.
    pub fn name(self) -> &'static str {
        match self {
            PassKind::Albedo => "albedo",
            PassKind::Normal => "normal",
            PassKind::Depth => "depth",
            PassKind::Motion => "motion",
        }
    }

    /// The group names [`PassSource::Auto`] looks for, in order of preference.
    pub fn names(self) -> &'static [&'static str] {
        match self {
            PassKind::Albedo => &ALBEDO_NAMES,
            PassKind::Normal => &NORMAL_NAMES,
            PassKind::Depth => &DEPTH_NAMES,
            PassKind::Motion => &MOTION_NAMES,
        }
    }

    /// The channel name sets a group of this kind is read from, in order of preference.
    fn sets(self) -> &'static [[&'static str; 3]] {
        match self {
            PassKind::Albedo => &[
                ["R", "G", "B"],
                ["r", "g", "b"],
                ["X", "Y", "Z"],
                ["x", "y", "z"],
            ],
            PassKind::Normal => &[
                ["X", "Y", "Z"],
                ["x", "y", "z"],
                ["R", "G", "B"],
                ["r", "g", "b"],
            ],
            PassKind::Depth | PassKind::Motion => &[],
        }
    }

    /// The channels of `group` this pass reads, if it has them.
    fn channels(self, group: &Group) -> Option<Vec<usize>> {
        match self {
            PassKind::Depth => {
                if group.channels.len() == 1 {
                    return Some(vec![group.channels[0].1]);
                }
                ["Z", "z", "T", "V", "Y", "R"]
                    .iter()
                    .find_map(|c| group.index(c))
                    .map(|i| vec![i])
            }
            PassKind::Motion => [["X", "Y", "Z", "W"], ["x", "y", "z", "w"]]
                .iter()
                .find_map(|set| set.iter().map(|c| group.index(c)).collect()),
            _ => group.find_set(self.sets()).map(|s| s.to_vec()),
        }
    }

    /// The article before [`PassKind::name`] ("an albedo", "a normal").
    fn article(self) -> &'static str {
        match self {
            PassKind::Albedo => "an",
            PassKind::Normal | PassKind::Depth | PassKind::Motion => "a",
        }
    }

    /// `R, G, B` / `X, Y, Z` / `one channel (Z)`: what a group needs, for messages.
    fn wants(self) -> &'static str {
        match self {
            PassKind::Albedo => "R, G, B (or X, Y, Z)",
            PassKind::Normal => "X, Y, Z (or R, G, B)",
            PassKind::Depth => "one channel, or Z",
            PassKind::Motion => "X, Y, Z, W",
        }
    }
}

/// Where one pass comes from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PassSource {
    /// Found in the input by the usual names, if there.
    Auto,
    /// Not used.
    Off,
    /// A channel group of the input, by its full name or its last component.
    Group(String),
    /// A file (EXR or PNG) holding the pass.
    File(PathBuf),
}

/// How a normal pass's values are to be read.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum NormalRange {
    /// Decided from the values (see the module's documentation).
    #[default]
    Auto,
    /// As stored, components in any range.
    Signed,
    /// Stored as n·0.5 + 0.5, read as 2n − 1.
    Unsigned,
}

/// Where every pass comes from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PassSpec {
    /// The albedo's source.
    pub albedo: PassSource,
    /// The normal's source.
    pub normal: PassSource,
    /// The depth's source.
    pub depth: PassSource,
    /// The motion vectors' source.
    pub motion: PassSource,
    /// How normals are stored.
    pub normal_range: NormalRange,
}

impl PassSpec {
    /// Every pass found by name ([`PassSource::Auto`]).
    pub const AUTO: PassSpec = PassSpec {
        albedo: PassSource::Auto,
        normal: PassSource::Auto,
        depth: PassSource::Auto,
        motion: PassSource::Auto,
        normal_range: NormalRange::Auto,
    };

    /// No pass.
    pub const NONE: PassSpec = PassSpec {
        albedo: PassSource::Off,
        normal: PassSource::Off,
        depth: PassSource::Off,
        motion: PassSource::Off,
        normal_range: NormalRange::Auto,
    };

    /// The source of `kind`.
    pub fn source(&self, kind: PassKind) -> &PassSource {
        match kind {
            PassKind::Albedo => &self.albedo,
            PassKind::Normal => &self.normal,
            PassKind::Depth => &self.depth,
            PassKind::Motion => &self.motion,
        }
    }

    /// Whether any pass is named explicitly (a group or a file).
    pub fn any_explicit(&self) -> bool {
        PassKind::ALL
            .iter()
            .any(|&k| matches!(self.source(k), PassSource::Group(_) | PassSource::File(_)))
    }
}

/// One pass that was read, and where from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PassUse {
    /// Which pass.
    pub kind: PassKind,
    /// The channel group it was read from (in the input, or in `file`).
    pub group: String,
    /// The file it was read from, when not the input.
    pub file: Option<PathBuf>,
}

impl std::fmt::Display for PassUse {
    /// `ViewLayer.Denoising Albedo`, `file n.exr`, `file passes.exr (N)`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.file {
            None => write!(f, "{}", self.group),
            Some(p) if self.group.is_empty() => write!(f, "file {}", p.display()),
            Some(p) => write!(f, "file {} ({})", p.display(), self.group),
        }
    }
}

/// The passes of one frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Passes {
    /// Albedo and normal, for [`crate::denoise_guided`], and motion vectors, for
    /// [`crate::denoise_temporal`].
    pub guides: Guides,
    /// Depth, one plane, if read.
    pub depth: Option<Vec<f32>>,
    /// What was read and where from, in [`PassKind::ALL`] order.
    pub used: Vec<PassUse>,
    /// What the user should know about how the passes were read ([0, 1] normals, NaN).
    pub notes: Vec<String>,
}

/// One pass's planes as read, before any interpretation.
struct Raw {
    planes: Vec<Vec<f32>>,
    size: (usize, usize),
    used: PassUse,
    /// Whether the values came from a PNG (0–255 scale, sRGB-encoded for colour).
    png: bool,
}

/// Reads the passes of `spec` for the frame `decoded` (its EXR's groups, or files),
/// refusing a file pass above `limits`.
///
/// Every pass is found and checked first, in [`PassKind::ALL`] order; then the channels of
/// all those found in the input are read together, one sweep per part (where a part's
/// samples were let go, one decompression of its blocks for all the passes in it).
/// Errors and notes come in the same order as if each pass were read in turn.
pub fn read_passes(decoded: &Decoded, spec: &PassSpec, limits: &Limits) -> Result<Passes> {
    let mut notes: [Vec<String>; 4] = Default::default();
    let mut found = Vec::new();
    let mut failed = None;
    for (k, kind) in PassKind::ALL.into_iter().enumerate() {
        match find(kind, decoded, spec, limits, &mut notes[k]) {
            Ok(Some(f)) => found.push((k, kind, f)),
            Ok(None) => {}
            Err(e) => {
                failed = Some(e);
                break;
            }
        }
    }
    // only a normal pass's range can still fail, and it would come first
    let normal_may_fail = spec.normal_range == NormalRange::Auto
        && found.iter().any(|(_, kind, _)| *kind == PassKind::Normal);
    if let Some(e) = failed.take_if(|_| !normal_may_fail) {
        return Err(e);
    }
    let mut out = Passes::default();
    for (k, kind, raw) in read_found(decoded, found)? {
        let used = raw.used.clone();
        match kind {
            PassKind::Albedo => out.guides.albedo = Some(albedo(raw, &mut notes[k])),
            PassKind::Normal => {
                out.guides.normal = Some(normal(raw, spec.normal_range, &mut notes[k])?);
            }
            PassKind::Depth => out.depth = raw.planes.into_iter().next(),
            PassKind::Motion => out.guides.motion = Some(motion(raw, &mut notes[k])),
        }
        out.used.push(used);
    }
    if let Some(e) = failed {
        return Err(e);
    }
    out.notes = notes.into_iter().flatten().collect();
    Ok(out)
}

/// Where one pass is read from, found and checked before its samples are copied out.
enum Found {
    /// Channels of the input file.
    Input(Located),
    /// A file of its own, read already.
    File(Raw),
}

/// A pass's channels in a decoded file, checked (float, not subsampled).
struct Located {
    part: usize,
    /// Indices into the part's channel list, in the pass's order.
    channels: Vec<usize>,
    size: (usize, usize),
    used: PassUse,
}

/// Where `kind` comes from under `spec`, if anywhere, checked against the frame's size;
/// a note for a group passed over goes to `notes`.
fn find(
    kind: PassKind,
    decoded: &Decoded,
    spec: &PassSpec,
    limits: &Limits,
    notes: &mut Vec<String>,
) -> Result<Option<Found>> {
    let found = match spec.source(kind) {
        PassSource::Off => return Ok(None),
        PassSource::Auto => match &decoded.source {
            Source::Exr(s) => match auto_group(kind, &s.parts, &s.groups, Some(s.beauty)) {
                Some(g) => Found::Input(locate(kind, &s.file, &s.groups[g], None)?),
                None => {
                    if let Some(g) = auto_unusable(kind, &s.groups, Some(s.beauty)) {
                        notes.push(unusable_note(kind, &s.groups[g]));
                    }
                    return Ok(None);
                }
            },
            Source::Png { .. } => return Ok(None),
        },
        PassSource::Group(q) => match &decoded.source {
            Source::Exr(s) => {
                let g = named_group(kind, q, &s.parts, &s.groups, Some(s.beauty))?;
                Found::Input(locate(kind, &s.file, &s.groups[g], None)?)
            }
            Source::Png { .. } => {
                return Err(Error::Mismatch(format!(
                    "--{} '{q}': a PNG has no channel groups; give the pass as a file",
                    kind.name()
                )))
            }
        },
        PassSource::File(p) => Found::File(from_file(kind, p, limits)?),
    };
    let (size, used) = match &found {
        Found::Input(l) => (l.size, &l.used),
        Found::File(r) => (r.size, &r.used),
    };
    let (w, h) = (decoded.image.width, decoded.image.height);
    if size != (w, h) {
        return Err(Error::Mismatch(format!(
            "the {} pass ({used}) is {}x{}; the image is {w}x{h} (--{} none denoises without it)",
            kind.name(),
            size.0,
            size.1,
            kind.name()
        )));
    }
    Ok(Some(found))
}

/// The planes of the passes `found` (with their slot and kind), in order. The channels
/// found in the input are copied out of each part at once: from its decoded samples, and
/// those not decoded (let go, or never decoded, [`super::read_for`]) in one decompression
/// of its kept blocks. A channel two passes
/// share is copied for the first and moved to the last.
fn read_found(
    decoded: &Decoded,
    found: Vec<(usize, PassKind, Found)>,
) -> Result<Vec<(usize, PassKind, Raw)>> {
    use std::collections::{BTreeMap, HashMap};
    // how many passes read each channel (part, index), in the file's order
    let mut uses: BTreeMap<(usize, usize), usize> = BTreeMap::new();
    for (_, _, f) in &found {
        if let Found::Input(l) = f {
            for &c in &l.channels {
                *uses.entry((l.part, c)).or_default() += 1;
            }
        }
    }
    let mut planes: HashMap<(usize, usize), Vec<f32>> = HashMap::new();
    if let Source::Exr(s) = &decoded.source {
        let wanted: Vec<(usize, usize)> = uses.keys().copied().collect();
        for part_channels in wanted.chunk_by(|a, b| a.0 == b.0) {
            let part = part_channels[0].0;
            let mut held = Vec::new();
            for &(_, c) in part_channels {
                let plane = match s.beauty_plane(&decoded.image, part, c) {
                    Some(p) => p.to_vec(),
                    None if s.has_samples(part, c) => plane_of(&s.file, part, c),
                    None => {
                        held.push(c);
                        continue;
                    }
                };
                planes.insert((part, c), plane);
            }
            if held.is_empty() {
                continue;
            }
            let blocks = s.held(part).ok_or_else(|| {
                Error::Decode("a pass's channels were neither decoded nor kept".into())
            })?;
            let from_blocks = channels_from_blocks(blocks, part, &held).map_err(exr_err)?;
            planes.extend(held.into_iter().map(|c| (part, c)).zip(from_blocks));
        }
    }
    let mut take = |key: (usize, usize)| {
        let left = uses.get_mut(&key).expect("every channel found is counted");
        *left -= 1;
        if *left == 0 {
            planes.remove(&key)
        } else {
            planes.get(&key).cloned()
        }
        .expect("every channel found is read")
    };
    Ok(found
        .into_iter()
        .map(|(k, kind, f)| {
            let raw = match f {
                Found::File(raw) => raw,
                Found::Input(l) => Raw {
                    planes: l.channels.iter().map(|&c| take((l.part, c))).collect(),
                    size: l.size,
                    used: l.used,
                    png: false,
                },
            };
            (k, kind, raw)
        })
        .collect())
}

/// Finds and checks a group's channels for `kind` in a decoded file (`path`, when not the
/// input): each a float channel, not subsampled.
fn locate(
    kind: PassKind,
    file: &exr::image::FlatImage,
    group: &Group,
    path: Option<&Path>,
) -> Result<Located> {
    let channels = kind.channels(group).ok_or_else(|| {
        Error::Mismatch(format!(
            "{} lacks the channels of {} {} pass ({})",
            group.describe(),
            kind.article(),
            kind.name(),
            kind.wants()
        ))
    })?;
    let layer = &file.layer_data[group.part];
    // a single channel of a larger group (Arnold's bare Z beside R, G, B) is named by itself
    let label = if channels.len() == 1 && group.channels.len() > 1 {
        layer.channel_data.list[channels[0]].name.to_string()
    } else {
        group.display()
    };
    for &i in &channels {
        let ch = &layer.channel_data.list[i];
        if ch.sampling != exr::math::Vec2(1, 1) {
            return Err(Error::Unsupported(format!(
                "subsampled channel {} in the {} pass",
                ch.name,
                kind.name()
            )));
        }
        if let FlatSamples::U32(_) = ch.sample_data {
            return Err(Error::Unsupported(format!(
                "32-bit integer channel {} as the {} pass",
                ch.name,
                kind.name()
            )));
        }
    }
    Ok(Located {
        part: group.part,
        channels,
        size: (layer.size.0, layer.size.1),
        used: PassUse {
            kind,
            group: label,
            file: path.map(Path::to_path_buf),
        },
    })
}

/// The decoded samples of float channel `channel` of part `part`, as a float plane.
fn plane_of(file: &exr::image::FlatImage, part: usize, channel: usize) -> Vec<f32> {
    match &file.layer_data[part].channel_data.list[channel].sample_data {
        FlatSamples::F16(v) => super::exr::floats_of_halves(v),
        FlatSamples::F32(v) => v.clone(),
        FlatSamples::U32(_) => unreachable!("integer channels are refused when found"),
    }
}

/// The channels (part, index in its list) that [`read_passes`] reads for `spec` from the
/// channel groups of a file with these `parts` and `groups`, the beauty being group
/// `beauty`: what [`super::read_for`] decodes beside the beauty. A pass not found (or
/// named so that it is an error) adds none; [`read_passes`] then says why.
pub(crate) fn input_channels(
    spec: &PassSpec,
    parts: &[PartView],
    groups: &[Group],
    beauty: usize,
) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    for kind in PassKind::ALL {
        let g = match spec.source(kind) {
            PassSource::Auto => auto_group(kind, parts, groups, Some(beauty)),
            PassSource::Group(q) => named_group(kind, q, parts, groups, Some(beauty)).ok(),
            PassSource::Off | PassSource::File(_) => None,
        };
        let Some(g) = g else { continue };
        for c in kind.channels(&groups[g]).unwrap_or_default() {
            out.push((groups[g].part, c));
        }
    }
    out
}

/// The group [`PassSource::Auto`] takes for `kind` among `groups`: the first name of
/// [`PassKind::names`] that some group (other than the beauty, with the channels the pass
/// needs) matches; among several, one beside the beauty.
pub fn auto_group(
    kind: PassKind,
    parts: &[PartView],
    groups: &[Group],
    beauty: Option<usize>,
) -> Option<usize> {
    for name in kind.names() {
        let found: Vec<usize> = layers::matching(groups, name)
            .into_iter()
            .filter(|&g| Some(g) != beauty && kind.channels(&groups[g]).is_some())
            .collect();
        if let Some(g) = closest(&found, groups, beauty) {
            return Some(g);
        }
    }
    if kind == PassKind::Depth {
        // Arnold's and many renderers' bare Z beside the beauty's R, G, B
        if let Some(b) = beauty {
            if groups[b].index("Z").is_some() {
                return Some(b);
            }
        }
    }
    let _ = parts;
    None
}

/// When [`auto_group`] finds nothing for `kind`: the first group (other than the beauty)
/// named like that pass but without the channels it needs (an `albedo` with only `R, G`),
/// so that the user hears why it was passed over.
pub fn auto_unusable(kind: PassKind, groups: &[Group], beauty: Option<usize>) -> Option<usize> {
    kind.names().iter().find_map(|name| {
        layers::matching(groups, name)
            .into_iter()
            .find(|&g| Some(g) != beauty && kind.channels(&groups[g]).is_none())
    })
}

/// The note for a group [`auto_unusable`] found.
fn unusable_note(kind: PassKind, group: &Group) -> String {
    // depth is only reported, never used by the filter
    let outcome = if kind == PassKind::Depth {
        "not read"
    } else {
        "denoised without it"
    };
    format!(
        "{} is named like {} {} pass but lacks its channels ({}): {outcome}",
        group.describe(),
        kind.article(),
        kind.name(),
        kind.wants()
    )
}

/// The name a pass read from `group` is found by: the group's ([`Group::name`]), or for one
/// channel of a larger group (a bare `Z` beside `R, G, B`) that channel's full name.
pub fn label(kind: PassKind, group: &Group, parts: &[PartView]) -> String {
    match kind.channels(group) {
        Some(idx) if idx.len() == 1 && group.channels.len() > 1 => {
            parts[group.part].channels[idx[0]].clone()
        }
        _ => group.name.clone(),
    }
}

/// The parent of a group name (`ViewLayer` for `ViewLayer.Combined`).
fn parent(name: &str) -> &str {
    name.rsplit_once('.').map_or("", |(p, _)| p)
}

/// Of `found`, the group closest to the beauty: same parent, then same part, then the first.
fn closest(found: &[usize], groups: &[Group], beauty: Option<usize>) -> Option<usize> {
    let b = beauty.map(|b| &groups[b]);
    found.iter().copied().min_by_key(|&g| match b {
        Some(b) if parent(&groups[g].name) == parent(&b.name) && groups[g].part == b.part => 0,
        Some(b) if groups[g].part == b.part => 1,
        _ => 2,
    })
}

/// The group the user named for `kind`.
fn named_group(
    kind: PassKind,
    query: &str,
    _parts: &[PartView],
    groups: &[Group],
    beauty: Option<usize>,
) -> Result<usize> {
    let found: Vec<usize> = layers::matching(groups, query)
        .into_iter()
        .filter(|&g| Some(g) != beauty || kind == PassKind::Depth)
        .collect();
    if found.is_empty() {
        return Err(Error::Mismatch(format!(
            "--{} '{query}': no such channel group; the file has {}",
            kind.name(),
            layers::list(groups)
        )));
    }
    let usable: Vec<usize> = found
        .iter()
        .copied()
        .filter(|&g| kind.channels(&groups[g]).is_some())
        .collect();
    if usable.is_empty() {
        return Err(Error::Mismatch(format!(
            "--{} '{query}': {} lacks the channels of {} {} pass ({})",
            kind.name(),
            found
                .iter()
                .map(|&g| groups[g].describe())
                .collect::<Vec<_>>()
                .join(", "),
            kind.article(),
            kind.name(),
            kind.wants()
        )));
    }
    let best = closest(&usable, groups, beauty).expect("usable is not empty");
    let rank = |g: usize| {
        let b = beauty.map(|b| &groups[b]);
        match b {
            Some(b) if parent(&groups[g].name) == parent(&b.name) && groups[g].part == b.part => 0,
            Some(b) if groups[g].part == b.part => 1,
            _ => 2,
        }
    };
    let tied: Vec<usize> = usable
        .iter()
        .copied()
        .filter(|&g| rank(g) == rank(best))
        .collect();
    if tied.len() > 1 {
        return Err(Error::Mismatch(format!(
            "--{} '{query}' names several channel groups: {}; give the full name",
            kind.name(),
            tied.iter()
                .map(|&g| groups[g].display())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    Ok(best)
}

/// Reads a pass from a file of its own: in an EXR the group named like the pass, else a
/// bare group with its channels, else the file's beauty, else its only usable group.
fn from_file(kind: PassKind, path: &Path, limits: &Limits) -> Result<Raw> {
    let context = |e: Error| match e {
        Error::Io(io) => Error::Io(std::io::Error::new(
            io.kind(),
            format!(
                "can't read the {} pass {}: {io}",
                kind.name(),
                path.display()
            ),
        )),
        Error::Decode(m) => Error::Decode(format!(
            "can't read the {} pass {}: {m}",
            kind.name(),
            path.display()
        )),
        other => other,
    };
    match check_input(path).map_err(context)? {
        Format::Png if kind == PassKind::Motion => Err(Error::Unsupported(format!(
            "the motion pass {}: a PNG can't hold motion vectors (4 signed channels); give an EXR",
            path.display()
        ))),
        Format::Png => {
            let d = super::png::read_with(path, limits).map_err(context)?;
            let mut planes = d.image.color;
            if planes.len() == 1 {
                planes = vec![planes[0].clone(), planes[0].clone(), planes.remove(0)];
            }
            if kind == PassKind::Depth {
                planes.truncate(1);
            }
            Ok(Raw {
                planes,
                size: (d.image.width, d.image.height),
                used: PassUse {
                    kind,
                    group: String::new(),
                    file: Some(path.to_path_buf()),
                },
                png: true,
            })
        }
        Format::Exr => {
            let file = read_all(path, limits).map_err(context)?;
            let parts = flat_views(&file);
            let groups = layers::groups(&parts);
            let usable = |g: &usize| kind.channels(&groups[*g]).is_some();
            let pick = auto_group(kind, &parts, &groups, None)
                .or_else(|| (0..groups.len()).find(|g| groups[*g].is_bare(&parts) && usable(g)))
                .or_else(|| {
                    layers::beauty(&parts, &groups, None)
                        .ok()
                        .map(|b| b.group)
                        .filter(usable)
                })
                .or_else(|| (0..groups.len()).find(usable))
                .ok_or_else(|| {
                    Error::Mismatch(format!(
                        "the {} pass {} has no group with {}; it has {}",
                        kind.name(),
                        path.display(),
                        kind.wants(),
                        layers::list(&groups)
                    ))
                })?;
            let mut l = locate(kind, &file, &groups[pick], Some(path))?;
            if groups.len() == 1 {
                l.used.group = String::new();
            }
            Ok(Raw {
                planes: l
                    .channels
                    .iter()
                    .map(|&c| plane_of(&file, l.part, c))
                    .collect(),
                size: l.size,
                used: l.used,
                png: false,
            })
        }
    }
}

/// Albedo as linear reflectance: a PNG's decoded from sRGB, NaN set to 0.
fn albedo(raw: Raw, notes: &mut Vec<String>) -> Vec<Vec<f32>> {
    let mut planes = raw.planes;
    let mut nan = 0usize;
    for p in planes.iter_mut() {
        for v in p.iter_mut() {
            if raw.png {
                *v = crate::color::srgb_to_linear(*v / 255.0);
            } else if v.is_nan() {
                *v = 0.0;
                nan += 1;
            }
        }
    }
    if nan > 0 {
        notes.push(format!(
            "the albedo pass ({}) has {nan} NaN samples, read as 0",
            raw.used
        ));
    }
    planes
}

/// Blender's `Vector` pass (X, Y from the previous frame, Z, W to the next, y up) as
/// [`Guides::motion`] (where this frame's pixel is in the previous and the next frame, y
/// down): (X, −Y, −Z, W); non-finite vectors as no motion.
fn motion(raw: Raw, notes: &mut Vec<String>) -> Vec<Vec<f32>> {
    let mut planes = raw.planes;
    let mut bad = 0usize;
    let (before, after) = planes.split_at_mut(2);
    for [x, y] in [before, after].map(|pair| {
        let (x, y) = pair.split_at_mut(1);
        [&mut x[0], &mut y[0]]
    }) {
        for (x, y) in x.iter_mut().zip(y.iter_mut()) {
            if !(x.is_finite() && y.is_finite()) {
                (*x, *y) = (0.0, 0.0);
                bad += 1;
            }
        }
    }
    // −Y, −Z; a zero stays +0 (no motion either way)
    for plane in [1, 2] {
        planes[plane].iter_mut().for_each(|v| *v = 0.0 - *v);
    }
    if bad > 0 {
        notes.push(format!(
            "the motion pass ({}) has {bad} non-finite vectors, read as no motion",
            raw.used
        ));
    }
    planes
}

/// How a normal pass is stored, from its values ([`NormalRange::Auto`]).
pub fn detect_range(planes: &[Vec<f32>]) -> std::result::Result<NormalRange, String> {
    let (mut count, mut unit_signed, mut unit_encoded) = (0usize, 0usize, 0usize);
    let mut negative = false;
    let mut above_one = false;
    let (px, py, pz) = (&planes[0], &planes[1], &planes[2]);
    for ((&x, &y), &z) in px.iter().zip(py).zip(pz) {
        let v = [x, y, z];
        if v.iter().any(|c| !c.is_finite()) || v == [0.0; 3] {
            continue;
        }
        if v.iter().any(|&c| c < 0.0) {
            negative = true;
            break;
        }
        above_one |= v.iter().any(|&c| c > 1.0 + 1e-3);
        let len = |a: [f32; 3]| (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        let e = v.map(|c| 2.0 * c - 1.0);
        if e == [0.0; 3] {
            continue; // n·0.5 + 0.5 of a zero vector: no surface
        }
        count += 1;
        unit_signed += usize::from((len(v) - 1.0).abs() < 0.05);
        unit_encoded += usize::from((len(e) - 1.0).abs() < 0.05);
    }
    if negative || count == 0 {
        return Ok(NormalRange::Signed);
    }
    let share = |k: usize| k as f64 / count as f64;
    if !above_one && share(unit_encoded) >= 0.9 && unit_encoded > unit_signed {
        return Ok(NormalRange::Unsigned);
    }
    if share(unit_signed) >= 0.9 {
        return Ok(NormalRange::Signed);
    }
    Err(format!(
        "no component is negative, so it may be stored in [0, 1] (n*0.5+0.5), but only {:.0}% of its \
         vectors have unit length read that way ({:.0}% as stored): say how it is stored with \
         --normal-range signed or --normal-range unsigned, or go without it with --normal none",
        100.0 * share(unit_encoded),
        100.0 * share(unit_signed)
    ))
}

/// Normals, any space and length: [0, 1] ones read as 2n − 1, non-finite ones zeroed.
fn normal(raw: Raw, range: NormalRange, notes: &mut Vec<String>) -> Result<Vec<Vec<f32>>> {
    let mut planes = raw.planes;
    if raw.png {
        for p in planes.iter_mut() {
            for v in p.iter_mut() {
                *v /= 255.0;
            }
        }
    }
    let mut bad = 0usize;
    for i in 0..planes[0].len() {
        if (0..3).any(|c| !planes[c][i].is_finite()) {
            bad += 1;
            for p in planes.iter_mut() {
                p[i] = 0.0;
            }
        }
    }
    if bad > 0 {
        notes.push(format!(
            "the normal pass ({}) has {bad} pixels with NaN or infinite components, read as no surface",
            raw.used
        ));
    }
    let range = match range {
        NormalRange::Auto => detect_range(&planes)
            .map_err(|m| Error::Mismatch(format!("the normal pass ({}): {m}", raw.used)))?,
        r => r,
    };
    if range == NormalRange::Unsigned {
        for i in 0..planes[0].len() {
            if (0..3).all(|c| planes[c][i] == 0.0) {
                continue; // written as 0: no surface
            }
            for p in planes.iter_mut() {
                p[i] = 2.0 * p[i] - 1.0;
            }
        }
        notes.push(format!(
            "the normal pass ({}) is stored in [0, 1]: read as 2n-1",
            raw.used
        ));
    }
    Ok(planes)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn planes(v: &[[f32; 3]]) -> Vec<Vec<f32>> {
        (0..3).map(|c| v.iter().map(|p| p[c]).collect()).collect()
    }

    #[test]
    fn normal_ranges_are_told_apart() {
        let signed = planes(&[[0.0, 0.0, 1.0], [0.6, -0.8, 0.0], [0.0, 0.0, 0.0]]);
        assert_eq!(detect_range(&signed), Ok(NormalRange::Signed));
        // all in the positive octant, unit length as stored
        let octant = planes(&[[0.0, 0.0, 1.0], [0.6, 0.8, 0.0], [1.0, 0.0, 0.0]]);
        assert_eq!(detect_range(&octant), Ok(NormalRange::Signed));
        let encoded = planes(&[[0.5, 0.5, 1.0], [0.8, 0.1, 0.5], [0.5, 0.5, 0.0], [0.0; 3]]);
        assert_eq!(detect_range(&encoded), Ok(NormalRange::Unsigned));
        let unclear = planes(&[[0.2, 0.2, 0.2], [0.3, 0.1, 0.4]]);
        assert!(detect_range(&unclear)
            .unwrap_err()
            .contains("--normal-range"));
    }
}
