"""The figure of a sweep (``sweep.png``; needs matplotlib)."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .result import SweepResult
from .spec import Sweep, _show
from .table import _is_number, units


def _label(name: str, unit: str) -> str:
    """An axis label: ``plant.constants.M0 [kg]``, ``saturated_fraction`` (no unit)."""
    return f"{name} [{unit}]" if unit else name


def plot(res: SweepResult, sweep: Sweep, path: Path) -> Path | None:
    """``sweep.png``: :func:`draw`'s figure, written as a 300 dpi PNG. Needs matplotlib:
    without it an ImportError says what to install (``pip install "fadi-mj[plots]"``). None
    for a sweep without rows (interrupted before its first)."""
    if not res.rows:
        return None
    from ... import plotting as P
    from ...results import _optional

    matplotlib = _optional("matplotlib", "sweep.png", '"fadi-mj[plots]"')
    matplotlib.use("Agg")
    drawn = draw(res, sweep)
    from ...outputs import atomic_write

    atomic_write(path, lambda fh: P.save(drawn.figure, fh, fmt="png", preset=drawn.preset))
    P.pyplot().close(drawn.figure)
    return path


def shape(res: SweepResult, sweep: Sweep) -> tuple[int, int]:
    """The axes :func:`draw` needs: (metrics, panels per metric)."""
    return len(sweep.metrics), len(_facets(res, sweep)[1])


def _x_axis(sweep: Sweep) -> tuple[str, list[Any]]:
    """The key on the panels' x axis ("": bars), and the numeric grid axes of more than two
    values."""
    numeric = [a for a in sweep.grid if len(a.values) > 2 and all(map(_is_number, a.values))]
    return (sweep.ranges[0].key if sweep.ranges else (numeric[0].key if numeric else ""),
            numeric)


def _facets(res: SweepResult, sweep: Sweep) -> tuple[str, list[str]]:
    """The grid axis whose values get a panel each ("": none), and those values."""
    xk = _x_axis(sweep)[0]
    facet = "" if xk or len(sweep.grid) < 2 else sweep.grid[0].key
    return facet, (list(dict.fromkeys(_show(r.get(facet)) for r in res.rows)) if facet
                   else [""])


def draw(res: SweepResult, sweep: Sweep, ax: Any = None, preset: str | None = None) -> Any:
    """Draw the metrics over the sweep; one row of panels per metric, the axes labelled with
    their units (:func:`units`).

    Random axes: each metric against the first random axis, a scatter per grid point. A
    numeric grid axis with more than two values: each metric against it, one line per
    combination of the other grid axes. Otherwise bars, one panel per value of the first grid
    axis (so scenarios of different scales each get their own y axis). Points that are not ok
    are marked with their status.

    Parameters
    ----------
    res : SweepResult
        With rows.
    sweep : Sweep
        What was swept.
    ax : Axes or sequence of Axes, optional
        Where to draw: :func:`shape` of them (metrics x panels), in the caller's figure and
        style. None: a new figure at ``preset``.
    preset : {"column", "two-column"}, optional
        The new figure's width (default: a column for one panel per metric, else both).

    Returns
    -------
    fadi_mj.plotting.FigurePlot

    Raises
    ------
    ValueError
        A sweep without rows, or ``ax`` of another number of axes than :func:`shape`.
    """
    if not res.rows:
        raise ValueError("SweepResult.plot: the sweep has no rows (interrupted before its "
                         "first point)")
    from ... import plotting as P

    unit = res.units() if res.sweep is sweep else units(sweep)
    facet, facets = _facets(res, sweep)
    mets = sweep.metrics
    preset = preset or ("column" if len(facets) == 1 else "two-column")
    axes, made = P.axes_or_new(ax, (len(mets), len(facets)), "SweepResult.plot",
                               preset=preset, height=0.9 + 1.9 * len(mets))
    with P.style(preset) if made else contextlib.nullcontext():
        before = P.lines_before(axes)
        wants = _panels(res, sweep, axes, unit, facet, facets)
        legends = np.full(axes.shape, None, dtype=object)
        for k, ax in enumerate(axes.flat):  # once each panel is complete
            if wants.flat[k]:
                legends.flat[k] = P.place_legend(ax)
        if made:
            axes.flat[0].figure.suptitle(f"sweep {sweep.name or sweep.scenario}: "
                                         f"{len(res.rows)} runs ({res.counts_text()})")
    return P.collect(axes, before, legends, preset)


def _panels(res: SweepResult, sweep: Sweep, axes: np.ndarray, unit: dict[str, str],
            facet: str, facets: list[str]) -> np.ndarray:
    """:func:`draw`'s panels into ``axes``; returns which of them want a legend."""
    xk, numeric = _x_axis(sweep)
    mets = sweep.metrics
    wants = np.zeros(axes.shape, dtype=bool)
    for mi, metric in enumerate(mets):
        for fi, fv in enumerate(facets):
            ax = axes[mi][fi]
            rows = [r for r in res.rows if not facet or _show(r.get(facet)) == fv]
            ok = [r for r in rows if r["status"] == "ok" and r.get(metric) is not None]
            if xk:
                others = [a.key for a in sweep.grid if a.key != xk]
                groups: dict[str, list[dict[str, Any]]] = {}
                for r in rows:
                    lab = ", ".join(f"{k}={_show(r.get(k))}" for k in others) or metric
                    groups.setdefault(lab, []).append(r)
                marked = False
                for gi, (lab, rs) in enumerate(groups.items()):
                    color = f"C{gi % 10}"
                    good = sorted((r for r in rs if r in ok), key=lambda r: r[xk])
                    xs, ys = [r[xk] for r in good], [r[metric] for r in good]
                    if sweep.ranges:
                        ax.scatter(xs, ys, s=12, color=color, label=lab)
                    else:
                        ax.plot(xs, ys, "o-", color=color, label=lab)
                    # points that are not ok: an x on the axis, in the group's colour
                    bad = [r[xk] for r in rs if r["status"] != "ok" and _is_number(r.get(xk))]
                    if bad:
                        ax.scatter(bad, [0.03] * len(bad), marker="x", s=22, color=color,
                                   transform=ax.get_xaxis_transform(), clip_on=False)
                        marked = True
                if marked:
                    ax.scatter([], [], marker="x", color="k", label="not ok (x on the axis)")
                wants[mi, fi] = bool(others or marked)
                allx = [float(r[xk]) for r in rows if _is_number(r.get(xk))]
                logx = bool(numeric) and xk == numeric[0].key and _log_spaced(numeric[0].values)
                if logx:
                    ax.set_xscale("log")
                if allx and max(allx) > min(allx):  # x markers do not widen the limits
                    lo, hi = min(allx), max(allx)
                    if logx:
                        pad = (hi / lo) ** 0.04
                        ax.set_xlim(lo / pad, hi * pad)
                    else:
                        pad = 0.04 * (hi - lo)
                        ax.set_xlim(lo - pad, hi + pad)
                ax.set_xlabel(_label(xk, unit.get(xk, "")))
            else:
                keys = [a.key for a in sweep.grid if a.key != facet]
                labels = [", ".join(f"{k.split('.')[-1]}={_show(r.get(k))}" for k in keys)
                          for r in rows]
                vals = [r.get(metric) if r["status"] == "ok" and r.get(metric) is not None
                        else math.nan for r in rows]
                ax.bar(range(len(vals)), vals)
                for i, r in enumerate(rows):
                    if not math.isfinite(vals[i]):
                        ax.text(i, 0.02, r["status"] if r["status"] != "ok" else "-",
                                transform=ax.get_xaxis_transform(), rotation=90, ha="center",
                                va="bottom", color="r", fontsize="small")
                ax.set_xticks(range(len(vals)), labels if mi == len(mets) - 1 else [],
                              rotation=60, ha="right", fontsize="small")
            tols = {r.get("tracking_tolerance") for r in ok} - {None}
            if metric == "rms_error" and len(tols) == 1:  # where tracking is held or lost
                ax.axhline(tols.pop(), color="0.4", lw=0.8, ls="--",
                           label="output.tracking_tolerance")
                wants[mi, fi] = True
            pos = [r[metric] for r in ok if r[metric] > 0]
            if pos and max(pos) / min(pos) > 100:
                ax.set_yscale("log")
            ax.set_ylabel(_label(metric, unit.get(metric, "")))
            if facet and mi == 0:
                ax.set_title(f"{facet} = {fv}")
            ax.grid(True)
    return wants


def _log_spaced(values: Sequence[Any]) -> bool:
    v = [float(x) for x in values]
    return min(v) > 0 and max(v) / min(v) > 50
