//! Mining one partition of a dataset that lives outside a workspace (a partitioned Parquet
//! dataset on a cluster, read by Dask or Spark): the building blocks of distributed mining
//! (docs/scale.md). Mining is per object once the normaliser is fitted, and the normaliser's
//! fit is a reduction (per-sensor minimum and maximum of the resampled readings), so the whole
//! method is "reduce, then map over partitions":
//!
//! 1. [`fit_partition`] fits the stock normaliser plugin on one partition (the same library
//!    `dfr mine` fits, with the same parameters) and keeps what it saw: the sensors and, per
//!    continuous sensor, the range — or that it saw no reading of it;
//! 2. [`merge_fits`] combines the partitions' fits (the least minimum, the greatest maximum;
//!    discrete sensors' states united) into the fitted chain of a mining run, normaliser then
//!    miner, in the format of a run's `chain.json` ([`SavedModel`]);
//! 3. [`mine_partition`] streams one partition through that chain, restored from its JSON with
//!    the same plugin libraries: the miner's trends table (docs/plugins.md), which is exactly
//!    those objects' rows of `dfr mine --out` on the whole dataset.
//!
//! A partition is a table in the long layout `dfr import` reads (`object_id, label, [split,] t,
//! <sensors…>`), checked by the Parquet importer's own validation; an object must lie whole in
//! one partition (the caller partitions by object id).

use arrow::array::{AsArray, RecordBatch, RecordBatchIterator, RecordBatchReader};
use arrow::datatypes::Float64Type;
use dfr_core::Split;
use dfr_core::panel::{PanelBatchBuilder, RecordedObject, SensorKind, SensorMeta};
use dfr_core::sources::parquet::ParquetSource;
use dfr_core::sources::{DiscreteDeclaration, ImportOptions, PanelSource};
use dfr_host::pipeline::{FittedChain, ModelSchema, SavedModel, SavedStep, StageSpec, Step};
use dfr_host::plugin_host::{Discovery, HostError, PluginLibrary};
use dfr_host::protocol::PivotKind;
use dfr_plugin_sdk::BatchReader;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value, json};
use std::collections::BTreeSet;

use crate::error::{AppError, Context as _, Result, bail};
use crate::features::{FeatureOptions, Features, matrix_steps};
use crate::mine::{NORMALISER, find_miner, normaliser_settings};
use crate::runs::{MINE_TRENDS, RUN_SUMMARIES};

/// What one partition contributes to the normaliser's fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PartitionFit {
    /// The partition's sensors in column order (discrete ones with the states found in it).
    pub sensors: Vec<SensorMeta>,
    /// Per sensor: `[min, max]` of its resampled readings among the objects fitted on, `None`
    /// for a discrete sensor or when no such reading was seen.
    pub ranges: Vec<Option<[f64; 2]>>,
    /// Objects of the partition.
    pub objects: u64,
    /// Objects the ranges were fitted on (every one in `whole` mode, the train ones in `train`).
    pub fitted_objects: u64,
}

/// The normaliser's parameters for T, the resampling and the fit mode (`whole` or `train`):
/// those given, else the plugin's defaults.
fn normaliser_params(
    plugins: &Discovery,
    timepoints: Option<i64>,
    resample: Option<&str>,
    mode: &str,
) -> Result<Map<String, Value>> {
    let (t, resample) = normaliser_settings(plugins, timepoints, resample)?;
    let given = json!({"timepoints": t, "resample": resample, "mode": mode});
    let given = given.as_object().cloned().unwrap_or_default();
    resolved(&*plugins.get(NORMALISER)?, &given)
}

/// `given` checked against what `plugin` declares and completed with its defaults.
fn resolved(plugin: &PluginLibrary, given: &Map<String, Value>) -> Result<Map<String, Value>> {
    plugin.metadata().resolve_params(given).map_err(|message| HostError::Params { message }.into())
}

/// The objects of a long-layout table, validated as `dfr import` validates a Parquet file
/// (`shown` names the table in messages), with `discrete` declared: the partition's sensors
/// and its objects as panel batches (`None` when it has no rows). With `all_train` every
/// object is put in the training split, as `dfr features` fits a feature set on every object.
fn panel_of(
    batches: Box<dyn RecordBatchReader + Send>,
    shown: &str,
    discrete: Vec<DiscreteDeclaration>,
    all_train: bool,
    keep: &dyn Fn(&RecordedObject) -> bool,
) -> Result<Option<Partition>> {
    let schema = batches.schema();
    let batches: Vec<RecordBatch> = batches.collect::<std::result::Result<_, _>>()?;
    if batches.iter().all(|b| b.num_rows() == 0) {
        return Ok(None);
    }
    let options = ImportOptions { discrete, ..ImportOptions::default() };
    let mut source = ParquetSource::from_memory(&schema, batches, shown, &options)?;
    let sensors = source.sensors().to_vec();
    let mut builder = PanelBatchBuilder::new(&sensors);
    let mut panel = Vec::new();
    let (mut objects, mut kept) = (0u64, 0u64);
    while let Some(mut object) = source.next_object()? {
        objects += 1;
        if all_train {
            object.split = Some(Split::Train);
        }
        if keep(&object) {
            kept += 1;
            builder.push(&object);
            if builder.rows() >= 8192 {
                panel.push(builder.finish());
            }
        }
    }
    if builder.rows() > 0 {
        panel.push(builder.finish());
    }
    Ok(Some(Partition { sensors, panel, objects, kept }))
}

