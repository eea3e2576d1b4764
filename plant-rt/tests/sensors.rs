//! The sensor model from its configuration: the `[sensors]` table handed over for
//! `plant.toml` parses, validates and builds a model; missing, unknown and invalid keys are
//! named `sensors.<key>`; and `measure` allocates nothing per tick.
//!
//! This file is its own test binary with its own counting allocator (`hil_rt::alloc` is
//! not reachable here: hil-rt comes only with the `node` feature). The counter is per thread
//! so the harness's other threads do not count.

// Index loops walk the parallel per-actuator arrays together.
#![allow(clippy::needless_range_loop)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use amt_core::config::{ConfigError, parse_document};
use ipc_types::Sensors;
use plant_rt::{SensorModel, SensorParams};

/// The `[sensors]` table proposed for `config/plant.toml`, with the source of every value.
/// Once it lives there, read it from `plant_rt::DEFAULT_PLANT_TOML` instead.
const SENSORS_TOML: &str = r#"
# ---------------------------------------------------------------------------------------
# Sensors: what the TCU measures (plant-rt/src/sensors.rs). Arrays are [clutch, select,
# shift]. With the default mechanisms one encoder count is 0.94 um (clutch) / 1.01 um
# (select, shift) of travel, 10-500x finer than the paper's steady-state RMS errors
# (Table 4: 0.01-0.5 mm), so the sensors do not mask the controllers' accuracy.
[sensors]
# true: quantized, noisy sensors; false gives the exact plant state, bit for bit (the
# behaviour before the sensor model).
enabled = true
# Any value: seeds the one ChaCha8 noise stream (same seed, same inputs, same bits).
seed = 1
# false: the TCU samples its encoder counters and ADCs at the start of its period and the
# lock-step plant hands it this tick's state; true models a relay (e.g. a sensor ECU on CAN)
# that delivers the previous sample.
one_sample_delay = false
# 500-line incremental encoders on the motor shafts (catalogue size of motor-mounted
# encoders, e.g. Broadcom HEDS-5540 500 CPR, maxon MR 500 CPT), quadrature-decoded x4:
# 2000 counts/rev. Quantum k_mech * 2 pi / 2000 = 0.942 um (k_mech 3.0e-4 m/rad) and
# 1.005 um (3.2e-4 m/rad).
encoder_counts_per_rev = [2000, 2000, 2000]
# Motor speed = count difference over the last tick (M method): resolution
# 2 pi / (2000 * 1 ms) = 3.14 rad/s at the 1 kHz tick (1 % of the 314 rad/s no-load speed),
# half a tick of lag. A longer window is finer and slower.
encoder_speed_window_ticks = 1
# Shunt + INA240A1-class current-sense amplifier (gain 20 V/V, PWM-rejecting, automotive)
# into a 3.3 V ADC biased at mid-scale: full scale = 1.65 V / (R_shunt * 20):
# clutch 1 mOhm -> 82.5 A, select 10 mOhm -> 8.25 A, shift 4 mOhm -> 20.625 A: each
# above the motor's stall current V/R of plant.toml (66.7 A, 6.67 A, 16.7 A) by 24 %.
current_full_scale_a = [82.5, 8.25, 20.625]
# 12-bit SAR ADC of a TCU microcontroller: LSB = 2 FS / 4096 = 40.3 mA, 4.03 mA, 10.1 mA.
current_adc_bits = [12, 12, 12]
# Noise before the ADC so that the channel has 10 effective bits, the typical ENOB of a
# 12-bit MCU ADC (STM32L15x datasheet, ADC accuracy table: ENOB 10 bits typ., 9.2 min):
# total RMS = LSB * 2^(12-10) / sqrt 12 = 1.155 LSB, of which quantization is
# LSB / sqrt 12, so sigma = LSB * sqrt(16/12 - 1/12) = 1.118 LSB = 45.0 mA, 4.50 mA, 11.3 mA.
current_noise_a = [0.045, 0.0045, 0.0113]
# Shaft speeds at the resolution of their SAE J1939-71 signals: engine speed (EEC1,
# SPN 190), transmission input (ETC1, SPN 161) and output shaft speed (ETC1, SPN 191),
# 0.125 rpm/bit = 0.0130900 rad/s.
engine_speed_resolution_rad_s = 0.01308997
input_shaft_speed_resolution_rad_s = 0.01308997
output_shaft_speed_resolution_rad_s = 0.01308997
# Toothed-wheel period measurement: a 60-tooth wheel timed by a 1 MHz capture timer has a
# period error of 1 us / sqrt 6 = 0.41 us (two quantized edges); at 2000 rpm (209 rad/s, a
# typical shift speed) that is sigma = Z w^2 dT / (2 pi) = 0.17 rad/s. (Real jitter grows
# with w^2; the model keeps it constant.)
engine_speed_noise_rad_s = 0.17
input_shaft_speed_noise_rad_s = 0.17
output_shaft_speed_noise_rad_s = 0.17
# Wheel-based vehicle speed (J1939 CCVS, SPN 84): 1/256 km/h per bit = 0.00108507 m/s.
vehicle_speed_resolution_mps = 0.00108507
# ABS wheel speeds: 48-tooth wheel, 0.41 us period error -> 0.004 m/s per wheel and tooth
# at 20 m/s; the ABS ECU averages 4 wheels over ~5 teeth per 10 ms message: ~0.0005 m/s.
vehicle_speed_noise_mps = 0.0005
supply_full_scale_v = 40.0
supply_adc_bits = 12
"#;

