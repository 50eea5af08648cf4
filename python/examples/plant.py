#!/usr/bin/env python3
"""A plant role written in Python from docs/bridge.md: the simulated vehicle of
docs/bridge.md section 6, in real time, over the run's iceoryx2.

    supervisor run --role-cmd plant='python3 python/examples/plant.py'

(with `python/` on PYTHONPATH and the `iceoryx2` package installed). It takes the flags
every loop process takes and writes the plant's report. Realtime runs only: a lockstep
run needs tap batches, which this example does not send. It has no noise model
(`plant.noise.std_m` must be 0) and applies none of the faults a plant applies itself
(delay, drop, corrupt: it refuses them; the supervisor's kill and freeze reach it).
"""

import argparse
import json
import math
import os
import sys
import time
import tomllib
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from quadloop import frames  # noqa: E402
from quadloop.bus import EVENT_RUN_CONTROL, Bus, BusError, RunControl, sleep_until  # noqa: E402


def parse_args():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run-id", required=True)
    p.add_argument("--scenario", required=True)
    p.add_argument("--mode", choices=["realtime", "lockstep"], required=True)
    p.add_argument("--core", type=int)
    p.add_argument("--rt-priority", type=int)
    p.add_argument("--report")
    p.add_argument("--fault", action="append", default=[])
    return p.parse_args()


class Vehicle:
    """The model of docs/bridge.md, section 6, with the true parameters."""

    def __init__(self, scenario):
        v, p = scenario["vehicle"], scenario["plant"]
        inertia = p["inertia_scale"]
        self.m = v["mass_kg"] * p["mass_scale"]
        self.l = v["arm_m"] * p["arm_scale"]
        self.ix, self.iy, self.iz = (v[k] * s for k, s in zip(["ix_kgm2", "iy_kgm2", "iz_kgm2"], inertia))
        self.g = v["gravity_mps2"]
        hold = p.get("yaw_hold", {})
        self.kp = hold.get("kp_nm_per_rad", 0.6)
        self.kd = hold.get("kd_nms_per_rad", 0.12)

    def hover_thrust(self):
        return self.m * self.g

    def yaw_torque(self, x):
        return -self.kp * x[8] - self.kd * x[11]

    def derivative(self, x, tau1, tau2, tau3):
        s_th, c_th = math.sin(x[6]), math.cos(x[6])
        s_ph, c_ph = math.sin(x[7]), math.cos(x[7])
        s_ps, c_ps = math.sin(x[8]), math.cos(x[8])
        thd, phd, psd = x[9], x[10], x[11]
        f = tau1 / self.m
        tau4 = self.yaw_torque(x)
        return [
            x[3],
            x[4],
            x[5],
            f * (c_ps * s_th * c_ph + s_ps * s_ph),
            f * (s_ps * s_th * c_ph - c_ps * s_ph),
            f * c_th * c_ph - self.g,
            thd,
            phd,
            psd,
            ((self.iz - self.ix) * phd * psd + self.l * tau2) / self.iy,
            ((self.iy - self.iz) * thd * psd + self.l * tau3) / self.ix,
            ((self.ix - self.iy) * phd * thd + tau4) / self.iz,
        ]


class Actuation:
    """What drives the vehicle: a command's thrust profile from its sample time, and
    its held torques (docs/bridge.md, Applying a command)."""

    def __init__(self, tau1, origin_s=0.0, tau1_dot=0.0, tau1_ddot=0.0, tau2=0.0, tau3=0.0, profile=True):
        self.tau1, self.tau1_dot, self.tau1_ddot = tau1, tau1_dot, tau1_ddot
        self.tau2, self.tau3, self.origin_s, self.profile = tau2, tau3, origin_s, profile

    def thrust(self, t_s):
        if not self.profile:
            return self.tau1
        dt = t_s - self.origin_s
        return self.tau1 + self.tau1_dot * dt + 0.5 * self.tau1_ddot * dt * dt


def integrate(vehicle, x, t0, t1, act, max_step):
    """RK4 from t0 to t1 (s) in equal steps no longer than `max_step`."""
    span = t1 - t0
    if span <= 0:
        return x
    n = max(1, math.ceil(span / max_step - 1e-9))
    h = span / n
    for i in range(n):
        t = t0 + i * h

        def d(tt, xx):
            return vehicle.derivative(xx, act.thrust(tt), act.tau2, act.tau3)

        k1 = d(t, x)
        k2 = d(t + h / 2, [a + h / 2 * b for a, b in zip(x, k1)])
        k3 = d(t + h / 2, [a + h / 2 * b for a, b in zip(x, k2)])
        k4 = d(t + h, [a + h * b for a, b in zip(x, k3)])
        x = [a + h / 6 * (b + 2 * c + 2 * e + f) for a, b, c, e, f in zip(x, k1, k2, k3, k4)]
    return x


