"""``fadi-mj report``: run the paper's cases and write ``docs/REPRODUCTION.md`` with a table
"claim / what this code measures / verdict" for every claim of Section V, and figures that
mirror the paper's figures 1-16 (matplotlib, the ``[plots]`` extra).

The numbers are computed by :func:`measure` (no plotting) and embedded in the report as JSON,
so a test can recompute them and check that the committed report is current.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..domains.arm.analysis import voltage_summary
from ..results import SimulationResult, summary_metrics
from ..runner import run_scenario
from ..scenario import load

#: The runs of the report: key -> (scenario, overrides).
RUNS: dict[str, tuple[str, list[str]]] = {
    "ex1_fadi": ("numerical", []),
    "ex1_abb": ("numerical", ["controller.kind=abb"]),
    "ex1_abb_virtual": ("numerical", ["controller.kind=abb", "controller.reading=virtual"]),
    "ex1_noise_fadi": ("numerical_noise", []),
    "ex1_noise_abb": ("numerical_noise", ["controller.kind=abb"]),
    "ex2_fadi": ("arm_as_printed", []),
    "ex2_abb": ("arm_as_printed", ["controller.kind=abb"]),
    "ex2_dawson_fadi": ("arm_dawson", []),
    # omega against no compensator and against clamp anti-windup (not in the paper)
    "ex2_no_omega": ("arm_as_printed", ["controller.omega=false"]),
    "ex2_dawson_no_omega": ("arm_dawson", ["controller.omega=false"]),
    "ex2_dawson_clamp": ("arm_dawson", ["controller.antiwindup=clamp"]),
}
#: The start-up transients, at a converged step: key -> (scenario, overrides). Their peak
#: input, its last saturated sample and its largest value after 0.1 s.
TRANSIENTS: dict[str, tuple[str, list[str]]] = {
    "ex1_fadi": ("numerical", ["plant.dt=1e-6", "horizon=0.2"]),
    "ex1_abb": ("numerical", ["plant.dt=1e-6", "horizon=0.2", "controller.kind=abb"]),
    "ex1_abb_virtual": ("numerical", ["plant.dt=1e-6", "horizon=0.2", "controller.kind=abb",
                                      "controller.reading=virtual"]),
    "ex2_fadi": ("arm_as_printed", ["plant.dt=1e-5", "horizon=2"]),
}
#: Samples kept per run for the figures.
FIGURE_POINTS = 4000


#: A settling time counts only when the signal then stays within its band this long [s]
#: (or a tenth of the run, if shorter); a last brief dip into the band is "never".
SETTLE_HOLD = 1.0


def _settle_time(t: np.ndarray, err: np.ndarray, tol: float) -> float | None:
    """First time [s] after which |err| stays below ``tol`` to the end of the run.

    None ("never") if it does not, or if what is left of the run after it is shorter than
    ``SETTLE_HOLD`` (a tenth of the run, if shorter): an oscillating error that happens to be
    inside the band at the last few samples has not settled."""
    above = np.nonzero(np.abs(err) >= tol)[0]
    if above.size == 0:
        return float(t[0])
    if above[-1] == t.size - 1:
        return None
    settled = float(t[above[-1] + 1])
    hold = min(SETTLE_HOLD, 0.1 * float(t[-1] - t[0]))
    return settled if float(t[-1]) - settled >= hold else None


def _metrics(res: SimulationResult) -> dict[str, Any]:
    """The summary plus what the claims need: settling and observer convergence times."""
    s = summary_metrics(res)
    t = res.t[:, 0]
    err = res.x[:, 0] - res.y_ref[:, 0]
    w = t >= 2.0
    s["settle_time_0p05"] = _settle_time(t, err, 0.05)
    s["error_std_after_2s"] = float(np.std(err[w])) if np.any(w) else None
    s["error_mean_after_2s"] = float(np.mean(err[w])) if np.any(w) else None
    s["max_abs_x"] = [float(v) for v in np.max(np.abs(res.x), axis=0)]
    s["x1_range_after_2s"] = ([float(np.min(res.x[w, 0])), float(np.max(res.x[w, 0]))]
                              if np.any(w) else None)
    s["x1_min_after_2s_t"] = float(t[w][np.argmin(res.x[w, 0])]) if np.any(w) else None
    late = t >= 5.0  # past the climb of ABB's virtual reading
    s["x1_range_after_5s"] = ([float(np.min(res.x[late, 0])), float(np.max(res.x[late, 0]))]
                              if np.any(late) else None)
    s["dt"] = float(res.meta["dt"])
    after = t > 0.1
    s["max_abs_u_after_0p1s"] = (float(np.max(np.abs(res.u[after, 0]))) if np.any(after)
                                 else None)
    s["disturbance_rms"] = [float(v) for v in np.sqrt(np.mean(res.d[w] ** 2, axis=0))]
    d_hat = res.d_hat
    conv = []
    for i in range(res.n):
        if np.all(np.isnan(d_hat[:, i])):
            conv.append(None)
            continue
        scale = max(1.0, float(np.max(np.abs(res.d[:, i]))))
        conv.append(_settle_time(t, d_hat[:, i] - res.d[:, i], 0.05 * scale))
    s["observer_settle_time"] = conv  # |z^i_1 - d_i| < 5 % of max(1, max |d_i|) from then on
    s["wall_time_s"] = None  # machine-dependent: kept out of the committed report
    s.pop("setup_time_s", None)  # (the compile or load of the loop) likewise
    return s


def _transient(res: SimulationResult) -> dict[str, Any]:
    """Peak raw |u|, the time of its last sample at or beyond M, its peak over (0.1 s, the
    end of this short run] (``horizon``)."""
    t, u = res.t[:, 0], np.abs(res.u[:, 0])
    M = float(res.meta["M"])
    sat = np.nonzero(u >= M)[0]
    late = t > 0.1
    return {"dt": float(res.meta["dt"]), "horizon": float(t[-1]), "max_abs_u": float(u.max()),
            "t_at_max": float(t[int(np.argmax(u))]),
            "last_saturated_t": float(t[sat[-1]]) if sat.size else None,
            "max_abs_u_after_0p1s": float(u[late].max()) if np.any(late) else None}


def _decimate(res: SimulationResult) -> dict[str, np.ndarray]:
    every = max(1, res.t.shape[0] // FIGURE_POINTS)
    out = {k: v[::every].copy() for k, v in res.arrays().items()}
    out["z_labels"] = np.array(res.z_labels)
    return out


def _run(name: str, sets: list[str]) -> SimulationResult:
    """One case; an interrupt inside it (the runner keeps the partial run) ends the report."""
    res = run_scenario(load(name, sets))
    if res.meta.get("status") == "interrupted":
        raise KeyboardInterrupt
    return res


def measure(keep_traces: bool = False,
            progress: Callable[[str, int, int], None] | None = None
            ) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """Run every case of :data:`RUNS` and :data:`TRANSIENTS`; returns (numbers, decimated
    traces for the figures). ``progress(label, done, total)`` is called before each run."""
    from . import report_mimo

    numbers: dict[str, Any] = {"runs": {}}
    traces: dict[str, dict[str, Any]] = {}
    total = len(RUNS) + len(TRANSIENTS) + 1 + report_mimo.steps()
    say = progress or (lambda label, k, n: None)
    for k, (key, (name, sets)) in enumerate(RUNS.items()):
        say(key, k, total)
        res = _run(name, sets)
        numbers["runs"][key] = {"scenario": name, "overrides": sets, **_metrics(res)}
        if keep_traces:
            traces[key] = _decimate(res)
        del res
    numbers["transients"] = {}
    for k, (key, (name, sets)) in enumerate(TRANSIENTS.items()):
        say(f"{key} (converged step)", len(RUNS) + k, total)
        numbers["transients"][key] = _transient(_run(name, sets))
    say("ex2_d3 (d3 at dt/4)", total - 1, total)
    numbers["discretization"] = {"observer": load("numerical").observer.discretization,
                                 "controller": load("numerical").controller.discretization}
    numbers["voltage"] = {n: voltage_summary(load(n)) for n in ("arm_as_printed", "arm_dawson")}
    numbers["ex2_d3"] = _d3_study()
    mimo_traces: dict[str, Any] = {}
    numbers["mimo"] = report_mimo.measure(mimo_traces if keep_traces else None, progress,
                                          len(RUNS) + len(TRANSIENTS) + 1, total)
    if keep_traces:
        traces["mimo"] = mimo_traces
    return numbers, traces


def _d3_study() -> dict[str, float]:
    """Why d_3 is estimated poorly: the top gain against the rate bound, and the step."""
    from .. import expr
    from ..core.ftdo import levant_gains

    sc = load("arm_as_printed")
    lam = levant_gains(sc.observer.c[2], sc.observer.L[2])
    rate = expr.time_derivative(sc.disturbance_exprs[2].tree)
    t = np.linspace(0.0, 2 * math.pi / 35.0, 2001)
    max_rate = float(max(abs(expr.evaluate(rate, float(ti))) for ti in t))
    fine = run_scenario(load("arm_as_printed", ["plant.kind=analytic", "horizon=4",
                                                "plant.dt=2.5e-5"]))
    return {"lambda_top": float(lam[-1]), "max_rate": max_rate,
            "rms_error_at_quarter_dt": float(summary_metrics(fine)["observer_rms_error"][2])}


def _f(v: Any, digits: int = 3) -> str:
    if v is None:
        return "never"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


def _times(values: list[float | None], names: list[str]) -> str:
    """``t = 0.816 s (d1), 0.243 s (d2), never (d3)``."""
    parts = [("never" if v is None else f"{v:.3g} s") + f" ({nm})"
             for v, nm in zip(values, names, strict=True)]
    return "t = " + ", ".join(parts)


def claims(n: dict[str, Any]) -> list[tuple[str, str, str]]:
    """(claim in the paper, what this code measures, verdict) for every claim of Section V.

    Every verdict begins with ``holds``, ``partly holds`` or ``does not hold``, then the number
    it rests on."""
    r = n["runs"]
    tr = n["transients"]
    f1, a1, av1 = r["ex1_fadi"], r["ex1_abb"], r["ex1_abb_virtual"]
    fn, an = r["ex1_noise_fadi"], r["ex1_noise_abb"]
    f2, a2, d2 = r["ex2_fadi"], r["ex2_abb"], r["ex2_dawson_fadi"]
    vp, vd = n["voltage"]["arm_as_printed"], n["voltage"]["arm_dawson"]
    out = []
    e1 = f1["abs_error_at"]
    out.append((
        "Ex. 1 (Fig. 1): under FADI the output converges to the origin within 1 s",
        f"abs(e) = {_f(e1['1'])} at 1 s (from 10), {_f(e1['2'])} at 2 s, {_f(e1['5'])} at 5 s; "
        f"abs(e) < 0.05 from t = {_f(f1['settle_time_0p05'])} s on",
        f"does not hold: abs(e) is still {_f(e1['1'], 2)} at 1 s; it converges, below 0.05 from "
        f"{_f(f1['settle_time_0p05'], 3)} s" if (e1["1"] or 0) > 0.05 else
        f"holds: abs(e) = {_f(e1['1'])} at 1 s"))
    lo, hi = av1["x1_range_after_5s"]
    out.append((
        "Ex. 1 (Fig. 1): ABB causes a large tracking error and the output vibrates permanently",
        f"measured reading: error over [2, 10] s {_f(a1['error_mean_after_2s'])} on average, "
        f"std {_f(a1['error_std_after_2s'])}; virtual reading: after 5 s x1 swings between "
        f"{_f(lo)} and {_f(hi)} (it is still climbing before: x1 = "
        f"{_f(av1['x1_range_after_2s'][0])} at t = {_f(av1['x1_min_after_2s_t'])} s), RMS "
        f"{_f(av1['rms_error'])}",
        f"holds with either reading (RMS {_f(a1['rms_error'], 3)} and {_f(av1['rms_error'], 3)}); "
        f"the paper's visibly vibrating output fits the virtual reading (x1 between "
        f"{_f(lo, 2)} and {_f(hi, 2)} after 5 s) better than the measured one (std "
        f"{_f(a1['error_std_after_2s'], 2)})"))
    st = f1["observer_settle_time"]
    out.append((
        "Ex. 1 (Figs. 1-4): the FTDOs estimate states and disturbances accurately and timely",
        f"RMS(z^i_1 - d_i) over t >= 1 s: {_f(f1['observer_rms_error'][0])}, "
        f"{_f(f1['observer_rms_error'][1])}; within 5 % of max(1, max abs(d_i)) from "
        f"{_times(st, ['d1', 'd2'])} on",
        f"holds: RMS errors {_f(f1['observer_rms_error'][0], 2)} and "
        f"{_f(f1['observer_rms_error'][1], 2)} against disturbances of RMS "
        f"{_f(f1['disturbance_rms'][0], 3)} and {_f(f1['disturbance_rms'][1], 3)}"))
    ta, tv = tr["ex1_abb"], tr["ex1_abb_virtual"]
    out.append((
        "Ex. 1 (Fig. 5): the ABB input amplitude is almost 600",
        f"peak abs(u) (unsaturated plant) at a converged step (dt = {_f(ta['dt'])} s): "
        f"{_f(ta['max_abs_u'])} in the measured reading, {_f(tv['max_abs_u'])} in the virtual "
        f"one; at the shipped dt = 1e-5 s: {_f(a1['max_abs_u'])} and {_f(av1['max_abs_u'])}",
        f"partly holds: the virtual reading's peak {_f(tv['max_abs_u'], 3)} is near 600, the "
        f"measured one's {_f(ta['max_abs_u'], 3)} is not"))
    tf = tr["ex1_fadi"]
    out.append((
        "Ex. 1 (Fig. 6): the FADI input is restricted within the desired region (M = 10)",
        f"applied: max abs(sat u) = {_f(f1['max_abs_u_applied'])}; the raw u (the controller's "
        f"state) is a start-up transient: at dt = {_f(tf['dt'])} s it peaks at "
        f"{_f(tf['max_abs_u'])} at t = {_f(tf['t_at_max'])} s, is beyond M last at t = "
        f"{_f(tf['last_saturated_t'])} s and within {_f(tf['max_abs_u_after_0p1s'])} over "
        f"(0.1, {_f(tf['horizon'])}] s of that run; over the shipped {_f(f1['t_end'])} s run "
        f"(dt = {_f(f1['dt'])} s) abs(u) after 0.1 s peaks at "
        f"{_f(f1['max_abs_u_after_0p1s'])}; "
        f"saturated {100 * f1['saturated_fraction']:.2f} % of the run",
        f"holds for the applied input (within {_f(f1['max_abs_u_applied'])}); the raw u leaves "
        f"the region only in the first {1e3 * (tf['last_saturated_t'] or 0):.3g} ms, not the "
        f"wind-up of arm_dawson"))
    out.append((
        "Ex. 1 (Figs. 7-8): with measurement noise FADI keeps its stabilization, ABB's states "
        "are visibly affected",
        f"FADI RMS error over [2, 10] s: {_f(fn['rms_error'])} with noise, "
        f"{_f(f1['rms_error'])} without; ABB {_f(an['rms_error'])} with, {_f(a1['rms_error'])} "
        f"without",
        (f"partly holds: FADI stays stable but regulates the measured x1, so the true output "
         f"sits at {_f(fn['error_mean_after_2s'], 2)} (the noise's mean offset 0.2) instead of "
         f"0; ABB's states change with the noise")
        if abs((fn["error_mean_after_2s"] or 0) + 0.2) < 0.05 else
        f"holds: RMS {_f(fn['rms_error'], 3)} with noise"))
    out.append((
        "Ex. 1 (Fig. 9): with noise the FADI input remains in the designated region",
        f"max abs(sat u) = {_f(fn['max_abs_u_applied'])}; raw {_f(fn['max_abs_u'])}",
        f"holds for the applied input (within {_f(fn['max_abs_u_applied'])})"))
    out.append((
        "Ex. 2 (Fig. 10): FADI tracks 1 + sin(pi t/2) more accurately than ABB",
        f"RMS error over [2, 20] s: FADI {_f(f2['rms_error'])} rad, ABB {_f(a2['rms_error'])} "
        f"rad (MuJoCo plant, printed D and N)",
        f"holds: {_f(f2['rms_error'], 3)} rad against {_f(a2['rms_error'], 3)} rad"
        if f2["rms_error"] < a2["rms_error"] else "does not hold"))
    out.append((
        "Ex. 2 (Figs. 11-12): x2 and x3 stay bounded under FADI (Theorem 1)",
        f"max abs(x2) = {_f(f2['max_abs_x'][1])} rad/s, max abs(x3) = {_f(f2['max_abs_x'][2])} A",
        f"holds: within {_f(f2['max_abs_x'][1], 3)} rad/s and {_f(f2['max_abs_x'][2], 3)} A"
        if f2["bounded"] else "does not hold"))
    oe, dr = f2["observer_rms_error"], f2["disturbance_rms"]
    out.append((
        "Ex. 2 (Figs. 10-15): the estimates of states and disturbances catch the signals "
        "immediately",
        "RMS(z^i_1 - d_i), t >= 1 s: " + ", ".join(_f(v) for v in oe) + "; within 5 % from "
        + _times(f2["observer_settle_time"], ["d1", "d2", "d3"]),
        f"partly holds: d1 and d2 are caught (RMS errors {_f(oe[0], 2)}, {_f(oe[1], 2)}; d2's "
        f"is MuJoCo's own term beside d2, the mount held over each step, which the observer "
        f"rightly includes); d3 = 0.5 cos 35t is not: its estimate's RMS error is "
        f"{100 * oe[2] / dr[2]:.0f} % of d3's RMS, and the paper's top gain lambda^3_1 = "
        f"{_f(n['ex2_d3']['lambda_top'])} is below max abs(dd3/dt) = "
        f"{_f(n['ex2_d3']['max_rate'])}, which the exact differentiator needs it to exceed "
        f"(error {_f(n['ex2_d3']['rms_error_at_quarter_dt'])} at dt/4)"))
    t2 = tr["ex2_fadi"]
    out.append((
        "Ex. 2 (Fig. 16): the transient amplitude of the FADI input keeps in the required region",
        f"applied max abs(V) = {_f(f2['max_abs_u_applied'])} V; raw u up to "
        f"{_f(f2['max_abs_u'])} V (at dt = {_f(t2['dt'])} s: {_f(t2['max_abs_u'])} V at t = "
        f"{_f(t2['t_at_max'])} s); saturated {100 * f2['saturated_fraction']:.1f} % of the run",
        f"holds for the applied input (within {_f(f2['max_abs_u_applied'])} V); the raw u "
        f"leaves the region, up to {_f(t2['max_abs_u'], 3)} V"))
    out.append((
        "Ex. 2 constants (below eq. 50): D and N as printed",
        f"printed D, N are dimensionally inconsistent; with Dawson's consistent constants a "
        f"perfect tracker needs up to {_f(vd['max_abs_V'])} V (above M "
        f"{100 * vd['fraction_above_M']:.0f} % of the time) against {_f(vp['max_abs_V'])} V "
        f"printed; FADI then tracks with RMS {_f(d2['rms_error'])} rad, saturated "
        f"{100 * d2['saturated_fraction']:.0f} % of the run",
        f"does not hold: the paper's result depends on its misprint (RMS "
        f"{_f(d2['rms_error'], 3)} rad with the consistent constants)"))
    wo, dwo, dcl = r["ex2_no_omega"], r["ex2_dawson_no_omega"], r["ex2_dawson_clamp"]
    helps = d2["rms_error"] < dwo["rms_error"] and f2["rms_error"] < wo["rms_error"]
    out.append((
        "Section III (Step n, eqs. 28-32): the extra variable omega attenuates the effect of the "
        "actuator saturation",
        f"arm_dawson (saturated {100 * d2['saturated_fraction']:.0f} % of the run): RMS error "
        f"{_f(d2['rms_error'])} rad with omega, {_f(dwo['rms_error'])} rad without; raw u up to "
        f"{_f(d2['max_abs_u'])} V with, {_f(dwo['max_abs_u'])} V without; clamp anti-windup "
        f"(not in the paper): RMS {_f(dcl['rms_error'])} rad, u within {_f(dcl['max_abs_u'])} V. "
        f"arm_as_printed: {_f(f2['rms_error'])} rad with omega, {_f(wo['rms_error'])} without",
        "holds" if helps else
        f"does not hold here: with omega the RMS error is {_f(d2['rms_error'], 3)} rad against "
        f"{_f(dwo['rms_error'], 3)} without, and u winds up further (once omega converges, Q_n "
        f"reads fh_n at sat(u), so u integrates the error); clamp bounds u at the tracking of "
        f"the loop without omega"))
    return out


FIGURES = {
    1: ("Fig. 1: x1 and z^1_0 (FADI), x1 (ABB)", "ex1"),
    2: ("Fig. 2: x2 and its estimate z^2_0", "ex1"),
    3: ("Fig. 3: d1 and its estimate z^1_1", "ex1"),
    4: ("Fig. 4: d2 and its estimate z^2_1", "ex1"),
    5: ("Fig. 5: ABB input (no saturation)", "ex1"),
    6: ("Fig. 6: FADI input (raw u and sat u)", "ex1"),
    7: ("Fig. 7: x1 with and without measurement noise", "ex1"),
    8: ("Fig. 8: x2 with and without measurement noise", "ex1"),
    9: ("Fig. 9: FADI input with measurement noise", "ex1"),
    10: ("Fig. 10: x1, y_r and z^1_0 (FADI), x1 (ABB)", "ex2"),
    11: ("Fig. 11: x2 and its estimate z^2_0", "ex2"),
    12: ("Fig. 12: x3 and its estimate z^3_0", "ex2"),
    13: ("Fig. 13: d1 and its estimate z^1_1", "ex2"),
    14: ("Fig. 14: d2 and its estimate z^2_1", "ex2"),
    15: ("Fig. 15: d3 and its estimate z^3_1", "ex2"),
    16: ("Fig. 16: control inputs, FADI and ABB", "ex2"),
}


def _z(tr: dict[str, Any], name: str) -> np.ndarray:
    labels = list(tr["z_labels"])
    return tr["z"][:, labels.index(name)]


#: Formats ``fadi-mj report --format`` writes the figures in.
FIGURE_FORMATS = ("png", "svg", "pdf")


def mathtext(text: str) -> str:
    """A figure label in matplotlib's mathtext: ``z^1_0`` -> $z^{1}_{0}$, ``x1`` -> $x_{1}$,
    ``d3`` -> $d_{3}$, ``y_r`` -> $y_r$, ``sat(u)`` -> sat($u$), ``u`` alone -> $u$."""
    text = re.sub(r"\bz\^(\d+)_(\d+)", r"$z^{\1}_{\2}$", text)
    text = re.sub(r"\b([xd])(\d+)\b", r"$\1_{\2}$", text)
    text = re.sub(r"\by_r\b", r"$y_r$", text)
    text = re.sub(r"(?<![\w$])u(?![\w$])", r"$u$", text)
    text = text.replace("dtheta/dt", r"$\dot\theta$")
    text = re.sub(r"(?<!\\)theta", r"$\\theta$", text)  # not the one inside \dot\theta
    return text.replace("$$", "")


#: Fig. 15: the window [s] of the envelope of d3 = 0.5 cos 35t (over one period, 0.18 s, so
#: that each window holds a crest and a trough), and the span of its zoom [s].
D3_WINDOW = 0.25
D3_ZOOM = (10.0, 10.5)
#: Fig. 16: the range of its voltage axis [V] (ABB's input stays within; FADI's raw u leaves
#: it at start-up, marked).
VOLTAGE_AXIS = (-60.0, 60.0)


def figures(traces: dict[str, dict[str, Any]], folder: Path, fmt: str = "png",
            dpi: int = 300, numbers: dict[str, Any] | None = None) -> list[Path]:
    """Figures mirroring the paper's figures 1-16 (and 17-18 with ``numbers``), as
    ``fig01.<fmt>`` ... in ``folder``.

    Each is one journal column wide (:mod:`fadi_mj.plotting`: 3.5 in, 8 pt text, TrueType
    fonts, PNG at ``dpi``). Labels are mathtext with units; a legend sits inside the axes
    where it hides no data, else below them; a signal that leaves its axis range is marked at
    the edge (▲ above, ▼ below, said in its legend entry). Fig. 15 (d3 = 0.5 cos 35t over
    20 s, which no column can draw stroke by stroke) shows its envelope over the run and,
    below, a zoom of half a second.

    Parameters
    ----------
    traces : dict
        :func:`measure`'s decimated traces.
    folder : Path
        Where the figures go (made if missing).
    fmt : {"png", "svg", "pdf"}
    dpi : int
        Resolution of a PNG [dots per inch].
    numbers : dict, optional
        :func:`measure`'s numbers: with its ``mimo`` part, figures 17 and 18 too.

    Returns
    -------
    list of Path
        The files written.
    """
    from .. import plotting as P

    plt = P.pyplot()
    import matplotlib

    matplotlib.use("Agg")
    from . import report_mimo

    if fmt not in FIGURE_FORMATS:
        raise ValueError(f"format: expected one of {', '.join(FIGURE_FORMATS)}, got {fmt!r}")
    folder.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    F, A = traces["ex1_fadi"], traces["ex1_abb"]
    FN, AN = traces["ex1_noise_fadi"], traces["ex1_noise_abb"]
    F2, A2 = traces["ex2_fadi"], traces["ex2_abb"]

    def t(tr: dict[str, Any]) -> np.ndarray:
        return tr["t"][:, 0]

    def save(fig: Any, num: int) -> Path:
        """Write (no timestamps or versions in the file: figures are reproducible) and close
        figure ``num``."""
        path = P.save(fig, folder / f"fig{num:02d}.{fmt}", fmt=fmt, dpi=dpi)
        plt.close(fig)
        return path

    def draw(ax: Any, series: list[tuple[np.ndarray, np.ndarray, str, str]],
             ylim: tuple[float, float] | None) -> None:
        """The series into ``ax``, each marked where it leaves ``ylim``."""
        for x, y, label, style in series:
            line, = ax.plot(x, y, style)
            marks = P.mark_beyond(ax, x, y, *ylim, line.get_color()) if ylim else ""
            line.set_label(P.beyond_label(mathtext(label), marks))
        if ylim:
            ax.set_ylim(*ylim)
        ax.grid(True)

    def plot(num: int, series: list[tuple[np.ndarray, np.ndarray, str, str]], ylabel: str,
             ylim: tuple[float, float] | None = None) -> None:
        with P.style():
            fig, axes = P.subplots()
            ax = axes[0, 0]
            draw(ax, series, ylim)
            ax.set_xlabel("$t$ [s]")
            ax.set_ylabel(mathtext(ylabel))
            ax.set_title(mathtext(FIGURES[num][0]))
            P.place_legend(ax)
        paths.append(save(fig, num))

    plot(1, [(t(F), F["x"][:, 0], "x1 (FADI)", "-"), (t(F), _z(F, "z1_0"), "z^1_0", "--"),
             (t(A), A["x"][:, 0], "x1 (ABB)", ":")], "x1")
    plot(2, [(t(F), F["x"][:, 1], "x2 (FADI)", "-"), (t(F), _z(F, "z2_0"), "z^2_0", "--")],
         "x2")
    plot(3, [(t(F), F["d"][:, 0], "d1", "-"), (t(F), _z(F, "z1_1"), "z^1_1", "--")], "d1")
    plot(4, [(t(F), F["d"][:, 1], "d2", "-"), (t(F), _z(F, "z2_1"), "z^2_1", "--")], "d2")
    plot(5, [(t(A), A["u"][:, 0], "u (ABB)", "-")], "u")
    plot(6, [(t(F), F["u"][:, 0], "raw u (FADI)", "-"),
             (t(F), F["u_applied"][:, 0], "sat(u)", "-")], "u", (-30, 30))
    noise = "with measurement noise"
    for num, i in ((7, 0), (8, 1)):
        plot(num, [(t(F), F["x"][:, i], "FADI", "-"), (t(FN), FN["x"][:, i], f"FADI {noise}", "--"),
                   (t(A), A["x"][:, i], "ABB", ":"), (t(AN), AN["x"][:, i], f"ABB {noise}", "-.")],
             f"x{i + 1}")
    plot(9, [(t(FN), FN["u"][:, 0], "raw u", "-"), (t(FN), FN["u_applied"][:, 0], "sat(u)", "-")],
         "u", (-30, 30))
    plot(10, [(t(F2), F2["y_ref"][:, 0], "y_r", "k-"), (t(F2), F2["x"][:, 0], "x1 (FADI)", "-"),
              (t(F2), _z(F2, "z1_0"), "z^1_0", "--"), (t(A2), A2["x"][:, 0], "x1 (ABB)", ":")],
         "angle theta [rad]", (-1, 4))
    plot(11, [(t(F2), F2["x"][:, 1], "x2 (FADI)", "-"), (t(F2), _z(F2, "z2_0"), "z^2_0", "--")],
         "rate dtheta/dt [rad/s]")
    plot(12, [(t(F2), F2["x"][:, 2], "x3 (FADI)", "-"), (t(F2), _z(F2, "z3_0"), "z^3_0", "--")],
         "current $I$ [A]")
    for num, i, unit in ((13, 0, "rad/s"), (14, 1, "rad/s$^2$")):
        plot(num, [(t(F2), F2["d"][:, i], f"d{i + 1}", "-"),
                   (t(F2), _z(F2, f"z{i + 1}_1"), f"z^{i + 1}_1", "--")], f"d{i + 1} [{unit}]")
    paths.append(_fig15(F2, t(F2), P, plt, folder, fmt, dpi))
    plot(16, [(t(F2), F2["u_applied"][:, 0], "FADI sat(u)", "-"),
              (t(F2), F2["u"][:, 0], "FADI raw u", "--"), (t(A2), A2["u"][:, 0], "ABB u", ":")],
         "terminal voltage $V$ [V]", VOLTAGE_AXIS)

    def plot_axes(num: int, fill: Callable[[Any], None], rows: int = 1) -> Path:
        """One figure of the multi-input section, in the style of the others: ``fill(axes)``
        draws into its ``rows`` axes (a 1D array) and places their legends."""
        with P.style():
            fig, axes = P.subplots(rows, 1, sharex=True,
                                   height=P.HEIGHTS["column"] + 1.2 * (rows - 1))
            for ax in axes[:, 0]:
                ax.grid(True)
            fill(axes[:, 0])
            axes[0, 0].set_title(report_mimo.FIGURES[num])
        return save(fig, num)

    if numbers and "mimo" in numbers and "mimo" in traces:
        paths += report_mimo.figures(numbers["mimo"], traces["mimo"], plot_axes, folder, fmt)
    return sorted(paths)


def _fig15(tr: dict[str, Any], t: np.ndarray, P: Any, plt: Any, folder: Path, fmt: str,
           dpi: int) -> Path:
    """Fig. 15: d3 = 0.5 cos 35t and its estimate z^3_1 over the run as their envelopes (the
    range of each window of :data:`D3_WINDOW` s: every sample lies inside its band) and
    the estimate's error likewise; below, a zoom of :data:`D3_ZOOM` that draws both
    stroke by stroke. Nothing is inset over data."""
    d3, z3 = tr["d"][:, 2], _z(tr, "z3_1")
    with P.style():
        fig, axes = P.subplots(2, 1, height=3.4)
        top, zoom = axes[:, 0]
        for y, label, color, alpha in ((d3, "$d_3$", "C0", 0.35),
                                       (z3 - d3, "error $z^{3}_{1} - d_3$", "C3", 0.6)):
            edges, lo, hi = P.envelope(t, y, D3_WINDOW)
            top.fill_between(edges, np.r_[lo, lo[-1]], np.r_[hi, hi[-1]], step="post",
                             color=color, alpha=alpha, linewidth=0, label=label)
        edges, lo, hi = P.envelope(t, z3, D3_WINDOW)
        for k, side in enumerate((lo, hi)):
            top.step(edges, np.r_[side, side[-1]], where="post", color="C1", linestyle="--",
                     linewidth=0.8, label="$z^{3}_{1}$" if k == 0 else "_range")
        top.axvspan(*D3_ZOOM, color="0.5", alpha=0.25, linewidth=0)
        top.set_title(mathtext(FIGURES[15][0]))
        top.set_xlabel(f"$t$ [s] (each band: the range over {D3_WINDOW:g} s)")
        top.set_ylabel("$d_3$ [A/s]")
        w = (t >= D3_ZOOM[0]) & (t <= D3_ZOOM[1])
        zoom.plot(t[w], d3[w], "-", color="C0", label="$d_3$")
        zoom.plot(t[w], z3[w], "--", color="C1", label="$z^{3}_{1}$")
        zoom.set_xlim(*D3_ZOOM)
        zoom.set_xlabel(f"$t$ [s] (zoom: the shaded {D3_ZOOM[1] - D3_ZOOM[0]:g} s above)")
        zoom.set_ylabel("$d_3$ [A/s]")
        for ax in (top, zoom):
            ax.grid(True)
            P.place_legend(ax, ncols=3)
    path = P.save(fig, folder / f"fig15.{fmt}", fmt=fmt, dpi=dpi)
    plt.close(fig)
    return path


DATA_START = "<!-- report-data"
DATA_END = "report-data -->"


def render(numbers: dict[str, Any], figure_paths: list[Path], out: Path) -> str:
    """The Markdown of the report."""
    lines = [
        "# Does the paper hold? Yang & Pei (2020), Section V, reproduced",
        "",
        "Generated by `fadi-mj report` from the shipped scenarios (`numerical`, "
        "`numerical_noise`, `arm_as_printed`, `arm_dawson`, each with FADI and ABB); do not edit "
        "by hand. Example 1 runs on the analytic plant at dt = 1e-5 s, example 2 on MuJoCo at "
        "dt = 1e-4 s (RK4, kinematic mount); start-up transients are also run at a converged "
        f"step (1e-6 s and 1e-5 s), as each row says. Observers: "
        f"`{numbers['discretization']['observer']}`, controller: "
        f"`{numbers['discretization']['controller']}` (docs/ALGORITHM.md). A test recomputes "
        "every number below and fails when this file is stale.",
        "",
        "| claim in the paper | what this code measures | verdict |",
        "|---|---|---|",
    ]
    for c, m, v in claims(numbers):
        lines.append(f"| {c} | {m} | {v} |")
    if "mimo" in numbers:
        from . import report_mimo

        lines += ["", "## Beyond the paper: multi-input", "",
                  "The paper's law is single-input (Remark 6). The two-link arm of docs/MIMO.md "
                  f"(two motors, 12 V each), {report_mimo.HORIZON:g} s runs on the analytic "
                  "plant unless said, errors RMS over [2 s, end] per joint (q1 / q2): coupled "
                  "and decentralized FADI and their ABB counterparts. These are this project's "
                  "own questions, not the paper's claims.", "",
                  "| question | what this code measures | verdict |", "|---|---|---|"]
        for c, m, v in report_mimo.claims(numbers["mimo"]):
            lines.append(f"| {c} | {m} | {v} |")
    lines += ["", "## Figures", ""]
    for p in figure_paths:
        rel = p.relative_to(out.parent) if p.is_relative_to(out.parent) else p
        num = int(p.stem[3:])
        from . import report_mimo

        title = FIGURES[num][0] if num in FIGURES else report_mimo.FIGURES[num]
        lines.append(f"![{title}]({rel.as_posix()})")
        lines.append("")
    lines += ["## Numbers", "", "Every run's summary (`summary.json` fields plus settling "
              "times); machine-readable:", "", DATA_START,
              json.dumps(numbers, indent=1, sort_keys=True), DATA_END, ""]
    return "\n".join(lines)


def read_numbers(path: Path) -> dict[str, Any]:
    """The numbers embedded in a written report."""
    text = path.read_text()
    return json.loads(text.split(DATA_START, 1)[1].split(DATA_END, 1)[0])


def write_report(out: Path, with_figures: bool = True, fmt: str = "png", dpi: int = 300,
                 progress: Callable[[str, int, int], None] | None = None) -> dict[str, Any]:
    """Measure, draw (``fmt``: png, svg or pdf at ``dpi``) and write ``out``; returns the
    numbers. ``progress(label, done, total)`` is called before each run."""
    numbers, traces = measure(keep_traces=with_figures, progress=progress)
    paths = figures(traces, out.parent / "figures", fmt, dpi, numbers) if with_figures else []
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(render(numbers, paths, out))
    return numbers


def close_enough(a: Any, b: Any, rel: float = 1e-6, path: str = "") -> list[str]:
    """Paths where two nested number structures differ beyond ``rel``."""
    if isinstance(a, dict) and isinstance(b, dict):
        diffs = [f"{path}: keys {sorted(set(a) ^ set(b))}"] if set(a) != set(b) else []
        for k in set(a) & set(b):
            diffs += close_enough(a[k], b[k], rel, f"{path}.{k}")
        return diffs
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: lengths {len(a)} != {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b, strict=True))
                for d in close_enough(x, y, rel, f"{path}[{i}]")]
    if isinstance(a, float) and isinstance(b, (int, float)) and not isinstance(b, bool):
        if math.isclose(a, b, rel_tol=rel, abs_tol=1e-12):
            return []
        return [f"{path}: {a!r} != {b!r}"]
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]
