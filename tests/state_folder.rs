//! The iceoryx2 state folder (docs/threat-model.md): this user's own, refused when
//! unsafe, with nothing followed through a symbolic link; a cleanup that removes only
//! this user's runs whose supervisor is dead and whose processes are all gone; and no
//! loop process that creates state for a run nobody claimed.
//!
//! Each test points the supervisor and the processes at a state folder of its own
//! (`QUADLOOP_STATE_DIR`), so that what it plants there never meets another run.

mod common;

use std::io::{BufRead, BufReader};
use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use common::*;

const PLANT: &str = env!("CARGO_BIN_EXE_plant");
const ESTIMATOR: &str = env!("CARGO_BIN_EXE_estimator");
const CONTROLLER: &str = env!("CARGO_BIN_EXE_controller");

const SIGKILL: i32 = 9;
const SIGSTOP: i32 = 19;

extern "C" {
    #[link_name = "kill"]
    fn libc_kill(pid: i32, signal: i32) -> i32;
    #[link_name = "geteuid"]
    fn libc_geteuid() -> u32;
}

fn kill(pid: u32, signal: i32) {
    // SAFETY: signalling a process this test started (or one of its run's).
    unsafe { libc_kill(pid as i32, signal) };
}

fn running_as_root() -> bool {
    // SAFETY: geteuid has no preconditions.
    unsafe { libc_geteuid() == 0 }
}

/// A short folder under /tmp for a test's state folder (iceoryx2's socket paths under
/// a run's root must fit in 107 bytes), removed when dropped.
struct Base(PathBuf);

impl Base {
    fn new() -> Self {
        static NEXT: AtomicUsize = AtomicUsize::new(0);
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let dir = PathBuf::from(format!("/tmp/qls{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::DirBuilder::new()
            .mode(0o700)
            .create(&dir)
            .expect("base dir");
        Self(dir)
    }
    fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for Base {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn private_dir(path: &Path) {
    std::fs::DirBuilder::new()
        .mode(0o700)
        .create(path)
        .expect("dir");
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o700)).expect("chmod");
}

/// A pid that names no process: a child's, once reaped.
fn dead_pid() -> u32 {
    let mut child = Command::new("true").spawn().expect("true");
    let pid = child.id();
    child.wait().expect("reaped");
    pid
}

/// A short lockstep run with its iceoryx2 state in `state`.
fn lockstep_run(state: &Path, out: &Path) -> Output {
    Command::new(SUPERVISOR)
        .args([
            "run",
            "--mode",
            "lockstep",
            "--duration",
            "1",
            "--no-plots",
            "--out",
        ])
        .arg(out)
        .env(bus::STATE_DIR_ENV, state)
        .output()
        .expect("supervisor runs")
}

/// Every path under `dir` (not following links), sorted.
fn tree(dir: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).expect("read dir").flatten() {
            let path = entry.path();
            if std::fs::symlink_metadata(&path).expect("lstat").is_dir() {
                stack.push(path.clone());
            }
            found.push(path);
        }
    }
    found.sort();
    found
}

/// The run's refusal: a failed run whose error names `path` and says what was found
/// (`found`) and what is expected.
fn assert_refused(o: &Output, path: &Path, found: &str) {
    let err = text(&o.stderr);
    assert_ne!(o.status.code(), Some(0), "ran: {err}");
    assert!(err.contains(&path.display().to_string()), "{err}");
    assert!(err.contains(found), "{err}");
    assert!(err.contains("expected a directory"), "{err}");
    assert!(err.contains("mode 0700"), "{err}");
}

#[test]
fn a_symlinked_state_folder_is_refused_and_nothing_behind_it_is_touched() {
    let _serial = serial();
    let base = Base::new();
    // What a local user links the state folder to: somebody's files, one of them a
    // folder with a run's name and no owner file, as the old cleanup took for stale.
    let victim = base.path("victim");
    private_dir(&victim);
    private_dir(&victim.join("r1-1"));
    std::fs::write(victim.join("r1-1").join("thesis.tex"), "years").expect("file");
    private_dir(&victim.join("r2-2"));
    std::fs::write(
        victim.join("r2-2").join(bus::OWNER_FILE),
        dead_pid().to_string(),
    )
    .expect("owner");
    let before = tree(&victim);
    let state = base.path("s");
    std::os::unix::fs::symlink(&victim, &state).expect("symlink");

    let o = lockstep_run(&state, &base.path("out"));
    assert_refused(
        &o,
        &state,
        &format!("a symbolic link to {}", victim.display()),
    );
    assert_eq!(tree(&victim), before, "behind the link changed");
}

