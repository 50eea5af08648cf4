//! docs/frames.md is the byte-level contract a process in another language is written
//! from: this test reads every frame's table out of it (field names, offsets, sizes and
//! types, the frame sizes in the headings, the iceoryx2 type names, the tap batch
//! sizes, the layout version and the magic, the layout fingerprints and the canonical
//! text) and compares them with the Rust types of `frames/src/lib.rs`. A wrong,
//! missing or extra row fails it. The Rust side's field lists are the ones the
//! fingerprints are computed from (`frames::layout`, derived from the structs), so
//! the doc, the fingerprint and the types have one source.

use core::mem::size_of;
use std::collections::BTreeMap;

use frames::layout::{all_layouts, split_type_name, FieldType};
use frames::{
    CommandFrame, ControlFrame, EstimateFrame, FrameHeader, FrameLayout, Layout, MeasurementFrame,
    TapBatch, Tappable, TruthFrame, LAYOUT_VERSION, MAGIC, TAP_BATCH_CAPACITY,
};
use iceoryx2::prelude::ZeroCopySend;

/// One field of a frame as the Rust type lays it out.
#[derive(Debug, Clone, PartialEq)]
struct Field {
    name: String,
    offset: usize,
    size: usize,
    /// In the doc's notation: `u32`, `f64[3]`, `f64[3][4]`, `FrameHeader`, `frame[128]`.
    ty: String,
}

/// A frame as the Rust side has it.
struct Frame {
    /// The name of its section in the doc (`MeasurementFrame`, `TapBatch`).
    section: &'static str,
    size: usize,
    /// The iceoryx2 type name (none for the header, which is never sent alone).
    type_name: Option<&'static str>,
    fields: Vec<Field>,
}

/// The fields of `T` in offset order, from its layout (the fingerprint's own table).
fn fields_of<T: Layout>() -> Vec<Field> {
    T::struct_layout()
        .fields
        .into_iter()
        .map(|f| Field {
            name: f.name,
            offset: f.offset,
            size: f.size,
            ty: f.ty,
        })
        .collect()
}

/// The iceoryx2 type name of `T`, as iceoryx2 reads it.
fn iceoryx_type_name<T: ZeroCopySend>() -> &'static str {
    // SAFETY: `type_name` only returns a static string; the `unsafe` of the trait is
    // about the promise of a layout, which this test checks rather than relies on.
    unsafe { <T as ZeroCopySend>::type_name() }
}

fn tap_batch_fields<F: Tappable>() -> Vec<Field> {
    let mut fields = fields_of::<TapBatch<F>>();
    // The doc writes the frames of every batch as one row, `frame[128]`.
    let frame = F::base_name();
    if let Some(f) = fields.iter_mut().find(|f| f.name == "frames") {
        f.ty = f.ty.replacen(&frame, "frame", 1);
    }
    fields
}

fn rust_frames() -> Vec<Frame> {
    vec![
        Frame {
            section: "FrameHeader",
            size: size_of::<FrameHeader>(),
            type_name: None,
            fields: fields_of::<FrameHeader>(),
        },
        Frame {
            section: "MeasurementFrame",
            size: size_of::<MeasurementFrame>(),
            type_name: Some(iceoryx_type_name::<MeasurementFrame>()),
            fields: fields_of::<MeasurementFrame>(),
        },
        Frame {
            section: "EstimateFrame",
            size: size_of::<EstimateFrame>(),
            type_name: Some(iceoryx_type_name::<EstimateFrame>()),
            fields: fields_of::<EstimateFrame>(),
        },
        Frame {
            section: "CommandFrame",
            size: size_of::<CommandFrame>(),
            type_name: Some(iceoryx_type_name::<CommandFrame>()),
            fields: fields_of::<CommandFrame>(),
        },
        Frame {
            section: "TruthFrame",
            size: size_of::<TruthFrame>(),
            type_name: Some(iceoryx_type_name::<TruthFrame>()),
            fields: fields_of::<TruthFrame>(),
        },
        Frame {
            section: "ControlFrame",
            size: size_of::<ControlFrame>(),
            type_name: Some(iceoryx_type_name::<ControlFrame>()),
            fields: fields_of::<ControlFrame>(),
        },
    ]
}

