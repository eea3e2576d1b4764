//! The closed-loop gear-shift replay: the controller inputs of a 1 -> 2 upshift, recorded
//! by [`record_plant_shift`] on the detailed plant with the real TCU (a
//! [`RecordingController`] between the TCU and the MPC), or by [`record_model_shift`] on
//! the MPC's own control-oriented model (the older stand-in).

use amt_core::controller::ActuatorCalibration;
use amt_hil::runner::{RunError, RunSettings, run_with_controller};
use amt_hil::{Report, Scenario};
use amt_mpc::sim::{ShiftScript, UPSHIFT_1_2, upshift_plant};
use amt_mpc::{ControlModel, InputVec, MpcBuildError, MpcConfig, MpcController, StepData};
use ctrl_rt::supervisor::SHIFT_SEQUENCE;
use ctrl_rt::{
    ControlInput, Controller, ControllerBuildError, ControllerKind, ControllerStats, CtrlConfig,
    build_controller,
};
use ipc_types::{ACTUATORS, Sensors};
use plant_rt::PlantParams;

/// One recorded controller input.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RecordedInput {
    /// Measurements.
    pub sensors: Sensors,
    /// References `[clutch, select, shift]`, m.
    pub reference_m: [f64; ACTUATORS],
    /// Gear whose synchronizer the shift actuator works on (0 = none).
    pub target_gear: i32,
    /// Control period, s.
    pub dt_s: f64,
}

impl RecordedInput {
    /// Copies a controller input.
    pub fn from_input(input: &ControlInput<'_>) -> Self {
        Self {
            sensors: *input.sensors,
            reference_m: input.reference_m,
            target_gear: input.target_gear,
            dt_s: input.dt_s,
        }
    }

    /// The QP data of this input as the benchmark poses it: the model linearized and
    /// discretized at the recorded state, with no previous input (no rate term) and, for
    /// the hybrid prediction's modes, the motors left unpowered over the horizon (the
    /// controller rolls out its previous plan instead).
    pub fn step_data(&self, model: &ControlModel, cfg: &MpcConfig) -> StepData {
        self.step_data_guessed(model, cfg, &[])
    }

    /// [`Self::step_data`] with the hybrid prediction's modes found along `guess_v`
    /// (voltages per step, the last held), e.g. the voltages the controller applied next.
    pub fn step_data_guessed(
        &self,
        model: &ControlModel,
        cfg: &MpcConfig,
        guess_v: &[[f64; ACTUATORS]],
    ) -> StepData {
        amt_mpc::step_data(
            model,
            cfg.mpc.discretization,
            &self.sensors,
            self.reference_m,
            self.target_gear,
            self.dt_s,
            InputVec::zeros(),
            &amt_mpc::ModeRollout {
                horizon_steps: cfg.mpc.horizon_steps,
                guess_v,
                synchronized: false,
            },
        )
    }

    /// The controller input this record holds.
    pub fn as_input(&self) -> ControlInput<'_> {
        ControlInput {
            sensors: &self.sensors,
            reference_m: self.reference_m,
            target_gear: self.target_gear,
            dt_s: self.dt_s,
        }
    }
}

/// What a [`RecordingController`] writes: every input and the voltages returned for it.
/// Storage is reserved up front; steps beyond the capacity are counted, not stored, so
/// recording never allocates inside the control loop.
#[derive(Clone, Debug, Default)]
pub struct Recording {
    /// Controller inputs in step order.
    pub inputs: Vec<RecordedInput>,
    /// The wrapped controller's voltages `[clutch, select, shift]`, V, for each input (as
    /// returned, before the TCU's supply clamp).
    pub voltage_v: Vec<[f64; ACTUATORS]>,
    /// Steps not stored because the capacity was full.
    pub dropped: u64,
    /// The wrapped controller's counters after the latest step.
    pub controller_stats: ControllerStats,
}

impl Recording {
    /// An empty recording with room for `steps` steps.
    pub fn with_capacity(steps: usize) -> Self {
        Self {
            inputs: Vec::with_capacity(steps),
            voltage_v: Vec::with_capacity(steps),
            dropped: 0,
            controller_stats: ControllerStats::default(),
        }
    }

    fn push(&mut self, input: RecordedInput, voltage_v: [f64; ACTUATORS]) {
        // Both vectors have the same capacity and length, so checking one suffices.
        if self.inputs.len() < self.inputs.capacity() {
            self.inputs.push(input);
            self.voltage_v.push(voltage_v);
        } else {
            self.dropped += 1;
        }
    }
}

/// A [`Controller`] that forwards every step to `inner` and records the input and the
/// voltages into a borrowed [`Recording`] (borrowed so the recording outlives the TCU that
/// owns this wrapper).
pub struct RecordingController<'a, C: Controller> {
    inner: C,
    recording: &'a mut Recording,
}

