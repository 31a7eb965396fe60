#!/usr/bin/env python3
"""dfr beside its Python peers (numpy, scikit-learn, pyarrow), on the same machine, the same
data and in one run: prints, for every work item, dfr's time, the peer's time and their ratio.

    bench/.venv/bin/python bench/peers.py [--quick] [--items a,b,c,d,e,m,r,s,l] [--json FILE]

Items (issue #7; docs/performance.md has the last figures and what each one measures):

  a  dFr on synthetic panels (N=100 000 x V=12 x T=10 and N=10 000 x V=64 x T=50), in memory and
     from Parquet: a vectorised numpy implementation of the definition (DESIGN.md 2.4) against
     dfr's miner (the `peer` bench program of plugins/dfr), and the machine's limit for writing
     the output (a plain parallel write of as many f64 values);
  b  the same panels through `dfr mine` as a whole process (after `dfr import`), against a
     Python script doing the same work (read, min-max, dFr, the trends and their summaries
     written to Parquet), with each process's peak memory;
  k  the same panels through `dfr mine` beside a compact numpy peer (read, resample, min-max on
     the whole dataset, dFr of every pair, one row per object with its values in a fixed-size
     list column), three alternating runs each, medians, with the bytes written per value;
  m  `dfr mine` on a 1 000 000-object panel: peak memory (and against the 100 000-object run);
  c  PCA and the MLP on the BasicMotions and MIRA feature sets with the paper's architectures:
     scikit-learn's PCA and MLPClassifier against dfr's (the `peer` bench programs of
     plugins/pca and plugins/mlp) on the very same matrices;
  d  `dfr experiment BasicMotions --reps 10 --features raw,pca,dfr` against the same protocol in
     Python (bench/peers.py's `experiment-peer`, both cores through joblib);
  e  importing a 1 GB long CSV: `dfr import` against pyarrow (read the CSV, write Parquet), with
     each process's peak memory.
  r  the MiniRocket transform (fit, and transform of every series) on BasicMotions and on
     640 x 12 x 200 random walks: aeon's numba `MiniRocket` against dfr's (the `peer` bench
     program of plugins/minirocket), 9 996 features (needs aeon in the venv; not in the default
     --items).
  s  a whole study (issue #16): `dfr experiment` of a 644-object, 12-sensor simulated dataset
     (`dfr simulate mira --reps 46`), six feature sets x 10 repetitions, the stock MLP with
     early stopping (`--set early_stopping=true`), against the same study in Python
     (`study-peer`: the same splits, read from dfr's JSON; scikit-learn's MLPClassifier with the
     same architecture, online SGD and stopping rule; both cores through joblib);
  l  dfr's ridge and logistic against scikit-learn's RidgeClassifierCV and LogisticRegression
     (standardised; the same alphas, C and iterations), raw and summary features of
     BasicMotions and the simulated MIRA, 10 repetitions on the same splits, whole processes.
     s and l are not in the default --items.

dfr runs from the release build (`cargo build --release --workspace`, which this script runs
first) and the peer programs from `cargo bench --no-run`. Peak memory is each child process's
ru_maxrss (what /usr/bin/time -v reports as "Maximum resident set size"). Nothing here is part
of `cargo test`.
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# GNU time (Debian package `time`), for each command's peak memory.
TIME = "/usr/bin/time"
EPSILON = 0.01


# ---------------------------------------------------------------------------------------------
# Processes


def run_measured(cmd, env=None):
    """Runs `cmd` under /usr/bin/time; returns (seconds, peak RSS in MiB, stdout).

    The peak is GNU time's "Maximum resident set size" (ru_maxrss of the command). It is not
    taken from this process's wait4: a child forked from a Python process holding large arrays
    counts the parent's pages until it execs."""
    import tempfile

    with tempfile.NamedTemporaryFile("r", suffix=".time") as report:
        timed = [TIME, "-f", "%e %M", "-o", report.name, *[str(c) for c in cmd]]
        started = time.perf_counter()
        proc = subprocess.run(timed, capture_output=True, text=True, env={**os.environ, **(env or {})})
        seconds = time.perf_counter() - started
        if proc.returncode != 0:
            raise RuntimeError(f"{' '.join(map(str, cmd))} failed ({proc.returncode}):\n{proc.stderr}")
        fields = report.read().split()
    return seconds, int(fields[-1]) / 1024.0, proc.stdout


def cargo_bench_program(package, bench):
    """Builds a bench target and returns its executable's path."""
    cmd = ["cargo", "bench", "--no-run", "-p", package, "--bench", bench, "--message-format=json"]
    out = subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, text=True).stdout
    for line in out.splitlines():
        msg = json.loads(line)
        if msg.get("reason") == "compiler-artifact" and msg.get("executable"):
            if msg["target"]["name"] == bench and msg["package_id"].find(package) >= 0:
                return msg["executable"]
    raise RuntimeError(f"no executable for {package} --bench {bench}")


class Dfr:
    """The release `dfr` binary on a workspace of its own."""

    def __init__(self, workspace):
        self.binary = ROOT / "target" / "release" / "dfr"
        self.workspace = workspace

    def cmd(self, *args):
        return [self.binary, "--workspace", self.workspace, *args]

    def measured(self, *args):
        return run_measured(self.cmd(*args))


# ---------------------------------------------------------------------------------------------
# The dFr definition in numpy (DESIGN.md 2.4)


def pair_indices(v):
    import numpy as np

    return np.triu_indices(v, 1)


def dfr_numpy(x, out, chunk):
    """dFr of every pair a < b of the panel x (objects x T x V) into out (objects x T-1 x pairs),
    literally: r_t = (min + eps) / (max + eps), dFr_t = ln(r_t / r_{t+1}); chunks of objects keep
    the temporaries small (and in cache as far as numpy can)."""
    import numpy as np

    a, b = pair_indices(x.shape[2])
    for i in range(0, len(x), chunk):
        c = x[i : i + chunk]
        xa, xb = c[:, :, a], c[:, :, b]
        r = (np.minimum(xa, xb) + EPSILON) / (np.maximum(xa, xb) + EPSILON)
        np.log(r[:, :-1] / r[:, 1:], out=out[i : i + chunk])


