//! Plant parameters, loaded from TOML (`config/plant.toml`).
//!
//! Every physical value of the plant lives here with its unit in the key name; the TOML file
//! carries the source or derivation of each one. Every key is required, unknown and
//! duplicate keys are rejected, every number must lie in its physical range ([`range`]),
//! and every error names the dotted key
//! (`clutch.spring_n_per_m: must be in [1000, 1e8], got -1`).
//!
//! Whether a valid set can be stepped stably at a given plant tick is a second check,
//! [`PlantParams::check_step`] (in [`crate::stability`]), made once at start-up by whoever
//! picks the tick.

use amt_core::ClutchConcept;
use amt_core::config::{ConfigError, Document, documents, in_range, whole_in_range};
use ipc_types::{ACTUATOR_NAMES, ACTUATORS};
use serde::Deserialize;

use crate::clutch::ClutchCharacteristic;
use crate::sensors::SensorParams;
// `time_optimal` splits its ticks with it from here.
pub(crate) use crate::tick::substeps;

/// The default plant, embedded at build time.
pub const DEFAULT_PLANT_TOML: &str = include_str!("../config/plant.toml");

/// All parameters of the detailed AMT plant.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantParams {
    /// Actuator supply.
    pub supply: SupplyParams,
    /// PMDC motors `clutch`, `select`, `shift`.
    pub motor: ActuatorSet<MotorParams>,
    /// Linear mechanisms driven by the motors.
    pub mechanism: ActuatorSet<MechanismParams>,
    /// Stiff penalty contacts (end stops, gate walls, blocker ring, dog clash).
    pub contact: ContactParams,
    /// Dry clutch.
    pub clutch: ClutchParams,
    /// Select mechanism (gates and interlock).
    pub select: SelectParams,
    /// Gear ratios and which sleeve carries which gear.
    pub gears: GearParams,
    /// The three identical double-sided synchronizers.
    pub synchronizer: SynchronizerParams,
    /// Shaft inertias, drag, torsional compliance.
    pub shafts: ShaftParams,
    /// Drag of the gearbox oil on the input shaft, by oil temperature.
    pub drag: DragParams,
    /// Longitudinal vehicle.
    pub vehicle: VehicleParams,
    /// P2 hybrid torque source (engine + e-motor on the clutch input side).
    pub powertrain: PowertrainParams,
    /// Driver model (speed-trace follower).
    pub driver: DriverParams,
    /// Fixed-step integrator settings.
    pub integrator: IntegratorParams,
    /// What the TCU measures: encoders, current ADCs, speed sensors (or perfect sensors).
    pub sensors: SensorParams,
}

/// One value per actuator, in the order of `ipc_types::{CLUTCH, SELECT, SHIFT}`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorSet<T> {
    /// Clutch actuator.
    pub clutch: T,
    /// Synchro-select actuator.
    pub select: T,
    /// Synchro-shift actuator.
    pub shift: T,
}

impl<T: Clone> ActuatorSet<T> {
    /// The three values as an array `[clutch, select, shift]`.
    pub fn to_array(&self) -> [T; 3] {
        [self.clutch.clone(), self.select.clone(), self.shift.clone()]
    }
}

impl<T> ActuatorSet<T> {
    /// The three values with their actuator's name (`ipc_types::ACTUATOR_NAMES`, the key
    /// of each in the TOML table), in the order `[clutch, select, shift]`.
    pub fn named(&self) -> [(&'static str, &T); ACTUATORS] {
        let [clutch, select, shift] = ACTUATOR_NAMES;
        [
            (clutch, &self.clutch),
            (select, &self.select),
            (shift, &self.shift),
        ]
    }
}

/// Actuator supply.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupplyParams {
    /// The battery's voltage, V (a scenario's dip or a charging level changes it): what
    /// the bridges switch, less the harness's sag.
    pub voltage_v: f64,
    /// The bus voltage the TCU's commands are scaled to, V: a command of `V` is a duty
    /// cycle of `V / nominal_voltage_v` of whatever the bus has; commands beyond +- this
    /// (a duty beyond 100 %) are clamped and counted.
    pub nominal_voltage_v: f64,
    /// Resistance of the harness, fuse and connectors shared by the three actuators'
    /// bridges, ohm: the bus voltage at the bridges is `voltage_v - R I_bus`, so one
    /// motor's current lowers the voltage the others get.
    pub harness_resistance_ohm: f64,
    /// Ambient temperature of the actuators (and the winding temperature at start), deg C.
    pub ambient_temperature_c: f64,
}

/// A permanent-magnet DC motor (paper eq. 1).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorParams {
    /// Armature resistance `R_a`, ohm.
    pub resistance_ohm: f64,
    /// Armature inductance `L_a`, H.
    pub inductance_h: f64,
    /// Torque constant = back-EMF constant `k_t`, N m/A (= V s/rad).
    pub torque_constant_n_m_per_a: f64,
    /// Thermal resistance from the winding to ambient, K/W (first order: winding and
    /// housing lumped).
    pub thermal_resistance_k_per_w: f64,
    /// Thermal time constant `R_th C_th` of the winding and housing, s.
    pub thermal_time_constant_s: f64,
    /// Rotor inertia (plus gear train referred to the motor), kg m^2.
    pub rotor_inertia_kg_m2: f64,
    /// Bearing viscous friction, N m s/rad.
    pub viscous_friction_n_m_s_per_rad: f64,
}

/// A linear mechanism `dx/dt = k_mech w` (paper eq. 1c) with its load-independent losses.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MechanismParams {
    /// Reduction `k_mech`, m of travel per rad of motor rotation.
    pub ratio_m_per_rad: f64,
    /// Translating mass (fork, rail, sleeve, bearing), kg; added to the motor inertia as
    /// `m k_mech^2`.
    pub moving_mass_kg: f64,
    /// Coulomb friction of the linkage, N.
    pub coulomb_friction_n: f64,
    /// Viscous drag of the linkage, N s/m (for the shift actuator this is `B_sh` of eq. 3b).
    pub viscous_friction_n_s_per_m: f64,
    /// Lower mechanical end stop, m.
    pub stop_min_m: f64,
    /// Upper mechanical end stop, m.
    pub stop_max_m: f64,
}

/// Penalty contacts: stiff spring-dampers used for every hard stop in the mechanisms.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactParams {
    /// Contact stiffness, N/m.
    pub stiffness_n_per_m: f64,
    /// Contact damping while penetrating, N s/m.
    pub damping_n_s_per_m: f64,
}

/// Dry clutch (paper eq. 2) and the springs that load its actuator
/// ([`crate::clutch::ClutchCharacteristic`]).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClutchParams {
    /// Normally closed (a diaphragm spring clamps, the actuator releases) or normally open
    /// (the actuator clamps, a release spring opens). For both the actuator's travel `x`
    /// counts towards engagement (0 released, `engaged_position_m` engaged), so positions,
    /// kiss point and references mean the same to plant, TCU and MPC; what the concept
    /// changes is which way the motor works and where an unpowered actuator goes.
    pub concept: ClutchConcept,
    /// Actuator travel at the kiss point, where the linings touch (normally open) or lift
    /// off (normally closed): below it the clutch transmits nothing, m.
    pub kiss_point_m: f64,
    /// Clamp (normal) force of the engaged clutch, N (normally closed: the diaphragm's
    /// installed load).
    pub clamp_force_n: f64,
    /// Exponent `n` of the cushion spring between kiss point and engaged position:
    /// `F_N = clamp_force_n u^n`, `u = (x - kiss) / (engaged - kiss)`. Normally open:
    /// beyond the engaged position the force goes on rising with the slope it has there;
    /// normally closed: below the rest it stays at the clamp load. 1 = linear.
    pub cushion_exponent: f64,
    /// Normally open: release spring pulling the actuator back to its stop, `F = k x` over
    /// the whole travel, N/m (unused when normally closed).
    pub release_spring_n_per_m: f64,
    /// Static friction coefficient (sticking capacity).
    pub mu_static: f64,
    /// Kinetic friction coefficient (slipping torque), `< mu_static`.
    pub mu_kinetic: f64,
    /// Number of friction faces `n`.
    pub faces: f64,
    /// Mean friction radius `R_mean`, m.
    pub mean_radius_m: f64,
    /// Actuator position of the fully engaged clutch (the initial condition), m. Normally
    /// closed: the actuator's rest, the bearing just on the fingers; the release bearing's
    /// stroke is `engaged_position_m - x`.
    pub engaged_position_m: f64,
    /// Normally closed: the diaphragm spring and its lever.
    pub diaphragm: DiaphragmParams,
    /// Normally closed: the compensation spring on the actuator.
    pub compensation: CompensationParams,
}

