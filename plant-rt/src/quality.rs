//! Shift quality: how a gear shift *felt* and what it cost, measured on the plant's truth
//! (clutch torque and slip, vehicle speed, synchronizer force), not on what the TCU senses.
//!
//! A shift of an AMT interrupts the drive: the clutch opens, the old gear comes out, the
//! synchronizer brings the new gear to speed and the clutch closes again. The passengers
//! feel the torque gap and, above all, the jerk when the clutch re-engages; the clutch and
//! the synchronizer cone pay for it in friction work. [`ShiftQualityMonitor`] turns the
//! plant's state, one [`QualitySample`] per plant tick, into one [`ShiftQuality`] per shift
//! and a [`QualitySummary`] over the run.
//!
//! # What a shift is here
//! A shift starts at the first tick whose phase is a moving phase
//! ([`ShiftPhase::is_shifting`]) while no shift is open, and ends at the first tick whose
//! phase is not: [`ShiftPhase::Idle`] (it ended normally) or [`ShiftPhase::Aborted`] (the
//! sequencer gave up). A shift still open when the run ends is [`ShiftOutcome::Unfinished`].
//! The phase is the one the controller commanded for the tick (a wire code that names no
//! phase counts as [`ShiftPhase::Idle`]).
//!
//! # Sampling convention
//! A sample describes one plant tick that has just been integrated: `time_s` is the time at
//! the *end* of the tick, `dt_s` its length, `phase` the phase applied over it, and every
//! physical value is the plant's state at the end of the tick. Integrals are rectangle sums
//! (`value × dt_s` per tick), durations are sums of `dt_s`. A sample with `dt_s == 0` only
//! records the state (the start-of-run state before the first tick): it opens no shift and
//! integrates nothing. A sample with a negative or non-finite `dt_s` is ignored and counted.
//!
//! # Real-time use
//! Plain Rust, no I/O, no clock. [`ShiftQualityMonitor::new`] allocates room for
//! [`QualitySettings::shift_capacity`] shifts; [`ShiftQualityMonitor::observe`] never
//! allocates (shifts beyond the capacity are counted in the summary but their metrics are not
//! kept) and never panics. [`ShiftQualityMonitor::report`] allocates; call it once at the end.

use ipc_types::{ACTUATORS, SHIFT_SEQUENCE, ShiftPhase};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// What the monitor needs of one plant tick, copied out of the plant's state so this module
/// does not depend on the plant model's internals. See the module docs for when the values
/// hold.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct QualitySample {
    /// Simulated time at the end of the tick, s.
    pub time_s: f64,
    /// Length of the tick, s (0 = a state without a tick, see the module docs).
    pub dt_s: f64,
    /// Shift phase applied over the tick.
    pub phase: ShiftPhase,
    /// Gear the controller is heading for (0 = none).
    pub target_gear: i32,
    /// Gear whose dog teeth carry torque (0 = neutral).
    pub engaged_gear: i32,
    /// Vehicle speed, m/s.
    pub vehicle_speed_mps: f64,
    /// Torque the clutch transmits, N m.
    pub clutch_torque_n_m: f64,
    /// Clutch slip (input side − clutch disc), rad/s.
    pub clutch_slip_rad_s: f64,
    /// Drive torque of the torque source (engine + e-motor) on the clutch input, N m.
    pub drive_torque_n_m: f64,
    /// Axial force on the active synchronizer's cone, N.
    pub sync_axial_force_n: f64,
    /// The active sleeve is synchronizing (ring contact, speeds not yet matched).
    pub synchronizing: bool,
    /// Speed of the active sleeve, m/s.
    pub sleeve_speed_m_s: f64,
    /// Actuator positions `[clutch, select, shift]`, m.
    pub position_m: [f64; ACTUATORS],
    /// Actuator reference positions `[clutch, select, shift]` applied over the tick, m.
    pub reference_m: [f64; ACTUATORS],
    /// Motor speeds `[clutch, select, shift]`, rad/s.
    pub motor_speed_rad_s: [f64; ACTUATORS],
    /// Dog-clash onsets since the start of the run (the plant's cumulative counter).
    pub dog_clashes: u64,
}

/// Parameters of the metric definitions (see [`ShiftQuality`] for where each one enters).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct QualitySettings {
    /// Torque interruption: the clutch torque counts as interrupted below this fraction of
    /// the pre-shift torque reference, in (0, 1].
    pub interruption_fraction: f64,
    /// Torque interruption: the pre-shift torque reference is at least this, N m (so a
    /// shift from near-zero torque does not get a threshold of noise).
    pub interruption_floor_n_m: f64,
    /// Corner frequency of the first-order low-pass the vehicle acceleration goes through
    /// before it is differentiated into jerk, Hz.
    pub accel_filter_hz: f64,
    /// Time after a shift ends over which its jerk and acceleration change are still
    /// evaluated (the driveline settles after the clutch closes), s.
    pub settling_tail_s: f64,
    /// Shifts whose metrics are kept (allocated at start-up); later shifts are only counted.
    pub shift_capacity: usize,
}

impl Default for QualitySettings {
    fn default() -> Self {
        Self {
            interruption_fraction: 0.1,
            interruption_floor_n_m: 20.0,
            accel_filter_hz: 10.0,
            settling_tail_s: 0.5,
            // An FTP-75 cycle has a few hundred shifts at most.
            shift_capacity: 1024,
        }
    }
}

/// A [`QualitySettings`] value is out of range.
#[derive(Clone, Copy, Debug, Error, PartialEq)]
#[error("shift quality setting {key} = {value}: {rule}")]
pub struct QualitySettingsError {
    /// The setting.
    pub key: &'static str,
    /// Its value.
    pub value: f64,
    /// What it must be.
    pub rule: &'static str,
}

impl QualitySettings {
    /// Checks every setting; the error names it.
    pub fn validate(&self) -> Result<(), QualitySettingsError> {
        let check = |key, value: f64, ok: bool, rule| {
            if ok && value.is_finite() {
                Ok(())
            } else {
                Err(QualitySettingsError { key, value, rule })
            }
        };
        let f = self.interruption_fraction;
        check(
            "interruption_fraction",
            f,
            f > 0.0 && f <= 1.0,
            "must be in (0, 1]",
        )?;
        let floor = self.interruption_floor_n_m;
        check(
            "interruption_floor_n_m",
            floor,
            floor >= 0.0,
            "must be >= 0",
        )?;
        let hz = self.accel_filter_hz;
        check("accel_filter_hz", hz, hz > 0.0, "must be > 0")?;
        let tail = self.settling_tail_s;
        check("settling_tail_s", tail, tail >= 0.0, "must be >= 0")
    }
}

/// How a shift ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ShiftOutcome {
    /// Back to idle with the target gear engaged.
    Completed,
    /// Back to idle, but the engaged gear is not the target gear.
    EndedInWrongGear,
    /// The sequencer aborted the shift.
    Aborted,
    /// The run ended during the shift.
    Unfinished,
}

/// One value per moving phase of a shift.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PhaseValues<T> {
    /// Opening the clutch (clutch actuator).
    pub clutch_disengage: T,
    /// Old gear's sleeve to neutral (shift actuator).
    pub shift_out: T,
    /// Selector to the new gate (select actuator).
    pub select: T,
    /// Sleeve into the new gear (shift actuator).
    pub shift_in: T,
    /// Closing the clutch (clutch actuator).
    pub clutch_engage: T,
}

impl<T> PhaseValues<T> {
    /// The value of the moving phase `phase`, `None` for `Idle` and `Aborted`.
    pub fn get(&self, phase: ShiftPhase) -> Option<&T> {
        match phase {
            ShiftPhase::ClutchDisengage => Some(&self.clutch_disengage),
            ShiftPhase::ShiftOut => Some(&self.shift_out),
            ShiftPhase::Select => Some(&self.select),
            ShiftPhase::ShiftIn => Some(&self.shift_in),
            ShiftPhase::ClutchEngage => Some(&self.clutch_engage),
            ShiftPhase::Idle | ShiftPhase::Aborted => None,
        }
    }

    /// The value of the moving phase `phase`, mutable.
    pub fn get_mut(&mut self, phase: ShiftPhase) -> Option<&mut T> {
        match phase {
            ShiftPhase::ClutchDisengage => Some(&mut self.clutch_disengage),
            ShiftPhase::ShiftOut => Some(&mut self.shift_out),
            ShiftPhase::Select => Some(&mut self.select),
            ShiftPhase::ShiftIn => Some(&mut self.shift_in),
            ShiftPhase::ClutchEngage => Some(&mut self.clutch_engage),
            ShiftPhase::Idle | ShiftPhase::Aborted => None,
        }
    }

