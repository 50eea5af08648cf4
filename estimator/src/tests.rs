use super::*;
use crate::discrete::{chain_input, Toeplitz4};
use quadloop_core::{Trajectory, TrajectorySpec};

const PAPER_K: [f64; 4] = [625.0, 500.0, 150.0, 20.0];

fn observer(
    discretization: Discretization,
    interval: IntervalPolicy,
    eps: f64,
    h: f64,
) -> HighGainObserver {
    let config = ObserverConfig {
        eps,
        discretization,
        interval,
        ..ObserverConfig::paper_corrected()
    };
    HighGainObserver::new(&config, h).expect("valid observer")
}

fn paper_trajectory() -> Trajectory {
    TrajectorySpec::paper().build("trajectory").expect("valid")
}

/// Largest magnitude of each chain derivative over the paper trajectory: the scale
/// against which an estimation error is small or not.
fn chain_scale() -> [f64; 4] {
    let m = paper_trajectory().max_abs_derivatives(10.0, 1e-3);
    [m[0], m[1], m[2], m[3]]
}

/// Runs the observer on a sampled chain at `times`, driven as the real loop drives it:
/// the paper reference's snap at the start of each interval, held over the interval
/// (the plant holds its command the same way). Returns the largest error of each chain
/// component over all axes after `settle_s`, relative to [`chain_scale`].
fn relative_error_after(obs: &mut HighGainObserver, times: &[f64], settle_s: f64) -> [f64; 4] {
    let traj = paper_trajectory();
    let scale = chain_scale();
    let mut truth = traj.sample(times[0]).chain();
    let mut worst = [0.0f64; 4];
    let mut v_prev = [0.0; 3];
    let mut t_prev = times[0];
    for &t in times {
        let h = t - t_prev;
        if h > 0.0 {
            let ad = Toeplitz4::chain_transition(h);
            let bd = chain_input(h);
            for axis in 0..3 {
                let mut next = ad.apply(&truth.axes[axis]);
                for k in 0..4 {
                    next[k] += bd[k] * v_prev[axis];
                }
                truth.axes[axis] = next;
            }
        }
        let estimate = obs.step(truth.derivative(0), h, v_prev).expect("finite");
        if t >= settle_s {
            for axis in 0..3 {
                for k in 0..4 {
                    let e = (estimate.axes[axis][k] - truth.axes[axis][k]).abs() / scale[k];
                    worst[k] = worst[k].max(e);
                }
            }
        }
        v_prev = traj.sample(t).derivative(4);
        t_prev = t;
    }
    worst
}

/// "Keeps the jitter-free accuracy": the observer's model of the held-input chain is
/// exact for any interval it is told, so the error stays at the jitter-free rounding
/// level (about 1e-6 of the scale for jerk, whose gain carries 1 / h^3).
fn keeps_accuracy(label: &str, got: [f64; 4], clean: [f64; 4]) {
    for k in 0..4 {
        assert!(
            got[k] <= 2.0 * clean[k] + 1e-9 && clean[k] < 1e-5,
            "{label}, component {k}: relative error {:e} (jitter-free {:e})",
            got[k],
            clean[k]
        );
    }
}

