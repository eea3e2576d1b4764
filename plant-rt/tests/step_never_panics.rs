//! Property: `Plant::step` never panics and keeps every state finite, for any accepted
//! configuration that `PlantParams::check_step` passes at 1 kHz and any inputs — voltages
//! that are NaN, +-inf or far outside the supply included, torque cut toggling, invalid
//! ticks mixed in, fixed pedals (NaN included) or the driver following a constant target or
//! the FTP-75 cycle.
//!
//! Configurations are the embedded parameters with every numeric value perturbed by a
//! random factor (log-uniform, one to two decades each way; geometry scaled as a whole so
//! that its ordering holds), clamped into its documented range. Those that `validate` or
//! `check_step` refuse are discarded by `prop_assume!`.

use amt_core::ClutchConcept;
use amt_core::config::Document;
use plant_rt::params::range;
use plant_rt::{
    DriverMode, InitialCondition, Pedals, Plant, PlantInputs, PlantParams, PlantState, SpeedTrace,
};
use proptest::prelude::*;

/// Plant tick, s (the HIL rate at which `check_step` must pass).
const DT: f64 = 1e-3;

/// Random numbers in [0, 1) that drive the perturbation, consumed in order.
struct Draw<'a>(std::slice::Iter<'a, f64>);

impl Draw<'_> {
    fn unit(&mut self) -> f64 {
        self.0.next().copied().unwrap_or(0.5)
    }
    /// `x` times a log-uniform factor in `[1/spread, spread]`, clamped into `range`.
    fn scale(&mut self, x: f64, spread: f64, (lo, hi): (f64, f64)) -> f64 {
        let factor = spread.powf(2.0 * self.unit() - 1.0);
        (x * factor).clamp(lo, hi)
    }
    /// Like `scale`, but zero one time in five (for terms that may vanish).
    fn scale_or_zero(&mut self, x: f64, spread: f64, range: (f64, f64)) -> f64 {
        let v = self.scale(x, spread, range);
        if self.unit() < 0.2 { range.0 } else { v }
    }
}

/// Number of random numbers `perturb` may consume (spare ones are ignored).
const DRAWS: usize = 128;

