//! Keeping a workspace whole after crashes. A process killed mid-import or mid-run leaves at
//! most hidden temporary files (`.dfr-<pid>-…tmp`), a dataset file the catalog does not name,
//! or a run stuck in `running`; none of it is visible as data. Every writing open recovers what
//! ended processes left ([`Workspace::recover`]); `dfr doctor` checks everything else
//! ([`Workspace::check`]) and, asked to, removes what is safe to remove
//! ([`Workspace::repair`]).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use dfr_core::atomic::{process_alive, temporary_owner};
use serde::Serialize;
use sqlx::Row;

use crate::page_checksums::{FileDigest, open_checked};
use crate::workspace::{CATALOG_FILE, DATASETS_DIR};
use crate::{StoreError, Workspace};

/// The folder of run outputs inside a workspace.
const RUNS_DIR: &str = "runs";

/// How old a leftover file of unknown owner must be before `repair` removes it (a live
/// process's file is never that old between its write and its commit).
const STALE_AFTER: Duration = Duration::from_secs(600);

/// This machine's name, to tell this machine's processes from another's on a shared folder.
pub fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .or_else(|_| std::fs::read_to_string("/etc/hostname"))
        .map(|s| s.trim().to_string())
        .ok()
        .filter(|s| !s.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_else(|| "unknown".into())
}

/// What a writing open cleaned up.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Recovered {
    /// Runs marked failed because their process had ended.
    pub interrupted_runs: Vec<i64>,
    /// Temporary files of ended processes, removed.
    pub removed_temporaries: Vec<PathBuf>,
}

/// One thing `dfr doctor` found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Problem {
    /// What kind of problem: `integrity` (the catalog is damaged), `foreign_key`,
    /// `missing_file`, `file_mismatch` (a dataset's or run's file differs from what the catalog
    /// recorded or fails its pages' checksums), `interrupted_run`, `orphan_file`,
    /// `orphan_run_folder`, `temporary`, `missing_output`.
    pub kind: &'static str,
    /// The file, dataset or run concerned.
    pub subject: String,
    /// What is wrong, in words.
    pub detail: String,
    /// Whether `dfr doctor --fix` can repair it (by removing a file nothing names).
    pub fixable: bool,
}

/// What `dfr doctor` found.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Health {
    /// `PRAGMA integrity_check`'s answer (`["ok"]` when the catalog is sound).
    pub integrity: Vec<String>,
    /// Datasets whose file was checked (exists, size and SHA-256 as recorded).
    pub datasets_checked: usize,
    /// Run files checked (size and SHA-256 as recorded, or their pages' checksums).
    pub run_files_checked: usize,
    /// Runs checked.
    pub runs_checked: usize,
    /// Everything that is wrong.
    pub problems: Vec<Problem>,
    /// Temporary files of live processes (work in progress, not a problem).
    pub in_progress: Vec<String>,
}

/// The files directly inside `dir` (none if it does not exist).
fn files_in(dir: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(dir)
        .map(|d| d.filter_map(Result::ok).map(|e| e.path()).collect())
        .unwrap_or_default()
}

/// `dir` and its run folders: where temporary files may be left.
fn temporary_homes(root: &Path) -> Vec<PathBuf> {
    let mut dirs = vec![root.to_path_buf(), root.join(DATASETS_DIR)];
    dirs.extend(files_in(&root.join(RUNS_DIR)).into_iter().filter(|p| p.is_dir()));
    dirs
}

fn file_name(path: &Path) -> String {
    path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
}

/// A file left by an import or a writer of an older dfr, whose names carry no pid.
fn legacy_temporary(name: &str) -> bool {
    (name.starts_with(".import-") || name.starts_with(".dfr-")) && name.ends_with(".tmp")
}

fn older_than(path: &Path, age: Duration) -> bool {
    std::fs::metadata(path)
        .and_then(|m| m.modified())
        .ok()
        .and_then(|t| SystemTime::now().duration_since(t).ok())
        .is_some_and(|d| d >= age)
}

/// `path` relative to the workspace `root`, as the catalog names files.
fn relative(root: &Path, path: &Path) -> String {
    path.strip_prefix(root).unwrap_or(path).display().to_string()
}

