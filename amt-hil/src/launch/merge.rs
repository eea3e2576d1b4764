//! After the children have ended: their reports and the plant's trajectory merged into the
//! run's one report. The phase table and tracking figures are rebuilt from `trajectory.csv`
//! with the same [`ReportBuilder`] as the in-process runner, so the two reports compare
//! field by field (`trajectory_sha256` included); the children's own reports go into
//! [`ProcessSections`].

use std::fs::{self, File};
use std::io::{BufRead, BufReader};
use std::path::Path;

use ctrl_rt::node::CtrlReport;
use hil_rt::{OutputFiles, TrajectoryRow, TrajectoryWriter};
use plant_rt::node::PlantReport;
use serde::de::DeserializeOwned;

use super::children::child_error_line;
use super::{CTRL_CHILD_ARG, LaunchError, LaunchSettings, PLANT_CHILD_ARG, io};
use crate::Execution;
use crate::report::{
    CanSection, ChildExit, ChildrenSection, ExitSection, ProcessSections, Report, ReportBuilder,
};

/// A child's typed report, `None` when it wrote none (it died first); a report that is
/// there but unreadable is an error.
pub fn read_child_report<T: DeserializeOwned>(path: &Path) -> Result<Option<T>, LaunchError> {
    match fs::read_to_string(path) {
        Ok(text) => serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| LaunchError::ChildReport(format!("{}: {e}", path.display()))),
        Err(_) => Ok(None),
    }
}

/// What the children left in the output folder.
pub struct ChildOutputs {
    /// The plant's report.
    pub plant: Option<PlantReport>,
    /// The controller's report.
    pub ctrl: Option<CtrlReport>,
}

impl ChildOutputs {
    /// Reads both reports from `files`.
    pub fn read(files: &OutputFiles) -> Result<Self, LaunchError> {
        Ok(Self {
            plant: read_child_report(&files.path(OutputFiles::PLANT_REPORT))?,
            ctrl: read_child_report(&files.path(OutputFiles::CTRL_REPORT))?,
        })
    }
}

/// Fails with the child's own error line when the plant ended before its first tick
/// (no report, no trajectory, or no controller attached): nothing ran.
pub fn check_plant_ran(
    files: &OutputFiles,
    outputs: &ChildOutputs,
    plant: &ChildExit,
) -> Result<(), LaunchError> {
    let plant_log = files.log(PLANT_CHILD_ARG);
    if plant.code == Some(hil_rt::process::ExitCode::NoController.code()) {
        let why = child_error_line(&plant_log).unwrap_or_else(|| "no output".to_owned());
        return Err(LaunchError::NoController(format!(
            "{why} (see {})",
            plant_log.display()
        )));
    }
    if outputs.plant.is_some() || files.path(OutputFiles::TRAJECTORY).exists() {
        return Ok(());
    }
    let why = child_error_line(&plant_log)
        .or_else(|| child_error_line(&files.log(CTRL_CHILD_ARG)))
        .unwrap_or_else(|| "no output".to_owned());
    Err(LaunchError::ChildReport(format!(
        "plant-rt ended before it ran (exit code {:?}, signal {:?}): {why} (see {})",
        plant.code,
        plant.signal,
        plant_log.display()
    )))
}

/// The report of the trajectory and the controller's shift log; the plant's own hash covers
/// exactly the bytes it wrote, and without its report (it died) the hash of the rows that
/// reached the disk stands in.
pub fn trajectory_report(
    settings: &LaunchSettings,
    files: &OutputFiles,
    outputs: &ChildOutputs,
) -> Result<Report, LaunchError> {
    let mut builder = ReportBuilder::new(settings.run.report);
    let csv_path = files.path(OutputFiles::TRAJECTORY);
    let csv_sha = read_trajectory(&csv_path, &mut builder, outputs.plant.is_none())?;
    let sha = outputs
        .plant
        .as_ref()
        .map_or(csv_sha, |r| r.trajectory.sha256_hex.clone());
    let mode_name = Execution::Processes(settings.mode).report_name();
    let mut report = builder.finish(
        settings.run.run_info(mode_name),
        sha,
        outputs.ctrl.as_ref().map(|c| c.shifts.clone()),
    );
    report.shift_quality = outputs.plant.as_ref().map(|p| p.shift_quality.clone());
    report.controller_stats = outputs.ctrl.as_ref().map(|c| c.controller_stats);
    report.diagnosis = outputs.ctrl.as_ref().map(|c| c.diagnosis.clone());
    if let Some(plant) = &outputs.plant {
        report.safety = Some(plant.safety.clone());
        report.set_timeline(plant.timeline.clone());
    }
    Ok(report)
}

/// The two-process sections of the report: the children's reports, how the children ended
/// (`children`, whose `plant_report_missing` is set here from the reports), the exit code
/// and the bus section.
pub fn process_sections(
    outputs: ChildOutputs,
    mut children: ChildrenSection,
    exit: hil_rt::process::ExitCode,
    can: Option<CanSection>,
) -> ProcessSections {
    let plant = outputs.plant;
    children.plant_report_missing = plant.is_none();
    ProcessSections {
        can,
        children,
        ctrl_process: outputs.ctrl,
        deadline: plant.as_ref().map(|p| p.deadline.clone()),
        exit: ExitSection {
            code: exit.code(),
            name: exit.name().to_owned(),
        },
        overruns: plant.as_ref().map(|p| p.overruns.clone()),
        plant_process: plant,
    }
}

/// Reads the plant's `trajectory.csv` into `builder`; a cut-off last line (the plant died
/// while writing it) is skipped when `tolerate_cut` is set. Returns the rows' hash.
fn read_trajectory(
    csv_path: &Path,
    builder: &mut ReportBuilder,
    tolerate_cut: bool,
) -> Result<String, LaunchError> {
    let file = File::open(csv_path).map_err(io(format!("opening {}", csv_path.display())))?;
    let mut hasher = TrajectoryWriter::new(std::io::sink())
        .map_err(|e| LaunchError::ChildReport(e.to_string()))?;
    let mut lines = BufReader::new(file).lines().enumerate().peekable();
    while let Some((i, line)) = lines.next() {
        let line = line.map_err(io(format!("reading {}", csv_path.display())))?;
        if i == 0 {
            continue;
        }
        let row = match TrajectoryRow::parse_csv_line(&line) {
            Ok(row) => row,
            Err(_) if tolerate_cut && lines.peek().is_none() => break,
            Err(e) => {
                return Err(LaunchError::ChildReport(format!(
                    "{} line {}: {e}",
                    csv_path.display(),
                    i + 1
                )));
            }
        };
        builder.observe(&row);
        hasher
            .write_row(&row)
            .map_err(|e| LaunchError::ChildReport(e.to_string()))?;
    }
    let summary = hasher
        .finish()
        .map_err(|e| LaunchError::ChildReport(e.to_string()))?
        .0;
    Ok(summary.sha256_hex)
}
