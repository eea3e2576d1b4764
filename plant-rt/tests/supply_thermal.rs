//! The actuators' shared supply and the motors' winding temperature: the bus voltage
//! behind the harness is the supply less `R_h I_bus`, so a stalled clutch motor lowers
//! what the select motor gets; the winding settles at `T_amb + P R_th` with the copper's
//! resistance `R_25 (1 + alpha (T - 25))`, along the first-order law's time course.

mod common;

use common::{DT, plant_with, volts};
use ipc_types::{CLUTCH, SELECT};
use plant_rt::motor::{ALPHA_COPPER_PER_K, WindingThermal};
use plant_rt::{Pedals, Plant, PlantParams};

/// A plant at standstill in neutral, its clutch actuator at the released stop (where a
/// release voltage stalls it).
fn standstill(params: &PlantParams) -> Plant {
    let mut plant = plant_with(params, 0, 0.0, Pedals::default());
    let a = &mut plant.state_mut().actuators[CLUTCH];
    a.position_m = params.mechanism.clutch.stop_min_m;
    a.motor.current_a = 0.0;
    plant
}

#[test]
fn the_bus_sags_by_the_harness_resistance_times_the_bus_current() {
    let mut params = PlantParams::default_embedded();
    // A harness 5 times the default's so that the sag stands well above the thermal drift
    // of the motor's resistance over the run (checked separately below).
    params.supply.harness_resistance_ohm = 0.2;
    let (v_s, r_h) = (
        params.supply.voltage_v,
        params.supply.harness_resistance_ohm,
    );
    let mut plant = standstill(&params);
    // The clutch motor pushed into its released stop at -6 V: it stalls, so its current is
    // set by the resistances alone. With duty d = -6 / 24 the bridge draws d I from the
    // bus, and the stalled motor sees d V_bus: I = d V_bus / R, V_bus = V_s - R_h d I, so
    // I = d V_s / (R + d^2 R_h) and V_bus = V_s R / (R + d^2 R_h).
    let v_cl = -6.0;
    for _ in 0..300 {
        plant.step(&volts([v_cl, 0.0, 0.0]), DT);
    }
    let s = plant.state();
    let d = v_cl / v_s;
    let r = WindingThermal::from_params(&params.motor.clutch, params.supply.ambient_temperature_c)
        .resistance_at_ohm(s.actuators[CLUTCH].winding_temperature_c);
    let i_expect = d * v_s / (r + d * d * r_h);
    let i = s.actuators[CLUTCH].motor.current_a;
    assert!((i / i_expect - 1.0).abs() < 1e-3, "{i} A vs {i_expect} A");
    // The sag is I_bus R_h, I_bus = d I.
    let sag = v_s - s.bus_voltage_v;
    assert!(
        (sag - d * i * r_h).abs() < 1e-3 * sag,
        "sag {sag} V vs {} V",
        d * i * r_h
    );
    assert!(sag > 0.1, "{sag}");
    // The select motor commanded 6 V at the same time gets 6 V times V_bus / V_s: its
    // no-load speed drops in proportion.
    for _ in 0..300 {
        plant.step(&volts([v_cl, 0.0, 0.0]), DT);
    }
    let mut alone = standstill(&params);
    let select_v = 3.0;
    for _ in 0..300 {
        plant.step(&volts([v_cl, select_v, 0.0]), DT);
        alone.step(&volts([0.0, select_v, 0.0]), DT);
    }
    let terminal = plant.state().actuators[SELECT].terminal_voltage_v;
    let bus = plant.state().bus_voltage_v;
    assert!((terminal - select_v * bus / v_s).abs() < 1e-12);
    let alone_terminal = alone.state().actuators[SELECT].terminal_voltage_v;
    assert!(
        terminal < alone_terminal - 0.9 * select_v * sag / v_s,
        "{terminal} V beside the stalled clutch, {alone_terminal} V alone"
    );
}

#[test]
fn an_ideal_supply_without_harness_gives_every_motor_its_command() {
    let mut params = PlantParams::default_embedded();
    params.supply.harness_resistance_ohm = 0.0;
    let mut plant = standstill(&params);
    for _ in 0..100 {
        plant.step(&volts([-6.0, 3.0, 2.0]), DT);
    }
    let s = plant.state();
    assert_eq!(s.bus_voltage_v, params.supply.voltage_v);
    assert_eq!(s.actuators.map(|a| a.terminal_voltage_v), [-6.0, 3.0, 2.0]);
}

/// The commands are duty cycles of the nominal 24 V whatever the battery's level: on a
/// 16 V battery a -6 V command gives -4 V at the terminals and a -30 V one is clamped to a
/// full duty cycle (-16 V, counted); on a charging 32 V one a 3 V command gives 4 V.
#[test]
fn commands_are_duty_cycles_of_the_nominal_supply_on_any_battery_level() {
    let mut params = PlantParams::default_embedded();
    params.supply.harness_resistance_ohm = 0.0;
    for (battery_v, commands, terminals) in [
        (16.0, [-6.0, 3.0, 2.0], [-4.0, 2.0, 4.0 / 3.0]),
        (16.0, [-30.0, 0.0, 0.0], [-16.0, 0.0, 0.0]),
        (32.0, [-6.0, 3.0, 2.0], [-8.0, 4.0, 8.0 / 3.0]),
    ] {
        params.supply.voltage_v = battery_v;
        let mut plant = standstill(&params);
        for _ in 0..10 {
            plant.step(&volts(commands), DT);
        }
        let s = plant.state();
        assert_eq!(s.bus_voltage_v, battery_v);
        for (a, expected) in terminals.iter().enumerate() {
            let terminal = s.actuators[a].terminal_voltage_v;
            assert!(
                (terminal - expected).abs() < 1e-12,
                "{battery_v} V: {a}: {terminal}"
            );
        }
        let clamped = s.counters.voltage_clamped[CLUTCH];
        assert_eq!(clamped > 0, commands[CLUTCH].abs() > 24.0, "{battery_v} V");
    }
}

