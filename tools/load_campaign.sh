#!/usr/bin/env bash
# The loop under load: one realtime run of the default scenario each, with nothing
# else running, with stress-ng's CPU load on both cores, with memory pressure, and
# beside a second run at the same time; prints each run's verdict, its misses by
# class and how it ended (docs/reliability.md, "Load").
#
#   tools/load_campaign.sh [DURATION_S] [BIN_DIR]
#
# Needs stress-ng (Debian: apt-get install stress-ng). Each run's files go to a
# scratch folder that is removed at the end.
set -euo pipefail
duration="${1:-10}"
bin="${2:-target/release}"
command -v stress-ng > /dev/null || { echo "stress-ng is not installed (apt-get install stress-ng)" >&2; exit 2; }
[ -x "$bin/supervisor" ] || { echo "no supervisor in $bin (cargo build --release --bins)" >&2; exit 2; }
work=$(mktemp -d -t quadloop-load-XXXXXX)
trap 'kill $(jobs -p) 2> /dev/null || true; rm -rf "$work"' EXIT

report() {
    python3 - "$1" "$2" << 'EOF'
import json, sys
label, out = sys.argv[1], sys.argv[2]
s = json.load(open(f"{out}/summary.json"))
c = s["loop"]["deadlines"]["counts"]
stall_ms = s["loop"]["deadlines"]["config"]["stall_threshold_ms"]
e2e = s["loop"]["timing"]["end_to_end"]
print(f"{label:22} {s['status']:10} cycles {s['cycles']:>6}  verdict: {s['verdict']['says']}")
print(f"{'':22} end to end p50 {e2e['p50_us']:.0f} us, p99 {e2e['p99_us']:.0f} us, p99.9 {e2e['p999_us']:.0f} us, "
      f"max {e2e['max_us']:.0f} us; wake-ups over {stall_ms:g} ms late {c['stalls_detected']}, "
      f"longest without a fresh command {c['longest_stale_us'] / 1000:.1f} ms")
if s.get("reason"):
    print(f"{'':22} reason: {s['reason']}")
EOF
}

run() { # label out [extra supervisor args...]
    local label="$1" out="$2"
    shift 2
    "$bin/supervisor" run --no-plots --duration "$duration" --out "$out" "$@" > "$out.log" 2>&1 || true
    report "$label" "$out"
}

run "quiet" "$work/quiet"

stress-ng --cpu 2 --timeout "$((duration + 5))s" --quiet &
sleep 1
run "stress-ng --cpu 2" "$work/cpu"
wait

stress-ng --vm 2 --vm-bytes 75% --timeout "$((duration + 5))s" --quiet &
sleep 2
run "stress-ng --vm 2 (75%)" "$work/vm"
wait

"$bin/supervisor" run --no-plots --duration "$duration" --out "$work/second" > "$work/second.log" 2>&1 &
second=$!
run "beside a second run" "$work/first"
wait "$second" || true
report "the second run" "$work/second"
