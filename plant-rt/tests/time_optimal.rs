//! Time-optimal stroke bounds (plant-rt/src/time_optimal.rs): the bisection finds the
//! bang-bang of an independently integrated motor model, no other admissible input tried
//! stops at the target sooner, the synchronization inside `shift_in` costs what the cone
//! law says, and a whole 1 -> 2 shift gives plausible per-phase figures.

use amt_core::ClutchConcept;
use ipc_types::{ACTUATORS, CLUTCH, SELECT, SHIFT, ShiftPhase};
use plant_rt::{
    BoundError, BoundOptions, ClutchMode, DriverMode, GearPosition, InitialCondition, Plant,
    PlantInputs, PlantParams, PlantState, ShiftBounds, ShiftPositions, SpeedTrace,
    SynchronizerLimit, shift_bounds, stroke_bound,
};

/// The HIL tick, s.
const DT: f64 = 1e-3;

/// ctrl.toml `[lookup]` (plant-rt must not depend on ctrl-rt, so the numbers are restated).
const GEARS: [GearPosition; 5] = [
    GearPosition {
        gear: 1,
        select_m: 0.0,
        shift_m: 0.0098,
    },
    GearPosition {
        gear: 2,
        select_m: 0.009,
        shift_m: 0.0098,
    },
    GearPosition {
        gear: 3,
        select_m: 0.018,
        shift_m: 0.0098,
    },
    GearPosition {
        gear: 4,
        select_m: 0.0,
        shift_m: -0.0098,
    },
    GearPosition {
        gear: 5,
        select_m: 0.009,
        shift_m: -0.0098,
    },
];

fn positions() -> ShiftPositions<'static> {
    ShiftPositions {
        clutch_open_m: 0.0,
        shift_neutral_m: 0.0,
        gears: &GEARS,
    }
}

/// The default plant on an ideal supply: the bounds are checked against motor models
/// integrated here at the nominal 24 V, which the harness's sag (a few tenths of a volt
/// during a stroke, plant.toml supply.harness_resistance_ohm) would offset. (With the sag
/// the synchronizer-limited shift_in stroke meets the ring at 15 mm/s instead of the
/// 35-40 mm/s its contact-speed limit allows; the cause is not yet found.)
fn params() -> PlantParams {
    let mut p = PlantParams::default_embedded();
    p.supply.harness_resistance_ohm = 0.0;
    p
}

/// The plant without the input shaft's oil drag: in an upshift the drag slows the input
/// shaft too and takes up to a fifth of the slip at 600 N (warm oil), so the cone law alone
/// holds only without it (the drag has its own tests).
fn params_without_drag() -> PlantParams {
    let mut p = params();
    p.drag.bearing_drag_n_m = 0.0;
    p.drag.churning_drag_n_m = 0.0;
    p
}

fn bounds(params: &PlantParams, from: i32, to: i32, speed: f64) -> ShiftBounds {
    shift_bounds(
        params,
        from,
        to,
        speed,
        &positions(),
        DT,
        &BoundOptions::default(),
    )
    .expect("bounds of a valid shift")
}

/// A plant in `gear` at `speed` with the driver fixed; `state` (if given) written over it
/// (to start from a phase of a shift).
fn plant(params: &PlantParams, gear: i32, speed: f64, state: Option<&PlantState>) -> Plant {
    let mut plant = Plant::new(
        params,
        &InitialCondition {
            gear,
            vehicle_speed_mps: speed,
        },
        SpeedTrace::Constant(speed),
    )
    .expect("valid initial condition");
    plant.set_driver_mode(DriverMode::Fixed(plant.state().driver.pedals));
    if let Some(state) = state {
        *plant.state_mut() = *state;
    }
    plant
}

/// Steps `plant` by `dt` with `primary_v` on `actuator`, the others holding, torque cut,
/// no engine speed request (the bound's conditions).
fn step_with(plant: &mut Plant, actuator: usize, primary_v: f64, dt: f64) {
    let supply = plant.params().supply.voltage_v;
    let voltage_v: [f64; ACTUATORS] = std::array::from_fn(|a| {
        if a == actuator {
            primary_v
        } else {
            plant.holding_voltage_v(a).clamp(-supply, supply)
        }
    });
    plant.step(
        &PlantInputs {
            voltage_v,
            torque_cut: true,
            engine_speed_request_rad_s: None,
        },
        dt,
    );
}

/// Deterministic pseudo-random numbers in [0, 1) (splitmix64).
struct Random(u64);

