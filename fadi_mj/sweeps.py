"""Parameter sweeps and Monte Carlo studies: many runs of one scenario, in parallel processes.

A sweep is a list of *points*, each a set of scenario overrides (``--set`` syntax, including
``key[i]`` for one entry of a list). Grid axes (``--grid KEY=v1,v2`` or ``KEY=lo:hi:n``) are
crossed; random axes (``--range KEY=lo:hi``) are drawn ``samples`` times from one seeded
generator and the same draws are crossed with every grid point (common random numbers, so grid
points are compared on the same draws). The special key ``scenario`` sweeps over scenarios.

Each point runs in a worker process (``--engine local``: a pool of spawned processes of
this module's own, which reruns a point whose worker died) or on a Dask cluster (``--engine
dask``, :mod:`fadi_mj.sweep_dask`, one machine or many) and keeps only the summary metrics;
a point that is invalid, diverges or raises is a row with that status and its message, never
a crash of the sweep. The table goes to CSV (and Parquet where pyarrow is installed). Every
point is independent and described by (scenario, overrides), so ``run_point`` can also be
mapped over ``Sweep.tasks()`` by another task engine; :func:`write_table` then writes the
rows (README, "Sweeps").
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
import multiprocessing
import os
import re
import signal
import time
import tomllib
import traceback
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import data
from .keys import REQUIRED, key
from .scenario import (
    DEFAULTS,
    ScenarioError,
    apply_overrides,
    check,
    key_type,
    load_raw,
    read_toml,
    toml_value,
)
from .scenario.schema import fill


def sweep_dir() -> Path:
    """The folder of the shipped sweep files (the built-in sweep names)."""
    return data.folder("sweeps")


@dataclass(frozen=True, kw_only=True)
class SweepSection:
    """The ``[sweep]`` table of a sweep file (checked like a scenario's sections)."""

    scenario: Any = key("str|list[str]", REQUIRED, "-",
                        "The scenario (name or file), or a list of them (a grid axis over "
                        "scenarios, the first the base).")
    description: str = key("str", "", "-", "One line shown by `fadi-mj list`.")
    metric: Any = key("str|list[str]", "rms_error", "-",
                      "Metric(s) of the summary table and figure.")
    samples: int = key("int", 0, "-", "Random draws over the range axes.")
    seed: int = key("int", 0, "-", "Seed of the draws.")
    grid: dict[str, Any] = key("table[any]", {}, "-",
                               "Grid axes: KEY = [values] or KEY = \"lo:hi:n\" (or "
                               "\"lo:hi:n:log\").")
    range: dict[str, Any] = key("table[any]", {}, "-",
                                "Random axes: KEY = \"lo:hi\" (or \"lo:hi:log\").")
    set: dict[str, Any] = key("table[any]", {}, "-", "Fixed overrides of every point.")
#: Columns of every row before the parameters.
HEAD_COLUMNS = ("point", "sample")
#: Metric columns, in order (from ``summary.json``; ``abs_error_end`` is ``abs_error_at.end``).
METRIC_COLUMNS = ("status", "bounded", "tracking", "rms_error", "tracking_tolerance",
                  "max_abs_error", "abs_error_end", "max_abs_u", "max_abs_u_applied",
                  "saturated_fraction", "t_end", "steps", "wall_time_s", "kernel", "message")
#: Values of the ``tracking`` column: ``rms_error`` at most ``output.tracking_tolerance``,
#: above it, or not judged (a row that is not ok, or a run that ends before the RMS window).
TRACKING = ("held", "lost", "-")
#: Metrics a sweep may plot (numbers).
PLOTTABLE = ("rms_error", "max_abs_error", "abs_error_end", "max_abs_u", "max_abs_u_applied",
             "saturated_fraction", "t_end", "wall_time_s")
SCENARIO_KEY = "scenario"
#: Largest number of points a sweep may have.
MAX_POINTS = 1_000_000


class SweepError(ScenarioError):
    """A sweep that cannot be run; the message names the option and what is wrong (a
    :class:`~fadi_mj.scenario.ScenarioError`, so bad input is one exception type)."""


# ------------------------------------------------------------------ axes ---------------------
@dataclass(frozen=True)
class Axis:
    """One swept key: a grid axis (``values``) or a random axis (``low``, ``high``).

    ``log`` draws (or spaces) log-uniformly; ``integer`` draws integers in [low, high].
    """

    key: str
    values: tuple[Any, ...] = ()
    low: float = math.nan
    high: float = math.nan
    log: bool = False
    integer: bool = False

    @property
    def random(self) -> bool:
        return not self.values


def _split_top(text: str) -> list[str]:
    """Split at commas outside brackets and quotes (so ``[1, 2],[3, 4]`` is two values)."""
    out, depth, quote, cur = [], 0, "", []
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur).strip())
    return out


