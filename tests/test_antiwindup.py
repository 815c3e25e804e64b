"""The anti-windup option of u (not in the paper) against the paper's omega compensator."""

from __future__ import annotations

import numpy as np
import pytest

from fadi_mj.core import AntiWindup, ControllerGains, FTDOBank, fadi_controller
from fadi_mj.domains.numerical import NumericalParameters, numerical_system
from fadi_mj.runner import run_scenario
from fadi_mj.scenario import ScenarioError, load


@pytest.mark.slow  # 3 s of arm_dawson, 3 x 2 runs: its loops compile for 30 s a plant
@pytest.mark.parametrize("plant", ["analytic", "mujoco"])
def test_antiwindup_bounds_the_raw_u_where_omega_lets_it_grow(plant):
    # arm_dawson saturates ~85 % of the time. With the paper's omega, Q_n reads fh_n at sat(u)
    # once omega converges, so u integrates the tracking error: measured 1.37e3 V by 1.5 s and
    # 3.35e3 V by 3 s (2.3e4 V by 20 s). clamp holds u within M exactly; backcalc (T_t = 1 ms)
    # balances it at |u| - M = T_t |Q_n| / eps: 350 V here. Bounds below are a factor ~2 from
    # the measurements.
    out = {}
    for aw in ("none", "clamp", "backcalc"):
        res = run_scenario(load("arm_dawson", ["horizon=3", f"plant.kind={plant}",
                                               f"controller.antiwindup={aw}"]))
        assert res.meta["status"] == "ok"
        u, t = np.abs(res.u[:, 0]), res.t[:, 0]
        out[aw] = (u[t < 1.5].max(), u[t >= 1.5].max())
        assert np.all(np.abs(res.u_applied) <= 10.0)
    grow = out["none"]
    assert grow[0] > 500.0 and grow[1] > 2 * grow[0]  # omega: u winds up, and keeps growing
    assert max(out["clamp"]) == 10.0  # clamp: u never leaves [-M, M]
    assert max(out["backcalc"]) < 700.0 and max(out["backcalc"]) < grow[1] / 5


def test_antiwindup_is_validated():
    with pytest.raises(ScenarioError, match="controller.antiwindup: 'windup' is not one of"):
        load("arm_dawson", ["controller.antiwindup=windup"])
    with pytest.raises(ScenarioError, match="unsaturated plant"):
        load("arm_dawson", ["controller.kind=abb", "controller.antiwindup=clamp"])
    with pytest.raises(ScenarioError, match="must exceed the controller's step/2"):
        load("arm_dawson", ["controller.antiwindup=backcalc", "controller.tracking_time=4e-5"])


def test_clamp_with_omega_never_engages_omega():
    # With clamp, sat(u) = u at every step, so Q_w = -omega and omega stays at omega(0) = 0.
    # uncompiled (10,000 steps, ~3 s): its loop is this test's own
    res = run_scenario(load("arm_dawson", ["horizon=1", "plant.kind=analytic",
                                           "controller.antiwindup=clamp"]), kernel="python")
    assert np.all(res.omega == 0.0)


def test_core_clamp_projects_u_and_backcalc_pulls_it_back():
    # One controller step from u = 15 > M = 10 with the error driving u further up: clamp
    # projects the step onto [-M, M]; backcalc's extra term -(u - M)/T_t = -5 / 1e-3 = -5000
    # per second is exactly the difference from the plain step.
    sysm = numerical_system(NumericalParameters())
    gains = ControllerGains((2.0, 3.0), 0.001, 0.01)

    def step(aw: str) -> float:
        obs = FTDOBank(2, [[1.1, 1.5, 2.0], [1.1, 1.5]], [5.0, 5.0], [[0.0, 0.0, 0.0],
                                                                    [0.0, 0.0]])
        c = fadi_controller(sysm, gains, obs, [0.0], 15.0, antiwindup=AntiWindup(aw, 1e-3))
        c.kernel_mode = "python"  # one step: not worth compiling a controller module
        c.evaluate(0.0, [-1.0, 0.0], 0.0, 0.0)
        c.advance(1e-5)
        return c.u

    plain, clamp, back = step("none"), step("clamp"), step("backcalc")
    assert plain > 15.0 and clamp == 10.0
    assert back == pytest.approx(plain - 1e-5 * 5.0 / 1e-3, rel=0, abs=1e-9)
    with pytest.raises(ValueError, match="antiwindup: must be one of"):
        AntiWindup("integrator")
    with pytest.raises(ValueError, match="T_t must be finite and > 0"):
        AntiWindup("backcalc", 0.0)
