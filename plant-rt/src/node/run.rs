//! The plant process's tick loop: publish state, get the answer, step.

use std::io::Write;
use std::time::Duration;

use amt_core::config::{Document, documents};
use hil_rt::RuntimeError;
use hil_rt::ipc::{IpcError, PlantPorts};
use hil_rt::process::{ExitCode, process_alive};
use hil_rt::rt::RtGuard;
use hil_rt::safety::{SafetyMonitor, SafetyReport, Verdict};
use hil_rt::timing::{DeadlineBudget, Metric, MissCause, TimingStats};
use hil_rt::{
    BusyPoll, MonotonicClock, RunMode, STREAM_QUEUE_ROWS, ShutdownFlag, StreamFull, TickWake,
    Ticker, TrajectoryError, TrajectoryStream, TrajectorySummary, WaitClock, WaitStrategy,
};
use ipc_types::{
    ActuatorCommand, PlantState, RUN_ABORTED, RUN_FINISHED, RUN_RUNNING, RUN_STARTING, RunControl,
    SCHEMA_VERSION, ServiceNames,
};

use super::config::NodeConfig;
use super::protocol::{CommandVerdict, ProtocolAudit, ProtocolReport};
use crate::closed_loop::{Actuation, ClosedLoop};
use crate::quality::ShiftQualityReport;
use crate::{InitialCondition, Plant, PlantError, PlantParams, SpeedTrace};

/// Unattributed deadline misses remembered while their late answer may still come.
const PENDING_MISSES: usize = 64;
/// Real-time: check the controller process for life every this many ticks while it misses.
const LIVENESS_EVERY_TICKS: u64 = 16;
/// Re-publish the run state every this many ticks, so a controller that attaches mid-run
/// learns the plant's pid (iceoryx2 keeps no history for late joiners).
const CONTROL_EVERY_TICKS: u64 = 256;

/// What the plant process runs.
#[derive(Clone, Debug)]
pub struct PlantRunSpec {
    /// Where the plant starts.
    pub initial: InitialCondition,
    /// The driver's target speed.
    pub trace: SpeedTrace,
    /// Plant ticks to run.
    pub ticks: u64,
    /// Run prefix of the iceoryx2 services.
    pub run_prefix: String,
}

/// Errors of the plant process.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// The plant model could not be built.
    #[error("plant: {0}")]
    Plant(#[from] PlantError),
    /// The scenario's timeline could not be built.
    #[error("timeline: {0}")]
    Timeline(#[from] crate::timeline::TimelineError),
    /// The trajectory could not be written.
    #[error("{0}")]
    Trajectory(#[from] TrajectoryError),
    /// No controller attached in time.
    #[error("no controller attached within {0} ms")]
    NoController(f64),
    /// What every runtime process can meet (ports, statistics, prefix, configuration, a
    /// controller of another schema).
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
}

hil_rt::from_runtime_sources!(NodeError);

impl NodeError {
    /// The exit code: a plant that cannot be built is a configuration error (nothing ran);
    /// the runtime's errors as [`RuntimeError::exit_code`].
    pub fn exit_code(&self) -> ExitCode {
        match self {
            NodeError::Plant(_) | NodeError::Timeline(_) => ExitCode::Config,
            NodeError::Runtime(e) => e.exit_code(),
            NodeError::NoController(_) => ExitCode::NoController,
            NodeError::Trajectory(_) => ExitCode::Error,
        }
    }
}

/// How the plant run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlantEnd {
    /// Every planned tick ran.
    Finished,
    /// SIGINT / SIGTERM.
    Signal,
    /// The controller is gone (lock-step: it died or did not answer in time).
    ControllerLost,
    /// The overrun policy `stop` ended the run at a miss or overrun.
    StoppedOnMiss,
}

/// Plant overruns: deadlines the plant skipped itself, and what they did to time.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OverrunReport {
    /// Plant ticks skipped because the plant came back a period or more late.
    pub skipped_ticks: u64,
    /// Controller deadlines those skipped ticks cost: with a controller divisor d, every d
    /// skipped plant ticks are one (the same as `skipped_ticks` at d = 1). These are the
    /// `plant_overrun` misses of the deadline section.
    pub skipped_deadlines: u64,
    /// Wake-ups that skipped at least one tick.
    pub overrun_events: u64,
    /// How far simulated time fell behind the wall-clock schedule, s (skipped ticks ×
    /// period).
    pub sim_time_lag_s: f64,
    /// Wall time of the tick loop minus simulated time, s (start-up excluded).
    pub wall_minus_sim_s: f64,
}

