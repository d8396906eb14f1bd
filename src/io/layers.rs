//! Channel groups of an EXR file, and which of them is the beauty and which are the render
//! passes (albedo, normal, depth).
//!
//! A channel group is a dotted prefix of channel names inside one part:
//! `ViewLayer.Denoising Albedo.R` is channel `R` of group `ViewLayer.Denoising Albedo`, and
//! bare `R`, `G`, `B` form the group with no prefix. In a multi-part file a part is a layer:
//! its name comes first (`albedo` for the bare channels of a part named `albedo`,
//! `beauty.diffuse` for `diffuse.R` in a part named `beauty`).
//!
//! A group is named on the command line by its full name or by its last component
//! (`Denoising Albedo` finds `ViewLayer.Denoising Albedo`), exactly, or else ignoring case.
//!
//! The beauty, unless `--layer` names it: bare `R, G, B[, A]` (or `Y`) in a part that is
//! not a pass (a part named `albedo` is not the beauty; a part named `beauty` is preferred);
//! else a `Noisy Image` group (Blender writes it when its own denoiser ran, and `Combined` is
//! then already denoised); else `Combined`; else a part or group named `beauty` (or
//! RenderMan's `Ci`); else the one group with `R, G, B` whose name is not a pass's (with
//! several, the file is refused and `--layer` must choose); else the first bare `R, G, B` or
//! `Y` anywhere (a lone part named like a pass).

use crate::error::{Error, Result};

/// One part of an EXR file as the selection sees it: its name, size and channel names.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PartView {
    /// The part's `name` attribute, if any.
    pub name: Option<String>,
    /// Width and height of the part's data window.
    pub size: (usize, usize),
    /// Full channel names, in the part's order.
    pub channels: Vec<String>,
}

/// A channel group: channels of one part that share a dotted prefix.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Group {
    /// The name the group is found by (part name first in a named part); empty for bare
    /// channels in a part without a name.
    pub name: String,
    /// Index of the part that holds it.
    pub part: usize,
    /// The channel names after the prefix (`R`, `X`, …) with their index in the part.
    pub channels: Vec<(String, usize)>,
}

impl Group {
    /// The last dot-separated component of the name (`Denoising Albedo`).
    pub fn last(&self) -> &str {
        self.name.rsplit('.').next().unwrap_or(&self.name)
    }

    /// Whether the group is made of bare channels (no prefix within its part).
    pub fn is_bare(&self, parts: &[PartView]) -> bool {
        let part = &parts[self.part];
        self.channels
            .first()
            .is_some_and(|(_, i)| !part.channels[*i].contains('.'))
    }

    /// The part index of the channel named `suffix` in the group.
    pub fn index(&self, suffix: &str) -> Option<usize> {
        self.channels
            .iter()
            .find(|(s, _)| s == suffix)
            .map(|(_, i)| *i)
    }

    /// The first of `sets` (e.g. `["R","G","B"]`, `["r","g","b"]`) the group has all of.
    pub fn find_set(&self, sets: &[[&str; 3]]) -> Option<[usize; 3]> {
        sets.iter()
            .find_map(|s| Some([self.index(s[0])?, self.index(s[1])?, self.index(s[2])?]))
    }

    /// The group's name for messages: `(bare channels)` for the unnamed one.
    pub fn display(&self) -> String {
        if self.name.is_empty() {
            "(bare channels)".into()
        } else {
            self.name.clone()
        }
    }

    /// `name (R, G, B)`: the group with its channels, for lists in messages.
    pub fn describe(&self) -> String {
        let ch: Vec<&str> = self.channels.iter().map(|(s, _)| s.as_str()).collect();
        format!("{} ({})", self.display(), ch.join(", "))
    }
}

