"""A sweep's rows as files and text: the table (CSV, Parquet), the summary lines, the units
of its columns, and every file of ``fadi-mj sweep --out`` (:func:`write_sweep_files`)."""

from __future__ import annotations

import csv
import io
import json
import re
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ...scenario import (
    ScenarioError,
    toml_value,
)
from .result import SweepResult, counts_text
from .spec import HEAD_COLUMNS, METRIC_COLUMNS, PLOTTABLE, SCENARIO_KEY, Sweep, _show


def columns(rows: Sequence[dict[str, Any]], keys: Sequence[str]) -> list[str]:
    """Head, parameter, metric and observer columns present in ``rows``."""
    obs = sorted({k for r in rows for k in r if k.startswith("observer_rms_error_")},
                 key=lambda k: int(k.rsplit("_", 1)[1]))
    return [*HEAD_COLUMNS, *keys, *METRIC_COLUMNS, *obs]


# ------------------------------------------------------------------ output -------------------


def _cell(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list):
        return toml_value(v)
    return v


def write_table(res: SweepResult, out: Path) -> list[Path]:
    """``out/sweep.csv`` (and ``out/sweep.parquet`` where pyarrow is installed)."""
    from ...outputs import atomic_write

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(res.columns)
    for r in res.rows:
        w.writerow([_cell(r.get(c)) for c in res.columns])
    written = [out / "sweep.csv"]
    atomic_write(written[0], lambda fh: fh.write(buf.getvalue()), mode="w")
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return written
    cols = {}
    for c in res.columns:
        vals = [r.get(c) for r in res.rows]
        if any(isinstance(v, list) for v in vals) or len({type(v) for v in vals
                                                           if v is not None}) > 1:
            vals = [None if v is None else toml_value(v) if not isinstance(v, str) else v
                    for v in vals]
        cols[c] = vals
    table = pa.table(cols)
    written.append(out / "sweep.parquet")
    atomic_write(written[1], lambda fh: pq.write_table(table, fh))
    return written


def summary_lines(res: SweepResult, sweep: Sweep) -> list[str]:
    """A text table: one line per grid point with each metric (mean [min, max] over the
    draws of a Monte Carlo sweep), the largest raw |u|, the mean saturated fraction and the
    count of each status."""
    gkeys = [a.key for a in sweep.grid]
    groups: dict[tuple[str, ...], list[dict[str, Any]]] = {}
    for r in res.rows:
        groups.setdefault(tuple(_show(r.get(k)) for k in gkeys), []).append(r)
    many = sweep.samples > 1
    metrics = [m for m in sweep.metrics if m != "max_abs_u"]
    heads = [f"{m} mean [min, max]" if many else m for m in metrics]
    table = []
    for g, rs in groups.items():
        cells = list(g)
        ok = [r for r in rs if r["status"] == "ok"]
        for m in metrics:
            vals = [r[m] for r in ok if r.get(m) is not None]
            if not vals:
                cells.append("-")
            elif many:
                cells.append(f"{np.mean(vals):.4g} [{min(vals):.4g}, {max(vals):.4g}]")
            else:
                cells.append(f"{vals[0]:.4g}")
        us = [r["max_abs_u"] for r in rs if r.get("max_abs_u") is not None]
        cells.append(f"{max(us):.4g}" if us else "-")
        sat = [r["saturated_fraction"] for r in ok if r.get("saturated_fraction") is not None]
        cells.append(f"{np.mean(sat):.3f}" if sat else "-")
        cells.append(counts_text(rs))
        table.append(cells)
    head = [*gkeys, *heads, "max|u| raw", "saturated", "runs"]
    w = [max([len(head[i]), *(len(c[i]) for c in table)]) for i in range(len(head))]
    n_left = len(gkeys)
    fmt = [("<" if i < n_left or i == len(head) - 1 else ">") for i in range(len(head))]
    return ["  ".join(f"{c:{fmt[i]}{w[i]}}" for i, c in enumerate(row)).rstrip()
            for row in [head, *table]]


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


#: Unit of each metric: ``y`` the output's, ``u`` the input's, else literal (empty: none).
METRIC_UNITS = {"rms_error": "y", "max_abs_error": "y", "abs_error_end": "y",
                "tracking_tolerance": "y", "max_abs_u": "u", "max_abs_u_applied": "u",
                "saturated_fraction": "", "t_end": "s", "wall_time_s": "s", "steps": ""}
_NO_UNIT = ("", "-", "1")


