//! `vla plot RUN_DIR [--out FILE]`: the training curves of a run as one PNG (default
//! `RUN_DIR/training.png`): loss and validation loss, action-token accuracy and validation
//! accuracy, and the learning rate against step, read from `metrics.jsonl`; plus closed-loop
//! success per checkpoint step when the run has a selection table (`RUN_DIR/selection.json`).
//! So a user sees over-fitting, and where the best checkpoint lies, without a notebook.
use crate::trainer::curves::{parse_metrics, parse_selection};
use crate::trainer::plot::training_plot;
use anyhow::{Context, Result};
use std::path::PathBuf;

#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// The run directory (`train.out`), holding metrics.jsonl.
    pub run_dir: PathBuf,
    /// Where to write the PNG (default: RUN_DIR/training.png).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<()> {
    let metrics = a.run_dir.join("metrics.jsonl");
    let text = std::fs::read_to_string(&metrics)
        .with_context(|| format!("reading {} (is {} a run directory?)", metrics.display(), a.run_dir.display()))?;
    let curves = parse_metrics(&text).with_context(|| metrics.display().to_string())?;
    let sel_path = a.run_dir.join("selection.json");
    let selection = if sel_path.is_file() {
        let t = std::fs::read_to_string(&sel_path).with_context(|| format!("reading {}", sel_path.display()))?;
        Some(parse_selection(&t).with_context(|| sel_path.display().to_string())?)
    } else {
        None
    };
    if curves.val_loss.is_empty() {
        tracing::info!("{} has no validation lines (train with data.val_demos > 0 to get them)", metrics.display());
    }
    let out = a.out.clone().unwrap_or_else(|| a.run_dir.join("training.png"));
    if let Some(dir) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let title = a.run_dir.display().to_string();
    training_plot(&out, &title, &curves, selection.as_ref())?;
    println!(
        "wrote {} ({} training points, {} validation points, last step {}{})",
        out.display(),
        curves.loss.len(),
        curves.val_loss.len(),
        curves.last_step(),
        selection.as_ref().map(|s| format!(", {} selection checkpoints", s.len())).unwrap_or_default()
    );
    Ok(())
}
