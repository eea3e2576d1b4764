//! The control-oriented AMT model of the paper's section 4.1 and its analytic Jacobians.
//!
//! State `[w_cl, x_cl, w_sel, x_sel, w_sh, x_sh, w_ics, w_os]` (motor speeds rad/s, actuator
//! positions m, input and output shaft speeds rad/s), inputs `[V_cl, V_sel, V_sh]` (V),
//! exogenous inputs `[F_fric,sel, F_fric,sh, T_veh,L]` (N, N, N m).
//!
//! Model choices, each a simplification the controller can live with:
//! - motors without inductance (eq. 5): the current follows the voltage at once. The
//!   plant's electrical time constant L/R is 1 ms, one control period at 1 kHz, so the
//!   real current lags the model's by about a period; the controller plans from the state
//!   one L/R ahead instead ([`crate::current_lag_compensated`]);
//! - the clutch is slipping (eq. 2a) with `sgn(w_c - w_ics)` frozen at the measurement and a
//!   dead band around lock; the clamp force follows the clutch's characteristic `F_N(x_cl)`
//!   (nothing up to the kiss point, the cushion spring beyond), linearized at each step;
//! - the synchronizer follows one of two laws (`model.synchronizer.law`). The paper's eq. 3
//!   acts only while the measured sleeve is inside its cone window and no gear is engaged,
//!   the window frozen over the horizon. The blocking law (the default) is hybrid: each
//!   stage's mode ([`SleeveMode`]) comes from the predicted position and slip
//!   ([`ControlModel::operating_point_latched`], [`crate::step_data`]). Free travel loads
//!   the actuator with drag and friction only; blocked, the ring holds the sleeve at ring
//!   contact, the compliant linkage loads the actuator with `k_l (x - x_ring) + c_l v`, and
//!   that transmitted force `F` brakes the slip with the cone torque `mu R / sin(alpha) F`
//!   (with the slip's sign at the linearization); indexing, past the synchronized ring, the
//!   indexing force resists the sleeve. The sleeve is massless: in free travel it follows
//!   the actuator;
//! - slip across the synchronizer is `w_ics - i_g w_os` with `i_g` the input/output ratio of
//!   the target gear (the paper writes `w_os / i_gk` with the inverse ratio);
//! - with a gear engaged the two shafts turn as one body (the torsional spring of eq. 4 is far
//!   stiffer than anything the actuators do); in neutral there is no torsional path.

use amt_core::controller::ActuatorCalibration;
use nalgebra::{SMatrix, SVector};

use super::config::{ControlModelParams, SynchronizerLaw};

/// Number of states.
pub const NX: usize = 8;
/// Number of control inputs (motor voltages).
pub const NU: usize = 3;
/// Number of exogenous inputs.
pub const ND: usize = 3;

/// State vector.
pub type StateVec = SVector<f64, NX>;
/// Input vector `[V_cl, V_sel, V_sh]`, V.
pub type InputVec = SVector<f64, NU>;
/// Exogenous vector `[F_fric,sel, F_fric,sh, T_veh,L]`.
pub type ExoVec = SVector<f64, ND>;
/// `df/dx`.
pub type StateMatrix = SMatrix<f64, NX, NX>;
/// `df/du`.
pub type InputMatrix = SMatrix<f64, NX, NU>;
/// `df/du_exo`.
pub type ExoMatrix = SMatrix<f64, NX, ND>;

/// State indices.
pub mod idx {
    /// Clutch motor speed, rad/s.
    pub const W_CL: usize = 0;
    /// Clutch actuator position, m.
    pub const X_CL: usize = 1;
    /// Select motor speed, rad/s.
    pub const W_SEL: usize = 2;
    /// Select actuator position, m.
    pub const X_SEL: usize = 3;
    /// Shift motor speed, rad/s.
    pub const W_SH: usize = 4;
    /// Shift actuator (sleeve) position, m.
    pub const X_SH: usize = 5;
    /// Clutch output / countershaft speed, rad/s.
    pub const W_ICS: usize = 6;
    /// Output shaft speed, rad/s.
    pub const W_OS: usize = 7;
    /// Motor speed index per actuator.
    pub const SPEED: [usize; 3] = [W_CL, W_SEL, W_SH];
    /// Position index per actuator.
    pub const POSITION: [usize; 3] = [X_CL, X_SEL, X_SH];
}

