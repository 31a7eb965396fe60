//! Bad input: a clear error naming the file and line (or object), a non-zero exit, and nothing
//! written — the workspace is byte for byte as before, whether it existed or not.

use std::sync::Arc;

use arrow::array::{Array, ArrayRef, AsArray, BooleanArray, Float64Array, Int64Array, StringArray};
use arrow::datatypes::{Field, Float64Type, Schema};
use arrow::record_batch::RecordBatch;
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde_json::Value;

use crate::util::{TestDir, assert_unchanged, plugin_build_dir};

/// Imports `contents` as `name` into a fresh workspace and into one holding a dataset; both
/// must fail with every `expected` fragment in the message and leave the workspace unchanged.
fn refused(name: &str, contents: &[u8], expected: &[&str]) {
    let t = TestDir::new();
    let file = t.write(name, contents);

    let err = t.dfr().args(["import"]).arg(&file).fails();
    for fragment in expected {
        assert!(err.contains(fragment), "message lacks {fragment:?}:\n{err}");
    }
    assert!(!t.workspace().exists(), "a failed import into no workspace must not create one");

    let good = t.write("good.csv", "object_id,label,t,v\n1,x,0,1\n1,x,1,2\n");
    t.dfr().args(["import"]).arg(&good).ok();
    let before = t.snapshot();
    let err = t.dfr().args(["import", "--name", "other"]).arg(&file).fails();
    for fragment in expected {
        assert!(err.contains(fragment), "message lacks {fragment:?}:\n{err}");
    }
    assert_unchanged(&before, &t.snapshot(), "a failed import must leave the workspace as it was");
}

#[test]
fn wrong_column_count() {
    refused(
        "ragged.csv",
        b"object_id,label,t,a,b\n1,x,0,1,2\n1,x,1,1\n",
        &["ragged.csv:3", "expected 5 fields", "found 4"],
    );
}

#[test]
fn non_numeric_value_in_numeric_column() {
    refused(
        "text.csv",
        b"object_id,label,t,a\n1,x,0,1.5\n1,x,1,2.5\n2,y,0,oops\n",
        &["text.csv:4", "'oops'", "--discrete a"],
    );
}

#[test]
fn non_numeric_time() {
    refused("time.csv", b"object_id,label,t,a\n1,x,zero,1\n", &["time.csv:2", "'zero'"]);
}

#[test]
fn empty_object() {
    refused(
        "empty.csv",
        b"object_id,label,t,a,b\n1,x,0,1,2\n2,y,0,,\n2,y,1,NaN,\n",
        &["empty.csv:3", "object '2' is empty"],
    );
}

#[test]
fn missing_label() {
    refused(
        "nolabel.csv",
        b"object_id,label,t,a\n1,x,0,1\n2,,0,1\n",
        &["nolabel.csv:3", "empty label"],
    );
}

#[test]
fn duplicate_object_and_time() {
    refused(
        "dup.csv",
        b"object_id,label,t,a\n1,x,0,1\n1,x,1,2\n1,x,1,3\n",
        &["dup.csv:4", "two readings at t = 1", "line 3"],
    );
}

#[test]
fn infinite_value() {
    refused("inf.csv", b"object_id,label,t,a\n1,x,0,-inf\n", &["inf.csv:2", "not a finite number"]);
}

#[test]
fn empty_file() {
    refused("nothing.csv", b"", &["nothing.csv", "empty"]);
}

#[test]
fn truncated_parquet() {
    let t = TestDir::new();
    let good = t.write("good.csv", "object_id,label,t,v\n1,x,0,1\n1,x,1,2\n2,y,0,4\n");
    t.dfr().args(["import"]).arg(&good).ok();
    let show = t.dfr().args(["show", "good", "--json"]).json();
    let stored =
        std::fs::read(t.workspace().join(show["file"].as_str().expect("file"))).expect("read");
    refused(
        "cut.parquet",
        &stored[..stored.len() * 2 / 3],
        &["cut.parquet", "not a readable Parquet file"],
    );
}

#[test]
fn broken_ts_header() {
    refused(
        "broken.ts",
        b"@problemName Broken\n@timeStamps false\n@univariate true\n@classLabel true\n@data\n1,2,3:a\n",
        &["broken.ts:4"],
    );
    refused(
        "nodata.ts",
        b"@problemName Broken\n@timeStamps false\n@classLabel true a b\n1,2,3:a\n",
        &["nodata.ts:4"],
    );
}

#[test]
fn bad_dataset_name() {
    let t = TestDir::new();
    let good = t.write("good.csv", "object_id,label,t,v\n1,x,0,1\n");
    let err = t.dfr().args(["import", "--name", "../escape"]).arg(&good).fails();
    assert!(err.contains("'../escape'"), "{err}");
    assert!(!t.workspace().exists());
}

