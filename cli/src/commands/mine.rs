//! `dfr mine DATASET`: normalise then mine every sensor pair with the dFr miner, both loaded as
//! plugins, recording the run in the catalog and keeping its trends in the workspace.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context as _, bail};
use arrow::array::{Array, AsArray, RecordBatch, RecordBatchIterator, RecordBatchReader};
use arrow::datatypes::SchemaRef;
use arrow::error::ArrowError;
use clap::Args;
use dfr_core::panel::{PanelBatchBuilder, RecordedObject, SensorMeta, Series};
use dfr_host::pipeline::{FittedChain, StageSpec, plan};
use dfr_core::resample::{Resampler, present_counts};
use dfr_core::sources::PanelSource;
use dfr_core::sources::parquet::ParquetSource;
use dfr_core::trends::{ClassPairTrend, TrendCollector};
use dfr_plugin_sdk::{BatchReader, TableKind};
use dfr_store::{
    NewRun, OutputFormat, SummaryWriter, Workspace, check_output_file, open_panel_file,
    write_table_file, write_trends_file,
};
use serde_json::{Map, Value, json};

use super::Context;
use crate::output;
use crate::progress;

/// Options of `dfr mine`.
#[derive(Debug, Args)]
pub struct MineArgs {
    /// The dataset.
    dataset: String,
    /// Time points per object T, 2 to the dataset's longest object (at most 1,000,000), or
    /// `all` to mine the original readings without resampling.
    #[arg(long, default_value = "10")]
    timepoints: String,
    /// How the T points are taken: pick (the paper's), interpolate, or mean (segment means).
    #[arg(long, default_value = "pick")]
    resample: String,
    /// ε, added to both values of every ratio.
    #[arg(long, default_value_t = 0.01)]
    epsilon: f64,
    /// Fit the min-max ranges on all objects (`whole`, the paper's setting for mining) or on
    /// the objects whose split is `train`.
    #[arg(long, default_value = "whole", value_parser = ["whole", "train"])]
    normalise: String,
    /// Mine only this pair, `A,B` (repeatable; default: every pair, a before b).
    #[arg(long = "pair", value_name = "A,B")]
    pairs: Vec<String>,
    /// Print the counts of the paper's eq. 6 and an estimated duration, without mining.
    #[arg(long)]
    dry_run: bool,
    /// Also write the trends to this file: `object_id,label,a,b,t,dfr` (.csv or .parquet).
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// Replace the `--out` file if it exists.
    #[arg(long)]
    force: bool,
    /// Print one JSON object (run id and counts) instead of text.
    #[arg(long)]
    json: bool,
}

/// The paper's eq. 6 counts over a normalised panel.
#[derive(Debug, Default, Clone, Copy)]
struct Counts {
    objects: u64,
    ratios: u64,
    dfr_values: u64,
    min_t: u64,
    max_t: u64,
}

/// Counts objects, time points and the ratios `Σ_t v_t(v_t − 1)/2` (v_t the sensors present)
/// of a normalised panel as its batches pass.
#[derive(Debug)]
struct Counter {
    pairs: u64,
    counts: Counts,
    current: Option<String>,
    t: u64,
}

impl Counter {
    fn new(pairs: u64) -> Self {
        Counter {
            pairs,
            counts: Counts { min_t: u64::MAX, ..Counts::default() },
            current: None,
            t: 0,
        }
    }

    fn observe(&mut self, batch: &RecordBatch) {
        let rows = batch.num_rows();
        let sensors = batch.num_columns().saturating_sub(4) as u64;
        let mut present = vec![sensors; rows];
        for column in batch.columns().iter().skip(4) {
            if let Some(nulls) = column.logical_nulls() {
                for (r, v) in present.iter_mut().enumerate() {
                    *v -= u64::from(nulls.is_null(r));
                }
            }
        }
        let Some(ids) = batch.column(0).as_string_opt::<i32>() else { return };
        for (r, &v) in present.iter().enumerate() {
            let id = ids.value(r);
            if self.current.as_deref() != Some(id) {
                self.close_object();
                self.current = Some(id.to_string());
            }
            self.t += 1;
            self.counts.ratios += v * v.saturating_sub(1) / 2;
        }
    }

    fn close_object(&mut self) {
        if self.current.is_some() {
            let c = &mut self.counts;
            c.objects += 1;
            c.dfr_values += self.pairs * self.t.saturating_sub(1);
            c.min_t = c.min_t.min(self.t);
            c.max_t = c.max_t.max(self.t);
        }
        self.t = 0;
    }

