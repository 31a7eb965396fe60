//! The UEA/UCR time-series classification `.ts` format, as sktime and aeon write it.
//!
//! A header of `@keyword value` lines (`#` lines are comments), then `@data`, then one object
//! per line: each dimension's readings comma-separated, dimensions separated by `:`, the class
//! label last. `?` (or `NaN`) is a missing reading. With `@timeStamps true` every reading is a
//! `(time,value)` pair and the times must be numbers shared by all dimensions of the object.
//!
//! Each object becomes a [`RecordedObject`] with id `0`, `1`, … in file order, sensors
//! `dim_0` … `dim_{d-1}` (continuous), and `t` = 0, 1, 2, … (or the time stamps). Dimensions
//! shorter than the object's longest are padded at the end with missing readings.
//!
//! Two passes, as for every source: [`TsSource::open`] reads the whole file line by line and
//! validates every object (keeping only counts), then [`PanelSource::next_object`] re-reads the
//! data section one line, that is one object, at a time. Memory holds one object.
//!
//! The line reader, the reading parser and the split-from-file-name rule are shared with the
//! ARFF importer (`super::arff`).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufRead, BufReader, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use crate::error::{Location, SourceError};
use crate::panel::{RecordedObject, SensorMeta, Series, Split};
use crate::sources::{ImportOptions, PanelSource};

/// The header keywords the importer knows, as listed in its errors.
const KEYWORDS: &str = "@problemName, @timeStamps, @missing, @univariate, @dimensions, \
                        @equalLength, @seriesLength, @classLabel, @targetLabel, @data";

/// A validated `.ts` file, streamed object by object.
#[derive(Debug)]
pub struct TsSource {
    path: PathBuf,
    sensors: Vec<SensorMeta>,
    layout: TsLayout,
    split: Option<Split>,
    /// Line number and byte offset of the `@data` line's end: where the objects start.
    data_start: (u64, u64),
    objects: usize,
    reader: Option<LineReader>,
    next_id: usize,
}

impl TsSource {
    /// Opens `path` and validates all of it: the header, then every data line.
    ///
    /// Fails on the first problem with the file and line, so that an import which would fail
    /// fails here, before anything is written.
    pub fn open(path: &Path, options: &ImportOptions) -> Result<Self, SourceError> {
        let mut lines = LineReader::open(path)?;
        let mut layout = read_header(&mut lines, options.label_optional)?;
        let data_start = lines.position();
        let mut per_label: BTreeMap<String, usize> = BTreeMap::new();
        let mut objects = 0;
        while let Some((n, text)) = lines.next_line()? {
            if !is_data_line(path, n, text)? {
                continue;
            }
            let object = layout.parse(path, n, text)?;
            *per_label.entry(object.label).or_default() += 1;
            objects += 1;
        }
        let dims = match layout.dims {
            Some((dims, _)) if objects > 0 => dims,
            _ => {
                return Err(SourceError::invalid(
                    Location::line(path, data_start.0),
                    "no data lines after @data (expected one object per line)",
                ));
            }
        };
        let sensors: Vec<SensorMeta> =
            (0..dims).map(|k| SensorMeta::continuous(format!("dim_{k}"))).collect();
        options.check_declarations(path, &sensors)?;
        if !options.discrete.is_empty() {
            return Err(SourceError::invalid(
                Location::file(path),
                "--discrete is not supported for .ts files: every dimension is read as continuous",
            ));
        }
        tracing::debug!(file = %path.display(), objects, dims, ?per_label, "validated .ts file");
        Ok(TsSource {
            path: path.to_path_buf(),
            sensors,
            layout,
            split: split_from_file_name(path, "ts"),
            data_start,
            objects,
            reader: None,
            next_id: 0,
        })
    }
}

impl PanelSource for TsSource {
    fn sensors(&self) -> &[SensorMeta] {
        &self.sensors
    }

    fn object_count(&self) -> Option<usize> {
        Some(self.objects)
    }

    fn next_object(&mut self) -> Result<Option<RecordedObject>, SourceError> {
        if self.next_id >= self.objects {
            return Ok(None);
        }
        if self.reader.is_none() {
            let (line, offset) = self.data_start;
            self.reader = Some(LineReader::open_at(&self.path, offset, line)?);
        }
        let Some(reader) = self.reader.as_mut() else {
            return Ok(None);
        };
        while let Some((n, text)) = reader.next_line()? {
            if !is_data_line(&self.path, n, text)? {
                continue;
            }
            let object = self.layout.parse(&self.path, n, text)?;
            let id = self.next_id;
            self.next_id += 1;
            return Ok(Some(RecordedObject {
                id: id.to_string(),
                label: object.label,
                split: self.split,
                t: object.t,
                series: object.series,
            }));
        }
        Err(changed_since_open(&self.path, reader.position().0, self.objects, self.next_id))
    }

