//! The `tether` command line.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use tether_runtime::backend::SimBackend;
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
    /// Checks a task file and prints what it describes.
    Check {
        /// The task file (TOML).
        task: PathBuf,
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
        /// Put every decision to the operator at the terminal (accept, override, stop).
        #[arg(long)]
        operator: bool,
    },
    /// Runs seeded trials of tasks with selectors; prints a success table and writes
    /// summary.csv, trials.csv (and .json) to --out.
    Eval {
        /// Task files.
        #[arg(required = true)]
        tasks: Vec<PathBuf>,
        /// Selectors to compare, comma-separated (default: each task's own).
        #[arg(long, value_delimiter = ',')]
        selectors: Vec<String>,
        /// Trials per task and selector.
        #[arg(long, default_value_t = 10)]
        trials: u32,
        /// Seed of the first trial; trial k uses seed + k.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Directory for the records.
        #[arg(long)]
        out: PathBuf,
    },
    /// Writes the four camera views of a task's episode start (after the cord has settled).
    Render {
        /// The task file (TOML).
        task: PathBuf,
        /// Seed of the episode.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output directory for wrist45.png, wrist225.png, top.png, side.png.
        #[arg(long)]
        out: PathBuf,
    },
    /// Prints the JSON schema of task files.
    Schema,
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
        Command::Check { task } => check(task),
        Command::Run {
            task,
            selector,
            seed,
            json,
            record,
            operator,
        } => run(
            &cli.plugin_dir,
            task,
            selector.as_deref(),
            *seed,
            *json,
            record.as_deref(),
            *operator,
        ),
        Command::SampleTask { clips, seed, ood } => sample(*clips, *seed, *ood),
        Command::Render { task, seed, out } => render(task, *seed, out),
        Command::Schema => {
            print!("{}", tether_runtime::task::schema_json());
            Ok(ExitCode::SUCCESS)
        }
        Command::Eval {
            tasks,
            selectors,
            trials,
            seed,
            out,
        } => eval(&cli.plugin_dir, tasks, selectors, *trials, *seed, out),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn eval(
    dirs: &[PathBuf],
    paths: &[PathBuf],
    selectors: &[String],
    trials: u32,
    seed: u64,
    out: &std::path::Path,
) -> anyhow::Result<ExitCode> {
    use tether_runtime::eval::{evaluate, summarise, table, write_records};
    let tasks = paths
        .iter()
        .map(|p| Task::load(p))
        .collect::<Result<Vec<_>, _>>()?;
    let registry = Registry::discover(dirs);
    for p in &registry.problems {
        tracing::warn!("{p}");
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
    let bar = indicatif::ProgressBar::new(total);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} trials, {elapsed} elapsed, ETA {eta}  {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    for (task, sels) in &groups {
        rows.extend(evaluate(
            &registry,
            std::slice::from_ref(task),
            sels,
            trials,
            seed,
            |r| {
                bar.set_message(format!("{} {}", r.task, r.selector));
                bar.inc(1);
            },
        )?);
    }
    bar.finish_and_clear();
    let summary = summarise(&rows);
    print!("{}", table(&summary));
    write_records(out, &rows)?;
    println!("records: {}", out.display());
    Ok(ExitCode::SUCCESS)
}

fn render(path: &std::path::Path, seed: u64, out: &std::path::Path) -> anyhow::Result<ExitCode> {
    let task = Task::load(path)?;
    let sim = tether_sim::Sim::new(task.scene(seed)?, seed)?;
    let mut backend = SimBackend::new(sim, &task, seed);
    std::fs::create_dir_all(out)?;
    for id in tether_sim::CameraId::ALL {
        let file = out.join(format!("{}.png", id.name()));
        backend.sim_mut().render(id).save_png(&file)?;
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
    print!(
        "{}",
        toml::to_string(&tether_runtime::task::sample_task(clips, seed, ood))?
    );
    Ok(ExitCode::SUCCESS)
}

fn check(path: &std::path::Path) -> anyhow::Result<ExitCode> {
    let task = Task::load(path)?;
    task.scene(0)?;
    let f = &task.file;
    println!(
        "{}: {} clip(s), selector {}",
        path.display(),
        f.clips.len(),
        f.selector.name
    );
    for (i, c) in f.clips.iter().enumerate() {
        println!(
            "  clip {i}: ({:.3}, {:.3}) m, yaw {:.1} deg, marker {:?}",
            c.x, c.y, c.yaw_deg, c.marker
        );
    }
    println!("  budgets: {:?}", f.budgets);
    Ok(ExitCode::SUCCESS)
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
) -> anyhow::Result<ExitCode> {
    let task = Task::load(path)?;
    let registry = Registry::discover(dirs);
    for p in &registry.problems {
        tracing::warn!("{p}");
    }
    let scene = task.scene(seed)?;
    let sim = tether_sim::Sim::new(scene, seed)?;
    let mut backend = SimBackend::new(sim, &task, seed);
    let (name, config) = match selector {
        Some(s) if s != task.file.selector.name => (s.to_string(), toml::Table::new()),
        _ => (
            task.file.selector.name.clone(),
            task.file.selector.config.clone(),
        ),
    };
    let recorder = record
        .map(tether_runtime::record::Recorder::start)
        .transpose()?;
    let op = operator.then(tether_runtime::record::terminal_operator);
    let hooks = Hooks {
        record: recorder.as_ref().map(|r| r.sender()),
        operator: op.as_ref().map(|(link, _)| link),
    };
    let result = run_episode(&registry, &task, &name, &config, seed, &mut backend, &hooks)?;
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
            result.failure_class.as_deref().unwrap_or("-"),
            result.routed,
            primitives.join(" ")
        );
        if let Some(d) = &result.failure_detail {
            println!("  {d}");
        }
    }
    Ok(ExitCode::SUCCESS)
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
