//! One PID loop on its own: derivative filter, integral, saturation, bumpless reset.

use ctrl_rt::pid::{AntiWindup, Pid, PidGains, Saturation};

const DT: f64 = 1.0e-3;

fn gains(kp: f64, ki: f64, kd: f64, tf: f64) -> PidGains {
    PidGains {
        kp,
        ki,
        kd,
        derivative_filter_time_s: tf,
    }
}

#[test]
fn derivative_acts_on_the_measurement_through_a_first_order_filter() {
    // D only, kd = 2, T_f = 10 ms; the measurement ramps at 3 units/s: the output tends
    // to -kd * 3 = -6 with the filter's time constant, and a setpoint step gives no kick.
    let mut pid = Pid::new(
        gains(0.0, 0.0, 2.0, 0.01),
        -100.0,
        100.0,
        AntiWindup::Conditional,
    )
    .expect("pid");
    let mut out = pid.update(0.0, 0.0, DT);
    assert_eq!(out, 0.0);
    let mut at_tau = f64::NAN;
    for k in 1..=200 {
        let setpoint = if k > 100 { 50.0 } else { 0.0 };
        out = pid.update(setpoint, 3.0 * k as f64 * DT, DT);
        if k == 10 {
            at_tau = out;
        }
    }
    assert!((out + 6.0).abs() < 1e-6, "{out}");
    // After one time constant about 63 % of the final value (backward Euler: 1 - (10/11)^10).
    let expected = -6.0 * (1.0 - (10.0_f64 / 11.0).powi(10));
    assert!((at_tau - expected).abs() < 1e-9, "{at_tau} vs {expected}");
}

#[test]
fn integral_holds_while_saturated_and_winds_up_when_off() {
    let make = |aw| Pid::new(gains(1.0, 10.0, 0.0, 0.0), -1.0, 1.0, aw).expect("pid");
    let mut clamped = make(AntiWindup::Conditional);
    let mut windup = make(AntiWindup::Off);
    for _ in 0..1000 {
        assert_eq!(clamped.update(5.0, 0.0, DT), 1.0);
        assert_eq!(windup.update(5.0, 0.0, DT), 1.0);
    }
    assert_eq!(clamped.saturation(), Saturation::Upper);
    assert!(clamped.integral() <= 1.0);
    assert!((windup.integral() - 50.0).abs() < 1e-9);
    // When the error reverses, the clamped loop leaves saturation at once; the wound-up
    // loop stays saturated for a long time.
    assert!(clamped.update(-0.5, 0.0, DT) < 1.0);
    assert_eq!(windup.update(-0.5, 0.0, DT), 1.0);
    // Inner-loop saturation holds the integrator too.
    let mut gated = make(AntiWindup::Conditional);
    for _ in 0..100 {
        gated.update_with(0.1, 0.0, 0.0, Saturation::Upper, DT);
    }
    assert_eq!(gated.integral(), 0.0);
}

#[test]
fn bumpless_reset_reproduces_the_requested_output() {
    let mut pid = Pid::new(
        gains(2.0, 5.0, 0.0, 0.0),
        -10.0,
        10.0,
        AntiWindup::Conditional,
    )
    .expect("pid");
    pid.reset_bumpless(3.5, 1.0, 0.5);
    assert!((pid.update(1.0, 0.5, DT) - 3.5).abs() < 1e-12);
    // Without integral action there is nothing to carry the offset: plain P output.
    let mut p_only = Pid::new(
        gains(2.0, 0.0, 0.0, 0.0),
        -10.0,
        10.0,
        AntiWindup::Conditional,
    )
    .expect("pid");
    p_only.reset_bumpless(3.5, 1.0, 0.5);
    assert_eq!(p_only.update(1.0, 0.5, DT), 1.0);
}

#[test]
fn invalid_parameters_are_rejected() {
    let ok = gains(1.0, 1.0, 0.0, 0.0);
    assert!(Pid::new(gains(-1.0, 0.0, 0.0, 0.0), -1.0, 1.0, AntiWindup::Off).is_err());
    assert!(Pid::new(ok, 1.0, -1.0, AntiWindup::Off).is_err());
    assert!(Pid::new(ok, -1.0, f64::NAN, AntiWindup::Off).is_err());
    let bad_tracking = AntiWindup::BackCalculation {
        tracking_time_s: 0.0,
    };
    assert!(Pid::new(ok, -1.0, 1.0, bad_tracking).is_err());
}
