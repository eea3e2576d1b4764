//! Scenario files: every shipped file reads, the built-in names are their files, and a bad
//! file is refused with an error naming the file and the key.

use std::path::{Path, PathBuf};

use amt_core::config::Document;
use amt_hil::cli::Cli;
use amt_hil::scenario::{BUILT_IN, Scenario, ScenarioError};
use amt_hil::{RunSettings, run_in_process};
use amt_mpc::MpcConfig;
use clap::Parser;
use ctrl_rt::{ControllerKind, CtrlConfig, TcuMode};
use ipc_types::ShiftPhase;
use plant_rt::{PlantParams, TraceSpec};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

fn shipped() -> Vec<PathBuf> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for entry in std::fs::read_dir(dir).expect("scenarios/").flatten() {
            let p = entry.path();
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|e| e == "toml") {
                out.push(p);
            }
        }
    }
    let mut files = Vec::new();
    walk(&repo().join("scenarios"), &mut files);
    files.sort();
    files
}

fn scratch(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("amt-hil-scenario-files-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("scratch folder");
    let path = dir.join(name);
    std::fs::write(&path, text).expect("writing the scenario");
    path
}

const MINIMAL: &str = r#"
description = "a test scenario"
duration_s = 2.0
[initial]
gear = 2
speed_kph = 30.0
[driver]
constant_speed_kph = 30.0
[tcu]
mode = "forced-shift:3"
"#;

#[test]
fn every_shipped_scenario_reads_and_names_are_unique() {
    let files = shipped();
    assert!(files.len() >= 30, "the library has {} files", files.len());
    let mut names = Vec::new();
    for file in &files {
        let s = Scenario::from_file(file).unwrap_or_else(|e| panic!("{e}"));
        assert!(
            !s.description.is_empty(),
            "{}: no description",
            file.display()
        );
        assert!(
            !s.verdicts.assertions.is_empty(),
            "{}: a shipped scenario says what a good controller does",
            file.display()
        );
        names.push(s.name);
    }
    let count = names.len();
    names.sort();
    names.dedup();
    assert_eq!(names.len(), count, "scenario names repeat");
}

#[test]
fn the_built_in_names_are_their_shipped_files() {
    for (name, text) in BUILT_IN {
        let file = repo().join("scenarios").join(format!("{name}.toml"));
        assert_eq!(
            std::fs::read_to_string(&file).expect("the shipped file"),
            text,
            "{name}: the embedded text is the file's"
        );
        let by_name = Scenario::named_or_file(name).expect("built in");
        let by_file = Scenario::named_or_file(&file.display().to_string()).expect("file");
        assert_eq!(by_name.file, None);
        assert_eq!(by_file.file.as_deref(), Some(file.as_path()));
        assert_eq!(
            Scenario {
                file: None,
                ..by_file
            },
            by_name,
            "{name}: the same scenario"
        );
    }
    let shift = Scenario::shift_1_2().expect("built in");
    assert_eq!(shift.tcu_mode, TcuMode::ForcedShift { target_gear: 2 });
    assert_eq!(shift.trace, TraceSpec::Constant(5.0));
    assert!(shift.time_optimal_bound && shift.requires_shift());
    let ftp = Scenario::ftp75().expect("built in");
    assert_eq!(
        (ftp.trace.clone(), ftp.tcu_mode),
        (TraceSpec::Ftp75, TcuMode::Schedule)
    );
    assert_eq!(ftp.log_every_ticks, 10);
    assert!((ftp.duration_s - 1874.0).abs() < 1.0, "{}", ftp.duration_s);
}

#[test]
fn a_minimal_file_reads_with_its_defaults_and_units() {
    let s = Scenario::from_file(&scratch("up-2-3.toml", MINIMAL)).expect("reads");
    assert_eq!(s.name, "up-2-3", "named by the file's stem");
    assert_eq!(s.initial.gear, 2);
    assert!((s.initial.vehicle_speed_mps - 30.0 / 3.6).abs() < 1e-12);
    assert_eq!(s.trace, TraceSpec::Constant(30.0 / 3.6));
    assert_eq!(s.log_every_ticks, 1);
    assert_eq!(s.verdicts.exit, hil_rt::process::ExitCode::Success);
    assert!(s.sets.is_empty() && !s.time_optimal_bound);
}

#[test]
fn bad_files_are_refused_naming_the_file_and_the_key() {
    let cases: &[(&str, &str, &str)] = &[
        ("duration_s = 2.0", "duration_s = -1.0", "duration_s"),
        ("gear = 2", "gear = 7", "initial.gear"),
        ("gear = 2", "gear = 2\nspeed_mps = 8.0", "initial.speed_kph"),
        (
            "speed_kph = 30.0\n[driver]",
            "speed_kph = -3.0\n[driver]",
            "initial.speed_kph",
        ),
        (
            "constant_speed_kph = 30.0",
            "constant_speed_kph = 30.0\ntrace = \"ftp75\"",
            "driver",
        ),
        (
            "constant_speed_kph = 30.0",
            "trace = \"wltp\"",
            "driver.trace",
        ),
        (
            "constant_speed_kph = 30.0",
            "points_kph = [[0.0, 10.0], [0.0, 20.0]]",
            "driver.points_kph",
        ),
        (
            "constant_speed_kph = 30.0",
            "trace_file = \"nope.csv\"",
            "driver.trace_file",
        ),
        (
            "constant_speed_kph = 30.0",
            "constant_speed_kph = 30.0\nspeed = 3",
            "driver.speed",
        ),
        (
            "mode = \"forced-shift:3\"",
            "mode = \"forced:3\"",
            "tcu.mode",
        ),
        ("[tcu]", "[run]\nmode = \"fast\"\n[tcu]", "run.mode"),
        (
            "[tcu]",
            "[run]\ncontroller = \"external\"\n[tcu]",
            "run.controller",
        ),
        (
            "[tcu]",
            "[run]\ncontroller_divisor = 0\n[tcu]",
            "run.controller_divisor",
        ),
        ("[tcu]", "[set.plnt]\nx = 1\n[tcu]", "set.plnt"),
        ("[tcu]", "[expect]\nexit = \"fine\"\n[tcu]", "expect.exit"),
        (
            "[tcu]",
            "[expect]\nassert = [\"shifts.aborted == 0\", \"shifts.aborted\"]\n[tcu]",
            "expect.assert[1]",
        ),
        (
            "description = \"a test scenario\"",
            "descripton = \"typo\"",
            "descripton",
        ),
        ("duration_s = 2.0", "duration_s = \"two\"", "duration_s"),
    ];
    for (from, to, key) in cases {
        assert!(MINIMAL.contains(from), "{from}");
        let path = scratch("bad.toml", &MINIMAL.replacen(from, to, 1));
        let e = Scenario::from_file(&path).expect_err(to);
        let text = e.to_string();
        assert!(matches!(e, ScenarioError::Invalid { .. }), "{to}: {text}");
        assert!(
            text.contains(&path.display().to_string()) && text.contains(&format!(": {key}:")),
            "{to}: expected the file and key {key} in: {text}"
        );
    }
    let e = Scenario::named_or_file("shift-9-9").expect_err("unknown");
    assert!(
        e.to_string().contains("unknown scenario `shift-9-9`"),
        "{e}"
    );
    let e = Scenario::named_or_file("/nonexistent/x.toml").expect_err("missing");
    assert!(e.to_string().contains("/nonexistent/x.toml"), "{e}");
}

#[test]
fn a_trace_file_and_overrides_reach_the_run() {
    let csv = scratch(
        "ramp.csv",
        "# time_s, speed_kph\ntime,speed\n0,30\n1,30\n3,40\n",
    );
    let text = MINIMAL.replace(
        "constant_speed_kph = 30.0",
        &format!(
            "trace_file = \"{}\"\nspeed_unit = \"kph\"",
            csv.file_name().and_then(|n| n.to_str()).expect("name")
        ),
    ) + "[set.plant]\nvehicle.mass_kg = 1700.0\n[set.ctrl.schedule]\nmin_interval_s = 2.0\n";
    let path = scratch("ramp.toml", &text);
    let s = Scenario::from_file(&path).expect("reads");
    let TraceSpec::Table { time_s, speed_mps } = &s.trace else {
        panic!("a table: {:?}", s.trace)
    };
    assert_eq!(time_s, &vec![0.0, 1.0, 3.0]);
    assert!((speed_mps[2] - 40.0 / 3.6).abs() < 1e-12);
    let mut sets: Vec<String> = s.sets.iter().map(|o| o.arg.clone()).collect();
    sets.sort();
    assert_eq!(
        sets,
        [
            "ctrl.schedule.min_interval_s=2.0",
            "plant.vehicle.mass_kg=1700.0"
        ]
    );
    // The scenario's overrides are applied, and the command line's win over them.
    let arg = path.display().to_string();
    let cli = Cli::try_parse_from(["amt-hil", arg.as_str()]).expect("parses");
    assert_eq!(
        cli.configs().expect("configs").plant.vehicle.mass_kg,
        1700.0
    );
    let cli = Cli::try_parse_from([
        "amt-hil",
        arg.as_str(),
        "--set",
        "plant.vehicle.mass_kg=1600",
    ])
    .expect("parses");
    assert_eq!(
        cli.configs().expect("configs").plant.vehicle.mass_kg,
        1600.0
    );
}

#[test]
fn a_scenario_file_runs_as_its_built_in_twin_does() {
    // The shipped shift-1-2 file, copied elsewhere, gives the built-in's trajectory hash.
    let copy = scratch("my-shift.toml", BUILT_IN[0].1);
    let from_file = Scenario::from_file(&copy).expect("reads");
    let plant = PlantParams::load(None, &[]).expect("plant");
    let ctrl = CtrlConfig::load(None, &[]).expect("ctrl");
    let mpc = MpcConfig::load(None, &[]).expect("mpc");
    let run = |scenario: Scenario| {
        let settings = RunSettings::new(scenario, ControllerKind::Pid);
        run_in_process(&plant, &ctrl, &mpc, &settings, std::io::sink())
            .expect("runs")
            .0
            .trajectory_sha256
    };
    assert_eq!(
        run(from_file),
        run(Scenario::shift_1_2().expect("built in"))
    );
}

#[test]
fn a_commanded_shift_list_shifts_at_its_times_in_its_order() {
    let text = MINIMAL
        .replace("gear = 2\n", "gear = 1\n")
        .replace("duration_s = 2.0", "duration_s = 5.0")
        .replace(
            "mode = \"forced-shift:3\"",
            "mode = \"shifts:2@0,3@1.5,2@3.2\"",
        );
    let scenario = Scenario::from_file(&scratch("commanded.toml", &text)).expect("reads");
    assert!(scenario.requires_shift());
    let plant = PlantParams::load(None, &[]).expect("plant");
    let ctrl = CtrlConfig::load(None, &[]).expect("ctrl");
    let mpc = MpcConfig::load(None, &[]).expect("mpc");
    let settings = RunSettings::new(scenario, ControllerKind::Mpc);
    let report = run_in_process(&plant, &ctrl, &mpc, &settings, std::io::sink())
        .expect("runs")
        .0;
    let shifts: Vec<(i32, i32, f64, bool)> = report
        .all_shifts
        .iter()
        .map(|s| (s.from_gear, s.to_gear, s.start_s, s.completed))
        .collect();
    assert_eq!(shifts.len(), 3, "{shifts:?}");
    for ((from, to, start, completed), (want_from, want_to, at)) in
        shifts.iter().zip([(1, 2, 0.0), (2, 3, 1.5), (3, 2, 3.2)])
    {
        assert_eq!((*from, *to), (want_from, want_to), "{shifts:?}");
        // Within a control period of its time (the TCU's clock sums the periods).
        assert!((start - at).abs() < 2e-3, "{shifts:?}");
        assert!(completed, "{shifts:?}");
    }
    assert!(
        "shifts:2@0,3@1.5,2@3.2".parse::<TcuMode>().is_ok()
            && "shifts:2@1,3@0.5".parse::<TcuMode>().is_err(),
        "times must increase"
    );
}

#[test]
fn varied_keys_read_with_the_value_in_force_and_bad_ones_are_refused_by_key() {
    use amt_hil::scenario::Variation;
    let text = MINIMAL.to_owned()
        + "[set.plant]\nsynchronizer.cone_friction = 0.09\n\
           [[vary]]\nkey = \"plant.synchronizer.cone_friction\"\nspread = 0.1\n\
           [[vary]]\nkey = \"plant.vehicle.mass_kg\"\nvalues = [1500.0, 1950.0]\n\
           [[vary]]\nkey = \"ctrl.schedule.min_interval_s\"\nrange = [0.5, 1.5]\n";
    let s = Scenario::from_file(&scratch("varied.toml", &text)).expect("reads");
    assert_eq!(s.varies.len(), 3);
    // The spread is around the value the scenario's own override puts in force.
    assert_eq!(
        s.varies[0].variation,
        Variation::Spread {
            fraction: 0.1,
            base: 0.09
        }
    );
    assert!(!s.varies[1].is_drawn() && s.varies[2].is_drawn());
    let bad: &[(&str, &str)] = &[
        (
            "[[vary]]\nkey = \"plant.nope.x\"\nspread = 0.1\n",
            "vary[0].key",
        ),
        ("[[vary]]\nkey = \"plnt.x\"\nvalues = [1]\n", "vary[0].key"),
        (
            "[[vary]]\nkey = \"plant.vehicle.mass_kg\"\nspread = 1.5\n",
            "vary[0].spread",
        ),
        (
            "[[vary]]\nkey = \"plant.vehicle.mass_kg\"\nrange = [2.0, 1.0]\n",
            "vary[0].range",
        ),
        (
            "[[vary]]\nkey = \"plant.vehicle.mass_kg\"\nvalues = []\n",
            "vary[0].values",
        ),
        ("[[vary]]\nkey = \"plant.vehicle.mass_kg\"\n", "vary[0]"),
        (
            "[[vary]]\nkey = \"plant.vehicle.mass_kg\"\nspread = 0.1\n\
             [[vary]]\nkey = \"plant.vehicle.mass_kg\"\nvalues = [1.0]\n",
            "vary[1].key",
        ),
    ];
    for (extra, key) in bad {
        let path = scratch("bad-vary.toml", &(MINIMAL.to_owned() + extra));
        let e = Scenario::from_file(&path).expect_err(extra).to_string();
        assert!(
            e.contains(&format!(": {key}:")),
            "{extra}: expected {key} in {e}"
        );
    }
}

#[test]
fn events_read_as_a_timeline_and_bad_ones_are_refused_by_key() {
    use plant_rt::timeline::{
        Action, Actuator, ActuatorFault, Direction, SensorChannel, SensorFault, Signal, Trigger,
    };
    let text = MINIMAL.to_owned()
        + "[[event]]\nname = \"stall\"\nphase = \"clutch_engage\"\nshift = 2\nafter_s = 0.01\n\
           for_s = 0.2\ncommand_loss = true\n\
           [[event]]\nsignal = \"vehicle_speed_kph\"\nfalls_to = 20.0\npedal = { brake = 0.4 }\n\
           [[event]]\nat_s = 1.5\nset = { synchronizer = { cone_friction = 0.085 } }\n";
    let s = Scenario::from_file(&scratch("events.toml", &text)).expect("reads");
    assert_eq!(s.timeline.len(), 3);
    assert_eq!(s.timeline[0].name, "stall");
    assert_eq!(
        s.timeline[0].trigger,
        Trigger::Phase {
            phase: ShiftPhase::ClutchEngage,
            shift: 2,
            after_s: 0.01
        }
    );
    assert_eq!(s.timeline[0].duration_s, Some(0.2));
    assert_eq!(s.timeline[0].action, Action::CommandLoss);
    assert_eq!(
        s.timeline[1].name, "pedal-2",
        "named by its action and place"
    );
    assert_eq!(
        s.timeline[1].trigger,
        Trigger::Crossing {
            signal: Signal::VehicleSpeedKph,
            direction: Direction::Falls,
            threshold: 20.0,
            after_s: 0.0
        }
    );
    assert_eq!(
        s.timeline[1].action,
        Action::Pedal {
            accel: 0.0,
            brake: 0.4
        }
    );
    assert_eq!(
        s.timeline[2].action,
        Action::SetPlant {
            sets: vec!["synchronizer.cone_friction=0.085".to_owned()]
        }
    );
    let faults = MINIMAL.to_owned()
        + "[[event]]\nat_s = 0.5\nsensor = { channel = \"clutch_current\", fault = \"gain\", factor = 1.5 }\n\
           [[event]]\nat_s = 0.6\nactuator = { actuator = \"select\", fault = \"bridge_stuck\", voltage_v = -3.0 }\n\
           [[event]]\nat_s = 0.7\ndriveline = { gear = 4, fault = \"engagement_blocked\" }\n\
           [[event]]\nat_s = 0.8\nsupply_ramp = { to_v = 14.0, over_s = 2.0 }\n\
           [[event]]\nat_s = 0.9\nsupply_ramp = { to_v = 20.0 }\n\
           [[event]]\nat_s = 1.0\nactuator = { actuator = \"clutch\", fault = \"overheated\", temperature_c = 140.0 }\n";
    let f = Scenario::from_file(&scratch("faults.toml", &faults)).expect("reads");
    assert_eq!(
        f.timeline[0].action,
        Action::Sensor {
            channel: SensorChannel::Current(Actuator::Clutch),
            fault: SensorFault::Gain { factor: 1.5 }
        }
    );
    assert_eq!(
        f.timeline[1].action,
        Action::Actuator {
            actuator: Actuator::Select,
            fault: ActuatorFault::BridgeStuck { voltage_v: -3.0 }
        }
    );
    assert_eq!(
        f.timeline[2].action,
        Action::Driveline {
            gear: 4,
            fault: plant_rt::timeline::DrivelineFault::EngagementBlocked
        }
    );
    assert_eq!(
        f.timeline[3].action,
        Action::SupplyRamp {
            to_v: 14.0,
            over_s: 2.0
        }
    );
    assert_eq!(
        f.timeline[4].action,
        Action::SupplyRamp {
            to_v: 20.0,
            over_s: 0.0
        },
        "a step without over_s"
    );
    assert_eq!(
        f.timeline[5].action,
        Action::Actuator {
            actuator: Actuator::Clutch,
            fault: ActuatorFault::Overheated {
                temperature_c: 140.0
            }
        }
    );
    let bad: &[(&str, &str)] = &[
        ("[[event]]\ncommand_loss = true\n", "event[0].at_s"),
        (
            "[[event]]\nat_s = 1.0\nphase = \"select\"\ncommand_loss = true\n",
            "event[0].at_s",
        ),
        ("[[event]]\nat_s = 1.0\n", "event[0].pedal"),
        (
            "[[event]]\nat_s = 1.0\ncommand_loss = true\npedal = { accel = 1.0 }\n",
            "event[0].pedal",
        ),
        (
            "[[event]]\nphase = \"synchronize\"\ncommand_loss = true\n",
            "event[0].phase",
        ),
        (
            "[[event]]\nphase = \"select\"\nshift = 0\ncommand_loss = true\n",
            "event[0].shift",
        ),
        (
            "[[event]]\nsignal = \"speed\"\nrises_to = 1.0\ncommand_loss = true\n",
            "event[0].signal",
        ),
        (
            "[[event]]\nsignal = \"engine_speed_rpm\"\ncommand_loss = true\n",
            "event[0].signal",
        ),
        (
            "[[event]]\nat_s = 1.0\nafter_s = 0.1\ncommand_loss = true\n",
            "event[0].after_s",
        ),
        (
            "[[event]]\nat_s = -1.0\ncommand_loss = true\n",
            "event[0].at_s",
        ),
        (
            "[[event]]\nat_s = 1.0\nfor_s = 0.0\ncommand_loss = true\n",
            "event[0].for_s",
        ),
        (
            "[[event]]\nat_s = 1.0\npedal = { accel = 1.5 }\n",
            "event[0].pedal.accel",
        ),
        (
            "[[event]]\nat_s = 1.0\npedal = { acel = 1.0 }\n",
            "event[0].pedal.acel",
        ),
        (
            "[[event]]\nat_s = 1.0\nset = { supply = { voltage = 9.0 } }\n",
            "event[0].set",
        ),
        (
            "[[event]]\nat_s = 1.0\nset = { supply = { voltage_v = -9.0 } }\n",
            "event[0].set",
        ),
        (
            "[[event]]\nat_s = 1.0\ncommand_loss = false\n",
            "event[0].command_loss",
        ),
        (
            "[[event]]\nname = \"x\"\nat_s = 1.0\ncommand_loss = true\n\
             [[event]]\nname = \"x\"\nat_s = 2.0\ncommand_loss = true\n",
            "event[1].name",
        ),
        (
            "[[event]]\nat_s = 1.0\nwhen = 2\ncommand_loss = true\n",
            "event[0].when",
        ),
        (
            "[[event]]\nat_s = 1.0\nsensor = { channel = \"gearbox\", fault = \"stuck\" }\n",
            "event[0].sensor.channel",
        ),
        (
            "[[event]]\nat_s = 1.0\nsensor = { channel = \"shift_position\", fault = \"melted\" }\n",
            "event[0].sensor.fault",
        ),
        (
            "[[event]]\nat_s = 1.0\nsensor = { channel = \"shift_position\", fault = \"offset\" }\n",
            "event[0].sensor.value",
        ),
        (
            "[[event]]\nat_s = 1.0\nsensor = { channel = \"shift_position\", fault = \"stuck\", value = 1.0 }\n",
            "event[0].sensor.value",
        ),
        (
            "[[event]]\nat_s = 1.0\nsensor = { channel = \"vehicle_speed\", fault = \"noise\", sigma = -1.0 }\n",
            "event[0].sensor.sigma",
        ),
        (
            "[[event]]\nat_s = 1.0\nsensor = { channel = \"shift_position\", fault = \"delay\" }\n",
            "event[0].sensor.delay_s",
        ),
        (
            "[[event]]\nat_s = 1.0\nsensor = { channel = \"shift_position\", fault = \"delay\", delay_s = -0.01 }\n",
            "event[0].sensor.delay_s",
        ),
        (
            "[[event]]\nat_s = 1.0\nsensor = { channel = \"shift_position\", fault = \"lost_counts\", max_rate = 0.1, delay_s = 0.01 }\n",
            "event[0].sensor.delay_s",
        ),
        (
            "[[event]]\nat_s = 1.0\nsensor = { channel = \"shift_position\", fault = \"lost_counts\", max_rate = 0.0 }\n",
            "event[0].sensor.max_rate",
        ),
        (
            "[[event]]\nat_s = 1.0\nactuator = { actuator = \"brake\", fault = \"jam\" }\n",
            "event[0].actuator.actuator",
        ),
        (
            "[[event]]\nat_s = 1.0\nactuator = { actuator = \"shift\", fault = \"fire\" }\n",
            "event[0].actuator.fault",
        ),
        (
            "[[event]]\nat_s = 1.0\nactuator = { actuator = \"shift\", fault = \"bridge_stuck\" }\n",
            "event[0].actuator.voltage_v",
        ),
        (
            "[[event]]\nat_s = 1.0\nactuator = { actuator = \"shift\", fault = \"jam\", voltage_v = 3.0 }\n",
            "event[0].actuator.voltage_v",
        ),
        (
            "[[event]]\nat_s = 1.0\ndriveline = { gear = 6, fault = \"engagement_blocked\" }\n",
            "event[0].driveline.gear",
        ),
        (
            "[[event]]\nat_s = 1.0\ndriveline = { gear = 2, fault = \"worn\" }\n",
            "event[0].driveline.fault",
        ),
        (
            "[[event]]\nat_s = 1.0\nactuator = { actuator = \"shift\", fault = \"overheated\" }\n",
            "event[0].actuator.temperature_c",
        ),
        (
            "[[event]]\nat_s = 1.0\nactuator = { actuator = \"shift\", fault = \"overheated\", temperature_c = 900.0 }\n",
            "event[0].actuator.temperature_c",
        ),
        (
            "[[event]]\nat_s = 1.0\nactuator = { actuator = \"shift\", fault = \"jam\", temperature_c = 90.0 }\n",
            "event[0].actuator.temperature_c",
        ),
        (
            "[[event]]\nat_s = 1.0\nsupply_ramp = { to_v = -1.0 }\n",
            "event[0].supply_ramp.to_v",
        ),
        (
            "[[event]]\nat_s = 1.0\nsupply_ramp = { to_v = 12.0, over_s = -0.5 }\n",
            "event[0].supply_ramp.over_s",
        ),
    ];
    for (extra, key) in bad {
        let path = scratch("bad-event.toml", &(MINIMAL.to_owned() + extra));
        let e = Scenario::from_file(&path).expect_err(extra).to_string();
        assert!(
            e.contains(&format!(": {key}:")),
            "{extra}: expected {key} in {e}"
        );
    }
}

#[test]
fn a_campaign_expands_sweeps_and_seeds_with_one_draw_for_every_controller() {
    use amt_hil::campaign::{CampaignCli, cases};
    let text = MINIMAL.to_owned()
        + "[[vary]]\nkey = \"plant.vehicle.mass_kg\"\nvalues = [1500.0, 1950.0]\n\
           [[vary]]\nkey = \"plant.synchronizer.cone_friction\"\nrange = [0.08, 0.10]\n";
    let path = scratch("expand.toml", &text);
    let scenario = Scenario::from_file(&path).expect("reads");
    let arg = path.display().to_string();
    let cli = CampaignCli::try_parse_from(["c", arg.as_str(), "--seeds", "3"]).expect("parses");
    let all = cases(&cli, &[(path.clone(), scenario.clone())]);
    // 2 masses x 3 seeds x 2 controllers.
    assert_eq!(all.len(), 12);
    assert_eq!(all[0].id, "expand/pid/seed=0,mass_kg=1500.0");
    let draws = |c: &amt_hil::campaign::Case| -> Vec<String> {
        c.overrides.iter().map(|o| o.arg.clone()).collect()
    };
    // PID and MPC of one point and seed see the same plant; seeds differ; a second
    // expansion draws the same values.
    assert_eq!(draws(&all[0]), draws(&all[1]));
    assert_ne!(draws(&all[0]), draws(&all[2]));
    let again = cases(&cli, &[(path, scenario)]);
    assert!(all.iter().zip(&again).all(|(a, b)| draws(a) == draws(b)));
    for c in &all {
        let mu = c
            .overrides
            .iter()
            .find(|o| o.key == "synchronizer.cone_friction")
            .and_then(|o| o.value.as_float())
            .expect("a drawn friction");
        assert!((0.08..=0.10).contains(&mu), "{mu}");
    }
    // Without spreads a scenario runs once whatever --seeds says.
    let plain = scratch("plain.toml", MINIMAL);
    let s = Scenario::from_file(&plain).expect("reads");
    let cli =
        CampaignCli::try_parse_from(["c", "--seeds", "5", "--controller", "pid"]).expect("parses");
    assert_eq!(cases(&cli, &[(plain, s)]).len(), 1);
}