def _value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _number(text: str, what: str) -> float:
    v = _value(text)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise SweepError(f"{what}: {text!r} is not a finite number")
    return float(v)


def parse_grid(spec: str, flag: str = "--grid") -> Axis:
    """``KEY=v1,v2,...`` (TOML values, bare words as strings), ``KEY=lo:hi:n`` (n evenly
    spaced values, ends included) or ``KEY=lo:hi:n:log`` (geometric spacing)."""
    key, sep, text = spec.partition("=")
    key, text = key.strip(), text.strip()
    if not sep or not key or not text:
        raise SweepError(f"{flag} {spec!r}: expected KEY=v1,v2,... or KEY=lo:hi:n")
    parts = text.split(":")
    if len(parts) in (3, 4) and "," not in text and "[" not in text and '"' not in text:
        lo, hi = _number(parts[0], f"{flag} {key}"), _number(parts[1], f"{flag} {key}")
        n = _value(parts[2])
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise SweepError(f"{flag} {key}: the count in lo:hi:n must be an integer >= 1, "
                             f"got {parts[2]!r}")
        if n > MAX_POINTS:  # refused before numpy allocates it
            raise SweepError(f"{flag} {key}: {n:,} values exceed the limit of {MAX_POINTS:,} "
                             f"points")
        log = len(parts) == 4
        if log and parts[3] != "log":
            raise SweepError(f"{flag} {key}: expected lo:hi:n or lo:hi:n:log, got {text!r}")
        if log and (lo <= 0 or hi <= 0):
            raise SweepError(f"{flag} {key}: log spacing needs lo, hi > 0")
        vals = np.geomspace(lo, hi, n) if log else np.linspace(lo, hi, n)
        # 12 significant digits: 0.3, not linspace's 0.30000000000000004
        return Axis(key, tuple(float(f"{v:.12g}") for v in vals))
    values = tuple(_value(v) for v in _split_top(text))
    if any(v == "" for v in values):
        raise SweepError(f"{flag} {key}: empty value in {text!r}")
    return Axis(key, values)


def parse_range(spec: str, flag: str = "--range") -> Axis:
    """``KEY=lo:hi`` (uniform) or ``KEY=lo:hi:log`` (log-uniform). Keys of integer type
    (``noise.seed``) draw integers in [lo, hi]."""
    key, sep, text = spec.partition("=")
    key, text = key.strip(), text.strip()
    parts = text.split(":")
    if not sep or not key or len(parts) not in (2, 3) or (len(parts) == 3 and parts[2] != "log"):
        raise SweepError(f"{flag} {spec!r}: expected KEY=lo:hi or KEY=lo:hi:log")
    lo, hi = _number(parts[0], f"{flag} {key}"), _number(parts[1], f"{flag} {key}")
    if not lo < hi:
        raise SweepError(f"{flag} {key}: expected lo < hi, got {lo:g}:{hi:g}")
    log = len(parts) == 3
    if log and lo <= 0:
        raise SweepError(f"{flag} {key}: log-uniform draws need lo > 0")
    integer = key_type(key) == "int"
    if integer and log:
        raise SweepError(f"{flag} {key}: an integer key draws uniformly (no :log)")
    if integer and not (lo.is_integer() and hi.is_integer()):
        raise SweepError(f"{flag} {key}: an integer key needs integer ends, got {text!r}")
    return Axis(key, (), lo, hi, log, integer)


