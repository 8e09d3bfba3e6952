//! Parallel environments through worker processes (`vla sim-worker`), one interpreter each.
//!
//! Frames on stdin/stdout: `[u32 LE length][JSON]` then `[u32 LE length][raw bytes]`, the raw part
//! carrying images so they do not go through JSON. Anything Python or MuJoCo prints goes to the
//! worker's stderr (fd 1 is moved aside before the interpreter starts). The parent keeps the tail
//! of each worker's stderr so a crash is reported with it, and a request that gets no answer within
//! the timeout (or before a job's deadline, [`RemoteEnv::set_deadline`]) kills the worker instead
//! of hanging; a killed worker says so ([`RemoteEnv::is_dead`]) so a pool can replace it.
//!
//! `protocol` holds the messages and their framing, `serve` the worker's side (`vla sim-worker`),
//! `remote` the parent's handle on one worker ([`RemoteEnv`]).
mod protocol;
mod remote;
mod serve;

pub use remote::RemoteEnv;
pub use serve::serve_stdio;
