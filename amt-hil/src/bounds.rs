//! The time-optimal bound of each phase of a shift (plant_rt::time_optimal) beside what the
//! controller took: the report's `time_optimal` section.
//!
//! Each phase's bound is the voltage-limited bang-bang stroke of its actuator on the same
//! plant (full supply towards the target, then full braking, switched so that it stops on
//! the target), chained phase after phase from the shift's initial condition; the shift-in
//! bound includes the synchronization under the full-voltage force. The clutch_engage bound
//! is only the stroke from open to the kiss point: the lock-up after it is limited by the
//! slip the driveline may lose, not by the actuator.
//!
//! Three bounds side by side: the supply as the only limit; the motors also held at the
//! controller's speed limits; and those plus the TCU's own limits, which change two
//! phases: `shift_in` meets the ring at no more than `sequencer.approach.speed_m_per_s`
//! and presses it with no more than `sync_force_n`, and `clutch_engage` cannot end before
//! the sequencer's shortest slip time and lock confirmation have passed after the kiss
//! point. That third bound is the fastest any controller can be under the limits this TCU
//! keeps.

use ctrl_rt::{CtrlConfig, ShiftReport};
use ipc_types::ShiftPhase;
use plant_rt::{
    BoundError, BoundOptions, GearPosition, InitialCondition, PlantParams, ShiftBounds,
    ShiftPositions, SynchronizationBound, SynchronizerLimit, shift_bounds,
};
use serde::{Deserialize, Serialize};

/// One phase: its bound, what the controller took, and their ratio.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PhaseBoundReport {
    /// The phase (`name` in the JSON, as in the shift's phase table).
    #[serde(rename = "name")]
    pub phase: ShiftPhase,
    /// Time-optimal bound, s: the shorter of the full-voltage (bang-bang) stroke and the
    /// speed-limited one, which is an admissible input too. Full voltage is the optimum of
    /// a free stroke, but not always of `shift_in`: the sleeve meets the ring through a
    /// compliant linkage, and with the supply's harness a stroke that cruises at a lower
    /// current arrives with a different force history (1→2: 0.2 ms of 130 ms sooner).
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
    /// The bound under the speed limits and the TCU's limits, s: in `shift_in` the
    /// synchronizer limits ([`TimeOptimalReport::synchronizer_limit`]), in `clutch_engage`
    /// the sequencer's shortest slip time and lock confirmation after the kiss point
    /// ([`TimeOptimalReport::engage_dwell_s`]); the other phases as speed-limited.
    #[serde(default)]
    pub tcu_limited_bound_s: Option<f64>,
    /// `controller_s / tcu_limited_bound_s`.
    #[serde(default)]
    pub tcu_limited_ratio: Option<f64>,
}

/// The TCU's synchronizer limits the third bound respects (ctrl.toml
/// `[sequencer.approach]`: `speed_m_per_s`, `sync_force_n`), and how that bound's
/// `shift_in` spends its time; both flattened into one JSON object.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SynchronizerLimitReport {
    /// The limits.
    #[serde(flatten)]
    pub limit: SynchronizerLimit,
    /// The parts of the bound's `shift_in`.
    #[serde(flatten)]
    pub parts: SynchronizationBound,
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
    /// The synchronizer limits of the third bound and its `shift_in` parts (`None`: not
    /// computed, e.g. a shift into neutral).
    #[serde(default)]
    pub synchronizer_limit: Option<SynchronizerLimitReport>,
    /// Sum of the phase bounds under the speed and synchronizer limits, s.
    #[serde(default)]
    pub tcu_limited_total_s: Option<f64>,
    /// What the TCU-limited clutch_engage adds to the stroke to the kiss point: the
    /// sequencer's shortest slip time and its lock confirmation
    /// (`sequencer.engage.min_slip_time_s + lock_time_s`), s.
    #[serde(default)]
    pub engage_dwell_s: Option<f64>,
    /// What the bound of each phase is.
    pub definition: String,
}