/// Mode of the shift actuator's sleeve under the blocking law.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SleeveMode {
    /// Free travel (or a gear engaged, or no target gear): drag and friction only.
    #[default]
    Free,
    /// At the ring, not synchronized: the linkage spring against the stopped sleeve, the
    /// transmitted force on the cone.
    Blocked,
    /// Synchronized, between ring and dog contact: the indexing force.
    Indexing,
}

/// The discrete facts the linearization is taken at, held over one stretch of the horizon.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OperatingPoint {
    /// `sgn(w_c - w_ics)` of the slipping clutch, 0 inside the lock dead band.
    pub clutch_slip_sign: f64,
    /// Engine side clutch speed `w_c`, rad/s (measured; enters only through the sign).
    pub engine_speed_rad_s: f64,
    /// Ratio of the engaged gear; 0 in neutral.
    pub engaged_ratio: f64,
    /// Ratio of the synchronizer's target gear while its cone acts; 0 when it does not.
    pub sync_ratio: f64,
    /// Sleeve mode (blocking law; always free under the paper's law).
    pub sleeve: SleeveMode,
    /// Side of the sleeve's travel, +1 or -1 (the sign of `x_sh`).
    pub sleeve_side: f64,
    /// `sgn(w_ics - i_g w_os)`, the slip the cone brakes (blocking law, while blocked).
    pub sync_slip_sign: f64,
}

impl OperatingPoint {
    /// Whether the synchronizer cone acts.
    pub fn synchronizing(&self) -> bool {
        self.sync_ratio > 0.0
    }
}

/// Continuous-time Jacobians of eq. 7 at one point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Jacobians {
    /// `A = df/dx`.
    pub a: StateMatrix,
    /// `B1 = df/du`.
    pub b1: InputMatrix,
    /// `B2 = df/du_exo`.
    pub b2: ExoMatrix,
}

/// Per-motor coefficients of eq. 5, precomputed.
#[derive(Clone, Copy, Debug)]
struct MotorCoeffs {
    /// `k_t / (R J)`: speed rate per volt.
    volt_gain: f64,
    /// `k_t^2 / (R J)`: back-EMF damping.
    emf_damping: f64,
    /// `1 / J`.
    inv_inertia: f64,
    /// `k_mech`.
    mech: f64,
}

/// The control-oriented model, ready to evaluate.
#[derive(Clone, Debug)]
pub struct ControlModel {
    params: ControlModelParams,
    calibration: ActuatorCalibration,
    motors: [MotorCoeffs; 3],
    /// `mu n R_mean`: slip torque per N of clamp force, m.
    clutch_torque_per_n: f64,
    /// `mu_c R_c / sin(alpha)`: cone torque per N of axial force, m.
    cone_torque_per_n: f64,
    /// Measured over nominal supply: the H-bridges switch the supply they have, so an
    /// input (a voltage of the nominal supply, a duty cycle) gives this times itself at
    /// the motor; times `output_scale`.
    supply_ratio: f64,
    /// The share of each input the motors get (the TCU's derating).
    output_scale: f64,
}

/// Supply readings outside this fraction of the nominal supply are not believed (the
/// TCU's under-voltage DTC reports them); the model keeps the nominal gain then.
const SUPPLY_RATIO_RANGE: (f64, f64) = (0.25, 2.0);

