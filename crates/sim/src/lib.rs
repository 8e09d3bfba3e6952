//! sim crate.
