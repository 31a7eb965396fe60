//! Errors from the workspace and its catalog.

use std::path::PathBuf;

use dfr_core::SourceError;

/// Why a workspace operation failed.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// A file or folder of the workspace could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The catalog could not be opened or queried.
    #[error("catalog {}: {source}", path.display())]
    Catalog {
        /// The catalog file.
        path: PathBuf,
        /// The database error.
        #[source]
        source: sqlx::Error,
    },
    /// The catalog's schema could not be brought up to date.
    #[error("catalog {}: cannot apply schema migrations: {source}", path.display())]
    Migrate {
        /// The catalog file.
        path: PathBuf,
        /// The migration error.
        #[source]
        source: sqlx::migrate::MigrateError,
    },
    /// A Parquet file could not be written or read.
    #[error("{}", parquet_message(path, source))]
    Parquet {
        /// The file.
        path: PathBuf,
        /// The writer's or reader's error.
        #[source]
        source: parquet::errors::ParquetError,
    },
    /// A file of the workspace is not what the catalog or its own checksums say it is: changed
    /// on disk since dfr wrote it. Nothing is computed from it.
    #[error("{}", crate::page_checksums::damaged_message(path, detail))]
    Damaged {
        /// The file.
        path: PathBuf,
        /// What differs.
        detail: String,
    },
    /// The catalog fails SQLite's quick check, so nothing is written to it.
    #[error(
        "catalog {} is damaged ({detail}); nothing was written to it: run `dfr doctor` to see \
         what is wrong",
        path.display()
    )]
    CatalogDamaged {
        /// The catalog file.
        path: PathBuf,
        /// What SQLite reported.
        detail: String,
    },
    /// The input data is wrong (file, line or object named inside).
    #[error(transparent)]
    Source(#[from] SourceError),
    /// A dataset name that cannot be used.
    #[error("dataset name '{name}' {reason}")]
    BadName {
        /// The name given.
        name: String,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// The name holds another dataset, and the user did not ask to replace it.
    #[error(
        "a dataset named '{name}' already exists with other content (from {origin}); pass \
         --replace to replace it, or choose another --name"
    )]
    NameTaken {
        /// The name.
        name: String,
        /// Where the existing dataset came from.
        origin: String,
    },
    /// A run that is not there, or has not produced what is asked of it.
    #[error("{message}")]
    Run {
        /// The run's id.
        id: i64,
        /// What is wrong, naming the run.
        message: String,
    },
    /// A trends query asks for a class, sensor, pair or time point the run does not have.
    #[error("run {run}: {problem}")]
    Query {
        /// The run's id.
        run: i64,
        /// What the run lacks, and what it has instead.
        problem: TrendQueryError,
    },
    /// `dfr sql` was given a statement that would do more than read; nothing ran.
    #[error("dfr sql is read-only: {reason}; nothing was run")]
    SqlRefused {
        /// What the statement would have done.
        reason: String,
    },
    /// No dataset has this name.
    #[error("no dataset named '{name}' in workspace {} (datasets: {known})", workspace.display())]
    UnknownDataset {
        /// The name asked for.
        name: String,
        /// The workspace.
        workspace: PathBuf,
        /// The names there are, comma-separated (or `none`).
        known: String,
    },
}

impl StoreError {
    /// Whether this is another process holding the catalog (busy, locked, or a migration
    /// applied at the same moment), which a retry can get past.
    pub fn is_contention(&self) -> bool {
        let text = match self {
            StoreError::Catalog { source, .. } => source.to_string(),
            StoreError::Migrate { source, .. } => source.to_string(),
            _ => return false,
        };
        [
            "database is locked",
            "busy",
            "UNIQUE constraint failed: _sqlx_migrations",
            "duplicate column",
            "already exists",
        ]
        .iter()
        .any(|m| text.contains(m))
    }
}

/// A path given to write an output to (`--out`, `--model`, `--report`) that is refused before
/// any work, naming the path and why.
#[derive(Debug, thiserror::Error)]
#[error("refusing to write {}: {problem}", path.display())]
pub struct OutputPathError {
    /// The path as the user gave it.
    pub path: PathBuf,
    /// Why it cannot be written.
    pub problem: OutputProblem,
}

