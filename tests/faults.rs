//! The supervisor's job under faults, with the real processes: injected delays are the
//! misses it counts, dropped and corrupt frames are counted and never used, a killed
//! or frozen process ends the run in failsafe with a full report, and a signal to the
//! supervisor still writes everything. Timing enters only through fault injection:
//! no assertion is on an absolute time measured on this shared machine, except the
//! generous bound on how fast a death is acted on.

mod common;

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use common::*;

/// A realtime run of `paper` in which only silence and deaths trigger the failsafe (see
/// `scenario_without_miss_failsafe`).
fn run_realtime(out: &Path, duration: &str, faults: &[&str]) -> (Option<i32>, serde_json::Value) {
    run_realtime_with(out, duration, faults, "")
}

/// [`run_realtime`] with `extra` appended to the scenario file.
fn run_realtime_with(
    out: &Path,
    duration: &str,
    faults: &[&str],
    extra: &str,
) -> (Option<i32>, serde_json::Value) {
    let parent = out.parent().expect("scratch dir");
    let scenario = scenario_without_miss_failsafe(parent);
    let text = std::fs::read_to_string(&scenario).expect("read scenario") + extra;
    std::fs::write(&scenario, text).expect("write scenario");
    let mut args = vec![
        "run",
        "--config",
        scenario.to_str().expect("utf8"),
        "--no-plots",
        "--duration",
        duration,
        "--out",
        out.to_str().expect("utf8"),
    ];
    for f in faults {
        args.extend(["--fault", f]);
    }
    let o = supervisor(&args);
    (o.status.code(), summary(out))
}

fn misses(s: &serde_json::Value) -> Vec<(u64, String, Option<String>)> {
    s["loop"]["deadlines"]["misses"]
        .as_array()
        .expect("misses")
        .iter()
        .map(|m| {
            (
                m["cycle"].as_u64().expect("cycle"),
                m["class"].as_str().expect("class").to_owned(),
                m["stage"].as_str().map(str::to_owned),
            )
        })
        .collect()
}

#[test]
fn an_injected_delay_produces_exactly_its_misses_on_the_right_stage() {
    let _serial = serial();
    let scratch = Scratch::new("delay");
    let (code, s) = run_realtime(&scratch.path("run"), "3", &["delay:estimator:3:every=100"]);
    assert_eq!(code, Some(0), "{s}");
    let misses = misses(&s);
    // Each injected cycle is a miss blamed on the estimator's stage (or, if the host
    // stalled right then, a host stall): 3 ms at 1 kHz also makes the next two cycles
    // late on that stage. Misses elsewhere are the shared machine's own: allowed, but
    // in this same run their rate must stay far below the delayed cycles' rate.
    for injected in (100..3000).step_by(100) {
        let found = misses.iter().find(|(c, _, _)| *c == injected);
        match found {
            Some((_, class, stage)) if class == "stage-late" => {
                assert_eq!(
                    stage.as_deref(),
                    Some("plant-to-estimator"),
                    "cycle {injected}"
                )
            }
            Some((_, class, _)) if class == "host-stall" => {}
            other => panic!(
                "the delay at cycle {injected} was not counted as the estimator's: {other:?}"
            ),
        }
    }
    let delayed = |c: u64| c >= 100 && c % 100 <= 2;
    let on_delayed = misses.iter().filter(|(c, _, _)| delayed(*c)).count();
    let elsewhere = misses.len() - on_delayed;
    let judged = num(&s, "/loop/deadlines/counts/cycles_checked");
    let delayed_cycles = 29.0 * 3.0;
    let (rate_delayed, rate_elsewhere) = (
        on_delayed as f64 / delayed_cycles,
        elsewhere as f64 / (judged - delayed_cycles),
    );
    eprintln!("miss rate on delayed cycles {rate_delayed:.3}, elsewhere {rate_elsewhere:.4} ({elsewhere} misses)");
    assert!(
        rate_delayed > 0.9,
        "only {on_delayed} of the {delayed_cycles} delayed cycles missed"
    );
    assert!(
        rate_delayed > 3.0 * rate_elsewhere,
        "delayed {rate_delayed} vs background {rate_elsewhere}"
    );
    let estimator_applied = &s["loop"]["processes"]["estimator"]["faults_applied"][0][1];
    assert_eq!(estimator_applied, 29, "{s}");
    assert_no_resources_left(&s);
}

