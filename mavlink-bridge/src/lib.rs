//! The plant role as a bridge to a vehicle over MAVLink, and a vehicle emulator to
//! fly it against. Pure library code first: the motor mixer turns the controller's
//! inputs into rotor thrusts within their limits and says which saturated
//! ([`mixer`]); [`ned`] converts the model's state to MAVLink's frames (NED world, FRD
//! body) and back; [`wire`] builds and reads the two messages and carries them over
//! UDP; [`emulator`] is the vehicle behind them. Then the two processes:
//! [`process`] (`mavlink-bridge`, the plant role's loop around a [`MavlinkVehicle`])
//! and [`emulator_process`] (`vehicle-emulator`).

pub mod emulator;
pub mod emulator_process;
pub mod mixer;
pub mod ned;
pub mod process;
pub mod vehicle;
pub mod wire;

pub use emulator::{ActuateError, VehicleEmulator};
pub use mixer::{MixerError, MotorMixer, RotorThrusts, SaturationBits};
pub use ned::{from_ned, to_ned, GimbalLock, NedState};
pub use vehicle::{MavlinkVehicle, VehicleModel};
pub use wire::{Link, WireError};
