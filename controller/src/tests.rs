use super::*;
use flatness::{flat_from_rigid_body, ThrustDirection};
use proptest::prelude::*;
use quadloop_core::RigidBodyState;
use snap::{linearizing_input, snap_affine, SnapAffine};

const P: VehicleParams = VehicleParams::AR_DRONE;

fn wide_open() -> FeasibleSet {
    FlightLimits {
        max_tilt_deg: 85.0,
        min_thrust_fraction: 0.01,
    }
    .feasible_set(P.gravity_mps2)
}

/// A random feasible extended state: rigid body (yaw zero), thrust and its rate.
fn extended_state() -> impl Strategy<Value = (RigidBodyState, f64, f64)> {
    (
        prop::array::uniform3(-5.0..5.0f64),
        prop::array::uniform3(-3.0..3.0f64),
        (-0.6..0.6f64, -0.6..0.6f64),
        (-2.0..2.0f64, -2.0..2.0f64),
        (0.5..2.0f64, -5.0..5.0f64),
    )
        .prop_map(
            |(position, velocity, (theta, phi), (thd, phd), (thrust_scale, tau1_dot))| {
                (
                    RigidBodyState {
                        position,
                        velocity,
                        attitude: [theta, phi, 0.0],
                        attitude_rate: [thd, phd, 0.0],
                    },
                    thrust_scale * P.hover_thrust_n(),
                    tau1_dot,
                )
            },
        )
}

fn attitude_of(state: &RigidBodyState, tau1: f64, tau1_dot: f64) -> FlatAttitude {
    FlatAttitude {
        theta: state.attitude[0],
        phi: state.attitude[1],
        theta_dot: state.attitude_rate[0],
        phi_dot: state.attitude_rate[1],
        f: tau1 / P.mass_kg,
        f_dot: tau1_dot / P.mass_kg,
    }
}

