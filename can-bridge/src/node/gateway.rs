//! The TCU gateway: the plant's role on the controller's services, the TCU's on the bus.
//!
//! It assembles each tick's `ACT_Status`, `ACT_Current` and `VEH_Driveline` (all three of
//! one tick, each passing E2E and the DBC's ranges) into the [`PlantState`] ctrl-rt expects,
//! and turns ctrl-rt's answer into `TCU_ShiftInfo` and `TCU_ActuatorCmd`. It forwards the
//! plant's run control to the controller and the controller's heartbeats as `TCU_Alive`.

use hil_rt::ShutdownFlag;
use hil_rt::ipc::{PlantPorts, RunWatch};
use ipc_types::{
    FAULT_SAFE_STATE, PlantState, RUN_ABORTED, RUN_FINISHED, SCHEMA_VERSION, Sensors, ServiceNames,
};

use super::config::CanConfig;
use super::endpoint::{BridgeError, Endpoint, TxSide, legs_error, legs_writer};
use super::legs::{GATEWAY_LEGS_FILE, LegRecord, LegWriter};
use super::report::GatewayReport;
use super::spec::CanSpec;
use super::tcu_run_prefix;
use crate::codec::{
    ActuatorCmd, ActuatorCurrent, ActuatorStatus, BusCodec, Driveline, SafeReason, ShiftInfo,
    TcuAlive,
};
use crate::ecu::tick_from_low_bits;
use crate::inbox::Inbox;
use crate::transport::{BusEvent, CanTransport, ReceivedFrame, Wait};

/// One tick's status frames as they come in.
#[derive(Clone, Copy, Debug, Default)]
struct Assembly {
    tick: u64,
    status: Option<ActuatorStatus>,
    current: Option<ActuatorCurrent>,
    driveline: Option<Driveline>,
    first_rx_ns: u64,
}

/// A state published to the controller, waiting for its answer.
#[derive(Clone, Copy, Debug)]
struct Awaiting {
    tick: u64,
    published_ns: u64,
    /// Kernel receive time of the status frame that completed the tick.
    status_rx_ns: u64,
}

/// The TCU gateway process.
pub struct GatewayNode<T: CanTransport> {
    spec: CanSpec,
    config: CanConfig,
    codec: BusCodec,
    bus: Endpoint<T>,
    inbox: Inbox,
    ports: PlantPorts,
    plant_run: RunWatch,
    assembly: Assembly,
    awaiting: Option<Awaiting>,
    last_published_tick: Option<u64>,
    legs: LegWriter,
    report: GatewayReport,
}

impl<T: CanTransport> GatewayNode<T> {
    /// Opens the controller-side ports (run prefix `<P>.tcu`) and the watch on the plant's
    /// run control, and takes `transport` as the bus.
    pub fn new(spec: CanSpec, config: CanConfig, mut transport: T) -> Result<Self, BridgeError> {
        let codec = BusCodec::embedded()?;
        let inbox = Inbox::new(
            [
                &codec.status.layout,
                &codec.current.layout,
                &codec.driveline.layout,
            ],
            config.e2e_receiver_config(),
        )
        .map_err(|e| BridgeError::Setup(e.to_string()))?;
        transport.set_filters(&inbox.ids())?;
        let plant_names = ServiceNames::new(&spec.run_prefix)?;
        let tcu_names = ServiceNames::new(&tcu_run_prefix(&spec.run_prefix))?;
        let ports = PlantPorts::open(&tcu_names)?;
        let plant_run = RunWatch::open(&plant_names, "can-gateway")?;
        let bus = Endpoint::new(transport, &codec, &config, &spec, "gateway", TxSide::Tcu)?;
        let legs = legs_writer(&spec.out.join(GATEWAY_LEGS_FILE))?;
        Ok(Self {
            spec,
            config,
            codec,
            bus,
            inbox,
            ports,
            plant_run,
            assembly: Assembly::default(),
            awaiting: None,
            last_published_tick: None,
            legs,
            report: GatewayReport::default(),
        })
    }

