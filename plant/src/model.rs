//! The full quadrotor model, eqs (1)-(6) of the paper.
//!
//! State order: `[x, y, z, xd, yd, zd, theta, phi, psi, thetad, phid, psid]`
//! (theta pitch, phi roll, psi yaw). Inputs `[tau1, tau2, tau3, tau4]`.
//! The gyroscopic terms follow Euler's equations (docs/paper.md, Gyroscopic signs):
//! `Iy thetadd = (Iz - Ix) phid psid + l tau2`, `Ix phidd = (Iy - Iz) thetad psid + l tau3`,
//! `Iz psidd = (Ix - Iy) phid thetad + tau4`.

use quadloop_core::VehicleParams;
use serde::{Deserialize, Serialize};

/// Time derivative of the state under inputs `tau`.
pub fn derivative(x: &[f64; 12], tau: &[f64; 4], p: &VehicleParams) -> [f64; 12] {
    let (s_th, c_th) = x[6].sin_cos();
    let (s_ph, c_ph) = x[7].sin_cos();
    let (s_ps, c_ps) = x[8].sin_cos();
    let (thd, phd, psd) = (x[9], x[10], x[11]);
    let f = tau[0] / p.mass_kg;
    let (ix, iy, iz, l) = (p.ix_kgm2, p.iy_kgm2, p.iz_kgm2, p.arm_m);
    [
        x[3],
        x[4],
        x[5],
        f * (c_ps * s_th * c_ph + s_ps * s_ph),
        f * (s_ps * s_th * c_ph - c_ps * s_ph),
        f * c_th * c_ph - p.gravity_mps2,
        thd,
        phd,
        psd,
        phd * psd * (iz - ix) / iy + l / iy * tau[1],
        thd * psd * (iy - iz) / ix + l / ix * tau[2],
        phd * thd * (ix - iy) / iz + tau[3] / iz,
    ]
}

/// The true flat chain `[position, velocity, acceleration, jerk]` of a state under
/// thrust `tau1` changing at `tau1_dot`, for any yaw: the quantity the observer
/// estimates, for evaluation. With `q(theta, phi, psi)` the thrust direction of eqs
/// (1)-(3), acceleration is `f q - g e3` and jerk `f_dot q + f dq/dt`.
pub fn flat_truth(
    x: &[f64; 12],
    tau1: f64,
    tau1_dot: f64,
    p: &VehicleParams,
) -> quadloop_core::FlatState {
    let (s_th, c_th) = x[6].sin_cos();
    let (s_ph, c_ph) = x[7].sin_cos();
    let (s_ps, c_ps) = x[8].sin_cos();
    let (thd, phd, psd) = (x[9], x[10], x[11]);
    let q = [
        c_ps * s_th * c_ph + s_ps * s_ph,
        s_ps * s_th * c_ph - c_ps * s_ph,
        c_th * c_ph,
    ];
    let q_th = [c_ps * c_th * c_ph, s_ps * c_th * c_ph, -s_th * c_ph];
    let q_ph = [
        -c_ps * s_th * s_ph + s_ps * c_ph,
        -s_ps * s_th * s_ph - c_ps * c_ph,
        -c_th * s_ph,
    ];
    let q_ps = [
        -s_ps * s_th * c_ph + c_ps * s_ph,
        c_ps * s_th * c_ph + s_ps * s_ph,
        0.0,
    ];
    let (f, f_dot) = (tau1 / p.mass_kg, tau1_dot / p.mass_kg);
    let mut out = quadloop_core::FlatState::default();
    for i in 0..3 {
        let gravity = if i == 2 { p.gravity_mps2 } else { 0.0 };
        out.axes[i] = [
            x[i],
            x[i + 3],
            f * q[i] - gravity,
            f_dot * q[i] + f * (q_th[i] * thd + q_ph[i] * phd + q_ps[i] * psd),
        ];
    }
    out
}

/// The vehicle's onboard yaw loop: `tau4 = -kp psi - kd psid`, holding yaw at zero, the
/// value the controller's reduced model assumes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct YawHold {
    pub kp_nm_per_rad: f64,
    pub kd_nms_per_rad: f64,
}

impl Default for YawHold {
    /// Critically damped at 10 rad/s for the AR-Drone's `Iz = 0.006 kg m^2`.
    fn default() -> Self {
        Self {
            kp_nm_per_rad: 0.6,
            kd_nms_per_rad: 0.12,
        }
    }
}