/// Checks that `path` is there with `bytes` bytes: what every read checks before it starts.
fn check_size(path: &Path, bytes: u64) -> Result<(), StoreError> {
    let damaged = |detail| StoreError::Damaged { path: path.to_path_buf(), detail };
    match std::fs::metadata(path) {
        Err(e) => Err(damaged(format!("cannot read it: {e}"))),
        Ok(m) if m.len() != bytes => {
            Err(damaged(format!("{} bytes, the catalog recorded {bytes}", m.len())))
        }
        Ok(_) => Ok(()),
    }
}

/// The catalog's problem, for `dfr doctor`.
fn catalog_problem(detail: String) -> Problem {
    Problem { kind: "integrity", subject: CATALOG_FILE.into(), detail, fixable: false }
}

/// What SQLite says of a damaged catalog, if `e` is that (`SQLITE_CORRUPT`, `SQLITE_NOTADB`,
/// or the quick check before a write).
pub fn catalog_damage(e: &StoreError) -> Option<String> {
    let text = match e {
        StoreError::CatalogDamaged { detail, .. } => return Some(detail.clone()),
        StoreError::Catalog { source, .. } => source.to_string(),
        StoreError::Migrate { source, .. } => source.to_string(),
        _ => return None,
    };
    ["malformed", "file is not a database", "database disk image", "(code: 11)", "(code: 26)"]
        .iter()
        .any(|m| text.contains(m))
        .then_some(text)
}

impl Health {
    /// What `dfr doctor` reports of a workspace whose catalog could not even be opened because
    /// it is damaged (`None` for another error).
    pub fn of_unopenable_catalog(e: &StoreError) -> Option<Health> {
        let detail = catalog_damage(e)?;
        Some(Health {
            integrity: vec![detail.clone()],
            problems: vec![catalog_problem(detail)],
            ..Health::default()
        })
    }
}

impl Workspace {
    /// Marks `running` runs of this machine whose process has ended as failed, and removes the
    /// temporary files of ended processes. Safe while other processes work: a live process's
    /// runs and files are left alone.
    pub async fn recover(&self) -> Result<Recovered, StoreError> {
        let err = self.catalog_error();
        let mut recovered = Recovered::default();
        let host = host_name();
        let rows = sqlx::query("SELECT id, pid, host FROM runs WHERE status = 'running'")
            .fetch_all(self.pool())
            .await
            .map_err(&err)?;
        for row in rows {
            let id: i64 = row.try_get("id").map_err(&err)?;
            let pid: Option<i64> = row.try_get("pid").map_err(&err)?;
            let run_host: Option<String> = row.try_get("host").map_err(&err)?;
            let Some(pid) = pid.and_then(|p| u32::try_from(p).ok()) else { continue };
            if run_host.as_deref() != Some(host.as_str()) || process_alive(pid) {
                continue;
            }
            if let Err(e) = self.ensure_writable().await {
                // A damaged catalog is not written to, not even to recover; `dfr doctor` says so.
                tracing::warn!("{e}");
                break;
            }
            sqlx::query(
                "UPDATE runs SET status = 'failed', error = ?, \
                 finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') \
                 WHERE id = ? AND status = 'running'",
            )
            .bind(format!("interrupted: process {pid} ended before the run finished"))
            .bind(id)
            .execute(self.pool())
            .await
            .map_err(&err)?;
            recovered.interrupted_runs.push(id);
        }
        for dir in temporary_homes(self.root()) {
            for path in files_in(&dir) {
                let dead =
                    temporary_owner(&file_name(&path)).is_some_and(|pid| !process_alive(pid));
                if dead && std::fs::remove_file(&path).is_ok() {
                    recovered.removed_temporaries.push(path);
                }
            }
        }
        Ok(recovered)
    }