/// A partition read as a panel.
struct Partition {
    /// Its sensors, in column order.
    sensors: Vec<SensorMeta>,
    /// The objects `keep` kept, as panel batches.
    panel: Vec<RecordBatch>,
    /// Objects read.
    objects: u64,
    /// Objects kept.
    kept: u64,
}

fn reader(batches: Vec<RecordBatch>, sensors: &[SensorMeta]) -> BatchReader {
    let schema = PanelBatchBuilder::new(sensors).schema();
    Box::new(RecordBatchIterator::new(batches.into_iter().map(Ok), schema))
}

/// Fits the stock normaliser plugin on one partition (a long-layout table; `shown` names it in
/// messages) with T, the resampling and the mode (`whole`, or `train`: the objects whose split
/// is train) that `dfr mine` would use, and returns what the partition contributes to the fit.
/// A partition with no objects to fit on contributes nothing.
pub fn fit_partition(
    plugins: &Discovery,
    batches: Box<dyn RecordBatchReader + Send>,
    shown: &str,
    timepoints: Option<i64>,
    resample: Option<&str>,
    mode: &str,
) -> Result<PartitionFit> {
    let params = normaliser_params(plugins, timepoints, resample, mode)?;
    fit_share(plugins, batches, shown, &params, mode == "train")
}

/// The normaliser plugin (with its resolved `params`) fitted on one partition's objects — the
/// train ones only when `train_only` — and what it saw.
fn fit_share(
    plugins: &Discovery,
    batches: Box<dyn RecordBatchReader + Send>,
    shown: &str,
    params: &Map<String, Value>,
    train_only: bool,
) -> Result<PartitionFit> {
    let keep = |o: &RecordedObject| !train_only || o.split == Some(Split::Train);
    let Some(Partition { sensors, panel, objects, kept }) =
        panel_of(batches, shown, Vec::new(), false, &keep)?
    else {
        return Ok(PartitionFit {
            sensors: Vec::new(),
            ranges: Vec::new(),
            objects: 0,
            fitted_objects: 0,
        });
    };
    let mut ranges = vec![None; sensors.len()];
    if kept > 0 {
        // The fitted objects only, in `whole` mode: the plugin fits on all it is given.
        let whole = {
            let mut p = params.clone();
            p.insert("mode".into(), json!("whole"));
            p
        };
        let mut normaliser = plugins.get(NORMALISER)?.instantiate(&whole)?;
        let state = normaliser
            .fit(reader(panel.clone(), &sensors))
            .with_context(|| format!("{shown}: fitting the normaliser"))?;
        let state: Value = serde_json::from_slice(&state)?;
        let fitted =
            state["sensors"].as_array().context("the normaliser's state has no sensors")?;
        let mut unseen = Vec::new();
        for (i, entry) in fitted.iter().enumerate() {
            let range = &entry[1];
            if let (Some(min), Some(max)) = (range["min"].as_f64(), range["max"].as_f64()) {
                // The plugin records a sensor with no reading as the range 0…0; whether it
                // saw one is read off the normalised panel below.
                if min == 0.0 && max == 0.0 {
                    unseen.push(i);
                }
                if let Some(r) = ranges.get_mut(i) {
                    *r = Some([min, max]);
                }
            }
        }
        if !unseen.is_empty() {
            let normalised = normaliser.apply(reader(panel, &sensors))?;
            let mut seen = vec![false; sensors.len()];
            for batch in normalised {
                let batch = batch?;
                for &i in &unseen {
                    let column = batch.column_by_name(&sensors[i].name);
                    if let Some(values) = column.and_then(|c| c.as_primitive_opt::<Float64Type>()) {
                        seen[i] |= values.iter().flatten().any(f64::is_finite);
                    }
                }
            }
            for i in unseen {
                if !seen[i] {
                    ranges[i] = None;
                }
            }
        }
    }
    Ok(PartitionFit { sensors, ranges, objects, fitted_objects: kept })
}

/// The fitted chain of a mining run over every partition: the partitions' fits combined into
/// the normaliser's state (the least minimum and greatest maximum of each continuous sensor,
/// 0…0 for one no partition saw a reading of, as the plugin fits it; a discrete sensor's
/// states united and sorted when the partitions found different ones, as importing the whole
/// dataset sorts them), then `miner` with `params`. The same T, resampling and mode as the
/// fits. Partitions whose sensors differ are refused, naming the first that differs.
#[allow(clippy::too_many_arguments)]
pub fn merge_fits(
    plugins: &Discovery,
    fits: &[PartitionFit],
    timepoints: Option<i64>,
    resample: Option<&str>,
    mode: &str,
    miner: &str,
    params: &Map<String, Value>,
) -> Result<SavedModel> {
    let normaliser = plugins.get(NORMALISER)?;
    let normaliser_params = normaliser_params(plugins, timepoints, resample, mode)?;
    let miner = find_miner(plugins, miner)?;
    if miner.metadata().fitted {
        bail!(
            "miner '{}' is fitted: distributed mining fits the normaliser only (a fitted miner \
             needs a distributed fit of its own)",
            miner.metadata().name
        );
    }
    let miner_params = resolved(&miner, params)?;
    let (sensors, state) = combine(fits)?;
    let step =
        |plugin: &PluginLibrary, params: Map<String, Value>, state: String| SavedStep::Plugin {
            plugin: plugin.metadata().name.clone(),
            version: plugin.metadata().version.clone(),
            sha256: plugin.sha256().to_string(),
            params,
            state,
        };
    let timepoints = normaliser_params["timepoints"].as_i64().unwrap_or(0);
    let steps = vec![
        step(&normaliser, normaliser_params, hex(&serde_json::to_vec(&state)?)),
        step(&miner, miner_params, String::new()),
    ];
    let model = FittedChain::restore(
        &SavedModel {
            format: dfr_host::pipeline::MODEL_FORMAT.to_string(),
            dataset: String::new(),
            description: Value::Null,
            schema: None,
            steps,
        },
        plugins,
    )?
    .to_model(
        "partitions",
        json!({"what": "the fitted chain of a distributed mining run", "partitions": fits.len()}),
        ModelSchema { sensors, timepoints },
    );
    Ok(model)
}