impl ControlModel {
    /// Builds the model from its own parameters and the TCU's actuator calibration (motors
    /// and mechanisms); both should already be validated.
    pub fn new(params: &ControlModelParams, calibration: &ActuatorCalibration) -> Self {
        let motors = calibration.motors().map(|m| {
            let k_t = m.torque_constant_n_m_per_a();
            let rj = m.resistance_ohm * m.inertia_kg_m2;
            MotorCoeffs {
                volt_gain: k_t / rj,
                emf_damping: k_t * k_t / rj,
                inv_inertia: 1.0 / m.inertia_kg_m2,
                mech: m.mechanism_m_per_rad,
            }
        });
        let c = &params.clutch;
        Self {
            params: params.clone(),
            calibration: *calibration,
            motors,
            clutch_torque_per_n: c.kinetic_friction_coefficient
                * f64::from(c.friction_faces)
                * c.mean_radius_m,
            cone_torque_per_n: params.synchronizer.cone_torque_per_n_m(),
            supply_ratio: 1.0,
            output_scale: 1.0,
        }
    }

    /// Takes the supply as the TCU measures it, V: the inputs' gain is the measured over
    /// the nominal supply from now on (1 when the reading is not a number or beyond a
    /// quarter to twice the nominal), times the output scale.
    pub fn set_measured_supply(&mut self, supply_voltage_v: f64) {
        let ratio = supply_voltage_v / self.calibration.supply_voltage_v;
        let (lo, hi) = SUPPLY_RATIO_RANGE;
        let measured = if (lo..=hi).contains(&ratio) {
            ratio
        } else {
            1.0
        };
        self.supply_ratio = measured * self.output_scale;
    }

    /// The share of each input the motors get from the next [`Self::set_measured_supply`]
    /// on (the TCU's derating scales every command by it): the inputs' gain takes it.
    pub fn set_output_scale(&mut self, scale: f64) {
        self.output_scale = scale;
    }

    /// The measured over the nominal supply the model uses (times the output scale).
    pub fn supply_ratio(&self) -> f64 {
        self.supply_ratio
    }

    /// The parameters this model was built from.
    pub fn params(&self) -> &ControlModelParams {
        &self.params
    }

    /// The actuator calibration this model was built from.
    pub fn calibration(&self) -> &ActuatorCalibration {
        &self.calibration
    }

    /// Ratio of gear `gear` (1-based), or 0 when out of range / neutral.
    pub fn gear_ratio(&self, gear: i32) -> f64 {
        if gear < 1 {
            return 0.0;
        }
        self.params
            .driveline
            .gear_ratios
            .get((gear - 1) as usize)
            .copied()
            .unwrap_or(0.0)
    }

    /// The state vector built from the measurements a TCU has.
    pub fn state_from_sensors(sensors: &ipc_types::Sensors) -> StateVec {
        let [p_cl, p_sel, p_sh] = sensors.position_m;
        let [w_cl, w_sel, w_sh] = sensors.motor_speed_rad_s;
        StateVec::from([
            w_cl,
            p_cl,
            w_sel,
            p_sel,
            w_sh,
            p_sh,
            sensors.input_shaft_speed_rad_s,
            sensors.output_shaft_speed_rad_s,
        ])
    }

    /// The discrete facts of the linearization, from the state and measurements (the
    /// sleeve synchronized only if its measured slip already is; the target gear on the
    /// side the sleeve is on).
    pub fn operating_point(
        &self,
        x: &StateVec,
        engine_speed_rad_s: f64,
        engaged_gear: i32,
        target_gear: i32,
    ) -> OperatingPoint {
        let mut synchronized = false;
        self.operating_point_latched(
            x,
            engine_speed_rad_s,
            engaged_gear,
            target_gear,
            None,
            &mut synchronized,
        )
    }

