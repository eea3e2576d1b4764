//! Zero-copy message types shared by the plant (`plant-rt`) and the controller (`ctrl-rt`).
//!
//! A transmission control unit (TCU) sees the AMT through sensors: three actuator positions,
//! motor speeds and currents, shaft speeds, vehicle speed, pedal and the engaged gear. The
//! plant publishes those as [`Sensors`]; the controller answers with three motor voltages.
//! Every payload is `#[repr(C)]`, `Copy` and pointer-free so it can live in shared memory.
//!
//! Units are SI throughout (m, rad/s, A, V, s); timestamps are ns on `CLOCK_MONOTONIC`,
//! which is system-wide, so the two processes can subtract each other's stamps.
//!
//! Messages of the two-process runtime (iceoryx2 publish-subscribe, one service each):
//! - [`PlantState`] plant → controller, once per plant tick;
//! - [`ActuatorCommand`] controller → plant, answering one state;
//! - [`RunControl`] plant → controller: running / finished, so the controller exits cleanly;
//! - [`Heartbeat`] controller → plant: the controller is attached (start-up handshake).
//!
//! Each payload carries [`SCHEMA_VERSION`]; its iceoryx2 type name includes the version too,
//! so a process built from an incompatible schema cannot even open the service.

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;

#[cfg(feature = "iceoryx2")]
pub mod layout;

/// Index of the clutch actuator in per-actuator arrays.
pub const CLUTCH: usize = 0;
/// Index of the synchro-select actuator in per-actuator arrays.
pub const SELECT: usize = 1;
/// Index of the synchro-shift actuator in per-actuator arrays.
pub const SHIFT: usize = 2;
/// Number of actuators.
pub const ACTUATORS: usize = 3;
/// Actuator names in index order, for reports.
pub const ACTUATOR_NAMES: [&str; ACTUATORS] = ["clutch", "select", "shift"];

/// Where the gear-shift sequencer is: the wire code of [`ActuatorCommand::phase`] (the
/// discriminant), carried into the plant's trajectory log, and the one type every crate uses
/// for a shift phase (the TCU's sequencer, the plant's shift-quality measurement, the
/// time-optimal bounds, the reports). Serialized by its snake_case [`ShiftPhase::name`].
#[repr(u8)]
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    serde::Serialize,
    serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum ShiftPhase {
    /// No shift running: the clutch is held engaged, the gear held in.
    #[default]
    Idle = 0,
    /// Opening the clutch (torque cut requested from here on).
    ClutchDisengage = 1,
    /// Shift sleeve of the old gear back to neutral.
    ShiftOut = 2,
    /// Selector finger to the new gear's gate.
    Select = 3,
    /// Shift sleeve towards the new gear: synchronize, then engage the dog teeth.
    ShiftIn = 4,
    /// Closing the clutch.
    ClutchEngage = 5,
    /// A phase timed out or the sensors were invalid: safe state held (clutch open, shift
    /// sleeve to neutral, selector held) until the abort is cleared.
    Aborted = 6,
}

/// The five moving phases of a shift, in order.
pub const SHIFT_SEQUENCE: [ShiftPhase; 5] = [
    ShiftPhase::ClutchDisengage,
    ShiftPhase::ShiftOut,
    ShiftPhase::Select,
    ShiftPhase::ShiftIn,
    ShiftPhase::ClutchEngage,
];

impl ShiftPhase {
    /// Every phase, in code order.
    ///
    /// cbindgen:ignore
    pub const ALL: [ShiftPhase; 7] = [
        ShiftPhase::Idle,
        ShiftPhase::ClutchDisengage,
        ShiftPhase::ShiftOut,
        ShiftPhase::Select,
        ShiftPhase::ShiftIn,
        ShiftPhase::ClutchEngage,
        ShiftPhase::Aborted,
    ];

