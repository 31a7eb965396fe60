"""dfr: differential ratios (dFr) for robot sensor time series, from Python.

The package calls dfr's application library, the one the ``dfr`` command-line tool calls, so
its numbers are the CLI's:

>>> import dfr
>>> ws = dfr.Workspace("work")
>>> ws.simulate_mira()                      # or ws.import_frame(df, name="robot")
>>> run = ws.mine("mira")
>>> run.trends(peak_at=6, class_="lift").to_pandas()

Tables (:class:`Table`) are Arrow record batches handed over through the Arrow PyCapsule
interface, so ``pyarrow.table(t)``, ``polars.DataFrame(t)`` and ``t.to_pandas()`` read them
without copying; no DataFrame library is required. :class:`DfrTransformer` is a scikit-learn
transformer on 3-D arrays (objects × sensors × readings). Errors raise :class:`DfrError` with
the CLI's message. See docs/python.md. :mod:`dfr.distributed` mines a partitioned Parquet
dataset on a Dask cluster with the same plugins (docs/scale.md).
"""

from dfr._native import DfrError

# The extension names its exception's module `_native`, which no import finds: named by where it
# is, a DfrError raised in another process (a Dask worker, a multiprocessing pool) unpickles as
# this very class, so `except dfr.DfrError` catches it.
DfrError.__module__ = "dfr._native"
from dfr._table import Table
from dfr._workspace import Figure, Run, StudyResults, Workspace
from dfr.transformer import DfrTransformer

__all__ = [
    "DfrError",
    "DfrTransformer",
    "Figure",
    "Run",
    "StudyResults",
    "Table",
    "Workspace",
]
