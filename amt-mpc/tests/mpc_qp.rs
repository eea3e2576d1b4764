//! The MPC's QP: unconstrained solution against a Cholesky solve, constraint satisfaction
//! of returned plans, and agreement of the fast backend with Clarabel (condensed and sparse).

// Index loops mirror the matrix math being checked.
#![allow(clippy::needless_range_loop)]

mod mpc_common;

use amt_mpc::model::idx;
use amt_mpc::{
    Backend, CondensedQp, ControlModel, Deadline, Discretization, FastCondensed, FastRiccati,
    Formulation, HorizonLayout, InputVec, ModeRollout, MpcConfig, QpConstants, QpProblem, QpSolver,
    StepData, SynchronizerLaw, build_solver, step_data,
};
use ipc_types::Sensors;
use mpc_common::calibration;
use nalgebra::{DMatrix, DVector};

struct Rng(u64);
impl Rng {
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        lo + (hi - lo) * ((z >> 11) as f64 / (1u64 << 53) as f64)
    }
    fn pick<T: Copy>(&mut self, v: &[T]) -> T {
        v[(self.uniform(0.0, v.len() as f64) as usize).min(v.len() - 1)]
    }
}

/// A random measurement and reference; every fourth one synchronizing with the clutch
/// closed and slipping, so clutch and shift are coupled.
fn random_input(m: &ControlModel, rng: &mut Rng, k: usize) -> (Sensors, [f64; 3], i32) {
    let coupled = k.is_multiple_of(4);
    let x_sh = if coupled {
        rng.pick(&[-4.5e-3, 4.5e-3])
    } else {
        rng.uniform(-9.8e-3, 9.8e-3)
    };
    let engaged = if x_sh.abs() >= 6.12e-3 {
        if x_sh > 0.0 { 1 } else { 2 }
    } else {
        0
    };
    let target = rng.pick(&[1, 2, 3, 4, 5]);
    let w_os = rng.uniform(10.0, 150.0);
    // Input-shaft slip within +-55 rad/s: what the plant's single 6.5 deg cone (30.9 mm of
    // torque per N, a third of the 85 mm the old 4.44 deg / 0.3 cone had, with its
    // +-150 rad/s) removes within a horizon often enough that the blocking model switches.
    let w_ics = m.gear_ratio(target) * w_os + rng.uniform(-55.0, 55.0);
    let sensors = Sensors {
        position_m: [
            if coupled {
                rng.uniform(1e-3, 10e-3)
            } else {
                rng.uniform(0.0, 10e-3)
            },
            rng.uniform(0.0, 18e-3),
            x_sh,
        ],
        motor_speed_rad_s: [
            rng.uniform(-240.0, 240.0),
            rng.uniform(-240.0, 240.0),
            rng.uniform(-240.0, 240.0),
        ],
        engine_speed_rad_s: w_ics + rng.pick(&[-80.0, 80.0]),
        input_shaft_speed_rad_s: w_ics,
        output_shaft_speed_rad_s: w_os,
        vehicle_speed_mps: w_os / 4.06 * 0.3,
        engaged_gear: engaged,
        ..Sensors::default()
    };
    let reference = [
        rng.pick(&[0.0, 10e-3]),
        rng.pick(&[0.0, 9e-3, 18e-3]),
        // Every other problem shifts in on the sleeve's side (towards its ring).
        if k.is_multiple_of(2) {
            9.8e-3 * x_sh.signum()
        } else {
            rng.pick(&[-9.8e-3, 0.0, 9.8e-3])
        },
    ];
    (sensors, reference, target)
}

struct Bench {
    cfg: MpcConfig,
    model: ControlModel,
    layout: HorizonLayout,
    constants: QpConstants,
    qp: CondensedQp,
}

impl Bench {
    fn new(cfg: MpcConfig) -> Self {
        let layout = HorizonLayout::new(&cfg.mpc);
        let calibration = calibration();
        Self {
            model: ControlModel::new(&cfg.model, &calibration),
            constants: QpConstants::new(&cfg, &calibration),
            qp: CondensedQp::new(&layout),
            layout,
            cfg,
        }
    }
    fn step(&mut self, s: &Sensors, r: [f64; 3], g: i32) -> StepData {
        let st = step_data(
            &self.model,
            self.cfg.mpc.discretization,
            s,
            r,
            g,
            1e-3,
            InputVec::from([3.0, -1.0, 2.0]),
            &ModeRollout {
                horizon_steps: self.layout.steps,
                // The hybrid prediction's modes along a plan pushing the shift actuator on.
                guess_v: &[[3.0, -1.0, 6.0 * r[2].signum()]],
                synchronized: false,
            },
        );
        self.qp.build(&self.layout, &self.constants, &st);
        st
    }
    fn solver(&self, backend: Backend, formulation: Formulation) -> Box<dyn QpSolver> {
        let mut c = self.cfg.clone();
        c.mpc.backend = backend;
        c.mpc.formulation = formulation;
        build_solver(&c, &self.layout, &self.constants, &self.model).expect("solver")
    }
    fn solve(&self, solver: &mut dyn QpSolver, st: &StepData) -> Vec<f64> {
        let p = QpProblem {
            layout: &self.layout,
            constants: &self.constants,
            step: st,
            condensed: &self.qp,
        };
        let rep = solver.solve(
            &p,
            &Deadline {
                clock: &amt_core::ManualClock::default(),
                at_ns: None,
            },
        );
        assert!(
            rep.status.is_solved(),
            "{} did not solve: {rep:?}",
            solver.name()
        );
        solver.solution().to_vec()
    }
}

