#!/usr/bin/env python3
"""A small controller of its own: the 1->2 upshift of the `shift-1-2` scenario.

    simple_controller.py --run-prefix PREFIX

A gear-shift sequencer (clutch open, shift out of 1st, select the 2-gate, shift into 2nd
through the synchronizer, clutch closed) over one position controller per actuator: PD on
position to a motor voltage, clamped to the 24 V supply. The phase codes sent are the
plant's ShiftPhase codes (amt_hil_ipc.PHASE_*), so the plant's shift-quality measurement
follows the shift. No model, no MPC, no current loop: what an outside client needs to
drive the plant, not a tuned TCU (ctrl-rt is that).
"""

import argparse
import sys

from common import ipc, main

CLUTCH, SELECT, SHIFT = ipc.CLUTCH, ipc.SELECT, ipc.SHIFT

# Positions (ctrl-rt/config/ctrl.toml [lookup], plant-rt/config/plant.toml). The clutch
# travel counts towards engagement: 10 mm closed (the normally-closed default clamps there
# unpowered), 0 open; nothing is transmitted below the 4 mm kiss point.
CLUTCH_CLOSED_M = 0.010
CLUTCH_OPEN_M = 0.0
KISS_POINT_M = 0.004
SHIFT_NEUTRAL_M = 0.0
# gear: (select gate, shift position); gates A/B at 0 / 9 mm, "+" sleeve side 9.8 mm.
GEARS = {1: (0.000, 0.0098), 2: (0.009, 0.0098)}
RATIOS = {1: 3.25, 2: 1.81}   # input / output shaft speed per gear (plant.toml gears)

SUPPLY_V = 24.0
# PD gains, V/m and V/(rad/s). A voltage-driven PMDC motor runs at about V / k_e, so the
# position loop is an integrator k_mech / k_e * KP (~4e-3 m/(V s) for all three): 10 kV/m
# closes it at ~40 rad/s, a few times below the motors' 100-160 rad/s mechanical poles.
# The back-EMF already damps the motor; KD adds a little more against overshoot.
KP = {CLUTCH: 10000.0, SELECT: 10000.0, SHIFT: 10000.0}
KD = {CLUTCH: 0.01, SELECT: 0.01, SHIFT: 0.01}
# Synchronizing: the blocker ring stops the sleeve at ~3 mm until the speeds match. Past
# 2.5 mm the shift voltage is limited to 5 V: at stall that is 5 V / 1.44 ohm = 3.5 A,
# 3.5 A * 0.0764 N m/A / 3.2e-4 m/rad = 830 N on the sleeve (ctrl-rt presses 900 N);
# the full 24 V would stall the motor at 4 kN. Once the ring has indexed and the sleeve is
# past it (4 mm), full voltage again: the sleeve must cross the 3 mm to the dog teeth
# before the clutch drag rebuilds slip (at 5 V that took ~100 ms and the dogs clashed).
RING_APPROACH_M = 0.0025
RING_PASSED_M = 0.0040
SYNC_LIMIT_V = 5.0
# Closing the clutch: jump to just short of the kiss point, then ramp slowly through the
# cushion so the clutch locks up without a jerk.
CLUTCH_RAMP_FROM_M = KISS_POINT_M - 0.0005
CLUTCH_RAMP_M_PER_S = 0.02

TOL_M = 0.0003          # a position has been reached within 0.3 mm ...
SETTLE_S = 0.003        # ... for 3 ms (a sample passing through the band is not enough)
PHASE_TIMEOUT_S = 1.0   # a phase that takes longer than this aborts the shift