#[test]
fn junk_in_the_state_folder_neither_fails_a_run_nor_is_removed() {
    let _serial = serial();
    let base = Base::new();
    let state = base.path("s");
    private_dir(&state);
    std::fs::write(state.join("junk"), "").expect("junk");
    std::fs::write(state.join("r5-5"), "a file with a run's name").expect("file");
    private_dir(&state.join("not a run"));
    private_dir(&state.join("r6-6"));
    // Beside the junk, a stale run (owner dead, no node) and its shared memory: the
    // run's cleanup must find it, so this run did look in the folder.
    let stale = format!("stale-{}", std::process::id());
    private_dir(&state.join(&stale));
    std::fs::write(
        state.join(&stale).join(bus::OWNER_FILE),
        dead_pid().to_string(),
    )
    .expect("owner");
    let hash = "0354a209029e7d094a819e2d4030ea331e6caaf0";
    let stale_shm = PathBuf::from(format!("/dev/shm/ql_{stale}_{hash}_1.data"));
    std::fs::write(&stale_shm, "").expect("shm file");
    // The same run's name on another user's file: not ours to remove.
    let foreign_shm = PathBuf::from(format!("/dev/shm/ql_{stale}_{hash}_2.data"));
    let _planted = RemoveOnDrop(vec![stale_shm.clone(), foreign_shm.clone()]);
    if running_as_root() {
        std::fs::write(&foreign_shm, "").expect("shm file");
        std::os::unix::fs::lchown(&foreign_shm, Some(65534), None).expect("chown");
    }

    let out = base.path("out");
    let o = lockstep_run(&state, &out);
    let foreign_kept = foreign_shm.exists();
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    for kept in ["junk", "r5-5", "not a run", "r6-6"] {
        assert!(state.join(kept).exists(), "{kept} was removed");
    }
    assert!(
        !state.join(&stale).exists(),
        "the stale run was not removed"
    );
    assert!(
        !stale_shm.exists(),
        "the stale run's shared memory was not removed"
    );
    if running_as_root() {
        assert!(foreign_kept, "another user's file was removed");
    }
    assert_no_resources_left_in(&summary(&out), &state);
}

#[test]
fn a_state_folder_with_the_wrong_mode_or_owner_is_refused_with_a_clear_message() {
    let _serial = serial();
    let base = Base::new();
    let state = base.path("s");
    private_dir(&state);
    std::fs::set_permissions(&state, std::fs::Permissions::from_mode(0o755)).expect("chmod");
    let o = lockstep_run(&state, &base.path("out-mode"));
    assert_refused(
        &o,
        &state,
        "a directory with mode 0755, open to group or others",
    );
    assert!(tree(&state).is_empty(), "{:?}", tree(&state));

    if running_as_root() {
        std::fs::set_permissions(&state, std::fs::Permissions::from_mode(0o700)).expect("chmod");
        std::os::unix::fs::lchown(&state, Some(65534), None).expect("chown");
        let o = lockstep_run(&state, &base.path("out-owner"));
        assert_refused(&o, &state, "a directory owned by uid 65534");
        assert!(text(&o.stderr).contains("owned by uid 0 (the user running this process)"));
        assert!(tree(&state).is_empty(), "{:?}", tree(&state));
    }

    let o = lockstep_run(Path::new("relative/state"), &base.path("out-relative"));
    assert_refused(&o, Path::new("relative/state"), "a relative path");
    // A file where the folder should be.
    let file = base.path("f");
    std::fs::write(&file, "").expect("file");
    let o = lockstep_run(&file, &base.path("out-file"));
    assert_refused(&o, &file, "found a regular file");
}

/// The flags the supervisor prints for an external `role`, and its stderr's reader
/// for the rest.
fn external_flags(supervisor: &mut Child) -> Vec<String> {
    let stderr = supervisor.stderr.take().expect("stderr");
    let mut lines = BufReader::new(stderr).lines();
    let flags = external_command_flags(&mut lines.by_ref().map_while(Result::ok));
    // Keep draining, so that the supervisor never blocks on a full pipe.
    std::thread::spawn(move || for _ in lines {});
    flags
}

fn flag<'a>(flags: &'a [String], name: &str) -> &'a str {
    let at = flags.iter().position(|f| f == name).expect("flag");
    &flags[at + 1]
}

/// A run's processes, stopped on drop (a test that passed or panicked): the children
/// it holds that are not yet reaped, and every process whose command line names the
/// run. None may be left flying at SCHED_FIFO.
struct KillRunOnDrop {
    run_id: String,
    children: Vec<Child>,
}

impl Drop for KillRunOnDrop {
    fn drop(&mut self) {
        for child in &mut self.children {
            if matches!(child.try_wait(), Ok(None)) {
                let _ = child.kill();
                let _ = child.wait();
            }
        }
        for pid in processes_with(&self.run_id) {
            kill(pid, SIGKILL);
        }
    }
}

/// Files a test planted outside its folders, removed on drop.
struct RemoveOnDrop(Vec<PathBuf>);

