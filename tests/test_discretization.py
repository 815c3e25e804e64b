"""Discretizations that hold at 10x larger steps, against a converged run (bench/discretization.py
prints the whole table)."""

from __future__ import annotations

import numpy as np
import pytest

from fadi_mj.core import ControllerGains, abb_controller
from fadi_mj.domains.numerical import numerical_system
from fadi_mj.runner import run_scenario, run_summary
from fadi_mj.scenario import load

#: Example 1 converged: `fadi-mj run numerical --set plant.dt=1e-6`. |e| at 1, 2, 5 s and the
#: RMS error over [2, 10] s; test_converged_values_are_current recomputes them. The
#: discretizations agree there to 2e-6 relative but for the small |e|(5 s), 3e-4 (Euler
#: observers: 3.4998e-4).
CONVERGED = {"1": 1.650713, "2": 0.2251872, "5": 3.4988e-4, "rms": 0.03980659}
IMPLICIT = {"controller.discretization": "implicit", "observer.discretization": "implicit"}


def _numbers(s):
    return {"1": s["abs_error_at"]["1"], "2": s["abs_error_at"]["2"],
            "5": s["abs_error_at"]["5"], "rms": s["rms_error"]}


@pytest.mark.slow
def test_converged_values_are_current():
    # 1e7 steps, ~6 s: the reference the coarse steps are held to.
    _, s = run_summary(load("numerical", {"plant.dt": 1e-6}))
    for k, v in _numbers(s).items():
        assert v == pytest.approx(CONVERGED[k], rel=1e-4 if k != "5" else 1e-3), k


@pytest.mark.slow  # a loop of its own (both steps implicit) over 10 s: 50 s cold on 2 cores
@pytest.mark.parametrize("dt", [1e-4, 2e-4])
def test_implicit_options_hold_example_1_at_10x_and_20x_the_step(dt):
    # Explicit Euler diverges within 2 ms at these steps (below); with both implicit options
    # the run is bounded, and |e| at 1 s and 2 s and the RMS error are within 1 % of the
    # converged run (measured: within 0.05 %).
    meta, s = run_summary(load("numerical", {"plant.dt": dt, **IMPLICIT}))
    assert meta["status"] == "ok" and s["bounded"]
    got = _numbers(s)
    for k in ("1", "2", "rms"):
        assert got[k] == pytest.approx(CONVERGED[k], rel=0.01), k
    # |e| at 5 s, a 3.5e-4 residual, is within 20 % at 1e-4 (measured +15 %) and not at
    # 2e-4 (+65 %): at these steps u falls into a bounded 1 kHz limit cycle through the
    # saturation. Its cause is a loop the implicit step cannot see: in the 'measured' reading
    # dalpha_1/dt = -Q_1/eps moves with x_2 at a rate (df_1/dx_2)/eps of about 1.4e4 1/s near
    # x_2 = -3, and that loop passes through the plant, which gets the new u a step late
    # (stable iff dt (df_1/dx_2)/eps < 1: 1.4 at dt = 1e-4, 0.7 at 5e-5, where the cycle is
    # gone). `controller.applied = "updated"` removes that delay (the test below).
    rel5 = got["5"] / CONVERGED["5"] - 1.0
    if dt == 1e-4:
        assert abs(rel5) < 0.2
    else:
        assert 0.3 < rel5 < 1.0


@pytest.mark.slow  # a loop of its own (both steps implicit) over 10 s: 60 s cold on 2 cores
@pytest.mark.parametrize("dt", [1e-4, 2e-4])
def test_the_updated_input_holds_every_target_at_10x_and_20x_the_step(dt):
    # The same implicit options with `controller.applied = "updated"`: the plant holds sat(u)
    # of the step just taken instead of the sample's. Linearized near x_2 = -3 (b = df_2/du
    # ~ 10, c = df_1/dx_2 ~ 14; beta = dt b/eps, gamma = dt^2 b c/eps^2) the fast loop
    # u -> x_2 -> alpha_1 -> u is stable with the sampled input iff gamma < beta, i.e.
    # dt < eps/c = 7e-5 s (the cycle above), and with the updated one iff
    # gamma < 2 (2 + beta): up to about 2.5e-4 s. Measured against the converged run:
    # |e|(5 s) +0.20 % at 1e-4 and +0.53 % at 2e-4; |e|(1 s), |e|(2 s), RMS within 0.1 %.
    meta, s = run_summary(load("numerical", {"plant.dt": dt, **IMPLICIT,
                                             "controller.applied": "updated"}))
    assert meta["status"] == "ok" and s["bounded"]
    got = _numbers(s)
    for k in ("1", "2", "rms"):
        assert got[k] == pytest.approx(CONVERGED[k], rel=0.01), k
    assert got["5"] == pytest.approx(CONVERGED["5"], rel=0.02)  # the issue asks 20 %