/// Why an output path is refused (see `check_output_file` and `check_output_folder`).
#[derive(Debug, thiserror::Error)]
pub enum OutputProblem {
    /// The path lies inside the workspace folder (its catalog, datasets, runs or plugins).
    #[error(
        "it {}is inside the workspace {} (use a path outside it)",
        resolved.as_ref().map(|r| format!("leads to {}, which ", r.display())).unwrap_or_default(),
        workspace.display()
    )]
    InsideWorkspace {
        /// The workspace folder, as given.
        workspace: PathBuf,
        /// Where the path really leads, when links make that differ from how it reads.
        resolved: Option<PathBuf>,
    },
    /// An output folder that holds the workspace (and would be replaced or filled around it).
    #[error("the workspace {} is inside it (use a folder outside the workspace)", workspace.display())]
    HoldsWorkspace {
        /// The workspace folder, as given.
        workspace: PathBuf,
    },
    /// The file exists and `--force` was not given.
    #[error("it exists (pass --force to replace it)")]
    Exists,
    /// A file was asked for, and the path is a folder.
    #[error("it is a folder (give a file name)")]
    IsAFolder,
    /// A folder was asked for, and the path is a file.
    #[error("it is a file, not a folder")]
    NotAFolder,
    /// The path is a device, a pipe or a socket, which an atomic replace would destroy.
    #[error("it is not a regular file (a device, pipe or socket is never replaced)")]
    NotARegularFile,
    /// The path ends in `..` or `/` and names no file.
    #[error("it does not name a file")]
    NoFileName,
    /// The extension does not name the format the command writes.
    #[error("the file must end in {expected}")]
    WrongExtension {
        /// The extensions the format takes, e.g. `.csv or .parquet`.
        expected: &'static str,
    },
    /// The folder the file would go in does not exist.
    #[error("its folder {} does not exist", folder.display())]
    MissingFolder {
        /// The folder, as given.
        folder: PathBuf,
    },
    /// What would be the file's folder is a file.
    #[error("{} is not a folder", folder.display())]
    ParentNotAFolder {
        /// The path given as the folder.
        folder: PathBuf,
    },
    /// No file can be created in the folder.
    #[error("its folder {} is not writable ({source})", folder.display())]
    FolderNotWritable {
        /// The folder, as given.
        folder: PathBuf,
        /// Why a file could not be created there.
        source: std::io::Error,
    },
    /// The path could not be resolved (a loop of links, or no current folder).
    #[error("cannot resolve it: {source}")]
    Unresolvable {
        /// The error.
        source: std::io::Error,
    },
}

/// What a trends query asks of a run that the run does not have. Each names what was asked and
/// lists what the run has (long lists abbreviated), so the user can ask again.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrendQueryError {
    /// No class of this name.
    #[error("no class '{class}' (classes: {})", abbreviate(classes, 20))]
    UnknownClass {
        /// The class asked for.
        class: String,
        /// The run's classes, sorted.
        classes: Vec<String>,
    },
    /// No pair of the run has this sensor.
    #[error("no sensor '{sensor}' in its pairs (sensors: {})", abbreviate(sensors, 20))]
    UnknownSensor {
        /// The sensor asked for.
        sensor: String,
        /// The sensors of the run's pairs, sorted.
        sensors: Vec<String>,
    },
    /// Both sensors are there, but not as a pair of the run (or they are the same sensor).
    #[error("no pair {a},{b} (pairs: {})", abbreviate(pairs, 10))]
    UnknownPair {
        /// First sensor asked for.
        a: String,
        /// Second sensor asked for.
        b: String,
        /// The run's pairs as `A,B`, sorted.
        pairs: Vec<String>,
    },
    /// A time point outside the run's trends.
    #[error("{}", peak_range(*t, *last))]
    PeakOutOfRange {
        /// The t asked for.
        t: i64,
        /// The run's last t (T − 1 for T time points; 0 for a run without values).
        last: i64,
    },
}

/// A Parquet error of `path` as text naming the file once (a damaged page's message names it
/// already).
fn parquet_message(path: &std::path::Path, e: &parquet::errors::ParquetError) -> String {
    let text = e.to_string();
    let shown = path.display().to_string();
    match text.find(&shown) {
        Some(at) => text[at..].to_string(),
        None => format!("{shown}: {text}"),
    }
}

/// `names` joined by `, `, cut after `limit` with how many there are in all.
fn abbreviate(names: &[String], limit: usize) -> String {
    match names.len() {
        0 => "none".to_string(),
        n if n <= limit => names.join(", "),
        n => format!("{}, … ({n} in all)", names[..limit].join(", ")),
    }
}

fn peak_range(t: i64, last: i64) -> String {
    if last < 1 {
        format!("no peak at t = {t}: the run has no trend values")
    } else {
        format!(
            "no peak at t = {t}: its trends have t = 1…{last} (dFr between {} time points)",
            last + 1
        )
    }
}
