"""Rerun recordings of runs: every stream in columns, the system in 3D, a default blueprint.

This is the only module of the package that imports ``rerun``.
"""

from __future__ import annotations

import contextlib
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
    """One scalar stream: entity path, series name (with unit), colour, column getter, and
    whether it is the controller's (``control``: logged at its samples only, where the
    controller runs at its own rate: docs/SAMPLED.md)."""

    path: str
    name: str
    get: Callable[[SimulationResult], np.ndarray]
    color: tuple[int, int, int] | None = None
    control: bool = False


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


def _limits(meta: Mapping[str, Any], m: int) -> list[float]:
    """The input limits M_c [unit of input c] (NaN: none)."""
    Ms = [float(v) for v in np.atleast_1d(np.asarray(meta.get("M", math.nan), float))]
    return [Ms[c] if c < len(Ms) else math.nan for c in range(m)]


def input_names(meta: Mapping[str, Any]) -> tuple[list[str], list[str]]:
    """Each input's label and unit (``V`` and ``V`` for the arm; ``u1``... where a system names
    none)."""
    m = int(meta.get("m", 1))
    labels = list(meta.get("input_labels") or ([meta.get("input_label", "u")] if m == 1 else
                                               [f"u{c + 1}" for c in range(m)]))
    units = list(meta.get("input_units") or [meta.get("input_unit", "-")] * m)
    return labels, units


def streams(meta: Mapping[str, Any], root: str = "") -> list[_Stream]:
    """Every scalar stream of a run with the given meta, under ``root``: one layout for every
    system, the single-input case m = 1 of it (the table of ``docs/recording.md``)."""
    pre = f"{root}/" if root else ""
    labels, units = _labels(meta)
    zl = list(meta.get("z_labels", []))
    m = int(meta.get("m", 1))
    starts = list(meta.get("chain_starts", [0]))
    out = []
    for c in range(m):
        u0 = units[starts[c]] if c < len(starts) else units[0]
        y = f"y{c + 1}"
        out.append(_Stream(f"{pre}output/{y}/reference", f"{y}_r [{u0}]", _col("y_ref", c),
                           (120, 120, 120)))
        out.append(_Stream(f"{pre}output/{y}/reference_rate", f"d{y}_r/dt [{_per_s(u0)}]",
                           _col("dy_ref", c), (180, 180, 180)))
    out += _state_streams(meta, pre, labels, units, zl)
    ins, ius = input_names(meta)
    for c, M in enumerate(_limits(meta, m)):
        lab, unit = ins[c], ius[c]
        out.append(_Stream(f"{pre}input/{lab}/raw", f"{lab} raw [{unit}]", _col("u", c),
                           (160, 60, 160), control=True))
        out.append(_Stream(f"{pre}input/{lab}/applied", f"{lab} applied [{unit}]",
                           _col("u_applied", c), (30, 150, 60)))
        if math.isfinite(M):
            out.append(_Stream(f"{pre}input/{lab}/limit_upper", f"+M [{unit}]",
                               lambda r, M=M: np.full(r.t.shape[0], M), (200, 0, 0)))
            out.append(_Stream(f"{pre}input/{lab}/limit_lower", f"-M [{unit}]",
                               lambda r, M=M: np.full(r.t.shape[0], -M), (200, 0, 0)))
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
            out.append(_Stream(f"{pre}{folder}/{lab}", f"{lab} [{unit}]", _col(name, j),
                               control=True))
    return out


def _state_streams(meta: Mapping[str, Any], pre: str, labels: list[str], units: list[str],
                   zl: list[str]) -> list[_Stream]:
    """States, their estimates, disturbances and their estimates, channel by channel:
    ``states/x<i>/{true, measured, estimate}``, ``disturbances/d<i>/{true, estimate}`` and
    ``disturbances/d<i>/derivative_<k>/estimate``."""
    blue, light, red = (30, 100, 200), (120, 170, 230), (220, 80, 40)
    out = []
    n = meta["n"]
    for i in range(n):
        lab, unit = labels[i], units[i]
        base = f"{pre}states/x{i + 1}"
        out.append(_Stream(f"{base}/true", f"{lab} [{unit}] true", _col("x", i), blue))
        out.append(_Stream(f"{base}/measured", f"{lab} [{unit}] measured",
                           _col("x_meas", i), light, control=True))
        if f"z{i + 1}_0" in zl:
            out.append(_Stream(f"{base}/estimate", f"z{i + 1}_0 [{unit}] estimate",
                               _col("z", zl.index(f"z{i + 1}_0")), red, control=True))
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
            out.append(_Stream(f"{dbase}/{sub}", f"{name} ~ {what} [{_per_s(unit, order + 1)}]",
                               _col("z", zl.index(name)), red, control=True))
    return out