    /// snake_case name for reports ("clutch_disengage", "shift_out", ...); the same as its
    /// serialized form.
    pub fn name(self) -> &'static str {
        match self {
            ShiftPhase::Idle => "idle",
            ShiftPhase::ClutchDisengage => "clutch_disengage",
            ShiftPhase::ShiftOut => "shift_out",
            ShiftPhase::Select => "select",
            ShiftPhase::ShiftIn => "shift_in",
            ShiftPhase::ClutchEngage => "clutch_engage",
            ShiftPhase::Aborted => "aborted",
        }
    }

    /// The wire code ([`ActuatorCommand::phase`]).
    pub fn code(self) -> u8 {
        self as u8
    }

    /// The phase with this wire code, if any.
    pub fn from_code(code: u8) -> Option<Self> {
        Self::ALL.get(usize::from(code)).copied()
    }

    /// Index of the actuator that moves in this phase ([`CLUTCH`], [`SELECT`], [`SHIFT`]);
    /// `None` for `Idle` and `Aborted`.
    pub fn primary_actuator(self) -> Option<usize> {
        match self {
            ShiftPhase::ClutchDisengage | ShiftPhase::ClutchEngage => Some(CLUTCH),
            ShiftPhase::ShiftOut | ShiftPhase::ShiftIn => Some(SHIFT),
            ShiftPhase::Select => Some(SELECT),
            ShiftPhase::Idle | ShiftPhase::Aborted => None,
        }
    }

    /// Position of this phase in [`SHIFT_SEQUENCE`]; `None` for `Idle` and `Aborted`.
    pub fn sequence_index(self) -> Option<usize> {
        SHIFT_SEQUENCE.iter().position(|&p| p == self)
    }

    /// True for the five moving phases.
    pub fn is_shifting(self) -> bool {
        self.sequence_index().is_some()
    }
}

impl TryFrom<u8> for ShiftPhase {
    type Error = UnknownPhaseCode;

    fn try_from(code: u8) -> Result<Self, Self::Error> {
        Self::from_code(code).ok_or(UnknownPhaseCode(code))
    }
}

impl core::fmt::Display for ShiftPhase {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.pad(self.name())
    }
}

/// A phase code that is not one of [`ShiftPhase::ALL`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("unknown shift phase code {0} (expected 0..=6)")]
pub struct UnknownPhaseCode(pub u8);

/// Version of the message layouts below; bump on any change of a payload.
pub const SCHEMA_VERSION: u32 = 3;

// `Sensors::fault_flags` bits 0..=15 are the plant model's own faults (`plant_rt::FAULT_*`);
// bits 16.. are set by the runtime (plant process).

/// `Sensors::fault_flags`: the plant is in its safe state (zero motor voltage) because the
/// controller missed too many deadlines or went silent.
pub const FAULT_SAFE_STATE: u32 = 1 << 16;
/// `Sensors::fault_flags`: the plant applied the previous command again this tick (the answer
/// to the last state was late: zero-order hold).
pub const FAULT_COMMAND_HELD: u32 = 1 << 17;
/// `Sensors::fault_flags`: the command watchdog expired (no command for the configured time).
pub const FAULT_WATCHDOG: u32 = 1 << 18;

/// What the TCU measures on the AMT, once per tick.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "iceoryx2", type_name("amt_hil::Sensors::v3"))]
pub struct Sensors {
    /// Actuator positions `[clutch, select, shift]`, m (linear travel after the mechanism).
    pub position_m: [f64; ACTUATORS],
    /// Actuator motor speeds `[clutch, select, shift]`, rad/s (before the mechanism).
    pub motor_speed_rad_s: [f64; ACTUATORS],
    /// Actuator motor armature currents `[clutch, select, shift]`, A.
    pub motor_current_a: [f64; ACTUATORS],
    /// Clutch input side speed (engine + e-motor, `w_c`), rad/s.
    pub engine_speed_rad_s: f64,
    /// Clutch output side / countershaft speed (`w_ics`), rad/s.
    pub input_shaft_speed_rad_s: f64,
    /// Gearbox output shaft speed (`w_os`), rad/s.
    pub output_shaft_speed_rad_s: f64,
    /// Vehicle longitudinal speed, m/s.
    pub vehicle_speed_mps: f64,
    /// Driver accelerator pedal, 0..=1.
    pub accel_pedal: f64,
    /// Driver brake pedal, 0..=1.
    pub brake_pedal: f64,
    /// Gear whose dog teeth are engaged: 0 = neutral, 1..=5 forward gears.
    pub engaged_gear: i32,
    /// Plant fault flags (bit set, see the `FAULT_*` constants).
    pub fault_flags: u32,
    /// The actuators' supply (bus) voltage as the TCU's ADC reads it, V: what the motors'
    /// H-bridges switch (a command is a duty cycle of the nominal supply).
    pub supply_voltage_v: f64,
}

