//! Reference profiles the sequencer computes inside two phases: the shift actuator's
//! approach to the blocker ring (ShiftIn) and the slip-controlled clutch engagement
//! (ClutchEngage). Plain Rust, stepped with the TCU's time; no allocation.

use crate::config::{ApproachConfig, EngageConfig};

/// ShiftIn: reference of the shift actuator along its travel (unsigned, towards the gear).
///
/// The reference starts `start_before_ring_m` short of ring contact (the actuator gets
/// there at full speed), then ramps at `speed_m_per_s` once the actuator has caught up
/// (a speed profile: the sleeve meets the ring at that speed), from the moment the
/// actuator is at the ring at `press_rate_n_per_s / linkage_stiffness_n_per_m` (a force
/// profile: the linkage force rises at the pressing rate), and stops at the travel where
/// the linkage presses the ring with `sync_force_n` while the gear still slips. Once the
/// new gear is synchronized it goes to the gear position. Re-synchronizing
/// ([`ApproachProfile::resynchronize`]) takes the reference back short of the ring until
/// the actuator is there, then starts the approach over.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ApproachProfile {
    config: ApproachConfig,
    travel_m: f64,
    synchronized: bool,
    /// Retracting to this travel before the approach starts over, m.
    retract_to_m: Option<f64>,
    /// The smallest `|slip|` seen while pressing the ring in this approach, and the last,
    /// rad/s (output side): a slip that grows again was let go by the ring unseen.
    closest_slip_rad_s: f64,
    last_slip_rad_s: f64,
}

impl ApproachProfile {
    /// A profile at the start of ShiftIn.
    pub fn new(config: &ApproachConfig) -> Self {
        Self {
            config: *config,
            travel_m: config.ring_contact_m - config.start_before_ring_m,
            synchronized: false,
            retract_to_m: None,
            closest_slip_rad_s: f64::INFINITY,
            last_slip_rad_s: f64::INFINITY,
        }
    }

    /// Starts a re-synchronization: the reference goes back `retract_below_ring_m` short
    /// of ring contact (the blocker ring blocks again once the sleeve has left it), then,
    /// once the actuator is there, the approach starts over as at the start of ShiftIn.
    pub fn resynchronize(&mut self, retract_below_ring_m: f64) {
        self.synchronized = false;
        self.retract_to_m = Some(self.config.ring_contact_m - retract_below_ring_m);
        self.closest_slip_rad_s = f64::INFINITY;
        self.last_slip_rad_s = f64::INFINITY;
    }

    /// Whether the synchronization was lost unseen: not synchronized, yet the slip while
    /// pressing has grown `regrown_rad_s` past the smallest it reached. The ring indexes
    /// once its cone nearly sticks; when the slip passes under the TCU's threshold for a
    /// tick or two only (cold oil's drag pulls the shaft away again at once), the sleeve is
    /// past the ring, the cone no longer brakes and the slip grows back.
    pub fn synchronization_lost(&self, regrown_rad_s: f64) -> bool {
        !self.synchronized && self.last_slip_rad_s > self.closest_slip_rad_s + regrown_rad_s
    }

    /// Whether the gear has been seen synchronized (then the reference is the gear's).
    pub fn synchronized(&self) -> bool {
        self.synchronized
    }

