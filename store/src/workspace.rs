//! The workspace: a folder with `catalog.sqlite` and `datasets/*.parquet`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::LazyLock;
use std::time::Duration;

use dfr_core::sources::parquet::ParquetSource;
use dfr_core::{PanelSource, SensorKind, SensorMeta};
use serde::Serialize;
use sqlx::migrate::{Migration, MigrationType, Migrator};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Connection, Row, SqliteConnection, SqlitePool};

use crate::StoreError;
use crate::catalog_stager::{CLEAR_STAGING, CatalogStager, STAGING_TABLE};
use crate::dataset_file::{WrittenDataset, sync_dir, write_temp};

/// The catalog's file name inside a workspace.
pub const CATALOG_FILE: &str = "catalog.sqlite";
/// The folder of dataset files inside a workspace.
pub const DATASETS_DIR: &str = "datasets";

/// The catalog's schema migrations, embedded in the binary: `(version, description, SQL)` of
/// each `migrations/<version>_<description>.sql`, in order. Listed by hand rather than with
/// `sqlx::migrate!`, whose proc-macro crates (a second sqlx, SQLite and tokio built for the
/// host) were a large share of a cold release build; a test checks this list against the
/// folder as sqlx reads it (same versions, descriptions and checksums), so a catalog migrated
/// by either way opens with the other.
const MIGRATIONS: &[(i64, &str, &str)] = &[
    (1, "catalog", include_str!("../migrations/0001_catalog.sql")),
    (2, "runs", include_str!("../migrations/0002_runs.sql")),
    (3, "trends", include_str!("../migrations/0003_trends.sql")),
    (4, "run owner", include_str!("../migrations/0004_run_owner.sql")),
    (5, "run files", include_str!("../migrations/0005_run_files.sql")),
    (6, "objects by position", include_str!("../migrations/0006_objects_by_position.sql")),
];

/// The migrator over [`MIGRATIONS`], built once (sqlx hashes each script for its checksum).
static MIGRATOR: LazyLock<Migrator> = LazyLock::new(|| migrator(MIGRATIONS));

/// A migrator over `migrations` (the tests build an older catalog with the first few).
fn migrator(migrations: &[(i64, &'static str, &'static str)]) -> Migrator {
    Migrator {
        migrations: migrations
            .iter()
            .map(|&(version, description, sql)| {
                // As sqlx's folder reader: a script opting out of the transaction says so first.
                let no_tx = sql.starts_with("-- no-transaction");
                Migration::new(
                    version,
                    description.into(),
                    MigrationType::Simple,
                    sql.into(),
                    no_tx,
                )
            })
            .collect(),
        ..Migrator::DEFAULT
    }
}

/// One row of `dfr datasets`.
#[derive(Debug, Clone, Serialize)]
pub struct DatasetSummary {
    /// The dataset's name.
    pub name: String,
    /// Number of objects.
    pub objects: i64,
    /// Number of sensors.
    pub sensors: i64,
    /// Number of classes.
    pub classes: i64,
    /// Shortest object, in readings.
    pub min_length: i64,
    /// Longest object, in readings.
    pub max_length: i64,
    /// Total readings (panel rows).
    pub readings: i64,
    /// SHA-256 of the canonical content.
    pub content_hash: String,
    /// Where it came from.
    pub origin: String,
    /// The format it was imported from.
    pub format: String,
    /// The Parquet file, relative to the workspace.
    pub file: String,
    /// When it was imported (UTC, ISO 8601).
    pub imported_at: String,
}

/// How many objects a class has.
#[derive(Debug, Clone, Serialize)]
pub struct ClassCount {
    /// The label.
    pub label: String,
    /// Its objects.
    pub objects: i64,
    /// Of which in the `train` split.
    pub train: i64,
    /// Of which in the `test` split.
    pub test: i64,
}

/// Everything `dfr show` prints about a dataset.
#[derive(Debug, Clone, Serialize)]
pub struct DatasetDetail {
    /// The catalog row.
    #[serde(flatten)]
    pub summary: DatasetSummary,
    /// The sensors, in column order.
    pub sensor_list: Vec<SensorMeta>,
    /// Objects per class, by label.
    pub class_counts: Vec<ClassCount>,
}

/// What an import did.
#[derive(Debug, Clone)]
pub enum ImportOutcome {
    /// A new dataset.
    Imported(DatasetSummary),
    /// The same content was already there under this name: nothing was changed.
    Unchanged(DatasetSummary),
    /// The name held other content, which `--replace` replaced.
    Replaced(DatasetSummary),
}

/// What the catalog transaction of an import decided.
enum Committed {
    /// The name was free.
    New,
    /// The name holds this very content: nothing was written.
    Unchanged,
    /// The name held other content; `old_file` is the file its row named.
    Replaced {
        /// The replaced row's file, relative to the workspace.
        old_file: String,
    },
}

