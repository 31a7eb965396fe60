//! Sensor pairs: the one parser of `"a,b"` and the one enumeration of the pairs a miner mines,
//! used by every plugin that takes a `pairs` parameter (and by the host to check `--pair`).
//!
//! The rules (docs/plugins.md, "Pairs"):
//! - an entry is two different, non-empty sensor names separated by one comma; spaces around a
//!   name are ignored (`"x, y"` is `x,y`);
//! - a pair may be written either way round: the pairs are always mined a before b in column
//!   order, each once (`["z,x", "x,z"]` is the one pair `x,z`);
//! - a name must be a sensor column of the miner's input; a sensor that is text (discrete) at the
//!   miner's input cannot be mined and is an error naming it — a normalise stage before the
//!   miner encodes discrete sensors as numbers, so in a pipeline they can be paired;
//! - without a restriction, every pair of the input's numeric sensors is mined, text sensors
//!   skipped.

use arrow::datatypes::{DataType, Schema};

use crate::stage::StageError;

/// The first sensor column of a panel (after `object_id, label, split, t`).
pub const FIRST_SENSOR: usize = 4;

/// Parses one `"a,b"` entry into its two trimmed names; the message says what is wrong.
pub fn parse_pair(entry: &str) -> Result<(String, String), String> {
    let parts: Vec<&str> = entry.split(',').map(str::trim).collect();
    match parts.as_slice() {
        [a, b] if !a.is_empty() && !b.is_empty() && a != b => Ok((a.to_string(), b.to_string())),
        [a, b] if a == b && !a.is_empty() => {
            Err(format!("'{entry}' pairs sensor '{a}' with itself"))
        }
        _ => Err(format!("'{entry}' is not of the form \"a,b\" (two sensor names)")),
    }
}

/// Parses the entries of a `pairs` parameter named `param`: each by [`parse_pair`]; an empty
/// list is an error (leave the parameter out to mine every pair).
pub fn parse_pairs(param: &str, list: &[String]) -> Result<Vec<(String, String)>, StageError> {
    if list.is_empty() {
        return Err(StageError::InvalidArgument(format!(
            "parameter '{param}' is an empty list; leave it out to mine every pair"
        )));
    }
    list.iter()
        .map(|entry| {
            parse_pair(entry)
                .map_err(|m| StageError::InvalidArgument(format!("parameter '{param}': {m}")))
        })
        .collect()
}

/// A sensor column of the miner's input.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SensorColumn {
    /// Its column index in the input.
    pub column: usize,
    /// Its name.
    pub name: String,
    /// Whether it holds numbers (text sensors are discrete and cannot be mined).
    pub numeric: bool,
}

/// The pairs a miner mines over its input: sensor columns and pairs of them, a before b in
/// column order, each once.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SensorPairs {
    /// The input's sensor columns, in column order.
    pub sensors: Vec<SensorColumn>,
    /// The pairs, as indices into `sensors`, `(i, j)` with `i < j`, sorted.
    pub pairs: Vec<(usize, usize)>,
}

fn is_text(d: &DataType) -> bool {
    matches!(d, DataType::Utf8 | DataType::LargeUtf8 | DataType::Utf8View)
        || matches!(d, DataType::Dictionary(_, v) if is_text(v))
}

impl SensorPairs {
    /// The pairs of `schema`'s sensors (columns from [`FIRST_SENSOR`] on): every pair of numeric
    /// sensors, or the pairs of `restrict` ([`parse_pairs`]' output) in column order. An
    /// unknown or text sensor in `restrict` is an `InvalidArgument` naming it and `param`.
    pub fn resolve(
        schema: &Schema,
        param: &str,
        restrict: Option<&[(String, String)]>,
    ) -> Result<SensorPairs, StageError> {
        let sensors: Vec<SensorColumn> = schema
            .fields()
            .iter()
            .enumerate()
            .skip(FIRST_SENSOR)
            .map(|(column, f)| SensorColumn {
                column,
                name: f.name().clone(),
                numeric: !is_text(f.data_type()),
            })
            .collect();
        let mut pairs: Vec<(usize, usize)> = match restrict {
            None => {
                let numeric: Vec<usize> =
                    (0..sensors.len()).filter(|&i| sensors[i].numeric).collect();
                numeric
                    .iter()
                    .enumerate()
                    .flat_map(|(k, &i)| numeric[k + 1..].iter().map(move |&j| (i, j)))
                    .collect()
            }
            Some(restrict) => {
                let position = |name: &str| -> Result<usize, StageError> {
                    let i = sensors.iter().position(|s| s.name == name).ok_or_else(|| {
                        let known: Vec<&str> = sensors.iter().map(|s| s.name.as_str()).collect();
                        StageError::InvalidArgument(format!(
                            "parameter '{param}': unknown sensor '{name}' (sensors: {})",
                            known.join(", ")
                        ))
                    })?;
                    if !sensors[i].numeric {
                        return Err(StageError::InvalidArgument(format!(
                            "parameter '{param}': sensor '{name}' is discrete (text) here; put \
                             the normalise stage before the miner (it encodes discrete sensors \
                             as numbers)"
                        )));
                    }
                    Ok(i)
                };
                restrict
                    .iter()
                    .map(|(a, b)| {
                        let (i, j) = (position(a)?, position(b)?);
                        Ok((i.min(j), i.max(j)))
                    })
                    .collect::<Result<_, StageError>>()?
            }
        };
        pairs.sort_unstable();
        pairs.dedup();
        Ok(SensorPairs { sensors, pairs })
    }