/// The diaphragm spring of a normally-closed clutch: its Belleville part between the
/// fulcrum and the pressure plate (the Almen–László law, [`crate::clutch::DiaphragmSpring`])
/// and the fingers' lever.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DiaphragmParams {
    /// Outer diameter `De` of the Belleville part (its load circle on the pressure plate), m.
    pub outer_diameter_m: f64,
    /// Inner diameter `Di` of the Belleville part (the fulcrum on the cover), m.
    pub inner_diameter_m: f64,
    /// Sheet thickness `t`, m.
    pub thickness_m: f64,
    /// Free cone height `h0`, m (`h0 / t > sqrt 2` gives the falling region).
    pub cone_height_m: f64,
    /// Young's modulus `E`, Pa.
    pub youngs_modulus_pa: f64,
    /// Poisson's ratio `nu`.
    pub poisson_ratio: f64,
    /// Release-bearing travel per pressure-plate travel `i_L` (the fingers' lever).
    pub lever_ratio: f64,
}

/// The compensation spring of a normally-closed clutch's actuator
/// ([`crate::clutch::CompensationSpring`]).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CompensationParams {
    /// Its force at dead centre (the engaged rest), N.
    pub preload_n: f64,
    /// Its rate, N/m.
    pub stiffness_n_per_m: f64,
    /// Distance of its pivot from the actuator's travel, m.
    pub offset_m: f64,
}

impl ClutchParams {
    /// The clutch's spring characteristic (for parameters that passed
    /// [`PlantParams::validate`], which checks that it can be built).
    pub fn characteristic(&self) -> Result<ClutchCharacteristic, ConfigError> {
        ClutchCharacteristic::new(self)
    }

    /// Friction capacity at clamp force `normal_n` with coefficient `mu`, N m.
    pub fn capacity_n_m(&self, mu: f64, normal_n: f64) -> f64 {
        mu * self.faces * normal_n * self.mean_radius_m
    }
}

/// Select mechanism: gate positions and the gate interlock.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SelectParams {
    /// Select positions of gates A, B, C (sleeves 0, 1, 2), m, strictly increasing.
    pub gate_positions_m: [f64; 3],
    /// Half width of a gate: the finger is "in" gate g while `|x_sel - gate_g| <= this`, m.
    pub gate_half_width_m: f64,
    /// Shift-neutral window: the selector may cross gates only while `|x_sh| <= this`, and
    /// outside a gate the shift finger is stopped by the gate plate at `+- this`, m.
    pub shift_neutral_window_m: f64,
}

/// Gearbox ratios and layout.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GearParams {
    /// Ratios `i_k = w_input / w_output` of gears 1..=5, strictly descending.
    pub ratios: [f64; 5],
    /// Final drive ratio (output shaft speed / wheel speed).
    pub final_drive_ratio: f64,
    /// Gear engaged when sleeve A, B, C moves to `+x_sh` (0 = side unused).
    pub sleeve_plus_gear: [i32; 3],
    /// Gear engaged when sleeve A, B, C moves to `-x_sh` (0 = side unused).
    pub sleeve_minus_gear: [i32; 3],
}

/// Synchronizer geometry and friction (Lovas 2006 phases). Positions are sleeve travel
/// `s = |x_sh|` from neutral.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SynchronizerParams {
    /// Cone half angle `alpha`, deg. The ring releases from its cone only while
    /// `tan(alpha) > mu_c` (otherwise the cone self-locks); validation asks for a margin,
    /// [`SELF_LOCKING_MARGIN`].
    pub cone_angle_deg: f64,
    /// Cone friction coefficient `mu_c`.
    pub cone_friction: f64,
    /// Mean cone radius, m.
    pub cone_radius_m: f64,
    /// Number of friction cones per synchronizer (1 single, 2 double, 3 triple cone): the
    /// cone torque per N of axial force is `n mu_c R_c / sin(alpha)`.
    pub cone_count: u32,
    /// Detent spring rate (acts on the shift finger around neutral), N/m.
    pub detent_stiffness_n_per_m: f64,
    /// Detent width: triangular detent profile over `|x| < width`, peak at `width/2`, m.
    pub detent_width_m: f64,
    /// Sleeve travel at ring contact (sleeve-to-ring gap), m.
    pub ring_contact_m: f64,
    /// Sleeve travel at which the tips of the sleeve teeth meet the tips of the gear's dog
    /// teeth (sleeve-to-gear gap), m. From here the chamfers ([`Self::dog_teeth`]) guide
    /// the sleeve into a tooth gap or turn it back.
    pub dog_contact_m: f64,
    /// Sleeve travel from which the gear counts as fully engaged, m (beyond the dog
    /// chamfers: [`Self::dog_chamfer_depth_m`] past `dog_contact_m`).
    pub engaged_m: f64,
    /// Nominal engaged position (where the shift actuator rests in gear), m.
    pub gear_position_m: f64,
    /// Sleeve end stop, m.
    pub end_stop_m: f64,
    /// Slip below which the ring counts as synchronized and lets the sleeve index, rad/s
    /// (output-shaft side).
    pub sync_speed_tolerance_rad_s: f64,
    /// Axial force needed to index the ring and pass it (also the residual cone load
    /// during indexing), N.
    pub index_force_n: f64,
    /// Roof (chamfer) angle `beta` of the sleeve teeth, between a chamfer face and the shaft
    /// axis, deg; the blocker ring's and the gear's dog teeth carry the same roof. On the
    /// ring's chamfers the axial force `F` gives the index torque
    /// `T_i = F r (1 - mu_b tan beta) / (mu_b + tan beta)`; the ring blocks while the cone
    /// torque exceeds it. On the dog chamfers it turns the gear towards a tooth gap.
    pub chamfer_angle_deg: f64,
    /// Friction coefficient `mu_b` on the blocker ring's chamfer faces.
    pub chamfer_friction: f64,
    /// Shift linkage (fork, rail, finger) stiffness between the shift actuator and the
    /// sleeve, N/m. The sleeve is light (tens of grams) and taken as massless: it follows
    /// the linkage force, stopped by the blocker ring, the dog chamfers and its end stop.
    pub linkage_stiffness_n_per_m: f64,
    /// Shift linkage damping (structural), N s/m.
    pub linkage_damping_n_s_per_m: f64,
    /// Friction coefficient on dog-tooth faces: loaded flanks (resists shifting out under
    /// torque) and the dog chamfers.
    pub dog_friction: f64,
    /// Pitch radius of the sleeve's teeth, m: where they meet the ring's chamfers and the
    /// gear's dog teeth.
    pub dog_radius_m: f64,
    /// Number of dog teeth on the sleeve and on each gear's clutch body.
    pub dog_teeth: u32,
    /// Circumferential backlash between a sleeve tooth and the gear's tooth gap at the
    /// pitch radius, m: the sleeve enters without touching a chamfer within it.
    pub dog_backlash_m: f64,
    /// Back taper (undercut) `gamma` of the loaded dog flanks, deg: the torque they carry
    /// pulls the sleeve into engagement, so shifting out takes
    /// `T / r (tan gamma + mu) / (1 - mu tan gamma)` (against jumping out of gear).
    pub dog_back_taper_deg: f64,
}

/// A cone releases only while `tan(alpha) > mu_c`; validation asks for
/// `tan(alpha) >= SELF_LOCKING_MARGIN mu_c`, so that a cone whose friction rises by a tenth
/// (static above kinetic friction, the scatter of oiled brass and molybdenum coatings over
/// temperature and wear) still releases.
pub const SELF_LOCKING_MARGIN: f64 = 1.1;

