//! Writes a candump log of the bus as the bridges write theirs: a few ticks of every
//! message, E2E-protected, with known values. `.ci/run` reads it with python-can and
//! cantools (`can-bridge/interop/read_log.py`): the log format and the DBC check out with
//! other tools than ours.
//!
//! `cargo run -p can-bridge --example sample_log -- <out.log>`

use can_bridge::candump::CandumpWriter;
use can_bridge::codec::{
    ActuatorCmd, ActuatorCurrent, ActuatorStatus, BusCodec, Driveline, ShiftInfo, TcuAlive,
};
use can_bridge::e2e::E2eSender;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args()
        .nth(1)
        .ok_or("usage: sample_log <out.log>")?;
    let codec = BusCodec::embedded()?;
    let mut senders = codec
        .layouts()
        .into_iter()
        .map(|m| E2eSender::new(m.e2e_data_id, m.len).map(|s| (m.id, s)))
        .collect::<Result<Vec<(u32, E2eSender)>, _>>()?;
    let mut log = CandumpWriter::new(std::io::BufWriter::new(std::fs::File::create(&out)?));
    let start_ns = 1_797_000_000_000_000_000_u64;
    for tick in 0..10_u32 {
        let v = f64::from(tick);
        let frames = [
            codec.encode_status(&ActuatorStatus {
                tick,
                position_m: [0.001 * v, 0.0, -0.002],
                motor_speed_rad_s: [10.0 * v, 0.0, 0.0],
                engaged_gear: 1,
                ..ActuatorStatus::default()
            }),
            codec.encode_current(&ActuatorCurrent {
                tick,
                motor_current_a: [1.5, -0.5, 0.0],
                supply_voltage_v: 24.0,
            }),
            codec.encode_driveline(&Driveline {
                tick,
                engine_speed_rad_s: 200.0,
                vehicle_speed_mps: 5.0,
                accel_pedal: 0.25,
                ..Driveline::default()
            }),
            codec.encode_shift_info(&ShiftInfo {
                phase: 2,
                tick,
                reference_m: [0.01, 0.0, 0.0],
                compute_ns: 1234,
                engine_speed_request_rad_s: 180.0,
            }),
            codec.encode_command(&ActuatorCmd {
                enable: true,
                torque_cut: true,
                controller_kind: 1,
                target_gear: 2,
                tick,
                voltage_v: [0.5 * v, -12.0, 23.75],
            }),
            codec.encode_alive(&TcuAlive {
                controller_kind: 1,
                controller_pid: 4242,
            }),
        ];
        for (i, mut frame) in frames.into_iter().enumerate() {
            if let Some((_, s)) = senders.iter_mut().find(|(id, _)| *id == frame.id()) {
                s.protect(frame.data_mut())?;
            }
            let ts = start_ns + u64::from(tick) * 1_000_000 + i as u64 * 50_000;
            log.write(ts, "vcan0", &frame)?;
        }
    }
    log.flush()?;
    Ok(())
}
