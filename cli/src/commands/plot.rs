//! `dfr plot RUN --pair A,B`: a run's trends drawn as the paper's figures draw them (the work
//! is `dfr_app::plot`).

use std::path::PathBuf;

use clap::Args;
use dfr_app::plot::{PlotRequest, plot};
use dfr_app::trends::parse_query_pair;

use super::Context;

/// Options of `dfr plot`.
#[derive(Debug, Args)]
pub struct PlotArgs {
    /// The run (any run whose output is a trends table: `dfr mine` with any miner, `dfr run`).
    pub run: i64,
    /// The pair, `A,B` (or give `--class` and `--top K`).
    #[arg(long, value_name = "A,B")]
    pub pair: Option<String>,
    /// Only this class: its objects' trends and their mean.
    #[arg(long)]
    pub class: Option<String>,
    /// With `--class`: the K strongest pairs of the class, as mean trends.
    #[arg(long)]
    pub top: Option<usize>,
    /// The output file, .svg or .png.
    #[arg(long, default_value = "trend.svg")]
    pub out: PathBuf,
    /// Replace the `--out` file if it exists.
    #[arg(long)]
    pub force: bool,
    /// Image width in pixels.
    #[arg(long, default_value_t = 1000)]
    pub width: u32,
    /// Image height in pixels.
    #[arg(long, default_value_t = 600)]
    pub height: u32,
}

/// Runs `dfr plot`.
pub async fn run(ctx: &Context, args: PlotArgs) -> anyhow::Result<()> {
    dfr_store::check_output_file(
        &args.out,
        dfr_store::OutputFormat::Figure,
        &ctx.workspace,
        args.force,
    )?;
    let pair = args.pair.as_deref().map(parse_query_pair).transpose()?;
    let request = PlotRequest {
        run: args.run,
        pair,
        class: args.class.clone(),
        top: args.top,
        out: args.out.clone(),
        width: args.width,
        height: args.height,
    };
    let ws = ctx.workspace_holding(format!("no run {}", args.run)).await?;
    let drawn = plot(&ws, &request).await;
    ws.close().await;
    let drawn = drawn?;
    println!("wrote {} ({} lines of {})", args.out.display(), drawn.lines, drawn.value_label);
    Ok(())
}
