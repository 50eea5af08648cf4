//! What a run leaves behind, whatever happens: a folder no other run ever writes into
//! (an `--out` that holds a run is refused, two supervisors racing for one folder never
//! both get it, the default folder is new every time); a summary written first, whole,
//! on a full disk too, with the run's own exit code and the files that could not be
//! written listed; the output's size said, and refused above the limit, before the
//! run; and `sim` stopped by SIGINT or SIGTERM ending interrupted, with its report.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use common::*;

/// A sim of `paper` for `duration` s into `out`, without figures.
fn sim(out: &Path, duration: &str) -> std::process::Output {
    supervisor(&[
        "sim",
        "--no-plots",
        "--duration",
        duration,
        "--out",
        out.to_str().expect("utf8"),
    ])
}

/// A lockstep run of `paper` for `duration` s into `out`, without figures.
fn lockstep(out: &Path, duration: &str, faults: &[&str]) -> Command {
    let mut c = Command::new(SUPERVISOR);
    c.args([
        "run",
        "--mode",
        "lockstep",
        "--no-plots",
        "--duration",
        duration,
    ])
    .arg("--out")
    .arg(out);
    for f in faults {
        c.args(["--fault", f]);
    }
    c
}

#[test]
fn an_out_that_holds_a_run_is_refused_and_left_as_it_was() {
    let scratch = Scratch::new("out-taken");
    let out = scratch.path("run");
    let o = sim(&out, "1");
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let before: Vec<(PathBuf, Vec<u8>)> = ["summary.json", "trajectory.csv", "run.mcap"]
        .iter()
        .map(|f| (out.join(f), std::fs::read(out.join(f)).expect("written")))
        .collect();
    // Again, by `sim` and by `run`: refused, naming the folder and what to do.
    let again = sim(&out, "2");
    let run = {
        let _serial = serial();
        lockstep(&out, "1", &[]).output().expect("supervisor runs")
    };
    for (what, o) in [("sim", again), ("run", run)] {
        assert_eq!(o.status.code(), Some(2), "{what}: {}", text(&o.stdout));
        let e = text(&o.stderr);
        assert!(
            e.contains(&format!("--out {}", out.display()))
                && e.contains("already holds a run")
                && e.contains("pass another --out, or remove that folder"),
            "{what}: {e}"
        );
    }
    for (path, bytes) in &before {
        assert!(
            std::fs::read(path).expect("still there") == *bytes,
            "{} was touched",
            path.display()
        );
    }
    assert!(!out.join("scenario.toml").exists());
    // A run of a supervisor that left no marker (an older one) is a run too.
    let old = scratch.path("old");
    std::fs::create_dir_all(&old).expect("mkdir");
    std::fs::write(old.join("summary.json"), "{}").expect("write");
    let o = sim(&old, "1");
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    assert_eq!(
        std::fs::read_to_string(old.join("summary.json"))
            .ok()
            .as_deref(),
        Some("{}")
    );
    // An empty folder holds no run: it is taken.
    let empty = scratch.path("empty");
    std::fs::create_dir_all(&empty).expect("mkdir");
    let o = sim(&empty, "1");
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    assert_eq!(summary(&empty)["status"], "completed");
}

#[test]
fn two_supervisors_racing_for_one_out_never_both_get_it() {
    let _serial = serial();
    let scratch = Scratch::new("out-race");
    for round in 0..3 {
        let out = scratch.path(&format!("run-{round}"));
        let children: Vec<_> = (0..2)
            .map(|_| {
                lockstep(&out, "1", &[])
                    .stdout(Stdio::null())
                    .stderr(Stdio::piped())
                    .spawn()
                    .expect("supervisor starts")
            })
            .collect();
        let mut codes: Vec<(Option<i32>, String)> = children
            .into_iter()
            .map(|c| {
                let o = c.wait_with_output().expect("exits");
                (o.status.code(), text(&o.stderr))
            })
            .collect();
        codes.sort();
        assert_eq!(codes[0].0, Some(0), "round {round}: {codes:?}");
        assert_eq!(codes[1].0, Some(2), "round {round}: {codes:?}");
        assert!(codes[1].1.contains("already holds a run"), "{codes:?}");
        // The one that ran read its own scenario: the run is the nominal one, whole.
        let s = summary(&out);
        assert_eq!(s["status"], "completed");
        assert_eq!(s["cycles"], 1000);
        assert_no_resources_left(&s);
    }
}

