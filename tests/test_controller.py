"""The ADI fast loops (eqs. 16, 22, 27, 30) with the slow state frozen."""

from __future__ import annotations

import pytest

from fadi_mj.core import ControllerGains, FTDOBank, abb_controller, fadi_controller, fh, sat
from fadi_mj.core.reconstruction import estimate_offsets, reconstructed_state
from fadi_mj.domains.numerical import numerical_system

SYS = numerical_system()
X = [0.7, -0.4]  # frozen measured state


@pytest.mark.slow  # stepped from Python: 8-10 s on 2 cores (the quick run's budget)
def test_virtual_reading_alpha_and_u_converge_to_the_roots_of_Q():
    # eps = 0.01, dt = 1e-4 (dt/eps = 0.01): with x frozen, alpha_1 obeys eps dalpha = -Q_1(alpha)
    # and settles at the root h_1 of Q_1 (eq. 16); then u settles at the root of Q_2 with
    # dalpha_1 = 0. Both roots are checked by re-evaluating Q at the converged values; 1e-8 is
    # far above the Euler fixed point's round-off and far below any O(1) quantity.
    gains = ControllerGains((2.0, 3.0), 0.01, 0.1, "virtual")
    ctrl = abb_controller(SYS, gains, [0.0], 0.0)
    for _ in range(40000):
        ctrl.evaluate(0.0, X, 0.3, 0.0)
        ctrl.advance(1e-4)
    ctrl.evaluate(0.0, X, 0.3, 0.0)
    a1, u = ctrl.alpha[0], ctrl.u
    assert 2.0 * (X[0] - 0.3) + SYS.f(0, X, a1) == pytest.approx(0.0, abs=1e-8)
    assert 3.0 * (X[1] - a1) + SYS.f(1, X, u) == pytest.approx(0.0, abs=1e-8)
    assert ctrl.dalpha()[0] == pytest.approx(0.0, abs=1e-6)


def _bisect(g, lo, hi):
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if (g(lo) > 0) == (g(mid) > 0):
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _fadi_frozen(x, steps=100000, dt=1e-5):
    """FADI (virtual reading) with x, z frozen and alpha_1 at the root h_1 of Q_1, so that
    dalpha_1 = 0; only u and omega evolve (eqs. 27, 30)."""
    gains = ControllerGains((2.0, 3.0), 0.001, 0.01, "virtual")
    z0 = [[x[0], 0.5, 0.1], [x[1], 0.2]]
    S = estimate_offsets(z0)
    h1 = _bisect(lambda a: 2.0 * x[0] + fh(SYS, 0, x, a, S), -50.0, 50.0)
    obs = FTDOBank(2, [(10, 4, 4), (10, 2)], [15, 15], z0)
    ctrl = fadi_controller(SYS, gains, obs, [h1], 0.0)
    history = []
    for _ in range(steps):
        ctrl.evaluate(0.0, x, 0.0, 0.0)
        ctrl.u += dt * ctrl.du[0]  # advance u and omega only: observers and alpha stay frozen
        ctrl.omega += dt * ctrl.domega[0]
        history.append(ctrl.u)
    ctrl.evaluate(0.0, x, 0.0, 0.0)
    assert ctrl.dalpha()[0] == pytest.approx(0.0, abs=1e-9)
    return ctrl, S, reconstructed_state(x, S), history


@pytest.mark.slow  # stepped from Python: 8-10 s on 2 cores (the quick run's budget)
def test_fadi_u_settles_at_the_root_when_the_input_can_do_the_job():
    # x_2 = -2: df_2/du = x_2^2 + sech^2 u >= 4, so the inversion needs |u| < M; u converges to
    # the root of Q_2 and omega (which only sees fh(sat u) - fh(u) = 0) stays at 0.
    x = [0.7, -2.0]
    ctrl, S, xh, _ = _fadi_frozen(x)
    assert abs(ctrl.u) < SYS.M
    assert ctrl.omega == pytest.approx(0.0, abs=1e-9)
    e2 = xh[1] - ctrl.alpha[0]
    assert 3.0 * e2 + fh(SYS, 1, x, ctrl.u, S) == pytest.approx(0.0, abs=1e-8)


@pytest.mark.slow  # 8-11 s on 2 cores: the quick run's 6-minute budget
def test_fadi_raw_u_winds_up_when_the_input_cannot():
    # x_2 = -0.4: df_2/du ~ 0.16, and the root of Q_2 lies near u = -25, beyond M = 10.
    # Q_2 = 0 and Q_w = 0 together ask for k e_2 + fh_2(sat u) - dalpha_1 = 0, which sat(u)
    # cannot meet, so there is no equilibrium: omega follows fh(sat u) - fh(u) with lag eps1 and
    # raw u keeps growing. The paper's omega keeps the *applied* input in [-M, M] but does not
    # bound the raw u. After 1 s frozen, |u| is beyond 10 M and still growing.
    x = [0.7, -0.4]
    ctrl, S, _, hist = _fadi_frozen(x)
    assert abs(hist[-1]) > 10 * SYS.M
    assert abs(hist[-1]) > abs(hist[len(hist) // 2]) > abs(hist[len(hist) // 4])
    gap = fh(SYS, 1, x, sat(ctrl.u, SYS.M), S) - fh(SYS, 1, x, ctrl.u, S)
    assert ctrl.omega == pytest.approx(gap, rel=0.1)


def test_gains_are_validated():
    with pytest.raises(ValueError, match="condition 31"):
        ControllerGains((1.0,), 0.1, 0.05)
    with pytest.raises(ValueError, match="reading"):
        ControllerGains((1.0,), 0.01, 0.1, "guess")
    with pytest.raises(ValueError, match=r"k: expected 2 entries \(one gain per channel\)"):
        abb_controller(SYS, ControllerGains((1.0,), 0.01, 0.1), [0.0], 0.0)
