//! `supervisor bench`'s stage at rate and cyclictest, and the periodic ring's probe:
//! every cycle accounted, each ratio the quotient of the two numbers it gives, the
//! cyclictest section there or the reason it is not. No absolute time is asserted:
//! the host is a noisy shared VM.

mod common;

use std::path::Path;

use common::{num, serial, text, Scratch, RING_NODE, SUPERVISOR};
use serde_json::Value;

/// `supervisor bench` with `args`, the environment's PATH replaced by `path` where
/// given (the executable is named by its absolute path, and finds the loop's beside
/// it); its exit code, stdout and JSON report.
fn bench(scratch: &Scratch, args: &[&str], path: Option<&Path>) -> (Option<i32>, String, Value) {
    let json = scratch.path("bench.json");
    let mut cmd = std::process::Command::new(SUPERVISOR);
    cmd.arg("bench").args(args).arg("--out").arg(&json);
    if let Some(path) = path {
        cmd.env("PATH", path);
    }
    let o = cmd.output().expect("supervisor runs");
    let report = std::fs::read_to_string(&json)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_else(|| panic!("no JSON report; stderr: {}", text(&o.stderr)));
    (o.status.code(), text(&o.stdout), report)
}

/// A bench with as little of the goal's rounds as it takes.
const SHORT_ROUNDS: [&str; 6] = [
    "--rounds",
    "1",
    "--ring-seconds",
    "0.2",
    "--lockstep-duration",
    "1",
];

/// Every judged cycle is on time or one miss of one class.
fn assert_misses_add_up(misses: &Value) {
    let n = |k: &str| num(misses, &format!("/{k}"));
    let stage_late: f64 = (0..3)
        .map(|i| num(misses, &format!("/stage_late/{i}")))
        .sum();
    assert_eq!(
        n("cycles_checked"),
        n("on_time") + stage_late + n("host_stall") + n("tick_late") + n("lost"),
        "{misses}"
    );
}

/// `r` holds the loop's and the ring's numbers and the first over the second.
fn assert_ratio(r: &Value, loop_value: Option<f64>, ring: Option<f64>) {
    assert_eq!(r["loop"].as_f64(), loop_value, "{r}");
    assert_eq!(r["ring"].as_f64(), ring, "{r}");
    let expected = loop_value
        .zip(ring)
        .filter(|(_, g)| *g > 0.0)
        .map(|(l, g)| l / g);
    assert_eq!(r["loop_over_ring"].as_f64(), expected, "{r}");
}

/// The share of `misses`'s judged cycles in `classes`.
fn share(misses: &Value, classes: &[&str]) -> Option<f64> {
    let checked = num(misses, "/cycles_checked");
    let count: f64 = classes
        .iter()
        .map(|c| match *c {
            "stage_late" => (0..3)
                .map(|i| num(misses, &format!("/stage_late/{i}")))
                .sum(),
            c => num(misses, &format!("/{c}")),
        })
        .sum();
    (checked > 0.0).then(|| count / checked)
}

const ALL_CLASSES: [&str; 4] = ["stage_late", "lost", "tick_late", "host_stall"];

/// The miss shares and percentile ratios of one rate, from its two phases' numbers.
fn assert_comparison_of_the_numbers_given(rate: &Value) {
    let (ring, realtime, c) = (&rate["ring"], &rate["loop"], &rate["loop_over_ring"]);
    let (ring_misses, loop_misses) = (&ring["periodic"]["misses"], &realtime["misses"]);
    for (class, counted) in [
        ("all", &ALL_CLASSES[..]),
        ("late_answer", &["stage_late", "lost"][..]),
        ("tick_late", &["tick_late"][..]),
        ("host_stall", &["host_stall"][..]),
    ] {
        assert_ratio(
            &c["misses"][class],
            share(loop_misses, counted),
            share(ring_misses, counted),
        );
    }
    let pairs = [
        ("latency_us", &realtime["loop_latency_us"], &ring["rtt_us"]),
        (
            "tick_jitter_us",
            &realtime["tick_jitter_us"],
            &ring["periodic"]["tick_jitter_us"],
        ),
    ];
    for (key, of_loop, of_ring) in pairs {
        for (p, field) in [("p50", "p50_us"), ("p99", "p99_us"), ("max", "max_us")] {
            assert_ratio(&c[key][p], of_loop[field].as_f64(), of_ring[field].as_f64());
        }
    }
}