/// The groups of `parts`, in file order (part by part, each group where its first channel is).
pub fn groups(parts: &[PartView]) -> Vec<Group> {
    let mut out: Vec<Group> = Vec::new();
    for (pi, part) in parts.iter().enumerate() {
        let first = out.len();
        for (ci, ch) in part.channels.iter().enumerate() {
            let (prefix, suffix) = ch.rsplit_once('.').unwrap_or(("", ch.as_str()));
            let name = match &part.name {
                None => prefix.to_string(),
                Some(p) if prefix.is_empty() => p.clone(),
                Some(p) if prefix == p || prefix.starts_with(&format!("{p}.")) => prefix.into(),
                Some(p) => format!("{p}.{prefix}"),
            };
            match out[first..].iter_mut().find(|g| g.name == name) {
                Some(g) => g.channels.push((suffix.to_string(), ci)),
                None => out.push(Group {
                    name,
                    part: pi,
                    channels: vec![(suffix.to_string(), ci)],
                }),
            }
        }
    }
    out
}

/// Colour channel names of a beauty, in the order tried.
const RGB: [[&str; 3]; 2] = [["R", "G", "B"], ["r", "g", "b"]];

/// The channels of a beauty in `group`: colour (R, G, B or Y) and alpha, as part indices.
fn beauty_channels(group: &Group) -> Option<(Vec<usize>, Option<usize>)> {
    let alpha = group.index("A").or_else(|| group.index("a"));
    if let Some(rgb) = group.find_set(&RGB) {
        return Some((rgb.to_vec(), alpha));
    }
    let y = group.index("Y").or_else(|| group.index("y"))?;
    Some((vec![y], alpha))
}

/// The beauty chosen in a file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Beauty {
    /// Index of its group in [`groups`]' list.
    pub group: usize,
    /// Its part.
    pub part: usize,
    /// Colour channels (R, G, B or Y), as indices into the part's channel list.
    pub color: Vec<usize>,
    /// The alpha channel, if any.
    pub alpha: Option<usize>,
}

/// Names of render passes, matched against a group's last component, in order of
/// preference (exactly first, then ignoring case).
pub const ALBEDO_NAMES: [&str; 6] = [
    "Denoising Albedo",
    "albedo",
    "denoise_albedo",
    "diffuse_albedo",
    "VisibleDiffuse",
    "DiffCol",
];

/// Normal pass names, in order of preference; Blender's plain world-space `Normal` comes
/// after its `Denoising Normal`, pbrt-v4's shading `Ns` before its geometric `N`.
pub const NORMAL_NAMES: [&str; 7] = [
    "Denoising Normal",
    "normal",
    "sh_normal",
    "Ns",
    "N",
    "Normals",
    "geo_normal",
];

/// Depth pass names, in order of preference.
pub const DEPTH_NAMES: [&str; 4] = ["Denoising Depth", "depth", "Z", "zfiltered"];

/// Motion vector pass names: Blender's `Vector` (X, Y to the previous frame, Z, W to the
/// next).
pub const MOTION_NAMES: [&str; 1] = ["Vector"];

/// Whether `name` (a part's or a group's last component) is a known pass name.
fn is_pass_name(name: &str) -> bool {
    ALBEDO_NAMES
        .iter()
        .chain(&NORMAL_NAMES)
        .chain(&DEPTH_NAMES)
        .chain(&MOTION_NAMES)
        .any(|n| n.eq_ignore_ascii_case(name))
        || ["variance", "alpha", "P", "Cryptomatte"]
            .iter()
            .any(|n| n.eq_ignore_ascii_case(name))
}

/// The groups matching `query` at the best level: full name exactly, last component
/// exactly, full name ignoring case, last component ignoring case.
pub fn matching(groups: &[Group], query: &str) -> Vec<usize> {
    type Test = fn(&Group, &str) -> bool;
    let tests: [Test; 4] = [
        |g, q| g.name == q,
        |g, q| g.last() == q,
        |g, q| g.name.eq_ignore_ascii_case(q),
        |g, q| g.last().eq_ignore_ascii_case(q),
    ];
    for t in tests {
        let found: Vec<usize> = (0..groups.len())
            .filter(|&i| t(&groups[i], query))
            .collect();
        if !found.is_empty() {
            return found;
        }
    }
    Vec::new()
}

/// The list of groups for an error message: `a (R, G, B), b (X, Y, Z)`.
pub fn list(groups: &[Group]) -> String {
    if groups.is_empty() {
        return "no channels".into();
    }
    groups
        .iter()
        .map(Group::describe)
        .collect::<Vec<_>>()
        .join(", ")
}

