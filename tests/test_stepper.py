"""One way to step a controller: from Python it runs the closed loop's own functions.

The controller is fed the loop's own recorded samples (x_meas, y_ref, dy_ref of each row) and
must reproduce the loop's rows of u, u_applied, z, alpha and omega bit for bit, for every
observer discretization, controller discretization, input timing and coupling. Before this,
``ADIController.advance`` stepped the default (implicit) observers by explicit Euler.
"""

from __future__ import annotations

import numpy as np
import pytest

from fadi_mj.core import FTDOBank
from fadi_mj.core.jit import available
from fadi_mj.runner import run_scenario
from fadi_mj.scenario import load

#: (scenario, overrides); short horizons pass the start-up transient (numerical: its
#: saturated transient ends at 11.4 ms; the two-link arm: 20 ms, 200 steps)
CASES = {
    f"numerical-{obs}-{ctrl}-{applied}": ("numerical", [
        "horizon=0.012", f"observer.discretization={obs}",
        f"controller.discretization={ctrl}", f"controller.applied={applied}"])
    for obs in ("euler", "taylor", "implicit") for ctrl in ("euler", "implicit")
    for applied in ("sampled", "updated")
}
CASES["numerical-abb-virtual"] = ("numerical", ["horizon=0.012", "controller.kind=abb",
                                                "controller.reading=virtual"])
CASES["numerical-noise-clamp"] = ("numerical_noise", ["horizon=0.012",
                                                      "controller.antiwindup=clamp"])
CASES["two_link-jacobian"] = ("two_link_track", ["horizon=0.02", "plant.kind=analytic"])


def _step_from_python(sc, res, kernel_mode):
    """Rows (u, u_applied, z, alpha, omega) of the controller stepped from Python on the
    loop's samples."""
    ctrl = sc.make_controller()
    ctrl.kernel_mode = kernel_mode
    rows = {k: [] for k in ("u", "u_applied", "z", "alpha", "omega")}
    for k in range(res.t.shape[0]):
        ctrl.evaluate(float(res.t[k, 0]), res.x_meas[k], res.y_ref[k], res.dy_ref[k])
        rows["u"].append(ctrl.u_state.copy())
        rows["z"].append(ctrl.z_state.copy())
        rows["alpha"].append(ctrl.alpha_state.copy())
        rows["omega"].append(ctrl.omega_state.copy())
        applied = np.atleast_1d(ctrl.applied_input())
        if k < res.t.shape[0] - 1:
            ctrl.advance(sc.dt)
            if ctrl.applied == "updated":  # the plant holds the updated input; the row says so
                applied = np.atleast_1d(ctrl.applied_input())
        rows["u_applied"].append(applied)
    return {k: np.array(v).reshape(res.t.shape[0], -1) for k, v in rows.items()}


@pytest.mark.parametrize("name,sets", CASES.values(), ids=list(CASES))
def test_python_step_equals_the_loop_bit_for_bit(name, sets):
    sc = load(name, sets)
    res = run_scenario(sc, kernel="python")
    assert res.meta["status"] == "ok"
    mine = _step_from_python(sc, res, "python")
    for key, arr in mine.items():
        ref = getattr(res, key)
        assert np.array_equal(arr, ref), (key, float(np.max(np.abs(arr - ref))))


@pytest.mark.skipif(not available(), reason="numba not installed")
@pytest.mark.slow  # compiles a loop and a controller module of their own (~60 s on 2 cores)
def test_the_compiled_python_step_equals_the_compiled_loop():
    # the defaults (implicit observers, Euler fast states) on example 1: compiled both ways
    sc = load("numerical", ["horizon=0.012"])
    res = run_scenario(sc, kernel="compiled")
    mine = _step_from_python(sc, res, "compiled")
    for key, arr in mine.items():
        assert np.array_equal(arr, getattr(res, key)), key


def test_implicit_observers_differ_from_euler_after_one_python_step():
    # The fault this replaces: one step of an implicit bank gave Euler's state. Now the
    # implicit bank steps on the second sample (over the step just ended), Euler's at once.
    states = {}
    for obs in ("euler", "implicit"):
        ctrl = load("numerical", [f"observer.discretization={obs}"]).make_controller()
        ctrl.kernel_mode = "python"
        for x in ([10.0, -5.0], [9.9994, -4.99]):
            ctrl.evaluate(0.0, x, 0.0, 0.0)
            ctrl.advance(1e-5)
        states[obs] = ctrl.z_state.copy()
    assert not np.array_equal(states["euler"], states["implicit"])


def test_an_implicit_bank_refuses_the_explicit_update():
    bank = FTDOBank(1, [[1.1, 1.5]], [1.0], [[0.0, 0.0]], discretization="implicit")
    with pytest.raises(ValueError, match=r"call update_implicit\(x_new, f_new, f_prev, dt\)"):
        bank.update([0.0], [0.0], 1e-3)