fn config(
    law: SynchronizerLaw,
    n: usize,
    blocks: Vec<usize>,
    disc: Discretization,
    rate: f64,
) -> MpcConfig {
    let mut c = MpcConfig::default_embedded().expect("default");
    c.model.synchronizer.law = law;
    c.mpc.horizon_steps = n;
    c.mpc.move_blocks = blocks;
    c.mpc.discretization = disc;
    c.mpc.input_rate_weight_per_v2 = [rate; 3];
    // Tight tolerances so that differences are the backends', not the stopping rules'.
    c.mpc.solver.tolerance = 1e-10;
    c
}

/// Simulates the discrete model under a plan and checks eq. 12-17 on it.
fn assert_plan_feasible(b: &Bench, st: &StepData, z: &[f64]) {
    let c = &b.constants;
    let nb = b.layout.blocks();
    let mut x = st.x0;
    for j in 0..b.layout.steps {
        let blk = b.layout.block_of_step[j];
        let u = InputVec::from([0, 1, 2].map(|a| c.supply_v * z[a * nb + blk]));
        for a in 0..3 {
            assert!(
                u[a].abs() <= c.supply_v * (1.0 + 1e-9),
                "voltage {a} at {j}: {}",
                u[a]
            );
            let w = x[idx::SPEED[a]];
            let torque =
                c.torque_constant[a] * (u[a] - c.torque_constant[a] * w) / c.resistance_ohm[a];
            assert!(
                torque.abs() <= c.torque_limit_n_m[a] * (1.0 + 1e-6) + 1e-9,
                "torque {a} at {j}: {torque}"
            );
        }
        let m = st.stage(j);
        x = m.ad * x + m.bd * u + m.ed;
        for a in 0..3 {
            let bound = c.speed_limit_rad_s[a].max(st.x0[idx::SPEED[a]].abs());
            let w = x[idx::SPEED[a]];
            assert!(
                w.abs() <= bound * (1.0 + 1e-6),
                "speed {a} at {}: {w} > {bound}",
                j + 1
            );
        }
    }
}

#[test]
fn unconstrained_plan_matches_cholesky_solve() {
    let mut b = Bench::new(config(
        SynchronizerLaw::Blocking,
        20,
        vec![],
        Discretization::Euler,
        0.0,
    ));
    // Small moves from rest: no constraint is active.
    let sensors = Sensors {
        position_m: [5e-3, 4e-3, 0.0],
        ..Sensors::default()
    };
    let st = b.step(&sensors, [5.02e-3, 4.03e-3, 0.02e-3], 0);
    let n = b.qp.n;
    let h = DMatrix::from_column_slice(n, n, &b.qp.h);
    let f = DVector::from_column_slice(&b.qp.f);
    let z_ref = h.cholesky().expect("H positive definite").solve(&(-f));
    let g = DMatrix::from_row_slice(b.qp.m, n, &b.qp.g) * &z_ref;
    for r in 0..b.qp.m {
        assert!(
            g[r] > b.qp.row_lo[r] + 1e-3 && g[r] < b.qp.row_hi[r] - 1e-3,
            "row {r} active: premise broken"
        );
    }
    assert!(z_ref.amax() < 0.99, "voltage bound active: premise broken");
    for (backend, form) in [
        (Backend::Fast, Formulation::Condensed),
        (Backend::Clarabel, Formulation::Condensed),
        (Backend::Clarabel, Formulation::Sparse),
    ] {
        let mut s = b.solver(backend, form);
        let z = b.solve(s.as_mut(), &st);
        for i in 0..n {
            assert!(
                (z[i] - z_ref[i]).abs() <= 1e-6,
                "{}: z[{i}] {} vs {}",
                s.name(),
                z[i],
                z_ref[i]
            );
        }
    }
}

