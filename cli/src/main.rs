//! The `tether` command line.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use tether_runtime::perception::Perception;
use tether_runtime::registry::Registry;
use tether_runtime::scheduler::{run_episode, Hooks};
use tether_runtime::task::Task;

/// Multi-stage manipulation from scripted and learned skills.
#[derive(Parser)]
#[command(name = "tether")]
struct Cli {
    /// Extra directory to load plugins from (after the binary's own directory and
    /// TETHER_PLUGIN_PATH). May be repeated.
    #[arg(long, global = true)]
    plugin_dir: Vec<PathBuf>,
    /// Log format on stderr (level from RUST_LOG, default warn).
    #[arg(long, global = true, value_enum, default_value = "pretty")]
    log: LogFormat,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Lists the loaded plugin libraries, their skills, and any library that was skipped.
    Plugins,
    /// Checks a task file in full, builds the selector and every configured primitive with
    /// their tables (nothing moves), and prints what it describes; exits 2 on any problem.
    Check {
        /// The task file (TOML).
        task: PathBuf,
        /// Models directory to check with the task (default: the task's `models`).
        #[arg(long)]
        models: Option<PathBuf>,
        /// Also open this backend (default: the one a task's `[backend] name` names) without
        /// moving it: the server answers, the TCP is inside the workspace box, every camera
        /// delivers a frame.
        #[arg(long)]
        backend: Option<String>,
        /// The backend's server (`[backend.NAME] url`), as for `tether run`.
        #[arg(long)]
        backend_url: Option<String>,
    },
    /// Runs one episode of a task in the simulator.
    Run {
        /// The task file (TOML).
        task: PathBuf,
        /// Selector to run (default: the task's).
        #[arg(long)]
        selector: Option<String>,
        /// Seed of the episode (cord shape, estimation error, plugin randomness).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Print the episode record as one JSON line instead of a summary.
        #[arg(long)]
        json: bool,
        /// Record the episode (decisions, ticks, outcome) as JSON lines into this directory.
        #[arg(long)]
        record: Option<PathBuf>,
        /// Put every decision to the operator at the terminal (accept, override, stop). On a
        /// backend that cannot judge the clips (a real arm) the operator is always asked, at
        /// the end of the episode, which clips are routed.
        #[arg(long)]
        operator: bool,
        /// Models directory (default: the task's `models`).
        #[arg(long)]
        models: Option<PathBuf>,
        /// Hardware backend (default: the task's `[backend]`, else `sim`).
        #[arg(long)]
        backend: Option<String>,
        /// The backend's server (`--backend franka --backend-url http://HOST:5000`): its
        /// `[backend.NAME] url`.
        #[arg(long)]
        backend_url: Option<String>,
    },
    /// Records demonstrations in the simulator as a dataset (LeRobot v3 layout).
    Collect {
        #[command(subcommand)]
        what: CollectWhat,
    },
    /// Runs seeded trials of tasks with selectors; prints a success table and writes
    /// summary.csv, trials.csv (and .json) to --out. With --single-clip, runs the paper's
    /// single-clip protocol on route primitives instead and writes single_clip.csv.
    Eval {
        /// Task files.
        #[arg(required_unless_present = "single_clip")]
        tasks: Vec<PathBuf>,
        /// The single-clip protocol: five clip positions x easy/hard cord x --trials, 50 ticks.
        #[arg(long, conflicts_with = "tasks")]
        single_clip: bool,
        /// Route primitives to compare with --single-clip, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "route,route_scripted")]
        primitives: Vec<String>,
        /// Models directory (ONNX + manifests); default: the task's `models`, or ./models/route
        /// for --single-clip.
        #[arg(long)]
        models: Option<PathBuf>,
        /// TOML file of per-primitive tables for --single-clip ([route], [route_scripted]).
        #[arg(long)]
        config: Option<PathBuf>,
        /// With --single-clip: lay the cord exactly as the nominal shape in every trial
        /// instead of anew each trial.
        #[arg(long, requires = "single_clip")]
        fixed_cord: bool,
        /// The simulator's substep in milliseconds instead of the default (or of the tasks'
        /// `[simulator]` tables): to check that outcomes do not depend on it.
        #[arg(long)]
        substep_ms: Option<f64>,
        /// With --single-clip: how the trials look: drawn anew per trial (light, colours,
        /// sensor noise, camera mounts), the simulator's nominal look, or drawn with the
        /// cameras at their nominal mounts.
        #[arg(long, value_enum, default_value_t = LookArg::Randomised, requires = "single_clip")]
        look: LookArg,
        /// Selectors to compare, comma-separated (default: each task's own); `expert` is the
        /// simulated expert of `tether collect selector` overriding the task's selector.
        #[arg(long, value_delimiter = ',')]
        selectors: Vec<String>,
        /// The primitive the `expert` selector routes with (default: `route`, the learned
        /// one); e.g. `route_scripted` for the expert over the scripted insertion.
        #[arg(long, value_name = "PRIMITIVE", default_value = "route")]
        expert_route: String,
        /// When the `expert` selector grasps anew or perturbs.
        #[command(flatten)]
        patience: PatienceArgs,
        /// Trials per task and selector.
        #[arg(long, default_value_t = 10)]
        trials: u32,
        /// Seed of the first trial; trial k uses seed + k.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Directory for the records.
        #[arg(long)]
        out: PathBuf,
        /// Hardware backend (default: each task's `[backend]`, else `sim`). On a real arm the
        /// operator lays out the cell before each trial and judges each clip after it.
        #[arg(long)]
        backend: Option<String>,
        /// The backend's server (`[backend.NAME] url`), as for `tether run`.
        #[arg(long)]
        backend_url: Option<String>,
        /// Run every task's layout (its clips, cord and description) under the host tables of
        /// this task file instead of its own (limits, budgets, models, selector and primitive
        /// tables): e.g. the paper's setup of the default task on every layout.
        #[arg(long, value_name = "TASK")]
        host_tables: Option<PathBuf>,
    },
    /// Writes the four camera views of a task's episode: its start (after the cord has
    /// settled), or with --at any moment of the episode replayed from its seed.
    Render {
        /// The task file (TOML).
        task: PathBuf,
        /// Seed of the episode.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output directory for wrist45.png, wrist225.png, top.png, side.png (with --at:
        /// t<T>_<camera>.png).
        #[arg(long)]
        out: PathBuf,
        /// Moments of the episode (s on its clock, comma-separated; to the nearest 0.2 s):
        /// the episode is run as `tether run` runs it, recording every camera.
        #[arg(long, value_delimiter = ',')]
        at: Vec<f64>,
        /// Also write a picture of the whole replayed episode: the side and top cameras at
        /// every decision, labelled with the clip, the primitive and how it ended.
        #[arg(long)]
        strip: Option<PathBuf>,
        /// Selector of the replayed episode (default: the task's).
        #[arg(long)]
        selector: Option<String>,
        /// Models directory (default: the task's `models`).
        #[arg(long)]
        models: Option<PathBuf>,
    },
    /// Prints the JSON schema of task files, with the configuration tables of every loaded
    /// plugin (`configs/task.schema.json` is this, with the shipped plugins).
    Schema,
    /// Measures the learned route tick: encoder through ONNX Runtime (one call per camera vs
    /// one batched call), the head, the safety check; prints the figures.
    Bench {
        /// Models directory.
        #[arg(long, default_value = "models/route")]
        models: PathBuf,
        /// Timed iterations.
        #[arg(long, default_value_t = 50)]
        iters: u32,
        /// ONNX Runtime intra-op threads.
        #[arg(long, default_value_t = 2)]
        threads: usize,
        /// Also time these selectors' decisions side by side (e.g. learned,state_machine).
        #[arg(long, value_delimiter = ',')]
        selectors: Vec<String>,
        /// The task the selectors decide on.
        #[arg(long, default_value = "configs/tasks/three_clips_a.toml")]
        task: PathBuf,
    },
    /// Prints a task file with a clip layout sampled from the paper's distribution.
    SampleTask {
        /// Number of clips.
        #[arg(long)]
        clips: usize,
        /// Seed of the layout.
        #[arg(long)]
        seed: u64,
        /// Sample out of distribution (clip yaw 55-85 degrees instead of 0-45).
        #[arg(long)]
        ood: bool,
    },
}