/// Jerk of the flat outputs as a function of the extended state.
fn jerk(x: &[f64; 14]) -> [f64; 3] {
    let body = RigidBodyState::from_array(&x[..12].try_into().expect("12"));
    flat_from_rigid_body(&body, x[12], x[13], P.mass_kg, P.gravity_mps2).derivative(3)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    /// A + B U against a central difference of the jerk along the full plant model's
    /// vector field (eqs 1-6 with psi = 0 and Ix = Iy, plus the compensator).
    #[test]
    fn snap_equation_matches_finite_differences_of_the_model(
        (state, tau1, tau1_dot) in extended_state(),
        u in prop::array::uniform3(-2.0..2.0f64),
    ) {
        let att = attitude_of(&state, tau1, tau1_dot);
        let SnapAffine { a, b } = snap_affine(&att, &P);
        let analytic = a + b * nalgebra::Vector3::from(u);

        let mut x = [0.0; 14];
        x[..12].copy_from_slice(&state.to_array());
        x[12] = tau1;
        x[13] = tau1_dot;
        let body_rate = plant::model::derivative(
            &state.to_array(),
            &[tau1, u[1], u[2], 0.0],
            &P,
        );
        let mut xdot = [0.0; 14];
        xdot[..12].copy_from_slice(&body_rate);
        xdot[12] = tau1_dot;
        xdot[13] = u[0];
        let delta = 1e-5;
        let shifted = |sign: f64| {
            let mut y = x;
            for i in 0..14 { y[i] += sign * delta * xdot[i]; }
            jerk(&y)
        };
        let (hi, lo) = (shifted(1.0), shifted(-1.0));
        for i in 0..3 {
            let fd = (hi[i] - lo[i]) / (2.0 * delta);
            prop_assert!((fd - analytic[i]).abs() < 1e-5 * (1.0 + analytic[i].abs()),
                "axis {}: finite difference {} vs A + B U {}", i, fd, analytic[i]);
        }
        // det B = -(l^2 tau1^2 cos(phi)) / (Ix Iy m^3)
        let det = -(P.arm_m * P.arm_m * tau1 * tau1 * state.attitude[1].cos())
            / (P.ix_kgm2 * P.iy_kgm2 * P.mass_kg.powi(3));
        prop_assert!((b.determinant() / det - 1.0).abs() < 1e-9);
    }

    #[test]
    fn flatness_map_round_trips((state, tau1, tau1_dot) in extended_state()) {
        let flat = flat_from_rigid_body(&state, tau1, tau1_dot, P.mass_kg, P.gravity_mps2);
        let att = attitude_from_flat(flat.derivative(2), flat.derivative(3), P.gravity_mps2, &wide_open())
            .expect("feasible");
        let expected = attitude_of(&state, tau1, tau1_dot);
        for (got, want) in [
            (att.theta, expected.theta), (att.phi, expected.phi),
            (att.theta_dot, expected.theta_dot), (att.phi_dot, expected.phi_dot),
            (att.f, expected.f), (att.f_dot, expected.f_dot),
        ] {
            prop_assert!((got - want).abs() < 1e-10 * (1.0 + want.abs()), "{} vs {}", got, want);
        }
    }

    #[test]
    fn linearizing_input_inverts_the_snap_equation(
        (state, tau1, tau1_dot) in extended_state(),
        v in prop::array::uniform3(-50.0..50.0f64),
    ) {
        let att = attitude_of(&state, tau1, tau1_dot);
        let u = linearizing_input(&att, v, &P).expect("feasible");
        let SnapAffine { a, b } = snap_affine(&att, &P);
        let snap = a + b * nalgebra::Vector3::from(u);
        for i in 0..3 {
            prop_assert!((snap[i] - v[i]).abs() < 1e-9 * (1.0 + v[i].abs()));
        }
    }

    /// Whatever the estimate, the controller returns a finite command or a typed error.
    #[test]
    fn commands_are_finite_or_refused(
        raw in prop::array::uniform12(-1e6..1e6f64),
        scale in prop::sample::select(vec![1e-6, 1e-3, 1.0, 1e3, 1e6]),
        guard in any::<bool>(),
    ) {
        let mut config = paper_controller();
        config.saturation.enabled = guard;
        let mut c = FlatnessController::new(&config, &P, P.hover_thrust_n()).expect("valid");
        let mut estimate = FlatState::default();
        for (i, v) in raw.iter().enumerate() {
            estimate.axes[i / 4][i % 4] = v * scale;
        }
        match c.step(&FlatReference::default(), &estimate, 1e-3) {
            Ok(out) => {
                prop_assert!(out.command.is_finite());
                prop_assert!(out.snap_command.iter().all(|v| v.is_finite()));
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }
}

fn paper_controller() -> ControllerConfig {
    ControllerConfig {
        gains_k: [625.0, 500.0, 150.0, 20.0],
        initial_thrust: InitialThrust::NominalHover,
        limits: FlightLimits::default(),
        saturation: PeakingGuard::from_trajectory([0.0; 5], 1.0, PeakingGuard::ENVELOPE_FLOOR),
    }
}

#[test]
fn orthogonal_inverse_agrees_with_a_general_solve() {
    let att = FlatAttitude {
        theta: 0.3,
        phi: -0.4,
        theta_dot: 0.7,
        phi_dot: -1.1,
        f: 11.0,
        f_dot: 2.0,
    };
    let v = [3.0, -2.0, 1.0];
    let SnapAffine { a, b } = snap_affine(&att, &P);
    let general = b
        .lu()
        .solve(&(nalgebra::Vector3::from(v) - a))
        .expect("regular");
    let fast = linearizing_input(&att, v, &P).expect("feasible");
    for i in 0..3 {
        assert!((general[i] - fast[i]).abs() < 1e-10 * (1.0 + general[i].abs()));
    }
    let d = ThrustDirection::new(att.theta, att.phi);
    let dot = |x: [f64; 3], y: [f64; 3]| x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
    assert!(dot(d.r, d.r_th).abs() < 1e-15 && dot(d.r, d.r_ph).abs() < 1e-15);
    assert!(dot(d.r_th, d.r_ph).abs() < 1e-15);
}

#[test]
fn singular_points_are_typed_errors() {
    let feasible = FlightLimits::default().feasible_set(P.gravity_mps2);
    // Free fall: zero thrust.
    let err = attitude_from_flat(
        [0.0, 0.0, -P.gravity_mps2],
        [0.0; 3],
        P.gravity_mps2,
        &feasible,
    );
    assert!(
        matches!(err, Err(ControlError::ThrustTooLow { .. })),
        "{err:?}"
    );
    // Sideways at 1 g with no vertical thrust: 90 degrees of tilt.
    let err = attitude_from_flat(
        [0.0, 9.81, -P.gravity_mps2],
        [0.0; 3],
        P.gravity_mps2,
        &feasible,
    );
    assert!(
        matches!(err, Err(ControlError::TiltTooLarge { .. })),
        "{err:?}"
    );
    let err = attitude_from_flat([f64::NAN, 0.0, 0.0], [0.0; 3], P.gravity_mps2, &feasible);
    assert!(err.is_err());
}

#[test]
fn exact_estimate_of_the_reference_commands_the_feedforward() {
    let mut c =
        FlatnessController::new(&paper_controller(), &P, P.hover_thrust_n()).expect("valid");
    let mut reference = FlatReference::resting_at([1.0, 2.0, 3.0]);
    reference.axes[0][4] = 0.25;
    let out = c
        .step(&reference, &reference.chain(), 1e-3)
        .expect("feasible");
    assert_eq!(out.snap_command, [0.25, 0.0, 0.0]);
    // Hover attitude: only the thrust's second derivative answers a pure x snap... and
    // the pitch torque, since at rest snap = f r_th thetadd for x.
    assert!((out.command.tau1 - P.hover_thrust_n()).abs() < 1e-12);
    assert!(out.command.tau2 > 0.0);
    assert!(out.command.tau3.abs() < 1e-15);
    assert!(!out.saturated.any());
}

#[test]
fn peaking_guard_clamps_and_flags() {
    let mut c =
        FlatnessController::new(&paper_controller(), &P, P.hover_thrust_n()).expect("valid");
    let mut estimate = FlatState::default();
    estimate.axes[0][1] = 1e3; // velocity far beyond 5 m/s
    estimate.axes[1][3] = -1e4; // jerk far beyond 50 m/s^3
    let out = c
        .step(&FlatReference::default(), &estimate, 1e-3)
        .expect("guarded");
    let f = out.saturated.0;
    assert!(f & SaturationFlags::VELOCITY != 0 && f & SaturationFlags::JERK != 0);
    assert!(out.snap_command.iter().all(|v| v.abs() <= 500.0));
}

#[test]
fn printed_or_wrong_outer_gains_are_refused() {
    let mut config = paper_controller();
    assert!(config.hurwitz_error().is_none());
    config.gains_k = [625.0, 500.0, 150.0, -20.0];
    let err = config.hurwitz_error().expect("refused").to_string();
    assert!(
        err.contains("controller.gains_k") && err.contains("c1 > 0"),
        "{err}"
    );
}
