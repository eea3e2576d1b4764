//! An in-memory CAN bus: endpoints in one process, for unit tests and single-process runs.
//!
//! A frame sent by one [`MemoryEndpoint`] is queued at every *other* endpoint of the same
//! [`MemoryBus`] (like CAN without `recv_own_msgs`), in send order, stamped with the bus
//! clock at the moment it is queued. Each endpoint's queue is bounded (its capacity is set
//! when the endpoint is created and allocated then): a frame that finds it full is dropped
//! and counted ([`CanTransport::rx_dropped`]), like a socket's receive buffer. Filters are
//! applied when a frame is queued, so a filtered-out frame takes no room.
//!
//! # Waiting and the clock
//! [`Wait::Until`] deadlines are on the bus clock.
//!
//! - A clock that runs by itself ([`MonotonicClock`](amt_core::clock::MonotonicClock)):
//!   the receiver blocks on a condition variable until a frame is queued or the clock
//!   reads the deadline (re-reading the clock after every wake-up).
//! - A [`ManualClock`] (recognised by [`MemoryBus::new`]): time moves only when the driver
//!   moves it, so a blocking wait would never end by itself. Instead a wait that finds
//!   nothing queued behaves like [`WaitClock::sleep_until_ns`](amt_core::clock::WaitClock)
//!   on that clock: the clock jumps to the deadline (never backwards) and the wait returns
//!   `None` at once. A frame queued before the wait is returned without moving the clock.
//!   Virtual time has no concurrency: a frame that should end a wait must be sent before
//!   it. This keeps lock-step tests deterministic and single-threaded.
//!
//! Only `MonotonicClock`-like clocks exercise the full conformance suite (a frame sent by
//! another thread during a wait ends it).

use std::any::Any;
use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::time::Duration;

use amt_core::clock::{Clock, ManualClock};

use super::{
    BusErrorKind, BusEvent, CanTransport, ReceivedFrame, TransportError, Wait, check_filter_ids,
    passes_filters,
};
use crate::frame::CanFrame;

/// Receive queue capacity of [`MemoryBus::endpoint`], frames (about what a SocketCAN
/// socket's default receive buffer holds).
pub const DEFAULT_QUEUE_CAPACITY: usize = 256;

/// The name every memory endpoint reports ([`CanTransport::name`]).
pub const BUS_NAME: &str = "memory";

enum BusClock {
    /// Runs by itself: waits block in real time.
    Running(Arc<dyn Clock + Send + Sync>),
    /// Moves only when told: waits jump it.
    Manual(ManualClock),
}

impl BusClock {
    fn now_ns(&self) -> u64 {
        match self {
            Self::Running(clock) => clock.now_ns(),
            Self::Manual(clock) => clock.now_ns(),
        }
    }
}

struct Slot {
    /// `false` once the endpoint is dropped: nothing is queued for it any more.
    open: bool,
    capacity: usize,
    queue: VecDeque<BusEvent>,
    filters: Vec<u32>,
    dropped: u64,
}

impl Slot {
    fn offer(&mut self, event: BusEvent) {
        if self.queue.len() < self.capacity {
            // Below the capacity reserved at creation: does not reallocate.
            self.queue.push_back(event);
        } else {
            self.dropped += 1;
        }
    }
}

struct Shared {
    clock: BusClock,
    slots: Mutex<Vec<Slot>>,
    queued: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Vec<Slot>> {
        // A panic while holding the lock cannot leave the queues inconsistent (every
        // update is a single push, pop or assignment), so a poisoned lock is still usable.
        self.slots.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// An in-memory CAN bus. Cheap to clone (clones are the same bus).
#[derive(Clone)]
pub struct MemoryBus {
    shared: Arc<Shared>,
}

impl core::fmt::Debug for MemoryBus {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let manual = matches!(self.shared.clock, BusClock::Manual(_));
        f.debug_struct("MemoryBus")
            .field("endpoints", &self.shared.lock().len())
            .field("manual_clock", &manual)
            .finish()
    }
}

impl MemoryBus {
    /// A bus whose timestamps and deadlines are on `clock`.
    ///
    /// A [`ManualClock`] is recognised and waits jump it (see the [module docs](self));
    /// any other clock is taken to run by itself. (Clones of a `ManualClock` share its
    /// reading, so the driver keeps a clone.)
    pub fn new<C: Clock + Send + Sync + 'static>(clock: C) -> Self {
        let any: &dyn Any = &clock;
        let clock = if let Some(manual) = any.downcast_ref::<ManualClock>() {
            BusClock::Manual(manual.clone())
        } else {
            BusClock::Running(Arc::new(clock))
        };
        Self {
            shared: Arc::new(Shared {
                clock,
                slots: Mutex::new(Vec::new()),
                queued: Condvar::new(),
            }),
        }
    }

