//! What the end-to-end tests share: scratch directories, running the supervisor,
//! reading its summary, and checking that a run left no iceoryx2 file behind.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Mutex;

pub const SUPERVISOR: &str = env!("CARGO_BIN_EXE_supervisor");
/// The bench's ring node, which the rate probe starts.
pub const RING_NODE: &str = env!("CARGO_BIN_EXE_ring-node");

static SERIAL: Mutex<()> = Mutex::new(());

/// The serial group: tests that run the loop in real time take this lock, so that two
/// loops never share the two cores. (Test binaries run one after another.)
pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// A scratch directory removed when dropped.
pub struct Scratch(pub PathBuf);

impl Scratch {
    pub fn new(label: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("quadloop-mp-{label}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("scratch dir");
        Self(dir)
    }
    pub fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

pub fn supervisor(args: &[&str]) -> Output {
    Command::new(SUPERVISOR)
        .args(args)
        .output()
        .expect("supervisor runs")
}

pub fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

pub fn summary(dir: &Path) -> serde_json::Value {
    let t = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    serde_json::from_str(&t).expect("JSON")
}

/// The cells of a sweep written into `out` (its `sweep.json`).
pub fn sweep_rows(out: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(out.join("sweep.json")).expect("sweep.json");
    let rows: serde_json::Value = serde_json::from_str(&text).expect("JSON");
    rows.as_array().expect("rows").clone()
}

pub fn num(v: &serde_json::Value, pointer: &str) -> f64 {
    v.pointer(pointer)
        .and_then(|x| x.as_f64())
        .unwrap_or_else(|| panic!("{pointer} missing in {v}"))
}

/// No file of the run is left in /dev/shm or in the state folder (this user's default).
pub fn assert_no_resources_left(s: &serde_json::Value) {
    assert_no_resources_left_in(s, &bus::state_dir());
}

/// No file of the run is left in /dev/shm or in the state folder `state`.
pub fn assert_no_resources_left_in(s: &serde_json::Value, state: &Path) {
    let run_id = s["loop"]["run_id"].as_str().expect("run id");
    assert_no_files_of_run(run_id, state);
    assert_eq!(s["loop"]["resources_left"], 0);
}

/// The run's files in /dev/shm (any name with its prefix) and in `state`.
pub fn files_of_run(run_id: &str, state: &Path) -> Vec<PathBuf> {
    let prefix = format!("ql_{run_id}_");
    let mut found: Vec<PathBuf> = std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
                .map(|e| e.path())
                .collect()
        })
        .unwrap_or_default();
    for name in [run_id.to_owned(), format!(".claim-{run_id}")] {
        let path = state.join(name);
        if std::fs::symlink_metadata(&path).is_ok() {
            found.push(path);
        }
    }
    found
}

/// Nothing of run `run_id` is left in /dev/shm or in `state`.
pub fn assert_no_files_of_run(run_id: &str, state: &Path) {
    let left = files_of_run(run_id, state);
    assert!(left.is_empty(), "left: {left:?}");
}

/// The `paper` scenario with a failsafe that only silence and deaths trigger, written
/// into `dir`: tests of one supervisor rule use it so that the shared machine's own
/// deadline misses (at times a fifth of all cycles here, in bursts) cannot end the run
/// through another rule first.
pub fn scenario_without_miss_failsafe(dir: &Path) -> PathBuf {
    let o = supervisor(&["config", "show", "paper"]);
    assert_eq!(o.status.code(), Some(0));
    let toml = text(&o.stdout).replace("failsafe_stale_ms = 50.0", "failsafe_stale_ms = 1e9");
    assert!(toml.contains("failsafe_stale_ms = 1e9"));
    let path = dir.join("scenario-without-miss-failsafe.toml");
    std::fs::write(&path, toml).expect("write scenario");
    path
}

/// A realtime run of `seconds` of the paper scenario without the miss failsafe (so
/// that only the rule under test ends it), into `scratch`'s `name`, with `extra`
/// flags: its exit code and summary.
pub fn run_paper_without_miss_failsafe(
    scratch: &Scratch,
    name: &str,
    seconds: &str,
    extra: &[&str],
) -> (Option<i32>, serde_json::Value) {
    let scenario = scenario_without_miss_failsafe(&scratch.0);
    run_scenario(scratch, name, seconds, &scenario, extra)
}

/// A realtime run of `seconds` of `scenario` into `scratch`'s `name`, with `extra`
/// flags: its exit code and summary.
pub fn run_scenario(
    scratch: &Scratch,
    name: &str,
    seconds: &str,
    scenario: &Path,
    extra: &[&str],
) -> (Option<i32>, serde_json::Value) {
    let out = scratch.path(name);
    let o = Command::new(SUPERVISOR)
        .args(["run", "--duration", seconds, "--no-plots", "--config"])
        .arg(scenario)
        .arg("--out")
        .arg(&out)
        .args(extra)
        .output()
        .expect("supervisor runs");
    let s = summary(&out);
    eprintln!("{name}: {}", s["verdict"]);
    (o.status.code(), s)
}