    /// [`Self::operating_point`] along a predicted trajectory: `synchronized` latches once
    /// the target gear's slip has been within the ring's tolerance at the ring (the ring
    /// then lets the sleeve pass for the rest of the approach, as in the plant).
    /// `target_side` is the side of the sleeve travel the target gear is on (+1 or -1; 0:
    /// no gear sought, e.g. while shifting out; `None`: whichever side the sleeve is on).
    /// Under the blocking law only a sleeve on the target's side meets its ring.
    pub fn operating_point_latched(
        &self,
        x: &StateVec,
        engine_speed_rad_s: f64,
        engaged_gear: i32,
        target_gear: i32,
        target_side: Option<f64>,
        synchronized: &mut bool,
    ) -> OperatingPoint {
        let slip = engine_speed_rad_s - x[idx::W_ICS];
        let clutch_slip_sign = if slip.abs() <= self.params.clutch.slip_dead_band_rad_s {
            0.0
        } else {
            slip.signum()
        };
        let engaged_ratio = self.gear_ratio(engaged_gear);
        let s = &self.params.synchronizer;
        let travel = x[idx::X_SH].abs();
        let sleeve_side = if x[idx::X_SH] < 0.0 { -1.0 } else { 1.0 };
        let target_ratio = if engaged_ratio == 0.0 {
            self.gear_ratio(target_gear)
        } else {
            0.0
        };
        let mut op = OperatingPoint {
            clutch_slip_sign,
            engine_speed_rad_s,
            engaged_ratio,
            sync_ratio: 0.0,
            sleeve: SleeveMode::Free,
            sleeve_side,
            sync_slip_sign: 0.0,
        };
        match s.law {
            SynchronizerLaw::Paper => {
                if travel >= s.contact_start_m && travel < s.contact_end_m {
                    op.sync_ratio = target_ratio;
                }
            }
            SynchronizerLaw::Blocking
                if target_ratio > 0.0 && target_side.is_none_or(|side| side == sleeve_side) =>
            {
                let sync_slip = x[idx::W_ICS] - target_ratio * x[idx::W_OS];
                let at_ring = travel >= s.contact_start_m;
                if at_ring && (sync_slip / target_ratio).abs() <= s.synchronized_slip_rad_s {
                    *synchronized = true;
                }
                if !at_ring {
                    // Below the ring the latch resets (the plant's ring blocks again).
                    *synchronized = false;
                } else if !*synchronized && travel < s.contact_end_m {
                    // (Past dog contact the linkage would have to deflect by the whole
                    // ring-to-dog gap, more than any motor force: the sleeve is past the ring.)
                    op.sleeve = SleeveMode::Blocked;
                    op.sync_ratio = target_ratio;
                    op.sync_slip_sign = sync_slip.signum();
                } else if travel < s.contact_end_m {
                    op.sleeve = SleeveMode::Indexing;
                }
            }
            SynchronizerLaw::Blocking => {}
        }
        op
    }

    /// Exogenous inputs estimated from the measurements: nominal linkage friction with the
    /// (smoothed) sign of the motor speed, and the vehicle load at the output shaft from the
    /// road-load law at the measured vehicle speed.
    pub fn exogenous(&self, x: &StateVec, vehicle_speed_mps: f64) -> ExoVec {
        let f = &self.params.friction;
        let d = &self.params.driveline;
        let v = vehicle_speed_mps;
        let road_n = if v.abs() < 1e-3 {
            0.0
        } else {
            (d.road_load_f0_n + d.road_load_f1_n_per_mps * v.abs()) * v.signum()
                + d.road_load_f2_n_per_mps2 * v * v.abs()
        };
        ExoVec::from([
            f.select_n * (x[idx::W_SEL] / f.sign_speed_scale_rad_s).tanh(),
            f.shift_n * (x[idx::W_SH] / f.sign_speed_scale_rad_s).tanh(),
            road_n * d.wheel_radius_m / d.final_drive_ratio,
        ])
    }

    fn slip_sync(op: &OperatingPoint, x: &StateVec) -> f64 {
        x[idx::W_ICS] - op.sync_ratio * x[idx::W_OS]
    }

    /// Eq. 3's gains `(k_sync, k_sleeve)` (zero under the blocking law).
    fn gains(&self, op: &OperatingPoint) -> (f64, f64) {
        let s = &self.params.synchronizer;
        if op.synchronizing() && s.law == SynchronizerLaw::Paper {
            (s.sync_gain_n_s2, s.sleeve_gain_n_s_per_rad)
        } else {
            (0.0, 0.0)
        }
    }

