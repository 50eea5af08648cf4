//! Fuzzing the scenario configuration: the parser (`config::from_toml`), the validation
//! `supervisor config check` runs (`validate::validate`), and what a run then builds from
//! an accepted configuration (docs/reliability.md, Fuzzing).
//!
//! The generators are structure-aware: a case starts from a built-in preset (or one of
//! the other trajectory kinds, an adaptive eps, faults, a duration), as
//! `supervisor config show` prints it, and mutates its TOML table: a leaf set to an
//! extreme or wrong-typed value, a key removed or added, an array resized, the name
//! replaced by one that is not a name. Other targets feed the parser arbitrary bytes,
//! truncated presets and presets with bytes spliced in.
//!
//! Asserted on every case: no panic; every refusal names a field of the schema (a parse
//! error names the key it is about; a validation error's field is a path of the schema
//! and the message shows it as `` `path` = value``); a non-finite number is always
//! refused, naming its field; and every configuration that `config check` accepts is
//! accepted by everything a run builds from it: the `[resolved]` values, the three
//! processes' reads of the run's scenario file and their set-up, the fault plans, the
//! deadline monitor's times, the in-process loop (a few cycles of it, which must not
//! diverge), and the run's scenario file read back as a configuration.
//!
//! `QUADLOOP_FUZZ_CASES=N` runs N cases per target instead of the defaults (sized for
//! the CI's budget); each target prints the cases it ran and its time.

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use controller::ControlError;
use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};

/// 32 bytes from the clock and the process, for a campaign's cases.
fn rand_seed() -> [u8; 32] {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let mut seed = [0u8; 32];
    seed[..16].copy_from_slice(&now.to_le_bytes());
    seed[16..20].copy_from_slice(&std::process::id().to_le_bytes());
    seed
}
use quadloop_core::config_file;
use quadloop_core::{ResolvedRun, RigidBodyState, TrajectorySpec, VehicleParams};
use scenario::config::{self, ScenarioConfig};
use scenario::record::Divergence;
use scenario::validate::{self, Scenario};
use serde::Deserialize;

/// Cases per target: `QUADLOOP_FUZZ_CASES`, or `default`.
fn cases(default: u32) -> u32 {
    match std::env::var("QUADLOOP_FUZZ_CASES") {
        Ok(text) => text
            .trim()
            .parse()
            .unwrap_or_else(|_| panic!("QUADLOOP_FUZZ_CASES = {text:?}: give a whole number")),
        Err(_) => default,
    }
}

/// Runs `test` on `cases` inputs of `strategy` and reports how many ran and how long.
fn fuzz<S: Strategy>(
    target: &str,
    default_cases: u32,
    strategy: S,
    test: impl Fn(S::Value) -> Result<(), TestCaseError>,
) where
    S::Value: std::fmt::Debug,
{
    // The suite's default run is the same every time (no failure by chance in CI); a
    // campaign (`QUADLOOP_FUZZ_CASES` set) draws new cases each time.
    let rng = if std::env::var_os("QUADLOOP_FUZZ_CASES").is_some() {
        TestRng::from_seed(RngAlgorithm::ChaCha, &rand_seed())
    } else {
        TestRng::deterministic_rng(RngAlgorithm::ChaCha)
    };
    let config = Config {
        cases: cases(default_cases),
        // A failure is reported (shrunk) here; nothing is written into the source tree.
        failure_persistence: None,
        // Shrinking a slow case could take longer than the campaign.
        max_shrink_iters: 256,
        max_shrink_time: 60_000,
        ..Config::default()
    };
    let mut runner = TestRunner::new_with_rng(config, rng);
    let started = Instant::now();
    let ran = std::cell::Cell::new(0u64);
    let slowest = std::cell::Cell::new(Duration::ZERO);
    let result = runner.run(&strategy, |input| {
        ran.set(ran.get() + 1);
        let started = Instant::now();
        let verdict = test(input);
        slowest.set(slowest.get().max(started.elapsed()));
        verdict
    });
    eprintln!(
        "fuzz {target}: {} cases in {:.1} s (the slowest {:.3} s)",
        ran.get(),
        started.elapsed().as_secs_f64(),
        slowest.get().as_secs_f64()
    );
    if let Err(e) = result {
        panic!("fuzz {target}: {e}");
    }
}