fn perturb(p: &mut PlantParams, u: &[f64]) {
    let mut d = Draw(u.iter());
    use range as r;
    p.supply.voltage_v = d.scale(p.supply.voltage_v, 4.0, r::SUPPLY_V);
    p.supply.harness_resistance_ohm = d.scale_or_zero(
        p.supply.harness_resistance_ohm,
        10.0,
        r::HARNESS_RESISTANCE_OHM,
    );
    p.supply.ambient_temperature_c = r::AMBIENT_TEMPERATURE_C.0
        + d.unit() * (r::AMBIENT_TEMPERATURE_C.1 - r::AMBIENT_TEMPERATURE_C.0);
    for m in [&mut p.motor.clutch, &mut p.motor.select, &mut p.motor.shift] {
        m.resistance_ohm = d.scale(m.resistance_ohm, 10.0, r::RESISTANCE_OHM);
        m.inductance_h = d.scale(m.inductance_h, 10.0, r::INDUCTANCE_H);
        m.torque_constant_n_m_per_a = d.scale(
            m.torque_constant_n_m_per_a,
            10.0,
            r::TORQUE_CONSTANT_N_M_PER_A,
        );
        m.rotor_inertia_kg_m2 = d.scale(m.rotor_inertia_kg_m2, 10.0, r::ROTOR_INERTIA_KG_M2);
        m.thermal_resistance_k_per_w = d.scale(
            m.thermal_resistance_k_per_w,
            30.0,
            r::THERMAL_RESISTANCE_K_PER_W,
        );
        // Down to the 1 s minimum, so that a fuzzed run heats the windings noticeably.
        m.thermal_time_constant_s = d.scale(
            m.thermal_time_constant_s,
            1000.0,
            r::THERMAL_TIME_CONSTANT_S,
        );
        m.viscous_friction_n_m_s_per_rad = d.scale_or_zero(
            m.viscous_friction_n_m_s_per_rad,
            100.0,
            r::MOTOR_VISCOUS_N_M_S_PER_RAD,
        );
    }
    for m in [
        &mut p.mechanism.clutch,
        &mut p.mechanism.select,
        &mut p.mechanism.shift,
    ] {
        m.ratio_m_per_rad = d.scale(m.ratio_m_per_rad, 3.0, r::RATIO_M_PER_RAD);
        m.moving_mass_kg = d.scale_or_zero(m.moving_mass_kg, 10.0, r::MOVING_MASS_KG);
        m.coulomb_friction_n = d.scale_or_zero(m.coulomb_friction_n, 10.0, r::LINKAGE_COULOMB_N);
        m.viscous_friction_n_s_per_m = d.scale_or_zero(
            m.viscous_friction_n_s_per_m,
            10.0,
            r::LINKAGE_VISCOUS_N_S_PER_M,
        );
    }
    p.contact.stiffness_n_per_m = d.scale(
        p.contact.stiffness_n_per_m,
        30.0,
        r::CONTACT_STIFFNESS_N_PER_M,
    );
    p.contact.damping_n_s_per_m = d.scale_or_zero(
        p.contact.damping_n_s_per_m,
        10.0,
        r::CONTACT_DAMPING_N_S_PER_M,
    );

    let c = &mut p.clutch;
    // One in three normally open; a normally-closed diaphragm reaches 4.35 kN at most, so
    // its clamp load is only scaled down (and the compensation spring with it, which keeps
    // the clutch closing unpowered in most draws; validation refuses the others).
    if d.unit() < 1.0 / 3.0 {
        c.concept = ClutchConcept::NormallyOpen;
        c.clamp_force_n = d.scale(c.clamp_force_n, 10.0, r::CLAMP_FORCE_N);
    } else {
        let factor = 0.3 + 0.7 * d.unit();
        c.clamp_force_n *= factor;
        c.compensation.preload_n *= factor;
        c.diaphragm.lever_ratio = d.scale(c.diaphragm.lever_ratio, 1.5, r::LEVER_RATIO);
    }
    c.cushion_exponent = d.scale(c.cushion_exponent, 2.0, r::CUSHION_EXPONENT);
    c.release_spring_n_per_m =
        d.scale_or_zero(c.release_spring_n_per_m, 10.0, r::RELEASE_SPRING_N_PER_M);
    c.kiss_point_m = (0.05 + 0.85 * d.unit()) * c.engaged_position_m;
    c.mu_kinetic = d.scale(c.mu_kinetic, 3.0, r::FRICTION_COEFFICIENT);
    c.mu_static = d
        .scale(c.mu_static, 3.0, r::FRICTION_COEFFICIENT)
        .max(c.mu_kinetic);
    c.faces = (1.0 + (d.unit() * 8.0).floor()).min(r::CLUTCH_FACES.1);
    c.mean_radius_m = d.scale(c.mean_radius_m, 2.0, r::RADIUS_M);

    let ratio_scale = d.scale(1.0, 2.0, (0.5, 2.0));
    for ratio in &mut p.gears.ratios {
        *ratio *= ratio_scale;
    }
    p.gears.final_drive_ratio = d.scale(p.gears.final_drive_ratio, 2.0, r::FINAL_DRIVE_RATIO);

    let y = &mut p.synchronizer;
    y.cone_angle_deg = d.scale(y.cone_angle_deg, 3.0, r::CONE_ANGLE_DEG);
    y.cone_friction = d.scale(y.cone_friction, 3.0, r::FRICTION_COEFFICIENT);
    y.cone_radius_m = d.scale(y.cone_radius_m, 3.0, r::RADIUS_M);
    y.detent_stiffness_n_per_m = d.scale_or_zero(
        y.detent_stiffness_n_per_m,
        10.0,
        r::DETENT_STIFFNESS_N_PER_M,
    );
    y.sync_speed_tolerance_rad_s = d.scale(y.sync_speed_tolerance_rad_s, 10.0, r::SLIP_RAD_S);
    y.cone_count = (1.0 + (d.unit() * 3.0).floor()).min(3.0) as u32;
    y.index_force_n = d.scale_or_zero(y.index_force_n, 10.0, r::INDEX_FORCE_N);
    y.dog_friction = d.scale_or_zero(y.dog_friction, 10.0, r::DOG_FRICTION);
    y.dog_radius_m = d.scale(y.dog_radius_m, 3.0, r::RADIUS_M);
    y.chamfer_angle_deg = d.scale(y.chamfer_angle_deg, 1.4, r::CHAMFER_ANGLE_DEG);
    y.chamfer_friction = d.scale_or_zero(y.chamfer_friction, 3.0, r::DOG_FRICTION);
    y.dog_teeth = (8.0 + (d.unit() * 80.0).floor()) as u32;
    y.dog_backlash_m = d.scale(y.dog_backlash_m, 3.0, r::TRAVEL_M);
    y.linkage_stiffness_n_per_m = d.scale(
        y.linkage_stiffness_n_per_m,
        30.0,
        r::LINKAGE_STIFFNESS_N_PER_M,
    );
    y.linkage_damping_n_s_per_m = d.scale_or_zero(
        y.linkage_damping_n_s_per_m,
        10.0,
        r::LINKAGE_DAMPING_N_S_PER_M,
    );

    let h = &mut p.shafts;
    h.engine_side_inertia_kg_m2 =
        d.scale(h.engine_side_inertia_kg_m2, 20.0, r::SHAFT_INERTIA_KG_M2);
    h.input_shaft_inertia_kg_m2 =
        d.scale(h.input_shaft_inertia_kg_m2, 20.0, r::SHAFT_INERTIA_KG_M2);
    h.output_shaft_inertia_kg_m2 =
        d.scale(h.output_shaft_inertia_kg_m2, 20.0, r::SHAFT_INERTIA_KG_M2);
    h.engine_side_damping_n_m_s_per_rad = d.scale_or_zero(
        h.engine_side_damping_n_m_s_per_rad,
        100.0,
        r::SHAFT_DAMPING_N_M_S_PER_RAD,
    );
    let o = &mut p.drag;
    o.oil_temperature_c = -40.0 + 190.0 * d.unit();
    o.bearing_drag_n_m = d.scale_or_zero(o.bearing_drag_n_m, 10.0, r::DRAG_TORQUE_N_M);
    o.churning_drag_n_m = d.scale_or_zero(o.churning_drag_n_m, 10.0, r::DRAG_TORQUE_N_M);
    o.speed_exponent = d.scale(o.speed_exponent, 1.5, r::DRAG_SPEED_EXPONENT);
    h.torsion_stiffness_n_m_per_rad = d.scale(
        h.torsion_stiffness_n_m_per_rad,
        100.0,
        r::TORSION_STIFFNESS_N_M_PER_RAD,
    );
    h.torsion_damping_n_m_s_per_rad = d.scale_or_zero(
        h.torsion_damping_n_m_s_per_rad,
        30.0,
        r::TORSION_DAMPING_N_M_S_PER_RAD,
    );

    let v = &mut p.vehicle;
    v.mass_kg = d.scale(v.mass_kg, 30.0, r::VEHICLE_MASS_KG);
    v.wheel_radius_m = d.scale(v.wheel_radius_m, 2.0, r::WHEEL_RADIUS_M);
    v.wheel_inertia_kg_m2 = d.scale_or_zero(v.wheel_inertia_kg_m2, 10.0, r::WHEEL_INERTIA_KG_M2);
    v.road_load_a_n = d.scale_or_zero(v.road_load_a_n, 30.0, r::ROAD_LOAD_A_N);
    v.road_load_b_n_per_mps =
        d.scale_or_zero(v.road_load_b_n_per_mps, 100.0, r::ROAD_LOAD_B_N_PER_MPS);
    v.road_load_c_n_per_mps2 =
        d.scale_or_zero(v.road_load_c_n_per_mps2, 30.0, r::ROAD_LOAD_C_N_PER_MPS2);
    v.brake_force_max_n = d.scale_or_zero(v.brake_force_max_n, 10.0, r::BRAKE_FORCE_N);

    let t = &mut p.powertrain;
    t.engine_max_torque_n_m = d.scale_or_zero(t.engine_max_torque_n_m, 10.0, r::SOURCE_TORQUE_N_M);
    t.engine_idle_rad_s = d.scale(t.engine_idle_rad_s, 2.0, r::IDLE_RAD_S);
    t.speed_limit_rad_s = d
        .scale(t.speed_limit_rad_s, 3.0, r::SPEED_LIMIT_RAD_S)
        .max(1.5 * t.engine_idle_rad_s);
    t.emotor_peak_torque_n_m =
        d.scale_or_zero(t.emotor_peak_torque_n_m, 10.0, r::SOURCE_TORQUE_N_M);
    t.emotor_power_w = d.scale_or_zero(t.emotor_power_w, 10.0, r::EMOTOR_POWER_W);
    t.combined_max_torque_n_m = d.scale(t.combined_max_torque_n_m, 10.0, r::COMBINED_TORQUE_N_M);
    t.overrun_torque_n_m = d.scale_or_zero(t.overrun_torque_n_m, 10.0, r::SOURCE_TORQUE_N_M);
    t.torque_cut_rate_per_s = d.scale(t.torque_cut_rate_per_s, 100.0, r::TORQUE_CUT_RATE_PER_S);
    t.speed_control_bandwidth_rad_s = d.scale(
        t.speed_control_bandwidth_rad_s,
        10.0,
        r::SPEED_CONTROL_BANDWIDTH_RAD_S,
    );
    t.speed_control_max_torque_n_m =
        d.scale_or_zero(t.speed_control_max_torque_n_m, 10.0, r::SOURCE_TORQUE_N_M);

    let g = &mut p.driver;
    g.kp_per_mps = d.scale_or_zero(g.kp_per_mps, 30.0, r::DRIVER_GAIN);
    g.ki_per_m = d.scale_or_zero(g.ki_per_m, 30.0, r::DRIVER_GAIN);
    g.kd_per_mps2 = d.scale_or_zero(0.05, 30.0, r::DRIVER_GAIN);
    g.kff_per_mps2 = d.scale_or_zero(g.kff_per_mps2, 30.0, r::DRIVER_GAIN);
    g.standstill_brake = d.unit();

    let i = &mut p.integrator;
    i.max_substep_s = [1e-5, 2e-5, 5e-5, 1e-4, 2e-4, 5e-4, 1e-3][(d.unit() * 7.0) as usize % 7];
    i.friction_iterations = 1 + (d.unit() * 64.0) as u32 % 64;
    i.dissipation = d.unit() > 0.15;
}

