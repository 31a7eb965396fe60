"""Progress of long work, shown in notebooks and terminals.

The library reports events (``start``, ``advance``, ``finish``, ``step``); :class:`Bar` shows
them with tqdm (``tqdm.auto``: a widget in Jupyter, a bar in a terminal) when it is installed,
else as lines on ``sys.stderr`` (which notebooks show under the cell).
"""

from __future__ import annotations

import sys
from typing import Any, Optional


class Bar:
    """Shows the library's progress events."""

    def __init__(self) -> None:
        try:
            from tqdm.auto import tqdm
        except ImportError:
            tqdm = None
        self._tqdm: Any = tqdm
        self._bar: Any = None
        self._what = ""
        self._total: Optional[int] = None

    def __call__(self, event: str, what: str, done: int, total: Optional[int]) -> None:
        if event == "start":
            self._close()
            self._what, self._total = what, total
            if self._tqdm is not None:
                self._bar = self._tqdm(total=total, desc=what, leave=False)
        elif event == "advance":
            if self._bar is not None:
                self._bar.update(done - self._bar.n)
            elif self._total:
                sys.stderr.write(f"\r{self._what}: {done}/{self._total}")
                sys.stderr.flush()
        elif event == "finish":
            self._close()
        elif event == "step":
            if self._tqdm is not None:
                self._tqdm.write(what, file=sys.stderr)
            else:
                sys.stderr.write(what + "\n")
                sys.stderr.flush()

    def _close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        elif self._total:
            sys.stderr.write("\n")
        self._total = None