/// An open workspace.
#[derive(Debug)]
pub struct Workspace {
    root: PathBuf,
    pool: SqlitePool,
    /// The catalog's quick check, run before the first write (`Workspace::ensure_writable`).
    pub(crate) write_check: std::sync::OnceLock<Result<(), String>>,
    /// Digests of run files this process has just written, taken as their bytes went out
    /// ([`Workspace::remember_written`]), so that recording the run does not read them again.
    pub(crate) written: std::sync::Mutex<std::collections::HashMap<PathBuf, crate::FileDigest>>,
}

/// Checks that `name` can name a dataset: it becomes part of a file name, so it may hold only
/// letters, digits, `_`, `-` and `.`, must start with a letter or digit, and is at most 128
/// characters — which also keeps it inside the workspace (no `/`, no `..`).
pub fn check_dataset_name(name: &str) -> Result<(), StoreError> {
    let bad = |reason| Err(StoreError::BadName { name: name.to_string(), reason });
    if name.is_empty() {
        return bad("is empty");
    }
    if name.len() > 128 {
        return bad("is longer than 128 characters");
    }
    if !name.chars().next().is_some_and(|c| c.is_ascii_alphanumeric()) {
        return bad("must start with a letter or a digit");
    }
    if !name.chars().all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.')) {
        return bad("may hold only letters, digits, '_', '-' and '.'");
    }
    Ok(())
}

impl Workspace {
    /// Opens the workspace at `root`, creating the folder and the catalog if missing.
    pub async fn open_or_create(root: &Path) -> Result<Self, StoreError> {
        std::fs::create_dir_all(root.join(DATASETS_DIR))
            .map_err(|source| StoreError::Io { path: root.to_path_buf(), source })?;
        Self::connect(root, true).await
    }

    /// Opens the workspace at `root` if it has a catalog; `None` if there is none yet (read-only
    /// commands then have nothing to show, and must not create one).
    pub async fn open_existing(root: &Path) -> Result<Option<Self>, StoreError> {
        if !root.join(CATALOG_FILE).is_file() {
            return Ok(None);
        }
        Ok(Some(Self::connect(root, false).await?))
    }

    /// Connects and migrates, retrying while another process holds the catalog's write lock
    /// (opening it in WAL mode, or migrating a new catalog, at the same moment): migrations
    /// run in transactions, so a loser of that race finds them applied on its next attempt.
    async fn connect(root: &Path, create: bool) -> Result<Self, StoreError> {
        let mut attempt = 0u32;
        loop {
            match Self::connect_once(root, create).await {
                Err(e) if attempt < 20 && e.is_contention() => {
                    attempt += 1;
                    let pause = 20 * u64::from(attempt) + u64::from(std::process::id() % 17);
                    tokio::time::sleep(Duration::from_millis(pause)).await;
                }
                Err(e) => return Err(e),
                Ok(ws) => {
                    // Whatever a killed process left is cleaned up by the next one to open. A
                    // catalog too damaged even to list its runs is said to be damaged, as the
                    // first write's check would say (nothing was written to it).
                    let recovered = match ws.recover().await {
                        Err(StoreError::Catalog { path, source }) if is_corrupt(&source) => {
                            let detail = source.to_string();
                            return Err(StoreError::CatalogDamaged { path, detail });
                        }
                        recovered => recovered?,
                    };
                    for id in &recovered.interrupted_runs {
                        tracing::info!(
                            "run {id} was interrupted (its process ended): marked failed"
                        );
                    }
                    return Ok(ws);
                }
            }
        }
    }

    async fn connect_once(root: &Path, create: bool) -> Result<Self, StoreError> {
        let path = root.join(CATALOG_FILE);
        let catalog_err = |source| StoreError::Catalog { path: path.clone(), source };
        let options = SqliteConnectOptions::from_str("sqlite:")
            .map_err(catalog_err)?
            .filename(&path)
            .create_if_missing(create)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .foreign_keys(true)
            .busy_timeout(Duration::from_secs(30));
        let pool = SqlitePoolOptions::new()
            .max_connections(1)
            .connect_with(options)
            .await
            .map_err(catalog_err)?;
        MIGRATOR
            .run(&pool)
            .await
            .map_err(|source| StoreError::Migrate { path: path.clone(), source })?;
        Ok(Workspace {
            root: root.to_path_buf(),
            pool,
            write_check: Default::default(),
            written: Default::default(),
        })
    }

    /// The workspace folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Closes the catalog cleanly (checkpointing the WAL, so the folder holds one file). It
    /// takes a shared handle so that a server can close the catalog while tasks that ended
    /// with the connection may still hold a clone; any later query of this workspace fails.
    pub async fn close(&self) {
        self.pool.close().await;
    }

