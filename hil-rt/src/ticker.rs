//! Absolute-time periodic ticks on `CLOCK_MONOTONIC`.
//!
//! Deadlines are `start + k * period`, never "now + period", so lateness in one tick does not
//! drift the schedule. The thread sleeps with `clock_nanosleep(TIMER_ABSTIME)`; optionally it
//! wakes `busy_wait_ns` early and spins to the deadline, trading one core's time for a wake-up
//! jitter of a few hundred ns instead of the scheduler's tens of µs.

use crate::clock::{monotonic_now_ns, ns_to_timespec};

/// What one wait on the ticker found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TickWake {
    /// Index of the tick that was due (0 for the first).
    pub tick: u64,
    /// When the tick was due, ns on `CLOCK_MONOTONIC`.
    pub deadline_ns: u64,
    /// When the thread actually got going again, ns on `CLOCK_MONOTONIC`.
    pub woke_ns: u64,
    /// Ticks skipped before this one because the caller came back more than a period late
    /// (the schedule jumps forward rather than firing a burst of catch-up ticks).
    pub skipped: u64,
}

impl TickWake {
    /// How late the wake-up was, ns (0 when on time or early).
    pub fn lateness_ns(&self) -> u64 {
        self.woke_ns.saturating_sub(self.deadline_ns)
    }
}

/// A periodic ticker with absolute deadlines.
#[derive(Debug)]
pub struct Ticker {
    period_ns: u64,
    busy_wait_ns: u64,
    next_deadline_ns: u64,
    next_tick: u64,
}

impl Ticker {
    /// A ticker whose first deadline is one period from now.
    ///
    /// `period_ns` is clamped to at least 1; `busy_wait_ns` is clamped to the period.
    pub fn new(period_ns: u64, busy_wait_ns: u64) -> Self {
        Self::starting_at(monotonic_now_ns(), period_ns, busy_wait_ns)
    }

    /// A ticker whose first deadline is `start_ns + period_ns`.
    pub fn starting_at(start_ns: u64, period_ns: u64, busy_wait_ns: u64) -> Self {
        let period_ns = period_ns.max(1);
        Self {
            period_ns,
            busy_wait_ns: busy_wait_ns.min(period_ns),
            next_deadline_ns: start_ns.saturating_add(period_ns),
            next_tick: 0,
        }
    }

    /// The period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Sleeps until the next deadline and returns what happened. No allocation.
    pub fn wait(&mut self) -> TickWake {
        let mut skipped = 0;
        let now = monotonic_now_ns();
        // More than a whole period late already: skip the deadlines that have passed so the
        // loop does not fire a burst of back-to-back ticks (each would be a deadline miss).
        if now > self.next_deadline_ns.saturating_add(self.period_ns) {
            skipped = (now - self.next_deadline_ns) / self.period_ns;
            self.next_deadline_ns = self
                .next_deadline_ns
                .saturating_add(skipped.saturating_mul(self.period_ns));
            self.next_tick = self.next_tick.saturating_add(skipped);
        }
        let deadline = self.next_deadline_ns;
        let sleep_until = deadline.saturating_sub(self.busy_wait_ns);
        sleep_until_ns(sleep_until);
        let mut woke = monotonic_now_ns();
        while woke < deadline {
            std::hint::spin_loop();
            woke = monotonic_now_ns();
        }
        let wake = TickWake {
            tick: self.next_tick,
            deadline_ns: deadline,
            woke_ns: woke,
            skipped,
        };
        self.next_tick = self.next_tick.saturating_add(1);
        self.next_deadline_ns = deadline.saturating_add(self.period_ns);
        wake
    }
}

/// Sleeps until `deadline_ns` on `CLOCK_MONOTONIC` (absolute), retrying on signals.
pub fn sleep_until_ns(deadline_ns: u64) {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_follow_absolute_deadlines_without_drift() {
        let period = 2_000_000;
        let mut ticker = Ticker::new(period, 0);
        let first = ticker.wait();
        let mut last = first;
        for _ in 0..20 {
            last = ticker.wait();
            assert!(last.woke_ns >= last.deadline_ns);
        }
        // Deadlines are exact multiples of the period after the first, whatever the jitter
        // (unless the test thread was descheduled for a whole period, which skips ticks).
        assert_eq!(
            last.deadline_ns - first.deadline_ns,
            (last.tick - first.tick) * period
        );
        assert_eq!(first.tick, 0);
    }

    #[test]
    fn a_late_caller_skips_missed_deadlines_instead_of_bursting() {
        let period = 1_000_000;
        let mut ticker = Ticker::new(period, 0);
        std::thread::sleep(std::time::Duration::from_millis(10));
        let wake = ticker.wait();
        assert!(wake.skipped >= 8, "skipped {}", wake.skipped);
        assert_eq!(wake.tick, wake.skipped);
        let next = ticker.wait();
        assert_eq!(next.tick, wake.tick + 1);
        assert_eq!(next.deadline_ns, wake.deadline_ns + period);
    }

    #[test]
    fn busy_wait_never_returns_before_the_deadline() {
        let mut ticker = Ticker::new(500_000, 200_000);
        for _ in 0..10 {
            let wake = ticker.wait();
            assert!(wake.woke_ns >= wake.deadline_ns);
        }
    }
}
