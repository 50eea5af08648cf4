//! Starting a run's processes: the run's claim on its iceoryx2 state (its id and owner
//! file), each child started with its log, and the reports children leave behind.
//! Shared by `supervisor run` and the bench's ring.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use bus::{Role, RunId};
use serde::de::DeserializeOwned;

use super::{RunError, RunOptions};
use quadloop_console::files::WriteError;

/// A new run id: `tag`, this process's pid and the time (each in base 36, to keep the
/// id short: iceoryx2's socket paths under the run's root hold it twice and must fit in
/// [`bus::MAX_SOCKET_PATH`] bytes), so that two supervisors never share one.
pub fn new_run_id(tag: &str) -> String {
    let millis = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() % 1_000_000_000);
    format!(
        "{tag}{}-{}",
        base36(u128::from(std::process::id())),
        base36(millis)
    )
}

/// `n` in base 36 (digits, then lower-case letters).
fn base36(mut n: u128) -> String {
    const DIGITS: &[u8; 36] = b"0123456789abcdefghijklmnopqrstuvwxyz";
    let mut out = Vec::new();
    loop {
        out.push(DIGITS[(n % 36) as usize]);
        n /= 36;
        if n == 0 {
            break;
        }
    }
    out.reverse();
    String::from_utf8_lossy(&out).into_owned()
}

/// Claims the run's folder in this user's state folder, with its owner file (this
/// process's pid), so that no other supervisor takes the run for a stale one and
/// removes it, and so that its processes may join it ([`bus::claim_run`]).
pub fn claim(run: &RunId) -> Result<(), bus::BusError> {
    bus::claim_run(run).map(|_| ())
}

/// Starts `cmd` with no input, no output and its standard error in `log`.
pub fn spawn_logged(cmd: &mut Command, log: &Path) -> Result<Child, SpawnError> {
    let file = std::fs::File::create(log).map_err(SpawnError::Log)?;
    cmd.stdin(Stdio::null()).stdout(Stdio::null()).stderr(file);
    cmd.spawn().map_err(SpawnError::Start)
}

/// Why a child could not be started.
pub enum SpawnError {
    /// Its log could not be created.
    Log(std::io::Error),
    /// The executable could not be started.
    Start(std::io::Error),
}

/// A child's placement flags: `--core` and `--rt-priority`, each where set.
pub fn placement_flags(core: Option<usize>, rt_priority: Option<i32>) -> Vec<OsString> {
    let mut flags: Vec<OsString> = Vec::new();
    if let Some(core) = core {
        flags.extend(["--core".into(), core.to_string().into()]);
    }
    if let Some(p) = rt_priority {
        flags.extend(["--rt-priority".into(), p.to_string().into()]);
    }
    flags
}

/// Adds a child's placement flags ([`placement_flags`]).
pub fn placement_args(cmd: &mut Command, core: Option<usize>, rt_priority: Option<i32>) {
    cmd.args(placement_flags(core, rt_priority));
}

/// The flags a process in `role` is started with, whoever starts it: the supervisor
/// (its own executable, or a user's `--role-cmd`), or a user by hand (`--external`,
/// which the supervisor prints). Each documented in the processes' `--help`.
pub(super) fn role_args(
    role: Role,
    options: &RunOptions,
    run: &RunId,
    scenario_path: &Path,
    out_dir: &Path,
) -> Vec<OsString> {
    let mut flags: Vec<OsString> = vec![
        "--run-id".into(),
        run.as_str().into(),
        "--scenario".into(),
        scenario_path.into(),
        "--mode".into(),
        options.mode.as_str().into(),
        "--report".into(),
        out_dir.join(format!("{role}.json")).into(),
    ];
    flags.extend(placement_flags(
        options.placement.core(role),
        options.rt_priority,
    ));
    for fault in &options.faults {
        flags.extend(["--fault".into(), fault.to_string().into()]);
    }
    flags
}

/// `args` as a POSIX shell reads them back: each quoted where it needs to be.
pub(super) fn shell_words(args: &[OsString]) -> String {
    args.iter()
        .map(|a| {
            let a = a.to_string_lossy();
            let plain = !a.is_empty()
                && a.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_./:=,+@%".contains(c));
            if plain {
                a.into_owned()
            } else {
                format!("'{}'", a.replace('\'', "'\\''"))
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// Reads the JSON report a child wrote, if it wrote one that parses as `T`.
pub fn read_report<T: DeserializeOwned>(path: &Path) -> Option<T> {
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
    let flags = role_args(role, options, run, scenario_path, out_dir);
    let (path, mut cmd) = match options.role_commands.get(&role) {
        // `exec`: the user's program itself is the child, which the supervisor signals
        // and reaps; `"$@"`: the flags, appended as separate words.
        Some(command) => {
            let mut cmd = Command::new("sh");
            cmd.arg("-c")
                .arg(format!("exec {command} \"$@\""))
                .arg(role.as_str());
            (PathBuf::from(command), cmd)
        }
        None => {
            let path = options.bin_dir.join(role.as_str());
            (path.clone(), Command::new(path))
        }
    };
    cmd.args(flags);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base36_counts_in_digits_then_letters() {
        assert_eq!(base36(0), "0");
        assert_eq!(base36(35), "z");
        assert_eq!(base36(36), "10");
        assert_eq!(base36(u128::from(u32::MAX)), "1z141z3");
    }

    #[test]
    fn a_run_id_is_valid_and_short_enough_for_the_socket_paths() {
        let id = new_run_id("bench");
        assert!(RunId::new(&id).is_ok(), "{id}");
        // pid < 36^7 and millis < 36^6: at most the tag, 7, `-` and 6 characters.
        assert!(id.len() <= "bench".len() + 14, "{id}");
    }
}
