//! What a plugin says about itself: name, version, kind, the table kinds it reads and writes,
//! and its parameter schema — and the one validation of parameters against that schema, which
//! the host runs before a plugin sees them.

use std::fmt;

use arrow::datatypes::{DataType, Schema};
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

/// What a stage does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StageKind {
    /// Mines patterns (trends) from a panel.
    Miner,
    /// Drops or selects rows or pairs.
    Filter,
    /// Transforms a table (normalising, projecting).
    Transform,
    /// Learns to predict labels.
    Classifier,
}

impl StageKind {
    /// The kind's name.
    pub fn name(self) -> &'static str {
        match self {
            StageKind::Miner => "miner",
            StageKind::Filter => "filter",
            StageKind::Transform => "transform",
            StageKind::Classifier => "classifier",
        }
    }
}

impl fmt::Display for StageKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The kinds of table that flow between stages (DESIGN.md section 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TableKind {
    /// `object_id, label, split, t, <sensor…>`.
    Panel,
    /// `object_id, label, split, a, b, t, dfr` (the long layout), or `object_id, label, split,
    /// a, b, values` (the compact layout: [`crate::compact`]).
    Trends,
    /// `object_id, label, split, <feature…>`.
    Features,
    /// `object_id, label, split, predicted, <score per class…>`.
    Predictions,
}

/// The columns every table kind starts with.
const KEYS: [&str; 3] = ["object_id", "label", "split"];

impl TableKind {
    /// The kind's name.
    pub fn name(self) -> &'static str {
        match self {
            TableKind::Panel => "panel",
            TableKind::Trends => "trends",
            TableKind::Features => "features",
            TableKind::Predictions => "predictions",
        }
    }

    /// Checks that `schema` is a table of this kind; the message says what does not match.
    pub fn check_schema(self, schema: &Schema) -> Result<(), String> {
        let fields = schema.fields();
        let expect =
            |i: usize, name: &str, ok: &dyn Fn(&DataType) -> bool, ty: &str| match fields.get(i) {
                Some(f) if f.name() == name && ok(f.data_type()) => Ok(()),
                Some(f) => Err(format!(
                    "column {} is '{}' of type {}, but a {} table has '{name}' ({ty}) there",
                    i + 1,
                    f.name(),
                    f.data_type(),
                    self.name()
                )),
                None => Err(format!(
                    "the table has {} columns; a {} table has '{name}' ({ty}) as column {}",
                    fields.len(),
                    self.name(),
                    i + 1
                )),
            };
        let text =
            |d: &DataType| matches!(d, DataType::Utf8 | DataType::LargeUtf8 | DataType::Utf8View);
        let float = |d: &DataType| matches!(d, DataType::Float64 | DataType::Float32);
        let int = |d: &DataType| d.is_integer();
        let sensor = |d: &DataType| text(d) || d.is_numeric();
        for (i, key) in KEYS.iter().enumerate() {
            expect(i, key, &text, "text")?;
        }
        let values_from = |from: usize, ok: &dyn Fn(&DataType) -> bool, what: &str| {
            if fields.len() <= from {
                return Err(format!("a {} table needs at least one {what} column", self.name()));
            }
            for f in &fields[from..] {
                if !ok(f.data_type()) {
                    return Err(format!(
                        "column '{}' has type {}, but the {what} columns of a {} table are {}",
                        f.name(),
                        f.data_type(),
                        self.name(),
                        if what == "sensor" { "numbers or text" } else { "floats" }
                    ));
                }
            }
            Ok(())
        };
        match self {
            TableKind::Panel => {
                expect(3, "t", &|d: &DataType| d.is_numeric(), "number")?;
                values_from(4, &sensor, "sensor")
            }
            TableKind::Trends => {
                expect(3, "a", &text, "text")?;
                expect(4, "b", &text, "text")?;
                // The compact layout (crate::compact): one row per (object, pair).
                if fields.get(5).is_some_and(|f| f.name() == crate::compact::VALUES_COLUMN) {
                    expect(
                        5,
                        crate::compact::VALUES_COLUMN,
                        &crate::compact::is_values_type,
                        "list of floats",
                    )?;
                    if fields.len() > 6 {
                        return Err(format!(
                            "a compact trends table has 6 columns, this one has {} (extra: '{}')",
                            fields.len(),
                            fields[6].name()
                        ));
                    }
                    return Ok(());
                }
                expect(5, "t", &int, "integer")?;
                expect(6, "dfr", &float, "float")?;
                if fields.len() > 7 {
                    return Err(format!(
                        "a trends table has 7 columns, this one has {} (extra: '{}')",
                        fields.len(),
                        fields[7].name()
                    ));
                }
                Ok(())
            }
            TableKind::Features => values_from(3, &float, "feature"),
            TableKind::Predictions => {
                expect(3, "predicted", &text, "text")?;
                values_from(4, &float, "score")
            }
        }
    }
}

