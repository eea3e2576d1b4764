//! Benchmarks of the AMT-HIL controllers. Timing lives here, never in tests.
//!
//! The MPC benchmark (`mpc-bench`) times the QP backends of `ctrl_rt::mpc` on two
//! workloads: random feasible problems (random actuator states, shaft speeds and
//! references) and a closed-loop replay of a 1 -> 2 gear shift recorded on the MPC's own
//! control-oriented model (`ctrl_rt::mpc::sim::ModelPlant`, a stand-in until the detailed
//! plant is wired in). The unconstrained solve (Cholesky of the condensed Hessian) is the
//! floor.

use ctrl_rt::mpc::sim::{ShiftScript, upshift_plant};
use ctrl_rt::mpc::{ControlModel, FrozenClock, MpcConfig, MpcController};
use ctrl_rt::{ControlInput, Controller};
use ipc_types::Sensors;

/// One recorded controller input.
#[derive(Clone, Copy, Debug)]
pub struct RecordedInput {
    /// Measurements.
    pub sensors: Sensors,
    /// References, m.
    pub reference_m: [f64; 3],
    /// Target gear.
    pub target_gear: i32,
}

/// SplitMix64: a small, deterministic generator for reproducible workloads.
#[derive(Clone, Debug)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// Seeded generator.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[lo, hi)`.
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        let u = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        lo + (hi - lo) * u
    }

    /// Uniform index in `0..n`.
    pub fn index(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
}

/// Random controller inputs over the actuators' working ranges.
pub fn random_inputs(cfg: &MpcConfig, count: usize, seed: u64) -> Vec<RecordedInput> {
    let model = ControlModel::new(&cfg.model);
    let motors = cfg.model.motors();
    let sync_end = cfg.model.synchronizer.contact_end_m;
    let mut rng = SplitMix64::new(seed);
    (0..count)
        .map(|_| {
            let x_sh = rng.uniform(-9.8e-3, 9.8e-3);
            let engaged = if x_sh >= sync_end {
                1
            } else if x_sh <= -sync_end {
                2
            } else {
                0
            };
            let target = 1 + rng.index(5) as i32;
            let w_os = rng.uniform(0.0, 150.0);
            let w_ics = model.gear_ratio(target) * w_os + rng.uniform(-150.0, 150.0);
            let speeds: [f64; 3] =
                std::array::from_fn(|a| rng.uniform(-0.8, 0.8) * motors[a].speed_limit_rad_s);
            let sensors = Sensors {
                position_m: [rng.uniform(0.0, 10e-3), rng.uniform(0.0, 18e-3), x_sh],
                motor_speed_rad_s: speeds,
                engine_speed_rad_s: w_ics + rng.uniform(-100.0, 100.0),
                input_shaft_speed_rad_s: w_ics,
                output_shaft_speed_rad_s: w_os,
                vehicle_speed_mps: w_os / cfg.model.driveline.final_drive_ratio
                    * cfg.model.driveline.wheel_radius_m,
                engaged_gear: engaged,
                ..Sensors::default()
            };
            let reference_m = [
                [0.0, 10e-3][rng.index(2)],
                [0.0, 9e-3, 18e-3][rng.index(3)],
                [-9.8e-3, 0.0, 9.8e-3][rng.index(3)],
            ];
            RecordedInput {
                sensors,
                reference_m,
                target_gear: target,
            }
        })
        .collect()
}

/// Records the controller inputs of a closed-loop 1 -> 2 upshift on the stand-in plant,
/// plus `hold_steps` after the last phase. Returns the inputs and the phase end steps.
pub fn record_upshift(
    cfg: &MpcConfig,
    max_steps: usize,
    hold_steps: usize,
) -> anyhow::Result<(Vec<RecordedInput>, [Option<usize>; 5])> {
    let model = ControlModel::new(&cfg.model);
    let mut plant = upshift_plant(model, 5.0);
    let mut ctrl = MpcController::new(cfg, Box::new(FrozenClock))?;
    let mut script = ShiftScript::default();
    let mut out = Vec::with_capacity(max_steps);
    let mut done_at = None;
    for step in 0..max_steps {
        let sensors = plant.sensors();
        script.advance(&sensors, step);
        let (reference_m, target_gear) = match script.phase() {
            Some(p) => (p.reference_m, p.target_gear),
            None => {
                done_at.get_or_insert(step);
                let last = &ctrl_rt::mpc::sim::UPSHIFT_1_2[4];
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
        };
        let u = ctrl.update(&ControlInput {
            sensors: &input.sensors,
            reference_m,
            target_gear,
            dt_s: 1e-3,
        });
        out.push(input);
        plant.step(u, 1e-3);
    }
    Ok((out, script.ended_at))
}

/// In-place Cholesky solve of `H z = -f` (column-major `h`, overwritten): the
/// unconstrained MPC step, the floor of any constrained solve.
pub fn unconstrained_solve(h: &mut [f64], f: &[f64], z: &mut [f64]) -> bool {
    let n = f.len();
    for j in 0..n {
        let mut d = h[j * n + j];
        for p in 0..j {
            d -= h[p * n + j] * h[p * n + j];
        }
        if d <= 0.0 {
            return false;
        }
        let l = d.sqrt();
        h[j * n + j] = l;
        for i in (j + 1)..n {
            let mut v = h[j * n + i];
            for p in 0..j {
                v -= h[p * n + i] * h[p * n + j];
            }
            h[j * n + i] = v / l;
        }
    }
    for i in 0..n {
        let mut v = -f[i];
        for p in 0..i {
            v -= h[p * n + i] * z[p];
        }
        z[i] = v / h[i * n + i];
    }
    for i in (0..n).rev() {
        let mut v = z[i];
        for p in (i + 1)..n {
            v -= h[i * n + p] * z[p];
        }
        z[i] = v / h[i * n + i];
    }
    true
}
