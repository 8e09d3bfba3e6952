//! Training curves read back from a run directory, for `vla plot` and `vla export`: the per-step series of
//! `metrics.jsonl` (loss, action-token accuracy, learning rate, and the validation lines the
//! trainer writes with `data.val_demos`) and, when a checkpoint selection has been run, success
//! per checkpoint step from `selection.json`.
//!
//! Both parsers are pure functions over text. A last line cut short by a kill (the trainer
//! appends as it goes) is skipped; a bad line anywhere else is an error naming its number.
use serde_json::Value;
use thiserror::Error;

#[derive(Debug, Error, PartialEq)]
pub enum CurvesError {
    #[error("line {line}: {message}")]
    BadLine { line: usize, message: String },
    #[error("selection table: {0}")]
    Selection(String),
}

/// (step, value) points of one series, in file order.
pub type Series = Vec<(u64, f64)>;

/// Every series `vla plot` draws.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Curves {
    pub loss: Series,
    pub val_loss: Series,
    pub accuracy: Series,
    pub val_accuracy: Series,
    pub lr: Series,
    /// Seconds since the invocation started (`elapsed_s`; restarts when a run is resumed).
    pub elapsed: Series,
    /// Training throughput of the logging window (`samples_per_s`).
    pub samples_per_s: Series,
}

impl Curves {
    /// The largest step of any series (0 when empty).
    pub fn last_step(&self) -> u64 {
        [&self.loss, &self.val_loss, &self.accuracy, &self.val_accuracy, &self.lr]
            .iter()
            .flat_map(|s| s.iter().map(|p| p.0))
            .max()
            .unwrap_or(0)
    }
}

/// Parses `metrics.jsonl`: one JSON object per line with a `step`; training lines carry `loss`,
/// `action_token_accuracy` and `lr`, validation lines `val_loss` and
/// `val_action_token_accuracy`. Keys a line lacks are simply not plotted; non-finite values are
/// dropped. Blank lines are ignored.
pub fn parse_metrics(text: &str) -> Result<Curves, CurvesError> {
    let lines: Vec<(usize, &str)> = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()).collect();
    let mut c = Curves::default();
    for (k, &(i, line)) in lines.iter().enumerate() {
        let v: Value = match serde_json::from_str(line) {
            Ok(v) => v,
            Err(_) if k + 1 == lines.len() => break, // cut short by a kill
            Err(e) => return Err(CurvesError::BadLine { line: i + 1, message: e.to_string() }),
        };
        let Some(step) = v.get("step").and_then(Value::as_u64) else {
            return Err(CurvesError::BadLine { line: i + 1, message: "no integer \"step\"".into() });
        };
        for (key, series) in [
            ("loss", &mut c.loss),
            ("val_loss", &mut c.val_loss),
            ("action_token_accuracy", &mut c.accuracy),
            ("val_action_token_accuracy", &mut c.val_accuracy),
            ("lr", &mut c.lr),
            ("elapsed_s", &mut c.elapsed),
            ("samples_per_s", &mut c.samples_per_s),
        ] {
            if let Some(x) = v.get(key).and_then(Value::as_f64).filter(|x| x.is_finite()) {
                series.push((step, x));
            }
        }
    }
    Ok(c)
}

/// Parses a checkpoint selection table into (checkpoint step, success in %) sorted by step.
///
/// Expected shape: `{"checkpoints": [{"step": 4000, "success": 0.45, ...}, ...]}` (or the bare
/// array), with `mean_success` (what `vla select` writes; or `success` / `success_rate`) a
/// fraction in [0, 1]. Entries without a success
/// figure (e.g. not evaluated yet) are skipped.
pub fn parse_selection(text: &str) -> Result<Series, CurvesError> {
    let v: Value = serde_json::from_str(text).map_err(|e| CurvesError::Selection(e.to_string()))?;
    let rows = match &v {
        Value::Array(a) => a,
        Value::Object(o) => o
            .get("checkpoints")
            .and_then(Value::as_array)
            .ok_or_else(|| CurvesError::Selection("expected a \"checkpoints\" array".into()))?,
        _ => return Err(CurvesError::Selection("expected an object or an array".into())),
    };
    let mut out = Vec::new();
    for (i, r) in rows.iter().enumerate() {
        let step = r
            .get("step")
            .and_then(Value::as_u64)
            .ok_or_else(|| CurvesError::Selection(format!("entry {i} has no integer \"step\"")))?;
        let Some(s) =
            ["mean_success", "success", "success_rate"].iter().find_map(|k| r.get(*k).and_then(Value::as_f64))
        else {
            continue;
        };
        if !(0.0..=1.0).contains(&s) {
            return Err(CurvesError::Selection(format!(
                "entry {i} (step {step}): success {s} is not a fraction in [0, 1]"
            )));
        }
        out.push((step, 100.0 * s));
    }
    out.sort_by_key(|p| p.0);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_lines_become_series_and_a_cut_last_line_is_skipped() {
        let text = concat!(
            "{\"step\":1,\"loss\":5.5,\"action_token_accuracy\":0.01,\"lr\":1e-4,\"grad_norm\":2.0}\n",
            "\n",
            "{\"step\":2,\"loss\":5.0,\"action_token_accuracy\":0.02,\"lr\":2e-4}\n",
            "{\"step\":2,\"val_loss\":5.2,\"val_action_token_accuracy\":0.015,\"val_samples\":40}\n",
            "{\"step\":3,\"loss\":4.",
        );
        let c = parse_metrics(text).unwrap();
        assert_eq!(c.loss, [(1, 5.5), (2, 5.0)]);
        assert_eq!(c.accuracy, [(1, 0.01), (2, 0.02)]);
        assert_eq!(c.lr, [(1, 1e-4), (2, 2e-4)]);
        assert_eq!(c.val_loss, [(2, 5.2)]);
        assert_eq!(c.val_accuracy, [(2, 0.015)]);
        assert_eq!(c.last_step(), 2);
        assert_eq!(parse_metrics("").unwrap(), Curves::default());
    }

    #[test]
    fn a_bad_line_before_the_last_is_an_error_with_its_number() {
        let e = parse_metrics("{\"step\":1,\"loss\":1}\nnot json\n{\"step\":2,\"loss\":1}\n").unwrap_err();
        assert!(matches!(e, CurvesError::BadLine { line: 2, .. }), "{e}");
        let e = parse_metrics("{\"loss\":1}\n{\"step\":2}\n").unwrap_err();
        assert!(e.to_string().contains("line 1") && e.to_string().contains("step"), "{e}");
    }

    #[test]
    fn selection_tables_give_success_per_step_in_percent() {
        let s = parse_selection(
            "{\"checkpoints\":[{\"step\":8,\"success\":0.5},{\"step\":4,\"success_rate\":0.25},{\"step\":12}]}",
        )
        .unwrap();
        assert_eq!(s, [(4, 25.0), (8, 50.0)]);
        assert_eq!(parse_selection("[{\"step\":1,\"success\":1.0}]").unwrap(), [(1, 100.0)]);
        // The shape `vla select` writes (eval/selection.rs).
        assert_eq!(parse_selection("{\"checkpoints\":[{\"step\":2,\"mean_success\":0.75}]}").unwrap(), [(2, 75.0)]);
        assert!(parse_selection("{\"checkpoints\":[{\"step\":1,\"success\":45}]}")
            .unwrap_err()
            .to_string()
            .contains("fraction"));
        assert!(parse_selection("{\"rows\":[]}").is_err());
        assert!(parse_selection("{").is_err());
    }
}
