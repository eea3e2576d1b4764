//! The candump log format: what `candump -L` writes and `canplayer` replays, one frame per
//! line, so that a run's bus traffic can be inspected and replayed with can-utils,
//! python-can or cantools.
//!
//! ```text
//! (1436509052.249713) vcan0 044#2A366C2BBA
//! (1436509052.449847) vcan0 12345678##100112233445566778899AABBCCDDEEFF
//! ```
//!
//! - `(<seconds>.<microseconds>)`: exactly six digits after the point. The writer pads the
//!   seconds to ten digits as candump does; the origin is whatever the caller's
//!   timestamps count from (the epoch for candump, the run's start for a simulation).
//! - the interface name;
//! - the frame: the identifier in hex, three digits for a standard (11-bit) one, eight for
//!   an extended (29-bit) one; then `#` and the payload as uppercase hex pairs for a
//!   classic frame, or `##`, one hex digit of CAN FD flags (bit 0 BRS: the data phase at
//!   the fast bit rate, bit 1 ESI: the sender is error passive, bit 2 FDF: set by newer
//!   kernels on every FD frame) and the payload for a CAN FD frame;
//! - optionally (`candump -x`), ` R` or ` T`: received or transmitted by the logging
//!   interface.
//!
//! The writer refuses interface names that are not 1 to 15 ASCII letters and digits:
//! cantools' log reader matched names with `[a-zA-Z0-9]+` before its 45 releases (so `_`
//! and `-` made a line unreadable there), and Linux names are at most 15 bytes. The reader
//! takes any name. Remote, error and CAN XL frames and the classic `_<dlc>` suffix cannot
//! be represented by [`CanFrame`] and are reported as unsupported.
//!
//! Other readers of these logs:
//! - `socketcan::dump::Reader` (socketcan 4) reads classic and FD lines alike, the FD
//!   flags included (it adds FDF to the flags it reads); it does not skip empty lines and
//!   wants exactly six fractional digits, which this writer always writes (tested);
//! - python-can 4.6's `can.CanutilsLogReader` reads every frame, FD lines with their BRS
//!   flag included; cantools 45.1's `cantools.logreader.Parser` reads every frame's id and
//!   data but keeps no FD or BRS flag (checked by hand, not in the tests).

use std::io::{self, BufRead, Read, Write};

use crate::frame::{CanFrame, FD_MAX_LEN, FrameError, MAX_EXTENDED_ID, MAX_STANDARD_ID};

/// Longest interface name the writer accepts (Linux `IFNAMSIZ` less the terminator).
pub const MAX_IFACE_LEN: usize = 15;

/// CAN FD flag: bit rate switch.
const FLAG_BRS: u8 = 0x1;
/// CAN FD flag: error state indicator.
const FLAG_ESI: u8 = 0x2;
/// CAN FD flag: FD frame (newer kernels set it on every FD frame; redundant with `##`).
const FLAG_FDF: u8 = 0x4;

/// Longest line: parenthesis, 20 digits of seconds, point, 6 digits, parenthesis and
/// space, the name, space, 8 digits of id, `##`, the flags digit, 128 hex digits, newline.
const MAX_LINE_LEN: usize = 1 + 20 + 1 + 6 + 2 + MAX_IFACE_LEN + 1 + 8 + 2 + 1 + 2 * FD_MAX_LEN + 1;

/// Longest line the reader takes before giving up on it (well above any real line, so
/// that a binary file cannot make it buffer without bound).
const MAX_READ_LINE_LEN: usize = 4096;

const HEX_DIGITS: &[u8; 16] = b"0123456789ABCDEF";

/// A frame the [`CandumpWriter`] could not write.
#[derive(Debug, thiserror::Error)]
pub enum CandumpWriteError {
    /// The interface name is not 1 to 15 ASCII letters and digits.
    #[error(
        "interface name {name:?}: must be 1 to {MAX_IFACE_LEN} ASCII letters and digits \
         (log readers such as cantools reject other characters)"
    )]
    BadInterface {
        /// The rejected name.
        name: String,
    },
    /// The output failed.
    #[error("writing the candump log: {0}")]
    Io(#[from] io::Error),
}

