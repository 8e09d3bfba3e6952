//! The wall time of each step of `scripts/experiments/headline.sh`, from its machine-readable
//! log (one JSON object per line and attempt: `{"step": "train:full", "status": "done",
//! "wall_s": 5400, "started": "...", "finished": "..."}`), as the compute table of the report:
//! per step the attempts and their summed wall time, and per experiment (the part of the step
//! name after `:`) the total. A last line cut short by a kill is dropped; any other bad line is
//! an error naming the file and line.
use super::{ReportError, Result, Section};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct StepRecord {
    pub step: String,
    /// `done` or `failed`.
    pub status: String,
    pub wall_s: f64,
    #[serde(default)]
    pub started: Option<String>,
    #[serde(default)]
    pub finished: Option<String>,
}

#[derive(Debug, Clone, Default)]
pub struct Timings {
    pub source: String,
    pub records: Vec<StepRecord>,
}

fn hms(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
}

impl Timings {
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let lines: Vec<&str> = text.lines().collect();
        let mut records = Vec::new();
        for (i, line) in lines.iter().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            match serde_json::from_str::<StepRecord>(line) {
                Ok(r) => records.push(r),
                Err(_) if i + 1 == lines.len() && !text.ends_with('\n') => {
                    tracing::warn!("{}: dropping the last line, cut short", path.display());
                }
                Err(e) => {
                    return Err(ReportError::Parse {
                        path: path.to_path_buf(),
                        line: Some(i + 1),
                        message: e.to_string(),
                    })
                }
            }
        }
        Ok(Self { source: path.display().to_string(), records })
    }

    pub fn load(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).map_err(|source| ReportError::Io { path: path.to_path_buf(), source })?;
        Self::parse(&text, path)
    }

    /// Steps in first-seen order: (step, attempts, summed wall s, last status).
    pub fn per_step(&self) -> Vec<(String, usize, f64, String)> {
        let mut out: Vec<(String, usize, f64, String)> = Vec::new();
        for r in &self.records {
            match out.iter_mut().find(|s| s.0 == r.step) {
                Some(s) => {
                    s.1 += 1;
                    s.2 += r.wall_s;
                    s.3 = r.status.clone();
                }
                None => out.push((r.step.clone(), 1, r.wall_s, r.status.clone())),
            }
        }
        out
    }

    /// Summed wall time per experiment (the step name after `:`, else the whole name).
    pub fn per_experiment(&self) -> BTreeMap<String, f64> {
        let mut m = BTreeMap::new();
        for r in &self.records {
            let e = r.step.split_once(':').map(|x| x.1).unwrap_or(&r.step).to_string();
            *m.entry(e).or_insert(0.0) += r.wall_s;
        }
        m
    }

    pub fn section(&self) -> Section {
        let mut o =
            format!("From `{}` (every attempt of every step; a resumed step adds its attempts).\n\n", self.source);
        o += "| step | attempts | wall time (h:mm:ss) | last status |\n|---|---|---|---|\n";
        for (s, n, w, st) in self.per_step() {
            o += &format!("| `{s}` | {n} | {} | {st} |\n", hms(w));
        }
        o += "\n| experiment | wall time (h:mm:ss) |\n|---|---|\n";
        let per = self.per_experiment();
        for (e, w) in &per {
            o += &format!("| `{e}` | {} |\n", hms(*w));
        }
        o += &format!("| **total** | **{}** |\n", hms(per.values().sum()));
        Section { name: "compute", title: "Compute per step", body: o, chart: None }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn attempts_add_up_per_step_and_experiment_and_bad_lines_name_the_line() {
        let p = Path::new("t.jsonl");
        let text = concat!(
            "{\"step\":\"datagen:full\",\"status\":\"done\",\"wall_s\":3600}\n",
            "{\"step\":\"train:full\",\"status\":\"failed\",\"wall_s\":100.4}\n",
            "{\"step\":\"train:full\",\"status\":\"done\",\"wall_s\":200}\n",
            "{\"step\":\"report\",\"status\":\"done\",\"wall_s\":1}\n",
            "{\"step\":\"eval:lt\",\"sta"
        );
        let t = Timings::parse(text, p).unwrap();
        assert_eq!(t.records.len(), 4);
        let s = t.per_step();
        assert_eq!((s[1].0.as_str(), s[1].1, s[1].3.as_str()), ("train:full", 2, "done"));
        assert!((s[1].2 - 300.4).abs() < 1e-9 && (t.per_experiment()["full"] - 3900.4).abs() < 1e-9);
        let md = t.section().body;
        assert!(
            md.contains("| `train:full` | 2 | 0:05:00 | done |") && md.contains("| **total** | **1:05:01** |"),
            "{md}"
        );
        let e = Timings::parse("{\"step\":1}\n{}\n", p).unwrap_err().to_string();
        assert!(e.contains("t.jsonl line 1"), "{e}");
    }
}
