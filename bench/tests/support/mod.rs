//! What the benchmark tests share: running a benchmark binary under a watchdog.

use std::path::Path;
use std::process::{Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// Runs `program args`, stdout (and stderr, if given) into files, and returns its exit
/// status; kills it and fails the test if it runs past `limit` (a hang, not a slow machine:
/// the limits are many times what the work needs).
pub fn run_with_watchdog(
    program: &str,
    args: &[&str],
    stdout: &Path,
    stderr: Option<&Path>,
    limit: Duration,
) -> ExitStatus {
    let mut command = Command::new(program);
    command
        .args(args)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(stdout).expect("stdout file"));
    if let Some(path) = stderr {
        command.stderr(std::fs::File::create(path).expect("stderr file"));
    }
    let mut child = command
        .spawn()
        .unwrap_or_else(|e| panic!("starting {program}: {e}"));
    let deadline = Instant::now() + limit;
    loop {
        if let Some(status) = child.try_wait().expect("waiting for the benchmark") {
            return status;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("watchdog: {program} {args:?} did not finish within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}
