//! The long CSV importer: one row per reading, `object_id,label,t,<sensors…>` (an optional
//! `split` column is read too), columns found by name.
//!
//! Two passes over the file: [`CsvSource::open`] validates every line and works out which
//! sensors are discrete; [`PanelSource::next_object`] then re-reads it, handing out one object
//! at a time. Memory holds one object, so a file larger than memory imports.

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use csv::{Reader, ReaderBuilder, StringRecord, Trim};

use crate::error::{Location, SourceError};
use crate::panel::{RecordedObject, SensorMeta, Series};
use crate::sources::long::{
    Cell, KeyColumns, LongRow, LongScan, ObjectAssembler, RowPos, error_at,
};
use crate::sources::{ImportOptions, PanelSource};

/// The key columns found in the header, and how many fields every line has.
#[derive(Debug, Clone)]
struct Columns {
    keys: KeyColumns,
    width: usize,
}

/// A validated long CSV file, streamed object by object.
#[derive(Debug)]
pub struct CsvSource {
    path: PathBuf,
    columns: Columns,
    sensors: Vec<SensorMeta>,
    objects: usize,
    reader: Option<Reader<BufReader<File>>>,
    record: StringRecord,
    assembler: ObjectAssembler,
    done: bool,
}

impl CsvSource {
    /// Opens and validates `path`.
    pub fn open(path: &Path, options: &ImportOptions) -> Result<Self, SourceError> {
        let mut reader = open_reader(path)?;
        let headers = reader.headers().map_err(|e| csv_error(path, e))?.clone();
        let columns = find_columns(path, &headers, options)?;
        let names = columns.keys.sensors.iter().map(|&i| headers[i].trim().to_string()).collect();
        let mut scan = LongScan::new(path, names, options)?;
        let mut record = StringRecord::new();
        while read_record(path, &mut reader, &mut record)? {
            let pos = check_width(path, &record, &columns)?;
            let row = long_row(path, pos, &record, &columns)?;
            let mut cells = Vec::with_capacity(columns.keys.sensors.len());
            for &i in &columns.keys.sensors {
                cells.push(Cell::parse(&record[i]).map_err(|m| {
                    error_at(path, pos, format!("sensor '{}': {m}", headers[i].trim()))
                })?);
            }
            scan.row(&row, cells)?;
        }
        let (sensors, objects) = scan.finish()?;
        Ok(CsvSource {
            path: path.to_path_buf(),
            assembler: ObjectAssembler::new(path, &sensors),
            columns,
            sensors,
            objects,
            reader: None,
            record,
            done: false,
        })
    }
}

impl PanelSource for CsvSource {
    fn sensors(&self) -> &[SensorMeta] {
        &self.sensors
    }

    fn object_count(&self) -> Option<usize> {
        Some(self.objects)
    }

    fn next_object(&mut self) -> Result<Option<RecordedObject>, SourceError> {
        if self.done {
            return Ok(None);
        }
        if self.reader.is_none() {
            let mut reader = open_reader(&self.path)?;
            reader.headers().map_err(|e| csv_error(&self.path, e))?;
            self.reader = Some(reader);
        }
        loop {
            let Some(reader) = self.reader.as_mut() else {
                return Ok(None);
            };
            if !read_record(&self.path, reader, &mut self.record)? {
                self.done = true;
                return Ok(self.assembler.finish());
            }
            let pos = check_width(&self.path, &self.record, &self.columns)?;
            let row = long_row(&self.path, pos, &self.record, &self.columns)?;
            let record = &self.record;
            let cells = (self.columns.keys.sensors.iter())
                .map(|&i| Cell::parse(&record[i]).unwrap_or(Cell::Missing));
            if let Some(object) = self.assembler.push(&row, cells)? {
                return Ok(Some(object));
            }
        }
    }

    fn origin(&self) -> String {
        format!("csv file {}", self.path.display())
    }
}

fn open_reader(path: &Path) -> Result<Reader<BufReader<File>>, SourceError> {
    let file =
        File::open(path).map_err(|source| SourceError::Io { path: path.to_path_buf(), source })?;
    Ok(ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .trim(Trim::All)
        .from_reader(BufReader::with_capacity(1 << 20, file)))
}

fn read_record(
    path: &Path,
    reader: &mut Reader<BufReader<File>>,
    record: &mut StringRecord,
) -> Result<bool, SourceError> {
    reader.read_record(record).map_err(|e| csv_error(path, e))
}

