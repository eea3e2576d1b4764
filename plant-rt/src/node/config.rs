//! Configuration of the plant process (TOML, every key required, unknown keys rejected).

use amt_core::config::{
    ConfigError, Document, at_least_one, documents, fraction, in_range, non_negative, positive,
};
use hil_rt::safety::SafetyConfig;

use crate::rates::{MAX_RATE_HZ, MIN_RATE_HZ};
use hil_rt::rt::RtOptions;
use hil_rt::{RunMode, WaitStrategy};
use serde::Deserialize;

/// The default node configuration, with the reasoning for each value.
pub const DEFAULT_NODE_TOML: &str = r#"# plant-rt process configuration (the physics lives in plant.toml).

[run]
# "lock-step": publish state k, wait for its answer, step; as fast as possible, bit-exact.
# "real-time": fixed-rate ticks on CLOCK_MONOTONIC; late answers are deadline misses.
mode = "lock-step"
# Plant tick rate, Hz. 1 kHz: the paper's control rate.
rate_hz = 1000.0
# The controller answers every n-th state (controller rate = rate_hz / n).
controller_divisor = 1
# Log one trajectory row every n ticks.
log_every_ticks = 1
# How long to wait for a controller to attach before giving up, ms.
startup_timeout_ms = 10000.0

[lock_step]
# How to wait for each answer: "busy-poll" (spin on the subscriber, yielding now and then:
# the fastest lock-step, within a few times of one process) or "event" (sleep on the
# iceoryx2 event: frees the core, costs a wake-up of tens of us per tick).
command_wait = "busy-poll"
# Re-publish the waiting state this often, so a controller that attached late gets it; the
# controller process is also checked for life this often, ms.
resend_interval_ms = 20.0
# No answer for this long (the controller is alive but silent, e.g. stopped): safe state
# and end the run, ms. A controller process that is gone is noticed within
# resend_interval_ms.
command_timeout_ms = 5000.0
# A controller that gives no process id (controller_pid = 0: in another PID namespace, on
# another host behind a gateway) cannot be checked with kill(pid, 0); it is taken as gone
# once its heartbeat has been silent this long while the plant waits, ms (ctrl-rt beats
# every 20 ms).
heartbeat_timeout_ms = 500.0

[real_time]
# Part of the period the plant waits for the answer after publishing (the rest is for its
# own step); 0.8 at 1 kHz = 800 us.
command_window_fraction = 0.8
# How to wait for the answer: "event" (iceoryx2 listener: sleeps; a cross-core wake-up costs
# tens of us) or "busy-poll" (lowest transport latency, but one core at 100 %). "event" is
# the default: on a 2-core machine a busy-polling plant takes the core the controller needs
# (measured side by side here: 3-5 % misses busy-polling, 0.4-0.6 % with events).
command_wait = "event"
# Wake this long before each tick deadline and spin to it (0 = pure clock_nanosleep), us.
busy_wait_us = 0.0
# A miss counts as "compute over budget" if the controller's compute time exceeded this
# part of the command window.
compute_budget_fraction = 0.5
# A miss counts as "late wake-up" if the plant woke later than this part of the period.
wake_lateness_budget_fraction = 0.2

[os]
# What the tick thread asks of the operating system in real-time mode (each setting is best
# effort: the report's rt_settings says whether it took effect; most need root).
# SCHED_FIFO priority 1..=99 for the tick thread; leave the key out for normal scheduling.
# fifo_priority = 80
# Pin the tick thread to this CPU; leave the key out for no pinning.
# cpu = 1
# Lock all memory (no page faults in the loop).
mlockall = false
# Hold /dev/cpu_dma_latency at 0 us (no deep C-states) while running.
cpu_dma_latency_zero = false
# Timer slack 1 ns: without it a SCHED_OTHER plant wakes up to 50 us late on every deadline.
min_timer_slack = true

[safety]
# What a deadline miss does: "hold" (zero-order hold; only the watchdog goes safe),
# "safe-state" (hold, then the safe state after max_consecutive_misses in a row) or "stop"
# (end the run at the first miss or plant overrun; the report is still written).
overrun_policy = "safe-state"
# Consecutive deadline misses (command held each time) before the safe state (0 V).
max_consecutive_misses = 5
# No valid command for this long of plant time (ticks x period, so a stall of the plant
# process itself does not count against the controller): safe state, ms. With a controller
# divisor d > 1 it is at least 2d ticks (two controller periods).
watchdog_ms = 10.0
# After a safe state, this many consecutive on-time answers re-attach the controller.
reattach_ticks = 10
"#;