/// The partitions' fits combined into the normaliser's fitted state (JSON, as the plugin
/// writes it) and the sensors: the least minimum and greatest maximum of each continuous
/// sensor, 0…0 for one no partition saw a reading of (as the plugin fits it), a discrete
/// sensor's states united and sorted when the partitions found different ones; an error when
/// no partition had an object to fit on. Partitions whose sensors differ are refused, naming
/// the first that differs.
fn combine(fits: &[PartitionFit]) -> Result<(Vec<SensorMeta>, Value)> {
    let mut sensors: Option<Vec<SensorMeta>> = None;
    let mut ranges: Vec<Option<[f64; 2]>> = Vec::new();
    let mut fitted_objects = 0u64;
    for (n, fit) in fits.iter().enumerate().filter(|(_, f)| f.objects > 0) {
        fitted_objects += fit.fitted_objects;
        let Some(known) = sensors.as_mut() else {
            sensors = Some(fit.sensors.clone());
            ranges = fit.ranges.clone();
            continue;
        };
        let names = |s: &[SensorMeta]| s.iter().map(|s| s.name.clone()).collect::<Vec<_>>();
        let kinds = |s: &[SensorMeta]| s.iter().map(|s| s.kind.name()).collect::<Vec<_>>();
        if names(known) != names(&fit.sensors) || kinds(known) != kinds(&fit.sensors) {
            bail!(
                "partition {n} has sensors {:?} ({:?}), the partitions before it {:?} ({:?}): \
                 every partition must have the same columns",
                names(&fit.sensors),
                kinds(&fit.sensors),
                names(known),
                kinds(known)
            );
        }
        for (sensor, other) in known.iter_mut().zip(&fit.sensors) {
            if let (SensorKind::Discrete { states }, Some(more)) =
                (&mut sensor.kind, other.kind.states())
                && states.as_slice() != more
            {
                let united: BTreeSet<String> = states.iter().chain(more).cloned().collect();
                *states = united.into_iter().collect();
            }
        }
        for (range, other) in ranges.iter_mut().zip(&fit.ranges) {
            *range = match (*range, *other) {
                (Some([a, b]), Some([c, d])) => Some([a.min(c), b.max(d)]),
                (r, None) | (None, r) => r,
            };
        }
    }
    let Some(sensors) = sensors else {
        bail!("the partitions hold no objects to fit the normaliser on");
    };
    if fitted_objects == 0 {
        bail!(
            "no partition has objects whose split is train to fit the normaliser on (use \
             normalise = \"whole\" to fit on every object)"
        );
    }
    let state = json!({
        "sensors": sensors.iter().zip(&ranges).map(|(s, r)| match (&s.kind, r) {
            (SensorKind::Continuous, Some([min, max])) => json!([s.name, {"min": min, "max": max}]),
            (SensorKind::Continuous, None) => json!([s.name, {"min": 0.0, "max": 0.0}]),
            (SensorKind::Discrete { .. }, _) => json!([s.name, null]),
        }).collect::<Vec<_>>(),
    });
    Ok((sensors, state))
}

/// One partition (a long-layout table; `shown` names it in messages) mined through `chain`, the
/// fitted chain [`merge_fits`] made (or a run's `chain.json`), restored with the plugins of
/// `plugins`: the miner's trends table. Discrete sensors are read with the chain's states, so a
/// partition that lacks a state encodes the others as the whole dataset does.
pub fn mine_partition(
    plugins: &Discovery,
    batches: Box<dyn RecordBatchReader + Send>,
    shown: &str,
    chain: &SavedModel,
) -> Result<BatchReader> {
    let mut restored = FittedChain::restore(chain, plugins)?;
    let (panel, sensors) = chain_panel(batches, shown, chain, false)?;
    stream_panel(&mut restored, panel, sensors)
}

/// A partition read as the panel `chain` takes: its discrete sensors with the chain's states
/// (so that a partition lacking a state encodes the others as the whole dataset does), its
/// sensors checked to be those the chain was fitted on; every object in the training split
/// with `all_train`. An empty partition is an empty panel.
fn chain_panel(
    batches: Box<dyn RecordBatchReader + Send>,
    shown: &str,
    chain: &SavedModel,
    all_train: bool,
) -> Result<(Vec<RecordBatch>, Vec<SensorMeta>)> {
    let schema = chain.schema()?;
    let discrete = schema
        .sensors
        .iter()
        .filter_map(|s| {
            s.kind.states().map(|states| DiscreteDeclaration {
                name: s.name.clone(),
                states: Some(states.to_vec()),
            })
        })
        .collect();
    let Some(Partition { sensors, panel, .. }) =
        panel_of(batches, shown, discrete, all_train, &|_| true)?
    else {
        return Ok((Vec::new(), schema.sensors.clone()));
    };
    let names = |s: &[SensorMeta]| s.iter().map(|s| s.name.clone()).collect::<Vec<_>>();
    if sensors != schema.sensors {
        return Err(AppError::invalid(format!(
            "{shown}: its sensors {:?} are not those the chain was fitted on {:?}",
            names(&sensors),
            names(&schema.sensors)
        )));
    }
    Ok((panel, sensors))
}

