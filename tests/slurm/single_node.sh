#!/usr/bin/env bash
# A single-node Slurm on this machine for the tests: a munge key, munged,
# slurmctld and slurmd in the foreground on localhost with a configuration
# written here, under a temporary folder. Runs the given command with
# SLURM_CONF set, then stops the daemons.
# Exit status: the command's; 77 when Slurm cannot start here (not
# installed, or the daemons do not come up), with the reason on stderr.
# Usage: tests/slurm/single_node.sh COMMAND [ARGS...]
set -uo pipefail
skip() { echo "single_node.sh: Slurm cannot start here: $*" >&2; exit 77; }
for b in munged slurmctld slurmd sbatch sinfo squeue; do
  command -v "$b" >/dev/null 2>&1 || PATH="$PATH:/usr/sbin" command -v "$b" >/dev/null 2>&1 || skip "$b not installed (apt-get install slurm-wlm munge)"
done
export PATH="$PATH:/usr/sbin"
T="$(mktemp -d /tmp/rgm-slurm.XXXXXX)"
PIDS=()
cleanup() {
  for p in "${PIDS[@]}"; do kill "$p" 2>/dev/null; done
  sleep 0.5
  for p in "${PIDS[@]}"; do kill -9 "$p" 2>/dev/null; done
  rm -rf "$T"
}
trap cleanup EXIT
mkdir -p "$T/state" "$T/spool" "$T/munge"
chmod 711 "$T/munge"
dd if=/dev/urandom of="$T/munge/munge.key" bs=1024 count=1 status=none
chmod 400 "$T/munge/munge.key"
MUNGE_SOCKET="$T/munge/munge.socket"
munged --foreground --force --key-file="$T/munge/munge.key" --socket="$MUNGE_SOCKET" \
  --pid-file="$T/munge/munged.pid" --log-file="$T/munge/munged.log" --seed-file="$T/munge/munge.seed" \
  > "$T/munge/munged.out" 2>&1 &
PIDS+=($!)
for _ in $(seq 50); do [ -S "$MUNGE_SOCKET" ] && break; sleep 0.1; done
[ -S "$MUNGE_SOCKET" ] || skip "munged did not start ($(tail -3 "$T/munge/munged.log" 2>/dev/null))"

# Free ports for the controller and the node.
port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }
CTLD_PORT="$(port)"; SLURMD_PORT="$(port)"
CPUS="$(nproc)"
USER_NAME="$(id -un)"
cat > "$T/slurm.conf" <<CONF
ClusterName=rgmtest
SlurmctldHost=localhost
SlurmctldPort=$CTLD_PORT
SlurmdPort=$SLURMD_PORT
SlurmUser=$USER_NAME
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$MUNGE_SOCKET
StateSaveLocation=$T/state
SlurmdSpoolDir=$T/spool
SlurmctldPidFile=$T/slurmctld.pid
SlurmdPidFile=$T/slurmd.pid
SlurmctldLogFile=$T/slurmctld.log
SlurmdLogFile=$T/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
MpiDefault=none
SlurmctldTimeout=30
SlurmdTimeout=30
NodeName=localhost NodeAddr=127.0.0.1 CPUs=$CPUS State=UNKNOWN
PartitionName=test Nodes=localhost Default=YES MaxTime=INFINITE State=UP OverSubscribe=FORCE:4
CONF
export SLURM_CONF="$T/slurm.conf"
slurmctld -D -i -f "$SLURM_CONF" > "$T/slurmctld.out" 2>&1 &
PIDS+=($!)
slurmd -D -N localhost -f "$SLURM_CONF" > "$T/slurmd.out" 2>&1 &
PIDS+=($!)
up=""
for _ in $(seq 100); do
  if sinfo -h -o "%t" 2>/dev/null | grep -qE "idle|mix|alloc"; then up=1; break; fi
  sleep 0.2
done
[ -n "$up" ] || skip "the node did not come up: $(tail -3 "$T/slurmctld.log" "$T/slurmd.log" "$T/slurmctld.out" "$T/slurmd.out" 2>/dev/null | tr '\n' ' ')"
echo "single_node.sh: Slurm up (controller port $CTLD_PORT, $CPUS CPUs)" >&2
"$@"
status=$?
if [ $status -ne 0 ]; then
  echo "single_node.sh: the command failed ($status); slurmctld log:" >&2
  tail -20 "$T/slurmctld.log" >&2
fi
exit $status
