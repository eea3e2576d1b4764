//! The TCU's per-step path (schedule, sequencer, shift log, cascaded PID, the safe-state
//! hold and resume) does not allocate after construction. Own test binary: it installs a
//! counting global allocator (counting per thread).

mod common;

use amt_mpc::{MpcConfig, MpcController};
use common::KinematicAmt;
use common::gearbox::{DT, Gearbox};
use ctrl_rt::{CascadedPid, Controller, CtrlConfig, ShiftPhase, Tcu, TcuMode};
use hil_rt::alloc::{CountingAllocator, thread_allocations};
use ipc_types::FAULT_SAFE_STATE;

// Counted per thread, so tests running in parallel do not see each other's allocations.
#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn tcu_steps_do_not_allocate() {
    let config = common::config_without_diagnosis();
    let pid = CascadedPid::new(&config).expect("pid");
    let mut tcu = Tcu::new(&config, TcuMode::Schedule, pid).expect("tcu");
    let mut amt = KinematicAmt::in_gear(&config, 1);
    amt.rate_m_per_s = [0.2; 3];
    let mut phases_seen = [false; 7];
    let before = thread_allocations();
    // 0 -> 20 -> 0 m/s: every upshift and downshift, each logged.
    for k in 0..60_000_u32 {
        let t = f64::from(k) * 1.0e-3;
        amt.vehicle_speed_mps = if t < 30.0 {
            t * 0.66
        } else {
            (60.0 - t) * 0.66
        };
        let out = tcu.step(&amt.sensors(), 1.0e-3);
        phases_seen[out.phase as usize] = true;
        amt.step(&out.reference_m, 1.0e-3);
    }
    let allocations = thread_allocations() - before;
    assert_eq!(allocations, 0);
    assert!(
        tcu.shift_log().completed() >= 8,
        "{}",
        tcu.shift_log().completed()
    );
    assert!(phases_seen[ShiftPhase::ShiftIn as usize]);
}

/// Entering the plant's safe state, holding, and resuming (which resets the controller)
/// allocate nothing: a 1 -> 2 shift on the test gearbox with an outage in every phase.
#[test]
fn safe_state_hold_and_resume_do_not_allocate() {
    let config = common::config_without_diagnosis();
    let pid = CascadedPid::new(&config).expect("pid");
    let mut tcu = Tcu::new(&config, TcuMode::ForcedShift { target_gear: 2 }, pid).expect("tcu");
    let mut gearbox = Gearbox::new(&config);
    let before = thread_allocations();
    let mut phase_outages = [false; 7];
    for _ in 0..20_000 {
        let mut sensors = gearbox.sensors();
        let phase = tcu.phase();
        let flag = !phase_outages[phase as usize] && tcu.time_s() > 0.01;
        if flag {
            sensors.fault_flags |= FAULT_SAFE_STATE;
        }
        let out = tcu.step(&sensors, DT);
        // One 50 ms outage per phase, from its first step.
        if flag && tcu.safe_state_stats().ticks.is_multiple_of(50) {
            phase_outages[phase as usize] = true;
        }
        gearbox.step(if flag { &[0.0; 3] } else { &out.voltage_v });
        if out.phase == ShiftPhase::Idle && tcu.shift_log().completed() == 1 {
            break;
        }
    }
    let allocations = thread_allocations() - before;
    assert_eq!(allocations, 0);
    let stats = tcu.safe_state_stats();
    assert!(stats.resumptions >= 5, "{stats:?}");
    assert_eq!(tcu.shift_log().completed(), 1);
}

/// The MPC's reset allocates nothing either.
#[test]
fn controller_resets_do_not_allocate() {
    let config = common::config_without_diagnosis();
    let mut pid = CascadedPid::new(&config).expect("pid");
    let mpc_config = MpcConfig::default_embedded().expect("mpc config");
    let mut mpc = MpcController::new(
        &mpc_config,
        &config.actuators,
        Box::new(amt_core::ManualClock::default()),
    )
    .expect("mpc");
    let before = thread_allocations();
    for _ in 0..100 {
        pid.reset();
        mpc.reset();
    }
    assert_eq!(thread_allocations() - before, 0);
}

/// The PID re-designs its gains for the period it is stepped with (the controller process
/// learns it from the plant's first state) without allocating, including switching the
/// current loops out (100 Hz: voltage feed-forward) and back in (1 kHz).
#[test]
fn pid_redesign_for_a_new_period_does_not_allocate() {
    use ctrl_rt::ControlInput;
    let config = common::config_without_diagnosis();
    let mut pid = CascadedPid::new(&config).expect("pid");
    let mut amt = KinematicAmt::in_gear(&config, 1);
    let before = thread_allocations();
    for period in [1.0e-2, 1.0e-3, 1.25e-2, 2.0e-3, 1.0e-3] {
        for _ in 0..10 {
            let sensors = amt.sensors();
            let v = pid.update(&ControlInput {
                sensors: &sensors,
                reference_m: [0.0, 0.009, 0.0],
                target_gear: 2,
                dt_s: period,
            });
            assert!(v.iter().all(|v| v.is_finite()));
            amt.step(&[0.0, 0.009, 0.0], period);
        }
        let clutch = pid.actuator(ipc_types::CLUTCH).expect("clutch");
        assert_eq!(clutch.design().period_s, period);
        assert_eq!(clutch.current_loop().is_some(), period < 2.0e-3);
    }
    assert_eq!(thread_allocations() - before, 0);
}

/// The diagnosis's path allocates nothing either, monitors running, DTCs confirming,
/// healing and confirming again, and the reaction taken (the sequencer's safe state): the
/// kinematic stand-in, whose positions move without motor current, trips the monitors.
#[test]
fn diagnosis_confirming_and_reacting_does_not_allocate() {
    let config = CtrlConfig::default_embedded().expect("config");
    let pid = CascadedPid::new(&config).expect("pid");
    let mut tcu = Tcu::new(&config, TcuMode::ForcedShift { target_gear: 2 }, pid).expect("tcu");
    let mut amt = KinematicAmt::in_gear(&config, 1);
    amt.rate_m_per_s = [0.2; 3];
    let before = thread_allocations();
    for k in 0..20_000_u32 {
        let mut sensors = amt.sensors();
        // A broken wire every other second: confirmed, healed, confirmed again.
        if (k / 1000) % 2 == 1 {
            sensors.position_m[ipc_types::SELECT] = f64::NAN;
        }
        let out = tcu.step(&sensors, 1.0e-3);
        amt.step(&out.reference_m, 1.0e-3);
    }
    assert_eq!(thread_allocations() - before, 0);
    let report = tcu.diagnosis().report_section();
    let wire = report
        .dtcs
        .iter()
        .find(|d| d.name == "select.sensor_range")
        .expect("the broken wire's DTC");
    assert!(wire.occurrences >= 5, "{wire:?}");
    assert_eq!(tcu.phase(), ShiftPhase::Aborted);
}
