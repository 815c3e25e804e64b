"""What a sweep returns (:class:`SweepResult`) and what an engine hands back
(:class:`EngineRun`), with their counts."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from .spec import TRACKING, Sweep

Progress = Callable[[int, int, dict[str, Any]], None]


@dataclass
class SweepResult:
    """Rows (ordered by point), the columns, and how the sweep ran.

    ``jobs`` is the number of workers (the cluster's threads for ``engine = "dask"``);
    ``lost`` lists the workers lost while running a point (``worker``, ``point``, ``cause``,
    ``rerun``: whether the point was run again). ``stopped`` says why the engine ended before
    every point ran (the Dask scheduler was lost), None otherwise.
    """

    rows: list[dict[str, Any]]
    columns: list[str]
    jobs: int
    wall_time_s: float
    interrupted: bool = False
    engine: str = "local"
    lost: list[dict[str, Any]] = field(default_factory=list)
    sweep: Sweep | None = None
    stopped: str | None = None

    def units(self) -> dict[str, str]:
        """The unit of each swept key and metric column (:func:`units`; empty: none)."""
        from .table import units

        return units(self.sweep) if self.sweep is not None else {}

    def to_pandas(self) -> Any:
        """The rows as a ``pandas.DataFrame`` indexed by ``point``, one column per entry of
        ``columns`` (swept keys, ``status``, ``bounded``, ``tracking``, the metrics), units in
        ``df.attrs["units"]`` (column -> unit, e.g. ``"rms_error": "rad"``; columns without a
        unit are left out), the status and tracking counts in ``df.attrs["status"]`` and
        ``df.attrs["tracking"]``. Needs pandas (``pip install "fadi-mj[dataframes]"``)."""
        from ...results import _optional

        pd = _optional("pandas", "to_pandas()", '"fadi-mj[dataframes]"')
        cols = [c for c in self.columns if c != "point"]
        df = pd.DataFrame([{c: r.get(c) for c in cols} for r in self.rows], columns=cols,
                          index=pd.Index([r["point"] for r in self.rows], name="point"))
        df.attrs["units"] = {c: u for c, u in self.units().items() if u and c in cols}
        df.attrs["status"] = self.counts()
        df.attrs["tracking"] = self.tracking_counts()
        return df

    def plot(self, ax: Any = None, *, sweep: Sweep | None = None,
             preset: str | None = None) -> Any:
        """Draw the metrics over the sweep (what ``sweep.png`` shows; :func:`~fadi_mj.studies.
        sweep.plot.draw`): a row of panels per metric, the axes with their units.

        Parameters
        ----------
        ax : Axes or sequence of Axes, optional
            Where to draw: one per metric and panel (``plot.shape(res, sweep)``: a grid of
            scenarios gets a panel each), in the caller's figure and style. None: a new
            figure at ``preset``.
        sweep : Sweep, optional
            What was swept (default: the result's own ``sweep``).
        preset : {"column", "two-column"}, optional
            The new figure's width (default: a column for one panel per metric, else both).

        Returns
        -------
        fadi_mj.plotting.FigurePlot
            ``lines``, ``axes``, ``figure``, ``legend``.

        Raises
        ------
        ImportError
            Without matplotlib, in one line: ``pip install "fadi-mj[plots]"``.
        ValueError
            No sweep to plot against, no rows, or ``ax`` of another number of axes.
        """
        from .plot import draw

        sweep = sweep or self.sweep
        if sweep is None:
            raise ValueError("SweepResult.plot: this result does not hold its Sweep: pass "
                             "sweep=")
        return draw(self, sweep, ax, preset)

    def counts(self) -> dict[str, int]:
        """Rows per status."""
        return _status_counts(self.rows)

    def tracking_counts(self) -> dict[str, int]:
        """Rows per ``tracking`` value (``held``, ``lost``, ``-``)."""
        return tracking_counts(self.rows)

    def counts_text(self) -> str:
        """The status counts in words, with the ok rows that lost tracking:
        ``"64 ok (38 lost tracking)"``."""
        return counts_text(self.rows)


@dataclass
class EngineRun:
    """What an engine hands back to :func:`run_sweep`: the finished rows in any order, the
    number of workers, whether it was interrupted, and the lost workers. The engine fills it
    as it goes (``into=``), so that an interrupt that escapes the engine, while it stops its
    workers or closes its cluster, still leaves every finished row with :func:`run_sweep`.
    ``stopped``: why it ended before every point ran (not an interrupt), or None."""

    rows: list[dict[str, Any]]
    jobs: int
    interrupted: bool = False
    lost: list[dict[str, Any]] = field(default_factory=list)
    stopped: str | None = None


def _status_counts(rows: Sequence[dict[str, Any]]) -> dict[str, int]:
    return dict(Counter(r["status"] for r in rows))


def tracking_counts(rows: Sequence[dict[str, Any]]) -> dict[str, int]:
    """Rows per ``tracking`` value, in the order held, lost, - (absent values left out)."""
    c = Counter(r.get("tracking", "-") for r in rows)
    return {k: c[k] for k in TRACKING if c[k]}


def counts_text(rows: Sequence[dict[str, Any]]) -> str:
    """``"60 ok (38 lost tracking), 4 diverged"``: each status, the ok rows whose tracking
    was lost beside ``ok``."""
    lost = tracking_counts(rows).get("lost", 0)
    return ", ".join(f"{v} {k}" + (f" ({lost} lost tracking)" if k == "ok" and lost else "")
                     for k, v in sorted(_status_counts(rows).items()))