    /// The values with their phases, in shift order.
    pub fn named(&self) -> [(ShiftPhase, &T); 5] {
        SHIFT_SEQUENCE.map(|phase| match phase {
            ShiftPhase::ShiftOut => (phase, &self.shift_out),
            ShiftPhase::Select => (phase, &self.select),
            ShiftPhase::ShiftIn => (phase, &self.shift_in),
            ShiftPhase::ClutchEngage => (phase, &self.clutch_engage),
            _ => (phase, &self.clutch_disengage),
        })
    }

    /// A set with `f(phase)` for each moving phase.
    fn from_fn(mut f: impl FnMut(ShiftPhase) -> T) -> Self {
        Self {
            clutch_disengage: f(ShiftPhase::ClutchDisengage),
            shift_out: f(ShiftPhase::ShiftOut),
            select: f(ShiftPhase::Select),
            shift_in: f(ShiftPhase::ShiftIn),
            clutch_engage: f(ShiftPhase::ClutchEngage),
        }
    }
}

/// The quality metrics of one shift. "Over the shift" means the ticks from its first moving
/// tick to its last one (see the module docs); every peak is a magnitude (>= 0).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShiftQuality {
    /// Start of the shift's first tick, s.
    pub start_s: f64,
    /// End of the shift's last tick (or of the run, when unfinished), s.
    pub end_s: f64,
    /// Time in the shift, s: the sum of the per-phase durations.
    pub duration_s: f64,
    /// Gear engaged just before the shift started.
    pub from_gear: i32,
    /// Gear the controller was heading for at the shift's first tick.
    pub to_gear: i32,
    /// Gear engaged at the end of the shift's last tick.
    pub end_gear: i32,
    /// How the shift ended.
    pub outcome: ShiftOutcome,
    /// Time spent in each phase, s (the sum of its ticks; 0 for a phase never reached).
    pub phase_durations_s: PhaseValues<f64>,
    /// `|T_cl|` just before the shift started (end of the last tick before it), N m.
    pub pre_shift_clutch_torque_n_m: f64,
    /// Torque-source drive torque just before the shift started, N m.
    pub pre_shift_drive_torque_n_m: f64,
    /// The interruption threshold: `interruption_fraction × max(pre-shift |T_cl|,
    /// interruption_floor_n_m)`, N m.
    pub interruption_threshold_n_m: f64,
    /// **Torque-interruption time**, s: the total time over the shift during which the
    /// clutch torque magnitude `|T_cl|` is below [`ShiftQuality::interruption_threshold_n_m`]
    /// (whether or not in one stretch).
    pub torque_interruption_s: f64,
    /// **Peak jerk**, m/s³: the largest `|da_f/dt|` over the shift and its settling tail,
    /// where `a_f` is the vehicle acceleration (speed difference per tick / `dt`) passed
    /// through a first-order low-pass of corner `accel_filter_hz` (exact discretization
    /// `a_f += (1 − e^(−2π f_c dt)) (a − a_f)`) and `da_f/dt` its difference per tick / `dt`.
    pub peak_jerk_mps3: f64,
    /// **Peak acceleration change**, m/s²: the largest `|a_f − a_f,0|` over the shift and
    /// its settling tail, `a_f,0` being the filtered acceleration just before the shift.
    pub peak_accel_change_mps2: f64,
    /// Peak jerk over the clutch-engage ticks from the first one on which the clutch
    /// carries torque, m/s³ (target: <= 10 m/s³). The fill to the kiss point before it
    /// transmits nothing; what rings there is the dog teeth's impact, in
    /// [`ShiftQuality::peak_jerk_mps3`].
    pub clutch_engage_peak_jerk_mps3: f64,
    /// Peak acceleration change over the same ticks, m/s².
    pub clutch_engage_peak_accel_change_mps2: f64,
    /// Settling tail actually evaluated after the shift, s: `settling_tail_s`, or less when
    /// the next shift or the end of the run came first.
    pub settling_tail_s: f64,
    /// **Clutch friction energy**, J: `∑ |T_cl · slip| dt` over the shift (the heat the
    /// clutch faces take).
    pub clutch_friction_energy_j: f64,
    /// **Synchronizing time**, s: the time during shift-in that the active sleeve is
    /// synchronizing (ring contact, speeds not yet matched).
    pub sync_time_s: f64,
    /// **Peak synchronizer axial force**, N: the largest axial cone force of the active
    /// sleeve over the shift.
    pub peak_sync_axial_force_n: f64,
    /// **Ring contact speed**, m/s: `|v|` of the active sleeve on the tick before it first
    /// meets the blocker ring in shift-in (0 if it never did, e.g. no slip to remove): how
    /// hard the sleeve hit the ring (the TCU's approach aims at
    /// `sequencer.approach.speed_m_per_s`).
    #[serde(default)]
    pub ring_contact_speed_m_s: f64,
    /// **Overshoot** of each phase's primary actuator, m: how far it went past its
    /// reference in the direction of travel, `max(0, max_k d·(x_k − r_k))` over the phase's
    /// ticks, with `d = sign(r_last − x_0)`, `x_0` its position when the phase began and
    /// `r_last` its last reference in the phase (0 when it did not have to move, or the
    /// phase was not reached; the largest value if a phase ran more than once).
    pub overshoot_m: PhaseValues<f64>,
    /// **Peak motor speed** `[clutch, select, shift]`, rad/s: the largest `|w|` of each motor
    /// over the shift's ticks (the plant's true speed, to set beside a controller's speed
    /// limit).
    pub peak_motor_speed_rad_s: [f64; ACTUATORS],
    /// **Dog clashes** during the shift: the plant's ratchets of the sleeve over the dog
    /// teeth (re-synchronizations included).
    pub dog_clashes: u64,
}

/// Median, 95th percentile and maximum of one metric over shifts.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MetricStats {
    /// Median (the mean of the two middle values for an even count).
    pub median: f64,
    /// 95th percentile, nearest rank: the `ceil(0.95 n)`-th smallest value.
    pub p95: f64,
    /// Largest value.
    pub max: f64,
}

impl MetricStats {
    /// The statistics of `values` (sorted in place), `None` when empty.
    fn of(values: &mut [f64]) -> Option<Self> {
        values.sort_by(f64::total_cmp);
        let n = values.len();
        let max = *values.last()?;
        let median = if n % 2 == 1 {
            values[n / 2]
        } else {
            0.5 * (values[n / 2 - 1] + values[n / 2])
        };
        // ceil(0.95 n) in integers, 1..=n for n >= 1.
        let rank = (95 * n).div_ceil(100).clamp(1, n);
        Some(Self {
            median,
            p95: values[rank - 1],
            max,
        })
    }
}

/// The shifts of a run in figures. The counts cover every shift; the statistics cover the
/// **completed** shifts whose metrics were kept (an aborted or unfinished shift's sums are
/// partial; its own figures are in [`ShiftQualityReport::shifts`]); `None` when there is none.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct QualitySummary {
    /// Shifts started.
    pub shifts: u64,
    /// Shifts completed.
    pub completed: u64,
    /// Shifts that ended in another gear than their target.
    pub ended_in_wrong_gear: u64,
    /// Shifts aborted.
    pub aborted: u64,
    /// Shifts still running at the end of the run.
    pub unfinished: u64,
    /// Shifts the statistics below are over.
    pub shifts_in_statistics: u64,
    /// Shift duration, s.
    pub duration_s: Option<MetricStats>,
    /// Phase durations, s.
    pub phase_durations_s: PhaseValues<Option<MetricStats>>,
    /// Torque-interruption time, s.
    pub torque_interruption_s: Option<MetricStats>,
    /// Peak jerk over shift + settling tail, m/s³.
    pub peak_jerk_mps3: Option<MetricStats>,
    /// Peak acceleration change over shift + settling tail, m/s².
    pub peak_accel_change_mps2: Option<MetricStats>,
    /// Peak jerk during clutch engagement, m/s³.
    pub clutch_engage_peak_jerk_mps3: Option<MetricStats>,
    /// Peak acceleration change during clutch engagement, m/s².
    pub clutch_engage_peak_accel_change_mps2: Option<MetricStats>,
    /// Clutch friction energy, J.
    pub clutch_friction_energy_j: Option<MetricStats>,
    /// Synchronizing time, s.
    pub sync_time_s: Option<MetricStats>,
    /// Peak synchronizer axial force, N.
    pub peak_sync_axial_force_n: Option<MetricStats>,
    /// Ring contact speed, m/s.
    #[serde(default)]
    pub ring_contact_speed_m_s: Option<MetricStats>,
    /// Overshoot of each phase's primary actuator, m.
    pub overshoot_m: PhaseValues<Option<MetricStats>>,
    /// Peak motor speed `[clutch, select, shift]`, rad/s.
    pub peak_motor_speed_rad_s: [Option<MetricStats>; ACTUATORS],
    /// Dog clashes per shift.
    pub dog_clashes: Option<MetricStats>,
    /// Dog clashes of every shift, aborted, ended in a wrong gear and unfinished ones and
    /// those whose metrics were not kept included (the statistics above cover completed
    /// shifts only).
    #[serde(default)]
    pub dog_clashes_total: u64,
}

