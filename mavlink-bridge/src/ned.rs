//! The model's frames and MAVLink's, converted at the boundary.
//!
//! The model (docs/paper.md) flies in a world frame with z up; this crate names it
//! ENU (x east, y north, z up), its body frame FLU (x forward, y left, z up), and its
//! attitude the Z-Y-X Euler angles `psi` (yaw), `theta` (pitch), `phi` (roll):
//! `R_enu_flu = Rz(psi) Ry(theta) Rx(phi)`, whose third column is the model's thrust
//! direction. MAVLink and PX4 use NED (x north, y east, z down) and FRD bodies
//! (x forward, y right, z down). So
//!
//! ```text
//! p_ned = (y, x, -z)                R_ned_frd = T R_enu_flu B
//! T = [[0,1,0],[1,0,0],[0,0,-1]]    B = diag(1, -1, -1)
//! ```
//!
//! and the body rates are the model's Euler angle rates through the Z-Y-X kinematics,
//! `(p, q, r)` in FLU, `(p, -q, -r)` in FRD.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// A vehicle's state as MAVLink carries it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NedState {
    /// Position in NED, m.
    pub position_ned: [f64; 3],
    /// Velocity in NED, m/s.
    pub velocity_ned: [f64; 3],
    /// The FRD body's attitude in NED, `[w, x, y, z]`.
    pub attitude_q: [f64; 4],
    /// Body rates in FRD, rad/s.
    pub rates_frd: [f64; 3],
}

/// A state whose pitch is at +-90 degrees: its Euler rates are not defined.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("pitch {theta_rad} rad is at +-pi/2: the Z-Y-X Euler rates are not defined there")]
pub struct GimbalLock {
    pub theta_rad: f64,
}

fn enu_to_ned() -> Matrix3<f64> {
    Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0)
}

fn frd_to_flu() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0))
}

fn swap_to_ned(v: &[f64]) -> [f64; 3] {
    [v[1], v[0], -v[2]]
}

/// FLU body rates from the Z-Y-X Euler angles and their rates.
pub fn body_rates_flu(theta: f64, phi: f64, rates: [f64; 3]) -> [f64; 3] {
    let [theta_dot, phi_dot, psi_dot] = rates;
    let (s_th, c_th) = theta.sin_cos();
    let (s_ph, c_ph) = phi.sin_cos();
    [
        phi_dot - psi_dot * s_th,
        theta_dot * c_ph + psi_dot * s_ph * c_th,
        -theta_dot * s_ph + psi_dot * c_ph * c_th,
    ]
}

/// The Euler rates `[theta_dot, phi_dot, psi_dot]` from FLU body rates.
pub fn euler_rates(theta: f64, phi: f64, omega_flu: [f64; 3]) -> Result<[f64; 3], GimbalLock> {
    let (s_th, c_th) = theta.sin_cos();
    if c_th.abs() < 1e-9 {
        return Err(GimbalLock { theta_rad: theta });
    }
    let (s_ph, c_ph) = phi.sin_cos();
    let [p, q, r] = omega_flu;
    let turn = q * s_ph + r * c_ph;
    Ok([q * c_ph - r * s_ph, p + turn * s_th / c_th, turn / c_th])
}

/// The model's state `[x, y, z, xd, yd, zd, theta, phi, psi, thetad, phid, psid]` in
/// MAVLink's frames.
pub fn to_ned(x: &[f64; 12]) -> NedState {
    let (theta, phi, psi) = (x[6], x[7], x[8]);
    let r_enu_flu = Rotation3::from_euler_angles(phi, theta, psi);
    let r_ned_frd = enu_to_ned() * r_enu_flu.matrix() * frd_to_flu();
    // Closed form (nalgebra's `from_matrix` iterates, which suits a noisy matrix, not an
    // exact product of rotations).
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r_ned_frd));
    let [p, q_rate, r] = body_rates_flu(theta, phi, [x[9], x[10], x[11]]);
    NedState {
        position_ned: swap_to_ned(&x[0..3]),
        velocity_ned: swap_to_ned(&x[3..6]),
        attitude_q: [q.w, q.i, q.j, q.k],
        rates_frd: [p, -q_rate, -r],
    }
}

