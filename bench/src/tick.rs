//! `rt-bench tick`: periodic wake-up lateness at a chosen rate, per real-time option, in the
//! manner of cyclictest.
//!
//! One periodic loop runs per configuration, one after the other in the same run, so the
//! configurations are compared on the same machine state. Each loop has absolute deadlines
//! `start + k * period` on `CLOCK_MONOTONIC` and records, per tick, the **lateness** = wake
//! time − deadline. By default the loop is the plant's own wait, [`hil_rt::Ticker`]
//! (`clock_nanosleep(TIMER_ABSTIME)` to the deadline, or to `deadline − spin` and a
//! busy-wait from there), so the figures describe what `plant-rt` does. The `nanosleep`
//! option replaces it with a plain `clock_nanosleep` loop written out here, the floor: no
//! clock reading before the sleep and no skipping, one wake per deadline (after a stall the
//! passed deadlines come back to back, each counted late, which weighs a stall more heavily
//! in the percentiles than the ticker's skip does).
//!
//! A configuration is a `+`-joined set of [`TickOption`]s (`fifo+pin`), or `baseline`
//! (nothing: `SCHED_OTHER`, the default 50 µs timer slack); `all` stands for every
//! real-time option and the final spin (`nanosleep+all`: the same on the plain loop). The
//! real-time options go through [`hil_rt::rt::apply`] on a fresh thread per configuration,
//! so nothing leaks from one configuration into the next (FIFO, pinning and timer slack are
//! per thread; the `cpu_dma_latency` request ends with its guard; `mlockall` is
//! process-wide and is undone with `munlockall` afterwards). Each setting reports whether
//! it really took effect.
//!
//! `SCHED_FIFO` and the final spin: RT throttling (`sched_rt_runtime_us`, 95 % by default)
//! freezes a FIFO thread that spins 100 % of the time for ~50 ms per second. The `spin`
//! option only spins the final margin of each period (10 % at 1 kHz with 100 µs), so it is
//! never throttled; the header prints the machine's throttling setting.
//!
//! Per configuration: cyclictest's summary line (`T: … Min Act Avg Max`, integer µs),
//! HDR percentiles (p50, p90, p99, p99.9, max; never a mean alone), misses, a histogram in
//! 1 µs buckets with an overflow count (cyclictest's `-h`), the first overflowing tick
//! numbers, the p99 and max over the reference configuration's (`baseline` if present,
//! else the first), the thread's CPU time (the cost of spinning) and the hypervisor's steal
//! time meanwhile (on a VM, stalls no option can prevent).
//!
//! **Misses.** A wake whose lateness is at least one period came after the next tick's
//! deadline: the tick overran (`late_over_period`). When the ticker finds itself more than a
//! period behind it skips the passed deadlines instead of firing a burst (`skipped`; the
//! plant counts these as `plant_overrun`). `misses` = `late_over_period + skipped`.
//! `over_budget` counts wakes at least `budget` late; the default budget is 20 % of the
//! period, the plant's `wake_lateness_budget_fraction`, beyond which a deadline miss is
//! attributed to a late wake-up.
//!
//! Timing is measured and printed, never judged. The recorders are allocated (and their
//! pages touched) before the loop; nothing on the timed path allocates or unwraps.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

use hdrhistogram::Histogram;
use hil_rt::clock::{MonotonicClock, WaitClock};
use hil_rt::rt::{RtOptions, RtSettingReport};
use hil_rt::{Ticker, monotonic_now_ns};

/// Largest lateness the HDR histogram holds, ns (10 s, as the runtime's; beyond is clamped
/// and counted).
pub const HDR_MAX_NS: u64 = hil_rt::timing::HISTOGRAM_MAX_NS;
/// Significant decimal digits of the HDR histogram.
pub const HDR_SIGFIG: u8 = 3;
/// How many overflowing tick numbers are kept per configuration (cyclictest's "Histogram
/// Overflow at cycle number"); the count of overflows is always complete.
pub const MAX_OVERFLOW_TICKS: usize = 64;
/// Default reference of the ratios.
pub const BASELINE: &str = "baseline";
/// The configurations run when none are named.
pub const DEFAULT_CONFIGS: &str = "baseline,timer-slack,pin,mlockall,pm-qos,fifo,spin,all";

/// The benchmark could not run (a slow figure is never an error).
#[derive(Debug, thiserror::Error)]
pub enum TickError {
    /// The settings cannot be run.
    #[error("invalid settings: {0}")]
    Settings(String),
    /// A configuration name is not understood.
    #[error(
        "configuration {spec:?}: {reason} (baseline, or a +-joined set of timer-slack, pin, \
         mlockall, pm-qos, fifo, spin, nanosleep, all)"
    )]
    Config {
        /// The configuration as written.
        spec: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A histogram could not be made.
    #[error("histogram: {0}")]
    Histogram(String),
    /// The measuring thread could not start or panicked.
    #[error("measuring thread of {config}: {detail}")]
    Thread {
        /// Configuration name.
        config: String,
        /// What happened.
        detail: String,
    },
    /// A file could not be written.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A `.hlog` file could not be written.
    #[error(transparent)]
    Hlog(#[from] crate::hlog::HlogError),
}

/// One real-time option of a configuration.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TickOption {
    /// Timer slack at its minimum, 1 ns (`PR_SET_TIMERSLACK`).
    TimerSlack,
    /// Pin the thread to one CPU.
    Pin,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`.
    Mlockall,
    /// `/dev/cpu_dma_latency` held at 0 µs (PM QoS: no deep idle states).
    PmQos,
    /// `SCHED_FIFO`.
    Fifo,
    /// Sleep to `deadline − spin margin`, then busy-wait to the deadline (the final spin).
    Spin,
    /// A plain `clock_nanosleep(TIMER_ABSTIME)` loop instead of [`hil_rt::Ticker`].
    Nanosleep,
}

/// Every option, in the order a configuration's name lists them.
pub const TICK_OPTIONS: [TickOption; 7] = [
    TickOption::TimerSlack,
    TickOption::Pin,
    TickOption::Mlockall,
    TickOption::PmQos,
    TickOption::Fifo,
    TickOption::Spin,
    TickOption::Nanosleep,
];

impl TickOption {
    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            TickOption::TimerSlack => "timer-slack",
            TickOption::Pin => "pin",
            TickOption::Mlockall => "mlockall",
            TickOption::PmQos => "pm-qos",
            TickOption::Fifo => "fifo",
            TickOption::Spin => "spin",
            TickOption::Nanosleep => "nanosleep",
        }
    }

    /// The option of a [`TickOption::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        TICK_OPTIONS.into_iter().find(|o| o.name() == name)
    }
}

/// Which loop measures the ticks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LoopKind {
    /// [`hil_rt::Ticker`], the plant's periodic wait (skips deadlines it is a period behind).
    Ticker,
    /// A plain `clock_nanosleep` loop (every deadline gets a wake, late ones back to back).
    Nanosleep,
}

/// One configuration: a name and the options it turns on.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TickConfig {
    /// The name as written (`baseline`, `fifo+pin`, `all`).
    pub name: String,
    /// Options turned on (no duplicates, in [`TICK_OPTIONS`] order).
    pub options: Vec<TickOption>,
}

