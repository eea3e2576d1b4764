//! Configuration loading: the embedded default, errors that name the key, and the gains
//! following the stated tuning rules at every controller rate.

use amt_core::config::{ConfigError, Document};
use ctrl_rt::CascadedPid;
use ctrl_rt::config::{CtrlConfig, DEFAULT_CTRL_TOML};
use ctrl_rt::pid::tuning::{CurrentControl, DEFAULT_TUNING, design};

fn error_key(toml_text: &str) -> String {
    match CtrlConfig::from_toml_str(toml_text) {
        Ok(_) => panic!("expected an error"),
        Err(ConfigError::Parse { key, .. } | ConfigError::Invalid { key, .. }) => key,
    }
}

fn replace_once(text: &str, from: &str, to: &str) -> String {
    assert_eq!(
        text.matches(from).count(),
        1,
        "pattern {from:?} must be unique"
    );
    text.replacen(from, to, 1)
}

#[test]
fn embedded_default_loads() {
    let config = CtrlConfig::default_embedded().expect("embedded config loads");
    assert_eq!(config.lookup.top_gear(), 5);
    assert_eq!(config.actuators.supply_voltage_v, 24.0);
}

#[test]
fn missing_key_is_named() {
    let text = replace_once(DEFAULT_CTRL_TOML, "shift_in_s = 2.0\n", "");
    let key = error_key(&text);
    assert_eq!(key, "sequencer.timeout.shift_in_s");
    let message = CtrlConfig::from_toml_str(&text)
        .expect_err("error")
        .to_string();
    assert!(message.contains("shift_in_s"), "{message}");
}

#[test]
fn unknown_key_is_named() {
    let text = replace_once(
        DEFAULT_CTRL_TOML,
        "[pid.tuning]\n",
        "[pid.tuning]\nspeed_ration = 4.0\n",
    );
    assert_eq!(error_key(&text), "pid.tuning.speed_ration");
    // In an optional gain override as well.
    let text = replace_once(
        DEFAULT_CTRL_TOML,
        "[pid.shift]\n",
        "[pid.shift.speed]\nkp = 0.06\nki = 2.2\nkq = 1.0\n\n[pid.shift]\n",
    );
    let key = error_key(&text);
    assert_eq!(key, "pid.shift.speed.kq");
    let message = CtrlConfig::from_toml_str(&text)
        .expect_err("error")
        .to_string();
    assert!(message.contains("kq"), "{message}");
}