/// The plant's state after tick `tick`, as published to the controller.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "iceoryx2", type_name("amt_hil::PlantState::v3"))]
pub struct PlantState {
    /// [`SCHEMA_VERSION`] of the sender.
    pub schema_version: u32,
    /// 1 when the plant expects an answer to this state (every controller-divisor-th tick),
    /// 0 otherwise.
    pub command_due: u8,
    /// 1 when this state is a re-send of one already published (lock-step start-up, so a
    /// controller that attached late still gets it); the controller must not step twice.
    pub resend: u8,
    /// Explicit padding (always 0), keeps the layout free of implicit holes.
    pub reserved: [u8; 2],
    /// Plant tick number (0 = initial state).
    pub tick: u64,
    /// Simulated time of this state, s.
    pub sim_time_s: f64,
    /// Plant step, s (the controller uses the same bits as the plant: determinism).
    pub plant_dt_s: f64,
    /// Control step, s (plant step × controller divisor).
    pub control_dt_s: f64,
    /// Driver's target speed at `sim_time_s`, m/s (logged by the plant; TCUs do not see it).
    pub target_speed_mps: f64,
    /// When the plant handed the sample to iceoryx2, ns on `CLOCK_MONOTONIC`.
    pub publish_ns: u64,
    /// What the TCU measures.
    pub sensors: Sensors,
}

/// The controller's answer to one [`PlantState`].
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "iceoryx2", type_name("amt_hil::ActuatorCommand::v3"))]
pub struct ActuatorCommand {
    /// [`SCHEMA_VERSION`] of the sender.
    pub schema_version: u32,
    /// Which controller computed it (the `CONTROLLER_KIND_*` constants: 1 = PID, 2 = MPC,
    /// 3 = an outside controller).
    pub controller_kind: u8,
    /// 1 = ask the powertrain to cut drive torque (shift in progress), 0 = normal.
    pub torque_cut: u8,
    /// Shift phase code ([`ShiftPhase::code`]), for the plant's log and shift-quality
    /// measurement.
    pub phase: u8,
    /// Explicit padding (always 0).
    pub reserved: u8,
    /// The plant tick whose state this answers.
    pub answers_tick: u64,
    /// Commands published by this controller process so far (starts at 1; restarts at 1 when
    /// a new controller process attaches).
    pub sequence: u64,
    /// Motor voltages `[clutch, select, shift]`, V.
    pub voltage_v: [f64; ACTUATORS],
    /// Reference positions from the supervisory layer, m (for the plant's log).
    pub reference_m: [f64; ACTUATORS],
    /// Gear the supervisor is heading for (0 = none).
    pub target_gear: i32,
    /// Process id of the controller (tells a restarted controller from the old one; the
    /// plant checks it with `kill(pid, 0)`, so only a pid of the plant's PID namespace
    /// works: a controller elsewhere sends 0 and is judged by its heartbeat).
    pub controller_pid: u32,
    /// The answered state's `publish_ns`, echoed (so the plant can time late answers too).
    pub state_publish_ns: u64,
    /// When the controller got the state, ns on `CLOCK_MONOTONIC`.
    pub state_received_ns: u64,
    /// Controller compute time for this answer (supervisor + actuator controller), ns.
    pub compute_ns: u64,
    /// When the controller handed the command to iceoryx2, ns on `CLOCK_MONOTONIC`.
    pub publish_ns: u64,
    /// Speed the TCU asks the powertrain to hold on the clutch input side during a shift
    /// (ctrl-rt: from shift-out until the clutch has locked), rad/s; 0 = no request
    /// (torque control). Anything
    /// else that is not a finite positive speed is rejected and counted by the plant.
    pub engine_speed_request_rad_s: f64,
}

