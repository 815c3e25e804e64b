"""One result type for every plant and controller, with the summary metrics."""

from __future__ import annotations

import contextlib
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .keys import DEFAULT_DIVERGENCE_BOUND

#: The closed loop's own arrays (:data:`fadi_mj.loops.BLOCKS`), whatever the controller;
#: each is (n_steps, k). The controller part's blocks follow (``controller_blocks`` of the
#: meta), and ``d_hat``, derived from an observer block ``z``.
LOOP_ARRAYS = ("t", "x", "x_meas", "y_ref", "dy_ref", "u", "u_applied", "d")
#: The arrays of an ADI run (FADI, ABB), in ``trajectory.npz``'s order before the part's
#: blocks were declared by the part (files written then hold these).
ARRAY_FIELDS = ("t", "x", "x_meas", "y_ref", "dy_ref", "u", "u_applied", "d", "z", "d_hat",
                "alpha", "omega", "e")


def controller_blocks(meta: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The controller part's recorded blocks of a run: name -> ``labels``, ``units``,
    ``what`` (and ``stream``), as the part declared them (:class:`fadi_mj.parts.Block`). A
    run's meta from before the parts declared them is an ADI run's."""
    if "controller_blocks" in meta:
        return dict(meta["controller_blocks"])
    from .controllers.adi import adi_blocks

    n, m = int(meta["n"]), int(meta.get("m", 1))
    blocks = adi_blocks(n, m, list(meta.get("state_units") or ["1"] * n),
                        list(meta.get("chain_starts", [0])), list(meta.get("z_labels", [])))
    return {b.name: b.as_meta() for b in blocks}


def array_names(meta: dict[str, Any]) -> tuple[str, ...]:
    """The arrays of a run with this meta, in ``trajectory.npz``'s order: the loop's, the
    controller part's blocks, ``d_hat``."""
    return (*LOOP_ARRAYS, *controller_blocks(meta), "d_hat")

def control_arrays(meta: dict[str, Any]) -> tuple[str, ...]:
    """The controller's arrays of a run with this meta: what it read (``x_meas``), its
    ``u``, its part's blocks and ``d_hat``. Where it runs at its own rate
    (``controller.rate``) they are its samples, held between them; ``trajectory.npz`` keeps
    them at that rate (:class:`fadi_mj.outputs.NpzSink`)."""
    return ("x_meas", "u", *controller_blocks(meta), "d_hat")


#: Sample times at which ``abs_error_at`` is reported [s]; "end" is added.
ERROR_SAMPLE_TIMES = (1.0, 2.0, 5.0)


@dataclass(repr=False)
class SimulationResult:
    """Time response of one closed-loop run (python-control's ``TimeResponseData`` in spirit).

    Every array is shaped (n_steps, k); row j holds sample time ``t[j]``. States, reference,
    observers and controller states are the values at the start of the step, u the input held
    over it.

    Attributes
    ----------
    t : (N, 1) time [s]
    x : (N, n) true states
    x_meas : (N, n) measured states (true + measurement noise)
    y_ref, dy_ref : (N, 1) reference y_r and dy_r/dt
    u : (N, 1) raw control u (the controller's state)
    u_applied : (N, 1) input the plant received (sat(u) for FADI, u for ABB)
    d : (N, n) true lumped disturbances d_i
    controller : dict of (N, k) arrays, the controller part's recorded blocks
        (:class:`fadi_mj.parts.Block`), each also an attribute (``res.alpha``). FADI's and
        ABB's: ``z`` (N, nz) every observer state z^i_j (``z_labels``, nz = 0 without
        observers), ``alpha`` (N, n-m) virtual controls alpha_i, ``omega`` (N, m) saturation
        compensator, ``e`` (N, n) tracking errors of the backstepping (e_1 = xh_1 - y_r)
    extras : dict of (N, k) arrays the plant adds (pose, motor voltage, current, torque)
    meta : labels, units, plant, controller, status and the resolved scenario
    """

    t: np.ndarray
    x: np.ndarray
    x_meas: np.ndarray
    y_ref: np.ndarray
    dy_ref: np.ndarray
    u: np.ndarray
    u_applied: np.ndarray
    d: np.ndarray
    controller: dict[str, np.ndarray] = field(default_factory=dict)
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], extras: dict[str, np.ndarray],
                    meta: dict[str, Any]) -> SimulationResult:
        """The result of ``arrays`` keyed by name: the loop's (:data:`LOOP_ARRAYS`), and the
        rest the controller part's blocks (``d_hat`` is derived, dropped)."""
        own = {k: arrays[k] for k in LOOP_ARRAYS}
        return cls(**own, controller={k: v for k, v in arrays.items()
                                      if k not in own and k != "d_hat"},
                   extras=extras, meta=meta)

    def __getattr__(self, name: str) -> np.ndarray:
        blocks = self.__dict__.get("controller")
        if blocks is not None and name in blocks:
            return blocks[name]
        raise AttributeError(f"SimulationResult has no array {name!r} (its controller "
                             f"records {', '.join(blocks or ()) or 'no block'})")

    def _headline(self) -> list[tuple[str, str]]:
        """(what, value) of the one-line and HTML summaries."""
        m = self.meta
        rows = self.t.shape[0]
        t_end = float(self.t[-1, 0]) if rows else 0.0
        return [("scenario", str(m.get("scenario", "?"))), ("plant", str(m.get("plant", "?"))),
                ("controller", f"{m.get('controller', '?')}" + (f" ({m['reading']})" if
                                                                 m.get("reading") else "")),
                ("samples", f"{rows} samples over {t_end:g} s (dt {m.get('dt', '?')} s)"),
                ("status", str(m.get("status", "?"))),
                ("arrays", ", ".join(f"{k} {v.shape[1]}" for k, v in self.arrays().items()
                                     if k != "t"))]

    def __repr__(self) -> str:
        h = dict(self._headline())
        return (f"<SimulationResult {h['scenario']} | plant {h['plant']} | controller "
                f"{h['controller']} | {h['samples']} | {h['status']}>")

    def _repr_html_(self) -> str:
        """A summary table (a notebook shows it in place of the arrays)."""
        from html import escape

        body = "".join(f"<tr><th style='text-align:left'>{escape(k)}</th><td "
                       f"style='text-align:left'>{escape(v)}</td></tr>"
                       for k, v in self._headline())
        return f"<table><caption>SimulationResult</caption>{body}</table>"

    @property
    def n(self) -> int:
        """System order."""
        return self.x.shape[1]

    @property
    def z_labels(self) -> list[str]:
        """Labels of the columns of ``z``: ``z{i}_{j}``, channel i 1-based, j 0-based."""
        return list(self.meta.get("z_labels", []))

    @property
    def d_hat(self) -> np.ndarray:
        """Disturbance estimates z^i_1 per channel, (N, n); NaN where there are no observers."""
        labels = self.z_labels
        out = np.full((self.t.shape[0], self.n), np.nan)
        z = self.controller.get("z")
        for i in range(self.n):
            name = f"z{i + 1}_1"
            if name in labels and z is not None:
                out[:, i] = z[:, labels.index(name)]
        return out

    # ---------------------------------------------------------------- labels and units
    def labels(self) -> dict[str, list[str]]:
        """Name of every column of every array (``x``: the state labels, ``z``: ``z1_0``...,
        extras under ``extra_<name>``), the keys of :meth:`arrays`."""
        return column_labels(self.meta)

    def units(self) -> dict[str, list[str]]:
        """SI unit of every column (``1`` for a pure number), keyed like :meth:`labels`."""
        return column_units(self.meta)

    # python-control's TimeResponseData names (signals first, time last, as there)
    @property
    def time(self) -> np.ndarray:
        """Sample times [s], shape (N,)."""
        return self.t[:, 0]

    @property
    def control_every(self) -> int:
        """Physics steps per control sample (``controller.rate``; 1: the controller ran at
        every step). The controller's arrays (:func:`control_arrays`: ``x_meas``, ``u``, its
        blocks, ``d_hat``) are its samples, held: the rows after a sample repeat it up to the
        next; :attr:`samples` picks the samples."""
        return int(self.meta.get("control_every", 1))

    @property
    def samples(self) -> np.ndarray:
        """The rows of the controller's samples (every :attr:`control_every`-th step from
        t = 0; every row by default): ``r.u[r.samples]`` is the controller at its own rate
        (for a trajectory.npz written at ``output.trajectory_rate``, the rows that are
        samples of both)."""
        ce = self.control_every
        t = self.t[:, 0]
        if ce == 1 or t.size == 0:
            return np.arange(t.size)
        h = ce * float(self.meta["dt"])
        k = t / h
        return np.nonzero(np.abs(k - np.round(k)) <= 1e-6)[0]

    @property
    def states(self) -> np.ndarray:
        """True states, shape (n, N) (python-control's orientation: a view of ``x.T``)."""
        return self.x.T

    @property
    def inputs(self) -> np.ndarray:
        """Applied inputs, shape (m, N) (``u_applied.T``)."""
        return self.u_applied.T

    @property
    def outputs(self) -> np.ndarray:
        """Outputs y = x_1 of each chain, shape (m, N)."""
        return self.x[:, self.output_columns].T

    @property
    def output_columns(self) -> list[int]:
        """Columns of ``x`` that are outputs (the first state of each chain)."""
        return list(self.meta.get("chain_starts", [0]))

    @property
    def state_labels(self) -> list[str]:
        return list(self.meta.get("state_labels") or [f"x{i + 1}" for i in range(self.n)])

    @property
    def input_labels(self) -> list[str]:
        return column_labels(self.meta)["u_applied"]

    @property
    def output_labels(self) -> list[str]:
        return [self.state_labels[i] for i in self.output_columns]

    def to_pandas(self) -> Any:
        """Every column as a ``pandas.DataFrame`` indexed by time [s]; columns
        ``<array>.<label>`` (``x.theta``, ``u.u``, ``z.z1_1``, ``extra_motor.voltage``), units in
        ``df.attrs["units"]`` and the run's meta in ``df.attrs["meta"]``. Needs pandas
        (``pip install "fadi-mj[dataframes]"``)."""
        pd = _optional("pandas", "to_pandas()", '"fadi-mj[dataframes]"')
        labels, units = self.labels(), self.units()
        cols: dict[str, np.ndarray] = {}
        unit_of: dict[str, str] = {}
        for name, arr in self.arrays().items():
            if name == "t":
                continue
            for j, lab in enumerate(labels[name]):
                key = f"{name}.{lab}"
                cols[key] = arr[:, j]
                unit_of[key] = units[name][j]
        df = pd.DataFrame(cols, index=pd.Index(self.time, name="t"))
        df.attrs["units"] = unit_of
        df.attrs["meta"] = jsonable(self.meta)
        return df

    def to_xarray(self) -> Any:
        """The arrays as an ``xarray.Dataset`` on dimension ``t`` [s], one variable per array.

        Arrays of one kind share a dimension with one coordinate: ``x``, ``x_meas``, ``d``,
        ``d_hat`` and ``e`` are over ``state`` (the state labels: ``ds.x - ds.x_meas`` is the
        noise), ``u``, ``u_applied`` and ``omega`` over ``input``, ``y_ref`` and ``dy_ref``
        over ``output``; every other array (``z``, ``alpha``, a plant's extras) over a
        dimension of its own. Each variable keeps its columns' own names in
        ``attrs["columns"]`` and their units in ``attrs["units"]``. Needs xarray
        (``pip install "fadi-mj[dataframes]"``)."""
        xr = _optional("xarray", "to_xarray()", '"fadi-mj[dataframes]"')
        labels, units = self.labels(), self.units()
        shared = {"state": (("x", "x_meas", "d", "d_hat", "e"), labels["x"]),
                  "input": (("u", "u_applied", "omega"), labels["u"]),
                  "output": (("y_ref", "dy_ref"), self.output_labels)}
        dim_of = {a: (d, coords) for d, (arrays, coords) in shared.items() for a in arrays}
        data = {}
        for name, arr in self.arrays().items():
            if name == "t":
                continue
            dim, coords = dim_of.get(name, (f"{name}_column", labels[name]))
            if len(coords) != arr.shape[1]:  # a controller's block of another width
                dim, coords = f"{name}_column", labels[name]
            data[name] = xr.DataArray(arr, dims=("t", dim), coords={dim: list(coords)},
                                      attrs={"units": units[name], "columns": labels[name]})
        return xr.Dataset(data, coords={"t": ("t", self.time, {"units": "s"})},
                          attrs={"scenario": str(self.meta.get("scenario", "")),
                                 "status": str(self.meta.get("status", ""))})

    def plot(self, ax: Any = None, *, preset: str = "column",
             figsize: tuple[float, float] | None = None) -> Any:
        """Draw the run: output and reference, the disturbances with their estimates z^i_1,
        the input (raw and applied, with the limits), one axes each.

        Parameters
        ----------
        ax : Axes or sequence of 3 Axes, optional
            Where to draw (output, disturbances, input), in the caller's figure and style.
            None: a new figure at ``preset`` (:mod:`fadi_mj.plotting`).
        preset : {"column", "two-column"}
            The new figure's width (3.5 in or 7.16 in), fonts and resolution.
        figsize : (float, float), optional
            The new figure's size [in] instead (default: the preset's width, 4.8 in high).

        Returns
        -------
        fadi_mj.plotting.FigurePlot
            ``lines`` (per axes, the Line2D drawn), ``axes`` (3 x 1), ``figure``, ``legend``;
            ``savefig`` writes with TrueType fonts and PNG at 300 dpi.

        Raises
        ------
        ImportError
            Without matplotlib, in one line: ``pip install "fadi-mj[plots]"``.
        ValueError
            ``ax`` is not 3 Axes.
        """
        from . import plotting as P

        axes, made = P.axes_or_new(ax, (3, 1), "SimulationResult.plot", preset=preset,
                                   height=4.8, figsize=figsize, sharex=True)
        with P.style(preset) if made else contextlib.nullcontext():
            before = P.lines_before(axes)
            self._draw(axes[:, 0], made)
            legends = np.array([[P.place_legend(a)] for a in axes[:, 0]], dtype=object)
        return P.collect(axes, before, legends, preset)

    def _draw(self, axes: Any, titled: bool) -> None:
        """:meth:`plot`'s three panels into ``axes``."""
        units = self.units()
        t = self.time
        ax = axes[0]
        for j, c in enumerate(self.output_columns):
            ax.plot(t, self.x[:, c], label=f"${_tex(self.output_labels[j])}$")
            ax.plot(t, self.y_ref[:, j], "--",
                    label=r"$y_r$" if len(self.output_columns) == 1 else
                    rf"$y_{{r,{j + 1}}}$")
        ax.set_ylabel(f"output [{units['x'][self.output_columns[0]]}]")
        ax = axes[1]
        dh = self.d_hat
        for i in range(self.n):  # the channels' own units, in the legend
            unit = re.sub(r"\^(-?\d+)", r"$^{\1}$", units["d"][i])
            line, = ax.plot(t, self.d[:, i], label=f"$d_{{{i + 1}}}$ [{unit}]")
            if not np.all(np.isnan(dh[:, i])):
                ax.plot(t, dh[:, i], ":", color=line.get_color(),
                        label=rf"$\hat d_{{{i + 1}}} = z^{{{i + 1}}}_1$")
        ax.set_ylabel("disturbances (units: legend)" if len(set(units["d"])) > 1
                      else f"disturbances [{units['d'][0]}]")
        ax = axes[2]
        limits = np.atleast_1d(np.asarray(self.meta.get("M", math.inf), dtype=float))
        m = self.u.shape[1]
        names = self.input_labels
        for c in range(m):  # each input, raw and applied, with its own limit
            tag = "" if m == 1 else f" {names[c].removesuffix('_applied')}"
            line, = ax.plot(t, self.u[:, c], label=f"$u${tag} (raw)")
            ax.plot(t, self.u_applied[:, c], ":" if m > 1 else "-",
                    color=line.get_color() if m > 1 else None, label=f"applied{tag}")
        for M in sorted({float(v) for v in limits if math.isfinite(v)}):
            ax.axhline(M, color="0.5", lw=0.8, ls="--")
            ax.axhline(-M, color="0.5", lw=0.8, ls="--")
        ax.set_ylabel(f"input [{'/'.join(dict.fromkeys(units['u']))}]")
        ax.set_xlabel("$t$ [s]")
        for ax in axes:
            ax.grid(True)
        if titled:
            ax.figure.suptitle(f"{self.meta.get('scenario', '')} ({self.meta.get('plant', '')}, "
                               f"{self.meta.get('controller', '')}): "
                               f"{self.meta.get('status', '')}")

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays of ``trajectory.npz`` (plus the plant's extras)."""
        out = {name: getattr(self, name) for name in LOOP_ARRAYS}
        out.update(self.controller)
        out["d_hat"] = self.d_hat
        out.update({f"extra_{k}": v for k, v in self.extras.items()})
        return out

    def rows(self, a: int, b: int) -> SimulationResult:
        """Samples ``a .. b - 1`` (views)."""
        return SimulationResult(
            **{name: getattr(self, name)[a:b] for name in LOOP_ARRAYS},
            controller={k: v[a:b] for k, v in self.controller.items()},
            extras={k: v[a:b] for k, v in self.extras.items()},
            meta=self.meta,
        )

    def truncated(self, n_rows: int) -> SimulationResult:
        """The first ``n_rows`` samples (used when a run stops early)."""
        return self.rows(0, n_rows)


def decimation(dt: float, rate: float) -> int:
    """Steps between kept samples for step ``dt`` [s] and ``rate`` [Hz] (0: every step):
    ``output.record_rate`` for the recording, ``output.trajectory_rate`` for
    ``trajectory.npz``."""
    if rate <= 0 or dt <= 0:
        return 1
    period = rate * dt  # a tiny rate can underflow: its period is then beyond any run
    steps = 1.0 / period if period > 0 else math.inf
    return max(1, int(round(min(steps, _MAX_EVERY))))


#: The largest decimation: 2**53 steps, beyond any run's rows (a rate of a period longer than
#: the run keeps its first sample only).
_MAX_EVERY = 2.0 ** 53


def _optional(module: str, what: str, extra: str) -> Any:
    """Import an optional dependency, or say in one line what to install."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise ImportError(f"{what} needs {module}, which is not installed: "
                          f"pip install {extra}") from None


def _tex(label: str) -> str:
    """A label as mathtext: ``z1_0`` -> ``z^{1}_{0}``, ``alpha2`` -> ``\\alpha_{2}``."""
    m = re.fullmatch(r"z(\d+)_(\d+)", label)
    if m:
        return f"z^{{{m.group(1)}}}_{{{m.group(2)}}}"
    m = re.fullmatch(r"(alpha|omega|theta|phi)(\d*)", label)
    if m:
        return f"\\{m.group(1)}" + (f"_{{{m.group(2)}}}" if m.group(2) else "")
    m = re.fullmatch(r"([a-zA-Z]+)(\d+)", label)
    if m:
        return f"{m.group(1)}_{{{m.group(2)}}}"
    return label.replace("_", r"\_")


def jsonable(v: Any) -> Any:
    """``v`` with numpy scalars and arrays turned into Python numbers and lists."""
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    return v


def _per(unit: str, power: int = 1) -> str:
    """``unit`` divided by s^power (``rad`` -> ``rad/s``, ``rad/s`` -> ``rad/s^2``)."""
    if power == 0:
        return unit
    if unit in ("1", ""):
        return "1/s" if power == 1 else f"1/s^{power}"
    for k in range(1, 5):  # rad/s^k -> rad/s^(k+power)
        tail = "/s" if k == 1 else f"/s^{k}"
        if unit.endswith(tail) and "/" not in unit[:-len(tail)]:
            return f"{unit[:-len(tail)]}/s^{k + power}"
    return f"{unit}/s" if power == 1 else f"{unit}/s^{power}"


def column_labels(meta: dict[str, Any]) -> dict[str, list[str]]:
    """Label of every column of every result array of a run with this ``meta``."""
    n, m = int(meta["n"]), int(meta.get("m", 1))
    x = list(meta.get("state_labels") or [f"x{i + 1}" for i in range(n)])
    inp = meta.get("input_labels") or ([meta.get("input_label", "u")] if m == 1 else
                                       [f"u{c + 1}" for c in range(m)])
    outs = [f"y_ref{c + 1}" if m > 1 else "y_ref" for c in range(m)]
    out = {
        "t": ["t"],
        "x": x,
        "x_meas": [f"{lab}_meas" for lab in x],
        "y_ref": outs,
        "dy_ref": [f"d{o}" for o in outs],
        "u": list(inp),
        "u_applied": [f"{lab}_applied" for lab in inp],
        "d": [f"d{i + 1}" for i in range(n)],
        "d_hat": [f"d{i + 1}_hat" for i in range(n)],
    }
    for name, block in controller_blocks(meta).items():
        out[name] = list(block["labels"])
    for name, labels in meta.get("extra_labels", {}).items():
        out[f"extra_{name}"] = [lab.split(" [")[0] for lab in labels]
    return out


def column_units(meta: dict[str, Any]) -> dict[str, list[str]]:
    """SI unit of every column of every result array (keys as :func:`column_labels`)."""
    n, m = int(meta["n"]), int(meta.get("m", 1))
    su = list(meta.get("state_units") or ["1"] * n)
    starts = list(meta.get("chain_starts", [0]))
    iu = meta.get("input_units") or [meta.get("input_unit", "1")] * m
    out = {
        "t": ["s"],
        "x": su,
        "x_meas": su,
        "y_ref": [su[s0] for s0 in starts],
        "dy_ref": [_per(su[s0]) for s0 in starts],
        "u": list(iu),
        "u_applied": list(iu),
        "d": [_per(u) for u in su],
        "d_hat": [_per(u) for u in su],
    }
    for name, block in controller_blocks(meta).items():
        out[name] = list(block["units"])
    for name, labels in meta.get("extra_labels", {}).items():
        out[f"extra_{name}"] = [lab.split(" [", 1)[1].rstrip("]") if " [" in lab else "1"
                                for lab in labels]
    return out


def _finite_or_none(v: float) -> float | None:
    return v if math.isfinite(v) else None


def _max_seen(prev: float, a: np.ndarray) -> float:
    """The larger of ``prev`` and the largest value of ``a`` that is not NaN: a NaN, as in the
    last row of a diverged run, does not hide the rows before it (``max(0.0, nan)`` is 0.0)."""
    keep = ~np.isnan(a)
    return max(prev, float(np.max(a[keep]))) if np.any(keep) else prev


class MetricsAccumulator:
    """The summary metrics of a run, accumulated chunk by chunk (memory flat in the horizon).

    Parameters
    ----------
    n : int
        System order.
    M : float or sequence of float
        Saturation level, one per input (``saturated_fraction`` counts samples with some
        |u_c| >= M_c: an input is at its limit, whether u winds up past it or an anti-windup
        holds it there).
    rms_from : float
        Start [s] of the window [rms_from, end] for ``rms_error`` (output error y - y_r).
    observer_from : float
        Start [s] of the window for ``observer_rms_error`` (z^i_1 - d_i, per channel), after the
        observers' finite-time transient.
    bound : float
        A run is ``bounded`` if every state stays finite and below this magnitude.
    outputs : sequence of int
        Columns of x that are outputs (the first state of each chain; default (0,)). With
        several, ``rms_error``, ``max_abs_error`` and ``abs_error_at`` are the worst output's
        (the largest RMS, the largest |e|), and ``per_output`` adds each output's own.
    """

    def __init__(self, n: int, M: float | Sequence[float], rms_from: float = 2.0,
                 observer_from: float = 1.0, bound: float = DEFAULT_DIVERGENCE_BOUND,
                 outputs: Sequence[int] = (0,)) -> None:
        self.n, self.rms_from, self.observer_from, self.bound = (
            n, rms_from, observer_from, bound)
        self.M = np.atleast_1d(np.asarray(M, dtype=np.float64))
        self.outputs = list(outputs)
        m = len(self.outputs)
        self.sq_out = np.zeros(m)
        self.max_out = np.zeros(m)
        self.sat_in = np.zeros(m, dtype=np.int64)
        self.samples = 0
        self.sq_err = 0.0
        self.n_err = 0
        self.abs_at: dict[str, float | None] = {f"{ts:g}": None for ts in ERROR_SAMPLE_TIMES}
        self.last_err = math.nan
        self.t_end = 0.0
        self.max_err = 0.0
        self.max_u = 0.0
        self.max_ua = 0.0
        self.n_sat = 0
        self.obs_sq = np.zeros(n)
        self.obs_n = 0
        self.has_obs = np.zeros(n, dtype=bool)
        self.max_x = 0.0
        self.finite = True
        self.energy = 0.0
        self.tv = np.zeros(0)
        self._last: tuple[float, np.ndarray] | None = None
        self.band = np.zeros(0)
        self.unsettled = np.zeros(0)

    def _input_metrics(self, t: np.ndarray, ua: np.ndarray) -> None:
        """Control energy (the applied input held over each step: sum u_k^2 (t_(k+1) - t_k))
        and total variation of the applied input, across chunks."""
        if self._last is not None:
            t = np.concatenate(([self._last[0]], t))
            ua = np.vstack((self._last[1], ua))
        else:
            self.tv = np.zeros(ua.shape[1])
        if t.size > 1:
            self.energy += float(np.sum(np.square(ua[:-1]) * np.diff(t)[:, None]))
            self.tv += np.sum(np.abs(np.diff(ua, axis=0)), axis=0)
        self._last = (float(t[-1]), ua[-1].copy())

    def _settling(self, t: np.ndarray, e: np.ndarray, y_ref: np.ndarray) -> None:
        """The last time each output's |e| was beyond its band: 2 % of max(|e(0)|, |y_r(0)|)
        (the initial error, or the reference's size where the error starts at 0)."""
        if self.band.size == 0:
            self.band = 0.02 * np.maximum(np.abs(e[0]), np.abs(y_ref[0]))
            self.unsettled = np.full(e.shape[1], -np.inf)
        out = np.abs(e) > self.band
        for c in range(e.shape[1]):
            idx = np.flatnonzero(out[:, c])
            if idx.size:
                self.unsettled[c] = t[idx[-1]]

    def add(self, res: SimulationResult) -> None:
        """Fold the rows of ``res`` (a chunk, or a whole run) into the metrics."""
        t = res.t[:, 0]
        if t.size == 0:
            return
        if len(self.outputs) == 1:  # the paper's case, kept to the same arithmetic
            err = res.x[:, self.outputs[0]] - res.y_ref[:, 0]
            aerr = np.abs(err)
            sq = np.square(err)
        else:  # every output: |e| the largest, e^2 summed over the outputs
            e2 = res.x[:, self.outputs] - res.y_ref
            aerr = np.max(np.abs(e2), axis=1)
            sq = np.sum(np.square(e2), axis=1)
        self.samples += t.size
        w = t >= self.rms_from - 1e-12
        self.sq_err += float(np.sum(sq[w]))
        self.n_err += int(np.count_nonzero(w)) * len(self.outputs)
        if len(self.outputs) > 1:
            self.sq_out += np.sum(np.square(e2[w]), axis=0)
            self.max_out = np.fmax(self.max_out, np.fmax.reduce(np.abs(e2), axis=0))  # NaN-blind
        for ts in ERROR_SAMPLE_TIMES:
            key = f"{ts:g}"
            if self.abs_at[key] is None and t[-1] >= ts - 1e-12:
                j = int(np.searchsorted(t, ts - 1e-12))
                self.abs_at[key] = _finite_or_none(float(aerr[j]))
        self.last_err = float(aerr[-1])
        self.t_end = float(t[-1])
        self.max_err = _max_seen(self.max_err, aerr)
        u = res.u
        self.max_u = _max_seen(self.max_u, np.abs(u))
        self.max_ua = _max_seen(self.max_ua, np.abs(res.u_applied))
        at = np.abs(u) >= self.M
        self.n_sat += int(np.count_nonzero(np.any(at, axis=1)))
        self.sat_in += np.count_nonzero(at, axis=0)
        ow = t >= self.observer_from - 1e-12
        d_hat = res.d_hat
        self.has_obs |= ~np.all(np.isnan(d_hat), axis=0)
        if np.any(ow):
            diff = np.where(np.isnan(d_hat[ow]), 0.0, d_hat[ow] - res.d[ow])
            self.obs_sq += np.sum(np.square(diff), axis=0)
            self.obs_n += int(np.count_nonzero(ow))
        self.finite = self.finite and bool(np.all(np.isfinite(res.x)))
        self.max_x = _max_seen(self.max_x, np.abs(res.x))
        self._input_metrics(t, res.u_applied)
        self._settling(t, res.x[:, self.outputs] - res.y_ref, res.y_ref)

    def summary(self, meta: dict[str, Any]) -> dict[str, Any]:
        """The ``summary.json`` fields."""
        def rms(sq: float, k: int) -> float | None:
            return _finite_or_none(math.sqrt(sq / k)) if k else None

        abs_at = dict(self.abs_at)
        abs_at["end"] = _finite_or_none(self.last_err) if self.samples else None
        obs = [rms(float(self.obs_sq[i]), self.obs_n) if self.has_obs[i] else None
               for i in range(self.n)]
        status = meta.get("status", "ok")
        extra: dict[str, Any] = {}
        rms_error = rms(self.sq_err, self.n_err)
        if len(self.outputs) > 1:  # the worst output's, with each output's in per_output
            k = self.n_err // len(self.outputs)
            each = [rms(float(v), k) for v in self.sq_out]
            rms_error = (None if not each or any(v is None for v in each) else max(each))
            extra["per_output"] = {
                "rms_error": each,
                "max_abs_error": [_finite_or_none(float(v)) for v in self.max_out],
                "saturated_fraction": [int(v) / self.samples if self.samples else 0.0
                                       for v in self.sat_in]}
        return {
            "bounded": self.finite and self.max_x < self.bound and status != "diverged",
            "rms_error": rms_error,
            "abs_error_at": abs_at,
            "max_abs_error": _finite_or_none(self.max_err),
            "max_abs_u": _finite_or_none(self.max_u),
            "max_abs_u_applied": _finite_or_none(self.max_ua),
            "saturated_fraction": self.n_sat / self.samples if self.samples else 0.0,
            # the applied input: its energy (integral of sum_c u_c^2 [unit^2 s]) and its
            # chattering, the largest input's total variation per second [unit/s]
            "control_energy": _finite_or_none(self.energy),
            "chattering": (_finite_or_none(float(np.max(self.tv)) / self.t_end)
                           if self.t_end > 0 and self.tv.size else None),
            # when the worst output's |e| entered its 2 % band for good [s]; None: it is
            # beyond the band at the end
            "settling_time": (None if not self.samples or np.any(self.unsettled >= self.t_end)
                              else float(max(0.0, np.max(self.unsettled)))),
            "observer_rms_error": obs,
            "steps": max(self.samples - 1, 0),  # plant steps taken; samples = steps + 1
            "t_end": self.t_end,
            "wall_time_s": meta.get("wall_time_s"),
            # of it, building the loop: compiling it (where this process did) or loading it
            "setup_time_s": meta.get("setup_time_s"),
            "status": status,
            **extra,
        }


def summary_metrics(res: SimulationResult, rms_from: float = 2.0,
                    observer_from: float = 1.0, bound: float = DEFAULT_DIVERGENCE_BOUND
                    ) -> dict[str, Any]:
    """Summary metrics of a whole run, the fields of ``summary.json``.

    See :class:`MetricsAccumulator` for the parameters; this is the same computation on one
    chunk holding every sample.
    """
    acc = MetricsAccumulator(res.n, res.meta.get("M", float("inf")), rms_from,
                             observer_from, bound, res.output_columns)
    acc.add(res)
    return acc.summary(res.meta)