class RunLogger:
    """Sends one run's streams under ``root`` chunk by chunk (a runner sink).

    Scalars are decimated to every ``every``-th sample (global index). With a ``scene``
    (:class:`fadi_mj.plants.scene.Scene`, the plant's compiled MuJoCo model) its geoms are
    logged once and its bodies posed at :data:`POSE_RATE` from MuJoCo's ``xpos``/``xquat`` of
    the run's configurations; the trace of the domain's ``trace_body`` is logged at
    :meth:`close`. A ``video`` (:class:`Video`) gets the same configurations at its frame
    rate.
    """

    def __init__(self, rec: rr.RecordingStream, root: str = "", every: int = 1,
                 scene: Any = None, video: Video | None = None) -> None:
        self.rec, self.root, self.every = rec, root, max(1, every)
        self.pre = f"{root}/" if root else ""
        self.scene, self.video = scene, video
        self.paths: list[str] = []
        self._trace: list[np.ndarray] = []

    def open(self, meta: dict[str, Any]) -> None:
        self.meta = meta
        self.streams = streams(meta, self.root)
        for st in self.streams:
            self.rec.log(st.path, rr.SeriesLines(names=st.name, colors=st.color), static=True)
        self.paths = [st.path for st in self.streams]
        self.view = domain_view(meta)
        self.has_3d = self.scene is not None and self.view.configure is not None
        if self.has_3d:
            self.pose_every = max(1, int(round(1.0 / (POSE_RATE * float(meta["dt"])))))
            self.paths += log_scene(self.rec, self.scene, f"{self.pre}scene")
            names = self.scene.bodies
            self.trace = names.index(self.view.trace_body) if self.view.trace_body in names \
                else None
            if self.trace is not None:
                self.paths.append(f"{self.pre}{TRACE_PATH}")
        if self.video is not None:
            self.video.open(meta)

    def write(self, chunk: SimulationResult, start: int) -> None:
        m = chunk.t.shape[0]
        rows = {False: np.arange((-start) % self.every, m, self.every)}
        # the controller's streams at its samples (every control_every-th step), no denser
        # than the scalars' rate: identical to the others' where it runs at every step
        ce = int(self.meta.get("control_every", 1))
        stride = ce * max(1, -(-self.every // ce))
        rows[True] = rows[False] if ce == 1 else np.arange((-start) % stride, m, stride)
        for control, idx in rows.items():
            if not idx.size:
                continue
            times = [rr.TimeColumn(TIMELINE, duration=chunk.t[idx, 0])]
            for st in self.streams:
                if st.control == control:
                    self.rec.send_columns(
                        st.path, indexes=times,
                        columns=rr.Scalars.columns(scalars=st.get(chunk)[idx]))
        if self.has_3d:
            pidx = np.arange((-start) % self.pose_every, m, self.pose_every)
            if pidx.size:
                self._pose(chunk, pidx)
        if self.video is not None:
            self.video.write(self.view, chunk, start)

    def close(self, meta: dict[str, Any]) -> None:
        if self.has_3d and self.trace is not None and self._trace:
            trace = np.concatenate(self._trace)
            self.rec.log(f"{self.pre}{TRACE_PATH}",
                         rr.LineStrips3D([trace], radii=[0.002], colors=[[220, 90, 50, 120]]),
                         static=True)
        if self.video is not None:
            self.paths += self.video.close(self.rec)

    def _pose(self, chunk: SimulationResult, idx: np.ndarray) -> None:
        """Every moving body's world pose at rows ``idx``: MuJoCo's ``xpos`` and ``xquat`` of
        the configurations the domain reads from the run (:attr:`View.configure`)."""
        times = [rr.TimeColumn(TIMELINE, duration=chunk.t[idx, 0])]
        xpos, xquat = self.scene.poses(self.view.configure(self.scene, chunk, idx))
        for b in range(1, len(self.scene.bodies)):
            self.rec.send_columns(
                f"{self.pre}scene/bodies/{_part(self.scene.bodies[b])}", indexes=times,
                columns=rr.Transform3D.columns(translation=xpos[:, b],
                                               quaternion=mujoco_to_rerun_quat(xquat[:, b])))
        if self.trace is not None:
            self._trace.append(np.array(xpos[:, self.trace]))


#: Where the trail of the domain's ``trace_body`` (the payload) is drawn, under the run's root.
TRACE_PATH = "scene/payload_trace"


def _part(name: str) -> str:
    """A MuJoCo name as one entity-path part (``/`` and spaces escaped)."""
    return rr.escape_entity_path_part(name)


def log_scene(rec: rr.RecordingStream, scene: Any, base: str) -> list[str]:
    """Log a scene's static part under ``base``: z up, a world frame, a floor (the model's own
    plane, else one under everything the model reaches), and every visual geom at
    ``base/bodies/<body>/<geom>`` in its body's frame, with MuJoCo's sizes and colours.
    Returns the entity paths written."""
    rec.log(base, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    ext = max(scene.extent, 1e-3)
    paths = [f"{base}/world_frame"]
    axes = 0.3 * ext * np.eye(3)
    rec.log(paths[0], rr.Arrows3D(origins=np.zeros((3, 3)), vectors=axes,
                                  colors=[[220, 40, 40], [40, 180, 40], [40, 80, 220]],
                                  labels=["x", "y", "z"], radii=0.004 * ext), static=True)
    if not any(g.kind == "plane" for g in scene.geoms):
        c = scene.center
        paths.append(f"{base}/floor")
        rec.log(paths[-1], rr.Boxes3D(centers=[[c[0], c[1], scene.floor_height() - 1e-3]],
                                      half_sizes=[[2 * ext, 2 * ext, 1e-3]],
                                      colors=[[200, 200, 205, 255]], fill_mode="solid"),
                static=True)
    for g in scene.geoms:
        path = f"{base}/bodies/{_part(g.body)}/{_part(g.name)}"
        rec.log(path, rr.Transform3D(translation=g.pos, quaternion=mujoco_to_rerun_quat(g.quat)),
                static=True)
        rec.log(path, _shape(g, ext), static=True)
        paths.append(path)
    return paths


def _shape(g: Any, ext: float) -> Any:
    """The Rerun archetype of one MuJoCo geom, centred in the geom's frame."""
    color = [list(g.rgba)]
    size = g.size
    if g.kind in ("sphere", "ellipsoid"):
        half = [size[0]] * 3 if g.kind == "sphere" else list(size)
        return rr.Ellipsoids3D(half_sizes=[half], colors=color, fill_mode="solid")
    if g.kind == "capsule":  # Rerun's runs from the origin along +z: centre it
        return rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]],
                             translations=[[0.0, 0.0, -size[1]]], colors=color)
    if g.kind == "cylinder":
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=color,
                              fill_mode="solid")
    if g.kind == "box":
        return rr.Boxes3D(half_sizes=[list(size)], colors=color, fill_mode="solid")
    if g.kind == "plane":  # size 0: infinite, drawn over twice the model's extent
        hx, hy = (size[0] or 2 * ext), (size[1] or 2 * ext)
        return rr.Boxes3D(centers=[[0.0, 0.0, -1e-3]], half_sizes=[[hx, hy, 1e-3]],
                          colors=color, fill_mode="solid")
    return rr.Mesh3D(vertex_positions=g.vertices, triangle_indices=g.faces,
                     albedo_factor=color[0])


