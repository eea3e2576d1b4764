//! `rt-bench ipc`: the round trip of one plant-shaped exchange between two processes.
//!
//! The plant side sends a [`PlantState`]-sized message (192 bytes) and waits for the
//! [`ActuatorCommand`]-sized answer (120 bytes) from an echo process; the time from just
//! before the send to the matching answer in hand, on `CLOCK_MONOTONIC`, is one sample.
//! Four transports are timed in one run, one after the other with the same sample count,
//! each against a fresh echo process (this executable re-run with the hidden
//! [`ECHO_SUBCOMMAND`]):
//!
//! - [`Transport::Iceoryx2BusyPoll`]: the project's own ports (`hil_rt::ipc::PlantPorts`
//!   and `CtrlPorts`, which publish and notify on every send, as the runtime does), both
//!   sides polling the subscriber in the runtime's own busy-poll loop
//!   ([`hil_rt::BusyPoll`], as `ctrl-rt` and `plant-rt` do).
//! - [`Transport::Iceoryx2Event`]: the same ports, both sides sleeping on the event
//!   (listener) until the peer's notification.
//! - [`Transport::UnixDatagram`]: a connected pair of Unix-domain datagram sockets bound to
//!   paths in a per-run temporary folder, blocking reads.
//! - [`Transport::UdpLoopback`]: two connected UDP sockets on 127.0.0.1, blocking reads.
//!
//! Percentiles come from HDR histograms (3 significant digits); nothing here judges a
//! time. Every wait has a watchdog ([`PEER_TIMEOUT`]) so a dead peer fails the run instead
//! of hanging it.

mod transport;

use core::mem::{offset_of, size_of};
use std::path::{Path, PathBuf};
use std::time::Duration;

use hdrhistogram::Histogram;
use hil_rt::ipc::IpcError;
use hil_rt::timing::{Percentiles, us};
use ipc_types::{ActuatorCommand, PlantState};

pub use transport::echo;
use transport::run_transport;

/// The hidden subcommand that runs the echo side (`rt-bench ipc-echo ...`).
pub const ECHO_SUBCOMMAND: &str = "ipc-echo";

/// How long either side waits for its peer before it gives up.
pub const PEER_TIMEOUT: Duration = Duration::from_secs(10);

/// The tick that tells the echo side to stop (it is not answered).
const STOP_TICK: u64 = u64::MAX;

/// Bytes of the plant-shaped request.
pub const STATE_BYTES: usize = size_of::<PlantState>();
/// Bytes of the plant-shaped answer.
pub const COMMAND_BYTES: usize = size_of::<ActuatorCommand>();
/// Where the tick sits in the request (as in [`PlantState`]).
const STATE_TICK_AT: usize = offset_of!(PlantState, tick);
/// Where the answered tick sits in the answer (as in [`ActuatorCommand`]).
const COMMAND_TICK_AT: usize = offset_of!(ActuatorCommand, answers_tick);

/// One transport of the comparison.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Transport {
    /// iceoryx2 publish-subscribe, both sides busy-polling (the reference of the ratios).
    Iceoryx2BusyPoll,
    /// iceoryx2 publish-subscribe, both sides waiting on the event.
    Iceoryx2Event,
    /// Unix-domain datagram sockets, blocking reads.
    UnixDatagram,
    /// UDP over 127.0.0.1, blocking reads.
    UdpLoopback,
}

/// Every transport, in run and print order; the first is the reference of the ratios.
pub const TRANSPORTS: [Transport; 4] = [
    Transport::Iceoryx2BusyPoll,
    Transport::Iceoryx2Event,
    Transport::UnixDatagram,
    Transport::UdpLoopback,
];

impl Transport {
    /// Short name (JSON, `.hlog` file names, the echo's argument).
    pub fn name(self) -> &'static str {
        match self {
            Transport::Iceoryx2BusyPoll => "iceoryx2-busy-poll",
            Transport::Iceoryx2Event => "iceoryx2-event",
            Transport::UnixDatagram => "uds-dgram",
            Transport::UdpLoopback => "udp-loopback",
        }
    }

    /// The transport of a [`Transport::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        TRANSPORTS.into_iter().find(|t| t.name() == name)
    }
}