#[test]
fn unknown_format() {
    let t = TestDir::new();
    let f = t.write("data.xyz", "whatever");
    let err = t.dfr().args(["import"]).arg(&f).fails();
    assert!(err.contains("data.xyz") && err.contains("--format"), "{err}");
    let missing = t.path().join("absent.csv");
    let err = t.dfr().args(["import"]).arg(&missing).fails();
    assert!(err.contains("absent.csv"), "{err}");
    assert!(!t.workspace().exists());
}

// ---------------------------------------------------------------------------------------------
// Every importer, every kind of bad input. The rules (docs/formats.md, "Bad input"): a problem
// is refused naming the file and the line (the row for Parquet); a non-finite reading is
// refused, except NaN, which is a missing reading; any finite double is a reading, however
// large; objects may have different lengths, rows (and dimensions) may not have different
// widths.
// ---------------------------------------------------------------------------------------------

/// Imports `contents` as `name` into a fresh workspace, which must succeed; returns the test
/// folder and `dfr show NAME --json` of the dataset (named after the file).
fn accepted(name: &str, contents: &[u8]) -> (TestDir, Value) {
    let t = TestDir::new();
    let file = t.write(name, contents);
    t.dfr().args(["import"]).arg(&file).ok();
    let dataset = name.rsplit_once('.').map_or(name, |(stem, _)| stem);
    let show = t.dfr().args(["show", dataset, "--json"]).json();
    (t, show)
}

/// The stored readings of sensor `column` of the dataset `show` describes, in stored order
/// (objects in file order, each by time); `None` is a missing reading.
fn stored(t: &TestDir, show: &Value, column: &str) -> Vec<Option<f64>> {
    let file = t.workspace().join(show["file"].as_str().expect("the dataset's file"));
    let reader = ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(file).expect("open"))
        .expect("a Parquet file")
        .build()
        .expect("a reader");
    let mut values = Vec::new();
    for batch in reader {
        let batch = batch.expect("a batch");
        let array = batch.column_by_name(column).unwrap_or_else(|| panic!("no column {column}"));
        let array = array.as_primitive::<Float64Type>();
        values.extend((0..array.len()).map(|i| array.is_valid(i).then(|| array.value(i))));
    }
    values
}

/// A Parquet file of the given columns, as bytes.
fn parquet_bytes(columns: Vec<(&str, ArrayRef)>) -> Vec<u8> {
    let fields: Vec<Field> =
        columns.iter().map(|(name, a)| Field::new(*name, a.data_type().clone(), true)).collect();
    let schema = Arc::new(Schema::new(fields));
    let batch = RecordBatch::try_new(schema.clone(), columns.into_iter().map(|(_, a)| a).collect())
        .expect("a batch");
    let mut writer = ArrowWriter::try_new(Vec::new(), schema, None).expect("a writer");
    writer.write(&batch).expect("write");
    writer.into_inner().expect("close")
}

/// A long-layout Parquet file: objects `ids`, labels `labels`, times `t` and one continuous
/// sensor `v`.
fn long_parquet(ids: &[&str], labels: &[&str], t: &[f64], v: &[Option<f64>]) -> Vec<u8> {
    parquet_bytes(vec![
        ("object_id", Arc::new(StringArray::from(ids.to_vec())) as ArrayRef),
        ("label", Arc::new(StringArray::from(labels.to_vec()))),
        ("t", Arc::new(Float64Array::from(t.to_vec()))),
        ("v", Arc::new(Float64Array::from(v.to_vec()))),
    ])
}

/// A number too large for a double, written out in 400 digits.
fn digits_400() -> String {
    format!("1{}", "0".repeat(399))
}

/// A number with 400 significant digits that a double holds (rounded): 0.333….
fn long_fraction() -> String {
    format!("0.{}", "3".repeat(400))
}

// --- long CSV --------------------------------------------------------------------------------

#[test]
fn csv_truncated_mid_row() {
    refused(
        "cut.csv",
        b"object_id,label,t,a,b\n1,x,0,1,2\n1,x,1,1,2\n2,y,0,3",
        &["cut.csv:4", "expected 5 fields", "found 4"],
    );
}

#[test]
fn csv_header_only_or_blank() {
    refused("header.csv", b"object_id,label,t,a\n", &["header.csv", "no data rows"]);
    refused("blank.csv", b"\n  \n\n", &["blank.csv:1", "empty: no header"]);
}

