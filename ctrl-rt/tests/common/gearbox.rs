//! A crude test gearbox for TCU tests: the three test actuators plus a gate interlock, a
//! synchronizer that blocks the sleeve at ring contact for a fixed time, dog engagement and
//! end stops (gates 0 / 9 / 18 mm: gears 1-4, 2-5, 3).

use super::{TestActuator, sensors_from};
use ctrl_rt::CtrlConfig;
use ipc_types::{CLUTCH, SELECT, SHIFT};

/// Control and integration step, s.
pub const DT: f64 = 1.0e-3;
const GATES_M: [f64; 3] = [0.0, 0.009, 0.018];
const GATE_HALF_WIDTH_M: f64 = 0.001;
const RING_CONTACT_M: f64 = 0.003;
const DOG_ENGAGEMENT_M: f64 = 0.0061;
const END_STOP_M: f64 = 0.0104;
/// How long the synchronizer holds the sleeve at ring contact, s.
pub const SYNC_TIME_S: f64 = 0.08;

/// The three test actuators in a gearbox with gears 1-5 (default calibration's lookup
/// table), starting at rest in 1st gear with the clutch engaged.
pub struct Gearbox {
    pub actuators: [TestActuator; 3],
    synchronized: bool,
    contact_s: f64,
}

impl Gearbox {
    pub fn new(config: &CtrlConfig) -> Self {
        let mut actuators = [0, 1, 2].map(|i| {
            TestActuator::from_calibration(
                &config.actuators.motors()[i],
                config.actuators.supply_voltage_v,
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

    pub fn engaged_gear(&self) -> i32 {
        let x = self.actuators[SHIFT].position_m;
        let table = [[1, 4], [2, 5], [3, 0]];
        match self.gate() {
            Some(gate) if x >= DOG_ENGAGEMENT_M => table[gate][0],
            Some(gate) if x <= -DOG_ENGAGEMENT_M => table[gate][1],
            _ => 0,
        }
    }

    pub fn step(&mut self, voltage: &[f64; 3]) {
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

    pub fn sensors(&self) -> ipc_types::Sensors {
        let mut s = sensors_from(&self.actuators);
        s.engaged_gear = self.engaged_gear();
        s
    }
}
