//! The controller's own calibration, loaded from TOML (`config/ctrl.toml`).
//!
//! ctrl-rt does not read the plant's parameters: like a real TCU it carries its own
//! calibration (the actuators' supply voltage and motor figures, which both actuator
//! controllers use, the PID gains, the per-gear lookup table of actuator positions,
//! sequencer tolerances and timeouts, the shift schedule). Every key is required but the
//! PID's per-loop gain overrides; unknown keys are rejected; every error names the dotted
//! key.

use amt_core::config::{ConfigError, Document, documents, finite, non_negative, positive};
use amt_core::controller::{ActuatorCalibration, MotorCalibration};
use serde::Deserialize;

use crate::pid::tuning::{self, CascadeDesign, CurrentControl, TuningTargets};
use crate::pid::{AntiWindup, PidGains};

/// Every `(leaf, value)` of `table` must be finite and > 0; the first that is not is named
/// `<table>.<leaf>`.
fn all_positive(table: &str, values: &[(&str, f64)]) -> Result<(), ConfigError> {
    values
        .iter()
        .try_for_each(|&(leaf, value)| positive(&format!("{table}.{leaf}"), value))
}

/// The default calibration, embedded at build time.
pub const DEFAULT_CTRL_TOML: &str = include_str!("../config/ctrl.toml");

/// Largest `sequencer.shift_log_capacity`: the log is allocated at start-up, so the bound
/// keeps a typo from asking for terabytes. 100 000 records (about 25 MB) hold a day of
/// driving at one shift per second; the FTP-75 cycle needs ~130.
pub const MAX_SHIFT_LOG_CAPACITY: usize = 100_000;

/// The whole controller calibration.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CtrlConfig {
    /// The actuators' supply voltage and motor and mechanism constants (`[actuators]`): the
    /// PID's current loops saturate at the supply and tune and feed forward with the
    /// motors; the MPC builds its model and input bounds from the same values.
    pub actuators: ActuatorCalibration,
    /// Cascaded PID actuator controller.
    pub pid: PidConfig,
    /// Per-gear actuator reference positions.
    pub lookup: LookupConfig,
    /// Gear-shift sequencer tolerances, timeouts and log size.
    pub sequencer: SequencerConfig,
    /// Shift schedule (gear choice from vehicle speed and pedal).
    pub schedule: ScheduleConfig,
    /// The TCU's monitors, fault memory and reactions.
    pub diagnosis: crate::diagnosis::DiagnosisConfig,
}

/// Which anti-windup scheme the PID loops use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AntiWindupKind {
    /// No anti-windup (comparison only).
    Off,
    /// Conditional integration (clamping).
    Conditional,
    /// Back-calculation with `pid.back_calculation_tracking_time_s`.
    BackCalculation,
}

/// Cascaded PID settings for the three actuators.
///
/// The gains are not stored here: they are designed for the controller's sample period
/// when it is known ([`ActuatorPidConfig::design`], from [`Self::tuning`] and the
/// `[actuators]` calibration), unless a loop's gains are given explicitly.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidConfig {
    /// Anti-windup scheme of every loop.
    pub anti_windup: AntiWindupKind,
    /// Tracking time constant for back-calculation anti-windup, s (> 0; used only then).
    pub back_calculation_tracking_time_s: f64,
    /// Add the back-EMF `k_e * w` measured speed term to the current loop's output (or to
    /// the voltage feed-forward that replaces the current loop at low rates).
    pub back_emf_feedforward: bool,
    /// Tuning targets the gains are designed from for the controller's rate.
    pub tuning: TuningTargets,
    /// Clutch actuator.
    pub clutch: ActuatorPidConfig,
    /// Synchro-select actuator.
    pub select: ActuatorPidConfig,
    /// Synchro-shift actuator.
    pub shift: ActuatorPidConfig,
}

impl PidConfig {
    /// The anti-windup scheme as the [`crate::pid::Pid`] loops take it.
    pub fn anti_windup(&self) -> AntiWindup {
        match self.anti_windup {
            AntiWindupKind::Off => AntiWindup::Off,
            AntiWindupKind::Conditional => AntiWindup::Conditional,
            AntiWindupKind::BackCalculation => AntiWindup::BackCalculation {
                tracking_time_s: self.back_calculation_tracking_time_s,
            },
        }
    }

