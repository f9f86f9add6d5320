"""The progress bar of ``piezoctl report`` (tqdm on stderr)."""

from __future__ import annotations

import sys
from typing import Any

__all__ = ["ProgressBar"]


class ProgressBar:
    """The report's progress over its runs (tqdm on stderr), the current run as its label.

    Parameters
    ----------
    total : int
        Number of steps.
    enabled : bool, optional
        False: print nothing.
    """

    def __init__(self, total: int, enabled: bool = True) -> None:
        self.total, self.enabled = max(total, 1), enabled
        self._bar: Any = None
        if enabled:
            from tqdm import tqdm

            tty = sys.stderr.isatty()
            self._bar = tqdm(total=self.total, unit="run", file=sys.stderr, ascii=not tty,
                             mininterval=0.5 if tty else 5.0)

    @property
    def done(self) -> int:
        """Runs finished."""
        return self._bar.n if self._bar is not None else 0

    def show(self, label: str) -> None:
        """Name what runs now.

        Parameters
        ----------
        label : str
        """
        if self._bar is not None:
            self._bar.set_postfix_str(label[:50])

    def step(self, label: str) -> None:
        """One run finished.

        Parameters
        ----------
        label : str
        """
        if self._bar is not None:
            self._bar.update(1)
            self.show(label)

    def close(self) -> None:
        """End the bar (a newline on stderr)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