/// The `shift_quality` section of the reports.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShiftQualityReport {
    /// The parameters the metrics were computed with.
    pub settings: QualitySettings,
    /// Counts and statistics over the run.
    pub summary: QualitySummary,
    /// Every shift whose metrics were kept, in order.
    pub shifts: Vec<ShiftQuality>,
    /// Shifts beyond [`QualitySettings::shift_capacity`]: counted, metrics not kept.
    pub shifts_not_recorded: u64,
    /// Samples ignored for a negative or non-finite `dt_s`.
    pub samples_ignored: u64,
}

/// The values of the last sample, which a starting shift or phase refers to.
#[derive(Clone, Copy, Debug)]
struct Previous {
    clutch_torque_n_m: f64,
    drive_torque_n_m: f64,
    engaged_gear: i32,
    dog_clashes: u64,
    position_m: [f64; ACTUATORS],
    /// Filtered acceleration at that sample, once there is one.
    accel_mps2: Option<f64>,
}

/// First-order low-pass of the vehicle acceleration and its derivative.
#[derive(Clone, Copy, Debug)]
struct AccelFilter {
    corner_hz: f64,
    /// `dt` the cached `alpha` belongs to (the tick is fixed, so `exp` runs once).
    alpha_dt_s: f64,
    alpha: f64,
    last_speed_mps: Option<f64>,
    filtered_mps2: Option<f64>,
}

/// Filtered acceleration and, from the second tick on, its derivative.
#[derive(Clone, Copy, Debug)]
struct Motion {
    accel_mps2: f64,
    jerk_mps3: Option<f64>,
}

impl AccelFilter {
    fn new(corner_hz: f64) -> Self {
        Self {
            corner_hz,
            alpha_dt_s: f64::NAN,
            alpha: 1.0,
            last_speed_mps: None,
            filtered_mps2: None,
        }
    }

    /// Remembers a speed without a tick (the start-of-run state).
    fn seed(&mut self, speed_mps: f64) {
        if speed_mps.is_finite() {
            self.last_speed_mps = Some(speed_mps);
        }
    }

    /// One tick of length `dt_s > 0` ending at `speed_mps`. A speed that is not finite
    /// leaves the filter as it was (nothing to differentiate).
    fn update(&mut self, speed_mps: f64, dt_s: f64) -> Option<Motion> {
        if !speed_mps.is_finite() {
            return None;
        }
        let last = self.last_speed_mps.replace(speed_mps)?;
        let raw = (speed_mps - last) / dt_s;
        if dt_s.to_bits() != self.alpha_dt_s.to_bits() {
            self.alpha_dt_s = dt_s;
            self.alpha = -(-2.0 * std::f64::consts::PI * self.corner_hz * dt_s).exp_m1();
        }
        let Some(before) = self.filtered_mps2 else {
            // The first acceleration starts the filter: no step from an assumed zero.
            self.filtered_mps2 = Some(raw);
            return Some(Motion {
                accel_mps2: raw,
                jerk_mps3: None,
            });
        };
        let after = before + self.alpha * (raw - before);
        self.filtered_mps2 = Some(after);
        Some(Motion {
            accel_mps2: after,
            jerk_mps3: Some((after - before) / dt_s),
        })
    }
}

/// The phase running inside an open shift, for its overshoot.
#[derive(Clone, Copy, Debug)]
struct OpenPhase {
    phase: ShiftPhase,
    /// Its primary actuator's position when the phase began, m.
    start_position_m: f64,
    /// Largest `x − r` and `r − x` so far, m.
    max_above_m: f64,
    max_below_m: f64,
    /// Its reference at the last tick, m.
    last_reference_m: f64,
}

impl OpenPhase {
    fn new(phase: ShiftPhase, previous_position_m: &[f64; ACTUATORS]) -> Self {
        let start = phase
            .primary_actuator()
            .and_then(|a| previous_position_m.get(a).copied())
            .unwrap_or(f64::NAN);
        Self {
            phase,
            start_position_m: start,
            max_above_m: f64::NEG_INFINITY,
            max_below_m: f64::NEG_INFINITY,
            last_reference_m: f64::NAN,
        }
    }

    fn observe(&mut self, sample: &QualitySample) {
        let Some(a) = self.phase.primary_actuator() else {
            return;
        };
        let (Some(&x), Some(&r)) = (sample.position_m.get(a), sample.reference_m.get(a)) else {
            return;
        };
        if !self.start_position_m.is_finite() {
            // No earlier position (the shift opened on the very first sample).
            self.start_position_m = x;
        }
        if x.is_finite() && r.is_finite() {
            self.max_above_m = self.max_above_m.max(x - r);
            self.max_below_m = self.max_below_m.max(r - x);
            self.last_reference_m = r;
        }
    }

    /// The phase's overshoot, m (>= 0).
    fn overshoot_m(&self) -> f64 {
        let travel = self.last_reference_m - self.start_position_m;
        let past = if travel > 0.0 {
            self.max_above_m
        } else if travel < 0.0 {
            self.max_below_m
        } else {
            // Did not have to move (or no finite values): nothing to overshoot.
            0.0
        };
        past.max(0.0)
    }
}

/// A shift being observed.
#[derive(Clone, Copy, Debug)]
struct OpenShift {
    record: ShiftQuality,
    phase: OpenPhase,
    dog_clashes_at_start: u64,
    accel_at_start_mps2: Option<f64>,
    /// The active sleeve's speed on the last tick, m/s.
    sleeve_speed_m_s: f64,
    /// The sleeve has met the ring in this shift's shift-in.
    ring_met: bool,
    /// The clutch has carried torque in this shift's clutch-engage.
    clutch_engaging: bool,
}

impl OpenShift {
    fn open(
        sample: &QualitySample,
        previous: Option<&Previous>,
        settings: &QualitySettings,
    ) -> Self {
        let (torque, drive, gear, clashes, position, accel) = match previous {
            Some(p) => (
                p.clutch_torque_n_m,
                p.drive_torque_n_m,
                p.engaged_gear,
                p.dog_clashes,
                p.position_m,
                p.accel_mps2,
            ),
            // No earlier state: the plant's counter starts at 0, the rest from this tick.
            None => (
                sample.clutch_torque_n_m,
                sample.drive_torque_n_m,
                sample.engaged_gear,
                0,
                [f64::NAN; ACTUATORS],
                None,
            ),
        };
        let torque = finite_or_zero(torque).abs();
        let threshold =
            settings.interruption_fraction * torque.max(settings.interruption_floor_n_m);
        let start_s = sample.time_s - sample.dt_s;
        Self {
            record: ShiftQuality {
                start_s,
                end_s: start_s,
                duration_s: 0.0,
                from_gear: gear,
                to_gear: sample.target_gear,
                end_gear: gear,
                outcome: ShiftOutcome::Unfinished,
                phase_durations_s: PhaseValues::default(),
                pre_shift_clutch_torque_n_m: torque,
                pre_shift_drive_torque_n_m: finite_or_zero(drive),
                interruption_threshold_n_m: threshold,
                torque_interruption_s: 0.0,
                peak_jerk_mps3: 0.0,
                peak_accel_change_mps2: 0.0,
                clutch_engage_peak_jerk_mps3: 0.0,
                clutch_engage_peak_accel_change_mps2: 0.0,
                settling_tail_s: 0.0,
                clutch_friction_energy_j: 0.0,
                sync_time_s: 0.0,
                peak_sync_axial_force_n: 0.0,
                ring_contact_speed_m_s: 0.0,
                overshoot_m: PhaseValues::default(),
                peak_motor_speed_rad_s: [0.0; ACTUATORS],
                dog_clashes: 0,
            },
            phase: OpenPhase::new(sample.phase, &position),
            dog_clashes_at_start: clashes,
            accel_at_start_mps2: accel,
            sleeve_speed_m_s: finite_or_zero(sample.sleeve_speed_m_s),
            ring_met: false,
            clutch_engaging: false,
        }
    }

