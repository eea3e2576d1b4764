//! Cascaded position -> speed -> current control of the three PMDC actuators.

use ipc_types::{ACTUATOR_NAMES, ACTUATORS};

use super::{AntiWindup, Pid, PidError, Saturation};
use crate::config::{ActuatorPidConfig, CtrlConfig};
use amt_core::config::ConfigError;
use amt_core::controller::{
    ControlInput, Controller, ControllerKind, ControllerStats, MotorCalibration,
};

/// Three loops for one actuator.
///
/// - position loop: position error (m) -> speed reference (motor rad/s), limited to
///   `+-max_speed_rad_s`;
/// - speed loop: speed error -> current reference (A), limited to `+-max_current_a`;
/// - current loop: current error -> armature voltage (V), limited to the supply, plus the
///   back-EMF feed-forward `k_e * w` when enabled (it removes the speed-dependent
///   disturbance the current loop would otherwise have to integrate away).
///
/// Cascade anti-windup: each outer loop's integrator also holds while the loop it feeds was
/// saturated in the same direction at the previous step (e.g. the speed integrator stops
/// growing when the voltage is at the supply limit and the current cannot follow).
#[derive(Clone, Debug)]
pub struct ActuatorCascade {
    position: Pid,
    speed: Pid,
    current: Pid,
    motor: MotorCalibration,
    back_emf_feedforward: bool,
    speed_reference_rad_s: f64,
    current_reference_a: f64,
    voltage_v: f64,
}

impl ActuatorCascade {
    /// Build the three loops from one actuator's settings and its motor's calibration.
    pub fn new(
        config: &ActuatorPidConfig,
        motor: MotorCalibration,
        supply_voltage_v: f64,
        anti_windup: AntiWindup,
        back_emf_feedforward: bool,
    ) -> Result<Self, (&'static str, PidError)> {
        let position = Pid::new(
            config.position,
            -config.max_speed_rad_s,
            config.max_speed_rad_s,
            anti_windup,
        )
        .map_err(|e| ("position", e))?;
        let speed = Pid::new(
            config.speed,
            -config.max_current_a,
            config.max_current_a,
            anti_windup,
        )
        .map_err(|e| ("speed", e))?;
        let current = Pid::new(
            config.current,
            -supply_voltage_v,
            supply_voltage_v,
            anti_windup,
        )
        .map_err(|e| ("current", e))?;
        Ok(Self {
            position,
            speed,
            current,
            motor,
            back_emf_feedforward,
            speed_reference_rad_s: 0.0,
            current_reference_a: 0.0,
            voltage_v: 0.0,
        })
    }

    /// Position loop.
    pub fn position_loop(&self) -> &Pid {
        &self.position
    }

    /// Speed loop.
    pub fn speed_loop(&self) -> &Pid {
        &self.speed
    }

    /// Current loop.
    pub fn current_loop(&self) -> &Pid {
        &self.current
    }

    /// Speed reference of the last update, motor rad/s.
    pub fn speed_reference_rad_s(&self) -> f64 {
        self.speed_reference_rad_s
    }

    /// Current reference of the last update, A.
    pub fn current_reference_a(&self) -> f64 {
        self.current_reference_a
    }

    /// Voltage of the last update, V.
    pub fn voltage_v(&self) -> f64 {
        self.voltage_v
    }

    /// Forget all loop states.
    pub fn reset(&mut self) {
        self.position.reset();
        self.speed.reset();
        self.current.reset();
        self.speed_reference_rad_s = 0.0;
        self.current_reference_a = 0.0;
        self.voltage_v = 0.0;
    }

    fn back_emf_v(&self, speed_rad_s: f64) -> f64 {
        if self.back_emf_feedforward {
            self.motor.back_emf_v_per_rad_s * speed_rad_s
        } else {
            0.0
        }
    }

    /// Bumpless start: set the loop states so that the next update with these
    /// measurements keeps the measured current flowing (e.g. the current that holds the
    /// clutch against its spring when the controller takes over a running plant) instead of
    /// starting from zero volts.
    pub fn prime(&mut self, reference_m: f64, position_m: f64, speed_rad_s: f64, current_a: f64) {
        self.position.reset_bumpless(0.0, reference_m, position_m);
        let (pos_gain, pos_integral) = (self.position.gains().kp, self.position.integral());
        let (lo, hi) = self.position.limits();
        let speed_reference = (pos_gain * (reference_m - position_m) + pos_integral).clamp(lo, hi);
        self.speed
            .reset_bumpless(current_a, speed_reference, speed_rad_s);
        let hold_v = self.motor.resistance_ohm * current_a;
        let loop_output = if self.back_emf_feedforward {
            hold_v
        } else {
            hold_v + self.motor.back_emf_v_per_rad_s * speed_rad_s
        };
        self.current
            .reset_bumpless(loop_output, current_a, current_a);
    }