def level_hold(vehicle, x, hold_s, step_s):
    """The failsafe: a PD attitude hold at 5 rad/s and tilt-compensated hover thrust
    for `hold_s` of simulated time, computed at once (docs/bridge.md, Failsafe)."""
    kp, kd = 25.0, 10.0
    t = 0.0
    while t < hold_s:
        tilt = max(math.cos(x[6]) * math.cos(x[7]), 0.5)
        act = Actuation(
            vehicle.hover_thrust() / tilt,
            tau2=vehicle.iy / vehicle.l * (-kp * x[6] - kd * x[9]),
            tau3=vehicle.ix / vehicle.l * (-kp * x[7] - kd * x[10]),
        )
        h = min(step_s, hold_s - t)
        x = integrate(vehicle, x, 0.0, h, act, h)
        t += h
    return {"held_s": hold_s, "final_attitude": [x[6], x[7]], "final_velocity": [x[3], x[4], x[5]]}


def apply_scheduling(core, priority):
    """The loop core and SCHED_FIFO, as the built-in processes ask; a refusal is a
    warning and a fallback (docs/bridge.md, section 7)."""
    fallbacks = []
    if core is not None:
        try:
            os.sched_setaffinity(0, {core})
        except OSError as e:
            fallbacks.append(f"core {core} refused ({e}); running on {sorted(os.sched_getaffinity(0))}")
    policy = "SCHED_OTHER"
    if priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            policy = f"SCHED_FIFO {priority}"
        except OSError as e:
            fallbacks.append(f"SCHED_FIFO {priority} refused ({e}); running SCHED_OTHER")
    for f in fallbacks:
        print(f"plant: warning: {f}", file=sys.stderr)
    return {
        "core_requested": core,
        "cores_allowed": sorted(os.sched_getaffinity(0)),
        "rt_priority_requested": priority,
        "policy": policy,
        "memory_locked": False,
        "fallbacks": fallbacks,
    }


def command_floats(c):
    return [c.tau1, c.tau1_dot, c.tau1_ddot, c.tau2, c.tau3, *c.snap_command, *c.attitude_estimate]


