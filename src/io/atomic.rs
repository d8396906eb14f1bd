//! Atomic file replacement: write to a temporary file in the destination's folder, flush
//! and sync it, then rename it over the destination. A failure removes the temporary file;
//! an interrupt (the binary's signal handler calls [`stop`]) does too. Either
//! way the destination is the old file or the complete new one, never a half-written one.

use crate::error::{Error, Result};
use std::fs::{self, File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Mutex, MutexGuard};

/// Temporary files being written. A temporary file is created only while this lock is
/// held, so an interrupt that holds it sees every file that exists.
static PENDING: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());
static COUNTER: AtomicU64 = AtomicU64::new(0);
static STOPPED: AtomicBool = AtomicBool::new(false);
/// The paths (as the callers named them) whose new file this process has renamed into
/// place. A path is added under the `PENDING` lock, in the same step as its rename, so an
/// interrupt that holds that lock sees every file that is complete.
static COMMITTED: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// The temporary name used while writing `path`: hidden, in the same folder, unique per
/// process and call, ending in `.awam-tmp`.
fn temp_path(path: &Path) -> PathBuf {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    dir.join(format!(".{name}.{}-{n}.awam-tmp", std::process::id()))
}

/// Writes `path` through `fill`, atomically.
pub fn write_with(
    path: &Path,
    fill: impl FnOnce(&mut BufWriter<File>) -> Result<()>,
) -> Result<()> {
    write_with_fixup(path, fill, |_| Ok(()))
}