    fn catalog_err(&self) -> impl Fn(sqlx::Error) -> StoreError + '_ {
        move |source| StoreError::Catalog { path: self.root.join(CATALOG_FILE), source }
    }

    /// The error mapper for catalog queries, for the crate's other modules.
    pub(crate) fn catalog_error(&self) -> impl Fn(sqlx::Error) -> StoreError + '_ {
        self.catalog_err()
    }

    /// The catalog's connection pool, for the crate's other modules.
    pub(crate) fn pool(&self) -> &SqlitePool {
        &self.pool
    }

    /// Where a run's files go: `runs/<id>/` under the workspace (created on demand).
    pub fn run_dir(&self, id: i64) -> Result<PathBuf, StoreError> {
        let dir = self.root.join("runs").join(id.to_string());
        std::fs::create_dir_all(&dir)
            .map_err(|source| StoreError::Io { path: dir.clone(), source })?;
        Ok(dir)
    }

    /// The folder where an import copies its input before reading it (see
    /// [`dfr_core::sources::open_once`]): the workspace's datasets folder, where every temporary
    /// file of an import lives, so that `dfr doctor` and the next process see a killed one's.
    pub fn spool_folder(root: &Path) -> PathBuf {
        root.join(DATASETS_DIR)
    }

    /// Imports every object of `source` as dataset `name`.
    ///
    /// The source has validated its input already, so what can fail here is the disk or the
    /// catalog; either way nothing becomes visible: the temporary file is removed and the
    /// transaction rolled back. Whether the name is free, holds the same content or is to be
    /// replaced is decided inside the catalog transaction that swaps the row, so two imports of
    /// one name at once cannot both replace the same old row (which left the first one's file
    /// named by nothing).
    pub async fn import(
        &self,
        source: &mut dyn PanelSource,
        name: &str,
        format: &str,
        replace: bool,
        progress: &mut dyn FnMut(u64),
    ) -> Result<ImportOutcome, StoreError> {
        check_dataset_name(name)?;
        self.ensure_writable().await?;
        let origin = source.origin();
        let sensors = source.sensors().to_vec();
        let datasets_dir = self.root.join(DATASETS_DIR);
        let err = self.catalog_err();
        // The catalog's one connection, held through the import: its staging table, which
        // lives as long as the connection, gets the object rows while the file is written
        // ([`CatalogStager`]), and the transaction below copies them into `objects`.
        let mut conn = self.pool.acquire().await.map_err(&err)?;
        for statement in [STAGING_TABLE, CLEAR_STAGING] {
            sqlx::query(statement).execute(&mut *conn).await.map_err(&err)?;
        }
        let (written, staged) = {
            let mut handle = conn.lock_handle().await.map_err(&err)?;
            let mut stager = CatalogStager::begin(&mut handle, self.root.join(CATALOG_FILE))?;
            let written = write_temp(&datasets_dir, source, progress, Some(&mut stager))?;
            (written, stager.finish()?)
        };
        dfr_core::fault::point("import:written");
        if written.objects == 0 {
            // The importers refuse an input without objects; this keeps it so for any source.
            return Err(StoreError::Source(dfr_core::SourceError::invalid(
                dfr_core::Location::file(&origin),
                "holds no objects: there is nothing to import",
            )));
        }

        let committed = self
            .commit_dataset(&mut conn, name, format, &origin, &sensors, written, staged, replace)
            .await;
        let _ = sqlx::query(CLEAR_STAGING).execute(&mut *conn).await;
        drop(conn);
        let replaced = match committed? {
            Committed::Unchanged => return Ok(ImportOutcome::Unchanged(self.require(name).await?)),
            Committed::New => None,
            Committed::Replaced { old_file } => Some(old_file),
        };
        if let Some(old_file) = &replaced {
            self.remove_unnamed_file(old_file).await;
        }
        let summary = self.require(name).await?;
        Ok(if replaced.is_some() {
            ImportOutcome::Replaced(summary)
        } else {
            ImportOutcome::Imported(summary)
        })
    }

    /// Removes the dataset file `file` (relative to the workspace) if no catalog row names it,
    /// deciding under the catalog's write lock: no import can commit a row naming it meanwhile
    /// (an import renames its file into place inside its own write transaction), so a file
    /// another import has just given the same name is never removed. A failure leaves an
    /// orphan, which `dfr doctor` reports.
    async fn remove_unnamed_file(&self, file: &str) {
        let attempt = async {
            let err = self.catalog_err();
            let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await.map_err(&err)?;
            let named: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM datasets WHERE file = ?")
                .bind(file)
                .fetch_one(&mut *tx)
                .await
                .map_err(&err)?;
            if named == 0 {
                let path = self.root.join(file);
                match std::fs::remove_file(&path) {
                    Ok(()) => {}
                    Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                    Err(source) => return Err(StoreError::Io { path, source }),
                }
            }
            tx.rollback().await.map_err(&err)
        };
        if let Err(e) = attempt.await {
            tracing::warn!("could not remove the replaced dataset file {file}: {e}");
        }
    }

    /// Puts the written dataset in the catalog on `conn`, whose staging table holds its `staged`
    /// object rows.
    #[allow(clippy::too_many_arguments)]
    async fn commit_dataset(
        &self,
        conn: &mut SqliteConnection,
        name: &str,
        format: &str,
        origin: &str,
        sensors: &[SensorMeta],
        mut written: WrittenDataset,
        staged: usize,
        replace: bool,
    ) -> Result<Committed, StoreError> {
        let file = &format!("{DATASETS_DIR}/{name}-{}.parquet", &written.content_hash[..16]);
        // The file reaches the disk while the catalog's rows are inserted, and before it is
        // renamed into place.
        let syncing = written.sync();
        let err = self.catalog_err();
        let mut tx = conn.begin_with("BEGIN IMMEDIATE").await.map_err(&err)?;
        let existing: Option<(String, String, String)> =
            sqlx::query_as("SELECT content_hash, file, origin FROM datasets WHERE name = ?")
                .bind(name)
                .fetch_optional(&mut *tx)
                .await
                .map_err(&err)?;
        let outcome = match existing {
            None => Committed::New,
            // Dropping the transaction rolls it back, and `written` removes its file.
            Some((hash, _, _)) if hash == written.content_hash => return Ok(Committed::Unchanged),
            Some((_, _, origin)) if !replace => {
                return Err(StoreError::NameTaken { name: name.to_string(), origin });
            }
            Some((_, old_file, _)) => Committed::Replaced { old_file },
        };
        sqlx::query("DELETE FROM datasets WHERE name = ?")
            .bind(name)
            .execute(&mut *tx)
            .await
            .map_err(&err)?;
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO datasets (name, content_hash, file, file_sha256, file_bytes, origin, \
             format, objects, sensors, classes, readings, min_length, max_length) \
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?) RETURNING id",
        )
        .bind(name)
        .bind(&written.content_hash)
        .bind(file)
        .bind(&written.file_sha256)
        .bind(written.file_bytes as i64)
        .bind(origin)
        .bind(format)
        .bind(written.objects as i64)
        .bind(sensors.len() as i64)
        .bind(written.classes.len() as i64)
        .bind(written.readings as i64)
        .bind(written.min_length as i64)
        .bind(written.max_length as i64)
        .fetch_one(&mut *tx)
        .await
        .map_err(&err)?;
        for (position, sensor) in sensors.iter().enumerate() {
            let states = sensor.kind.states().map(|s| serde_json::json!(s).to_string());
            sqlx::query(
                "INSERT INTO sensors (dataset_id, position, name, kind, states) \
                 VALUES (?, ?, ?, ?, ?)",
            )
            .bind(id)
            .bind(position as i64)
            .bind(&sensor.name)
            .bind(sensor.kind.name())
            .bind(states)
            .execute(&mut *tx)
            .await
            .map_err(&err)?;
        }
        // The object rows, staged while the file was written, copied in key order (the table
        // is keyed by (dataset_id, position): each row is appended to its b-tree). All of them,
        // or the import fails: a dataset whose catalog lacks objects would be a wrong answer.
        let copied = sqlx::query(
            "INSERT INTO objects (dataset_id, position, object_id, label, split, length) \
             SELECT ?, position, object_id, label, split, length FROM temp.dfr_import_objects \
             ORDER BY position",
        )
        .bind(id)
        .execute(&mut *tx)
        .await
        .map_err(&err)?
        .rows_affected();
        let objects = written.objects;
        if staged != objects || copied != objects as u64 {
            return Err(StoreError::Io {
                path: self.root.join(CATALOG_FILE),
                source: std::io::Error::other(format!(
                    "the catalog staged {staged} and copied {copied} object rows of the {objects} \
                     written"
                )),
            });
        }
        syncing.wait()?;
        let final_path = self.root.join(file);
        written
            .temp
            .persist(&final_path)
            .map_err(|e| StoreError::Io { path: final_path.clone(), source: e.error })?;
        dfr_core::fault::point("import:renamed");
        if let Err(e) = tx.commit().await {
            let _ = std::fs::remove_file(&final_path);
            return Err(err(e));
        }
        sync_dir(&self.root.join(DATASETS_DIR))?;
        Ok(outcome)
    }

    /// Every dataset, by name.
    pub async fn datasets(&self) -> Result<Vec<DatasetSummary>, StoreError> {
        let rows = sqlx::query(&format!("{SUMMARY_SELECT} ORDER BY name"))
            .fetch_all(&self.pool)
            .await
            .map_err(self.catalog_err())?;
        rows.iter().map(|r| summary_from_row(r).map_err(self.catalog_err())).collect()
    }

    /// The dataset named `name`, if there is one.
    pub async fn summary(&self, name: &str) -> Result<Option<DatasetSummary>, StoreError> {
        let row = sqlx::query(&format!("{SUMMARY_SELECT} WHERE name = ?"))
            .bind(name)
            .fetch_optional(&self.pool)
            .await
            .map_err(self.catalog_err())?;
        row.as_ref().map(summary_from_row).transpose().map_err(self.catalog_err())
    }

    /// The dataset named `name`, or an error listing the names there are.
    pub async fn require(&self, name: &str) -> Result<DatasetSummary, StoreError> {
        match self.summary(name).await? {
            Some(s) => Ok(s),
            None => Err(self.unknown(name).await),
        }
    }

    async fn unknown(&self, name: &str) -> StoreError {
        let known = match self.datasets().await {
            Ok(list) if !list.is_empty() => {
                list.iter().map(|d| d.name.as_str()).collect::<Vec<_>>().join(", ")
            }
            _ => "none".to_string(),
        };
        StoreError::UnknownDataset { name: name.to_string(), workspace: self.root.clone(), known }
    }

    /// The sensors of a dataset, in column order.
    pub async fn sensors(&self, name: &str) -> Result<Vec<SensorMeta>, StoreError> {
        let rows = sqlx::query(
            "SELECT s.name, s.kind, s.states FROM sensors s JOIN datasets d ON d.id = s.dataset_id \
             WHERE d.name = ? ORDER BY s.position",
        )
        .bind(name)
        .fetch_all(&self.pool)
        .await
        .map_err(self.catalog_err())?;
        rows.iter()
            .map(|r| {
                let name: String = r.try_get("name")?;
                let kind: String = r.try_get("kind")?;
                let states: Option<String> = r.try_get("states")?;
                let kind = match kind.as_str() {
                    "discrete" => SensorKind::Discrete {
                        states: states
                            .as_deref()
                            .and_then(|s| serde_json::from_str(s).ok())
                            .unwrap_or_default(),
                    },
                    _ => SensorKind::Continuous,
                };
                Ok(SensorMeta { name, kind })
            })
            .collect::<Result<_, sqlx::Error>>()
            .map_err(self.catalog_err())
    }

    /// The objects of a dataset as (object id, label), in file order.
    pub async fn objects(&self, name: &str) -> Result<Vec<(String, String)>, StoreError> {
        let rows = sqlx::query(
            "SELECT o.object_id, o.label FROM objects o JOIN datasets d ON d.id = o.dataset_id \
             WHERE d.name = ? ORDER BY o.position",
        )
        .bind(name)
        .fetch_all(&self.pool)
        .await
        .map_err(self.catalog_err())?;
        rows.iter()
            .map(|r| Ok((r.try_get("object_id")?, r.try_get("label")?)))
            .collect::<Result<_, sqlx::Error>>()
            .map_err(self.catalog_err())
    }

    /// Sensors and objects per class of a dataset.
    pub async fn detail(&self, name: &str) -> Result<DatasetDetail, StoreError> {
        let summary = self.require(name).await?;
        let sensor_list = self.sensors(name).await?;
        let rows = sqlx::query(
            "SELECT o.label, COUNT(*) AS n, SUM(o.split = 'train') AS train, \
             SUM(o.split = 'test') AS test FROM objects o JOIN datasets d ON d.id = o.dataset_id \
             WHERE d.name = ? GROUP BY o.label ORDER BY o.label",
        )
        .bind(name)
        .fetch_all(&self.pool)
        .await
        .map_err(self.catalog_err())?;
        let class_counts = rows
            .iter()
            .map(|r| {
                Ok(ClassCount {
                    label: r.try_get("label")?,
                    objects: r.try_get("n")?,
                    train: r.try_get::<Option<i64>, _>("train")?.unwrap_or(0),
                    test: r.try_get::<Option<i64>, _>("test")?.unwrap_or(0),
                })
            })
            .collect::<Result<_, sqlx::Error>>()
            .map_err(self.catalog_err())?;
        Ok(DatasetDetail { summary, sensor_list, class_counts })
    }

    /// Objects per class of a dataset, by label.
    pub async fn class_counts(&self, name: &str) -> Result<BTreeMap<String, i64>, StoreError> {
        Ok(self
            .detail(name)
            .await?
            .class_counts
            .into_iter()
            .map(|c| (c.label, c.objects))
            .collect())
    }

    /// The dataset's Parquet file (absolute), once its size is the one the catalog recorded: the
    /// cheap check of every read (its pages' checksums are checked as they are read, its
    /// SHA-256 by `dfr doctor`).
    pub async fn dataset_file(&self, name: &str) -> Result<PathBuf, StoreError> {
        let file = self.root.join(self.require(name).await?.file);
        self.check_dataset_size(name, &file).await?;
        Ok(file)
    }

    /// The dataset's panel as Arrow record batches, straight from its Parquet file.
    pub async fn panel_batches(
        &self,
        name: &str,
    ) -> Result<Box<dyn arrow::array::RecordBatchReader + Send>, StoreError> {
        open_panel_file(&self.dataset_file(name).await?)
    }

    /// The dataset's panel, streamed object by object from its Parquet file.
    pub async fn open_dataset(&self, name: &str) -> Result<ParquetSource, StoreError> {
        let summary = self.require(name).await?;
        Ok(ParquetSource::open_trusted(&self.root.join(&summary.file))?)
    }
}

