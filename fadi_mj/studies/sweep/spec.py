"""What a sweep is: its file's ``[sweep]`` table, its grid and random axes, its points and
tasks (:class:`Sweep`), and the built-in sweeps (``sweeps/``)."""

from __future__ import annotations

import itertools
import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ... import data
from ...keys import REQUIRED, key
from ...scenario import (
    DEFAULTS,
    ScenarioError,
    apply_overrides,
    check,
    key_type,
    load_raw,
    read_toml,
    toml_value,
)
from ...scenario.schema import fill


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
        from ...scenario.files import in_folder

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
        from ... import controllers, domains

        mods = [*domains.modules(), *controllers.modules()]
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
                check(raw, self.scenario_file(name), self.trust_code)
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
                        check(probe, self.scenario_file(name), self.trust_code)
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


def _show(v: Any) -> str:
    """A value as a table or figure shows it (strings without quotes)."""
    return v if isinstance(v, str) else toml_value(v)


#: The engines of :func:`run_sweep`: ``local`` (worker processes on this machine) and
#: ``dask`` (tasks on a ``dask.distributed`` cluster, :mod:`fadi_mj.studies.sweep.dask`).
ENGINES = ("local", "dask")
#: Times a point whose worker was lost (killed, e.g. by the out-of-memory killer, or crashed)
#: is run again on another worker before it is a ``failed`` row.
RETRIES = 2
