//! The weights of a checkpoint or an exported policy are checked against their recorded sha256
//! on every load, so a file changed after it was written (overwritten in place, copied half,
//! swapped for another run's) is refused instead of evaluated or fine-tuned as if it were the
//! recorded policy.
//!
//! The record is `weights_sha256` in `provenance.json` (written by `vla export`) and in
//! `state.json` (written with every checkpoint). Checkpoints written before the record existed
//! carry none and load with a warning. [`crate::files::load`] calls [`verify_weights`] before it
//! reads the weights, so `vla eval`, `vla serve` and the Python package refuse the same files the
//! trainer refuses.
use crate::error::{PolicyError, Result};
use sha2::{Digest, Sha256};
use std::path::Path;

/// The weights file of a checkpoint or export directory.
pub const WEIGHTS: &str = "model.safetensors";
/// The files that may record the weights' sha256, in the order they are checked.
pub const RECORDS: [&str; 2] = ["provenance.json", "state.json"];

/// Lower-case hex sha256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// Hex sha256 of a file.
pub fn sha256_file(p: &Path) -> Result<String> {
    let bytes = std::fs::read(p).map_err(|source| PolicyError::Io { path: p.into(), source })?;
    Ok(sha256_hex(&bytes))
}

/// Checks `dir/model.safetensors` against every `weights_sha256` that `dir`'s records hold and
/// returns its sha256. A mismatch is refused naming the file, the record and both values; a
/// directory with no record loads with a warning (written before the record existed).
pub fn verify_weights(dir: &Path) -> Result<String> {
    let weights = dir.join(WEIGHTS);
    let actual = sha256_file(&weights)?;
    let mut checked = false;
    for name in RECORDS {
        let p = dir.join(name);
        let Ok(text) = std::fs::read_to_string(&p) else { continue };
        let v: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| PolicyError::Parse { path: p.clone(), message: e.to_string() })?;
        let Some(rec) = v.get("weights_sha256") else { continue };
        let Some(expected) = rec.as_str() else {
            return Err(PolicyError::Parse { path: p, message: format!("weights_sha256 is {rec}, not a hex string") });
        };
        if !expected.eq_ignore_ascii_case(&actual) {
            return Err(PolicyError::WeightsMismatch { weights, record: p, actual, expected: expected.to_string() });
        }
        checked = true;
    }
    if !checked {
        tracing::warn!(
            "{}: no recorded weights_sha256 (in {} or {}) to check it against; written before checkpoints recorded one",
            weights.display(),
            RECORDS[0],
            RECORDS[1]
        );
    }
    Ok(actual)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_changed_file_is_refused_naming_both_hashes() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join(WEIGHTS), b"weights").unwrap();
        let good = sha256_hex(b"weights");
        std::fs::write(d.path().join("state.json"), format!("{{\"step\":4,\"weights_sha256\":\"{good}\"}}")).unwrap();
        assert_eq!(verify_weights(d.path()).unwrap(), good);
        // Same size, other bytes: what an in-place overwrite leaves.
        std::fs::write(d.path().join(WEIGHTS), b"weighTs").unwrap();
        let e = verify_weights(d.path()).unwrap_err().to_string();
        assert!(e.contains(&good) && e.contains(&sha256_hex(b"weighTs")), "{e}");
        assert!(e.contains("state.json") && e.contains(WEIGHTS), "{e}");
    }

    #[test]
    fn every_record_is_checked_and_none_is_a_warning() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join(WEIGHTS), b"w").unwrap();
        assert_eq!(verify_weights(d.path()).unwrap(), sha256_hex(b"w"));
        std::fs::write(d.path().join("state.json"), format!("{{\"weights_sha256\":\"{}\"}}", sha256_hex(b"w")))
            .unwrap();
        std::fs::write(d.path().join("provenance.json"), "{\"weights_sha256\":\"00ff\"}").unwrap();
        let e = verify_weights(d.path()).unwrap_err().to_string();
        assert!(e.contains("provenance.json") && e.contains("00ff"), "{e}");
        let e = verify_weights(&d.path().join("nope")).unwrap_err().to_string();
        assert!(e.contains("nope") && e.contains(WEIGHTS), "{e}");
    }
}
