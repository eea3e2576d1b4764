//! The plant process's tick loop: publish state, get the answer, step.

use std::io::Write;
use std::time::Duration;

use hil_rt::ipc::{IpcError, PlantPorts};
use hil_rt::rt::{RtGuard, RtOptions};
use hil_rt::timing::{DeadlineBudget, Metric, MissCause, TimingError, TimingStats};
use hil_rt::{
    ShutdownFlag, Ticker, TrajectoryBuffer, TrajectoryError, TrajectoryRow, TrajectorySummary,
    TrajectoryWriter, monotonic_now_ns,
};
use ipc_types::{
    ACTUATORS, ActuatorCommand, FAULT_COMMAND_HELD, FAULT_SAFE_STATE, FAULT_WATCHDOG, PlantState,
    RUN_ABORTED, RUN_FINISHED, RUN_RUNNING, RUN_STARTING, RunControl, SCHEMA_VERSION, ServiceNames,
};

use super::config::{CommandWait, NodeConfig, RunMode};
use crate::{InitialCondition, Plant, PlantError, PlantInputs, PlantParams, SpeedTrace};

/// Unattributed deadline misses remembered while their late answer may still come.
const PENDING_MISSES: usize = 64;
/// Safety events kept in the report (later ones are only counted).
const MAX_SAFETY_EVENTS: usize = 64;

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
    /// Shared-memory transport failed.
    #[error("{0}")]
    Ipc(#[from] IpcError),
    /// The trajectory could not be written.
    #[error("{0}")]
    Trajectory(#[from] TrajectoryError),
    /// Statistics could not be set up or written.
    #[error("{0}")]
    Timing(#[from] TimingError),
    /// Bad run prefix.
    #[error("{0}")]
    Prefix(#[from] ipc_types::RunPrefixError),
    /// Invalid node configuration.
    #[error("{0}")]
    Config(#[from] super::config::NodeConfigError),
    /// No controller attached in time.
    #[error("no controller attached within {0} ms")]
    NoController(f64),
}

/// Why the plant entered its safe state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SafetyReason {
    /// Too many consecutive deadline misses.
    ConsecutiveMisses,
    /// No valid command for the watchdog time.
    Watchdog,
    /// Lock-step: no answer within the command timeout.
    LockStepTimeout,
}

/// Something the safety logic did, for the report.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SafetyEvent {
    /// Tick at which it happened.
    pub tick: u64,
    /// Simulated time, s.
    pub time_s: f64,
    /// `"safe_state"` or `"reattached"`.
    pub kind: &'static str,
    /// Why (for `safe_state`).
    pub reason: Option<SafetyReason>,
    /// Ticks since the last valid command was applied.
    pub ticks_since_last_command: u64,
    /// Controller pid whose commands were applied last (or are applied now, when
    /// re-attached).
    pub controller_pid: u32,
}

/// Safety section of the plant report.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct SafetyReport {
    /// Times the safe state was entered.
    pub safe_state_entries: u64,
    /// Ticks spent in the safe state.
    pub ticks_in_safe_state: u64,
    /// Ticks on which the previous command was held (zero-order hold after a miss).
    pub held_ticks: u64,
    /// Times a controller re-attached after a safe state.
    pub reattachments: u64,
    /// Whether the run ended in the safe state.
    pub ended_in_safe_state: bool,
    /// Distinct controller pids whose commands were applied, in order of first use.
    pub controller_pids: Vec<u32>,
    /// The events, in order (at most 64 kept).
    pub events: Vec<SafetyEvent>,
    /// Events not kept.
    pub events_dropped: u64,
}

/// The plant process's report (`plant-report.json`).
#[derive(Clone, Debug, serde::Serialize)]
pub struct PlantReport {
    /// `lock-step` or `real-time`.
    pub mode: &'static str,
    /// Run prefix.
    pub run_prefix: String,
    /// Ticks planned.
    pub ticks_planned: u64,
    /// Ticks run.
    pub ticks_run: u64,
    /// Simulated time reached, s.
    pub sim_time_s: f64,
    /// Wall time of the tick loop, s.
    pub wall_time_s: f64,
    /// `finished`, `signal` or `controller_lost`.
    pub ended: &'static str,
    /// Plant tick rate, Hz.
    pub rate_hz: f64,
    /// Controller divisor.
    pub controller_divisor: u32,
    /// Trajectory rows, bytes and hash.
    pub trajectory: TrajectorySummary,
    /// Rows not logged because the real-time buffer was full.
    pub trajectory_rows_dropped: u64,
    /// Deadline accounting.
    pub deadline: hil_rt::DeadlineSummary,
    /// Tick deadlines skipped because the loop came back more than a period late.
    pub ticks_skipped: u64,
    /// Lock-step re-publications of a waiting state.
    pub state_resends: u64,
    /// Real-time settings and whether each took effect.
    pub rt_settings: Vec<hil_rt::rt::RtSettingReport>,
    /// Safety logic.
    pub safety: SafetyReport,
    /// `.hlog` files written.
    pub hlog_files: Vec<String>,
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
    /// Lock-step: the controller stopped answering.
    ControllerLost,
}

/// The command the plant applies, held between answers.
#[derive(Clone, Copy, Debug, Default)]
struct Applied {
    voltage_v: [f64; ACTUATORS],
    torque_cut: bool,
    reference_m: [f64; ACTUATORS],
    target_gear: i32,
    phase: u8,
    controller_pid: u32,
}

impl Applied {
    fn from_command(c: &ActuatorCommand) -> Self {
        Self {
            voltage_v: c.voltage_v,
            torque_cut: c.torque_cut != 0,
            reference_m: c.reference_m,
            target_gear: c.target_gear,
            phase: c.phase,
            controller_pid: c.controller_pid,
        }
    }
}

enum TrajectoryLog {
    Direct(TrajectoryWriter<Box<dyn Write>>),
    Buffered {
        buffer: TrajectoryBuffer,
        writer: TrajectoryWriter<Box<dyn Write>>,
    },
}

/// The plant process: plant model, ports, safety logic and statistics.
pub struct PlantNode {
    config: NodeConfig,
    spec_ticks: u64,
    run_prefix: String,
    ports: PlantPorts,
    plant: Plant,
    dt_s: f64,
    control_dt_s: f64,
    tick: u64,
    applied: Applied,
    stats: TimingStats,
    budget: DeadlineBudget,
    window_ns: u64,
    watchdog_ticks: u64,
    ticker: Option<Ticker>,
    log: TrajectoryLog,
    shutdown: ShutdownFlag,
    // Safety state.
    in_safe_state: bool,
    safe_reason: Option<SafetyReason>,
    consecutive_misses: u32,
    good_streak: u32,
    last_command_tick: u64,
    safety: SafetyReport,
    pending: [Option<(u64, u64)>; PENDING_MISSES],
    pending_next: usize,
    ticks_skipped: u64,
    state_resends: u64,
    rt_guard: Option<RtGuard>,
    started_ns: u64,
    ended: &'static str,
}

impl PlantNode {
    /// Builds the plant, opens the ports and prepares every buffer. `trajectory` receives
    /// the CSV (use `std::io::sink()` to hash only).
    pub fn new(
        params: &PlantParams,
        config: NodeConfig,
        spec: PlantRunSpec,
        trajectory: Box<dyn Write>,
        shutdown: ShutdownFlag,
    ) -> Result<Self, NodeError> {
        config.validate()?;
        let names = ServiceNames::new(&spec.run_prefix)?;
        let ports = PlantPorts::open(&names)?;
        let plant = Plant::new(params, &spec.initial, spec.trace)?;
        // The same arithmetic as the in-process runner: bit-identical dt values.
        let dt_s = 1.0 / config.run.rate_hz;
        let control_dt_s = dt_s * config.run.controller_divisor as f64;
        let period_ns = config.period_ns();
        let window_ns = (period_ns as f64 * config.real_time.command_window_fraction) as u64;
        let budget = DeadlineBudget {
            compute_ns: (window_ns as f64 * config.real_time.compute_budget_fraction) as u64,
            wake_lateness_ns: (period_ns as f64 * config.real_time.wake_lateness_budget_fraction)
                as u64,
        };
        let writer = TrajectoryWriter::new(trajectory)?;
        let log = match config.run.mode {
            RunMode::LockStep => TrajectoryLog::Direct(writer),
            RunMode::RealTime => {
                let rows = spec.ticks / u64::from(config.run.log_every_ticks) + 1;
                TrajectoryLog::Buffered {
                    buffer: TrajectoryBuffer::with_capacity(
                        usize::try_from(rows).unwrap_or(usize::MAX),
                    ),
                    writer,
                }
            }
        };
        let mut safety = SafetyReport::default();
        safety.events.reserve(MAX_SAFETY_EVENTS);
        safety.controller_pids.reserve(16);
        Ok(Self {
            // At least one tick, rounded up: "no command for watchdog_ms of plant time".
            watchdog_ticks: ((config.safety.watchdog_ms * 1e-3 * config.run.rate_hz).ceil() as u64)
                .max(1),
            config,
            spec_ticks: spec.ticks,
            run_prefix: spec.run_prefix,
            ports,
            plant,
            dt_s,
            control_dt_s,
            tick: 0,
            applied: Applied::default(),
            stats: TimingStats::new()?,
            budget,
            window_ns,
            ticker: None,
            log,
            shutdown,
            in_safe_state: false,
            safe_reason: None,
            consecutive_misses: 0,
            good_streak: 0,
            last_command_tick: 0,
            safety,
            pending: [None; PENDING_MISSES],
            pending_next: 0,
            ticks_skipped: 0,
            state_resends: 0,
            rt_guard: None,
            started_ns: 0,
            ended: "finished",
        })
    }

    /// The configuration in force.
    pub fn config(&self) -> &NodeConfig {
        &self.config
    }

    /// The plant model.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// Ticks run so far.
    pub fn ticks_run(&self) -> u64 {
        self.tick
    }

    /// iceoryx2 samples published so far (see [`hil_rt::ipc`] on their one allocation each).
    pub fn samples_sent(&self) -> u64 {
        self.ports.samples_sent()
    }

    /// Whether the plant is in its safe state.
    pub fn in_safe_state(&self) -> bool {
        self.in_safe_state
    }

    /// Waits for a controller's heartbeat, applies the real-time options (real-time mode) and
    /// starts the clock. Allocates (reports); call once before [`PlantNode::tick`].
    pub fn start(&mut self) -> Result<(), NodeError> {
        let timeout_ns = (self.config.run.startup_timeout_ms * 1e6) as u64;
        let t0 = monotonic_now_ns();
        loop {
            self.publish_control(RUN_STARTING)?;
            if self.ports.latest_heartbeat()?.is_some() {
                break;
            }
            if self.shutdown.is_raised() {
                break;
            }
            if monotonic_now_ns().saturating_sub(t0) > timeout_ns {
                return Err(NodeError::NoController(self.config.run.startup_timeout_ms));
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        if self.config.run.mode == RunMode::RealTime {
            let rt = &self.config.real_time;
            let options = RtOptions {
                fifo_priority: (rt.fifo_priority > 0).then_some(rt.fifo_priority),
                cpu: usize::try_from(rt.cpu).ok(),
                mlockall: rt.mlockall,
                cpu_dma_latency_zero: rt.cpu_dma_latency_zero,
            };
            self.rt_guard = Some(hil_rt::rt::apply(&options));
            self.ticker = Some(Ticker::new(
                self.config.period_ns(),
                (rt.busy_wait_us * 1e3) as u64,
            ));
        }
        self.publish_control(RUN_RUNNING)?;
        self.started_ns = monotonic_now_ns();
        Ok(())
    }

    fn publish_control(&self, run_state: u32) -> Result<(), IpcError> {
        self.ports.publish_control(RunControl {
            schema_version: SCHEMA_VERSION,
            run_state,
            tick: self.tick,
            ticks_total: self.spec_ticks,
            publish_ns: monotonic_now_ns(),
            plant_pid: std::process::id(),
            reserved: 0,
        })
    }

    fn make_state(&self, command_due: bool, resend: bool) -> PlantState {
        let mut sensors = self.plant.sensors();
        if self.in_safe_state {
            sensors.fault_flags |= FAULT_SAFE_STATE;
            if self.safe_reason == Some(SafetyReason::Watchdog) {
                sensors.fault_flags |= FAULT_WATCHDOG;
            }
        }
        if self.consecutive_misses > 0 {
            sensors.fault_flags |= FAULT_COMMAND_HELD;
        }
        let time_s = self.plant.time_s();
        PlantState {
            schema_version: SCHEMA_VERSION,
            command_due: u8::from(command_due),
            resend: u8::from(resend),
            reserved: [0; 2],
            tick: self.tick,
            sim_time_s: time_s,
            plant_dt_s: self.dt_s,
            control_dt_s: self.control_dt_s,
            target_speed_mps: self.plant.trace().target_mps(time_s),
            publish_ns: monotonic_now_ns(),
            sensors,
        }
    }

    fn record_answer(&mut self, c: &ActuatorCommand, received_ns: u64) {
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

    fn note_pid(&mut self, pid: u32) {
        if !self.safety.controller_pids.contains(&pid) && self.safety.controller_pids.len() < 16 {
            self.safety.controller_pids.push(pid);
        }
    }

    fn push_event(&mut self, event: SafetyEvent) {
        if self.safety.events.len() < MAX_SAFETY_EVENTS {
            self.safety.events.push(event);
        } else {
            self.safety.events_dropped += 1;
        }
    }

    fn enter_safe_state(&mut self, reason: SafetyReason) {
        if self.in_safe_state {
            return;
        }
        self.in_safe_state = true;
        self.safe_reason = Some(reason);
        self.good_streak = 0;
        self.safety.safe_state_entries += 1;
        let event = SafetyEvent {
            tick: self.tick,
            time_s: self.plant.time_s(),
            kind: "safe_state",
            reason: Some(reason),
            ticks_since_last_command: self.tick.saturating_sub(self.last_command_tick),
            controller_pid: self.applied.controller_pid,
        };
        self.push_event(event);
    }

    fn accept(&mut self, c: &ActuatorCommand) {
        self.consecutive_misses = 0;
        self.last_command_tick = self.tick;
        self.applied = Applied::from_command(c);
        self.note_pid(c.controller_pid);
        if self.in_safe_state {
            self.good_streak += 1;
            if self.good_streak >= self.config.safety.reattach_ticks {
                self.in_safe_state = false;
                self.safe_reason = None;
                self.safety.reattachments += 1;
                let event = SafetyEvent {
                    tick: self.tick,
                    time_s: self.plant.time_s(),
                    kind: "reattached",
                    reason: None,
                    ticks_since_last_command: 0,
                    controller_pid: c.controller_pid,
                };
                self.push_event(event);
            }
        }
    }

    fn remember_miss(&mut self, tick: u64, lateness_ns: u64) {
        let slot = self.pending_next % PENDING_MISSES;
        if let Some(old) = self.pending.get_mut(slot) {
            if old.is_some() {
                // Its answer did not come within 64 misses: it never will.
                self.stats.attribute(MissCause::NoCommand);
            }
            *old = Some((tick, lateness_ns));
        }
        self.pending_next = self.pending_next.wrapping_add(1);
    }

    fn attribute_late(&mut self, c: &ActuatorCommand) {
        for slot in self.pending.iter_mut() {
            if let Some((tick, lateness)) = *slot
                && tick == c.answers_tick
            {
                *slot = None;
                let cause = self.budget.classify(c.compute_ns, lateness);
                self.stats.attribute(cause);
                return;
            }
        }
    }

    /// Runs one plant tick. Allocation-free after [`PlantNode::start`].
    pub fn tick(&mut self) -> Result<TickOutcome, NodeError> {
        if self.tick >= self.spec_ticks {
            return Ok(TickOutcome::Finished);
        }
        if self.shutdown.is_raised() {
            self.ended = "signal";
            return Ok(TickOutcome::Stopped);
        }
        let due = self
            .tick
            .is_multiple_of(u64::from(self.config.run.controller_divisor));
        let outcome = match self.config.run.mode {
            RunMode::LockStep => self.lock_step_exchange(due)?,
            RunMode::RealTime => {
                self.real_time_exchange(due)?;
                TickOutcome::Continue
            }
        };
        if outcome != TickOutcome::Continue {
            return Ok(outcome);
        }
        if self.in_safe_state {
            self.safety.ticks_in_safe_state += 1;
        }
        let (voltage_v, torque_cut) = if self.in_safe_state {
            // Safe state: no motor voltage. The diaphragm spring opens the clutch, the
            // detents hold the sleeves; drive torque is not cut so the driver keeps control.
            ([0.0; ACTUATORS], false)
        } else {
            (self.applied.voltage_v, self.applied.torque_cut)
        };
        if self
            .tick
            .is_multiple_of(u64::from(self.config.run.log_every_ticks))
        {
            let time_s = self.plant.time_s();
            let row = TrajectoryRow::from_sensors(
                time_s,
                &self.plant.sensors(),
                self.applied.reference_m,
                voltage_v,
                self.applied.target_gear,
                self.applied.phase,
                self.plant.trace().target_mps(time_s),
            );
            match &mut self.log {
                TrajectoryLog::Direct(w) => w.write_row(&row)?,
                TrajectoryLog::Buffered { buffer, .. } => {
                    buffer.push(row);
                }
            }
        }
        self.plant.step(
            &PlantInputs {
                voltage_v,
                torque_cut,
            },
            self.dt_s,
        );
        self.tick += 1;
        Ok(if self.tick >= self.spec_ticks {
            TickOutcome::Finished
        } else {
            TickOutcome::Continue
        })
    }

    fn lock_step_exchange(&mut self, due: bool) -> Result<TickOutcome, NodeError> {
        let state = self.make_state(due, false);
        self.ports.publish_state(state)?;
        self.stats.count_tick(due);
        if !due {
            return Ok(TickOutcome::Continue);
        }
        let resend_ns = (self.config.lock_step.resend_interval_ms * 1e6) as u64;
        let timeout_ns = (self.config.lock_step.command_timeout_ms * 1e6) as u64;
        let t0 = monotonic_now_ns();
        let mut last_publish = t0;
        loop {
            while let Some(c) = self.ports.receive_command()? {
                if c.answers_tick == self.tick {
                    let now = monotonic_now_ns();
                    self.record_answer(&c, now);
                    self.accept(&c);
                    return Ok(TickOutcome::Continue);
                }
            }
            if self.shutdown.is_raised() {
                self.ended = "signal";
                return Ok(TickOutcome::Stopped);
            }
            let now = monotonic_now_ns();
            if now.saturating_sub(t0) > timeout_ns {
                self.stats.count_miss();
                self.stats.attribute(MissCause::NoCommand);
                self.enter_safe_state(SafetyReason::LockStepTimeout);
                self.ended = "controller_lost";
                return Ok(TickOutcome::ControllerLost);
            }
            if now.saturating_sub(last_publish) >= resend_ns {
                let again = self.make_state(true, true);
                self.ports.publish_state(again)?;
                self.state_resends += 1;
                last_publish = now;
            }
            self.ports
                .wait_command_event(Duration::from_nanos(resend_ns.min(1_000_000)))?;
        }
    }

    fn real_time_exchange(&mut self, due: bool) -> Result<(), NodeError> {
        let Some(ticker) = self.ticker.as_mut() else {
            return Ok(());
        };
        let wake = ticker.wait();
        let lateness = wake.lateness_ns();
        self.ticks_skipped += wake.skipped;
        self.stats.record(Metric::WakeLateness, lateness);
        let state = self.make_state(due, false);
        self.ports.publish_state(state)?;
        self.stats.count_tick(due);
        let window_end = wake.deadline_ns.saturating_add(self.window_ns);
        let mut answer = None;
        if due {
            loop {
                while let Some(c) = self.ports.receive_command()? {
                    let now = monotonic_now_ns();
                    if c.answers_tick == self.tick {
                        self.record_answer(&c, now);
                        answer = Some((c, now));
                    } else if c.answers_tick < self.tick {
                        // A late answer to an earlier state: time it and find its miss's cause.
                        self.record_answer(&c, now);
                        self.attribute_late(&c);
                    }
                }
                let now = monotonic_now_ns();
                if answer.is_some() || now >= window_end {
                    break;
                }
                match self.config.real_time.command_wait {
                    CommandWait::BusyPoll => std::hint::spin_loop(),
                    CommandWait::Event => self
                        .ports
                        .wait_command_event(Duration::from_nanos(window_end - now))?,
                }
            }
            match answer {
                Some((c, _)) => self.accept(&c),
                None => {
                    self.stats.count_miss();
                    self.consecutive_misses += 1;
                    self.good_streak = 0;
                    if !self.in_safe_state {
                        self.safety.held_ticks += 1;
                    }
                    self.remember_miss(self.tick, lateness);
                    if self.consecutive_misses >= self.config.safety.max_consecutive_misses {
                        self.enter_safe_state(SafetyReason::ConsecutiveMisses);
                    }
                }
            }
        }
        // Counted in plant ticks (simulated time), so a stall of the plant process itself is
        // not blamed on the controller.
        if self.tick.saturating_sub(self.last_command_tick) >= self.watchdog_ticks {
            self.enter_safe_state(SafetyReason::Watchdog);
        }
        Ok(())
    }

    /// Runs ticks until the scenario ends, a signal arrives or (lock-step) the controller is
    /// lost.
    pub fn run(&mut self) -> Result<TickOutcome, NodeError> {
        loop {
            let outcome = self.tick()?;
            if outcome != TickOutcome::Continue {
                return Ok(outcome);
            }
        }
    }

    /// Tells the controller the run is over, writes the buffered trajectory and the `.hlog`
    /// files into `out_dir` (when given) and returns the report.
    pub fn finish(
        mut self,
        outcome: TickOutcome,
        hlog_dir: Option<&std::path::Path>,
    ) -> Result<PlantReport, NodeError> {
        let wall_time_s = monotonic_now_ns().saturating_sub(self.started_ns) as f64 * 1e-9;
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
        let (trajectory, dropped) = match self.log {
            TrajectoryLog::Direct(w) => (w.finish()?.0, 0),
            TrajectoryLog::Buffered { buffer, mut writer } => {
                buffer.write_to(&mut writer)?;
                (writer.finish()?.0, buffer.dropped())
            }
        };
        let mut hlog_files = Vec::new();
        if let Some(dir) = hlog_dir {
            for p in self.stats.write_hlogs(dir, "plant-", wall_time_s)? {
                hlog_files.push(p.display().to_string());
            }
        }
        self.safety.ended_in_safe_state = self.in_safe_state;
        Ok(PlantReport {
            mode: self.config.run.mode.name(),
            run_prefix: self.run_prefix,
            ticks_planned: self.spec_ticks,
            ticks_run: self.tick,
            sim_time_s: self.plant.time_s(),
            wall_time_s,
            ended: if outcome == TickOutcome::ControllerLost {
                "controller_lost"
            } else {
                self.ended
            },
            rate_hz: self.config.run.rate_hz,
            controller_divisor: self.config.run.controller_divisor,
            trajectory,
            trajectory_rows_dropped: dropped,
            deadline: self.stats.summary(),
            ticks_skipped: self.ticks_skipped,
            state_resends: self.state_resends,
            rt_settings: self
                .rt_guard
                .as_ref()
                .map(|g| g.reports().to_vec())
                .unwrap_or_default(),
            safety: self.safety,
            hlog_files,
        })
    }
}