#[test]
fn csv_malformed_bytes_and_quotes() {
    refused(
        "bytes.csv",
        b"object_id,label,t,a\n1,x,0,1\n1,x,1,\xff\xfe\n",
        &["bytes.csv:3", "UTF-8"],
    );
    // An unterminated quote swallows the rest of the file into one field.
    refused(
        "quote.csv",
        b"object_id,label,t,a\n1,x,0,1\n1,x,1,\"2\n1,x,2,3\n",
        &["quote.csv:3", "'a'", "not a number"],
    );
    refused(
        "header.csv",
        b"object_id,label,t,a,a\n1,x,0,1,2\n",
        &["header.csv:1", "names column 'a' twice"],
    );
}

#[test]
fn csv_nan_is_a_missing_reading() {
    let (t, show) = accepted(
        "nan.csv",
        b"object_id,label,t,a,b\n1,x,0,NaN,1\n1,x,1,nan,2\n1,x,2,-NaN,3\n1,x,3,,4\n1,x,4,5,5\n",
    );
    assert_eq!(stored(&t, &show, "a"), [None, None, None, None, Some(5.0)]);
    assert_eq!(show["readings"], 5, "a missing reading keeps its row: {show}");
}

#[test]
fn csv_infinite_time_and_nan_time() {
    refused("tinf.csv", b"object_id,label,t,a\n1,x,0,1\n1,x,inf,2\n", &["tinf.csv:3", "time t"]);
    refused("tnan.csv", b"object_id,label,t,a\n1,x,NaN,1\n", &["tnan.csv:2", "time t"]);
}

#[test]
fn csv_huge_values() {
    let text = format!(
        "object_id,label,t,a\n1,x,0,1e308\n1,x,1,-1.7976931348623157e308\n1,x,2,{}\n1,x,3,1e-400\n",
        long_fraction()
    );
    let (t, show) = accepted("huge.csv", text.as_bytes());
    assert_eq!(
        stored(&t, &show, "a"),
        [Some(1e308), Some(-f64::MAX), Some(1.0 / 3.0), Some(0.0)],
        "finite numbers are kept exactly as a double reads them"
    );
    refused("e400.csv", b"object_id,label,t,a\n1,x,0,1\n1,x,1,1e400\n", &["e400.csv:3", "'1e400'"]);
    let text = format!("object_id,label,t,a\n1,x,0,{}\n", digits_400());
    refused("digits.csv", text.as_bytes(), &["digits.csv:2", "not a finite number"]);
    refused("tbig.csv", b"object_id,label,t,a\n1,x,1e400,1\n", &["tbig.csv:2", "time t"]);
}

// --- Parquet ---------------------------------------------------------------------------------

#[test]
fn parquet_malformed() {
    refused(
        "junk.parquet",
        b"PAR1 this is not a parquet file PAR1",
        &["junk.parquet", "not a readable Parquet file"],
    );
    let text = parquet_bytes(vec![
        ("object_id", Arc::new(StringArray::from(vec!["1"])) as ArrayRef),
        ("label", Arc::new(StringArray::from(vec!["x"]))),
        ("t", Arc::new(Float64Array::from(vec![0.0]))),
        ("on", Arc::new(BooleanArray::from(vec![true]))),
    ]);
    refused("bool.parquet", &text, &["bool.parquet", "sensor column 'on' has type Boolean"]);
    let nolabel = parquet_bytes(vec![
        ("object_id", Arc::new(StringArray::from(vec!["1"])) as ArrayRef),
        ("t", Arc::new(Float64Array::from(vec![0.0]))),
        ("v", Arc::new(Float64Array::from(vec![1.0]))),
    ]);
    refused("nolabel.parquet", &nolabel, &["nolabel.parquet", "no column 'label'"]);
    let twice = parquet_bytes(vec![
        ("object_id", Arc::new(StringArray::from(vec!["1"])) as ArrayRef),
        ("label", Arc::new(StringArray::from(vec!["x"]))),
        ("t", Arc::new(Float64Array::from(vec![0.0]))),
        ("v", Arc::new(Float64Array::from(vec![1.0]))),
        ("v", Arc::new(Float64Array::from(vec![2.0]))),
    ]);
    refused("twice.parquet", &twice, &["twice.parquet", "column 'v' twice"]);
    let bad = long_parquet(&["1", "1"], &["x", "y"], &[0.0, 1.0], &[Some(1.0), Some(2.0)]);
    refused("relabel.parquet", &bad, &["relabel.parquet", "row 2", "label 'y'"]);
}

#[test]
fn parquet_empty() {
    refused("zero.parquet", b"", &["zero.parquet", "is empty"]);
    let empty = long_parquet(&[], &[], &[], &[]);
    refused("norows.parquet", &empty, &["norows.parquet", "no data rows"]);
}

