//! Starting a run's processes: the run's claim on its iceoryx2 state (its id and owner
//! file), each child started with its log, and the reports children leave behind.
//! Shared by `supervisor run` and the bench's ring.

use std::path::Path;
use std::process::{Child, Command, Stdio};

use bus::{Role, RunId};
use serde::de::DeserializeOwned;

use super::{RunError, RunOptions};
use crate::files::WriteError;

/// A new run id: `tag`, this process's pid and the time, so that two supervisors never
/// share one.
pub(crate) fn new_run_id(tag: &str) -> String {
    let millis = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() % 1_000_000_000);
    format!("{tag}{}-{millis}", std::process::id())
}

/// Creates the run's state folder with its owner file (this process's pid), so that no
/// other supervisor takes the run for a stale one and removes it.
pub(crate) fn claim(run: &RunId) -> Result<(), WriteError> {
    let root = run.root_dir();
    std::fs::create_dir_all(&root).map_err(WriteError::at(&root))?;
    let owner = root.join(bus::OWNER_FILE);
    std::fs::write(&owner, std::process::id().to_string()).map_err(WriteError::at(&owner))
}

/// Starts `cmd` with no input, no output and its standard error in `log`.
pub(crate) fn spawn_logged(cmd: &mut Command, log: &Path) -> Result<Child, SpawnError> {
    let file = std::fs::File::create(log).map_err(SpawnError::Log)?;
    cmd.stdin(Stdio::null()).stdout(Stdio::null()).stderr(file);
    cmd.spawn().map_err(SpawnError::Start)
}

/// Why a child could not be started.
pub(crate) enum SpawnError {
    /// Its log could not be created.
    Log(std::io::Error),
    /// The executable could not be started.
    Start(std::io::Error),
}

/// Adds a child's placement flags: `--core` and `--rt-priority`, each where set.
pub(crate) fn placement_args(cmd: &mut Command, core: Option<usize>, rt_priority: Option<i32>) {
    if let Some(core) = core {
        cmd.arg("--core").arg(core.to_string());
    }
    if let Some(p) = rt_priority {
        cmd.arg("--rt-priority").arg(p.to_string());
    }
}

/// Reads the JSON report a child wrote, if it wrote one that parses as `T`.
pub(crate) fn read_report<T: DeserializeOwned>(path: &Path) -> Option<T> {
    let text = std::fs::read_to_string(path).ok()?;
    serde_json::from_str(&text).ok()
}

/// Starts loop process `role` with the flags each documents in `--help`; its log
/// goes to `out_dir/ROLE.log`.
pub(super) fn spawn_role(
    role: Role,
    options: &RunOptions,
    run: &RunId,
    scenario_path: &Path,
    out_dir: &Path,
) -> Result<Child, RunError> {
    let path = options.bin_dir.join(role.as_str());
    let mut cmd = Command::new(&path);
    cmd.arg("--run-id")
        .arg(run.as_str())
        .arg("--scenario")
        .arg(scenario_path)
        .arg("--mode")
        .arg(options.mode.as_str())
        .arg("--report")
        .arg(out_dir.join(format!("{role}.json")));
    placement_args(&mut cmd, options.placement.core(role), options.rt_priority);
    for fault in &options.faults {
        cmd.arg("--fault").arg(fault.to_string());
    }
    // Its own process group: a Ctrl-C at the terminal reaches the supervisor only,
    // which then stops the children in order.
    std::os::unix::process::CommandExt::process_group(&mut cmd, 0);
    let log_path = out_dir.join(format!("{role}.log"));
    spawn_logged(&mut cmd, &log_path).map_err(|e| match e {
        SpawnError::Log(source) => WriteError::at(&log_path)(source).into(),
        SpawnError::Start(source) => RunError::Spawn {
            role: role.as_str().to_owned(),
            path: path.display().to_string(),
            source,
        },
    })
}