    fn finish(mut self) -> Counts {
        self.close_object();
        if self.counts.objects == 0 {
            self.counts.min_t = 0;
        }
        self.counts
    }
}

/// The counts a run would have, from the dataset's objects as recorded: per object, the
/// sensors present at each point it resamples to, computed point by point (nothing is allocated
/// per time point, and nothing is fitted), so a dry run answers at once for any T.
fn dry_run_counts(
    file: &Path,
    resampler: Option<&Resampler>,
    pairs: u64,
) -> anyhow::Result<Counts> {
    let reader = open_panel_file(file)?;
    let mut source = ParquetSource::from_batches(reader, &file.display().to_string())?;
    let mut counts = Counts { min_t: u64::MAX, ..Counts::default() };
    while let Some(object) = source.next_object()? {
        let mut t = 0u64;
        for v in present_counts(resampler, &object)? {
            t += 1;
            counts.ratios += v * v.saturating_sub(1) / 2;
        }
        counts.objects += 1;
        counts.dfr_values += pairs * t.saturating_sub(1);
        counts.min_t = counts.min_t.min(t);
        counts.max_t = counts.max_t.max(t);
    }
    if counts.objects == 0 {
        counts.min_t = 0;
    }
    Ok(counts)
}

fn param_map(value: Value) -> Map<String, Value> {
    value.as_object().cloned().unwrap_or_default()
}

/// Runs `dfr mine`.
pub async fn run(ctx: &Context, args: MineArgs) -> anyhow::Result<()> {
    if let Some(out) = &args.out {
        check_output_file(out, OutputFormat::Table, &ctx.workspace, args.force)?;
    }
    let timepoints: i64 = match args.timepoints.as_str() {
        "all" => 0,
        t => match t.parse::<i64>() {
            Ok(n) if n >= 2 => n,
            _ => bail!("--timepoints must be a whole number of at least 2, or `all` (got '{t}')"),
        },
    };
    let Some(ws) = ctx.existing_workspace().await? else {
        bail!(
            "no dataset named '{}': workspace {} has no catalog",
            args.dataset,
            ctx.workspace.display()
        );
    };
    let result = mine(ctx, &ws, &args, timepoints).await;
    ws.close().await;
    result
}