/// The benchmark failed (the figures are not judged: a slow run is not an error).
#[derive(Debug, thiserror::Error)]
pub enum IpcBenchError {
    /// The settings cannot be run.
    #[error("invalid settings: {0}")]
    Settings(String),
    /// An iceoryx2 port failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// A socket, file or process operation failed.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The peer did not answer within [`PEER_TIMEOUT`].
    #[error("{transport}: no answer from the peer within {timeout:?} ({what})")]
    PeerTimeout {
        /// Transport name.
        transport: &'static str,
        /// What was awaited.
        what: &'static str,
        /// The limit.
        timeout: Duration,
    },
    /// The echo process failed or did not exit.
    #[error("{transport}: echo process: {detail}")]
    Echo {
        /// Transport name.
        transport: &'static str,
        /// Its exit status or what happened.
        detail: String,
    },
    /// A histogram could not be made.
    #[error("histogram: {0}")]
    Histogram(String),
    /// A `.hlog` file could not be written.
    #[error(transparent)]
    Hlog(#[from] crate::report::hlog::HlogError),
}

fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> IpcBenchError {
    let what = what.into();
    move |source| IpcBenchError::Io { what, source }
}

/// What to run.
#[derive(Clone, Debug)]
pub struct IpcBenchSettings {
    /// Timed round trips per transport.
    pub samples: u64,
    /// Untimed round trips per transport before the timed ones.
    pub warmup: u64,
    /// Pin this process to the first core and the echo to the second.
    pub pin: bool,
    /// The executable that runs the echo side with [`ECHO_SUBCOMMAND`] (this `rt-bench`).
    pub program: PathBuf,
}

impl IpcBenchSettings {
    /// Defaults (100 000 samples, 10 000 warm-up, no pinning) for `program`.
    pub fn new(program: PathBuf) -> Self {
        Self {
            samples: 100_000,
            warmup: 10_000,
            pin: false,
            program,
        }
    }
}

/// The round trips of one transport.
#[derive(Clone, Debug)]
pub struct TransportRun {
    /// Which transport.
    pub transport: Transport,
    /// Round trip, ns.
    pub round_trip: Histogram<u64>,
    /// Wall time of the timed samples, s.
    pub elapsed_s: f64,
}

/// Percentiles of one transport, ns, with the ratios to the reference (busy-poll).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TransportSummary {
    /// [`Transport::name`].
    pub transport: String,
    /// Count, p50 … max and the mean (beside the percentiles, never instead of them), ns
    /// (flattened: `count`, `p50_ns`, … beside `transport` in the JSON).
    #[serde(flatten)]
    pub percentiles: Percentiles,
    /// This p50 / the iceoryx2 busy-poll p50.
    pub p50_ratio: f64,
    /// This p99 / the iceoryx2 busy-poll p99.
    pub p99_ratio: f64,
    /// Wall time of the timed samples, s.
    pub elapsed_s: f64,
}

/// The machine-readable result (`--json`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct IpcBenchSummary {
    /// Timed round trips per transport.
    pub samples: u64,
    /// Untimed round trips per transport.
    pub warmup: u64,
    /// Whether both sides were pinned.
    pub pinned: bool,
    /// Request size, bytes.
    pub state_bytes: usize,
    /// Answer size, bytes.
    pub command_bytes: usize,
    /// Per transport, in [`TRANSPORTS`] order.
    pub transports: Vec<TransportSummary>,
}

/// Every transport's round trips.
#[derive(Clone, Debug)]
pub struct IpcBenchReport {
    /// The settings' sample and warm-up counts.
    pub samples: u64,
    /// Untimed round trips per transport.
    pub warmup: u64,
    /// Whether both sides were pinned.
    pub pinned: bool,
    /// Per transport, in [`TRANSPORTS`] order.
    pub runs: Vec<TransportRun>,
}

impl IpcBenchReport {
    /// Percentiles and ratios.
    pub fn summary(&self) -> IpcBenchSummary {
        let reference = self.runs.first().map(|r| Percentiles::of(&r.round_trip));
        let ratio = |v: u64, base: Option<u64>| v as f64 / base.unwrap_or(1).max(1) as f64;
        let transports = self
            .runs
            .iter()
            .map(|r| {
                let p = Percentiles::of(&r.round_trip);
                TransportSummary {
                    transport: r.transport.name().to_owned(),
                    p50_ratio: ratio(p.p50_ns, reference.as_ref().map(|b| b.p50_ns)),
                    p99_ratio: ratio(p.p99_ns, reference.as_ref().map(|b| b.p99_ns)),
                    percentiles: p,
                    elapsed_s: r.elapsed_s,
                }
            })
            .collect();
        IpcBenchSummary {
            samples: self.samples,
            warmup: self.warmup,
            pinned: self.pinned,
            state_bytes: STATE_BYTES,
            command_bytes: COMMAND_BYTES,
            transports,
        }
    }

