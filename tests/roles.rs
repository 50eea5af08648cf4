//! A role played by another program: `--role-cmd` (the supervisor starts a user's
//! command in the role) and `--external` (a user starts it by hand), with the
//! handshake's time limit and its exit code.

mod common;

use std::path::Path;

use common::*;

/// The built plant executable, next to the supervisor.
fn plant_bin() -> String {
    Path::new(SUPERVISOR)
        .with_file_name("plant")
        .to_str()
        .expect("utf8")
        .to_owned()
}

#[test]
fn a_role_command_is_started_with_the_runs_flags_and_flies_like_the_built_in_process() {
    let _serial = serial();
    let scratch = Scratch::new("role-cmd");
    let out = scratch.path("run");
    // `--role-cmd` runs the command line through `sh -c` with the flags appended: a
    // program that starts another (as `env` does) shows the words reach it as given.
    let role_cmd = format!("plant=env QUADLOOP_ROLE_CMD_TEST=1 {}", plant_bin());
    let o = supervisor(&[
        "run",
        "--mode",
        "lockstep",
        "--duration",
        "1",
        "--no-plots",
        "--role-cmd",
        &role_cmd,
        "--out",
        out.to_str().expect("utf8"),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let s = summary(&out);
    assert_eq!(s["status"], "completed");
    assert_eq!(num(&s, "/cycles"), 1000.0);
    // Its report was read back like the built-in plant's, from the --report it was given.
    assert_eq!(s["loop"]["processes"]["plant"]["end"], "completed", "{s}");
    let plant_exit = s["loop"]["exits"]
        .as_array()
        .expect("exits")
        .iter()
        .find(|e| e["role"] == "plant")
        .expect("the plant's exit")
        .clone();
    assert_eq!(plant_exit["code"], 0, "{plant_exit}");
    assert_no_resources_left(&s);
}

#[test]
fn a_role_that_never_connects_ends_the_handshake_with_its_own_exit_code() {
    let _serial = serial();
    let scratch = Scratch::new("role-cmd-silent");
    let out = scratch.path("run");
    let o = supervisor(&[
        "run",
        "--duration",
        "1",
        "--no-plots",
        "--role-cmd",
        // The flags appended become the comment's words: a process that never joins.
        "plant=sleep 60 #",
        "--handshake-timeout",
        "1",
        "--out",
        out.to_str().expect("utf8"),
    ]);
    let stderr = text(&o.stderr);
    assert_eq!(o.status.code(), Some(6), "{stderr}");
    assert!(
        stderr.contains("did not connect within 1.0 s (--handshake-timeout)")
            && stderr.contains("from plant"),
        "{stderr}"
    );
    // The role's process was stopped with the others: nothing of it runs on.
    let ps = std::process::Command::new("pgrep")
        .args(["-f", "^sleep 60"])
        .output()
        .expect("pgrep");
    assert!(ps.stdout.is_empty(), "left running: {}", text(&ps.stdout));
}

#[test]
fn an_external_role_is_told_its_complete_command_line_and_how_long_it_has() {
    let _serial = serial();
    let scratch = Scratch::new("external-announce");
    let out = scratch.path("run");
    let o = supervisor(&[
        "run",
        "--duration",
        "1",
        "--no-plots",
        "--external",
        "plant",
        "--cores",
        "1,1,1,0",
        "--handshake-timeout",
        "1",
        "--out",
        out.to_str().expect("utf8"),
    ]);
    let stderr = text(&o.stderr);
    assert_eq!(o.status.code(), Some(6), "{stderr}");
    let line = stderr
        .lines()
        .skip_while(|l| !l.starts_with("waiting 1 s for external plant"))
        .nth(1)
        .unwrap_or_else(|| panic!("no command line printed: {stderr}"));
    let report = out.join("plant.json");
    for flag in [
        "--run-id ".to_owned(),
        format!("--scenario {}", out.join("scenario.toml").display()),
        "--mode realtime".to_owned(),
        format!("--report {}", report.display()),
        "--core 1".to_owned(),
        "--rt-priority 80".to_owned(),
    ] {
        assert!(line.contains(&flag), "{flag:?} not in {line:?}");
    }
}

#[test]
fn role_commands_that_cannot_be_taken_are_refused_naming_the_flag() {
    for (args, says) in [
        (vec!["--role-cmd", "pilot=true"], "pilot"),
        (vec!["--role-cmd", "plant="], "empty"),
        (vec!["--role-cmd", "plant"], "ROLE=COMMAND"),
        (
            vec!["--role-cmd", "plant=true", "--external", "plant"],
            "also --external",
        ),
        (vec!["--handshake-timeout", "0"], "more than 0"),
        (vec!["--handshake-timeout", "soon"], "number of seconds"),
    ] {
        let mut all = vec!["run", "--duration", "1", "--no-plots"];
        all.extend(&args);
        let o = supervisor(&all);
        let stderr = text(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(says), "{args:?}: {stderr}");
    }
}
