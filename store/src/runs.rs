//! Runs in the catalog: a row is written when a run starts (`running`) and completed when it
//! ends (`done` with its outputs, or `failed` with its error), so a crash leaves a visible
//! `running` row rather than nothing.

use std::path::PathBuf;

use serde::Serialize;
use serde_json::Value;
use sqlx::Row;

use crate::{StoreError, Workspace};

/// What a run is, as it starts.
#[derive(Debug, Clone)]
pub struct NewRun<'a> {
    /// `mine`, `pipeline` or `experiment`.
    pub kind: &'a str,
    /// The dataset's name.
    pub dataset: &'a str,
    /// The dataset's content hash.
    pub dataset_hash: &'a str,
    /// The resolved parameters of every stage.
    pub parameters: &'a Value,
    /// The plugins used: name, version, path, sha256.
    pub plugins: &'a Value,
    /// The pipeline text, if any.
    pub pipeline: Option<&'a str>,
    /// The seed, if any.
    pub seed: Option<i64>,
}

/// A run as the catalog holds it.
#[derive(Debug, Clone, Serialize)]
pub struct RunRecord {
    /// Its id.
    pub id: i64,
    /// Its kind.
    pub kind: String,
    /// The dataset.
    pub dataset: String,
    /// The dataset's content hash.
    pub dataset_hash: String,
    /// Parameters (JSON).
    pub parameters: Value,
    /// Plugins (JSON).
    pub plugins: Value,
    /// `running`, `done` or `failed`.
    pub status: String,
    /// The error, for a failed run.
    pub error: Option<String>,
    /// Seconds per stage (JSON).
    pub timings: Value,
    /// Counts and files (JSON).
    pub outputs: Value,
    /// Start time.
    pub started_at: String,
    /// End time.
    pub finished_at: Option<String>,
}

fn json(text: Option<String>) -> Value {
    text.and_then(|t| serde_json::from_str(&t).ok()).unwrap_or(Value::Null)
}