impl SynchronizerParams {
    /// Cone torque per N of axial force while the cone slips,
    /// `n mu_c R_c / sin(alpha)`, m.
    pub fn cone_torque_per_n_m(&self) -> f64 {
        f64::from(self.cone_count) * self.cone_friction * self.cone_radius_m
            / self.cone_angle_deg.to_radians().sin()
    }

    /// Tooth pitch of the dog teeth at the pitch radius, `2 pi r / z`, m.
    pub fn dog_pitch_m(&self) -> f64 {
        std::f64::consts::TAU * self.dog_radius_m / f64::from(self.dog_teeth.max(1))
    }

    /// Axial depth of the dog chamfers, m: from tip contact at `dog_contact_m` until the
    /// flanks overlap, the sleeve slides `(pitch - backlash) / 2` around the pitch circle
    /// against the gear's roofs, `1 / tan(beta)` of that along the axis.
    pub fn dog_chamfer_depth_m(&self) -> f64 {
        0.5 * (self.dog_pitch_m() - self.dog_backlash_m) / self.chamfer_angle_deg.to_radians().tan()
    }
}

/// Shafts (paper eq. 4).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShaftParams {
    /// `J_i`: engine + e-motor + flywheel + pressure plate, kg m^2.
    pub engine_side_inertia_kg_m2: f64,
    /// `J_is`: clutch disc + countershaft + gear wheels referred to it, kg m^2.
    pub input_shaft_inertia_kg_m2: f64,
    /// `J_os`: output shaft + sleeves + differential (without wheels), kg m^2.
    pub output_shaft_inertia_kg_m2: f64,
    /// `B_i`: viscous drag on the engine side, N m s/rad.
    pub engine_side_damping_n_m_s_per_rad: f64,
    /// Torsional stiffness between engaged gear and output shaft (lumped driveline,
    /// referred to the gearbox output), N m/rad.
    pub torsion_stiffness_n_m_per_rad: f64,
    /// Torsional damping of the same spring, N m s/rad.
    pub torsion_damping_n_m_s_per_rad: f64,
}

/// Drag of the gearbox oil on the input shaft (clutch disc, countershaft and the gear
/// wheels it turns), by oil temperature: bearing drag (Palmgren's `(nu n)^(2/3)`) plus
/// churning (Changenet and Velex's `nu^0.21` at low Reynolds numbers), with the oil's
/// kinematic viscosity `nu(T)` by the Walther equation (ASTM D341) through its 40 and
/// 100 degC values, and one speed exponent for both. See [`crate::drag`].
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DragParams {
    /// Oil temperature, degC.
    pub oil_temperature_c: f64,
    /// Kinematic viscosity of the oil at 40 degC, mm^2/s (cSt).
    pub oil_viscosity_40c_mm2_s: f64,
    /// Kinematic viscosity of the oil at 100 degC, mm^2/s (< the 40 degC value).
    pub oil_viscosity_100c_mm2_s: f64,
    /// Oil temperature at which the reference drag torques hold, degC.
    pub reference_temperature_c: f64,
    /// Input-shaft speed at which the reference drag torques hold, rad/s.
    pub reference_speed_rad_s: f64,
    /// Bearing drag at the reference temperature and speed, N m.
    pub bearing_drag_n_m: f64,
    /// Churning (and the other oil-shear) drag at the reference temperature and speed, N m.
    pub churning_drag_n_m: f64,
    /// Exponent of the viscosity ratio in the bearing drag.
    pub bearing_viscosity_exponent: f64,
    /// Exponent of the viscosity ratio in the churning drag.
    pub churning_viscosity_exponent: f64,
    /// Exponent of the speed ratio in both, in (0, 1]: `T ~ |w|^n`.
    pub speed_exponent: f64,
}

/// Longitudinal vehicle with road load `F = a + b v + c v^2`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleParams {
    /// Vehicle mass, kg.
    pub mass_kg: f64,
    /// Wheel rolling radius, m.
    pub wheel_radius_m: f64,
    /// Inertia of all four wheels, kg m^2.
    pub wheel_inertia_kg_m2: f64,
    /// Road-load constant term `a` (rolling), N.
    pub road_load_a_n: f64,
    /// Road-load linear term `b`, N/(m/s).
    pub road_load_b_n_per_mps: f64,
    /// Road-load quadratic term `c` (aero), N/(m/s)^2.
    pub road_load_c_n_per_mps2: f64,
    /// Friction brake force at full brake pedal, N.
    pub brake_force_max_n: f64,
    /// Road grade, % (rise per 100 m of run; positive uphill, negative downhill): the
    /// slope's force `m g sin(atan(grade / 100))` acts on the vehicle. 0 = flat.
    #[serde(default)]
    pub road_grade_percent: f64,
}

/// P2 hybrid torque source on the clutch input side.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PowertrainParams {
    /// Engine full-load torque (flat between idle and the speed limit), N m.
    pub engine_max_torque_n_m: f64,
    /// Engine idle speed: the engine adds torque only above it (below, the P2 disconnect
    /// clutch is taken as open and the e-motor drives alone), rad/s.
    pub engine_idle_rad_s: f64,
    /// Speed limit of engine and e-motor: torque fades to 0 over the last 5 %, rad/s.
    pub speed_limit_rad_s: f64,
    /// E-motor peak torque, N m.
    pub emotor_peak_torque_n_m: f64,
    /// E-motor peak power, W.
    pub emotor_power_w: f64,
    /// Combined torque limit (clutch protection), N m.
    pub combined_max_torque_n_m: f64,
    /// Overrun (engine drag + light regen) torque at zero pedal above idle, N m.
    pub overrun_torque_n_m: f64,
    /// Torque-cut ramp rate: fraction of the demanded torque removed/restored per s, 1/s.
    pub torque_cut_rate_per_s: f64,
    /// Speed control on the TCU's request (during a shift): the
    /// torque source follows the requested speed with this bandwidth, `T = J_i w_b (w_req -
    /// w_c)`, rad/s.
    pub speed_control_bandwidth_rad_s: f64,
    /// Torque limit of that speed loop, both signs (the e-motor drives and brakes), N m.
    pub speed_control_max_torque_n_m: f64,
}

/// Driver: PID on the speed error plus feed-forward of the trace acceleration.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriverParams {
    /// Proportional gain, pedal per m/s of speed error.
    pub kp_per_mps: f64,
    /// Integral gain, pedal per m of integrated error.
    pub ki_per_m: f64,
    /// Derivative gain, pedal per m/s^2 of error rate.
    pub kd_per_mps2: f64,
    /// Feed-forward of the target acceleration, pedal per m/s^2.
    pub kff_per_mps2: f64,
    /// Brake pedal held at standstill when the target is 0 (keeps the car parked), 0..=1.
    pub standstill_brake: f64,
    /// Time constant of the first-order lag through which the driver anticipates the
    /// trace's acceleration (the feed-forward), s; 0 = none. A piecewise-linear trace steps
    /// its acceleration at every point; a foot does not step the pedal with it.
    pub feedforward_time_constant_s: f64,
}

/// Fixed-step integrator.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntegratorParams {
    /// Largest sub-step, s: each tick `dt` is split into `ceil(dt / max_substep_s)` equal
    /// sub-steps.
    pub max_substep_s: f64,
    /// Projected Gauss-Seidel sweeps over the friction contacts per sub-step.
    pub friction_iterations: u32,
    /// Test switch: `false` removes every dissipative term (resistances, damping, linkage
    /// friction, road load, overrun torque) to check energy conservation. Keep `true`.
    pub dissipation: bool,
}