/// MAVLink's state in the model's frames and order.
pub fn from_ned(s: &NedState) -> Result<[f64; 12], GimbalLock> {
    let [w, i, j, k] = s.attitude_q;
    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, i, j, k));
    // T and B are their own inverses.
    let r_enu_flu = enu_to_ned() * q.to_rotation_matrix().matrix() * frd_to_flu();
    let (phi, theta, psi) = Rotation3::from_matrix_unchecked(r_enu_flu).euler_angles();
    let [p, q_frd, r_frd] = s.rates_frd;
    let [theta_dot, phi_dot, psi_dot] = euler_rates(theta, phi, [p, -q_frd, -r_frd])?;
    // NED to ENU is the same swap as ENU to NED.
    let position = swap_to_ned(&s.position_ned);
    let velocity = swap_to_ned(&s.velocity_ned);
    Ok([
        position[0],
        position[1],
        position[2],
        velocity[0],
        velocity[1],
        velocity[2],
        theta,
        phi,
        psi,
        theta_dot,
        phi_dot,
        psi_dot,
    ])
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// States away from gimbal lock, yaw in (-pi, pi) as `euler_angles` returns it.
    fn state() -> impl Strategy<Value = [f64; 12]> {
        (
            proptest::array::uniform6(-10.0..10.0f64),
            -1.4..1.4f64,
            -3.0..3.0f64,
            -3.1..3.1f64,
            proptest::array::uniform3(-5.0..5.0f64),
        )
            .prop_map(|(pv, theta, phi, psi, rates)| {
                [
                    pv[0], pv[1], pv[2], pv[3], pv[4], pv[5], theta, phi, psi, rates[0], rates[1],
                    rates[2],
                ]
            })
    }

    fn rotation_ned_frd(q: &[f64; 4]) -> Matrix3<f64> {
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]));
        *q.to_rotation_matrix().matrix()
    }

    proptest! {
        #[test]
        fn a_state_comes_back_from_mavlink_frames(x in state()) {
            let back = from_ned(&to_ned(&x)).expect("away from gimbal lock");
            for (i, (a, b)) in x.iter().zip(back.iter()).enumerate() {
                prop_assert!((a - b).abs() < 1e-9 * (1.0 + a.abs()), "component {}: {} vs {}", i, a, b);
            }
        }

        #[test]
        fn the_thrust_points_where_the_model_says_in_both_frames(x in state()) {
            let (theta, phi, psi) = (x[6], x[7], x[8]);
            // The model's thrust direction (docs/bridge.md, the model's xdd, ydd, zdd).
            let thrust_enu = [
                psi.cos() * theta.sin() * phi.cos() + psi.sin() * phi.sin(),
                psi.sin() * theta.sin() * phi.cos() - psi.cos() * phi.sin(),
                theta.cos() * phi.cos(),
            ];
            // In FRD the rotors push along -z.
            let r = rotation_ned_frd(&to_ned(&x).attitude_q);
            let thrust_ned = r * Vector3::new(0.0, 0.0, -1.0);
            let expected = swap_to_ned(&thrust_enu);
            for i in 0..3 {
                prop_assert!((thrust_ned[i] - expected[i]).abs() < 1e-12);
            }
        }

        #[test]
        fn the_body_rates_are_the_attitudes_derivative_by_finite_differences(x in state()) {
            // R(t +- h) from the Euler angles moved by their rates; the FRD body rate
            // is vee(R^T dR/dt).
            let h = 1e-6;
            let at = |dt: f64| {
                let mut y = x;
                y[6] += x[9] * dt;
                y[7] += x[10] * dt;
                y[8] += x[11] * dt;
                rotation_ned_frd(&to_ned(&y).attitude_q)
            };
            let r = at(0.0);
            let skew = r.transpose() * (at(h) - at(-h)) / (2.0 * h);
            let omega = [skew[(2, 1)], skew[(0, 2)], skew[(1, 0)]];
            let rates = to_ned(&x).rates_frd;
            for i in 0..3 {
                prop_assert!((omega[i] - rates[i]).abs() < 1e-5 * (1.0 + rates[i].abs()), "{:?} vs {:?}", omega, rates);
            }
        }
    }

    #[test]
    fn level_at_rest_is_the_identity_turned_upside_down() {
        let mut x = [0.0; 12];
        x[0] = 1.0; // 1 m east
        x[2] = 2.0; // 2 m up
        let s = to_ned(&x);
        assert_eq!(s.position_ned, [0.0, 1.0, -2.0]);
        // Level, facing east (yaw 0 in ENU): in NED the body's x points east, z down.
        let r = rotation_ned_frd(&s.attitude_q);
        let forward = r * Vector3::x();
        assert!(
            (forward - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-12,
            "{forward}"
        );
        let down = r * Vector3::z();
        assert!(
            (down - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-12,
            "{down}"
        );
    }

    #[test]
    fn pitch_at_ninety_degrees_is_refused_by_name() {
        let e = euler_rates(std::f64::consts::FRAC_PI_2, 0.0, [0.0, 1.0, 0.0]).expect_err("lock");
        assert!(e.to_string().contains("pitch"), "{e}");
    }
}
