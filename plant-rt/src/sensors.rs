//! What a transmission control unit (TCU) actually measures: the plant's true state seen
//! through realistic, seeded, deterministic sensors.
//!
//! [`crate::Plant::sensors`] reads the state exactly. A real TCU does not: it counts encoder
//! edges, converts a shunt voltage with an ADC, and receives shaft speeds with a finite
//! resolution. [`SensorModel::measure`] turns the true [`Sensors`] of a tick into what the
//! controller sees; like the plant it is pure (no I/O, no clock, no globals), allocates
//! nothing and never panics, and the same seed and inputs give the same bits.
//!
//! # The model, channel by channel
//!
//! - **Actuator positions: incremental encoders on the motor shafts.** A quadrature encoder
//!   with `L` lines gives `N = 4 L` counts per motor revolution. The mechanism is rigid
//!   (`dx/dt = k_mech w`, paper eq. 1c), so one count is `q = k_mech 2 pi / N` of travel
//!   (the *position quantum*, [`SensorModel::position_quantum_m`]). The counter is homed:
//!   count 0 starts at the true zero of `position_m`. It holds count `k` for every
//!   position in `[k q, (k+1) q)`, because a counter changes value only when an edge
//!   passes; so the reported position is `floor(x / q) q` (**floor**, not round: that is
//!   what a counter does, in both directions of travel). The error lies in `(-q, 0]`, its
//!   mean over a slow sweep is `-q/2` and its RMS about the truth `q / sqrt 3`. Encoders
//!   are digital: there is no additive noise.
//! - **Motor speeds: from the same counts** (the M method), never from the true speed:
//!   `w = (c_now - c_then) (2 pi / N) / (time between them)` over the last
//!   `encoder_speed_window_ticks` ticks (fewer just after start or [`SensorModel::reset`];
//!   `0` at the very first sample, which has no earlier count). Its resolution is
//!   `2 pi / (N W dt)` ([`SensorModel::motor_speed_resolution_rad_s`]), and it lags the
//!   true speed by about half the window.
//! - **Motor currents: shunt, current-sense amplifier, ADC.** Each channel measures
//!   `+- current_full_scale_a` with a `current_adc_bits`-bit converter whose mid code is 0 A:
//!   one LSB is `2 FS / 2^bits` ([`SensorModel::current_lsb_a`]). White Gaussian noise of
//!   `current_noise_a` (standard deviation, A; the amplifier's and the ADC's noise referred
//!   to the current) is added, the ADC saturates at its end codes (`-FS` and `FS - LSB`) and
//!   rounds to the nearest code (an ideal ADC's transitions sit at half an LSB). The error
//!   then has the standard deviation `sqrt(sigma^2 + LSB^2 / 12)` away from the end codes.
//! - **Shaft speeds (engine, input, output) and vehicle speed: toothed-wheel sensors.**
//!   The speed plus white Gaussian noise of `*_noise_*`, rounded to the nearest multiple
//!   of `*_resolution_*` (the resolution of the signal as the TCU represents it; 0 keeps
//!   the value unquantized). The sign passes through.
//! - **Pedals, engaged gear and fault flags** pass through unchanged.
//! - **Delay.** With `one_sample_delay` the controller gets the previous tick's whole
//!   sample (the very first call returns its own sample: there is no earlier one).
//!   The fault bits the runtime adds afterwards (`ipc_types::FAULT_*`) are not delayed.
//!
//! `enabled = false` bypasses all of the above, the delay included: `measure` returns the
//! truth bit for bit, exactly today's behaviour; [`SensorModel::perfect`] builds that model
//! without parameters.
//!
//! # Determinism
//!
//! One ChaCha8 stream, seeded by `seed`, feeds every noise sample. Each call of `measure`
//! on an enabled model draws exactly seven standard-normal samples in a fixed order
//! (currents clutch, select, shift; engine, input, output shaft; vehicle), whether their
//! noise is 0 or not and whatever the inputs, so a channel's noise depends only on the seed
//! and the tick number, never on another channel's settings. Call `measure` exactly once
//! per plant tick and reuse its result (a re-sent state must not be measured again).
//!
//! # Non-finite inputs and steps
//!
//! A non-finite true value never panics. NaN yields NaN in its channel (a broken plant must
//! not look healthy); an infinite current saturates at the ADC's end code like a real
//! converter; other infinite values stay infinite. A non-finite position spoils the speed
//! derived from it until it has left the speed window (one tick by default); every channel
//! recovers as soon as its input is finite again. A `dt_s` that is not finite and > 0
//! (the plant then does not step either, `crate::FAULT_INVALID_DT`) leaves the speed window
//! untouched and repeats the previous speeds; positions and currents are measured as usual.
//!
//! # Parameters: the `[sensors]` table of `plant.toml`
//!
//! Every key is required; arrays are `[clutch, select, shift]` like [`Sensors`].
//!
//! | Key | Type | Default | Description |
//! | --- | --- | --- | --- |
//! | `enabled` | bool | true | false: perfect sensors (the truth, bit for bit) |
//! | `seed` | u64 | 1 | seeds the noise stream |
//! | `one_sample_delay` | bool | false | the controller gets the previous sample |
//! | `encoder_counts_per_rev` | [u32; 3] | 2000 each | quadrature counts per motor revolution (4 x lines) |
//! | `encoder_speed_window_ticks` | u32 | 1 | ticks the count difference of a motor speed spans |
//! | `current_full_scale_a` | [f64; 3] | 82.5, 8.25, 20.625 | ADC range +- this, A |
//! | `current_adc_bits` | [u32; 3] | 12 each | ADC resolution, bits |
//! | `current_noise_a` | [f64; 3] | 1.118 LSB each | noise standard deviation before the ADC, A |
//! | `engine_speed_resolution_rad_s` | f64 | 0.0131 | quantum of the engine speed, rad/s (0: none) |
//! | `engine_speed_noise_rad_s` | f64 | 0.17 | noise standard deviation, rad/s |
//! | `input_shaft_speed_resolution_rad_s` | f64 | 0.0131 | same for the input shaft |
//! | `input_shaft_speed_noise_rad_s` | f64 | 0.17 | |
//! | `output_shaft_speed_resolution_rad_s` | f64 | 0.0131 | same for the output shaft |
//! | `output_shaft_speed_noise_rad_s` | f64 | 0.17 | |
//! | `vehicle_speed_resolution_mps` | f64 | 0.00109 | quantum of the vehicle speed, m/s (0: none) |
//! | `vehicle_speed_noise_mps` | f64 | 0.0005 | noise standard deviation, m/s |
//! | `supply_full_scale_v` | f64 | 40 | supply voltage ADC range 0 ..= this, V |
//! | `supply_adc_bits` | u32 | 12 | its resolution, bits (no noise: it is below one LSB) |
//!
//! The file carries the source of each default: 500-line encoders, INA240-class
//! amplifiers on 1/10/4 mOhm shunts into a 12-bit ADC of 10 effective bits, the SAE J1939
//! signal resolutions (0.125 rpm, 1/256 km/h).
//!
//! # What the paper's accuracies mean here
//!
//! The paper's Table 4 reports steady-state RMS position errors of 0.01 to 0.5 mm. With the
//! default encoders one count is 0.94 um of clutch travel and 1.01 um of select and shift
//! travel, so those errors span 10 to 530 counts:
//! the encoder's own RMS error (`q / sqrt 3`, about 0.55-0.58 um, or `q / sqrt 12`, about
//! 0.27-0.29 um, around its `-q/2` bias) is 17 times below the best figure (select at 1 kHz)
//! and some 900 times below the worst. The paper's errors are therefore the controllers'
//! (model mismatch, rate), not the sensors'; a controller here that settles within a few
//! um is limited by the encoder, and one with integral action may hunt between two counts
//! (a limit cycle of about 1 um). The speed quantum is coarser: at a 1 kHz tick one count
//! per tick is 3.14 rad/s of motor speed (about 1 mm/s of travel, 1 % of the no-load
//! speed), which a derivative term or the MPC's speed state sees as noise of about
//! 0.9 rad/s RMS (`resolution / sqrt 12`); `encoder_speed_window_ticks` trades it against
//! lag.

