"""Distributed mining (dfr.distributed, docs/scale.md) on a Dask LocalCluster of 2 worker
processes: a partitioned Parquet dataset of simulated MIRA recordings mined through the cluster
gives the trends `dfr mine --out` writes for the same recordings (to 1e-12), for the stock dFr
miner and for the third-party example miner lagdiff; read from and written to a local S3
(moto's server on loopback) the same; the feature matrices of the summary and dFr sets are
those of `Workspace.features`; a run mined on the cluster into a workspace answers `dfr trends`
and `dfr plot` as `dfr mine`'s run does."""

import json
import zlib

import pytest

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")
pcsv = pytest.importorskip("pyarrow.csv")
distributed = pytest.importorskip("dask.distributed")

import pyarrow.compute as pc  # noqa: E402
from conftest import Cli  # noqa: E402

import dfr  # noqa: E402
import dfr.distributed  # noqa: E402

#: Recordings per action: 14 actions × 150 = 2100 objects.
REPS = 150
KEY = ["object_id", "a", "b", "t"]


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as c, distributed.Client(c) as client:
        assert len(client.scheduler_info()["workers"]) == 2
        yield client


@pytest.fixture(scope="module")
def recordings(tmp_path_factory, dfr_bin):
    """The simulated recordings as a long CSV, imported into a workspace by the real CLI, and
    as a pyarrow table (without the empty split column)."""
    root = tmp_path_factory.mktemp("distributed")
    csv = root / "mira.csv"
    cli = Cli(dfr_bin, root / "ws")
    cli.run("simulate", "mira", "--reps", str(REPS), "--out", str(csv))
    cli.run("import", str(csv), "--name", "mira")
    table = pcsv.read_csv(csv)
    table = table.drop_columns(["split"])
    return root, cli, table


def write_partitioned(table, folder, by):
    """The table as a hive-partitioned Parquet dataset, one folder per value of column `by`
    (dropped from the files, which hold the columns of the long layout)."""
    pq.write_to_dataset(table, folder, partition_cols=[by])
    return folder


def with_bucket(table, buckets):
    ids = table.column("object_id").to_pylist()
    return table.append_column(
        "bucket", pa.array([zlib.crc32(i.encode()) % buckets for i in ids], pa.int64()))


def sorted_trends(table):
    table = table.select(["object_id", "label", "a", "b", "t", "dfr"])
    return table.sort_by([(k, "ascending") for k in KEY])


def read_out(folder):
    files = sorted(folder.glob("part-*.parquet"))
    return pa.concat_tables([pq.ParquetFile(f).read() for f in files])


def assert_same_trends(got, want):
    got, want = sorted_trends(got), sorted_trends(want)
    assert got.num_rows == want.num_rows > 0
    for column in ["object_id", "label", "a", "b", "t"]:
        assert got.column(column).to_pylist() == want.column(column).to_pylist(), column
    g, w = got.column("dfr").to_pylist(), want.column("dfr").to_pylist()
    assert [v is None for v in g] == [v is None for v in w], "the same values missing"
    worst = max(abs(x - y) for x, y in zip(g, w) if x is not None)
    assert worst <= 1e-12, worst


def test_dfr_through_the_cluster_is_dfr_mine(cluster, recordings):
    root, cli, table = recordings
    want_file = root / "dfr-mine.parquet"
    cli.run("mine", "mira", "--out", str(want_file), "--force")
    # By class and by the gripper states an object uses: each partition has its own ranges,
    # and some never see a gripper state (found states ['open'] alone would encode 'open' as
    # 0.5, not 0.75), so the reduction must combine the ranges and unite the states to agree.
    used = table.group_by("object_id").aggregate([("gripper", "distinct")])
    states = {o: "+".join(sorted(s)) for o, s in zip(used.column("object_id").to_pylist(),
                                                    used.column("gripper_distinct").to_pylist())}
    key = [f"{label}.{states[o]}" for o, label in zip(table.column("object_id").to_pylist(),
                                                       table.column("label").to_pylist())]
    assert {"open", "closed", "closed+open"} <= set(states.values())
    data = write_partitioned(table.append_column("part", pa.array(key)), root / "parts", "part")
    out = root / "trends-dfr"
    done = dfr.distributed.mine(cluster, data, out, miner="dfr")
    assert done["partitions"] == len(set(key)) > 14 and done["objects"] == 14 * REPS
    got = read_out(out)
    assert done["rows"] == got.num_rows
    assert_same_trends(got, pq.read_table(want_file))
    assert (out / "chain.json").is_file()


