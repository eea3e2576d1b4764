#!/usr/bin/env python3
"""A TCU of its own on the actuator bus: the 1->2 upshift of `shift-1-2` over SocketCAN.

    can_tcu.py --channel vcan0 [--summary tcu.json]

Drives `amt-hil serve shift-1-2 --can IFACE` (the plant and the actuator-ECU emulator, no
TCU of ours) with nothing of the project's Rust code and no iceoryx2: python-can
(socketcan, CAN FD) on the bus, cantools for the DBC (encoding and decoding every frame)
and for AUTOSAR E2E profile 5 (`cantools.autosar.end_to_end`: the CRC of every frame we
send is cantools' own, and the CRC of every frame we receive is checked with it; a
mismatch means our Rust E2E and cantools' disagree, and is counted, never used).

Protocol (docs/interface.md "Over CAN", mirroring can-bridge's TCU gateway):
- `TCU_Alive` (0x110) every 20 ms of wall time, ControllerKind 3 (External): the ECU
  forwards it as the controller's heartbeat, the served plant starts on the first one;
- per control tick the ECU sends `ACT_Status`, `ACT_Current`, `VEH_Driveline` with the tick;
  once all three of a tick are in, the TCU answers with `TCU_ShiftInfo` then
  `TCU_ActuatorCmd` carrying that tick (lock-step: the plant waits for it). A tick sent
  again (the plant re-sends a waiting state every 20 ms) gets the same answer again.
- The bus carries neither the simulated time nor the rates: they are the serve's
  `--rate-hz` / `--controller-divisor` (defaults 1000 Hz / 1), given here again.

The shift itself is simple_controller.py's sequencer and PD (class Shift12), fed from the
bus instead of iceoryx2. The run's end is not on the bus either: the TCU stops on SIGTERM /
SIGINT (check_can.sh sends it when the served run has exited) or after --idle-exit-s of
silence once the run has started; it prints and writes (--summary) its counters.
Exit: 0 shift completed and no CRC mismatch, 1 shift not completed, 6 CRC mismatches,
4 no ECU on the bus (--startup-timeout-s), 5 protocol error.
"""

import signal

# The run's end comes as SIGTERM (check_can.sh): caught from the start, so the counters are
# written even if it comes early.
STOP = []
for _sig in (signal.SIGTERM, signal.SIGINT):
    signal.signal(_sig, lambda *_: STOP.append(True))

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import types  # noqa: E402
from pathlib import Path  # noqa: E402

import can  # noqa: E402
import cantools  # noqa: E402
from cantools.autosar.end_to_end import apply_profile5_crc, check_profile5_crc  # noqa: E402

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
DBC = ROOT / "can-bridge" / "dbc" / "amt_actuators.dbc"

# The sequencer of simple_controller.py, without its iceoryx2 transport: it imports
# `ipc` (the generated ctypes bindings, plain stdlib ctypes) and `main` from common.py,
# which needs the iceoryx2 package. Give it the bindings only.
sys.path.insert(0, str(ROOT / "ipc-types" / "python"))
import amt_hil_ipc as ipc  # noqa: E402

_common = types.ModuleType("common")
_common.ipc, _common.main = ipc, None
sys.modules["common"] = _common
sys.path.insert(0, str(HERE))
from simple_controller import Shift12  # noqa: E402

CONTROLLER_KIND_EXTERNAL = 3     # DBC value table "External"
ALIVE_INTERVAL_S = 0.020         # as ctrl-rt's heartbeat (TCU_Alive GenMsgCycleTime 20)
RX_NAMES = ("ACT_Status", "ACT_Current", "VEH_Driveline")
TX_NAMES = ("TCU_ActuatorCmd", "TCU_ShiftInfo", "TCU_Alive")

EXIT_OK, EXIT_NOT_SHIFTED, EXIT_NO_ECU, EXIT_PROTOCOL, EXIT_CRC = 0, 1, 4, 5, 6


class ProtocolError(Exception):
    pass


def data_id(msg) -> int:
    """The message's E2E data id: DBC attribute E2EDataId."""
    attr = msg.dbc.attributes.get("E2EDataId") if msg.dbc else None
    if attr is None:
        raise ProtocolError(f"{msg.name}: no E2EDataId attribute in the DBC")
    return int(attr.value)


class Tx:
    """One sent message: cantools encodes the signals, cantools' profile 5 the CRC."""

    def __init__(self, msg):
        self.msg, self.data_id, self.counter, self.sent = msg, data_id(msg), 0, 0

    def frame(self, signals: dict) -> can.Message:
        payload = self.msg.encode({"E2E_CRC": 0, "E2E_Counter": self.counter, **signals},
                                  scaling=True, padding=False, strict=True)
        payload = apply_profile5_crc(payload, self.data_id)
        if payload is None:
            raise ProtocolError(f"{self.msg.name}: cantools did not apply profile 5")
        self.counter = (self.counter + 1) & 0xFF
        self.sent += 1
        return can.Message(arbitration_id=self.msg.frame_id, is_extended_id=False,
                           is_fd=True, bitrate_switch=True, data=bytes(payload))


