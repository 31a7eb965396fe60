//! Distributed mining's three calls (`dfr_app::partition`), for `dfr.distributed`: a
//! partition's share of the normaliser's fit, the fits combined into the chain of a mining run,
//! and a partition mined through that chain. Fits and chains cross as JSON text, so a cluster
//! engine (Dask, Spark) ships them between processes as plain strings; partitions and trends
//! cross as Arrow tables (a partition's trends as a [`Stream`], mined as they are written). The same shape computes a feature set's matrix (its normaliser's fit
//! and its dFr selection as reductions, then every partition through the fitted chain), and a
//! run mined this way is registered in a workspace by `register_run`.

use std::path::PathBuf;
use std::sync::Mutex;

use arrow::ffi_stream::FFI_ArrowArrayStream;
use pyo3::types::PyCapsule;

use dfr_app::features::{FeatureOptions, Features};
use dfr_app::partition::{
    PartitionFit, SelectionTally, fit_features_partition, fit_partition, merge_fits,
    mine_partition, select_features, tally_partition,
};
use dfr_host::pipeline::SavedModel;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use serde_json::{Map, Value};

use crate::table::{Table, read_stream};
use crate::{discover, py_err};

/// A stream of record batches, as the library returns them.
type BatchReader = Box<dyn arrow::array::RecordBatchReader + Send>;

fn json_err(what: &str) -> impl Fn(serde_json::Error) -> PyErr + '_ {
    move |e| PyValueError::new_err(format!("{what}: {e}"))
}

/// What partition `table` (long layout; `shown` names it in messages) contributes to the
/// normaliser's fit, as JSON. `root` is where a workspace's `plugins/` folder would be.
#[pyfunction]
#[pyo3(signature = (root, plugin_dirs, bundled, table, shown, timepoints, resample, normalise))]
#[allow(clippy::too_many_arguments)]
pub fn partition_fit(
    py: Python<'_>,
    root: PathBuf,
    plugin_dirs: Vec<PathBuf>,
    bundled: Option<PathBuf>,
    table: &Bound<'_, PyAny>,
    shown: String,
    timepoints: Option<i64>,
    resample: Option<String>,
    normalise: String,
) -> PyResult<String> {
    let reader = read_stream(table)?;
    py.detach(|| {
        let plugins = discover(&root, &plugin_dirs, bundled);
        let fit =
            fit_partition(&plugins, reader, &shown, timepoints, resample.as_deref(), &normalise)
                .map_err(py_err)?;
        serde_json::to_string(&fit).map_err(json_err("the partition's fit"))
    })
}

/// The partitions' fits (JSON, as [`partition_fit`] returns them) combined into the fitted
/// chain of a mining run with `miner` and its parameters (a JSON object), as JSON in the format
/// of a run's `chain.json`.
#[pyfunction]
#[pyo3(signature = (root, plugin_dirs, bundled, fits, timepoints, resample, normalise, miner, params))]
#[allow(clippy::too_many_arguments)]
pub fn partition_chain(
    py: Python<'_>,
    root: PathBuf,
    plugin_dirs: Vec<PathBuf>,
    bundled: Option<PathBuf>,
    fits: Vec<String>,
    timepoints: Option<i64>,
    resample: Option<String>,
    normalise: String,
    miner: String,
    params: String,
) -> PyResult<String> {
    let fits: Vec<PartitionFit> = fits
        .iter()
        .map(|f| serde_json::from_str(f))
        .collect::<Result<_, _>>()
        .map_err(json_err("a partition's fit"))?;
    let params: Map<String, Value> =
        serde_json::from_str(&params).map_err(json_err("the miner's parameters"))?;
    py.detach(|| {
        let plugins = discover(&root, &plugin_dirs, bundled);
        let chain = merge_fits(
            &plugins,
            &fits,
            timepoints,
            resample.as_deref(),
            &normalise,
            &miner,
            &params,
        )
        .map_err(py_err)?;
        serde_json::to_string(&chain).map_err(json_err("the chain"))
    })
}

