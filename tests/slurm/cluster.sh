#!/usr/bin/env bash
# A one-node Slurm cluster for tests/integration/slurm_wedge.rs (Debian's slurm-wlm 22.05 and munge,
# run as root without systemd or cgroups). Usage: cluster.sh up DIR | down DIR.
# `up` writes DIR/slurm.conf, starts munged, slurmctld and slurmd, and waits until the
# node is idle; export SLURM_CONF=DIR/slurm.conf to use it. Ports 6817/6818 are fixed:
# one cluster per machine at a time.
set -euo pipefail
cmd=${1:?up or down}
dir=${2:?folder}
mkdir -p "$dir"
dir=$(cd "$dir" && pwd)
export SLURM_CONF="$dir/slurm.conf"
case "$cmd" in
up)
  if [ -f "$SLURM_CONF" ] && sinfo -h -o '%T' 2>/dev/null | grep -qx idle; then
    echo "slurm already up: SLURM_CONF=$SLURM_CONF"
    exit 0
  fi
  host=$(hostname -s)
  cpus=$(nproc)
  mkdir -p "$dir/state" "$dir/spool" /run/munge
  chown munge:munge /run/munge 2>/dev/null || true
  cat > "$SLURM_CONF" <<CONF
ClusterName=softsub
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/slurmctld.log
SlurmdLogFile=$dir/slurmd.log
MailProg=/bin/true
ReturnToService=2
DependencyParameters=kill_invalid_depend
KillWait=30
MinJobAge=3600
SchedulerParameters=defer_batch
NodeName=$host NodeAddr=127.0.0.1 CPUs=$cpus State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
  if ! pgrep -x munged >/dev/null; then
    if id munge >/dev/null 2>&1; then
      runuser -u munge -- /usr/sbin/munged 2>/dev/null || /usr/sbin/munged --force
    else
      /usr/sbin/munged --force
    fi
  fi
  slurmctld -c -f "$SLURM_CONF"
  slurmd -c -N "$host" -f "$SLURM_CONF"
  for _ in $(seq 1 100); do
    if sinfo -h -o '%T' 2>/dev/null | grep -qx idle; then
      echo "slurm up: SLURM_CONF=$SLURM_CONF"
      exit 0
    fi
    sleep 0.2
  done
  echo "slurm did not come up; logs in $dir" >&2
  tail -n 20 "$dir/slurmctld.log" "$dir/slurmd.log" >&2 || true
  exit 1
  ;;
down)
  for f in slurmd slurmctld; do
    if [ -f "$dir/$f.pid" ]; then kill "$(cat "$dir/$f.pid")" 2>/dev/null || true; fi
  done
  ;;
esac
