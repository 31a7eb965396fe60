"""Workspaces, runs, figures and study results: the library's calls, as the CLI makes them."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any, Dict, Iterable, List, Optional, Sequence, Tuple, Union

from dfr import _native
from dfr._progress import Bar
from dfr._table import Table

PathLike = Union[str, "os.PathLike[str]"]
Pair = Union[str, Tuple[str, str], Sequence[str]]

#: The stock feature sets of a study, in the CLI's order.
FEATURE_SETS = ("raw", "pca", "dfr", "dfr+raw", "summary", "summary+raw")


def bundled_plugins() -> Optional[str]:
    """The package's own plugin folder (``dfr/plugins``), when the wheel bundles the stock
    plugins; searched last, where the CLI searches the ``dfr`` executable's folder."""
    folder = Path(__file__).parent / "plugins"
    return str(folder) if folder.is_dir() else None


def _pair(pair: Optional[Pair]) -> Optional[str]:
    if pair is None or isinstance(pair, str):
        return pair
    return ",".join(pair)


def _timepoints(timepoints: Union[int, str, None]) -> Optional[int]:
    if timepoints == "all":
        return 0
    if timepoints is None:
        return None
    if isinstance(timepoints, bool) or not isinstance(timepoints, int) or timepoints < 2:
        raise ValueError(
            f"timepoints must be a whole number of at least 2, or 'all' (got {timepoints!r})"
        )
    return timepoints


class Figure:
    """A drawn figure: the file it was written to. Shown inline in notebooks."""

    def __init__(self, path: Path, lines: int, title: str, value_label: str) -> None:
        self.path = path
        self.lines = lines
        self.title = title
        self.value_label = value_label

    def __repr__(self) -> str:
        return f"Figure({str(self.path)!r}, {self.lines} lines of {self.value_label})"

    def _repr_svg_(self) -> Optional[str]:
        if self.path.suffix.lower() == ".svg":
            return self.path.read_text()
        return None

    def _repr_png_(self) -> Optional[bytes]:
        if self.path.suffix.lower() == ".png":
            return self.path.read_bytes()
        return None


class StudyResults:
    """A study's results: one row per dataset and method (``FEATURES`` or
    ``FEATURES/CLASSIFIER``) with the figures ``dfr experiment --json`` prints for it
    (``accuracy_mean``, ``accuracy_std``, ``boundary_0.1_mean``, …); ``json`` holds that whole
    document. It is a table, like :class:`Table`."""

    def __init__(self, document: Dict[str, Any]) -> None:
        self.json = document
        studies = document["studies"] if "studies" in document else [document]
        rows = []
        for study in studies:
            for method, result in study["results"].items():
                row: Dict[str, Any] = {"dataset": study["dataset"], "method": method}
                row.update(
                    {k: v for k, v in result.items() if not isinstance(v, (dict, list))}
                )
                rows.append(row)
        first = ["dataset", "method", "accuracy_mean", "accuracy_std"]
        self.table = Table(_native.table_from_json(json.dumps(rows), first))

    def __arrow_c_stream__(self, requested_schema: Any = None) -> Any:
        return self.table.__arrow_c_stream__(requested_schema)

    def __len__(self) -> int:
        return len(self.table)

    def __repr__(self) -> str:
        return "StudyResults(" + repr(self.table) + ")"

    def __getattr__(self, name: str) -> Any:
        return getattr(self.table, name)