@pytest.mark.slow  # 6 s of the quick run
def test_the_updated_input_leaves_no_limit_cycle():
    # At 2e-4 s with the sampled input u swings through the saturation (M = 10; |u| up to
    # ~17) around its converged -0.27 at 5 s; with the updated one it moves by less than 1e-2
    # a step.
    # Early in the run, where x_2 is still far from -3 (b c larger than the linearization's),
    # the updated input cycles too at this step (measured: |du| up to 43 over [0.2, 1] s, the
    # last swing beyond 1 at t = 1.05 s; docs/ALGORITHM.md): its 2.5e-4 s limit holds late
    # in the run only.
    # Uncompiled: the implicit controller step is a loop module of its own (a minute of
    # compiling on 2 cores); the Python path runs its functions, to the bit (goldens).
    swings, early, last = {}, {}, {}
    for applied in ("sampled", "updated"):
        r = run_scenario(load("numerical", {"plant.dt": 2e-4, "horizon": 5.05, **IMPLICIT,
                                            "controller.applied": applied}), kernel="python")
        t = r.t[1:, 0]
        du = np.abs(np.diff(r.u[:, 0]))
        swings[applied] = float(np.max(du[t >= 4.95]))
        early[applied] = float(np.max(du[(t >= 0.2) & (t < 1.0)]))
        last[applied] = float(t[du > 1.0][-1])
    assert swings["sampled"] > 10.0
    assert swings["updated"] < 1e-2
    assert early["updated"] > 30.0  # 43
    assert 0.95 < last["updated"] < 1.15  # 1.05 s: calm from then on


@pytest.mark.parametrize("name", ["numerical", "arm_as_printed"])
def test_the_updated_input_is_what_the_row_and_the_plant_hold(name):
    # Row k's u_applied is sat(u) of row k + 1 (the controller's step at t_k), exactly, the
    # last row's its own sat(u); on the arm the motor voltage extra is that input plus
    # L_a d_3 (to rounding: 1e-12 V).
    sc = load(name, {"horizon": 0.2, **IMPLICIT, "controller.applied": "updated"})
    r = run_scenario(sc, kernel="python")  # the compiled loop gives these bits (goldens)
    M = sc.nominal.system.limits[0]
    u, v = r.u[:, 0], r.u_applied[:, 0]
    assert np.array_equal(v[:-1], np.clip(u[1:], -M, M))
    assert v[-1] == np.clip(u[-1], -M, M)
    if name == "arm_as_printed":
        V = r.extras["motor"][:, 0]
        assert np.max(np.abs(V - v - sc.true.params.L_a * r.d[:, 2])) < 1e-12


def test_the_updated_input_is_checked_before_the_plant_holds_it():
    # ABB's u is not saturated: at dt = 1e-4 s its explicit Euler diverges, and with the
    # updated input the u beyond the bound (1e6) stops the run at the row whose u_applied
    # holds it, before the plant steps with it.
    sc = load("numerical", {"controller.kind": "abb", "plant.dt": 1e-4,
                            "controller.applied": "updated"})
    r = run_scenario(sc, kernel="python")  # it diverges within steps: ABB's loop uncompiled
    assert r.meta["status"] == "diverged"
    assert abs(r.u_applied[-1, 0]) >= 1e6 > abs(r.u[-1, 0])
    assert np.all(np.abs(r.x[-1]) < 1e6)
    assert "input u" in r.meta["message"]


@pytest.mark.slow  # 8-11 s on 2 cores: the quick run's 6-minute budget
def test_the_python_controller_gives_its_observers_the_updated_input():
    # ADIController.advance with applied = "updated": the observers' known input is sat(u)
    # after the fast step; with "sampled" the one before it. Same start, one step apart.
    from fadi_mj.scenario import load as load_sc

    zs = {}
    for applied in ("sampled", "updated"):
        sc = load_sc("numerical", {"controller.applied": applied,
                                   "observer.discretization": "euler"})
        ctrl = sc.make_controller()
        assert ctrl.applied == applied
        x = [10.0, -5.0]
        ctrl.observers.state[:] = 0.0
        ctrl.evaluate(0.0, x, 0.0, 0.0)
        before = ctrl.applied_input()
        ctrl.advance(1e-5)
        zs[applied] = (before, ctrl.applied_input(), ctrl.observers.state.copy())
    assert zs["sampled"][0] == zs["updated"][0] and zs["sampled"][1] == zs["updated"][1]
    assert zs["sampled"][1] != zs["sampled"][0]  # u moved, so the two inputs differ
    assert not np.array_equal(zs["sampled"][2], zs["updated"][2])