/// Writes frames as candump log lines to any [`io::Write`] (buffer it, e.g. with
/// [`io::BufWriter`], for a file). Each line is formatted on the stack: writing does not
/// allocate.
#[derive(Debug)]
pub struct CandumpWriter<W: Write> {
    out: W,
}

/// A fixed-size line being formatted.
struct LineBuffer {
    bytes: [u8; MAX_LINE_LEN],
    len: usize,
}

impl LineBuffer {
    fn new() -> Self {
        Self {
            bytes: [0; MAX_LINE_LEN],
            len: 0,
        }
    }

    // The callers stay within MAX_LINE_LEN, which is computed from the longest line.
    fn push(&mut self, byte: u8) {
        if let Some(slot) = self.bytes.get_mut(self.len) {
            *slot = byte;
            self.len += 1;
        }
    }

    fn push_all(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.push(b);
        }
    }

    /// `value` in decimal, left-padded with zeros to `width` digits.
    fn push_decimal(&mut self, mut value: u64, width: usize) {
        let mut digits = [b'0'; 20];
        let mut count = 0;
        while value > 0 || count == 0 {
            digits[19 - count] = b'0' + (value % 10) as u8;
            value /= 10;
            count += 1;
        }
        let shown = count.max(width.min(20));
        self.push_all(&digits[20 - shown..]);
    }

    /// The low `nibbles` hex digits of `value`, most significant first.
    fn push_hex(&mut self, value: u32, nibbles: u32) {
        for i in (0..nibbles).rev() {
            self.push(HEX_DIGITS[((value >> (4 * i)) & 0xF) as usize]);
        }
    }

    fn as_bytes(&self) -> &[u8] {
        &self.bytes[..self.len]
    }
}

fn is_loggable_iface(name: &str) -> bool {
    (1..=MAX_IFACE_LEN).contains(&name.len()) && name.bytes().all(|b| b.is_ascii_alphanumeric())
}

impl<W: Write> CandumpWriter<W> {
    /// A writer to `out`.
    pub fn new(out: W) -> Self {
        Self { out }
    }

    /// Writes one line: `frame` seen on interface `iface` at `timestamp_ns` (ns from any
    /// origin; the log keeps microseconds, the rest is truncated).
    pub fn write(
        &mut self,
        timestamp_ns: u64,
        iface: &str,
        frame: &CanFrame,
    ) -> Result<(), CandumpWriteError> {
        if !is_loggable_iface(iface) {
            return Err(CandumpWriteError::BadInterface {
                name: iface.to_owned(),
            });
        }
        let mut line = LineBuffer::new();
        line.push(b'(');
        line.push_decimal(timestamp_ns / 1_000_000_000, 10);
        line.push(b'.');
        line.push_decimal(timestamp_ns % 1_000_000_000 / 1_000, 6);
        line.push_all(b") ");
        line.push_all(iface.as_bytes());
        line.push(b' ');
        if frame.is_extended() {
            line.push_hex(frame.id(), 8);
        } else {
            line.push_hex(frame.id(), 3);
        }
        line.push(b'#');
        if frame.is_fd() {
            line.push(b'#');
            // `CanFrame` has no ESI; FDF is implied by `##` (and not written, like older
            // can-utils and the format's documentation).
            let flags = if frame.bit_rate_switch() { FLAG_BRS } else { 0 };
            line.push_hex(u32::from(flags), 1);
        }
        for &byte in frame.data() {
            line.push_hex(u32::from(byte), 2);
        }
        line.push(b'\n');
        self.out.write_all(line.as_bytes())?;
        Ok(())
    }

