//! The actuator-ECU emulator: the controller's role on the plant's services, the ECU's (and
//! the rest-bus simulation's) on the CAN bus.
//!
//! Per due plant state it sends `ACT_Status`, `ACT_Current` and `VEH_Driveline` with the
//! state's tick, then waits for `TCU_ActuatorCmd` of that tick. What reaches the plant is
//! decided by the pure [`EcuLogic`]: only a command that passes E2E, the DBC's ranges and
//! answers the waiting tick; 0 V of the ECU's own safe state on a command timeout, repeated
//! E2E failures or out-of-range commands, or when the TCU disables it (reported in
//! `ACT_Status`).

use std::time::Duration;

use hil_rt::ShutdownFlag;
use hil_rt::ipc::CtrlPorts;
use ipc_types::{
    ActuatorCommand, Heartbeat, PlantState, RUN_ABORTED, RUN_FINISHED, SCHEMA_VERSION, ServiceNames,
};

use super::config::CanConfig;
use super::endpoint::{BridgeError, Endpoint, TxSide, legs_error, legs_writer};
use super::legs::{ECU_LEGS_FILE, LegRecord, LegWriter};
use super::report::EcuReport;
use super::spec::CanSpec;
use crate::codec::{ActuatorCurrent, ActuatorStatus, BusCodec, Driveline, ShiftInfo};
use crate::ecu::{EcuDecision, EcuLogic};
use crate::transport::{BusEvent, CanTransport, ReceivedFrame, Wait};
use hil_rt::RunMode;

/// How long a bridge keeps reading the bus after the end of the run: longer than the
/// gateway's last sends (it stops sending at the end), ns.
pub const DRAIN_NS: u64 = 300_000_000;

/// The plant state the ECU reported on the bus and waits to answer: its timing.
#[derive(Clone, Copy, Debug)]
struct Pending {
    tick: u64,
    state_publish_ns: u64,
    state_received_ns: u64,
    status_sent_ns: u64,
}

/// The ECU emulator process.
pub struct EcuNode<T: CanTransport> {
    spec: CanSpec,
    config: CanConfig,
    codec: BusCodec,
    logic: EcuLogic,
    bus: Endpoint<T>,
    ports: CtrlPorts,
    pending: Option<Pending>,
    /// ECU time of the latest state reported on the bus, ns.
    last_status_ecu_ns: u64,
    controller_pid: u32,
    controller_kind: u8,
    heartbeat_sequence: u64,
    command_sequence: u64,
    legs: LegWriter,
    report: EcuReport,
}

impl<T: CanTransport> EcuNode<T> {
    /// Opens the plant-side ports of the run and takes `transport` as the bus.
    pub fn new(spec: CanSpec, config: CanConfig, mut transport: T) -> Result<Self, BridgeError> {
        let codec = BusCodec::embedded()?;
        let logic = EcuLogic::new(codec.clone(), config.ecu_settings())
            .map_err(|e| BridgeError::Setup(e.to_string()))?;
        transport.set_filters(&logic.ids())?;
        let names = ServiceNames::new(&spec.run_prefix)?;
        let ports = CtrlPorts::open(&names)?;
        let bus = Endpoint::new(transport, &codec, &config, &spec, "ecu", TxSide::Ecu)?;
        let legs = legs_writer(&spec.out.join(ECU_LEGS_FILE))?;
        Ok(Self {
            spec,
            config,
            codec,
            logic,
            bus,
            ports,
            pending: None,
            last_status_ecu_ns: 0,
            controller_pid: 0,
            controller_kind: 0,
            heartbeat_sequence: 0,
            command_sequence: 0,
            legs,
            report: EcuReport::default(),
        })
    }

    /// The ECU's clock: the state's simulated time in lock-step (timeouts count control
    /// ticks, so a slow machine does not trip them), CLOCK_MONOTONIC in real time, ns.
    fn ecu_time_ns(&self, state: &PlantState) -> u64 {
        match self.spec.mode {
            RunMode::LockStep => (state.sim_time_s * 1e9) as u64,
            RunMode::RealTime => amt_core::clock::monotonic_now_ns(),
        }
    }