def test_explicit_euler_diverges_there_and_says_why(cli, tmp_path):
    p = cli("run", "numerical", "--set", "plant.dt=1e-4", "--no-record", "--out",
            str(tmp_path / "o"))
    assert p.returncode == 3
    assert "at t = 0.0017 s, within 1.7 eps of the start" in p.stderr
    assert ("use a smaller step (plant.dt, or a higher controller.rate) or "
            "controller.discretization = 'implicit'") in p.stderr


@pytest.mark.slow  # its own loop module: a compile of 10-40 s
def test_a_disturbance_leaving_its_domain_inside_an_rk4_stage_is_named(cli, tmp_path):
    # x1 starts at 10 and falls at ~58 per s: the sample at 0 is in log's domain, RK4's last
    # stage of the first step (x1 = 9.99942) is not.
    p = cli("run", "numerical", "--set", 'disturbance.d=["log(x1 - 9.9995)", "0"]',
            "--set", "horizon=0.05", "--no-record", "--out", str(tmp_path / "o"))
    assert p.returncode == 3
    assert ("disturbance d1 became nan inside the plant's step from t = 0 to 1e-05 s (at an "
            "intermediate state of RK4") in p.stderr


def test_implicit_observers_estimate_what_mujocos_arm_really_has():
    # On arm_as_printed at dt = 1e-4 the implicit observers' d_1 error is 1e4 times Euler's
    # smaller (bench/discretization.py: 6.4e-9 against 9.0e-5 on MuJoCo), while d_2's stays
    # at 4e-4: MuJoCo poses the kinematic mount once per step, so within a step its gravity
    # sees the mount angle held, a lumped (N/D) cos(x_1) d_1 dt/2 beside d_2 that eq. (51)
    # has not. The estimate is d_2 plus exactly that, to 1 % of its size (measured 3.6e-6).
    sc = load("arm_as_printed", {"horizon": 6.0})
    r = run_scenario(sc)
    D, N = sc.true.system.kernel.params[:2]
    held = N / D * np.cos(r.x[:, 0]) * r.d[:, 0] * sc.dt / 2
    w = r.t[:, 0] >= 1.0
    err = r.d_hat[w, 1] - r.d[w, 1]
    rms = float(np.sqrt(np.mean(err**2)))
    assert 3e-4 < rms < 5e-4
    assert float(np.sqrt(np.mean((err - held[w]) ** 2))) < 0.02 * rms
    assert float(np.sqrt(np.mean((r.d_hat[w, 0] - r.d[w, 0]) ** 2))) < 1e-7


def test_implicit_controller_holds_where_euler_blows_up():
    # x frozen, dt/eps = 10 (Euler's stability ends at dt |df/ds|/eps = 2): the implicit step
    # settles alpha_1 and u at the roots of Q_1 and Q_2 (virtual reading, ABB), the same fixed
    # points Euler reaches at dt/eps = 0.01 (tests/test_controller.py); 1e-8 as there.
    sysm = numerical_system()
    X = [0.7, -0.4]
    gains = ControllerGains((2.0, 3.0), 0.01, 0.1, "virtual")
    ctrl = abb_controller(sysm, gains, [0.0], 0.0, discretization="implicit")
    ctrl.kernel_mode = "python"  # 250 steps: not worth compiling a controller module
    for _ in range(200):
        ctrl.evaluate(0.0, X, 0.3, 0.0)
        ctrl.advance(0.1)
    a1, u = ctrl.alpha[0], ctrl.u
    assert 2.0 * (X[0] - 0.3) + sysm.f(0, X, a1) == pytest.approx(0.0, abs=1e-8)
    assert 3.0 * (X[1] - a1) + sysm.f(1, X, u) == pytest.approx(0.0, abs=1e-8)
    euler = abb_controller(sysm, gains, [0.0], 0.0)
    euler.kernel_mode = "python"
    for _ in range(50):
        euler.evaluate(0.0, X, 0.3, 0.0)
        euler.advance(0.1)
    assert not abs(euler.u) < 1e6  # explicit Euler at the same step: gone
