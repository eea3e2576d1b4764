//! The one test suite every [`CanTransport`] passes: the contract of the seam, in code.
//!
//! Each check takes two fresh endpoints `a` and `b` on the same otherwise quiet bus, and
//! panics on a violation. [`run`] runs one check on a worker thread under a watchdog, so a
//! transport that hangs fails the test instead of blocking it; the
//! [`transport_conformance_tests!`](crate::transport_conformance_tests) macro writes one
//! `#[test]` per check for an implementation:
//!
//! ```text
//! fn pair() -> (MemoryEndpoint, MemoryEndpoint) { /* two endpoints on one bus */ }
//! can_bridge::transport_conformance_tests!(pair);
//! can_bridge::transport_conformance_tests!(vcan_pair, #[ignore = "needs vcan0"]);
//! ```
//!
//! Time: the checks read `CLOCK_MONOTONIC` and take the transport's deadlines and receive
//! timestamps to be on it (true for SocketCAN, and for a memory bus on
//! [`MonotonicClock`](amt_core::clock::MonotonicClock)). Only lower bounds are asserted on
//! durations, except that a [`Wait::Poll`] must not block for a second.

use std::sync::mpsc;
use std::thread;
use std::time::Duration;

use amt_core::clock::monotonic_now_ns;

use super::{BusEvent, CanTransport, ReceivedFrame, TransportError, Wait};
use crate::frame::{CanFrame, FD_LENGTHS};

/// An endpoint as the checks see it.
pub type Endpoint = dyn CanTransport + Send;

/// One check of the suite.
pub type Check = fn(&mut Endpoint, &mut Endpoint);

/// A check that has not finished after this long fails (the VM's emulated CPU is slow).
pub const WATCHDOG: Duration = Duration::from_secs(120);

/// How far a receive timestamp may lie before its send: the error of the wall-clock to
/// `CLOCK_MONOTONIC` conversion of SocketCAN timestamps.
pub const TIMESTAMP_TOLERANCE_NS: u64 = 2_000_000;

/// Frames of [`a_burst_arrives_complete`]; a transport must queue at least this many.
pub const BURST: usize = 64;

/// How long to wait for a frame that must come.
const ARRIVAL_NS: u64 = 5_000_000_000;

/// How long to listen for frames that must not come.
const QUIET_NS: u64 = 50_000_000;

/// Every check with its name, in the order of the macro's tests.
pub const CHECKS: &[(&str, Check)] = &[
    (
        "frames_arrive_in_order_bit_exact",
        frames_arrive_in_order_bit_exact,
    ),
    (
        "the_sender_does_not_receive_its_own_frames",
        the_sender_does_not_receive_its_own_frames,
    ),
    (
        "poll_on_an_empty_bus_returns_none_at_once",
        poll_on_an_empty_bus_returns_none_at_once,
    ),
    (
        "until_returns_none_at_not_before_the_deadline",
        until_returns_none_at_not_before_the_deadline,
    ),
    (
        "a_frame_sent_during_a_wait_ends_the_wait",
        a_frame_sent_during_a_wait_ends_the_wait,
    ),
    (
        "filters_pass_only_the_listed_ids",
        filters_pass_only_the_listed_ids,
    ),
    (
        "rx_timestamps_are_monotonic_and_between_send_and_receive",
        rx_timestamps_are_monotonic_and_between_send_and_receive,
    ),
    (
        "rx_timestamps_are_arrival_not_read_times",
        rx_timestamps_are_arrival_not_read_times,
    ),
    ("a_burst_arrives_complete", a_burst_arrives_complete),
];

