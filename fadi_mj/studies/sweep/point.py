"""One point of a sweep: its task run to a row of metrics (:func:`run_point`), and the row
of a point that never ran (:func:`lost_row`)."""

from __future__ import annotations

import math
import time
import traceback
from pathlib import Path
from typing import Any

from ...scenario import (
    DEFAULTS,
    ScenarioError,
    apply_overrides,
    load_raw,
    toml_value,
)
from .spec import SCENARIO_KEY


def run_point(task: dict[str, Any]) -> dict[str, Any]:
    """Run one point (in a worker process) and return its row; never raises.

    ``task`` holds ``scenario``, ``sets`` (the sweep's fixed overrides), ``point``,
    ``sample`` and ``values``; with ``out`` (a folder) the run's ``trajectory.npz`` and
    ``summary.json`` are written there as ``fadi-mj run --no-record`` writes them. Status:
    ``ok``, ``diverged``, ``failed`` (the run raised) or ``invalid`` (the point's scenario
    does not validate).
    """
    import importlib

    from ...runner import run_summary, run_to_files
    from ...scenario import build

    vals = dict(task["values"])
    row: dict[str, Any] = {"point": task["point"], "sample": task["sample"], **vals}
    scen = str(vals.get(SCENARIO_KEY, task["scenario"]))
    scen = task.get("scenario_files", {}).get(scen, scen)
    overrides = [*task["sets"], *(f"{k}={toml_value(v)}" for k, v in vals.items()
                                  if k != SCENARIO_KEY)]
    t0 = time.perf_counter()
    try:
        for mod in task.get("domain_modules", ()):  # domains registered outside the package
            importlib.import_module(mod)
    except Exception as exc:  # a worker that lacks the module: a row, not a crash
        return {**row, "status": "failed", "tracking": "-", "message": f"cannot import "
                f"domain module: {type(exc).__name__}: {exc}",
                "wall_time_s": time.perf_counter() - t0}
    try:
        raw = apply_overrides(load_raw(scen), overrides, flag="point", defaults=DEFAULTS)
        sc = build(raw, source=scen, trusted=bool(task.get("trust_code", False)))
    except ScenarioError as exc:
        return {**row, "status": "invalid", "tracking": "-", "message": str(exc),
                "wall_time_s": time.perf_counter() - t0}
    try:
        if task.get("out"):
            info = run_to_files(sc, Path(task["out"]), record=False)
            final, s = info["meta"], info["summary"]
        else:
            final, s = run_summary(sc)
    except Exception as exc:  # building the plant or a bug: a row, not a crash
        return {**row, "status": "failed", "tracking": "-",
                "message": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(),
                "wall_time_s": time.perf_counter() - t0}
    row.update({
        "status": final["status"], "bounded": s["bounded"],
        "tracking": tracking(final["status"], s["rms_error"], sc.output.tracking_tolerance),
        "rms_error": s["rms_error"], "tracking_tolerance": sc.output.tracking_tolerance,
        "max_abs_error": s["max_abs_error"], "abs_error_end": s["abs_error_at"]["end"],
        "max_abs_u": s["max_abs_u"], "max_abs_u_applied": s["max_abs_u_applied"],
        "saturated_fraction": s["saturated_fraction"], "t_end": s["t_end"],
        **{f"abs_error_{k}": v for k, v in s["abs_error_at"].items() if k != "end"},
        "settling_time": s["settling_time"], "control_energy": s["control_energy"],
        "chattering": s["chattering"],
        "steps": s["steps"], "wall_time_s": time.perf_counter() - t0,
        "kernel": final.get("kernel", ""), "message": final.get("message", ""),
    })
    for i, v in enumerate(s["observer_rms_error"]):
        row[f"observer_rms_error_{i + 1}"] = v
    return row


def lost_row(task: dict[str, Any], message: str) -> dict[str, Any]:
    """The ``failed`` row of a point that no worker could finish (each one running it was
    lost); the engines write it in place of the row :func:`run_point` would have returned."""
    return {"point": task["point"], "sample": task["sample"], **task["values"],
            "status": "failed", "tracking": "-", "message": message}


def tracking(status: str, rms_error: float | None, tolerance: float) -> str:
    """Whether a run tracked its reference: ``"held"`` if it is ``ok`` and its RMS output
    error over [2 s, end] is at most ``tolerance`` (``output.tracking_tolerance``, in the
    output's unit), ``"lost"`` if above it (or not finite), ``"-"`` if the run is not ok or
    ended before the window (no ``rms_error``)."""
    if status != "ok" or rms_error is None:
        return "-"
    return "held" if math.isfinite(rms_error) and rms_error <= tolerance else "lost"
