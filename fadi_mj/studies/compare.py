"""One scenario on several plants and controllers: MuJoCo against the analytic model, FADI
against ABB (``fadi-mj compare`` and :func:`fadi_mj.compare`)."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..results import SimulationResult, summary_metrics
from ..scenario import CONTROLLERS, Scenario


@dataclass(repr=False)
class Comparison:
    """The runs of one scenario on several plants and controllers.

    Attributes
    ----------
    scenario : Scenario
        The scenario as given (each run overrides ``controller.kind`` and the plant).
    runs : dict
        ``"run/<plant>/<controller>"`` -> :class:`~fadi_mj.results.SimulationResult`.
    summaries : dict
        The same keys -> the summary metrics (``summary.json``'s fields).
    pairs : dict
        ``"<run a> vs <run b>"`` -> per signal (each state, ``u``, ``tracking_error``) the max
        and RMS of the difference over the samples both have.
    analysis : dict
        The system's own numbers (the arm: what a perfect tracker needs), or empty.
    """

    scenario: Scenario
    runs: dict[str, SimulationResult] = field(default_factory=dict)
    summaries: dict[str, dict[str, Any]] = field(default_factory=dict)
    pairs: dict[str, dict[str, dict[str, float]]] = field(default_factory=dict)
    analysis: dict[str, Any] = field(default_factory=dict)

    def __repr__(self) -> str:
        return (f"<Comparison {self.scenario.name} | {len(self.runs)} runs: "
                f"{', '.join(self.runs)}>")

    def _repr_html_(self) -> str:
        """The runs' headline metrics as a table (a notebook shows it)."""
        from html import escape

        def cell(v: Any) -> str:
            return "-" if v is None else f"{v:.4g}" if isinstance(v, float) else escape(str(v))

        cols = (("status", "status"), ("rms_error", "rms error [2 s, end]"),
                ("max_abs_u", "max |u| raw"), ("saturated_fraction", "saturated fraction"))
        head = "".join(f"<th>{escape(c[1])}</th>" for c in cols)
        rows = "".join(f"<tr><th style='text-align:left'>{escape(k)}</th>"
                       + "".join(f"<td>{cell(s.get(c[0]))}</td>" for c in cols) + "</tr>"
                       for k, s in self.summaries.items())
        return (f"<table><caption>Comparison of {escape(self.scenario.name)}</caption>"
                f"<tr><th>run</th>{head}</tr>{rows}</table>")

    def to_json(self) -> dict[str, Any]:
        """What ``comparison.json`` holds."""
        out: dict[str, Any] = {"scenario": self.scenario.name, "runs": self.summaries,
                               "pairs": self.pairs}
        out.update({k: v for k, v in self.analysis.items() if k != "summary"})
        return out

    def plot(self, ax: Any = None, *, preset: str | None = None,
             figsize: tuple[float, float] | None = None) -> Any:
        """Draw the runs overlaid: each output with the reference (top row) and its tracking
        error y - y_r (bottom row), one column of axes per output; each run its own colour
        and line style, named in the legend (``mujoco/fadi``).

        Parameters
        ----------
        ax : Axes or sequence of Axes, optional
            Where to draw: 2 x (outputs) Axes, in the caller's figure and style. None: a new
            figure at ``preset``.
        preset : {"column", "two-column"}, optional
            The new figure's width (default: a column for one output, else both).
        figsize : (float, float), optional
            The new figure's size [in] instead.

        Returns
        -------
        fadi_mj.plotting.FigurePlot
            ``lines`` (per axes, one Line2D per run, then the reference), ``axes`` (2 x
            outputs), ``figure``, ``legend``.

        Raises
        ------
        ImportError
            Without matplotlib, in one line: ``pip install "fadi-mj[plots]"``.
        ValueError
            No runs, or ``ax`` of another number of axes.
        """
        from .. import plotting as P
        from ..results import _tex

        if not self.runs:
            raise ValueError("Comparison.plot: no runs to draw")
        runs = list(self.runs.items())
        first = runs[0][1]
        p = len(first.output_columns)
        preset = preset or ("column" if p == 1 else "two-column")
        axes, made = P.axes_or_new(ax, (2, p), "Comparison.plot", preset=preset, height=3.6,
                                   figsize=figsize, sharex=True)
        with P.style(preset) if made else contextlib.nullcontext():
            before = P.lines_before(axes)
            for k, (key, r) in enumerate(runs):
                style = dict(color=f"C{k % 10}", linestyle=P.LINESTYLES[k % len(P.LINESTYLES)])
                err = r.x[:, r.output_columns] - r.y_ref
                for j, c in enumerate(r.output_columns):
                    name = key.removeprefix("run/")
                    axes[0, j].plot(r.time, r.x[:, c], label=name, **style)
                    axes[1, j].plot(r.time, err[:, j], label=name, **style)
            longest = max((r for _, r in runs), key=lambda r: r.time.size)
            units = longest.units()["x"]
            for j, c in enumerate(longest.output_columns):
                ref = "y_r" if p == 1 else f"y_{{r,{j + 1}}}"
                axes[0, j].plot(longest.time, longest.y_ref[:, j], color="k", linewidth=0.7,
                                linestyle=(0, (1, 1)), label=f"${ref}$")
                y = _tex(longest.output_labels[j])
                axes[0, j].set_ylabel(f"${y}$ [{units[c]}]")
                axes[1, j].set_ylabel(f"${y} - {ref}$ [{units[c]}]")
                axes[1, j].set_xlabel("$t$ [s]")
            for a in axes.flat:
                a.grid(True)
            legends = np.full(axes.shape, None, dtype=object)
            legends[0, 0] = P.place_legend(axes[0, 0])
            if made:
                axes[0, 0].figure.suptitle(f"{self.scenario.name}: {len(runs)} runs")
        return P.collect(axes, before, legends, preset)

    def to_pandas(self) -> Any:
        """The summaries as a ``pandas.DataFrame``, one row per run (needs pandas)."""
        from ..results import _optional

        pd = _optional("pandas", "to_pandas()", '"fadi-mj[dataframes]"')
        rows = []
        for key, s in self.summaries.items():
            _, plant, ctrl = key.split("/")
            rows.append({"plant": plant, "controller": ctrl,
                         **{k: v for k, v in s.items() if not isinstance(v, (dict, list))}})
        return pd.DataFrame(rows).set_index(["plant", "controller"])


def pair_difference(a: SimulationResult, b: SimulationResult) -> dict[str, dict[str, float]]:
    """Max and RMS of ``a - b`` per state, for u and for the tracking error (per input and
    output of a multi-input system: ``u_1``, ``tracking_error_2``), over the samples both
    runs have."""
    n = min(a.t.shape[0], b.t.shape[0])
    out: dict[str, Any] = {}
    labels = a.meta.get("state_labels") or [f"x{i + 1}" for i in range(a.n)]
    for i, lab in enumerate(labels):
        d = a.x[:n, i] - b.x[:n, i]
        key = f"x{i + 1}" if lab == f"x{i + 1}" else f"x{i + 1}_{lab}"  # not "x1_x1"
        out[key] = {"max": float(np.max(np.abs(d))), "rms": float(np.sqrt(np.mean(d * d)))}
    ea = a.x[:, a.output_columns] - a.y_ref
    eb = b.x[:, b.output_columns] - b.y_ref
    m = a.u.shape[1]
    for name, arr_a, arr_b in (("u", a.u, b.u), ("tracking_error", ea, eb)):
        for c in range(m):  # one entry per input / output; the paper's names for m = 1
            d = arr_a[:n, c] - arr_b[:n, c]
            key = name if m == 1 else f"{name}_{c + 1}"
            out[key] = {"max": float(np.max(np.abs(d))), "rms": float(np.sqrt(np.mean(d * d)))}
    return out


def compare(scenario: Scenario, plants: Sequence[str] | None = None,
            controllers: Sequence[str] = CONTROLLERS,
            run: Callable[[Scenario, str], SimulationResult] | None = None,
            said: Callable[[str], None] | None = None) -> Comparison:
    """Run ``scenario`` under every controller on every plant.

    Parameters
    ----------
    scenario : Scenario
        Built scenario (:func:`fadi_mj.load`).
    plants : sequence of str, optional
        Plant kinds; default every plant the system runs on (MuJoCo first where it has one).
    controllers : sequence of str
        ``fadi``, ``abb`` and the baselines ``ladrc``, ``pid``, ``sta`` (at their rule's gains,
        docs/BASELINES.md).
    run : callable, optional
        ``run(scenario, plant) -> SimulationResult`` (default :func:`fadi_mj.runner.run_scenario`).
    said : callable, optional
        Called with a line after each run (``ran mujoco/fadi: ok``).

    Raises
    ------
    ValueError
        An unknown plant or controller, naming it.
    """
    from ..runner import run_scenario

    run = run or run_scenario
    own = scenario.domain.plants
    plants = list(plants) if plants is not None else list(reversed(own))
    ctrls = list(controllers)
    from .. import controllers as kinds

    known = (*CONTROLLERS, *kinds.shipped())  # a baseline takes its rule's gains
    for name, vals, allowed in (("plants", plants, own), ("controllers", ctrls, known)):
        bad = [v for v in vals if v not in allowed]
        if bad or not vals:
            raise ValueError(f"{name}: {', '.join(bad) or 'empty'} not in {', '.join(allowed)}"
                             + (f" (the plants of system {scenario.system.kind!r})"
                                if name == "plants" else ""))
    if scenario.controller.kind not in CONTROLLERS:  # its [controller] keys are another's
        raise ValueError(f"controllers: compare switches controller.kind between "
                         f"{', '.join(CONTROLLERS)} on one [controller] table; this "
                         f"scenario's is {scenario.controller.kind!r}'s (compare it by "
                         f"running each scenario: fadi-mj run)")
    cmp = Comparison(scenario)
    for ctrl in ctrls:
        sc = scenario.with_overrides({"controller.kind": ctrl})
        for plant in plants:
            key = f"run/{plant}/{ctrl}"
            cmp.runs[key] = run(sc, plant)
            if said is not None:
                said(f"ran {plant}/{ctrl}: {cmp.runs[key].meta['status']}")
    keys = list(cmp.runs)
    cmp.summaries = {k: summary_metrics(r) for k, r in cmp.runs.items()}
    cmp.pairs = {f"{a} vs {b}": pair_difference(cmp.runs[a], cmp.runs[b])
                 for i, a in enumerate(keys) for b in keys[i + 1:]}
    cmp.analysis = dict(scenario.domain.analysis(scenario) or {})
    return cmp


def differences(cmp: Comparison) -> Mapping[str, np.ndarray]:
    """MuJoCo minus analytic states per controller, for the recording."""
    out = {}
    for key in cmp.runs:
        _, plant, ctrl = key.split("/")
        if plant != "mujoco":
            continue
        a, b = cmp.runs[key], cmp.runs.get(f"run/analytic/{ctrl}")
        if b is not None:
            n = min(a.t.shape[0], b.t.shape[0])
            out[f"mujoco_minus_analytic/{ctrl}"] = np.asarray(a.x[:n] - b.x[:n])
    return out
