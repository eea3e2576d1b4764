//! The actuator-ECU emulator: the controller's role on the plant's services, the ECU's (and
//! the rest-bus simulation's) on the CAN bus.
//!
//! Per due plant state it sends `ACT_Status`, `ACT_Current` and `VEH_Driveline` with the
//! state's tick, then waits for `TCU_ActuatorCmd` of that tick; a command that passes E2E
//! and the DBC's ranges becomes the plant's [`ActuatorCommand`]. Like a real ECU it drives
//! its motors to 0 V on its own (and says why in `ACT_Status`) when the commands stop
//! (command timeout), when E2E fails repeatedly, when commands are out of range repeatedly,
//! or when the TCU disables it.

use std::time::Duration;

use hil_rt::ShutdownFlag;
use hil_rt::ipc::CtrlPorts;
use ipc_types::{
    ActuatorCommand, Heartbeat, PlantState, RUN_ABORTED, RUN_FINISHED, SCHEMA_VERSION, ServiceNames,
};

use super::config::CanConfig;
use super::endpoint::{BridgeError, Endpoint, TxSide, legs_error, legs_writer, tick_from_low_bits};
use super::legs::{ECU_LEGS_FILE, LegRecord, LegWriter};
use super::report::EcuReport;
use super::spec::{BridgeMode, CanSpec};
use crate::codec::{
    ActuatorCurrent, ActuatorStatus, BusCodec, DecodeError, Driveline, SafeReason, ShiftInfo,
};
use crate::transport::{BusEvent, CanTransport, ReceivedFrame, Wait};

/// How long a bridge keeps reading the bus after the end of the run: longer than the
/// gateway's last sends (it stops sending at the end), ns.
pub const DRAIN_NS: u64 = 300_000_000;

/// A due state the ECU has reported on the bus and waits to answer.
#[derive(Clone, Copy, Debug)]
struct Pending {
    tick: u64,
    /// ECU time of the state (see [`EcuNode::ecu_time_ns`]), ns.
    ecu_time_ns: u64,
    state_publish_ns: u64,
    state_received_ns: u64,
    status_sent_ns: u64,
}

/// The ECU emulator process.
pub struct EcuNode<T: CanTransport> {
    spec: CanSpec,
    config: CanConfig,
    codec: BusCodec,
    bus: Endpoint<T>,
    ports: CtrlPorts,
    pending: Option<Pending>,
    last_shift: ShiftInfo,
    controller_pid: u32,
    controller_kind: u8,
    heartbeat_sequence: u64,
    command_sequence: u64,
    safe: SafeReason,
    /// ECU time (sim time in lock-step, CLOCK_MONOTONIC in real time) of the last valid
    /// command, ns.
    last_valid_command_ns: Option<u64>,
    bad_commands_in_row: u32,
    legs: LegWriter,
    report: EcuReport,
}

impl<T: CanTransport> EcuNode<T> {
    /// Opens the plant-side ports of the run and takes `transport` as the bus.
    pub fn new(spec: CanSpec, config: CanConfig, transport: T) -> Result<Self, BridgeError> {
        let codec = BusCodec::embedded()?;
        let names = ServiceNames::new(&spec.run_prefix)?;
        let ports = CtrlPorts::open(&names)?;
        let bus = Endpoint::new(transport, &codec, &config, &spec, "ecu", TxSide::Ecu)?;
        let legs = legs_writer(&spec.out.join(ECU_LEGS_FILE))?;
        Ok(Self {
            spec,
            config,
            codec,
            bus,
            ports,
            pending: None,
            last_shift: ShiftInfo::default(),
            controller_pid: 0,
            controller_kind: 0,
            heartbeat_sequence: 0,
            command_sequence: 0,
            safe: SafeReason::None,
            last_valid_command_ns: None,
            bad_commands_in_row: 0,
            legs,
            report: EcuReport::default(),
        })
    }

