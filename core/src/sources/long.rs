//! The long layout shared by the CSV and Parquet importers: one row per reading,
//! `object_id, label, [split,] t, <sensor…>`.
//!
//! [`LongScan`] validates rows during a source's first pass (kinds of sensors, contiguous
//! objects, one label per object, unique times, no empty object) and [`ObjectAssembler`] turns
//! the rows of the second pass into [`RecordedObject`]s, one at a time.

use std::borrow::Cow;
use std::collections::{BTreeSet, HashMap, HashSet};
use std::path::{Path, PathBuf};

use crate::error::{Location, SourceError};
use crate::panel::{RecordedObject, SensorKind, SensorMeta, Series, Split};
use crate::sources::ImportOptions;

/// The most distinct states a discrete sensor may have; more is almost surely a text column.
pub(crate) const MAX_STATES: usize = 10_000;

/// Positions of the long layout's key columns, and of the sensors (every other column).
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct KeyColumns {
    pub id: usize,
    /// `None` only when labels are optional and the file has no label column.
    pub label: Option<usize>,
    pub time: usize,
    pub split: Option<usize>,
    pub sensors: Vec<usize>,
}

impl KeyColumns {
    /// Finds the key columns among `names` by the names `options` gives; `at` is where the
    /// names are (the header line, or the file) and `what` how messages call it.
    pub(crate) fn find(
        names: &[&str],
        options: &ImportOptions,
        at: &Location,
        what: &str,
    ) -> Result<KeyColumns, SourceError> {
        let find = |wanted: &str, option: &str| {
            names.iter().position(|n| *n == wanted).ok_or_else(|| {
                SourceError::invalid(
                    at.clone(),
                    format!(
                        "{what} has no column '{wanted}' (columns: {}); name it with {option}",
                        names.join(", ")
                    ),
                )
            })
        };
        let id = find(&options.id_column, "--id-column")?;
        let label = if options.label_optional {
            names.iter().position(|n| *n == options.label_column)
        } else {
            Some(find(&options.label_column, "--label-column")?)
        };
        let time = find(&options.time_column, "--time-column")?;
        let split = names.iter().position(|n| *n == options.split_column);
        let keys = [Some(id), label, Some(time), split];
        let sensors: Vec<usize> = (0..names.len()).filter(|i| !keys.contains(&Some(*i))).collect();
        if sensors.is_empty() {
            return Err(SourceError::invalid(
                at.clone(),
                format!("{what} has no sensor columns besides the object id, label and time"),
            ));
        }
        Ok(KeyColumns { id, label, time, split, sensors })
    }
}

/// Where a row is: a CSV line or a Parquet row, both 1-based.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum RowPos {
    /// A line of a text file.
    Line(u64),
    /// A row of a table (1-based).
    Row(u64),
}

/// One cell of a sensor column as read.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Cell<'a> {
    /// An empty field, `NaN` or null.
    Missing,
    /// A finite number.
    Number(f64),
    /// Anything else.
    Text(Cow<'a, str>),
}

impl<'a> Cell<'a> {
    /// Classifies a text field: empty and `NaN` are missing, numbers are numbers.
    pub(crate) fn parse(field: &'a str) -> Result<Cell<'a>, String> {
        let field = field.trim();
        if field.is_empty() || field.eq_ignore_ascii_case("nan") {
            return Ok(Cell::Missing);
        }
        match field.parse::<f64>() {
            Ok(x) if x.is_finite() => Ok(Cell::Number(x)),
            Ok(x) if x.is_nan() => Ok(Cell::Missing),
            Ok(_) => Err(format!(
                "'{field}' is not a finite number; write a missing reading as an empty field or NaN"
            )),
            Err(_) => Ok(Cell::Text(Cow::Borrowed(field))),
        }
    }
}

/// One row of the long layout, borrowed from the reader's buffer.
#[derive(Debug)]
pub(crate) struct LongRow<'a> {
    pub pos: RowPos,
    pub id: &'a str,
    pub label: &'a str,
    pub split: Option<&'a str>,
    pub t: Option<f64>,
}

#[derive(Debug, Default)]
struct ColumnScan {
    first_number: Option<RowPos>,
    first_text: Option<(RowPos, String)>,
    states: BTreeSet<String>,
}

#[derive(Debug)]
struct CurrentObject {
    id: String,
    label: String,
    split: Option<Split>,
    first: RowPos,
    times: Vec<(f64, RowPos)>,
    readings: u64,
}

