#!/usr/bin/env python3
"""The guest half of check_can.sh: runs inside the vcan VM (tools/vcan-vm/run).

    can_check_vm.py AMT_HIL OUT [--timeout-s 300]

Starts `AMT_HIL serve shift-1-2 --can vcan0 --run-prefix ... --out OUT` and can_tcu.py
(this interpreter: the venv with python-can and cantools) side by side, each under a
watchdog; when the served run has exited, the TCU is stopped with SIGTERM and writes its
counters. Passes (exit 0) only if the served run exited 0, report.json says the shift
completed, the ECU counted no E2E error and no decode error on the TCU's frames, and the
TCU counted no CRC mismatch (cantools' profile 5) on the ECU's frames. Prints the figures.
Standard library only (plus can_tcu.py's own imports in its process).
"""

import argparse
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
CHANNEL = "vcan0"


def tail(path: Path, n: int = 25) -> str:
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError as e:
        return f"  ({path}: {e})"
    return "\n".join("  | " + s for s in lines[-n:])


def wait(proc: subprocess.Popen, deadline: float, name: str) -> int:
    """Exit code of `proc`; killed (and reported as 124) when the watchdog runs out."""
    try:
        return proc.wait(timeout=max(0.1, deadline - time.monotonic()))
    except subprocess.TimeoutExpired:
        print(f"watchdog: {name} still running at its deadline: killed", file=sys.stderr)
        proc.kill()
        proc.wait()
        return 124


# The E2E receiver's rejections (can-bridge/src/e2e.rs E2eCounters); `accepted`,
# `ok_some_lost`, `frames_lost` and `timeouts` are printed but are not errors of the CRC.
E2E_ERRORS = ("crc_errors", "wrong_length", "repeated", "wrong_sequence",
              "invalid_transitions")