#[test]
fn invalid_values_are_named() {
    let cases = [
        (
            "supply_voltage_v = 24.0",
            "supply_voltage_v = -1.0",
            "actuators.supply_voltage_v",
        ),
        (
            "max_current_a = 10.0",
            "max_current_a = 0.0",
            "pid.shift.max_current_a",
        ),
        (
            "speed_ratio = 4.0",
            "speed_ratio = 1.0",
            "pid.tuning.speed_ratio",
        ),
        (
            "bandwidth_fraction_of_nyquist = 0.2",
            "bandwidth_fraction_of_nyquist = 0.7",
            "pid.tuning.bandwidth_fraction_of_nyquist",
        ),
        (
            "max_current_bandwidth_rad_s = 600.0",
            "max_current_bandwidth_rad_s = 0.0",
            "pid.tuning.max_current_bandwidth_rad_s",
        ),
        (
            "min_current_bandwidth_per_electrical_pole = 0.5",
            "min_current_bandwidth_per_electrical_pole = -0.5",
            "pid.tuning.min_current_bandwidth_per_electrical_pole",
        ),
        (
            "resistance_ohm = 0.36",
            "resistance_ohm = 0.0",
            "actuators.clutch.resistance_ohm",
        ),
        (
            "clutch_engage_s = 1.5",
            "clutch_engage_s = 0.0",
            "sequencer.timeout.clutch_engage_s",
        ),
        (
            "shift_log_capacity = 1024",
            "shift_log_capacity = 0",
            "sequencer.shift_log_capacity",
        ),
        (
            "blocked_time_s = 0.15",
            "blocked_time_s = 0.0",
            "sequencer.resync.blocked_time_s",
        ),
        (
            "retract_below_ring_m = 0.0005",
            "retract_below_ring_m = 0.003",
            "sequencer.resync.retract_below_ring_m",
        ),
        (
            "lost_slip_rad_s = 2.0",
            "lost_slip_rad_s = -1.0",
            "sequencer.resync.lost_slip_rad_s",
        ),
        (
            "max_attempts = 3",
            "max_attempts = 11",
            "sequencer.resync.max_attempts",
        ),
        (
            "downshift_mps_pedal0 = [2.5, 5.5, 9.0, 13.0]",
            "downshift_mps_pedal0 = [2.5, 5.5, 12.5, 13.0]",
            "schedule.downshift_mps_pedal0[2]",
        ),
        (
            "upshift_mps_pedal1 = [8.5, 15.0, 22.0, 30.0]",
            "upshift_mps_pedal1 = [8.5, 15.0, 22.0]",
            "schedule.upshift_mps_pedal1",
        ),
        ("gear = 5\n", "gear = 2\n", "lookup.gears[4].gear"),
        (
            "clutch_disengaged_m = 0.0\n",
            "clutch_disengaged_m = 0.0099\n",
            "lookup.clutch_disengaged_m",
        ),
        (
            "anti_windup = \"conditional\"",
            "anti_windup = \"sometimes\"",
            "pid.anti_windup",
        ),
        (
            "position_ratio = 4.0",
            "position_ratio = \"fast\"",
            "pid.tuning.position_ratio",
        ),
        (
            "[pid.select]\n",
            "[pid.select.speed]\nkp = 0.03\nki = -1.0\n[pid.select]\n",
            "pid.select.speed.ki",
        ),
        (
            "[pid.clutch]\n",
            "[pid.clutch.current]\nkp = \"fast\"\nki = 216.0\n[pid.clutch]\n",
            "pid.clutch.current.kp",
        ),
        (
            "[pid.clutch]\n",
            "[pid.clutch.position]\nkp = 125000.0\n[pid.clutch]\n",
            "pid.clutch.position.ki",
        ),
        // The diagnosis's thresholds and reactions.
        (
            "current_a = [20.0, 2.0, 5.0]",
            "current_a = [20.0, -2.0, 5.0]",
            "diagnosis.jam.current_a.select",
        ),
        (
            "measured_fraction = 0.1",
            "measured_fraction = 1.5",
            "diagnosis.open_circuit.measured_fraction",
        ),
        (
            "time_constant_s = 0.05",
            "time_constant_s = 0.0",
            "diagnosis.position_motor_mismatch.time_constant_s",
        ),
        (
            "resistance_fraction = 0.5",
            "resistance_fraction = 1.5",
            "diagnosis.current_plausibility.resistance_fraction",
        ),
        (
            "derate_fraction = 0.75",
            "derate_fraction = 0.0",
            "diagnosis.derate_fraction",
        ),
        (
            "limit_v = 17.5",
            "limit_v = 40.0",
            "diagnosis.low_supply.limit_v",
        ),
        (
            "back_emf_tolerance = 0.3",
            "back_emf_tolerance = 0.95",
            "diagnosis.current_plausibility.back_emf_tolerance",
        ),
        (
            "max_vehicle_speed_mps = 70.0",
            "max_vehicle_speed_mps = 0.0",
            "diagnosis.speed_sensor_range.max_vehicle_speed_mps",
        ),
        (
            "reaction = \"neutral\"\nratio_tolerance",
            "reaction = \"reboot\"\nratio_tolerance",
            "diagnosis.gear_not_held.reaction",
        ),
    ];
    for (from, to, expected_key) in cases {
        let text = replace_once(DEFAULT_CTRL_TOML, from, to);
        assert_eq!(
            error_key(&text),
            expected_key,
            "replacing {from:?} by {to:?}"
        );
        let message = CtrlConfig::from_toml_str(&text)
            .expect_err("error")
            .to_string();
        assert!(message.starts_with(expected_key), "{message}");
    }
}