/// The Riccati floor (one LQR pass per group, no constraints) is the unconstrained optimum:
/// it matches a Cholesky solve of the condensed Hessian on random steps, coupled or not
/// (paper law), time-invariant or switching model along the horizon (blocking law), for the
/// split and the joint grouping.
#[test]
fn riccati_unconstrained_floor_matches_cholesky_solve() {
    for (split, law) in [
        (true, SynchronizerLaw::Paper),
        (false, SynchronizerLaw::Paper),
        (true, SynchronizerLaw::Blocking),
        (false, SynchronizerLaw::Blocking),
    ] {
        let mut cfg = config(law, 20, vec![], Discretization::Euler, 0.0);
        cfg.mpc.solver.fast_split_groups = split;
        let mut b = Bench::new(cfg);
        let mut riccati =
            FastRiccati::new(&b.layout, &b.constants, &b.cfg.mpc.solver).expect("riccati path");
        let mut rng = Rng(11);
        let (mut coupled_seen, mut switching_seen) = (false, false);
        for k in 0..40 {
            let (s, r, g) = random_input(&b.model, &mut rng, k);
            let st = b.step(&s, r, g);
            let n = b.qp.n;
            let h = DMatrix::from_column_slice(n, n, &b.qp.h);
            let f = DVector::from_column_slice(&b.qp.f);
            let z_ref = h.cholesky().expect("H positive definite").solve(&(-f));
            let p = QpProblem {
                layout: &b.layout,
                constants: &b.constants,
                step: &st,
                condensed: &b.qp,
            };
            let z = riccati.solve_unconstrained(&p).to_vec();
            coupled_seen |= st.model.ad[(idx::W_SH, idx::W_ICS)] != 0.0;
            switching_seen |= st.time_varying();
            let scale = 1.0 + z_ref.amax();
            for i in 0..n {
                assert!(
                    (z[i] - z_ref[i]).abs() <= 1e-8 * scale,
                    "split {split}, problem {k}: z[{i}] {} vs {}",
                    z[i],
                    z_ref[i]
                );
            }
        }
        match law {
            SynchronizerLaw::Paper => assert!(coupled_seen, "no coupled step drawn"),
            SynchronizerLaw::Blocking => assert!(switching_seen, "no switching horizon drawn"),
        }
    }
}

/// Agreement of the applied (first) input, scaled by the supply: 1e-4, i.e. 2.4 mV.
const FIRST_TOL: f64 = 1e-4;
/// Agreement of the whole plan in the Hessian norm, relative to sqrt(1 + |cost|).
const HNORM_TOL: f64 = 1e-3;

