# Sourced by the farm tests: a single-node Slurm cluster of this machine, started as root in
# a scratch folder and stopped again (`cluster_start DIR`, `cluster_stop`). Needs Debian's
# slurm-wlm and munge packages (`cluster_install` installs them with apt when missing).

cluster_install() {
  command -v sbatch >/dev/null 2>&1 && command -v munged >/dev/null 2>&1 && return 0
  command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ] || return 1
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge >/dev/null
}

cluster_start() {
  CLUSTER_DIR=$1
  local host
  host=$(hostname -s)
  mkdir -p "$CLUSTER_DIR"/{state,spool,munge,log}
  # munge: its own key and socket, so a munged the machine already runs is left alone
  dd if=/dev/urandom of="$CLUSTER_DIR/munge/munge.key" bs=1024 count=1 status=none
  chmod 400 "$CLUSTER_DIR/munge/munge.key"
  export MUNGE_SOCKET="$CLUSTER_DIR/munge/socket"
  munged --force --key-file="$CLUSTER_DIR/munge/munge.key" --socket="$MUNGE_SOCKET" \
    --pid-file="$CLUSTER_DIR/munge/munged.pid" --log-file="$CLUSTER_DIR/log/munged.log" \
    --seed-file="$CLUSTER_DIR/munge/seed"
  export SLURM_CONF="$CLUSTER_DIR/slurm.conf"
  cat >"$SLURM_CONF" <<CONF
ClusterName=awamtest
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$MUNGE_SOCKET,cred_expire=5
CredType=cred/munge
StateSaveLocation=$CLUSTER_DIR/state
SlurmdSpoolDir=$CLUSTER_DIR/spool
SlurmctldPidFile=$CLUSTER_DIR/slurmctld.pid
SlurmdPidFile=$CLUSTER_DIR/slurmd.pid
SlurmctldLogFile=$CLUSTER_DIR/log/slurmctld.log
SlurmdLogFile=$CLUSTER_DIR/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
ReturnToService=2
JobRequeue=1
KillWait=10
SchedulerType=sched/builtin
SchedulerParameters=sched_interval=1
NodeName=$host NodeAddr=127.0.0.1 CPUs=2 State=UNKNOWN
PartitionName=test Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
  slurmctld -f "$SLURM_CONF"
  slurmd -f "$SLURM_CONF"
  local i
  for i in $(seq 1 60); do
    if sinfo -h -o '%T' 2>/dev/null | grep -qx idle; then return 0; fi
    sleep 0.5
  done
  echo "slurm did not come up; its logs:" >&2
  tail -n 20 "$CLUSTER_DIR"/log/*.log >&2
  return 1
}

cluster_stop() {
  [ -n "${CLUSTER_DIR:-}" ] || return 0
  local f
  for f in slurmd.pid slurmctld.pid munge/munged.pid; do
    [ -f "$CLUSTER_DIR/$f" ] && kill "$(cat "$CLUSTER_DIR/$f")" 2>/dev/null
  done
  sleep 1
  CLUSTER_DIR=
}
