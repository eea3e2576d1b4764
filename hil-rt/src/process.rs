//! Process-level facts shared by the launcher and its children: exit codes and liveness.
//!
//! The exit codes are one table for all three executables, so a script can tell from the
//! launcher's code alone how a run ended, and the launcher can pass a child's own code on.

/// Exit codes of `amt-hil`, `plant-rt` and `ctrl-rt`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(i32)]
pub enum ExitCode {
    /// Every process finished normally and the scenario succeeded.
    Success = 0,
    /// A runtime error (I/O, shared memory); the message says which.
    Error = 1,
    /// Invalid configuration or command line; nothing was run (clap uses 2 too).
    Config = 2,
    /// The run finished but the gear shift (or a scheduled shift) did not complete.
    ShiftNotCompleted = 3,
    /// A child process died during the run (signal, panic, or an unexpected exit).
    ChildDied = 4,
    /// The run hit the launcher's `--run-timeout-s`.
    TimedOut = 5,
    /// The plant ended the run in its safe state (controller lost, too many misses, the
    /// overrun policy).
    SafeState = 6,
    /// The overrun policy `stop` ended the run at the first deadline miss or overrun.
    StoppedOnMiss = 7,
    /// The controller lost its plant (the plant process died).
    PlantLost = 8,
    /// Another process already holds this role under the run prefix (a second plant or a
    /// second controller): refused.
    AlreadyAttached = 9,
    /// The controller broke the interface protocol (commands of another schema version,
    /// answers for ticks never asked): the plant refused them and ran on; its report's
    /// `protocol` section says what and when.
    ProtocolViolation = 10,
    /// No controller attached to the plant within its start-up timeout (`amt-hil serve
    /// --attach-timeout-s`, the plant's `run.startup_timeout_ms`): nothing ran.
    NoController = 11,
    /// The run ended as its processes intended, but the scenario's verdicts did not all
    /// hold (`report.json`'s `verdicts`; for `amt-hil campaign`: some case failed).
    VerdictFailed = 12,
    /// SIGINT or SIGTERM ended the run (128 + SIGINT, as shells report it).
    Interrupted = 130,
}

impl ExitCode {
    /// Every code, in table order (for the README and tests).
    pub const ALL: [ExitCode; 14] = [
        ExitCode::Success,
        ExitCode::Error,
        ExitCode::Config,
        ExitCode::ShiftNotCompleted,
        ExitCode::ChildDied,
        ExitCode::TimedOut,
        ExitCode::SafeState,
        ExitCode::StoppedOnMiss,
        ExitCode::PlantLost,
        ExitCode::AlreadyAttached,
        ExitCode::ProtocolViolation,
        ExitCode::NoController,
        ExitCode::VerdictFailed,
        ExitCode::Interrupted,
    ];

    /// The numeric code.
    pub fn code(self) -> i32 {
        self as i32
    }

    /// The code for a number, if it is one of the table's.
    pub fn from_code(code: i32) -> Option<ExitCode> {
        Self::ALL.into_iter().find(|c| c.code() == code)
    }

    /// snake_case name for reports.
    pub fn name(self) -> &'static str {
        match self {
            ExitCode::Success => "success",
            ExitCode::Error => "error",
            ExitCode::Config => "config_error",
            ExitCode::ShiftNotCompleted => "shift_not_completed",
            ExitCode::ChildDied => "child_died",
            ExitCode::TimedOut => "timed_out",
            ExitCode::SafeState => "ended_in_safe_state",
            ExitCode::StoppedOnMiss => "stopped_on_miss",
            ExitCode::PlantLost => "plant_lost",
            ExitCode::AlreadyAttached => "already_attached",
            ExitCode::ProtocolViolation => "protocol_violation",
            ExitCode::NoController => "no_controller",
            ExitCode::VerdictFailed => "verdict_failed",
            ExitCode::Interrupted => "interrupted",
        }
    }
}

/// Whether process `pid` exists and is not a zombie (a child that exited but was not reaped
/// yet counts as gone). Allocation-free: the `/proc` path is formatted on the stack.
pub fn process_alive(pid: u32) -> bool {
    let Ok(raw) = libc::pid_t::try_from(pid) else {
        return false;
    };
    if raw <= 0 {
        return false;
    }
    // SAFETY: kill with signal 0 only checks for existence and permission.
    let rc = unsafe { libc::kill(raw, 0) };
    if rc != 0 && std::io::Error::last_os_error().raw_os_error() != Some(libc::EPERM) {
        return false;
    }
    !is_zombie(pid)
}