    /// Takes one tick of the shift (its phase is a moving one).
    fn observe(
        &mut self,
        sample: &QualitySample,
        motion: Option<Motion>,
        previous_position_m: &[f64; ACTUATORS],
    ) {
        if sample.phase != self.phase.phase {
            self.close_phase();
            self.phase = OpenPhase::new(sample.phase, previous_position_m);
        }
        self.phase.observe(sample);
        let dt = sample.dt_s;
        let r = &mut self.record;
        r.end_s = sample.time_s;
        r.duration_s += dt;
        r.end_gear = sample.engaged_gear;
        if let Some(d) = r.phase_durations_s.get_mut(sample.phase) {
            *d += dt;
        }
        let torque = sample.clutch_torque_n_m.abs();
        if torque < r.interruption_threshold_n_m {
            r.torque_interruption_s += dt;
        }
        let power = (sample.clutch_torque_n_m * sample.clutch_slip_rad_s).abs();
        if power.is_finite() {
            r.clutch_friction_energy_j += power * dt;
        }
        if sample.phase == ShiftPhase::ShiftIn && sample.synchronizing {
            if !self.ring_met {
                self.ring_met = true;
                r.ring_contact_speed_m_s = self.sleeve_speed_m_s.abs();
            }
            r.sync_time_s += dt;
        }
        if sample.sleeve_speed_m_s.is_finite() {
            self.sleeve_speed_m_s = sample.sleeve_speed_m_s;
        }
        r.peak_sync_axial_force_n = r
            .peak_sync_axial_force_n
            .max(sample.sync_axial_force_n.abs());
        for (peak, w) in r
            .peak_motor_speed_rad_s
            .iter_mut()
            .zip(sample.motor_speed_rad_s)
        {
            if w.is_finite() {
                *peak = peak.max(w.abs());
            }
        }
        r.dog_clashes = sample.dog_clashes.saturating_sub(self.dog_clashes_at_start);
        // The engagement's jerk is the clutch's from its first torque on: the dog teeth's
        // impact when the sleeve enters the gear can still ring while the clutch fills to
        // its kiss point, and belongs to the shift's peak jerk, not the engagement's.
        if sample.phase == ShiftPhase::ClutchEngage && sample.clutch_torque_n_m.abs() > 0.0 {
            self.clutch_engaging = true;
        }
        if let Some((jerk, change)) = self.motion_peaks(motion) {
            let r = &mut self.record;
            r.peak_jerk_mps3 = r.peak_jerk_mps3.max(jerk);
            r.peak_accel_change_mps2 = r.peak_accel_change_mps2.max(change);
            if sample.phase == ShiftPhase::ClutchEngage && self.clutch_engaging {
                r.clutch_engage_peak_jerk_mps3 = r.clutch_engage_peak_jerk_mps3.max(jerk);
                r.clutch_engage_peak_accel_change_mps2 =
                    r.clutch_engage_peak_accel_change_mps2.max(change);
            }
        }
    }

    /// `|jerk|` (0 before the filter has two values) and `|a_f − a_f,0|` of a tick.
    fn motion_peaks(&mut self, motion: Option<Motion>) -> Option<(f64, f64)> {
        let m = motion?;
        let start = *self.accel_at_start_mps2.get_or_insert(m.accel_mps2);
        Some((
            m.jerk_mps3.map_or(0.0, f64::abs),
            (m.accel_mps2 - start).abs(),
        ))
    }

    fn close_phase(&mut self) {
        let overshoot = self.phase.overshoot_m();
        if let Some(o) = self.record.overshoot_m.get_mut(self.phase.phase) {
            *o = o.max(overshoot);
        }
    }

    /// The record with the running phase closed and `outcome`.
    fn finished(mut self, outcome: ShiftOutcome) -> ShiftQuality {
        self.close_phase();
        self.record.outcome = outcome;
        self.record
    }
}

/// A shift that has ended, still taking jerk and acceleration change over its tail.
#[derive(Clone, Copy, Debug)]
struct SettlingShift {
    record: ShiftQuality,
    accel_at_start_mps2: Option<f64>,
}

impl SettlingShift {
    /// Takes one tick after the shift; returns whether the tail is complete.
    fn observe(&mut self, dt_s: f64, motion: Option<Motion>, tail_s: f64) -> bool {
        self.record.settling_tail_s += dt_s;
        if let Some(m) = motion {
            let start = *self.accel_at_start_mps2.get_or_insert(m.accel_mps2);
            let r = &mut self.record;
            r.peak_jerk_mps3 = r.peak_jerk_mps3.max(m.jerk_mps3.map_or(0.0, f64::abs));
            r.peak_accel_change_mps2 = r.peak_accel_change_mps2.max((m.accel_mps2 - start).abs());
        }
        // Half a tick of slack: the tail is a whole number of ticks whatever the rounding
        // of the sum.
        self.record.settling_tail_s + 0.5 * dt_s >= tail_s
    }
}

fn finite_or_zero(x: f64) -> f64 {
    if x.is_finite() { x } else { 0.0 }
}

/// Folds plant ticks into per-shift quality metrics. See the module docs.
#[derive(Clone, Debug)]
pub struct ShiftQualityMonitor {
    settings: QualitySettings,
    shifts: Vec<ShiftQuality>,
    shifts_not_recorded: u64,
    /// Dog clashes of the shifts not recorded.
    clashes_not_recorded: u64,
    samples_ignored: u64,
    completed: u64,
    ended_in_wrong_gear: u64,
    aborted: u64,
    open: Option<OpenShift>,
    settling: Option<SettlingShift>,
    previous: Option<Previous>,
    filter: AccelFilter,
}

impl Default for ShiftQualityMonitor {
    /// A monitor with [`QualitySettings::default`] (valid by construction).
    fn default() -> Self {
        Self::with_valid_settings(QualitySettings::default())
    }
}

impl ShiftQualityMonitor {
    /// A monitor with room for `settings.shift_capacity` shifts (allocated here).
    pub fn new(settings: QualitySettings) -> Result<Self, QualitySettingsError> {
        settings.validate()?;
        Ok(Self::with_valid_settings(settings))
    }

    fn with_valid_settings(settings: QualitySettings) -> Self {
        Self {
            settings,
            shifts: Vec::with_capacity(settings.shift_capacity),
            shifts_not_recorded: 0,
            clashes_not_recorded: 0,
            samples_ignored: 0,
            completed: 0,
            ended_in_wrong_gear: 0,
            aborted: 0,
            open: None,
            settling: None,
            previous: None,
            filter: AccelFilter::new(settings.accel_filter_hz),
        }
    }

    /// The settings in force.
    pub fn settings(&self) -> &QualitySettings {
        &self.settings
    }

    /// Whether a shift is open now.
    pub fn in_shift(&self) -> bool {
        self.open.is_some()
    }

    /// Shifts finished so far whose metrics were kept (a shift's record is kept once its
    /// settling tail is over).
    pub fn shifts(&self) -> &[ShiftQuality] {
        &self.shifts
    }

    /// Takes the next tick. Allocation-free, never panics.
    pub fn observe(&mut self, sample: &QualitySample) {
        let dt = sample.dt_s;
        if !(dt.is_finite() && dt >= 0.0) {
            self.samples_ignored += 1;
            return;
        }
        if dt == 0.0 {
            self.filter.seed(sample.vehicle_speed_mps);
            self.remember(sample, self.previous.and_then(|p| p.accel_mps2));
            return;
        }
        let motion = self.filter.update(sample.vehicle_speed_mps, dt);
        let previous_position = self
            .previous
            .map_or([f64::NAN; ACTUATORS], |p| p.position_m);
        let moving = sample.phase.is_shifting();
        if let Some(mut open) = self.open.take() {
            if moving {
                open.observe(sample, motion, &previous_position);
                self.open = Some(open);
            } else {
                let outcome = if sample.phase == ShiftPhase::Aborted {
                    ShiftOutcome::Aborted
                } else if open.record.end_gear == open.record.to_gear {
                    ShiftOutcome::Completed
                } else {
                    ShiftOutcome::EndedInWrongGear
                };
                let accel_at_start_mps2 = open.accel_at_start_mps2;
                let record = open.finished(outcome);
                self.count(outcome);
                let mut settling = SettlingShift {
                    record,
                    accel_at_start_mps2,
                };
                // This tick is the first of the tail.
                if self.settings.settling_tail_s <= 0.0
                    || settling.observe(dt, motion, self.settings.settling_tail_s)
                {
                    self.keep(settling.record);
                } else {
                    self.settling = Some(settling);
                }
            }
        } else if moving {
            if let Some(settling) = self.settling.take() {
                // The next shift cuts the tail short.
                self.keep(settling.record);
            }
            let mut open = OpenShift::open(sample, self.previous.as_ref(), &self.settings);
            open.observe(sample, motion, &previous_position);
            self.open = Some(open);
        } else if let Some(mut settling) = self.settling.take() {
            if settling.observe(dt, motion, self.settings.settling_tail_s) {
                self.keep(settling.record);
            } else {
                self.settling = Some(settling);
            }
        }
        let accel = motion
            .map(|m| m.accel_mps2)
            .or(self.previous.and_then(|p| p.accel_mps2));
        self.remember(sample, accel);
    }

