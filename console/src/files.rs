//! Writing files: the one write error of the runs, the bench, the sweep and the
//! outputs, and fresh time-stamped paths. Below every module that writes, and above
//! none.

use std::path::{Path, PathBuf};

/// A file or folder that could not be written: the one write error of the runs, the
/// bench and the outputs.
#[derive(Debug, thiserror::Error)]
#[error("cannot write {path}: {source}")]
pub struct WriteError {
    pub path: PathBuf,
    pub source: std::io::Error,
}

impl WriteError {
    /// For `map_err`: the error of writing `path`.
    pub fn at(path: &Path) -> impl FnOnce(std::io::Error) -> WriteError + '_ {
        move |source| WriteError {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// The current time as a path's stamp: RFC 3339 to the second, `:` as `-`.
fn path_stamp() -> String {
    humantime::format_rfc3339_seconds(std::time::SystemTime::now())
        .to_string()
        .replace(':', "-")
}

/// A path stamped with the current time, `make(stamp, "")`, or where that exists the
/// first of `make(stamp, "-2")`, `make(stamp, "-3")`, ... that does not.
pub fn unused_stamped_path(make: impl Fn(&str, &str) -> PathBuf) -> PathBuf {
    let stamp = path_stamp();
    let mut path = make(&stamp, "");
    let mut n = 1;
    while path.exists() {
        n += 1;
        path = make(&stamp, &format!("-{n}"));
    }
    path
}

/// Creates the directory `make(stamp, "")` (its parent must exist), or where that
/// exists the first of `make(stamp, "-2")`, ... that this call creates itself
/// (`mkdir`, which fails on one that exists): two processes never get the same one.
/// The error names the path it failed on.
pub fn create_stamped_dir(
    make: impl Fn(&str, &str) -> PathBuf,
) -> Result<PathBuf, (PathBuf, std::io::Error)> {
    let stamp = path_stamp();
    let mut n = 1;
    loop {
        let suffix = if n == 1 {
            String::new()
        } else {
            format!("-{n}")
        };
        let path = make(&stamp, &suffix);
        match std::fs::create_dir(&path) {
            Ok(()) => return Ok(path),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => n += 1,
            Err(e) => return Err((path, e)),
        }
    }
}

/// A file of a run that could not be written, as summary.json lists it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct NotWritten {
    /// Its name in the run's folder (`figures` for the figures).
    pub file: String,
    pub error: String,
}

impl NotWritten {
    /// `result` of writing `path`: its failure, if it failed, with what was written of
    /// it removed (a file cut short would read as a shorter run) and a warning on
    /// stderr.
    pub fn of<E: std::fmt::Display>(path: &Path, result: Result<(), E>) -> Option<Self> {
        let error = result.err()?.to_string();
        Some(Self::removing(path, error))
    }

    /// [`Self::of`] a failed write: the file it names, removed, and a warning.
    pub fn of_write_error(e: &WriteError) -> Self {
        Self::removing(&e.path, e.to_string())
    }

    fn removing(path: &Path, error: String) -> Self {
        let removed = match std::fs::remove_file(path) {
            Ok(()) => "removed",
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => "not there",
            Err(_) => "could not be removed",
        };
        let file = path.file_name().map_or_else(
            || path.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        stderr_line!("warning: {file} not written ({removed}): {error}");
        Self { file, error }
    }
}
