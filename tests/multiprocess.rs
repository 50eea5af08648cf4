//! End-to-end tests that start the real processes: plant, estimator and controller
//! over iceoryx2, launched by the supervisor.
//!
//! They form one serial group (a process-wide lock): two loops on two cores would
//! measure each other, not the code. Every run must leave no iceoryx2 file behind.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

use common::*;

const CONTROLLER: &str = env!("CARGO_BIN_EXE_controller");

/// Every process and the supervisor saw every frame, in order, and rejected none.
fn assert_clean_frames(s: &serde_json::Value) {
    let processes = &s["loop"]["processes"];
    let inputs = [
        ("plant", "command_input"),
        ("plant", "control_input"),
        ("estimator", "measurement_input"),
        ("controller", "estimate_input"),
    ];
    for (role, input) in inputs {
        let i = &processes[role][input];
        assert_eq!(i["rejected"], 0, "{role} {input}: {i}");
        assert_eq!(i["missing"], 0, "{role} {input}: {i}");
        assert_eq!(i["gaps"], 0, "{role} {input}: {i}");
    }
    for (topic, i) in s["loop"]["observed"].as_object().expect("observed") {
        assert_eq!(i["rejected"], 0, "supervisor {topic}: {i}");
        assert_eq!(i["missing"], 0, "supervisor {topic}: {i}");
    }
    for exit in s["loop"]["exits"].as_array().expect("exits") {
        assert_eq!(exit["code"], 0, "{exit}");
        assert_eq!(exit["killed_by_supervisor"], false, "{exit}");
    }
}

/// The loop's own code allocates nothing per cycle: what each process allocated
/// between go and end is iceoryx2's one block per sample it sent (frames and tap
/// batches; see bus/tests/hot_path_allocations.rs) plus a fixed start-up and shutdown
/// amount (measured: under 300), far less than one per cycle. A lockstep stage sends
/// one tap batch per 128 frames at most, a frame per cycle at least.
fn assert_no_per_cycle_allocations(s: &serde_json::Value, cycles: f64) {
    let p = &s["loop"]["processes"];
    let published = [
        ("plant", num(p, "/plant/cycles_completed")),
        ("estimator", num(p, "/estimator/estimates_published")),
        ("controller", num(p, "/controller/commands_published")),
    ];
    for (role, frames) in published {
        let allocations = num(p, &format!("/{role}/loop_allocations"));
        let samples = num(p, &format!("/{role}/samples_sent"));
        assert!(
            samples >= frames,
            "{role}: {samples} samples for {frames} frames"
        );
        let extra = allocations - samples;
        assert!(
            (0.0..cycles / 10.0).contains(&extra),
            "{role}: {allocations} allocations for {samples} samples sent over {cycles} cycles"
        );
    }
}

/// The supervisor accounted the loop's timing from the frames' stamps: every cycle
/// after the warm-up (10 ms: 10 cycles at 1 kHz) to the one before the last has its latencies (the
/// last has no next truth frame to say when its command arrived), and every frame a
/// stage computed carries its compute time (the plant's first measurement follows no
/// step in lockstep).
fn assert_timing_accounted(s: &serde_json::Value, cycles: f64, lockstep: bool) {
    // The counts below are of the frames the supervisor saw: all of them.
    for (topic, i) in s["loop"]["observed"].as_object().expect("observed") {
        assert_eq!(i["missing"], 0, "supervisor {topic}: {i}");
    }
    let t = &s["loop"]["timing"];
    let accounted = cycles - 11.0;
    for key in [
        "end_to_end",
        "plant_to_estimator",
        "estimator_to_controller",
    ] {
        assert_eq!(num(t, &format!("/{key}/count")), accounted, "{key}: {t}");
    }
    // In real time a command that came after the next tick has no arrival time: the
    // plant counts those ticks (over every cycle, so at least as many).
    let answered = num(t, "/controller_to_plant/count");
    let late = num(&s["loop"]["processes"]["plant"], "/commands_late");
    assert!(
        answered <= accounted && answered + late >= accounted,
        "{late} late: {t}"
    );
    if lockstep {
        assert_eq!(answered, accounted, "{t}");
    }
    let first_step = if lockstep { 1.0 } else { 0.0 };
    assert_eq!(num(t, "/compute/plant/count"), cycles - first_step, "{t}");
    assert_eq!(num(t, "/compute/estimator/count"), cycles, "{t}");
    assert_eq!(num(t, "/compute/controller/count"), cycles, "{t}");
    // Each cycle's end to end is its three stages end to end (a late command's, only
    // the first two): so its longest is at most the stages' longest together, and in
    // lockstep its shortest at least their shortest together (0.2%: the histograms'
    // buckets).
    let sum = |key: &str| {
        [
            "plant_to_estimator",
            "estimator_to_controller",
            "controller_to_plant",
        ]
        .iter()
        .map(|stage| num(t, &format!("/{stage}/{key}")))
        .sum::<f64>()
    };
    assert!(num(t, "/end_to_end/max_us") <= 1.002 * sum("max_us"), "{t}");
    if lockstep {
        assert!(num(t, "/end_to_end/min_us") >= 0.998 * sum("min_us"), "{t}");
        // Measurement to measurement: one cycle fewer than frames.
        assert_eq!(num(t, "/cycles/cycles"), cycles - 1.0, "{t}");
        assert!(t["tick_jitter"].is_null(), "{t}");
    } else {
        // Every tick after the first woke on the plant's clock.
        assert_eq!(num(t, "/tick_jitter/count"), cycles - 1.0, "{t}");
        assert!(t["cycles"].is_null(), "{t}");
    }
}