/// The run of `scratch`'s `name` (the scenario without the miss failsafe, `seconds`
/// long) replayed in process on its own folder: the replay's `replayed_timing`.
pub fn replay_of_run(scratch: &Scratch, name: &str, seconds: &str) -> serde_json::Value {
    let replayed = scratch.path(&format!("{name}-replayed"));
    let o = Command::new(SUPERVISOR)
        .args(["sim", "--duration", seconds, "--no-plots", "--config"])
        .arg(scratch.0.join("scenario-without-miss-failsafe.toml"))
        .arg("--replay-timing")
        .arg(scratch.path(name))
        .arg("--out")
        .arg(&replayed)
        .output()
        .expect("supervisor runs");
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    summary(&replayed)["replayed_timing"].clone()
}

/// Why the replay `timing` ([`replay_of_run`]) is not bit for bit, asserting that it
/// is not.
pub fn not_bit_for_bit(timing: &serde_json::Value) -> String {
    assert_eq!(timing["bit_for_bit"], false, "{timing}");
    timing["not_bit_for_bit"]
        .as_str()
        .unwrap_or_default()
        .to_owned()
}

/// A plant started as `role_cmd` (`--role-cmd`) and killed 1 s into a 2 s run: a
/// death, exit 4 and SIGKILL, as for the supervisor's own plant.
pub fn assert_killed_plant_is_a_death(scratch: &Scratch, role_cmd: &str) {
    let (code, s) = run_paper_without_miss_failsafe(
        scratch,
        "killed",
        "2",
        &["--role-cmd", role_cmd, "--fault", "kill:plant:t=1"],
    );
    assert_eq!(code, Some(4), "{s}");
    assert_eq!(s["status"], "failsafe");
    let death = &s["loop"]["deaths"][0];
    assert_eq!(death["exit"]["role"], "plant", "{s}");
    assert_eq!(death["exit"]["signal"], 9, "{s}");
    assert_no_resources_left(&s);
}

/// A plant started as `role_cmd` whose controller is killed 1 s into a 2 s run: it
/// levels the vehicle and reports the hold, on the supervisor's failsafe or on seeing
/// the controller gone, whichever it meets first (as the built-in plant does).
pub fn assert_plant_levels_without_its_controller(scratch: &Scratch, role_cmd: &str) {
    let (code, s) = run_paper_without_miss_failsafe(
        scratch,
        "controller-killed",
        "2",
        &["--role-cmd", role_cmd, "--fault", "kill:controller:t=1"],
    );
    assert_eq!(code, Some(4), "{s}");
    let plant = &s["loop"]["processes"]["plant"];
    assert!(
        plant["end"] == "failsafe" || plant["end"] == "controller-gone",
        "{plant}"
    );
    assert_levelled(plant);
    assert_no_resources_left(&s);
}

/// Processes whose command line holds `needle`, but not this one.
pub fn processes_with(needle: &str) -> Vec<u32> {
    let me = std::process::id();
    std::fs::read_dir("/proc")
        .expect("/proc")
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
        .filter(|&pid| pid != me)
        .filter(|pid| {
            std::fs::read(format!("/proc/{pid}/cmdline"))
                .is_ok_and(|c| String::from_utf8_lossy(&c).contains(needle))
        })
        .collect()
}

/// The flags of the command line the supervisor prints for an external role, read
/// from its standard error's `lines` (which are left after that line): "waiting N s
/// for external ROLE: start it, as this user, with", then "  <your ROLE> --run-id ...".
pub fn external_command_flags(lines: &mut impl Iterator<Item = String>) -> Vec<String> {
    // The line may begin with the environment the process needs
    // (`QUADLOOP_STATE_DIR=... <your plant> --run-id ...`).
    let line = lines
        .find(|l| l.contains("<your "))
        .expect("the supervisor prints the command line");
    line.split_once("> ")
        .expect("flags after the program")
        .1
        .split_whitespace()
        .map(str::to_owned)
        .collect()
}

/// A Python virtual environment under the target directory with `requirements`
/// installed from PyPI, made once per target directory (a marker file says it is
/// complete); returns its interpreter.
pub fn python_venv(name: &str, requirements: &[&str]) -> PathBuf {
    let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let python = venv.join("bin").join("python");
    let ready = venv.join("ready");
    if !ready.exists() {
        let made = Command::new("python3")
            .args(["-m", "venv"])
            .arg(&venv)
            .status()
            .expect("python3 runs");
        assert!(made.success(), "python3 -m venv {}", venv.display());
        let pip = Command::new(&python)
            .args(["-m", "pip", "install", "--quiet"])
            .args(requirements)
            .output()
            .expect("pip runs");
        assert!(
            pip.status.success(),
            "pip install {requirements:?}: {}",
            text(&pip.stderr)
        );
        std::fs::write(&ready, "").expect("marker");
    }
    python
}

/// The plant's report says its failsafe hold levelled the vehicle: pitch and roll
/// within 0.01 rad at the hold's end.
pub fn assert_levelled(plant: &serde_json::Value) {
    let level = plant["failsafe"]["final_attitude"]
        .as_array()
        .unwrap_or_else(|| panic!("no failsafe hold in the plant's report: {plant}"));
    assert!(
        level
            .iter()
            .all(|a| a.as_f64().is_some_and(|a| a.abs() < 0.01)),
        "{plant}"
    );
}
