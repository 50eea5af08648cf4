//! The frame contract at connection, with the real processes: a process whose frame
//! has another layout (the same size, two fields swapped), a process that offers
//! another frame type, and a second process claiming a role that is taken are each
//! refused with a message that names the cause, while the loop flies on undisturbed
//! (a lockstep run, bit for bit the in-process one); and a bridge whose frames carry
//! another layout version is rejected frame by frame and the run's end says so.

mod common;

use std::io::{BufRead, BufReader, Lines};
use std::path::Path;
use std::process::{Child, ChildStderr, Command, Stdio};
use std::time::{Duration, Instant};

use bus::{Bus, RunId, Topic};
use common::*;
use frames::{
    CommandFrame, ControlFrame, EstimateFrame, Frame, FrameHeader, FrameKind, MeasurementFrame,
    RunCommand, TruthFrame, NO_SEQUENCE,
};

const CONTROLLER: &str = env!("CARGO_BIN_EXE_controller");

/// The command with `tau1` and `tau1_dot` swapped: the size, the alignment and the
/// frame's name of the run's, another layout. Before the fingerprint this connected.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
struct SwappedCommand {
    header: FrameHeader,
    tau1_dot: f64,
    tau1: f64,
    tau1_ddot: f64,
    tau2: f64,
    tau3: f64,
    snap_command: [f64; 3],
    attitude_estimate: [f64; 4],
    estimate_sequence: u64,
    saturation: u32,
    status: u32,
}

frames::layout!(
    SwappedCommand as "CommandFrame",
    SwappedCommand {
        header,
        tau1_dot,
        tau1,
        tau1_ddot,
        tau2,
        tau3,
        snap_command,
        attitude_estimate,
        estimate_sequence,
        saturation,
        status,
    }
);
frames::fingerprinted_type_name!(SwappedCommand, "quadloop::CommandFrame");

impl Frame for SwappedCommand {
    const KIND: FrameKind = FrameKind::Command;
    fn header(&self) -> &FrameHeader {
        &self.header
    }
    fn header_mut(&mut self) -> &mut FrameHeader {
        &mut self.header
    }
    fn is_finite(&self) -> bool {
        true
    }
}

/// A supervisor waiting for an external role, and the flags it says to start it with.
struct ExternalRun {
    supervisor: Child,
    flags: Vec<String>,
    run: RunId,
    /// The rest of its standard error, read at the end.
    stderr: Lines<BufReader<ChildStderr>>,
}

impl ExternalRun {
    fn start(args: &[&str], external: &str, out: &Path) -> Self {
        let mut supervisor = Command::new(SUPERVISOR)
            // Without SCHED_FIFO: the test itself plays the intruders on the loop's
            // core, which a lockstep loop at real-time priority would starve.
            .args(["run", "--no-plots", "--no-rt", "--external", external])
            .args(args)
            .arg("--out")
            .arg(out)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("supervisor starts");
        let mut stderr = BufReader::new(supervisor.stderr.take().expect("stderr")).lines();
        let flags = external_command_flags(&mut stderr.by_ref().map_while(Result::ok));
        let id = flags
            .iter()
            .position(|f| f == "--run-id")
            .and_then(|i| flags.get(i + 1))
            .expect("--run-id");
        let run = RunId::new(id).expect("run id");
        Self {
            supervisor,
            flags,
            run,
            stderr,
        }
    }

    /// Waits for the supervisor; its exit code and the rest of its standard error.
    fn finish(mut self) -> (Option<i32>, String) {
        let rest: Vec<String> = self.stderr.map_while(Result::ok).collect();
        let status = self.supervisor.wait().expect("supervisor exits");
        (status.code(), rest.join("\n"))
    }
}

fn refusal<T>(result: Result<T, bus::BusError>) -> String {
    match result {
        Ok(_) => panic!("connected where it must be refused"),
        Err(e) => e.to_string(),
    }
}