use amt_core::config::{ConfigError, in_range, positive, whole_in_range};
use ipc_types::{ACTUATOR_NAMES, ACTUATORS, Sensors};
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use serde::Deserialize;

/// Longest speed window, ticks: bounds the fixed history the model keeps (no allocation),
/// 32 ms at a 1 kHz tick, far beyond any useful lag.
pub const MAX_SPEED_WINDOW_TICKS: u32 = 32;

/// Parameters of the sensor model: the `[sensors]` table of `plant.toml` (see the
/// [module documentation](self) for the model and the key table). Arrays are
/// `[clutch, select, shift]`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorParams {
    /// `false`: perfect sensors, the truth bit for bit (no quantization, noise or delay).
    pub enabled: bool,
    /// Seed of the noise stream.
    pub seed: u64,
    /// The controller gets the previous tick's sample.
    pub one_sample_delay: bool,
    /// Quadrature counts per motor revolution (4 x encoder lines).
    pub encoder_counts_per_rev: [u32; ACTUATORS],
    /// Ticks the count difference of a motor speed spans (1 = the last tick).
    pub encoder_speed_window_ticks: u32,
    /// Motor-current ADC range: `-this ..= +this`, A.
    pub current_full_scale_a: [f64; ACTUATORS],
    /// Motor-current ADC resolution, bits.
    pub current_adc_bits: [u32; ACTUATORS],
    /// Standard deviation of the white noise on the current before the ADC, A.
    pub current_noise_a: [f64; ACTUATORS],
    /// Quantum of the engine (clutch input side) speed, rad/s; 0 = not quantized.
    pub engine_speed_resolution_rad_s: f64,
    /// Standard deviation of the noise on the engine speed, rad/s.
    pub engine_speed_noise_rad_s: f64,
    /// Quantum of the input shaft (countershaft) speed, rad/s; 0 = not quantized.
    pub input_shaft_speed_resolution_rad_s: f64,
    /// Standard deviation of the noise on the input shaft speed, rad/s.
    pub input_shaft_speed_noise_rad_s: f64,
    /// Quantum of the output shaft speed, rad/s; 0 = not quantized.
    pub output_shaft_speed_resolution_rad_s: f64,
    /// Standard deviation of the noise on the output shaft speed, rad/s.
    pub output_shaft_speed_noise_rad_s: f64,
    /// Quantum of the vehicle speed, m/s; 0 = not quantized.
    pub vehicle_speed_resolution_mps: f64,
    /// Standard deviation of the noise on the vehicle speed, m/s.
    pub vehicle_speed_noise_mps: f64,
    /// Supply voltage ADC range: `0 ..= this`, V (a divider into the TCU's ADC).
    pub supply_full_scale_v: f64,
    /// Supply voltage ADC resolution, bits.
    pub supply_adc_bits: u32,
}

/// The accepted range of every sensor parameter, inclusive `(min, max)`, checked by
/// [`SensorParams::validate`]: what real parts span, with margin, and finite so that no
/// accepted value can overflow the model's arithmetic.
pub mod range {
    /// Quadrature counts per revolution: 4 (one line) to 2^24 (interpolated sin/cos
    /// encoders).
    pub const ENCODER_COUNTS_PER_REV: (u32, u32) = (4, 1 << 24);
    /// Speed window, ticks: 1 to [`super::MAX_SPEED_WINDOW_TICKS`].
    pub const SPEED_WINDOW_TICKS: (u32, u32) = (1, super::MAX_SPEED_WINDOW_TICKS);
    /// Current ADC range, A: 0.1 A (a tiny motor) to 2 kA (a traction inverter).
    pub const CURRENT_FULL_SCALE_A: (f64, f64) = (0.1, 2000.0);
    /// Current ADC resolution, bits: 6 to 24 (sigma-delta converters).
    pub const CURRENT_ADC_BITS: (u32, u32) = (6, 24);
    /// Current noise, A: 0 to 100 (and at most the full scale, checked separately).
    pub const CURRENT_NOISE_A: (f64, f64) = (0.0, 100.0);
    /// Shaft speed quantum, rad/s: 0 (none) to 10 (about 95 rpm, a very coarse signal).
    pub const SHAFT_SPEED_RESOLUTION_RAD_S: (f64, f64) = (0.0, 10.0);
    /// Shaft speed noise, rad/s: 0 to 50.
    pub const SHAFT_SPEED_NOISE_RAD_S: (f64, f64) = (0.0, 50.0);
    /// Vehicle speed quantum, m/s: 0 (none) to 1.
    pub const VEHICLE_SPEED_RESOLUTION_MPS: (f64, f64) = (0.0, 1.0);
    /// Vehicle speed noise, m/s: 0 to 5.
    pub const VEHICLE_SPEED_NOISE_MPS: (f64, f64) = (0.0, 5.0);
    /// Supply ADC range, V: 5 (a 3.3 V logic rail's divider) to 1000 (an HV bus).
    pub const SUPPLY_FULL_SCALE_V: (f64, f64) = (5.0, 1000.0);
    /// Supply ADC resolution, bits: 6 to 24.
    pub const SUPPLY_ADC_BITS: (u32, u32) = (6, 24);
}