#[test]
fn parquet_ragged_objects() {
    // Parquet rows cannot differ in width; what can go wrong is the objects' rows: one object
    // spread over the file, or an object without a single reading.
    let spread = long_parquet(
        &["a", "b", "a"],
        &["x", "x", "x"],
        &[0.0, 0.0, 1.0],
        &[Some(1.0), Some(2.0), Some(3.0)],
    );
    refused("spread.parquet", &spread, &["spread.parquet", "row 3", "object 'a' appears again"]);
    let empty = long_parquet(
        &["a", "b", "b"],
        &["x", "y", "y"],
        &[0.0, 0.0, 1.0],
        &[Some(1.0), None, Some(f64::NAN)],
    );
    refused("hollow.parquet", &empty, &["hollow.parquet", "row 2", "object 'b' is empty"]);
}

#[test]
fn parquet_nan_and_inf() {
    let nan = long_parquet(
        &["a", "a", "a"],
        &["x", "x", "x"],
        &[0.0, 1.0, 2.0],
        &[Some(f64::NAN), None, Some(1.5)],
    );
    let (t, show) = accepted("nan.parquet", &nan);
    assert_eq!(stored(&t, &show, "v"), [None, None, Some(1.5)]);
    let inf =
        long_parquet(&["a", "a"], &["x", "x"], &[0.0, 1.0], &[Some(1.0), Some(f64::INFINITY)]);
    refused("inf.parquet", &inf, &["inf.parquet", "row 2", "sensor 'v' holds an infinite value"]);
    let ninf = long_parquet(&["a"], &["x"], &[0.0], &[Some(f64::NEG_INFINITY)]);
    refused("ninf.parquet", &ninf, &["ninf.parquet", "row 1", "infinite"]);
    let tinf = long_parquet(&["a", "a"], &["x", "x"], &[0.0, f64::INFINITY], &[Some(1.0), None]);
    refused("tinf.parquet", &tinf, &["tinf.parquet", "row 2", "time t"]);
}

#[test]
fn parquet_huge_values() {
    // A double column cannot hold 1e400 (it would be +inf, refused above); the extremes it can
    // hold are kept exactly, and so are the largest integers (as the nearest double).
    let huge = parquet_bytes(vec![
        ("object_id", Arc::new(Int64Array::from(vec![i64::MAX, i64::MAX, i64::MIN])) as ArrayRef),
        ("label", Arc::new(StringArray::from(vec!["x", "x", "y"]))),
        ("t", Arc::new(Int64Array::from(vec![0, i64::MAX, i64::MIN]))),
        ("v", Arc::new(Float64Array::from(vec![f64::MAX, -f64::MAX, f64::MIN_POSITIVE]))),
        ("n", Arc::new(Int64Array::from(vec![i64::MAX, i64::MIN, 0]))),
    ]);
    let (t, show) = accepted("huge.parquet", &huge);
    assert_eq!(stored(&t, &show, "v"), [Some(f64::MAX), Some(-f64::MAX), Some(f64::MIN_POSITIVE)]);
    assert_eq!(stored(&t, &show, "n"), [Some(i64::MAX as f64), Some(i64::MIN as f64), Some(0.0)]);
}

// --- UEA/UCR .ts -----------------------------------------------------------------------------

/// A `.ts` header for two-dimensional objects of classes `a` and `b`.
const TS_HEAD: &str = "@problemName x\n@univariate false\n@classLabel true a b\n@data\n";

#[test]
fn ts_malformed_data_lines() {
    let text = format!("{TS_HEAD}1,2:3,4:a\n1,two:3,4:b\n");
    refused("value.ts", text.as_bytes(), &["value.ts:6", "dimension 0, value 2", "'two'"]);
    let text = format!("{TS_HEAD}1,2:3,4:a\n1,2:3,4:c\n");
    refused("label.ts", text.as_bytes(), &["label.ts:6", "class value 'c'"]);
    let text = format!("{TS_HEAD}1,2,3,4\n");
    refused("nocolon.ts", text.as_bytes(), &["nocolon.ts:5", "found no ':'"]);
    refused("binary.ts", b"@classLabel true a\n@data\n1,\xff:a\n", &["binary.ts:3", "UTF-8"]);
}

#[test]
fn ts_truncated() {
    let text = format!("{TS_HEAD}1,2:3,4:a\n1,2:3,");
    refused("cut.ts", text.as_bytes(), &["cut.ts:6", "class value '3,'"]);
    refused("cuthead.ts", b"@problemName x\n@classLabel true a b\n@da", &["cuthead.ts:3", "'@da'"]);
    refused(
        "nodata.ts",
        b"@problemName x\n@classLabel true a b\n",
        &["nodata.ts:2", "without an @data line"],
    );
}