fn lcg(seed: u64) -> impl FnMut() -> f64 {
    let mut x = seed;
    move || {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (x >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn regular_times(h: f64, duration: f64) -> Vec<f64> {
    (0..=(duration / h) as usize)
        .map(|k| k as f64 * h)
        .collect()
}

fn jittered_times(h: f64, duration: f64, seed: u64) -> Vec<f64> {
    let mut next = lcg(seed);
    let mut times = vec![0.0];
    while let Some(&t) = times.last() {
        if t >= duration {
            break;
        }
        times.push(t + h * (0.5 + next()));
    }
    times
}

#[test]
fn jittered_intervals_keep_the_jitter_free_accuracy() {
    let (h, eps, settle) = (1e-3, 0.005, 0.5);
    let clean = relative_error_after(
        &mut observer(Discretization::Discrete, IntervalPolicy::Measured, eps, h),
        &regular_times(h, 10.0),
        settle,
    );
    let jittered_times = jittered_times(h, 10.0, 42);
    let jittered = relative_error_after(
        &mut observer(Discretization::Discrete, IntervalPolicy::Measured, eps, h),
        &jittered_times,
        settle,
    );
    keeps_accuracy("jittered", jittered, clean);
    // The same observer assuming the nominal period does not survive the same jitter.
    let nominal = relative_error_after(
        &mut observer(Discretization::Discrete, IntervalPolicy::Nominal, eps, h),
        &jittered_times,
        settle,
    );
    assert!(
        !(nominal[3] < 1e-2),
        "nominal-period relative jerk error {:e} vs jitter-free {:e}",
        nominal[3],
        clean[3]
    );
}

#[test]
fn a_30_ms_gap_keeps_the_jitter_free_accuracy() {
    let (h, eps, settle) = (1e-3, 0.005, 0.5);
    let clean_times = regular_times(h, 10.0);
    let clean = relative_error_after(
        &mut observer(Discretization::Discrete, IntervalPolicy::Measured, eps, h),
        &clean_times,
        settle,
    );
    // Drop 29 samples around t = 5 s: one 30 ms interval.
    let gap_times: Vec<f64> = clean_times
        .iter()
        .copied()
        .filter(|&t| !(t > 5.0005 && t < 5.0295))
        .collect();
    assert!(gap_times
        .windows(2)
        .any(|w| (w[1] - w[0] - 0.030).abs() < 1e-9));
    let gap = relative_error_after(
        &mut observer(Discretization::Discrete, IntervalPolicy::Measured, eps, h),
        &gap_times,
        settle,
    );
    keeps_accuracy("30 ms gap", gap, clean);
}

#[test]
fn error_decays_at_the_rate_its_poles_predict() {
    // Distinct roots -2, -3, -4, -5: the slowest mode decays like exp(-2 t / eps).
    let eps = 0.01;
    let h = 1e-4;
    let config = ObserverConfig {
        gains_g: GainPolynomial([14.0, 71.0, 154.0, 120.0]),
        eps,
        ..ObserverConfig::paper_corrected()
    };
    let mut obs = HighGainObserver::new(&config, h).expect("valid");
    // A chain at rest at the origin; the estimate starts 0.1 m off.
    obs.step([0.1, 0.0, 0.0], h, [0.0; 3]).expect("init");
    let mut errors = Vec::new();
    for _ in 0..4000 {
        let e = obs.step([0.0; 3], h, [0.0; 3]).expect("finite");
        errors.push(e.axes[0].iter().map(|v| v.abs()).fold(0.0, f64::max));
    }
    // Between t = 0.2 s and 0.3 s (20 and 30 eps) the slowest mode dominates.
    let (e1, e2) = (errors[1999], errors[2999]);
    let rate = (e2 / e1).ln() / 0.1;
    assert!(
        (rate / (-2.0 / eps) - 1.0).abs() < 0.05,
        "measured decay rate {rate} 1/s, poles predict {}",
        -2.0 / eps
    );
}

/// Bisection for the interval where `radius` crosses 1, between a stable and an unstable h.
fn stability_boundary(radius: impl Fn(f64) -> f64, mut stable: f64, mut unstable: f64) -> f64 {
    assert!(radius(stable) < 1.0 && radius(unstable) > 1.0);
    for _ in 0..60 {
        let mid = 0.5 * (stable + unstable);
        if radius(mid) < 1.0 {
            stable = mid;
        } else {
            unstable = mid;
        }
    }
    0.5 * (stable + unstable)
}

#[test]
fn euler_stability_boundary_is_near_two_thirds_eps() {
    let eps = 0.005;
    let obs = observer(Discretization::Euler, IntervalPolicy::Measured, eps, 1e-3);
    // The observer alone: eig(I + h (A0 - L C)) = 1 - 3 h / eps, so |.| < 1 for h < 2 eps / 3.
    let alone = stability_boundary(|h| analysis::observer_spectral_radius(&obs, h), 1e-4, 1e-2);
    // The eigenvalue is 4-fold and defective, so a numerical eigen solver finds it only to
    // about (rounding x |F|)^(1/4): a few percent near the boundary, where |F| ~ 1e8.
    assert!(
        (alone / (2.0 * eps / 3.0) - 1.0).abs() < 0.05,
        "Euler observer boundary at h = {alone} s, theory 2 eps / 3 = {}",
        2.0 * eps / 3.0
    );
    // In the sampled closed loop Euler's chain model (I + h A0, h B0) differs from the
    // real chain (Ad, Bd), which couples observer and plant: the loop's boundary lies
    // somewhat below the observer's, still above 500 Hz.
    let closed = stability_boundary(
        |h| analysis::closed_loop_spectral_radius(&obs, PAPER_K, h),
        1e-4,
        1e-2,
    );
    assert!(
        closed < alone && closed > 1.0 / 500.0,
        "closed-loop boundary {closed} s"
    );
    // 500 Hz survives, 250 Hz does not (docs/paper.md, Sampling the observer).
    assert!(analysis::closed_loop_spectral_radius(&obs, PAPER_K, 1.0 / 500.0) < 1.0);
    assert!(analysis::closed_loop_spectral_radius(&obs, PAPER_K, 1.0 / 250.0) > 1.0);
}

#[test]
fn discrete_observer_is_stable_at_every_rate_and_held_exp_at_none() {
    let eps = 0.005;
    for rate in [50.0, 100.0, 250.0, 500.0, 1000.0, 2000.0, 5000.0, 10_000.0] {
        let h = 1.0 / rate;
        let discrete = observer(Discretization::Discrete, IntervalPolicy::Measured, eps, h);
        let held = observer(Discretization::HeldExp, IntervalPolicy::Measured, eps, h);
        let rd = analysis::closed_loop_spectral_radius(&discrete, PAPER_K, h);
        let rh = analysis::closed_loop_spectral_radius(&held, PAPER_K, h);
        assert!(rd < 1.0, "discrete HGO at {rate} Hz: radius {rd}");
        assert!(
            rh > 1.0,
            "held-measurement exponential at {rate} Hz: radius {rh}"
        );
    }
}

#[test]
fn the_three_variants_agree_as_h_vanishes() {
    // As h -> 0 all discretizations approach the same continuous observer.
    let eps = 0.05;
    let h = 1e-6;
    let ud = observer(Discretization::Discrete, IntervalPolicy::Measured, eps, h).update_for(h);
    let ue = observer(Discretization::Euler, IntervalPolicy::Measured, eps, h).update_for(h);
    let uh = observer(Discretization::HeldExp, IntervalPolicy::Measured, eps, h).update_for(h);
    let gain = |u: &ObserverUpdate| u.g_new + u.g_prev;
    for u in [&ud, &uh] {
        assert!(((u.f - ue.f).norm()) < 1e-3 * ue.f.norm());
        assert!(((gain(u) - gain(&ue)).norm()) < 1e-3 * gain(&ue).norm());
    }
}

#[test]
fn reusing_the_last_intervals_update_changes_no_bit_of_the_estimate() {
    // Steady, then jittered, then steady again, so the update is reused, recomputed
    // and reused after a change; each discretization, since each has its own update.
    let mut times = regular_times(1e-3, 0.2);
    let jittered = jittered_times(1e-3, 0.2, 7);
    let end = *times.last().expect("times");
    times.extend(jittered.iter().skip(1).map(|t| end + t));
    let end = *times.last().expect("times");
    times.extend(regular_times(1e-3, 0.2).iter().skip(1).map(|t| end + t));
    let traj = paper_trajectory();
    let mut reused_steps = 0;
    for discretization in [
        Discretization::Discrete,
        Discretization::Euler,
        Discretization::HeldExp,
    ] {
        let mut cached = observer(discretization, IntervalPolicy::Measured, 0.05, 1e-3);
        let mut fresh = cached.clone();
        for (k, t) in times.iter().enumerate() {
            let interval = if k == 0 { 0.0 } else { t - times[k - 1] };
            let y = traj.sample(*t).derivative(0);
            let v = traj.sample(*t).derivative(4);
            let before = cached.last_update.map(|((bits, _), _)| bits);
            fresh.last_update = None;
            let a = cached.step(y, interval, v).expect("step");
            let b = fresh.step(y, interval, v).expect("step");
            if k > 1 && before == Some(interval.to_bits()) {
                reused_steps += 1;
            }
            for axis in 0..3 {
                for i in 0..4 {
                    assert_eq!(
                        a.axes[axis][i].to_bits(),
                        b.axes[axis][i].to_bits(),
                        "{discretization:?}, step {k}, axis {axis}, component {i}"
                    );
                }
            }
        }
    }
    // The steady stretches did reuse it (the regular times' intervals repeat exactly
    // only where k h - (k - 1) h rounds alike, which is most steps).
    assert!(reused_steps > 100, "reused on {reused_steps} steps");
}

#[test]
fn bad_samples_are_refused() {
    let mut obs = observer(
        Discretization::Discrete,
        IntervalPolicy::Measured,
        0.005,
        1e-3,
    );
    obs.step([0.0; 3], 0.0, [0.0; 3]).expect("init");
    assert!(matches!(
        obs.step([0.0; 3], 0.0, [0.0; 3]),
        Err(ObserverError::BadInterval { .. })
    ));
    assert!(matches!(
        obs.step([f64::NAN, 0.0, 0.0], 1e-3, [0.0; 3]),
        Err(ObserverError::BadMeasurement { .. })
    ));
}

#[test]
fn printed_gains_are_refused_naming_the_condition_and_the_fix() {
    let config = ObserverConfig {
        gains_g: GainPolynomial([12.0, 27.0, 36.0, 81.0]),
        ..ObserverConfig::paper_corrected()
    };
    let err = hurwitz_error(&config).expect("refused").to_string();
    assert!(err.contains("c1 c2 c3 > c3^2 + c1^2 c4"), "{err}");
    assert!(err.contains("11664 <= 12960"), "{err}");
    assert!(err.contains("(12, 54, 108, 81)"), "{err}");
    assert!(hurwitz_error(&ObserverConfig::paper_corrected()).is_none());
}

#[test]
fn eps_rule_follows_the_noise_level() {
    assert_eq!(ObserverConfig::eps_for_noise(0.0), 0.005);
    assert_eq!(ObserverConfig::eps_for_noise(1e-9), 0.005);
    assert!((ObserverConfig::eps_for_noise(1e-3) - 0.1).abs() < 1e-12);
    assert!((ObserverConfig::eps_for_noise(1e-4) - 0.0464).abs() < 1e-3);
    // Monotone: more noise never gives a smaller eps.
    let mut last = 0.0;
    for i in 0..100 {
        let eps = ObserverConfig::eps_for_noise(i as f64 * 1e-4);
        assert!(eps >= last);
        last = eps;
    }
}

/// The paper trajectory measured at 1 kHz with noise of `std_m`, through `config`'s
/// observer: the eps in use at the end (`None`: fixed) and the largest jerk error over
/// the three axes after 1 s.
fn noisy_run(config: &ObserverConfig, std_m: f64) -> (Option<f64>, f64) {
    let traj = paper_trajectory();
    let h = 1e-3;
    let mut obs = HighGainObserver::new(config, h).expect("valid");
    let mut noise = plant::PositionNoise::new(std_m, 5);
    let mut worst_jerk = 0.0f64;
    for k in 0..5000 {
        let t = k as f64 * h;
        let truth = traj.sample(t).chain();
        let v_prev = traj.sample(t - h).derivative(4);
        let interval = if k == 0 { 0.0 } else { h };
        let estimate = obs
            .step(noise.corrupt(truth.derivative(0)), interval, v_prev)
            .expect("finite");
        if t >= 1.0 {
            for axis in 0..3 {
                worst_jerk = worst_jerk.max((estimate.axes[axis][3] - truth.axes[axis][3]).abs());
            }
        }
    }
    (obs.adaptive_eps().map(|a| a.eps_final), worst_jerk)
}

#[test]
fn the_adaptive_eps_settles_where_the_rule_puts_it_and_keeps_the_jerk_estimate_usable() {
    let settings = adaptive::AdaptiveEps::recommended();
    let adaptive = ObserverConfig {
        adaptive_eps: Some(settings),
        ..ObserverConfig::paper_corrected()
    };
    let fixed = ObserverConfig::paper_corrected();
    for std_m in [1e-5, 1e-4, 1e-3] {
        let (eps, adaptive_jerk) = noisy_run(&adaptive, std_m);
        let eps = eps.expect("adaptive");
        let wanted = settings.eps_for(std_m, fixed.eps);
        assert!(
            (eps / wanted - 1.0).abs() < 0.1,
            "{std_m}: {eps} against {wanted}"
        );
        let (_, fixed_jerk) = noisy_run(&fixed, std_m);
        // The paper's eps amplifies the noise into the jerk estimate by 1/eps^3.
        assert!(
            adaptive_jerk < fixed_jerk / 10.0,
            "{std_m}: jerk error {adaptive_jerk} adaptive, {fixed_jerk} at eps = 0.005"
        );
    }
}