// ---------------------------------------------------------------------------------
// The starting points: every preset, and the schema's other shapes.
// ---------------------------------------------------------------------------------

/// The other trajectory kinds and optional sections, each replacing or adding to a
/// preset's (values a hand-written scenario would plausibly give).
const VARIANTS: &[&str] = &[
    "",
    "[trajectory]\nkind = \"hover\"\npoint = [0.0, 0.0, 1.0]\nduration_s = 2.0\n",
    "[trajectory]\nkind = \"circle\"\ncenter = [0.0, 0.0]\nradius_m = 1.0\nfrequency_hz = 0.1\naltitude_m = 1.0\nspin_up_s = 3.0\nduration_s = 8.0\n",
    "[trajectory]\nkind = \"waypoints\"\npoints = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.5], [1.0, 1.0, 0.5]]\ndurations_s = [4.0, 4.0]\n",
    "[faults]\ninject = [\"delay:estimator:3:every=100\", \"kill:plant:t=2.5\", \"drop:controller:every=50\", \"corrupt:plant:nan:at=10\"]\n",
    "[loop]\nrate_hz = 500.0\nduration_s = 3.0\n",
];

/// The text of preset `preset` with variant `variant` merged in, as a table.
fn seed_table(preset: usize, variant: usize) -> toml::Table {
    let (name, _) = config::PRESETS[preset % config::PRESETS.len()];
    let text = config::to_toml(&config::preset(name).expect("a listed preset exists"));
    let mut table: toml::Table = toml::from_str(&text).expect("a preset's TOML parses");
    let extra: toml::Table =
        toml::from_str(VARIANTS[variant % VARIANTS.len()]).expect("a variant's TOML parses");
    for (section, value) in extra {
        table.insert(section, value);
    }
    table
}

/// One step of a path into a TOML document.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
enum Step {
    Key(String),
    Index(usize),
}

type Path = Vec<Step>;

/// `a.b[2]`, as validation names fields.
fn path_name(path: &[Step]) -> String {
    let mut out = String::new();
    for step in path {
        match step {
            Step::Key(k) => {
                if !out.is_empty() {
                    out.push('.');
                }
                out.push_str(k);
            }
            Step::Index(i) => out.push_str(&format!("[{i}]")),
        }
    }
    out
}

/// `path_name` without the indices: the schema's name of the field.
fn schema_name(field: &str) -> String {
    let mut out = String::new();
    let mut in_index = false;
    for c in field.chars() {
        match c {
            '[' => in_index = true,
            ']' => in_index = false,
            _ if !in_index => out.push(c),
            _ => {}
        }
    }
    out
}

/// Every value's path in `value` (tables and arrays too, and their elements).
fn paths(value: &toml::Value, prefix: &mut Path, out: &mut Vec<Path>) {
    match value {
        toml::Value::Table(t) => {
            for (k, v) in t {
                prefix.push(Step::Key(k.clone()));
                out.push(prefix.clone());
                paths(v, prefix, out);
                prefix.pop();
            }
        }
        toml::Value::Array(a) => {
            for (i, v) in a.iter().enumerate() {
                prefix.push(Step::Index(i));
                out.push(prefix.clone());
                paths(v, prefix, out);
                prefix.pop();
            }
        }
        _ => {}
    }
}

fn all_paths(table: &toml::Table) -> Vec<Path> {
    let mut out = Vec::new();
    paths(
        &toml::Value::Table(table.clone()),
        &mut Vec::new(),
        &mut out,
    );
    out
}

/// The schema's field names: every path of every starting point, without indices.
fn schema() -> BTreeSet<String> {
    let mut names = BTreeSet::new();
    for preset in 0..config::PRESETS.len() {
        for variant in 0..VARIANTS.len() {
            for path in all_paths(&seed_table(preset, variant)) {
                names.insert(schema_name(&path_name(&path)));
            }
        }
    }
    names
}

fn get_mut<'a>(table: &'a mut toml::Table, path: &[Step]) -> Option<&'a mut toml::Value> {
    let (first, rest) = path.split_first()?;
    let Step::Key(k) = first else { return None };
    let mut value = table.get_mut(k)?;
    for step in rest {
        value = match (step, value) {
            (Step::Key(k), toml::Value::Table(t)) => t.get_mut(k)?,
            (Step::Index(i), toml::Value::Array(a)) => a.get_mut(*i)?,
            _ => return None,
        };
    }
    Some(value)
}

