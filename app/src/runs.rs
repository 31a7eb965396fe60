//! A run's one lifecycle, for every command that records one (`mine`, `run`): it is recorded
//! as `running`, its files are written into `runs/<id>/`, and it is committed `done` (with the
//! files' checksums, its timings, outputs and metrics) or marked `failed` with its error — and
//! a failed run keeps no files, since its outputs would be partial.

use std::path::{Path, PathBuf};

use dfr_store::{NewRun, RunListing, Workspace};
use serde_json::Value;

use crate::error::{AppError, Result};

/// The file a mining run keeps its trends in, under `runs/<id>/`.
pub const MINE_TRENDS: &str = "trends.parquet";
/// The file a pipeline run keeps its output table in.
pub use dfr_store::PIPELINE_OUTPUT;
/// The object-level summaries of a run whose output is trends.
pub use dfr_store::RUN_SUMMARIES;

/// A run that has been recorded as `running` and whose files are being written.
#[derive(Debug)]
pub struct Run<'w> {
    ws: &'w Workspace,
    id: i64,
    dir: PathBuf,
}

impl<'w> Run<'w> {
    /// Records the run as `running` and makes its folder.
    pub async fn start(ws: &'w Workspace, new: &NewRun<'_>) -> Result<Run<'w>> {
        let id = ws.start_run(new).await?;
        let run = Run { ws, id, dir: ws.root().join("runs").join(id.to_string()) };
        match ws.run_dir(id) {
            Ok(_) => Ok(run),
            Err(e) => Err(run.fail(e.into()).await),
        }
    }

    /// The run's id.
    pub fn id(&self) -> i64 {
        self.id
    }

    /// The path of one of the run's files (`name` one of this module's file names).
    pub fn file(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// A path as the run's outputs record it: relative to the workspace.
    pub fn relative(&self, path: &Path) -> String {
        path.strip_prefix(self.ws.root()).unwrap_or(path).display().to_string()
    }

    /// Commits the run as `done`; if that fails, the run is marked failed.
    pub async fn finish(
        self,
        timings: &Value,
        outputs: &Value,
        metrics: &[(&str, f64)],
    ) -> Result<i64> {
        match self.ws.finish_run(self.id, timings, outputs, metrics).await {
            Ok(()) => Ok(self.id),
            Err(e) => Err(self.fail(e.into()).await),
        }
    }

    /// Marks the run failed with `error`, removes its folder, and returns the error with the
    /// run named (or the catalog's own error if even marking it failed did not work).
    pub async fn fail(self, error: AppError) -> AppError {
        let id = self.id;
        if let Err(e) = self.ws.fail_run(id, &error.to_string()).await {
            return AppError::Context {
                context: format!("run {id} failed ({error}), and recording that failed too"),
                source: Box::new(e.into()),
            };
        }
        let _ = std::fs::remove_dir_all(&self.dir);
        AppError::Context { context: format!("run {id} failed"), source: Box::new(error) }
    }
}

/// Every run of the workspace at `root`, oldest first (none when it has no catalog: listing
/// never creates a workspace).
pub async fn list(root: &Path) -> Result<Vec<RunListing>> {
    let Some(ws) = Workspace::open_existing(root).await? else {
        return Ok(Vec::new());
    };
    let found = ws.runs().await;
    ws.close().await;
    Ok(found?)
}

/// Each stage of a listed run as `plugin version: k=v …` (`plugin version` when it was given
/// no parameters): the plugins a run records, each joined with the parameters recorded for it.
pub fn stage_descriptions(r: &RunListing) -> Vec<String> {
    let params: &[Value] = r.parameters.as_array().map_or(&[], Vec::as_slice);
    r.plugins
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let set: Vec<String> = params
                .get(i)
                .and_then(|s| s["params"].as_object())
                .into_iter()
                .flatten()
                .map(|(k, v)| match v {
                    Value::String(s) => format!("{k}={s}"),
                    other => format!("{k}={other}"),
                })
                .collect();
            if set.is_empty() {
                format!("{} {}", p.name, p.version)
            } else {
                format!("{} {}: {}", p.name, p.version, set.join(" "))
            }
        })
        .collect()
}