#[test]
fn lockstep_run_matches_the_in_process_simulation_byte_for_byte() {
    let _serial = serial();
    let scratch = Scratch::new("lockstep");
    let (sim, run) = (scratch.path("sim"), scratch.path("run"));
    let o = supervisor(&["sim", "--no-plots", "--out", sim.to_str().expect("utf8")]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let o = supervisor(&[
        "run",
        "--mode",
        "lockstep",
        "--no-plots",
        "--out",
        run.to_str().expect("utf8"),
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}{}",
        text(&o.stdout),
        text(&o.stderr)
    );
    let a = std::fs::read(sim.join("trajectory.csv")).expect("sim csv");
    let b = std::fs::read(run.join("trajectory.csv")).expect("run csv");
    assert_eq!(a.len(), b.len());
    assert!(a == b, "lockstep and in-process CSVs differ");
    let s = summary(&run);
    assert_eq!(s["status"], "completed");
    assert_eq!(s["mode"], "lockstep");
    assert_eq!(s["cycles"], 10_000);
    assert_eq!(s["verdict"]["kind"], "good");
    assert_eq!(
        s["verdict"]["says"],
        "good: completed in lockstep, no deadlines to meet"
    );
    assert_clean_frames(&s);
    assert_no_per_cycle_allocations(&s, 10_000.0);
    assert_timing_accounted(&s, 10_000.0, true);
    assert_no_resources_left(&s);
}

#[test]
fn realtime_run_of_the_default_preset_tracks_like_the_simulation() {
    let _serial = serial();
    let scratch = Scratch::new("realtime");
    let (sim, run) = (scratch.path("sim"), scratch.path("run"));
    let o = supervisor(&["sim", "--no-plots", "--out", sim.to_str().expect("utf8")]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    // Tracking is the point here: the deadline-miss failsafe is tested in faults.rs.
    let scenario = scenario_without_miss_failsafe(&scratch.0);
    let o = supervisor(&[
        "run",
        "--config",
        scenario.to_str().expect("utf8"),
        "--no-plots",
        "--out",
        run.to_str().expect("utf8"),
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}{}",
        text(&o.stdout),
        text(&o.stderr)
    );
    let (rt, reference) = (summary(&run), summary(&sim));
    assert_eq!(rt["status"], "completed");
    assert_eq!(rt["mode"], "realtime");
    assert_eq!(rt["cycles"], 10_000);
    // The verdict rests on the counts the report has, and says them.
    let c = &rt["loop"]["deadlines"]["counts"];
    let count = |k: &str| c[k].as_u64().expect("count");
    let stage: u64 = (0..3)
        .map(|i| c["stage_late"][i].as_u64().expect("count"))
        .sum();
    let (host, own) = (
        count("host_stall") + count("tick_late"),
        stage + count("lost"),
    );
    let (kind, says) = (&rt["verdict"]["kind"], rt["verdict"]["says"].as_str());
    match (host + own, host >= own) {
        (0, _) => assert_eq!(kind, "good"),
        (missed, mostly_host) => {
            let expected = if mostly_host {
                "degraded-by-host"
            } else {
                "loop-fault"
            };
            assert_eq!(kind, expected);
            let judged = count("cycles_checked");
            let of = format!("{missed} of {judged} judged cycles missed");
            assert!(says.is_some_and(|t| t.contains(&of)), "{says:?}");
        }
    }
    assert_eq!(reference["verdict"]["kind"], "good");
    // Real time adds jitter and the odd late command (`loop.timing`, `loop.deadlines`);
    // with the measured interval in the observer they cost the tracking little.
    for axis in 0..3 {
        let ratio = num(&rt, &format!("/tracking/rms_m/{axis}"))
            / num(&reference, &format!("/tracking/rms_m/{axis}"));
        assert!(
            ratio < 2.0,
            "axis {axis}: realtime RMS is {ratio} x the in-process one"
        );
    }
    assert_timing_accounted(&rt, 10_000.0, false);
    assert_no_resources_left(&rt);
}

#[test]
fn a_process_started_by_hand_takes_the_place_of_the_supervisors_own() {
    let _serial = serial();
    let scratch = Scratch::new("external");
    let (sim, run) = (scratch.path("sim"), scratch.path("run"));
    let o = supervisor(&[
        "sim",
        "--duration",
        "1",
        "--no-plots",
        "--out",
        sim.to_str().expect("utf8"),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let mut child = Command::new(SUPERVISOR)
        .args([
            "run",
            "--mode",
            "lockstep",
            "--duration",
            "1",
            "--no-plots",
            "--external",
            "controller",
            "--out",
        ])
        .arg(&run)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("supervisor starts");
    let stderr = child.stderr.take().expect("stderr");
    // The supervisor says how to start the missing process; do exactly that.
    let flags = external_command_flags(&mut BufReader::new(stderr).lines().map_while(Result::ok));
    let controller = Command::new(CONTROLLER)
        .args(&flags)
        .status()
        .expect("controller runs");
    assert!(controller.success());
    let status = child.wait().expect("supervisor exits");
    assert_eq!(status.code(), Some(0));
    let a = std::fs::read(sim.join("trajectory.csv")).expect("sim csv");
    let b = std::fs::read(run.join("trajectory.csv")).expect("run csv");
    assert!(a == b, "a hand-started controller changed the run");
    assert_no_resources_left(&summary(&run));
}

#[test]
fn missing_role_binaries_are_named_with_how_to_build_them() {
    let _serial = serial();
    let scratch = Scratch::new("nobin");
    let o = supervisor(&[
        "run",
        "--mode",
        "lockstep",
        "--bin-dir",
        scratch.path("empty").to_str().expect("utf8"),
        "--out",
        scratch.path("run").to_str().expect("utf8"),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = text(&o.stderr);
    assert!(
        err.contains("cannot start plant") && err.contains("cargo build --release"),
        "{err}"
    );
}

/// `supervisor bench`, short: each round's ring and lockstep loop run and are counted
/// cycle by cycle (the stall accounting sees every cycle between the first and the
/// last frame), the rounds alternate which runs first, and nothing is left behind.
#[test]
fn bench_measures_each_round_cycle_by_cycle_and_alternates_the_order() {
    let _serial = serial();
    let scratch = Scratch::new("bench");
    let json = scratch.path("bench.json");
    let o = supervisor(&[
        "bench",
        "--rounds",
        "2",
        "--ring-seconds",
        "0.2",
        "--lockstep-duration",
        "2",
        "--skip-realtime",
        "--skip-rates",
        "--skip-cyclictest",
        "--out",
        json.to_str().expect("utf8"),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let b: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("bench JSON")).expect("JSON");
    let rounds = b["rounds"].as_array().expect("rounds");
    assert_eq!(rounds.len(), 2);
    for (i, r) in rounds.iter().enumerate() {
        assert_eq!(r["ring_first"], i == 0, "round {}", i + 1);
        let ring = &r["ring"];
        assert_eq!(ring["resources_left"], 0, "{ring}");
        // A marks each measured publish: one cycle fewer than round trips.
        assert_eq!(
            num(ring, "/cycle_stalls/cycles"),
            num(ring, "/round_trips") - 1.0,
            "{ring}"
        );
        let lockstep = &r["lockstep"];
        assert_eq!(lockstep["end"], "completed", "{lockstep}");
        assert_eq!(lockstep["resources_left"], 0, "{lockstep}");
        assert_eq!(num(lockstep, "/cycles_completed"), 2000.0);
        // Each measurement the plant publishes marks a cycle: 2000 frames, 1999 cycles,
        // and the loop's rate is theirs over its own window, as the ring's is A's.
        assert_eq!(num(lockstep, "/cycle_stalls/cycles"), 1999.0, "{lockstep}");
        let own = 1999.0 / num(lockstep, "/cycle_stalls/window_s");
        let rate = num(lockstep, "/cycles_per_s");
        assert!((rate - own).abs() <= 1e-9 * own, "{rate} vs {own}");
        for s in [ring, lockstep] {
            let stalled = num(s, "/cycle_stalls/stalled_s");
            assert!(stalled >= 0.0 && stalled <= num(s, "/cycle_stalls/window_s"));
        }
        for key in ["lockstep_over_ring", "lockstep_over_ring_unstalled"] {
            let ratio = r[key].as_f64().unwrap_or(f64::NAN);
            assert!(ratio.is_finite() && ratio > 0.0, "{key}: {r}");
        }
    }
    assert!(
        b["comparison"]["goal_met"].is_boolean(),
        "{}",
        b["comparison"]
    );
}

#[test]
fn a_real_sweep_flies_each_cell_and_agrees_with_the_theory() {
    let _serial = serial();
    let scratch = Scratch::new("sweep-real");
    let out = scratch.path("sweep");
    let o = supervisor(&[
        "sweep",
        "--mode",
        "real",
        "--rates",
        "250,1000",
        "--discretizations",
        "discrete,euler",
        "--duration",
        "2",
        "--out",
        out.to_str().expect("utf8"),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let rows = sweep_rows(&out);
    assert_eq!(rows.len(), 4);
    for r in &rows {
        // Euler at 250 Hz (eps = 0.005) is unstable by the sampled loop's spectral
        // radius and diverges in flight; the other cells are stable and complete.
        let stable = r["theory"] == "stable";
        let unstable_cell = r["rate_hz"] == 250.0 && r["discretization"] == "euler";
        assert_eq!(stable, !unstable_cell, "{r}");
        let expected = if stable { "completed" } else { "diverged" };
        assert_eq!(r["outcome"], expected, "{r}");
        if stable {
            assert!(r["max_estimation_error"][0].as_f64().is_some(), "{r}");
        }
    }
    // The same grid replayed on the timing one of those runs recorded gives the same
    // outcome in every cell.
    let replayed = scratch.path("replayed");
    let o = supervisor(&[
        "sweep",
        "--mode",
        "replay",
        "--timing",
        out.join("cells/2").to_str().expect("utf8"),
        "--rates",
        "250,1000",
        "--discretizations",
        "discrete,euler",
        "--duration",
        "2",
        "--out",
        replayed.to_str().expect("utf8"),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    for (real, replay) in rows.iter().zip(sweep_rows(&replayed)) {
        assert_eq!(real["outcome"], replay["outcome"], "{real} vs {replay}");
    }
}

/// A fault-free realtime run, replayed in-process on its own folder, is reproduced
/// bit for bit: its sample times, and each command from the moment its plant applied
/// it (the plant's `command_effects.csv`), give the same `trajectory.csv`, byte for
/// byte. A run whose supervisor missed a measurement cannot be, and the replay says so.
#[test]
fn a_real_run_replayed_in_process_on_its_own_folder_is_reproduced_bit_for_bit() {
    let _serial = serial();
    let scratch = Scratch::new("replay-real");
    let real = scratch.path("real");
    let o = supervisor(&[
        "run",
        "--duration",
        "2",
        "--no-plots",
        "--out",
        real.to_str().expect("utf8"),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let replayed = scratch.path("replayed");
    let o = supervisor(&[
        "sim",
        "--duration",
        "2",
        "--no-plots",
        "--replay-timing",
        real.to_str().expect("utf8"),
        "--out",
        replayed.to_str().expect("utf8"),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let (a, b) = (summary(&real), summary(&replayed));
    assert_eq!(
        num(&a, "/loop/growth_rate/intervals"),
        num(&b, "/replayed_timing/growth_rate/intervals")
    );
    let timing = &b["replayed_timing"];
    if num(&a, "/loop/cycles_without_record") > 0.0 {
        // The host took the supervisor's core away long enough to lose a frame.
        assert_eq!(timing["bit_for_bit"], false, "{timing}");
        let why = timing["not_bit_for_bit"].as_str().unwrap_or_default();
        assert!(why.contains("not the recording's"), "{why}");
        return;
    }
    assert_eq!(timing["bit_for_bit"], true, "{timing}");
    assert!(text(&o.stdout).contains("bit for bit: the run's own sample times"));
    let csv = |dir: &std::path::Path| std::fs::read(dir.join("trajectory.csv")).expect("csv");
    let (run_rows, replay_rows) = (csv(&real), csv(&replayed));
    if run_rows != replay_rows {
        let first = String::from_utf8_lossy(&run_rows)
            .lines()
            .zip(String::from_utf8_lossy(&replay_rows).lines())
            .position(|(x, y)| x != y);
        panic!("trajectory.csv differs from the run's, first at line {first:?}");
    }
}

/// A realtime rate above the limit is refused with exit code 2, and the reason is a
/// measurement made there and then: the bare periodic ring at the asked rate.
#[test]
fn a_realtime_rate_above_the_limit_is_refused_with_the_ring_measured_at_that_rate() {
    let _serial = serial();
    let scratch = Scratch::new("refuse-rate");
    let o = supervisor(&[
        "run",
        "--rate",
        "20000",
        "--duration",
        "1",
        "--out",
        scratch.path("run").to_str().expect("utf8"),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    let err = text(&o.stderr);
    assert!(err.contains("`loop.rate_hz` = 20000"), "{err}");
    assert!(
        err.contains(
            "measured now on this machine, the bare ring of three processes ticking at 20000 Hz"
        ),
        "{err}"
    );
    assert!(err.contains("% of its "), "{err}");
    assert!(!scratch.path("run").join("summary.json").exists());
}