#[derive(Subcommand)]
enum CollectWhat {
    /// Route demonstrations: successful insertions and recoveries, failures filtered out.
    Route {
        /// Successful demonstrations to record.
        #[arg(long)]
        episodes: usize,
        /// Dataset directory: a new one, or with --resume the one to continue.
        #[arg(long)]
        out: PathBuf,
        /// Continue the interrupted collection in --out (same options; --episodes is the
        /// total wanted): the result equals an uninterrupted run's.
        #[arg(long)]
        resume: bool,
        /// Seed of the first attempt.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Share of recovery demonstrations (the paper: about 600 of 1400).
        #[arg(long, default_value_t = tether_cable::collect::RECOVERY_FRACTION)]
        recovery_fraction: f64,
        /// Lay the cord exactly as the nominal shape every time instead of anew each
        /// demonstration.
        #[arg(long)]
        fixed_cord: bool,
        /// How the demonstrations look: drawn anew per demonstration (light, colours, sensor
        /// noise, camera mounts), the simulator's nominal look, or drawn with the cameras at
        /// their nominal mounts.
        #[arg(long, value_enum, default_value_t = LookArg::Randomised)]
        look: LookArg,
        /// Record on single-clip scenes (one clip, the cord's fixed end 40 cm away, grasped
        /// near the clip) instead of the paper's: each clip of sampled layouts in turn, the
        /// clips before it routed and the cord picked up at its marker by the real primitives.
        #[arg(long)]
        single_clip: bool,
        /// Clips per sampled layout.
        #[arg(long, default_value_t = 3, conflicts_with = "single_clip")]
        clips: usize,
        /// Task file whose host tables (limits, primitive tables) the layout scenes use; its
        /// clips are replaced by each scene's sampled layout. Default: the host's defaults,
        /// with `pickup` carrying the cord to the route start.
        #[arg(long, conflicts_with = "single_clip")]
        task: Option<PathBuf>,
        /// Threads running attempts at once (the dataset is the same for any number; each
        /// thread loads its own copy of the models).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=64))]
        jobs: u16,
        /// Also record takeovers: the task's `route` primitive on these models (a learned
        /// route) runs from the start for 4-40 ticks, then the teacher takes over from where
        /// it left the arm; only the teacher's new try is for training (DAgger's relabelling
        /// of the learner's own states). Layout scenes only.
        #[arg(long, value_name = "MODELS", conflicts_with = "single_clip")]
        takeover: Option<PathBuf>,
        /// When the demonstrator hooks the cord into the slot: only where the cord meets it
        /// steeply (aim more than 5 mm off the axis), or on every try (pressed at least 6 mm to
        /// the side away from the cord, then swept back past the axis).
        #[arg(long, value_enum, default_value_t = HookArg::Steep)]
        hook: HookArg,
        /// Where the demonstrator's first try presses past the clip (m, before a few mm of
        /// jitter): closer than the default makes up for a learned route that presses further
        /// out than its teacher (docs/experiments.md, session 39).
        #[arg(long, default_value_t = tether_cable::demonstrator::PRESS_X, value_name = "M")]
        press_x: f64,
        /// How much closer to the clip each retry presses (m).
        #[arg(long, default_value_t = tether_cable::demonstrator::RETRY_CLOSER, value_name = "M")]
        retry_closer: f64,
        /// How close to its 3 mm depth the press comes before the draw begins (m): tighter
        /// than the default, the demonstrations begin every draw at the table, not anywhere
        /// 3-8 mm over it (docs/experiments.md, session 39).
        #[arg(long, default_value_t = tether_cable::demonstrator::ARRIVED, value_name = "M")]
        press_within: f64,
        /// Small moves the demonstrator makes about the end of a draw that left the cord out,
        /// before it lifts and tries again (0 to 10): 0 takes the blend of wiggling at the table
        /// and lifting out of its labels (docs/experiments.md, session 40).
        #[arg(long, default_value_t = tether_cable::demonstrator::WIGGLES, value_name = "N")]
        wiggles: usize,
        /// Share of all demonstrations that are takeovers (with --takeover); --recovery-fraction
        /// is then the share of recoveries among the rest.
        #[arg(long, default_value_t = 0.3, requires = "takeover")]
        takeover_fraction: f64,
        /// Where the teacher takes over (with --takeover): after 4-40 ticks, lifting first (not
        /// for training), or as the learned route begins to press (below 2 cm over the clip),
        /// applying its aim rule from the learner's own position, every step for training.
        #[arg(long, value_enum, default_value_t = HandoverArg::Ticks, requires = "takeover")]
        takeover_at: HandoverArg,
    },
    /// High-level demonstrations: a simulated expert that sees the truth triggers one
    /// primitive at a time on layouts of the paper's distribution; writes OUT/selector (one
    /// row per decision, with 3-5 relabelled frames before it) and OUT/flat (every 5 Hz step).
    Selector {
        /// Successful episodes to record (the paper: about 250).
        #[arg(long)]
        episodes: usize,
        /// Directory for the two datasets (must not exist or be empty; with --resume, the one
        /// to continue).
        #[arg(long)]
        out: PathBuf,
        /// Continue the interrupted collection in --out (same options; --episodes is the
        /// total wanted): the result equals an uninterrupted run's.
        #[arg(long)]
        resume: bool,
        /// Seed of the first attempt.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Clip counts drawn per episode, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "1,2,3")]
        clips: Vec<usize>,
        /// Task file whose host tables (limits, budgets, primitive tables, models) every
        /// episode uses; its clips are replaced by each episode's sampled layout.
        #[arg(long, default_value = "configs/tasks/three_clips_a.toml")]
        task: PathBuf,
        /// Models directory (default: the task's `models`).
        #[arg(long)]
        models: Option<PathBuf>,
        /// The primitive the expert routes with.
        #[arg(long, default_value = "route")]
        route: String,
        /// When the expert grasps anew or perturbs.
        #[command(flatten)]
        patience: PatienceArgs,
        /// Threads running attempts at once (the dataset is the same for any number; each
        /// thread loads its own copy of the models).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=64))]
        jobs: u16,
        /// Also write the decisions of episodes not routed through every clip to the selector
        /// dataset, flagged `tether/success = false` in its episode metadata (the flat dataset
        /// keeps routed episodes only; training reads them with --include-failed).
        #[arg(long)]
        keep_failed: bool,
    },
}