/// Removes the value at `path`; whether there was one.
fn remove(table: &mut toml::Table, path: &[Step]) -> bool {
    let Some((last, parent)) = path.split_last() else {
        return false;
    };
    match (parent.is_empty(), last) {
        (true, Step::Key(k)) => table.remove(k).is_some(),
        (false, _) => match (get_mut(table, parent), last) {
            (Some(toml::Value::Table(t)), Step::Key(k)) => t.remove(k).is_some(),
            (Some(toml::Value::Array(a)), Step::Index(i)) if *i < a.len() => {
                a.remove(*i);
                true
            }
            _ => false,
        },
        _ => false,
    }
}

// ---------------------------------------------------------------------------------
// The values and mutations.
// ---------------------------------------------------------------------------------

/// Numbers at and beyond every edge: zeros, signs, the float range's ends, integers
/// that only fit some types, and the non-finite ones.
const EDGE_FLOATS: &[f64] = &[
    0.0,
    -0.0,
    -1.0,
    1.0,
    0.5,
    2.0,
    1e300,
    -1e300,
    1e-300,
    -1e-300,
    1e308,
    f64::MAX,
    f64::MIN_POSITIVE,
    5e-324,
    1e9,
    1e6,
    1e-9,
    4294967295.0,
    999999999999.0,
    1.8446744073709552e19,
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
];

const EDGE_INTEGERS: &[i64] = &[
    0,
    -1,
    1,
    2,
    3,
    1000,
    1001,
    65535,
    4294967295,
    4294967296,
    999999999999,
    i64::MAX,
    i64::MIN,
];

/// Strings that are numbers or enum names in the wrong form, and names that are paths.
const EDGE_STRINGS: &[&str] = &[
    "",
    "NaN",
    "nan",
    "inf",
    "-inf",
    "1e300",
    "0",
    "discrete",
    "euler",
    "held-exp",
    "measured",
    "nominal",
    "first-measurement",
    "zero",
    "plant-hover",
    "nominal-hover",
    "rest-to-rest",
    "hover",
    "circle",
    "waypoints",
    "figure-eight",
    "/../../../../tmp/x",
    "..",
    ".",
    "a/b",
    "x\0y",
    "kill:plant:t=1e300",
    "delay:estimator:0:every=0",
    "corrupt:plant:nan:at=18446744073709551615",
];

/// Characters a name (or a key) is drawn from: plain ones, separators, controls,
/// quotes and non-ASCII.
const NAME_CHARS: &[char] = &[
    'a', 'Z', '0', '9', '.', '_', '-', '/', '\\', '\0', '\n', '\t', ' ', '"', '\'', '=', '[', ']',
    '#', 'é', '\u{202e}', '\u{feff}', '💥',
];

fn edge_string() -> impl Strategy<Value = String> {
    prop_oneof![
        proptest::sample::select(EDGE_STRINGS).prop_map(str::to_owned),
        proptest::collection::vec(proptest::sample::select(NAME_CHARS), 0..80)
            .prop_map(|chars| chars.into_iter().collect()),
        (proptest::sample::select(NAME_CHARS), 60usize..6000)
            .prop_map(|(c, n)| std::iter::repeat_n(c, n).collect()),
    ]
}

/// A value of any TOML type, weighted towards numbers at the edges.
fn value() -> impl Strategy<Value = toml::Value> {
    let leaf = prop_oneof![
        6 => proptest::sample::select(EDGE_FLOATS).prop_map(toml::Value::Float),
        2 => any::<f64>().prop_map(toml::Value::Float),
        3 => proptest::sample::select(EDGE_INTEGERS).prop_map(toml::Value::Integer),
        1 => any::<i64>().prop_map(toml::Value::Integer),
        3 => edge_string().prop_map(toml::Value::String),
        1 => any::<bool>().prop_map(toml::Value::Boolean),
    ];
    leaf.prop_recursive(2, 16, 8, |inner| {
        prop_oneof![
            proptest::collection::vec(inner.clone(), 0..8).prop_map(toml::Value::Array),
            proptest::collection::btree_map(
                proptest::collection::vec(
                    proptest::sample::select(&['a', 'k', '_', 'z'][..]),
                    1..12
                )
                .prop_map(|c| c.into_iter().collect::<String>()),
                inner,
                0..3,
            )
            .prop_map(|m| toml::Value::Table(m.into_iter().collect())),
        ]
    })
}

