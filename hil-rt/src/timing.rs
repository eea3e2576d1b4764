//! Deadline accounting: per-tick latency histograms and the causes of deadline misses.
//!
//! Five quantities are recorded per tick, all in ns on `CLOCK_MONOTONIC` (system-wide, so
//! differences across the two processes are meaningful):
//!
//! | metric | from | to |
//! |---|---|---|
//! | `wake_lateness` | plant tick deadline | plant thread running |
//! | `state_transport` | plant publishes state | controller has it |
//! | `compute` | controller has state | controller has the command |
//! | `command_transport` | controller publishes command | plant has it |
//! | `turnaround` | plant publishes state | plant has the command |
//!
//! A deadline miss (no answer to the state in time) is attributed to one cause, checked in
//! this order: the controller's compute time exceeded its budget; the plant woke up late
//! enough to eat the controller's window; otherwise transport (which includes the controller
//! thread's own wake-up). A miss whose command never arrives is counted as `no_command`.
//!
//! Recording never allocates: the histograms are sized at construction and values beyond
//! their range are clamped to the top and counted.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use hdrhistogram::Histogram;
use hdrhistogram::serialization::V2Serializer;
use hdrhistogram::serialization::interval_log::IntervalLogWriterBuilder;

/// Largest value a histogram holds, ns (10 s: anything longer is a stall, clamped).
pub const HISTOGRAM_MAX_NS: u64 = 10_000_000_000;
/// Significant decimal digits kept by the histograms.
pub const HISTOGRAM_SIGFIG: u8 = 3;

/// One of the recorded latencies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
#[repr(usize)]
pub enum Metric {
    /// Plant tick deadline → plant thread running.
    WakeLateness = 0,
    /// Plant publish → controller receive.
    StateTransport = 1,
    /// Controller receive → controller publish (the control law).
    Compute = 2,
    /// Controller publish → plant receive.
    CommandTransport = 3,
    /// Plant publish → plant receive of the answer.
    Turnaround = 4,
}

/// All metrics in report order.
pub const METRICS: [Metric; 5] = [
    Metric::WakeLateness,
    Metric::StateTransport,
    Metric::Compute,
    Metric::CommandTransport,
    Metric::Turnaround,
];

impl Metric {
    /// snake_case name for reports and `.hlog` file names.
    pub fn name(self) -> &'static str {
        match self {
            Metric::WakeLateness => "wake_lateness",
            Metric::StateTransport => "state_transport",
            Metric::Compute => "compute",
            Metric::CommandTransport => "command_transport",
            Metric::Turnaround => "turnaround",
        }
    }
}

/// Why a deadline was missed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
#[repr(usize)]
pub enum MissCause {
    /// The controller's compute time exceeded its budget.
    ComputeOverBudget = 0,
    /// The plant woke up later than its lateness budget, so the state went out late.
    LateWakeup = 1,
    /// Neither of the above: the time went into transport (including the controller's
    /// wake-up on the state).
    Transport = 2,
    /// The answer never arrived (controller gone or silent).
    NoCommand = 3,
}

/// All causes in report order.
pub const MISS_CAUSES: [MissCause; 4] = [
    MissCause::ComputeOverBudget,
    MissCause::LateWakeup,
    MissCause::Transport,
    MissCause::NoCommand,
];

impl MissCause {
    /// snake_case name for reports.
    pub fn name(self) -> &'static str {
        match self {
            MissCause::ComputeOverBudget => "compute_over_budget",
            MissCause::LateWakeup => "late_wakeup",
            MissCause::Transport => "transport",
            MissCause::NoCommand => "no_command",
        }
    }
}

/// Budgets that decide the cause of a miss.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DeadlineBudget {
    /// The controller's compute budget, ns.
    pub compute_ns: u64,
    /// Plant wake-up lateness beyond which a miss counts as a late wake-up, ns.
    pub wake_lateness_ns: u64,
}

impl DeadlineBudget {
    /// The cause of a miss whose late answer reported `compute_ns`, given the plant's wake-up
    /// lateness on the tick that published the state.
    pub fn classify(&self, compute_ns: u64, wake_lateness_ns: u64) -> MissCause {
        if compute_ns > self.compute_ns {
            MissCause::ComputeOverBudget
        } else if wake_lateness_ns > self.wake_lateness_ns {
            MissCause::LateWakeup
        } else {
            MissCause::Transport
        }
    }
}

