//! The iceoryx2 ports of the two-process runtime.
//!
//! Four publish-subscribe services and two events per run, all named from one run prefix
//! ([`ipc_types::ServiceNames`]) so parallel runs never meet. Both processes open the
//! services with the same settings (`open_or_create`, [`ipc_types::layout::SERVICE_SETTINGS`]),
//! so their start order does not matter. A service an outside process created first with
//! other settings or another payload type is refused with [`IpcError::Incompatible`], which
//! names what this process needs and what the service has.
//! Before opening, each process removes what dead iceoryx2 nodes left behind (a crashed or
//! SIGKILLed run), so leftovers never block the next run; the per-run prefix means they
//! could not collide anyway.
//!
//! Ports are created once at start-up; sending (`send_copy`) and receiving copy a small
//! `Copy` payload through shared memory. One caveat, measured: iceoryx2 0.10 allocates one
//! small reference-counted block (48 bytes, an `Rc` around the loaned chunk's state) per
//! published sample and frees it on send. Our own code allocates nothing per tick; the ports
//! count their sends ([`PlantPorts::samples_sent`], [`CtrlPorts::samples_sent`]) so the
//! zero-allocation test can prove that every remaining allocation is exactly that one.

use core::cell::Cell;
use core::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{NodeBuilder, NodeName, ServiceName, SignalHandlingMode, ipc};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::messaging_pattern::MessagingPattern;
use ipc_types::layout::SERVICE_SETTINGS;
use ipc_types::{ActuatorCommand, Heartbeat, PlantState, RunControl, ServiceNames};

use crate::clock::{monotonic_now_ns, ns_to_timespec};

/// The node type both processes use.
pub type Node = iceoryx2::node::Node<ipc::Service>;

/// An iceoryx2 operation failed.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// An operation of iceoryx2 (or of the wait on its event socket) failed.
    #[error("iceoryx2: {what}: {source}")]
    Failed {
        /// What was being done (names the service).
        what: String,
        /// The typed error iceoryx2 (or the OS) gave, kept for callers that inspect it.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A service of the run exists with a payload type or settings this process cannot use:
    /// another process (an outside controller, say) created it first with others.
    #[error(
        "service {service} exists with a payload or settings this process cannot use \
         ({cause}): this process needs {expected}; the service has {found}. The first process \
         to open a service creates it: start the plant first, or create the services with \
         the types and settings of docs/interface.md"
    )]
    Incompatible {
        /// The service's name.
        service: String,
        /// iceoryx2's own error.
        cause: String,
        /// What this process needs: payload type name, size, alignment and settings.
        expected: String,
        /// What the existing service has.
        found: String,
    },
    /// Another process already holds this role under the same run prefix (one plant and
    /// one controller per run).
    #[error(
        "another {role} is already attached to service {service}: one plant and one \
         controller per run prefix (use a different --run-prefix, or stop the other process)"
    )]
    AlreadyAttached {
        /// `plant` or `controller`.
        role: &'static str,
        /// The service whose single publisher slot is taken.
        service: String,
    },
}

fn err(what: impl Into<String>, e: impl std::error::Error + Send + Sync + 'static) -> IpcError {
    IpcError::Failed {
        what: what.into(),
        source: Box::new(e),
    }
}

/// What a wait on an event found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WaitOutcome {
    /// At least one notification arrived (the data is then read from the subscriber).
    Notified,
    /// The deadline passed without a notification.
    DeadlineReached,
    /// A signal interrupted the wait (the caller checks its shutdown flag).
    Interrupted,
}

/// Creates this process's node (iceoryx2's own signal handling off: we use
/// [`crate::shutdown`]) after cleaning up dead nodes' resources.
pub fn create_node(name: &str) -> Result<Node, IpcError> {
    // iceoryx2 warns on stderr that no config file exists (the defaults are what we want).
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    let node_name = NodeName::new(name).map_err(|e| err(format!("node name {name}"), e))?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| err(format!("creating node {name}"), e))?;
    let _ = node.try_cleanup_dead_nodes();
    Ok(node)
}

fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(|e| err(format!("service name {name}"), e))
}

fn pubsub<T>(
    node: &Node,
    name: &str,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
    IpcError,
>
where
    T: core::fmt::Debug + iceoryx2::prelude::ZeroCopySend + Copy + 'static,
{
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<T>()
        .max_publishers(SERVICE_SETTINGS.max_publishers)
        .max_subscribers(SERVICE_SETTINGS.max_subscribers)
        .max_nodes(SERVICE_SETTINGS.max_nodes)
        .subscriber_max_buffer_size(SERVICE_SETTINGS.subscriber_buffer_size)
        // No history: iceoryx2's history delivery allocates on every send; late joiners are
        // served by the plant's re-sends and periodic heartbeats/control messages instead.
        .history_size(SERVICE_SETTINGS.history_size)
        .enable_safe_overflow(SERVICE_SETTINGS.safe_overflow)
        .open_or_create()
        .map_err(|e| match e {
            PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                cause @ (PublishSubscribeOpenError::IncompatibleTypes
                | PublishSubscribeOpenError::IncompatibleMessagingPattern
                | PublishSubscribeOpenError::DoesNotSupportRequestedMinBufferSize
                | PublishSubscribeOpenError::DoesNotSupportRequestedMinHistorySize
                | PublishSubscribeOpenError::DoesNotSupportRequestedAmountOfPublishers
                | PublishSubscribeOpenError::DoesNotSupportRequestedAmountOfSubscribers
                | PublishSubscribeOpenError::DoesNotSupportRequestedAmountOfNodes
                | PublishSubscribeOpenError::IncompatibleOverflowBehavior),
            ) => IpcError::Incompatible {
                service: name.to_owned(),
                cause: format!("{cause:?}"),
                expected: pubsub_needs::<T>(),
                found: pubsub_found(node, name),
            },
            e => err(format!("opening {name}"), e),
        })
}

/// What [`pubsub`] needs of a service, in words.
fn pubsub_needs<T: iceoryx2::prelude::ZeroCopySend>() -> String {
    let s = SERVICE_SETTINGS;
    // SAFETY: `type_name` is unsafe only because implementors promise uniqueness.
    let type_name = unsafe { <T as iceoryx2::prelude::ZeroCopySend>::type_name() };
    format!(
        "payload {type_name} ({} bytes, aligned to {}), {}",
        core::mem::size_of::<T>(),
        core::mem::align_of::<T>(),
        settings_in_words(
            s.max_publishers,
            s.max_subscribers,
            s.max_nodes,
            s.subscriber_buffer_size,
            s.history_size,
            s.safe_overflow
        )
    )
}

fn settings_in_words(
    publishers: usize,
    subscribers: usize,
    nodes: usize,
    buffer: usize,
    history: usize,
    safe_overflow: bool,
) -> String {
    format!(
        "max {publishers} publisher(s), {subscribers} subscribers, {nodes} nodes, a subscriber \
         buffer of {buffer}, history {history}, safe overflow {}",
        if safe_overflow { "on" } else { "off" }
    )
}

/// What the existing publish-subscribe service `name` has, read from its static config.
fn pubsub_found(node: &Node, name: &str) -> String {
    use iceoryx2::service::Service as _;
    use iceoryx2::service::static_config::messaging_pattern::MessagingPattern as Found;
    let Ok(service) = ServiceName::new(name) else {
        return "an unreadable name".to_owned();
    };
    match ipc::Service::details(&service, node.config(), MessagingPattern::PublishSubscribe) {
        Ok(Some(details)) => match details.static_details.messaging_pattern() {
            Found::PublishSubscribe(c) => {
                let p = &c.message_type_details().payload;
                format!(
                    "payload {} ({} bytes, aligned to {}), {}",
                    p.type_name(),
                    p.size(),
                    p.alignment(),
                    settings_in_words(
                        c.max_publishers(),
                        c.max_subscribers(),
                        c.max_nodes(),
                        c.subscriber_max_buffer_size(),
                        c.history_size(),
                        c.has_safe_overflow()
                    )
                )
            }
            other => format!("another messaging pattern ({other:?})"),
        },
        Ok(None) => "no publish-subscribe service of that name (any more)".to_owned(),
        Err(e) => format!("details iceoryx2 could not read ({e:?})"),
    }
}

