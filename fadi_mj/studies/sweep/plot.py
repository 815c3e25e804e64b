"""The figure of a sweep (``sweep.png``; needs matplotlib)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .result import SweepResult
from .spec import Sweep, _show
from .table import _is_number, units


def _label(name: str, unit: str) -> str:
    """An axis label: ``plant.constants.M0 [kg]``, ``saturated_fraction`` (no unit)."""
    return f"{name} [{unit}]" if unit else name


def plot(res: SweepResult, sweep: Sweep, path: Path) -> Path | None:
    """A PNG of the metrics over the sweep; one row of panels per metric, the axes labelled
    with their units (:func:`units`). Needs matplotlib: without it an ImportError says what
    to install (``pip install "fadi-mj[plots]"``).

    Random axes: each metric against the first random axis, a scatter per grid point. A
    numeric grid axis with more than two values: each metric against it, one line per
    combination of the other grid axes. Otherwise bars, one panel per value of the first grid
    axis (so scenarios of different scales each get their own y axis). Points that are not ok
    are marked with their status. None for a sweep without rows (interrupted before its first).
    """
    if not res.rows:
        return None
    from ...results import _optional

    matplotlib = _optional("matplotlib", "sweep.png", '"fadi-mj[plots]"')
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    unit = res.units() if res.sweep is sweep else units(sweep)
    numeric = [a for a in sweep.grid if len(a.values) > 2 and all(map(_is_number, a.values))]
    xk = sweep.ranges[0].key if sweep.ranges else (numeric[0].key if numeric else "")
    facet = "" if xk or len(sweep.grid) < 2 else sweep.grid[0].key
    facets = list(dict.fromkeys(_show(r.get(facet)) for r in res.rows)) if facet else [""]
    mets = sweep.metrics
    fig, axes = plt.subplots(len(mets), len(facets), squeeze=False, layout="constrained",
                             figsize=(max(6.5, 3.6 * len(facets)), 1.2 + 2.6 * len(mets)))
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
                if (others or marked) and ax.get_legend_handles_labels()[0]:
                    ax.legend(fontsize=7)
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
                                va="bottom", color="r", fontsize=8)
                ax.set_xticks(range(len(vals)), labels if mi == len(mets) - 1 else [],
                              rotation=60, ha="right", fontsize=7)
            tols = {r.get("tracking_tolerance") for r in ok} - {None}
            if metric == "rms_error" and len(tols) == 1:  # where tracking is held or lost
                ax.axhline(tols.pop(), color="0.4", lw=0.8, ls="--")
                ax.text(0.99, 0.98, "-- output.tracking_tolerance", transform=ax.transAxes,
                        ha="right", va="top", fontsize=7, color="0.3")
            pos = [r[metric] for r in ok if r[metric] > 0]
            if pos and max(pos) / min(pos) > 100:
                ax.set_yscale("log")
            ax.set_ylabel(_label(metric, unit.get(metric, "")))
            if facet and mi == 0:
                ax.set_title(f"{facet} = {fv}", fontsize=9)
            ax.grid(alpha=0.3)
    counts = res.counts_text()
    fig.suptitle(f"sweep {sweep.name or sweep.scenario}: {len(res.rows)} runs ({counts})",
                 fontsize=10)
    from ...outputs import atomic_write

    atomic_write(path, lambda fh: fig.savefig(fh, format="png", dpi=110))
    plt.close(fig)
    return path


def _log_spaced(values: Sequence[Any]) -> bool:
    v = [float(x) for x in values]
    return min(v) > 0 and max(v) / min(v) > 50
