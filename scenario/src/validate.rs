//! Validation before anything runs. Two kinds of check:
//!
//! - field checks (finite, positive, in range): never overridable;
//! - stability checks (K and G Hurwitz, the sampled closed loop's spectral radius below
//!   1 at the configured rate and discretization, the trajectory feasible over its whole
//!   duration): `--allow-unstable` runs anyway, and the run's summary records each
//!   check it overrode.

use controller::{ControllerConfig, InitialThrust, PeakingGuard};
use estimator::{analysis, HighGainObserver};
use quadloop_core::field::FieldErrors;
use quadloop_core::{FieldError, ResolvedRun, Trajectory};

use crate::config::ScenarioConfig;
use timing::deadline::DeadlineConfig;

/// The largest number of cycles one run may have: the in-memory record holds one row
/// per cycle (about 300 bytes), so this caps it near 6 GB.
pub const MAX_CYCLES: u64 = 20_000_000;

/// The largest position noise, m (standard deviation): no position sensor a vehicle
/// flies on is worse (satellite positioning is 1-5 m). Beyond some 1e150 m the
/// observer's estimate is no longer a finite number and a run ends in its first cycle.
pub const MAX_NOISE_STD_M: f64 = 10.0;

/// The smallest `evaluation.divergence_m`, m.
pub const MIN_DIVERGENCE_M: f64 = 1e-3;

/// The longest configuration `name`: it names the run's folder (`runs/<time>-<name>`).
pub const MAX_NAME_CHARS: usize = 64;

/// A configuration's `name` names files (the run's folder under `runs/`), so it must
/// never be a path: 1..=[`MAX_NAME_CHARS`] characters of `[A-Za-z0-9._-]`, not `.` or
/// `..`.
pub fn check_name(name: &str) -> Result<(), FieldError> {
    let plain = |c: char| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-');
    let chars = name.chars().count();
    if (1..=MAX_NAME_CHARS).contains(&chars)
        && name.chars().all(plain)
        && name != "."
        && name != ".."
    {
        return Ok(());
    }
    Err(FieldError::new(
        "name",
        name,
        format!(
            "must be a plain name of 1 to {MAX_NAME_CHARS} characters from A-Z, a-z, 0-9, '.', '_' \
             and '-' (not \".\" or \"..\"), since it names the run's folder; it has {chars} characters"
        ),
    ))
}

/// A configuration that passed validation (or was forced through), with everything
/// derived from it resolved.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub config: ScenarioConfig,
    pub trajectory: Trajectory,
    pub rate_hz: f64,
    /// The control period in whole nanoseconds (every process counts time in ns).
    pub period_ns: u64,
    /// `period_ns` in seconds.
    pub period_s: f64,
    pub duration_s: f64,
    pub cycles: u64,
    /// The thrust the controller's compensator starts from, N.
    pub initial_thrust_n: f64,
    /// Stability checks that failed and were overridden by `--allow-unstable`.
    pub forced: Vec<String>,
    /// What runs but is likely not what was meant (the command line prints them).
    pub warnings: Vec<String>,
}

impl Scenario {
    /// What the processes take from the supervisor rather than derive: the `[resolved]`
    /// section of the scenario file a run writes.
    pub fn resolved(&self) -> ResolvedRun {
        ResolvedRun {
            rate_hz: self.rate_hz,
            period_ns: self.period_ns,
            duration_s: self.duration_s,
            cycles: self.cycles,
            initial_thrust_n: self.initial_thrust_n,
            initial_position_m: self.trajectory.sample(0.0).derivative(0),
        }
    }
}

/// Why a configuration was refused: every problem found, in one report.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}", render(.field, .stability))]
pub struct ValidationFailure {
    /// Field problems: never overridable.
    pub field: Vec<FieldError>,
    /// Stability problems: overridable with `--allow-unstable`.
    pub stability: Vec<FieldError>,
}

impl ValidationFailure {
    /// Field problems alone (never overridable).
    fn fields(errors: FieldErrors) -> Self {
        Self {
            field: errors.0,
            stability: Vec::new(),
        }
    }
}

fn render(field: &[FieldError], stability: &[FieldError]) -> String {
    let mut out = String::from("configuration refused:");
    for e in field.iter().chain(stability) {
        out.push_str("\n  - ");
        out.push_str(&e.to_string());
    }
    if field.is_empty() {
        out.push_str(
            "\nonly stability checks failed: --allow-unstable runs it anyway (to demonstrate the failure)",
        );
    }
    out
}