    /// A new endpoint with a receive queue of [`DEFAULT_QUEUE_CAPACITY`] frames. `name`
    /// is for diagnostics ([`MemoryEndpoint::endpoint_name`]).
    pub fn endpoint(&self, name: &str) -> MemoryEndpoint {
        self.endpoint_with_capacity(name, DEFAULT_QUEUE_CAPACITY)
    }

    /// A new endpoint whose receive queue holds `capacity` events (at least 1); the queue
    /// is allocated now.
    pub fn endpoint_with_capacity(&self, name: &str, capacity: usize) -> MemoryEndpoint {
        let capacity = capacity.max(1);
        let slot = Slot {
            open: true,
            capacity,
            queue: VecDeque::with_capacity(capacity),
            filters: Vec::new(),
            dropped: 0,
        };
        let mut slots = self.shared.lock();
        // The slot of a dropped endpoint is reused.
        let index = match slots.iter().position(|s| !s.open) {
            Some(index) => {
                slots[index] = slot;
                index
            }
            None => {
                slots.push(slot);
                slots.len() - 1
            }
        };
        MemoryEndpoint {
            shared: Arc::clone(&self.shared),
            index,
            name: name.to_string(),
        }
    }

    /// Queues an error event at every endpoint, as a controller's error frame would be
    /// (tests of a node's bus-off handling).
    pub fn inject_error(&self, kind: BusErrorKind) {
        let mut slots = self.shared.lock();
        for slot in slots.iter_mut().filter(|s| s.open) {
            slot.offer(BusEvent::Error(kind));
        }
        drop(slots);
        self.shared.queued.notify_all();
    }
}

/// One endpoint on a [`MemoryBus`].
pub struct MemoryEndpoint {
    shared: Arc<Shared>,
    index: usize,
    name: String,
}

impl core::fmt::Debug for MemoryEndpoint {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("MemoryEndpoint")
            .field("name", &self.name)
            .field("index", &self.index)
            .finish()
    }
}

impl MemoryEndpoint {
    /// The name given at creation.
    pub fn endpoint_name(&self) -> &str {
        &self.name
    }

    /// Events queued for this endpoint and not yet received.
    pub fn queued(&self) -> usize {
        self.shared.lock()[self.index].queue.len()
    }
}

impl Drop for MemoryEndpoint {
    fn drop(&mut self) {
        let mut slots = self.shared.lock();
        let slot = &mut slots[self.index];
        slot.open = false;
        slot.queue = VecDeque::new();
        slot.filters = Vec::new();
    }
}