/// Runs `check` on two endpoints from `make`, on a worker thread, failing if it has not
/// finished within [`WATCHDOG`]. A panic of the check is re-raised here.
pub fn run<T, F>(name: &str, make: F, check: Check)
where
    T: CanTransport + Send + 'static,
    F: FnOnce() -> (T, T) + Send + 'static,
{
    let (done_tx, done_rx) = mpsc::channel();
    let handle = thread::Builder::new()
        .name(name.to_string())
        .spawn(move || {
            let (mut a, mut b) = make();
            check(&mut a, &mut b);
            let _ = done_tx.send(());
        })
        .unwrap_or_else(|e| panic!("{name}: cannot spawn the worker thread: {e}"));
    match done_rx.recv_timeout(WATCHDOG) {
        Ok(()) => {
            if let Err(panic) = handle.join() {
                std::panic::resume_unwind(panic);
            }
        }
        Err(mpsc::RecvTimeoutError::Disconnected) => match handle.join() {
            Err(panic) => std::panic::resume_unwind(panic),
            Ok(()) => panic!("{name}: the worker ended without reporting"),
        },
        Err(mpsc::RecvTimeoutError::Timeout) => {
            panic!("{name}: watchdog fired after {WATCHDOG:?}: the transport hangs")
        }
    }
}

/// Runs every check, each on fresh endpoints from `make`.
pub fn run_all<T, F>(make: F)
where
    T: CanTransport + Send + 'static,
    F: Fn() -> (T, T) + Clone + Send + 'static,
{
    for &(name, check) in CHECKS {
        run(name, make.clone(), check);
    }
}

/// One frame of every kind, each with a distinct payload: classic with 0..=8 bytes
/// (standard and extended ids, the largest ids included), and FD with every length of
/// [`FD_LENGTHS`], with and without bit rate switch, standard and extended.
pub fn every_frame_kind() -> Vec<CanFrame> {
    let mut frames = Vec::new();
    let payload = |seed: usize, len: usize| -> Vec<u8> {
        (0..len)
            .map(|k| (seed.wrapping_mul(31) ^ k.wrapping_mul(17) ^ 0xA5) as u8)
            .collect()
    };
    let mut seed = 0;
    for len in 0..=8 {
        for (id, extended) in [
            (0x100 + len as u32, false),
            (0x1ABC_0000 + len as u32, true),
        ] {
            seed += 1;
            frames.push(frame(CanFrame::classic(id, extended, &payload(seed, len))));
        }
    }
    frames.push(frame(CanFrame::classic(0x7FF, false, &[0xFF; 8])));
    frames.push(frame(CanFrame::classic(0x1FFF_FFFF, true, &[0x00; 8])));
    frames.push(frame(CanFrame::classic(0x000, false, &[0x55])));
    for (i, &len) in FD_LENGTHS.iter().enumerate() {
        for brs in [false, true] {
            for (id, extended) in [(0x400 + i as u32, false), (0x0ABC_0400 + i as u32, true)] {
                seed += 1;
                frames.push(frame(CanFrame::fd(id, extended, brs, &payload(seed, len))));
            }
        }
    }
    frames
}

/// Every frame kind arrives at the other endpoint bit-exact and in send order, in both
/// directions, and nothing else arrives.
pub fn frames_arrive_in_order_bit_exact(a: &mut Endpoint, b: &mut Endpoint) {
    let frames = every_frame_kind();
    arrive_in_order_bit_exact(a, b, &frames, "a -> b");
    arrive_in_order_bit_exact(b, a, &frames, "b -> a");
}

fn arrive_in_order_bit_exact(
    tx: &mut Endpoint,
    rx: &mut Endpoint,
    frames: &[CanFrame],
    direction: &str,
) {
    for f in frames {
        send(tx, f);
    }
    for (i, f) in frames.iter().enumerate() {
        let got = expect_frame(rx, "frame of every kind");
        assert!(
            got.frame == *f && got.frame.data() == f.data(),
            "{direction}: frame {i}: sent {f:?} (fd {}, brs {}, extended {}), \
             received {:?} (fd {}, brs {}, extended {})",
            f.is_fd(),
            f.bit_rate_switch(),
            f.is_extended(),
            got.frame,
            got.frame.is_fd(),
            got.frame.bit_rate_switch(),
            got.frame.is_extended(),
        );
    }
    expect_quiet(rx, "after the frames of every kind");
    expect_nothing_queued(tx, "the sender after sending");
}

