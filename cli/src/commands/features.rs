//! `dfr features DATASET --features NAME --out FILE`: a feature set's wide matrix (the work is
//! `dfr_app::features::feature_matrix`), written as CSV or Parquet through the table writer.

use std::path::PathBuf;

use clap::Args;
use dfr_app::features::{FeatureOptions, Features, write_matrix};
use dfr_host::plugin_host::Discovery;
use dfr_store::{OutputFormat, check_output_file};

use super::Context;

/// Options of `dfr features`.
#[derive(Debug, Args)]
pub struct FeaturesArgs {
    /// The dataset.
    pub dataset: String,
    /// The feature set: raw, pca, dfr, dfr+raw, summary, summary+raw, or NAME=FILE.toml
    /// (`[[stage]]` tables, the normaliser first, ending in features or trends).
    #[arg(long)]
    pub features: String,
    /// The file to write: `.csv` or `.parquet`. Columns: object_id, label, then one per feature,
    /// `sensor|t<k>` (reading k of T), `a|b|t<t>` (dFr of the pair at t) or `a|b|<summary>`
    /// (mean, max_abs, std, peak_t), `pc<i>` for PCA.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Replace `--out` if it exists.
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub stages: StageFlags,
}

/// The stock stages' flags (`features`, `train`, `experiment`); T and the resampling default
/// to what the normaliser plugin declares.
#[derive(Debug, Clone, Args)]
pub struct StageFlags {
    /// Time points per object: 2 to the dataset's longest object (at most 1,000,000), or 0 to
    /// keep every reading (default: the normaliser plugin's).
    #[arg(long)]
    pub timepoints: Option<i64>,
    /// How the T points are taken: pick (the paper's), interpolate, or mean (segment means;
    /// default: the normaliser plugin's).
    #[arg(long, value_parser = ["pick", "interpolate", "mean"])]
    pub resample: Option<String>,
    /// θ of the dFr feature sets' selection filter (threshold method, share 0.5; default 0.05,
    /// the study's); a θ that keeps no sensor pair is an error.
    #[arg(long)]
    pub theta: Option<f64>,
}

impl StageFlags {
    /// The stock stages' options these flags ask for (`FeatureOptions::resolve`).
    pub fn options(&self, plugins: &Discovery) -> anyhow::Result<FeatureOptions> {
        let (t, resample) = (self.timepoints, self.resample.as_deref());
        Ok(FeatureOptions::resolve(plugins, t, resample, self.theta)?)
    }
}

/// Runs `dfr features`. Every fitted stage (the normaliser's min-max ranges, the dFr filter's
/// selection, PCA) is fitted on every object of the dataset (`whole`): the matrix describes the
/// dataset, not one split of it.
pub async fn run(ctx: &Context, args: FeaturesArgs) -> anyhow::Result<()> {
    check_output_file(&args.out, OutputFormat::Table, &ctx.workspace, args.force)?;
    let features = Features::parse(&args.features)?;
    let plugins = ctx.discover_plugins();
    let options = args.stages.options(&plugins)?;
    let written =
        write_matrix(&ctx.workspace, &plugins, &args.dataset, &features, &options, &args.out)
            .await?;
    println!(
        "wrote {}: {} objects × {} features ({})",
        args.out.display(),
        written.objects,
        written.features,
        features.name()
    );
    Ok(())
}