    /// One control step: reference and measurements in, armature voltage (V) out.
    /// Non-finite inputs give 0 V and leave the loop states untouched.
    pub fn update(
        &mut self,
        reference_m: f64,
        position_m: f64,
        speed_rad_s: f64,
        current_a: f64,
        dt_s: f64,
    ) -> f64 {
        if !(reference_m.is_finite()
            && position_m.is_finite()
            && speed_rad_s.is_finite()
            && current_a.is_finite()
            && dt_s.is_finite()
            && dt_s > 0.0)
        {
            self.voltage_v = 0.0;
            return 0.0;
        }
        let inner_of_position = match self.speed.saturation() {
            Saturation::None => self.current.saturation(),
            saturated => saturated,
        };
        let speed_reference =
            self.position
                .update_with(reference_m, position_m, 0.0, inner_of_position, dt_s);
        let current_reference = self.speed.update_with(
            speed_reference,
            speed_rad_s,
            0.0,
            self.current.saturation(),
            dt_s,
        );
        let voltage = self.current.update_with(
            current_reference,
            current_a,
            self.back_emf_v(speed_rad_s),
            Saturation::None,
            dt_s,
        );
        self.speed_reference_rad_s = speed_reference;
        self.current_reference_a = current_reference;
        self.voltage_v = voltage;
        voltage
    }
}

/// The PID actuator controller: one [`ActuatorCascade`] per actuator (nine loops).
#[derive(Clone, Debug)]
pub struct CascadedPid {
    actuators: [ActuatorCascade; ACTUATORS],
    supply_voltage_v: f64,
    primed: bool,
    steps: u64,
}

impl CascadedPid {
    /// Build from a controller configuration (validated first).
    pub fn new(config: &CtrlConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        let pid = &config.pid;
        let anti_windup = pid.anti_windup();
        let calibration = &config.actuators;
        let build = |index: usize, actuator: &ActuatorPidConfig, motor: MotorCalibration| {
            ActuatorCascade::new(
                actuator,
                motor,
                calibration.supply_voltage_v,
                anti_windup,
                pid.back_emf_feedforward,
            )
            .map_err(|(loop_name, e)| {
                ConfigError::invalid(
                    format!(
                        "pid.{}.{loop_name}",
                        ACTUATOR_NAMES.get(index).copied().unwrap_or("?")
                    ),
                    e.to_string(),
                )
            })
        };
        Ok(Self {
            actuators: [
                build(0, &pid.clutch, calibration.clutch)?,
                build(1, &pid.select, calibration.select)?,
                build(2, &pid.shift, calibration.shift)?,
            ],
            supply_voltage_v: calibration.supply_voltage_v,
            primed: false,
            steps: 0,
        })
    }

    /// One actuator's cascade (index as in `ipc_types::{CLUTCH, SELECT, SHIFT}`).
    pub fn actuator(&self, index: usize) -> Option<&ActuatorCascade> {
        self.actuators.get(index)
    }

    /// Supply voltage the current loops saturate at, V.
    pub fn supply_voltage_v(&self) -> f64 {
        self.supply_voltage_v
    }
}

impl Controller for CascadedPid {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Pid
    }

    /// Control steps computed (a PID never solves, so never falls back).
    fn stats(&self) -> ControllerStats {
        ControllerStats {
            steps: self.steps,
            ..ControllerStats::default()
        }
    }

    /// Forget all loop states; the next update starts bumplessly from the measurements.
    fn reset(&mut self) {
        for actuator in &mut self.actuators {
            actuator.reset();
        }
        self.primed = false;
    }

    fn update(&mut self, input: &ControlInput<'_>) -> [f64; ACTUATORS] {
        self.steps += 1;
        let sensors = input.sensors;
        let mut voltage = [0.0; ACTUATORS];
        let measurements = sensors
            .position_m
            .iter()
            .zip(&sensors.motor_speed_rad_s)
            .zip(&sensors.motor_current_a)
            .zip(&input.reference_m);
        for ((actuator, out), (((&x, &w), &i), &r)) in self
            .actuators
            .iter_mut()
            .zip(voltage.iter_mut())
            .zip(measurements)
        {
            if !self.primed {
                actuator.prime(r, x, w, i);
            }
            *out = actuator.update(r, x, w, i, input.dt_s);
        }
        self.primed = true;
        voltage
    }
}
