#!/usr/bin/env python3
# Usage: pip install hdrhistogram && python3 tools/check_hgrm.py runs/<run>
"""Hand check: decode quadloop's .hlog with the reference HdrHistogram Python port, print
its percentile distribution, and compare with quadloop's .hgrm line for line."""
import io, sys
from hdrh.histogram import HdrHistogram
from hdrh.log import HistogramLogReader

run = sys.argv[1]
reader = HistogramLogReader(f"{run}/latency_end_to_end.hlog", HdrHistogram(1, 60_000_000_000, 3))
total = HdrHistogram(1, 60_000_000_000, 3)
n = 0
while True:
    h = reader.get_next_interval_histogram()
    if h is None:
        break
    total.add(h)
    n += 1
out = io.BytesIO()
total.output_percentile_distribution(out, 1000.0, 5)
ref = out.getvalue().decode().splitlines()
ours = open(f"{run}/latency_end_to_end.hgrm").read().splitlines()
print(f"{n} intervals, {total.get_total_count()} values; reference {len(ref)} lines, ours {len(ours)} lines")
diff = [(i, a, b) for i, (a, b) in enumerate(zip(ref, ours)) if a != b]
print(f"lines that differ: {len(diff)}")
for i, a, b in diff[:8]:
    print(f"{i}:\n  ref  {a!r}\n  ours {b!r}")