/// One pass of `panel` through the restored chain (a join reads its input once per branch:
/// the batches are shared, not copied).
fn stream_panel(
    chain: &mut FittedChain,
    panel: Vec<RecordBatch>,
    sensors: Vec<SensorMeta>,
) -> Result<BatchReader> {
    let source =
        move || -> std::result::Result<BatchReader, String> { Ok(reader(panel.clone(), &sensors)) };
    Ok(chain.stream(&source)?)
}

// ---------------------------------------------------------------------------------------
// Feature matrices across partitions.
//
// A feature set's chain ([`matrix_steps`]: the normaliser, then the set's own stages, pivoted
// into one row per object) has at most two kinds of fitted stage that a stock set uses: the
// normaliser (a reduction: [`fit_features_partition`], [`features_chain`]) and the dFr
// filter's class-wise selection (`filter` in `select` mode: a pair is kept when at least a
// share s of the training objects' trends pass θ — a second reduction of per-pair counts,
// [`tally_partition`], [`select_features`]). Every object is fitted on, as `dfr features`
// fits on every object. A set with another fitted stage (PCA, a team's fitted transform) is
// refused by name: its fit is not a reduction dfr knows.

/// The filter plugin's name: with the normaliser, the fitted stage fitted across partitions.
const FILTER: &str = "filter";

/// The steps of a feature set, whose first stage must be the normaliser.
fn feature_steps_checked(
    plugins: &Discovery,
    features: &Features,
    options: &FeatureOptions,
) -> Result<(Vec<Step>, Map<String, Value>)> {
    let steps = matrix_steps(plugins, features, options)?;
    let normaliser = match steps.first() {
        Some(Step::Plugin(spec) | Step::Isolated(spec))
            if spec.plugin.metadata().name == NORMALISER =>
        {
            resolved(&spec.plugin, &spec.params)?
        }
        _ => bail!(
            "feature set '{}': its first stage is not the normaliser, which distributed \
             features fit across partitions",
            features.name()
        ),
    };
    Ok((steps, normaliser))
}

/// What one partition (a long-layout table; `shown` names it in messages) contributes to the
/// normaliser's fit of feature set `features`: the normaliser's own parameters in that set,
/// fitted on every object of the partition (a feature matrix is fitted on every object).
pub fn fit_features_partition(
    plugins: &Discovery,
    batches: Box<dyn RecordBatchReader + Send>,
    shown: &str,
    features: &Features,
    options: &FeatureOptions,
) -> Result<PartitionFit> {
    let (_, mut params) = feature_steps_checked(plugins, features, options)?;
    // Every object is fitted on: what `train` mode does when every object is train.
    params.insert("mode".into(), json!("whole"));
    fit_share(plugins, batches, shown, &params, false)
}

/// The chain of feature set `features` with the normaliser's state combined from the
/// partitions' fits ([`fit_features_partition`]), in the format of a saved model. A dFr
/// selection (`filter` in select mode) is left unfitted (an empty state) until
/// [`select_features`] fits it from the partitions' tallies; any other fitted stage is refused.
pub fn features_chain(
    plugins: &Discovery,
    fits: &[PartitionFit],
    features: &Features,
    options: &FeatureOptions,
) -> Result<SavedModel> {
    let (steps, normaliser) = feature_steps_checked(plugins, features, options)?;
    let (sensors, state) = combine(fits)?;
    let state = hex(&serde_json::to_vec(&state)?);
    let mut first = true;
    let saved = saved_steps(&steps, &mut |spec: &StageSpec| {
        let meta = spec.plugin.metadata();
        if std::mem::take(&mut first) {
            return Ok(state.clone());
        }
        if !meta.fitted || meta.name == FILTER {
            // The filter's analysis mode fits nothing; its select mode is fitted later.
            return Ok(String::new());
        }
        bail!(
            "feature set '{}': its stage '{}' is fitted, and distributed features fit only the \
             normaliser and the dFr selection across partitions (compute this set with \
             `dfr features` or Workspace.features)",
            features.name(),
            meta.name
        )
    })?;
    let timepoints = normaliser["timepoints"].as_i64().unwrap_or(0);
    let model = SavedModel {
        format: dfr_host::pipeline::MODEL_FORMAT.to_string(),
        dataset: "partitions".into(),
        description: json!({
            "what": "the fitted chain of a feature set over partitions",
            "features": features.name(),
            "partitions": fits.len(),
        }),
        schema: Some(ModelSchema { sensors, timepoints }),
        steps: saved,
    };
    FittedChain::restore(&model, plugins)?;
    Ok(model)
}

