//! Synchronizer: the sleeve is blocked at ring contact while the gear slips, engages only
//! after synchronization, and synchronizes faster under a larger shift force.

mod common;

use common::{DT, plant_with, run, volts};
use ipc_types::{CLUTCH, SELECT, SHIFT};
use plant_rt::{ClutchMode, Pedals, Plant, PlantParams, SyncPhase};

const SLEEVE_B: usize = 1;

/// Coasting at 5 m/s in neutral with the clutch open and the input shaft at rest, the
/// selector in gate B (gears 2/5): engaging 2nd must first spin the input shaft up to
/// `w_os * 1.81`.
fn coasting_in_gate_b(params: &PlantParams) -> Plant {
    let mut plant = plant_with(params, 0, 5.0, Pedals::default());
    let s = plant.state_mut();
    s.actuators[CLUTCH].position_m = 0.0;
    s.actuators[CLUTCH].motor.current_a = 0.0;
    s.actuators[SELECT].position_m = params.select.gate_positions_m[SLEEVE_B];
    s.selector.finger_gate = Some(SLEEVE_B);
    plant
}

struct SyncRun {
    /// Time from ring contact to synchronization, s.
    sync_s: f64,
    /// Mean axial cone force while synchronizing, N.
    mean_axial_n: f64,
    /// Slip when the ring first touched, rad/s.
    initial_slip: f64,
    engaged: bool,
}

fn shift_into_second(params: &PlantParams, shift_volts: f64) -> SyncRun {
    let mut plant = coasting_in_gate_b(params);
    let y = &params.synchronizer;
    let inputs = volts([0.0, 0.0, shift_volts]);
    let (mut contact_tick, mut synced_tick) = (None, None);
    let (mut axial_sum, mut axial_n) = (0.0, 0);
    let mut initial_slip = 0.0;
    for k in 0..1500 {
        plant.step(&inputs, DT);
        let s = plant.state();
        let sleeve = s.sleeves[SLEEVE_B];
        let travel = sleeve.position_m;
        assert_eq!(s.clutch.mode, ClutchMode::Open);
        if sleeve.phase == SyncPhase::Synchronizing {
            contact_tick.get_or_insert(k);
            if contact_tick == Some(k) {
                initial_slip = sleeve.slip_rad_s;
            }
            axial_sum += sleeve.axial_force_n;
            axial_n += 1;
        }
        if sleeve.slip_rad_s.abs() > y.sync_speed_tolerance_rad_s && !sleeve.synchronized {
            // Blocked: never past ring contact (plus contact penetration), never engaged.
            assert!(
                travel < y.ring_contact_m + 2e-4,
                "tick {k}: sleeve at {travel} while slipping"
            );
            assert_eq!(
                s.shafts.engaged_gear, 0,
                "tick {k}: engaged before synchronization"
            );
        }
        if sleeve.synchronized && synced_tick.is_none() {
            synced_tick = Some(k);
        }
        if s.shafts.engaged_gear == 2 {
            // The ring let the sleeve pass synchronized; the drag rebuilds a little slip
            // before the dogs (a few rad/s at most: ~1 N m on 0.049 kg m^2 for ~30 ms).
            assert!(
                sleeve.slip_rad_s.abs() <= 5.0,
                "engaged with slip {}",
                sleeve.slip_rad_s
            );
        }
    }
    let s = plant.state();
    let engaged = s.shafts.engaged_gear == 2 && s.sleeves[SLEEVE_B].phase == SyncPhase::Engaged;
    let (c, y) = (
        contact_tick.expect("ring contact"),
        synced_tick.expect("synchronized"),
    );
    SyncRun {
        sync_s: (y - c) as f64 * DT,
        mean_axial_n: axial_sum / f64::from(axial_n.max(1)),
        initial_slip,
        engaged,
    }
}

#[test]
fn sleeve_is_blocked_until_synchronized_then_engages() {
    let params = PlantParams::default_embedded();
    let run = shift_into_second(&params, 6.0);
    assert!(
        run.initial_slip < -50.0,
        "gear 2 must start far below the output speed: {}",
        run.initial_slip
    );
    assert!(run.engaged, "2nd gear engaged after synchronization");
    assert!(run.sync_s > 0.005, "synchronizing took {} s", run.sync_s);
}

