//! The detailed AMT plant: three actuators, clutch, select/shift mechanism, synchronizers,
//! shafts, vehicle, torque source and driver, advanced by one fixed-step integrator.
//!
//! # Conventions
//! - Gear ratio `i_k = w_ics / w_os` (> 1 for low gears). The gear wheels run free on the
//!   output shaft and are driven from the countershaft, so gear `k` turns at `w_ics / i_k`.
//!   Synchronizer slip is defined on the output side: `dw_k = w_ics / i_k - w_os`. The
//!   cone torque `T_sync` acts between gear `k` (reflected to the input shaft as
//!   `T_sync / i_k`) and the sleeve, which turns with the output shaft (paper eq. 4a/4b).
//! - The torsional spring of eq. 4 sits between the engaged gear and the output shaft;
//!   its twist is `phi = integral(w_ics / i_k - w_os) dt` since engagement.
//! - The car and wheels are rigidly tied to the output shaft through the final drive:
//!   `J_out = J_os + (m r^2 + J_wheels) / i_fd^2`, `v = w_os r / i_fd`.
//! - Actuator positions are in m after the mechanism; actuator loads are forces on the
//!   linkage, positive when they push towards negative `x`.
//!
//! # Integrator
//! Each tick of length `dt` is split into `ceil(dt / max_substep_s)` equal sub-steps. A
//! sub-step: (1) evaluates every position-dependent load from the current positions
//! (`loads.rs`), (2) advances the three motors (current implicit in R, speed
//! semi-implicit, Coulomb friction as an exact stopping impulse) and the sleeve the shift
//! finger drives ([`crate::synchronizer`]), (3) advances the three shaft speeds by
//! semi-implicit Euler with the dry-friction contacts (clutch, synchronizer cone, brakes
//! and rolling resistance at standstill) solved at velocity level: each contact's torque is
//! the one that makes its slip zero at the end of the sub-step, clipped to its capacity
//! (projected Gauss-Seidel over the contacts, `friction.rs`). This is the stick torque of eq. 2b when it
//! fits the capacity and the slip torque of eq. 2a otherwise; it needs no zero-speed
//! threshold, cannot chatter and never adds energy. The clutch uses the static capacity
//! while stuck and the kinetic one while slipping. (4) Positions follow from the new
//! speeds; then the discrete modes (gate latch, synchronized, engaged) are updated.

use amt_core::config::Document;
use ipc_types::{ACTUATORS, CLUTCH, SELECT, SHIFT, Sensors};

use crate::clutch::ClutchCharacteristic;
use crate::drag::OilDrag;
use crate::driveline::{self, Pedals};
pub use crate::error::PlantError;
use crate::friction::FrictionContacts;
use crate::loads::Loads;
use crate::motor::{DcMotor, MotorLoad, WindingThermal, flush_subnormal};
use crate::params::PlantParams;
use crate::sensors::SensorModel;
pub use crate::state::{
    ActuatorEnergy, ActuatorState, ClutchMode, ClutchState, Counters, EnergyBreakdown,
    FAULT_DOG_CLASH, FAULT_INVALID_DT, FAULT_INVALID_SPEED_REQUEST, FAULT_VOLTAGE_CLAMPED,
    PlantState, SelectorState, ShaftState, TorqueSourceState, VehicleState,
};
use crate::synchronizer::{SleeveContact, SleeveDrive, Synchronizers};
pub use crate::synchronizer::{SleeveState, SyncPhase};
pub use crate::tick::MAX_TICK_S;
use crate::tick::{is_valid_tick, substeps};
use crate::trace::SpeedTrace;

/// What the TCU and the powertrain controller command each tick.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PlantInputs {
    /// Motor terminal voltages `[clutch, select, shift]`, V; clamped to +-supply inside the
    /// plant and counted if out of range.
    pub voltage_v: [f64; ACTUATORS],
    /// The TCU asks the powertrain to ramp drive torque to 0 (and back when false).
    pub torque_cut: bool,
    /// The TCU asks the powertrain to run speed-controlled at this clutch input speed,
    /// rad/s (during a shift, with the clutch open); `None` = torque control. A request
    /// that is not finite or not positive is ignored and counted.
    pub engine_speed_request_rad_s: Option<f64>,
}

/// Where the plant starts: in steady state with `gear` engaged (0 = neutral) at
/// `vehicle_speed_mps`; clutch engaged and stuck; motors at rest holding position.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct InitialCondition {
    /// Engaged gear, 0 (neutral) or 1..=5.
    pub gear: i32,
    /// Vehicle speed, m/s (>= 0).
    pub vehicle_speed_mps: f64,
}

/// How the driver pedals are chosen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DriverMode {
    /// PID follower of the speed trace (default).
    FollowTrace,
    /// Fixed pedals (tests, open-loop scenarios).
    Fixed(Pedals),
}

/// Values derived once from the parameters.
#[derive(Clone, Debug)]
struct Model {
    p: PlantParams,
    motors: [DcMotor; ACTUATORS],
    /// The clutch's springs (clamp force and actuator load against travel).
    clutch: ClutchCharacteristic,
    /// The motors' windings: resistance against temperature, heating.
    windings: [WindingThermal; ACTUATORS],
    ratio_m_per_rad: [f64; ACTUATORS],
    /// Output shaft + wheels + car, referred to the output shaft, kg m^2.
    j_out: f64,
    synchronizers: Synchronizers,
    /// The input shaft's oil drag (none without dissipation).
    drag: OilDrag,
    /// Output shaft speed per vehicle speed, rad/m.
    w_os_per_mps: f64,
    /// The road grade's force as a torque on the output shaft, N m (positive uphill).
    grade_torque_os: f64,
    dissipative: bool,
}