/// `controller_kind` of [`ActuatorCommand`] and [`Heartbeat`]: the project's cascaded PID.
pub const CONTROLLER_KIND_PID: u8 = 1;
/// `controller_kind`: the project's MPC.
pub const CONTROLLER_KIND_MPC: u8 = 2;
/// `controller_kind`: a controller this project did not write (an outside client of a
/// served plant, `amt-hil serve`); the plant records the value it gets either way.
pub const CONTROLLER_KIND_EXTERNAL: u8 = 3;

/// `RunControl::run_state`: the plant is waiting for a controller.
pub const RUN_STARTING: u32 = 0;
/// `RunControl::run_state`: ticks are running.
pub const RUN_RUNNING: u32 = 1;
/// `RunControl::run_state`: the scenario ended normally; controllers should exit.
pub const RUN_FINISHED: u32 = 2;
/// `RunControl::run_state`: the plant stopped early (signal, fault); controllers should exit.
pub const RUN_ABORTED: u32 = 3;

/// The plant's run state, published on change and periodically.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "iceoryx2", type_name("amt_hil::RunControl::v3"))]
pub struct RunControl {
    /// [`SCHEMA_VERSION`] of the sender.
    pub schema_version: u32,
    /// One of the `RUN_*` constants.
    pub run_state: u32,
    /// Last tick published.
    pub tick: u64,
    /// Ticks the scenario will run in total.
    pub ticks_total: u64,
    /// When published, ns on `CLOCK_MONOTONIC`.
    pub publish_ns: u64,
    /// Process id of the plant.
    pub plant_pid: u32,
    /// Explicit padding (always 0).
    pub reserved: u32,
}

/// The controller's sign of life, published at start-up and while it waits for states.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "iceoryx2", type_name("amt_hil::Heartbeat::v3"))]
pub struct Heartbeat {
    /// [`SCHEMA_VERSION`] of the sender.
    pub schema_version: u32,
    /// Process id of the controller, for the plant's liveness check (`kill(pid, 0)`, same
    /// PID namespace; 0 = none: the heartbeat's silence decides, see docs/interface.md).
    pub controller_pid: u32,
    /// Heartbeats sent by this process so far.
    pub sequence: u64,
    /// When published, ns on `CLOCK_MONOTONIC`.
    pub publish_ns: u64,
    /// Which controller it runs (the `CONTROLLER_KIND_*` constants: 1 = PID, 2 = MPC,
    /// 3 = an outside controller).
    pub controller_kind: u8,
    /// Explicit padding (always 0).
    pub reserved: [u8; 7],
}

/// A peer process speaks another message schema than this one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error(
    "{peer} speaks message schema v{theirs}, this process v{SCHEMA_VERSION}: build both \
     from the same version"
)]
pub struct SchemaMismatch {
    /// Which process sent the message (`plant-rt`, `ctrl-rt`, or "the controller" when the
    /// plant cannot know which one it is).
    pub peer: &'static str,
    /// The schema version it carried.
    pub theirs: u32,
}

/// Checks the schema version of the first message from `peer` (the attach handshake: the
/// controller's heartbeat, the plant's run control).
pub fn check_schema(peer: &'static str, theirs: u32) -> Result<(), SchemaMismatch> {
    if theirs == SCHEMA_VERSION {
        Ok(())
    } else {
        Err(SchemaMismatch { peer, theirs })
    }
}

/// Longest run prefix accepted (keeps service names well inside iceoryx2's limits).
pub const MAX_RUN_PREFIX_LEN: usize = 48;

