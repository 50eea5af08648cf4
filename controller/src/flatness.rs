//! The flatness map (docs/paper.md, The flatness map) and its inverse, with the reduced
//! model's zero yaw.
//!
//! From the flat chain's acceleration `a` and jerk `j`, with `a_g = (ax, ay, az + g)`:
//! `theta = atan2(ax, az + g)`, `phi = atan2(-ay, sqrt(ax^2 + (az + g)^2))`
//! (the same as `asin(-ay / |a_g|)`, better conditioned), specific thrust `f = |a_g|`,
//! and their rates by the chain rule.

use quadloop_core::{FlatState, RigidBodyState};

use crate::ControlError;

/// Attitude, its rate and the specific thrust that realize a flat acceleration and jerk.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FlatAttitude {
    /// Pitch, rad.
    pub theta: f64,
    /// Roll, rad.
    pub phi: f64,
    pub theta_dot: f64,
    pub phi_dot: f64,
    /// Specific thrust `tau1 / m`, m/s^2.
    pub f: f64,
    /// Its rate, m/s^3.
    pub f_dot: f64,
}

/// Where the flatness map is trusted: away from zero thrust and from tilts near 90
/// degrees, where `B` turns singular (`det B ~ tau1^2 cos(phi)`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeasibleSet {
    /// Smallest specific thrust accepted, m/s^2.
    pub min_specific_thrust: f64,
    /// Largest tilt `acos(cos theta cos phi)` accepted, rad (below pi / 2).
    pub max_tilt_rad: f64,
}

/// The unit thrust direction `r(theta, phi) = (sin th cos ph, -sin ph, cos th cos ph)` and
/// its partial derivatives: everything the snap equation needs.
#[derive(Debug, Clone, Copy)]
pub struct ThrustDirection {
    pub r: [f64; 3],
    pub r_th: [f64; 3],
    pub r_ph: [f64; 3],
    pub r_thth: [f64; 3],
    pub r_thph: [f64; 3],
    pub r_phph: [f64; 3],
    pub cos_phi: f64,
}

impl ThrustDirection {
    pub fn new(theta: f64, phi: f64) -> Self {
        let (st, ct) = theta.sin_cos();
        let (sp, cp) = phi.sin_cos();
        Self {
            r: [st * cp, -sp, ct * cp],
            r_th: [ct * cp, 0.0, -st * cp],
            r_ph: [-st * sp, -cp, -ct * sp],
            r_thth: [-st * cp, 0.0, -ct * cp],
            r_thph: [-ct * sp, 0.0, st * sp],
            r_phph: [-st * cp, sp, -ct * cp],
            cos_phi: cp,
        }
    }
}

/// Attitude and thrust from the flat acceleration and jerk.
pub fn attitude_from_flat(
    acc: [f64; 3],
    jerk: [f64; 3],
    gravity: f64,
    feasible: &FeasibleSet,
) -> Result<FlatAttitude, ControlError> {
    let (ax, ay, az) = (acc[0], acc[1], acc[2] + gravity);
    let (jx, jy, jz) = (jerk[0], jerk[1], jerk[2]);
    let rho2 = ax * ax + az * az;
    let f2 = rho2 + ay * ay;
    let f = f2.sqrt();
    if !(f >= feasible.min_specific_thrust) {
        return Err(ControlError::ThrustTooLow {
            specific_thrust: f,
            minimum: feasible.min_specific_thrust,
        });
    }
    let cos_tilt = az / f;
    if !(cos_tilt >= feasible.max_tilt_rad.cos()) {
        return Err(ControlError::TiltTooLarge {
            tilt_rad: cos_tilt.clamp(-1.0, 1.0).acos(),
            maximum_rad: feasible.max_tilt_rad,
        });
    }
    // cos(tilt) = cos th cos ph > 0 here, so rho = f cos(phi) > 0.
    let rho = rho2.sqrt();
    let rho_dot = (ax * jx + az * jz) / rho;
    Ok(FlatAttitude {
        theta: ax.atan2(az),
        phi: (-ay).atan2(rho),
        theta_dot: (az * jx - ax * jz) / rho2,
        phi_dot: (ay * rho_dot - rho * jy) / f2,
        f,
        f_dot: (ax * jx + ay * jy + az * jz) / f,
    })
}

/// The flat chain state of a rigid body under thrust `tau1` with rate `tau1_dot`, for
/// the reduced model (yaw taken as zero).
pub fn flat_from_rigid_body(
    state: &RigidBodyState,
    tau1: f64,
    tau1_dot: f64,
    mass: f64,
    gravity: f64,
) -> FlatState {
    let [theta, phi, _] = state.attitude;
    let [theta_dot, phi_dot, _] = state.attitude_rate;
    let d = ThrustDirection::new(theta, phi);
    let (f, f_dot) = (tau1 / mass, tau1_dot / mass);
    let mut out = FlatState::default();
    for i in 0..3 {
        let acc = f * d.r[i] - if i == 2 { gravity } else { 0.0 };
        let jerk = f_dot * d.r[i] + f * (d.r_th[i] * theta_dot + d.r_ph[i] * phi_dot);
        out.axes[i] = [state.position[i], state.velocity[i], acc, jerk];
    }
    out
}