/// The ring on a clock: its ticks, its judged cycles (all but the loop's 10 ms warm-up
/// and the last), and nothing left behind.
fn assert_ring_on_a_clock(ring: &Value, rate_hz: f64, seconds: f64) {
    assert_eq!(ring["resources_left"], 0, "{ring}");
    let p = &ring["periodic"];
    assert_eq!(num(p, "/rate_hz"), rate_hz);
    let ticks = (rate_hz * seconds).round();
    assert_eq!(num(p, "/ticks"), ticks, "{p}");
    // The cycles sampled in the first 10 ms, by whole periods.
    let period_ns = (1e9 / rate_hz).round() as u64;
    let warmup = 10_000_000u64.div_ceil(period_ns) as f64;
    assert_eq!(num(p, "/warmup_cycles"), warmup, "{p}");
    assert_eq!(
        num(p, "/misses/cycles_checked"),
        ticks - warmup - 1.0,
        "{p}"
    );
    assert_eq!(num(ring, "/round_trips"), ticks - warmup - 1.0);
    assert_misses_add_up(&p["misses"]);
    // Every tick after the first is timed.
    assert_eq!(num(p, "/tick_jitter_us/count"), ticks - 1.0, "{p}");
}

fn cyclictest_on_path() -> bool {
    std::env::var_os("PATH")
        .is_some_and(|path| std::env::split_paths(&path).any(|d| d.join("cyclictest").is_file()))
}

#[test]
fn the_bench_at_rate_accounts_every_cycle_of_each_rate_and_gives_ratios_of_its_numbers() {
    let _serial = serial();
    let scratch = Scratch::new("bench-rates");
    let mut args = SHORT_ROUNDS.to_vec();
    args.extend([
        "--skip-realtime",
        "--rates",
        "1000,5000",
        "--rate-seconds",
        "0.5",
    ]);
    let (code, stdout, b) = bench(&scratch, &args, None);
    assert_eq!(code, Some(0), "{stdout}");
    assert_eq!(
        b["options"]["rates_hz"],
        serde_json::json!([1000.0, 5000.0])
    );
    assert_eq!(num(&b, "/rates/seconds"), 0.5);
    let rates = b["rates"]["rates"].as_array().expect("rates");
    assert_eq!(rates.len(), 2);
    for (i, (rate, hz)) in rates.iter().zip([1000.0, 5000.0]).enumerate() {
        assert_eq!(num(rate, "/rate_hz"), hz);
        assert_eq!(rate["ring_first"], i == 0, "{rate}");
        assert_ring_on_a_clock(&rate["ring"], hz, 0.5);
        let realtime = &rate["loop"];
        assert_eq!(realtime["mode"], "realtime", "{realtime}");
        assert_eq!(num(realtime, "/rate_hz"), hz);
        assert_eq!(realtime["resources_left"], 0, "{realtime}");
        assert_misses_add_up(&realtime["misses"]);
        assert_comparison_of_the_numbers_given(rate);
    }
    assert!(stdout.contains("loop/ring"), "{stdout}");
    // The goal is measured as before.
    assert!(
        b["comparison"]["goal_met"].is_boolean(),
        "{}",
        b["comparison"]
    );

    let c = &b["cyclictest"];
    if cyclictest_on_path() {
        assert_eq!(c["available"], true, "{c}");
        assert_eq!(num(c, "/rate_hz"), 1000.0, "{c}");
        assert_eq!(num(c, "/interval_us"), 1000.0, "{c}");
        let l = &c["latency"];
        assert!(num(l, "/cycles") > 0.0, "{c}");
        assert!(num(l, "/p50_us") <= num(l, "/p99_us"), "{c}");
        assert!(num(l, "/p99_us") <= num(l, "/max_us"), "{c}");
        // Beside it, the ring's tick jitter at the same rate.
        assert_eq!(
            c["ring_tick_jitter_us"],
            rates[0]["ring"]["periodic"]["tick_jitter_us"]
        );
        assert!(stdout.contains("cyclictest on core"), "{stdout}");
    } else {
        assert_eq!(c["available"], false, "{c}");
    }
}

