#!/usr/bin/env python3
"""check.sh's judgements of a run's outputs (standard library only).

    check_run.py hash REPORT_JSON            print the trajectory sha256 of a report
    check_run.py diff REF_CSV OTHER_CSV      the first rows/columns where two trajectories differ
    check_run.py shift PLANT_OUT_DIR GEAR    the simple controller's success criteria
"""

import csv
import json
import sys

FAULT_SAFE_STATE = 65536
CLUTCH_CLOSED_MIN_M = 0.0095   # closed: within 0.5 mm of the 10 mm engaged travel


def find_hash(doc):
    """report.json has `trajectory_sha256`, plant-report.json `trajectory.sha256_hex`."""
    if isinstance(doc, dict):
        for key in ("trajectory_sha256", "sha256_hex"):
            if isinstance(doc.get(key), str):
                return doc[key]
        for v in doc.values():
            h = find_hash(v)
            if h:
                return h
    elif isinstance(doc, list):
        for v in doc:
            h = find_hash(v)
            if h:
                return h
    return None


def cmd_hash(path):
    with open(path) as f:
        h = find_hash(json.load(f))
    if not h:
        sys.exit(f"check_run: no trajectory sha256 in {path}")
    print(h)


def cmd_diff(ref, other, limit=10):
    with open(ref, newline="") as f:
        a = list(csv.reader(f))
    with open(other, newline="") as f:
        b = list(csv.reader(f))
    if a[0] != b[0]:
        print(f"headers differ:\n  {a[0]}\n  {b[0]}")
        return
    shown = 0
    for n, (ra, rb) in enumerate(zip(a[1:], b[1:])):
        if ra != rb:
            cols = [f"{a[0][i]}: {x} != {y}" for i, (x, y) in enumerate(zip(ra, rb)) if x != y]
            print(f"row {n} (tick {n}): " + "; ".join(cols[:6]))
            shown += 1
            if shown >= limit:
                break
    if len(a) != len(b):
        print(f"row counts differ: {len(a) - 1} vs {len(b) - 1}")
    if shown == 0 and len(a) == len(b):
        print("trajectories identical row by row")


def cmd_shift(out_dir, gear):
    gear = int(gear)
    with open(f"{out_dir}/plant-report.json") as f:
        report = json.load(f)
    with open(f"{out_dir}/trajectory.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    problems = []
    if report.get("ended") != "finished":
        problems.append(f"plant ended {report.get('ended')!r}, not 'finished'")
    if not rows:
        problems.append("empty trajectory")
    else:
        last = rows[-1]
        if int(last["engaged_gear"]) != gear:
            problems.append(f"last row: engaged_gear {last['engaged_gear']}, want {gear}")
        if float(last["clutch_pos_m"]) < CLUTCH_CLOSED_MIN_M:
            problems.append(f"last row: clutch at {float(last['clutch_pos_m']) * 1e3:.2f} mm, "
                            f"not closed (>= {CLUTCH_CLOSED_MIN_M * 1e3} mm)")
    safe = [r["time_s"] for r in rows if int(r["fault_flags"]) & FAULT_SAFE_STATE]
    if safe:
        problems.append(f"{len(safe)} rows in the plant's safe state, first at t = {safe[0]} s")
    summary = report.get("shift_quality", {}).get("summary", {})
    duration = summary.get("duration_s", {}).get("max")
    print(f"simple controller: shifts completed {summary.get('completed')}, shift time "
          f"{duration} s, final gear {rows[-1]['engaged_gear'] if rows else '?'}, clutch "
          f"{float(rows[-1]['clutch_pos_m']) * 1e3 if rows else 0:.2f} mm")
    if problems:
        for p in problems:
            print(f"FAIL: {p}", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    commands = {"hash": (cmd_hash, 1), "diff": (cmd_diff, 2), "shift": (cmd_shift, 2)}
    if len(sys.argv) < 2 or sys.argv[1] not in commands \
            or len(sys.argv) - 2 != commands[sys.argv[1]][1]:
        sys.exit(__doc__)
    fn, _ = commands[sys.argv[1]]
    fn(*sys.argv[2:])