#[test]
fn ts_empty() {
    refused("zero.ts", b"", &["zero.ts", "is empty"]);
    let text = format!("{TS_HEAD}\n# no objects\n");
    refused("header.ts", text.as_bytes(), &["header.ts:4", "no data lines after @data"]);
    let text = format!("{TS_HEAD}1,2:3,4:a\n::b\n");
    refused("void.ts", text.as_bytes(), &["void.ts:6", "no readings"]);
    let text = format!("{TS_HEAD}1,2:3,4:a\n?,?:NaN:b\n");
    refused("missing.ts", text.as_bytes(), &["missing.ts:6", "every value is missing"]);
}

#[test]
fn ts_ragged() {
    let text = format!("{TS_HEAD}1,2:3,4:a\n1,2:3,4:5,6:b\n");
    refused("dims.ts", text.as_bytes(), &["dims.ts:6", "expected 2 dimensions", "found 3"]);
    refused(
        "length.ts",
        b"@equalLength true\n@seriesLength 3\n@classLabel true a\n@data\n1,2,3:4,5:a\n",
        &["length.ts:5", "dimension 1 has 2 readings", "needs 3"],
    );
}

#[test]
fn ts_nan_and_inf() {
    let text = format!("{TS_HEAD}NaN,?,-nan,1:1,2,3,4:a\n1,2:3,4:b\n");
    let (t, show) = accepted("nan.ts", text.as_bytes());
    assert_eq!(stored(&t, &show, "dim_0"), [None, None, None, Some(1.0), Some(1.0), Some(2.0)]);
    let text = format!("{TS_HEAD}1,2:3,4:a\n1,2:-inf,4:b\n");
    refused("inf.ts", text.as_bytes(), &["inf.ts:6", "'-inf' is infinite"]);
    let text = format!("{TS_HEAD}1,Infinity:3,4:a\n");
    refused("infinity.ts", text.as_bytes(), &["infinity.ts:5", "'Infinity' is infinite"]);
}

#[test]
fn ts_huge_values() {
    let text = format!("{TS_HEAD}1e308,-1.7976931348623157e308:{},1e-400:a\n", long_fraction());
    let (t, show) = accepted("huge.ts", text.as_bytes());
    assert_eq!(stored(&t, &show, "dim_0"), [Some(1e308), Some(-f64::MAX)]);
    assert_eq!(stored(&t, &show, "dim_1"), [Some(1.0 / 3.0), Some(0.0)]);
    let text = format!("{TS_HEAD}1,2:1e400,4:a\n");
    refused("e400.ts", text.as_bytes(), &["e400.ts:5", "'1e400' is infinite", "largest double"]);
    let text = format!("{TS_HEAD}1,2:3,{}:a\n", digits_400());
    refused(
        "digits.ts",
        text.as_bytes(),
        &["digits.ts:5", "dimension 1, value 2", "largest double"],
    );
}

// --- Weka ARFF -------------------------------------------------------------------------------

/// A flat (univariate) ARFF header: three time points and a class.
const ARFF_FLAT: &str = "@relation x\n@attribute t0 numeric\n@attribute t1 numeric\n\
                         @attribute t2 numeric\n@attribute class {a,b}\n@data\n";
/// A relational (multivariate) ARFF header: two time points per dimension and a class.
const ARFF_REL: &str = "@relation x\n@attribute rel relational\n@attribute t0 numeric\n\
                        @attribute t1 numeric\n@end rel\n@attribute class {a,b}\n@data\n";

#[test]
fn arff_malformed() {
    let text = format!("{ARFF_FLAT}1,2,3,a\n1,x,3,b\n");
    refused("value.arff", text.as_bytes(), &["value.arff:8", "attribute 't1'", "'x'"]);
    let text = format!("{ARFF_FLAT}{{0 1, 3 a}}\n");
    refused("sparse.arff", text.as_bytes(), &["sparse.arff:7", "sparse rows"]);
    refused(
        "string.arff",
        b"@relation x\n@attribute name string\n@attribute class {a}\n@data\n'n',a\n",
        &["string.arff:2", "attribute 'name' is string"],
    );
    refused(
        "keyword.arff",
        b"@relation x\n@atribute t0 numeric\n",
        &["keyword.arff:2", "unknown keyword '@atribute'"],
    );
    let text = format!("{ARFF_FLAT}1,2,3,c\n");
    refused("label.arff", text.as_bytes(), &["label.arff:7", "class value 'c'"]);
}