class Run:
    """A run whose output is a trends table (``dfr mine``, or a mining pipeline)."""

    def __init__(self, workspace: "Workspace", id: int, report: Optional[Dict[str, Any]] = None):
        self.workspace = workspace
        self.id = id
        #: What ``dfr mine --json`` printed for it (when this package mined it).
        self.report = report or {}

    def __repr__(self) -> str:
        return f"Run({self.id}, workspace={str(self.workspace.path)!r})"

    def trends(
        self,
        peak_at: Optional[int] = None,
        class_: Optional[str] = None,
        pair: Optional[Pair] = None,
        level: str = "class",
        top: Optional[int] = None,
        min_support: Optional[float] = None,
    ) -> Table:
        """The run's trends, as ``dfr trends RUN --json`` prints them.

        ``level="class"``: each (class, pair)'s mean trend with ``class, a, b, peak_t,
        peak_value, support, objects, mean_trend``; ``level="object"``: each (object, pair)'s
        summary. ``peak_at`` (1-based t), ``class_``, ``pair`` (``("a", "b")`` or ``"a,b"``),
        ``top`` (the K strongest) and ``min_support`` filter. A class, pair or t the run does
        not have raises :class:`DfrError` listing what it has.
        """
        native = _native.trends(
            str(self.workspace.path), self.id, peak_at, _pair(pair), class_, top,
            min_support, level,
        )
        return Table(native)

    def plot(
        self,
        pair: Optional[Pair] = None,
        class_: Optional[str] = None,
        top: Optional[int] = None,
        out: Optional[PathLike] = None,
        width: int = 1000,
        height: int = 600,
        force: bool = False,
    ) -> Figure:
        """Draws the run's trends as ``dfr plot`` does: a pair's trends (``pair``), a class's
        objects and their mean (``class_``), or a class's ``top`` K pairs. Written to ``out``
        (.svg or .png) or, without it, to a temporary SVG; the figure shows inline in
        notebooks."""
        if out is None:
            folder = Path(tempfile.mkdtemp(prefix="dfr-plot-"))
            out = folder / f"run{self.id}.svg"
        out = Path(out)
        lines, title, label = _native.plot(
            str(self.workspace.path), self.id, _pair(pair), class_, top, str(out), width,
            height, force,
        )
        return Figure(out, lines, title, label)


