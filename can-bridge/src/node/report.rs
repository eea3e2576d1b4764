//! What the bridge processes report (`can-ecu-report.json`, `can-gateway-report.json`).

use std::collections::BTreeMap;

use hdrhistogram::Histogram;
use serde::{Serialize, Serializer};

use crate::e2e::E2eCounters;
use crate::ecu::EcuCounters;
use crate::faults::FaultReport;
use crate::inbox::DecodeErrorCounts;
use crate::transport::BusErrorKind;

/// A latency distribution (HDR histogram, 1 ns to 60 s, 3 significant digits), reported
/// as percentiles in µs.
#[derive(Clone, Debug)]
pub struct Latency {
    histogram: Option<Histogram<u64>>,
}

impl Default for Latency {
    fn default() -> Self {
        Self {
            histogram: Histogram::new_with_bounds(1, 60_000_000_000, 3).ok(),
        }
    }
}

impl Latency {
    /// Records one latency, ns (saturated into the histogram's range; no allocation).
    pub fn record(&mut self, ns: u64) {
        if let Some(h) = &mut self.histogram {
            let _ = h.record(ns.clamp(1, h.high()));
        }
    }

    /// Values recorded.
    pub fn count(&self) -> u64 {
        self.histogram.as_ref().map_or(0, Histogram::len)
    }
}

#[derive(Serialize)]
struct LatencySummary {
    count: u64,
    p50_us: f64,
    p99_us: f64,
    p999_us: f64,
    max_us: f64,
}

impl Serialize for Latency {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let us = |ns: u64| ns as f64 / 1e3;
        let summary = match &self.histogram {
            Some(h) if !h.is_empty() => LatencySummary {
                count: h.len(),
                p50_us: us(h.value_at_quantile(0.5)),
                p99_us: us(h.value_at_quantile(0.99)),
                p999_us: us(h.value_at_quantile(0.999)),
                max_us: us(h.max()),
            },
            _ => LatencySummary {
                count: 0,
                p50_us: 0.0,
                p99_us: 0.0,
                p999_us: 0.0,
                max_us: 0.0,
            },
        };
        summary.serialize(s)
    }
}

/// Error frames seen, by kind.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct BusErrorCounts {
    /// The controller went bus-off.
    pub bus_off: u64,
    /// It became error-passive.
    pub error_passive: u64,
    /// An error counter reached the warning level.
    pub error_warning: u64,
    /// It was restarted after bus-off.
    pub restarted: u64,
    /// It is back to error-active.
    pub error_active: u64,
    /// Any other error report.
    pub other: u64,
    /// The error class bits of the last other one.
    pub last_other_class: u32,
}

/// Frames in and out of one bridge, and everything rejected.
#[derive(Clone, Debug, Default, Serialize)]
pub struct BridgeTraffic {
    /// The interface (`vcan0`, `memory`).
    pub interface: String,
    /// Frames handed to the transport.
    pub frames_sent: u64,
    /// Frames the transport refused (TX queue full).
    pub tx_queue_full: u64,
    /// Frames received.
    pub frames_received: u64,
    /// Frames with an id this bridge does not read.
    pub foreign_frames: u64,
    /// Frames that passed E2E but not the DBC (wrong layout, out of range).
    pub decode_errors: DecodeErrorCounts,
    /// Error frames by kind (real interfaces only).
    pub bus_errors: BusErrorCounts,
    /// Frames the receive queue dropped (memory bus; SocketCAN's own counter).
    pub rx_dropped: u64,
    /// E2E receiver counters, by message name.
    pub e2e: BTreeMap<String, E2eCounters>,
    /// Injected faults, in total and by message id (`null` when fault injection is off).
    pub faults_injected: Option<FaultReport>,
    /// The candump log, if one was written.
    pub candump_log: Option<String>,
}

impl BridgeTraffic {
    /// Counts an error frame (no allocation: a troubled bus sends many).
    pub fn record_bus_error(&mut self, kind: BusErrorKind) {
        let e = &mut self.bus_errors;
        let counter = match kind {
            BusErrorKind::BusOff => &mut e.bus_off,
            BusErrorKind::ErrorPassive => &mut e.error_passive,
            BusErrorKind::ErrorWarning => &mut e.error_warning,
            BusErrorKind::Restarted => &mut e.restarted,
            BusErrorKind::ErrorActive => &mut e.error_active,
            BusErrorKind::Other { class, .. } => {
                e.last_other_class = class;
                &mut e.other
            }
        };
        *counter += 1;
    }
}

/// The ECU emulator's report.
#[derive(Clone, Debug, Default, Serialize)]
pub struct EcuReport {
    /// How the loop ended (`finished`, `plant-aborted`, `signal`).
    pub end: String,
    /// Plant states received (due or not).
    pub states_received: u64,
    /// Status frame sets sent (one per due state, re-sends included).
    pub status_sets_sent: u64,
    /// Commands forwarded to the plant (the ECU's own 0 V answers included).
    pub commands_forwarded: u64,
    /// Of those, 0 V answers of the ECU's safe state.
    pub safe_answers: u64,
    /// The ECU logic's decisions (safe state entries and reasons, rejected commands).
    #[serde(flatten)]
    pub decisions: EcuCounters,
    /// Status frames sent → command received (kernel timestamp): both bus legs, the
    /// gateway and the controller.
    pub bus_round_trip: Latency,
    /// Frames and errors.
    pub traffic: BridgeTraffic,
}

/// The TCU gateway's report.
#[derive(Clone, Debug, Default, Serialize)]
pub struct GatewayReport {
    /// How the loop ended.
    pub end: String,
    /// States published to the controller.
    pub states_published: u64,
    /// Of those, the same tick again (the plant re-sent it).
    pub states_republished: u64,
    /// Ticks whose status frames did not all arrive before the next tick's.
    pub incomplete_ticks: u64,
    /// States the ECU marked as in its safe state.
    pub ecu_safe_ticks: u64,
    /// Commands sent on the bus.
    pub commands_sent: u64,
    /// Controller answers to a tick that was already answered or superseded.
    pub commands_stale: u64,
    /// Controller commands with no state waiting.
    pub commands_unasked: u64,
    /// Controller commands that came after the end of the run (not sent).
    pub commands_after_end: u64,
    /// Controller heartbeats forwarded as `TCU_Alive`.
    pub heartbeats_forwarded: u64,
    /// First to last status frame of one tick (kernel timestamps).
    pub status_assembly: Latency,
    /// State published → the controller's answer received.
    pub controller_turnaround: Latency,
    /// Frames and errors.
    pub traffic: BridgeTraffic,
}