/// Streams a stored Parquet file (a dataset, a run's table) as Arrow record batches, checking
/// each page's checksum as it is read (see [`crate::page_checksums`]), its columns decoded on
/// two threads a few batches ahead (see [`crate::panel_reader`]).
pub fn open_panel_file(
    path: &Path,
) -> Result<Box<dyn arrow::array::RecordBatchReader + Send>, StoreError> {
    let parquet_err = |source| StoreError::Parquet { path: path.to_path_buf(), source };
    let (file, metadata) = crate::page_checksums::open_checked(path, Default::default())?;
    // Its columns decoded on two threads where there are two cores (the same batches).
    let file = match crate::panel_reader::read_in_two(file, &metadata, 8192) {
        Ok(Ok(two)) => return Ok(Box::new(two)),
        Ok(Err(file)) => file,
        Err(e) => return Err(parquet_err(e)),
    };
    let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::new_with_metadata(
        file, metadata,
    )
    .with_batch_size(8192)
    .build()
    .map_err(parquet_err)?;
    Ok(Box::new(reader))
}

/// Whether SQLite found the catalog's file damaged (`SQLITE_CORRUPT`, `SQLITE_NOTADB`, or one
/// of their extended codes).
fn is_corrupt(error: &sqlx::Error) -> bool {
    let sqlx::Error::Database(e) = error else { return false };
    e.code()
        .and_then(|code| code.parse::<i64>().ok())
        .is_some_and(|code| matches!(code & 0xff, 11 | 26))
}