/// The table of the sensor parameters in `plant.toml`: the prefix of every key their
/// errors name.
const TABLE: &str = "sensors";

impl SensorParams {
    /// Checks every value against its [`range`]; the error names the dotted key
    /// (`sensors.current_adc_bits[1]: must be in [6, 24], got 40`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        for a in 0..ACTUATORS {
            self.validate_actuator_channels(a)?;
        }
        whole_in_range(
            &format!("{TABLE}.encoder_speed_window_ticks"),
            self.encoder_speed_window_ticks,
            range::SPEED_WINDOW_TICKS,
        )?;
        in_range(
            &format!("{TABLE}.supply_full_scale_v"),
            self.supply_full_scale_v,
            range::SUPPLY_FULL_SCALE_V,
        )?;
        whole_in_range(
            &format!("{TABLE}.supply_adc_bits"),
            self.supply_adc_bits,
            range::SUPPLY_ADC_BITS,
        )?;
        self.validate_speed_channels()
    }

    /// The encoder and current ADC of actuator `a`, named by their array element
    /// (`sensors.current_adc_bits[1]`).
    fn validate_actuator_channels(&self, a: usize) -> Result<(), ConfigError> {
        use range as r;
        let key = |leaf: &str| format!("{TABLE}.{leaf}[{a}]");
        whole_in_range(
            &key("encoder_counts_per_rev"),
            self.encoder_counts_per_rev[a],
            r::ENCODER_COUNTS_PER_REV,
        )?;
        in_range(
            &key("current_full_scale_a"),
            self.current_full_scale_a[a],
            r::CURRENT_FULL_SCALE_A,
        )?;
        whole_in_range(
            &key("current_adc_bits"),
            self.current_adc_bits[a],
            r::CURRENT_ADC_BITS,
        )?;
        in_range(
            &key("current_noise_a"),
            self.current_noise_a[a],
            r::CURRENT_NOISE_A,
        )?;
        // Noise beyond the range would make the channel mostly saturated codes.
        if self.current_noise_a[a] > self.current_full_scale_a[a] {
            return Err(ConfigError::invalid(
                key("current_noise_a"),
                format!("must be <= {}", key("current_full_scale_a")),
            ));
        }
        Ok(())
    }

    /// Resolution and noise of the shaft and vehicle speed signals.
    fn validate_speed_channels(&self) -> Result<(), ConfigError> {
        use range as r;
        for (leaf, v, range) in [
            (
                "engine_speed_resolution_rad_s",
                self.engine_speed_resolution_rad_s,
                r::SHAFT_SPEED_RESOLUTION_RAD_S,
            ),
            (
                "engine_speed_noise_rad_s",
                self.engine_speed_noise_rad_s,
                r::SHAFT_SPEED_NOISE_RAD_S,
            ),
            (
                "input_shaft_speed_resolution_rad_s",
                self.input_shaft_speed_resolution_rad_s,
                r::SHAFT_SPEED_RESOLUTION_RAD_S,
            ),
            (
                "input_shaft_speed_noise_rad_s",
                self.input_shaft_speed_noise_rad_s,
                r::SHAFT_SPEED_NOISE_RAD_S,
            ),
            (
                "output_shaft_speed_resolution_rad_s",
                self.output_shaft_speed_resolution_rad_s,
                r::SHAFT_SPEED_RESOLUTION_RAD_S,
            ),
            (
                "output_shaft_speed_noise_rad_s",
                self.output_shaft_speed_noise_rad_s,
                r::SHAFT_SPEED_NOISE_RAD_S,
            ),
            (
                "vehicle_speed_resolution_mps",
                self.vehicle_speed_resolution_mps,
                r::VEHICLE_SPEED_RESOLUTION_MPS,
            ),
            (
                "vehicle_speed_noise_mps",
                self.vehicle_speed_noise_mps,
                r::VEHICLE_SPEED_NOISE_MPS,
            ),
        ] {
            in_range(&format!("{TABLE}.{leaf}"), v, range)?;
        }
        Ok(())
    }
}

/// Samples kept for the speed window: the newest plus one per tick of the longest window.
const HISTORY_LEN: usize = MAX_SPEED_WINDOW_TICKS as usize + 1;

/// Noise samples drawn per `measure`: three currents, three shafts, the vehicle.
const NOISE_CHANNELS: usize = ACTUATORS + 4;

/// The last encoder counts, a fixed ring (no allocation), for the speed difference.
#[derive(Clone, Debug)]
struct CountHistory {
    /// Counts per actuator, whole numbers held as `f64` (exact far beyond any travel; NaN
    /// for a non-finite position, which then spoils the speeds that span it).
    counts: [[f64; ACTUATORS]; HISTORY_LEN],
    /// Time from the previous sample to this one, s.
    interval_s: [f64; HISTORY_LEN],
    /// Slot of the newest sample.
    newest: usize,
    /// Samples held, `0..=HISTORY_LEN`.
    len: usize,
}

impl CountHistory {
    const EMPTY: Self = Self {
        counts: [[0.0; ACTUATORS]; HISTORY_LEN],
        interval_s: [0.0; HISTORY_LEN],
        newest: 0,
        len: 0,
    };

    fn push(&mut self, counts: [f64; ACTUATORS], interval_s: f64) {
        self.newest = (self.newest + 1) % HISTORY_LEN;
        self.counts[self.newest] = counts;
        self.interval_s[self.newest] = interval_s;
        self.len = (self.len + 1).min(HISTORY_LEN);
    }

    /// Speed over up to `window` of the newest intervals, rad/s; `None` before there are
    /// two samples.
    fn speed(&self, window: usize, rad_per_count: [f64; ACTUATORS]) -> Option<[f64; ACTUATORS]> {
        let intervals = self.len.saturating_sub(1).min(window);
        if intervals == 0 {
            return None;
        }
        // Summed afresh each tick in a fixed order: no running sum that could drift.
        let mut span_s = 0.0;
        let mut oldest = self.newest;
        for _ in 0..intervals {
            span_s += self.interval_s[oldest];
            oldest = (oldest + HISTORY_LEN - 1) % HISTORY_LEN;
        }
        let (now, then) = (self.counts[self.newest], self.counts[oldest]);
        Some(std::array::from_fn(|a| {
            (now[a] - then[a]) * rad_per_count[a] / span_s
        }))
    }
}

/// Quantizer of a speed signal: noise, then rounding to the resolution.
#[derive(Clone, Copy, Debug)]
struct SpeedChannel {
    resolution: f64,
    noise: f64,
}

impl SpeedChannel {
    fn measure(self, truth: f64, standard_normal: f64) -> f64 {
        round_to(truth + self.noise * standard_normal, self.resolution)
    }
}