/// The four tap batches: (the frame's short name, the batch's size, its iceoryx2 type
/// name, its fields with the frames' row in the doc's notation).
fn rust_tap_batches() -> Vec<(&'static str, usize, &'static str, Vec<Field>)> {
    fn batch<F: Tappable>(short: &'static str) -> (&'static str, usize, &'static str, Vec<Field>) {
        (
            short,
            size_of::<TapBatch<F>>(),
            iceoryx_type_name::<TapBatch<F>>(),
            tap_batch_fields::<F>(),
        )
    }
    vec![
        batch::<MeasurementFrame>("measurement"),
        batch::<EstimateFrame>("estimate"),
        batch::<CommandFrame>("command"),
        batch::<TruthFrame>("truth"),
    ]
}

/// A row of a frame's table in the doc.
#[derive(Debug, Clone)]
struct Row {
    offset: usize,
    /// The size column as written: a number, or `128 x frame size`.
    size: String,
    ty: String,
    name: String,
}

/// A `## ` section of the doc that has a frame table.
#[derive(Debug, Default)]
struct Section {
    heading: String,
    rows: Vec<Row>,
    /// The section's other lines (the tap batches' `Sizes:` line).
    text: Vec<String>,
}

fn number(text: &str) -> Option<usize> {
    let digits: String = text.chars().filter(|c| *c != ',').collect();
    digits.trim().parse().ok()
}

fn unquote(text: &str) -> String {
    text.trim().trim_matches('`').to_owned()
}

/// Every `## ` section of the doc, by its first word (`MeasurementFrame`, `TapBatch`),
/// with the rows of its table whose columns are offset, size, type, field, meaning.
fn sections(doc: &str) -> BTreeMap<String, Section> {
    let mut out = BTreeMap::new();
    let mut current: Option<(String, Section)> = None;
    let mut in_frame_table = false;
    for line in doc.lines() {
        if let Some(heading) = line.strip_prefix("## ") {
            if let Some((name, s)) = current.take() {
                out.insert(name, s);
            }
            let name = heading.split_whitespace().next().unwrap_or("").to_owned();
            current = Some((
                name,
                Section {
                    heading: heading.to_owned(),
                    ..Section::default()
                },
            ));
            in_frame_table = false;
            continue;
        }
        let Some((_, section)) = current.as_mut() else {
            continue;
        };
        let cells: Vec<&str> = match line.trim().strip_prefix('|') {
            Some(rest) => rest
                .trim_end_matches('|')
                .split('|')
                .map(str::trim)
                .collect(),
            None => {
                in_frame_table = false;
                section.text.push(line.to_owned());
                continue;
            }
        };
        if cells.first() == Some(&"offset") {
            in_frame_table = cells.get(1..4) == Some(&["size", "type", "field"][..]);
            continue;
        }
        if !in_frame_table || cells.iter().all(|c| c.chars().all(|ch| ch == '-')) {
            continue;
        }
        section.rows.push(Row {
            offset: number(cells[0]).unwrap_or(usize::MAX),
            size: cells.get(1).copied().unwrap_or("").to_owned(),
            ty: cells.get(2).copied().unwrap_or("").to_owned(),
            name: cells.get(3).map_or(String::new(), |c| unquote(c)),
        });
    }
    if let Some((name, s)) = current {
        out.insert(name, s);
    }
    out
}

/// The size in a heading: `MeasurementFrame (152 bytes) — ...` gives 152.
fn heading_size(heading: &str) -> Option<usize> {
    let inside = heading.split_once('(')?.1;
    number(inside.split_once(" bytes")?.0)
}

