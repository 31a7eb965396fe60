"""Tables: Arrow data the library returns, readable by any Arrow consumer."""

from __future__ import annotations

from typing import Any, List

from dfr import _native


class Table:
    """An Arrow table returned by dfr (a run's trends, a feature matrix, a listing).

    It exports the Arrow PyCapsule interface (``__arrow_c_stream__``), so ``pyarrow.table(t)``,
    ``polars.DataFrame(t)`` (or ``polars.from_arrow(t)``) and DuckDB read it without copying.
    The ``to_*`` methods import the library they name only when called.
    """

    __slots__ = ("_native",)

    def __init__(self, native: _native.Table) -> None:
        self._native = native

    def __arrow_c_stream__(self, requested_schema: Any = None) -> Any:
        """The Arrow PyCapsule interface: the table as an Arrow C stream."""
        return self._native.__arrow_c_stream__(requested_schema)

    @property
    def num_rows(self) -> int:
        """The number of rows."""
        return self._native.num_rows

    @property
    def column_names(self) -> List[str]:
        """The column names, in order."""
        return self._native.column_names

    def __len__(self) -> int:
        return self._native.num_rows

    def __repr__(self) -> str:
        return repr(self._native)

    def to_pyarrow(self) -> Any:
        """The table as a ``pyarrow.Table`` (needs pyarrow)."""
        import pyarrow

        return pyarrow.table(self)

    def to_pandas(self) -> Any:
        """The table as a pandas DataFrame (needs pyarrow and pandas)."""
        return self.to_pyarrow().to_pandas()

    def to_polars(self) -> Any:
        """The table as a polars DataFrame (needs polars)."""
        import polars

        return polars.DataFrame(self)

    def to_pylist(self) -> List[dict]:
        """The rows as a list of dicts (needs pyarrow)."""
        return self.to_pyarrow().to_pylist()

    def to_numpy(self, skip: int = 2) -> Any:
        """The columns from ``skip`` on as one float64 matrix (NaN where missing): a feature
        matrix without its ``object_id`` and ``label`` columns, ready for scikit-learn."""
        return self._native.to_numpy(skip)

    def column(self, name: str) -> List[Any]:
        """One text or number column as a Python list (no DataFrame library needed)."""
        return self._native.column(name)

    def _repr_html_(self) -> str:
        try:
            return self.to_pandas()._repr_html_()
        except ImportError:
            return "<pre>" + repr(self) + "</pre>"