#[test]
fn the_default_folder_is_new_for_every_run_even_at_once() {
    let scratch = Scratch::new("out-default");
    // Four at once in the same second, then one more: five folders under runs/.
    let children: Vec<_> = (0..4)
        .map(|_| {
            Command::new(SUPERVISOR)
                .args(["sim", "--no-plots", "--duration", "0.5"])
                .current_dir(&scratch.0)
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .expect("supervisor starts")
        })
        .collect();
    for c in children {
        let o = c.wait_with_output().expect("exits");
        assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    }
    let o = Command::new(SUPERVISOR)
        .args(["sim", "--no-plots", "--duration", "0.5"])
        .current_dir(&scratch.0)
        .output()
        .expect("supervisor runs");
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let folders: Vec<PathBuf> = std::fs::read_dir(scratch.path("runs"))
        .expect("runs/")
        .flatten()
        .map(|e| e.path())
        .collect();
    assert_eq!(folders.len(), 5, "{folders:?}");
    for f in &folders {
        let name = f.file_name().expect("name").to_string_lossy().into_owned();
        assert!(name.contains("-paper"), "{name}");
        assert_eq!(summary(f)["cycles"], 500, "{name}");
    }
}

/// A tmpfs of `size` mounted at `dir`, unmounted when dropped; `None` (with the
/// reason printed) where mounting is not permitted.
struct SmallDisk(PathBuf);

impl SmallDisk {
    fn mount(dir: &Path, size: &str) -> Option<Self> {
        std::fs::create_dir_all(dir).expect("mount point");
        let o = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir)
            .output();
        match o {
            Ok(o) if o.status.success() => Some(Self(dir.to_path_buf())),
            Ok(o) => {
                eprintln!(
                    "skipped: cannot mount a {size} tmpfs (needs root): {}",
                    text(&o.stderr).trim()
                );
                None
            }
            Err(e) => {
                eprintln!("skipped: no `mount` ({e})");
                None
            }
        }
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

/// The names in `files_not_written` of a summary.
fn not_written(s: &serde_json::Value) -> Vec<String> {
    s["files_not_written"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|f| f["file"].as_str().expect("file").to_owned())
                .collect()
        })
        .unwrap_or_default()
}

#[test]
fn a_full_disk_still_gets_the_summary_and_the_runs_own_exit_code() {
    let scratch = Scratch::new("full-disk");
    let Some(disk) = SmallDisk::mount(&scratch.path("disk"), "64k") else {
        return;
    };
    // A lockstep run that ends in failsafe (its controller killed at cycle 500) on a
    // disk too small for its files: the summary is written first and whole, every file
    // that did not fit is removed and listed, and the exit code is the failsafe's.
    let out = disk.0.join("run");
    let o = {
        let _serial = serial();
        lockstep(&out, "1", &["kill:controller:t=0.5"])
            .output()
            .expect("supervisor runs")
    };
    let e = text(&o.stderr);
    assert_eq!(o.status.code(), Some(4), "{e}");
    let s = summary(&out);
    assert_eq!(s["status"], "failsafe", "{s}");
    let missing = not_written(&s);
    for file in ["trajectory.csv", "run.mcap"] {
        assert!(missing.iter().any(|m| m == file), "{missing:?}");
        assert!(e.contains(&format!("warning: {file} not written")), "{e}");
    }
    for file in &missing {
        assert!(!out.join(file).exists(), "{file} left cut short");
    }
    assert_no_resources_left(&s);
    // `sim` alike, on a disk of its own: its own exit code, the summary, the CSV
    // listed.
    let Some(disk) = SmallDisk::mount(&scratch.path("sim-disk"), "64k") else {
        return;
    };
    let out = disk.0.join("sim");
    let o = sim(&out, "1");
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let s = summary(&out);
    assert_eq!(s["status"], "completed");
    assert!(
        not_written(&s).contains(&"trajectory.csv".to_owned()),
        "{s}"
    );
    assert!(!out.join("trajectory.csv").exists());
}

