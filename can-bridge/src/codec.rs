//! Typed messages of the actuator bus and their frames, with bit positions from the DBC.
//!
//! Each message is a fixed list of DBC signals; [`MessageCodec`] resolves their layouts once
//! at start-up (a signal missing from the DBC is an error naming it) and then encodes and
//! decodes without allocating. Decoding checks the id, the length, the format and every
//! signal's DBC range: a frame with an out-of-range or non-finite value is rejected, never
//! used. The E2E header (bytes 0..3) is left zero by `encode` and written by the sender's
//! E2E protection.

use ipc_types::ACTUATORS;

use crate::bus::{BusDefinition, BusDefinitionError, MessageLayout, SignalLayout};
use crate::frame::CanFrame;

/// A frame that is not a valid instance of the message it claims to be.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// Another message's identifier.
    #[error("id {found:#x} is not message {expected:#x}")]
    WrongId {
        /// The message's id.
        expected: u32,
        /// The frame's id.
        found: u32,
    },
    /// The wrong payload length or frame format.
    #[error("message {id:#x}: {found} bytes ({kind}), the DBC says {expected} bytes")]
    WrongLayout {
        /// The message's id.
        id: u32,
        /// DBC length.
        expected: usize,
        /// Frame length.
        found: usize,
        /// `FD` or `classic`.
        kind: &'static str,
    },
    /// A signal outside its DBC range (or not finite).
    #[error("message {id:#x}: signal {signal} out of its DBC range")]
    OutOfRange {
        /// The message's id.
        id: u32,
        /// Index of the signal in the codec's list.
        signal: usize,
    },
}

/// The layouts of `N` signals of one message, in a fixed order.
#[derive(Clone, Debug)]
pub struct MessageCodec<const N: usize> {
    /// The message.
    pub layout: MessageLayout,
    signals: [SignalLayout; N],
    /// The message's frame with a zero payload: `encode` fills a copy.
    empty: CanFrame,
}

impl<const N: usize> MessageCodec<N> {
    /// Resolves `names` in message `message` of `bus`.
    pub fn new(
        bus: &BusDefinition,
        message: &str,
        names: [&str; N],
    ) -> Result<Self, BusDefinitionError> {
        let layout = bus.message(message)?.clone();
        let mut signals = Vec::with_capacity(N);
        for name in names {
            signals.push(layout.signal(name)?);
        }
        let signals: [SignalLayout; N] = signals
            .try_into()
            .map_err(|_| BusDefinitionError::MissingMessage(message.to_owned()))?;
        let zeros = [0_u8; crate::frame::FD_MAX_LEN];
        let payload = zeros.get(..layout.len).unwrap_or(&zeros);
        let empty = if layout.fd {
            CanFrame::fd(layout.id, false, layout.bit_rate_switch, payload)
        } else {
            CanFrame::classic(layout.id, false, payload)
        }
        .map_err(|e| BusDefinitionError::Message {
            message: message.to_owned(),
            reason: e.to_string(),
        })?;
        Ok(Self {
            layout,
            signals,
            empty,
        })
    }

    /// The signals, in the codec's order.
    pub fn signals(&self) -> &[SignalLayout; N] {
        &self.signals
    }

    /// A frame carrying `values` (physical, in the codec's order), E2E header zero.
    pub fn encode(&self, values: &[f64; N]) -> CanFrame {
        let mut frame = self.empty;
        for (s, &v) in self.signals.iter().zip(values) {
            s.encode(frame.data_mut(), v);
        }
        frame
    }

    /// The physical values of `frame`, checked against the DBC.
    pub fn decode(&self, frame: &CanFrame) -> Result<[f64; N], DecodeError> {
        let l = &self.layout;
        if frame.id() != l.id || frame.is_extended() {
            return Err(DecodeError::WrongId {
                expected: l.id,
                found: frame.id(),
            });
        }
        if frame.len() != l.len || frame.is_fd() != l.fd {
            return Err(DecodeError::WrongLayout {
                id: l.id,
                expected: l.len,
                found: frame.len(),
                kind: if frame.is_fd() { "FD" } else { "classic" },
            });
        }
        let mut values = [0.0; N];
        for (i, (s, v)) in self.signals.iter().zip(values.iter_mut()).enumerate() {
            *v = s.decode(frame.data());
            if !s.in_range(*v) {
                return Err(DecodeError::OutOfRange {
                    id: l.id,
                    signal: i,
                });
            }
        }
        Ok(values)
    }
}

fn flag(v: f64) -> bool {
    v != 0.0
}