/// Log format on stderr.
#[derive(Clone, Copy, clap::ValueEnum)]
enum LogFormat {
    Pretty,
    Json,
}

fn main() -> ExitCode {
    let version = format!(
        "{} (skill ABI {})",
        env!("CARGO_PKG_VERSION"),
        tether_skill_api::ABI_VERSION
    );
    let matches = Cli::command().version(version).get_matches();
    let cli = match Cli::from_arg_matches(&matches) {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    let logs = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(filter);
    match cli.log {
        LogFormat::Pretty => logs.init(),
        LogFormat::Json => logs.json().init(),
    }
    let result = match &cli.command {
        Command::Plugins => return plugins(&cli.plugin_dir),
        Command::Check {
            task,
            models,
            backend,
            backend_url,
        } => check(
            &cli.plugin_dir,
            task,
            models.as_deref(),
            (backend.as_deref(), backend_url.as_deref()),
        ),
        Command::Run {
            task,
            selector,
            seed,
            json,
            record,
            operator,
            models,
            backend,
            backend_url,
        } => run(
            &cli.plugin_dir,
            task,
            selector.as_deref(),
            *seed,
            *json,
            record.as_deref(),
            *operator,
            models.as_deref(),
            (backend.as_deref(), backend_url.as_deref()),
        ),
        Command::SampleTask { clips, seed, ood } => sample(*clips, *seed, *ood),
        Command::Render {
            task,
            seed,
            out,
            at,
            strip,
            selector,
            models,
        } if !at.is_empty() || strip.is_some() => render_at(
            &cli.plugin_dir,
            task,
            *seed,
            out,
            (at, strip.as_deref()),
            selector.as_deref(),
            models.as_deref(),
        ),
        Command::Render {
            task, seed, out, ..
        } => render(task, *seed, out),
        Command::Schema => {
            let registry = Registry::discover(&cli.plugin_dir);
            print!(
                "{}",
                tether_runtime::task::schema_json(&registry, &tether_cable::cell::CABLE_ROUTING)
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Eval {
            single_clip: true,
            primitives,
            models,
            config,
            trials,
            seed,
            out,
            fixed_cord,
            substep_ms,
            look,
            ..
        } => single_clip(
            &cli.plugin_dir,
            primitives,
            models.as_deref(),
            config.as_deref(),
            (*trials, *seed),
            tether_cable::single_clip::Conditions {
                cord: cord_mode(*fixed_cord),
                substep: substep_ms.map(|ms| ms * 1e-3),
                look: (*look).into(),
            },
            out,
        ),
        Command::Eval {
            tasks,
            selectors,
            trials,
            seed,
            out,
            models,
            backend,
            backend_url,
            host_tables,
            substep_ms,
            expert_route,
            patience,
            ..
        } => eval(
            &cli.plugin_dir,
            tasks,
            (host_tables.as_deref(), *substep_ms),
            (selectors, expert_route, (*patience).into()),
            *trials,
            *seed,
            out,
            models.as_deref(),
            (backend.as_deref(), backend_url.as_deref()),
        ),
        Command::Collect {
            what:
                CollectWhat::Route {
                    episodes,
                    out,
                    resume,
                    seed,
                    recovery_fraction,
                    fixed_cord,
                    look,
                    single_clip,
                    clips,
                    task,
                    jobs,
                    takeover,
                    takeover_fraction,
                    takeover_at,
                    hook,
                    press_x,
                    retry_closer,
                    press_within,
                    wiggles,
                },
        } => collect(
            &cli.plugin_dir,
            RouteArgs {
                episodes: *episodes,
                seed: *seed,
                recovery_fraction: *recovery_fraction,
                cord: cord_mode(*fixed_cord),
                look: (*look).into(),
                layouts: (!*single_clip).then_some((task.as_deref(), *clips)),
                jobs: usize::from(*jobs),
                takeover: takeover
                    .as_deref()
                    .map(|m| (m, *takeover_fraction, (*takeover_at).into())),
                hook: (*hook).into(),
                knobs: tether_cable::demonstrator::Knobs {
                    press_x: *press_x,
                    retry_closer: *retry_closer,
                    press_within: *press_within,
                    wiggles: *wiggles,
                    ..Default::default()
                },
            },
            out,
            if *resume {
                tether_cable::collect::Output::Resume
            } else {
                tether_cable::collect::Output::New
            },
        ),
        Command::Collect {
            what:
                CollectWhat::Selector {
                    episodes,
                    out,
                    resume,
                    seed,
                    clips,
                    task,
                    models,
                    route,
                    patience,
                    jobs,
                    keep_failed,
                },
        } => collect_selector(
            &cli.plugin_dir,
            tether_cable::collect_selector::Options {
                episodes: *episodes,
                seed: *seed,
                clips: clips.clone(),
                template: task.clone(),
                roles: tether_cable::expert::Roles {
                    route: route.clone(),
                    ..Default::default()
                },
                patience: (*patience).into(),
                jobs: usize::from(*jobs),
                keep_failed: *keep_failed,
            },
            out,
            if *resume {
                tether_cable::collect::Output::Resume
            } else {
                tether_cable::collect::Output::New
            },
            models.as_deref(),
        ),
        Command::Bench {
            models,
            iters,
            threads,
            selectors,
            task,
        } => bench(&cli.plugin_dir, models, *iters, *threads, selectors, task),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

/// ONNX Runtime threads per model: the two cores of the target machine.
const ORT_THREADS: usize = 2;

/// Loads the models of `dir`, saying which.
fn load_models(dir: &Path) -> anyhow::Result<Perception> {
    let p = Perception::load(dir, ORT_THREADS)?;
    eprintln!(
        "models: {} ({})",
        dir.display(),
        p.store().names().join(", ")
    );
    Ok(p)
}

/// The models of a task: `--models` first, then the task file's `models`; refused when a
/// selector head names a primitive no loaded plugin provides.
fn task_models(
    registry: &Registry,
    task: &Task,
    flag: Option<&Path>,
) -> anyhow::Result<Option<Perception>> {
    let Some(dir) = flag.map(Path::to_path_buf).or_else(|| task.models_dir()) else {
        return Ok(None);
    };
    let p = load_models(&dir)?;
    let problems = tether_runtime::scheduler::check_models(registry, &p);
    anyhow::ensure!(problems.is_empty(), "{}", problems.join("\n"));
    Ok(Some(p))
}

fn progress(total: u64, what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(total);
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{{bar:40}} {{pos}}/{{len}} {what}, {{elapsed}} elapsed, ETA {{eta}}  {{msg}}"
        ))
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}

fn cord_mode(fixed: bool) -> tether_cable::single_clip::CordMode {
    if fixed {
        tether_cable::single_clip::CordMode::Fixed
    } else {
        tether_cable::single_clip::CordMode::Laid
    }
}

/// `--look`: how simulated scenes look.
#[derive(Clone, Copy, clap::ValueEnum)]
enum LookArg {
    /// Light, colours, sensor noise and camera mounts drawn anew each time.
    Randomised,
    /// The simulator's nominal look every time.
    Nominal,
    /// Light, colours and noise drawn anew, cameras at their nominal mounts.
    FixedMounts,
}

impl From<LookArg> for tether_cable::single_clip::Look {
    fn from(l: LookArg) -> Self {
        match l {
            LookArg::Randomised => Self::Randomised,
            LookArg::Nominal => Self::Nominal,
            LookArg::FixedMounts => Self::FixedMounts,
        }
    }
}

/// `--hook`: when the route demonstrator hooks the cord.
#[derive(Clone, Copy, clap::ValueEnum)]
enum HookArg {
    /// Only where the cord meets the slot steeply.
    Steep,
    /// On every try.
    Always,
}

/// `--takeover-at`: where the teacher takes over from the learned route.
#[derive(Clone, Copy, clap::ValueEnum)]
enum HandoverArg {
    /// After 4-40 ticks.
    Ticks,
    /// As it begins to press.
    Press,
}

impl From<HandoverArg> for tether_cable::collect::Handover {
    fn from(h: HandoverArg) -> Self {
        match h {
            HandoverArg::Ticks => Self::Ticks,
            HandoverArg::Press => Self::Press,
        }
    }
}

/// How many failures the simulated expert takes before it changes what it tries.
#[derive(clap::Args, Debug, Clone, Copy)]
struct PatienceArgs {
    /// Failed routes in a row after which the expert grasps the cord anew.
    #[arg(long, default_value_t = tether_cable::expert::REGRASP_AFTER, value_name = "N",
          value_parser = clap::value_parser!(u32).range(1..))]
    regrasp_after: u32,
    /// Failed routes since its last perturb after which the expert perturbs the cord.
    #[arg(long, default_value_t = tether_cable::expert::PERTURB_AFTER_ROUTES, value_name = "N",
          value_parser = clap::value_parser!(u32).range(1..))]
    perturb_after_routes: u32,
    /// Failed pickups in a row after which the expert perturbs the cord.
    #[arg(long, default_value_t = tether_cable::expert::PERTURB_AFTER_PICKUPS, value_name = "N",
          value_parser = clap::value_parser!(u32).range(1..))]
    perturb_after_pickups: u32,
}

