#!/usr/bin/env bash
# A real single-node Slurm (Debian's slurmctld, slurmd and munge, started
# here as root and stopped at the end) runs a quick experiment A as a 4-task
# job array of scripts/slurm/experiment.sbatch; the merged report must equal
# an unsharded run's byte for byte.
#
#   bash tests/slurm/run.sh HUGDRL_BINARY
set -euo pipefail
cd "$(dirname "$0")/../.."
HUGDRL=$(realpath "${1:?usage: run.sh HUGDRL_BINARY}")
ROOT=$PWD
WORK=$(mktemp -d /tmp/hugdrl-slurm.XXXXXX)
log() { printf '[slurm] %s\n' "$*"; }

pids=()
cleanup() {
    for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
    [ -f "${MUNGE_PID:-}" ] && kill "$(cat "$MUNGE_PID")" 2>/dev/null || true
    sleep 1
}
trap cleanup EXIT

# munge: a key, its directories owned by the munge user, the daemon.
if [ ! -s /etc/munge/munge.key ]; then
    mkdir -p /etc/munge
    dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
fi
mkdir -p /run/munge /var/log/munge /var/lib/munge
chown munge:munge /etc/munge /etc/munge/munge.key /run/munge /var/log/munge /var/lib/munge
chmod 0400 /etc/munge/munge.key
chmod 0700 /etc/munge /var/log/munge /var/lib/munge
chmod 0755 /run/munge
SOCKET=/run/munge/hugdrl-test.socket
MUNGE_PID=/run/munge/hugdrl-test.pid
runuser -u munge -- /usr/sbin/munged --socket="$SOCKET" --pid-file="$MUNGE_PID" --force
export MUNGE_SOCKET=$SOCKET

# Slurm: one node, this host, every CPU.
HOST=$(hostname -s)
CPUS=$(nproc)
mkdir -p "$WORK"/{spool,state,log}
cat >"$WORK/slurm.conf" <<CONF
ClusterName=hugdrl-test
SlurmctldHost=$HOST
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$SOCKET
CredType=cred/munge
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SwitchType=switch/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
SlurmctldPidFile=$WORK/slurmctld.pid
SlurmdPidFile=$WORK/slurmd.pid
SlurmdSpoolDir=$WORK/spool
StateSaveLocation=$WORK/state
SlurmctldLogFile=$WORK/log/slurmctld.log
SlurmdLogFile=$WORK/log/slurmd.log
SlurmctldPort=16817
SlurmdPort=16818
JobCompType=jobcomp/none
AccountingStorageType=accounting_storage/none
NodeName=$HOST CPUs=$CPUS State=UNKNOWN
PartitionName=test Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
CONF
export SLURM_CONF=$WORK/slurm.conf
/usr/sbin/slurmctld -D -i >"$WORK/log/slurmctld.out" 2>&1 &
pids+=($!)
/usr/sbin/slurmd -D >"$WORK/log/slurmd.out" 2>&1 &
pids+=($!)
for _ in $(seq 60); do
    if sinfo -h -o '%T' 2>/dev/null | grep -qE '^(idle|mixed)'; then break; fi
    sleep 1
done
if ! sinfo -h -o '%T' | grep -qE '^(idle|mixed)'; then
    sinfo || true
    tail -20 "$WORK"/log/*.log "$WORK"/log/*.out
    log "the node did not come up"
    exit 1
fi
log "node $HOST up with $CPUS CPUs"

FLAGS=(--quick --participants 2 --cohort-seed 11)
cd "$WORK"
HUGDRL=$HUGDRL sbatch --wait --array=0-3 --chdir="$WORK" "$ROOT/scripts/slurm/experiment.sbatch" a "$WORK/sharded" "${FLAGS[@]}"
for f in "$WORK"/hugdrl-experiment-*.out; do
    grep -q "done in $WORK/sharded" "$f" || { cat "$f"; log "$f: the shard did not finish"; exit 1; }
done
"$HUGDRL" experiment report "$WORK/sharded" >/dev/null
"$HUGDRL" experiment a "${FLAGS[@]}" --out "$WORK/whole" >/dev/null
for f in report.md runs.csv reward.png; do
    cmp "$WORK/sharded/$f" "$WORK/whole/$f" || { log "$f differs between the array and the unsharded run"; exit 1; }
done
log "a 4-task array's merged report equals the unsharded run's, byte for byte"
rm -rf "$WORK"