fn agreement(cfg: MpcConfig, problems: usize, seed: u64) {
    let mut b = Bench::new(cfg);
    let mut fast = FastCondensed::new(&b.layout, &b.cfg.mpc.solver);
    // The Riccati path exists for unblocked horizons without a rate weight.
    let mut riccati = FastRiccati::new(&b.layout, &b.constants, &b.cfg.mpc.solver);
    let mut cc = b.solver(Backend::Clarabel, Formulation::Condensed);
    let mut cs = b.solver(Backend::Clarabel, Formulation::Sparse);
    let mut rng = Rng(seed);
    let mut split_counts = [0usize; 4];
    let mut switching = 0usize;
    let mut worst_first: f64 = 0.0;
    let mut worst_riccati: f64 = 0.0;
    for k in 0..problems {
        let (s, r, g) = random_input(&b.model, &mut rng, k);
        let st = b.step(&s, r, g);
        switching += usize::from(st.time_varying());
        let zf = b.solve(&mut fast, &st);
        split_counts[fast.last_blocks()] += 1;
        let zc = b.solve(cc.as_mut(), &st);
        let zs = b.solve(cs.as_mut(), &st);
        if let Some(r) = riccati.as_mut() {
            let zr = b.solve(r, &st);
            let nb = b.layout.blocks();
            for a in 0..3 {
                let i = a * nb;
                assert!(
                    (zr[i] - zc[i]).abs() <= FIRST_TOL,
                    "problem {k}: riccati u0[{a}] {} vs clarabel {}",
                    zr[i],
                    zc[i]
                );
            }
            let jr = b.qp.objective(&zr);
            let jc = b.qp.objective(&zc);
            assert!(
                (jr - jc).abs() <= 1e-6 * (1.0 + jc.abs()),
                "problem {k}: objective riccati {jr} vs clarabel {jc}"
            );
            assert_plan_feasible(&b, &st, &zr);
            worst_riccati = worst_riccati.max(
                (0..3)
                    .map(|a| (zr[a * nb] - zc[a * nb]).abs())
                    .fold(0.0, f64::max),
            );
        }
        let (jf, jc) = (b.qp.objective(&zf), b.qp.objective(&zc));
        if std::env::var("MPC_DEBUG").is_ok() {
            eprintln!(
                "{k}: fast {jf:.9} cond {jc:.9} sparse {:.9}",
                b.qp.objective(&zs)
            );
        }
        assert!(
            (jf - jc).abs() <= 1e-6 * (1.0 + jc.abs()),
            "problem {k}: objective fast {jf} vs clarabel {jc}"
        );
        // The first input of each actuator is the one applied: it must agree closely. Late
        // inputs barely move the cost (only the small input weight curves it there), so the
        // whole plan is compared in the Hessian norm, the metric the solvers converge in.
        let nb = b.layout.blocks();
        for a in 0..3 {
            let i = a * nb;
            assert!(
                (zf[i] - zc[i]).abs() <= FIRST_TOL,
                "problem {k}: fast u0[{a}] {} vs clarabel {}",
                zf[i],
                zc[i]
            );
            assert!(
                (zs[i] - zc[i]).abs() <= FIRST_TOL,
                "problem {k}: sparse u0[{a}] {} vs condensed {}",
                zs[i],
                zc[i]
            );
        }
        let hnorm = |x: &[f64], y: &[f64]| {
            let d: Vec<f64> = x.iter().zip(y).map(|(p, q)| p - q).collect();
            let n = d.len();
            let mut acc = 0.0;
            for c in 0..n {
                for r in 0..n {
                    acc += d[r] * b.qp.h[c * n + r] * d[c];
                }
            }
            acc.sqrt()
        };
        assert!(
            hnorm(&zf, &zc) <= HNORM_TOL * (1.0 + jc.abs()).sqrt(),
            "problem {k}: fast vs clarabel H-norm {}",
            hnorm(&zf, &zc)
        );
        assert!(
            hnorm(&zs, &zc) <= HNORM_TOL * (1.0 + jc.abs()).sqrt(),
            "problem {k}: sparse vs condensed H-norm {}",
            hnorm(&zs, &zc)
        );
        worst_first = worst_first.max(
            (0..3)
                .map(|a| (zf[a * nb] - zc[a * nb]).abs())
                .fold(0.0, f64::max),
        );
        assert_plan_feasible(&b, &st, &zf);
        assert_plan_feasible(&b, &st, &zc);
    }
    eprintln!(
        "worst first-input difference: dense {:.2e} V, riccati {:.2e} V",
        worst_first * 24.0,
        worst_riccati * 24.0
    );
    assert_eq!(
        riccati.is_some(),
        b.cfg.mpc.move_blocks.is_empty() && b.cfg.mpc.input_rate_weight_per_v2 == [0.0; 3]
    );
    eprintln!("{switching} of {problems} horizons switch model; groups seen {split_counts:?}");
    match b.cfg.model.synchronizer.law {
        // Both the split (3 groups) and the coupled (2 groups) paths were exercised.
        SynchronizerLaw::Paper => assert!(
            split_counts[3] > 0 && split_counts[2] > 0,
            "groups seen: {split_counts:?}"
        ),
        // The blocked sleeve decouples the shift actuator from the shafts; what is
        // exercised here is the model switching along the horizon.
        SynchronizerLaw::Blocking => assert!(
            split_counts[3] > 0 && switching * 5 >= problems,
            "{switching} of {problems} horizons switch; groups seen: {split_counts:?}"
        ),
    }
}

#[test]
fn fast_backend_matches_clarabel_euler_n20() {
    agreement(
        config(
            SynchronizerLaw::Paper,
            20,
            vec![],
            Discretization::Euler,
            0.0,
        ),
        60,
        1,
    );
}

#[test]
fn fast_backend_matches_clarabel_exact_with_rate_weight_n10() {
    agreement(
        config(
            SynchronizerLaw::Blocking,
            10,
            vec![],
            Discretization::Exact,
            1e-3,
        ),
        40,
        2,
    );
}

#[test]
fn fast_backend_matches_clarabel_with_move_blocking() {
    agreement(
        config(
            SynchronizerLaw::Blocking,
            20,
            vec![1, 1, 2, 4, 4, 8],
            Discretization::Euler,
            1e-4,
        ),
        40,
        3,
    );
}

#[test]
fn riccati_path_matches_clarabel_exact_n30() {
    agreement(
        config(
            SynchronizerLaw::Blocking,
            30,
            vec![],
            Discretization::Exact,
            0.0,
        ),
        40,
        4,
    );
}

#[test]
fn riccati_path_matches_clarabel_on_the_paper_law_exact_n20() {
    agreement(
        config(
            SynchronizerLaw::Paper,
            20,
            vec![],
            Discretization::Exact,
            0.0,
        ),
        40,
        5,
    );
}