/// `x` rounded to the nearest multiple of `step`; `step == 0` leaves it as is.
fn round_to(x: f64, step: f64) -> f64 {
    if step > 0.0 {
        (x / step).round() * step
    } else {
        x
    }
}

/// Everything an enabled model needs, derived once from the parameters.
#[derive(Clone, Debug)]
struct Imperfect {
    seed: u64,
    one_sample_delay: bool,
    /// Travel per encoder count, m.
    position_quantum_m: [f64; ACTUATORS],
    /// Motor angle per encoder count, rad.
    rad_per_count: [f64; ACTUATORS],
    speed_window_ticks: usize,
    current_lsb_a: [f64; ACTUATORS],
    /// ADC end codes (most negative, most positive), in LSB from the 0 A code.
    current_code_range: [(f64, f64); ACTUATORS],
    current_noise_a: [f64; ACTUATORS],
    engine: SpeedChannel,
    input_shaft: SpeedChannel,
    output_shaft: SpeedChannel,
    vehicle: SpeedChannel,
    /// Supply ADC: one LSB, V, and the top code.
    supply_lsb_v: f64,
    supply_top_code: f64,
    // State, restored by `reset`.
    rng: ChaCha8Rng,
    history: CountHistory,
    /// Speeds of the last valid tick, repeated while `dt_s` is invalid.
    last_speed_rad_s: [f64; ACTUATORS],
    /// The sample handed out next when delayed.
    previous: Option<Sensors>,
}

impl Imperfect {
    fn reset(&mut self) {
        self.rng = ChaCha8Rng::seed_from_u64(self.seed);
        self.history = CountHistory::EMPTY;
        self.last_speed_rad_s = [0.0; ACTUATORS];
        self.previous = None;
    }

    fn sample(&mut self, truth: &Sensors, dt_s: f64) -> Sensors {
        // Always the same number of draws per tick: each channel's noise then depends only
        // on the seed and the tick, not on the other channels' settings or inputs.
        let z: [f64; NOISE_CHANNELS] =
            std::array::from_fn(|_| StandardNormal.sample(&mut self.rng));

        let counts: [f64; ACTUATORS] =
            std::array::from_fn(|a| (truth.position_m[a] / self.position_quantum_m[a]).floor());
        let dt_valid = dt_s.is_finite() && dt_s > 0.0;
        if dt_valid || self.history.len == 0 {
            // The first sample's interval is never used (no earlier count to difference).
            self.history.push(counts, dt_s);
            self.last_speed_rad_s = self
                .history
                .speed(self.speed_window_ticks, self.rad_per_count)
                .unwrap_or([0.0; ACTUATORS]);
        }

        let current = std::array::from_fn(|a| {
            let lsb = self.current_lsb_a[a];
            let (lowest, highest) = self.current_code_range[a];
            let analog = truth.motor_current_a[a] + self.current_noise_a[a] * z[a];
            // `clamp` passes NaN through and saturates infinities, like the converter.
            (analog / lsb).round().clamp(lowest, highest) * lsb
        });

        Sensors {
            position_m: std::array::from_fn(|a| counts[a] * self.position_quantum_m[a]),
            motor_speed_rad_s: self.last_speed_rad_s,
            motor_current_a: current,
            engine_speed_rad_s: self.engine.measure(truth.engine_speed_rad_s, z[ACTUATORS]),
            input_shaft_speed_rad_s: self
                .input_shaft
                .measure(truth.input_shaft_speed_rad_s, z[ACTUATORS + 1]),
            output_shaft_speed_rad_s: self
                .output_shaft
                .measure(truth.output_shaft_speed_rad_s, z[ACTUATORS + 2]),
            vehicle_speed_mps: self
                .vehicle
                .measure(truth.vehicle_speed_mps, z[ACTUATORS + 3]),
            accel_pedal: truth.accel_pedal,
            brake_pedal: truth.brake_pedal,
            engaged_gear: truth.engaged_gear,
            fault_flags: truth.fault_flags,
            // Rounded to the nearest code, saturating at the ends (NaN passes through).
            supply_voltage_v: (truth.supply_voltage_v / self.supply_lsb_v)
                .round()
                .clamp(0.0, self.supply_top_code)
                * self.supply_lsb_v,
        }
    }
}

/// The plant's sensors: turns the true [`Sensors`] of each tick into what the controller
/// sees (see the [module documentation](self)). Built once at start-up; [`Self::measure`]
/// neither allocates nor panics.
#[derive(Clone, Debug)]
pub struct SensorModel {
    /// `None`: perfect sensors.
    imperfect: Option<Imperfect>,
}

impl SensorModel {
    /// The model of `params` for mechanisms of `mechanism_ratios_m_per_rad` (`k_mech` of
    /// `[clutch, select, shift]`, m of travel per rad of motor rotation, as in
    /// `mechanism.*.ratio_m_per_rad`). Validates both; a ratio that is not finite and > 0
    /// is named by its `plant.toml` key (`mechanism.select.ratio_m_per_rad`).
    pub fn new(
        params: &SensorParams,
        mechanism_ratios_m_per_rad: [f64; ACTUATORS],
    ) -> Result<Self, ConfigError> {
        params.validate()?;
        for (name, ratio) in ACTUATOR_NAMES.iter().zip(mechanism_ratios_m_per_rad) {
            positive(&format!("mechanism.{name}.ratio_m_per_rad"), ratio)?;
        }
        if !params.enabled {
            return Ok(Self::perfect());
        }
        let rad_per_count = params
            .encoder_counts_per_rev
            .map(|n| std::f64::consts::TAU / f64::from(n));
        let speed = |resolution, noise| SpeedChannel { resolution, noise };
        let imperfect = Imperfect {
            seed: params.seed,
            one_sample_delay: params.one_sample_delay,
            position_quantum_m: std::array::from_fn(|a| {
                mechanism_ratios_m_per_rad[a] * rad_per_count[a]
            }),
            rad_per_count,
            // Validated to 1..=MAX_SPEED_WINDOW_TICKS: the cast is lossless.
            speed_window_ticks: params.encoder_speed_window_ticks as usize,
            current_lsb_a: std::array::from_fn(|a| {
                2.0 * params.current_full_scale_a[a] / f64::from(params.current_adc_bits[a]).exp2()
            }),
            current_code_range: params.current_adc_bits.map(|bits| {
                let half = f64::from(bits - 1).exp2();
                (-half, half - 1.0)
            }),
            current_noise_a: params.current_noise_a,
            engine: speed(
                params.engine_speed_resolution_rad_s,
                params.engine_speed_noise_rad_s,
            ),
            input_shaft: speed(
                params.input_shaft_speed_resolution_rad_s,
                params.input_shaft_speed_noise_rad_s,
            ),
            output_shaft: speed(
                params.output_shaft_speed_resolution_rad_s,
                params.output_shaft_speed_noise_rad_s,
            ),
            vehicle: speed(
                params.vehicle_speed_resolution_mps,
                params.vehicle_speed_noise_mps,
            ),
            supply_lsb_v: params.supply_full_scale_v / f64::from(params.supply_adc_bits).exp2(),
            supply_top_code: f64::from(params.supply_adc_bits).exp2() - 1.0,
            rng: ChaCha8Rng::seed_from_u64(params.seed),
            history: CountHistory::EMPTY,
            last_speed_rad_s: [0.0; ACTUATORS],
            previous: None,
        };
        Ok(Self {
            imperfect: Some(imperfect),
        })
    }