    /// Advances the profile by `dt_s` with the measured actuator travel (towards the gear)
    /// and the slip of the new gear on the output side; returns the reference travel, at
    /// most `gear_travel_m`.
    pub fn step(
        &mut self,
        measured_travel_m: f64,
        slip_rad_s: f64,
        dt_s: f64,
        gear_travel_m: f64,
    ) -> f64 {
        let c = &self.config;
        if let Some(back) = self.retract_to_m {
            // 0.1 mm of slack: the actuator settles onto the reference from above.
            if measured_travel_m > back + 1e-4 {
                return back.min(gear_travel_m);
            }
            self.retract_to_m = None;
            self.travel_m = back.max(c.ring_contact_m - c.start_before_ring_m);
        }
        if slip_rad_s.is_finite() && slip_rad_s.abs() < c.synchronized_slip_rad_s {
            self.synchronized = true;
        }
        if slip_rad_s.is_finite() && measured_travel_m >= c.ring_contact_m {
            self.last_slip_rad_s = slip_rad_s.abs();
            self.closest_slip_rad_s = self.closest_slip_rad_s.min(self.last_slip_rad_s);
        }
        if self.synchronized {
            self.travel_m = gear_travel_m;
            return gear_travel_m;
        }
        let pressing = c.ring_contact_m + c.sync_force_n / c.linkage_stiffness_n_per_m;
        let start = c.ring_contact_m - c.start_before_ring_m;
        // Ramp only once the actuator has reached the start point (within 0.2 mm): the
        // approach speed is then the ramp's.
        if measured_travel_m >= start - 2e-4 && dt_s.is_finite() && dt_s > 0.0 {
            // Until the actuator is at the ring a speed profile (the sleeve meets the ring
            // slowly: the reference does not run ahead faster while the actuator lags it);
            // from there a force profile (the linkage force rises at the pressing rate).
            let speed = if measured_travel_m < c.ring_contact_m {
                c.speed_m_per_s
            } else {
                c.press_rate_n_per_s / c.linkage_stiffness_n_per_m
            };
            self.travel_m = (self.travel_m + speed * dt_s).min(pressing);
        }
        self.travel_m.min(gear_travel_m)
    }
}

/// ClutchEngage: slip controller that turns a slip trajectory into a clutch position
/// reference through the clutch's torque characteristic.
///
/// - Fill: the reference is the kiss point until the clutch reaches it.
/// - Slip control from there: with `s` the slip `w_engine - w_input` taken positive in
///   the direction of the initial slip `s0`, the trajectory `s_ref = s0 (1 - t/T)^2` ends
///   with zero slip rate (no lurch at lock-up), `T = max(min_slip_time, 2 s0 /
///   max_slip_decel)`. The clutch torque command is `J (-ds_ref/dt) + J w_b (s - s_ref) +
///   J w_b^2 / 5 * integral(s - s_ref)`, at least `lock_torque (t/T)`, turned into a
///   position by the inverse characteristic.
/// - Locked: `|s|` below `lock_slip_rad_s` after `T`, held for `lock_time_s`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EngageSlipControl {
    config: EngageConfig,
    engaged_m: f64,
    slip_start: Option<SlipStart>,
    integral: f64,
    locked_for_s: f64,
    torque_n_m: f64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct SlipStart {
    elapsed_s: f64,
    initial_slip_rad_s: f64,
    sign: f64,
    duration_s: f64,
}

impl EngageSlipControl {
    /// A controller at the start of ClutchEngage; `engaged_m` is the fully engaged
    /// position (where the characteristic reaches `engaged_torque_n_m`).
    pub fn new(config: &EngageConfig, engaged_m: f64) -> Self {
        Self {
            config: *config,
            engaged_m,
            slip_start: None,
            integral: 0.0,
            locked_for_s: 0.0,
            torque_n_m: 0.0,
        }
    }

    /// Whether the clutch has been locked long enough to end the phase.
    pub fn locked(&self) -> bool {
        self.slip_start.is_some_and(|s| {
            s.elapsed_s >= s.duration_s && self.locked_for_s >= self.config.lock_time_s
        })
    }

    /// The present clutch torque command, N m.
    pub fn torque_command_n_m(&self) -> f64 {
        self.torque_n_m
    }