#[test]
fn sync_time_falls_as_shift_force_rises_and_matches_the_cone_law() {
    let params = PlantParams::default_embedded();
    let y = &params.synchronizer;
    let cone_per_n = y.cone_torque_per_n_m();
    let j_slip = slip_inertia_gear_2(&params);
    let mut previous = f64::INFINITY;
    for shift_volts in [3.0, 6.0, 12.0, 24.0] {
        let run = shift_into_second(&params, shift_volts);
        assert!(run.engaged, "{shift_volts} V: engaged");
        assert!(
            run.sync_s < previous,
            "{shift_volts} V: {} s not faster than {previous} s",
            run.sync_s
        );
        previous = run.sync_s;
        eprintln!(
            "{shift_volts} V: F_ax {:.0} N, slip {:.1} rad/s, sync {:.4} s",
            run.mean_axial_n, run.initial_slip, run.sync_s
        );
        // Cone law: t = J_slip |dw| / (cone_per_n F_ax), with the measured mean axial force.
        let predicted = j_slip * run.initial_slip.abs() / (cone_per_n * run.mean_axial_n);
        assert!(
            (run.sync_s - predicted).abs() < 0.15 * predicted + 2.0 * DT,
            "{shift_volts} V: sync {} s vs cone law {predicted} s (F_ax {} N)",
            run.sync_s,
            run.mean_axial_n
        );
    }
}

/// Gate B, clutch engaged and the engine pushing (pedal 0.5), the input side starting at
/// `input_rad_s`.
fn engine_pushing(params: &PlantParams, input_rad_s: f64) -> Plant {
    let mut plant = coasting_in_gate_b(params);
    {
        let x_cl = params.clutch.engaged_position_m;
        let s = plant.state_mut();
        s.actuators[CLUTCH].position_m = x_cl;
        let springs = params.clutch.characteristic().expect("default clutch");
        s.actuators[CLUTCH].motor.current_a = params.mechanism.clutch.ratio_m_per_rad
            * springs.actuator_force_n(x_cl)
            / params.motor.clutch.torque_constant_n_m_per_a;
        s.shafts.engine_rad_s = input_rad_s;
        s.shafts.input_rad_s = input_rad_s;
        s.clutch.mode = ClutchMode::Stuck;
    }
    plant.set_driver_mode(plant_rt::DriverMode::Fixed(Pedals {
        accel: 0.5,
        brake: 0.0,
    }));
    plant
}

#[test]
fn sleeve_stays_blocked_while_the_engine_holds_the_slip() {
    // The engine keeps the gear above the output speed: the cone (at 3 V, ~40 N m) cannot
    // synchronize, so the sleeve must stay at the ring for the whole run.
    let params = PlantParams::default_embedded();
    let mut plant = engine_pushing(&params, 400.0);
    let hold = plant.holding_voltage_v(CLUTCH);
    let y = &params.synchronizer;
    for k in 0..1000 {
        plant.step(&volts([hold, 0.0, 3.0]), DT);
        let s = plant.state();
        let sleeve = s.sleeves[SLEEVE_B];
        assert!(
            sleeve.position_m < y.ring_contact_m + 2e-4,
            "tick {k}: passed the ring at {}",
            sleeve.position_m
        );
        assert!(sleeve.slip_rad_s > 100.0);
        assert_eq!(s.shafts.engaged_gear, 0);
        if k > 500 {
            // 3 V moves the finger at ~12 mm/s: at the ring well within 0.5 s.
            assert_eq!(sleeve.phase, SyncPhase::Synchronizing);
            assert!(
                sleeve.axial_force_n > 300.0,
                "pressing the cone with {} N",
                sleeve.axial_force_n
            );
        }
    }
}

