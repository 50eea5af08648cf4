//! The adaptive eps against the noise rule's fixed eps, on the 1 mm scenario the rule
//! was made for: the paper trajectory in process, the same seeded noise for both.

use scenario::config::preset;
use scenario::sim::simulate;
use scenario::validate::validate;

/// The run's tracking RMS (norm over the axes), m, and what the adaptive eps did.
fn tracking(name: &str) -> (f64, Option<estimator::adaptive::AdaptiveEpsTrace>) {
    let scenario = validate(preset(name).expect("preset"), false).expect("valid");
    let outcome = simulate(&scenario).expect("runs");
    assert!(
        matches!(outcome.end, scenario::record::RunEnd::Completed),
        "{name}: {:?}",
        outcome.end
    );
    let rms = outcome.statistics.rms_tracking();
    (
        rms.iter().map(|e| e * e).sum::<f64>().sqrt(),
        outcome.adaptive_eps,
    )
}

#[test]
fn the_adaptive_eps_tracks_the_noisy_scenario_better_than_the_rules_fixed_eps() {
    let (rule, none) = tracking("noisy");
    assert!(none.is_none());
    let (adaptive, trace) = tracking("noisy-adaptive");
    let trace = trace.expect("adaptive");
    // Measured 2026-12-17 (`supervisor sim --preset noisy`, `--preset noisy-adaptive`):
    // 1.4 mm against 22.8 mm.
    assert!(
        adaptive < rule / 5.0,
        "adaptive {adaptive:e} m, the rule's eps {rule:e} m"
    );
    // It found the noise it was given, and chose its eps from it.
    let noise = trace.noise_std_m.expect("measured");
    assert!(
        (noise / 1e-3 - 1.0).abs() < 0.1,
        "measured noise {noise:e} m"
    );
    let settings = estimator::adaptive::AdaptiveEps::recommended();
    let wanted = settings.eps_for(noise, estimator::ObserverConfig::EPS_NOISE_FREE);
    assert!(
        (trace.eps_final / wanted - 1.0).abs() < 0.1,
        "eps {} against {wanted}",
        trace.eps_final
    );
}
