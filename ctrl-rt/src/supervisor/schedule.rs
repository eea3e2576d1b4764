//! Shift schedule: which gear the vehicle should be in.

use crate::config::ScheduleConfig;

/// Gear choice from vehicle speed and accelerator pedal.
///
/// Each gear step `g <-> g+1` has an upshift line and a lower downshift line (the gap is
/// the hysteresis that keeps the schedule from hunting). A line's speed is interpolated
/// linearly in the pedal between its pedal-0 and pedal-1 values, so a driver who presses
/// harder shifts up later (more power) and down earlier (kick-down). The pedal is low-pass
/// filtered first, so the driver model's pedal ripple does not move the lines every tick.
/// Below the standstill speed the answer is gear 1. Timing rules (no shift while one is
/// running, minimum interval) belong to the caller ([`crate::Tcu`]).
#[derive(Clone, Debug)]
pub struct ShiftSchedule {
    config: ScheduleConfig,
    top_gear: i32,
    pedal_filtered: f64,
    initialized: bool,
}

fn lerp(pedal: f64, at0: f64, at1: f64) -> f64 {
    at0 + (at1 - at0) * pedal
}

impl ShiftSchedule {
    /// A schedule over gears `1..=top_gear` (the config is assumed validated:
    /// `top_gear - 1` lines per table).
    pub fn new(config: &ScheduleConfig, top_gear: i32) -> Self {
        Self {
            config: config.clone(),
            top_gear: top_gear.max(1),
            pedal_filtered: 0.0,
            initialized: false,
        }
    }

    /// The highest gear it chooses.
    pub fn top_gear(&self) -> i32 {
        self.top_gear
    }

    /// Filtered accelerator pedal, 0..=1.
    pub fn pedal_filtered(&self) -> f64 {
        self.pedal_filtered
    }

    /// Advance the pedal filter by one step. Non-finite pedal values are ignored.
    pub fn update_pedal(&mut self, pedal: f64, dt_s: f64) {
        if !pedal.is_finite() {
            return;
        }
        let pedal = pedal.clamp(0.0, 1.0);
        if !self.initialized {
            self.pedal_filtered = pedal;
            self.initialized = true;
            return;
        }
        let tau = self.config.pedal_filter_time_s;
        if tau <= 0.0 {
            self.pedal_filtered = pedal;
        } else if dt_s.is_finite() && dt_s > 0.0 {
            self.pedal_filtered += (pedal - self.pedal_filtered) * dt_s / (tau + dt_s);
        }
    }

    /// Speed above which gear `gear` shifts up, at `pedal`, m/s (`None` in top gear).
    pub fn upshift_speed_mps(&self, gear: i32, pedal: f64) -> Option<f64> {
        let index = usize::try_from(gear.checked_sub(1)?).ok()?;
        let at0 = *self.config.upshift_mps_pedal0.get(index)?;
        let at1 = *self.config.upshift_mps_pedal1.get(index)?;
        Some(lerp(pedal.clamp(0.0, 1.0), at0, at1))
    }

    /// Speed below which gear `gear` shifts down, at `pedal`, m/s (`None` in gear 1).
    pub fn downshift_speed_mps(&self, gear: i32, pedal: f64) -> Option<f64> {
        let index = usize::try_from(gear.checked_sub(2)?).ok()?;
        let at0 = *self.config.downshift_mps_pedal0.get(index)?;
        let at1 = *self.config.downshift_mps_pedal1.get(index)?;
        Some(lerp(pedal.clamp(0.0, 1.0), at0, at1))
    }

    /// The gear the schedule wants, given the gear engaged now (0 = neutral), the vehicle
    /// speed and a pedal value (normally [`ShiftSchedule::pedal_filtered`]). Several steps
    /// at once are possible (e.g. braking hard to a stop in 3rd gives 1).
    pub fn desired_gear(&self, current_gear: i32, vehicle_speed_mps: f64, pedal: f64) -> i32 {
        if !vehicle_speed_mps.is_finite() {
            return current_gear;
        }
        let speed = vehicle_speed_mps.abs();
        if speed < self.config.standstill_mps {
            return 1;
        }
        let mut gear = current_gear.clamp(1, self.top_gear);
        while let Some(up) = self.upshift_speed_mps(gear, pedal) {
            if speed > up {
                gear += 1;
            } else {
                break;
            }
        }
        while let Some(down) = self.downshift_speed_mps(gear, pedal) {
            if speed < down {
                gear -= 1;
            } else {
                break;
            }
        }
        gear
    }
}
