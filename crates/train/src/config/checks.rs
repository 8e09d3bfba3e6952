//! What serde cannot check in a run config, section by section: ranges, keys that depend on each
//! other, paths that must exist. Each check names the first offending field and why;
//! `Config::validate` runs them in the file's order and adds the file's path.
use super::{ApaSection, Config, DataSection, OptimSection, TrainSection};

/// `Err((field, message))`: the first problem a check found.
pub(super) type Check = Result<(), (&'static str, String)>;

impl Config {
    /// The `[model]` section resolved (the retired engine key refused with its replacement);
    /// the model's input size, which bounds `data.augment_shift_px`.
    pub(super) fn model_image_size(&self) -> Result<usize, (&'static str, String)> {
        if let Some(v) = self.model.retired_fused_attention {
            let engine = if v { model::TrainEngine::Fused } else { model::TrainEngine::Graph };
            return Err((
                "model.fused_attention",
                format!(
                    "this key is now train.engine (it chose the training engine): write `[train] engine = \"{engine}\"` instead"
                ),
            ));
        }
        self.model.resolve().map(|m| m.image_size).map_err(|e| ("model", e.to_string()))
    }
}

impl TrainSection {
    pub(super) fn check(&self) -> Check {
        if self.batch_size == 0 {
            return Err(("train.batch_size", "must be at least 1".into()));
        }
        match (self.steps, self.epochs) {
            (None, None) => return Err(("train", "set train.steps or train.epochs".into())),
            (Some(0), _) => return Err(("train.steps", "must be at least 1".into())),
            (None, Some(0)) => return Err(("train.epochs", "must be at least 1".into())),
            _ => {}
        }
        if self.log_every == 0 || self.checkpoint_every == 0 {
            return Err(("train.log_every/checkpoint_every", "must be at least 1".into()));
        }
        if self.keep_checkpoints == 0 {
            return Err(("train.keep_checkpoints", "must be at least 1 (the checkpoint a resume starts from)".into()));
        }
        if self.val_every == Some(0) {
            return Err(("train.val_every/data.val_max_frames", "must be at least 1".into()));
        }
        if let Some(i) = &self.init_from {
            if !i.exists() {
                return Err(("train.init_from", format!("checkpoint {} does not exist", i.display())));
            }
        }
        Ok(())
    }
}

impl OptimSection {
    pub(super) fn check(&self) -> Check {
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            return Err(("optim.lr", format!("{} must be a positive number", self.lr)));
        }
        if !(self.min_lr >= 0.0 && self.min_lr <= self.lr) {
            return Err(("optim.min_lr", format!("{} must be in [0, lr = {}]", self.min_lr, self.lr)));
        }
        if !(0.0..1.0).contains(&self.beta1) || !(0.0..1.0).contains(&self.beta2) {
            return Err(("optim.beta1/beta2", "must be in [0, 1)".into()));
        }
        if self.grad_clip < 0.0 || self.weight_decay < 0.0 {
            return Err(("optim.grad_clip/weight_decay", "must be non-negative".into()));
        }
        Ok(())
    }
}

impl DataSection {
    /// `image_size`: the model's input, which bounds the augmentation shift.
    pub(super) fn check(&self, image_size: usize) -> Check {
        if let Ok(tasks) = data::task_set::parse_task_set(&self.tasks) {
            if let Err(e) = data::task_set::ensure_unperturbed(&tasks, &self.tasks) {
                return Err(("data.tasks", e.to_string()));
            }
        }
        if !(0.0..=1.0).contains(&self.q) || !self.q.is_finite() {
            return Err(("data.q", format!("{} is outside [0, 1] (paper Eq. 2)", self.q)));
        }
        if self.loader_threads == 0 || self.prefetch == 0 {
            return Err(("data.loader_threads/prefetch", "must be at least 1".into()));
        }
        if self.augment_shift_px > image_size / 4 {
            return Err((
                "data.augment_shift_px",
                format!("{} px is more than a quarter of the {image_size} px model input", self.augment_shift_px),
            ));
        }
        let j = self.augment_color_jitter;
        if !(j.is_finite() && (0.0..1.0).contains(&j)) {
            return Err((
                "data.augment_color_jitter",
                format!("{j} is outside [0, 1) (factors are drawn from [1 - j, 1 + j])"),
            ));
        }
        if self.val_demos > 0 && self.val_max_frames == 0 {
            return Err(("train.val_every/data.val_max_frames", "must be at least 1".into()));
        }
        self.val_demos_leave_training_demos()?;
        if self.augmented_chunks != data::chunk_starts::AugmentedChunks::Pad && self.augmented.is_none() {
            return Err((
                "data.augmented_chunks",
                "only changes augmented demos, and data.augmented is not set".into(),
            ));
        }
        if !self.root.is_dir() {
            return Err((
                "data.root",
                format!(
                    "dataset directory {} does not exist (run `vla datagen --out {}` first)",
                    self.root.display(),
                    self.root.display()
                ),
            ));
        }
        Ok(())
    }

    /// Every task with an explicit count keeps a demo to train on after `val_demos` are held
    /// out (`all` counts are checked once the files are read).
    fn val_demos_leave_training_demos(&self) -> Check {
        if self.val_demos == 0 {
            return Ok(());
        }
        let counts = data::task_set::parse_task_set(&self.tasks)
            .and_then(|t| data::task_set::parse_counts(&self.counts, &t).map(|c| (t, c)));
        let Ok((tasks, counts)) = counts else { return Ok(()) };
        for (t, c) in tasks.iter().zip(counts) {
            if let data::task_set::DemoCount::Exactly(k) = c {
                if k < self.val_demos + 1 {
                    return Err((
                        "data.val_demos",
                        format!(
                            "task {} keeps {k} demos (data.counts), so holding out {} for validation leaves {} to train on; it needs at least {}",
                            t.id(),
                            self.val_demos,
                            k.saturating_sub(self.val_demos),
                            self.val_demos + 1
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}

impl ApaSection {
    pub(super) fn check(&self) -> Check {
        if self.n_aug == 0 || self.workers == 0 {
            return Err(("apa.n_aug/workers", "must be at least 1".into()));
        }
        if !(8..=1024).contains(&self.image_size) {
            return Err(("apa.image_size", format!("{} is outside 8..=1024", self.image_size)));
        }
        if !(self.disturbance_m.is_finite()
            && self.disturbance_m > 0.0
            && self.qpos_min_drop.is_finite()
            && self.qpos_min_drop > 0.0)
        {
            return Err(("apa.disturbance_m/qpos_min_drop", "must be positive distances in metres".into()));
        }
        if !(self.path_deviation_m.is_finite() && self.path_deviation_m >= 0.0) {
            return Err((
                "apa.path_deviation_m",
                format!("{} must be a distance in metres (0 = off)", self.path_deviation_m),
            ));
        }
        Ok(())
    }
}