/// The physical range of every numeric parameter, inclusive `(min, max)`, checked by
/// [`PlantParams::validate`]. The bounds are plausible engineering limits for the parts of
/// an AMT actuator and a road vehicle's driveline, generous (one to three decades around
/// the default) but finite, so that no accepted value can overflow the model's arithmetic.
/// Whether an accepted combination can be *stepped* stably at a given rate is a separate
/// question, answered by [`PlantParams::check_step`].
pub mod range {
    /// Actuator supply, V: 1 V up to an 800 V high-voltage bus with margin.
    pub const SUPPLY_V: (f64, f64) = (1.0, 1000.0);
    /// Shared harness resistance, ohm: 0 (an ideal supply) to 1 ohm (far beyond any
    /// harness that could feed a 400 W motor).
    pub const HARNESS_RESISTANCE_OHM: (f64, f64) = (0.0, 1.0);
    /// Ambient temperature, deg C: -40 (cold start) to 150 (beside an exhaust).
    pub const AMBIENT_TEMPERATURE_C: (f64, f64) = (-40.0, 150.0);
    /// Winding-to-ambient thermal resistance, K/W: 0.05 (a liquid-cooled kW motor) to 100
    /// (a micro motor in still air).
    pub const THERMAL_RESISTANCE_K_PER_W: (f64, f64) = (0.05, 100.0);
    /// Thermal time constant, s: 1 (a bare coil) to 1e5 (a motor bolted to a gearbox).
    pub const THERMAL_TIME_CONSTANT_S: (f64, f64) = (1.0, 1e5);
    /// Armature resistance, ohm: 1 mohm (kW motors) to 1 kohm (fine-wire coils).
    pub const RESISTANCE_OHM: (f64, f64) = (1e-3, 1e3);
    /// Armature inductance, H: 1 uH (coreless) to 1 H.
    pub const INDUCTANCE_H: (f64, f64) = (1e-6, 1.0);
    /// Torque constant, N m/A: 1 mN m/A (micro motors) to 10 N m/A (large servos).
    pub const TORQUE_CONSTANT_N_M_PER_A: (f64, f64) = (1e-3, 10.0);
    /// Rotor inertia including the gear train, kg m^2: 1e-7 (the smallest motors that
    /// could work a gearbox linkage) to 0.1 (a kW servo).
    pub const ROTOR_INERTIA_KG_M2: (f64, f64) = (1e-7, 0.1);
    /// Bearing viscous friction of a motor, N m s/rad: 0 to 0.1 (the default is 1e-6).
    pub const MOTOR_VISCOUS_N_M_S_PER_RAD: (f64, f64) = (0.0, 0.1);
    /// Mechanism reduction, m/rad: 1 um/rad (fine screw behind a gear) to 10 mm/rad (a
    /// direct lever).
    pub const RATIO_M_PER_RAD: (f64, f64) = (1e-6, 1e-2);
    /// Translating mass of a linkage, kg: 0 to 50 (forks and rails weigh 0.1-2 kg).
    pub const MOVING_MASS_KG: (f64, f64) = (0.0, 50.0);
    /// Coulomb friction of a linkage, N: 0 to 10 kN (above any actuator's stall force).
    pub const LINKAGE_COULOMB_N: (f64, f64) = (0.0, 1e4);
    /// Viscous drag of a linkage, N s/m: 0 to 1e5.
    pub const LINKAGE_VISCOUS_N_S_PER_M: (f64, f64) = (0.0, 1e5);
    /// Any actuator position (end stops, gates, engaged clutch), m: +-0.5 m (strokes are
    /// mm to cm).
    pub const POSITION_M: (f64, f64) = (-0.5, 0.5);
    /// Penalty contact stiffness, N/m: 1e3 (rubber stop) to 1e10 (steel on steel).
    pub const CONTACT_STIFFNESS_N_PER_M: (f64, f64) = (1e3, 1e10);
    /// Penalty contact damping, N s/m: 0 to 1e7.
    pub const CONTACT_DAMPING_N_S_PER_M: (f64, f64) = (0.0, 1e7);
    /// Clutch clamp force, N: 10 N to 1 MN (passenger cars 3-8 kN, trucks 20-40 kN).
    pub const CLAMP_FORCE_N: (f64, f64) = (10.0, 1e6);
    /// Cushion-spring exponent: 1 (linear) to 4 (strongly progressive).
    pub const CUSHION_EXPONENT: (f64, f64) = (1.0, 4.0);
    /// Release spring rate, N/m: 0 to 1e6.
    pub const RELEASE_SPRING_N_PER_M: (f64, f64) = (0.0, 1e6);
    /// Diaphragm spring diameters, m: 20 mm (a motorcycle clutch's disc springs) to 1 m.
    pub const DIAPHRAGM_DIAMETER_M: (f64, f64) = (0.02, 1.0);
    /// Diaphragm sheet thickness and cone height, m: 0.1 mm to 20 mm (passenger-car
    /// diaphragms are 2-3 mm thick and coned 3-5 mm).
    pub const DIAPHRAGM_SHEET_M: (f64, f64) = (1e-4, 0.02);
    /// Young's modulus, Pa: 1 GPa (plastics) to 1000 GPa (spring steel is 206 GPa).
    pub const YOUNGS_MODULUS_PA: (f64, f64) = (1e9, 1e12);
    /// Poisson's ratio: 0 to 0.49 (0.5 would make `1 - nu^2` meaningless for a solid; steel 0.3).
    pub const POISSON_RATIO: (f64, f64) = (0.0, 0.49);
    /// Diaphragm lever ratio (bearing travel per plate travel): 1 to 20 (cars 3-5).
    pub const LEVER_RATIO: (f64, f64) = (1.0, 20.0);
    /// Compensation spring force at dead centre, N: 0 (none) to 1e5.
    pub const COMPENSATION_PRELOAD_N: (f64, f64) = (0.0, 1e5);
    /// Compensation spring rate, N/m: 0 (constant force) to 1e7.
    pub const COMPENSATION_STIFFNESS_N_PER_M: (f64, f64) = (0.0, 1e7);
    /// Compensation spring pivot offset from the travel, m: 0.1 mm to 0.1 m.
    pub const COMPENSATION_OFFSET_M: (f64, f64) = (1e-4, 0.1);
    /// Shift linkage stiffness, N/m: 1e4 (cable shift) to 1e9 (rigid).
    pub const LINKAGE_STIFFNESS_N_PER_M: (f64, f64) = (1e4, 1e9);
    /// Shift linkage damping, N s/m: 0 to 1e5.
    pub const LINKAGE_DAMPING_N_S_PER_M: (f64, f64) = (0.0, 1e5);
    /// Blocker chamfer angle to the axis, deg: 20 to 80 (roof angles 40-160 deg).
    pub const CHAMFER_ANGLE_DEG: (f64, f64) = (20.0, 80.0);
    /// Speed-control bandwidth of the torque source, rad/s: 0.1 to 1000.
    pub const SPEED_CONTROL_BANDWIDTH_RAD_S: (f64, f64) = (0.1, 1000.0);
    /// Friction coefficients of clutch lining and cone, 0.01 to 2 (dry linings 0.25-0.5).
    pub const FRICTION_COEFFICIENT: (f64, f64) = (0.01, 2.0);
    /// Number of clutch friction faces: 1 to 32 (wet multi-plate packs).
    pub const CLUTCH_FACES: (f64, f64) = (1.0, 32.0);
    /// Friction radii (clutch, cone, dog teeth), m: 1 mm to 1 m.
    pub const RADIUS_M: (f64, f64) = (1e-3, 1.0);
    /// Engaged clutch position and widths/gaps along a travel (gate half width, neutral
    /// window, detent, synchronizer gaps), m: 10 um to 0.5 m.
    pub const TRAVEL_M: (f64, f64) = (1e-5, 0.5);
    /// Gear ratios, 0.1 (overdrive) to 20 (crawler gear).
    pub const GEAR_RATIO: (f64, f64) = (0.1, 20.0);
    /// Final drive ratio, 0.5 to 20.
    pub const FINAL_DRIVE_RATIO: (f64, f64) = (0.5, 20.0);
    /// Synchronizer cone half angle, deg: 1 to 40 (real cones 6-8; one that self-locks,
    /// `tan(alpha) < 1.1 mu`, is refused beside the ranges).
    pub const CONE_ANGLE_DEG: (f64, f64) = (1.0, 40.0);
    /// Back taper of the dog flanks, deg: 0 (straight flanks) to 10.
    pub const BACK_TAPER_DEG: (f64, f64) = (0.0, 10.0);
    /// Friction cones per synchronizer: single, double or triple cone.
    pub const CONE_COUNT: (u32, u32) = (1, 3);
    /// Dog teeth per clutch body: 4 (a motorcycle's dog ring) to 200.
    pub const DOG_TEETH: (u32, u32) = (4, 200);
    /// Detent spring rate, N/m: 0 to 1e7.
    pub const DETENT_STIFFNESS_N_PER_M: (f64, f64) = (0.0, 1e7);
    /// Synchronizer slip thresholds, rad/s: 1e-4 to 1000.
    pub const SLIP_RAD_S: (f64, f64) = (1e-4, 1000.0);
    /// Synchronizer indexing force, N: 0 to 1e5.
    pub const INDEX_FORCE_N: (f64, f64) = (0.0, 1e5);
    /// Dog-flank friction coefficient, 0 to 2.
    pub const DOG_FRICTION: (f64, f64) = (0.0, 2.0);
    /// Shaft inertias, kg m^2: 1e-5 (a single gear wheel) to 1e3 (far above a truck's
    /// flywheel, ~5).
    pub const SHAFT_INERTIA_KG_M2: (f64, f64) = (1e-5, 1e3);
    /// Shaft viscous drag, N m s/rad: 0 to 100 (100 N m s/rad would eat 60 kN m at
    /// 600 rad/s; the default is 0.005).
    pub const SHAFT_DAMPING_N_M_S_PER_RAD: (f64, f64) = (0.0, 100.0);
    /// Driveline torsional stiffness referred to the gearbox output, N m/rad: 1 to 1e7
    /// (lumped drivelines are 1e3-1e5; a solid shaft alone 1e6).
    pub const TORSION_STIFFNESS_N_M_PER_RAD: (f64, f64) = (1.0, 1e7);
    /// Torsional damping of the same spring, N m s/rad: 0 to 1e4.
    pub const TORSION_DAMPING_N_M_S_PER_RAD: (f64, f64) = (0.0, 1e4);
    /// Gearbox oil temperature, degC: -40 (the SAE J306 cold limit of a 75W oil) to 150
    /// (beyond any gearbox's sump).
    pub const OIL_TEMPERATURE_C: (f64, f64) = (-40.0, 150.0);
    /// Kinematic viscosity of a gear oil at 40 or 100 degC, mm^2/s: 1 to 1e4 (SAE J306
    /// grades span about 4-41 mm^2/s at 100 degC, ISO VG 2-1500 at 40 degC).
    pub const OIL_VISCOSITY_MM2_S: (f64, f64) = (1.0, 1e4);
    /// Speed of the reference drag, rad/s: 1 to 2000.
    pub const DRAG_REFERENCE_SPEED_RAD_S: (f64, f64) = (1.0, 2000.0);
    /// Drag torques at the reference, N m: 0 to 100 (a car gearbox has about 1 warm).
    pub const DRAG_TORQUE_N_M: (f64, f64) = (0.0, 100.0);
    /// Viscosity exponents of the drag terms: 0 (no viscosity dependence) to 1 (Couette
    /// shear).
    pub const DRAG_VISCOSITY_EXPONENT: (f64, f64) = (0.0, 1.0);
    /// Speed exponent of the drag: 0.1 to 1 (viscous).
    pub const DRAG_SPEED_EXPONENT: (f64, f64) = (0.1, 1.0);
    /// Vehicle mass, kg: 50 (a motorcycle) to 1e5 (a loaded truck and trailer).
    pub const VEHICLE_MASS_KG: (f64, f64) = (50.0, 1e5);
    /// Road grade, %: -30 to 30 (public roads stay within about 15 %, mountain passes and
    /// ramps reach 25-30 %).
    pub const ROAD_GRADE_PERCENT: (f64, f64) = (-30.0, 30.0);
    /// Wheel rolling radius, m: 0.1 to 1.5.
    pub const WHEEL_RADIUS_M: (f64, f64) = (0.1, 1.5);
    /// Inertia of all wheels, kg m^2: 0 to 1e3.
    pub const WHEEL_INERTIA_KG_M2: (f64, f64) = (0.0, 1e3);
    /// Road-load constant term, N: 0 to 1e5 (a truck's rolling resistance is ~3 kN).
    pub const ROAD_LOAD_A_N: (f64, f64) = (0.0, 1e5);
    /// Road-load linear term, N/(m/s): 0 to 1e3 (coast-down fits give 0-50).
    pub const ROAD_LOAD_B_N_PER_MPS: (f64, f64) = (0.0, 1e3);
    /// Road-load quadratic term, N/(m/s)^2: 0 to 50 (cars ~0.4, trucks ~5).
    pub const ROAD_LOAD_C_N_PER_MPS2: (f64, f64) = (0.0, 50.0);
    /// Friction brake force at full pedal, N: 0 to 1e6.
    pub const BRAKE_FORCE_N: (f64, f64) = (0.0, 1e6);
    /// Torques of the torque source (engine, e-motor, overrun), N m: 0 to 1e4.
    pub const SOURCE_TORQUE_N_M: (f64, f64) = (0.0, 1e4);
    /// Combined torque limit, N m: 1 to 2e4.
    pub const COMBINED_TORQUE_N_M: (f64, f64) = (1.0, 2e4);
    /// Engine idle speed, rad/s: 10 to 500 (100-4800 rpm).
    pub const IDLE_RAD_S: (f64, f64) = (10.0, 500.0);
    /// Speed limit of engine and e-motor, rad/s: 20 to 3000 (e-motors reach ~2100).
    pub const SPEED_LIMIT_RAD_S: (f64, f64) = (20.0, 3000.0);
    /// E-motor peak power, W: 0 to 1 MW.
    pub const EMOTOR_POWER_W: (f64, f64) = (0.0, 1e6);
    /// Torque-cut ramp rate, 1/s: 0.01 (100 s ramp) to 1e4 (0.1 ms ramp).
    pub const TORQUE_CUT_RATE_PER_S: (f64, f64) = (1e-2, 1e4);
    /// Driver gains (pedal per unit of error), 0 to 100.
    pub const DRIVER_GAIN: (f64, f64) = (0.0, 100.0);
    /// Pedal positions, 0 to 1.
    pub const PEDAL: (f64, f64) = (0.0, 1.0);
    /// Driver feed-forward lag, s: none to 5 s.
    pub const FEEDFORWARD_TIME: (f64, f64) = (0.0, 5.0);
    /// Largest integrator sub-step, s: 1 us (a 1 s tick then takes 1e6 sub-steps, the most
    /// `Plant::step` does) to 1 ms (electrical time constants).
    pub const MAX_SUBSTEP_S: (f64, f64) = (1e-6, 1e-3);
    /// Friction sweeps per sub-step: 1 to 64.
    pub const FRICTION_ITERATIONS: (u32, u32) = (1, 64);
}

