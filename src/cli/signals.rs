//! Stop signals (SIGINT, SIGTERM, SIGHUP): no half-written file survives them.

use crate::io;
use std::sync::Mutex;

/// What a stop signal prints about the work it ends, given the signal's description.
type StopReport = Box<dyn FnOnce(&'static str) + Send>;

/// The report the running command registered, if any.
static ON_STOP: Mutex<Option<StopReport>> = Mutex::new(None);

/// Makes `report` what a stop signal prints (instead of one line), after the temporary
/// files are removed and before the exit: a batch says which frames were done, running and
/// not started, and with `--json` records the frames it stopped.
pub(super) fn on_stop(report: impl FnOnce(&'static str) + Send + 'static) {
    *ON_STOP.lock().unwrap_or_else(|e| e.into_inner()) = Some(Box::new(report));
}

/// The signals that stop awam cleanly: Ctrl-C, a scheduler's or `kill`'s SIGTERM (how
/// Slurm, Deadline and others end a task at preemption or its time limit), a closed
/// terminal's SIGHUP.
const STOP_SIGNALS: [i32; 3] = [
    signal_hook::consts::SIGINT,
    signal_hook::consts::SIGTERM,
    signal_hook::consts::SIGHUP,
];

/// On a stop signal: remove every temporary file being written (finished outputs stay),
/// say so (the report of [`on_stop`], if one was registered), and exit with 128 + the
/// signal's number. A second signal while that runs does
/// nothing more: the first one's exit follows.
pub(super) fn handle_signals() {
    let Ok(mut signals) = signal_hook::iterator::Signals::new(STOP_SIGNALS) else {
        return;
    };
    std::thread::spawn(move || {
        if let Some(sig) = signals.forever().next() {
            // Hold the lock of the temporary files until the process is gone: finished
            // outputs stay, half-written ones are removed, and no new one can start.
            let _pending = io::atomic::stop();
            let name = match sig {
                signal_hook::consts::SIGINT => "interrupted",
                signal_hook::consts::SIGTERM => "terminated (SIGTERM)",
                _ => "hung up (SIGHUP)",
            };
            let report = ON_STOP.lock().unwrap_or_else(|e| e.into_inner()).take();
            match report {
                Some(report) => report(name),
                None => eprintln!("awam: {name}; no partial file is left"),
            }
            std::process::exit(128 + sig);
        }
    });
}
