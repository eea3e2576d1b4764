//! The seam between the supervisory layer and an actuator controller (PID or MPC): the
//! interface, and the actuator calibration both controllers are built from.

use ipc_types::{ACTUATORS, Sensors};
use serde::Deserialize;

use crate::config::{ConfigError, positive};

/// Which actuator controller produced a command (carried in IPC messages and reports).
/// With the `clap` feature it is a command-line value (`pid`, `mpc`, `external`).
#[repr(u8)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum ControllerKind {
    /// Cascaded PID: position, speed and current loop per actuator.
    Pid = ipc_types::CONTROLLER_KIND_PID,
    /// Linear MPC re-linearized every control step, solved as a QP.
    Mpc = ipc_types::CONTROLLER_KIND_MPC,
    /// A controller this project did not write, attached from outside to a served plant
    /// (`amt-hil serve`); `ctrl-rt` runs only the other two.
    External = ipc_types::CONTROLLER_KIND_EXTERNAL,
}

impl ControllerKind {
    /// Lower-case name used in reports and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Pid => "pid",
            ControllerKind::Mpc => "mpc",
            ControllerKind::External => "external",
        }
    }

    /// The kind a wire `controller_kind` names, if any.
    pub fn from_code(code: u8) -> Option<Self> {
        [Self::Pid, Self::Mpc, Self::External]
            .into_iter()
            .find(|k| *k as u8 == code)
    }
}

/// The TCU's model of one actuator's PMDC motor and mechanism: what the PID tunes and
/// feeds forward with, and what the MPC's control model is built from.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorCalibration {
    /// Armature resistance `R_a`, ohm.
    pub resistance_ohm: f64,
    /// Armature inductance `L_a`, H (the PID's current loop; the MPC's model neglects it).
    pub inductance_h: f64,
    /// Back-EMF constant `k_e`, V s/rad. In SI units it equals the torque constant `k_t`
    /// in N m/A, so one value serves both ([`Self::torque_constant_n_m_per_a`]).
    pub back_emf_v_per_rad_s: f64,
    /// Rotor plus gear-train inertia at the motor shaft `J_m`, kg m^2.
    pub inertia_kg_m2: f64,
    /// Mechanism ratio `k_mech`: actuator travel per motor angle, m/rad.
    pub mechanism_m_per_rad: f64,
}

impl MotorCalibration {
    /// Torque constant `k_t`, N m/A: the back-EMF constant, which has the same value in SI
    /// units (power balance of an ideal PMDC motor: `k_t i w = k_e w i`).
    pub fn torque_constant_n_m_per_a(&self) -> f64 {
        self.back_emf_v_per_rad_s
    }
}

/// The actuators as the TCU is calibrated for them (the `[actuators]` table of the TCU
/// calibration, `ctrl.toml`): the supply voltage and each actuator's motor and mechanism.
/// One calibration serves both actuator controllers, so the PID and the MPC cannot disagree
/// about the hardware they drive.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorCalibration {
    /// Actuator supply voltage, V: every motor voltage is limited to +- this.
    pub supply_voltage_v: f64,
    /// Clutch actuator.
    pub clutch: MotorCalibration,
    /// Synchro-select actuator.
    pub select: MotorCalibration,
    /// Synchro-shift actuator.
    pub shift: MotorCalibration,
}

impl ActuatorCalibration {
    /// The table the calibration is read from; the prefix of every key its errors name.
    pub const TABLE: &str = "actuators";

    /// The motors in actuator order `[clutch, select, shift]`.
    pub fn motors(&self) -> [MotorCalibration; ACTUATORS] {
        [self.clutch, self.select, self.shift]
    }