    fn origin(&self) -> String {
        format!("ts file {}", self.path.display())
    }
}

/// What the header declares, completed by what the first data line fixes.
#[derive(Debug, Clone)]
struct TsLayout {
    /// Readings are `(time,value)` pairs.
    timestamps: bool,
    /// The declared class labels; `None` for `@classLabel false` (accepted only when labels
    /// are optional: the data lines then end with their last dimension, and every label is
    /// unknown, the empty string).
    labels: Option<Vec<String>>,
    /// The number of dimensions and why (for errors): `@dimensions`, or the first data line.
    dims: Option<(usize, String)>,
    /// `@equalLength true`: every dimension of every object has the same number of readings.
    equal_length: bool,
    /// That number and why: `@seriesLength`, or the first data line.
    length: Option<(usize, String)>,
}

/// One parsed data line.
#[derive(Debug)]
struct TsObject {
    label: String,
    t: Vec<f64>,
    series: Vec<Series>,
}

/// Reads the header up to and including `@data`; `label_optional` accepts `@classLabel false`.
fn read_header(lines: &mut LineReader, label_optional: bool) -> Result<TsLayout, SourceError> {
    let path = lines.path().to_path_buf();
    let mut timestamps = false;
    let mut univariate = None;
    let mut dimensions: Option<(usize, u64)> = None;
    let mut equal_length = false;
    let mut series_length: Option<(usize, u64)> = None;
    let mut labels: Option<Option<Vec<String>>> = None;
    loop {
        let Some((n, text)) = lines.next_line()? else {
            let last = lines.position().0.max(1);
            return Err(SourceError::invalid(
                Location::line(&path, last),
                "the file ends without an @data line (expected a header of @keyword lines, then \
                 @data, then the objects)",
            ));
        };
        let err = |message: String| SourceError::invalid(Location::line(&path, n), message);
        let text = text.trim();
        if text.is_empty() || text.starts_with('#') {
            continue;
        }
        let Some(keyword_line) = text.strip_prefix('@') else {
            return Err(err(format!(
                "data before the @data line: expected a header keyword ({KEYWORDS}), found '{}'",
                preview(text)
            )));
        };
        let mut words = keyword_line.split_whitespace();
        let keyword = words.next().unwrap_or("").to_ascii_lowercase();
        let values: Vec<&str> = words.collect();
        match keyword.as_str() {
            "problemname" => {}
            "timestamps" => timestamps = flag(&values, "@timeStamps").map_err(err)?,
            "missing" => {
                flag(&values, "@missing").map_err(err)?;
            }
            "univariate" => univariate = Some(flag(&values, "@univariate").map_err(err)?),
            "dimensions" | "dimension" => {
                dimensions = Some((count(&values, "@dimensions").map_err(err)?, n));
            }
            "equallength" => equal_length = flag(&values, "@equalLength").map_err(err)?,
            "serieslength" => {
                series_length = Some((count(&values, "@seriesLength").map_err(err)?, n));
            }
            "classlabel" => {
                let has_labels =
                    flag(values.get(..1).unwrap_or(&[]), "@classLabel").map_err(|_| {
                        err("expected @classLabel true L1 L2 … or @classLabel false".into())
                    })?;
                if !has_labels && label_optional {
                    labels = Some(None);
                    continue;
                }
                if !has_labels {
                    return Err(err("@classLabel false: dfr classifies, so every object needs a \
                                    class label (expected @classLabel true L1 L2 …)"
                        .into()));
                }
                if values.len() < 2 {
                    return Err(err("@classLabel true declares no class labels (expected \
                                    @classLabel true L1 L2 …)"
                        .into()));
                }
                labels = Some(Some(values[1..].iter().map(|s| s.to_string()).collect()));
            }
            "targetlabel" => {
                if flag(values.get(..1).unwrap_or(&[]), "@targetLabel").map_err(err)? {
                    return Err(err("@targetLabel true: this is a regression problem; dfr \
                                    classifies and needs @classLabel true with class labels"
                        .into()));
                }
            }
            "data" => {
                let Some(labels) = labels else {
                    return Err(err("no @classLabel line before @data: dfr needs class labels \
                                    (expected @classLabel true L1 L2 …)"
                        .into()));
                };
                if let (Some(true), Some((d, line))) = (univariate, dimensions)
                    && d != 1
                {
                    return Err(SourceError::invalid(
                        Location::line(&path, line),
                        format!("@dimensions {d} contradicts @univariate true"),
                    ));
                }
                let dims = match (dimensions, univariate) {
                    (Some((d, line)), _) => {
                        Some((d, format!("as @dimensions on line {line} says")))
                    }
                    (None, Some(true)) => Some((1, "as @univariate true says".to_string())),
                    (None, _) => None,
                };
                let length = series_length
                    .filter(|_| equal_length)
                    .map(|(l, line)| (l, format!("as @seriesLength on line {line} says")));
                return Ok(TsLayout { timestamps, labels, dims, equal_length, length });
            }
            _ => {
                return Err(err(format!(
                    "unknown header keyword '@{}' (expected one of {KEYWORDS})",
                    keyword_line.split_whitespace().next().unwrap_or("")
                )));
            }
        }
    }
}

