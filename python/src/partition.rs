//! Distributed mining's three calls (`dfr_app::partition`), for `dfr.distributed`: a
//! partition's share of the normaliser's fit, the fits combined into the chain of a mining run,
//! and a partition mined through that chain. Fits and chains cross as JSON text, so a cluster
//! engine (Dask, Spark) ships them between processes as plain strings; partitions and trends
//! cross as Arrow tables.

use std::path::PathBuf;

use dfr_app::partition::{PartitionFit, fit_partition, merge_fits, mine_partition};
use dfr_host::pipeline::SavedModel;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use serde_json::{Map, Value};

use crate::table::{Table, read_stream};
use crate::{discover, py_err};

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
/// run's `chain.json`): the miner's trends table.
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
) -> PyResult<Table> {
    let chain: SavedModel = serde_json::from_str(&chain).map_err(json_err("the chain"))?;
    let reader = read_stream(table)?;
    py.detach(|| {
        let plugins = discover(&root, &plugin_dirs, bundled);
        let trends = mine_partition(&plugins, reader, &shown, &chain).map_err(py_err)?;
        Table::read(trends).map_err(|e| py_err(e.into()))
    })
}