/// The iceoryx2 type names a heading quotes without their fingerprints (written
/// `/...`), `...<X>/v3/...` read as the previous name's prefix followed by `<X>/v3`.
fn heading_type_names(heading: &str) -> Vec<String> {
    let mut names: Vec<String> = Vec::new();
    for (i, quoted) in heading.split('`').enumerate() {
        if i % 2 == 0 {
            continue;
        }
        let quoted = quoted.strip_suffix("/...").unwrap_or(quoted);
        if let Some(rest) = quoted.strip_prefix("...") {
            let prefix = names
                .last()
                .and_then(|n| n.split_once('<'))
                .map_or("", |(p, _)| p)
                .to_owned();
            names.push(format!("{prefix}{rest}"));
        } else if quoted.starts_with("quadloop::") {
            names.push(quoted.to_owned());
        }
    }
    names
}

/// Compares the rows of one table with the fields of the type; `frame_size` reads a
/// size written as `N x frame size`.
fn compare_rows(
    what: &str,
    rows: &[Row],
    fields: &[Field],
    frame_size: Option<usize>,
    errors: &mut Vec<String>,
) {
    let doc_names: Vec<&str> = rows.iter().map(|r| r.name.as_str()).collect();
    let rust_names: Vec<&str> = fields.iter().map(|f| f.name.as_str()).collect();
    if doc_names != rust_names {
        errors.push(format!(
            "{what}: the doc's fields are {doc_names:?}, the type's {rust_names:?}"
        ));
    }
    for row in rows {
        let Some(field) = fields.iter().find(|f| f.name == row.name) else {
            continue;
        };
        let size = match (row.size.split_once(" x frame size"), frame_size) {
            (Some((n, _)), Some(frame)) => number(n).map(|n| n * frame),
            _ => number(&row.size),
        };
        if row.offset != field.offset {
            errors.push(format!(
                "{what}.{}: the doc says offset {}, the type has {}",
                row.name, row.offset, field.offset
            ));
        }
        if size != Some(field.size) {
            errors.push(format!(
                "{what}.{}: the doc says size {}, the type has {}",
                row.name, row.size, field.size
            ));
        }
        if row.ty != field.ty {
            errors.push(format!(
                "{what}.{}: the doc says type {}, the type has {}",
                row.name, row.ty, field.ty
            ));
        }
    }
}

/// The `Layout fingerprints` section: its table (`| frame | `type name` |
/// `fingerprint` |` rows) and the measurement's canonical text in its `text` block.
fn fingerprint_disagreements(doc: &str, errors: &mut Vec<String>) {
    let Some(section) = doc.split("\n## Layout fingerprints\n").nth(1) else {
        errors.push("no section `## Layout fingerprints`".to_owned());
        return;
    };
    let section = section.split("\n## ").next().unwrap_or(section);
    let rows: Vec<(String, String)> = section
        .lines()
        .filter_map(|l| {
            let cells: Vec<&str> = l
                .trim()
                .trim_matches('|')
                .split('|')
                .map(str::trim)
                .collect();
            let name = unquote(cells.get(1)?);
            name.starts_with("quadloop::")
                .then(|| (name, cells.get(2).map_or(String::new(), |c| unquote(c))))
        })
        .collect();
    let expected = all_layouts();
    let doc_names: Vec<&str> = rows.iter().map(|r| r.0.as_str()).collect();
    let rust_names: Vec<&str> = expected.iter().map(|e| e.1).collect();
    if doc_names != rust_names {
        errors.push(format!(
            "Layout fingerprints: the doc's type names are {doc_names:?}, iceoryx2 is given {rust_names:?}"
        ));
    }
    for (layout, name) in &expected {
        let fingerprint = format!("{:016x}", layout.fingerprint());
        if let Some((_, doc)) = rows.iter().find(|r| r.0 == *name) {
            if *doc != fingerprint {
                errors.push(format!(
                    "Layout fingerprints: {name}: the doc says fingerprint {doc}, the layout's is {fingerprint}"
                ));
            }
        }
    }
    let text = section
        .split("```text\n")
        .nth(1)
        .and_then(|t| t.split("```").next())
        .unwrap_or("");
    let measurement = FrameLayout::of::<MeasurementFrame>().text();
    if text != measurement {
        errors.push(format!(
            "Layout fingerprints: the measurement's canonical text in the doc is\n{text}but the layout's is\n{measurement}"
        ));
    }
}

