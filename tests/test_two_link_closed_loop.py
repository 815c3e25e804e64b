"""Multi-input FADI on the two-link arm (issue 14, docs/MIMO.md): the core's m-input case, the
coupled ADI's polar factor, and what the shipped two-link scenarios measure on both plants.

The numbers pinned here are what the code measures (5 s runs, the RMS over [2 s, 5 s] of each
joint's error); the bounds sit 20-50 % above them, so that a change of the numerics shows and
the ordering the docs state (coupled against decentralized, jacobian against none) holds.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import fadi_mj
from fadi_mj.core.adi import polar_factor
from fadi_mj.scenario import ScenarioError
from tests.conftest import ROOT

TRACK = str(ROOT / "scenarios" / "two_link_track.toml")
HORIZON = 5.0  # [s]: 3 s past the 2 s start-up window of the RMS


def _rms(r: fadi_mj.SimulationResult) -> np.ndarray:
    """RMS [rad] of q1 - q1_ref and q2 - q2_ref over [2 s, end]."""
    e = r.x[:, [0, 3]] - r.y_ref
    keep = r.time >= 2.0
    return np.sqrt(np.mean(e[keep] ** 2, axis=0))


def _run(name: str = TRACK, **over: object) -> fadi_mj.SimulationResult:
    return fadi_mj.run(name, {"horizon": HORIZON, **over})


@pytest.mark.parametrize("seed", range(5))
def test_polar_factor_is_orthogonal_and_makes_the_rate_symmetric_positive(seed):
    # U^T U = I and U^T A = H symmetric positive definite (the property the coupled ADI
    # rests on); Newton's iteration converges to rounding (1e-12 allows a condition number
    # of about 1e3 of the random matrices)
    rng = np.random.default_rng(seed)
    m = 2 + seed % 2
    A = rng.normal(size=(m, m)) + 2.0 * np.eye(m)
    U, T, w = np.zeros((m, m)), np.zeros((m, m)), np.zeros((m, 2 * m))
    assert polar_factor(A, U, T, w)
    assert np.allclose(U.T @ U, np.eye(m), atol=1e-12)
    H = U.T @ A
    assert np.allclose(H, H.T, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(0.5 * (H + H.T)) > 0)


def test_polar_factor_of_a_scalar_is_its_sign():
    # m = 1: U = sign(df/ds) = sigma, so the coupled ADI is the paper's for one input
    U, T, w = np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 2))
    for a in (3.7, -0.02):
        assert polar_factor(np.array([[a]]), U, T, w)
        assert U[0, 0] == np.sign(a)


@pytest.mark.slow  # a two-link loop: a compile of 1-3 minutes on 2 cores
def test_two_inputs_run_through_every_layer():
    r = fadi_mj.run(TRACK, {"horizon": 0.01, "plant.kind": "analytic"})
    assert r.meta["m"] == 2 and r.meta["chain_starts"] == [0, 3]
    assert r.u.shape == (101, 2) and r.y_ref.shape == (101, 2) and r.alpha.shape == (101, 4)
    assert r.output_labels == ["q1", "q2"] and r.input_labels == ["V1_applied", "V2_applied"]
    # observers of orders 3, 2, 1 on each chain: 4 + 3 + 2 states per chain
    assert r.z.shape == (101, 18)
    assert r.units()["alpha"] == ["rad/s", "A", "rad/s", "A"]


@pytest.mark.slow
def test_coupled_fadi_tracks_on_both_plants_alike():
    # Measured: 5.30e-3 and 1.244e-2 rad on either plant (MuJoCo and the analytic plant's RK4
    # of the six-state f, two discretizations of the same arm: their RMS errors 4e-7 rad
    # apart), within 73 % and 35 % of M (8.8 V and 4.15 V of 12 V)
    an = _run(**{"plant.kind": "analytic"})
    mj = _run(**{"plant.kind": "mujoco"})
    for r in (an, mj):
        assert r.meta["status"] == "ok"
        rms = _rms(r)
        assert rms[0] < 6.5e-3 and rms[1] < 1.5e-2
        assert np.all(np.abs(r.u_applied) < 12.0)
    assert np.allclose(_rms(an), _rms(mj), atol=1e-5)


@pytest.mark.slow
def test_the_coupled_model_helps_joint_2_and_the_polar_factor_adds_nothing_here():
    # Measured on the analytic plant: joint 2's RMS 2.20e-2 rad decentralized, 1.244e-2 with
    # the coupled model, with the shipped observer bounds (L = 30): the coupling joint 2's
    # observer must absorb varies faster than that bound covers (the next test).
    # Joint 1 is the same (5.30e-3) either way. With the coupled model, the jacobian coupling
    # and the per-channel sigma differ by 0.13 % (joint 1) and 0.002 % (joint 2): sigma = (1, 1)
    # is stable for this M^-1 K and the direction shapes only the fast O(eps) transient
    # (docs/MIMO.md says so); 0.5 % holds that with room.
    coupled = _rms(_run(**{"plant.kind": "analytic"}))
    dec = _rms(_run(**{"plant.kind": "analytic", "system.nominal": "decentralized",
                       "controller.coupling": "none"}))
    sign = _rms(_run(**{"plant.kind": "analytic", "controller.coupling": "none"}))
    assert dec[1] > 1.5 * coupled[1]
    assert abs(dec[0] - coupled[0]) < 2e-5
    assert np.allclose(sign, coupled, rtol=5e-3)


_DECENTRALIZED = {"plant.kind": "analytic", "system.nominal": "decentralized",
                  "controller.coupling": "none"}


@pytest.mark.slow
def test_decentralized_fadi_tracks_as_coupled_with_joint_2s_observer_bound_raised():
    # Why the coupled model helps joint 2 (docs/MIMO.md). Decentralized, joint 2's rate
    # observer (order 2, c = (10, 1, 1), L = 30) must estimate a lumped term (the coupling
    # its one-link model leaves out) whose d'' stays above the observer's top gain
    # c_2 L = 30 rad/s^4 most of the time. Measured in these 5 s runs: its estimate is off by
    # 65 % of the term's RMS (21 rad/s^2). With L_5 = 100 (BOUND_L): 0.53 %, and joint 2
    # tracks to 1.234e-2 rad, 0.8 % better than the coupled model's 1.244e-2; joint 1's
    # estimate worsens from 0.095 % to 1.3 %, its tracking not (5.31e-3 against 5.30e-3).
    # The bounds: half the 65 %, four times the 0.53 %, 5 % of the coupled model's RMS.
    from fadi_mj.studies.report_mimo import BOUND_L, coupling_estimate

    rel = {}
    for key, over in (("shipped", _DECENTRALIZED),
                      ("bound", {**_DECENTRALIZED, "observer.L": list(BOUND_L)})):
        sc = fadi_mj.load(TRACK, {"horizon": HORIZON, **over})
        r = fadi_mj.run(sc)
        assert r.meta["status"] == "ok"
        err, size, _ = coupling_estimate(r, sc)
        rel[key] = (err[1] / size[1], _rms(r))
    coupled = _rms(_run(**{"plant.kind": "analytic"}))
    assert rel["shipped"][0] > 0.3 and rel["bound"][0] < 0.02
    assert rel["shipped"][1][1] > 1.5 * coupled[1]
    assert abs(rel["bound"][1][1] - coupled[1]) < 0.05 * coupled[1]
    assert abs(rel["bound"][1][0] - coupled[0]) < 0.05 * coupled[0]


@pytest.mark.slow
def test_the_joint_2_observer_misses_the_coupling_open_loop_too():
    # The closed loop's w2 and f_nom,5 replayed into a standalone order-2 observer
    # (FTDOBank, implicit, the loop's own feeding order): with the loop's L = 30 it gives the
    # loop's z5_1 bit for bit, and so the same miss; with L = 100 on the very same signal it
    # follows the lumped term. So the miss is the observer's, not a feedback of its estimate
    # into the signal. Measured over [1, 3] s: 69 % and 0.056 % of the lumped RMS (a 10 s run:
    # 61.6 % and 0.057 %); the bounds sit below half of the one and at 20 times the other.
    from fadi_mj.studies.report_mimo import replay_rate_observer

    sc = fadi_mj.load(TRACK, {"horizon": 3.0, **_DECENTRALIZED})
    res = fadi_mj.run(sc)
    keep = res.time >= 1.0
    z_loop = res.z[:, list(res.meta["z_labels"]).index("z5_1")]
    rel = {}
    for L in (30.0, 100.0):
        est, lumped = replay_rate_observer(res, sc, 4, L)
        if L == 30.0:
            assert np.array_equal(est, z_loop)
        rel[L] = np.sqrt(np.mean((est - lumped)[keep] ** 2) / np.mean(lumped[keep] ** 2))
    assert rel[30.0] > 0.3 and rel[100.0] < 0.012


@pytest.mark.slow
def test_abb_counterpart_tracks_as_well_without_observers():
    # Measured: ABB (no observers, unsaturated plant) 4.94e-3 / 1.197e-2 rad, a little better
    # than FADI's 5.30e-3 / 1.244e-2 under these mild disturbances (docs/MIMO.md says so).
    r = _run(**{"plant.kind": "analytic", "controller.kind": "abb"})
    rms = _rms(r)
    assert r.meta["status"] == "ok" and r.z.shape[1] == 0
    assert rms[0] < 6e-3 and rms[1] < 1.4e-2


@pytest.mark.slow
def test_payload_mismatch_is_estimated_and_tracked():
    # 0.5 kg against the model's 0.1 kg: measured 5.57e-3 / 3.68e-2 rad (coupled), joint 2's
    # error three times the matched run's, still tracking
    r = _run(str(ROOT / "scenarios" / "two_link_payload_mismatch.toml"),
             **{"plant.kind": "analytic"})
    assert r.meta["status"] == "ok"
    rms = _rms(r)
    assert rms[0] < 7e-3 and rms[1] < 5e-2


@pytest.mark.slow
def test_references_beyond_the_limits_lose_the_arm():
    # Honest: with references that need 15.8 V and 14.4 V of a 12 V supply, omega keeps the
    # applied input within M but the arm is lost (measured RMS 7.0 and 4.4 rad: it swings
    # over), the raw inputs at the limit 99.5 % and 95 % of the time.
    r = _run(str(ROOT / "scenarios" / "two_link_saturating.toml"), **{"plant.kind": "analytic"})
    assert r.meta["status"] == "ok"
    assert np.all(np.abs(r.u_applied) <= 12.0 + 1e-12)
    assert np.all(_rms(r) > 1.0)
    assert np.mean(np.abs(r.u[:, 0]) >= 12.0) > 0.9


@pytest.mark.slow  # a two-link loop: a compile of 1-3 minutes on 2 cores
def test_python_path_is_the_compiled_loop_on_mujoco():
    # the same generated functions uncompiled: bit-identical (measured 0.0)
    over = {"horizon": 0.02, "plant.kind": "mujoco"}
    a = fadi_mj.run(TRACK, over, kernel="python")
    b = fadi_mj.run(TRACK, over)
    assert a.meta["kernel"] == "python" and b.meta["kernel"] == "compiled"
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u)


@pytest.mark.parametrize("over,match", [
    ({"reference.y": "0.5*sin(t)"}, r"reference\.y: expected a list of 2 expressions"),
    ({"initial.u": [0.0, 1.0, 2.0]}, r"initial\.u: expected 2 entries"),
    ({"initial.alpha": [0.0, 0.0]}, r"initial\.alpha: expected 4 entries"),
    ({"controller.reading": "virtual"}, r"coupling: 'jacobian' needs the 'measured' reading"),
    ({"system.nominal": "rigid"}, r"system\.nominal: 'rigid' is not one of"),
    ({"plant.constants": {"mp": -1.0}}, r"plant\.constants\.mp: must be > 0"),
])
def test_bad_two_link_input_is_one_line_naming_the_key(over, match):
    with pytest.raises(ScenarioError, match=match):
        fadi_mj.load(TRACK, over)


@pytest.mark.slow  # a two-link loop: a compile of 1-3 minutes on 2 cores
def test_recording_has_a_stream_per_joint_and_both_links(tmp_path):
    # the two-link recording: per-output references, per-input raw/applied/limits, both
    # motors' streams, both links posed in 3D (the elbow moving with link 1) and the trace
    import rerun.chunk as rrc

    from tests.conftest import run_cli

    out = tmp_path / "r"
    p = run_cli("run", "two_link_track", "--plant", "analytic", "--set", "horizon=0.2",
                "--out", str(out))
    assert p.returncode == 0, p.stderr
    paths = {ch.entity_path for ch in rrc.RrdReader(str(out / "recording.rrd")).stream()}
    expected = {"/output/y1/reference", "/output/y2/reference", "/input/V1/raw",
                "/input/V2/applied", "/input/V2/limit_upper", "/controller/omega1",
                "/controller/omega2", "/controller/alpha4", "/states/x6/true",
                "/disturbances/d5/estimate", "/motors/m1/voltage", "/motors/m2/torque",
                "/scene/bodies/link1", "/scene/bodies/link2",
                "/scene/bodies/payload/payload_sphere", "/scene/payload_trace"}
    assert expected <= paths, expected - paths
    summary = json.loads((out / "summary.json").read_text())
    # the worst joint's RMS is the scalar; each joint's in per_output
    assert summary["rms_error"] is None  # 0.2 s: no sample in the [2 s, end] window
    assert len(summary["per_output"]["max_abs_error"]) == 2
    assert summary["max_abs_error"] == max(summary["per_output"]["max_abs_error"])


@pytest.mark.slow  # a two-link loop: a compile of 1-3 minutes on 2 cores
def test_compare_differences_are_per_input_and_output():
    from fadi_mj.studies.compare import pair_difference

    a = fadi_mj.run(TRACK, {"horizon": 0.2, "plant.kind": "analytic"})
    b = fadi_mj.run(TRACK, {"horizon": 0.2, "plant.kind": "mujoco"})
    d = pair_difference(a, b)
    assert {"u_1", "u_2", "tracking_error_1", "tracking_error_2"} <= set(d)
    # the two plants integrate the same arm by two discretizations (MuJoCo's split step,
    # the analytic plant's RK4 of the six-state f), the controller's fast start-up on top:
    # measured 4.6e-5 rad in these
    # 0.2 s of start-up transient (3.8e-7 rad in the RMS over 10 s, the report's), and
    # 0.10 V of V1's 8.7 V start-up peak
    assert d["tracking_error_2"]["max"] < 1e-4 and d["u_1"]["max"] < 0.3


def test_a_saturated_multi_input_divergence_names_each_limit():
    # the message's saturation branch with two inputs (it compared an array with a tuple)
    from fadi_mj.simulation import divergence_message

    ctrl = fadi_mj.load(TRACK).make_controller()
    ctrl.u = [50.0, 0.0]  # V1 past its 12 V limit
    msg = divergence_message("input u1", 1e7, 5.0, ctrl, 1e-4)
    assert "the input is saturated at |u| = 12/12 and cannot hold the plant" in msg


@pytest.mark.extras
def test_plot_draws_every_input_and_output():
    pytest.importorskip("matplotlib")
    import matplotlib

    matplotlib.use("Agg")
    r = fadi_mj.run(TRACK, {"horizon": 0.05, "plant.kind": "analytic"})
    axes = r.plot().get_axes()
    labels = [ln.get_label() for ln in axes[2].get_lines()]
    assert "$u$ V1 (raw)" in labels and "applied V2" in labels
    assert "$y_{r,2}$" in [ln.get_label() for ln in axes[0].get_lines()]
    assert axes[2].get_ylabel() == "input [V]"


def test_a_singular_jacobian_falls_back_to_the_channels_signs():
    # J_l singular (here zero): no polar factor; the level moves along diag(sigma_k), the
    # 'none' coupling's law, instead of along whatever the iteration left
    from fadi_mj.core.adi import level_direction

    P = fadi_mj.load(TRACK).make_controller().params
    J = np.zeros((3, 2, 2))
    U, T, w = np.full((2, 2), 7.0), np.zeros((2, 2)), np.zeros((2, 4))
    assert not polar_factor(J[1], U.copy(), T, w)
    level_direction(P, J, 1, U, T, w)
    assert np.array_equal(U, np.diag([P.sigma[1], P.sigma[4]]))
