//! The run specification the launcher hands its children (`run-spec.json`, typed: one
//! section per child, read by `plant-rt --spec`, `ctrl-rt --spec` and the bridges with the
//! same types), and the check of both children's arguments before anything is spawned.

use std::ffi::OsString;
use std::fs;
use std::path::Path;

use amt_core::config::documents;
use can_bridge::node::CanSpec;
use ctrl_rt::node::{BudgetClock, CtrlSpec};
use hil_rt::RunMode;
use plant_rt::node::PlantSpec;

use super::{CTRL_CHILD_ARG, LaunchError, LaunchSettings, PLANT_CHILD_ARG, io};

/// What the launcher asks of both children, typed: `run-spec.json`, one section each,
/// read by `plant-rt --spec` and `ctrl-rt --spec` with the same types.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunSpec {
    /// The plant's section.
    pub plant: PlantSpec,
    /// The controller's section.
    pub ctrl: CtrlSpec,
    /// The CAN bridge's section (runs over a bus only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub can: Option<CanSpec>,
}

/// The `--set` overrides of a launch, by the child whose documents they name.
struct SetsByChild {
    plant: Vec<String>,
    ctrl: Vec<String>,
    can: Vec<String>,
}

impl SetsByChild {
    fn of(settings: &LaunchSettings) -> Result<Self, LaunchError> {
        let mut sets = Self {
            plant: Vec::new(),
            ctrl: Vec::new(),
            can: Vec::new(),
        };
        for set in &settings.sets {
            match set.document.as_str() {
                documents::PLANT | documents::PLANT_NODE => sets.plant.push(set.arg.clone()),
                documents::CAN => sets.can.push(set.arg.clone()),
                _ => sets.ctrl.push(set.arg.clone()),
            }
        }
        if settings.can.is_none() && !sets.can.is_empty() {
            return Err(LaunchError::ChildConfig {
                role: "can-bridge",
                message: "--set can.* applies to runs over a bus (--can <iface>)".to_owned(),
            });
        }
        Ok(sets)
    }
}

impl RunSpec {
    /// The specification of a launch under `run_prefix`.
    pub fn new(settings: &LaunchSettings, run_prefix: &str) -> Result<Self, LaunchError> {
        let run = &settings.run;
        let duration_s = run.duration_s.unwrap_or(run.scenario.duration_s);
        let sets = SetsByChild::of(settings)?;
        let can = settings.can.as_ref().map(|c| CanSpec {
            run_prefix: run_prefix.to_string(),
            out: settings.out_dir.clone(),
            interface: c.interface.clone(),
            mode: settings.mode,
            plant_rate_hz: run.plant_rate_hz,
            controller_divisor: run.controller_divisor,
            config: c.config.clone(),
            sets: sets.can,
        });
        // Over the bus the controller lives on its own services, which the gateway serves.
        let ctrl_prefix = match &can {
            Some(_) => can_bridge::node::tcu_run_prefix(run_prefix),
            None => run_prefix.to_string(),
        };
        Ok(Self {
            plant: PlantSpec {
                run_prefix: run_prefix.to_string(),
                out: settings.out_dir.clone(),
                mode: settings.mode,
                rate_hz: run.plant_rate_hz,
                controller_divisor: run.controller_divisor,
                log_every_ticks: run.effective_log_every_ticks(),
                initial: run.scenario.initial,
                trace: run.scenario.trace.clone(),
                duration_s,
                node_config: settings.plant_node_config.clone(),
                plant_config: settings.plant_config.clone(),
                sets: sets.plant,
                overrides: settings.plant_overrides.clone(),
                timeline: run.scenario.timeline.clone(),
            },
            ctrl: CtrlSpec {
                run_prefix: ctrl_prefix,
                out: settings.out_dir.clone(),
                mode: Some(settings.mode),
                controller: run.controller,
                tcu_mode: run.scenario.tcu_mode,
                // Lock-step must be bit-reproducible, so wall time may not decide MPC
                // fallbacks.
                budget_clock: match settings.mode {
                    RunMode::LockStep => BudgetClock::Simulated,
                    RunMode::RealTime => BudgetClock::Monotonic,
                },
                node_config: settings.ctrl_node_config.clone(),
                ctrl_config: settings.ctrl_config.clone(),
                mpc_config: settings.mpc_config.clone(),
                sets: sets.ctrl,
                overrides: settings.ctrl_overrides.clone(),
            },
            can,
        })
    }

    /// Writes the specification to `path` (pretty JSON).
    pub fn write(&self, path: &Path) -> Result<(), LaunchError> {
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| LaunchError::ChildReport(format!("{}: {e}", path.display())))?;
        fs::write(path, text + "\n").map_err(io(format!("writing {}", path.display())))
    }
}

/// The child's argument list: the run specification at `spec_path`. The path is passed as it
/// is (`OsString`), so a folder name that is not UTF-8 reaches the children unchanged.
pub fn child_args(spec_path: &Path) -> Vec<OsString> {
    vec![OsString::from("--spec"), spec_path.as_os_str().to_owned()]
}

/// Checks the children's argument lists with their own parsers and validators (the
/// controller's only when `with_ctrl`: a served plant starts none), so a bad value is
/// refused with the child's message before any process is started.
pub fn check_child_args(args: &[OsString], with_ctrl: bool) -> Result<(), LaunchError> {
    use ctrl_rt::node::cli::CliError as CtrlCliError;
    use plant_rt::node::cli::CliError as PlantCliError;
    let with_role = |role: &str| std::iter::once(OsString::from(role)).chain(args.iter().cloned());
    // A document error already names the document (and so the child); anything else is
    // prefixed with the child's role.
    plant_rt::node::cli::check_args(with_role(PLANT_CHILD_ARG)).map_err(|e| match e {
        PlantCliError::Config(e) => LaunchError::Config(e),
        e => LaunchError::ChildConfig {
            role: PLANT_CHILD_ARG,
            message: e.to_string(),
        },
    })?;
    if !with_ctrl {
        return Ok(());
    }
    ctrl_rt::node::cli::check_args(with_role(CTRL_CHILD_ARG)).map_err(|e| match e {
        CtrlCliError::Config(e) => LaunchError::Config(e),
        e => LaunchError::ChildConfig {
            role: CTRL_CHILD_ARG,
            message: e.to_string(),
        },
    })?;
    Ok(())
}
