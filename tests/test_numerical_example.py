"""Example 1 of the paper (eqs. 46-47) end to end: what FADI and ABB actually do.

Numbers measured with this code at dt = 1e-5 (the largest step the explicit discretization keeps
stable at eps = 1e-3), horizon 10 s: FADI |e| = 1.65 at 1 s, 0.225 at 2 s, 3.5e-4 at 5 s,
9.6e-5 at 10 s, RMS over [2, 10] s 0.040, raw max |u| = 1503; ABB |e| ~ 14.8 from 2 s on,
max |u| = 983. The tests use shorter horizons and pin those behaviours with margins.
"""

from __future__ import annotations

import pytest

from fadi_mj.results import summary_metrics
from fadi_mj.runner import run_scenario
from fadi_mj.scenario import load


@pytest.fixture(scope="module")
def fadi():
    return run_scenario(load("numerical", ["horizon=5"]))


@pytest.fixture(scope="module")
def abb():
    return run_scenario(load("numerical", ["horizon=2", "controller.kind=abb"]))


def test_fadi_converges(fadi):
    s = summary_metrics(fadi)
    assert s["status"] == "ok" and s["bounded"]
    # The paper (Fig. 1) says the output "converges to the origin within 1 second". Measured:
    # |e(1 s)| = 1.65 (from |e(0)| = 10), |e(2 s)| = 0.225, |e(5 s)| = 3.5e-4. Convergence holds,
    # the 1 s claim does not: the bands pin the measured values within about a factor 2.
    assert 1.0 < s["abs_error_at"]["1"] < 2.5
    assert 0.1 < s["abs_error_at"]["2"] < 0.5
    assert s["abs_error_at"]["5"] < 1e-3


def test_fadi_applied_input_never_exceeds_M_but_raw_u_winds_up(fadi):
    # Paper (Figs. 5-6): FADI's input "is restricted within the desired region". The applied
    # input is, exactly (sat is applied by the controller). The raw u, the controller's own
    # state, is not: it reaches ~1500 during the transient (M = 10).
    assert float(abs(fadi.u_applied).max()) <= 10.0
    assert float(abs(fadi.u).max()) > 1000.0


def test_fadi_observers_track_the_disturbances(fadi):
    # After the finite-time transient (t >= 1 s) the estimates z^1_1, z^2_1 of d_1, d_2 are
    # accurate to a few 1e-3 RMS (measured 3.3e-3, 3.5e-3; the O(dt) Euler bias and the
    # chattering of the sign terms set this floor). 1e-2 leaves a factor 3.
    s = summary_metrics(fadi)
    assert all(v < 1e-2 for v in s["observer_rms_error"])


def test_abb_error_stays_large(abb):
    # Paper: ABB "causes large tracking error". Measured: |e| stays near 14.5-14.8 because ABB
    # ignores d_1 = 15 + x_1 + sin 5t (a steady offset rather than the permanent vibration the
    # paper describes). Its unsaturated input reaches ~900 within 2 s (paper: "almost 600").
    s = summary_metrics(abb)
    assert s["abs_error_at"]["2"] > 10.0
    assert s["max_abs_u"] > 600.0
    assert s["max_abs_u"] == s["max_abs_u_applied"]  # ABB's plant is unsaturated


def test_virtual_reading_diverges_at_the_papers_step():
    # The 'virtual' reading (alpha_i in fh_i's slot) is unstable on this example at dt = 1e-5:
    # the input saturates, the raw u winds up and passes the divergence bound (1e6) at
    # t = 0.746 s (0.744 s with Euler observers). Pinned: it stops before 1 s with status
    # "diverged", says why, and keeps every
    # sample up to the divergence.
    res = run_scenario(load("numerical", ["horizon=1.5", "controller.reading=virtual"]))
    assert res.meta["status"] == "diverged"
    assert res.meta["message"].startswith("input u reached 1.03e+06 at t = 0.74568 s")
    assert "the raw u winds up" in res.meta["message"]
    assert 0.5 < res.t[-1, 0] < 1.0
    assert not summary_metrics(res)["bounded"]