    /// Writes `<dir>/ipc-<transport>.hlog` per transport (a standard HdrHistogram interval
    /// log, values in ns, max column in µs, as `hil_rt::timing` writes its own).
    pub fn write_hlogs(&self, dir: &Path) -> Result<Vec<PathBuf>, IpcBenchError> {
        std::fs::create_dir_all(dir).map_err(io(format!("creating {}", dir.display())))?;
        let mut written = Vec::with_capacity(self.runs.len());
        for r in &self.runs {
            let path = dir.join(format!("ipc-{}.hlog", r.transport.name()));
            crate::report::hlog::write_interval_log(
                &path,
                &r.round_trip,
                &format!(
                    "amt-hil rt-bench ipc {} round trip (ns), {} samples in one interval",
                    r.transport.name(),
                    r.round_trip.len()
                ),
                r.transport.name(),
                Duration::from_secs_f64(r.elapsed_s.max(0.0)),
            )?;
            written.push(path);
        }
        Ok(written)
    }
}

impl IpcBenchSummary {
    /// The printed table: count, p50, p90, p99, p99.9, max (µs) and the ratios.
    pub fn table(&self) -> String {
        let mut out = format!(
            "round trip {} B request -> {} B answer, us; {} samples per transport after {} \
             warm-up{}\n",
            self.state_bytes,
            self.command_bytes,
            self.samples,
            self.warmup,
            if self.pinned {
                ", pinned to two cores"
            } else {
                ""
            }
        );
        out.push_str(&format!(
            "{:<20} | {:>8} {:>9} {:>9} {:>9} {:>9} {:>10} | {:>9} {:>9}\n",
            "transport", "count", "p50", "p90", "p99", "p99.9", "max", "p50/busy", "p99/busy"
        ));
        for t in &self.transports {
            out.push_str(&format!(
                "{:<20} | {:>8} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>10.1} | {:>8}x {:>8}x\n",
                t.transport,
                t.percentiles.count,
                us(t.percentiles.p50_ns),
                us(t.percentiles.p90_ns),
                us(t.percentiles.p99_ns),
                us(t.percentiles.p999_ns),
                us(t.percentiles.max_ns),
                fmt_ratio(t.p50_ratio),
                fmt_ratio(t.p99_ratio)
            ));
        }
        out.push_str(
            "busy = iceoryx2 busy-poll; uds-dgram = Unix-domain datagram sockets; all socket \
             reads block.\nnote: busy-poll needs two idle cores (one per side); on a shared \
             2-vCPU VM the spinning sides preempt each other and its tail grows.\n",
        );
        out
    }
}

/// A ratio with enough digits to be read when far below 1 (a busy-poll tail under load).
fn fmt_ratio(r: f64) -> String {
    if r >= 0.1 {
        format!("{r:.2}")
    } else {
        format!("{r:.4}")
    }
}

/// Runs every transport, one after the other, with the same sample count.
pub fn run(settings: &IpcBenchSettings) -> Result<IpcBenchReport, IpcBenchError> {
    if settings.samples == 0 {
        return Err(IpcBenchError::Settings("--samples must be > 0".to_owned()));
    }
    let cores = if settings.pin {
        let ids = core_affinity::get_core_ids().unwrap_or_default();
        if ids.len() < 2 {
            return Err(IpcBenchError::Settings(
                "--pin needs two cores, found fewer".to_owned(),
            ));
        }
        if !core_affinity::set_for_current(ids[0]) {
            return Err(IpcBenchError::Settings(format!(
                "--pin: cannot pin to core {}",
                ids[0].id
            )));
        }
        Some(ids[1].id)
    } else {
        None
    };
    let mut runs = Vec::with_capacity(TRANSPORTS.len());
    for transport in TRANSPORTS {
        runs.push(run_transport(settings, transport, cores)?);
    }
    Ok(IpcBenchReport {
        samples: settings.samples,
        warmup: settings.warmup,
        pinned: settings.pin,
        runs,
    })
}