    /// Per-actuator settings in index order `[clutch, select, shift]`.
    pub fn actuators(&self) -> [&ActuatorPidConfig; ipc_types::ACTUATORS] {
        [&self.clutch, &self.select, &self.shift]
    }

    /// Mutable per-actuator settings in index order `[clutch, select, shift]`.
    pub fn actuators_mut(&mut self) -> [&mut ActuatorPidConfig; ipc_types::ACTUATORS] {
        [&mut self.clutch, &mut self.select, &mut self.shift]
    }
}

/// One actuator's cascade: position loop -> speed loop -> current loop, its reference
/// limits and optional explicit gains.
///
/// A loop given explicitly keeps those gains at every controller rate; the others are
/// designed for the rate. An explicit `current` table closes the current loop whatever the
/// rate (the designed outer loops then assume it is closed, at the rate's `w_i`).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorPidConfig {
    /// Limit on the speed reference the position loop may ask for, motor rad/s.
    pub max_speed_rad_s: f64,
    /// Limit on the current reference the speed loop may ask for, A.
    pub max_current_a: f64,
    /// Explicit position-loop gains: error in m, output speed reference in rad/s
    /// (kp in (rad/s)/m, ki in (rad/s)/(m s), kd in (rad/s)/(m/s)).
    #[serde(default)]
    pub position: Option<PidGains>,
    /// Explicit speed-loop gains: error in rad/s, output current reference in A
    /// (kp in A/(rad/s), ki in A/rad, kd in A s^2/rad).
    #[serde(default)]
    pub speed: Option<PidGains>,
    /// Explicit current-loop gains: error in A, output voltage in V (kp in V/A, ki in
    /// V/(A s), kd in V s/A).
    #[serde(default)]
    pub current: Option<PidGains>,
}

impl ActuatorPidConfig {
    /// The cascade for `motor` at the sample period `period_s`: designed from `targets`
    /// ([`tuning::design`]), with the explicit gains of this table in place of the designed
    /// ones. No allocation (a controller calls it when it learns its period).
    pub fn design(
        &self,
        motor: &MotorCalibration,
        targets: &TuningTargets,
        period_s: f64,
    ) -> CascadeDesign {
        let mut design = match self.current {
            None => tuning::design(motor, targets, period_s),
            Some(current) => {
                let mut closed = tuning::design_with_current_loop(motor, targets, period_s);
                closed.gains.current = CurrentControl::Loop(current);
                closed
            }
        };
        if let Some(position) = self.position {
            design.gains.position = position;
        }
        if let Some(speed) = self.speed {
            design.gains.speed = speed;
        }
        design
    }
}

/// Reference positions of one gear.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GearPosition {
    /// Gear number (1..=N, forward gears).
    pub gear: i32,
    /// Select actuator position of this gear's gate, m.
    pub select_m: f64,
    /// Shift actuator position with this gear engaged, m.
    pub shift_m: f64,
    /// Gear ratio, input (countershaft) speed over output shaft speed: the engine speed
    /// the TCU asks for while shifting into this gear is `ratio * w_os`.
    pub ratio: f64,
}

/// The per-gear lookup table of section 2.2.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LookupConfig {
    /// Clutch actuator position with the clutch engaged (full clamp), m.
    pub clutch_engaged_m: f64,
    /// Clutch actuator reference for "disengaged", m.
    pub clutch_disengaged_m: f64,
    /// Shift actuator position at neutral, m.
    pub shift_neutral_m: f64,
    /// One entry per forward gear, gears 1..=N each exactly once.
    pub gears: Vec<GearPosition>,
}

impl LookupConfig {
    /// Positions of `gear`, if it is in the table.
    pub fn gear(&self, gear: i32) -> Option<&GearPosition> {
        self.gears.iter().find(|g| g.gear == gear)
    }

    /// Highest forward gear.
    pub fn top_gear(&self) -> i32 {
        self.gears.iter().map(|g| g.gear).max().unwrap_or(0)
    }
}