/// Writes `path` through `fill`, then lets `fixup` edit the complete temporary file (opened
/// for reading and writing) before it is synced and renamed over the destination.
///
/// A symbolic link at `path` is kept and written through: the file replaced is the link's
/// final target, and the temporary file is made in the target's folder. Anything there that
/// is not a regular file (a folder, a device such as `/dev/full`, a FIFO) is refused. The
/// permissions of a regular file being replaced are kept; a new file gets the default ones.
pub fn write_with_fixup(
    path: &Path,
    fill: impl FnOnce(&mut BufWriter<File>) -> Result<()>,
    fixup: impl FnOnce(&mut File) -> Result<()>,
) -> Result<()> {
    let (dest, replaced) = destination(path)?;
    let tmp = temp_path(&dest);
    let file = {
        // Created while the lock is held and registered before it is released, so that
        // `stop` sees every temporary file that exists; none is created after `stop`.
        let mut pending = PENDING.lock().unwrap_or_else(|e| e.into_inner());
        if STOPPED.load(Ordering::SeqCst) {
            return Err(Error::Interrupted);
        }
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .open(&tmp)
            .map_err(|e| open_error(&dest, e))?;
        pending.push(tmp.clone());
        file
    };
    let result = (|| {
        let mut w = BufWriter::with_capacity(super::BUFFER, file);
        fill(&mut w)?;
        w.flush()?;
        let mut file = w.into_inner().map_err(|e| e.into_error())?;
        fixup(&mut file)?;
        file.sync_all()?;
        if let Some(perm) = replaced {
            let _ = fs::set_permissions(&tmp, perm);
        }
        // The rename is the commit: done under the lock, and only if no interrupt came
        // first, so that an interrupt sees the file either still temporary (and removes
        // it) or complete and recorded in `COMMITTED` (and reports its frame done).
        let pending = PENDING.lock().unwrap_or_else(|e| e.into_inner());
        if STOPPED.load(Ordering::SeqCst) {
            return Err(Error::Interrupted);
        }
        fs::rename(&tmp, &dest)?;
        COMMITTED
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push(path.to_path_buf());
        drop(pending);
        Ok(())
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    PENDING
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .retain(|p| p != &tmp);
    result
}

fn io_error(kind: io::ErrorKind, msg: String) -> Error {
    Error::Io(io::Error::new(kind, msg))
}

/// The file a write to `path` replaces (`path`, or the final target of the symbolic links
/// at `path`), and the permissions of the regular file there, if there is one.
fn destination(path: &Path) -> Result<(PathBuf, Option<fs::Permissions>)> {
    if path.as_os_str().as_encoded_bytes().ends_with(b"/") || path.file_name().is_none() {
        return Err(io_error(
            io::ErrorKind::InvalidInput,
            format!("{} names a folder, not a file", path.display()),
        ));
    }
    let mut p = path.to_path_buf();
    for _ in 0..40 {
        let meta = match fs::symlink_metadata(&p) {
            Ok(m) => m,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok((p, None)),
            Err(e) => return Err(open_error(&p, e)),
        };
        let ty = meta.file_type();
        if ty.is_symlink() {
            let target = fs::read_link(&p)?;
            p = match p.parent() {
                Some(dir) if target.is_relative() => dir.join(target),
                _ => target,
            };
        } else if ty.is_dir() {
            return Err(io_error(
                io::ErrorKind::IsADirectory,
                format!("{} is a folder, not a file", p.display()),
            ));
        } else if ty.is_file() {
            return Ok((p, Some(meta.permissions())));
        } else {
            return Err(io_error(
                io::ErrorKind::InvalidInput,
                format!(
                    "{} is not a regular file (a device, FIFO or socket); awam only replaces regular files",
                    p.display()
                ),
            ));
        }
    }
    Err(io_error(
        io::ErrorKind::InvalidInput,
        format!("{}: too many levels of symbolic links", path.display()),
    ))
}

/// A clearer error for a temporary file that could not be created next to `dest`.
fn open_error(dest: &Path, e: io::Error) -> Error {
    let dir = dest
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    match e.kind() {
        io::ErrorKind::NotFound => io_error(
            e.kind(),
            format!("the folder {} does not exist", dir.display()),
        ),
        io::ErrorKind::NotADirectory => io_error(
            e.kind(),
            format!("{} is not a folder (a part of it is a file)", dir.display()),
        ),
        io::ErrorKind::PermissionDenied => io_error(
            e.kind(),
            format!("no permission to create a file in {}", dir.display()),
        ),
        _ => Error::Io(e),
    }
}

/// Whether this process has written `path` (named as it was given to a write) completely:
/// its new file was renamed into place. For an interrupt handler holding the lock of
/// [`stop`], the answer cannot change any more.
pub fn committed(path: &Path) -> bool {
    COMMITTED
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .iter()
        .any(|p| p == path)
}

/// For an interrupt handler: stops new writes, removes every temporary file still being
/// written and returns the lock, to be held until the process exits, so that no new
/// temporary file can appear.
pub fn stop() -> MutexGuard<'static, Vec<PathBuf>> {
    STOPPED.store(true, Ordering::SeqCst);
    let pending = PENDING.lock().unwrap_or_else(|e| e.into_inner());
    for p in pending.iter() {
        let _ = fs::remove_file(p);
    }
    pending
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir() -> PathBuf {
        let d = std::env::temp_dir().join(format!(
            "awam-atomic-{}-{}",
            std::process::id(),
            COUNTER.fetch_add(1, Ordering::Relaxed)
        ));
        fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn failure_keeps_the_old_file_and_leaves_nothing() {
        let d = dir();
        let p = d.join("out.png");
        fs::write(&p, b"old").unwrap();
        let r = write_with(&p, |w| {
            w.write_all(b"half")?;
            Err(Error::Decode("boom".into()))
        });
        assert!(r.is_err());
        assert_eq!(fs::read(&p).unwrap(), b"old");
        assert_eq!(fs::read_dir(&d).unwrap().count(), 1);
        assert!(!committed(&p), "a failed write is not complete");
        write_with(&p, |w| Ok(w.write_all(b"new")?)).unwrap();
        assert!(
            committed(&p),
            "a finished write is recorded with its rename"
        );
        assert_eq!(fs::read(&p).unwrap(), b"new");
        assert_eq!(fs::read_dir(&d).unwrap().count(), 1);
        fs::remove_dir_all(d).unwrap();
    }
}