/// `steps` as saved steps, each plugin stage's state given by `state`.
fn saved_steps(
    steps: &[Step],
    state: &mut dyn FnMut(&StageSpec) -> Result<String>,
) -> Result<Vec<SavedStep>> {
    steps
        .iter()
        .map(|step| {
            Ok(match step {
                Step::Plugin(spec) | Step::Isolated(spec) => SavedStep::Plugin {
                    plugin: spec.plugin.metadata().name.clone(),
                    version: spec.plugin.metadata().version.clone(),
                    sha256: spec.plugin.sha256().to_string(),
                    params: resolved(&spec.plugin, &spec.params)?,
                    state: state(spec)?,
                },
                Step::Pivot(kind) => SavedStep::Pivot {
                    pivot: match kind {
                        PivotKind::Panel => "panel".into(),
                        PivotKind::Trends => "trends".into(),
                    },
                },
                Step::Concat(branches) => SavedStep::Concat {
                    concat: branches
                        .iter()
                        .map(|b| saved_steps(b, state))
                        .collect::<Result<Vec<_>>>()?,
                },
            })
        })
        .collect()
}

/// A dFr selection still to fit: where it is, the steps before it (its input), and its
/// parameters.
struct PendingSelection {
    /// Indices to it: a step, or a join's step, branch and the step in the branch.
    path: Vec<usize>,
    /// The steps whose output it reads.
    prefix: Vec<SavedStep>,
    /// Its resolved parameters.
    params: Map<String, Value>,
}

/// The unfitted selections of a chain, in order. A selection whose input passes through
/// another unfitted one is refused (each is fitted from what the fitted chain before it gives).
fn pending_selections(steps: &[SavedStep]) -> Result<Vec<PendingSelection>> {
    fn visit(
        steps: &[SavedStep],
        before: &[SavedStep],
        path: &[usize],
        out: &mut Vec<PendingSelection>,
    ) -> Result<()> {
        for (i, step) in steps.iter().enumerate() {
            let mut here = path.to_vec();
            here.push(i);
            let mut prefix = before.to_vec();
            prefix.extend_from_slice(&steps[..i]);
            match step {
                SavedStep::Plugin { plugin, params, state, .. }
                    if plugin == FILTER && params["mode"] == "select" && state.is_empty() =>
                {
                    if has_pending(&prefix) {
                        bail!(
                            "a dFr selection reads the output of another one: distributed \
                             features fit one selection per branch"
                        );
                    }
                    out.push(PendingSelection { path: here, prefix, params: params.clone() });
                }
                SavedStep::Concat { concat } => {
                    for (j, branch) in concat.iter().enumerate() {
                        let mut inner = here.clone();
                        inner.push(j);
                        visit(branch, &prefix, &inner, out)?;
                    }
                }
                _ => {}
            }
        }
        Ok(())
    }
    let mut out = Vec::new();
    visit(steps, &[], &[], &mut out)?;
    Ok(out)
}

/// Whether `steps` hold an unfitted selection (inside joins too).
fn has_pending(steps: &[SavedStep]) -> bool {
    steps.iter().any(|step| match step {
        SavedStep::Plugin { plugin, params, state, .. } => {
            plugin == FILTER && params["mode"] == "select" && state.is_empty()
        }
        SavedStep::Concat { concat } => concat.iter().any(|b| has_pending(b)),
        SavedStep::Pivot { .. } => false,
    })
}

/// One partition's counts for a dFr selection: its objects, the pairs its trends have (in
/// the order first seen) and, per pair, how many objects' trends pass the filter's θ.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SelectionTally {
    /// Objects whose trends were counted.
    pub objects: u64,
    /// The pairs, in the order their trends first appeared.
    pub pairs: Vec<(String, String)>,
    /// Per pair (by index in `pairs`), the objects whose trend passes.
    pub passed: Vec<u64>,
}

/// What one partition counts for every dFr selection `chain` ([`features_chain`]) has still to
/// fit, in order. A trend passes as the filter plugin itself decides: the partition's trends
/// stream through the fitted stages before the selection and then the same filter plugin in
/// `analysis` mode (which keeps exactly the trends that pass), so the criterion (max or mean,
/// signed or not, θ) is the plugin's own.
pub fn tally_partition(
    plugins: &Discovery,
    batches: Box<dyn RecordBatchReader + Send>,
    shown: &str,
    chain: &SavedModel,
) -> Result<Vec<SelectionTally>> {
    let pending = pending_selections(&chain.steps)?;
    if pending.is_empty() {
        return Ok(Vec::new());
    }
    let (panel, sensors) = chain_panel(batches, shown, chain, true)?;
    let mut tallies = Vec::new();
    for selection in &pending {
        let Some(SavedStep::Plugin { plugin, version, sha256, .. }) =
            step_at(&chain.steps, &selection.path)
        else {
            bail!("the chain's selection is not where it was found");
        };
        let mut analysis = selection.params.clone();
        analysis.insert("mode".into(), json!("analysis"));
        let mut steps = selection.prefix.clone();
        steps.push(SavedStep::Plugin {
            plugin: plugin.clone(),
            version: version.clone(),
            sha256: sha256.clone(),
            params: analysis,
            state: String::new(),
        });
        let model = SavedModel { steps, ..chain.clone() };
        let mut restored = FittedChain::restore(&model, plugins)?;
        let seen = std::sync::Arc::new(std::sync::Mutex::new(Seen::default()));
        let tap = {
            let seen = seen.clone();
            Box::new(move |batch: &RecordBatch| {
                if let Ok(mut seen) = seen.lock() {
                    seen.observe(batch, false);
                }
            })
        };
        let once =
            || -> std::result::Result<BatchReader, String> { Ok(reader(panel.clone(), &sensors)) };
        let before = selection.prefix.len().saturating_sub(1);
        let passing = restored.stream_tapped(before, tap, &once)?;
        let mut kept = Seen::default();
        for batch in passing {
            kept.observe(&batch?, true);
        }
        kept.close_object();
        let mut all = seen.lock().map(|mut s| std::mem::take(&mut *s)).unwrap_or_default();
        all.close_object();
        let passed =
            all.pairs.iter().map(|p| kept.index.get(p).map_or(0, |&i| kept.counts[i])).collect();
        tallies.push(SelectionTally { objects: all.objects, pairs: all.pairs, passed });
    }
    Ok(tallies)
}