/// The sender does not receive its own frames; the other endpoint does.
pub fn the_sender_does_not_receive_its_own_frames(a: &mut Endpoint, b: &mut Endpoint) {
    let f = frame(CanFrame::classic(0x321, false, &[1, 2, 3]));
    send(a, &f);
    assert_eq!(expect_frame(b, "a's frame").frame, f);
    expect_quiet(a, "the sender's own frame");
    let g = frame(CanFrame::fd(0x322, false, true, &[4; 16]));
    send(b, &g);
    assert_eq!(expect_frame(a, "b's frame").frame, g);
    expect_quiet(b, "the sender's own frame");
}

/// [`Wait::Poll`] on an empty bus returns `None` without blocking.
pub fn poll_on_an_empty_bus_returns_none_at_once(a: &mut Endpoint, b: &mut Endpoint) {
    for (endpoint, who) in [(&mut *a, "a"), (&mut *b, "b")] {
        for _ in 0..3 {
            let start = monotonic_now_ns();
            let got = receive(endpoint, Wait::Poll);
            let took = monotonic_now_ns() - start;
            assert!(got.is_none(), "{who}: Poll on an empty bus gave {got:?}");
            // Not a timing figure: only "it did not block" (a blocking Poll would wait for
            // a frame that never comes, or for a deadline).
            assert!(took < 1_000_000_000, "{who}: Poll blocked for {took} ns");
        }
    }
}

/// [`Wait::Until`] with nothing coming returns `None`, at the deadline and not before;
/// a deadline in the past returns `None` at once.
pub fn until_returns_none_at_not_before_the_deadline(a: &mut Endpoint, b: &mut Endpoint) {
    for span_ns in [1_000_000, 20_000_000, 100_000_000] {
        let deadline = monotonic_now_ns() + span_ns;
        let got = b
            .receive(Wait::Until(deadline))
            .unwrap_or_else(|e| panic!("receive: {e}"));
        let now = monotonic_now_ns();
        assert!(got.is_none(), "Until on an empty bus gave {got:?}");
        assert!(
            now >= deadline,
            "Until({span_ns} ns from now) returned {} ns early",
            deadline - now
        );
    }
    for past in [0, monotonic_now_ns().saturating_sub(1_000_000)] {
        let got = a
            .receive(Wait::Until(past))
            .unwrap_or_else(|e| panic!("receive: {e}"));
        assert!(got.is_none(), "Until(past) on an empty bus gave {got:?}");
    }
}

/// A frame sent (from another thread) while the other endpoint waits ends the wait, long
/// before the deadline.
pub fn a_frame_sent_during_a_wait_ends_the_wait(a: &mut Endpoint, b: &mut Endpoint) {
    let f = frame(CanFrame::fd(0x0AB, false, true, &[0x5A; 24]));
    let deadline = monotonic_now_ns() + 20_000_000_000;
    let (got, returned_at, sent_at) = thread::scope(|scope| {
        let sender = scope.spawn(move || {
            thread::sleep(Duration::from_millis(100));
            let sent_at = monotonic_now_ns();
            send(a, &f);
            sent_at
        });
        let got = b
            .receive(Wait::Until(deadline))
            .unwrap_or_else(|e| panic!("receive: {e}"));
        let returned_at = monotonic_now_ns();
        let sent_at = sender
            .join()
            .unwrap_or_else(|p| std::panic::resume_unwind(p));
        (got, returned_at, sent_at)
    });
    match got {
        Some(BusEvent::Frame(r)) => {
            assert_eq!(r.frame, f);
            assert!(returned_at >= sent_at, "returned before the frame was sent");
            assert!(
                r.rx_ns + TIMESTAMP_TOLERANCE_NS >= sent_at && r.rx_ns <= returned_at,
                "rx_ns {} outside [{sent_at}, {returned_at}]",
                r.rx_ns
            );
        }
        other => panic!("the wait ended with {other:?}, not with the frame"),
    }
    assert!(
        returned_at < deadline,
        "the wait did not end at the frame but at the deadline"
    );
}