/// The schema of a features table: `object_id, label, split`, then one nullable `Float64`
/// column per feature name, in order.
pub fn features_schema(names: &[String]) -> arrow::datatypes::SchemaRef {
    use arrow::datatypes::Field;
    let mut fields = vec![
        Field::new("object_id", DataType::Utf8, false),
        Field::new("label", DataType::Utf8, false),
        Field::new("split", DataType::Utf8, true),
    ];
    fields.extend(names.iter().map(|n| Field::new(n, DataType::Float64, true)));
    std::sync::Arc::new(Schema::new(fields))
}

/// The schema of a trends table, as every miner writes it: `object_id, label, split, a, b, t,
/// dfr` (t 1-based, dfr nullable), tagged `dfr.table = trends` (docs/plugins.md, "The trends
/// layout").
pub fn trends_schema() -> arrow::datatypes::SchemaRef {
    use arrow::datatypes::Field;
    let mut fields = trend_key_fields();
    fields.push(Field::new("t", DataType::Int64, false));
    fields.push(Field::new("dfr", DataType::Float64, true));
    let metadata =
        std::collections::HashMap::from([("dfr.table".to_string(), "trends".to_string())]);
    std::sync::Arc::new(Schema::new(fields).with_metadata(metadata))
}

/// The columns that say whose trend a row is, first in both trends layouts (long and compact):
/// `object_id, label, split, a, b`.
pub(crate) fn trend_key_fields() -> Vec<arrow::datatypes::Field> {
    use arrow::datatypes::Field;
    vec![
        Field::new("object_id", DataType::Utf8, false),
        Field::new("label", DataType::Utf8, false),
        Field::new("split", DataType::Utf8, true),
        Field::new("a", DataType::Utf8, false),
        Field::new("b", DataType::Utf8, false),
    ]
}

impl fmt::Display for TableKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The type of a parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ParamType {
    /// A real number.
    Float,
    /// A whole number.
    Int,
    /// `true` or `false`.
    Bool,
    /// Text, optionally one of `choices`.
    String,
    /// A list of texts (for example sensor pairs `"a,b"`).
    List,
}

/// One parameter a plugin takes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParamSpec {
    /// Its name.
    pub name: String,
    /// Its type.
    #[serde(rename = "type")]
    pub ty: ParamType,
    /// Its default value (null: none, the parameter is optional and absent by default).
    #[serde(default)]
    pub default: Value,
    /// Smallest allowed value (numbers).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min: Option<f64>,
    /// Largest allowed value (numbers).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max: Option<f64>,
    /// Allowed values (strings).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub choices: Vec<String>,
    /// What it means.
    #[serde(default)]
    pub description: String,
}

impl ParamSpec {
    /// A parameter of a type with a default.
    pub fn new(name: &str, ty: ParamType, default: Value, description: &str) -> Self {
        ParamSpec {
            name: name.to_string(),
            ty,
            default,
            min: None,
            max: None,
            choices: Vec::new(),
            description: description.to_string(),
        }
    }

    /// With an inclusive range.
    pub fn range(mut self, min: Option<f64>, max: Option<f64>) -> Self {
        self.min = min;
        self.max = max;
        self
    }

    /// With allowed values.
    pub fn choices(mut self, choices: &[&str]) -> Self {
        self.choices = choices.iter().map(|c| c.to_string()).collect();
        self
    }

