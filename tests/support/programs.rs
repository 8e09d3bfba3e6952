//! How the workspace-level tests (tests/*.rs, the root package `e2e`) find the `vla` and `train`
//! programs they run: the real binaries of the `train` crate, freshly built, in the test's own
//! profile and target directory.
//!
//! Why not `CARGO_BIN_EXE_vla`: cargo defines it only for the binaries of the test's own package,
//! and `vla` and `train` belong to the `train` crate (moving them, or declaring them a second
//! time here, would make two packages write `target/release/vla`). Cargo does not build a
//! dependency's binaries for its dependents either, so with `cargo test -p e2e` alone nothing
//! would rebuild `target/release/vla` after a change to the `train` crate, and a test that only
//! looked the file up would run whatever binary an earlier build left there.
//!
//! So [`vla`] and [`train`], on their first call in a test process, ask the cargo that runs the
//! test (`$CARGO`, else the one that compiled it) to build them: `cargo build -p train --bins`
//! from the workspace root, in the profile and target directory of the test executable. After
//! `cargo test --workspace` (which builds them for the `train` crate's own tests) that is a
//! no-op check of about a second; after `-p e2e` alone it is the build the change needs; either
//! way the binary run is never older than the code. No build script is involved. The binaries
//! are then taken from the directory that holds the test executable's `deps/`
//! (`<target>/<profile>/deps/<test>-<hash>` → `<target>/<profile>/vla`), so `CARGO_TARGET_DIR`,
//! `--target-dir`, `--profile` and `--target <triple>` layouts all work. (Cargo releases its build
//! lock before it runs the tests, so the nested build does not wait on the outer one.)
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// The `vla` program.
pub fn vla() -> PathBuf {
    program("vla")
}

/// The `train` program (`train ARGS` is `vla train ARGS`).
pub fn train() -> PathBuf {
    program("train")
}

fn program(name: &str) -> PathBuf {
    let p = built().join(name);
    assert!(
        p.is_file(),
        "{} is missing after `cargo build -p train --bins`: build it with `cargo build --release -p train --bins`",
        p.display()
    );
    p
}

/// `<target>/<profile>`, after the `train` crate's binaries were built there (once per process).
fn built() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let exe = std::env::current_exe().expect("locating the test executable");
        let deps = exe.parent().expect("the test executable's directory");
        let profile_dir = deps.parent().expect("the profile directory above deps/").to_path_buf();
        let mut cmd = Command::new(std::env::var_os("CARGO").unwrap_or_else(|| env!("CARGO").into()));
        // This file belongs to the root package, so its manifest is the workspace's.
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        cmd.current_dir(root).args(["build", "--quiet", "--bins", "-p", "train", "--manifest-path"]);
        cmd.arg(root.join("Cargo.toml"));
        match profile_dir.file_name().and_then(|n| n.to_str()) {
            Some("debug") => {}
            Some("release") => {
                cmd.arg("--release");
            }
            Some(other) => {
                cmd.args(["--profile", other]);
            }
            None => panic!("no profile directory above {}", exe.display()),
        }
        // `<target>/<profile>` on the host, `<target>/<triple>/<profile>` with `--target`; cargo
        // tags the target directory itself with CACHEDIR.TAG.
        let above = profile_dir.parent().expect("the target directory");
        if above.join("CACHEDIR.TAG").exists() {
            cmd.arg("--target-dir").arg(above);
        } else {
            let triple = above.file_name().expect("a target triple directory");
            cmd.arg("--target").arg(triple).arg("--target-dir").arg(above.parent().expect("the target directory"));
        }
        let out = cmd.output().unwrap_or_else(|e| panic!("running {cmd:?}: {e}"));
        assert!(out.status.success(), "{cmd:?} failed ({}):\n{}", out.status, String::from_utf8_lossy(&out.stderr));
        profile_dir
    })
}
