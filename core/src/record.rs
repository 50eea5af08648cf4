//! One row of a run's record: what `trajectory.csv` holds and what the figures draw
//! (the supervisor records it, the `figures` crate draws it).
//!
//! Rows are written once per control cycle into a buffer allocated before the run,
//! so recording never allocates on the loop's path.

/// The vehicle's truth, the observer's estimate and the reference at one sample time.
///
/// Angles are radians in the paper's order: `theta` (pitch), `phi` (roll), `psi` (yaw).
/// The estimate and the reference carry pitch and roll only: they come out of the
/// flatness map, which assumes zero yaw.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct TrajectoryRow {
    /// Physical sample time, s.
    pub t: f64,
    /// True position `[x, y, z]`, m.
    pub position: [f64; 3],
    /// True velocity, m/s.
    pub velocity: [f64; 3],
    /// True attitude `[theta, phi, psi]`, rad.
    pub attitude: [f64; 3],
    /// True attitude rates `[theta_dot, phi_dot, psi_dot]`, rad/s.
    pub attitude_rate: [f64; 3],
    /// Reference position, m.
    pub position_ref: [f64; 3],
    /// Reference velocity, m/s.
    pub velocity_ref: [f64; 3],
    /// Reference attitude `[theta, phi]` from the flatness map of the reference, rad.
    pub attitude_ref: [f64; 2],
    /// Reference attitude rates `[theta_dot, phi_dot]`, rad/s.
    pub attitude_rate_ref: [f64; 2],
    /// Estimated position (observer chain component 1), m.
    pub position_hat: [f64; 3],
    /// Estimated velocity (chain component 2), m/s.
    pub velocity_hat: [f64; 3],
    /// Attitude `[theta, phi]` from the flatness map of the estimate, rad.
    pub attitude_hat: [f64; 2],
    /// Attitude rates `[theta_dot, phi_dot]` from the flatness map of the estimate, rad/s.
    pub attitude_rate_hat: [f64; 2],
    /// Inputs applied over the following period `[tau1, tau2, tau3, tau4]` (N, N, N, N m).
    pub inputs: [f64; 4],
}