fn csv_error(path: &Path, error: csv::Error) -> SourceError {
    let line = error.position().map(|p| p.line());
    let message = match error.kind() {
        csv::ErrorKind::Utf8 { .. } => "the file is not valid UTF-8 text".to_string(),
        csv::ErrorKind::Io(e) => e.to_string(),
        _ => error.to_string(),
    };
    match line {
        Some(line) => SourceError::invalid(Location::line(path, line), message),
        None => SourceError::invalid(Location::file(path), message),
    }
}

fn find_columns(
    path: &Path,
    headers: &StringRecord,
    options: &ImportOptions,
) -> Result<Columns, SourceError> {
    let names: Vec<&str> = headers.iter().map(str::trim).collect();
    if names.iter().all(|n| n.is_empty()) {
        return Err(SourceError::invalid(Location::line(path, 1), "the file is empty: no header"));
    }
    // A set, not a scan of the names before: a header of 100 000 columns is checked at once.
    let mut seen = std::collections::HashSet::with_capacity(names.len());
    for (i, name) in names.iter().enumerate() {
        if name.is_empty() {
            return Err(SourceError::invalid(
                Location::line(path, 1),
                format!("header column {} has no name", i + 1),
            ));
        }
        if !seen.insert(*name) {
            return Err(SourceError::invalid(
                Location::line(path, 1),
                format!("header names column '{name}' twice"),
            ));
        }
    }
    let keys = KeyColumns::find(&names, options, &Location::line(path, 1), "the header")?;
    Ok(Columns { keys, width: names.len() })
}

fn check_width(
    path: &Path,
    record: &StringRecord,
    columns: &Columns,
) -> Result<RowPos, SourceError> {
    let line = record.position().map_or(0, |p| p.line());
    let pos = RowPos::Line(line);
    if record.len() != columns.width {
        return Err(error_at(
            path,
            pos,
            format!("expected {} fields as in the header, found {}", columns.width, record.len()),
        ));
    }
    Ok(pos)
}

fn long_row<'r>(
    path: &Path,
    pos: RowPos,
    record: &'r StringRecord,
    columns: &Columns,
) -> Result<LongRow<'r>, SourceError> {
    let t_text = &record[columns.keys.time];
    let t = if t_text.is_empty() {
        None
    } else {
        Some(t_text.parse::<f64>().map_err(|_| {
            error_at(path, pos, format!("the time t is '{t_text}', which is not a number"))
        })?)
    };
    Ok(LongRow {
        pos,
        id: &record[columns.keys.id],
        label: columns.keys.label.map_or("", |i| &record[i]),
        split: columns.keys.split.map(|i| &record[i]),
        t,
    })
}

