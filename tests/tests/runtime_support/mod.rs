//! Shared helpers of the `runtime_*` tests: the process binaries and small report readers.
//!
//! How the tests find `plant-rt` and `ctrl-rt`: on first use they run
//! `$CARGO build -p plant-rt -p ctrl-rt -p amt-hil` (with `--release` when the test itself is a release
//! build) into the test's own target directory (derived from the test executable's path:
//! `<target>/<profile>/deps/<test>`), then use `<target>/<profile>/{plant-rt,ctrl-rt}`. When
//! `cargo test --workspace` already built them this is a no-op check; it never depends on
//! a stale binary from another profile. `$CARGO` is the cargo that runs the tests.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use amt_hil::launch::{LaunchError, LaunchOutcome, LaunchSettings, launch};

static BIN_DIR: OnceLock<PathBuf> = OnceLock::new();

/// The folder holding freshly built `plant-rt`, `ctrl-rt` and `amt-hil`.
pub fn bin_dir() -> PathBuf {
    BIN_DIR
        .get_or_init(|| {
            let exe = std::env::current_exe().expect("test executable path");
            // <target>/<profile>/deps/<test-binary>
            let profile_dir = exe
                .parent()
                .and_then(Path::parent)
                .expect("test executable lives in <target>/<profile>/deps");
            let target_dir = profile_dir.parent().expect("target dir");
            let release = profile_dir.file_name().is_some_and(|n| n == "release");
            let mut cmd = Command::new(env!("CARGO"));
            cmd.args([
                "build", "--quiet", "-p", "plant-rt", "-p", "ctrl-rt", "-p", "amt-hil",
            ])
            .arg("--target-dir")
            .arg(target_dir)
            .current_dir(env!("CARGO_MANIFEST_DIR"));
            if release {
                cmd.arg("--release");
            }
            let status = cmd.status().expect("running cargo build for the binaries");
            assert!(
                status.success(),
                "cargo build -p plant-rt -p ctrl-rt -p amt-hil failed"
            );
            for b in ["plant-rt", "ctrl-rt", "amt-hil"] {
                assert!(profile_dir.join(b).exists(), "{b} not built");
            }
            profile_dir.to_path_buf()
        })
        .clone()
}

/// A test's output folder: created fresh and empty, removed when the test passes (kept
/// when it fails, to look at).
pub struct OutDir(PathBuf);