fn bit(b: bool) -> f64 {
    f64::from(u8::from(b))
}

/// `TCU_ActuatorCmd`: the motor voltages for one control tick.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ActuatorCmd {
    /// 0: the ECU drives its motors to the safe state.
    pub enable: bool,
    /// Ask the powertrain to cut drive torque.
    pub torque_cut: bool,
    /// `ControllerKind as u8` (1 PID, 2 MPC).
    pub controller_kind: u8,
    /// Gear the supervisor heads for (0 none).
    pub target_gear: u8,
    /// Plant tick answered (low 32 bits).
    pub tick: u32,
    /// Motor voltages `[clutch, select, shift]`, V.
    pub voltage_v: [f64; ACTUATORS],
}

/// `TCU_ShiftInfo`: the supervisor's phase and references, and the compute time.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ShiftInfo {
    /// `ShiftPhase as u8`.
    pub phase: u8,
    /// Plant tick answered (low 32 bits).
    pub tick: u32,
    /// Reference positions, m.
    pub reference_m: [f64; ACTUATORS],
    /// The controller's compute time, ns (saturated at u32::MAX).
    pub compute_ns: u32,
    /// Engine speed request, rad/s (0 = none).
    pub engine_speed_request_rad_s: f64,
}

/// `TCU_Alive`: the controller process is attached.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TcuAlive {
    /// `ControllerKind as u8`.
    pub controller_kind: u8,
    /// Process id of the controller.
    pub controller_pid: u32,
}

/// Why the actuator ECU holds its motors at 0 V on its own (`EcuSafeReason`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SafeReason {
    /// Not in the safe state.
    #[default]
    None = 0,
    /// No valid command within the command timeout.
    CommandTimeout = 1,
    /// Too many E2E failures in a row.
    E2eFailures = 2,
    /// The TCU asked for it (`Enable` = 0).
    CommandDisabled = 3,
    /// Commands out of their range.
    BadCommand = 4,
}

impl SafeReason {
    fn from_code(v: f64) -> Self {
        match v as u8 {
            1 => Self::CommandTimeout,
            2 => Self::E2eFailures,
            3 => Self::CommandDisabled,
            4 => Self::BadCommand,
            _ => Self::None,
        }
    }
}

/// `ACT_Status`: positions, motor speeds, the ECU's state and the plant's.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ActuatorStatus {
    /// Why the ECU is in its safe state ([`SafeReason::None`]: it is not).
    pub safe_reason: SafeReason,
    /// Plant tick of these values (low 32 bits).
    pub tick: u32,
    /// Actuator positions, m.
    pub position_m: [f64; ACTUATORS],
    /// Motor speeds, rad/s.
    pub motor_speed_rad_s: [f64; ACTUATORS],
    /// The plant's fault flags.
    pub plant_faults: u32,
    /// Engaged gear (0 neutral).
    pub engaged_gear: i8,
}

/// `ACT_Current`: the motor currents and the supply voltage the ECU measures.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ActuatorCurrent {
    /// Plant tick of these values (low 32 bits).
    pub tick: u32,
    /// Armature currents, A.
    pub motor_current_a: [f64; ACTUATORS],
    /// The H-bridges' supply voltage, V.
    pub supply_voltage_v: f64,
}

/// `VEH_Driveline`: shaft and vehicle speeds, pedals.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Driveline {
    /// Plant tick of these values (low 32 bits).
    pub tick: u32,
    /// Engine side of the clutch, rad/s.
    pub engine_speed_rad_s: f64,
    /// Input shaft, rad/s.
    pub input_shaft_speed_rad_s: f64,
    /// Output shaft, rad/s.
    pub output_shaft_speed_rad_s: f64,
    /// Vehicle speed, m/s.
    pub vehicle_speed_mps: f64,
    /// Accelerator pedal, 0..=1.
    pub accel_pedal: f64,
    /// Brake pedal, 0..=1.
    pub brake_pedal: f64,
}

/// Every message codec of the bus, resolved from one DBC.
#[derive(Clone, Debug)]
pub struct BusCodec {
    /// `TCU_ActuatorCmd`.
    pub command: MessageCodec<8>,
    /// `TCU_ShiftInfo`.
    pub shift_info: MessageCodec<7>,
    /// `TCU_Alive`.
    pub alive: MessageCodec<2>,
    /// `ACT_Status`.
    pub status: MessageCodec<11>,
    /// `ACT_Current`.
    pub current: MessageCodec<5>,
    /// `VEH_Driveline`.
    pub driveline: MessageCodec<7>,
}

