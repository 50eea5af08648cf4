//! Shared foundations of quadloop.
//!
//! This crate holds the types and mathematics that more than one process needs:
//! the vehicle's physical parameters, the flat chain state (three chains of four
//! integrators), reference trajectories with analytic derivatives to 4th order,
//! Routh-Hurwitz checks for the gain polynomials, the observer's sampling choices
//! (its discretization, its interval policy), the field-level error type
//! every validation reports with, and the scenario file's shape as the processes read
//! it (the supervisor's resolved values included). It holds no process logic; its only
//! I/O is reading that file.

pub mod chain;
pub mod clock;
pub mod command_effects;
pub mod config_file;
pub mod field;
pub mod integrate;
pub mod observer_sampling;
pub mod outcome;
pub mod params;
pub mod polynomial;
pub mod record;
pub mod resolved;
pub mod trajectory;

pub use chain::{ActuatorCommand, FlatReference, FlatState, RigidBodyState};
pub use field::FieldError;
pub use params::VehicleParams;
pub use polynomial::{GainPolynomial, HurwitzFailure};
pub use resolved::ResolvedRun;
pub use trajectory::{Trajectory, TrajectorySpec};
