//! Mining a dataset with any miner: the stock normaliser, then a plugin whose output is a
//! trends table (`dfr` by default), summarised as it streams (object summaries and class-level
//! trends, what trend queries read) into a recorded run; the counts of the paper's eq. 6 are
//! taken from the normalised panel as it passes into the miner.
//!
//! A run stores what queries need, not the full trends: those are a pure function of the
//! dataset and the fitted chain, which the run keeps (`chain.json`: each plugin's checksum,
//! parameters and fitted state), and [`recomputed_trends`] mines them again for the pairs a
//! figure or an export asks for — faster than they could be read back (docs/trends.md). A
//! repeated `dfr mine` of the same dataset with the same plugins and parameters reuses the
//! stored run.
//!
//! A miner that offers the compact trends layout (it declares the SDK's `layout` parameter with
//! the choice `compact`, as the stock dFr miner does) is asked for it: one row per (object,
//! pair) rather than one per value, which the collector reads in place. The layout is how the
//! trends travel, not what they are: it is left out of the reuse key, the run's `chain.json`
//! asks for the long layout, and whatever wants rows (`--out`, recomputed trends) gets them
//! through the SDK's one conversion, `long_trends`. A miner that does not offer it (`lagdiff`,
//! any third-party one) is mined through the long layout as before.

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
use dfr_host::pipeline::{FittedChain, ModelSchema, SavedModel, SavedStep, StageSpec, plan};
use dfr_host::plugin_host::{Discovery, FoundPlugin, PluginLibrary, SearchOrigin};
use dfr_plugin_sdk::{
    BatchReader, LAYOUT_PARAM, TableKind, TrendsLayout, long_trends, parse_pair, trend_values,
};
use dfr_store::{
    BackgroundSummaryWriter, FileDigest, NewRun, RUN_CHAIN, StagedTable, Workspace,
    open_panel_file, stage_table_file, write_table_file,
};
use serde::Serialize;
use serde_json::{Map, Value, json};

use crate::error::{AppError, Context as _, Result, bail};
use crate::progress::{Progress, StageProgress};
use crate::runs::{RUN_SUMMARIES, Run};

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
    /// Mine again even when a finished run of the same dataset with the same plugins and
    /// parameters is stored (otherwise that run is the answer).
    pub force: bool,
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
            force: false,
        }
    }
}