impl YawHold {
    pub fn torque(&self, x: &[f64; 12]) -> f64 {
        -self.kp_nm_per_rad * x[8] - self.kd_nms_per_rad * x[11]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadloop_core::integrate::rk4_step;

    /// A torque-free body with three distinct inertias conserves its rotational energy
    /// and the magnitude of its angular momentum: this fixes the gyroscopic signs.
    #[test]
    fn torque_free_rotation_conserves_energy_and_momentum() {
        let p = VehicleParams {
            ix_kgm2: 0.003,
            iy_kgm2: 0.004,
            iz_kgm2: 0.007,
            ..VehicleParams::AR_DRONE
        };
        let mut x = [0.0; 12];
        x[9] = 0.3; // thetad (about y)
        x[10] = 2.0; // phid (about x)
        x[11] = 0.7; // psid (about z)
        let invariants = |x: &[f64; 12]| {
            let (wy, wx, wz) = (x[9], x[10], x[11]);
            let energy = p.ix_kgm2 * wx * wx + p.iy_kgm2 * wy * wy + p.iz_kgm2 * wz * wz;
            let momentum =
                (p.ix_kgm2 * wx).powi(2) + (p.iy_kgm2 * wy).powi(2) + (p.iz_kgm2 * wz).powi(2);
            (energy, momentum)
        };
        let (e0, m0) = invariants(&x);
        // Zero thrust: free fall, no torque.
        for i in 0..2000 {
            x = rk4_step(&x, i as f64 * 1e-3, 1e-3, |_, s| {
                derivative(s, &[0.0; 4], &p)
            });
        }
        let (e1, m1) = invariants(&x);
        assert!((e1 / e0 - 1.0).abs() < 1e-9, "energy {e0} -> {e1}");
        assert!((m1 / m0 - 1.0).abs() < 1e-9, "momentum {m0} -> {m1}");
        // The printed signs of eqs (5) and (6) would not conserve them.
        let mut y = [0.0; 12];
        y[9] = 0.3;
        y[10] = 2.0;
        y[11] = 0.7;
        let printed = |s: &[f64; 12]| {
            let mut d = derivative(s, &[0.0; 4], &p);
            d[10] = s[9] * s[11] * (p.iz_kgm2 - p.iy_kgm2) / p.ix_kgm2;
            d[11] = s[10] * s[9] * (p.iy_kgm2 - p.ix_kgm2) / p.iz_kgm2;
            d
        };
        for i in 0..2000 {
            y = rk4_step(&y, i as f64 * 1e-3, 1e-3, |_, s| printed(s));
        }
        let (e2, _) = invariants(&y);
        assert!(
            (e2 / e0 - 1.0).abs() > 1e-3,
            "printed signs conserve energy?"
        );
    }

    #[test]
    fn flat_truth_matches_the_model_and_its_finite_differences() {
        let p = VehicleParams::AR_DRONE;
        let x = [
            0.1, -0.2, 0.3, 0.4, -0.5, 0.6, 0.2, -0.3, 0.7, 0.5, -0.4, 0.9,
        ];
        let (tau1, tau1_dot) = (4.5, 1.5);
        let tau = [tau1, 0.01, -0.02, 0.003];
        let chain = flat_truth(&x, tau1, tau1_dot, &p);
        let d = derivative(&x, &tau, &p);
        let delta = 1e-6;
        let along = |sign: f64| {
            let mut y = x;
            for i in 0..12 {
                y[i] += sign * delta * d[i];
            }
            let dtau = [tau1 + sign * delta * tau1_dot, tau[1], tau[2], tau[3]];
            derivative(&y, &dtau, &p)
        };
        let (hi, lo) = (along(1.0), along(-1.0));
        for i in 0..3 {
            assert!((chain.axes[i][2] - d[3 + i]).abs() < 1e-12);
            let jerk_fd = (hi[3 + i] - lo[3 + i]) / (2.0 * delta);
            assert!((chain.axes[i][3] - jerk_fd).abs() < 1e-6, "axis {i}");
        }
    }

    #[test]
    fn zero_yaw_reduces_to_the_controller_model() {
        // eqs (7)-(11) with psi = 0, psid = 0.
        let p = VehicleParams::AR_DRONE;
        let mut x = [0.0; 12];
        x[6] = 0.2;
        x[7] = -0.3;
        x[9] = 0.5;
        x[10] = 0.4;
        let tau = [5.0, 0.01, -0.02, 0.0];
        let d = derivative(&x, &tau, &p);
        let f = tau[0] / p.mass_kg;
        assert!((d[3] - f * 0.2f64.sin() * 0.3f64.cos()).abs() < 1e-12);
        assert!((d[4] + f * (-0.3f64).sin()).abs() < 1e-12);
        assert!((d[5] - (f * 0.2f64.cos() * 0.3f64.cos() - 9.81)).abs() < 1e-12);
        assert!((d[9] - p.arm_m / p.iy_kgm2 * 0.01).abs() < 1e-12);
        assert!((d[10] + p.arm_m / p.ix_kgm2 * 0.02).abs() < 1e-12);
        assert_eq!(d[11], 0.0);
    }
}