impl TickConfig {
    /// Parses `baseline` (alone) or `opt+opt+…`, where `all` stands for every option but
    /// `nanosleep` (so `nanosleep+all` is everything on the plain loop).
    pub fn parse(spec: &str) -> Result<Self, TickError> {
        let err = |reason: String| TickError::Config {
            spec: spec.to_owned(),
            reason,
        };
        let name = spec.trim();
        if name.is_empty() {
            return Err(err("empty".to_owned()));
        }
        if name == BASELINE {
            return Ok(Self {
                name: name.to_owned(),
                options: Vec::new(),
            });
        }
        let mut options = Vec::new();
        for part in name.split('+') {
            let adds: Vec<TickOption> = match part {
                BASELINE => return Err(err(format!("{BASELINE} cannot be combined"))),
                // Every real-time option and the final spin (the loop stays the ticker
                // unless `nanosleep` is named too).
                "all" => TICK_OPTIONS
                    .into_iter()
                    .filter(|o| *o != TickOption::Nanosleep)
                    .collect(),
                _ => vec![
                    TickOption::from_name(part)
                        .ok_or_else(|| err(format!("unknown option {part:?}")))?,
                ],
            };
            for option in adds {
                if options.contains(&option) {
                    return Err(err(format!("{} twice", option.name())));
                }
                options.push(option);
            }
        }
        options.sort_by_key(|o| TICK_OPTIONS.iter().position(|x| x == o));
        Ok(Self {
            name: name.to_owned(),
            options,
        })
    }

    /// Whether `option` is on.
    pub fn has(&self, option: TickOption) -> bool {
        self.options.contains(&option)
    }

    /// The loop that measures this configuration.
    pub fn loop_kind(&self) -> LoopKind {
        if self.has(TickOption::Nanosleep) {
            LoopKind::Nanosleep
        } else {
            LoopKind::Ticker
        }
    }

    /// The settings handed to [`hil_rt::rt::apply`].
    pub fn rt_options(&self, cpu: usize, fifo_priority: i32) -> RtOptions {
        RtOptions {
            fifo_priority: self.has(TickOption::Fifo).then_some(fifo_priority),
            cpu: self.has(TickOption::Pin).then_some(cpu),
            mlockall: self.has(TickOption::Mlockall),
            cpu_dma_latency_zero: self.has(TickOption::PmQos),
            min_timer_slack: self.has(TickOption::TimerSlack),
        }
    }
}

/// Parses a list of configurations; names must be unique (they name the `.hlog` files).
pub fn parse_configs<S: AsRef<str>>(specs: &[S]) -> Result<Vec<TickConfig>, TickError> {
    let mut configs: Vec<TickConfig> = Vec::with_capacity(specs.len());
    for spec in specs {
        let config = TickConfig::parse(spec.as_ref())?;
        if let Some(same) = configs.iter().find(|c| c.options == config.options) {
            return Err(TickError::Config {
                spec: config.name,
                reason: format!("the same options as {}", same.name),
            });
        }
        configs.push(config);
    }
    if configs.is_empty() {
        return Err(TickError::Settings("no configuration to run".to_owned()));
    }
    Ok(configs)
}

/// What to run.
#[derive(Clone, Debug)]
pub struct TickSettings {
    /// Tick rate, Hz.
    pub rate_hz: f64,
    /// Length of each configuration's loop, s.
    pub duration_s: f64,
    /// The configurations, run in this order.
    pub configs: Vec<TickConfig>,
    /// Upper end of the 1 µs histogram, µs (later wakes are overflows).
    pub histogram_us: usize,
    /// Lateness budget, ns; `None` = 20 % of the period.
    pub budget_ns: Option<u64>,
    /// CPU of the `pin` option; `None` = the last CPU.
    pub cpu: Option<usize>,
    /// Priority of the `fifo` option (1..=99).
    pub fifo_priority: i32,
    /// Spin margin of the `spin` option, ns.
    pub spin_ns: u64,
}

impl TickSettings {
    /// 1 kHz for 10 s, [`DEFAULT_CONFIGS`], histogram to 1000 µs, FIFO 80, spin 100 µs.
    pub fn new() -> Result<Self, TickError> {
        let specs: Vec<&str> = DEFAULT_CONFIGS.split(',').collect();
        Ok(Self {
            rate_hz: 1000.0,
            duration_s: 10.0,
            configs: parse_configs(&specs)?,
            histogram_us: 1000,
            budget_ns: None,
            cpu: None,
            fifo_priority: 80,
            spin_ns: 100_000,
        })
    }

    /// The period, ns (rounded).
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.rate_hz).round() as u64
    }

    /// Deadlines per configuration: `duration × rate`, rounded.
    pub fn deadlines(&self) -> u64 {
        (self.duration_s * self.rate_hz).round() as u64
    }

    /// The lateness budget, ns.
    pub fn budget_ns(&self) -> u64 {
        self.budget_ns.unwrap_or(self.period_ns() / 5)
    }

    /// Refuses settings that cannot be measured.
    pub fn validate(&self) -> Result<(), TickError> {
        let bad = |m: String| Err(TickError::Settings(m));
        if !(self.rate_hz.is_finite() && (0.1..=100_000.0).contains(&self.rate_hz)) {
            return bad(format!(
                "--rate-hz {} must be in 0.1..=100000",
                self.rate_hz
            ));
        }
        if !(self.duration_s.is_finite() && self.duration_s > 0.0) || self.deadlines() == 0 {
            return bad(format!(
                "--duration-s {} gives no tick at {} Hz",
                self.duration_s, self.rate_hz
            ));
        }
        if self.deadlines() > 1_000_000_000 {
            return bad("more than 1e9 ticks per configuration".to_owned());
        }
        if !(1..=10_000_000).contains(&self.histogram_us) {
            return bad(format!(
                "--histogram-us {} must be in 1..=10000000",
                self.histogram_us
            ));
        }
        if !(1..=99).contains(&self.fifo_priority) {
            return bad(format!(
                "--fifo-priority {} must be in 1..=99",
                self.fifo_priority
            ));
        }
        if self.spin_ns >= self.period_ns() {
            return bad(format!(
                "--spin-us {} must be shorter than the period ({} us)",
                self.spin_ns / 1000,
                self.period_ns() / 1000
            ));
        }
        if self.budget_ns() == 0 {
            return bad("--budget-us must be > 0".to_owned());
        }
        if self.configs.is_empty() {
            return bad("no configuration to run".to_owned());
        }
        Ok(())
    }
}

/// Records the lateness of every tick of one loop. Sized at construction; recording never
/// allocates.
#[derive(Clone, Debug)]
pub struct LatenessRecorder {
    period_ns: u64,
    budget_ns: u64,
    hdr: Histogram<u64>,
    /// `buckets[i]` = wakes with `i µs ≤ lateness < i + 1 µs`.
    buckets: Vec<u64>,
    overflow: u64,
    overflow_ticks: Vec<u64>,
    count: u64,
    min_ns: u64,
    max_ns: u64,
    sum_ns: u128,
    last_ns: u64,
    worst_tick: Option<u64>,
    late_over_period: u64,
    over_budget: u64,
    skipped: u64,
    clamped: u64,
}

