#!/usr/bin/env python3
"""Kill campaign: many short real-time runs, each with one process (a loop process or
the supervisor itself) killed, terminated or stopped at a random time, and what came
of it counted.

    python3 tools/kill_campaign.py [--trials N] [--seed S] [--bin DIR] [--json FILE]

Per trial it records how the run ended (the supervisor's exit code and summary
status), how long the loop took to notice, and which of the run's files were left
once every process of it was gone. After the campaign a last clean run must leave
nothing of any trial behind. Standard library only; Linux only (it reads /proc and
makes itself the child subreaper, so that a killed supervisor's loop processes become
its children and it can time their end).

How the detection latency is measured, per target:
- a loop process SIGKILLed or SIGSTOPped: the supervisor injects it (`--fault
  kill:ROLE:t=T` / `freeze:ROLE:t=T`), so the summary holds both the injection time and
  the failsafe time, on the run's own clock: latency = t_s - at_s;
- a loop process SIGTERMed: sent from here; the supervisor's `loop.deaths[0]
  .detected_after_ms` (from the last frame the process sent to the supervisor
  noticing the death);
- the supervisor SIGKILLed: from the kill until every loop process has exited (they
  notice on their own, bus::SupervisorWatch); SIGTERMed: until the supervisor's exit;
  SIGSTOPped for STOP_HOLD_S, then continued: until the supervisor's exit (the loop
  does not notice a stopped supervisor; the supervisor judges the gap once resumed).
"""

import argparse
import ctypes
import glob
import json
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import time

# A sibling module: the script's own folder is on sys.path.
import procfs

TARGETS = ["plant", "estimator", "controller", "supervisor"]
SIGNALS = {"SIGKILL": signal.SIGKILL, "SIGTERM": signal.SIGTERM, "SIGSTOP": signal.SIGSTOP}
RUN_S = 4.0
STOP_HOLD_S = 1.0
PR_SET_CHILD_SUBREAPER = 36


def loop_processes(supervisor_pid, timeout_s=30.0):
    """{role: pid} once the supervisor has started its three loop processes."""
    until = time.monotonic() + timeout_s
    while time.monotonic() < until:
        roles = {}
        for pid in procfs.children_of(supervisor_pid):
            args = procfs.cmdline(pid)
            if "--run-id" in args:
                roles[os.path.basename(args[0])] = (pid, args[args.index("--run-id") + 1])
        if len(roles) == 3:
            return roles
        time.sleep(0.01)
    return None


def resources_of(run_id):
    """The run's files: its shared-memory files and its state folder."""
    shm = glob.glob(f"/dev/shm/ql_{run_id}_*")
    roots = [p for p in glob.glob(f"/tmp/quadloop-*/{run_id}") if os.path.lexists(p)]
    return shm + roots


def reap_all(pids, timeout_s=60.0):
    """Waits for orphans (our children, as subreaper): {pid: seconds until reaped}."""
    start = time.monotonic()
    left, ended = set(pids), {}
    while left and time.monotonic() - start < timeout_s:
        for pid in list(left):
            try:
                done, _ = os.waitpid(pid, os.WNOHANG)
            except ChildProcessError:
                done = pid
            if done == pid:
                ended[pid] = time.monotonic() - start
                left.discard(pid)
        time.sleep(0.0005)
    return ended, left


def read_summary(out):
    try:
        with open(os.path.join(out, "summary.json")) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def trial(bin_dir, scenario, target, sig_name, at_s, work):
    out = os.path.join(work, f"{target}-{sig_name}-{at_s:.3f}")
    args = [os.path.join(bin_dir, "supervisor"), "run", "--no-plots", "--duration", str(RUN_S),
            "--config", scenario, "--out", out]
    child_fault = target != "supervisor" and sig_name in ("SIGKILL", "SIGSTOP")
    if child_fault:
        kind = "kill" if sig_name == "SIGKILL" else "freeze"
        args += ["--fault", f"{kind}:{target}:t={at_s:.3f}"]
    sup = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    roles = loop_processes(sup.pid)
    record = {"target": target, "signal": sig_name, "at_s": at_s}
    if roles is None:
        sup.kill()
        sup.wait()
        record.update(outcome="never-started")
        return record, None
    run_id = next(iter(roles.values()))[1]
    record["run_id"] = run_id
    latency_ms = None
    orphans_left = []
    if not child_fault:
        # From the three processes' start: the handshake and go take a fraction of a
        # second, so at_s is approximately the run's time.
        time.sleep(at_s)
        if target == "supervisor":
            sent = time.monotonic()
            os.kill(sup.pid, SIGNALS[sig_name])
            if sig_name == "SIGKILL":
                sup.wait()
                ended, left = reap_all([pid for pid, _ in roles.values()])
                latency_ms = max(ended.values()) * 1e3 if ended else None
                orphans_left = sorted(left)
            elif sig_name == "SIGSTOP":
                time.sleep(STOP_HOLD_S)
                os.kill(sup.pid, signal.SIGCONT)
            if sig_name != "SIGKILL":
                sup.wait()
                latency_ms = (time.monotonic() - sent) * 1e3
        else:
            os.kill(roles[target][0], signal.SIGTERM)
    code = sup.wait()
    summary = read_summary(out)
    record.update(exit_code=code, status=summary and summary.get("status"),
                  reason=summary and summary.get("reason"), orphans_left=orphans_left)
    if summary and latency_ms is None:
        if child_fault:
            injected = summary["loop"].get("kills_and_freezes") or []
            if injected and summary.get("t_s") is not None:
                latency_ms = (summary["t_s"] - injected[0]["at_s"]) * 1e3
        else:
            deaths = summary["loop"].get("deaths") or []
            if deaths:
                latency_ms = deaths[0].get("detected_after_ms")
    record["detection_ms"] = latency_ms
    # Every process of the run is gone now (reaped by the supervisor or by us).
    record["resources_left"] = resources_of(run_id)
    return record, run_id


