//! Importing files of every format, and the catalog's view of them.

use crate::util::{TestDir, dataset, test_dataset};

#[test]
fn basic_motions_imports_with_its_shape() {
    let t = TestDir::new();
    let out = t.dfr().args(["import"]).args([test_dataset("BasicMotions.csv")]).ok();
    assert!(out.contains("imported dataset 'BasicMotions': 80 objects"), "{out}");
    let list = t.dfr().args(["datasets", "--json"]).json();
    let d = dataset(&list, "BasicMotions");
    assert_eq!(d["objects"], 80);
    assert_eq!(d["sensors"], 6);
    assert_eq!(d["classes"], 4);
    assert_eq!(d["min_length"], 100);
    assert_eq!(d["max_length"], 100);

    let show = t.dfr().args(["show", "BasicMotions", "--json"]).json();
    let sensors = show["sensor_list"].as_array().expect("sensors");
    let names: Vec<&str> = sensors.iter().filter_map(|s| s["name"].as_str()).collect();
    assert_eq!(names, ["dim_0", "dim_1", "dim_2", "dim_3", "dim_4", "dim_5"]);
    assert!(sensors.iter().all(|s| s["kind"] == "continuous"));
    let classes = show["class_counts"].as_array().expect("classes");
    let counts: Vec<(String, i64)> = classes
        .iter()
        .map(|c| {
            (c["label"].as_str().unwrap_or("").to_string(), c["objects"].as_i64().unwrap_or(0))
        })
        .collect();
    assert_eq!(
        counts,
        [("Badminton", 20), ("Running", 20), ("Standing", 20), ("Walking", 20)]
            .map(|(l, n)| (l.to_string(), n))
    );
}

#[test]
fn reimport_is_a_no_op_and_other_content_needs_replace() {
    let t = TestDir::new();
    let a = t.write("a.csv", "object_id,label,t,v\n1,x,0,1\n1,x,1,2\n2,y,0,5\n");
    let b = t.write("b.csv", "object_id,label,t,v\n1,x,0,1\n1,x,1,3\n2,y,0,5\n");
    t.dfr().args(["import", "--name", "d"]).arg(&a).ok();
    let before = t.snapshot();
    let out = t.dfr().args(["import", "--name", "d"]).arg(&a).ok();
    assert!(out.contains("already holds this content"), "{out}");
    assert_eq!(t.snapshot(), before, "a no-op import changes nothing");

    let err = t.dfr().args(["import", "--name", "d"]).arg(&b).fails();
    assert!(err.contains("'d' already exists") && err.contains("--replace"), "{err}");
    assert_eq!(t.snapshot(), before, "a refused import changes nothing");

    let out = t.dfr().args(["import", "--name", "d", "--replace"]).arg(&b).ok();
    assert!(out.contains("replaced dataset 'd'"), "{out}");
    let show = t.dfr().args(["show", "d", "--json"]).json();
    assert!(show["origin"].as_str().is_some_and(|o| o.ends_with("b.csv")), "{show}");
}

#[test]
fn stored_parquet_reimports_to_the_same_content() {
    let t = TestDir::new();
    t.dfr().args(["import"]).args([test_dataset("BasicMotions.csv")]).ok();
    let show = t.dfr().args(["show", "BasicMotions", "--json"]).json();
    let file = t.workspace().join(show["file"].as_str().expect("file"));
    let out = t.dfr().args(["import", "--name", "bm2"]).arg(&file).ok();
    assert!(out.contains("80 objects"), "{out}");
    let again = t.dfr().args(["show", "bm2", "--json"]).json();
    assert_eq!(again["content_hash"], show["content_hash"], "CSV and Parquet hash alike");
    assert_eq!(again["format"], "parquet");
}

#[test]
fn discrete_sensors_are_inferred_or_declared() {
    let t = TestDir::new();
    let f = t.write(
        "d.csv",
        "object_id,label,t,height,gripper,bit\na,lift,0,0.1,open,1\na,lift,1,0.2,closed,0\n",
    );
    t.dfr().args(["import", "--discrete", "bit:0,1"]).arg(&f).ok();
    let show = t.dfr().args(["show", "d", "--json"]).json();
    let s = &show["sensor_list"];
    assert_eq!(s[0]["kind"], "continuous");
    assert_eq!(s[1]["kind"], "discrete");
    assert_eq!(s[1]["states"], serde_json::json!(["closed", "open"]));
    assert_eq!(s[2]["states"], serde_json::json!(["0", "1"]));
}

#[test]
fn ts_and_arff_import() {
    let t = TestDir::new();
    let ts = t.write(
        "Toy_TRAIN.ts",
        "@problemName Toy\n@timeStamps false\n@missing true\n@univariate false\n@dimensions 2\n\
         @equalLength false\n@classLabel true up down\n@data\n\
         1,2,3:4,5,6:up\n1,?,3,4:4,5,6,7:down\n",
    );
    t.dfr().args(["import"]).arg(&ts).ok();
    let list = t.dfr().args(["datasets", "--json"]).json();
    let d = dataset(&list, "Toy_TRAIN");
    assert_eq!(
        (d["objects"].as_i64(), d["sensors"].as_i64(), d["classes"].as_i64()),
        (Some(2), Some(2), Some(2))
    );
    assert_eq!((d["min_length"].as_i64(), d["max_length"].as_i64()), (Some(3), Some(4)));

    let arff = t.write(
        "Toy.arff",
        "@relation Toy\n@attribute bag relational\n@attribute t0 numeric\n@attribute t1 numeric\n\
         @end bag\n@attribute class {up,down}\n@data\n'1,2\\n3,4',up\n'5,6\\n7,8',down\n'1,1\\n2,2',up\n",
    );
    t.dfr().args(["import"]).arg(&arff).ok();
    let list = t.dfr().args(["datasets", "--json"]).json();
    let d = dataset(&list, "Toy");
    assert_eq!(
        (d["objects"].as_i64(), d["sensors"].as_i64(), d["classes"].as_i64()),
        (Some(3), Some(2), Some(2))
    );
    assert_eq!(d["max_length"], 2);
}

#[test]
fn read_only_commands_do_not_create_a_workspace() {
    let t = TestDir::new();
    let list = t.dfr().args(["datasets", "--json"]).json();
    assert_eq!(list, serde_json::json!([]));
    let err = t.dfr().args(["show", "nothing"]).fails();
    assert!(err.contains("nothing"), "{err}");
    assert!(!t.workspace().exists());
}

#[test]
fn workspace_comes_from_the_flag_the_environment_or_the_default() {
    let t = TestDir::new();
    let f = t.write("w.csv", "object_id,label,t,v\n1,x,0,1\n");
    let env_ws = t.path().join("from-env");
    t.dfr_bare().env("DFR_WORKSPACE", &env_ws).args(["import"]).arg(&f).ok();
    assert!(env_ws.join("catalog.sqlite").is_file());
    t.dfr_bare().args(["import"]).arg(&f).ok();
    assert!(t.path().join("dfr-workspace/catalog.sqlite").is_file(), "default ./dfr-workspace");
    let list = t.dfr_bare().env("DFR_WORKSPACE", &env_ws).args(["datasets", "--json"]).json();
    assert_eq!(list.as_array().map(Vec::len), Some(1));
}
