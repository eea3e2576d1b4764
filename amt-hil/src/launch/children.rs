//! The launcher's children: starting them with their logs, watching them, and the rules for
//! stopping one whose peer has ended ([`EndGame`], pure: it decides from what it is shown
//! and the instant it is given).

use std::ffi::OsString;
use std::fs::{self, File};
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use hil_rt::OutputFiles;

use super::exit::{SignalsSent, died};
use super::{ChildPrograms, ECU_CHILD_ARG, GATEWAY_CHILD_ARG, LaunchError, io};
use crate::report::ChildExit;

/// SIGTERM, then SIGKILL this long after if the child is still there.
pub const STOP_GRACE: Duration = Duration::from_secs(5);
/// A child whose peer ended normally gets this long to end by itself.
pub const END_OF_RUN_GRACE: Duration = Duration::from_secs(2);
/// After a bridge failed, the plant gets its controller-death grace plus this to notice
/// the missing answers and end the run itself.
pub const BRIDGE_FAILURE_EXTRA: Duration = Duration::from_secs(3);

/// The command that runs `role`.
fn program(programs: &ChildPrograms, role: &str) -> Result<Command, LaunchError> {
    Ok(match programs {
        ChildPrograms::SelfExe => {
            let exe = std::env::current_exe().map_err(io("locating the amt-hil executable"))?;
            let mut c = Command::new(exe);
            c.arg(role);
            c
        }
        ChildPrograms::Dir(dir) => match role {
            ECU_CHILD_ARG | GATEWAY_CHILD_ARG => {
                let mut c = Command::new(dir.join("can-bridge"));
                c.arg(if role == ECU_CHILD_ARG {
                    "ecu"
                } else {
                    "gateway"
                });
                c
            }
            _ => Command::new(dir.join(role)),
        },
    })
}

/// A child being watched.
pub struct Watched {
    /// Its role.
    pub name: &'static str,
    child: Child,
    /// Its exit status, once it ended.
    pub status: Option<ExitStatus>,
    /// When SIGTERM was sent.
    term_sent: Option<Instant>,
    kill_sent: bool,
}

impl Watched {
    /// Starts `role` with `args`, its stdout and stderr into `<role>.log` in the output
    /// folder.
    pub fn spawn(
        programs: &ChildPrograms,
        files: &OutputFiles,
        role: &'static str,
        args: &[OsString],
    ) -> Result<Self, LaunchError> {
        let log_path = files.log(role);
        let log =
            File::create(&log_path).map_err(io(format!("creating {}", log_path.display())))?;
        let log_err = log
            .try_clone()
            .map_err(io(format!("duplicating {}", log_path.display())))?;
        let child = program(programs, role)?
            .args(args)
            .stdin(Stdio::null())
            .stdout(log)
            .stderr(log_err)
            .spawn()
            .map_err(io(format!("starting {role}")))?;
        Ok(Self {
            name: role,
            child,
            status: None,
            term_sent: None,
            kill_sent: false,
        })
    }

    /// Whether it has ended (reaps it when it has).
    pub fn poll(&mut self) -> Result<bool, LaunchError> {
        if self.status.is_none() {
            self.status = self
                .child
                .try_wait()
                .map_err(io(format!("waiting for {}", self.name)))?;
        }
        Ok(self.status.is_some())
    }

    /// It ended with exit code 0.
    pub fn succeeded(&self) -> bool {
        self.status.is_some_and(|s| s.success())
    }

    /// It ended otherwise.
    pub fn failed(&self) -> bool {
        self.status.is_some_and(|s| !s.success())
    }

    /// SIGTERM now, SIGKILL if it is still there [`STOP_GRACE`] later.
    pub fn stop(&mut self) {
        if self.status.is_some() {
            return;
        }
        match self.term_sent {
            None => {
                if let Ok(pid) = libc::pid_t::try_from(self.child.id()) {
                    // SAFETY: plain kill(2) on our own child's pid (not yet reaped, so not
                    // reused).
                    unsafe {
                        libc::kill(pid, libc::SIGTERM);
                    }
                }
                self.term_sent = Some(Instant::now());
            }
            Some(t) if t.elapsed() > STOP_GRACE => {
                let _ = self.child.kill();
                self.kill_sent = true;
            }
            Some(_) => {}
        }
    }