/// `true` or `false` (any case), the only value of a boolean keyword.
fn flag(values: &[&str], keyword: &str) -> Result<bool, String> {
    match values {
        [v] if v.eq_ignore_ascii_case("true") => Ok(true),
        [v] if v.eq_ignore_ascii_case("false") => Ok(false),
        _ => {
            Err(format!("expected {keyword} true or {keyword} false, found '{}'", values.join(" ")))
        }
    }
}

/// A positive whole number, the only value of a counting keyword.
fn count(values: &[&str], keyword: &str) -> Result<usize, String> {
    match values {
        [v] => match v.parse::<usize>() {
            Ok(n) if n > 0 => Ok(n),
            _ => Err(format!("expected {keyword} N with N a positive whole number, found '{v}'")),
        },
        _ => Err(format!("expected {keyword} N, found '{}'", values.join(" "))),
    }
}

/// Whether a line of the data section holds an object (blank and `#` lines do not); a header
/// keyword there is an error.
fn is_data_line(path: &Path, n: u64, text: &str) -> Result<bool, SourceError> {
    let text = text.trim();
    if text.is_empty() || text.starts_with('#') {
        return Ok(false);
    }
    if text.starts_with('@') {
        return Err(SourceError::invalid(
            Location::line(path, n),
            format!("header keyword '{}' after @data", preview(text)),
        ));
    }
    Ok(true)
}

impl TsLayout {
    /// Parses and checks data line `n`; the first data line fixes the dimension count (and the
    /// length, with `@equalLength true` but no `@seriesLength`) that later lines must match.
    fn parse(&mut self, path: &Path, n: u64, text: &str) -> Result<TsObject, SourceError> {
        let err = |message: String| SourceError::invalid(Location::line(path, n), message);
        let mut fields = split_fields(text, self.timestamps);
        let label = match &self.labels {
            // `@classLabel false`: every field is a dimension, and the label is unknown.
            None => "",
            Some(labels) => {
                let label = match fields.pop() {
                    Some(label) if !fields.is_empty() => label.trim(),
                    _ => {
                        return Err(err("expected the dimensions and then the class label, \
                                        separated by ':', found no ':'"
                            .into()));
                    }
                };
                if label.is_empty() {
                    return Err(err("the class label (after the last ':') is empty".into()));
                }
                if !labels.iter().any(|l| l == label) {
                    return Err(err(format!(
                        "class value '{}' is not among the labels @classLabel declares ({}); a \
                         data line is the dimensions and then the class label, separated by ':'",
                        preview(label),
                        labels.join(" ")
                    )));
                }
                label
            }
        };
        match &self.dims {
            Some((dims, why)) if *dims != fields.len() => {
                return Err(err(format!(
                    "expected {dims} dimensions separated by ':', found {} ({why})",
                    fields.len()
                )));
            }
            Some(_) => {}
            None => self.dims = Some((fields.len(), format!("as on line {n}, the first object"))),
        }

        let mut times: Option<Vec<f64>> = None;
        let mut series = Vec::with_capacity(fields.len());
        for (k, field) in fields.iter().enumerate() {
            let values = if self.timestamps {
                let (t, v) = parse_pairs(field).map_err(|m| err(format!("dimension {k}: {m}")))?;
                match &times {
                    Some(first) if *first != t => {
                        return Err(err(format!(
                            "dimension {k}'s time stamps differ from dimension 0's; dfr needs \
                             one time axis per object"
                        )));
                    }
                    Some(_) => {}
                    None => times = Some(t),
                }
                v
            } else {
                parse_values(field).map_err(|m| err(format!("dimension {k}, {m}")))?
            };
            if self.equal_length {
                match &self.length {
                    Some((length, why)) if *length != values.len() => {
                        return Err(err(format!(
                            "dimension {k} has {} readings, but @equalLength true needs {length} \
                             ({why})",
                            values.len()
                        )));
                    }
                    Some(_) => {}
                    None => {
                        self.length = Some((values.len(), format!("as on line {n}, dimension 0")));
                    }
                }
            }
            series.push(values);
        }
        let len = series.iter().map(Vec::len).max().unwrap_or(0);
        if len == 0 {
            return Err(err("the object has no readings (every dimension is empty)".into()));
        }
        if series.iter().flatten().all(|x| x.is_nan()) {
            return Err(err("the object has no readings (every value is missing)".into()));
        }
        let series = series
            .into_iter()
            .map(|mut v| {
                v.resize(len, f64::NAN);
                Series::Continuous(v)
            })
            .collect();
        let t = times.unwrap_or_else(|| (0..len).map(|i| i as f64).collect());
        Ok(TsObject { label: label.to_string(), t, series })
    }
}

