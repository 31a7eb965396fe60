//! `dfr experiment DATASET…`: the comparative study (the work is `dfr_app::study`), printed as
//! the Table I analogue, per-class accuracy and the t-tests, or as JSON; `--report DIR` writes
//! it as files (`dfr_app::report`).

use std::path::PathBuf;

use clap::Args;
use dfr_app::comparison::{against_first, caption, class_accuracy_rows, friedman_line};
use dfr_app::features::STOCK_NAMES;
use dfr_app::statistics::Friedman;
use dfr_app::study::{Protocol, Study, StudyRequest, TABLE_HEADER, table_rows};
use dfr_app::study_run::run_at;
use dfr_host::pipeline_file::DEFAULT_TEST_SHARE;
use dfr_host::plugin_host::Discovery;

use super::Context;
use super::model::TrainingOptions;
use crate::output;
use crate::progress::Bars;

/// Options of `dfr experiment`.
#[derive(Debug, Args)]
pub struct ExperimentArgs {
    /// The dataset(s); with several, methods are also ranked across them (Friedman).
    #[arg(required = true)]
    pub datasets: Vec<String>,
    /// Repetitions (seeds 0 … R−1).
    #[arg(long, default_value_t = 10)]
    pub reps: u64,
    /// Feature sets, comma-separated: raw, pca, dfr, dfr+raw, summary, summary+raw, or
    /// NAME=FILE.toml (`[[stage]]` tables, the normaliser first, ending in features or trends).
    #[arg(long, value_delimiter = ',', default_value = STOCK_NAMES)]
    pub features: Vec<String>,
    /// Hidden layers for every feature set (default: the paper's ratios, half the inputs for
    /// raw and PCA, 0.7 × inputs for the dFr sets), e.g. `60`, `60,30` or `0.7i`. Repeat it to
    /// sweep: each repetition picks the candidate with the best accuracy on an inner stratified
    /// validation split of its training part, never on its test part.
    #[arg(long)]
    pub hidden: Vec<String>,
    /// The share of each class held out for testing.
    #[arg(long, default_value_t = DEFAULT_TEST_SHARE)]
    pub test_share: f64,
    /// Stratified K-fold cross-validation instead of the repeated hold-out: every object is
    /// tested once, the results are per fold (`--reps` and `--test-share` are then unused).
    #[arg(long, value_name = "K", conflicts_with_all = ["reps", "test_share"])]
    pub cv: Option<u64>,
    #[command(flatten)]
    pub training: TrainingOptions,
    /// Print one JSON object instead of the tables.
    #[arg(long)]
    pub json: bool,
    /// Also write the study to this folder: Markdown, CSV, JSON, each repetition's predictions
    /// (tsml-eval's layout) and plots. The folder must not exist or be empty.
    #[arg(long, value_name = "DIR")]
    pub report: Option<PathBuf>,
}

/// Runs `dfr experiment`.
pub async fn run(ctx: &Context, args: ExperimentArgs) -> anyhow::Result<()> {
    let plugins = ctx.discover_plugins();
    let request = request(&args, &plugins)?;
    if let Some(dir) = &args.report {
        dfr_store::check_output_folder(dir, &ctx.workspace)?;
        dfr_app::report::check_target(dir)?;
    }
    let protocol = args.cv.map_or(Protocol::Holdout, |folds| Protocol::Cv { folds });
    study(ctx, &plugins, &request, protocol, args.json, args.report.as_deref()).await
}

/// The study the options ask for (each feature set once).
fn request(args: &ExperimentArgs, plugins: &Discovery) -> anyhow::Result<StudyRequest> {
    Ok(StudyRequest {
        datasets: args.datasets.clone(),
        reps: args.reps,
        features: dfr_app::features::parse_list(&args.features)?,
        classifiers: args.training.classifiers()?,
        keyed_by_classifier: !args.training.classifier.is_empty(),
        hidden: args.hidden.clone(),
        test_share: args.test_share,
        options: args.training.stages.options(plugins)?,
    })
}

/// Runs a study with the resampling protocol chosen and shows it: each dataset's tables as
/// it ends (or JSON at the end), the ranking across datasets, and the report's files in
/// `report`.
pub async fn study(
    ctx: &Context,
    plugins: &Discovery,
    request: &StudyRequest,
    protocol: Protocol,
    json: bool,
    report: Option<&std::path::Path>,
) -> anyhow::Result<()> {
    let mut show = |study: &Study| {
        if !json {
            print_study(study);
        }
    };
    let (root, bars) = (&ctx.workspace, Bars::default());
    let studies = run_at(root, plugins, request, protocol, report, &bars, &mut show).await?;
    if !json && let Some(f) = &studies.ranking {
        print_ranking(f, &studies.methods, studies.studies.len());
    }
    if let Some(dir) = report
        && !json
    {
        println!("wrote the report to {}", dir.display());
    }
    if json {
        return output::json(&studies.to_json());
    }
    Ok(())
}

/// Prints a study: the Table I analogue, per-class accuracy and the t-tests against the first
/// method (Weka's Experimenter's layout: v better, * worse at p < 0.05).
fn print_study(study: &Study) {
    println!("{}", caption(study));
    let mut table = output::table(TABLE_HEADER);
    table.add_rows(table_rows(study));
    println!("{table}");
    let (header, rows) = class_accuracy_rows(study, 0);
    let mut classes = output::table(header);
    classes.add_rows(rows);
    println!("accuracy per class (%)\n{classes}");
    let versus = against_first(study);
    if let Some(base) = study.methods.first() {
        let mut tests = output::table(["versus", "accuracy difference (pp)", "t", "p", ""]);
        for v in &versus {
            tests.add_row(vec![
                format!("{} − {}", v.method, v.base),
                format!("{:+.1}", v.difference_pp),
                format!("{:.2}", v.t),
                format!("{:.3}", v.p),
                v.mark().to_string(),
            ]);
        }
        println!(
            "corrected resampled t-test against {base} (Nadeau & Bengio; p < 0.05 marked)\n{tests}"
        );
    }
}

fn print_ranking(f: &Friedman, methods: &[String], datasets: usize) {
    let mut table = output::table(["features", "average rank"]);
    for (set, rank) in methods.iter().zip(&f.average_ranks) {
        table.add_row(vec![set.clone(), format!("{rank:.2}")]);
    }
    println!("ranks by mean accuracy across {datasets} datasets (1 is best)\n{table}");
    println!("{}", friedman_line(f));
}