impl BusCodec {
    /// Resolves every codec in `bus`.
    pub fn new(bus: &BusDefinition) -> Result<Self, BusDefinitionError> {
        Ok(Self {
            command: MessageCodec::new(
                bus,
                "TCU_ActuatorCmd",
                [
                    "Enable",
                    "TorqueCutRequest",
                    "ControllerKind",
                    "TargetGear",
                    "Tick",
                    "VoltageClutch",
                    "VoltageSelect",
                    "VoltageShift",
                ],
            )?,
            shift_info: MessageCodec::new(
                bus,
                "TCU_ShiftInfo",
                [
                    "ShiftPhase",
                    "Tick",
                    "ReferenceClutch",
                    "ReferenceSelect",
                    "ReferenceShift",
                    "ComputeTime",
                    "EngineSpeedRequest",
                ],
            )?,
            alive: MessageCodec::new(bus, "TCU_Alive", ["ControllerKind", "ControllerPid"])?,
            status: MessageCodec::new(
                bus,
                "ACT_Status",
                [
                    "EcuSafeState",
                    "EcuSafeReason",
                    "Tick",
                    "PositionClutch",
                    "PositionSelect",
                    "PositionShift",
                    "MotorSpeedClutch",
                    "MotorSpeedSelect",
                    "MotorSpeedShift",
                    "PlantFaults",
                    "EngagedGear",
                ],
            )?,
            current: MessageCodec::new(
                bus,
                "ACT_Current",
                [
                    "Tick",
                    "MotorCurrentClutch",
                    "MotorCurrentSelect",
                    "MotorCurrentShift",
                    "SupplyVoltage",
                ],
            )?,
            driveline: MessageCodec::new(
                bus,
                "VEH_Driveline",
                [
                    "Tick",
                    "EngineSpeed",
                    "InputShaftSpeed",
                    "OutputShaftSpeed",
                    "VehicleSpeed",
                    "AccelPedal",
                    "BrakePedal",
                ],
            )?,
        })
    }

    /// The shipped bus's codecs.
    pub fn embedded() -> Result<Self, BusDefinitionError> {
        Self::new(&BusDefinition::embedded()?)
    }

    /// Encodes a command.
    pub fn encode_command(&self, c: &ActuatorCmd) -> CanFrame {
        let [v0, v1, v2] = c.voltage_v;
        self.command.encode(&[
            bit(c.enable),
            bit(c.torque_cut),
            f64::from(c.controller_kind),
            f64::from(c.target_gear),
            f64::from(c.tick),
            v0,
            v1,
            v2,
        ])
    }

    /// Decodes a command.
    pub fn decode_command(&self, f: &CanFrame) -> Result<ActuatorCmd, DecodeError> {
        let [enable, cut, kind, gear, tick, v0, v1, v2] = self.command.decode(f)?;
        Ok(ActuatorCmd {
            enable: flag(enable),
            torque_cut: flag(cut),
            controller_kind: kind as u8,
            target_gear: gear as u8,
            tick: tick as u32,
            voltage_v: [v0, v1, v2],
        })
    }

    /// Encodes the shift information.
    pub fn encode_shift_info(&self, s: &ShiftInfo) -> CanFrame {
        let [r0, r1, r2] = s.reference_m;
        self.shift_info.encode(&[
            f64::from(s.phase),
            f64::from(s.tick),
            r0,
            r1,
            r2,
            f64::from(s.compute_ns),
            s.engine_speed_request_rad_s,
        ])
    }

    /// Decodes the shift information.
    pub fn decode_shift_info(&self, f: &CanFrame) -> Result<ShiftInfo, DecodeError> {
        let [phase, tick, r0, r1, r2, compute, speed_request] = self.shift_info.decode(f)?;
        Ok(ShiftInfo {
            phase: phase as u8,
            tick: tick as u32,
            reference_m: [r0, r1, r2],
            compute_ns: compute as u32,
            engine_speed_request_rad_s: speed_request,
        })
    }

    /// Encodes the TCU's sign of life.
    pub fn encode_alive(&self, a: &TcuAlive) -> CanFrame {
        self.alive
            .encode(&[f64::from(a.controller_kind), f64::from(a.controller_pid)])
    }

    /// Decodes the TCU's sign of life.
    pub fn decode_alive(&self, f: &CanFrame) -> Result<TcuAlive, DecodeError> {
        let [kind, pid] = self.alive.decode(f)?;
        Ok(TcuAlive {
            controller_kind: kind as u8,
            controller_pid: pid as u32,
        })
    }