/// The controller's gains at each rate are `tuning::design` for that rate, and the design
/// gives the numbers `ctrl.toml`'s comments state (its rate table: clutch; the 1 kHz
/// current loops of all three actuators).
#[test]
fn gains_follow_the_stated_tuning_rules_at_every_rate() {
    let config = CtrlConfig::default_embedded().expect("embedded config loads");
    assert_eq!(config.pid.tuning, DEFAULT_TUNING);
    let motors = config.actuators.motors();
    for rate in [1000.0, 500.0, 100.0, 80.0] {
        let period = 1.0 / rate;
        let pid = CascadedPid::for_period(&config, period).expect("pid");
        for (index, (name, motor)) in ipc_types::ACTUATOR_NAMES.iter().zip(&motors).enumerate() {
            let cascade = pid.actuator(index).expect("actuator");
            let designed = design(motor, &DEFAULT_TUNING, period);
            assert_eq!(cascade.design(), &designed, "{rate} Hz pid.{name}");
            // The loops run what was designed.
            assert_eq!(*cascade.position_loop().gains(), designed.gains.position);
            assert_eq!(*cascade.speed_loop().gains(), designed.gains.speed);
            match designed.gains.current {
                CurrentControl::Loop(gains) => {
                    assert_eq!(cascade.current_loop().map(|l| *l.gains()), Some(gains));
                }
                CurrentControl::VoltageFeedforward => assert!(cascade.current_loop().is_none()),
            }
        }
    }
    let close = |a: f64, b: f64| (a - b).abs() <= 1.0e-4 * b.abs();
    // rate, current loop closed, w_s, clutch position kp, speed kp, speed ki (ctrl.toml).
    let table = [
        (1000.0, true, 150.0, 125000.0, 0.19635, 7.3631),
        (500.0, false, 150.0, 125000.0, 0.22990, 8.6212),
        (100.0, false, 62.832, 52360.0, 0.16618, 2.6104),
        (80.0, false, 50.265, 41888.0, 0.15358, 1.9299),
    ];
    for (rate, closed, w_s, pos_kp, speed_kp, speed_ki) in table {
        let d = design(&config.actuators.clutch, &DEFAULT_TUNING, 1.0 / rate);
        assert_eq!(d.current_loop_closed(), closed, "{rate} Hz");
        assert!(close(d.speed_bandwidth_rad_s, w_s), "{rate} Hz: {d:?}");
        assert!(close(d.gains.position.kp, pos_kp), "{rate} Hz: {d:?}");
        assert!(close(d.gains.speed.kp, speed_kp), "{rate} Hz: {d:?}");
        assert!(close(d.gains.speed.ki, speed_ki), "{rate} Hz: {d:?}");
        assert_eq!(d.gains.position.ki, 0.0);
        assert_eq!(d.gains.speed.kd, 0.0);
    }
    // The 1 kHz current loops: kp = L * 600, ki = R * 600 (0.216 / 216, 2.16 / 2160,
    // 0.864 / 864).
    for (motor, (kp, ki)) in motors
        .iter()
        .zip([(0.216, 216.0), (2.16, 2160.0), (0.864, 864.0)])
    {
        let d = design(motor, &DEFAULT_TUNING, 1.0e-3);
        let CurrentControl::Loop(current) = d.gains.current else {
            panic!("1 kHz closes the current loop: {d:?}");
        };
        assert!(close(current.kp, kp) && close(current.ki, ki), "{d:?}");
    }
}

/// A PID built before it knows its rate (as the controller process builds it) re-designs
/// on the first update for the period that update brings, and then commands exactly what a
/// PID built for that period does.
#[test]
fn the_pid_designs_for_the_period_it_is_stepped_with() {
    use ctrl_rt::{ControlInput, Controller};
    let config = CtrlConfig::default_embedded().expect("embedded config loads");
    let mut sensors = ipc_types::Sensors {
        position_m: [0.010, 0.0, 0.0098],
        motor_current_a: [15.7, 0.0, 0.0],
        ..Default::default()
    };
    for period in [1.0e-3, 2.0e-3, 1.0e-2, 1.25e-2] {
        let mut late = CascadedPid::new(&config).expect("pid");
        let mut early = CascadedPid::for_period(&config, period).expect("pid");
        for k in 0..50 {
            sensors.position_m[0] = 0.010 - 1.0e-4 * k as f64;
            let input = ControlInput {
                sensors: &sensors,
                reference_m: [0.0, 0.009, 0.0],
                target_gear: 2,
                dt_s: period,
            };
            assert_eq!(
                late.update(&input),
                early.update(&input),
                "{period} s step {k}"
            );
        }
        for index in 0..3 {
            let cascade = late.actuator(index).expect("actuator");
            assert_eq!(cascade.design().period_s, period);
        }
    }
}

