//! End-to-end: inputs a user can get wrong are refused before anything runs (exit 2,
//! naming the field or flag, the value and what is accepted), and a console that has
//! gone does not end a run.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{summary, supervisor, text, Scratch, SUPERVISOR};

/// The paper preset as a file, with `edit` applied to its text.
fn config_file(scratch: &Scratch, file: &str, edit: impl Fn(String) -> String) -> PathBuf {
    let shown = supervisor(&["config", "show", "paper"]);
    assert_eq!(shown.status.code(), Some(0));
    let path = scratch.path(file);
    std::fs::write(&path, edit(text(&shown.stdout))).expect("write config");
    path
}

/// The preset's line for `key` replaced by `key = value`.
fn set(toml: String, key: &str, value: &str) -> String {
    let line = toml
        .lines()
        .find(|l| l.starts_with(&format!("{key} = ")))
        .unwrap_or_else(|| panic!("the preset has `{key}`"))
        .to_owned();
    toml.replace(&line, &format!("{key} = {value}"))
}

/// Runs the supervisor with `args`, refused with exit 2 and a message holding every
/// one of `says`.
fn refused(args: &[&str], says: &[&str]) {
    let o = supervisor(args);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    for s in says {
        assert!(err.contains(s), "{args:?}: `{s}` not in: {err}");
    }
}

fn arg(path: &Path) -> &str {
    path.to_str().expect("utf8")
}

#[test]
fn a_name_that_is_a_path_or_not_a_plain_name_is_refused_by_check_sim_and_run() {
    let scratch = Scratch::new("bad-name");
    let escape = std::env::temp_dir().join(format!("quadloop-escaped-{}", std::process::id()));
    let long = "n".repeat(5000);
    let names = [
        format!("\"/../../../..{}\"", escape.display()),
        "\"a\\u0000b\"".to_owned(),
        format!("\"{long}\""),
        "\"..\"".to_owned(),
    ];
    for (i, name) in names.iter().enumerate() {
        let file = config_file(&scratch, &format!("name{i}.toml"), |t| set(t, "name", name));
        for command in [
            &["config", "check", "--config", arg(&file)][..],
            &[
                "sim",
                "--no-plots",
                "--duration",
                "0.1",
                "--config",
                arg(&file),
            ],
            &[
                "run",
                "--duration",
                "0.1",
                "--no-rt",
                "--config",
                arg(&file),
            ],
        ] {
            refused(command, &["`name` = ", "1 to 64 characters from A-Z"]);
        }
    }
    assert!(!escape.exists(), "{} was written", escape.display());
}

#[test]
fn a_core_the_machine_lacks_is_refused_naming_the_flag_and_the_cores() {
    for cores in ["1,1,1,1024", "1024,0,0,0", "0,0,0,18446744073709551615"] {
        refused(
            &["run", "--duration", "0.1", "--no-rt", "--cores", cores],
            &[
                &format!("`--cores` = {cores}"),
                "does not exist: this machine has cores 0..=",
            ],
        );
    }
}

#[test]
fn fields_beyond_what_a_run_can_honour_are_refused_by_check_sim_and_run_alike() {
    let scratch = Scratch::new("bad-bounds");
    let cases = [
        ("failsafe_silence_ms", "1e300", "the run lasts 10 s"),
        ("warmup_ms", "999999999999.0", "no cycle is judged"),
        ("settle_s", "1e9", "no estimation error is ever measured"),
        ("mass_kg", "1e308", "must be a finite number in ["),
        ("ix_kgm2", "1e300", "must be a finite number in ["),
        ("ix_kgm2", "1e-300", "must be a finite number in ["),
        ("stage_budget_periods", "[5, 5, 5]", "sum to 15 periods"),
    ];
    for (i, (key, value, says)) in cases.iter().enumerate() {
        let file = config_file(&scratch, &format!("bound{i}.toml"), |t| set(t, key, value));
        for command in [
            &["config", "check", "--config", arg(&file)][..],
            &["sim", "--no-plots", "--config", arg(&file)],
            &[
                "run",
                "--no-rt",
                "--mode",
                "lockstep",
                "--config",
                arg(&file),
            ],
        ] {
            refused(command, &[&format!("{key}` = "), says]);
        }
    }
}