    /// Runs until the plant ends the run (forwarded to the controller), the shutdown flag
    /// is raised, or an error.
    pub fn run(&mut self, shutdown: &ShutdownFlag) -> Result<(), BridgeError> {
        let slice_ns = (self.config.wait.slice_ms * 1e6) as u64;
        let mut ended_at: Option<u64> = None;
        loop {
            let now = amt_core::clock::monotonic_now_ns();
            if shutdown.is_raised() {
                self.report.end = "signal".into();
                break;
            }
            if let Some(mut c) = self.plant_run.latest_control()? {
                // The controller sees the real plant's run state and pid (it watches that
                // process for life); only the service it arrives on differs.
                c.schema_version = SCHEMA_VERSION;
                self.ports.publish_control(c)?;
                if (c.run_state == RUN_FINISHED || c.run_state == RUN_ABORTED) && ended_at.is_none()
                {
                    self.report.end = if c.run_state == RUN_FINISHED {
                        "finished".into()
                    } else {
                        "plant-aborted".into()
                    };
                    ended_at = Some(now);
                }
            }
            // Give the controller a moment to read the end of the run, then go.
            if ended_at.is_some_and(|t| now.saturating_sub(t) > 200_000_000) {
                break;
            }
            if ended_at.is_some() {
                // The run is over: nothing more goes on the bus (the ECU reads what is on its
                // way); what still arrives is read, counted and logged.
                while self.ports.receive_command()?.is_some() {
                    self.report.commands_after_end += 1;
                }
                if let Some(BusEvent::Error(kind)) =
                    self.bus.receive(Wait::Until(now + slice_ns))?
                {
                    self.bus.traffic.record_bus_error(kind);
                }
                continue;
            }
            if let Some(hb) = self.ports.latest_heartbeat()? {
                ipc_types::check_schema("ctrl-rt", hb.schema_version)?;
                let frame = self.codec.encode_alive(&TcuAlive {
                    controller_kind: hb.controller_kind,
                    controller_pid: hb.controller_pid,
                });
                self.bus.send(frame)?;
                self.report.heartbeats_forwarded += 1;
            }
            while let Some(cmd) = self.ports.receive_command()? {
                self.on_command(&cmd)?;
            }
            let deadline = now + slice_ns;
            if self.awaiting.is_some() {
                while let Some(event) = self.bus.receive(Wait::Poll)? {
                    self.on_bus_event(event)?;
                }
                self.ports.wait_command_until(deadline.min(now + 500_000))?;
            } else {
                if let Some(event) = self.bus.receive(Wait::Until(deadline))? {
                    self.on_bus_event(event)?;
                }
                while let Some(event) = self.bus.receive(Wait::Poll)? {
                    self.on_bus_event(event)?;
                }
            }
            self.bus
                .release_delayed(amt_core::clock::monotonic_now_ns())?;
        }
        self.bus.flush()?;
        self.legs.flush().map_err(|e| legs_error(&self.legs, e))
    }

    fn on_command(&mut self, c: &ipc_types::ActuatorCommand) -> Result<(), BridgeError> {
        let Some(a) = self.awaiting else {
            self.report.commands_unasked += 1;
            return Ok(());
        };
        if c.answers_tick != a.tick {
            self.report.commands_stale += 1;
            return Ok(());
        }
        let received = amt_core::clock::monotonic_now_ns();
        self.report
            .controller_turnaround
            .record(received.saturating_sub(a.published_ns));
        let tick = a.tick as u32;
        // Shift information first: the ECU has the phase and references when the voltages
        // arrive.
        let info = self.codec.encode_shift_info(&ShiftInfo {
            phase: c.phase,
            tick,
            reference_m: c.reference_m,
            compute_ns: u32::try_from(c.compute_ns).unwrap_or(u32::MAX),
            engine_speed_request_rad_s: c.engine_speed_request_rad_s,
        });
        let cmd = self.codec.encode_command(&ActuatorCmd {
            enable: true,
            torque_cut: c.torque_cut != 0,
            controller_kind: c.controller_kind,
            target_gear: u8::try_from(c.target_gear).unwrap_or(0),
            tick,
            voltage_v: c.voltage_v,
        });
        let command_tx_ns = amt_core::clock::monotonic_now_ns();
        self.bus.send(info)?;
        self.bus.send(cmd)?;
        let record = LegRecord {
            tick: a.tick,
            first_ns: a.status_rx_ns,
            second_ns: command_tx_ns,
        };
        self.legs
            .write(record)
            .map_err(|e| legs_error(&self.legs, e))?;
        self.report.commands_sent += 1;
        self.awaiting = None;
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
        let f = rx.frame;
        let id = f.id();
        let known = [
            self.codec.status.layout.id,
            self.codec.current.layout.id,
            self.codec.driveline.layout.id,
        ];
        if !known.contains(&id) {
            self.bus.traffic.foreign_frames += 1;
            return Ok(());
        }
        if !self.inbox.accept(&f, rx.rx_ns) {
            return Ok(());
        }
        let reference = self.last_published_tick.unwrap_or(0);
        let (tick_low, decoded) = if id == self.codec.status.layout.id {
            match self.codec.decode_status(&f) {
                Ok(s) => (s.tick, Decoded::Status(s)),
                Err(e) => {
                    self.bus.traffic.decode_errors.record(e);
                    return Ok(());
                }
            }
        } else if id == self.codec.current.layout.id {
            match self.codec.decode_current(&f) {
                Ok(c) => (c.tick, Decoded::Current(c)),
                Err(e) => {
                    self.bus.traffic.decode_errors.record(e);
                    return Ok(());
                }
            }
        } else {
            match self.codec.decode_driveline(&f) {
                Ok(d) => (d.tick, Decoded::Driveline(d)),
                Err(e) => {
                    self.bus.traffic.decode_errors.record(e);
                    return Ok(());
                }
            }
        };
        let tick = tick_from_low_bits(reference, tick_low);
        let empty = self.assembly_empty();
        if empty || tick != self.assembly.tick {
            if !empty {
                // A newer tick began before this one's three frames were in.
                self.report.incomplete_ticks += 1;
            }
            self.assembly = Assembly {
                tick,
                first_rx_ns: rx.rx_ns,
                ..Assembly::default()
            };
        }
        match decoded {
            Decoded::Status(s) => self.assembly.status = Some(s),
            Decoded::Current(c) => self.assembly.current = Some(c),
            Decoded::Driveline(d) => self.assembly.driveline = Some(d),
        }
        if let (Some(status), Some(current), Some(driveline)) = (
            self.assembly.status,
            self.assembly.current,
            self.assembly.driveline,
        ) {
            self.report
                .status_assembly
                .record(rx.rx_ns.saturating_sub(self.assembly.first_rx_ns));
            self.publish_state(tick, rx.rx_ns, &status, &current, &driveline)?;
            self.assembly = Assembly::default();
        }
        Ok(())
    }

