//! Everything a run needs before its first step, built from the config and, when resuming or
//! fine-tuning, from a checkpoint: the training set and stream, normalization statistics, the
//! tokenizer, the encoded instructions and the model with its weights. A model that uses the
//! wrist camera on demos without eye-in-hand frames is refused here, before training, naming the
//! file and dataset.
use super::checkpoint::{read_json, read_policy_files, PolicyFiles, TrainState};
use super::EncodedInstructions;
use crate::config::{Config, StreamKind};
use anyhow::{bail, Context, Result};
use candle_nn::VarMap;
use data::augment::{augment_seed, Augment};
use data::loader::LoaderOptions;
use data::stats::{NormStats, NormStatsBuilder};
use data::stream::{SampleStream, Sampling};
use data::task_set::{parse_counts, parse_task_set};
use data::training_set::{SetSpec, TrainingSet};
use model::{ActionStats, ProprioStats, TextTokenizer, Vla, VlaConfig};
use std::path::Path;
use std::sync::Arc;

pub struct Setup {
    pub set: Arc<TrainingSet>,
    pub stream: SampleStream,
    pub text: EncodedInstructions,
    pub files: PolicyFiles,
    pub norm_stats: NormStats,
    pub varmap: VarMap,
    pub model: Vla,
    pub total_steps: usize,
}

/// Words every run's tokenizer knows: all registry instructions, plain and APA-formatted, and the
/// augmented template for every primary object — so a model pretrained on some tasks can be
/// fine-tuned on others (or with APA formatting) without unknown words.
pub fn tokenizer_corpus(extra: &[String]) -> Vec<String> {
    let mut out: Vec<String> = extra.to_vec();
    for t in data::tasks::all_tasks() {
        out.push(t.instruction.to_string());
        if let Ok(f) = data::instruction::format_original(t.instruction) {
            out.push(f);
        }
        if let Ok(p) = data::instruction::parse_instruction(t.instruction) {
            out.push(data::instruction::format_augmented(&p.target_object));
        }
    }
    out
}

/// What the run's loader produces: model-size frames (wrist too with `use_wrist`), chunks of
/// `model.chunk` actions, and the `[data]` augmentation seeded from `train.seed`
/// ([`augment_seed`]; each draw then depends on the sample's stream position and camera only).
pub fn loader_options(cfg: &Config, m: &VlaConfig) -> LoaderOptions {
    LoaderOptions {
        batch_size: cfg.train.batch_size,
        image_size: m.image_size,
        chunk: m.chunk,
        wrist: m.use_wrist,
        augment: Augment {
            shift_px: cfg.data.augment_shift_px,
            color_jitter: cfg.data.augment_color_jitter as f32,
            seed: augment_seed(cfg.train.seed),
        },
        prefetch: cfg.data.prefetch,
        threads: cfg.data.loader_threads,
    }
}

fn action_stats(n: &NormStats) -> Result<ActionStats> {
    let arr = |v: &[f32], what: &str| -> Result<[f32; 7]> {
        v.try_into().map_err(|_| anyhow::anyhow!("normalization statistics: {what} has {} dims, expected 7", v.len()))
    };
    Ok(ActionStats { q01: arr(&n.q01, "q01")?, q99: arr(&n.q99, "q99")? })
}

/// The keys (`section.key: before there, now`) in which `now` is another experiment than the
/// config a checkpoint was trained with (`was`). The length (`train.steps`, `train.epochs`),
/// `train.keep_checkpoints`, `[eval]` and where the run lives (`train.out`: a moved run
/// directory) may change on `--resume`.
pub fn experiment_differences(was: &Config, now: &Config) -> Vec<String> {
    let strip = |c: &Config| {
        let mut c = c.clone();
        c.train.steps = None;
        c.train.epochs = None;
        c.train.keep_checkpoints = 0;
        c.train.out = Default::default();
        c.eval = Default::default();
        toml::Value::try_from(c).unwrap_or(toml::Value::Boolean(false))
    };
    let mut out = Vec::new();
    diff_values("", &strip(was), &strip(now), &mut out);
    out
}

fn diff_values(prefix: &str, a: &toml::Value, b: &toml::Value, out: &mut Vec<String>) {
    match (a, b) {
        (toml::Value::Table(x), toml::Value::Table(y)) => {
            let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
            for k in keys {
                let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                match (x.get(k), y.get(k)) {
                    (Some(p), Some(q)) => diff_values(&key, p, q, out),
                    (p, q) => out.push(format!(
                        "{key}: {} there, {} now",
                        p.map(|v| v.to_string()).unwrap_or_else(|| "unset".into()),
                        q.map(|v| v.to_string()).unwrap_or_else(|| "unset".into())
                    )),
                }
            }
        }
        _ if a != b => out.push(format!("{prefix}: {a} there, {b} now")),
        _ => {}
    }
}

