//! The wall time of each step of `scripts/experiments/headline.sh`, from its machine-readable
//! log (one JSON object per line and attempt: `{"step": "train:full", "status": "done",
//! "wall_s": 5400, "started": "...", "finished": "...", "machine": "AMD EPYC, 2 CPUs, avx2,
//! 2.0 GHz"}`), as the compute table of the report: per step the attempts, their summed wall time
//! and the machines they ran on, and per experiment (the part of the step name after `:`) the
//! total. The machine is there because the same step's wall time differs by up to ~2.5x between
//! machines of one kind (`train` on libero128: 44-160 samples/s between AVX2 and AVX-512 hosts;
//! docs/measured.md); lines written before it was logged have
//! none. A last line cut short by a kill is dropped; any other bad line is an error naming the
//! file and line.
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
    /// CPU model, CPU count, widest SIMD level and clock, as `headline.sh` reads them.
    #[serde(default)]
    pub machine: Option<String>,
}

/// One step of the log, its attempts folded together.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepSummary {
    pub step: String,
    pub attempts: usize,
    /// Summed over the attempts.
    pub wall_s: f64,
    /// The last attempt's.
    pub status: String,
    /// Distinct machines of the attempts that logged one, first-seen order.
    pub machines: Vec<String>,
}

#[derive(Debug, Clone, Default)]
pub struct Timings {
    pub source: String,
    pub records: Vec<StepRecord>,
}

/// Appends `m` unless `v` has it already (first-seen order).
fn push_new(v: &mut Vec<String>, m: &str) {
    if !v.iter().any(|x| x == m) {
        v.push(m.to_string());
    }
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
            std::fs::read_to_string(path).map_err(|error| ReportError::Io { path: path.to_path_buf(), error })?;
        Self::parse(&text, path)
    }

    /// Steps in first-seen order, with their attempts folded together.
    pub fn per_step(&self) -> Vec<StepSummary> {
        let mut out: Vec<StepSummary> = Vec::new();
        for r in &self.records {
            let i = match out.iter().position(|s| s.step == r.step) {
                Some(i) => i,
                None => {
                    out.push(StepSummary { step: r.step.clone(), ..Default::default() });
                    out.len() - 1
                }
            };
            let s = &mut out[i];
            s.attempts += 1;
            s.wall_s += r.wall_s;
            s.status = r.status.clone();
            if let Some(m) = &r.machine {
                push_new(&mut s.machines, m);
            }
        }
        out
    }

    /// Every machine named in the log, in first-seen order (the legend's letters A, B, ...).
    pub fn machines(&self) -> Vec<String> {
        let mut v: Vec<String> = Vec::new();
        for m in self.records.iter().filter_map(|r| r.machine.as_ref()) {
            push_new(&mut v, m);
        }
        v
    }

    /// Summed wall time per experiment (the step name after `:`, else the whole name, up to a
    /// campaign's shard `#i/N` or other evaluation `@name`: a run's shards and evaluations are
    /// its experiment's time).
    pub fn per_experiment(&self) -> BTreeMap<String, f64> {
        let mut m = BTreeMap::new();
        for r in &self.records {
            let e = r.step.split_once(':').map(|x| x.1).unwrap_or(&r.step);
            let e = e.split(['#', '@']).next().unwrap_or(e).to_string();
            *m.entry(e).or_insert(0.0) += r.wall_s;
        }
        m
    }

    pub fn section(&self) -> Section {
        let mut o =
            format!("From `{}` (every attempt of every step; a resumed step adds its attempts).\n\n", self.source);
        let legend = self.machines();
        let letter = |m: &String| legend.iter().position(|x| x == m).map_or('?', |i| (b'A' + (i % 26) as u8) as char);
        o += "| step | attempts | wall time (h:mm:ss) | last status | machine |\n|---|---|---|---|---|\n";
        for s in self.per_step() {
            let on = if s.machines.is_empty() {
                "not logged".to_string()
            } else {
                s.machines.iter().map(|m| letter(m).to_string()).collect::<Vec<_>>().join(", ")
            };
            o += &format!("| `{}` | {} | {} | {} | {on} |\n", s.step, s.attempts, hms(s.wall_s), s.status);
        }
        if !legend.is_empty() {
            o += "\nMachines (wall times are comparable only within one):\n\n";
            for m in &legend {
                o += &format!("- {}: {m}\n", letter(m));
            }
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
            "{\"step\":\"train:full\",\"status\":\"failed\",\"wall_s\":100.4,\"machine\":\"X, 2 CPUs, avx512f\"}\n",
            "{\"step\":\"train:full\",\"status\":\"done\",\"wall_s\":200,\"machine\":\"Y, 2 CPUs, avx2\"}\n",
            "{\"step\":\"report\",\"status\":\"done\",\"wall_s\":1}\n",
            "{\"step\":\"eval:full#1/2\",\"status\":\"done\",\"wall_s\":7}\n",
            "{\"step\":\"eval:full@swap\",\"status\":\"done\",\"wall_s\":3}\n",
            "{\"step\":\"eval:lt\",\"sta"
        );
        let t = Timings::parse(text, p).unwrap();
        assert_eq!(t.records.len(), 6);
        let s = t.per_step();
        assert_eq!((s[1].step.as_str(), s[1].attempts, s[1].status.as_str()), ("train:full", 2, "done"));
        assert!((s[1].wall_s - 300.4).abs() < 1e-9 && (t.per_experiment()["full"] - 3910.4).abs() < 1e-9);
        let md = t.section().body;
        assert!(
            md.contains("| `train:full` | 2 | 0:05:00 | done | A, B |")
                && md.contains("| `datagen:full` | 1 | 1:00:00 | done | not logged |")
                && md.contains("- A: X, 2 CPUs, avx512f\n- B: Y, 2 CPUs, avx2\n")
                && md.contains("| **total** | **1:05:11** |"),
            "{md}"
        );
        let e = Timings::parse("{\"step\":1}\n{}\n", p).unwrap_err().to_string();
        assert!(e.contains("t.jsonl line 1"), "{e}");
    }
}
