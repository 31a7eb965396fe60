//! `dfr features`: a feature set's wide matrix as CSV or Parquet, with readable, stable column
//! names (`sensor|t<k>`, `a|b|t<t>`), on BasicMotions (80 objects, 6 sensors, 4 classes).

use arrow::array::{Array, AsArray};
use arrow::datatypes::Float64Type;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

use crate::util::{TestDir, test_dataset};

const T: usize = 10;

fn basic_motions() -> TestDir {
    let t = TestDir::new();
    t.dfr().arg("import").arg(test_dataset("BasicMotions.csv")).ok();
    t
}

/// A CSV matrix: header and rows of cells.
fn read_csv(path: &std::path::Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).expect("read the CSV");
    let mut lines = text.lines();
    let header = lines.next().expect("a header").split(',').map(str::to_string).collect();
    let rows = lines.map(|l| l.split(',').map(str::to_string).collect()).collect();
    (header, rows)
}

#[test]
fn raw_features_are_one_column_per_sensor_and_time_point_in_csv_and_parquet_alike() {
    let t = basic_motions();
    let csv = t.path().join("raw.csv");
    let out =
        t.dfr().args(["features", "BasicMotions", "--features", "raw", "--out"]).arg(&csv).ok();
    assert!(out.contains("80 objects × 60 features"), "{out}");
    let (header, rows) = read_csv(&csv);
    let mut expected = vec!["object_id".to_string(), "label".to_string()];
    for k in 0..T {
        expected.extend((0..6).map(|s| format!("dim_{s}|t{k}")));
    }
    assert_eq!(header, expected);
    assert_eq!(rows.len(), 80);
    let mut labels: Vec<&str> = rows.iter().map(|r| r[1].as_str()).collect();
    labels.sort();
    labels.dedup();
    assert_eq!(labels, ["Badminton", "Running", "Standing", "Walking"]);
    for row in &rows {
        assert_eq!(row.len(), 2 + 6 * T);
        for v in &row[2..] {
            let v: f64 = v.parse().unwrap_or_else(|_| panic!("a number: {v}"));
            assert!(
                (-1e-12..=1.0 + 1e-12).contains(&v),
                "min-max normalised over all objects: {v}"
            );
        }
    }

    let parquet = t.path().join("raw.parquet");
    t.dfr().args(["features", "BasicMotions", "--features", "raw", "--out"]).arg(&parquet).ok();
    let reader =
        ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(&parquet).expect("open"))
            .expect("a Parquet file")
            .build()
            .expect("a reader");
    let mut n = 0;
    for batch in reader {
        let batch = batch.expect("a batch");
        let names: Vec<&String> = batch.schema_ref().fields().iter().map(|f| f.name()).collect();
        assert_eq!(names, expected.iter().collect::<Vec<_>>());
        let ids =
            arrow::compute::cast(batch.column(0), &arrow::datatypes::DataType::Utf8).expect("ids");
        let ids = ids.as_string::<i32>();
        for r in 0..batch.num_rows() {
            let row = &rows[n];
            assert_eq!(ids.value(r), row[0], "same object order");
            for c in 2..batch.num_columns() {
                let v = batch.column(c).as_primitive::<Float64Type>();
                assert!(v.is_valid(r));
                let from_csv: f64 = row[c].parse().expect("number");
                assert_eq!(
                    v.value(r),
                    from_csv,
                    "{} of {}: CSV and Parquet agree",
                    expected[c],
                    row[0]
                );
            }
            n += 1;
        }
    }
    assert_eq!(n, 80);

    // An existing --out is refused without --force, and left as it was.
    let before = std::fs::read(&csv).expect("read");
    let err =
        t.dfr().args(["features", "BasicMotions", "--features", "dfr", "--out"]).arg(&csv).fails();
    assert!(err.contains("exists") && err.contains("--force"), "{err}");
    assert_eq!(std::fs::read(&csv).expect("read"), before);
    t.dfr()
        .args(["features", "BasicMotions", "--features", "dfr", "--force", "--out"])
        .arg(&csv)
        .ok();
    assert_ne!(std::fs::read(&csv).expect("read"), before, "--force replaces it");
}

#[test]
fn dfr_features_are_kept_pairs_by_t_and_summaries_name_their_statistic() {
    let t = basic_motions();
    let csv = t.path().join("dfr.csv");
    t.dfr().args(["features", "BasicMotions", "--features", "dfr", "--out"]).arg(&csv).ok();
    let (header, rows) = read_csv(&csv);
    assert_eq!(&header[..2], ["object_id", "label"]);
    let features = &header[2..];
    // Each name is `a|b|t<t>` for a pair of sensors and t = 1 … T−1.
    let mut pairs: Vec<(String, String)> = Vec::new();
    for name in features {
        let parts: Vec<&str> = name.split('|').collect();
        assert_eq!(parts.len(), 3, "{name}");
        assert!(
            parts[0].starts_with("dim_") && parts[1].starts_with("dim_") && parts[0] < parts[1]
        );
        let t: usize = parts[2].strip_prefix('t').and_then(|x| x.parse().ok()).expect("t<k>");
        assert!((1..T).contains(&t), "{name}");
        let pair = (parts[0].to_string(), parts[1].to_string());
        if !pairs.contains(&pair) {
            pairs.push(pair);
        }
    }
    assert!(!pairs.is_empty() && pairs.len() <= 15, "of the 15 pairs of 6 sensors");
    assert_eq!(features.len(), pairs.len() * (T - 1), "kept pairs × (T − 1)");
    for (a, b) in &pairs {
        for k in 1..T {
            assert!(features.contains(&format!("{a}|{b}|t{k}")), "{a}|{b}|t{k}");
        }
    }
    assert_eq!(rows.len(), 80);

    let summary = t.path().join("summary.csv");
    t.dfr().args(["features", "BasicMotions", "--features", "summary", "--out"]).arg(&summary).ok();
    let (header, rows) = read_csv(&summary);
    assert_eq!(header.len(), 2 + 15 * 4);
    assert_eq!(
        &header[2..6],
        ["dim_0|dim_1|mean", "dim_0|dim_1|max_abs", "dim_0|dim_1|std", "dim_0|dim_1|peak_t"]
    );
    assert_eq!(rows.len(), 80);

    let err = t
        .dfr()
        .args(["features", "BasicMotions", "--features", "nope", "--out"])
        .arg(t.path().join("x.csv"))
        .fails();
    assert!(err.contains("nope"), "{err}");
    assert!(!t.path().join("x.csv").exists());
    let err = t
        .dfr()
        .args(["features", "missing", "--features", "raw", "--out"])
        .arg(t.path().join("y.csv"))
        .fails();
    assert!(err.contains("missing"), "{err}");
    assert!(!t.path().join("y.csv").exists());
}