    /// Checks the workspace: the catalog's integrity and foreign keys, every dataset file
    /// (exists, size and SHA-256 as recorded), every finished run's files (size and SHA-256 as
    /// recorded, and their pages' checksums), runs left `running` by an ended process, files
    /// nothing names, and leftover temporary files. A catalog too damaged to be read is a
    /// problem found, not an error.
    pub async fn check(&self) -> Result<Health, StoreError> {
        let mut health = Health::default();
        match sqlx::query_scalar::<_, String>("PRAGMA integrity_check").fetch_all(self.pool()).await
        {
            Ok(answer) => health.integrity = answer,
            Err(e) => health.integrity = vec![e.to_string()],
        }
        if health.integrity != ["ok"] {
            health.problems.push(catalog_problem(health.integrity.join("; ")));
        }
        match self.check_contents(&mut health).await {
            Ok(()) => Ok(health),
            Err(e) => match catalog_damage(&e) {
                // What the integrity check found already explains a failed read.
                Some(detail) => {
                    if health.integrity == ["ok"] {
                        health.problems.push(catalog_problem(detail));
                    }
                    Ok(health)
                }
                None => Err(e),
            },
        }
    }

    async fn check_contents(&self, health: &mut Health) -> Result<(), StoreError> {
        let err = self.catalog_error();
        let root = self.root().to_path_buf();
        let problem = |kind, subject: String, detail: String, fixable| Problem {
            kind,
            subject,
            detail,
            fixable,
        };
        let broken =
            sqlx::query("PRAGMA foreign_key_check").fetch_all(self.pool()).await.map_err(&err)?;
        for row in broken {
            let table: String = row.try_get(0).map_err(&err)?;
            let parent: String = row.try_get(2).map_err(&err)?;
            health.problems.push(problem(
                "foreign_key",
                table.clone(),
                format!("a row of {table} names a missing row of {parent}"),
                false,
            ));
        }

        let datasets = sqlx::query("SELECT name, file, file_sha256, file_bytes FROM datasets")
            .fetch_all(self.pool())
            .await
            .map_err(&err)?;
        let mut named: BTreeSet<PathBuf> = BTreeSet::new();
        for row in datasets {
            let name: String = row.try_get("name").map_err(&err)?;
            let file: String = row.try_get("file").map_err(&err)?;
            let sha: String = row.try_get("file_sha256").map_err(&err)?;
            let bytes: i64 = row.try_get("file_bytes").map_err(&err)?;
            let path = root.join(&file);
            named.insert(path.clone());
            health.datasets_checked += 1;
            let subject = format!("dataset '{name}' ({file})");
            match std::fs::metadata(&path) {
                Err(e) => health.problems.push(problem(
                    "missing_file",
                    subject,
                    format!("cannot read the file: {e}"),
                    false,
                )),
                Ok(m) if m.len() as i64 != bytes => health.problems.push(problem(
                    "file_mismatch",
                    subject,
                    format!("{} bytes, the catalog recorded {bytes}", m.len()),
                    false,
                )),
                Ok(_) => match dfr_core::digest::file_sha256(&path) {
                    Ok(found) if found == sha => {}
                    Ok(found) => health.problems.push(problem(
                        "file_mismatch",
                        subject,
                        format!("SHA-256 {found}, the catalog recorded {sha}"),
                        false,
                    )),
                    Err(e) => health.problems.push(problem(
                        "missing_file",
                        subject,
                        format!("cannot read the file: {e}"),
                        false,
                    )),
                },
            }
        }
        for path in files_in(&root.join(DATASETS_DIR)) {
            let name = file_name(&path);
            if named.contains(&path) || temporary_owner(&name).is_some() || legacy_temporary(&name)
            {
                continue;
            }
            health.problems.push(problem(
                "orphan_file",
                path.display().to_string(),
                "no dataset in the catalog names this file (an import killed before its \
                 commit, or a file put here by hand)"
                    .into(),
                true,
            ));
        }

        let host = host_name();
        let runs = sqlx::query("SELECT id, kind, status, pid, host FROM runs")
            .fetch_all(self.pool())
            .await
            .map_err(&err)?;
        let mut run_ids = BTreeSet::new();
        for row in runs {
            let id: i64 = row.try_get("id").map_err(&err)?;
            let kind: String = row.try_get("kind").map_err(&err)?;
            let status: String = row.try_get("status").map_err(&err)?;
            let pid: Option<i64> = row.try_get("pid").map_err(&err)?;
            let run_host: Option<String> = row.try_get("host").map_err(&err)?;
            run_ids.insert(id.to_string());
            health.runs_checked += 1;
            let dir = root.join(RUNS_DIR).join(id.to_string());
            match status.as_str() {
                "running" => {
                    let dead = pid.and_then(|p| u32::try_from(p).ok()).is_some_and(|p| {
                        run_host.as_deref() == Some(host.as_str()) && !process_alive(p)
                    });
                    if dead {
                        health.problems.push(problem(
                            "interrupted_run",
                            format!("run {id}"),
                            format!(
                                "status 'running' but its process {} has ended",
                                pid.unwrap_or_default()
                            ),
                            true,
                        ));
                    }
                }
                "done" => {
                    // A mining run stores its summaries (its full trends are recomputed on
                    // demand; a run mined before that also has `trends.parquet`).
                    let expected = match kind.as_str() {
                        "mine" => Some(crate::RUN_SUMMARIES),
                        "pipeline" => Some("output.parquet"),
                        _ => None,
                    };
                    if let Some(file) = expected
                        && !dir.join(file).is_file()
                    {
                        health.problems.push(problem(
                            "missing_output",
                            format!("run {id}"),
                            format!("{} is missing", dir.join(file).display()),
                            false,
                        ));
                    }
                    self.check_run_files(id, &dir, health).await?;
                }
                _ => {}
            }
        }
        for dir in files_in(&root.join(RUNS_DIR)) {
            if dir.is_dir() && !run_ids.contains(&file_name(&dir)) {
                health.problems.push(problem(
                    "orphan_run_folder",
                    dir.display().to_string(),
                    "no run in the catalog has this id".into(),
                    true,
                ));
            }
        }
        for dir in temporary_homes(&root) {
            for path in files_in(&dir) {
                let name = file_name(&path);
                match temporary_owner(&name) {
                    Some(pid) if process_alive(pid) => {
                        health.in_progress.push(path.display().to_string());
                    }
                    Some(pid) => health.problems.push(problem(
                        "temporary",
                        path.display().to_string(),
                        format!("left by process {pid}, which has ended"),
                        true,
                    )),
                    None if legacy_temporary(&name) => health.problems.push(problem(
                        "temporary",
                        path.display().to_string(),
                        "a temporary file of unknown owner".into(),
                        true,
                    )),
                    None => {}
                }
            }
        }
        Ok(())
    }

