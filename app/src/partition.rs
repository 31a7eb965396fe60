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
use dfr_host::pipeline::{FittedChain, ModelSchema, SavedModel, SavedStep};
use dfr_host::plugin_host::{Discovery, HostError, PluginLibrary};
use dfr_plugin_sdk::BatchReader;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value, json};
use std::collections::BTreeSet;

use crate::error::{AppError, Context as _, Result, bail};
use crate::mine::{NORMALISER, find_miner, normaliser_settings};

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
/// and its objects as panel batches (`None` when it has no rows).
fn panel_of(
    batches: Box<dyn RecordBatchReader + Send>,
    shown: &str,
    discrete: Vec<DiscreteDeclaration>,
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
    while let Some(object) = source.next_object()? {
        objects += 1;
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
    let train_only = mode == "train";
    let keep = |o: &RecordedObject| !train_only || o.split == Some(Split::Train);
    let Some(Partition { sensors, panel, objects, kept }) =
        panel_of(batches, shown, Vec::new(), &keep)?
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
    let mut restored = FittedChain::restore(chain, plugins)?;
    let Some(Partition { sensors, panel, .. }) = panel_of(batches, shown, discrete, &|_| true)?
    else {
        let empty: BatchReader = reader(Vec::new(), &schema.sensors);
        let source = std::sync::Mutex::new(Some(empty));
        let once = move || source.lock().ok().and_then(|mut s| s.take()).ok_or("read twice".into());
        return Ok(restored.stream(&once)?);
    };
    let names = |s: &[SensorMeta]| s.iter().map(|s| s.name.clone()).collect::<Vec<_>>();
    if sensors != schema.sensors {
        return Err(AppError::invalid(format!(
            "{shown}: its sensors {:?} are not those the chain was fitted on {:?}",
            names(&sensors),
            names(&schema.sensors)
        )));
    }
    let source = std::sync::Mutex::new(Some(reader(panel, &sensors)));
    let once = move || -> std::result::Result<BatchReader, String> {
        source.lock().ok().and_then(|mut s| s.take()).ok_or_else(|| "read twice".to_string())
    };
    Ok(restored.stream(&once)?)
}

/// Bytes as lowercase hex: how a saved chain holds a stage's state.
fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
