//! The LIBERO / robomimic HDF5 demonstration format: in-memory types, an atomic writer, a
//! resumable one-demo-per-part writer with merge, a random-access reader and a validator.
//!
//! Files follow LIBERO's `scripts/create_dataset.py` layout exactly (see `layout`), so official
//! LIBERO files read here and our files read in LIBERO / robomimic tooling (h5py). All frames in
//! memory are upright; the file's `macros_image_convention` says how they are stored.
//!
//! - `DatasetWriter` — one per-task file, written to `<path>.tmp` and renamed on `finish()`.
//! - `PartDir`, `merge_parts` — resumable datagen output (one part file per demo).
//! - `DatasetReader` — header, numeric demo order, single-frame reads (outside libhdf5 where the
//!   storage layout allows, `direct.rs`).
//! - `validate` → `Report` — what `vla inspect` prints.

pub mod absent;
mod attrs;
mod direct;
pub mod error;
mod h5io;
pub mod image;
pub mod layout;
pub mod parts;
pub mod reader;
mod schema;
pub mod validate;
pub mod writer;

pub use error::{FormatError, Result};
pub use layout::{names, AttrValue, DatasetHeader, Demo, Image, ImageConvention};
pub use parts::{merge_parts, MergeSummary, PartDir};
pub use reader::{DatasetReader, Proprio};
pub use validate::{validate, Report};
pub use writer::{tmp_path, DatasetWriter};
