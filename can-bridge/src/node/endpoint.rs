//! One bridge's end of the bus: the transport with E2E protection on what it sends, E2E
//! checks on what it receives, optional seeded fault injection and a candump log.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;

use hil_rt::ipc::IpcError;

use super::config::CanConfig;
use super::legs::LegWriter;
use super::report::BridgeTraffic;
use super::spec::CanSpec;
use crate::bus::BusDefinitionError;
use crate::candump::CandumpWriter;
use crate::codec::BusCodec;
use crate::e2e::{E2eReceiver, E2eReceiverConfig, E2eSender, E2eState};
use crate::faults::{FaultConfig, FaultInjector};
use crate::frame::CanFrame;
use crate::transport::{BusEvent, CanTransport, TransportError, Wait};

/// Why a bridge process failed.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// The DBC is not usable.
    #[error("{0}")]
    Bus(#[from] BusDefinitionError),
    /// iceoryx2 failed.
    #[error("{0}")]
    Ipc(#[from] IpcError),
    /// Bad run prefix.
    #[error("{0}")]
    Prefix(#[from] ipc_types::RunPrefixError),
    /// The controller speaks another schema.
    #[error("{0}")]
    Schema(#[from] ipc_types::SchemaMismatch),
    /// The bus failed (interface down, socket error).
    #[error("{0}")]
    Transport(#[from] TransportError),
    /// A log or report file.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The E2E or fault configuration is invalid.
    #[error("{0}")]
    Setup(String),
}

/// Creates a bridge's leg record file.
pub fn legs_writer(path: &std::path::Path) -> Result<LegWriter, BridgeError> {
    LegWriter::create(path).map_err(|source| BridgeError::Io {
        what: format!("creating {}", path.display()),
        source,
    })
}

/// A failed write of the leg records.
pub fn legs_error(legs: &LegWriter, source: std::io::Error) -> BridgeError {
    BridgeError::Io {
        what: format!("writing {}", legs.path().display()),
        source,
    }
}

/// Which frames a bridge sends (and so which it receives).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TxSide {
    /// The ECU emulator: status frames out, commands in.
    Ecu,
    /// The TCU gateway: commands out, status frames in.
    Tcu,
}

impl TxSide {
    /// The messages this side sends.
    pub fn sends(self, codec: &BusCodec) -> [u32; 3] {
        match self {
            TxSide::Ecu => [
                codec.status.layout.id,
                codec.current.layout.id,
                codec.driveline.layout.id,
            ],
            TxSide::Tcu => [
                codec.command.layout.id,
                codec.shift_info.layout.id,
                codec.alive.layout.id,
            ],
        }
    }
}

/// The full tick whose low 32 bits are `low`, nearest to `reference` (frames carry the low
/// 32 bits of the plant tick; a run would need 49 days at 1 kHz to wrap them once).
pub fn tick_from_low_bits(reference: u64, low: u32) -> u64 {
    let base = reference & !0xFFFF_FFFF;
    let candidates = [
        base.wrapping_sub(1 << 32) | u64::from(low),
        base | u64::from(low),
        base.wrapping_add(1 << 32) | u64::from(low),
    ];
    candidates
        .into_iter()
        .min_by_key(|&c| c.abs_diff(reference))
        .unwrap_or(u64::from(low))
}

struct Receiver {
    id: u32,
    name: String,
    e2e: E2eReceiver,
}

struct Sender {
    id: u32,
    e2e: E2eSender,
}

/// One bridge's end of the bus.
pub struct Endpoint<T: CanTransport> {
    transport: T,
    senders: Vec<Sender>,
    receivers: Vec<Receiver>,
    faults: Option<FaultInjector>,
    log: Option<(CandumpWriter<BufWriter<File>>, PathBuf)>,
    interface: String,
    wall_offset_ns: u64,
    /// Counters the bridge logic adds to.
    pub traffic: BridgeTraffic,
}

impl<T: CanTransport> Endpoint<T> {
    /// E2E for every message `side` sends and receives, faults and the log as configured.
    pub fn new(
        mut transport: T,
        codec: &BusCodec,
        config: &CanConfig,
        spec: &CanSpec,
        role: &str,
        side: TxSide,
    ) -> Result<Self, BridgeError> {
        let sends = side.sends(codec);
        let mut senders = Vec::new();
        let mut receivers = Vec::new();
        let rx_config = E2eReceiverConfig {
            max_delta_counter: config.e2e.max_delta_counter,
            // The bridges own their timeouts (the ECU's command timeout, the plant's
            // watchdog); a receiver's own would only duplicate them: an hour.
            timeout_ns: 3_600_000_000_000,
            max_consecutive_errors: config.e2e.max_consecutive_errors,
            min_ok_to_recover: config.e2e.min_ok_to_recover,
        };
        for m in codec.layouts() {
            if sends.contains(&m.id) {
                senders.push(Sender {
                    id: m.id,
                    e2e: E2eSender::new(m.e2e_data_id, m.len)
                        .map_err(|e| BridgeError::Setup(format!("{}: {e}", m.name)))?,
                });
            } else {
                receivers.push(Receiver {
                    id: m.id,
                    name: m.name.clone(),
                    e2e: E2eReceiver::new(m.e2e_data_id, m.len, rx_config, 0)
                        .map_err(|e| BridgeError::Setup(format!("{}: {e}", m.name)))?,
                });
            }
        }
        let ids: Vec<u32> = receivers.iter().map(|r| r.id).collect();
        transport.set_filters(&ids)?;
        let faults = if config.faults.any() {
            let mut fault_config = FaultConfig::from(&config.faults);
            fault_config.messages.retain(|m| sends.contains(&m.id));
            Some(
                FaultInjector::new(&fault_config, &sends)
                    .map_err(|e| BridgeError::Setup(format!("faults: {e}")))?,
            )
        } else {
            None
        };
        let log = if config.log.candump {
            let path = spec.out.join(format!("candump-{role}.log"));
            let file = File::create(&path).map_err(|source| BridgeError::Io {
                what: format!("creating {}", path.display()),
                source,
            })?;
            Some((CandumpWriter::new(BufWriter::new(file)), path))
        } else {
            None
        };
        let interface = transport.name().to_owned();
        Ok(Self {
            transport,
            senders,
            receivers,
            faults,
            log,
            traffic: BridgeTraffic {
                interface: interface.clone(),
                ..BridgeTraffic::default()
            },
            interface,
            wall_offset_ns: wall_offset_ns(),
        })
    }

    /// Protects `frame` (E2E counter and CRC) and puts it on the bus (through the fault
    /// injector, if configured).
    pub fn send(&mut self, mut frame: CanFrame) -> Result<(), BridgeError> {
        if let Some(s) = self.senders.iter_mut().find(|s| s.id == frame.id()) {
            s.e2e
                .protect(frame.data_mut())
                .map_err(|e| BridgeError::Setup(format!("E2E protect: {e}")))?;
        }
        let now = amt_core::clock::monotonic_now_ns();
        match &mut self.faults {
            None => self.transmit(&frame, now),
            Some(f) => {
                f.submit(frame, now)
                    .map_err(|e| BridgeError::Setup(format!("fault injection: {e}")))?;
                self.release_delayed(now)
            }
        }
    }

    /// Sends the delayed frames whose time has come.
    pub fn release_delayed(&mut self, now_ns: u64) -> Result<(), BridgeError> {
        let Some(faults) = &mut self.faults else {
            return Ok(());
        };
        let mut wire = Wire {
            transport: &mut self.transport,
            traffic: &mut self.traffic,
            log: &mut self.log,
            interface: &self.interface,
            wall_offset_ns: self.wall_offset_ns,
        };
        let mut failed = None;
        faults.release(now_ns, |f| {
            if failed.is_none() {
                failed = wire.transmit(&f, now_ns).err();
            }
        });
        failed.map_or(Ok(()), Err)
    }

    fn transmit(&mut self, frame: &CanFrame, now_ns: u64) -> Result<(), BridgeError> {
        self.wire().transmit(frame, now_ns)
    }

    fn wire(&mut self) -> Wire<'_, T> {
        Wire {
            transport: &mut self.transport,
            traffic: &mut self.traffic,
            log: &mut self.log,
            interface: &self.interface,
            wall_offset_ns: self.wall_offset_ns,
        }
    }

    /// The next bus event; frames are logged.
    pub fn receive(&mut self, wait: Wait) -> Result<Option<BusEvent>, BridgeError> {
        let event = self.transport.receive(wait)?;
        if let Some(BusEvent::Frame(rx)) = &event {
            self.traffic.frames_received += 1;
            self.wire().log_frame(rx.rx_ns, &rx.frame);
        }
        Ok(event)
    }

    /// Whether `frame` passes its E2E check (counted either way).
    pub fn accept(&mut self, frame: &CanFrame, rx_ns: u64) -> bool {
        match self.receivers.iter_mut().find(|r| r.id == frame.id()) {
            Some(r) => r.e2e.check(frame.data(), rx_ns).accepted(),
            None => false,
        }
    }

    /// Whether the receiver of message `id` is in its invalid state (too many errors).
    pub fn receiver_invalid(&self, id: u32) -> bool {
        self.receivers
            .iter()
            .find(|r| r.id == id)
            .is_some_and(|r| r.e2e.state() == E2eState::Invalid)
    }

    /// Flushes the log.
    pub fn flush(&mut self) -> Result<(), BridgeError> {
        if let Some((w, path)) = &mut self.log {
            w.flush().map_err(|e| BridgeError::Io {
                what: format!("writing {}", path.display()),
                source: std::io::Error::other(e.to_string()),
            })?;
        }
        Ok(())
    }

    /// The traffic counters with the E2E and fault counters.
    pub fn traffic_report(&self) -> BridgeTraffic {
        let mut t = self.traffic.clone();
        t.rx_dropped = self.transport.rx_dropped();
        t.e2e = self
            .receivers
            .iter()
            .map(|r| (r.name.clone(), *r.e2e.counters()))
            .collect::<BTreeMap<_, _>>();
        t.faults_injected = self.faults.as_ref().map(FaultInjector::report);
        t.candump_log = self.log.as_ref().map(|(_, p)| p.display().to_string());
        t
    }
}

/// The transport with what a frame on the wire is counted and logged by (borrowed apart
/// from the fault injector, which hands it its released frames).
struct Wire<'a, T> {
    transport: &'a mut T,
    traffic: &'a mut BridgeTraffic,
    log: &'a mut Option<(CandumpWriter<BufWriter<File>>, PathBuf)>,
    interface: &'a str,
    wall_offset_ns: u64,
}

impl<T: CanTransport> Wire<'_, T> {
    fn transmit(&mut self, frame: &CanFrame, now_ns: u64) -> Result<(), BridgeError> {
        match self.transport.send(frame) {
            Ok(()) => {
                self.traffic.frames_sent += 1;
                self.log_frame(now_ns, frame);
                Ok(())
            }
            Err(TransportError::TxQueueFull) => {
                self.traffic.tx_queue_full += 1;
                Ok(())
            }
            Err(e) => Err(e.into()),
        }
    }

    fn log_frame(&mut self, mono_ns: u64, frame: &CanFrame) {
        if let Some((w, _)) = self.log {
            // candump logs carry wall-clock time.
            let _ = w.write(
                mono_ns.saturating_add(self.wall_offset_ns),
                self.interface,
                frame,
            );
        }
    }
}

/// Wall clock minus CLOCK_MONOTONIC, ns, sampled once (a log's timestamps then keep the
/// monotonic clock's spacing even if the wall clock is stepped during the run).
fn wall_offset_ns() -> u64 {
    let mono = amt_core::clock::monotonic_now_ns();
    let wall = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX));
    wall.saturating_sub(mono)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_full_tick_is_recovered_from_its_low_bits() {
        assert_eq!(tick_from_low_bits(0, 0), 0);
        assert_eq!(tick_from_low_bits(41, 42), 42);
        assert_eq!(tick_from_low_bits(42, 42), 42);
        let near_wrap = (1_u64 << 32) - 2;
        assert_eq!(tick_from_low_bits(near_wrap, 1), (1 << 32) + 1);
        assert_eq!(tick_from_low_bits((1 << 32) + 1, u32::MAX), (1 << 32) - 1);
    }
}
