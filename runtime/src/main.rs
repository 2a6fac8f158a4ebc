//! The `tether` command line.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use tether_runtime::registry::Registry;

/// Multi-stage manipulation from scripted and learned skills.
#[derive(Parser)]
#[command(name = "tether")]
struct Cli {
    /// Extra directory to load plugins from (after the binary's own directory and
    /// TETHER_PLUGIN_PATH). May be repeated.
    #[arg(long, global = true)]
    plugin_dir: Vec<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Lists the loaded plugin libraries, their skills, and any library that was skipped.
    Plugins,
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .init();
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
    match cli.command {
        Command::Plugins => plugins(&cli.plugin_dir),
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