def e2e_errors(counters: dict) -> int:
    return sum(int(counters.get(k, 0)) for k in E2E_ERRORS)


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("amt_hil")
    p.add_argument("out")
    p.add_argument("--timeout-s", type=float, default=300.0,
                   help="watchdog of each process, wall seconds [300]")
    p.add_argument("--attach-timeout-s", type=float, default=60.0)
    p.add_argument("--duration-s", type=float, default=None,
                   help="simulated seconds served [the scenario's: 4 s]")
    a = p.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    deadline = t0 + a.timeout_s
    serve_log, tcu_log = out / "serve.log", out / "tcu.log"
    summary = out / "tcu.json"
    serve_cmd = [a.amt_hil, "serve", "shift-1-2", "--can", CHANNEL,
                 "--run-prefix", "pycan", "--attach-timeout-s", str(a.attach_timeout_s),
                 # Sleep on the event, not busy-poll: the VM has 2 emulated CPUs for the
                 # plant, the ECU and the Python TCU (still lock-step, bit-exact).
                 "--command-wait", "event",
                 # The served run ends itself (and writes its report) before our watchdog.
                 "--run-timeout-s", str(max(30.0, a.timeout_s - 30.0)),
                 "--out", str(out / "run")]
    if a.duration_s is not None:
        serve_cmd[3:3] = ["--duration-s", str(a.duration_s)]
    tcu_cmd = [sys.executable, str(HERE / "can_tcu.py"), "--channel", CHANNEL,
               "--summary", str(summary)]
    print("guest: " + " ".join(serve_cmd), flush=True)
    with open(serve_log, "wb") as sl, open(tcu_log, "wb") as tl:
        try:
            serve = subprocess.Popen(serve_cmd, stdout=sl, stderr=subprocess.STDOUT)
        except OSError as e:
            print(f"FAIL: cannot start {a.amt_hil}: {e}")
            return 1
        tcu = subprocess.Popen(tcu_cmd, stdout=tl, stderr=subprocess.STDOUT)
        serve_rc = wait(serve, deadline, "amt-hil serve")
        t_served = time.monotonic() - t0
        # The run's end is not on the bus: tell the TCU (it prints and writes its counters).
        if tcu.poll() is None:
            tcu.send_signal(signal.SIGTERM)
        tcu_rc = wait(tcu, min(deadline, time.monotonic() + 30), "can_tcu.py")
    print(f"guest: served run exited {serve_rc} after {t_served:.1f} s, "
          f"can_tcu.py exited {tcu_rc}")
    print("--- serve (tail)\n" + tail(serve_log, 12))
    print("--- can_tcu.py\n" + tail(tcu_log, 12))

    failures = []
    if serve_rc != 0:
        failures.append(f"served run exited {serve_rc} (README exit codes: 3 no shift, "
                        f"6 safe state, 10 protocol, 11 nobody attached, 124 watchdog)")
    report = {}
    try:
        report = json.loads((out / "run" / "report.json").read_text())
    except (OSError, ValueError) as e:
        failures.append(f"no report.json: {e}")
    shift = report.get("shift") or {}
    if not shift.get("completed"):
        failures.append(f"report.json: shift not completed ({shift or 'no shift section'})")
    ecu = ((report.get("can") or {}).get("ecu") or {})
    traffic = ecu.get("traffic") or {}
    e2e = traffic.get("e2e") or {}
    ecu_e2e = {name: e2e_errors(c) for name, c in e2e.items()}
    decode = traffic.get("decode_errors") or {}
    decode_n = sum(v for v in decode.values() if isinstance(v, int)) \
        if isinstance(decode, dict) else decode
    decisions = ecu  # EcuCounters are flattened into the ECU report
    if not e2e:
        failures.append("report.json: no can.ecu.traffic.e2e counters")
    if any(ecu_e2e.values()):
        failures.append(f"ECU E2E errors on the TCU's frames: {ecu_e2e}")
    if decode_n:
        failures.append(f"ECU decode errors: {decode}")
    tcu_sum = {}
    try:
        tcu_sum = json.loads(summary.read_text())
    except (OSError, ValueError) as e:
        failures.append(f"no TCU summary: {e}")
    if tcu_sum.get("crc_mismatch", 1) != 0:
        failures.append(f"TCU: {tcu_sum.get('crc_mismatch')} CRC mismatches (cantools)")
    if not tcu_sum.get("crc_ok"):
        failures.append("TCU: no frame checked")
    if tcu_rc != 0:
        failures.append(f"can_tcu.py exited {tcu_rc}")

    print("--- figures")
    print(f"shift: completed {shift.get('completed')}, "
          + ", ".join(f"{k} {shift[k]}" for k in ("from_gear", "to_gear", "start_s", "total_s")
                      if k in shift))
    print("phases: " + ", ".join(f"{ph.get('name')} {ph.get('duration_s', 0):.3f} s"
                                 for ph in shift.get("phases") or []))
    print(f"trajectory_sha256 {report.get('trajectory_sha256')}")
    print("ECU E2E (TCU frames): " + "; ".join(
        f"{n}: " + ", ".join(f"{k} {v}" for k, v in c.items() if isinstance(v, int) and v)
        for n, c in e2e.items()))
    print(f"ECU E2E errors {ecu_e2e}, decode errors {decode_n}, "
          f"safe-state entries {decisions.get('safe_state_entries')}, "
          f"last safe reason {decisions.get('last_safe_reason')}, "
          f"commands for other ticks {decisions.get('commands_for_other_ticks')}, "
          f"without state {decisions.get('commands_without_state')}, "
          f"shift info missing {decisions.get('shift_info_missing')}")
    print(f"TCU (cantools profile 5 on ECU frames): crc_ok {tcu_sum.get('crc_ok')}, "
          f"crc_mismatch {tcu_sum.get('crc_mismatch')}, ticks answered "
          f"{tcu_sum.get('ticks_answered')}, re-sent {tcu_sum.get('resent_ticks_answered')}, "
          f"TCU shift {tcu_sum.get('shift')}")
    print(f"guest wall time {time.monotonic() - t0:.1f} s")
    if failures:
        print("FAIL:\n  " + "\n  ".join(failures))
        brief = {k: v for k, v in ecu.items() if not isinstance(v, dict)}
        print("--- report.json can.ecu (scalars)\n  " + json.dumps(brief))
        print("--- ECU traffic\n  " + json.dumps({k: v for k, v in traffic.items()
                                                  if k not in ("latency",)})[:3000])
        safety = report.get("safety") or (report.get("plant") or {}).get("safety")
        print("--- report.json safety\n  " + json.dumps(safety)[:2000])
        return 1
    print("PASS: a python-can/cantools TCU shifted 1->2 over vcan0; "
          "E2E profile 5 agrees both ways")
    return 0


if __name__ == "__main__":
    sys.exit(main())
