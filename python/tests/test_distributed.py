"""Distributed mining (dfr.distributed, docs/scale.md) on a Dask LocalCluster of 2 worker
processes: a partitioned Parquet dataset of simulated MIRA recordings mined through the cluster
gives the trends `dfr mine --out` writes for the same recordings (to 1e-12), for the stock dFr
miner and for the third-party example miner lagdiff."""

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
