"""FADI on the arm, both constant sets, both plants: the full 20 s of the paper's figures 10-16.

Measured (dt = 1e-4, RK4, kinematic mount): arm_as_printed RMS error over [2, 20] s 0.0391 rad
on both plants, saturated fraction 0.025, raw max |u| 56.1 V, plants within 1.8e-5 rad in
theta; arm_dawson RMS 0.766 rad, saturated fraction ~0.85, raw max |u| ~2.3e4 V.
"""

from __future__ import annotations

import numpy as np
import pytest

from fadi_mj.results import summary_metrics
from fadi_mj.runner import run_scenario
from fadi_mj.scenario import load

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def printed():
    sc = load("arm_as_printed")
    return {plant: run_scenario(sc, plant) for plant in ("mujoco", "analytic")}


def test_fadi_tracks_on_both_plants(printed):
    # Paper (Fig. 10): FADI tracks 1 + sin(pi t/2). Measured RMS 0.039 rad over [2, 20] s with
    # |e| = 0.017 rad at 5 s: a 0.06 rad bound leaves 50 % margin; the applied voltage never
    # exceeds M = 10 V and x_2, x_3 stay bounded (Theorem 1).
    for res in printed.values():
        s = summary_metrics(res)
        assert s["status"] == "ok" and s["bounded"]
        assert s["rms_error"] < 0.06
        assert s["abs_error_at"]["5"] < 0.05
        assert s["max_abs_u_applied"] <= 10.0
        assert np.abs(res.x[:, 1:]).max() < 50.0


def test_plants_agree_in_closed_loop(printed):
    # Same controller, same discretization: the plants differ only by the O(dt) motor and mount
    # coupling. Measured max |theta_mj - theta_an| = 1.8e-5 rad, current 3.0e-3 A; bounds 1e-4 rad
    # and 1e-2 A.
    a, m = printed["analytic"], printed["mujoco"]
    assert np.abs(a.x[:, 0] - m.x[:, 0]).max() < 1e-4
    assert np.abs(a.x[:, 2] - m.x[:, 2]).max() < 1e-2


def test_raw_voltage_exceeds_M_in_the_transient(printed):
    # The paper (Fig. 16) shows FADI's input within the limit; the applied one is. The raw u
    # reaches 56 V in the first second (saturated 2.5 % of the run).
    s = summary_metrics(printed["mujoco"])
    assert 40.0 < s["max_abs_u"] < 80.0
    assert 0.01 < s["saturated_fraction"] < 0.05


def test_dawson_constants_saturate_and_track_poorly():
    # With the consistent constants gravity needs more than M = 10 V over much of the cycle:
    # measured saturated fraction 0.85, RMS 0.77 rad, raw |u| up to 2.3e4 V (omega does not stop
    # the windup). Pinned as measured, with bands of about +-30 %.
    res = run_scenario(load("arm_dawson"), "mujoco")
    s = summary_metrics(res)
    assert s["status"] == "ok" and s["bounded"]
    assert 0.5 < s["rms_error"] < 1.0
    assert s["saturated_fraction"] > 0.7
    assert s["max_abs_u"] > 1e4
    assert s["max_abs_u_applied"] <= 10.0