    /// Checks run `id`'s files in `dir`: those the catalog recorded against their size and
    /// SHA-256, the Parquet files it did not (a run recorded before dfr kept them) against their
    /// pages' checksums.
    async fn check_run_files(
        &self,
        id: i64,
        dir: &Path,
        health: &mut Health,
    ) -> Result<(), StoreError> {
        let recorded = self.run_files(id).await?;
        let mut seen = BTreeSet::new();
        for (file, digest) in &recorded {
            health.run_files_checked += 1;
            let path = self.root().join(file);
            seen.insert(path.clone());
            let found = match std::fs::metadata(&path) {
                Err(e) => Err(format!("cannot read the file: {e}")),
                Ok(m) if m.len() != digest.bytes => {
                    Err(format!("{} bytes, the catalog recorded {}", m.len(), digest.bytes))
                }
                Ok(_) => match dfr_core::digest::file_sha256(&path) {
                    Ok(sha) if sha == digest.sha256 => Ok(()),
                    Ok(sha) => {
                        Err(format!("SHA-256 {sha}, the catalog recorded {}", digest.sha256))
                    }
                    Err(e) => Err(format!("cannot read the file: {e}")),
                },
            };
            if let Err(detail) = found {
                health.problems.push(Problem {
                    kind: "file_mismatch",
                    subject: format!("run {id} ({file})"),
                    detail,
                    fixable: false,
                });
            }
        }
        for path in files_in(dir) {
            let name = file_name(&path);
            if seen.contains(&path) || !name.ends_with(".parquet") {
                continue;
            }
            health.run_files_checked += 1;
            let pages = open_checked(&path, Default::default()).and_then(|(file, _)| {
                file.check_all()
                    .map_err(|source| StoreError::Parquet { path: path.clone(), source })
            });
            if let Err(e) = pages {
                health.problems.push(Problem {
                    kind: "file_mismatch",
                    subject: format!("run {id} ({})", relative(self.root(), &path)),
                    detail: e.to_string(),
                    fixable: false,
                });
            }
        }
        Ok(())
    }

