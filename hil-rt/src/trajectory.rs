//! The logged closed-loop trajectory: one CSV row per plant tick, hashed as it is written.
//!
//! The in-process runner (`amt-hil`) and the plant process (`plant-rt`) both log through this
//! module, so a two-process lock-step run and an in-process run can be compared byte for byte
//! through `trajectory_sha256`: the SHA-256 of the exact CSV bytes, header included.
//!
//! Floats are written in the shortest form that parses back to the same `f64` (`zmij`), so
//! the CSV is exact and its bytes depend only on the values, never on the platform or locale.
//! After construction nothing allocates: each row is formatted into a line buffer reserved
//! up front and handed to the sink (use a `BufWriter` for files, [`std::io::sink`] to hash
//! only). The plant process streams rows through a [`TrajectoryStream`]: a bounded queue
//! drained by a writer thread, so the tick loop never touches the file system, memory stays
//! bounded however long the run, and the file holds the trajectory up to the last moment if
//! the process dies.

use std::io::Write;

use ipc_types::{ACTUATORS, Sensors};
use sha2::{Digest, Sha256};

/// The CSV header, in column order (the row's fields, per actuator `[clutch, select, shift]`).
pub const TRAJECTORY_HEADER: &str = "time_s,\
clutch_pos_m,select_pos_m,shift_pos_m,\
clutch_ref_m,select_ref_m,shift_ref_m,\
clutch_voltage_v,select_voltage_v,shift_voltage_v,\
clutch_current_a,select_current_a,shift_current_a,\
clutch_motor_speed_rad_s,select_motor_speed_rad_s,shift_motor_speed_rad_s,\
engine_speed_rad_s,input_shaft_speed_rad_s,output_shaft_speed_rad_s,\
engaged_gear,target_gear,phase,\
vehicle_speed_mps,target_speed_mps,accel_pedal,brake_pedal,\
fault_flags,torque_cut,engine_speed_request_rad_s";

/// Fields per CSV line.
pub const COLUMNS: usize = 29;

/// Longest line a row can produce: 24 floats of at most 24 characters, two `i32` of at most
/// 11, two `u8` of at most 3, one `u32` of at most 10, 28 commas and the newline, rounded
/// up.
const MAX_LINE_BYTES: usize = 1024;

/// One logged tick of the closed loop (SI units).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrajectoryRow {
    /// Simulated time at which the row's state holds, s.
    pub time_s: f64,
    /// Actuator positions `[clutch, select, shift]`, m.
    pub position_m: [f64; ACTUATORS],
    /// Reference positions from the supervisory controller, m.
    pub reference_m: [f64; ACTUATORS],
    /// Motor voltages applied by the plant over the next tick, V.
    pub voltage_v: [f64; ACTUATORS],
    /// Motor armature currents, A.
    pub current_a: [f64; ACTUATORS],
    /// Motor speeds, rad/s.
    pub motor_speed_rad_s: [f64; ACTUATORS],
    /// Clutch input side (engine + e-motor) speed, rad/s.
    pub engine_speed_rad_s: f64,
    /// Clutch output side / countershaft speed, rad/s.
    pub input_shaft_speed_rad_s: f64,
    /// Gearbox output shaft speed, rad/s.
    pub output_shaft_speed_rad_s: f64,
    /// Gear whose dog teeth are engaged (0 = neutral).
    pub engaged_gear: i32,
    /// Gear the supervisory controller is heading for (0 = none).
    pub target_gear: i32,
    /// Shift phase code (`ctrl_rt::ShiftPhase as u8`).
    pub phase: u8,
    /// Vehicle speed, m/s.
    pub vehicle_speed_mps: f64,
    /// Driver's target speed from the speed trace, m/s.
    pub target_speed_mps: f64,
    /// Accelerator pedal, 0..=1.
    pub accel_pedal: f64,
    /// Brake pedal, 0..=1.
    pub brake_pedal: f64,
    /// Fault bits reported with this state ([`Sensors::fault_flags`] as the plant model
    /// sets them: its `plant_rt::FAULT_*` bits of the step that led to this state; written
    /// as a decimal integer). A fault of the command in this row (e.g. a clamped voltage)
    /// therefore shows in the next row.
    pub fault_flags: u32,
    /// The command's drive torque cut (`ActuatorCommand::torque_cut`: 1 = cut) applied over
    /// the tick; with the voltages, gear, phase and references the row holds every field of
    /// the command, so a run can be replayed from its trajectory.
    pub torque_cut: u8,
    /// The command's engine speed request applied over the tick, rad/s (0 = none).
    pub engine_speed_request_rad_s: f64,
}

