//! End-to-end tests of the `supervisor` command line, as a user runs it.

mod common;

use common::{num, summary, supervisor, sweep_rows, text, Scratch};

fn stderr(o: &std::process::Output) -> String {
    text(&o.stderr)
}

#[test]
fn default_sim_completes_and_writes_every_file() {
    let scratch = Scratch::new("default");
    let out = scratch.path("run");
    let o = supervisor(&["sim", "--out", out.to_str().expect("utf8")]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let s = summary(&out);
    assert_eq!(s["status"], "completed");
    assert_eq!(s["preset"], "paper");
    assert_eq!(s["rate_hz"], 1000.0);
    assert_eq!(s["cycles"], 10_000);
    // Millimetre tracking on the paper's move, which the figures show.
    for axis in 0..3 {
        let rms = s["tracking"]["rms_m"][axis].as_f64().expect("number");
        assert!(rms < 1e-3, "axis {axis} rms {rms} m");
    }
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).expect("csv");
    let header = csv.lines().next().expect("header");
    assert!(header.starts_with(
        "t,x,y,z,vx,vy,vz,theta,phi,psi,theta_dot,phi_dot,psi_dot,x_ref,y_ref,z_ref,vx_ref,vy_ref,vz_ref,\
         x_hat,y_hat,z_hat,vx_hat,vy_hat,vz_hat,tau1,tau2,tau3,tau4"
    ));
    assert_eq!(csv.lines().count(), 10_001);
    for figure in ["position", "attitude", "velocity", "angular_velocity"] {
        for ext in ["png", "svg"] {
            let path = out.join(format!("{figure}.{ext}"));
            let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
            assert!(size > 1000, "{} is {size} bytes", path.display());
        }
    }
}