class Video:
    """The run filmed offscreen (``output.video``): frames rendered as the run goes, encoded
    to MP4 (one file per camera) and logged into the recording as Rerun video.

    Parameters
    ----------
    scene : Scene
        What is filmed (:class:`fadi_mj.plants.scene.Scene`).
    cameras : list of str
        The cameras (checked by :func:`fadi_mj.plants.scene.check_cameras`).
    fps : float
        Frame rate asked for [Hz]; frames are every k-th step, k = round(1/(fps dt)), so the
        file's rate is 1/(k dt).
    size : (int, int)
        Frame width and height [px].
    folder : Path
        Where ``video.mp4`` (``video_<camera>.mp4`` for the cameras beyond the first) goes.
    """

    def __init__(self, scene: Any, cameras: Sequence[str], fps: float,
                 size: Sequence[int], folder: Path) -> None:
        self.scene, self.cameras, self.fps = scene, list(cameras), float(fps)
        self.size, self.folder = (int(size[0]), int(size[1])), Path(folder)
        self.files = {c: self.folder / ("video.mp4" if k == 0 else f"video_{_file(c)}.mp4")
                      for k, c in enumerate(self.cameras)}
        self._tmp: dict[str, str] = {}
        self.times: list[np.ndarray] = []
        self.render_s = 0.0
        from .plants.scene import VideoWriter  # lazy: imports mujoco

        # the renderer now, before any step: a size it cannot make is bad input (ValueError)
        self.writer = VideoWriter(self.scene, self.cameras, *self.size)
        self.encoders: dict[str, Any] = {}

    def open(self, meta: Mapping[str, Any]) -> None:
        from .plants.scene import Mp4  # lazy: imports PyAV

        dt = float(meta["dt"])
        self.every = max(1, int(round(1.0 / (self.fps * dt))))
        self.rate = 1.0 / (self.every * dt)
        for c, path in self.files.items():
            fd, tmp = tempfile.mkstemp(dir=self.folder, prefix=f".{path.name}.", suffix=".mp4")
            os.close(fd)
            self._tmp[c] = tmp
            self.encoders[c] = Mp4(tmp, self.rate)

    def write(self, view: View, chunk: SimulationResult, start: int) -> None:
        idx = np.arange((-start) % self.every, chunk.t.shape[0], self.every)
        if not idx.size:
            return
        t0 = time.perf_counter()
        frames = self.writer.frames(view.configure(self.scene, chunk, idx))
        for c, imgs in frames.items():
            for img in imgs:
                self.encoders[c].add(img)
        self.times.append(chunk.t[idx, 0])
        self.render_s += time.perf_counter() - t0

    def close(self, rec: rr.RecordingStream) -> list[str]:
        """Finish the files, put them in place and log each as a video asset with one frame
        reference per frame, on the run's time; returns the entity paths."""
        t0 = time.perf_counter()
        self.writer.close()
        times = np.concatenate(self.times) if self.times else np.zeros(0)
        paths = []
        for c, enc in self.encoders.items():
            enc.close()
            os.chmod(self._tmp[c], FILE_MODE)
            os.replace(self._tmp[c], self.files[c])
            path = f"video/{_part(c)}"
            asset = rr.AssetVideo(path=self.files[c])
            rec.log(path, asset, static=True)
            stamps = asset.read_frame_timestamps_nanos()
            k = min(len(stamps), len(times))
            rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=times[:k])],
                             columns=rr.VideoFrameReference.columns_nanos(stamps[:k]))
            paths.append(path)
        self._tmp.clear()
        self.render_s += time.perf_counter() - t0
        return paths

    def abort(self) -> None:
        """Drop the unfinished files (a failed run leaves no half video)."""
        for c, tmp in self._tmp.items():
            try:
                if c in self.encoders:
                    self.encoders[c].close()
            except Exception:  # noqa: BLE001 - the file goes anyway
                pass
            if os.path.exists(tmp):
                os.unlink(tmp)
        self._tmp.clear()
        self.writer.close()


