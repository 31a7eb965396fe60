"""Mining and feature matrices of a partitioned Parquet dataset on a Dask cluster with dfr's own
plugins (docs/scale.md).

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
first when given ``repartition_into=N``. With ``workspace=`` the run is registered in a
workspace, so that ``dfr trends`` and ``dfr plot`` read it.

:func:`features` computes a feature set's matrix (``dfr features``) the same way: the
normaliser's fit, and for the dFr sets the class-wise selection of pairs (a second reduction
of per-pair counts), then every partition through the fitted chain.

Input and output may be local paths or URLs that fsspec reads (``s3://bucket/lake/``, with
``storage_options=`` passed to the filesystem: s3fs's ``key``, ``secret``, ``client_kwargs``…).
Workers need the package and the plugin libraries (``DFR_PLUGIN_PATH``, ``plugin_dirs=`` or the
package's bundled ``plugins/`` folder) at the same paths.
"""

from __future__ import annotations

import json
import os
import zlib
from pathlib import Path
from typing import Any, Dict, Iterable, Iterator, List, Mapping, Optional, Sequence, Tuple, Union

from dfr import _native
from dfr._workspace import bundled_plugins

PathLike = Union[str, "os.PathLike[str]"]
Options = Optional[Mapping[str, Any]]

#: The column holding object ids (the long layout of ``dfr import``).
OBJECT_ID = "object_id"

#: Rows of a row group in the trends files the workers write (pyarrow's default size).
ROW_GROUP = 1 << 20

#: The columns of the trends layout (docs/plugins.md) and their Arrow types, as the store
#: keeps a run's trends.
TRENDS_COLUMNS = (("object_id", "string"), ("label", "string"), ("split", "string"),
                  ("a", "string"), ("b", "string"), ("t", "int64"), ("dfr", "float64"))


# -- storage: local paths, or URLs through fsspec ---------------------------------------------

def _is_url(path: str) -> bool:
    return "://" in path and not path.startswith("file://")


def _fs(url: str, storage_options: Options) -> Tuple[Any, str]:
    """The fsspec filesystem of ``url`` and the path within it."""
    try:
        import fsspec
    except ImportError as e:  # pragma: no cover - fsspec comes with dask
        raise _native.DfrError(f"{url}: reading URLs needs fsspec (pip install fsspec s3fs)") from e
    try:
        return fsspec.core.url_to_fs(url, **dict(storage_options or {}))
    except (ImportError, ValueError) as e:
        raise _native.DfrError(f"{url}: {e}") from e


def _url(fs: Any, path: str) -> str:
    """``path`` of filesystem ``fs`` as a URL (its protocol first)."""
    protocol = fs.protocol if isinstance(fs.protocol, str) else fs.protocol[0]
    return f"{protocol}://{path}"


def _join(base: str, name: str) -> str:
    return base.rstrip("/") + "/" + name if _is_url(base) else os.path.join(base, name)


def _read(path: str, storage_options: Options = None) -> Any:
    """One Parquet file as a table: the file alone, not the folder's hive partitioning (a
    bucket column is no sensor)."""
    import pyarrow.parquet as pq

    if not _is_url(path):
        return pq.ParquetFile(path).read()
    fs, inner = _fs(path, storage_options)
    with fs.open(inner, "rb") as f:
        return pq.ParquetFile(f).read()


def _batches(path: str, storage_options: Options) -> Iterator[Any]:
    """The record batches of one Parquet file, read a row group at a time."""
    import pyarrow.parquet as pq

    if not _is_url(path):
        yield from pq.ParquetFile(path).iter_batches()
        return
    fs, inner = _fs(path, storage_options)
    with fs.open(inner, "rb") as f:
        yield from pq.ParquetFile(f).iter_batches()


def _write(table: Any, target: str, storage_options: Options) -> int:
    """Writes ``table`` as Parquet (zstd) to ``target`` — locally through a temporary file
    renamed into place, to object storage in one upload — and returns its size in bytes."""
    import pyarrow.parquet as pq

    if not _is_url(target):
        pq.write_table(table, target + ".tmp", compression="zstd")
        os.replace(target + ".tmp", target)
        return os.path.getsize(target)
    fs, inner = _fs(target, storage_options)
    with fs.open(inner, "wb") as f:
        pq.write_table(table, f, compression="zstd")
    return int(fs.size(inner))