impl CanTransport for MemoryEndpoint {
    fn name(&self) -> &str {
        BUS_NAME
    }

    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        let mut slots = self.shared.lock();
        // Stamped under the lock: stamps are in queue order on every endpoint, whichever
        // thread sends.
        let rx_ns = self.shared.clock.now_ns();
        let event = BusEvent::Frame(ReceivedFrame {
            frame: *frame,
            rx_ns,
        });
        for (i, slot) in slots.iter_mut().enumerate() {
            if i != self.index && slot.open && passes_filters(&slot.filters, frame) {
                slot.offer(event);
            }
        }
        drop(slots);
        self.shared.queued.notify_all();
        Ok(())
    }

    fn receive(&mut self, wait: Wait) -> Result<Option<BusEvent>, TransportError> {
        let mut slots = self.shared.lock();
        loop {
            if let Some(event) = slots[self.index].queue.pop_front() {
                return Ok(Some(event));
            }
            let deadline = match wait {
                Wait::Poll => return Ok(None),
                Wait::Until(deadline) => deadline,
            };
            let now = self.shared.clock.now_ns();
            if now >= deadline {
                return Ok(None);
            }
            match &self.shared.clock {
                BusClock::Manual(clock) => {
                    clock.set(deadline);
                    return Ok(None);
                }
                BusClock::Running(_) => {
                    let span = Duration::from_nanos(deadline - now);
                    slots = self
                        .shared
                        .queued
                        .wait_timeout(slots, span)
                        .unwrap_or_else(PoisonError::into_inner)
                        .0;
                }
            }
        }
    }

    fn set_filters(&mut self, ids: &[u32]) -> Result<(), TransportError> {
        check_filter_ids(ids)?;
        let mut slots = self.shared.lock();
        let filters = &mut slots[self.index].filters;
        filters.clear();
        filters.extend_from_slice(ids);
        Ok(())
    }

    fn rx_dropped(&self) -> u64 {
        self.shared.lock()[self.index].dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use amt_core::clock::MonotonicClock;

    fn frame(id: u32, byte: u8) -> CanFrame {
        CanFrame::classic(id, false, &[byte]).unwrap()
    }

    fn got(event: Option<BusEvent>) -> (CanFrame, u64) {
        match event {
            Some(BusEvent::Frame(f)) => (f.frame, f.rx_ns),
            other => panic!("expected a frame, got {other:?}"),
        }
    }

    #[test]
    fn a_frame_reaches_every_other_endpoint_but_not_the_sender() {
        let bus = MemoryBus::new(MonotonicClock);
        let mut a = bus.endpoint("a");
        let mut b = bus.endpoint("b");
        let mut c = bus.endpoint("c");
        a.send(&frame(0x10, 1)).unwrap();
        assert_eq!(got(b.receive(Wait::Poll).unwrap()).0, frame(0x10, 1));
        assert_eq!(got(c.receive(Wait::Poll).unwrap()).0, frame(0x10, 1));
        assert_eq!(a.receive(Wait::Poll).unwrap(), None);
        assert_eq!(a.name(), "memory");
        assert_eq!(c.endpoint_name(), "c");
    }

    #[test]
    fn a_full_queue_drops_and_counts() {
        let bus = MemoryBus::new(MonotonicClock);
        let mut a = bus.endpoint("a");
        let mut b = bus.endpoint_with_capacity("b", 3);
        for i in 0..5 {
            a.send(&frame(0x10, i)).unwrap();
        }
        assert_eq!(b.queued(), 3);
        assert_eq!(b.rx_dropped(), 2);
        // The oldest are kept, in order.
        for i in 0..3 {
            assert_eq!(got(b.receive(Wait::Poll).unwrap()).0, frame(0x10, i));
        }
        assert_eq!(b.receive(Wait::Poll).unwrap(), None);
        assert_eq!(a.rx_dropped(), 0);
    }

    #[test]
    fn a_dropped_endpoint_gets_nothing_and_does_not_block_the_others() {
        let bus = MemoryBus::new(MonotonicClock);
        let mut a = bus.endpoint("a");
        let b = bus.endpoint_with_capacity("b", 1);
        let mut c = bus.endpoint("c");
        drop(b);
        a.send(&frame(0x10, 1)).unwrap();
        a.send(&frame(0x10, 2)).unwrap();
        assert_eq!(got(c.receive(Wait::Poll).unwrap()).0, frame(0x10, 1));
        assert_eq!(got(c.receive(Wait::Poll).unwrap()).0, frame(0x10, 2));
    }

    #[test]
    fn a_manual_clock_jumps_to_the_deadline_when_nothing_is_queued() {
        let clock = ManualClock::new(1_000);
        let bus = MemoryBus::new(clock.clone());
        let mut a = bus.endpoint("a");
        let mut b = bus.endpoint("b");
        // Nothing queued: the wait is over at once and the clock reads the deadline.
        assert_eq!(b.receive(Wait::Until(5_000)).unwrap(), None);
        assert_eq!(clock.now_ns(), 5_000);
        // A deadline in the past does not move the clock back.
        assert_eq!(b.receive(Wait::Until(10)).unwrap(), None);
        assert_eq!(clock.now_ns(), 5_000);
        // A queued frame is returned without moving the clock, stamped at its send.
        clock.advance(500);
        a.send(&frame(0x20, 7)).unwrap();
        clock.advance(100);
        let (f, rx_ns) = got(b.receive(Wait::Until(9_000)).unwrap());
        assert_eq!((f, rx_ns), (frame(0x20, 7), 5_500));
        assert_eq!(clock.now_ns(), 5_600);
    }

    #[test]
    fn injected_errors_reach_every_endpoint_whatever_the_filters() {
        let bus = MemoryBus::new(MonotonicClock);
        let mut a = bus.endpoint("a");
        a.set_filters(&[0x1]).unwrap();
        bus.inject_error(BusErrorKind::BusOff);
        assert_eq!(
            a.receive(Wait::Poll).unwrap(),
            Some(BusEvent::Error(BusErrorKind::BusOff))
        );
    }

    #[test]
    fn filters_refuse_extended_ids_in_the_list() {
        let bus = MemoryBus::new(MonotonicClock);
        let mut a = bus.endpoint("a");
        assert!(matches!(
            a.set_filters(&[0x100, 0x800]),
            Err(TransportError::BadFilterId { id: 0x800 })
        ));
    }

    #[test]
    fn endpoints_are_send_and_object_safe() {
        fn assert_send<T: Send>(_: &T) {}
        let bus = MemoryBus::new(MonotonicClock);
        let a: Box<dyn CanTransport + Send> = Box::new(bus.endpoint("a"));
        assert_send(&a);
        assert_send(&bus);
    }
}
