//! Permanent-magnet DC motor with armature inductance (paper eq. 1).
//!
//! `L di/dt = V - R i - k w` and `J dw/dt = k i - b w - T_L`. One sub-step of length `h`
//! updates the current implicitly in `R` (unconditionally stable however small `L/R` is),
//! then the speed with the new current (semi-implicit / symplectic Euler): viscous terms
//! are implicit, Coulomb load friction is applied as a velocity-level impulse that stops
//! the rotor exactly instead of chattering around zero speed.

use crate::params::MotorParams;

/// Electrical and mechanical constants of one PMDC motor (already including any reflected
/// mechanism inertia in `inertia_kg_m2`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DcMotor {
    /// Armature resistance, ohm (0 allowed only for lossless tests).
    pub resistance_ohm: f64,
    /// Armature inductance, H.
    pub inductance_h: f64,
    /// Torque / back-EMF constant, N m/A.
    pub torque_constant_n_m_per_a: f64,
    /// Total inertia seen by the rotor, kg m^2.
    pub inertia_kg_m2: f64,
    /// Viscous friction on the rotor, N m s/rad.
    pub viscous_n_m_s_per_rad: f64,
}

/// Electrical and mechanical state of one motor.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MotorState {
    /// Armature current, A.
    pub current_a: f64,
    /// Rotor speed, rad/s.
    pub speed_rad_s: f64,
    /// Rotor angle, rad.
    pub angle_rad: f64,
}

/// Load on the rotor during one sub-step (already referred to the motor side).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MotorLoad {
    /// Position-dependent load torque (springs, contacts), N m; positive opposes positive
    /// rotation.
    pub torque_n_m: f64,
    /// Extra viscous load (linkage drag, contact damping), N m s/rad.
    pub viscous_n_m_s_per_rad: f64,
    /// Coulomb friction level, N m (>= 0): opposes motion, holds the rotor when the net
    /// torque is below it.
    pub coulomb_n_m: f64,
}

impl DcMotor {
    /// A motor from its parameters plus an extra reflected inertia, kg m^2.
    pub fn from_params(p: &MotorParams, extra_inertia_kg_m2: f64) -> Self {
        Self {
            resistance_ohm: p.resistance_ohm,
            inductance_h: p.inductance_h,
            torque_constant_n_m_per_a: p.torque_constant_n_m_per_a,
            inertia_kg_m2: p.rotor_inertia_kg_m2 + extra_inertia_kg_m2,
            viscous_n_m_s_per_rad: p.viscous_friction_n_m_s_per_rad,
        }
    }

    /// Steady no-load speed at voltage `v`, rad/s: `k V / (k^2 + R b)`.
    pub fn no_load_speed_rad_s(&self, v: f64) -> f64 {
        let k = self.torque_constant_n_m_per_a;
        k * v / (k * k + self.resistance_ohm * self.viscous_n_m_s_per_rad)
    }

    /// Stall current at voltage `v`, A: `V / R`.
    pub fn stall_current_a(&self, v: f64) -> f64 {
        v / self.resistance_ohm
    }

    /// Electrical time constant `L / R`, s.
    pub fn electrical_time_constant_s(&self) -> f64 {
        self.inductance_h / self.resistance_ohm
    }

    /// Mechanical time constant `J R / k^2`, s.
    pub fn mechanical_time_constant_s(&self) -> f64 {
        let k = self.torque_constant_n_m_per_a;
        self.inertia_kg_m2 * self.resistance_ohm / (k * k)
    }

    /// Voltage that holds the rotor still against a steady load torque, V: `R T / k`.
    pub fn holding_voltage_v(&self, load_torque_n_m: f64) -> f64 {
        self.resistance_ohm * load_torque_n_m / self.torque_constant_n_m_per_a
    }

    /// Advances the motor by one sub-step `h` with terminal voltage `voltage_v`.
    /// `dissipative = false` drops R and viscous friction (lossless test mode).
    #[inline]
    pub fn step(
        &self,
        s: &mut MotorState,
        voltage_v: f64,
        load: &MotorLoad,
        h: f64,
        dissipative: bool,
    ) {
        let k = self.torque_constant_n_m_per_a;
        let r = if dissipative {
            self.resistance_ohm
        } else {
            0.0
        };
        let l = self.inductance_h;
        // Implicit in R, explicit back-EMF: stable for any L/R.
        s.current_a = (l * s.current_a + h * (voltage_v - k * s.speed_rad_s)) / (l + h * r);
        let j = self.inertia_kg_m2;
        let b = if dissipative {
            self.viscous_n_m_s_per_rad + load.viscous_n_m_s_per_rad
        } else {
            0.0
        };
        let momentum = j * s.speed_rad_s + h * (k * s.current_a - load.torque_n_m);
        let coulomb_impulse = if dissipative {
            h * load.coulomb_n_m.max(0.0)
        } else {
            0.0
        };
        let j_eff = j + h * b;
        s.speed_rad_s = if momentum.abs() <= coulomb_impulse {
            0.0
        } else {
            (momentum - coulomb_impulse.copysign(momentum)) / j_eff
        };
        s.angle_rad += h * s.speed_rad_s;
        // Decaying states would otherwise creep into subnormal numbers, which cost ~100x
        // per operation on x86 and would blow the tick budget.
        s.current_a = flush_subnormal(s.current_a);
        s.speed_rad_s = flush_subnormal(s.speed_rad_s);
    }