/// The step at `path` ([`PendingSelection::path`]).
fn step_at<'s>(steps: &'s [SavedStep], path: &[usize]) -> Option<&'s SavedStep> {
    let (&first, rest) = path.split_first()?;
    let step = steps.get(first)?;
    match (step, rest) {
        (_, []) => Some(step),
        (SavedStep::Concat { concat }, [branch, rest @ ..]) => step_at(concat.get(*branch)?, rest),
        _ => None,
    }
}

/// The step at `path`, to change.
fn step_at_mut<'s>(steps: &'s mut [SavedStep], path: &[usize]) -> Option<&'s mut SavedStep> {
    let (&first, rest) = path.split_first()?;
    let step = steps.get_mut(first)?;
    match rest {
        [] => Some(step),
        [branch, rest @ ..] => match step {
            SavedStep::Concat { concat } => step_at_mut(concat.get_mut(*branch)?, rest),
            _ => None,
        },
    }
}

/// The objects and per-pair object counts of a trends stream (rows grouped by object).
#[derive(Debug, Default)]
struct Seen {
    objects: u64,
    pairs: Vec<(String, String)>,
    index: std::collections::HashMap<(String, String), usize>,
    counts: Vec<u64>,
    current: Option<String>,
    in_object: BTreeSet<usize>,
}

impl Seen {
    /// Counts the batch's rows; `per_object` counts each pair once per object it appears in.
    fn observe(&mut self, batch: &RecordBatch, per_object: bool) {
        let text = |name: &str| {
            batch
                .column_by_name(name)
                .and_then(|c| arrow::compute::cast(c, &arrow::datatypes::DataType::Utf8).ok())
        };
        let (Some(ids), Some(a), Some(b)) = (text("object_id"), text("a"), text("b")) else {
            return;
        };
        let (ids, a, b) = (ids.as_string::<i32>(), a.as_string::<i32>(), b.as_string::<i32>());
        for r in 0..batch.num_rows() {
            let id = ids.value(r);
            if self.current.as_deref() != Some(id) {
                self.close_object();
                self.current = Some(id.to_string());
                self.objects += 1;
            }
            let key = (a.value(r).to_string(), b.value(r).to_string());
            let i = match self.index.get(&key) {
                Some(&i) => i,
                None => {
                    let i = self.pairs.len();
                    self.pairs.push(key.clone());
                    self.index.insert(key, i);
                    self.counts.push(0);
                    i
                }
            };
            if per_object {
                self.in_object.insert(i);
            }
        }
    }

    /// Counts the pairs of the object that just ended.
    fn close_object(&mut self) {
        for i in std::mem::take(&mut self.in_object) {
            self.counts[i] += 1;
        }
    }
}

/// `chain` ([`features_chain`]) with its dFr selections fitted from the partitions' tallies
/// ([`tally_partition`], one list per partition): per selection, a pair is kept when the
/// objects whose trend passes are at least the share s of all objects — the filter plugin's
/// own rule, over the whole dataset — and the kept pairs become its state (`{"pairs": [[a,
/// b], …]}`, in the order first seen, the plugin's format). The result is restored once as a
/// check.
pub fn select_features(
    plugins: &Discovery,
    chain: &SavedModel,
    tallies: &[Vec<SelectionTally>],
) -> Result<SavedModel> {
    let pending = pending_selections(&chain.steps)?;
    let mut model = chain.clone();
    for (k, selection) in pending.iter().enumerate() {
        let mut objects = 0u64;
        let mut order: Vec<(String, String)> = Vec::new();
        let mut passed: std::collections::HashMap<(String, String), u64> = Default::default();
        for (n, partition) in tallies.iter().enumerate() {
            let Some(tally) = partition.get(k) else {
                bail!("partition {n} has no tally for selection {k}");
            };
            objects += tally.objects;
            for (pair, &count) in tally.pairs.iter().zip(&tally.passed) {
                let entry = passed.entry(pair.clone()).or_insert_with(|| {
                    order.push(pair.clone());
                    0
                });
                *entry += count;
            }
        }
        let share = selection.params["share"].as_f64().context("the filter has no share")?;
        let theta = selection.params["theta"].as_f64().unwrap_or(f64::NAN);
        if objects == 0 {
            bail!("no trends to select pairs on: the partitions hold no objects");
        }
        let n = objects as f64;
        let kept: Vec<(String, String)> = order
            .into_iter()
            .filter(|p| passed.get(p).is_some_and(|&c| c as f64 >= share * n))
            .collect();
        if kept.is_empty() {
            bail!(
                "the threshold θ = {theta} keeps no pair: none passes for a share {share} of the \
                 {objects} objects; lower theta"
            );
        }
        let state = hex(&serde_json::to_vec(&json!({ "pairs": kept }))?);
        match step_at_mut(&mut model.steps, &selection.path) {
            Some(SavedStep::Plugin { state: s, .. }) => *s = state,
            _ => bail!("the chain's selection is not where it was found"),
        }
    }
    FittedChain::restore(&model, plugins)?;
    Ok(model)
}

