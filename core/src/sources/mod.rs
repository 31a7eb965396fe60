//! Panel sources: the importers (long CSV, Parquet, UEA/UCR `.ts`, Weka ARFF) and, through the
//! same trait, the MIRA simulator.
//!
//! A source validates its whole input when it is opened, before the first object is handed
//! out, so that an import which would fail fails before anything is written. It then streams the
//! objects one at a time: memory holds one object, never the dataset.

use std::path::Path;

use crate::error::{Location, SourceError};
use crate::panel::{RecordedObject, SensorMeta};

pub mod arff;
pub mod conform;
pub mod csv;
mod long;
pub mod parquet;
pub mod spool;
pub mod ts;

/// A panel read object by object.
pub trait PanelSource: Send {
    /// The sensors, in column order; every object has one series per sensor.
    fn sensors(&self) -> &[SensorMeta];

    /// How many objects the source will yield, when known (for progress bars).
    fn object_count(&self) -> Option<usize>;

    /// The next object, or `None` after the last.
    fn next_object(&mut self) -> Result<Option<RecordedObject>, SourceError>;

    /// A short description of where the data comes from, for the catalog.
    fn origin(&self) -> String;

    /// The next whole objects as the rows of one panel batch (the layout of
    /// [`crate::panel::panel_schema`] for [`PanelSource::sensors`]), for a source that holds its
    /// input as columns already: `None` when it does not (then [`PanelSource::next_object`]
    /// serves), else `Some(Ok(None))` after the last object.
    ///
    /// The batch is cut exactly where [`crate::panel::PanelBatchBuilder`] fed object by object
    /// would be: at the first object boundary at or past `min_rows` rows (the rest at the end),
    /// so that the file written from it is the same, byte for byte. A source answers the same
    /// way every time: `None` from the first call on, or never.
    fn next_rows(&mut self, min_rows: usize) -> Option<Result<Option<PanelRows>, SourceError>> {
        let _ = min_rows;
        None
    }
}

/// Whole objects as the rows of one panel batch ([`PanelSource::next_rows`]).
#[derive(Debug, Clone)]
pub struct PanelRows {
    /// The rows, in the panel layout: each object's readings together, in time order.
    pub batch: arrow::array::RecordBatch,
    /// The objects, in row order: together their `rows` are the batch's.
    pub objects: Vec<ObjectSpan>,
}

/// One object of a [`PanelRows`] batch: what the catalog records of it, and its rows.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ObjectSpan {
    /// The object's id.
    pub id: String,
    /// Its class label.
    pub label: String,
    /// Its split, when given.
    pub split: Option<crate::panel::Split>,
    /// How many rows (readings) of the batch are its, from where the previous object's end.
    pub rows: usize,
}

/// The file formats `dfr import` reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// Long CSV: one row per reading, `object_id,label,t,<sensors…>`.
    Csv,
    /// Parquet in the same long layout.
    Parquet,
    /// The UEA/UCR time-series classification `.ts` format.
    Ts,
    /// Weka ARFF, flat (univariate) or relational (UEA multivariate).
    Arff,
}

impl Format {
    /// The format a file's extension names, if any.
    pub fn from_path(path: &Path) -> Option<Format> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "csv" | "txt" => Some(Format::Csv),
            "parquet" | "pq" => Some(Format::Parquet),
            "ts" => Some(Format::Ts),
            "arff" => Some(Format::Arff),
            _ => None,
        }
    }

    /// The format's name as the CLI spells it.
    pub fn name(self) -> &'static str {
        match self {
            Format::Csv => "csv",
            Format::Parquet => "parquet",
            Format::Ts => "ts",
            Format::Arff => "arff",
        }
    }
}

/// A sensor the user declares discrete, optionally with its states in order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DiscreteDeclaration {
    /// The sensor's column name.
    pub name: String,
    /// Its states in order; `None` means: the states found in the data, sorted.
    pub states: Option<Vec<String>>,
}

impl DiscreteDeclaration {
    /// Parses `NAME` or `NAME:s1,s2,…`.
    pub fn parse(text: &str) -> Result<Self, String> {
        let (name, states) = match text.split_once(':') {
            Some((name, states)) => {
                let states: Vec<String> = states.split(',').map(|s| s.trim().to_string()).collect();
                if states.iter().any(String::is_empty) {
                    return Err(format!("'{text}': a declared state is empty"));
                }
                let mut sorted = states.clone();
                sorted.sort();
                sorted.dedup();
                if sorted.len() != states.len() {
                    return Err(format!("'{text}': a state is declared twice"));
                }
                (name, Some(states))
            }
            None => (text, None),
        };
        let name = name.trim();
        if name.is_empty() {
            return Err(format!("'{text}': the sensor name is empty"));
        }
        Ok(DiscreteDeclaration { name: name.to_string(), states })
    }
}