    /// Runs until the plant ends the run, the shutdown flag is raised, or an error.
    pub fn run(&mut self, shutdown: &ShutdownFlag) -> Result<(), BridgeError> {
        let slice_ns = (self.config.wait.slice_ms * 1e6) as u64;
        loop {
            if shutdown.is_raised() {
                self.report.end = "signal".into();
                break;
            }
            if let Some(c) = self.ports.latest_control()?
                && (c.run_state == RUN_FINISHED || c.run_state == RUN_ABORTED)
            {
                self.report.end = if c.run_state == RUN_FINISHED {
                    "finished".into()
                } else {
                    "plant-aborted".into()
                };
                self.drain(shutdown)?;
                break;
            }
            // Every state queued (the newest due one counts; re-sends too).
            while let Some(state) = self.ports.receive_state()? {
                self.on_state(&state)?;
            }
            let deadline = amt_core::clock::monotonic_now_ns() + slice_ns;
            if self.pending.is_some() {
                // The answer comes over the bus: block on it.
                if let Some(event) = self.bus.receive(Wait::Until(deadline))? {
                    self.on_bus_event(event)?;
                }
                while let Some(event) = self.bus.receive(Wait::Poll)? {
                    self.on_bus_event(event)?;
                }
            } else {
                while let Some(event) = self.bus.receive(Wait::Poll)? {
                    self.on_bus_event(event)?;
                }
                self.ports
                    .wait_state_event(Duration::from_nanos(slice_ns.min(500_000)))?;
            }
            self.bus
                .release_delayed(amt_core::clock::monotonic_now_ns())?;
        }
        self.bus.flush()?;
        self.legs.flush().map_err(|e| legs_error(&self.legs, e))
    }

    /// After the end of the run: reads (counts and logs) what is still on its way for
    /// [`DRAIN_NS`], so the traffic counters and the log hold every frame the gateway
    /// sent; nothing more is sent or forwarded.
    fn drain(&mut self, shutdown: &ShutdownFlag) -> Result<(), BridgeError> {
        let until = amt_core::clock::monotonic_now_ns() + DRAIN_NS;
        while !shutdown.is_raised() && amt_core::clock::monotonic_now_ns() < until {
            if let Some(BusEvent::Error(kind)) = self.bus.receive(Wait::Until(until))? {
                self.bus.traffic.record_bus_error(kind);
            }
        }
        Ok(())
    }

    fn on_state(&mut self, state: &PlantState) -> Result<(), BridgeError> {
        self.report.states_received += 1;
        if state.command_due == 0 {
            return Ok(());
        }
        let received_ns = amt_core::clock::monotonic_now_ns();
        let now = self.ecu_time_ns(state);
        self.last_status_ecu_ns = now;
        // First the decision (the timeout), so the status frames report it.
        let decision = self.logic.on_status(state.tick, now);
        let s = &state.sensors;
        let tick = state.tick as u32;
        let status = self.codec.encode_status(&ActuatorStatus {
            safe_reason: self.logic.safe_reason(),
            tick,
            position_m: s.position_m,
            motor_speed_rad_s: s.motor_speed_rad_s,
            plant_faults: s.fault_flags,
            engaged_gear: s.engaged_gear.clamp(i32::from(i8::MIN), i32::from(i8::MAX)) as i8,
        });
        let current = self.codec.encode_current(&ActuatorCurrent {
            tick,
            motor_current_a: s.motor_current_a,
            supply_voltage_v: s.supply_voltage_v,
        });
        let driveline = self.codec.encode_driveline(&Driveline {
            tick,
            engine_speed_rad_s: s.engine_speed_rad_s,
            input_shaft_speed_rad_s: s.input_shaft_speed_rad_s,
            output_shaft_speed_rad_s: s.output_shaft_speed_rad_s,
            vehicle_speed_mps: s.vehicle_speed_mps,
            accel_pedal: s.accel_pedal,
            brake_pedal: s.brake_pedal,
        });
        let status_sent_ns = amt_core::clock::monotonic_now_ns();
        for frame in [status, current, driveline] {
            self.bus.send(frame)?;
        }
        self.report.status_sets_sent += 1;
        // A re-sent state (lock-step, the answer not there yet) keeps the first one's
        // stamps: the TCU's answer may come from the first set, and its compute time must fit
        // between the first receipt and the answer (the plant checks the stamps).
        self.pending = match self.pending {
            Some(p) if p.tick == state.tick => Some(p),
            _ => Some(Pending {
                tick: state.tick,
                state_publish_ns: state.publish_ns,
                state_received_ns: received_ns,
                status_sent_ns,
            }),
        };
        self.act(decision, None)
    }

