"""Type stubs of dfr's extension module (python/src/lib.rs): the application library's calls.
Use the wrappers in `dfr` (Workspace, Run, DfrTransformer); these are their engine."""

from typing import Any, Callable, List, Optional, Sequence, Tuple

import numpy as np
import numpy.typing as npt

Progress = Optional[Callable[[str, str, int, Optional[int]], None]]

class DfrError(Exception):
    """An error of dfr, with the message the CLI prints."""

class Table:
    """Arrow record batches held by the library (Arrow PyCapsule interface)."""

    def __arrow_c_stream__(self, requested_schema: Any = None) -> Any: ...
    @property
    def num_rows(self) -> int: ...
    @property
    def column_names(self) -> List[str]: ...
    def __len__(self) -> int: ...
    def column(self, name: str) -> List[Any]: ...
    def to_numpy(self, skip: int = 2) -> npt.NDArray[np.float64]: ...

class Stream:
    """Record batches computed as they are read, exported once (Arrow PyCapsule interface)."""

    def __arrow_c_stream__(self, requested_schema: Any = None) -> Any: ...

class FeatureFit:
    def __init__(
        self,
        plugin_dirs: Sequence[str],
        bundled: Optional[str],
        features: str,
        timepoints: Optional[int],
        resample: Optional[str],
        theta: Optional[float],
        stage_params: str,
    ) -> None: ...
    def fit(
        self, x: npt.NDArray[np.float64], labels: Sequence[str], sensors: Sequence[str]
    ) -> None: ...
    def transform(self, x: npt.NDArray[np.float64], sensors: Sequence[str]) -> Table: ...

def datasets_table(root: str) -> Table: ...
def runs_table(root: str) -> Table: ...
def import_frame(
    root: str,
    frame: Any,
    name: str,
    object_id: str,
    label: str,
    t: str,
    split: str,
    discrete: Sequence[str],
    replace: bool,
    progress: Progress,
) -> str: ...
def import_file(
    root: str,
    file: str,
    name: Optional[str],
    format: Optional[str],
    object_id: str,
    label: str,
    t: str,
    split: str,
    discrete: Sequence[str],
    replace: bool,
    progress: Progress,
) -> str: ...
def simulate_mira(
    root: str, name: str, seed: int, reps: int, replace: bool, progress: Progress
) -> str: ...
def mine(
    root: str,
    plugin_dirs: Sequence[str],
    bundled: Optional[str],
    dataset: str,
    miner: str,
    params: str,
    timepoints: Optional[int],
    resample: Optional[str],
    normalise: str,
    pairs: Sequence[str],
    out: Optional[str],
    force: bool,
    dry_run: bool,
    progress: Progress,
) -> str: ...
def trends(
    root: str,
    run: int,
    peak_at: Optional[int],
    pair: Optional[str],
    class_: Optional[str],
    top: Optional[int],
    min_support: Optional[float],
    level: str,
) -> Table: ...
def plot(
    root: str,
    run: int,
    pair: Optional[str],
    class_: Optional[str],
    top: Optional[int],
    out: str,
    width: int,
    height: int,
    force: bool,
) -> Tuple[int, str, str]: ...
def features(
    root: str,
    plugin_dirs: Sequence[str],
    bundled: Optional[str],
    dataset: str,
    features: str,
    timepoints: Optional[int],
    resample: Optional[str],
    theta: Optional[float],
) -> Table: ...
def experiment(
    root: str,
    plugin_dirs: Sequence[str],
    bundled: Optional[str],
    datasets: Sequence[str],
    features: Sequence[str],
    classifiers: Sequence[str],
    settings: Sequence[str],
    reps: int,
    cv: Optional[int],
    hidden: Sequence[str],
    test_share: float,
    timepoints: Optional[int],
    resample: Optional[str],
    theta: Optional[float],
    progress: Progress,
) -> str: ...
def table_from_json(rows: str, first: Sequence[str]) -> Table: ...
def partition_fit(
    root: str,
    plugin_dirs: Sequence[str],
    bundled: Optional[str],
    table: Any,
    shown: str,
    timepoints: Optional[int],
    resample: Optional[str],
    normalise: str,
) -> str: ...
def partition_chain(
    root: str,
    plugin_dirs: Sequence[str],
    bundled: Optional[str],
    fits: Sequence[str],
    timepoints: Optional[int],
    resample: Optional[str],
    normalise: str,
    miner: str,
    params: str,
) -> str: ...
def partition_mine(
    root: str,
    plugin_dirs: Sequence[str],
    bundled: Optional[str],
    table: Any,
    shown: str,
    chain: str,
) -> Stream: ...
def features_fit(
    root: str,
    plugin_dirs: Sequence[str],
    bundled: Optional[str],
    table: Any,
    shown: str,
    features: str,
    timepoints: Optional[int],
    resample: Optional[str],
    theta: Optional[float],
) -> str: ...
def features_chain(
    root: str,
    plugin_dirs: Sequence[str],
    bundled: Optional[str],
    fits: Sequence[str],
    features: str,
    timepoints: Optional[int],
    resample: Optional[str],
    theta: Optional[float],
) -> str: ...
def features_tally(
    root: str,
    plugin_dirs: Sequence[str],
    bundled: Optional[str],
    table: Any,
    shown: str,
    chain: str,
) -> str: ...
def features_select(
    root: str,
    plugin_dirs: Sequence[str],
    bundled: Optional[str],
    chain: str,
    tallies: Sequence[str],
) -> str: ...
def features_partition(
    root: str,
    plugin_dirs: Sequence[str],
    bundled: Optional[str],
    table: Any,
    shown: str,
    chain: str,
) -> Table: ...
def register_run(
    workspace: str,
    plugin_dirs: Sequence[str],
    bundled: Optional[str],
    name: str,
    chain: str,
    trends: Any,
    outputs: str,
) -> str: ...