def _write_text(text: str, target: str, storage_options: Options) -> None:
    if not _is_url(target):
        Path(target).write_text(text)
        return
    fs, inner = _fs(target, storage_options)
    fs.pipe(inner, text.encode())


def _prepare_out(out: PathLike, storage_options: Options) -> str:
    """The output folder, refused when it holds files; made (locally) when missing."""
    out = str(out)
    if not _is_url(out):
        folder = Path(out)
        if folder.exists() and any(folder.iterdir()):
            raise _native.DfrError(
                f"{out}: the output folder holds files already; give an empty one")
        return out
    fs, inner = _fs(out, storage_options)
    if fs.exists(inner) and fs.find(inner):
        raise _native.DfrError(f"{out}: the output folder holds files already; give an empty one")
    return out.rstrip("/")


def _make_out(out: str) -> None:
    if not _is_url(out):
        Path(out).mkdir(parents=True, exist_ok=True)


def partitions(dataset: PathLike, storage_options: Options = None) -> List[str]:
    """The Parquet files of a partitioned dataset (a folder, searched recursively, in name
    order), or the one file ``dataset`` names; a URL (``s3://…``) is listed through fsspec and
    its files are returned as URLs."""
    text = str(dataset)
    if _is_url(text):
        fs, inner = _fs(text, storage_options)
        if fs.isfile(inner):
            return [_url(fs, inner)]
        found = sorted(p for p in fs.find(inner) if p.endswith(".parquet"))
        if not found:
            raise _native.DfrError(f"{text}: no Parquet files (*.parquet) to mine")
        return [_url(fs, p) for p in found]
    root = Path(dataset)
    if root.is_file():
        return [str(root)]
    found = sorted(str(p) for p in root.rglob("*.parquet") if p.is_file())
    if not found:
        raise _native.DfrError(f"{root}: no Parquet files (*.parquet) to mine")
    return found


def _files(client: Any, dataset: Union[PathLike, Sequence[PathLike]], out: str,
           repartition_into: Optional[int], storage_options: Options) -> List[str]:
    if isinstance(dataset, (str, os.PathLike)):
        files = partitions(dataset, storage_options)
    else:
        files = [str(p) for p in dataset]
    if repartition_into is not None:
        files = repartition(client, files, repartition_into, _join(out, ".input"),
                            storage_options=storage_options)
    return files


def _plugin_root(workspace: Optional[PathLike], out: Optional[str]) -> str:
    """The folder whose ``plugins/`` the calls search as a workspace's (the CLI's search path):
    the workspace given, else a local output folder (empty when the run starts), else an empty
    folder made for the purpose — never the current directory, whose plugins are not asked
    for."""
    if workspace is not None:
        return str(workspace)
    if out is not None and not _is_url(out):
        return out
    import tempfile

    return tempfile.mkdtemp(prefix="dfr-distributed-")


def _owners(files: Sequence[str], ids: Sequence[Sequence[str]]) -> Dict[str, str]:
    """Each object's file; an object found in two is refused, naming both."""
    owner: Dict[str, str] = {}
    for path, found in zip(files, ids):
        for object_id in found:
            other = owner.setdefault(object_id, path)
            if other != path:
                raise _native.DfrError(
                    f"object '{object_id}' is in two partitions, {other} and {path}: an object "
                    "must lie whole in one (partition by object id, or pass repartition_into=N)")
    return owner


def _ids(table: Any) -> List[str]:
    import pyarrow.compute as pc

    if OBJECT_ID not in table.column_names:
        return []
    return pc.unique(table.column(OBJECT_ID)).to_pylist()


# -- mining ------------------------------------------------------------------------------------

def _fit(path: str, root: str, plugin_dirs: List[str], bundled: Optional[str],
         timepoints: Optional[int], resample: Optional[str], normalise: str,
         storage_options: Options = None) -> Dict[str, Any]:
    """Task: one partition's share of the normaliser's fit, and its object ids."""
    table = _read(path, storage_options)
    fit = _native.partition_fit(root, plugin_dirs, bundled, table, path, timepoints, resample,
                                normalise)
    return {"fit": fit, "ids": _ids(table)}


