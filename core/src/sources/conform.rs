//! Conforming new recordings to the sensors a model was fitted on.
//!
//! A fitted model reads its training panel's sensors in column order, and encodes each discrete
//! reading by its index in the sensor's declared state list. Recordings read from a file may hold
//! the same sensors in another column order, and a reader with no declared order numbers a
//! discrete sensor's states its own way (the long CSV reader sorts them: `closed, open` where the
//! simulator declared `open, closed`). Fed to the model as read, such recordings are classified
//! wrong without a word. [`SensorMapping`] maps a file's sensors by name onto the expected ones and
//! each state by name onto the expected state order, so that the model sees exactly the encoding
//! it was fitted on; it refuses what cannot be mapped: a missing or extra sensor, a sensor of
//! another kind, a state the model never saw. [`Conformed`] is a source seen through a mapping.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::error::{Location, SourceError};
use crate::panel::{RecordedObject, SensorKind, SensorMeta, Series};
use crate::sources::PanelSource;

/// How a file's sensors map onto the expected ones (a model's training schema).
#[derive(Debug, Clone)]
pub struct SensorMapping {
    file: PathBuf,
    expected: Vec<SensorMeta>,
    found: Vec<SensorMeta>,
    /// For each expected sensor, the file's sensor (column) holding it.
    columns: Vec<usize>,
    /// For each expected sensor, the file's state index → the expected state index (`None`:
    /// a state the expected sensor does not have); empty for a continuous sensor.
    states: Vec<Vec<Option<u32>>>,
}

/// The names of `sensors`, comma-separated, for messages.
fn names(sensors: &[SensorMeta]) -> String {
    sensors.iter().map(|s| s.name.as_str()).collect::<Vec<_>>().join(", ")
}

/// A sensor's kind as messages spell it: `continuous` or `discrete (s1, s2, …)`.
fn describe(kind: &SensorKind) -> String {
    match kind {
        SensorKind::Continuous => "continuous".to_string(),
        SensorKind::Discrete { states } => format!("discrete ({})", states.join(", ")),
    }
}

impl SensorMapping {
    /// The mapping of `found` (the sensors `file` holds, in its column order) onto `expected`.
    ///
    /// Refused, naming the file and the sensor: an expected sensor the file does not have, a
    /// sensor of the file that is not expected, and a sensor whose kind differs. States are
    /// checked reading by reading ([`SensorMapping::map`]): a reader may list a state that no
    /// reading uses (an ARFF header, a Parquet file's metadata), and that is no reason to refuse.
    pub fn new(
        expected: &[SensorMeta],
        found: &[SensorMeta],
        file: &Path,
    ) -> Result<Self, SourceError> {
        let refuse = |message: String| SourceError::invalid(Location::file(file), message);
        let by_name: HashMap<&str, usize> =
            found.iter().enumerate().map(|(i, s)| (s.name.as_str(), i)).collect();
        let mut columns = Vec::with_capacity(expected.len());
        for sensor in expected {
            let Some(&column) = by_name.get(sensor.name.as_str()) else {
                return Err(refuse(format!(
                    "sensor '{}' is missing: the model reads sensors {}",
                    sensor.name,
                    names(expected)
                )));
            };
            columns.push(column);
        }
        if let Some(extra) = found.iter().find(|s| !expected.iter().any(|e| e.name == s.name)) {
            return Err(refuse(format!(
                "sensor '{}' is not one the model reads (it reads {}); remove the column",
                extra.name,
                names(expected)
            )));
        }
        let mut states = Vec::with_capacity(expected.len());
        for (sensor, &column) in expected.iter().zip(&columns) {
            let have = &found[column];
            let map = match (&sensor.kind, &have.kind) {
                (SensorKind::Continuous, SensorKind::Continuous) => Vec::new(),
                (
                    SensorKind::Discrete { states: wanted },
                    SensorKind::Discrete { states: read },
                ) => {
                    let index: HashMap<&str, u32> =
                        wanted.iter().enumerate().map(|(i, s)| (s.as_str(), i as u32)).collect();
                    read.iter().map(|s| index.get(s.as_str()).copied()).collect()
                }
                (wanted, read) => {
                    return Err(refuse(format!(
                        "sensor '{}' is {} here, but the model has it {}",
                        sensor.name,
                        read.name(),
                        describe(wanted)
                    )));
                }
            };
            states.push(map);
        }
        Ok(SensorMapping {
            file: file.to_path_buf(),
            expected: expected.to_vec(),
            found: found.to_vec(),
            columns,
            states,
        })
    }