    /// Magnetic plus kinetic energy of the motor, J.
    pub fn energy_j(&self, s: &MotorState) -> (f64, f64) {
        (
            0.5 * self.inductance_h * s.current_a * s.current_a,
            0.5 * self.inertia_kg_m2 * s.speed_rad_s * s.speed_rad_s,
        )
    }
}

/// Temperature coefficient of copper's resistance, 1/K (IEC 60028, annealed copper at
/// 20 deg C; the motors' resistances are quoted at [`WindingThermal::REFERENCE_C`]).
pub const ALPHA_COPPER_PER_K: f64 = 0.00393;

/// Temperature coefficient of a ferrite magnet's remanence, and so of the torque constant,
/// 1/K (hard ferrite: -0.18 to -0.20 %/K; PMDC actuator motors use ferrite). The magnets
/// are taken at the winding's temperature: a motor hot from its surroundings (the case
/// this matters for) is hot throughout.
pub const BETA_FERRITE_PER_K: f64 = -0.002;

/// The winding's temperature as a first-order thermal network: the I^2 R loss heats a
/// capacity `C_th` that loses heat through `R_th` to ambient,
/// `C_th dT/dt = P - (T - T_amb) / R_th`, and the copper's resistance follows the
/// temperature, `R(T) = R_25 (1 + alpha (T - 25 deg C))`, as the torque constant does
/// through the magnets, `k(T) = k_25 (1 + beta (T - 25 deg C))`. The heat is slow (hundreds of
/// seconds) against the electrical and mechanical dynamics, so a sub-step holds `P` and
/// takes the exact solution: `T_ss = T_amb + P R_th`, `T <- T_ss + (T - T_ss) e^(-h/tau)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WindingThermal {
    /// Resistance at [`Self::REFERENCE_C`], ohm.
    pub resistance_ohm: f64,
    /// Winding-to-ambient thermal resistance `R_th`, K/W.
    pub thermal_resistance_k_per_w: f64,
    /// Time constant `R_th C_th`, s.
    pub time_constant_s: f64,
    /// Ambient temperature, deg C.
    pub ambient_c: f64,
}

impl WindingThermal {
    /// The temperature at which the motors' resistances are quoted, deg C.
    pub const REFERENCE_C: f64 = 25.0;

    /// The winding of motor `p` in an ambient of `ambient_c`.
    pub fn from_params(p: &MotorParams, ambient_c: f64) -> Self {
        Self {
            resistance_ohm: p.resistance_ohm,
            thermal_resistance_k_per_w: p.thermal_resistance_k_per_w,
            time_constant_s: p.thermal_time_constant_s,
            ambient_c,
        }
    }

    /// The copper's resistance at winding temperature `temperature_c`, ohm (never below
    /// zero: the linear law is not meant for cryogenic windings).
    pub fn resistance_at_ohm(&self, temperature_c: f64) -> f64 {
        let factor = 1.0 + ALPHA_COPPER_PER_K * (temperature_c - Self::REFERENCE_C);
        self.resistance_ohm * factor.max(0.0)
    }

    /// `motor` (its resistance and torque constant quoted at [`Self::REFERENCE_C`]) at
    /// winding temperature `temperature_c`: the copper's resistance and the magnets'
    /// torque constant (never below zero).
    pub fn motor_at(&self, motor: &DcMotor, temperature_c: f64) -> DcMotor {
        let magnets = 1.0 + BETA_FERRITE_PER_K * (temperature_c - Self::REFERENCE_C);
        DcMotor {
            resistance_ohm: self.resistance_at_ohm(temperature_c),
            torque_constant_n_m_per_a: motor.torque_constant_n_m_per_a * magnets.max(0.0),
            ..*motor
        }
    }

    /// The steady temperature under a constant loss `power_w`, deg C: `T_amb + P R_th`.
    pub fn steady_temperature_c(&self, power_w: f64) -> f64 {
        self.ambient_c + power_w * self.thermal_resistance_k_per_w
    }

    /// The winding temperature after `h` seconds with the loss `power_w` held, deg C.
    pub fn step_c(&self, temperature_c: f64, power_w: f64, h: f64) -> f64 {
        let steady = self.steady_temperature_c(power_w);
        steady + (temperature_c - steady) * (-h / self.time_constant_s).exp()
    }
}

/// Returns 0 for magnitudes below 1e-150 (far below any physical resolution), else `x`.
#[inline]
pub fn flush_subnormal(x: f64) -> f64 {
    if x.abs() < 1e-150 { 0.0 } else { x }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn motor() -> DcMotor {
        DcMotor {
            resistance_ohm: 1.44,
            inductance_h: 1.44e-3,
            torque_constant_n_m_per_a: 0.076394,
            inertia_kg_m2: 3.0e-5,
            viscous_n_m_s_per_rad: 1e-6,
        }
    }

    #[test]
    fn coulomb_friction_holds_below_breakaway_and_never_reverses() {
        let m = motor();
        let mut s = MotorState {
            current_a: 1.0,
            speed_rad_s: 0.0,
            angle_rad: 0.0,
        };
        let load = MotorLoad {
            torque_n_m: 0.0,
            viscous_n_m_s_per_rad: 0.0,
            coulomb_n_m: 1.0,
        };
        // k i = 0.076 N m < 1 N m of friction: the rotor must stay put.
        for _ in 0..100 {
            m.step(&mut s, 1.44, &load, 1e-4, true);
            assert_eq!(s.speed_rad_s, 0.0);
        }
    }
}