/// Position tolerances that end a phase.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToleranceConfig {
    /// Clutch position tolerance, m.
    pub clutch_m: f64,
    /// Select position tolerance, m.
    pub select_m: f64,
    /// Shift position tolerance, m.
    pub shift_m: f64,
    /// The moving actuator's speed must also be below this, m/s (actuator travel speed).
    pub speed_m_per_s: f64,
}

impl ToleranceConfig {
    /// Position tolerances in index order `[clutch, select, shift]`, m.
    pub fn position_m(&self) -> [f64; ipc_types::ACTUATORS] {
        [self.clutch_m, self.select_m, self.shift_m]
    }

    /// The table the tolerances are read from; the prefix of every key its errors name.
    pub const TABLE: &str = "sequencer.tolerance";

    /// Every tolerance must be finite and > 0; the error names the key
    /// (`sequencer.tolerance.clutch_m`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        all_positive(
            Self::TABLE,
            &[
                ("clutch_m", self.clutch_m),
                ("select_m", self.select_m),
                ("shift_m", self.shift_m),
                ("speed_m_per_s", self.speed_m_per_s),
            ],
        )
    }
}

/// Timeout of each phase, s.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhaseTimeouts {
    /// Clutch disengage, s.
    pub clutch_disengage_s: f64,
    /// Shift out to neutral, s.
    pub shift_out_s: f64,
    /// Select the new gate, s.
    pub select_s: f64,
    /// Shift in (synchronize and engage), s.
    pub shift_in_s: f64,
    /// Clutch engage, s.
    pub clutch_engage_s: f64,
}

impl PhaseTimeouts {
    /// The table the timeouts are read from; the prefix of every key its errors name.
    pub const TABLE: &str = "sequencer.timeout";