#[test]
fn the_sleeve_ratchets_over_the_dog_teeth_while_the_engine_drives_the_slip() {
    // The engine drives the input side up through the synchronous speed while the sleeve
    // rests on the ring: the ring indexes at the zero crossing, but the slip grows again.
    // The 3 V sleeve on the dog chamfers cannot stop it: it rides them back and ratchets,
    // one clash per tooth pitch the gear turns against it while the tips press, and the
    // gear never engages.
    let params = PlantParams::default_embedded();
    let mut plant = engine_pushing(&params, 0.0);
    let hold = plant.holding_voltage_v(CLUTCH);
    let y = &params.synchronizer;
    let flanks = y.dog_contact_m + y.dog_chamfer_depth_m();
    let pitch = std::f64::consts::TAU / f64::from(y.dog_teeth);
    let (mut indexed, mut clash_flagged, mut turned) = (false, false, 0.0);
    for _ in 0..1000 {
        let before = plant.state().sleeves[SLEEVE_B];
        plant.step(&volts([hold, 0.0, 3.0]), DT);
        let s = plant.state();
        let sleeve = s.sleeves[SLEEVE_B];
        indexed |= sleeve.synchronized;
        clash_flagged |= s.fault_flags & plant_rt::FAULT_DOG_CLASH != 0;
        if before.position_m >= y.dog_contact_m - 1e-9
            && sleeve.position_m >= y.dog_contact_m - 1e-9
        {
            // At the tips for the whole tick: the gear turned by the mean slip.
            turned += 0.5 * (before.slip_rad_s + sleeve.slip_rad_s).abs() * DT;
        }
        assert_eq!(
            s.shafts.engaged_gear, 0,
            "engaged with slip {}",
            sleeve.slip_rad_s
        );
        assert!(
            sleeve.position_m < flanks,
            "past the chamfers at {}",
            sleeve.position_m
        );
    }
    let clashes = plant.state().counters.dog_clashes as f64;
    eprintln!(
        "{clashes} clashes, {:.2} pitches turned at the tips",
        turned / pitch
    );
    assert!(indexed, "the ring indexed when the speeds crossed");
    assert!(clashes >= 3.0 && clash_flagged, "{clashes} clashes");
    // Ticks that start or end off the tips are left out of `turned`: up to one pitch each.
    assert!(
        (clashes - turned / pitch).abs() <= 2.0 + 0.01 * clashes,
        "{clashes} clashes for {} pitches",
        turned / pitch
    );
    assert_eq!(plant.state().sleeves[SLEEVE_B].phase, SyncPhase::Indexing);
}

/// From the first touch of the dog chamfers to engagement, in 8 runs whose tooth phases at
/// dog contact spread over a pitch: the largest angle the gear turned against the sleeve
/// in each, rad, and the ratchets (dog clashes); asserts that each engaged.
fn chamfer_turns(params: &PlantParams, shift_volts: f64) -> Vec<(f64, u64)> {
    let y = &params.synchronizer;
    let pitch = std::f64::consts::TAU / f64::from(y.dog_teeth);
    (0..8)
        .map(|k| {
            let mut plant = coasting_in_gate_b(params);
            plant.state_mut().sleeves[SLEEVE_B].dog_phase_rad[0] =
                (f64::from(k) / 8.0 - 0.5) * pitch;
            let inputs = volts([0.0, 0.0, shift_volts]);
            let (mut turned, mut max_turned) = (None::<f64>, 0.0_f64);
            for _ in 0..1500 {
                let before = plant.state().sleeves[SLEEVE_B];
                plant.step(&inputs, DT);
                let s = plant.state();
                let sleeve = s.sleeves[SLEEVE_B];
                if s.shafts.engaged_gear == 2 {
                    break;
                }
                if sleeve.position_m >= y.dog_contact_m - 1e-9 {
                    let t = turned.get_or_insert(0.0);
                    *t += 0.5 * (before.slip_rad_s + sleeve.slip_rad_s) * DT;
                    max_turned = max_turned.max(t.abs());
                }
            }
            let s = plant.state();
            assert_eq!(
                s.shafts.engaged_gear, 2,
                "{shift_volts} V, phase {k}/8: engaged"
            );
            (max_turned, s.counters.dog_clashes)
        })
        .collect()
}