const SUMMARY_SELECT: &str = "SELECT name, objects, sensors, classes, min_length, max_length, \
     readings, content_hash, origin, format, file, imported_at FROM datasets";

fn summary_from_row(r: &sqlx::sqlite::SqliteRow) -> Result<DatasetSummary, sqlx::Error> {
    Ok(DatasetSummary {
        name: r.try_get("name")?,
        objects: r.try_get("objects")?,
        sensors: r.try_get("sensors")?,
        classes: r.try_get("classes")?,
        min_length: r.try_get("min_length")?,
        max_length: r.try_get("max_length")?,
        readings: r.try_get("readings")?,
        content_hash: r.try_get("content_hash")?,
        origin: r.try_get("origin")?,
        format: r.try_get("format")?,
        file: r.try_get("file")?,
        imported_at: r.try_get("imported_at")?,
    })
}

#[cfg(test)]
mod tests {
    use dfr_core::sources::ImportOptions;
    use dfr_core::sources::csv::CsvSource;

    use super::*;

    fn csv(dir: &Path, name: &str, text: &str) -> PathBuf {
        let path = dir.join(name);
        std::fs::write(&path, text).expect("write fixture");
        path
    }

    #[tokio::test]
    async fn import_is_recorded_and_reimport_is_a_no_op_unless_content_changes() {
        let dir = tempfile::tempdir().expect("tempdir");
        let root = dir.path().join("ws");
        let a = csv(
            dir.path(),
            "a.csv",
            "object_id,label,t,v,g\n1,x,0,1,on\n1,x,1,2,off\n2,y,0,3,on\n",
        );
        let b = csv(dir.path(), "b.csv", "object_id,label,t,v,g\n1,x,0,1,on\n1,x,1,9,off\n");
        let ws = Workspace::open_or_create(&root).await.expect("workspace");
        let mut src = CsvSource::open(&a, &ImportOptions::default()).expect("valid");
        let outcome =
            ws.import(&mut src, "demo", "csv", false, &mut |_| {}).await.expect("imports");
        let ImportOutcome::Imported(summary) = outcome else { panic!("expected a new dataset") };
        assert_eq!((summary.objects, summary.sensors, summary.classes), (2, 2, 2));
        assert_eq!((summary.min_length, summary.max_length, summary.readings), (1, 2, 3));
        assert!(root.join(&summary.file).is_file());
        let detail = ws.detail("demo").await.expect("detail");
        assert_eq!(detail.sensor_list[1], SensorMeta::discrete("g", ["off", "on"]));

        let mut src = CsvSource::open(&a, &ImportOptions::default()).expect("valid");
        let outcome = ws.import(&mut src, "demo", "csv", false, &mut |_| {}).await.expect("no-op");
        assert!(matches!(outcome, ImportOutcome::Unchanged(_)));

        let mut src = CsvSource::open(&b, &ImportOptions::default()).expect("valid");
        let e = ws.import(&mut src, "demo", "csv", false, &mut |_| {}).await.expect_err("taken");
        assert!(e.to_string().contains("--replace"), "{e}");
        let mut src = CsvSource::open(&b, &ImportOptions::default()).expect("valid");
        let outcome =
            ws.import(&mut src, "demo", "csv", true, &mut |_| {}).await.expect("replaces");
        let ImportOutcome::Replaced(new) = outcome else { panic!("expected a replacement") };
        assert_eq!(new.objects, 1);
        assert!(!root.join(&summary.file).exists(), "the replaced file is removed");
        let files: Vec<_> = std::fs::read_dir(root.join(DATASETS_DIR)).expect("dir").collect();
        assert_eq!(files.len(), 1, "no temporary file is left behind");

        let mut stream = ws.open_dataset("demo").await.expect("opens");
        let object = stream.next_object().expect("reads").expect("object");
        assert_eq!(object.t, vec![0.0, 1.0]);
        ws.close().await;
    }

