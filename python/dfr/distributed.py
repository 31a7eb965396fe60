"""Mining a partitioned Parquet dataset on a Dask cluster with dfr's own plugins (docs/scale.md).

Mining is per object once the normaliser is fitted, and the normaliser's fit is one reduction
(per-sensor minimum and maximum of the resampled readings), so :func:`mine` runs in two rounds
of tasks over the partitions:

1. every partition fits the stock normaliser plugin on its objects (``dfr._native.partition_fit``);
   the driver combines the fits into the fitted chain of a mining run, normaliser then miner
   (``partition_chain``: a run's ``chain.json``);
2. every partition is normalised and mined through that chain by the same plugin libraries
   ``dfr mine`` uses (``partition_mine``), and written as one Parquet file of the trends
   layout (docs/plugins.md) into the output folder.

The trends are exactly ``dfr mine --out``'s on the whole dataset (tested to 1e-12 for the
stock miner and a third-party one). An object must lie whole in one partition: :func:`mine`
checks it and refuses, naming the object and both files, or shuffles the rows by object id
first when given ``repartition=N``.

Workers need the package and the plugin libraries (``DFR_PLUGIN_PATH``, ``plugin_dirs=`` or the
package's bundled ``plugins/`` folder) at the same paths.
"""

from __future__ import annotations

import json
import os
import zlib
from pathlib import Path
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Union

from dfr import _native
from dfr._workspace import bundled_plugins

PathLike = Union[str, "os.PathLike[str]"]

#: The column holding object ids (the long layout of ``dfr import``).
OBJECT_ID = "object_id"


def partitions(dataset: PathLike) -> List[str]:
    """The Parquet files of a partitioned dataset (a folder, searched recursively, in name
    order), or the one file ``dataset`` names."""
    root = Path(dataset)
    if root.is_file():
        return [str(root)]
    found = sorted(str(p) for p in root.rglob("*.parquet") if p.is_file())
    if not found:
        raise _native.DfrError(f"{root}: no Parquet files (*.parquet) to mine")
    return found


def _read(path: str) -> Any:
    import pyarrow.parquet as pq

    # The file alone: not the folder's hive partitioning (a bucket column is no sensor).
    return pq.ParquetFile(path).read()


def _fit(path: str, root: str, plugin_dirs: List[str], bundled: Optional[str],
         timepoints: Optional[int], resample: Optional[str], normalise: str) -> Dict[str, Any]:
    """Task: one partition's share of the normaliser's fit, and its object ids."""
    import pyarrow.compute as pc

    table = _read(path)
    fit = _native.partition_fit(root, plugin_dirs, bundled, table, path, timepoints, resample,
                                normalise)
    ids = pc.unique(table.column(OBJECT_ID)).to_pylist() if OBJECT_ID in table.column_names else []
    return {"fit": fit, "ids": ids}


def _mine(index: int, path: str, out: str, root: str, plugin_dirs: List[str],
          bundled: Optional[str], chain: str) -> Dict[str, Any]:
    """Task: one partition mined through the fitted chain, written to ``out/part-NNNNN.parquet``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    trends = pa.table(_native.partition_mine(root, plugin_dirs, bundled, _read(path), path, chain))
    target = os.path.join(out, f"part-{index:05d}.parquet")
    pq.write_table(trends, target + ".tmp", compression="zstd")
    os.replace(target + ".tmp", target)
    return {"file": target, "rows": trends.num_rows, "bytes": os.path.getsize(target)}


def _bucket_pieces(path: str, buckets: int, scratch: str, index: int) -> List[Optional[str]]:
    """Task: one input file's rows split into ``buckets`` files by a hash of the object id."""
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    table = _read(path)
    ids = table.column(OBJECT_ID).combine_chunks().dictionary_encode()
    of_id = pa.array([zlib.crc32(str(v).encode()) % buckets for v in ids.dictionary.to_pylist()],
                     pa.int64())
    bucket = pc.take(of_id, ids.indices)
    pieces: List[Optional[str]] = []
    for b in range(buckets):
        piece = table.filter(pc.equal(bucket, b))
        if piece.num_rows == 0:
            pieces.append(None)
            continue
        target = os.path.join(scratch, f"in{index:05d}-b{b:05d}.parquet")
        pq.write_table(piece, target)
        pieces.append(target)
    return pieces


