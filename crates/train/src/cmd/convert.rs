//! `vla convert --from FORMAT SRC --to FORMAT OUT`: datasets between our LIBERO HDF5 layout and
//! LeRobot v3.0. `--from libero-hdf5 DIR --to lerobot OUT` writes every demo of DIR's `*.hdf5`
//! files as one LeRobot dataset (frames as PNG inside parquet, `meta/stats.json`), which
//! LeRobot's `LeRobotDataset` opens. `--from lerobot DIR --to libero-hdf5 OUT` writes one
//! `<task>_demo.hdf5` per registry task without simulator state (a LeRobot dataset has no MuJoCo
//! states, init states or scene MJCF; the demos say so, `data::format::absent`): training reads
//! them, `vla augment` refuses them by name. `vla train` also reads a LeRobot dataset directly.
//! Which LeRobot features are the cameras, the state and the action follows
//! `data::lerobot::Mapping`'s table, each overridable here as `[data.lerobot]` is in training.
use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// LeRobot dataset format v3.0 (a directory with meta/info.json).
    Lerobot,
    /// LIBERO / robomimic HDF5, one `<task>_demo.hdf5` file per task in a directory.
    LiberoHdf5,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Format of SRC.
    #[arg(long = "from", value_enum)]
    pub from: Format,
    /// Source dataset directory.
    pub src: PathBuf,
    /// Format to write.
    #[arg(long = "to", value_enum)]
    pub to: Format,
    /// Output directory (must not exist; written as OUT.tmp, then renamed).
    pub out: PathBuf,
    /// Frames per second recorded in the LeRobot metadata (LIBERO's control rate is 20 Hz).
    #[arg(long, default_value_t = 20.0)]
    pub fps: f64,
    /// With `--from lerobot`: the feature holding the agentview (third-person) camera
    /// (default: the first of `observation.images.image`, `.agentview_image`, `.agentview`).
    #[arg(long, value_name = "FEATURE")]
    pub agentview: Option<String>,
    /// With `--from lerobot`: the wrist camera's feature; "" for none (default: the first of
    /// `observation.images.image2`, `.wrist_image`, `.eye_in_hand_image`, `.wrist`, if any).
    #[arg(long, value_name = "FEATURE")]
    pub wrist: Option<String>,
    /// With `--from lerobot`: the feature holding the 8-d state (default `observation.state`).
    #[arg(long, value_name = "FEATURE")]
    pub state: Option<String>,
    /// With `--from lerobot`: the feature holding the 7-d action (default `action`).
    #[arg(long, value_name = "FEATURE")]
    pub action: Option<String>,
    /// With `--from lerobot`: turn frames by 180 degrees (a dataset of raw robosuite renders).
    #[arg(long)]
    pub rotate_180: bool,
}

impl Args {
    /// The feature mapping the flags ask for; refused when converting from HDF5, where there is
    /// nothing to map.
    fn mapping(&self) -> Result<data::lerobot::Mapping> {
        let m = data::lerobot::Mapping {
            agentview: self.agentview.clone(),
            wrist: self.wrist.clone(),
            state: self.state.clone(),
            action: self.action.clone(),
            rotate_180: self.rotate_180,
        };
        if self.from != Format::Lerobot && m != data::lerobot::Mapping::default() {
            bail!("--agentview, --wrist, --state, --action and --rotate-180 map a LeRobot source's features: use them with --from lerobot");
        }
        Ok(m)
    }
}

pub fn run(a: Args) -> Result<()> {
    let mapping = a.mapping()?;
    match (a.from, a.to) {
        (Format::LiberoHdf5, Format::Lerobot) => {
            let files = data::lerobot::convert::hdf5_files(&a.src)?;
            let bar = ProgressBar::new(0);
            bar.set_style(
                ProgressStyle::with_template("convert {bar:30} {pos}/{len} episodes {elapsed}")
                    .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            let s = data::lerobot::convert::hdf5_to_lerobot(&files, &a.out, a.fps, &mut |done, total| {
                bar.set_length(total as u64);
                bar.set_position(done as u64);
            })
            .with_context(|| format!("converting {} to LeRobot", a.src.display()))?;
            bar.finish_and_clear();
            println!(
                "wrote {}: LeRobot {}, {} episodes, {} frames, {} tasks, cameras: agentview{} (PNG in parquet)",
                s.out.display(),
                data::lerobot::CODEBASE_VERSION,
                s.episodes,
                s.frames,
                s.tasks,
                if s.wrist { " + wrist" } else { "" }
            );
            Ok(())
        }
        (Format::Lerobot, Format::LiberoHdf5) => {
            let bar = ProgressBar::new(0);
            bar.set_style(
                ProgressStyle::with_template("convert {bar:30} {pos}/{len} demos {elapsed}")
                    .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            let s = data::lerobot::to_hdf5::lerobot_to_hdf5(&a.src, &a.out, &mapping, &mut |done, total| {
                bar.set_length(total as u64);
                bar.set_position(done as u64);
            })
            .with_context(|| format!("converting {} to LIBERO HDF5", a.src.display()))?;
            bar.finish_and_clear();
            let demos: usize = s.files.iter().map(|(_, n)| n).sum();
            println!(
                "wrote {}: {} LIBERO HDF5 files, {demos} demos, {} frames, without simulator state (demos marked \
                 sim_state_absent: training reads them, vla augment refuses them)",
                s.out.display(),
                s.files.len(),
                s.frames
            );
            if !s.unmatched.is_empty() {
                println!("skipped the episodes of tasks that match no registry task: {:?}", s.unmatched);
            }
            Ok(())
        }
        (f, t) => bail!("nothing to convert: --from {f:?} and --to {t:?} are the same format"),
    }
}