impl LatenessRecorder {
    /// An empty recorder for a loop of `period_ns` with a 1 µs histogram to `histogram_us`.
    ///
    /// Every page of it is written once here, so the first ticks do not pay for page faults
    /// of the recorder itself (which the `mlockall` option would otherwise seem to cure).
    pub fn new(period_ns: u64, budget_ns: u64, histogram_us: usize) -> Result<Self, TickError> {
        let mut hdr = Histogram::<u64>::new_with_bounds(1, HDR_MAX_NS, HDR_SIGFIG)
            .map_err(|e| TickError::Histogram(e.to_string()))?;
        let mut buckets = vec![0_u64; histogram_us];
        // black_box: the compiler may not drop the zeroing stores of freshly zeroed memory.
        std::hint::black_box(&mut hdr);
        hdr.reset();
        std::hint::black_box(&mut buckets);
        buckets.fill(0);
        Ok(Self {
            period_ns,
            budget_ns,
            hdr,
            buckets,
            overflow: 0,
            overflow_ticks: Vec::with_capacity(MAX_OVERFLOW_TICKS),
            count: 0,
            min_ns: u64::MAX,
            max_ns: 0,
            sum_ns: 0,
            last_ns: 0,
            worst_tick: None,
            late_over_period: 0,
            over_budget: 0,
            skipped: 0,
            clamped: 0,
        })
    }

    /// Records one wake of tick `tick` that came `lateness_ns` after its deadline.
    pub fn record(&mut self, tick: u64, lateness_ns: u64) {
        self.count += 1;
        self.sum_ns += u128::from(lateness_ns);
        self.min_ns = self.min_ns.min(lateness_ns);
        if lateness_ns > self.max_ns || self.worst_tick.is_none() {
            self.max_ns = self.max_ns.max(lateness_ns);
            self.worst_tick = Some(tick);
        }
        self.last_ns = lateness_ns;
        if lateness_ns > HDR_MAX_NS {
            self.clamped += 1;
        }
        self.hdr.saturating_record(lateness_ns);
        // Whole µs, truncated (as cyclictest's histogram).
        let us = usize::try_from(lateness_ns / 1_000).unwrap_or(usize::MAX);
        match self.buckets.get_mut(us) {
            Some(b) => *b += 1,
            None => {
                self.overflow += 1;
                // Within the capacity reserved up front: never reallocates.
                if self.overflow_ticks.len() < MAX_OVERFLOW_TICKS {
                    self.overflow_ticks.push(tick);
                }
            }
        }
        if lateness_ns >= self.period_ns {
            self.late_over_period += 1;
        }
        if lateness_ns >= self.budget_ns {
            self.over_budget += 1;
        }
    }

    /// Counts `n` deadlines the loop skipped (no wake, nothing in the histograms).
    pub fn skip(&mut self, n: u64) {
        self.skipped += n;
    }

    /// Wakes recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Deadlines skipped.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// The HDR histogram of lateness, ns.
    pub fn hdr(&self) -> &Histogram<u64> {
        &self.hdr
    }

    /// The 1 µs buckets.
    pub fn buckets(&self) -> &[u64] {
        &self.buckets
    }

    /// Wakes at or beyond the last bucket.
    pub fn overflow(&self) -> u64 {
        self.overflow
    }
}

/// Runs `deadlines` ticks of `ticker` into `rec`: every deadline is either a recorded wake
/// or a skipped deadline, so `count + skipped == deadlines`.
pub fn ticker_loop<C: WaitClock>(
    ticker: &mut Ticker<C>,
    deadlines: u64,
    rec: &mut LatenessRecorder,
) {
    loop {
        let wake = ticker.wait();
        let first_skipped = wake.tick.saturating_sub(wake.skipped);
        rec.skip(wake.skipped.min(deadlines.saturating_sub(first_skipped)));
        if wake.tick >= deadlines {
            break;
        }
        rec.record(wake.tick, wake.lateness_ns());
        if wake.tick + 1 >= deadlines {
            break;
        }
    }
}

/// The cyclictest-like floor: `clock_nanosleep` to `start + (k + 1) · period` (to `spin_ns`
/// before it, then a busy-wait), one wake per deadline, never a skip: after a late wake the
/// next deadlines may already have passed and their wakes come back to back.
pub fn nanosleep_loop<C: WaitClock>(
    clock: &C,
    period_ns: u64,
    spin_ns: u64,
    deadlines: u64,
    rec: &mut LatenessRecorder,
) {
    let start = clock.now_ns();
    for k in 0..deadlines {
        let deadline = start.saturating_add((k + 1).saturating_mul(period_ns));
        clock.sleep_until_ns(deadline.saturating_sub(spin_ns));
        let woke = clock.spin_until_ns(deadline);
        rec.record(k, woke.saturating_sub(deadline));
    }
}

/// What the measuring thread found out about itself.
#[derive(Clone, Debug)]
pub struct ThreadFacts {
    /// Kernel thread id.
    pub tid: i32,
    /// `SCHED_FIFO` priority in effect, 0 for `SCHED_OTHER`.
    pub priority: i32,
    /// Timer slack read back during the loop, ns.
    pub timer_slack_ns: Option<u64>,
    /// The real-time settings and the final spin, each with whether it took effect.
    pub settings: Vec<RtSettingReport>,
    /// Wall time of the loop, s.
    pub elapsed_s: f64,
    /// CPU time of the thread in the loop, s.
    pub cpu_s: f64,
    /// Steal time of all CPUs while the loop ran, ms (`/proc/stat`, 10 ms resolution): the
    /// hypervisor ran something else, which no option here can prevent.
    pub steal_ms: Option<f64>,
}

/// One configuration's loop.
#[derive(Clone, Debug)]
pub struct ConfigRun {
    /// The configuration.
    pub config: TickConfig,
    /// Its lateness.
    pub recorder: LatenessRecorder,
    /// The thread's facts.
    pub facts: ThreadFacts,
}

/// What one `tick` run was: its rate, length, budget, option settings and the machine's
/// real-time throttling and load when it started (shared by the report and its summary).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TickRunInfo {
    /// Tick rate, Hz.
    pub rate_hz: f64,
    /// Period, ns.
    pub period_ns: u64,
    /// Length of each loop, s.
    pub duration_s: f64,
    /// Deadlines per configuration.
    pub deadlines: u64,
    /// Lateness budget, ns.
    pub budget_ns: u64,
    /// Histogram upper end, µs.
    pub histogram_us: usize,
    /// Spin margin, ns.
    pub spin_ns: u64,
    /// CPU of the `pin` option.
    pub cpu: usize,
    /// Priority of the `fifo` option.
    pub fifo_priority: i32,
    /// `/proc/sys/kernel/sched_rt_runtime_us` (-1 = no RT throttling).
    pub sched_rt_runtime_us: Option<i64>,
    /// `/proc/sys/kernel/sched_rt_period_us`.
    pub sched_rt_period_us: Option<i64>,
    /// `/proc/loadavg`'s 1, 5 and 15 minute load averages when the run started.
    pub loadavg: Option<String>,
}

