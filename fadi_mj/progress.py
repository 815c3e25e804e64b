"""The one progress bar of the package: runs, sweeps, ``report`` and ``bench`` (CLI and API).

On a terminal it is one line redrawn with a carriage return; anywhere else (Jupyter, a log
file, a pipe) it writes plain lines and no control characters.
"""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO


class Progress:
    """A progress bar on stderr: on a terminal one line redrawn in place (carriage return);
    elsewhere (a notebook's output area, a log file, a pipe) plain lines without cursor
    control, one per tenth of the way and one at the end.

    Parameters
    ----------
    enabled : bool
        False: draw nothing.
    label : str
        Printed before the bar.
    unit : str
        With a unit the bar shows ``k/total unit``, else a percentage.
    delay : float
        Seconds before the first draw, so that short tasks print nothing.
    force : bool
        Draw even when the stream is not a terminal (the Python API, in a notebook too), as
        plain lines; the CLI draws only on a terminal.
    stream : file, optional
        Default ``sys.stderr``.
    """

    def __init__(self, enabled: bool, label: str = "", unit: str = "", delay: float = 2.0,
                 force: bool = False, stream: TextIO | None = None) -> None:
        self.stream = stream or sys.stderr
        isatty = getattr(self.stream, "isatty", lambda: False)
        try:
            self.tty = bool(isatty())
        except (ValueError, OSError):  # a closed stream
            self.tty = False
        self.enabled = enabled and (force or self.tty)
        self.label, self.unit, self.delay = label, unit, delay
        self.t0 = time.perf_counter()
        self.shown = False
        self._tenth = -1  # the last tenth of the way written as a line (not a terminal)

    def __call__(self, k: int, total: int, note: str = "") -> None:
        if not self.enabled:
            return
        el = time.perf_counter() - self.t0
        if el < self.delay and not self.shown:
            return
        frac = min(k / max(total, 1), 1.0)
        eta = el / frac - el if frac > 0 else 0.0
        count = f" {k}/{total} {self.unit}" if self.unit else f" {100 * frac:5.1f}%"
        if not self.tty:
            tenth = int(10 * frac)
            if tenth == self._tenth and k < total:
                return
            self._tenth = tenth
            self.shown = True
            self.stream.write(f"{self.label}{count.strip()}{note}  {el:.1f} s elapsed, "
                              f"eta {eta:.1f} s\n")
            self.stream.flush()
            return
        self.shown = True
        bar = "#" * int(30 * frac)
        self.stream.write(f"\r{self.label}[{bar:<30}]{count}{note}  {el:6.1f} s  "
                          f"eta {eta:6.1f} s ")
        self.stream.flush()

    def step(self, label: str, k: int, total: int) -> None:
        """Show task ``k`` of ``total`` by name (``report``, ``bench``: one per case); off a
        terminal every named step is a line."""
        self.label = f"{label} "
        self._tenth = -1
        self(k, total)

    def close(self) -> None:
        """Erase the bar (the next output starts on a clean line); off a terminal the lines
        stay."""
        if self.shown and self.tty:
            self.stream.write("\r" + " " * 90 + "\r")
            self.stream.flush()
        self.shown = False


class SweepProgress(Progress):
    """The bar of a sweep (``fadi-mj sweep`` and ``fadi_mj.sweep(progress=True)``): points
    done, how many were not ok and how many ok ones lost tracking; called with each finished
    row as ``(done, total, row)``."""

    def __init__(self, enabled: bool, label: str = "", delay: float = 0.0, force: bool = False,
                 stream: TextIO | None = None) -> None:
        super().__init__(enabled, label, unit="points", delay=delay, force=force,
                         stream=stream)
        self.bad = self.lost = 0

    def __call__(self, done: int, total: int, row: Any = None) -> None:  # type: ignore[override]
        if isinstance(row, dict):
            self.bad += row.get("status") != "ok"
            self.lost += row.get("tracking") == "lost"
        note = ", ".join(t for t in (f"{self.bad} not ok" if self.bad else "",
                                     f"{self.lost} lost tracking" if self.lost else "") if t)
        super().__call__(done, total, f", {note}" if note else "")