impl OutDir {
    /// The folder.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl std::ops::Deref for OutDir {
    type Target = Path;

    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for OutDir {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for OutDir {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// A fresh, empty output folder for one test (removed when the test passes).
pub fn out_dir(name: &str) -> OutDir {
    let dir = std::env::temp_dir().join(format!("amt-hil-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("creating the output folder");
    OutDir(dir)
}

/// Runs the `amt-hil` binary with `args` in its own process group (stdin closed, output
/// captured): the watchdog kills it with its children past `limit`, and the test fails if
/// it leaves a child behind.
pub fn run_amt_hil<S: AsRef<std::ffi::OsStr>>(
    args: impl IntoIterator<Item = S>,
    limit: std::time::Duration,
) -> std::process::Output {
    let mut command = Command::new(bin_dir().join("amt-hil"));
    command.args(args);
    tests::process::output_within("amt-hil", command, limit)
}

/// A launch on its own thread ([`amt_hil::launch::launch`] with the children as processes).
/// If the test fails before [`Launch::finish`], dropping it raises the shutdown flag, so the
/// launcher stops its children (SIGTERM, then SIGKILL) instead of leaving them running.
pub struct Launch {
    shutdown: hil_rt::ShutdownFlag,
    handle: Option<std::thread::JoinHandle<Result<LaunchOutcome, LaunchError>>>,
}

impl Launch {
    /// Starts `settings` with `shutdown` as its Ctrl-C flag.
    pub fn start(settings: LaunchSettings, shutdown: hil_rt::ShutdownFlag) -> Self {
        let flag = shutdown.clone();
        let handle = std::thread::Builder::new()
            .name("launcher".to_owned())
            .spawn(move || launch(&settings, &flag))
            .expect("spawning the launcher thread");
        Self {
            shutdown,
            handle: Some(handle),
        }
    }

    /// Waits for the launch's outcome, at most `limit` (a watchdog: the launch is stopped
    /// and the test fails past it).
    pub fn finish(mut self, limit: std::time::Duration) -> LaunchOutcome {
        let handle = self.handle.take().expect("finished once");
        let t0 = std::time::Instant::now();
        while !handle.is_finished() {
            if t0.elapsed() > limit {
                self.handle = Some(handle);
                panic!("watchdog: the launch did not end within {limit:?} (stopping it)");
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        match handle.join() {
            Ok(result) => result.expect("launch"),
            Err(panic) => std::panic::resume_unwind(panic),
        }
    }
}

impl Drop for Launch {
    fn drop(&mut self) {
        if let Some(handle) = self.handle.take() {
            // Ctrl-C for the launcher: it stops both children and ends (its stop grace is
            // 5 s before SIGKILL; this waits a little longer, then gives up on the thread).
            self.shutdown.raise();
            let t0 = std::time::Instant::now();
            while !handle.is_finished() && t0.elapsed() < std::time::Duration::from_secs(30) {
                std::thread::sleep(std::time::Duration::from_millis(5));
            }
        }
    }
}

/// A run prefix unique to this test and process.
pub fn prefix(name: &str) -> String {
    format!("t-{name}-{}", std::process::id())
}

/// A report as the JSON it writes (for assertions on the file's keys).
pub fn report_json(report: &amt_hil::Report) -> serde_json::Value {
    serde_json::to_value(report).expect("a report serializes")
}

/// Reads a JSON file.
pub fn json(path: &Path) -> serde_json::Value {
    let text =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("parsing {}: {e}", path.display()))
}

/// The rows of a trajectory CSV.
pub fn rows(path: &Path) -> Vec<hil_rt::TrajectoryRow> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("reading {}: {e}", path.display()))
        .lines()
        .skip(1)
        .map(|l| hil_rt::TrajectoryRow::parse_csv_line(l).expect("trajectory row"))
        .collect()
}

/// The metric `name` of a `deadline` section.
pub fn metric<'a>(deadline: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    deadline["metrics"]
        .as_array()
        .expect("metrics")
        .iter()
        .find(|m| m["name"] == name)
        .unwrap_or_else(|| panic!("metric {name} missing"))
}

/// Pids of running processes whose command line contains every one of `needles`.
pub fn find_processes(needles: &[&str]) -> Vec<i32> {
    let mut pids = Vec::new();
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return pids;
    };
    for entry in entries.flatten() {
        let Some(pid) = entry
            .file_name()
            .to_str()
            .and_then(|s| s.parse::<i32>().ok())
        else {
            continue;
        };
        let Ok(cmdline) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        let text = String::from_utf8_lossy(&cmdline).replace('\0', " ");
        if needles.iter().all(|n| text.contains(n)) {
            pids.push(pid);
        }
    }
    pids
}

/// Waits (bounded) until the log file at `path` contains `needle`.
pub fn wait_for_log_line(path: &Path, needle: &str, limit: std::time::Duration) {
    let t0 = std::time::Instant::now();
    loop {
        if std::fs::read_to_string(path).is_ok_and(|text| text.contains(needle)) {
            return;
        }
        assert!(
            t0.elapsed() < limit,
            "{needle:?} not in {} after {limit:?}",
            path.display()
        );
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
}

/// Waits (bounded) until the trajectory CSV at `path`, as the plant streams it, holds a
/// row for which `wanted` is true (a partly written last line is not read); returns it.
pub fn wait_for_row(
    path: &Path,
    wanted: impl Fn(&hil_rt::TrajectoryRow) -> bool,
    limit: std::time::Duration,
) -> hil_rt::TrajectoryRow {
    let t0 = std::time::Instant::now();
    loop {
        // Only whole lines: the last one may be cut where the writer is (and a cut number
        // still parses).
        if let Ok(text) = std::fs::read_to_string(path)
            && let Some(row) = text[..text.rfind('\n').map_or(0, |i| i + 1)]
                .lines()
                .skip(1)
                .filter_map(|l| hil_rt::TrajectoryRow::parse_csv_line(l).ok())
                .find(|r| wanted(r))
        {
            return row;
        }
        assert!(
            t0.elapsed() < limit,
            "no such row in {} after {limit:?}",
            path.display()
        );
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
}

/// The histogram of a `.hlog` that holds one interval (a process's timing file, ns).
pub fn hlog_histogram(path: &Path) -> hdrhistogram::Histogram<u64> {
    use base64::Engine as _;
    use hdrhistogram::serialization::Deserializer;
    use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    let mut found = None;
    for entry in IntervalLogIterator::new(&bytes) {
        if let Ok(LogEntry::Interval(interval)) = entry {
            let raw = base64::engine::general_purpose::STANDARD
                .decode(interval.encoded_histogram())
                .expect("base64");
            let h: hdrhistogram::Histogram<u64> = Deserializer::new()
                .deserialize(&mut std::io::Cursor::new(raw))
                .expect("an interval histogram");
            assert!(found.is_none(), "one interval per file");
            found = Some(h);
        }
    }
    found.unwrap_or_else(|| panic!("no interval in {}", path.display()))
}

/// Sends `signal` to `pid`.
pub fn signal(pid: i32, signal: i32) {
    // SAFETY: kill(2) on a pid of this test's own child processes.
    let rc = unsafe { libc::kill(pid, signal) };
    assert_eq!(rc, 0, "kill({pid}, {signal})");
}

/// A controller for the plant-node tests, in a thread over iceoryx2 under `names`: it
/// publishes a heartbeat with `controller_pid` and `controller_kind` every loop (200 us)
/// while `answer` last returned `true`, hands every due state to `answer` (which publishes
/// what the test wants the plant to meet) and returns once the plant ends the run.
pub fn spawn_client<F>(
    names: ipc_types::ServiceNames,
    controller_pid: u32,
    controller_kind: u8,
    mut answer: F,
) -> std::thread::JoinHandle<()>
where
    F: FnMut(&hil_rt::ipc::CtrlPorts, &ipc_types::PlantState) -> bool + Send + 'static,
{
    use ipc_types::{Heartbeat, RUN_ABORTED, RUN_FINISHED, SCHEMA_VERSION};
    std::thread::spawn(move || {
        let ports = hil_rt::ipc::CtrlPorts::open(&names).expect("controller ports");
        let (mut sequence, mut beating) = (0, true);
        loop {
            if beating {
                sequence += 1;
                ports
                    .publish_heartbeat(Heartbeat {
                        schema_version: SCHEMA_VERSION,
                        controller_pid,
                        sequence,
                        publish_ns: hil_rt::monotonic_now_ns(),
                        controller_kind,
                        reserved: [0; 7],
                    })
                    .expect("heartbeat");
            }
            while let Some(state) = ports.receive_state().expect("state") {
                if state.command_due != 0 {
                    beating = answer(&ports, &state);
                }
            }
            if let Some(c) = ports.latest_control().expect("control")
                && (c.run_state == RUN_FINISHED || c.run_state == RUN_ABORTED)
            {
                return;
            }
            std::thread::sleep(std::time::Duration::from_micros(200));
        }
    })
}

/// A plant node under `prefix` for `ticks` ticks from 5 m/s in 1st on a constant 5 m/s
/// trace, in lock-step waiting on events, its configuration edited by `edit`, its
/// trajectory written to `csv` (or nowhere), run to its end under a 120 s watchdog; its
/// report.
pub fn run_plant_node(
    prefix: String,
    ticks: u64,
    csv: Option<PathBuf>,
    edit: impl FnOnce(&mut plant_rt::node::NodeConfig) + Send + 'static,
) -> plant_rt::node::PlantReport {
    use plant_rt::node::{NodeConfig, PlantNode, PlantRunSpec};
    use plant_rt::{InitialCondition, PlantParams, SpeedTrace};
    tests::with_watchdog(
        "plant node",
        std::time::Duration::from_secs(120),
        move || {
            let mut config = NodeConfig::default_embedded().expect("config");
            config.lock_step.command_wait = hil_rt::WaitStrategy::Event;
            edit(&mut config);
            let spec = PlantRunSpec {
                initial: InitialCondition {
                    gear: 1,
                    vehicle_speed_mps: 5.0,
                },
                trace: SpeedTrace::Constant(5.0),
                ticks,
                run_prefix: prefix,
            };
            let sink: Box<dyn std::io::Write + Send> = match csv {
                Some(path) => Box::new(std::io::BufWriter::new(
                    std::fs::File::create(path).expect("csv"),
                )),
                None => Box::new(std::io::sink()),
            };
            let mut node = PlantNode::new(
                &PlantParams::default_embedded(),
                config,
                spec,
                sink,
                hil_rt::ShutdownFlag::new(),
            )
            .expect("plant node");
            node.start().expect("start");
            let outcome = node.run().expect("run");
            node.finish(outcome, None).expect("finish")
        },
    )
}