/// How many controller deadlines `skipped` plant ticks cost when the controller runs every
/// `divisor`-th tick: the wall time lost counted in controller periods, the fraction carried
/// in `remainder` to the next overrun, so that over a run the overruns weigh in the miss
/// rate as the share of controller deadlines whose time was lost (at divisor 1, one per
/// tick).
pub fn controller_deadlines_skipped(remainder: &mut u64, skipped: u64, divisor: u32) -> u64 {
    let divisor = u64::from(divisor.max(1));
    let total = remainder.saturating_add(skipped);
    *remainder = total % divisor;
    total / divisor
}

/// The plant process's report (`plant-report.json`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PlantReport {
    /// `lock-step` or `real-time`.
    pub mode: String,
    /// Run prefix.
    pub run_prefix: String,
    /// Plant process id.
    pub pid: u32,
    /// Ticks planned.
    pub ticks_planned: u64,
    /// Ticks run.
    pub ticks_run: u64,
    /// Simulated time reached, s.
    pub sim_time_s: f64,
    /// Wall time of the tick loop, s.
    pub wall_time_s: f64,
    /// How the run ended.
    pub ended: PlantEnd,
    /// Plant tick rate, Hz.
    pub rate_hz: f64,
    /// Controller divisor.
    pub controller_divisor: u32,
    /// Command window, ns after each deadline (real-time).
    pub command_window_ns: u64,
    /// Trajectory rows, bytes and hash.
    pub trajectory: TrajectorySummary,
    /// Rows not logged because the stream's queue was full (real-time only).
    pub trajectory_rows_dropped: u64,
    /// Deadline accounting.
    pub deadline: hil_rt::DeadlineSummary,
    /// Plant overruns and time drift.
    pub overruns: OverrunReport,
    /// Lock-step re-publications of a waiting state.
    pub state_resends: u64,
    /// Real-time settings and whether each took effect.
    pub rt_settings: Vec<hil_rt::rt::RtSettingReport>,
    /// Safety logic.
    pub safety: SafetyReport,
    /// What the scenario's timeline events did, in their order (empty: none).
    #[serde(default)]
    pub timeline: Vec<crate::timeline::EventRecord>,
    /// Shift quality measured on the plant's state every tick ([`crate::quality`]).
    pub shift_quality: ShiftQualityReport,
    /// `.hlog` files written.
    pub hlog_files: Vec<String>,
    /// What the controller sent against the interface protocol ([`super::protocol`]).
    #[serde(default)]
    pub protocol: ProtocolReport,
    /// The controller that attached, as its first heartbeat named it (`null`: none did).
    #[serde(default)]
    pub attached_controller: Option<AttachedController>,
}

/// The controller the plant ran with, as its first heartbeat named it: ctrl-rt, the CAN
/// gateway, or an outside client of a served plant.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct AttachedController {
    /// `Heartbeat::controller_kind` as sent.
    pub kind_code: u8,
    /// Its name (`pid`, `mpc`, `external`), or `unknown` for a code the interface does not
    /// define.
    pub kind: String,
    /// `Heartbeat::controller_pid` as sent (0: none given; liveness is then the heartbeat's).
    pub pid: u32,
}

impl AttachedController {
    fn of(hb: &ipc_types::Heartbeat) -> Self {
        Self {
            kind_code: hb.controller_kind,
            kind: amt_core::ControllerKind::from_code(hb.controller_kind)
                .map_or("unknown", amt_core::ControllerKind::name)
                .to_owned(),
            pid: hb.controller_pid,
        }
    }
}

/// How one tick ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TickOutcome {
    /// Go on.
    Continue,
    /// The last tick was run.
    Finished,
    /// A stop was requested (signal).
    Stopped,
    /// Lock-step: the controller died or stopped answering.
    ControllerLost,
    /// The overrun policy `stop` ended the run.
    StoppedOnMiss,
}

/// What the wait for the answer to the current state found (real-time).
enum Answer {
    /// Received by the window end.
    OnTime(ActuatorCommand),
    /// Received after the window end: a miss with a known cause.
    Late {
        command: ActuatorCommand,
        received_ns: u64,
    },
    /// Not there at the window end.
    Missing,
    /// A stop was requested while waiting (not a miss: the run ends).
    Interrupted,
}

