#!/usr/bin/env bash
# Paired cost: two three-process loops at once on the loop's core, so that both meet the
# same host at the same moment, and the CPU time each needs per cycle.
#
#   tools/paired_cost.sh ring [PAIRS]               the bare ring against the lockstep loop
#   tools/paired_cost.sh builds DIR_A DIR_B [PAIRS] two lockstep loops, role binaries from
#                                                  DIR_A and DIR_B (e.g. two builds' target/release),
#                                                  each run by its dir's supervisor if it has one,
#                                                  else by $SUPERVISOR (as the ring mode's both are)
#
# Why: on this shared host the speed changes by up to 2x within a day and by +-10% from
# one second to the next, so two loops measured one after the other differ by more than
# most changes do. Run at once, both are interleaved cycle by cycle (SCHED_FIFO at one
# priority on one core: each wake-up queues behind the other loop's), so their cycle
# rates are forced equal and what tells them apart is the CPU time each process used
# (/proc/<pid>/schedstat) per cycle (the first process's voluntary context switches: it
# sleeps once a cycle, waiting for the answer). Both share the caches, so the absolute
# numbers are higher than either alone. One pair takes about 13 s.
#
# Prints one line per pair and the median of the cost ratios (A's CPU per cycle over B's:
# below 1, A is cheaper). Needs `cargo build --release` first.
set -euo pipefail
cd "$(dirname "$0")/.."
SUPERVISOR=${SUPERVISOR:-target/release/supervisor}

usage() {
    sed -n '2,9p' "$0" >&2
    exit 2
}
mode=${1:-}
case "$mode" in
ring) pairs=${2:-5} ;;
builds)
    [ $# -ge 3 ] || usage
    dir_a=$(cd "$2" && pwd)
    dir_b=$(cd "$3" && pwd)
    pairs=${4:-5}
    ;;
*) usage ;;
esac
[[ "$pairs" =~ ^[1-9][0-9]*$ ]] || { echo "PAIRS = '$pairs': give a whole number >= 1" >&2; exit 2; }
[ -x "$SUPERVISOR" ] || { echo "$SUPERVISOR not found: run cargo build --release first" >&2; exit 2; }

scratch=$(mktemp -d /tmp/quadloop-paired.XXXXXX)
started=()
cleanup() {
    for p in "${started[@]}"; do kill -INT "$p" 2>/dev/null || true; done
    wait 2>/dev/null || true
    rm -rf "$scratch"
}
trap cleanup EXIT

# "cycles cpu_ns" of the chain under parent $1: the cycles of its first process $2, the
# CPU time of all three ($2 $3 $4, each matched by pgrep -f under that parent).
chain_snapshot() {
    local parent=$1 first=$2 cpu=0 cycles=0 pid
    shift
    for role in "$@"; do
        pid=$(pgrep -P "$parent" -f -- "$role" | head -1)
        [ -n "$pid" ] || { echo "no process '$role' under $parent" >&2; return 1; }
        cpu=$((cpu + $(cut -d' ' -f1 "/proc/$pid/schedstat")))
        if [ "$role" = "$first" ]; then
            cycles=$(awk '/^voluntary_ctxt_switches/ {print $2}' "/proc/$pid/status")
        fi
    done
    echo "$cycles $cpu"
}

lockstep_run() { # supervisor bin_dir out_dir
    exec "$1" run --mode lockstep --duration 400 --no-plots --bin-dir "$2" --out "$3" \
        >"$3.log" 2>&1
}

# A build's own supervisor where its dir has one (two builds of different frame layouts
# cannot share one), else $SUPERVISOR.
supervisor_of() {
    if [ -x "$1/supervisor" ]; then echo "$1/supervisor"; else echo "$SUPERVISOR"; fi
}

# How each chain's processes are found under their parent (pgrep -f).
ring_roles=("ring-node --role a " "ring-node --role b " "ring-node --role c ")
loop_roles=("/plant " "/estimator " "/controller ")
if [ "$mode" = ring ]; then roles_a=("${ring_roles[@]}"); else roles_a=("${loop_roles[@]}"); fi

printf '%-6s %12s %12s %14s %14s %10s\n' pair "cycles A" "cycles B" "A ns/cycle" "B ns/cycle" "A/B cost"
for pair in $(seq 1 "$pairs"); do
    if [ "$mode" = ring ]; then
        # Round 1 of a bench runs the ring first: 12 s of it, then a short loop.
        "$SUPERVISOR" bench --rounds 1 --skip-realtime --ring-seconds 12 --lockstep-duration 1 \
            --out "$scratch/bench.json" >"$scratch/bench.log" 2>&1 &
        a=$!
        # The loop from the same build as the ring: the supervisor's own directory.
        lockstep_run "$SUPERVISOR" "$(dirname "$SUPERVISOR")" "$scratch/b" &
        b=$!
    elif [ $((pair % 2)) = 1 ]; then
        lockstep_run "$(supervisor_of "$dir_a")" "$dir_a" "$scratch/a" &
        a=$!
        lockstep_run "$(supervisor_of "$dir_b")" "$dir_b" "$scratch/b" &
        b=$!
    else
        # B first in even pairs, so that a bias of the order, if there is one, cancels
        # (two copies of one build, A always first: 0.989 and 0.992).
        lockstep_run "$(supervisor_of "$dir_b")" "$dir_b" "$scratch/b" &
        b=$!
        lockstep_run "$(supervisor_of "$dir_a")" "$dir_a" "$scratch/a" &
        a=$!
    fi
    started=("$a" "$b")
    sleep 3
    a1=$(chain_snapshot "$a" "${roles_a[@]}")
    b1=$(chain_snapshot "$b" "${loop_roles[@]}")
    sleep 4
    a2=$(chain_snapshot "$a" "${roles_a[@]}")
    b2=$(chain_snapshot "$b" "${loop_roles[@]}")
    kill -INT "$b" 2>/dev/null || true
    [ "$mode" = ring ] || kill -INT "$a" 2>/dev/null || true
    wait "$a" "$b" 2>/dev/null || true
    read -r ca1 na1 <<<"$a1"
    read -r ca2 na2 <<<"$a2"
    read -r cb1 nb1 <<<"$b1"
    read -r cb2 nb2 <<<"$b2"
    awk -v p="$pair" -v ca=$((ca2 - ca1)) -v cb=$((cb2 - cb1)) -v na=$((na2 - na1)) -v nb=$((nb2 - nb1)) \
        'BEGIN { printf "%-6s %12d %12d %14.0f %14.0f %10.4f\n", p, ca, cb, na / ca, nb / cb, (na / ca) / (nb / cb) }' |
        tee -a "$scratch/pairs.txt"
done
awk '{print $6}' "$scratch/pairs.txt" | sort -n |
    awk '{v[NR] = $1} END {printf "median A/B cost of %d pairs: %.4f (lowest %.4f, highest %.4f)\n", NR, v[int((NR + 1) / 2)], v[1], v[NR]}'