    /// Every timeout must be finite, > 0 and longer than `sequencer.settle_time_s`
    /// (`settle_time_s`: a phase must be able to settle before it times out); the error
    /// names the key (`sequencer.timeout.select_s`).
    pub fn validate(&self, settle_time_s: f64) -> Result<(), ConfigError> {
        let table = Self::TABLE;
        for (leaf, value) in [
            ("clutch_disengage_s", self.clutch_disengage_s),
            ("shift_out_s", self.shift_out_s),
            ("select_s", self.select_s),
            ("shift_in_s", self.shift_in_s),
            ("clutch_engage_s", self.clutch_engage_s),
        ] {
            let key = format!("{table}.{leaf}");
            positive(&key, value)?;
            if value <= settle_time_s {
                return Err(ConfigError::invalid(
                    key,
                    format!(
                        "must be longer than {}.settle_time_s",
                        SequencerConfig::TABLE
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// Gear-shift sequencer settings.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SequencerConfig {
    /// Tolerances that end a phase.
    pub tolerance: ToleranceConfig,
    /// How long the end condition must hold before the phase ends, s (0 = at once).
    pub settle_time_s: f64,
    /// Per-phase timeouts.
    pub timeout: PhaseTimeouts,
    /// Number of shift records kept (storage allocated at start-up; later shifts are
    /// counted but not stored), 1..=[`MAX_SHIFT_LOG_CAPACITY`].
    pub shift_log_capacity: usize,
    /// In `Schedule` mode, leave the aborted safe state automatically once it has been held
    /// this long and the sensed gear reads neutral, so driving goes on (the next shift
    /// starts from neutral), s. 0 = never: the abort stays latched until `clear_abort`.
    pub abort_recovery_s: f64,
    /// After a shift aborted because the new gear would not engage (blocked after its
    /// re-synchronizations, or Select or ShiftIn timed out), shift back to the gear it came
    /// from at once, in every mode, unless the diagnosis asks for neutral or more; a return
    /// that aborts too is not retried. In `Schedule` mode a gear whose engagement was
    /// blocked is not chosen again in the run (the schedule holds the gear instead).
    pub return_to_last_gear: bool,
    /// Ask the powertrain to match the new gear's input speed from ShiftOut until the
    /// clutch has locked (`false`: no speed requests; the engine coasts under the torque
    /// cut).
    pub engine_speed_matching: bool,
    /// How the shift actuator approaches and presses the blocker ring in ShiftIn.
    pub approach: ApproachConfig,
    /// Re-synchronizing a blocked dog engagement in ShiftIn.
    pub resync: ResyncConfig,
    /// Slip-controlled clutch engagement in ClutchEngage.
    pub engage: EngageConfig,
    /// Phase overlap: each phase hands over as soon as the next one can safely start.
    pub overlap: OverlapConfig,
}

impl SequencerConfig {
    /// The table the sequencer is read from; the prefix of every key its errors name.
    pub const TABLE: &str = "sequencer";

    /// Checks the tolerances, the settle and recovery times, the timeouts (each longer
    /// than the settle time), the approach, the overlap, the engagement (its kiss point
    /// within `lookup`'s clutch travel), then the log's size; the first error names its key
    /// (`sequencer.approach.sync_force_n`).
    pub fn validate(&self, lookup: &LookupConfig) -> Result<(), ConfigError> {
        let table = Self::TABLE;
        self.tolerance.validate()?;
        non_negative(&format!("{table}.settle_time_s"), self.settle_time_s)?;
        non_negative(&format!("{table}.abort_recovery_s"), self.abort_recovery_s)?;
        self.timeout.validate(self.settle_time_s)?;
        self.approach.validate()?;
        self.resync.validate(&self.approach)?;
        self.overlap.validate()?;
        self.engage.validate(lookup)?;
        if !(1..=MAX_SHIFT_LOG_CAPACITY).contains(&self.shift_log_capacity) {
            return Err(ConfigError::invalid(
                format!("{table}.shift_log_capacity"),
                format!(
                    "must be in [1, {MAX_SHIFT_LOG_CAPACITY}] (records allocated at start-up), got {}",
                    self.shift_log_capacity
                ),
            ));
        }
        Ok(())
    }
}

/// Phase overlap (beyond the paper's strictly sequential sequence): with `enabled`, a phase
/// ends as soon as the next one can safely start, not when its actuator has settled:
/// - ClutchDisengage once the clutch is `clutch_below_kiss_m` below the kiss point (it
///   transmits nothing; it goes on opening during ShiftOut);
/// - ShiftOut once the gear is out and the shift finger is within `neutral_window_m` of
///   neutral (inside the gate plate's neutral channel, where the selector may move);
/// - Select once the selector is within `gate_window_m` of the new gate;
/// - ShiftIn once the new gear's dogs are engaged (the sensed gear): the clutch fill starts
///   while the sleeve travels on to its rest position.
///
/// ClutchEngage ends when the clutch is locked, as without overlap.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OverlapConfig {
    /// Overlap the phases (`false`: each phase waits for its actuator to settle).
    pub enabled: bool,
    /// ClutchDisengage hands over this far below the kiss point, m.
    pub clutch_below_kiss_m: f64,
    /// ShiftOut hands over within this distance of neutral, m.
    pub neutral_window_m: f64,
    /// Select hands over within this distance of the gate, m.
    pub gate_window_m: f64,
}

impl OverlapConfig {
    /// The table the overlap is read from; the prefix of every key its errors name.
    pub const TABLE: &str = "sequencer.overlap";

    /// Every hand-over distance must be finite and > 0; the error names the key
    /// (`sequencer.overlap.gate_window_m`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        all_positive(
            Self::TABLE,
            &[
                ("clutch_below_kiss_m", self.clutch_below_kiss_m),
                ("neutral_window_m", self.neutral_window_m),
                ("gate_window_m", self.gate_window_m),
            ],
        )
    }
}

/// ShiftIn: the shift reference goes at once to a point short of the blocker ring, then
/// ramps at a limited speed, so the sleeve meets the ring slowly, and stops ramping where
/// the linkage presses the ring with the synchronizing force; once the TCU measures the
/// new gear synchronized (from the shaft speeds) it goes to the gear position.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ApproachConfig {
    /// Sleeve travel at blocker-ring contact, m (the calibration of the gearbox).
    pub ring_contact_m: f64,
    /// The ramp starts this far short of ring contact, m.
    pub start_before_ring_m: f64,
    /// Ramp speed of the reference up to ring contact, m/s: the sleeve's speed when it
    /// meets the ring.
    pub speed_m_per_s: f64,
    /// Rate at which the linkage force builds once the reference is past ring contact,
    /// N/s (force profile): the reference then ramps at `press_rate_n_per_s /
    /// linkage_stiffness_n_per_m`.
    pub press_rate_n_per_s: f64,
    /// Stiffness of the shift linkage between actuator and sleeve, N/m: turns the
    /// synchronizing force into a reference past ring contact.
    pub linkage_stiffness_n_per_m: f64,
    /// Axial force to press the ring with while synchronizing, N.
    pub sync_force_n: f64,
    /// The new gear counts as synchronized once `|w_ics / ratio - w_os|` is below this,
    /// rad/s (output side).
    pub synchronized_slip_rad_s: f64,
}

impl ApproachConfig {
    /// The table the approach is read from; the prefix of every key its errors name.
    pub const TABLE: &str = "sequencer.approach";

    /// Every rate, force and position must be finite and > 0, the ramp's start >= 0 and
    /// short of ring contact; the error names the key (`sequencer.approach.sync_force_n`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        let table = Self::TABLE;
        all_positive(
            table,
            &[
                ("ring_contact_m", self.ring_contact_m),
                ("speed_m_per_s", self.speed_m_per_s),
                ("press_rate_n_per_s", self.press_rate_n_per_s),
                ("linkage_stiffness_n_per_m", self.linkage_stiffness_n_per_m),
                ("sync_force_n", self.sync_force_n),
                ("synchronized_slip_rad_s", self.synchronized_slip_rad_s),
            ],
        )?;
        let start_key = format!("{table}.start_before_ring_m");
        non_negative(&start_key, self.start_before_ring_m)?;
        if self.start_before_ring_m >= self.ring_contact_m {
            return Err(ConfigError::invalid(
                start_key,
                format!("must be < {table}.ring_contact_m"),
            ));
        }
        Ok(())
    }
}

/// ShiftIn: a gear the TCU has seen synchronized that is still not engaged
/// `blocked_time_s` later is blocked (the drag rebuilt the slip between ring release and
/// the dog teeth, and the sleeve ratchets over them or stalls on them). The TCU then
/// re-synchronizes: the shift reference goes back `retract_below_ring_m` short of ring
/// contact (the blocker ring blocks again once the sleeve has left it) and the approach
/// starts over; after `max_attempts` re-synchronizations it aborts the shift
/// ([`crate::supervisor::AbortReason::EngagementBlocked`]) instead of waiting for the phase timeout.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResyncConfig {
    /// Re-synchronizations per shift before the abort (0: abort at the first block).
    pub max_attempts: u32,
    /// Time from the TCU's "synchronized" to the engaged gear after which the engagement
    /// counts as blocked, s.
    pub blocked_time_s: f64,
    /// The sleeve retracts to this far short of ring contact, m.
    pub retract_below_ring_m: f64,
    /// Not synchronized, but the slip while pressing has grown this far past the smallest
    /// it reached: the ring let the sleeve go unseen, re-synchronize, rad/s (output side).
    pub lost_slip_rad_s: f64,
}

