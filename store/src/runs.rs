//! Runs in the catalog: a row is written when a run starts (`running`) and completed when it
//! ends (`done` with its outputs, or `failed` with its error), so a crash leaves a visible
//! `running` row rather than nothing.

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

    /// Completes a run: `done` with its timings, outputs and metrics.
    pub async fn finish_run(
        &self,
        id: i64,
        timings: &Value,
        outputs: &Value,
        metrics: &[(&str, f64)],
    ) -> Result<(), StoreError> {
        // The run's files are written; its row does not say so yet.
        dfr_core::fault::point("run:finishing");
        let err = self.catalog_error();
        let mut tx = self.pool().begin_with("BEGIN IMMEDIATE").await.map_err(&err)?;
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

    /// The folder of a finished mining run (its trends and summaries), or an error saying why
    /// the run has none: it does not exist, is not a mining run, or did not finish.
    pub async fn mined_run_dir(&self, id: i64) -> Result<std::path::PathBuf, StoreError> {
        match self.run_record(id).await? {
            Some(r) if r.kind == "mine" && r.status == "done" => {
                Ok(self.root().join("runs").join(id.to_string()))
            }
            Some(r) => Err(StoreError::Run {
                id,
                message: format!(
                    "run {id} is a {} run with status {}{}: it has no trends",
                    r.kind,
                    r.status,
                    r.error.as_deref().map(|e| format!(" ({e})")).unwrap_or_default()
                ),
            }),
            None => Err(StoreError::Run {
                id,
                message: format!("no run {id} in workspace {}", self.root().display()),
            }),
        }
    }
}