pub fn prepare(cfg: &Config, resume_from: Option<&Path>) -> Result<Setup> {
    let (set, norm_stats) = training_set(cfg)?;
    let (model_config, tokenizer, weights) = starting_point(cfg, &set, resume_from)?;
    if model_config.use_wrist {
        set.require_wrist()?;
    }
    if tokenizer.vocab_size() > model_config.text_vocab_size {
        bail!(
            "the tokenizer has {} words but model.text_vocab_size is {}",
            tokenizer.vocab_size(),
            model_config.text_vocab_size
        );
    }
    let text = encode_instructions(&set.instructions, &tokenizer, &model_config)?;
    let (stream, total_steps) = sample_stream(cfg, &set, model_config.chunk, resume_from)?;

    let varmap = VarMap::new();
    let model = Vla::new(&model_config, model::seeded_var_builder(&varmap, cfg.train.seed))?;
    if let Some(ck) = &weights {
        policy::weights::verify_weights(ck)?;
        model::load_weights(&varmap, &ck.join("model.safetensors"))?;
    }
    tracing::info!(
        "model: {} parameters; {} steps of batch {}",
        model::count_params(&varmap),
        total_steps,
        cfg.train.batch_size
    );
    let action_stats = action_stats(&norm_stats)?;
    let proprio_stats = proprio_stats(&set, &model_config, resume_from)?;
    let files = PolicyFiles { model_config, tokenizer, action_stats, run_config: cfg.clone(), proprio_stats };
    Ok(Setup { set: Arc::new(set), stream, text, files, norm_stats, varmap, model, total_steps })
}

/// The training set of `cfg.data` (originals, augmented demos, held-out validation demos) and
/// the action statistics of its demos.
fn training_set(cfg: &Config) -> Result<(TrainingSet, NormStats)> {
    if let Some(a) = &cfg.data.augmented {
        if !a.is_dir() {
            bail!("data.augmented: augmented-demo directory {} does not exist; create it with `vla augment --config <this config>`", a.display());
        }
    }
    let tasks = parse_task_set(&cfg.data.tasks).context("data.tasks")?;
    let counts = parse_counts(&cfg.data.counts, &tasks).context("data.counts")?;
    let set = TrainingSet::build_with(
        &SetSpec {
            root: &cfg.data.root,
            tasks: &tasks,
            counts: &counts,
            subset_seed: cfg.data.subset_seed,
            augmented_dir: cfg.data.augmented.as_deref(),
            format_instructions: cfg.data.format_instructions,
            val_demos: cfg.data.val_demos,
        },
        &cfg.data.lerobot,
    )?;
    let mut nb = NormStatsBuilder::new(7);
    for d in &set.demos {
        let flat: Vec<f32> = d.actions.iter().flatten().copied().collect();
        nb.push_flat(&format!("{} demo {}", set.files[d.file].0.display(), d.demo), &flat)?;
    }
    let norm_stats = nb.finish()?;
    let n_aug = set.demos.iter().filter(|d| d.augmented).count();
    tracing::info!(
        "training set: {} demos ({} augmented), {} frames, {} instructions, tasks {:?}",
        set.demos.len(),
        n_aug,
        set.total_frames(),
        set.instructions.len(),
        set.spec.demo_counts()
    );
    if !set.val.is_empty() {
        tracing::info!(
            "validation: {} held-out demos ({} per task, seed from data.subset_seed), {} frames",
            set.val.len(),
            cfg.data.val_demos,
            set.val.iter().map(|d| d.actions.len()).sum::<usize>()
        );
    }
    Ok((set, norm_stats))
}