def _write_stream(stream: Any, target: str, storage_options: Options,
                  shown: str) -> Tuple[int, int]:
    """Writes an Arrow stream as Parquet (zstd) batch by batch to ``target`` (as
    :func:`_write`), so that it is never held whole; returns its rows and bytes. An error
    while the stream is computed is a :class:`dfr.DfrError` naming ``shown``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    reader = pa.RecordBatchReader.from_stream(stream)
    rows = 0

    def write(sink: Any) -> None:
        # Batches gathered into row groups of about ROW_GROUP rows: a row group per small
        # batch would compress worse and grow the footer.
        nonlocal rows
        pending: List[Any] = []
        held = 0
        with pq.ParquetWriter(sink, reader.schema, compression="zstd") as writer:
            for batch in reader:
                pending.append(batch)
                held += batch.num_rows
                rows += batch.num_rows
                if held >= ROW_GROUP:
                    writer.write_table(pa.Table.from_batches(pending, reader.schema))
                    pending, held = [], 0
            if pending:
                writer.write_table(pa.Table.from_batches(pending, reader.schema))

    try:
        if not _is_url(target):
            write(target + ".tmp")
            os.replace(target + ".tmp", target)
            return rows, os.path.getsize(target)
        fs, inner = _fs(target, storage_options)
        with fs.open(inner, "wb") as f:
            write(f)
        return rows, int(fs.size(inner))
    except pa.ArrowException as e:
        if not _is_url(target) and os.path.exists(target + ".tmp"):
            os.remove(target + ".tmp")
        raise _native.DfrError(f"{shown}: {e}") from e


def _mine(index: int, path: str, out: str, root: str, plugin_dirs: List[str],
          bundled: Optional[str], chain: str, storage_options: Options = None) -> Dict[str, Any]:
    """Task: one partition mined through the fitted chain, written to ``out/part-NNNNN.parquet``
    as it is mined (the trends are never all in memory)."""
    table = _read(path, storage_options)
    stream = _native.partition_mine(root, plugin_dirs, bundled, table, path, chain)
    del table
    target = _join(out, f"part-{index:05d}.parquet")
    rows, size = _write_stream(stream, target, storage_options, path)
    return {"file": target, "rows": rows, "bytes": size}


def _bucket_pieces(path: str, buckets: int, scratch: str, index: int,
                   storage_options: Options = None) -> List[Optional[str]]:
    """Task: one input file's rows split into ``buckets`` files by a hash of the object id."""
    import pyarrow as pa
    import pyarrow.compute as pc

    table = _read(path, storage_options)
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
        target = _join(scratch, f"in{index:05d}-b{b:05d}.parquet")
        _write(piece, target, storage_options)
        pieces.append(target)
    return pieces


def _gather_bucket(pieces: Sequence[Optional[str]], target: str, t: str,
                   storage_options: Options = None) -> Optional[str]:
    """Task: a bucket's pieces joined, each object's rows together in time order."""
    import pyarrow as pa

    found = [_read(p, storage_options) for p in pieces if p is not None]
    if not found:
        return None
    table = pa.concat_tables(found, promote_options="permissive")
    table = table.sort_by([(OBJECT_ID, "ascending"), (t, "ascending")])
    _write(table, target, storage_options)
    return target


def repartition(client: Any, files: Sequence[str], buckets: int, scratch: PathLike,
                t: str = "t", storage_options: Options = None) -> List[str]:
    """The rows of ``files`` shuffled into ``buckets`` files under ``scratch`` by a hash of the
    object id, so that every object lies whole in one file (its rows in time order)."""
    if buckets < 1:
        raise ValueError(f"repartition={buckets}: give at least one partition")
    scratch = str(scratch)
    if not _is_url(scratch):
        os.makedirs(scratch, exist_ok=True)
    n = len(files)
    split = client.gather(client.map(_bucket_pieces, list(files), [buckets] * n, [scratch] * n,
                                     list(range(n)), [storage_options] * n, pure=False))
    joined = client.gather(client.map(
        _gather_bucket, [[s[b] for s in split] for b in range(buckets)],
        [_join(scratch, f"part-{b:05d}.parquet") for b in range(buckets)],
        [t] * buckets, [storage_options] * buckets, pure=False))
    return [j for j in joined if j is not None]