#[test]
fn the_chamfers_guide_the_synchronized_sleeve_into_a_gap_within_a_pitch() {
    // Whatever the tooth phase at dog contact, the sleeve of a synchronized gear in warm
    // oil enters a gap without ratcheting: the gear turns less than a pitch against it
    // from the first chamfer contact to engagement. (Not always under half a pitch, the
    // nearest gap: the chamfer's push, the ring's 0.5 rad/s release tolerance and the drag
    // leave the gear a relative speed that can carry the gap past a slow tip, and the next
    // chamfer then catches the sleeve before the apex.)
    let mut params = PlantParams::default_embedded();
    let pitch = std::f64::consts::TAU / f64::from(params.synchronizer.dog_teeth);
    for shift_volts in [6.0, 24.0] {
        let runs = chamfer_turns(&params, shift_volts);
        eprintln!("warm, {shift_volts} V: {runs:?}");
        for (turned, clashes) in runs {
            assert_eq!(clashes, 0, "warm, {shift_volts} V: ratcheted");
            assert!(turned < pitch, "warm, {shift_volts} V: turned {turned} rad");
        }
    }
    // Cold oil (-10 degC, about 7 times the drag) rebuilds the slip faster than a slow
    // (6 V) sleeve slides the chamfer depth: it ratchets in some phase, the failure the
    // TCU re-synchronizes for; a fast (24 V) one still gets in within a pitch, ratcheting
    // at most over the apex it met (a tip that lands next to one is pushed over it).
    params.drag.oil_temperature_c = -10.0;
    let slow = chamfer_turns(&params, 6.0);
    let fast = chamfer_turns(&params, 24.0);
    eprintln!("cold, 6 V: {slow:?}\ncold, 24 V: {fast:?}");
    assert!(slow.iter().any(|&(_, clashes)| clashes > 0), "{slow:?}");
    for (turned, clashes) in fast {
        assert!(clashes <= 1, "cold, 24 V: {clashes} ratchets");
        assert!(turned < pitch, "cold, 24 V: turned {turned} rad");
    }
}

/// Slip inertia of gear 2 against the output shaft: the input shaft referred to the output
/// side (`J_is i^2`) in series with the car (`J_out`), kg m^2.
fn slip_inertia_gear_2(params: &PlantParams) -> f64 {
    let v = &params.vehicle;
    let i_fd = params.gears.final_drive_ratio;
    let j_out = params.shafts.output_shaft_inertia_kg_m2
        + (v.mass_kg * v.wheel_radius_m * v.wheel_radius_m + v.wheel_inertia_kg_m2) / (i_fd * i_fd);
    let i2 = params.gears.ratios[1];
    let j_gear = params.shafts.input_shaft_inertia_kg_m2 * i2 * i2;
    1.0 / (1.0 / j_gear + 1.0 / j_out)
}

#[test]
fn the_slip_falls_as_the_cone_law_says_for_the_force_the_linkage_transmits() {
    // Per tick, the cone torque mu_c F R_c / sin(alpha) with F the transmitted axial force,
    // integrated over the synchronization, must account for the slip removed:
    // J_slip |dw| = integral(T dt).
    // The input shaft's oil drag is switched off: it would take its own share of the
    // slip (about 5 % at 3 V over 0.26 s; the drag has its own tests).
    let mut params = PlantParams::default_embedded();
    params.drag.bearing_drag_n_m = 0.0;
    params.drag.churning_drag_n_m = 0.0;
    let y = &params.synchronizer;
    let cone_per_n = y.cone_torque_per_n_m();
    let j_slip = slip_inertia_gear_2(&params);
    for shift_volts in [3.0, 12.0, 24.0] {
        let mut plant = coasting_in_gate_b(&params);
        let inputs = volts([0.0, 0.0, shift_volts]);
        let (mut impulse, mut start_slip, mut end_slip) = (0.0, None, 0.0);
        for _ in 0..1500 {
            let before = plant.state().sleeves[SLEEVE_B];
            plant.step(&inputs, DT);
            let after = plant.state().sleeves[SLEEVE_B];
            if after.phase == SyncPhase::Synchronizing {
                start_slip.get_or_insert(before.slip_rad_s);
                // Cone torque from the transmitted force of this tick (trapezoid).
                impulse += 0.5 * cone_per_n * (before.axial_force_n + after.axial_force_n) * DT;
                end_slip = after.slip_rad_s;
            }
            if after.synchronized {
                break;
            }
        }
        let start = start_slip.expect("ring contact");
        let removed = j_slip * (start - end_slip).abs();
        eprintln!("{shift_volts} V: cone impulse {impulse:.4} N m s, J dw {removed:.4}");
        assert!(
            (impulse - removed).abs() < 0.03 * removed,
            "{shift_volts} V: cone impulse {impulse} N m s against J dw = {removed}"
        );
    }
}