    /// Kills and reaps it at once (a launch that failed half-way).
    pub fn kill_now(&mut self) {
        let _ = self.child.kill();
        self.kill_sent = true;
        let _ = self.child.wait();
    }

    /// How it ended.
    pub fn exit(&self) -> ChildExit {
        use std::os::unix::process::ExitStatusExt;
        let code = self.status.and_then(|s| s.code());
        let signal = self.status.and_then(|s| s.signal());
        ChildExit {
            name: self.name.to_owned(),
            pid: self.child.id(),
            code,
            signal,
            died_early: died(
                self.status.is_some(),
                code,
                signal,
                SignalsSent {
                    term: self.term_sent.is_some(),
                    kill: self.kill_sent,
                },
            ),
            stopped_by_launcher: self.term_sent.is_some(),
        }
    }
}

/// What the supervisor sees of the children on one look.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Seen {
    /// The plant has ended.
    pub plant_done: bool,
    /// The controller has ended.
    pub ctrl_done: bool,
    /// ... with exit code 0 (its answer to the plant's end of run).
    pub ctrl_succeeded: bool,
    /// Every bridge has ended (true without a bus).
    pub bridges_done: bool,
    /// A bridge ended with a failure.
    pub bridge_failed: bool,
    /// Ctrl-C, or the run timeout: stop everything.
    pub stop_all: bool,
}

/// Which children to stop now.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Stops {
    /// The plant.
    pub plant: bool,
    /// The controller.
    pub ctrl: bool,
    /// The bridges.
    pub bridges: bool,
}

/// The end-of-run rules: who is stopped, and when, once a child has ended before its peers.
/// Each rule's clock starts the first time its condition is seen.
#[derive(Clone, Debug)]
pub struct EndGame {
    controller_death_grace: Duration,
    ctrl_gone_at: Option<Instant>,
    plant_done_at: Option<Instant>,
    both_done_at: Option<Instant>,
    bridge_failed_at: Option<Instant>,
}

impl EndGame {
    /// Rules with this grace for a plant whose controller died (to reach and report its
    /// safe state).
    pub fn new(controller_death_grace: Duration) -> Self {
        Self {
            controller_death_grace,
            ctrl_gone_at: None,
            plant_done_at: None,
            both_done_at: None,
            bridge_failed_at: None,
        }
    }

    /// Whether the launch is over: every child has ended.
    pub fn all_done(seen: &Seen) -> bool {
        seen.plant_done && seen.ctrl_done && seen.bridges_done
    }

    /// The children to stop at `now`, given what is `seen`.
    pub fn decide(&mut self, seen: &Seen, now: Instant) -> Stops {
        let since = |slot: &mut Option<Instant>| now.duration_since(*slot.get_or_insert(now));
        let mut stops = Stops::default();
        if seen.stop_all {
            return Stops {
                plant: true,
                ctrl: true,
                bridges: true,
            };
        }
        let processes_done = seen.plant_done && seen.ctrl_done;
        // The bridges follow the plant's end of the run by themselves; a stuck one is stopped.
        if processes_done && !seen.bridges_done {
            stops.bridges = since(&mut self.both_done_at) > END_OF_RUN_GRACE;
        }
        // A bridge that died leaves the loop open: the plant notices the missing answers
        // (lock-step: within its resend interval) and ends the run, or is stopped.
        if !processes_done && !seen.bridges_done && seen.bridge_failed {
            let limit = self.controller_death_grace + BRIDGE_FAILURE_EXTRA;
            let late = since(&mut self.bridge_failed_at) > limit;
            stops.plant |= late;
            stops.ctrl |= late;
        }
        // The controller went away while the plant still runs. A clean exit is its answer
        // to the plant's end-of-run message racing the plant's own exit; after a death the
        // plant gets the grace to notice, reach its safe state and say so.
        if seen.ctrl_done && !seen.plant_done {
            let limit = if seen.ctrl_succeeded {
                END_OF_RUN_GRACE
            } else {
                self.controller_death_grace
            };
            stops.plant |= since(&mut self.ctrl_gone_at) > limit;
        }
        // The plant tells the controller the run is over; it gets a moment to go by itself.
        if seen.plant_done && !seen.ctrl_done {
            stops.ctrl |= since(&mut self.plant_done_at) > END_OF_RUN_GRACE;
        }
        stops
    }
}

