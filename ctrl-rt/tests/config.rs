//! Configuration loading: the embedded default, errors that name the key, and the default
//! gains following the stated tuning rules.

use amt_core::config::ConfigError;
use ctrl_rt::config::{CtrlConfig, DEFAULT_CTRL_TOML};
use ctrl_rt::pid::tuning::{DEFAULT_TUNING, design};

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
        "[pid.shift.speed]\n",
        "[pid.shift.speed]\nkq = 1.0\n",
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
        ("ki = 1.10447", "ki = -1.0", "pid.select.speed.ki"),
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
        ("kp = 0.216", "kp = \"fast\"", "pid.clutch.current.kp"),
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

#[test]
fn default_gains_follow_the_stated_tuning_rules() {
    let config = CtrlConfig::default_embedded().expect("embedded config loads");
    let motors = config.actuators.motors();
    for ((name, actuator), motor) in ipc_types::ACTUATOR_NAMES
        .iter()
        .zip(config.pid.actuators())
        .zip(&motors)
    {
        let designed = design(motor, &DEFAULT_TUNING);
        for (loop_name, configured, derived) in [
            ("position", actuator.position, designed.position),
            ("speed", actuator.speed, designed.speed),
            ("current", actuator.current, designed.current),
        ] {
            let close = |a: f64, b: f64| (a - b).abs() <= 1.0e-4 * b.abs().max(1.0e-12);
            assert!(
                close(configured.kp, derived.kp) && close(configured.ki, derived.ki),
                "pid.{name}.{loop_name}: config {configured:?}, rule {derived:?}"
            );
            assert_eq!(configured.kd, derived.kd);
        }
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