class Shift12:
    """Sequencer + per-actuator PD. `step` is called once per due state."""

    def __init__(self, start_s: float):
        self.start_s = start_s
        self.from_gear, self.to_gear = 1, 2
        self.phase = ipc.PHASE_IDLE
        self.phase_since = 0.0
        self.settled_since = None
        self.clutch_ref = CLUTCH_CLOSED_M
        self.ref = None         # [clutch, select, shift], taken from the first state
        self.t_start = self.t_end = None
        self.final = None
        self.dt = 0.001

    def enter(self, phase, t):
        self.phase, self.phase_since, self.settled_since = phase, t, None

    def settled(self, ok: bool, t: float) -> bool:
        """`ok` has held for SETTLE_S."""
        if not ok:
            self.settled_since = None
            return False
        if self.settled_since is None:
            self.settled_since = t
        return t - self.settled_since >= SETTLE_S

    def sequence(self, s, t):
        """Moves the references and the phase along the shift."""
        x, gear = s.position_m, s.engaged_gear
        near = lambda a, target: abs(x[a] - target) < TOL_M  # noqa: E731
        sel_to, shift_to = GEARS[self.to_gear]
        p = self.phase
        if p not in (ipc.PHASE_IDLE, ipc.PHASE_ABORTED) and t - self.phase_since > PHASE_TIMEOUT_S:
            print(f"simple: phase {p} timed out at t = {t:.3f} s (gear {gear}); aborting",
                  file=sys.stderr)
            self.enter(ipc.PHASE_ABORTED, t)  # hold where we are, clutch closed below
            self.ref[CLUTCH] = CLUTCH_CLOSED_M
            return
        if p == ipc.PHASE_IDLE and self.t_start is None and t >= self.start_s:
            self.t_start = t
            self.enter(ipc.PHASE_CLUTCH_DISENGAGE, t)
        elif p == ipc.PHASE_CLUTCH_DISENGAGE:
            self.ref[CLUTCH] = CLUTCH_OPEN_M
            # Below the kiss point nothing is clamped: the sleeve can be pulled out.
            if self.settled(x[CLUTCH] < KISS_POINT_M - 0.001, t):
                self.enter(ipc.PHASE_SHIFT_OUT, t)
        elif p == ipc.PHASE_SHIFT_OUT:
            self.ref[SHIFT] = SHIFT_NEUTRAL_M
            if self.settled(near(SHIFT, SHIFT_NEUTRAL_M) and gear == 0, t):
                self.enter(ipc.PHASE_SELECT, t)
        elif p == ipc.PHASE_SELECT:
            self.ref[SELECT] = sel_to   # 1 is in gate A, 2 in gate B: a gate change
            if self.settled(near(SELECT, sel_to), t):
                self.enter(ipc.PHASE_SHIFT_IN, t)
        elif p == ipc.PHASE_SHIFT_IN:
            # Push and wait: the ring blocks the sleeve until the input shaft is at the new
            # gear's speed, then the sleeve passes and the dogs engage.
            self.ref[SHIFT] = shift_to
            if self.settled(gear == self.to_gear and near(SHIFT, shift_to), t):
                self.enter(ipc.PHASE_CLUTCH_ENGAGE, t)
                self.clutch_ref = CLUTCH_RAMP_FROM_M
        elif p == ipc.PHASE_CLUTCH_ENGAGE:
            self.clutch_ref = min(CLUTCH_CLOSED_M,
                                  self.clutch_ref + CLUTCH_RAMP_M_PER_S * self.dt)
            self.ref[CLUTCH] = self.clutch_ref
            if self.settled(self.clutch_ref >= CLUTCH_CLOSED_M
                            and near(CLUTCH, CLUTCH_CLOSED_M), t):
                self.t_end = t
                self.enter(ipc.PHASE_IDLE, t)

    def voltage(self, a, s, limit=SUPPLY_V):
        """PD on position, clamped to +-limit (never beyond the supply)."""
        v = KP[a] * (self.ref[a] - s.position_m[a]) - KD[a] * s.motor_speed_rad_s[a]
        return max(-limit, min(limit, v))

    def step(self, state):
        s, t = state.sensors, state.sim_time_s
        self.dt = state.control_dt_s
        if self.ref is None:
            # Hold what the plant starts with (1st engaged, clutch closed) until the shift.
            self.ref = list(s.position_m)
            self.ref[CLUTCH] = CLUTCH_CLOSED_M
        self.sequence(s, t)
        c = ipc.ActuatorCommand()
        shifting = self.phase not in (ipc.PHASE_IDLE, ipc.PHASE_ABORTED)
        shift_limit = SUPPLY_V
        if (self.phase == ipc.PHASE_SHIFT_IN
                and RING_APPROACH_M < s.position_m[SHIFT] < RING_PASSED_M):
            shift_limit = SYNC_LIMIT_V
        c.voltage_v[:] = (self.voltage(CLUTCH, s), self.voltage(SELECT, s),
                          self.voltage(SHIFT, s, shift_limit))
        c.reference_m[:] = self.ref
        c.target_gear = self.to_gear if self.t_start is not None else self.from_gear
        c.phase = self.phase
        # Ramp the drive torque out while the clutch is not closed (no flare, no lurch).
        c.torque_cut = 1 if shifting else 0
        # From shift-in until the clutch is closed, ask the engine for the new gear's input
        # speed: the clutch then closes on almost no slip (0 = no request).
        if self.phase in (ipc.PHASE_SHIFT_IN, ipc.PHASE_CLUTCH_ENGAGE):
            c.engine_speed_request_rad_s = max(1.0, RATIOS[self.to_gear]
                                               * s.output_shaft_speed_rad_s)
        self.final = (t, s.engaged_gear, s.position_m[CLUTCH])
        return c

    def finish(self):
        t, gear, clutch = self.final or (0.0, -1, 0.0)
        if self.t_end is None:
            print(f"simple: shift NOT completed (phase {self.phase}, gear {gear})",
                  file=sys.stderr)
            return 1
        print(f"simple: shift 1->2 from t = {self.t_start:.3f} s to {self.t_end:.3f} s "
              f"({self.t_end - self.t_start:.3f} s); at the end gear {gear}, clutch "
              f"{clutch * 1e3:.2f} mm")
        return 0


def build(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run-prefix", required=True)
    p.add_argument("--real-time", action="store_true",
                   help="the plant runs on the wall clock (amt-hil serve --mode real-time): "
                        "a tick missed is not a protocol error")
    p.add_argument("--start-s", type=float, default=0.0,
                   help="simulated time at which the shift starts (default 0, as shift-1-2)")
    args = p.parse_args(argv)
    return Shift12(args.start_s), args


if __name__ == "__main__":
    sys.exit(main(build, "py-simple"))