impl Random {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }

    fn between(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

// ---------------------------------------------------------------------------------------
// The bisection against an independent integration of the same motor model.

/// The select drive as a plain third-order motor: `L di/dt = V - R i - k w`,
/// `J dw/dt = k i - b w - T_c` while it moves (`J`, `b`, `T_c` with the mechanism referred
/// to the motor). In the neutral channel nothing else loads the select finger.
struct IdealMotor {
    r: f64,
    l: f64,
    k: f64,
    j: f64,
    b: f64,
    coulomb: f64,
    ratio: f64,
}

impl IdealMotor {
    fn select(params: &PlantParams) -> Self {
        let m = &params.motor.select;
        let mech = &params.mechanism.select;
        let r2 = mech.ratio_m_per_rad * mech.ratio_m_per_rad;
        Self {
            r: m.resistance_ohm,
            l: m.inductance_h,
            k: m.torque_constant_n_m_per_a,
            j: m.rotor_inertia_kg_m2 + mech.moving_mass_kg * r2,
            b: m.viscous_friction_n_m_s_per_rad + mech.viscous_friction_n_s_per_m * r2,
            coulomb: mech.coulomb_friction_n * mech.ratio_m_per_rad,
            ratio: mech.ratio_m_per_rad,
        }
    }

    /// d(i, w)/dt; it only moves forward (w > 0) or breaks away once `k i` beats friction.
    fn derivative(&self, s: [f64; 2], volts: f64) -> [f64; 2] {
        let [i, w] = s;
        let di = (volts - self.r * i - self.k * w) / self.l;
        let dw = if w > 0.0 || self.k * i > self.coulomb {
            (self.k * i - self.b * w - self.coulomb) / self.j
        } else {
            0.0
        };
        [di, dw]
    }

    /// Classic RK4 on (i, w, angle) by `h`.
    fn rk4(&self, s: [f64; 3], volts: f64, h: f64) -> [f64; 3] {
        let f = |x: [f64; 3]| {
            let [di, dw] = self.derivative([x[0], x[1]], volts);
            [di, dw, x[1]]
        };
        let add =
            |x: [f64; 3], d: [f64; 3], c: f64| [x[0] + c * d[0], x[1] + c * d[1], x[2] + c * d[2]];
        let k1 = f(s);
        let k2 = f(add(s, k1, 0.5 * h));
        let k3 = f(add(s, k2, 0.5 * h));
        let k4 = f(add(s, k3, h));
        std::array::from_fn(|n| s[n] + h / 6.0 * (k1[n] + 2.0 * k2[n] + 2.0 * k3[n] + k4[n]))
    }

    /// From rest: `+v` for `switch_steps` steps of `h`, then `-v` until it stops; returns
    /// (stop time, travel at the stop).
    fn bang_bang(&self, v: f64, switch_steps: usize, h: f64) -> (f64, f64) {
        let mut s = [0.0; 3];
        for _ in 0..switch_steps {
            s = self.rk4(s, v, h);
        }
        let mut t = switch_steps as f64 * h;
        loop {
            let next = self.rk4(s, -v, h);
            if next[1] <= 0.0 {
                let tau = h * s[1] / (s[1] - next[1]);
                return (t + tau, self.ratio * (s[2] + 0.5 * s[1] * tau));
            }
            s = next;
            t += h;
        }
    }
}

#[test]
fn select_bound_is_the_bang_bang_of_an_independently_integrated_motor() {
    let params = params();
    let start = plant(&params, 0, 0.0, None);
    let target_m = 0.009;
    let bound =
        stroke_bound(&start, SELECT, target_m, DT, &BoundOptions::default()).expect("select bound");

    // Bisection on the switch of the ideal model at 1 us: RK4 against the plant's
    // semi-implicit Euler at 0.1 ms.
    let ideal = IdealMotor::select(&params);
    let v = params.supply.voltage_v;
    let h = 1e-6;
    let (mut lo, mut hi) = (0_usize, 200_000_usize);
    while hi - lo > 1 {
        let mid = (lo + hi) / 2;
        if ideal.bang_bang(v, mid, h).1 < target_m {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let (ideal_time_s, ideal_travel_m) = ideal.bang_bang(v, hi, h);
    let ideal_switch_s = hi as f64 * h;
    eprintln!(
        "select 0 -> 9 mm: bound {:.5} s (switch {:.5} s), ideal model {ideal_time_s:.5} s (switch {ideal_switch_s:.5} s, stops at {:.4} mm)",
        bound.time_s,
        bound.switch_s,
        ideal_travel_m * 1e3
    );
    assert!((ideal_travel_m - target_m).abs() < 1e-6);
    assert!(bound.final_error_m.abs() <= BoundOptions::default().position_tolerance_m);
    // The integrators differ by O(h / tau_e) = 10 % of the 1 ms electrical time constant at
    // most, so the two agree to well under 0.1 ms on a 0.1 s stroke.
    assert!(
        (bound.time_s - ideal_time_s).abs() < 1e-4,
        "bound {} s vs ideal {ideal_time_s} s",
        bound.time_s
    );
    assert!(
        (bound.switch_s - ideal_switch_s).abs() < 1e-4,
        "switch {} s vs ideal {ideal_switch_s} s",
        bound.switch_s
    );
    // Braking costs time: stopping at the target takes longer than only reaching it.
    assert!(bound.full_voltage_reach_s < bound.time_s);
    assert!(bound.switch_s < bound.full_voltage_reach_s);
}

#[test]
fn the_bound_does_not_depend_on_the_plant_tick() {
    // The switch is placed inside a tick and the stop found inside a sub-step, so the
    // tick only changes where the plant's per-tick updates fall.
    let params = params();
    let options = BoundOptions::default();
    let start = plant(&params, 0, 0.0, None);
    let at = |dt: f64| stroke_bound(&start, SELECT, 0.009, dt, &options).expect("select bound");
    let reference = at(1e-3);
    for dt in [5e-4, 2e-3, 1e-2] {
        let b = at(dt);
        assert!(
            (b.time_s - reference.time_s).abs() < 5e-6,
            "dt {dt}: {} s vs {} s",
            b.time_s,
            reference.time_s
        );
    }
}

// ---------------------------------------------------------------------------------------
// No other admissible input stops at the target sooner.

/// The start plants of the strokes compared: the select finger in the neutral channel
/// (friction only), the clutch against its springs, the shift finger out of 1st (detent,
/// loaded dogs) and into 2nd through the blocker ring.
fn strokes(params: &PlantParams) -> Vec<(&'static str, Plant, usize, f64)> {
    let shift = bounds(params, 1, 2, 5.0);
    let from = |phase: ShiftPhase| {
        plant(
            params,
            1,
            5.0,
            Some(&shift.phase(phase).expect("a stroke").start_state),
        )
    };
    vec![
        ("select", plant(params, 0, 0.0, None), SELECT, 0.009),
        (
            "clutch_disengage",
            from(ShiftPhase::ClutchDisengage),
            CLUTCH,
            0.0,
        ),
        ("shift_out", from(ShiftPhase::ShiftOut), SHIFT, 0.0),
        ("shift_in", from(ShiftPhase::ShiftIn), SHIFT, 0.0098),
    ]
}

/// An input of the test's own: `drive_v` towards the target until `switch_s`, then
/// `-brake_v` until the actuator stops, stepped one plant sub-step at a time. Returns (stop
/// time, stop position).
fn two_level(
    start: &Plant,
    actuator: usize,
    direction: f64,
    drive_v: f64,
    brake_v: f64,
    switch_s: f64,
) -> (f64, f64) {
    let h = start.params().integrator.max_substep_s;
    let mut p = start.clone();
    let whole = (switch_s / h).floor();
    for _ in 0..whole as usize {
        step_with(&mut p, actuator, direction * drive_v, h);
    }
    let rest = switch_s - whole * h;
    if rest > 0.0 {
        step_with(&mut p, actuator, direction * drive_v, rest);
    }
    let mut t = switch_s;
    loop {
        let (x, v) = {
            let a = &p.state().actuators[actuator];
            (a.position_m, direction * a.speed_m_s)
        };
        if v <= 0.0 {
            return (t, x);
        }
        step_with(&mut p, actuator, -direction * brake_v, h);
        let v_next = direction * p.state().actuators[actuator].speed_m_s;
        if v_next <= 0.0 {
            let tau = h * v / (v - v_next);
            return (t + tau, x + direction * 0.5 * v * tau);
        }
        t += h;
        assert!(t < 1.0, "two-level input did not stop");
    }
}

/// The stop time of [`two_level`] with its switch bisected so that it stops at `target_m`
/// (None if it cannot reach it within 0.5 s of drive).
fn two_level_to_target(
    start: &Plant,
    actuator: usize,
    target_m: f64,
    drive_v: f64,
    brake_v: f64,
) -> Option<f64> {
    let x0 = start.state().actuators[actuator].position_m;
    let direction = (target_m - x0).signum();
    let past = |s: f64| {
        direction * (two_level(start, actuator, direction, drive_v, brake_v, s).1 - target_m) >= 0.0
    };
    let (mut lo, mut hi) = (0.0, 0.5);
    if !past(hi) {
        return None;
    }
    while hi - lo > 1e-7 {
        let mid = 0.5 * (lo + hi);
        if past(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    let (t, x) = two_level(start, actuator, direction, drive_v, brake_v, hi);
    assert!(
        (x - target_m).abs() < 2e-5,
        "two-level stops at {x}, target {target_m}"
    );
    Some(t)
}

#[test]
fn no_two_level_input_within_the_supply_stops_at_the_target_sooner() {
    let params = params();
    let v_max = params.supply.voltage_v;
    let options = BoundOptions::default();
    let mut random = Random(7);
    for (name, start, actuator, target_m) in strokes(&params) {
        let bound = stroke_bound(&start, actuator, target_m, DT, &options).expect("bound");
        // The same bang-bang, coded independently of the library and stepped per sub-step,
        // finds the same time.
        let own = two_level_to_target(&start, actuator, target_m, v_max, v_max)
            .expect("full voltage reaches the target");
        eprintln!(
            "{name}: bound {:.5} s, own bang-bang {own:.5} s",
            bound.time_s
        );
        assert!(
            (own - bound.time_s).abs() < 2e-5,
            "{name}: own bang-bang {own} s vs bound {} s",
            bound.time_s
        );
        // Less than full voltage on either side, switch tuned to stop at the target: slower.
        for _ in 0..4 {
            let drive = v_max * random.between(0.5, 1.0);
            let brake = v_max * random.between(0.5, 1.0);
            let Some(t) = two_level_to_target(&start, actuator, target_m, drive, brake) else {
                continue;
            };
            assert!(
                t > bound.time_s,
                "{name}: {drive:.1} V / -{brake:.1} V stops at the target after {t} s, the bound is {} s",
                bound.time_s
            );
        }
    }
}

#[test]
fn no_random_start_of_the_stroke_gets_there_sooner() {
    // Principle of optimality: any admissible input for a while, then the best completion
    // from wherever that left the plant, cannot beat the best input from the start. Random
    // piecewise-constant voltages within +-V_max for up to 60 ms, in up to three pieces.
    let params = params();
    let v_max = params.supply.voltage_v;
    let options = BoundOptions::default();
    let mut random = Random(11);
    for (name, start, actuator, target_m) in strokes(&params) {
        let bound = stroke_bound(&start, actuator, target_m, DT, &options).expect("bound");
        let direction = (target_m - start.state().actuators[actuator].position_m).signum();
        let mut worst_margin = f64::INFINITY;
        for trial in 0..12 {
            let mut p = start.clone();
            let mut prefix_s = 0.0;
            let pieces = 1 + trial % 3;
            for _ in 0..pieces {
                let volts = v_max * random.between(-1.0, 1.0);
                let ticks = 2 + (random.next() * 18.0) as usize;
                for _ in 0..ticks {
                    step_with(&mut p, actuator, volts, DT);
                }
                prefix_s += ticks as f64 * DT;
            }
            let rest = stroke_bound(&p, actuator, target_m, DT, &options).expect("completion");
            let total = prefix_s + rest.time_s;
            worst_margin = worst_margin.min(total - bound.time_s);
            assert!(
                total >= bound.time_s - 1e-5,
                "{name}, trial {trial}: {prefix_s:.3} s of random input + {:.5} s beats the bound {:.5} s",
                rest.time_s,
                bound.time_s
            );
        }
        // Following the bang-bang itself for a while and completing from there gives the
        // bound back.
        let mut p = start.clone();
        let ticks = (0.5 * bound.switch_s / DT) as usize;
        for _ in 0..ticks {
            step_with(&mut p, actuator, direction * v_max, DT);
        }
        let rest = stroke_bound(&p, actuator, target_m, DT, &options).expect("completion");
        let along = ticks as f64 * DT + rest.time_s;
        eprintln!(
            "{name}: bound {:.5} s; random starts at least {worst_margin:.4} s slower; bang-bang start + completion {along:.5} s",
            bound.time_s
        );
        assert!((along - bound.time_s).abs() < 2e-5);
    }
}

// ---------------------------------------------------------------------------------------
// shift_in: the synchronization inside the stroke.

/// Output-side slip the cone has to remove at the start of `shift_in` and the inertia it
/// works on: the free input shaft (clutch open) reflected through the new gear, in series
/// with the output shaft and the car.
fn slip_and_inertia(params: &PlantParams, b: &ShiftBounds) -> (f64, f64) {
    let s = b.phase(ShiftPhase::ShiftIn).expect("a stroke").start_state;
    let ratio = params.gears.ratios[(b.to_gear - 1) as usize];
    let slip = s.shafts.input_rad_s / ratio - s.shafts.output_rad_s;
    let v = &params.vehicle;
    let i_fd = params.gears.final_drive_ratio;
    let j_out = params.shafts.output_shaft_inertia_kg_m2
        + (v.mass_kg * v.wheel_radius_m * v.wheel_radius_m + v.wheel_inertia_kg_m2) / (i_fd * i_fd);
    let j_gear = params.shafts.input_shaft_inertia_kg_m2 * ratio * ratio;
    (slip, 1.0 / (1.0 / j_gear + 1.0 / j_out))
}

/// The cone law at the stall force of the shift motor: `J dw / (mu R / sin(alpha) F)`.
fn cone_law_s(params: &PlantParams, slip: f64, inertia: f64) -> f64 {
    let y = &params.synchronizer;
    let m = &params.motor.shift;
    let stall_n = m.torque_constant_n_m_per_a * params.supply.voltage_v
        / m.resistance_ohm
        / params.mechanism.shift.ratio_m_per_rad;
    let torque_per_n = y.cone_torque_per_n_m();
    inertia * slip.abs() / (torque_per_n * stall_n)
}

#[test]
fn shift_in_bound_grows_with_the_slip_as_the_cone_law_says() {
    // Without drag (see `params_without_drag`), and with tooth gaps opened to 99 % of the
    // pitch: the dog chamfers would otherwise add 0 to ~5 ms by the tooth phase the
    // sleeve happens to meet, as much as the cone law's step between two speeds.
    let mut params = params_without_drag();
    let y = &mut params.synchronizer;
    y.dog_backlash_m = 0.99 * y.dog_pitch_m();
    let shift_in = |b: &ShiftBounds| b.phase(ShiftPhase::ShiftIn).expect("a stroke").bound.time_s;

    // Higher speed, same gears: the slip grows with the output speed.
    let series: Vec<(f64, f64, f64)> = [3.0, 6.0, 9.0, 12.0]
        .into_iter()
        .map(|speed| {
            let b = bounds(&params, 1, 2, speed);
            let (slip, j) = slip_and_inertia(&params, &b);
            let law = cone_law_s(&params, slip, j);
            eprintln!(
                "1->2 at {speed:4.1} m/s: slip {slip:6.1} rad/s, cone law {:.2} ms, shift_in bound {:.2} ms",
                law * 1e3,
                shift_in(&b) * 1e3
            );
            (speed, law, shift_in(&b))
        })
        .collect();
    for pair in series.windows(2) {
        let ((v0, law0, t0), (v1, law1, t1)) = (pair[0], pair[1]);
        let ratio = (t1 - t0) / (law1 - law0);
        eprintln!("  {v0} -> {v1} m/s: bound grows by {ratio:.2} x the cone law");
        // The back-EMF damps the shift actuator on the linkage (k^2 / (R k_mech^2) = 40 kN
        // s/m, above critical for 293 kg on 1 MN/m), so the ring force settles on the stall
        // force without overshoot and every extra rad/s of slip costs the cone-law time at
        // F_stall; a little less, as the finger still creeps on while the linkage winds up.
        assert!(
            (0.85..1.15).contains(&ratio),
            "{v0} -> {v1} m/s: the shift_in bound grows {ratio} x the cone law"
        );
    }

    // Bigger ratio step at the same speed: 2 -> 1 has the free input shaft reflected
    // through 1st (3.25^2) to speed up; 2 -> 3 (through 1.21^2) has little to slow down.
    let at = |from: i32, to: i32, speed: f64| {
        let b = bounds(&params, from, to, speed);
        let (slip, j) = slip_and_inertia(&params, &b);
        (cone_law_s(&params, slip, j), shift_in(&b))
    };
    let (law_small, t_small) = at(2, 3, 5.0);
    let (law_big, t_big) = at(2, 1, 5.0);
    let ratio = (t_big - t_small) / (law_big - law_small);
    eprintln!(
        "2->3 vs 2->1 at 5 m/s: cone law {:.2} / {:.2} ms, shift_in {:.2} / {:.2} ms: {ratio:.2} x the cone law",
        law_small * 1e3,
        law_big * 1e3,
        t_small * 1e3,
        t_big * 1e3
    );
    assert!(t_big > t_small);
    assert!(
        (0.8..1.3).contains(&ratio),
        "ratio step: {ratio} x the cone law"
    );

    // No slip at all: the synchronizer indexes at once and the stroke is the free one.
    let b = bounds(&params, 1, 2, 5.0);
    let mut p = plant(
        &params,
        1,
        5.0,
        Some(&b.phase(ShiftPhase::ShiftIn).expect("a stroke").start_state),
    );
    let s = p.state_mut();
    s.shafts.input_rad_s = s.shafts.output_rad_s * params.gears.ratios[1];
    let free = stroke_bound(&p, SHIFT, 0.0098, DT, &BoundOptions::default()).expect("free");
    eprintln!(
        "1->2 at 5 m/s, slip removed: shift_in {:.2} ms",
        free.time_s * 1e3
    );
    assert!(free.time_s < shift_in(&b));
}

// ---------------------------------------------------------------------------------------
// Whole shifts.

fn print(b: &ShiftBounds) {
    eprintln!(
        "{} -> {} at {} m/s: total {:.4} s",
        b.from_gear,
        b.to_gear,
        b.vehicle_speed_mps,
        b.total_s()
    );
    for p in &b.phases {
        eprintln!(
            "  {:17} {:6.2} -> {:6.2} mm: {:.4} s (switch {:.4} s, full voltage reaches it at {:.4} s, error {:+.1e} m)",
            p.phase.name(),
            p.start_m * 1e3,
            p.target_m * 1e3,
            p.bound.time_s,
            p.bound.switch_s,
            p.bound.full_voltage_reach_s,
            p.bound.final_error_m
        );
    }
}

#[test]
fn one_two_at_five_mps_phase_bounds() {
    let params = params();
    let b = bounds(&params, 1, 2, 5.0);
    print(&b);
    let tolerance = BoundOptions::default().position_tolerance_m;
    for p in &b.phases {
        assert_eq!(Some(p.actuator), p.phase.primary_actuator());
        assert!(p.bound.final_error_m.abs() <= tolerance, "{:?}", p.phase);
        assert!(p.bound.switch_s < p.bound.full_voltage_reach_s);
        assert!(p.bound.full_voltage_reach_s < p.bound.time_s);
        // Every stroke here is 4-18 mm at the motors' 94-100 mm/s no-load speed.
        assert!((0.03..0.25).contains(&p.bound.time_s), "{:?}", p.phase);
    }
    let phase = |p: ShiftPhase| b.phase(p).expect("a stroke");
    // The mechanism did what the phases are for.
    assert_eq!(
        phase(ShiftPhase::ClutchDisengage).end_state.clutch.mode,
        ClutchMode::Open
    );
    assert_eq!(
        phase(ShiftPhase::ClutchDisengage)
            .end_state
            .shafts
            .engaged_gear,
        1
    );
    assert_eq!(phase(ShiftPhase::ShiftOut).end_state.shafts.engaged_gear, 0);
    assert_eq!(phase(ShiftPhase::ShiftIn).end_state.shafts.engaged_gear, 2);
    // At the kiss point the linings just touch: no clamp force yet.
    assert!(
        phase(ShiftPhase::ClutchEngage)
            .end_state
            .clutch
            .normal_force_n
            < 1.0
    );
    // The sleeve reached the new gear only after synchronizing.
    assert!(phase(ShiftPhase::ShiftIn).end_state.sleeves[1].synchronized);
    // The 0.566 s on the old plant; this one has the same motors and strokes.
    assert!((0.4..0.8).contains(&b.total_s()), "total {}", b.total_s());
    // Pure: the same shift twice gives the same bounds, bit for bit.
    assert_eq!(bounds(&params, 1, 2, 5.0), b);
}

#[test]
fn other_shifts_phase_bounds() {
    let params = params();
    for (from, to, speed) in [
        (2, 3, 8.0),
        (3, 4, 12.0),
        (4, 5, 16.0),
        (2, 1, 5.0),
        (3, 2, 8.0),
    ] {
        let b = bounds(&params, from, to, speed);
        print(&b);
        assert_eq!(
            b.phase(ShiftPhase::ShiftIn)
                .expect("a stroke")
                .end_state
                .shafts
                .engaged_gear,
            to
        );
        assert!((0.4..0.8).contains(&b.total_s()));
    }
    // Neutral at either end: nothing to shift out of, or nothing to shift into.
    let launch = bounds(&params, 0, 1, 0.0);
    print(&launch);
    assert_eq!(
        launch
            .phase(ShiftPhase::ShiftOut)
            .expect("a stroke")
            .bound
            .time_s,
        0.0
    );
    assert_eq!(
        launch
            .phase(ShiftPhase::Select)
            .expect("a stroke")
            .bound
            .time_s,
        0.0
    );
    let to_neutral = bounds(&params, 3, 0, 10.0);
    assert_eq!(
        to_neutral
            .phase(ShiftPhase::Select)
            .expect("a stroke")
            .bound
            .time_s,
        0.0
    );
    assert_eq!(
        to_neutral
            .phase(ShiftPhase::ShiftIn)
            .expect("a stroke")
            .bound
            .time_s,
        0.0
    );
    assert_eq!(
        to_neutral
            .phase(ShiftPhase::ShiftIn)
            .expect("a stroke")
            .end_state
            .shafts
            .engaged_gear,
        0
    );
}

// ---------------------------------------------------------------------------------------
// Errors.

#[test]
fn bad_requests_are_typed_errors() {
    let params = params();
    let options = BoundOptions::default();
    let start = plant(&params, 0, 0.0, None);
    assert_eq!(
        stroke_bound(&start, 3, 0.0, DT, &options),
        Err(BoundError::InvalidActuator(3))
    );
    assert!(matches!(
        stroke_bound(&start, SELECT, f64::NAN, DT, &options),
        Err(BoundError::InvalidTarget(_))
    ));
    assert!(matches!(
        stroke_bound(&start, SELECT, 0.009, 0.0, &options),
        Err(BoundError::Plant(_))
    ));
    let bad = BoundOptions {
        switch_resolution_s: 0.0,
        ..options
    };
    assert!(matches!(
        stroke_bound(&start, SELECT, 0.009, DT, &bad),
        Err(BoundError::InvalidOptions {
            field: "switch_resolution_s",
            ..
        })
    ));
    // Beyond the select end stop at 20.5 mm: full voltage pins it to the stop.
    match stroke_bound(&start, SELECT, 0.03, DT, &options) {
        Err(BoundError::Unreachable { reached_m, .. }) => {
            assert!((0.02..0.0215).contains(&reached_m), "reached {reached_m}");
        }
        other => panic!("expected Unreachable, got {other:?}"),
    }
    assert_eq!(
        shift_bounds(&params, 1, 6, 5.0, &positions(), DT, &options),
        Err(BoundError::UnknownGear(6))
    );
    // A lookup that puts 2nd beyond the shift end stop fails in shift_in, and says so.
    let wrong = [GearPosition {
        gear: 2,
        select_m: 0.009,
        shift_m: 0.012,
    }];
    let wrong_positions = ShiftPositions {
        gears: &wrong,
        ..positions()
    };
    match shift_bounds(&params, 1, 2, 5.0, &wrong_positions, DT, &options) {
        Err(BoundError::Phase { phase, source }) => {
            assert_eq!(phase, ShiftPhase::ShiftIn);
            assert!(matches!(*source, BoundError::Unreachable { .. }));
        }
        other => panic!("expected a shift_in error, got {other:?}"),
    }
}

#[test]
fn a_speed_limit_holds_the_motor_at_it_and_costs_what_cruising_at_it_costs() {
    // The normally-open clutch: its 4 kN of clamp spring drives the disengaging motor past
    // the limit (the premise below); the normally-closed one's diaphragm pushes against
    // the release, leaving the motor at its no-load speed (312 rad/s), barely above it.
    let mut params = params();
    params.clutch.concept = ClutchConcept::NormallyOpen;
    let limit = 300.0;
    let limited_options = BoundOptions {
        motor_speed_limit_rad_s: Some([limit; ACTUATORS]),
        ..BoundOptions::default()
    };
    let mechanisms = params.mechanism.to_array();
    let mut clutch_peak = 0.0;
    for (name, start, actuator, target_m) in strokes(&params) {
        let free = stroke_bound(&start, actuator, target_m, DT, &BoundOptions::default())
            .expect("voltage-only bound");
        let limited =
            stroke_bound(&start, actuator, target_m, DT, &limited_options).expect("with limit");
        eprintln!(
            "{name}: voltage only {:.4} s (peak {:.1} rad/s), at {limit} rad/s {:.4} s (peak {:.1} rad/s)",
            free.time_s,
            free.peak_motor_speed_rad_s,
            limited.time_s,
            limited.peak_motor_speed_rad_s
        );
        if actuator == CLUTCH {
            clutch_peak = free.peak_motor_speed_rad_s;
        }
        assert!(limited.final_error_m.abs() <= limited_options.position_tolerance_m);
        // A constraint only costs time, and the motor stays at its limit.
        assert!(limited.time_s >= free.time_s - 1e-6, "{name}");
        assert!(
            limited.peak_motor_speed_rad_s <= limit * 1.01,
            "{name}: peak {} rad/s",
            limited.peak_motor_speed_rad_s
        );
        if name == "shift_in" {
            // The blocker ring holds the sleeve in between: no single cruise.
            continue;
        }
        // Covering the stroke takes at least its distance at the limit speed; the
        // constrained optimum cruises there, so it costs only its two short ramps more
        // (each under 15 ms from or to rest at the limit: the motors' 6-9 ms time constants).
        let distance_m = (target_m - start.state().actuators[actuator].position_m).abs();
        let cruise_s = distance_m / (mechanisms[actuator].ratio_m_per_rad * limit);
        assert!(
            limited.time_s > cruise_s && limited.time_s < cruise_s + 0.015,
            "{name}: {} s against {cruise_s} s at the limit",
            limited.time_s
        );
    }
    // The premise: voltage alone lets the clutch spring drive its motor past the limit.
    assert!(clutch_peak > 1.1 * limit, "clutch peak {clutch_peak} rad/s");

    // A limit the stroke never reaches changes nothing (to the sub-stepping of the drive).
    let (_, start, actuator, target_m) = strokes(&params).swap_remove(0);
    let free = stroke_bound(&start, actuator, target_m, DT, &BoundOptions::default())
        .expect("voltage-only bound");
    let loose = BoundOptions {
        motor_speed_limit_rad_s: Some([10.0 * limit; ACTUATORS]),
        ..BoundOptions::default()
    };
    let same = stroke_bound(&start, actuator, target_m, DT, &loose).expect("loose limit");
    assert!(
        (same.time_s - free.time_s).abs() < 1e-4,
        "{same:?} vs {free:?}"
    );

    // A bad limit is refused by name.
    let bad = BoundOptions {
        motor_speed_limit_rad_s: Some([limit, -1.0, limit]),
        ..BoundOptions::default()
    };
    match stroke_bound(&start, actuator, target_m, DT, &bad) {
        Err(BoundError::InvalidOptions { field, .. }) => {
            assert_eq!(field, "motor_speed_limit_rad_s[1]");
        }
        other => panic!("expected InvalidOptions, got {other:?}"),
    }
}

// ---------------------------------------------------------------------------------------
// Synchronizer limits: the shift_in bound a TCU's contact speed and pressing force allow.

fn limited_bounds(
    params: &PlantParams,
    limit: SynchronizerLimit,
) -> Result<ShiftBounds, BoundError> {
    shift_bounds(
        params,
        1,
        2,
        5.0,
        &positions(),
        DT,
        &BoundOptions {
            synchronizer_limit: Some(limit),
            ..BoundOptions::default()
        },
    )
}

#[test]
fn synchronizer_limits_meet_the_ring_slowly_press_with_the_force_and_follow_the_cone_law() {
    let params = params_without_drag();
    let free = bounds(&params, 1, 2, 5.0);
    let (slip, inertia) = slip_and_inertia(&params, &free);
    let y = &params.synchronizer;
    let torque_per_n = y.cone_torque_per_n_m();
    let mut previous_hold = f64::INFINITY;
    for force in [600.0, 1200.0, 1500.0] {
        let limit = SynchronizerLimit {
            contact_speed_m_s: 0.04,
            axial_force_n: force,
        };
        let b = limited_bounds(&params, limit).expect("bounds under the limits");
        let shift_in = b.phase(ShiftPhase::ShiftIn).expect("a stroke");
        let parts = shift_in.synchronization.expect("the four parts");
        let law_s = inertia * slip.abs() / (torque_per_n * force);
        eprintln!(
            "F = {force} N: approach {:.2} ms at {:.1} mm/s, press {:.2} ms, hold {:.2} ms (cone law at F {:.2} ms), engage {:.2} ms, peak {:.0} N; shift_in {:.2} ms vs {:.2} ms at full voltage",
            parts.approach_s * 1e3,
            parts.arrival_speed_m_s * 1e3,
            parts.press_s * 1e3,
            parts.hold_s * 1e3,
            law_s * 1e3,
            parts.engage_s * 1e3,
            parts.peak_axial_force_n,
            shift_in.bound.time_s * 1e3,
            free.phase(ShiftPhase::ShiftIn)
                .expect("a stroke")
                .bound
                .time_s
                * 1e3,
        );
        // The phases before shift_in are untouched.
        for phase in [
            ShiftPhase::ClutchDisengage,
            ShiftPhase::ShiftOut,
            ShiftPhase::Select,
        ] {
            assert_eq!(
                b.phase(phase).expect("a stroke").bound,
                free.phase(phase).expect("a stroke").bound,
                "{phase:?}"
            );
            assert!(b.phase(phase).expect("a stroke").synchronization.is_none());
        }
        // The ring is met at the contact speed, not faster (a little slower: the stroke's
        // plant is the one at the end of the 0.1 ms sub-step in which it got there, braking
        // at ~20 mm/s per ms).
        assert!(
            (0.035..=0.04).contains(&parts.arrival_speed_m_s),
            "contact at {} m/s",
            parts.arrival_speed_m_s
        );
        // It presses with the force limit (the stopped finger winds the linkage up to it)
        // and never beyond it.
        assert!(
            parts.peak_axial_force_n <= 1.02 * force && parts.peak_axial_force_n >= 0.97 * force,
            "peak {} N for {force} N",
            parts.peak_axial_force_n
        );
        // The cone works at the force limit while held: the hold is the cone law's time at
        // that force, less what the cone already did while the force built up (the press).
        assert!(
            parts.hold_s <= 1.03 * law_s && parts.hold_s + parts.press_s >= 0.97 * law_s,
            "hold {} s, press {} s, cone law {} s",
            parts.hold_s,
            parts.press_s,
            law_s
        );
        assert!(
            parts.hold_s < previous_hold,
            "a higher force synchronizes sooner"
        );
        previous_hold = parts.hold_s;
        // The parts add up, the stroke ends in the gear, and the limits cost time.
        let sum = parts.approach_s + parts.press_s + parts.hold_s + parts.engage_s;
        assert!((shift_in.bound.time_s - sum).abs() < 1e-12);
        assert!(shift_in.bound.final_error_m.abs() <= 1e-5);
        assert!(
            shift_in.bound.time_s
                > free
                    .phase(ShiftPhase::ShiftIn)
                    .expect("a stroke")
                    .bound
                    .time_s
        );
    }

    let bad = SynchronizerLimit {
        contact_speed_m_s: -0.04,
        axial_force_n: 1200.0,
    };
    assert!(matches!(
        limited_bounds(&params, bad),
        Err(BoundError::InvalidOptions {
            field: "synchronizer_limit.contact_speed_m_s",
            ..
        })
    ));
}