/// Validates `config`, with `rate_hz` and `duration_s` already applied to it.
pub fn validate(
    config: ScenarioConfig,
    allow_unstable: bool,
) -> Result<Scenario, ValidationFailure> {
    let trajectory = checked_reference(&config)?;
    let timing = RunTiming::of(&config, &trajectory)?;
    if let Some(problem) = loop_not_computable(&config, timing.period_s) {
        return Err(ValidationFailure::fields(FieldErrors(vec![problem])));
    }
    let stability = stability_problems(&config, &trajectory, timing.period_s);
    if !stability.is_empty() && !allow_unstable {
        return Err(ValidationFailure {
            field: Vec::new(),
            stability,
        });
    }
    let initial_thrust_n = match config.controller.initial_thrust {
        InitialThrust::NominalHover => config.vehicle.hover_thrust_n(),
        InitialThrust::PlantHover => config.plant.true_params(&config.vehicle).hover_thrust_n(),
    };
    Ok(Scenario {
        forced: stability.iter().map(|e| e.to_string()).collect(),
        warnings: eps_below_noise_rule(&config).into_iter().collect(),
        trajectory,
        rate_hz: timing.rate_hz,
        period_ns: timing.period_ns,
        period_s: timing.period_s,
        duration_s: timing.duration_s,
        cycles: timing.cycles as u64,
        initial_thrust_n,
        config,
    })
}

/// The fields checked and the reference built from them, no longer than the checks
/// can sample and within the peaking guard's bounds.
fn checked_reference(config: &ScenarioConfig) -> Result<Trajectory, ValidationFailure> {
    let mut fields = FieldErrors::default();
    check_fields(config, &mut fields);
    let trajectory = match config.trajectory.build("trajectory") {
        Ok(t) => Some(t),
        Err(errors) => {
            fields.0.extend(errors.0);
            None
        }
    };
    let (Some(trajectory), true) = (trajectory, fields.is_empty()) else {
        return Err(ValidationFailure::fields(fields));
    };
    // The guard and feasibility checks sample the reference every millisecond.
    let max_trajectory_s = MAX_CYCLES as f64 / 1e3;
    if !(trajectory.duration_s() <= max_trajectory_s) {
        fields.push(FieldError::new(
            "trajectory",
            format!("{} s long", trajectory.duration_s()),
            format!("a reference may last at most {max_trajectory_s} s (it is checked every ms)"),
        ));
        return Err(ValidationFailure::fields(fields));
    }
    guard_below_reference(&config.controller.saturation, &trajectory, &mut fields);
    if !fields.is_empty() {
        return Err(ValidationFailure::fields(fields));
    }
    Ok(trajectory)
}

/// The run's rate, period and length, as validation derives them.
struct RunTiming {
    rate_hz: f64,
    period_ns: u64,
    period_s: f64,
    duration_s: f64,
    /// Whole cycles, checked to be in 1..=[`MAX_CYCLES`].
    cycles: f64,
}

impl RunTiming {
    /// The timing of a run of `config` along `trajectory`, refused where its cycles
    /// are out of range or a field bounded by the run does not fit in it.
    fn of(config: &ScenarioConfig, trajectory: &Trajectory) -> Result<Self, ValidationFailure> {
        let mut fields = FieldErrors::default();
        let rate_hz = config.run.rate_hz;
        let period_ns = quadloop_core::clock::period_ns(rate_hz);
        let period_s = quadloop_core::clock::ns_to_s(period_ns);
        let duration_s = config
            .run
            .duration_s
            .unwrap_or_else(|| trajectory.duration_s());
        let cycles = quadloop_core::clock::cycles(duration_s, rate_hz);
        if !(cycles >= 1.0 && cycles <= MAX_CYCLES as f64) {
            fields.push(FieldError::new(
                "loop.duration_s",
                duration_s,
                format!("duration x rate must give 1..={MAX_CYCLES} cycles, not {cycles}"),
            ));
            return Err(ValidationFailure::fields(fields));
        }
        within_the_run(
            config,
            trajectory,
            duration_s,
            cycles,
            period_ns,
            &mut fields,
        );
        if !fields.is_empty() {
            return Err(ValidationFailure::fields(fields));
        }
        Ok(Self {
            rate_hz,
            period_ns,
            period_s,
            duration_s,
            cycles,
        })
    }
}

