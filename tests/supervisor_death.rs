//! A supervisor that is killed outright, or sent a signal that would end it: the loop
//! must never fly on unsupervised.
//!
//! This test binary makes itself the child subreaper of its process tree, so that the
//! loop processes a killed supervisor leaves behind become its children: it can wait
//! for them, see how they ended, and time how long they flew on.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use common::*;

/// The planned length of the runs these tests cut short, s: long enough that a loop
/// that ran it out is told apart from one that stopped itself.
const PLANNED_S: &str = "30";

/// Starts `supervisor run` on the paper scenario (its miss failsafe off, so that the
/// host's stalls cannot end the run first) for [`PLANNED_S`].
fn start_run(scratch: &Scratch, out: &Path) -> Child {
    let scenario = scenario_without_miss_failsafe(&scratch.0);
    Command::new(SUPERVISOR)
        .args(["run", "--no-plots", "--duration", PLANNED_S, "--config"])
        .arg(&scenario)
        .arg("--out")
        .arg(out)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("supervisor starts")
}

/// The pids of `parent`'s children, from /proc.
fn children_of(parent: u32) -> Vec<u32> {
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
        .filter(|pid| {
            std::fs::read_to_string(format!("/proc/{pid}/stat"))
                .ok()
                // The fields after the command name (which may hold spaces): state, ppid.
                .and_then(|stat| {
                    let rest = &stat[stat.rfind(')')? + 2..];
                    rest.split(' ').nth(1)?.parse::<u32>().ok()
                })
                == Some(parent)
        })
        .collect()
}

/// Waits until the supervisor has started its three loop processes and the loop has
/// run for a while.
fn wait_until_flying(supervisor: u32) -> Vec<u32> {
    let until = Instant::now() + Duration::from_secs(60);
    loop {
        let children = children_of(supervisor);
        if children.len() == 3 {
            // The handshake and the go, then some flight.
            std::thread::sleep(Duration::from_secs(2));
            return children;
        }
        assert!(Instant::now() < until, "the loop processes never started");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The run id in a loop process's command line (`--run-id ID`).
fn run_id_of(pid: u32) -> String {
    let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).expect("cmdline");
    let args: Vec<String> = cmdline
        .split(|&b| b == 0)
        .map(|a| String::from_utf8_lossy(a).into_owned())
        .collect();
    let at = args.iter().position(|a| a == "--run-id").expect("--run-id");
    args[at + 1].clone()
}

/// Waits for an orphaned loop process (our child, as the subreaper) to end: its wait
/// status. Gives up after a minute, well past the planned run, so that a loop that
/// flew on shows as a failed assertion rather than a hung test.
fn reap_orphan(pid: u32) -> Option<i32> {
    let until = Instant::now() + Duration::from_secs(60);
    while Instant::now() < until {
        let mut status = 0;
        // SAFETY: waiting for a child of this process, without blocking.
        let reaped = unsafe { libc::waitpid(pid as i32, &mut status, libc::WNOHANG) };
        if reaped == pid as i32 {
            return Some(status);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    None
}

fn report(out: &Path, role: &str) -> serde_json::Value {
    let path: PathBuf = out.join(format!("{role}.json"));
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{} was not written: {e}", path.display()));
    serde_json::from_str(&text).expect("JSON")
}

#[test]
fn a_supervisor_killed_outright_leaves_its_loop_in_failsafe_and_gone() {
    let _serial = serial();
    // SAFETY: prctl(PR_SET_CHILD_SUBREAPER) takes plain integers.
    assert_eq!(unsafe { libc::prctl(libc::PR_SET_CHILD_SUBREAPER, 1) }, 0);
    let scratch = Scratch::new("supervisor-killed");
    let out = scratch.path("run");
    let mut supervisor = start_run(&scratch, &out);
    let loop_pids = wait_until_flying(supervisor.id());
    let run = bus::RunId::new(&run_id_of(loop_pids[0])).expect("run id");

    // SAFETY: signalling our own child.
    unsafe { libc::kill(supervisor.id() as i32, libc::SIGKILL) };
    let killed = Instant::now();
    supervisor.wait().expect("the supervisor is reaped");
    let mut flew_on_ms = Vec::new();
    for pid in &loop_pids {
        let status = reap_orphan(*pid).expect("a loop process flew on without its supervisor");
        flew_on_ms.push(killed.elapsed().as_secs_f64() * 1e3);
        assert!(
            libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0,
            "a loop process ended badly: wait status {status:#x}"
        );
    }
    println!("loop processes gone {flew_on_ms:?} ms after the supervisor's SIGKILL");

    let plant = report(&out, "plant");
    assert_eq!(plant["end"], "supervisor-gone", "{plant}");
    assert!(
        plant["failsafe"]["held_s"]
            .as_f64()
            .is_some_and(|s| s > 0.0),
        "the plant held level: {plant}"
    );
    let cycles = plant["cycles_completed"]
        .as_u64()
        .expect("cycles_completed");
    let planned = plant["cycles_planned"].as_u64().expect("cycles_planned");
    assert!(
        cycles > 0 && cycles < planned,
        "killed mid-run: {cycles} of {planned} cycles"
    );
    for role in ["estimator", "controller"] {
        let r = report(&out, role);
        let end = r["end"].as_str().expect("end");
        assert!(
            end == "supervisor-gone" || end == "plant-gone" || end == "estimator-gone",
            "{role} ended {end}"
        );
    }

    // Nobody was left to remove the run's files: the next run does, its owner and its
    // nodes being gone.
    assert!(
        !bus::run_resources(&run).is_empty(),
        "the killed run's files should still be there"
    );
    let next = scratch.path("next");
    let o = supervisor_cmd(
        &[
            "run",
            "--mode",
            "lockstep",
            "--duration",
            "0.2",
            "--no-plots",
        ],
        &next,
    );
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    assert_eq!(bus::run_resources(&run), Vec::<PathBuf>::new());
    assert_no_resources_left(&summary(&next));
}

fn supervisor_cmd(args: &[&str], out: &Path) -> std::process::Output {
    Command::new(SUPERVISOR)
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .expect("supervisor runs")
}

#[test]
fn every_signal_that_would_end_the_supervisor_stops_the_run_in_order() {
    let _serial = serial();
    for (signal, name) in [(libc::SIGHUP, "SIGHUP"), (libc::SIGUSR1, "SIGUSR1")] {
        let scratch = Scratch::new(&format!("signal-{name}"));
        let out = scratch.path("run");
        let mut supervisor = start_run(&scratch, &out);
        wait_until_flying(supervisor.id());
        // SAFETY: signalling our own child.
        unsafe { libc::kill(supervisor.id() as i32, signal) };
        let status = supervisor.wait().expect("exits");
        assert_eq!(status.code(), Some(5), "{name}: {status:?}");
        let s = summary(&out);
        assert_eq!(s["status"], "interrupted", "{name}");
        for exit in s["loop"]["exits"].as_array().expect("exits") {
            assert_eq!(exit["code"], 0, "{name}: {exit}");
        }
        assert_eq!(report(&out, "plant")["end"], "stopped", "{name}");
        assert_no_resources_left(&s);
    }
}