#[test]
fn explicit_gains_override_the_design_at_every_rate() {
    let text = replace_once(
        DEFAULT_CTRL_TOML,
        "[pid.select]
",
        "[pid.select.speed]
kp = 0.03
ki = 1.1

[pid.select.current]
kp = 2.16
ki = 2160.0

[pid.select]
",
    );
    let config = CtrlConfig::from_toml_str(&text).expect("overrides load");
    for period in [1.0e-3, 1.0e-2] {
        let pid = CascadedPid::for_period(&config, period).expect("pid");
        let select = pid.actuator(ipc_types::SELECT).expect("select");
        let speed = *select.speed_loop().gains();
        assert_eq!((speed.kp, speed.ki, speed.kd), (0.03, 1.1, 0.0));
        // An explicit current loop is closed whatever the rate.
        let current = select.current_loop().map(|l| *l.gains()).expect("closed");
        assert_eq!((current.kp, current.ki), (2.16, 2160.0));
        // The position loop is still designed (behind a closed current loop).
        let designed = ctrl_rt::pid::tuning::design_with_current_loop(
            &config.actuators.select,
            &DEFAULT_TUNING,
            period,
        );
        assert_eq!(*select.position_loop().gains(), designed.gains.position);
        // The other actuators are designed as usual.
        let clutch = pid.actuator(ipc_types::CLUTCH).expect("clutch");
        assert_eq!(
            clutch.design(),
            &design(&config.actuators.clutch, &DEFAULT_TUNING, period)
        );
    }
}

fn error_message(toml_text: &str) -> String {
    CtrlConfig::from_toml_str(toml_text)
        .expect_err("expected an error")
        .to_string()
}

#[test]
fn duplicate_keys_are_named() {
    // A key set twice in a table.
    let text = replace_once(
        DEFAULT_CTRL_TOML,
        "shift_log_capacity = 1024\n",
        "shift_log_capacity = 1024\nshift_log_capacity = 2048\n",
    );
    assert_eq!(error_key(&text), "sequencer.shift_log_capacity");
    let message = error_message(&text);
    assert_eq!(message, "sequencer.shift_log_capacity: duplicate key");
    // A key set twice in the third entry of an array of tables.
    let text = replace_once(
        DEFAULT_CTRL_TOML,
        "select_m = 0.018\n",
        "select_m = 0.018\nselect_m = 0.019\n",
    );
    assert_eq!(error_key(&text), "lookup.gears[2].select_m");
    // A table defined twice.
    let text = format!("{DEFAULT_CTRL_TOML}\n[sequencer.timeout]\nselect_s = 1.0\n");
    assert_eq!(error_key(&text), "sequencer.timeout");
    assert!(error_message(&text).contains("duplicate"));
}

#[test]
fn negative_value_for_an_unsigned_key_names_the_key_and_the_problem() {
    let text = replace_once(
        DEFAULT_CTRL_TOML,
        "shift_log_capacity = 1024",
        "shift_log_capacity = -1",
    );
    assert_eq!(error_key(&text), "sequencer.shift_log_capacity");
    assert_eq!(
        error_message(&text),
        "sequencer.shift_log_capacity: must be a whole number >= 0, got -1"
    );
}

#[test]
fn huge_shift_log_capacity_is_refused_before_allocating() {
    for huge in ["100000000000000", "18446744073709551615", "100001"] {
        let text = replace_once(
            DEFAULT_CTRL_TOML,
            "shift_log_capacity = 1024",
            &format!("shift_log_capacity = {huge}"),
        );
        assert_eq!(error_key(&text), "sequencer.shift_log_capacity", "{huge}");
        let message = error_message(&text);
        assert_eq!(
            message,
            format!(
                "sequencer.shift_log_capacity: must be in [1, 100000] (records allocated at \
                 start-up), got {huge}"
            )
        );
    }
    // Not a whole number at all (TOML reads 1e14 as a float).
    let text = replace_once(
        DEFAULT_CTRL_TOML,
        "shift_log_capacity = 1024",
        "shift_log_capacity = 1e14",
    );
    assert_eq!(error_key(&text), "sequencer.shift_log_capacity");
    // The bound itself is accepted.
    let text = replace_once(
        DEFAULT_CTRL_TOML,
        "shift_log_capacity = 1024",
        &format!(
            "shift_log_capacity = {}",
            ctrl_rt::config::MAX_SHIFT_LOG_CAPACITY
        ),
    );
    CtrlConfig::from_toml_str(&text).expect("maximum capacity accepted");
}