fn publisher<T>(
    node: &Node,
    name: &str,
    role: &'static str,
) -> Result<Publisher<ipc::Service, T, ()>, IpcError>
where
    T: core::fmt::Debug + iceoryx2::prelude::ZeroCopySend + Copy + 'static,
{
    use iceoryx2::port::publisher::PublisherCreateError;
    pubsub::<T>(node, name)?
        .publisher_builder()
        .max_loaned_samples(SERVICE_SETTINGS.max_loaned_samples)
        .create()
        .map_err(|e| match e {
            PublisherCreateError::ExceedsMaxSupportedPublishers => IpcError::AlreadyAttached {
                role,
                service: name.to_owned(),
            },
            e => err(format!("publisher on {name}"), e),
        })
}

fn subscriber<T>(node: &Node, name: &str) -> Result<Subscriber<ipc::Service, T, ()>, IpcError>
where
    T: core::fmt::Debug + iceoryx2::prelude::ZeroCopySend + Copy + 'static,
{
    pubsub::<T>(node, name)?
        .subscriber_builder()
        .buffer_size(SERVICE_SETTINGS.subscriber_buffer_size)
        .create()
        .map_err(|e| err(format!("subscriber on {name}"), e))
}

fn event(
    node: &Node,
    name: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, IpcError> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_nodes(SERVICE_SETTINGS.max_nodes)
        .max_notifiers(SERVICE_SETTINGS.max_publishers)
        .max_listeners(SERVICE_SETTINGS.max_subscribers)
        .open_or_create()
        .map_err(|e| err(format!("opening event {name}"), e))
}

fn notifier(node: &Node, name: &str) -> Result<Notifier<ipc::Service>, IpcError> {
    event(node, name)?
        .notifier_builder()
        .create()
        .map_err(|e| err(format!("notifier on {name}"), e))
}

fn listener(node: &Node, name: &str) -> Result<Listener<ipc::Service>, IpcError> {
    event(node, name)?
        .listener_builder()
        .create()
        .map_err(|e| err(format!("listener on {name}"), e))
}

/// Waits on `listener` until `deadline_ns` (`CLOCK_MONOTONIC`) or a notification, and
/// discards the event ids (they only wake us).
///
/// Precise to the timer slack, whatever the kernel's HZ: iceoryx2's own `timed_wait` sleeps
/// in `recvfrom` with `SO_RCVTIMEO`, which the kernel rounds up to whole scheduler ticks
/// (4 ms at HZ = 250: a requested 780 us wait slept 8 ms). Here the listener's socket is
/// polled with `ppoll`, whose timeout is an hrtimer, and only then drained without blocking.
/// A signal (Ctrl-C, the launcher's SIGTERM) is reported as [`WaitOutcome::Interrupted`],
/// not as an error, so the caller stops cleanly and writes its report. Allocation-free.
fn wait_event_until(
    listener: &Listener<ipc::Service>,
    deadline_ns: u64,
) -> Result<WaitOutcome, IpcError> {
    use iceoryx2::prelude::FileDescriptorBased;
    // SAFETY: the descriptor belongs to the listener, which outlives this call; it is only
    // polled, never stored or closed.
    let fd = unsafe { listener.file_descriptor().native_handle() };
    loop {
        match listener.try_wait(|_| {}) {
            Ok(0) => {}
            Ok(_) => return Ok(WaitOutcome::Notified),
            Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => {
                return Ok(WaitOutcome::Interrupted);
            }
            Err(e) => return Err(err("reading an event", e)),
        }
        let now = monotonic_now_ns();
        if now >= deadline_ns {
            return Ok(WaitOutcome::DeadlineReached);
        }
        let timeout = ns_to_timespec(deadline_ns - now);
        let mut pfd = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd; `timeout` is a valid relative timespec; no signal mask.
        let rc = unsafe { libc::ppoll(&mut pfd, 1, &timeout, core::ptr::null()) };
        if rc < 0 {
            let e = std::io::Error::last_os_error();
            if e.raw_os_error() == Some(libc::EINTR) {
                return Ok(WaitOutcome::Interrupted);
            }
            return Err(err("polling the event socket", e));
        }
    }
}