/// Every configuration's loop, and the settings they ran with.
#[derive(Clone, Debug)]
pub struct TickReport {
    /// What was run.
    pub info: TickRunInfo,
    /// Per configuration, in run order.
    pub runs: Vec<ConfigRun>,
}

/// Runs every configuration, one after the other; `on_start` is called before each.
pub fn run(
    settings: &TickSettings,
    mut on_start: impl FnMut(&TickConfig),
) -> Result<TickReport, TickError> {
    settings.validate()?;
    let cpu = match settings.cpu {
        Some(cpu) => cpu,
        // The last CPU: on small machines the first one takes most device interrupts.
        None => core_affinity::get_core_ids()
            .unwrap_or_default()
            .iter()
            .map(|c| c.id)
            .max()
            .unwrap_or(0),
    };
    let loadavg = std::fs::read_to_string("/proc/loadavg")
        .ok()
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "));
    let mut runs = Vec::with_capacity(settings.configs.len());
    for config in &settings.configs {
        on_start(config);
        runs.push(run_config(settings, config, cpu)?);
    }
    let proc_i64 = |path: &str| {
        std::fs::read_to_string(path)
            .ok()
            .and_then(|s| s.trim().parse().ok())
    };
    Ok(TickReport {
        info: TickRunInfo {
            rate_hz: settings.rate_hz,
            period_ns: settings.period_ns(),
            duration_s: settings.duration_s,
            deadlines: settings.deadlines(),
            budget_ns: settings.budget_ns(),
            histogram_us: settings.histogram_us,
            spin_ns: settings.spin_ns,
            cpu,
            fifo_priority: settings.fifo_priority,
            sched_rt_runtime_us: proc_i64("/proc/sys/kernel/sched_rt_runtime_us"),
            sched_rt_period_us: proc_i64("/proc/sys/kernel/sched_rt_period_us"),
            loadavg,
        },
        runs,
    })
}

/// Runs one configuration's loop on a fresh thread (so its settings die with it).
pub fn run_config(
    settings: &TickSettings,
    config: &TickConfig,
    cpu: usize,
) -> Result<ConfigRun, TickError> {
    let period_ns = settings.period_ns();
    let deadlines = settings.deadlines();
    let spin_ns = if config.has(TickOption::Spin) {
        settings.spin_ns
    } else {
        0
    };
    let options = config.rt_options(cpu, settings.fifo_priority);
    let loop_kind = config.loop_kind();
    let mut rec = LatenessRecorder::new(period_ns, settings.budget_ns(), settings.histogram_us)?;
    let thread_err = |detail: String| TickError::Thread {
        config: config.name.clone(),
        detail,
    };
    let steal_before = steal_ms_now();
    let handle = std::thread::Builder::new()
        .name(format!("tick-{}", config.name))
        .spawn(move || {
            let guard = hil_rt::rt::apply(&options);
            let mut settings = guard.reports().to_vec();
            settings.push(RtSettingReport {
                name: "final_spin".to_owned(),
                requested: spin_ns > 0,
                // The busy-wait is this loop's own: always in effect when asked for.
                applied: spin_ns > 0,
                detail: if spin_ns > 0 {
                    format!("sleep to deadline - {} us, then spin", spin_ns / 1000)
                } else {
                    "not requested".to_owned()
                },
            });
            // SAFETY: gettid has no arguments and cannot fail.
            let tid = unsafe { libc::gettid() };
            let priority = fifo_priority_now();
            let timer_slack_ns = timer_slack_ns();
            let cpu0 = thread_cpu_ns();
            let t0 = monotonic_now_ns();
            match loop_kind {
                LoopKind::Ticker => {
                    let mut ticker = Ticker::new(period_ns, spin_ns);
                    ticker_loop(&mut ticker, deadlines, &mut rec);
                }
                LoopKind::Nanosleep => {
                    nanosleep_loop(&MonotonicClock, period_ns, spin_ns, deadlines, &mut rec);
                }
            }
            let elapsed_ns = monotonic_now_ns().saturating_sub(t0);
            let cpu_ns = thread_cpu_ns().saturating_sub(cpu0);
            drop(guard);
            let facts = ThreadFacts {
                tid,
                priority,
                timer_slack_ns,
                settings,
                elapsed_s: elapsed_ns as f64 / 1e9,
                cpu_s: cpu_ns as f64 / 1e9,
                steal_ms: None,
            };
            (rec, facts)
        })
        .map_err(|e| thread_err(e.to_string()))?;
    let joined = handle.join().map_err(|_| thread_err("panicked".to_owned()));
    if options.mlockall {
        // mlockall is process-wide: undo it so the next configuration starts without it.
        // SAFETY: plain system call without arguments.
        unsafe { libc::munlockall() };
    }
    let (recorder, mut facts) = joined?;
    facts.steal_ms = steal_before
        .zip(steal_ms_now())
        .map(|(before, after)| (after - before).max(0.0));
    Ok(ConfigRun {
        config: config.clone(),
        recorder,
        facts,
    })
}

/// The calling thread's `SCHED_FIFO` priority, 0 under any other policy.
fn fifo_priority_now() -> i32 {
    let mut policy = 0;
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: both out-pointers are valid for writes.
    let rc = unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) };
    if rc == 0 && policy == libc::SCHED_FIFO {
        param.sched_priority
    } else {
        0
    }
}

/// The calling thread's timer slack, ns (`PR_GET_TIMERSLACK`).
fn timer_slack_ns() -> Option<u64> {
    // SAFETY: PR_GET_TIMERSLACK takes no pointers; the other arguments are ignored.
    let rc = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) };
    u64::try_from(rc).ok()
}

/// Steal time of all CPUs, ms, from the text of `/proc/stat` (the eighth value of the
/// `cpu` line, in `clk_tck` ticks per second).
pub fn parse_steal_ms(stat: &str, clk_tck: u64) -> Option<f64> {
    let line = stat
        .lines()
        .find(|l| l.split_whitespace().next() == Some("cpu"))?;
    let steal: u64 = line.split_whitespace().nth(8)?.parse().ok()?;
    (clk_tck > 0).then(|| steal as f64 * 1e3 / clk_tck as f64)
}

fn steal_ms_now() -> Option<f64> {
    // SAFETY: sysconf with a constant name.
    let clk_tck = u64::try_from(unsafe { libc::sysconf(libc::_SC_CLK_TCK) }).ok()?;
    parse_steal_ms(&std::fs::read_to_string("/proc/stat").ok()?, clk_tck)
}

/// CPU time of the calling thread, ns.
fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc == 0 {
        hil_rt::clock::timespec_to_ns(&ts)
    } else {
        0
    }
}

// --- summaries (pure) -----------------------------------------------------------------------

/// The 1 µs histogram of one configuration (cyclictest's `-h`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BucketHistogram {
    /// Bucket width, ns (1000).
    pub bucket_ns: u64,
    /// `buckets[i]` = wakes with `i µs ≤ lateness < i + 1 µs`.
    pub buckets: Vec<u64>,
    /// Wakes `≥ buckets.len()` µs late.
    pub overflow: u64,
    /// The first [`MAX_OVERFLOW_TICKS`] overflowing tick numbers (0 = the first tick).
    pub overflow_ticks: Vec<u64>,
}

