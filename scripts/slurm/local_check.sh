#!/usr/bin/env bash
# Checks the Slurm path end to end on this machine: a single-node Slurm (Debian's slurm-wlm and
# munge, installed with apt when missing; needs root) started on localhost with a throwaway
# config, a small study submitted with scripts/slurm/submit_study.sh as a 3-task job array plus
# the merge job, and the merged study.md, study.csv and study.json compared byte for byte with
# one unsharded run of the same study. Stops the daemons it started. Not part of CI (CI keeps
# the shard-and-merge test in tests/study.rs).
#   scripts/slurm/local_check.sh
set -euo pipefail
repo="$(cd "$(dirname "$0")/../.." && pwd)"
cd "$repo"
bin="$repo/target/release/selectfusion"
[ -x "$bin" ] || cargo build --release
if ! command -v slurmctld > /dev/null || ! command -v munged > /dev/null; then
  apt-get install -y -q slurm-wlm munge > /dev/null || {
    apt-get update -q > /dev/null && apt-get install -y -q slurm-wlm munge > /dev/null
  }
fi
work="$(mktemp -d /tmp/sf-slurm-check.XXXXXX)"
node="$(hostname -s)"
cpus="$(nproc)"
cleanup() {
  [ -f "$work/slurmd.pid" ] && kill "$(cat "$work/slurmd.pid")" 2> /dev/null || true
  [ -f "$work/slurmctld.pid" ] && kill "$(cat "$work/slurmctld.pid")" 2> /dev/null || true
  [ -f "$work/munged.pid" ] && kill "$(cat "$work/munged.pid")" 2> /dev/null || true
}
trap cleanup EXIT
mkdir -p "$work/state" "$work/spool" "$work/munge"
# munge: its own key and socket in the work folder.
dd if=/dev/urandom bs=1 count=1024 of="$work/munge/munge.key" 2> /dev/null
chmod 400 "$work/munge/munge.key"
chown -R munge:munge "$work/munge" 2> /dev/null || true
munged --key-file="$work/munge/munge.key" --socket="$work/munge/munge.socket" \
  --pid-file="$work/munged.pid" --log-file="$work/munged.log" --seed-file="$work/munge/seed" \
  --force
cat > "$work/slurm.conf" << CONF
ClusterName=sfcheck
SlurmctldHost=$node
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$work/munge/munge.socket
CredType=cred/munge
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/slurmctld.log
SlurmdLogFile=$work/slurmd.log
SlurmctldPort=16817
SlurmdPort=16818
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
NodeName=$node NodeAddr=127.0.0.1 CPUs=$cpus State=UNKNOWN
PartitionName=check Nodes=$node Default=YES MaxTime=INFINITE State=UP OverSubscribe=YES
CONF
export SLURM_CONF="$work/slurm.conf"
slurmctld -f "$SLURM_CONF"
slurmd -f "$SLURM_CONF"
for _ in $(seq 60); do
  sinfo -h -o %t 2> /dev/null | grep -qE '^idle' && break
  sleep 1
done
sinfo -h -o %t | grep -qE '^idle' || { echo "FAIL: the node did not come up" >&2; tail "$work"/*.log >&2; exit 1; }
echo "slurm up: $(sinfo -h -o '%P %D %t %C')"
args=(--task reloc
  --model assets/models/reloc7s-rgb.safetensors --model assets/models/reloc7s-hard.safetensors
  --sequence "../shared/data/7scenes_redkitchen_excerpt?frames=600-699"
  --test-sets clean,occlusion,missing-image --seeds 0,1)
[ -d ../shared/data/7scenes_redkitchen_excerpt ] || {
  args=(--task vio --model assets/models/vio-vision.safetensors
    --model assets/models/vio-hard.safetensors
    --sequence "synthetic:driving?seed=103&frames=60&width=192&height=64&lidar=0"
    --test-sets clean,missing-image --seeds 0,1 --kitti-lengths 10,20,40)
}
"$bin" study "${args[@]}" --out-dir "$work/unsharded" > /dev/null
SF_BIN="$bin" scripts/slurm/submit_study.sh 3 "$work/sharded" "${args[@]}"
for _ in $(seq 300); do
  [ -z "$(squeue -h 2> /dev/null)" ] && break
  sleep 1
done
[ -z "$(squeue -h)" ] || { echo "FAIL: jobs still queued after 5 minutes" >&2; squeue >&2; exit 1; }
ls "$work/sharded"
status=0
for f in study.md study.csv study.json; do
  if cmp -s "$work/unsharded/$f" "$work/sharded/$f"; then
    echo "same: $f"
  else
    echo "FAIL: $f differs from the unsharded run (or is missing)" >&2
    status=1
  fi
done
[ "$status" = 0 ] && echo "PASS: 3 Slurm array tasks + merge = one unsharded run, bit for bit"
exit "$status"