impl Document for PlantParams {
    const NAME: &'static str = documents::PLANT;
    const DEFAULT_TOML: &'static str = DEFAULT_PLANT_TOML;

    /// Checks ranges and consistency; the error names the offending key
    /// (`shafts.torsion_stiffness_n_m_per_rad: must be in [1, 1e7], got 1e9`).
    ///
    /// Every numeric parameter must lie in its physical range (the constants of [`range`],
    /// which say why each bound is where it is), and the relations between parameters
    /// must hold (stops enclose the gates, synchronizer positions increase, ...). The
    /// tables are checked in turn, each under its own key prefix; the first error found
    /// is returned.
    fn validate(&self) -> Result<(), ConfigError> {
        self.supply.validate("supply")?;
        self.motor.validate_each("motor", MotorParams::validate)?;
        self.mechanism
            .validate_each("mechanism", MechanismParams::validate)?;
        self.contact.validate("contact")?;
        self.clutch.validate("clutch", &self.mechanism.clutch)?;
        self.select.validate("select", &self.mechanism.select)?;
        self.gears.validate("gears")?;
        self.synchronizer.validate("synchronizer")?;
        self.synchronizer
            .validate_travel("synchronizer", &self.select, &self.mechanism.shift)?;
        self.shafts.validate("shafts")?;
        self.drag.validate("drag")?;
        self.vehicle.validate("vehicle")?;
        self.powertrain.validate("powertrain")?;
        self.driver.validate("driver")?;
        self.integrator.validate("integrator")?;
        self.sensors.validate()
    }
}

impl PlantParams {
    /// Output shaft speed per vehicle speed, `i_fd / r_wheel`, rad/m.
    pub(crate) fn output_rad_per_m(&self) -> f64 {
        self.gears.final_drive_ratio / self.vehicle.wheel_radius_m
    }