impl ResyncConfig {
    /// The table the re-synchronization is read from; the prefix of every key its errors
    /// name.
    pub const TABLE: &str = "sequencer.resync";
    /// Most re-synchronizations a shift may try: each costs a synchronization (~0.1 s);
    /// beyond a few the phase timeout is the better judge.
    pub const MAX_ATTEMPTS: u32 = 10;

    /// The blocked time and the retraction must be finite and > 0, the retraction short
    /// of the approach's ring contact, at most [`Self::MAX_ATTEMPTS`] attempts; the error
    /// names the key (`sequencer.resync.blocked_time_s`).
    pub fn validate(&self, approach: &ApproachConfig) -> Result<(), ConfigError> {
        let table = Self::TABLE;
        all_positive(
            table,
            &[
                ("blocked_time_s", self.blocked_time_s),
                ("retract_below_ring_m", self.retract_below_ring_m),
                ("lost_slip_rad_s", self.lost_slip_rad_s),
            ],
        )?;
        if self.retract_below_ring_m >= approach.ring_contact_m {
            return Err(ConfigError::invalid(
                format!("{table}.retract_below_ring_m"),
                format!("must be < {}.ring_contact_m", ApproachConfig::TABLE),
            ));
        }
        if self.max_attempts > Self::MAX_ATTEMPTS {
            return Err(ConfigError::invalid(
                format!("{table}.max_attempts"),
                format!(
                    "must be in [0, {}], got {}",
                    Self::MAX_ATTEMPTS,
                    self.max_attempts
                ),
            ));
        }
        Ok(())
    }
}