#[test]
fn the_blocked_sleeve_presses_the_cone_with_the_actuator_force() {
    // The engine holds the slip, so the sleeve stays on the ring. Once the linkage has
    // settled, the axial force on the cone is the motor's force k_t i / k_mech (the detent
    // is behind, the only other force is the linkage's static friction).
    let params = PlantParams::default_embedded();
    let mut plant = engine_pushing(&params, 400.0);
    let hold = plant.holding_voltage_v(CLUTCH);
    let k_t = params.motor.shift.torque_constant_n_m_per_a;
    let k_mech = params.mechanism.shift.ratio_m_per_rad;
    let friction = params.mechanism.shift.coulomb_friction_n;
    for shift_volts in [3.0, 8.0] {
        run(&mut plant, &volts([hold, 0.0, shift_volts]), 800, |_| {});
        let s = plant.state();
        let sleeve = s.sleeves[SLEEVE_B];
        assert_eq!(sleeve.phase, SyncPhase::Synchronizing);
        let actuator_n = k_t * s.actuators[SHIFT].motor.current_a / k_mech;
        // Stalled: the current is the terminal voltage over the winding's resistance, the
        // command less the harness's sag (the shift motor's own bus current) over R at the
        // winding's temperature (both a fraction of a percent here).
        let winding = plant_rt::motor::WindingThermal::from_params(
            &params.motor.shift,
            params.supply.ambient_temperature_c,
        );
        let a = s.actuators[SHIFT];
        let r_hot = winding.resistance_at_ohm(a.winding_temperature_c);
        assert!(
            (a.terminal_voltage_v
                - shift_volts * s.bus_voltage_v / params.supply.nominal_voltage_v)
                .abs()
                < 1e-12
        );
        assert!(
            (a.motor.current_a - a.terminal_voltage_v / r_hot).abs() < 1e-3,
            "{} A against {} A",
            a.motor.current_a,
            a.terminal_voltage_v / r_hot
        );
        assert!(
            (sleeve.axial_force_n - actuator_n).abs() <= friction + 0.005 * actuator_n,
            "{shift_volts} V: axial {} N against the actuator's {actuator_n} N",
            sleeve.axial_force_n
        );
        assert!((sleeve.linkage_force_n - sleeve.axial_force_n).abs() < 1e-6 * actuator_n);
    }
}

#[test]
fn an_impact_on_the_ring_loads_the_linkage_not_the_cone() {
    // At full voltage the sleeve reaches the ring at speed. The impact's kinetic energy
    // goes into the linkage spring and its damping: the cone force starts from 0 and rises
    // over the linkage's quarter period, bounded by the static force plus v0 sqrt(k m_eq);
    // it never jumps the way a stiff contact's damping force would.
    let params = PlantParams::default_embedded();
    let y = &params.synchronizer;
    let mut plant = coasting_in_gate_b(&params);
    let inputs = volts([0.0, 0.0, 24.0]);
    let m_eq = plant.motors()[SHIFT].inertia_kg_m2 / params.mechanism.shift.ratio_m_per_rad.powi(2);
    let stall_n = params.motor.shift.torque_constant_n_m_per_a * 24.0
        / params.motor.shift.resistance_ohm
        / params.mechanism.shift.ratio_m_per_rad;
    let (mut v0, mut peak, mut first, mut peak_tick, mut contact_tick) = (0.0, 0.0_f64, None, 0, 0);
    for k in 0..300 {
        let before = plant.state().actuators[SHIFT].speed_m_s;
        plant.step(&inputs, DT);
        let sleeve = plant.state().sleeves[SLEEVE_B];
        if sleeve.phase == SyncPhase::Synchronizing {
            if first.is_none() {
                first = Some(sleeve.axial_force_n);
                v0 = before;
                contact_tick = k;
            }
            if sleeve.axial_force_n > peak {
                peak = sleeve.axial_force_n;
                peak_tick = k;
            }
        }
        if sleeve.synchronized {
            break;
        }
    }
    let first = first.expect("ring contact");
    let k_l = y.linkage_stiffness_n_per_m;
    let bound = stall_n + v0 * (k_l * m_eq).sqrt();
    eprintln!(
        "v0 {v0:.4} m/s, first {first:.0} N, peak {peak:.0} N after {} ms, bound {bound:.0} N",
        peak_tick - contact_tick
    );
    assert!(v0 > 0.05, "the sleeve arrives at speed: {v0} m/s");
    // One tick of linkage compression at v0 and its damping force at most.
    let first_bound = (k_l * DT + y.linkage_damping_n_s_per_m) * v0;
    assert!(
        first <= first_bound,
        "first tick on the ring: {first} N > {first_bound} N"
    );
    assert!(
        peak < bound,
        "peak {peak} N above the linkage bound {bound} N"
    );
    assert!(
        peak_tick - contact_tick >= 3,
        "the force rises over the linkage mode"
    );
}