/// What the bounds' definition says, for the report.
const DEFINITION: &str = "voltage-limited bang-bang stroke of each phase's actuator on the same \
     plant, chained from the shift's start; shift_in includes the synchronization at \
     full-voltage force; clutch_engage is the stroke to the kiss point only; speed-limited: \
     the same with the motor held at the controller's speed limit once it reaches it (bang, \
     hold, bang); tcu-limited: the speed limits, and shift_in meets the blocker ring at no \
     more than the TCU's approach speed and presses it with no more than its synchronizing \
     force (bang-bang to contact braked to that speed, bang-bang to the pressing point, hold \
     until synchronized, bang-bang to the gear), and clutch_engage adds the sequencer's \
     shortest slip time and lock confirmation to the stroke to the kiss point";

/// The three chains of phase bounds of one shift.
struct Chains {
    /// The supply as the only limit.
    voltage: ShiftBounds,
    /// The motors also held at the controller's speed limits (when given).
    speed_limited: Option<ShiftBounds>,
    /// Those and the TCU's synchronizer limits.
    tcu: ShiftBounds,
    /// The TCU's synchronizer limits.
    limit: SynchronizerLimit,
}

/// The three chains from `initial` to `to_gear` on the tick `dt_s`.
fn chains(
    plant: &PlantParams,
    ctrl: &CtrlConfig,
    initial: &InitialCondition,
    to_gear: i32,
    dt_s: f64,
    speed_limits: Option<[f64; 3]>,
) -> Result<Chains, BoundError> {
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
    let approach = &ctrl.sequencer.approach;
    let limit = SynchronizerLimit {
        contact_speed_m_s: approach.speed_m_per_s,
        axial_force_n: approach.sync_force_n,
    };
    Ok(Chains {
        voltage: chain(&BoundOptions::default())?,
        speed_limited: speed_limits
            .map(|limits| {
                chain(&BoundOptions {
                    motor_speed_limit_rad_s: Some(limits),
                    ..BoundOptions::default()
                })
            })
            .transpose()?,
        tcu: chain(&BoundOptions {
            motor_speed_limit_rad_s: speed_limits,
            synchronizer_limit: Some(limit),
            ..BoundOptions::default()
        })?,
        limit,
    })
}

/// Phase `i` of the chains beside the controller's time for it; `engage_dwell_s` is added
/// to the TCU-limited clutch_engage.
fn phase_report(
    c: &Chains,
    i: usize,
    shift: Option<&ShiftReport>,
    engage_dwell_s: f64,
) -> Option<PhaseBoundReport> {
    let p = c.voltage.phases.get(i)?;
    let controller_s = shift
        .and_then(|s| s.phases.iter().find(|q| q.phase == p.phase))
        .map(|q| q.duration_s);
    let speed_limited_bound_s = c
        .speed_limited
        .as_ref()
        .and_then(|l| l.phases.get(i))
        .map(|b| b.bound.time_s);
    let dwell = if p.phase == ShiftPhase::ClutchEngage {
        engage_dwell_s
    } else {
        0.0
    };
    let tcu_limited_bound_s = c.tcu.phases.get(i).map(|b| b.bound.time_s + dwell);
    let ratio_to = |b: Option<f64>| controller_s.zip(b).map(|(c, b)| c / b);
    let bound_s = speed_limited_bound_s.map_or(p.bound.time_s, |l| l.min(p.bound.time_s));
    Some(PhaseBoundReport {
        ratio: ratio_to(Some(bound_s)),
        speed_limited_ratio: ratio_to(speed_limited_bound_s),
        speed_limited_bound_s,
        tcu_limited_ratio: ratio_to(tcu_limited_bound_s),
        tcu_limited_bound_s,
        phase: p.phase,
        bound_s,
        controller_s,
    })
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
    let c = chains(plant, ctrl, initial, to_gear, dt_s, speed_limits)?;
    // The sequencer ends clutch_engage no sooner than its shortest slip time after the kiss
    // point, plus the lock confirmation: a floor no controller gets under.
    let engage = &ctrl.sequencer.engage;
    let engage_dwell_s = engage.min_slip_time_s + engage.lock_time_s;
    let phases: Vec<PhaseBoundReport> = (0..c.voltage.phases.len())
        .filter_map(|i| phase_report(&c, i, shift, engage_dwell_s))
        .collect();
    let total_bound_s = phases.iter().map(|p| p.bound_s).sum();
    let synchronizer_limit = c
        .tcu
        .phase(ShiftPhase::ShiftIn)
        .and_then(|p| p.synchronization)
        .map(|parts| SynchronizerLimitReport {
            limit: c.limit,
            parts,
        });
    Ok(TimeOptimalReport {
        from_gear: initial.gear,
        to_gear,
        vehicle_speed_mps: initial.vehicle_speed_mps,
        phases,
        total_bound_s,
        motor_speed_limit_rad_s: speed_limits,
        speed_limited_total_s: c.speed_limited.as_ref().map(ShiftBounds::total_s),
        synchronizer_limit,
        tcu_limited_total_s: Some(c.tcu.total_s() + engage_dwell_s),
        engage_dwell_s: Some(engage_dwell_s),
        definition: DEFINITION.to_owned(),
    })
}