async fn mine(
    ctx: &Context,
    ws: &Workspace,
    args: &MineArgs,
    timepoints: i64,
) -> anyhow::Result<()> {
    let summary = ws.require(&args.dataset).await?;
    // T against the data before anything is read or allocated: 2 to the longest object.
    let resampler = match usize::try_from(timepoints) {
        Ok(0) => None,
        Ok(t) => Some(
            Resampler::new(t, args.resample.parse().map_err(anyhow::Error::msg)?)
                .context("--timepoints")?,
        ),
        Err(_) => bail!("--timepoints {timepoints} is below 0"),
    };
    if let Some(r) = &resampler {
        let longest = usize::try_from(summary.max_length).unwrap_or(0);
        r.check_longest(longest, &format!("dataset '{}'", args.dataset)).context("--timepoints")?;
    }
    let sensors = ws.sensors(&args.dataset).await?;
    let file = ws.dataset_file(&args.dataset).await?;
    let names: Vec<&str> = sensors.iter().map(|s| s.name.as_str()).collect();
    for pair in &args.pairs {
        let ok = pair.split_once(',').is_some_and(|(a, b)| {
            a.trim() != b.trim() && names.contains(&a.trim()) && names.contains(&b.trim())
        });
        if !ok {
            bail!(
                "--pair '{pair}': a pair is two different sensors of '{}', written A,B (sensors: {})",
                args.dataset,
                names.join(", ")
            );
        }
    }
    let found = ctx.discover_plugins();
    let mut dfr_params = json!({"epsilon": args.epsilon});
    if !args.pairs.is_empty() {
        dfr_params["pairs"] = json!(args.pairs);
    }
    let stages = vec![
        StageSpec {
            plugin: found.get("normalise")?,
            params: param_map(json!({
                "timepoints": timepoints, "resample": args.resample, "mode": args.normalise
            })),
        },
        StageSpec { plugin: found.get("dfr")?, params: param_map(dfr_params) },
    ];
    let miner = stages[1].plugin.clone();
    let steps = plan(stages, TableKind::Panel)?;
    let pairs = if args.pairs.is_empty() {
        (sensors.len() * sensors.len().saturating_sub(1) / 2) as u64
    } else {
        args.pairs.len() as u64
    };
    if args.dry_run {
        let timepoints_json = if timepoints == 0 { json!("all") } else { json!(timepoints) };
        let counts = dry_run_counts(&file, resampler.as_ref(), pairs)?;
        let per_value = calibrate(&miner, sensors.len())?;
        let estimate = per_value * counts.dfr_values as f64;
        let report = json!({
            "dataset": args.dataset, "objects": counts.objects, "sensors": sensors.len(),
            "pairs": pairs, "timepoints": timepoints_json, "ratios": counts.ratios,
            "dfr_values": counts.dfr_values, "estimated_seconds": estimate, "dry_run": true,
        });
        if args.json {
            return output::json(&report);
        }
        println!(
            "{}: {} objects, {} sensors, {} pairs, T = {}\nratios (eq. 6): {}\ndFr values: {}\nestimated mining time: {:.3} s (not mined: --dry-run)",
            args.dataset,
            counts.objects,
            sensors.len(),
            pairs,
            timepoints_json,
            counts.ratios,
            counts.dfr_values,
            estimate
        );
        return Ok(());
    }
    let source = {
        let file = file.clone();
        move || open_panel_file(&file).map_err(|e| e.to_string())
    };
    let started = Instant::now();
    let mut chain = FittedChain::fit_steps(&steps, &source).with_context(|| {
        if args.normalise == "train" {
            format!(
                "dataset '{}': --normalise train fits on the objects whose split is train",
                args.dataset
            )
        } else {
            format!("dataset '{}'", args.dataset)
        }
    })?;
    let timepoints_json = if timepoints == 0 { json!("all") } else { json!(timepoints) };
    for r in chain.records().iter().filter(|r| r.fit_seconds > 0.0) {
        tracing::info!(
            "fitted the {} stage on '{}' in {:.2} s",
            r.name,
            args.dataset,
            r.fit_seconds
        );
    }

    let (plugins, parameters) = chain.catalog_json();
    let run_id = ws
        .start_run(&NewRun {
            kind: "mine",
            dataset: &args.dataset,
            dataset_hash: &summary.content_hash,
            parameters: &parameters,
            plugins: &plugins,
            pipeline: None,
            seed: None,
        })
        .await?;
    let objects = summary.objects.max(0) as u64;
    tracing::info!(
        "run {run_id}: mining {objects} objects × {pairs} pairs × {timepoints_json} time points of '{}'",
        args.dataset
    );
    let outcome = mine_into(ws, &mut chain, &source, run_id, args.out.as_deref(), objects, pairs);
    let (rows, trends_file, class_trends, counts) = match outcome {
        Ok(done) => done,
        Err(e) => {
            ws.fail_run(run_id, &format!("{e:#}")).await?;
            return Err(e.context(format!("run {run_id} failed")));
        }
    };
    if let Err(e) = ws.save_class_trends(run_id, &class_trends).await {
        ws.fail_run(run_id, &e.to_string()).await?;
        return Err(anyhow::Error::new(e).context(format!("run {run_id} failed")));
    }
    let seconds = started.elapsed().as_secs_f64();
    let mut report = json!({
        "run": run_id, "dataset": args.dataset, "objects": counts.objects, "sensors": sensors.len(),
        "pairs": pairs, "timepoints": timepoints_json, "ratios": counts.ratios,
        "dfr_values": counts.dfr_values, "rows": rows, "epsilon": args.epsilon,
        "normalise": args.normalise, "resample": args.resample, "seconds": seconds,
        "trends_file": trends_file,
    });
    if let Some(out) = &args.out {
        report["out"] = json!(out.display().to_string());
    }
    let timings: Value = chain
        .records()
        .iter()
        .map(|r| (format!("{}_fit", r.name), json!(r.fit_seconds)))
        .chain([("total".to_string(), json!(seconds))])
        .collect::<Map<_, _>>()
        .into();
    ws.finish_run(
        run_id,
        &timings,
        &report,
        &[("ratios", counts.ratios as f64), ("dfr_values", counts.dfr_values as f64)],
    )
    .await?;
    if args.json {
        return output::json(&report);
    }
    println!(
        "run {run_id}: mined {} objects × {} pairs × {} time points of '{}' → {} dFr values ({} ratios) in {:.2} s",
        counts.objects,
        pairs,
        timepoints_json,
        args.dataset,
        counts.dfr_values,
        counts.ratios,
        seconds
    );
    if let Some(out) = &args.out {
        println!("wrote {}", out.display());
    }
    Ok(())
}

