//! `dfr`: the command-line workbench for mining spatio-temporal sensor data with differential
//! ratios (DESIGN.md section 7 is its contract).

mod commands;
mod logging;
mod output;
mod progress;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{CommandFactory as _, Parser, Subcommand};

/// dfr — differential-ratio data mining of robot sensor time series.
#[derive(Debug, Parser)]
#[command(name = "dfr", version, about, long_about = None, propagate_version = true)]
struct Cli {
    /// The workspace folder (catalog and data files).
    #[arg(long, global = true, env = "DFR_WORKSPACE", default_value = "dfr-workspace")]
    workspace: PathBuf,

    /// A folder to load plugins from (repeatable; searched before DFR_PLUGIN_PATH).
    #[arg(long = "plugin-dir", global = true, value_name = "DIR")]
    plugin_dirs: Vec<PathBuf>,

    /// More log output on stderr (-v: info, -vv: debug).
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    verbose: u8,

    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Import a dataset file (long CSV, Parquet, UEA .ts or Weka ARFF) into the workspace.
    Import(commands::import::ImportArgs),
    /// Simulate a robot's recordings and import them (or write them to a file).
    Simulate(commands::simulate::SimulateArgs),
    /// List the workspace's datasets.
    Datasets(commands::datasets::DatasetsArgs),
    /// Show a dataset: its sensors with kinds and states, and objects per class.
    Show(commands::datasets::ShowArgs),
    /// Normalise a dataset and mine the dFr trends of every sensor pair (records a run).
    Mine(commands::mine::MineArgs),
    /// What a mining run found: class-level trends with peaks and support, or object-level ones.
    Trends(commands::trends::TrendsArgs),
    /// List the workspace's runs: id, kind, dataset, plugins and parameters, status, duration.
    Runs(commands::runs::RunsArgs),
    /// Draw dFr over time for a pair (per object of a class, or per class mean), peaks labelled.
    Plot(commands::plot::PlotArgs),
    /// Run a pipeline file (TOML: a dataset and stages by plugin name with their parameters),
    /// validated whole before anything runs; records the run.
    Run(commands::run::RunArgs),
    /// Read-only SQL over the catalog (any SELECT; writes are refused).
    Sql(commands::sql::SqlArgs),
    /// The comparative study: R stratified splits, each feature set with an MLP (Table I).
    Experiment(commands::experiment::ExperimentArgs),
    /// Write a feature set's wide matrix (object_id, label, one column per feature) as CSV or
    /// Parquet, every stage fitted on the whole dataset.
    Features(commands::features::FeaturesArgs),
    /// Train a feature set and an MLP on a stratified split, report the test scores, save it.
    Train(commands::model::TrainArgs),
    /// Classify new recordings with a saved model.
    Predict(commands::model::PredictArgs),
    /// Recognise actions live in a stream of readings (stdin, a file or loopback TCP) with a
    /// saved model: one decision per action, with its scores and whether it is sure.
    Watch(commands::watch::WatchArgs),
    /// List the plugins found (name, version, kind, path, checksum, parameters), check one, or
    /// run one on a dataset.
    Plugins(commands::plugins::PluginsArgs),
    /// The paper's whole study on the embedded MIRA simulator, no download: simulate, import,
    /// mine, query, plot, then the comparative study's Table I beside the paper's.
    Demo(commands::demo::DemoArgs),
    /// Explore the workspace's trends in the browser: a read-only web server on loopback.
    Serve(commands::serve::ServeArgs),
    /// Check a workspace: catalog integrity, dataset files against their recorded checksums,
    /// runs' outputs, interrupted runs, orphans and leftovers (`--fix` repairs what it can).
    Doctor(commands::doctor::DoctorArgs),
    /// Print a shell completion script (bash, zsh, fish, elvish, powershell) on stdout.
    Completions(commands::completions::CompletionsArgs),
    /// Print the man page (roff) on stdout: `dfr man > dfr.1`.
    #[command(hide = true)]
    Man,
    /// Serve one call of an isolated plugin (started by dfr itself; reads the call and Arrow
    /// IPC on stdin, writes Arrow IPC on stdout).
    #[command(hide = true)]
    PluginWorker,
}

