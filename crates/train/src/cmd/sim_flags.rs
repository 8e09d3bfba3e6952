//! Simulator flags shared by the programs that open LIBERO scenes: the control loop
//! (`--sim-loop`, on eval, select, datagen, expert-check and augment) and the render flags of the
//! two policy evaluations (`vla eval`, `vla select`), declared once so they read and resolve the
//! same way everywhere.
use super::eval::defaults;
use crate::config::Config;
use sim::SimLoop;

/// Who runs a control step's inner loop.
#[derive(clap::Args, Debug, Clone)]
pub struct SimLoopArgs {
    /// Who runs the 25 substeps of a control step: `rust` (robosuite's OSC_POSE controller and
    /// libmujoco called from Rust on robosuite's own simulation, equal to robosuite's step within
    /// round-off; the default) or `python` (robosuite's own `env.step`, the reference).
    /// Rendering, observations and the goal check are robosuite's either way. The experts over
    /// every official init state and a shipped policy's 500 episodes score the same with both
    /// (docs/evalspeed.md). Records written before the switch existed read as `python`.
    #[arg(long, value_name = "rust|python", default_value = "rust")]
    pub sim_loop: SimLoop,
}

/// The render mode and size of a policy evaluation; unset, they follow the checkpoint.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct RenderArgs {
    /// Faster rendering that changes the look (reflections off). Default: the checkpoint's
    /// `[eval] fast_render`, else the render mode its training data recorded.
    #[arg(long, conflicts_with_all = ["no_fast_render", "lean_render"])]
    pub fast_render: bool,
    /// LIBERO's default rendering even when the checkpoint or its training data used fast rendering.
    #[arg(long, conflicts_with = "lean_render")]
    pub no_fast_render: bool,
    /// The lean render profile: fast render with the scene's second light off (faster again, a
    /// slightly different look; docs/evalspeed.md). Default: the checkpoint's `[eval]
    /// lean_render`, else what its training data recorded.
    #[arg(long, conflicts_with = "no_lean_render")]
    pub lean_render: bool,
    /// Not the lean profile even when the checkpoint or its training data used it (fast render
    /// then still follows them).
    #[arg(long)]
    pub no_lean_render: bool,
    /// Simulator render size (default: the checkpoint's `[eval] image_size`, else the training
    /// data's frame size, else 128).
    #[arg(long)]
    pub image_size: Option<usize>,
}

impl RenderArgs {
    /// The render profile and size for a checkpoint's run config (`None`: the scripted policies).
    pub fn resolve(&self, run: Option<&Config>) -> defaults::Render {
        let fast = defaults::fast_render_flag(self.fast_render, self.no_fast_render);
        let lean = defaults::lean_render_flag(self.lean_render, self.no_lean_render, fast);
        defaults::render_for(run, fast, lean, self.image_size)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        sim: SimLoopArgs,
        #[command(flatten)]
        render: RenderArgs,
    }

    #[test]
    fn the_loop_defaults_to_rust_and_parses_both_names() {
        let c = Cli::try_parse_from(["x"]).unwrap();
        assert_eq!(c.sim.sim_loop, SimLoop::Rust);
        let c = Cli::try_parse_from(["x", "--sim-loop", "python", "--fast-render", "--image-size", "64"]).unwrap();
        assert_eq!(c.sim.sim_loop, SimLoop::Python);
        assert!(c.render.fast_render && !c.render.no_fast_render);
        assert_eq!(c.render.image_size, Some(64));
        let e = Cli::try_parse_from(["x", "--sim-loop", "numpy"]).err().map(|e| e.to_string()).unwrap_or_default();
        assert!(e.contains("expected rust or python"), "{e}");
        assert!(Cli::try_parse_from(["x", "--fast-render", "--no-fast-render"]).is_err());
        assert!(Cli::try_parse_from(["x", "--fast-render", "--lean-render"]).is_err());
        let c = Cli::try_parse_from(["x", "--lean-render"]).unwrap();
        assert_eq!(c.render.resolve(None), defaults::Render { fast: true, lean: true, size: 128 });
        let c = Cli::try_parse_from(["x", "--fast-render"]).unwrap();
        assert_eq!(c.render.resolve(None), defaults::Render { fast: true, lean: false, size: 128 });
    }
}
