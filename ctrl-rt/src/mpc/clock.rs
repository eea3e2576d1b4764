//! The clock the deadline policy reads, injected at construction so the algorithm itself
//! never reads time (lock-step runs and tests pass a deterministic clock).

use std::cell::Cell;

/// A monotonic time source in nanoseconds.
pub trait SolveClock {
    /// Nanoseconds since an arbitrary fixed origin; never decreases.
    fn now_ns(&self) -> u64;
}

/// A clock that never advances: the time budget is never exceeded (lock-step runs).
#[derive(Clone, Copy, Debug, Default)]
pub struct FrozenClock;

impl SolveClock for FrozenClock {
    fn now_ns(&self) -> u64 {
        0
    }
}

/// A clock that advances by a fixed step on every reading (tests of the deadline policy).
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

impl SolveClock for SteppingClock {
    fn now_ns(&self) -> u64 {
        let t = self.now.get();
        self.now.set(t.saturating_add(self.step_ns));
        t
    }
}

/// The host's monotonic clock (`std::time::Instant`), for real-time binaries.
#[derive(Clone, Copy, Debug)]
pub struct MonotonicClock {
    origin: std::time::Instant,
}

impl MonotonicClock {
    /// Starts counting from now.
    pub fn new() -> Self {
        Self {
            origin: std::time::Instant::now(),
        }
    }
}

impl Default for MonotonicClock {
    fn default() -> Self {
        Self::new()
    }
}

impl SolveClock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        u64::try_from(self.origin.elapsed().as_nanos()).unwrap_or(u64::MAX)
    }
}

/// A point in time after which a solve should give up.
#[derive(Clone, Copy)]
pub struct Deadline<'a> {
    /// The clock to read.
    pub clock: &'a dyn SolveClock,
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
