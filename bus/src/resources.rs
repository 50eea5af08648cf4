//! A run's iceoryx2 state on this machine: the per-user state folder that holds every
//! run's root, the supervisor's claim on a run, finding runs whose supervisor and
//! processes are all gone, removing a run's files, and the run's dead nodes.
//!
//! The rules (docs/threat-model.md): the state folder is a real directory owned by the
//! user running the process, open to nobody else (0700), reached through no symbolic
//! link and through parents nobody else can change; a run's processes all run as that
//! user; a cleanup removes only real directories and shared-memory files that this user
//! owns, of runs whose supervisor is dead and which have no live iceoryx2 node.
//! Anything else found there (a junk file, a foreign name, someone else's file) is left
//! alone and fails nothing.

use std::fs::{DirBuilder, OpenOptions};
use std::io::{ErrorKind, Read, Write};
use std::os::unix::fs::{DirBuilderExt, MetadataExt, OpenOptionsExt};
use std::path::{Component, Path, PathBuf};

use iceoryx2::prelude::*;

use crate::{iox, BusError, RunId};

/// The state folder is `/tmp/quadloop-<euid>` unless [`STATE_DIR_ENV`] names another.
/// Short on purpose: iceoryx2 puts unix-domain sockets under a run's root, and their
/// path must fit in 107 bytes ([`MAX_SOCKET_PATH`]).
pub const STATE_DIR_PREFIX: &str = "/tmp/quadloop-";

/// An environment variable naming another state folder (an absolute path, held to the
/// same rules as the default). Every process of a run must see the same value.
pub const STATE_DIR_ENV: &str = "QUADLOOP_STATE_DIR";

/// The file a supervisor writes into its run's root with its pid (the whole content,
/// in decimal), so that a later supervisor can tell a stale run (owner dead) from a
/// live one, and a loop process can tell a claimed run from a mistyped id.
pub const OWNER_FILE: &str = "owner.pid";

/// The longest path a unix-domain socket may have (`sun_path` is 108 bytes with its NUL).
pub const MAX_SOCKET_PATH: usize = 107;

/// A claim is prepared under this name and renamed into place whole, so that a run's
/// root never exists without its owner file.
const CLAIM_STAGING_PREFIX: &str = ".claim-";

/// Where iceoryx2 puts the shared-memory files of every run.
const SHM_DIR: &str = "/dev/shm";

/// The number of hex digits iceoryx2 puts between a run's prefix and the rest of a
/// shared-memory file's name (`ql_<run-id>_<40 hex>_...`).
const SHM_HASH_LEN: usize = 40;

/// The most decimal digits of an iceoryx2 id (a u128) in a socket's name.
const MAX_ID_DIGITS: usize = 39;

/// The user running this process, as the kernel checks it.
fn euid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

/// The state folder's path, unchecked: [`STATE_DIR_ENV`] if set and not empty, else
/// `/tmp/quadloop-<euid>`. Every use of it goes through [`open_state_dir`] or
/// [`existing_state_dir`], which refuse an unsafe one.
pub fn state_dir() -> PathBuf {
    match std::env::var_os(STATE_DIR_ENV) {
        Some(path) if !path.is_empty() => PathBuf::from(path),
        _ => PathBuf::from(format!("{STATE_DIR_PREFIX}{}", euid())),
    }
}

/// What a state folder must be, for the errors.
fn expected_state_dir() -> String {
    format!(
        "a directory (not a symbolic link) owned by uid {} (the user running this process), \
         with no access for group or others (mode 0700), whose parents are real \
         directories owned by root or that user and writable by others only when sticky \
         (as /tmp is)",
        euid()
    )
}

/// The state folder (`what`: "state folder") or a run's folder in it ("run folder")
/// at `path` is refused: `found` says what is there.
fn unsafe_dir(what: &'static str, path: &Path, found: String) -> BusError {
    BusError::UnsafeStateDir {
        what,
        path: path.display().to_string(),
        found,
        expected: expected_state_dir(),
    }
}

fn unsafe_state_dir(path: &Path, found: String) -> BusError {
    unsafe_dir("state folder", path, found)
}

fn state_dir_io(path: &Path) -> impl FnOnce(std::io::Error) -> BusError + '_ {
    move |source| BusError::StateDir {
        path: path.display().to_string(),
        source,
    }
}

/// What a file type is, in words.
fn kind(file_type: std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if file_type.is_symlink() {
        "a symbolic link"
    } else if file_type.is_dir() {
        "a directory"
    } else if file_type.is_file() {
        "a regular file"
    } else if file_type.is_socket() {
        "a socket"
    } else if file_type.is_fifo() {
        "a FIFO"
    } else {
        "a device"
    }
}