/// Every field on its own, and the vehicle against its true (scaled) self: what can be
/// said of the configuration before its reference is built.
fn check_fields(config: &ScenarioConfig, fields: &mut FieldErrors) {
    if let Err(e) = check_name(&config.name) {
        fields.push(e);
    }
    config.vehicle.validate("vehicle", fields);
    config.plant.validate(fields);
    // The true vehicle (the nominal one scaled) must be a rigid body too: an inertia
    // scale can break the triangle inequalities the nominal moments satisfy (found by
    // fuzzing: `inertia_scale = [0.1, 1, 1]` with `iz_kgm2 = 1e-9` left the floats
    // in cycle 5).
    let mut true_inertia = FieldErrors::default();
    config
        .plant
        .true_params(&config.vehicle)
        .validate_inertia("the true vehicle", &mut true_inertia);
    if fields.is_empty() && !true_inertia.is_empty() {
        fields.push(FieldError::new(
            "plant.inertia_scale",
            config.plant.inertia_scale,
            format!("the scaled moments are no rigid body's: {true_inertia}"),
        ));
    }
    // Checked here, not in the plant's own validation, only above what that refuses.
    let noise = config.plant.noise.std_m;
    if noise.is_finite() && noise > MAX_NOISE_STD_M {
        fields.push(FieldError::new(
            "plant.noise.std_m",
            noise,
            format!("must be a finite number in [0, {MAX_NOISE_STD_M}] m"),
        ));
    }
    config.observer.validate_fields(fields);
    config.controller.validate_fields(fields);
    fields.in_range("loop.rate_hz", config.run.rate_hz, 0.0, 1e6);
    if let Some(d) = config.run.duration_s {
        fields.positive("loop.duration_s", d);
    }
    fields.non_negative("evaluation.settle_s", config.evaluation.settle_s);
    // A limit below a millimetre judges the integrator's rounding as divergence (at
    // 1e-300 m, every run "diverged" in its first cycle); above it, any finite limit is
    // honoured (a state no longer finite ends a run whatever the limit).
    fields.within(
        "evaluation.divergence_m",
        config.evaluation.divergence_m,
        MIN_DIVERGENCE_M,
        f64::MAX,
        "m",
    );
    config.deadlines.validate(fields);
    config.faults.validate(fields);
}

/// The fields whose bound is the run itself (its `duration_s` and `cycles`): a time the
/// run never reaches would judge, measure or guard nothing, and a deadline's budgets
/// must fit in it, or a late cycle could be blamed on no stage.
fn within_the_run(
    config: &ScenarioConfig,
    trajectory: &Trajectory,
    duration_s: f64,
    cycles: f64,
    period_ns: u64,
    fields: &mut FieldErrors,
) {
    let duration_ms = duration_s * 1e3;
    let run = format!("the run lasts {duration_s} s ({cycles} cycles)");
    // A run shortened below the settle time (`--duration 0.5`, a quick look) reports
    // its estimation error as not measured; one beyond the reference too is no setting.
    let settle = config.evaluation.settle_s;
    let reference_s = trajectory.duration_s();
    if !(settle <= duration_s.max(reference_s)) {
        fields.push(FieldError::new(
            "evaluation.settle_s",
            settle,
            format!(
                "must be at most the run's duration or the reference's ({reference_s} s), \
                 or no estimation error is ever measured: {run}"
            ),
        ));
    }
    let d = &config.deadlines;
    // The first cycle sampled at or after the warm-up must be one of the run's (found
    // by fuzzing: a warm-up below a one-cycle run's duration judged no cycle).
    let first_judged = d.first_judged_cycle(period_ns) as f64;
    if !(d.warmup_ms < duration_ms && first_judged < cycles) {
        fields.push(FieldError::new(
            "deadlines.warmup_ms",
            d.warmup_ms,
            format!("must be below the run's duration in ms, or no cycle is judged: {run}"),
        ));
    }
    // `failsafe_stale_ms` is not bounded by the run: beyond it, the miss failsafe is
    // off (a run that counts misses without ending on them), which a run honours. A
    // silence beyond the run would keep a frozen run waiting that long.
    for (field, value) in [
        ("deadlines.stall_threshold_ms", d.stall_threshold_ms),
        ("deadlines.failsafe_silence_ms", d.failsafe_silence_ms),
    ] {
        if !(value <= duration_ms) {
            fields.push(FieldError::new(
                field,
                value,
                format!("must be at most the run's duration, {duration_ms} ms: {run}"),
            ));
        }
    }
    if !(d.deadline_periods <= cycles) {
        fields.push(FieldError::new(
            "deadlines.deadline_periods",
            d.deadline_periods,
            format!("must be at most the run's {cycles} cycles: {run}"),
        ));
    }
    budgets_within_the_deadline(d, fields);
}

