//! The MAVLink bridge in the plant's role (`--role-cmd plant=mavlink-bridge`), flying
//! the `vehicle-emulator` program it starts, over real loopback UDP sockets: the paper
//! scenario in real time and in lockstep, the built-in plant's tracking once eps
//! suits float32 positions, rotor saturation reported in the measurements, a killed bridge (and its emulator with it), and a vehicle that never
//! answers.

mod common;

use common::*;

const BRIDGE: &str = env!("CARGO_BIN_EXE_mavlink-bridge");

fn bridge(flags: &str) -> String {
    format!("plant={BRIDGE} {flags}")
}

/// The emulator processes alive now (their command lines name the program, then its
/// first flag).
fn emulators_alive() -> usize {
    processes_with("/vehicle-emulator\0--scenario").len()
}

/// A completed bridge run: every cycle flown, every sample answered by the vehicle,
/// nothing refused, no rotor at a limit.
fn assert_flown_over_the_link(s: &serde_json::Value) {
    assert_eq!(s["status"], "completed", "{s}");
    let plant = &s["loop"]["processes"]["plant"];
    assert_eq!(plant["end"], "completed", "{plant}");
    assert_eq!(plant["cycles_completed"], s["cycles_planned"]);
    let link = &plant["vehicle_link"];
    assert!(
        link["link"]
            .as_str()
            .is_some_and(|l| l.contains("vehicle emulator at 127.0.0.1:")),
        "{link}"
    );
    // One answer per sample: every cycle's, and the one after the last in lockstep.
    let answers = link["answers_received"].as_u64().expect("answers");
    let cycles = s["cycles_planned"].as_u64().expect("cycles");
    assert!((cycles..=cycles + 1).contains(&answers), "{link}");
    assert_eq!(link["messages_refused"], 0, "{link}");
    assert_eq!(plant["saturated_samples"], 0, "{plant}");
    assert_eq!(s["loop"]["measurements_saturated"], 0);
    assert_eq!(num(s, "/loop/observed/measurement/rejected"), 0.0);
    assert_no_resources_left(s);
}

#[test]
fn the_bridge_flies_the_paper_scenario_against_the_emulator_over_loopback() {
    let _serial = serial();
    let scratch = Scratch::new("mavlink-bridge");
    let (code, built_in) = run_paper_without_miss_failsafe(&scratch, "built-in", "2", &[]);
    assert_eq!(code, Some(0), "{built_in}");
    let (code, s) =
        run_paper_without_miss_failsafe(&scratch, "bridge", "2", &["--role-cmd", &bridge("")]);
    assert_eq!(code, Some(0), "{s}");
    assert_flown_over_the_link(&s);
    // Its replay in process cannot be the run bit for bit (the emulator's physics are
    // not the in-process plant's), and says so.
    let why = not_bit_for_bit(&replay_of_run(&scratch, "bridge", "2"));
    assert!(why.contains("a bridged vehicle"), "{why}");
    // ODOMETRY carries float32 positions, whose rounding the small-eps observer
    // amplifies as it would measurement noise (docs/bridge.md, MAVLink): over the
    // move's first 2 s the tracking stays within 5 mm per axis, where the built-in
    // plant's is a few hundredths of a millimetre.
    for axis in 0..3 {
        let rms = num(&s, &format!("/tracking/rms_m/{axis}"));
        assert!(
            rms < 5e-3,
            "axis {axis}: tracking rms {rms} m over the bridge"
        );
    }
    // The UDP round trip to the vehicle is inside the plant's compute time, which the
    // supervisor measures as for any plant: in the same test, far above the built-in's.
    let compute = |s: &serde_json::Value| num(s, "/loop/timing/compute/plant/p50_us");
    assert!(
        compute(&s) > 5.0 * compute(&built_in),
        "plant compute p50: bridge {} us, built-in {} us",
        compute(&s),
        compute(&built_in)
    );

    // Lockstep, as PX4's simulator interface has it: the vehicle's time is the time of
    // the messages, so the run is the same however slow the host.
    let (code, s) = run_paper_without_miss_failsafe(
        &scratch,
        "bridge-lockstep",
        "1",
        &["--mode", "lockstep", "--role-cmd", &bridge("")],
    );
    assert_eq!(code, Some(0), "{s}");
    assert_flown_over_the_link(&s);
    assert_eq!(emulators_alive(), 0, "an emulator outlived its bridge");
}

