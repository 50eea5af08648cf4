//! Two runs on one machine at the same time never see each other's frames: each run's
//! iceoryx2 state has its own prefix, root and service names.
//!
//! Both runs are in lockstep, which is deterministic whatever the load, so each must
//! give its own in-process simulation's trajectory byte for byte: a frame of the other
//! run taken in (or one of its own lost to it) would change it. The two scenarios
//! differ (mismatched and exact model, noise and none), so that the other run's frames
//! could not pass for one's own.

mod common;

use std::process::Command;

use common::*;

#[test]
fn two_runs_at_once_never_see_each_others_frames() {
    // Lockstep does not measure time, but the two runs still share the cores with any
    // real-time test: take the serial group.
    let _serial = serial();
    let scratch = Scratch::new("isolation");
    let presets = ["paper", "noisy"];
    // Both started before either is waited for: the connection and 10,000 cycles
    // each take long enough here for the runs to overlap.
    let children: Vec<_> = presets
        .iter()
        .map(|preset| {
            let out = scratch.path(&format!("overlapping-{preset}"));
            let child = Command::new(SUPERVISOR)
                .args(["run", "--mode", "lockstep", "--no-plots"])
                .args(["--preset", preset, "--out"])
                .arg(&out)
                .stdout(std::process::Stdio::piped())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .expect("supervisor starts");
            (preset, out, child)
        })
        .collect();
    let mut run_ids = Vec::new();
    for (preset, out, child) in children {
        let o = child.wait_with_output().expect("supervisor ends");
        assert_eq!(o.status.code(), Some(0), "{preset}: {}", text(&o.stderr));
        let sim = scratch.path(&format!("sim-{preset}"));
        let s = supervisor(&[
            "sim",
            "--no-plots",
            "--preset",
            preset,
            "--out",
            sim.to_str().expect("utf8"),
        ]);
        assert_eq!(s.status.code(), Some(0), "{preset}: {}", text(&s.stderr));
        let a = std::fs::read(sim.join("trajectory.csv")).expect("sim csv");
        let b = std::fs::read(out.join("trajectory.csv")).expect("run csv");
        assert!(
            a == b,
            "{preset}: the run's trajectory is not its simulation's"
        );
        let summary = summary(&out);
        assert_eq!(num(&summary, "/cycles"), 10_000.0, "{preset}");
        assert_no_resources_left(&summary);
        run_ids.push(summary["loop"]["run_id"].clone());
    }
    assert_ne!(run_ids[0], run_ids[1]);
}