    /// Perfect sensors: [`Self::measure`] returns the truth bit for bit (what
    /// `enabled = false` builds).
    pub fn perfect() -> Self {
        Self { imperfect: None }
    }

    /// Exchanges the measurement state (noise stream, encoder history, the delayed sample)
    /// with `other`, leaving each model's settings: a model retuned mid-run carries on
    /// where the other one was, instead of restarting its noise. Nothing is exchanged
    /// when either model is perfect (it has no state).
    pub fn swap_state(&mut self, other: &mut SensorModel) {
        if let (Some(a), Some(b)) = (self.imperfect.as_mut(), other.imperfect.as_mut()) {
            std::mem::swap(&mut a.rng, &mut b.rng);
            std::mem::swap(&mut a.history, &mut b.history);
            std::mem::swap(&mut a.last_speed_rad_s, &mut b.last_speed_rad_s);
            std::mem::swap(&mut a.previous, &mut b.previous);
        }
    }

    /// Whether this model returns the truth unchanged.
    pub fn is_perfect(&self) -> bool {
        self.imperfect.is_none()
    }

    /// What the controller sees after a plant tick of `dt_s` seconds that ended in `truth`.
    /// Call it exactly once per tick, after the plant step: it advances the noise stream,
    /// the speed window and the delay. Allocation-free and panic-free for any input (see
    /// the module documentation for non-finite values).
    pub fn measure(&mut self, truth: &Sensors, dt_s: f64) -> Sensors {
        let Some(model) = &mut self.imperfect else {
            return *truth;
        };
        let sample = model.sample(truth, dt_s);
        if model.one_sample_delay {
            model.previous.replace(sample).unwrap_or(sample)
        } else {
            sample
        }
    }

    /// Back to the state just after construction: the noise stream restarts from the seed
    /// and the speed window and the delayed sample are emptied, so a replay from here gives
    /// the same bits as the first run.
    pub fn reset(&mut self) {
        if let Some(model) = &mut self.imperfect {
            model.reset();
        }
    }

    /// Travel per encoder count `[clutch, select, shift]`, m (0 for perfect sensors).
    pub fn position_quantum_m(&self) -> [f64; ACTUATORS] {
        self.imperfect
            .as_ref()
            .map_or([0.0; ACTUATORS], |m| m.position_quantum_m)
    }

    /// Motor-speed resolution with a tick of `dt_s`: one count over the speed window,
    /// `2 pi / (counts_per_rev window dt_s)`, rad/s (0 for perfect sensors).
    pub fn motor_speed_resolution_rad_s(&self, dt_s: f64) -> [f64; ACTUATORS] {
        self.imperfect.as_ref().map_or([0.0; ACTUATORS], |m| {
            let window = m.speed_window_ticks as f64;
            m.rad_per_count.map(|rad| rad / (window * dt_s))
        })
    }

    /// One LSB of the current ADCs `[clutch, select, shift]`, A (0 for perfect sensors).
    pub fn current_lsb_a(&self) -> [f64; ACTUATORS] {
        self.imperfect
            .as_ref()
            .map_or([0.0; ACTUATORS], |m| m.current_lsb_a)
    }
}

