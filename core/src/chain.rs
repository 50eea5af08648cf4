//! States the processes exchange: the rigid body's truth and the flat chains.

/// Full rigid-body state of the vehicle, in the paper's variables.
///
/// Angles follow the paper: `theta` is pitch, `phi` roll, `psi` yaw (rad).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RigidBodyState {
    /// `[x, y, z]`, m (z up).
    pub position: [f64; 3],
    /// `[xd, yd, zd]`, m/s.
    pub velocity: [f64; 3],
    /// `[theta, phi, psi]`, rad.
    pub attitude: [f64; 3],
    /// `[theta_dot, phi_dot, psi_dot]`, rad/s.
    pub attitude_rate: [f64; 3],
}

impl RigidBodyState {
    /// Packs the state as `[position, velocity, attitude, attitude_rate]`.
    pub fn to_array(&self) -> [f64; 12] {
        let mut out = [0.0; 12];
        out[0..3].copy_from_slice(&self.position);
        out[3..6].copy_from_slice(&self.velocity);
        out[6..9].copy_from_slice(&self.attitude);
        out[9..12].copy_from_slice(&self.attitude_rate);
        out
    }

    /// Inverse of [`RigidBodyState::to_array`].
    pub fn from_array(a: &[f64; 12]) -> Self {
        Self {
            position: [a[0], a[1], a[2]],
            velocity: [a[3], a[4], a[5]],
            attitude: [a[6], a[7], a[8]],
            attitude_rate: [a[9], a[10], a[11]],
        }
    }

    /// A vehicle at rest, level, at `position`.
    pub fn at_rest(position: [f64; 3]) -> Self {
        Self {
            position,
            ..Self::default()
        }
    }

    pub fn is_finite(&self) -> bool {
        self.to_array().iter().all(|v| v.is_finite())
    }
}

/// The three flat chains `[position, velocity, acceleration, jerk]` for x, y and z:
/// the state of the exactly linearized system (three chains of four integrators).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FlatState {
    /// `axes[i][k]` is the k-th time derivative of flat output i.
    pub axes: [[f64; 4]; 3],
}

impl FlatState {
    /// The k-th derivative of all three flat outputs (0 = position .. 3 = jerk).
    pub fn derivative(&self, k: usize) -> [f64; 3] {
        [self.axes[0][k], self.axes[1][k], self.axes[2][k]]
    }

    /// A state at rest at `position`.
    pub fn at_rest(position: [f64; 3]) -> Self {
        let mut s = Self::default();
        for (axis, p) in s.axes.iter_mut().zip(position) {
            axis[0] = p;
        }
        s
    }

    pub fn is_finite(&self) -> bool {
        self.axes.iter().flatten().all(|v| v.is_finite())
    }
}

/// A reference sample: each flat output with its derivatives up to snap.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FlatReference {
    /// `axes[i][k]` is the k-th time derivative (0..=4) of reference output i.
    pub axes: [[f64; 5]; 3],
}

impl FlatReference {
    /// The k-th derivative of all three outputs (0 = position .. 4 = snap).
    pub fn derivative(&self, k: usize) -> [f64; 3] {
        [self.axes[0][k], self.axes[1][k], self.axes[2][k]]
    }

    /// The chain part (position to jerk) of the reference, as a flat state.
    pub fn chain(&self) -> FlatState {
        let mut s = FlatState::default();
        for (dst, src) in s.axes.iter_mut().zip(&self.axes) {
            dst.copy_from_slice(&src[..4]);
        }
        s
    }
}

/// What the controller commands for one period: the thrust's polynomial profile over the
/// period (the dynamic compensator's state and input) and the pitch and roll torques.
///
/// The thrust applied `dt` seconds into the period is
/// `tau1 + tau1_dot dt + tau1_ddot dt^2 / 2`; a plant that cannot follow a profile
/// applies `tau1` alone.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ActuatorCommand {
    /// Total thrust at the start of the period, N.
    pub tau1: f64,
    /// Its rate, N/s.
    pub tau1_dot: f64,
    /// Its second derivative, the linearizing input, N/s^2.
    pub tau1_ddot: f64,
    /// Pitch input of eq (10), `thetadd = (l / Iy) tau2`, N.
    pub tau2: f64,
    /// Roll input of eq (11), `phidd = (l / Ix) tau3`, N.
    pub tau3: f64,
}

impl ActuatorCommand {
    /// Constant thrust, no torque.
    pub fn hover(thrust_n: f64) -> Self {
        Self {
            tau1: thrust_n,
            ..Self::default()
        }
    }

    /// Thrust `dt` seconds into the period, N.
    pub fn thrust_at(&self, dt: f64) -> f64 {
        self.tau1 + dt * (self.tau1_dot + 0.5 * dt * self.tau1_ddot)
    }

    pub fn is_finite(&self) -> bool {
        [
            self.tau1,
            self.tau1_dot,
            self.tau1_ddot,
            self.tau2,
            self.tau3,
        ]
        .iter()
        .all(|v| v.is_finite())
    }
}