/// The parts of a plant that its parameters make (the model and the sensors), prepared
/// for another parameter set to be swapped in mid-run ([`Plant::swap_variant`]).
#[derive(Clone, Debug)]
pub struct PlantVariant {
    m: Model,
    sensor_model: SensorModel,
}

impl PlantVariant {
    /// The parts `params` make, checked, to be swapped in later ([`Plant::swap_variant`]).
    /// The caller checks the integrator's step ([`PlantParams::check_step`]).
    pub fn new(params: &PlantParams) -> Result<Self, PlantError> {
        params.validate()?;
        let m = Model::new(params)?;
        let sensor_model = SensorModel::new(&m.p.sensors, m.ratio_m_per_rad)?;
        Ok(Self { m, sensor_model })
    }
}

/// Speed trace + plant: the whole simulated vehicle.
#[derive(Clone, Debug)]
pub struct Plant {
    m: Model,
    s: PlantState,
    trace: SpeedTrace,
    driver_mode: DriverMode,
    sensor_model: SensorModel,
    /// What the TCU sees: measured once per tick (after the step), so that a state sent
    /// twice shows the same noise.
    measured: Sensors,
    /// Motors whose bridge is switched off (open terminals), by the safe state.
    bridges_off: [bool; ACTUATORS],
    /// Where a seized linkage holds each actuator (`None`: free), by an injected jam.
    seized_at_m: [Option<f64>; ACTUATORS],
    /// Gears 1..=5 whose blocker ring does not index, by an injected driveline fault.
    engagement_blocked: [bool; GEARS],
    /// The battery's level when a scenario's ramp sets it (`None`: `supply.voltage_v`).
    battery_override_v: Option<f64>,
}

/// Forward gears of the gearbox.
pub const GEARS: usize = 5;

impl Plant {
    /// Builds the plant in the steady state described by `initial`.
    pub fn new(
        params: &PlantParams,
        initial: &InitialCondition,
        trace: SpeedTrace,
    ) -> Result<Self, PlantError> {
        params.validate()?;
        trace.validate()?;
        let m = Model::new(params)?;
        let start = m.start(initial)?;
        let mut s = PlantState::default();
        s.torque_source.cut_factor = 1.0;
        s.bus_voltage_v = m.p.supply.voltage_v;
        for a in &mut s.actuators {
            a.winding_temperature_c = m.p.supply.ambient_temperature_c;
        }
        m.engage_clutch(&mut s);
        m.place_gear(&mut s, start.gear);
        m.steady_driveline(&mut s, &start);
        s.driver.target_mps = trace.target_mps(0.0);
        s.driver.previous_error_mps = s.driver.target_mps - start.speed_mps;
        let sensor_model = SensorModel::new(&m.p.sensors, m.ratio_m_per_rad)?;
        let mut plant = Self {
            m,
            s,
            trace,
            driver_mode: DriverMode::FollowTrace,
            sensor_model,
            measured: Sensors::default(),
            bridges_off: [false; ACTUATORS],
            seized_at_m: [None; ACTUATORS],
            engagement_blocked: [false; GEARS],
            battery_override_v: None,
        };
        plant.refresh_phases();
        // The first sample: no interval yet (the encoder speeds read 0, the motors rest).
        plant.measured = plant.sensor_model.measure(&plant.true_sensors(), f64::NAN);
        Ok(plant)
    }

    /// Exchanges the plant's parameter-made parts with `variant`'s, from the next step on:
    /// the state carries on (the sensors' noise stream and history too); swapping again
    /// restores them. Allocation-free.
    pub fn swap_variant(&mut self, variant: &mut PlantVariant) {
        std::mem::swap(&mut self.m, &mut variant.m);
        variant.sensor_model.swap_state(&mut self.sensor_model);
        std::mem::swap(&mut self.sensor_model, &mut variant.sensor_model);
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.s.time_s
    }

    /// Full internal state.
    pub fn state(&self) -> &PlantState {
        &self.s
    }

    /// Mutable state, for tests and scenario set-up (e.g. giving a motor an initial
    /// current). The plant keeps integrating from whatever is written here; the TCU's
    /// measurement ([`Plant::sensors`]) follows at the next step.
    pub fn state_mut(&mut self) -> &mut PlantState {
        &mut self.s
    }

    /// The parameters the plant runs with.
    pub fn params(&self) -> &PlantParams {
        &self.m.p
    }

    /// The three actuator motors (with the mechanism inertia included).
    pub fn motors(&self) -> &[DcMotor; ACTUATORS] {
        &self.m.motors
    }

    /// The speed trace the driver follows.
    pub fn trace(&self) -> &SpeedTrace {
        &self.trace
    }

    /// Chooses how the driver pedals are set.
    pub fn set_driver_mode(&mut self, mode: DriverMode) {
        self.driver_mode = mode;
    }

    /// Switches bridges off (`true`: the motor's terminals open, no current flows, the
    /// motor neither drives nor brakes) or on again, from the next step. The freewheeling
    /// diodes return an inductive current to the bus within `L I / V_bus` (~15 us for the
    /// clutch motor at 1 A), far below a sub-step, so the current is taken as 0 at once;
    /// the back-EMF stays below the bus (the no-load speed), so no current flows back.
    pub fn set_bridges_off(&mut self, off: [bool; ACTUATORS]) {
        self.bridges_off = off;
    }