/// ClutchEngage: the clutch reference goes to the kiss point, then a slip controller
/// (feed-forward of a slip trajectory plus PI on the slip error) sets the clutch torque,
/// turned into a position through the clutch's torque characteristic; the phase ends when
/// the clutch has been locked for `lock_time_s`, not at a position.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EngageConfig {
    /// Kiss (touch) point of the clutch, m: no torque below it.
    pub kiss_point_m: f64,
    /// Kinetic torque capacity at `lookup.clutch_engaged_m`, N m.
    pub engaged_torque_n_m: f64,
    /// Exponent of the torque characteristic between kiss point and engaged position:
    /// `T = engaged_torque (u)^n`, `u` the fraction of that travel.
    pub cushion_exponent: f64,
    /// Inertia on the engine side of the clutch, kg m^2 (the slip controller's plant).
    pub engine_inertia_kg_m2: f64,
    /// Bandwidth of the slip loop, rad/s.
    pub slip_bandwidth_rad_s: f64,
    /// Shortest slip-down time, s.
    pub min_slip_time_s: f64,
    /// Fastest slip deceleration of the trajectory, rad/s^2 (long slips take longer).
    pub max_slip_decel_rad_s2: f64,
    /// Clutch torque at lock-up, N m: the torque command ramps to it over the slip time,
    /// so a clutch that was already at matched speeds still closes before the phase ends.
    pub lock_torque_n_m: f64,
    /// Locked: `|w_engine - w_input|` below this, rad/s.
    pub lock_slip_rad_s: f64,
    /// Locked this long ends the phase, s.
    pub lock_time_s: f64,
}

impl EngageConfig {
    /// The table the engagement is read from; the prefix of every key its errors name.
    pub const TABLE: &str = "sequencer.engage";

    /// Every inertia, rate and torque must be finite and > 0 (the lock-up torque, lock time
    /// and kiss point >= 0), the kiss point between `lookup`'s disengaged and engaged clutch
    /// positions and the lock-up torque at most the engaged torque; the error names the key
    /// (`sequencer.engage.kiss_point_m`).
    pub fn validate(&self, lookup: &LookupConfig) -> Result<(), ConfigError> {
        let table = Self::TABLE;
        let key = |leaf: &str| format!("{table}.{leaf}");
        all_positive(
            table,
            &[
                ("engaged_torque_n_m", self.engaged_torque_n_m),
                ("cushion_exponent", self.cushion_exponent),
                ("engine_inertia_kg_m2", self.engine_inertia_kg_m2),
                ("slip_bandwidth_rad_s", self.slip_bandwidth_rad_s),
                ("min_slip_time_s", self.min_slip_time_s),
                ("max_slip_decel_rad_s2", self.max_slip_decel_rad_s2),
                ("lock_slip_rad_s", self.lock_slip_rad_s),
            ],
        )?;
        non_negative(&key("lock_torque_n_m"), self.lock_torque_n_m)?;
        non_negative(&key("lock_time_s"), self.lock_time_s)?;
        non_negative(&key("kiss_point_m"), self.kiss_point_m)?;
        if !(lookup.clutch_disengaged_m..lookup.clutch_engaged_m).contains(&self.kiss_point_m) {
            return Err(ConfigError::invalid(
                key("kiss_point_m"),
                "must lie between lookup.clutch_disengaged_m and lookup.clutch_engaged_m",
            ));
        }
        if self.lock_torque_n_m > self.engaged_torque_n_m {
            return Err(ConfigError::invalid(
                key("lock_torque_n_m"),
                format!("must be <= {table}.engaged_torque_n_m"),
            ));
        }
        Ok(())
    }