def _file(name: str) -> str:
    """A camera name as part of a file name."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name)


def log_result(rec: rr.RecordingStream, res: SimulationResult, root: str = "",
               every: int = 1, scene: Any = None) -> list[str]:
    """Send a whole in-memory run under ``root`` (posed in ``scene`` where given); returns the
    entity paths written."""
    logger = RunLogger(rec, root, every, scene)
    logger.open(res.meta)
    logger.write(res, 0)
    logger.close(res.meta)
    return logger.paths


def blueprint(meta: Mapping[str, Any], roots: list[str] | None = None,
              has_diff: bool = False, has_scene: bool = False,
              videos: Sequence[str] = ()) -> rrb.Blueprint:
    """The default layout: the 3D scene (where the system has one) and the video (where the
    run was filmed) beside time series grouped as the paper's figures."""
    roots = roots or [""]
    n = meta["n"]
    m = int(meta.get("m", 1))
    labels, _ = _labels(meta)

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

    starts = list(meta.get("chain_starts", [0]))[:m]
    outs = [view(f"Output: {labels[s0]} and y{c + 1}_r (Figs. 1, 10)",
                 [f"states/x{s0 + 1}/**", f"output/y{c + 1}/**"])
            for c, s0 in enumerate(starts)]
    states = [view(f"{labels[i]} and its estimate (Figs. 2, 11, 12)",
                   [f"states/x{i + 1}/**"]) for i in range(n) if i not in starts]
    # d_i with its estimate z^i_1; the estimates of its derivatives are listed but hidden (their
    # units differ and they dwarf d_i): one click on their eye icon shows them.
    dists = [rrb.TimeSeriesView(
        name=f"d{i + 1} and its estimate (Figs. 3, 4, 13-15)", origin="/",
        contents=paths(f"disturbances/d{i + 1}/**"), plot_legend=legend,
        overrides={p: rrb.EntityBehavior(visible=False) for k in range(1, n - i)
                   for p in paths(f"disturbances/d{i + 1}/derivative_{k}")})
        for i in range(n)]
    inputs = view("Input: raw, applied, +-M (Figs. 5, 6, 9, 16)", ["input/**"])
    tail = f" (from t = {skip:g} s)" if skip > 0 else ""
    from .results import controller_blocks

    folders: dict[str, list[str]] = {}
    for name, block in controller_blocks(dict(meta)).items():
        if block.get("stream", "controller") is not None:
            what = block.get("what", "")
            folders.setdefault(block.get("stream", "controller"), []).append(
                f"{what} {name}" if what else name)
    # the controller part's own streams, whatever part runs (FADI: alpha, omega; errors e_i)
    ctrl = [view(f"{'Controller' if f == 'controller' else f.capitalize()}: "
                 f"{', '.join(names)}{tail}", [f"{f}/**"], **after)
            for f, names in folders.items()]
    dv = domain_view(meta)
    panels = [view(title, list(subs)) for title, subs in dv.panels]
    diff = ([rrb.TimeSeriesView(name="MuJoCo - analytic", origin="/diff")] if has_diff else [])
    # Every panel visible at once (no tabs): output, each state and each disturbance with its
    # estimates, the controller's states and the errors in a grid; the input beside the 3D.
    grid = rrb.Grid(*outs, *states, *dists, *ctrl, *panels, *diff, grid_columns=3)
    left = []
    if has_scene:
        eye = rrb.EyeControls3D(position=list(dv.eye), look_target=list(dv.target),
                                eye_up=[0.0, 0.0, 1.0])
        left.append(rrb.Spatial3DView(name="Scene (3D, MuJoCo's model)", origin="/",
                                      contents=[f"{p}/**" for p in paths("scene")],
                                      eye_controls=eye))
    left += [rrb.Spatial2DView(name=f"Video: {c}", origin=f"/video/{_part(c)}")
             for c in videos]
    if left:
        col = rrb.Vertical(*left, inputs, row_shares=[3] * len(left) + [2])
        return rrb.Blueprint(rrb.Horizontal(col, grid, column_shares=[1, 2]),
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
    has_scene : bool
        Whether ``scene/...`` follows (adds the 3D view).
    videos : sequence of str
        The cameras whose ``video/<camera>`` follows (adds a view each).
    """

    def __init__(self, path: Path, meta: Mapping[str, Any], roots: list[str],
                 has_diff: bool = False, spawn: bool = False, connect: str | None = None,
                 warn: Callable[[str], None] | None = None, name: str | None = None,
                 has_scene: bool = False, videos: Sequence[str] = ()) -> None:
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
        bp = blueprint(meta, roots, has_diff, has_scene, videos)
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
    this sink, whose metrics become a property. ``scene`` (the plant's compiled model, a
    :class:`fadi_mj.plants.scene.Scene`) adds the 3D view; ``video`` (a :class:`Video`) films
    it.
    """

    def __init__(self, path: Path, scenario_toml: str, summary: Any, rate: float = 1000.0,
                 spawn: bool = False, connect: str | None = None,
                 warn: Callable[[str], None] | None = None, scene: Any = None,
                 video: Video | None = None) -> None:
        self.path, self.scenario_toml, self.summary = Path(path), scenario_toml, summary
        self.rate, self.spawn, self.connect, self.warn = rate, spawn, connect, warn
        self.scene, self.video = scene, video
        self.info: dict[str, Any] = {}

    def open(self, meta: dict[str, Any]) -> None:
        t0 = time.perf_counter()
        try:
            self.recording = Recording(self.path, meta, [""], spawn=self.spawn,
                                       connect=self.connect, warn=self.warn,
                                       has_scene=self.scene is not None,
                                       videos=self.video.cameras if self.video else ())
            self.logger = RunLogger(self.recording.rec, "",
                                    decimation(float(meta["dt"]), self.rate), self.scene,
                                    self.video)
            self.logger.open(meta)
        except BaseException:  # the loop aborts only the sinks that opened: leave nothing
            self.abort()
            raise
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
            self.abort()
            raise
        # the time this sink took from the run, not the run's duration
        self.info["write_time_s"] = self.busy_s + time.perf_counter() - t0
        if self.video is not None:
            self.info["video"] = {"files": [str(f) for f in self.video.files.values()],
                                  "frames": int(sum(len(t) for t in self.video.times)),
                                  "fps": self.video.rate, "render_time_s": self.video.render_s}

    def abort(self) -> None:
        """Drop the temporary recording and video (the run's files could not be finished)."""
        if self.video is not None:
            self.video.abort()
        if getattr(self, "recording", None) is not None:
            self.recording.abort()


def write_recording(runs: Mapping[str, SimulationResult], path: Path, scenario_toml: str,
                    spawn: bool = False, connect: str | None = None,
                    diffs: Mapping[str, np.ndarray] | None = None,
                    rate: float = 1000.0, warn: Callable[[str], None] | None = None,
                    name: str | None = None, scene: Any = None) -> dict[str, Any]:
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
        Sample rate [Hz] of the scalar streams (0: every step); the scene is posed at
        :data:`POSE_RATE` whatever the rate.
    scene : Scene, optional
        The system's compiled MuJoCo model (:class:`fadi_mj.plants.scene.Scene`): each run is
        posed in it under ``<root>/scene``.

    Returns
    -------
    dict
        ``entity_paths``, ``bytes`` and ``write_time_s``.
    """
    first = next(iter(runs.values()))
    every = decimation(float(first.meta.get("dt", 0.0)), rate)
    recording = Recording(path, first.meta, list(runs), has_diff=bool(diffs), spawn=spawn,
                          connect=connect, warn=warn, name=name, has_scene=scene is not None)
    try:
        for root, res in runs.items():
            recording.paths += log_result(recording.rec, res, root, every, scene)
        for name, arr in (diffs or {}).items():
            recording.diff(name, first.t[: arr.shape[0]: every, 0], arr[::every])
        summary = {root: summary_metrics(r) for root, r in runs.items()}
        if len(runs) == 1:
            summary = next(iter(summary.values()))
        return recording.finish(scenario_toml, summary)
    except BaseException:
        recording.abort()
        raise


@contextlib.contextmanager
def _file_recording(path: Path, app: str, bp: rrb.Blueprint, name: str) -> Any:
    """A recording stream writing ``path`` under a temporary name: renamed into place with
    the versions and ``name`` once the body ends, removed if it raises."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.fchmod(fd, FILE_MODE)
    os.close(fd)
    rec = rr.RecordingStream(application_id(app), recording_id=str(uuid.uuid4()))
    try:
        rec.set_sinks(rr.sinks.FileSink(tmp), default_blueprint=bp)
        yield rec
        rec.send_property("versions", rr.AnyValues(**_versions()))
        rec.send_recording_name(name)
        rec.flush()
        rec.disconnect()
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_benchmark_recording(path: Path, runs: Mapping[str, SimulationResult],
                              rate: float = 1000.0) -> Path:
    """One recording of a benchmark's runs side by side (``fadi-mj benchmark``): under
    ``benchmark/<family>/<plant>/<controller>``, each output's error ``error/y<k>`` and each
    input's ``input/<c>/applied``; a panel per family and plant for each, every controller a
    line. Returns ``path``."""
    path = Path(path)
    groups = sorted({"/".join(k.split("/")[:2]) for k in runs})
    views = []
    for g in groups:
        views.append(rrb.TimeSeriesView(name=f"{g}: y - y_r", origin=f"benchmark/{g}",
                                        contents=[f"benchmark/{g}/*/error/**"]))
        views.append(rrb.TimeSeriesView(name=f"{g}: applied input", origin=f"benchmark/{g}",
                                        contents=[f"benchmark/{g}/*/input/**"]))
    bp = rrb.Blueprint(rrb.Grid(*views, grid_columns=2), collapse_panels=True)
    with _file_recording(path, "benchmark", bp, "benchmark") as rec:
        for key, r in runs.items():
            every = decimation(float(r.meta.get("dt", 0.0)), rate)
            times = [rr.TimeColumn(TIMELINE, duration=r.t[::every, 0])]
            ctrl = key.split("/")[2]
            units = r.units()
            for k, c in enumerate(r.output_columns):
                p = f"benchmark/{key}/error/y{k + 1}"
                rec.log(p, rr.SeriesLines(names=f"{ctrl} [{units['x'][c]}]"), static=True)
                rec.send_columns(p, indexes=times, columns=rr.Scalars.columns(
                    scalars=(r.x[:, c] - r.y_ref[:, k])[::every]))
            for c, lab in enumerate(r.input_labels):
                p = f"benchmark/{key}/input/{lab}/applied"
                rec.log(p, rr.SeriesLines(names=f"{ctrl} {lab} [{units['u'][c]}]"),
                        static=True)
                rec.send_columns(p, indexes=times, columns=rr.Scalars.columns(
                    scalars=r.u_applied[::every, c]))
    return path


def write_sweep_recording(path: Path, rows: Sequence[Mapping[str, Any]], keys: Sequence[str],
                          metrics: Sequence[str], spec: Mapping[str, Any]) -> dict[str, Any]:
    """A recording of a sweep on the ``point`` timeline (the row number): each metric under
    ``metrics/<name>``, each numeric swept key under ``params/<key>``, and each point's status
    and values as a text log under ``status``. Properties: the sweep and the versions."""
    t0 = time.perf_counter()
    path = Path(path)
    views = [rrb.TimeSeriesView(name=m, origin=f"metrics/{m}") for m in metrics]
    num_keys = [k for k in keys if all(
        isinstance(r.get(k), (int, float)) and not isinstance(r.get(k), bool) for r in rows)]
    views += [rrb.TimeSeriesView(name=k, origin=f"params/{k}") for k in num_keys]
    bp = rrb.Blueprint(rrb.Horizontal(rrb.Grid(*views), rrb.TextLogView(origin="status"),
                                      column_shares=[3, 1]), collapse_panels=True)
    title = f"sweep {spec.get('name', '')}"
    with _file_recording(path, title, bp, title) as rec:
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
    return {"entity_paths": paths, "bytes": path.stat().st_size,
            "write_time_s": time.perf_counter() - t0}


# ---------------------------------------------------------------- reading back -------------
@dataclass(frozen=True)
class RecordedStream:
    """One scalar stream of a recording: its entity ``path`` (no leading ``/``), series
    ``name`` (with its unit, as the viewer shows it), times ``t`` [s] on :data:`TIMELINE` and
    ``values`` (float64; Rerun keeps what was logged)."""

    path: str
    name: str
    t: np.ndarray
    values: np.ndarray


def _glob(pattern: str) -> re.Pattern[str]:
    """An entity-path pattern: ``*`` is one path part, ``**`` any number of them."""
    out = []
    for part in pattern.strip("/").split("/"):
        out.append(".*" if part == "**" else re.escape(part).replace(r"\*", "[^/]*"))
    return re.compile("/".join(out).replace(".*/", "(?:.*/)?") + "$")


class LoadedRecording(Mapping[str, RecordedStream]):
    """A recording read back (:func:`load_recording`): a mapping entity path ->
    :class:`RecordedStream` of its scalar streams, plus the recording's ``properties``
    (``scenario``, ``versions``, ``summary``), ``entities`` (every entity path, scalar or
    not) and ``application_id``/``recording_id``."""

    def __init__(self, streams: dict[str, RecordedStream], properties: dict[str, Any],
                 entities: list[str], application_id: str, recording_id: str) -> None:
        self._streams, self.properties, self.entities = streams, properties, entities
        self.application_id, self.recording_id = application_id, recording_id

    def __getitem__(self, path: str) -> RecordedStream:
        return self._streams[path.strip("/")]

    def __iter__(self) -> Any:
        return iter(self._streams)

    def __len__(self) -> int:
        return len(self._streams)

    def select(self, pattern: str) -> dict[str, RecordedStream]:
        """The streams whose path matches ``pattern`` (``input/*/applied``: each input's
        applied value, whatever the system; ``states/**``: every state stream), in path
        order."""
        rx = _glob(pattern)
        return {p: s for p, s in sorted(self._streams.items()) if rx.match(p)}

    def to_pandas(self, pattern: str = "**") -> Any:
        """The matching streams as one DataFrame indexed by time [s], a column per path
        (needs pandas: ``pip install "fadi-mj[dataframes]"``)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError('to_pandas needs pandas: pip install "fadi-mj[dataframes]"') \
                from None
        cols = {p: pd.Series(s.values, index=pd.Index(s.t, name="t [s]"))
                for p, s in self.select(pattern).items()}
        return pd.DataFrame(cols)


def load_recording(path: str | os.PathLike[str]) -> LoadedRecording:
    """Read a recording back from its ``.rrd`` (``rerun.chunk.RrdReader``, no viewer and no
    ``rerun-sdk[catalog]`` needed).

    Parameters
    ----------
    path : path-like
        A ``recording.rrd`` written by ``fadi-mj run`` or ``compare``.

    Returns
    -------
    LoadedRecording
        Every scalar stream as arrays, in time order, by entity path (the layout of
        ``docs/recording.md``), and the recording's properties.

    Examples
    --------
    >>> rec = fadi_mj.load_recording("runs/x/recording.rrd")          # doctest: +SKIP
    >>> [s.values.max() for s in rec.select("input/*/applied").values()]  # doctest: +SKIP
    """
    import pyarrow as pa
    import rerun.chunk as rrc

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no recording {str(p)!r}")
    reader = rrc.RrdReader(str(p))
    stores = reader.recordings()
    if not stores:
        raise ValueError(f"{p}: holds no recording")
    times: dict[str, list[np.ndarray]] = {}
    values: dict[str, list[np.ndarray]] = {}
    names: dict[str, str] = {}
    props: dict[str, Any] = {}
    entities: set[str] = set()
    for ch in reader.stream(store=stores[0]):
        ep = ch.entity_path.strip("/")
        rb = ch.to_record_batch()
        cols = rb.schema.names
        if ep.startswith("__properties"):
            key = ep.removeprefix("__properties").strip("/")
            if key:
                props[key] = {c: rb.column(c).to_pylist()[0] for c in cols
                              if not c.startswith("rerun.")}
                if set(props[key]) == {"json"}:
                    props[key] = json.loads(_scalar(props[key]["json"]))
                else:
                    props[key] = {k: _scalar(v) for k, v in props[key].items()}
            continue
        entities.add(ep)
        if "SeriesLines:names" in cols:
            names[ep] = _scalar(rb.column("SeriesLines:names").to_pylist()[0])
        if "Scalars:scalars" in cols and TIMELINE in cols:
            t = rb.column(TIMELINE).cast(pa.int64()).to_numpy(zero_copy_only=False) * 1e-9
            v = pa.compute.list_flatten(rb.column("Scalars:scalars")).to_numpy(
                zero_copy_only=False)
            times.setdefault(ep, []).append(t)
            values.setdefault(ep, []).append(np.asarray(v, dtype=float))
    streams = {}
    for ep in times:
        t, v = np.concatenate(times[ep]), np.concatenate(values[ep])
        order = np.argsort(t, kind="stable")
        streams[ep] = RecordedStream(ep, names.get(ep, ep), t[order], v[order])
    return LoadedRecording(streams, props, sorted(entities), stores[0].application_id,
                           stores[0].recording_id)


def _scalar(v: Any) -> Any:
    """A property's or a name's value: the one element of a list Rerun stores."""
    while isinstance(v, list) and len(v) == 1:
        v = v[0]
    return v