#[test]
fn a_ring_taken_off_its_cone_releases_and_blocks_again_on_the_next_approach() {
    // What the TCU's re-synchronization relies on: the ring synchronizes and indexes; the
    // sleeve is pulled back off it. With tan(alpha) > mu the released cone carries nothing
    // more (no axial force, no torque: the drag alone rebuilds the slip), the latch resets
    // below ring contact, and the next approach is blocked at the ring again until the
    // cone has synchronized once more.
    let params = PlantParams::default_embedded();
    let y = &params.synchronizer;
    let mut plant = coasting_in_gate_b(&params);
    let mut k = 0;
    while !plant.state().sleeves[SLEEVE_B].synchronized {
        plant.step(&volts([0.0, 0.0, 6.0]), DT);
        k += 1;
        assert!(k < 1500, "synchronized");
    }
    // Back off below the ring and wait there for the drag to rebuild the slip.
    for _ in 0..400 {
        plant.step(&volts([0.0, 0.0, -3.0]), DT);
        let sleeve = plant.state().sleeves[SLEEVE_B];
        if sleeve.position_m < y.ring_contact_m {
            assert!(!sleeve.synchronized, "the latch resets off the ring");
            assert_eq!(sleeve.axial_force_n, 0.0);
            assert_eq!(sleeve.cone_torque_n_m, 0.0);
        }
        if sleeve.position_m < y.detent_width_m {
            break;
        }
    }
    run(&mut plant, &volts([0.0, 0.0, 0.0]), 300, |_| {});
    let slip = plant.state().sleeves[SLEEVE_B].slip_rad_s;
    assert!(
        slip.abs() > 5.0 * y.sync_speed_tolerance_rad_s,
        "slip rebuilt: {slip}"
    );
    // The second approach: blocked at the ring while it slips, then synchronized again.
    let (mut blocked, mut resynchronized) = (false, false);
    for _ in 0..1500 {
        plant.step(&volts([0.0, 0.0, 6.0]), DT);
        let sleeve = plant.state().sleeves[SLEEVE_B];
        if !sleeve.synchronized && sleeve.phase == SyncPhase::Synchronizing {
            blocked = true;
            assert!(sleeve.position_m < y.ring_contact_m + 2e-4);
        }
        resynchronized |= blocked && sleeve.synchronized;
        if plant.state().shafts.engaged_gear == 2 {
            break;
        }
    }
    assert!(blocked && resynchronized);
    assert_eq!(plant.state().shafts.engaged_gear, 2);
}

#[test]
fn a_blocked_engagement_holds_the_synchronized_sleeve_at_the_ring_until_it_is_freed() {
    let params = PlantParams::default_embedded();
    let y = &params.synchronizer;
    let mut plant = coasting_in_gate_b(&params);
    let mut blocked = [false; plant_rt::plant::GEARS];
    blocked[1] = true;
    plant.set_engagements_blocked(blocked);
    let inputs = volts([0.0, 0.0, 6.0]);
    for k in 0..1000 {
        plant.step(&inputs, DT);
        let s = plant.state();
        let sleeve = s.sleeves[SLEEVE_B];
        assert!(
            sleeve.position_m < y.ring_contact_m + 2e-4,
            "tick {k}: sleeve at {} past a blocked ring",
            sleeve.position_m
        );
        assert_eq!(s.shafts.engaged_gear, 0, "tick {k}: engaged while blocked");
    }
    // The cone, pressed, has brought the gear to the output's speed: synchronized, yet
    // the ring has not let the sleeve pass.
    let sleeve = plant.state().sleeves[SLEEVE_B];
    assert!(
        sleeve.slip_rad_s.abs() < y.sync_speed_tolerance_rad_s,
        "slip {}",
        sleeve.slip_rad_s
    );
    assert_eq!(sleeve.phase, SyncPhase::Synchronizing);
    assert!(sleeve.axial_force_n > 10.0, "{}", sleeve.axial_force_n);
    // Freed: the synchronized ring indexes and 2nd engages.
    plant.set_engagements_blocked([false; plant_rt::plant::GEARS]);
    let engaged_after = (0..500).find(|_| {
        plant.step(&inputs, DT);
        plant.state().shafts.engaged_gear == 2
    });
    assert!(
        engaged_after.is_some_and(|k| k < 200),
        "{engaged_after:?} ticks"
    );
}