/// Filters pass only data frames with the listed standard ids (not extended frames with
/// the same number), leave the order alone, apply to the receiving endpoint only, are
/// cleared by an empty list, and refuse ids that are not standard.
pub fn filters_pass_only_the_listed_ids(a: &mut Endpoint, b: &mut Endpoint) {
    b.set_filters(&[0x100, 0x200])
        .unwrap_or_else(|e| panic!("set_filters: {e}"));
    let c = |id, extended, byte| frame(CanFrame::classic(id, extended, &[byte]));
    let fd = frame(CanFrame::fd(0x200, false, true, &[5; 12]));
    let marker = c(0x100, false, 0xEE);
    let sent = [
        c(0x100, false, 1),
        c(0x101, false, 2),
        c(0x200, false, 3),
        c(0x100, true, 4),
        fd,
        c(0x300, false, 6),
        frame(CanFrame::fd(0x200, true, false, &[7; 8])),
        c(0x7FF, false, 8),
        marker,
    ];
    for f in &sent {
        send(a, f);
    }
    let expected = [c(0x100, false, 1), c(0x200, false, 3), fd, marker];
    for (i, want) in expected.iter().enumerate() {
        let got = expect_frame(b, "a frame that passes the filter").frame;
        assert_eq!(got, *want, "filtered frame {i}");
    }
    expect_quiet(b, "frames the filter refuses");

    // b's filters do not apply to a.
    let back = c(0x555, false, 9);
    send(b, &back);
    assert_eq!(expect_frame(a, "an unfiltered frame").frame, back);

    // An empty list accepts everything again.
    b.set_filters(&[])
        .unwrap_or_else(|e| panic!("set_filters: {e}"));
    let all = [c(0x300, false, 10), c(0x100, true, 11)];
    for f in &all {
        send(a, f);
    }
    for want in &all {
        assert_eq!(expect_frame(b, "any frame after clearing").frame, *want);
    }

    match b.set_filters(&[0x100, 0x800]) {
        Err(TransportError::BadFilterId { id: 0x800 }) => {}
        other => panic!("set_filters with an extended id gave {other:?}"),
    }
}

/// Receive timestamps never decrease and lie between the start of the send and the end of
/// the receive (less [`TIMESTAMP_TOLERANCE_NS`] before the send), one by one and in a
/// burst.
pub fn rx_timestamps_are_monotonic_and_between_send_and_receive(
    a: &mut Endpoint,
    b: &mut Endpoint,
) {
    let mut previous = 0;
    let mut check = |r: &ReceivedFrame, before_send: u64, after_receive: u64, what: &str| {
        assert!(
            r.rx_ns + TIMESTAMP_TOLERANCE_NS >= before_send,
            "{what}: rx_ns {} is {} ns before the send",
            r.rx_ns,
            before_send - r.rx_ns
        );
        assert!(
            r.rx_ns <= after_receive,
            "{what}: rx_ns {} is {} ns after the receive returned",
            r.rx_ns,
            r.rx_ns - after_receive
        );
        assert!(
            r.rx_ns >= previous,
            "{what}: rx_ns {} before the previous frame's {previous}",
            r.rx_ns
        );
        previous = r.rx_ns;
    };
    for i in 0..20_u8 {
        let f = frame(CanFrame::classic(0x010, false, &[i]));
        let before = monotonic_now_ns();
        send(a, &f);
        let r = expect_frame(b, "a timed frame");
        let after = monotonic_now_ns();
        assert_eq!(r.frame, f);
        check(&r, before, after, "single");
        thread::sleep(Duration::from_millis(1));
    }
    let before = monotonic_now_ns();
    for i in 0..10_u8 {
        send(a, &frame(CanFrame::fd(0x011, false, true, &[i; 8])));
    }
    for _ in 0..10 {
        let r = expect_frame(b, "a frame of a timed burst");
        let after = monotonic_now_ns();
        check(&r, before, after, "burst");
    }
}