    /// The expected sensors: those of every mapped object, in order.
    pub fn sensors(&self) -> &[SensorMeta] {
        &self.expected
    }

    /// `object` (read with the file's sensors) with its series in the expected order and its
    /// discrete readings renumbered to the expected state order; refused, naming the file, the
    /// object, the sensor and the state, when a reading holds a state the model does not know.
    pub fn map(&self, mut object: RecordedObject) -> Result<RecordedObject, SourceError> {
        let refuse = |id: &str, message: String| {
            SourceError::invalid(Location::object(&self.file, id), message)
        };
        if object.series.len() != self.found.len() {
            let message = format!(
                "has {} series but the file has {} sensors",
                object.series.len(),
                self.found.len()
            );
            return Err(refuse(&object.id, message));
        }
        let mut taken: Vec<Option<Series>> = object.series.drain(..).map(Some).collect();
        let mut series = Vec::with_capacity(self.expected.len());
        for ((sensor, &column), map) in self.expected.iter().zip(&self.columns).zip(&self.states) {
            let read = taken[column].take();
            series.push(match (read, &sensor.kind) {
                (Some(Series::Continuous(v)), SensorKind::Continuous) => Series::Continuous(v),
                (Some(Series::Discrete(v)), SensorKind::Discrete { states }) => {
                    let mut out = Vec::with_capacity(v.len());
                    for reading in v {
                        out.push(match reading {
                            None => None,
                            Some(i) => match map.get(i as usize).copied().flatten() {
                                Some(j) => Some(j),
                                None => {
                                    let state = self.found[column]
                                        .kind
                                        .states()
                                        .and_then(|s| s.get(i as usize))
                                        .map_or_else(|| format!("state #{i}"), Clone::clone);
                                    return Err(refuse(
                                        &object.id,
                                        format!(
                                            "sensor '{}' holds '{state}', which is not one of \
                                             the states the model knows ({})",
                                            sensor.name,
                                            states.join(", ")
                                        ),
                                    ));
                                }
                            },
                        });
                    }
                    Series::Discrete(out)
                }
                _ => {
                    let message = format!(
                        "sensor '{}': its readings are not of the sensor's kind",
                        sensor.name
                    );
                    return Err(refuse(&object.id, message));
                }
            });
        }
        object.series = series;
        Ok(object)
    }
}

/// A panel source whose objects are conformed to expected sensors through a [`SensorMapping`].
pub struct Conformed {
    inner: Box<dyn PanelSource>,
    mapping: SensorMapping,
}

impl std::fmt::Debug for Conformed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Conformed").field("mapping", &self.mapping).finish_non_exhaustive()
    }
}

impl Conformed {
    /// `inner` (read from `file`) seen with the `expected` sensors; refused as
    /// [`SensorMapping::new`] refuses.
    pub fn new(
        inner: Box<dyn PanelSource>,
        expected: &[SensorMeta],
        file: &Path,
    ) -> Result<Self, SourceError> {
        let mapping = SensorMapping::new(expected, inner.sensors(), file)?;
        Ok(Conformed { inner, mapping })
    }
}

impl PanelSource for Conformed {
    fn sensors(&self) -> &[SensorMeta] {
        self.mapping.sensors()
    }

    fn object_count(&self) -> Option<usize> {
        self.inner.object_count()
    }

    fn next_object(&mut self) -> Result<Option<RecordedObject>, SourceError> {
        match self.inner.next_object()? {
            Some(object) => self.mapping.map(object).map(Some),
            None => Ok(None),
        }
    }