def draw(axes: Sequence[Axis], samples: int, seed: int) -> list[dict[str, Any]]:
    """``samples`` draws over the random ``axes`` from ``numpy.random.default_rng(seed)``;
    the same (axes, samples, seed) give the same draws on every machine."""
    rng = np.random.default_rng(seed)
    cols: dict[str, list[Any]] = {}
    for ax in axes:
        if ax.integer:
            cols[ax.key] = [int(v) for v in rng.integers(int(ax.low), int(ax.high) + 1,
                                                          samples)]
        elif ax.log:
            cols[ax.key] = [float(v) for v in np.exp(rng.uniform(math.log(ax.low),
                                                                 math.log(ax.high), samples))]
        else:
            cols[ax.key] = [float(v) for v in rng.uniform(ax.low, ax.high, samples)]
    return [{k: cols[k][i] for k in cols} for i in range(samples)]


# ------------------------------------------------------------------ the sweep ----------------
@dataclass
class Sweep:
    """What to run: a base scenario, fixed overrides, grid and random axes."""

    scenario: str
    grid: list[Axis] = field(default_factory=list)
    ranges: list[Axis] = field(default_factory=list)
    samples: int = 0
    seed: int = 0
    sets: list[str] = field(default_factory=list)
    metrics: list[str] = field(default_factory=lambda: ["rms_error"])
    name: str = ""
    description: str = ""
    trust_code: bool = False
    #: The folder the scenario paths are relative to: a sweep file's own ("" for the
    #: command line's: the current directory).
    folder: str = ""
    #: What :meth:`check` last passed (its signature), so a sweep is validated once.
    _checked: str = field(default="", repr=False, compare=False)

    def _signature(self) -> str:
        return repr((self.scenario, self.grid, self.ranges, self.samples, self.seed,
                     self.sets, self.metrics, self.trust_code, self.folder))

    def scenario_file(self, name: Any) -> str:
        """Scenario ``name`` (a built-in name or a path, as the sweep writes it) as it is
        opened: a relative path made absolute against :attr:`folder` (or the current
        directory), so that a worker in another folder opens the same file."""
        from .scenario.files import in_folder

        return in_folder(str(name), Path(self.folder) if self.folder else Path.cwd())

    def keys(self) -> list[str]:
        """The swept keys, grid axes first."""
        return [a.key for a in self.grid] + [a.key for a in self.ranges]

    def points(self) -> list[dict[str, Any]]:
        """Every point: the grid's product (first axis slowest) crossed with the draws.

        Each point is ``{"point": i, "sample": s or None, "values": {key: value}}``.
        """
        grid = list(itertools.product(*[a.values for a in self.grid])) or [()]
        draws = draw(self.ranges, self.samples, self.seed) if self.ranges else [{}]
        out = []
        for g in grid:
            for s, d in enumerate(draws):
                vals = dict(zip([a.key for a in self.grid], g, strict=True))
                vals.update(d)
                out.append({"point": len(out), "sample": s if self.ranges else None,
                            "values": vals})
        return out

    def tasks(self) -> list[dict[str, Any]]:
        """One self-contained dict per point, the argument of :func:`run_point` (what a task
        engine would ship to its workers)."""
        from . import domains

        mods = domains.modules()
        files = {str(v): self.scenario_file(v) for v in self.grid_values(SCENARIO_KEY)}
        base, sets = self.scenario_file(self.scenario), list(self.sets)
        return [{"scenario": base, "scenario_files": files, "sets": sets,
                 "trust_code": self.trust_code, "domain_modules": mods, **p}
                for p in self.points()]

    def check(self) -> None:
        """Raise :class:`SweepError` for a sweep that cannot run (before any process starts).

        Checking probes every value of every axis on the base scenario (seconds for a
        1e6-point axis): a sweep unchanged since it last passed is not checked again.
        """
        signature = self._signature()
        if signature == self._checked:
            return
        keys = self.keys()
        dup = {k for k in keys if keys.count(k) > 1}
        if dup:
            raise SweepError(f"key {sorted(dup)[0]!r} is swept twice")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise SweepError(f"--seed: expected an integer >= 0, got {self.seed!r}")
        if self.ranges and self.samples < 1:
            raise SweepError("--range needs --samples N (N >= 1 random draws)")
        if self.samples and not self.ranges:
            raise SweepError("--samples needs at least one --range KEY=lo:hi to draw from")
        bad = [m for m in self.metrics if m not in PLOTTABLE]
        if bad or not self.metrics:
            raise SweepError(f"--metric {','.join(bad) or 'empty'}: choose from "
                             f"{', '.join(PLOTTABLE)}")
        if not keys:
            raise SweepError("nothing to sweep: give --grid KEY=... or --range KEY=lo:hi "
                             "with --samples N")
        n_points = math.prod(len(a.values) for a in self.grid) * max(self.samples, 1)
        if n_points > MAX_POINTS:
            raise SweepError(f"{n_points:,} points exceed the limit of {MAX_POINTS:,}")
        # Every key must be a key and every value of its type: check each value on the base
        # scenario now (types only; a point may still be invalid as a whole, and is a row).
        scen = [str(v) for v in self.grid_values(SCENARIO_KEY)] or [self.scenario]
        for name in scen:
            try:
                raw = apply_overrides(load_raw(self.scenario_file(name)), self.sets,
                                      defaults=DEFAULTS)
                check(raw)
            except ScenarioError as exc:
                raise SweepError(f"{name}: {exc}") from None
            for a in [*self.grid, *self.ranges]:
                if a.key == SCENARIO_KEY:
                    continue
                ends = (int(a.low), int(a.high)) if a.integer else (a.low, a.high)
                for v in a.values or ends:
                    try:
                        probe = apply_overrides(raw, {a.key: v}, flag="--grid/--range",
                                                defaults=DEFAULTS)
                    except ScenarioError as exc:
                        raise SweepError(str(exc)) from None
                    try:
                        check(probe)
                    except ScenarioError as exc:
                        raise SweepError(f"{a.key} = {_show(v)}: {exc}") from None
        if any(a.key == SCENARIO_KEY for a in self.ranges):
            raise SweepError("scenario can be a --grid axis only")
        self._checked = signature

    def grid_values(self, key: str) -> tuple[Any, ...]:
        for a in self.grid:
            if a.key == key:
                return a.values
        return ()