    fn on_bus_event(&mut self, event: BusEvent) -> Result<(), BridgeError> {
        match event {
            BusEvent::Error(kind) => {
                self.bus.traffic.record_bus_error(kind);
                Ok(())
            }
            BusEvent::Frame(rx) => {
                let command_time_ns = match self.spec.mode {
                    // A command answers the latest state: in control ticks, it came at that
                    // state's time.
                    RunMode::LockStep => self.last_status_ecu_ns,
                    RunMode::RealTime => rx.rx_ns,
                };
                let decision = self.logic.on_frame(&rx.frame, rx.rx_ns, command_time_ns);
                self.act(decision, Some(rx))
            }
        }
    }

    /// Carries out a decision of the ECU logic.
    fn act(&mut self, decision: EcuDecision, rx: Option<ReceivedFrame>) -> Result<(), BridgeError> {
        match decision {
            EcuDecision::Nothing => Ok(()),
            EcuDecision::TcuAlive(alive) => {
                self.controller_pid = alive.controller_pid;
                self.controller_kind = alive.controller_kind;
                self.heartbeat_sequence += 1;
                self.ports.publish_heartbeat(Heartbeat {
                    schema_version: SCHEMA_VERSION,
                    controller_pid: alive.controller_pid,
                    sequence: self.heartbeat_sequence,
                    publish_ns: amt_core::clock::monotonic_now_ns(),
                    controller_kind: alive.controller_kind,
                    reserved: [0; 7],
                })?;
                Ok(())
            }
            EcuDecision::SafeAnswer { tick } => {
                let Some(p) = self.pending.take().filter(|p| p.tick == tick) else {
                    return Ok(());
                };
                self.report.safe_answers += 1;
                // 0 V and no speed request; the plant still logs what the TCU last asked
                // for.
                let shift = ShiftInfo {
                    engine_speed_request_rad_s: 0.0,
                    ..self.logic.last_shift()
                };
                self.publish(p, [0.0; 3], false, 0, &shift)
            }
            EcuDecision::Apply {
                tick,
                command,
                shift,
            } => {
                let Some(p) = self.pending.take().filter(|p| p.tick == tick) else {
                    return Ok(());
                };
                if let Some(rx) = rx {
                    self.report
                        .bus_round_trip
                        .record(rx.rx_ns.saturating_sub(p.status_sent_ns));
                    let record = LegRecord {
                        tick,
                        first_ns: p.status_sent_ns,
                        second_ns: rx.rx_ns,
                    };
                    self.legs
                        .write(record)
                        .map_err(|e| legs_error(&self.legs, e))?;
                }
                self.controller_kind = command.controller_kind;
                self.publish(
                    p,
                    command.voltage_v,
                    command.torque_cut,
                    i32::from(command.target_gear),
                    &shift,
                )
            }
        }
    }

    fn publish(
        &mut self,
        p: Pending,
        voltage_v: [f64; 3],
        torque_cut: bool,
        target_gear: i32,
        shift: &ShiftInfo,
    ) -> Result<(), BridgeError> {
        self.command_sequence += 1;
        self.ports.publish_command(ActuatorCommand {
            schema_version: SCHEMA_VERSION,
            controller_kind: self.controller_kind,
            torque_cut: u8::from(torque_cut),
            phase: shift.phase,
            reserved: 0,
            answers_tick: p.tick,
            sequence: self.command_sequence,
            voltage_v,
            reference_m: shift.reference_m,
            target_gear,
            controller_pid: self.controller_pid,
            state_publish_ns: p.state_publish_ns,
            state_received_ns: p.state_received_ns,
            compute_ns: u64::from(shift.compute_ns),
            publish_ns: amt_core::clock::monotonic_now_ns(),
            engine_speed_request_rad_s: shift.engine_speed_request_rad_s,
        })?;
        self.report.commands_forwarded += 1;
        Ok(())
    }

    /// The process's report (after [`EcuNode::run`]).
    pub fn report(&self) -> EcuReport {
        let mut r = self.report.clone();
        r.decisions = self.logic.counters();
        r.traffic = self.bus.traffic_report();
        r.traffic.decode_errors = self.logic.decode_errors();
        r.traffic.e2e = self.logic.e2e_counters();
        r
    }
}
