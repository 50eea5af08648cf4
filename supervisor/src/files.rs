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
