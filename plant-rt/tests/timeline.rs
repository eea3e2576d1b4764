//! The timeline of events: each trigger kind fires at the tick it says, each action does
//! what it says for its window, and a change of parameters carries the plant's state on.

use amt_core::config::{Document, SetOverride};
use ipc_types::ShiftPhase;
use plant_rt::closed_loop::{Actuation, ClosedLoop};
use plant_rt::timeline::{
    Action, Direction, EventRecord, EventSpec, Signal, Timeline, TimelineError, Trigger,
};
use plant_rt::{InitialCondition, Plant, PlantParams, SpeedTrace};

const DT: f64 = 1e-3;

fn cruising_plant(params: &PlantParams) -> Plant {
    Plant::new(
        params,
        &InitialCondition {
            gear: 1,
            vehicle_speed_mps: 5.0,
        },
        SpeedTrace::Constant(5.0),
    )
    .expect("plant")
}

fn event(name: &str, trigger: Trigger, action: Action, duration_s: Option<f64>) -> EventSpec {
    EventSpec {
        name: name.to_owned(),
        trigger,
        action,
        duration_s,
    }
}

fn at(time_s: f64) -> Trigger {
    Trigger::At { time_s }
}

/// A loop over the default plant with `events` (parameter changes layered on the
/// defaults by their keys).
fn looped_with(events: &[EventSpec]) -> ClosedLoop {
    let params = PlantParams::default_embedded();
    let parameters =
        plant_rt::timeline::event_parameters(events, |sets| PlantParams::load(None, sets))
            .expect("parameters");
    let timeline = Timeline::new(events, parameters, DT).expect("timeline");
    let mut looped = ClosedLoop::new(cruising_plant(&params), DT, 1, 1);
    looped.set_timeline(timeline);
    looped
}

fn record<'a>(records: &'a [EventRecord], name: &str) -> &'a EventRecord {
    records.iter().find(|r| r.name == name).expect("recorded")
}

#[test]
fn a_time_trigger_holds_the_pedals_for_its_window_then_the_driver_takes_over() {
    let kickdown = event(
        "kickdown",
        at(0.1),
        Action::Pedal {
            accel: 1.0,
            brake: 0.0,
        },
        Some(0.05),
    );
    let mut looped = looped_with(&[kickdown]);
    let mut accel = Vec::new();
    for _ in 0..200 {
        looped.advance(&Actuation::default());
        accel.push(looped.plant().state().driver.pedals.accel);
    }
    // accel[k] is the pedal over tick k: held from tick 100 to tick 149.
    assert!(
        accel[..100].iter().all(|&a| a < 0.9),
        "{:?}",
        &accel[95..100]
    );
    assert!(accel[100..150].iter().all(|&a| a == 1.0));
    assert!(
        accel[150..].iter().all(|&a| a < 1.0),
        "the follower is back"
    );
    let records = looped.timeline_records();
    let r = record(&records, "kickdown");
    assert_eq!(r.fired_tick, Some(100));
    assert!((r.fired_at_s.unwrap() - 0.1).abs() < 1e-9, "{r:?}");
    assert!((r.ended_at_s.unwrap() - 0.15).abs() < 1e-9, "{r:?}");
    assert_eq!(r.trigger, "at 0.1 s");
}

#[test]
fn a_phase_trigger_counts_shifts_and_waits_its_delay() {
    let second = event(
        "second",
        Trigger::Phase {
            phase: ShiftPhase::ClutchDisengage,
            shift: 2,
            after_s: 0.005,
        },
        Action::CommandLoss,
        Some(0.003),
    );
    let first = event(
        "first",
        Trigger::Phase {
            phase: ShiftPhase::ShiftOut,
            shift: 1,
            after_s: 0.0,
        },
        Action::CommandLoss,
        Some(0.001),
    );
    let never = event(
        "third",
        Trigger::Phase {
            phase: ShiftPhase::ClutchDisengage,
            shift: 3,
            after_s: 0.0,
        },
        Action::CommandLoss,
        None,
    );
    let mut looped = looped_with(&[second, first, never]);
    let phase_of = |tick: u64| match tick {
        10..=19 => ShiftPhase::ClutchDisengage,
        20..=29 => ShiftPhase::ShiftOut,
        40..=69 => ShiftPhase::ClutchDisengage,
        _ => ShiftPhase::Idle,
    };
    let mut lost = Vec::new();
    for tick in 0..100 {
        lost.push(looped.command_lost());
        looped.advance(&Actuation {
            phase: phase_of(tick).code(),
            ..Actuation::default()
        });
    }
    let lost_ticks: Vec<usize> = (0..100).filter(|&k| lost[k]).collect();
    // Shift 1's shift_out starts at tick 20 and acts from tick 21 for one tick; shift 2
    // starts at tick 40, +5 ms: ticks 45..=47.
    assert_eq!(lost_ticks, [21, 45, 46, 47]);
    let records = looped.timeline_records();
    assert_eq!(record(&records, "first").fired_tick, Some(21));
    assert_eq!(record(&records, "second").fired_tick, Some(45));
    assert_eq!(record(&records, "second").commands_lost, 3);
    assert_eq!(record(&records, "third").fired_at_s, None, "no third shift");
    assert_eq!(
        record(&records, "second").trigger,
        "5 ms after shift 2's clutch_disengage"
    );
}

