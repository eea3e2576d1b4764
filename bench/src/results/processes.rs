//! `## Two processes`: `shift-1-2` as two processes (`plant-rt`, `ctrl-rt`) over iceoryx2.
//!
//! - Lock-step, PID and MPC: the trajectory hash against the in-process run's (they must be
//!   equal, byte for byte) and the wall time beside the in-process wall time.
//! - Real time, PID and MPC, the scenario's default length: deadline misses and their
//!   causes, turnaround and compute percentiles, safe-state entries, from the report's
//!   typed sections (`deadline`, `safety`, `ctrl_process`, the plant's own report).

use std::fmt::Write as _;

use amt_hil::Execution;
use ctrl_rt::ControllerKind;
use hil_rt::rt::RtSettingReport;
use hil_rt::timing::{MetricSummary, us};
use hil_rt::{DeadlineSummary, Metric, RunMode};

use super::markdown::{Table, fixed, reproduce};
use super::runs::{AmtHilRun, Measured, Runner};
use super::{HEADINGS, ResultsError};
use crate::report::environment::Environment;

/// What the section measured.
pub struct TwoProcess {
    /// Per controller: the in-process run and the lock-step one.
    pub lock_step: Vec<(Measured, Measured)>,
    /// Per controller: the real-time run and the load average just before it.
    pub real_time: Vec<(Measured, String)>,
}

const CONTROLLERS: [ControllerKind; 2] = [ControllerKind::Pid, ControllerKind::Mpc];

/// Runs lock-step (with the in-process runs to compare) and real time, PID and MPC.
pub fn measure(runner: &mut Runner) -> Result<TwoProcess, ResultsError> {
    let mut lock_step = Vec::new();
    for c in CONTROLLERS {
        let run = AmtHilRun::shift(c);
        let in_process = runner.in_process(&run)?;
        let launched = runner.launched(&run.in_mode(Execution::Processes(RunMode::LockStep)))?;
        lock_step.push((in_process, launched));
    }
    let mut real_time = Vec::new();
    for c in CONTROLLERS {
        // The load just before the run says more about its figures than the load at the end.
        let load = crate::os::load_average().unwrap_or_else(|| "unknown".to_owned());
        let run = AmtHilRun::shift(c).in_mode(Execution::Processes(RunMode::RealTime));
        real_time.push((runner.launched(&run)?, load));
    }
    Ok(TwoProcess {
        lock_step,
        real_time,
    })
}

impl TwoProcess {
    /// The real-time settings the first real-time run's plant and controller obtained.
    pub fn rt_settings(&self) -> (&[RtSettingReport], &[RtSettingReport]) {
        let sections = self
            .real_time
            .first()
            .and_then(|(m, _)| m.report.processes.as_ref());
        let plant = sections
            .and_then(|p| p.plant_process.as_ref())
            .map_or(&[][..], |p| &p.rt_settings[..]);
        let ctrl = sections
            .and_then(|p| p.ctrl_process.as_ref())
            .map_or(&[][..], |c| &c.rt_settings[..]);
        (plant, ctrl)
    }
}

/// The section, `env` being the machine the runs were made on.
pub fn render(data: &TwoProcess, env: &Environment) -> String {
    let mut md = format!("{}\n\n", HEADINGS[6]);
    md.push_str(&lock_step_part(&data.lock_step));
    md.push('\n');
    md.push_str(&real_time_intro(env, &data.real_time));
    md.push_str(&real_time_table(&data.real_time));
    md.push_str(
        "\nCauses: compute_over_budget (the controller's own), late_wakeup, transport, \
         late_receive, no_command, plant_overrun ([what each means]\
         (runtime.md#deadline-misses-and-overruns)). Budget: the plant's command window.\n\n",
    );
    let mut commands = Vec::new();
    for (in_process, launched) in &data.lock_step {
        commands.push(in_process.run.command_line());
        commands.push(launched.run.command_line());
    }
    commands.extend(data.real_time.iter().map(|(m, _)| m.run.command_line()));
    md.push_str(&reproduce(&commands));
    md
}

/// The hashes and wall times of lock-step against in-process.
fn lock_step_part(pairs: &[(Measured, Measured)]) -> String {
    let mut md = String::from(
        "**Lock-step** (`--mode lock-step`: the plant publishes its state, waits for the \
         answer, steps) against the in-process runner on the same run. The \
         trajectories must be the same bytes: the SHA-256 of each trajectory CSV. Wall time \
         of the whole call (two processes: spawn, run, report merge); the plant's loop alone \
         beside it.\n\n",
    );
    let mut t = Table::new(&[
        "controller",
        "in-process sha256",
        "lock-step sha256",
        "hashes",
        "in-process wall (s)",
        "lock-step wall (s)",
        "lock-step / in-process",
        "plant loop (s)",
    ]);
    for (in_process, launched) in pairs {
        let (a, b) = (
            &in_process.report.trajectory_sha256,
            &launched.report.trajectory_sha256,
        );
        let plant_loop = launched
            .report
            .processes
            .as_ref()
            .and_then(|p| p.plant_process.as_ref())
            .map_or_else(|| "–".to_owned(), |p| fixed(p.wall_time_s, 3));
        t.row(vec![
            in_process.run.controller.name().to_uppercase(),
            format!("`{a}`"),
            format!("`{b}`"),
            if a == b { "equal" } else { "DIFFERENT" }.to_owned(),
            fixed(in_process.wall_s, 3),
            fixed(launched.wall_s, 3),
            format!("{}×", fixed(launched.wall_s / in_process.wall_s, 1)),
            plant_loop,
        ]);
    }
    md.push_str(&t.render());
    md
}