#[test]
fn a_configuration_that_is_not_a_bounded_regular_file_is_refused_at_once() {
    let scratch = Scratch::new("bad-file");
    let fifo = scratch.path("fifo.toml");
    let made = Command::new("mkfifo").arg(&fifo).status().expect("mkfifo");
    assert!(made.success());
    let big = scratch.path("big.toml");
    std::fs::write(&big, vec![b'#'; 2 << 20]).expect("write");
    for (path, why) in [
        (
            Path::new("/dev/zero"),
            "a character device, not a regular file",
        ),
        (&fifo, "a FIFO, not a regular file"),
        (&big, "larger than 1048576 bytes"),
    ] {
        // A FIFO with no writer blocked the old reader forever: give it 20 s.
        let mut child = Command::new(SUPERVISOR)
            .args(["config", "check", "--config", arg(path)])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("supervisor starts");
        let started = Instant::now();
        let status = loop {
            if let Some(status) = child.try_wait().expect("wait") {
                break status;
            }
            if started.elapsed() > Duration::from_secs(20) {
                let _ = child.kill();
                let _ = child.wait();
                panic!("{} still being read after 20 s", path.display());
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        let err = child
            .wait_with_output()
            .map(|o| text(&o.stderr))
            .unwrap_or_default();
        assert_eq!(status.code(), Some(2), "{}: {err}", path.display());
        assert!(
            err.contains(&format!("configuration file {}", path.display())) && err.contains(why),
            "{err}"
        );
    }
}

#[test]
fn an_array_too_long_is_refused_like_one_too_short() {
    let scratch = Scratch::new("bad-array");
    let long = config_file(&scratch, "long.toml", |t| {
        set(t, "gains_g", "[12, 54, 108, 81, \"junk\", true]")
    });
    refused(
        &["config", "check", "--config", arg(&long)],
        &["`observer.gains_g`", "must have exactly 4 elements, not 6"],
    );
    let short = config_file(&scratch, "short.toml", |t| {
        set(t, "gains_g", "[12, 54, 108]")
    });
    refused(
        &["config", "check", "--config", arg(&short)],
        &["observer.gains_g", "length 4"],
    );
}

#[test]
fn a_closed_stdout_does_not_end_the_run_and_its_files_are_written() {
    let scratch = Scratch::new("closed-stdout");
    let out = scratch.path("run");
    with_closed_stdout(&["sim", "--duration", "1", "--no-plots", "--out", arg(&out)]);
    assert_eq!(summary(&out)["status"], "completed");
    assert!(out.join("trajectory.csv").exists());
    // A sweep prints a line per cell and its files; `config list` a line per preset.
    let grid = scratch.path("sweep");
    with_closed_stdout(&["sweep", "--rates", "250,1000", "--out", arg(&grid)]);
    assert!(grid.join("sweep.csv").exists());
    with_closed_stdout(&["config", "list"]);
}

/// Runs the supervisor with `args`, its stdout a pipe whose reading end is closed
/// before it writes a line (as `| head -1` leaves it once it has its line), and checks
/// that it ended normally, without a panic.
fn with_closed_stdout(args: &[&str]) {
    let (reader, writer) = std::io::pipe().expect("pipe");
    drop(reader);
    let mut child = Command::new(SUPERVISOR)
        .args(args)
        .stdout(writer)
        .stderr(Stdio::piped())
        .spawn()
        .expect("supervisor starts");
    let mut stderr = child.stderr.take().expect("stderr");
    let status = child.wait().expect("wait");
    let mut err = String::new();
    let _ = std::io::Read::read_to_string(&mut stderr, &mut err);
    assert_eq!(status.code(), Some(0), "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{args:?}: {err}");
}

#[test]
fn a_kick_is_refused_on_another_role_twice_or_with_an_adaptive_eps() {
    let run = |extra: &[&'static str]| -> Vec<&'static str> {
        let mut args = vec!["run", "--duration", "0.1", "--no-rt", "--no-plots"];
        args.extend(extra);
        args
    };
    refused(
        &run(&["--fault", "kick:plant:t=1:m=0.001"]),
        &[
            "kick:plant:t=1:m=0.001",
            "role must be estimator, not plant",
            "accepted:",
        ],
    );
    refused(
        &run(&["--fault", "kick:estimator:t=1:m=abc"]),
        &["`m=abc` must be a finite number of metres other than 0"],
    );
    refused(
        &run(&[
            "--fault",
            "kick:estimator:t=0.05:m=0.001",
            "--fault",
            "kick:estimator:t=0.06:m=0.001",
        ]),
        &["2 kicks", "give one"],
    );
    refused(
        &run(&[
            "--preset",
            "noisy-adaptive",
            "--fault",
            "kick:estimator:t=0.05:m=0.001",
        ]),
        &["[observer.adaptive_eps]", "remove one of the two"],
    );
}
