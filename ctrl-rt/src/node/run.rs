//! The controller process's loop: wait for a state, run the TCU, publish the answer.

use std::time::Duration;

use amt_core::config::{Document, documents};
use hil_rt::ipc::{CtrlPorts, IpcError};
use hil_rt::process::{ExitCode, process_alive};
use hil_rt::rt::RtGuard;
use hil_rt::timing::{Metric, TimingStats};
use hil_rt::{BusyPoll, ManualClock, MonotonicClock, ShutdownFlag, WaitClock, WaitStrategy};
use ipc_types::{
    ActuatorCommand, Heartbeat, PlantState, RUN_ABORTED, RUN_FINISHED, SCHEMA_VERSION, Sensors,
    ServiceNames,
};

use super::config::{NodeConfig, PlantWatchSection};
use super::rehearsal::{DelaySpec, wait_until_ns};
use super::report::{CtrlReport, PlantWatchReport, SafeStateReport};
use crate::{Controller, ControllerKind, Tcu, TcuMode};

/// Errors of the controller process: what every runtime process can meet (its ports,
/// statistics, prefix, configuration, a plant of another schema), nothing of its own.
pub type CtrlNodeError = hil_rt::RuntimeError;

/// Why the controller loop ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CtrlEnd {
    /// Still running (returned by [`CtrlNode::poll`] only).
    Running,
    /// The plant said the run finished.
    Finished,
    /// The plant said the run was aborted.
    PlantAborted,
    /// The plant's process is gone (or: no plant at all within `startup_timeout_ms`; or,
    /// its pid unknown, no state for `plant_timeout_ms`).
    PlantLost,
    /// SIGINT/SIGTERM.
    Signal,
}

/// Longest interval between two liveness checks of a silent plant, ns (the check is two
/// system calls; it runs only while the plant is silent for longer than the timeout).
const LIVENESS_CHECK_INTERVAL_NS: u64 = 5_000_000;

impl CtrlEnd {
    /// snake_case name for the report.
    pub fn name(self) -> &'static str {
        match self {
            CtrlEnd::Running => "running",
            CtrlEnd::Finished => "finished",
            CtrlEnd::PlantAborted => "plant_aborted",
            CtrlEnd::PlantLost => "plant_lost",
            CtrlEnd::Signal => "signal",
        }
    }

    /// The process exit code for this end: the plant finishing or aborting the run is a
    /// normal end for the controller ([`ExitCode::Success`]: not its fault), a lost plant
    /// is [`ExitCode::PlantLost`], a signal [`ExitCode::Interrupted`].
    pub fn exit_code(self) -> ExitCode {
        match self {
            CtrlEnd::Running | CtrlEnd::Finished | CtrlEnd::PlantAborted => ExitCode::Success,
            CtrlEnd::PlantLost => ExitCode::PlantLost,
            CtrlEnd::Signal => ExitCode::Interrupted,
        }
    }
}

/// How the controller saw the plant: its pid, stalls, the longest silence.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PlantWatchStats {
    /// The plant's pid from its run-control messages (`None` until one arrived).
    pub plant_pid: Option<u32>,
    /// Silences longer than `plant_watch.plant_timeout_ms` after the first state (each
    /// counted once, when it passes the timeout).
    pub plant_stalls: u64,
    /// Longest time between two states (or since the last state, if still silent), ns.
    pub longest_silence_ns: u64,
    /// Liveness checks of a silent plant made.
    pub liveness_checks: u64,
}

/// Who this controller is, as its messages and its report say.
#[derive(Clone, Copy, Debug)]
struct Identity {
    pid: u32,
    kind: ControllerKind,
    mode: TcuMode,
}

/// The last answer published: sent again for a re-sent state.
#[derive(Clone, Copy, Debug, Default)]
struct LastAnswer {
    /// The tick it answered (`None` before the first answer).
    tick: Option<u64>,
    command: ActuatorCommand,
    /// The measurements of the state answered (closes a shift still running at the end).
    sensors: Sensors,
    /// The command's sequence number (counts answers, not re-sends).
    sequence: u64,
}

/// The report's counts of states and commands.
#[derive(Clone, Copy, Debug, Default)]
struct Counters {
    states_received: u64,
    commands_sent: u64,
    resends_answered: u64,
    stale_states: u64,
}