    /// Output shaft, wheels and car referred to the output shaft,
    /// `J_os + (m r^2 + J_wheels) / i_fd^2`, kg m^2.
    pub(crate) fn output_inertia_kg_m2(&self) -> f64 {
        let v = &self.vehicle;
        let i_fd = self.gears.final_drive_ratio;
        self.shafts.output_shaft_inertia_kg_m2
            + (v.mass_kg * v.wheel_radius_m * v.wheel_radius_m + v.wheel_inertia_kg_m2)
                / (i_fd * i_fd)
    }

    /// Top speed: top gear (the validated ratios descend) at the powertrain's speed
    /// limit, m/s.
    pub(crate) fn top_speed_mps(&self) -> f64 {
        self.powertrain.speed_limit_rad_s / self.gears.ratios[4] / self.output_rad_per_m()
    }

    /// The embedded default plant ([`DEFAULT_PLANT_TOML`]); a test checks that it loads.
    #[allow(clippy::expect_used)] // The embedded file is fixed at build time and tested.
    pub fn default_embedded() -> Self {
        Self::from_toml_str(DEFAULT_PLANT_TOML).expect("embedded config/plant.toml is valid")
    }
}

/// The `(leaf, value, range)` checks of [`in_ranges`] for fields of `section`: each
/// `field => RANGE` checks `section.field` against [`range`]`::RANGE` under the leaf
/// `field`, so that a key cannot name another field than the one checked.
macro_rules! ranges {
    ($section:expr; $($field:ident => $range:ident),+ $(,)?) => {
        [$((stringify!($field), $section.$field, range::$range)),+]
    };
}

/// Checks each `(leaf, value, range)` of the table `table` with [`in_range`], in turn; the
/// error names `table.leaf`.
fn in_ranges(table: &str, checks: &[(&str, f64, (f64, f64))]) -> Result<(), ConfigError> {
    for &(leaf, value, range) in checks {
        in_range(&format!("{table}.{leaf}"), value, range)?;
    }
    Ok(())
}

impl<T> ActuatorSet<T> {
    /// Checks each actuator's value with `validate` as the table `{table}.{name}`
    /// (`motor.clutch`), in the order `[clutch, select, shift]`.
    fn validate_each(
        &self,
        table: &str,
        validate: impl Fn(&T, &str) -> Result<(), ConfigError>,
    ) -> Result<(), ConfigError> {
        for (name, value) in self.named() {
            validate(value, &format!("{table}.{name}"))?;
        }
        Ok(())
    }
}

impl SupplyParams {
    /// Checks the table `table` (`supply`).
    fn validate(&self, table: &str) -> Result<(), ConfigError> {
        in_ranges(
            table,
            &ranges!(self;
                voltage_v => SUPPLY_V,
                nominal_voltage_v => SUPPLY_V,
                harness_resistance_ohm => HARNESS_RESISTANCE_OHM,
                ambient_temperature_c => AMBIENT_TEMPERATURE_C,
            ),
        )
    }
}

impl MotorParams {
    /// Checks the table `table` (`motor.clutch`).
    fn validate(&self, table: &str) -> Result<(), ConfigError> {
        in_ranges(
            table,
            &ranges!(self;
                resistance_ohm => RESISTANCE_OHM,
                inductance_h => INDUCTANCE_H,
                torque_constant_n_m_per_a => TORQUE_CONSTANT_N_M_PER_A,
                thermal_resistance_k_per_w => THERMAL_RESISTANCE_K_PER_W,
                thermal_time_constant_s => THERMAL_TIME_CONSTANT_S,
                rotor_inertia_kg_m2 => ROTOR_INERTIA_KG_M2,
                viscous_friction_n_m_s_per_rad => MOTOR_VISCOUS_N_M_S_PER_RAD,
            ),
        )
    }
}

impl MechanismParams {
    /// Checks the table `table` (`mechanism.clutch`): the ranges, then the stops' order.
    fn validate(&self, table: &str) -> Result<(), ConfigError> {
        in_ranges(
            table,
            &ranges!(self;
                ratio_m_per_rad => RATIO_M_PER_RAD,
                moving_mass_kg => MOVING_MASS_KG,
                coulomb_friction_n => LINKAGE_COULOMB_N,
                viscous_friction_n_s_per_m => LINKAGE_VISCOUS_N_S_PER_M,
                stop_min_m => POSITION_M,
                stop_max_m => POSITION_M,
            ),
        )?;
        if self.stop_max_m <= self.stop_min_m {
            return Err(ConfigError::invalid(
                format!("{table}.stop_max_m"),
                "must be > stop_min_m",
            ));
        }
        Ok(())
    }
}

impl ContactParams {
    /// Checks the table `table` (`contact`).
    fn validate(&self, table: &str) -> Result<(), ConfigError> {
        in_ranges(
            table,
            &ranges!(self;
                stiffness_n_per_m => CONTACT_STIFFNESS_N_PER_M,
                damping_n_s_per_m => CONTACT_DAMPING_N_S_PER_M,
            ),
        )
    }
}

impl ClutchParams {
    /// Checks the table `table` (`clutch`): ranges, friction coefficients in order, the
    /// kiss point below the engaged position and both inside the clutch actuator's
    /// `mechanism` stops, the diaphragm and compensation springs, and (normally closed)
    /// that the diaphragm reaches the clamp load and closes the unpowered clutch.
    fn validate(&self, table: &str, mechanism: &MechanismParams) -> Result<(), ConfigError> {
        let key = |leaf: &str| format!("{table}.{leaf}");
        in_ranges(
            table,
            &ranges!(self;
                kiss_point_m => TRAVEL_M,
                clamp_force_n => CLAMP_FORCE_N,
                cushion_exponent => CUSHION_EXPONENT,
                release_spring_n_per_m => RELEASE_SPRING_N_PER_M,
                mu_static => FRICTION_COEFFICIENT,
                mu_kinetic => FRICTION_COEFFICIENT,
            ),
        )?;
        if self.mu_kinetic > self.mu_static {
            return Err(ConfigError::invalid(
                key("mu_kinetic"),
                format!("must be <= {}", key("mu_static")),
            ));
        }
        in_ranges(
            table,
            &ranges!(self;
                faces => CLUTCH_FACES,
                mean_radius_m => RADIUS_M,
                engaged_position_m => TRAVEL_M,
            ),
        )?;
        self.validate_travel(table, mechanism)?;
        self.diaphragm.validate(&key("diaphragm"))?;
        self.compensation.validate(&key("compensation"))?;
        let characteristic = self.characteristic()?;
        // A compensation spring stronger than the diaphragm somewhere would hold the
        // unpowered actuator open there: the clutch would no longer be normally closed,
        // and the safe state (docs/plant.md) relies on it closing.
        match characteristic.stays_open_at_m(mechanism.stop_min_m) {
            Some(x) => Err(ConfigError::invalid(
                key("compensation.preload_n"),
                format!(
                    "the compensation spring overpowers the diaphragm at travel {:.2} mm: the unpowered clutch would not close",
                    x * 1e3
                ),
            )),
            None => Ok(()),
        }
    }

    /// The kiss point below the engaged position (one coordinate for both concepts: the
    /// actuator's travel counts towards engagement) by at least the smallest travel, both
    /// inside the actuator's stops, and the released stop at or below 0.
    fn validate_travel(&self, table: &str, mechanism: &MechanismParams) -> Result<(), ConfigError> {
        let key = |leaf: &str| format!("{table}.{leaf}");
        let (kiss, engaged) = (self.kiss_point_m, self.engaged_position_m);
        if engaged - kiss < range::TRAVEL_M.0 {
            return Err(ConfigError::invalid(
                key("kiss_point_m"),
                format!(
                    "must be below {} by at least {} m, got {kiss} against {engaged}",
                    key("engaged_position_m"),
                    range::TRAVEL_M.0
                ),
            ));
        }
        let inside = |x: f64| x >= mechanism.stop_min_m && x < mechanism.stop_max_m;
        if !(inside(engaged) && inside(kiss) && mechanism.stop_min_m <= 0.0) {
            return Err(ConfigError::invalid(
                key("engaged_position_m"),
                "engaged position and kiss point must lie inside mechanism.clutch.stop_min_m..stop_max_m (and stop_min_m <= 0)",
            ));
        }
        Ok(())
    }
}