/// Validation state of a first pass over long rows.
#[derive(Debug)]
pub(crate) struct LongScan {
    path: PathBuf,
    label_optional: bool,
    names: Vec<String>,
    declared: Vec<Option<Option<Vec<String>>>>,
    columns: Vec<ColumnScan>,
    finished: HashSet<String>,
    current: Option<CurrentObject>,
    /// The last object's times buffer, emptied, for the next object: no allocation an object.
    spare_times: Vec<(f64, RowPos)>,
    objects: usize,
}

impl LongScan {
    /// A scan of a file whose sensor columns are `names`, with the user's declarations.
    pub(crate) fn new(
        path: &Path,
        names: Vec<String>,
        options: &ImportOptions,
    ) -> Result<Self, SourceError> {
        let probe: Vec<SensorMeta> = names.iter().map(SensorMeta::continuous).collect();
        options.check_declarations(path, &probe)?;
        let declared =
            names.iter().map(|n| options.declared(n).map(|d| d.states.clone())).collect();
        let columns = names.iter().map(|_| ColumnScan::default()).collect();
        Ok(LongScan {
            path: path.to_path_buf(),
            label_optional: options.label_optional,
            names,
            declared,
            columns,
            finished: HashSet::new(),
            current: None,
            spare_times: Vec::new(),
            objects: 0,
        })
    }

    fn err(&self, pos: RowPos, message: impl Into<String>) -> SourceError {
        error_at(&self.path, pos, message)
    }

    /// Checks one row and its sensor cells (in sensor order).
    pub(crate) fn row<'c>(
        &mut self,
        row: &LongRow<'_>,
        cells: impl IntoIterator<Item = Cell<'c>>,
    ) -> Result<(), SourceError> {
        let pos = row.pos;
        if row.id.trim().is_empty() {
            return Err(self.err(pos, "the object id is empty"));
        }
        if row.label.trim().is_empty() && !self.label_optional {
            return Err(self.err(pos, format!("object '{}' has an empty label", row.id)));
        }
        let split = match row.split.map(str::trim) {
            None | Some("") => None,
            Some(text) => Some(Split::parse(text).ok_or_else(|| {
                self.err(pos, format!("split is '{text}'; it must be train, test or empty"))
            })?),
        };
        let t = match row.t {
            Some(t) if t.is_finite() => t,
            _ => return Err(self.err(pos, "the time t is missing or not a finite number")),
        };
        let same = self.current.as_ref().is_some_and(|c| c.id == row.id);
        if !same {
            self.end_object()?;
            if self.finished.contains(row.id) {
                return Err(self.err(
                    pos,
                    format!(
                        "object '{}' appears again after other objects; the rows of one object \
                         must be together (sort the file by object)",
                        row.id
                    ),
                ));
            }
            self.current = Some(CurrentObject {
                id: row.id.to_string(),
                label: row.label.to_string(),
                split,
                first: pos,
                times: std::mem::take(&mut self.spare_times),
                readings: 0,
            });
        }
        let mut readings = 0;
        for (i, cell) in cells.into_iter().enumerate() {
            if self.scan_cell(pos, i, cell)? {
                readings += 1;
            }
        }
        let Some(current) = self.current.as_mut() else {
            return Err(error_at(&self.path, pos, "internal: no current object"));
        };
        if current.label != row.label {
            let message = format!(
                "object '{}' has label '{}' here but '{}' on its first row ({})",
                row.id,
                row.label,
                current.label,
                describe(current.first)
            );
            return Err(error_at(&self.path, pos, message));
        }
        if current.split != split {
            let message = format!("object '{}' changes split within its rows", row.id);
            return Err(error_at(&self.path, pos, message));
        }
        current.times.push((t, pos));
        current.readings += readings;
        Ok(())
    }

    /// Returns whether the cell is a reading (not missing).
    fn scan_cell(&mut self, pos: RowPos, i: usize, cell: Cell<'_>) -> Result<bool, SourceError> {
        let name = &self.names[i];
        let column = &mut self.columns[i];
        match (&self.declared[i], cell) {
            (_, Cell::Missing) => Ok(false),
            (Some(declared), cell) => {
                let text = match cell {
                    Cell::Number(x) => Cow::Owned(x.to_string()),
                    Cell::Text(s) => s,
                    Cell::Missing => return Ok(false),
                };
                match declared {
                    Some(states) if !states.iter().any(|s| *s == text) => Err(error_at(
                        &self.path,
                        pos,
                        format!(
                            "sensor '{name}' holds '{text}', which is not one of its declared \
                             states ({})",
                            states.join(", ")
                        ),
                    )),
                    Some(_) => Ok(true),
                    None => {
                        insert_state(&self.path, pos, name, column, text)?;
                        Ok(true)
                    }
                }
            }
            (None, Cell::Number(_)) => {
                if let Some((text_pos, text)) = &column.first_text {
                    return Err(mixed(&self.path, pos, name, "a number", *text_pos, text));
                }
                column.first_number.get_or_insert(pos);
                Ok(true)
            }
            (None, Cell::Text(text)) => {
                if let Some(number_pos) = column.first_number {
                    return Err(error_at(
                        &self.path,
                        pos,
                        format!(
                            "sensor '{name}' holds '{text}', which is not a number, but {} holds \
                             a number: a sensor column is all numbers (continuous) or no numbers \
                             (discrete); declare it with --discrete {name} to read numbers as \
                             states",
                            describe(number_pos)
                        ),
                    ));
                }
                if column.first_text.is_none() {
                    column.first_text = Some((pos, text.to_string()));
                }
                insert_state(&self.path, pos, name, column, text)?;
                Ok(true)
            }
        }
    }

    fn end_object(&mut self) -> Result<(), SourceError> {
        let Some(mut current) = self.current.take() else {
            return Ok(());
        };
        if current.readings == 0 {
            return Err(error_at(
                &self.path,
                current.first,
                format!(
                    "object '{}' is empty: it has no readings (every sensor value is missing)",
                    current.id
                ),
            ));
        }
        current.times.sort_by(|a, b| a.0.total_cmp(&b.0));
        if let Some(w) = current.times.windows(2).find(|w| w[0].0 == w[1].0) {
            let (first, second) = if w[0].1 < w[1].1 { (w[0].1, w[1].1) } else { (w[1].1, w[0].1) };
            return Err(error_at(
                &self.path,
                second,
                format!(
                    "object '{}' has two readings at t = {} (also at {})",
                    current.id,
                    w[0].0,
                    describe(first)
                ),
            ));
        }
        self.finished.insert(current.id);
        current.times.clear();
        self.spare_times = current.times;
        self.objects += 1;
        Ok(())
    }

    /// Ends the scan: the sensors with their kinds, and the number of objects.
    pub(crate) fn finish(mut self) -> Result<(Vec<SensorMeta>, usize), SourceError> {
        self.end_object()?;
        if self.objects == 0 {
            return Err(SourceError::invalid(
                Location::file(&self.path),
                "the file has no data rows",
            ));
        }
        let sensors = self
            .names
            .iter()
            .zip(self.declared)
            .zip(self.columns)
            .map(|((name, declared), column)| {
                let kind = match declared {
                    Some(Some(states)) => SensorKind::Discrete { states },
                    Some(None) => {
                        SensorKind::Discrete { states: column.states.into_iter().collect() }
                    }
                    None if column.first_text.is_some() => {
                        SensorKind::Discrete { states: column.states.into_iter().collect() }
                    }
                    None => SensorKind::Continuous,
                };
                SensorMeta { name: name.clone(), kind }
            })
            .collect();
        Ok((sensors, self.objects))
    }
}