/// What the real-time figures depend on.
fn real_time_intro(env: &Environment, runs: &[(Measured, String)]) -> String {
    let length = runs
        .first()
        .and_then(|(m, _)| amt_hil::Scenario::built_in(m.run.scenario).ok())
        .map(|s| s.duration_s)
        .map_or_else(|| "?".to_owned(), |s| s.to_string());
    let mut md = format!(
        "**Real time** (`--mode real-time`: the plant on the wall clock, each answer due \
         inside its command window), the scenario's default length ({length} s). These \
         figures depend on the machine and on its load, and a rerun gives other ones: the \
         project's machines are shared, noisy VMs with other work running beside these \
         runs. "
    );
    let _ = write!(
        md,
        "These were measured on {} CPUs ({}), kernel {}, PREEMPT_RT {}, HZ {}, real-time \
         settings as in the header's environment block; the load average (1, 5, 15 min) just \
         before each run is in the table.\n\n",
        env.cpus,
        env.cpu_model,
        env.kernel_release,
        if env.preempt_rt { "yes" } else { "no" },
        env.hz
            .map_or_else(|| "unknown".to_owned(), |h| h.to_string()),
    );
    md
}

fn metric(d: &DeadlineSummary, m: Metric) -> Option<&MetricSummary> {
    crate::rt::sweep::metric(d, m)
}

/// `p50 / p99 / ...` of a metric, µs.
fn percentiles(d: &DeadlineSummary, m: Metric, all: bool) -> String {
    let Some(s) = metric(d, m).map(|s| &s.percentiles) else {
        return "–".to_owned();
    };
    let mut v = vec![s.p50_ns, s.p99_ns];
    if all {
        v.extend([s.p999_ns, s.max_ns]);
    }
    v.iter()
        .map(|ns| fixed(us(*ns), 1))
        .collect::<Vec<_>>()
        .join(" / ")
}

/// The causes that missed, by name, or `none`.
fn causes(d: &DeadlineSummary) -> String {
    let named: Vec<String> = d
        .causes
        .iter()
        .filter(|(_, n)| *n > 0)
        .map(|(c, n)| format!("{} {n}", c.name()))
        .collect();
    if named.is_empty() {
        "none".to_owned()
    } else {
        named.join(", ")
    }
}

/// One row per real-time run.
fn real_time_table(runs: &[(Measured, String)]) -> String {
    let mut t = Table::new(&[
        "controller",
        "missed / deadlines",
        "miss causes",
        "turnaround p50 / p99 / p99.9 / max (µs)",
        "compute p50 / p99 (µs)",
        "budget (µs)",
        "safe-state entries",
        "MPC fallbacks",
        "exit",
        "load average before",
    ]);
    for (m, load) in runs {
        let name = m.run.controller.name().to_uppercase();
        let Some(p) = m.report.processes.as_ref() else {
            // Cannot happen after the runner's checks; a row says so rather than vanish.
            t.row(vec![name, "no process report".to_owned()]);
            continue;
        };
        let d = p.deadline.as_ref();
        let cell = |f: &dyn Fn(&DeadlineSummary) -> String| d.map_or_else(|| "–".to_owned(), f);
        t.row(vec![
            name,
            cell(&|d| format!("{} / {}", d.misses, d.deadlines)),
            cell(&causes),
            cell(&|d| percentiles(d, Metric::Turnaround, true)),
            cell(&|d| percentiles(d, Metric::Compute, false)),
            p.plant_process
                .as_ref()
                .map_or_else(|| "–".to_owned(), |r| fixed(us(r.command_window_ns), 0)),
            m.report
                .safety
                .as_ref()
                .map_or_else(|| "–".to_owned(), |s| s.safe_state_entries.to_string()),
            p.ctrl_process
                .as_ref()
                .filter(|_| m.run.controller == ControllerKind::Mpc)
                .map_or_else(
                    || "–".to_owned(),
                    |c| c.controller_stats.fallbacks.to_string(),
                ),
            format!("{} {}", p.exit.code, p.exit.name),
            load.clone(),
        ]);
    }
    t.render()
}