/// One change to a starting point. Indices pick among the paths the starting point has.
#[derive(Debug, Clone)]
enum Mutation {
    /// A value replaced by another (of any type).
    Set(Index, toml::Value),
    /// A number replaced by one at an edge, of the same TOML type (a float stays a
    /// float), so that it reaches validation rather than the parser.
    Number(Index, f64, i64),
    /// A number multiplied (a plausible value made implausible, or the other way).
    Scale(Index, f64),
    /// A key or an array element removed.
    Remove(Index),
    /// A key the schema does not have, added to a table.
    Extra(Index, String, toml::Value),
    /// An array made shorter or longer (padded with copies of its last element or junk).
    Resize(Index, usize, bool),
    /// The name replaced.
    Name(String),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        5 => (any::<Index>(), value()).prop_map(|(i, v)| Mutation::Set(i, v)),
        8 => (
            any::<Index>(),
            prop_oneof![3 => proptest::sample::select(EDGE_FLOATS), 1 => any::<f64>()],
            proptest::sample::select(EDGE_INTEGERS)
        )
            .prop_map(|(i, f, n)| Mutation::Number(i, f, n)),
        4 => (
            any::<Index>(),
            proptest::sample::select(&[0.0, -1.0, 1e-3, 0.1, 0.5, 0.9, 1.1, 2.0, 10.0, 1e3, 1e6, 1e12][..])
        )
            .prop_map(|(i, f)| Mutation::Scale(i, f)),
        2 => any::<Index>().prop_map(Mutation::Remove),
        1 => (any::<Index>(), edge_string(), value()).prop_map(|(i, k, v)| Mutation::Extra(i, k, v)),
        2 => (any::<Index>(), 0usize..8, any::<bool>()).prop_map(|(i, n, junk)| Mutation::Resize(i, n, junk)),
        2 => edge_string().prop_map(Mutation::Name),
    ]
}

/// A mutated starting point: the TOML text, and the paths of the values it changed.
#[derive(Debug, Clone)]
struct Mutated {
    text: String,
    /// Paths mutated (or the table a key was added to), each with whether the value
    /// put there is a non-finite float.
    touched: Vec<(Path, bool)>,
    /// Keys added that the schema does not have.
    added_keys: Vec<String>,
}

/// Stops expecting a refusal at the paths changed so far (their values may have moved
/// or gone).
fn forget_non_finite(touched: &mut [(Path, bool)]) {
    for (_, non_finite) in touched.iter_mut() {
        *non_finite = false;
    }
}

/// The paths of `candidates` that hold numbers in `table`.
fn numbers<'a>(table: &toml::Table, candidates: &'a [Path]) -> Vec<&'a Path> {
    let mut table = table.clone();
    candidates
        .iter()
        .filter(|p| {
            matches!(
                get_mut(&mut table, p),
                Some(toml::Value::Float(_) | toml::Value::Integer(_))
            )
        })
        .collect()
}