def _gather_bucket(pieces: Sequence[Optional[str]], target: str, t: str) -> Optional[str]:
    """Task: a bucket's pieces joined, each object's rows together in time order."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    found = [pq.ParquetFile(p).read() for p in pieces if p is not None]
    if not found:
        return None
    table = pa.concat_tables(found, promote_options="permissive")
    table = table.sort_by([(OBJECT_ID, "ascending"), (t, "ascending")])
    pq.write_table(table, target)
    return target


def repartition(client: Any, files: Sequence[str], buckets: int, scratch: PathLike,
                t: str = "t") -> List[str]:
    """The rows of ``files`` shuffled into ``buckets`` files under ``scratch`` by a hash of the
    object id, so that every object lies whole in one file (its rows in time order)."""
    if buckets < 1:
        raise ValueError(f"repartition={buckets}: give at least one partition")
    scratch = str(scratch)
    os.makedirs(scratch, exist_ok=True)
    split = client.gather(client.map(_bucket_pieces, list(files), [buckets] * len(files),
                                     [scratch] * len(files), list(range(len(files))), pure=False))
    joined = client.gather(client.map(
        _gather_bucket, [[s[b] for s in split] for b in range(buckets)],
        [os.path.join(scratch, f"part-{b:05d}.parquet") for b in range(buckets)],
        [t] * buckets, pure=False))
    return [j for j in joined if j is not None]


def mine(
    client: Any,
    dataset: Union[PathLike, Sequence[PathLike]],
    out: PathLike,
    *,
    miner: str = "dfr",
    params: Optional[Mapping[str, Any]] = None,
    timepoints: Optional[int] = None,
    resample: Optional[str] = None,
    normalise: str = "whole",
    plugin_dirs: Iterable[PathLike] = (),
    repartition_into: Optional[int] = None,
) -> Dict[str, Any]:
    """Mines the partitioned Parquet dataset ``dataset`` (a folder, a file, or a list of files,
    each in the long layout of ``dfr import``) on the Dask ``client``'s cluster with ``miner``
    (any miner plugin, with ``params``) after the stock normaliser (``timepoints``,
    ``resample``, ``normalise``: as ``dfr mine``), and writes the trends as one Parquet file per
    partition into the folder ``out`` (created; refused when it holds files), with the fitted
    chain beside them (``chain.json``). Returns what was written: the files, rows and bytes.

    ``repartition_into=N`` first shuffles the rows into N partitions by object id (under
    ``out/.input``); without it an object found in two files is refused, naming both.
    """
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise _native.DfrError(f"{out}: the output folder holds files already; give an empty one")
    if isinstance(dataset, (str, os.PathLike)):
        files = partitions(dataset)
    else:
        files = [str(p) for p in dataset]
    if repartition_into is not None:
        files = repartition(client, files, repartition_into, out / ".input")
    root, dirs, bundled = str(out), [str(p) for p in plugin_dirs], bundled_plugins()
    n = len(files)
    fitted = client.gather(client.map(
        _fit, files, [root] * n, [dirs] * n, [bundled] * n, [timepoints] * n, [resample] * n,
        [normalise] * n, pure=False))
    owner: Dict[str, str] = {}
    for path, part in zip(files, fitted):
        for object_id in part["ids"]:
            other = owner.setdefault(object_id, path)
            if other != path:
                raise _native.DfrError(
                    f"object '{object_id}' is in two partitions, {other} and {path}: an object "
                    "must lie whole in one (partition by object id, or pass repartition_into=N)")
    chain = _native.partition_chain(root, dirs, bundled, [p["fit"] for p in fitted], timepoints,
                                    resample, normalise, miner, json.dumps(dict(params or {})))
    out.mkdir(parents=True, exist_ok=True)
    (out / "chain.json").write_text(chain)
    written = client.gather(client.map(
        _mine, list(range(n)), files, [str(out)] * n, [root] * n, [dirs] * n, [bundled] * n,
        [chain] * n, pure=False))
    return {
        "partitions": n,
        "objects": len(owner),
        "files": [w["file"] for w in written],
        "rows": sum(w["rows"] for w in written),
        "bytes": sum(w["bytes"] for w in written),
        "chain": str(out / "chain.json"),
    }
