"""The package's figures are the CLI's: the same workspace read both ways."""

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import dfr


def test_trends_are_the_rows_dfr_trends_prints(mira):
    ws, run, cli = mira
    rows = run.trends(peak_at=6, class_="lift").to_pylist()
    expected = cli.json("trends", str(run.id), "--peak-at", "6", "--class", "lift")
    assert len(rows) > 0
    assert rows == expected
    assert all(r["peak_t"] == 6 and r["class"] == "lift" for r in rows)
    # The table leads with the CLI table's columns.
    assert run.trends(peak_at=6).column_names[:6] == [
        "class", "a", "b", "peak_t", "peak_value", "support"
    ]


def test_top_and_pair_filters_match_the_cli(mira):
    ws, run, cli = mira
    rows = run.trends(pair=("lift_m", "gripper"), top=3).to_pylist()
    expected = cli.json("trends", str(run.id), "--pair", "lift_m,gripper", "--top", "3")
    assert rows == expected and len(rows) == 3


def test_object_level_trends_match_the_cli(mira):
    ws, run, cli = mira
    table = pa.table(run.trends(level="object", class_="lift", pair="lift_m,grip_mm"))
    expected = cli.json(
        "trends", str(run.id), "--level", "object", "--class", "lift", "--pair", "lift_m,grip_mm"
    )
    assert table.num_rows == len(expected) == 20
    got = table.to_pylist()
    for mine, theirs in zip(got, expected):
        for key in ("object_id", "class", "a", "b", "peak_t", "peak_value"):
            assert mine[key] == theirs[key], key


def test_mine_counts_are_dfr_mine_json(mira):
    ws, run, cli = mira
    report = cli.json("mine", "mira")
    for key in ("objects", "pairs", "timepoints", "ratios", "dfr_values"):
        assert run.report[key] == report[key], key
    assert (run.report["objects"], run.report["pairs"]) == (280, 66)


def test_listings_are_dfr_datasets_and_runs(mira):
    ws, run, cli = mira
    datasets = ws.datasets().to_pylist()
    assert datasets == cli.json("datasets")
    runs = {r["id"]: r for r in ws.runs().to_pylist()}
    for r in cli.json("runs"):
        for key in ("id", "kind", "dataset", "status"):
            assert runs[r["id"]][key] == r[key]
    assert run.id in runs


def test_a_question_the_run_cannot_answer_is_the_clis_error(mira):
    ws, run, cli = mira
    with pytest.raises(dfr.DfrError) as raised:
        run.trends(class_="dance")
    expected = cli.error("trends", str(run.id), "--class", "dance")
    assert str(raised.value) == expected
    assert "lift" in expected  # the error lists the classes the run has


def test_a_missing_dataset_is_the_clis_error(mira):
    ws, run, cli = mira
    with pytest.raises(dfr.DfrError) as raised:
        ws.mine("nope")
    assert str(raised.value) == cli.error("mine", "nope")


def test_the_feature_matrix_is_the_one_dfr_features_writes(mira, tmp_path):
    ws, run, cli = mira
    out = tmp_path / "summary.parquet"
    cli.run("features", "mira", "--features", "summary", "--out", str(out))
    expected = pq.read_table(out)
    got = pa.table(ws.features("mira", features="summary"))
    assert got.column_names == expected.column_names
    assert got.num_rows == 280
    assert got.equals(expected.cast(got.schema))


def test_the_study_has_the_numbers_of_dfr_experiment_json(mira):
    ws, run, cli = mira
    results = ws.experiment("mira", features=["summary"], classifiers=["ridge"], reps=2)
    expected = cli.json(
        "experiment", "mira", "--features", "summary", "--classifier", "ridge", "--reps", "2"
    )
    rows = results.to_pylist()
    assert [r["method"] for r in rows] == ["summary/ridge"]
    theirs = expected["results"]["summary/ridge"]
    for key in ("accuracy_mean", "accuracy_std", "boundary_0.1_mean", "boundary_0.2_mean",
                "mse_mean", "inputs"):
        assert rows[0][key] == theirs[key], key
    assert 0.0 < rows[0]["accuracy_mean"] <= 1.0
    assert results.json["results"]["summary/ridge"]["repetitions"][0]["seed"] == 0


def test_plot_draws_the_figure_dfr_plot_draws(mira, tmp_path):
    ws, run, cli = mira
    figure = run.plot(pair=("lift_m", "gripper"), out=tmp_path / "pair.svg")
    assert figure.path.read_text().startswith("<svg")
    done = cli.run("plot", str(run.id), "--pair", "lift_m,gripper", "--out",
                   str(tmp_path / "cli.svg"))
    assert f"({figure.lines} lines of dFr)" in done.stdout
    assert figure._repr_svg_() == (tmp_path / "cli.svg").read_text()


def test_mining_again_reuses_the_run_unless_forced(mira):
    ws, run, cli = mira
    again = ws.mine("mira")
    assert again.id == run.id
    forced = ws.mine("mira", force=True)
    assert forced.id != run.id
    assert forced.trends(peak_at=6, class_="lift").to_pylist() == \
        run.trends(peak_at=6, class_="lift").to_pylist()