/// Partition `table` (long layout) mined through `chain` (JSON, from [`partition_chain`] or a
/// run's `chain.json`): the miner's trends, as a stream that mines as it is read (the
/// partition is validated and read into panel batches first; the trends are never all held).
#[pyfunction]
#[pyo3(signature = (root, plugin_dirs, bundled, table, shown, chain))]
pub fn partition_mine(
    py: Python<'_>,
    root: PathBuf,
    plugin_dirs: Vec<PathBuf>,
    bundled: Option<PathBuf>,
    table: &Bound<'_, PyAny>,
    shown: String,
    chain: String,
) -> PyResult<Stream> {
    let chain: SavedModel = serde_json::from_str(&chain).map_err(json_err("the chain"))?;
    let reader = read_stream(table)?;
    py.detach(|| {
        let plugins = discover(&root, &plugin_dirs, bundled);
        let trends = mine_partition(&plugins, reader, &shown, &chain).map_err(py_err)?;
        Ok(Stream { reader: Mutex::new(Some(trends)) })
    })
}

/// A stream of record batches computed as they are read, exported once through the Arrow
/// PyCapsule interface (`pyarrow.RecordBatchReader.from_stream(s)`, `pyarrow.table(s)`).
/// An error while it is read (a plugin's) reaches the reader as the stream's error.
#[pyclass(module = "dfr._native", frozen)]
pub struct Stream {
    reader: Mutex<Option<BatchReader>>,
}

impl std::fmt::Debug for Stream {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Stream")
    }
}

#[pymethods]
impl Stream {
    /// Exports the stream (the Arrow PyCapsule interface); a second export is an error, since
    /// its batches are computed as they are read.
    #[pyo3(signature = (requested_schema=None))]
    fn __arrow_c_stream__<'py>(
        &self,
        py: Python<'py>,
        requested_schema: Option<Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyCapsule>> {
        let _ = requested_schema;
        let reader = self
            .reader
            .lock()
            .ok()
            .and_then(|mut r| r.take())
            .ok_or_else(|| PyValueError::new_err("the stream has been read already"))?;
        let stream = FFI_ArrowArrayStream::new(reader);
        PyCapsule::new_with_value(py, stream, c"arrow_array_stream")
    }
}

/// The feature set `features` (a stock name or `NAME=FILE.toml`) with T, the resampling and θ
/// (the normaliser plugin's defaults where not given) as `dfr features` builds it.
fn feature_set(
    plugins: &dfr_host::plugin_host::Discovery,
    features: &str,
    timepoints: Option<i64>,
    resample: Option<&str>,
    theta: Option<f64>,
) -> dfr_app::Result<(Features, FeatureOptions)> {
    let features = Features::parse(features)?;
    let options = FeatureOptions::resolve(plugins, timepoints, resample, theta)?;
    Ok((features, options))
}

/// What partition `table` contributes to the normaliser's fit of feature set `features`, as
/// JSON (every object is fitted on, as `dfr features` fits).
#[pyfunction]
#[pyo3(signature = (root, plugin_dirs, bundled, table, shown, features, timepoints, resample, theta))]
#[allow(clippy::too_many_arguments)]
pub fn features_fit(
    py: Python<'_>,
    root: PathBuf,
    plugin_dirs: Vec<PathBuf>,
    bundled: Option<PathBuf>,
    table: &Bound<'_, PyAny>,
    shown: String,
    features: String,
    timepoints: Option<i64>,
    resample: Option<String>,
    theta: Option<f64>,
) -> PyResult<String> {
    let reader = read_stream(table)?;
    py.detach(|| {
        let plugins = discover(&root, &plugin_dirs, bundled);
        let fit = feature_set(&plugins, &features, timepoints, resample.as_deref(), theta)
            .and_then(|(f, o)| fit_features_partition(&plugins, reader, &shown, &f, &o))
            .map_err(py_err)?;
        serde_json::to_string(&fit).map_err(json_err("the partition's fit"))
    })
}

/// The partitions' fits combined into the feature set's chain (JSON), its dFr selection (if
/// it has one) still to fit from the partitions' tallies.
#[pyfunction]
#[pyo3(signature = (root, plugin_dirs, bundled, fits, features, timepoints, resample, theta))]
#[allow(clippy::too_many_arguments)]
pub fn features_chain(
    py: Python<'_>,
    root: PathBuf,
    plugin_dirs: Vec<PathBuf>,
    bundled: Option<PathBuf>,
    fits: Vec<String>,
    features: String,
    timepoints: Option<i64>,
    resample: Option<String>,
    theta: Option<f64>,
) -> PyResult<String> {
    let fits: Vec<PartitionFit> = fits
        .iter()
        .map(|f| serde_json::from_str(f))
        .collect::<Result<_, _>>()
        .map_err(json_err("a partition's fit"))?;
    py.detach(|| {
        let plugins = discover(&root, &plugin_dirs, bundled);
        let chain = feature_set(&plugins, &features, timepoints, resample.as_deref(), theta)
            .and_then(|(f, o)| dfr_app::partition::features_chain(&plugins, &fits, &f, &o))
            .map_err(py_err)?;
        serde_json::to_string(&chain).map_err(json_err("the chain"))
    })
}