/// Errors of the timing statistics.
#[derive(Debug, thiserror::Error)]
pub enum TimingError {
    /// The histogram could not be created (bad bounds).
    #[error("cannot create a histogram: {0}")]
    Create(#[from] hdrhistogram::CreationError),
    /// Writing an `.hlog` failed.
    #[error("writing {path}: {message}")]
    Hlog {
        /// The file being written.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// Percentiles and counts of one metric, ns.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct MetricSummary {
    /// Metric name.
    pub name: &'static str,
    /// Samples recorded.
    pub count: u64,
    /// Median, ns.
    pub p50_ns: u64,
    /// 90th percentile, ns.
    pub p90_ns: u64,
    /// 99th percentile, ns.
    pub p99_ns: u64,
    /// 99.9th percentile, ns.
    pub p999_ns: u64,
    /// Largest sample, ns.
    pub max_ns: u64,
    /// Mean, ns.
    pub mean_ns: f64,
}

/// The `deadline` section of a report.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct DeadlineSummary {
    /// Ticks accounted.
    pub ticks: u64,
    /// Ticks on which the plant expected an answer.
    pub commands_due: u64,
    /// Deadline misses (answer not there in time).
    pub misses: u64,
    /// `misses / commands_due` (0 when nothing was due).
    pub miss_rate: f64,
    /// Misses per cause, in [`MISS_CAUSES`] order.
    pub causes: [(&'static str, u64); 4],
    /// Samples clamped to the histogram range.
    pub clamped_samples: u64,
    /// Per-metric percentiles, in [`METRICS`] order (metrics without samples included).
    pub metrics: Vec<MetricSummary>,
}

/// Histograms and miss counters of one run.
#[derive(Debug, Clone)]
pub struct TimingStats {
    histograms: [Histogram<u64>; 5],
    ticks: u64,
    commands_due: u64,
    misses: u64,
    causes: [u64; 4],
    clamped: u64,
}

impl TimingStats {
    /// Empty statistics with histograms covering 1 ns ..= [`HISTOGRAM_MAX_NS`].
    pub fn new() -> Result<Self, TimingError> {
        let make = || Histogram::<u64>::new_with_bounds(1, HISTOGRAM_MAX_NS, HISTOGRAM_SIGFIG);
        Ok(Self {
            histograms: [make()?, make()?, make()?, make()?, make()?],
            ticks: 0,
            commands_due: 0,
            misses: 0,
            causes: [0; 4],
            clamped: 0,
        })
    }

    /// Records one sample of `metric`, ns. Allocation-free; out-of-range values are clamped.
    pub fn record(&mut self, metric: Metric, value_ns: u64) {
        let clamped = value_ns.min(HISTOGRAM_MAX_NS);
        if clamped != value_ns {
            self.clamped += 1;
        }
        if let Some(h) = self.histograms.get_mut(metric as usize) {
            // Cannot fail: the value is within the bounds given at construction.
            if h.record(clamped).is_err() {
                self.clamped += 1;
            }
        }
    }

    /// Counts a tick; `command_due` says whether an answer was expected on it.
    pub fn count_tick(&mut self, command_due: bool) {
        self.ticks += 1;
        if command_due {
            self.commands_due += 1;
        }
    }

    /// Counts a deadline miss whose cause is not known yet (the answer may still arrive).
    pub fn count_miss(&mut self) {
        self.misses += 1;
    }

    /// Attributes one counted miss to `cause`.
    pub fn attribute(&mut self, cause: MissCause) {
        if let Some(c) = self.causes.get_mut(cause as usize) {
            *c += 1;
        }
    }

    /// Deadline misses counted.
    pub fn misses(&self) -> u64 {
        self.misses
    }

    /// Misses attributed to `cause`.
    pub fn misses_by(&self, cause: MissCause) -> u64 {
        self.causes.get(cause as usize).copied().unwrap_or(0)
    }

    /// The histogram of `metric`.
    pub fn histogram(&self, metric: Metric) -> &Histogram<u64> {
        // `Metric` discriminants are 0..5, the array's indices.
        match self.histograms.get(metric as usize) {
            Some(h) => h,
            None => &self.histograms[0],
        }
    }

    /// Adds another run's (or process's) histograms and counters to these.
    pub fn merge(&mut self, other: &TimingStats) {
        for (mine, theirs) in self.histograms.iter_mut().zip(other.histograms.iter()) {
            if mine.add(theirs).is_err() {
                self.clamped += theirs.len();
            }
        }
        self.ticks += other.ticks;
        self.commands_due += other.commands_due;
        self.misses += other.misses;
        for (mine, theirs) in self.causes.iter_mut().zip(other.causes.iter()) {
            *mine += theirs;
        }
        self.clamped += other.clamped;
    }

    /// Percentiles, counts and miss causes.
    pub fn summary(&self) -> DeadlineSummary {
        let metrics = METRICS
            .iter()
            .map(|&m| {
                let h = self.histogram(m);
                let empty = h.is_empty();
                let q = |p: f64| if empty { 0 } else { h.value_at_quantile(p) };
                MetricSummary {
                    name: m.name(),
                    count: h.len(),
                    p50_ns: q(0.50),
                    p90_ns: q(0.90),
                    p99_ns: q(0.99),
                    p999_ns: q(0.999),
                    max_ns: if empty { 0 } else { h.max() },
                    mean_ns: if empty { 0.0 } else { h.mean() },
                }
            })
            .collect();
        let causes = MISS_CAUSES.map(|c| (c.name(), self.misses_by(c)));
        DeadlineSummary {
            ticks: self.ticks,
            commands_due: self.commands_due,
            misses: self.misses,
            miss_rate: if self.commands_due == 0 {
                0.0
            } else {
                self.misses as f64 / self.commands_due as f64
            },
            causes,
            clamped_samples: self.clamped,
            metrics,
        }
    }

    /// Writes one `.hlog` per metric that has samples into `dir` as `<prefix><metric>.hlog`
    /// (values in ns;
    /// the max column is divided by 1000, i.e. µs). Standard HdrHistogram tools read them,
    /// e.g. `HistogramLogProcessor -i turnaround.hlog -outputValueUnitRatio 1000`.
    pub fn write_hlogs(
        &self,
        dir: &Path,
        prefix: &str,
        run_duration_s: f64,
    ) -> Result<Vec<PathBuf>, TimingError> {
        let mut written = Vec::with_capacity(METRICS.len());
        for m in METRICS {
            if self.histogram(m).is_empty() {
                continue;
            }
            let path = dir.join(format!("{prefix}{}.hlog", m.name()));
            let err = |message: String| TimingError::Hlog {
                path: path.clone(),
                message,
            };
            let mut bytes = Vec::new();
            {
                let mut serializer = V2Serializer::new();
                let mut writer = IntervalLogWriterBuilder::new()
                    .add_comment(&format!(
                        "amt-hil {} (ns), whole run in one interval",
                        m.name()
                    ))
                    .with_start_time(std::time::SystemTime::now())
                    .with_base_time(std::time::SystemTime::now())
                    .with_max_value_divisor(1000.0)
                    .begin_log_with(&mut bytes, &mut serializer)
                    .map_err(|e| err(e.to_string()))?;
                let duration = std::time::Duration::from_secs_f64(run_duration_s.max(0.0));
                writer
                    .write_histogram(
                        self.histogram(m),
                        std::time::Duration::ZERO,
                        duration,
                        hdrhistogram::serialization::interval_log::Tag::new(m.name()),
                    )
                    .map_err(|e| err(format!("{e:?}")))?;
            }
            std::fs::write(&path, &bytes).map_err(|e| err(e.to_string()))?;
            written.push(path);
        }
        Ok(written)
    }
}

impl DeadlineSummary {
    /// The summary as a fixed-width text table (µs), for the terminal.
    pub fn table(&self) -> String {
        let mut out = String::new();
        let us = |ns: u64| ns as f64 / 1000.0;
        let _ = writeln!(
            out,
            "{:<18} {:>9} {:>9} {:>9} {:>9} {:>9} {:>10}",
            "metric [us]", "count", "p50", "p90", "p99", "p99.9", "max"
        );
        for m in &self.metrics {
            let _ = writeln!(
                out,
                "{:<18} {:>9} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>10.1}",
                m.name,
                m.count,
                us(m.p50_ns),
                us(m.p90_ns),
                us(m.p99_ns),
                us(m.p999_ns),
                us(m.max_ns)
            );
        }
        let _ = writeln!(
            out,
            "ticks {}  commands due {}  deadline misses {} ({:.4} %)",
            self.ticks,
            self.commands_due,
            self.misses,
            self.miss_rate * 100.0
        );
        let causes: Vec<String> = self
            .causes
            .iter()
            .map(|(name, n)| format!("{name} {n}"))
            .collect();
        let _ = writeln!(out, "miss causes: {}", causes.join(", "));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use base64::Engine as _;
    use hdrhistogram::serialization::Deserializer;
    use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};

    #[test]
    fn percentiles_follow_the_recorded_distribution() {
        let mut stats = TimingStats::new().unwrap();
        for v in 1..=10_000_u64 {
            stats.record(Metric::Compute, v * 100);
        }
        let s = stats.summary();
        let compute = &s.metrics[Metric::Compute as usize];
        assert_eq!(compute.count, 10_000);
        // 3 significant digits: within 0.1 % of the exact order statistic.
        let close = |got: u64, want: u64| (got as f64 - want as f64).abs() <= want as f64 * 1e-3;
        assert!(close(compute.p50_ns, 500_000), "{}", compute.p50_ns);
        assert!(close(compute.p99_ns, 990_000), "{}", compute.p99_ns);
        assert!(close(compute.max_ns, 1_000_000), "{}", compute.max_ns);
        assert_eq!(s.metrics[Metric::Turnaround as usize].count, 0);
    }

    #[test]
    fn miss_causes_are_attributed_in_order() {
        let budget = DeadlineBudget {
            compute_ns: 500_000,
            wake_lateness_ns: 200_000,
        };
        assert_eq!(
            budget.classify(600_000, 900_000),
            MissCause::ComputeOverBudget
        );
        assert_eq!(budget.classify(100_000, 300_000), MissCause::LateWakeup);
        assert_eq!(budget.classify(100_000, 10_000), MissCause::Transport);
        let mut stats = TimingStats::new().unwrap();
        for _ in 0..4 {
            stats.count_tick(true);
        }
        stats.count_miss();
        stats.attribute(MissCause::Transport);
        let s = stats.summary();
        assert_eq!(s.misses, 1);
        assert_eq!(s.miss_rate, 0.25);
        assert_eq!(s.causes[2], ("transport", 1));
        assert!(s.table().contains("transport 1"));
    }

    #[test]
    fn huge_values_are_clamped_and_counted() {
        let mut stats = TimingStats::new().unwrap();
        stats.record(Metric::Turnaround, u64::MAX);
        assert_eq!(stats.summary().clamped_samples, 1);
        assert_eq!(stats.histogram(Metric::Turnaround).len(), 1);
    }

    #[test]
    fn hlog_files_parse_back_to_the_same_histogram() {
        let mut stats = TimingStats::new().unwrap();
        for v in [1_000_u64, 2_000, 3_000, 50_000, 1_000_000] {
            stats.record(Metric::Turnaround, v);
        }
        let dir = std::env::temp_dir().join(format!("hil-rt-hlog-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let files = stats.write_hlogs(&dir, "plant-", 2.5).unwrap();
        assert_eq!(files.len(), 1, "only metrics with samples get a file");
        let turnaround = dir.join("plant-turnaround.hlog");
        let bytes = std::fs::read(&turnaround).unwrap();
        let mut found = 0;
        for entry in IntervalLogIterator::new(&bytes) {
            if let Ok(LogEntry::Interval(ilh)) = entry {
                assert_eq!(ilh.tag().map(|t| t.as_str()), Some("turnaround"));
                assert_eq!(ilh.duration(), std::time::Duration::from_secs_f64(2.5));
                let raw = base64::engine::general_purpose::STANDARD
                    .decode(ilh.encoded_histogram())
                    .unwrap();
                let h: Histogram<u64> = Deserializer::new()
                    .deserialize(&mut std::io::Cursor::new(raw))
                    .unwrap();
                assert_eq!(h.len(), 5);
                assert_eq!(h.max(), stats.histogram(Metric::Turnaround).max());
                found += 1;
            }
        }
        assert_eq!(found, 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