/// [`wait_event_until`] for a relative timeout.
fn wait_event(
    listener: &Listener<ipc::Service>,
    timeout: Duration,
) -> Result<WaitOutcome, IpcError> {
    let timeout_ns = u64::try_from(timeout.as_nanos()).unwrap_or(u64::MAX);
    wait_event_until(listener, monotonic_now_ns().saturating_add(timeout_ns))
}

/// Drains `subscriber`, returning the newest sample if any.
fn latest<T: core::fmt::Debug + iceoryx2::prelude::ZeroCopySend + Copy + 'static>(
    subscriber: &Subscriber<ipc::Service, T, ()>,
) -> Result<Option<T>, IpcError> {
    let mut newest = None;
    loop {
        match subscriber.receive() {
            Ok(Some(sample)) => newest = Some(*sample.payload()),
            Ok(None) => return Ok(newest),
            Err(e) => return Err(err("receiving", e)),
        }
    }
}

/// The plant process's ports.
pub struct PlantPorts {
    /// The node (keeps the ports alive).
    pub node: Node,
    state: Publisher<ipc::Service, PlantState, ()>,
    control: Publisher<ipc::Service, RunControl, ()>,
    command: Subscriber<ipc::Service, ActuatorCommand, ()>,
    heartbeat: Subscriber<ipc::Service, Heartbeat, ()>,
    state_event: Notifier<ipc::Service>,
    command_event: Listener<ipc::Service>,
    sent: Cell<u64>,
}

impl PlantPorts {
    /// Opens every port of the run named by `names`.
    pub fn open(names: &ServiceNames) -> Result<Self, IpcError> {
        let node = create_node("plant-rt")?;
        Ok(Self {
            // The state publisher first: a second plant is refused before it touches anything.
            state: publisher(&node, &names.state, "plant")?,
            control: publisher(&node, &names.control, "plant")?,
            command: subscriber(&node, &names.command)?,
            heartbeat: subscriber(&node, &names.heartbeat)?,
            state_event: notifier(&node, &names.state_event)?,
            command_event: listener(&node, &names.command_event)?,
            sent: Cell::new(0),
            node,
        })
    }

    /// Samples published through these ports so far (all services).
    pub fn samples_sent(&self) -> u64 {
        self.sent.get()
    }

    /// Publishes a state and wakes blocking controllers.
    pub fn publish_state(&self, state: PlantState) -> Result<(), IpcError> {
        self.sent.set(self.sent.get() + 1);
        self.state
            .send_copy(state)
            .map_err(|e| err("publishing the state", e))?;
        self.state_event
            .notify()
            .map_err(|e| err("notifying the state", e))?;
        Ok(())
    }

    /// Publishes the run state.
    pub fn publish_control(&self, control: RunControl) -> Result<(), IpcError> {
        self.sent.set(self.sent.get() + 1);
        self.control
            .send_copy(control)
            .map(|_| ())
            .map_err(|e| err("publishing run control", e))
    }

    /// The next command in arrival order, if any.
    pub fn receive_command(&self) -> Result<Option<ActuatorCommand>, IpcError> {
        match self.command.receive() {
            Ok(Some(sample)) => Ok(Some(*sample.payload())),
            Ok(None) => Ok(None),
            Err(e) => Err(err("receiving a command", e)),
        }
    }

    /// Blocks until a command event or `timeout` (commands are then read with
    /// [`PlantPorts::receive_command`]).
    pub fn wait_command_event(&self, timeout: Duration) -> Result<WaitOutcome, IpcError> {
        wait_event(&self.command_event, timeout)
    }