/// Runs `command` and returns its output with the most memory it held, bytes.
// The child is reaped by `wait4`, which gives its resource usage (std's wait does not).
#[allow(clippy::zombie_processes)]
fn output_and_peak_memory(command: &mut Command) -> (std::process::Output, u64) {
    let child = command
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("supervisor starts");
    let pid = child.id() as i32;
    let read = |pipe: Option<Box<dyn std::io::Read + Send>>| {
        std::thread::spawn(move || {
            let mut bytes = Vec::new();
            if let Some(mut p) = pipe {
                let _ = p.read_to_end(&mut bytes);
            }
            bytes
        })
    };
    let stdout = read(child.stdout.map(|p| Box::new(p) as _));
    let stderr = read(child.stderr.map(|p| Box::new(p) as _));
    let mut status = 0;
    // SAFETY: plain structs filled by the kernel for our own child.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let waited = unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
    assert_eq!(waited, pid, "wait4");
    use std::os::unix::process::ExitStatusExt;
    let output = std::process::Output {
        status: std::process::ExitStatus::from_raw(status),
        stdout: stdout.join().expect("stdout"),
        stderr: stderr.join().expect("stderr"),
    };
    (output, usage.ru_maxrss as u64 * 1024)
}

#[test]
fn the_output_is_sized_and_its_folder_taken_before_the_run() {
    let scratch = Scratch::new("out-size");
    // A valid 1 MHz x 10 s scenario: 10 million cycles, whose record alone is 3 GB in
    // memory. Refused, saying the size and the flag, before anything is computed: the
    // supervisor never holds a tenth of that record.
    let record_bytes = 10_000_000u64 * 37 * 8;
    let unwritable = scratch.path("a-file");
    std::fs::write(&unwritable, "").expect("write");
    let out = unwritable.join("run");
    let big = |extra: &[&str]| {
        let mut c = Command::new(SUPERVISOR);
        c.args([
            "sim",
            "--no-plots",
            "--rate",
            "1000000",
            "--duration",
            "10",
            "--out",
        ])
        .arg(&out)
        .args(extra);
        output_and_peak_memory(&mut c)
    };
    let (o, peak) = big(&[]);
    let e = text(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(
        e.contains("17.0 GB for 10000000 cycles") && e.contains("--allow-large-output"),
        "{e}"
    );
    assert!(peak < record_bytes / 10, "held {peak} bytes");
    // Allowed, it meets the folder it cannot write: refused before the run, too.
    let (o, peak) = big(&["--allow-large-output"]);
    let e = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        e.contains(&format!("cannot write {}", out.display())),
        "{e}"
    );
    assert!(peak < record_bytes / 10, "held {peak} bytes");
    // Above the warning threshold and below the limit: said up front.
    let o = supervisor(&[
        "sim",
        "--no-plots",
        "--rate",
        "100000",
        "--duration",
        "2",
        "--out",
        out.to_str().expect("utf8"),
    ]);
    let e = text(&o.stderr);
    assert!(
        e.contains("warning: this run will write about 340 MB for 200000 cycles"),
        "{e}"
    );
}

/// Sends `signal` to a `sim` of a million cycles once it has taken its folder (it
/// is computing then), and returns its exit code and summary.
fn interrupted_sim(out: &Path, signal: i32) -> (Option<i32>, serde_json::Value) {
    let mut child = Command::new(SUPERVISOR)
        .args([
            "sim",
            "--no-plots",
            "--rate",
            "10000",
            "--duration",
            "100",
            "--out",
        ])
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("supervisor starts");
    // The folder is taken just before the run; a supervisor that takes none is
    // signalled after a while anyway.
    for _ in 0..2000 {
        if out.join(run_files::output::RUN_MARKER).exists() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    // SAFETY: signalling our own child.
    unsafe { libc::kill(child.id() as i32, signal) };
    let status = child.wait().expect("exits");
    (status.code(), summary(out))
}

#[test]
fn sim_stopped_by_sigint_or_sigterm_ends_interrupted_with_its_report() {
    let _serial = serial();
    let scratch = Scratch::new("sim-signal");
    for (name, signal) in [("sigint", libc::SIGINT), ("sigterm", libc::SIGTERM)] {
        let out = scratch.path(name);
        let (code, s) = interrupted_sim(&out, signal);
        assert_eq!(code, Some(5), "{name}");
        assert_eq!(s["status"], "interrupted", "{name}: {s}");
        assert_eq!(s["reason"], format!("stopped by signal {signal}"));
        let cycles = num(&s, "/cycles");
        assert!(cycles < num(&s, "/cycles_planned"), "{name}: {s}");
        // The record up to the signal, written: a header and a row per cycle.
        let csv = std::fs::read_to_string(out.join("trajectory.csv")).expect("csv");
        assert_eq!(csv.lines().count() as f64, cycles + 1.0, "{name}");
    }
}
