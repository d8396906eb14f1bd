//! Atomic file replacement: write to a temporary file in the destination's folder, flush
//! and sync it, then rename it over the destination. A failure removes the temporary file;
//! an interrupt (the binary's Ctrl-C handler calls [`remove_pending`]) does too. Either
//! way the destination is the old file or the complete new one, never a half-written one.

use crate::error::Result;
use std::fs::{self, File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Mutex, MutexGuard};

/// Temporary files being written. A temporary file is created only while this lock is
/// held, so an interrupt that holds it sees every file that exists.
static PENDING: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());
static COUNTER: AtomicU64 = AtomicU64::new(0);
static STOPPED: AtomicBool = AtomicBool::new(false);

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
    let tmp = temp_path(path);
    let file = OpenOptions::new().write(true).create_new(true).open(&tmp)?;
    PENDING
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .push(tmp.clone());
    let result = (|| {
        let mut w = BufWriter::new(file);
        fill(&mut w)?;
        w.flush()?;
        let file = w.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        if let Ok(meta) = fs::metadata(path) {
            // Keep the permissions of the file being replaced.
            let _ = fs::set_permissions(&tmp, meta.permissions());
        }
        fs::rename(&tmp, path)?;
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
    use crate::error::Error;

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
        write_with(&p, |w| Ok(w.write_all(b"new")?)).unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"new");
        assert_eq!(fs::read_dir(&d).unwrap().count(), 1);
        fs::remove_dir_all(d).unwrap();
    }
}