    /// Advances by `dt_s` with the measured clutch position and slip; returns the clutch
    /// position reference, m.
    pub fn step(&mut self, clutch_position_m: f64, slip_rad_s: f64, dt_s: f64) -> f64 {
        let c = self.config;
        let dt = if dt_s.is_finite() && dt_s > 0.0 {
            dt_s
        } else {
            0.0
        };
        let slip = if slip_rad_s.is_finite() {
            slip_rad_s
        } else {
            0.0
        };
        let Some(mut start) = self.slip_start else {
            if clutch_position_m >= c.kiss_point_m - 2e-4 {
                let magnitude = slip.abs();
                self.slip_start = Some(SlipStart {
                    elapsed_s: 0.0,
                    initial_slip_rad_s: magnitude,
                    sign: if slip < 0.0 { -1.0 } else { 1.0 },
                    duration_s: c
                        .min_slip_time_s
                        .max(2.0 * magnitude / c.max_slip_decel_rad_s2),
                });
            }
            return c.kiss_point_m;
        };
        start.elapsed_s += dt;
        let t_rel = (start.elapsed_s / start.duration_s).min(1.0);
        let remaining = 1.0 - t_rel;
        let s_ref = start.initial_slip_rad_s * remaining * remaining;
        let ds_ref = -2.0 * start.initial_slip_rad_s * remaining / start.duration_s;
        let s = start.sign * slip;
        let error = s - s_ref;
        let j = c.engine_inertia_kg_m2;
        let w_b = c.slip_bandwidth_rad_s;
        let ki = j * w_b * w_b / 5.0;
        let unclamped = j * -ds_ref + j * w_b * error + ki * (self.integral + error * dt);
        // Conditional integration: no wind-up against either end of the characteristic.
        let saturated =
            (unclamped <= 0.0 && error < 0.0) || (unclamped >= c.engaged_torque_n_m && error > 0.0);
        if !saturated {
            self.integral += error * dt;
        }
        let floor = c.lock_torque_n_m * t_rel;
        self.torque_n_m = unclamped.max(floor).clamp(0.0, c.engaged_torque_n_m);
        if t_rel >= 1.0 && slip.abs() < c.lock_slip_rad_s {
            self.locked_for_s += dt;
        } else {
            self.locked_for_s = 0.0;
        }
        self.slip_start = Some(start);
        c.position_for_torque_m(self.torque_n_m, self.engaged_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::CtrlConfig;

    fn config() -> CtrlConfig {
        CtrlConfig::default_embedded().expect("embedded ctrl.toml")
    }

    #[test]
    fn a_slip_that_grows_back_while_pressing_is_a_lost_synchronization() {
        let c = config().sequencer.approach;
        let ring = c.ring_contact_m;
        let mut profile = ApproachProfile::new(&c);
        // Short of the ring the slip does not count.
        profile.step(ring - 1e-4, 40.0, 1e-3, 0.0098);
        profile.step(ring - 1e-4, 60.0, 1e-3, 0.0098);
        assert!(!profile.synchronization_lost(2.0));
        // Pressing: the slip falls to 1.2 rad/s, never under the 1 rad/s threshold ...
        for slip in [40.0, 20.0, 5.0, 1.2] {
            profile.step(ring + 5e-4, slip, 1e-3, 0.0098);
        }
        assert!(!profile.synchronized());
        assert!(!profile.synchronization_lost(2.0));
        // ... and grows back: lost once it is 2 rad/s past the closest.
        profile.step(ring + 5e-4, 3.1, 1e-3, 0.0098);
        assert!(!profile.synchronization_lost(2.0));
        profile.step(ring + 5e-4, -3.3, 1e-3, 0.0098);
        assert!(profile.synchronization_lost(2.0));
        // A re-synchronization starts the watch over.
        profile.resynchronize(5e-4);
        assert!(!profile.synchronization_lost(2.0));
        // Seen synchronized, nothing is lost (the blocked-engagement rule takes over).
        let mut seen = ApproachProfile::new(&c);
        for slip in [5.0, 0.5, 9.0] {
            seen.step(ring + 5e-4, slip, 1e-3, 0.0098);
        }
        assert!(seen.synchronized() && !seen.synchronization_lost(2.0));
    }

    #[test]
    fn the_approach_ramps_from_short_of_the_ring_to_the_pressing_point_then_to_the_gear() {
        let c = config().sequencer.approach;
        let mut profile = ApproachProfile::new(&c);
        let start = c.ring_contact_m - c.start_before_ring_m;
        // The actuator has not caught up: the reference waits at the start point.
        assert_eq!(profile.step(0.0, 50.0, 1e-3, 0.0098), start);
        // Caught up: the contact-speed ramp.
        let r = profile.step(start, 50.0, 1e-3, 0.0098);
        assert!((r - (start + c.speed_m_per_s * 1e-3)).abs() < 1e-12);
        // An actuator lagging short of the ring keeps the reference at the contact speed,
        // even once the reference itself is past the ring.
        let pressing = c.ring_contact_m + c.sync_force_n / c.linkage_stiffness_n_per_m;
        let mut lagging = ApproachProfile::new(&c);
        let mut r_lag = lagging.step(start, 50.0, 1e-3, 0.0098);
        for _ in 0..1000 {
            let next = lagging.step(start, 50.0, 1e-3, 0.0098);
            if next >= c.ring_contact_m + 1e-4 && next < pressing {
                assert!(
                    (next - r_lag - c.speed_m_per_s * 1e-3).abs() < 1e-12,
                    "{next} after {r_lag}"
                );
            }
            r_lag = next;
        }
        // At the ring: the force ramp.
        let mut at_ring = ApproachProfile::new(&c);
        let r0 = at_ring.step(c.ring_contact_m, 50.0, 1e-3, 0.0098);
        let r1 = at_ring.step(c.ring_contact_m, 50.0, 1e-3, 0.0098);
        let press_speed = c.press_rate_n_per_s / c.linkage_stiffness_n_per_m;
        assert!((r1 - r0 - press_speed * 1e-3).abs() < 1e-12, "{r0} {r1}");
        let mut r = r;
        for _ in 0..1000 {
            r = profile.step(r, 50.0, 1e-3, 0.0098);
        }
        assert!(
            (r - pressing).abs() < 1e-12,
            "holds at the pressing point: {r}"
        );
        // Synchronized: to the gear.
        assert_eq!(profile.step(r, 0.5, 1e-3, 0.0098), 0.0098);
        assert!(profile.synchronized());
        // Stays there even if the slip shows again (the sleeve is past the ring).
        assert_eq!(profile.step(r, 50.0, 1e-3, 0.0098), 0.0098);
    }

    /// A clutch between an engine side of inertia `J` (no engine torque: cut) and a
    /// much heavier input side: the slip falls with the clutch torque, `J ds/dt = -T`.
    /// The clutch torque follows the characteristic at the reference position with a
    /// first-order lag (the position loop).
    fn engage(initial_slip: f64) -> (Vec<f64>, EngageSlipControl, f64) {
        let cfg = config();
        let c = cfg.sequencer.engage;
        let engaged_m = cfg.lookup.clutch_engaged_m;
        let mut control = EngageSlipControl::new(&c, engaged_m);
        let dt = 1e-3;
        let (mut x, mut slip) = (0.0, initial_slip);
        let mut slips = Vec::new();
        let mut t = 0.0;
        while !control.locked() && t < 2.0 {
            let r = control.step(x, slip, dt);
            x += (r - x) * (dt * 37.5);
            let u = ((x - c.kiss_point_m) / (engaged_m - c.kiss_point_m)).clamp(0.0, 1.0);
            let capacity = c.engaged_torque_n_m * u.powf(c.cushion_exponent);
            let torque = capacity.min(slip.abs() * c.engine_inertia_kg_m2 / dt);
            slip -= slip.signum() * torque * dt / c.engine_inertia_kg_m2;
            slips.push(slip);
            t += dt;
        }
        (slips, control, t)
    }

    #[test]
    fn slip_control_brings_the_slip_down_smoothly_and_ends_locked() {
        for initial in [60.0, -30.0, 8.0] {
            let (slips, control, t) = engage(initial);
            assert!(control.locked(), "{initial} rad/s: locked after {t} s");
            let last = *slips.last().expect("stepped");
            assert!(last.abs() < 2.0, "{initial}: ends at {last} rad/s");
            // Never through zero by more than the lock band (no overshoot into the other
            // direction, which would be a lurch).
            assert!(slips.iter().all(|s| s * initial.signum() > -2.0));
            assert!(t < 1.0, "{initial}: {t} s");
        }
    }

    #[test]
    fn a_matched_clutch_still_closes_to_the_lock_torque_before_the_phase_ends() {
        let (_, control, t) = engage(0.0);
        assert!(control.locked());
        let c = config().sequencer.engage;
        assert!(control.torque_command_n_m() >= c.lock_torque_n_m - 1e-9);
        assert!(t >= c.min_slip_time_s);
    }
}
