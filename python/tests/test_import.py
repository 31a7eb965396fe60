"""DataFrames in the long layout are imported as `dfr import` imports the same rows from a
file: the same dataset (content hash included), and the same refusals."""

import pandas as pd
import polars as pl
import pyarrow as pa
import pytest

import dfr


@pytest.fixture(scope="module")
def mira_csv(tmp_path_factory, dfr_bin):
    from conftest import Cli

    folder = tmp_path_factory.mktemp("csv")
    out = folder / "mira.csv"
    Cli(dfr_bin, folder / "unused").run("simulate", "mira", "--reps", "3", "--out", str(out))
    return out


def _same_dataset(a, b):
    keep = ("objects", "sensors", "classes", "min_length", "max_length", "readings",
            "content_hash")
    return {k: a[k] for k in keep} == {k: b[k] for k in keep}


@pytest.mark.parametrize("kind", ["pandas", "polars", "pyarrow"])
def test_a_frame_is_the_dataset_its_csv_is(tmp_path, mira_csv, cli_on, kind):
    cli = cli_on(tmp_path / "cli")
    cli.run("import", str(mira_csv))
    from_cli = cli.json("datasets")[0]
    frame = {
        "pandas": lambda: pd.read_csv(mira_csv),
        "polars": lambda: pl.read_csv(mira_csv),
        "pyarrow": lambda: pa.Table.from_pandas(pd.read_csv(mira_csv)),
    }[kind]()
    ws = dfr.Workspace(tmp_path / "py", progress=False)
    found = ws.import_frame(frame, name="mira")
    assert found["outcome"] == "imported"
    assert found["format"] == "arrow"
    assert (found["objects"], found["sensors"], found["classes"]) == (42, 12, 14)
    assert _same_dataset(found, from_cli)
    # Imported again, the same content is recognised.
    assert ws.import_frame(frame, name="mira")["outcome"] == "unchanged"


def test_other_column_names(tmp_path):
    df = pd.DataFrame({
        "robot": ["r1"] * 3 + ["r2"] * 3,
        "action": ["a"] * 3 + ["b"] * 3,
        "time": [1, 2, 3] * 2,
        "x": [0.0, 1.0, 2.0, 2.0, 1.0, 0.0],
        "y": [1.0, 1.5, 3.0, 0.5, 0.25, 0.0],
    })
    ws = dfr.Workspace(tmp_path / "ws", progress=False)
    found = ws.import_frame(df, name="tiny", object_id="robot", label="action", t="time")
    assert (found["objects"], found["sensors"], found["classes"]) == (2, 2, 2)
    assert ws.datasets().column("name") == ["tiny"]


def test_bad_rows_are_the_clis_error_and_nothing_is_written(tmp_path, cli_on):
    # The same rows as a Parquet file: the CLI's message for it, with the file's name.
    df = pd.DataFrame({"object_id": ["a", "a"], "label": ["lift"] * 2, "t": [1, 1],
                       "x": [0.5, 0.7]})
    file = tmp_path / "bad.parquet"
    df.to_parquet(file)
    expected = cli_on(tmp_path / "cli").error("import", str(file))
    assert "two readings at t = 1" in expected
    root = tmp_path / "py"
    with pytest.raises(dfr.DfrError) as raised:
        dfr.Workspace(root, progress=False).import_frame(df, name="bad")
    assert str(raised.value) == expected.replace(str(file), "the DataFrame")
    assert not root.exists()


def test_a_missing_column_names_it(tmp_path):
    df = pd.DataFrame({"object_id": ["a"], "t": [1], "x": [1.0]})
    with pytest.raises(dfr.DfrError, match="label"):
        dfr.Workspace(tmp_path / "ws", progress=False).import_frame(df, name="x")


def test_something_that_is_not_a_table_is_a_type_error(tmp_path):
    with pytest.raises(TypeError, match="__arrow_c_stream__"):
        dfr.Workspace(tmp_path / "ws", progress=False).import_frame([1, 2], name="x")


def test_import_file_is_dfr_import(tmp_path, mira_csv, cli_on):
    cli = cli_on(tmp_path / "cli")
    cli.run("import", str(mira_csv))
    found = dfr.Workspace(tmp_path / "py", progress=False).import_file(mira_csv)
    assert found["name"] == "mira"
    assert _same_dataset(found, cli.json("datasets")[0])


def test_progress_is_reported(tmp_path, monkeypatch):
    events = []

    class Recorder:
        def __call__(self, event, what, done, total):
            events.append((event, what, done, total))

    monkeypatch.setattr(dfr._workspace, "Bar", Recorder)
    dfr.Workspace(tmp_path / "ws").simulate_mira(reps=2)
    starts = [e for e in events if e[0] == "start"]
    assert any(what.startswith("importing mira") and total == 28 for _, what, _, total in starts)
    assert any(e[0] == "finish" for e in events)
    assert any(e[0] == "step" and "stored dataset 'mira'" in e[1] for e in events)


def test_tables_are_read_by_every_arrow_consumer(tmp_path):
    ws = dfr.Workspace(tmp_path / "ws", progress=False)
    ws.simulate_mira(reps=2)
    t = ws.datasets()
    assert pa.table(t).num_rows == 1
    assert pl.DataFrame(t)["objects"].to_list() == [28]
    assert t.to_polars()["name"].to_list() == ["mira"]
    # polars.from_arrow reads any Arrow C stream as a Series of structs (polars' rule).
    assert pl.from_arrow(t).struct.unnest()["classes"].to_list() == [14]
    assert t.to_pandas()["sensors"].tolist() == [12]
    assert len(t) == 1 and t.column("classes") == [14]