    /// More objects than one insert statement holds (500): every row at its position, in
    /// file order, with its label, split and length.
    #[tokio::test]
    async fn every_object_row_is_inserted_across_statements() {
        let dir = tempfile::tempdir().expect("tempdir");
        let mut text = String::from("object_id,label,split,t,v\n");
        for i in 0..1201 {
            let split = ["train", "test", ""][i % 3];
            for t in 0..=(i % 2) {
                text.push_str(&format!("id{i},c{},{split},{t},{i}\n", i % 7));
            }
        }
        let path = csv(dir.path(), "many.csv", &text);
        let ws = Workspace::open_or_create(&dir.path().join("ws")).await.expect("workspace");
        let mut src = CsvSource::open(&path, &ImportOptions::default()).expect("valid");
        ws.import(&mut src, "many", "csv", false, &mut |_| {}).await.expect("imports");
        let rows: Vec<(i64, String, String, Option<String>, i64)> = sqlx::query_as(
            "SELECT position, object_id, label, split, length FROM objects ORDER BY position",
        )
        .fetch_all(&ws.pool)
        .await
        .expect("rows");
        assert_eq!(rows.len(), 1201);
        for (i, (position, id, label, split, length)) in rows.into_iter().enumerate() {
            assert_eq!((position, id.as_str()), (i as i64, format!("id{i}").as_str()));
            assert_eq!(label, format!("c{}", i % 7));
            assert_eq!(split.as_deref(), [Some("train"), Some("test"), None][i % 3]);
            assert_eq!(length, 1 + (i % 2) as i64);
        }
        ws.close().await;
    }