/// Ends `dfr … | head` quietly when the reader closes the pipe, as other Unix tools do:
/// `println!` (or `eprintln!`, with `2>&1`) panics on the failed write, and this hook turns
/// that panic into a silent exit, in whichever thread it happens. SIGPIPE itself stays ignored
/// (Rust's default) so that a plugin worker that dies never kills the host writing to it.
///
/// The exit is `_exit`, as the default action of SIGPIPE would have been: the panic is raised
/// deep inside the command (within the async runtime, catalog connections open), and
/// `exit` would first run the thread's thread-local destructors and the exit handlers there,
/// which may wait on what that very thread holds. Nothing is lost by skipping them: the
/// output has nowhere to go, files are only ever committed by an atomic rename, and the
/// catalog rolls back an unfinished transaction on its next open.
fn quiet_broken_pipe() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let message = info
            .payload()
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| info.payload().downcast_ref::<&str>().copied())
            .unwrap_or("");
        let closed = ["failed printing to stdout", "failed printing to stderr"]
            .iter()
            .any(|m| message.starts_with(m));
        if closed && message.contains("Broken pipe") {
            // SAFETY: `_exit` ends the process at once; it has no preconditions.
            unsafe { libc::_exit(0) };
        }
        default(info);
    }));
}

fn main() -> ExitCode {
    dfr_app::memory::bound_malloc_arenas();
    quiet_broken_pipe();
    if let Ok(program) = std::env::current_exe() {
        dfr_host::plugin_host::isolated::set_worker(dfr_host::plugin_host::isolated::Worker {
            program,
            args: vec!["plugin-worker".into()],
        });
    }
    let cli = Cli::parse();
    logging::init(cli.verbose);
    let runtime = match tokio::runtime::Builder::new_current_thread().enable_all().build() {
        Ok(rt) => rt,
        Err(e) => {
            logging::error(format_args!("cannot start the async runtime: {e}"));
            return ExitCode::FAILURE;
        }
    };
    match runtime.block_on(run(cli)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            logging::error(format_args!("{}", dfr_app::error::message(e.as_ref())));
            ExitCode::FAILURE
        }
    }
}

async fn run(cli: Cli) -> anyhow::Result<()> {
    let ctx = commands::Context { workspace: cli.workspace, plugin_dirs: cli.plugin_dirs };
    match cli.command {
        Command::Import(args) => commands::import::run(&ctx, args).await,
        Command::Simulate(args) => commands::simulate::run(&ctx, args).await,
        Command::Datasets(args) => commands::datasets::list(&ctx, args).await,
        Command::Show(args) => commands::datasets::show(&ctx, args).await,
        Command::Mine(args) => commands::mine::run(&ctx, args).await,
        Command::Trends(args) => commands::trends::run(&ctx, args).await,
        Command::Runs(args) => commands::runs::run(&ctx, args).await,
        Command::Plot(args) => commands::plot::run(&ctx, args).await,
        Command::Run(args) => commands::run::run(&ctx, args).await,
        Command::Sql(args) => commands::sql::run(&ctx, args).await,
        Command::Experiment(args) => commands::experiment::run(&ctx, args).await,
        Command::Features(args) => commands::features::run(&ctx, args).await,
        Command::Train(args) => commands::model::train_command(&ctx, args).await,
        Command::Predict(args) => commands::model::predict_command(&ctx, args).await,
        Command::Watch(args) => commands::watch::run(&ctx, args).await,
        Command::Plugins(args) => commands::plugins::run(&ctx, args).await,
        Command::Demo(args) => commands::demo::run(&ctx, args).await,
        Command::Doctor(args) => commands::doctor::run(&ctx, args).await,
        Command::Serve(args) => commands::serve::run(&ctx, args).await,
        Command::Completions(args) => commands::completions::completions(Cli::command(), &args),
        Command::Man => commands::completions::man(Cli::command()),
        Command::PluginWorker => {
            Ok(dfr_host::plugin_host::isolated::serve(std::io::stdin(), std::io::stdout().lock())?)
        }
    }
}