    fn origin(&self) -> String {
        self.inner.origin()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sources::ImportOptions;
    use crate::sources::csv::CsvSource;

    /// The sensors a model was fitted on: the simulator's order of the gripper's states.
    fn model() -> Vec<SensorMeta> {
        vec![SensorMeta::continuous("lift_m"), SensorMeta::discrete("gripper", ["open", "closed"])]
    }

    fn csv(dir: &tempfile::TempDir, text: &str) -> PathBuf {
        let path = dir.path().join("rec.csv");
        std::fs::write(&path, text).expect("write fixture");
        path
    }

    fn labels_optional() -> ImportOptions {
        ImportOptions { label_optional: true, ..ImportOptions::default() }
    }

    fn read_all(source: &mut dyn PanelSource) -> Result<Vec<RecordedObject>, SourceError> {
        let mut out = Vec::new();
        while let Some(o) = source.next_object()? {
            out.push(o);
        }
        Ok(out)
    }

    #[test]
    fn sorted_states_and_reordered_columns_map_to_the_models_encoding() {
        let dir = tempfile::tempdir().expect("tempdir");
        // Columns in another order, no label column; the reader sorts the states: closed, open.
        let path = csv(
            &dir,
            "object_id,t,gripper,lift_m\na,0,closed,0.5\na,1,open,0.25\na,2,,0.125\nb,0,open,1\n",
        );
        let source = CsvSource::open(&path, &labels_optional()).expect("valid");
        assert_eq!(source.sensors()[0], SensorMeta::discrete("gripper", ["closed", "open"]));
        let mut conformed = Conformed::new(Box::new(source), &model(), &path).expect("maps");
        assert_eq!(conformed.sensors(), model().as_slice());
        let objects = read_all(&mut conformed).expect("every state is known");
        assert_eq!(objects[0].label, "", "no label column: the label is unknown");
        assert_eq!(objects[0].series[0], Series::Continuous(vec![0.5, 0.25, 0.125]));
        // closed is state 1 of the model and open state 0, whatever the reader numbered them.
        assert_eq!(objects[0].series[1], Series::Discrete(vec![Some(1), Some(0), None]));
        assert_eq!(objects[1].series[1], Series::Discrete(vec![Some(0)]));
    }

    #[test]
    fn an_unknown_state_is_refused_naming_the_file_object_sensor_and_state() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = csv(&dir, "object_id,t,lift_m,gripper\na,0,1,open\nb,0,1,ajar\nb,1,2,closed\n");
        let source = CsvSource::open(&path, &labels_optional()).expect("valid");
        let mut conformed = Conformed::new(Box::new(source), &model(), &path).expect("maps");
        let e = read_all(&mut conformed).expect_err("ajar is unknown").to_string();
        assert!(e.contains("rec.csv") && e.contains("object 'b'"), "{e}");
        assert!(
            e.contains("'gripper'") && e.contains("'ajar'") && e.contains("open, closed"),
            "{e}"
        );
    }

    #[test]
    fn a_missing_extra_or_other_kind_of_sensor_is_refused_naming_it() {
        let file = Path::new("rec.csv");
        let err = |found: Vec<SensorMeta>| {
            SensorMapping::new(&model(), &found, file).expect_err("refused").to_string()
        };
        let e = err(vec![SensorMeta::discrete("gripper", ["open"])]);
        assert!(e.starts_with("rec.csv: ") && e.contains("sensor 'lift_m' is missing"), "{e}");
        let e = err(vec![
            SensorMeta::continuous("lift_m"),
            SensorMeta::discrete("gripper", ["open"]),
            SensorMeta::continuous("sonar_m"),
        ]);
        assert!(e.contains("sensor 'sonar_m' is not one the model reads"), "{e}");
        let e = err(vec![SensorMeta::continuous("lift_m"), SensorMeta::continuous("gripper")]);
        assert!(e.contains("'gripper' is continuous here") && e.contains("discrete (open"), "{e}");
        let e = err(vec![
            SensorMeta::discrete("lift_m", ["up"]),
            SensorMeta::discrete("gripper", ["open"]),
        ]);
        assert!(e.contains("'lift_m' is discrete here") && e.contains("has it continuous"), "{e}");
    }

    #[test]
    fn a_listed_but_unused_unknown_state_is_no_reason_to_refuse() {
        let found = vec![
            SensorMeta::continuous("lift_m"),
            SensorMeta::discrete("gripper", ["ajar", "open"]),
        ];
        let mapping = SensorMapping::new(&model(), &found, Path::new("rec.arff")).expect("maps");
        let object = RecordedObject {
            id: "a".into(),
            label: "pick".into(),
            split: None,
            t: vec![0.0, 1.0],
            series: vec![Series::Continuous(vec![1.0, 2.0]), Series::Discrete(vec![Some(1), None])],
        };
        let mapped = mapping.map(object).expect("only 'open' is read");
        assert_eq!(mapped.series[1], Series::Discrete(vec![Some(0), None]));
        assert_eq!(mapped.label, "pick");
    }
}