    /// Blocking law: force the linkage transmits to the blocked sleeve, resisting the
    /// actuator (positive towards `-x` on the `+x` side), `k_l (x - side x_ring) + c_l v`;
    /// and the cone torque it gives on the output shaft, with the slip's sign. Zero in the
    /// other modes.
    fn blocked_linkage(&self, op: &OperatingPoint, x: &StateVec) -> (f64, f64) {
        if op.sleeve != SleeveMode::Blocked {
            return (0.0, 0.0);
        }
        let s = &self.params.synchronizer;
        let v = self.motors[2].mech * x[idx::W_SH];
        let force = s.linkage_stiffness_n_per_m
            * (x[idx::X_SH] - op.sleeve_side * s.contact_start_m)
            + s.linkage_damping_n_s_per_m * v;
        let cone = self.cone_torque_per_n * op.sleeve_side * force * op.sync_slip_sign;
        (force, cone)
    }

    /// Blocking law: the indexing force on the shift actuator, towards `-x` on the `+x`
    /// side.
    fn indexing_force(&self, op: &OperatingPoint) -> f64 {
        if op.sleeve == SleeveMode::Indexing {
            op.sleeve_side * self.params.synchronizer.index_force_n
        } else {
            0.0
        }
    }

    /// `dx/dt = f(x, u, u_exo)` (eq. 6a) at the operating point's discrete facts.
    pub fn derivative(
        &self,
        op: &OperatingPoint,
        x: &StateVec,
        u: &InputVec,
        d: &ExoVec,
    ) -> StateVec {
        let [cl, sel, sh] = self.motors;
        let p = &self.params;
        let mut dx = StateVec::zeros();
        let u = u * self.supply_ratio;
        let (load_n, _) = p.clutch.actuator_load(x[idx::X_CL]);
        dx[idx::W_CL] =
            cl.volt_gain * u[0] - cl.emf_damping * x[idx::W_CL] - cl.inv_inertia * cl.mech * load_n;
        dx[idx::X_CL] = cl.mech * x[idx::W_CL];
        dx[idx::W_SEL] = sel.volt_gain * u[1]
            - sel.emf_damping * x[idx::W_SEL]
            - sel.inv_inertia * sel.mech * d[0];
        dx[idx::X_SEL] = sel.mech * x[idx::W_SEL];
        let (k_sync, k_sleeve) = self.gains(op);
        let slip = Self::slip_sync(op, x);
        let v_sh = sh.mech * x[idx::W_SH];
        let (linkage_n, cone_n_m) = self.blocked_linkage(op, x);
        let shift_load_n = p.synchronizer.drag_n_s_per_m * v_sh
            + d[1]
            + k_sleeve * slip
            + linkage_n
            + self.indexing_force(op);
        dx[idx::W_SH] = sh.volt_gain * u[2]
            - sh.emf_damping * x[idx::W_SH]
            - sh.inv_inertia * sh.mech * shift_load_n;
        dx[idx::X_SH] = v_sh;
        let t_cl =
            self.clutch_torque_per_n * p.clutch.clamp_force(x[idx::X_CL]).0 * op.clutch_slip_sign;
        let j_is = p.driveline.input_shaft_inertia_kg_m2;
        let j_os = p.driveline.output_shaft_inertia_kg_m2;
        if op.engaged_ratio > 0.0 {
            let i = op.engaged_ratio;
            let j_eq = j_os + i * i * j_is;
            dx[idx::W_OS] = (i * t_cl - d[2]) / j_eq;
            dx[idx::W_ICS] = i * dx[idx::W_OS];
        } else {
            let t_sync = k_sync * v_sh * slip + cone_n_m;
            let i = if op.synchronizing() {
                op.sync_ratio
            } else {
                1.0
            };
            dx[idx::W_ICS] = (t_cl - t_sync / i) / j_is;
            dx[idx::W_OS] = (t_sync - d[2]) / j_os;
        }
        dx
    }