impl TrajectoryRow {
    /// Assembles a row from what the TCU sees plus the controller's outputs of this tick.
    pub fn from_sensors(
        time_s: f64,
        sensors: &Sensors,
        reference_m: [f64; ACTUATORS],
        voltage_v: [f64; ACTUATORS],
        target_gear: i32,
        phase: u8,
        target_speed_mps: f64,
    ) -> Self {
        Self {
            time_s,
            position_m: sensors.position_m,
            reference_m,
            voltage_v,
            current_a: sensors.motor_current_a,
            motor_speed_rad_s: sensors.motor_speed_rad_s,
            engine_speed_rad_s: sensors.engine_speed_rad_s,
            input_shaft_speed_rad_s: sensors.input_shaft_speed_rad_s,
            output_shaft_speed_rad_s: sensors.output_shaft_speed_rad_s,
            engaged_gear: sensors.engaged_gear,
            target_gear,
            phase,
            vehicle_speed_mps: sensors.vehicle_speed_mps,
            target_speed_mps,
            accel_pedal: sensors.accel_pedal,
            brake_pedal: sensors.brake_pedal,
            fault_flags: sensors.fault_flags,
            torque_cut: 0,
            engine_speed_request_rad_s: 0.0,
        }
    }

    /// Parses one data line written by [`TrajectoryWriter`] (no trailing newline needed).
    /// Floats come back bit-exact. Not for the real-time path (it is only used to rebuild a
    /// report from a CSV).
    pub fn parse_csv_line(line: &str) -> Result<Self, TrajectoryError> {
        let fields: Vec<&str> = line.trim_end().split(',').collect();
        if fields.len() != COLUMNS {
            return Err(TrajectoryError::Parse {
                column: fields.len().min(COLUMNS) + 1,
                message: "wrong number of fields",
            });
        }
        let field = |i: usize| fields.get(i).copied().unwrap_or("");
        let f = |i: usize| {
            field(i).parse::<f64>().map_err(|_| TrajectoryError::Parse {
                column: i + 1,
                message: "not a number",
            })
        };
        let int_err = |i: usize| TrajectoryError::Parse {
            column: i + 1,
            message: "not an integer",
        };
        let three = |first: usize| -> Result<[f64; ACTUATORS], TrajectoryError> {
            Ok([f(first)?, f(first + 1)?, f(first + 2)?])
        };
        Ok(TrajectoryRow {
            time_s: f(0)?,
            position_m: three(1)?,
            reference_m: three(4)?,
            voltage_v: three(7)?,
            current_a: three(10)?,
            motor_speed_rad_s: three(13)?,
            engine_speed_rad_s: f(16)?,
            input_shaft_speed_rad_s: f(17)?,
            output_shaft_speed_rad_s: f(18)?,
            engaged_gear: field(19).parse().map_err(|_| int_err(19))?,
            target_gear: field(20).parse().map_err(|_| int_err(20))?,
            phase: field(21).parse().map_err(|_| int_err(21))?,
            vehicle_speed_mps: f(22)?,
            target_speed_mps: f(23)?,
            accel_pedal: f(24)?,
            brake_pedal: f(25)?,
            fault_flags: field(26).parse().map_err(|_| int_err(26))?,
            torque_cut: field(27).parse().map_err(|_| int_err(27))?,
            engine_speed_request_rad_s: f(28)?,
        })
    }

