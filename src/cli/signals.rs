//! Stop signals (SIGINT, SIGTERM, SIGHUP): no half-written file survives them.

use crate::io;

/// The signals that stop awam cleanly: Ctrl-C, a scheduler's or `kill`'s SIGTERM (how
/// Slurm, Deadline and others end a task at preemption or its time limit), a closed
/// terminal's SIGHUP.
const STOP_SIGNALS: [i32; 3] = [
    signal_hook::consts::SIGINT,
    signal_hook::consts::SIGTERM,
    signal_hook::consts::SIGHUP,
];

/// On a stop signal: remove every temporary file being written (finished outputs stay),
/// say so, and exit with 128 + the signal's number. A second signal while that runs does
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
            eprintln!("awam: {name}; no partial file is left");
            std::process::exit(128 + sig);
        }
    });
}
