"""The scaling table of issue #21 (docs/scale.md): one panel mined by `dfr mine --out` and by
`dfr.distributed.mine` on a Dask LocalCluster of 1 and of 2 worker processes — wall time, peak
memory (of the `dfr` process; of the largest worker), bytes written.

    cargo build --release --workspace
    maturin build --release -m python/Cargo.toml && pip install target/wheels/dfr-*.whl
    DFR_BIN=target/release/dfr DFR_PLUGIN_PATH=target/release \\
        python bench/scale.py --objects 1000000 --sensors 12

The panel is generated with numpy straight into Parquet, one partition at a time (memory is
one partition's, whatever --objects): every object has --timepoints readings (so T points are
mined, nothing resampled away) of uniform random values, class `c<id mod 14>`. Each partition
is written as its own file (`data/part-NNNNN.parquet`, objects never split) for the cluster, and
appended to one `panel.parquet` that `dfr import` stores in a workspace for `dfr mine` (the
import is timed and reported apart; it is not part of the table). The runs alternate (dfr mine,
1 worker, 2 workers, then again for --rounds) so that a shared machine's load falls on all, and
each run's output is measured and deleted before the next (a 10 M-object run writes tens of GB).

Needs the `dfr` package, numpy, pyarrow and dask[distributed]; /usr/bin/time for `dfr mine`'s
peak memory. Measure release builds (the extension, the plugins and the binary); a debug build's
ratios are not a release build's.
"""

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

#: Classes of the generated panel (the MIRA robot's 14 actions).
CLASSES = 14