#[cfg(test)]
// Index loops walk the parallel per-actuator arrays (truth, output, errors) together.
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;
    use ipc_types::{CLUTCH, SELECT, SHIFT};

    /// `k_mech` of plant.toml: clutch 3.0e-4, select and shift 3.2e-4 m/rad.
    const RATIOS: [f64; ACTUATORS] = [3.0e-4, 3.2e-4, 3.2e-4];
    const DT: f64 = 1e-3;

    /// The defaults handed over for plant.toml's `[sensors]` table.
    fn defaults() -> SensorParams {
        SensorParams {
            enabled: true,
            seed: 1,
            one_sample_delay: false,
            encoder_counts_per_rev: [2000; ACTUATORS],
            encoder_speed_window_ticks: 1,
            current_full_scale_a: [82.5, 8.25, 20.625],
            current_adc_bits: [12; ACTUATORS],
            current_noise_a: [0.045, 0.0045, 0.0113],
            engine_speed_resolution_rad_s: 0.013_089_97,
            engine_speed_noise_rad_s: 0.17,
            input_shaft_speed_resolution_rad_s: 0.013_089_97,
            input_shaft_speed_noise_rad_s: 0.17,
            output_shaft_speed_resolution_rad_s: 0.013_089_97,
            output_shaft_speed_noise_rad_s: 0.17,
            vehicle_speed_resolution_mps: 0.001_085_07,
            vehicle_speed_noise_mps: 0.0005,
            supply_full_scale_v: 40.0,
            supply_adc_bits: 12,
        }
    }

    /// Without any noise: quantization alone.
    fn noiseless() -> SensorParams {
        SensorParams {
            current_noise_a: [0.0; ACTUATORS],
            engine_speed_noise_rad_s: 0.0,
            input_shaft_speed_noise_rad_s: 0.0,
            output_shaft_speed_noise_rad_s: 0.0,
            vehicle_speed_noise_mps: 0.0,
            ..defaults()
        }
    }

    fn model(p: &SensorParams) -> SensorModel {
        SensorModel::new(p, RATIOS).expect("valid parameters")
    }

    /// A plausible mid-shift state, varied with `t` so that every channel moves.
    fn truth(t: f64) -> Sensors {
        Sensors {
            position_m: [
                5e-3 + 4e-3 * (3.1 * t).sin(),
                9e-3 * t.cos(),
                -8e-3 * (2.3 * t).sin(),
            ],
            motor_speed_rad_s: [100.0, -40.0, 250.0],
            motor_current_a: [
                15.7 + 30.0 * (7.0 * t).sin(),
                -3.3 * t.cos(),
                9.0 * (5.0 * t).sin(),
            ],
            engine_speed_rad_s: 200.0 + 50.0 * t.sin(),
            input_shaft_speed_rad_s: 180.0 + 40.0 * t.cos(),
            output_shaft_speed_rad_s: 90.0 + 10.0 * t,
            vehicle_speed_mps: 12.0 + t,
            accel_pedal: 0.3,
            brake_pedal: 0.0,
            engaged_gear: 2,
            fault_flags: 0b101,
            supply_voltage_v: 24.0 - 0.5 * t.sin(),
        }
    }

    fn bits(s: &Sensors) -> Vec<u64> {
        let mut v: Vec<u64> = s
            .position_m
            .iter()
            .chain(&s.motor_speed_rad_s)
            .chain(&s.motor_current_a)
            .chain(&[
                s.engine_speed_rad_s,
                s.input_shaft_speed_rad_s,
                s.output_shaft_speed_rad_s,
                s.vehicle_speed_mps,
                s.accel_pedal,
                s.brake_pedal,
                s.supply_voltage_v,
            ])
            .map(|x| x.to_bits())
            .collect();
        v.push(u64::from(s.engaged_gear as u32));
        v.push(u64::from(s.fault_flags));
        v
    }

    fn run(model: &mut SensorModel, ticks: usize) -> Vec<Sensors> {
        (0..ticks)
            .map(|k| model.measure(&truth(k as f64 * DT), DT))
            .collect()
    }

    fn mean_and_std(errors: &[f64]) -> (f64, f64) {
        let n = errors.len() as f64;
        let mean = errors.iter().sum::<f64>() / n;
        let var = errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / (n - 1.0);
        (mean, var.sqrt())
    }

    #[test]
    fn perfect_sensors_return_the_truth_bit_for_bit() {
        let odd = [
            f64::from_bits(0x7ff8_0000_dead_beef), // a NaN with a payload
            -0.0,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MIN_POSITIVE / 3.0, // subnormal
            1.234_567_890_123_456_7e300,
        ];
        let disabled = SensorParams {
            enabled: false,
            one_sample_delay: true, // ignored: disabled means today's values, undelayed
            ..defaults()
        };
        for mut m in [SensorModel::perfect(), model(&disabled)] {
            assert!(m.is_perfect());
            for k in 0..200 {
                let mut t = truth(k as f64 * 0.37);
                let x = odd[k % odd.len()];
                t.position_m[k % 3] = x;
                t.motor_current_a[(k + 1) % 3] = x;
                t.engine_speed_rad_s = x;
                t.fault_flags = k as u32;
                assert_eq!(bits(&m.measure(&t, DT)), bits(&t), "tick {k}");
            }
        }
    }

    #[test]
    fn the_supply_reads_to_the_nearest_adc_code_and_saturates_at_the_ends() {
        let mut m = model(&defaults());
        let lsb = 40.0 / 4096.0;
        for volts in [24.0, 23.4567, 16.0, 9.0, 0.004] {
            let t = Sensors {
                supply_voltage_v: volts,
                ..truth(0.0)
            };
            let read = m.measure(&t, DT).supply_voltage_v;
            assert!((read - volts).abs() <= 0.5 * lsb + 1e-12, "{volts}: {read}");
            assert_eq!((read / lsb).round() * lsb, read, "a whole code");
        }
        for (volts, read) in [(55.0, 4095.0 * lsb), (-3.0, 0.0)] {
            let t = Sensors {
                supply_voltage_v: volts,
                ..truth(0.0)
            };
            assert_eq!(m.measure(&t, DT).supply_voltage_v, read, "{volts}");
        }
    }

    #[test]
    fn position_is_the_count_below_the_truth_and_a_slow_ramp_is_biased_by_half_a_count() {
        let mut m = model(&noiseless());
        let q = m.position_quantum_m();
        // 1 um of encoder count: 3.0e-4 * 2 pi / 2000 and 3.2e-4 * 2 pi / 2000.
        assert!((q[CLUTCH] - 9.424_778e-7).abs() < 1e-12, "{q:?}");
        assert!((q[SELECT] - 1.005_310e-6).abs() < 1e-12, "{q:?}");
        // A slow sweep over each actuator's travel, its step incommensurate with the count.
        let travel = [(0.0, 12e-3), (-2.5e-3, 20.5e-3), (-10.4e-3, 10.4e-3)];
        let n = 100_000;
        let mut errors = [const { Vec::new() }; ACTUATORS];
        for k in 0..n {
            let f = k as f64 / n as f64;
            let mut t = truth(0.0);
            t.position_m = std::array::from_fn(|a| travel[a].0 + f * (travel[a].1 - travel[a].0));
            let out = m.measure(&t, DT);
            for a in 0..ACTUATORS {
                let e = out.position_m[a] - t.position_m[a];
                let slack = 1e-9 * q[a];
                assert!(e <= slack && e > -q[a] - slack, "actuator {a}: error {e}");
                let counts = out.position_m[a] / q[a];
                assert!((counts - counts.round()).abs() < 1e-6, "not a whole count");
                errors[a].push(e);
            }
        }
        for a in 0..ACTUATORS {
            let (mean, std) = mean_and_std(&errors[a]);
            assert!(
                (mean + q[a] / 2.0).abs() < 0.01 * q[a],
                "mean {mean}, q {}",
                q[a]
            );
            // Uniform over a count: q / sqrt 12 about the mean.
            let expected = q[a] / 12f64.sqrt();
            assert!(
                (std / expected - 1.0).abs() < 0.02,
                "std {std} vs {expected}"
            );
        }
    }

    #[test]
    fn motor_speed_from_counts_is_within_one_count_per_window_of_a_constant_speed() {
        let speeds = [157.3, -50.7, 300.1];
        for window in [1, 4] {
            let p = SensorParams {
                encoder_speed_window_ticks: window,
                ..noiseless()
            };
            let mut m = model(&p);
            let resolution = m.motor_speed_resolution_rad_s(DT);
            assert!(
                (resolution[0] - std::f64::consts::TAU / (2000.0 * window as f64 * DT)).abs()
                    < 1e-12
            );
            let x0 = [1e-3, 4e-3, -7e-3];
            let ticks = 5000;
            let mut sum = [0.0; ACTUATORS];
            for k in 0..ticks {
                let t_s = k as f64 * DT;
                let mut t = truth(0.0);
                t.position_m = std::array::from_fn(|a| x0[a] + RATIOS[a] * speeds[a] * t_s);
                t.motor_speed_rad_s = [f64::NAN; ACTUATORS]; // not used: the speed is the counts'
                let out = m.measure(&t, DT);
                if k == 0 {
                    assert_eq!(out.motor_speed_rad_s, [0.0; ACTUATORS], "no earlier count");
                    continue;
                }
                for a in 0..ACTUATORS {
                    // Fewer intervals than the window just after start: a coarser resolution.
                    let intervals = (k as f64).min(window as f64);
                    let bound = resolution[a] * window as f64 / intervals * (1.0 + 1e-9);
                    let e = out.motor_speed_rad_s[a] - speeds[a];
                    assert!(
                        e.abs() <= bound,
                        "window {window}, tick {k}, actuator {a}: {e}"
                    );
                    sum[a] += out.motor_speed_rad_s[a];
                }
            }
            for a in 0..ACTUATORS {
                // The differences telescope: the mean speed is the truth to a few counts.
                let mean = sum[a] / (ticks - 1) as f64;
                assert!((mean - speeds[a]).abs() < 0.01, "{mean} vs {}", speeds[a]);
            }
        }
    }

    #[test]
    fn current_noise_and_quantization_combine_to_the_expected_spread() {
        let mut p = defaults();
        // Sigma of 1.118 LSB (the defaults) and 3 LSB: both within a few % of sqrt(s^2 + LSB^2/12).
        for sigma_lsb in [1.118, 3.0] {
            let lsb = model(&p).current_lsb_a();
            p.current_noise_a = lsb.map(|l| sigma_lsb * l);
            let mut m = model(&p);
            let n = 100_000;
            let mut errors = [const { Vec::new() }; ACTUATORS];
            for k in 0..n {
                let mut t = truth(0.0);
                // Well inside the range, sweeping slowly over many codes.
                t.motor_current_a = std::array::from_fn(|a| {
                    (k as f64 / n as f64 - 0.5) * p.current_full_scale_a[a]
                });
                let out = m.measure(&t, DT);
                for a in 0..ACTUATORS {
                    errors[a].push(out.motor_current_a[a] - t.motor_current_a[a]);
                }
            }
            for a in 0..ACTUATORS {
                let (mean, std) = mean_and_std(&errors[a]);
                let expected = (p.current_noise_a[a].powi(2) + lsb[a].powi(2) / 12.0).sqrt();
                assert!(
                    (std / expected - 1.0).abs() < 0.03,
                    "{a}: std {std} vs {expected}"
                );
                assert!(mean.abs() < 0.05 * lsb[a], "{a}: mean {mean}");
            }
        }
    }

    #[test]
    fn noiseless_current_is_rounded_to_the_nearest_code() {
        let mut m = model(&noiseless());
        let lsb = m.current_lsb_a();
        assert_eq!(lsb[CLUTCH], 165.0 / 4096.0);
        for k in 0..20_000 {
            let mut t = truth(0.0);
            t.motor_current_a = [
                -70.0 + k as f64 * 7e-3,
                -8.0 + k as f64 * 8e-4,
                2e-4 * k as f64,
            ];
            let out = m.measure(&t, DT);
            for a in 0..ACTUATORS {
                let e = out.motor_current_a[a] - t.motor_current_a[a];
                assert!(e.abs() <= lsb[a] / 2.0 * (1.0 + 1e-12), "{a}: {e}");
            }
        }
        // 0 A reads exactly 0: the mid code.
        let mut t = truth(0.0);
        t.motor_current_a = [0.0; ACTUATORS];
        assert_eq!(m.measure(&t, DT).motor_current_a, [0.0; ACTUATORS]);
    }

    #[test]
    fn current_saturates_at_the_end_codes() {
        let p = defaults();
        let mut m = model(&p);
        let lsb = m.current_lsb_a();
        let fs = p.current_full_scale_a;
        for (k, x) in [1e3, -1e3, f64::INFINITY, f64::NEG_INFINITY]
            .into_iter()
            .enumerate()
        {
            let mut t = truth(0.0);
            t.motor_current_a = [x; ACTUATORS];
            let out = m.measure(&t, DT);
            for a in 0..ACTUATORS {
                let end = if x > 0.0 { fs[a] - lsb[a] } else { -fs[a] };
                assert_eq!(out.motor_current_a[a], end, "case {k}, actuator {a}");
            }
        }
        // Just inside the range, noise cannot push a reading past the end codes either.
        for k in 0..5000 {
            let mut t = truth(0.0);
            t.motor_current_a = fs.map(|f| if k % 2 == 0 { f } else { -f });
            let out = m.measure(&t, DT);
            for a in 0..ACTUATORS {
                let i = out.motor_current_a[a];
                assert!(i >= -fs[a] && i <= fs[a] - lsb[a], "{i}");
            }
        }
    }

    #[test]
    fn shaft_and_vehicle_speeds_are_rounded_to_their_resolution() {
        let p = noiseless();
        let mut m = model(&p);
        for k in 0..10_000 {
            let t = truth(k as f64 * 0.013);
            let out = m.measure(&t, DT);
            for (measured, true_value, resolution) in [
                (
                    out.engine_speed_rad_s,
                    t.engine_speed_rad_s,
                    p.engine_speed_resolution_rad_s,
                ),
                (
                    out.input_shaft_speed_rad_s,
                    t.input_shaft_speed_rad_s,
                    p.input_shaft_speed_resolution_rad_s,
                ),
                (
                    out.output_shaft_speed_rad_s,
                    t.output_shaft_speed_rad_s,
                    p.output_shaft_speed_resolution_rad_s,
                ),
                (
                    out.vehicle_speed_mps,
                    t.vehicle_speed_mps,
                    p.vehicle_speed_resolution_mps,
                ),
            ] {
                assert!((measured - true_value).abs() <= resolution / 2.0 * (1.0 + 1e-9));
                let steps = measured / resolution;
                assert!((steps - steps.round()).abs() < 1e-6);
            }
            assert_eq!(
                (
                    out.accel_pedal,
                    out.brake_pedal,
                    out.engaged_gear,
                    out.fault_flags
                ),
                (t.accel_pedal, t.brake_pedal, t.engaged_gear, t.fault_flags),
            );
        }
        // Noise: the engine speed's spread is the configured sigma with the quantization.
        let mut m = model(&defaults());
        let errors: Vec<f64> = (0..50_000)
            .map(|k| {
                let t = truth(k as f64 * 1e-4);
                m.measure(&t, DT).engine_speed_rad_s - t.engine_speed_rad_s
            })
            .collect();
        let (_, std) = mean_and_std(&errors);
        let p = defaults();
        let expected = (p.engine_speed_noise_rad_s.powi(2)
            + p.engine_speed_resolution_rad_s.powi(2) / 12.0)
            .sqrt();
        assert!((std / expected - 1.0).abs() < 0.03, "{std} vs {expected}");
    }

    #[test]
    fn the_same_seed_gives_the_same_bits_and_another_seed_other_noise() {
        let p = defaults();
        let a = run(&mut model(&p), 3000);
        let b = run(&mut model(&p), 3000);
        assert!(a.iter().zip(&b).all(|(x, y)| bits(x) == bits(y)));
        let other = run(
            &mut model(&SensorParams {
                seed: 2,
                ..p.clone()
            }),
            3000,
        );
        let differing = a
            .iter()
            .zip(&other)
            .filter(|(x, y)| x.motor_current_a != y.motor_current_a)
            .count();
        assert!(differing > 2500, "only {differing} of 3000 ticks differ");
        // Reset replays the first run from the start.
        let mut m = model(&p);
        run(&mut m, 1234);
        m.reset();
        let replay = run(&mut m, 3000);
        assert!(a.iter().zip(&replay).all(|(x, y)| bits(x) == bits(y)));
    }

    #[test]
    fn a_channels_noise_does_not_depend_on_the_other_channels_settings() {
        let p = defaults();
        let mut quiet_shift = p.clone();
        quiet_shift.current_noise_a[SHIFT] = 0.0;
        quiet_shift.engine_speed_noise_rad_s = 0.0;
        let a = run(&mut model(&p), 2000);
        let b = run(&mut model(&quiet_shift), 2000);
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(
                x.motor_current_a[CLUTCH].to_bits(),
                y.motor_current_a[CLUTCH].to_bits()
            );
            assert_eq!(x.vehicle_speed_mps.to_bits(), y.vehicle_speed_mps.to_bits());
        }
    }

    #[test]
    fn the_delay_hands_out_exactly_the_previous_sample() {
        let p = defaults();
        let now = run(&mut model(&p), 2000);
        let delayed = run(
            &mut model(&SensorParams {
                one_sample_delay: true,
                ..p
            }),
            2000,
        );
        assert_eq!(
            bits(&delayed[0]),
            bits(&now[0]),
            "the first call has no earlier sample"
        );
        for k in 1..now.len() {
            assert_eq!(bits(&delayed[k]), bits(&now[k - 1]), "tick {k}");
        }
    }

    #[test]
    fn non_finite_truth_yields_nan_in_its_channel_and_recovers() {
        let mut m = model(&defaults());
        let mut t = truth(0.0);
        m.measure(&t, DT);
        t.position_m[SELECT] = f64::NAN;
        t.motor_current_a[CLUTCH] = f64::NAN;
        t.engine_speed_rad_s = f64::INFINITY;
        t.vehicle_speed_mps = f64::NAN;
        let out = m.measure(&t, DT);
        assert!(out.position_m[SELECT].is_nan() && out.motor_speed_rad_s[SELECT].is_nan());
        assert!(out.motor_current_a[CLUTCH].is_nan());
        assert_eq!(out.engine_speed_rad_s, f64::INFINITY);
        assert!(out.vehicle_speed_mps.is_nan());
        assert!(out.position_m[CLUTCH].is_finite() && out.motor_speed_rad_s[SHIFT].is_finite());
        // Finite again: the position at once, the speed once the NaN count left the window.
        let t = truth(0.0);
        let out = m.measure(&t, DT);
        assert!(out.position_m[SELECT].is_finite() && out.motor_speed_rad_s[SELECT].is_nan());
        assert!(out.motor_current_a[CLUTCH].is_finite() && out.vehicle_speed_mps.is_finite());
        let out = m.measure(&t, DT);
        assert!(
            bits(&out).iter().all(|b| f64::from_bits(*b).is_finite()),
            "{out:?}"
        );
    }

    #[test]
    fn an_invalid_step_repeats_the_speeds_and_still_measures_positions() {
        let mut m = model(&noiseless());
        let mut t = truth(0.0);
        m.measure(&t, DT);
        t.position_m[CLUTCH] += 1e-4; // 106 counts in one tick
        let moving = m.measure(&t, DT);
        assert!(moving.motor_speed_rad_s[CLUTCH] > 300.0);
        for dt in [0.0, -1e-3, f64::NAN, f64::INFINITY] {
            t.position_m[CLUTCH] += 1e-4;
            let out = m.measure(&t, dt);
            assert_eq!(out.motor_speed_rad_s, moving.motor_speed_rad_s, "dt {dt}");
            let e = out.position_m[CLUTCH] - t.position_m[CLUTCH];
            assert!(e <= 0.0 && e > -m.position_quantum_m()[CLUTCH], "dt {dt}");
        }
    }

    #[test]
    fn invalid_parameters_are_named_by_their_key() {
        let key_of = |p: SensorParams, ratios: [f64; ACTUATORS]| {
            SensorModel::new(&p, ratios)
                .expect_err("invalid")
                .key()
                .to_owned()
        };
        let mut p = defaults();
        p.current_adc_bits[SELECT] = 40;
        let e = p.validate().expect_err("40 bits");
        assert_eq!(
            e.to_string(),
            "sensors.current_adc_bits[1]: must be in [6, 24], got 40"
        );
        let mut p = defaults();
        p.encoder_counts_per_rev[SHIFT] = 0;
        assert_eq!(key_of(p, RATIOS), "sensors.encoder_counts_per_rev[2]");
        let p = SensorParams {
            encoder_speed_window_ticks: 0,
            ..defaults()
        };
        assert_eq!(key_of(p, RATIOS), "sensors.encoder_speed_window_ticks");
        let mut p = defaults();
        p.current_noise_a[CLUTCH] = 90.0;
        assert_eq!(key_of(p, RATIOS), "sensors.current_noise_a[0]");
        let mut p = defaults();
        p.current_full_scale_a[CLUTCH] = f64::NAN;
        assert_eq!(key_of(p, RATIOS), "sensors.current_full_scale_a[0]");
        let p = SensorParams {
            output_shaft_speed_resolution_rad_s: -1.0,
            ..defaults()
        };
        assert_eq!(
            key_of(p, RATIOS),
            "sensors.output_shaft_speed_resolution_rad_s"
        );
        let p = SensorParams {
            vehicle_speed_noise_mps: f64::INFINITY,
            ..defaults()
        };
        assert_eq!(key_of(p, RATIOS), "sensors.vehicle_speed_noise_mps");
        assert_eq!(
            key_of(defaults(), [3e-4, 0.0, 3.2e-4]),
            "mechanism.select.ratio_m_per_rad"
        );
        assert_eq!(
            key_of(
                SensorParams {
                    enabled: false,
                    ..defaults()
                },
                [f64::NAN; 3]
            ),
            "mechanism.clutch.ratio_m_per_rad",
            "checked even when disabled: the configuration is wrong either way"
        );
        assert!(SensorModel::new(&defaults(), RATIOS).is_ok());
    }
}