/// The model config, tokenizer and the checkpoint whose weights the run starts from: the one
/// resumed (same experiment), the one fine-tuned from (`train.init_from`, same architecture),
/// or none (a fresh model; a tokenizer trained on the instructions).
fn starting_point(
    cfg: &Config,
    set: &TrainingSet,
    resume_from: Option<&Path>,
) -> Result<(VlaConfig, TextTokenizer, Option<std::path::PathBuf>)> {
    Ok(if let Some(ck) = resume_from {
        let f = read_policy_files(ck)?;
        let diffs = experiment_differences(&f.run_config, cfg);
        if !diffs.is_empty() {
            bail!(
                "--resume: the config differs from the one {} was trained with ({}): {}; only train.steps / train.epochs / train.keep_checkpoints / train.out and [eval] may change",
                ck.display(),
                ck.join("run_config.toml").display(),
                diffs.join("; ")
            );
        }
        if f.run_config.train.out != cfg.train.out {
            tracing::warn!(
                "--resume: the run was trained in {} and continues in {} (train.out); it was moved",
                f.run_config.train.out.display(),
                cfg.train.out.display()
            );
        }
        (f.model_config, f.tokenizer, Some(ck.to_path_buf()))
    } else if let Some(init) = &cfg.train.init_from {
        let ck = crate::rundir::resolve_checkpoint(init).context("train.init_from")?;
        let f = read_policy_files(&ck)?;
        let wanted = cfg.model.resolve()?;
        if wanted != f.model_config {
            bail!("train.init_from: the [model] section resolves to a different architecture than {} (its model_config.json); fine-tuning keeps the checkpoint's architecture — make [model] match it", ck.display());
        }
        tracing::info!("fine-tuning from {} (weights only; fresh optimizer)", ck.display());
        (f.model_config, f.tokenizer, Some(ck))
    } else {
        let tok =
            TextTokenizer::train_with_max_len(&tokenizer_corpus(&set.instructions), cfg.model.resolve()?.max_text_len)?;
        (cfg.model.resolve()?, tok, None)
    })
}

/// Every instruction's token ids and length, warning about cut instructions and unknown words.
fn encode_instructions(
    instructions: &[String],
    tokenizer: &TextTokenizer,
    model_config: &VlaConfig,
) -> Result<EncodedInstructions> {
    let mut text = EncodedInstructions { ids: Vec::new(), lens: Vec::new() };
    for s in instructions {
        let e = tokenizer.encode(s)?;
        if e.truncated {
            tracing::warn!("instruction cut to {} tokens: {s:?}", model_config.max_text_len);
        }
        if e.ids[..e.len].contains(&tokenizer.unk_id()) {
            tracing::warn!("instruction has words the tokenizer does not know (mapped to [UNK]): {s:?}");
        }
        text.ids.push(e.ids);
        text.lens.push(e.len);
    }
    Ok(text)
}

/// The sample stream (natural or re-sampled, Eq. 2; resumed from the checkpoint's position) and
/// the run's length in steps. Augmented demos start samples where `data.augmented_chunks` allows
/// for the model's chunks of `chunk` actions.
fn sample_stream(
    cfg: &Config,
    set: &TrainingSet,
    chunk: usize,
    resume_from: Option<&Path>,
) -> Result<(SampleStream, usize)> {
    let sampling = match cfg.data.stream {
        StreamKind::Natural => Sampling::Natural,
        StreamKind::Resample => Sampling::Resampled { q: cfg.data.q },
    };
    let entries = set.entries_with(chunk, cfg.data.augmented_chunks);
    let stream = match resume_from {
        Some(ck) => {
            let st: TrainState = read_json(&ck.join("state.json"))?;
            SampleStream::resume(entries, sampling, cfg.train.seed, st.stream)?
        }
        None => SampleStream::new(entries, sampling, cfg.train.seed)?,
    };
    let total_steps = match (cfg.train.steps, cfg.train.epochs) {
        (Some(s), _) => s,
        (None, Some(e)) => e * stream.epoch_len().div_ceil(cfg.train.batch_size),
        (None, None) => bail!("set train.steps or train.epochs"),
    };
    Ok((stream, total_steps))
}

/// The proprio statistics of the training demos (with `use_proprio`), so the proprio token sees
/// standardised inputs (`model::proprio`). A run resumed from a checkpoint written before the
/// statistics existed keeps feeding raw proprio, as it was trained.
fn proprio_stats(set: &TrainingSet, model: &VlaConfig, resume_from: Option<&Path>) -> Result<Option<ProprioStats>> {
    if !model.use_proprio {
        return Ok(None);
    }
    if let Some(ck) = resume_from {
        let prev = super::checkpoint::read_proprio_stats(ck)?;
        if prev.is_none() {
            tracing::warn!(
                "{} was trained on raw proprio (no {}); resuming without standardising it",
                ck.display(),
                super::checkpoint::PROPRIO_STATS
            );
        }
        return Ok(prev);
    }
    let rows: Vec<[f32; model::PROPRIO_DIM]> = set.demos.iter().flat_map(|d| d.proprio.iter().copied()).collect();
    Ok(Some(ProprioStats::from_rows(&rows).context("proprio statistics of the training demos")?))
}