impl From<PatienceArgs> for tether_cable::expert::Patience {
    fn from(a: PatienceArgs) -> Self {
        Self {
            regrasp_after: a.regrasp_after,
            perturb_after_routes: a.perturb_after_routes,
            perturb_after_pickups: a.perturb_after_pickups,
        }
    }
}

impl From<HookArg> for tether_cable::demonstrator::Hook {
    fn from(h: HookArg) -> Self {
        match h {
            HookArg::Steep => Self::Steep,
            HookArg::Always => Self::Always,
        }
    }
}

/// Refuses an expert whose primitives some loaded plugin does not provide, naming the first.
fn expert_primitives_loaded(
    registry: &Registry,
    roles: &tether_cable::expert::Roles,
) -> anyhow::Result<()> {
    for name in roles.vocabulary() {
        anyhow::ensure!(
            registry.primitives.contains_key(name),
            "the expert triggers {name:?}, which no loaded plugin provides (tether plugins lists them)"
        );
    }
    Ok(())
}

fn collect_selector(
    dirs: &[PathBuf],
    options: tether_cable::collect_selector::Options,
    out: &Path,
    output: tether_cable::collect::Output,
    models: Option<&Path>,
) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(options.episodes > 0, "--episodes must be at least 1");
    anyhow::ensure!(
        !options.clips.is_empty() && options.clips.iter().all(|n| (1..=4).contains(n)),
        "--clips {:?}: use clip counts from 1 to 4",
        options.clips
    );
    let template = tether_cable::cell::load(&options.template)?;
    let registry = Registry::discover(dirs);
    for p in &registry.problems {
        tracing::warn!("{p}");
    }
    expert_primitives_loaded(&registry, &options.roles)?;
    // One copy of the models per thread: episodes running at once do not share sessions.
    let mut perceptions: Vec<Perception> = task_models(&registry, &template, models)?
        .into_iter()
        .collect();
    if let Some(dir) = models
        .map(Path::to_path_buf)
        .or_else(|| template.models_dir())
    {
        while !perceptions.is_empty() && perceptions.len() < options.jobs {
            perceptions.push(Perception::load(&dir, ORT_THREADS)?);
        }
    }
    let bar = progress(options.episodes as u64, "episodes");
    let report = tether_cable::collect_selector::collect_selector(
        &registry,
        &perceptions,
        out,
        &options,
        output,
        |r| {
            bar.set_position(r.episodes as u64);
            bar.set_message(format!("{} attempts, dropped {:?}", r.attempts, r.dropped));
        },
    )?;
    bar.finish_and_clear();
    println!(
        "{}: {} episodes ({:?} by clips) in {} attempts, dropped {:?}{}; {} decision rows (labels {:?}), {} steps at 5 Hz",
        out.display(),
        report.episodes,
        report.by_clips,
        report.attempts,
        report.dropped,
        if options.keep_failed {
            format!(" ({} of them kept in the selector dataset)", report.kept_failed)
        } else {
            String::new()
        },
        report.decision_rows,
        report.labels,
        report.flat_steps
    );
    std::fs::write(
        out.join("collect_report.json"),
        serde_json::to_string_pretty(&report)?,
    )?;
    Ok(ExitCode::SUCCESS)
}

