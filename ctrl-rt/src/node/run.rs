//! The controller process's loop: wait for a state, run the TCU, publish the answer.

use std::time::Duration;

use hil_rt::ipc::{CtrlPorts, IpcError};
use hil_rt::rt::{RtGuard, RtOptions};
use hil_rt::timing::{Metric, TimingError, TimingStats};
use hil_rt::{ShutdownFlag, monotonic_now_ns};
use ipc_types::{
    ActuatorCommand, Heartbeat, PlantState, RUN_ABORTED, RUN_FINISHED, SCHEMA_VERSION, ServiceNames,
};

use super::config::{NodeConfig, WaitStrategy};
use crate::supervisor::ShiftOutcome;
use crate::{Controller, ControllerKind, Tcu, TcuMode};

/// Errors of the controller process.
#[derive(Debug, thiserror::Error)]
pub enum CtrlNodeError {
    /// Shared-memory transport failed.
    #[error("{0}")]
    Ipc(#[from] IpcError),
    /// Statistics could not be set up or written.
    #[error("{0}")]
    Timing(#[from] TimingError),
    /// Bad run prefix.
    #[error("{0}")]
    Prefix(#[from] ipc_types::RunPrefixError),
    /// Invalid node configuration.
    #[error("{0}")]
    Config(#[from] super::config::NodeConfigError),
}

/// Why the controller loop ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CtrlEnd {
    /// Still running (returned by [`CtrlNode::poll`] only).
    Running,
    /// The plant said the run finished.
    Finished,
    /// The plant said the run was aborted.
    PlantAborted,
    /// No state for `plant_timeout_ms` (or none at all within `startup_timeout_ms`).
    PlantLost,
    /// SIGINT/SIGTERM.
    Signal,
}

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
}

/// The controller process: TCU, ports and statistics.
pub struct CtrlNode {
    config: NodeConfig,
    ports: CtrlPorts,
    tcu: Tcu<Box<dyn Controller>>,
    kind: ControllerKind,
    mode: TcuMode,
    stats: TimingStats,
    shutdown: ShutdownFlag,
    last_answered: Option<u64>,
    last_command: ActuatorCommand,
    sequence: u64,
    heartbeats: u64,
    last_heartbeat_ns: u64,
    last_state_ns: u64,
    started_ns: u64,
    states_received: u64,
    commands_sent: u64,
    resends_answered: u64,
    stale_states: u64,
    rt_guard: Option<RtGuard>,
    pid: u32,
}

impl CtrlNode {
    /// Opens the ports of run `run_prefix` and takes the TCU.
    pub fn new(
        config: NodeConfig,
        run_prefix: &str,
        tcu: Tcu<Box<dyn Controller>>,
        shutdown: ShutdownFlag,
    ) -> Result<Self, CtrlNodeError> {
        config.validate()?;
        let names = ServiceNames::new(run_prefix)?;
        let ports = CtrlPorts::open(&names)?;
        let kind = tcu.controller().kind();
        let mode = tcu.mode();
        Ok(Self {
            config,
            ports,
            tcu,
            kind,
            mode,
            stats: TimingStats::new()?,
            shutdown,
            last_answered: None,
            last_command: ActuatorCommand::default(),
            sequence: 0,
            heartbeats: 0,
            last_heartbeat_ns: 0,
            last_state_ns: 0,
            started_ns: 0,
            states_received: 0,
            commands_sent: 0,
            resends_answered: 0,
            stale_states: 0,
            rt_guard: None,
            pid: std::process::id(),
        })
    }

    /// Applies the real-time options and announces the controller. Call once.
    pub fn start(&mut self) -> Result<(), CtrlNodeError> {
        let rt = &self.config.real_time;
        if rt.fifo_priority > 0 || rt.cpu >= 0 || rt.mlockall || rt.cpu_dma_latency_zero {
            self.rt_guard = Some(hil_rt::rt::apply(&RtOptions {
                fifo_priority: (rt.fifo_priority > 0).then_some(rt.fifo_priority),
                cpu: usize::try_from(rt.cpu).ok(),
                mlockall: rt.mlockall,
                cpu_dma_latency_zero: rt.cpu_dma_latency_zero,
            }));
        }
        self.started_ns = monotonic_now_ns();
        self.heartbeat(self.started_ns)?;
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
        self.commands_sent
    }

    fn heartbeat(&mut self, now_ns: u64) -> Result<(), IpcError> {
        self.heartbeats += 1;
        self.last_heartbeat_ns = now_ns;
        self.ports.publish_heartbeat(Heartbeat {
            schema_version: SCHEMA_VERSION,
            controller_pid: self.pid,
            sequence: self.heartbeats,
            publish_ns: now_ns,
            controller_kind: self.kind as u8,
            reserved: [0; 7],
        })
    }

    fn answer(&mut self, state: &PlantState, received_ns: u64) -> Result<(), IpcError> {
        self.stats.record(
            Metric::StateTransport,
            received_ns.saturating_sub(state.publish_ns),
        );
        let out = self.tcu.step(&state.sensors, state.control_dt_s);
        let done_ns = monotonic_now_ns();
        let compute_ns = done_ns.saturating_sub(received_ns);
        self.stats.record(Metric::Compute, compute_ns);
        self.sequence += 1;
        let command = ActuatorCommand {
            schema_version: SCHEMA_VERSION,
            controller_kind: self.kind as u8,
            torque_cut: u8::from(out.torque_cut),
            phase: out.phase as u8,
            reserved: 0,
            answers_tick: state.tick,
            sequence: self.sequence,
            voltage_v: out.voltage_v,
            reference_m: out.reference_m,
            target_gear: out.target_gear,
            controller_pid: self.pid,
            state_publish_ns: state.publish_ns,
            state_received_ns: received_ns,
            compute_ns,
            publish_ns: monotonic_now_ns(),
        };
        self.ports.publish_command(command)?;
        self.last_command = command;
        self.last_answered = Some(state.tick);
        self.commands_sent += 1;
        Ok(())
    }

    /// One wait-and-answer round. Allocation-free after [`CtrlNode::start`]. Returns
    /// [`CtrlEnd::Running`] while the run goes on.
    pub fn poll(&mut self) -> Result<CtrlEnd, CtrlNodeError> {
        if self.shutdown.is_raised() {
            return Ok(CtrlEnd::Signal);
        }
        match self.config.wait.strategy {
            WaitStrategy::Event => {
                let timeout =
                    Duration::from_nanos((self.config.wait.event_timeout_ms * 1e6) as u64);
                self.ports.wait_state_event(timeout)?;
            }
            WaitStrategy::BusyPoll => std::hint::spin_loop(),
        }
        // Newest state wins: in real time an older one is already too late to answer.
        let mut newest: Option<(PlantState, u64)> = None;
        while let Some(state) = self.ports.receive_state()? {
            newest = Some((state, monotonic_now_ns()));
        }
        let now = monotonic_now_ns();
        if let Some((state, received_ns)) = newest {
            self.states_received += 1;
            self.last_state_ns = received_ns;
            if state.command_due != 0 {
                match self.last_answered {
                    Some(t) if state.tick == t => {
                        // A re-sent state we already answered (lock-step start-up): send the
                        // same answer again, never step the TCU twice.
                        self.ports.publish_command(self.last_command)?;
                        self.resends_answered += 1;
                    }
                    Some(t) if state.tick < t => self.stale_states += 1,
                    _ => self.answer(&state, received_ns)?,
                }
            }
        }
        if let Some(control) = self.ports.latest_control()? {
            match control.run_state {
                RUN_FINISHED => return Ok(CtrlEnd::Finished),
                RUN_ABORTED => return Ok(CtrlEnd::PlantAborted),
                _ => {}
            }
        }
        let heartbeat_ns = (self.config.plant_watch.heartbeat_interval_ms * 1e6) as u64;
        if now.saturating_sub(self.last_heartbeat_ns) >= heartbeat_ns {
            self.heartbeat(now)?;
        }
        let silent_since = if self.last_state_ns == 0 {
            self.started_ns
        } else {
            self.last_state_ns
        };
        let limit_ms = if self.last_state_ns == 0 {
            self.config.plant_watch.startup_timeout_ms
        } else {
            self.config.plant_watch.plant_timeout_ms
        };
        if now.saturating_sub(silent_since) as f64 > limit_ms * 1e6 {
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
    ) -> Result<serde_json::Value, CtrlNodeError> {
        let wall_time_s = monotonic_now_ns().saturating_sub(self.started_ns) as f64 * 1e-9;
        let mut hlogs = Vec::new();
        if let Some(dir) = hlog_dir {
            for p in self.stats.write_hlogs(dir, "ctrl-", wall_time_s)? {
                hlogs.push(p.display().to_string());
            }
        }
        let log = self.tcu.shift_log();
        let shifts: Vec<serde_json::Value> = log
            .records()
            .iter()
            .map(|r| {
                let (completed, aborted_in, reason) = match r.outcome {
                    ShiftOutcome::Completed => (true, None, None),
                    ShiftOutcome::Aborted { phase, reason } => {
                        (false, Some(phase.name()), Some(reason.name()))
                    }
                };
                let phases: Vec<serde_json::Value> = r
                    .phases
                    .iter()
                    .flatten()
                    .map(|p| {
                        serde_json::json!({
                            "name": p.phase.name(),
                            "start_s": p.start_s,
                            "duration_s": p.duration_s(),
                            "distance_mm": p.distance_m() * 1e3,
                        })
                    })
                    .collect();
                serde_json::json!({
                    "from_gear": r.from_gear,
                    "to_gear": r.to_gear,
                    "start_s": r.start_s,
                    "total_s": r.total_s(),
                    "completed": completed,
                    "aborted_in": aborted_in,
                    "abort_reason": reason,
                    "phases": phases,
                })
            })
            .collect();
        let stats = self.tcu.controller().stats();
        let summary = self.stats.summary();
        let timing: Vec<serde_json::Value> = summary
            .metrics
            .iter()
            .filter(|m| m.count > 0)
            .map(|m| serde_json::to_value(m).unwrap_or(serde_json::Value::Null))
            .collect();
        let rt: Vec<serde_json::Value> = self
            .rt_guard
            .as_ref()
            .map(|g| {
                g.reports()
                    .iter()
                    .map(|r| serde_json::to_value(r).unwrap_or(serde_json::Value::Null))
                    .collect()
            })
            .unwrap_or_default();
        Ok(serde_json::json!({
            "controller": self.kind.name(),
            "tcu_mode": match self.mode {
                TcuMode::Schedule => "schedule".to_string(),
                TcuMode::ForcedShift { target_gear } => format!("forced-shift:{target_gear}"),
            },
            "pid": self.pid,
            "ended": end.name(),
            "wall_time_s": wall_time_s,
            "wait_strategy": match self.config.wait.strategy {
                WaitStrategy::Event => "event",
                WaitStrategy::BusyPoll => "busy-poll",
            },
            "states_received": self.states_received,
            "commands_sent": self.commands_sent,
            "resends_answered": self.resends_answered,
            "stale_states": self.stale_states,
            "last_answered_tick": self.last_answered,
            "shifts": shifts,
            "shifts_completed": log.completed(),
            "shifts_aborted": log.aborted(),
            "controller_stats": {
                "steps": stats.steps,
                "solves": stats.solves,
                "fallbacks": stats.fallbacks,
                "fallbacks_time_budget": stats.fallbacks_time_budget,
                "fallbacks_not_solved": stats.fallbacks_not_solved,
            },
            "timing": timing,
            "rt_settings": rt,
            "hlog_files": hlogs,
        }))
    }
}
