#!/usr/bin/env bash
# tools/slurm/ci-single-node.sh -- bring up a one-node Slurm cluster on this
# machine (fresh Debian 12, as root, no systemd needed), run a sharded campaign
# through tools/slurm/campaign.sbatch, merge it, and check the merged report
# equals the same campaign run unsharded here, case for case.
#
# USAGE (from anywhere; it works in the repo root)
#   AMT_HIL=$PWD/target/release/amt-hil bash tools/slurm/ci-single-node.sh [--keep | --stop]
#     --keep   leave munged/slurmctld/slurmd running at exit (default: stop them)
#     --stop   only stop the daemons this script starts, then exit
#
# ENVIRONMENT
#   AMT_HIL         the binary (default target/release/amt-hil)
#   SCENARIOS       scenario paths (default "scenarios/matrix scenarios/conditions")
#   CAMPAIGN_FLAGS  (default "--controller pid")
#   SHARDS          array size (default 4)
#   OUT             output folder (default target/slurm-campaign)
#   JOB_TIMEOUT     seconds sbatch --wait may take (default 600)
#
# EXIT: 0 = merged == local; 1 = any failure (message on stderr).
set -euo pipefail

cd "$(dirname "$0")/../.."
AMT_HIL=${AMT_HIL:-target/release/amt-hil}
SCENARIOS=${SCENARIOS:-scenarios/matrix scenarios/conditions}
CAMPAIGN_FLAGS=${CAMPAIGN_FLAGS:---controller pid}
SHARDS=${SHARDS:-4}
OUT=${OUT:-target/slurm-campaign}
JOB_TIMEOUT=${JOB_TIMEOUT:-600}
HOST=$(hostname -s)
KEEP=0

log() { echo "==> [${SECONDS}s] $*"; }
die() { echo "ci-single-node: error: $*" >&2; exit 1; }

# Stop the daemons by their pid files, never by name (other instances are
# not ours), and only if the pid still is that daemon (pids get reused).
stop_daemons() {
    local d name pid pids=()
    log "stopping slurmd, slurmctld, munged"
    for d in slurmd:/run/slurmd.pid slurmctld:/run/slurmctld.pid munged:/run/munge/munged.pid; do
        name=${d%%:*}; d=${d#*:}
        pid=$(cat "$d" 2>/dev/null) || continue
        if [ "$(cat "/proc/$pid/comm" 2>/dev/null)" = "$name" ]; then
            kill "$pid" && pids+=("$pid")
        fi
        rm -f "$d"
    done
    # All at once, then wait (each takes 1-2 s to shut down).
    for _ in $(seq 100); do
        kill -0 "${pids[@]}" 2>/dev/null || break
        sleep 0.1
    done
    return 0
}

case ${1:-} in
    --keep) KEEP=1 ;;
    --stop) stop_daemons; exit 0 ;;
    "") ;;
    *) die "unknown option $1 (use --keep or --stop)" ;;
esac
[ "$(id -u)" -eq 0 ] || die "run as root (installs packages, starts daemons)"
[ -x "$AMT_HIL" ] || die "AMT_HIL=$AMT_HIL is not an executable"
AMT_HIL=$(realpath "$AMT_HIL")
SECONDS=0

# --- install ---------------------------------------------------------------
# Only what is missing, so a re-run needs no network (python3 for the
# comparison: minimal Debian images lack it).
need=()
command -v slurmctld >/dev/null || need+=(slurm-wlm)
command -v munged >/dev/null || need+=(munge)
command -v python3 >/dev/null || need+=(python3)
if [ ${#need[@]} -gt 0 ]; then
    log "installing ${need[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi

# --- munge -----------------------------------------------------------------
# A re-run restarts everything, so a changed config or a stale daemon from a
# --keep run cannot leak into this one.
# Where systemd runs, the packages' postinst started its own services.
[ ! -d /run/systemd/system ] || systemctl stop slurmd slurmctld munge 2>/dev/null || true
stop_daemons
[ "$KEEP" -eq 1 ] || trap stop_daemons EXIT
if [ ! -s /etc/munge/munge.key ]; then
    log "creating /etc/munge/munge.key"
    mungekey --create --keyfile=/etc/munge/munge.key 2>/dev/null ||
        dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
fi
chown munge:munge /etc/munge/munge.key && chmod 0400 /etc/munge/munge.key
install -d -o munge -g munge -m 0755 /run/munge
install -d -o munge -g munge -m 0700 /var/lib/munge /var/log/munge
log "starting munged"
runuser -u munge -- munged
munge -n | unmunge >/dev/null || die "munge does not round-trip a credential"

# --- slurm -----------------------------------------------------------------
log "writing /etc/slurm/slurm.conf for node $HOST ($(nproc) CPUs)"
install -d /etc/slurm /var/spool/slurmctld /var/spool/slurmd /var/log/slurm
# 127.0.0.1 addresses: CI hostnames may not resolve. linuxproc/none: cgroups
# are often unusable in CI containers. No accounting: nothing to set up.
cat >/etc/slurm/slurm.conf <<EOF
# written by tools/slurm/ci-single-node.sh -- single-node CI cluster
ClusterName=amt-ci
SlurmctldHost=$HOST(127.0.0.1)
SlurmUser=root
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
MpiDefault=none
MailProg=/bin/true
NodeName=$HOST NodeAddr=127.0.0.1 CPUs=$(nproc) RealMemory=1000 State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
log "starting slurmctld (-c: forget jobs of earlier runs) and slurmd"
slurmctld -c
slurmd

log "waiting for node $HOST to be idle"
state=
for _ in $(seq 60); do
    state=$(sinfo -h -n "$HOST" -o %T 2>/dev/null || true)
    case $state in
        idle) break ;;
        down*|drain*) scontrol update nodename="$HOST" state=resume 2>/dev/null || true ;;
    esac
    sleep 1