    /// The embedded migrations are the folder's, as `sqlx::migrate!` (and `sqlx migrate`)
    /// read it: a script added to `migrations/` but not to [`MIGRATIONS`], or edited, fails
    /// here rather than on a user's catalog ("previously applied but has been modified").
    #[tokio::test]
    async fn the_embedded_migrations_are_the_folder_s() {
        let folder = Path::new(env!("CARGO_MANIFEST_DIR")).join("migrations");
        let read = Migrator::new(folder).await.expect("the migrations folder reads");
        let key = |m: &Migration| {
            (m.version, m.description.to_string(), m.checksum.to_vec(), m.no_tx, m.sql.to_string())
        };
        let from_folder: Vec<_> = read.iter().map(key).collect();
        let embedded: Vec<_> = MIGRATOR.iter().map(key).collect();
        assert!(!embedded.is_empty());
        assert_eq!(embedded, from_folder);
        assert!(MIGRATOR.iter().all(|m| m.migration_type == MigrationType::Simple));
    }

    /// A catalog made before migration 6 (the `objects` table with its rowid and three
    /// indexes) is migrated when opened: the same rows, now in a WITHOUT ROWID table keyed by
    /// (dataset_id, position) with no other index, read back alike and still cascading.
    #[tokio::test]
    async fn a_catalog_from_before_migration_6_keeps_its_objects() {
        let dir = tempfile::tempdir().expect("tempdir");
        let root = dir.path().join("ws");
        std::fs::create_dir_all(root.join(DATASETS_DIR)).expect("folders");
        let old = MIGRATIONS.iter().copied().filter(|m| m.0 <= 5).collect::<Vec<_>>();
        let options = SqliteConnectOptions::from_str("sqlite:")
            .expect("options")
            .filename(root.join(CATALOG_FILE))
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .foreign_keys(true);
        let pool = SqlitePool::connect_with(options).await.expect("an old catalog");
        migrator(&old).run(&pool).await.expect("migrations 1-5");
        let before: String =
            sqlx::query_scalar("SELECT sql FROM sqlite_master WHERE name = 'objects'")
                .fetch_one(&pool)
                .await
                .expect("the old table");
        assert!(!before.contains("WITHOUT ROWID"), "{before}");
        for (id, name) in [(1, "a"), (2, "b")] {
            sqlx::query(
                "INSERT INTO datasets (id, name, content_hash, file, file_sha256, file_bytes, \
                 origin, format, objects, sensors, classes, readings, min_length, max_length) \
                 VALUES (?, ?, 'h', ?, 's', 1, 'o', 'csv', 3, 1, 2, 6, 1, 3)",
            )
            .bind(id)
            .bind(name)
            .bind(format!("datasets/{name}.parquet"))
            .execute(&pool)
            .await
            .expect("a dataset row");
            // Inserted out of key order, as nothing in version 1 required.
            for (position, object, label, split) in
                [(2, "z", "y", None), (0, "x", "y", Some("train")), (1, "w", "q", Some("test"))]
            {
                sqlx::query("INSERT INTO objects VALUES (?, ?, ?, ?, ?, ?)")
                    .bind(id)
                    .bind(position)
                    .bind(format!("{name}{object}"))
                    .bind(label)
                    .bind(split)
                    .bind(position + 1)
                    .execute(&pool)
                    .await
                    .expect("an object row");
            }
        }
        let dump = "SELECT dataset_id, position, object_id, label, split, length FROM objects \
                    ORDER BY dataset_id, position";
        let rows = |pool: SqlitePool| async move {
            sqlx::query_as::<_, (i64, i64, String, String, Option<String>, i64)>(dump)
                .fetch_all(&pool)
                .await
                .expect("the objects")
        };
        let old_rows = rows(pool.clone()).await;
        pool.close().await;

        let ws = Workspace::open_existing(&root).await.expect("migrates").expect("a catalog");
        assert_eq!(rows(ws.pool.clone()).await, old_rows);
        let table: String =
            sqlx::query_scalar("SELECT sql FROM sqlite_master WHERE name = 'objects'")
                .fetch_one(&ws.pool)
                .await
                .expect("the new table");
        assert!(table.contains("WITHOUT ROWID"), "{table}");
        let indexes: Vec<String> = sqlx::query_scalar(
            "SELECT name FROM sqlite_master WHERE type = 'index' AND tbl_name = 'objects'",
        )
        .fetch_all(&ws.pool)
        .await
        .expect("the indexes");
        // A WITHOUT ROWID table is its primary key's b-tree: no index is listed beside it.
        assert!(indexes.is_empty(), "{indexes:?}");
        let ids: Vec<_> =
            ws.objects("b").await.expect("objects").into_iter().map(|o| o.0).collect();
        assert_eq!(ids, ["bx", "bw", "bz"], "in file order");
        let counts = ws.detail("a").await.expect("detail").class_counts;
        let counts: Vec<_> =
            counts.iter().map(|c| (c.label.as_str(), c.objects, c.train, c.test)).collect();
        assert_eq!(counts, [("q", 1, 0, 1), ("y", 2, 1, 0)]);
        let check: String = sqlx::query_scalar("PRAGMA integrity_check")
            .fetch_one(&ws.pool)
            .await
            .expect("integrity_check");
        assert_eq!(check, "ok");
        sqlx::query("DELETE FROM datasets WHERE name = 'a'")
            .execute(&ws.pool)
            .await
            .expect("delete");
        let left: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM objects")
            .fetch_one(&ws.pool)
            .await
            .expect("count");
        assert_eq!(left, 3, "the deleted dataset's objects go with it");
        ws.close().await;
    }

    #[test]
    fn names_cannot_escape_the_workspace() {
        for bad in ["", "../x", "/abs", "a/b", ".hidden", "a b", "x\\y"] {
            assert!(check_dataset_name(bad).is_err(), "{bad:?} must be refused");
        }
        for good in ["mira", "BasicMotions", "run-1.v2", "a_b"] {
            assert!(check_dataset_name(good).is_ok(), "{good:?} must be accepted");
        }
    }
}