fn apply(mut table: toml::Table, mutations: &[Mutation]) -> Mutated {
    let mut touched = Vec::new();
    let mut added_keys = Vec::new();
    for m in mutations {
        let candidates = all_paths(&table);
        if candidates.is_empty() {
            break;
        }
        match m {
            Mutation::Set(i, v) => {
                let path = i.get(&candidates).clone();
                if let Some(slot) = get_mut(&mut table, &path) {
                    *slot = v.clone();
                    let non_finite = matches!(v, toml::Value::Float(f) if !f.is_finite());
                    touched.push((path, non_finite));
                }
            }
            Mutation::Number(i, float, integer) => {
                let numbers = numbers(&table, &candidates);
                if numbers.is_empty() {
                    continue;
                }
                let path = (*i.get(&numbers)).clone();
                if let Some(slot) = get_mut(&mut table, &path) {
                    *slot = match slot {
                        toml::Value::Integer(_) => toml::Value::Integer(*integer),
                        _ => toml::Value::Float(*float),
                    };
                    touched.push((
                        path,
                        matches!(slot, toml::Value::Float(f) if !f.is_finite()),
                    ));
                }
            }
            Mutation::Scale(i, factor) => {
                let numbers = numbers(&table, &candidates);
                if numbers.is_empty() {
                    continue;
                }
                let path = (*i.get(&numbers)).clone();
                if let Some(slot) = get_mut(&mut table, &path) {
                    let scaled = match slot {
                        toml::Value::Float(f) => toml::Value::Float(*f * factor),
                        toml::Value::Integer(n) => {
                            toml::Value::Integer((*n as f64 * factor) as i64)
                        }
                        _ => continue,
                    };
                    *slot = scaled;
                    touched.push((path, false));
                }
            }
            Mutation::Remove(i) => {
                let path = i.get(&candidates).clone();
                // Paths after a removed element move: an earlier value's path is no
                // longer known.
                forget_non_finite(&mut touched);
                if remove(&mut table, &path) {
                    touched.push((path, false));
                }
            }
            Mutation::Extra(i, key, v) => {
                let tables: Vec<Path> = std::iter::once(Vec::new())
                    .chain(candidates.iter().cloned())
                    .filter(|p| {
                        p.is_empty()
                            || matches!(get_mut(&mut table.clone(), p), Some(toml::Value::Table(_)))
                    })
                    .collect();
                let path = i.get(&tables).clone();
                let target = if path.is_empty() {
                    Some(&mut table)
                } else {
                    match get_mut(&mut table, &path) {
                        Some(toml::Value::Table(t)) => Some(t),
                        _ => None,
                    }
                };
                if let Some(t) = target {
                    if !t.contains_key(key) {
                        t.insert(key.clone(), v.clone());
                        added_keys.push(key.clone());
                        touched.push((path, false));
                    }
                }
            }
            Mutation::Resize(i, len, junk) => {
                let arrays: Vec<&Path> = candidates
                    .iter()
                    .filter(|p| {
                        matches!(get_mut(&mut table.clone(), p), Some(toml::Value::Array(_)))
                    })
                    .collect();
                if arrays.is_empty() {
                    continue;
                }
                let path = (*i.get(&arrays)).clone();
                forget_non_finite(&mut touched);
                if let Some(toml::Value::Array(a)) = get_mut(&mut table, &path) {
                    let pad = if *junk {
                        toml::Value::String("junk".to_owned())
                    } else {
                        a.last().cloned().unwrap_or(toml::Value::Float(1.0))
                    };
                    a.resize(*len, pad);
                    touched.push((path, false));
                }
            }
            Mutation::Name(name) => {
                table.insert("name".to_owned(), toml::Value::String(name.clone()));
                touched.push((vec![Step::Key("name".to_owned())], false));
            }
        }
    }
    let text = toml::to_string(&table).unwrap_or_default();
    // A value changed again later (or inside a table replaced later) holds what the
    // later change put there: only the last change of a path is expected refused.
    let mut last_changes: Vec<(Path, bool)> = Vec::new();
    for (path, non_finite) in touched.into_iter().rev() {
        let overwritten = last_changes
            .iter()
            .any(|(later, _)| path.starts_with(later));
        last_changes.push((path, non_finite && !overwritten));
    }
    last_changes.reverse();
    let touched = last_changes;
    Mutated {
        text,
        touched,
        added_keys,
    }
}

fn mutated() -> impl Strategy<Value = Mutated> {
    (
        0..config::PRESETS.len(),
        0..VARIANTS.len(),
        proptest::collection::vec(mutation(), 1..4),
    )
        .prop_map(|(preset, variant, mutations)| apply(seed_table(preset, variant), &mutations))
}

// ---------------------------------------------------------------------------------
// What a run builds from an accepted configuration.
// ---------------------------------------------------------------------------------

/// The plant's, the estimator's and the controller's reads of a run's scenario file
/// (the same sections as `PlantScenario`, `EstimatorScenario`, `ControllerScenario`).
#[derive(Deserialize)]
struct PlantView {
    vehicle: VehicleParams,
    plant: plant::PlantConfig,
    #[serde(deserialize_with = "ResolvedRun::deserialize_checked")]
    resolved: ResolvedRun,
}