    /// Encodes the actuator status.
    pub fn encode_status(&self, s: &ActuatorStatus) -> CanFrame {
        let [p0, p1, p2] = s.position_m;
        let [w0, w1, w2] = s.motor_speed_rad_s;
        self.status.encode(&[
            bit(s.safe_reason != SafeReason::None),
            f64::from(s.safe_reason as u8),
            f64::from(s.tick),
            p0,
            p1,
            p2,
            w0,
            w1,
            w2,
            f64::from(s.plant_faults),
            f64::from(s.engaged_gear),
        ])
    }

    /// Decodes the actuator status.
    pub fn decode_status(&self, f: &CanFrame) -> Result<ActuatorStatus, DecodeError> {
        let [safe, reason, tick, p0, p1, p2, w0, w1, w2, faults, gear] = self.status.decode(f)?;
        let safe_reason = if flag(safe) {
            match SafeReason::from_code(reason) {
                // Safe with no reason given: still safe.
                SafeReason::None => SafeReason::CommandDisabled,
                r => r,
            }
        } else {
            SafeReason::None
        };
        Ok(ActuatorStatus {
            safe_reason,
            tick: tick as u32,
            position_m: [p0, p1, p2],
            motor_speed_rad_s: [w0, w1, w2],
            plant_faults: faults as u32,
            engaged_gear: gear as i8,
        })
    }

    /// Encodes the motor currents.
    pub fn encode_current(&self, c: &ActuatorCurrent) -> CanFrame {
        let [i0, i1, i2] = c.motor_current_a;
        self.current
            .encode(&[f64::from(c.tick), i0, i1, i2, c.supply_voltage_v])
    }

    /// Decodes the motor currents.
    pub fn decode_current(&self, f: &CanFrame) -> Result<ActuatorCurrent, DecodeError> {
        let [tick, i0, i1, i2, supply] = self.current.decode(f)?;
        Ok(ActuatorCurrent {
            tick: tick as u32,
            motor_current_a: [i0, i1, i2],
            supply_voltage_v: supply,
        })
    }

    /// Encodes the driveline speeds and pedals.
    pub fn encode_driveline(&self, d: &Driveline) -> CanFrame {
        self.driveline.encode(&[
            f64::from(d.tick),
            d.engine_speed_rad_s,
            d.input_shaft_speed_rad_s,
            d.output_shaft_speed_rad_s,
            d.vehicle_speed_mps,
            d.accel_pedal,
            d.brake_pedal,
        ])
    }

    /// Decodes the driveline speeds and pedals.
    pub fn decode_driveline(&self, f: &CanFrame) -> Result<Driveline, DecodeError> {
        let [tick, engine, input, output, vehicle, accel, brake] = self.driveline.decode(f)?;
        Ok(Driveline {
            tick: tick as u32,
            engine_speed_rad_s: engine,
            input_shaft_speed_rad_s: input,
            output_shaft_speed_rad_s: output,
            vehicle_speed_mps: vehicle,
            accel_pedal: accel,
            brake_pedal: brake,
        })
    }

    /// Every message layout the codecs use.
    pub fn layouts(&self) -> [&MessageLayout; 6] {
        [
            &self.command.layout,
            &self.shift_info.layout,
            &self.alive.layout,
            &self.status.layout,
            &self.current.layout,
            &self.driveline.layout,
        ]
    }

