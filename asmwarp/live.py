"""A live status line for long runs of ``asmwarp plan`` and ``plan-path`` (issue 33).

On a terminal one line on stderr is rewritten in place: what the planner is doing (parts out of
the total, the part being searched and its depth), the time spent and the budget left, ticking
while a search runs. When stderr is not a terminal (a log file, a pipe, a batch job) nothing is
written, so logs hold only the summary.
"""

from __future__ import annotations

import shutil
import sys
import threading
import time
from typing import TextIO

REFRESH_S = 0.5
"""Period at which the elapsed time and the budget left are redrawn [s]."""
CLEAR = "\r\033[K"
"""Carriage return, then erase to the end of the line (ANSI)."""


class LiveLine:
    """One status line, redrawn in place every ``REFRESH_S`` and at every ``update``.

    Args:
        budget_s: the run's budget [s], for the time left; None shows the elapsed time only.
        stream: where to draw (default stderr); nothing is drawn unless it is a terminal.
        enabled: False draws nothing (``--quiet``).
    """

    def __init__(self, budget_s: float | None = None, *, stream: TextIO | None = None, enabled: bool = True):
        self.stream = stream or sys.stderr
        self.on = enabled and self.stream.isatty()
        self.budget_s = budget_s
        self.t0 = time.perf_counter()
        self.text = ""
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._tick, name="asmwarp-live-line", daemon=True)
        if self.on:
            self._thread.start()

    def update(self, text: str) -> None:
        """Show ``text`` (what the run is doing now)."""
        self.text = text
        self._draw()

    def close(self) -> None:
        """Stop redrawing and erase the line, so that the summary after it starts clean."""
        self._stop.set()
        if self.on:
            self._thread.join()
            with self._lock:
                self.stream.write(CLEAR)
                self.stream.flush()

    def __enter__(self) -> "LiveLine":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _tick(self) -> None:
        while not self._stop.wait(REFRESH_S):
            self._draw()

    def _draw(self) -> None:
        if not self.on:
            return
        spent = time.perf_counter() - self.t0
        left = "" if self.budget_s is None else f", {max(self.budget_s - spent, 0.0):.0f} s left"
        line = f"[{spent:.1f} s{left}] {self.text}"
        width = max(shutil.get_terminal_size().columns - 1, 20)
        with self._lock:
            self.stream.write(CLEAR + line[:width])
            self.stream.flush()