impl DiaphragmParams {
    /// Checks the table `table` (`clutch.diaphragm`): ranges, and `De > Di`.
    fn validate(&self, table: &str) -> Result<(), ConfigError> {
        in_ranges(
            table,
            &ranges!(self;
                outer_diameter_m => DIAPHRAGM_DIAMETER_M,
                inner_diameter_m => DIAPHRAGM_DIAMETER_M,
                thickness_m => DIAPHRAGM_SHEET_M,
                cone_height_m => DIAPHRAGM_SHEET_M,
                youngs_modulus_pa => YOUNGS_MODULUS_PA,
                poisson_ratio => POISSON_RATIO,
                lever_ratio => LEVER_RATIO,
            ),
        )?;
        // The K1 factor needs a ring: De / Di > 1 (and not a sliver the formula cannot
        // resolve).
        if self.outer_diameter_m <= 1.01 * self.inner_diameter_m {
            return Err(ConfigError::invalid(
                format!("{table}.outer_diameter_m"),
                format!("must be > 1.01 * {table}.inner_diameter_m"),
            ));
        }
        Ok(())
    }
}

impl CompensationParams {
    /// Checks the table `table` (`clutch.compensation`).
    fn validate(&self, table: &str) -> Result<(), ConfigError> {
        in_ranges(
            table,
            &ranges!(self;
                preload_n => COMPENSATION_PRELOAD_N,
                stiffness_n_per_m => COMPENSATION_STIFFNESS_N_PER_M,
                offset_m => COMPENSATION_OFFSET_M,
            ),
        )
    }
}

impl SelectParams {
    /// Checks the table `table` (`select`): ranges, gates apart, and the select
    /// actuator's `mechanism` stops around every gate.
    fn validate(&self, table: &str, mechanism: &MechanismParams) -> Result<(), ConfigError> {
        let half = self.gate_half_width_m;
        in_ranges(
            table,
            &ranges!(self;
                gate_half_width_m => TRAVEL_M,
                shift_neutral_window_m => TRAVEL_M,
            ),
        )?;
        let gates = &self.gate_positions_m;
        for (g, p) in gates.iter().enumerate() {
            in_range(
                &format!("{table}.gate_positions_m[{g}]"),
                *p,
                range::POSITION_M,
            )?;
        }
        if gates.windows(2).any(|w| w[1] - w[0] <= 2.0 * half) {
            return Err(ConfigError::invalid(
                format!("{table}.gate_positions_m"),
                "gates must be strictly increasing and more than 2 * gate_half_width_m apart",
            ));
        }
        if gates[0] - half < mechanism.stop_min_m || gates[2] + half > mechanism.stop_max_m {
            return Err(ConfigError::invalid(
                "mechanism.select.stop_min_m",
                "end stops must enclose every gate",
            ));
        }
        Ok(())
    }
}

impl GearParams {
    /// Ratio of gear `gear` (1..=5), `None` for neutral (0) or an unused sleeve side.
    pub(crate) fn ratio(&self, gear: i32) -> Option<f64> {
        usize::try_from(gear)
            .ok()
            .and_then(|k| k.checked_sub(1))
            .and_then(|k| self.ratios.get(k))
            .copied()
    }

    /// The sleeve that carries `gear` and its side (`+1`: `sleeve_plus_gear`, `-1`:
    /// `sleeve_minus_gear`), the first found.
    pub(crate) fn sleeve_side(&self, gear: i32) -> Option<(usize, f64)> {
        (0..3).find_map(|g| {
            if self.sleeve_plus_gear[g] == gear {
                Some((g, 1.0))
            } else if self.sleeve_minus_gear[g] == gear {
                Some((g, -1.0))
            } else {
                None
            }
        })
    }

    /// Checks the table `table` (`gears`): ratios in range and descending, and every gear
    /// on exactly one sleeve side.
    fn validate(&self, table: &str) -> Result<(), ConfigError> {
        for (k, ratio) in self.ratios.iter().enumerate() {
            in_range(&format!("{table}.ratios[{k}]"), *ratio, range::GEAR_RATIO)?;
        }
        if self.ratios.windows(2).any(|w| w[1] >= w[0]) {
            return Err(ConfigError::invalid(
                format!("{table}.ratios"),
                "must be strictly descending (gear 1 lowest)",
            ));
        }
        in_ranges(
            table,
            &ranges!(self; final_drive_ratio => FINAL_DRIVE_RATIO),
        )?;
        self.validate_sleeve_sides(table)
    }

    /// Every entry of `sleeve_plus_gear` and `sleeve_minus_gear` is a gear 0..=5 (0: the
    /// side is unused), and each gear 1..=5 sits on exactly one side.
    fn validate_sleeve_sides(&self, table: &str) -> Result<(), ConfigError> {
        let mut seen = [0u32; 6];
        for (leaf, list) in [
            ("sleeve_plus_gear", &self.sleeve_plus_gear),
            ("sleeve_minus_gear", &self.sleeve_minus_gear),
        ] {
            for &gear in list.iter() {
                let slot = usize::try_from(gear).ok().and_then(|i| seen.get_mut(i));
                match slot {
                    Some(n) => *n += 1,
                    None => {
                        return Err(ConfigError::invalid(
                            format!("{table}.{leaf}"),
                            format!("gear {gear} is not in 0..=5"),
                        ));
                    }
                }
            }
        }
        if seen[1..].iter().any(|&n| n != 1) {
            return Err(ConfigError::invalid(
                format!("{table}.sleeve_plus_gear"),
                "each gear 1..=5 must sit on exactly one sleeve side",
            ));
        }
        Ok(())
    }
}

impl SynchronizerParams {
    /// Checks the table `table` (`synchronizer`): the ranges of the cone, detent, slip
    /// threshold, blocker ring, linkage and dog teeth; a cone that does not self-lock
    /// ([`Self::validate_cone_release`]); a tooth gap wider than the backlash. The positions
    /// along the travel: [`Self::validate_travel`].
    fn validate(&self, table: &str) -> Result<(), ConfigError> {
        in_ranges(
            table,
            &ranges!(self;
                cone_angle_deg => CONE_ANGLE_DEG,
                cone_friction => FRICTION_COEFFICIENT,
                cone_radius_m => RADIUS_M,
                detent_stiffness_n_per_m => DETENT_STIFFNESS_N_PER_M,
                sync_speed_tolerance_rad_s => SLIP_RAD_S,
            ),
        )?;
        whole_in_range(
            &format!("{table}.cone_count"),
            self.cone_count,
            range::CONE_COUNT,
        )?;
        self.validate_cone_release(table)?;
        in_ranges(
            table,
            &ranges!(self;
                index_force_n => INDEX_FORCE_N,
                dog_friction => DOG_FRICTION,
                chamfer_angle_deg => CHAMFER_ANGLE_DEG,
                chamfer_friction => DOG_FRICTION,
                linkage_stiffness_n_per_m => LINKAGE_STIFFNESS_N_PER_M,
                linkage_damping_n_s_per_m => LINKAGE_DAMPING_N_S_PER_M,
                dog_radius_m => RADIUS_M,
                dog_backlash_m => TRAVEL_M,
                dog_back_taper_deg => BACK_TAPER_DEG,
            ),
        )?;
        whole_in_range(
            &format!("{table}.dog_teeth"),
            self.dog_teeth,
            range::DOG_TEETH,
        )?;
        if self.dog_backlash_m >= self.dog_pitch_m() {
            return Err(ConfigError::invalid(
                format!("{table}.dog_backlash_m"),
                format!(
                    "must be < the dog tooth pitch 2 pi {table}.dog_radius_m / {table}.dog_teeth = {} m",
                    self.dog_pitch_m()
                ),
            ));
        }
        Ok(())
    }