    /// Blocks until a command event or `deadline_ns` on `CLOCK_MONOTONIC`, precise to the
    /// timer slack (see [`PlantPorts::wait_command_event`]).
    pub fn wait_command_until(&self, deadline_ns: u64) -> Result<WaitOutcome, IpcError> {
        wait_event_until(&self.command_event, deadline_ns)
    }

    /// The newest heartbeat, if any arrived since the last call.
    pub fn latest_heartbeat(&self) -> Result<Option<Heartbeat>, IpcError> {
        latest(&self.heartbeat)
    }
}

/// The controller process's ports.
pub struct CtrlPorts {
    /// The node (keeps the ports alive).
    pub node: Node,
    state: Subscriber<ipc::Service, PlantState, ()>,
    control: Subscriber<ipc::Service, RunControl, ()>,
    command: Publisher<ipc::Service, ActuatorCommand, ()>,
    heartbeat: Publisher<ipc::Service, Heartbeat, ()>,
    command_event: Notifier<ipc::Service>,
    state_event: Listener<ipc::Service>,
    sent: Cell<u64>,
}

impl CtrlPorts {
    /// Opens every port of the run named by `names`.
    pub fn open(names: &ServiceNames) -> Result<Self, IpcError> {
        let node = create_node("ctrl-rt")?;
        Ok(Self {
            state: subscriber(&node, &names.state)?,
            control: subscriber(&node, &names.control)?,
            command: publisher(&node, &names.command, "controller")?,
            heartbeat: publisher(&node, &names.heartbeat, "controller")?,
            command_event: notifier(&node, &names.command_event)?,
            state_event: listener(&node, &names.state_event)?,
            sent: Cell::new(0),
            node,
        })
    }

    /// Samples published through these ports so far (all services).
    pub fn samples_sent(&self) -> u64 {
        self.sent.get()
    }

    /// The next state in arrival order, if any.
    pub fn receive_state(&self) -> Result<Option<PlantState>, IpcError> {
        match self.state.receive() {
            Ok(Some(sample)) => Ok(Some(*sample.payload())),
            Ok(None) => Ok(None),
            Err(e) => Err(err("receiving a state", e)),
        }
    }

    /// Blocks until a state event or `timeout`.
    pub fn wait_state_event(&self, timeout: Duration) -> Result<WaitOutcome, IpcError> {
        wait_event(&self.state_event, timeout)
    }

    /// Publishes a command and wakes a blocking plant.
    pub fn publish_command(&self, command: ActuatorCommand) -> Result<(), IpcError> {
        self.sent.set(self.sent.get() + 1);
        self.command
            .send_copy(command)
            .map_err(|e| err("publishing a command", e))?;
        self.command_event
            .notify()
            .map_err(|e| err("notifying the command", e))?;
        Ok(())
    }

    /// Publishes a heartbeat.
    pub fn publish_heartbeat(&self, heartbeat: Heartbeat) -> Result<(), IpcError> {
        self.sent.set(self.sent.get() + 1);
        self.heartbeat
            .send_copy(heartbeat)
            .map(|_| ())
            .map_err(|e| err("publishing a heartbeat", e))
    }

    /// The newest run-control message, if any arrived since the last call.
    pub fn latest_control(&self) -> Result<Option<RunControl>, IpcError> {
        latest(&self.control)
    }
}

/// A watcher of a run's state: the run-control subscriber alone (the CAN gateway follows
/// the plant's run state without taking a role).
pub struct RunWatch {
    /// The node (keeps the port alive).
    pub node: Node,
    control: Subscriber<ipc::Service, RunControl, ()>,
}

impl RunWatch {
    /// Subscribes to the run control of the run named by `names`, as node `node_name`.
    pub fn open(names: &ServiceNames, node_name: &str) -> Result<Self, IpcError> {
        let node = create_node(node_name)?;
        Ok(Self {
            control: subscriber(&node, &names.control)?,
            node,
        })
    }

