#!/usr/bin/env bash
# Runs the Slurm recipe of README.md ("Spreading a sweep over a cluster") on a
# one-node Slurm cluster on this machine and checks that it gives exactly the
# single-run file:
#
#   1. installs Slurm and MUNGE from the Debian packages if they are missing
#      (slurmctld, slurmd, slurm-client, munge: needs root and apt-get);
#   2. writes a minimal one-node configuration (NodeName=localhost with the
#      CPUs and memory `slurmd -C` reports; no cgroups, no accounting) into a
#      private state folder, makes a MUNGE key, and starts munged, slurmctld
#      and slurmd directly (no systemd), all stopped again on exit;
#   3. builds nrfl (`cargo build --release -p nrfl-cli`, honours CARGO_TARGET_DIR;
#      or set NRFL_BIN to a built binary), writes big.toml (a shipped scenario
#      with fewer samples) and the batch script sweep.sh with the README's line,
#      submits it with `sbatch --array=1-N --wait`, merges the shards with the
#      README's `nrfl merge shard-*.csv ...` and compares the bytes with one
#      `nrfl sweep` of the same file (and the merged summary with its summary);
#   4. cuts one shard in the middle of a row, as a preempted task leaves it,
#      shows that the line without --resume refuses to rerun over it, then
#      requeues that array task (`scontrol requeue`, what preemption with
#      PreemptMode=REQUEUE does), whose --resume completes the shard, and
#      compares the bytes again.
#
# Ends with one line `slurm-local: PASS ...` (exit 0) or `slurm-local: FAIL ...`
# (exit 1). Rerunnable: every run starts from an empty state folder, and
# daemons a killed earlier run left behind (recorded by pid in that folder)
# are stopped first. Not part of CI: it needs root, apt-get and free ports.
#
# Environment (all optional):
#   NRFL_SLURM_DIR   state and work folder (default /tmp/nrfl-slurm-local; wiped at start)
#   NRFL_SLURM_N     array tasks = shards (default 16: two-digit names, so the
#                    shell glob's order shard-1, shard-10, ..., shard-2 is exercised)
#   NRFL_SLURM_SAMPLES  samples of the sweep (default 6561 = 81 x 81 grid)
#   NRFL_SLURM_PORT  slurmctld port; slurmd uses the next one (default 6817)
#   NRFL_SLURM_KEEP=1   keep the state folder after a passing run
#   NRFL_BIN         use this nrfl binary instead of building one
set -Eeuo pipefail
# Any failing command ends the run with a FAIL line naming it.
trap 'echo "slurm-local: FAIL: line $LINENO: $BASH_COMMAND"; exit 1' ERR

repo="$(cd "$(dirname "$0")/.." && pwd)"
dir="${NRFL_SLURM_DIR:-/tmp/nrfl-slurm-local}"
n_tasks="${NRFL_SLURM_N:-16}"
samples="${NRFL_SLURM_SAMPLES:-6561}"
port="${NRFL_SLURM_PORT:-6817}"
scenario="$repo/scenarios/chained-slice.toml"   # (16) under (25) on an x1-x2 grid: converged and singular starts

say() { echo "slurm-local: $*"; }
fail() {
    say "FAIL: $*"
    exit 1
}

# ---- stop what an earlier run left behind (by recorded pid, only if it is ours)
stop_recorded() {
    local f pid
    # Clients first, MUNGE last (the Slurm daemons talk to it while stopping).
    for f in "$dir"/pids/{slurmd,slurmctld,munged}; do
        [[ -f $f ]] || continue
        pid="$(cat "$f")"
        # Only a live process whose command line names our state folder.
        if [[ -r /proc/$pid/cmdline ]] && tr '\0' ' ' <"/proc/$pid/cmdline" | grep -qF "$dir"; then
            kill -TERM "$pid" 2>/dev/null || true
            for _ in $(seq 50); do
                kill -0 "$pid" 2>/dev/null || break
                sleep 0.1
            done
            kill -KILL "$pid" 2>/dev/null || true
        fi
        rm -f "$f"
    done
}
if [[ -d $dir/pids ]]; then stop_recorded; fi

t_start=$SECONDS