/// Everything in `doc` that disagrees with the Rust types, one line each.
fn disagreements(doc: &str) -> Vec<String> {
    let mut errors = Vec::new();
    let sections = sections(doc);
    fingerprint_disagreements(doc, &mut errors);

    let version = format!("Layout version: **{LAYOUT_VERSION}**");
    if !doc.contains(&version) {
        errors.push(format!("the doc does not say `{version}`"));
    }
    let magic = format!("`0x{MAGIC:08X}`");
    if !sections
        .get("FrameHeader")
        .is_some_and(|s| s.rows.iter().any(|r| r.name == "magic"))
        || !doc.contains(&magic)
    {
        errors.push(format!("the doc does not give the magic as {magic}"));
    }

    for frame in rust_frames() {
        let Some(section) = sections.get(frame.section) else {
            errors.push(format!("no section `## {} (...)`", frame.section));
            continue;
        };
        if heading_size(&section.heading) != Some(frame.size) {
            errors.push(format!(
                "{}: the heading `{}` does not give its size, {} bytes",
                frame.section, section.heading, frame.size
            ));
        }
        let names = heading_type_names(&section.heading);
        let expected: Vec<String> = frame
            .type_name
            .iter()
            .map(|n| split_type_name(n).0.to_owned())
            .collect();
        if names != expected {
            errors.push(format!(
                "{}: the heading names the type {names:?}, iceoryx2 is given {expected:?}",
                frame.section
            ));
        }
        compare_rows(
            frame.section,
            &section.rows,
            &frame.fields,
            None,
            &mut errors,
        );
        check_contiguous(frame.section, &frame.fields, frame.size, &mut errors);
    }

    let Some(taps) = sections.get("TapBatch") else {
        errors.push("no section `## TapBatch ...`".to_owned());
        return errors;
    };
    let names = heading_type_names(&taps.heading);
    let batches = rust_tap_batches();
    let expected: Vec<String> = batches
        .iter()
        .map(|b| split_type_name(b.2).0.to_owned())
        .collect();
    if names != expected {
        errors.push(format!(
            "TapBatch: the heading names the types {names:?}, iceoryx2 is given {expected:?}"
        ));
    }
    let sizes = tap_sizes(&taps.text);
    for (short, size, _, fields) in &batches {
        let what = format!("TapBatch<{short}>");
        let frame_size = fields
            .iter()
            .find(|f| f.name == "frames")
            .map(|f| f.size / TAP_BATCH_CAPACITY);
        compare_rows(&what, &taps.rows, fields, frame_size, &mut errors);
        check_contiguous(&what, fields, *size, &mut errors);
        if sizes.get(*short) != Some(size) {
            errors.push(format!(
                "{what}: the `Sizes:` line gives {:?} bytes, the type has {size}",
                sizes.get(*short)
            ));
        }
    }
    errors
}

/// The doc's tables list every byte: each field starts where the one before ends,
/// and the last ends at the frame's size. Checked on the Rust side, so that a field
/// the doc leaves out cannot hide in padding.
fn check_contiguous(what: &str, fields: &[Field], size: usize, errors: &mut Vec<String>) {
    let mut end = 0;
    for f in fields {
        if f.offset != end {
            errors.push(format!(
                "{what}.{}: starts at {} after a field that ends at {end} (padding the doc does not show)",
                f.name, f.offset
            ));
        }
        end = f.offset + f.size;
    }
    if end != size {
        errors.push(format!(
            "{what}: the fields end at {end}, the frame is {size} bytes"
        ));
    }
}