/// When the controller started and when it last sent its heartbeat, ns.
#[derive(Clone, Copy, Debug, Default)]
struct Times {
    started_ns: u64,
    heartbeats_sent: u64,
    last_heartbeat_ns: u64,
}

/// The plant watch: when the plant last spoke, whether it is stalled, the liveness checks.
#[derive(Clone, Copy, Debug, Default)]
struct PlantWatch {
    stats: PlantWatchStats,
    /// When the last state arrived, ns (0: none yet).
    last_state_ns: u64,
    in_stall: bool,
    last_liveness_check_ns: u64,
}

/// The rehearsal delay in force and how often it held an answer back; the rehearsed crash.
#[derive(Clone, Copy, Debug)]
struct Rehearsal {
    delay: DelaySpec,
    answers: u64,
    answers_delayed: u64,
    /// `rehearsal.panic_after_answers` (0: never).
    panic_after_answers: u64,
}

/// The controller process: TCU, ports and statistics.
pub struct CtrlNode<C: WaitClock = MonotonicClock> {
    /// Every timestamp (`CLOCK_MONOTONIC` in the process).
    clock: C,
    /// Lock-step: the simulated clock the MPC's time budget is measured on, moved to each
    /// state's simulated time (it stands still during a solve: no budget fallbacks).
    run_clock: Option<ManualClock>,
    config: NodeConfig,
    ports: CtrlPorts,
    tcu: Tcu<Box<dyn Controller>>,
    identity: Identity,
    stats: TimingStats,
    shutdown: ShutdownFlag,
    rt_guard: Option<RtGuard>,
    last: LastAnswer,
    counters: Counters,
    times: Times,
    watch: PlantWatch,
    rehearsal: Rehearsal,
    /// Busy-poll pacing (two busy processes on two cores plus any other load: a
    /// descheduled peer must get to run).
    busy_poll: BusyPoll,
}

impl PlantWatch {
    /// A state arrived at `received_ns`: the silence before it is over.
    fn state_arrived(&mut self, received_ns: u64) {
        if self.last_state_ns != 0 {
            let silence = received_ns.saturating_sub(self.last_state_ns);
            self.stats.longest_silence_ns = self.stats.longest_silence_ns.max(silence);
        }
        self.in_stall = false;
        self.last_state_ns = received_ns;
    }

    /// Silence alone means a lost plant only while its pid is unknown; with the pid, a
    /// silence past the timeout is a stall and the process's liveness decides (checked at
    /// most every [`LIVENESS_CHECK_INTERVAL_NS`]). Before the first state the silence counts
    /// from `started_ns` against the start-up timeout.
    fn plant_lost(&mut self, now: u64, started_ns: u64, limits: &PlantWatchSection) -> bool {
        let first = self.last_state_ns == 0;
        let (silent_since, limit_ms) = if first {
            (started_ns, limits.startup_timeout_ms)
        } else {
            (self.last_state_ns, limits.plant_timeout_ms)
        };
        if now.saturating_sub(silent_since) as f64 <= limit_ms * 1e6 {
            return false;
        }
        let Some(pid) = self.stats.plant_pid else {
            return true;
        };
        if !first && !self.in_stall {
            self.in_stall = true;
            self.stats.plant_stalls += 1;
        }
        if now.saturating_sub(self.last_liveness_check_ns) >= LIVENESS_CHECK_INTERVAL_NS {
            self.last_liveness_check_ns = now;
            self.stats.liveness_checks += 1;
            return !process_alive(pid);
        }
        false
    }

    /// The report at `now`: a silence still going on counts as the longest if it is.
    fn report(&self, now: u64) -> PlantWatchReport {
        let mut stats = self.stats;
        if self.last_state_ns != 0 {
            stats.longest_silence_ns = stats
                .longest_silence_ns
                .max(now.saturating_sub(self.last_state_ns));
        }
        PlantWatchReport {
            plant_pid: stats.plant_pid,
            plant_stalls: stats.plant_stalls,
            longest_silence_ms: stats.longest_silence_ns as f64 * 1e-6,
            liveness_checks: stats.liveness_checks,
        }
    }
}

impl Rehearsal {
    fn new(delay: DelaySpec, panic_after_answers: u64) -> Self {
        Self {
            delay,
            answers: 0,
            answers_delayed: 0,
            panic_after_answers,
        }
    }