fn insert_state(
    path: &Path,
    pos: RowPos,
    name: &str,
    column: &mut ColumnScan,
    text: Cow<'_, str>,
) -> Result<(), SourceError> {
    if !column.states.contains(text.as_ref()) {
        if column.states.len() >= MAX_STATES {
            return Err(error_at(
                path,
                pos,
                format!(
                    "sensor '{name}' has more than {MAX_STATES} distinct text values; it does \
                     not look like a discrete sensor"
                ),
            ));
        }
        column.states.insert(text.into_owned());
    }
    Ok(())
}

fn mixed(
    path: &Path,
    pos: RowPos,
    name: &str,
    what: &str,
    text_pos: RowPos,
    text: &str,
) -> SourceError {
    error_at(
        path,
        pos,
        format!(
            "sensor '{name}' holds {what} here, but {} holds '{text}', which is not a number: a \
             sensor column is all numbers (continuous) or no numbers (discrete); declare it with \
             --discrete {name} to read numbers as states",
            describe(text_pos)
        ),
    )
}

/// `line 12` or `row 12`.
fn describe(pos: RowPos) -> String {
    match pos {
        RowPos::Line(n) => format!("line {n}"),
        RowPos::Row(n) => format!("row {n}"),
    }
}

/// An invalid-content error at a row.
pub(crate) fn error_at(path: &Path, pos: RowPos, message: impl Into<String>) -> SourceError {
    match pos {
        RowPos::Line(n) => SourceError::invalid(Location::line(path, n), message),
        RowPos::Row(n) => {
            SourceError::invalid(Location::file(path), format!("row {n}: {}", message.into()))
        }
    }
}