/// What partition `table` counts for each dFr selection `chain` has still to fit (a JSON
/// list, empty when there is none).
#[pyfunction]
#[pyo3(signature = (root, plugin_dirs, bundled, table, shown, chain))]
pub fn features_tally(
    py: Python<'_>,
    root: PathBuf,
    plugin_dirs: Vec<PathBuf>,
    bundled: Option<PathBuf>,
    table: &Bound<'_, PyAny>,
    shown: String,
    chain: String,
) -> PyResult<String> {
    let chain: SavedModel = serde_json::from_str(&chain).map_err(json_err("the chain"))?;
    let reader = read_stream(table)?;
    py.detach(|| {
        let plugins = discover(&root, &plugin_dirs, bundled);
        let tally = tally_partition(&plugins, reader, &shown, &chain).map_err(py_err)?;
        serde_json::to_string(&tally).map_err(json_err("the partition's tally"))
    })
}

/// `chain` with its dFr selections fitted from the partitions' tallies (JSON lists, as
/// [`features_tally`] returns them): the fitted chain, as JSON.
#[pyfunction]
#[pyo3(signature = (root, plugin_dirs, bundled, chain, tallies))]
pub fn features_select(
    py: Python<'_>,
    root: PathBuf,
    plugin_dirs: Vec<PathBuf>,
    bundled: Option<PathBuf>,
    chain: String,
    tallies: Vec<String>,
) -> PyResult<String> {
    let chain: SavedModel = serde_json::from_str(&chain).map_err(json_err("the chain"))?;
    let tallies: Vec<Vec<SelectionTally>> = tallies
        .iter()
        .map(|t| serde_json::from_str(t))
        .collect::<Result<_, _>>()
        .map_err(json_err("a partition's tally"))?;
    py.detach(|| {
        let plugins = discover(&root, &plugin_dirs, bundled);
        let chain = select_features(&plugins, &chain, &tallies).map_err(py_err)?;
        serde_json::to_string(&chain).map_err(json_err("the chain"))
    })
}

/// Partition `table` through the fitted feature chain: its rows of the feature matrix.
#[pyfunction]
#[pyo3(signature = (root, plugin_dirs, bundled, table, shown, chain))]
pub fn features_partition(
    py: Python<'_>,
    root: PathBuf,
    plugin_dirs: Vec<PathBuf>,
    bundled: Option<PathBuf>,
    table: &Bound<'_, PyAny>,
    shown: String,
    chain: String,
) -> PyResult<Table> {
    let chain: SavedModel = serde_json::from_str(&chain).map_err(json_err("the chain"))?;
    let reader = read_stream(table)?;
    py.detach(|| {
        let plugins = discover(&root, &plugin_dirs, bundled);
        let matrix = dfr_app::partition::features_partition(&plugins, reader, &shown, &chain)
            .map_err(py_err)?;
        Table::read(matrix).map_err(|e| py_err(e.into()))
    })
}

/// Records a run mined on a cluster in the workspace at `workspace` (created when missing): a
/// mining run of dataset `name` with the fitted `chain` (JSON), the trends `trends` (any Arrow
/// stream: every partition's trends in turn) stored and summarised, and `outputs` (a JSON
/// object) added to its recorded outputs. Returns `{run, rows, objects}` as JSON.
#[pyfunction]
#[pyo3(signature = (workspace, plugin_dirs, bundled, name, chain, trends, outputs))]
#[allow(clippy::too_many_arguments)]
pub fn register_run(
    py: Python<'_>,
    workspace: PathBuf,
    plugin_dirs: Vec<PathBuf>,
    bundled: Option<PathBuf>,
    name: String,
    chain: String,
    trends: &Bound<'_, PyAny>,
    outputs: String,
) -> PyResult<String> {
    let chain: SavedModel = serde_json::from_str(&chain).map_err(json_err("the chain"))?;
    let outputs: Value = serde_json::from_str(&outputs).map_err(json_err("the outputs"))?;
    let reader = read_stream(trends)?;
    let done = crate::block(py, || async {
        let plugins = discover(&workspace, &plugin_dirs, bundled);
        dfr_app::partition::register_run(&workspace, &plugins, &name, &chain, reader, &outputs)
            .await
    })?;
    Ok(serde_json::json!({"run": done.run, "rows": done.rows, "objects": done.objects}).to_string())
}