impl Workspace {
    /// Records a run as `running`; returns its id.
    pub async fn start_run(&self, run: &NewRun<'_>) -> Result<i64, StoreError> {
        self.ensure_writable().await?;
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO runs (kind, dataset, dataset_hash, parameters, plugins, pipeline, seed, \
             status, pid, host) VALUES (?, ?, ?, ?, ?, ?, ?, 'running', ?, ?) RETURNING id",
        )
        .bind(run.kind)
        .bind(run.dataset)
        .bind(run.dataset_hash)
        .bind(run.parameters.to_string())
        .bind(run.plugins.to_string())
        .bind(run.pipeline)
        .bind(run.seed)
        .bind(i64::from(std::process::id()))
        .bind(crate::health::host_name())
        .fetch_one(self.pool())
        .await
        .map_err(self.catalog_error())?;
        dfr_core::fault::point(&format!("{}:started", run.kind));
        Ok(id)
    }

    /// Completes a run: `done` with its timings, outputs and metrics, and the SHA-256 and size
    /// of every file in its folder (taken now, as the files become the run's).
    pub async fn finish_run(
        &self,
        id: i64,
        timings: &Value,
        outputs: &Value,
        metrics: &[(&str, f64)],
    ) -> Result<(), StoreError> {
        // The run's files are written; its row does not say so yet.
        dfr_core::fault::point("run:finishing");
        self.ensure_writable().await?;
        let files = self.digest_run_files(id)?;
        let err = self.catalog_error();
        let mut tx = self.pool().begin_with("BEGIN IMMEDIATE").await.map_err(&err)?;
        self.record_run_files(&mut tx, id, &files).await?;
        sqlx::query(
            "UPDATE runs SET status = 'done', timings = ?, outputs = ?, \
             finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') WHERE id = ?",
        )
        .bind(timings.to_string())
        .bind(outputs.to_string())
        .bind(id)
        .execute(&mut *tx)
        .await
        .map_err(&err)?;
        for (name, value) in metrics {
            sqlx::query(
                "INSERT OR REPLACE INTO run_metrics (run_id, name, value) VALUES (?, ?, ?)",
            )
            .bind(id)
            .bind(name)
            .bind(value)
            .execute(&mut *tx)
            .await
            .map_err(&err)?;
        }
        tx.commit().await.map_err(&err)
    }

    /// Marks a run failed with its error.
    pub async fn fail_run(&self, id: i64, error: &str) -> Result<(), StoreError> {
        sqlx::query(
            "UPDATE runs SET status = 'failed', error = ?, \
             finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') WHERE id = ?",
        )
        .bind(error)
        .bind(id)
        .execute(self.pool())
        .await
        .map_err(self.catalog_error())?;
        Ok(())
    }

    /// The run with this id.
    pub async fn run_record(&self, id: i64) -> Result<Option<RunRecord>, StoreError> {
        let row = sqlx::query(
            "SELECT id, kind, dataset, dataset_hash, parameters, plugins, status, error, timings, \
             outputs, started_at, finished_at FROM runs WHERE id = ?",
        )
        .bind(id)
        .fetch_optional(self.pool())
        .await
        .map_err(self.catalog_error())?;
        let Some(r) = row else { return Ok(None) };
        let get = || -> Result<RunRecord, sqlx::Error> {
            Ok(RunRecord {
                id: r.try_get("id")?,
                kind: r.try_get("kind")?,
                dataset: r.try_get("dataset")?,
                dataset_hash: r.try_get("dataset_hash")?,
                parameters: json(r.try_get("parameters")?),
                plugins: json(r.try_get("plugins")?),
                status: r.try_get("status")?,
                error: r.try_get("error")?,
                timings: json(r.try_get("timings")?),
                outputs: json(r.try_get("outputs")?),
                started_at: r.try_get("started_at")?,
                finished_at: r.try_get("finished_at")?,
            })
        };
        get().map(Some).map_err(self.catalog_error())
    }

    /// The id of the latest finished run of `kind` on `dataset`, if any.
    pub async fn latest_run(&self, kind: &str, dataset: &str) -> Result<Option<i64>, StoreError> {
        sqlx::query_scalar(
            "SELECT max(id) FROM runs WHERE kind = ? AND dataset = ? AND status = 'done'",
        )
        .bind(kind)
        .bind(dataset)
        .fetch_one(self.pool())
        .await
        .map_err(self.catalog_error())
    }

    /// The latest finished mining run of `dataset` (with content hash `dataset_hash`) whose
    /// outputs record `key` as their `reuse_key` (the plugins' checksums and every resolved
    /// parameter) and whose summaries are still in its folder: a repeated `dfr mine` with the
    /// same inputs answers with it instead of mining again.
    pub async fn reusable_mine_run(
        &self,
        dataset: &str,
        dataset_hash: &str,
        key: &Value,
    ) -> Result<Option<i64>, StoreError> {
        let ids: Vec<i64> = sqlx::query_scalar(
            "SELECT id FROM runs WHERE kind = 'mine' AND status = 'done' AND dataset = ? AND \
             dataset_hash = ? AND json_extract(outputs, '$.reuse_key') = ? ORDER BY id DESC",
        )
        .bind(dataset)
        .bind(dataset_hash)
        .bind(key.to_string())
        .fetch_all(self.pool())
        .await
        .map_err(self.catalog_error())?;
        let dir = |id: i64| self.root().join("runs").join(id.to_string());
        Ok(ids.into_iter().find(|&id| dir(id).join(RUN_SUMMARIES).is_file()))
    }

    /// The trends of run `id` — a `mine` run, or a `dfr run` pipeline whose output is a
    /// trends table — or an error saying why it has none: it does not exist, did not finish,
    /// or its output is another kind of table. A pipeline run stored without its summaries
    /// (before `dfr run` made them) gets them now, built once from its output and stored.
    pub async fn trends_run(&self, id: i64) -> Result<TrendsRun, StoreError> {
        let Some(r) = self.run_record(id).await? else {
            return Err(StoreError::Run {
                id,
                message: format!("no run {id} in workspace {}", self.root().display()),
            });
        };
        let output = output_kind(&r.kind, &r.outputs);
        let no_trends = |why: String| StoreError::Run {
            id,
            message: format!("run {id} is a {} run {why}: it has no trends", r.kind),
        };
        if r.status != "done" {
            let error = r.error.as_deref().map(|e| format!(" ({e})")).unwrap_or_default();
            return Err(no_trends(format!("with status {}{error}", r.status)));
        }
        let dir = self.root().join("runs").join(id.to_string());
        let run = match (r.kind.as_str(), output.as_deref()) {
            ("mine", _) => TrendsRun {
                id,
                trends_file: dir.join("trends.parquet"),
                summaries_file: dir.join(RUN_SUMMARIES),
            },
            ("pipeline", Some("trends")) => TrendsRun {
                id,
                trends_file: dir.join(PIPELINE_OUTPUT),
                summaries_file: dir.join(RUN_SUMMARIES),
            },
            (_, Some(kind)) => {
                return Err(no_trends(format!("whose output is a {kind} table, not trends")));
            }
            (_, None) => return Err(no_trends("without a trends table".into())),
        };
        if !run.summaries_file.is_file() && !run.trends_file.is_file() {
            // A mining run keeps its summaries and recomputes its full trends: without the
            // summaries there is nothing to build them from here.
            return Err(StoreError::Run {
                id,
                message: format!(
                    "run {id}'s {} is missing (`dfr doctor` checks the workspace); mine the \
                     dataset again to answer trend queries",
                    run.summaries_file.display()
                ),
            });
        }
        if !run.summaries_file.is_file() {
            // The summaries are derived from the trends: missing, they are built again (and
            // their new digest recorded), from trends checked first.
            self.check_run_file_sizes(id, Some(&run.trends_file)).await?;
            self.summarise_trends_file(id, &run.trends_file, &run.summaries_file).await?;
            let files = self.digest_run_files(id)?;
            let err = self.catalog_error();
            let mut tx = self.pool().begin_with("BEGIN IMMEDIATE").await.map_err(&err)?;
            self.forget_run_file(&mut tx, id, &run.summaries_file).await?;
            self.record_run_files(&mut tx, id, &files).await?;
            tx.commit().await.map_err(&err)?;
        }
        // The cheap check of every read: the files are the size the catalog recorded (their
        // pages' checksums are checked as they are read).
        self.check_run_file_sizes(id, None).await?;
        Ok(run)
    }

    /// [`trends_run`](Self::trends_run), then [`check_trend_query`](Self::check_trend_query):
    /// the run `dfr trends` and `dfr plot` answer `q` from, once it is known to have what `q`
    /// asks for.
    pub async fn checked_trends_run(
        &self,
        id: i64,
        q: &crate::TrendQuery,
    ) -> Result<TrendsRun, StoreError> {
        let run = self.trends_run(id).await?;
        self.check_trend_query(id, q).await?;
        Ok(run)
    }

    /// Every run, oldest first, as `dfr runs` lists them.
    pub async fn runs(&self) -> Result<Vec<RunListing>, StoreError> {
        let rows = sqlx::query(
            "SELECT id, kind, dataset, parameters, plugins, status, error, outputs, started_at, \
             finished_at, (julianday(finished_at) - julianday(started_at)) * 86400.0 AS seconds \
             FROM runs ORDER BY id",
        )
        .fetch_all(self.pool())
        .await
        .map_err(self.catalog_error())?;
        let listing = |r: &sqlx::sqlite::SqliteRow| -> Result<RunListing, sqlx::Error> {
            let kind: String = r.try_get("kind")?;
            let plugins = match json(r.try_get("plugins")?) {
                Value::Array(list) => list
                    .iter()
                    .map(|p| PluginUse {
                        name: p["name"].as_str().unwrap_or_default().to_string(),
                        version: p["version"].as_str().unwrap_or_default().to_string(),
                    })
                    .collect(),
                _ => Vec::new(),
            };
            Ok(RunListing {
                id: r.try_get("id")?,
                output: output_kind(&kind, &json(r.try_get("outputs")?)),
                kind,
                dataset: r.try_get("dataset")?,
                plugins,
                parameters: json(r.try_get("parameters")?),
                status: r.try_get("status")?,
                error: r.try_get("error")?,
                created: r.try_get("started_at")?,
                finished: r.try_get("finished_at")?,
                duration_seconds: r.try_get("seconds")?,
            })
        };
        rows.iter().map(listing).collect::<Result<_, _>>().map_err(self.catalog_error())
    }
}