/// The stages' budgets share the deadline: a late cycle must be blamable on a stage.
fn budgets_within_the_deadline(d: &DeadlineConfig, fields: &mut FieldErrors) {
    let budgets: f64 = d.stage_budget_periods.iter().sum();
    // A third each sums to the deadline only up to rounding.
    if !(budgets <= d.deadline_periods * (1.0 + 1e-9)) {
        fields.push(FieldError::new(
            "deadlines.stage_budget_periods",
            d.stage_budget_periods,
            format!(
                "the three budgets sum to {budgets} periods; they share the deadline, \
                 `deadlines.deadline_periods` = {}, and must sum to at most it",
                d.deadline_periods
            ),
        ));
    }
}

/// An eps well below what the noise rule gives for the configured noise: the jerk
/// estimate then carries `sigma / eps^3` of noise, which can drive the thrust to zero
/// (docs/paper.md, Measurement noise and eps). A warning, not a refusal: a noise study
/// may want exactly that. An adaptive eps measures the noise itself: no warning.
pub fn eps_below_noise_rule(config: &ScenarioConfig) -> Option<String> {
    let sigma = config.plant.noise.std_m;
    let eps = config.observer.eps;
    let rule = estimator::ObserverConfig::eps_for_noise(sigma);
    let fixed = config.observer.adaptive_eps.is_none();
    (fixed && sigma > 0.0 && eps < 0.5 * rule).then(|| {
        format!(
            "`observer.eps` = {eps} is below what the noise rule gives for `plant.noise.std_m` = {sigma} m: \
             {rule:.3} (eps = cbrt(sigma / {} m/s^3), at least {}); at {eps} the jerk estimate carries about \
             {:.1e} m/s^3 of noise",
            estimator::ObserverConfig::JERK_NOISE_TARGET_MPS3,
            estimator::ObserverConfig::EPS_NOISE_FREE,
            sigma / eps.powi(3)
        )
    })
}

/// The largest entry of the sampled closed loop's matrix the eigenvalue solver is
/// given: its products must stay normal numbers.
pub const MAX_LOOP_ENTRY: f64 = 1e100;

/// The observer must be set up at the run's period, and the sampled closed loop
/// (observer gains `G / eps^i`, outer gains K) must be a matrix of normal numbers: with
/// an entry not finite (a gain of 1e300) the eigenvalue solver never converges and
/// `config check` would not return; nor would the loop compute numbers. Found by
/// fuzzing (scenario/tests/config_fuzz.rs).
fn loop_not_computable(config: &ScenarioConfig, period_s: f64) -> Option<FieldError> {
    let observer = match HighGainObserver::new(&config.observer, period_s) {
        Ok(observer) => observer,
        Err(e) => {
            return Some(FieldError::new(
                "observer.eps",
                config.observer.eps,
                format!(
                    "the observer cannot be set up at {} Hz: {e}",
                    1.0 / period_s
                ),
            ))
        }
    };
    let matrix = analysis::closed_loop_matrix(
        &observer.update_for(period_s),
        config.controller.gains_k,
        period_s,
    );
    let largest = matrix.iter().fold(0.0_f64, |m, v| {
        if v.is_finite() {
            m.max(v.abs())
        } else {
            f64::INFINITY
        }
    });
    (largest > MAX_LOOP_ENTRY).then(|| {
        FieldError::new(
            "observer.eps",
            config.observer.eps,
            format!(
                "with `observer.gains_g` = {:?} and `controller.gains_k` = {:?} at {} Hz, the \
                 sampled closed loop has an entry of {largest:e}, beyond {MAX_LOOP_ENTRY:e}: \
                 raise eps or lower the gains",
                config.observer.gains_g.0,
                config.controller.gains_k,
                1.0 / period_s
            ),
        )
    })
}

