//! Mining a dataset with any miner: the stock normaliser, then a plugin whose output is a
//! trends table (`dfr` by default), streamed into a recorded run's `trends.parquet` and
//! summarised on the way (object summaries and class-level trends, what trend queries and
//! figures read); the counts of the paper's eq. 6 are taken from the normalised panel as it
//! passes into the miner.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use arrow::array::{Array, AsArray, RecordBatch, RecordBatchIterator, RecordBatchReader};
use arrow::datatypes::SchemaRef;
use arrow::error::ArrowError;
use dfr_core::panel::{PanelBatchBuilder, RecordedObject, SensorMeta, Series};
use dfr_core::resample::{Resampler, present_counts};
use dfr_core::sources::PanelSource;
use dfr_core::sources::parquet::ParquetSource;
use dfr_core::trends::{ClassPairTrend, TrendCollector};
use dfr_host::pipeline::{FittedChain, StageSpec, plan};
use dfr_host::plugin_host::{Discovery, PluginLibrary};
use dfr_plugin_sdk::{BatchReader, TableKind, parse_pair};
use dfr_store::{
    NewRun, SummaryWriter, Workspace, open_panel_file, write_table_file, write_trends_file,
};
use serde::Serialize;
use serde_json::{Map, Value, json};

use crate::error::{AppError, Context as _, Result, bail};
use crate::progress::{Progress, StageProgress};
use crate::runs::{MINE_TRENDS, RUN_SUMMARIES, Run};

/// The miner `dfr mine` uses unless told otherwise.
pub const DEFAULT_MINER: &str = "dfr";

/// The column of a trends table that holds the miner's value (docs/plugins.md).
pub const VALUE_COLUMN: &str = "dfr";

/// How a miner's values are named in counts, tables and figures: "dFr" for the paper's miner,
/// else the miner's own name.
pub fn value_label(miner: &str) -> String {
    if miner == DEFAULT_MINER { "dFr".to_string() } else { miner.to_string() }
}

/// What to mine and how.
#[derive(Debug, Clone)]
pub struct MineRequest {
    /// The dataset.
    pub dataset: String,
    /// The miner plugin's name.
    pub miner: String,
    /// The miner's parameters as given (checked by the host against what it declares; only
    /// those given are passed, the rest take the plugin's defaults).
    pub params: Map<String, Value>,
    /// Time points per object T (0: every reading, no resampling; `None`: the normaliser
    /// plugin's default).
    pub timepoints: Option<i64>,
    /// How the T points are taken (`pick`, `interpolate`, `mean`; `None`: the normaliser
    /// plugin's default).
    pub resample: Option<String>,
    /// Where the normaliser fits its ranges: `whole` or `train`.
    pub normalise: String,
    /// Only these pairs, `A,B` (empty: every pair); passed as the miner's `pairs` parameter.
    pub pairs: Vec<String>,
    /// Also write the trends here (`object_id,label,a,b,t,dfr`; .csv or .parquet).
    pub out: Option<PathBuf>,
}

impl MineRequest {
    /// Mining `dataset` with the stock miner and the normaliser's defaults (T = 10, picked),
    /// normalised on the whole dataset (the paper's setting).
    pub fn new(dataset: impl Into<String>) -> MineRequest {
        MineRequest {
            dataset: dataset.into(),
            miner: DEFAULT_MINER.to_string(),
            params: Map::new(),
            timepoints: None,
            resample: None,
            normalise: "whole".to_string(),
            pairs: Vec::new(),
            out: None,
        }
    }
}

