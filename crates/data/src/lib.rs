//! data crate.
