//! Shared helpers for the workspace's integration tests (in `tests/tests/`).
//!
//! The tests drive the real plant and controller together: the closed-loop gear shift,
//! the FTP-75 drive cycle, determinism, and (with the runtime) the two-process runs.

use std::sync::mpsc;
use std::thread;
use std::time::Duration;

/// Runs `work` on its own thread and fails the test if it has not finished within
/// `limit`: a hang fails instead of blocking CI. This is a watchdog, not a speed assertion:
/// the limits are many times what the work needs.
pub fn with_watchdog<T: Send + 'static>(
    name: &str,
    limit: Duration,
    work: impl FnOnce() -> T + Send + 'static,
) -> T {
    let (done_tx, done_rx) = mpsc::channel();
    let handle = thread::Builder::new()
        .name(name.to_string())
        .spawn(move || {
            let out = work();
            let _ = done_tx.send(());
            out
        })
        .unwrap_or_else(|e| panic!("{name}: cannot spawn the worker thread: {e}"));
    match done_rx.recv_timeout(limit) {
        Ok(()) => handle
            .join()
            .unwrap_or_else(|_| panic!("{name}: the worker panicked")),
        Err(mpsc::RecvTimeoutError::Disconnected) => match handle.join() {
            Ok(out) => out,
            Err(panic) => std::panic::resume_unwind(panic),
        },
        Err(mpsc::RecvTimeoutError::Timeout) => {
            panic!("{name}: watchdog fired after {limit:?}: the run hangs")
        }
    }
}
