"""What both example controllers share: the iceoryx2 ports of one run, the handshake and
the lock-step answer loop (docs/interface.md, "The handshake and the lock-step protocol").

Only the official PyPI `iceoryx2` package (requirements.txt) and the generated ctypes
structures of ipc-types/python/amt_hil_ipc.py are used; nothing of the Rust code.

A controller is an object with `step(state: PlantState) -> ActuatorCommand`: it fills the
control fields (voltage_v, reference_m, target_gear, phase, torque_cut,
engine_speed_request_rad_s); `Link.run` fills the protocol fields (schema_version,
controller_kind, answers_tick, sequence, controller_pid and the four timestamps).
"""

import ctypes
import os
import sys
import time
from pathlib import Path

import iceoryx2 as iox

# The generated bindings live in ipc-types/python: import them, never redefine them.
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "ipc-types" / "python"))
import amt_hil_ipc as ipc  # noqa: E402

# `ActuatorCommand::controller_kind` / `Heartbeat::controller_kind` of a controller outside
# the project: ipc-types/src/lib.rs has CONTROLLER_KIND_EXTERNAL = 3; the generated Python
# binding does not export the CONTROLLER_KIND_* constants (yet), hence the fallback.
CONTROLLER_KIND_EXTERNAL = getattr(ipc, "CONTROLLER_KIND_EXTERNAL", 3)

# ctrl-rt beats every 20 ms: the plant takes the first heartbeat it reads (no history, so
# one sent before its subscriber existed is lost: keep beating).
HEARTBEAT_INTERVAL_NS = 20_000_000
# Longest sleep on the state event; wakes us for heartbeats and the control messages.
WAIT_SLICE = iox.Duration.from_millis(5)
# No state at all within this long: no plant (the plant's own startup timeout is 10 s).
STARTUP_TIMEOUT_NS = 15_000_000_000
# Silent plant after the first state: check its pid this often, give up after this long
# (the plant re-sends a waiting state every 20 ms, so a live plant is never this silent).
PLANT_SILENCE_NS = 2_000_000_000

# Exit codes of the example clients (README.md).
EXIT_OK = 0
EXIT_USAGE = 2
EXIT_PLANT_ABORTED = 3
EXIT_PLANT_LOST = 4
EXIT_PROTOCOL = 5


class ProtocolError(Exception):
    """The plant did something docs/interface.md does not allow: stop with a message."""


def now_ns() -> int:
    """CLOCK_MONOTONIC, ns: the clock of every timestamp in the protocol."""
    return time.monotonic_ns()


def service_names(prefix: str) -> dict:
    """The six services of a run (docs/interface.md, "The iceoryx2 services")."""
    ok = set("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_-.")
    if not 1 <= len(prefix) <= 48 or not set(prefix) <= ok:
        raise ValueError(f"run prefix {prefix!r}: 1-48 characters of A-Z a-z 0-9 _ - .")
    base = f"amt-hil/{prefix}/"
    return {k: base + k for k in ("state", "command", "control", "heartbeat",
                                  "state-event", "command-event")}