/// `tether collect route`'s options.
struct RouteArgs<'a> {
    episodes: usize,
    seed: u64,
    recovery_fraction: f64,
    cord: tether_cable::single_clip::CordMode,
    look: tether_cable::single_clip::Look,
    /// The template task (if not the defaults) and clip count of layout scenes; `None` for
    /// single-clip scenes.
    layouts: Option<(Option<&'a Path>, usize)>,
    /// Threads running attempts.
    jobs: usize,
    /// The learned route's models, the share of takeover demonstrations and where they hand
    /// over.
    takeover: Option<(&'a Path, f64, tether_cable::collect::Handover)>,
    /// When the demonstrator hooks.
    hook: tether_cable::demonstrator::Hook,
    /// Its press (where, how much closer each retry, how close to its depth before the draw)
    /// and its wiggles after a failed draw.
    knobs: tether_cable::demonstrator::Knobs,
}

fn collect(
    dirs: &[PathBuf],
    args: RouteArgs<'_>,
    out: &Path,
    output: tether_cable::collect::Output,
) -> anyhow::Result<ExitCode> {
    use tether_cable::collect::{RouteOptions, Scenes};
    let RouteArgs {
        episodes,
        seed,
        recovery_fraction,
        cord,
        look,
        layouts,
        jobs,
        takeover,
        hook,
        knobs,
    } = args;
    anyhow::ensure!(episodes > 0, "--episodes must be at least 1");
    anyhow::ensure!(
        (0.0..=1.0).contains(&recovery_fraction),
        "--recovery-fraction {recovery_fraction}: must be between 0 and 1"
    );
    let registry = Registry::discover(dirs);
    let scenes = match layouts {
        None => Scenes::SingleClip,
        Some((template, clips)) => {
            anyhow::ensure!(
                (1..=tether_cable::cell::MAX_CLIPS).contains(&clips),
                "--clips {clips}: use 1 to {}",
                tether_cable::cell::MAX_CLIPS
            );
            anyhow::ensure!(
                cord == tether_cable::single_clip::CordMode::Laid,
                "--fixed-cord is for --single-clip scenes; layouts lay the cord as episodes do"
            );
            // The template must be a valid task, and the primitives staging runs must exist.
            if let Some(t) = template {
                tether_cable::cell::load(t)?;
            }
            for name in ["pickup", "go_next"] {
                anyhow::ensure!(
                    registry.primitives.contains_key(name),
                    "staging layout scenes needs the `{name}` primitive, which no loaded plugin provides; `tether plugins` lists them (or use --single-clip)"
                );
            }
            Scenes::Layouts {
                registry: &registry,
                template,
                clips,
            }
        }
    };
    // One copy of the learned route's models per thread, as `collect selector` loads them.
    let mut perceptions = Vec::new();
    if let Some((models, fraction, _)) = takeover {
        anyhow::ensure!(
            (0.0..=1.0).contains(&fraction),
            "--takeover-fraction {fraction}: must be between 0 and 1"
        );
        anyhow::ensure!(
            registry.primitives.contains_key("route"),
            "--takeover runs the `route` primitive, which no loaded plugin provides; `tether plugins` lists them"
        );
        for _ in 0..jobs.max(1) {
            perceptions.push(Perception::load(models, ORT_THREADS)?);
        }
    }
    let bar = progress(episodes as u64, "demonstrations");
    let options = RouteOptions {
        episodes,
        seed,
        recovery_fraction,
        cord,
        look,
        scenes,
        jobs,
        takeover: takeover.map(|(models, fraction, at)| tether_cable::collect::Takeover {
            fraction,
            at,
            models,
            perceptions: &perceptions,
        }),
        hook,
        knobs,
    };
    let report = tether_cable::collect::collect_route(out, output, &options, |r| {
        bar.set_position(r.episodes as u64);
        let takeovers = match takeover {
            Some(_) => format!(", takeover {}/{}", r.takeover.1, r.takeover.0),
            None => String::new(),
        };
        bar.set_message(format!(
            "kept: insertion {}/{}, recovery {}/{}{takeovers}",
            r.insertion.1, r.insertion.0, r.recovery.1, r.recovery.0
        ));
    })?;
    bar.finish_and_clear();
    let by_clip: Vec<String> = report
        .by_clip
        .iter()
        .enumerate()
        .map(|(i, (tried, kept))| format!("clip {i} {kept}/{tried}"))
        .collect();
    let takeovers = if takeover.is_some() {
        format!(
            ", takeover {}/{} (the learned route routed {} more itself)",
            report.takeover.1, report.takeover.0, report.learner_routed
        )
    } else {
        String::new()
    };
    println!(
        "{}: {} episodes, {} steps; kept insertion {}/{}, recovery {}/{}{takeovers} (failures filtered out); by clip: {}; scenes not staged: {}",
        out.display(),
        report.episodes,
        report.frames,
        report.insertion.1,
        report.insertion.0,
        report.recovery.1,
        report.recovery.0,
        by_clip.join(", "),
        report.staging_missed
    );
    Ok(ExitCode::SUCCESS)
}

fn single_clip(
    dirs: &[PathBuf],
    primitives: &[String],
    models: Option<&Path>,
    config: Option<&Path>,
    (trials, seed): (u32, u64),
    conditions: tether_cable::single_clip::Conditions,
    out: &Path,
) -> anyhow::Result<ExitCode> {
    use tether_cable::single_clip::{clip_positions, evaluate, summarise, table};
    if let Some(h) = conditions.substep {
        anyhow::ensure!(
            h.is_finite() && (1e-6..=1e-3).contains(&h),
            "--substep-ms {}: use 0.001 to 1 ms",
            h * 1e3
        );
    }
    let registry = Registry::discover(dirs);
    for p in &registry.problems {
        tracing::warn!("{p}");
    }
    let config: toml::Table = match config {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
            toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?
        }
        None => toml::Table::new(),
    };
    let default_models = PathBuf::from("models/route");
    let dir = models
        .map(Path::to_path_buf)
        .or_else(|| default_models.is_dir().then_some(default_models));
    let perception = dir.as_deref().map(load_models).transpose()?;
    let positions = clip_positions(seed, 5);
    let bar = progress(primitives.len() as u64 * 10 * trials as u64, "trials");
    let results = evaluate(
        &registry,
        primitives,
        &config,
        perception.as_ref(),
        &positions,
        trials,
        seed,
        conditions,
        |t| {
            bar.set_message(format!(
                "{} {} position {}",
                t.primitive, t.shape, t.position
            ));
            bar.inc(1);
        },
    )?;
    bar.finish_and_clear();
    let rows = summarise(&results);
    print!("{}", table(&rows));
    std::fs::create_dir_all(out)?;
    let mut w = csv::Writer::from_path(out.join("single_clip.csv"))?;
    for r in rows.iter().filter(|r| r.shape != "overall") {
        w.serialize(r)?;
    }
    w.flush()?;
    let mut w = csv::Writer::from_path(out.join("single_clip_trials.csv"))?;
    for t in &results {
        w.serialize(t)?;
    }
    w.flush()?;
    std::fs::write(
        out.join("single_clip.json"),
        serde_json::to_string_pretty(&serde_json::json!({
            "seed": seed,
            "trials_per_position_and_shape": trials,
            "ticks": tether_cable::single_clip::TICKS,
            "cord": conditions.cord,
            "substep": conditions.substep.unwrap_or(tether_sim::SolverParams::default().substep),
            "models": dir,
            "positions": positions.iter().map(|c| [c.x, c.y, c.yaw.to_degrees()]).collect::<Vec<_>>(),
            "summary": rows,
            "trials": results,
        }))?,
    )?;
    println!("records: {}", out.display());
    Ok(ExitCode::SUCCESS)
}