impl<'a, C: Controller> RecordingController<'a, C> {
    /// Wraps `inner`, recording into `recording`.
    pub fn new(inner: C, recording: &'a mut Recording) -> Self {
        Self { inner, recording }
    }
}

impl<C: Controller> Controller for RecordingController<'_, C> {
    fn kind(&self) -> ControllerKind {
        self.inner.kind()
    }

    fn reset(&mut self) {
        self.inner.reset();
    }

    fn update(&mut self, input: &ControlInput<'_>) -> [f64; ACTUATORS] {
        let voltage_v = self.inner.update(input);
        self.recording
            .push(RecordedInput::from_input(input), voltage_v);
        self.recording.controller_stats = self.inner.stats();
        voltage_v
    }

    fn stats(&self) -> ControllerStats {
        self.inner.stats()
    }
}

/// Where a gear-shift replay was recorded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReplaySource {
    /// The detailed plant (`plant-rt`) with the real TCU: [`record_plant_shift`].
    Plant,
    /// The MPC's control-oriented model with a scripted sequencer: [`record_model_shift`].
    Model,
}

/// A recorded closed-loop 1 -> 2 upshift: the controller inputs from the start of the run
/// to `hold_s` after the shift ended, and what the MPC answered.
#[derive(Clone, Debug)]
pub struct ShiftReplay {
    /// Where it was recorded.
    pub source: ReplaySource,
    /// Controller inputs, one per control step, up to the end of the hold.
    pub inputs: Vec<RecordedInput>,
    /// The MPC's voltages for each of `inputs`, V.
    pub voltage_v: Vec<[f64; ACTUATORS]>,
    /// Time each phase of [`SHIFT_SEQUENCE`] ended, s from the start of the run; `None`
    /// for phases that did not end.
    pub phase_end_s: [Option<f64>; SHIFT_SEQUENCE.len()],
    /// True if every phase ended and the new gear is engaged.
    pub completed: bool,
    /// Control steps of the whole closed-loop run (before cutting at the end of the hold).
    pub steps_run: usize,
    /// Steps the recording had no room for (0 unless the capacity was wrong).
    pub dropped: u64,
    /// The MPC's counters at the end of the run.
    pub controller_stats: ControllerStats,
    /// Control period, s.
    pub dt_s: f64,
    /// The run's report (plant source only).
    pub report: Option<Report>,
}