/// Receives frames on `input` until one arrives (or `limit` passes); its sequence.
fn next_frame<F: Frame>(input: &mut bus::Input<F>, limit: Duration) -> Option<u64> {
    let start = Instant::now();
    while start.elapsed() < limit {
        if let Some(f) = input.receive().expect("receive") {
            return Some(f.header().sequence);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    None
}

#[test]
fn another_layout_a_foreign_type_and_a_second_controller_are_refused_while_the_loop_flies() {
    let _serial = serial();
    let scratch = Scratch::new("contract");
    let (sim, out) = (scratch.path("sim"), scratch.path("run"));
    // Long enough in lockstep (tens of thousands of cycles a second) that the loop is
    // still flying after the intrusions below.
    let duration = "120";
    let o = supervisor(&[
        "sim",
        "--duration",
        duration,
        "--no-plots",
        "--out",
        sim.to_str().expect("utf8"),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let run = ExternalRun::start(
        &["--mode", "lockstep", "--duration", duration],
        "controller",
        &out,
    );
    let mut controller = Command::new(CONTROLLER)
        .args(&run.flags)
        .stderr(Stdio::piped())
        .spawn()
        .expect("controller starts");

    let intruder = Bus::join(&run.run, "intruder").expect("join the run");
    let command_service = format!("quadloop/{}/command", run.run.as_str());
    // Watch the commands (a passive subscriber): the loop is flying once one arrives.
    let mut commands = intruder
        .polled_input::<CommandFrame>(Topic::Command, 8)
        .expect("watch the commands");
    let first = next_frame(&mut commands, Duration::from_secs(20)).expect("the loop flies");

    let swapped = refusal(intruder.output::<SwappedCommand>(Topic::Command));
    for says in [
        "this process's CommandFrame has tau1_dot at offset 40 (f64), the run's has it at 48 (f64)",
        "this process's CommandFrame has tau1 at offset 48 (f64), the run's has it at 40 (f64)",
        &command_service,
    ] {
        assert!(swapped.contains(says), "`{says}` not in: {swapped}");
    }
    let foreign = refusal(intruder.output::<EstimateFrame>(Topic::Command));
    for says in [
        &format!("quadloop::CommandFrame/v{}/", frames::LAYOUT_VERSION),
        &format!("quadloop::EstimateFrame/v{}/", frames::LAYOUT_VERSION),
        "another frame type",
        &command_service,
    ] {
        assert!(foreign.contains(says), "`{says}` not in: {foreign}");
    }
    // A second controller started with the same flags: refused its first publisher
    // (in lockstep its tap's, opened first), it ends.
    let second = Command::new(CONTROLLER)
        .args(&run.flags)
        .output()
        .expect("second controller runs");
    let second_err = text(&second.stderr);
    assert_ne!(second.status.code(), Some(0), "{second_err}");
    let tap_service = format!("quadloop/{}/tap/command", run.run.as_str());
    for says in [
        "already has its publisher",
        "another process plays the controller",
        &tap_service,
    ] {
        assert!(second_err.contains(says), "`{says}` not in: {second_err}");
    }
    // The loop went on through all of it.
    let later = next_frame(&mut commands, Duration::from_secs(20)).expect("still flying");
    assert!(later > first, "{first} then {later}");
    drop(commands);
    drop(intruder);

    let controller_status = controller.wait().expect("controller exits");
    let (code, stderr) = run.finish();
    assert!(controller_status.success());
    assert_eq!(code, Some(0), "{stderr}");
    let s = summary(&out);
    for topic in ["measurement", "estimate", "command", "truth"] {
        assert_eq!(s["loop"]["observed"][topic]["rejected"], 0, "{topic}");
    }
    let a = std::fs::read(sim.join("trajectory.csv")).expect("sim csv");
    let b = std::fs::read(out.join("trajectory.csv")).expect("run csv");
    assert!(a == b, "the intrusions changed the run");
    assert_no_resources_left(&s);
}

#[test]
fn a_plant_whose_frames_carry_another_layout_version_is_named_as_the_cause() {
    let _serial = serial();
    let scratch = Scratch::new("contract-version");
    let out = scratch.path("run");
    let scenario = scenario_without_miss_failsafe(&scratch.0);
    let run = ExternalRun::start(
        &[
            "--config",
            scenario.to_str().expect("utf8"),
            "--duration",
            "3",
        ],
        "plant",
        &out,
    );
    // A plant of the right frame types whose every frame says layout version 2, as a
    // bridge built against an older docs/frames.md would: it connects (the type names
    // match), and every frame it sends is rejected.
    let plant = Bus::join(&run.run, "plant").expect("join the run");
    let measurements = plant
        .output::<MeasurementFrame>(Topic::Measurement)
        .expect("measurements");
    let truth = plant
        .polled_output::<TruthFrame>(Topic::Truth)
        .expect("truth");
    let _commands = plant
        .input::<CommandFrame>(Topic::Command, 64)
        .expect("commands");
    let mut control = plant
        .polled_input::<ControlFrame>(Topic::Control, 8)
        .expect("control");
    let start = Instant::now();
    let mut last = None;
    let mut sequence = 0;
    while start.elapsed() < Duration::from_secs(20) {
        if let Some(command) = control.latest_command().expect("control") {
            last = Some(command);
        }
        match last {
            Some(RunCommand::Stop | RunCommand::Failsafe) => break,
            Some(RunCommand::Run) => {
                let mut m =
                    MeasurementFrame::new(sequence, sequence * 1_000_000, [0.0; 3], NO_SEQUENCE, 0);
                m.header.layout_version = 2;
                measurements.publish(&mut m).expect("publish");
                let mut t = TruthFrame {
                    header: m.header,
                    state: [0.0; 12],
                    tau4: 0.0,
                    tick_lateness_ns: 0,
                    previous_command_received_ns: 0,
                };
                t.header.kind = FrameKind::Truth as u16;
                truth.publish(&mut t).expect("publish truth");
                sequence += 1;
            }
            _ => {}
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    // Out at once: the supervisor removes the run's files right after its outputs.
    drop((measurements, truth, _commands, control, plant));
    assert!(
        matches!(last, Some(RunCommand::Failsafe)),
        "the run did not end in failsafe: {last:?}"
    );
    let (code, stderr) = run.finish();
    assert_eq!(code, Some(4), "{stderr}");
    let s = summary(&out);
    assert_eq!(s["status"], "failsafe");
    assert!(sequence > 0, "the plant never published");
    let reason = s["reason"].as_str().expect("reason");
    assert!(
        reason.contains("plant's frames rejected")
            && reason.contains(&format!(
                "layout version 2, expected {}",
                frames::LAYOUT_VERSION
            )),
        "{reason}"
    );
    let observed = num(
        &s,
        "/loop/observed/measurement/rejected_by_reason/bad_version",
    );
    assert!(observed > 0.0, "{s}");
    let estimator = num(
        &s,
        "/loop/processes/estimator/measurement_input/rejected_by_reason/bad_version",
    );
    assert!(estimator > 0.0, "{s}");
    assert_no_resources_left(&s);
}