def load_sweep(name_or_path: str) -> Sweep | None:
    """The sweep of a sweep file (a TOML file with a ``[sweep]`` table, or the name of one in
    ``sweeps/``); None if ``name_or_path`` is not a sweep file (then it names a scenario)."""
    p = Path(name_or_path)
    if p.suffix != ".toml":
        cand = sweep_dir() / f"{name_or_path}.toml"
        if not cand.exists():
            return None
        p = cand
    if not p.exists():
        return None
    try:
        raw = read_toml(p)
    except ScenarioError as exc:
        raise SweepError(str(exc)) from None
    if "sweep" not in raw:
        return None
    others = [k for k in raw if k != "sweep"]
    if others:
        raise SweepError(f"{p.name}: {others[0]}: unknown table (a sweep file holds [sweep] "
                         f"only; scenario values go in [sweep.set])")
    if not isinstance(raw["sweep"], dict):
        raise SweepError(f"{p.name}: sweep: expected a table")
    try:
        sw = fill(SweepSection, raw["sweep"], "sweep.")
    except ScenarioError as exc:
        raise SweepError(f"{p.name}: {exc}") from None
    grid: list[Axis] = []
    scen = sw.scenario
    base = scen
    if isinstance(scen, tuple):
        base = scen[0]
        grid.append(Axis(SCENARIO_KEY, scen))
    for k, v in sw.grid.items():
        if isinstance(v, list):
            if not v:
                raise SweepError(f"{p.name}: sweep.grid.{k}: empty list")
            grid.append(Axis(k, tuple(v)))
        elif isinstance(v, str):
            grid.append(parse_grid(f"{k}={v}", f"{p.name}: sweep.grid"))
        else:
            raise SweepError(f"{p.name}: sweep.grid.{k}: expected a list or 'lo:hi:n'")
    ranges = []
    for k, v in sw.range.items():
        if not isinstance(v, str):
            raise SweepError(f"{p.name}: sweep.range.{k}: expected 'lo:hi' or 'lo:hi:log'")
        ranges.append(parse_range(f"{k}={v}", f"{p.name}: sweep.range"))
    sets = [f"{k}={toml_value(v)}" for k, v in sw.set.items()]
    metrics = sw.metric.split(",") if isinstance(sw.metric, str) else list(sw.metric)
    return Sweep(base, grid, ranges, sw.samples, sw.seed, sets,
                 [m.strip() for m in metrics], p.stem, sw.description,
                 folder=str(p.resolve().parent))


