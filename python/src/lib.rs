//! `dfr._native`: the Python package's extension module, calling the application library
//! (`dfr-app`) exactly as the CLI does, so the numbers are the CLI's. Every call releases the
//! GIL while the library works, reports progress to a Python callable, and turns the library's
//! error into `dfr.DfrError` with the message the CLI prints. The Python part (`python/dfr/`)
//! wraps these functions in `Workspace`, `Run` and `DfrTransformer`.

mod partition;
mod progress;
mod table;

use std::future::Future;
use std::path::{Path, PathBuf};

use dfr_app::feature_transform::FeatureTransform;
use dfr_app::features::{Classifier, FeatureOptions, Features, feature_matrix, parse_settings};
use dfr_app::mine::{MineRequest, normaliser_settings};
use dfr_app::study::{Protocol, StudyRequest, run_study_with};
use dfr_app::trends::{Level, TrendRows, parse_query_pair};
use dfr_app::workspace::holding;
use dfr_app::{AppError, datasets, frame_import, runs};
use dfr_core::simulator::MiraConfig;
use dfr_core::sources::ImportOptions;
use dfr_host::plugin_host::Discovery;
use dfr_store::{ImportOutcome, TrendQuery};
use numpy::PyReadonlyArray3;
use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyValueError};
use pyo3::prelude::*;
use serde_json::{Map, Value, json};

use crate::progress::PyProgress;
use crate::table::{Table, from_json_rows, read_stream};

create_exception!(_native, DfrError, PyException, "An error of dfr, with the CLI's message.");

fn py_err(error: AppError) -> PyErr {
    DfrError::new_err(dfr_app::error::message(&error))
}

fn arrow_err(error: arrow::error::ArrowError) -> PyErr {
    py_err(error.into())
}

/// Runs async library work (`work()` makes it) to its end on a runtime of its own, without
/// the GIL. The future is made and run on this thread, so it need not be `Send`.
fn block<T: Send, F: Future<Output = dfr_app::Result<T>>>(
    py: Python<'_>,
    work: impl FnOnce() -> F + Send,
) -> PyResult<T> {
    py.detach(|| {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|e| DfrError::new_err(format!("cannot start the async runtime: {e}")))?;
        runtime.block_on(work()).map_err(py_err)
    })
}

/// The plugins a workspace's calls use, searched as the CLI searches them: the folders given,
/// then `DFR_PLUGIN_PATH`, then the workspace's `plugins/`, then the package's own `plugins/`
/// folder (where a wheel built with the stock plugins bundles them) in place of the `dfr`
/// executable's folder.
fn discover(root: &Path, plugin_dirs: &[PathBuf], bundled: Option<PathBuf>) -> Discovery {
    dfr_app::plugins::discover_with(plugin_dirs, root, bundled)
}

/// What an import or a simulation stored, as a dict-ready JSON object: the dataset's catalog
/// row and what happened (`imported`, `replaced`, `unchanged`).
fn outcome_json(outcome: &ImportOutcome) -> String {
    let what = match outcome {
        ImportOutcome::Imported(_) => "imported",
        ImportOutcome::Replaced(_) => "replaced",
        ImportOutcome::Unchanged(_) => "unchanged",
    };
    let mut value = serde_json::to_value(datasets::summary(outcome)).unwrap_or(Value::Null);
    if let Some(object) = value.as_object_mut() {
        object.insert("outcome".into(), json!(what));
    }
    value.to_string()
}

/// The leading columns of the tables made from JSON rows, as the CLI's tables show them.
const DATASET_COLUMNS: &[&str] =
    &["name", "objects", "sensors", "classes", "min_length", "max_length"];
const RUN_COLUMNS: &[&str] = &["id", "kind", "dataset", "status", "output", "created"];
const CLASS_TREND_COLUMNS: &[&str] =
    &["class", "a", "b", "peak_t", "peak_value", "support", "objects", "mean_trend"];

fn json_table(rows: &[Value], first: &[&str]) -> PyResult<Table> {
    from_json_rows(rows, first).map_err(arrow_err)
}

fn to_rows<T: serde::Serialize>(items: &[T]) -> PyResult<Vec<Value>> {
    items.iter().map(|item| serde_json::to_value(item).map_err(|e| py_err(e.into()))).collect()
}

/// The datasets of the workspace at `root` (what `dfr datasets --json` prints), as a table.
#[pyfunction]
fn datasets_table(py: Python<'_>, root: PathBuf) -> PyResult<Table> {
    let found = block(py, || datasets::list(&root))?;
    json_table(&to_rows(&found)?, DATASET_COLUMNS)
}