    /// The newest run-control message, if any arrived since the last call.
    pub fn latest_control(&self) -> Result<Option<RunControl>, IpcError> {
        latest(&self.control)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc;

    /// A wait with under a microsecond left returns even though no event ever comes (it
    /// used to become an unbounded wait). The watchdog fails the test instead of hanging.
    #[test]
    fn a_sub_microsecond_event_wait_returns_without_an_event() {
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let result = (|| -> Result<(), IpcError> {
                let node = create_node("hil-rt-test")?;
                let name = format!("hil-rt-test-wait-{}", std::process::id());
                let listener = listener(&node, &name)?;
                for nanos in [0, 1, 300, 999] {
                    wait_event(&listener, Duration::from_nanos(nanos))?;
                }
                Ok(())
            })();
            let _ = tx.send(result);
        });
        let result = rx
            .recv_timeout(Duration::from_secs(30))
            .expect("watchdog: a sub-microsecond wait blocked");
        assert!(result.is_ok(), "{result:?}");
    }

    /// A wait with a deadline comes back with `DeadlineReached`, never before the deadline,
    /// when nothing notifies (how close to the deadline it returns is measured by the bench,
    /// not asserted here).
    #[test]
    fn a_deadline_wait_returns_at_the_deadline_not_before() {
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let result = (|| -> Result<Vec<(u64, u64, WaitOutcome)>, IpcError> {
                let node = create_node("hil-rt-test")?;
                let name = format!("hil-rt-test-deadline-{}", std::process::id());
                let listener = listener(&node, &name)?;
                let mut seen = Vec::new();
                for wait_us in [50_u64, 780, 3_000] {
                    let deadline = monotonic_now_ns() + wait_us * 1_000;
                    let outcome = wait_event_until(&listener, deadline)?;
                    seen.push((deadline, monotonic_now_ns(), outcome));
                }
                Ok(seen)
            })();
            let _ = tx.send(result);
        });
        let seen = rx
            .recv_timeout(Duration::from_secs(30))
            .expect("watchdog: a deadline wait blocked")
            .expect("ipc");
        for (deadline, returned, outcome) in seen {
            assert_eq!(outcome, WaitOutcome::DeadlineReached);
            assert!(
                returned >= deadline,
                "returned {returned} < deadline {deadline}"
            );
        }
    }

    /// A notification ends the wait long before its deadline.
    #[test]
    fn a_notification_ends_a_deadline_wait() {
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let result = (|| -> Result<WaitOutcome, IpcError> {
                let node = create_node("hil-rt-test")?;
                let name = format!("hil-rt-test-notify-{}", std::process::id());
                let listener = listener(&node, &name)?;
                let notifier = notifier(&node, &name)?;
                notifier.notify().map_err(|e| err("notify", e))?;
                wait_event_until(&listener, monotonic_now_ns() + 20_000_000_000)
            })();
            let _ = tx.send(result);
        });
        let outcome = rx
            .recv_timeout(Duration::from_secs(10))
            .expect("watchdog: the notification did not end the wait");
        assert_eq!(outcome.expect("ipc"), WaitOutcome::Notified);
    }

    /// One plant and one controller per run prefix: the second of a role is refused with
    /// an error that says so; once the first is gone the role can be taken again.
    #[test]
    fn a_second_plant_or_controller_is_refused() {
        let prefix = format!("hil-rt-single-{}", std::process::id());
        let names = ServiceNames::new(&prefix).expect("prefix");
        let plant = PlantPorts::open(&names).expect("first plant");
        let ctrl = CtrlPorts::open(&names).expect("first controller");
        match PlantPorts::open(&names) {
            Err(IpcError::AlreadyAttached { role, .. }) => assert_eq!(role, "plant"),
            Err(e) => panic!("wrong error for a second plant: {e}"),
            Ok(_) => panic!("a second plant was accepted"),
        }
        match CtrlPorts::open(&names) {
            Err(e @ IpcError::AlreadyAttached { .. }) => {
                assert!(e.to_string().contains("controller"), "{e}");
            }
            Err(e) => panic!("wrong error for a second controller: {e}"),
            Ok(_) => panic!("a second controller was accepted"),
        }
        drop(ctrl);
        CtrlPorts::open(&names).expect("the controller role is free again");
        drop(plant);
    }
}