def test_a_third_party_miner_through_the_cluster_is_dfr_mine(cluster, recordings):
    root, cli, table = recordings
    want_file = root / "lagdiff-mine.parquet"
    cli.run("mine", "mira", "--miner", "lagdiff", "--set", "lag=2", "--out", str(want_file),
            "--force")
    data = write_partitioned(with_bucket(table, 5), root / "by-bucket", "bucket")
    out = root / "trends-lagdiff"
    done = dfr.distributed.mine(cluster, data, out, miner="lagdiff", params={"lag": 2})
    assert done["partitions"] == 5
    assert_same_trends(read_out(out), pq.read_table(want_file))


def test_an_object_split_across_partitions_is_refused_or_repartitioned(cluster, recordings):
    root, cli, table = recordings
    want_file = root / "lagdiff-default.parquet"
    cli.run("mine", "mira", "--miner", "lagdiff", "--out", str(want_file), "--force")
    # Rows cut by time: every object spans both files.
    early = pc.less(table.column("t"), 1.0)
    data = root / "by-time"
    data.mkdir()
    pq.write_table(table.filter(early), data / "early.parquet")
    pq.write_table(table.filter(pc.invert(early)), data / "late.parquet")
    with pytest.raises(dfr.DfrError, match=r"object '.*' is in two partitions, .*early.parquet"):
        dfr.distributed.mine(cluster, data, root / "refused", miner="lagdiff")
    out = root / "repartitioned"
    done = dfr.distributed.mine(cluster, data, out, miner="lagdiff", repartition_into=3)
    assert done["partitions"] == 3
    assert_same_trends(read_out(out), pq.read_table(want_file))


def test_a_bad_partition_is_refused_by_its_file_and_nothing_is_written(cluster, recordings):
    root, _, table = recordings
    data = root / "bad"
    data.mkdir()
    pq.write_table(table.slice(0, 100), data / "good.parquet")
    # The same reading twice: t repeats within an object.
    pq.write_table(pa.concat_tables([table.slice(100, 1), table.slice(100, 5)]),
                   data / "bad.parquet")
    out = root / "bad-out"
    with pytest.raises(dfr.DfrError, match=r"bad\.parquet"):
        dfr.distributed.mine(cluster, data, out, miner="dfr")
    assert not out.exists()


def by_class_and_states(table):
    """The table with a column `part`: the object's class and the gripper states it uses, so
    that each partition has its own ranges, one class only (its own selection of pairs), and
    some never see a gripper state."""
    used = table.group_by("object_id").aggregate([("gripper", "distinct")])
    states = {o: "+".join(sorted(s)) for o, s in zip(used.column("object_id").to_pylist(),
                                                    used.column("gripper_distinct").to_pylist())}
    key = [f"{label}.{states[o]}" for o, label in zip(table.column("object_id").to_pylist(),
                                                       table.column("label").to_pylist())]
    return table.append_column("part", pa.array(key))


@pytest.fixture(scope="module")
def dfr_mine_trends(recordings):
    root, cli, _ = recordings
    want_file = root / "dfr-mine-once.parquet"
    cli.run("mine", "mira", "--out", str(want_file), "--force")
    return pq.read_table(want_file)


def assert_same_matrix(got, want):
    got, want = pa.table(got), pa.table(want)
    assert got.column_names == want.column_names
    got, want = got.sort_by("object_id"), want.sort_by("object_id")
    assert got.num_rows == want.num_rows > 0
    for name in ["object_id", "label"]:
        assert got.column(name).to_pylist() == want.column(name).to_pylist(), name
    worst = 0.0
    for name in got.column_names[2:]:
        g, w = got.column(name).to_pylist(), want.column(name).to_pylist()
        assert [v is None for v in g] == [v is None for v in w], name
        worst = max([worst] + [abs(x - y) for x, y in zip(g, w) if x is not None])
    assert worst <= 1e-12, worst


@pytest.mark.parametrize("features", ["summary", "dfr", "summary+raw"])
def test_a_feature_matrix_through_the_cluster_is_the_workspaces(cluster, recordings, features):
    root, cli, table = recordings
    ws = dfr.Workspace(cli.workspace, progress=False)
    want = ws.features("mira", features=features)
    data = root / "by-class-features"
    if not data.exists():
        write_partitioned(by_class_and_states(table), data, "part")
    got = dfr.distributed.features(cluster, data, features=features)
    assert_same_matrix(got, want)
    # Written as files instead, beside the fitted chain.
    out = root / f"features-{features}"
    done = dfr.distributed.features(cluster, data, out, features=features)
    assert done["objects"] == 14 * REPS and (out / "chain.json").is_file()
    assert_same_matrix(pa.concat_tables(pq.read_table(f) for f in done["files"]), want)


def test_a_feature_set_fitted_on_the_whole_matrix_is_refused(cluster, recordings):
    root, _, table = recordings
    data = write_partitioned(with_bucket(table, 3), root / "pca-parts", "bucket")
    with pytest.raises(dfr.DfrError, match=r"feature set 'pca': its stage 'pca' is fitted"):
        dfr.distributed.features(cluster, data, features="pca")