    /// Seizes (`true`) or frees the actuators' linkages from the next step: a seized one
    /// stays where it is at the moment it seizes, its motor stalled (the current then rises
    /// to what the winding's resistance lets through). An injected fault
    /// ([`crate::timeline`]); the stop takes the motion's energy.
    pub fn set_linkages_seized(&mut self, seized: [bool; ACTUATORS]) {
        for ((slot, seize), act) in self
            .seized_at_m
            .iter_mut()
            .zip(seized)
            .zip(&self.s.actuators)
        {
            *slot = match (*slot, seize) {
                (Some(x), true) => Some(x),
                (None, true) => Some(act.position_m),
                (_, false) => None,
            };
        }
    }

    /// Blocks (`true`) or frees the engagement of gears 1..=5 from the next step: a
    /// blocked gear's blocker ring does not index however well it is synchronized, so a
    /// sleeve that has not passed it stays at ring contact (the cone, pressed, holds the
    /// gear at the output's speed). An injected fault ([`crate::timeline`]).
    pub fn set_engagements_blocked(&mut self, blocked: [bool; GEARS]) {
        self.engagement_blocked = blocked;
    }

    /// Sets the battery's level from the next step (`None`: back to `supply.voltage_v`);
    /// a scenario's supply ramp ([`crate::timeline`]).
    pub fn set_battery_override(&mut self, level_v: Option<f64>) {
        self.battery_override_v = level_v;
    }

    /// Actuator `actuator`'s motor as it is now: its resistance and torque constant at
    /// its winding's temperature.
    pub fn motor_now(&self, actuator: usize) -> Option<DcMotor> {
        let motor = self.m.motors.get(actuator)?;
        let winding = self.m.windings.get(actuator)?;
        let act = self.s.actuators.get(actuator)?;
        Some(winding.motor_at(motor, act.winding_temperature_c))
    }

    /// The battery's level now (before the harness), V.
    pub fn battery_voltage_v(&self) -> f64 {
        self.battery_override_v.unwrap_or(self.m.p.supply.voltage_v)
    }

    /// Voltage that holds actuator `actuator` still at its present position against the
    /// present position-dependent load (linkage friction ignored), V: at the winding's
    /// present resistance, as a command of the nominal supply (the harness's sag with
    /// the present bus current taken in).
    pub fn holding_voltage_v(&self, actuator: usize) -> f64 {
        let loads = Loads::of(&self.m.p, &self.m.clutch, &self.s);
        match (
            self.m.motors.get(actuator),
            self.m.windings.get(actuator),
            self.s.actuators.get(actuator),
            loads.force_n.get(actuator),
            self.m.ratio_m_per_rad.get(actuator),
        ) {
            (Some(motor), Some(winding), Some(act), Some(f), Some(r)) => {
                let hot = winding.motor_at(motor, act.winding_temperature_c);
                // A bus sagged to nothing leaves no duty cycle that would hold it.
                let bus_v = self.s.bus_voltage_v.max(1e-9);
                hot.holding_voltage_v(r * f) * self.m.p.supply.nominal_voltage_v / bus_v
            }
            _ => 0.0,
        }
    }

    /// What the TCU sees: the sensor model's measurement of this tick (`[sensors]` of
    /// plant.toml; the true values when `sensors.enabled = false`).
    pub fn sensors(&self) -> Sensors {
        self.measured
    }

    /// The true values of what the TCU measures (for logs and tests).
    pub fn true_sensors(&self) -> Sensors {
        let s = &self.s;
        Sensors {
            position_m: s.actuators.map(|a| a.position_m),
            motor_speed_rad_s: s.actuators.map(|a| a.motor.speed_rad_s),
            motor_current_a: s.actuators.map(|a| a.motor.current_a),
            engine_speed_rad_s: s.shafts.engine_rad_s,
            input_shaft_speed_rad_s: s.shafts.input_rad_s,
            output_shaft_speed_rad_s: s.shafts.output_rad_s,
            vehicle_speed_mps: s.vehicle.speed_mps,
            accel_pedal: s.driver.pedals.accel,
            brake_pedal: s.driver.pedals.brake,
            engaged_gear: s.shafts.engaged_gear,
            fault_flags: s.fault_flags,
            supply_voltage_v: s.bus_voltage_v,
        }
    }

    /// Stored energy by part, J.
    pub fn energy(&self) -> EnergyBreakdown {
        let loads = Loads::of(&self.m.p, &self.m.clutch, &self.s);
        let s = &self.s;
        let actuators = std::array::from_fn(|a| {
            let (magnetic_j, kinetic_j) = self.m.motors[a].energy_j(&s.actuators[a].motor);
            ActuatorEnergy {
                magnetic_j,
                kinetic_j,
                potential_j: loads.potential_j[a],
            }
        });
        let h = &self.m.p.shafts;
        let ke = |j: f64, w: f64| 0.5 * j * w * w;
        EnergyBreakdown {
            actuators,
            engine_side_kinetic_j: ke(h.engine_side_inertia_kg_m2, s.shafts.engine_rad_s),
            input_shaft_kinetic_j: ke(h.input_shaft_inertia_kg_m2, s.shafts.input_rad_s),
            output_kinetic_j: ke(self.m.j_out, s.shafts.output_rad_s),
            torsion_potential_j: if s.shafts.engaged_gear != 0 {
                0.5 * h.torsion_stiffness_n_m_per_rad * s.shafts.twist_rad * s.shafts.twist_rad
            } else {
                0.0
            },
        }
    }

