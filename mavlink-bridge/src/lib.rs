//! The plant role as a bridge to a vehicle over MAVLink (issue 15): what it computes
//! between the loop's frames and a vehicle's messages, as pure library code. The motor
//! mixer turns the controller's inputs into rotor thrusts within their limits and
//! says which saturated ([`mixer`]); [`ned`] converts the model's state to MAVLink's
//! frames (NED world, FRD body) and back. The bridge process and the vehicle emulator
//! it is tested against build on these.

pub mod mixer;
pub mod ned;

pub use mixer::{MixerError, MotorMixer, RotorThrusts, SaturationBits};
pub use ned::{from_ned, to_ned, GimbalLock, NedState};
