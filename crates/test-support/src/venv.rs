//! The one venv locator of every test in the workspace (crates/*/tests and the root package's
//! tests/*.rs): `$VLA_VENV` when set, else `.venv` at the workspace root, the venv `scripts/setup.sh` creates. The
//! simulator finds the same venv (crates/sim/src/python.rs: `$VLA_VENV`, else a `.venv` above
//! the executable or the working directory, which for a test is its crate directory), and
//! [`command`] hands it to the programs a test starts explicitly.
//!
//! Tests that need it are `#[ignore = "needs scripts/setup.sh (LIBERO venv)"]`: a plain
//! `cargo test` skips them, `scripts/test.sh` runs them (`-- --include-ignored`). They call
//! [`require`] first, so a missing venv fails with the setup instruction, not a Python error.
use std::path::{Path, PathBuf};
use std::process::Command;

/// Where the venv should be: `$VLA_VENV` if set, else `<workspace>/.venv`.
pub fn location() -> PathBuf {
    match std::env::var_os("VLA_VENV") {
        Some(v) => PathBuf::from(v),
        None => workspace_root().join(".venv"),
    }
}

/// The workspace root: two levels above this crate (crates/test-support).
pub fn workspace_root() -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    manifest
        .ancestors()
        .nth(2)
        .unwrap_or_else(|| panic!("{} is not at crates/test-support of a workspace", manifest.display()))
        .to_path_buf()
}

/// The venv, if it has an interpreter.
pub fn find() -> Option<PathBuf> {
    let v = location();
    v.join("bin/python").exists().then_some(v)
}

/// The venv; panics with the setup instruction when it is missing.
pub fn require() -> PathBuf {
    find().unwrap_or_else(|| {
        panic!(
            "no Python venv at {} (bin/python missing): run scripts/setup.sh to create the project's venv (LIBERO, h5py, numpy), or set VLA_VENV to one",
            location().display()
        )
    })
}

/// The venv's interpreter.
pub fn python() -> PathBuf {
    require().join("bin/python")
}

/// The venv's `lib/python3.*/site-packages` (the newest when there are several).
pub fn site_packages() -> PathBuf {
    let lib = require().join("lib");
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(&lib)
        .unwrap_or_else(|e| panic!("{}: {e}", lib.display()))
        .filter_map(|e| e.ok().map(|e| e.path().join("site-packages")))
        .filter(|p| {
            p.is_dir()
                && p.parent()
                    .and_then(|d| d.file_name())
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("python3"))
        })
        .collect();
    dirs.sort();
    dirs.pop().unwrap_or_else(|| panic!("{} has no python3.*/site-packages: rerun scripts/setup.sh", lib.display()))
}

/// `program` with `VLA_VENV` set to the venv (panics when there is none).
pub fn command(program: impl AsRef<std::ffi::OsStr>) -> Command {
    let mut c = Command::new(program);
    c.env("VLA_VENV", require());
    c
}