/// The command watchdog in plant ticks: `watchdog_ms` of plant time, rounded up, at least
/// one tick, and with a controller divisor d > 1 at least two controller periods (2d
/// ticks): a
/// controller running every d-th tick leaves d ticks between two on-time answers by design,
/// so a watchdog shorter than that would take the safe state between every two of them (a
/// 80 Hz controller against the default 10 ms), and one of d ticks would on the first late
/// answer.
pub fn watchdog_ticks(watchdog_ms: f64, rate_hz: f64, controller_divisor: u32) -> u64 {
    let from_time = (watchdog_ms * 1e-3 * rate_hz).ceil().max(1.0) as u64;
    if controller_divisor > 1 {
        from_time.max(2 * u64::from(controller_divisor))
    } else {
        from_time
    }
}

/// `[run]`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSection {
    /// Lock-step or real-time.
    pub mode: RunMode,
    /// Plant tick rate, Hz.
    pub rate_hz: f64,
    /// Controller answers every n-th state.
    pub controller_divisor: u32,
    /// Trajectory decimation.
    pub log_every_ticks: u32,
    /// Wait for a controller at start-up, ms.
    pub startup_timeout_ms: f64,
}

/// `[lock_step]`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LockStepSection {
    /// How to wait for each answer.
    pub command_wait: WaitStrategy,
    /// Re-publish interval of a waiting state, ms.
    pub resend_interval_ms: f64,
    /// Give up waiting for an answer after this, ms.
    pub command_timeout_ms: f64,
    /// A controller without a pid is gone after this long without a heartbeat, ms.
    pub heartbeat_timeout_ms: f64,
}

/// `[real_time]`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RealTimeSection {
    /// Part of the period spent waiting for the answer.
    pub command_window_fraction: f64,
    /// How to wait for it.
    pub command_wait: WaitStrategy,
    /// Final busy-wait before each deadline, µs.
    pub busy_wait_us: f64,
    /// Compute budget as a part of the command window.
    pub compute_budget_fraction: f64,
    /// Wake-up lateness budget as a part of the period.
    pub wake_lateness_budget_fraction: f64,
}

/// `[safety]`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetySection {
    /// What a deadline miss does.
    pub overrun_policy: hil_rt::safety::OverrunPolicy,
    /// Consecutive misses before the safe state.
    pub max_consecutive_misses: u32,
    /// Command watchdog, ms.
    pub watchdog_ms: f64,
    /// On-time answers needed to leave the safe state.
    pub reattach_ticks: u32,
}

impl SafetySection {
    /// The safety logic's settings for a plant at `rate_hz` with the controller answering
    /// every `controller_divisor`-th tick (the plant process's and the in-process run's).
    pub fn monitor_config(&self, rate_hz: f64, controller_divisor: u32) -> SafetyConfig {
        SafetyConfig {
            policy: self.overrun_policy,
            max_consecutive_misses: self.max_consecutive_misses,
            watchdog_ticks: watchdog_ticks(self.watchdog_ms, rate_hz, controller_divisor),
            reattach_ticks: self.reattach_ticks,
        }
    }
}

/// The whole plant process configuration.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodeConfig {
    /// `[run]`.
    pub run: RunSection,
    /// `[lock_step]`.
    pub lock_step: LockStepSection,
    /// `[real_time]`.
    pub real_time: RealTimeSection,
    /// `[os]`: the tick thread's real-time settings (real-time mode).
    pub os: RtOptions,
    /// `[safety]`.
    pub safety: SafetySection,
}

impl Document for NodeConfig {
    const NAME: &'static str = documents::PLANT_NODE;
    const DEFAULT_TOML: &'static str = DEFAULT_NODE_TOML;

    /// Checks every value's range; the error names the key.
    fn validate(&self) -> Result<(), ConfigError> {
        in_range("run.rate_hz", self.run.rate_hz, (MIN_RATE_HZ, MAX_RATE_HZ))?;
        at_least_one("run.controller_divisor", self.run.controller_divisor)?;
        at_least_one("run.log_every_ticks", self.run.log_every_ticks)?;
        positive("run.startup_timeout_ms", self.run.startup_timeout_ms)?;
        positive(
            "lock_step.resend_interval_ms",
            self.lock_step.resend_interval_ms,
        )?;
        positive(
            "lock_step.command_timeout_ms",
            self.lock_step.command_timeout_ms,
        )?;
        positive(
            "lock_step.heartbeat_timeout_ms",
            self.lock_step.heartbeat_timeout_ms,
        )?;
        let rt = &self.real_time;
        fraction(
            "real_time.command_window_fraction",
            rt.command_window_fraction,
        )?;
        non_negative("real_time.busy_wait_us", rt.busy_wait_us)?;
        self.os.validate("os")?;
        fraction(
            "real_time.compute_budget_fraction",
            rt.compute_budget_fraction,
        )?;
        fraction(
            "real_time.wake_lateness_budget_fraction",
            rt.wake_lateness_budget_fraction,
        )?;
        at_least_one(
            "safety.max_consecutive_misses",
            self.safety.max_consecutive_misses,
        )?;
        positive("safety.watchdog_ms", self.safety.watchdog_ms)?;
        at_least_one("safety.reattach_ticks", self.safety.reattach_ticks)
    }
}

