"""Rerun recordings of runs: every stream in columns, the system in 3D, a default blueprint.

This is the only module of the package that imports ``rerun``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import re
import tempfile
import time
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import rerun.sinks

from ._version import __version__
from .domains.base import View
from .outputs import FILE_MODE
from .results import SimulationResult, decimation, summary_metrics

APPLICATION_ID = "fadi-mj"
TIMELINE = "sim_time"
#: Rate of the 3D animation [frames per simulated second].
POSE_RATE = 60.0
#: The spike-dominated panels (alpha_i, omega; the errors) open on t >= this [s] (or a tenth
#: of the run, if shorter).
SPIKE_SKIP = 0.5


def mujoco_to_rerun_quat(q_wxyz: np.ndarray) -> np.ndarray:
    """Reorder (w, x, y, z) quaternions (MuJoCo's ``xquat``) to (x, y, z, w) (Rerun's)."""
    return np.asarray(q_wxyz)[..., [1, 2, 3, 0]]


@dataclass(frozen=True)
class _Stream:
    """One scalar stream: entity path, series name (with unit), colour, column getter."""

    path: str
    name: str
    get: Callable[[SimulationResult], np.ndarray]
    color: tuple[int, int, int] | None = None


def _labels(meta: Mapping[str, Any]) -> tuple[list[str], list[str]]:
    """``x<i> <label>`` per state (``x<i>`` alone where the label is the symbol) and units."""
    n = meta["n"]
    raw = meta.get("state_labels") or [f"x{j + 1}" for j in range(n)]
    names = [f"x{j + 1}" if raw[j] in ("", f"x{j + 1}") else f"x{j + 1} {raw[j]}"
             for j in range(n)]
    return names, meta.get("state_units") or ["-"] * n


def _per_s(unit: str, power: int = 1) -> str:
    """``unit``/s^power, folded into a trailing /s or /s^k (rad/s -> rad/s^2) and 1/s^power for
    a dimensionless unit."""
    if unit in ("-", ""):
        return "1/s" if power == 1 else f"1/s^{power}"
    m = re.fullmatch(r"(.*)/s(?:\^(\d+))?", unit)
    if m:
        unit, power = m.group(1), power + int(m.group(2) or 1)
    return f"{unit}/s" if power == 1 else f"{unit}/s^{power}"


def _col(field: str, j: int) -> Callable[[SimulationResult], np.ndarray]:
    return lambda r: getattr(r, field)[:, j]


def _extra(name: str, j: int) -> Callable[[SimulationResult], np.ndarray]:
    return lambda r: r.extras[name][:, j]


def domain_view(meta: Mapping[str, Any]) -> View:
    """What the run's system draws beyond the general streams (its domain's
    :class:`~fadi_mj.domains.base.View`; empty for a system without one)."""
    kind = meta.get("system_kind")
    if not kind:
        return View()
    from . import domains

    try:
        view = domains.get(kind).view(meta)
    except ValueError:  # a recording of a system this installation does not know
        return View()
    return view or View()


def streams(meta: Mapping[str, Any], root: str = "") -> list[_Stream]:
    """Every scalar stream of a run with the given meta, under ``root``."""
    pre = f"{root}/" if root else ""
    labels, units = _labels(meta)
    zl = list(meta.get("z_labels", []))
    unit_u = meta.get("input_unit", "-")
    m = int(meta.get("m", 1))
    if m > 1:  # several outputs and inputs: one of each stream per chain (docs/MIMO.md)
        return _streams_multi(meta, pre, root, labels, units, zl)
    out = [_Stream(f"{pre}output/y_ref", f"y_r [{units[0]}]", _col("y_ref", 0), (120, 120, 120)),
           _Stream(f"{pre}output/dy_ref", f"dy_r/dt [{_per_s(units[0])}]", _col("dy_ref", 0),
                   (180, 180, 180))]
    out += _state_streams(meta, pre, labels, units, zl)
    out.append(_Stream(f"{pre}input/u_raw", f"u raw [{unit_u}]", _col("u", 0), (160, 60, 160)))
    out.append(_Stream(f"{pre}input/u_applied", f"u applied [{unit_u}]", _col("u_applied", 0),
                       (30, 150, 60)))
    M = float(meta.get("M", math.nan))
    if math.isfinite(M):
        out.append(_Stream(f"{pre}input/limit_upper", f"+M [{unit_u}]",
                           lambda r: np.full(r.t.shape[0], M), (200, 0, 0)))
        out.append(_Stream(f"{pre}input/limit_lower", f"-M [{unit_u}]",
                           lambda r: np.full(r.t.shape[0], -M), (200, 0, 0)))
    out += _part_streams(meta, pre)
    extra_labels = meta.get("extra_labels", {})
    for st in domain_view(meta).streams:
        if st.extra in extra_labels:
            out.append(_Stream(f"{pre}{st.path}", st.name, _extra(st.extra, st.column)))
    if root:  # runs overlaid (fadi-mj compare): say which run a line is, colours per line
        tag = root.removeprefix("run/")
        out = [dataclasses.replace(st, name=f"{tag}: {st.name}", color=None) for st in out]
    return out


def _part_streams(meta: Mapping[str, Any], pre: str) -> list[_Stream]:
    """The controller part's recorded blocks (:class:`fadi_mj.parts.Block`), each column
    ``<stream>/<label>`` (ADI: ``controller/alpha1``, ``controller/omega``, ``errors/e1``), but
    the blocks the recording draws itself (``stream`` None: ADI's observers)."""
    from .results import controller_blocks

    out = []
    for name, block in controller_blocks(dict(meta)).items():
        folder = block.get("stream", "controller")
        if folder is None:
            continue
        for j, (lab, unit) in enumerate(zip(block["labels"], block["units"], strict=True)):
            out.append(_Stream(f"{pre}{folder}/{lab}", f"{lab} [{unit}]", _col(name, j)))
    return out


def _state_streams(meta: Mapping[str, Any], pre: str, labels: list[str], units: list[str],
                   zl: list[str]) -> list[_Stream]:
    """States, their estimates, errors, disturbances and their estimates, channel by
    channel."""
    blue, light, red = (30, 100, 200), (120, 170, 230), (220, 80, 40)
    out = []
    n = meta["n"]
    for i in range(n):
        lab, unit = labels[i], units[i]
        base = f"{pre}states/x{i + 1}"
        out.append(_Stream(f"{base}/true", f"{lab} [{unit}] true", _col("x", i), blue))
        out.append(_Stream(f"{base}/measured", f"{lab} [{unit}] measured",
                           _col("x_meas", i), light))
        if f"z{i + 1}_0" in zl:
            out.append(_Stream(f"{base}/estimate_z{i + 1}_0", f"z{i + 1}_0 [{unit}] estimate",
                               _col("z", zl.index(f"z{i + 1}_0")), red))
        dbase = f"{pre}disturbances/d{i + 1}"
        out.append(_Stream(f"{dbase}/true", f"d{i + 1} [{_per_s(unit)}] true", _col("d", i),
                           blue))
        for j in range(1, n - i + 1):
            name = f"z{i + 1}_{j}"
            if name not in zl:
                continue
            order = j - 1
            what = f"d{i + 1}" if order == 0 else f"d{i + 1}^({order})"
            sub = "estimate" if order == 0 else f"derivative_{order}/estimate"
            out.append(_Stream(f"{dbase}/{sub}_{name}",
                               f"{name} ~ {what} [{_per_s(unit, order + 1)}]",
                               _col("z", zl.index(name)), red))
    return out


def _streams_multi(meta: Mapping[str, Any], pre: str, root: str, labels: list[str],
                   units: list[str], zl: list[str]) -> list[_Stream]:
    """:func:`streams` of a multi-input run: per chain c its output ``output/y{c}_ref``, its
    input ``input/<label>/raw`` and ``applied`` with its limits, its alpha and omega."""
    m = int(meta["m"])
    starts = list(meta.get("chain_starts", [0]))
    ins = list(meta.get("input_labels") or [f"u{c + 1}" for c in range(m)])
    ius = list(meta.get("input_units") or ["1"] * m)
    Ms = [float(v) for v in np.atleast_1d(np.asarray(meta.get("M", math.nan), float))]
    out = []
    for c in range(m):
        u0 = units[starts[c]]
        out.append(_Stream(f"{pre}output/y{c + 1}_ref", f"y{c + 1}_r [{u0}]", _col("y_ref", c),
                           (120, 120, 120)))
        out.append(_Stream(f"{pre}output/dy{c + 1}_ref", f"dy{c + 1}_r/dt [{_per_s(u0)}]",
                           _col("dy_ref", c), (180, 180, 180)))
    out += _state_streams(meta, pre, labels, units, zl)
    for c in range(m):
        lab, unit = ins[c], ius[c]
        out.append(_Stream(f"{pre}input/{lab}/raw", f"{lab} raw [{unit}]", _col("u", c),
                           (160, 60, 160)))
        out.append(_Stream(f"{pre}input/{lab}/applied", f"{lab} applied [{unit}]",
                           _col("u_applied", c), (30, 150, 60)))
        Mc = Ms[c] if c < len(Ms) else math.nan
        if math.isfinite(Mc):
            out.append(_Stream(f"{pre}input/{lab}/limit_upper", f"+M [{unit}]",
                               lambda r, M=Mc: np.full(r.t.shape[0], M), (200, 0, 0)))
            out.append(_Stream(f"{pre}input/{lab}/limit_lower", f"-M [{unit}]",
                               lambda r, M=Mc: np.full(r.t.shape[0], -M), (200, 0, 0)))
    out += _part_streams(meta, pre)
    extra_labels = meta.get("extra_labels", {})
    for st in domain_view(meta).streams:
        if st.extra in extra_labels:
            out.append(_Stream(f"{pre}{st.path}", st.name, _extra(st.extra, st.column)))
    if root:
        tag = root.removeprefix("run/")
        out = [dataclasses.replace(st, name=f"{tag}: {st.name}", color=None) for st in out]
    return out


class RunLogger:
    """Sends one run's streams under ``root`` chunk by chunk (a runner sink).

    Scalars are decimated to every ``every``-th sample (global index), the bodies are posed at
    :data:`POSE_RATE`, and the payload trace is logged at :meth:`close`.
    """

    def __init__(self, rec: rr.RecordingStream, root: str = "", every: int = 1) -> None:
        self.rec, self.root, self.every = rec, root, max(1, every)
        self.pre = f"{root}/" if root else ""
        self.paths: list[str] = []
        self._trace: list[np.ndarray] = []

    def open(self, meta: dict[str, Any]) -> None:
        self.meta = meta
        self.streams = streams(meta, self.root)
        for st in self.streams:
            self.rec.log(st.path, rr.SeriesLines(names=st.name, colors=st.color), static=True)
        self.paths = [st.path for st in self.streams]
        view = domain_view(meta)
        extras = meta.get("extra_labels", {})
        self.bodies = [b for b in view.bodies if b.extra in extras]
        self.trace = view.trace if view.trace and view.trace[0] in extras else None
        self.has_3d = bool(self.bodies)
        if self.has_3d:
            self.pose_every = max(1, int(round(1.0 / (POSE_RATE * float(meta["dt"])))))
            self._log_geometry()
            self.paths += [f"{self.pre}{b.path}" for b in self.bodies]
            if self.trace:
                self.paths.append(f"{self.pre}{self._trace_path()}")

    def write(self, chunk: SimulationResult, start: int) -> None:
        m = chunk.t.shape[0]
        idx = np.arange((-start) % self.every, m, self.every)
        if idx.size:
            times = [rr.TimeColumn(TIMELINE, duration=chunk.t[idx, 0])]
            for st in self.streams:
                self.rec.send_columns(st.path, indexes=times,
                                      columns=rr.Scalars.columns(scalars=st.get(chunk)[idx]))
        if self.has_3d:
            pidx = np.arange((-start) % self.pose_every, m, self.pose_every)
            if pidx.size:
                self._pose(chunk, pidx)

    def close(self, meta: dict[str, Any]) -> None:
        if self.has_3d and self.trace and self._trace:
            trace = np.concatenate(self._trace)
            self.rec.log(f"{self.pre}{self._trace_path()}",
                         rr.LineStrips3D([trace], radii=[0.002], colors=[[220, 90, 50, 120]]),
                         static=True)

    def _trace_path(self) -> str:
        return domain_view(self.meta).trace_path

    def _log_geometry(self) -> None:
        """Every body's shapes, once (static), in the body's frame."""
        rec = self.rec
        root = self.bodies[0].path.split("/")[0]
        rec.log(f"{self.pre}{root}", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for body in self.bodies:
            for sh in body.shapes:
                path = f"{self.pre}{body.path}/{sh.name}"
                color = [list(sh.color)]
                if sh.kind == "capsule":
                    rec.log(path, rr.Capsules3D(lengths=[sh.length], radii=[sh.radius],
                                                translations=[list(sh.translation)],
                                                colors=color), static=True)
                elif sh.kind == "sphere":
                    r = sh.radius
                    rec.log(path, rr.Ellipsoids3D(centers=[list(sh.translation)],
                                                  half_sizes=[[r, r, r]], colors=color,
                                                  fill_mode="solid"), static=True)
                else:  # disc: a flat ellipsoid
                    rec.log(path, rr.Ellipsoids3D(centers=[list(sh.translation)],
                                                  half_sizes=[list(sh.half_sizes)],
                                                  colors=color, fill_mode="solid"),
                            static=True)

    def _pose(self, chunk: SimulationResult, idx: np.ndarray) -> None:
        times = [rr.TimeColumn(TIMELINE, duration=chunk.t[idx, 0])]
        # bodies are siblings posed by their world orientations (MuJoCo's, w first),
        # reordered to Rerun's x-first convention, and by their positions where they move
        for body in self.bodies:
            cols = list(body.quat_columns)
            quats = chunk.extras[body.extra][idx][:, cols]
            kwargs: dict[str, Any] = {"quaternion": mujoco_to_rerun_quat(quats)}
            if body.position_columns is not None:
                kwargs["translation"] = chunk.extras[body.position_extra or body.extra][
                    idx][:, list(body.position_columns)]
            self.rec.send_columns(f"{self.pre}{body.path}", indexes=times,
                                  columns=rr.Transform3D.columns(**kwargs))
        if self.trace:
            extra, cols = self.trace
            self._trace.append(np.array(chunk.extras[extra][idx][:, list(cols)]))


def log_result(rec: rr.RecordingStream, res: SimulationResult, root: str = "",
               every: int = 1) -> list[str]:
    """Send a whole in-memory run under ``root``; returns the entity paths written."""
    logger = RunLogger(rec, root, every)
    logger.open(res.meta)
    logger.write(res, 0)
    logger.close(res.meta)
    return logger.paths


def blueprint(meta: Mapping[str, Any], roots: list[str] | None = None,
              has_diff: bool = False) -> rrb.Blueprint:
    """The default layout: the 3D view (where the system has one) beside time series grouped as
    the paper's figures."""
    roots = roots or [""]
    n = meta["n"]
    labels, _ = _labels(meta)
    extras = meta.get("extra_labels", {})

    def paths(sub: str) -> list[str]:
        return [f"/{r}/{sub}" if r else f"/{sub}" for r in roots]

    # Legends at the right, clear of the start-up transients at t = 0.
    legend = rrb.PlotLegend(corner=rrb.components.Corner2D.RightTop)

    def view(name: str, subs: list[str], **kw: Any) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(name=name, origin="/", plot_legend=legend,
                                  contents=[p for s in subs for p in paths(s)], **kw)

    # The controller's states and the errors start with a spike (omega about 1300 on example
    # 1) that flattens the rest: these panels open on t >= SPIKE_SKIP, where the y axis fits
    # what follows; widening the time range in the panel's selection shows the spike.
    horizon = float(meta.get("horizon", 0.0))
    skip = min(SPIKE_SKIP, 0.1 * horizon)
    after = {"time_ranges": rrb.VisibleTimeRange(
        TIMELINE, start=rrb.TimeRangeBoundary.absolute(seconds=skip),
        end=rrb.TimeRangeBoundary.infinite())} if skip > 0 else {}

    out = view(f"Output: {labels[0]} and y_r (Figs. 1, 10)", ["states/x1/**", "output/y_ref"])
    states = [view(f"{labels[i]} and its estimate (Figs. 2, 11, 12)",
                   [f"states/x{i + 1}/**"]) for i in range(1, n)]
    # d_i with its estimate z^i_1; the estimates of its derivatives are listed but hidden (their
    # units differ and they dwarf d_i): one click on their eye icon shows them.
    dists = [rrb.TimeSeriesView(
        name=f"d{i + 1} and its estimate (Figs. 3, 4, 13-15)", origin="/",
        contents=paths(f"disturbances/d{i + 1}/**"), plot_legend=legend,
        overrides={p: rrb.EntityBehavior(visible=False) for k in range(1, n - i)
                   for p in paths(f"disturbances/d{i + 1}/derivative_{k}")})
        for i in range(n)]
    inputs = view("Input: raw u, applied u, +-M (Figs. 5, 6, 9, 16)", ["input/**"])
    tail = f" (from t = {skip:g} s)" if skip > 0 else ""
    ctrl = view(f"alpha_i, omega{tail}", ["controller/**"], **after)
    errs = view(f"Tracking errors e_i{tail}", ["errors/**"], **after)
    dv = domain_view(meta)
    panels = [view(title, list(subs)) for title, subs in dv.panels]
    diff = ([rrb.TimeSeriesView(name="MuJoCo - analytic", origin="/diff")] if has_diff else [])
    # Every panel visible at once (no tabs): output, each state and each disturbance with its
    # estimates, the controller's states and the errors in a grid; the input beside the 3D.
    grid = rrb.Grid(out, *states, *dists, ctrl, errs, *panels, *diff, grid_columns=3)
    bodies = [b for b in dv.bodies if b.extra in extras]
    if bodies:
        root = bodies[0].path.split("/")[0]
        eye = rrb.EyeControls3D(position=list(dv.eye), look_target=list(dv.target),
                                eye_up=[0.0, 0.0, 1.0])
        arm = rrb.Spatial3DView(name=f"{root.capitalize()} (3D)", origin="/",
                                contents=[f"{p}/**" for p in paths(root)], eye_controls=eye)
        left = rrb.Vertical(arm, inputs, row_shares=[3, 2])
        return rrb.Blueprint(rrb.Horizontal(left, grid, column_shares=[1, 2]),
                             collapse_panels=True)
    return rrb.Blueprint(rrb.Horizontal(inputs, grid, column_shares=[1, 3]),
                         collapse_panels=True)


def _versions() -> dict[str, str]:
    from importlib.metadata import version  # mujoco's version without importing mujoco here

    return {"fadi_mj": __version__, "rerun_sdk": rr.__version__, "mujoco": version("mujoco"),
            "numpy": np.__version__, "python": platform.python_version()}


#: How long a live viewer gets at the end of a run to take the rest of the stream [s].
LIVE_FLUSH_TIMEOUT = 2.0


class _Tee:
    """Calls every logging method on each of several recording streams (file and live)."""

    def __init__(self, *streams: rr.RecordingStream) -> None:
        self.streams = streams

    def __getattr__(self, name: str) -> Callable[..., None]:
        methods = [getattr(s, name) for s in self.streams]

        def call(*args: Any, **kwargs: Any) -> None:
            for m in methods:
                m(*args, **kwargs)
        return call


def application_id(scenario: str) -> str:
    """The viewer's application of a scenario's recordings (one per scenario):
    ``fadi-mj arm_as_printed`` (Rerun migrates ids holding ``/`` or ``.`` to hashed names)."""
    return f"{APPLICATION_ID} {re.sub(r'[^A-Za-z0-9_ -]', '_', scenario)}"


class Recording:
    """One ``.rrd`` being written under a temporary name (and optionally streamed live).

    Every recording gets a recording id of its own (a UUID), under the scenario's application
    id, and a name (``arm_as_printed mujoco/fadi 2026-12-14 20:33:10``): two runs opened
    together in the viewer stay apart.

    Live streaming never blocks the run or its end: the viewer is probed first (an absent one
    costs a warning and nothing else), it gets its own stream beside the file's, and at the
    end the file is complete and in place before the viewer is given
    :data:`LIVE_FLUSH_TIMEOUT` seconds to take the rest.

    Parameters
    ----------
    path : Path
        Final file; :meth:`finish` renames the temporary file to it.
    meta : mapping
        Meta of the (first) run: sizes and labels for the blueprint.
    roots : list of str
        Entity roots of the runs (``[""]`` for one run).
    has_diff : bool
        Whether ``diff/...`` streams follow (adds a panel).
    spawn, connect : optional
        Also send to a newly spawned viewer, or to a viewer at the gRPC URL ``connect``.
    warn : callable, optional
        Receives a one-line warning when live streaming is dropped (default: ignore).
    name : str, optional
        The recording's name (default: scenario, plant/controller, local time).
    """

    def __init__(self, path: Path, meta: Mapping[str, Any], roots: list[str],
                 has_diff: bool = False, spawn: bool = False, connect: str | None = None,
                 warn: Callable[[str], None] | None = None, name: str | None = None) -> None:
        from . import live

        self.t0 = time.perf_counter()
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, self.tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.",
                                        suffix=".tmp")
        os.fchmod(fd, FILE_MODE)
        os.close(fd)
        self.warn = warn or (lambda text: None)
        self.warnings: list[str] = []
        self.name = str(meta.get("scenario", "run"))
        self.recording_id = str(uuid.uuid4())
        self.title = name or (f"{self.name} {meta.get('plant', '')}/{meta.get('controller', '')}"
                              f" {time.strftime('%Y-%m-%d %H:%M:%S')}")
        bp = blueprint(meta, roots, has_diff)
        self.file = rr.RecordingStream(application_id(self.name),
                                       recording_id=self.recording_id)
        self.file.set_sinks(rr.sinks.FileSink(self.tmp), default_blueprint=bp)
        self.live: rr.RecordingStream | None = None
        self.live_url = ""
        url = connect
        if spawn:
            problem = live.display_problem()
            if not problem:
                url = url or live.DEFAULT_URL
                self.file.spawn(connect=False)
            else:
                self._warn(f"{problem}; recording to {self.path.name} only")
        if url:
            problem = live.viewer_problem(url)
            if problem:
                self._warn(f"{problem}; recording to {self.path.name} only")
            else:
                self.live = rr.RecordingStream(application_id(self.name),
                                               recording_id=self.recording_id)
                self.live.set_sinks(rr.sinks.GrpcSink(url), default_blueprint=bp)
                self.live_url = url
        self.rec: Any = _Tee(self.file, self.live) if self.live is not None else self.file
        self.paths: list[str] = []

    def _warn(self, text: str) -> None:
        self.warnings.append(text)
        self.warn(text)

    def diff(self, name: str, t: np.ndarray, arr: np.ndarray) -> None:
        """Streams ``diff/<name>/x<i>`` of an (N, k) difference sampled at ``t`` [s]."""
        times = [rr.TimeColumn(TIMELINE, duration=t)]
        for i in range(arr.shape[1]):
            path = f"diff/{name}/x{i + 1}"
            self.rec.log(path, rr.SeriesLines(names=f"{name} x{i + 1}"), static=True)
            self.rec.send_columns(path, indexes=times, columns=rr.Scalars.columns(
                scalars=np.ascontiguousarray(arr[:, i])))
            self.paths.append(path)

    def finish(self, scenario_toml: str, summary: Mapping[str, Any]) -> dict[str, Any]:
        """Properties (scenario, versions, summary), then close and rename into place; then
        the live viewer, if any, gets what is left of the stream (within
        :data:`LIVE_FLUSH_TIMEOUT`)."""
        rec = self.rec
        rec.send_property("scenario", rr.AnyValues(name=self.name, toml=scenario_toml))
        rec.send_property("versions", rr.AnyValues(**_versions()))
        rec.send_property("summary", rr.AnyValues(json=json.dumps(summary)))
        rec.send_recording_name(self.title)
        self.file.flush()
        self.file.disconnect()
        os.replace(self.tmp, self.path)
        info = {"entity_paths": self.paths, "bytes": self.path.stat().st_size,
                "recording_id": self.recording_id, "name": self.title}
        self._close_live()
        info["warnings"] = list(self.warnings)
        info["write_time_s"] = time.perf_counter() - self.t0
        return info

    def _close_live(self) -> None:
        if self.live is None:
            return
        try:
            self.live.flush(timeout_sec=LIVE_FLUSH_TIMEOUT)
        except RuntimeError:
            self._warn(f"the viewer at {self.live_url} stopped taking the stream; "
                       f"{self.path.name} is complete")
        self.live.disconnect()
        self.live = None

    def abort(self) -> None:
        """Drop the temporary file (a failed run leaves nothing under the final name)."""
        try:
            self.file.disconnect()
            if self.live is not None:
                self.live.disconnect()
        finally:
            if os.path.exists(self.tmp):
                os.unlink(self.tmp)


class RecordingSink:
    """Writes one run's recording while it goes (a runner sink): memory flat in the horizon.

    ``summary`` is the :class:`~fadi_mj.outputs.SummarySink` of the same run, closed before
    this sink, whose metrics become a property.
    """

    def __init__(self, path: Path, scenario_toml: str, summary: Any, rate: float = 1000.0,
                 spawn: bool = False, connect: str | None = None,
                 warn: Callable[[str], None] | None = None) -> None:
        self.path, self.scenario_toml, self.summary = Path(path), scenario_toml, summary
        self.rate, self.spawn, self.connect, self.warn = rate, spawn, connect, warn
        self.info: dict[str, Any] = {}

    def open(self, meta: dict[str, Any]) -> None:
        t0 = time.perf_counter()
        self.recording = Recording(self.path, meta, [""], spawn=self.spawn,
                                   connect=self.connect, warn=self.warn)
        self.logger = RunLogger(self.recording.rec, "", decimation(float(meta["dt"]), self.rate))
        self.logger.open(meta)
        self.busy_s = time.perf_counter() - t0

    def write(self, chunk: SimulationResult, start: int) -> None:
        t0 = time.perf_counter()
        self.logger.write(chunk, start)
        self.busy_s += time.perf_counter() - t0

    def close(self, meta: dict[str, Any]) -> None:
        t0 = time.perf_counter()
        try:
            self.logger.close(meta)
            self.recording.paths = self.logger.paths
            self.info = self.recording.finish(self.scenario_toml, self.summary.summary)
        except BaseException:
            self.recording.abort()
            raise
        # the time this sink took from the run, not the run's duration
        self.info["write_time_s"] = self.busy_s + time.perf_counter() - t0

    def abort(self) -> None:
        """Drop the temporary recording (the run's files could not be finished)."""
        if getattr(self, "recording", None) is not None:
            self.recording.abort()


def write_recording(runs: Mapping[str, SimulationResult], path: Path, scenario_toml: str,
                    spawn: bool = False, connect: str | None = None,
                    diffs: Mapping[str, np.ndarray] | None = None,
                    rate: float = 1000.0, warn: Callable[[str], None] | None = None,
                    name: str | None = None) -> dict[str, Any]:
    """Write ``path`` (.rrd) holding in-memory runs under their roots (``fadi-mj compare``).

    Parameters
    ----------
    runs : mapping root -> SimulationResult
        ``{"": res}`` for one run; ``{"run/mujoco/fadi": ..., ...}`` for overlaid runs.
    path : Path
        Output file; written to a temporary name and renamed.
    scenario_toml : str
        The fully resolved scenario (a recording property).
    spawn, connect : optional
        Also stream to a spawned viewer, or to a viewer at the gRPC URL ``connect``.
    diffs : mapping name -> (N, k) array, optional
        Differences between runs (``diff/<name>/x<i>``), e.g. MuJoCo minus analytic, sampled
        like the first run.
    rate : float
        Sample rate [Hz] of the scalar streams (0: every step); the arm animates at
        :data:`POSE_RATE` whatever the rate.

    Returns
    -------
    dict
        ``entity_paths``, ``bytes`` and ``write_time_s``.
    """
    first = next(iter(runs.values()))
    every = decimation(float(first.meta.get("dt", 0.0)), rate)
    recording = Recording(path, first.meta, list(runs), has_diff=bool(diffs), spawn=spawn,
                          connect=connect, warn=warn, name=name)
    try:
        for root, res in runs.items():
            recording.paths += log_result(recording.rec, res, root, every)
        for name, arr in (diffs or {}).items():
            recording.diff(name, first.t[: arr.shape[0]: every, 0], arr[::every])
        summary = {root: summary_metrics(r) for root, r in runs.items()}
        if len(runs) == 1:
            summary = next(iter(summary.values()))
        return recording.finish(scenario_toml, summary)
    except BaseException:
        recording.abort()
        raise


def write_sweep_recording(path: Path, rows: Sequence[Mapping[str, Any]], keys: Sequence[str],
                          metrics: Sequence[str], spec: Mapping[str, Any]) -> dict[str, Any]:
    """A recording of a sweep on the ``point`` timeline (the row number): each metric under
    ``metrics/<name>``, each numeric swept key under ``params/<key>``, and each point's status
    and values as a text log under ``status``. Properties: the sweep and the versions."""
    t0 = time.perf_counter()
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.fchmod(fd, FILE_MODE)
    os.close(fd)
    rec = rr.RecordingStream(application_id(f"sweep {spec.get('name', '')}"),
                             recording_id=str(uuid.uuid4()))
    views = [rrb.TimeSeriesView(name=m, origin=f"metrics/{m}") for m in metrics]
    num_keys = [k for k in keys if all(
        isinstance(r.get(k), (int, float)) and not isinstance(r.get(k), bool) for r in rows)]
    views += [rrb.TimeSeriesView(name=k, origin=f"params/{k}") for k in num_keys]
    bp = rrb.Blueprint(rrb.Horizontal(rrb.Grid(*views), rrb.TextLogView(origin="status"),
                                      column_shares=[3, 1]), collapse_panels=True)
    try:
        rec.set_sinks(rr.sinks.FileSink(tmp), default_blueprint=bp)
        idx = np.array([int(r["point"]) for r in rows], dtype=np.int64)
        times = [rr.TimeColumn("point", sequence=idx)]
        paths = []
        for name, prefix in [*((m, "metrics") for m in metrics), *((k, "params")
                                                                    for k in num_keys)]:
            vals = np.array([np.nan if r.get(name) is None or (prefix == "metrics" and
                                                                r["status"] != "ok")
                             else float(r[name]) for r in rows])
            p = f"{prefix}/{name}"
            rec.log(p, rr.SeriesPoints(names=name, marker_sizes=3.0), static=True)
            rec.send_columns(p, indexes=times, columns=rr.Scalars.columns(scalars=vals))
            paths.append(p)
        for r in rows:
            rec.set_time("point", sequence=int(r["point"]))
            text = f"{r['status']}: " + ", ".join(f"{k}={r.get(k)}" for k in keys)
            if r.get("message"):
                text += f" ({r['message']})"
            level = "INFO" if r["status"] == "ok" else "WARN"
            rec.log("status", rr.TextLog(text, level=level))
        paths.append("status")
        rec.send_property("sweep", rr.AnyValues(json=json.dumps(spec)))
        rec.send_property("versions", rr.AnyValues(**_versions()))
        rec.send_recording_name(f"sweep {spec.get('name', '')}")
        rec.flush()
        rec.disconnect()
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return {"entity_paths": paths, "bytes": path.stat().st_size,
            "write_time_s": time.perf_counter() - t0}