fn bench(
    dirs: &[PathBuf],
    models: &Path,
    iters: u32,
    threads: usize,
    selectors: &[String],
    task: &Path,
) -> anyhow::Result<ExitCode> {
    let report = tether_cable::bench::route_tick(models, iters, threads)?;
    print!("{report}");
    if !selectors.is_empty() {
        let task = tether_cable::cell::load(task)?;
        let registry = Registry::discover(dirs);
        let report = tether_cable::bench::selector_decisions(
            &registry, &task, selectors, models, iters, threads,
        )
        .map_err(|e| anyhow::anyhow!("{e}"))?;
        print!("{report}");
    }
    Ok(ExitCode::SUCCESS)
}

#[allow(clippy::too_many_arguments)]
fn eval(
    dirs: &[PathBuf],
    paths: &[PathBuf],
    (host_tables, substep_ms): (Option<&Path>, Option<f64>),
    (selectors, expert_route, patience): (&[String], &str, tether_cable::expert::Patience),
    trials: u32,
    seed: u64,
    out: &std::path::Path,
    models: Option<&Path>,
    (backend, backend_url): (Option<&str>, Option<&str>),
) -> anyhow::Result<ExitCode> {
    use tether_runtime::eval::{
        evaluate, summarise, summarise_by_clips, summarise_primitives, table, table_by_clips,
        table_primitives, write_records,
    };
    let load = |p: &PathBuf| -> anyhow::Result<Task> {
        let layout = tether_cable::cell::load(p)?;
        let mut task = match host_tables {
            Some(host) => tether_cable::cell::with_layout(host, &layout.text, &layout.name)?,
            None => layout,
        };
        if let Some(ms) = substep_ms {
            tether_cable::cell::set_substep_ms(&mut task, ms);
            // Checked as the file's own table would be.
            tether_cable::cell::tables(&task)?;
        }
        set_backend_url(&mut task, backend, backend_url)?;
        Ok(task)
    };
    let tasks = paths.iter().map(load).collect::<anyhow::Result<Vec<_>>>()?;
    // The simulated expert (the one `tether collect selector` records) may be named as a
    // selector: the upper bound its demonstrations allow.
    let roles = tether_cable::expert::Roles {
        route: expert_route.to_string(),
        ..Default::default()
    };
    let make_expert = || -> Box<dyn tether_runtime::scheduler::Oracle> {
        Box::new(tether_cable::expert::Expert::new(roles.clone()).with_patience(patience))
    };
    let operators = [tether_runtime::eval::Operator {
        name: "expert",
        make: &make_expert,
    }];
    let registry = Registry::discover(dirs);
    for p in &registry.problems {
        tracing::warn!("{p}");
    }
    if selectors.iter().any(|s| s == "expert") {
        expert_primitives_loaded(&registry, &roles)?;
    }
    let mut rows = Vec::new();
    let groups: Vec<(Task, Vec<String>)> = tasks
        .into_iter()
        .map(|t| {
            let s = if selectors.is_empty() {
                vec![t.file.selector.name.clone()]
            } else {
                selectors.to_vec()
            };
            (t, s)
        })
        .collect();
    let total: u64 = groups
        .iter()
        .map(|(_, s)| s.len() as u64 * trials as u64)
        .sum();
    // Ctrl-C ends the trial at its next decision (the arm stops) and the evaluation after it,
    // with the tables and records of the trials that ran; a second Ctrl-C quits at once.
    on_ctrl_c("stopping the arm and the evaluation")?;
    // A real arm has no truth: its operator lays out the cell before each trial and judges
    // each clip after it (the simulator asks nothing).
    let (op, _op_thread) = tether_runtime::record::terminal_operator(false);
    let bar = progress(total, "trials");
    for (task, sels) in &groups {
        if tether_runtime::estop::requested() {
            break;
        }
        let perception = task_models(&registry, task, models)?;
        rows.extend(evaluate(
            &registry,
            std::slice::from_ref(task),
            sels,
            trials,
            seed,
            tether_runtime::eval::Setup {
                operators: &operators,
                perception: perception.as_ref(),
                backend,
                classify: Some(tether_cable::verdict::classify),
                operator: Some(&op),
            },
            |r| {
                bar.set_message(format!("{} {}", r.task, r.selector));
                bar.inc(1);
            },
        )?);
    }
    bar.finish_and_clear();
    if tether_runtime::estop::requested() {
        eprintln!(
            "tether: the operator stopped the evaluation after {} of {total} trial(s); the tables count those",
            rows.len()
        );
    }
    let summary = summarise(&rows);
    print!("{}", table(&summary));
    let by_clips = summarise_by_clips(&rows);
    if by_clips.len() < summary.len() {
        print!(
            "\nby clip count (all tasks with that many clips)\n{}",
            table_by_clips(&by_clips)
        );
        for r in by_clips.iter().filter(|r| !r.failures.is_empty()) {
            println!(
                "  {} clip(s), {}: failures {} (at {})",
                r.clips, r.selector, r.failures, r.failed_at
            );
        }
    }
    let primitives = summarise_primitives(&rows);
    if primitives.iter().any(|p| p.achieved > 0) {
        print!(
            "\nclip routed when the primitive ended (routed/runs), by the primitive before it on the clip\n{}",
            table_primitives(&primitives)
        );
    }
    write_records(out, &rows)?;
    println!("records: {}", out.display());
    Ok(ExitCode::SUCCESS)
}

