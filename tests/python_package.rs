//! The Python package in `python/`: its ctypes frames have the Rust types' layouts, as
//! their canonical texts and iceoryx2 type names say; a reordered Python frame is told
//! apart, field by field; and its example plant (`python/examples/plant.py`, with the
//! PyPI `iceoryx2` package in a virtual environment under the target directory) flies
//! the paper scenario in real time in the plant's role, tracking as the built-in plant
//! does in the same test.

mod common;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use common::*;
use frames::layout::all_layouts;
use frames::{CommandFrame, FrameLayout};

fn python_dir() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/python"))
}

/// What the Python package says of each frame: its canonical text and type name,
/// keyed by the layout's name (`MeasurementFrame`, `TapBatch<TruthFrame>`), and the
/// text of a command with `tau1` and `tau1_dot` swapped.
fn python_layouts() -> (BTreeMap<String, (String, String)>, String) {
    let script = "import ctypes, json\n\
        from quadloop import frames as f\n\
        class Swapped(ctypes.Structure):\n\
        \x20   LAYOUT_NAME = 'CommandFrame'\n\
        \x20   _fields_ = [(n, t) for n, t in f.CommandFrame._fields_]\n\
        \x20   _fields_[1], _fields_[2] = _fields_[2], _fields_[1]\n\
        print(json.dumps({'frames': {getattr(s, 'LAYOUT_NAME', s.__name__): [f.layout_text(s), f.type_name(s)] for s in f.ALL_FRAMES},\n\
        \x20                 'swapped': f.layout_text(Swapped)}))\n";
    let out = Command::new("python3")
        .args(["-c", script])
        .env("PYTHONPATH", python_dir())
        .output()
        .expect("python3 runs");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let frames = v["frames"]
        .as_object()
        .expect("frames")
        .iter()
        .map(|(k, pair)| {
            let s = |i: usize| pair[i].as_str().expect("text").to_owned();
            (k.clone(), (s(0), s(1)))
        })
        .collect();
    (frames, v["swapped"].as_str().expect("text").to_owned())
}

#[test]
fn the_python_frames_have_the_rust_layouts_and_type_names() {
    let (python, _) = python_layouts();
    // The Rust side of each frame: its layout's name, canonical text and type name.
    let rust = all_layouts().map(|(layout, type_name)| {
        let name = layout.frame().expect("a frame struct").name.clone();
        (name, layout.text(), type_name.to_owned())
    });
    assert_eq!(
        python.len(),
        rust.len(),
        "frames in the package: {:?}",
        python.keys()
    );
    for (name, text, type_name) in rust {
        let (py_text, py_type_name) = python
            .get(&name)
            .unwrap_or_else(|| panic!("the package has no {name}"));
        assert_eq!(py_text, &text, "{name}'s canonical text");
        assert_eq!(py_type_name, &type_name, "{name}'s iceoryx2 type name");
    }
}

#[test]
fn a_python_frame_with_two_fields_swapped_is_told_apart_field_by_field() {
    let (_, swapped) = python_layouts();
    let theirs = FrameLayout::parse(swapped.lines()).expect("the package's text parses");
    let ours = FrameLayout::of::<CommandFrame>();
    assert_ne!(theirs.fingerprint(), ours.fingerprint());
    let differences = ours
        .differences(&theirs, "the run's", "the bridge's")
        .join("; ");
    assert!(
        differences.contains("tau1 at offset 40") && differences.contains("tau1_dot"),
        "{differences}"
    );
}

/// The PyPI iceoryx2 package the Rust side's version speaks with.
const ICEORYX2_PYPI: &str = "iceoryx2==0.10.0";

/// `--role-cmd` for the example plant, in the test's virtual environment.
fn python_plant_role_cmd() -> String {
    let python = python_venv("venv-iceoryx2", &[ICEORYX2_PYPI]);
    format!(
        "plant=env PYTHONPATH={} {} {}",
        python_dir().display(),
        python.display(),
        python_dir().join("examples/plant.py").display()
    )
}

#[test]
fn the_python_example_plant_flies_the_paper_scenario_in_real_time_as_the_built_in_one_does() {
    let _serial = serial();
    let role_cmd = python_plant_role_cmd();
    let scratch = Scratch::new("python-plant");
    let (code, built_in) = run_paper_without_miss_failsafe(&scratch, "built-in", "2", &[]);
    assert_eq!(code, Some(0), "{built_in}");
    let (code, s) =
        run_paper_without_miss_failsafe(&scratch, "python", "2", &["--role-cmd", &role_cmd]);
    assert_eq!(code, Some(0), "{s}");

    assert_eq!(s["status"], "completed");
    let cycles = s["cycles"].as_u64().expect("cycles");
    let plant = &s["loop"]["processes"]["plant"];
    assert_eq!(
        plant["end"], "completed",
        "the Python plant's report: {plant}"
    );
    assert_eq!(plant["cycles_completed"], s["cycles_planned"]);
    assert_eq!(plant["command_input"]["accepted"].as_u64(), Some(cycles));
    assert_eq!(plant["command_input"]["rejected"].as_u64(), Some(0));
    assert_eq!(num(&s, "/loop/observed/measurement/rejected"), 0.0);
    // The same model and command law: the tracking error of the move's first 2 s is
    // the built-in plant's within a quarter (the two differ in when commands arrive).
    for axis in 0..2 {
        let pointer = format!("/tracking/rms_m/{axis}");
        let ratio = num(&s, &pointer) / num(&built_in, &pointer);
        assert!(
            (0.75..1.25).contains(&ratio),
            "axis {axis}: Python plant / built-in tracking rms = {ratio}"
        );
    }
    assert_no_resources_left(&s);
    // The Python plant leaves no record of when its commands took effect: its replay
    // is not bit for bit, and says why.
    let why = not_bit_for_bit(&replay_of_run(&scratch, "python", "2"));
    assert!(why.contains("command_effects.csv cannot be read"), "{why}");
}

#[test]
fn the_python_plant_killed_or_left_without_its_controller_ends_as_the_built_in_one_does() {
    let _serial = serial();
    let role_cmd = python_plant_role_cmd();
    let scratch = Scratch::new("python-plant-faults");

    // Killed: a child of the supervisor like its own, so its death is a death.
    assert_killed_plant_is_a_death(&scratch, &role_cmd);
    // Its controller killed: the Python plant levels the vehicle and says so.
    assert_plant_levels_without_its_controller(&scratch, &role_cmd);
}