    /// The names of pair `p`.
    pub fn names(&self, p: usize) -> (&str, &str) {
        let (i, j) = self.pairs[p];
        (&self.sensors[i].name, &self.sensors[j].name)
    }

    /// The text sensors of the input (none can be in a pair).
    pub fn text_sensors(&self) -> impl Iterator<Item = &SensorColumn> {
        self.sensors.iter().filter(|s| !s.numeric)
    }
}

#[cfg(test)]
mod tests {
    use arrow::datatypes::Field;

    use super::*;

    fn schema() -> Schema {
        let mut fields = vec![
            Field::new("object_id", DataType::Utf8, false),
            Field::new("label", DataType::Utf8, false),
            Field::new("split", DataType::Utf8, true),
            Field::new("t", DataType::Float64, false),
        ];
        for (name, ty) in [
            ("x", DataType::Float64),
            ("gripper", DataType::Utf8),
            ("y", DataType::Int64),
            ("z", DataType::Float64),
        ] {
            fields.push(Field::new(name, ty, true));
        }
        Schema::new(fields)
    }

    fn list(entries: &[&str]) -> Vec<String> {
        entries.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn entries_are_two_different_trimmed_names() {
        assert_eq!(parse_pair(" z , x "), Ok(("z".into(), "x".into())));
        for bad in ["x", "x,y,z", ",y", "x,", " , ", "", ","] {
            let e = parse_pair(bad).expect_err(bad);
            assert!(e.contains("not of the form"), "{bad}: {e}");
        }
        assert!(parse_pair("x, x").expect_err("itself").contains("with itself"));
        let e = parse_pairs("pairs", &[]).expect_err("empty list").to_string();
        assert!(e.contains("empty list"), "{e}");
        let e = parse_pairs("pairs", &list(&["x,y", "nope"])).expect_err("bad entry").to_string();
        assert!(e.starts_with("parameter 'pairs': 'nope'"), "{e}");
    }

    #[test]
    fn every_pair_of_numeric_sensors_in_column_order() {
        let p = SensorPairs::resolve(&schema(), "pairs", None).expect("resolves");
        let names: Vec<(&str, &str)> = (0..p.pairs.len()).map(|i| p.names(i)).collect();
        assert_eq!(names, [("x", "y"), ("x", "z"), ("y", "z")], "the text sensor is skipped");
        assert_eq!(p.text_sensors().map(|s| s.name.as_str()).collect::<Vec<_>>(), ["gripper"]);
        assert_eq!(p.sensors[2].column, 6);
    }

    #[test]
    fn restricted_pairs_are_put_in_column_order_once() {
        let r = parse_pairs("pairs", &list(&["z,x", "x, z", "y,x"])).expect("parses");
        let p = SensorPairs::resolve(&schema(), "pairs", Some(&r)).expect("resolves");
        let names: Vec<(&str, &str)> = (0..p.pairs.len()).map(|i| p.names(i)).collect();
        assert_eq!(names, [("x", "y"), ("x", "z")]);
    }

    #[test]
    fn unknown_and_text_sensors_are_refused_by_name() {
        let resolve = |entries: &[&str]| {
            let r = parse_pairs("pairs", &list(entries)).expect("parses");
            SensorPairs::resolve(&schema(), "pairs", Some(&r)).expect_err("refused").to_string()
        };
        let e = resolve(&["x,nope"]);
        assert!(e.contains("unknown sensor 'nope' (sensors: x, gripper, y, z)"), "{e}");
        assert!(resolve(&["t,x"]).contains("unknown sensor 't'"), "key columns are no sensors");
        let e = resolve(&["x,gripper"]);
        assert!(
            e.contains("sensor 'gripper' is discrete (text)") && e.contains("normalise"),
            "{e}"
        );
    }
}