#[test]
fn a_crossing_fires_where_the_signal_crosses_and_not_from_the_starting_side() {
    let brake = event(
        "brake",
        at(0.0),
        Action::Pedal {
            accel: 0.0,
            brake: 1.0,
        },
        None,
    );
    let falls = |name: &str, threshold: f64, direction: Direction| {
        event(
            name,
            Trigger::Crossing {
                signal: Signal::VehicleSpeedKph,
                direction,
                threshold,
                after_s: 0.0,
            },
            Action::CommandLoss,
            Some(0.001),
        )
    };
    let mut looped = looped_with(&[
        brake,
        falls("below-15", 15.0, Direction::Falls),
        // The car starts at 18 km/h, above: a rise to 10 needs a fall below first.
        falls("rise-to-10", 10.0, Direction::Rises),
    ]);
    let mut speed_kph = vec![looped.plant().state().vehicle.speed_mps * 3.6];
    for _ in 0..3000 {
        looped.advance(&Actuation::default());
        speed_kph.push(looped.plant().state().vehicle.speed_mps * 3.6);
    }
    let records = looped.timeline_records();
    let r = record(&records, "below-15");
    let tick = r.fired_tick.expect("the braking car passes 15 km/h") as usize;
    // Evaluated on the state at the start of the tick it fires at.
    assert!(
        speed_kph[tick] <= 15.0 && speed_kph[tick - 1] > 15.0,
        "{r:?}"
    );
    assert_eq!(record(&records, "rise-to-10").fired_at_s, None);
    assert_eq!(r.trigger, "vehicle_speed_kph falls to 15");
}

#[test]
fn parameter_changes_swap_in_and_back_and_the_latest_one_wins() {
    let supply = |name: &str, start_s: f64, volts: f64| {
        event(
            name,
            at(start_s),
            Action::SetPlant {
                sets: vec![format!("supply.voltage_v={volts}")],
            },
            Some(0.1),
        )
    };
    let mut looped = looped_with(&[supply("dip", 0.05, 20.0), supply("deeper", 0.1, 16.0)]);
    let mut voltage = Vec::new();
    for _ in 0..300 {
        voltage.push(looped.plant().params().supply.voltage_v);
        looped.advance(&Actuation::default());
    }
    assert_eq!(voltage[49], 24.0);
    assert_eq!(voltage[50], 20.0, "the dip from its tick");
    assert_eq!(voltage[100], 16.0, "the later change wins while both act");
    assert_eq!(
        voltage[170], 16.0,
        "the dip's end leaves the deeper one in force"
    );
    assert_eq!(
        voltage[200], 24.0,
        "both over: the run's own parameters again"
    );
    // The bus follows the supply from the step after the change.
    assert!(looped.plant().state().bus_voltage_v > 23.0);
}