/// The file a mining run keeps its fitted chain in, under `runs/<id>/` (a saved model: each
/// stage's plugin, checksum, parameters and fitted state), from which its full trends are
/// recomputed on demand instead of being stored.
pub const RUN_CHAIN: &str = "chain.json";

/// The file a pipeline run keeps its output table in, under `runs/<id>/`.
pub const PIPELINE_OUTPUT: &str = "output.parquet";

/// The file a run whose output is trends keeps their object-level summaries in, under
/// `runs/<id>/` (its class-level trends are in the catalog).
pub const RUN_SUMMARIES: &str = "summaries.parquet";

/// The kind of table a run's output is (`trends` for a mining run; a pipeline run records its
/// own), if known.
fn output_kind(kind: &str, outputs: &Value) -> Option<String> {
    match kind {
        "mine" => Some("trends".into()),
        _ => outputs["kind"].as_str().map(str::to_string),
    }
}

/// Where a run's trends are: what `dfr trends` and `dfr plot` read.
#[derive(Debug, Clone)]
pub struct TrendsRun {
    /// The run's id.
    pub id: i64,
    /// The trends table, `object_id, label, split, a, b, t, dfr`: a pipeline run's output, or
    /// a mining run's `trends.parquet` — which only a run mined before dfr recomputed trends on
    /// demand has (`is_file()` says; a newer run has its [`RUN_CHAIN`] instead).
    pub trends_file: PathBuf,
    /// Its object-level summaries (see [`crate::summaries`]).
    pub summaries_file: PathBuf,
}

/// A plugin a run used.
#[derive(Debug, Clone, Serialize)]
pub struct PluginUse {
    /// Its name.
    pub name: String,
    /// Its version.
    pub version: String,
}

/// A run as `dfr runs` lists it.
#[derive(Debug, Clone, Serialize)]
pub struct RunListing {
    /// Its id (what `dfr trends` and `dfr plot` take).
    pub id: i64,
    /// `mine` or `pipeline`.
    pub kind: String,
    /// The dataset it ran on (its name then).
    pub dataset: String,
    /// The kind of table it produced (`trends`, `features`, `predictions`, …), if it finished.
    pub output: Option<String>,
    /// The plugins of its stages, in order.
    pub plugins: Vec<PluginUse>,
    /// The resolved parameters of every stage: `[{stage, params}]`.
    pub parameters: Value,
    /// `running`, `done` or `failed`.
    pub status: String,
    /// Why it failed.
    pub error: Option<String>,
    /// When it started (UTC, ISO 8601).
    pub created: String,
    /// When it ended.
    pub finished: Option<String>,
    /// How long it took, for a run that ended.
    pub duration_seconds: Option<f64>,
}
