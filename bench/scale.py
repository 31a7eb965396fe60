"""Distributed mining (dfr.distributed, docs/scale.md) beside `dfr mine --out` on the same
simulated MIRA recordings: wall time, peak memory per worker process, bytes written.

    DFR_BIN=target/debug/dfr DFR_PLUGIN_PATH=target/debug \
        python bench/scale.py --reps 300 --partitions 8 --rounds 2

Needs the `dfr` package (python/ci.sh builds it), pyarrow and dask[distributed]. The runs
alternate (dfr mine, 1 worker, 2 workers, …) so that a shared machine's load falls on all.
"""

import argparse
import json
import os
import resource
import subprocess
import tempfile
import time
import zlib
from pathlib import Path

import pyarrow as pa
import pyarrow.csv as pcsv
import pyarrow.parquet as pq
from dask import distributed

import dfr.distributed


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def folder_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*.parquet"))


def dfr_mine(binary: str, ws: Path, out: Path) -> dict:
    started = time.perf_counter()
    done = subprocess.run(
        ["/usr/bin/time", "-f", "%M", binary, "--workspace", str(ws), "mine", "mira", "--out",
         str(out), "--force", "--json"], capture_output=True, text=True, check=True)
    seconds = time.perf_counter() - started
    peak_kib = int(done.stderr.strip().splitlines()[-1])
    return {"seconds": seconds, "peak_mib": peak_kib / 1024, "bytes": out.stat().st_size,
            "rows": json.loads(done.stdout)["dfr_values"]}


def cluster_mine(workers: int, data: Path, out: Path) -> dict:
    with distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as c, distributed.Client(c) as client:
        started = time.perf_counter()
        done = dfr.distributed.mine(client, data, out, miner="dfr")
        seconds = time.perf_counter() - started
        peaks = list(client.run(peak_rss_mib).values())
    return {"seconds": seconds, "peak_mib_per_worker": max(peaks), "bytes": folder_bytes(out),
            "rows": done["rows"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=300, help="recordings per action (14 actions)")
    parser.add_argument("--partitions", type=int, default=8)
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    binary = os.environ.get("DFR_BIN", "target/debug/dfr")
    with tempfile.TemporaryDirectory(prefix="dfr-scale-") as scratch:
        root = Path(scratch)
        csv = root / "mira.csv"
        ws = root / "ws"
        subprocess.run([binary, "--workspace", str(ws), "simulate", "mira", "--reps",
                        str(args.reps), "--out", str(csv)], check=True, capture_output=True)
        subprocess.run([binary, "--workspace", str(ws), "import", str(csv), "--name", "mira"],
                       check=True, capture_output=True)
        table = pcsv.read_csv(csv).drop_columns(["split"])
        ids = table.column("object_id").to_pylist()
        bucket = pa.array([zlib.crc32(i.encode()) % args.partitions for i in ids], pa.int64())
        data = root / "data"
        pq.write_to_dataset(table.append_column("bucket", bucket), data, partition_cols=["bucket"])
        print(f"{14 * args.reps} objects, {args.partitions} partitions, "
              f"{folder_bytes(data) / 1e6:.1f} MB of input Parquet")
        for r in range(args.rounds):
            runs = [("dfr mine --out", lambda o: dfr_mine(binary, ws, o / "t.parquet"))]
            runs += [(f"dask, {w} worker{'s' * (w > 1)}", lambda o, w=w: cluster_mine(w, data, o))
                     for w in (1, 2)]
            for name, run in runs:
                out = root / f"out-{r}-{name.replace(' ', '_')}"
                out.mkdir()
                print(json.dumps({"round": r, "run": name, **run(out)}), flush=True)


if __name__ == "__main__":
    main()