# ------------------------------------------------------------------ one point ----------------
def run_point(task: dict[str, Any]) -> dict[str, Any]:
    """Run one point (in a worker process) and return its row; never raises.

    ``task`` holds ``scenario``, ``sets`` (the sweep's fixed overrides), ``point``,
    ``sample`` and ``values``; with ``out`` (a folder) the run's ``trajectory.npz`` and
    ``summary.json`` are written there as ``fadi-mj run --no-record`` writes them. Status:
    ``ok``, ``diverged``, ``failed`` (the run raised) or ``invalid`` (the point's scenario
    does not validate).
    """
    import importlib

    from .runner import run_summary, run_to_files
    from .scenario import build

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


# ------------------------------------------------------------------ running ------------------
#: The engines of :func:`run_sweep`: ``local`` (worker processes on this machine) and
#: ``dask`` (tasks on a ``dask.distributed`` cluster, :mod:`fadi_mj.sweep_dask`).
ENGINES = ("local", "dask")
#: Times a point whose worker was lost (killed, e.g. by the out-of-memory killer, or crashed)
#: is run again on another worker before it is a ``failed`` row.
RETRIES = 2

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
        return units(self.sweep) if self.sweep is not None else {}

    def to_pandas(self) -> Any:
        """The rows as a ``pandas.DataFrame`` indexed by ``point``, one column per entry of
        ``columns`` (swept keys, ``status``, ``bounded``, ``tracking``, the metrics), units in
        ``df.attrs["units"]`` (column -> unit, e.g. ``"rms_error": "rad"``; columns without a
        unit are left out), the status and tracking counts in ``df.attrs["status"]`` and
        ``df.attrs["tracking"]``. Needs pandas (``pip install "fadi-mj[dataframes]"``)."""
        from .results import _optional

        pd = _optional("pandas", "to_pandas()", '"fadi-mj[dataframes]"')
        cols = [c for c in self.columns if c != "point"]
        df = pd.DataFrame([{c: r.get(c) for c in cols} for r in self.rows], columns=cols,
                          index=pd.Index([r["point"] for r in self.rows], name="point"))
        df.attrs["units"] = {c: u for c, u in self.units().items() if u and c in cols}
        df.attrs["status"] = self.counts()
        df.attrs["tracking"] = self.tracking_counts()
        return df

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