class TickField:
    """A little-endian unsigned signal of the DBC read straight from the payload."""

    def __init__(self, msg, name="Tick"):
        sig = msg.get_signal_by_name(name)
        if sig.byte_order != "little_endian" or sig.is_signed or sig.start % 8 \
                or sig.length % 8:
            raise ProtocolError(f"{msg.name}.{name}: not a byte-aligned little-endian field")
        self.lo, self.hi = sig.start // 8, (sig.start + sig.length) // 8

    def decode(self, data: bytes) -> int:
        return int.from_bytes(data[self.lo:self.hi], "little")


class Rx:
    """One received message's checks: length, cantools' profile 5 CRC, alive counter."""

    def __init__(self, msg):
        self.msg, self.data_id = msg, data_id(msg)
        self.frames = self.crc_ok = self.crc_mismatch = self.length_errors = 0
        self.decode_errors = self.counter_gaps = self.counter_repeats = 0
        self.last_counter = None
        self.tick_signal = TickField(msg)

    def check(self, data: bytes) -> bool:
        """Length, cantools' profile 5 CRC and the alive counter; False: rejected."""
        self.frames += 1
        if len(data) != self.msg.length:
            self.length_errors += 1
            return False
        if not check_profile5_crc(data, self.data_id):
            self.crc_mismatch += 1
            return False
        self.crc_ok += 1
        counter = data[2]
        if self.last_counter is not None:
            delta = (counter - self.last_counter) & 0xFF
            if delta == 0:
                self.counter_repeats += 1
            elif delta != 1:
                self.counter_gaps += 1
        self.last_counter = counter
        return True

    def tick(self, data: bytes) -> int:
        """The Tick signal alone (to file the frame; the full decode is for answered ticks)."""
        return self.tick_signal.decode(data)

    def decode(self, data: bytes):
        try:
            return self.msg.decode(data, decode_choices=False, scaling=True)
        except Exception:  # noqa: BLE001 (counted: a frame cantools cannot decode)
            self.decode_errors += 1
            return None

    def counts(self) -> dict:
        return {k: getattr(self, k) for k in ("frames", "crc_ok", "crc_mismatch",
                                              "length_errors", "decode_errors",
                                              "counter_gaps", "counter_repeats")}


def full_tick(reference: int, low: int) -> int:
    """The 32-bit tick on the bus as the full tick nearest to `reference`."""
    base = reference & ~0xFFFFFFFF
    return min((base - (1 << 32)) | low, base | low, (base + (1 << 32)) | low,
               key=lambda c: abs(c - reference))


def plant_state(tick: int, status: dict, current: dict, drive: dict, plant_dt: float,
                control_dt: float):
    """The fields of a PlantState that Shift12 reads, from one tick's three frames."""
    sensors = types.SimpleNamespace(
        position_m=[status["PositionClutch"], status["PositionSelect"],
                    status["PositionShift"]],
        motor_speed_rad_s=[status["MotorSpeedClutch"], status["MotorSpeedSelect"],
                           status["MotorSpeedShift"]],
        motor_current_a=[current["MotorCurrentClutch"], current["MotorCurrentSelect"],
                         current["MotorCurrentShift"]],
        engine_speed_rad_s=drive["EngineSpeed"],
        input_shaft_speed_rad_s=drive["InputShaftSpeed"],
        output_shaft_speed_rad_s=drive["OutputShaftSpeed"],
        vehicle_speed_mps=drive["VehicleSpeed"],
        accel_pedal=drive["AccelPedal"], brake_pedal=drive["BrakePedal"],
        engaged_gear=int(status["EngagedGear"]),
        fault_flags=int(status["PlantFaults"]),
        supply_voltage_v=current["SupplyVoltage"])
    return types.SimpleNamespace(tick=tick, sim_time_s=tick * plant_dt, plant_dt_s=plant_dt,
                                 control_dt_s=control_dt, sensors=sensors)


