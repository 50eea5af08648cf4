//! The exact-state closed loop: the controller fed the true flat state instead of the
//! observer's estimate. With the nominal model the linearization is exact, so the
//! tracking error obeys `e'''' = -K e` from `e(0) = 0` and stays at integration error.

use controller::flatness::flat_from_rigid_body;
use controller::{outer_law, snap, ControllerConfig, FlatnessController};
use quadloop_core::integrate::rk4_step;
use quadloop_core::{ActuatorCommand, RigidBodyState, Trajectory, TrajectorySpec, VehicleParams};
use scenario::config::preset;

const P: VehicleParams = VehicleParams::AR_DRONE;

fn paper_trajectory() -> Trajectory {
    TrajectorySpec::paper().build("trajectory").expect("valid")
}

fn controller_config() -> ControllerConfig {
    preset("nominal").expect("preset").controller
}

/// The controller evaluated continuously, inside every RK4 stage: continuous time.
fn continuous_max_error(h: f64) -> f64 {
    let traj = paper_trajectory();
    let gains = controller_config().gains_k;
    let feasible = controller_config().limits.feasible_set(P.gravity_mps2);
    // [rigid body (12), tau1, tau1_dot]
    let mut x = [0.0; 14];
    x[12] = P.hover_thrust_n();
    let field = |t: f64, x: &[f64; 14]| -> [f64; 14] {
        let body: [f64; 12] = x[..12].try_into().expect("12 states");
        let state = RigidBodyState::from_array(&body);
        let flat = flat_from_rigid_body(&state, x[12], x[13], P.mass_kg, P.gravity_mps2);
        let v = outer_law(&gains, &traj.sample(t), &flat);
        let att = controller::flatness::attitude_from_flat(
            flat.derivative(2),
            flat.derivative(3),
            P.gravity_mps2,
            &feasible,
        )
        .expect("feasible");
        let u = snap::linearizing_input(&att, v, &P).expect("finite");
        let d = plant::model::derivative(&body, &[x[12], u[1], u[2], 0.0], &P);
        let mut out = [0.0; 14];
        out[..12].copy_from_slice(&d);
        out[12] = x[13];
        out[13] = u[0];
        out
    };
    let steps = (10.0 / h).round() as usize;
    let mut worst = 0.0f64;
    for k in 0..steps {
        let t = k as f64 * h;
        x = rk4_step(&x, t, h, field);
        let r = traj.sample(t + h);
        for i in 0..3 {
            worst = worst.max((x[i] - r.axes[i][0]).abs());
        }
    }
    worst
}

/// The sampled loop as it really runs: the exact state is read at each sample and the
/// command (the compensator's thrust profile and the torques) held over the period.
fn sampled_max_error(rate_hz: f64) -> f64 {
    let traj = paper_trajectory();
    let h = 1.0 / rate_hz;
    let mut c =
        FlatnessController::new(&controller_config(), &P, P.hover_thrust_n()).expect("valid");
    let mut plant = plant::Plant::new(
        &preset("nominal").expect("preset").plant,
        &P,
        RigidBodyState::default(),
    )
    .expect("valid");
    let mut last = ActuatorCommand::hover(P.hover_thrust_n());
    let mut worst = 0.0f64;
    let steps = (10.0 * rate_hz).round() as u64;
    for k in 0..steps {
        let t = k as f64 * h;
        let truth = plant.truth();
        let (tau1, tau1_dot) = if k == 0 {
            (last.tau1, 0.0)
        } else {
            (last.thrust_at(h), last.tau1_dot + h * last.tau1_ddot)
        };
        let flat = flat_from_rigid_body(&truth, tau1, tau1_dot, P.mass_kg, P.gravity_mps2);
        let r = traj.sample(t);
        for i in 0..3 {
            worst = worst.max((truth.position[i] - r.axes[i][0]).abs());
        }
        let out = c
            .step(&r, &flat, if k == 0 { 0.0 } else { h })
            .expect("feasible");
        assert!(
            (out.command.tau1 - tau1).abs() < 1e-9,
            "compensator and plant thrust agree"
        );
        plant.step(&out.command, h);
        last = out.command;
    }
    worst
}

#[test]
fn continuous_time_exact_state_tracking_is_at_machine_precision() {
    // Measured: 6e-14 m over the 10 s move (6 m of travel).
    let error = continuous_max_error(1e-3);
    assert!(error < 1e-12, "continuous-time tracking error {error:e} m");
}

#[test]
fn sampled_exact_state_tracking_is_first_order_in_the_period() {
    let e1k = sampled_max_error(1000.0);
    let e2k = sampled_max_error(2000.0);
    let e4k = sampled_max_error(4000.0);
    eprintln!(
        "sampled exact-state max tracking error: 1 kHz {e1k:e} m, 2 kHz {e2k:e} m, 4 kHz {e4k:e} m"
    );
    // Holding the command over the period is a first-order hold error.
    assert!(e1k < 1e-6, "1 kHz sampled tracking error {e1k:e} m");
    for (coarse, fine) in [(e1k, e2k), (e2k, e4k)] {
        let ratio = coarse / fine;
        assert!(
            (ratio - 2.0).abs() < 0.2,
            "halving h divides the error by {ratio}, not 2"
        );
    }
}