def percentile(values, q):
    values = sorted(values)
    if not values:
        return None
    return values[min(len(values) - 1, int(round(q * (len(values) - 1))))]


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=3, help="trials per target and signal")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--bin", default="target/release", help="where the executables are")
    parser.add_argument("--json", default="target/kill-campaign.json")
    a = parser.parse_args()
    if a.trials < 1:
        parser.error(f"--trials = {a.trials}: must be at least 1")
    if not os.path.exists(os.path.join(a.bin, "supervisor")):
        parser.error(f"--bin = {a.bin}: no supervisor there (build with "
                     "`cargo build --release --bins`)")
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0) != 0:
        sys.exit("cannot become the child subreaper (prctl): Linux only")
    rng = random.Random(a.seed)
    work = tempfile.mkdtemp(prefix="quadloop-kill-campaign-")
    # The paper scenario with the miss failsafe off: the host's own stalls must not end
    # a trial before its fault.
    shown = subprocess.run([os.path.join(a.bin, "supervisor"), "config", "show", "paper"],
                           check=True, capture_output=True, text=True).stdout
    scenario = os.path.join(work, "scenario.toml")
    with open(scenario, "w") as f:
        f.write(shown.replace("failsafe_stale_ms = 50.0", "failsafe_stale_ms = 1e9"))
    plan = [(t, s) for t in TARGETS for s in SIGNALS for _ in range(a.trials)]
    rng.shuffle(plan)
    records, run_ids = [], []
    for i, (target, sig_name) in enumerate(plan):
        at_s = rng.uniform(0.5, RUN_S - 1.0)
        record, run_id = trial(a.bin, scenario, target, sig_name, at_s, work)
        records.append(record)
        if run_id:
            run_ids.append(run_id)
        print(f"[{i + 1}/{len(plan)}] {target:10} {sig_name:7} t={at_s:.2f}s -> "
              f"exit {record.get('exit_code')} {record.get('status')} "
              f"detected {record.get('detection_ms')} ms, "
              f"left {len(record.get('resources_left', []))}", flush=True)
    # The next run cleans what a killed supervisor left: afterwards nothing of any trial.
    clean = subprocess.run([os.path.join(a.bin, "supervisor"), "run", "--mode", "lockstep",
                            "--duration", "0.2", "--no-plots", "--out",
                            os.path.join(work, "clean")], capture_output=True)
    left_after = {r: resources_of(r) for r in run_ids if resources_of(r)}
    table = {}
    for r in records:
        key = f"{r['target']} {r['signal']}"
        row = table.setdefault(key, {"trials": 0, "outcomes": {}, "detection_ms": [],
                                     "left_before_next_run": 0})
        row["trials"] += 1
        outcome = f"exit {r.get('exit_code')} {r.get('status')}"
        row["outcomes"][outcome] = row["outcomes"].get(outcome, 0) + 1
        if r.get("detection_ms") is not None:
            row["detection_ms"].append(r["detection_ms"])
        row["left_before_next_run"] += 1 if r.get("resources_left") else 0
    print("\ntarget      signal   trials  outcomes                         detection p50 / p99 / max ms   left before next run")
    for key, row in sorted(table.items()):
        d = row["detection_ms"]
        det = (f"{statistics.median(d):.1f} / {percentile(d, 0.99):.1f} / {max(d):.1f}"
               if d else "-")
        outcomes = ", ".join(f"{n}x {o}" for o, n in sorted(row["outcomes"].items()))
        print(f"{key:19} {row['trials']:6}  {outcomes:32} {det:30} {row['left_before_next_run']}")
    print(f"\nafter the clean run (exit {clean.returncode}): files of the campaign's runs left: "
          f"{sum(len(v) for v in left_after.values())}")
    os.makedirs(os.path.dirname(a.json) or ".", exist_ok=True)
    with open(a.json, "w") as f:
        json.dump({"records": records, "table": table, "clean_exit": clean.returncode,
                   "left_after_clean_run": left_after}, f, indent=1)
    print(f"wrote {a.json}")
    subprocess.run(["rm", "-rf", work])
    return 0 if clean.returncode == 0 and not left_after else 1


if __name__ == "__main__":
    sys.exit(main())