    /// The rehearsed crash (`rehearsal.panic_after_answers`): panics, as a controller with a
    /// bug would, before computing the answer after the last one allowed.
    fn crash_if_due(&self) {
        if self.panic_after_answers != 0 && self.answers >= self.panic_after_answers {
            panic!(
                "ctrl-rt: rehearsed crash after {} answers (rehearsal.panic_after_answers)",
                self.answers
            );
        }
    }

    /// How long to hold the next answer back, ns (0: not at all); counts it.
    fn next_delay_ns(&mut self) -> u64 {
        self.answers += 1;
        let delay_ns = self.delay.delay_ns(self.answers);
        if delay_ns > 0 {
            self.answers_delayed += 1;
        }
        delay_ns
    }
}

impl CtrlNode<MonotonicClock> {
    /// Opens the ports of run `run_prefix` and takes the TCU. The configuration and the run
    /// prefix are checked before any port is opened. A second controller under the same
    /// prefix is refused with [`IpcError::AlreadyAttached`] (inside [`CtrlNodeError::Ipc`]).
    pub fn new(
        config: NodeConfig,
        run_prefix: &str,
        tcu: Tcu<Box<dyn Controller>>,
        shutdown: ShutdownFlag,
    ) -> Result<Self, CtrlNodeError> {
        Self::with_clock(MonotonicClock, config, run_prefix, tcu, shutdown)
    }
}

impl<C: WaitClock> CtrlNode<C> {
    /// [`CtrlNode::new`] on an injected clock for its timestamps.
    pub fn with_clock(
        clock: C,
        config: NodeConfig,
        run_prefix: &str,
        tcu: Tcu<Box<dyn Controller>>,
        shutdown: ShutdownFlag,
    ) -> Result<Self, CtrlNodeError> {
        config
            .validate()
            .map_err(|e| e.in_document(documents::CTRL_NODE))?;
        let delay = config
            .delay_spec()
            .map_err(|e| e.in_document(documents::CTRL_NODE))?;
        let panic_after_answers = config.rehearsal.panic_after_answers;
        let names = ServiceNames::new(run_prefix)?;
        let ports = CtrlPorts::open(&names)?;
        let identity = Identity {
            pid: std::process::id(),
            kind: tcu.controller().kind(),
            mode: tcu.mode(),
        };
        Ok(Self {
            clock,
            run_clock: None,
            config,
            ports,
            tcu,
            identity,
            stats: TimingStats::new()?,
            shutdown,
            rt_guard: None,
            last: LastAnswer::default(),
            counters: Counters::default(),
            times: Times::default(),
            watch: PlantWatch::default(),
            rehearsal: Rehearsal::new(delay, panic_after_answers),
            busy_poll: BusyPoll::new(),
        })
    }

    /// Moves `clock` to each state's simulated time before the TCU steps: pass the clock the
    /// MPC's time budget was built on, for lock-step runs.
    pub fn drive_run_clock(mut self, clock: ManualClock) -> Self {
        self.run_clock = Some(clock);
        self
    }

    /// Applies the real-time options and announces the controller. Call once, from the
    /// thread that will poll.
    ///
    /// The minimum timer slack is always requested: the event waits and the rehearsal
    /// delays are timed sleeps, which a `SCHED_OTHER` thread otherwise ends up to 50 µs
    /// late. The report's `rt_settings` lists every setting, asked for or not.
    pub fn start(&mut self) -> Result<(), CtrlNodeError> {
        self.rt_guard = Some(hil_rt::rt::apply(&self.config.os));
        self.times.started_ns = self.clock.now_ns();
        self.heartbeat(self.times.started_ns)?;
        Ok(())
    }

    /// The TCU (for its shift log and controller statistics).
    pub fn tcu(&self) -> &Tcu<Box<dyn Controller>> {
        &self.tcu
    }

    /// iceoryx2 samples published so far (commands and heartbeats; see [`hil_rt::ipc`]).
    pub fn samples_sent(&self) -> u64 {
        self.ports.samples_sent()
    }

    /// Commands published so far.
    pub fn commands_sent(&self) -> u64 {
        self.counters.commands_sent
    }

    /// The answer delay in force (`rehearsal.delay_answers`).
    pub fn delay_spec(&self) -> DelaySpec {
        self.rehearsal.delay
    }

