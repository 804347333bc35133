#!/usr/bin/env bash
# A one-node Slurm cluster for the tests, in a folder of its own:
#   slurm-cluster.sh start DIR   writes DIR/slurm.conf, starts slurmctld and slurmd, waits until the node is idle
#   slurm-cluster.sh stop DIR    scontrol shutdown, then waits for both daemons to go
# Callers export SLURM_CONF=DIR/slurm.conf. No authentication (auth/none,
# cred/none): for a throwaway cluster on this machine only. Addresses are
# given, so the cluster needs no name lookup (a bare root has no /etc/hosts).
set -u
cmd=$1 dir=$2
export SLURM_CONF=$dir/slurm.conf
case $cmd in
start)
    mkdir -p "$dir/state" "$dir/spool" "$dir/log"
    cpus=$(nproc)
    cat >"$SLURM_CONF" <<CONF
ClusterName=trishift-test
SlurmctldHost=localhost(127.0.0.1)
AuthType=auth/none
CredType=cred/none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/builtin
SchedulerParameters=batch_sched_delay=0
MinJobAge=3600
ReturnToService=2
SlurmUser=root
SlurmdUser=root
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
SlurmctldPort=${TS_SLURM_PORT:-16817}
SlurmdPort=$(( ${TS_SLURM_PORT:-16817} + 1 ))
JobCompType=jobcomp/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
KillWait=10
NodeName=localhost NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=2000 State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
CONF
    # a start that fails stops what it started and names the cause from the daemons' own logs
    # (e.g. slurmd's hwloc aborting on a root without /sys)
    give_up() {
        echo "$1" >&2
        local cause
        # the daemon that failed is named first: slurmd's own lines, else slurmctld's
        # (whose harmless "no state file" errors would otherwise crowd slurmd's out)
        cause=$(grep -hiE "error|fatal|abort" "$dir/log/slurmd.log" "$dir/log/d.out" 2>/dev/null | tail -3)
        [ -n "$cause" ] || cause=$(grep -hiE "error|fatal|abort" "$dir/log/slurmctld.log" "$dir/log/ctld.out" 2>/dev/null | tail -3)
        [ -n "$cause" ] && printf 'cause, from the daemons'"'"' logs:\n%s\n' "$cause" >&2
        bash "$0" stop "$dir" >/dev/null 2>&1
        exit 1
    }
    slurmctld -c >"$dir/log/ctld.out" 2>&1 || give_up "slurmctld did not start"
    slurmd -N localhost >"$dir/log/d.out" 2>&1 || give_up "slurmd did not start"
    for _ in $(seq 1 60); do
        state=$(timeout 5 sinfo -h -n localhost -o %t 2>/dev/null | head -1)
        case $state in idle*|mix*|alloc*) exit 0 ;; esac
        sleep 1
    done
    give_up "the test cluster's node never became idle (state '$state'); see $dir/log"
    ;;
stop)
    timeout 10 scontrol shutdown >/dev/null 2>&1
    for _ in $(seq 1 20); do
        pgrep -f "slurmctld -c" >/dev/null || pgrep -f "slurmd -N localhost" >/dev/null || exit 0
        sleep 0.5
    done
    [ -f "$dir/slurmctld.pid" ] && kill "$(cat "$dir/slurmctld.pid")" 2>/dev/null
    [ -f "$dir/slurmd.pid" ] && kill "$(cat "$dir/slurmd.pid")" 2>/dev/null
    # a daemon that died before writing its pid file, or one that ignores the first signal
    sleep 0.5
    pkill -f "slurmctld -c" 2>/dev/null
    pkill -f "slurmd -N localhost" 2>/dev/null
    # a daemon takes a moment to exit after its signal: stop returns only once both are gone
    # (SIGKILL after 5 s), so whoever checks right after sees none
    for _ in $(seq 1 10); do
        pgrep -f "slurmctld -c" >/dev/null || pgrep -f "slurmd -N localhost" >/dev/null || exit 0
        sleep 0.5
    done
    pkill -9 -f "slurmctld -c" 2>/dev/null
    pkill -9 -f "slurmd -N localhost" 2>/dev/null
    for _ in $(seq 1 10); do
        pgrep -f "slurmctld -c" >/dev/null || pgrep -f "slurmd -N localhost" >/dev/null || exit 0
        sleep 0.2
    done
    exit 0
    ;;
esac
