//! The flags resolved into a run: the scenario (preset or file, with the flags that
//! override it), the run's folder and the multi-process run's options, each value
//! refused with its flag named.

use std::path::{Path, PathBuf};

use launcher::RunOptions;
use run_files::output;
use scenario::config::{self, ScenarioConfig};
use scenario::validate::{self, Scenario};

use crate::args::{RunArgs, ScenarioArgs};
use crate::failure::Failure;

pub(crate) fn load_scenario(args: &ScenarioArgs) -> Result<Scenario, Failure> {
    let mut c: ScenarioConfig = match &args.config {
        Some(path) => config::load(path).map_err(Failure::config)?,
        None => config::load_preset(&args.preset).map_err(Failure::config)?,
    };
    if let Some(rate) = args.rate {
        c.run.rate_hz = rate;
    }
    if let Some(duration) = args.duration {
        c.run.duration_s = Some(duration);
    }
    if let Some(seed) = args.seed {
        c.plant.noise.seed = seed;
    }
    if c.resolved.take().is_some() {
        stderr_line!("warning: the configuration's [resolved] section (a run's record) is ignored: a run resolves it again from the other sections");
    }
    let scenario = validate::validate(c, args.allow_unstable).map_err(Failure::config)?;
    for warning in &scenario.warnings {
        stderr_line!("warning: {warning}");
    }
    Ok(scenario)
}

/// Takes `--out`, or a new folder under runs/ named for the time and the scenario
/// (refused if it holds a run, or if the run's files would be too large without
/// `--allow-large-output`), before anything runs.
pub(crate) fn run_dir(
    out: Option<&PathBuf>,
    scenario: &Scenario,
    multiprocess: bool,
    allow_large: bool,
) -> Result<PathBuf, Failure> {
    let refused = |e: output::OutputError| Failure::new(e.exit_code(), e);
    let size = output::ExpectedSize::of(scenario.cycles, multiprocess);
    if let Some(warning) = size.check(allow_large).map_err(refused)? {
        stderr_line!("warning: {warning}");
    }
    output::claim_run_dir(
        out.map(PathBuf::as_path),
        Path::new("runs"),
        &scenario.config.name,
    )
    .map_err(refused)
}

/// The scenario a grid varies, and the folder it writes to.
pub(crate) fn sweep_base(grid: &sweep::SweepArgs) -> Result<(ScenarioConfig, PathBuf), Failure> {
    let base = match &grid.config {
        Some(path) => config::load(path).map_err(Failure::config)?,
        None => config::load_preset(&grid.preset).map_err(Failure::config)?,
    };
    // The name names the folder before any cell is validated.
    validate::check_name(&base.name).map_err(Failure::config)?;
    let out = match &grid.out {
        Some(dir) => dir.clone(),
        None => output::new_run_dir(Path::new("runs"), &format!("sweep-{}", base.name))
            .map_err(Failure::internal)?,
    };
    Ok((base, out))
}

/// The run's options from the command line (and the configuration's faults), each
/// refused with the flag named.
pub(crate) fn run_options(args: &RunArgs, scenario: &Scenario) -> Result<RunOptions, Failure> {
    let mut options = RunOptions::defaults(args.mode);
    if let Some(cores) = &args.cores {
        options.placement = placement_of(cores)?;
    }
    if args.no_rt {
        options.rt_priority = None;
    }
    if let Some(dir) = &args.bin_dir {
        options.bin_dir = dir.clone();
    }
    options.external = args.external.clone();
    for (role, command) in &args.role_cmd {
        if options.external.contains(role) {
            return Err(Failure::config(format!(
                "`--role-cmd` {role}: {role} is also --external; give it one of the two"
            )));
        }
        if options
            .role_commands
            .insert(*role, command.clone())
            .is_some()
        {
            return Err(Failure::config(format!(
                "`--role-cmd` {role}: given twice; give each role one command"
            )));
        }
    }
    options.ready_timeout = args
        .handshake_timeout
        .unwrap_or(if options.external.is_empty() {
            launcher::HANDSHAKE_TIMEOUT
        } else {
            launcher::EXTERNAL_HANDSHAKE_TIMEOUT
        });
    // The configuration's faults (validated with it), then the command line's.
    options.faults = scenario
        .config
        .faults
        .inject
        .iter()
        .chain(&args.fault)
        .map(|spec| bus::fault::Fault::parse(spec))
        .collect::<Result<_, _>>()
        .map_err(Failure::config)?;
    let kicks = options.faults.iter().filter(|f| f.is_kick()).count();
    if kicks > 1 {
        return Err(Failure::config(format!(
            "{kicks} kicks (`kick:estimator:...`) given: a run measures one kick's decay, give one"
        )));
    }
    if kicks == 1 && scenario.config.observer.adaptive_eps.is_some() {
        return Err(Failure::config(
            "a kick (`kick:estimator:...`) with `[observer.adaptive_eps]`: its decay is measured \
             against a fixed eps's rate, and the adaptive eps moves it; remove one of the two"
                .to_owned(),
        ));
    }
    options.plots = !args.no_plots;
    Ok(options)
}

/// `--cores P,E,C,S` as a placement, refused with the flag named.
pub(crate) fn placement_of(cores: &[usize]) -> Result<launcher::Placement, Failure> {
    if cores.len() != 4 {
        return Err(Failure::config(format!(
            "`--cores` = {cores:?}: give four cores, for plant,estimator,controller,supervisor"
        )));
    }
    for (process, core) in ["plant", "estimator", "controller", "supervisor"]
        .iter()
        .zip(cores)
    {
        bus::core_exists(*core).map_err(|e| {
            Failure::config(format!(
                "`--cores` = {}: the {process}'s {e}",
                cores
                    .iter()
                    .map(|c| c.to_string())
                    .collect::<Vec<_>>()
                    .join(",")
            ))
        })?;
    }
    Ok(launcher::Placement {
        roles: [Some(cores[0]), Some(cores[1]), Some(cores[2])],
        supervisor: Some(cores[3]),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn refusal(cores: &[usize]) -> String {
        match placement_of(cores) {
            Ok(_) => panic!("{cores:?} accepted"),
            Err(f) => f.message().to_owned(),
        }
    }

    #[test]
    fn a_placement_is_four_cores_that_exist() {
        let placement = placement_of(&[0, 0, 0, 0]).expect("core 0 exists");
        assert_eq!(placement.roles, [Some(0); 3]);
        assert_eq!(placement.supervisor, Some(0));
        let three = refusal(&[0, 0, 0]);
        assert!(
            three.contains("`--cores` = [0, 0, 0]: give four cores"),
            "{three}"
        );
        let absent = refusal(&[0, 0, 4096, 0]);
        assert!(
            absent.contains("`--cores` = 0,0,4096,0: the controller's"),
            "{absent}"
        );
    }
}