/// The path is absolute and plain: no `..`, so that the parents checked are the
/// parents used.
fn check_shape(path: &Path) -> Result<(), BusError> {
    if !path.is_absolute() {
        return Err(unsafe_state_dir(
            path,
            format!("a relative path (set {STATE_DIR_ENV} to an absolute one)"),
        ));
    }
    if path.components().any(|c| c == Component::ParentDir) {
        return Err(unsafe_state_dir(path, "a path with `..` in it".to_owned()));
    }
    Ok(())
}

/// Nobody but this user and root can replace the folder or anything above it: every
/// parent is a real directory owned by root or this user, writable by others only
/// with the sticky bit (as /tmp is), so that a checked folder stays the one checked.
fn check_parents(path: &Path, euid: u32) -> Result<(), BusError> {
    for parent in path.ancestors().skip(1) {
        if parent.as_os_str().is_empty() {
            continue;
        }
        let meta = std::fs::symlink_metadata(parent).map_err(state_dir_io(parent))?;
        let mode = meta.mode();
        let found = if meta.file_type().is_symlink() {
            format!("a parent, {}, that is a symbolic link", parent.display())
        } else if !meta.is_dir() {
            format!(
                "a parent, {}, that is {}",
                parent.display(),
                kind(meta.file_type())
            )
        } else if meta.uid() != 0 && meta.uid() != euid {
            format!(
                "a parent, {}, owned by uid {}",
                parent.display(),
                meta.uid()
            )
        } else if mode & 0o022 != 0 && mode & 0o1000 == 0 {
            format!(
                "a parent, {} (mode {:04o}), writable by others and not sticky",
                parent.display(),
                mode & 0o7777
            )
        } else {
            continue;
        };
        return Err(unsafe_state_dir(path, found));
    }
    Ok(())
}

/// `path` itself, seen without following it: a directory of this user's, open to
/// nobody else. Used for the state folder and for a run's root in it.
fn check_own_private_dir(what: &'static str, path: &Path, euid: u32) -> Result<(), BusError> {
    let meta = std::fs::symlink_metadata(path).map_err(state_dir_io(path))?;
    let file_type = meta.file_type();
    let found = if file_type.is_symlink() {
        let target = std::fs::read_link(path)
            .map(|t| t.display().to_string())
            .unwrap_or_else(|_| "an unreadable target".to_owned());
        format!("a symbolic link to {target}")
    } else if !file_type.is_dir() {
        kind(file_type).to_owned()
    } else if meta.uid() != euid {
        format!("a directory owned by uid {}", meta.uid())
    } else if meta.mode() & 0o077 != 0 {
        format!(
            "a directory with mode {:04o}, open to group or others",
            meta.mode() & 0o7777
        )
    } else {
        return Ok(());
    };
    Err(unsafe_dir(what, path, found))
}

/// The state folder at `path`, created (0700) if it does not exist, and refused if it
/// is not safe to use.
fn open_state_dir_at(path: &Path) -> Result<PathBuf, BusError> {
    let euid = euid();
    check_shape(path)?;
    check_parents(path, euid)?;
    match DirBuilder::new().mode(0o700).create(path) {
        Ok(()) => {
            // Ours, just made, under parents nobody else can change: a umask may have
            // taken owner bits away, which this gives back.
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o700))
                .map_err(state_dir_io(path))?;
        }
        Err(e) if e.kind() == ErrorKind::AlreadyExists => {}
        Err(e) => return Err(state_dir_io(path)(e)),
    }
    check_own_private_dir("state folder", path, euid)?;
    Ok(path.to_path_buf())
}

/// The state folder at `path` if it exists (`None` if not), refused if it is not safe.
fn existing_state_dir_at(path: &Path) -> Result<Option<PathBuf>, BusError> {
    let euid = euid();
    check_shape(path)?;
    check_parents(path, euid)?;
    match std::fs::symlink_metadata(path) {
        Err(e) if e.kind() == ErrorKind::NotFound => return Ok(None),
        _ => check_own_private_dir("state folder", path, euid)?,
    }
    Ok(Some(path.to_path_buf()))
}

/// The state folder ([`state_dir`]), created 0700 if it does not exist; an error
/// naming the path, what was found there and what is expected if it is not safe.
pub fn open_state_dir() -> Result<PathBuf, BusError> {
    open_state_dir_at(&state_dir())
}

