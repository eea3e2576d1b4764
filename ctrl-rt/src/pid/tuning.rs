//! The design rules behind the default PID gains (`config/ctrl.toml`).
//!
//! Method: bandwidth separation, inner loop first, from the motor calibration
//! (`L_a di/dt = V - R i - k w`, `J dw/dt = k i - T_L`, `dx/dt = k_mech w`):
//! - **current loop**, PI by pole-zero cancellation: the zero `ki/kp = R/L` cancels the
//!   electrical pole, leaving the open loop `w_i / s`; `kp = L w_i`, `ki = R w_i`. The
//!   back-EMF is fed forward, so the loop sees only `1/(L s + R)`. `w_i` is kept an order
//!   below the Nyquist rate of the 1 kHz controller (3142 rad/s) so the half-sample delay of
//!   the zero-order hold costs little phase.
//! - **speed loop**, PI on the plant `k / (J s)` behind the closed current loop
//!   `1/(1 + s/w_i)`: crossover `w_s = w_i / speed_ratio`, `kp = J w_s / k`, integral zero
//!   `w_s / speed_zero_ratio` below crossover (`ki = kp w_s / speed_zero_ratio`): phase
//!   margin about `atan(speed_zero_ratio) - atan(1/speed_ratio)`.
//! - **position loop**, P on `k_mech / s` behind the closed speed loop: crossover
//!   `w_x = w_s / position_ratio`, `kp = w_x / k_mech` ((rad/s)/m). No integral needed: the
//!   speed-loop integrator holds the load torque, so a constant load gives zero
//!   steady-state position error.

use amt_core::controller::MotorCalibration;

use super::PidGains;

/// Target bandwidths of the cascade.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TuningTargets {
    /// Current-loop crossover `w_i`, rad/s.
    pub current_bandwidth_rad_s: f64,
    /// `w_i / w_s`.
    pub speed_ratio: f64,
    /// `w_s / (speed-loop integral zero)`.
    pub speed_zero_ratio: f64,
    /// `w_s / w_x`.
    pub position_ratio: f64,
}

/// The targets the default gains were designed with (1 kHz controller).
pub const DEFAULT_TUNING: TuningTargets = TuningTargets {
    current_bandwidth_rad_s: 600.0,
    speed_ratio: 4.0,
    speed_zero_ratio: 4.0,
    position_ratio: 4.0,
};

/// Gains of the three loops of one actuator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CascadeGains {
    /// Position loop, (rad/s)/m.
    pub position: PidGains,
    /// Speed loop, A/(rad/s).
    pub speed: PidGains,
    /// Current loop, V/A.
    pub current: PidGains,
}

/// Apply the design rules of this module to one motor.
pub fn design(motor: &MotorCalibration, targets: &TuningTargets) -> CascadeGains {
    let w_i = targets.current_bandwidth_rad_s;
    let w_s = w_i / targets.speed_ratio;
    let w_x = w_s / targets.position_ratio;
    let speed_kp = motor.inertia_kg_m2 * w_s / motor.back_emf_v_per_rad_s;
    CascadeGains {
        current: PidGains {
            kp: motor.inductance_h * w_i,
            ki: motor.resistance_ohm * w_i,
            kd: 0.0,
            derivative_filter_time_s: 0.0,
        },
        speed: PidGains {
            kp: speed_kp,
            ki: speed_kp * w_s / targets.speed_zero_ratio,
            kd: 0.0,
            derivative_filter_time_s: 0.0,
        },
        position: PidGains {
            kp: w_x / motor.mechanism_m_per_rad,
            ki: 0.0,
            kd: 0.0,
            derivative_filter_time_s: 0.0,
        },
    }
}