    /// Advances the plant by one tick of `dt_s` seconds. Never allocates or panics; an
    /// invalid `dt_s` (not finite, <= 0 or > [`MAX_TICK_S`]) leaves the state unchanged and
    /// is counted. A non-finite voltage command is applied as 0 V (and counted like a
    /// clamped one). Whether the parameters can be stepped stably at `dt_s` is checked once
    /// beforehand by [`PlantParams::check_step`].
    pub fn step(&mut self, inputs: &PlantInputs, dt_s: f64) {
        if !is_valid_tick(dt_s) {
            self.s.counters.invalid_dt += 1;
            self.s.fault_flags = FAULT_INVALID_DT;
            self.measured.fault_flags = FAULT_INVALID_DT;
            return;
        }
        let (volts, mut faults) = self.apply_voltages(&inputs.voltage_v);
        // Driver and torque cut act at the tick rate.
        self.update_driver(dt_s);
        faults |= self.command_torque_source(inputs, dt_s);
        self.s.vehicle.brake_force_n =
            self.s.driver.pedals.brake * self.m.p.vehicle.brake_force_max_n;
        let clashes_before = self.s.counters.dog_clashes;
        let n = self.integrate(&volts, dt_s);
        if self.s.sleeves.iter().any(|x| x.clashing)
            || self.s.counters.dog_clashes != clashes_before
        {
            faults |= FAULT_DOG_CLASH;
        }
        self.s.counters.substeps += u64::from(n);
        self.s.counters.ticks += 1;
        self.s.time_s += dt_s;
        self.s.fault_flags = faults;
        self.measured = self.sensor_model.measure(&self.true_sensors(), dt_s);
    }

    /// The voltage commands clamped to the nominal supply (a duty cycle of at most 100 %;
    /// a non-finite one to 0 V), recorded as applied; each one changed is counted and
    /// raises [`FAULT_VOLTAGE_CLAMPED`].
    fn apply_voltages(&mut self, commands: &[f64; ACTUATORS]) -> ([f64; ACTUATORS], u32) {
        let mut faults = 0;
        let supply = self.m.p.supply.nominal_voltage_v;
        let mut volts = [0.0; ACTUATORS];
        for (a, v) in volts.iter_mut().enumerate() {
            let cmd = commands[a];
            *v = if cmd.is_finite() {
                cmd.clamp(-supply, supply)
            } else {
                0.0
            };
            if *v != cmd {
                self.s.counters.voltage_clamped[a] += 1;
                faults |= FAULT_VOLTAGE_CLAMPED;
            }
            self.s.actuators[a].voltage_v = *v;
        }
        (volts, faults)
    }

    /// The driver's pedals for this tick: the trace follower's, or the fixed ones.
    fn update_driver(&mut self, dt_s: f64) {
        let t = self.s.time_s;
        match self.driver_mode {
            DriverMode::FollowTrace => {
                let target = self.trace.target_mps(t);
                let accel = self.trace.target_accel_mps2(t);
                driveline::driver_update(
                    &self.m.p.driver,
                    &mut self.s.driver,
                    target,
                    accel,
                    self.s.vehicle.speed_mps,
                    dt_s,
                );
            }
            DriverMode::Fixed(pedals) => {
                // A pedal that is not a number counts as released.
                let pedal = |x: f64| if x.is_nan() { 0.0 } else { x.clamp(0.0, 1.0) };
                self.s.driver.target_mps = self.trace.target_mps(t);
                self.s.driver.pedals = Pedals {
                    accel: pedal(pedals.accel),
                    brake: pedal(pedals.brake),
                };
            }
        }
    }

    /// The TCU's requests to the torque source for this tick: the torque-cut ramp and the
    /// speed request (capped at the speed limit). An invalid request is ignored, counted,
    /// and returned as [`FAULT_INVALID_SPEED_REQUEST`].
    fn command_torque_source(&mut self, inputs: &PlantInputs, dt_s: f64) -> u32 {
        let mut faults = 0;
        let rate = self.m.p.powertrain.torque_cut_rate_per_s * dt_s;
        let source = &mut self.s.torque_source;
        source.cut_factor = if inputs.torque_cut {
            (source.cut_factor - rate).max(0.0)
        } else {
            (source.cut_factor + rate).min(1.0)
        };
        let request = match inputs.engine_speed_request_rad_s {
            Some(w) if w.is_finite() && w > 0.0 => {
                Some(w.min(self.m.p.powertrain.speed_limit_rad_s))
            }
            Some(_) => {
                self.s.counters.invalid_speed_requests += 1;
                faults |= FAULT_INVALID_SPEED_REQUEST;
                None
            }
            None => None,
        };
        source.speed_controlled = request.is_some();
        source.speed_request_rad_s = request.unwrap_or(0.0);
        faults
    }

    /// Integrates a tick of `dt_s` in equal sub-steps; returns the number of sub-steps.
    fn integrate(&mut self, volts: &[f64; ACTUATORS], dt_s: f64) -> u32 {
        // dt <= 1 s and the validated max_substep >= 1 us bound it by 1e6.
        let n = substeps(dt_s, self.m.p.integrator.max_substep_s);
        let h = dt_s / f64::from(n);
        for _ in 0..n {
            self.substep(volts, h);
        }
        n
    }

    /// Moves the active sleeve `g` over a sub-step `h`, after the actuators (see
    /// [`Synchronizers::advance`]).
    fn advance_sleeve(&mut self, g: usize, h: f64) -> SleeveContact {
        let s = &mut self.s;
        let drive = SleeveDrive {
            finger_position_m: s.actuators[SHIFT].position_m,
            finger_speed_m_s: s.actuators[SHIFT].speed_m_s,
            input_rad_s: s.shafts.input_rad_s,
            output_rad_s: s.shafts.output_rad_s,
            torsion_torque_n_m: s.shafts.torsion_torque_n_m,
        };
        match s.sleeves.get_mut(g) {
            Some(sleeve) => self.m.synchronizers.advance(g, sleeve, &drive, h),
            None => SleeveContact::default(),
        }
    }

