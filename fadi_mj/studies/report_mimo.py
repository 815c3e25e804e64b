"""The report's section "Beyond the paper: multi-input" (docs/MIMO.md): the two-link arm under
coupled and decentralized FADI and their ABB counterparts, on both plants, with a payload
sweep; claim / measured / verdict, as for the paper's claims."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..results import SimulationResult
from ..runner import run_scenario
from ..scenario import load

#: Simulated time of every case [s]; the errors are RMS over [RMS_FROM, HORIZON].
HORIZON = 10.0
RMS_FROM = 2.0
#: Tracking counts as lost above this worst-joint RMS error [rad] (output.tracking_tolerance's
#: default: 10 % of the 1 rad scale of the references).
LOST = 0.1
#: The designs: (system.nominal, controller.coupling, controller.kind).
DESIGNS = {
    "coupled FADI": ("coupled", "jacobian", "fadi"),
    "decentralized FADI": ("decentralized", "none", "fadi"),
    "coupled ABB": ("coupled", "jacobian", "abb"),
}
#: observer.L of the case "track_decentralized_bound": the shipped 30 everywhere but joint 2's
#: rate channel (state 5), whose lumped coupling needs a larger bound (docs/MIMO.md).
BOUND_L = (30.0, 30.0, 30.0, 30.0, 100.0, 30.0)
#: The cases: key -> (scenario, design, extra overrides).
CASES: dict[str, tuple[str, str, dict[str, Any]]] = {
    "track_coupled": ("two_link_track", "coupled FADI", {"plant.kind": "analytic"}),
    "track_coupled_mujoco": ("two_link_track", "coupled FADI", {"plant.kind": "mujoco"}),
    "track_coupled_sign": ("two_link_track", "coupled FADI",
                           {"plant.kind": "analytic", "controller.coupling": "none"}),
    "track_decentralized": ("two_link_track", "decentralized FADI", {"plant.kind": "analytic"}),
    # the same with joint 2's rate observer bound L_5 raised from 30 to 100 (docs/MIMO.md)
    "track_decentralized_bound": ("two_link_track", "decentralized FADI",
                                  {"plant.kind": "analytic", "observer.L": list(BOUND_L)}),
    "track_abb": ("two_link_track", "coupled ABB", {"plant.kind": "analytic"}),
    "mismatch_coupled": ("two_link_payload_mismatch", "coupled FADI",
                         {"plant.kind": "analytic"}),
    "mismatch_decentralized": ("two_link_payload_mismatch", "decentralized FADI",
                               {"plant.kind": "analytic"}),
    "saturating_coupled": ("two_link_saturating", "coupled FADI", {"plant.kind": "analytic"}),
    "saturating_clamp": ("two_link_saturating", "coupled FADI",
                         {"plant.kind": "analytic", "controller.antiwindup": "clamp"}),
}
#: The payload masses of the sweep [kg] (the model keeps 0.1 kg).
PAYLOADS = (0.1, 0.25, 0.5, 1.0, 2.0, 4.0)
#: Every how many samples the coupling estimate is checked (0.002 s at dt = 1e-4 s).
EVERY = 20


def _overrides(design: str, extra: dict[str, Any]) -> dict[str, Any]:
    nominal, coupling, kind = DESIGNS[design]
    return {"horizon": HORIZON, "system.nominal": nominal, "controller.coupling": coupling,
            "controller.kind": kind, **extra}


def _errors(res: SimulationResult) -> np.ndarray:
    return res.x[:, res.output_columns] - res.y_ref


#: Stencil [s] of the second differences that measure the lumped term's sustained d'': 0.3 s
#: passes its variation at the references' 0.25-0.5 Hz and damps the faster bursts (the
#: observer's top state lags a burst only briefly, a sustained excess for as long as it lasts).
D2_STENCIL = 0.3


def coupling_estimate(res: SimulationResult, sc: Any, stencil: float = D2_STENCIL
                      ) -> tuple[list[float | None], list[float | None], list[float | None]]:
    """At the two rate channels, over t >= 1 s: the RMS [rad/s^2] of z^k_1 against the
    lumped disturbance it estimates, f_true,k(x, s) + d_k - f_nom,k(x, s) (the coupling the
    nominal model leaves out, the payload it does not know, and d_k), at the measured slots
    and the applied inputs; the RMS of that lumped term itself; and the fraction of the time
    its |d''| (second differences over ``stencil`` seconds, :data:`D2_STENCIL`: the
    sustained part) exceeds the observer's top gain lambda_2 = c_2 L, the most its estimate
    of d' moves per second (eq. 9's top term is lambda_r times a sign; the implicit
    discretization moves it by at most lambda_r dt a step, exactly that unless the step ends
    sliding). None without observers."""
    if res.z.shape[1] == 0:
        return [None, None], [None, None], [None, None]
    labels = list(res.meta["z_labels"])
    nom, true = sc.nominal.system, sc.true.system
    rows = np.arange(0, res.t.shape[0], EVERY)
    rows = rows[res.time[rows] >= 1.0]
    h = EVERY * float(res.meta["dt"])  # the rows' spacing [s]
    s = max(1, round(stencil / h))
    out, size, above = [], [], []
    for k in (1, 4):
        col = labels.index(f"z{k + 1}_1")
        err, lump = [], []
        for j in rows:
            x, v = res.x[j], res.u_applied[j]
            lumped = true.rhs(x, v)[k] + res.d[j, k] - nom.rhs(x, v)[k]
            err.append(res.z[j, col] - lumped)
            lump.append(lumped)
        out.append(float(np.sqrt(np.mean(np.square(err)))))
        size.append(float(np.sqrt(np.mean(np.square(lump)))))
        a = np.array(lump)
        d2 = np.abs(a[2 * s:] - 2 * a[s:-s] + a[:-2 * s]) / (s * h) ** 2
        above.append(float(np.mean(d2 > top_gain(sc, k))))
    return out, size, above


def replay_rate_observer(res: SimulationResult, sc: Any, k: int, L: float
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Channel ``k``'s observer replayed open loop: the run's measured x_k and the nominal
    f_k fed, in the loop's order, into a standalone order-2 observer (:class:`FTDOBank`,
    implicit, channel k's c) with bound ``L``. Returns its estimate of d_k at every sample
    and the lumped term f_true,k + d_k - f_nom,k it estimates. With the run's own L it
    reproduces the run's z^k_1 bit for bit (noise-free runs: the measured state is x)."""
    from ..core.ftdo import FTDOBank

    nom, true = sc.nominal.system, sc.true.system
    x, v, d, dt = res.x, res.u_applied, res.d, float(res.meta["dt"])
    c = [float(e) for e in sc.observer.c[k]]
    if len(c) != 3:
        raise ValueError(f"channel {k}: the replay is of an order-2 observer, got c = {c}")
    # channel 1 of a two-state chain has order 2, as the rate channel; channel 2 idles
    bank = FTDOBank(2, [c, [10.0, 1.0]], [L, 1.0], None, "implicit", chains=(2,))
    bank.state[:] = 0.0
    bank.state[0] = x[0, k]
    bank.memory.zs[:] = bank.state
    est = np.zeros(x.shape[0])
    for j in range(x.shape[0] - 1):  # f over the step: the input held, at both ends
        bank.update_implicit([x[j + 1, k], 0.0], [nom.rhs(x[j + 1], v[j])[k], 0.0],
                             [nom.rhs(x[j], v[j])[k], 0.0], dt)
        est[j + 1] = bank.state[1]
    lumped = np.array([true.rhs(x[j], v[j])[k] + d[j, k] - nom.rhs(x[j], v[j])[k]
                       for j in range(x.shape[0])])
    return est, lumped


