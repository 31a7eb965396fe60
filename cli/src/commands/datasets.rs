//! `dfr datasets` and `dfr show`: tables and JSON of what `dfr_app::datasets` lists.

use clap::Args;
use dfr_app::datasets;

use super::Context;
use crate::output;

/// Options of `dfr datasets`.
#[derive(Debug, Args)]
pub struct DatasetsArgs {
    /// Print a JSON array instead of a table.
    #[arg(long)]
    json: bool,
}

/// Options of `dfr show`.
#[derive(Debug, Args)]
pub struct ShowArgs {
    /// The dataset's name.
    dataset: String,
    /// Print JSON instead of tables.
    #[arg(long)]
    json: bool,
}

/// Lists the datasets.
pub async fn list(ctx: &Context, args: DatasetsArgs) -> anyhow::Result<()> {
    let datasets = datasets::list(&ctx.workspace).await?;
    if args.json {
        return output::json(&datasets);
    }
    if datasets.is_empty() {
        eprintln!(
            "no datasets in {}; add one with `dfr import FILE` or `dfr simulate mira`",
            ctx.workspace.display()
        );
        return Ok(());
    }
    let mut table = output::table([
        "name",
        "objects",
        "sensors",
        "classes",
        "min_length",
        "max_length",
        "format",
        "imported",
    ]);
    for d in &datasets {
        table.add_row(vec![
            d.name.clone(),
            d.objects.to_string(),
            d.sensors.to_string(),
            d.classes.to_string(),
            d.min_length.to_string(),
            d.max_length.to_string(),
            d.format.clone(),
            d.imported_at.clone(),
        ]);
    }
    println!("{table}");
    Ok(())
}

/// Shows one dataset.
pub async fn show(ctx: &Context, args: ShowArgs) -> anyhow::Result<()> {
    let detail = datasets::show(&ctx.workspace, &args.dataset).await?;
    if args.json {
        return output::json(&datasets::detail_json(&detail)?);
    }
    let s = &detail.summary;
    println!(
        "{}: {} objects, {} sensors, {} classes, lengths {}–{} ({} readings)\nfrom {} ({}), imported {}\ncontent sha256 {}",
        s.name,
        s.objects,
        s.sensors,
        s.classes,
        s.min_length,
        s.max_length,
        s.readings,
        s.origin,
        s.format,
        s.imported_at,
        s.content_hash
    );
    let mut sensors = output::table(["#", "sensor", "kind", "states"]);
    for (i, sensor) in detail.sensor_list.iter().enumerate() {
        sensors.add_row(vec![
            i.to_string(),
            sensor.name.clone(),
            sensor.kind.name().to_string(),
            sensor.kind.states().map(|s| s.join(", ")).unwrap_or_default(),
        ]);
    }
    println!("{sensors}");
    let mut classes = output::table(["class", "objects", "train", "test"]);
    for c in &detail.class_counts {
        classes.add_row(vec![
            c.label.clone(),
            c.objects.to_string(),
            c.train.to_string(),
            c.test.to_string(),
        ]);
    }
    println!("{classes}");
    Ok(())
}