/// Every `f64` of the state (and the sensors) is finite.
fn assert_finite(s: &PlantState, plant: &Plant, tick: usize) {
    let mut values = vec![
        s.time_s,
        s.bus_voltage_v,
        s.clutch.normal_force_n,
        s.clutch.torque_n_m,
        s.clutch.capacity_n_m,
        s.clutch.slip_rad_s,
        s.shafts.engine_rad_s,
        s.shafts.input_rad_s,
        s.shafts.output_rad_s,
        s.shafts.twist_rad,
        s.shafts.torsion_torque_n_m,
        s.vehicle.speed_mps,
        s.vehicle.position_m,
        s.vehicle.road_load_n,
        s.vehicle.brake_force_n,
        s.torque_source.torque_n_m,
        s.torque_source.cut_factor,
        s.driver.target_mps,
        s.driver.pedals.accel,
        s.driver.pedals.brake,
        s.driver.integral_m,
        s.driver.previous_error_mps,
    ];
    for a in &s.actuators {
        values.extend([
            a.motor.current_a,
            a.motor.speed_rad_s,
            a.motor.angle_rad,
            a.position_m,
            a.speed_m_s,
            a.voltage_v,
            a.terminal_voltage_v,
            a.winding_temperature_c,
            a.load_force_n,
        ]);
    }
    for sl in &s.sleeves {
        values.extend([
            sl.position_m,
            sl.slip_rad_s,
            sl.axial_force_n,
            sl.cone_torque_n_m,
        ]);
    }
    let sensors = plant.sensors();
    values.extend(sensors.position_m);
    values.extend(sensors.motor_speed_rad_s);
    values.extend(sensors.motor_current_a);
    values.extend([
        sensors.engine_speed_rad_s,
        sensors.input_shaft_speed_rad_s,
        sensors.output_shaft_speed_rad_s,
        sensors.vehicle_speed_mps,
        sensors.accel_pedal,
        sensors.brake_pedal,
    ]);
    values.push(plant.energy().total_j());
    let bad = values.iter().position(|v| !v.is_finite());
    assert!(
        bad.is_none(),
        "tick {tick}: value #{bad:?} not finite in {s:#?}"
    );
}