/// Why a replay could not be recorded.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The closed-loop run failed (plant, configuration, trajectory).
    #[error("closed-loop run: {0}")]
    Run(#[from] RunError),
    /// The MPC could not be built.
    #[error("MPC: {0}")]
    Mpc(#[from] MpcBuildError),
    /// The actuator controller could not be built.
    #[error("controller: {0}")]
    Controller(#[from] ControllerBuildError),
    /// The run took no control steps.
    #[error("the run took no control steps")]
    Empty,
    /// The run has more control steps than can be stored.
    #[error("a run of {0} ticks is too long to record")]
    TooLong(u64),
}

/// Records the inputs of the MPC during the `shift-1-2` scenario exactly as
/// `amt-hil shift-1-2 --controller mpc` runs it in process: `plant` (the detailed plant),
/// the TCU with `ctrl`'s calibration, the MPC from `mpc` on a frozen budget clock (so no
/// solve falls back because the machine was busy), 1 kHz plant and controller, the
/// scenario's default 4 s. The inputs are kept up to `hold_s` after the shift ended (the
/// whole run if it did not complete).
pub fn record_plant_shift(
    plant: &PlantParams,
    ctrl: &CtrlConfig,
    mpc: &MpcConfig,
    hold_s: f64,
) -> Result<ShiftReplay, ReplayError> {
    let scenario = Scenario::shift_1_2().map_err(RunError::from)?;
    let settings = RunSettings::new(scenario, ControllerKind::Mpc);
    let ticks = settings.ticks()?;
    let divisor = u64::from(settings.controller_divisor.max(1));
    let steps =
        usize::try_from(ticks.div_ceil(divisor)).map_err(|_| ReplayError::TooLong(ticks))?;
    let dt_s = f64::from(settings.controller_divisor) / settings.plant_rate_hz;
    let mpc_ctrl = build_controller(
        ControllerKind::Mpc,
        ctrl,
        mpc,
        Box::new(amt_core::ManualClock::default()),
    )?;
    let mut recording = Recording::with_capacity(steps);
    let (report, _) = run_with_controller(
        plant,
        ctrl,
        &settings,
        RecordingController::new(mpc_ctrl, &mut recording),
        std::io::sink(),
    )?;
    if recording.inputs.is_empty() {
        return Err(ReplayError::Empty);
    }
    let mut phase_end_s = [None; SHIFT_SEQUENCE.len()];
    let mut completed = false;
    let mut shift_end_s = None;
    if let Some(shift) = &report.shift {
        let mut t = shift.start_s;
        for rec in &shift.phases {
            t += rec.duration_s;
            if let Some(i) = rec.phase.sequence_index() {
                phase_end_s[i] = Some(t);
            }
        }
        // The phase that was running when the shift aborted or the run ended did not end.
        if let Some(i) = shift.unfinished_phase.and_then(|p| p.sequence_index()) {
            phase_end_s[i] = None;
        }
        completed = shift.completed;
        if completed {
            shift_end_s = Some(shift.start_s + shift.total_s);
        }
    }
    let steps_run = recording.inputs.len() + recording.dropped as usize;
    let keep = match shift_end_s {
        Some(end) => ((end + hold_s) / dt_s).round().max(0.0) as usize,
        None => steps_run,
    };
    recording.inputs.truncate(keep);
    recording.voltage_v.truncate(keep);
    Ok(ShiftReplay {
        source: ReplaySource::Plant,
        inputs: recording.inputs,
        voltage_v: recording.voltage_v,
        phase_end_s,
        completed,
        steps_run,
        dropped: recording.dropped,
        controller_stats: recording.controller_stats,
        dt_s,
        report: Some(report),
    })
}

/// Records the controller inputs of a closed-loop 1 -> 2 upshift on the stand-in plant
/// (the MPC's own control-oriented model, stepped with 10 Euler substeps, sequenced by
/// [`ShiftScript`]), for at most `max_steps` 1 ms steps, kept up to `hold_steps` after the
/// last phase. The MPC and the stand-in plant's motors both come from `calibration`; the
/// MPC runs with `cfg`, its current-lag compensation off (the stand-in has no inductance).
pub fn record_model_shift(
    cfg: &MpcConfig,
    calibration: &ActuatorCalibration,
    max_steps: usize,
    hold_steps: usize,
) -> Result<ShiftReplay, ReplayError> {
    const DT_S: f64 = 1e-3;
    let model = ControlModel::new(&cfg.model, calibration);
    let mut plant = upshift_plant(model, 5.0);
    // The stand-in's motors have no inductance: nothing for the current-lag compensation
    // to compensate.
    let mut stand_in_cfg = cfg.clone();
    stand_in_cfg.mpc.current_lag_compensation = false;
    let mut ctrl = MpcController::new(
        &stand_in_cfg,
        calibration,
        Box::new(amt_core::ManualClock::default()),
    )?;
    let mut script = ShiftScript::default();
    let mut inputs = Vec::with_capacity(max_steps);
    let mut voltage_v = Vec::with_capacity(max_steps);
    let mut done_at = None;
    for step in 0..max_steps {
        let sensors = plant.sensors();
        script.advance(&sensors, step);
        let (reference_m, target_gear) = match script.phase() {
            Some(p) => (p.reference_m, p.target_gear),
            None => {
                done_at.get_or_insert(step);
                let last = &UPSHIFT_1_2[UPSHIFT_1_2.len() - 1];
                (last.reference_m, last.target_gear)
            }
        };
        if done_at.is_some_and(|d| step >= d + hold_steps) {
            break;
        }
        script.apply_to(&mut plant);
        let input = RecordedInput {
            sensors,
            reference_m,
            target_gear,
            dt_s: DT_S,
        };
        let u = ctrl.update(&input.as_input());
        inputs.push(input);
        voltage_v.push(u);
        plant.step(u, DT_S);
    }
    if inputs.is_empty() {
        return Err(ReplayError::Empty);
    }
    Ok(ShiftReplay {
        source: ReplaySource::Model,
        steps_run: inputs.len(),
        inputs,
        voltage_v,
        phase_end_s: script.ended_at.map(|e| e.map(|k| k as f64 * DT_S)),
        completed: script.ended_at.iter().all(Option::is_some),
        dropped: 0,
        controller_stats: ctrl.stats(),
        dt_s: DT_S,
        report: None,
    })
}

/// Time after the shift's last phase that `mpc-bench`'s replay keeps, s.
pub const REPLAY_HOLD_S: f64 = 0.2;

/// Records `mpc-bench`'s replay from `source`: the `shift-1-2` scenario on the embedded
/// detailed plant ([`record_plant_shift`]) or the stand-in ([`record_model_shift`], at most
/// 4 s), kept [`REPLAY_HOLD_S`] past the shift.
pub fn record_shift(
    source: ReplaySource,
    mpc: &MpcConfig,
    ctrl: &CtrlConfig,
) -> Result<ShiftReplay, ReplayError> {
    match source {
        ReplaySource::Plant => {
            record_plant_shift(&PlantParams::default_embedded(), ctrl, mpc, REPLAY_HOLD_S)
        }
        ReplaySource::Model => record_model_shift(
            mpc,
            &ctrl.actuators,
            4000,
            (REPLAY_HOLD_S / 1e-3).round() as usize,
        ),
    }
}