def test_a_run_mined_on_the_cluster_into_a_workspace_answers_trends_and_plot(
        cluster, recordings):
    root, cli, table = recordings
    mined = cli.json("mine", "mira", "--force")["run"]
    data = write_partitioned(with_bucket(table, 4), root / "for-workspace", "bucket")
    done = dfr.distributed.mine(cluster, data, root / "ws-trends", miner="dfr",
                                workspace=cli.workspace, name="mira-cluster")
    run = done["run"]
    listed = {r["id"]: r for r in cli.json("runs")}
    assert listed[run]["kind"] == "mine" and listed[run]["status"] == "done"
    assert listed[run]["dataset"] == "mira-cluster"

    def same_rows(got, want, keys):
        assert len(got) == len(want) > 0
        order = lambda rows: sorted(rows, key=lambda r: tuple(str(r[k]) for k in keys))  # noqa
        for g, w in zip(order(got), order(want)):
            for k in keys:
                assert g[k] == w[k], (k, g, w)
            for k in ["peak_value", "support"]:
                if k in w:
                    assert abs(g[k] - w[k]) <= 1e-12, (k, g, w)

    query = ["--peak-at", "6", "--class", "lift"]
    same_rows(cli.json("trends", str(run), *query), cli.json("trends", str(mined), *query),
              ["class", "a", "b", "peak_t"])
    objects = ["--level", "object", "--class", "lift", "--pair", "lift_m,gripper"]
    same_rows(cli.json("trends", str(run), *objects), cli.json("trends", str(mined), *objects),
              ["object_id", "class", "a", "b", "peak_t"])
    # dfr plot reads the run's trends (kept as runs/<id>/trends.parquet: the dataset is not in
    # the workspace to recompute them from) and draws what it draws for dfr mine's run.
    svgs = []
    for r in (run, mined):
        svg = root / f"plot-{r}.svg"
        cli.run("plot", str(r), "--class", "lift", "--pair", "lift_m,gripper", "--out", str(svg))
        svgs.append(svg.read_text())
    assert "<polyline" in svgs[0] and svgs[0] == svgs[1]
    # A mistyped class lists the classes the run has, as for any run.
    assert "lift" in cli.error("trends", str(run), "--class", "lfit")


def test_partitions_read_from_and_written_to_s3_are_mined_as_dfr_mine(
        cluster, recordings, dfr_mine_trends):
    pytest.importorskip("s3fs")
    moto_server = pytest.importorskip("moto.server")
    import s3fs

    root, _, table = recordings
    server = moto_server.ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    try:
        host, port = server.get_host_and_port()
        options = {"key": "testing", "secret": "testing",
                   "client_kwargs": {"endpoint_url": f"http://{host}:{port}",
                                     "region_name": "us-east-1"}}
        boto3 = pytest.importorskip("boto3")
        boto3.client("s3", endpoint_url=options["client_kwargs"]["endpoint_url"],
                     aws_access_key_id="testing", aws_secret_access_key="testing",
                     region_name="us-east-1").create_bucket(Bucket="lake")
        fs = s3fs.S3FileSystem(**options)
        local = write_partitioned(with_bucket(table, 4), root / "for-s3", "bucket")
        for f in sorted(local.rglob("*.parquet")):
            fs.put(str(f), f"lake/mira/{f.relative_to(local).as_posix()}")
        assert len(dfr.distributed.partitions("s3://lake/mira/", options)) == 4
        done = dfr.distributed.mine(cluster, "s3://lake/mira/", "s3://lake/trends", miner="dfr",
                                    storage_options=options)
        assert done["partitions"] == 4 and done["objects"] == 14 * REPS
        assert all(f.startswith("s3://lake/trends/part-") for f in done["files"])
        got = pa.concat_tables(pq.ParquetFile(fs.open(f)).read() for f in done["files"])
        assert done["rows"] == got.num_rows
        assert_same_trends(got, dfr_mine_trends)
        assert json.loads(fs.cat("lake/trends/chain.json"))["steps"][1]["plugin"] == "dfr"
        # The output folder is refused once it holds files.
        with pytest.raises(dfr.DfrError, match="holds files already"):
            dfr.distributed.mine(cluster, "s3://lake/mira/", "s3://lake/trends",
                                 storage_options=options)
        # A bad partition names its URL.
        with fs.open("lake/bad/x.parquet", "wb") as f:
            pq.write_table(pa.concat_tables([table.slice(0, 1), table.slice(0, 5)]), f)
        with pytest.raises(dfr.DfrError, match=r"s3://lake/bad/x\.parquet"):
            dfr.distributed.mine(cluster, "s3://lake/bad/", "s3://lake/bad-out",
                                 storage_options=options)
    finally:
        server.stop()