fn render(path: &std::path::Path, seed: u64, out: &std::path::Path) -> anyhow::Result<ExitCode> {
    let task = tether_cable::cell::load(path)?;
    let mut ctx = tether_runtime::backends::context(&task, seed, Some("sim"))?;
    let sim = ctx
        .backend_as_mut::<tether_cable::sim_backend::SimHardware>()
        .ok_or_else(|| anyhow::anyhow!("rendering needs the simulator backend"))?
        .sim_mut();
    std::fs::create_dir_all(out)?;
    for id in tether_sim::CameraId::ALL {
        let file = out.join(format!("{}.png", id.name()));
        sim.render(id).save_png(&file)?;
        println!("{}", file.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn render_at(
    dirs: &[PathBuf],
    path: &Path,
    seed: u64,
    out: &Path,
    (at, strip): (&[f64], Option<&Path>),
    selector: Option<&str>,
    models: Option<&Path>,
) -> anyhow::Result<ExitCode> {
    for t in at {
        anyhow::ensure!(
            t.is_finite() && *t >= 0.0,
            "--at {t}: give seconds from the episode's start, >= 0"
        );
    }
    let task = tether_cable::cell::load(path)?;
    let registry = Registry::discover(dirs);
    for p in &registry.problems {
        tracing::warn!("{p}");
    }
    let perception = task_models(&registry, &task, models)?;
    let selector = selector.unwrap_or(&task.file.selector.name).to_string();
    let replay =
        tether_cable::replay::replay(&registry, &task, &selector, seed, perception.as_ref())
            .map_err(|e| anyhow::anyhow!("{}: replaying seed {seed}: {e}", path.display()))?;
    let r = &replay.result;
    println!(
        "episode: {} seed {seed} with {selector}, {:.1} s, {}, state digest {}",
        task.name,
        r.duration,
        if r.success { "routed" } else { "not routed" },
        r.state_digest.as_deref().unwrap_or("-")
    );
    std::fs::create_dir_all(out)?;
    for &t in at {
        let frame = replay.at(t).ok_or_else(|| {
            anyhow::anyhow!(
                "--at {t}: the episode lasted {:.1} s; pick a moment inside it",
                r.duration
            )
        })?;
        for (camera, image) in replay.cameras.iter().zip(&frame.images) {
            let file = out.join(format!("t{:.1}_{camera}.png", frame.time));
            let img = tether_sim::Image {
                width: image.width as usize,
                height: image.height as usize,
                data: image.data.clone(),
            };
            img.save_png(&file)?;
            println!("{}", file.display());
        }
    }
    if let Some(file) = strip {
        replay.strip(8).save_png(file)?;
        println!("{}", file.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn sample(clips: usize, seed: u64, ood: bool) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(
        (1..=4).contains(&clips),
        "--clips {clips}: the layout has room for 1 to 4 clips"
    );
    // Editors that read taplo's directive validate the file against the committed schema.
    println!("#:schema ../task.schema.json");
    print!("{}", tether_cable::cell::sample_task(clips, seed, ood)?);
    Ok(ExitCode::SUCCESS)
}

fn check(
    dirs: &[PathBuf],
    path: &std::path::Path,
    models: Option<&Path>,
    (backend, backend_url): (Option<&str>, Option<&str>),
) -> anyhow::Result<ExitCode> {
    let mut task = tether_cable::cell::load(path)?;
    set_backend_url(&mut task, backend, backend_url)?;
    tether_cable::cell::scene(&task, 0)?;
    let registry = Registry::discover(dirs);
    for p in &registry.problems {
        tracing::warn!("{p}");
    }
    let mut problems = tether_runtime::scheduler::check_plugins(
        &registry,
        &task,
        &task.file.selector.name,
        &task.selector_config(&task.file.selector.name),
    );
    let perception = match task_models(&registry, &task, models) {
        Ok(p) => p,
        Err(e) => {
            problems.push(format!("{e:#}"));
            None
        }
    };
    if !problems.is_empty() {
        for p in &problems {
            eprintln!("error: {p}");
        }
        return Ok(ExitCode::from(2));
    }
    let f = &task.file;
    let cell = tether_cable::cell::tables(&task)?;
    println!(
        "{}: {} clip(s), selector {}",
        path.display(),
        cell.clips.len(),
        f.selector.name
    );
    for (i, c) in cell.clips.iter().enumerate() {
        println!(
            "  clip {i}: ({:.3}, {:.3}) m, yaw {:.1} deg, marker {:?}",
            c.x, c.y, c.yaw_deg, c.marker
        );
    }
    println!("  budgets: {:?}", f.budgets);
    let others: Vec<&str> = f
        .selectors
        .keys()
        .map(String::as_str)
        .filter(|n| *n != f.selector.name)
        .collect();
    let others = if others.is_empty() {
        String::new()
    } else {
        format!(" (and {})", others.join(", "))
    };
    println!(
        "  plugins: selector {}{others} and {} configured primitive(s) built with their tables",
        f.selector.name,
        f.primitives.len()
    );
    if let Some(p) = perception {
        println!(
            "  models: {} (every head's cameras encoded, every selector vocabulary loaded)",
            p.store().names().join(", ")
        );
    }
    let named = backend.or(task.file.backend.name.as_deref());
    if named.is_some() || backend_url.is_some() {
        let name = named.unwrap_or(task.backend_name()).to_string();
        if let Err(e) = check_backend(&task, &name) {
            eprintln!("error: {e:#}");
            return Ok(ExitCode::from(2));
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Opens the backend `name` for `task` and reads it without moving it: where the TCP is
/// against the workspace box and one frame of every camera.
fn check_backend(task: &tether_runtime::task::Task, name: &str) -> anyhow::Result<()> {
    let mut b = tether_runtime::backends::open(name, task, 0)?;
    let p = b.tcp_pose();
    let inside = tether_runtime::safety::check_target(p.position, &task.file.workspace).is_ok();
    println!(
        "  backend {name}: TCP at ({:.3}, {:.3}, {:.3}) m, yaw {:.1} deg, {} the workspace box; fingers {}",
        p.position[0],
        p.position[1],
        p.position[2],
        p.yaw().to_degrees(),
        if inside { "inside" } else { "OUTSIDE" },
        if b.holding() { "holding" } else { "empty" },
    );
    for cam in b.cameras() {
        let img = b
            .capture(&cam)
            .map_err(|e| anyhow::anyhow!("backend {name}: camera {cam}: {e}"))?;
        println!("  camera {cam}: {}x{} frame", img.width, img.height);
    }
    anyhow::ensure!(
        inside,
        "backend {name}: the TCP is outside the task's workspace box {:?} - {:?}: move the arm \
         inside it (or fix [workspace] or the backend's task frame) before running",
        task.file.workspace.min,
        task.file.workspace.max
    );
    Ok(())
}

/// Makes Ctrl-C the operator's stop (`estop`), saying `what` it does; a second one quits.
fn on_ctrl_c(what: &'static str) -> anyhow::Result<()> {
    ctrlc::set_handler(move || {
        if tether_runtime::estop::requested() {
            std::process::exit(130);
        }
        tether_runtime::estop::request();
        eprintln!("tether: {what} (Ctrl-C again to quit at once)");
    })?;
    Ok(())
}

/// `--backend-url`: the `url` of the backend's settings table (`[backend.NAME] url`).
fn set_backend_url(
    task: &mut tether_runtime::task::Task,
    backend: Option<&str>,
    url: Option<&str>,
) -> anyhow::Result<()> {
    let Some(url) = url else { return Ok(()) };
    let name = backend.unwrap_or(task.backend_name()).to_string();
    task.file
        .backend
        .settings
        .entry(name)
        .or_insert_with(|| toml::Value::Table(toml::Table::new()))
        .as_table_mut()
        .ok_or_else(|| anyhow::anyhow!("{}: [backend] is not a table", task.path.display()))?
        .insert("url".into(), toml::Value::String(url.into()));
    Ok(())
}

#[allow(clippy::too_many_arguments)] // one per command-line option
fn run(
    dirs: &[PathBuf],
    path: &std::path::Path,
    selector: Option<&str>,
    seed: u64,
    json: bool,
    record: Option<&std::path::Path>,
    operator: bool,
    models: Option<&Path>,
    (backend, backend_url): (Option<&str>, Option<&str>),
) -> anyhow::Result<ExitCode> {
    let mut task = tether_cable::cell::load(path)?;
    set_backend_url(&mut task, backend, backend_url)?;
    // Ctrl-C: the arm stops (within one control period on a backend that streams, as the
    // Franka's does) and the episode ends and is recorded; a second Ctrl-C quits at once.
    on_ctrl_c("stopping the arm")?;
    let registry = Registry::discover(dirs);
    for p in &registry.problems {
        tracing::warn!("{p}");
    }
    let perception = task_models(&registry, &task, models)?;
    let mut ctx = tether_runtime::backends::context(&task, seed, backend)?
        .with_perception(perception.as_ref());
    let name = selector.unwrap_or(&task.file.selector.name).to_string();
    let config = task.selector_config(&name);
    let recorder = record
        .map(tether_runtime::record::Recorder::start)
        .transpose()?;
    // A real arm has no truth: its operator judges each clip once the episode is over.
    let op = (operator || ctx.judge().is_none())
        .then(|| tether_runtime::record::terminal_operator(operator));
    let mut hooks = Hooks {
        record: recorder.as_ref().map(|r| r.sender()),
        operator: op.as_ref().map(|(link, _)| link),
        classify: Some(tether_cable::verdict::classify),
        ..Default::default()
    };
    let result = run_episode(&registry, &task, &name, &config, seed, &mut ctx, &mut hooks)?;
    drop(hooks);
    if let Some(r) = recorder {
        for f in r.finish().map_err(anyhow::Error::msg)? {
            eprintln!("recorded {}", f.display());
        }
    }
    if json {
        println!("{}", serde_json::to_string(&result)?);
    } else {
        let primitives: Vec<&str> = result.primitives.iter().map(|p| p.name.as_str()).collect();
        println!(
            "{} {} seed {}: {} ({}) routed {:?}; primitives {}",
            result.task,
            result.selector,
            result.seed,
            if result.success { "SUCCESS" } else { "FAILURE" },
            result.failure_class.map_or("-", |c| c.as_str()),
            result.routed,
            primitives.join(" ")
        );
        if let Some(d) = &result.failure_detail {
            println!("  {d}");
        }
    }
    Ok(run_exit_code(&result))
}

/// `tether run`'s exit status: 0 the episode succeeded, 1 it ran and failed, 3 a plugin
/// ended it (an error, a panic, or the watchdog); 2 is any error before it could run.
fn run_exit_code(result: &tether_runtime::outcome::EpisodeResult) -> ExitCode {
    use tether_runtime::outcome::FailureClass;
    match result.failure_class {
        None if result.success => ExitCode::SUCCESS,
        Some(FailureClass::PluginError | FailureClass::PluginTimeout) => ExitCode::from(3),
        _ => ExitCode::from(1),
    }
}

fn plugins(dirs: &[PathBuf]) -> ExitCode {
    let reg = Registry::discover(dirs);
    println!("skill ABI {}", tether_skill_api::ABI_VERSION);
    for lib in &reg.libraries {
        println!("library {} (ABI {})", lib.path.display(), lib.abi_version);
    }
    for (name, p) in &reg.primitives {
        println!(
            "primitive {name:<16} {}  [{}]",
            p.entry.description(),
            p.library.display()
        );
    }
    for (name, s) in &reg.selectors {
        println!(
            "selector  {name:<16} {}  [{}]",
            s.entry.description(),
            s.library.display()
        );
    }
    for problem in &reg.problems {
        eprintln!("skipped: {problem}");
    }
    ExitCode::SUCCESS
}