def peak_rss_mib() -> float:
    """This process's peak resident memory (a worker's, when run there)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def tree_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def chunk(first: int, m: int, t: int, v: int, seed: int) -> pa.Table:
    """Objects first … first+m−1 in the long layout: t readings each of v sensors (the same
    numbers whatever the partitioning: each chunk has its own seeded generator)."""
    rng = np.random.default_rng([seed, first])
    x = rng.random((m, t, v))
    ids = np.arange(first, first + m)
    return pa.table({
        "object_id": pa.array(np.char.add("o", ids.astype(str))).take(
            pa.array(np.repeat(np.arange(m), t))),
        "label": pa.array(np.char.add("c", (ids % CLASSES).astype(str))).take(
            pa.array(np.repeat(np.arange(m), t))),
        "t": pa.array(np.tile(np.arange(t, dtype=np.float64), m)),
        **{f"s{j}": pa.array(x[:, :, j].reshape(-1)) for j in range(v)},
    })


def generate(root: Path, objects: int, t: int, v: int, per_partition: int, seed: int) -> dict:
    """Writes the partitions and the one file `dfr import` reads, chunk by chunk."""
    data = root / "data"
    data.mkdir()
    started = time.perf_counter()
    writer = None
    files = 0
    for index, first in enumerate(range(0, objects, per_partition)):
        table = chunk(first, min(per_partition, objects - first), t, v, seed)
        pq.write_table(table, data / f"part-{index:05d}.parquet", compression="zstd")
        if writer is None:
            writer = pq.ParquetWriter(root / "panel.parquet", table.schema, compression="zstd")
        writer.write_table(table)
        files += 1
    if writer is not None:
        writer.close()
    return {"partitions": files, "seconds": time.perf_counter() - started,
            "input_bytes": tree_bytes(data)}


def timed(command: list) -> tuple:
    """Runs a command under /usr/bin/time: (seconds, peak MiB, stdout)."""
    started = time.perf_counter()
    done = subprocess.run(["/usr/bin/time", "-f", "%M", *command], capture_output=True,
                          text=True)
    seconds = time.perf_counter() - started
    if done.returncode != 0:
        sys.exit(f"{' '.join(map(str, command))} failed:\n{done.stderr}")
    peak_kib = int(done.stderr.strip().splitlines()[-1])
    return seconds, peak_kib / 1024, done.stdout


def dfr_mine(binary: str, ws: Path, out: Path, t: int) -> dict:
    seconds, peak, stdout = timed([binary, "--workspace", str(ws), "mine", "panel",
                                   "--timepoints", str(t), "--out", str(out / "t.parquet"),
                                   "--force", "--json"])
    report = json.loads(stdout)
    run = ws / "runs" / str(report["run"])
    written = (out / "t.parquet").stat().st_size + tree_bytes(run)
    shutil.rmtree(run, ignore_errors=True)
    return {"seconds": seconds, "peak_mib": peak, "bytes": written,
            "values": report["dfr_values"]}


def cluster_mine(workers: int, data: Path, out: Path, t: int) -> dict:
    from dask import distributed

    import dfr.distributed

    with distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                  memory_limit=0, dashboard_address=None) as c, \
            distributed.Client(c) as client:
        started = time.perf_counter()
        done = dfr.distributed.mine(client, data, out, miner="dfr", timepoints=t)
        seconds = time.perf_counter() - started
        peaks = list(client.run(peak_rss_mib).values())
    return {"seconds": seconds, "peak_mib_per_worker": max(peaks), "bytes": tree_bytes(out),
            "values": done["rows"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", type=int, default=1_000_000)
    parser.add_argument("--sensors", type=int, default=12)
    parser.add_argument("--timepoints", type=int, default=10, help="readings per object (T)")
    parser.add_argument("--per-partition", type=int, default=25_000,
                        help="objects per partition file (a worker holds one partition)")
    parser.add_argument("--workers", default="1,2", help="cluster sizes, comma-separated")
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--no-dfr-mine", action="store_true", help="only the cluster runs")
    parser.add_argument("--scratch", default=None, help="folder for the data (default: a "
                        "temporary folder beside the system's)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    binary = os.environ.get("DFR_BIN", "target/release/dfr")
    workers = [int(w) for w in args.workers.split(",") if w]
    with tempfile.TemporaryDirectory(prefix="dfr-scale-", dir=args.scratch) as scratch:
        root = Path(scratch)
        shape = {"objects": args.objects, "sensors": args.sensors, "timepoints": args.timepoints,
                 "pairs": args.sensors * (args.sensors - 1) // 2}
        made = generate(root, args.objects, args.timepoints, args.sensors, args.per_partition,
                        args.seed)
        print(json.dumps({"generated": {**shape, **made}}), flush=True)
        ws = root / "ws"
        if not args.no_dfr_mine:
            seconds, peak, _ = timed([binary, "--workspace", str(ws), "import",
                                      str(root / "panel.parquet"), "--name", "panel"])
            print(json.dumps({"dfr import": {"seconds": seconds, "peak_mib": peak}}), flush=True)
        (root / "panel.parquet").unlink()
        results: dict = {}
        for r in range(args.rounds):
            runs = [] if args.no_dfr_mine else [
                ("dfr mine --out", lambda o: dfr_mine(binary, ws, o, args.timepoints))]
            runs += [(f"dask, {w} worker{'s' * (w > 1)}",
                      lambda o, w=w: cluster_mine(w, root / "data", o, args.timepoints))
                     for w in workers]
            for name, run in runs:
                out = root / "out"
                out.mkdir()
                load = os.getloadavg()[0]
                measured = run(out)
                shutil.rmtree(out)
                measured["load_before"] = load
                results.setdefault(name, []).append(measured)
                print(json.dumps({"round": r, "run": name, **measured}), flush=True)
        # One Markdown row per run kind: the fastest round (the least disturbed by the load).
        print(f"\n{args.objects} objects × {args.sensors} sensors × T = {args.timepoints}, "
              f"{made['partitions']} partitions ({made['input_bytes'] / 1e9:.2f} GB input)")
        print("| run | seconds | peak memory | bytes written |")
        print("|---|---:|---:|---:|")
        for name, rows in results.items():
            best = min(rows, key=lambda m: m["seconds"])
            peak = best.get("peak_mib", best.get("peak_mib_per_worker"))
            print(f"| {name} | {best['seconds']:.1f} | {peak:.0f} MiB | "
                  f"{best['bytes'] / 1e9:.2f} GB |")


if __name__ == "__main__":
    main()