/// Builds objects from the rows of a validated long file, one object at a time.
#[derive(Debug)]
pub(crate) struct ObjectAssembler {
    path: PathBuf,
    sensors: Vec<SensorMeta>,
    state_index: Vec<HashMap<String, u32>>,
    current: Option<PendingObject>,
    /// The last object's buffers, emptied, for the next object: no allocation a reading.
    spare: Option<PendingObject>,
}

#[derive(Debug)]
struct PendingObject {
    id: String,
    label: String,
    split: Option<Split>,
    rows: Vec<(f64, usize)>,
    values: Vec<Vec<f64>>,
    states: Vec<Vec<Option<u32>>>,
}

impl ObjectAssembler {
    /// An assembler for these (validated) sensors.
    pub(crate) fn new(path: &Path, sensors: &[SensorMeta]) -> Self {
        let state_index = sensors
            .iter()
            .map(|s| match &s.kind {
                SensorKind::Continuous => HashMap::new(),
                SensorKind::Discrete { states } => {
                    states.iter().enumerate().map(|(i, s)| (s.clone(), i as u32)).collect()
                }
            })
            .collect();
        ObjectAssembler {
            path: path.to_path_buf(),
            sensors: sensors.to_vec(),
            state_index,
            current: None,
            spare: None,
        }
    }

    /// Adds a row; returns the previous object when this row starts a new one.
    pub(crate) fn push<'c>(
        &mut self,
        row: &LongRow<'_>,
        cells: impl IntoIterator<Item = Cell<'c>>,
    ) -> Result<Option<RecordedObject>, SourceError> {
        let done = match &self.current {
            Some(c) if c.id != row.id => self.finish(),
            _ => None,
        };
        let n = self.sensors.len();
        let spare = &mut self.spare;
        let current = self.current.get_or_insert_with(|| {
            let (rows, values, states) = match spare.take() {
                Some(p) => (p.rows, p.values, p.states),
                None => (Vec::new(), vec![Vec::new(); n], vec![Vec::new(); n]),
            };
            PendingObject {
                id: row.id.to_string(),
                label: row.label.to_string(),
                split: row.split.and_then(Split::parse),
                rows,
                values,
                states,
            }
        });
        let index = current.rows.len();
        current.rows.push((row.t.unwrap_or(f64::NAN), index));
        let mut count = 0;
        for (i, cell) in cells.into_iter().enumerate().take(n) {
            count += 1;
            match &self.sensors[i].kind {
                SensorKind::Continuous => current.values[i].push(match cell {
                    Cell::Number(x) => x,
                    _ => f64::NAN,
                }),
                SensorKind::Discrete { .. } => {
                    let text = match cell {
                        Cell::Missing => None,
                        Cell::Number(x) => Some(Cow::Owned(x.to_string())),
                        Cell::Text(s) => Some(s),
                    };
                    let state = match text {
                        None => None,
                        Some(text) => match self.state_index[i].get(text.as_ref()) {
                            Some(&s) => Some(s),
                            None => {
                                return Err(error_at(
                                    &self.path,
                                    row.pos,
                                    format!(
                                        "sensor '{}' holds '{text}', unseen when the file was \
                                         checked: did the file change during the import?",
                                        self.sensors[i].name
                                    ),
                                ));
                            }
                        },
                    };
                    current.states[i].push(state);
                }
            }
        }
        if count != n {
            return Err(error_at(
                &self.path,
                row.pos,
                "row has fewer sensor values than the header",
            ));
        }
        Ok(done)
    }

    /// The object being assembled, complete: readings sorted by time.
    pub(crate) fn finish(&mut self) -> Option<RecordedObject> {
        let mut pending = self.current.take()?;
        pending.rows.sort_by(|a, b| a.0.total_cmp(&b.0));
        let order: Vec<usize> = pending.rows.iter().map(|&(_, i)| i).collect();
        let series = self
            .sensors
            .iter()
            .enumerate()
            .map(|(i, s)| match s.kind {
                SensorKind::Continuous => {
                    Series::Continuous(order.iter().map(|&r| pending.values[i][r]).collect())
                }
                SensorKind::Discrete { .. } => {
                    Series::Discrete(order.iter().map(|&r| pending.states[i][r]).collect())
                }
            })
            .collect();
        let object = RecordedObject {
            id: std::mem::take(&mut pending.id),
            label: std::mem::take(&mut pending.label),
            split: pending.split,
            t: pending.rows.iter().map(|&(t, _)| t).collect(),
            series,
        };
        pending.rows.clear();
        pending.values.iter_mut().for_each(Vec::clear);
        pending.states.iter_mut().for_each(Vec::clear);
        self.spare = Some(pending);
        Some(object)
    }
}