/// The runs of the workspace at `root` (what `dfr runs --json` prints), as a table.
#[pyfunction]
fn runs_table(py: Python<'_>, root: PathBuf) -> PyResult<Table> {
    let found = block(py, || runs::list(&root))?;
    json_table(&to_rows(&found)?, RUN_COLUMNS)
}

fn import_options(
    object_id: String,
    label: String,
    t: String,
    split: String,
    discrete: Vec<String>,
) -> PyResult<ImportOptions> {
    let discrete = discrete
        .iter()
        .map(|d| dfr_core::sources::DiscreteDeclaration::parse(d).map_err(PyValueError::new_err))
        .collect::<PyResult<Vec<_>>>()?;
    Ok(ImportOptions {
        id_column: object_id,
        label_column: label,
        // A dataset is for classifying: every object needs its class (as `dfr import`).
        label_optional: false,
        time_column: t,
        split_column: split,
        discrete,
    })
}

/// Imports a table in the long layout (anything exporting `__arrow_c_stream__`, or a pandas
/// DataFrame through pyarrow) as dataset `name`; returns the catalog row as JSON.
#[pyfunction]
#[pyo3(signature = (root, frame, name, object_id, label, t, split, discrete, replace, progress))]
#[allow(clippy::too_many_arguments)]
fn import_frame(
    py: Python<'_>,
    root: PathBuf,
    frame: &Bound<'_, PyAny>,
    name: String,
    object_id: String,
    label: String,
    t: String,
    split: String,
    discrete: Vec<String>,
    replace: bool,
    progress: Option<Py<PyAny>>,
) -> PyResult<String> {
    let options = import_options(object_id, label, t, split, discrete)?;
    let reader = read_stream(frame)?;
    let progress = PyProgress::new(progress);
    let outcome = block(py, || async move {
        frame_import::import_batches(
            &root,
            reader,
            "the DataFrame",
            &name,
            &options,
            replace,
            &progress,
        )
        .await
    })?;
    Ok(outcome_json(&outcome))
}

/// Imports a file (long CSV, Parquet, .ts, ARFF) as `dfr import` does.
#[pyfunction]
#[pyo3(signature = (root, file, name, format, object_id, label, t, split, discrete, replace, progress))]
#[allow(clippy::too_many_arguments)]
fn import_file(
    py: Python<'_>,
    root: PathBuf,
    file: PathBuf,
    name: Option<String>,
    format: Option<String>,
    object_id: String,
    label: String,
    t: String,
    split: String,
    discrete: Vec<String>,
    replace: bool,
    progress: Option<Py<PyAny>>,
) -> PyResult<String> {
    let format = format.as_deref().map(datasets::format_named).transpose().map_err(py_err)?;
    let request = datasets::ImportRequest {
        file,
        name,
        format,
        replace,
        options: import_options(object_id, label, t, split, discrete)?,
    };
    let progress = PyProgress::new(progress);
    let outcome = block(py, || datasets::import_file(&root, &request, &progress))?;
    Ok(outcome_json(&outcome))
}

/// Simulates the MIRA robot and imports its recordings, as `dfr simulate mira` does.
#[pyfunction]
#[pyo3(signature = (root, name, seed, reps, replace, progress))]
fn simulate_mira(
    py: Python<'_>,
    root: PathBuf,
    name: String,
    seed: u64,
    reps: usize,
    replace: bool,
    progress: Option<Py<PyAny>>,
) -> PyResult<String> {
    let progress = PyProgress::new(progress);
    let config = MiraConfig { seed, reps };
    let outcome = block(py, || datasets::simulate_mira(&root, config, &name, replace, &progress))?;
    Ok(outcome_json(&outcome))
}