#[test]
fn printed_gains_are_refused_with_exit_code_2() {
    let o = supervisor(&["sim", "--preset", "paper-as-printed", "--no-plots"]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(err.contains("c1 c2 c3 > c3^2 + c1^2 c4"), "{err}");
    assert!(err.contains("preset `paper`"), "{err}");
}

#[test]
fn a_forced_unstable_run_diverges_cleanly_and_still_writes_its_files() {
    let scratch = Scratch::new("forced");
    let shown = supervisor(&["config", "show", "nominal"]);
    assert_eq!(shown.status.code(), Some(0));
    let toml = String::from_utf8(shown.stdout).expect("utf8").replace(
        "discretization = \"discrete\"",
        "discretization = \"euler\"",
    );
    let file = scratch.path("euler.toml");
    std::fs::write(&file, toml).expect("write");
    let out = scratch.path("run");
    let args = [
        "sim",
        "--config",
        file.to_str().expect("utf8"),
        "--rate",
        "250",
    ];
    let refused = supervisor(&args);
    assert_eq!(refused.status.code(), Some(2), "{}", stderr(&refused));
    assert!(stderr(&refused).contains("spectral radius"));

    let mut forced = args.to_vec();
    forced.extend(["--allow-unstable", "--out", out.to_str().expect("utf8")]);
    let o = supervisor(&forced);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    let s = summary(&out);
    assert_eq!(s["status"], "diverged");
    assert_eq!(s["forced"], true);
    assert!(s["reason"].as_str().is_some_and(|r| !r.is_empty()));
    let t = s["t_s"].as_f64().expect("t_s");
    assert!(
        t > 0.0 && t < 1.0,
        "Euler at 250 Hz diverges within a second, here at {t} s"
    );
    assert!(out.join("trajectory.csv").exists() && out.join("position.png").exists());
}

#[test]
fn the_same_seed_gives_an_identical_csv() {
    let scratch = Scratch::new("seed");
    let run = |name: &str, seed: &str| {
        let out = scratch.path(name);
        let o = supervisor(&[
            "sim",
            "--preset",
            "noisy",
            "--duration",
            "2",
            "--seed",
            seed,
            "--no-plots",
            "--out",
            out.to_str().expect("utf8"),
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        std::fs::read(out.join("trajectory.csv")).expect("csv")
    };
    let a = run("a", "7");
    let b = run("b", "7");
    let c = run("c", "8");
    assert!(a == b, "same seed, different CSV");
    assert!(a != c, "different seeds, same CSV");
}

#[test]
fn a_shown_preset_is_accepted_back_and_runs_identically() {
    let scratch = Scratch::new("roundtrip");
    let shown = supervisor(&["config", "show", "paper"]);
    let file = scratch.path("paper.toml");
    std::fs::write(&file, &shown.stdout).expect("write");
    let from_file = scratch.path("file");
    let from_preset = scratch.path("preset");
    for (out, source) in [
        (&from_file, ["--config", file.to_str().expect("utf8")]),
        (&from_preset, ["--preset", "paper"]),
    ] {
        let mut args = vec![
            "sim",
            "--duration",
            "1",
            "--no-plots",
            "--out",
            out.to_str().expect("utf8"),
        ];
        args.extend(source);
        let o = supervisor(&args);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    }
    let a = std::fs::read(from_file.join("trajectory.csv")).expect("csv");
    let b = std::fs::read(from_preset.join("trajectory.csv")).expect("csv");
    assert!(a == b);
}

#[test]
fn bad_configuration_files_name_the_field() {
    let scratch = Scratch::new("bad");
    let shown = String::from_utf8(supervisor(&["config", "show", "paper"]).stdout).expect("utf8");
    let file = scratch.path("bad.toml");
    std::fs::write(
        &file,
        shown.replace("[observer]\n", "[observer]\nepsilon = 1.0\n"),
    )
    .expect("write");
    let o = supervisor(&["config", "check", "--config", file.to_str().expect("utf8")]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("epsilon"), "{}", stderr(&o));
    // A fault spec in the file is checked with the rest of it.
    std::fs::write(
        &file,
        format!("{shown}\n[faults]\ninject = [\"drop:controller:every=250\", \"delay:pilot:3:every=10\"]\n"),
    )
    .expect("write");
    let o = supervisor(&["config", "check", "--config", file.to_str().expect("utf8")]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("`faults.inject[1]` = \"delay:pilot:3:every=10\"")
            && stderr(&o).contains("role `pilot`")
            && !stderr(&o).contains("faults.inject[0]"),
        "{}",
        stderr(&o)
    );
    let o = supervisor(&["sim", "--rate=-5", "--no-plots"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("`loop.rate_hz` = -5.0"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn a_theory_sweep_puts_eulers_boundary_between_250_and_500_hz() {
    let scratch = Scratch::new("sweep-theory");
    let out = scratch.path("sweep");
    let o = supervisor(&[
        "sweep",
        "--rates",
        "250,500",
        "--discretizations",
        "discrete,euler",
        "--out",
        out.to_str().expect("utf8"),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let rows = sweep_rows(&out);
    let verdicts: Vec<(f64, &str, &str, &str)> = rows
        .iter()
        .map(|r| {
            (
                r["rate_hz"].as_f64().expect("rate"),
                r["discretization"].as_str().expect("discretization"),
                r["theory"].as_str().expect("theory"),
                r["outcome"].as_str().expect("outcome"),
            )
        })
        .collect();
    assert_eq!(
        verdicts,
        [
            (250.0, "discrete", "stable", "not-run"),
            (250.0, "euler", "unstable", "not-run"),
            (500.0, "discrete", "stable", "not-run"),
            (500.0, "euler", "stable", "not-run"),
        ]
    );
    let csv = std::fs::read_to_string(out.join("sweep.csv")).expect("sweep.csv");
    assert_eq!(csv.lines().count(), 1 + rows.len());
    // A bad axis is refused by name, with exit code 2.
    let o = supervisor(&[
        "sweep",
        "--rates",
        "0",
        "--out",
        out.to_str().expect("utf8"),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--rates"), "{}", stderr(&o));
}

/// A 1 kHz recording of `seconds`: 0-200 us of wake-up lateness, commands 60-110 us
/// after their sample, and one host stall of `stall_ms` at 1.5 s (the catch-up ticks
/// back to back, 20 us apart), written as a run writes its sample_times.csv.
fn recorded_timing(path: &std::path::Path, seconds: u64, stall_ms: u64) {
    let mut text = String::from("cycle,sample_time_ns,tick_lateness_ns,command_delay_ns\n");
    let mut previous: Option<u64> = None;
    for k in 0..seconds * 1000 {
        let tick = k * 1_000_000;
        let jitter = (k * 7919 % 200) * 1000;
        let mut t = if k == 1500 {
            tick + stall_ms * 1_000_000
        } else {
            tick + jitter
        };
        if k == 0 {
            t = 0;
        }
        if let Some(p) = previous {
            t = t.max(p + 20_000);
        }
        previous = Some(t);
        let delay = 60_000 + (k * 104_729 % 50) * 1000;
        text.push_str(&format!("{k},{t},{},{delay}\n", t - tick));
    }
    std::fs::write(path, text).expect("timing file");
}

#[test]
fn replayed_jitter_and_a_stall_show_what_the_measured_interval_buys() {
    let scratch = Scratch::new("replay");
    let timing = scratch.path("sample_times.csv");
    recorded_timing(&timing, 3, 30);
    let run = |interval: &str| {
        let config = scratch.path(&format!("{interval}.toml"));
        let shown = supervisor(&["config", "show", "paper"]);
        let toml = text(&shown.stdout).replace(
            "interval = \"measured\"",
            &format!("interval = \"{interval}\""),
        );
        std::fs::write(&config, toml).expect("config");
        let out = scratch.path(interval);
        let o = supervisor(&[
            "sim",
            "--config",
            config.to_str().expect("utf8"),
            "--duration",
            "3",
            "--no-plots",
            "--replay-timing",
            timing.to_str().expect("utf8"),
            "--out",
            out.to_str().expect("utf8"),
        ]);
        (o.status.code(), summary(&out))
    };
    let (code, measured) = run("measured");
    assert_eq!(code, Some(0), "{measured}");
    assert_eq!(measured["mode"], "replay");
    assert_eq!(measured["replayed_timing"]["recorded_samples"], 3000);
    assert_eq!(measured["replayed_timing"]["repeated"], false);
    let g = &measured["replayed_timing"]["growth_rate"];
    assert_eq!(g["intervals"], 2999);
    // The observer that assumes the nominal period whatever passed loses the vehicle
    // under this timing (up to 20% jitter, a 30 ms stall); the one that integrates the
    // measured interval rides it out.
    let (code, nominal) = run("nominal");
    assert_eq!(code, Some(3), "{nominal}");
    assert_eq!(nominal["status"], "diverged");
    assert!(
        num(g, "/nominal_interval_per_s") > num(g, "/measured_intervals_per_s"),
        "{g}"
    );
}

#[test]
fn a_timing_file_that_cannot_be_replayed_is_refused_by_line_and_column() {
    let scratch = Scratch::new("replay-bad");
    let timing = scratch.path("sample_times.csv");
    std::fs::write(
        &timing,
        "cycle,sample_time_ns,tick_lateness_ns,command_delay_ns\n0,0,0,5\n1,1000000,x,5\n",
    )
    .expect("file");
    let o = supervisor(&[
        "sim",
        "--no-plots",
        "--replay-timing",
        timing.to_str().expect("utf8"),
        "--out",
        scratch.path("out").to_str().expect("utf8"),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("line 3: `tick_lateness_ns` = `x`"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn a_replay_sweep_agrees_with_the_theory_and_runs_as_plan_cells_and_merge() {
    let scratch = Scratch::new("sweep-replay");
    let timing = scratch.path("sample_times.csv");
    recorded_timing(&timing, 2, 5);
    let grid = [
        "--mode",
        "replay",
        "--timing",
        timing.to_str().expect("utf8"),
        "--rates",
        "250,1000",
        "--discretizations",
        "discrete,euler",
    ];
    let whole = scratch.path("whole");
    let mut argv = vec!["sweep"];
    argv.extend(grid);
    argv.extend(["--out", whole.to_str().expect("utf8")]);
    let o = supervisor(&argv);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let rows = sweep_rows(&whole);
    assert_eq!(rows.len(), 4);
    for r in &rows {
        let expected = if r["theory"] == "stable" {
            "completed"
        } else {
            "diverged"
        };
        assert_eq!(r["outcome"], expected, "{r}");
        assert!(r["growth_rate_per_s"].as_f64().is_some(), "{r}");
        assert!(r["tick_jitter_p99_us"].as_f64().is_some(), "{r}");
    }
    assert!(whole.join("map_euler_measured.png").exists());
    // The same grid as a plan, its cells in any order, and a merge.
    let apart = scratch.path("apart");
    let mut argv = vec!["sweep", "plan"];
    argv.extend(grid);
    argv.extend(["--out", apart.to_str().expect("utf8")]);
    assert_eq!(supervisor(&argv).status.code(), Some(0));
    let plan = apart.join("plan.json");
    let merge = || supervisor(&["sweep", "merge", apart.to_str().expect("utf8")]);
    for index in ["2", "0", "3"] {
        let o = supervisor(&[
            "sweep",
            "cell",
            "--plan",
            plan.to_str().expect("utf8"),
            "--index",
            index,
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    }
    let o = merge();
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("1 of 4 cells have no result yet (first: 1)"),
        "{}",
        stderr(&o)
    );
    let o = supervisor(&[
        "sweep",
        "cell",
        "--plan",
        plan.to_str().expect("utf8"),
        "--index",
        "1",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(merge().status.code(), Some(0));
    let csv = |d: &std::path::Path| std::fs::read_to_string(d.join("sweep.csv")).expect("csv");
    assert_eq!(csv(&apart), csv(&whole));
}