    /// Checks one value against this spec; the message names the parameter.
    pub fn check(&self, value: &Value) -> Result<(), String> {
        let name = &self.name;
        let type_ok = match self.ty {
            ParamType::Float => value.is_number(),
            ParamType::Int => value.is_i64() || value.is_u64(),
            ParamType::Bool => value.is_boolean(),
            ParamType::String => value.is_string(),
            ParamType::List => value.as_array().is_some_and(|a| a.iter().all(Value::is_string)),
        };
        if !type_ok {
            let ty = serde_json::to_value(self.ty).unwrap_or(Value::Null);
            return Err(format!("parameter '{name}' must be of type {ty}, got {value}"));
        }
        if let Some(x) = value.as_f64() {
            if let Some(min) = self.min
                && x < min
            {
                return Err(format!("parameter '{name}' is {x}, below its minimum {min}"));
            }
            if let Some(max) = self.max
                && x > max
            {
                return Err(format!("parameter '{name}' is {x}, above its maximum {max}"));
            }
        }
        if let Some(s) = value.as_str()
            && !self.choices.is_empty()
            && !self.choices.iter().any(|c| c == s)
        {
            return Err(format!(
                "parameter '{name}' is '{s}'; it must be one of {}",
                self.choices.join(", ")
            ));
        }
        Ok(())
    }
}

/// Everything a plugin says about itself; serialised as the JSON the entry table returns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PluginMetadata {
    /// The ABI version the plugin was built for.
    pub abi_version: u32,
    /// The stage's name, by which pipelines name it.
    pub name: String,
    /// Its version (semver).
    pub version: String,
    /// What it does.
    pub kind: StageKind,
    /// One line on what it is for.
    pub description: String,
    /// The table kind it reads.
    pub input: TableKind,
    /// The table kind it writes.
    pub output: TableKind,
    /// Whether it learns state from training rows (`fit`) before `apply`.
    pub fitted: bool,
    /// Its parameters.
    pub parameters: Vec<ParamSpec>,
}

/// The value column of a miner that does not name one.
pub const DEFAULT_VALUE_COLUMN: &str = "dfr";

/// The key of the metadata JSON by which a miner names its value column: what the values of
/// its trends are called, the label of counts, tables and plots (`lagdiff`, `corr`). Optional;
/// without it the name is [`DEFAULT_VALUE_COLUMN`]. The trends table's column keeps the name
/// `dfr` whatever it says (docs/plugins.md, "The trends layout"). A Rust stage sets it with
/// [`Stage::value_column`](crate::Stage::value_column); the SDK adds it to the JSON.
pub const VALUE_COLUMN_KEY: &str = "value_column";

/// The value column named by a plugin's metadata JSON ([`VALUE_COLUMN_KEY`], default `dfr`).
pub fn value_column(metadata_json: &Value) -> &str {
    metadata_json.get(VALUE_COLUMN_KEY).and_then(Value::as_str).unwrap_or(DEFAULT_VALUE_COLUMN)
}

/// Checks a value column's name: non-empty letters, digits, `_` or `-`.
pub fn check_value_column(name: &str) -> Result<(), String> {
    let ok = !name.is_empty()
        && name.chars().all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-'));
    if ok {
        Ok(())
    } else {
        Err(format!("value_column '{name}' must be non-empty letters, digits, '_' or '-'"))
    }
}

impl PluginMetadata {
    /// Checks the metadata itself: a usable name, a version, unique parameters whose defaults
    /// satisfy their own specs.
    pub fn check(&self) -> Result<(), String> {
        let name_ok = !self.name.is_empty()
            && self.name.chars().all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-'));
        if !name_ok {
            return Err(format!(
                "plugin name '{}' must be non-empty letters, digits, '_' or '-'",
                self.name
            ));
        }
        if self.version.trim().is_empty() {
            return Err(format!("plugin '{}' has no version", self.name));
        }
        for (i, p) in self.parameters.iter().enumerate() {
            if self.parameters[..i].iter().any(|q| q.name == p.name) {
                return Err(format!("parameter '{}' is declared twice", p.name));
            }
            if !p.default.is_null() {
                p.check(&p.default).map_err(|e| format!("default of {e}"))?;
            }
            if let (Some(min), Some(max)) = (p.min, p.max)
                && min > max
            {
                return Err(format!("parameter '{}' has min {min} above max {max}", p.name));
            }
        }
        Ok(())
    }

    /// The parameters a stage runs with: `given` checked against the schema (an unknown name,
    /// a wrong type or a value out of range is an error naming it), with defaults filled in.
    pub fn resolve_params(&self, given: &Map<String, Value>) -> Result<Map<String, Value>, String> {
        resolve(&self.name, &self.parameters, given)
    }
}