/// The counts of a mining run or a dry run, with what they are counts of.
#[derive(Debug, Clone, Serialize)]
pub struct Mined {
    /// The run's id (`None` for a dry run).
    pub run: Option<i64>,
    /// Whether the run is an earlier one of the same dataset, plugins and parameters, reused
    /// rather than mined again.
    pub reused: bool,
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

impl Mined {
    /// What the values are called in a sentence: "dFr values" for the stock miner, else the
    /// miner's label and the column they are stored in.
    pub fn values_phrase(&self) -> String {
        if self.value_label == "dFr" {
            "dFr values".to_string()
        } else {
            format!("{} values (column {VALUE_COLUMN})", self.value_label)
        }
    }
}

/// T as a user gives it: a whole number of at least 2, or `all` (the original readings, no
/// resampling), which a request carries as 0.
pub fn parse_timepoints(text: &str) -> Result<i64> {
    match text {
        "all" => Ok(0),
        t => match t.parse::<i64>() {
            Ok(n) if n >= 2 => Ok(n),
            _ => bail!("--timepoints must be a whole number of at least 2, or `all` (got '{t}')"),
        },
    }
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
    let resolve = |plugin: &PluginLibrary, given: &Map<String, Value>| {
        plugin
            .metadata()
            .resolve_params(given)
            .map_err(|message| AppError::from(dfr_host::plugin_host::HostError::Params { message }))
    };
    let miner_params = resolve(&miner, &params)?;
    // The compact layout when the miner offers it and the user chose none; the key of reuse
    // leaves the layout out (the same trends either way).
    let compact = TrendsLayout::declared_by(miner.metadata());
    let mut key_params = miner_params.clone();
    let mut stage_params = params.clone();
    if compact {
        key_params.remove(LAYOUT_PARAM);
        stage_params.entry(LAYOUT_PARAM).or_insert_with(|| json!(TrendsLayout::Compact.name()));
    }
    let normaliser = plugins.get(NORMALISER)?;
    // The two plugin files' SHA-256 (about 30 MB each, in the reuse key below and the run's
    // record) are each computed once per process: here, on two threads at once, since nothing
    // is mined before the key is known.
    std::thread::scope(|scope| {
        scope.spawn(|| {
            normaliser.sha256();
        });
        miner.sha256();
    });
    let normaliser_params =
        param_map(json!({"timepoints": t, "resample": resample, "mode": request.normalise}));
    // What makes two runs the same: the dataset's content (checked beside this), each plugin's
    // file and every resolved parameter.
    let reuse_key = json!({
        "normaliser": {"sha256": normaliser.sha256(),
                       "params": resolve(&normaliser, &normaliser_params)?},
        "miner": {"name": miner.metadata().name, "sha256": miner.sha256(), "params": key_params},
    });
    let stages = vec![
        StageSpec { plugin: normaliser, params: normaliser_params },
        StageSpec { plugin: miner.clone(), params: stage_params.clone() },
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
        let per_value = calibrate(&miner, &stage_params, sensors.len())?;
        let estimate = per_value * counts.dfr_values as f64;
        let report = json!({
            "dataset": request.dataset, "miner": request.miner, "objects": counts.objects,
            "sensors": sensors.len(), "pairs": pairs, "timepoints": timepoints,
            "ratios": counts.ratios, "dfr_values": counts.dfr_values, "values": counts.dfr_values,
            "value_label": label, "estimated_seconds": estimate, "dry_run": true,
        });
        return Ok(Mined {
            run: None,
            reused: false,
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
    if !request.force
        && let Some(id) =
            ws.reusable_mine_run(&request.dataset, &summary.content_hash, &reuse_key).await?
    {
        return reuse(ws, id, request, progress).await;
    }
    let source = {
        let file = file.clone();
        move || open_panel_file(&file).map_err(|e| e.to_string())
    };
    let started = Instant::now();
    let mut observer = StageProgress { progress, total: 2 };
    // The catalog's quick check, which the run's first write (`Run::start`) waits for, runs
    // on SQLite's thread while the normaliser fits on this one: on a catalog of 94 MB it took
    // 0.16–0.48 s, all of it before mining began. It is started (its connection taken, the
    // query handed to SQLite's thread) before the fit and awaited after it; its answer is kept
    // for `Run::start`, which reports a damaged catalog as before.
    let mut check = std::pin::pin!(ws.ensure_writable());
    let checked = started_on_its_thread(check.as_mut(), CHECK_START_WAITS).await;
    let fitted = FittedChain::fit_steps_observed(&steps, &source, &mut observer);
    if checked.is_none() {
        let _ = check.await;
    }
    let mut chain = fitted.with_context(|| {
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
    let schema = ModelSchema { sensors, timepoints: t };
    let outcome = mine_into(
        &run,
        &mut chain,
        &source,
        &Stored { ws, dataset: &request.dataset, schema: &schema, out: request.out.as_deref() },
        objects,
        pairs,
        progress,
    );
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
        "sensors": schema.sensors.len(), "pairs": pairs, "timepoints": timepoints,
        "ratios": counts.ratios, "dfr_values": counts.dfr_values, "values": counts.dfr_values,
        "rows": rows, "normalise": request.normalise, "resample": resample,
        "seconds": seconds, "chain_file": run.relative(&run.file(RUN_CHAIN)),
        "summaries_file": run.relative(&run.file(RUN_SUMMARIES)), "reuse_key": reuse_key,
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
        reused: false,
        miner: request.miner.clone(),
        value_label: label,
        objects: counts.objects,
        sensors: schema.sensors.len(),
        pairs,
        timepoints,
        ratios: counts.ratios,
        values: counts.dfr_values,
        seconds,
        report,
    })
}

/// How many times the catalog's quick check is waited for before the fit starts: once, for
/// the pool's check of the connection it takes (`test_before_acquire`); the next poll hands
/// the query itself to SQLite's thread.
const CHECK_START_WAITS: usize = 1;

/// Polls `future` until it is ready (its output) or has been woken and polled again after
/// `waits` waits (`None`: it is still running, on the thread that does its work, such as
/// SQLite's). Whatever the future does, this waits no longer than awaiting it would.
async fn started_on_its_thread<F: Future>(
    mut future: std::pin::Pin<&mut F>,
    waits: usize,
) -> Option<F::Output> {
    let mut waited = 0;
    std::future::poll_fn(|cx| match future.as_mut().poll(cx) {
        std::task::Poll::Ready(output) => std::task::Poll::Ready(Some(output)),
        std::task::Poll::Pending if waited >= waits => std::task::Poll::Ready(None),
        std::task::Poll::Pending => {
            waited += 1;
            std::task::Poll::Pending
        }
    })
    .await
}

/// The answer of a repeated `dfr mine`: the stored run `id` of the same dataset, plugins and
/// parameters, its report marked `reused`; with `--out`, its trends recomputed into that file.
async fn reuse(
    ws: &Workspace,
    id: i64,
    request: &MineRequest,
    progress: &dyn Progress,
) -> Result<Mined> {
    let started = Instant::now();
    let record = ws.run_record(id).await?.with_context(|| format!("run {id} is gone"))?;
    progress.step(&format!(
        "run {id}: '{}' was mined with the same plugins and parameters; reusing it (--force \
         mines again)",
        request.dataset
    ));
    let mut report = record.outputs;
    if let Some(object) = report.as_object_mut() {
        object.remove("out");
        object.insert("reused".into(), json!(true));
    }
    if let Some(out) = &request.out {
        let mut trends = contract_columns(recomputed_trends(ws, id, None, None).await?)?;
        write_table_file(out, &mut trends)?;
        report["out"] = json!(out.display().to_string());
    }
    let count = |key: &str| report[key].as_u64().unwrap_or(0);
    Ok(Mined {
        run: Some(id),
        reused: true,
        miner: request.miner.clone(),
        value_label: value_label(&request.miner),
        objects: count("objects"),
        sensors: count("sensors") as usize,
        pairs: count("pairs"),
        timepoints: report["timepoints"].clone(),
        ratios: count("ratios"),
        values: count("dfr_values"),
        seconds: started.elapsed().as_secs_f64(),
        report,
    })
}

/// The columns of a trends table `dfr mine --out` writes: `object_id,label,a,b,t,dfr` (the
/// contract's layout; the run's own tables keep `split` too), from trends in either layout.
fn contract_columns(trends: BatchReader) -> Result<BatchReader> {
    let trends = long_trends(trends);
    let schema = trends.schema();
    let keep: Vec<usize> = ["object_id", "label", "a", "b", "t", VALUE_COLUMN]
        .iter()
        .filter_map(|n| schema.index_of(n).ok())
        .collect();
    let projected: SchemaRef = Arc::new(schema.project(&keep)?);
    let batches = trends.map(move |b| b.and_then(|b| b.project(&keep)));
    Ok(Box::new(RecordBatchIterator::new(batches, projected)))
}

/// The full trends of mining run `run`, mined again from its dataset with its stored chain
/// (the normaliser's fitted ranges and the miner's parameters, each plugin checked to be the
/// very file the run used), for `pairs` only when given (in either order) and the objects of
/// `class` only when given — or read in full from its `trends.parquet` when it is a run stored
/// before trends were recomputed (the caller filters). Since the normaliser's ranges are the
/// run's fitted ones, mining a subset of the objects gives exactly their values in the run.
/// Refused, naming what changed, when the dataset or a plugin is no longer what the run was
/// mined from: the trends would not be the run's.
pub async fn recomputed_trends(
    ws: &Workspace,
    run: i64,
    pairs: Option<&[(String, String)]>,
    class: Option<&str>,
) -> Result<BatchReader> {
    let found = ws.trends_run(run).await?;
    if found.trends_file.is_file() {
        return Ok(Box::new(open_panel_file(&found.trends_file)?));
    }
    let record = ws.run_record(run).await?.with_context(|| format!("no run {run}"))?;
    let cannot = |why: String| {
        AppError::invalid(format!(
            "run {run}: its trends cannot be recomputed: {why}; mine '{}' again (dfr mine {} \
             --force)",
            record.dataset, record.dataset
        ))
    };
    let summary = ws.require(&record.dataset).await?;
    if summary.content_hash != record.dataset_hash {
        return Err(cannot(format!("dataset '{}' has changed since it was mined", record.dataset)));
    }
    let chain_file = ws.root().join("runs").join(run.to_string()).join(RUN_CHAIN);
    let text = ws.read_run_file(run, &chain_file).await?;
    let mut model: SavedModel = serde_json::from_slice(&text)
        .map_err(|e| cannot(format!("{}: {e}", chain_file.display())))?;
    // The plugins are the files the run recorded, each checked against its checksum.
    let mut libraries = Discovery::default();
    for used in record.plugins.as_array().map(Vec::as_slice).unwrap_or_default() {
        let (Some(name), Some(path), Some(sha256)) =
            (used["name"].as_str(), used["path"].as_str(), used["sha256"].as_str())
        else {
            return Err(cannot("the run does not record its plugins' files".into()));
        };
        let library = PluginLibrary::load(Path::new(path))
            .map_err(|e| cannot(format!("plugin '{name}': {e}")))?;
        if library.sha256() != sha256 {
            return Err(cannot(format!(
                "plugin '{name}' ({path}) has changed since: sha256 {}…, the run used {}…",
                &library.sha256()[..12.min(library.sha256().len())],
                &sha256[..12.min(sha256.len())]
            )));
        }
        libraries.plugins.push(FoundPlugin { library, origin: SearchOrigin::Flag });
    }
    if let Some(pairs) = pairs {
        restrict_pairs(&mut model, &libraries, pairs);
    }
    let file = ws.dataset_file(&record.dataset).await?;
    long_layout(&mut model);
    let mut chain = FittedChain::restore(&model, &libraries)?;
    let class = class.map(str::to_string);
    let source = move || -> Result<BatchReader, String> {
        let panel: BatchReader = Box::new(open_panel_file(&file).map_err(|e| e.to_string())?);
        Ok(match &class {
            None => panel,
            Some(class) => of_class(panel, class.clone()),
        })
    };
    Ok(long_trends(chain.stream(&source)?))
}

/// Asks a saved mining chain's miner for the long layout when it takes the layout parameter:
/// what a run's `chain.json` keeps and what recomputing its trends restores, so that every
/// reader of a run's chain (recomputed trends, figures, exports, partitions mined from it) gets
/// rows, however the run's own stream travelled.
fn long_layout(model: &mut SavedModel) {
    if let Some(SavedStep::Plugin { params, .. }) = model.steps.last_mut()
        && params.contains_key(LAYOUT_PARAM)
    {
        params.insert(LAYOUT_PARAM.into(), json!(TrendsLayout::Long.name()));
    }
}

/// The rows of a panel (or any table with a `label` column) whose label is `class`: whole
/// objects, since an object's rows share its label.
fn of_class(panel: BatchReader, class: String) -> BatchReader {
    let schema = panel.schema();
    let label = schema.index_of("label").ok();
    let batches = panel.filter_map(move |batch| {
        let kept = batch.and_then(|batch| {
            let Some(labels) = label.and_then(|i| batch.column(i).as_string_opt::<i32>()) else {
                return Ok(batch);
            };
            let keep: arrow::array::BooleanArray =
                labels.iter().map(|l| Some(l == Some(class.as_str()))).collect();
            arrow::compute::filter_record_batch(&batch, &keep)
        });
        match kept {
            Ok(b) if b.num_rows() == 0 => None,
            other => Some(other),
        }
    });
    Box::new(RecordBatchIterator::new(batches, schema))
}

/// Mines only `pairs` (in the dataset's column order) when the miner declares the `pairs`
/// parameter and the run mined more; a miner without it mines every pair and the caller
/// filters.
fn restrict_pairs(model: &mut SavedModel, libraries: &Discovery, pairs: &[(String, String)]) {
    let Some(schema) = &model.schema else { return };
    let position = |name: &str| schema.sensors.iter().position(|s| s.name == name);
    let wanted: Vec<String> = pairs
        .iter()
        .filter_map(|(a, b)| {
            let (i, j) = (position(a)?, position(b)?);
            Some(if i < j { format!("{a},{b}") } else { format!("{b},{a}") })
        })
        .collect();
    if wanted.is_empty() {
        return;
    }
    let Some(SavedStep::Plugin { plugin, params, .. }) = model.steps.last_mut() else { return };
    let declares = libraries
        .get(plugin)
        .is_ok_and(|l| l.metadata().parameters.iter().any(|p| p.name == "pairs"));
    let mined: Option<Vec<String>> = params.get("pairs").and_then(|p| {
        p.as_array().map(|a| a.iter().filter_map(|v| v.as_str().map(str::to_string)).collect())
    });
    let within = mined.is_none_or(|m| wanted.iter().all(|w| m.contains(w)));
    if declares && within {
        params.insert("pairs".into(), json!(wanted));
    }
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

/// What a mining run keeps besides its summaries: the fitted chain (with the dataset's name
/// and schema, to recompute the trends from) and, when asked, the trends in a user's file.
struct Stored<'a> {
    ws: &'a Workspace,
    dataset: &'a str,
    schema: &'a ModelSchema,
    out: Option<&'a Path>,
}

/// Summarises the trends into the run's folder (and writes them to `out`); returns the rows,
/// the class-level trends and the counts of eq. 6 (taken from the normalised panel on its way
/// into the miner).
///
/// This thread pulls the trends out of the plugins (the miner mines each chunk on every core);
/// one thread summarises them (object summaries to `summaries.parquet`, class-level trends for
/// the catalog) and, with `out`, one writes that file. Each batch goes to every consumer; a
/// bounded channel to each keeps memory to a few batches. The first error anywhere stops the
/// stream, and the consumers that did not fail are told to drop what they wrote; the `out`
/// file is put in place only once everything succeeded. The full trends are not stored: the
/// run keeps its fitted chain (`chain.json`), from which [`recomputed_trends`] mines them
/// again.
fn mine_into(
    run: &Run<'_>,
    chain: &mut FittedChain,
    source: &dyn Fn() -> Result<BatchReader, String>,
    stored: &Stored<'_>,
    objects: u64,
    pairs: u64,
    progress: &dyn Progress,
) -> Result<(u64, Vec<ClassPairTrend>, Counts)> {
    let summaries_file = run.file(RUN_SUMMARIES);
    let mut model = chain.to_model(
        stored.dataset,
        json!({"run": run.id(), "what": "the fitted chain of a mining run"}),
        stored.schema.clone(),
    );
    long_layout(&mut model);
    let chain_file = run.file(RUN_CHAIN);
    let text = serde_json::to_vec(&model).map_err(|e| AppError::invalid(e.to_string()))?;
    std::fs::write(&chain_file, text)
        .with_context(|| format!("cannot write {}", chain_file.display()))?;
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
    // sorts each buffer and writes it into the file as sorted row groups, on a thread of its
    // own while the collector fills the next).
    let summaries = BackgroundSummaryWriter::create(&summaries_file)?;
    let started = Instant::now();
    let outcome = std::thread::scope(|scope| {
        let (to_collector, for_collector) = std::sync::mpsc::sync_channel::<Delivery>(IN_FLIGHT);
        let mut to_writer = None;
        let writer = match stored.out {
            None => None,
            Some(out) => {
                let (to, from) = std::sync::mpsc::sync_channel::<Delivery>(IN_FLIGHT);
                to_writer = Some(to);
                let batches: BatchReader = Box::new(RecordBatchIterator::new(from, schema));
                let mut batches = contract_columns(batches)?;
                let write = move || -> Result<(StagedTable, f64)> {
                    let staged = stage_table_file(out, &mut batches)?;
                    Ok((staged, started.elapsed().as_secs_f64()))
                };
                Some(
                    std::thread::Builder::new()
                        .name("trends-writer".into())
                        .spawn_scoped(scope, write)?,
                )
            }
        };
        let collector = {
            let work = move || -> Result<(u64, Vec<ClassPairTrend>, FileDigest, f64)> {
                let mut collector = TrendCollector::new(0.0, summaries);
                let mut rows = 0u64;
                for delivery in for_collector {
                    let batch = delivery?;
                    // Rows of the long layout: one per value, whichever layout came.
                    rows += trend_values(&batch) as u64;
                    collector.observe(&batch)?;
                    progress.advance(collector.objects());
                }
                let (summaries, classes) = collector.finish()?;
                let written = summaries.finish()?;
                Ok((rows, classes, written.digest, started.elapsed().as_secs_f64()))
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
                    let to_out = to_writer.as_ref().map(|w| w.send(Ok(batch.clone())));
                    if to_out.is_some_and(|sent| sent.is_err())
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
        let abandon = || Err(ArrowError::ExternalError("the run failed".into()));
        if let Some(e) = failed {
            if let Some(w) = &to_writer {
                let _ = w.send(abandon());
            }
            let _ = to_collector.send(abandon());
            drop((to_writer, to_collector));
            let _ = (writer.map(|w| w.join()), collector.join());
            return Err(AppError::from(e));
        }
        drop((to_writer, to_collector));
        let written = writer
            .map(|w| w.join().map_err(|_| AppError::invalid("the trends writer panicked")))
            .transpose()?
            .transpose()?;
        let summarised =
            collector.join().map_err(|_| AppError::invalid("the trend collector panicked"))??;
        // Both succeeded: the user's file goes in place (dropped on any error above).
        Ok((written, summarised))
    });
    progress.finish();
    let (written, (rows, classes, digest, summarised_seconds)) = outcome?;
    // Recording the run takes the summaries' digest from their writer, not from a re-read.
    stored.ws.remember_written(&summaries_file, digest);
    progress.step(&format!(
        "wrote {} ({rows} trend rows summarised, {}) and {} class-level trends in \
         {summarised_seconds:.2} s",
        summaries_file.display(),
        file_size(&summaries_file),
        classes.len()
    ));
    if let (Some((staged, seconds)), Some(out)) = (written, stored.out) {
        let out_rows = staged.rows();
        staged.commit()?;
        progress.step(&format!(
            "wrote {} ({out_rows} rows, {}) in {seconds:.2} s",
            out.display(),
            file_size(out)
        ));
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
        values += trend_values(&b?);
    }
    Ok(started.elapsed().as_secs_f64() / values.max(1) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timepoints_are_a_number_of_at_least_two_or_all() {
        assert_eq!(parse_timepoints("all").expect("all"), 0);
        assert_eq!(parse_timepoints("10").expect("10"), 10);
        for bad in ["1", "-3", "ten", ""] {
            let e = parse_timepoints(bad).expect_err(bad).to_string();
            assert!(e.contains(&format!("(got '{bad}')")), "{e}");
        }
    }
}