/// Splits a data line at its `:`s; with time stamps, not at those inside `(…)` (a time stamp
/// written as a date holds `:`, and is then refused as not a number, naming the pair).
fn split_fields(text: &str, timestamps: bool) -> Vec<&str> {
    if !timestamps {
        return text.split(':').collect();
    }
    let mut fields = Vec::new();
    let (mut depth, mut start) = (0usize, 0);
    for (i, c) in text.char_indices() {
        match c {
            '(' => depth += 1,
            ')' => depth = depth.saturating_sub(1),
            ':' if depth == 0 => {
                fields.push(&text[start..i]);
                start = i + 1;
            }
            _ => {}
        }
    }
    fields.push(&text[start..]);
    fields
}

/// One dimension's comma-separated readings; an empty field is a dimension without readings.
fn parse_values(field: &str) -> Result<Vec<f64>, String> {
    if field.trim().is_empty() {
        return Ok(Vec::new());
    }
    field
        .split(',')
        .enumerate()
        .map(|(j, v)| parse_number(v).map_err(|m| format!("value {}: {m}", j + 1)))
        .collect()
}

/// One dimension's `(time,value),(time,value),…` pairs: the times (finite numbers, strictly
/// increasing) and the readings.
fn parse_pairs(field: &str) -> Result<(Vec<f64>, Vec<f64>), String> {
    let (mut times, mut values) = (Vec::new(), Vec::new());
    let mut rest = field.trim();
    while !rest.is_empty() {
        let k = times.len() + 1;
        let Some(open) = rest.strip_prefix('(') else {
            return Err(format!(
                "expected '(' starting (time,value) pair {k}, found '{}'",
                preview(rest)
            ));
        };
        let Some(close) = open.find(')') else {
            return Err(format!("pair {k}: '(' is never closed by ')'"));
        };
        let Some((time, value)) = open[..close].rsplit_once(',') else {
            return Err(format!("pair {k}: expected (time,value), found ({})", &open[..close]));
        };
        let time = match time.trim().parse::<f64>() {
            Ok(t) if t.is_finite() => t,
            _ => {
                return Err(format!(
                    "pair {k}: time stamp '{}' is not a finite number (dfr reads numeric time \
                     stamps only)",
                    preview(time.trim())
                ));
            }
        };
        if let Some(&previous) = times.last()
            && time <= previous
        {
            return Err(format!(
                "pair {k}: time stamps must increase strictly, found {time} after {previous}"
            ));
        }
        values.push(parse_number(value).map_err(|m| format!("pair {k}: {m}"))?);
        times.push(time);
        rest = open[close + 1..].trim_start();
        if let Some(after) = rest.strip_prefix(',') {
            rest = after.trim_start();
            if rest.is_empty() {
                return Err(format!("a ',' after pair {k} is followed by no pair"));
            }
        } else if !rest.is_empty() {
            return Err(format!("expected ',' after pair {k}, found '{}'", preview(rest)));
        }
    }
    Ok((times, values))
}

/// Parses one reading: `?` or `NaN` is missing (NaN); a finite number is itself; anything
/// else, infinities included, is an error (dfr never stores a non-finite reading).
pub(super) fn parse_number(text: &str) -> Result<f64, String> {
    let text = text.trim();
    if text == "?" {
        return Ok(f64::NAN);
    }
    if text.is_empty() {
        return Err("empty value (write a missing value as '?')".to_string());
    }
    match text.parse::<f64>() {
        Ok(x) if x.is_nan() => Ok(f64::NAN),
        Ok(x) if x.is_infinite() => Err(format!(
            "'{}' is infinite{}; dfr refuses infinite readings (write a missing value as '?')",
            preview(text),
            if text.to_ascii_lowercase().contains("inf") {
                ""
            } else {
                " (beyond the largest double, ±1.8e308)"
            }
        )),
        Ok(x) => Ok(x),
        Err(_) => {
            Err(format!("'{}' is not a number (write a missing value as '?')", preview(text)))
        }
    }
}