/// What flows from the mining thread to the two consumers: a batch, or word that the run has
/// failed elsewhere (so that a consumer drops its output instead of committing it).
type Delivery = Result<RecordBatch, ArrowError>;

/// Batches in flight per consumer: enough to keep both busy while the miner works on the next
/// chunk, few enough that memory stays a handful of batches.
const IN_FLIGHT: usize = 3;

/// Batches between two returns of free memory to the system (about a second of mining).
const TRIM_EVERY_BATCHES: usize = 64;

/// Streams the trends into the run's folder (and `out`); returns the rows, the stored file, the
/// class-level trends and the counts of eq. 6 (taken from the normalised panel on its way into
/// the miner).
///
/// Three threads share the work: this one pulls the trends out of the plugins (the miner mines
/// each chunk on every core), one writes `trends.parquet`, and one summarises the trends
/// (object summaries to `summaries.parquet`, class-level trends for the catalog). Each batch
/// goes to both consumers; a bounded channel to each keeps memory to a few batches. The first
/// error anywhere stops the stream, and the consumers that did not fail are told to drop what
/// they wrote.
fn mine_into(
    ws: &Workspace,
    chain: &mut FittedChain,
    source: &dyn Fn() -> Result<BatchReader, String>,
    run_id: i64,
    out: Option<&Path>,
    objects: u64,
    pairs: u64,
) -> anyhow::Result<(u64, String, Vec<ClassPairTrend>, Counts)> {
    let dir = ws.run_dir(run_id)?;
    let stored = dir.join("trends.parquet");
    let bar = progress::objects("mining", Some(objects as usize));
    let counter = Arc::new(std::sync::Mutex::new(Counter::new(pairs)));
    let tap = {
        let counter = Arc::clone(&counter);
        Box::new(move |batch: &RecordBatch| {
            if let Ok(mut counter) = counter.lock() {
                counter.observe(batch);
            }
        })
    };
    let reader = chain.stream_tapped(0, tap, source)?;
    let schema = reader.schema();
    // Object summaries go to the sorted writer as each object completes (bounded memory: it
    // spills sorted runs beside the file and merges them at the end).
    let summaries = SummaryWriter::create(&dir.join("summaries.parquet"))?;
    let started = Instant::now();
    let outcome = std::thread::scope(|scope| {
        let (to_writer, for_writer) = std::sync::mpsc::sync_channel::<Delivery>(IN_FLIGHT);
        let (to_collector, for_collector) = std::sync::mpsc::sync_channel::<Delivery>(IN_FLIGHT);
        let writer = {
            let stored = &stored;
            std::thread::Builder::new().name("trends-writer".into()).spawn_scoped(
                scope,
                move || {
                    let mut batches = RecordBatchIterator::new(for_writer, schema);
                    let rows = write_trends_file(stored, &mut batches)?;
                    Ok::<_, dfr_store::StoreError>((rows, started.elapsed().as_secs_f64()))
                },
            )?
        };
        let collector = {
            let bar = bar.clone();
            let work = move || -> anyhow::Result<(Vec<ClassPairTrend>, f64)> {
                let mut collector = TrendCollector::new(0.0, summaries);
                for delivery in for_collector {
                    collector.observe(&delivery?)?;
                    bar.set_position(collector.objects());
                }
                let (summaries, classes) = collector.finish()?;
                summaries.finish()?;
                Ok((classes, started.elapsed().as_secs_f64()))
            };
            std::thread::Builder::new().name("trend-summaries".into()).spawn_scoped(scope, work)?
        };
        let mut failed: Option<ArrowError> = None;
        for (n, item) in reader.enumerate() {
            if n % TRIM_EVERY_BATCHES == TRIM_EVERY_BATCHES - 1 {
                crate::memory::release_free_memory();
            }
            match item {
                Ok(batch) => {
                    // A consumer that hung up has failed; its error comes from its join.
                    if to_writer.send(Ok(batch.clone())).is_err()
                        || to_collector.send(Ok(batch)).is_err()
                    {
                        break;
                    }
                }
                Err(e) => {
                    failed = Some(e);
                    break;
                }
            }
        }
        let written = match failed {
            Some(e) => {
                let abandon = || Err(ArrowError::ExternalError("the run failed".into()));
                let _ = to_writer.send(abandon());
                let _ = to_collector.send(abandon());
                drop((to_writer, to_collector));
                let _ = (writer.join(), collector.join());
                return Err(anyhow::Error::new(e));
            }
            None => {
                drop(to_writer);
                // If the writer failed, the collector must not commit: tell it first.
                let written =
                    writer.join().map_err(|_| anyhow::anyhow!("the trends writer panicked"))?;
                if written.is_err() {
                    let _ = to_collector.send(Err(ArrowError::ExternalError(
                        "the trends file was not written".into(),
                    )));
                }
                drop(to_collector);
                let classes = collector
                    .join()
                    .map_err(|_| anyhow::anyhow!("the trend collector panicked"))?;
                (written?, classes?)
            }
        };
        Ok(written)
    });
    bar.finish_and_clear();
    let ((rows, written_seconds), (classes, summarised_seconds)) = outcome?;
    tracing::info!(
        "wrote {} ({rows} rows, {}) in {written_seconds:.2} s",
        stored.display(),
        file_size(&stored)
    );
    let summaries_file = dir.join("summaries.parquet");
    tracing::info!(
        "wrote {} ({}) and {} class-level trends in {summarised_seconds:.2} s",
        summaries_file.display(),
        file_size(&summaries_file),
        classes.len()
    );
    if let Some(out) = out {
        // The contract's layout: object_id,label,a,b,t,dfr (the stored file keeps split too).
        let mut back = open_panel_file(&stored)?;
        let schema = back.schema();
        let keep: Vec<usize> = ["object_id", "label", "a", "b", "t", "dfr"]
            .iter()
            .filter_map(|n| schema.index_of(n).ok())
            .collect();
        let projected: SchemaRef = Arc::new(schema.project(&keep)?);
        let batches =
            std::iter::from_fn(move || back.next()).map(move |b| b.and_then(|b| b.project(&keep)));
        let mut reader = RecordBatchIterator::new(batches, projected);
        write_table_file(out, &mut reader)?;
    }
    let relative = stored.strip_prefix(ws.root()).unwrap_or(&stored).display().to_string();
    let counts = Arc::try_unwrap(counter)
        .ok()
        .and_then(|c| c.into_inner().ok())
        .map(Counter::finish)
        .ok_or_else(|| anyhow::anyhow!("the panel's counts are still in use"))?;
    Ok((rows, relative, classes, counts))
}