/// One partition (a long-layout table; `shown` names it in messages) through a fitted feature
/// chain ([`select_features`], or [`features_chain`] for a set without a selection): its rows
/// of the feature matrix, `object_id, label`, then the features (as `dfr features` writes
/// them).
pub fn features_partition(
    plugins: &Discovery,
    batches: Box<dyn RecordBatchReader + Send>,
    shown: &str,
    chain: &SavedModel,
) -> Result<BatchReader> {
    if !pending_selections(&chain.steps)?.is_empty() {
        bail!("the feature chain's dFr selection is not fitted yet (select_features first)");
    }
    let mut restored = FittedChain::restore(chain, plugins)?;
    let (panel, sensors) = chain_panel(batches, shown, chain, true)?;
    let stream = stream_panel(&mut restored, panel, sensors)?;
    let schema = stream.schema();
    if schema.fields().len() < 3 || schema.field(2).name() != "split" {
        bail!("the feature chain did not end in a features table");
    }
    let keep: Vec<usize> = (0..schema.fields().len()).filter(|&i| i != 2).collect();
    let projected = std::sync::Arc::new(schema.project(&keep)?);
    let batches = stream.map(move |batch| batch.and_then(|b| b.project(&keep)));
    Ok(Box::new(RecordBatchIterator::new(batches, projected)))
}

// ---------------------------------------------------------------------------------------
// A run mined on a cluster, registered in a workspace.

/// What [`register_run`] recorded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Registered {
    /// The run's id (what `dfr trends` and `dfr plot` take).
    pub run: i64,
    /// Trend rows stored.
    pub rows: u64,
    /// Objects summarised.
    pub objects: u64,
}

/// Records a mining run made elsewhere (on a cluster, [`mine_partition`] per partition) in the
/// workspace at `root` (created when missing), so that `dfr trends`, `dfr plot` and `dfr runs`
/// read it as any mining run: a `mine` run of dataset `name` with `chain` (a fitted mining
/// chain, [`merge_fits`]) as its `chain.json`, the trends stream `trends` (every partition's
/// trends, one after another: an object's rows together) stored as its `trends.parquet` — the
/// file runs mined before trends were recomputed keep, and which `dfr plot` reads, since the
/// dataset itself is not in the workspace to recompute them from — and summarised as it is
/// written, by the store's [`TrendSummariser`] (the collector and summaries writer `dfr mine`
/// uses), into its `summaries.parquet` and its class-level trends. `outputs` is merged into
/// the run's recorded outputs. A failure marks the run failed and keeps none of its files.
pub async fn register_run(
    root: &std::path::Path,
    plugins: &Discovery,
    name: &str,
    chain: &SavedModel,
    trends: BatchReader,
    outputs: &Value,
) -> Result<Registered> {
    dfr_store::check_dataset_name(name)?;
    FittedChain::restore(chain, plugins)?;
    let mut used = Vec::new();
    let mut parameters = Vec::new();
    let mut miner = Value::Null;
    for step in &chain.steps {
        let SavedStep::Plugin { plugin, version, sha256, params, .. } = step else {
            bail!("a mining chain holds plugin stages only");
        };
        let path = plugins.get(plugin)?.path().display().to_string();
        used.push(json!({"name": plugin, "version": version, "path": path, "sha256": sha256}));
        parameters.push(json!({"stage": plugin, "params": params}));
        miner = json!({"name": plugin, "version": version, "sha256": sha256, "params": params});
    }
    let miner_name = miner["name"].as_str().unwrap_or_default().to_string();
    let ws = dfr_store::Workspace::open_or_create(root).await?;
    let done =
        record(&ws, name, chain, trends, outputs, &used, &parameters, &miner, &miner_name).await;
    ws.close().await;
    done
}