/// `k_mech` of plant.toml: clutch, select, shift.
const RATIOS: [f64; 3] = [3.0e-4, 3.2e-4, 3.2e-4];

/// The part of plant.toml this test reads.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Document {
    sensors: SensorParams,
}

fn load(text: &str) -> Result<SensorParams, ConfigError> {
    let doc: Document = parse_document(text)?;
    doc.sensors.validate()?;
    Ok(doc.sensors)
}

#[test]
fn the_handed_over_table_parses_validates_and_builds_a_model() {
    let p = load(SENSORS_TOML).expect("the [sensors] table is valid");
    assert!(p.enabled && !p.one_sample_delay);
    let m = SensorModel::new(&p, RATIOS).expect("builds");
    assert!(!m.is_perfect());
    // The derivations in the comments: 1 um counts, 3.14 rad/s at 1 kHz, 40 mA LSB, and the
    // noise is 1.118 LSB (10 effective bits of 12).
    let q = m.position_quantum_m();
    assert!(
        (q[0] - 0.942e-6).abs() < 1e-9 && (q[2] - 1.005e-6).abs() < 1e-9,
        "{q:?}"
    );
    let w = m.motor_speed_resolution_rad_s(1e-3);
    // One count per 1 ms tick: 2 pi / 2000 / 1e-3 = pi rad/s.
    assert!((w[1] - std::f64::consts::PI).abs() < 1e-9, "{w:?}");
    let lsb = m.current_lsb_a();
    for a in 0..3 {
        let sigma_lsb = p.current_noise_a[a] / lsb[a];
        assert!((sigma_lsb - 1.118).abs() < 0.005, "{a}: {sigma_lsb}");
        let total_rms_lsb = (sigma_lsb * sigma_lsb + 1.0 / 12.0).sqrt();
        let enob = f64::from(p.current_adc_bits[a]) - (total_rms_lsb * 12f64.sqrt()).log2();
        assert!((enob - 10.0).abs() < 0.01, "{a}: ENOB {enob}");
    }
    // Full scales above the stall currents V/R of plant.toml (24 V; 0.36, 3.6, 1.44 ohm).
    for (fs, r) in p.current_full_scale_a.iter().zip([0.36, 3.6, 1.44]) {
        assert!(*fs > 24.0 / r, "{fs} A");
    }
}

#[test]
fn missing_unknown_and_invalid_keys_are_named() {
    let key = |text: &str| load(text).expect_err("rejected").key().to_owned();
    let missing = SENSORS_TOML.replace("seed = 1\n", "");
    assert_eq!(key(&missing), "sensors.seed");
    let unknown = SENSORS_TOML.replace("seed = 1\n", "seed = 1\nnoise_seed = 2\n");
    assert_eq!(key(&unknown), "sensors.noise_seed");
    let invalid = SENSORS_TOML.replace(
        "current_adc_bits = [12, 12, 12]",
        "current_adc_bits = [12, 40, 12]",
    );
    let err = load(&invalid).expect_err("40 bits");
    assert_eq!(
        err.to_string(),
        "sensors.current_adc_bits[1]: must be in [6, 24], got 40"
    );
    let negative = SENSORS_TOML.replace(
        "encoder_speed_window_ticks = 1",
        "encoder_speed_window_ticks = -1",
    );
    assert_eq!(key(&negative), "sensors.encoder_speed_window_ticks");
}

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

struct Counting;

// SAFETY: forwards to the system allocator; only adds a thread-local counter.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> u64 {
    ALLOCATIONS.with(|c| c.get())
}

#[test]
fn measure_allocates_nothing_per_tick() {
    let mut p = load(SENSORS_TOML).expect("valid");
    // Every code path: the delay, a full speed window, non-finite values, invalid steps.
    p.one_sample_delay = true;
    p.encoder_speed_window_ticks = 8;
    let mut model = SensorModel::new(&p, RATIOS).expect("builds");
    let mut truth = Sensors::default();
    // The counter counts: a Vec's buffer is one allocation.
    let probe = allocations();
    drop(std::hint::black_box(Vec::<u8>::with_capacity(16)));
    assert_eq!(allocations() - probe, 1);
    let before = allocations();
    let mut checksum = 0.0;
    for k in 0..20_000u32 {
        let t = f64::from(k) * 1e-3;
        truth.position_m = [5e-3 * t.sin(), 9e-3 * t.cos(), -8e-3 * t.sin()];
        truth.motor_current_a = [40.0 * t.sin(), 3.0 * t.cos(), 1e3 * t.sin()];
        truth.engine_speed_rad_s = if k % 997 == 0 { f64::NAN } else { 200.0 + t };
        let dt = if k % 1009 == 0 { f64::NAN } else { 1e-3 };
        let out = model.measure(&truth, dt);
        if out.position_m[0].is_finite() {
            checksum += out.position_m[0];
        }
        if k == 10_000 {
            model.reset();
        }
    }
    let used = allocations() - before;
    assert_eq!(used, 0, "measure allocated {used} times in 20000 ticks");
    assert!(checksum.is_finite());
}
