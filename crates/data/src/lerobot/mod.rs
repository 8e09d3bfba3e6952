//! LeRobot datasets (format v3.0), read and written in Rust: `meta/info.json` ([`info`]), the
//! episode and task tables and the data parquet files ([`table`], arrow-rs), frames as PNG /
//! JPEG inside parquet ([`frames`]) or as AV1 MP4 video ([`mp4`] demuxing, [`av1`] decoding
//! through libdav1d), the mapping of LeRobot features to our cameras, proprio and actions
//! ([`mapping`], with the orientation convention), random access for the loader ([`dataset`]),
//! and a writer of our demos ([`writer`], images inside parquet, with `meta/stats.json`).
//!
//! What a LeRobot dataset lacks for this project: the simulator states, each demo's init state
//! and scene MJCF. Training (FULL / LT / counts / streams) needs none of them; APA grafting
//! (paper §IV) does, so `vla augment` refuses a LeRobot source.

pub mod av1;
pub mod convert;
pub mod dataset;
pub mod error;
pub mod frames;
pub mod info;
pub mod mapping;
pub mod mp4;
pub mod stats;
pub mod table;
pub mod writer;

pub use dataset::{Camera, Dataset, Episode};
pub use error::{LeRobotError, Result};
pub use info::{is_lerobot, Info, CODEBASE_VERSION};
pub use mapping::Mapping;