/// A figure with `digits` decimals, `-` when there is none.
fn figure(x: Option<f64>, digits: usize) -> String {
    x.map_or_else(|| "-".to_owned(), |x| format!("{x:.digits$}"))
}

/// The limits the second and third bounds keep, one line each.
fn write_limits(out: &mut String, t: &TimeOptimalReport) {
    use std::fmt::Write as _;
    if let Some(l) = t.motor_speed_limit_rad_s {
        let _ = writeln!(
            out,
            "  speed-limited: the motors held at the controller's limits {} / {} / {} rad/s",
            l[0], l[1], l[2]
        );
    }
    if let Some(y) = &t.synchronizer_limit {
        let _ = writeln!(
            out,
            "  TCU-limited: also the ring met at <= {:.0} mm/s and pressed with <= {:.0} N \
             (shift_in: approach {:.3} + press {:.3} + hold {:.3} + engage {:.3} s)",
            y.limit.contact_speed_m_s * 1e3,
            y.limit.axial_force_n,
            y.parts.approach_s,
            y.parts.press_s,
            y.parts.hold_s,
            y.parts.engage_s
        );
    }
    if let Some(dwell) = t.engage_dwell_s {
        let _ = writeln!(
            out,
            "  TCU-limited clutch_engage: the kiss point, then the sequencer's {dwell:.3} s \
             of shortest slip and lock confirmation"
        );
    }
}

/// One phase's row: the bound, the controller's time and the ratio, per bound shown.
fn write_phase_row(out: &mut String, p: &PhaseBoundReport, limited: bool, tcu: bool) {
    use std::fmt::Write as _;
    let _ = write!(
        out,
        "  {:<18} {:>10.3} {:>12} {:>8}",
        p.phase,
        p.bound_s,
        figure(p.controller_s, 3),
        figure(p.ratio, 2)
    );
    if limited {
        let _ = write!(
            out,
            " {:>14} {:>8}",
            figure(p.speed_limited_bound_s, 3),
            figure(p.speed_limited_ratio, 2)
        );
    }
    if tcu {
        let _ = write!(
            out,
            " {:>12} {:>8}",
            figure(p.tcu_limited_bound_s, 3),
            figure(p.tcu_limited_ratio, 2)
        );
    }
    let _ = writeln!(out);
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
    let tcu = t.tcu_limited_total_s.is_some();
    write_limits(&mut out, t);
    let _ = write!(
        out,
        "  {:<18} {:>10} {:>12} {:>8}",
        "phase", "bound (s)", "actual (s)", "ratio"
    );
    if limited {
        let _ = write!(out, " {:>14} {:>8}", "speed-lim. (s)", "ratio");
    }
    if tcu {
        let _ = write!(out, " {:>12} {:>8}", "TCU-lim. (s)", "ratio");
    }
    let _ = writeln!(out);
    for p in &t.phases {
        write_phase_row(&mut out, p, limited, tcu);
    }
    let _ = write!(out, "  {:<18} {:>10.3}", "total", t.total_bound_s);
    if limited || tcu {
        let _ = write!(out, " {:>12} {:>8}", "", "");
    }
    if limited {
        let _ = write!(out, " {:>14}", figure(t.speed_limited_total_s, 3));
    }
    if tcu {
        let _ = write!(
            out,
            "{} {:>12}",
            if limited { "         " } else { "" },
            figure(t.tcu_limited_total_s, 3)
        );
    }
    let _ = writeln!(out);
    out
}