    /// Clutch position for a torque command `torque_n_m` (inverse characteristic), m.
    pub fn position_for_torque_m(&self, torque_n_m: f64, engaged_m: f64) -> f64 {
        let u = (torque_n_m / self.engaged_torque_n_m).clamp(0.0, 1.0);
        self.kiss_point_m + (engaged_m - self.kiss_point_m) * u.powf(1.0 / self.cushion_exponent)
    }
}

/// Shift schedule: upshift and downshift lines over vehicle speed, interpolated linearly in
/// the (filtered) accelerator pedal between pedal 0 and pedal 1.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduleConfig {
    /// Upshift speed g -> g+1 at pedal 0, m/s, for g = 1..N-1.
    pub upshift_mps_pedal0: Vec<f64>,
    /// Upshift speed g -> g+1 at pedal 1, m/s, for g = 1..N-1.
    pub upshift_mps_pedal1: Vec<f64>,
    /// Downshift speed g+1 -> g at pedal 0, m/s, for g = 1..N-1.
    pub downshift_mps_pedal0: Vec<f64>,
    /// Downshift speed g+1 -> g at pedal 1, m/s, for g = 1..N-1.
    pub downshift_mps_pedal1: Vec<f64>,
    /// Below this vehicle speed the schedule asks for gear 1, m/s.
    pub standstill_mps: f64,
    /// Minimum time from the end of one shift to the start of the next, s.
    pub min_interval_s: f64,
    /// Time constant of the first-order filter on the accelerator pedal, s (0 = none).
    pub pedal_filter_time_s: f64,
}

impl Document for CtrlConfig {
    const NAME: &'static str = documents::CTRL;
    const DEFAULT_TOML: &'static str = DEFAULT_CTRL_TOML;

    /// Check ranges and consistency; every error names the key.
    fn validate(&self) -> Result<(), ConfigError> {
        self.actuators.validate()?;
        self.validate_pid()?;
        self.validate_lookup()?;
        self.sequencer.validate(&self.lookup)?;
        self.validate_schedule()?;
        self.diagnosis.validate()
    }
}

impl CtrlConfig {
    /// The embedded default calibration ([`DEFAULT_CTRL_TOML`]); a test checks it loads.
    pub fn default_embedded() -> Result<Self, ConfigError> {
        Self::from_toml_str(DEFAULT_CTRL_TOML)
    }

    fn validate_pid(&self) -> Result<(), ConfigError> {
        positive(
            "pid.back_calculation_tracking_time_s",
            self.pid.back_calculation_tracking_time_s,
        )?;
        self.pid.tuning.validate("pid.tuning")?;
        for (name, actuator) in ipc_types::ACTUATOR_NAMES.iter().zip(self.pid.actuators()) {
            let key = |leaf: &str| format!("pid.{name}.{leaf}");
            positive(&key("max_speed_rad_s"), actuator.max_speed_rad_s)?;
            positive(&key("max_current_a"), actuator.max_current_a)?;
            for (loop_name, gains) in [
                ("position", &actuator.position),
                ("speed", &actuator.speed),
                ("current", &actuator.current),
            ] {
                let Some(gains) = gains else { continue };
                positive(&key(&format!("{loop_name}.kp")), gains.kp)?;
                non_negative(&key(&format!("{loop_name}.ki")), gains.ki)?;
                non_negative(&key(&format!("{loop_name}.kd")), gains.kd)?;
                non_negative(
                    &key(&format!("{loop_name}.derivative_filter_time_s")),
                    gains.derivative_filter_time_s,
                )?;
            }
        }
        Ok(())
    }

