#!/usr/bin/env python3
"""Replays the commands of a logged run to a served plant, over iceoryx2.

    replay_commands.py TRAJECTORY_CSV --run-prefix PREFIX

Each trajectory.csv row holds every field of the ActuatorCommand the plant applied over
that tick (voltages, references, target gear, phase, torque cut, engine speed request), so
answering every due state of tick k with row k reproduces the run: in lock-step the plant
is deterministic, and its trajectory_sha256 must equal the logged run's.

Rows are matched by tick: the run must have been logged every tick (log_every_ticks = 1),
then row k is tick k. time_s is NOT k * dt (the plant accumulates its time in floating
point), so the row's time_s is checked bit for bit against the state's sim_time_s instead:
a CSV of another rate or logging interval is refused at the first state.
"""

import argparse
import csv
import sys

from common import EXIT_PROTOCOL, ProtocolError, ipc, main

VOLTS = ("clutch_voltage_v", "select_voltage_v", "shift_voltage_v")
REFS = ("clutch_ref_m", "select_ref_m", "shift_ref_m")
NEEDED = ("time_s", "target_gear", "phase", "torque_cut", "engine_speed_request_rad_s",
          "fault_flags") + VOLTS + REFS


class Replay:
    """Answers due state k with the command logged in row k."""

    def __init__(self, path: str):
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            missing = [c for c in NEEDED if c not in (reader.fieldnames or [])]
            if missing:
                raise ValueError(f"{path}: no column(s) {', '.join(missing)} (a trajectory "
                                 "written before torque_cut/engine_speed_request_rad_s "
                                 "were logged cannot be replayed)")
            # Parsed once, up front: the answer loop does no text work. The CSV's floats
            # are shortest round-trip representations, so float() gives the exact bits.
            self.rows = []
            for n, r in enumerate(reader):
                if int(r["fault_flags"]) & ipc.FAULT_SAFE_STATE:
                    # In its safe state the plant logs the fallback it applied, not the
                    # controller's command: such a row cannot be replayed as a command.
                    raise ValueError(f"{path}: row {n} was applied in the plant's safe "
                                     "state; its voltages are not the controller's")
                self.rows.append((
                    float(r["time_s"]),
                    tuple(float(r[c]) for c in VOLTS),
                    tuple(float(r[c]) for c in REFS),
                    int(r["target_gear"]), int(r["phase"]), int(r["torque_cut"]),
                    float(r["engine_speed_request_rad_s"]),
                ))
        if not self.rows:
            raise ValueError(f"{path}: no rows")
        self.answered = 0

    def step(self, state):
        k = state.tick
        if k >= len(self.rows):
            raise ProtocolError(f"the plant asks for tick {k}, the CSV has only "
                                f"{len(self.rows)} rows (a longer run than the one logged?)")
        time_s, volts, refs, gear, phase, cut, speed = self.rows[k]
        if time_s != state.sim_time_s:
            raise ProtocolError(
                f"tick {k}: the state's sim_time_s {state.sim_time_s!r} is not row {k}'s "
                f"time_s {time_s!r}: the CSV was not logged every tick at this rate")
        c = ipc.ActuatorCommand()
        c.voltage_v[:] = volts
        c.reference_m[:] = refs
        c.target_gear = gear
        c.phase = phase
        c.torque_cut = cut
        c.engine_speed_request_rad_s = speed
        self.answered += 1
        return c

    def finish(self):
        # The plant decides the run's length; answering fewer rows than logged means the
        # served run was shorter than the logged one (another spec): not a replay.
        if self.answered != len(self.rows):
            print(f"replay: answered {self.answered} ticks, the CSV has {len(self.rows)}",
                  file=sys.stderr)
            return EXIT_PROTOCOL
        return 0


def build(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("trajectory_csv")
    p.add_argument("--run-prefix", required=True)
    args = p.parse_args(argv)
    return Replay(args.trajectory_csv), args


if __name__ == "__main__":
    sys.exit(main(build, "py-replay"))