    fn assembly_empty(&self) -> bool {
        self.assembly.status.is_none()
            && self.assembly.current.is_none()
            && self.assembly.driveline.is_none()
    }

    fn publish_state(
        &mut self,
        tick: u64,
        status_rx_ns: u64,
        status: &ActuatorStatus,
        current: &ActuatorCurrent,
        driveline: &Driveline,
    ) -> Result<(), BridgeError> {
        let resend = self.last_published_tick == Some(tick);
        let mut fault_flags = status.plant_faults;
        if status.safe_reason != SafeReason::None {
            fault_flags |= FAULT_SAFE_STATE;
            self.report.ecu_safe_ticks += 1;
        }
        let plant_dt_s = self.spec.plant_dt_s();
        let published_ns = amt_core::clock::monotonic_now_ns();
        self.ports.publish_state(PlantState {
            schema_version: SCHEMA_VERSION,
            // The ECU reports due states only.
            command_due: 1,
            resend: u8::from(resend),
            reserved: [0; 2],
            tick,
            sim_time_s: tick as f64 * plant_dt_s,
            plant_dt_s,
            control_dt_s: self.spec.control_dt_s(),
            // Not on the bus: a TCU does not know the driver's target.
            target_speed_mps: 0.0,
            publish_ns: published_ns,
            sensors: Sensors {
                position_m: status.position_m,
                motor_speed_rad_s: status.motor_speed_rad_s,
                motor_current_a: current.motor_current_a,
                engine_speed_rad_s: driveline.engine_speed_rad_s,
                input_shaft_speed_rad_s: driveline.input_shaft_speed_rad_s,
                output_shaft_speed_rad_s: driveline.output_shaft_speed_rad_s,
                vehicle_speed_mps: driveline.vehicle_speed_mps,
                accel_pedal: driveline.accel_pedal,
                brake_pedal: driveline.brake_pedal,
                engaged_gear: i32::from(status.engaged_gear),
                fault_flags,
                supply_voltage_v: current.supply_voltage_v,
            },
        })?;
        self.report.states_published += 1;
        if resend {
            self.report.states_republished += 1;
        }
        self.last_published_tick = Some(tick);
        self.awaiting = Some(Awaiting {
            tick,
            published_ns,
            status_rx_ns,
        });
        Ok(())
    }

    /// The process's report (after [`GatewayNode::run`]).
    pub fn report(&self) -> GatewayReport {
        let mut r = self.report.clone();
        r.traffic = self.bus.traffic_report();
        r.traffic.e2e = self.inbox.counters();
        r
    }
}

enum Decoded {
    Status(ActuatorStatus),
    Current(ActuatorCurrent),
    Driveline(Driveline),
}