/// The state folder if it exists, checked as [`open_state_dir`] checks it, never
/// created.
pub fn existing_state_dir() -> Result<Option<PathBuf>, BusError> {
    existing_state_dir_at(&state_dir())
}

fn claim_error(path: &Path) -> impl FnOnce(String) -> BusError + '_ {
    move |reason| BusError::Claim {
        path: path.display().to_string(),
        reason,
    }
}

/// Claims `run` for this process: creates its root (0700) in the state folder with the
/// owner file holding this process's pid, whole (prepared under another name and
/// renamed into place), so that no other supervisor takes it for a stale run, and a
/// loop process can tell that it exists. Refuses a root whose sockets would not fit
/// in a socket path, and a run that is already claimed.
pub fn claim_run(run: &RunId) -> Result<PathBuf, BusError> {
    let state = open_state_dir()?;
    claim_run_in(&state, run, std::process::id())
}

fn claim_run_in(state: &Path, run: &RunId, owner_pid: u32) -> Result<PathBuf, BusError> {
    let root = state.join(run.as_str());
    // iceoryx2's longest socket path: `<root>/<prefix><id>.event`.
    let longest = root.as_os_str().len() + 1 + run.prefix().len() + MAX_ID_DIGITS + 6;
    if longest > MAX_SOCKET_PATH {
        return Err(claim_error(&root)(format!(
            "iceoryx2's socket paths under it would be up to {longest} bytes, over the \
             {MAX_SOCKET_PATH} a socket path may have; use a shorter state folder \
             ({STATE_DIR_ENV})"
        )));
    }
    match std::fs::symlink_metadata(&root) {
        Err(e) if e.kind() == ErrorKind::NotFound => {}
        Ok(meta) => {
            return Err(claim_error(&root)(format!(
                "it already exists ({})",
                kind(meta.file_type())
            )))
        }
        Err(e) => return Err(claim_error(&root)(e.to_string())),
    }
    let staging = state.join(format!("{CLAIM_STAGING_PREFIX}{}", run.as_str()));
    DirBuilder::new()
        .mode(0o700)
        .create(&staging)
        .map_err(|e| claim_error(&staging)(e.to_string()))?;
    let owner = staging.join(OWNER_FILE);
    let written = OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .custom_flags(libc::O_NOFOLLOW)
        .open(&owner)
        .and_then(|mut f| f.write_all(owner_pid.to_string().as_bytes()))
        .map_err(|e| claim_error(&owner)(e.to_string()))
        .and_then(|()| {
            std::fs::rename(&staging, &root).map_err(|e| claim_error(&root)(e.to_string()))
        });
    if written.is_err() {
        let _ = std::fs::remove_dir_all(&staging);
    }
    written.map(|()| root)
}

/// Refuses to join a run that was never claimed (or is not this user's), before
/// iceoryx2 creates anything: joining would make iceoryx2 create the run's root and a
/// shared-memory file for a run that nobody will ever clean up.
pub(crate) fn check_claimed(run: &RunId) -> Result<(), BusError> {
    check_claimed_at(&state_dir(), run)
}

fn check_claimed_at(state_path: &Path, run: &RunId) -> Result<(), BusError> {
    let root = state_path.join(run.as_str());
    let owner = root.join(OWNER_FILE);
    let not_claimed = |found: String| BusError::NotClaimed {
        run: run.as_str().to_owned(),
        owner: owner.display().to_string(),
        found,
    };
    if existing_state_dir_at(state_path)?.is_none() {
        return Err(not_claimed(format!(
            "the state folder {} does not exist",
            state_path.display()
        )));
    }
    match std::fs::symlink_metadata(&root) {
        Err(e) if e.kind() == ErrorKind::NotFound => {
            return Err(not_claimed(format!("{} does not exist", root.display())))
        }
        _ => check_own_private_dir("run folder", &root, euid())?,
    }
    match std::fs::symlink_metadata(&owner) {
        Ok(meta) if meta.is_file() => Ok(()),
        Ok(meta) => Err(not_claimed(format!("it is {}", kind(meta.file_type())))),
        Err(e) => Err(not_claimed(e.to_string())),
    }
}

/// Whether `name` is one of the run's shared-memory files: its prefix, then iceoryx2's
/// 40 hex digits and `_`. The digits keep run `a` from taking run `a_b`'s files
/// (`ql_a_b_...` starts with `ql_a_` too).
fn is_run_shm_name(name: &str, prefix: &str) -> bool {
    name.strip_prefix(prefix).is_some_and(|rest| {
        let bytes = rest.as_bytes();
        bytes.len() > SHM_HASH_LEN
            && bytes[..SHM_HASH_LEN].iter().all(u8::is_ascii_hexdigit)
            && bytes[SHM_HASH_LEN] == b'_'
    })
}