    /// Flushes the output.
    pub fn flush(&mut self) -> Result<(), CandumpWriteError> {
        self.out.flush()?;
        Ok(())
    }

    /// The output.
    pub fn get_ref(&self) -> &W {
        &self.out
    }

    /// The output, unflushed.
    pub fn into_inner(self) -> W {
        self.out
    }
}

/// Which way a logged frame went on the logging interface (`candump -x`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    /// Received (`R`).
    Received,
    /// Transmitted (`T`).
    Transmitted,
}

/// One line of a candump log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CandumpRecord {
    /// When the frame was seen, ns from the log's origin (microsecond resolution).
    pub timestamp_ns: u64,
    /// The interface it was seen on.
    pub iface: String,
    /// The frame.
    pub frame: CanFrame,
    /// The CAN FD error state indicator (flag bit 1): the sender was error passive.
    /// [`CanFrame`] does not carry it, so it is kept here.
    pub error_state_indicator: bool,
    /// Received or transmitted, when the log says (`candump -x`).
    pub direction: Option<Direction>,
}

/// What is wrong with one candump line.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CandumpLineError {
    /// The line ends before a required field.
    #[error("missing {0}")]
    Missing(&'static str),
    /// The timestamp is not `(<seconds>.<six digits>)` or does not fit in u64 ns.
    #[error("timestamp {0:?} is not (<seconds>.<six digits>) within u64 nanoseconds")]
    BadTimestamp(String),
    /// The frame field has no `#` after the identifier.
    #[error("frame {0:?} is not <id>#<data> or <id>##<flags><data>")]
    BadFrame(String),
    /// The identifier is not 3 or 8 hex digits, or does not fit its width.
    #[error("identifier {0:?} is not 3 hex digits up to 7FF or 8 hex digits up to 1FFFFFFF")]
    BadId(String),
    /// The payload is not hex pairs.
    #[error("payload {0:?} is not pairs of hex digits")]
    BadData(String),
    /// The CAN FD flags are not one hex digit of known flags.
    #[error("CAN FD flags {0:?} are not one hex digit of BRS (1), ESI (2) and FDF (4)")]
    BadFdFlags(String),
    /// A frame kind this crate's [`CanFrame`] cannot hold.
    #[error("unsupported: {0}")]
    Unsupported(&'static str),
    /// The payload length does not exist for the frame kind.
    #[error(transparent)]
    Frame(#[from] FrameError),
    /// The optional field after the frame is not `R` or `T`.
    #[error("direction {0:?} is not R or T")]
    BadDirection(String),
    /// More fields than timestamp, interface, frame and direction.
    #[error("unexpected text after the frame: {0:?}")]
    TrailingText(String),
    /// The line is longer than any candump line can be.
    #[error("line longer than {MAX_READ_LINE_LEN} bytes")]
    TooLong,
}

/// A candump log that could not be read. Names the line (counted from 1).
#[derive(Debug, thiserror::Error)]
pub enum CandumpReadError {
    /// The line is not a candump line.
    #[error("candump log line {line}: {error}")]
    Line {
        /// The line number, from 1.
        line: usize,
        /// What is wrong with it.
        error: CandumpLineError,
    },
    /// Reading failed (including text that is not UTF-8).
    #[error("candump log line {line}: {source}")]
    Io {
        /// The line number, from 1.
        line: usize,
        /// The I/O error.
        source: io::Error,
    },
}

impl CandumpReadError {
    /// The line number the error is about, from 1.
    pub fn line(&self) -> usize {
        match self {
            Self::Line { line, .. } | Self::Io { line, .. } => *line,
        }
    }
}

/// Reads a candump log line by line from any [`io::BufRead`], skipping empty lines. Also
/// an [`Iterator`] of records. After an error, reading continues with the next line.
#[derive(Debug)]
pub struct CandumpReader<R: BufRead> {
    input: R,
    line: String,
    line_number: usize,
}

impl<R: BufRead> CandumpReader<R> {
    /// A reader of `input`.
    pub fn new(input: R) -> Self {
        Self {
            input,
            line: String::with_capacity(256),
            line_number: 0,
        }
    }

    /// The next record, or `None` at the end of the log.
    pub fn read_record(&mut self) -> Result<Option<CandumpRecord>, CandumpReadError> {
        loop {
            self.line.clear();
            self.line_number += 1;
            let line = self.line_number;
            let limit = (MAX_READ_LINE_LEN + 1) as u64;
            let read = (&mut self.input)
                .take(limit)
                .read_line(&mut self.line)
                .map_err(|source| CandumpReadError::Io { line, source })?;
            if read == 0 {
                return Ok(None);
            }
            if read > MAX_READ_LINE_LEN && !self.line.ends_with('\n') {
                self.skip_rest_of_line()
                    .map_err(|source| CandumpReadError::Io { line, source })?;
                return Err(CandumpReadError::Line {
                    line,
                    error: CandumpLineError::TooLong,
                });
            }
            if self.line.trim().is_empty() {
                continue;
            }
            return parse_line(&self.line)
                .map(Some)
                .map_err(|error| CandumpReadError::Line { line, error });
        }
    }

    fn skip_rest_of_line(&mut self) -> io::Result<()> {
        loop {
            let buffer = self.input.fill_buf()?;
            if buffer.is_empty() {
                return Ok(());
            }
            match buffer.iter().position(|&b| b == b'\n') {
                Some(end) => {
                    self.input.consume(end + 1);
                    return Ok(());
                }
                None => {
                    let all = buffer.len();
                    self.input.consume(all);
                }
            }
        }
    }
}

impl<R: BufRead> Iterator for CandumpReader<R> {
    type Item = Result<CandumpRecord, CandumpReadError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.read_record().transpose()
    }
}

/// Parses one candump line (surrounding whitespace, the newline included, is ignored).
pub fn parse_line(line: &str) -> Result<CandumpRecord, CandumpLineError> {
    let mut fields = line.split_ascii_whitespace();
    let timestamp = fields
        .next()
        .ok_or(CandumpLineError::Missing("timestamp"))?;
    let timestamp_ns = parse_timestamp(timestamp)?;
    let iface = fields
        .next()
        .ok_or(CandumpLineError::Missing("interface"))?;
    let frame_text = fields.next().ok_or(CandumpLineError::Missing("frame"))?;
    let (frame, error_state_indicator) = parse_frame(frame_text)?;
    let direction = match fields.next() {
        None => None,
        Some("R" | "r") => Some(Direction::Received),
        Some("T" | "t") => Some(Direction::Transmitted),
        Some(other) => return Err(CandumpLineError::BadDirection(other.to_owned())),
    };
    if let Some(extra) = fields.next() {
        return Err(CandumpLineError::TrailingText(extra.to_owned()));
    }
    Ok(CandumpRecord {
        timestamp_ns,
        iface: iface.to_owned(),
        frame,
        error_state_indicator,
        direction,
    })
}

fn parse_timestamp(text: &str) -> Result<u64, CandumpLineError> {
    let bad = || CandumpLineError::BadTimestamp(text.to_owned());
    let inner = text
        .strip_prefix('(')
        .and_then(|t| t.strip_suffix(')'))
        .ok_or_else(bad)?;
    let (seconds, micros) = inner.split_once('.').ok_or_else(bad)?;
    let all_digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    if !all_digits(seconds) || micros.len() != 6 || !all_digits(micros) {
        return Err(bad());
    }
    let seconds: u64 = seconds.parse().map_err(|_| bad())?;
    let micros: u64 = micros.parse().map_err(|_| bad())?;
    seconds
        .checked_mul(1_000_000_000)
        .and_then(|ns| ns.checked_add(micros * 1_000))
        .ok_or_else(bad)
}

fn parse_hex_u32(text: &str) -> Option<u32> {
    if text.bytes().all(|b| b.is_ascii_hexdigit()) {
        u32::from_str_radix(text, 16).ok()
    } else {
        None
    }
}

/// Parses `<id>#<data>` or `<id>##<flags><data>`; returns the frame and its ESI flag.
fn parse_frame(text: &str) -> Result<(CanFrame, bool), CandumpLineError> {
    let (id_text, rest) = text
        .split_once('#')
        .ok_or_else(|| CandumpLineError::BadFrame(text.to_owned()))?;
    let bad_id = || CandumpLineError::BadId(id_text.to_owned());
    let raw_id = parse_hex_u32(id_text).ok_or_else(bad_id)?;
    let extended = match id_text.len() {
        3 if raw_id <= MAX_STANDARD_ID => false,
        // CAN_ERR_FLAG: an error frame reported by the controller, not bus data.
        8 if raw_id & 0x2000_0000 != 0 => return Err(CandumpLineError::Unsupported("error frame")),
        8 if raw_id <= MAX_EXTENDED_ID => true,
        _ => return Err(bad_id()),
    };
    if let Some(fd) = rest.strip_prefix('#') {
        if fd.starts_with('#') {
            return Err(CandumpLineError::Unsupported("CAN XL frame"));
        }
        let flags_text = fd
            .get(..1)
            .ok_or(CandumpLineError::Missing("CAN FD flags"))?;
        let flags = parse_hex_u32(flags_text)
            .filter(|&f| f & !u32::from(FLAG_BRS | FLAG_ESI | FLAG_FDF) == 0)
            .ok_or_else(|| CandumpLineError::BadFdFlags(flags_text.to_owned()))?;
        let mut payload = [0u8; FD_MAX_LEN];
        let len = parse_payload(&fd[1..], &mut payload)?;
        let brs = flags & u32::from(FLAG_BRS) != 0;
        let esi = flags & u32::from(FLAG_ESI) != 0;
        Ok((CanFrame::fd(raw_id, extended, brs, &payload[..len])?, esi))
    } else {
        if rest.starts_with(['R', 'r']) {
            return Err(CandumpLineError::Unsupported("remote frame"));
        }
        if rest.contains('_') {
            return Err(CandumpLineError::Unsupported(
                "classic frame with a raw DLC above 8 (`_<dlc>`)",
            ));
        }
        let mut payload = [0u8; FD_MAX_LEN];
        let len = parse_payload(rest, &mut payload)?;
        Ok((CanFrame::classic(raw_id, extended, &payload[..len])?, false))
    }
}

/// Decodes hex pairs into `out`; returns the number of bytes.
fn parse_payload(text: &str, out: &mut [u8; FD_MAX_LEN]) -> Result<usize, CandumpLineError> {
    let bad = || CandumpLineError::BadData(text.to_owned());
    let bytes = text.as_bytes();
    if !bytes.len().is_multiple_of(2) {
        return Err(bad());
    }
    if bytes.len() / 2 > FD_MAX_LEN {
        return Err(CandumpLineError::Frame(FrameError::BadLength {
            kind: "FD",
            len: bytes.len() / 2,
        }));
    }
    let nibble = |b: u8| (b as char).to_digit(16);
    for (slot, pair) in out.iter_mut().zip(bytes.chunks_exact(2)) {
        let high = nibble(pair[0]).ok_or_else(bad)?;
        let low = nibble(pair[1]).ok_or_else(bad)?;
        *slot = (high * 16 + low) as u8;
    }
    Ok(bytes.len() / 2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::FD_LENGTHS;

    fn write_one(timestamp_ns: u64, iface: &str, frame: &CanFrame) -> String {
        let mut writer = CandumpWriter::new(Vec::new());
        writer.write(timestamp_ns, iface, frame).unwrap();
        String::from_utf8(writer.into_inner()).unwrap()
    }

    fn read_all(text: &str) -> Vec<CandumpRecord> {
        CandumpReader::new(text.as_bytes())
            .collect::<Result<Vec<_>, _>>()
            .unwrap()
    }

    #[test]
    fn known_lines_parse_to_the_right_frames() {
        let records = read_all(
            "(1436509052.249713) vcan0 044#2A366C2BBA\n\
             (1436509052.449847) vcan0 12345678##100112233445566778899AABBCCDDEEFF\n",
        );
        assert_eq!(records.len(), 2);
        assert_eq!(records[0].timestamp_ns, 1_436_509_052_249_713_000);
        assert_eq!(records[0].iface, "vcan0");
        assert_eq!(
            records[0].frame,
            CanFrame::classic(0x044, false, &[0x2A, 0x36, 0x6C, 0x2B, 0xBA]).unwrap()
        );
        assert_eq!(records[0].direction, None);
        let payload: Vec<u8> = (0..16).map(|i| i * 0x11).collect();
        assert_eq!(records[1].timestamp_ns, 1_436_509_052_449_847_000);
        assert_eq!(
            records[1].frame,
            CanFrame::fd(0x1234_5678, true, true, &payload).unwrap()
        );
        assert!(!records[1].error_state_indicator);
    }

    #[test]
    fn an_odd_number_of_payload_digits_is_refused() {
        // Flags `1`, then 33 hex digits: half a byte too many. can-utils' parse_canframe
        // refuses it as well.
        let line = "(1436509052.449847) vcan0 12345678##1000112233445566778899AABBCCDDEEFF";
        assert!(matches!(
            parse_line(line),
            Err(CandumpLineError::BadData(_))
        ));
    }

    #[test]
    fn known_frames_are_written_as_candump_writes_them() {
        let classic = CanFrame::classic(0x044, false, &[0x2A, 0x36, 0x6C, 0x2B, 0xBA]).unwrap();
        assert_eq!(
            write_one(1_436_509_052_249_713_999, "vcan0", &classic),
            "(1436509052.249713) vcan0 044#2A366C2BBA\n"
        );
        let payload: Vec<u8> = (0..16).map(|i| i * 0x11).collect();
        let fd = CanFrame::fd(0x1234_5678, true, true, &payload).unwrap();
        assert_eq!(
            write_one(1_436_509_052_449_847_000, "vcan0", &fd),
            "(1436509052.449847) vcan0 12345678##100112233445566778899AABBCCDDEEFF\n"
        );
        let slow_fd = CanFrame::fd(0x7FF, false, false, &[]).unwrap();
        assert_eq!(
            write_one(500_000_000, "can1", &slow_fd),
            "(0000000000.500000) can1 7FF##0\n"
        );
        let empty = CanFrame::classic(0x001, true, &[]).unwrap();
        assert_eq!(
            write_one(u64::MAX, "can0", &empty),
            "(18446744073.709551) can0 00000001#\n"
        );
    }

    #[test]
    fn frames_round_trip_classic_fd_extended_and_every_length() {
        let mut frames = Vec::new();
        for extended in [false, true] {
            let id = if extended { 0x1ABC_DEF0 } else { 0x5A5 };
            for len in 0..=8 {
                let payload: Vec<u8> = (0..len as u8).map(|i| i.wrapping_mul(37)).collect();
                frames.push(CanFrame::classic(id, extended, &payload).unwrap());
            }
            for len in FD_LENGTHS {
                for brs in [false, true] {
                    let payload: Vec<u8> = (0..len as u8).map(|i| 255 - i).collect();
                    frames.push(CanFrame::fd(id, extended, brs, &payload).unwrap());
                }
            }
        }
        frames.push(CanFrame::classic(0, false, &[0xFF; 8]).unwrap());
        frames.push(CanFrame::classic(MAX_EXTENDED_ID, true, &[0; 8]).unwrap());
        let mut writer = CandumpWriter::new(Vec::new());
        for (i, frame) in frames.iter().enumerate() {
            writer
                .write(i as u64 * 1_234_567_000, "can0", frame)
                .unwrap();
        }
        writer.flush().unwrap();
        let text = String::from_utf8(writer.into_inner()).unwrap();
        let records = read_all(&text);
        assert_eq!(records.len(), frames.len());
        for (i, (record, frame)) in records.iter().zip(&frames).enumerate() {
            assert_eq!(&record.frame, frame, "line {}", i + 1);
            assert_eq!(record.timestamp_ns, i as u64 * 1_234_567_000);
            assert_eq!(record.iface, "can0");
        }
    }

    #[test]
    fn the_writer_refuses_interface_names_log_readers_reject() {
        let frame = CanFrame::classic(0x123, false, &[1]).unwrap();
        let mut writer = CandumpWriter::new(Vec::new());
        for name in ["", "can_0", "vcan-1", "can 0", "cän0", "abcdefghijklmnop"] {
            match writer.write(0, name, &frame) {
                Err(CandumpWriteError::BadInterface { name: rejected }) => {
                    assert_eq!(rejected, name);
                }
                other => panic!("{name:?}: {other:?}"),
            }
        }
        assert!(
            writer.get_ref().is_empty(),
            "nothing written for a refused line"
        );
        writer.write(0, "abcdefghijklmno", &frame).unwrap();
    }

    #[test]
    fn the_reader_takes_what_newer_can_utils_write() {
        let records = read_all(
            "\n(0000000001.000001) can0 123##5AA R\n   \n\
             (2.000000) can_fd-0 123##7 T\r\n(3.000000) can0 00000123#01 r\n",
        );
        assert_eq!(records.len(), 3);
        assert_eq!(records[0].timestamp_ns, 1_000_001_000);
        assert_eq!(records[0].direction, Some(Direction::Received));
        assert!(records[0].frame.is_fd() && records[0].frame.bit_rate_switch());
        assert!(!records[0].error_state_indicator);
        assert_eq!(records[1].iface, "can_fd-0");
        assert!(records[1].error_state_indicator);
        assert_eq!(records[1].direction, Some(Direction::Transmitted));
        assert!(records[2].frame.is_extended());
        assert_eq!(records[2].frame.id(), 0x123);
    }

    #[test]
    fn bad_lines_are_named_by_number_and_fault() {
        // The line, and a check of the error it must give.
        type Expectation = fn(&CandumpLineError) -> bool;
        let cases: [(&str, Expectation); 17] = [
            ("(1.000000)", |e| {
                *e == CandumpLineError::Missing("interface")
            }),
            ("(1.000000) can0", |e| {
                *e == CandumpLineError::Missing("frame")
            }),
            ("1.000000 can0 123#", |e| {
                matches!(e, CandumpLineError::BadTimestamp(_))
            }),
            ("(1.00000) can0 123#", |e| {
                matches!(e, CandumpLineError::BadTimestamp(_))
            }),
            ("(1.0000000) can0 123#", |e| {
                matches!(e, CandumpLineError::BadTimestamp(_))
            }),
            ("(99999999999.000000) can0 123#", |e| {
                matches!(e, CandumpLineError::BadTimestamp(_))
            }),
            ("(1.000000) can0 123", |e| {
                matches!(e, CandumpLineError::BadFrame(_))
            }),
            ("(1.000000) can0 800#", |e| {
                matches!(e, CandumpLineError::BadId(_))
            }),
            ("(1.000000) can0 1234#", |e| {
                matches!(e, CandumpLineError::BadId(_))
            }),
            ("(1.000000) can0 12G#", |e| {
                matches!(e, CandumpLineError::BadId(_))
            }),
            ("(1.000000) can0 123#ABC", |e| {
                matches!(e, CandumpLineError::BadData(_))
            }),
            ("(1.000000) can0 123#0011223344556677889", |e| {
                matches!(e, CandumpLineError::BadData(_))
            }),
            ("(1.000000) can0 123#001122334455667788", |e| {
                matches!(e, CandumpLineError::Frame(_))
            }),
            ("(1.000000) can0 123##1001122334455667788", |e| {
                matches!(e, CandumpLineError::Frame(_))
            }),
            ("(1.000000) can0 123##8", |e| {
                matches!(e, CandumpLineError::BadFdFlags(_))
            }),
            ("(1.000000) can0 123#01 X", |e| {
                matches!(e, CandumpLineError::BadDirection(_))
            }),
            ("(1.000000) can0 123#01 R extra", |e| {
                matches!(e, CandumpLineError::TrailingText(_))
            }),
        ];
        for (text, expected) in cases {
            let log = format!("(0.000000) can0 001#\n\n{text}\n(2.000000) can0 002#\n");
            let mut reader = CandumpReader::new(log.as_bytes());
            assert!(reader.read_record().unwrap().is_some());
            let err = reader.read_record().unwrap_err();
            assert_eq!(err.line(), 3, "{text}");
            match &err {
                CandumpReadError::Line { error, .. } => assert!(expected(error), "{text}: {error}"),
                other => panic!("{text}: {other}"),
            }
            assert!(err.to_string().starts_with("candump log line 3: "), "{err}");
            // Reading goes on after a bad line.
            assert_eq!(reader.read_record().unwrap().unwrap().frame.id(), 2);
        }
    }

    #[test]
    fn frames_a_can_frame_cannot_hold_are_unsupported() {
        for (text, what) in [
            ("123#R", "remote frame"),
            ("123#R5", "remote frame"),
            ("20000004#000C000000000000", "error frame"),
            (
                "123#1122334455667788_E",
                "classic frame with a raw DLC above 8 (`_<dlc>`)",
            ),
            ("123###80:00:00000000:11", "CAN XL frame"),
        ] {
            let line = format!("(1.000000) can0 {text}");
            assert_eq!(
                parse_line(&line),
                Err(CandumpLineError::Unsupported(what)),
                "{text}"
            );
        }
    }

    #[test]
    fn an_overlong_line_is_refused_without_buffering_it_all() {
        let log = format!(
            "(1.000000) can0 001#\n{}\n(2.000000) can0 002#\n",
            "A".repeat(100_000)
        );
        let mut reader = CandumpReader::new(io::BufReader::with_capacity(64, log.as_bytes()));
        assert!(reader.read_record().unwrap().is_some());
        let err = reader.read_record().unwrap_err();
        assert!(matches!(
            err,
            CandumpReadError::Line {
                line: 2,
                error: CandumpLineError::TooLong
            }
        ));
        assert!(reader.line.capacity() < 10_000);
        let next = reader.read_record().unwrap().unwrap();
        assert_eq!(next.frame.id(), 2);
    }

    #[test]
    fn text_that_is_not_utf8_is_an_io_error_with_its_line() {
        let log: &[u8] = b"(1.000000) can0 001#\n(2.000000) can\xFF0 002#\n";
        let mut reader = CandumpReader::new(log);
        assert!(reader.read_record().unwrap().is_some());
        let err = reader.read_record().unwrap_err();
        assert!(matches!(err, CandumpReadError::Io { line: 2, .. }), "{err}");
    }

    #[test]
    fn the_longest_line_fits_the_writers_buffer() {
        let frame = CanFrame::fd(MAX_EXTENDED_ID, true, true, &[0xAB; 64]).unwrap();
        let line = write_one(u64::MAX, "abcdefghijklmno", &frame);
        assert_eq!(
            line.len(),
            MAX_LINE_LEN - 9,
            "seconds of u64::MAX ns have 11 digits"
        );
        let record = parse_line(&line).unwrap();
        assert_eq!(record.frame, frame);
        assert_eq!(record.iface, "abcdefghijklmno");
    }
}