def top_gain(sc: Any, k: int) -> float:
    """lambda_r = c_r L of channel k's observer [its unit per s^r] (docs/ALGORITHM.md)."""
    return float(sc.observer.c[k][-1]) * float(sc.observer.L[k])


def _case_numbers(res: SimulationResult, sc: Any) -> dict[str, Any]:
    e = _errors(res)
    keep = res.time >= RMS_FROM - 1e-12
    rms = np.sqrt(np.mean(e[keep] ** 2, axis=0))
    M = np.array(sc.nominal.system.limits)
    ce, lumped, above = coupling_estimate(res, sc)
    return {
        "status": res.meta["status"],
        "rms_error": [float(v) for v in rms],
        "max_abs_error": [float(v) for v in np.max(np.abs(e[keep]), axis=0)],
        "max_abs_u": [float(v) for v in np.max(np.abs(res.u), axis=0)],
        "saturated_fraction": [float(v) for v in np.mean(np.abs(res.u) >= M, axis=0)],
        "coupling_estimate_rms": ce,
        "lumped_rms": lumped,
        "lumped_d2_above_top_gain": above,
        "top_gain": [top_gain(sc, 1), top_gain(sc, 4)] if res.z.shape[1] else [None, None],
    }


def measure(traces: dict[str, Any] | None = None,
            progress: Callable[[str, int, int], None] | None = None,
            start: int = 0, total: int = 0) -> dict[str, Any]:
    """Every case of :data:`CASES` and the payload sweep; decimated traces of the tracking
    cases into ``traces`` (for :func:`figures`)."""
    say = progress or (lambda label, k, n: None)
    out: dict[str, Any] = {"cases": {}, "payload_sweep": {}}
    for k, (key, (name, design, extra)) in enumerate(CASES.items()):
        say(f"two-link: {key}", start + k, total)
        sc = load(name, _overrides(design, extra))
        res = run_scenario(sc)
        if res.meta.get("status") == "interrupted":
            raise KeyboardInterrupt
        out["cases"][key] = {"scenario": name, "design": design, "overrides": extra,
                             **_case_numbers(res, sc)}
        if traces is not None and key in ("track_coupled", "track_decentralized", "track_abb"):
            step = max(1, res.t.shape[0] // 4000)
            traces[key] = {"t": res.time[::step].copy(), "e": _errors(res)[::step].copy()}
    say("two-link: payload sweep", start + len(CASES), total)
    for design in DESIGNS:
        rows = []
        for mp in PAYLOADS:
            sc = load("two_link_track", _overrides(design, {"plant.kind": "analytic",
                                                            "plant.constants": {"mp": mp}}))
            res = run_scenario(sc)
            if res.meta.get("status") == "interrupted":
                raise KeyboardInterrupt
            e = _errors(res)
            keep = res.time >= RMS_FROM - 1e-12
            worst = (float(np.max(np.sqrt(np.mean(e[keep] ** 2, axis=0))))
                     if res.meta["status"] == "ok" else math.inf)
            rows.append({"mp": mp, "status": res.meta["status"], "worst_rms_error": worst})
        out["payload_sweep"][design] = rows
    return out


def steps() -> int:
    """Progress steps :func:`measure` reports."""
    return len(CASES) + 1


def _g(v: Any, digits: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, list):
        return " / ".join(_g(e, digits) for e in v)
    return f"{v:.{digits}g}"


def _last_tracked(rows: list[dict[str, Any]]) -> str:
    held = [r["mp"] for r in rows if r["status"] == "ok" and r["worst_rms_error"] <= LOST]
    lost = [r["mp"] for r in rows if not (r["status"] == "ok" and r["worst_rms_error"] <= LOST)]
    if not lost:
        return f"tracks every payload up to {max(PAYLOADS):g} kg"
    first = min(lost)
    return (f"tracks up to {max([m for m in held if m < first], default=0):g} kg, lost from "
            f"{first:g} kg")


def claims(n: dict[str, Any]) -> list[tuple[str, str, str]]:
    """(question, what this code measures, verdict) of the multi-input section."""
    c = n["cases"]
    tc, tm, ts = c["track_coupled"], c["track_coupled_mujoco"], c["track_coupled_sign"]
    td, ta, tb = c["track_decentralized"], c["track_abb"], c["track_decentralized_bound"]
    mc, md = c["mismatch_coupled"], c["mismatch_decentralized"]
    sc_, scl = c["saturating_coupled"], c["saturating_clamp"]
    out = []
    ok = max(tc["rms_error"]) < LOST and max(tc["max_abs_u"]) < 12.0
    out.append((
        "`two_link_track`: both joints track their sinusoids within the 12 V limits "
        "(coupled FADI)",
        f"RMS error (q1 / q2) {_g(tc['rms_error'])} rad over [2, 10] s, peak voltages "
        f"{_g(tc['max_abs_u'])} V, saturated {_g(tc['saturated_fraction'])} of the time",
        "holds" if ok else "does not hold"))
    gap = max(abs(a - b) for a, b in zip(tc["rms_error"], tm["rms_error"], strict=True))
    out.append((
        "MuJoCo and the analytic plant (RK4 of the six-state f) give the same tracking",
        f"RMS error on MuJoCo {_g(tm['rms_error'])} rad against {_g(tc['rms_error'])} "
        f"analytic: {gap:.2g} rad apart (the trajectories part by up to 5.6e-4 rad in the "
        f"start-up, two discretizations of the same arm; docs/MIMO.md)",
        "holds" if gap < 1e-4 else f"does not hold: {gap:.2g} rad apart"))
    better = td["rms_error"][1] > 1.2 * tc["rms_error"][1]
    gap_b = tb["rms_error"][1] / tc["rms_error"][1] - 1.0
    same_q1 = abs(td["rms_error"][0] - tc["rms_error"][0]) < 0.05 * tc["rms_error"][0]
    verdict = ("holds for the elbow (q2)" if better and same_q1 else "holds" if better
               else "does not hold: decentralized is as good")
    if better and abs(gap_b) < 0.05:
        verdict += (f" with the shipped observer bounds: with L_5 = {BOUND_L[4]:g} "
                    f"decentralized FADI tracks q2 within {100 * abs(gap_b):.2g} % of the "
                    "coupled model (docs/MIMO.md)")
    if better and same_q1:
        verdict += "; the shoulder (q1) is as good decentralized"
    out.append((
        "A nominal model with the coupling (M(q), Coriolis, gravity of both links) tracks "
        "better than a decentralized one",
        f"q2: {_g(tc['rms_error'][1])} rad coupled, {_g(td['rms_error'][1])} decentralized, "
        f"{_g(tb['rms_error'][1])} decentralized with joint 2's rate observer bound L_5 = "
        f"{BOUND_L[4]:g} instead of 30; q1: {_g(tc['rms_error'][0])}, "
        f"{_g(td['rms_error'][0])} and {_g(tb['rms_error'][0])}",
        verdict))
    rel = max(abs(a - b) / a for a, b in zip(tc["rms_error"], ts["rms_error"], strict=True))
    out.append((
        "The Jacobian (polar-factor) coupling of the fast states beats per-channel signs",
        f"RMS error {_g(tc['rms_error'])} rad with it, {_g(ts['rms_error'])} with sigma per "
        f"channel: {100 * rel:.2g} % apart",
        "does not hold here: no measurable difference (sigma = (1, 1) is stable for this "
        "M^-1 K, and the direction shapes only the fast O(eps) transient; docs/MIMO.md)"
        if rel < 0.01 else "holds"))
    ce, lump = td["coupling_estimate_rms"], td["lumped_rms"]
    rel_ce = [e / s for e, s in zip(ce, lump, strict=True)]
    rel_b = [e / s for e, s in zip(tb["coupling_estimate_rms"], tb["lumped_rms"],
                                   strict=True)]
    ab, abb = td["lumped_d2_above_top_gain"], tb["lumped_d2_above_top_gain"]
    out.append((
        "The FTDOs of the decentralized design estimate the coupling it leaves out",
        f"z^k_1 against the lumped f_true,k + d_k - f_nom,k at the rate channels (joints 1 / "
        f"2, t >= 1 s): RMS error {_g(ce)} rad/s^2 of a lumped term of RMS {_g(lump)} "
        f"decentralized; with L_5 = {BOUND_L[4]:g}: {_g(tb['coupling_estimate_rms'])} of "
        f"{_g(tb['lumped_rms'])}; coupled: {_g(tc['coupling_estimate_rms'])} of "
        f"{_g(tc['lumped_rms'])}. Time the lumped term's d'' (second differences over "
        f"{D2_STENCIL:g} s) exceeds the observer's top gain c_2 L (joints 1 / 2): "
        f"{_g([100 * v for v in ab], 2)} % decentralized (gains {_g(td['top_gain'])} "
        f"rad/s^4), {_g([100 * v for v in abb], 2)} % with L_5 = {BOUND_L[4]:g}",
        "holds" if max(rel_ce) < 0.1 else
        f"partly holds: joint 1's to {100 * rel_ce[0]:.2g} %, joint 2's only to "
        f"{100 * rel_ce[1]:.2g} % of its lumped term"
        + (f", whose d'' stays above the most the observer's estimate of d' can move per "
           f"second (its top gain) {100 * ab[1]:.2g} % of the time" if ab[1] > 0 else "")
        + f". With L_5 = {BOUND_L[4]:g} joint 2's is "
        + ("within" if rel_b[1] < 0.1 else "only to") + f" {100 * rel_b[1]:.2g} % and "
        f"joint 1's {100 * rel_b[0]:.2g} % (docs/MIMO.md)"
        if rel_ce[0] < 0.1 else "does not hold"))
    out.append((
        "ABB (no observers) against FADI",
        f"RMS error {_g(ta['rms_error'])} rad coupled ABB, against coupled FADI's "
        f"{_g(tc['rms_error'])} (decentralized FADI: {_g(td['rms_error'])})",
        "FADI is not better here: these disturbances are mild and slow, and ABB's fast "
        "states absorb them" if max(ta["rms_error"]) <= max(tc["rms_error"]) else
        "FADI is better"))
    sw = n["payload_sweep"]
    out.append((
        "A payload unknown to the model (0.5 kg against 0.1 kg), and where each design loses "
        "the arm",
        f"0.5 kg: RMS {_g(mc['rms_error'])} rad coupled, {_g(md['rms_error'])} decentralized. "
        "Sweep of the payload (worst-joint RMS <= 0.1 rad counts as tracking): "
        + "; ".join(f"{d}: {_last_tracked(rows)}" for d, rows in sw.items()),
        "holds at 0.5 kg" if max(mc["rms_error"]) < LOST else "does not hold at 0.5 kg"))
    out.append((
        "Per-input saturation compensation (omega) holds the arm when the references need "
        "more than the limits (`two_link_saturating`)",
        f"RMS error {_g(sc_['rms_error'])} rad, raw inputs at the limit "
        f"{_g(sc_['saturated_fraction'])} of the time; with clamp anti-windup "
        f"{_g(scl['rms_error'])} rad",
        "does not hold: the arm is lost with every variant (the virtual controls wind up "
        "too)" if min(sc_["rms_error"]) > LOST else "holds"))
    return out


#: The section's figures: number -> title (short enough for a column at 8 pt).
FIGURES = {
    17: "Fig. 17 (beyond the paper): two-link joint errors",
    18: "Fig. 18 (beyond the paper): payload sweep",
}
#: Fig. 17: each design's line, its own colour and style in both joints' panels.
ERROR_LINES = (("track_coupled", "coupled FADI", "C0", "-"),
               ("track_decentralized", "decentralized FADI", "C1", "--"),
               ("track_abb", "coupled ABB", "C2", ":"))
#: Fig. 17's error axis [rad]; a start-up beyond it is marked at the edge.
ERROR_AXIS = (-0.1, 0.1)


def figures(n: dict[str, Any], traces: dict[str, Any], plot_axes: Callable[..., Any],
            folder: Path, fmt: str) -> list[Path]:
    """Figures 17 and 18; ``plot_axes(num, fill, rows)`` makes, titles and saves one figure
    of the report's style, ``fill(axes)`` drawing into its ``rows`` axes."""
    from .. import plotting as P

    def errors(axes: Any) -> None:
        marks: dict[str, str] = {}
        drawn = []
        for j, ax in enumerate(axes):
            for key, label, color, style in ERROR_LINES:
                tr = traces[key]
                line, = ax.plot(tr["t"], tr["e"][:, j], style, color=color,
                                linewidth=1.3 if style == ":" else 1.0)
                marks[label] = marks.get(label, "") + P.mark_beyond(
                    ax, tr["t"], tr["e"][:, j], *ERROR_AXIS, color)
                drawn.append((line, label))
            ax.set_ylim(*ERROR_AXIS)
            ax.set_ylabel(f"$q_{j + 1} - q_{{{j + 1},r}}$ [rad]")
        for line, label in drawn:  # one legend (the top panel's) for both joints' panels
            m = "".join(c for c in P.BEYOND.values() if c in marks[label])
            line.set_label(P.beyond_label(label, m))
        axes[-1].set_xlabel("$t$ [s]")
        P.place_legend(axes[0])

    def sweep(axes: Any) -> None:
        ax = axes[0]
        lost = False
        for k, (design, rows) in enumerate(n["payload_sweep"].items()):
            mp = np.array([r["mp"] for r in rows], dtype=float)
            worst = np.array([r["worst_rms_error"] for r in rows], dtype=float)
            ok = np.isfinite(worst)
            ax.semilogy(mp[ok], worst[ok], "o-", color=f"C{k}", label=design)
            if not ok.all():  # diverged: a mark on the top edge, not a made-up value
                ax.plot(mp[~ok], np.ones(int((~ok).sum())), "^", color=f"C{k}",
                        transform=ax.get_xaxis_transform(), clip_on=False, label="_diverged")
                lost = True
        ax.axhline(LOST, color="0.5", linestyle="--", linewidth=0.8,
                   label=f"{LOST:g} rad (tracking lost above)")
        if lost:
            ax.plot([], [], "^", color="0.3", label="diverged (on the top edge)")
        ax.set_xlabel("true payload $m_p$ [kg] (model: 0.1 kg)")
        ax.set_ylabel("worst-joint RMS error [rad]")
        P.place_legend(ax)

    return [plot_axes(17, errors, 2), plot_axes(18, sweep)]
