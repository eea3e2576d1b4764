//! The served bench (`amt-hil serve`): the plant without the project's controller, driven
//! through the `amt-hil` binary by a client that is not `ctrl-rt` (a thread of this test
//! over iceoryx2, as an outside controller would be).
//!
//! - A client that replays a recorded run's commands, tick by tick from its
//!   `trajectory.csv`, reproduces that run's trajectory hash: lock-step with an outside
//!   controller stays deterministic, and the CSV holds every command field.
//! - A client that breaks the protocol (another schema version, answers for ticks never
//!   asked) ends the run with exit code 10 and a report that says what it did.
//! - Nobody attaching ends the served run with exit code 11 once the attach timeout is over.
//!
//! Every process runs in its own process group under a watchdog; no speed is asserted.

mod runtime_support;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use hil_rt::TrajectoryRow;
use hil_rt::process::ExitCode;
use ipc_types::{
    ActuatorCommand, CONTROLLER_KIND_EXTERNAL, PlantState, SCHEMA_VERSION, ServiceNames,
};
use runtime_support::OutDir;
use tests::join_within;
use tests::process::GroupChild;

/// Generous: a hang, not a slow machine, is what it catches.
const LIMIT: Duration = Duration::from_secs(180);

/// `amt-hil serve shift-1-2 --run-prefix <prefix> --out <out> <extra>` in its own process
/// group, its output captured.
fn serve(out: &OutDir, prefix: &str, extra: &[&str]) -> GroupChild {
    let mut command = Command::new(runtime_support::bin_dir().join("amt-hil"));
    command
        .args(["serve", "shift-1-2", "--run-prefix", prefix, "--out"])
        .arg(out.path())
        .args(extra)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    GroupChild::spawn("amt-hil serve", command)
}

/// What a served run with an outside client left: its folder, the launcher's exit code and
/// its terminal output.
struct Served {
    out: OutDir,
    code: Option<i32>,
    text: String,
}

/// `amt-hil serve shift-1-2 <extra>` under a prefix of `name`, answered by a client thread
/// (an outside controller over iceoryx2, `controller_kind` external) that hands each due
/// state to `answer`; both run to their end under watchdogs.
fn serve_with_client<F>(name: &str, extra: &[&str], answer: F) -> Served
where
    F: FnMut(&hil_rt::ipc::CtrlPorts, &PlantState) -> bool + Send + 'static,
{
    let out = runtime_support::out_dir(name);
    let prefix = runtime_support::prefix(name);
    let plant = serve(&out, &prefix, extra);
    let names = ServiceNames::new(&prefix).expect("prefix");
    let client =
        runtime_support::spawn_client(names, std::process::id(), CONTROLLER_KIND_EXTERNAL, answer);
    let output = plant.output(LIMIT);
    join_within("client", client, Duration::from_secs(60));
    let text = stdout_of(&output);
    assert!(
        text.contains(&format!("iceoryx2 run prefix {prefix}")),
        "the serve line names the prefix:\n{text}"
    );
    Served {
        out,
        code: output.status.code(),
        text,
    }
}

/// The answer an outside controller gives to `state`, with the command fields of `row`.
fn answer_from_row(state: &PlantState, row: &TrajectoryRow, sequence: u64) -> ActuatorCommand {
    ActuatorCommand {
        schema_version: SCHEMA_VERSION,
        controller_kind: CONTROLLER_KIND_EXTERNAL,
        torque_cut: row.torque_cut,
        phase: row.phase,
        answers_tick: state.tick,
        sequence,
        voltage_v: row.voltage_v,
        reference_m: row.reference_m,
        target_gear: row.target_gear,
        controller_pid: std::process::id(),
        state_publish_ns: state.publish_ns,
        state_received_ns: hil_rt::monotonic_now_ns(),
        publish_ns: hil_rt::monotonic_now_ns(),
        engine_speed_request_rad_s: row.engine_speed_request_rad_s,
        ..ActuatorCommand::default()
    }
}

