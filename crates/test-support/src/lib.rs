//! What the tests of every crate in the workspace share, as a `publish = false` dev-dependency
//! (so no test reaches into another crate's directory with `#[path]`).
//!
//! - [`venv`]: where the LIBERO venv is, and the programs a test starts with it.

pub mod venv;