/// A receive timestamp is when the frame arrived, not when it was read: a frame left
/// queued for 200 ms carries a stamp from before the wait (SocketCAN: the kernel's stamp
/// is used).
pub fn rx_timestamps_are_arrival_not_read_times(a: &mut Endpoint, b: &mut Endpoint) {
    let f = frame(CanFrame::classic(0x012, false, &[0x12]));
    let sent_at = monotonic_now_ns();
    send(a, &f);
    thread::sleep(Duration::from_millis(200));
    let read_at = monotonic_now_ns();
    let r = expect_frame(b, "a frame left queued");
    assert_eq!(r.frame, f);
    assert!(
        r.rx_ns + TIMESTAMP_TOLERANCE_NS >= sent_at,
        "rx_ns {} is {} ns before the send",
        r.rx_ns,
        sent_at.saturating_sub(r.rx_ns)
    );
    // Generous: the frame reached the queue within 100 ms of the send, and was read 200 ms
    // after it.
    assert!(
        r.rx_ns + 100_000_000 <= read_at,
        "rx_ns {} is the time of the read ({read_at}), not of the arrival (sent at {sent_at})",
        r.rx_ns
    );
}

/// A burst of [`BURST`] frames sent back to back arrives complete and in order, with
/// nothing dropped.
pub fn a_burst_arrives_complete(a: &mut Endpoint, b: &mut Endpoint) {
    let burst: Vec<CanFrame> = (0..BURST)
        .map(|i| {
            let seq = (i as u16).to_le_bytes();
            if i % 2 == 0 {
                frame(CanFrame::classic(
                    0x200 + (i % 8) as u32,
                    false,
                    &[seq[0], seq[1], 0xB0],
                ))
            } else {
                let mut payload = [i as u8; 64];
                payload[..2].copy_from_slice(&seq);
                frame(CanFrame::fd(0x280, false, true, &payload))
            }
        })
        .collect();
    let dropped_before = b.rx_dropped();
    for f in &burst {
        send(a, f);
    }
    for (i, f) in burst.iter().enumerate() {
        let got = expect_frame(b, "a frame of the burst").frame;
        assert_eq!(got, *f, "burst frame {i} of {BURST}");
    }
    expect_quiet(b, "after the burst");
    assert_eq!(
        b.rx_dropped(),
        dropped_before,
        "frames dropped in a burst of {BURST}"
    );
}

/// Sending and receiving (frames queued, an empty Poll, a Until that times out) do not
/// allocate. `allocations` counts the calling thread's allocations (a counting global
/// allocator in the test binary); not part of the macro, since it needs that allocator.
pub fn send_and_receive_do_not_allocate(
    a: &mut Endpoint,
    b: &mut Endpoint,
    allocations: fn() -> u64,
) {
    let frames = [
        frame(CanFrame::classic(0x101, false, &[1, 2, 3, 4, 5, 6, 7, 8])),
        frame(CanFrame::classic(0x1234_5678, true, &[])),
        frame(CanFrame::fd(0x102, false, true, &[9; 64])),
        frame(CanFrame::fd(0x103, true, false, &[3; 12])),
    ];
    // Warm-up: first use of each path (lazy statics in std, thread-locals).
    for f in &frames {
        send(a, f);
        expect_frame(b, "a warm-up frame");
    }
    let _ = b.receive(Wait::Poll);
    let _ = b.receive(Wait::Until(monotonic_now_ns() + 1_000_000));

    let before = allocations();
    let mut received = 0_usize;
    for _ in 0..50 {
        for f in &frames {
            if a.send(f).is_ok() {
                let deadline = monotonic_now_ns() + ARRIVAL_NS;
                if let Ok(Some(BusEvent::Frame(r))) = b.receive(Wait::Until(deadline)) {
                    received += usize::from(r.frame == *f);
                }
            }
        }
        let empty = b.receive(Wait::Poll);
        let timed_out = b.receive(Wait::Until(monotonic_now_ns() + 200_000));
        received += usize::from(matches!((empty, timed_out), (Ok(None), Ok(None))));
    }
    let allocated = allocations() - before;
    assert_eq!(allocated, 0, "allocations on the send/receive path");
    assert_eq!(received, 50 * (frames.len() + 1), "frames lost or wrong");
}