#[test]
fn without_cyclictest_on_the_path_the_bench_says_how_to_install_it() {
    let _serial = serial();
    let scratch = Scratch::new("bench-no-cyclictest");
    // A PATH with nothing on it: the supervisor finds the loop's executables beside
    // itself, not on PATH.
    let empty = scratch.path("empty-path");
    std::fs::create_dir_all(&empty).expect("empty dir");
    let mut args = SHORT_ROUNDS.to_vec();
    args.extend(["--skip-realtime", "--skip-rates"]);
    let (code, stdout, b) = bench(&scratch, &args, Some(&empty));
    assert_eq!(code, Some(0), "{stdout}");
    let c = &b["cyclictest"];
    assert_eq!(c["available"], false, "{c}");
    assert_eq!(c["install"], "apt-get install rt-tests", "{c}");
    assert!(
        c["reason"]
            .as_str()
            .is_some_and(|r| r.contains("not installed") && r.contains("apt-get install rt-tests")),
        "{c}"
    );
    assert!(stdout.contains("apt-get install rt-tests"), "{stdout}");
    assert_eq!(b["rates"], serde_json::json!({"skipped": true}));
    assert!(
        b["comparison"]["goal_met"].is_boolean(),
        "{}",
        b["comparison"]
    );
}

#[test]
fn skipped_stages_are_said_to_be_skipped() {
    let _serial = serial();
    let scratch = Scratch::new("bench-skip-cyclictest");
    let mut args = SHORT_ROUNDS.to_vec();
    args.extend(["--skip-realtime", "--skip-rates", "--skip-cyclictest"]);
    let (code, stdout, b) = bench(&scratch, &args, None);
    assert_eq!(code, Some(0), "{stdout}");
    assert_eq!(b["cyclictest"], serde_json::json!({"skipped": true}));
    assert_eq!(b["rates"], serde_json::json!({"skipped": true}));
    assert!(!stdout.contains("  cyclictest"), "{stdout}");
}

#[test]
fn bad_rate_flags_are_refused_naming_the_flag_the_value_and_what_is_accepted() {
    // Refused before anything runs: no serial group needed.
    for (args, named, accepted) in [
        (vec!["--rates", "0"], "`--rates` = 0", "at most 10000"),
        (
            vec!["--rates", "1000,20000"],
            "`--rates` = 20000",
            "at most 10000",
        ),
        (vec!["--rates=-5"], "`--rates` = -5", "greater than 0"),
        (
            vec!["--rate-seconds", "0"],
            "`--rate-seconds` = 0",
            "seconds from 0.1",
        ),
    ] {
        let mut all = vec!["bench"];
        all.extend(&args);
        let o = common::supervisor(&all);
        let err = text(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains(named) && err.contains(accepted),
            "{args:?}: {err}"
        );
    }
}

#[test]
fn the_probe_measures_the_periodic_ring_on_the_machine_at_hand() {
    let _serial = serial();
    let probe = quadloop_bench::probe_periodic_ring_of(Path::new(RING_NODE), 2000.0, 0.5)
        .expect("the probe runs");
    // 1000 ticks, the first 20 (10 ms) and the last not judged.
    assert_eq!(probe.cycles, 979);
    let m = probe.misses;
    assert_eq!(m.cycles_checked, probe.cycles);
    assert_eq!(
        m.cycles_checked,
        m.on_time + m.stage_late.iter().sum::<u64>() + m.host_stall + m.tick_late + m.lost
    );
    assert_eq!(
        probe.missed_fraction,
        m.misses() as f64 / m.cycles_checked as f64
    );
    assert!(probe.round_trip_p50_us > 0.0 && probe.round_trip_p50_us <= probe.round_trip_p99_us);
    assert!(probe.tick_jitter_p99_us >= 0.0);
    assert!(probe.to_string().contains("ticking at 2000 Hz"), "{probe}");
    // Refused before anything runs.
    let refused = quadloop_bench::probe_periodic_ring_of(Path::new(RING_NODE), 0.0, 0.5);
    assert!(refused.is_err_and(|e| e.to_string().contains("greater than 0")));
}
