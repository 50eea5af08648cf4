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

/// A path stamped with the current time, `make(stamp, "")`, or where that exists the
/// first of `make(stamp, "-2")`, `make(stamp, "-3")`, ... that does not.
pub fn unused_stamped_path(make: impl Fn(&str, &str) -> PathBuf) -> PathBuf {
    let stamp = humantime::format_rfc3339_seconds(std::time::SystemTime::now())
        .to_string()
        .replace(':', "-");
    let mut path = make(&stamp, "");
    let mut n = 1;
    while path.exists() {
        n += 1;
        path = make(&stamp, &format!("-{n}"));
    }
    path
}