/// Mines a dataset, as `dfr mine` does; returns the report `dfr mine --json` prints, as JSON.
#[pyfunction]
#[pyo3(signature = (root, plugin_dirs, bundled, dataset, miner, params, timepoints, resample, normalise, pairs, out, force, dry_run, progress))]
#[allow(clippy::too_many_arguments)]
fn mine(
    py: Python<'_>,
    root: PathBuf,
    plugin_dirs: Vec<PathBuf>,
    bundled: Option<PathBuf>,
    dataset: String,
    miner: String,
    params: String,
    timepoints: Option<i64>,
    resample: Option<String>,
    normalise: String,
    pairs: Vec<String>,
    out: Option<PathBuf>,
    force: bool,
    dry_run: bool,
    progress: Option<Py<PyAny>>,
) -> PyResult<String> {
    let params: Map<String, Value> = serde_json::from_str(&params)
        .map_err(|e| PyValueError::new_err(format!("parameters: {e}")))?;
    if let Some(out) = &out {
        dfr_store::check_output_file(out, dfr_store::OutputFormat::Table, &root, false)
            .map_err(|e| py_err(e.into()))?;
    }
    let mut request = MineRequest::new(dataset.clone());
    request.miner = miner;
    request.params = params;
    request.timepoints = timepoints;
    request.resample = resample;
    request.normalise = normalise;
    request.pairs = pairs;
    request.out = out;
    request.force = force;
    let progress = PyProgress::new(progress);
    let mined = block(py, || async move {
        let ws = holding(&root, format!("no dataset named '{dataset}'")).await?;
        let plugins = discover(&root, &plugin_dirs, bundled);
        let mined = dfr_app::mine::mine(&ws, &plugins, &request, dry_run, &progress).await;
        ws.close().await;
        mined
    })?;
    Ok(mined.report.to_string())
}

/// A run's trends, as `dfr trends RUN … --json` gives them: class-level rows (`level="class"`)
/// or object-level rows (`level="object"`).
#[pyfunction]
#[pyo3(signature = (root, run, peak_at, pair, class_, top, min_support, level))]
#[allow(clippy::too_many_arguments)]
fn trends(
    py: Python<'_>,
    root: PathBuf,
    run: i64,
    peak_at: Option<i64>,
    pair: Option<String>,
    class_: Option<String>,
    top: Option<usize>,
    min_support: Option<f64>,
    level: String,
) -> PyResult<Table> {
    let level = match level.as_str() {
        "class" => Level::Class,
        "object" => Level::Object,
        other => {
            return Err(PyValueError::new_err(format!(
                "level '{other}': expected 'class' or 'object'"
            )));
        }
    };
    let pair = pair.as_deref().map(parse_query_pair).transpose().map_err(py_err)?;
    let mut query = TrendQuery::default();
    (query.peak_at, query.pair, query.class) = (peak_at, pair, class_);
    (query.min_support, query.top) = (min_support, top);
    let found = block(py, || async move {
        let ws = holding(&root, format!("no run {run}")).await?;
        let found = dfr_app::trends::trends(&ws, run, &query, level).await;
        ws.close().await;
        found
    })?;
    match found {
        TrendRows::Class(rows) => json_table(&to_rows(&rows)?, CLASS_TREND_COLUMNS),
        TrendRows::Object(found) => {
            let schema = found
                .batches()
                .first()
                .map_or_else(dfr_store::summaries::summaries_schema, |b| b.schema());
            let reader = arrow::array::RecordBatchIterator::new(
                found.batches().to_vec().into_iter().map(Ok),
                schema,
            );
            Table::read(Box::new(reader)).map_err(arrow_err)
        }
    }
}

/// Draws a run's trends into `out` (.svg or .png), as `dfr plot` does; returns the lines drawn,
/// the title and how the values are named.
#[pyfunction]
#[pyo3(signature = (root, run, pair, class_, top, out, width, height, force))]
#[allow(clippy::too_many_arguments)]
fn plot(
    py: Python<'_>,
    root: PathBuf,
    run: i64,
    pair: Option<String>,
    class_: Option<String>,
    top: Option<usize>,
    out: PathBuf,
    width: u32,
    height: u32,
    force: bool,
) -> PyResult<(usize, String, String)> {
    dfr_store::check_output_file(&out, dfr_store::OutputFormat::Figure, &root, force)
        .map_err(|e| py_err(e.into()))?;
    let pair = pair.as_deref().map(parse_query_pair).transpose().map_err(py_err)?;
    let request = dfr_app::plot::PlotRequest { run, pair, class: class_, top, out, width, height };
    let drawn = block(py, || async move {
        let ws = holding(&root, format!("no run {run}")).await?;
        let drawn = dfr_app::plot::plot(&ws, &request).await;
        ws.close().await;
        drawn
    })?;
    Ok((drawn.lines, drawn.title, drawn.value_label))
}