/// The tap batches' `Sizes: 19,504 bytes (measurement, estimate, command), 20,528
/// (truth).` line, as the size of each frame's batch.
fn tap_sizes(text: &[String]) -> BTreeMap<String, usize> {
    let mut sizes = BTreeMap::new();
    let Some(line) = text.iter().find_map(|l| l.trim().strip_prefix("Sizes:")) else {
        return sizes;
    };
    for part in line.split(')') {
        let Some((number_part, names)) = part.split_once('(') else {
            continue;
        };
        let digits: String = number_part
            .chars()
            .filter(|c| c.is_ascii_digit() || *c == ',')
            .collect();
        let Some(n) = number(&digits) else {
            continue;
        };
        for name in names.split(',') {
            sizes.insert(name.trim().to_owned(), n);
        }
    }
    sizes
}

fn frames_md() -> String {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/frames.md");
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("cannot read {path}: {e}"))
}

#[test]
fn docs_frames_md_gives_every_frame_as_the_types_lay_it_out() {
    let errors = disagreements(&frames_md());
    assert!(
        errors.is_empty(),
        "docs/frames.md disagrees with frames/src/lib.rs:\n  {}",
        errors.join("\n  ")
    );
}

#[test]
fn a_wrong_row_is_found() {
    let doc = frames_md();
    let row = "| 120 | 8 | u64 | `applied_command_sequence` |";
    assert!(doc.contains(row), "the row this test alters is gone");
    let cases = [
        (
            row,
            "| 124 | 8 | u64 | `applied_command_sequence` |",
            "offset",
        ),
        (
            row,
            "| 120 | 4 | u64 | `applied_command_sequence` |",
            "size",
        ),
        (
            row,
            "| 120 | 8 | u32 | `applied_command_sequence` |",
            "type",
        ),
        (row, "| 120 | 8 | u64 | `applied_sequence` |", "fields"),
        (
            "## CommandFrame (152 bytes)",
            "## CommandFrame (160 bytes)",
            "heading",
        ),
        (
            "`quadloop::TruthFrame/v4/...`",
            "`quadloop::TruthFrame/v2/...`",
            "iceoryx2",
        ),
        (
            "| 40 | 96 | f64[3][4] | `chains` |",
            "| 40 | 96 | f64[4][3] | `chains` |",
            "type",
        ),
        ("20,528 (truth)", "20,520 (truth)", "Sizes:"),
        (
            "| `quadloop::CommandFrame/v4/588f6b9e827375c5` | `588f6b9e827375c5` |",
            "| `quadloop::CommandFrame/v4/588f6b9e827375c5` | `588f6b9e827375c6` |",
            "fingerprint 588f6b9e827375c6",
        ),
        (
            "| `quadloop::TruthFrame/v4/2a0280250fc4ff31` |",
            "| `quadloop::TruthFrame/v4/2a0280250fc4ff30` |",
            "type names",
        ),
        (
            "position:f64[3]@40;attitude:f64[3]@64;",
            "attitude:f64[3]@40;position:f64[3]@64;",
            "canonical text",
        ),
    ];
    for (from, to, says) in cases {
        assert!(doc.contains(from), "`{from}` is gone from the doc");
        let errors = disagreements(&doc.replacen(from, to, 1));
        assert!(
            errors.iter().any(|e| e.contains(says)),
            "`{to}` went unnoticed: {errors:?}"
        );
    }
    // A row left out.
    let errors = disagreements(&doc.replacen(row, "", 1));
    assert!(!errors.is_empty());
}

#[test]
fn rust_types_read_in_the_docs_notation() {
    assert_eq!(u32::type_text(), "u32");
    assert_eq!(<[f64; 3]>::type_text(), "f64[3]");
    assert_eq!(<[[f64; 4]; 3]>::type_text(), "f64[3][4]");
    assert_eq!(FrameHeader::type_text(), "FrameHeader");
    assert_eq!(
        <[MeasurementFrame; 128]>::type_text(),
        "MeasurementFrame[128]"
    );
}
