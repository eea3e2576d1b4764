//! Parameter loading: the embedded default parses; missing, unknown and invalid keys are
//! rejected with the dotted key in the message.

use amt_core::config::{ConfigError, Document};
use plant_rt::{DEFAULT_PLANT_TOML, PlantParams};

fn key_of(err: ConfigError) -> String {
    match err {
        ConfigError::Parse { key, .. } | ConfigError::Invalid { key, .. } => key,
    }
}

#[test]
fn embedded_default_parses_and_matches_the_documented_sizing() {
    let p = PlantParams::from_toml_str(DEFAULT_PLANT_TOML).expect("default parses");
    assert_eq!(p, PlantParams::default_embedded());
    // Table 2 sizing: P_max = V^2 / (4 R) and 3000 rpm no-load at the supply voltage.
    let v = p.supply.voltage_v;
    for (m, watts) in [
        (&p.motor.clutch, 400.0),
        (&p.motor.shift, 100.0),
        (&p.motor.select, 40.0),
    ] {
        assert!((v * v / (4.0 * m.resistance_ohm) - watts).abs() < 1e-9 * watts);
        let rpm = v / m.torque_constant_n_m_per_a * 60.0 / std::f64::consts::TAU;
        assert!((rpm - 3000.0).abs() < 0.1, "{rpm}");
    }
}

#[test]
fn missing_key_is_named() {
    let text = DEFAULT_PLANT_TOML.replace("clamp_force_n = 4000.0\n", "");
    let err = PlantParams::from_toml_str(&text).unwrap_err();
    assert!(err.to_string().contains("clamp_force_n"), "{err}");
    assert_eq!(key_of(err), "clutch.clamp_force_n");
}

#[test]
fn unknown_key_is_rejected_and_named() {
    let text = DEFAULT_PLANT_TOML.replace("[clutch]\n", "[clutch]\nspring_rate = 1.0\n");
    let err = PlantParams::from_toml_str(&text).unwrap_err();
    assert_eq!(key_of(err.clone()), "clutch.spring_rate", "{err}");
}

#[test]
fn invalid_values_are_named() {
    let cases = [
        (
            "clamp_force_n = 4000.0",
            "clamp_force_n = -1.0",
            "clutch.clamp_force_n",
        ),
        (
            "mu_kinetic = 0.30",
            "mu_kinetic = 0.50",
            "clutch.mu_kinetic",
        ),
        (
            "ring_contact_m = 0.003",
            "ring_contact_m = 0.007",
            "synchronizer.dog_contact_m",
        ),
        (
            "ratios = [3.25, 1.81, 1.21, 0.86, 0.64]",
            "ratios = [3.25, 1.21, 1.81, 0.86, 0.64]",
            "gears.ratios",
        ),
        (
            "sleeve_minus_gear = [4, 5, 0]",
            "sleeve_minus_gear = [4, 4, 0]",
            "gears.sleeve_plus_gear",
        ),
        (
            "gate_positions_m = [0.0, 0.009, 0.018]",
            "gate_positions_m = [0.0, 0.002, 0.018]",
            "select.gate_positions_m",
        ),
        (
            "max_substep_s = 1.0e-4",
            "max_substep_s = 0.0",
            "integrator.max_substep_s",
        ),
        ("voltage_v = 24.0", "voltage_v = nan", "supply.voltage_v"),
    ];
    for (from, to, key) in cases {
        assert!(DEFAULT_PLANT_TOML.contains(from), "{from}");
        let err =
            PlantParams::from_toml_str(&DEFAULT_PLANT_TOML.replacen(from, to, 1)).unwrap_err();
        assert!(err.to_string().starts_with(key), "{to}: {err}");
        assert_eq!(key_of(err), key);
    }
}

#[test]
fn wrong_type_is_named() {
    let text = DEFAULT_PLANT_TOML.replace("faces = 2.0", "faces = \"two\"");
    let err = PlantParams::from_toml_str(&text).unwrap_err();
    assert!(key_of(err.clone()).starts_with("clutch"), "{err}");
}

#[test]
fn a_self_locking_cone_is_refused_and_named() {
    // A ring pressed into its cone is pushed off by N (sin alpha - mu cos alpha) once the
    // axial force is gone: it releases only while tan(alpha) > mu. The Modelica example's
    // 4.44 deg cone with mu 0.3 would stay wedged (tan = 0.078).
    let p = PlantParams::default_embedded();
    let y = &p.synchronizer;
    assert!(y.cone_angle_deg.to_radians().tan() > 1.1 * y.cone_friction);
    let set = |angle: f64, mu: f64| {
        let text = DEFAULT_PLANT_TOML
            .replacen(
                "cone_angle_deg = 6.5",
                &format!("cone_angle_deg = {angle}"),
                1,
            )
            .replacen("cone_friction = 0.1", &format!("cone_friction = {mu}"), 1);
        PlantParams::from_toml_str(&text)
    };
    let err = set(4.44, 0.3).unwrap_err();
    assert!(err.to_string().contains("self-locks"), "{err}");
    assert_eq!(key_of(err), "synchronizer.cone_angle_deg");
    // The margin: tan(alpha) must reach 1.1 mu. At mu = tan(alpha) / 1.1 the cone passes,
    // 1 % more friction and it is refused; a cone whose tan(alpha) equals mu (the
    // release force just 0) is refused too.
    let tan = 6.5_f64.to_radians().tan();
    assert!(set(6.5, 0.999 * tan / 1.1).is_ok());
    assert_eq!(
        key_of(set(6.5, 1.01 * tan / 1.1).unwrap_err()),
        "synchronizer.cone_angle_deg"
    );
    assert!(set(6.5, tan).is_err());
}

#[test]
fn the_dog_teeth_fit_their_pitch_and_the_engaged_travel() {
    let p = PlantParams::default_embedded();
    let y = &p.synchronizer;
    // 48 teeth on a 40 mm pitch radius: a 5.236 mm pitch; chamfers (5.236 - 0.2) / 2 /
    // tan 56 deg = 1.699 mm deep (plant.toml: 1.70), the flanks overlap from 7.82 mm,
    // before the 8 mm of full engagement.
    assert!((y.dog_pitch_m() - 5.236e-3).abs() < 1e-6);
    assert!((y.dog_chamfer_depth_m() - 1.6985e-3).abs() < 1e-6);
    let backlash =
        DEFAULT_PLANT_TOML.replacen("dog_backlash_m = 0.0002", "dog_backlash_m = 0.006", 1);
    assert_eq!(
        key_of(PlantParams::from_toml_str(&backlash).unwrap_err()),
        "synchronizer.dog_backlash_m"
    );
    // Fewer teeth: deeper chamfers, which no longer end before full engagement.
    let coarse = DEFAULT_PLANT_TOML.replacen("dog_teeth = 48", "dog_teeth = 20", 1);
    assert_eq!(
        key_of(PlantParams::from_toml_str(&coarse).unwrap_err()),
        "synchronizer.engaged_m"
    );
}

#[test]
fn oil_that_thickens_as_it_warms_is_refused() {
    let text = DEFAULT_PLANT_TOML.replacen(
        "oil_viscosity_100c_mm2_s = 9.5",
        "oil_viscosity_100c_mm2_s = 60.0",
        1,
    );
    assert_eq!(
        key_of(PlantParams::from_toml_str(&text).unwrap_err()),
        "drag.oil_viscosity_100c_mm2_s"
    );
}