/// Writes one `#[test]` per check of the suite ([`CHECKS`]) for the endpoints made by
/// `$make` (a `fn() -> (T, T)`), each with the given extra attributes (e.g. `#[ignore]`).
#[macro_export]
#[doc(hidden)]
macro_rules! transport_conformance_tests {
    ($make:path $(, #[$attr:meta])* $(,)?) => {
        $crate::__transport_conformance_test!(
            [$make] [$(#[$attr])*]
            frames_arrive_in_order_bit_exact,
            the_sender_does_not_receive_its_own_frames,
            poll_on_an_empty_bus_returns_none_at_once,
            until_returns_none_at_not_before_the_deadline,
            a_frame_sent_during_a_wait_ends_the_wait,
            filters_pass_only_the_listed_ids,
            rx_timestamps_are_monotonic_and_between_send_and_receive,
            rx_timestamps_are_arrival_not_read_times,
            a_burst_arrives_complete,
        );
    };
}

/// One test per check (the recursion of [`transport_conformance_tests!`]).
#[macro_export]
#[doc(hidden)]
macro_rules! __transport_conformance_test {
    ([$make:path] [$(#[$attr:meta])*] $check:ident, $($rest:ident,)*) => {
        $(#[$attr])*
        #[test]
        fn $check() {
            $crate::transport::conformance::run(
                stringify!($check),
                $make,
                $crate::transport::conformance::$check,
            );
        }
        $crate::__transport_conformance_test!([$make] [$(#[$attr])*] $($rest,)*);
    };
    ([$make:path] [$(#[$attr:meta])*]) => {};
}

fn frame(made: Result<CanFrame, crate::frame::FrameError>) -> CanFrame {
    made.unwrap_or_else(|e| panic!("test frame: {e}"))
}

fn receive(endpoint: &mut Endpoint, wait: Wait) -> Option<BusEvent> {
    endpoint
        .receive(wait)
        .unwrap_or_else(|e| panic!("{}: receive: {e}", endpoint.name()))
}

/// Sends, retrying a full transmit queue (real buses drain at their bit rate).
fn send(endpoint: &mut Endpoint, f: &CanFrame) {
    for _ in 0..5_000 {
        match endpoint.send(f) {
            Ok(()) => return,
            Err(TransportError::TxQueueFull) => thread::sleep(Duration::from_millis(1)),
            Err(e) => panic!("{}: send {f:?}: {e}", endpoint.name()),
        }
    }
    panic!(
        "{}: send {f:?}: the transmit queue stays full",
        endpoint.name()
    );
}

/// The next data frame, which must come within [`ARRIVAL_NS`].
fn expect_frame(endpoint: &mut Endpoint, what: &str) -> ReceivedFrame {
    let deadline = monotonic_now_ns() + ARRIVAL_NS;
    loop {
        match receive(endpoint, Wait::Until(deadline)) {
            Some(BusEvent::Frame(r)) => return r,
            Some(BusEvent::Error(kind)) => {
                panic!(
                    "{}: waiting for {what}: bus error {kind:?}",
                    endpoint.name()
                )
            }
            // Interrupted by a signal: wait on.
            None if monotonic_now_ns() < deadline => continue,
            None => panic!(
                "{}: {what} did not arrive within {} ms",
                endpoint.name(),
                ARRIVAL_NS / 1_000_000
            ),
        }
    }
}

/// Nothing arrives for [`QUIET_NS`].
fn expect_quiet(endpoint: &mut Endpoint, what: &str) {
    let deadline = monotonic_now_ns() + QUIET_NS;
    while monotonic_now_ns() < deadline {
        if let Some(event) = receive(endpoint, Wait::Until(deadline)) {
            panic!("{}: {what}: unexpected {event:?}", endpoint.name());
        }
    }
}

/// Nothing is queued right now.
fn expect_nothing_queued(endpoint: &mut Endpoint, what: &str) {
    if let Some(event) = receive(endpoint, Wait::Poll) {
        panic!("{}: {what}: unexpected {event:?}", endpoint.name());
    }
}