class Link:
    """The controller side of one run: four publish-subscribe ports and two events."""

    def __init__(self, prefix: str, node_name: str, kind: int = CONTROLLER_KIND_EXTERNAL):
        iox.set_log_level(iox.LogLevel.Error)  # no "no config file" warning
        names = service_names(prefix)
        self.kind = kind
        self.pid = os.getpid()
        self.node = (iox.NodeBuilder.new()
                     .name(iox.NodeName.new(node_name))
                     # Python handles SIGINT (KeyboardInterrupt) itself.
                     .signal_handling_mode(iox.SignalHandlingMode.Disabled)
                     .create(iox.ServiceType.Ipc))
        # A crashed earlier run may have left nodes behind; harmless to try.
        try:
            self.node.try_cleanup_dead_nodes()
        except Exception:  # noqa: BLE001 (best effort, as the Rust processes do)
            pass
        self.state_sub = self._pubsub(names["state"], ipc.PlantState).subscriber_builder() \
            .buffer_size(ipc.SUBSCRIBER_BUFFER_SIZE).create()
        self.control_sub = self._pubsub(names["control"], ipc.RunControl).subscriber_builder() \
            .buffer_size(ipc.SUBSCRIBER_BUFFER_SIZE).create()
        self.command_pub = self._publisher(names["command"], ipc.ActuatorCommand)
        self.heartbeat_pub = self._publisher(names["heartbeat"], ipc.Heartbeat)
        self.command_notifier = self._event(names["command-event"]).notifier_builder().create()
        self.state_listener = self._event(names["state-event"]).listener_builder().create()
        self.heartbeats_sent = 0
        self.last_heartbeat_ns = 0

    def _pubsub(self, name: str, payload):
        # Exactly the settings of docs/interface.md ("Service settings"), as the plant
        # opens them: whoever comes first creates the service, and a service created with
        # iceoryx2's defaults (buffer 2) would make the plant's open fail.
        try:
            return (self.node.service_builder(iox.ServiceName.new(name))
                    .publish_subscribe(payload)
                    .max_publishers(ipc.MAX_PUBLISHERS)
                    .max_subscribers(ipc.MAX_SUBSCRIBERS)
                    .max_nodes(ipc.MAX_NODES)
                    .subscriber_max_buffer_size(ipc.SUBSCRIBER_BUFFER_SIZE)
                    .history_size(ipc.HISTORY_SIZE)
                    .enable_safe_overflow(ipc.SAFE_OVERFLOW)
                    .open_or_create())
        except Exception as e:
            raise ProtocolError(
                f"service {name}: cannot open it with payload {payload.type_name()} "
                f"({ctypes.sizeof(payload)} bytes, aligned to {ctypes.alignment(payload)}) "
                f"and the settings of docs/interface.md: {type(e).__name__} {e}") from e

    def _publisher(self, name: str, payload):
        try:
            return (self._pubsub(name, payload).publisher_builder()
                    .max_loaned_samples(ipc.MAX_LOANED_SAMPLES).create())
        except iox.PublisherCreateError as e:
            # One publisher per service: a second controller on this prefix is refused.
            raise ProtocolError(f"{name}: another controller is already attached to this "
                                f"run prefix ({e})") from e

    def _event(self, name: str):
        return (self.node.service_builder(iox.ServiceName.new(name)).event()
                .max_nodes(ipc.MAX_NODES)
                .max_notifiers(ipc.MAX_PUBLISHERS)
                .max_listeners(ipc.MAX_SUBSCRIBERS)
                .open_or_create())

    # -- sending -----------------------------------------------------------------------
    def heartbeat(self, now: int) -> None:
        self.heartbeats_sent += 1
        self.last_heartbeat_ns = now
        self.heartbeat_pub.send_copy(ipc.Heartbeat(
            schema_version=ipc.SCHEMA_VERSION, controller_pid=self.pid,
            sequence=self.heartbeats_sent, publish_ns=now_ns(), controller_kind=self.kind))

    def publish_command(self, command) -> None:
        self.command_pub.send_copy(command)
        # The plant may sleep on command-event (lock_step/real_time command_wait = event).
        self.command_notifier.notify()

    # -- receiving ---------------------------------------------------------------------
    @staticmethod
    def _drain(subscriber, payload):
        """Every sample waiting, copied out of shared memory and released at once."""
        out = []
        while True:
            sample = subscriber.receive()
            if sample is None:
                return out
            value = payload()
            ctypes.memmove(ctypes.byref(value), sample.payload_ptr, ctypes.sizeof(payload))
            sample.delete()
            out.append(value)

    # -- the loop ----------------------------------------------------------------------
    def run(self, controller, log=print, real_time=False) -> int:
        """Answers the plant's due states with `controller` until the plant ends the run;
        returns the exit code. In real time the plant steps on without a late answer, so a
        due tick may come after one never answered (a miss); in lock-step that is a
        protocol error."""
        started = now_ns()
        self.heartbeat(started)
        last_tick = None          # tick of the last answer
        last_command = None       # re-published unchanged for a re-sent state
        sequence = 0
        resends = 0
        divisor = None
        plant_pid = 0
        last_state_ns = 0
        while True:
            self.state_listener.timed_wait(WAIT_SLICE)  # woken by the plant's notify
            states = self._drain(self.state_sub, ipc.PlantState)
            received = now_ns()
            for st in states:
                if st.schema_version != ipc.SCHEMA_VERSION:
                    raise ProtocolError(f"state of schema {st.schema_version}, this client "
                                        f"speaks {ipc.SCHEMA_VERSION}")
            if states:
                last_state_ns = received
            # Newest state wins (as ctrl-rt): in lock-step the plant waits at the newest
            # due state, everything before it is answered or needs no answer.
            st = states[-1] if states else None
            if st is not None and st.command_due:
                if divisor is None:
                    divisor = max(1, round(st.control_dt_s / st.plant_dt_s))
                if last_tick is not None and st.tick == last_tick:
                    # A re-sent state already answered: the identical answer, no new step.
                    self.publish_command(last_command)
                    resends += 1
                elif last_tick is not None and st.tick < last_tick:
                    pass  # an old re-send overtaken by our answer: nothing to do
                else:
                    expected = 0 if last_tick is None else last_tick + divisor
                    if st.tick != expected and not real_time:
                        raise ProtocolError(
                            f"due state of tick {st.tick}, expected tick {expected} "
                            f"(lock-step: every {divisor}-th tick is due, none skipped)")
                    command = controller.step(st)
                    done = now_ns()
                    sequence += 1
                    command.schema_version = ipc.SCHEMA_VERSION
                    command.controller_kind = self.kind
                    command.answers_tick = st.tick
                    command.sequence = sequence
                    command.controller_pid = self.pid
                    command.state_publish_ns = st.publish_ns
                    command.state_received_ns = received
                    command.compute_ns = done - received
                    command.publish_ns = now_ns()
                    self.publish_command(command)
                    last_tick, last_command = st.tick, command
            for rc in self._drain(self.control_sub, ipc.RunControl):
                if rc.schema_version != ipc.SCHEMA_VERSION:
                    raise ProtocolError(f"run control of schema {rc.schema_version}")
                plant_pid = rc.plant_pid or plant_pid
                if rc.run_state == ipc.RUN_FINISHED:
                    log(f"plant finished the run at tick {rc.tick}/{rc.ticks_total}: "
                        f"{sequence} answers, {resends} re-sent states answered again")
                    return EXIT_OK
                if rc.run_state == ipc.RUN_ABORTED:
                    log(f"plant ABORTED the run at tick {rc.tick}/{rc.ticks_total} "
                        f"(see its plant-report.json)")
                    return EXIT_PLANT_ABORTED
                if rc.run_state not in (ipc.RUN_STARTING, ipc.RUN_RUNNING):
                    raise ProtocolError(f"unknown run_state {rc.run_state}")
            now = now_ns()
            if now - self.last_heartbeat_ns >= HEARTBEAT_INTERVAL_NS:
                self.heartbeat(now)
            if last_state_ns == 0:
                if now - started > STARTUP_TIMEOUT_NS:
                    log(f"no plant: no state within {STARTUP_TIMEOUT_NS / 1e9:.0f} s")
                    return EXIT_PLANT_LOST
            elif now - last_state_ns > PLANT_SILENCE_NS:
                if not plant_pid or not _alive(plant_pid):
                    log(f"plant lost: silent for {(now - last_state_ns) / 1e9:.1f} s "
                        f"(pid {plant_pid or 'unknown'})")
                    return EXIT_PLANT_LOST


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
        return True
    except ProcessLookupError:
        return False
    except PermissionError:
        return True


def main(make_controller, node_name: str, argv=None) -> int:
    """Runs a controller built by `make_controller(args)`; `args` must hold run_prefix."""
    try:
        controller, args = make_controller(argv)
    except (OSError, ValueError) as e:
        print(f"{node_name}: {e}", file=sys.stderr)
        return EXIT_USAGE
    try:
        link = Link(args.run_prefix, node_name)
        code = link.run(controller, log=lambda m: print(f"{node_name}: {m}", flush=True),
                        real_time=getattr(args, "real_time", False))
    except ProtocolError as e:
        print(f"{node_name}: protocol error: {e}", file=sys.stderr)
        return EXIT_PROTOCOL
    except KeyboardInterrupt:
        return 130
    finish = getattr(controller, "finish", None)
    if finish is not None and code == EXIT_OK:
        code = finish() or code
    return code