def _trends_stream(files: Sequence[str], storage_options: Options) -> Any:
    """The trends files one after another as one Arrow stream, in the store's column types."""
    import pyarrow as pa

    schema = pa.schema([(name, getattr(pa, kind)()) for name, kind in TRENDS_COLUMNS])

    def batches() -> Iterator[Any]:
        for path in files:
            for batch in _batches(path, storage_options):
                columns = [batch.column(name).cast(field.type)
                           for name, field in zip(schema.names, schema)]
                yield pa.RecordBatch.from_arrays(columns, schema=schema)

    return pa.RecordBatchReader.from_batches(schema, batches())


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
    storage_options: Options = None,
    workspace: Optional[PathLike] = None,
    name: Optional[str] = None,
) -> Dict[str, Any]:
    """Mines the partitioned Parquet dataset ``dataset`` (a folder, a file, or a list of files,
    each in the long layout of ``dfr import``; local, or URLs fsspec reads with
    ``storage_options``) on the Dask ``client``'s cluster with ``miner`` (any miner plugin,
    with ``params``) after the stock normaliser (``timepoints``, ``resample``, ``normalise``:
    as ``dfr mine``), and writes the trends as one Parquet file per partition into the folder
    ``out`` (a path or a URL; created; refused when it holds files), with the fitted chain
    beside them (``chain.json``). Returns what was written: the files, rows and bytes.

    ``repartition_into=N`` first shuffles the rows into N partitions by object id (under
    ``out/.input``); without it an object found in two files is refused, naming both.

    ``workspace=PATH`` also records the run in that workspace (created when missing) as a
    mining run of dataset ``name`` (default: the input folder's name): its chain, its trends
    (``runs/<id>/trends.parquet``), their summaries and class-level trends, so that ``dfr
    trends RUN`` and ``dfr plot RUN`` read it; the result then holds ``run``.
    """
    out = _prepare_out(out, storage_options)
    files = _files(client, dataset, out, repartition_into, storage_options)
    root = _plugin_root(workspace, out)
    dirs, bundled = [str(p) for p in plugin_dirs], bundled_plugins()
    n = len(files)
    so = [storage_options] * n
    fitted = client.gather(client.map(
        _fit, files, [root] * n, [dirs] * n, [bundled] * n, [timepoints] * n, [resample] * n,
        [normalise] * n, so, pure=False))
    owner = _owners(files, [p["ids"] for p in fitted])
    chain = _native.partition_chain(root, dirs, bundled, [p["fit"] for p in fitted], timepoints,
                                    resample, normalise, miner, json.dumps(dict(params or {})))
    _make_out(out)
    _write_text(chain, _join(out, "chain.json"), storage_options)
    written = client.gather(client.map(
        _mine, list(range(n)), files, [out] * n, [root] * n, [dirs] * n, [bundled] * n,
        [chain] * n, so, pure=False))
    done: Dict[str, Any] = {
        "partitions": n,
        "objects": len(owner),
        "files": [w["file"] for w in written],
        "rows": sum(w["rows"] for w in written),
        "bytes": sum(w["bytes"] for w in written),
        "chain": _join(out, "chain.json"),
    }
    if workspace is not None:
        if name is None:
            given = dataset if isinstance(dataset, (str, os.PathLike)) else files[0]
            name = Path(str(given).rstrip("/")).name.removesuffix(".parquet") or "distributed"
        outputs = {"partitions": n, "source": str(dataset) if isinstance(
            dataset, (str, os.PathLike)) else [str(f) for f in files], "trends_out": out}
        registered = json.loads(_native.register_run(
            str(workspace), dirs, bundled, name, chain,
            _trends_stream(done["files"], storage_options), json.dumps(outputs)))
        done["run"] = registered["run"]
        done["workspace"] = str(workspace)
    return done


# -- feature matrices ----------------------------------------------------------------------------

def _features_fit(path: str, root: str, plugin_dirs: List[str], bundled: Optional[str],
                  features: str, timepoints: Optional[int], resample: Optional[str],
                  theta: Optional[float], storage_options: Options = None) -> Dict[str, Any]:
    """Task: one partition's share of the feature set's normaliser fit, and its object ids."""
    table = _read(path, storage_options)
    fit = _native.features_fit(root, plugin_dirs, bundled, table, path, features, timepoints,
                               resample, theta)
    return {"fit": fit, "ids": _ids(table)}


def _features_tally(path: str, root: str, plugin_dirs: List[str], bundled: Optional[str],
                    chain: str, storage_options: Options = None) -> str:
    """Task: one partition's per-pair counts for the chain's dFr selection."""
    return _native.features_tally(root, plugin_dirs, bundled, _read(path, storage_options), path,
                                  chain)