/// One configuration's figures (ns unless named otherwise).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ConfigSummary {
    /// Configuration name.
    pub name: String,
    /// Its options, by name.
    pub options: Vec<String>,
    /// The loop that measured it.
    pub loop_kind: LoopKind,
    /// Thread number in the summary lines (`T:`), the run order.
    pub thread: usize,
    /// Kernel thread id.
    pub tid: i32,
    /// `SCHED_FIFO` priority in effect (0 = `SCHED_OTHER`).
    pub priority: i32,
    /// Timer slack read back in the loop's thread.
    pub timer_slack_ns: Option<u64>,
    /// Each setting: asked for, in effect, detail.
    pub settings: Vec<RtSettingReport>,
    /// Every requested setting took effect.
    pub all_applied: bool,
    /// Deadlines of the loop (`count + skipped`).
    pub deadlines: u64,
    /// Wakes recorded.
    pub count: u64,
    /// Deadlines the ticker skipped.
    pub skipped: u64,
    /// Wakes at least one period late.
    pub late_over_period: u64,
    /// `late_over_period + skipped`.
    pub misses: u64,
    /// Wakes at least the budget late.
    pub over_budget: u64,
    /// Samples beyond the HDR range (clamped).
    pub clamped: u64,
    /// Smallest lateness.
    pub min_ns: u64,
    /// The last tick's lateness (cyclictest's `Act`).
    pub act_ns: u64,
    /// Mean lateness (beside the percentiles, never instead of them).
    pub avg_ns: f64,
    /// Largest lateness.
    pub max_ns: u64,
    /// The tick with the largest lateness.
    pub worst_tick: Option<u64>,
    /// Median.
    pub p50_ns: u64,
    /// 90th percentile.
    pub p90_ns: u64,
    /// 99th percentile.
    pub p99_ns: u64,
    /// 99.9th percentile.
    pub p999_ns: u64,
    /// This p99 over the reference configuration's.
    pub p99_ratio: f64,
    /// This max over the reference configuration's.
    pub max_ratio: f64,
    /// The 1 µs histogram.
    pub histogram: BucketHistogram,
    /// Wall time of the loop, s.
    pub elapsed_s: f64,
    /// CPU time of the loop's thread, s.
    pub cpu_s: f64,
    /// Hypervisor steal time of all CPUs during the loop, ms (10 ms resolution).
    pub steal_ms: Option<f64>,
}

/// The machine-readable result (`--json`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TickSummary {
    /// What was run (its fields sit at the top level of the JSON).
    #[serde(flatten)]
    pub info: TickRunInfo,
    /// The configuration the ratios divide by.
    pub reference: String,
    /// Per configuration, in run order.
    pub configs: Vec<ConfigSummary>,
}

impl ConfigRun {
    /// The figures, with ratios to `reference`'s p99 and max (ns).
    pub fn summary(&self, thread: usize, deadlines: u64, reference: (u64, u64)) -> ConfigSummary {
        let r = &self.recorder;
        let h = &r.hdr;
        let p99 = h.value_at_quantile(0.99);
        let ratio = |v: u64, base: u64| v as f64 / base.max(1) as f64;
        ConfigSummary {
            name: self.config.name.clone(),
            options: self
                .config
                .options
                .iter()
                .map(|o| o.name().to_owned())
                .collect(),
            loop_kind: self.config.loop_kind(),
            thread,
            tid: self.facts.tid,
            priority: self.facts.priority,
            timer_slack_ns: self.facts.timer_slack_ns,
            settings: self.facts.settings.clone(),
            all_applied: self
                .facts
                .settings
                .iter()
                .all(|s| s.applied || !s.requested),
            deadlines,
            count: r.count,
            skipped: r.skipped,
            late_over_period: r.late_over_period,
            misses: r.late_over_period + r.skipped,
            over_budget: r.over_budget,
            clamped: r.clamped,
            min_ns: if r.count == 0 { 0 } else { r.min_ns },
            act_ns: r.last_ns,
            avg_ns: if r.count == 0 {
                0.0
            } else {
                r.sum_ns as f64 / r.count as f64
            },
            max_ns: r.max_ns,
            worst_tick: r.worst_tick,
            p50_ns: h.value_at_quantile(0.5),
            p90_ns: h.value_at_quantile(0.9),
            p99_ns: p99,
            p999_ns: h.value_at_quantile(0.999),
            p99_ratio: ratio(p99, reference.0),
            max_ratio: ratio(r.max_ns, reference.1),
            histogram: BucketHistogram {
                bucket_ns: 1000,
                buckets: r.buckets.clone(),
                overflow: r.overflow,
                overflow_ticks: r.overflow_ticks.clone(),
            },
            elapsed_s: self.facts.elapsed_s,
            cpu_s: self.facts.cpu_s,
            steal_ms: self.facts.steal_ms,
        }
    }
}

impl TickReport {
    /// The configuration the ratios divide by: `baseline` if it ran, else the first.
    pub fn reference(&self) -> Option<&ConfigRun> {
        self.runs
            .iter()
            .find(|r| r.config.name == BASELINE)
            .or_else(|| self.runs.first())
    }

    /// Every figure, with the ratios.
    pub fn summary(&self) -> TickSummary {
        let reference = self.reference();
        let base = reference.map_or((1, 1), |r| {
            (r.recorder.hdr.value_at_quantile(0.99), r.recorder.max_ns)
        });
        TickSummary {
            info: self.info.clone(),
            reference: reference.map_or_else(String::new, |r| r.config.name.clone()),
            configs: self
                .runs
                .iter()
                .enumerate()
                .map(|(i, r)| r.summary(i, self.info.deadlines, base))
                .collect(),
        }
    }

    /// Writes `<dir>/tick-<configuration>.hlog` per configuration (lateness in ns).
    pub fn write_hlogs(&self, dir: &Path) -> Result<Vec<PathBuf>, TickError> {
        std::fs::create_dir_all(dir).map_err(|source| TickError::Io {
            what: format!("creating {}", dir.display()),
            source,
        })?;
        let mut written = Vec::with_capacity(self.runs.len());
        for r in &self.runs {
            let path = dir.join(hlog_file_name(&r.config.name));
            crate::hlog::write_interval_log(
                &path,
                &r.recorder.hdr,
                &format!(
                    "amt-hil rt-bench tick {}: wake-up lateness (ns) at {} Hz, {} wakes in one \
                     interval",
                    r.config.name, self.info.rate_hz, r.recorder.count
                ),
                &r.config.name,
                Duration::from_secs_f64(r.facts.elapsed_s.max(0.0)),
            )?;
            written.push(path);
        }
        Ok(written)
    }
}