#[test]
fn a_change_to_the_same_values_leaves_the_run_bit_identical() {
    // The swap carries the sensors' noise stream and encoder history: a change that
    // changes nothing must not show in what the TCU measures.
    let same = event(
        "same",
        at(0.02),
        Action::SetPlant {
            sets: vec!["supply.voltage_v=24.0".to_owned()],
        },
        Some(0.03),
    );
    let measure = |events: &[EventSpec]| {
        let mut looped = looped_with(events);
        let drive = Actuation {
            voltage_v: [0.5, -0.3, 0.2],
            ..Actuation::default()
        };
        (0..100)
            .map(|_| {
                looped.advance(&drive);
                format!("{:?}", looped.sensors())
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(measure(&[same]), measure(&[]));
}

#[test]
fn a_timeline_refuses_what_it_cannot_run() {
    let loss = event("a", at(0.1), Action::CommandLoss, None);
    let twice = Timeline::new(&[loss.clone(), loss.clone()], vec![], DT);
    assert!(
        matches!(&twice, Err(TimelineError::Invalid(e)) if e.key() == "event[1].name"),
        "{twice:?}"
    );
    let change = event(
        "change",
        at(0.0),
        Action::SetPlant {
            sets: vec!["supply.voltage_v=20".to_owned()],
        },
        None,
    );
    assert!(matches!(
        Timeline::new(&[change], vec![], DT),
        Err(TimelineError::Unprepared(name)) if name == "change"
    ));
    let negative = event("late", at(-1.0), Action::CommandLoss, Some(0.0));
    match Timeline::new(&[negative], vec![], DT) {
        Err(TimelineError::Invalid(e)) => assert_eq!(e.key(), "event[0].at_s"),
        other => panic!("{other:?}"),
    }
    let bad_key = event(
        "bad",
        at(0.0),
        Action::SetPlant {
            sets: vec!["supply.voltage=20".to_owned()],
        },
        None,
    );
    let err = plant_rt::timeline::event_parameters(&[bad_key], |sets: &[SetOverride]| {
        PlantParams::load(None, sets)
    })
    .expect_err("an unknown key");
    assert!(err.to_string().contains("supply.voltage"), "{err}");
}

/// The TCU's view and the rows of 300 ticks with no command, under `events`.
fn views(events: &[EventSpec]) -> (Vec<ipc_types::Sensors>, Vec<hil_rt::TrajectoryRow>) {
    let mut looped = looped_with(events);
    let mut seen = Vec::new();
    let mut rows = Vec::new();
    for _ in 0..300 {
        seen.push(looped.sensors());
        rows.extend(looped.advance(&Actuation::default()));
    }
    (seen, rows)
}

#[test]
fn sensor_faults_falsify_only_what_the_tcu_sees_and_only_in_their_window() {
    use plant_rt::timeline::{FAULT_INJECTED, SensorChannel, SensorFault};
    let (baseline, truth) = views(&[]);
    let speed = |s: &ipc_types::Sensors| s.vehicle_speed_mps;
    let faults = [
        SensorFault::Stuck,
        SensorFault::StuckAt { value: 3.0 },
        SensorFault::Offset { value: 0.5 },
        SensorFault::Gain { factor: 2.0 },
        SensorFault::Noise { sigma: 0.2 },
        SensorFault::OpenWire,
        SensorFault::Delay { delay_s: 0.01 },
        SensorFault::LostCounts { max_rate: 0.001 },
    ];
    for fault in faults {
        let spec = event(
            fault.name(),
            at(0.05),
            Action::Sensor {
                channel: SensorChannel::VehicleSpeed,
                fault,
            },
            Some(0.2),
        );
        let (seen, rows) = views(&[spec]);
        // Outside the window (ticks 50..250) the TCU sees the plant's measurement.
        for k in (0..50).chain(250..300) {
            assert_eq!(speed(&seen[k]), speed(&baseline[k]), "{fault:?} tick {k}");
        }
        let window: Vec<(f64, f64)> = (50..250)
            .map(|k| (speed(&seen[k]), speed(&baseline[k])))
            .collect();
        match fault {
            SensorFault::Stuck => {
                assert!(window.iter().all(|&(s, _)| s == speed(&baseline[50])));
                assert!(
                    window.iter().any(|&(_, b)| b != speed(&baseline[50])),
                    "it moves"
                );
            }
            SensorFault::StuckAt { value } => assert!(window.iter().all(|&(s, _)| s == value)),
            SensorFault::Offset { value } => {
                assert!(window.iter().all(|&(s, b)| s == b + value));
            }
            SensorFault::Gain { factor } => {
                assert!(window.iter().all(|&(s, b)| s == b * factor));
            }
            SensorFault::Noise { sigma } => {
                let n = window.len() as f64;
                let d: Vec<f64> = window.iter().map(|&(s, b)| s - b).collect();
                let mean = d.iter().sum::<f64>() / n;
                let sd = (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
                assert!(mean.abs() < 4.0 * sigma / n.sqrt(), "mean {mean}");
                assert!((sd / sigma - 1.0).abs() < 0.2, "sd {sd} for sigma {sigma}");
            }
            SensorFault::OpenWire => assert!(window.iter().all(|&(s, _)| s.is_nan())),
            SensorFault::Delay { delay_s } => {
                // 10 ticks late, the history kept from before the window.
                let ticks = (delay_s / 1e-3).round() as usize;
                for k in 50..250 {
                    assert_eq!(speed(&seen[k]), speed(&baseline[k - ticks]), "tick {k}");
                }
            }
            SensorFault::LostCounts { max_rate } => {
                // The reading follows at most max_rate; what the truth did beyond is lost.
                let step = max_rate * 1e-3 * (1.0 + 1e-9);
                for k in 51..250 {
                    assert!(
                        (speed(&seen[k]) - speed(&seen[k - 1])).abs() <= step,
                        "tick {k}"
                    );
                }
                assert_eq!(speed(&seen[50]), speed(&baseline[50]));
                // The truth moved more than the counter could follow: the limit acted.
                let moved = (speed(&baseline[249]) - speed(&baseline[50])).abs();
                assert!(moved > 2.0 * max_rate * 0.2, "{moved}");
            }
        }
        // The plant's truth is untouched: the same rows, marked where the fault acts.
        assert_eq!(rows.len(), truth.len());
        for (k, (row, clean)) in rows.iter().zip(&truth).enumerate() {
            let marked = (50..250).contains(&k);
            assert_eq!(row.fault_flags & FAULT_INJECTED != 0, marked, "tick {k}");
            let unmarked = hil_rt::TrajectoryRow {
                fault_flags: row.fault_flags & !FAULT_INJECTED,
                ..*row
            };
            assert_eq!(&unmarked, clean, "{fault:?} tick {k}");
        }
    }
}

#[test]
fn an_open_winding_carries_no_current_and_a_stuck_bridge_drives_its_motor() {
    use plant_rt::timeline::{Actuator, ActuatorFault};
    let drive = |events: &[EventSpec], volts: [f64; 3]| {
        let mut looped = looped_with(events);
        let command = Actuation {
            voltage_v: volts,
            ..Actuation::default()
        };
        let mut current = Vec::new();
        let mut applied = Vec::new();
        for _ in 0..60 {
            let row = looped.advance(&command).expect("every tick logged");
            applied.push(row.voltage_v);
            current.push(looped.plant().state().actuators[2].motor.current_a);
        }
        (current, applied)
    };
    let open = event(
        "open",
        at(0.02),
        Action::Actuator {
            actuator: Actuator::Shift,
            fault: ActuatorFault::OpenWinding,
        },
        None,
    );
    let (healthy, _) = drive(&[], [0.0, 0.0, 6.0]);
    let (opened, _) = drive(&[open], [0.0, 0.0, 6.0]);
    assert!(
        healthy[30..].iter().all(|i| i.abs() > 0.1),
        "{:?}",
        &healthy[30..35]
    );
    assert_eq!(&opened[..20], &healthy[..20], "healthy before the fault");
    assert!(
        opened[20..].iter().all(|&i| i == 0.0),
        "{:?}",
        &opened[18..24]
    );

    // Stuck at 6 V while the controller commands 0 V: the motor is driven as by 6 V.
    let stuck = event(
        "stuck",
        at(0.0),
        Action::Actuator {
            actuator: Actuator::Shift,
            fault: ActuatorFault::BridgeStuck { voltage_v: 6.0 },
        },
        None,
    );
    let (stuck_current, applied) = drive(&[stuck], [0.0, 0.0, 0.0]);
    assert!(
        applied.iter().all(|v| v[2] == 6.0),
        "the rows log what is applied"
    );
    assert_eq!(stuck_current, healthy, "as if 6 V were commanded");
}

#[test]
fn a_jam_holds_the_linkage_where_it_was_and_the_stalled_motor_draws_v_over_r() {
    use plant_rt::timeline::{Actuator, ActuatorFault};
    let jam = event(
        "jam",
        at(0.03),
        Action::Actuator {
            actuator: Actuator::Select,
            fault: ActuatorFault::Jam,
        },
        Some(0.1),
    );
    let mut looped = looped_with(&[jam]);
    let command = Actuation {
        voltage_v: [0.0, 4.0, 0.0],
        ..Actuation::default()
    };
    let mut position = Vec::new();
    for _ in 0..200 {
        looped.advance(&command);
        let a = looped.plant().state().actuators[1];
        position.push(a.position_m);
        if (35..130).contains(&position.len()) {
            assert_eq!(a.motor.speed_rad_s, 0.0, "stalled while jammed");
        }
    }
    assert!(position[29] > position[5], "it moves before the jam");
    let held = position[29];
    assert!(
        position[30..130].iter().all(|&x| x == held),
        "held where it jammed"
    );
    assert!(position[199] > held, "it moves on once the jam is gone");
    // Stalled for 100 ms (many L/R): the current is the terminal voltage over the winding's
    // resistance (100 ms barely warm it).
    let mut probe = looped_with(&[event(
        "jam",
        at(0.0),
        Action::Actuator {
            actuator: Actuator::Select,
            fault: ActuatorFault::Jam,
        },
        None,
    )]);
    for _ in 0..100 {
        probe.advance(&command);
    }
    let a = probe.plant().state().actuators[1];
    let r_cold = probe.plant().motors()[1].resistance_ohm;
    let expected = a.terminal_voltage_v / r_cold;
    assert!(
        (a.motor.current_a / expected - 1.0).abs() < 0.05,
        "{} A against V/R = {expected} A",
        a.motor.current_a
    );
}

#[test]
fn a_supply_ramp_takes_the_battery_linearly_to_its_level_and_back_after_its_window() {
    let ramp = event(
        "ramp",
        at(0.02),
        Action::SupplyRamp {
            to_v: 12.0,
            over_s: 0.1,
        },
        Some(0.2),
    );
    let mut looped = looped_with(&[ramp]);
    let nominal = PlantParams::default_embedded().supply.voltage_v;
    // No current drawn: the bus is the battery.
    let mut bus = Vec::new();
    for _ in 0..300 {
        looped.advance(&Actuation::default());
        bus.push(looped.plant().state().bus_voltage_v);
    }
    let fired = record(&looped.timeline_records(), "ramp")
        .fired_tick
        .expect("fired") as usize;
    let expected = |k: usize| {
        let since = (k as f64 - fired as f64) * DT;
        nominal + (12.0 - nominal) * (since / 0.1).clamp(0.0, 1.0)
    };
    for (k, &v) in bus.iter().enumerate().take(fired) {
        assert_eq!(v, nominal, "tick {k}: before the ramp");
    }
    // Bus voltage at the end of tick k: the ramp's level at the tick's start.
    for (k, &v) in bus.iter().enumerate().skip(fired).take(200) {
        assert!((v - expected(k)).abs() < 1e-9, "tick {k}: {v}");
    }
    assert!((bus[fired + 50] - 0.5 * (nominal + 12.0)).abs() < 1e-9);
    assert_eq!(bus[fired + 150], 12.0, "held at its level");
    assert_eq!(bus[fired + 201], nominal, "back after the window");
}

#[test]
fn an_overheated_motor_is_held_at_its_temperature_and_draws_v_over_its_hot_resistance() {
    use plant_rt::motor::{ALPHA_COPPER_PER_K, BETA_FERRITE_PER_K};
    use plant_rt::timeline::{Actuator, ActuatorFault};
    let jam = event(
        "jam",
        at(0.0),
        Action::Actuator {
            actuator: Actuator::Select,
            fault: ActuatorFault::Jam,
        },
        None,
    );
    let hot = event(
        "hot",
        at(0.0),
        Action::Actuator {
            actuator: Actuator::Select,
            fault: ActuatorFault::Overheated {
                temperature_c: 155.0,
            },
        },
        Some(0.1),
    );
    let command = Actuation {
        voltage_v: [0.0, 4.0, 0.0],
        ..Actuation::default()
    };
    let stall = |events: &[EventSpec]| {
        let mut looped = looped_with(events);
        for _ in 0..100 {
            looped.advance(&command);
        }
        let a = looped.plant().state().actuators[1];
        (a.motor.current_a, a.terminal_voltage_v, looped)
    };
    let (cold_a, cold_v, _) = stall(std::slice::from_ref(&jam));
    let (hot_a, hot_v, mut looped) = stall(&[jam, hot]);
    let r25 = PlantParams::default_embedded().motor.select.resistance_ohm;
    let r_hot = r25 * (1.0 + ALPHA_COPPER_PER_K * 130.0);
    assert!(
        (hot_a / (hot_v / r_hot) - 1.0).abs() < 0.01,
        "{hot_a} A against V/R(155 degC) = {} A",
        hot_v / r_hot
    );
    assert!(
        (cold_a / (cold_v / r25) - 1.0).abs() < 0.01,
        "{cold_a} A cold"
    );
    let winding = looped.plant().state().actuators[1].winding_temperature_c;
    assert!((winding - 155.0).abs() < 0.1, "held: {winding}");
    // The magnets: at the no-load speed the back-EMF k(T) w balances the terminal voltage.
    let k25 = PlantParams::default_embedded()
        .motor
        .select
        .torque_constant_n_m_per_a;
    let k_hot = looped
        .plant()
        .motor_now(1)
        .expect("select")
        .torque_constant_n_m_per_a;
    assert!((k_hot / (k25 * (1.0 + BETA_FERRITE_PER_K * 130.0)) - 1.0).abs() < 1e-3);
    // After the window it cools by its own model, from 155 degC: slowly (minutes).
    for _ in 0..100 {
        looped.advance(&command);
    }
    let after = looped.plant().state().actuators[1].winding_temperature_c;
    assert!(after < 155.0 && after > 150.0, "{after}");
}
