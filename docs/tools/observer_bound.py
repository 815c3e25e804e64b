"""The numbers of docs/MIMO.md, "Why the decentralized observer misses joint 2's coupling".

    python docs/tools/observer_bound.py      # about a minute; prints two Markdown tables

1. Per design (10 s runs on the analytic plant, t >= 1 s): each rate channel's lumped term,
   its observer's estimate error, and the share of the time the lumped term's d'' exceeds
   the observer's top gain c_2 L, measured over 0.3 s (the sustained part) and over 20 ms.
2. The replay: the recorded signal of the decentralized runs (joint 2's L = 30 and 100) fed
   open loop into a standalone observer of each L
   (fadi_mj.studies.report_mimo.replay_rate_observer).

Not part of the package or its tests (tests/test_two_link_closed_loop.py pins a short replay).
"""

import numpy as np

from fadi_mj.runner import run_scenario
from fadi_mj.scenario import load
from fadi_mj.studies.report_mimo import BOUND_L, _overrides, coupling_estimate, replay_rate_observer

ROWS = [("two_link_track", "coupled FADI", None), ("two_link_track", "decentralized FADI", None),
        ("two_link_track", "decentralized FADI", BOUND_L),
        ("two_link_payload_mismatch", "coupled FADI", None),
        ("two_link_payload_mismatch", "decentralized FADI", None)]


def case(name, design, bound):
    extra = {"plant.kind": "analytic", "horizon": 10.0}
    if bound is not None:
        extra["observer.L"] = list(bound)
    sc = load(name, _overrides(design, extra))
    return sc, run_scenario(sc)


def pct(values):
    return " / ".join(f"{100 * v:.2g} %" for v in values)


print("| scenario | design | lumped RMS [rad/s^2] (joints 1 / 2) | estimate error / lumped RMS "
      "| d'' above c_2 L, over 0.3 s | over 20 ms |")
print("|---|---|---|---|---|---|")
runs = {}
for name, design, bound in ROWS:
    sc, res = case(name, design, bound)
    runs[(name, design, bound)] = (sc, res)
    err, size, above = coupling_estimate(res, sc)
    _, _, fast = coupling_estimate(res, sc, stencil=0.02)
    label = design + ("" if bound is None else f", L_5 = {bound[4]:g}")
    print(f"| {name} | {label} | {size[0]:.3g} / {size[1]:.3g} | "
          f"{pct(e / s for e, s in zip(err, size, strict=True))} | {pct(above)} | {pct(fast)} |")

print()
print("| signal of the run with | replayed with L | error / lumped RMS, joint 2, t >= 1 s |")
print("|---|---|---|")
for bound in (None, BOUND_L):
    sc, res = runs[("two_link_track", "decentralized FADI", bound)]
    keep = res.time >= 1.0
    for L in (30.0, 100.0, 300.0):
        est, lumped = replay_rate_observer(res, sc, 4, L)
        rel = np.sqrt(np.mean((est - lumped)[keep] ** 2) / np.mean(lumped[keep] ** 2))
        print(f"| L_5 = {30.0 if bound is None else bound[4]:g} | {L:g} | {100 * rel:.3g} % |")