    fn remember(&mut self, sample: &QualitySample, accel_mps2: Option<f64>) {
        self.previous = Some(Previous {
            clutch_torque_n_m: sample.clutch_torque_n_m,
            drive_torque_n_m: sample.drive_torque_n_m,
            engaged_gear: sample.engaged_gear,
            dog_clashes: sample.dog_clashes,
            position_m: sample.position_m,
            accel_mps2,
        });
    }

    fn count(&mut self, outcome: ShiftOutcome) {
        match outcome {
            ShiftOutcome::Completed => self.completed += 1,
            ShiftOutcome::EndedInWrongGear => self.ended_in_wrong_gear += 1,
            ShiftOutcome::Aborted => self.aborted += 1,
            ShiftOutcome::Unfinished => {}
        }
    }

    /// Keeps a finished record if there is room (never grows the vector).
    fn keep(&mut self, record: ShiftQuality) {
        if self.shifts.len() < self.shifts.capacity() {
            self.shifts.push(record);
        } else {
            self.shifts_not_recorded += 1;
            self.clashes_not_recorded += record.dog_clashes;
        }
    }

    /// The report so far: the finished shifts, a shift still in its settling tail (with the
    /// tail evaluated so far) and a shift still open (as [`ShiftOutcome::Unfinished`]).
    /// Allocates; call it at the end of the run.
    pub fn report(&self) -> ShiftQualityReport {
        let mut shifts = self.shifts.clone();
        let mut not_recorded = self.shifts_not_recorded;
        let mut clashes_not_recorded = self.clashes_not_recorded;
        let room = self.settings.shift_capacity;
        let pending = [
            self.settling.map(|s| s.record),
            self.open.map(|o| o.finished(ShiftOutcome::Unfinished)),
        ];
        for record in pending.into_iter().flatten() {
            if shifts.len() < room {
                shifts.push(record);
            } else {
                not_recorded += 1;
                clashes_not_recorded += record.dog_clashes;
            }
        }
        let unfinished = u64::from(self.open.is_some());
        let mut summary = self.summarize(&shifts, not_recorded, unfinished);
        summary.dog_clashes_total =
            shifts.iter().map(|s| s.dog_clashes).sum::<u64>() + clashes_not_recorded;
        ShiftQualityReport {
            settings: self.settings,
            summary,
            shifts,
            shifts_not_recorded: not_recorded,
            samples_ignored: self.samples_ignored,
        }
    }

