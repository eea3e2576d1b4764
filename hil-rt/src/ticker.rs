//! Absolute-time periodic ticks on an injected clock.
//!
//! Deadlines are `start + k * period`, never "now + period", so lateness in one tick does not
//! drift the schedule. On [`MonotonicClock`] the thread sleeps with
//! `clock_nanosleep(TIMER_ABSTIME)`; optionally it wakes `busy_wait_ns` early and spins to
//! the deadline, trading one core's time for a wake-up jitter of a few hundred ns instead of
//! the scheduler's tens of µs. On a [`amt_core::ManualClock`] the same schedule runs without
//! waiting (tests).

use amt_core::clock::{MonotonicClock, WaitClock};

/// What one wait on the ticker found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TickWake {
    /// Index of the tick that was due (0 for the first).
    pub tick: u64,
    /// When the tick was due, ns on the ticker's clock.
    pub deadline_ns: u64,
    /// When the thread actually got going again, ns on the ticker's clock.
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
pub struct Ticker<C: WaitClock = MonotonicClock> {
    clock: C,
    period_ns: u64,
    busy_wait_ns: u64,
    next_deadline_ns: u64,
    next_tick: u64,
}

impl Ticker<MonotonicClock> {
    /// A ticker on `CLOCK_MONOTONIC` whose first deadline is one period from now.
    pub fn new(period_ns: u64, busy_wait_ns: u64) -> Self {
        Self::on_clock(MonotonicClock, period_ns, busy_wait_ns)
    }
}

impl<C: WaitClock> Ticker<C> {
    /// A ticker on `clock` whose first deadline is one period from its current reading.
    ///
    /// `period_ns` is clamped to at least 1; `busy_wait_ns` is clamped to the period.
    pub fn on_clock(clock: C, period_ns: u64, busy_wait_ns: u64) -> Self {
        let start_ns = clock.now_ns();
        let period_ns = period_ns.max(1);
        Self {
            clock,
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

    /// The clock the ticker waits on.
    pub fn clock(&self) -> &C {
        &self.clock
    }

    /// Sleeps until the next deadline and returns what happened. No allocation.
    pub fn wait(&mut self) -> TickWake {
        let mut skipped = 0;
        let now = self.clock.now_ns();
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
        self.clock
            .sleep_until_ns(deadline.saturating_sub(self.busy_wait_ns));
        let woke = self.clock.spin_until_ns(deadline);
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

#[cfg(test)]
mod tests {
    use amt_core::ManualClock;
    use amt_core::clock::Clock;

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
    fn on_a_manual_clock_a_late_caller_skips_exactly_the_passed_deadlines() {
        let clock = ManualClock::new(1_000);
        let mut ticker = Ticker::on_clock(clock.clone(), 100, 0);
        let first = ticker.wait();
        assert_eq!(
            (first.tick, first.deadline_ns, first.skipped),
            (0, 1_100, 0)
        );
        assert_eq!(first.lateness_ns(), 0);
        // The caller comes back at 1 550: the deadlines 1 200, 1 300 and 1 400 have passed by
        // more than a period, so they are skipped; the tick due at 1 500 is 50 ns late.
        clock.set(1_550);
        let late = ticker.wait();
        assert_eq!(late.skipped, 3);
        assert_eq!(late.tick, 4);
        assert_eq!(late.deadline_ns, 1_500);
        assert_eq!(late.lateness_ns(), 50);
        let next = ticker.wait();
        assert_eq!((next.tick, next.deadline_ns, next.skipped), (5, 1_600, 0));
        assert_eq!(clock.now_ns(), 1_600);
    }

    #[test]
    fn on_a_manual_clock_an_on_time_loop_never_skips_and_never_drifts() {
        let clock = ManualClock::new(0);
        let mut ticker = Ticker::on_clock(clock.clone(), 1_000_000, 200_000);
        for k in 0..1_000_u64 {
            let wake = ticker.wait();
            assert_eq!(wake.tick, k);
            assert_eq!(wake.deadline_ns, (k + 1) * 1_000_000);
            assert_eq!((wake.skipped, wake.lateness_ns()), (0, 0));
            // Work for 0.9 of a period.
            clock.advance(900_000);
        }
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
