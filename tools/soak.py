#!/usr/bin/env python3
"""Soak: one long real-time run of the default scenario, with every cycle accounted
for and the processes' memory and file descriptors sampled all along.

    python3 tools/soak.py [--duration S] [--rate HZ] [--every S] [--bin DIR] [--out DIR] [--json FILE] [--config FILE]

It starts `supervisor run --no-plots --allow-large-output --duration S` on the paper
scenario with its stale-loop failsafe off (as the kill campaign does: over an hour this
shared host stalls for more than 50 ms now and then, and a soak measures leaks and
accounting, not the host; `--config` runs another scenario), finds the
three loop processes among the supervisor's children, and every `--every` seconds
reads each process's resident memory (VmRSS, /proc/PID/status) and open descriptors
(/proc/PID/fd). After the run it checks, from the run's own files:
- published = recorded: each stage's frames published (its report) equal the frames
  the supervisor observed and the cycles in trajectory.csv;
- recorded = histogram: the end-to-end latency histogram's count (summary.json and the
  .hgrm file's total) equals the judged cycles, every cycle but the warm-up's and the
  last;
- memory and descriptors flat: each loop process's last sample against its first
  after the go (the supervisor keeps every cycle's row, so its memory grows by design
  and is shown, not judged).
Standard library only; Linux only. Prints a report and exits 1 if a check fails.
"""

import argparse
import json
import os
import subprocess
import sys
import threading
import time

# A sibling module: the script's own folder is on sys.path.
import procfs

ROLES = ["plant", "estimator", "controller"]


def children_by_name(pid):
    """{executable's file name: pid} of `pid`'s children."""
    found = {}
    for child in procfs.children_of(pid):
        argv = procfs.cmdline(child)
        if argv:
            found[os.path.basename(argv[0])] = child
    return found


def hgrm_total(path):
    """The total count a .hgrm file's footer gives (`#[Total count = N]` lines)."""
    with open(path) as f:
        for line in f:
            if "Total count" in line:
                after = line.split("Total count", 1)[1]
                return int(after.split("=", 1)[1].split(",")[0].strip(" ]\n"))
    raise ValueError(f"{path}: no total count")


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--duration", type=float, default=3600.0)
    p.add_argument("--rate", type=float, default=1000.0)
    p.add_argument("--every", type=float, default=10.0, help="sampling interval, s")
    p.add_argument("--bin", default="target/release")
    p.add_argument("--out", default=None, help="the run's folder (default: a new one under runs/)")
    p.add_argument("--json", default=None, help="write the samples and checks here")
    p.add_argument("--config", default=None, help="the scenario (default: paper, stale failsafe off)")
    a = p.parse_args()

    out = a.out or os.path.join("runs", time.strftime("soak-%Y%m%d-%H%M%S"))
    os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
    config = a.config
    if config is None:
        shown = subprocess.run([os.path.join(a.bin, "supervisor"), "config", "show", "paper"],
                               check=True, capture_output=True, text=True).stdout
        if "failsafe_stale_ms = 50.0" not in shown:
            sys.exit("soak: `config show paper` has no `failsafe_stale_ms = 50.0` to turn off")
        config = out.rstrip("/") + ".scenario.toml"
        with open(config, "w") as f:
            f.write(shown.replace("failsafe_stale_ms = 50.0", "failsafe_stale_ms = 1e9"))
    cmd = [os.path.join(a.bin, "supervisor"), "run", "--no-plots", "--allow-large-output", "--config", config,
           "--duration", str(a.duration), "--rate", str(a.rate), "--out", out]
    print("soak:", " ".join(cmd), flush=True)
    started = time.time()
    sup = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    # Read the console as it comes: an hour of progress lines is more than a pipe holds,
    # and a supervisor whose console is full blocks in its write.
    console_lines = []
    reader = threading.Thread(target=lambda: console_lines.extend(sup.stdout), daemon=True)
    reader.start()
    pids = {}
    while len(pids) < len(ROLES) and sup.poll() is None and time.time() - started < 30:
        pids = {r: pid for r, pid in children_by_name(sup.pid).items() if r in ROLES}
        time.sleep(0.05)
    pids["supervisor"] = sup.pid
    samples = {name: [] for name in pids}
    next_at = time.time()
    while sup.poll() is None:
        now = time.time()
        for name, pid in pids.items():
            s = procfs.rss_and_fds(pid)
            if s is not None:
                samples[name].append((round(now - started, 1), s[0], s[1]))
        next_at += a.every
        while sup.poll() is None and time.time() < next_at:
            time.sleep(0.2)
    reader.join()
    console = "".join(console_lines)
    wall_s = time.time() - started
    print(console, end="")

    checks = []

    def check(name, ok, detail):
        checks.append({"check": name, "ok": bool(ok), "detail": detail})
        print(f"  {'ok  ' if ok else 'FAIL'} {name}: {detail}")

    print(f"soak: exit {sup.returncode} after {wall_s:.0f} s wall")
    s = json.load(open(os.path.join(out, "summary.json")))
    loop = s["loop"]
    procs = loop["processes"]
    cycles = s["cycles"]
    check("the run completed", s["status"] == "completed", f"{s['status']}, {cycles} of {s['cycles_planned']} cycles; verdict: {s['verdict']['says']}")
    with open(os.path.join(out, "trajectory.csv")) as f:
        rows = sum(1 for _ in f) - 1
    published = {
        "measurement": procs["plant"]["cycles_completed"],
        "estimate": procs["estimator"]["estimates_published"],
        "command": procs["controller"]["commands_published"],
    }
    observed = {t: loop["observed"][t]["accepted"] for t in published}
    check("published = observed", published == observed, f"published {published}, the supervisor accepted {observed}")
    check("observed = recorded", all(n == rows == cycles for n in observed.values()),
          f"trajectory.csv rows {rows}, summary cycles {cycles}")
    e2e = loop["timing"]["end_to_end"]["count"]
    judged = (loop.get("deadlines") or {}).get("counts", {}).get("cycles_checked")
    hgrm = hgrm_total(os.path.join(out, "latency_end_to_end.hgrm"))
    warm = cycles - 1 - e2e
    check("recorded = histogram", e2e == judged == hgrm and 0 <= warm <= 1000,
          f"histogram {e2e} (the .hgrm file {hgrm}), judged {judged}: every cycle but the warm-up's {warm} and the last")

    flat = {}
    for name, series in samples.items():
        if len(series) < 3:
            check(f"{name} sampled", False, f"{len(series)} samples")
            continue
        # From the second sample: the first may be taken before the go.
        first, last = series[1], series[-1]
        peak_rss = max(x[1] for x in series[1:])
        peak_fds = max(x[2] for x in series[1:])
        flat[name] = {"rss_kb": [first[1], last[1], peak_rss], "fds": [first[2], last[2], peak_fds],
                      "samples": len(series)}
        detail = (f"RSS {first[1]} -> {last[1]} kB (peak {peak_rss}), descriptors {first[2]} -> {last[2]} "
                  f"(peak {peak_fds}), {len(series)} samples")
        if name == "supervisor":
            print(f"  info {name}: {detail} (it keeps every cycle's row)")
        else:
            check(f"{name} flat", last[1] <= first[1] + 64 and peak_fds == first[2], detail)

    if a.json:
        with open(a.json, "w") as f:
            json.dump({"command": cmd, "wall_s": wall_s, "exit": sup.returncode, "out": out,
                       "checks": checks, "flat": flat, "samples": samples}, f, indent=1)
    sys.exit(0 if all(c["ok"] for c in checks) else 1)


if __name__ == "__main__":
    main()