    fn summarize(
        &self,
        shifts: &[ShiftQuality],
        not_recorded: u64,
        unfinished: u64,
    ) -> QualitySummary {
        let completed: Vec<&ShiftQuality> = shifts
            .iter()
            .filter(|s| s.outcome == ShiftOutcome::Completed)
            .collect();
        let stats = |f: &dyn Fn(&ShiftQuality) -> f64| {
            let mut values: Vec<f64> = completed.iter().map(|s| f(s)).collect();
            MetricStats::of(&mut values)
        };
        let per_phase = |f: &dyn Fn(&ShiftQuality) -> PhaseValues<f64>| {
            PhaseValues::from_fn(|phase| {
                let mut values: Vec<f64> = completed
                    .iter()
                    .filter_map(|s| f(s).get(phase).copied())
                    .collect();
                MetricStats::of(&mut values)
            })
        };
        QualitySummary {
            shifts: shifts.len() as u64 + not_recorded,
            completed: self.completed,
            ended_in_wrong_gear: self.ended_in_wrong_gear,
            aborted: self.aborted,
            unfinished,
            shifts_in_statistics: completed.len() as u64,
            duration_s: stats(&|s| s.duration_s),
            phase_durations_s: per_phase(&|s| s.phase_durations_s),
            torque_interruption_s: stats(&|s| s.torque_interruption_s),
            peak_jerk_mps3: stats(&|s| s.peak_jerk_mps3),
            peak_accel_change_mps2: stats(&|s| s.peak_accel_change_mps2),
            clutch_engage_peak_jerk_mps3: stats(&|s| s.clutch_engage_peak_jerk_mps3),
            clutch_engage_peak_accel_change_mps2: stats(&|s| {
                s.clutch_engage_peak_accel_change_mps2
            }),
            clutch_friction_energy_j: stats(&|s| s.clutch_friction_energy_j),
            sync_time_s: stats(&|s| s.sync_time_s),
            peak_sync_axial_force_n: stats(&|s| s.peak_sync_axial_force_n),
            ring_contact_speed_m_s: stats(&|s| s.ring_contact_speed_m_s),
            overshoot_m: per_phase(&|s| s.overshoot_m),
            peak_motor_speed_rad_s: std::array::from_fn(|a| {
                stats(&|s| s.peak_motor_speed_rad_s[a])
            }),
            dog_clashes: stats(&|s| s.dog_clashes as f64),
            dog_clashes_total: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::{CLUTCH, SELECT, SHIFT};

    const DT: f64 = 1e-3;

    /// A synthetic plant: ticks of `DT` fed to a monitor, the sample edited per tick.
    struct Stream {
        monitor: ShiftQualityMonitor,
        sample: QualitySample,
        tick: u64,
    }

    impl Stream {
        /// Cruising in 1st at 10 m/s, 100 N m through the stuck clutch, heading for 2nd.
        fn new(settings: QualitySettings) -> Self {
            let sample = QualitySample {
                time_s: 0.0,
                dt_s: 0.0,
                phase: ShiftPhase::Idle,
                target_gear: 2,
                engaged_gear: 1,
                vehicle_speed_mps: 10.0,
                clutch_torque_n_m: 100.0,
                clutch_slip_rad_s: 0.0,
                drive_torque_n_m: 105.0,
                sync_axial_force_n: 0.0,
                synchronizing: false,
                sleeve_speed_m_s: 0.0,
                position_m: [0.01, 0.0, 0.0098],
                reference_m: [0.01, 0.0, 0.0098],
                motor_speed_rad_s: [0.0; ACTUATORS],
                dog_clashes: 0,
            };
            let mut monitor = ShiftQualityMonitor::new(settings).expect("settings");
            monitor.observe(&sample);
            Self {
                monitor,
                sample,
                tick: 0,
            }
        }

        /// Time at the end of the last tick, s.
        fn now(&self) -> f64 {
            self.tick as f64 * DT
        }

        /// `ticks` ticks in `phase`; `edit` sets the state at the end of each (it gets the
        /// end time).
        fn run(
            &mut self,
            ticks: u64,
            phase: ShiftPhase,
            mut edit: impl FnMut(&mut QualitySample, f64),
        ) {
            for _ in 0..ticks {
                self.tick += 1;
                let now = self.now();
                self.sample.time_s = now;
                self.sample.dt_s = DT;
                self.sample.phase = phase;
                edit(&mut self.sample, now);
                self.monitor.observe(&self.sample);
            }
        }

        /// A whole 1 -> 2 shift, `ticks` per phase, the state otherwise unchanged (the new
        /// gear engages in shift-in).
        fn shift(&mut self, ticks: u64) {
            self.run(ticks, ShiftPhase::ClutchDisengage, |_, _| {});
            self.run(ticks, ShiftPhase::ShiftOut, |s, _| s.engaged_gear = 0);
            self.run(ticks, ShiftPhase::Select, |_, _| {});
            self.run(ticks, ShiftPhase::ShiftIn, |s, _| s.engaged_gear = 2);
            self.run(ticks, ShiftPhase::ClutchEngage, |_, _| {});
        }

        fn idle(&mut self, ticks: u64) {
            self.run(ticks, ShiftPhase::Idle, |_, _| {});
        }
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn a_shift_from_idle_back_to_idle_is_completed_with_its_phase_times() {
        let mut s = Stream::new(QualitySettings::default());
        s.idle(100);
        s.shift(50);
        s.idle(1000);
        let report = s.monitor.report();
        assert_eq!(report.shifts.len(), 1);
        let q = &report.shifts[0];
        assert_eq!(q.outcome, ShiftOutcome::Completed);
        assert_eq!((q.from_gear, q.to_gear, q.end_gear), (1, 2, 2));
        assert!(close(q.start_s, 0.1, 1e-12), "{}", q.start_s);
        assert!(close(q.end_s, 0.35, 1e-12), "{}", q.end_s);
        assert!(close(q.duration_s, 0.25, 1e-9));
        for (name, d) in q.phase_durations_s.named() {
            assert!(close(*d, 0.05, 1e-9), "{name}: {d}");
        }
        assert!(close(q.settling_tail_s, 0.5, 1e-9), "{}", q.settling_tail_s);
        assert_eq!(q.dog_clashes, 0);
        let sum = &report.summary;
        assert_eq!((sum.shifts, sum.completed, sum.aborted), (1, 1, 0));
        assert_eq!((sum.unfinished, sum.shifts_in_statistics), (0, 1));
        let d = sum.duration_s.expect("stats");
        assert_eq!(
            (d.median, d.p95, d.max),
            (q.duration_s, q.duration_s, q.duration_s)
        );
    }

    #[test]
    fn a_torque_dip_below_a_tenth_of_the_pre_shift_torque_is_the_interruption() {
        let mut s = Stream::new(QualitySettings::default());
        s.idle(10);
        // 100 N m before: threshold 10 N m. 120 ticks at 0 N m, 30 at 9.9 (below), the
        // rest at 10 (not below) or more.
        s.run(20, ShiftPhase::ClutchDisengage, |x, _| {
            x.clutch_torque_n_m = 50.0
        });
        s.run(120, ShiftPhase::ShiftOut, |x, _| x.clutch_torque_n_m = 0.0);
        s.run(30, ShiftPhase::Select, |x, _| x.clutch_torque_n_m = -9.9);
        s.run(40, ShiftPhase::ShiftIn, |x, _| {
            x.clutch_torque_n_m = 10.0;
            x.engaged_gear = 2;
        });
        s.run(40, ShiftPhase::ClutchEngage, |x, _| {
            x.clutch_torque_n_m = 100.0
        });
        s.idle(10);
        let q = s.monitor.report().shifts[0];
        assert_eq!(q.pre_shift_clutch_torque_n_m, 100.0);
        assert!(close(q.interruption_threshold_n_m, 10.0, 1e-12));
        assert!(
            close(q.torque_interruption_s, 0.15, 1e-9),
            "{}",
            q.torque_interruption_s
        );
        assert_eq!(q.pre_shift_drive_torque_n_m, 105.0);
    }

    #[test]
    fn a_small_pre_shift_torque_is_raised_to_the_floor() {
        let mut s = Stream::new(QualitySettings::default());
        s.sample.clutch_torque_n_m = 5.0;
        s.idle(10);
        // Without the floor the threshold would be 0.5 N m and 1.5 N m would not count.
        s.run(40, ShiftPhase::ClutchDisengage, |x, _| {
            x.clutch_torque_n_m = 1.5
        });
        s.run(60, ShiftPhase::ShiftOut, |x, _| x.clutch_torque_n_m = 5.0);
        s.idle(10);
        let q = s.monitor.report().shifts[0];
        assert!(close(q.interruption_threshold_n_m, 2.0, 1e-12));
        assert!(
            close(q.torque_interruption_s, 0.04, 1e-9),
            "{}",
            q.torque_interruption_s
        );
        assert_eq!(q.outcome, ShiftOutcome::EndedInWrongGear);
    }

    #[test]
    fn friction_energy_of_constant_torque_and_slip_is_their_product_times_the_time() {
        let mut s = Stream::new(QualitySettings::default());
        // Slip outside the shift is not counted.
        s.run(100, ShiftPhase::Idle, |x, _| x.clutch_slip_rad_s = 30.0);
        s.sample.clutch_slip_rad_s = 0.0;
        s.run(100, ShiftPhase::ClutchDisengage, |x, _| {
            x.clutch_torque_n_m = 50.0;
            x.clutch_slip_rad_s = 10.0;
        });
        // Sign does not matter: the power is dissipated either way.
        s.run(150, ShiftPhase::ClutchEngage, |x, _| {
            x.clutch_torque_n_m = -50.0;
            x.clutch_slip_rad_s = 10.0;
            x.engaged_gear = 2;
        });
        s.run(100, ShiftPhase::Idle, |x, _| x.clutch_slip_rad_s = 30.0);
        let q = s.monitor.report().shifts[0];
        // 50 N m × 10 rad/s × 0.25 s.
        assert!(
            close(q.clutch_friction_energy_j, 125.0, 1e-9),
            "{}",
            q.clutch_friction_energy_j
        );
    }

    #[test]
    fn a_linear_acceleration_ramp_gives_its_jerk_and_acceleration_change() {
        // The speed is quadratic from the shift start: acceleration ramps at J, a jerk
        // step from 0 to J. The filtered jerk converges to J (first order: from below).
        const J: f64 = 2.0;
        let mut s = Stream::new(QualitySettings::default());
        s.idle(200);
        let t0 = s.now();
        let ramp = move |x: &mut QualitySample, t: f64| {
            x.vehicle_speed_mps = 10.0 + 0.5 * J * (t - t0) * (t - t0);
        };
        s.run(100, ShiftPhase::ClutchDisengage, ramp);
        s.run(100, ShiftPhase::ShiftIn, move |x, t| {
            ramp(x, t);
            x.engaged_gear = 2;
        });
        s.run(100, ShiftPhase::ClutchEngage, ramp);
        s.run(2000, ShiftPhase::Idle, ramp);
        let q = s.monitor.report().shifts[0];
        assert!(close(q.peak_jerk_mps3, J, 1e-6), "{}", q.peak_jerk_mps3);
        assert!(q.peak_jerk_mps3 <= J + 1e-9, "no overshoot in first order");
        assert!(close(q.clutch_engage_peak_jerk_mps3, J, 1e-6));
        // The change is evaluated up to the tail's end, 0.8 s after t0, where the filter
        // lags the raw acceleration J (t - dt/2) by J (1 - alpha) dt / alpha.
        let alpha = 1.0 - (-2.0 * std::f64::consts::PI * 10.0 * DT).exp();
        let lag_s = (1.0 - alpha) * DT / alpha;
        let want = J * (0.8 - 0.5 * DT - lag_s);
        assert!(
            close(q.peak_accel_change_mps2, want, 1e-6),
            "{} vs {want}",
            q.peak_accel_change_mps2
        );
        let engage = J * (0.3 - 0.5 * DT - lag_s);
        assert!(close(q.clutch_engage_peak_accel_change_mps2, engage, 1e-6));
        assert!(close(q.settling_tail_s, 0.5, 1e-9));
    }

    #[test]
    fn the_engagement_jerk_starts_with_the_clutch_torque_and_the_dog_impact_stays_in_the_shift() {
        // The dog teeth's impact steps the acceleration at the start of clutch_engage while
        // the clutch still fills (no torque); 100 ticks later, with the clutch carrying
        // torque, the acceleration ramps at J. The impact is the shift's peak jerk, the
        // ramp the engagement's.
        const A: f64 = 1.5;
        const J: f64 = 2.0;
        let mut s = Stream::new(QualitySettings::default());
        s.idle(200);
        s.run(50, ShiftPhase::ClutchDisengage, |x, _| {
            x.clutch_torque_n_m = 0.0
        });
        s.run(50, ShiftPhase::ShiftIn, |x, _| x.engaged_gear = 2);
        let t0 = s.now();
        let step = move |x: &mut QualitySample, t: f64| x.vehicle_speed_mps = 10.0 + A * (t - t0);
        s.run(100, ShiftPhase::ClutchEngage, step);
        let t1 = s.now();
        let ramp = move |x: &mut QualitySample, t: f64| {
            step(x, t);
            x.vehicle_speed_mps += 0.5 * J * (t - t1) * (t - t1);
            x.clutch_torque_n_m = 40.0;
        };
        s.run(100, ShiftPhase::ClutchEngage, ramp);
        s.run(10, ShiftPhase::Idle, ramp);
        let q = s.monitor.report().shifts[0];
        assert_eq!(q.outcome, ShiftOutcome::Completed);
        let alpha = 1.0 - (-2.0 * std::f64::consts::PI * 10.0 * DT).exp();
        assert!(
            close(q.peak_jerk_mps3, alpha * A / DT, 1e-9),
            "{}",
            q.peak_jerk_mps3
        );
        // The impact's own decay after 100 ticks, (1 - alpha)^100 of its peak, is 0.17
        // m/s^3: the engagement sees the ramp's J (from below) and not the impact.
        let e = q.clutch_engage_peak_jerk_mps3;
        assert!(e > 0.9 * J && e <= J + 1e-6, "{e}");
    }

    #[test]
    fn a_step_in_acceleration_gives_the_filter_s_first_jerk() {
        // Acceleration steps from 0 to A at the shift start: the first filtered jerk is
        // alpha A / dt (about 2 pi f_c A for a short tick), the largest there is.
        const A: f64 = 1.5;
        let mut s = Stream::new(QualitySettings::default());
        s.idle(200);
        let t0 = s.now();
        s.run(300, ShiftPhase::ClutchDisengage, move |x, t| {
            x.vehicle_speed_mps = 10.0 + A * (t - t0);
        });
        s.idle(10);
        let q = s.monitor.report().shifts[0];
        let alpha = 1.0 - (-2.0 * std::f64::consts::PI * 10.0 * DT).exp();
        assert!(
            close(q.peak_jerk_mps3, alpha * A / DT, 1e-9),
            "{}",
            q.peak_jerk_mps3
        );
        assert!(
            close(q.peak_accel_change_mps2, A, 1e-6),
            "{}",
            q.peak_accel_change_mps2
        );
        assert_eq!(
            q.clutch_engage_peak_jerk_mps3, 0.0,
            "no clutch-engage phase"
        );
    }

    #[test]
    fn overshoot_is_the_excursion_past_the_reference_in_the_direction_of_travel() {
        let mut s = Stream::new(QualitySettings::default());
        s.idle(10);
        // Clutch from 10 mm to its 0 mm reference, 0.5 mm past it, back.
        s.run(100, ShiftPhase::ClutchDisengage, |x, t| {
            let k = ((t - 0.01) / DT).round();
            x.reference_m[CLUTCH] = 0.0;
            x.position_m[CLUTCH] = if k <= 50.0 {
                0.01 - k * 0.0105 / 50.0
            } else {
                -0.0005 + (k - 50.0) * 0.0005 / 50.0
            };
        });
        // Shift sleeve out towards 0, never past it: no overshoot (lag the other way).
        s.run(50, ShiftPhase::ShiftOut, |x, _| {
            x.reference_m[SHIFT] = 0.0;
            x.position_m[SHIFT] = (x.position_m[SHIFT] - 0.0005).max(0.0002);
        });
        // Selector up to 9 mm, 0.3 mm past.
        s.run(50, ShiftPhase::Select, |x, _| {
            x.reference_m[SELECT] = 0.009;
            x.position_m[SELECT] = (x.position_m[SELECT] + 0.0005).min(0.0093);
        });
        // Nothing to move: jitter around the reference is no overshoot.
        s.run(20, ShiftPhase::ShiftIn, |x, t| {
            x.position_m[SHIFT] = 0.0002 + 1e-5 * (1e3 * t).sin();
            x.reference_m[SHIFT] = 0.0002;
            x.engaged_gear = 2;
        });
        s.idle(10);
        let o = s.monitor.report().shifts[0].overshoot_m;
        assert!(
            close(o.clutch_disengage, 0.0005, 1e-12),
            "{}",
            o.clutch_disengage
        );
        assert_eq!(o.shift_out, 0.0);
        assert!(close(o.select, 0.0003, 1e-12), "{}", o.select);
        assert_eq!(o.shift_in, 0.0);
        assert_eq!(o.clutch_engage, 0.0, "not reached");
    }

    #[test]
    fn the_clash_total_counts_every_shift_aborted_and_unrecorded_ones_included() {
        // Room for one record: an aborted shift with 4 clashes is kept, a completed one
        // with 1 is not recorded, an unfinished one with 2 is still open. The per-shift
        // statistics see no completed record; the total sees all 7.
        let settings = QualitySettings {
            shift_capacity: 1,
            ..QualitySettings::default()
        };
        let mut s = Stream::new(settings);
        s.idle(10);
        s.run(30, ShiftPhase::ShiftIn, |x, _| x.dog_clashes = 4);
        s.run(5, ShiftPhase::Aborted, |_, _| {});
        s.idle(500);
        s.run(30, ShiftPhase::ShiftIn, |x, _| {
            x.dog_clashes = 5;
            x.engaged_gear = 2;
        });
        s.idle(500);
        s.sample.target_gear = 3;
        s.run(30, ShiftPhase::ShiftIn, |x, _| x.dog_clashes = 7);
        let r = s.monitor.report();
        assert_eq!(
            (r.summary.aborted, r.summary.completed, r.summary.unfinished),
            (1, 1, 1)
        );
        assert_eq!(r.shifts.len(), 1);
        assert_eq!(r.shifts[0].dog_clashes, 4);
        assert_eq!(r.shifts_not_recorded, 2);
        assert_eq!(
            r.summary.dog_clashes, None,
            "no completed shift was recorded"
        );
        assert_eq!(r.summary.dog_clashes_total, 7);
    }

    #[test]
    fn dog_clashes_synchronizing_time_and_axial_force_are_those_of_the_shift() {
        let mut s = Stream::new(QualitySettings::default());
        s.sample.dog_clashes = 3;
        s.idle(10);
        s.run(50, ShiftPhase::Select, |x, _| {
            // Synchronizing outside shift-in does not count as synchronizing time.
            x.synchronizing = true;
            x.sync_axial_force_n = 200.0;
        });
        s.run(30, ShiftPhase::ShiftIn, |x, t| {
            x.synchronizing = true;
            x.sync_axial_force_n = if close(t, 0.075, 1e-9) { 800.0 } else { 500.0 };
            x.dog_clashes = 5;
        });
        s.run(40, ShiftPhase::ShiftIn, |x, _| {
            x.synchronizing = false;
            x.sync_axial_force_n = 100.0;
            x.engaged_gear = 2;
        });
        s.run(10, ShiftPhase::Idle, |x, _| x.dog_clashes = 6);
        let q = s.monitor.report().shifts[0];
        assert!(close(q.sync_time_s, 0.03, 1e-9), "{}", q.sync_time_s);
        assert_eq!(q.peak_sync_axial_force_n, 800.0);
        assert_eq!(q.dog_clashes, 2);
        assert_eq!(q.outcome, ShiftOutcome::Completed);
    }

    #[test]
    fn ring_contact_speed_is_the_sleeve_speed_just_before_it_first_meets_the_ring() {
        let mut s = Stream::new(QualitySettings::default());
        s.idle(10);
        // Meeting a ring outside shift-in (the old gear's, shifting out) does not count.
        s.run(10, ShiftPhase::ShiftOut, |x, _| {
            x.sleeve_speed_m_s = -0.09;
            x.synchronizing = true;
        });
        // Shift-in: the sleeve slows down to 40 mm/s, meets the ring (stopped there), and
        // a later contact after a bounce does not replace the first.
        s.run(20, ShiftPhase::ShiftIn, |x, t| {
            x.synchronizing = false;
            x.sleeve_speed_m_s = 0.1 - 2.0 * (t - 0.02);
        });
        s.run(1, ShiftPhase::ShiftIn, |x, _| x.sleeve_speed_m_s = 0.04);
        s.run(5, ShiftPhase::ShiftIn, |x, _| {
            x.synchronizing = true;
            x.sleeve_speed_m_s = 0.0;
        });
        s.run(1, ShiftPhase::ShiftIn, |x, _| {
            x.synchronizing = false;
            x.sleeve_speed_m_s = 0.2;
        });
        s.run(5, ShiftPhase::ShiftIn, |x, _| {
            x.synchronizing = true;
            x.engaged_gear = 2;
        });
        s.run(10, ShiftPhase::Idle, |_, _| {});
        let q = s.monitor.report().shifts[0];
        assert_eq!(q.ring_contact_speed_m_s, 0.04);
        let summary = s.monitor.report().summary;
        assert_eq!(
            summary.ring_contact_speed_m_s.map(|m| m.max),
            Some(0.04),
            "summarised"
        );
    }

    #[test]
    fn peak_motor_speeds_are_the_largest_magnitudes_of_the_shift() {
        let mut s = Stream::new(QualitySettings::default());
        // Faster before the shift: not part of it.
        s.sample.motor_speed_rad_s = [400.0, 400.0, 400.0];
        s.idle(10);
        s.run(20, ShiftPhase::ClutchDisengage, |x, t| {
            x.motor_speed_rad_s = [-300.0 * t / 0.03, 0.0, f64::NAN];
        });
        s.run(20, ShiftPhase::Select, |x, _| {
            x.motor_speed_rad_s = [10.0, 250.0, 5.0]
        });
        s.run(20, ShiftPhase::ShiftIn, |x, _| {
            x.motor_speed_rad_s = [0.0, 0.0, -120.0];
            x.engaged_gear = 2;
        });
        s.run(10, ShiftPhase::Idle, |x, _| {
            x.motor_speed_rad_s = [500.0; ACTUATORS]
        });
        let report = s.monitor.report();
        let q = report.shifts[0];
        // The clutch ramp reaches -300 * 0.03 / 0.03 rad/s at its last tick (t = 0.03 s).
        assert!(close(q.peak_motor_speed_rad_s[0], 300.0, 1e-9), "{q:?}");
        assert_eq!(q.peak_motor_speed_rad_s[1], 250.0);
        // A non-finite speed is skipped, not a peak.
        assert_eq!(q.peak_motor_speed_rad_s[2], 120.0);
        let summary = report.summary.peak_motor_speed_rad_s[1].expect("one completed shift");
        assert_eq!((summary.median, summary.max), (250.0, 250.0));
    }

    #[test]
    fn an_aborted_shift_is_counted_but_not_in_the_statistics() {
        let mut s = Stream::new(QualitySettings::default());
        s.idle(10);
        s.run(30, ShiftPhase::ClutchDisengage, |_, _| {});
        s.run(30, ShiftPhase::ShiftOut, |_, _| {});
        s.run(600, ShiftPhase::Aborted, |_, _| {});
        let report = s.monitor.report();
        assert_eq!(report.shifts[0].outcome, ShiftOutcome::Aborted);
        assert!(close(report.shifts[0].duration_s, 0.06, 1e-9));
        let sum = &report.summary;
        assert_eq!((sum.shifts, sum.completed, sum.aborted), (1, 0, 1));
        assert_eq!(sum.shifts_in_statistics, 0);
        assert_eq!(sum.peak_jerk_mps3, None);
        assert_eq!(sum.overshoot_m.select, None);
    }

    #[test]
    fn a_shift_running_at_the_end_of_the_run_is_unfinished() {
        let mut s = Stream::new(QualitySettings::default());
        s.idle(10);
        s.shift(20);
        s.idle(100);
        s.run(30, ShiftPhase::ClutchDisengage, |_, _| {});
        s.run(25, ShiftPhase::ShiftOut, |x, _| {
            x.clutch_torque_n_m = 0.0;
            x.reference_m[SHIFT] = 0.0;
            x.position_m[SHIFT] = -0.001;
        });
        assert!(s.monitor.in_shift());
        let report = s.monitor.report();
        assert_eq!(report.shifts.len(), 2);
        let (first, last) = (report.shifts[0], report.shifts[1]);
        assert_eq!(first.outcome, ShiftOutcome::Completed);
        // The next shift came 0.1 s after the first ended: its tail was cut there.
        assert!(
            close(first.settling_tail_s, 0.1, 1e-9),
            "{}",
            first.settling_tail_s
        );
        assert_eq!(last.outcome, ShiftOutcome::Unfinished);
        assert!(close(last.end_s, s.now(), 1e-12));
        assert!(close(last.duration_s, 0.055, 1e-9));
        assert!(close(last.torque_interruption_s, 0.025, 1e-9));
        // The running phase is closed for the report: the sleeve went 1 mm past neutral.
        assert!(close(last.overshoot_m.shift_out, 0.001, 1e-12));
        let sum = &report.summary;
        assert_eq!((sum.shifts, sum.completed, sum.unfinished), (2, 1, 1));
        assert_eq!(sum.shifts_in_statistics, 1);
        // Reporting changes nothing: the shift goes on.
        s.run(5, ShiftPhase::ShiftOut, |_, _| {});
        assert!(close(s.monitor.report().shifts[1].duration_s, 0.06, 1e-9));
    }

    #[test]
    fn a_shift_in_its_settling_tail_at_the_end_is_reported_with_the_tail_so_far() {
        let mut s = Stream::new(QualitySettings::default());
        s.idle(10);
        s.shift(20);
        s.idle(200);
        let report = s.monitor.report();
        assert!(s.monitor.shifts().is_empty(), "still settling");
        assert_eq!(report.shifts[0].outcome, ShiftOutcome::Completed);
        assert!(close(report.shifts[0].settling_tail_s, 0.2, 1e-9));
        assert_eq!(report.summary.unfinished, 0);
    }

    #[test]
    fn statistics_are_median_nearest_rank_p95_and_max_of_completed_shifts() {
        let mut s = Stream::new(QualitySettings::default());
        // Interruptions of 0.01 .. 0.04 s (torque 0 for that many ticks per shift).
        for ticks in [30_u64, 10, 40, 20] {
            s.idle(10);
            s.run(ticks, ShiftPhase::ClutchDisengage, |x, _| {
                x.clutch_torque_n_m = 0.0
            });
            s.run(10, ShiftPhase::ClutchEngage, |x, _| {
                x.clutch_torque_n_m = 100.0;
                x.engaged_gear = 2;
            });
            s.run(600, ShiftPhase::Idle, |x, _| x.engaged_gear = 1);
        }
        let report = s.monitor.report();
        let t = report.summary.torque_interruption_s.expect("stats");
        assert!(close(t.median, 0.025, 1e-9), "{t:?}");
        assert!(close(t.p95, 0.04, 1e-9), "{t:?}");
        assert!(close(t.max, 0.04, 1e-9), "{t:?}");
        assert_eq!(report.summary.completed, 4);

        let mut twenty: Vec<f64> = (1..=20).rev().map(f64::from).collect();
        let st = MetricStats::of(&mut twenty).expect("stats");
        assert_eq!((st.median, st.p95, st.max), (10.5, 19.0, 20.0));
        let st = MetricStats::of(&mut [7.0]).expect("stats");
        assert_eq!((st.median, st.p95, st.max), (7.0, 7.0, 7.0));
        assert_eq!(MetricStats::of(&mut []), None);
    }

    #[test]
    fn shifts_beyond_the_capacity_are_counted_without_growing_the_store() {
        let settings = QualitySettings {
            shift_capacity: 2,
            settling_tail_s: 0.0,
            ..QualitySettings::default()
        };
        let mut s = Stream::new(settings);
        let capacity = s.monitor.shifts.capacity();
        for _ in 0..3 {
            s.idle(10);
            s.shift(5);
            s.run(10, ShiftPhase::Idle, |x, _| x.engaged_gear = 1);
        }
        assert_eq!(s.monitor.shifts.capacity(), capacity, "no reallocation");
        let report = s.monitor.report();
        assert_eq!(report.shifts.len(), 2);
        assert_eq!(report.shifts_not_recorded, 1);
        assert_eq!((report.summary.shifts, report.summary.completed), (3, 3));
        assert_eq!(report.shifts[0].settling_tail_s, 0.0);
    }

    #[test]
    fn invalid_ticks_are_ignored_and_counted() {
        let mut s = Stream::new(QualitySettings::default());
        s.idle(5);
        for dt in [f64::NAN, -1e-3, f64::INFINITY] {
            s.monitor.observe(&QualitySample {
                dt_s: dt,
                phase: ShiftPhase::ClutchDisengage,
                ..s.sample
            });
        }
        assert!(!s.monitor.in_shift());
        assert_eq!(s.monitor.report().samples_ignored, 3);
        assert_eq!(s.monitor.report().summary.shifts, 0);
    }

    #[test]
    fn settings_are_validated_by_name() {
        assert_eq!(QualitySettings::default().validate(), Ok(()));
        let bad = QualitySettings {
            interruption_fraction: 1.5,
            ..QualitySettings::default()
        };
        let e = ShiftQualityMonitor::new(bad).expect_err("out of range");
        assert_eq!(e.key, "interruption_fraction");
        let bad = QualitySettings {
            accel_filter_hz: f64::NAN,
            ..QualitySettings::default()
        };
        assert_eq!(bad.validate().expect_err("nan").key, "accel_filter_hz");
    }
}