    /// Appends the row as one CSV line (with `\n`) to `line`, which must have room for
    /// [`MAX_LINE_BYTES`] more bytes to stay allocation-free.
    fn format_into(&self, line: &mut Vec<u8>) {
        let mut floats = zmij::Buffer::new();
        let mut ints = itoa::Buffer::new();
        let mut put_f = |line: &mut Vec<u8>, v: f64, sep: bool| {
            line.extend_from_slice(floats.format(v).as_bytes());
            if sep {
                line.push(b',');
            }
        };
        put_f(line, self.time_s, true);
        for group in [
            &self.position_m,
            &self.reference_m,
            &self.voltage_v,
            &self.current_a,
            &self.motor_speed_rad_s,
        ] {
            for &v in group {
                put_f(line, v, true);
            }
        }
        put_f(line, self.engine_speed_rad_s, true);
        put_f(line, self.input_shaft_speed_rad_s, true);
        put_f(line, self.output_shaft_speed_rad_s, true);
        line.extend_from_slice(ints.format(self.engaged_gear).as_bytes());
        line.push(b',');
        line.extend_from_slice(ints.format(self.target_gear).as_bytes());
        line.push(b',');
        line.extend_from_slice(ints.format(self.phase).as_bytes());
        line.push(b',');
        put_f(line, self.vehicle_speed_mps, true);
        put_f(line, self.target_speed_mps, true);
        put_f(line, self.accel_pedal, true);
        put_f(line, self.brake_pedal, true);
        line.extend_from_slice(ints.format(self.fault_flags).as_bytes());
        line.push(b',');
        line.extend_from_slice(ints.format(self.torque_cut).as_bytes());
        line.push(b',');
        put_f(line, self.engine_speed_request_rad_s, false);
        line.push(b'\n');
    }
}

/// Errors of the trajectory log.
#[derive(Debug, thiserror::Error)]
pub enum TrajectoryError {
    /// The sink refused bytes.
    #[error("writing the trajectory failed: {0}")]
    Io(#[from] std::io::Error),
    /// A CSV line could not be read back.
    #[error("trajectory CSV column {column}: {message}")]
    Parse {
        /// 1-based column.
        column: usize,
        /// What is wrong.
        message: &'static str,
    },
}

/// What a finished trajectory log amounts to (goes into `report.json`).
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct TrajectorySummary {
    /// SHA-256 of the exact CSV bytes (header included), lower-case hex.
    pub sha256_hex: String,
    /// Data rows written (header not counted).
    pub rows: u64,
    /// CSV bytes written, header included.
    pub bytes: u64,
}

/// Writes [`TrajectoryRow`]s as CSV to a sink and hashes the bytes on the way.
pub struct TrajectoryWriter<W: Write> {
    sink: W,
    line: Vec<u8>,
    hasher: Sha256,
    rows: u64,
    bytes: u64,
}

impl<W: Write> TrajectoryWriter<W> {
    /// Starts a log on `sink` and writes the header line.
    pub fn new(sink: W) -> Result<Self, TrajectoryError> {
        let mut writer = Self {
            sink,
            line: Vec::with_capacity(MAX_LINE_BYTES.max(TRAJECTORY_HEADER.len() + 1)),
            hasher: Sha256::new(),
            rows: 0,
            bytes: 0,
        };
        writer.line.extend_from_slice(TRAJECTORY_HEADER.as_bytes());
        writer.line.push(b'\n');
        writer.emit_line()?;
        Ok(writer)
    }

    /// Appends one row. Allocation-free; the sink decides whether it blocks.
    pub fn write_row(&mut self, row: &TrajectoryRow) -> Result<(), TrajectoryError> {
        row.format_into(&mut self.line);
        self.rows += 1;
        self.emit_line()
    }

