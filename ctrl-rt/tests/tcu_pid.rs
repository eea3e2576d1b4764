//! The whole TCU (schedule/sequencer + cascaded PID) shifting 1 -> 2 on three test
//! actuators with a crude gearbox: gate interlock, a synchronizer that blocks the sleeve at
//! ring contact for a fixed time, dog engagement and end stops. (The real closed loop with
//! plant-rt runs in the amt-hil crate; this checks the TCU's own pieces work together.)

mod common;

use common::gearbox::{DT, Gearbox, SYNC_TIME_S};
use ctrl_rt::{CascadedPid, ShiftPhase, Tcu, TcuMode};
use ipc_types::CLUTCH;

#[test]
fn pid_tcu_completes_a_1_2_shift_on_the_test_gearbox() {
    let config = common::config_without_diagnosis();
    let mut gearbox = Gearbox::new(&config);
    assert_eq!(gearbox.engaged_gear(), 1);
    let pid = CascadedPid::new(&config).expect("pid");
    let mut tcu = Tcu::new(&config, TcuMode::ForcedShift { target_gear: 2 }, pid).expect("tcu");
    let mut max_v = 0.0_f64;
    let mut steps = 0;
    // Watchdog: 5 s of simulated time at most.
    while steps < 5000 {
        let out = tcu.step(&gearbox.sensors(), DT);
        max_v = out.voltage_v.iter().fold(max_v, |m, v| m.max(v.abs()));
        gearbox.step(&out.voltage_v);
        steps += 1;
        if out.phase == ShiftPhase::Idle && steps > 1 {
            break;
        }
        assert_ne!(out.phase, ShiftPhase::Aborted);
    }
    let record = tcu.shift_log().records()[0];
    assert!(record.completed(), "{record:?}");
    println!("phase             duration_s  distance_mm");
    for phase in record.phases.iter().flatten() {
        println!(
            "{:<17} {:>10.3} {:>12.2}",
            phase.phase.name(),
            phase.duration_s(),
            phase.distance_m() * 1e3
        );
        let timeout = match phase.phase {
            ShiftPhase::ClutchDisengage => config.sequencer.timeout.clutch_disengage_s,
            ShiftPhase::ShiftOut => config.sequencer.timeout.shift_out_s,
            ShiftPhase::Select => config.sequencer.timeout.select_s,
            ShiftPhase::ShiftIn => config.sequencer.timeout.shift_in_s,
            _ => config.sequencer.timeout.clutch_engage_s,
        };
        assert!(phase.duration_s() < 0.5 * timeout, "{phase:?}");
    }
    println!("total {:.3} s, max |V| {:.1}", record.total_s(), max_v);
    // ShiftIn includes the synchronizer's hold time.
    let shift_in = record.phase(ShiftPhase::ShiftIn).expect("shift in");
    assert!(shift_in.duration_s() > SYNC_TIME_S);
    assert!(max_v <= config.actuators.supply_voltage_v);
    assert_eq!(gearbox.engaged_gear(), 2);
    // Then the clutch is held at the engaged position against its spring.
    for _ in 0..500 {
        let out = tcu.step(&gearbox.sensors(), DT);
        gearbox.step(&out.voltage_v);
    }
    let clutch = gearbox.actuators[CLUTCH].position_m;
    assert!((clutch - 0.010).abs() < 1.0e-5, "clutch at {clutch}");
}