/// How to read a file: which columns hold what, and which sensors are discrete.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ImportOptions {
    /// The column holding object ids (long layouts).
    pub id_column: String,
    /// The column holding class labels.
    pub label_column: String,
    /// Whether objects may come without a label: `false` for a dataset (`dfr import`: dfr
    /// classifies, so every object needs its class), `true` for new recordings to classify
    /// (`dfr predict`), where an absent label column or an empty label means "unknown" and the
    /// object's label is the empty string: in the long layouts (CSV, Parquet) the label column
    /// may be absent or a label empty, a `.ts` file may say `@classLabel false`, an ARFF row's
    /// class may be `?`.
    pub label_optional: bool,
    /// The column holding reading times (long layouts).
    pub time_column: String,
    /// The column holding `train`/`test`, read when present.
    pub split_column: String,
    /// Sensors declared discrete.
    pub discrete: Vec<DiscreteDeclaration>,
}

impl Default for ImportOptions {
    fn default() -> Self {
        ImportOptions {
            id_column: crate::panel::OBJECT_ID.to_string(),
            label_column: crate::panel::LABEL.to_string(),
            label_optional: false,
            time_column: crate::panel::T.to_string(),
            split_column: crate::panel::SPLIT.to_string(),
            discrete: Vec::new(),
        }
    }
}

impl ImportOptions {
    /// The declaration for sensor `name`, if the user made one.
    pub fn declared(&self, name: &str) -> Option<&DiscreteDeclaration> {
        self.discrete.iter().find(|d| d.name == name)
    }

    /// Fails if a discrete declaration names no sensor of the file.
    pub fn check_declarations(
        &self,
        path: &Path,
        sensors: &[SensorMeta],
    ) -> Result<(), SourceError> {
        for d in &self.discrete {
            if !sensors.iter().any(|s| s.name == d.name) {
                let names: Vec<&str> = sensors.iter().map(|s| s.name.as_str()).collect();
                return Err(SourceError::invalid(
                    Location::file(path),
                    format!(
                        "--discrete names sensor '{}', which the file does not have (sensors: {})",
                        d.name,
                        names.join(", ")
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// Opens `path` as a panel source, validating all of it first.
///
/// The source reads `path` twice (a validating pass, then a streaming one), so `path` must be a
/// regular file: a pipe or a device is refused, as it would be empty the second time. `dfr
/// import` reads its input once instead, through [`open_once`].
pub fn open(
    path: &Path,
    format: Option<Format>,
    options: &ImportOptions,
) -> Result<Box<dyn PanelSource>, SourceError> {
    let format = format_of(path, format)?;
    if std::fs::metadata(path).is_ok_and(|m| !m.is_file()) {
        return Err(SourceError::invalid(
            Location::file(path),
            "is not a regular file (a pipe, a device or a folder?): it would be read twice; \
             save it to a file first",
        ));
    }
    open_format(path, format, options)
}

/// Reads `input` (a path, or `-` for standard input: anything, a pipe or a FIFO too) exactly
/// once into a temporary copy in `spool_dir` (a folder of the workspace), then opens that copy
/// as a panel source, validating all of it: both passes of the importer read the same bytes,
/// whatever happens to the input meanwhile. The copy goes when the source is dropped.
///
/// The format must be known before anything is read: from `format`, else from `input`'s
/// extension (standard input has none, so `--format` is needed).
pub fn open_once(
    input: &Path,
    format: Option<Format>,
    options: &ImportOptions,
    spool_dir: &Path,
) -> Result<Box<dyn PanelSource>, SourceError> {
    let format = format_of(input, format)?;
    Ok(Box::new(spool::SpooledSource::open(input, format, options, spool_dir)?))
}

/// The format `format` names, else the one `path`'s extension names, else an error asking for
/// `--format`.
pub fn format_of(path: &Path, format: Option<Format>) -> Result<Format, SourceError> {
    if let Some(f) = format.or_else(|| Format::from_path(path)) {
        return Ok(f);
    }
    let (location, what) = if path == Path::new(spool::STDIN) {
        (Location::file("stdin"), "standard input has no file name to tell the format by")
    } else {
        (Location::file(path), "cannot tell the format from the file name")
    };
    Err(SourceError::invalid(location, format!("{what}; pass --format csv|parquet|ts|arff")))
}

/// Opens the regular file `path` as a panel source of `format`, validating all of it.
pub(crate) fn open_format(
    path: &Path,
    format: Format,
    options: &ImportOptions,
) -> Result<Box<dyn PanelSource>, SourceError> {
    Ok(match format {
        Format::Csv => Box::new(csv::CsvSource::open(path, options)?),
        Format::Parquet => Box::new(parquet::ParquetSource::open(path, options)?),
        Format::Ts => Box::new(ts::TsSource::open(path, options)?),
        Format::Arff => Box::new(arff::ArffSource::open(path, options)?),
    })
}