    fn emit_line(&mut self) -> Result<(), TrajectoryError> {
        self.hasher.update(&self.line);
        self.bytes += self.line.len() as u64;
        let result = self.sink.write_all(&self.line);
        self.line.clear();
        result.map_err(TrajectoryError::from)
    }

    /// Data rows written so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Flushes the sink and returns the summary together with the sink.
    pub fn finish(mut self) -> Result<(TrajectorySummary, W), TrajectoryError> {
        self.sink.flush()?;
        let digest = self.hasher.finalize();
        let mut sha256_hex = String::with_capacity(64);
        for byte in digest.iter() {
            use std::fmt::Write as _;
            // Writing to a String cannot fail.
            let _ = write!(sha256_hex, "{byte:02x}");
        }
        Ok((
            TrajectorySummary {
                sha256_hex,
                rows: self.rows,
                bytes: self.bytes,
            },
            self.sink,
        ))
    }
}

/// Rows the stream's queue holds before a real-time producer starts dropping (a few
/// seconds at 1 kHz; each row is about 300 bytes).
pub const STREAM_QUEUE_ROWS: usize = 8192;

/// How often the stream's writer thread drains the queue (and flushes what it wrote): the
/// most a dying process can leave unwritten, in time.
pub const STREAM_POLL: std::time::Duration = std::time::Duration::from_millis(5);

/// What a producer does when the queue is full.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StreamFull {
    /// Wait for room (lock-step: every row is kept; the hash covers the whole run).
    Block,
    /// Drop the row and count it (real-time: the tick loop never waits on the disk).
    Drop,
}

/// A trajectory written by a thread of its own: the tick loop hands rows to a bounded queue
/// (allocation-free, and never a system call), the thread drains it every [`STREAM_POLL`],
/// formats, hashes and writes the rows and flushes, so a process that dies leaves its
/// trajectory on disk up to a few milliseconds before.
pub struct TrajectoryStream {
    queue: Option<std::sync::mpsc::SyncSender<TrajectoryRow>>,
    writer: Option<std::thread::JoinHandle<Result<TrajectorySummary, TrajectoryError>>>,
    full: StreamFull,
    dropped: u64,
}

impl TrajectoryStream {
    /// Starts the writer thread on `sink` (the header is written at once).
    pub fn start<W: Write + Send + 'static>(
        sink: W,
        queue_rows: usize,
        full: StreamFull,
    ) -> Result<Self, TrajectoryError> {
        let mut writer = TrajectoryWriter::new(sink)?;
        let (queue, rows) = std::sync::mpsc::sync_channel::<TrajectoryRow>(queue_rows.max(1));
        let handle = std::thread::Builder::new()
            .name("trajectory".into())
            .spawn(move || {
                // Poll rather than block: a blocked receiver would be woken (a futex call)
                // for every row, on the tick path and competing for the cores.
                loop {
                    let mut wrote = false;
                    loop {
                        match rows.try_recv() {
                            Ok(row) => {
                                writer.write_row(&row)?;
                                wrote = true;
                            }
                            Err(std::sync::mpsc::TryRecvError::Empty) => break,
                            Err(std::sync::mpsc::TryRecvError::Disconnected) => {
                                return Ok(writer.finish()?.0);
                            }
                        }
                    }
                    if wrote {
                        writer.sink.flush()?;
                    }
                    std::thread::sleep(STREAM_POLL);
                }
            })?;
        Ok(Self {
            queue: Some(queue),
            writer: Some(handle),
            full,
            dropped: 0,
        })
    }

    /// Hands one row to the writer thread. Allocation-free; with [`StreamFull::Drop`] it
    /// never waits. Returns whether the row was queued.
    pub fn push(&mut self, row: TrajectoryRow) -> bool {
        let Some(queue) = &self.queue else {
            self.dropped += 1;
            return false;
        };
        let sent = match self.full {
            StreamFull::Block => queue.send(row).is_ok(),
            StreamFull::Drop => queue.try_send(row).is_ok(),
        };
        if !sent {
            self.dropped += 1;
        }
        sent
    }

    /// Rows not written because the queue was full (or the writer had failed).
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Closes the queue, waits for the writer to write and flush everything, and returns
    /// the summary (or the writer's error).
    pub fn finish(mut self) -> Result<TrajectorySummary, TrajectoryError> {
        self.queue = None;
        match self.writer.take().map(std::thread::JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) | None => Err(TrajectoryError::Io(std::io::Error::other(
                "the trajectory writer thread panicked",
            ))),
        }
    }
}

