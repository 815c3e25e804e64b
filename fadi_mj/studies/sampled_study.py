"""The sampled-data study (docs/SAMPLED.md; ``fadi-mj report`` regenerates it, ``fadi-mj
sampled`` runs it alone): FADI, ABB and the baselines on the one-link arm (MuJoCo) and on
ex. 1 as a drive runs them, one effect at a time from an exact loop: the control rate, an
encoder with a velocity estimate, a noisy current sensor, a computation delay.

The runs are the points of a sweep on its engines (local worker processes, or Dask); the
observers' noise amplification is measured after them, in process, from FADI's trajectories.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

#: The controllers, in table order: a kind, or FADI with its fast states implicit.
CONTROLLERS = ("fadi", "fadi_implicit", "abb", "ladrc", "pid", "sta")
NAMES = {"fadi": "FADI", "fadi_implicit": "FADI (implicit)", "abb": "ABB", "ladrc": "LADRC",
         "pid": "PID", "sta": "super-twisting"}
VARIANTS = {"fadi_implicit": ("fadi", ("controller.discretization=\"implicit\"",))}
#: Control rates [Hz], fastest first.
RATES = (20000.0, 10000.0, 5000.0, 2000.0, 1000.0)
#: Encoder counts per revolution (quadrature included), finest first.
COUNTS = (2 ** 16, 2 ** 14, 2 ** 12, 2 ** 10)
#: Current sensor noise densities [A/sqrt(Hz)] (12-bit ADC over +-10 A).
NOISE = (0.0, 1e-4, 1e-3)
#: Computation delays [samples].
DELAYS = (0, 1, 2)


@dataclass(frozen=True)
class Case:
    """One system of the study: its scenario, plant, physics step [s] (fine enough for the
    fastest rate), horizon [s], the rate its sensor and delay axes run at [Hz], and its axes."""

    name: str
    scenario: str
    plant: str
    dt: float
    horizon: float
    base_rate: float
    axes: tuple[str, ...]
    description: str
    short: str


CASES = (
    Case("arm", "arm_as_printed", "mujoco", 5e-5, 10.0, 10000.0,
         ("rate", "encoder", "current", "delay"),
         "the one-link arm as printed, MuJoCo plant, plant.dt = 5e-5 s, 10 s", "The arm"),
    Case("ex1", "numerical", "analytic", 1e-5, 10.0, 20000.0, ("rate", "delay"),
         "ex. 1, analytic plant, plant.dt = 1e-5 s, 10 s (its states are numbers: no encoder "
         "or current sensor reads them)", "Ex. 1"),
)


def _axis_points(case: Case, axis: str) -> list[tuple[Any, list[str]]]:
    """(value, overrides) of each point of one axis."""
    base = [f"controller.rate={case.base_rate!r}"]
    if axis == "rate":
        return [(r, [f"controller.rate={r!r}"]) for r in RATES]
    if axis == "encoder":
        return [(c, [*base, "sensors.encoder=true", "sensors.velocity=true",
                     f"sensors.encoder_counts={c}"]) for c in COUNTS]
    if axis == "current":
        return [(d, [*base, "sensors.current=true", f"sensors.current_noise={d!r}"])
                for d in NOISE]
    if axis == "delay":
        return [(d, [*base, f"controller.delay_samples={d}"]) for d in DELAYS]
    raise ValueError(axis)


def tasks(cases: Sequence[Case] = CASES, controllers: Sequence[str] = CONTROLLERS,
          horizon: float | None = None) -> list[dict[str, Any]]:
    """The sweep tasks (:func:`fadi_mj.studies.sweep.run_point`'s argument)."""
    from ..scenario import toml_value

    out = []
    for case in cases:
        for axis in case.axes:
            for value, sets in _axis_points(case, axis):
                for ctrl in controllers:
                    kind, extra = VARIANTS.get(ctrl, (ctrl, ()))
                    # expressions apart: one compiled loop per system, plant and controller
                    # (the benchmark's, where the controller samples every step)
                    over = [f"plant.kind={toml_value(case.plant)}", f"plant.dt={case.dt!r}",
                            f"horizon={horizon or case.horizon!r}",
                            'output.expressions="apart"', *sets, *extra]
                    if kind != "fadi":
                        over.append(f"controller.kind={toml_value(kind)}")
                    out.append({"scenario": case.scenario, "sets": over, "point": len(out),
                                "sample": 0, "values": {}, "domain_modules": [],
                                "trust_code": False, "loop": (case.name, case.plant, kind),
                                "labels": {"case": case.name, "axis": axis, "value": value,
                                           "controller": ctrl}})
    return out


#: What a row keeps of run_point's.
KEEP = ("status", "rms_error", "chattering", "max_abs_u_applied", "saturated_fraction",
        "tracking", "message")


def run_study(jobs: int | None = None, engine: str = "local", scheduler: str | None = None,
              progress: Callable[[int, int, dict[str, Any]], None] | None = None,
              horizon: float | None = None, cases: Sequence[Case] = CASES,
              controllers: Sequence[str] = CONTROLLERS) -> dict[str, Any]:
    """Run the study: ``rows`` (one per case, axis, value and controller), ``amplification``
    (:func:`amplification`), ``wall_time_s``, ``interrupted``."""
    from .benchmark import run_labelled

    todo = tasks(cases, controllers, horizon)
    t0 = time.perf_counter()
    rows, run = run_labelled(todo, KEEP, jobs, engine, scheduler, progress)
    amp = amplification(horizon) if not run.interrupted and any(
        c.name == "arm" for c in cases) and "fadi" in controllers else None
    return {"rows": rows, "amplification": amp, "wall_time_s": time.perf_counter() - t0,
            "jobs": run.jobs, "engine": engine, "interrupted": run.interrupted}


def amplification(horizon: float | None = None, counts: Sequence[int] = COUNTS,
                  window: float = 4.0) -> dict[str, Any]:
    """FADI's observer of the arm's angle (channel 1: r + 1 = 4 states, its c and L) replayed
    open loop on the exact-sensor run's samples at 10 kHz, once fed the exact angle and once
    the encoder's reading of it, with the same f (the nominal model at the exact state and
    the held input): gain_j is the RMS over [2 s, ``window``] of how far z^1_j moves between
    the two, over the encoder error's RMS eps (about its mean). The loop does not close
    through the encoder, so this is the observer's own amplification. Levant's bound scales
    the error of the j-th estimate as eps^((r+1-j)/(r+1)) L^(j/(r+1)): each order multiplies
    it by about (L/eps)^(1/(r+1)) times constants the bound leaves open; the table sets that
    factor beside the measured ratio."""
    import fadi_mj

    from ..core.ftdo import FTDOBank

    case = CASES[0]
    base = {"plant.kind": case.plant, "plant.dt": case.dt,
            "horizon": min(horizon or case.horizon, window),
            "controller.rate": case.base_rate, "output.expressions": "apart"}
    sc = fadi_mj.load(case.scenario, base)
    res = fadi_mj.run(sc, raise_on_divergence=False)
    s = res.samples
    x, v, t = res.x[s], res.u_applied[s], res.t[s, 0]
    h = case.dt * res.control_every
    nom = sc.nominal.system
    c = [list(map(float, ci)) for ci in sc.observer.c]
    L = [float(v_) for v_ in sc.observer.L]
    r1 = len(c[0])  # r + 1 states of channel 1's observer
    f = np.array([nom.rhs(x[j], v[j]) for j in range(x.shape[0])])
    w = t >= 2.0
    out: dict[str, Any] = {"L": L[0], "states": r1, "counts": {}}

    def replay(meas: np.ndarray) -> np.ndarray:
        bank = FTDOBank(nom.n, c, L, None, "implicit", chains=nom.chain_lengths)
        bank.state[:] = 0.0
        for i, off in enumerate(bank.zoff[:-1]):
            bank.state[off] = meas[0, i]
        bank.memory.zs[:] = bank.state
        z = np.zeros((meas.shape[0], r1))
        z[0] = bank.state[:r1]
        for j in range(meas.shape[0] - 1):
            bank.update_implicit(meas[j + 1], f[j + 1], f[j], h)
            z[j + 1] = bank.state[:r1]
        return z

    exact = replay(x)
    for cnt in counts:
        q = 2.0 * math.pi / cnt
        meas = x.copy()
        meas[:, 0] = np.floor(x[:, 0] / q) * q
        z = replay(meas)
        eps = float(np.std((meas[:, 0] - x[:, 0])[w]))
        gains = [float(np.sqrt(np.mean((z[w, j] - exact[w, j]) ** 2))) / eps
                 for j in range(r1)]
        out["counts"][str(cnt)] = {"status": "ok", "eps": eps, "gains": gains,
                                   "ratios": [gains[j] / gains[j - 1] for j in range(1, r1)],
                                   "levant": (L[0] / eps) ** (1.0 / r1)}
    return out


# ------------------------------------------------------------------- the document


class _Rows:
    def __init__(self, rows: Sequence[dict[str, Any]]) -> None:
        self.by = {(r["case"], r["axis"], _key(r["value"]), r["controller"]): r for r in rows}

    def get(self, case: str, axis: str, value: Any, ctrl: str) -> dict[str, Any] | None:
        return self.by.get((case, axis, _key(value), ctrl))

    def rms(self, case: str, axis: str, value: Any, ctrl: str) -> float | None:
        r = self.get(case, axis, value, ctrl)
        if r is None:
            return None
        return float(r["rms_error"]) if r["status"] == "ok" and r["rms_error"] is not None \
            else math.inf


def _key(v: Any) -> str:
    return repr(float(v))


def _fmt(v: float | None, unit: str = "") -> str:
    if v is None:
        return "-"
    if not math.isfinite(v):
        return "diverges"
    return f"{v:.3g} {unit}".strip()


def _value(axis: str, v: Any) -> str:
    return {"rate": lambda: f"{v / 1000:g} kHz", "encoder": lambda: f"2^{int(math.log2(v))}",
            "current": lambda: f"{v:g} A/sqrt(Hz)", "delay": lambda: f"{int(v)}"}[axis]()


AXIS_TITLES = {"rate": "control rate", "encoder": "encoder counts/rev (with the velocity "
               "estimate)", "current": "current noise density (12-bit ADC, +-10 A)",
               "delay": "computation delay [samples]"}


def table_block(n: dict[str, Any], case_name: str) -> str:
    """Per axis: RMS error over [2 s, end] and chattering of every controller."""
    R = _Rows(n["rows"])
    case = next(c for c in CASES if c.name == case_name)
    unit = "rad" if case.name == "arm" else ""
    out = []
    for axis in case.axes:
        values = [v for v, _ in _axis_points(case, axis)]
        where = ("exact sensors, no delay" if axis == "rate" else
                 f"at {case.base_rate / 1000:g} kHz")
        out += [f"**{AXIS_TITLES[axis]}** ({where}): RMS error / chattering "
                f"[{'V/s' if case.name == 'arm' else '1/s'}]", "",
                "| " + " | ".join(["controller", *(_value(axis, v) for v in values)]) + " |",
                "|---|" + "---|" * len(values)]
        for c in CONTROLLERS:
            cells = []
            for v in values:
                r = R.get(case.name, axis, v, c)
                rms = R.rms(case.name, axis, v, c)
                if r is None:
                    cells.append("-")
                elif rms is not None and math.isfinite(rms):
                    cells.append(f"{_fmt(rms, unit)} / {float(r['chattering']):.3g}")
                else:
                    cells.append("diverges")
            out.append(f"| {NAMES[c]} | " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out).rstrip()


def amplification_block(n: dict[str, Any]) -> str:
    a = n.get("amplification")
    if not a:
        return "(not measured)"
    r1 = int(a["states"])
    head = ["counts/rev", "eps [rad]", *(f"gain_{j}" for j in range(r1)),
            *(f"gain_{j}/gain_{j - 1}" for j in range(1, r1)), f"(L/eps)^(1/{r1})"]
    lines = [f"FADI's observer of the angle (L_1 = {a['L']:g}, {r1} states) replayed open loop "
             "on the exact run's 10 kHz samples, fed the exact angle and the encoder's "
             "reading of it with the same f; gain_j: the RMS over [2 s, 4 s] of how far "
             "z^1_j moves, over the encoder error's RMS eps (z^1_0 in rad, z^1_j in "
             "rad/s^j).", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for cnt in sorted(a["counts"], key=int):
        v = a["counts"][cnt]
        cells = [f"2^{int(math.log2(int(cnt)))}", f"{v['eps']:.3g}",
                 *(f"{g:.3g}" for g in v["gains"]), *(f"{q:.3g}" for q in v["ratios"]),
                 f"{v['levant']:.3g}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


#: A run has lost its output where it diverges or its RMS error exceeds the reference's
#: amplitude (1 rad on the arm, 1 on ex. 1): no better than not tracking at all.
LOST = 1.0


def _is_lost(rms: float | None) -> bool:
    return rms is not None and not (math.isfinite(rms) and rms <= LOST)


def _lost(R: _Rows, case: Case, axis: str, ctrl: str) -> str:
    """The first value of an axis (from the exact end) where the controller has lost its
    output; "already" where the axis's first point has."""
    values = [v for v, _ in _axis_points(case, axis)]
    for i, v in enumerate(values):
        if _is_lost(R.rms(case.name, axis, v, ctrl)):
            return "already" if i == 0 else _value(axis, v)
    return "-"


def _within(v: float | None, ref: float | None, rel: float = 0.1) -> bool:
    """v is a finite RMS within ``rel`` of (or below) a finite ``ref``."""
    return (v is not None and ref is not None and math.isfinite(v) and math.isfinite(ref)
            and v <= (1 + rel) * ref)


def claims(n: dict[str, Any]) -> list[tuple[str, str, str]]:
    """(question, measured, verdict) rows computed from the study's rows."""
    R = _Rows(n["rows"])
    out = []
    arm, ex1 = CASES
    for case in (arm, ex1):
        ref = R.rms(case.name, "rate", RATES[0], "fadi")
        holds = [r for r in RATES if _within(R.rms(case.name, "rate", r, "fadi"), ref)]
        low = min(holds) if holds else None
        unit = "rad" if case.name == "arm" else ""
        out.append((f"{case.short}: the smallest control rate at which FADI "
                    "(as shipped, explicit fast states) holds its RMS error within 10 % of its "
                    "20 kHz value",
                    ", ".join(f"{r / 1000:g} kHz {_fmt(R.rms(case.name, 'rate', r, 'fadi'), unit)}"
                              for r in RATES),
                    f"{low / 1000:g} kHz" if low else "none of the rates"))
    # encoder resolution on the arm, against the exact sensors at the same rate
    exact = R.rms("arm", "rate", arm.base_rate, "fadi")
    holds = [c for c in COUNTS if _within(R.rms("arm", "encoder", c, "fadi"), exact)]
    listed = ", ".join(f"2^{int(math.log2(c))} {_fmt(R.rms('arm', 'encoder', c, 'fadi'), 'rad')}"
                       for c in COUNTS)
    out.append(("The arm: the coarsest encoder (with the velocity estimate) at which FADI holds "
                f"its RMS error within 10 % of the exact sensors' at "
                f"{arm.base_rate / 1000:g} kHz", f"{listed} (exact: {_fmt(exact, 'rad')})",
                f"2^{int(math.log2(min(holds)))} counts/rev" if holds else "none of them"))
    # the current sensor's noise and the delay: what they cost FADI
    a0, a1 = R.rms("arm", "current", NOISE[0], "fadi"), R.rms("arm", "current", NOISE[-1], "fadi")
    c0 = R.get("arm", "current", NOISE[0], "fadi")
    c1 = R.get("arm", "current", NOISE[-1], "fadi")
    if c0 and c1 and all(x is not None and math.isfinite(x) for x in (a0, a1)):
        out.append((f"The arm: what a current sensor's noise of {NOISE[-1]:g} A/sqrt(Hz) (12-bit "
                    "ADC) costs FADI", f"RMS {_fmt(a0, 'rad')} -> {_fmt(a1, 'rad')}, chattering "
                    f"{float(c0['chattering']):.3g} -> {float(c1['chattering']):.3g} V/s",
                    f"RMS x {a1 / a0:.4g}, chattering x "
                    f"{float(c1['chattering']) / float(c0['chattering']):.3g}"))
    for case in (arm, ex1):
        unit = "rad" if case.name == "arm" else ""
        d = [R.rms(case.name, "delay", v, "fadi") for v in DELAYS]
        out.append((f"{case.short}: what a delay of up to {DELAYS[-1]} "
                    f"samples at {case.base_rate / 1000:g} kHz costs FADI",
                    ", ".join(f"d = {v}: {_fmt(x, unit)}" for v, x in zip(DELAYS, d,
                                                                        strict=True)),
                    f"RMS x {d[-1] / d[0]:.4g} at d = {DELAYS[-1]}" if all(
                        x is not None and math.isfinite(x) for x in d) else "FADI diverges"))
    # where each controller loses its output
    for case in (arm, ex1):
        parts = []
        for c in CONTROLLERS:
            lost = {ax: _lost(R, case, ax, c) for ax in case.axes}
            parts.append(f"{NAMES[c]}: " + ", ".join(f"{ax} {v}" for ax, v in lost.items()))
        out.append((f"{case.short}: where each controller loses its output "
                    f"(diverges, or RMS above {LOST:g}{' rad' if case.name == 'arm' else ''}: "
                    "the first value of each axis; already: at its exact end; -: nowhere)",
                    "; ".join(parts),
                    "holds everywhere: " + (", ".join(
                        NAMES[c] for c in CONTROLLERS
                        if all(_lost(R, case, ax, c) == "-" for ax in case.axes)) or "none")))
    # the observers' noise amplification against Levant's
    amp = n.get("amplification") or {}
    ok = [amp["counts"][c] for c in sorted(amp.get("counts", {}), key=int)]
    if ok:
        r1 = int(amp["states"])
        per = [f"x {min(v['ratios'][j] for v in ok):.3g}-{max(v['ratios'][j] for v in ok):.3g}"
               for j in range(r1 - 1)]
        lev = [v["levant"] for v in ok]
        below = all(max(v["ratios"]) < v["levant"] for v in ok)
        out.append((f"How much does FADI's observer of the angle ({r1} states) amplify the "
                    "encoder's error per derivative order, open loop, against Levant's "
                    f"(L/eps)^(1/{r1})?",
                    f"per order {', '.join(per)} (orders 1 to {r1 - 1}), against "
                    f"{min(lev):.3g}-{max(lev):.3g} at the same {len(ok)} resolutions",
                    "each order's factor below (L/eps)^(1/(r+1)) at every resolution" if below
                    else "above (L/eps)^(1/(r+1)) at some order and resolution (the bound's "
                         "constants are left open)"))
    return out


def claims_block(n: dict[str, Any]) -> str:
    lines = ["| question | what the study measures | verdict |", "|---|---|---|"]
    lines += [f"| {q} | {m} | {v} |" for q, m, v in claims(n)]
    return "\n".join(lines)


#: The document's generated blocks (:mod:`fadi_mj.studies.docblocks`).
BLOCKS = ("measured", "claims", "arm", "ex1", "amplification", "figures", "data")
#: The title of a new document (where there is none yet).
TITLE = "Control as a drive runs it: the sampled-data study"


def _doc() -> Any:
    from .docblocks import Blocks

    return Blocks("sampled", BLOCKS)


def numbers(result: dict[str, Any]) -> dict[str, Any]:
    """What the document is generated from (``run``: how this run went, not checked)."""
    from .benchmark_doc import study_numbers

    return study_numbers(result, "rows", "amplification")


def measured_block(n: dict[str, Any]) -> str:
    run = n["run"]
    wall = run["wall_time_s"]
    return (f"Measured on {run['date']} ({run['machine']}): {len(n['rows'])} runs on "
            f"{run['jobs']} {run['engine']} workers, caches as they were, "
            f"{int(wall // 60)}:{wall % 60:04.1f} wall time. A test reruns the study and fails "
            "when the numbers below are stale.")


#: Each axis's tick labels and label, for the figures.
TICKS = {"rate": (lambda v: f"{v / 1000:g}", "control rate [kHz]"),
         "encoder": (lambda v: f"$2^{{{int(math.log2(v))}}}$", "encoder [counts/rev]"),
         "current": (lambda v: f"{v:g}", "current noise [A/$\\sqrt{\\mathrm{Hz}}$]"),
         "delay": (lambda v: f"{int(v)}", "delay [samples]")}


def figures(n: dict[str, Any], folder: Any) -> list[Any]:
    """``sampled_<case>.png``: RMS error against each axis, a line per controller (two
    columns of panels, the legend under them)."""
    from pathlib import Path

    from .. import plotting as P

    plt = P.pyplot("the sampled-data study's figures")
    R = _Rows(n["rows"])
    paths = []
    for case in CASES:
        k = len(case.axes)
        rows, cols = -(-k // 2), min(k, 2)
        fig, axes = P.subplots(rows, cols, preset="two-column", height=2.0 * rows + 0.5,
                               sharey=True)
        with P.style("two-column"):
            for i, axis in enumerate(case.axes):
                a = axes[i // cols, i % cols]
                values = [v for v, _ in _axis_points(case, axis)]
                xs = np.arange(len(values))
                for j, c in enumerate(CONTROLLERS):
                    ys = [R.rms(case.name, axis, v, c) for v in values]
                    ys = [np.nan if y is None or not math.isfinite(y) else y for y in ys]
                    a.semilogy(xs, ys, marker="o", ms=3, label=NAMES[c], color=f"C{j}",
                               linestyle=P.LINESTYLES[j % len(P.LINESTYLES)])
                tick, label = TICKS[axis]
                a.set_xticks(xs, [tick(v) for v in values])
                a.set_xlabel(label)
                a.grid(True, alpha=0.3)
                if i % cols == 0:
                    a.set_ylabel("RMS error" + (" [rad]" if case.name == "arm" else ""))
            handles, labels = axes[0, 0].get_legend_handles_labels()
            fig.legend(handles, labels, loc="outside lower center", ncols=len(CONTROLLERS) // 2)
        paths.append(P.save(fig, Path(folder) / f"sampled_{case.name}.png", preset="two-column"))
        plt.close(fig)
    return paths


def figures_block(rel: Sequence[str]) -> str:
    titles = {"arm": "the arm: RMS error against each effect (no point: diverged)",
              "ex1": "ex. 1: RMS error against the rate and the delay"}
    return "\n\n".join(f"![{titles[r.split('sampled_')[1].split('.')[0]]}]({r})" for r in rel)


def blocks(n: dict[str, Any], rel: Sequence[str]) -> dict[str, str]:
    return {"measured": measured_block(n), "claims": claims_block(n),
            "arm": table_block(n, "arm"), "ex1": table_block(n, "ex1"),
            "amplification": amplification_block(n), "figures": figures_block(rel),
            "data": _doc().data({k: v for k, v in n.items()})}


def write_docs(doc: Any, result: dict[str, Any]) -> list[Any]:
    """Fill ``doc``'s blocks from a study's ``result`` (:func:`run_study`) and draw its
    figures into ``doc``'s folder's ``figures/``; returns the files written."""
    from .docblocks import write_study

    return write_study(_doc(), doc, TITLE, numbers(result), figures, blocks)


def render_again(doc: Any) -> list[Any]:
    """Re-render ``doc``'s blocks and figures from its own embedded numbers (after a change
    to how they are rendered; the numbers stay)."""
    from pathlib import Path

    doc = Path(doc)
    D = _doc()
    n = D.read_numbers(doc)
    paths = figures(n, doc.parent / "figures")
    doc.write_text(D.fill(doc.read_text(), blocks(n, [f"figures/{p.name}" for p in paths])))
    return [doc, *paths]


def check_document(doc: Any) -> None:
    """Raise DocError unless ``doc`` holds the blocks (a missing one is made new)."""
    _doc().check(_doc().read(doc, TITLE), doc)


def read_numbers(doc: Any) -> dict[str, Any]:
    return _doc().read_numbers(doc)
