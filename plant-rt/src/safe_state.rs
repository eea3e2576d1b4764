//! What the actuator ECU drives when the TCU is lost (the plant's safe state, entered by
//! the runtime's safety logic: watchdog, deadline misses, a dead controller).
//!
//! **Normally open** clutch: 0 V on every motor. The release spring opens the clutch, so
//! no torque passes whatever the sleeves do, and the detents hold the sleeves.
//!
//! **Normally closed** clutch: 0 V would let the diaphragm close the clutch in whatever
//! gear is in. That is what a driver does with the pedal up and is harmless while the
//! wheels turn the engine above idle (the drive stays connected, the engine ECU's idle
//! governor keeps the engine running) or in neutral (nothing is driven). In gear below
//! idle — at standstill or crawling, where the clutch is held open — closing it would
//! stall the engine or launch the car. So there the ECU first pulls the sleeve to neutral
//! with the shift actuator while it holds the clutch open, and drops the clutch's power
//! only once the gearbox reads neutral: the clutch then closes on an idling gearbox. To
//! drop it the ECU switches the clutch's bridge off rather than driving 0 V: a bridge at
//! 0 V shorts the motor, whose back-EMF then brakes the actuator with
//! `k^2 / (R k_mech^2)` = 180 kN s/m, so the ~60 N the compensation spring leaves would
//! take half a minute to close the clutch; with open terminals it closes in well under a
//! second. The
//! decision needs no memory: reaching neutral is what ends the pull, and a car braked to a
//! stop in gear starts the pull when its input speed falls below idle. A clutch actuator
//! that itself loses power cannot be held open: its clutch closes whatever the ECU does
//! (docs/plant.md, "Safe state").
//!
//! Plain Rust on the measured sensors (what an ECU has), no memory, no allocation.

use amt_core::ClutchConcept;
use ipc_types::{ACTUATORS, CLUTCH, SHIFT, Sensors};

use crate::Plant;

/// Position gain of the ECU's fallback position loops, V/m: 10 mm of error asks 30 V, so
/// the loop runs saturated (at [`FALLBACK_LIMIT_V`]) over most of the travel; the back-EMF
/// damps it (loop time constant k / (k_mech kp) ~ 85 ms, far slower than the 6-7 ms
/// mechanical one).
const FALLBACK_GAIN_V_PER_M: f64 = 3000.0;

/// Voltage limit of the fallback loops, V: half the 24 V supply, so a fallback move is
/// brisk but the motors' current stays below half their stall current.
const FALLBACK_LIMIT_V: f64 = 12.0;

/// Half width of the band around neutral in which the shift loop holds still, m: the
/// detent centres the sleeve from there, and a loop fighting the detent would only heat
/// the motor.
const NEUTRAL_BAND_M: f64 = 2.0e-4;

/// What the safe state applies to the motors `[clutch, select, shift]`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SafeState {
    /// Voltage commands, V.
    pub voltage_v: [f64; ACTUATORS],
    /// Bridges switched off (open terminals; the voltage is then ignored).
    pub bridge_off: [bool; ACTUATORS],
}

/// The safe state for `plant` (see the module documentation).
pub fn safe_state(plant: &Plant) -> SafeState {
    let p = plant.params();
    let mut out = SafeState::default();
    if p.clutch.concept == ClutchConcept::NormallyOpen {
        return out;
    }
    let sensors = plant.sensors();
    if !pull_neutral_first(&sensors, p.powertrain.engine_idle_rad_s) {
        out.bridge_off[CLUTCH] = true;
        return out;
    }
    let mut volts = [0.0; ACTUATORS];
    // Hold the clutch open (at the released stop's side of the kiss point) ...
    let open_m = p.mechanism.clutch.stop_min_m.max(0.0);
    volts[CLUTCH] =
        plant.holding_voltage_v(CLUTCH) + fallback_v(open_m - sensors.position_m[CLUTCH]);
    // ... and pull the sleeve to neutral once the linings are apart, so the dogs come out
    // unloaded.
    if sensors.position_m[CLUTCH] < p.clutch.kiss_point_m {
        let error_m = -sensors.position_m[SHIFT];
        if error_m.abs() > NEUTRAL_BAND_M {
            volts[SHIFT] = fallback_v(error_m);
        }
    }
    out.voltage_v = volts.map(|v| v.clamp(-FALLBACK_LIMIT_V, FALLBACK_LIMIT_V));
    out
}

/// Whether a normally-closed clutch's safe state must pull neutral before it lets the
/// clutch close: a gear is in and the input shaft turns below idle (a closing clutch would
/// stall the engine or launch the car). Non-finite sensors count as that case: the pull
/// is what stays safe when the ECU cannot tell.
fn pull_neutral_first(sensors: &Sensors, idle_rad_s: f64) -> bool {
    let w_in = sensors.input_shaft_speed_rad_s;
    let above_idle = w_in.is_finite() && w_in.abs() >= idle_rad_s;
    sensors.engaged_gear != 0 && !above_idle
}

/// The fallback loops' voltage for a position error `error_m`, V (limited).
fn fallback_v(error_m: f64) -> f64 {
    if error_m.is_finite() {
        (FALLBACK_GAIN_V_PER_M * error_m).clamp(-FALLBACK_LIMIT_V, FALLBACK_LIMIT_V)
    } else {
        0.0
    }
}