/// A feature set's wide matrix of a dataset (what `dfr features` writes): `object_id, label`,
/// then one column per feature.
#[pyfunction]
#[pyo3(signature = (root, plugin_dirs, bundled, dataset, features, timepoints, resample, theta))]
#[allow(clippy::too_many_arguments)]
fn features(
    py: Python<'_>,
    root: PathBuf,
    plugin_dirs: Vec<PathBuf>,
    bundled: Option<PathBuf>,
    dataset: String,
    features: String,
    timepoints: Option<i64>,
    resample: Option<String>,
    theta: Option<f64>,
) -> PyResult<Table> {
    block(py, || async move {
        let features = Features::parse(&features)?;
        let plugins = discover(&root, &plugin_dirs, bundled);
        let (timepoints, resample) =
            normaliser_settings(&plugins, timepoints, resample.as_deref())?;
        let options = FeatureOptions { timepoints, resample, theta };
        let ws = holding(&root, format!("no dataset named '{dataset}'")).await?;
        let inputs = async {
            Ok::<_, AppError>((ws.dataset_file(&dataset).await?, ws.objects(&dataset).await?))
        }
        .await;
        ws.close().await;
        let (file, objects) = inputs?;
        let matrix = feature_matrix(&plugins, &file, &objects, &features, &options)?;
        Ok(Table::read(matrix)?)
    })
}

/// Runs the comparative study, as `dfr experiment … --json` does; returns the JSON it prints.
#[pyfunction]
#[pyo3(signature = (root, plugin_dirs, bundled, datasets, features, classifiers, settings, reps, cv, hidden, test_share, timepoints, resample, theta, progress))]
#[allow(clippy::too_many_arguments)]
fn experiment(
    py: Python<'_>,
    root: PathBuf,
    plugin_dirs: Vec<PathBuf>,
    bundled: Option<PathBuf>,
    datasets: Vec<String>,
    features: Vec<String>,
    classifiers: Vec<String>,
    settings: Vec<String>,
    reps: u64,
    cv: Option<u64>,
    hidden: Vec<String>,
    test_share: f64,
    timepoints: Option<i64>,
    resample: Option<String>,
    theta: Option<f64>,
    progress: Option<Py<PyAny>>,
) -> PyResult<String> {
    let progress = PyProgress::new(progress);
    block(py, || async move {
        let plugins = discover(&root, &plugin_dirs, bundled);
        let mut sets: Vec<Features> = Vec::new();
        for text in &features {
            let f = Features::parse(text)?;
            if !sets.iter().any(|g| g.name() == f.name()) {
                sets.push(f);
            }
        }
        let params = parse_settings(&settings)?;
        let chosen: Vec<Classifier> = dfr_app::model::classifiers(&classifiers, &params);
        let (timepoints, resample) =
            normaliser_settings(&plugins, timepoints, resample.as_deref())?;
        let request = StudyRequest {
            datasets: datasets.clone(),
            reps,
            features: sets,
            classifiers: chosen,
            keyed_by_classifier: !classifiers.is_empty(),
            hidden,
            test_share,
            options: FeatureOptions { timepoints, resample, theta },
        };
        let protocol = cv.map_or(Protocol::Holdout, |folds| Protocol::Cv { folds });
        let first = datasets.first().map_or("", String::as_str);
        let ws = holding(&root, format!("no dataset named '{first}'")).await?;
        let studies =
            run_study_with(&ws, &plugins, &request, protocol, &progress, &mut |_| {}).await;
        ws.close().await;
        Ok(studies?.to_json().to_string())
    })
}

/// Rows of JSON objects (a study's results, say) as a table, the keys of `first` leading.
#[pyfunction]
fn table_from_json(rows: String, first: Vec<String>) -> PyResult<Table> {
    let rows: Vec<Value> =
        serde_json::from_str(&rows).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let first: Vec<&str> = first.iter().map(String::as_str).collect();
    json_table(&rows, &first)
}

/// A feature set fitted on a 3-D array of recordings (objects × sensors × readings) and applied
/// to others: the engine of `dfr.DfrTransformer`. The arrays are imported, as DataFrames are,
/// into a private temporary workspace.
#[pyclass(module = "dfr._native")]
#[derive(Debug)]
struct FeatureFit {
    dir: tempfile::TempDir,
    plugins: Discovery,
    features: Features,
    options: FeatureOptions,
    stage_params: Vec<(String, Map<String, Value>)>,
    fitted: std::sync::Mutex<Option<(FeatureTransform, usize)>>,
}

