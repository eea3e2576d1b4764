//! How a launch ends, as the launcher's exit code: a pure function of what happened, so its
//! precedence is tested on its own (the README's exit-code table).

use hil_rt::process::ExitCode;

use crate::report::ChildExit;

/// What decided the end of a launch.
#[derive(Clone, Copy, Debug)]
pub struct RunEnd<'a> {
    /// Ctrl-C (or SIGTERM) stopped the run.
    pub interrupted: bool,
    /// The run timeout stopped the run.
    pub timed_out: bool,
    /// The plant child.
    pub plant: &'a ChildExit,
    /// The controller child (`None`: an outside controller, not ours to judge).
    pub ctrl: Option<&'a ChildExit>,
    /// The bus bridges (runs over CAN).
    pub bridges: &'a [ChildExit],
    /// The scenario succeeded: its forced shift completed, or (schedule) no shift aborted.
    pub scenario_ok: bool,
}

/// The launcher's exit code, in this order of precedence: interrupted (130), timed out (5),
/// a plant or controller that died (4); then a child's own non-zero exit code is passed on
/// (the plant's first; a code outside the table counts as a death, 4); then whether the
/// scenario succeeded (else 3); a run that would succeed but whose bus bridge died or
/// failed is a death (4).
pub fn exit_code(end: &RunEnd<'_>) -> ExitCode {
    if end.interrupted {
        return ExitCode::Interrupted;
    }
    if end.timed_out {
        return ExitCode::TimedOut;
    }
    let children = || std::iter::once(end.plant).chain(end.ctrl);
    if children().any(|c| c.died_early) {
        return ExitCode::ChildDied;
    }
    for child in children() {
        if let Some(code) = child.code
            && code != 0
            && !child.stopped_by_launcher
        {
            return ExitCode::from_code(code).unwrap_or(ExitCode::ChildDied);
        }
    }
    if !end.scenario_ok {
        return ExitCode::ShiftNotCompleted;
    }
    if end
        .bridges
        .iter()
        .any(|b| b.died_early || b.code != Some(0))
    {
        return ExitCode::ChildDied;
    }
    ExitCode::Success
}

/// The signals the launcher sent a child. A child asked to stop (SIGTERM) that ends by
/// another signal, e.g. a SIGKILL from elsewhere or a crash during its grace, still died.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SignalsSent {
    /// SIGTERM, asking it to stop.
    pub term: bool,
    /// SIGKILL, after it did not stop within the grace.
    pub kill: bool,
}

impl SignalsSent {
    /// Whether `signal` is one of them.
    pub fn includes(self, signal: i32) -> bool {
        (signal == libc::SIGTERM && self.term) || (signal == libc::SIGKILL && self.kill)
    }
}

