"""The serial-arm study (docs/ARMS.md; ``fadi-mj arms`` runs it): the PUMA 560's three
scenarios on MuJoCo under FADI (coupled and decentralized nominal models), ABB and the
baselines at their written rules' gains, and MuJoCo against the analytic twin under coupled
FADI.

The controller runs are the points of a sweep on its engines (local worker processes, or
Dask); the twin comparison runs after them, in process, each scenario on both plants.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .docblocks import Blocks, write_study

SCENARIOS = ("puma_track", "puma_payload_mismatch", "puma_saturating")
SHORT = {"puma_track": "track", "puma_payload_mismatch": "5 kg tool payload",
         "puma_saturating": "saturating"}
#: The controllers, in table order: a kind, or FADI with the decentralized nominal model.
CONTROLLERS = ("fadi", "fadi_decentralized", "abb", "ladrc", "pid", "sta")
NAMES = {"fadi": "FADI (coupled)", "fadi_decentralized": "FADI (decentralized)",
         "abb": "ABB", "ladrc": "LADRC", "pid": "PID", "sta": "super-twisting"}
VARIANTS = {"fadi_decentralized": ("fadi", ('system.nominal="decentralized"',))}
#: What a row keeps of run_point's.
KEEP = ("status", "rms_error", "max_abs_error", "abs_error_end", "max_abs_u_applied",
        "saturated_fraction", "chattering", "tracking", "message")
D = Blocks("arms", ("claims", "table", "twin", "figures", "data"))
TITLE = "The serial arm: the PUMA 560 on MuJoCo and on its analytic twin"


#: An RMS error [rad] above which a run has lost the reference (output.tracking_tolerance's
#: default).
LOST = 0.1
#: The times [s] at which the twin comparison reports the largest difference so far.
GROWTH_AT = (0.01, 0.1, 0.5, 1.0, 2.0, 4.0)


def tasks(scenarios: Sequence[str] = SCENARIOS, controllers: Sequence[str] = CONTROLLERS,
          horizon: float | None = None) -> list[dict[str, Any]]:
    """The sweep tasks (:func:`fadi_mj.studies.sweep.run_point`'s argument): every scenario
    under every controller, on MuJoCo, its expressions apart (one compiled loop per
    controller)."""
    from ..scenario import toml_value

    out = []
    for name in scenarios:
        for ctrl in controllers:
            kind, extra = VARIANTS.get(ctrl, (ctrl, ()))
            over = ['plant.kind="mujoco"', 'output.expressions="apart"', *extra]
            if horizon is not None:
                over.append(f"horizon={horizon!r}")
            if kind != "fadi":
                over.append(f"controller.kind={toml_value(kind)}")
            out.append({"scenario": name, "sets": over, "point": len(out), "sample": 0,
                        "values": {}, "domain_modules": [], "trust_code": False,
                        "loop": ("serial_arm", "mujoco", ctrl),
                        "labels": {"scenario": name, "controller": ctrl}})
    return out


def twin(scenarios: Sequence[str] = SCENARIOS, horizon: float | None = None
         ) -> dict[str, Any]:
    """Each scenario under coupled FADI on MuJoCo and on the analytic twin: the largest
    difference of the joint angles over the run [rad], and each plant's RMS error."""
    import fadi_mj

    out: dict[str, Any] = {}
    for name in scenarios:
        over: dict[str, Any] = {"output.expressions": "apart"}
        if horizon is not None:
            over["horizon"] = horizon
        runs = {p: fadi_mj.run(fadi_mj.load(name, {**over, "plant.kind": p}),
                               raise_on_divergence=False) for p in ("mujoco", "analytic")}
        a, b = runs["mujoco"], runs["analytic"]
        rows = min(a.x.shape[0], b.x.shape[0])
        dq = np.abs(a.x[:rows, 0::3] - b.x[:rows, 0::3])
        worst = np.maximum.accumulate(np.max(dq, axis=1)) if rows else np.zeros(0)
        t = a.time[:rows]
        out[name] = {"max_dq": float(np.max(dq)) if rows else math.nan,
                     # the largest difference up to each time: how round-off grows
                     "growth": {f"{s:g}": float(worst[np.searchsorted(t, s, "right") - 1])
                                for s in GROWTH_AT if rows and s <= t[-1]},
                     "max_dq_per_joint": [float(v) for v in np.max(dq, axis=0)],
                     "rms": {p: fadi_mj.summary_metrics(r)["rms_error"]
                             for p, r in runs.items()},
                     "status": {p: r.meta["status"] for p, r in runs.items()},
                     "rows": int(rows)}
    return out


def run_study(jobs: int | None = None, engine: str = "local", scheduler: str | None = None,
              progress: Callable[[int, int, dict[str, Any]], None] | None = None,
              horizon: float | None = None, scenarios: Sequence[str] = SCENARIOS,
              controllers: Sequence[str] = CONTROLLERS) -> dict[str, Any]:
    """Run the study: ``rows`` (one per scenario and controller), ``twin``, ``wall_time_s``,
    ``interrupted``."""
    from .benchmark import run_labelled

    todo = tasks(scenarios, controllers, horizon)
    t0 = time.perf_counter()
    rows, run = run_labelled(todo, KEEP, jobs, engine, scheduler, progress)
    tw = twin(scenarios, horizon) if not run.interrupted else {}
    return {"rows": rows, "twin": tw, "wall_time_s": time.perf_counter() - t0,
            "jobs": run.jobs, "engine": engine, "interrupted": run.interrupted,
            "horizon": horizon}


# ------------------------------------------------------------------- the document
def numbers(res: dict[str, Any]) -> dict[str, Any]:
    """What the document embeds of a study's result."""
    return {k: res[k] for k in ("rows", "twin", "wall_time_s", "jobs", "engine", "horizon")}


def _rms(r: dict[str, Any] | None) -> float:
    if r is None or r["status"] != "ok" or r["rms_error"] is None:
        return math.inf
    return float(r["rms_error"])


def claims(n: dict[str, Any]) -> list[tuple[str, str, str]]:
    """(question, measured, verdict) rows computed from the study's numbers."""
    by = {(r["scenario"], r["controller"]): r for r in n["rows"]}
    out = []
    tw = n.get("twin") or {}
    if tw:
        worst = max(t["max_dq"] for t in tw.values())
        grow = max(tw.values(), key=lambda t: t["max_dq"])["growth"]
        out.append(("Do MuJoCo and the analytic twin give the same closed loop under coupled "
                    "FADI?",
                    ", ".join(f"{k}: {tw[k]['max_dq']:.1e} rad" for k in SCENARIOS if k in tw)
                    + "; the largest so far at " + ", ".join(
                        f"{s:g} s: {grow[f'{s:g}']:.0e}" for s in GROWTH_AT if f"{s:g}" in grow),
                    (f"yes, to {worst:.1e} rad: under the same voltages the plants agree to "
                     "round-off (below 1e-12 rad over 2 s, tests/test_serial_arm.py); in closed "
                     "loop "
                     f"the observers' high gains amplify that round-off to {worst:.0e} rad by "
                     "the end, and each plant's RMS error is the other's"
                     if worst < 1e-4 else
                     f"no: they part by up to {worst:.1e} rad")))
    for name in SCENARIOS:
        c, d = _rms(by.get((name, "fadi"))), _rms(by.get((name, "fadi_decentralized")))
        if not (math.isfinite(c) or math.isfinite(d)):
            continue
        best = min(CONTROLLERS, key=lambda k: _rms(by.get((name, k))))
        verdict = ("neither: both lose the reference" if min(c, d) > LOST else
                   "the coupled model tracks better" if c < 0.9 * d else
                   "the decentralized model tracks better" if d < 0.9 * c else
                   "within 10 % of each other: the observers carry what the decentralized "
                   "model leaves out")
        out.append((f"{name}: does FADI's coupled nominal model (M(q) and the bias from the "
                    f"MJCF) track better than the decentralized one?",
                    f"RMS {_fmt(c, 'rad')} coupled, {_fmt(d, 'rad')} decentralized; best of "
                    f"all: {NAMES[best]} {_fmt(_rms(by.get((name, best))), 'rad')}", verdict))
    return out


def claims_block(n: dict[str, Any]) -> str:
    out = ["| question | measured | verdict |", "|---|---|---|"]
    out += [f"| {q} | {m} | {v} |" for q, m, v in claims(n)]
    return "\n".join(out)


def _fmt(v: Any, unit: str = "") -> str:
    if v is None:
        return "-"
    v = float(v)
    if not math.isfinite(v):
        return "-"
    return f"{v:.3g} {unit}".strip()


def table_block(n: dict[str, Any]) -> str:
    """Per scenario: every controller's RMS error over [2 s, end], its largest and its final
    |e|, its largest applied input (ABB applies u unsaturated, by its design), the saturated
    fraction and the verdict."""
    by = {(r["scenario"], r["controller"]): r for r in n["rows"]}
    out = []
    for name in SCENARIOS:
        out += [f"**{name}** ({SHORT[name]}): MuJoCo plant, plant.dt = 1e-4 s, "
                f"{_horizon(n, name)}; errors over the six joints, the largest joint's", "",
                "| controller | RMS error [2 s, end] | max abs e | abs e at end | max abs u "
                "applied | saturated fraction | verdict |", "|---|---|---|---|---|---|---|"]
        for c in CONTROLLERS:
            r = by.get((name, c))
            if r is None:
                continue
            if r["status"] != "ok":
                out.append(f"| {NAMES[c]} | {r['status']} | - | - | - | - | "
                           f"{_verdict(r)} |")
                continue
            out.append(f"| {NAMES[c]} | {_fmt(r['rms_error'], 'rad')} | "
                       f"{_fmt(r['max_abs_error'], 'rad')} | {_fmt(r['abs_error_end'], 'rad')}"
                       f" | {_fmt(r['max_abs_u_applied'], 'V')} | "
                       f"{_fmt(r['saturated_fraction'])} | {_verdict(r)} |")
        out.append("")
    return "\n".join(out).rstrip()


def _horizon(n: dict[str, Any], name: str) -> str:
    if n.get("horizon"):
        return f"{n['horizon']:g} s"
    from ..scenario import load

    return f"{load(name).horizon:g} s"


def _verdict(r: dict[str, Any]) -> str:
    if r["status"] != "ok":
        return "diverges" if r["status"] == "diverged" else r["status"]
    return {"held": "tracks (RMS <= 0.1 rad)", "lost": "loses the reference (RMS > 0.1 rad)"
            }.get(r.get("tracking"), str(r.get("tracking")))


def twin_block(n: dict[str, Any]) -> str:
    """MuJoCo against the twin, each scenario under coupled FADI."""
    out = ["Coupled FADI on MuJoCo and on the analytic twin (the project's RNEA/CRBA over the "
           "same MJCF, RK4 at the same step, the motors coupled the same way): the largest "
           "difference of any joint angle over the run, and each plant's RMS error.", "",
           "| scenario | max abs(q_MuJoCo - q_twin) | per joint (j1..j6) | by "
           + ", ".join(f"{s:g}" for s in GROWTH_AT) + " s | RMS, MuJoCo | RMS, twin |",
           "|---|---|---|---|---|---|"]
    for name in SCENARIOS:
        t = n["twin"].get(name)
        if t is None:
            continue
        per = ", ".join(f"{v:.1e}" for v in t["max_dq_per_joint"])
        grow = ", ".join(f"{t['growth'][f'{s:g}']:.0e}" for s in GROWTH_AT
                         if f"{s:g}" in t["growth"])
        out.append(f"| {name} | {t['max_dq']:.2e} rad | {per} | {grow} | "
                   f"{t['rms']['mujoco']:.6g} rad | {t['rms']['analytic']:.6g} rad |")
    return "\n".join(out)


def figures_block(n: dict[str, Any], rel: Sequence[str]) -> str:
    lines = [f"![{Path(p).stem}]({p})" for p in rel]
    return "\n\n".join(lines) if lines else "(no figures)"


def draw(n: dict[str, Any], folder: Path) -> list[Path]:
    """One figure: every controller's RMS error per scenario (a bar chart, log scale)."""
    from .. import plotting as P

    plt = P.pyplot("the serial-arm study's figure")
    by = {(r["scenario"], r["controller"]): r for r in n["rows"]}
    fig, axes = P.subplots(height=2.6)
    ax = axes[0, 0]
    with P.style():
        w = 0.8 / len(CONTROLLERS)
        for k, c in enumerate(CONTROLLERS):
            vals = []
            for name in SCENARIOS:
                r = by.get((name, c))
                ok = r is not None and r["status"] == "ok" and r["rms_error"] is not None
                vals.append(float(r["rms_error"]) if ok else math.nan)
            ax.bar(np.arange(len(SCENARIOS)) + (k - len(CONTROLLERS) / 2 + 0.5) * w, vals, w,
                   label=NAMES[c])
        ax.set_yscale("log")
        ax.set_xticks(range(len(SCENARIOS)), [SHORT[s] for s in SCENARIOS])
        ax.set_ylabel("RMS error over [2 s, end] [rad]")
        P.place_legend(ax, ncols=2)
        path = P.save(fig, folder / "arms_rms.png")
        plt.close(fig)
    return [path]


def render(n: dict[str, Any], rel: Sequence[str]) -> dict[str, str]:
    return {"data": D.data(n), "claims": claims_block(n), "table": table_block(n),
            "twin": twin_block(n),
            "figures": figures_block(n, rel)}


def write_docs(doc: Path | str, res: dict[str, Any]) -> list[Path]:
    """Write docs/ARMS.md's generated blocks (and its figure) from a study's result."""
    return write_study(D, doc, TITLE, numbers(res), draw, render)