def _features_part(index: int, path: str, out: Optional[str], root: str, plugin_dirs: List[str],
                   bundled: Optional[str], chain: str,
                   storage_options: Options = None) -> Dict[str, Any]:
    """Task: one partition's rows of the feature matrix: written to ``out/part-NNNNN.parquet``
    when ``out`` is given, else returned."""
    import pyarrow as pa

    table = _read(path, storage_options)
    matrix = pa.table(_native.features_partition(root, plugin_dirs, bundled, table, path, chain))
    if out is None:
        return {"table": matrix, "rows": matrix.num_rows}
    target = _join(out, f"part-{index:05d}.parquet")
    return {"file": target, "rows": matrix.num_rows,
            "bytes": _write(matrix, target, storage_options)}


def _selection_pending(steps: Sequence[Any]) -> bool:
    """Whether a saved chain's steps hold a dFr selection (the filter in select mode) not yet
    fitted."""
    for step in steps:
        if "concat" in step:
            if any(_selection_pending(branch) for branch in step["concat"]):
                return True
        elif (step.get("plugin") == "filter" and step.get("params", {}).get("mode") == "select"
              and not step.get("state")):
            return True
    return False


def features(
    client: Any,
    dataset: Union[PathLike, Sequence[PathLike]],
    out: Optional[PathLike] = None,
    *,
    features: str = "summary",
    timepoints: Optional[int] = None,
    resample: Optional[str] = None,
    theta: Optional[float] = None,
    plugin_dirs: Iterable[PathLike] = (),
    repartition_into: Optional[int] = None,
    storage_options: Options = None,
) -> Any:
    """The feature matrix of feature set ``features`` (a stock set — ``summary``, ``dfr``,
    ``raw``, ``summary+raw``, ``dfr+raw`` — or ``NAME=FILE.toml``) of the partitioned Parquet
    dataset ``dataset``, computed on the Dask ``client``'s cluster: ``object_id, label``, then
    one column per feature, the table ``dfr features`` (and ``Workspace.features``) gives for
    the same recordings. Every object is fitted on, as ``dfr features`` does: the normaliser's
    ranges are a reduction over the partitions, and the dFr sets' selection of pairs (a pair is
    kept when at least half the objects' trends pass θ, ``theta``: the study's 0.05 by default)
    is a second one, of per-pair counts; then every partition goes through the fitted chain. A
    set with another fitted stage (``pca``) is refused.

    Without ``out`` the matrix is returned as one pyarrow Table (the partitions' rows in order);
    with ``out`` (a folder or URL, refused when it holds files) each partition's rows are
    written to ``out/part-NNNNN.parquet`` beside the fitted chain (``chain.json``), and what
    was written is returned. ``repartition_into`` and ``storage_options`` are as in
    :func:`mine`.
    """
    import pyarrow as pa

    target = _prepare_out(out, storage_options) if out is not None else None
    scratch = target
    if repartition_into is not None and scratch is None:
        raise ValueError("repartition_into needs out=: the shuffled rows are written under it")
    files = _files(client, dataset, scratch or "", repartition_into, storage_options)
    root = _plugin_root(None, target)
    dirs, bundled = [str(p) for p in plugin_dirs], bundled_plugins()
    n = len(files)
    so = [storage_options] * n
    fitted = client.gather(client.map(
        _features_fit, files, [root] * n, [dirs] * n, [bundled] * n, [features] * n,
        [timepoints] * n, [resample] * n, [theta] * n, so, pure=False))
    owner = _owners(files, [p["ids"] for p in fitted])
    chain = _native.features_chain(root, dirs, bundled, [p["fit"] for p in fitted], features,
                                   timepoints, resample, theta)
    if _selection_pending(json.loads(chain)["steps"]):
        tallies = client.gather(client.map(
            _features_tally, files, [root] * n, [dirs] * n, [bundled] * n, [chain] * n, so,
            pure=False))
        chain = _native.features_select(root, dirs, bundled, chain, tallies)
    if target is not None:
        _make_out(target)
        _write_text(chain, _join(target, "chain.json"), storage_options)
    parts = client.gather(client.map(
        _features_part, list(range(n)), files, [target] * n, [root] * n, [dirs] * n,
        [bundled] * n, [chain] * n, so, pure=False))
    if target is None:
        return pa.concat_tables([p["table"] for p in parts])
    return {
        "partitions": n,
        "objects": len(owner),
        "files": [p["file"] for p in parts],
        "rows": sum(p["rows"] for p in parts),
        "bytes": sum(p["bytes"] for p in parts),
        "chain": _join(target, "chain.json"),
    }