class Workspace:
    """A dfr workspace folder: its catalog, datasets and runs (``dfr --workspace PATH``).

    ``plugin_dirs`` are searched for plugins first (as ``--plugin-dir``), then
    ``DFR_PLUGIN_PATH``, the workspace's ``plugins/`` folder, and the package's bundled
    plugins. ``progress`` shows long work (tqdm when installed, else lines on stderr);
    ``False`` shows nothing.
    """

    def __init__(
        self,
        path: PathLike,
        plugin_dirs: Iterable[PathLike] = (),
        progress: bool = True,
    ) -> None:
        self.path = Path(path)
        self.plugin_dirs: List[str] = [str(p) for p in plugin_dirs]
        self.progress = progress

    def __repr__(self) -> str:
        return f"Workspace({str(self.path)!r})"

    def _bar(self) -> Optional[Bar]:
        return Bar() if self.progress else None

    def datasets(self) -> Table:
        """The datasets (``dfr datasets --json``): name, objects, sensors, classes, lengths."""
        return Table(_native.datasets_table(str(self.path)))

    def runs(self) -> Table:
        """The runs (``dfr runs --json``): id, kind, dataset, plugins, parameters, status."""
        return Table(_native.runs_table(str(self.path)))

    def run(self, id: int) -> Run:
        """A stored run by its id."""
        return Run(self, id)

    def import_frame(
        self,
        df: Any,
        name: str,
        object_id: str = "object_id",
        label: str = "label",
        t: str = "t",
        split: str = "split",
        discrete: Iterable[str] = (),
        replace: bool = False,
    ) -> Dict[str, Any]:
        """Imports a DataFrame in the long layout (one row per reading: object id, label, t,
        then one column per sensor; a ``split`` column of train/test is read when present) as
        dataset ``name``. Any object exporting the Arrow PyCapsule interface is taken (polars,
        pyarrow, DuckDB); pandas goes through pyarrow. The rows are checked as ``dfr import``
        checks a file, before anything is written. Returns the dataset's catalog row."""
        found = _native.import_frame(
            str(self.path), df, name, object_id, label, t, split, list(discrete), replace,
            self._bar(),
        )
        return json.loads(found)

    def import_file(
        self,
        path: PathLike,
        name: Optional[str] = None,
        format: Optional[str] = None,
        object_id: str = "object_id",
        label: str = "label",
        t: str = "t",
        split: str = "split",
        discrete: Iterable[str] = (),
        replace: bool = False,
    ) -> Dict[str, Any]:
        """Imports a file as ``dfr import`` does: long CSV, Parquet, UEA/UCR ``.ts`` or ARFF
        (``format`` from the extension unless given). Returns the dataset's catalog row."""
        found = _native.import_file(
            str(self.path), str(path), name, format, object_id, label, t, split,
            list(discrete), replace, self._bar(),
        )
        return json.loads(found)

    def simulate_mira(
        self, name: str = "mira", seed: int = 0, reps: int = 20, replace: bool = False
    ) -> Dict[str, Any]:
        """Simulates the MIRA robot (14 actions, 12 sensors; ``reps`` recordings per action)
        and imports the recordings, as ``dfr simulate mira``. Returns the catalog row."""
        found = _native.simulate_mira(str(self.path), name, seed, reps, replace, self._bar())
        return json.loads(found)

    def mine(
        self,
        dataset: str,
        miner: str = "dfr",
        timepoints: Union[int, str, None] = None,
        resample: Optional[str] = None,
        normalise: str = "whole",
        pairs: Iterable[Pair] = (),
        out: Optional[PathLike] = None,
        force: bool = False,
        **params: Any,
    ) -> Run:
        """Mines every sensor pair of ``dataset`` with a miner plugin and records the run, as
        ``dfr mine``. ``timepoints`` is T (2 to the longest object, or ``"all"``; default the
        normaliser plugin's, 10); ``params`` are the miner's own (``epsilon=0.01``), checked
        against what it declares. A finished run of the same dataset, plugins and parameters
        is the answer unless ``force`` (as ``--force``). Returns the run; ``run.report`` is
        ``dfr mine --json``."""
        report = _native.mine(
            str(self.path), self.plugin_dirs, bundled_plugins(), dataset, miner,
            json.dumps(params), _timepoints(timepoints), resample, normalise,
            [p for p in (_pair(p) for p in pairs) if p is not None],
            None if out is None else str(out), force, False, self._bar(),
        )
        found = json.loads(report)
        return Run(self, int(found["run"]), found)

    def features(
        self,
        dataset: str,
        features: str = "summary",
        timepoints: Optional[int] = None,
        resample: Optional[str] = None,
        theta: Optional[float] = None,
    ) -> Table:
        """A feature set's wide matrix of ``dataset`` (what ``dfr features`` writes):
        ``object_id, label``, then one column per feature. ``table.to_numpy()`` and
        ``table.column("label")`` give scikit-learn's ``X`` and ``y``. Every fitted stage is
        fitted on the whole dataset."""
        return Table(
            _native.features(
                str(self.path), self.plugin_dirs, bundled_plugins(), dataset, features,
                timepoints, resample, theta,
            )
        )

    def experiment(
        self,
        datasets: Union[str, Sequence[str]],
        features: Sequence[str] = FEATURE_SETS,
        classifiers: Sequence[str] = (),
        reps: int = 10,
        cv: Optional[int] = None,
        hidden: Sequence[str] = (),
        test_share: float = 0.25,
        timepoints: Optional[int] = None,
        resample: Optional[str] = None,
        theta: Optional[float] = None,
        settings: Optional[Dict[str, Any]] = None,
    ) -> StudyResults:
        """Runs the comparative study as ``dfr experiment DATASET… --json``: each feature set
        with each classifier (the MLP when none are named; then the methods are keyed
        ``FEATURES/CLASSIFIER``) over ``reps`` stratified hold-out splits, or ``cv`` folds.
        ``settings`` are classifier parameters (``--set K=V``). Returns the results table."""
        if isinstance(datasets, str):
            datasets = [datasets]
        given = [f"{k}={json.dumps(v)}" for k, v in (settings or {}).items()]
        document = _native.experiment(
            str(self.path), self.plugin_dirs, bundled_plugins(), list(datasets),
            list(features), list(classifiers), given, reps, cv, list(hidden), test_share,
            timepoints, resample, theta, self._bar(),
        )
        return StudyResults(json.loads(document))
