//! Paths on the command line: their format, and whether two of them are one file.

use super::exit::usage;
use crate::io::Format;
use std::path::{Path, PathBuf};

pub(crate) fn check_format(path: &Path) -> anyhow::Result<Format> {
    Format::from_path(path).map_err(|e| usage(e.to_string()))
}

/// What a path refers to, for telling whether two paths are one file: the device and inode
/// of a file that exists (so symlinks and hard links compare equal), else the absolute path
/// with every existing ancestor resolved (symlinks and `..` included).
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub(crate) enum FileId {
    Inode(u64, u64),
    Path(PathBuf),
}

impl FileId {
    pub(crate) fn of(path: &Path) -> FileId {
        // `missing/../file` names `file`, which may exist: try the resolved path too
        let resolved = resolve(path);
        FileId::inode(path)
            .or_else(|| FileId::inode(&resolved))
            .unwrap_or(FileId::Path(resolved))
    }

    #[cfg(unix)]
    fn inode(path: &Path) -> Option<FileId> {
        use std::os::unix::fs::MetadataExt;
        let m = std::fs::metadata(path).ok()?;
        Some(FileId::Inode(m.dev(), m.ino()))
    }

    #[cfg(not(unix))]
    fn inode(_: &Path) -> Option<FileId> {
        None
    }
}

/// `path` made absolute, with its longest existing ancestor canonicalised and the rest
/// normalised lexically (`.` dropped, `..` taking off the last component).
pub(crate) fn resolve(path: &Path) -> PathBuf {
    use std::path::Component;
    let absolute = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir().unwrap_or_default().join(path)
    };
    let mut base = absolute.as_path();
    let mut rest = Vec::new();
    let canonical = loop {
        if let Ok(c) = base.canonicalize() {
            break c;
        }
        match (base.parent(), base.components().next_back()) {
            (Some(parent), Some(last)) => {
                rest.push(last.as_os_str().to_owned());
                base = parent;
            }
            // the root, which always exists unless the file system is gone
            _ => break base.to_path_buf(),
        }
    };
    let mut out = canonical;
    for name in rest.iter().rev() {
        for c in Path::new(name).components() {
            match c {
                Component::ParentDir => {
                    out.pop();
                }
                Component::CurDir => {}
                other => out.push(other.as_os_str()),
            }
        }
    }
    out
}