    /// Refuses to write to a catalog that fails SQLite's `PRAGMA quick_check` (run once per
    /// process, before its first write): writing to a damaged database can only spread the
    /// damage, and `dfr doctor` should see it as it was found.
    pub async fn ensure_writable(&self) -> Result<(), StoreError> {
        let answer = match self.write_check.get() {
            Some(answer) => answer.clone(),
            None => {
                let answer = match sqlx::query_scalar::<_, String>("PRAGMA quick_check")
                    .fetch_all(self.pool())
                    .await
                {
                    Ok(lines) if lines == ["ok"] => Ok(()),
                    Ok(lines) => Err(lines.join("; ")),
                    Err(e) => Err(e.to_string()),
                };
                let _ = self.write_check.set(answer.clone());
                answer
            }
        };
        answer.map_err(|detail| StoreError::CatalogDamaged {
            path: self.root().join(CATALOG_FILE),
            detail,
        })
    }

    /// Checks that dataset `name`'s file `path` has the size the catalog recorded.
    pub(crate) async fn check_dataset_size(
        &self,
        name: &str,
        path: &Path,
    ) -> Result<(), StoreError> {
        let bytes: Option<i64> =
            sqlx::query_scalar("SELECT file_bytes FROM datasets WHERE name = ?")
                .bind(name)
                .fetch_optional(self.pool())
                .await
                .map_err(self.catalog_error())?;
        match bytes {
            Some(bytes) => check_size(path, bytes as u64),
            None => Ok(()),
        }
    }

    /// The files the catalog recorded for run `id`, relative to the workspace, with their digests.
    pub(crate) async fn run_files(&self, id: i64) -> Result<Vec<(String, FileDigest)>, StoreError> {
        let rows =
            sqlx::query("SELECT file, sha256, bytes FROM run_files WHERE run_id = ? ORDER BY file")
                .bind(id)
                .fetch_all(self.pool())
                .await
                .map_err(self.catalog_error())?;
        rows.iter()
            .map(|r| {
                let bytes: i64 = r.try_get("bytes")?;
                Ok((
                    r.try_get("file")?,
                    FileDigest { sha256: r.try_get("sha256")?, bytes: bytes as u64 },
                ))
            })
            .collect::<Result<_, sqlx::Error>>()
            .map_err(self.catalog_error())
    }

    /// Checks that run `id`'s recorded files (or only `only`, if recorded) have the sizes the
    /// catalog recorded.
    pub(crate) async fn check_run_file_sizes(
        &self,
        id: i64,
        only: Option<&Path>,
    ) -> Result<(), StoreError> {
        for (file, digest) in self.run_files(id).await? {
            let path = self.root().join(file);
            if only.is_none_or(|only| only == path) {
                check_size(&path, digest.bytes)?;
            }
        }
        Ok(())
    }

    /// The bytes of run `id`'s small file `path` (a mining run's `chain.json`), checked against
    /// the SHA-256 and size the catalog recorded for it: a damaged file is an error naming it
    /// (and `dfr doctor`), never read as if it were the run's.
    pub async fn read_run_file(&self, id: i64, path: &Path) -> Result<Vec<u8>, StoreError> {
        let name = relative(self.root(), path);
        let recorded = self.run_files(id).await?.into_iter().find(|(file, _)| *file == name);
        let damaged = |detail| StoreError::Damaged { path: path.to_path_buf(), detail };
        let Some((_, digest)) = recorded else {
            return Err(damaged("the catalog records no such file of the run".into()));
        };
        let bytes = std::fs::read(path).map_err(|e| damaged(format!("cannot read it: {e}")))?;
        let sha256 = hex::encode(<sha2::Sha256 as sha2::Digest>::digest(&bytes));
        if bytes.len() as u64 != digest.bytes || sha256 != digest.sha256 {
            return Err(damaged(format!(
                "its SHA-256 is {}…, the catalog recorded {}…",
                &sha256[..12],
                digest.sha256.chars().take(12).collect::<String>()
            )));
        }
        Ok(bytes)
    }