    /// The cone must release once the axial force is gone: a wedged ring is pushed off by
    /// `N (sin alpha - mu cos alpha)`, so `tan(alpha) > mu`, here with the margin
    /// [`SELF_LOCKING_MARGIN`]. The error names the angle and the friction.
    fn validate_cone_release(&self, table: &str) -> Result<(), ConfigError> {
        let tan_alpha = self.cone_angle_deg.to_radians().tan();
        let needed = SELF_LOCKING_MARGIN * self.cone_friction;
        if tan_alpha < needed {
            return Err(ConfigError::invalid(
                format!("{table}.cone_angle_deg"),
                format!(
                    "the cone self-locks: tan({} deg) = {tan_alpha:.4} must be >= \
                     {SELF_LOCKING_MARGIN} x {table}.cone_friction = {needed:.4} (the ring \
                     would stay wedged on its cone)",
                    self.cone_angle_deg
                ),
            ));
        }
        Ok(())
    }

    /// The positions along the sleeve travel (detent, ring, dogs, engaged, rest, end stop)
    /// in range and increasing; the `select` neutral window inside the detent; the shift
    /// actuator's `shift_mechanism` stops outside the sleeve's end stops.
    fn validate_travel(
        &self,
        table: &str,
        select: &SelectParams,
        shift_mechanism: &MechanismParams,
    ) -> Result<(), ConfigError> {
        let key = |leaf: &str| format!("{table}.{leaf}");
        let order = [
            ("detent_width_m", self.detent_width_m),
            ("ring_contact_m", self.ring_contact_m),
            ("dog_contact_m", self.dog_contact_m),
            ("engaged_m", self.engaged_m),
            ("gear_position_m", self.gear_position_m),
            ("end_stop_m", self.end_stop_m),
        ];
        for (leaf, v) in order {
            in_range(&key(leaf), v, range::TRAVEL_M)?;
        }
        for w in order.windows(2) {
            let ((before, a), (leaf, b)) = (w[0], w[1]);
            if b <= a {
                return Err(ConfigError::invalid(
                    key(leaf),
                    format!(
                        "must be > {} (positions along the sleeve travel must increase)",
                        key(before)
                    ),
                ));
            }
        }
        let flanks_m = self.dog_contact_m + self.dog_chamfer_depth_m();
        if flanks_m >= self.engaged_m {
            return Err(ConfigError::invalid(
                key("engaged_m"),
                format!(
                    "must be > {} + the dog chamfer depth (pitch - backlash) / (2 tan beta) \
                     = {flanks_m} m (see {}, {}, {})",
                    key("dog_contact_m"),
                    key("dog_teeth"),
                    key("dog_backlash_m"),
                    key("chamfer_angle_deg")
                ),
            ));
        }
        if select.shift_neutral_window_m > self.detent_width_m {
            return Err(ConfigError::invalid(
                "select.shift_neutral_window_m",
                format!("must be <= {}", key("detent_width_m")),
            ));
        }
        if shift_mechanism.stop_min_m > -self.end_stop_m
            || shift_mechanism.stop_max_m < self.end_stop_m
        {
            return Err(ConfigError::invalid(
                "mechanism.shift.stop_max_m",
                format!("shift stops must not be inside +- {}", key("end_stop_m")),
            ));
        }
        Ok(())
    }
}

impl ShaftParams {
    /// Checks the table `table` (`shafts`).
    fn validate(&self, table: &str) -> Result<(), ConfigError> {
        in_ranges(
            table,
            &ranges!(self;
                engine_side_inertia_kg_m2 => SHAFT_INERTIA_KG_M2,
                input_shaft_inertia_kg_m2 => SHAFT_INERTIA_KG_M2,
                output_shaft_inertia_kg_m2 => SHAFT_INERTIA_KG_M2,
                engine_side_damping_n_m_s_per_rad => SHAFT_DAMPING_N_M_S_PER_RAD,
                torsion_stiffness_n_m_per_rad => TORSION_STIFFNESS_N_M_PER_RAD,
                torsion_damping_n_m_s_per_rad => TORSION_DAMPING_N_M_S_PER_RAD,
            ),
        )
    }
}

impl DragParams {
    /// Checks the table `table` (`drag`): ranges, and the oil thinner at 100 than at
    /// 40 degC (the Walther fit needs it).
    fn validate(&self, table: &str) -> Result<(), ConfigError> {
        in_ranges(
            table,
            &ranges!(self;
                oil_temperature_c => OIL_TEMPERATURE_C,
                oil_viscosity_40c_mm2_s => OIL_VISCOSITY_MM2_S,
                oil_viscosity_100c_mm2_s => OIL_VISCOSITY_MM2_S,
                reference_temperature_c => OIL_TEMPERATURE_C,
                reference_speed_rad_s => DRAG_REFERENCE_SPEED_RAD_S,
                bearing_drag_n_m => DRAG_TORQUE_N_M,
                churning_drag_n_m => DRAG_TORQUE_N_M,
                bearing_viscosity_exponent => DRAG_VISCOSITY_EXPONENT,
                churning_viscosity_exponent => DRAG_VISCOSITY_EXPONENT,
                speed_exponent => DRAG_SPEED_EXPONENT,
            ),
        )?;
        if self.oil_viscosity_100c_mm2_s >= self.oil_viscosity_40c_mm2_s {
            return Err(ConfigError::invalid(
                format!("{table}.oil_viscosity_100c_mm2_s"),
                format!("must be < {table}.oil_viscosity_40c_mm2_s (oil thins as it warms)"),
            ));
        }
        Ok(())
    }
}

impl VehicleParams {
    /// Checks the table `table` (`vehicle`).
    fn validate(&self, table: &str) -> Result<(), ConfigError> {
        in_ranges(
            table,
            &ranges!(self;
                mass_kg => VEHICLE_MASS_KG,
                wheel_radius_m => WHEEL_RADIUS_M,
                wheel_inertia_kg_m2 => WHEEL_INERTIA_KG_M2,
                road_load_a_n => ROAD_LOAD_A_N,
                road_load_b_n_per_mps => ROAD_LOAD_B_N_PER_MPS,
                road_load_c_n_per_mps2 => ROAD_LOAD_C_N_PER_MPS2,
                brake_force_max_n => BRAKE_FORCE_N,
                road_grade_percent => ROAD_GRADE_PERCENT,
            ),
        )
    }
}

impl PowertrainParams {
    /// Checks the table `table` (`powertrain`): ranges, and the speed limit above idle.
    fn validate(&self, table: &str) -> Result<(), ConfigError> {
        in_ranges(
            table,
            &ranges!(self;
                engine_max_torque_n_m => SOURCE_TORQUE_N_M,
                engine_idle_rad_s => IDLE_RAD_S,
                speed_limit_rad_s => SPEED_LIMIT_RAD_S,
            ),
        )?;
        if self.speed_limit_rad_s <= self.engine_idle_rad_s {
            return Err(ConfigError::invalid(
                format!("{table}.speed_limit_rad_s"),
                "must be > engine_idle_rad_s",
            ));
        }
        in_ranges(
            table,
            &ranges!(self;
                emotor_peak_torque_n_m => SOURCE_TORQUE_N_M,
                emotor_power_w => EMOTOR_POWER_W,
                combined_max_torque_n_m => COMBINED_TORQUE_N_M,
                overrun_torque_n_m => SOURCE_TORQUE_N_M,
                torque_cut_rate_per_s => TORQUE_CUT_RATE_PER_S,
                speed_control_bandwidth_rad_s => SPEED_CONTROL_BANDWIDTH_RAD_S,
                speed_control_max_torque_n_m => SOURCE_TORQUE_N_M,
            ),
        )
    }
}

impl DriverParams {
    /// Checks the table `table` (`driver`).
    fn validate(&self, table: &str) -> Result<(), ConfigError> {
        in_ranges(
            table,
            &ranges!(self;
                kp_per_mps => DRIVER_GAIN,
                ki_per_m => DRIVER_GAIN,
                kd_per_mps2 => DRIVER_GAIN,
                kff_per_mps2 => DRIVER_GAIN,
                standstill_brake => PEDAL,
                feedforward_time_constant_s => FEEDFORWARD_TIME,
            ),
        )
    }
}

impl IntegratorParams {
    /// Checks the table `table` (`integrator`).
    fn validate(&self, table: &str) -> Result<(), ConfigError> {
        in_ranges(table, &ranges!(self; max_substep_s => MAX_SUBSTEP_S))?;
        whole_in_range(
            &format!("{table}.friction_iterations"),
            self.friction_iterations,
            range::FRICTION_ITERATIONS,
        )
    }
}