/// The plant process: plant model, ports, safety logic and statistics.
pub struct PlantNode<C: WaitClock + Clone = MonotonicClock> {
    /// Every timestamp and the ticker's sleep (`CLOCK_MONOTONIC` in the process).
    clock: C,
    config: NodeConfig,
    spec_ticks: u64,
    run_prefix: String,
    ports: PlantPorts,
    /// The plant, its tick and the order of one closed-loop tick (shared with the
    /// in-process runner).
    looped: ClosedLoop,
    /// The actuation applied, held between answers.
    applied: Actuation,
    stats: TimingStats,
    budget: DeadlineBudget,
    window_ns: u64,
    ticker: Option<Ticker<C>>,
    log: TrajectoryStream,
    shutdown: ShutdownFlag,
    safety: SafetyMonitor,
    /// Misses whose answer may still come: (tick, wake lateness, window end, sim time).
    pending: [Option<PendingMiss>; PENDING_MISSES],
    pending_next: usize,
    overruns: OverrunReport,
    /// Skipped plant ticks not yet worth a whole controller deadline (see
    /// [`controller_deadlines_skipped`]).
    skipped_tick_remainder: u64,
    state_resends: u64,
    protocol: ProtocolAudit,
    attached: Option<AttachedController>,
    /// When the plant published the state it now waits an answer for, ns.
    due_state_published_ns: u64,
    controller_pid: u32,
    /// When the plant last read a heartbeat, ns (the liveness of a controller without pid).
    last_heartbeat_ns: u64,
    rt_guard: Option<RtGuard>,
    started_ns: u64,
    ended: PlantEnd,
}

#[derive(Clone, Copy, Debug)]
struct PendingMiss {
    tick: u64,
    wake_lateness_ns: u64,
    window_end_ns: u64,
    sim_time_s: f64,
}

impl PlantNode<MonotonicClock> {
    /// Builds the plant, opens the ports and prepares every buffer. `trajectory` receives
    /// the CSV through a writer thread (use `std::io::sink()` to hash only).
    pub fn new(
        params: &PlantParams,
        config: NodeConfig,
        spec: PlantRunSpec,
        trajectory: Box<dyn Write + Send>,
        shutdown: ShutdownFlag,
    ) -> Result<Self, NodeError> {
        Self::with_clock(MonotonicClock, params, config, spec, trajectory, shutdown)
    }
}

impl<C: WaitClock + Clone> PlantNode<C> {
    /// [`PlantNode::new`] on an injected clock (tests drive a [`hil_rt::ManualClock`]).
    /// The iceoryx2 waits are kernel waits on `CLOCK_MONOTONIC`; a real-time run on another
    /// clock only makes sense where the wait never blocks (busy-poll).
    pub fn with_clock(
        clock: C,
        params: &PlantParams,
        config: NodeConfig,
        spec: PlantRunSpec,
        trajectory: Box<dyn Write + Send>,
        shutdown: ShutdownFlag,
    ) -> Result<Self, NodeError> {
        config
            .validate()
            .map_err(|e| e.in_document(documents::PLANT_NODE))?;
        // Check what can be checked before any port is opened.
        params.check_step(1.0 / config.run.rate_hz)?;
        let plant = Plant::new(params, &spec.initial, spec.trace)?;
        let names = ServiceNames::new(&spec.run_prefix)?;
        let ports = PlantPorts::open(&names)?;
        // The same arithmetic as the in-process runner: bit-identical dt values.
        let looped = ClosedLoop::new(
            plant,
            1.0 / config.run.rate_hz,
            config.run.controller_divisor,
            config.run.log_every_ticks,
        );
        let period_ns = config.period_ns();
        let window_ns = (period_ns as f64 * config.real_time.command_window_fraction) as u64;
        let budget = DeadlineBudget {
            compute_ns: (window_ns as f64 * config.real_time.compute_budget_fraction) as u64,
            wake_lateness_ns: (period_ns as f64 * config.real_time.wake_lateness_budget_fraction)
                as u64,
        };
        let full = match config.run.mode {
            RunMode::LockStep => StreamFull::Block,
            RunMode::RealTime => StreamFull::Drop,
        };
        let log = TrajectoryStream::start(trajectory, STREAM_QUEUE_ROWS, full)?;
        let safety = SafetyMonitor::new(
            config
                .safety
                .monitor_config(config.run.rate_hz, config.run.controller_divisor),
        );
        let protocol = ProtocolAudit::new(u64::from(config.run.controller_divisor));
        let mut stats = TimingStats::new()?;
        if config.run.mode == RunMode::RealTime {
            stats.set_execution_budget(period_ns);
        }
        Ok(Self {
            clock,
            config,
            spec_ticks: spec.ticks,
            run_prefix: spec.run_prefix,
            ports,
            looped,
            applied: Actuation::default(),
            stats,
            budget,
            window_ns,
            ticker: None,
            log,
            shutdown,
            safety,
            pending: [None; PENDING_MISSES],
            pending_next: 0,
            overruns: OverrunReport::default(),
            skipped_tick_remainder: 0,
            state_resends: 0,
            protocol,
            attached: None,
            due_state_published_ns: 0,
            controller_pid: 0,
            last_heartbeat_ns: 0,
            rt_guard: None,
            started_ns: 0,
            ended: PlantEnd::Finished,
        })
    }