/// `Some(Train)` for a file named `…_TRAIN.<ext>`, `Some(Test)` for `…_TEST.<ext>` (any case),
/// else `None`: the archive's convention for its fixed split.
pub(super) fn split_from_file_name(path: &Path, ext: &str) -> Option<Split> {
    let name = path.file_name()?.to_str()?.to_ascii_lowercase();
    if name.ends_with(&format!("_train.{ext}")) {
        Some(Split::Train)
    } else if name.ends_with(&format!("_test.{ext}")) {
        Some(Split::Test)
    } else {
        None
    }
}

/// The start of `text`, shortened for an error message.
pub(super) fn preview(text: &str) -> String {
    const MAX: usize = 40;
    if text.chars().count() <= MAX {
        text.to_string()
    } else {
        format!("{}…", text.chars().take(MAX).collect::<String>())
    }
}

/// The error when the second pass does not find the objects the first one counted.
pub(super) fn changed_since_open(
    path: &Path,
    line: u64,
    expected: usize,
    found: usize,
) -> SourceError {
    SourceError::invalid(
        Location::line(path, line.max(1)),
        format!(
            "the file changed since it was opened: it held {expected} objects, now the data ends \
             after {found}"
        ),
    )
}

/// Reads a file line by line, knowing each line's number and where it ends, so that a second
/// pass can start again at the data section.
#[derive(Debug)]
pub(super) struct LineReader {
    path: PathBuf,
    reader: BufReader<File>,
    buf: Vec<u8>,
    /// The number of the last line read (0 before the first).
    line: u64,
    /// The byte offset just past the last line read.
    offset: u64,
}

impl LineReader {
    /// Opens `path` at its start.
    pub(super) fn open(path: &Path) -> Result<Self, SourceError> {
        Self::open_at(path, 0, 0)
    }

    /// Opens `path` at byte `offset`, which is where line `line + 1` starts.
    pub(super) fn open_at(path: &Path, offset: u64, line: u64) -> Result<Self, SourceError> {
        let io = |source| SourceError::Io { path: path.to_path_buf(), source };
        let mut file = File::open(path).map_err(io)?;
        if offset > 0 {
            file.seek(SeekFrom::Start(offset)).map_err(io)?;
        }
        Ok(LineReader {
            path: path.to_path_buf(),
            reader: BufReader::with_capacity(1 << 16, file),
            buf: Vec::new(),
            line,
            offset,
        })
    }

    /// The file being read.
    pub(super) fn path(&self) -> &Path {
        &self.path
    }

    /// The number of the last line read and the byte offset just past it.
    pub(super) fn position(&self) -> (u64, u64) {
        (self.line, self.offset)
    }

    /// The next line without its line ending (and without a byte-order mark on line 1), with
    /// its 1-based number; `None` at the end of the file.
    pub(super) fn next_line(&mut self) -> Result<Option<(u64, &str)>, SourceError> {
        self.buf.clear();
        let read = self
            .reader
            .read_until(b'\n', &mut self.buf)
            .map_err(|source| SourceError::Io { path: self.path.clone(), source })?;
        if read == 0 {
            return Ok(None);
        }
        self.line += 1;
        self.offset += read as u64;
        let mut bytes = self.buf.as_slice();
        bytes = bytes.strip_suffix(b"\n").unwrap_or(bytes);
        bytes = bytes.strip_suffix(b"\r").unwrap_or(bytes);
        if self.line == 1 {
            bytes = bytes.strip_prefix("\u{feff}".as_bytes()).unwrap_or(bytes);
        }
        match std::str::from_utf8(bytes) {
            Ok(text) => Ok(Some((self.line, text))),
            Err(e) => Err(SourceError::invalid(
                Location::line(&self.path, self.line),
                format!("not UTF-8 text (bad byte at column {})", e.valid_up_to() + 1),
            )),
        }
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    /// Writes `text` to `name` in a fresh temporary folder.
    pub(in crate::sources) fn write(name: &str, text: &str) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().expect("temporary folder");
        let path = dir.path().join(name);
        std::fs::write(&path, text).expect("fixture written");
        (dir, path)
    }

    /// Every object of a source.
    pub(in crate::sources) fn read_all(source: &mut dyn PanelSource) -> Vec<RecordedObject> {
        let mut objects = Vec::new();
        while let Some(object) = source.next_object().expect("object reads") {
            objects.push(object);
        }
        assert_eq!(source.object_count(), Some(objects.len()));
        objects
    }