/// A file's size for a log line, in kB or MB (or `?` when it cannot be read).
fn file_size(path: &Path) -> String {
    match std::fs::metadata(path).map(|m| m.len() as f64) {
        Ok(bytes) if bytes < 1e6 => format!("{:.1} kB", bytes / 1e3),
        Ok(bytes) => format!("{:.1} MB", bytes / 1e6),
        Err(_) => "?".to_string(),
    }
}

/// Seconds per dFr value of the miner plugin on this machine, measured on a generated panel
/// with as many sensors as the dataset (for `--dry-run`'s estimate).
fn calibrate(
    miner: &Arc<dfr_host::plugin_host::PluginLibrary>,
    sensors: usize,
) -> anyhow::Result<f64> {
    let sensors = sensors.max(2);
    let meta: Vec<SensorMeta> =
        (0..sensors).map(|i| SensorMeta::continuous(format!("s{i}"))).collect();
    let mut builder = PanelBatchBuilder::new(&meta);
    let (objects, t) = (200usize, 10usize);
    for o in 0..objects {
        builder.push(&RecordedObject {
            id: o.to_string(),
            label: "x".into(),
            split: None,
            t: (0..t).map(|i| i as f64).collect(),
            series: (0..sensors)
                .map(|s| {
                    Series::Continuous(
                        (0..t).map(|i| ((o + s * 7 + i * 3) % 11) as f64 / 10.0).collect(),
                    )
                })
                .collect(),
        });
    }
    let batch = builder.finish();
    let schema = batch.schema();
    let mut stage = miner.instantiate(&Map::new())?;
    let started = Instant::now();
    let reader: BatchReader = Box::new(RecordBatchIterator::new([Ok(batch)], schema));
    let mut values = 0usize;
    for b in stage.apply(reader)? {
        values += b?.num_rows();
    }
    Ok(started.elapsed().as_secs_f64() / values.max(1) as f64)
}