#[derive(Deserialize)]
struct EstimatorView {
    observer: estimator::ObserverConfig,
    #[serde(deserialize_with = "ResolvedRun::deserialize_checked")]
    resolved: ResolvedRun,
}

#[derive(Deserialize)]
struct ControllerView {
    vehicle: VehicleParams,
    controller: controller::ControllerConfig,
    trajectory: TrajectorySpec,
    #[serde(deserialize_with = "ResolvedRun::deserialize_checked")]
    resolved: ResolvedRun,
}

/// Cycles of the in-process loop run for each accepted configuration.
const SIM_CYCLES: u64 = 20;

/// Everything a run builds from `scenario` accepts it; an error names what refused.
fn a_run_accepts(scenario: &Scenario) -> Result<(), String> {
    let resolved = scenario.resolved();
    resolved
        .validate()
        .map_err(|e| format!("[resolved] refused: {e}"))?;
    // The run's scenario file, as `launcher::write_scenario` writes it.
    let mut written = scenario.config.clone();
    written.run.duration_s = Some(scenario.duration_s);
    let text = format!(
        "{}\n{}",
        config::to_toml(&written),
        resolved.to_toml_section()
    );
    let origin = "scenario.toml";
    let plant_view: PlantView =
        config_file::parse(&text, origin).map_err(|e| format!("the plant's read: {e}"))?;
    let estimator_view: EstimatorView =
        config_file::parse(&text, origin).map_err(|e| format!("the estimator's read: {e}"))?;
    let controller_view: ControllerView =
        config_file::parse(&text, origin).map_err(|e| format!("the controller's read: {e}"))?;
    for view in [
        plant_view.resolved,
        estimator_view.resolved,
        controller_view.resolved,
    ] {
        if view != resolved {
            return Err(format!(
                "[resolved] read back as {view:?}, written {resolved:?}"
            ));
        }
    }
    plant::Plant::new(
        &plant_view.plant,
        &plant_view.vehicle,
        RigidBodyState::at_rest(resolved.initial_position_m),
    )
    .map_err(|e| format!("the plant's set-up: {e}"))?;
    estimator::HighGainObserver::new(&estimator_view.observer, resolved.period_s())
        .map_err(|e| format!("the estimator's set-up: {e}"))?;
    controller_view
        .trajectory
        .build("trajectory")
        .map_err(|e| format!("the controller's trajectory: {e}"))?;
    controller::FlatnessController::new(
        &controller_view.controller,
        &controller_view.vehicle,
        resolved.initial_thrust_n,
    )
    .map_err(|e| format!("the controller's set-up: {e}"))?;
    for role in bus::Role::ALL {
        for mode in [bus::Mode::Realtime, bus::Mode::Lockstep] {
            bus::fault::FaultPlan::for_role(
                &scenario.config.faults.inject,
                role,
                mode,
                scenario.period_ns,
            )
            .map_err(|e| format!("the {role:?}'s faults: {e}"))?;
        }
    }
    // The supervisor's times: the silence limit as a `Duration`, a deadline of at
    // least a nanosecond, and a cycle judged after the warm-up.
    let d = &scenario.config.deadlines;
    Duration::try_from_secs_f64(d.failsafe_silence_ms / 1e3)
        .map_err(|e| format!("deadlines.failsafe_silence_ms as a Duration: {e}"))?;
    let monitor = timing::deadline::DeadlineMonitor::new(d, scenario.period_ns);
    if monitor.deadline_ns() == 0 {
        return Err(format!(
            "a deadline of 0 ns from deadline_periods = {} at {} ns a period",
            d.deadline_periods, scenario.period_ns
        ));
    }
    let first = d.first_judged_cycle(scenario.period_ns);
    if first >= scenario.cycles {
        return Err(format!(
            "no cycle judged: the first is {first} of {}",
            scenario.cycles
        ));
    }
    // The run's scenario file read back as a configuration resolves the same run.
    let mut back = config::from_toml(&text, origin).map_err(|e| format!("read back: {e}"))?;
    back.resolved = None;
    let again = validate::validate(back, !scenario.forced.is_empty())
        .map_err(|e| format!("read back, validated: {e}"))?;
    if again.resolved() != resolved {
        return Err(format!(
            "read back, resolves {:?}, not {resolved:?}",
            again.resolved()
        ));
    }
    // The in-process loop: set up, and its first cycles keep their numbers finite (a
    // configuration whose numbers leave the floating-point range at once is nonsense
    // that was accepted). Ending infeasible or beyond the divergence limit is an
    // outcome a run reports, not a refusal: noise at low gravity may do that.
    let mut sim = scenario::sim::InProcessLoop::new(scenario)
        .map_err(|e| format!("the sim's set-up: {e}"))?;
    for k in 0..scenario.cycles.min(SIM_CYCLES) {
        match sim.cycle(k) {
            Ok(_) => {}
            Err(
                e @ (Divergence::NonFiniteState
                | Divergence::Observer(_)
                | Divergence::Controller(
                    ControlError::NonFiniteState | ControlError::NonFiniteInput { .. },
                )),
            ) => {
                // Forced through, or warned of (an eps far below the noise rule, which
                // a noise study may want): numbers lost is what was asked for.
                if scenario.forced.is_empty() && scenario.warnings.is_empty() {
                    return Err(format!(
                        "the sim's numbers left the floats in cycle {k}: {e}"
                    ));
                }
                break;
            }
            Err(_) => break,
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------
// The checks on every case.
// ---------------------------------------------------------------------------------

/// What became of one configuration text.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Verdict {
    ParseError,
    FieldError,
    StabilityOnly,
    Accepted,
}

/// `config check` on `text`: parse, validate (without and with `--allow-unstable`),
/// and every refusal well-formed; every acceptance accepted by the run too.
fn check(text: &str, schema: &BTreeSet<String>) -> Result<(Verdict, Vec<String>), TestCaseError> {
    let origin = "fuzz.toml";
    let config = match config::from_toml(text, origin) {
        Ok(c) => c,
        Err(e) => {
            let message = e.to_string();
            prop_assert!(message.contains(origin), "{message}");
            return Ok((Verdict::ParseError, vec![message]));
        }
    };
    let mut config: ScenarioConfig = config;
    config.resolved = None;
    let strict = validate::validate(config.clone(), false);
    let forced = validate::validate(config, true);
    let mut refused_fields = Vec::new();
    for failure in [&strict, &forced]
        .into_iter()
        .filter_map(|r| r.as_ref().err())
    {
        let message = failure.to_string();
        prop_assert!(
            !failure.field.is_empty() || !failure.stability.is_empty(),
            "a refusal with no reason: {message}"
        );
        for e in failure.field.iter().chain(&failure.stability) {
            prop_assert!(
                schema.contains(&schema_name(&e.field)),
                "refused naming `{}`, not a field of the schema: {message}",
                e.field
            );
            prop_assert!(message.contains(&format!("`{}` = ", e.field)), "{message}");
            prop_assert!(!e.expected.is_empty(), "no reason given: {message}");
            refused_fields.push(e.field.clone());
        }
    }
    let verdict = match (&strict, &forced) {
        (Ok(s), _) => {
            prop_assert!(
                forced.is_ok(),
                "accepted, but refused with --allow-unstable"
            );
            if let Err(e) = a_run_accepts(s) {
                return Err(TestCaseError::fail(format!(
                    "`config check` accepts it, a run does not: {e}\n{text}"
                )));
            }
            Verdict::Accepted
        }
        (Err(f), Ok(s)) => {
            prop_assert!(f.field.is_empty(), "field errors overridden: {f}");
            if let Err(e) = a_run_accepts(s) {
                return Err(TestCaseError::fail(format!(
                    "`config check --allow-unstable` accepts it, a run does not: {e}\n{text}"
                )));
            }
            Verdict::StabilityOnly
        }
        (Err(_), Err(f)) => {
            prop_assert!(
                !f.field.is_empty(),
                "only stability refused, yet forced fails: {f}"
            );
            Verdict::FieldError
        }
    };
    Ok((verdict, refused_fields))
}

#[test]
fn every_starting_point_is_what_the_presets_are() {
    let schema = schema();
    for preset in 0..config::PRESETS.len() {
        for variant in 0..VARIANTS.len() {
            let text = toml::to_string(&seed_table(preset, variant)).expect("serializes");
            let (verdict, fields) = check(&text, &schema).expect("well-formed");
            let name = config::PRESETS[preset].0;
            // `paper-as-printed` exists to be refused, for stability alone.
            let expected = if name == "paper-as-printed" {
                Verdict::StabilityOnly
            } else {
                Verdict::Accepted
            };
            assert_eq!(verdict, expected, "{name} + variant {variant}: {fields:?}");
        }
    }
}

#[test]
fn mutated_configurations_are_refused_naming_the_field_or_run() {
    let schema = schema();
    let counts = std::cell::RefCell::new([0u64; 4]);
    fuzz("config mutations", 400, mutated(), |m| {
        let (verdict, refused) = check(&m.text, &schema)?;
        counts.borrow_mut()[verdict as usize] += 1;
        match verdict {
            Verdict::ParseError => {
                // The parser names the key: one of the keys the mutations touched (or
                // the section holding it), or the key that was added.
                let message = &refused[0];
                let named = m.touched.iter().any(|(path, _)| {
                    path.iter()
                        .any(|s| matches!(s, Step::Key(k) if message.contains(k.as_str())))
                }) || m.added_keys.iter().any(|k| message.contains(k.as_str()));
                prop_assert!(
                    named,
                    "the error names no key that was changed: {message}\n{m:?}"
                );
            }
            Verdict::FieldError | Verdict::StabilityOnly | Verdict::Accepted => {
                // A non-finite number that parsed is refused, naming its field.
                for (path, non_finite) in &m.touched {
                    if *non_finite {
                        let name = path_name(path);
                        prop_assert!(
                            refused.iter().any(|f| f == &name || name.starts_with(&format!("{f}[")) || name.starts_with(&format!("{f}."))),
                            "`{name}` set to a non-finite number, but not refused naming it: {refused:?}"
                        );
                    }
                }
            }
        }
        Ok(())
    });
    let [parse, field, stability, accepted] = *counts.borrow();
    eprintln!(
        "config mutations: {parse} parse errors, {field} field errors, {stability} stability only, {accepted} accepted"
    );
    // The generators reach every verdict (a fuzzer that only ever hits the parser
    // would test little).
    if cases(400) >= 400 {
        assert!(
            parse > 0 && field > 0 && accepted > 0,
            "{:?}",
            counts.borrow()
        );
    }
}

/// Bytes in a TOML-ish alphabet: what a truncated or hand-mangled file holds.
const TOML_BYTES: &[u8] = b"[]{}=\"'.,#\n\r\t 0123456789eE+-_abcxyzinfnaINF\\\x00\xff\xc3";

#[test]
fn arbitrary_bytes_never_panic_the_parser() {
    let schema = schema();
    let bytes = prop_oneof![
        proptest::collection::vec(any::<u8>(), 0..512),
        proptest::collection::vec(proptest::sample::select(TOML_BYTES), 0..512),
    ];
    fuzz("config bytes", 3000, bytes, |bytes| {
        let text = String::from_utf8_lossy(&bytes);
        check(&text, &schema)?;
        // The processes' reads of a scenario file take the same text.
        let _ = config_file::parse::<PlantView>(&text, "scenario.toml");
        let _ = config_file::parse::<ControllerView>(&text, "scenario.toml");
        Ok(())
    });
}

/// A preset's text cut at any byte, or with bytes spliced in or cut out.
fn mangled_preset() -> impl Strategy<Value = String> {
    (
        0..config::PRESETS.len(),
        0..VARIANTS.len(),
        any::<Index>(),
        proptest::collection::vec(proptest::sample::select(TOML_BYTES), 0..6),
        0usize..40,
        any::<bool>(),
    )
        .prop_map(|(preset, variant, at, insert, cut, truncate)| {
            let text = toml::to_string(&seed_table(preset, variant)).unwrap_or_default();
            let mut bytes = text.into_bytes();
            let at = at.index(bytes.len() + 1);
            if truncate {
                bytes.truncate(at);
            } else {
                let end = (at + cut).min(bytes.len());
                bytes.splice(at..end, insert);
            }
            String::from_utf8_lossy(&bytes).into_owned()
        })
}

#[test]
fn truncated_and_spliced_presets_never_panic() {
    let schema = schema();
    fuzz("config splices", 800, mangled_preset(), |text| {
        check(&text, &schema)?;
        let _ = config_file::parse::<EstimatorView>(&text, "scenario.toml");
        Ok(())
    });
}