#[test]
fn arff_truncated() {
    let text = format!("{ARFF_FLAT}1,2,3,a\n1,2");
    refused("cut.arff", text.as_bytes(), &["cut.arff:8", "expected 4 values", "found 2"]);
    let text = format!("{ARFF_REL}'1,2\\n3,4',a\n'1,2\\n3");
    refused(
        "cutrel.arff",
        text.as_bytes(),
        &["cutrel.arff:9", "never closed before the end of the file"],
    );
    refused(
        "cuthead.arff",
        b"@relation x\n@attribute t0 numeric\n@attri",
        &["cuthead.arff:3", "'@attri'"],
    );
}

#[test]
fn arff_empty() {
    refused("zero.arff", b"", &["zero.arff", "is empty"]);
    let text = format!("{ARFF_FLAT}% no rows\n\n");
    refused("header.arff", text.as_bytes(), &["header.arff:6", "no data rows after @data"]);
    let text = format!("{ARFF_FLAT}1,2,3,a\n?,?,?,b\n");
    refused("missing.arff", text.as_bytes(), &["missing.arff:8", "every value is missing"]);
    let text = format!("{ARFF_REL}'1,2\\n3,4',a\n'',b\n");
    refused("void.arff", text.as_bytes(), &["void.arff:9", "relational value is empty"]);
}

#[test]
fn arff_ragged() {
    let text = format!("{ARFF_FLAT}1,2,3,a\n1,2,3,4,b\n");
    refused("wide.arff", text.as_bytes(), &["wide.arff:8", "expected 4 values", "found 5"]);
    let text = format!("{ARFF_REL}'1,2\\n3,4',a\n'1,2\\n3',b\n");
    refused("short.arff", text.as_bytes(), &["short.arff:9", "dimension 1", "has 1 values"]);
    let text = format!("{ARFF_REL}'1,2\\n3,4',a\n'1,2\\n3,4\\n5,6',b\n");
    refused("dims.arff", text.as_bytes(), &["dims.arff:9", "expected 2 dimensions", "found 3"]);
}

#[test]
fn arff_nan_and_inf() {
    let text = format!("{ARFF_FLAT}NaN,?,1,a\n-nan,2,?,b\n");
    let (t, show) = accepted("nan.arff", text.as_bytes());
    // Readings missing at the end of an object are the archive's padding, and dropped.
    assert_eq!(stored(&t, &show, "value"), [None, None, Some(1.0), None, Some(2.0)]);
    let text = format!("{ARFF_FLAT}1,2,3,a\n1,inf,3,b\n");
    refused("inf.arff", text.as_bytes(), &["inf.arff:8", "'inf' is infinite"]);
    let text = format!("{ARFF_REL}'1,2\\n-Infinity,4',a\n");
    refused("infrel.arff", text.as_bytes(), &["infrel.arff:8", "dimension 1, value 1"]);
}

#[test]
fn arff_huge_values() {
    let text = format!("{ARFF_FLAT}1e308,-1.7976931348623157e308,{},a\n", long_fraction());
    let (t, show) = accepted("huge.arff", text.as_bytes());
    assert_eq!(stored(&t, &show, "value"), [Some(1e308), Some(-f64::MAX), Some(1.0 / 3.0)]);
    let text = format!("{ARFF_FLAT}1,2,1e400,a\n");
    refused(
        "e400.arff",
        text.as_bytes(),
        &["e400.arff:7", "'1e400' is infinite", "largest double"],
    );
    let text = format!("{ARFF_REL}'1,2\\n{},4',a\n", digits_400());
    refused("digits.arff", text.as_bytes(), &["digits.arff:8", "largest double"]);
}

// --- valid readings that look bad --------------------------------------------------------------

#[test]
fn objects_of_different_lengths_are_valid_in_every_format() {
    let cases: [(&str, Vec<u8>, u64, u64); 4] = [
        ("ragged.csv", b"object_id,label,t,v\na,x,0,1\nb,y,0,1\nb,y,1,2\nb,y,2,3\n".to_vec(), 1, 3),
        (
            "ragged.parquet",
            long_parquet(
                &["a", "a", "b"],
                &["x", "x", "y"],
                &[0.0, 1.0, 0.0],
                &[Some(1.0), Some(2.0), Some(3.0)],
            ),
            1,
            2,
        ),
        ("ragged.ts", format!("{TS_HEAD}1:1,2,3,4:a\n1,2:3:b\n").into_bytes(), 2, 4),
        ("ragged.arff", format!("{ARFF_FLAT}1,?,?,a\n1,2,?,b\n1,2,3,a\n").into_bytes(), 1, 3),
    ];
    for (name, contents, min, max) in cases {
        let (_t, show) = accepted(name, &contents);
        assert_eq!(
            (show["min_length"].as_u64(), show["max_length"].as_u64()),
            (Some(min), Some(max)),
            "{name}: {show}"
        );
    }
}