    /// Notes that this process has just written `path` (a run's file) with `digest`, taken as
    /// its bytes went out (the [`crate::ParallelParquetWriter`]'s): recording the run then
    /// takes it instead of reading the file again (a file of another size is read).
    pub fn remember_written(&self, path: &Path, digest: FileDigest) {
        if let Ok(mut written) = self.written.lock() {
            written.insert(path.to_path_buf(), digest);
        }
    }

    /// Forgets the digest recorded for run `id`'s file `path` (a file built again), in `tx`.
    pub(crate) async fn forget_run_file(
        &self,
        tx: &mut sqlx::SqliteConnection,
        id: i64,
        path: &Path,
    ) -> Result<(), StoreError> {
        sqlx::query("DELETE FROM run_files WHERE run_id = ? AND file = ?")
            .bind(id)
            .bind(relative(self.root(), path))
            .execute(&mut *tx)
            .await
            .map_err(self.catalog_error())?;
        Ok(())
    }

    /// The SHA-256 and size of every file in run `id`'s folder (temporary files aside), for
    /// the catalog: what reading the run's files and `dfr doctor` check them against.
    pub(crate) fn digest_run_files(
        &self,
        id: i64,
    ) -> Result<Vec<(String, FileDigest)>, StoreError> {
        let dir = self.root().join(RUNS_DIR).join(id.to_string());
        let mut out = Vec::new();
        for path in files_in(&dir) {
            let name = file_name(&path);
            if !path.is_file() || temporary_owner(&name).is_some() || legacy_temporary(&name) {
                continue;
            }
            let io = |source| StoreError::Io { path: path.clone(), source };
            let bytes = std::fs::metadata(&path).map_err(io)?.len();
            let known = self.written.lock().ok().and_then(|mut w| w.remove(&path));
            let digest = match known {
                Some(digest) if digest.bytes == bytes => digest,
                _ => {
                    FileDigest { sha256: dfr_core::digest::file_sha256(&path).map_err(io)?, bytes }
                }
            };
            out.push((relative(self.root(), &path), digest));
        }
        out.sort_by(|a, b| a.0.cmp(&b.0));
        Ok(out)
    }

    /// Records `files` (from [`digest_run_files`](Self::digest_run_files)) as run `id`'s, in
    /// the transaction `tx`; a file recorded already keeps the digest it was recorded with.
    pub(crate) async fn record_run_files(
        &self,
        tx: &mut sqlx::SqliteConnection,
        id: i64,
        files: &[(String, FileDigest)],
    ) -> Result<(), StoreError> {
        for (file, digest) in files {
            sqlx::query(
                "INSERT OR IGNORE INTO run_files (run_id, file, sha256, bytes) VALUES (?, ?, ?, ?)",
            )
            .bind(id)
            .bind(file)
            .bind(&digest.sha256)
            .bind(digest.bytes as i64)
            .execute(&mut *tx)
            .await
            .map_err(self.catalog_error())?;
        }
        Ok(())
    }

    /// Repairs what `check` found fixable: interrupted runs marked failed, temporary files of
    /// ended processes removed, and orphan files and run folders removed once they are older
    /// than ten minutes (a live import's file is renamed and committed within moments).
    /// Returns what was done, one line each.
    pub async fn repair(&self, health: &Health) -> Result<Vec<String>, StoreError> {
        let mut done = Vec::new();
        let recovered = self.recover().await?;
        done.extend(recovered.interrupted_runs.iter().map(|id| format!("marked run {id} failed")));
        done.extend(
            recovered.removed_temporaries.iter().map(|p| format!("removed {}", p.display())),
        );
        for p in &health.problems {
            let path = PathBuf::from(&p.subject);
            let removable = matches!(p.kind, "orphan_file" | "orphan_run_folder" | "temporary");
            if !removable || !path.exists() || !older_than(&path, STALE_AFTER) {
                continue;
            }
            let removed = if path.is_dir() {
                std::fs::remove_dir_all(&path)
            } else {
                std::fs::remove_file(&path)
            };
            if removed.is_ok() {
                done.push(format!("removed {}", path.display()));
            }
        }
        Ok(done)
    }
}