fn stability_problems(
    config: &ScenarioConfig,
    trajectory: &Trajectory,
    period_s: f64,
) -> Vec<FieldError> {
    let mut problems = Vec::new();
    problems.extend(estimator::hurwitz_error(&config.observer));
    problems.extend(config.controller.hurwitz_error());
    let gains_unstable = !problems.is_empty();
    if let Ok(observer) = HighGainObserver::new(&config.observer, period_s) {
        let radius =
            analysis::closed_loop_spectral_radius(&observer, config.controller.gains_k, period_s);
        if !(radius < 1.0) {
            // Advice that fits this configuration: gains that are not Hurwitz come first,
            // and "discrete" only where it is not already the choice.
            let advice = if gains_unstable {
                "the gains refused above make it so: correct them first".to_owned()
            } else if config.observer.discretization == estimator::Discretization::Discrete {
                // The sampled observer is exact: what the sampling breaks is the outer law.
                "raise the rate or slow the outer law (controller.gains_k)".to_owned()
            } else {
                "raise the rate, raise eps, or use discretization = \"discrete\"".to_owned()
            };
            problems.push(FieldError::new(
                "observer.discretization",
                config.observer.discretization,
                format!(
                    "the sampled closed loop (chain, observer and outer law) at {} Hz with eps = {} \
                     must have spectral radius < 1, but it is {radius:.6}; {advice}",
                    1.0 / period_s,
                    config.observer.eps
                ),
            ));
        }
    }
    if let Some(problem) =
        infeasibility(&config.controller, config.vehicle.gravity_mps2, trajectory)
    {
        problems.push(problem);
    }
    problems
}

/// The peaking guard clamps the estimate's velocity, acceleration and jerk and the snap
/// command; a bound that the reference itself reaches would clamp the reference too, and
/// the vehicle would track it far worse than it should. Each such bound is refused,
/// naming it, the reference's own maximum, and what the presets would set.
fn guard_below_reference(guard: &PeakingGuard, trajectory: &Trajectory, fields: &mut FieldErrors) {
    // A bound is a number even while the guard is off (found by fuzzing: an infinite
    // bound passed, a guard that guards nothing).
    for (field, bound) in [
        ("controller.saturation.velocity_mps", guard.velocity_mps),
        (
            "controller.saturation.acceleration_mps2",
            guard.acceleration_mps2,
        ),
        ("controller.saturation.jerk_mps3", guard.jerk_mps3),
        ("controller.saturation.snap_mps4", guard.snap_mps4),
    ] {
        fields.positive(field, bound);
    }
    if !guard.enabled || !fields.is_empty() {
        return;
    }
    let max_abs = trajectory.max_abs_derivatives(trajectory.duration_s(), 1e-3);
    let bounds = [
        (
            "controller.saturation.velocity_mps",
            guard.velocity_mps,
            "m/s",
        ),
        (
            "controller.saturation.acceleration_mps2",
            guard.acceleration_mps2,
            "m/s^2",
        ),
        ("controller.saturation.jerk_mps3", guard.jerk_mps3, "m/s^3"),
        ("controller.saturation.snap_mps4", guard.snap_mps4, "m/s^4"),
    ];
    let derived = PeakingGuard::for_trajectory(trajectory);
    let derived = [
        derived.velocity_mps,
        derived.acceleration_mps2,
        derived.jerk_mps3,
        derived.snap_mps4,
    ];
    for (k, (field, bound, unit)) in bounds.into_iter().enumerate() {
        let reference = max_abs[k + 1];
        if !(reference < bound) {
            fields.push(FieldError::new(
                field,
                bound,
                format!(
                    "the reference itself reaches {reference:.4} {unit}, so the guard would clamp it;                      the bound must be above that (the presets use five times the reference's                      maximum, at least a small quadrotor's envelope: {:.4} {unit} here)",
                    derived[k]
                ),
            ));
        }
    }
}

