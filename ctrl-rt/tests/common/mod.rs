//! Test-only actuator model: a PMDC motor with armature inductance driving a linear
//! mechanism against a load spring, a constant load and viscous friction, integrated with
//! fine sub-steps. Independent of plant-rt on purpose (ctrl-rt must not depend on it).

#![allow(dead_code)]

use amt_core::controller::MotorCalibration;

pub mod gearbox;

/// The stand-ins' supply as their sensors read it: ctrl.toml's nominal 24 V.
pub const NOMINAL_SUPPLY_V: f64 = 24.0;

/// The embedded calibration with the TCU's diagnosis off, for the stand-ins of these
/// tests: the kinematic AMT moves positions without motors (no current, speeds beyond the
/// motors'), the test gearbox holds the selector against a crude gate, and the TCU's
/// monitors rightly call that faults. The diagnosis has its own tests (`diagnosis.rs`, and
/// on the real plant `tests/tests/diagnosis.rs`).
pub fn config_without_diagnosis() -> ctrl_rt::CtrlConfig {
    let mut config = ctrl_rt::CtrlConfig::default_embedded().expect("embedded config loads");
    config.diagnosis.enabled = false;
    config
}

/// One actuator: `L di/dt = V - R i - k w`, `J dw/dt = k i - T_L - b w`, `dx/dt = k_mech w`,
/// `T_L = k_mech (k_spring x + F_load) + T_extra`.
#[derive(Clone, Debug)]
pub struct TestActuator {
    pub resistance_ohm: f64,
    pub inductance_h: f64,
    pub k_v_per_rad_s: f64,
    pub inertia_kg_m2: f64,
    pub mechanism_m_per_rad: f64,
    pub spring_n_per_m: f64,
    pub load_force_n: f64,
    pub load_torque_n_m: f64,
    pub viscous_n_m_s_per_rad: f64,
    /// Hard stop: travel is blocked at and above this position (m).
    pub upper_stop_m: f64,
    /// Hard stop: travel is blocked at and below this position (m).
    pub lower_stop_m: f64,
    pub supply_v: f64,
    pub current_a: f64,
    pub speed_rad_s: f64,
    pub position_m: f64,
    pub substeps: usize,
}

impl TestActuator {
    pub fn from_calibration(motor: &MotorCalibration, supply_v: f64) -> Self {
        Self {
            resistance_ohm: motor.resistance_ohm,
            inductance_h: motor.inductance_h,
            k_v_per_rad_s: motor.back_emf_v_per_rad_s,
            inertia_kg_m2: motor.inertia_kg_m2,
            mechanism_m_per_rad: motor.mechanism_m_per_rad,
            spring_n_per_m: 0.0,
            load_force_n: 0.0,
            load_torque_n_m: 0.0,
            viscous_n_m_s_per_rad: 1.0e-5,
            upper_stop_m: f64::INFINITY,
            lower_stop_m: f64::NEG_INFINITY,
            supply_v,
            current_a: 0.0,
            speed_rad_s: 0.0,
            position_m: 0.0,
            substeps: 100,
        }
    }

    /// Load torque at the motor for the present state, N m.
    pub fn load_torque(&self) -> f64 {
        self.mechanism_m_per_rad * (self.spring_n_per_m * self.position_m + self.load_force_n)
            + self.load_torque_n_m
    }

    /// Put the actuator at rest at `x`, carrying the current that holds the load.
    pub fn settle_at(&mut self, x: f64) {
        self.position_m = x;
        self.speed_rad_s = 0.0;
        self.current_a = self.load_torque() / self.k_v_per_rad_s;
    }

    /// Advance by `dt` with armature voltage `v` (clamped to the supply like a real bridge),
    /// semi-implicit Euler with `substeps` sub-steps.
    pub fn step(&mut self, v: f64, dt: f64) {
        let v = v.clamp(-self.supply_v, self.supply_v);
        let h = dt / self.substeps as f64;
        for _ in 0..self.substeps {
            let di =
                (v - self.resistance_ohm * self.current_a - self.k_v_per_rad_s * self.speed_rad_s)
                    / self.inductance_h;
            self.current_a += h * di;
            let torque = self.k_v_per_rad_s * self.current_a
                - self.load_torque()
                - self.viscous_n_m_s_per_rad * self.speed_rad_s;
            self.speed_rad_s += h * torque / self.inertia_kg_m2;
            self.position_m += h * self.mechanism_m_per_rad * self.speed_rad_s;
            if self.position_m >= self.upper_stop_m {
                self.position_m = self.upper_stop_m;
                if self.speed_rad_s > 0.0 {
                    self.speed_rad_s = 0.0;
                }
            }
            if self.position_m <= self.lower_stop_m {
                self.position_m = self.lower_stop_m;
                if self.speed_rad_s < 0.0 {
                    self.speed_rad_s = 0.0;
                }
            }
        }
    }
}

/// Sensors with the three actuators' states and everything else at rest.
pub fn sensors_from(actuators: &[TestActuator; 3]) -> ipc_types::Sensors {
    let mut s = ipc_types::Sensors {
        supply_voltage_v: NOMINAL_SUPPLY_V,
        ..ipc_types::Sensors::default()
    };
    for (i, a) in actuators.iter().enumerate() {
        s.position_m[i] = a.position_m;
        s.motor_speed_rad_s[i] = a.speed_rad_s;
        s.motor_current_a[i] = a.current_a;
    }
    s
}

