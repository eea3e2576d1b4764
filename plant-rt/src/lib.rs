//! Detailed plant of an Automated Manual Transmission (AMT) in a P2 hybrid car.
//!
//! An AMT is a manual gearbox whose clutch and gear lever are worked by actuators: here
//! three permanent-magnet DC motors move the clutch release lever, the synchro-select
//! finger (which picks one of three shift rails, the "gates") and the synchro-shift finger
//! (which pushes the chosen synchronizer sleeve into a gear). A synchronizer brings the
//! free-running gear wheel to the output-shaft speed by cone friction before the dog
//! teeth may engage. This crate simulates that hardware for hardware-in-the-loop
//! rehearsal, after section 2.1 of the AMT-MPC paper: motors with armature inductance,
//! dry clutch with stick-slip, gate interlock, three double-sided synchronizers with
//! position-dependent phases, shafts with torsional compliance, a 5-speed gearbox, a
//! longitudinal 1500 kg car with road load, a P2 hybrid torque source and a driver that
//! follows a speed trace (FTP-75).
//!
//! The model is plain Rust: no I/O, no clocks, no globals; time is the `dt` passed to
//! [`Plant::step`], which neither allocates nor panics. The same inputs give bit-identical
//! states. See [`plant`] for sign conventions and the integrator. [`quality`] measures each
//! gear shift on the plant's state (torque interruption, jerk, clutch and synchronizer work,
//! overshoot, dog clashes), equally pure.
//!
//! The model by part: [`params`] (loaded and range-checked; [`stability`] checks a tick
//! against them), [`motor`], [`clutch`] (its springs and the actuator's load), [`driveline`] (torque source, driver, road load) and
//! [`synchronizer`], [`drag`] (the gearbox oil's drag on the input shaft), the plant's
//! [`state`], and [`sensors`] for what the TCU measures;
//! [`plant`] steps them together ([`tick`] says how a tick is split); [`safe_state`] is
//! what the actuator ECU drives when the TCU is lost; [`timeline`] is a scenario's events
//! (pedal steps, parameter changes, lost commands at a time, a phase or a crossing).

// It logs the runtime's trajectory row, so it comes with the `node` feature.
#[cfg(feature = "node")]
pub mod closed_loop;
pub mod clutch;
pub mod drag;
pub mod driveline;
pub mod error;
mod friction;
mod loads;
pub mod motor;
/// The plant process (iceoryx2 node) used by `src/main.rs`: the default feature `node`;
/// `default-features = false` gives the plant model alone.
#[cfg(feature = "node")]
pub mod node;
pub mod params;
pub mod plant;
pub mod quality;
pub mod rates;
pub mod safe_state;
pub mod sensors;
pub mod stability;
pub mod state;
pub mod synchronizer;
pub mod tick;
pub mod time_optimal;
pub mod timeline;
pub mod trace;

pub use clutch::{ClutchCharacteristic, CompensationSpring, DiaphragmSpring};
pub use driveline::{DriverState, Pedals};
pub use error::PlantError;
pub use motor::{DcMotor, MotorLoad, MotorState};
pub use params::{DEFAULT_PLANT_TOML, PlantParams};
pub use plant::{DriverMode, InitialCondition, Plant, PlantInputs, PlantVariant};
pub use quality::{
    QualitySample, QualitySettings, ShiftQuality, ShiftQualityMonitor, ShiftQualityReport,
};
pub use sensors::{SensorModel, SensorParams};
pub use stability::STEP_SAFETY_FACTOR;
pub use state::{
    ActuatorEnergy, ActuatorState, ClutchMode, ClutchState, Counters, EnergyBreakdown,
    FAULT_DOG_CLASH, FAULT_INVALID_DT, FAULT_INVALID_SPEED_REQUEST, FAULT_VOLTAGE_CLAMPED,
    PlantState, SelectorState, ShaftState, TorqueSourceState, VehicleState,
};
pub use synchronizer::{SleeveState, SyncPhase};
pub use tick::MAX_TICK_S;
pub use time_optimal::{
    BoundError, BoundOptions, GearPosition, PhaseBound, ShiftBounds, ShiftPositions, StrokeBound,
    SynchronizationBound, SynchronizerLimit, shift_bounds, stroke_bound,
    stroke_bound_with_stopped_plant,
};
pub use trace::{FTP75_CSV, SpeedTrace, TraceError, TraceSpec};
