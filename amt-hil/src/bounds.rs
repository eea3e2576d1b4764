//! The time-optimal bound of each phase of a shift (plant_rt::time_optimal) beside what the
//! controller took: the report's `time_optimal` section.
//!
//! Each phase's bound is the voltage-limited bang-bang stroke of its actuator on the same
//! plant (full supply towards the target, then full braking, switched so that it stops on
//! the target), chained phase after phase from the shift's initial condition; the shift-in
//! bound includes the synchronization under the full-voltage force. The clutch_engage bound
//! is only the stroke from open to the kiss point: the lock-up after it is limited by the
//! slip the driveline may lose, not by the actuator.

use ctrl_rt::{CtrlConfig, ShiftReport};
use plant_rt::{
    BoundError, BoundOptions, GearPosition, InitialCondition, PlantParams, ShiftBounds,
    ShiftPositions, shift_bounds,
};
use serde::{Deserialize, Serialize};

/// One phase: its bound, what the controller took, and their ratio.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PhaseBoundReport {
    /// Phase name (as in the shift's phase table).
    pub name: String,
    /// Time-optimal bound, s.
    pub bound_s: f64,
    /// The controller's time for the phase, s (`None` if the shift did not reach it).
    pub controller_s: Option<f64>,
    /// `controller_s / bound_s`.
    pub ratio: Option<f64>,
    /// The bound when the phase's motor must also respect the controller's speed limit
    /// ([`TimeOptimalReport::motor_speed_limit_rad_s`]), s; `None` without a limit.
    #[serde(default)]
    pub speed_limited_bound_s: Option<f64>,
    /// `controller_s / speed_limited_bound_s`.
    #[serde(default)]
    pub speed_limited_ratio: Option<f64>,
}

/// The `time_optimal` section of the report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TimeOptimalReport {
    /// Gear shifted from.
    pub from_gear: i32,
    /// Gear shifted to.
    pub to_gear: i32,
    /// Vehicle speed at the start of the shift, m/s.
    pub vehicle_speed_mps: f64,
    /// Per phase, in sequence order.
    pub phases: Vec<PhaseBoundReport>,
    /// Sum of the phase bounds, s.
    pub total_bound_s: f64,
    /// The controller's motor speed limits `[clutch, select, shift]`, rad/s, that the
    /// speed-limited bounds respect (`None`: not computed).
    #[serde(default)]
    pub motor_speed_limit_rad_s: Option<[f64; 3]>,
    /// Sum of the speed-limited phase bounds, s.
    #[serde(default)]
    pub speed_limited_total_s: Option<f64>,
    /// What the bound of each phase is.
    pub definition: String,
}

/// The bounds of the shift from `initial` to `to_gear`, set beside `shift` (the
/// controller's), on the plant tick `dt_s`; with `speed_limits` (the controller's motor
/// speed limits, rad/s) also the bounds that respect them.
pub fn time_optimal_report(
    plant: &PlantParams,
    ctrl: &CtrlConfig,
    initial: &InitialCondition,
    to_gear: i32,
    shift: Option<&ShiftReport>,
    dt_s: f64,
    speed_limits: Option<[f64; 3]>,
) -> Result<TimeOptimalReport, BoundError> {
    let gears: Vec<GearPosition> = ctrl
        .lookup
        .gears
        .iter()
        .map(|g| GearPosition {
            gear: g.gear,
            select_m: g.select_m,
            shift_m: g.shift_m,
        })
        .collect();
    let positions = ShiftPositions {
        clutch_open_m: ctrl.lookup.clutch_disengaged_m,
        shift_neutral_m: ctrl.lookup.shift_neutral_m,
        gears: &gears,
    };
    let chain = |options: &BoundOptions| {
        shift_bounds(
            plant,
            initial.gear,
            to_gear,
            initial.vehicle_speed_mps,
            &positions,
            dt_s,
            options,
        )
    };
    let bounds = chain(&BoundOptions::default())?;
    let limited = speed_limits
        .map(|limits| {
            chain(&BoundOptions {
                motor_speed_limit_rad_s: Some(limits),
                ..BoundOptions::default()
            })
        })
        .transpose()?;
    let phases = bounds
        .phases
        .iter()
        .zip(0..)
        .map(|(p, i)| {
            let name = p.phase.name().to_owned();
            let controller_s = shift
                .and_then(|s| s.phases.iter().find(|q| q.name == name))
                .map(|q| q.duration_s);
            let speed_limited_bound_s = limited.as_ref().map(|l| l.phases[i].bound.time_s);
            PhaseBoundReport {
                ratio: controller_s.map(|c| c / p.bound.time_s),
                speed_limited_ratio: controller_s.zip(speed_limited_bound_s).map(|(c, b)| c / b),
                speed_limited_bound_s,
                name,
                bound_s: p.bound.time_s,
                controller_s,
            }
        })
        .collect();
    Ok(TimeOptimalReport {
        from_gear: initial.gear,
        to_gear,
        vehicle_speed_mps: initial.vehicle_speed_mps,
        phases,
        total_bound_s: bounds.total_s(),
        motor_speed_limit_rad_s: speed_limits,
        speed_limited_total_s: limited.as_ref().map(ShiftBounds::total_s),
        definition: "voltage-limited bang-bang stroke of each phase's actuator on the same \
                     plant, chained from the shift's start; shift_in includes the \
                     synchronization at full-voltage force; clutch_engage is the stroke to \
                     the kiss point only; speed-limited: the same with the motor held at the \
                     controller's speed limit once it reaches it (bang, hold, bang)"
            .to_owned(),
    })
}

/// The section as a few lines for the terminal summary.
pub fn time_optimal_table(t: &TimeOptimalReport) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "\ntime-optimal bound (bang-bang on the same plant; clutch_engage to the kiss point)"
    );
    let limited = t.speed_limited_total_s.is_some();
    if let Some(l) = t.motor_speed_limit_rad_s {
        let _ = writeln!(
            out,
            "  speed-limited: the motors held at the controller's limits {} / {} / {} rad/s",
            l[0], l[1], l[2]
        );
    }
    let _ = write!(
        out,
        "  {:<18} {:>10} {:>12} {:>8}",
        "phase", "bound (s)", "actual (s)", "ratio"
    );
    if limited {
        let _ = write!(out, " {:>14} {:>8}", "speed-lim. (s)", "ratio");
    }
    let _ = writeln!(out);
    let dash = || "-".to_owned();
    for p in &t.phases {
        let actual = p.controller_s.map_or_else(dash, |c| format!("{c:.3}"));
        let ratio = p.ratio.map_or_else(dash, |r| format!("{r:.2}"));
        let _ = write!(
            out,
            "  {:<18} {:>10.3} {:>12} {:>8}",
            p.name, p.bound_s, actual, ratio
        );
        if limited {
            let bound = p
                .speed_limited_bound_s
                .map_or_else(dash, |b| format!("{b:.3}"));
            let ratio = p
                .speed_limited_ratio
                .map_or_else(dash, |r| format!("{r:.2}"));
            let _ = write!(out, " {bound:>14} {ratio:>8}");
        }
        let _ = writeln!(out);
    }
    let _ = write!(out, "  {:<18} {:>10.3}", "total", t.total_bound_s);
    if let Some(total) = t.speed_limited_total_s {
        let _ = write!(out, " {:>12} {:>8} {total:>14.3}", "", "");
    }
    let _ = writeln!(out);
    out
}
