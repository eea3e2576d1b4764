//! Closed-loop behaviour of the MPC on its own control-oriented model (RK4 stand-in plant).

mod mpc_common;

use ctrl_rt::mpc::{Backend, Formulation};
use mpc_common::{config, controller, plant_at, run};

#[test]
fn clutch_step_of_10_mm_settles_under_constraints() {
    for backend in [Backend::Fast, Backend::Clarabel] {
        let cfg = config(backend, Formulation::Condensed);
        let mut ctrl = controller(&cfg);
        let mut plant = plant_at(&cfg, 0.0, 0.0, 0.0);
        let (pos, volts) = run(&mut ctrl, &mut plant, [10e-3, 0.0, 0.0], 400);
        let t_settle = pos
            .iter()
            .rposition(|p| (p[0] - 10e-3).abs() > 0.1e-3)
            .map_or(0, |i| i + 1);
        let peak = pos.iter().map(|p| p[0]).fold(f64::MIN, f64::max);
        eprintln!("{backend:?}: settle {t_settle} ms, peak {:.3} mm, stats {:?}", peak * 1e3, ctrl_rt::Controller::stats(&ctrl));
        for (i, p) in pos.iter().enumerate().step_by(10).take(20) {
            eprintln!("  {i:4} {:8.4} mm  {:7.2} V", p[0] * 1e3, volts[i][0]);
        }
        assert!(t_settle < 300, "clutch did not settle within 0.1 mm: {t_settle} ms");
    }
}