    /// Answers held back on purpose so far (see [`super::rehearsal`]).
    pub fn answers_delayed(&self) -> u64 {
        self.rehearsal.answers_delayed
    }

    /// Busy-poll: times the loop yielded the CPU after
    /// [`hil_rt::wait::BUSY_POLL_YIELD_EVERY`] empty polls in a row.
    pub fn busy_poll_yields(&self) -> u64 {
        self.busy_poll.yields()
    }

    /// The plant's pid, stalls and longest silence so far.
    pub fn plant_watch(&self) -> PlantWatchStats {
        self.watch.stats
    }

    fn heartbeat(&mut self, now_ns: u64) -> Result<(), IpcError> {
        self.times.heartbeats_sent += 1;
        self.times.last_heartbeat_ns = now_ns;
        self.ports.publish_heartbeat(Heartbeat {
            schema_version: SCHEMA_VERSION,
            controller_pid: self.identity.pid,
            sequence: self.times.heartbeats_sent,
            publish_ns: now_ns,
            controller_kind: self.identity.kind as u8,
            reserved: [0; 7],
        })
    }

    fn answer(&mut self, state: &PlantState, received_ns: u64) -> Result<(), IpcError> {
        self.stats.record(
            Metric::StateTransport,
            received_ns.saturating_sub(state.publish_ns),
        );
        if let Some(clock) = &self.run_clock {
            clock.set((state.sim_time_s * 1e9) as u64);
        }
        self.rehearsal.crash_if_due();
        let out = self.tcu.step(&state.sensors, state.control_dt_s);
        self.last.sensors = state.sensors;
        // Rehearsal: hold the answer back after the control law, before publishing; the
        // delay counts as compute time (to the plant this is a slow controller).
        let delay_ns = self.rehearsal.next_delay_ns();
        if delay_ns > 0 {
            wait_until_ns(&self.clock, self.clock.now_ns().saturating_add(delay_ns));
        }
        let done_ns = self.clock.now_ns();
        let compute_ns = done_ns.saturating_sub(received_ns);
        self.stats.record(Metric::Compute, compute_ns);
        self.last.sequence += 1;
        let command = ActuatorCommand {
            answers_tick: state.tick,
            sequence: self.last.sequence,
            controller_pid: self.identity.pid,
            state_publish_ns: state.publish_ns,
            state_received_ns: received_ns,
            compute_ns,
            publish_ns: self.clock.now_ns(),
            ..out.to_command(self.identity.kind)
        };
        self.ports.publish_command(command)?;
        self.last.command = command;
        self.last.tick = Some(state.tick);
        self.counters.commands_sent += 1;
        Ok(())
    }

    /// The newest state, answered once: a re-sent state already answered gets the same
    /// answer again (lock-step start-up), never a second TCU step; an older one is skipped.
    fn on_state(&mut self, state: &PlantState, received_ns: u64) -> Result<(), IpcError> {
        self.counters.states_received += 1;
        self.watch.state_arrived(received_ns);
        if state.command_due == 0 {
            return Ok(());
        }
        match self.last.tick {
            Some(t) if state.tick == t => {
                self.ports.publish_command(self.last.command)?;
                self.counters.resends_answered += 1;
            }
            Some(t) if state.tick < t => self.counters.stale_states += 1,
            _ => self.answer(state, received_ns)?,
        }
        Ok(())
    }

    /// The plant's run control: its pid, and whether it ended the run.
    fn on_control(&mut self) -> Result<CtrlEnd, CtrlNodeError> {
        if let Some(control) = self.ports.latest_control()? {
            ipc_types::check_schema("plant-rt", control.schema_version)?;
            if control.plant_pid != 0 {
                self.watch.stats.plant_pid = Some(control.plant_pid);
            }
            match control.run_state {
                RUN_FINISHED => return Ok(CtrlEnd::Finished),
                RUN_ABORTED => return Ok(CtrlEnd::PlantAborted),
                _ => {}
            }
        }
        Ok(CtrlEnd::Running)
    }