#[test]
fn dropped_frames_are_counted_by_every_consumer() {
    let _serial = serial();
    let scratch = Scratch::new("drop");
    // This fault comes from the configuration file's [faults] section, not --fault.
    let (code, s) = run_realtime_with(
        &scratch.path("run"),
        "3",
        &[],
        "\n[faults]\ninject = [\"drop:controller:every=250\"]\n",
    );
    assert_eq!(code, Some(0), "{s}");
    let dropped = 11; // cycles 250, 500, ..., 2750
    let l = &s["loop"];
    assert_eq!(
        l["faults"],
        serde_json::json!(["drop:controller:every=250"])
    );
    assert_eq!(
        l["processes"]["controller"]["faults_applied"][0][1],
        dropped
    );
    assert_eq!(l["processes"]["plant"]["command_input"]["missing"], dropped);
    assert_eq!(l["observed"]["command"]["missing"], dropped);
    assert_eq!(l["cycles_without_record"], dropped);
    assert_eq!(s["cycles"], 3000 - dropped);
    assert_no_resources_left(&s);
}

#[test]
fn corrupt_frames_are_rejected_counted_and_never_used() {
    let _serial = serial();
    let scratch = Scratch::new("corrupt");
    let (sim, run) = (scratch.path("sim"), scratch.path("run"));
    let o = supervisor(&[
        "sim",
        "--duration",
        "1",
        "--no-plots",
        "--out",
        sim.to_str().expect("utf8"),
    ]);
    assert_eq!(o.status.code(), Some(0));
    let o = supervisor(&[
        "run",
        "--mode",
        "lockstep",
        "--duration",
        "1",
        "--no-plots",
        "--out",
        run.to_str().expect("utf8"),
        "--fault",
        "corrupt:controller:nan:at=500",
        "--fault",
        "corrupt:estimator:version:at=600",
        "--fault",
        "corrupt:plant:sequence:at=700",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let s = summary(&run);
    let p = &s["loop"]["processes"];
    assert_eq!(
        p["plant"]["command_input"]["rejected_by_reason"]["non_finite"],
        1
    );
    assert_eq!(
        p["controller"]["estimate_input"]["rejected_by_reason"]["bad_version"],
        1
    );
    assert_eq!(
        p["estimator"]["measurement_input"]["rejected_by_reason"]["stale_sequence"],
        1
    );
    // Never used: the run is bit for bit the clean one.
    let a = std::fs::read(sim.join("trajectory.csv")).expect("csv");
    let b = std::fs::read(run.join("trajectory.csv")).expect("csv");
    assert!(a == b, "a corrupt frame changed the run");
    assert_no_resources_left(&s);
}

/// A time in [0.3, 1.3) s, different each run, printed so a failure can be replayed.
fn random_time(salt: u64) -> f64 {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos() as u64);
    let mut x = nanos ^ (salt.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    x ^= x >> 33;
    x = x.wrapping_mul(0xff51_afd7_ed55_8ccd);
    x ^= x >> 33;
    0.3 + (x % 1000) as f64 / 1000.0
}

#[test]
fn kill_9_of_each_process_ends_in_failsafe_with_a_full_report() {
    let _serial = serial();
    for (i, role) in ["plant", "estimator", "controller"].into_iter().enumerate() {
        let scratch = Scratch::new(&format!("kill-{role}"));
        let out = scratch.path("run");
        let at = random_time(i as u64);
        eprintln!("killing {role} at t = {at:.3} s");
        let fault = format!("kill:{role}:t={at:.3}");
        let (code, s) = run_realtime(&out, "3", &[&fault]);
        assert_eq!(code, Some(4), "{role}: {s}");
        assert_eq!(s["status"], "failsafe");
        let reason = s["reason"].as_str().expect("reason");
        assert!(
            reason.contains(role) && reason.contains("signal 9"),
            "{reason}"
        );
        let death = &s["loop"]["deaths"][0];
        assert_eq!(death["exit"]["role"], role);
        assert_eq!(death["exit"]["signal"], 9);
        // Stated bound: the supervisor acts on its next 1 ms tick after waitpid reports
        // the death (measured 2-3 ms); 1 s is far beyond any host stall seen here.
        let after_ms = num(death, "/detected_after_ms");
        assert!(
            (0.0..1000.0).contains(&after_ms),
            "{role}: acted {after_ms} ms after the kill"
        );
        assert!(num(&s, "/t_s") < at + 1.0);
        // The full report: every file, the survivors' reports, the plant's failsafe.
        for file in [
            "summary.json",
            "trajectory.csv",
            "latency_end_to_end.hgrm",
            "scenario.toml",
        ] {
            assert!(out.join(file).exists(), "{role}: {file} missing");
        }
        if role != "plant" {
            // The vehicle levelled itself: on the supervisor's failsafe, or on losing its
            // controller (whichever reached it first).
            let plant = &s["loop"]["processes"]["plant"];
            assert!(
                plant["end"] == "failsafe" || plant["end"] == "controller-gone",
                "{role}: {plant}"
            );
            assert_levelled(plant);
        }
        assert_no_resources_left(&s);
    }
}

#[test]
fn a_frozen_estimator_is_caught_by_the_deadline() {
    let _serial = serial();
    let scratch = Scratch::new("freeze");
    let (code, s) = run_realtime(&scratch.path("run"), "3", &["freeze:estimator:t=1"]);
    assert_eq!(code, Some(4), "{s}");
    // The miss failsafe is off in this scenario: silence, which names the frozen stage,
    // is what ends the run, and iceoryx2's own deadline on the command service (the end
    // of the chain the frozen estimator stopped) is what reported it.
    let reason = s["reason"].as_str().expect("reason");
    assert!(reason.contains("estimator silent"), "{reason}");
    assert!(num(&s, "/t_s") >= 1.0);
    let missed = &s["loop"]["silence_watch"]["missed_deadlines"];
    assert!(
        missed["command"].as_u64().expect("command") >= 1,
        "{missed}"
    );
    // The frozen process was resumed so that it could stop in order.
    for exit in s["loop"]["exits"].as_array().expect("exits") {
        assert_eq!(exit["code"], 0, "{exit}");
    }
    assert_no_resources_left(&s);
}

/// A realtime run of `paper` at `rate` Hz whose failsafe is due after `stale_ms` without
/// a fresh, on-time command, with `fault` injected.
fn run_with_stale_limit(
    out: &Path,
    rate: &str,
    stale_ms: &str,
    fault: &str,
) -> (Option<i32>, serde_json::Value) {
    let o = supervisor(&["config", "show", "paper"]);
    let toml = text(&o.stdout).replace(
        "failsafe_stale_ms = 50.0",
        &format!("failsafe_stale_ms = {stale_ms}"),
    );
    assert!(toml.contains(&format!("failsafe_stale_ms = {stale_ms}")));
    let scenario = out.with_extension("toml");
    std::fs::write(&scenario, toml).expect("write scenario");
    let o = supervisor(&[
        "run",
        "--config",
        scenario.to_str().expect("utf8"),
        "--rate",
        rate,
        "--no-plots",
        "--duration",
        "3",
        "--fault",
        fault,
        "--out",
        out.to_str().expect("utf8"),
    ]);
    (o.status.code(), summary(out))
}

#[test]
fn the_failsafe_waits_the_same_time_at_two_rates_not_the_same_cycles() {
    let _serial = serial();
    let scratch = Scratch::new("stale");
    // The estimator late by 1.5 periods on every cycle: every cycle misses, the same
    // 30 ms without a fresh command at 1 kHz and at 5 kHz.
    let mut misses_in_a_row = Vec::new();
    for (rate, delay_ms) in [("1000", "1.5"), ("5000", "0.3")] {
        let out = scratch.path(&format!("run-{rate}"));
        let fault = format!("delay:estimator:{delay_ms}:every=1");
        let (code, s) = run_with_stale_limit(&out, rate, "30", &fault);
        assert_eq!(code, Some(4), "{rate} Hz: {s}");
        assert_eq!(s["status"], "failsafe");
        let reason = s["reason"].as_str().expect("reason");
        // "no fresh command for X ms (N deadline misses in a row)"
        let words: Vec<&str> = reason.split([' ', '(']).collect();
        let stale_ms: f64 = words[4].parse().expect(reason);
        let misses: f64 = words[7].parse().expect(reason);
        assert!(reason.starts_with("no fresh command for"), "{reason}");
        assert!(stale_ms >= 30.0, "{rate} Hz: {reason}");
        let longest_us = num(&s, "/loop/deadlines/counts/longest_stale_us");
        assert!(longest_us >= 30_000.0, "{rate} Hz: {longest_us}");
        // Every counted miss is the estimator's, as injected: blamed on its stage, or
        // lost, when the estimator's backlog kept a cycle's estimate from coming
        // before its cycle was judged.
        let c = &s["loop"]["deadlines"]["counts"];
        let estimator_or_lost = num(c, "/stage_late/0") + num(c, "/lost");
        assert!(estimator_or_lost >= misses, "{rate} Hz: {reason}: {c}");
        assert_eq!(
            [&c["stage_late"][1], &c["stage_late"][2]],
            [0, 0],
            "{rate} Hz: {c}"
        );
        misses_in_a_row.push(misses);
        assert_no_resources_left(&s);
    }
    // The same time holds about five times the cycles at five times the rate (a count
    // of cycles would give one); more where the host's stalls, excused, fell inside the
    // run of misses, which at 5 kHz cover more cycles.
    let ratio = misses_in_a_row[1] / misses_in_a_row[0];
    assert!(
        ratio >= 2.5,
        "misses before the failsafe at 5 kHz / at 1 kHz = {ratio} ({misses_in_a_row:?})"
    );
}

#[test]
fn sigint_to_the_supervisor_stops_everything_and_writes_the_report() {
    let _serial = serial();
    let scratch = Scratch::new("sigint");
    let out = scratch.path("run");
    let scenario = scenario_without_miss_failsafe(&scratch.0);
    let mut child = Command::new(SUPERVISOR)
        .args(["run", "--no-plots", "--config"])
        .arg(&scenario)
        .arg("--out")
        .arg(&out)
        .spawn()
        .expect("supervisor starts");
    std::thread::sleep(Duration::from_millis(1500));
    // SAFETY: signalling our own child.
    unsafe { libc_kill(child.id() as i32, 2) };
    let status = child.wait().expect("exits");
    assert_eq!(status.code(), Some(5));
    let s = summary(&out);
    assert_eq!(s["status"], "interrupted");
    assert!(num(&s, "/cycles") > 0.0);
    assert!(out.join("trajectory.csv").exists() && out.join("plant.json").exists());
    for exit in s["loop"]["exits"].as_array().expect("exits") {
        assert_eq!(exit["code"], 0, "{exit}");
    }
    assert_no_resources_left(&s);
}

extern "C" {
    #[link_name = "kill"]
    fn libc_kill(pid: i32, signal: i32) -> i32;
}

/// A lockstep run of `paper` with `faults`, `duration` s long, into `out`: its exit
/// code and summary.
fn run_lockstep(out: &Path, duration: &str, faults: &[&str]) -> (Option<i32>, serde_json::Value) {
    let mut args = vec![
        "run",
        "--mode",
        "lockstep",
        "--no-plots",
        "--duration",
        duration,
        "--out",
        out.to_str().expect("utf8"),
    ];
    for f in faults {
        args.extend(["--fault", f]);
    }
    let o = supervisor(&args);
    (o.status.code(), summary(out))
}

/// A kick's error dies out at the rate the observer's error maps predict: in lockstep
/// (a constant period) for the discrete observer and forward Euler, each at its own
/// rate (-600 and -916 /s at eps = 0.005, 1 kHz), and on the real loop within 10% of
/// the maps over the intervals it really had. The kick moves the vehicle too (the
/// controller acts on the kicked estimate), so every run's error levels off some
/// decades down, where the fit stops.
#[test]
fn a_kicked_estimate_dies_out_at_the_rate_its_error_maps_predict() {
    let _serial = serial();
    let scratch = Scratch::new("kick");
    let euler = scratch.path("euler.toml");
    let shown = supervisor(&["config", "show", "paper"]);
    let toml = text(&shown.stdout).replace(
        "discretization = \"discrete\"",
        "discretization = \"euler\"",
    );
    assert!(toml.contains("discretization = \"euler\""));
    std::fs::write(&euler, toml).expect("write scenario");
    let kick = "kick:estimator:t=1.5:m=0.0001";
    // Euler's own truncation error of the true motion is its floor, a decade and a
    // half below the kick at 1 kHz: it is fitted over fewer decades.
    let euler_rate = (1.0f64 - 0.6).ln() / 1e-3;
    for (name, mode, config, theory, tolerance, decades) in [
        ("discrete", "lockstep", None, -600.0, 0.02, 3.0),
        ("euler", "lockstep", Some(&euler), euler_rate, 0.02, 1.0),
        ("realtime", "realtime", None, -600.0, 0.10, 3.0),
    ] {
        let out = scratch.path(name);
        let mut args = vec!["run", "--mode", mode, "--no-plots", "--duration", "2"];
        if let Some(c) = config {
            args.extend(["--config", c.to_str().expect("utf8")]);
        }
        args.extend(["--fault", kick, "--out", out.to_str().expect("utf8")]);
        let o = supervisor(&args);
        let s = summary(&out);
        assert_eq!(o.status.code(), Some(0), "{name}: {s}");
        let k = &s["kick"];
        eprintln!("{name}: {k}");
        assert_eq!(num(k, "/cycle"), 1500.0, "{name}");
        let measured = num(k, "/measured_per_s");
        let predicted = num(k, "/predicted_same_intervals_per_s");
        assert!(
            (measured / predicted - 1.0).abs() <= tolerance,
            "{name}: measured {measured} /s against {predicted} /s"
        );
        // Over that many decades at least, from the kick on.
        let (from, to) = (num(k, "/fit/from"), num(k, "/fit/to"));
        assert!((from / to).log10() > decades, "{name}: {from} to {to}");
        if mode == "lockstep" {
            // A constant period: the maps' rate is the mode's own.
            assert!(
                (predicted / theory - 1.0).abs() <= 1e-3,
                "{name}: {predicted} against {theory}"
            );
            assert!(
                (num(k, "/predicted_constant_period_per_s") / theory - 1.0).abs() <= 1e-3,
                "{name}"
            );
        }
        let csv = std::fs::read_to_string(out.join("kick_response.csv")).expect("csv");
        assert!(csv.starts_with("t_since_kick_s,error_measured,error_predicted\n"));
        assert_no_resources_left(&s);
    }
}

#[test]
fn lockstep_kills_and_freezes_fire_in_simulated_time() {
    let _serial = serial();
    let scratch = Scratch::new("lockstep-kill");
    // A 3 s lockstep run takes a fraction of a second here: by the wall clock a fault
    // at t = 1 s would never come. In simulated time it comes at cycle 1000, where the
    // role raises it on itself, however fast the loop runs; the summary's time is that
    // cycle's.
    for (role, fault, ends) in [
        (
            "controller",
            "kill:controller:t=1",
            "controller died (signal 9)",
        ),
        ("estimator", "freeze:estimator:t=1", "estimator silent"),
    ] {
        let out = scratch.path(role);
        let (code, s) = run_lockstep(&out, "3", &[fault]);
        assert_eq!(code, Some(4), "{fault}: {s}");
        let reason = s["reason"].as_str().expect("reason");
        assert!(reason.contains(ends), "{fault}: {reason}");
        let injected = num(&s, "/loop/kills_and_freezes/0/at_s");
        let t_s = num(&s, "/t_s");
        eprintln!("{fault}: applied at t = {injected} s, the run ended at t = {t_s} s");
        // At its cycle exactly, every run.
        assert_eq!(injected, 1.0, "{fault}: applied at {injected}");
        assert!((injected..2.0).contains(&t_s), "{fault}: ended at {t_s}");
        // The summary's time is the loop's, not the wall clock's: no earlier than the
        // cycles it recorded.
        let recorded_s = num(&s, "/cycles") / 1000.0;
        assert!(
            t_s + 0.001 >= recorded_s,
            "{fault}: t_s {t_s}, recorded {recorded_s} s"
        );
        assert_no_resources_left(&s);
    }
}

#[test]
fn a_lockstep_drop_is_recovered_alike_every_run_and_a_hang_is_blamed_on_its_stage() {
    let _serial = serial();
    let scratch = Scratch::new("lockstep-drop");
    // The plant waits 1 s for a command that will not come (its measurement, or the
    // command, was dropped), then holds the last one and goes on: the run completes,
    // the same way every time, and the dropped measurements are counted.
    let mut records = Vec::new();
    for i in 0..2 {
        let out = scratch.path(&format!("plant-{i}"));
        let (code, s) = run_lockstep(&out, "1", &["drop:plant:every=250"]);
        assert_eq!(code, Some(0), "run {i}: {s}");
        assert_eq!(s["status"], "completed");
        assert_eq!(s["cycles"], 997, "{s}"); // 1000 less 250, 500, 750
        assert_eq!(s["unmeasured"]["cycles"], 3, "{s}");
        assert_eq!(s["unmeasured"]["dropped_by_fault"], 3, "{s}");
        let says = s["verdict"]["says"].as_str().expect("says");
        assert!(says.contains("3 cycles without a measurement"), "{says}");
        records.push(std::fs::read(out.join("trajectory.csv")).expect("csv"));
        assert_no_resources_left(&s);
    }
    assert!(records[0] == records[1], "two identical runs differ");
    // A dropped command is not the plant's: the run goes on just the same.
    let (code, s) = run_lockstep(
        &scratch.path("controller"),
        "1",
        &["drop:controller:every=250"],
    );
    assert_eq!(code, Some(0), "{s}");
    assert_eq!(s["loop"]["cycles_without_record"], 3, "{s}");
    // A stage that hangs stops the whole chain; the one the chain waits on is blamed.
    for role in ["controller", "plant"] {
        let fault = format!("freeze:{role}:t=0.5");
        // The role freezes itself at cycle 500, however fast the loop runs: a 1 s run
        // (a few tens of ms here) cannot end first.
        let (code, s) = run_lockstep(&scratch.path(&format!("freeze-{role}")), "1", &[&fault]);
        assert_eq!(code, Some(4), "{fault}: {s}");
        let reason = s["reason"].as_str().expect("reason");
        assert!(
            reason.starts_with(&format!("{role} silent")),
            "{fault}: {reason}"
        );
        assert_eq!(num(&s, "/loop/kills_and_freezes/0/at_s"), 0.5, "{s}");
        assert_no_resources_left(&s);
    }
}

#[test]
fn realtime_measurements_dropped_are_counted_apart_from_misses() {
    let _serial = serial();
    let scratch = Scratch::new("drop-plant");
    let out = scratch.path("run");
    let parent = out.parent().expect("scratch dir");
    let scenario = scenario_without_miss_failsafe(parent);
    let o = supervisor(&[
        "run",
        "--config",
        scenario.to_str().expect("utf8"),
        "--no-plots",
        "--duration",
        "4",
        "--out",
        out.to_str().expect("utf8"),
        "--fault",
        "drop:plant:every=250",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let s = summary(&out);
    let dropped = 15; // cycles 250, 500, ..., 3750
    let l = &s["loop"];
    // What the plant did, what the loop and the supervisor saw, and the summary agree.
    assert_eq!(l["processes"]["plant"]["faults_applied"][0][1], dropped);
    assert_eq!(
        s["unmeasured"],
        serde_json::json!({"cycles": dropped, "dropped_by_fault": dropped, "missing_for_supervisor": dropped}),
        "{s}"
    );
    assert_eq!(l["cycles_without_record"], dropped);
    assert_eq!(
        num(&s, "/cycles") + dropped as f64,
        num(&s, "/cycles_planned")
    );
    // Not misses: every cycle is either judged, unmeasured, in the warm-up (10 ms) or
    // the last (whose command's arrival no frame reports).
    let checked = num(&s, "/loop/deadlines/counts/cycles_checked");
    assert_eq!(checked + dropped as f64 + 10.0 + 1.0, 4000.0, "{s}");
    // Where a user looks: the verdict, in summary.json and on the console.
    let says = s["verdict"]["says"].as_str().expect("says");
    let phrase = "15 cycles without a measurement (not judged: nothing to answer, each dropped by an injected fault)";
    assert!(says.contains(phrase), "{says}");
    assert!(text(&o.stdout).contains(phrase), "{}", text(&o.stdout));
    assert_no_resources_left(&s);
}
