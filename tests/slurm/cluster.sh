#!/usr/bin/env bash
# A single-node Slurm cluster on this machine, for the campaign's Slurm test
# (tests/tests/campaign_slurm.rs): munged, slurmctld and slurmd on localhost, with their
# configuration, state and logs in one directory of ours (SLURM_CONF points sbatch there; the
# system's /etc/slurm is not touched).
#
#   tests/slurm/cluster.sh start DIR    # installs slurm-wlm and munge with apt-get when missing
#   SLURM_CONF=DIR/slurm.conf sbatch ...
#   tests/slurm/cluster.sh stop DIR
#
# Needs root (slurmd runs jobs as their user; munged's key belongs to the munge user). Exits 3,
# saying why, when that or apt-get is not available, so a caller can skip with the reason.
set -euo pipefail
cmd=${1:?usage: cluster.sh start|stop DIR}
dir=${2:?usage: cluster.sh start|stop DIR}
mkdir -p "$dir"
dir=$(cd "$dir" && pwd)

stop() {
  for d in slurmd slurmctld; do
    if [ -f "$dir/$d.pid" ]; then
      kill "$(cat "$dir/$d.pid")" 2>/dev/null || true
      rm -f "$dir/$d.pid"
    fi
  done
}

if [ "$cmd" = stop ]; then
  stop
  exit 0
fi
[ "$cmd" = start ] || { echo "cluster.sh: unknown command $cmd (start|stop)" >&2; exit 2; }

if [ "$(id -u)" != 0 ]; then
  echo "cluster.sh: not root: a local slurmd and munged need root" >&2
  exit 3
fi
if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
  if ! command -v apt-get >/dev/null; then
    echo "cluster.sh: slurm-wlm and munge are not installed and there is no apt-get" >&2
    exit 3
  fi
  echo "cluster.sh: installing slurm-wlm and munge (apt-get)" >&2
  if ! DEBIAN_FRONTEND=noninteractive apt-get install -y -q slurm-wlm munge >"$dir/apt.log" 2>&1; then
    DEBIAN_FRONTEND=noninteractive apt-get update -q >>"$dir/apt.log" 2>&1 || true
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q slurm-wlm munge >>"$dir/apt.log" 2>&1 || {
      echo "cluster.sh: apt-get could not install slurm-wlm and munge (see $dir/apt.log)" >&2
      exit 3
    }
  fi
fi

# munge: the package made a key; one munged serves the machine.
if [ ! -s /etc/munge/munge.key ]; then
  mungekey --create --force 2>/dev/null || dd if=/dev/urandom of=/etc/munge/munge.key bs=1 count=128 2>/dev/null
  chown munge:munge /etc/munge/munge.key
  chmod 600 /etc/munge/munge.key
fi
mkdir -p /run/munge /var/log/munge /var/lib/munge
chown munge:munge /run/munge /var/log/munge /var/lib/munge
if ! munge -n </dev/null >/dev/null 2>&1; then
  runuser -u munge -- /usr/sbin/munged
  for _ in $(seq 50); do munge -n </dev/null >/dev/null 2>&1 && break; sleep 0.1; done
fi
munge -n </dev/null >/dev/null 2>&1 || { echo "cluster.sh: munged did not start" >&2; exit 1; }

stop
node=$(hostname -s)
# The node as slurmd sees it (CPUs, cores, memory), so that it registers without a mismatch.
hw=$(slurmd -C | head -n 1 | sed 's/^NodeName=[^ ]* //')
mkdir -p "$dir/state" "$dir/spool"
cat >"$dir/slurm.conf" <<EOF
ClusterName=sitl-test
SlurmctldHost=$node(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/slurmctld.log
SlurmdLogFile=$dir/slurmd.log
SlurmctldPort=${SLURM_TEST_PORT:-6817}
SlurmdPort=$(( ${SLURM_TEST_PORT:-6817} + 1 ))
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
MpiDefault=none
ReturnToService=2
SchedulerType=sched/backfill
NodeName=$node NodeAddr=127.0.0.1 $hw State=UNKNOWN
PartitionName=test Nodes=$node Default=YES MaxTime=INFINITE State=UP
EOF
export SLURM_CONF="$dir/slurm.conf"
slurmctld -c -f "$SLURM_CONF"
slurmd -f "$SLURM_CONF"
for _ in $(seq 100); do
  if sinfo -h -o '%T' 2>/dev/null | grep -qE '^(idle|mixed|allocated)'; then
    echo "cluster.sh: Slurm is up (node $node, SLURM_CONF=$SLURM_CONF)" >&2
    exit 0
  fi
  sleep 0.2
done
echo "cluster.sh: the node did not come up; sinfo says:" >&2
sinfo >&2 || true
tail -n 20 "$dir/slurmctld.log" "$dir/slurmd.log" >&2 || true
exit 1