def run(args):
    if args.mode != "realtime":
        raise BusError("this example plant runs realtime only (a lockstep plant must also send tap batches)")
    # Every role is given every fault of the run; kill and freeze are the supervisor's to
    # apply, and the ones a plant would apply itself (delay, drop, corrupt) are not built.
    own = [f for f in args.fault if f.split(":")[1:2] == ["plant"] and f.split(":")[0] not in ("kill", "freeze")]
    if own:
        raise BusError(f"this example plant applies no faults of its own; refused: {', '.join(own)} (kill and freeze are accepted)")
    scenario = tomllib.loads(Path(args.scenario).read_text())
    if scenario["plant"]["noise"]["std_m"] != 0:
        raise BusError(f"plant.noise.std_m = {scenario['plant']['noise']['std_m']}: this example has no noise model; 0 is accepted")
    resolved = scenario["resolved"]
    period_ns, cycles = resolved["period_ns"], resolved["cycles"]
    max_step = period_ns / 1e9 / scenario["plant"]["substeps"]
    profile = scenario["plant"]["follow_thrust_profile"]
    vehicle = Vehicle(scenario)

    bus = Bus(args.run_id, "plant")
    measurement = bus.output("measurement", frames.MeasurementFrame)
    truth = bus.output("truth", frames.TruthFrame, notify=False)
    command_input = bus.input("command", frames.CommandFrame)
    control = RunControl(bus)
    scheduling = apply_scheduling(args.core, args.rt_priority)
    report = {
        "role": "plant",
        "mode": args.mode,
        "end": "completed",
        "samples_sent": 0,
        "loop_allocations": None,
        "faults_applied": [],
        "scheduling": scheduling,
        "cycles_planned": cycles,
        "cycles_completed": 0,
        "commands_late": 0,
        "failsafe": None,
    }
    commands = frames.FrameCounters()

    x = [*resolved["initial_position_m"], 0.0, 0.0, 0.0, 0.0, 0.0, scenario["plant"]["initial_yaw_rad"], 0.0, 0.0, 0.0]
    act = Actuation(vehicle.hover_thrust())
    applied_sequence, applied_snap = frames.NO_SEQUENCE, [0.0, 0.0, 0.0]
    arrivals = {}  # estimate_sequence -> CLOCK_MONOTONIC at arrival
    t_state = 0.0

    first = control.wait_for_run(command_input, timeout_s=60)
    start = time.monotonic_ns()
    end = "stopped" if first != frames.RUN_RUN else None

    def take_commands(now_ns):
        """Applies every command that has arrived, each from its arrival (the old one
        integrated up to then); True when one ended the run (infeasible)."""
        nonlocal x, act, t_state, applied_sequence, applied_snap
        while (c := command_input.receive()) is not None:
            if not commands.check(c, command_floats(c)):
                continue
            arrival_s = (now_ns - start) / 1e9
            x = integrate(vehicle, x, t_state, arrival_s, act, max_step)
            t_state = max(t_state, arrival_s)
            if c.status == frames.COMMAND_INFEASIBLE:
                return True
            act = Actuation(
                c.tau1, c.header.sample_time_ns / 1e9, c.tau1_dot, c.tau1_ddot, c.tau2, c.tau3, profile
            )
            applied_sequence, applied_snap = c.estimate_sequence, list(c.snap_command)
            arrivals[c.estimate_sequence] = now_ns
        return False

    for k in range(cycles if end is None else 0):
        due = start + k * period_ns
        sleep_until(due)
        woke = time.monotonic_ns()
        if take_commands(woke):
            end = "controller-infeasible"
            break
        t_now = (woke - start) / 1e9
        computing = time.monotonic_ns()
        x = integrate(vehicle, x, t_state, t_now, act, max_step)
        t_state = t_now
        flags = frames.FLAG_FINAL if k == cycles - 1 else 0
        previous = arrivals.pop(k - 1, 0) if k > 0 else 0
        for stale in [seq for seq in arrivals if seq < k]:
            del arrivals[stale]  # answers that came after their tick: counted late already
        if k > 0 and previous == 0:
            flags |= frames.FLAG_COMMAND_LATE
            report["commands_late"] += 1
        sample_ns = woke - start if k > 0 else 0
        compute_ns = time.monotonic_ns() - computing
        m = frames.MeasurementFrame(
            header=frames.header(frames.KIND_MEASUREMENT, k, sample_ns, flags, compute_ns),
            position=frames.F64x3(*x[0:3]),
            valid=frames.VALID_POSITION,
            applied_command_sequence=applied_sequence,
            applied_snap_command=frames.F64x3(*applied_snap),
        )
        tr = frames.TruthFrame(
            header=frames.header(frames.KIND_TRUTH, k, sample_ns, flags, compute_ns),
            tau4=vehicle.yaw_torque(x),
            tick_lateness_ns=woke - due if k > 0 else 0,
            previous_command_received_ns=previous,
        )
        tr.state[:] = x
        # The measurement first: the estimator waits for it; the truth only for the record.
        measurement.publish(m)
        truth.publish(tr)
        report["cycles_completed"] = k + 1

        # Until the answer to k arrives or the next tick is due.
        next_due = start + (k + 1) * period_ns
        infeasible = False
        while k not in arrivals and not infeasible and time.monotonic_ns() < next_due:
            events = command_input.wait_until(next_due)
            infeasible = take_commands(time.monotonic_ns())
            if EVENT_RUN_CONTROL in events and control.poll() in (frames.RUN_STOP, frames.RUN_FAILSAFE):
                break
        if infeasible:
            end = "controller-infeasible"
            break
        control.poll()
        if control.last in (frames.RUN_STOP, frames.RUN_FAILSAFE):
            end = "failsafe" if control.last == frames.RUN_FAILSAFE else "stopped"
            break
        if not control.supervisor_alive():
            end = "supervisor-gone"
            break

    if end in ("failsafe", "supervisor-gone"):
        report["failsafe"] = level_hold(vehicle, x, 0.5, max_step)
    report["end"] = end or "completed"
    report["samples_sent"] = measurement.sent + truth.sent
    report["control_input"] = control.counters.report()
    report["command_input"] = commands.report()
    if args.report:
        Path(args.report).write_text(json.dumps(report, indent=2) + "\n")
    del command_input, measurement, truth, control, bus
    return 0


def main():
    args = parse_args()
    try:
        return run(args)
    except (BusError, OSError, KeyError, ValueError) as e:
        print(f"plant: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