    /// Every value must be finite and > 0; the error names the key
    /// (`actuators.clutch.resistance_ohm`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        let table = Self::TABLE;
        positive(&format!("{table}.supply_voltage_v"), self.supply_voltage_v)?;
        for (name, m) in ipc_types::ACTUATOR_NAMES.iter().zip(self.motors()) {
            let key = |leaf: &str| format!("{table}.{name}.{leaf}");
            positive(&key("resistance_ohm"), m.resistance_ohm)?;
            positive(&key("inductance_h"), m.inductance_h)?;
            positive(&key("back_emf_v_per_rad_s"), m.back_emf_v_per_rad_s)?;
            positive(&key("inertia_kg_m2"), m.inertia_kg_m2)?;
            positive(&key("mechanism_m_per_rad"), m.mechanism_m_per_rad)?;
        }
        Ok(())
    }
}

/// Everything an actuator controller gets for one control step.
#[derive(Clone, Copy, Debug)]
pub struct ControlInput<'a> {
    /// The latest measurements.
    pub sensors: &'a Sensors,
    /// Reference positions `[clutch, select, shift]`, m, from the supervisory layer.
    pub reference_m: [f64; ACTUATORS],
    /// Gear whose synchronizer the shift actuator is working on (its ratio matters to the
    /// synchronizer model); 0 when none.
    pub target_gear: i32,
    /// Control period, s (plant tick times the controller divisor).
    pub dt_s: f64,
}

/// Counters an actuator controller keeps for the report (PID counts only its steps).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ControllerStats {
    /// Control steps computed.
    pub steps: u64,
    /// Optimizations attempted (MPC only).
    pub solves: u64,
    /// Steps where the fallback law was applied instead of the optimizer's plan.
    pub fallbacks: u64,
    /// Fallbacks because the solve exceeded its time budget.
    pub fallbacks_time_budget: u64,
    /// Fallbacks because the solver did not report a solution.
    pub fallbacks_not_solved: u64,
    /// Steps whose prediction switched model along the horizon (the MPC's hybrid
    /// synchronizer prediction saw a mode change coming: ring contact, synchronization,
    /// clutch lock-up). Absent in reports written before it existed.
    #[serde(default)]
    pub switching_horizons: u64,
}

/// An actuator controller: measurements and references in, three motor voltages out.
///
/// Implementations allocate in their constructor only; `update` and `reset` run on the
/// real-time path and must not allocate.
pub trait Controller {
    /// Which kind this is.
    fn kind(&self) -> ControllerKind;
    /// Forget internal state (integrators, filters, previous plans, the previous input), so
    /// that the next [`Controller::update`] commands what a freshly built controller would
    /// for the same input. The TCU calls it when the plant leaves its safe state (the motors
    /// were unpowered, so nothing learned while they were is valid). Must not allocate.
    /// Counters ([`Controller::stats`]) are kept.
    fn reset(&mut self);
    /// One control step: returns motor voltages `[clutch, select, shift]`, V, already
    /// limited to the supply voltage.
    fn update(&mut self, input: &ControlInput<'_>) -> [f64; ACTUATORS];
    /// Counters for the report.
    fn stats(&self) -> ControllerStats {
        ControllerStats::default()
    }
    /// From the next step on, the TCU scales every command by `scale` (in (0, 1]) before
    /// the bridges get it (its diagnosis derating on a weak supply). A controller whose
    /// model says what a volt of command does plans with it; by default nothing changes
    /// (the scale is then a lower loop gain after the controller's own saturation).
    fn set_output_scale(&mut self, scale: f64) {
        let _ = scale;
    }
}

/// A boxed controller is a controller (lets the TCU, `ctrl_rt::Tcu`, hold `Box<dyn Controller>`).
impl<C: Controller + ?Sized> Controller for Box<C> {
    fn kind(&self) -> ControllerKind {
        (**self).kind()
    }

    fn reset(&mut self) {
        (**self).reset();
    }

    fn update(&mut self, input: &ControlInput<'_>) -> [f64; ACTUATORS] {
        (**self).update(input)
    }

    fn stats(&self) -> ControllerStats {
        (**self).stats()
    }

    fn set_output_scale(&mut self, scale: f64) {
        (**self).set_output_scale(scale);
    }
}
