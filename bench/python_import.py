#!/usr/bin/env python3
"""Importing a 100,000-object DataFrame with `dfr.Workspace.import_frame`, beside writing the
same table to Parquet with pyarrow (docs/performance.md, "The Python package").

Each repetition runs the four timings one after the other, alternating, so that a shared
machine's load falls on all of them, each after `os.sync()` (the previous file written back): pyarrow's `write_table` of the Arrow table (its default
Snappy compression), `import_frame` of that table (validation and the dataset's Parquet file
with its catalog row), and the same two from the pandas DataFrame (pyarrow's conversion
included in both). Usage: DFR_PLUGIN_PATH is not needed (no plugin runs);

    python bench/python_import.py [--objects 100000] [--readings 20] [--sensors 4] [--reps 3]
                                  [--cli target/release/dfr]

With `--cli`, each repetition also times `dfr import` (the whole process) of the file pyarrow
has just written, so that the CLI's import of a Parquet file is measured in the same minute.
"""

import argparse
import os
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

import dfr


def frame(objects: int, readings: int, sensors: int, seed: int = 0) -> pa.Table:
    rng = np.random.default_rng(seed)
    rows = objects * readings
    ids = np.repeat(np.arange(objects), readings)
    columns = {
        "object_id": pa.array([f"o{i}" for i in range(objects)]).take(pa.array(ids)),
        "label": pa.array([f"c{i % 10}" for i in range(objects)]).take(pa.array(ids)),
        "t": pa.array(np.tile(np.arange(1, readings + 1, dtype=np.int64), objects)),
    }
    for s in range(sensors):
        columns[f"s{s}"] = pa.array(rng.normal(size=rows).cumsum())
    return pa.table(columns)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--objects", type=int, default=100_000)
    ap.add_argument("--readings", type=int, default=20)
    ap.add_argument("--sensors", type=int, default=4)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--cli", type=Path, default=None,
                    help="a dfr binary: also time `dfr import` of pyarrow's file")
    args = ap.parse_args()
    table = frame(args.objects, args.readings, args.sensors)
    df = table.to_pandas()
    print(f"{args.objects} objects × {args.readings} readings × {args.sensors} sensors: "
          f"{table.num_rows} rows, {table.nbytes / 1e6:.0f} MB in Arrow")
    scratch = Path(tempfile.mkdtemp(prefix="dfr-bench-"))
    runs = {"pyarrow write_table (Arrow)": [], "dfr import_frame (Arrow)": [],
            "pyarrow write_table (pandas)": [], "dfr import_frame (pandas)": []}
    if args.cli:
        runs["dfr import (CLI, Parquet file)"] = []
    try:
        for rep in range(args.reps):
            def timed(name, call):
                # Each timing starts with the previous one's file on the disk: the kernel's
                # writeback of one write (pyarrow's or dfr's) does not fall in the next one's time.
                os.sync()
                started = time.perf_counter()
                call()
                runs[name].append(time.perf_counter() - started)

            timed("pyarrow write_table (Arrow)",
                  lambda: pq.write_table(table, scratch / f"a{rep}.parquet"))
            timed("dfr import_frame (Arrow)",
                  lambda: dfr.Workspace(scratch / f"wa{rep}", progress=False)
                  .import_frame(table, name="bench"))
            timed("pyarrow write_table (pandas)",
                  lambda: pq.write_table(pa.Table.from_pandas(df), scratch / f"p{rep}.parquet"))
            timed("dfr import_frame (pandas)",
                  lambda: dfr.Workspace(scratch / f"wp{rep}", progress=False)
                  .import_frame(df, name="bench"))
            if args.cli:
                timed("dfr import (CLI, Parquet file)",
                      lambda: subprocess.run(
                          [str(args.cli), "import", str(scratch / f"a{rep}.parquet"),
                           "--name", "bench", "--workspace", str(scratch / f"wc{rep}")],
                          check=True, stdout=subprocess.DEVNULL))
            if rep == 0:
                sizes = ((scratch / "a0.parquet").stat().st_size,
                         sum(p.stat().st_size for p in (scratch / "wa0" / "datasets").iterdir()))
            # Each repetition's files go before the next: what the page cache holds stays the
            # same from one repetition to the next.
            for written in scratch.iterdir():
                if written.is_dir():
                    shutil.rmtree(written)
                else:
                    written.unlink()
        for name, seconds in runs.items():
            print(f"{name:30s} median {statistics.median(seconds):6.2f} s  "
                  f"(runs: {', '.join(f'{s:.2f}' for s in seconds)})")
        for source in ("Arrow", "pandas"):
            ratio = (statistics.median(runs[f"dfr import_frame ({source})"])
                     / statistics.median(runs[f"pyarrow write_table ({source})"]))
            print(f"import_frame / write_table ({source}): {ratio:.2f}")
        if args.cli:
            ratio = (statistics.median(runs["dfr import (CLI, Parquet file)"])
                     / statistics.median(runs["pyarrow write_table (Arrow)"]))
            print(f"dfr import (CLI) / write_table (Arrow): {ratio:.2f}")
        print(f"sizes: pyarrow {sizes[0] / 1e6:.1f} MB, dfr dataset {sizes[1] / 1e6:.1f} MB")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