    /// One sub-step of length `h`: (1) the loads, (2) the actuators and the sleeve they
    /// drive, (3) the shafts with the friction contacts and the dog chamfers, (4) the tooth
    /// phases (counting the ratchets as dog clashes) and the discrete modes.
    fn substep(&mut self, volts: &[f64; ACTUATORS], h: f64) {
        let loads = Loads::of(&self.m.p, &self.m.clutch, &self.s);
        self.advance_actuators(volts, &loads, h);
        let sleeve_contact = loads
            .active_sleeve
            .map_or_else(SleeveContact::default, |g| self.advance_sleeve(g, h));
        let cone_impulse = self.advance_shafts(&sleeve_contact, h);
        if let Some(sleeve) = loads.active_sleeve.and_then(|g| self.s.sleeves.get_mut(g)) {
            self.m.synchronizers.settle_ring(
                sleeve,
                &sleeve_contact,
                -cone_impulse / h,
                &self.engagement_blocked,
            );
        }
        let (w_in, w_out) = (self.s.shafts.input_rad_s, self.s.shafts.output_rad_s);
        for (g, sleeve) in self.s.sleeves.iter_mut().enumerate() {
            self.s.counters.dog_clashes +=
                self.m.synchronizers.turn_dogs(g, sleeve, w_in, w_out, h);
        }
        self.update_modes(loads.active_sleeve);
    }

    /// (2) The three motors under their `loads` at the bus voltage the harness leaves,
    /// their windings' heat, and the mechanisms' travel.
    fn advance_actuators(&mut self, volts: &[f64; ACTUATORS], loads: &Loads, h: f64) {
        let bus_v = self.bus_voltage_v(volts);
        self.s.bus_voltage_v = bus_v;
        let m = &self.m;
        // The TCU commands a duty cycle of the nominal supply; the bridge switches the bus.
        let bus_fraction = bus_v / m.p.supply.nominal_voltage_v;
        for (a, &volt) in volts.iter().enumerate() {
            let r = m.ratio_m_per_rad[a];
            let load = MotorLoad {
                torque_n_m: r * loads.force_n[a],
                viscous_n_m_s_per_rad: r * r * loads.viscous_n_s_per_m[a],
                coulomb_n_m: r * loads.coulomb_n[a],
            };
            let act = &mut self.s.actuators[a];
            act.load_force_n = loads.force_n[a];
            let winding = &m.windings[a];
            let motor = winding.motor_at(&m.motors[a], act.winding_temperature_c);
            let open = self.bridges_off[a];
            if open {
                // Open terminals: they float at the back-EMF, nothing flows.
                act.motor.current_a = 0.0;
                act.terminal_voltage_v = motor.torque_constant_n_m_per_a * act.motor.speed_rad_s;
            } else {
                act.terminal_voltage_v = volt * bus_fraction;
            }
            motor.step(
                &mut act.motor,
                act.terminal_voltage_v,
                &load,
                h,
                m.dissipative,
            );
            if open {
                act.motor.current_a = 0.0;
            }
            if m.dissipative {
                let loss_w = motor.resistance_ohm * act.motor.current_a * act.motor.current_a;
                act.winding_temperature_c = winding.step_c(act.winding_temperature_c, loss_w, h);
            }
            act.speed_m_s = r * act.motor.speed_rad_s;
            act.position_m += h * act.speed_m_s;
            if let Some(x) = self.seized_at_m[a] {
                act.motor.speed_rad_s = 0.0;
                act.speed_m_s = 0.0;
                act.position_m = x;
            }
        }
    }

    /// The bus voltage behind the shared harness, V: the supply less `R_harness I_bus`,
    /// the bus current being what the bridges draw, `sum d_i I_i` with the duty cycles
    /// `d_i = V_i / V_supply` (power in = power out of an ideal bridge), from the currents
    /// of the last sub-step (the harness's `R h / L` is below 1 %, so explicit is stable).
    /// The lossless test mode (`integrator.dissipation = false`) has an ideal supply.
    fn bus_voltage_v(&self, volts: &[f64; ACTUATORS]) -> f64 {
        let supply = &self.m.p.supply;
        let battery_v = self.battery_voltage_v();
        if !self.m.dissipative {
            return battery_v;
        }
        let bus_current_a: f64 = volts
            .iter()
            .zip(&self.s.actuators)
            .map(|(v, a)| v / supply.nominal_voltage_v * a.motor.current_a)
            .sum();
        // A bridge cannot turn the bus's polarity round, however large the current.
        (battery_v - supply.harness_resistance_ohm * bus_current_a).max(0.0)
    }

    /// (3) The shafts over a sub-step `h`: the torsion spring and the torque source, the
    /// free speeds (with the dog chamfers' torque of `sleeve_contact`), then the friction
    /// contacts (clutch, the cone of `sleeve_contact`, the ground); stores shafts, clutch
    /// and vehicle and returns the cone's impulse, N m s.
    fn advance_shafts(&mut self, sleeve_contact: &SleeveContact, h: f64) -> f64 {
        let engaged_ratio = self.m.p.gears.ratio(self.s.shafts.engaged_gear);
        let torsion = self.torsion_torque_n_m(engaged_ratio);
        self.s.shafts.torsion_torque_n_m = torsion;
        let t_in = self.source_torque_n_m();
        self.s.torque_source.torque_n_m = t_in;
        let mut w = self.free_speeds(engaged_ratio, torsion, t_in, h);
        if let Some((i, t_gear)) = sleeve_contact.dog {
            // Between the gear (turning with the input shaft through its ratio) and the
            // sleeve (with the output shaft); bounded by the axial force, so explicit.
            let sh = &self.m.p.shafts;
            w[1] += h * t_gear / (i * sh.input_shaft_inertia_kg_m2);
            w[2] -= h * t_gear / self.m.j_out;
        }
        let contacts = self.friction_contacts(sleeve_contact, h);
        let impulse = contacts.solve(&mut w, self.m.p.integrator.friction_iterations);
        let st = &mut self.s.shafts;
        st.engine_rad_s = flush_subnormal(w[0]);
        st.input_rad_s = flush_subnormal(w[1]);
        st.output_rad_s = flush_subnormal(w[2]);
        if let Some(i) = engaged_ratio {
            st.twist_rad += h * (w[1] / i - w[2]);
        }
        self.store_clutch(&contacts, &impulse, &w, h);
        self.store_vehicle(w[2], h);
        impulse[1]
    }

