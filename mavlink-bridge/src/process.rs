//! `mavlink-bridge`: the plant role as a bridge to a vehicle over MAVLink.
//!
//! Started by the supervisor in the plant's place
//! (`supervisor run --role-cmd plant='mavlink-bridge ...'`), it flies the plant role's
//! loop ([`plant::process::fly`]: the same ticks, faults, failsafe and report as the
//! simulated plant) around a [`MavlinkVehicle`]. `--vehicle ADDR` talks to a vehicle
//! at a UDP address; `--vehicle emulator` (the default) first starts the
//! `vehicle-emulator` program beside this one, for the run's own scenario, and talks to
//! it over loopback.

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::Duration;

use anyhow::Context;
use bus::{apply_scheduling, Mode, Role};
use clap::Parser;
use plant::process::{fly, LoopPlan, PlantRoleArgs, PlantScenario};
use quadloop_core::RigidBodyState;

use crate::mixer::MotorMixer;
use crate::vehicle::{MavlinkVehicle, VehicleModel};
use crate::wire::Link;

/// The system id the bridge sends as (a ground station's, by MAVLink's convention).
const BRIDGE_SYSTEM_ID: u8 = 255;

/// The rotors of the vehicle the bridge mixes for, shared with `vehicle-emulator`.
#[derive(clap::Args, Debug, Clone, Copy)]
pub struct RotorArgs {
    /// The rotors' drag-to-thrust ratio (yaw torque per newton of thrust), m.
    #[arg(long, default_value = "0.016")]
    pub rotor_drag_m: f64,
    /// Each rotor's largest thrust, N (its smallest is 0).
    #[arg(long, default_value = "3.0")]
    pub max_rotor_thrust_n: f64,
}

impl RotorArgs {
    pub fn mixer(&self) -> anyhow::Result<MotorMixer> {
        MotorMixer::new(self.rotor_drag_m, self.max_rotor_thrust_n).map_err(|e| {
            let flag = if e.field == "kappa_m" {
                "--rotor-drag-m"
            } else {
                "--max-rotor-thrust-n"
            };
            anyhow::anyhow!("{flag}: {e}")
        })
    }
}

#[derive(Parser)]
#[command(
    name = "mavlink-bridge",
    about = "The plant role as a bridge to a vehicle over MAVLink (HIL_ACTUATOR_CONTROLS out, ODOMETRY in, lockstep)."
)]
struct Args {
    #[command(flatten)]
    role: PlantRoleArgs,
    /// The vehicle: `emulator` starts the vehicle-emulator program beside this one for
    /// the run's scenario; otherwise its UDP address, e.g. 192.168.1.10:14560.
    #[arg(long, default_value = "emulator")]
    vehicle: String,
    /// This end's UDP address (port 0: any free port).
    #[arg(long, default_value = "0.0.0.0:0")]
    bind: SocketAddr,
    #[command(flatten)]
    rotors: RotorArgs,
    /// How long the vehicle has to answer each actuator message with its ODOMETRY, ms.
    #[arg(long, default_value = "20")]
    answer_timeout_ms: u64,
}

/// The emulator this bridge started: stopped with the bridge.
struct EmulatorChild(Child);

impl Drop for EmulatorChild {
    fn drop(&mut self) {
        // Already gone is fine: the bridge only makes sure it does not outlive it.
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts `vehicle-emulator` (beside this executable) for `scenario` on loopback and
/// returns it with the address it listens on.
fn start_emulator(
    scenario: &std::path::Path,
    rotors: &RotorArgs,
) -> anyhow::Result<(EmulatorChild, SocketAddr)> {
    let program: PathBuf = std::env::current_exe()
        .context("finding this executable's folder")?
        .with_file_name("vehicle-emulator");
    let mut command = Command::new(&program);
    command
        .arg("--scenario")
        .arg(scenario)
        .args(["--bind", "127.0.0.1:0"])
        .arg(format!("--rotor-drag-m={}", rotors.rotor_drag_m))
        .arg(format!(
            "--max-rotor-thrust-n={}",
            rotors.max_rotor_thrust_n
        ))
        .stdout(Stdio::piped());
    // SAFETY: prctl is async-signal-safe and touches only the child being created. The
    // emulator ends when the bridge does, even a bridge killed with SIGKILL.
    unsafe {
        command.pre_exec(|| {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let mut child = command
        .spawn()
        .with_context(|| format!("starting {}", program.display()))?;
    let stdout = child
        .stdout
        .take()
        .context("the emulator's standard output")?;
    let child = EmulatorChild(child);
    // Its first line says where it listens; it inherits the bridge's core and priority.
    let mut line = String::new();
    BufReader::new(stdout)
        .read_line(&mut line)
        .context("reading the emulator's address")?;
    let address = line
        .trim()
        .strip_prefix("vehicle-emulator: listening on ")
        .with_context(|| {
            format!(
                "{} did not say where it listens (its error is above): {:?}",
                program.display(),
                line.trim()
            )
        })?;
    let address = address
        .parse()
        .with_context(|| format!("the emulator's address {address:?}"))?;
    Ok((child, address))
}

fn run() -> anyhow::Result<ExitCode> {
    let args = Args::parse();
    let process = &args.role.process;
    let scheduling = apply_scheduling(Role::Plant.as_str(), process.core, process.rt_priority);
    let scenario = PlantScenario::read(process)?;
    let plan = LoopPlan::new(&args.role, &scenario.resolved)?;
    anyhow::ensure!(
        args.answer_timeout_ms > 0,
        "--answer-timeout-ms = 0: must be at least 1 ms"
    );
    let mixer = args.rotors.mixer()?;
    let (emulator, peer, describe) = if args.vehicle == "emulator" {
        let (child, address) = start_emulator(&process.scenario, &args.rotors)?;
        let describe = format!("MAVLink over UDP to the vehicle emulator at {address}");
        (Some(child), address, describe)
    } else {
        let address: SocketAddr = args.vehicle.parse().map_err(|e| {
            anyhow::anyhow!(
                "--vehicle = {:?}: {e}; expected `emulator` or a UDP address such as 127.0.0.1:14560",
                args.vehicle
            )
        })?;
        (None, address, format!("MAVLink over UDP to {address}"))
    };
    let bind = if emulator.is_some() {
        SocketAddr::from(([127, 0, 0, 1], 0))
    } else {
        args.bind
    };
    let link = Link::new(bind, Some(peer), BRIDGE_SYSTEM_ID)
        .with_context(|| format!("binding UDP {bind}"))?;
    let mut start = RigidBodyState::at_rest(scenario.resolved.initial_position_m).to_array();
    start[8] = scenario.plant.initial_yaw_rad;
    let model = VehicleModel {
        params: scenario.plant.true_params(&scenario.vehicle),
        mixer,
        yaw_hold: scenario.plant.yaw_hold,
        follow_thrust_profile: scenario.plant.follow_thrust_profile,
    };
    let vehicle = MavlinkVehicle::new(
        link,
        describe,
        model,
        start,
        process.mode == Mode::Lockstep,
        Duration::from_millis(args.answer_timeout_ms),
    );
    let code = fly(process, scheduling, vehicle, plan);
    drop(emulator);
    code
}

/// The process's entry point (the `mavlink-bridge` executable is this function).
pub fn main() -> ExitCode {
    bus::process_main(Role::Plant, run)
}