// --- experiments on bad datasets --------------------------------------------------------------

/// Imports `csv` as dataset `name` into `t`'s workspace.
fn import_csv(t: &TestDir, name: &str, csv: &str) {
    let file = t.write(&format!("{name}.csv"), csv);
    t.dfr().args(["import"]).arg(&file).ok();
}

/// A long CSV of `per_class` objects of each class in `classes`, three readings each, with
/// sensors `x` (varying), `c` (constant 7) and `n` (negative: −5 … −1).
fn bad_dataset(classes: &[&str], per_class: usize) -> String {
    let mut text = String::from("object_id,label,t,x,c,n\n");
    for (k, class) in classes.iter().enumerate() {
        for o in 0..per_class {
            for i in 0..3 {
                let x = (k * 10 + o + i * (k + 1)) as f64;
                let n = -5.0 + ((o + i + k) % 5) as f64;
                text.push_str(&format!("{class}{o},{class},{i},{x},7,{n}\n"));
            }
        }
    }
    text
}

#[test]
fn experiment_on_a_single_class_is_refused() {
    plugin_build_dir();
    let t = TestDir::new();
    import_csv(&t, "one", &bad_dataset(&["only"], 6));
    let before = t.snapshot();
    let err = t.dfr().args(["experiment", "one", "--reps", "2", "--json"]).fails();
    assert!(err.contains("'one'") && err.contains("single class ('only')"), "{err}");
    assert_unchanged(&before, &t.snapshot(), "a refused experiment writes nothing");
}

#[test]
fn experiment_with_too_few_objects_per_class_is_refused() {
    plugin_build_dir();
    let t = TestDir::new();
    let mut text = bad_dataset(&["many"], 5);
    text.push_str("lone0,lone,0,1,7,-1\nlone0,lone,1,2,7,-2\n");
    import_csv(&t, "few", &text);
    let before = t.snapshot();
    let report = t.path().join("report");
    let err = t.dfr().args(["experiment", "few", "--reps", "2", "--report"]).arg(&report).fails();
    assert!(err.contains("'few'") && err.contains("class 'lone' has 1 object(s)"), "{err}");
    assert!(err.contains("at least 2 per class"), "{err}");
    assert_unchanged(&before, &t.snapshot(), "a refused experiment writes nothing");
    assert!(!report.exists(), "no report for a refused experiment");
}

/// The normalised panel of dataset `name` (a `normalise` stage over all objects), as the rows
/// of its CSV (`object_id,label,split,t,<sensors…>`).
fn normalised(t: &TestDir, name: &str) -> Vec<Vec<String>> {
    let pipeline = t.write(
        "normalise.toml",
        format!("dataset = \"{name}\"\n[[stage]]\nplugin = \"normalise\"\ntimepoints = 0\nmode = \"whole\"\n"),
    );
    let out = t.path().join(format!("{name}-normalised.csv"));
    t.dfr().arg("run").arg(&pipeline).arg("--out").arg(&out).ok();
    let text = std::fs::read_to_string(&out).expect("the normalised panel");
    text.lines().map(|l| l.split(',').map(str::to_string).collect()).collect()
}

#[test]
fn a_constant_sensor_normalises_to_zero_and_the_experiment_runs() {
    plugin_build_dir();
    let t = TestDir::new();
    import_csv(&t, "flat", &bad_dataset(&["up", "down"], 4));
    let rows = normalised(&t, "flat");
    let c = rows[0].iter().position(|h| h == "c").expect("sensor c");
    assert_eq!(rows.len(), 1 + 8 * 3);
    for row in &rows[1..] {
        assert_eq!(row[c].parse::<f64>().ok(), Some(0.0), "constant c maps to 0: {row:?}");
    }
    // Objects of 3 readings: T is at most 3.
    let report = t
        .dfr()
        .args(["experiment", "flat", "--reps", "2", "--features", "raw,dfr", "--epochs", "5"])
        .args(["--timepoints", "3", "--json"])
        .json();
    for set in ["raw", "dfr"] {
        let accuracy = report["results"][set]["accuracy_mean"].as_f64().expect("a number");
        assert!((0.0..=1.0).contains(&accuracy), "{set}: {report}");
    }
}

