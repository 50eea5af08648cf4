//! The snap equation `sigma'''' = A + B U`, `U = [tau1_ddot, tau2, tau3]`, and its
//! inversion `U = B^-1 (v - A)` (docs/paper.md, The snap equation).

use nalgebra::{Matrix3, Vector3};
use quadloop_core::VehicleParams;

use crate::flatness::{FlatAttitude, ThrustDirection};
use crate::ControlError;

/// The affine snap map at one state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SnapAffine {
    pub a: Vector3<f64>,
    pub b: Matrix3<f64>,
}

fn v3(x: [f64; 3]) -> Vector3<f64> {
    Vector3::from(x)
}

/// `A` and `B` at attitude `att`, with the controller's nominal parameters.
pub fn snap_affine(att: &FlatAttitude, p: &VehicleParams) -> SnapAffine {
    let d = ThrustDirection::new(att.theta, att.phi);
    let (thd, phd) = (att.theta_dot, att.phi_dot);
    let a = 2.0 * att.f_dot * (v3(d.r_th) * thd + v3(d.r_ph) * phd)
        + att.f
            * (v3(d.r_thth) * (thd * thd)
                + v3(d.r_thph) * (2.0 * thd * phd)
                + v3(d.r_phph) * (phd * phd));
    let b = Matrix3::from_columns(&[
        v3(d.r) / p.mass_kg,
        v3(d.r_th) * (att.f * p.arm_m / p.iy_kgm2),
        v3(d.r_ph) * (att.f * p.arm_m / p.ix_kgm2),
    ]);
    SnapAffine { a, b }
}

/// `U = B^-1 (v - A)`.
///
/// The columns of `B` are orthogonal (`r`, `r_th`, `r_ph` with `|r| = |r_ph| = 1` and
/// `|r_th| = cos(phi)`), so the inverse is three dot products: no factorization, and no
/// division other than by `f` and `cos(phi)^2`, which the feasible set keeps away from zero.
pub fn linearizing_input(
    att: &FlatAttitude,
    v: [f64; 3],
    p: &VehicleParams,
) -> Result<[f64; 3], ControlError> {
    let d = ThrustDirection::new(att.theta, att.phi);
    let SnapAffine { a, .. } = snap_affine(att, p);
    let w = v3(v) - a;
    let cos2 = d.cos_phi * d.cos_phi;
    let u = [
        p.mass_kg * v3(d.r).dot(&w),
        p.iy_kgm2 / (att.f * p.arm_m) * v3(d.r_th).dot(&w) / cos2,
        p.ix_kgm2 / (att.f * p.arm_m) * v3(d.r_ph).dot(&w),
    ];
    if u.iter().all(|x| x.is_finite()) {
        Ok(u)
    } else {
        Err(ControlError::NonFiniteInput { input: u })
    }
}