def chunk_for(t, v):
    """Objects per numpy chunk: about 2 M pair values per temporary."""
    pairs = v * (v - 1) // 2
    return max(1, 2_000_000 // (t * pairs))


def write_panel_parquet(x, path):
    """The panel as a long Parquet table: object_id, label, t, s0 … (the layout `dfr import`
    reads)."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    n, t, v = x.shape
    ids = np.repeat(np.arange(n), t)
    table = pa.table(
        {
            "object_id": pa.array([f"o{i}" for i in range(n)]).take(pa.array(ids)),
            "label": pa.array([f"c{i % 14}" for i in range(n)]).take(pa.array(ids)),
            "t": pa.array(np.tile(np.arange(t, dtype=np.int64), n)),
            **{f"s{j}": pa.array(x[:, :, j].reshape(-1)) for j in range(v)},
        }
    )
    pq.write_table(table, path, compression="zstd")


def read_panel_parquet(path):
    """Reads a long Parquet panel back into objects x T x V (every object the same length)."""
    import numpy as np
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    sensors = [c for c in table.column_names if c not in ("object_id", "label", "split", "t")]
    n = len(pc.unique(table["object_id"]))
    x = np.stack([table[c].to_numpy() for c in sensors], axis=1)
    return x.reshape(n, len(x) // n, len(sensors))


# ---------------------------------------------------------------------------------------------
# Item a: dFr in memory and from Parquet


def item_a(ctx, shapes):
    import numpy as np

    rows = []
    for n, v, t in shapes:
        name = f"{n}x{v}x{t}"
        rng = np.random.default_rng(0)
        x = rng.random((n, t, v))
        panel = ctx.work / f"panel{name}.f64"
        x.tofile(panel)
        parquet = ctx.work / f"panel{name}.parquet"
        write_panel_parquet(x, parquet)
        ctx.panels[name] = parquet
        pairs = v * (v - 1) // 2
        values = n * (t - 1) * pairs
        # dfr first (its own process: the numpy output is not yet allocated).
        _, rss, out = run_measured(
            [ctx.dfr_peer, "dense", "--panel", panel, "--objects", n, "--timepoints", t,
             "--sensors", v, "--reps", ctx.reps]
        )
        d = json.loads(out)
        _, _, out = run_measured([ctx.dfr_peer, "parquet", "--file", parquet, "--reps", 3])
        dp = json.loads(out)
        # numpy, in memory, into a preallocated output (first run warms it).
        y = np.empty((n, t - 1, pairs))
        chunk = chunk_for(t, v)
        times = []
        for _ in range(max(2, ctx.reps // 2)):
            started = time.perf_counter()
            dfr_numpy(x, y, chunk)
            times.append(time.perf_counter() - started)
        numpy_sum = float(np.nansum(y))
        del y
        # numpy from Parquet: read, reshape, mine into a new output.
        ptimes = []
        for _ in range(2):
            started = time.perf_counter()
            xp = read_panel_parquet(parquet)
            yp = np.empty((xp.shape[0], t - 1, pairs))
            dfr_numpy(xp, yp, chunk)
            ptimes.append(time.perf_counter() - started)
            del xp, yp
        agree = abs(d["sum"] - numpy_sum) <= 1e-9 * max(1.0, abs(numpy_sum))
        agree_p = abs(dp["sum"] - numpy_sum) <= 1e-9 * max(1.0, abs(numpy_sum))
        mine, peer = min(d["mine"]), min(times)
        write = min(min(d["write_stores"]), min(d["write_memset"]))
        rows.append(
            row(f"a  dFr in memory {name} ({values / 1e6:.1f} M values)", mine, peer,
                f"sums agree: {agree}; write limit {write * 1e3:.1f} ms → "
                f"{mine / write:.2f}× the limit; dfr peak {rss:.0f} MiB")
        )
        rows.append(
            row(f"a  dFr from Parquet {name}", min(dp["total"]), min(ptimes),
                f"sums agree: {agree_p}; dfr reading {min(dp['read']):.3f} s")
        )
        ctx.extra[f"write_limit_{name}"] = write
        del x
    return rows


# ---------------------------------------------------------------------------------------------
# Item b: `dfr mine` as a whole process, and its Python equivalent


def mine_peer(args):
    """The Python equivalent of `dfr mine` (run as its own process by item b): reads the panel,
    min-max scales every sensor over all objects (`--normalise whole`), mines every pair, and
    writes the trends (object_id, label, split, a, b, t, dfr) and per-trend summaries (peak t,
    peak value, mean, max |dFr|) to Parquet, chunk by chunk so that memory stays bounded."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    table = pq.read_table(args.file)
    sensors = [c for c in table.column_names if c not in ("object_id", "label", "split", "t")]
    ids = table["object_id"].combine_chunks()
    labels = table["label"].combine_chunks()
    n = len(pc.unique(ids))
    x = np.stack([table[c].to_numpy() for c in sensors], axis=1)
    t = len(x) // n
    x = x.reshape(n, t, len(sensors))
    lo, hi = np.nanmin(x, axis=(0, 1)), np.nanmax(x, axis=(0, 1))
    span = np.where(hi > lo, hi - lo, 1.0)
    x = np.where(hi > lo, np.clip((x - lo) / span, 0, 1), 0.0)
    a, b = pair_indices(len(sensors))
    pairs = len(a)
    names = pa.array(sensors)
    object_ids = ids.take(pa.array(np.arange(n) * t))
    object_labels = labels.take(pa.array(np.arange(n) * t))
    schema = pa.schema(
        [("object_id", pa.string()), ("label", pa.string()), ("split", pa.string()),
         ("a", pa.string()), ("b", pa.string()), ("t", pa.int64()), ("dfr", pa.float64())]
    )
    chunk = max(1, 4_000_000 // ((t - 1) * pairs))
    writer = pq.ParquetWriter(args.out, schema, compression="zstd")
    summaries = []
    for i in range(0, n, chunk):
        c = x[i : i + chunk]
        m = len(c)
        y = np.empty((m, t - 1, pairs))
        dfr_numpy(c, y, m)
        rows = m * (t - 1) * pairs
        obj = np.repeat(np.arange(i, i + m), (t - 1) * pairs)
        pair = np.tile(np.arange(pairs), m * (t - 1))
        batch = pa.table(
            {
                "object_id": object_ids.take(pa.array(obj)).cast(pa.string()),
                "label": object_labels.take(pa.array(obj)).cast(pa.string()),
                "split": pa.nulls(rows, pa.string()),
                "a": names.take(pa.array(a[pair])),
                "b": names.take(pa.array(b[pair])),
                "t": pa.array(np.tile(np.repeat(np.arange(1, t, dtype=np.int64), pairs), m)),
                "dfr": pa.array(y.reshape(-1)),
            },
            schema=schema,
        )
        writer.write_table(batch)
        mag = np.abs(y)
        peak = mag.argmax(axis=1)
        summaries.append(
            pa.table(
                {
                    "object": np.repeat(np.arange(i, i + m), pairs),
                    "pair": np.tile(np.arange(pairs), m),
                    "peak_t": (peak + 1).reshape(-1),
                    "peak_value": np.take_along_axis(y, peak[:, None, :], 1).reshape(-1),
                    "mean": y.mean(axis=1).reshape(-1),
                    "max_abs": mag.max(axis=1).reshape(-1),
                }
            )
        )
    writer.close()
    pq.write_table(pa.concat_tables(summaries), args.out + ".summaries.parquet", compression="zstd")


def mine_compact_peer(args):
    """The compact Python peer of `dfr mine` (item k, issue #17): reads the long Parquet panel,
    resamples every object to T points by picking round(linspace(0, L-1, T)), min-max scales
    every sensor over all objects (`--normalise whole`), mines every pair and writes one row per
    object (object_id, label, and its (T-1) x pairs dFr values, t-major, in one fixed-size list
    column of float64), zstd, chunk by chunk."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    t_out = args.timepoints
    table = pq.read_table(args.file)
    sensors = [c for c in table.column_names if c not in ("object_id", "label", "split", "t")]
    ids = table["object_id"].combine_chunks()
    # Objects are contiguous (as dfr import stores them): their starts and lengths.
    change = np.flatnonzero(pc.not_equal(ids[1:], ids[:-1]).to_numpy(zero_copy_only=False)) + 1
    starts = np.concatenate([[0], change])
    lengths = np.diff(np.concatenate([starts, [len(ids)]]))
    picks = np.rint(np.linspace(0, 1, t_out)[None, :] * (lengths[:, None] - 1)).astype(np.int64)
    rows = (starts[:, None] + picks).reshape(-1)
    x = np.stack([table[c].to_numpy()[rows] for c in sensors], axis=1)
    n, v = len(starts), len(sensors)
    x = x.reshape(n, t_out, v)
    lo, hi = np.nanmin(x, axis=(0, 1)), np.nanmax(x, axis=(0, 1))
    span = np.where(hi > lo, hi - lo, 1.0)
    x = np.where(hi > lo, np.clip((x - lo) / span, 0, 1), 0.0)
    pairs = v * (v - 1) // 2
    width = (t_out - 1) * pairs
    object_ids = ids.take(pa.array(starts))
    labels = table["label"].combine_chunks().take(pa.array(starts))
    schema = pa.schema([("object_id", pa.string()), ("label", pa.string()),
                        ("dfr", pa.list_(pa.float64(), width))])
    chunk = max(1, 4_000_000 // width)
    writer = pq.ParquetWriter(args.out, schema, compression="zstd")
    for i in range(0, n, chunk):
        c = x[i : i + chunk]
        m = len(c)
        y = np.empty((m, t_out - 1, pairs))
        dfr_numpy(c, y, m)
        values = pa.FixedSizeListArray.from_arrays(pa.array(y.reshape(-1)), width)
        writer.write_table(pa.table({"object_id": object_ids[i : i + m],
                                     "label": labels[i : i + m], "dfr": values}, schema=schema))
    writer.close()


def item_k(ctx, shapes):
    """`dfr mine` as a whole process beside the compact peer (issue #17), three alternating runs
    each (dfr with --force: it would otherwise reuse its run), medians; with the bytes each
    writes (dfr: the run's folder and the catalog's growth)."""
    import statistics

    rows = []
    for n, v, t in shapes:
        name = f"{n}x{v}x{t}"
        parquet = ctx.panels.get(name)
        if parquet is None:
            import numpy as np

            parquet = ctx.work / f"panel{name}.parquet"
            write_panel_parquet(np.random.default_rng(0).random((n, t, v)), parquet)
        dataset = f"compact{name}"
        ctx.dfr.measured("import", parquet, "--name", dataset)
        catalog = ctx.work / "workspace" / "catalog.sqlite"
        out = ctx.work / f"peer-compact{name}.parquet"
        dfr_times, peer_times, written, rss = [], [], [], []
        for _ in range(3):
            before = catalog.stat().st_size
            secs, mem, text = ctx.dfr.measured("mine", dataset, "--timepoints", t, "--json",
                                               "--force")
            report = json.loads(text)
            run_dir = ctx.work / "workspace" / "runs" / str(report["run"])
            files = sum(f.stat().st_size for f in run_dir.iterdir())
            written.append((files + catalog.stat().st_size - before) / report["dfr_values"])
            dfr_times.append(secs)
            rss.append(mem)
            forget_runs(ctx)
            psecs, _, _ = run_measured([sys.executable, __file__, "mine-compact-peer", "--file",
                                        parquet, "--out", out, "--timepoints", t])
            peer_times.append(psecs)
            peer_bytes = out.stat().st_size
            out.unlink(missing_ok=True)
        values = report["dfr_values"]
        rows.append(
            row(f"k  dfr mine {name} ({values / 1e6:.1f} M values) beside the compact peer, "
                "whole process, median of 3 alternating", statistics.median(dfr_times),
                statistics.median(peer_times),
                f"dfr writes {statistics.median(written):.2f} bytes a value, the peer "
                f"{peer_bytes / values:.2f}; peak memory dfr {max(rss):.0f} MiB")
        )
    return rows


def item_b(ctx, shapes):
    rows = []
    for n, v, t in shapes:
        name = f"{n}x{v}x{t}"
        parquet = ctx.panels.get(name)
        if parquet is None:
            import numpy as np

            parquet = ctx.work / f"panel{name}.parquet"
            write_panel_parquet(np.random.default_rng(0).random((n, t, v)), parquet)
        dataset = f"syn{name}"
        ctx.dfr.measured("import", parquet, "--name", dataset)
        secs, rss, out = ctx.dfr.measured("mine", dataset, "--timepoints", t, "--json")
        report = json.loads(out)
        forget_runs(ctx)
        trends = ctx.work / f"peer-trends{name}.parquet"
        psecs, prss, _ = run_measured(
            [sys.executable, __file__, "mine-peer", "--file", parquet, "--out", trends]
        )
        for f in (trends, Path(str(trends) + ".summaries.parquet")):
            f.unlink(missing_ok=True)
        rows.append(
            row(f"b  dfr mine {name} ({report['dfr_values'] / 1e6:.1f} M trends), whole process",
                secs, psecs, f"peak memory dfr {rss:.0f} MiB, Python {prss:.0f} MiB")
        )
        ctx.extra[f"mine_rss_{name}"] = rss
    return rows


def forget_runs(ctx):
    """Deletes the mined trends of the workspace's runs (gigabytes at these sizes; the catalog
    keeps the runs, which nothing here reads again)."""
    import shutil

    runs = ctx.work / "workspace" / "runs"
    if runs.exists():
        for run_dir in runs.iterdir():
            shutil.rmtree(run_dir, ignore_errors=True)


def item_m(ctx, objects):
    """Peak memory of `dfr mine` on a large panel (V=12, T=10), next to the 100 000-object run."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    v, t = 12, 10
    parquet = ctx.work / f"panel{objects}x{v}x{t}.parquet"
    schema = None
    writer = None
    rng = np.random.default_rng(1)
    step = 100_000
    for first in range(0, objects, step):
        m = min(step, objects - first)
        x = rng.random((m, t, v))
        ids = np.repeat(np.arange(first, first + m), t)
        batch = pa.table(
            {
                "object_id": pa.array(np.char.add("o", ids.astype(str))),
                "label": pa.array(np.char.add("c", (ids % 14).astype(str))),
                "t": pa.array(np.tile(np.arange(t, dtype=np.int64), m)),
                **{f"s{j}": pa.array(x[:, :, j].reshape(-1)) for j in range(v)},
            }
        )
        if writer is None:
            schema = batch.schema
            writer = pq.ParquetWriter(parquet, schema, compression="zstd")
        writer.write_table(batch)
    writer.close()
    dataset = f"big{objects}"
    isecs, irss, _ = ctx.dfr.measured("import", parquet, "--name", dataset)
    secs, rss, out = ctx.dfr.measured("mine", dataset, "--timepoints", t, "--json")
    report = json.loads(out)
    forget_runs(ctx)
    small = ctx.extra.get(f"mine_rss_100000x{v}x{t}")
    note = f"peak memory {rss:.0f} MiB (target < 256 MiB)"
    if small:
        note += f"; at 100 000 objects {small:.0f} MiB"
    return [
        row(f"m  dfr import {objects} objects ({objects * t} rows) Parquet", isecs, None,
            f"peak memory {irss:.0f} MiB"),
        row(f"m  dfr mine {objects} objects ({report['dfr_values'] / 1e6:.0f} M trends)", secs,
            None, note),
    ]


# ---------------------------------------------------------------------------------------------
# Features (item c and d): the protocol of docs/experiments.md in numpy


def load_long_csv(path):
    """A long CSV (object_id, label, [split,] t, sensors…) as a list of (id, label, readings
    L x V) with discrete (text) sensors encoded (i + 0.5) / k over their sorted states."""
    import numpy as np
    import pyarrow.csv as pacsv

    table = pacsv.read_csv(path)
    keys = {"object_id", "label", "split", "t"}
    sensors = [c for c in table.column_names if c not in keys]
    columns = []
    for c in sensors:
        col = table[c]
        if str(col.type) in ("string", "large_string"):
            values = col.to_pylist()
            states = sorted({s for s in values if s not in (None, "")})
            code = {s: (i + 0.5) / len(states) for i, s in enumerate(states)}
            columns.append(np.array([code.get(s, np.nan) for s in values], dtype=float))
        else:
            columns.append(col.to_numpy(zero_copy_only=False).astype(float))
    x = np.stack(columns, axis=1)
    ids = table["object_id"].to_pylist()
    labels = table["label"].to_pylist()
    ts = table["t"].to_numpy(zero_copy_only=False).astype(float)
    objects, start = [], 0
    for i in range(1, len(ids) + 1):
        if i == len(ids) or ids[i] != ids[start]:
            order = np.argsort(ts[start:i], kind="stable")
            objects.append((str(ids[start]), str(labels[start]), x[start:i][order]))
            start = i
    discrete = [str(table[c].type) in ("string", "large_string") for c in sensors]
    return objects, np.array(discrete)


def resample_pick(readings, t):
    """The readings at round(linspace(0, L-1, T)), rounding half away from zero."""
    import numpy as np

    n = len(readings)
    idx = np.floor(np.arange(t) * (n - 1) / (t - 1) + 0.5).astype(int)
    return readings[np.minimum(idx, n - 1)]


def stratified(labels, share, seed):
    """A stratified split: per class, round(share * n) objects (at least one) held out."""
    import numpy as np

    rng = np.random.default_rng(seed)
    test = np.zeros(len(labels), dtype=bool)
    for c in sorted(set(labels)):
        idx = np.array([i for i, l in enumerate(labels) if l == c])
        rng.shuffle(idx)
        k = min(max(1, int(np.floor(len(idx) * share + 0.5))), len(idx) - 1)
        test[idx[:k]] = True
    return test


def feature_sets(objects, discrete, test, t=10, theta=0.05, share=0.5, every_pair=False):
    """The normalised readings (V·T) and the selected dFr trends of a split, everything fitted on
    the training objects: min-max per continuous sensor (clipped), the dFr of every pair, and the
    pairs whose max |dFr| reaches theta in at least `share` of the training objects. With
    `every_pair`, also the trends of every pair (objects x T-1 x pairs), unselected."""
    import numpy as np

    x = np.stack([resample_pick(r, t) for _, _, r in objects])  # objects x T x V
    train = ~test
    lo = np.nanmin(x[train], axis=(0, 1))
    hi = np.nanmax(x[train], axis=(0, 1))
    span = np.where(hi > lo, hi - lo, 1.0)
    scaled = np.where(hi > lo, np.clip((x - lo) / span, 0, 1), 0.0)
    norm = np.where(discrete, x, scaled)
    raw = np.nan_to_num(norm.transpose(0, 2, 1).reshape(len(x), -1))  # sensor-major, like dfr
    a, b = pair_indices(x.shape[2])
    y = np.empty((len(x), t - 1, len(a)))
    dfr_numpy(norm, y, len(x))
    y = np.nan_to_num(y)
    passes = (np.abs(y) >= theta).any(axis=1)  # objects x pairs
    keep = passes[train].mean(axis=0) >= share
    trends = y[:, :, keep].transpose(0, 2, 1).reshape(len(x), -1)  # pair-major, like dfr
    if every_pair:
        return raw, trends, y
    return raw, trends


def classes_of(objects):
    names = sorted({l for _, l, _ in objects})
    return names, [names.index(l) for _, l, _ in objects]


def sk_mlp(hidden, epochs, seed=0):
    from sklearn.neural_network import MLPClassifier

    return MLPClassifier(
        hidden_layer_sizes=(hidden,), activation="logistic", solver="sgd",
        learning_rate_init=0.3, momentum=0.2, nesterovs_momentum=False, batch_size=1,
        max_iter=epochs, alpha=0.0, tol=0.0, n_iter_no_change=epochs + 1, shuffle=True,
        random_state=seed,
    )


def write_matrices(prefix, xtr, ytr, xte, yte):
    import numpy as np

    for suffix, m in (("xtr", xtr), ("ytr", ytr), ("xte", xte), ("yte", yte)):
        np.ascontiguousarray(m, dtype=np.float64).tofile(f"{prefix}_{suffix}.f64")


# ---------------------------------------------------------------------------------------------
# Item c: PCA and the MLP on the feature sets


def item_c(ctx):
    import warnings

    import numpy as np
    from sklearn.decomposition import PCA
    from sklearn.exceptions import ConvergenceWarning
    from threadpoolctl import threadpool_limits

    warnings.filterwarnings("ignore", category=ConvergenceWarning)
    mira_csv = ctx.work / "mira.csv"
    if not mira_csv.exists():
        run_measured(ctx.dfr.cmd("simulate", "mira", "--out", mira_csv))
    datasets = {
        "BasicMotions": ROOT / "tests" / "data" / "BasicMotions.csv",
        "MIRA": mira_csv,
    }
    rows = []
    for name, path in datasets.items():
        objects, discrete = load_long_csv(path)
        names, y = classes_of(objects)
        y = np.array(y, dtype=float)
        test = stratified([l for _, l, _ in objects], 0.25, 0)
        raw, trends = feature_sets(objects, discrete, test)
        sets = {"raw": (raw, 0.5), "dfr": (trends, 0.7)}
        if name == "MIRA" and trends.shape[1] > 240:
            sets["dfr"] = (trends[:, :240], 166 / 240)  # the paper's 240-166-14
        for set_name, (features, ratio) in sets.items():
            xtr, xte = features[~test], features[test]
            ytr, yte = y[~test], y[test]
            inputs = features.shape[1]
            hidden = max(1, int(np.floor(inputs * ratio + 0.5)))
            prefix = str(ctx.work / f"{name}-{set_name}")
            write_matrices(prefix, xtr, ytr, xte, yte)
            arch = f"{inputs}-{hidden}-{len(names)}"
            # PCA (variance 0.95): best of many fits.
            _, _, out = run_measured([ctx.pca_peer, "--prefix", prefix, "--inputs", inputs,
                                      "--reps", 200])
            dp = json.loads(out)
            # The best of one BLAS thread and the default (both cores).
            times = []
            for limit in (1, None):
                with threadpool_limits(limits=limit):
                    for _ in range(100):
                        started = time.perf_counter()
                        pca = PCA(n_components=0.95).fit(xtr)
                        times.append(time.perf_counter() - started)
            rows.append(
                row(f"c  PCA fit {name} {set_name} ({len(xtr)}×{inputs})", min(dp["seconds"]),
                    min(times), f"components dfr {dp['components']}, sklearn {pca.n_components_}")
            )
            # The MLP, same architecture, batch 1, epochs.
            _, _, out = run_measured([ctx.mlp_peer, "--prefix", prefix, "--inputs", inputs,
                                      "--classes", len(names), "--hidden", hidden,
                                      "--epochs", ctx.epochs, "--reps", 2])
            dm = json.loads(out)
            # One BLAS thread: scikit-learn's fastest for online updates (with two, every
            # 1-row product is split across threads and an epoch is several times slower).
            with threadpool_limits(limits=1):
                clf = sk_mlp(hidden, ctx.epochs)
                started = time.perf_counter()
                clf.fit(xtr, ytr.astype(int))
                sk_times = [(time.perf_counter() - started) / clf.n_iter_]
                sk_acc = float((clf.predict(xte) == yte.astype(int)).mean())
            per_epoch = min(dm["seconds"]) / ctx.epochs
            rows.append(
                row(f"c  MLP epoch {name} {set_name} {arch} ({len(xtr)} objects, batch 1)",
                    per_epoch, min(sk_times),
                    f"{ctx.epochs} epochs; test accuracy dfr {dm['accuracy']:.3f}, "
                    f"sklearn {sk_acc:.3f}")
            )
    return rows


# ---------------------------------------------------------------------------------------------
# Item r: the MiniRocket transform


def item_r(ctx):
    """aeon's MiniRocket (numba, after a warm-up call that compiles it) against dfr's (the
    `peer` bench program of plugins/minirocket) on the very same series: BasicMotions and
    random walks of 640 objects x 12 channels x 200 readings; 9 996 features; the best of 5
    fits and of 5 transforms of every series, aeon with n_jobs = 1 and 2 (the best counts),
    dfr on its rayon pool (both cores)."""
    import numpy as np
    from aeon.transformations.collection.convolution_based import MiniRocket

    peer = cargo_bench_program("dfr-plugin-minirocket", "peer")
    objects, _ = load_long_csv(ROOT / "tests" / "data" / "BasicMotions.csv")
    sets = {
        "BasicMotions": np.stack([x.T for _, _, x in objects]),
        "random walks": np.cumsum(np.random.default_rng(0).normal(size=(640, 12, 200)), axis=2),
    }
    rows = []
    for name, x in sets.items():
        n, c, length = x.shape
        path = ctx.work / f"minirocket-{name.replace(' ', '-')}.f64"
        x.astype("<f8").tofile(path)
        _, _, out = run_measured([peer, "--file", path, "--objects", n, "--channels", c,
                                  "--length", length, "--reps", 5])
        d = json.loads(out)
        x32 = x.astype(np.float32)
        fit, transform = [], []
        for jobs in (1, 2):
            MiniRocket(random_state=0, n_jobs=jobs).fit(x32).transform(x32)  # compile
            for _ in range(5):
                started = time.perf_counter()
                model = MiniRocket(random_state=0, n_jobs=jobs).fit(x32)
                fit.append(time.perf_counter() - started)
                started = time.perf_counter()
                features = model.transform(x32)
                transform.append(time.perf_counter() - started)
        shape = f"{n}×{c}×{length}"
        rows.append(row(f"r  MiniRocket fit {name} ({shape})", min(d["fit"]), min(fit),
                        f"{d['features']} features (aeon {features.shape[1]})"))
        rows.append(row(f"r  MiniRocket transform {name} ({shape})", min(d["transform"]),
                        min(transform), "every series, 9 996 features"))
    return rows


# ---------------------------------------------------------------------------------------------
# Item d: a whole experiment


def experiment_fit(job):
    """One repetition of one feature set (run by joblib in a worker)."""
    import warnings

    import numpy as np
    from sklearn.decomposition import PCA
    from sklearn.exceptions import ConvergenceWarning

    warnings.filterwarnings("ignore", category=ConvergenceWarning)
    set_name, seed, features, y, test, epochs = job
    xtr, xte = features[~test], features[test]
    ratio = 0.7 if set_name == "dfr" else 0.5
    if set_name == "pca":
        pca = PCA(n_components=0.95).fit(xtr)
        xtr, xte = pca.transform(xtr), pca.transform(xte)
    hidden = max(1, int(np.floor(xtr.shape[1] * ratio + 0.5)))
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        clf = sk_mlp(hidden, epochs, seed).fit(xtr, y[~test])
    return set_name, seed, float((clf.predict(xte) == y[test]).mean())


def experiment_peer(args):
    """The protocol of `dfr experiment` in Python: R stratified 75/25 splits (seeds 0…R−1),
    min-max fitted on the training part, the raw, PCA and selected-dFr feature sets, an MLP on
    each (sklearn), accuracy mean ± sd. Prints one JSON object."""
    import numpy as np
    from joblib import Parallel, delayed

    objects, discrete = load_long_csv(args.file)
    names, y = classes_of(objects)
    y = np.array(y)
    labels = [l for _, l, _ in objects]
    jobs = []
    for seed in range(args.reps):
        test = stratified(labels, 0.25, seed)
        raw, trends = feature_sets(objects, discrete, test)
        for set_name, features in (("raw", raw), ("pca", raw), ("dfr", trends)):
            jobs.append((set_name, seed, features, y, test, args.epochs))
    results = Parallel(n_jobs=args.jobs)(delayed(experiment_fit)(j) for j in jobs)
    summary = {}
    for set_name in ("raw", "pca", "dfr"):
        acc = [r[2] for r in results if r[0] == set_name]
        summary[set_name] = {"accuracy_mean": float(np.mean(acc)), "accuracy_std": float(np.std(acc, ddof=1))}
    print(json.dumps(summary))


def item_d(ctx):
    dataset = ROOT / "tests" / "data" / "BasicMotions.csv"
    ctx.dfr.measured("import", dataset)
    secs, _, out = ctx.dfr.measured("experiment", "BasicMotions", "--reps", 10, "--features",
                                    "raw,pca,dfr", "--epochs", ctx.epochs, "--json")
    d = json.loads(out)["results"]
    one_thread = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    psecs, _, pout = run_measured([sys.executable, __file__, "experiment-peer", "--file", dataset,
                                   "--reps", 10, "--epochs", ctx.epochs, "--jobs", 2],
                                  env=one_thread)
    p = json.loads(pout)
    acc = lambda r: ", ".join(f"{k} {r[k]['accuracy_mean']:.3f}" for k in ("raw", "pca", "dfr"))
    return [
        row(f"d  experiment BasicMotions, 10 reps × raw,pca,dfr, {ctx.epochs} epochs", secs, psecs,
            f"accuracy dfr: {acc(d)}; Python: {acc(p)}")
    ]


# ---------------------------------------------------------------------------------------------
# Items s and l: a whole study (issue #16) — six feature sets with the MLP, and the linear
# classifiers — on the very splits dfr used (read from its JSON)

STUDY_SETS = ("raw", "pca", "dfr", "dfr+raw", "summary", "summary+raw")
# The MLP both sides run in item s: the stock one (Weka's online SGD: learning rate 0.3,
# momentum 0.2, batch 1, at most 500 epochs) with early stopping on a stratified 10 % validation
# share, patience 10 (dfr counts 10 stale epochs and stops; scikit-learn stops once its count
# exceeds n_iter_no_change, hence 9), the best epoch's network kept.
STUDY_MLP_SETS = ["--set", "early_stopping=true"]


def summary_features(y, t=10):
    """The `summary` stage: per pair (pair-major) the mean dFr, max |dFr|, standard deviation
    (population) and the first peak's t scaled as (t - 1) / (T - 2)."""
    import numpy as np

    mean = y.mean(axis=1)
    max_abs = np.abs(y).max(axis=1)
    std = y.std(axis=1)
    peak_t = np.abs(y).argmax(axis=1) / (t - 2)  # 0-based index i is t = i + 1
    return np.stack([mean, max_abs, std, peak_t], axis=2).reshape(len(y), -1)


def study_matrices(objects, discrete, test):
    """The six feature sets of one split, before PCA (fitted per fit): name -> (matrix, the
    hidden units' share of the inputs, whether PCA comes first)."""
    import numpy as np

    raw, trends, every = feature_sets(objects, discrete, test, every_pair=True)
    summary = summary_features(every)
    return {
        "raw": (raw, 0.5, False),
        "pca": (raw, 0.5, True),
        "dfr": (trends, 0.7, False),
        "dfr+raw": (np.hstack([trends, raw]), 0.7, False),
        "summary": (summary, 0.7, False),
        "summary+raw": (np.hstack([summary, raw]), 0.7, False),
    }


def study_classifier(kind, hidden, seed):
    """scikit-learn's counterpart of dfr's `kind` (mlp with early stopping, ridge, logistic)."""
    import numpy as np
    from sklearn.linear_model import LogisticRegression, RidgeClassifierCV
    from sklearn.neural_network import MLPClassifier
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    if kind == "mlp":
        return MLPClassifier(
            hidden_layer_sizes=(hidden,), activation="logistic", solver="sgd",
            learning_rate_init=0.3, momentum=0.2, nesterovs_momentum=False, batch_size=1,
            alpha=0.0, max_iter=500, early_stopping=True, validation_fraction=0.1,
            n_iter_no_change=9, tol=1e-4, shuffle=True, random_state=seed,
        )
    if kind == "ridge":  # dfr's ridge: standardised, alphas logspace(-3, 3, 13), efficient LOO
        return make_pipeline(StandardScaler(), RidgeClassifierCV(alphas=np.logspace(-3, 3, 13)))
    if kind == "logistic":  # dfr's logistic: standardised, L2, C = 1, L-BFGS, 100 iterations
        return make_pipeline(StandardScaler(), LogisticRegression(C=1.0, max_iter=100, tol=1e-4))
    raise ValueError(kind)


def study_fit(job):
    """One fit of the study (run by joblib in a worker, one BLAS thread): accuracy and the
    seconds of the fit (PCA included) and the prediction."""
    import warnings

    import numpy as np
    from sklearn.decomposition import PCA
    from sklearn.exceptions import ConvergenceWarning
    from threadpoolctl import threadpool_limits

    warnings.filterwarnings("ignore", category=ConvergenceWarning)
    set_name, kind, seed, features, ratio, pca, y, test = job
    started = time.perf_counter()
    with threadpool_limits(limits=1):
        xtr, xte = features[~test], features[test]
        if pca:
            model = PCA(n_components=0.95).fit(xtr)
            xtr, xte = model.transform(xtr), model.transform(xte)
        hidden = max(1, int(np.floor(xtr.shape[1] * ratio + 0.5)))
        clf = study_classifier(kind, hidden, seed).fit(xtr, y[~test])
        accuracy = float((clf.predict(xte) == y[test]).mean())
    epochs = getattr(clf, "n_iter_", None)
    return set_name, kind, seed, accuracy, time.perf_counter() - started, epochs


def study_peer(args):
    """A whole study in Python, as `dfr experiment` runs it: for each of dfr's splits (the
    test objects its JSON lists), the feature sets fitted on the training part (min-max, the dFr
    filter, PCA), each classifier on each set; every fit on its own joblib worker. Prints one JSON
    object: per method the mean accuracy, the fits' seconds and epochs."""
    import numpy as np
    from joblib import Parallel, delayed

    objects, discrete = load_long_csv(args.file)
    names, y = classes_of(objects)
    y = np.array(y)
    ids = [i for i, _, _ in objects]
    splits = json.loads(Path(args.splits).read_text())
    sets = args.features.split(",")
    kinds = args.classifiers.split(",")
    jobs = []
    for seed, test_ids in enumerate(splits):
        held = set(test_ids)
        test = np.array([i in held for i in ids])
        matrices = study_matrices(objects, discrete, test)
        for set_name in sets:
            features, ratio, pca = matrices[set_name]
            for kind in kinds:
                jobs.append((set_name, kind, seed, features, ratio, pca, y, test))
    results = Parallel(n_jobs=args.jobs)(delayed(study_fit)(j) for j in jobs)
    summary = {}
    for set_name in sets:
        for kind in kinds:
            mine = [r for r in results if r[0] == set_name and r[1] == kind]
            acc = [r[3] for r in mine]
            epochs = [r[5] for r in mine if r[5] is not None]
            summary[f"{set_name}/{kind}"] = {
                "accuracy_mean": float(np.mean(acc)),
                "accuracy_std": float(np.std(acc, ddof=1)) if len(acc) > 1 else 0.0,
                "seconds": float(sum(r[4] for r in mine)),
                "epochs_mean": float(np.mean(epochs)) if epochs else None,
            }
    print(json.dumps(summary))


def dfr_study(ctx, dataset, reps, features, classifiers, extra=()):
    """`dfr experiment` as a whole process: (seconds, its JSON's results keyed SET/CLASSIFIER,
    the splits' test objects in seed order)."""
    keyed = list(classifiers) != ["mlp"]
    cmd = ["experiment", dataset, "--reps", reps, "--features", ",".join(features), "--json",
           *extra]
    if keyed:
        cmd += ["--classifier", ",".join(classifiers)]
    secs, _, out = ctx.dfr.measured(*cmd)
    results = json.loads(out)["results"]
    if not keyed:
        results = {f"{k}/mlp": v for k, v in results.items()}
    first = next(iter(results.values()))
    splits = [r["test_objects"] for r in first["repetitions"]]
    return secs, results, splits


def python_study(ctx, csv, splits, features, classifiers, tag):
    """`peers.py study-peer` on the same splits, as its own process (one BLAS thread per worker,
    two workers)."""
    splits_file = ctx.work / f"splits-{tag}.json"
    splits_file.write_text(json.dumps(splits))
    one_thread = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    secs, _, out = run_measured([sys.executable, __file__, "study-peer", "--file", csv,
                                 "--splits", splits_file, "--features", ",".join(features),
                                 "--classifiers", ",".join(classifiers), "--jobs", 2],
                                env=one_thread)
    return secs, json.loads(out)


def study_accuracies(d, p):
    return "; ".join(f"{k} dfr {d[k]['accuracy_mean']:.3f} / sklearn {p[k]['accuracy_mean']:.3f}"
                     for k in p)


def item_s(ctx, quick):
    """The whole study of a 644-object, 12-sensor dataset (the simulator at 46 recordings per
    action), six feature sets x 10 repetitions, the MLP with early stopping on both sides."""
    reps_per_action, reps = (8, 3) if quick else (46, ctx.study_reps)
    name = f"mira{reps_per_action}"
    csv = ctx.work / f"{name}.csv"
    if not csv.exists():
        run_measured(ctx.dfr.cmd("simulate", "mira", "--reps", reps_per_action, "--out", csv))
    ctx.dfr.measured("import", csv, "--name", name)
    secs, d, splits = dfr_study(ctx, name, reps, STUDY_SETS, ["mlp"], STUDY_MLP_SETS)
    psecs, p = python_study(ctx, csv, splits, STUDY_SETS, ["mlp"], name)
    ctx.extra["s"] = {"dfr": d, "python": p}
    epochs = ", ".join(f"{k.split('/')[0]} {v['epochs_mean']:.0f}" for k, v in p.items())
    return [row(f"s  study {name} ({len(splits[0])} test objects), 6 sets × {reps} reps, MLP "
                "with early stopping, whole process", secs, psecs,
                f"{study_accuracies(d, p)}; sklearn's mean epochs {epochs}")]


def item_l(ctx, quick):
    """dfr's ridge and logistic beside scikit-learn's RidgeClassifierCV and LogisticRegression:
    BasicMotions and the simulated MIRA, raw and summary features, 10 repetitions, whole
    processes on the same splits."""
    rows = []
    sets = ["raw", "summary"]
    datasets = [("BasicMotions", ROOT / "tests" / "data" / "BasicMotions.csv")]
    mira = ctx.work / "mira20.csv"
    if not mira.exists():
        run_measured(ctx.dfr.cmd("simulate", "mira", "--out", mira))
    datasets.append(("mira20", mira))
    reps = 3 if quick else 10
    for name, csv in datasets:
        ctx.dfr.measured("import", csv, "--name", name)
        secs, d, splits = dfr_study(ctx, name, reps, sets, ["ridge", "logistic"])
        psecs, p = python_study(ctx, csv, splits, sets, ["ridge", "logistic"], name)
        ctx.extra[f"l-{name}"] = {"dfr": d, "python": p}
        fits = ", ".join(f"{k} dfr {d[k]['seconds']:.2f} s / sklearn {p[k]['seconds']:.2f} s"
                         for k in p)
        rows.append(row(f"l  {name}: ridge and logistic × raw, summary, {reps} reps, whole "
                        "process", secs, psecs,
                        f"{study_accuracies(d, p)}; the fits' total (features included) {fits}"))
    return rows


# ---------------------------------------------------------------------------------------------
# Item e: importing a 1 GB long CSV


def item_e(ctx, target_bytes):
    import numpy as np
    import pyarrow as pa
    import pyarrow.csv as pacsv

    path = ctx.work / "long.csv"
    v, length = 12, 100
    if not path.exists() or path.stat().st_size < target_bytes:
        rng = np.random.default_rng(2)
        opts = pacsv.WriteOptions(include_header=True)
        with pacsv.CSVWriter(path, pa.schema(
            [("object_id", pa.string()), ("label", pa.string()), ("t", pa.int64())]
            + [(f"s{j}", pa.float64()) for j in range(v)]), write_options=opts) as w:
            first = 0
            while path.stat().st_size < target_bytes:
                m = 2000
                ids = np.repeat(np.arange(first, first + m), length)
                x = np.round(rng.random((m * length, v)), 6)
                w.write_table(pa.table({
                    "object_id": pa.array(np.char.add("o", ids.astype(str))),
                    "label": pa.array(np.char.add("c", (ids % 14).astype(str))),
                    "t": pa.array(np.tile(np.arange(length, dtype=np.int64), m)),
                    **{f"s{j}": pa.array(x[:, j]) for j in range(v)},
                }))
                first += m
    size = path.stat().st_size
    secs, rss, _ = ctx.dfr.measured("import", path, "--name", "longcsv")
    psecs, prss, _ = run_measured([sys.executable, "-c", (
        "import sys, pyarrow.csv as c, pyarrow.parquet as q;"
        "q.write_table(c.read_csv(sys.argv[1]), sys.argv[2], compression='zstd')"),
        path, ctx.work / "long-peer.parquet"])
    return [
        row(f"e  import a {size / 1e9:.2f} GB long CSV", secs, psecs,
            f"peak memory dfr {rss:.0f} MiB, pyarrow {prss:.0f} MiB")
    ]


# ---------------------------------------------------------------------------------------------


def row(item, dfr, peer, note=""):
    """One line of the table, printed as soon as it is measured."""
    r = {"item": item, "dfr": dfr, "peer": peer,
         "ratio": (peer / dfr) if (peer and dfr) else None, "note": note}
    print(f"  {item}: dfr {fmt(dfr)}, peer {fmt(peer)}"
          + (f", {r['ratio']:.1f}×" if r["ratio"] else "") + f" — {note}", flush=True)
    return r


def fmt(seconds):
    if seconds is None:
        return "—"
    if seconds < 1e-3:
        return f"{seconds * 1e6:.1f} µs"
    if seconds < 1:
        return f"{seconds * 1e3:.1f} ms"
    return f"{seconds:.2f} s"


def machine():
    import numpy as np
    import sklearn

    cores = os.cpu_count()
    mem = 0
    with open("/proc/meminfo") as f:
        for line in f:
            if line.startswith("MemTotal"):
                mem = int(line.split()[1]) / 1024 / 1024
    model = platform.processor()
    with open("/proc/cpuinfo") as f:
        for line in f:
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    return (f"{cores} cores ({model}), {mem:.0f} GiB; Python {platform.python_version()}, "
            f"numpy {np.__version__}, scikit-learn {sklearn.__version__}")


class Context:
    pass


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command")
    p = sub.add_parser("mine-peer")
    p.add_argument("--file", required=True)
    p.add_argument("--out", required=True)
    p = sub.add_parser("study-peer")
    p.add_argument("--file", required=True)
    p.add_argument("--splits", required=True, help="JSON: each split's test object ids")
    p.add_argument("--features", default=",".join(STUDY_SETS))
    p.add_argument("--classifiers", default="mlp")
    p.add_argument("--jobs", type=int, default=2)
    p = sub.add_parser("mine-compact-peer")
    p.add_argument("--file", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--timepoints", type=int, default=10)
    p = sub.add_parser("experiment-peer")
    p.add_argument("--file", required=True)
    p.add_argument("--reps", type=int, default=10)
    p.add_argument("--epochs", type=int, default=500)
    p.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--items", default="a,b,m,c,d,e")
    parser.add_argument("--quick", action="store_true", help="small sizes: a smoke test")
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--epochs", type=int, default=500)
    parser.add_argument("--big-objects", type=int, default=1_000_000)
    parser.add_argument("--study-reps", type=int, default=10,
                        help="item s: repetitions of the study (10: the whole study)")
    parser.add_argument("--mine-shapes", default="100000x12x10,10000x64x50",
                        help="the panels of item b, NxVxT, comma-separated")
    parser.add_argument("--work", default=str(ROOT / "target" / "peers"))
    parser.add_argument("--json", help="also write the rows to this file")
    parser.add_argument("--no-build", action="store_true")
    args = parser.parse_args()
    if args.command == "mine-peer":
        return mine_peer(args)
    if args.command == "mine-compact-peer":
        return mine_compact_peer(args)
    if args.command == "experiment-peer":
        return experiment_peer(args)
    if args.command == "study-peer":
        return study_peer(args)

    ctx = Context()
    ctx.work = Path(args.work)
    ctx.work.mkdir(parents=True, exist_ok=True)
    ctx.reps, ctx.epochs, ctx.study_reps = args.reps, args.epochs, args.study_reps
    ctx.panels, ctx.extra = {}, {}
    workspace = ctx.work / "workspace"
    if workspace.exists():
        import shutil

        shutil.rmtree(workspace)
    ctx.dfr = Dfr(workspace)
    if not args.no_build:
        subprocess.run(["cargo", "build", "--release", "--workspace"], cwd=ROOT, check=True)
    ctx.dfr_peer = cargo_bench_program("dfr-plugin-dfr", "peer")
    ctx.mlp_peer = cargo_bench_program("dfr-plugin-mlp", "peer")
    ctx.pca_peer = cargo_bench_program("dfr-plugin-pca", "peer")
    shapes = [(100_000, 12, 10), (10_000, 64, 50)]
    if args.quick:
        shapes = [(5_000, 12, 10), (500, 64, 50)]
        ctx.epochs = min(ctx.epochs, 20)
        args.big_objects = 50_000
    mine_shapes = [tuple(int(x) for x in s.split("x")) for s in args.mine_shapes.split(",")]
    if args.quick:
        mine_shapes = shapes
    load = os.getloadavg()[0]
    print(f"machine: {machine()}; load average {load:.2f} at the start", flush=True)
    items = args.items.split(",")
    rows = []
    steps = [
        ("a", lambda: item_a(ctx, shapes)),
        ("b", lambda: item_b(ctx, mine_shapes)),
        ("k", lambda: item_k(ctx, mine_shapes)),
        ("m", lambda: item_m(ctx, args.big_objects)),
        ("c", lambda: item_c(ctx)),
        ("d", lambda: item_d(ctx)),
        ("e", lambda: item_e(ctx, 5e7 if args.quick else 1e9)),
        ("r", lambda: item_r(ctx)),
        ("s", lambda: item_s(ctx, args.quick)),
        ("l", lambda: item_l(ctx, args.quick)),
    ]
    for key, step in steps:
        if key in items:
            started = time.perf_counter()
            rows += step()
            print(f"[{key} done in {time.perf_counter() - started:.0f} s, "
                  f"load {os.getloadavg()[0]:.2f}]", flush=True)
    print()
    print(f"| item | dfr | peer | peer / dfr | notes |")
    print(f"|---|---|---|---|---|")
    for r in rows:
        ratio = f"{r['ratio']:.1f}×" if r["ratio"] else "—"
        print(f"| {r['item']} | {fmt(r['dfr'])} | {fmt(r['peer'])} | {ratio} | {r['note']} |")
    print(f"\nload average at the end: {os.getloadavg()[0]:.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": machine(), "rows": rows,
                                               "extra": ctx.extra}, indent=1))


if __name__ == "__main__":
    main()
