"""The baseline controllers (LADRC, PID): each equal to a well-kept peer on the same sampled
signal, their design rules, and their runs on the shipped systems (docs/BASELINES.md)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

import fadi_mj
from fadi_mj.controllers import ladrc, pid
from fadi_mj.scenario import ScenarioError

H = 1e-3  # the peers' sample time [s]


def _signal(k: int) -> float:
    """A sampled measurement that moves, with a step in it: y_k."""
    t = k * H
    return 0.3 * math.sin(7.0 * t) + 0.05 * t + (0.2 if k > 150 else 0.0)


def _drive(part, steps: int, r: float) -> np.ndarray:
    """Step a part's own templates from Python with y_k = :func:`_signal` in x_1: the
    applied inputs."""
    CP, CS, CW = part.loop_args()
    code = part.loop_code()
    sample, advance = code.templates[0], code.templates[1]
    W = SimpleNamespace(y_ref=np.array([r]), dy_ref=np.zeros(1), u_applied=np.zeros(1))
    out = []
    for k in range(steps):
        xm = np.array([_signal(k), 0.0])
        sample(CP, CS, CW, W, None, xm, H, k == 0, False)
        out.append(W.u_applied[0])
        advance(CP, CS, CW, W, None, xm, H, False)
    return np.array(out)


@pytest.fixture(scope="module")
def numerical():
    return fadi_mj.load("numerical").nominal.system  # one input, |u| <= M = 10


@pytest.mark.parametrize("order", [1, 2])
def test_ladrc_equals_pyadrc_statespace(numerical, order):
    # pyadrc's StateSpace (Herbst's current-observer ESO, the same bandwidth
    # parameterization): fed the same y_k, its u_{k-1} our applied input, r = 1, limits +-10,
    # the ESO started at (y_0, 0, ...): every input equal to 1e-12 over 400 samples, through
    # the saturation (u reaches the limit) and the step at k = 150.
    pyadrc = pytest.importorskip("pyadrc")
    b0, w_cl, k_eso = 3.0, 8.0, 6.0
    part = ladrc.LadrcController(numerical, order, w_cl, k_eso, H, [0.0, 0.0], b0=[b0],
                                 feedforward=False)
    ours = _drive(part, 400, 1.0)
    peer = pyadrc.StateSpace(order, H, b0, w_cl, k_eso, m_lim=(-10.0, 10.0),
                             eso_init=(_signal(0),) + (0.0,) * order)
    u, theirs = 0.0, []
    for k in range(400):
        u = peer(_signal(k), u, 1.0)
        theirs.append(u)
    assert np.abs(ours).max() == pytest.approx(10.0)  # saturated at some samples
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-12)


def _shifted_charpoly(M, z):
    """The characteristic polynomial of the float matrix M in mu = lambda - z, computed
    exactly (Fractions, Faddeev-LeVerrier on M - z I): coefficients of mu^q ... mu^0."""
    from fractions import Fraction

    q = M.shape[0]
    B = [[Fraction(float(M[i, j])) - (Fraction(float(z)) if i == j else 0) for j in range(q)]
         for i in range(q)]
    coeffs = [Fraction(1)]
    Mk = [[Fraction(0)] * q for _ in range(q)]
    for k in range(1, q + 1):  # M_k = B (M_(k-1) + c_(k-1) I), c_k = -tr(B M_k... ) / k
        prev = [[Mk[i][j] + (coeffs[-1] if i == j else 0) for j in range(q)] for i in range(q)]
        Mk = [[sum(B[i][m] * prev[m][j] for m in range(q)) for j in range(q)]
              for i in range(q)]
        coeffs.append(-sum(Mk[i][i] for i in range(q)) / k)
    return coeffs


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_the_eso_poles_sit_where_asked(order):
    # Every pole of A_d - L C A_d at z = exp(-w_o h), at the arm's step (1e-4 s) and at 1e-5
    # s: the characteristic polynomial of the matrix as computed (floats), taken exactly in
    # mu = lambda - z, has its roots within 1 % of a = 1 - z of z, i.e. the continuous poles
    # within 1 % of -w_o (a q-fold root moves by eps^(1/q) under rounding: 1e-3 for q = 5).
    for h, w_o in ((1e-4, 25.0), (1e-5, 50.0)):
        z = math.exp(-w_o * h)
        A, _, C = ladrc.chain_matrices(order, h, 1.0)
        L = ladrc.observer_gain(order, h, z)
        D = np.array([h ** i for i in range(order + 1)])  # scaled coordinates x_i h^(i-1)
        Ms = (A - np.outer(L, C @ A)) * D[:, None] / D[None, :]
        mu = np.roots([float(c) for c in _shifted_charpoly(Ms, z)])
        assert np.abs(mu).max() < 0.01 * (1 - z), (h, np.abs(mu).max() / (1 - z))
    # and Ackermann's formula (used beyond n = 2) gives Herbst's closed forms (used for
    # n = 1, 2) to rounding
    z, h = 0.9, 1e-3
    for n in (1, 2):
        np.testing.assert_allclose(ladrc.observer_gain(n, h, z), ladrc.ackermann_gain(n, h, z),
                                   rtol=1e-10)


def test_pid_clamped_equals_simple_pid(numerical):
    # simple-pid: P on the error, I += K_i e dt clamped to the output limits, D on the
    # measurement without a filter, output clamped. Ours with antiwindup = clamp, N = inf,
    # b = 1, c = 0 and no bumpless start: every input equal to 1e-12 over 400 samples.
    simple_pid = pytest.importorskip("simple_pid")
    kp, ki, kd = 12.0, 40.0, 0.3
    part = pid.PidController(numerical, kp, ki, kd, math.inf, 1.0, 0.0, "clamp", 1.0, H,
                             bumpless=False)
    ours = _drive(part, 400, 1.0)
    peer = simple_pid.PID(kp, ki, kd, setpoint=1.0, output_limits=(-10.0, 10.0),
                          sample_time=None)
    theirs = [peer(_signal(k), dt=H) for k in range(400)]
    assert np.abs(ours).max() == pytest.approx(10.0)
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-12)


def test_pid_starts_bumpless_and_back_calculation_bleeds_the_integral(numerical):
    # bumpless: the first input is the one held before (initial.u = 2); back-calculation:
    # with the output saturated the integral settles where v exceeds M by no more than the
    # error's push over 1/T_t (I + P -> M + K_i e T_t), not growing without end like "none".
    part = pid.PidController(numerical, 5.0, 20.0, 0.0, 10.0, 1.0, 0.0, "backcalc",
                             0.05, H, bumpless=True, u0=2.0)
    CP, CS, CW = part.loop_args()
    W = SimpleNamespace(y_ref=np.array([10.0]), dy_ref=np.zeros(1), u_applied=np.zeros(1))
    xm = np.zeros(2)
    pid.pid_sample(CP, CS, CW, W, None, xm, H, True, False)
    assert W.u_applied[0] == pytest.approx(2.0)
    for _ in range(5000):  # 5 s of a constant error of 10: P = 50 alone is beyond M = 10
        pid.pid_advance(CP, CS, CW, W, None, xm, H, False)
        pid.pid_sample(CP, CS, CW, W, None, xm, H, False, False)
    # the fixed point of I' = K_i e + (M - P - I)/T_t: I = M - P + K_i e T_t = 10 - 50 + 10
    assert CS.I[0] == pytest.approx(-30.0, rel=1e-3)


def test_b0_rule_on_the_arm():
    # n = 3: 1/(D L_a); n = 2 leaves the current out, settled at V/H: 1/(D H), K_tau/(R J)
    # through the gear (the arm's D = J/K_tau). Central differences: 1e-6 relative.
    sc = fadi_mj.load("arm_as_printed")
    p = sc.nominal.params
    D = sc.nominal.system.kernel.params[0]
    sysn = sc.nominal.system
    assert ladrc.b0_rule(sysn, sc.initial.x, 0, 3) == pytest.approx(1 / (D * p.L_a), rel=1e-6)
    assert ladrc.b0_rule(sysn, sc.initial.x, 0, 2) == pytest.approx(1 / (D * p.H), rel=1e-6)
    with pytest.raises(ValueError, match=r"controller\.order: 4 is beyond chain 1's 3 states"):
        ladrc.b0_rule(sysn, sc.initial.x, 0, 4)


def test_switching_a_fadi_scenario_takes_the_rule(tmp_path):
    # --controller ladrc on a scenario written for FADI: FADI's keys and [observer] stay
    # FADI's; omega_c is the geometric mean of FADI's k = (1, 3, 5): 15^(1/3) rad/s
    sc = fadi_mj.load("arm_as_printed", {"controller.kind": "ladrc"})
    assert sc.controller.kind == "ladrc" and sc.observer is None
    assert sc.controller.omega_c == pytest.approx(15 ** (1 / 3))
    given = fadi_mj.load("arm_as_printed", {"controller.kind": "pid",
                                            "controller.omega_c": 4.0})
    assert given.controller.omega_c == 4.0
    # a key of neither kind, given, is still refused
    with pytest.raises(ScenarioError, match=r"controller\.eps: unknown key"):
        fadi_mj.load("arm_as_printed", {"controller.kind": "ladrc", "controller.eps": 0.1})


@pytest.mark.parametrize("kind,over,match", [
    ("ladrc", {"controller.order": 4}, r"controller\.order: 4 is beyond chain 1's 3 states"),
    ("ladrc", {"controller.omega_c": -1.0}, r"controller\.omega_c: must be > 0 rad/s"),
    ("ladrc", {"controller.k_eso": 0.0}, r"controller\.k_eso: must be > 0"),
    ("pid", {"controller.N": 0.0}, r"controller\.N: must be > 0"),
    ("pid", {"controller.T_t": "[-1.0]"}, r"controller\.T_t: expected 1 tracking times > 0 s"),
    ("pid", {"controller.antiwindup": '"both"'}, r"controller\.antiwindup: 'both' is not one of"),
    ("sta", {"controller.order": 2}, r"controller\.order: super-twisting needs a sliding "
                                     r"variable of relative degree one.*got r = 2 \(relative "
                                     r"degree 2\)"),
    ("sta", {"controller.L": "[-2.0]"}, r"controller\.L: expected 1 bounds > 0"),
])
def test_bad_baseline_input_is_one_line_and_nothing_written(capsys, tmp_path, kind, over,
                                                           match):
    import re

    from fadi_mj import cli

    sets = [f"--set={k}={v}" for k, v in over.items()]
    assert cli.main(["run", "arm_as_printed", "--controller", kind, *sets, "--out",
                     str(tmp_path / "x")]) == 2  # in this process: the CLI's own path
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and re.search(match, err), err
    assert not (tmp_path / "x" / "trajectory.npz").exists()


# ---------------------------------------------------------------- on the shipped systems ---
#: (scenario, plant, horizon [s]) of each shipped family a baseline runs on, uncompiled (the
#: quick tier compiles no loop of its own: the compiled runs are the slow tests below).
FAMILIES = [("arm_as_printed", "mujoco", 0.2), ("numerical", "analytic", 0.02),
            ("two_link_track", "analytic", 0.05)]
#: The blocks each kind records, by name.
BLOCKS = {"ladrc": ("eso",), "pid": ("integral", "derivative"), "sta": ("sliding", "twisting")}


@pytest.mark.parametrize("kind", ["ladrc", "pid", "sta"])
@pytest.mark.parametrize("name,plant,horizon", FAMILIES)
def test_every_baseline_runs_on_every_shipped_system(kind, name, plant, horizon):
    # decentralized on the two-link arm: one loop per input; the same limits as FADI's
    sc = fadi_mj.load(name, {"controller.kind": kind, "plant.kind": plant, "horizon": horizon,
                             "output.kernel": "python"})
    r = fadi_mj.run(sc)
    m = sc.nominal.system.m
    assert r.meta["status"] == "ok" and r.meta["controller"] == kind
    assert set(r.controller) == set(BLOCKS[kind])
    for block in BLOCKS[kind]:
        assert r.controller[block].shape[0] == r.t.shape[0]
        assert np.isfinite(r.controller[block]).all()
    M = np.array(sc.nominal.system.limits)
    assert (np.abs(r.u_applied) <= M + 1e-12).all()  # saturated like FADI's input
    np.testing.assert_array_equal(r.u_applied, np.clip(r.u, -M, M))
    assert r.u.shape[1] == m


def test_ladrc_records_its_estimates_with_units(tmp_path):
    from fadi_mj.recording import load_recording

    out = tmp_path / "r"
    fadi_mj.run("arm_as_printed", {"horizon": 0.4, "output.kernel": "python"},
                controller="ladrc", out=out)
    rec = load_recording(out / "recording.rrd")
    names = {k: s.name for k, s in rec.select("controller/*").items()}
    assert names == {"controller/y_hat": "y_hat [rad]", "controller/y_hat_d1": "y_hat_d1 [rad/s]",
                     "controller/f_hat": "f_hat [rad/s^2]"}
    # the ESO starts at (theta(0), 0, 0) while dtheta/dt(0) = 2 rad/s: after its transient
    # (1/omega_o = 41 ms; the motor's lag is unmodelled at order 2) y^ follows theta, measured
    # within 2.6 mrad from t = 0.3 s
    y, t = rec["states/x1/true"].values, rec["states/x1/true"].t
    late = t >= 0.3
    np.testing.assert_allclose(rec["controller/y_hat"].values[late], y[late], atol=4e-3)
    back = fadi_mj.load_result(out)
    assert back.units()["eso"] == ["rad", "rad/s", "rad/s^2"]


@pytest.mark.slow  # three loop modules of their own: 30-40 s of compiling each
@pytest.mark.parametrize("kind", ["ladrc", "pid", "sta"])
def test_compiled_baselines_equal_their_python_path(kind):
    sc = fadi_mj.load("arm_as_printed", {"controller.kind": kind, "horizon": 0.05})
    a = fadi_mj.run(sc, kernel="python")
    b = fadi_mj.run(sc, kernel="compiled")
    assert b.meta["kernel"] == "compiled"
    for k in ("x", "u", "u_applied"):
        np.testing.assert_array_equal(a.arrays()[k], b.arrays()[k])
    for k in BLOCKS[kind]:
        np.testing.assert_array_equal(a.controller[k], b.controller[k])


def test_sta_gains_are_moreno_osorios():
    from fadi_mj.controllers import sta

    # k_1 = 1.5 sqrt(L), k_2 = 1.1 L; the rule's L = b0 M omega_c on the printed arm, with
    # b0 of the whole chain (s = e'' + 2 lam e' + lam^2 e has relative degree one in V)
    assert sta.moreno_osorio(4.0) == (3.0, 4.4)
    sc = fadi_mj.load("arm_as_printed", {"controller.kind": "sta"})
    part = sc.make_controller()
    assert part.order == 3
    b0 = ladrc.b0_rule(sc.nominal.system, sc.initial.x, 0, 3)
    L = b0 * 10.0 * 15 ** (1 / 3)
    assert part.params.k2[0] == pytest.approx(1.1 * L) and part.params.k1[0] == pytest.approx(
        1.5 * math.sqrt(L))


def test_a_baseline_scenario_file_extends_a_fadi_one(tmp_path):
    # a file naming ladrc that extends a FADI scenario does not inherit FADI's gains or its
    # [observer]; omega_c follows from them by the rule unless the file gives it
    f = tmp_path / "lad.toml"
    f.write_text('extends = "arm_as_printed"\n[controller]\nkind = "ladrc"\nk_eso = 5.0\n')
    sc = fadi_mj.load(str(f))
    assert (sc.controller.kind, sc.controller.k_eso, sc.observer) == ("ladrc", 5.0, None)
    assert sc.controller.omega_c == pytest.approx(15 ** (1 / 3))
    g = tmp_path / "pid.toml"
    g.write_text('extends = "arm_as_printed"\n[controller]\nkind = "pid"\nomega_c = 3.0\n')
    assert fadi_mj.load(str(g)).controller.omega_c == 3.0


def test_compare_takes_the_baselines():
    # fadi-mj compare --controllers fadi,ladrc: each run on its own kind's blocks, the pair's
    # difference computed like any other
    cmp = fadi_mj.compare("arm_as_printed", {"horizon": 0.05, "output.kernel": "python"},
                          plants=["analytic"], controllers=["fadi", "ladrc"])
    assert set(cmp.runs) == {"run/analytic/fadi", "run/analytic/ladrc"}
    assert set(cmp.runs["run/analytic/ladrc"].controller) == {"eso"}
    assert "alpha" in cmp.runs["run/analytic/fadi"].controller
    assert "run/analytic/fadi vs run/analytic/ladrc" in cmp.pairs
    with pytest.raises(ValueError, match=r"controllers: lqr not in fadi, abb, ladrc, pid, sta"):
        fadi_mj.compare("arm_as_printed", plants=["analytic"], controllers=["lqr"])


def test_the_cascade_tracks_the_current_its_outer_loop_asks(tmp_path):
    # the drive's cascade on the arm: the outer PID's output is the current's reference,
    # which the inner PI (pole-zero cancellation at 10 omega_c = 24.7 rad/s) tracks; both
    # loops record their states. Measured without disturbances over [0.3, 0.5] s: RMS(i -
    # i_ref) = 0.346 A against RMS(i_ref) = 1.87 A, the inner loop's lag behind a reference
    # that the outer D term moves fast and the back-EMF it integrates away (pinned to 1 %).
    sc = fadi_mj.load("arm_as_printed", {"controller.kind": "pid", "controller.cascade": True,
                                         "horizon": 0.5, "output.kernel": "python",
                                         "plant.kind": "analytic",
                                         "disturbance.d": ["0", "0", "0"]})
    r = fadi_mj.run(sc)
    assert set(r.controller) == {"integral", "derivative", "inner_reference", "inner_integral"}
    assert r.units()["inner_reference"] == ["A"] and r.units()["integral"] == ["A"]
    i, iref, t = r.x[:, 2], r.inner_reference[:, 0], r.t[:, 0]
    late = t >= 0.3
    assert np.sqrt(np.mean((i[late] - iref[late]) ** 2)) == pytest.approx(0.346, rel=0.01)
    assert np.sqrt(np.mean(iref[late] ** 2)) == pytest.approx(1.87, rel=0.01)
    p = sc.make_controller().params
    D, La, H = (sc.nominal.system.kernel.params[0], sc.nominal.params.L_a,
                sc.nominal.params.H)
    w_i = 10 * 15 ** (1 / 3)
    assert p.ikp[0] == pytest.approx(w_i * La, rel=1e-6)  # omega_i / b_i, b_i = 1/L_a
    assert p.iki[0] == pytest.approx(w_i * H, rel=1e-6)  # omega_i a_i / b_i, a_i = H/L_a
    assert p.kp[0] == pytest.approx(3 * 15 ** (2 / 3) * D, rel=1e-6)  # outer b0 = 1/D
    with pytest.raises(ScenarioError, match=r"controller\.cascade: needs chains of 3 states"):
        fadi_mj.load("numerical", {"controller.kind": "pid", "controller.cascade": True})