# ---- 1. Slurm and MUNGE from Debian -----------------------------------------
t0=$SECONDS
if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null ||
    ! command -v sbatch >/dev/null || ! command -v munged >/dev/null; then
    [[ $(id -u) -eq 0 ]] || fail "Slurm is not installed and installing it needs root"
    command -v apt-get >/dev/null || fail "Slurm is not installed and there is no apt-get"
    say "installing slurmctld slurmd slurm-client munge (Debian packages)"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -q >/dev/null
    apt-get install -y -q --no-install-recommends slurmctld slurmd slurm-client munge >/dev/null
fi
t_install=$((SECONDS - t0))
slurm_version="$(slurmd -V | awk '{print $2}')"   # sbatch --version would need a config
say "slurm-wlm $slurm_version, $(munged --version | awk '{print $1}')"

# ---- 2. a one-node cluster ---------------------------------------------------
[[ $(id -u) -eq 0 ]] || fail "the daemons run as root here (SlurmUser=root); run as root"
for p in "$port" "$((port + 1))"; do
    if ss -Hltn "sport = :$p" 2>/dev/null | grep -q .; then
        fail "port $p is in use (another Slurm?); set NRFL_SLURM_PORT"
    fi
done
rm -rf "$dir"
mkdir -p "$dir"/{munge,state,spool,log,pids,work}
chmod 700 "$dir" "$dir/munge"

# `waiting OUT CMD...`: runs CMD in the background, its stdout to the file OUT,
# and waits for it: bash runs an INT/TERM trap only once a foreground command
# has ended, but interrupts `wait` at once. (OUT is an argument, not a
# redirection of this function, so the traps keep the script's stdout.)
waiter=""
waiting() {
    local out=$1
    shift
    "$@" >"$out" &
    waiter=$!
    local rc=0
    wait "$waiter" || rc=$?
    waiter=""
    return "$rc"
}