/// The winding's temperature course under a stall at constant voltage `v`, by a fine RK4
/// integration of `tau dT/dt = T_amb + R_th V^2 / R(T) - T` (the loss falls as the copper
/// heats): the reference the plant is checked against, at `times_s`.
fn reference_course(w: &WindingThermal, v: f64, times_s: &[f64]) -> Vec<f64> {
    let rate =
        |t: f64| (w.steady_temperature_c(v * v / w.resistance_at_ohm(t)) - t) / w.time_constant_s;
    let h = 1e-3;
    let mut t = w.ambient_c;
    let mut now = 0.0;
    let mut out = Vec::new();
    for &target in times_s {
        while now < target - 1e-12 {
            let k1 = rate(t);
            let k2 = rate(t + 0.5 * h * k1);
            let k3 = rate(t + 0.5 * h * k2);
            let k4 = rate(t + h * k3);
            t += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
            now += h;
        }
        out.push(t);
    }
    out
}

#[test]
fn the_winding_heats_to_ambient_plus_loss_times_thermal_resistance_with_its_time_constant() {
    let mut params = PlantParams::default_embedded();
    // Thermal time constant 2 s (so the test sees several of them), 10 K/W; no harness,
    // so the motor's voltage is exactly its command.
    params.motor.clutch.thermal_time_constant_s = 2.0;
    params.motor.clutch.thermal_resistance_k_per_w = 10.0;
    params.supply.harness_resistance_ohm = 0.0;
    params.supply.ambient_temperature_c = 40.0;
    let w = WindingThermal::from_params(&params.motor.clutch, 40.0);
    let mut plant = standstill(&params);
    // Stalled against the released stop at -2 V: 5.6 A at 25 deg C; starting at 40 deg C.
    let v = -2.0;
    let times = [2.0, 4.0, 10.0, 16.0];
    let expected = reference_course(&w, v, &times);
    let mut k = 0;
    let mut got = Vec::new();
    for &t in &times {
        while (k as f64) * DT < t - 1e-9 {
            plant.step(&volts([v, 0.0, 0.0]), DT);
            k += 1;
        }
        got.push(plant.state().actuators[CLUTCH].winding_temperature_c);
    }
    for ((t, g), e) in times.iter().zip(&got).zip(&expected) {
        let rise = e - w.ambient_c;
        assert!((g - e).abs() < 0.005 * rise, "t {t}: {g} vs {e} deg C");
    }
    // The steady state: T = T_amb + R_th V^2 / R(T), i.e. with x = T - T_ref the quadratic
    // R_25 (1 + alpha x)(T - T_amb) = R_th V^2, solved here in closed form.
    let (r25, rth, amb) = (w.resistance_ohm, w.thermal_resistance_k_per_w, w.ambient_c);
    let t_ref = WindingThermal::REFERENCE_C;
    // r25 (1 + a (T - t_ref)) (T - amb) = rth v^2: a T^2 + b T + c = 0.
    let a = r25 * ALPHA_COPPER_PER_K;
    let b = r25 * (1.0 - ALPHA_COPPER_PER_K * t_ref) - a * amb;
    let c = -r25 * (1.0 - ALPHA_COPPER_PER_K * t_ref) * amb - rth * v * v;
    let steady = (-b + (b * b - 4.0 * a * c).sqrt()) / (2.0 * a);
    let last = got[got.len() - 1];
    // 16 s = 8 time constants (the effective one is shorter still: the loss falls as the
    // copper heats), so 0.1 % of the rise remains at most.
    assert!(
        (last - steady).abs() < 1e-3 * (steady - amb),
        "{last} vs the steady {steady} deg C"
    );
    // The copper's resistance rose with it: the stall current fell by 1 + alpha dT.
    let i = plant.state().actuators[CLUTCH].motor.current_a;
    let i_expect = v / (r25 * (1.0 + ALPHA_COPPER_PER_K * (last - t_ref)));
    assert!((i / i_expect - 1.0).abs() < 1e-3, "{i} vs {i_expect}");
    assert!(i.abs() < 0.9 * (v / r25).abs());
}

#[test]
fn the_exact_step_reaches_63_percent_of_the_rise_after_one_time_constant() {
    let params = PlantParams::default_embedded();
    let w = WindingThermal::from_params(&params.motor.clutch, 25.0);
    // 96 W, the normally-open clutch's holding loss, held for one time constant (1200 s)
    // in 1 s steps: the rise is (1 - 1/e) of P R_th = 96 K.
    let mut t = 25.0;
    for _ in 0..1200 {
        t = w.step_c(t, 96.0, 1.0);
    }
    let rise = t - 25.0;
    assert!(
        (rise - 96.0 * (1.0 - (-1.0f64).exp())).abs() < 1e-9,
        "{rise}"
    );
    assert_eq!(w.steady_temperature_c(96.0), 25.0 + 96.0 * 1.0);
}