/// The counts of a mining run or a dry run, with what they are counts of.
#[derive(Debug, Clone, Serialize)]
pub struct Mined {
    /// The run's id (`None` for a dry run).
    pub run: Option<i64>,
    /// The miner's name.
    pub miner: String,
    /// How its values are named ("dFr" for the stock miner).
    pub value_label: String,
    /// Objects, sensors, pairs.
    pub objects: u64,
    /// Sensors of the dataset.
    pub sensors: usize,
    /// Pairs mined.
    pub pairs: u64,
    /// T as asked (`"all"` or a number).
    pub timepoints: Value,
    /// Ratios of eq. 6.
    pub ratios: u64,
    /// Values the miner gives (pairs × (T − 1) per object).
    pub values: u64,
    /// Seconds (the estimate, for a dry run).
    pub seconds: f64,
    /// The JSON report (what `--json` prints and the catalog keeps as the run's outputs).
    pub report: Value,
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
fn dry_run_counts(file: &Path, resampler: Option<&Resampler>, pairs: u64) -> Result<Counts> {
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

/// The miner, checked to be a plugin whose output is a trends table.
pub fn find_miner(plugins: &Discovery, name: &str) -> Result<Arc<PluginLibrary>> {
    let miner = plugins.get(name)?;
    let output = miner.metadata().output;
    if output != TableKind::Trends {
        bail!(
            "plugin '{name}' writes {output} tables, not trends: mining takes a plugin whose \
             output is a trends table (a miner)"
        );
    }
    Ok(miner)
}

/// The stock normaliser's plugin name: the first stage of every mining chain and stock
/// feature set.
pub const NORMALISER: &str = "normalise";

/// T and the resampling mode: those given, else the defaults the normaliser plugin declares
/// (its metadata is their one source; the values given are checked where they are used).
pub fn normaliser_settings(
    plugins: &Discovery,
    timepoints: Option<i64>,
    resample: Option<&str>,
) -> Result<(i64, String)> {
    let defaults =
        plugins.get(NORMALISER)?.metadata().resolve_params(&Map::new()).map_err(|message| {
            AppError::from(dfr_host::plugin_host::HostError::Params { message })
        })?;
    let timepoints = match timepoints {
        Some(t) => t,
        None => defaults
            .get("timepoints")
            .and_then(Value::as_i64)
            .context("the normaliser plugin declares no whole-number default for 'timepoints'")?,
    };
    let resample = match resample {
        Some(r) => r.to_string(),
        None => defaults
            .get("resample")
            .and_then(Value::as_str)
            .context("the normaliser plugin declares no default for 'resample'")?
            .to_string(),
    };
    Ok((timepoints, resample))
}

/// The resampler T asks for, checked against the dataset's longest object.
fn resampler(
    dataset: &str,
    timepoints: i64,
    resample: &str,
    longest: i64,
) -> Result<Option<Resampler>> {
    let resampler = match usize::try_from(timepoints) {
        Ok(0) => None,
        Ok(t) => Some(
            Resampler::new(t, resample.parse().map_err(AppError::Invalid)?)
                .context("--timepoints")?,
        ),
        Err(_) => bail!("--timepoints {timepoints} is below 0"),
    };
    if let Some(r) = &resampler {
        let longest = usize::try_from(longest).unwrap_or(0);
        r.check_longest(longest, &format!("dataset '{dataset}'")).context("--timepoints")?;
    }
    Ok(resampler)
}

/// Mines a dataset with the request's miner and records the run; or, with `dry_run`, counts
/// what it would mine and estimates how long it would take, recording nothing.
pub async fn mine(
    ws: &Workspace,
    plugins: &Discovery,
    request: &MineRequest,
    dry_run: bool,
    progress: &dyn Progress,
) -> Result<Mined> {
    let summary = ws.require(&request.dataset).await?;
    // T against the data before anything is read or allocated: 2 to the longest object.
    let (t, resample) =
        normaliser_settings(plugins, request.timepoints, request.resample.as_deref())?;
    let resampler = resampler(&request.dataset, t, &resample, summary.max_length)?;
    let sensors = ws.sensors(&request.dataset).await?;
    let file = ws.dataset_file(&request.dataset).await?;
    let names: Vec<&str> = sensors.iter().map(|s| s.name.as_str()).collect();
    for pair in &request.pairs {
        let ok = parse_pair(pair)
            .is_ok_and(|(a, b)| names.contains(&a.as_str()) && names.contains(&b.as_str()));
        if !ok {
            bail!(
                "--pair '{pair}': a pair is two different sensors of '{}', written A,B (sensors: {})",
                request.dataset,
                names.join(", ")
            );
        }
    }
    let miner = find_miner(plugins, &request.miner)?;
    let mut params = request.params.clone();
    if !request.pairs.is_empty() {
        params.insert("pairs".into(), json!(request.pairs));
    }
    // The host checks the parameters against what the miner declares, once, naming it.
    miner
        .metadata()
        .resolve_params(&params)
        .map_err(|message| AppError::from(dfr_host::plugin_host::HostError::Params { message }))?;
    let stages = vec![
        StageSpec {
            plugin: plugins.get(NORMALISER)?,
            params: param_map(json!({
                "timepoints": t, "resample": resample,
                "mode": request.normalise
            })),
        },
        StageSpec { plugin: miner.clone(), params: params.clone() },
    ];
    let steps = plan(stages, TableKind::Panel)?;
    let pairs = if request.pairs.is_empty() {
        (sensors.len() * sensors.len().saturating_sub(1) / 2) as u64
    } else {
        request.pairs.len() as u64
    };
    let timepoints = if t == 0 { json!("all") } else { json!(t) };
    let label = value_label(&request.miner);
    if dry_run {
        let counts = dry_run_counts(&file, resampler.as_ref(), pairs)?;
        let per_value = calibrate(&miner, &params, sensors.len())?;
        let estimate = per_value * counts.dfr_values as f64;
        let report = json!({
            "dataset": request.dataset, "miner": request.miner, "objects": counts.objects,
            "sensors": sensors.len(), "pairs": pairs, "timepoints": timepoints,
            "ratios": counts.ratios, "dfr_values": counts.dfr_values, "values": counts.dfr_values,
            "value_label": label, "estimated_seconds": estimate, "dry_run": true,
        });
        return Ok(Mined {
            run: None,
            miner: request.miner.clone(),
            value_label: label,
            objects: counts.objects,
            sensors: sensors.len(),
            pairs,
            timepoints,
            ratios: counts.ratios,
            values: counts.dfr_values,
            seconds: estimate,
            report,
        });
    }
    let source = {
        let file = file.clone();
        move || open_panel_file(&file).map_err(|e| e.to_string())
    };
    let started = Instant::now();
    let mut observer = StageProgress { progress, total: 2 };
    let mut chain =
        FittedChain::fit_steps_observed(&steps, &source, &mut observer).with_context(|| {
            if request.normalise == "train" {
                format!(
                    "dataset '{}': --normalise train fits on the objects whose split is train",
                    request.dataset
                )
            } else {
                format!("dataset '{}'", request.dataset)
            }
        })?;
    for r in chain.records().iter().filter(|r| r.fit_seconds > 0.0) {
        progress.step(&format!(
            "fitted the {} stage on '{}' in {:.2} s",
            r.name, request.dataset, r.fit_seconds
        ));
    }
    let (plugins_json, parameters) = chain.catalog_json();
    let run = Run::start(
        ws,
        &NewRun {
            kind: "mine",
            dataset: &request.dataset,
            dataset_hash: &summary.content_hash,
            parameters: &parameters,
            plugins: &plugins_json,
            pipeline: None,
            seed: None,
        },
    )
    .await?;
    let run_id = run.id();
    let objects = summary.objects.max(0) as u64;
    progress.step(&format!(
        "run {run_id}: mining {objects} objects × {pairs} pairs × {timepoints} time points of \
         '{}' with {}",
        request.dataset, request.miner
    ));
    let outcome =
        mine_into(&run, &mut chain, &source, request.out.as_deref(), objects, pairs, progress);
    let (rows, class_trends, counts) = match outcome {
        Ok(done) => done,
        Err(e) => return Err(run.fail(e).await),
    };
    if let Err(e) = ws.save_class_trends(run_id, &class_trends).await {
        return Err(run.fail(e.into()).await);
    }
    let seconds = started.elapsed().as_secs_f64();
    let miner_meta = miner.metadata();
    let mut report = json!({
        "run": run_id, "dataset": request.dataset, "objects": counts.objects,
        "sensors": sensors.len(), "pairs": pairs, "timepoints": timepoints,
        "ratios": counts.ratios, "dfr_values": counts.dfr_values, "values": counts.dfr_values,
        "rows": rows, "normalise": request.normalise, "resample": resample,
        "seconds": seconds, "trends_file": run.relative(&run.file(MINE_TRENDS)),
        "miner": {"name": miner_meta.name, "version": miner_meta.version,
                  "sha256": miner.sha256(), "params": params},
        "value_column": VALUE_COLUMN, "value_label": label,
    });
    if let Some(v) = chain.records().get(1).and_then(|r| r.params.get("epsilon")) {
        report["epsilon"] = v.clone();
    }
    if let Some(out) = &request.out {
        report["out"] = json!(out.display().to_string());
    }
    let timings: Value = chain
        .records()
        .iter()
        .map(|r| (format!("{}_fit", r.name), json!(r.fit_seconds)))
        .chain([("total".to_string(), json!(seconds))])
        .collect::<Map<_, _>>()
        .into();
    let metrics = [("ratios", counts.ratios as f64), ("dfr_values", counts.dfr_values as f64)];
    run.finish(&timings, &report, &metrics).await?;
    Ok(Mined {
        run: Some(run_id),
        miner: request.miner.clone(),
        value_label: label,
        objects: counts.objects,
        sensors: sensors.len(),
        pairs,
        timepoints,
        ratios: counts.ratios,
        values: counts.dfr_values,
        seconds,
        report,
    })
}

fn param_map(value: Value) -> Map<String, Value> {
    value.as_object().cloned().unwrap_or_default()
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
    run: &Run<'_>,
    chain: &mut FittedChain,
    source: &dyn Fn() -> Result<BatchReader, String>,
    out: Option<&Path>,
    objects: u64,
    pairs: u64,
    progress: &dyn Progress,
) -> Result<(u64, Vec<ClassPairTrend>, Counts)> {
    let stored = run.file(MINE_TRENDS);
    let summaries_file = run.file(RUN_SUMMARIES);
    progress.start("mining", Some(objects), "objects");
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
    let summaries = SummaryWriter::create(&summaries_file)?;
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
            let work = move || -> Result<(Vec<ClassPairTrend>, f64)> {
                let mut collector = TrendCollector::new(0.0, summaries);
                for delivery in for_collector {
                    collector.observe(&delivery?)?;
                    progress.advance(collector.objects());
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
                return Err(AppError::from(e));
            }
            None => {
                drop(to_writer);
                // If the writer failed, the collector must not commit: tell it first.
                let written =
                    writer.join().map_err(|_| AppError::invalid("the trends writer panicked"))?;
                if written.is_err() {
                    let _ = to_collector.send(Err(ArrowError::ExternalError(
                        "the trends file was not written".into(),
                    )));
                }
                drop(to_collector);
                let classes = collector
                    .join()
                    .map_err(|_| AppError::invalid("the trend collector panicked"))?;
                (written?, classes?)
            }
        };
        Ok(written)
    });
    progress.finish();
    let ((rows, written_seconds), (classes, summarised_seconds)) = outcome?;
    progress.step(&format!(
        "wrote {} ({rows} rows, {}) in {written_seconds:.2} s",
        stored.display(),
        file_size(&stored)
    ));
    progress.step(&format!(
        "wrote {} ({}) and {} class-level trends in {summarised_seconds:.2} s",
        summaries_file.display(),
        file_size(&summaries_file),
        classes.len()
    ));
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
    let counts = Arc::try_unwrap(counter)
        .ok()
        .and_then(|c| c.into_inner().ok())
        .map(Counter::finish)
        .ok_or_else(|| AppError::invalid("the panel's counts are still in use"))?;
    Ok((rows, classes, counts))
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
    miner: &Arc<PluginLibrary>,
    params: &Map<String, Value>,
    sensors: usize,
) -> Result<f64> {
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
    let mut stage = miner.instantiate(params)?;
    let started = Instant::now();
    let reader: BatchReader = Box::new(RecordBatchIterator::new([Ok(batch)], schema));
    let mut values = 0usize;
    for b in stage.apply(reader)? {
        values += b?.num_rows();
    }
    Ok(started.elapsed().as_secs_f64() / values.max(1) as f64)
}