def default_jobs() -> int:
    """The cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def run_sweep(sweep: Sweep, jobs: int | None = None, progress: Progress | None = None, *,
              engine: str = "local", scheduler: str | None = None,
              keep_trajectories: str | Path | None = None, retries: int = RETRIES,
              workers_timeout: float | None = None) -> SweepResult:
    """Run every point of ``sweep`` and return its rows.

    Parameters
    ----------
    sweep
        What to run (checked first: :class:`SweepError` before any process starts).
    jobs
        Worker processes of the ``local`` engine, or of the cluster the ``dask`` engine
        starts when it has no scheduler (default: every core this process may use).
    progress
        ``progress(done, total, row)``, called as each point finishes.
    engine
        ``"local"`` (spawned worker processes on this machine) or ``"dask"`` (one task per
        point on a ``dask.distributed`` cluster; needs ``pip install "fadi-mj[dask]"``).
    scheduler
        ``dask``: the address of a running scheduler (``tcp://host:8786``); default the
        environment variable ``DASK_SCHEDULER_ADDRESS``, and without it a ``LocalCluster``
        of ``jobs`` processes started for the sweep and closed after it.
    keep_trajectories
        A folder (the sweep's): each point's ``trajectory.npz`` and ``summary.json`` are
        written to ``keep_trajectories/points/<point>/`` by the worker that ran it (on a
        cluster the folder must be on a filesystem every worker shares).
    retries
        Times a point is run again when the worker running it is lost; then it is a
        ``failed`` row whose message names the lost worker.
    workers_timeout
        ``dask`` with a scheduler: seconds it has to get a worker before the sweep gives up
        with a :class:`SweepError` (default
        :data:`fadi_mj.sweep_dask.WORKERS_TIMEOUT_S`).

    Returns
    -------
    SweepResult
        The rows finished, ordered by point. Ctrl-C (KeyboardInterrupt) stops the sweep and
        returns the rows finished so far (``interrupted`` True); the points in flight are
        dropped. A Dask scheduler lost mid-sweep ends it the same way, with ``stopped``
        saying so.
    """
    if engine not in ENGINES:
        raise SweepError(f"--engine {engine!r}: choose from {', '.join(ENGINES)}")
    if scheduler is not None and engine != "dask":
        raise SweepError("--scheduler needs --engine dask")
    if jobs is not None and jobs < 1:
        raise SweepError(f"--jobs must be >= 1, got {jobs}")
    if retries < 0:
        raise SweepError(f"retries must be >= 0, got {retries}")
    if workers_timeout is not None and not workers_timeout > 0:
        raise SweepError(f"--workers-timeout must be > 0 s, got {workers_timeout}")
    t0 = time.perf_counter()
    run = EngineRun([], 0)  # filled by the engine as rows finish: an interrupt loses none
    try:
        sweep.check()
        tasks = sweep.tasks()
        if keep_trajectories is not None:
            # absolute: a worker of a cluster starts in a folder of its own
            base = Path(keep_trajectories).resolve() / "points"
            for t in tasks:
                t["out"] = str(base / str(t["point"]))
        if engine == "dask":
            from .sweep_dask import run_dask

            run_dask(tasks, jobs, scheduler, progress, retries, into=run,
                     workers_timeout=workers_timeout)
        else:
            run_local(tasks, jobs or default_jobs(), progress, retries, into=run)
    except KeyboardInterrupt:  # wherever it lands (an engine stopping too): the rows it holds
        run.interrupted = True
    wall = time.perf_counter() - t0
    rows = sorted(run.rows, key=lambda r: r["point"])
    return SweepResult(rows, columns(rows, sweep.keys()), run.jobs, wall, run.interrupted,
                       engine, run.lost, sweep, run.stopped)


# ------------------------------------------------------------------ the local engine ---------
def _serve(conn: Any) -> None:
    """A local worker: run the tasks that come down ``conn``, send each row back; stop at
    None or when the parent is gone.

    Workers ignore SIGINT: Ctrl-C reaches the whole process group, and the parent alone
    decides (it keeps the finished rows and terminates the workers).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        try:
            row = run_point(task)
        except Exception as exc:  # pragma: no cover - run_point returns rows
            row = lost_row(task, f"{type(exc).__name__}: {exc}")
        try:
            conn.send(row)
        except (BrokenPipeError, OSError):
            return


def exit_cause(exitcode: int | None) -> str:
    """How a process ended, in words: ``killed by SIGKILL``, ``exited with code 1``."""
    if exitcode is None:
        return "stopped answering"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        return f"killed by {name}" + (" (as the out-of-memory killer does)"
                                      if -exitcode == signal.SIGKILL else "")
    return f"exited with code {exitcode}"


class _Worker:
    """One spawned worker process of the local engine and the task it runs."""

    def __init__(self, ctx: Any) -> None:
        from .simulation import deferred_signals

        parent, child = ctx.Pipe()
        self.proc = ctx.Process(target=_serve, args=(child,), daemon=True,
                                name="fadi-mj-sweep-worker")
        # an interrupt in the middle of start() would cut the data a spawned child reads
        # at its start, and it would print a traceback of its own: held until it is sent
        with deferred_signals():
            self.proc.start()
        child.close()
        self.conn = parent
        self.task: dict[str, Any] | None = None
        self.broken = False  # its end of the pipe closed

    def give(self, task: dict[str, Any]) -> bool:
        """Send ``task``; False if the worker is gone."""
        self.task = task
        try:
            self.conn.send(task)
        except (BrokenPipeError, OSError):
            return False
        return True

    def take(self) -> dict[str, Any] | None:
        """The row of the task, if it has come; None if not yet or if the worker died."""
        try:
            if self.conn.poll():
                return self.conn.recv()
        except (EOFError, OSError):
            self.broken = True
        return None

    def dead(self) -> bool:
        """True (and the process reaped) if the worker is gone."""
        if self.broken:  # it is exiting
            self.proc.join(10)
        if self.proc.is_alive():
            return False
        self.proc.join()
        return True


def _stop(workers: Sequence[_Worker], now: bool) -> None:
    """Stop the workers: at once (SIGTERM), or after the task each one is given (None)."""
    for w in workers:
        if not w.proc.is_alive():
            continue
        if now:
            w.proc.terminate()
        else:
            try:
                w.conn.send(None)
            except (BrokenPipeError, OSError):
                w.proc.terminate()
    for w in workers:
        w.proc.join(10)
        if w.proc.is_alive():  # pragma: no cover - a worker stuck in C code
            w.proc.kill()
            w.proc.join()
        w.conn.close()


def run_local(tasks: Sequence[dict[str, Any]], jobs: int, progress: Progress | None = None,
              retries: int = RETRIES, into: EngineRun | None = None) -> EngineRun:
    """Run ``tasks`` on ``jobs`` spawned worker processes, one point at a time each.

    A worker that dies (SIGKILL from the out-of-memory killer, a crash in C) costs only the
    point it was running: a fresh worker takes its place and the point is run again, up to
    ``retries`` times, then it is a ``failed`` row naming the lost worker. Ctrl-C
    (KeyboardInterrupt) terminates the workers and keeps the finished rows, also when it
    lands while the workers stop (they are then terminated); ``into`` holds the rows as
    they finish (:class:`EngineRun`).
    """
    from multiprocessing.connection import wait

    ctx = multiprocessing.get_context("spawn")  # no fork of a process holding threads
    todo = deque(tasks)
    total = len(todo)
    run = into if into is not None else EngineRun([], 0)
    rows, lost = run.rows, run.lost
    tries: Counter[int] = Counter()
    workers: list[_Worker] = []
    interrupted = False

    def finish(row: dict[str, Any]) -> None:
        rows.append(row)
        if progress is not None:
            progress(len(rows), total, row)

    def feed(i: int) -> None:
        """Give worker ``i`` the next task (replacing it if it is gone)."""
        while todo:
            if workers[i].give(todo[0]):
                todo.popleft()
                return
            workers[i].task = None
            _stop([workers[i]], now=True)
            workers[i] = _Worker(ctx)  # lost before it took the task: the task waits

    def on_lost(i: int) -> None:
        w = workers[i]
        task, w.task = w.task, None
        assert task is not None
        tries[task["point"]] += 1
        cause = exit_cause(w.proc.exitcode)
        rerun = tries[task["point"]] <= retries
        lost.append({"worker": f"pid {w.proc.pid}", "point": task["point"], "cause": cause,
                     "rerun": rerun})
        _stop([w], now=True)
        if rerun:
            todo.appendleft(task)
        if todo:
            workers[i] = _Worker(ctx)
        if not rerun:
            n = tries[task["point"]]
            finish(lost_row(task, f"the worker running this point was lost {n} time"
                                  f"{'s' if n > 1 else ''} (last: worker process "
                                  f"{w.proc.pid}, {cause}); not run again"))

    try:
        workers.extend(_Worker(ctx) for _ in range(min(jobs, total)))
        run.jobs = len(workers)
        for i in range(len(workers)):
            feed(i)
        while True:
            busy = [i for i, w in enumerate(workers) if w.task is not None]
            if not busy:
                break
            ready = set(wait([workers[i].conn for i in busy]
                             + [workers[i].proc.sentinel for i in busy]))
            for i in busy:
                w = workers[i]
                if w.conn not in ready and w.proc.sentinel not in ready:
                    continue
                row = w.take()
                if row is not None:
                    w.task = None
                    feed(i)  # the worker goes on while the row is reported
                    finish(row)
                elif w.dead():
                    on_lost(i)
                    feed(i)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        try:
            _stop(workers, now=interrupted or any(w.task is not None for w in workers))
        except KeyboardInterrupt:  # while they stop: stop them at once, keep the rows
            interrupted = True
            _stop(workers, now=True)
    run.interrupted = run.interrupted or interrupted
    return run


def columns(rows: Sequence[dict[str, Any]], keys: Sequence[str]) -> list[str]:
    """Head, parameter, metric and observer columns present in ``rows``."""
    obs = sorted({k for r in rows for k in r if k.startswith("observer_rms_error_")},
                 key=lambda k: int(k.rsplit("_", 1)[1]))
    return [*HEAD_COLUMNS, *keys, *METRIC_COLUMNS, *obs]


# ------------------------------------------------------------------ output -------------------
def _show(v: Any) -> str:
    """A value as a table or figure shows it (strings without quotes)."""
    return v if isinstance(v, str) else toml_value(v)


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
    from .outputs import atomic_write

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
    from .scenario import keys as all_keys
    from .scenario import load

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
    from .results import _optional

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
    from .outputs import atomic_write

    atomic_write(path, lambda fh: fig.savefig(fh, format="png", dpi=110))
    plt.close(fig)
    return path


def _log_spaced(values: Sequence[Any]) -> bool:
    v = [float(x) for x in values]
    return min(v) > 0 and max(v) / min(v) > 50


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
    from .outputs import atomic_write

    text = json.dumps(info, indent=2) + "\n"
    atomic_write(out / "sweep.json", lambda fh: fh.write(text), mode="w")
    files.append(out / "sweep.json")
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
        from .recording import write_sweep_recording

        write_sweep_recording(out / "sweep.rrd", res.rows, sweep.keys(), PLOTTABLE, spec)
        files.append(out / "sweep.rrd")
    else:
        (out / "sweep.rrd").unlink(missing_ok=True)  # an older sweep's, not this one's
    if keep and (out / "points").is_dir():
        files.append(out / "points")
    return files
