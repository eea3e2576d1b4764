//! The actuator ECU's safe state (`plant_rt::safe_state`) for each clutch concept, stepped
//! on the plant as the plant process applies it: a normally-closed clutch closes in gear at
//! speed (the drive stays connected), and at standstill in gear the ECU pulls neutral with
//! the clutch held open before it lets the clutch close, so a driver's pedal cannot launch
//! the car; a normally-open clutch's safe state is unpowered.

mod common;

use amt_core::ClutchConcept;
use common::{DT, plant_with, volts};
use ipc_types::CLUTCH;
use plant_rt::safe_state::{SafeState, safe_state};
use plant_rt::{Pedals, Plant, PlantParams};

/// A plant in 1st at `speed_mps` with the clutch released (as the TCU leaves it when it
/// dies mid-shift or at a standstill) and the driver's pedals `pedals`.
fn released_in_first(params: &PlantParams, speed_mps: f64, pedals: Pedals) -> Plant {
    let mut plant = plant_with(params, 1, speed_mps, pedals);
    let a = &mut plant.state_mut().actuators[CLUTCH];
    a.position_m = params.mechanism.clutch.stop_min_m;
    a.motor.current_a = 0.0;
    plant
}

/// Steps `plant` for `ticks` with the safe state (or every bridge off with `naive`),
/// calling `check` after each tick.
fn run_safe(plant: &mut Plant, ticks: usize, naive: bool, mut check: impl FnMut(&Plant)) {
    for _ in 0..ticks {
        // Naive: every motor unpowered (bridges off), as when the ECU itself dies.
        let ecu = if naive {
            SafeState {
                voltage_v: [0.0; 3],
                bridge_off: [true; 3],
            }
        } else {
            safe_state(plant)
        };
        plant.set_bridges_off(ecu.bridge_off);
        plant.step(&volts(ecu.voltage_v), DT);
        check(plant);
    }
}

#[test]
fn in_gear_at_speed_the_normally_closed_clutch_closes_and_the_gear_stays() {
    let params = PlantParams::default_embedded();
    // 8 m/s in 1st: the input shaft turns at ~350 rad/s, far above idle.
    let mut plant = released_in_first(&params, 8.0, Pedals::default());
    // 3 s: the unpowered clutch's closing and its bounce (clutch_springs.rs).
    run_safe(&mut plant, 3000, false, |p| {
        assert_eq!(p.state().shafts.engaged_gear, 1, "the gear stays in");
    });
    let s = plant.state();
    assert!(
        s.clutch.normal_force_n > 0.8 * params.clutch.clamp_force_n,
        "clamp {}",
        s.clutch.normal_force_n
    );
    assert!(s.shafts.engine_rad_s > params.powertrain.engine_idle_rad_s);
}

#[test]
fn at_standstill_in_gear_the_safe_state_pulls_neutral_before_the_clutch_closes() {
    let params = PlantParams::default_embedded();
    // The TCU died at a standstill in 1st with the clutch held open, and the driver steps
    // on the pedal (30 %): unpowered, the diaphragm closes the clutch and launches the car.
    let pedals = Pedals {
        accel: 0.3,
        brake: 0.0,
    };
    let mut naive = released_in_first(&params, 0.0, pedals);
    run_safe(&mut naive, 1500, true, |_| {});
    let launched = naive.state().vehicle.speed_mps;
    assert!(launched > 0.5, "0 V launches the car: {launched} m/s");
    assert_eq!(naive.state().shafts.engaged_gear, 1);

    // The safe state holds the clutch open until the gearbox reads neutral, then lets it
    // close: the car stays put.
    let mut plant = released_in_first(&params, 0.0, pedals);
    let mut neutral_at = None;
    let mut k = 0;
    // 3 s: neutral, then the unpowered clutch's closing and its bounce (clutch_springs.rs).
    run_safe(&mut plant, 3000, false, |p| {
        let s = p.state();
        k += 1;
        if s.shafts.engaged_gear != 0 {
            assert!(
                s.clutch.normal_force_n == 0.0,
                "tick {k}: the clutch clamps {} N while a gear is in",
                s.clutch.normal_force_n
            );
        } else if neutral_at.is_none() {
            neutral_at = Some(k);
        }
        assert!(s.vehicle.speed_mps.abs() < 0.01, "tick {k}: the car moves");
    });
    let neutral_at = neutral_at.expect("pulled to neutral");
    // 9.8 mm at the fallback's 12 V takes ~0.1-0.2 s.
    assert!(neutral_at < 500, "neutral after {neutral_at} ticks");
    let s = plant.state();
    assert_eq!(s.shafts.engaged_gear, 0);
    assert!(
        s.clutch.normal_force_n > 0.8 * params.clutch.clamp_force_n,
        "then closed: {}",
        s.clutch.normal_force_n
    );
}

#[test]
fn the_normally_open_safe_state_is_zero_volts_on_every_bridge() {
    let mut params = PlantParams::default_embedded();
    params.clutch.concept = ClutchConcept::NormallyOpen;
    for speed in [0.0, 8.0] {
        let plant = released_in_first(&params, speed, Pedals::default());
        assert_eq!(safe_state(&plant), SafeState::default());
    }
}
