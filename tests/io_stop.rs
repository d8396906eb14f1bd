//! `io::atomic::stop` (the signal handler's call), in a process of its own: it removes
//! the temporary file of a write in progress, and no write starts after it.

use awam::io::atomic;
use awam::Error;
use std::io::Write;
use std::sync::mpsc;

#[test]
fn stop_removes_writes_in_progress_and_refuses_new_ones() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("a.png");
    let (started_tx, started_rx) = mpsc::channel();
    let (go_tx, go_rx) = mpsc::channel::<()>();
    let writer = {
        let out = out.clone();
        std::thread::spawn(move || {
            atomic::write_with(&out, |w| {
                w.write_all(b"partial")?;
                w.flush()?;
                started_tx.send(()).unwrap();
                go_rx.recv().unwrap();
                Ok(w.write_all(b" rest")?)
            })
        })
    };
    started_rx.recv().unwrap();
    assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 1);
    let guard = atomic::stop();
    assert_eq!(
        std::fs::read_dir(d.path()).unwrap().count(),
        0,
        "the temporary file of the write in progress is still there"
    );
    drop(guard);
    // After stop, even with its lock released, nothing new is created.
    let later = d.path().join("b.png");
    let r = atomic::write_with(&later, |w| Ok(w.write_all(b"new")?));
    assert!(matches!(r, Err(Error::Interrupted)), "{r:?}");
    assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 0);
    go_tx.send(()).unwrap();
    assert!(writer.join().unwrap().is_err());
    assert!(!out.exists());
    assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 0);
}