fn is_zombie(pid: u32) -> bool {
    use std::io::Read as _;
    let mut path = [0_u8; 32];
    let mut len = 0;
    for b in b"/proc/" {
        path[len] = *b;
        len += 1;
    }
    let mut digits = itoa::Buffer::new();
    for b in digits.format(pid).as_bytes() {
        path[len] = *b;
        len += 1;
    }
    for b in b"/stat" {
        path[len] = *b;
        len += 1;
    }
    let Ok(path) = std::str::from_utf8(&path[..len]) else {
        return false;
    };
    let Ok(mut file) = std::fs::File::open(path) else {
        // Gone between kill() and here.
        return true;
    };
    let mut buf = [0_u8; 256];
    let Ok(n) = file.read(&mut buf) else {
        return false;
    };
    // `pid (comm) S ...`: the state follows the last ')'.
    let stat = &buf[..n];
    match stat.iter().rposition(|&b| b == b')') {
        Some(i) => stat.get(i + 2) == Some(&b'Z'),
        None => false,
    }
}

/// The body of a process's `main`: parses `args` (program name first) with clap (`--help`
/// and `--version` give 0, a flag clap rejects [`ExitCode::Config`]), runs it, and turns an
/// error into its exit code with one line on stderr: `<program>: error: ...`, or
/// `<program>: refused: ...` for [`ExitCode::AlreadyAttached`].
#[cfg(feature = "clap")]
pub fn cli_main<C, E, I, T>(
    program: &str,
    args: I,
    run: impl FnOnce(&C) -> Result<ExitCode, E>,
    exit_code: impl FnOnce(&E) -> ExitCode,
) -> i32
where
    C: clap::Parser,
    E: std::fmt::Display,
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let cli = match C::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() {
                ExitCode::Config.code()
            } else {
                ExitCode::Success.code()
            };
        }
    };
    match run(&cli) {
        Ok(code) => code.code(),
        Err(e) => {
            let code = exit_code(&e);
            let verb = if code == ExitCode::AlreadyAttached {
                "refused"
            } else {
                "error"
            };
            eprintln!("{program}: {verb}: {e}");
            code.code()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The variants given, as an array, checked to be every variant by an exhaustive
    /// `match`: a new variant does not compile until it is listed here.
    macro_rules! every_variant {
        ($($variant:ident),+ $(,)?) => {{
            fn _exhaustive(code: ExitCode) {
                match code {
                    $(ExitCode::$variant => {})+
                }
            }
            [$(ExitCode::$variant),+]
        }};
    }

    #[test]
    fn the_table_lists_every_variant_in_order() {
        let every = every_variant![
            Success,
            Error,
            Config,
            ShiftNotCompleted,
            ChildDied,
            TimedOut,
            SafeState,
            StoppedOnMiss,
            PlantLost,
            AlreadyAttached,
            ProtocolViolation,
            NoController,
            VerdictFailed,
            Interrupted,
        ];
        assert_eq!(ExitCode::ALL.as_slice(), every.as_slice());
    }

    #[test]
    fn the_readme_table_has_a_row_per_code_in_order() {
        let readme = include_str!("../../README.md");
        let rows: Vec<usize> = ExitCode::ALL
            .iter()
            .map(|c| {
                let row = format!("| {} | `{}` |", c.code(), c.name());
                readme
                    .find(&row)
                    .unwrap_or_else(|| panic!("README has no row `{row}`"))
            })
            .collect();
        assert!(rows.windows(2).all(|w| w[0] < w[1]), "in table order");
    }

    #[test]
    fn exit_codes_and_names_are_distinct_and_codes_round_trip() {
        let mut codes: Vec<i32> = ExitCode::ALL.iter().map(|c| c.code()).collect();
        codes.sort_unstable();
        codes.dedup();
        assert_eq!(codes.len(), ExitCode::ALL.len());
        let mut names: Vec<&str> = ExitCode::ALL.iter().map(|c| c.name()).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), ExitCode::ALL.len());
        for c in ExitCode::ALL {
            assert_eq!(ExitCode::from_code(c.code()), Some(c));
        }
        assert_eq!(ExitCode::from_code(42), None);
    }

    #[test]
    fn liveness_tells_running_exited_and_zombie_processes_apart() {
        assert!(process_alive(std::process::id()));
        assert!(!process_alive(0));
        let mut child = std::process::Command::new("sleep")
            .arg("5")
            .spawn()
            .expect("sleep");
        assert!(process_alive(child.id()));
        // SAFETY: SIGKILL to our own, not yet reaped child.
        unsafe {
            libc::kill(child.id() as libc::pid_t, libc::SIGKILL);
        }
        // Not reaped yet: a zombie, which counts as gone.
        let t0 = std::time::Instant::now();
        while process_alive(child.id()) && t0.elapsed() < std::time::Duration::from_secs(5) {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        assert!(!process_alive(child.id()));
        child.wait().expect("reap");
        assert!(!process_alive(child.id()));
    }
}
