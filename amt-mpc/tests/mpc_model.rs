//! The control-oriented model: analytic Jacobians against finite differences, the two
//! discretizations against each other and against fine integration, and the config.

// Index loops mirror the matrix math being checked.
#![allow(clippy::needless_range_loop)]

mod mpc_common;

use amt_core::config::{ConfigError, Document};
use amt_mpc::model::{ControlModel, InputVec, StateVec, idx};
use amt_mpc::{DEFAULT_MPC_TOML, Discretization, MpcConfig, discretize};
use mpc_common::calibration;

fn model() -> ControlModel {
    ControlModel::new(
        &MpcConfig::default_embedded().expect("default").model,
        &calibration(),
    )
}

/// The model under each synchronizer law (the default blocking law first).
fn models() -> Vec<ControlModel> {
    let mut paper = MpcConfig::default_embedded().expect("default").model;
    paper.synchronizer.law = amt_mpc::SynchronizerLaw::Paper;
    vec![model(), ControlModel::new(&paper, &calibration())]
}

/// Operating points covering the model's modes: synchronizing in neutral with a slipping
/// clutch (blocked at the ring under the blocking law), gear engaged, clutch open, locked
/// clutch, and a synchronized sleeve at the ring (indexing under the blocking law).
fn cases(m: &ControlModel) -> Vec<(StateVec, f64, i32, i32)> {
    let mut sync = StateVec::from([30.0, 2e-3, -40.0, 5e-3, 120.0, -4.5e-3, 300.0, 100.0]);
    sync[idx::W_ICS] = m.gear_ratio(2) * 100.0 + 80.0;
    let engaged = StateVec::from([-50.0, 6e-3, 10.0, 9e-3, 5.0, 9.8e-3, 325.0, 100.0]);
    let open = StateVec::from([-80.0, -1e-4, 0.0, 0.0, -60.0, 1e-3, 200.0, 90.0]);
    let mut indexing = sync;
    indexing[idx::W_ICS] = m.gear_ratio(2) * 100.0 + 0.3;
    vec![
        (sync, sync[idx::W_ICS] + 150.0, 0, 2),
        (engaged, 325.0 - 60.0, 1, 1),
        (open, 250.0, 0, 2),
        (engaged, 325.0 + 0.5, 1, 1),
        (indexing, 0.0, 0, 2),
    ]
}

#[test]
fn analytic_jacobians_match_central_differences() {
    for m in models() {
        for (x, w_c, engaged, target) in cases(&m) {
            let op = m.operating_point(&x, w_c, engaged, target);
            let d = m.exogenous(&x, 8.0);
            let u = InputVec::from([7.0, -3.0, 12.0]);
            let jac = m.jacobians(&op, &x);
            for j in 0..8 {
                // Positions are mm-scale, speeds hundreds of rad/s.
                let h = if matches!(j, 1 | 3 | 5) { 1e-8 } else { 1e-5 };
                let (mut xp, mut xm) = (x, x);
                xp[j] += h;
                xm[j] -= h;
                let fd =
                    (m.derivative(&op, &xp, &u, &d) - m.derivative(&op, &xm, &u, &d)) / (2.0 * h);
                for i in 0..8 {
                    let a = jac.a[(i, j)];
                    let tol = 1e-6 * (1.0 + a.abs().max(fd[i].abs()));
                    assert!(
                        (a - fd[i]).abs() <= tol,
                        "A[{i},{j}] = {a}, fd {} at {op:?}",
                        fd[i]
                    );
                }
            }
            for j in 0..3 {
                let (mut up, mut um) = (u, u);
                up[j] += 1e-3;
                um[j] -= 1e-3;
                let fd = (m.derivative(&op, &x, &up, &d) - m.derivative(&op, &x, &um, &d)) / 2e-3;
                let (mut dp, mut dm) = (d, d);
                dp[j] += 1e-3;
                dm[j] -= 1e-3;
                let fd2 = (m.derivative(&op, &x, &u, &dp) - m.derivative(&op, &x, &u, &dm)) / 2e-3;
                for i in 0..8 {
                    assert!((jac.b1[(i, j)] - fd[i]).abs() <= 1e-6 * (1.0 + fd[i].abs()));
                    assert!((jac.b2[(i, j)] - fd2[i]).abs() <= 1e-6 * (1.0 + fd2[i].abs()));
                }
            }
            // The pattern used for sparse storage covers every live entry.
            let pattern = ControlModel::state_pattern();
            for i in 0..8 {
                for j in 0..8 {
                    if jac.a[(i, j)] != 0.0 {
                        assert!(pattern[i][j], "A[{i},{j}] live but not in the pattern");
                    }
                }
            }
        }
    }
}

