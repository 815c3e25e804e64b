"""The one progress bar of the package: runs, sweeps, ``report`` and ``bench`` (CLI and API).

On a terminal it is tqdm's bar; in a Jupyter notebook tqdm's widget (``tqdm.auto``; without
ipywidgets tqdm's own text bar); anywhere else (a log file, a pipe) plain lines with no
control characters, one per tenth of the way.
"""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO


def _in_notebook() -> bool:
    """True inside a Jupyter kernel (where ``tqdm.auto`` draws a widget)."""
    shell = sys.modules.get("IPython")
    get = getattr(shell, "get_ipython", None)
    ip = get() if callable(get) else None
    return ip is not None and "IPKernelApp" in getattr(ip, "config", {})


class Progress:
    """A progress bar on stderr: tqdm's on a terminal or in a notebook; elsewhere (a log
    file, a pipe) plain lines without cursor control, one per tenth of the way and one at
    the end.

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
        Draw even when the stream is not a terminal (the Python API: a widget in a
        notebook, plain lines elsewhere); the CLI draws only on a terminal.
    stream : file, optional
        Default ``sys.stderr``.

    Notes
    -----
    tqdm estimates the time left from the rate so far and shows ``?`` until it has one
    (a count still at 0: the first case of ``bench`` compiles its loops).
    """

    def __init__(self, enabled: bool, label: str = "", unit: str = "", delay: float = 2.0,
                 force: bool = False, stream: TextIO | None = None) -> None:
        self.stream = stream or sys.stderr
        isatty = getattr(self.stream, "isatty", lambda: False)
        try:
            self.tty = bool(isatty())
        except (ValueError, OSError):  # a closed stream
            self.tty = False
        self.notebook = force and not self.tty and _in_notebook()
        self.enabled = enabled and (force or self.tty)
        self.label, self.unit, self.delay = label, unit, delay
        self.t0 = time.perf_counter()
        self.shown = False
        self._tenth = -1  # the last tenth of the way written as a line (plain lines)
        self._bar: Any = None  # the tqdm bar, made at the first draw

    def _tqdm(self, total: int) -> Any:
        if self._bar is None:
            if self.notebook:
                from tqdm.auto import tqdm
            else:
                from tqdm import tqdm
            self._bar = tqdm(total=total, desc=self.label.rstrip() or None, file=self.stream,
                             unit=f" {self.unit}" if self.unit else "", leave=False,
                             dynamic_ncols=True, mininterval=0.1, initial=0,
                             bar_format=None if self.unit else
                             "{l_bar}{bar}| [{elapsed}<{remaining}{postfix}]")
        return self._bar

    def __call__(self, k: int, total: int, note: str = "") -> None:
        if not self.enabled:
            return
        el = time.perf_counter() - self.t0
        if el < self.delay and not self.shown:
            return
        self.shown = True
        if self.tty or self.notebook:
            bar = self._tqdm(total)
            if bar.total != total:
                bar.total = total
            bar.set_postfix_str(note.strip(" ,()"), refresh=False)
            bar.update(k - bar.n)
            bar.refresh()
            return
        frac = min(k / max(total, 1), 1.0)
        tenth = int(10 * frac)
        if tenth == self._tenth and k < total:
            return
        self._tenth = tenth
        eta = f"{el / frac - el:.1f} s" if frac > 0 else "?"
        count = f"{k}/{total} {self.unit}" if self.unit else f"{100 * frac:5.1f}%"
        self.stream.write(f"{self.label}{count.strip()}{note}  {el:.1f} s elapsed, "
                          f"eta {eta}\n")
        self.stream.flush()

    def step(self, label: str, k: int, total: int) -> None:
        """Show task ``k`` of ``total`` by name (``report``, ``bench``: one per case); off a
        terminal every named step is a line."""
        self.label = f"{label} "
        self._tenth = -1
        if self._bar is not None:
            self._bar.set_description_str(label, refresh=False)
        self(k, total)

    def close(self) -> None:
        """Erase the bar (the next output starts on a clean line); off a terminal the lines
        stay."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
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
