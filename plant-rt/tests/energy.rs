//! Energy: with no input the stored energy of actuators and shafts never rises; with every
//! dissipative term switched off it is conserved to integrator accuracy.

mod common;

use amt_core::ClutchConcept;
use common::{DT, plant_with, volts};
use ipc_types::{CLUTCH, SELECT, SHIFT};
use plant_rt::{Pedals, Plant, PlantParams};

/// Gives the actuators and the driveline something to dissipate: the clutch starts loaded
/// by its springs (the default normally-closed one released, which the diaphragm closes at
/// zero volts; a normally-open one engaged, which its springs open), the select finger
/// moves into its gate walls and the shift motor carries a current; the driveline starts
/// twisted.
fn excite(plant: &mut Plant) {
    let concept = plant.params().clutch.concept;
    let s = plant.state_mut();
    if concept == ClutchConcept::NormallyClosed {
        s.actuators[CLUTCH].position_m = 0.0;
        s.actuators[CLUTCH].motor.current_a = 0.0;
    }
    s.actuators[SELECT].motor.speed_rad_s = 2000.0;
    s.actuators[SHIFT].motor.current_a = 2.0;
    s.shafts.twist_rad += 0.02;
}

#[test]
fn without_input_energy_only_decreases() {
    let params = PlantParams::default_embedded();
    let first = energy_only_decreases(&params);
    // And it did dissipate: the released clutch's spring energy is mostly gone. It is the
    // integral of the springs' net load over the release travel, 0.97 J (the table of
    // mpc.toml model.clutch.closed_load_n, trapezoidal: 966.8 N mm): the compensation
    // spring leaves 1/8 of the 8 J the normally-open clutch's springs store engaged.
    assert!(
        (first.actuators[CLUTCH].potential_j - 0.967).abs() < 0.01,
        "{}",
        first.actuators[CLUTCH].potential_j
    );
}

#[test]
fn without_input_energy_only_decreases_with_a_normally_open_clutch() {
    let mut params = PlantParams::default_embedded();
    params.clutch.concept = ClutchConcept::NormallyOpen;
    let first = energy_only_decreases(&params);
    // The clamp and release springs store 8 J at 10 mm (4000 N * 6 mm / 3 + 1.5e4 N/m *
    // (10 mm)^2 / 2 = 8.75 J), which the unpowered clutch loses as it opens.
    assert!(first.actuators[CLUTCH].potential_j > 7.9);
}

/// Steps `params` from [`excite`] at 0 V for 3 s: every tick each group's stored energy
/// falls, and the actuators lose more than half of theirs. Returns the first energies.
fn energy_only_decreases(params: &PlantParams) -> plant_rt::EnergyBreakdown {
    let mut plant = plant_with(params, 1, 6.0, Pedals::default());
    excite(&mut plant);
    let zero = volts([0.0; 3]);
    let mut last = plant.energy();
    let first = last;
    for k in 0..3000 {
        plant.step(&zero, DT);
        let e = plant.energy();
        // Every tick, each group separately (they exchange no work with each other).
        assert!(
            e.actuators_j() <= last.actuators_j(),
            "tick {k}: actuators {} -> {}",
            last.actuators_j(),
            e.actuators_j()
        );
        assert!(
            e.shafts_j() <= last.shafts_j(),
            "tick {k}: shafts {} -> {}",
            last.shafts_j(),
            e.shafts_j()
        );
        last = e;
    }
    assert!(
        last.actuators_j() < 0.5 * first.actuators_j(),
        "{} of {}",
        last.actuators_j(),
        first.actuators_j()
    );
    assert!(last.shafts_j() < first.shafts_j());
    // At 0 V the clutch moves the way its concept's springs push it, braked by the shorted
    // motor's back-EMF (k^2 / (R k_mech^2) = 180 kN s/m): a normally-open one opens fast
    // under the clamp load and then creeps on the release spring's 60 N at the kiss point
    // (a third of a millimetre per second); a normally-closed one creeps towards
    // engagement on the ~60 N the compensation spring leaves.
    let x_cl = plant.state().actuators[CLUTCH].position_m;
    if params.clutch.concept.engaged_unpowered() {
        assert!(
            x_cl > 0.5e-3 && x_cl < params.clutch.kiss_point_m,
            "crept to {x_cl} m"
        );
    } else {
        assert!(
            x_cl < params.clutch.kiss_point_m + 0.5e-3,
            "opened to {x_cl} m"
        );
    }
    first
}

/// Relative energy drift over 2 s of lossless motion with sub-step `h`.
fn lossless_drift(h: f64) -> (f64, f64) {
    let mut params = PlantParams::default_embedded();
    params.integrator.dissipation = false;
    params.integrator.max_substep_s = h;
    let mut plant = plant_with(&params, 1, 6.0, Pedals::default());
    excite(&mut plant);
    let zero = volts([0.0; 3]);
    let e0 = plant.energy().total_j();
    let (mut worst_act, mut worst_total): (f64, f64) = (0.0, 0.0);
    let a0 = plant.energy().actuators_j();
    let mut reach: f64 = 0.0;
    for _ in 0..2000 {
        plant.step(&zero, DT);
        reach = reach.max(plant.state().actuators[SELECT].position_m.abs());
        let e = plant.energy();
        worst_total = worst_total.max((e.total_j() - e0).abs() / e0);
        worst_act = worst_act.max((e.actuators_j() - a0).abs() / a0);
    }
    // The motion really happened: the select finger bounced off its gate walls.
    assert!(
        reach > params.select.gate_half_width_m,
        "select reach {reach}"
    );
    (worst_act, worst_total)
}

#[test]
fn lossless_energy_is_conserved_to_integrator_accuracy() {
    let (act_coarse, total_coarse) = lossless_drift(1e-4);
    let (act_fine, total_fine) = lossless_drift(1e-5);
    eprintln!(
        "drift h=1e-4: actuators {act_coarse:.2e} total {total_coarse:.2e}; h=1e-5: {act_fine:.2e} {total_fine:.2e}"
    );
    // Stated tolerance: 2 % of the actuators' stored energy and 0.01 % of the total at the
    // default 0.1 ms sub-step (measured 1.1 % / 0.002 %: the select finger's wall impacts,
    // w h = 0.06, dominate), and the error shrinks in proportion to the sub-step
    // (first-order semi-implicit Euler).
    assert!(act_coarse < 2e-2 && total_coarse < 1e-4);
    assert!(total_fine < 0.3 * total_coarse.max(1e-12) || total_fine < 1e-4);
    assert!(act_fine < 0.3 * act_coarse.max(1e-12) || act_fine < 1e-4);
}
