//! A run's iceoryx2 resources on this machine: removing them whole, finding runs
//! whose supervisor is dead, and the run's dead nodes.

use std::path::PathBuf;

use iceoryx2::prelude::*;

use crate::{iox, BusError, RunId};

/// Where the per-run iceoryx2 roots live.
pub const RUNS_ROOT: &str = "/tmp/quadloop-iox2";

/// Removes everything iceoryx2 left for `run`: its root directory and its
/// shared-memory files. Call only when no process of the run is alive.
pub fn remove_run_resources(run: &RunId) -> Result<usize, BusError> {
    let mut removed = 0;
    let root = run.root_dir();
    if root.exists() {
        std::fs::remove_dir_all(&root).map_err(|source| BusError::Cleanup {
            path: root.display().to_string(),
            source,
        })?;
        removed += 1;
    }
    let prefix = run.prefix();
    if let Ok(entries) = std::fs::read_dir("/dev/shm") {
        for entry in entries.flatten() {
            if entry.file_name().to_string_lossy().starts_with(&prefix) {
                std::fs::remove_file(entry.path()).map_err(|source| BusError::Cleanup {
                    path: entry.path().display().to_string(),
                    source,
                })?;
                removed += 1;
            }
        }
    }
    Ok(removed)
}

/// Files of `run` still present (for tests: zero after a clean run).
pub fn run_resources(run: &RunId) -> Vec<PathBuf> {
    let mut found = Vec::new();
    if run.root_dir().exists() {
        found.push(run.root_dir());
    }
    if let Ok(entries) = std::fs::read_dir("/dev/shm") {
        let prefix = run.prefix();
        for entry in entries.flatten() {
            if entry.file_name().to_string_lossy().starts_with(&prefix) {
                found.push(entry.path());
            }
        }
    }
    found
}

/// The file a supervisor writes into its run's root with its pid, so that a later
/// supervisor can tell a stale run (owner dead) from a live one.
pub const OWNER_FILE: &str = "owner.pid";

/// Runs under [`RUNS_ROOT`] whose owner process is gone.
pub fn stale_runs() -> Vec<RunId> {
    let Ok(entries) = std::fs::read_dir(RUNS_ROOT) else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter_map(|entry| {
            let id = RunId::new(&entry.file_name().to_string_lossy()).ok()?;
            let owner = std::fs::read_to_string(entry.path().join(OWNER_FILE))
                .ok()
                .and_then(|s| s.trim().parse::<i32>().ok());
            let alive = owner.is_some_and(|pid| {
                // SAFETY: kill with signal 0 only checks whether the process exists.
                unsafe { libc::kill(pid, 0) == 0 }
            });
            (!alive).then_some(id)
        })
        .collect()
}

/// A node of the run that iceoryx2 found dead.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeadNode {
    pub name: String,
    pub pid: u32,
    /// Whether its stale resources were removed.
    pub cleaned: bool,
}

/// Finds the run's dead nodes (iceoryx2's own liveness: a process that died holds no
/// lock on its node file any more) and removes their stale resources, which also sends
/// their notifier-dead events to the listeners.
pub fn cleanup_dead_nodes(run: &RunId) -> Result<Vec<DeadNode>, BusError> {
    use iceoryx2::node::NodeView;
    let config = run.iceoryx_config()?;
    let mut dead = Vec::new();
    Node::<ipc::Service>::list(&config, |state| {
        if let NodeState::Dead(view) = state {
            let (name, pid) = view
                .details()
                .as_ref()
                .map(|d| (d.name().to_string(), d.process_id().value() as u32))
                .unwrap_or_default();
            let cleaned = view.try_remove_stale_resources().is_ok();
            dead.push(DeadNode { name, pid, cleaned });
        }
        CallbackProgression::Continue
    })
    .map_err(iox("list nodes"))?;
    Ok(dead)
}
