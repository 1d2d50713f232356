//! The project's Python venv, `.venv` at the workspace root (`scripts/test.sh` installs
//! `tests/python/requirements.txt` into it). Free of this crate's other modules:
//! `autopilot/tests/log_roundtrip.rs` includes this file as well (`#[path]`), the autopilot
//! crate's tests cannot depend on this crate.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The venv's Python interpreter (which may not be there).
pub fn python_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .join(".venv/bin/python")
}

/// The venv's Python with the `mcap` package, or `None` (the caller then skips its Python
/// checks, and this says so).
pub fn python_with_mcap() -> Option<PathBuf> {
    let py = python_path();
    let ok = py.exists()
        && Command::new(&py)
            .args(["-c", "import mcap"])
            .status()
            .is_ok_and(|s| s.success());
    if !ok {
        println!(
            "SKIPPED the Python checks: {} with the `mcap` package not found (scripts/test.sh installs it)",
            py.display()
        );
    }
    ok.then_some(py)
}