#[test]
fn motor_steady_state_speed_matches_back_emf() {
    // Select motor with no friction at 12 V settles at w = V / k_t (eq. 5 with T_L = 0).
    let m = model();
    let x = StateVec::from([0.0, 0.0, 12.0 / 0.076394, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let op = m.operating_point(&x, 0.0, 0, 0);
    let dx = m.derivative(
        &op,
        &x,
        &InputVec::from([0.0, 12.0, 0.0]),
        &Default::default(),
    );
    assert!(
        dx[idx::W_SEL].abs() < 1e-9,
        "select motor not at rest: {}",
        dx[idx::W_SEL]
    );
    // Clutch held by the holding voltage: zero acceleration. Normally closed (the default),
    // R / k * k_mech * the calibrated load polynomial: 0.68 N engaged, -149.2 N at 5 mm
    // (within 2 N of the plant's 0 and -151.0 N);
    // normally open, the clamp force plus the release spring, 4000 N + 1.5e4 N/m * 10 mm.
    let mut open = MpcConfig::default_embedded().expect("default").model;
    open.clutch.concept = amt_core::ClutchConcept::NormallyOpen;
    let no = ControlModel::new(&open, &calibration());
    let volts_per_n = 0.36 / 0.076394 * 3e-4;
    for (model, x_cl, load_n) in [
        (&m, 10e-3, 0.6765),
        (&m, 5e-3, -149.20656),
        (&no, 10e-3, 4000.0 + 1.5e4 * 10e-3),
    ] {
        let mut x = StateVec::zeros();
        x[idx::X_CL] = x_cl;
        let u = model.holding_voltage(&op, &x, &[x_cl, 0.0, 0.0]);
        let dx = model.derivative(&op, &x, &u, &Default::default());
        assert!(
            dx[idx::W_CL].abs() < 1e-9,
            "holding voltage does not hold: {}",
            dx[idx::W_CL]
        );
        assert!(
            (u[0] - volts_per_n * load_n).abs() < 1e-6,
            "{x_cl}: {}",
            u[0]
        );
    }
}

#[test]
fn exact_discretization_matches_fine_integration_and_euler_converges() {
    for m in models() {
        for (x, w_c, engaged, target) in cases(&m) {
            let op = m.operating_point(&x, w_c, engaged, target);
            let d = m.exogenous(&x, 8.0);
            let jac = m.jacobians(&op, &x);
            let e = m.derivative(&op, &x, &InputVec::zeros(), &d) - jac.a * x;
            let u = InputVec::from([5.0, -2.0, 8.0]);
            let dt = 1e-3;
            // Reference: RK4 on the affine linear model with 1000 sub-steps.
            let lin = |z: &StateVec| jac.a * z + jac.b1 * u + e;
            let mut z = x;
            let h = dt / 1000.0;
            for _ in 0..1000 {
                let k1 = lin(&z);
                let k2 = lin(&(z + k1 * (h / 2.0)));
                let k3 = lin(&(z + k2 * (h / 2.0)));
                let k4 = lin(&(z + k3 * h));
                z += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
            }
            let zoh = discretize(Discretization::Exact, &jac, &e, dt);
            let xe = zoh.ad * x + zoh.bd * u + zoh.ed;
            for i in 0..8 {
                assert!(
                    (xe[i] - z[i]).abs() <= 1e-9 * (1.0 + z[i].abs()),
                    "exact state {i}: {} vs {}",
                    xe[i],
                    z[i]
                );
            }
            // Euler error falls linearly with the step.
            let err = |dt: f64| {
                let eu = discretize(Discretization::Euler, &jac, &e, dt);
                let ex = discretize(Discretization::Exact, &jac, &e, dt);
                let a = eu.ad * x + eu.bd * u + eu.ed;
                let b = ex.ad * x + ex.bd * u + ex.ed;
                (a - b).norm()
            };
            let (e1, e2) = (err(1e-4), err(0.5e-4));
            assert!(
                e2 < 0.3 * e1,
                "Euler error not second order per step: {e1} -> {e2}"
            );
        }
    }
}

#[test]
fn default_config_parses_and_bad_values_name_their_key() {
    let cfg = MpcConfig::default_embedded().expect("default parses");
    assert_eq!(cfg.mpc.horizon_steps, 20);
    let bad = DEFAULT_MPC_TOML.replace("clamp_force_n = 4000.0", "clamp_force_n = -1.0");
    let err = MpcConfig::from_toml_str(&bad).expect_err("negative clamp force rejected");
    assert_eq!(
        err.to_string(),
        "model.clutch.clamp_force_n: must be > 0, got -1"
    );
    let bad = DEFAULT_MPC_TOML.replace("horizon_steps = 20", "horizon_steps = 20\nhorizon = 3");
    match MpcConfig::from_toml_str(&bad) {
        Err(e @ ConfigError::Parse { .. }) => assert!(e.to_string().contains("horizon"), "{e}"),
        other => panic!("unknown key accepted: {other:?}"),
    }
    let bad = DEFAULT_MPC_TOML.replace("move_blocks = []", "move_blocks = [5, 5]");
    let err = MpcConfig::from_toml_str(&bad).expect_err("blocks must sum to N");
    assert!(err.to_string().starts_with("mpc.move_blocks"), "{err}");
    let bad = DEFAULT_MPC_TOML.replace(
        "input_weight_per_v2 = [1.0e-4,",
        "input_weight_per_v2 = [0.0,",
    );
    let err = MpcConfig::from_toml_str(&bad).expect_err("zero input weight rejected");
    assert!(err.to_string().contains("strictly convex"), "{err}");
}

/// The model's inputs are commands of the nominal supply (the plant's H-bridges switch
/// the supply they have): with the measured supply at half the nominal, the same command
/// accelerates a motor half as much, the B matrix is halved, and the holding command
/// doubles; an unbelievable reading (not a number, zero, three times nominal) keeps the
/// nominal gain.
#[test]
fn the_input_gain_follows_the_measured_supply() {
    let mut m = model();
    let x = StateVec::zeros();
    let op = m.operating_point(&x, 0.0, 0, 0);
    let u = InputVec::from([6.0, 6.0, 6.0]);
    // What the input adds to the motors' acceleration (the loads do not scale).
    let by_input = |m: &ControlModel| {
        m.derivative(&op, &x, &u, &Default::default())
            - m.derivative(&op, &x, &InputVec::zeros(), &Default::default())
    };
    let nominal = by_input(&m);
    let b_nominal = m.jacobians(&op, &x).b1;
    let mut held = StateVec::zeros();
    held[idx::X_CL] = 5e-3;
    let hold_nominal = m.holding_voltage(&op, &held, &[5e-3, 0.0, 0.0]);
    m.set_measured_supply(12.0);
    assert_eq!(m.supply_ratio(), 0.5);
    let half = by_input(&m);
    for i in [idx::W_CL, idx::W_SEL, idx::W_SH] {
        assert!(
            (half[i] - 0.5 * nominal[i]).abs() < 1e-9 * nominal[i].abs(),
            "{i}"
        );
    }
    assert!((m.jacobians(&op, &x).b1 - b_nominal * 0.5).norm() < 1e-9 * b_nominal.norm());
    let hold = m.holding_voltage(&op, &held, &[5e-3, 0.0, 0.0]);
    assert!((hold[0] - 2.0 * hold_nominal[0]).abs() < 1e-9);
    for bad in [f64::NAN, 0.0, 72.0] {
        m.set_measured_supply(bad);
        assert_eq!(m.supply_ratio(), 1.0, "{bad}");
    }
}