/// Whether a group's name marks it as a render pass rather than a beauty.
pub fn is_pass(groups: &[Group], parts: &[PartView], g: usize) -> bool {
    is_pass_name(groups[g].last())
        || parts[groups[g].part]
            .name
            .as_deref()
            .is_some_and(is_pass_name)
}

/// The beauty of a file: the group `layer` names (or a part by that name), else by the rules
/// in the module's documentation.
pub fn beauty(parts: &[PartView], groups: &[Group], layer: Option<&str>) -> Result<Beauty> {
    let make = |gi: usize| {
        beauty_channels(&groups[gi]).map(|(color, alpha)| Beauty {
            group: gi,
            part: groups[gi].part,
            color,
            alpha,
        })
    };
    if let Some(q) = layer {
        let mut found = matching(groups, q);
        if found.is_empty() {
            // a part by name, whatever its channels' prefixes
            found = (0..groups.len())
                .filter(|&i| {
                    parts[groups[i].part]
                        .name
                        .as_deref()
                        .is_some_and(|n| n == q || n.eq_ignore_ascii_case(q))
                })
                .collect();
        }
        if found.is_empty() {
            return Err(Error::InvalidParameter(format!(
                "--layer '{q}': the file has no such channel group or part; it has {}",
                list(groups)
            )));
        }
        if let Some(b) = found.iter().find_map(|&g| make(g)) {
            return Ok(b);
        }
        return Err(Error::InvalidParameter(format!(
            "--layer '{q}': {} has no R, G, B or Y channels",
            found
                .iter()
                .map(|&g| groups[g].describe())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    let rgb = |g: usize| make(g).filter(|b| b.color.len() == 3);
    let gray = |g: usize| make(g).filter(|b| b.color.len() == 1);
    let part_name = |g: usize| parts[groups[g].part].name.as_deref();
    let bare_main: Vec<usize> = (0..groups.len())
        .filter(|&g| groups[g].is_bare(parts) && !part_name(g).is_some_and(is_pass_name))
        .collect();
    let beauty_part = |g: usize| part_name(g).is_some_and(|n| n.eq_ignore_ascii_case("beauty"));
    // 1. bare channels, a part named beauty first
    for pick in [&rgb as &dyn Fn(usize) -> Option<Beauty>, &gray] {
        let mut ordered = bare_main.clone();
        ordered.sort_by_key(|&g| !beauty_part(g));
        if let Some(b) = ordered.into_iter().find_map(pick) {
            return Ok(b);
        }
    }
    // 2. and 3. Blender's groups, then 4. a beauty by name
    let named = |names: &[&str]| {
        (0..groups.len()).find_map(|g| {
            names
                .iter()
                .any(|n| groups[g].last() == *n)
                .then(|| make(g))
                .flatten()
        })
    };
    for names in [
        &["Noisy Image"][..],
        &["Combined"],
        &["beauty", "Beauty", "Ci"],
    ] {
        if let Some(b) = named(names) {
            return Ok(b);
        }
    }
    if let Some(b) = (0..groups.len()).filter(|&g| beauty_part(g)).find_map(make) {
        return Ok(b);
    }
    // 5. the one group with R, G, B that is not a pass (`rgba.R`, a nested integrator's
    // `<name>.R`); with several (Blender's DiffDir, GlossCol, … without Combined) the choice
    // is the user's
    let others: Vec<Beauty> = (0..groups.len())
        .filter(|&g| !is_pass(groups, parts, g) && !groups[g].last().starts_with("Crypto"))
        .filter_map(rgb)
        .collect();
    if let [one] = others.as_slice() {
        return Ok(one.clone());
    }
    // 6. any bare one
    if others.is_empty() {
        let bare = || (0..groups.len()).filter(|&g| groups[g].is_bare(parts));
        if let Some(b) = bare().find_map(rgb).or_else(|| bare().find_map(gray)) {
            return Ok(b);
        }
    }
    Err(Error::Unsupported(format!(
        "no layer with R, G, B or Y channels to denoise (the file has {}); name one with --layer",
        list(groups)
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn part(name: Option<&str>, channels: &[&str]) -> PartView {
        PartView {
            name: name.map(String::from),
            size: (4, 4),
            channels: channels.iter().map(|c| c.to_string()).collect(),
        }
    }

    fn beauty_name(parts: &[PartView], layer: Option<&str>) -> String {
        let g = groups(parts);
        let b = beauty(parts, &g, layer).unwrap();
        g[b.group].name.clone()
    }

    #[test]
    fn groups_are_dotted_prefixes_and_parts() {
        let p = [part(
            None,
            &[
                "A",
                "B",
                "G",
                "R",
                "ViewLayer.Denoising Albedo.B",
                "ViewLayer.Denoising Albedo.G",
            ],
        )];
        let g = groups(&p);
        assert_eq!(g.len(), 2);
        assert_eq!(g[0].name, "");
        assert_eq!(g[1].name, "ViewLayer.Denoising Albedo");
        assert_eq!(g[1].last(), "Denoising Albedo");
        let q = [part(Some("beauty"), &["R"]), part(Some("albedo"), &["x.R"])];
        let g = groups(&q);
        assert_eq!(g[0].name, "beauty");
        assert_eq!(g[1].name, "albedo.x");
    }

    #[test]
    fn beauty_rules_in_order() {
        let blender = part(
            None,
            &[
                "ViewLayer.Combined.A",
                "ViewLayer.Combined.B",
                "ViewLayer.Combined.G",
                "ViewLayer.Combined.R",
                "ViewLayer.Noisy Image.B",
                "ViewLayer.Noisy Image.G",
                "ViewLayer.Noisy Image.R",
            ],
        );
        assert_eq!(
            beauty_name(std::slice::from_ref(&blender), None),
            "ViewLayer.Noisy Image"
        );
        assert_eq!(
            beauty_name(std::slice::from_ref(&blender), Some("Combined")),
            "ViewLayer.Combined"
        );
        let apple = [
            part(Some("albedo"), &["B", "G", "R"]),
            part(Some("beauty"), &["A", "B", "G", "R"]),
        ];
        assert_eq!(beauty_name(&apple, None), "beauty");
        let only_pass = [part(Some("albedo"), &["B", "G", "R"])];
        assert_eq!(beauty_name(&only_pass, None), "albedo");
        let nested = [part(
            None,
            &[
                "albedo.R", "albedo.G", "albedo.B", "path.R", "path.G", "path.B",
            ],
        )];
        assert_eq!(beauty_name(&nested, None), "path");
        // several candidates: the user chooses
        let lights = [part(
            None,
            &[
                "V.DiffDir.R",
                "V.DiffDir.G",
                "V.DiffDir.B",
                "V.Emit.R",
                "V.Emit.G",
                "V.Emit.B",
            ],
        )];
        let e = beauty(&lights, &groups(&lights), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("V.DiffDir (R, G, B), V.Emit (R, G, B)"), "{e}");
        let none = [part(None, &["N.X", "N.Y", "N.Z"])];
        let e = beauty(&none, &groups(&none), None).unwrap_err().to_string();
        assert!(e.contains("N (X, Y, Z)"), "{e}");
        let e = beauty(&none, &groups(&none), Some("nope"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("no such channel group"), "{e}");
    }

    #[test]
    fn matching_prefers_exact_then_last_component_then_case() {
        let p = [part(
            None,
            &[
                "ViewLayer.Normal.X",
                "ViewLayer.Denoising Normal.X",
                "normal.X",
            ],
        )];
        let g = groups(&p);
        assert_eq!(matching(&g, "Normal"), vec![0]);
        assert_eq!(matching(&g, "normal"), vec![2]);
        assert_eq!(matching(&g, "NORMAL"), vec![2]);
        assert_eq!(matching(&g, "denoising normal"), vec![1]);
        assert_eq!(matching(&g, "ViewLayer.Denoising Normal"), vec![1]);
        assert!(matching(&g, "albedo").is_empty());
    }
}