/// The long layout of a 3-D array: object ids `o0…`, the labels, t = 1…length, and one
/// float64 column per sensor (`s0…` unless named).
fn long_table(
    x: &PyReadonlyArray3<'_, f64>,
    labels: &[String],
    sensors: &[String],
) -> PyResult<Box<dyn arrow::array::RecordBatchReader + Send>> {
    use std::sync::Arc;

    use arrow::array::{Float64Array, Int64Array, RecordBatch, StringArray};
    use arrow::datatypes::{DataType, Field, Schema};

    let x = x.as_array();
    let (n, s, length) = x.dim();
    if labels.len() != n {
        return Err(PyValueError::new_err(format!(
            "{} labels for {n} objects: give one label per object",
            labels.len()
        )));
    }
    if sensors.len() != s {
        return Err(PyValueError::new_err(format!(
            "{} sensor names for {s} sensors",
            sensors.len()
        )));
    }
    let rows = n * length;
    let mut ids = Vec::with_capacity(rows);
    let mut label_column = Vec::with_capacity(rows);
    let mut t = Vec::with_capacity(rows);
    for (i, label) in labels.iter().enumerate() {
        let id = format!("o{i}");
        for k in 0..length {
            ids.push(id.clone());
            label_column.push(label.as_str());
            t.push(k as i64 + 1);
        }
    }
    let mut fields = vec![
        Field::new("object_id", DataType::Utf8, false),
        Field::new("label", DataType::Utf8, false),
        Field::new("t", DataType::Int64, false),
    ];
    let mut columns: Vec<arrow::array::ArrayRef> = vec![
        Arc::new(StringArray::from(ids)),
        Arc::new(StringArray::from(label_column)),
        Arc::new(Int64Array::from(t)),
    ];
    for (j, name) in sensors.iter().enumerate() {
        let mut values = Vec::with_capacity(rows);
        for i in 0..n {
            for k in 0..length {
                let v = x[[i, j, k]];
                values.push((!v.is_nan()).then_some(v));
            }
        }
        fields.push(Field::new(name, DataType::Float64, true));
        columns.push(Arc::new(Float64Array::from(values)));
    }
    let schema = Arc::new(Schema::new(fields));
    let batch = RecordBatch::try_new(schema.clone(), columns).map_err(arrow_err)?;
    Ok(Box::new(arrow::array::RecordBatchIterator::new(vec![Ok(batch)], schema)))
}

impl FeatureFit {
    fn lock_fitted(
        &self,
    ) -> PyResult<std::sync::MutexGuard<'_, Option<(FeatureTransform, usize)>>> {
        self.fitted.lock().map_err(|_| DfrError::new_err("an earlier fit failed midway: fit again"))
    }

    /// Imports an array as dataset `name` of the private workspace, replacing the one of that
    /// name (so repeated transforms keep one file); its file and objects.
    fn import(
        &self,
        py: Python<'_>,
        x: &PyReadonlyArray3<'_, f64>,
        labels: &[String],
        sensors: &[String],
        name: &str,
    ) -> PyResult<(PathBuf, Vec<(String, String)>)> {
        let reader = long_table(x, labels, sensors)?;
        let name = name.to_string();
        let root = self.dir.path().to_path_buf();
        block(py, || async move {
            frame_import::import_batches(
                &root,
                reader,
                "the array",
                &name,
                &ImportOptions::default(),
                true,
                &dfr_app::NoProgress,
            )
            .await?;
            let ws = holding(&root, format!("no dataset named '{name}'")).await?;
            let found = async {
                Ok::<_, AppError>((ws.dataset_file(&name).await?, ws.objects(&name).await?))
            }
            .await;
            ws.close().await;
            found
        })
    }
}

#[pymethods]
impl FeatureFit {
    /// A feature set (`summary`, `dfr`, `raw`, …) with the normaliser's T and resampling (None:
    /// the plugin's) and parameters for its stages by plugin name (JSON: `{"dfr": {"epsilon":
    /// 0.01}}`).
    #[new]
    #[pyo3(signature = (plugin_dirs, bundled, features, timepoints, resample, theta, stage_params))]
    fn new(
        plugin_dirs: Vec<PathBuf>,
        bundled: Option<PathBuf>,
        features: String,
        timepoints: Option<i64>,
        resample: Option<String>,
        theta: Option<f64>,
        stage_params: String,
    ) -> PyResult<FeatureFit> {
        let dir = tempfile::Builder::new()
            .prefix("dfr-transformer-")
            .tempdir()
            .map_err(|e| py_err(e.into()))?;
        let plugins = discover(dir.path(), &plugin_dirs, bundled);
        let features = Features::parse(&features).map_err(py_err)?;
        let (timepoints, resample) =
            normaliser_settings(&plugins, timepoints, resample.as_deref()).map_err(py_err)?;
        let params: Map<String, Value> = serde_json::from_str(&stage_params)
            .map_err(|e| PyValueError::new_err(format!("stage parameters: {e}")))?;
        let stage_params = params
            .into_iter()
            .map(|(k, v)| (k, v.as_object().cloned().unwrap_or_default()))
            .collect();
        Ok(FeatureFit {
            dir,
            plugins,
            features,
            options: FeatureOptions { timepoints, resample, theta },
            stage_params,
            fitted: std::sync::Mutex::new(None),
        })
    }

