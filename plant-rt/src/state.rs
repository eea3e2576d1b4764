//! The plant's state, part by part, as [`crate::Plant::state`] shows it: plain data (for
//! logs, tests and the shift-quality monitor), with the fault bits of a tick and the
//! stored-energy breakdown. The motors', the driver's and the sleeves' own states live
//! beside their models ([`crate::motor`], [`crate::driveline`], [`crate::synchronizer`]).

use ipc_types::ACTUATORS;

use crate::driveline::DriverState;
use crate::motor::MotorState;
use crate::synchronizer::SleeveState;

/// Fault bit: an actuator voltage command was outside +-supply (or not finite) this tick.
pub const FAULT_VOLTAGE_CLAMPED: u32 = 1 << 0;
/// Fault bit: the dog teeth of a sleeve clashed this tick: the sleeve rode the dog chamfers
/// back against the slip, or ratcheted over a tooth.
pub const FAULT_DOG_CLASH: u32 = 1 << 1;
/// Fault bit: the last `step` got an invalid `dt` and did nothing.
pub const FAULT_INVALID_DT: u32 = 1 << 2;
/// Fault bit: the engine speed request of this tick was not a finite positive speed and
/// was ignored (the torque source stayed torque-controlled).
pub const FAULT_INVALID_SPEED_REQUEST: u32 = 1 << 3;

/// Clutch friction state.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ClutchMode {
    /// No clamp force: nothing is transmitted.
    #[default]
    Open,
    /// Both sides turn together; the torque is below the static capacity.
    Stuck,
    /// The sides slip; the kinetic torque is transmitted.
    Slipping,
}

/// One actuator (motor + linear mechanism).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ActuatorState {
    /// Motor electrical/mechanical state.
    pub motor: MotorState,
    /// Linear position after the mechanism, m.
    pub position_m: f64,
    /// Linear speed, m/s.
    pub speed_m_s: f64,
    /// Voltage command applied this tick (after clamping), V: the bridge's duty cycle
    /// times the nominal supply.
    pub voltage_v: f64,
    /// Voltage at the motor's terminals at the last sub-step, V: the command scaled by the
    /// bus voltage the harness leaves (`PlantState::bus_voltage_v`).
    pub terminal_voltage_v: f64,
    /// Winding temperature, deg C (heated by I^2 R, see [`crate::motor::WindingThermal`]).
    pub winding_temperature_c: f64,
    /// Position-dependent mechanism load at the last sub-step (springs, contacts), N,
    /// positive towards negative `x`.
    pub load_force_n: f64,
}

/// Dry clutch.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ClutchState {
    /// Stuck / slipping / open.
    pub mode: ClutchMode,
    /// Clamp force of the linings at the actuator's travel, `F_N(x_cl)` of
    /// [`crate::clutch::ClutchCharacteristic::clamp_force_n`], N.
    pub normal_force_n: f64,
    /// Torque transmitted from the input side to the input shaft, N m.
    pub torque_n_m: f64,
    /// Present friction capacity (static when stuck, kinetic otherwise), N m.
    pub capacity_n_m: f64,
    /// Slip `w_c - w_ics`, rad/s.
    pub slip_rad_s: f64,
}

/// Select mechanism.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SelectorState {
    /// Gate the select finger is inside now (by position), if any.
    pub finger_gate: Option<usize>,
    /// Gate the shift finger has entered (latched while `|x_sh|` is outside the neutral
    /// window): the selector is walled in by it.
    pub latched_gate: Option<usize>,
}

/// Shafts (eq. 4).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ShaftState {
    /// Clutch input side (engine + e-motor) speed `w_c`, rad/s.
    pub engine_rad_s: f64,
    /// Clutch disc + countershaft speed `w_ics`, rad/s.
    pub input_rad_s: f64,
    /// Output shaft speed `w_os`, rad/s.
    pub output_rad_s: f64,
    /// Twist of the torsional spring, rad.
    pub twist_rad: f64,
    /// Torque in the torsional spring-damper `T_tor`, N m.
    pub torsion_torque_n_m: f64,
    /// Gear whose dog teeth carry torque (0 = neutral).
    pub engaged_gear: i32,
}

