#!/bin/bash
# tools/slurm/campaign.sbatch -- run one shard of an amt-hil campaign per
# Slurm array task.
#
# SUBMIT (from the repo root: the job runs in the submit directory, so relative
# scenario paths and CAMPAIGN_OUT resolve there):
#   sbatch --array=0-3 tools/slurm/campaign.sbatch scenarios/matrix scenarios/conditions
#   CAMPAIGN_FLAGS="--controller pid" AMT_HIL=$PWD/target/release/amt-hil \
#     sbatch --array=0-7 tools/slurm/campaign.sbatch scenarios
#   The array must be contiguous and 0-based (0-(N-1)): task I runs shard I/N.
#   A throttle such as --array=0-7%2 is fine.
#
# MERGE (after all tasks ended; e.g. `sbatch --wait`, or a job with
# --dependency=afterok:<jobid>):
#   amt-hil campaign merge out/campaign/shard-* --out out/campaign/merged
#   Verdicts are read from the merged report (exit 12 = some verdict failed),
#   not from Slurm's job state: a task ends COMPLETED whenever its campaign ran.
#
# ENVIRONMENT (sbatch exports the submitter's environment by default)
#   AMT_HIL         the binary (default: amt-hil on PATH)
#   CAMPAIGN_FLAGS  extra flags, word-split, e.g. "--controller pid"
#   CAMPAIGN_OUT    parent of the shard-I folders (default out/campaign)
#   SHARDS          shard count N, only if SLURM_ARRAY_TASK_COUNT is unset
#                   (it is set by Slurm >= 20.x)
#
# EXIT: 0 when the campaign ran (amt-hil exit 0 or 12), else amt-hil's code
# (2 = config error, ...), so Slurm marks the task FAILED.
#
#SBATCH --job-name=amt-hil-campaign
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=1
#SBATCH --output=slurm-%A_%a.out

set -uo pipefail

die() { echo "campaign.sbatch: error: $*" >&2; exit 2; }

[ -n "${SLURM_ARRAY_TASK_ID:-}" ] ||
    die "not an array task; submit with sbatch --array=0-(N-1) tools/slurm/campaign.sbatch PATHS..."
i=$SLURM_ARRAY_TASK_ID
n=${SLURM_ARRAY_TASK_COUNT:-${SHARDS:-}}
[ -n "$n" ] || die "shard count unknown: SLURM_ARRAY_TASK_COUNT unset (Slurm < 20?); export SHARDS=N"
[ "$i" -lt "$n" ] 2>/dev/null || die "task id $i not below shard count $n (array must be 0-(N-1))"

out=${CAMPAIGN_OUT:-out/campaign}/shard-$i

# Keep the worker threads to the CPUs Slurm gave us, unless the user chose
# (amt-hil rejects a repeated --jobs).
jobs=()
case " ${CAMPAIGN_FLAGS:-} $* " in
    *" --jobs"*) ;;
    *) jobs=(--jobs "${SLURM_CPUS_PER_TASK:-1}") ;;
esac

echo "task $i/$n on $(hostname -s): ${AMT_HIL:-amt-hil} campaign $* ${CAMPAIGN_FLAGS:-} ${jobs[*]} --shard $i/$n --out $out"
rc=0
# shellcheck disable=SC2086  # CAMPAIGN_FLAGS is a list of flags on purpose
"${AMT_HIL:-amt-hil}" campaign "$@" ${CAMPAIGN_FLAGS:-} "${jobs[@]}" \
    --shard "$i/$n" --out "$out" || rc=$?

case $rc in
    0)  echo "shard $i/$n: all cases passed" ;;
    12) echo "shard $i/$n: ran, some verdicts failed (see the merged report)"; rc=0 ;;
    *)  echo "shard $i/$n: amt-hil campaign failed with exit $rc" >&2 ;;
esac
exit "$rc"