class Tcu:
    def __init__(self, args):
        self.args = args
        self.db = cantools.database.load_file(str(DBC))
        self.tx = {n: Tx(self.db.get_message_by_name(n)) for n in TX_NAMES}
        self.rx = {}
        for n in RX_NAMES:
            m = self.db.get_message_by_name(n)
            self.rx[m.frame_id] = Rx(m)
        self.rx_by_name = {r.msg.name: r for r in self.rx.values()}
        self.plant_dt = 1.0 / args.rate_hz
        self.divisor = args.controller_divisor
        self.controller = Shift12(args.start_s)
        self.assembly = {}            # tick -> {name: signals}, incomplete sets
        self.ready = None             # (tick, frames): newest complete set
        self.last_tick = None         # tick of the last answer
        self.last_answer = None       # (shift_info signals, command signals)
        self.answers = self.resends = self.stale = self.incomplete = 0
        self.foreign = self.safe_ticks = 0
        self.safe_reasons = {}
        self.bus = can.Bus(interface="socketcan", channel=args.channel, fd=True,
                           receive_own_messages=False,
                           can_filters=[{"can_id": i, "can_mask": 0x7FF, "extended": False}
                                        for i in self.rx])

    def send_alive(self):
        self.bus.send(self.tx["TCU_Alive"].frame({
            "ControllerKind": CONTROLLER_KIND_EXTERNAL, "ControllerPid": os.getpid()}))

    def answer(self, tick: int, raw: dict):
        if self.last_tick is not None and tick == self.last_tick:
            # The plant re-sent the waiting state: the identical answer, no new step.
            self.resends += 1
            self.send_answer(*self.last_answer)
            return
        frames = {}
        for name, data in raw.items():
            frames[name] = self.rx_by_name[name].decode(data)
            if frames[name] is None:
                return
        st = frames["ACT_Status"]
        if st["EcuSafeState"]:
            self.safe_ticks += 1
            r = int(st["EcuSafeReason"])
            self.safe_reasons[r] = self.safe_reasons.get(r, 0) + 1
        if self.last_tick is not None and tick < self.last_tick:
            self.stale += 1
            return
        else:
            expected = 0 if self.last_tick is None else self.last_tick + self.divisor
            if tick != expected:
                raise ProtocolError(f"status of tick {tick}, expected tick {expected} "
                                    f"(lock-step: every {self.divisor}-th tick, none skipped)")
            t0 = time.monotonic_ns()
            state = plant_state(tick, st, frames["ACT_Current"], frames["VEH_Driveline"],
                                self.plant_dt, self.plant_dt * self.divisor)
            c = self.controller.step(state)
            compute_ns = time.monotonic_ns() - t0
            low = tick & 0xFFFFFFFF
            info = {"ShiftPhase": int(c.phase), "Tick": low,
                    "ReferenceClutch": c.reference_m[0], "ReferenceSelect": c.reference_m[1],
                    "ReferenceShift": c.reference_m[2],
                    "ComputeTime": min(compute_ns, 0xFFFFFFFF),
                    "EngineSpeedRequest": c.engine_speed_request_rad_s}
            cmd = {"Enable": 1, "TorqueCutRequest": int(c.torque_cut),
                   "ControllerKind": CONTROLLER_KIND_EXTERNAL,
                   "TargetGear": int(c.target_gear), "Tick": low,
                   "VoltageClutch": c.voltage_v[0], "VoltageSelect": c.voltage_v[1],
                   "VoltageShift": c.voltage_v[2]}
            self.answers += 1
            self.last_tick, self.last_answer = tick, (info, cmd)
            if self.answers % 500 == 0:
                print(f"can-tcu: tick {tick}, phase {c.phase}, gear {st['EngagedGear']}, "
                      f"{self.resends} re-sent ticks answered again", flush=True)
        self.send_answer(info, cmd)

    def send_answer(self, info: dict, cmd: dict):
        # Shift information first: the ECU has phase and references when the voltages come.
        self.bus.send(self.tx["TCU_ShiftInfo"].frame(info))
        self.bus.send(self.tx["TCU_ActuatorCmd"].frame(cmd))

    def on_frame(self, m: can.Message):
        """Checks and files one frame; a tick whose three frames are in becomes `ready`."""
        rx = self.rx.get(m.arbitration_id)
        if rx is None or m.is_extended_id:
            self.foreign += 1
            return
        data = bytes(m.data)
        if not rx.check(data):
            return
        tick = full_tick(self.last_tick or 0, rx.tick(data))
        if self.last_tick is not None and tick < self.last_tick:
            self.stale += 1     # a set for a tick already answered and passed
            return
        frames = self.assembly.setdefault(tick, {})
        frames[rx.msg.name] = data
        if len(frames) == len(RX_NAMES):
            del self.assembly[tick]
            if self.ready is None or tick >= self.ready[0]:
                self.ready = (tick, frames)
            # older partial sets will never complete (the ECU has moved on)
            for t in [t for t in self.assembly if t < tick]:
                self.incomplete += 1
                del self.assembly[t]

    def run(self) -> int:
        a = self.args
        started = time.monotonic()
        last_alive = last_rx = None
        code = EXIT_OK
        try:
            while not STOP:
                now = time.monotonic()
                if last_alive is None or now - last_alive >= ALIVE_INTERVAL_S:
                    self.send_alive()
                    last_alive = now
                m = self.bus.recv(timeout=0.005)
                if m is not None:
                    last_rx = time.monotonic()
                    self.on_frame(m)
                    # Everything queued (bounded: the alive must not starve), then only the
                    # newest complete tick is answered (as ctrl-rt: the newest state wins;
                    # sets the plant re-sent while we were busy need no answer each).
                    for _ in range(64):
                        m = self.bus.recv(timeout=0)
                        if m is None:
                            break
                        self.on_frame(m)
                if self.ready is not None:
                    tick, frames = self.ready
                    self.ready = None
                    self.answer(tick, frames)
                now = time.monotonic()
                if last_rx is None and now - started > a.startup_timeout_s:
                    print(f"can-tcu: no ECU frame within {a.startup_timeout_s:.0f} s on "
                          f"{a.channel}", file=sys.stderr)
                    code = EXIT_NO_ECU
                    break
                if last_rx is not None and now - last_rx > a.idle_exit_s:
                    print(f"can-tcu: bus silent for {a.idle_exit_s:.1f} s: the run is over")
                    break
        except ProtocolError as e:
            print(f"can-tcu: protocol error: {e}", file=sys.stderr)
            code = EXIT_PROTOCOL
        finally:
            self.bus.shutdown()
        return self.finish(code, time.monotonic() - started)

    def finish(self, code: int, wall_s: float) -> int:
        c = self.controller
        rx = {r.msg.name: r.counts() for r in self.rx.values()}
        mismatches = sum(r.crc_mismatch for r in self.rx.values())
        crc_ok = sum(r.crc_ok for r in self.rx.values())
        shifted = c.t_end is not None
        summary = {
            "channel": self.args.channel, "wall_s": round(wall_s, 3),
            "ticks_answered": self.answers, "resent_ticks_answered": self.resends,
            "stale_ticks": self.stale, "incomplete_frames": self.incomplete,
            "foreign_frames": self.foreign, "ecu_safe_ticks": self.safe_ticks,
            "ecu_safe_reasons": {str(k): v for k, v in self.safe_reasons.items()},
            "sent": {n: t.sent for n, t in self.tx.items()},
            "received": rx, "crc_ok": crc_ok, "crc_mismatch": mismatches,
            "shift": {"completed": shifted, "t_start_s": c.t_start, "t_end_s": c.t_end,
                      "duration_s": (c.t_end - c.t_start) if shifted else None,
                      "final_gear": c.final[1] if c.final else None},
        }
        if self.args.summary:
            Path(self.args.summary).write_text(json.dumps(summary, indent=2) + "\n")
        print(f"can-tcu: {self.answers} ticks answered ({self.resends} re-sent ticks again), "
              f"sent {summary['sent']}, ECU safe ticks {self.safe_ticks}")
        print(f"can-tcu: E2E profile 5 by cantools on {sum(r.frames for r in self.rx.values())} "
              f"received frames: {crc_ok} CRC ok, {mismatches} CRC mismatches; "
              + ", ".join(f"{n} {v['crc_ok']}/{v['frames']} (gaps {v['counter_gaps']}, "
                          f"repeats {v['counter_repeats']})" for n, v in rx.items()))
        if code == EXIT_OK:
            code = c.finish()   # prints the shift line; 1 if not completed
            code = EXIT_NOT_SHIFTED if code else EXIT_OK
        if mismatches and code == EXIT_OK:
            code = EXIT_CRC
        return code


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--channel", default="vcan0", help="SocketCAN interface [vcan0]")
    p.add_argument("--rate-hz", type=float, default=1000.0,
                   help="the serve's plant rate, Hz (not on the bus) [1000]")
    p.add_argument("--controller-divisor", type=int, default=1,
                   help="the serve's controller divisor (not on the bus) [1]")
    p.add_argument("--start-s", type=float, default=0.0,
                   help="simulated time at which the shift starts [0, as shift-1-2]")
    p.add_argument("--startup-timeout-s", type=float, default=120.0,
                   help="give up if no ECU frame arrives within this long [120]")
    p.add_argument("--idle-exit-s", type=float, default=10.0,
                   help="stop after this long without ECU frames once the run began [10]")
    p.add_argument("--summary", help="write the counters as JSON here")
    args = p.parse_args(argv)
    try:
        tcu = Tcu(args)
    except (OSError, can.CanError, ProtocolError) as e:
        print(f"can-tcu: {e}", file=sys.stderr)
        return 2
    return tcu.run()


if __name__ == "__main__":
    sys.exit(main())