#[test]
fn negative_readings_normalise_into_the_unit_range() {
    plugin_build_dir();
    let t = TestDir::new();
    import_csv(&t, "neg", &bad_dataset(&["up", "down"], 4));
    let rows = normalised(&t, "neg");
    let n = rows[0].iter().position(|h| h == "n").expect("sensor n");
    // n runs over −5 … −1 across the dataset: −5 → 0, −3 → 0.5, −1 → 1.
    let source = bad_dataset(&["up", "down"], 4);
    for (raw, row) in source.lines().skip(1).zip(&rows[1..]) {
        let raw: f64 = raw.rsplit(',').next().and_then(|v| v.parse().ok()).expect("n");
        let got: f64 = row[n].parse().expect("a number");
        assert!((got - (raw + 5.0) / 4.0).abs() < 1e-12, "{raw} → {got}");
        assert!((0.0..=1.0).contains(&got));
    }
    let report = t
        .dfr()
        .args(["experiment", "neg", "--reps", "2", "--features", "raw", "--epochs", "5", "--json"])
        .args(["--timepoints", "3"])
        .json();
    assert!(report["results"]["raw"]["accuracy_mean"].is_number(), "{report}");
}

#[test]
fn huge_readings_normalise_into_the_unit_range() {
    plugin_build_dir();
    let t = TestDir::new();
    import_csv(&t, "huge", "object_id,label,t,v\na,x,0,1e308\na,x,1,-1e308\na,x,2,0\n");
    let rows = normalised(&t, "huge");
    let v: Vec<f64> = rows[1..].iter().map(|r| r[4].parse().expect("a number")).collect();
    assert_eq!(v, [1.0, 0.0, 0.5]);
}

// --- what the fuzzers found (fuzz/, docs/reliability.md "Fuzzing") ----------------------------

/// Every input kept under `tests/fixtures/fuzz/<target>/` (sidecars `*.expect` aside; none
/// while that target's fuzzer has found nothing).
fn fuzz_fixtures(target: &str) -> Vec<std::path::PathBuf> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fixtures/fuzz")
        .join(target);
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return Vec::new();
    };
    let mut files: Vec<_> = entries
        .map(|entry| entry.expect("a folder entry").path())
        .filter(|p| p.is_file() && p.extension().is_none_or(|e| e != "expect"))
        .collect();
    files.sort();
    files
}

#[test]
fn fuzz_findings_import_cleanly_or_are_refused_naming_the_file() {
    let t = TestDir::new();
    let good = t.write("good.csv", "object_id,label,t,v\n1,x,0,1\n1,x,1,2\n");
    t.dfr().args(["import"]).arg(&good).ok();
    for (target, format) in [("csv", "csv"), ("ts", "ts"), ("arff", "arff"), ("parquet", "parquet")]
    {
        for (i, fixture) in fuzz_fixtures(target).into_iter().enumerate() {
            let before = t.snapshot();
            let name = format!("fuzz-{target}-{i}");
            let out = t
                .dfr()
                .args(["import", "--format", format, "--name", &name])
                .arg(&fixture)
                .output();
            let stderr = String::from_utf8_lossy(&out.stderr);
            let what = fixture.display();
            assert!(!stderr.contains("panicked at"), "{what}: a panic:\n{stderr}");
            if out.status.success() {
                continue;
            }
            assert_eq!(out.status.code(), Some(1), "{what}:\n{stderr}");
            let file_name = fixture.file_name().and_then(|n| n.to_str()).expect("a name");
            assert!(
                stderr.starts_with("error: ") && stderr.contains(file_name),
                "{what}: {stderr}"
            );
            assert_unchanged(&before, &t.snapshot(), &format!("{what} refused"));
        }
    }
}

#[test]
fn fuzz_findings_in_pipelines_are_refused_naming_the_line() {
    plugin_build_dir();
    let t = TestDir::new();
    let good = t.write("good.csv", "object_id,label,t,v\n1,x,0,1\n1,x,1,2\n");
    t.dfr().args(["import"]).arg(&good).ok();
    let before = t.snapshot();
    for fixture in fuzz_fixtures("pipeline") {
        let out = t.dfr().arg("run").arg(&fixture).output();
        let stderr = String::from_utf8_lossy(&out.stderr);
        let what = fixture.display();
        assert!(!stderr.contains("panicked at"), "{what}: a panic:\n{stderr}");
        assert_eq!(out.status.code(), Some(1), "{what}:\n{stderr}");
        let file_name = fixture.file_name().and_then(|n| n.to_str()).expect("a name");
        assert!(stderr.contains(&format!("{file_name}:")), "{what}: names no line: {stderr}");
        assert_unchanged(&before, &t.snapshot(), &format!("{what} refused"));
    }
}