    /// Torque in the torsion spring-damper between the engaged gear (`engaged_ratio`) and
    /// the output shaft, N m (0 in neutral).
    fn torsion_torque_n_m(&self, engaged_ratio: Option<f64>) -> f64 {
        let sh = &self.m.p.shafts;
        let st = &self.s.shafts;
        match engaged_ratio {
            Some(i) => {
                let c = if self.m.dissipative {
                    sh.torsion_damping_n_m_s_per_rad
                } else {
                    0.0
                };
                sh.torsion_stiffness_n_m_per_rad * st.twist_rad
                    + c * (st.input_rad_s / i - st.output_rad_s)
            }
            None => 0.0,
        }
    }

    /// Torque of the torque source on the clutch input side, N m: the speed loop on the
    /// TCU's request, or the pedal's demand scaled by the torque cut.
    fn source_torque_n_m(&self) -> f64 {
        let p = &self.m.p;
        let diss = self.m.dissipative;
        let sh = &p.shafts;
        let w_c = self.s.shafts.engine_rad_s;
        let source = &self.s.torque_source;
        if source.speed_controlled {
            // Torque-limited speed loop on the TCU's request: drive and drag alike are
            // replaced by what holds the requested speed. The engine controller knows its
            // own viscous drag and feeds it forward, so the proportional loop holds the
            // request without a steady error.
            let pt = &p.powertrain;
            let gain = sh.engine_side_inertia_kg_m2 * pt.speed_control_bandwidth_rad_s;
            let drag = if diss {
                sh.engine_side_damping_n_m_s_per_rad * source.speed_request_rad_s
            } else {
                0.0
            };
            (gain * (source.speed_request_rad_s - w_c) + drag).clamp(
                -pt.speed_control_max_torque_n_m,
                pt.speed_control_max_torque_n_m,
            )
        } else {
            let pedal = self.s.driver.pedals.accel;
            source.cut_factor * driveline::demanded_torque_n_m(&p.powertrain, pedal, w_c, diss)
        }
    }

    /// Shaft speeds `[w_c, w_ics, w_os]` after a sub-step `h` without the friction
    /// contacts: semi-implicit Euler with the source torque `t_in`, the `torsion` torque
    /// (through `engaged_ratio` to the input shaft), the engine side's viscous drag, the
    /// input shaft's oil drag (which never reverses it) and the road load's speed terms.
    fn free_speeds(&self, engaged_ratio: Option<f64>, torsion: f64, t_in: f64, h: f64) -> [f64; 3] {
        let m = &self.m;
        let sh = &m.p.shafts;
        let st = &self.s.shafts;
        let (j_c, j_is, j_out) = (
            sh.engine_side_inertia_kg_m2,
            sh.input_shaft_inertia_kg_m2,
            m.j_out,
        );
        let speed = st.output_rad_s / m.w_os_per_mps;
        let (b_c, road) = if m.dissipative {
            (
                sh.engine_side_damping_n_m_s_per_rad,
                driveline::road_load_speed_terms_n(&m.p.vehicle, speed) / m.w_os_per_mps,
            )
        } else {
            (0.0, 0.0)
        };
        // The slope is not dissipative: it acts with or without the losses.
        let road = road + m.grade_torque_os;
        let gb = engaged_ratio.map_or(0.0, |i| torsion / i);
        let w_is = st.input_rad_s + h * -gb / j_is;
        [
            st.engine_rad_s + h * (t_in - b_c * st.engine_rad_s) / j_c,
            m.drag.decelerate(w_is, st.input_rad_s, j_is, h),
            st.output_rad_s + h * (torsion - road) / j_out,
        ]
    }

    /// The dry-friction contacts of a sub-step `h` over `(w_c, w_ics, w_os)`: the clutch
    /// (static capacity while stuck, kinetic otherwise), the synchronizer cone of
    /// `sleeve_contact`, and the ground (rolling resistance and brakes).
    fn friction_contacts(&self, sleeve_contact: &SleeveContact, h: f64) -> FrictionContacts {
        let m = &self.m;
        let p = &m.p;
        let sh = &p.shafts;
        let clutch_cl = &p.clutch;
        let normal = self
            .m
            .clutch
            .clamp_force_n(self.s.actuators[CLUTCH].position_m);
        let mu = if self.s.clutch.mode == ClutchMode::Stuck {
            clutch_cl.mu_static
        } else {
            clutch_cl.mu_kinetic
        };
        let clutch_cap = mu * clutch_cl.faces * normal * clutch_cl.mean_radius_m;
        let (cone_ratio, cone_cap) = sleeve_contact.cone.unwrap_or((1.0, 0.0));
        let rolling = if m.dissipative {
            p.vehicle.road_load_a_n
        } else {
            0.0
        };
        let ground_cap = (rolling + self.s.vehicle.brake_force_n) / m.w_os_per_mps;
        FrictionContacts {
            rows: [
                [1.0, -1.0, 0.0],
                [0.0, 1.0 / cone_ratio, -1.0],
                [0.0, 0.0, 1.0],
            ],
            bounds: [clutch_cap * h, cone_cap * h, ground_cap * h],
            inv_j: [
                1.0 / sh.engine_side_inertia_kg_m2,
                1.0 / sh.input_shaft_inertia_kg_m2,
                1.0 / m.j_out,
            ],
            clutch_normal_n: normal,
            clutch_capacity_n_m: clutch_cap,
        }
    }