/// Whether a child's end was a death: killed by a signal the launcher did not send, a panic
/// (Rust exits with 101), or any exit code outside the table. `code` and `signal` are the
/// exit status's (`None` while it runs, when both are `None` it cannot be told).
pub fn died(exited: bool, code: Option<i32>, signal: Option<i32>, sent: SignalsSent) -> bool {
    if !exited {
        return false;
    }
    match (code, signal) {
        (_, Some(signal)) => !sent.includes(signal),
        (Some(code), None) => ExitCode::from_code(code).is_none(),
        (None, None) => true,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn child(name: &str, code: Option<i32>, died_early: bool, stopped: bool) -> ChildExit {
        ChildExit {
            name: name.to_owned(),
            pid: 1,
            code,
            signal: None,
            died_early,
            stopped_by_launcher: stopped,
        }
    }

    fn end<'a>(plant: &'a ChildExit, ctrl: &'a ChildExit, bridges: &'a [ChildExit]) -> RunEnd<'a> {
        RunEnd {
            interrupted: false,
            timed_out: false,
            plant,
            ctrl: Some(ctrl),
            bridges,
            scenario_ok: true,
        }
    }

    #[test]
    fn precedence_interrupted_timed_out_death_code_bridge_scenario() {
        let ok = child("plant-rt", Some(0), false, false);
        let ctrl_ok = child("ctrl-rt", Some(0), false, false);
        let dead = child("ctrl-rt", None, true, false);
        let safe = child("plant-rt", Some(ExitCode::SafeState.code()), false, false);
        let lost = child("ctrl-rt", Some(ExitCode::PlantLost.code()), false, false);
        let bad_bridge = [child("can-ecu", Some(1), false, false)];
        assert_eq!(exit_code(&end(&ok, &ctrl_ok, &[])), ExitCode::Success);
        let mut e = end(&ok, &ctrl_ok, &[]);
        e.scenario_ok = false;
        assert_eq!(exit_code(&e), ExitCode::ShiftNotCompleted);
        // Everything at once: the interruption wins, then the timeout.
        let mut all = end(&safe, &dead, &bad_bridge);
        all.scenario_ok = false;
        all.interrupted = true;
        all.timed_out = true;
        assert_eq!(exit_code(&all), ExitCode::Interrupted);
        all.interrupted = false;
        assert_eq!(exit_code(&all), ExitCode::TimedOut);
        all.timed_out = false;
        // A death beats a child's own code.
        assert_eq!(exit_code(&all), ExitCode::ChildDied);
        // The plant's own code is passed on, before the controller's.
        assert_eq!(exit_code(&end(&safe, &lost, &[])), ExitCode::SafeState);
        assert_eq!(exit_code(&end(&ok, &lost, &[])), ExitCode::PlantLost);
        // A code outside the table is a death; one the launcher stopped does not count.
        let odd = child("plant-rt", Some(77), false, false);
        assert_eq!(exit_code(&end(&odd, &ctrl_ok, &[])), ExitCode::ChildDied);
        let stopped = child("plant-rt", Some(1), false, true);
        assert_eq!(exit_code(&end(&stopped, &ctrl_ok, &[])), ExitCode::Success);
        // A failed bridge turns a success into a death; a failed shift stays a failed shift.
        assert_eq!(
            exit_code(&end(&ok, &ctrl_ok, &bad_bridge)),
            ExitCode::ChildDied
        );
        let mut e = end(&ok, &ctrl_ok, &bad_bridge);
        e.scenario_ok = false;
        assert_eq!(exit_code(&e), ExitCode::ShiftNotCompleted);
        assert_eq!(
            exit_code(&end(&safe, &ctrl_ok, &bad_bridge)),
            ExitCode::SafeState
        );
    }

    #[test]
    fn a_death_is_a_foreign_signal_a_panic_or_an_unknown_code() {
        let none = SignalsSent::default();
        let term = SignalsSent {
            term: true,
            kill: false,
        };
        let both = SignalsSent {
            term: true,
            kill: true,
        };
        assert!(!died(false, None, None, none), "still running");
        assert!(
            died(true, None, Some(libc::SIGKILL), none),
            "killed by someone else"
        );
        assert!(
            !died(true, None, Some(libc::SIGTERM), term),
            "stopped by the launcher"
        );
        assert!(
            !died(true, None, Some(libc::SIGKILL), both),
            "killed after the grace"
        );
        // Asked to stop, but ended by a signal the launcher did not send: a SIGKILL from
        // elsewhere that the launcher had not reaped yet when it asked, or a crash.
        assert!(
            died(true, None, Some(libc::SIGKILL), term),
            "killed, not stopped"
        );
        assert!(
            died(true, None, Some(libc::SIGSEGV), both),
            "crashed while stopping"
        );
        assert!(died(true, Some(101), None, none), "a Rust panic");
        assert!(!died(true, Some(0), None, term));
        assert!(!died(true, Some(ExitCode::SafeState.code()), None, none));
        assert!(died(true, None, None, none));
    }
}