impl NodeConfig {
    /// The embedded default.
    pub fn default_embedded() -> Result<Self, ConfigError> {
        Self::from_toml_str(DEFAULT_NODE_TOML)
    }

    /// Plant period, ns (rounded).
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.run.rate_hz).round() as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rates::ticks_for;

    #[test]
    fn the_watchdog_spans_at_least_two_controller_periods() {
        // 10 ms at 1 kHz, controller every tick: 10 ticks.
        assert_eq!(watchdog_ticks(10.0, 1000.0, 1), 10);
        // 100 Hz on a 1 kHz plant: answers 10 ticks apart; two periods.
        assert_eq!(watchdog_ticks(10.0, 1000.0, 10), 20);
        // 80 Hz on a 1040 Hz plant (13 ticks apart): 26, not 11.
        assert_eq!(watchdog_ticks(10.0, 1040.0, 13), 26);
        // A long watchdog stays as configured; a tiny one is one tick.
        assert_eq!(watchdog_ticks(100.0, 1000.0, 10), 100);
        assert_eq!(watchdog_ticks(0.001, 1000.0, 1), 1);
    }

    #[test]
    fn embedded_default_parses() {
        let c = NodeConfig::default_embedded().unwrap();
        assert_eq!(c.run.mode, RunMode::LockStep);
        assert_eq!(c.period_ns(), 1_000_000);
    }

    #[test]
    fn invalid_value_names_the_key() {
        let text = DEFAULT_NODE_TOML.replace("watchdog_ms = 10.0", "watchdog_ms = -1.0");
        let e = NodeConfig::from_toml_str(&text).unwrap_err().to_string();
        assert!(e.starts_with("safety.watchdog_ms: must be > 0"), "{e}");
        let text = DEFAULT_NODE_TOML.replace("# fifo_priority = 80", "fifo_priority = 120");
        let e = NodeConfig::from_toml_str(&text).unwrap_err().to_string();
        assert!(e.contains("os.fifo_priority"), "{e}");
    }

    #[test]
    fn missing_and_unknown_keys_are_rejected_by_name() {
        let text = DEFAULT_NODE_TOML.replace("reattach_ticks = 10\n", "");
        let e = NodeConfig::from_toml_str(&text).unwrap_err().to_string();
        assert!(e.contains("reattach_ticks"), "{e}");
        let text = DEFAULT_NODE_TOML.replace("[safety]\n", "[safety]\nwatchdog_s = 1.0\n");
        let e = NodeConfig::from_toml_str(&text).unwrap_err().to_string();
        assert!(e.contains("watchdog_s"), "{e}");
    }

    #[test]
    fn rates_and_run_lengths_out_of_range_are_refused_by_name() {
        for rate in [0.0, 0.5, 1e9, f64::NAN, f64::INFINITY] {
            let mut c = NodeConfig::default_embedded().unwrap();
            c.run.rate_hz = rate;
            let e = c.validate().unwrap_err().to_string();
            assert!(e.starts_with("run.rate_hz: must be in [1, 100000]"), "{e}");
        }
        assert_eq!(ticks_for(4.0, 1000.0, "--duration-s").unwrap(), 4000);
        for d in [0.0, -1.0, f64::NAN, 1e300, 1e8] {
            let e = ticks_for(d, 1000.0, "--duration-s")
                .unwrap_err()
                .to_string();
            assert!(e.starts_with("--duration-s: "), "{e}");
        }
        // A duration shorter than one tick is no run at all.
        assert!(ticks_for(1e-6, 1000.0, "--duration-s").is_err());
    }

    #[test]
    fn the_overrun_policy_and_lock_step_wait_are_read_by_name() {
        let text = DEFAULT_NODE_TOML.replace(
            "overrun_policy = \"safe-state\"",
            "overrun_policy = \"stop\"",
        );
        let c = NodeConfig::from_toml_str(&text).unwrap();
        assert_eq!(c.safety.overrun_policy, hil_rt::safety::OverrunPolicy::Stop);
        let text = DEFAULT_NODE_TOML.replace(
            "overrun_policy = \"safe-state\"",
            "overrun_policy = \"halt\"",
        );
        let e = NodeConfig::from_toml_str(&text).unwrap_err().to_string();
        assert!(e.contains("overrun_policy"), "{e}");
        let c = NodeConfig::default_embedded().unwrap();
        assert_eq!(c.lock_step.command_wait, WaitStrategy::BusyPoll);
    }
}