/// The last line of a child's log that names an error, to show when the child failed.
pub fn child_error_line(log: &Path) -> Option<String> {
    let text = fs::read_to_string(log).ok()?;
    text.lines()
        .rev()
        .find(|l| l.contains("error"))
        .or_else(|| text.lines().rev().find(|l| !l.trim().is_empty()))
        .map(str::to_owned)
}

#[cfg(test)]
mod tests {
    use super::*;

    const GRACE: Duration = Duration::from_millis(300);

    fn after(t0: Instant, ms: u64) -> Instant {
        t0 + Duration::from_millis(ms)
    }

    #[test]
    fn a_stop_request_stops_everything_at_once() {
        let mut rules = EndGame::new(GRACE);
        let seen = Seen {
            stop_all: true,
            ..Seen::default()
        };
        let stops = rules.decide(&seen, Instant::now());
        assert!(stops.plant && stops.ctrl && stops.bridges);
    }

    #[test]
    fn a_dead_controller_leaves_the_plant_its_grace_a_clean_one_the_end_of_run_grace() {
        let t0 = Instant::now();
        let dead = Seen {
            ctrl_done: true,
            bridges_done: true,
            ..Seen::default()
        };
        let mut rules = EndGame::new(GRACE);
        assert_eq!(rules.decide(&dead, t0), Stops::default());
        assert!(!rules.decide(&dead, after(t0, 299)).plant);
        assert!(rules.decide(&dead, after(t0, 301)).plant);
        let clean = Seen {
            ctrl_succeeded: true,
            ..dead
        };
        let mut rules = EndGame::new(GRACE);
        rules.decide(&clean, t0);
        assert!(!rules.decide(&clean, after(t0, 1999)).plant);
        assert!(rules.decide(&clean, after(t0, 2001)).plant);
    }

    #[test]
    fn a_finished_plant_leaves_the_controller_two_seconds_then_stuck_bridges_are_stopped() {
        let t0 = Instant::now();
        let plant_done = Seen {
            plant_done: true,
            bridges_done: true,
            ..Seen::default()
        };
        let mut rules = EndGame::new(GRACE);
        rules.decide(&plant_done, t0);
        assert!(!rules.decide(&plant_done, after(t0, 1999)).ctrl);
        assert!(rules.decide(&plant_done, after(t0, 2001)).ctrl);
        let stuck_bridges = Seen {
            plant_done: true,
            ctrl_done: true,
            ..Seen::default()
        };
        let mut rules = EndGame::new(GRACE);
        rules.decide(&stuck_bridges, t0);
        let stops = rules.decide(&stuck_bridges, after(t0, 2001));
        assert_eq!(
            stops,
            Stops {
                bridges: true,
                ..Stops::default()
            }
        );
        assert!(EndGame::all_done(&Seen {
            bridges_done: true,
            ..stuck_bridges
        }));
    }

    #[test]
    fn a_failed_bridge_stops_plant_and_controller_after_the_grace_and_three_seconds() {
        let t0 = Instant::now();
        let failed = Seen {
            bridge_failed: true,
            ..Seen::default()
        };
        let mut rules = EndGame::new(GRACE);
        rules.decide(&failed, t0);
        let before = rules.decide(&failed, after(t0, 3299));
        assert!(!before.plant && !before.ctrl);
        let stops = rules.decide(&failed, after(t0, 3301));
        assert!(stops.plant && stops.ctrl && !stops.bridges);
    }
}