def units(sweep: Sweep) -> dict[str, str]:
    """The unit of every swept key and metric column (empty: dimensionless or unknown).

    A key's unit is its declaration's (``fadi-mj keys``); ``unit of x1`` and ``unit of u``
    become the scenario's output and input units, and ``system.constants.M0`` or
    ``plant.constants.M0`` the unit its domain declares (:attr:`Model.units
    <fadi_mj.domains.base.Model.units>`: ``kg``). Units are read from
    the sweep's scenarios (each built once); where they disagree (a grid over scenarios of
    different systems) the output's unit reads ``unit of x1``.
    """
    from ...scenario import keys as all_keys
    from ...scenario import load

    ys, us, docs = set(), set(), []
    for name in [str(v) for v in sweep.grid_values(SCENARIO_KEY)] or [sweep.scenario]:
        try:
            sc = load(sweep.scenario_file(name), sweep.sets, trust_code=sweep.trust_code)
        except (ScenarioError, ValueError):
            continue
        ys.add(sc.nominal.system.state_units[0])
        us.add(sc.nominal.system.input_unit)
        docs.append({**sc.true.units, **sc.nominal.units})
    y = ys.pop() if len(ys) == 1 else "unit of x1"
    u = us.pop() if len(us) == 1 else "unit of u"
    declared_units = {p: f.metadata["unit"] for p, f, _ in all_keys()}

    def unit_of(k: str) -> str:
        base = re.sub(r"\[\d+\]$", "", k)
        parts = base.split(".")
        if len(parts) == 3 and parts[1] == "constants":
            unit = next((d[parts[2]] for d in docs if parts[2] in d), "")
            return "" if unit in _NO_UNIT else unit
        unit = declared_units.get(base, "")
        unit = unit.replace("unit of x1", y).replace("unit of u", u)
        return "" if unit in (*_NO_UNIT, "SI") else unit

    out = {k: unit_of(k) for k in sweep.keys() if k != SCENARIO_KEY}
    for m, kind in METRIC_UNITS.items():
        unit = {"y": y, "u": u}.get(kind, kind)
        out[m] = "" if unit in _NO_UNIT else unit
    return out


def write_sweep_files(res: SweepResult, sweep: Sweep, out: Path, name: str,
                      address: str | None = None, keep: Any = None,
                      timing: dict[str, Any] | None = None, n_pts: int | None = None,
                      record: bool = True, warn: Callable[[str], None] | None = None
                      ) -> list[Path]:
    """The sweep's files in ``out`` (``fadi-mj sweep`` and ``fadi_mj.sweep(out=)``): the
    table (:func:`write_table`), ``sweep.json``, ``sweep.png`` and, with ``record``,
    ``sweep.rrd``; each written or, an older sweep's, removed.

    Parameters
    ----------
    res, sweep
        The rows and what was swept.
    name
        The sweep's name in ``sweep.json``.
    address
        The Dask scheduler's address (None: none).
    keep
        The folder of the points' trajectories (``--keep-trajectories``), or None.
    timing
        ``--timing``'s figures (empty: none).
    n_pts
        Points of the sweep (default ``len(sweep.points())``).
    warn
        Called with one line where matplotlib is missing (no ``sweep.png``).

    Returns
    -------
    list of Path
        The files written.
    """
    n_pts = len(sweep.points()) if n_pts is None else n_pts
    timing = timing or {}

    out.mkdir(parents=True, exist_ok=True)
    files = write_table(res, out)
    spec = {"name": name, "description": sweep.description, "scenario": sweep.scenario,
            "grid": {a.key: list(a.values) for a in sweep.grid},
            "range": {a.key: [a.low, a.high, "log" if a.log else "uniform"]
                      for a in sweep.ranges},
            "samples": sweep.samples, "seed": sweep.seed, "set": sweep.sets,
            "metrics": sweep.metrics}
    info = {"sweep": spec, "points": n_pts, "done": len(res.rows), "status": res.counts(),
            "engine": res.engine, "scheduler": address, "jobs": res.jobs,
            "tracking": res.tracking_counts(), "wall_time_s": res.wall_time_s,
            "cpu_time_s": sum(r.get("wall_time_s") or 0.0 for r in res.rows),
            "interrupted": res.interrupted, "stopped": res.stopped, "lost_workers": res.lost,
            "keep_trajectories": bool(keep), "timing": timing}
    from ...outputs import atomic_write

    text = json.dumps(info, indent=2) + "\n"
    atomic_write(out / "sweep.json", lambda fh: fh.write(text), mode="w")
    files.append(out / "sweep.json")
    from .plot import plot  # (plot reads this module's units)

    try:
        png = plot(res, sweep, out / "sweep.png")
    except ImportError as exc:  # matplotlib is optional: say so, the rest is written
        if warn is not None:
            warn(f"{exc}; no sweep.png")
        png = None
    if png:
        files.append(png)
    else:
        (out / "sweep.png").unlink(missing_ok=True)  # an older sweep's
    if record and res.rows:
        from ...recording import write_sweep_recording

        write_sweep_recording(out / "sweep.rrd", res.rows, sweep.keys(), PLOTTABLE, spec)
        files.append(out / "sweep.rrd")
    else:
        (out / "sweep.rrd").unlink(missing_ok=True)  # an older sweep's, not this one's
    if keep and (out / "points").is_dir():
        files.append(out / "points")
    return files


def clear_points(out: Path) -> None:
    """Remove an earlier sweep's ``out/points/`` (``--overwrite``: no point folders of it are
    left beside the new table), where it holds point folders only."""
    points = Path(out) / "points"
    if points.is_dir() and all(p.name.isdigit() for p in points.iterdir()):
        shutil.rmtree(points)
