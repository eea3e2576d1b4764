//! The one notion of time in the runtime: nanoseconds on a monotonic clock.
//!
//! Real runs read `CLOCK_MONOTONIC`, which is system-wide on Linux, so a timestamp taken in
//! the plant process can be subtracted from one taken in the controller process (transport
//! latency). Tests use [`ManualClock`], which only moves when told to.

use std::cell::Cell;

/// A source of monotonic time in nanoseconds.
pub trait Clock {
    /// Current time, ns since an arbitrary fixed origin (boot for the real clock).
    fn now_ns(&self) -> u64;
}

/// `CLOCK_MONOTONIC`, shared by all processes on the machine.
#[derive(Clone, Copy, Debug, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        monotonic_now_ns()
    }
}

/// Reads `CLOCK_MONOTONIC` in ns (no allocation, a vDSO call on Linux).
pub fn monotonic_now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    if rc != 0 {
        return 0;
    }
    timespec_to_ns(&ts)
}

pub(crate) fn timespec_to_ns(ts: &libc::timespec) -> u64 {
    let secs = u64::try_from(ts.tv_sec).unwrap_or(0);
    let nanos = u64::try_from(ts.tv_nsec).unwrap_or(0);
    secs.saturating_mul(1_000_000_000).saturating_add(nanos)
}

pub(crate) fn ns_to_timespec(ns: u64) -> libc::timespec {
    // Both parts fit: seconds since boot are far below i64::MAX, nanos below 1e9.
    libc::timespec {
        tv_sec: libc::time_t::try_from(ns / 1_000_000_000).unwrap_or(libc::time_t::MAX),
        tv_nsec: libc::c_long::try_from(ns % 1_000_000_000).unwrap_or(0),
    }
}

/// A clock that stands still until advanced: lock-step runs and tests.
#[derive(Debug, Default)]
pub struct ManualClock {
    now_ns: Cell<u64>,
}

impl ManualClock {
    /// A clock reading `start_ns`.
    pub fn new(start_ns: u64) -> Self {
        Self {
            now_ns: Cell::new(start_ns),
        }
    }

    /// Moves the clock forward by `dt_ns`.
    pub fn advance(&self, dt_ns: u64) {
        self.now_ns.set(self.now_ns.get().saturating_add(dt_ns));
    }

    /// Sets the clock; refuses to go backwards (a monotonic clock never does).
    pub fn set(&self, now_ns: u64) {
        if now_ns > self.now_ns.get() {
            self.now_ns.set(now_ns);
        }
    }
}

impl Clock for ManualClock {
    fn now_ns(&self) -> u64 {
        self.now_ns.get()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_clock_never_goes_back_and_moves_with_sleep() {
        let clock = MonotonicClock;
        let a = clock.now_ns();
        std::thread::sleep(std::time::Duration::from_millis(2));
        let b = clock.now_ns();
        assert!(b >= a + 2_000_000, "a={a} b={b}");
    }

    #[test]
    fn manual_clock_moves_only_forward_on_request() {
        let clock = ManualClock::new(10);
        assert_eq!(clock.now_ns(), 10);
        clock.advance(5);
        assert_eq!(clock.now_ns(), 15);
        clock.set(12);
        assert_eq!(clock.now_ns(), 15);
        clock.set(100);
        assert_eq!(clock.now_ns(), 100);
    }

    #[test]
    fn timespec_conversion_round_trips() {
        for ns in [0_u64, 1, 999_999_999, 1_000_000_000, 123_456_789_012_345] {
            assert_eq!(timespec_to_ns(&ns_to_timespec(ns)), ns);
        }
    }
}