done
[ "$state" = idle ] || die "node $HOST is '${state:-unknown}' after 60 s; see /var/log/slurm/*.log"
sinfo

# --- sharded campaign through Slurm ----------------------------------------
rm -rf "$OUT"/shard-* "$OUT"/merged "$OUT"/local "$OUT"/slurm-*.out
mkdir -p "$OUT"
export AMT_HIL CAMPAIGN_FLAGS SHARDS CAMPAIGN_OUT=$OUT  # sbatch passes the environment on
log "sbatch --wait --array=0-$((SHARDS-1)) tools/slurm/campaign.sbatch $SCENARIOS (timeout ${JOB_TIMEOUT}s)"
rc=0
# shellcheck disable=SC2086  # SCENARIOS is a list of paths
timeout "$JOB_TIMEOUT" sbatch --parsable --wait --array="0-$((SHARDS-1))" \
    --output="$OUT/slurm-%A_%a.out" tools/slurm/campaign.sbatch $SCENARIOS \
    >"$OUT/jobid" || rc=$?
jobid=$(cut -d';' -f1 "$OUT/jobid")
if [ "$rc" -ne 0 ]; then
    [ "$rc" -ne 124 ] || { scancel "$jobid" 2>/dev/null || true; die "array job $jobid timed out after ${JOB_TIMEOUT}s"; }
    tail -n 20 "$OUT"/slurm-*.out >&2 || true
    die "array job $jobid failed: sbatch --wait exit $rc (highest task exit)"
fi
# Task states, while slurmctld still remembers them (MinJobAge, 300 s).
scontrol -o show job "$jobid" |
    sed -E 's/.*ArrayTaskId=([0-9]+).*JobState=([A-Z_]+).*ExitCode=([0-9:]+).*/   task \1: \2 exit \3/' || true
bad=$(scontrol -o show job "$jobid" | grep -vc 'JobState=COMPLETED' || true)
[ "$bad" -eq 0 ] || die "$bad task(s) of job $jobid not COMPLETED"
for i in $(seq 0 $((SHARDS-1))); do
    [ -s "$OUT/shard-$i/campaign.json" ] || die "shard $i wrote no $OUT/shard-$i/campaign.json"
done

log "merging $SHARDS shards into $OUT/merged"
rc=0; "$AMT_HIL" campaign merge "$OUT"/shard-* --out "$OUT/merged" || rc=$?
[ "$rc" -eq 0 ] || [ "$rc" -eq 12 ] || die "campaign merge exit $rc"

log "running the same campaign unsharded into $OUT/local"
rc=0
# shellcheck disable=SC2086
"$AMT_HIL" campaign $SCENARIOS $CAMPAIGN_FLAGS --out "$OUT/local" >"$OUT/local.log" 2>&1 || rc=$?
[ "$rc" -eq 0 ] || [ "$rc" -eq 12 ] || { cat "$OUT/local.log" >&2; die "local campaign exit $rc"; }

log "comparing $OUT/merged/campaign.json with $OUT/local/campaign.json"
python3 - "$OUT/merged/campaign.json" "$OUT/local/campaign.json" <<'PY'
import json, sys
m, l = (json.load(open(p)) for p in sys.argv[1:3])
keys = ("index", "id", "status", "run_exit", "verdicts", "trajectory_sha256")
diffs = []
if m["summary"] != l["summary"]:
    diffs.append(f"summary: merged {m['summary']} != local {l['summary']}")
if len(m["cases"]) != len(l["cases"]):
    diffs.append(f"case count: merged {len(m['cases'])} != local {len(l['cases'])}")
for a, b in zip(m["cases"], l["cases"]):
    for k in keys:
        if a.get(k) != b.get(k):
            diffs.append(f"case {a.get('index')} {a.get('id')}: {k} merged {a.get(k)!r} != local {b.get(k)!r}")
for d in diffs:
    print("DIFF", d, file=sys.stderr)
if diffs:
    sys.exit(f"merged report differs from the local run in {len(diffs)} place(s)")
print(f"identical: {len(m['cases'])} cases, summary {m['summary']}")
PY

log "ok: Slurm campaign == local campaign (${SECONDS}s)"
