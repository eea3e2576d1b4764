//! The whole TCU (schedule/sequencer + cascaded PID) shifting 1 -> 2 on three test
//! actuators with a crude gearbox: gate interlock, a synchronizer that blocks the sleeve at
//! ring contact for a fixed time, dog engagement and end stops. (The real closed loop with
//! plant-rt runs in the amt-hil crate; this checks the TCU's own pieces work together.)

mod common;

use common::{TestActuator, sensors_from};
use ctrl_rt::{CascadedPid, CtrlConfig, ShiftPhase, Tcu, TcuMode};
use ipc_types::{CLUTCH, SELECT, SHIFT};

const DT: f64 = 1.0e-3;
const GATES_M: [f64; 3] = [0.0, 0.009, 0.018];
const GATE_HALF_WIDTH_M: f64 = 0.001;
const RING_CONTACT_M: f64 = 0.003;
const DOG_ENGAGEMENT_M: f64 = 0.0061;
const END_STOP_M: f64 = 0.0104;
const SYNC_TIME_S: f64 = 0.08;

struct Gearbox {
    actuators: [TestActuator; 3],
    synchronized: bool,
    contact_s: f64,
}

impl Gearbox {
    fn new(config: &CtrlConfig) -> Self {
        let mut actuators = [0, 1, 2].map(|i| {
            TestActuator::from_calibration(
                &config.pid.actuators()[i].motor,
                config.supply_voltage_v,
            )
        });
        actuators[CLUTCH].spring_n_per_m = 4.0e5;
        actuators[SELECT].load_force_n = 0.0;
        actuators[CLUTCH].settle_at(0.010);
        actuators[SELECT].settle_at(0.0);
        actuators[SHIFT].settle_at(0.0098);
        Self {
            actuators,
            synchronized: true,
            contact_s: 0.0,
        }
    }

    fn gate(&self) -> Option<usize> {
        let x = self.actuators[SELECT].position_m;
        GATES_M
            .iter()
            .position(|g| (x - g).abs() <= GATE_HALF_WIDTH_M)
    }

    fn engaged_gear(&self) -> i32 {
        let x = self.actuators[SHIFT].position_m;
        let table = [[1, 4], [2, 5], [3, 0]];
        match self.gate() {
            Some(gate) if x >= DOG_ENGAGEMENT_M => table[gate][0],
            Some(gate) if x <= -DOG_ENGAGEMENT_M => table[gate][1],
            _ => 0,
        }
    }

    fn step(&mut self, voltage: &[f64; 3]) {
        let x_sh = self.actuators[SHIFT].position_m;
        // Gate interlock: the selector is locked unless the sleeve is near neutral.
        let x_sel = self.actuators[SELECT].position_m;
        let select = &mut self.actuators[SELECT];
        if x_sh.abs() > GATE_HALF_WIDTH_M {
            (select.lower_stop_m, select.upper_stop_m) = (x_sel, x_sel);
        } else {
            (select.lower_stop_m, select.upper_stop_m) = (-0.001, 0.019);
        }
        // Synchronizer: back near neutral the speeds differ again; at ring contact the
        // sleeve waits SYNC_TIME_S before it may pass.
        if x_sh.abs() < GATE_HALF_WIDTH_M {
            self.synchronized = false;
            self.contact_s = 0.0;
        }
        if !self.synchronized && x_sh.abs() >= RING_CONTACT_M - 1.0e-5 {
            self.contact_s += DT;
            self.synchronized = self.contact_s >= SYNC_TIME_S;
        }
        let (lo, hi) = match self.gate() {
            None => (-0.0005, 0.0005),
            Some(_) if !self.synchronized => (-RING_CONTACT_M, RING_CONTACT_M),
            Some(_) => (-END_STOP_M, END_STOP_M),
        };
        let shift = &mut self.actuators[SHIFT];
        (shift.lower_stop_m, shift.upper_stop_m) = (lo.min(x_sh), hi.max(x_sh));
        for (a, v) in self.actuators.iter_mut().zip(voltage) {
            a.step(*v, DT);
        }
    }

    fn sensors(&self) -> ipc_types::Sensors {
        let mut s = sensors_from(&self.actuators);
        s.engaged_gear = self.engaged_gear();
        s
    }
}

#[test]
fn pid_tcu_completes_a_1_2_shift_on_the_test_gearbox() {
    let config = CtrlConfig::default_embedded().expect("config");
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
    assert!(max_v <= config.supply_voltage_v);
    assert_eq!(gearbox.engaged_gear(), 2);
    // Then the clutch is held at the engaged position against its spring.
    for _ in 0..500 {
        let out = tcu.step(&gearbox.sensors(), DT);
        gearbox.step(&out.voltage_v);
    }
    let clutch = gearbox.actuators[CLUTCH].position_m;
    assert!((clutch - 0.010).abs() < 1.0e-5, "clutch at {clutch}");
}