/// The iceoryx2 service names of one run. Every name starts with `amt-hil/<prefix>/`, so
/// parallel runs (and parallel tests) with different prefixes never share a service.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ServiceNames {
    /// Publish-subscribe of [`PlantState`].
    pub state: String,
    /// Publish-subscribe of [`ActuatorCommand`].
    pub command: String,
    /// Publish-subscribe of [`RunControl`].
    pub control: String,
    /// Publish-subscribe of [`Heartbeat`].
    pub heartbeat: String,
    /// Event: a new state was published (wakes a blocking controller).
    pub state_event: String,
    /// Event: a new command was published (wakes a blocking plant).
    pub command_event: String,
}

/// A run prefix that cannot be used in service names.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("run prefix {prefix:?}: must be 1..={MAX_RUN_PREFIX_LEN} characters of A-Z a-z 0-9 _ - .")]
pub struct RunPrefixError {
    /// The rejected prefix.
    pub prefix: String,
}

impl ServiceNames {
    /// Names for the run `prefix` (1..=48 characters of `[A-Za-z0-9_.-]`).
    pub fn new(prefix: &str) -> Result<Self, RunPrefixError> {
        let valid = !prefix.is_empty()
            && prefix.len() <= MAX_RUN_PREFIX_LEN
            && prefix
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'_' | b'-' | b'.'));
        if !valid {
            return Err(RunPrefixError {
                prefix: prefix.to_owned(),
            });
        }
        let name = |leaf: &str| format!("amt-hil/{prefix}/{leaf}");
        Ok(Self {
            state: name("state"),
            command: name("command"),
            control: name("control"),
            heartbeat: name("heartbeat"),
            state_event: name("state-event"),
            command_event: name("command-event"),
        })
    }
}

