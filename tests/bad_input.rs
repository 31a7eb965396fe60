//! Bad input: a clear error naming the file and line (or object), a non-zero exit, and nothing
//! written — the workspace is byte for byte as before, whether it existed or not.

use crate::util::TestDir;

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
    crate::util::assert_unchanged(
        &before,
        &t.snapshot(),
        "a failed import must leave the workspace as it was",
    );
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