/// Longitudinal vehicle.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct VehicleState {
    /// Speed, m/s.
    pub speed_mps: f64,
    /// Distance travelled, m.
    pub position_m: f64,
    /// Road load at the present speed, N.
    pub road_load_n: f64,
    /// Friction brake force capacity applied, N.
    pub brake_force_n: f64,
}

/// Torque source (engine + e-motor).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TorqueSourceState {
    /// Torque on the clutch input side at the last sub-step, N m.
    pub torque_n_m: f64,
    /// Torque-cut factor, 1 = full demand, 0 = cut.
    pub cut_factor: f64,
    /// Speed-controlled on the TCU's request this tick (instead of torque-controlled).
    pub speed_controlled: bool,
    /// The requested speed while speed-controlled, rad/s (0 otherwise).
    pub speed_request_rad_s: f64,
}

/// Event counters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    /// Ticks with each voltage command out of range (or not finite), per actuator.
    pub voltage_clamped: [u64; ACTUATORS],
    /// Ticks rejected for an invalid `dt`.
    pub invalid_dt: u64,
    /// Ticks whose engine speed request was not a finite positive speed (ignored).
    pub invalid_speed_requests: u64,
    /// Dog clashes: ratchets of a sleeve over the gear's dog teeth (a tooth apex passing
    /// the sleeve's while the tips press each other).
    pub dog_clashes: u64,
    /// Gear engagements (dog teeth closing).
    pub gear_engagements: u64,
    /// Ticks stepped.
    pub ticks: u64,
    /// Sub-steps integrated.
    pub substeps: u64,
}

/// Full internal state of the plant (for logs and tests).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PlantState {
    /// Simulated time, s.
    pub time_s: f64,
    /// Actuators `[clutch, select, shift]`.
    pub actuators: [ActuatorState; ACTUATORS],
    /// Voltage on the actuators' shared bus behind the harness at the last sub-step, V.
    pub bus_voltage_v: f64,
    /// Clutch.
    pub clutch: ClutchState,
    /// Select mechanism.
    pub selector: SelectorState,
    /// Sleeves A, B, C.
    pub sleeves: [SleeveState; 3],
    /// Shafts.
    pub shafts: ShaftState,
    /// Vehicle.
    pub vehicle: VehicleState,
    /// Torque source.
    pub torque_source: TorqueSourceState,
    /// Driver.
    pub driver: DriverState,
    /// Counters.
    pub counters: Counters,
    /// Fault bits of the last tick (`FAULT_*`).
    pub fault_flags: u32,
}

/// Energy of one actuator, J.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ActuatorEnergy {
    /// Magnetic energy in the armature inductance `L i^2 / 2`.
    pub magnetic_j: f64,
    /// Kinetic energy of rotor and mechanism.
    pub kinetic_j: f64,
    /// Potential energy of springs and contacts loading the mechanism.
    pub potential_j: f64,
}

impl ActuatorEnergy {
    /// Sum of the parts, J.
    pub fn total_j(&self) -> f64 {
        self.magnetic_j + self.kinetic_j + self.potential_j
    }
}

/// Stored energy of the plant by part, J.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EnergyBreakdown {
    /// Actuators `[clutch, select, shift]`.
    pub actuators: [ActuatorEnergy; ACTUATORS],
    /// Kinetic energy of the clutch input side `J_i`.
    pub engine_side_kinetic_j: f64,
    /// Kinetic energy of the input shaft `J_is`.
    pub input_shaft_kinetic_j: f64,
    /// Kinetic energy of output shaft, wheels and car.
    pub output_kinetic_j: f64,
    /// Potential energy of the torsional spring.
    pub torsion_potential_j: f64,
}

impl EnergyBreakdown {
    /// Energy of the three actuators, J.
    pub fn actuators_j(&self) -> f64 {
        self.actuators.iter().map(ActuatorEnergy::total_j).sum()
    }
    /// Energy of shafts and vehicle, J.
    pub fn shafts_j(&self) -> f64 {
        self.engine_side_kinetic_j
            + self.input_shaft_kinetic_j
            + self.output_kinetic_j
            + self.torsion_potential_j
    }
    /// Everything, J.
    pub fn total_j(&self) -> f64 {
        self.actuators_j() + self.shafts_j()
    }
}
