//! How `vla eval` executes predicted action chunks: the sim-free `policy` crate's executor
//! (horizon H, ACT temporal ensembling, sticky gripper), shared with `vla serve` and the Python
//! package, re-exported under its old path.
pub use policy::chunking::*;