#[test]
fn with_an_eps_for_float32_positions_the_bridge_tracks_as_the_built_in_plant() {
    let _serial = serial();
    let scratch = Scratch::new("mavlink-eps");
    // eps = 0.02 leaves ODOMETRY's float32 rounding (about 0.5 um at 6 m) below what
    // the observer amplifies: what is left is the loop itself.
    let paper =
        std::fs::read_to_string(scenario_without_miss_failsafe(&scratch.0)).expect("the scenario");
    let scenario = scratch.path("eps-0.02.toml");
    let toml = paper.replace("\neps = 0.005\n", "\neps = 0.02\n");
    assert_ne!(toml, paper, "the paper scenario's eps was 0.005");
    std::fs::write(&scenario, toml).expect("write scenario");
    let (code, built_in) = run_scenario(&scratch, "built-in", "2", &scenario, &[]);
    assert_eq!(code, Some(0), "{built_in}");
    let (code, s) = run_scenario(
        &scratch,
        "bridge",
        "2",
        &scenario,
        &["--role-cmd", &bridge("")],
    );
    assert_eq!(code, Some(0), "{s}");
    assert_flown_over_the_link(&s);
    for axis in 0..3 {
        let pointer = format!("/tracking/rms_m/{axis}");
        let ratio = num(&s, &pointer) / num(&built_in, &pointer);
        assert!(
            (0.75..1.25).contains(&ratio),
            "axis {axis}: bridge / built-in tracking rms = {ratio}"
        );
    }
}

#[test]
fn rotors_at_their_limit_are_reported_in_the_measurements() {
    let _serial = serial();
    let scratch = Scratch::new("mavlink-saturation");
    // Rotors that together cannot lift the vehicle (hover needs 1.28 N each): every
    // sample has all four at their limit.
    let (_, s) = run_paper_without_miss_failsafe(
        &scratch,
        "weak-rotors",
        "1",
        &["--role-cmd", &bridge("--max-rotor-thrust-n 1.2")],
    );
    let plant = &s["loop"]["processes"]["plant"];
    let saturated = plant["saturated_samples"].as_u64().expect("counted");
    let completed = plant["cycles_completed"].as_u64().expect("counted");
    assert!(completed > 100 && saturated >= completed - 1, "{plant}");
    // The supervisor counts them from the measurements themselves.
    assert_eq!(
        s["loop"]["measurements_saturated"].as_u64(),
        Some(saturated),
        "{s}"
    );
    assert_no_resources_left(&s);
}

#[test]
fn a_killed_bridge_is_a_death_and_its_emulator_goes_with_it() {
    let _serial = serial();
    let scratch = Scratch::new("mavlink-killed");
    assert_killed_plant_is_a_death(&scratch, &bridge(""));
    // The emulator dies with its bridge (PR_SET_PDEATHSIG), at once.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
    while emulators_alive() > 0 && std::time::Instant::now() < deadline {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    assert_eq!(
        emulators_alive(),
        0,
        "the emulator outlived its killed bridge"
    );

    // Its controller killed: the bridge levels the vehicle over the link.
    assert_plant_levels_without_its_controller(&scratch, &bridge(""));
}

#[test]
fn a_vehicle_that_never_answers_ends_the_bridge_with_a_report_that_says_so() {
    let _serial = serial();
    let scratch = Scratch::new("mavlink-silent");
    // A bound socket that never answers: the bridge's first sample waits for nothing.
    let silent = std::net::UdpSocket::bind("127.0.0.1:0").expect("bind");
    let address = silent.local_addr().expect("address");
    let (code, s) = run_paper_without_miss_failsafe(
        &scratch,
        "silent",
        "2",
        &["--role-cmd", &bridge(&format!("--vehicle {address}"))],
    );
    assert_eq!(code, Some(4), "{s}");
    let plant = &s["loop"]["processes"]["plant"];
    assert_eq!(plant["end"], "error", "{plant}");
    let error = plant["error"].as_str().expect("the error");
    assert!(
        error.contains(&format!("MAVLink over UDP to {address} did not answer"))
            && error.contains("--answer-timeout-ms"),
        "{error}"
    );
    assert_no_resources_left(&s);
}