    /// Analytic Jacobians of [`Self::derivative`] (eq. 7).
    pub fn jacobians(&self, op: &OperatingPoint, x: &StateVec) -> Jacobians {
        let [cl, sel, sh] = self.motors;
        let p = &self.params;
        let mut a = StateMatrix::zeros();
        let mut b1 = InputMatrix::zeros();
        let mut b2 = ExoMatrix::zeros();
        let (_, load_slope) = p.clutch.actuator_load(x[idx::X_CL]);
        let (_, clamp_slope) = p.clutch.clamp_force(x[idx::X_CL]);
        a[(idx::W_CL, idx::W_CL)] = -cl.emf_damping;
        a[(idx::W_CL, idx::X_CL)] = -cl.inv_inertia * cl.mech * load_slope;
        b1[(idx::W_CL, 0)] = cl.volt_gain * self.supply_ratio;
        a[(idx::X_CL, idx::W_CL)] = cl.mech;

        a[(idx::W_SEL, idx::W_SEL)] = -sel.emf_damping;
        b1[(idx::W_SEL, 1)] = sel.volt_gain * self.supply_ratio;
        b2[(idx::W_SEL, 0)] = -sel.inv_inertia * sel.mech;
        a[(idx::X_SEL, idx::W_SEL)] = sel.mech;

        let (k_sync, k_sleeve) = self.gains(op);
        let i_s = op.sync_ratio;
        let slip = Self::slip_sync(op, x);
        let v_sh = sh.mech * x[idx::W_SH];
        let g = sh.inv_inertia * sh.mech;
        a[(idx::W_SH, idx::W_SH)] = -sh.emf_damping - g * p.synchronizer.drag_n_s_per_m * sh.mech;
        // Blocked: d(linkage force)/dx_sh and /dw_sh, and the cone torque's share of each.
        let (dfl_dx, dfl_dw) = if op.sleeve == SleeveMode::Blocked {
            let y = &p.synchronizer;
            (
                y.linkage_stiffness_n_per_m,
                y.linkage_damping_n_s_per_m * sh.mech,
            )
        } else {
            (0.0, 0.0)
        };
        let cone_per_force = self.cone_torque_per_n * op.sleeve_side * op.sync_slip_sign;
        a[(idx::W_SH, idx::W_SH)] -= g * dfl_dw;
        if dfl_dx != 0.0 {
            a[(idx::W_SH, idx::X_SH)] = -g * dfl_dx;
        }
        a[(idx::W_SH, idx::W_ICS)] = -g * k_sleeve;
        a[(idx::W_SH, idx::W_OS)] = g * k_sleeve * i_s;
        b1[(idx::W_SH, 2)] = sh.volt_gain * self.supply_ratio;
        b2[(idx::W_SH, 1)] = -g;
        a[(idx::X_SH, idx::W_SH)] = sh.mech;

        let dtcl_dx = self.clutch_torque_per_n * clamp_slope * op.clutch_slip_sign;
        let j_is = p.driveline.input_shaft_inertia_kg_m2;
        let j_os = p.driveline.output_shaft_inertia_kg_m2;
        if op.engaged_ratio > 0.0 {
            let i = op.engaged_ratio;
            let j_eq = j_os + i * i * j_is;
            a[(idx::W_OS, idx::X_CL)] = i * dtcl_dx / j_eq;
            b2[(idx::W_OS, 2)] = -1.0 / j_eq;
            a[(idx::W_ICS, idx::X_CL)] = i * i * dtcl_dx / j_eq;
            b2[(idx::W_ICS, 2)] = -i / j_eq;
        } else {
            // T_sync = k_sync v_sh slip (paper) + cone torque of the linkage force (blocked).
            let dts_dwsh = k_sync * sh.mech * slip + cone_per_force * dfl_dw;
            let dts_dxsh = cone_per_force * dfl_dx;
            let dts_dwics = k_sync * v_sh;
            let dts_dwos = -k_sync * v_sh * i_s;
            let i = if op.synchronizing() { i_s } else { 1.0 };
            a[(idx::W_ICS, idx::X_CL)] = dtcl_dx / j_is;
            a[(idx::W_ICS, idx::W_SH)] = -dts_dwsh / (i * j_is);
            a[(idx::W_ICS, idx::W_ICS)] = -dts_dwics / (i * j_is);
            a[(idx::W_ICS, idx::W_OS)] = -dts_dwos / (i * j_is);
            if dts_dxsh != 0.0 {
                a[(idx::W_ICS, idx::X_SH)] = -dts_dxsh / (i * j_is);
                a[(idx::W_OS, idx::X_SH)] = dts_dxsh / j_os;
            }
            a[(idx::W_OS, idx::W_SH)] = dts_dwsh / j_os;
            a[(idx::W_OS, idx::W_ICS)] = dts_dwics / j_os;
            a[(idx::W_OS, idx::W_OS)] = dts_dwos / j_os;
            b2[(idx::W_OS, 2)] = -1.0 / j_os;
        }
        Jacobians { a, b1, b2 }
    }

