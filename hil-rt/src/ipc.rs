//! The iceoryx2 ports of the two-process runtime.
//!
//! Four publish-subscribe services and two events per run, all named from one run prefix
//! ([`ipc_types::ServiceNames`]) so parallel runs never meet. Both processes open the
//! services with the same settings (`open_or_create`), so start order does not matter.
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
use ipc_types::{ActuatorCommand, Heartbeat, PlantState, RunControl, ServiceNames};

/// The node type both processes use.
pub type Node = iceoryx2::node::Node<ipc::Service>;

/// An iceoryx2 operation failed.
#[derive(Debug, thiserror::Error)]
#[error("iceoryx2: {what}: {message}")]
pub struct IpcError {
    /// What was being done (names the service).
    pub what: String,
    /// The iceoryx2 error.
    pub message: String,
}

fn err(what: impl Into<String>, e: impl core::fmt::Debug) -> IpcError {
    IpcError {
        what: what.into(),
        message: format!("{e:?}"),
    }
}

/// Publishers per service: the live one plus a dead or restarting one until cleanup.
const MAX_PUBLISHERS: usize = 4;
/// Subscribers per service: likewise.
const MAX_SUBSCRIBERS: usize = 4;
/// Samples a subscriber buffers; older ones are overwritten (safe overflow).
const BUFFER_SIZE: usize = 8;
/// Nodes per service: plant, controller, a restarted controller, leftovers.
const MAX_NODES: usize = 8;

/// Shortest event wait handed to iceoryx2: its waits set `SO_RCVTIMEO` in whole
/// microseconds, and a zero timeout would mean no timeout at all.
pub const MIN_EVENT_WAIT: Duration = Duration::from_micros(1);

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
        .max_publishers(MAX_PUBLISHERS)
        .max_subscribers(MAX_SUBSCRIBERS)
        .max_nodes(MAX_NODES)
        .subscriber_max_buffer_size(BUFFER_SIZE)
        // No history: iceoryx2's history delivery allocates on every send; late joiners are
        // served by the plant's re-sends and periodic heartbeats/control messages instead.
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| err(format!("opening {name}"), e))
}

fn publisher<T>(node: &Node, name: &str) -> Result<Publisher<ipc::Service, T, ()>, IpcError>
where
    T: core::fmt::Debug + iceoryx2::prelude::ZeroCopySend + Copy + 'static,
{
    pubsub::<T>(node, name)?
        .publisher_builder()
        .max_loaned_samples(2)
        .create()
        .map_err(|e| err(format!("publisher on {name}"), e))
}

fn subscriber<T>(node: &Node, name: &str) -> Result<Subscriber<ipc::Service, T, ()>, IpcError>
where
    T: core::fmt::Debug + iceoryx2::prelude::ZeroCopySend + Copy + 'static,
{
    pubsub::<T>(node, name)?
        .subscriber_builder()
        .buffer_size(BUFFER_SIZE)
        .create()
        .map_err(|e| err(format!("subscriber on {name}"), e))
}

fn event(
    node: &Node,
    name: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, IpcError> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_nodes(MAX_NODES)
        .max_notifiers(MAX_PUBLISHERS)
        .max_listeners(MAX_SUBSCRIBERS)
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

/// Waits on `listener` for up to `timeout`, discarding the event ids (they only wake us).
///
/// A signal (Ctrl-C, the launcher's SIGTERM) interrupting the wait is a wake-up like any
/// other, not an error: the caller's loop then sees its shutdown flag and stops cleanly,
/// writing its report.
///
/// The timeout is at least [`MIN_EVENT_WAIT`]: iceoryx2 0.10 waits on a Unix datagram socket
/// with `SO_RCVTIMEO` in whole microseconds, and a timeout under 1 us becomes zero, which the
/// kernel reads as "no timeout": the wait would then block until the next event, forever if
/// the peer is dead (seen: a plant hung after its controller was killed, because its last
/// wait of a tick window had a few hundred nanoseconds left).
fn wait_event(listener: &Listener<ipc::Service>, timeout: Duration) -> Result<(), IpcError> {
    match listener.timed_wait(|_| {}, timeout.max(MIN_EVENT_WAIT)) {
        Ok(_) | Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(()),
        Err(e) => Err(err("waiting for an event", e)),
    }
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
            state: publisher(&node, &names.state)?,
            control: publisher(&node, &names.control)?,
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
    pub fn wait_command_event(&self, timeout: Duration) -> Result<(), IpcError> {
        wait_event(&self.command_event, timeout)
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
            command: publisher(&node, &names.command)?,
            heartbeat: publisher(&node, &names.heartbeat)?,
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
    pub fn wait_state_event(&self, timeout: Duration) -> Result<(), IpcError> {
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
}