cleanup() {
    local rc=$?
    set +e
    if [[ -n $waiter ]]; then kill -TERM "$waiter" 2>/dev/null; fi
    if [[ -n ${SLURM_CONF:-} ]] && [[ -f $dir/pids/slurmctld ]]; then
        scancel --quiet --name=nrfl-sweep 2>/dev/null
    fi
    stop_recorded
    if [[ $rc -ne 0 ]]; then
        for f in "$dir"/log/*.log; do
            [[ -f $f ]] && { echo "--- last lines of $f"; tail -n 15 "$f"; }
        done
        echo "slurm-local: state kept in $dir"
    elif [[ ${NRFL_SLURM_KEEP:-0} != 1 ]]; then
        rm -rf "$dir"
    fi
    exit "$rc"
}
trap cleanup EXIT
trap 'say "FAIL: interrupted"; exit 130' INT TERM

# MUNGE: a private key and socket, so a system munged (if any) is untouched.
sock="$dir/munge/munge.socket"
if command -v mungekey >/dev/null; then
    mungekey --create --keyfile="$dir/munge/munge.key"
else
    dd if=/dev/urandom of="$dir/munge/munge.key" bs=1024 count=1 status=none
fi
chmod 400 "$dir/munge/munge.key"
munged --force --foreground --socket="$sock" --key-file="$dir/munge/munge.key" \
    --pid-file="$dir/munge/munged.pid" --seed-file="$dir/munge/munge.seed" \
    --log-file="$dir/log/munged.log" >>"$dir/log/munged.out" 2>&1 &
echo $! >"$dir/pids/munged"
for _ in $(seq 50); do [[ -S $sock ]] && break; sleep 0.1; done
munge --socket="$sock" -n | unmunge --socket="$sock" >/dev/null || fail "munged does not answer on $sock"

# The node as slurmd sees it (CPUs, sockets, cores, threads, RealMemory).
node="$(slurmd -C | head -n 1 | sed 's/^NodeName=[^ ]*/NodeName=localhost/')"
[[ $node == NodeName=localhost\ *CPUs=* ]] || fail "slurmd -C gave no node line: $node"

export SLURM_CONF="$dir/slurm.conf"
cat >"$SLURM_CONF" <<EOF
# One node, no cgroups, no accounting; written by scripts/slurm-local.sh.
ClusterName=nrfl-local
SlurmctldHost=localhost
SlurmctldPort=$port
SlurmdPort=$((port + 1))
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
# cred_expire is also how long a requeued job waits to start again (default 120 s).
AuthInfo=socket=$sock,cred_expire=10
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
$node State=UNKNOWN
PartitionName=local Nodes=localhost Default=YES MaxTime=INFINITE State=UP
EOF

# In the foreground (-D) so that $! is the daemon; their chatter goes to log/.
slurmctld -D -f "$SLURM_CONF" >>"$dir/log/slurmctld.out" 2>&1 &
echo $! >"$dir/pids/slurmctld"
slurmd -D -N localhost -f "$SLURM_CONF" >>"$dir/log/slurmd.out" 2>&1 &
echo $! >"$dir/pids/slurmd"

# Wait until the node is idle (registered and schedulable).
state=""
for _ in $(seq 120); do
    state="$(sinfo -h -N -n localhost -o %T 2>/dev/null || true)"
    [[ $state == idle ]] && break
    sleep 0.5
done
[[ $state == idle ]] || fail "node localhost is '${state:-unreachable}', not idle: $(sinfo -h -R 2>/dev/null)"
say "one-node Slurm $slurm_version up: $node"

# ---- 3. nrfl, the batch script, the array -----------------------------------
t0=$SECONDS
if [[ -n ${NRFL_BIN:-} ]]; then
    bin="$NRFL_BIN"
else
    (cd "$repo" && cargo build --release --quiet -p nrfl-cli)
    target="${CARGO_TARGET_DIR:-$repo/target}"
    [[ $target == /* ]] || target="$repo/$target"
    bin="$target/release/nrfl"
fi
[[ -x $bin ]] || fail "no nrfl binary at $bin"
t_build=$((SECONDS - t0))
# sbatch passes the submitting environment on, so the batch script finds `nrfl`.
bindir="$(cd "$(dirname "$bin")" && pwd)"
export PATH="$bindir:$PATH"

cd "$dir/work"
# big.toml: the shipped scenario with fewer samples (the grid stays square).
sed "s/^n = [0-9]*/n = $samples/" "$scenario" >big.toml
grep -q "^n = $samples\b" big.toml || fail "could not set n = $samples in big.toml"

# The batch script: the README's line, with N = $n_tasks. With --resume the
# same line starts a missing shard, completes a cut one and leaves a whole one
# as it is, so Slurm may rerun (requeue) a task at any point.
cat >sweep.sh <<EOF
#!/bin/bash
#SBATCH --job-name=nrfl-sweep
#SBATCH --output=slurm-%A_%a.out
#SBATCH --cpus-per-task=1
set -euo pipefail
nrfl sweep big.toml --shard \${SLURM_ARRAY_TASK_ID}/$n_tasks --out shard-\${SLURM_ARRAY_TASK_ID}.csv --resume --quiet
EOF
# The line without --resume (as README.md had it before this script ran it).
sed 's/ --resume//' sweep.sh >plain.sh

t0=$SECONDS
say "sbatch --array=1-$n_tasks --wait sweep.sh ($samples samples)"
waiting job.id sbatch --array=1-"$n_tasks" --wait --parsable sweep.sh ||
    fail "the job array failed: $(cat slurm-*.out | head -n 3)"
job="$(cat job.id)"
t_array=$((SECONDS - t0))
# The array's span as Slurm recorded it: first task start to last task end
# (sbatch --wait itself polls, so it returns some seconds later).
span="$(scontrol -o show job "${job%%;*}" | grep -o '\(Start\|End\)Time=[^ ]*' |
    while IFS='=' read -r _ t; do date -d "$t" +%s; done | sort -n | sed -n '1p;$p' | paste -sd' ' |
    awk '{print $2 - $1}')"
for k in $(seq "$n_tasks"); do
    [[ -s shard-$k.csv ]] || fail "array task $k wrote no shard-$k.csv"
done
# Each task ran as its own Slurm job step (one distinct SLURM_ARRAY_TASK_ID each).
logs=(slurm-"${job%%;*}"_*.out)
[[ ${#logs[@]} -eq $n_tasks ]] || fail "expected $n_tasks task logs, found ${#logs[@]}"

# The README's merge, with the shell's (lexical) glob order: shard-1, shard-10, ...
echo "slurm-local: glob order: $(echo shard-*.csv)"
nrfl merge shard-*.csv --out all.csv --summary all.json

t0=$SECONDS
nrfl sweep big.toml --out one.csv --summary one.json --quiet
t_single=$((SECONDS - t0))

cmp all.csv one.csv || fail "the merged shards differ from the single run"
rows=$(($(wc -l <all.csv) - 1))
[[ $rows -eq $samples ]] || fail "all.csv has $rows rows, expected $samples"
# The summaries agree on everything but the run's own timing and provenance
# (merge leaves wall time, rate, threads and scenario hash empty).
if command -v jq >/dev/null; then
    keep='del(.simulated_this_run, .wall_time_s, .traj_per_s, .threads, .scenario_hash)'
    [[ $(jq -S "$keep" all.json) == "$(jq -S "$keep" one.json)" ]] ||
        fail "merged summary differs from the single run's: $(diff <(jq -S "$keep" all.json) <(jq -S "$keep" one.json))"
fi
say "merged $n_tasks shards = single run, byte for byte ($rows rows, $(jq -c .outcomes one.json 2>/dev/null || true))"

# ---- 4. a preempted task, requeued: --resume completes it ----------------
k=$(((n_tasks + 1) / 2))
cp "shard-$k.csv" "shard-$k.full"
lines=$(wc -l <"shard-$k.csv")
keep_lines=$((lines / 2))
# Half the rows and then half of the next row, as a task killed mid-write leaves it.
{
    head -n "$keep_lines" "shard-$k.full"
    sed -n "$((keep_lines + 1))p" "shard-$k.full" | head -c 20
} >"shard-$k.csv"
[[ $(tail -c 1 "shard-$k.csv" | od -An -c | tr -d ' ') != '\n' ]] || fail "the cut shard ends with a whole row"
if nrfl merge shard-*.csv --out cut.csv 2>merge-cut.err; then fail "merge accepted a cut shard"; fi
say "merge refuses the cut shard: $(cat merge-cut.err)"
cp "shard-$k.csv" "shard-$k.cut"
# Without --resume a rerun refuses the existing file (and leaves it alone).
if waiting /dev/null sbatch --array="$k" --wait --quiet plain.sh; then fail "the line without --resume reran over an existing shard"; fi
cmp -s "shard-$k.csv" "shard-$k.cut" || fail "the refused rerun changed shard-$k.csv"
say "rerun without --resume refused: $(grep -h 'error' slurm-*_"$k".out | tail -n 1)"
# Preemption as Slurm does it: requeue the array's task $k, which reruns sweep.sh.
task="${job%%;*}_$k"
scontrol requeue "$task"
state="" restarts=0
for _ in $(seq 240); do
    info="$(scontrol -o show job "$task")"
    state="$(grep -o 'JobState=[A-Z_]*' <<<"$info" | cut -d= -f2)"
    restarts="$(grep -o 'Restarts=[0-9]*' <<<"$info" | cut -d= -f2)"
    [[ $restarts -ge 1 && $state =~ ^(COMPLETED|FAILED|CANCELLED|TIMEOUT|NODE_FAIL|OUT_OF_MEMORY)$ ]] && break
    sleep 0.5
done
[[ $state == COMPLETED && $restarts -ge 1 ]] || fail "requeued task $task ended $state (restarts $restarts): $(tail -n 3 slurm-"$task".out)"
cmp "shard-$k.csv" "shard-$k.full" || fail "shard $k completed by the requeued task differs from the uninterrupted one"
nrfl merge shard-*.csv --out all2.csv
cmp all2.csv one.csv || fail "the merge after the requeue differs from the single run"
say "task $k cut mid-row after $((keep_lines - 1)) of $((lines - 1)) rows, requeued (scontrol requeue $task), completed by --resume: identical"

t_total=$((SECONDS - t_start))
say "times: install ${t_install} s, build ${t_build} s, array of $n_tasks ${t_array} s (tasks ran within ${span:-?} s), single run ${t_single} s, total ${t_total} s"
say "PASS: Slurm $slurm_version job array of $n_tasks shards merged byte-identical to one nrfl sweep; a cut task requeued and completed by --resume"