/// A voltage command: mostly in or near the supply range, sometimes NaN, +-inf or huge.
fn voltage() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -40.0..40.0f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => prop_oneof![Just(1e300), Just(-1e300), Just(f64::MIN_POSITIVE)],
    ]
}

/// A fixed pedal position: mostly in or near 0..=1, sometimes NaN.
fn pedal() -> impl Strategy<Value = f64> {
    prop_oneof![9 => -0.5..1.5f64, 1 => Just(f64::NAN)]
}

/// One input held for a number of ticks, or a bad tick.
#[derive(Clone, Debug)]
enum Segment {
    Hold { inputs: PlantInputs, ticks: usize },
    BadTick(f64),
}

fn segment() -> impl Strategy<Value = Segment> {
    prop_oneof![
        9 => (
            [voltage(), voltage(), voltage()],
            any::<bool>(),
            prop::option::of(voltage()),
            1..200usize
        )
            .prop_map(|(voltage_v, torque_cut, speed_request, ticks)| Segment::Hold {
                inputs: PlantInputs {
                    voltage_v,
                    torque_cut,
                    engine_speed_request_rad_s: speed_request,
                },
                ticks,
            }
        ),
        1 => prop_oneof![
            Just(f64::NAN),
            Just(0.0),
            Just(-1e-3),
            Just(f64::INFINITY),
            Just(2.0),
        ]
        .prop_map(Segment::BadTick),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 48,
        max_global_rejects: 4096,
        // Integration tests have no `lib.rs` to anchor a regressions file next to; a
        // failure prints its minimal input instead.
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn step_never_panics_and_states_stay_finite(
        u in prop::collection::vec(0.0..1.0f64, DRAWS),
        gear in 0..=5i32,
        speed_fraction in 0.0..0.9f64,
        target_mps in 0.0..40.0f64,
        ftp75 in any::<bool>(),
        fixed in proptest::option::of((pedal(), pedal())),
        segments in prop::collection::vec(segment(), 1..16),
    ) {
        let mut params = PlantParams::default_embedded();
        perturb(&mut params, &u);
        prop_assume!(params.validate().is_ok());
        prop_assume!(params.check_step(DT).is_ok());

        // Initial speed: a fraction of what the chosen gear allows at the speed limit.
        let i_fd = params.gears.final_drive_ratio;
        let w_os_per_mps = i_fd / params.vehicle.wheel_radius_m;
        let ratio = usize::try_from(gear - 1)
            .ok()
            .and_then(|k| params.gears.ratios.get(k))
            .copied()
            .unwrap_or(params.gears.ratios[4]);
        let top = params.powertrain.speed_limit_rad_s / ratio / w_os_per_mps;
        let initial = InitialCondition {
            gear,
            vehicle_speed_mps: speed_fraction * top,
        };
        let trace = if ftp75 {
            SpeedTrace::ftp75().expect("embedded trace")
        } else {
            SpeedTrace::Constant(target_mps)
        };
        let mut plant =
            Plant::new(&params, &initial, trace).expect("accepted parameters and initial condition");
        if let Some((accel, brake)) = fixed {
            plant.set_driver_mode(DriverMode::Fixed(Pedals { accel, brake }));
        }
        let mut tick = 0;
        for seg in &segments {
            match seg {
                Segment::Hold { inputs, ticks } => {
                    for _ in 0..*ticks {
                        plant.step(inputs, DT);
                        tick += 1;
                        assert_finite(plant.state(), &plant, tick);
                    }
                }
                Segment::BadTick(dt) => {
                    let before = *plant.state();
                    plant.step(&PlantInputs::default(), *dt);
                    prop_assert_eq!(plant.state().time_s, before.time_s);
                    prop_assert_eq!(plant.state().shafts, before.shafts);
                }
            }
        }
    }
}