    fn validate_lookup(&self) -> Result<(), ConfigError> {
        let l = &self.lookup;
        finite("lookup.clutch_engaged_m", l.clutch_engaged_m)?;
        finite("lookup.clutch_disengaged_m", l.clutch_disengaged_m)?;
        finite("lookup.shift_neutral_m", l.shift_neutral_m)?;
        let tol = &self.sequencer.tolerance;
        if (l.clutch_engaged_m - l.clutch_disengaged_m).abs() <= 2.0 * tol.clutch_m {
            return Err(ConfigError::invalid(
                "lookup.clutch_disengaged_m",
                "must differ from lookup.clutch_engaged_m by more than twice \
                 sequencer.tolerance.clutch_m",
            ));
        }
        if l.gears.is_empty() {
            return Err(ConfigError::invalid(
                "lookup.gears",
                "needs at least one gear",
            ));
        }
        for (index, gear) in l.gears.iter().enumerate() {
            let key = |leaf: &str| format!("lookup.gears[{index}].{leaf}");
            if l.gears.iter().take(index).any(|g| g.gear == gear.gear) {
                return Err(ConfigError::invalid(
                    key("gear"),
                    "each gear must appear exactly once",
                ));
            }
            if gear.gear < 1 || gear.gear as usize > l.gears.len() {
                return Err(ConfigError::invalid(
                    key("gear"),
                    format!(
                        "must be within 1..={} (gears numbered from 1)",
                        l.gears.len()
                    ),
                ));
            }
            finite(&key("select_m"), gear.select_m)?;
            finite(&key("shift_m"), gear.shift_m)?;
            positive(&key("ratio"), gear.ratio)?;
            if (gear.shift_m - l.shift_neutral_m).abs() <= 2.0 * tol.shift_m {
                return Err(ConfigError::invalid(
                    key("shift_m"),
                    "must be further from lookup.shift_neutral_m than twice \
                     sequencer.tolerance.shift_m",
                ));
            }
        }
        Ok(())
    }

    fn validate_schedule(&self) -> Result<(), ConfigError> {
        let s = &self.schedule;
        let lines = self.lookup.gears.len().saturating_sub(1);
        let tables = [
            ("schedule.upshift_mps_pedal0", &s.upshift_mps_pedal0),
            ("schedule.upshift_mps_pedal1", &s.upshift_mps_pedal1),
            ("schedule.downshift_mps_pedal0", &s.downshift_mps_pedal0),
            ("schedule.downshift_mps_pedal1", &s.downshift_mps_pedal1),
        ];
        for (key, table) in tables {
            if table.len() != lines {
                return Err(ConfigError::invalid(
                    key,
                    format!(
                        "needs one speed per gear step ({lines} for {} gears), got {}",
                        self.lookup.gears.len(),
                        table.len()
                    ),
                ));
            }
            for (index, &value) in table.iter().enumerate() {
                positive(&format!("{key}[{index}]"), value)?;
                if index > 0 && value <= table[index - 1] {
                    return Err(ConfigError::invalid(
                        format!("{key}[{index}]"),
                        "must be above the previous gear step's speed",
                    ));
                }
            }
        }
        for index in 0..lines {
            for (down_key, down, up_key, up) in [
                (
                    "schedule.downshift_mps_pedal0",
                    &s.downshift_mps_pedal0,
                    "schedule.upshift_mps_pedal0",
                    &s.upshift_mps_pedal0,
                ),
                (
                    "schedule.downshift_mps_pedal1",
                    &s.downshift_mps_pedal1,
                    "schedule.upshift_mps_pedal1",
                    &s.upshift_mps_pedal1,
                ),
            ] {
                if down[index] >= up[index] {
                    return Err(ConfigError::invalid(
                        format!("{down_key}[{index}]"),
                        format!(
                            "must be below {up_key}[{index}] (hysteresis: the downshift \
                             {}->{} line lies below the upshift {}->{} line)",
                            index + 2,
                            index + 1,
                            index + 1,
                            index + 2
                        ),
                    ));
                }
            }
        }
        non_negative("schedule.standstill_mps", s.standstill_mps)?;
        if let Some(&first_down) = s.downshift_mps_pedal0.first()
            && s.standstill_mps >= first_down
        {
            return Err(ConfigError::invalid(
                "schedule.standstill_mps",
                "must be below schedule.downshift_mps_pedal0[0]",
            ));
        }
        non_negative("schedule.min_interval_s", s.min_interval_s)?;
        non_negative("schedule.pedal_filter_time_s", s.pedal_filter_time_s)
    }
}