    /// Clutch bookkeeping after the contacts' `impulse` over a sub-step `h`, with the new
    /// speeds `w`.
    fn store_clutch(
        &mut self,
        contacts: &FrictionContacts,
        impulse: &[f64; 3],
        w: &[f64; 3],
        h: f64,
    ) {
        let cl = &mut self.s.clutch;
        let clutch_cap = contacts.clutch_capacity_n_m;
        cl.normal_force_n = contacts.clutch_normal_n;
        cl.torque_n_m = -impulse[0] / h;
        cl.capacity_n_m = clutch_cap;
        cl.slip_rad_s = w[0] - w[1];
        cl.mode = if clutch_cap <= 0.0 {
            ClutchMode::Open
        } else if impulse[0].abs() < contacts.bounds[0] {
            ClutchMode::Stuck
        } else {
            ClutchMode::Slipping
        };
    }

    /// The vehicle after a sub-step `h` ending at output shaft speed `w_os`.
    fn store_vehicle(&mut self, w_os: f64, h: f64) {
        let m = &self.m;
        let vs = &mut self.s.vehicle;
        vs.speed_mps = w_os / m.w_os_per_mps;
        vs.position_m += h * vs.speed_mps;
        vs.road_load_n = if m.dissipative {
            driveline::road_load_n(&m.p.vehicle, vs.speed_mps)
        } else {
            0.0
        };
    }

    /// Updates the gate latch, synchronizer latches and engagement after a sub-step.
    fn update_modes(&mut self, active: Option<usize>) {
        let sel = &self.m.p.select;
        let x_sel = self.s.actuators[SELECT].position_m;
        let x_sh = self.s.actuators[SHIFT].position_m;
        let finger =
            (0..3).find(|&g| (x_sel - sel.gate_positions_m[g]).abs() <= sel.gate_half_width_m);
        self.s.selector.finger_gate = finger;
        if x_sh.abs() <= sel.shift_neutral_window_m {
            self.s.selector.latched_gate = None;
        } else if self.s.selector.latched_gate.is_none() {
            self.s.selector.latched_gate = active.or(finger);
        }

        let (w_in, w_out) = (self.s.shafts.input_rad_s, self.s.shafts.output_rad_s);
        let blocked = self.engagement_blocked;
        let mut engaged_gear = 0;
        for (g, sleeve) in self.s.sleeves.iter_mut().enumerate() {
            let update = self.m.synchronizers.update_sleeve(
                g,
                sleeve,
                active == Some(g),
                (w_in, w_out),
                &blocked,
            );
            if update.engagement_changed {
                self.s.shafts.twist_rad = 0.0;
                if sleeve.engaged {
                    self.s.counters.gear_engagements += 1;
                }
            }
            if let Some(gear) = update.engaged_gear {
                engaged_gear = gear;
            }
        }
        self.s.shafts.engaged_gear = engaged_gear;
    }

    /// Recomputes derived mode fields from positions (after construction).
    fn refresh_phases(&mut self) {
        let active = self.s.selector.latched_gate.or(self.s.selector.finger_gate);
        self.update_modes(active);
    }
}

impl Model {
    /// The model of the (validated) parameters `params`.
    fn new(params: &PlantParams) -> Result<Self, PlantError> {
        let p = params.clone();
        let mech = p.mechanism.to_array();
        let motor_params = p.motor.to_array();
        let motors: [DcMotor; ACTUATORS] = std::array::from_fn(|a| {
            let r = mech[a].ratio_m_per_rad;
            DcMotor::from_params(&motor_params[a], mech[a].moving_mass_kg * r * r)
        });
        let ambient_c = p.supply.ambient_temperature_c;
        Ok(Self {
            motors,
            clutch: p.clutch.characteristic()?,
            windings: std::array::from_fn(|a| {
                WindingThermal::from_params(&motor_params[a], ambient_c)
            }),
            ratio_m_per_rad: std::array::from_fn(|a| mech[a].ratio_m_per_rad),
            j_out: p.output_inertia_kg_m2(),
            synchronizers: Synchronizers::new(&p),
            drag: if p.integrator.dissipation {
                OilDrag::new(&p.drag)
            } else {
                OilDrag::none()
            },
            w_os_per_mps: p.output_rad_per_m(),
            grade_torque_os: driveline::grade_force_n(&p.vehicle) / p.output_rad_per_m(),
            dissipative: p.integrator.dissipation,
            p,
        })
    }

