"""The discretizations at coarse steps, against a converged run (issue 15's table).

    python bench/discretization.py            # ~1 min; prints Markdown tables

Example 1 (``numerical``): |e| at 1, 2 and 5 s and the RMS error over [2, 10] s at each step
and discretization, against the converged run at dt = 1e-6 s; the wall time of each run
(compiled loop, caches warm, summary only) and the time to an answer within 1 % of the
converged RMS. The arm (``arm_as_printed``): the RMS error of each disturbance estimate at
dt = 1e-4 s on both plants. Everything is measured in this one run.
"""

from __future__ import annotations

import time

import numpy as np

from fadi_mj.runner import run_scenario, run_summary
from fadi_mj.scenario import load


def run(name: str, **sets: object) -> tuple[dict, dict, float]:
    sc = load(name, {k.replace("__", "."): v for k, v in sets.items()})
    run_summary(load(name, {**{k.replace("__", "."): v for k, v in sets.items()},
                            "horizon": 0.01}))  # load the compiled loop first
    t0 = time.perf_counter()
    meta, s = run_summary(sc)
    return meta, s, time.perf_counter() - t0


def main() -> None:
    _, ref, wall_ref = run("numerical", plant__dt=1e-6)
    conv = [ref["abs_error_at"]["1"], ref["abs_error_at"]["2"], ref["abs_error_at"]["5"],
            ref["rms_error"]]
    e1, e2, e5, rms = conv
    print(f"Example 1, converged at dt = 1e-6 s: |e|(1 s) = {e1:.6g}, |e|(2 s) = {e2:.6g}, "
          f"|e|(5 s) = {e5:.4g}, RMS [2, 10] s = {rms:.6g} ({wall_ref:.1f} s)")
    print()
    print("| dt [s] | observers | controller | applied | status | abs(e) 1 s | abs(e) 2 s "
          "| abs(e) 5 s | RMS [2, 10] s | wall [s] |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    answers = {}
    for dt in (1e-5, 2e-5, 5e-5, 1e-4, 2e-4, 5e-4):
        for obs, ctrl, applied in (("euler", "euler", "sampled"),
                                   ("implicit", "euler", "sampled"),
                                   ("implicit", "implicit", "sampled"),
                                   ("implicit", "implicit", "updated")):
            meta, s, wall = run("numerical", plant__dt=dt, observer__discretization=obs,
                                controller__discretization=ctrl, controller__applied=applied)
            if meta["status"] != "ok":
                print(f"| {dt:g} | {obs} | {ctrl} | {applied} | {meta['status']} at "
                      f"{s['t_end']:.4g} s | | | | | {wall:.2f} |")
                continue
            got = [s["abs_error_at"]["1"], s["abs_error_at"]["2"], s["abs_error_at"]["5"],
                   s["rms_error"]]
            rel = [100 * (g - c) / c for g, c in zip(got, conv, strict=True)]
            print(f"| {dt:g} | {obs} | {ctrl} | {applied} | ok | " + " | ".join(
                f"{g:.5g} ({r:+.2f} %)" for g, r in zip(got, rel, strict=True))
                + f" | {wall:.2f} |")
            if abs(rel[3]) < 1.0:
                key = (obs, ctrl, applied)
                answers[key] = min(answers.get(key, (1e9, 0.0)), (wall, dt))
    print()
    base = answers.get(("euler", "euler", "sampled"))
    for key, (wall, dt) in sorted(answers.items(), key=lambda kv: kv[1]):
        ratio = f"{base[0] / wall:.1f}x less than euler/euler" if base else ""
        print(f"- RMS within 1 % of converged: {key[0]} observers, {key[1]} controller, "
              f"{key[2]} input, fastest at dt = {dt:g} s in {wall:.2f} s {ratio}")
    print()
    print("| plant | observers | d1 RMS error | d2 RMS error | d3 RMS error |")
    print("|---|---|---|---|---|")
    for plant in ("analytic", "mujoco"):
        for obs in ("euler", "taylor", "implicit"):
            _, s, _ = run("arm_as_printed", plant__kind=plant, observer__discretization=obs)
            print(f"| {plant} | {obs} | " + " | ".join(f"{v:.3g}" for v in
                                                      s["observer_rms_error"]) + " |")
    print()
    print("MuJoCo's d2 (tests/test_discretization.py): its step holds the kinematic mount over "
          "the step, so the arm has d2 + (N/D) cos(x1) d1 dt/2; the estimate's RMS error "
          "against each (t >= 1 s):")
    print()
    print("| observers | against d2 of eq. (51) | against d2 + (N/D) cos(x1) d1 dt/2 |")
    print("|---|---|---|")
    for obs in ("euler", "taylor", "implicit"):
        sc = load("arm_as_printed", {"observer.discretization": obs})
        r = run_scenario(sc)
        D, N = sc.true.system.kernel.params[:2]
        held = N / D * np.cos(r.x[:, 0]) * r.d[:, 0] * sc.dt / 2
        w = r.t[:, 0] >= 1.0
        err = r.d_hat[w, 1] - r.d[w, 1]
        print(f"| {obs} | {np.sqrt(np.mean(err**2)):.3g} | "
              f"{np.sqrt(np.mean((err - held[w]) ** 2)):.3g} |")


if __name__ == "__main__":
    main()