    /// Objects compared with NaN equal to NaN (their Debug text spells NaN the same way).
    pub(in crate::sources) fn assert_objects(got: &[RecordedObject], want: &[RecordedObject]) {
        assert_eq!(format!("{got:#?}"), format!("{want:#?}"));
    }

    /// An object with sensors of continuous readings.
    pub(in crate::sources) fn object(
        id: &str,
        label: &str,
        split: Option<Split>,
        t: &[f64],
        series: &[&[f64]],
    ) -> RecordedObject {
        RecordedObject {
            id: id.into(),
            label: label.into(),
            split,
            t: t.to_vec(),
            series: series.iter().map(|s| Series::Continuous(s.to_vec())).collect(),
        }
    }

    /// A BasicMotions-shaped dataset (3 objects, 2 dimensions, 4 readings) as `.ts` text and as
    /// relational ARFF text, with `sep` between the dimensions of the relational value
    /// (`\\n`, the escape, or a real newline).
    pub(in crate::sources) fn basic_motions(sep: &str) -> (String, String) {
        let objects: [(&str, [[f64; 4]; 2]); 3] = [
            (
                "Standing",
                [[0.079106, 0.079106, -0.903497, 1.116125], [0.394032, 0.394032, -3.66, 0.0]],
            ),
            ("Running", [[-0.814523, -0.814523, 2.5, 12.75], [1.0, -1.0, 1e-3, 35.062]]),
            ("Walking", [[-28.1, 0.5, 0.25, 0.125], [3.0, 2.0, 1.0, 0.0]]),
        ];
        let mut ts = String::from(
            "#BasicMotions, shortened\n@problemName BasicMotions\n@timeStamps false\n\
             @missing false\n@univariate false\n@dimensions 2\n@equalLength true\n\
             @seriesLength 4\n@classLabel true Standing Running Walking Badminton\n@data\n",
        );
        let mut arff = String::from(
            "@relation BasicMotions\n@attribute relationalAtt relational\n\
             @attribute t0 numeric\n@attribute t1 numeric\n@attribute t2 numeric\n\
             @attribute t3 numeric\n@end relationalAtt\n\
             @attribute activity {Standing,Running,Walking,Badminton}\n\n@data\n",
        );
        for (label, dims) in &objects {
            let dims: Vec<String> = dims
                .iter()
                .map(|d| d.iter().map(f64::to_string).collect::<Vec<_>>().join(","))
                .collect();
            ts.push_str(&format!("{}:{label}\n", dims.join(":")));
            arff.push_str(&format!("'{}',{label}\n", dims.join(sep)));
        }
        (ts, arff)
    }

    /// The error `open` gives for `text` saved as `name`.
    fn open_error(name: &str, text: &str, options: &ImportOptions) -> (String, PathBuf) {
        let (_dir, path) = write(name, text);
        match TsSource::open(&path, options) {
            Ok(_) => panic!("{name} opened, but should fail"),
            Err(e) => (e.to_string(), path),
        }
    }

    /// Checks that `text` fails at `line` with a message containing `needle`.
    fn fails_at(text: &str, line: u64, needle: &str) {
        let (message, path) = open_error("x_TRAIN.ts", text, &ImportOptions::default());
        let at = format!("{}:{line}: ", path.display());
        assert!(message.starts_with(&at), "'{message}' does not start with '{at}'");
        assert!(message.contains(needle), "'{message}' does not say '{needle}'");
    }

    const HEAD: &str = "@problemName x\n@univariate false\n@classLabel true a b\n@data\n";

