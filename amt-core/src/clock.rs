//! The one notion of time: nanoseconds on a monotonic clock, injected.
//!
//! Real runs read `CLOCK_MONOTONIC`, which is system-wide on Linux, so a timestamp taken in
//! the plant process can be subtracted from one taken in the controller process (transport
//! latency). Lock-step runs and tests use [`ManualClock`], which only moves when told to;
//! [`SteppingClock`] advances on every reading (tests of time budgets).

use std::cell::Cell;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// A source of monotonic time in nanoseconds.
pub trait Clock {
    /// Current time, ns since an arbitrary fixed origin (boot for the real clock); never
    /// decreases.
    fn now_ns(&self) -> u64;
}

/// A clock a thread can wait on (the ticker's periodic sleep).
pub trait WaitClock: Clock {
    /// Returns once the clock reads at least `deadline_ns`. A manual clock jumps there.
    fn sleep_until_ns(&self, deadline_ns: u64);

    /// Spins (never sleeps) until the clock reads at least `deadline_ns` and returns the
    /// reading. A manual clock jumps there (it would never get there by itself).
    fn spin_until_ns(&self, deadline_ns: u64) -> u64 {
        let mut now = self.now_ns();
        while now < deadline_ns {
            std::hint::spin_loop();
            now = self.now_ns();
        }
        now
    }
}

impl<C: Clock + ?Sized> Clock for Box<C> {
    fn now_ns(&self) -> u64 {
        (**self).now_ns()
    }
}

impl<C: Clock + ?Sized> Clock for &C {
    fn now_ns(&self) -> u64 {
        (**self).now_ns()
    }
}

/// `CLOCK_MONOTONIC`, shared by all processes on the machine.
#[derive(Clone, Copy, Debug, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        monotonic_now_ns()
    }
}

impl WaitClock for MonotonicClock {
    fn sleep_until_ns(&self, deadline_ns: u64) {
        let ts = ns_to_timespec(deadline_ns);
        loop {
            // SAFETY: `ts` is a valid timespec; the remainder pointer may be null with
            // TIMER_ABSTIME.
            let rc = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &ts,
                    std::ptr::null_mut(),
                )
            };
            if rc != libc::EINTR {
                return;
            }
        }
    }
}

/// Reads `CLOCK_MONOTONIC` in ns (no allocation, a vDSO call on Linux). Prefer an injected
/// [`Clock`]; this is for the clock implementation and for kernel waits whose deadline is
/// on `CLOCK_MONOTONIC` by definition.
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

/// A `timespec` as ns (negative fields count as 0).
pub fn timespec_to_ns(ts: &libc::timespec) -> u64 {
    let secs = u64::try_from(ts.tv_sec).unwrap_or(0);
    let nanos = u64::try_from(ts.tv_nsec).unwrap_or(0);
    secs.saturating_mul(1_000_000_000).saturating_add(nanos)
}

/// ns as a `timespec` (absolute deadlines for `clock_nanosleep` and `ppoll`).
pub fn ns_to_timespec(ns: u64) -> libc::timespec {
    // Both parts fit: seconds since boot are far below i64::MAX, nanos below 1e9.
    libc::timespec {
        tv_sec: libc::time_t::try_from(ns / 1_000_000_000).unwrap_or(libc::time_t::MAX),
        tv_nsec: libc::c_long::try_from(ns % 1_000_000_000).unwrap_or(0),
    }
}

/// A clock that stands still until moved: lock-step runs (moved to tick × dt) and tests.
///
/// Clones share one reading, so the node that drives it and the MPC that measures its
/// budget on it see the same time. Never moves backwards.
#[derive(Clone, Debug, Default)]
pub struct ManualClock {
    now_ns: Arc<AtomicU64>,
}

impl ManualClock {
    /// A clock reading `start_ns`.
    pub fn new(start_ns: u64) -> Self {
        Self {
            now_ns: Arc::new(AtomicU64::new(start_ns)),
        }
    }

    /// Moves the clock forward by `dt_ns`.
    pub fn advance(&self, dt_ns: u64) {
        let now = self.now_ns.load(Ordering::Relaxed);
        self.now_ns
            .store(now.saturating_add(dt_ns), Ordering::Relaxed);
    }

    /// Sets the clock; refuses to go backwards (a monotonic clock never does).
    pub fn set(&self, now_ns: u64) {
        self.now_ns.fetch_max(now_ns, Ordering::Relaxed);
    }
}

impl Clock for ManualClock {
    fn now_ns(&self) -> u64 {
        self.now_ns.load(Ordering::Relaxed)
    }
}

impl WaitClock for ManualClock {
    fn sleep_until_ns(&self, deadline_ns: u64) {
        self.set(deadline_ns);
    }

    fn spin_until_ns(&self, deadline_ns: u64) -> u64 {
        self.set(deadline_ns);
        self.now_ns()
    }
}

/// A clock that advances by a fixed step on every reading (tests of time budgets: a solve
/// that reads the clock often runs out of time).
#[derive(Debug, Default)]
pub struct SteppingClock {
    now: Cell<u64>,
    step_ns: u64,
}

impl SteppingClock {
    /// Starts at 0 and advances `step_ns` per reading.
    pub fn new(step_ns: u64) -> Self {
        Self {
            now: Cell::new(0),
            step_ns,
        }
    }
}

impl Clock for SteppingClock {
    fn now_ns(&self) -> u64 {
        let t = self.now.get();
        self.now.set(t.saturating_add(self.step_ns));
        t
    }
}

/// A point in time after which a computation should give up (an MPC solve's budget).
#[derive(Clone, Copy)]
pub struct Deadline<'a> {
    /// The clock to read.
    pub clock: &'a dyn Clock,
    /// Absolute deadline on `clock`, ns; `None` = no deadline.
    pub at_ns: Option<u64>,
}

impl Deadline<'_> {
    /// True once the deadline has passed.
    pub fn passed(&self) -> bool {
        match self.at_ns {
            Some(t) => self.clock.now_ns() > t,
            None => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_clock_never_goes_back_and_moves_with_sleep() {
        let clock = MonotonicClock;
        let a = clock.now_ns();
        clock.sleep_until_ns(a + 2_000_000);
        let b = clock.now_ns();
        assert!(b >= a + 2_000_000, "a={a} b={b}");
    }

    #[test]
    fn manual_clock_moves_only_forward_on_request_and_clones_share_it() {
        let clock = ManualClock::new(10);
        let view = clock.clone();
        assert_eq!(view.now_ns(), 10);
        clock.advance(5);
        assert_eq!(view.now_ns(), 15);
        clock.set(12);
        assert_eq!(view.now_ns(), 15);
        view.sleep_until_ns(100);
        assert_eq!(clock.now_ns(), 100);
    }

    #[test]
    fn stepping_clock_advances_per_reading() {
        let clock = SteppingClock::new(7);
        assert_eq!([clock.now_ns(), clock.now_ns(), clock.now_ns()], [0, 7, 14]);
    }

    #[test]
    fn timespec_conversion_round_trips() {
        for ns in [0_u64, 1, 999_999_999, 1_000_000_000, 123_456_789_012_345] {
            assert_eq!(timespec_to_ns(&ns_to_timespec(ns)), ns);
        }
    }
}