    /// One wait-and-answer round. Allocation-free after [`CtrlNode::start`]. Returns
    /// [`CtrlEnd::Running`] while the run goes on.
    pub fn poll(&mut self) -> Result<CtrlEnd, CtrlNodeError> {
        if self.shutdown.is_raised() {
            return Ok(CtrlEnd::Signal);
        }
        match self.config.wait_strategy() {
            WaitStrategy::Event => {
                let timeout =
                    Duration::from_nanos((self.config.wait.event_timeout_ms * 1e6) as u64);
                self.ports.wait_state_event(timeout)?;
            }
            WaitStrategy::BusyPoll => {
                self.busy_poll.idle();
            }
        }
        // Newest state wins: in real time an older one is already too late to answer.
        let mut newest: Option<(PlantState, u64)> = None;
        while let Some(state) = self.ports.receive_state()? {
            newest = Some((state, self.clock.now_ns()));
        }
        let now = self.clock.now_ns();
        if let Some((state, received_ns)) = newest {
            self.busy_poll.found();
            self.on_state(&state, received_ns)?;
        }
        let end = self.on_control()?;
        if end != CtrlEnd::Running {
            return Ok(end);
        }
        let heartbeat_ns = (self.config.plant_watch.heartbeat_interval_ms * 1e6) as u64;
        if now.saturating_sub(self.times.last_heartbeat_ns) >= heartbeat_ns {
            self.heartbeat(now)?;
        }
        let limits = &self.config.plant_watch;
        if self.watch.plant_lost(now, self.times.started_ns, limits) {
            return Ok(CtrlEnd::PlantLost);
        }
        Ok(CtrlEnd::Running)
    }

    /// Polls until the run ends.
    pub fn run(&mut self) -> Result<CtrlEnd, CtrlNodeError> {
        loop {
            let end = self.poll()?;
            if end != CtrlEnd::Running {
                return Ok(end);
            }
        }
    }

    /// The report (`ctrl-report.json`) and, when `hlog_dir` is given, `ctrl-*.hlog` files.
    pub fn finish(
        self,
        end: CtrlEnd,
        hlog_dir: Option<&std::path::Path>,
    ) -> Result<CtrlReport, CtrlNodeError> {
        let now = self.clock.now_ns();
        let wall_time_s = now.saturating_sub(self.times.started_ns) as f64 * 1e-9;
        let hlog_files = match hlog_dir {
            Some(dir) => self
                .stats
                .write_hlogs(dir, "ctrl-", wall_time_s)?
                .iter()
                .map(|p| p.display().to_string())
                .collect(),
            None => Vec::new(),
        };
        Ok(self.report(end, now, wall_time_s, hlog_files))
    }

    /// [`CtrlNode::finish`]'s report at `now`.
    fn report(
        &self,
        end: CtrlEnd,
        now: u64,
        wall_time_s: f64,
        hlog_files: Vec<String>,
    ) -> CtrlReport {
        let log = self.tcu.shift_log();
        let safe = self.tcu.safe_state_stats();
        let counters = self.counters;
        CtrlReport {
            controller: self.identity.kind.name().to_owned(),
            tcu_mode: self.identity.mode,
            pid: self.identity.pid,
            ended: end.name().to_owned(),
            exit_code: end.exit_code().code(),
            wall_time_s,
            wait_strategy: self.config.wait_strategy(),
            states_received: counters.states_received,
            commands_sent: counters.commands_sent,
            resends_answered: counters.resends_answered,
            stale_states: counters.stale_states,
            last_answered_tick: self.last.tick,
            delay_answers: self.rehearsal.delay.to_string(),
            answers_delayed: self.rehearsal.answers_delayed,
            busy_poll_yields: self.busy_poll.yields(),
            plant_watch: self.watch.report(now),
            safe_state: SafeStateReport {
                ticks: safe.ticks,
                entries: safe.entries,
                resumptions: safe.resumptions,
            },
            shifts: self.tcu.shift_reports(&self.last.sensors),
            shifts_completed: log.completed(),
            shifts_aborted: log.aborted(),
            controller_stats: self.tcu.controller().stats(),
            diagnosis: self.tcu.diagnosis().report_section(),
            timing: self
                .stats
                .summary()
                .metrics
                .into_iter()
                .filter(|m| m.percentiles.count > 0)
                .collect(),
            rt_settings: self
                .rt_guard
                .as_ref()
                .map(|g| g.reports().to_vec())
                .unwrap_or_default(),
            hlog_files,
        }
    }
}