    /// Every signal the codecs use, by message: `(message, signals)`.
    pub fn signal_names(&self) -> Vec<(&str, Vec<&str>)> {
        fn names<const N: usize>(c: &MessageCodec<N>) -> (&str, Vec<&str>) {
            (
                c.layout.name.as_str(),
                c.signals().iter().map(|s| s.name.as_str()).collect(),
            )
        }
        vec![
            names(&self.command),
            names(&self.shift_info),
            names(&self.alive),
            names(&self.status),
            names(&self.current),
            names(&self.driveline),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn codec() -> BusCodec {
        BusCodec::embedded().expect("codec")
    }

    /// The codecs use every signal of the DBC except the E2E header (which the E2E
    /// protection writes), and nothing else: the two cannot drift apart silently.
    #[test]
    fn every_dbc_signal_has_a_codec_and_every_codec_signal_is_in_the_dbc() {
        let bus = BusDefinition::embedded().unwrap();
        let c = codec();
        let used = c.signal_names();
        assert_eq!(used.len(), bus.messages.len());
        for m in &bus.messages {
            let (_, names) = used
                .iter()
                .find(|(n, _)| *n == m.name)
                .expect("message used");
            for s in &m.signals {
                let header = s.name == "E2E_CRC" || s.name == "E2E_Counter";
                assert_eq!(
                    names.contains(&s.name.as_str()),
                    !header,
                    "{}.{}",
                    m.name,
                    s.name
                );
            }
        }
    }

    #[test]
    fn values_cross_the_bus_bit_exact() {
        let c = codec();
        let cmd = ActuatorCmd {
            enable: true,
            torque_cut: true,
            controller_kind: 2,
            target_gear: 5,
            tick: u32::MAX,
            voltage_v: [-23.999_999_999_9, 1e-300, 0.1 + 0.2],
        };
        let back = c.decode_command(&c.encode_command(&cmd)).unwrap();
        assert_eq!(back, cmd);
        for (a, b) in back.voltage_v.iter().zip(cmd.voltage_v) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
        let status = ActuatorStatus {
            safe_reason: SafeReason::E2eFailures,
            tick: 7,
            position_m: [0.0123, -0.004, 0.0095],
            motor_speed_rad_s: [300.0, -1.5, 0.0],
            plant_faults: 1 << 17 | 3,
            engaged_gear: 4,
        };
        assert_eq!(c.decode_status(&c.encode_status(&status)).unwrap(), status);
        let info = ShiftInfo {
            phase: 4,
            tick: 9,
            reference_m: [0.01, 0.0, -0.0095],
            compute_ns: 123_456,
            engine_speed_request_rad_s: 221.5,
        };
        assert_eq!(
            c.decode_shift_info(&c.encode_shift_info(&info)).unwrap(),
            info
        );
        let cur = ActuatorCurrent {
            tick: 3,
            motor_current_a: [12.5, -0.25, 0.0],
            supply_voltage_v: 23.75,
        };
        assert_eq!(c.decode_current(&c.encode_current(&cur)).unwrap(), cur);
        let d = Driveline {
            tick: 11,
            engine_speed_rad_s: 210.0,
            input_shaft_speed_rad_s: 205.5,
            output_shaft_speed_rad_s: 60.1,
            vehicle_speed_mps: 5.0,
            accel_pedal: 0.3,
            brake_pedal: 0.0,
        };
        assert_eq!(c.decode_driveline(&c.encode_driveline(&d)).unwrap(), d);
        let a = TcuAlive {
            controller_kind: 1,
            controller_pid: 4_000_000,
        };
        assert_eq!(c.decode_alive(&c.encode_alive(&a)).unwrap(), a);
    }

    #[test]
    fn the_signals_sit_where_the_dbc_says() {
        let c = codec();
        let f = c.encode_command(&ActuatorCmd {
            enable: true,
            tick: 0x0102_0304,
            voltage_v: [1.0, 0.0, 0.0],
            ..ActuatorCmd::default()
        });
        assert_eq!((f.id(), f.len(), f.is_fd()), (0x100, 32, true));
        assert_eq!(f.data()[3], 0b0000_0001, "Enable is bit 24");
        assert_eq!(
            &f.data()[4..8],
            &[4, 3, 2, 1],
            "Tick is little-endian at byte 4"
        );
        assert_eq!(
            &f.data()[8..16],
            &1.0_f64.to_le_bytes(),
            "VoltageClutch at byte 8"
        );
        assert_eq!(&f.data()[..3], &[0, 0, 0], "E2E header left to the sender");
    }

    #[test]
    fn out_of_range_and_foreign_frames_are_rejected() {
        let c = codec();
        for bad in [24.5, -30.0, f64::NAN, f64::INFINITY] {
            let f = c.encode_command(&ActuatorCmd {
                voltage_v: [0.0, bad, 0.0],
                ..ActuatorCmd::default()
            });
            assert!(
                matches!(
                    c.decode_command(&f),
                    Err(DecodeError::OutOfRange { signal: 6, .. })
                ),
                "{bad}"
            );
        }
        let status = c.encode_status(&ActuatorStatus::default());
        assert!(matches!(
            c.decode_command(&status),
            Err(DecodeError::WrongId { .. })
        ));
        let short = CanFrame::fd(0x100, false, true, &[0; 24]).unwrap();
        assert!(matches!(
            c.decode_command(&short),
            Err(DecodeError::WrongLayout { .. })
        ));
        let classic = CanFrame::classic(0x110, false, &[0; 8]).unwrap();
        assert!(matches!(
            c.decode_alive(&classic),
            Err(DecodeError::WrongLayout { .. })
        ));
    }
}
