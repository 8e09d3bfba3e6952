//! LeRobot datasets (format v3.0), read and written in Rust: `meta/info.json` ([`info`]), the
//! episode and task tables and the data parquet files ([`table`], arrow-rs), frames as PNG /
//! JPEG inside parquet ([`frames`]) or as MP4 video ([`mp4`] demuxing, [`track`] sample lookup;
//! AV1 decoded by [`av1`] through libdav1d, H.264 by [`h264`] through OpenH264, both converted
//! to RGB by [`yuv`]), the mapping of LeRobot features to our cameras, proprio and actions
//! ([`mapping`], with the orientation convention), random access for the loader ([`dataset`], frames through a [`cache`]),
//! a writer of our demos ([`writer`], images inside parquet, with `meta/stats.json`), and the
//! way back to LIBERO HDF5 without simulator state ([`to_hdf5`]).
//!
//! What a LeRobot dataset lacks for this project: the simulator states, each demo's init state
//! and scene MJCF. Training (FULL / LT / counts / streams) needs none of them; APA grafting
//! (paper §IV) does, so `vla augment` refuses a LeRobot source.
//!
//! Everything that reads or writes parquet, PNG / JPEG or video is behind the `lerobot` cargo
//! feature; detection ([`is_lerobot`]), `meta/info.json` and the mapping table are always
//! built, so a build without the feature recognises a LeRobot root and says what it lacks
//! ([`unsupported_build`]) instead of failing on it as HDF5.

#[cfg(feature = "lerobot")]
mod access;
#[cfg(feature = "lerobot")]
pub mod av1;
#[cfg(feature = "lerobot")]
pub mod cache;
#[cfg(feature = "lerobot")]
pub mod convert;
#[cfg(feature = "lerobot")]
pub mod dataset;
pub mod error;
#[cfg(feature = "lerobot")]
pub mod frames;
#[cfg(feature = "lerobot")]
pub mod h264;
pub mod info;
pub mod mapping;
#[cfg(feature = "lerobot")]
pub mod mp4;
#[cfg(feature = "lerobot")]
pub mod stats;
#[cfg(feature = "lerobot")]
pub mod table;
#[cfg(feature = "lerobot")]
pub mod to_hdf5;
#[cfg(feature = "lerobot")]
pub mod track;
#[cfg(feature = "lerobot")]
pub mod writer;
#[cfg(feature = "lerobot")]
pub mod yuv;

#[cfg(feature = "lerobot")]
pub use dataset::{Camera, Dataset, Episode};
pub use error::{LeRobotError, Result};
pub use info::{is_lerobot, Info, CODEBASE_VERSION};
pub use mapping::Mapping;

/// Whether this build reads LeRobot datasets (the `lerobot` cargo feature of `data`).
pub const SUPPORTED: bool = cfg!(feature = "lerobot");

/// The message for a LeRobot dataset at `root` met by a build without the `lerobot` feature.
pub fn unsupported_build(root: &std::path::Path) -> String {
    format!(
        "{} is a LeRobot dataset (it has meta/info.json), but this build has no LeRobot support: \
         the `data` crate was compiled without its `lerobot` cargo feature (the `vla` / `train` \
         programs have it; rebuild with `--features data/lerobot`)",
        root.display()
    )
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_unsupported_build_message_names_the_root_and_the_feature() {
        let m = super::unsupported_build(std::path::Path::new("/d/libero"));
        assert!(m.contains("/d/libero") && m.contains("LeRobot") && m.contains("`lerobot` cargo feature"), "{m}");
    }
}