/// The run's shared-memory files in `shm_dir`, whoever owns them.
fn shm_files(shm_dir: &Path, run: &RunId) -> Vec<PathBuf> {
    let prefix = run.prefix();
    let Ok(entries) = std::fs::read_dir(shm_dir) else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter(|e| is_run_shm_name(&e.file_name().to_string_lossy(), &prefix))
        .map(|e| e.path())
        .collect()
}

/// Whether `path`, seen without following it, is a `want` of this user's.
fn owned(path: &Path, want: fn(&std::fs::FileType) -> bool) -> bool {
    std::fs::symlink_metadata(path).is_ok_and(|m| want(&m.file_type()) && m.uid() == euid())
}

/// Removes `path` if it is a real directory of this user's; a concurrent removal is
/// not an error. Returns how many it removed (0 or 1).
fn remove_own_dir(path: &Path) -> Result<usize, BusError> {
    if !owned(path, std::fs::FileType::is_dir) {
        return Ok(0);
    }
    // std's remove_dir_all opens each level without following symbolic links.
    match std::fs::remove_dir_all(path) {
        Ok(()) => Ok(1),
        Err(_) if std::fs::symlink_metadata(path).is_err() => Ok(1),
        Err(source) => Err(BusError::Cleanup {
            path: path.display().to_string(),
            source,
        }),
    }
}

fn remove_run_resources_at(
    state_path: &Path,
    shm_dir: &Path,
    run: &RunId,
) -> Result<usize, BusError> {
    let state = existing_state_dir_at(state_path)?;
    let mut removed = 0;
    // The shared memory first: a cleanup cut short leaves the root, with its owner
    // file, for the next one to find.
    for path in shm_files(shm_dir, run) {
        if !owned(&path, std::fs::FileType::is_file) {
            continue;
        }
        match std::fs::remove_file(&path) {
            Ok(()) => removed += 1,
            Err(e) if e.kind() == ErrorKind::NotFound => {}
            Err(source) => {
                return Err(BusError::Cleanup {
                    path: path.display().to_string(),
                    source,
                })
            }
        }
    }
    if let Some(state) = state {
        removed += remove_own_dir(&state.join(run.as_str()))?;
        removed += remove_own_dir(&state.join(format!("{CLAIM_STAGING_PREFIX}{}", run.as_str())))?;
    }
    Ok(removed)
}

/// Removes what iceoryx2 left for `run` that this user owns: its shared-memory files
/// and its root in the state folder. Call only when no process of the run is alive
/// (for another supervisor's run: only for one [`stale_runs`] returned). Files of the
/// run's names that someone else owns are left (and [`run_resources`] lists them); an
/// unsafe state folder is refused and nothing under it touched.
pub fn remove_run_resources(run: &RunId) -> Result<usize, BusError> {
    remove_run_resources_at(&state_dir(), Path::new(SHM_DIR), run)
}

fn run_resources_at(state_path: &Path, shm_dir: &Path, run: &RunId) -> Vec<PathBuf> {
    let staging = state_path.join(format!("{CLAIM_STAGING_PREFIX}{}", run.as_str()));
    let mut found: Vec<PathBuf> = [state_path.join(run.as_str()), staging]
        .into_iter()
        .filter(|path| std::fs::symlink_metadata(path).is_ok())
        .collect();
    found.extend(shm_files(shm_dir, run));
    found
}

/// Files of `run` still present, whoever owns them (for the report and the tests:
/// none after a clean run).
pub fn run_resources(run: &RunId) -> Vec<PathBuf> {
    run_resources_at(&state_dir(), Path::new(SHM_DIR), run)
}

/// The pid in a run root's owner file, read without following a symbolic link; `None`
/// if there is none or it is not a pid.
pub(crate) fn owner_pid(root: &Path) -> Option<i32> {
    let mut text = String::new();
    OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NOFOLLOW)
        .open(root.join(OWNER_FILE))
        .ok()?
        .take(32)
        .read_to_string(&mut text)
        .ok()?;
    text.trim().parse::<i32>().ok().filter(|&pid| pid > 0)
}