impl Drop for TrajectoryStream {
    fn drop(&mut self) {
        // Let the writer finish what it has, so even an error path leaves the file whole.
        self.queue = None;
        if let Some(handle) = self.writer.take() {
            let _ = handle.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_row(k: u32) -> TrajectoryRow {
        let t = f64::from(k) * 1e-3;
        TrajectoryRow {
            time_s: t,
            position_m: [0.01 - t * 1e-3, 0.009, -0.0098],
            reference_m: [0.0005, 0.009, 0.0],
            voltage_v: [-24.0, 1.5e-7, 3.25],
            current_a: [1.0 / 3.0, -0.0, 12.5],
            motor_speed_rad_s: [314.159, -2.0, 1e300],
            engine_speed_rad_s: 150.0,
            input_shaft_speed_rad_s: 149.5,
            output_shaft_speed_rad_s: 46.0,
            engaged_gear: 1,
            target_gear: 2,
            phase: 3,
            vehicle_speed_mps: 5.0,
            target_speed_mps: 5.1,
            accel_pedal: 0.25,
            brake_pedal: 0.0,
            fault_flags: 0b11,
            torque_cut: 1,
            engine_speed_request_rad_s: 152.5,
        }
    }

    fn parse_line(line: &str) -> Vec<f64> {
        line.split(',').map(|f| f.parse::<f64>().unwrap()).collect()
    }

    #[test]
    fn header_and_rows_round_trip_exactly() {
        let mut w = TrajectoryWriter::new(Vec::new()).unwrap();
        let row = sample_row(7);
        w.write_row(&row).unwrap();
        let (summary, bytes) = w.finish().unwrap();
        let text = String::from_utf8(bytes).unwrap();
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let values = parse_line(lines.next().unwrap());
        assert_eq!(header.len(), values.len());
        assert_eq!(values.len(), COLUMNS);
        assert_eq!(values[0].to_bits(), row.time_s.to_bits());
        assert_eq!(values[1].to_bits(), row.position_m[0].to_bits());
        assert_eq!(values[10].to_bits(), row.current_a[0].to_bits());
        assert_eq!(values[15].to_bits(), 1e300_f64.to_bits());
        assert_eq!(values[19], 1.0);
        assert_eq!(values[20], 2.0);
        assert_eq!(values[21], 3.0);
        assert_eq!(values[23].to_bits(), 5.1_f64.to_bits());
        assert_eq!(header[21], "phase");
        assert_eq!(header[26], "fault_flags");
        assert_eq!(values[26], 3.0);
        assert_eq!(header[27..], ["torque_cut", "engine_speed_request_rad_s"]);
        assert_eq!(values[27..], [1.0, 152.5]);
        let back = TrajectoryRow::parse_csv_line(text.lines().nth(1).unwrap()).unwrap();
        assert_eq!(back, row);
        assert!(TrajectoryRow::parse_csv_line("1,2,3").is_err());
        assert_eq!(summary.rows, 1);
        assert_eq!(summary.bytes, text.len() as u64);
    }

    #[test]
    fn hash_is_sha256_of_the_bytes_written() {
        let mut w = TrajectoryWriter::new(Vec::new()).unwrap();
        for k in 0..50 {
            w.write_row(&sample_row(k)).unwrap();
        }
        let (summary, bytes) = w.finish().unwrap();
        let direct = Sha256::digest(&bytes);
        let hex: String = direct.iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(summary.sha256_hex, hex);
        assert_eq!(summary.sha256_hex.len(), 64);
    }

    #[test]
    fn hash_only_sink_matches_and_a_changed_bit_changes_the_hash() {
        let run = |tweak: bool| {
            let mut w = TrajectoryWriter::new(std::io::sink()).unwrap();
            for k in 0..20 {
                let mut row = sample_row(k);
                if tweak && k == 13 {
                    row.voltage_v[2] = f64::from_bits(row.voltage_v[2].to_bits() + 1);
                }
                w.write_row(&row).unwrap();
            }
            w.finish().unwrap().0
        };
        let mut file_like = TrajectoryWriter::new(Vec::new()).unwrap();
        for k in 0..20 {
            file_like.write_row(&sample_row(k)).unwrap();
        }
        let a = run(false);
        assert_eq!(a, run(false));
        assert_eq!(a, file_like.finish().unwrap().0);
        assert_ne!(a.sha256_hex, run(true).sha256_hex);
    }

    /// A shared sink whose bytes the test can read after the writer thread is done.
    #[derive(Clone, Default)]
    struct SharedSink(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);

    impl Write for SharedSink {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_blocking_stream_writes_the_same_bytes_and_hash_as_a_direct_writer() {
        let sink = SharedSink::default();
        let mut stream = TrajectoryStream::start(sink.clone(), 4, StreamFull::Block).unwrap();
        let mut direct = TrajectoryWriter::new(Vec::new()).unwrap();
        for k in 0..1000 {
            assert!(stream.push(sample_row(k)));
            direct.write_row(&sample_row(k)).unwrap();
        }
        let via = stream.finish().unwrap();
        let (want, bytes) = direct.finish().unwrap();
        assert_eq!(via, want);
        assert_eq!(*sink.0.lock().unwrap(), bytes);
    }

    #[test]
    fn a_dropping_stream_counts_what_it_could_not_queue() {
        // A sink that blocks (after the header) until released, so the queue fills up.
        struct Gate(std::sync::mpsc::Receiver<()>, bool);
        impl Write for Gate {
            fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
                if self.1 {
                    let _ = self.0.recv();
                }
                self.1 = true;
                Ok(buf.len())
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        let (release, gate) = std::sync::mpsc::channel();
        let mut stream = TrajectoryStream::start(Gate(gate, false), 8, StreamFull::Drop).unwrap();
        let mut queued = 0;
        for k in 0..1000 {
            queued += u64::from(stream.push(sample_row(k)));
        }
        // The queue's 8 and the row the writer holds while the sink blocks.
        assert!(queued <= 8 + 1, "queued {queued}");
        assert_eq!(stream.dropped(), 1000 - queued);
        drop(release);
        let summary = stream.finish().unwrap();
        assert_eq!(summary.rows, queued);
    }

    #[test]
    fn longest_possible_row_fits_the_reserved_line() {
        let worst = -1.2345678901234567e-300_f64;
        let row = TrajectoryRow {
            time_s: worst,
            position_m: [worst; 3],
            reference_m: [worst; 3],
            voltage_v: [worst; 3],
            current_a: [worst; 3],
            motor_speed_rad_s: [worst; 3],
            engine_speed_rad_s: worst,
            input_shaft_speed_rad_s: worst,
            output_shaft_speed_rad_s: worst,
            engaged_gear: i32::MIN,
            target_gear: i32::MIN,
            phase: u8::MAX,
            vehicle_speed_mps: worst,
            target_speed_mps: worst,
            accel_pedal: worst,
            brake_pedal: worst,
            fault_flags: u32::MAX,
            torque_cut: u8::MAX,
            engine_speed_request_rad_s: worst,
        };
        let mut line = Vec::with_capacity(MAX_LINE_BYTES);
        row.format_into(&mut line);
        assert!(line.len() <= MAX_LINE_BYTES, "{} bytes", line.len());
        assert_eq!(line.capacity(), MAX_LINE_BYTES);
    }
}
