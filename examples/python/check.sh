#!/usr/bin/env bash
# CI check of the Python example controllers (examples/python/README.md):
#   1. a reference run of shift-1-2 with the project's own controller;
#   2. the plant served alone, driven by replay_commands.py from the reference's
#      trajectory.csv: its trajectory sha256 must equal the reference's (REPLAY_RUNS times);
#   3. the plant served again, driven by simple_controller.py: 2nd engaged, clutch closed,
#      plant exit 0, no safe state.
#
# Environment (all optional):
#   AMT_HIL      the launcher          [target/release/amt-hil, relative to the repo root]
#   PLANT_CMD    how to serve the plant alone; "--run-prefix P --out DIR" are appended
#                [$AMT_HIL serve shift-1-2]
#   PY_VENV      the venv with the pinned iceoryx2 [target/py-iceoryx2-venv]
#   PYTHON       the interpreter that creates the venv [python3]
#   WORK         output folder [a new mktemp -d folder]; kept on failure
#   RUN_TIMEOUT_S  watchdog of every process, s [120]
#   REPLAY_RUNS  how many replays must each match [2]
set -euo pipefail

HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
ROOT=$(cd "$HERE/../.." && pwd)
abs() { case "$1" in /*) echo "$1" ;; *) echo "$ROOT/$1" ;; esac; }

AMT_HIL=$(abs "${AMT_HIL:-target/release/amt-hil}")
PY_VENV=$(abs "${PY_VENV:-target/py-iceoryx2-venv}")
PYTHON=${PYTHON:-python3}
RUN_TIMEOUT_S=${RUN_TIMEOUT_S:-120}
REPLAY_RUNS=${REPLAY_RUNS:-2}
WORK=${WORK:-$(mktemp -d "${TMPDIR:-/tmp}/amt-py-check.XXXXXX")}
mkdir -p "$WORK"

say() { printf '\n== %s\n' "$*"; }
fail() { printf '\nFAIL: %s\n(outputs kept in %s)\n' "$*" "$WORK" >&2; exit 1; }

# Every background process is ours and listed here; on exit (normal, failure, Ctrl-C)
# each is stopped by its pid, never by name.
PIDS=()
cleanup() {
    local rc=$?
    for pid in "${PIDS[@]}"; do
        kill -TERM "$pid" 2>/dev/null || true
    done
    for pid in "${PIDS[@]}"; do
        wait "$pid" 2>/dev/null || true
    done
    exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

[ -x "$AMT_HIL" ] || fail "no launcher at $AMT_HIL (cargo build --release, or set AMT_HIL)"

say "venv $PY_VENV with $(grep -v '^#' "$HERE/requirements.txt" | tr -d '\n')"
if [ ! -x "$PY_VENV/bin/python" ]; then
    "$PYTHON" -m venv "$PY_VENV"
fi
"$PY_VENV/bin/python" -m pip install --quiet --disable-pip-version-check -r "$HERE/requirements.txt"
PY="$PY_VENV/bin/python"
"$PY" -c 'import importlib.metadata as m; print("iceoryx2", m.version("iceoryx2"))'

say "reference run: $AMT_HIL shift-1-2 --out $WORK/ref"
timeout --kill-after=5 "$RUN_TIMEOUT_S" "$AMT_HIL" shift-1-2 --out "$WORK/ref" \
    >"$WORK/ref.log" 2>&1 || fail "reference run failed (exit $?), see $WORK/ref.log"
REF_HASH=$("$PY" "$HERE/check_run.py" hash "$WORK/ref/report.json")
echo "reference trajectory sha256 $REF_HASH"

if [ -n "${PLANT_CMD:-}" ]; then
    read -r -a PLANT <<<"$PLANT_CMD"
else
    PLANT=("$AMT_HIL" serve shift-1-2)
fi

# serve NAME CLIENT...: serves the plant under a fresh run prefix into $WORK/NAME and runs
# the client against it, both under the watchdog; fails unless both exit 0.
serve() {
    local name=$1
    shift
    local prefix="py-$$-$name"
    local out="$WORK/$name"
    # The plant first (the client would wait for it anyway; either order works).
    timeout --kill-after=5 "$RUN_TIMEOUT_S" "${PLANT[@]}" --run-prefix "$prefix" --out "$out" \
        >"$WORK/$name-plant.log" 2>&1 &
    local plant_pid=$!
    PIDS+=("$plant_pid")
    # The client in the background too: `wait` returns at once on a signal, so the trap
    # stops both without waiting for the watchdog.
    timeout --kill-after=5 "$RUN_TIMEOUT_S" "$PY" "$@" --run-prefix "$prefix" \
        >"$WORK/$name-client.log" 2>&1 &
    local client_pid=$!
    PIDS+=("$client_pid")
    local client_rc=0 plant_rc=0
    wait "$client_pid" || client_rc=$?
    wait "$plant_pid" || plant_rc=$?
    PIDS=()  # reaped: never signal a pid that may have been reused
    cat "$WORK/$name-client.log"
    tail -n 1 "$WORK/$name-plant.log"
    [ "$plant_rc" -eq 0 ] || fail "$name: plant exited $plant_rc (10 = protocol violation, \
124 = watchdog), see $WORK/$name-plant.log"
    [ "$client_rc" -eq 0 ] || fail "$name: client exited $client_rc, see $WORK/$name-client.log"
}

for i in $(seq 1 "$REPLAY_RUNS"); do
    say "replay $i/$REPLAY_RUNS: ${PLANT[*]} + replay_commands.py"
    serve "replay$i" "$HERE/replay_commands.py" "$WORK/ref/trajectory.csv"
    HASH=$("$PY" "$HERE/check_run.py" hash "$WORK/replay$i/plant-report.json")
    echo "replay trajectory sha256    $HASH"
    if [ "$HASH" != "$REF_HASH" ]; then
        "$PY" "$HERE/check_run.py" diff "$WORK/ref/trajectory.csv" \
            "$WORK/replay$i/trajectory.csv" || true
        fail "replay $i: trajectory sha256 $HASH != reference $REF_HASH"
    fi
    echo "OK: replay $i reproduces the reference bit for bit"
done

say "simple controller: ${PLANT[*]} + simple_controller.py"
serve simple "$HERE/simple_controller.py"
"$PY" "$HERE/check_run.py" shift "$WORK/simple" 2 || fail "simple controller: criteria not met"
echo "OK: simple controller shifted 1->2"

say "all Python example checks passed (outputs in $WORK)"