fn stdout_of(output: &std::process::Output) -> String {
    format!(
        "{}\n{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    )
}

fn sha_of(report: &Path) -> String {
    runtime_support::json(report)["trajectory_sha256"]
        .as_str()
        .expect("trajectory_sha256")
        .to_owned()
}

/// The recorded run (ctrl-rt's PID, lock-step, every tick logged) replayed by an outside
/// client through `amt-hil serve` gives the same trajectory, byte for byte; the report says
/// an outside controller ran and rebuilds its shift from the trajectory.
#[test]
fn a_client_replaying_a_recorded_run_reproduces_its_trajectory_hash() {
    let reference = runtime_support::out_dir("served-reference");
    let output = runtime_support::run_amt_hil(
        [
            "shift-1-2".as_ref(),
            "--duration-s".as_ref(),
            "1.2".as_ref(),
            "--out".as_ref(),
            reference.path().as_os_str(),
        ],
        LIMIT,
    );
    assert_eq!(output.status.code(), Some(0), "{}", stdout_of(&output));
    let rows = runtime_support::rows(&reference.join("trajectory.csv"));
    assert_eq!(rows.len(), 1200);
    assert!(
        rows.iter().any(|r| r.torque_cut == 1),
        "the recorded run cuts the torque"
    );

    let mut sequence = 0;
    let served = serve_with_client(
        "served-replay",
        &["--duration-s", "1.2"],
        move |ports, state| {
            let row = usize::try_from(state.tick)
                .ok()
                .and_then(|k| rows.get(k))
                .expect("a recorded row for every due tick");
            sequence += 1;
            ports
                .publish_command(answer_from_row(state, row, sequence))
                .expect("command");
            true
        },
    );
    let (out, text) = (&served.out, &served.text);
    assert_eq!(served.code, Some(0), "{text}");
    assert_eq!(
        sha_of(&out.join("report.json")),
        sha_of(&reference.join("report.json")),
        "the replay's trajectory differs from the recorded run's"
    );
    let report = runtime_support::json(&out.join("report.json"));
    assert_eq!(report["controller"], "external");
    assert_eq!(report["shifts_source"], "trajectory");
    assert_eq!(report["shift"]["completed"], true, "{}", report["shift"]);
    assert!(
        report["children"]["ctrl"].is_null(),
        "no ctrl-rt was started"
    );
    assert!(report["ctrl_process"].is_null());
    let attached = &report["plant_process"]["attached_controller"];
    assert_eq!(attached["kind"], "external", "{attached}");
    assert_eq!(attached["pid"], std::process::id());
    assert_eq!(report["plant_process"]["protocol"]["wrong_schema"], 0);
    // Honest stamps, from ctrl-rt and from the client alike.
    for r in [
        &report,
        &runtime_support::json(&reference.join("report.json")),
    ] {
        assert_eq!(
            r["plant_process"]["protocol"]["implausible_stamps"], 0,
            "{}",
            r["plant_process"]["protocol"]
        );
    }
}

/// An outside client whose every answer comes with one of another schema version and one
/// for the next tick: the run goes on with its valid answers and ends with exit code 10;
/// the report's protocol section and the terminal's PROTOCOL line say what it did.
#[test]
fn a_client_breaking_the_protocol_ends_the_served_run_with_exit_code_10() {
    let (mut sequence, mut last_answered) = (0, None);
    let zero = TrajectoryRow::default();
    let served = serve_with_client(
        "served-violation",
        &["--duration-s", "0.2"],
        move |ports, state| {
            if last_answered == Some(state.tick) {
                return true;
            }
            let mut valid = answer_from_row(state, &zero, 0);
            // Every other answer with stamps of the epoch: applied, counted as implausible.
            if state.tick % 2 == 1 {
                (
                    valid.state_publish_ns,
                    valid.state_received_ns,
                    valid.publish_ns,
                ) = (0, 0, 0);
            }
            let other_schema = ActuatorCommand {
                schema_version: SCHEMA_VERSION + 1,
                ..valid
            };
            let unasked = ActuatorCommand {
                answers_tick: state.tick + 1,
                ..valid
            };
            for c in [other_schema, unasked, valid] {
                sequence += 1;
                ports
                    .publish_command(ActuatorCommand { sequence, ..c })
                    .expect("command");
            }
            last_answered = Some(state.tick);
            true
        },
    );
    let (out, text) = (&served.out, &served.text);
    assert_eq!(
        served.code,
        Some(ExitCode::ProtocolViolation.code()),
        "{text}"
    );
    assert!(text.contains("PROTOCOL:"), "{text}");
    let report = runtime_support::json(&out.join("report.json"));
    assert_eq!(report["exit"]["name"], "protocol_violation");
    let protocol = &report["plant_process"]["protocol"];
    assert_eq!(protocol["wrong_schema"], 200, "{protocol}");
    assert_eq!(protocol["unasked_ticks"], 200, "{protocol}");
    assert_eq!(protocol["first_violation"]["kind"], "wrong_schema");
    assert_eq!(report["plant_process"]["ticks_run"], 200);
    assert_eq!(protocol["implausible_stamps"], 100, "{protocol}");
    assert_eq!(protocol["first_implausible_tick"], 1, "{protocol}");
    assert!(text.contains("STAMPS: 100 answers"), "{text}");
}

/// A served plant nobody attaches to gives up after `--attach-timeout-s` with exit code 11,
/// naming what it waited for; a served plant refuses the project's own controller's flags
/// and in-process mode as configuration errors.
#[test]
fn a_served_plant_nobody_attaches_to_ends_with_exit_code_11() {
    let out = runtime_support::out_dir("served-nobody");
    let prefix = runtime_support::prefix("served-nobody");
    let output = serve(&out, &prefix, &["--attach-timeout-s", "0.3"]).output(LIMIT);
    let text = stdout_of(&output);
    assert_eq!(
        output.status.code(),
        Some(ExitCode::NoController.code()),
        "{text}"
    );
    assert!(text.contains("waiting up to 0.3 s"), "{text}");
    assert!(
        text.contains("no controller attached within 300 ms"),
        "{text}"
    );
    for extra in [
        &["--mode", "in-process"][..],
        &["--ctrl-delay", "fixed:100"][..],
        &["--set", "ctrl.sequencer.resync.attempts=1"][..],
        &["--controller", "pid"][..],
    ] {
        let output = serve(&out, &prefix, extra).output(LIMIT);
        assert_eq!(
            output.status.code(),
            Some(ExitCode::Config.code()),
            "{extra:?}: {}",
            stdout_of(&output)
        );
    }
}

/// An outside controller that answers every state on time but never shifts: the served
/// `shift-1-2` is not a success (exit code 3), whoever the controller is.
#[test]
fn a_served_shift_the_client_never_makes_is_not_completed() {
    let mut sequence = 0;
    let idle = TrajectoryRow::default();
    let served = serve_with_client(
        "served-idle",
        &["--duration-s", "0.2"],
        move |ports, state| {
            sequence += 1;
            ports
                .publish_command(answer_from_row(state, &idle, sequence))
                .expect("command");
            true
        },
    );
    let text = &served.text;
    assert_eq!(
        served.code,
        Some(ExitCode::ShiftNotCompleted.code()),
        "{text}"
    );
    assert!(text.contains("no shift started"), "{text}");
}