    fn ecu_time_ns(&self, state: &PlantState) -> u64 {
        match self.spec.mode {
            BridgeMode::LockStep => (state.sim_time_s * 1e9) as u64,
            BridgeMode::RealTime => amt_core::clock::monotonic_now_ns(),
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
        let last = *self.last_valid_command_ns.get_or_insert(now);
        let timeout_ns = (self.config.ecu.command_timeout_ms * 1e6) as u64;
        if self.safe == SafeReason::None && now.saturating_sub(last) > timeout_ns {
            self.enter_safe(SafeReason::CommandTimeout);
        }
        let s = &state.sensors;
        let tick = state.tick as u32;
        let status = self.codec.encode_status(&ActuatorStatus {
            safe_reason: self.safe,
            tick,
            position_m: s.position_m,
            motor_speed_rad_s: s.motor_speed_rad_s,
            plant_faults: s.fault_flags,
            engaged_gear: s.engaged_gear.clamp(i32::from(i8::MIN), i32::from(i8::MAX)) as i8,
        });
        let current = self.codec.encode_current(&ActuatorCurrent {
            tick,
            motor_current_a: s.motor_current_a,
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
        self.pending = Some(Pending {
            tick: state.tick,
            ecu_time_ns: now,
            state_publish_ns: state.publish_ns,
            state_received_ns: received_ns,
            status_sent_ns,
        });
        if self.safe != SafeReason::None {
            // The ECU's own decision: 0 V now, whatever the TCU sends.
            self.answer_safe()?;
        }
        Ok(())
    }

    fn enter_safe(&mut self, reason: SafeReason) {
        if self.safe == SafeReason::None {
            self.report.safe_state_entries += 1;
            self.report.last_safe_reason = reason;
        }
        self.safe = reason;
    }

    fn answer_safe(&mut self) -> Result<(), BridgeError> {
        let Some(p) = self.pending.take() else {
            return Ok(());
        };
        self.report.safe_answers += 1;
        self.publish(p, [0.0; 3], false, 0, 0)
    }

    fn publish(
        &mut self,
        p: Pending,
        voltage_v: [f64; 3],
        torque_cut: bool,
        target_gear: i32,
        phase: u8,
    ) -> Result<(), BridgeError> {
        self.command_sequence += 1;
        let now = amt_core::clock::monotonic_now_ns();
        self.ports.publish_command(ActuatorCommand {
            schema_version: SCHEMA_VERSION,
            controller_kind: self.controller_kind,
            torque_cut: u8::from(torque_cut),
            phase,
            reserved: 0,
            answers_tick: p.tick,
            sequence: self.command_sequence,
            voltage_v,
            reference_m: self.last_shift.reference_m,
            target_gear,
            controller_pid: self.controller_pid,
            state_publish_ns: p.state_publish_ns,
            state_received_ns: p.state_received_ns,
            compute_ns: u64::from(self.last_shift.compute_ns),
            publish_ns: now,
        })?;
        self.report.commands_forwarded += 1;
        Ok(())
    }

    fn on_bus_event(&mut self, event: BusEvent) -> Result<(), BridgeError> {
        match event {
            BusEvent::Error(kind) => {
                self.bus.traffic.record_bus_error(kind);
                Ok(())
            }
            BusEvent::Frame(rx) => self.on_frame(rx),
        }
    }

    fn on_frame(&mut self, rx: ReceivedFrame) -> Result<(), BridgeError> {
        let frame = rx.frame;
        let id = frame.id();
        if id == self.codec.alive.layout.id {
            if !self.bus.accept(&frame, rx.rx_ns) {
                return Ok(());
            }
            match self.codec.decode_alive(&frame) {
                Ok(alive) => {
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
                }
                Err(e) => self.bus.traffic.record_decode_error(id, e),
            }
            return Ok(());
        }
        if id == self.codec.shift_info.layout.id {
            if self.bus.accept(&frame, rx.rx_ns) {
                match self.codec.decode_shift_info(&frame) {
                    Ok(info) => self.last_shift = info,
                    Err(e) => self.bus.traffic.record_decode_error(id, e),
                }
            }
            return Ok(());
        }
        if id != self.codec.command.layout.id {
            self.bus.traffic.foreign_frames += 1;
            return Ok(());
        }
        let accepted = self.bus.accept(&frame, rx.rx_ns);
        if self.bus.receiver_invalid(id) {
            self.enter_safe(SafeReason::E2eFailures);
        }
        if !accepted {
            return Ok(());
        }
        let cmd = match self.codec.decode_command(&frame) {
            Ok(c) => c,
            Err(e @ DecodeError::OutOfRange { .. }) => {
                self.bus.traffic.record_decode_error(id, e);
                self.report.bad_commands += 1;
                self.bad_commands_in_row += 1;
                if self.bad_commands_in_row >= self.config.e2e.max_consecutive_errors {
                    self.enter_safe(SafeReason::BadCommand);
                }
                return Ok(());
            }
            Err(e) => {
                self.bus.traffic.record_decode_error(id, e);
                return Ok(());
            }
        };
        self.bad_commands_in_row = 0;
        let Some(p) = self.pending else {
            self.report.commands_without_state += 1;
            return Ok(());
        };
        if tick_from_low_bits(p.tick, cmd.tick) != p.tick {
            self.report.commands_for_other_ticks += 1;
            return Ok(());
        }
        self.report
            .bus_round_trip
            .record(rx.rx_ns.saturating_sub(p.status_sent_ns));
        let record = LegRecord {
            tick: p.tick,
            first_ns: p.status_sent_ns,
            second_ns: rx.rx_ns,
        };
        self.legs
            .write(record)
            .map_err(|e| legs_error(&self.legs, e))?;
        self.last_valid_command_ns = Some(match self.spec.mode {
            // The command answers the waiting state: in control ticks, it came at its time.
            BridgeMode::LockStep => p.ecu_time_ns,
            BridgeMode::RealTime => rx.rx_ns,
        });
        if !cmd.enable {
            self.enter_safe(SafeReason::CommandDisabled);
        } else if self.safe != SafeReason::None && !self.bus.receiver_invalid(id) {
            self.report.safe_state_exits += 1;
            self.safe = SafeReason::None;
        }
        if self.safe != SafeReason::None {
            return self.answer_safe();
        }
        self.pending = None;
        self.controller_kind = cmd.controller_kind;
        if tick_from_low_bits(p.tick, self.last_shift.tick) != p.tick {
            // Logged values only: the last phase and references stand in.
            self.report.shift_info_missing += 1;
        }
        let phase = self.last_shift.phase;
        self.publish(
            p,
            cmd.voltage_v,
            cmd.torque_cut,
            i32::from(cmd.target_gear),
            phase,
        )
    }

    /// The process's report (after [`EcuNode::run`]).
    pub fn report(&self) -> EcuReport {
        let mut r = self.report.clone();
        r.traffic = self.bus.traffic_report();
        r
    }
}