    /// The configuration in force.
    pub fn config(&self) -> &NodeConfig {
        &self.config
    }

    /// The plant model.
    pub fn plant(&self) -> &Plant {
        self.looped.plant()
    }

    /// Ticks run so far.
    pub fn ticks_run(&self) -> u64 {
        self.looped.tick()
    }

    /// iceoryx2 samples published so far (see [`hil_rt::ipc`] on their one allocation each).
    pub fn samples_sent(&self) -> u64 {
        self.ports.samples_sent()
    }

    /// Gives the run a scenario's timeline (built for this plant's tick), evaluated on the
    /// initial state at once; call before [`PlantNode::start`].
    pub fn set_timeline(&mut self, timeline: crate::timeline::Timeline) {
        self.looped.set_timeline(timeline);
    }

    /// Whether the plant is in its safe state.
    pub fn in_safe_state(&self) -> bool {
        self.safety.in_safe_state()
    }

    /// Waits for a controller's heartbeat, applies the real-time options (real-time mode) and
    /// starts the clock. Allocates (reports); call once before [`PlantNode::tick`].
    pub fn start(&mut self) -> Result<(), NodeError> {
        let timeout_ns = (self.config.run.startup_timeout_ms * 1e6) as u64;
        let t0 = self.clock.now_ns();
        loop {
            self.publish_control(RUN_STARTING)?;
            if let Some(hb) = self.ports.latest_heartbeat()? {
                // The controller may be ctrl-rt, the CAN gateway or an outside client.
                ipc_types::check_schema("the controller", hb.schema_version)?;
                self.controller_pid = hb.controller_pid;
                self.attached = Some(AttachedController::of(&hb));
                self.last_heartbeat_ns = self.clock.now_ns();
                break;
            }
            if self.shutdown.is_raised() {
                break;
            }
            if self.clock.now_ns().saturating_sub(t0) > timeout_ns {
                return Err(NodeError::NoController(self.config.run.startup_timeout_ms));
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        if self.config.run.mode == RunMode::RealTime {
            self.rt_guard = Some(hil_rt::rt::apply(&self.config.os));
            self.ticker = Some(Ticker::on_clock(
                self.clock.clone(),
                self.config.period_ns(),
                (self.config.real_time.busy_wait_us * 1e3) as u64,
            ));
        }
        self.publish_control(RUN_RUNNING)?;
        self.started_ns = self.clock.now_ns();
        Ok(())
    }

    fn publish_control(&self, run_state: u32) -> Result<(), IpcError> {
        self.ports.publish_control(RunControl {
            schema_version: SCHEMA_VERSION,
            run_state,
            tick: self.looped.tick(),
            ticks_total: self.spec_ticks,
            publish_ns: self.clock.now_ns(),
            plant_pid: std::process::id(),
            reserved: 0,
        })
    }

    fn make_state(&self, command_due: bool, resend: bool) -> PlantState {
        let mut sensors = self.looped.sensors();
        sensors.fault_flags |= self.safety.fault_flags();
        let time_s = self.looped.plant().time_s();
        PlantState {
            schema_version: SCHEMA_VERSION,
            command_due: u8::from(command_due),
            resend: u8::from(resend),
            reserved: [0; 2],
            tick: self.looped.tick(),
            sim_time_s: time_s,
            plant_dt_s: self.looped.dt_s(),
            control_dt_s: self.looped.control_dt_s(),
            target_speed_mps: self.looped.plant().trace().target_mps(time_s),
            publish_ns: self.clock.now_ns(),
            sensors,
        }
    }

    /// Records an answer's latencies; stamps that cannot be true are counted and only the
    /// plant's own turnaround of the state it published (`state_published_ns`) is kept.
    fn record_answer(&mut self, c: &ActuatorCommand, state_published_ns: u64, received_ns: u64) {
        if !super::protocol::stamps_plausible(c, state_published_ns, received_ns) {
            self.protocol.implausible(self.looped.tick());
            self.stats.record(
                Metric::Turnaround,
                received_ns.saturating_sub(state_published_ns),
            );
            return;
        }
        self.stats.record(
            Metric::StateTransport,
            c.state_received_ns.saturating_sub(c.state_publish_ns),
        );
        self.stats.record(Metric::Compute, c.compute_ns);
        self.stats.record(
            Metric::CommandTransport,
            received_ns.saturating_sub(c.publish_ns),
        );
        self.stats.record(
            Metric::Turnaround,
            received_ns.saturating_sub(c.state_publish_ns),
        );
    }

    /// Applies an on-time answer (non-finite voltages rejected: 0 V on that motor), unless
    /// a timeline event loses it: then the plant holds the last command and its safety
    /// logic counts a miss, as for a controller that did not answer (its verdict returned).
    fn accept(&mut self, c: &ActuatorCommand) -> Verdict {
        if self.looped.command_lost() {
            self.controller_pid = c.controller_pid;
            let (tick, time_s) = (self.looped.tick(), self.looped.plant().time_s());
            return self.safety.deadline_missed(tick, time_s);
        }
        let (applied, rejected) = Actuation::from_command(c);
        if rejected {
            self.safety.command_rejected();
        }
        self.applied = applied;
        self.controller_pid = c.controller_pid;
        self.stats.deadline_met();
        self.safety.command_applied(
            self.looped.tick(),
            self.looped.plant().time_s(),
            c.controller_pid,
        );
        Verdict::Continue
    }

    fn remember_miss(&mut self, miss: PendingMiss) {
        let slot = self.pending_next % PENDING_MISSES;
        if let Some(old) = self.pending.get_mut(slot) {
            if old.is_some() {
                // Its answer did not come within 64 misses: it never will.
                self.stats.attribute(MissCause::NoCommand);
            }
            *old = Some(miss);
        }
        self.pending_next = self.pending_next.wrapping_add(1);
    }

    /// A late answer to an earlier state: find its miss and attribute the cause.
    fn attribute_late(&mut self, c: &ActuatorCommand, received_ns: u64) {
        for slot in self.pending.iter_mut() {
            if let Some(miss) = *slot
                && miss.tick == c.answers_tick
            {
                *slot = None;
                let cause = self.budget.classify(
                    c.compute_ns,
                    miss.wake_lateness_ns,
                    c.publish_ns,
                    miss.window_end_ns,
                );
                self.stats.attribute(cause);
                self.stats.note_miss_lateness(
                    miss.tick,
                    miss.sim_time_s,
                    received_ns.saturating_sub(miss.window_end_ns),
                    Some(cause),
                );
                return;
            }
        }
    }

    /// Runs one plant tick. Allocation-free after [`PlantNode::start`].
    pub fn tick(&mut self) -> Result<TickOutcome, NodeError> {
        if self.looped.tick() >= self.spec_ticks {
            return Ok(TickOutcome::Finished);
        }
        if self.shutdown.is_raised() {
            self.ended = PlantEnd::Signal;
            return Ok(TickOutcome::Stopped);
        }
        if self.looped.tick() > 0 && self.looped.tick().is_multiple_of(CONTROL_EVERY_TICKS) {
            self.publish_control(RUN_RUNNING)?;
        }
        let due = self.looped.control_due();
        let (outcome, busy_ns) = match self.config.run.mode {
            RunMode::LockStep => (self.lock_step_exchange(due)?, 0),
            RunMode::RealTime => self.real_time_exchange(due)?,
        };
        if outcome != TickOutcome::Continue {
            return Ok(outcome);
        }
        let step_start_ns = self.clock.now_ns();
        if let Some(row) = self.looped.advance_guarded(&self.applied, &mut self.safety) {
            self.log.push(row);
        }
        if self.config.run.mode == RunMode::RealTime {
            let execution = busy_ns + self.clock.now_ns().saturating_sub(step_start_ns);
            self.stats.record_execution(execution);
        }
        Ok(if self.looped.tick() >= self.spec_ticks {
            TickOutcome::Finished
        } else {
            TickOutcome::Continue
        })
    }

    /// Whether the controller's process is gone (`false` for a controller that gives no
    /// pid: in real time its watchdog covers it).
    fn controller_process_gone(&self) -> bool {
        self.controller_pid != 0 && !process_alive(self.controller_pid)
    }

    /// Lock-step: whether the controller is gone: its process, or, for a controller that
    /// gives no pid, its heartbeat silent for `lock_step.heartbeat_timeout_ms` (read here).
    fn controller_gone(&mut self, now_ns: u64) -> Result<bool, IpcError> {
        if self.controller_pid != 0 {
            return Ok(self.controller_process_gone());
        }
        if self.ports.latest_heartbeat()?.is_some() {
            self.last_heartbeat_ns = now_ns;
        }
        let silence_ns = (self.config.lock_step.heartbeat_timeout_ms * 1e6) as u64;
        Ok(now_ns.saturating_sub(self.last_heartbeat_ns) > silence_ns)
    }

    fn lose_controller(&mut self) -> TickOutcome {
        self.stats.deadline_missed(
            self.looped.tick(),
            self.looped.plant().time_s(),
            Some(MissCause::NoCommand),
            None,
        );
        self.safety
            .controller_lost(self.looped.tick(), self.looped.plant().time_s());
        self.ended = PlantEnd::ControllerLost;
        TickOutcome::ControllerLost
    }

    fn lock_step_exchange(&mut self, due: bool) -> Result<TickOutcome, NodeError> {
        let state = self.make_state(due, false);
        self.ports.publish_state(state)?;
        self.stats.count_tick(due);
        if !due {
            return Ok(TickOutcome::Continue);
        }
        self.due_state_published_ns = state.publish_ns;
        let resend_ns = (self.config.lock_step.resend_interval_ms * 1e6) as u64;
        let timeout_ns = (self.config.lock_step.command_timeout_ms * 1e6) as u64;
        let t0 = self.clock.now_ns();
        let mut last_publish = t0;
        let mut poll = BusyPoll::new();
        loop {
            while let Some(c) = self.ports.receive_command()? {
                match self.protocol.judge(&c, self.looped.tick()) {
                    CommandVerdict::Current => {
                        let now = self.clock.now_ns();
                        self.record_answer(&c, self.due_state_published_ns, now);
                        if self.accept(&c) == Verdict::Stop {
                            self.ended = PlantEnd::StoppedOnMiss;
                            return Ok(TickOutcome::StoppedOnMiss);
                        }
                        return Ok(TickOutcome::Continue);
                    }
                    // Every earlier due tick was answered before the plant stepped on.
                    CommandVerdict::Earlier => self.protocol.repeated(),
                    CommandVerdict::Refused => {}
                }
            }
            if self.shutdown.is_raised() {
                self.ended = PlantEnd::Signal;
                return Ok(TickOutcome::Stopped);
            }
            match self.config.lock_step.command_wait {
                // The clock is read only when the loop yielded: a spin is a few ns.
                WaitStrategy::BusyPoll => {
                    if !poll.idle() {
                        continue;
                    }
                }
                WaitStrategy::Event => {
                    self.ports
                        .wait_command_event(Duration::from_nanos(resend_ns.min(1_000_000)))?;
                }
            }
            let now = self.clock.now_ns();
            if now.saturating_sub(t0) > timeout_ns {
                return Ok(self.lose_controller());
            }
            if now.saturating_sub(last_publish) >= resend_ns {
                if self.controller_gone(now)? {
                    return Ok(self.lose_controller());
                }
                let again = self.make_state(true, true);
                self.ports.publish_state(again)?;
                self.state_resends += 1;
                last_publish = now;
            }
        }
    }

    /// One real-time tick up to the applied command; returns the outcome and the plant's
    /// own busy time so far (publishing), ns.
    fn real_time_exchange(&mut self, due: bool) -> Result<(TickOutcome, u64), NodeError> {
        let Some(ticker) = self.ticker.as_mut() else {
            return Ok((TickOutcome::Continue, 0));
        };
        let period_ns = ticker.period_ns();
        let wake = ticker.wait();
        let lateness = wake.lateness_ns();
        let time_s = self.looped.plant().time_s();
        if wake.skipped > 0 && self.overrun(&wake, period_ns, time_s) == Verdict::Stop {
            self.ended = PlantEnd::StoppedOnMiss;
            return Ok((TickOutcome::StoppedOnMiss, 0));
        }
        self.stats.record_wake(self.looped.tick(), time_s, lateness);
        let state = self.make_state(due, false);
        self.ports.publish_state(state)?;
        self.due_state_published_ns = state.publish_ns;
        let busy_ns = self.clock.now_ns().saturating_sub(wake.woke_ns);
        if !due {
            self.stats.count_tick(due);
            return Ok((TickOutcome::Continue, busy_ns));
        }
        let window_end = wake.deadline_ns.saturating_add(self.window_ns);
        let answer = self.wait_for_answer(window_end)?;
        let Some(verdict) = self.judge(answer, lateness, window_end, time_s) else {
            self.ended = PlantEnd::Signal;
            return Ok((TickOutcome::Stopped, busy_ns));
        };
        // Counted once its deadline is decided (an interrupted tick is not a deadline).
        self.stats.count_tick(due);
        if verdict == Verdict::Stop {
            self.ended = PlantEnd::StoppedOnMiss;
            return Ok((TickOutcome::StoppedOnMiss, busy_ns));
        }
        Ok((TickOutcome::Continue, busy_ns))
    }

    /// The plant itself came back a period or more late and skipped deadlines: overruns, a
    /// cause of their own; the safety monitor's verdict.
    fn overrun(&mut self, wake: &TickWake, period_ns: u64, time_s: f64) -> Verdict {
        self.overruns.overrun_events += 1;
        self.overruns.skipped_ticks += wake.skipped;
        let behind = wake
            .skipped
            .saturating_mul(period_ns)
            .saturating_add(wake.lateness_ns());
        let lost = controller_deadlines_skipped(
            &mut self.skipped_tick_remainder,
            wake.skipped,
            self.config.run.controller_divisor,
        );
        self.stats
            .plant_overrun(self.looped.tick(), time_s, lost, behind);
        self.safety.plant_overrun(wake.skipped)
    }

    /// Applies or accounts the answer to this tick's state and returns the safety monitor's
    /// verdict; `None` when a stop was requested while waiting.
    fn judge(
        &mut self,
        answer: Answer,
        lateness: u64,
        window_end: u64,
        time_s: f64,
    ) -> Option<Verdict> {
        let tick = self.looped.tick();
        Some(match answer {
            Answer::OnTime(c) => self.accept(&c),
            Answer::Late {
                command,
                received_ns,
            } => {
                let cause = self.budget.classify(
                    command.compute_ns,
                    lateness,
                    command.publish_ns,
                    window_end,
                );
                self.stats.deadline_missed(
                    tick,
                    time_s,
                    Some(cause),
                    Some(received_ns.saturating_sub(window_end)),
                );
                self.safety.deadline_missed(tick, time_s)
            }
            Answer::Missing => {
                self.stats.deadline_missed(tick, time_s, None, None);
                self.remember_miss(PendingMiss {
                    tick,
                    wake_lateness_ns: lateness,
                    window_end_ns: window_end,
                    sim_time_s: time_s,
                });
                let verdict = self.safety.deadline_missed(tick, time_s);
                if self.safety.consecutive_misses() > 0
                    && tick.is_multiple_of(LIVENESS_EVERY_TICKS)
                    && self.controller_process_gone()
                {
                    self.safety.controller_lost(tick, time_s);
                }
                verdict
            }
            Answer::Interrupted => return None,
        })
    }

    /// Waits for the answer to the current tick until `window_end` (precise), timing late
    /// answers to earlier ticks on the way. An answer counts as on time only if it was
    /// received by `window_end`.
    fn wait_for_answer(&mut self, window_end: u64) -> Result<Answer, NodeError> {
        let mut poll = BusyPoll::new();
        loop {
            while let Some(c) = self.ports.receive_command()? {
                let now = self.clock.now_ns();
                match self.protocol.judge(&c, self.looped.tick()) {
                    CommandVerdict::Current => {
                        self.record_answer(&c, self.due_state_published_ns, now);
                        return Ok(if now <= window_end {
                            Answer::OnTime(c)
                        } else {
                            Answer::Late {
                                command: c,
                                received_ns: now,
                            }
                        });
                    }
                    CommandVerdict::Earlier => {
                        // An earlier state's publication is not kept: the run's start bounds it.
                        self.record_answer(&c, self.started_ns, now);
                        self.attribute_late(&c, now);
                    }
                    CommandVerdict::Refused => {}
                }
            }
            if self.shutdown.is_raised() {
                return Ok(Answer::Interrupted);
            }
            if self.clock.now_ns() >= window_end {
                return Ok(Answer::Missing);
            }
            match self.config.real_time.command_wait {
                WaitStrategy::BusyPoll => {
                    poll.idle();
                }
                WaitStrategy::Event => {
                    self.ports.wait_command_until(window_end)?;
                }
            }
        }
    }

    /// Runs ticks until the scenario ends, a signal arrives, the overrun policy stops it or
    /// (lock-step) the controller is lost.
    pub fn run(&mut self) -> Result<TickOutcome, NodeError> {
        loop {
            let outcome = self.tick()?;
            if outcome != TickOutcome::Continue {
                return Ok(outcome);
            }
        }
    }

    /// Tells the controller the run is over, waits for the trajectory writer, writes the
    /// `.hlog` files into `hlog_dir` (when given) and returns the report.
    pub fn finish(
        mut self,
        outcome: TickOutcome,
        hlog_dir: Option<&std::path::Path>,
    ) -> Result<PlantReport, NodeError> {
        let wall_time_s = self.clock.now_ns().saturating_sub(self.started_ns) as f64 * 1e-9;
        let run_state = if outcome == TickOutcome::Finished {
            RUN_FINISHED
        } else {
            RUN_ABORTED
        };
        // Several times: the controller may be busy-polling states and read control rarely.
        for _ in 0..3 {
            self.publish_control(run_state)?;
            self.ports.publish_state(self.make_state(false, true))?;
        }
        // Whatever is still pending never got an answer.
        for slot in self.pending.iter_mut() {
            if slot.take().is_some() {
                self.stats.attribute(MissCause::NoCommand);
            }
        }
        let dropped = self.log.dropped();
        let trajectory = self.log.finish()?;
        let mut hlog_files = Vec::new();
        if let Some(dir) = hlog_dir {
            for p in self.stats.write_hlogs(dir, "plant-", wall_time_s)? {
                hlog_files.push(p.display().to_string());
            }
        }
        let period_s = self.config.period_ns() as f64 * 1e-9;
        let sim_time_s = self.looped.plant().time_s();
        self.overruns.skipped_deadlines = self.stats.plant_overruns();
        self.overruns.sim_time_lag_s = self.overruns.skipped_ticks as f64 * period_s;
        if self.config.run.mode == RunMode::RealTime {
            self.overruns.wall_minus_sim_s = wall_time_s - sim_time_s;
        }
        Ok(PlantReport {
            mode: self.config.run.mode.name().to_owned(),
            run_prefix: self.run_prefix,
            pid: std::process::id(),
            ticks_planned: self.spec_ticks,
            ticks_run: self.looped.tick(),
            sim_time_s,
            wall_time_s,
            ended: self.ended,
            rate_hz: self.config.run.rate_hz,
            controller_divisor: self.config.run.controller_divisor,
            command_window_ns: self.window_ns,
            trajectory,
            trajectory_rows_dropped: dropped,
            deadline: self.stats.summary(),
            overruns: self.overruns,
            state_resends: self.state_resends,
            rt_settings: self
                .rt_guard
                .as_ref()
                .map(|g| g.reports().to_vec())
                .unwrap_or_default(),
            safety: self.safety.report(),
            timeline: self.looped.timeline_records(),
            shift_quality: self.looped.quality_report(),
            hlog_files,
            protocol: self.protocol.report(),
            attached_controller: self.attached.clone(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::controller_deadlines_skipped;

    #[test]
    fn skipped_ticks_cost_one_deadline_per_controller_period() {
        let mut rest = 0;
        // Divisor 1: one deadline per skipped tick.
        assert_eq!(controller_deadlines_skipped(&mut rest, 7, 1), 7);
        assert_eq!(rest, 0);
        // Divisor 10: 25 skipped ticks are 2 deadlines and 5 ticks carried; 5 more make a
        // third.
        assert_eq!(controller_deadlines_skipped(&mut rest, 25, 10), 2);
        assert_eq!(rest, 5);
        assert_eq!(controller_deadlines_skipped(&mut rest, 5, 10), 1);
        assert_eq!(rest, 0);
        // Over many small overruns the total is the skipped time in controller periods.
        let total: u64 = (0..1000)
            .map(|_| controller_deadlines_skipped(&mut rest, 3, 10))
            .sum();
        assert_eq!(total, 300);
        // A divisor of 0 (invalid, refused by the configuration) is treated as 1.
        let mut rest = 0;
        assert_eq!(controller_deadlines_skipped(&mut rest, 4, 0), 4);
    }
}