    #[test]
    fn reads_multivariate_with_missing_values_and_variable_lengths() {
        let text = "# a comment\n\n@problemName Demo\n@TIMESTAMPS false\n@missing true\n\
                    @univariate false\n@dimensions 2\n@equalLength false\n\
                    @classLabel true up down\n@data\n\
                    1,2,3:4,?,6:up\r\n\
                    # a comment among the data\n\
                    7,8:9:down\n\
                    \n\
                    NaN, 1.5 : 2,3,-4e-1,5 :up\n";
        let (_dir, path) = write("Demo_TRAIN.ts", text);
        let mut source = TsSource::open(&path, &ImportOptions::default()).expect("opens");
        let names: Vec<&str> = source.sensors().iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["dim_0", "dim_1"]);
        assert_eq!(source.object_count(), Some(3));
        assert_eq!(source.origin(), format!("ts file {}", path.display()));
        let nan = f64::NAN;
        let train = Some(Split::Train);
        assert_objects(
            &read_all(&mut source),
            &[
                object("0", "up", train, &[0.0, 1.0, 2.0], &[&[1.0, 2.0, 3.0], &[4.0, nan, 6.0]]),
                object("1", "down", train, &[0.0, 1.0], &[&[7.0, 8.0], &[9.0, nan]]),
                object(
                    "2",
                    "up",
                    train,
                    &[0.0, 1.0, 2.0, 3.0],
                    &[&[nan, 1.5, nan, nan], &[2.0, 3.0, -0.4, 5.0]],
                ),
            ],
        );
        assert!(source.next_object().expect("end").is_none());
    }

    #[test]
    fn split_comes_from_the_file_name() {
        let text = format!("{HEAD}1,2:3,4:a\n");
        for (name, split) in
            [("x_TEST.ts", Some(Split::Test)), ("x_train.TS", Some(Split::Train)), ("x.ts", None)]
        {
            let (_dir, path) = write(name, &text);
            let mut source = TsSource::open(&path, &ImportOptions::default()).expect("opens");
            assert_eq!(read_all(&mut source)[0].split, split, "{name}");
        }
    }

    #[test]
    fn reads_numeric_time_stamps() {
        let text = "@timeStamps true\n@classLabel true a\n@data\n\
                    (0.5,1),(1.5,?),(4,3):(0.5,4),(1.5,5),(4,6):a\n";
        let (_dir, path) = write("x.ts", text);
        let mut source = TsSource::open(&path, &ImportOptions::default()).expect("opens");
        assert_objects(
            &read_all(&mut source),
            &[object("0", "a", None, &[0.5, 1.5, 4.0], &[&[1.0, f64::NAN, 3.0], &[4.0, 5.0, 6.0]])],
        );
    }

    #[test]
    fn refuses_time_stamps_that_differ_between_dimensions() {
        let text = "@timeStamps true\n@classLabel true a\n@data\n(0,1),(1,2):(0,4),(2,5):a\n";
        fails_at(text, 4, "dimension 1's time stamps differ");
    }

    #[test]
    fn refuses_non_numeric_or_decreasing_time_stamps() {
        let text = "@timeStamps true\n@classLabel true a\n@data\n\
                    (2007-01-01 00:00:00,1):(2007-01-01 00:00:00,1):a\n";
        fails_at(text, 4, "is not a finite number");
        let text = "@timeStamps true\n@classLabel true a\n@data\n(1,1),(1,2):a\n";
        fails_at(text, 4, "must increase strictly");
        let text = "@timeStamps true\n@classLabel true a\n@data\n1,2:a\n";
        fails_at(text, 4, "expected '(' starting (time,value) pair 1");
    }

    #[test]
    fn refuses_a_file_without_data_line() {
        fails_at("@problemName x\n@classLabel true a\n1,2:a\n", 3, "data before the @data line");
        fails_at("@problemName x\n@classLabel true a\n", 2, "without an @data line");
        fails_at("", 1, "without an @data line");
    }

    #[test]
    fn refuses_data_before_the_data_line() {
        fails_at("@problemName x\n1,2,3:a\n@data\n", 2, "data before the @data line");
    }

    #[test]
    fn refuses_an_unknown_keyword() {
        fails_at(
            "@problemName x\n@sampleRate 10\n@data\n",
            2,
            "unknown header keyword '@sampleRate'",
        );
    }

    #[test]
    fn refuses_class_label_true_without_labels() {
        fails_at("@problemName x\n@classLabel true\n@data\n", 2, "declares no class labels");
    }

    #[test]
    fn refuses_unlabelled_and_regression_files() {
        fails_at("@classLabel false\n@data\n1,2\n", 1, "@classLabel false");
        fails_at("@targetLabel true\n@data\n1,2:0.5\n", 1, "regression");
        fails_at("@problemName x\n@data\n1,2:a\n", 2, "no @classLabel line");
    }

    #[test]
    fn reads_an_unlabelled_file_when_labels_are_optional() {
        let (_dir, path) = write("new.ts", "@classLabel false\n@data\n1,2:3,4\n5,6:7,8\n");
        let options = ImportOptions { label_optional: true, ..ImportOptions::default() };
        let objects = read_all(&mut TsSource::open(&path, &options).expect("opens"));
        assert_eq!(objects.len(), 2);
        assert!(objects.iter().all(|o| o.label.is_empty()), "the labels are unknown");
        assert_eq!(objects[1].series.len(), 2, "every field is a dimension");
        assert_eq!(objects[1].series[1], Series::Continuous(vec![7.0, 8.0]));
    }

    #[test]
    fn refuses_an_undeclared_class_value() {
        fails_at(&format!("{HEAD}1,2:3,4:a\n1,2:3,4:c\n"), 6, "class value 'c' is not among");
    }

    #[test]
    fn refuses_a_different_number_of_dimensions() {
        fails_at(
            &format!("{HEAD}1,2:3,4:a\n\n1,2:b\n"),
            7,
            "expected 2 dimensions separated by ':', found 1 (as on line 5, the first object)",
        );
        let text = "@dimensions 3\n@classLabel true a\n@data\n1:2:a\n";
        fails_at(
            text,
            4,
            "expected 3 dimensions separated by ':', found 2 (as @dimensions on line 1",
        );
        let text = "@univariate true\n@classLabel true a\n@data\n1:2:a\n";
        fails_at(text, 4, "expected 1 dimensions separated by ':', found 2 (as @univariate true");
    }

    #[test]
    fn refuses_a_non_numeric_value() {
        fails_at(
            &format!("{HEAD}1,2:3,4:a\n1,x:3,4:b\n"),
            6,
            "dimension 0, value 2: 'x' is not a number",
        );
        fails_at(&format!("{HEAD}1,,2:3,4:a\n"), 5, "dimension 0, value 2: empty value");
    }

    #[test]
    fn refuses_an_empty_series() {
        fails_at(&format!("{HEAD}1,2:3,4:a\n : :b\n"), 6, "the object has no readings");
        // Readings that are all missing make an empty object too, as in CSV and ARFF.
        fails_at(&format!("{HEAD}1,2:3,4:a\n?,NaN:?:b\n"), 6, "every value is missing");
    }

    #[test]
    fn refuses_lengths_that_differ_from_series_length() {
        let text = "@equalLength true\n@seriesLength 3\n@classLabel true a\n@data\n\
                    1,2,3:4,5,6:a\n1,2,3:4,5:a\n";
        fails_at(text, 6, "dimension 1 has 2 readings, but @equalLength true needs 3");
        let text = "@equalLength true\n@classLabel true a\n@data\n1,2:4,5:a\n1,2,3:4,5,6:a\n";
        fails_at(text, 5, "needs 2 (as on line 4, dimension 0)");
    }

    #[test]
    fn refuses_infinite_values() {
        fails_at(&format!("{HEAD}1,inf:3,4:a\n"), 5, "'inf' is infinite");
        fails_at(&format!("{HEAD}1,2:3,4:a\n1,2:-Infinity,4:a\n"), 6, "'-Infinity' is infinite");
        fails_at(&format!("{HEAD}1,1e999:3,4:a\n"), 5, "is infinite");
    }

    #[test]
    fn refuses_a_file_without_data_lines() {
        fails_at(&format!("{HEAD}\n# nothing\n"), 4, "no data lines after @data");
    }

    #[test]
    fn refuses_a_keyword_after_data() {
        fails_at(&format!("{HEAD}1,2:3,4:a\n@data\n"), 6, "header keyword '@data' after @data");
    }

    #[test]
    fn refuses_discrete_declarations() {
        let text = format!("{HEAD}1,2:3,4:a\n");
        let mut options = ImportOptions::default();
        options
            .discrete
            .push(crate::sources::DiscreteDeclaration::parse("gripper").expect("parses"));
        let (message, _) = open_error("x.ts", &text, &options);
        assert!(message.contains("'gripper', which the file does not have"), "{message}");
        options.discrete[0].name = "dim_1".into();
        let (message, _) = open_error("x.ts", &text, &options);
        assert!(message.contains("--discrete is not supported for .ts files"), "{message}");
    }

    #[test]
    fn basic_motions_shape_matches_relational_arff() {
        let (ts, arff) = basic_motions("\\n");
        let (_a, ts_path) = write("BasicMotions_TRAIN.ts", &ts);
        let (_b, arff_path) = write("BasicMotions_TRAIN.arff", &arff);
        let options = ImportOptions::default();
        let mut from_ts = TsSource::open(&ts_path, &options).expect("ts opens");
        let mut from_arff =
            super::super::arff::ArffSource::open(&arff_path, &options).expect("arff opens");
        assert_eq!(from_ts.sensors(), from_arff.sensors());
        let objects = read_all(&mut from_ts);
        assert_eq!(objects.len(), 3);
        assert_eq!(objects[1].label, "Running");
        assert_eq!(objects[2].series[0], Series::Continuous(vec![-28.1, 0.5, 0.25, 0.125]));
        assert!(objects.iter().all(|o| o.split == Some(Split::Train)));
        assert_eq!(objects, read_all(&mut from_arff));
    }
}