/// Whether process `pid` exists (a process of another user's too: `kill` then fails
/// with EPERM).
pub(crate) fn process_exists(pid: i32) -> bool {
    // SAFETY: kill with signal 0 only checks whether the process exists.
    let exists = unsafe { libc::kill(pid, 0) } == 0;
    exists || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// Whether any node of the run at `root` may still be alive: one iceoryx2 reports
/// alive, or one it cannot judge, or the list cannot be read at all.
fn has_live_node(run: &RunId, root: &Path) -> bool {
    let Ok(config) = run.iceoryx_config_at(root) else {
        return true;
    };
    let mut live = false;
    let listed = Node::<ipc::Service>::list(&config, |state| {
        live = !matches!(state, NodeState::Dead(_));
        if live {
            CallbackProgression::Stop
        } else {
            CallbackProgression::Continue
        }
    });
    live || listed.is_err()
}

/// The names of the run's nodes that iceoryx2 does not know to be dead (a process
/// still on the run's bus, or one it cannot judge).
pub fn live_node_names(run: &RunId) -> Result<Vec<String>, BusError> {
    use iceoryx2::node::NodeView;
    let config = run.iceoryx_config()?;
    let mut names = Vec::new();
    Node::<ipc::Service>::list(&config, |state| {
        let name = match &state {
            NodeState::Alive(view) => view.details().as_ref().map(|d| d.name().to_string()),
            NodeState::Dead(_) => None,
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => Some(String::new()),
        };
        names.extend(name);
        CallbackProgression::Continue
    })
    .map_err(iox("list nodes"))?;
    Ok(names)
}

fn stale_runs_in(state: &Path) -> Vec<RunId> {
    let Ok(entries) = std::fs::read_dir(state) else {
        return Vec::new();
    };
    let mut stale: Vec<RunId> = entries
        .flatten()
        .filter_map(|entry| {
            let name = entry.file_name();
            let name = name.to_str()?;
            let (id, staging) = match name.strip_prefix(CLAIM_STAGING_PREFIX) {
                Some(id) => (id, true),
                None => (name, false),
            };
            let run = RunId::new(id).ok()?;
            let path = entry.path();
            if !owned(&path, std::fs::FileType::is_dir) {
                return None;
            }
            if process_exists(owner_pid(&path)?) {
                return None;
            }
            // A claim being prepared holds no node yet.
            if !staging && has_live_node(&run, &path) {
                return None;
            }
            Some(run)
        })
        .collect();
    stale.sort_by(|a, b| a.as_str().cmp(b.as_str()));
    stale.dedup();
    stale
}

/// This user's runs whose supervisor is dead and whose nodes are all gone: each a real
/// directory of this user's in the state folder, with an owner file naming a process
/// that does not exist, and no iceoryx2 node alive (the processes of a supervisor that
/// was killed may still be flying). Everything else there is left alone. None if the
/// state folder does not exist or is not safe (the claim that follows says why).
pub fn stale_runs() -> Vec<RunId> {
    stale_runs_at(&state_dir())
}

fn stale_runs_at(state_path: &Path) -> Vec<RunId> {
    match existing_state_dir_at(state_path) {
        Ok(Some(state)) => stale_runs_in(&state),
        _ => Vec::new(),
    }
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

#[cfg(test)]
mod tests {
    use std::os::unix::fs::PermissionsExt;
    use std::sync::atomic::{AtomicUsize, Ordering};

    use super::*;

    /// A short scratch directory under /tmp (the socket paths under a run's root must
    /// stay short), removed when dropped.
    struct Scratch(PathBuf);

    impl Scratch {
        fn new() -> Self {
            static NEXT: AtomicUsize = AtomicUsize::new(0);
            let n = NEXT.fetch_add(1, Ordering::Relaxed);
            let dir = PathBuf::from(format!("/tmp/qlu{}-{n}", std::process::id()));
            let _ = std::fs::remove_dir_all(&dir);
            DirBuilder::new().mode(0o700).create(&dir).expect("scratch");
            Self(dir)
        }
        fn path(&self, name: &str) -> PathBuf {
            self.0.join(name)
        }
    }

    impl Drop for Scratch {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn run(id: &str) -> RunId {
        RunId::new(&format!("{id}-{}", std::process::id())).expect("run id")
    }

    fn running_as_root() -> bool {
        euid() == 0
    }

    fn chown(path: &Path, uid: u32) {
        std::os::unix::fs::lchown(path, Some(uid), None).expect("chown (as root)");
    }

    fn chmod(path: &Path, mode: u32) {
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode)).expect("chmod");
    }

    /// A pid that names no process: a child's, once reaped.
    fn dead_pid() -> u32 {
        let mut child = std::process::Command::new("true").spawn().expect("true");
        let pid = child.id();
        child.wait().expect("reaped");
        pid
    }

    fn refusal(result: Result<PathBuf, BusError>) -> String {
        match result {
            Err(e @ BusError::UnsafeStateDir { .. }) => e.to_string(),
            other => panic!("not refused as unsafe: {other:?}"),
        }
    }

    #[test]
    fn a_missing_state_folder_is_created_private() {
        let scratch = Scratch::new();
        let state = scratch.path("s");
        assert_eq!(open_state_dir_at(&state).expect("created"), state);
        let meta = std::fs::symlink_metadata(&state).expect("exists");
        assert!(meta.is_dir());
        assert_eq!(meta.mode() & 0o7777, 0o700);
        assert_eq!(meta.uid(), euid());
        // Opening it again accepts it as it is.
        assert!(open_state_dir_at(&state).is_ok());
    }

    #[test]
    fn a_symlinked_state_folder_is_refused_and_nothing_behind_it_is_touched() {
        let scratch = Scratch::new();
        let victim = scratch.path("victim");
        let looks_stale = victim.join("r1-1");
        DirBuilder::new()
            .mode(0o700)
            .recursive(true)
            .create(&looks_stale)
            .expect("victim");
        std::fs::write(looks_stale.join(OWNER_FILE), dead_pid().to_string()).expect("owner");
        chmod(&victim, 0o700);
        let link = scratch.path("s");
        std::os::unix::fs::symlink(&victim, &link).expect("symlink");

        let message = refusal(open_state_dir_at(&link));
        assert!(message.contains(&link.display().to_string()), "{message}");
        assert!(message.contains("symbolic link to"), "{message}");
        assert!(message.contains("mode 0700"), "{message}");
        assert!(existing_state_dir_at(&link).is_err());
        assert!(stale_runs_at(&link).is_empty());
        let run = RunId::new("r1-1").expect("id");
        assert!(remove_run_resources_at(&link, &scratch.path("shm"), &run).is_err());
        assert!(check_claimed_at(&link, &run).is_err());
        assert!(
            looks_stale.join(OWNER_FILE).exists(),
            "behind the link was touched"
        );
    }

    #[test]
    fn a_state_folder_that_is_not_a_directory_is_refused() {
        let scratch = Scratch::new();
        let state = scratch.path("s");
        std::fs::write(&state, "").expect("file");
        let message = refusal(open_state_dir_at(&state));
        assert!(message.contains("found a regular file"), "{message}");
    }

    #[test]
    fn a_state_folder_open_to_others_is_refused_with_its_mode() {
        let scratch = Scratch::new();
        let state = scratch.path("s");
        DirBuilder::new().mode(0o755).create(&state).expect("dir");
        chmod(&state, 0o755);
        let message = refusal(open_state_dir_at(&state));
        assert!(
            message.contains("mode 0755, open to group or others"),
            "{message}"
        );
        assert!(message.contains("expected a directory"), "{message}");
    }

    #[test]
    fn a_state_folder_of_another_user_is_refused_with_its_owner() {
        let scratch = Scratch::new();
        // As root, a folder given away; otherwise the root directory, which is root's.
        let (state, owner) = if running_as_root() {
            let state = scratch.path("s");
            DirBuilder::new().mode(0o700).create(&state).expect("dir");
            chown(&state, 65534);
            (state, 65534)
        } else {
            (PathBuf::from("/"), 0)
        };
        let message = refusal(open_state_dir_at(&state));
        assert!(
            message.contains(&format!("a directory owned by uid {owner}")),
            "{message}"
        );
        assert!(
            message.contains(&format!("owned by uid {}", euid())),
            "{message}"
        );
    }

    #[test]
    fn a_state_folder_under_a_parent_others_can_change_is_refused() {
        let scratch = Scratch::new();
        let open = scratch.path("open");
        DirBuilder::new().mode(0o700).create(&open).expect("dir");
        chmod(&open, 0o777);
        let message = refusal(open_state_dir_at(&open.join("s")));
        assert!(
            message.contains("writable by others and not sticky"),
            "{message}"
        );
        assert!(!open.join("s").exists(), "created under an unsafe parent");
        // Sticky, as /tmp is: others cannot rename or remove what is ours in it.
        chmod(&open, 0o1777);
        assert!(open_state_dir_at(&open.join("s")).is_ok());

        let link = scratch.path("link");
        std::os::unix::fs::symlink(&scratch.0, &link).expect("symlink");
        let message = refusal(open_state_dir_at(&link.join("s")));
        assert!(message.contains("that is a symbolic link"), "{message}");
    }

    #[test]
    fn a_relative_or_dotted_state_folder_is_refused() {
        let message = refusal(open_state_dir_at(Path::new("state")));
        assert!(message.contains("a relative path"), "{message}");
        let message = refusal(open_state_dir_at(Path::new("/tmp/../tmp/x")));
        assert!(message.contains("`..`"), "{message}");
    }

    #[test]
    fn a_claim_writes_the_pid_whole_into_a_private_root_once() {
        let scratch = Scratch::new();
        let state = open_state_dir_at(&scratch.path("s")).expect("state");
        let run = run("claim");
        let root = claim_run_in(&state, &run, 4242).expect("claimed");
        assert_eq!(root, state.join(run.as_str()));
        let meta = std::fs::symlink_metadata(&root).expect("root");
        assert_eq!(meta.mode() & 0o7777, 0o700);
        // The pid is the whole content: the run control parses it trimmed.
        let owner = std::fs::read_to_string(root.join(OWNER_FILE)).expect("owner");
        assert_eq!(owner, "4242");
        assert_eq!(owner_pid(&root), Some(4242));
        assert!(check_claimed_at(&state, &run).is_ok());
        match claim_run_in(&state, &run, 4243) {
            Err(BusError::Claim { reason, .. }) => assert!(reason.contains("already exists")),
            other => panic!("claimed twice: {other:?}"),
        }
        assert!(!state
            .join(format!("{CLAIM_STAGING_PREFIX}{}", run.as_str()))
            .exists());
    }

    #[test]
    fn a_claim_whose_sockets_would_not_fit_a_socket_path_is_refused() {
        let scratch = Scratch::new();
        let deep = scratch.path(&"d".repeat(60));
        let state = open_state_dir_at(&deep).expect("state");
        match claim_run_in(&state, &run("long"), 1) {
            Err(e @ BusError::Claim { .. }) => {
                assert!(e.to_string().contains("over the 107"), "{e}")
            }
            other => panic!("not refused: {other:?}"),
        }
    }

    #[test]
    fn a_run_never_claimed_cannot_be_joined() {
        let scratch = Scratch::new();
        let state = scratch.path("s");
        let run = run("unclaimed");
        let message = match check_claimed_at(&state, &run) {
            Err(e @ BusError::NotClaimed { .. }) => e.to_string(),
            other => panic!("{other:?}"),
        };
        assert!(message.contains("was never claimed"), "{message}");
        assert!(message.contains("does not exist"), "{message}");
        assert!(!state.exists(), "checking created the state folder");
        // A root without its owner file (made by hand) is not a claim either.
        let state = open_state_dir_at(&state).expect("state");
        DirBuilder::new()
            .mode(0o700)
            .create(state.join(run.as_str()))
            .expect("root");
        assert!(matches!(
            check_claimed_at(&state, &run),
            Err(BusError::NotClaimed { .. })
        ));
    }

    #[test]
    fn joining_an_unclaimed_run_creates_no_file() {
        let run = run("never-claimed");
        match Bus::join(&run, "probe") {
            Err(BusError::NotClaimed { .. }) => {}
            Err(other) => panic!("{other}"),
            Ok(_) => panic!("joined a run nobody claimed"),
        }
        assert!(run_resources(&run).is_empty(), "{:?}", run_resources(&run));
        let prefix = run.prefix();
        let shm: Vec<_> = std::fs::read_dir(SHM_DIR)
            .expect("/dev/shm")
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
            .map(|e| e.path())
            .collect();
        assert!(shm.is_empty(), "{shm:?}");
    }

    use crate::Bus;

    /// A node of `run` whose root is `root`, as a loop process would hold one.
    fn node_in(run: &RunId, root: &Path) -> Node<ipc::Service> {
        let config = run.iceoryx_config_at(root).expect("config");
        NodeBuilder::new()
            .config(&config)
            .create::<ipc::Service>()
            .expect("node")
    }

    #[test]
    fn only_this_users_real_runs_with_a_dead_owner_and_no_live_node_are_stale() {
        let scratch = Scratch::new();
        let state = open_state_dir_at(&scratch.path("s")).expect("state");
        let dead = dead_pid();
        let gone = run("gone");
        claim_run_in(&state, &gone, dead).expect("claim");
        let alive = run("alive");
        claim_run_in(&state, &alive, std::process::id()).expect("claim");
        // The processes of a supervisor that was killed, still flying.
        let orphans = run("orphans");
        let orphans_root = claim_run_in(&state, &orphans, dead).expect("claim");
        let node = node_in(&orphans, &orphans_root);
        // Not claims: no owner file; a file with a run's name; junk; a foreign name.
        let no_owner = run("noowner");
        DirBuilder::new()
            .mode(0o700)
            .create(state.join(no_owner.as_str()))
            .expect("dir");
        std::fs::write(state.join(run("afile").as_str()), "").expect("file");
        std::fs::write(state.join("junk"), "").expect("junk");
        DirBuilder::new()
            .mode(0o700)
            .create(state.join("not a run"))
            .expect("dir");
        // A link with a run's name to a stale-looking run elsewhere.
        let elsewhere = scratch.path("elsewhere");
        DirBuilder::new()
            .mode(0o700)
            .create(&elsewhere)
            .expect("dir");
        std::fs::write(elsewhere.join(OWNER_FILE), dead.to_string()).expect("owner");
        std::os::unix::fs::symlink(&elsewhere, state.join(run("link").as_str())).expect("link");
        // Another user's run with a dead owner.
        let foreign = run("foreign");
        if running_as_root() {
            let root = claim_run_in(&state, &foreign, dead).expect("claim");
            chown(&root, 65534);
        }
        // A claim cut short before its rename.
        let cut = run("cut");
        let staging = state.join(format!("{CLAIM_STAGING_PREFIX}{}", cut.as_str()));
        DirBuilder::new()
            .mode(0o700)
            .create(&staging)
            .expect("staging");
        std::fs::write(staging.join(OWNER_FILE), dead.to_string()).expect("owner");

        let mut expected = vec![cut.clone(), gone.clone()];
        expected.sort_by(|a, b| a.as_str().cmp(b.as_str()));
        assert_eq!(stale_runs_at(&state), expected);
        // Once the orphans' node is gone, their run is stale too.
        drop(node);
        assert!(stale_runs_at(&state).contains(&orphans));

        let shm = Path::new(SHM_DIR);
        for stale in stale_runs_at(&state) {
            assert!(remove_run_resources_at(&state, shm, &stale).expect("removed") >= 1);
            assert!(
                run_resources_at(&state, shm, &stale).is_empty(),
                "{stale:?}"
            );
        }
        assert!(stale_runs_at(&state).is_empty());
        for kept in ["junk", "not a run", alive.as_str(), no_owner.as_str()] {
            assert!(state.join(kept).exists(), "{kept} was removed");
        }
        assert!(elsewhere.join(OWNER_FILE).exists(), "followed the link");
        if running_as_root() {
            assert!(
                state.join(foreign.as_str()).exists(),
                "removed another user's run"
            );
        }
        let _ = remove_run_resources_at(&state, shm, &alive);
    }

    #[test]
    fn a_runs_shared_memory_names_are_its_prefix_and_iceoryx2s_hash() {
        let hash = "0354a209029e7d094a819e2d4030ea331e6caaf0";
        assert!(is_run_shm_name(&format!("ql_a_{hash}_12.data"), "ql_a_"));
        // Run `a_b`'s files are not run `a`'s.
        assert!(!is_run_shm_name(&format!("ql_a_b_{hash}_12.data"), "ql_a_"));
        assert!(is_run_shm_name(
            &format!("ql_a_b_{hash}_12.data"),
            "ql_a_b_"
        ));
        assert!(!is_run_shm_name("ql_a_junk", "ql_a_"));
        assert!(!is_run_shm_name(&format!("ql_b_{hash}_1"), "ql_a_"));
    }

    #[test]
    fn a_cleanup_removes_only_this_users_shared_memory_of_the_run() {
        let scratch = Scratch::new();
        let state = open_state_dir_at(&scratch.path("s")).expect("state");
        let shm = scratch.path("shm");
        DirBuilder::new().mode(0o700).create(&shm).expect("shm");
        let run = run("shm");
        let hash = "9204dd183d1c4d8e1ff592a30766ffa6765aa8b5";
        let ours = shm.join(format!("{}{hash}_node.global_mgmt", run.prefix()));
        let theirs = shm.join(format!("{}{hash}_1.data", run.prefix()));
        let other_run = shm.join(format!("{}b_{hash}_1.data", run.prefix()));
        for path in [&ours, &theirs, &other_run] {
            std::fs::write(path, "").expect("file");
        }
        if running_as_root() {
            chown(&theirs, 65534);
        }
        let removed = remove_run_resources_at(&state, &shm, &run).expect("cleanup");
        assert!(!ours.exists());
        assert!(other_run.exists(), "took another run's file");
        if running_as_root() {
            assert_eq!(removed, 1);
            assert!(theirs.exists(), "removed another user's file");
            assert_eq!(run_resources_at(&state, &shm, &run), vec![theirs]);
        }
    }
}
