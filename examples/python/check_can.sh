#!/usr/bin/env bash
# CI check of an outside TCU over real SocketCAN (examples/python/README.md, "A TCU over
# CAN"): can_tcu.py -- python-can and cantools only -- drives `amt-hil serve shift-1-2
# --can vcan0` through a 1->2 shift in lock-step, in the vcan VM (tools/vcan-vm/run), and
# cantools' E2E profile 5 must agree with ours on every frame, both ways.
#
# On the host: a venv with the pinned python-can and cantools (requirements-can.txt), made
# with --copies from Debian's python3 (so the interpreter is a file in the venv), and the
# shared libraries its extension modules need (ldd, copied into $PY_VENV/vm-lib). The VM
# gets the repository (with the venv, the static amt-hil) and the interpreter's standard
# library (/usr/lib/python3.11) as read-only 9p shares at the same paths: nothing of the
# guest's own /usr/bin or /usr/lib is shadowed. Both are cached (a stamp per input).
# In the VM: can_check_vm.py runs the served bench and the TCU under watchdogs and checks
# the results (outputs stay in the guest's /tmp; the figures and log tails are printed).
#
# Environment (all optional):
#   AMT_HIL     static amt-hil for the VM [target/x86_64-unknown-linux-gnu/release/amt-hil]
#               (RUSTFLAGS="-C target-feature=+crt-static" cargo build --release
#                --target x86_64-unknown-linux-gnu -p amt-hil)
#   PY_VENV     the venv [target/py-can-venv]; rebuilt when requirements-can.txt changes
#   PYTHON      interpreter that creates it [/usr/bin/python3 if present, else python3];
#               must be built against this host's glibc (the guest gets the host's glibc)
#   DURATION_S  simulated seconds served [2: the shift is over at ~0.9 s; 4 s is the
#               scenario's own length]
#   RUN_TIMEOUT_S  watchdog of each process in the VM, wall seconds [300]
#   VCANVM_*    passed to tools/vcan-vm/run (VCANVM_TIMEOUT defaults to 900 here)
set -euo pipefail

HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
ROOT=$(cd "$HERE/../.." && pwd)
abs() { case "$1" in /*) echo "$1" ;; *) echo "$ROOT/$1" ;; esac; }

AMT_HIL=$(abs "${AMT_HIL:-target/x86_64-unknown-linux-gnu/release/amt-hil}")
PY_VENV=$(abs "${PY_VENV:-target/py-can-venv}")
if [ -z "${PYTHON:-}" ]; then
    if [ -x /usr/bin/python3 ]; then PYTHON=/usr/bin/python3; else PYTHON=python3; fi
fi
RUN_TIMEOUT_S=${RUN_TIMEOUT_S:-300}
DURATION_S=${DURATION_S:-2}
REQS=$HERE/requirements-can.txt
RUNNER=$ROOT/tools/vcan-vm/run

say() { printf '\n== %s\n' "$*"; }
fail() { printf '\nFAIL: %s\n' "$*" >&2; exit 1; }
T0=$(date +%s.%N)

[ -x "$AMT_HIL" ] || fail "no amt-hil at $AMT_HIL (see the build line at the top of $0)"
if LC_ALL=C ldd "$AMT_HIL" 2>/dev/null | grep -q '=>'; then
    fail "$AMT_HIL is dynamically linked: the VM needs a static build (+crt-static)"
fi

# --- the venv (cached: rebuilt when the requirements or the interpreter change) --------
key=$( { cat "$REQS"; "$PYTHON" -c 'import sys; print(sys.version, sys.executable)'; } |
       sha256sum | cut -c1-16)
if [ "$(cat "$PY_VENV/.can-check-key" 2>/dev/null)" != "$key" ]; then
    say "venv $PY_VENV: $(grep -v '^#' "$REQS" | tr '\n' ' ')($PYTHON)"
    rm -rf "$PY_VENV"
    # --copies: the interpreter is a file inside the venv (a symlink would point to the
    # host's /usr/bin, which the guest does not have)
    "$PYTHON" -m venv --copies "$PY_VENV"
    "$PY_VENV/bin/python" -m pip install --quiet --disable-pip-version-check -r "$REQS"
    # Byte-compile everything now: the shares are read-only in the VM.
    "$PY_VENV/bin/python" -m compileall -q "$PY_VENV/lib" >/dev/null || true
    echo "$key" >"$PY_VENV/.can-check-key"
fi
PY=$PY_VENV/bin/python3
[ -f "$PY" ] && [ ! -L "$PY" ] || fail "$PY is not a copied interpreter (venv --copies)"

# Where the interpreter's standard library lives (a venv has none of its own).
read -r STDLIB PLATSTDLIB < <("$PY" -c 'import sys, sysconfig as s
v = {"installed_base": sys.base_prefix, "base": sys.base_prefix,
     "installed_platbase": sys.base_exec_prefix, "platbase": sys.base_exec_prefix}
print(s.get_path("stdlib", vars=v), s.get_path("platstdlib", vars=v))')
SHARES=$ROOT
for d in "$STDLIB" "$PLATSTDLIB" "$PY_VENV" "$(dirname "$AMT_HIL")"; do
    case "$d" in "$ROOT"|"$ROOT"/*) continue ;; esac
    case ":$SHARES:" in *":$d:"*) ;; *) SHARES+=":$d" ;; esac
done

# --- the libraries of the interpreter and its extension modules (glibc is in the guest) --
LIBDIR=$PY_VENV/vm-lib
if [ ! -e "$LIBDIR/.complete" ]; then
    rm -rf "$LIBDIR"; mkdir -p "$LIBDIR"
    find "$PY" "$PLATSTDLIB/lib-dynload" "$PY_VENV/lib" -name '*.so*' -o -path "$PY" |
    while read -r elf; do
        LC_ALL=C ldd "$elf" 2>/dev/null | awk '$2 == "=>" && $3 ~ /^\// { print $3 }'
    done | sort -u | while read -r lib; do
        case ${lib##*/} in
            libc.so.*|libm.so.*|libpthread.so.*|libdl.so.*|librt.so.*|libutil.so.*|ld-linux*) ;;
            *) cp -L "$lib" "$LIBDIR/" ;;
        esac
    done
    touch "$LIBDIR/.complete"
fi

"$PY" -c 'import importlib.metadata as m; print("python-can", m.version("python-can"),
      "cantools", m.version("cantools"))'

# --- the VM ----------------------------------------------------------------------------
say "vcan VM: amt-hil serve shift-1-2 --can vcan0 + can_tcu.py (shares: $SHARES)"
export VCANVM_CANFD=1
export VCANVM_SHARE=$SHARES
export VCANVM_SHARE_RW=0
export VCANVM_TIMEOUT=${VCANVM_TIMEOUT:-900}
export VCANVM_CWD=/tmp
export VCANVM_PASSENV=""
rc=0
"$RUNNER" -e LD_LIBRARY_PATH="$LIBDIR" -e PYTHONDONTWRITEBYTECODE=1 -e PYTHONUNBUFFERED=1 \
    -- "$PY" "$HERE/can_check_vm.py" "$AMT_HIL" /tmp/can-check \
    --timeout-s "$RUN_TIMEOUT_S" --duration-s "$DURATION_S" || rc=$?
wall=$(awk -v a="$T0" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }')
case $rc in
    0) say "check_can: PASS (wall time ${wall} s, VM boot included)" ;;
    20[0-5]) fail "the VM runner failed (exit $rc, see the vcan-vm: line above; ${wall} s)" ;;
    *) fail "check_can: the guest check failed (exit $rc, ${wall} s)" ;;
esac