    /// Fits the feature set on `x` (objects × sensors × readings) with one label per object.
    fn fit(
        &mut self,
        py: Python<'_>,
        x: PyReadonlyArray3<'_, f64>,
        labels: Vec<String>,
        sensors: Vec<String>,
    ) -> PyResult<()> {
        let (file, objects) = self.import(py, &x, &labels, &sensors, "fitted")?;
        let (plugins, features, options, params) =
            (&self.plugins, &self.features, &self.options, &self.stage_params);
        let fitted = py
            .detach(|| FeatureTransform::fit(plugins, &file, &objects, features, options, params))
            .map_err(py_err)?;
        *self.lock_fitted()? = Some((fitted, sensors.len()));
        Ok(())
    }

    /// The features of `x` through the fitted chain: a table `object_id, label`, then the
    /// feature columns, one row per object in order.
    fn transform(
        &mut self,
        py: Python<'_>,
        x: PyReadonlyArray3<'_, f64>,
        sensors: Vec<String>,
    ) -> PyResult<Table> {
        let fitted_sensors = match self.lock_fitted()?.as_ref() {
            Some((_, sensors)) => *sensors,
            None => return Err(DfrError::new_err("the transformer is not fitted: call fit first")),
        };
        if fitted_sensors != sensors.len() {
            return Err(PyValueError::new_err(format!(
                "the transformer was fitted on {fitted_sensors} sensors, this array has {}",
                sensors.len()
            )));
        }
        let n = x.as_array().dim().0;
        let labels = vec![String::from("?"); n];
        let (file, objects) = self.import(py, &x, &labels, &sensors, "transformed")?;
        let mut guard = self.lock_fitted()?;
        let Some((fitted, _)) = guard.as_mut() else {
            return Err(DfrError::new_err("the transformer is not fitted: call fit first"));
        };
        py.detach(|| {
            let stream = fitted.apply(&file, &objects)?;
            Ok::<_, AppError>(Table::read(stream)?)
        })
        .map_err(py_err)
    }
}

/// The extension module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("DfrError", m.py().get_type::<DfrError>())?;
    m.add_class::<Table>()?;
    m.add_class::<FeatureFit>()?;
    m.add_class::<partition::Stream>()?;
    m.add_function(wrap_pyfunction!(datasets_table, m)?)?;
    m.add_function(wrap_pyfunction!(runs_table, m)?)?;
    m.add_function(wrap_pyfunction!(import_frame, m)?)?;
    m.add_function(wrap_pyfunction!(import_file, m)?)?;
    m.add_function(wrap_pyfunction!(simulate_mira, m)?)?;
    m.add_function(wrap_pyfunction!(mine, m)?)?;
    m.add_function(wrap_pyfunction!(trends, m)?)?;
    m.add_function(wrap_pyfunction!(plot, m)?)?;
    m.add_function(wrap_pyfunction!(features, m)?)?;
    m.add_function(wrap_pyfunction!(experiment, m)?)?;
    m.add_function(wrap_pyfunction!(table_from_json, m)?)?;
    m.add_function(wrap_pyfunction!(partition::partition_fit, m)?)?;
    m.add_function(wrap_pyfunction!(partition::partition_chain, m)?)?;
    m.add_function(wrap_pyfunction!(partition::partition_mine, m)?)?;
    m.add_function(wrap_pyfunction!(partition::features_fit, m)?)?;
    m.add_function(wrap_pyfunction!(partition::features_chain, m)?)?;
    m.add_function(wrap_pyfunction!(partition::features_tally, m)?)?;
    m.add_function(wrap_pyfunction!(partition::features_select, m)?)?;
    m.add_function(wrap_pyfunction!(partition::features_partition, m)?)?;
    m.add_function(wrap_pyfunction!(partition::register_run, m)?)?;
    Ok(())
}