/// A prefix unique to this process and moment: `run-<pid>-<ns since boot>`.
pub fn unique_run_prefix() -> String {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is valid for writes.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    format!("run-{}-{}{:09}", std::process::id(), ts.tv_sec, ts.tv_nsec)
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{align_of, offset_of, size_of};

    #[test]
    fn sensors_layout_is_fixed() {
        assert_eq!(size_of::<Sensors>(), 136);
        assert_eq!(align_of::<Sensors>(), 8);
        assert_eq!(offset_of!(Sensors, position_m), 0);
        assert_eq!(offset_of!(Sensors, motor_speed_rad_s), 24);
        assert_eq!(offset_of!(Sensors, motor_current_a), 48);
        assert_eq!(offset_of!(Sensors, engine_speed_rad_s), 72);
        assert_eq!(offset_of!(Sensors, brake_pedal), 112);
        assert_eq!(offset_of!(Sensors, engaged_gear), 120);
        assert_eq!(offset_of!(Sensors, fault_flags), 124);
        assert_eq!(offset_of!(Sensors, supply_voltage_v), 128);
    }

    #[test]
    fn plant_state_layout_is_fixed() {
        assert_eq!(size_of::<PlantState>(), 56 + 136);
        assert_eq!(offset_of!(PlantState, schema_version), 0);
        assert_eq!(offset_of!(PlantState, command_due), 4);
        assert_eq!(offset_of!(PlantState, resend), 5);
        assert_eq!(offset_of!(PlantState, tick), 8);
        assert_eq!(offset_of!(PlantState, sim_time_s), 16);
        assert_eq!(offset_of!(PlantState, publish_ns), 48);
        assert_eq!(offset_of!(PlantState, sensors), 56);
    }

    #[test]
    fn command_layout_is_fixed() {
        assert_eq!(size_of::<ActuatorCommand>(), 120);
        assert_eq!(offset_of!(ActuatorCommand, controller_kind), 4);
        assert_eq!(offset_of!(ActuatorCommand, torque_cut), 5);
        assert_eq!(offset_of!(ActuatorCommand, phase), 6);
        assert_eq!(offset_of!(ActuatorCommand, answers_tick), 8);
        assert_eq!(offset_of!(ActuatorCommand, sequence), 16);
        assert_eq!(offset_of!(ActuatorCommand, voltage_v), 24);
        assert_eq!(offset_of!(ActuatorCommand, reference_m), 48);
        assert_eq!(offset_of!(ActuatorCommand, target_gear), 72);
        assert_eq!(offset_of!(ActuatorCommand, controller_pid), 76);
        assert_eq!(offset_of!(ActuatorCommand, state_publish_ns), 80);
        assert_eq!(offset_of!(ActuatorCommand, state_received_ns), 88);
        assert_eq!(offset_of!(ActuatorCommand, compute_ns), 96);
        assert_eq!(offset_of!(ActuatorCommand, publish_ns), 104);
        assert_eq!(offset_of!(ActuatorCommand, engine_speed_request_rad_s), 112);
    }

    #[test]
    fn control_and_heartbeat_layouts_are_fixed() {
        assert_eq!(size_of::<RunControl>(), 40);
        assert_eq!(offset_of!(RunControl, plant_pid), 32);
        assert_eq!(size_of::<Heartbeat>(), 32);
        assert_eq!(offset_of!(Heartbeat, controller_kind), 24);
    }

    #[test]
    fn shift_phase_codes_names_and_serde_agree() {
        for (i, p) in ShiftPhase::ALL.into_iter().enumerate() {
            assert_eq!(usize::from(p.code()), i);
            assert_eq!(ShiftPhase::try_from(p.code()), Ok(p));
            assert_eq!(p.to_string(), p.name());
            let json = serde_json::to_string(&p).unwrap();
            assert_eq!(json, format!("\"{}\"", p.name()));
            assert_eq!(serde_json::from_str::<ShiftPhase>(&json).unwrap(), p);
            assert_eq!(p.is_shifting(), p.primary_actuator().is_some());
        }
        assert_eq!(ShiftPhase::try_from(7), Err(UnknownPhaseCode(7)));
        let order: Vec<_> = SHIFT_SEQUENCE
            .iter()
            .filter_map(|p| p.sequence_index())
            .collect();
        assert_eq!(order, [0, 1, 2, 3, 4]);
    }

    #[test]
    fn a_peer_of_another_schema_is_refused_by_name() {
        assert!(check_schema("ctrl-rt", SCHEMA_VERSION).is_ok());
        let e = check_schema("ctrl-rt", SCHEMA_VERSION + 1).unwrap_err();
        assert_eq!(e.theirs, SCHEMA_VERSION + 1);
        let text = e.to_string();
        assert!(
            text.contains("ctrl-rt") && text.contains("schema"),
            "{text}"
        );
    }

    #[test]
    fn type_names_carry_the_schema_version() {
        // SAFETY: `type_name` is unsafe only because implementors promise uniqueness.
        let names = unsafe {
            [
                Sensors::type_name(),
                PlantState::type_name(),
                ActuatorCommand::type_name(),
                RunControl::type_name(),
                Heartbeat::type_name(),
            ]
        };
        for n in names {
            assert!(n.starts_with("amt_hil::"), "{n}");
            assert!(n.ends_with(&format!("::v{SCHEMA_VERSION}")), "{n}");
        }
    }

    #[test]
    fn service_names_are_prefixed_and_distinct() {
        let a = ServiceNames::new("run-1").unwrap();
        let b = ServiceNames::new("run-2").unwrap();
        assert_eq!(a.state, "amt-hil/run-1/state");
        let all_a = [
            &a.state,
            &a.command,
            &a.control,
            &a.heartbeat,
            &a.state_event,
            &a.command_event,
        ];
        for (i, x) in all_a.iter().enumerate() {
            for y in &all_a[i + 1..] {
                assert_ne!(x, y);
            }
        }
        assert_ne!(a.command, b.command);
        assert!(ServiceNames::new("").is_err());
        assert!(ServiceNames::new("a/b").is_err());
        assert!(ServiceNames::new(&"x".repeat(MAX_RUN_PREFIX_LEN + 1)).is_err());
        assert!(ServiceNames::new(&unique_run_prefix()).is_ok());
        for n in all_a {
            #[cfg(feature = "iceoryx2")]
            assert!(iceoryx2::prelude::ServiceName::new(n).is_ok(), "{n}");
        }
    }
}