/// Step response figures of a logged position trace.
#[derive(Clone, Copy, Debug)]
pub struct StepFigures {
    /// Largest excursion beyond the reference in the direction of the step, m.
    pub overshoot_m: f64,
    /// First time after which the error stays within the band, s (NaN if never).
    pub settling_time_s: f64,
    /// Error at the end of the trace, m.
    pub final_error_m: f64,
    /// Largest |voltage| commanded, V.
    pub max_abs_voltage_v: f64,
}

pub fn step_figures(
    times: &[f64],
    positions: &[f64],
    voltages: &[f64],
    start_m: f64,
    reference_m: f64,
    band_m: f64,
) -> StepFigures {
    let direction = (reference_m - start_m).signum();
    let overshoot_m = positions
        .iter()
        .map(|x| (x - reference_m) * direction)
        .fold(0.0_f64, f64::max);
    let mut settling_time_s = f64::NAN;
    for (k, _) in times.iter().enumerate().rev() {
        if (positions[k] - reference_m).abs() > band_m {
            settling_time_s = times.get(k + 1).copied().unwrap_or(f64::NAN);
            break;
        }
        if k == 0 {
            settling_time_s = times[0];
        }
    }
    StepFigures {
        overshoot_m,
        settling_time_s,
        final_error_m: positions.last().map_or(f64::NAN, |x| x - reference_m),
        max_abs_voltage_v: voltages.iter().fold(0.0_f64, |m, v| m.max(v.abs())),
    }
}

/// Synthetic AMT for sequencer tests: each actuator follows its reference at a limited
/// rate (a perfect position servo), and the engaged gear follows from the geometry (sleeve
/// past the dog-engagement point with the selector in that gear's gate). Optional faults:
/// the shift sleeve blocked at a position (a synchronizer that never synchronizes), or an
/// actuator that does not move at all.
#[derive(Clone, Debug)]
pub struct KinematicAmt {
    pub position_m: [f64; 3],
    pub speed_m_per_s: [f64; 3],
    pub mechanism_m_per_rad: [f64; 3],
    pub rate_m_per_s: [f64; 3],
    pub shift_blocked_at_m: Option<f64>,
    pub gears: Vec<ctrl_rt::config::GearPosition>,
    pub dog_engagement_m: f64,
    pub gate_half_width_m: f64,
    pub vehicle_speed_mps: f64,
    pub accel_pedal: f64,
}

impl KinematicAmt {
    /// At rest in `gear` (clutch engaged) with the default calibration's geometry.
    pub fn in_gear(config: &ctrl_rt::CtrlConfig, gear: i32) -> Self {
        let g = config.lookup.gear(gear).copied();
        let k = config.actuators.motors().map(|m| m.mechanism_m_per_rad);
        Self {
            position_m: [
                config.lookup.clutch_engaged_m,
                g.map_or(0.0, |g| g.select_m),
                g.map_or(0.0, |g| g.shift_m),
            ],
            speed_m_per_s: [0.0; 3],
            mechanism_m_per_rad: k,
            rate_m_per_s: [0.1; 3],
            shift_blocked_at_m: None,
            gears: config.lookup.gears.clone(),
            dog_engagement_m: 0.0061,
            gate_half_width_m: 0.001,
            vehicle_speed_mps: 0.0,
            accel_pedal: 0.0,
        }
    }

    pub fn engaged_gear(&self) -> i32 {
        let (select, shift) = (self.position_m[1], self.position_m[2]);
        if shift.abs() < self.dog_engagement_m {
            return 0;
        }
        self.gears
            .iter()
            .find(|g| {
                (g.select_m - select).abs() <= self.gate_half_width_m
                    && g.shift_m.signum() == shift.signum()
            })
            .map_or(0, |g| g.gear)
    }

    pub fn step(&mut self, reference_m: &[f64; 3], dt: f64) {
        for (i, &reference) in reference_m.iter().enumerate() {
            let max_move = self.rate_m_per_s[i] * dt;
            let mut next =
                self.position_m[i] + (reference - self.position_m[i]).clamp(-max_move, max_move);
            if i == 2
                && let Some(block) = self.shift_blocked_at_m
                && next.abs() > block
            {
                next = block * next.signum();
            }
            self.speed_m_per_s[i] = (next - self.position_m[i]) / dt;
            self.position_m[i] = next;
        }
    }

    pub fn sensors(&self) -> ipc_types::Sensors {
        let mut s = ipc_types::Sensors {
            supply_voltage_v: NOMINAL_SUPPLY_V,
            ..ipc_types::Sensors::default()
        };
        for i in 0..3 {
            s.position_m[i] = self.position_m[i];
            s.motor_speed_rad_s[i] = self.speed_m_per_s[i] / self.mechanism_m_per_rad[i];
        }
        s.engaged_gear = self.engaged_gear();
        s.vehicle_speed_mps = self.vehicle_speed_mps;
        s.accel_pedal = self.accel_pedal;
        s
    }
}

/// An actuator controller that commands nothing (sequencer tests drive a kinematic AMT
/// from the references instead).
pub struct NullController;

impl ctrl_rt::Controller for NullController {
    fn kind(&self) -> ctrl_rt::ControllerKind {
        ctrl_rt::ControllerKind::Pid
    }
    fn reset(&mut self) {}
    fn update(&mut self, _input: &ctrl_rt::ControlInput<'_>) -> [f64; 3] {
        [0.0; 3]
    }
}