    /// The initial condition checked against the parameters: a gear 0..=5, a speed from 0
    /// to the top speed, and an input speed in that gear within the speed limit.
    fn start(&self, initial: &InitialCondition) -> Result<Start, PlantError> {
        let gear = initial.gear;
        if !(0..=5).contains(&gear) {
            return Err(PlantError::InvalidGear(gear));
        }
        let speed = initial.vehicle_speed_mps;
        // The road-load check of `PlantParams::check_step` holds up to the top speed.
        if !(speed.is_finite() && speed >= 0.0 && speed <= self.p.top_speed_mps()) {
            return Err(PlantError::InvalidSpeed(speed));
        }
        let w_os = speed * self.w_os_per_mps;
        let ratio = self.p.gears.ratio(gear);
        let w_in = ratio.map_or(0.0, |i| w_os * i);
        let limit = self.p.powertrain.speed_limit_rad_s;
        if w_in > limit {
            return Err(PlantError::OverSpeed {
                input_rad_s: w_in,
                limit_rad_s: limit,
            });
        }
        Ok(Start {
            gear,
            ratio,
            speed_mps: speed,
            output_rad_s: w_os,
            input_rad_s: w_in,
        })
    }

    /// Clutch engaged and stuck, its motor holding the springs' load there (normally
    /// closed: none; normally open: the clamp load).
    fn engage_clutch(&self, s: &mut PlantState) {
        let x_cl = self.p.clutch.engaged_position_m;
        let actuator = &mut s.actuators[CLUTCH];
        actuator.position_m = x_cl;
        let clamp_n = self.clutch.clamp_force_n(x_cl);
        let actuator_load_n = self.clutch.actuator_force_n(x_cl);
        actuator.motor.current_a = self.ratio_m_per_rad[CLUTCH] * actuator_load_n
            / self.motors[CLUTCH].torque_constant_n_m_per_a;
        actuator.motor.angle_rad = x_cl / self.ratio_m_per_rad[CLUTCH];
        s.clutch.mode = ClutchMode::Stuck;
        s.clutch.normal_force_n = clamp_n;
    }

    /// `gear` in: the selector at the gate of its sleeve, the sleeve engaged at its rest
    /// position (neutral: the selector at the first gate); the motors' angles to match.
    fn place_gear(&self, s: &mut PlantState, gear: i32) {
        let p = &self.p;
        match (gear, p.gears.sleeve_side(gear)) {
            (1..=5, Some((g, side))) => {
                let x_sh = side * p.synchronizer.gear_position_m;
                s.actuators[SELECT].position_m = p.select.gate_positions_m[g];
                s.actuators[SHIFT].position_m = x_sh;
                s.selector = SelectorState {
                    finger_gate: Some(g),
                    latched_gate: Some(g),
                };
                s.sleeves[g] = SleeveState {
                    position_m: x_sh,
                    phase: SyncPhase::Engaged,
                    gear,
                    synchronized: true,
                    engaged: true,
                    ..SleeveState::default()
                };
                s.shafts.engaged_gear = gear;
            }
            _ => {
                s.actuators[SELECT].position_m = p.select.gate_positions_m[0];
                s.selector = SelectorState {
                    finger_gate: Some(0),
                    latched_gate: None,
                };
            }
        }
        for a in [SELECT, SHIFT] {
            s.actuators[a].motor.angle_rad = s.actuators[a].position_m / self.ratio_m_per_rad[a];
        }
    }

    /// Shafts at matching speeds; in gear the torsion carries the steady road load and the
    /// pedal supplies it.
    fn steady_driveline(&self, s: &mut PlantState, start: &Start) {
        s.shafts.engine_rad_s = start.input_rad_s;
        s.shafts.input_rad_s = start.input_rad_s;
        s.shafts.output_rad_s = start.output_rad_s;
        s.vehicle.speed_mps = start.speed_mps;
        let road_n = if self.dissipative {
            driveline::road_load_n(&self.p.vehicle, start.speed_mps)
        } else {
            0.0
        };
        s.vehicle.road_load_n = road_n;
        let road_torque_os = road_n / self.w_os_per_mps + self.grade_torque_os;
        if let Some(i) = start.ratio {
            s.shafts.twist_rad = road_torque_os / self.p.shafts.torsion_stiffness_n_m_per_rad;
            s.shafts.torsion_torque_n_m = road_torque_os;
            self.steady_pedal(s, start, road_torque_os / i);
        }
    }

    /// The clutch torque and the pedal (through the driver's integral) that hold the
    /// steady state in gear against `road_torque_in`, the road load at the input shaft.
    fn steady_pedal(&self, s: &mut PlantState, start: &Start, road_torque_in: f64) {
        let w_in = start.input_rad_s;
        let h = &self.p.shafts;
        let engine_drag = if self.dissipative {
            h.engine_side_damping_n_m_s_per_rad * w_in
        } else {
            0.0
        };
        s.clutch.torque_n_m = road_torque_in + self.drag.torque_n_m(w_in);
        let needed = s.clutch.torque_n_m + engine_drag;
        let pt = &self.p.powertrain;
        let overrun = if self.dissipative {
            driveline::overrun_torque_n_m(pt, w_in)
        } else {
            0.0
        };
        let full = driveline::full_load_torque_n_m(pt, w_in);
        let span = full - overrun;
        let ki = self.p.driver.ki_per_m;
        if start.speed_mps > 0.0 && span > 0.0 && ki > 0.0 {
            let pedal = ((needed - overrun) / span).clamp(0.0, 1.0);
            s.driver.integral_m = pedal / ki;
            s.driver.pedals.accel = pedal;
            s.torque_source.torque_n_m = overrun + pedal * span;
        }
    }
}

/// The initial condition as checked by [`Model::start`].
#[derive(Clone, Copy, Debug)]
struct Start {
    /// Engaged gear, 0 (neutral) or 1..=5.
    gear: i32,
    /// Its ratio (`None` in neutral).
    ratio: Option<f64>,
    /// Vehicle speed, m/s.
    speed_mps: f64,
    /// Output shaft speed, rad/s.
    output_rad_s: f64,
    /// Input side speed (0 in neutral), rad/s.
    input_rad_s: f64,
}
