//! `vehicle-emulator`: a vehicle behind MAVLink for the bridge to fly, as a separate
//! program on a real UDP socket. It answers every `HIL_ACTUATOR_CONTROLS` with the
//! `ODOMETRY` of that time ([`crate::emulator::VehicleEmulator`]), and runs until it
//! is stopped.

use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use mavlink::dialects::common::MavMessage;
use plant::PlantConfig;
use quadloop_core::{config_file, ResolvedRun, RigidBodyState, VehicleParams};
use serde::Deserialize;

use crate::emulator::VehicleEmulator;
use crate::process::RotorArgs;
use crate::wire::{odometry, rotor_outputs, Link};

/// The vehicle's system id.
const VEHICLE_SYSTEM_ID: u8 = 1;

/// How many refused messages are told on stderr (the rest are only counted).
const REFUSALS_TOLD: u64 = 5;

#[derive(Parser)]
#[command(
    name = "vehicle-emulator",
    about = "A quadrotor behind MAVLink: integrates the model of docs/paper.md under HIL_ACTUATOR_CONTROLS and answers each with ODOMETRY (lockstep)."
)]
struct Args {
    /// A scenario file: its [vehicle] and [plant] are the vehicle, its [resolved] (if
    /// any) the start and the integration step. Without one: the AR-Drone at rest at
    /// the origin.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Where to listen (port 0: any free port; the first line of output says which).
    #[arg(long, default_value = "127.0.0.1:14560")]
    bind: SocketAddr,
    #[command(flatten)]
    rotors: RotorArgs,
}

/// What the emulator reads of a scenario file.
#[derive(Deserialize)]
struct EmulatorScenario {
    vehicle: VehicleParams,
    #[serde(default)]
    plant: PlantConfig,
    #[serde(default, deserialize_with = "deserialize_resolved")]
    resolved: Option<ResolvedRun>,
}

fn deserialize_resolved<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<Option<ResolvedRun>, D::Error> {
    ResolvedRun::deserialize_checked(d).map(Some)
}

fn emulator(args: &Args) -> anyhow::Result<VehicleEmulator> {
    let scenario = match &args.scenario {
        Some(path) => config_file::read(path)?,
        None => EmulatorScenario {
            vehicle: VehicleParams::AR_DRONE,
            plant: PlantConfig::default(),
            resolved: None,
        },
    };
    let plant = &scenario.plant;
    let mut errors = quadloop_core::field::FieldErrors::default();
    plant.validate(&mut errors);
    errors.into_result().map_err(|e| anyhow::anyhow!("{e}"))?;
    // Its ODOMETRY is its true state, which the bridge also publishes as the run's truth.
    anyhow::ensure!(
        plant.noise.std_m == 0.0,
        "plant.noise.std_m = {}: the emulator sends its true state, which is also the run's \
         truth, so it adds no noise; expected 0",
        plant.noise.std_m
    );
    let (position, max_step_s) = match &scenario.resolved {
        Some(r) => (
            r.initial_position_m,
            r.period_s() / f64::from(plant.substeps),
        ),
        None => ([0.0; 3], 1e-3),
    };
    let mut start = RigidBodyState::at_rest(position).to_array();
    start[8] = plant.initial_yaw_rad;
    Ok(VehicleEmulator::new(
        plant.true_params(&scenario.vehicle),
        args.rotors.mixer()?,
        start,
        max_step_s,
    ))
}

fn run() -> anyhow::Result<ExitCode> {
    let args = Args::parse();
    let mut vehicle = emulator(&args)?;
    let mut link = Link::new(args.bind, None, VEHICLE_SYSTEM_ID)
        .with_context(|| format!("binding UDP {}", args.bind))?;
    let address = link.local_addr()?;
    let mut stdout = std::io::stdout();
    writeln!(stdout, "vehicle-emulator: listening on {address}")?;
    stdout.flush()?;
    let mut refused = 0u64;
    let mut refuse = |why: String| {
        refused += 1;
        if refused <= REFUSALS_TOLD {
            eprintln!("vehicle-emulator: refused: {why}");
        }
    };
    loop {
        let message = match link.receive(None) {
            Ok(Some(m)) => m,
            Ok(None) => continue,
            Err(e) if e.kind() == std::io::ErrorKind::InvalidData => {
                refuse(format!("a datagram that is not MAVLink v2: {e}"));
                continue;
            }
            Err(e) => return Err(e).context("receiving"),
        };
        let MavMessage::HIL_ACTUATOR_CONTROLS(controls) = message else {
            continue;
        };
        let state = rotor_outputs(&controls)
            .map_err(|e| e.to_string())
            .and_then(|u| {
                vehicle
                    .actuate(controls.time_usec, &u)
                    .map_err(|e| e.to_string())
            });
        match state {
            Ok(s) => link.send(&odometry(controls.time_usec, &s))?,
            Err(why) => refuse(why),
        }
    }
}

/// The process's entry point (the `vehicle-emulator` executable is this function).
pub fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("vehicle-emulator: error: {e:#}");
            ExitCode::from(1)
        }
    }
}