impl Drop for RemoveOnDrop {
    fn drop(&mut self) {
        for path in &self.0 {
            let _ = std::fs::remove_file(path);
        }
    }
}

/// Whether `pid` has exited (gone, or a zombie nobody reaped yet).
fn exited(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        Ok(stat) => stat
            .rsplit(')')
            .next()
            .is_some_and(|rest| rest.trim_start().starts_with('Z')),
    }
}

#[test]
fn a_stale_run_is_kept_while_a_node_lives_and_removed_once_its_processes_are_gone() {
    let _serial = serial();
    let base = Base::new();
    let state = base.path("s");
    let scratch = Scratch::new("state-orphans");
    let scenario = scenario_without_miss_failsafe(&scratch.0);
    // A run whose plant is started by hand, as a bridge would be.
    let mut first = Command::new(SUPERVISOR)
        .args([
            "run",
            "--no-plots",
            "--duration",
            "30",
            "--external",
            "plant",
            // A test that cannot start its plant fails in a minute, not five.
            "--handshake-timeout",
            "60",
        ])
        .arg("--config")
        .arg(&scenario)
        .arg("--out")
        .arg(scratch.path("first"))
        .env(bus::STATE_DIR_ENV, &state)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("supervisor starts");
    let flags = external_flags(&mut first);
    let run_id = flag(&flags, "--run-id").to_owned();
    let plant = Command::new(PLANT)
        .args(&flags) // the printed flags name its report
        .env(bus::STATE_DIR_ENV, &state)
        .stderr(Stdio::null())
        .spawn()
        .expect("plant starts");
    let mut run = KillRunOnDrop {
        run_id: run_id.clone(),
        children: vec![first, plant],
    };
    std::thread::sleep(Duration::from_millis(2000));
    for (child, who) in run.children.iter_mut().zip(["the run", "the plant"]) {
        assert!(child.try_wait().expect(who).is_none(), "{who} ended");
    }
    // The plant held still (its node stays alive), then the supervisor killed: its run
    // is stale by its owner file, but not all its processes are gone.
    kill(run.children[1].id(), SIGSTOP);
    kill(run.children[0].id(), SIGKILL);
    run.children[0].wait().expect("supervisor reaped");
    let root = state.join(&run_id);
    assert!(root.join(bus::OWNER_FILE).exists());

    let o = lockstep_run(&state, &scratch.path("second"));
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    assert!(
        root.join(bus::OWNER_FILE).exists(),
        "a run with a live node was removed"
    );
    assert_no_resources_left_in(&summary(&scratch.path("second")), &state);

    // Now every process of that run goes: its files go with the next run.
    kill(run.children[1].id(), SIGKILL);
    run.children[1].wait().expect("plant reaped");
    let orphans = processes_with(&run_id);
    for &pid in &orphans {
        kill(pid, SIGKILL);
    }
    for _ in 0..500 {
        if orphans.iter().all(|&pid| exited(pid)) {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(
        orphans.iter().all(|&pid| exited(pid)),
        "{orphans:?} live on"
    );
    assert!(!files_of_run(&run_id, &state).is_empty());
    let o = lockstep_run(&state, &scratch.path("third"));
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    assert_no_files_of_run(&run_id, &state);
    assert_no_resources_left_in(&summary(&scratch.path("third")), &state);
}

#[test]
fn a_loop_process_given_an_unclaimed_run_id_exits_with_a_clear_error_and_leaves_no_file() {
    let _serial = serial();
    let base = Base::new();
    let state = base.path("s");
    // A real scenario file, as a supervisor writes it for its processes.
    let out = base.path("out");
    let o = lockstep_run(&state, &out);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let scenario = out.join("scenario.toml");
    let missing_state = base.path("none");
    for (role, exe) in [
        ("plant", PLANT),
        ("estimator", ESTIMATOR),
        ("controller", CONTROLLER),
    ] {
        let run_id = format!("unclaimed-{role}-{}", std::process::id());
        // With the state folder there and without it.
        for state in [&state, &missing_state] {
            let o = Command::new(exe)
                .args(["--run-id", &run_id, "--mode", "lockstep", "--scenario"])
                .arg(&scenario)
                .arg("--report")
                .arg(base.path(&format!("{role}.json")))
                .env(bus::STATE_DIR_ENV, state)
                .output()
                .expect("process runs");
            let err = text(&o.stderr);
            assert_eq!(o.status.code(), Some(1), "{role}: {err}");
            assert!(
                err.contains(&format!("run `{run_id}` was never claimed")),
                "{role}: {err}"
            );
            assert!(err.contains(bus::OWNER_FILE), "{role}: {err}");
            assert_no_files_of_run(&run_id, state);
        }
    }
    assert!(
        !missing_state.exists(),
        "a process created the state folder"
    );
    let meta = std::fs::symlink_metadata(&state).expect("state");
    assert_eq!(meta.mode() & 0o7777, 0o700);
}