/// The first time the reference leaves the controller's feasible set, sampled every
/// millisecond over the trajectory's duration.
fn infeasibility(
    controller: &ControllerConfig,
    gravity: f64,
    trajectory: &Trajectory,
) -> Option<FieldError> {
    let feasible = controller.limits.feasible_set(gravity);
    let step = 1e-3;
    let n = (trajectory.duration_s() / step).ceil() as usize;
    (0..=n).find_map(|i| {
        let t = i as f64 * step;
        let r = trajectory.sample(t);
        controller::flatness::attitude_from_flat(r.derivative(2), r.derivative(3), gravity, &feasible)
            .err()
            .map(|e| {
                FieldError::new(
                    "trajectory",
                    format!("t = {t:.3} s"),
                    format!("the reference must stay feasible for controller.limits over its whole duration: {e}"),
                )
            })
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::preset;
    use estimator::Discretization;
    use quadloop_core::TrajectorySpec;

    #[test]
    fn a_trajectory_edited_beyond_the_peaking_guard_is_refused_naming_the_bound() {
        let mut config = preset("paper").expect("preset");
        // The paper's 6 m, 5 m move in 2 s instead of 10: accelerations above the
        // guard's 0.5 g, which the preset set for the gentle 10 s move.
        config.trajectory = TrajectorySpec::RestToRest {
            from: [0.0; 3],
            to: [6.0, 5.0, 0.0],
            duration_s: 2.0,
        };
        let err = validate(config.clone(), true).expect_err("refused");
        let text = err.to_string();
        assert!(
            text.contains("controller.saturation.acceleration_mps2") && text.contains("4.905"),
            "{text}"
        );
        // Never overridable: a guard that clamps the reference is no experiment.
        assert!(!err.field.is_empty(), "{text}");
        // Raised as it says, it passes the guard check.
        config.controller.saturation =
            PeakingGuard::for_trajectory(&config.trajectory.build("trajectory").expect("builds"));
        if let Err(e) = validate(config, true) {
            assert!(e.field.is_empty(), "{e}");
        }
    }

    #[test]
    fn shipped_presets_pass_except_the_printed_one() {
        for name in crate::config::flyable_presets() {
            let config = preset(name).expect("preset");
            if let Err(e) = validate(config, false) {
                panic!("{name}: {e}");
            }
        }
        let err =
            validate(preset("paper-as-printed").expect("preset"), false).expect_err("refused");
        let text = err.to_string();
        assert!(err.field.is_empty(), "{text}");
        assert!(text.contains("observer.gains_g"), "{text}");
        assert!(text.contains("c1 c2 c3 > c3^2 + c1^2 c4"), "{text}");
        assert!(text.contains("preset `paper`"), "{text}");
        assert!(text.contains("--allow-unstable"), "{text}");
        // Its unstable loop comes from the gains, and it already is discrete: the
        // advice says so, not to choose what is chosen.
        assert!(
            text.contains("the gains refused above make it so"),
            "{text}"
        );
        assert!(!text.contains("use discretization"), "{text}");
        // A discrete observer samples exactly: a loop that is unstable with it has an
        // outer law too fast for the rate (poles at -50 rad/s at 20 Hz), and is told so.
        let mut slow = preset("paper").expect("preset");
        slow.run.rate_hz = 20.0;
        slow.controller.gains_k = [6.25e6, 5e5, 1.5e4, 200.0];
        let text = validate(slow, false).expect_err("unstable").to_string();
        assert!(
            text.contains("raise the rate or slow the outer law (controller.gains_k)"),
            "{text}"
        );
        // An Euler observer with a small eps at 1 kHz is told that "discrete" would do.
        let mut fast = preset("paper").expect("preset");
        fast.observer.eps = 1e-4;
        fast.observer.discretization = estimator::Discretization::Euler;
        let text = validate(fast, false).expect_err("unstable").to_string();
        assert!(
            text.contains("or use discretization = \"discrete\""),
            "{text}"
        );
    }

    #[test]
    fn the_resolved_section_is_what_validation_derived() {
        let scenario = validate(preset("paper").expect("preset"), false).expect("valid");
        let resolved = scenario.resolved();
        assert_eq!(resolved.period_ns, 1_000_000);
        assert_eq!(resolved.period_s(), scenario.period_s);
        assert_eq!(resolved.cycles, scenario.cycles);
        assert_eq!(resolved.duration_s, scenario.trajectory.duration_s());
        let plant_hover = scenario
            .config
            .plant
            .true_params(&scenario.config.vehicle)
            .hover_thrust_n();
        assert_eq!(resolved.initial_thrust_n, plant_hover);
        assert_eq!(
            resolved.initial_position_m,
            scenario.trajectory.sample(0.0).derivative(0)
        );
        assert!(resolved.validate().is_ok());
    }

    #[test]
    fn allow_unstable_records_what_it_overrode() {
        let scenario = validate(preset("paper-as-printed").expect("preset"), true).expect("forced");
        assert!(!scenario.forced.is_empty());
        assert!(scenario
            .forced
            .iter()
            .any(|f| f.contains("observer.gains_g")));
    }

    #[test]
    fn euler_at_250_hz_and_held_exp_are_caught_by_the_sampled_loop() {
        let mut config = preset("nominal").expect("preset");
        config.observer.discretization = Discretization::Euler;
        config.run.rate_hz = 250.0;
        let text = validate(config.clone(), false)
            .expect_err("unstable")
            .to_string();
        assert!(text.contains("spectral radius"), "{text}");
        config.run.rate_hz = 1000.0;
        assert!(validate(config.clone(), false).is_ok());
        config.observer.discretization = Discretization::HeldExp;
        let text = validate(config, false).expect_err("unstable").to_string();
        assert!(text.contains("spectral radius"), "{text}");
    }

    #[test]
    fn field_errors_are_never_overridable() {
        let mut config = preset("paper").expect("preset");
        config.vehicle.mass_kg = -0.4;
        config.run.rate_hz = f64::NAN;
        let err = validate(config, true).expect_err("refused");
        let text = err.to_string();
        assert!(text.contains("`vehicle.mass_kg` = -0.4"), "{text}");
        assert!(text.contains("`loop.rate_hz` = NaN"), "{text}");
        assert!(!text.contains("--allow-unstable"), "{text}");
    }

    /// One change to a configuration.
    type Edit = fn(&mut ScenarioConfig);

    #[test]
    fn a_name_that_is_not_a_plain_name_is_refused() {
        for bad in [
            "/../../../../tmp/x".to_owned(),
            "a/b".to_owned(),
            "x\0y".to_owned(),
            "n".repeat(5000),
            String::new(),
            ".".to_owned(),
            "..".to_owned(),
            "caf\u{e9}".to_owned(),
        ] {
            let mut config = preset("paper").expect("preset");
            config.name = bad.clone();
            let err = validate(config, true).expect_err("refused");
            let text = err.to_string();
            assert!(
                text.contains("`name` = ") && text.contains("1 to 64 characters from A-Z"),
                "{bad:?}: {text}"
            );
        }
        for good in ["paper", "my-run_2.v1", &"n".repeat(64)] {
            assert_eq!(check_name(good), Ok(()), "{good}");
        }
    }

    #[test]
    fn every_bound_that_depends_on_the_run_names_the_run() {
        let paper = || preset("paper").expect("preset");
        let cases: [(Edit, &str, &str); 8] = [
            (
                |c| c.deadlines.failsafe_silence_ms = 1e300,
                "deadlines.failsafe_silence_ms",
                "10000 ms",
            ),
            (
                |c| c.deadlines.stall_threshold_ms = 2e4,
                "deadlines.stall_threshold_ms",
                "10000 ms",
            ),
            (
                |c| c.deadlines.warmup_ms = 999999999999.0,
                "deadlines.warmup_ms",
                "no cycle is judged",
            ),
            (
                |c| c.evaluation.settle_s = 1e9,
                "evaluation.settle_s",
                "the run lasts 10 s (10000 cycles)",
            ),
            (
                |c| c.deadlines.stage_budget_periods = [5.0; 3],
                "deadlines.stage_budget_periods",
                "sum to 15 periods",
            ),
            (
                |c| c.deadlines.deadline_periods = 4294967295.0,
                "deadlines.deadline_periods",
                "10000 cycles",
            ),
            (
                |c| {
                    c.run.duration_s = Some(0.0006);
                    c.evaluation.settle_s = 0.0;
                    c.deadlines.warmup_ms = 0.5;
                    c.deadlines.stall_threshold_ms = 0.5;
                    c.deadlines.failsafe_silence_ms = 0.5;
                },
                "deadlines.warmup_ms",
                "(1 cycles)",
            ),
            (
                |c| c.evaluation.settle_s = 10.5,
                "evaluation.settle_s",
                "the reference's (10 s)",
            ),
        ];
        for (set, field, says) in cases {
            let mut config = paper();
            set(&mut config);
            let err = validate(config, true).expect_err("refused");
            let text = err.to_string();
            assert!(!err.field.is_empty(), "{text}");
            assert!(
                text.contains(&format!("`{field}` = ")) && text.contains(says),
                "{field}: {text}"
            );
        }
        // A run shortened below the settle time runs, its estimation error not measured.
        let mut config = paper();
        config.run.duration_s = Some(0.5);
        assert!(validate(config, false).is_ok());
        let mut config = paper();
        config.deadlines.deadline_periods = 2.0;
        config.deadlines.stage_budget_periods = [0.5, 0.5, 1.0];
        assert!(validate(config, false).is_ok());
    }

    #[test]
    fn a_vehicle_beyond_any_rotorcraft_is_refused() {
        let cases: [(Edit, &str); 6] = [
            (|c| c.vehicle.mass_kg = 1e308, "`vehicle.mass_kg` = 1e308"),
            // Found by fuzzing (scenario/tests/config_fuzz.rs): accepted, then the
            // run ended in its first cycle, the estimate no longer a number.
            (
                |c| c.plant.noise.std_m = 1e300,
                "`plant.noise.std_m` = 1e300",
            ),
            // Also found by fuzzing: every run "diverged" in its first cycle.
            (
                |c| c.evaluation.divergence_m = 1e-300,
                "`evaluation.divergence_m` = 1e-300",
            ),
            (|c| c.vehicle.ix_kgm2 = 1e300, "`vehicle.ix_kgm2` = 1e300"),
            (|c| c.vehicle.ix_kgm2 = 1e-300, "`vehicle.ix_kgm2` = 1e-300"),
            (|c| c.plant.mass_scale = 1e300, "`plant.mass_scale` = 1e300"),
        ];
        for (set, says) in cases {
            let mut config = preset("paper").expect("preset");
            set(&mut config);
            let text = validate(config, true).expect_err("refused").to_string();
            assert!(
                text.contains(says) && text.contains("must be a finite number in ["),
                "{text}"
            );
        }
    }

    /// Found by fuzzing (scenario/tests/config_fuzz.rs): `config check` never
    /// returned, the eigenvalue solver looping on a matrix that was not finite; and a
    /// true vehicle no rigid body is, whose numbers left the floats within cycles.
    #[test]
    fn configurations_whose_numbers_cannot_be_computed_are_refused() {
        let cases: [(Edit, &str); 3] = [
            (
                |c| c.controller.gains_k[0] = 1e300,
                "`observer.eps` = 0.005: with",
            ),
            (
                |c| c.controller.saturation.acceleration_mps2 = f64::INFINITY,
                "`controller.saturation.acceleration_mps2` = inf: must be a finite number > 0",
            ),
            (
                |c| {
                    c.vehicle.iz_kgm2 = 1e-9;
                    c.plant.inertia_scale = [0.1, 1.0, 1.0];
                },
                "`plant.inertia_scale` = [0.1, 1.0, 1.0]: the scaled moments are no rigid body's",
            ),
        ];
        for (set, says) in cases {
            let mut config = preset("paper").expect("preset");
            set(&mut config);
            let err = validate(config, true).expect_err("refused");
            let text = err.to_string();
            assert!(!err.field.is_empty(), "{text}");
            assert!(text.contains(says), "{text}");
        }
    }

    #[test]
    fn an_infeasible_trajectory_is_refused_with_its_time() {
        let mut config = preset("nominal").expect("preset");
        // 6 m in 1 s needs far more than 60 degrees of tilt.
        config.trajectory = quadloop_core::TrajectorySpec::RestToRest {
            from: [0.0; 3],
            to: [6.0, 0.0, 0.0],
            duration_s: 1.0,
        };
        // A guard raised to the fast move, so that the feasibility check is reached.
        config.controller.saturation =
            PeakingGuard::for_trajectory(&config.trajectory.build("trajectory").expect("builds"));
        let text = validate(config, false).expect_err("infeasible").to_string();
        assert!(
            text.contains("trajectory") && text.contains("tilt"),
            "{text}"
        );
    }

    #[test]
    fn an_eps_far_below_the_noise_rule_is_warned_of_naming_both_fields() {
        let mut c = crate::config::preset("paper").expect("preset");
        c.plant.noise.std_m = 1e-3;
        let warning = eps_below_noise_rule(&c).expect("warned");
        assert!(warning.contains("`observer.eps` = 0.005"), "{warning}");
        assert!(
            warning.contains("`plant.noise.std_m` = 0.001 m: 0.100"),
            "{warning}"
        );
        assert!(warning.contains("8.0e3 m/s^3"), "{warning}");
        // An adaptive eps from 0.005, the rule's own eps, the noise-free paper and the
        // `noisy` preset: no warning.
        c.observer.adaptive_eps = Some(estimator::adaptive::AdaptiveEps::recommended());
        assert_eq!(eps_below_noise_rule(&c), None);
        c.observer.adaptive_eps = None;
        c.observer.eps = estimator::ObserverConfig::eps_for_noise(1e-3);
        assert_eq!(eps_below_noise_rule(&c), None);
        for name in ["paper", "noisy"] {
            let p = crate::config::preset(name).expect("preset");
            assert_eq!(eps_below_noise_rule(&p), None, "{name}");
        }
    }
}