/// The `.hlog` file of a configuration.
pub fn hlog_file_name(config: &str) -> String {
    format!("tick-{config}.hlog")
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

/// Whole µs, truncated, as cyclictest prints.
fn whole_us(ns: u64) -> u64 {
    ns / 1000
}

impl ConfigSummary {
    /// cyclictest's summary line: `T: 0 ( 1234) P:80 I:1000 C:  10000 Min:      3 Act:    5
    /// Avg:    4 Max:      40` (integer µs, truncated).
    pub fn cyclictest_line(&self, period_ns: u64) -> String {
        format!(
            "T:{:2} ({:5}) P:{:2} I:{} C:{:7} Min:{:7} Act:{:8} Avg:{:8} Max:{:8}",
            self.thread,
            self.tid,
            self.priority,
            whole_us(period_ns),
            self.count,
            whole_us(self.min_ns),
            whole_us(self.act_ns),
            (self.avg_ns / 1e3).floor() as u64,
            whole_us(self.max_ns),
        )
    }

    /// The requested settings and whether each took effect, for the terminal.
    pub fn settings_line(&self) -> String {
        let requested: Vec<String> = self
            .settings
            .iter()
            .filter(|s| s.requested)
            .map(|s| {
                if s.applied {
                    format!("{} ok ({})", s.name, s.detail)
                } else {
                    format!("{} NOT APPLIED ({})", s.name, s.detail)
                }
            })
            .collect();
        format!(
            "{}: {}; loop {}, {} priority {}, timer slack {} ns",
            self.name,
            if requested.is_empty() {
                "nothing requested".to_owned()
            } else {
                requested.join(", ")
            },
            match self.loop_kind {
                LoopKind::Ticker => "hil_rt::Ticker",
                LoopKind::Nanosleep => "plain clock_nanosleep",
            },
            if self.priority > 0 {
                "SCHED_FIFO"
            } else {
                "SCHED_OTHER"
            },
            self.priority,
            self.timer_slack_ns
                .map_or_else(|| "?".to_owned(), |v| v.to_string()),
        )
    }
}

impl TickSummary {
    /// What was run, then per configuration its settings line and cyclictest's summary line.
    pub fn header(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "tick: {} Hz (period {:.1} us), {} s = {} deadlines per configuration, {} \
             configurations one after the other",
            self.info.rate_hz,
            us(self.info.period_ns),
            self.info.duration_s,
            self.info.deadlines,
            self.configs.len()
        );
        let _ = writeln!(
            out,
            "lateness = wake - deadline on CLOCK_MONOTONIC, deadlines start + k * period \
             (clock_nanosleep TIMER_ABSTIME); miss = a wake >= 1 period late or a skipped \
             deadline; budget {:.1} us",
            us(self.info.budget_ns)
        );
        let throttling = match (self.info.sched_rt_runtime_us, self.info.sched_rt_period_us) {
            (Some(rt), Some(p)) if rt < 0 || rt >= p => "off".to_owned(),
            (Some(rt), Some(p)) => {
                format!("on: FIFO may run {rt} of every {p} us, a 100 % spinner is frozen the rest")
            }
            _ => "unknown".to_owned(),
        };
        let _ = writeln!(
            out,
            "pin: cpu {}; fifo: priority {}; spin: margin {:.1} us; RT throttling {}; load \
             average at the start {}",
            self.info.cpu,
            self.info.fifo_priority,
            us(self.info.spin_ns),
            throttling,
            self.info.loadavg.as_deref().unwrap_or("?")
        );
        for c in &self.configs {
            let _ = writeln!(out, "{}", c.settings_line());
            let _ = writeln!(out, "{}", c.cyclictest_line(self.info.period_ns));
        }
        out
    }

    /// The comparison table (µs) with the misses and the ratios to the reference.
    pub fn table(&self) -> String {
        let mut out = String::new();
        let width = self
            .configs
            .iter()
            .map(|c| c.name.len())
            .max()
            .unwrap_or(0)
            .max("lateness [us]".len());
        let _ = writeln!(
            out,
            "{:<width$} | {:>8} {:>5} | {:>7} {:>7} {:>7} {:>7} {:>7} {:>8} | {:>6} {:>7} {:>8} | \
             {:>8} {:>8} | {:>5} {:>5} | applied",
            "lateness [us]",
            "count",
            "skip",
            "min",
            "p50",
            "p90",
            "p99",
            "p99.9",
            "max",
            "misses",
            ">budget",
            "overflow",
            "p99/ref",
            "max/ref",
            "cpu %",
            "steal",
        );
        for c in &self.configs {
            let cpu_pct = if c.elapsed_s > 0.0 {
                100.0 * c.cpu_s / c.elapsed_s
            } else {
                0.0
            };
            let _ = writeln!(
                out,
                "{:<width$} | {:>8} {:>5} | {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>8.1} | \
                 {:>6} {:>7} {:>8} | {:>7.2}x {:>7.2}x | {:>5.1} {:>5} | {}",
                c.name,
                c.count,
                c.skipped,
                us(c.min_ns),
                us(c.p50_ns),
                us(c.p90_ns),
                us(c.p99_ns),
                us(c.p999_ns),
                us(c.max_ns),
                c.misses,
                c.over_budget,
                c.histogram.overflow,
                c.p99_ratio,
                c.max_ratio,
                cpu_pct,
                c.steal_ms
                    .map_or_else(|| "?".to_owned(), |v| format!("{v:.0}")),
                if c.all_applied { "yes" } else { "NO" },
            );
        }
        let _ = writeln!(
            out,
            "misses = wakes >= {:.0} us late + skipped deadlines; >budget = wakes >= {:.1} us \
             late; overflow = wakes >= {} us (past the histogram); ref = {}; cpu % = the \
             loop thread's CPU time over its wall time; steal = ms the hypervisor took from \
             this VM's CPUs meanwhile",
            us(self.info.period_ns),
            us(self.info.budget_ns),
            self.info.histogram_us,
            self.reference
        );
        out
    }

    /// The histograms as text in the manner of cyclictest's `-h` output: one row per µs,
    /// one column per configuration, then totals, min/avg/max and the overflows.
    pub fn histogram_text(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "# rt-bench tick: wake-up lateness at {} Hz, 1 us buckets, one column per \
             configuration",
            self.info.rate_hz
        );
        let names: Vec<&str> = self.configs.iter().map(|c| c.name.as_str()).collect();
        let _ = writeln!(out, "# Configurations: {}", names.join(" "));
        let _ = writeln!(out, "# Histogram");
        for i in 0..self.info.histogram_us {
            let _ = write!(out, "{i:06}");
            for c in &self.configs {
                let n = c.histogram.buckets.get(i).copied().unwrap_or(0);
                let _ = write!(out, " {n:06}");
            }
            out.push('\n');
        }
        let row = |out: &mut String, label: &str, f: &dyn Fn(&ConfigSummary) -> String| {
            let _ = write!(out, "# {label}:");
            for c in &self.configs {
                let _ = write!(out, " {}", f(c));
            }
            out.push('\n');
        };
        row(&mut out, "Total", &|c| format!("{:09}", c.count));
        row(&mut out, "Min Latencies", &|c| {
            format!("{:05}", whole_us(c.min_ns))
        });
        row(&mut out, "Avg Latencies", &|c| {
            format!("{:05}", (c.avg_ns / 1e3).floor() as u64)
        });
        row(&mut out, "Max Latencies", &|c| {
            format!("{:05}", whole_us(c.max_ns))
        });
        row(&mut out, "Histogram Overflows", &|c| {
            format!("{:05}", c.histogram.overflow)
        });
        let _ = writeln!(out, "# Histogram Overflow at cycle number:");
        for c in &self.configs {
            let ticks: Vec<String> = c
                .histogram
                .overflow_ticks
                .iter()
                .map(|t| t.to_string())
                .collect();
            let more = c
                .histogram
                .overflow
                .saturating_sub(c.histogram.overflow_ticks.len() as u64);
            let _ = writeln!(
                out,
                "# Thread {} ({}):{}{}",
                c.thread,
                c.name,
                ticks.iter().fold(String::new(), |acc, t| acc + " " + t),
                if more > 0 {
                    format!(" # {more} others")
                } else {
                    String::new()
                }
            );
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use hil_rt::{Clock, ManualClock};

    use super::*;

    fn recorder(period: u64, budget: u64, hist_us: usize) -> LatenessRecorder {
        LatenessRecorder::new(period, budget, hist_us).unwrap()
    }

    #[test]
    fn configurations_parse_in_canonical_order_and_bad_ones_are_refused() {
        let c = TickConfig::parse("pin+fifo").unwrap();
        assert_eq!(c.name, "pin+fifo");
        assert_eq!(c.options, [TickOption::Pin, TickOption::Fifo]);
        assert_eq!(c.loop_kind(), LoopKind::Ticker);
        let o = c.rt_options(1, 80);
        assert_eq!(o.fifo_priority, Some(80));
        assert_eq!(o.cpu, Some(1));
        assert!(!o.mlockall && !o.cpu_dma_latency_zero && !o.min_timer_slack);

        assert!(TickConfig::parse("baseline").unwrap().options.is_empty());
        let all = TickConfig::parse("all").unwrap();
        assert_eq!(all.options.len(), 6);
        assert!(all.has(TickOption::Spin) && !all.has(TickOption::Nanosleep));
        let o = all.rt_options(0, 50);
        assert!(o.mlockall && o.cpu_dma_latency_zero && o.min_timer_slack);
        assert_eq!((o.fifo_priority, o.cpu), (Some(50), Some(0)));
        assert_eq!(
            TickConfig::parse("nanosleep+spin").unwrap().loop_kind(),
            LoopKind::Nanosleep
        );
        let floor = TickConfig::parse("nanosleep+all").unwrap();
        assert_eq!(floor.options.len(), 7);
        assert_eq!(floor.loop_kind(), LoopKind::Nanosleep);

        for bad in [
            "",
            "turbo",
            "fifo+fifo",
            "all+pin",
            "baseline+spin",
            "fifo+",
        ] {
            assert!(TickConfig::parse(bad).is_err(), "{bad:?} accepted");
        }
        // Same options under two names would run twice and collide in nothing useful.
        assert!(parse_configs(&["fifo+pin", "pin+fifo"]).is_err());
        assert!(parse_configs::<&str>(&[]).is_err());
        let default: Vec<&str> = DEFAULT_CONFIGS.split(',').collect();
        assert_eq!(parse_configs(&default).unwrap().len(), 8);
    }

    #[test]
    fn settings_validation_refuses_what_cannot_be_measured() {
        let ok = TickSettings::new().unwrap();
        ok.validate().unwrap();
        assert_eq!(ok.period_ns(), 1_000_000);
        assert_eq!(ok.deadlines(), 10_000);
        assert_eq!(ok.budget_ns(), 200_000);
        let mut s = ok.clone();
        s.spin_ns = 1_000_000;
        assert!(s.validate().is_err());
        let mut s = ok.clone();
        s.duration_s = 0.0001;
        assert!(s.validate().is_err());
        let mut s = ok.clone();
        s.rate_hz = 0.0;
        assert!(s.validate().is_err());
        let mut s = ok.clone();
        s.fifo_priority = 0;
        assert!(s.validate().is_err());
        let mut s = ok.clone();
        s.histogram_us = 0;
        assert!(s.validate().is_err());
        let mut s = ok;
        s.budget_ns = Some(0);
        assert!(s.validate().is_err());
    }

    #[test]
    fn recorder_buckets_overflow_misses_and_exact_extremes() {
        let mut r = recorder(1_000_000, 200_000, 10);
        // 0, 999 ns -> bucket 0; 1 us -> 1; 9.999 us -> 9; 10 us and more -> overflow.
        for (tick, lateness) in [0, 999, 1_000, 9_999, 10_000, 250_000, 1_000_000, 3_000]
            .into_iter()
            .enumerate()
        {
            r.record(tick as u64, lateness);
        }
        r.skip(2);
        assert_eq!(r.count(), 8);
        assert_eq!(r.buckets()[0], 2);
        assert_eq!(r.buckets()[1], 1);
        assert_eq!(r.buckets()[3], 1);
        assert_eq!(r.buckets()[9], 1);
        assert_eq!(r.overflow(), 3);
        assert_eq!(r.buckets().iter().sum::<u64>() + r.overflow(), r.count());
        assert_eq!(r.overflow_ticks, [4, 5, 6]);
        assert_eq!(r.hdr().len(), 8);

        let run = ConfigRun {
            config: TickConfig::parse("baseline").unwrap(),
            recorder: r,
            facts: facts(),
        };
        let s = run.summary(0, 10, (1, 1));
        assert_eq!((s.count, s.skipped, s.deadlines), (8, 2, 10));
        assert_eq!(s.late_over_period, 1);
        assert_eq!(s.misses, 3);
        assert_eq!(s.over_budget, 2);
        assert_eq!((s.min_ns, s.max_ns, s.act_ns), (0, 1_000_000, 3_000));
        assert_eq!(s.worst_tick, Some(6));
        let mean = (999 + 1_000 + 9_999 + 10_000 + 250_000 + 1_000_000 + 3_000) as f64 / 8.0;
        assert!((s.avg_ns - mean).abs() < 1e-9);
        assert!(s.p50_ns <= s.p90_ns && s.p90_ns <= s.p99_ns && s.p99_ns <= s.p999_ns);
    }

    #[test]
    fn more_overflows_than_kept_are_all_counted_without_growing_the_list() {
        let mut r = recorder(1_000, 100, 1);
        let cap = r.overflow_ticks.capacity();
        for t in 0..(MAX_OVERFLOW_TICKS as u64 + 10) {
            r.record(t, 5_000);
        }
        assert_eq!(r.overflow(), MAX_OVERFLOW_TICKS as u64 + 10);
        assert_eq!(r.overflow_ticks.len(), MAX_OVERFLOW_TICKS);
        assert_eq!(r.overflow_ticks.capacity(), cap);
    }

    fn facts() -> ThreadFacts {
        ThreadFacts {
            tid: 4321,
            priority: 80,
            timer_slack_ns: Some(1),
            settings: vec![RtSettingReport {
                name: "sched_fifo".to_owned(),
                requested: true,
                applied: false,
                detail: "EPERM".to_owned(),
            }],
            elapsed_s: 1.0,
            cpu_s: 0.1,
            steal_ms: Some(20.0),
        }
    }

    fn report(runs: Vec<ConfigRun>) -> TickReport {
        TickReport {
            info: TickRunInfo {
                rate_hz: 1000.0,
                period_ns: 1_000_000,
                duration_s: 0.01,
                deadlines: 10,
                budget_ns: 200_000,
                histogram_us: 5,
                spin_ns: 100_000,
                cpu: 1,
                fifo_priority: 80,
                sched_rt_runtime_us: Some(950_000),
                sched_rt_period_us: Some(1_000_000),
                loadavg: Some("0.50 0.40 0.30".to_owned()),
            },
            runs,
        }
    }

    fn run_with(name: &str, lateness: &[u64]) -> ConfigRun {
        let mut r = recorder(1_000_000, 200_000, 5);
        for (t, &l) in lateness.iter().enumerate() {
            r.record(t as u64, l);
        }
        ConfigRun {
            config: TickConfig::parse(name).unwrap(),
            recorder: r,
            facts: facts(),
        }
    }

    #[test]
    fn ratios_divide_by_the_baseline_wherever_it_ran() {
        let rep = report(vec![
            run_with("fifo", &[1_000, 2_000, 3_000]),
            run_with("baseline", &[10_000, 20_000, 40_000]),
        ]);
        let s = rep.summary();
        assert_eq!(s.reference, "baseline");
        let fifo = &s.configs[0];
        assert_eq!(fifo.thread, 0);
        assert!((fifo.max_ratio - 3_000.0 / 40_000.0).abs() < 1e-3);
        assert!(fifo.p99_ratio < 1.0);
        assert_eq!(s.configs[1].max_ratio, 1.0);
        assert_eq!(s.configs[1].p99_ratio, 1.0);
        // Without a baseline the first configuration is the reference.
        let s = report(vec![run_with("pin", &[5_000]), run_with("spin", &[500])]).summary();
        assert_eq!(s.reference, "pin");
        assert!(!s.configs[1].all_applied);
    }

    #[test]
    fn summary_line_has_cyclictests_layout() {
        let s = report(vec![run_with("baseline", &[3_400, 40_900, 5_999])]).summary();
        let line = s.configs[0].cyclictest_line(1_000_000);
        assert_eq!(
            line,
            "T: 0 ( 4321) P:80 I:1000 C:      3 Min:      3 Act:       5 Avg:      16 Max:      40"
        );
        let header = s.header();
        assert!(header.contains(&line), "{header}");
        assert!(
            header.contains("sched_fifo NOT APPLIED (EPERM)"),
            "{header}"
        );
        assert!(header.contains("RT throttling on"), "{header}");
        let table = s.table();
        assert!(table.lines().any(|l| l.starts_with("baseline ")), "{table}");
    }

    #[test]
    fn histogram_text_has_one_row_per_bucket_and_the_totals() {
        let s = report(vec![
            run_with("baseline", &[0, 1_500, 7_000]),
            run_with("spin", &[100, 200]),
        ])
        .summary();
        let text = s.histogram_text();
        let rows: Vec<&str> = text.lines().filter(|l| !l.starts_with('#')).collect();
        assert_eq!(rows.len(), 5);
        assert_eq!(rows[0], "000000 000001 000002");
        assert_eq!(rows[1], "000001 000001 000000");
        assert!(text.contains("# Total: 000000003 000000002"), "{text}");
        assert!(
            text.contains("# Histogram Overflows: 00001 00000"),
            "{text}"
        );
        assert!(text.contains("# Thread 0 (baseline): 2\n"), "{text}");
    }

    #[test]
    fn steal_time_is_read_from_the_cpu_line_of_proc_stat() {
        let stat = "cpu  447049 0 33623 34486 418 0 175 2235 0 0\n\
                    cpu0 221874 0 16528 19272 178 0 24 1114 0 0\n";
        assert_eq!(parse_steal_ms(stat, 100), Some(22_350.0));
        assert_eq!(parse_steal_ms("cpu0 1 2 3 4 5 6 7 8\n", 100), None);
        assert_eq!(parse_steal_ms("cpu  1 2 3\n", 100), None);
        assert_eq!(parse_steal_ms(stat, 0), None);
    }

    #[test]
    fn summary_survives_a_json_round_trip() {
        let s = report(vec![run_with("baseline", &[1, 2, 3])]).summary();
        let text = serde_json::to_string(&s).unwrap();
        let back: TickSummary = serde_json::from_str(&text).unwrap();
        assert_eq!(back, s);
    }

    #[test]
    fn ticker_loop_on_a_manual_clock_records_every_deadline_on_time() {
        let clock = ManualClock::new(0);
        let mut ticker = Ticker::on_clock(clock.clone(), 1_000, 0);
        let mut r = recorder(1_000, 200, 10);
        ticker_loop(&mut ticker, 50, &mut r);
        assert_eq!((r.count(), r.skipped()), (50, 0));
        assert_eq!(r.buckets()[0], 50);
        assert_eq!(clock.now_ns(), 50_000);
    }

    /// A clock that jumps ahead once, at a chosen reading: a stall of the loop.
    struct StallClock {
        inner: ManualClock,
        readings: std::cell::Cell<u64>,
        stall_at: u64,
        stall_ns: u64,
    }

    impl Clock for StallClock {
        fn now_ns(&self) -> u64 {
            let n = self.readings.get() + 1;
            self.readings.set(n);
            if n == self.stall_at {
                self.inner.advance(self.stall_ns);
            }
            self.inner.now_ns()
        }
    }

    impl WaitClock for StallClock {
        fn sleep_until_ns(&self, deadline_ns: u64) {
            if self.inner.now_ns() < deadline_ns {
                self.inner.set(deadline_ns);
            }
        }
        fn spin_until_ns(&self, deadline_ns: u64) -> u64 {
            self.sleep_until_ns(deadline_ns);
            self.now_ns()
        }
    }

    #[test]
    fn a_stalled_ticker_loop_accounts_for_every_deadline() {
        let clock = StallClock {
            inner: ManualClock::new(0),
            readings: std::cell::Cell::new(0),
            stall_at: 10,
            stall_ns: 3_500,
        };
        let mut ticker = Ticker::on_clock(clock, 1_000, 0);
        let mut r = recorder(1_000, 200, 10);
        ticker_loop(&mut ticker, 20, &mut r);
        assert_eq!(r.count() + r.skipped(), 20);
        assert!(r.skipped() > 0, "{r:?}");
        assert!(r.late_over_period > 0 || r.over_budget > 0, "{r:?}");

        // A stall at the very end: the skipped deadlines past the run are not counted.
        let clock = StallClock {
            inner: ManualClock::new(0),
            readings: std::cell::Cell::new(0),
            stall_at: 8,
            stall_ns: 50_000,
        };
        let mut ticker = Ticker::on_clock(clock, 1_000, 0);
        let mut r = recorder(1_000, 200, 10);
        ticker_loop(&mut ticker, 5, &mut r);
        assert_eq!(r.count() + r.skipped(), 5, "{r:?}");
    }

    #[test]
    fn nanosleep_loop_never_skips_and_catches_up_after_a_stall() {
        let clock = StallClock {
            inner: ManualClock::new(0),
            readings: std::cell::Cell::new(0),
            stall_at: 6,
            stall_ns: 2_500,
        };
        let mut r = recorder(1_000, 200, 10);
        nanosleep_loop(&clock, 1_000, 100, 20, &mut r);
        assert_eq!((r.count(), r.skipped()), (20, 0));
        // The stalled tick is 2.5 periods late, the next ones 1.5 and 0.5.
        assert_eq!(r.max_ns, 2_500);
        assert_eq!(r.late_over_period, 2);
    }
}