/// How long a listing's status line is at most: a failed run's error is cut there.
pub const STATUS_CHARS: usize = 60;

/// A listed run's status, with the start of its error ([`STATUS_CHARS`] characters, `…` when
/// cut) when it failed.
pub fn status_line(r: &RunListing) -> String {
    match &r.error {
        Some(e) if r.status == "failed" => {
            let short: String = e.chars().take(STATUS_CHARS).collect();
            let more = if e.chars().count() > STATUS_CHARS { "…" } else { "" };
            format!("failed: {short}{more}")
        }
        _ => r.status.clone(),
    }
}

#[cfg(test)]
mod tests {
    use serde_json::json;

    use super::*;

    fn new_run() -> NewRun<'static> {
        static PARAMS: std::sync::OnceLock<Value> = std::sync::OnceLock::new();
        let params = PARAMS.get_or_init(|| json!({}));
        NewRun {
            kind: "mine",
            dataset: "d",
            dataset_hash: "h",
            parameters: params,
            plugins: params,
            pipeline: None,
            seed: None,
        }
    }

    #[tokio::test]
    async fn a_failed_run_is_marked_failed_and_keeps_no_files() {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let ws = Workspace::open_or_create(dir.path()).await.expect("a workspace");
        let run = Run::start(&ws, &new_run()).await.expect("starts");
        let id = run.id();
        let file = run.file(MINE_TRENDS);
        std::fs::write(&file, b"partial").expect("writes");
        let e = run.fail(AppError::invalid("the miner broke")).await;
        assert_eq!(e.to_string(), format!("run {id} failed: the miner broke"));
        assert!(!file.parent().expect("a folder").exists(), "the run's folder is removed");
        let record = ws.run_record(id).await.expect("reads").expect("recorded");
        assert_eq!(record.status, "failed");
        assert_eq!(record.error.as_deref(), Some("the miner broke"));
        ws.close().await;
    }

    #[tokio::test]
    async fn a_finished_run_is_done_with_its_outputs() {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let ws = Workspace::open_or_create(dir.path()).await.expect("a workspace");
        let run = Run::start(&ws, &new_run()).await.expect("starts");
        std::fs::write(run.file("x.txt"), b"x").expect("writes");
        let id = run.finish(&json!({"total": 1.0}), &json!({"rows": 3}), &[]).await.expect("done");
        let record = ws.run_record(id).await.expect("reads").expect("recorded");
        assert_eq!(record.status, "done");
        assert_eq!(record.outputs["rows"], 3);
        ws.close().await;
        let listed = list(dir.path()).await.expect("listed");
        assert_eq!(
            listed.iter().map(|r| (r.id, r.status.as_str())).collect::<Vec<_>>(),
            [(id, "done")]
        );
        let empty = tempfile::tempdir().expect("a temporary folder");
        assert!(list(empty.path()).await.expect("listed").is_empty());
        assert!(!empty.path().join("catalog.sqlite").exists(), "listing creates nothing");
    }

    #[test]
    fn a_listing_joins_each_stage_with_its_parameters_and_cuts_a_long_error() {
        let uses = |name: &str, version: &str| dfr_store::PluginUse {
            name: name.into(),
            version: version.into(),
        };
        let listing = RunListing {
            id: 1,
            kind: "pipeline".into(),
            dataset: "d".into(),
            output: None,
            plugins: vec![uses("normalise", "0.1.0"), uses("dfr", "0.2.0")],
            parameters: json!([{"stage": 0, "params": {"timepoints": 10, "resample": "pick"}},
                               {"stage": 1, "params": {}}]),
            status: "failed".into(),
            error: Some("e".repeat(70)),
            created: "2026-01-01T00:00:00".into(),
            finished: None,
            duration_seconds: None,
        };
        assert_eq!(
            stage_descriptions(&listing),
            ["normalise 0.1.0: resample=pick timepoints=10", "dfr 0.2.0"]
        );
        assert_eq!(status_line(&listing), format!("failed: {}…", "e".repeat(60)));
    }
}
