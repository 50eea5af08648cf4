//! What the figure tests share (and the run outputs' tests): a temporary folder, and
//! the check of written files.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

/// A temp folder with a unique name, removed when dropped.
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(tag: &str) -> Self {
        static COUNTER: AtomicUsize = AtomicUsize::new(0);
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0);
        let dir = std::env::temp_dir().join(format!(
            "quadloop-plots-{tag}-{}-{nanos}-{}",
            std::process::id(),
            COUNTER.fetch_add(1, Ordering::Relaxed)
        ));
        Self(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// `written` are the files `names` in `dir`: non-empty PNGs and SVGs containing `title`.
#[cfg(test)]
pub(crate) fn check_files(dir: &std::path::Path, written: &[PathBuf], names: &[&str], title: &str) {
    let expected: Vec<PathBuf> = names.iter().map(|n| dir.join(n)).collect();
    assert_eq!(written, expected.as_slice());
    for path in written {
        let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(!bytes.is_empty(), "{} is empty", path.display());
        if path.extension().is_some_and(|e| e == "png") {
            assert_eq!(
                &bytes[..8.min(bytes.len())],
                b"\x89PNG\r\n\x1a\n",
                "{} is not a PNG",
                path.display()
            );
        } else {
            let text = String::from_utf8_lossy(&bytes);
            assert!(text.contains("<svg"), "{} is not an SVG", path.display());
            assert!(text.contains(title), "{} lacks the title", path.display());
        }
    }
}
