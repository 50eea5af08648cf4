//! `run.mcap` read back as a user's tools read it: the `mcap` crate's reader, and the
//! reference Python reader (PyPI `mcap`) in a virtual environment this test makes under
//! the target directory. Its counts per topic must be the run's own.

mod common;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use common::{python_venv, summary, supervisor, text, Scratch};

/// Messages per topic and the schema name of each topic, by the crate's reader.
fn read_with_crate(path: &Path) -> (BTreeMap<String, u64>, BTreeMap<String, String>) {
    let bytes = std::fs::read(path).expect("run.mcap");
    let mut counts = BTreeMap::new();
    let mut schemas = BTreeMap::new();
    for message in mcap::MessageStream::new(&bytes).expect("an MCAP file") {
        let m = message.expect("a readable message");
        *counts.entry(m.channel.topic.clone()).or_insert(0) += 1;
        let schema = m.channel.schema.as_ref().map(|s| s.name.clone());
        schemas.insert(m.channel.topic.clone(), schema.unwrap_or_default());
    }
    (counts, schemas)
}

/// Messages per topic by the Python reader.
fn read_with_python(path: &Path) -> BTreeMap<String, u64> {
    let script = "import json, sys\n\
        from collections import Counter\n\
        from mcap.reader import make_reader\n\
        with open(sys.argv[1], 'rb') as f:\n\
        \x20   counts = Counter(channel.topic for _, channel, _ in make_reader(f).iter_messages())\n\
        print(json.dumps(counts))\n";
    let out = Command::new(python_venv("venv-mcap", &["mcap==1.*"]))
        .args(["-c", script])
        .arg(path)
        .output()
        .expect("python runs");
    assert!(out.status.success(), "{}", text(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("counts as JSON")
}

/// Checks a run's log against its summary: every cycle on each per-cycle topic, the
/// reference path once, one log message per deadline miss and one for the end.
fn check_run_log(dir: &Path) {
    let s = summary(dir);
    let cycles = s["cycles"].as_u64().expect("cycles");
    let misses = s["loop"]["deadlines"]["misses"]
        .as_array()
        .map_or(0, |m| m.len() as u64);
    let path = dir.join("run.mcap");
    let (counts, schemas) = read_with_crate(&path);
    let mut expected = BTreeMap::new();
    for topic in [
        "/quadloop/cycle",
        "/vehicle/pose",
        "/estimate/pose",
        "/reference/pose",
        "/tf",
    ] {
        expected.insert(topic.to_owned(), cycles);
    }
    expected.insert("/reference/path".to_owned(), 1);
    expected.insert("/quadloop/log".to_owned(), misses + 1);
    assert_eq!(counts, expected, "{}", dir.display());
    assert_eq!(schemas["/vehicle/pose"], "foxglove.PoseInFrame");
    assert_eq!(schemas["/tf"], "foxglove.FrameTransform");
    assert_eq!(schemas["/reference/path"], "foxglove.PosesInFrame");
    assert_eq!(schemas["/quadloop/log"], "foxglove.Log");
    assert_eq!(read_with_python(&path), counts, "the Python reader");
}

#[test]
fn a_simulated_run_writes_an_mcap_log_that_both_readers_count_alike() {
    let scratch = Scratch::new("mcap-sim");
    let out = scratch.path("sim");
    let o = supervisor(&[
        "sim",
        "--duration",
        "2",
        "--no-plots",
        "--out",
        out.to_str().expect("utf8"),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    check_run_log(&out);
}

#[test]
fn a_realtime_run_logs_every_cycle_and_every_deadline_miss() {
    let _serial = common::serial();
    let scratch = Scratch::new("mcap-run");
    let out = scratch.path("run");
    let o = supervisor(&[
        "run",
        "--duration",
        "2",
        "--no-plots",
        "--out",
        out.to_str().expect("utf8"),
    ]);
    // A failsafe (exit 4) on a host that stalls the loop is logged like a completion.
    assert!(
        matches!(o.status.code(), Some(0 | 4)),
        "{:?}: {}",
        o.status.code(),
        text(&o.stderr)
    );
    check_run_log(&out);
    common::assert_no_resources_left(&summary(&out));
}