/// Writes a panel source as a long CSV (`object_id,label,split,t,<sensors…>`), atomically: to a
/// temporary file beside `path`, renamed into place when complete. Returns the objects written.
///
/// Numbers are written in their shortest form that reads back to the same value, so a CSV
/// written here imports to exactly the same content.
pub fn write_long_csv(
    source: &mut dyn PanelSource,
    path: &Path,
    progress: &mut dyn FnMut(u64),
) -> Result<u64, SourceError> {
    let io = |source| SourceError::Io { path: path.to_path_buf(), source };
    let temp = crate::atomic::AtomicFile::create(path).map_err(io)?;
    let sensors = source.sensors().to_vec();
    let mut writer = csv::WriterBuilder::new().from_writer(std::io::BufWriter::new(temp.file()));
    let csv_err = |e: csv::Error| SourceError::invalid(Location::file(path), e.to_string());
    let mut header = vec!["object_id", "label", "split", "t"];
    header.extend(sensors.iter().map(|s| s.name.as_str()));
    writer.write_record(&header).map_err(csv_err)?;
    let mut written = 0u64;
    let mut fields: Vec<String> = Vec::with_capacity(header.len());
    while let Some(object) = source.next_object()? {
        for i in 0..object.len() {
            fields.clear();
            fields.push(object.id.clone());
            fields.push(object.label.clone());
            fields.push(object.split.map_or(String::new(), |s| s.as_str().to_string()));
            fields.push(object.t[i].to_string());
            for (series, sensor) in object.series.iter().zip(&sensors) {
                fields.push(match series {
                    Series::Continuous(v) if v[i].is_finite() => v[i].to_string(),
                    Series::Continuous(_) => String::new(),
                    Series::Discrete(v) => v[i]
                        .and_then(|s| sensor.kind.states().and_then(|st| st.get(s as usize)))
                        .cloned()
                        .unwrap_or_default(),
                });
            }
            writer.write_record(&fields).map_err(csv_err)?;
        }
        written += 1;
        progress(written);
    }
    writer.flush().map_err(io)?;
    drop(writer);
    temp.commit().map_err(io)?;
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::panel::SensorKind;
    use crate::sources::DiscreteDeclaration;

    fn write(dir: &tempfile::TempDir, text: &str) -> PathBuf {
        let path = dir.path().join("in.csv");
        std::fs::write(&path, text).expect("write fixture");
        path
    }

    fn all(source: &mut CsvSource) -> Vec<RecordedObject> {
        let mut out = Vec::new();
        while let Some(o) = source.next_object().expect("streams") {
            out.push(o);
        }
        out
    }

    fn open_err(text: &str, options: &ImportOptions) -> String {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = write(&dir, text);
        CsvSource::open(&path, options).expect_err("must be refused").to_string()
    }

    #[test]
    fn reads_objects_sorted_by_time_with_kinds_and_missing() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = write(
            &dir,
            "object_id,label,t,height,gripper,split\n\
             a,lift,1,0.5,closed,train\n\
             a,lift,0,0.25,open,train\n\
             a,lift,2,,closed,train\n\
             b,put,0,NaN,,test\n\
             b,put,1,-3e2,open,test\n",
        );
        let mut source = CsvSource::open(&path, &ImportOptions::default()).expect("valid");
        assert_eq!(source.object_count(), Some(2));
        assert_eq!(source.sensors()[0], SensorMeta::continuous("height"));
        assert_eq!(source.sensors()[1], SensorMeta::discrete("gripper", ["closed", "open"]));
        let objects = all(&mut source);
        assert_eq!(objects.len(), 2);
        let a = &objects[0];
        assert_eq!((a.id.as_str(), a.label.as_str()), ("a", "lift"));
        assert_eq!(a.split, Some(crate::panel::Split::Train));
        assert_eq!(a.t, vec![0.0, 1.0, 2.0]);
        match &a.series[0] {
            Series::Continuous(v) => {
                assert_eq!(&v[..2], &[0.25, 0.5]);
                assert!(v[2].is_nan());
            }
            other => panic!("expected continuous, got {other:?}"),
        }
        assert_eq!(a.series[1], Series::Discrete(vec![Some(1), Some(0), Some(0)]));
        let b = &objects[1];
        assert_eq!(b.series[1], Series::Discrete(vec![None, Some(1)]));
    }

    #[test]
    fn declared_discrete_sensor_reads_numbers_as_states_in_declared_order() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = write(&dir, "object_id,label,t,g\na,x,0,1\na,x,1,0\n");
        let options = ImportOptions {
            discrete: vec![DiscreteDeclaration::parse("g:1,0").expect("parses")],
            ..ImportOptions::default()
        };
        let mut source = CsvSource::open(&path, &options).expect("valid");
        assert_eq!(
            source.sensors()[0].kind,
            SensorKind::Discrete { states: vec!["1".into(), "0".into()] }
        );
        let objects = all(&mut source);
        assert_eq!(objects[0].series[0], Series::Discrete(vec![Some(0), Some(1)]));
    }

    #[test]
    fn columns_can_be_named_otherwise() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = write(&dir, "rec,action,time,v\n1,go,0.0,1\n1,go,0.1,2\n");
        let options = ImportOptions {
            id_column: "rec".into(),
            label_column: "action".into(),
            time_column: "time".into(),
            ..ImportOptions::default()
        };
        let mut source = CsvSource::open(&path, &options).expect("valid");
        let objects = all(&mut source);
        assert_eq!(objects[0].id, "1");
        assert_eq!(objects[0].t, vec![0.0, 0.1]);
    }

    #[test]
    fn wrong_column_count_names_the_line() {
        let e = open_err("object_id,label,t,v\na,x,0,1\na,x,1\n", &ImportOptions::default());
        assert!(e.contains("in.csv:3") && e.contains("expected 4 fields"), "{e}");
    }

    #[test]
    fn mixed_numbers_and_text_name_the_first_bad_line() {
        let e = open_err(
            "object_id,label,t,v\na,x,0,1\na,x,1,2\na,x,2,high\n",
            &ImportOptions::default(),
        );
        assert!(e.contains("in.csv:4") && e.contains("'high'") && e.contains("line 2"), "{e}");
    }

    #[test]
    fn empty_object_is_refused() {
        let e = open_err(
            "object_id,label,t,v\na,x,0,1\nb,x,0,\nb,x,1,NaN\n",
            &ImportOptions::default(),
        );
        assert!(e.contains("in.csv:3") && e.contains("object 'b' is empty"), "{e}");
    }

    #[test]
    fn missing_label_is_refused() {
        let e = open_err("object_id,label,t,v\na,x,0,1\nb,,0,2\n", &ImportOptions::default());
        assert!(e.contains("in.csv:3") && e.contains("empty label"), "{e}");
    }

    #[test]
    fn optional_labels_may_be_absent_or_empty_but_not_change_within_an_object() {
        let optional = ImportOptions { label_optional: true, ..ImportOptions::default() };
        let dir = tempfile::tempdir().expect("tempdir");
        let path = write(&dir, "object_id,t,v\na,0,1\nb,0,2\n");
        let objects = all(&mut CsvSource::open(&path, &optional).expect("no label column"));
        assert_eq!(objects.iter().map(|o| o.label.as_str()).collect::<Vec<_>>(), ["", ""]);
        let path = write(&dir, "object_id,label,t,v\na,x,0,1\nb,,0,2\n");
        let objects = all(&mut CsvSource::open(&path, &optional).expect("an empty label"));
        assert_eq!(objects.iter().map(|o| o.label.as_str()).collect::<Vec<_>>(), ["x", ""]);
        let e = open_err("object_id,label,t,v\na,x,0,1\na,,1,2\n", &optional);
        assert!(e.contains("in.csv:3") && e.contains("label ''"), "{e}");
        let e = open_err("object_id,t,v\na,0,1\n", &ImportOptions::default());
        assert!(e.contains("no column 'label'"), "labels stay required by default: {e}");
    }

    #[test]
    fn duplicate_time_is_refused_naming_both_lines() {
        let e =
            open_err("object_id,label,t,v\na,x,0,1\na,x,1,2\na,x,0,3\n", &ImportOptions::default());
        assert!(e.contains("in.csv:4") && e.contains("t = 0") && e.contains("line 2"), "{e}");
    }

    #[test]
    fn non_contiguous_object_is_refused() {
        let e =
            open_err("object_id,label,t,v\na,x,0,1\nb,x,0,2\na,x,1,3\n", &ImportOptions::default());
        assert!(e.contains("in.csv:4") && e.contains("appears again"), "{e}");
    }

    #[test]
    fn infinite_values_are_refused() {
        let e = open_err("object_id,label,t,v\na,x,0,inf\n", &ImportOptions::default());
        assert!(e.contains("in.csv:2") && e.contains("not a finite number"), "{e}");
    }

    #[test]
    fn label_change_within_object_is_refused() {
        let e = open_err("object_id,label,t,v\na,x,0,1\na,y,1,2\n", &ImportOptions::default());
        assert!(e.contains("in.csv:3") && e.contains("label 'y'"), "{e}");
    }

    #[test]
    fn missing_key_column_and_empty_file_are_refused() {
        let e = open_err("id,label,t,v\na,x,0,1\n", &ImportOptions::default());
        assert!(e.contains("no column 'object_id'") && e.contains("--id-column"), "{e}");
        let e = open_err("object_id,label,t,v\n", &ImportOptions::default());
        assert!(e.contains("no data rows"), "{e}");
        let e = open_err("", &ImportOptions::default());
        assert!(e.contains("empty"), "{e}");
    }

    #[test]
    fn undeclared_state_and_unknown_declaration_are_refused() {
        let options = ImportOptions {
            discrete: vec![DiscreteDeclaration::parse("v:lo,hi").expect("parses")],
            ..ImportOptions::default()
        };
        let e = open_err("object_id,label,t,v\na,x,0,lo\na,x,1,mid\n", &options);
        assert!(e.contains("in.csv:3") && e.contains("'mid'"), "{e}");
        let options = ImportOptions {
            discrete: vec![DiscreteDeclaration::parse("w").expect("parses")],
            ..ImportOptions::default()
        };
        let e = open_err("object_id,label,t,v\na,x,0,1\n", &options);
        assert!(e.contains("'w'"), "{e}");
    }
}