/// The one check of parameters against a schema (see [`PluginMetadata::resolve_params`]);
/// `plugin` names the plugin in messages.
pub fn resolve(
    plugin: &str,
    specs: &[ParamSpec],
    given: &Map<String, Value>,
) -> Result<Map<String, Value>, String> {
    for name in given.keys() {
        if !specs.iter().any(|p| &p.name == name) {
            let known: Vec<&str> = specs.iter().map(|p| p.name.as_str()).collect();
            return Err(format!(
                "plugin '{plugin}' has no parameter '{name}' (parameters: {})",
                if known.is_empty() { "none".to_string() } else { known.join(", ") }
            ));
        }
    }
    let mut resolved = Map::new();
    for p in specs {
        match given.get(&p.name) {
            Some(v) => {
                p.check(v).map_err(|e| format!("plugin '{plugin}': {e}"))?;
                resolved.insert(p.name.clone(), v.clone());
            }
            None if !p.default.is_null() => {
                resolved.insert(p.name.clone(), p.default.clone());
            }
            None => {}
        }
    }
    Ok(resolved)
}

#[cfg(test)]
mod tests {
    use arrow::datatypes::Field;
    use serde_json::json;

    use super::*;

    fn meta() -> PluginMetadata {
        PluginMetadata {
            abi_version: crate::abi::ABI_VERSION,
            name: "dfr".into(),
            version: "1.0.0".into(),
            kind: StageKind::Miner,
            description: "d".into(),
            input: TableKind::Panel,
            output: TableKind::Trends,
            fitted: false,
            parameters: vec![
                ParamSpec::new("epsilon", ParamType::Float, json!(0.01), "").range(Some(0.0), None),
                ParamSpec::new("mode", ParamType::String, json!("a"), "").choices(&["a", "b"]),
                ParamSpec::new("pairs", ParamType::List, Value::Null, ""),
            ],
        }
    }

    #[test]
    fn parameters_are_checked_and_defaulted() {
        let m = meta();
        m.check().expect("valid metadata");
        let r = m.resolve_params(&Map::new()).expect("defaults");
        assert_eq!(r.get("epsilon"), Some(&json!(0.01)));
        assert!(!r.contains_key("pairs"));
        let bad = |v: Value| m.resolve_params(v.as_object().expect("object")).expect_err("bad");
        assert!(bad(json!({"epsilon": -1})).contains("below its minimum"));
        assert!(bad(json!({"epsilon": "x"})).contains("type"));
        assert!(bad(json!({"mode": "c"})).contains("one of a, b"));
        assert!(bad(json!({"nope": 1})).contains("no parameter 'nope'"));
    }

    #[test]
    fn kinds_check_schemas() {
        let s = |cols: &[(&str, DataType)]| {
            Schema::new(
                cols.iter().map(|(n, t)| Field::new(*n, t.clone(), true)).collect::<Vec<_>>(),
            )
        };
        let keys =
            [("object_id", DataType::Utf8), ("label", DataType::Utf8), ("split", DataType::Utf8)];
        let mut trends = keys.to_vec();
        trends.extend([
            ("a", DataType::Utf8),
            ("b", DataType::Utf8),
            ("t", DataType::Int64),
            ("dfr", DataType::Float64),
        ]);
        TableKind::Trends.check_schema(&s(&trends)).expect("trends");
        TableKind::Trends
            .check_schema(&crate::compact::compact_trends_schema())
            .expect("the compact layout");
        let mut compact = trends[..5].to_vec();
        compact.push(("values", DataType::Float64));
        let e = TableKind::Trends.check_schema(&s(&compact)).expect_err("values not a list");
        assert!(e.contains("list of floats"), "{e}");
        compact[5].1 = crate::compact::values_type();
        TableKind::Trends.check_schema(&s(&compact)).expect("a list of Float64");
        compact.push(("t", DataType::Int64));
        assert!(TableKind::Trends.check_schema(&s(&compact)).is_err(), "6 columns exactly");
        assert!(TableKind::Panel.check_schema(&s(&trends)).is_err());
        let mut wrong = trends.clone();
        wrong[6].1 = DataType::Utf8;
        let e = TableKind::Trends.check_schema(&s(&wrong)).expect_err("wrong type");
        assert!(e.contains("'dfr'"), "{e}");
        let mut features = keys.to_vec();
        features.push(("f", DataType::Float64));
        TableKind::Features.check_schema(&s(&features)).expect("features");
    }
}