    /// Entries of `A` that can be non-zero in any operating point (the structural pattern).
    pub fn state_pattern() -> [[bool; NX]; NX] {
        let mut p = [[false; NX]; NX];
        let entries: [(usize, usize); 20] = [
            (idx::W_CL, idx::W_CL),
            (idx::W_CL, idx::X_CL),
            (idx::X_CL, idx::W_CL),
            (idx::W_SEL, idx::W_SEL),
            (idx::X_SEL, idx::W_SEL),
            (idx::W_SH, idx::W_SH),
            (idx::W_SH, idx::W_ICS),
            (idx::W_SH, idx::W_OS),
            (idx::W_SH, idx::X_SH),
            (idx::X_SH, idx::W_SH),
            (idx::W_ICS, idx::X_CL),
            (idx::W_ICS, idx::W_SH),
            (idx::W_ICS, idx::W_ICS),
            (idx::W_ICS, idx::W_OS),
            (idx::W_ICS, idx::X_SH),
            (idx::W_OS, idx::X_CL),
            (idx::W_OS, idx::W_SH),
            (idx::W_OS, idx::W_ICS),
            (idx::W_OS, idx::W_OS),
            (idx::W_OS, idx::X_SH),
        ];
        for (r, c) in entries {
            p[r][c] = true;
        }
        p
    }

    /// Voltages that hold each actuator still at `reference_m` under the model's loads
    /// (spring for the clutch; for the shift eq. 3's sleeve force, or, blocked, the linkage
    /// spring pressing the ring from the reference): the input weight penalizes the
    /// deviation from these, so a positive input weight leaves no steady-state offset.
    pub fn holding_voltage(
        &self,
        op: &OperatingPoint,
        x: &StateVec,
        reference_m: &[f64; 3],
    ) -> InputVec {
        let p = &self.params;
        let motors = self.calibration.motors();
        let (spring_n, _) = p.clutch.actuator_load(reference_m[0]);
        let (_, k_sleeve) = self.gains(op);
        let y = &p.synchronizer;
        let pressing_n = if op.sleeve == SleeveMode::Blocked {
            let deflection = op.sleeve_side * reference_m[2] - y.contact_start_m;
            op.sleeve_side * y.linkage_stiffness_n_per_m * deflection.max(0.0)
        } else {
            0.0
        };
        let sleeve_n = k_sleeve * Self::slip_sync(op, x) + pressing_n;
        let volts = |m: &amt_core::controller::MotorCalibration, load_n: f64| {
            m.resistance_ohm / m.torque_constant_n_m_per_a() * m.mechanism_m_per_rad * load_n
                / self.supply_ratio
        };
        InputVec::from([
            volts(&motors[0], spring_n),
            0.0,
            volts(&motors[2], sleeve_n),
        ])
    }
}