#[allow(clippy::too_many_arguments)]
async fn record(
    ws: &dfr_store::Workspace,
    name: &str,
    chain: &SavedModel,
    trends: BatchReader,
    outputs: &Value,
    used: &[Value],
    parameters: &[Value],
    miner: &Value,
    miner_name: &str,
) -> Result<Registered> {
    let started = std::time::Instant::now();
    let (used, parameters) = (Value::Array(used.to_vec()), Value::Array(parameters.to_vec()));
    let run = crate::runs::Run::start(
        ws,
        &dfr_store::NewRun {
            kind: "mine",
            dataset: name,
            // No workspace dataset holds these objects: no content hash (so no later `dfr mine`
            // of a dataset of this name takes this run for its own).
            dataset_hash: "",
            parameters: &parameters,
            plugins: &used,
            pipeline: None,
            seed: None,
        },
    )
    .await?;
    let id = run.id();
    let written = async {
        std::fs::write(run.file(dfr_store::RUN_CHAIN), serde_json::to_vec_pretty(chain)?)
            .with_context(|| format!("writing run {id}'s chain"))?;
        let mut summariser = dfr_store::TrendSummariser::create(&run.file(RUN_SUMMARIES))?;
        let rows = {
            let mut tee = Summarised { inner: trends, summariser: &mut summariser };
            dfr_store::write_trends_file(&run.file(MINE_TRENDS), &mut tee)?
        };
        let objects = summariser.finish(ws, id).await?;
        Ok::<_, AppError>((rows, objects))
    }
    .await;
    let (rows, objects) = match written {
        Ok(done) => done,
        Err(e) => return Err(run.fail(e).await),
    };
    let seconds = started.elapsed().as_secs_f64();
    let pairs = chain.schema().map(|s| s.sensors.len() * s.sensors.len().saturating_sub(1) / 2)?;
    let timepoints = chain.schema().map(|s| s.timepoints)?;
    let mut report = json!({
        "run": id, "dataset": name, "objects": objects, "rows": rows,
        "sensors": chain.schema()?.sensors.len(), "pairs": pairs, "timepoints": timepoints,
        "chain_file": run.relative(&run.file(dfr_store::RUN_CHAIN)),
        "summaries_file": run.relative(&run.file(RUN_SUMMARIES)),
        "trends_file": run.relative(&run.file(MINE_TRENDS)),
        "miner": miner, "value_column": crate::mine::VALUE_COLUMN,
        "value_label": crate::mine::value_label(miner_name), "distributed": true,
    });
    if let (Some(report), Some(given)) = (report.as_object_mut(), outputs.as_object()) {
        for (k, v) in given {
            report.entry(k.clone()).or_insert_with(|| v.clone());
        }
    }
    let timings = json!({"register": seconds, "total": seconds});
    let id = run.finish(&timings, &report, &[]).await?;
    Ok(Registered { run: id, rows, objects })
}

/// A trends stream shown to a summariser as it is written.
struct Summarised<'s> {
    inner: BatchReader,
    summariser: &'s mut dfr_store::TrendSummariser,
}

impl Iterator for Summarised<'_> {
    type Item = std::result::Result<RecordBatch, arrow::error::ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        let batch = self.inner.next()?;
        Some(batch.and_then(|b| self.summariser.observe(&b).map(|()| b)))
    }
}

impl RecordBatchReader for Summarised<'_> {
    fn schema(&self) -> arrow::datatypes::SchemaRef {
        self.inner.schema()
    }
}

/// Bytes as lowercase hex: how a saved chain holds a stage's state.
fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plugin(name: &str, params: Value, state: &str) -> SavedStep {
        SavedStep::Plugin {
            plugin: name.into(),
            version: "0.1.0".into(),
            sha256: String::new(),
            params: params.as_object().cloned().unwrap_or_default(),
            state: state.into(),
        }
    }

    #[test]
    fn a_selection_inside_a_join_is_found_with_the_steps_before_it_and_fitted_in_place() {
        let select = json!({"mode": "select", "share": 0.5, "theta": 0.05});
        let mut steps = vec![
            plugin("normalise", json!({}), "ab"),
            SavedStep::Concat {
                concat: vec![
                    vec![plugin("dfr", json!({}), ""), plugin("filter", select.clone(), "")],
                    vec![],
                ],
            },
        ];
        let pending = pending_selections(&steps).expect("one selection");
        assert_eq!(pending.len(), 1);
        assert_eq!(pending[0].path, vec![1, 0, 1]);
        let before: Vec<String> = pending[0]
            .prefix
            .iter()
            .map(|s| match s {
                SavedStep::Plugin { plugin, .. } => plugin.clone(),
                _ => "other".into(),
            })
            .collect();
        assert_eq!(before, ["normalise", "dfr"]);
        assert!(has_pending(&steps));
        match step_at_mut(&mut steps, &[1, 0, 1]) {
            Some(SavedStep::Plugin { state, .. }) => *state = "7b7d".into(),
            _ => panic!("the selection is at its path"),
        }
        assert!(!has_pending(&steps) && pending_selections(&steps).expect("none").is_empty());
        assert!(step_at(&steps, &[1, 1, 0]).is_none() && step_at(&steps, &[2]).is_none());

        // A selection reading another unfitted one's output is refused.
        let chained = vec![
            plugin("normalise", json!({}), "ab"),
            plugin("dfr", json!({}), ""),
            plugin("filter", select.clone(), ""),
            plugin("filter", select, ""),
        ];
        let e = pending_selections(&chained).err().expect("refused").to_string();
        assert!(e.contains("reads the output of another one"), "{e}");
    }

    #[test]
    fn seen_counts_objects_and_each_pair_once_per_object() {
        use arrow::array::{Int64Array, StringArray};
        let strings = |v: &[&str]| std::sync::Arc::new(StringArray::from(v.to_vec())) as _;
        let batch = RecordBatch::try_from_iter([
            ("object_id", strings(&["o1", "o1", "o1", "o2", "o2"])),
            ("a", strings(&["x", "x", "x", "x", "y"])),
            ("b", strings(&["y", "y", "z", "y", "z"])),
            ("t", std::sync::Arc::new(Int64Array::from(vec![1, 2, 1, 1, 1])) as _),
        ])
        .expect("a batch");
        let mut per_object = Seen::default();
        per_object.observe(&batch, true);
        per_object.close_object();
        assert_eq!(per_object.objects, 2);
        let pairs: Vec<(&str, &str)> =
            per_object.pairs.iter().map(|(a, b)| (a.as_str(), b.as_str())).collect();
        assert_eq!(pairs, [("x", "y"), ("x", "z"), ("y", "z")]);
        assert_eq!(per_object.counts, [2, 1, 1]);
    }
}
