"""The two-link arm (issue 14): the analytic model is MuJoCo's model of models/two_link_arm.xml,
its analytic twin integrates what the MuJoCo plant integrates, the kernels' slot derivatives
are those of f, and the proposed references need what the motors can (or cannot) give."""

from __future__ import annotations

import math
from collections import namedtuple

import mujoco
import numpy as np
import pytest

from fadi_mj import expr
from fadi_mj.core.system import PureFeedbackSystem, SystemKernel, kernel_channel_function
from fadi_mj.domains.two_link.model import (
    REFERENCES,
    STATE_LABELS,
    STATE_UNITS,
    TWO_LINK_EXTRA_LABELS,
    TwoLinkParameters,
    reference,
    reference_expressions,
    required_voltage,
    two_link_analytic_extras,
    two_link_decoupled_dfds,
    two_link_decoupled_f,
    two_link_dfds,
    two_link_dfdsj,
    two_link_extras_constants,
    two_link_f,
    two_link_params,
    two_link_split_step,
)
from fadi_mj.domains.two_link.mujoco_loop import mujoco_two_link_extras
from fadi_mj.domains.two_link.mujoco_plant import MujocoTwoLinkPlant
from fadi_mj.plants import AnalyticPlant
from fadi_mj.plants.base import OpenLoop

DT = 1e-4
P = TwoLinkParameters()
PK = np.array(two_link_params(P))
X0 = (0.2, 0.0, 0.0, -0.3, 0.0, 0.0)


def _voltages(t):
    """The open-loop test's terminal voltages [V]."""
    return 3.0 * math.sin(2.0 * t), -2.0 * math.cos(3.0 * t) + 1.0


def _random_states(n, seed=7):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = rng.uniform(-math.pi, math.pi, 2)
        w = rng.uniform(-6.0, 6.0, 2)
        i = rng.uniform(-3.0, 3.0, 2)
        V = rng.uniform(-12.0, 12.0, 2)
        x = np.array([q[0], w[0], i[0], q[1], w[1], i[1]])
        # the slots of the plant: s_k = x_{k+1} in a chain, the voltage at its top
        s = np.array([x[1], x[2], V[0], x[4], x[5], V[1]])
        yield x, s


def test_mjcf_is_the_analytic_model():
    # At random states, M(q) (armatures included) equals MuJoCo's mj_fullM, g(q) + C(q, w) w
    # equals qfrc_bias (and g alone, at w = 0) and B w equals -qfrc_passive; the actuators'
    # gears are N_j k_t and the armatures J_m N^2. Measured: 6e-16 relative. The file's
    # constants are written to 16-17 significant digits, and the two computations (MuJoCo's
    # composite-rigid-body recursion, the closed form) round differently: 1e-10 leaves room
    # for that and nothing else (a wrong digit in the file is > 1e-9).
    plant = MujocoTwoLinkPlant(P)
    m, d = plant.model, plant.data
    np.testing.assert_allclose(m.actuator_gear[:, 0], P.torque_gains(), rtol=1e-12)
    np.testing.assert_allclose(m.dof_armature, P.armatures(), rtol=1e-12)
    full = np.zeros((m.nv, m.nv))
    for x, _ in _random_states(50):
        q, w = x[[0, 3]], x[[1, 4]]
        d.qpos[:] = q
        d.qvel[:] = w
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, full)
        np.testing.assert_allclose(full, P.mass_matrix(q), rtol=1e-10, atol=0)
        bias = P.bias(q, w)
        assert np.abs(d.qfrc_bias - bias).max() <= 1e-10 * np.abs(bias).max()
        np.testing.assert_allclose(-d.qfrc_passive, P.damping(w), rtol=1e-10, atol=1e-15)
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        grav = P.gravity(q)
        assert np.abs(d.qfrc_bias - grav).max() <= 1e-10 * np.abs(grav).max()
    assert plant.warnings() == {}


def _plain_rk4_plant(x0):
    """The project's analytic plant (classical RK4 of dx/dt = f(x, v), v held) on the full
    six-state f, with the two chains' slots."""
    pk = two_link_params(P)
    system = PureFeedbackSystem(
        n=6, f=kernel_channel_function(two_link_f, pk, 6), sigma=(1,) * 6, M=(P.M, P.M),
        state_labels=STATE_LABELS, state_units=STATE_UNITS, input_label=("V1", "V2"),
        input_unit=("V", "V"), name="two_link", chains=(3, 3),
        kernel=SystemKernel(two_link_f, pk, dfds=two_link_dfds))
    return AnalyticPlant(system, [expr.parse(0)] * 6, x0)


@pytest.mark.slow  # 11 s stepped from Python
def test_split_twin_integrates_what_mujoco_integrates():
    # Open loop for 2 s at dt = 1e-4 under V1 = 3 sin 2t, V2 = 1 - 2 cos 3t (held over each
    # step). MuJoCo's RK4 takes the mechanics with the actuator torques held over the step and
    # the plant steps the currents exactly for the rates held; the twin does the same split
    # (two_link_split_step). Measured max |dq|: 1.1e-16 rad (the same arithmetic up to
    # rounding), so 1e-6 rad (the brief's bound) holds with ten orders to spare; the currents
    # agree alike.
    mj = MujocoTwoLinkPlant(P, X0)
    twin = np.array(X0)
    xs, kk = np.zeros(6), np.zeros((4, 4))
    plain = _plain_rk4_plant(X0)
    run_plain = OpenLoop(plain)
    split = plain_gap = 0.0
    for n in range(int(round(2.0 / DT))):
        t = n * DT
        V1, V2 = _voltages(t)
        mj.step(V1, V2, DT)
        two_link_split_step(twin, V1, V2, DT, PK, xs, kk)
        run_plain.step(t, DT, (V1, V2))
        x = mj.state()
        split = max(split, abs(x[0] - twin[0]), abs(x[3] - twin[3]))
        plain_gap = max(plain_gap, abs(x[0] - plain.x[0]), abs(x[3] - plain.x[3]))
        assert abs(x[2] - twin[2]) <= 1e-9 and abs(x[5] - twin[5]) <= 1e-9
    assert split <= 1e-6
    # The project's plain RK4 of the full six-state f is another discretization (the current
    # in the RK4 stages, L/R = 0.10 ms against the 0.1 ms step): measured 9.8e-5 rad from
    # MuJoCo over the 2 s. Reported, not bounded.
    print(f"\nmax |dq| over 2 s: split twin {split:.2e} rad, plain RK4 {plain_gap:.2e} rad")
    assert math.isfinite(plain_gap) and abs(mj.state()[0] - X0[0]) > 0.1  # it did move


def test_loop_templates_step_as_the_python_plant():
    # The compiled loop's templates (mujoco_loop.py, run through OpenLoop, compiled where numba
    # is) take the Python step's arithmetic: bit-identical states and poses without
    # disturbances.
    a, b = MujocoTwoLinkPlant(P, X0), MujocoTwoLinkPlant(P, X0)
    loop = b.open_loop()
    for n in range(500):
        t = n * DT
        V = _voltages(t)
        a.step(*V, DT)
        loop.step(t, DT, V)
        assert np.array_equal(a.state(), b.state())
    assert np.array_equal(a.data.xpos, b.data.xpos)
    assert np.array_equal(a.data.xquat, b.data.xquat)


@pytest.mark.parametrize("channel", [0, 1, 2, 3, 4, 5])
def test_loop_templates_inject_the_disturbances(channel):
    # A constant d_k on one channel, from the same state as an undisturbed twin plant, moves
    # that channel's derivative by d_k over one step: the angles by d dt (a rate offset,
    # Heun's rule: exact for a constant d), the rates by d dt (joint torques M(q) d with q at
    # the step's start; M(q) changes by O(dt |w|) = 2e-4 relative over the step: measured
    # relative gaps 1.6e-5 and 1.2e-4, cross-talk to the other rate 1.9e-4 of d dt; 1e-3),
    # the currents as the voltage L d (exact: the same arithmetic as V + L d).
    d_k = 0.7
    x0 = (0.4, 1.5, 0.3, -0.6, -2.0, -0.2)
    dist = [expr.parse(0)] * 6
    dist[channel] = expr.parse(d_k)
    a = MujocoTwoLinkPlant(P, x0)
    b = MujocoTwoLinkPlant(P, x0, disturbances=dist)
    V = (2.0, -1.0)
    if channel in (2, 5):
        j = channel // 3
        Va = list(V)
        Va[j] += P.L_a * d_k
        a.step(*Va, DT)
        b.open_loop().step(0.0, DT, V)
        assert np.array_equal(a.state(), b.state())
        return
    a.step(*V, DT)
    b.open_loop().step(0.0, DT, V)
    gap = b.state() - a.state()
    want = np.zeros(6)
    want[channel] = d_k * DT
    if channel in (0, 3):
        np.testing.assert_allclose(gap, want, rtol=1e-9, atol=1e-15)
    else:
        np.testing.assert_allclose(gap[channel], d_k * DT, rtol=1e-3)
        other = 4 if channel == 1 else 1
        assert abs(gap[other]) < 1e-3 * d_k * DT  # no cross-talk: M(q) d, not diag(M) d
        assert abs(gap[channel - 1]) < DT * d_k * DT  # angles only through the rate


def test_extras_on_both_plants_agree():
    # The analytic plant's extras (poses from the kinematics, quaternions about -y) equal
    # MuJoCo's xpos/xquat of the same state: to rounding (1e-12 m).
    x = np.array([0.7, 0.0, 0.4, -1.1, 0.0, -0.3])
    plant = MujocoTwoLinkPlant(P, x)
    width = sum(len(v) for v in TWO_LINK_EXTRA_LABELS.values())
    rows = np.zeros((2, width))
    v, dv = np.array([1.0, -2.0]), np.zeros(6)
    PL = namedtuple("PL", "ec")(np.array(two_link_extras_constants(P)))
    two_link_analytic_extras(PL, rows, 0, 0, 0.0, x, v, dv)
    mujoco_two_link_extras(plant.loop_data(), rows, 1, 0, 0.0, x, v, dv)
    np.testing.assert_allclose(rows[0], rows[1], rtol=0, atol=1e-12)
    poses = plant.poses()
    np.testing.assert_allclose(poses["payload"][0], rows[0, 9:12], atol=1e-12)
    assert rows[0, 2] == pytest.approx(P.torque_gains()[0] * 0.4)


def test_slot_derivatives_are_those_of_f():
    # two_link_dfds (df_k/ds_k) and two_link_dfdsj (df_k/ds_j, all 36 pairs) equal central
    # differences of two_link_f. f is affine in every slot, so the differences are exact but
    # for rounding (~eps |f| / h = 1e-12 relative here); the brief's 1e-6 relative (on a
    # scale of 1 for the zero entries) is far above that and far below any wrong term. Same
    # for the decentralized model's two_link_decoupled_dfds.
    for x, s in _random_states(20, seed=3):
        for k in range(6):
            assert two_link_dfdsj(k, k, x, s, PK) == two_link_dfds(k, x, s, PK)
            for j in range(6):
                h = 1e-3 * max(1.0, abs(s[j]))
                hi, lo = s.copy(), s.copy()
                hi[j] += h
                lo[j] -= h
                num = (two_link_f(k, x, hi, PK) - two_link_f(k, x, lo, PK)) / (2.0 * h)
                ana = two_link_dfdsj(k, j, x, s, PK)
                assert ana == pytest.approx(num, rel=1e-6, abs=1e-6)
            h = 1e-3 * max(1.0, abs(s[k]))
            hi, lo = s.copy(), s.copy()
            hi[k] += h
            lo[k] -= h
            num = (two_link_decoupled_f(k, x, hi, PK) - two_link_decoupled_f(k, x, lo, PK)) \
                / (2.0 * h)
            assert two_link_decoupled_dfds(k, x, s, PK) == pytest.approx(num, rel=1e-6)
        # the cross terms are there, of the sign of -M12 ([M^-1]_12 = -M12 / det M)
        m12 = P.mass_matrix(x[[0, 3]])[0, 1]
        assert two_link_dfdsj(1, 4, x, s, PK) * m12 < 0
        assert two_link_dfdsj(4, 1, x, s, PK) * m12 < 0
        # all the diagonal control directions are positive (Assumption 2)
        assert all(two_link_dfds(k, x, s, PK) > 0 for k in range(6))


def test_required_voltage_of_the_proposed_references():
    # Inverse dynamics of the two references over 8 s (four periods of the slowest joint):
    # two_link_track needs at most 70 % of M = 12 V at every instant on both joints (measured
    # peaks 3.08 V and 1.66 V, 26 % and 14 %); two_link_saturating needs more than M on both
    # (measured 15.8 V and 14.4 V, above M 24 % and 34 % of the time).
    t = np.linspace(0.0, 8.0, 80001)
    peaks = {}
    for name in REFERENCES:
        q, dq, ddq = reference(name, t)
        peaks[name] = np.abs(required_voltage(t, q, dq, ddq, P)).max(axis=0)
    assert (peaks["two_link_track"] < 0.7 * P.M).all()
    assert (peaks["two_link_saturating"] > P.M).all()
    # the expressions the scenarios will hold are the same functions of t
    for name in REFERENCES:
        q = reference(name, t[:50])[0]
        for j, text in enumerate(reference_expressions(name)):
            tree = expr.parse(text, key="reference").tree
            assert [expr.evaluate(tree, float(tt)) for tt in t[:50]] == pytest.approx(
                q[:, j], rel=1e-14, abs=1e-15)


@pytest.mark.parametrize("name,bound", [("two_link_track", 1e-4),
                                        ("two_link_saturating", 1e-3)])
def test_required_voltage_drives_the_arm_along_the_reference(name, bound):
    # Fed open loop (unsaturated) into the twin of the MuJoCo plant from the reference's
    # initial state, the required voltages make q follow the reference over 2 s: measured
    # 9.8e-6 rad (track) and 1.3e-4 rad (saturating), the gap being V held over each step,
    # the currents' difference quotient and the plant's split; bounds about 8-10x those.
    n = int(round(2.0 / DT))
    t = np.arange(n + 1) * DT
    q, dq, ddq = reference(name, t)
    V = required_voltage(t, q, dq, ddq, P)
    tau0 = P.mass_matrix(q[0]) @ ddq[0] + P.bias(q[0], dq[0]) + P.damping(dq[0])
    i0 = tau0 / np.array(P.torque_gains())
    x = np.array([q[0, 0], dq[0, 0], i0[0], q[0, 1], dq[0, 1], i0[1]])
    xs, kk = np.zeros(6), np.zeros((4, 4))
    err = 0.0
    for k in range(n):
        two_link_split_step(x, V[k, 0], V[k, 1], DT, PK, xs, kk)
        err = max(err, abs(x[0] - q[k + 1, 0]), abs(x[3] - q[k + 1, 1]))
    assert err < bound


def test_decoupled_model_is_the_coupled_one_on_the_diagonal():
    # Sanity of the decentralized nominal model. Its inertias are M11 at q2 = 0 and M22; with
    # w = 0 and q2 = 0 the coupled arm's joint 1 accelerates as the decoupled one when joint 2
    # is held (its current chosen so that dw2/dt = 0): M11 a1 = tau1 - g1(q1, 0) then, and
    # g1(q1, 0) = (G1 + G2) sin q1 is the decoupled gravity. Likewise joint 2 at q1 = 0 with
    # joint 1 held. The same arithmetic in other orders: 1e-12 relative.
    D1, D2 = P.decoupled_inertias()
    M0 = P.mass_matrix(np.zeros(2))
    assert (D1, D2) == pytest.approx((M0[0, 0], M0[1, 1]), rel=1e-15)
    K1, K2 = P.torque_gains()
    for q_free in np.linspace(-2.5, 2.5, 11):
        for i_own in (-1.5, 0.0, 0.8):
            # joint 1 free at q1 = q_free, q2 = 0; joint 2 held
            x = np.array([q_free, 0.0, i_own, 0.0, 0.0, 0.0])
            s = np.array([0.0, i_own, 0.0, 0.0, 0.0, 0.0])
            a1 = two_link_decoupled_f(1, x, s, PK)
            tau2 = P.gravity(x[[0, 3]])[1] + M0[1, 0] * a1  # what holds joint 2
            s[4] = x[5] = tau2 / K2
            assert two_link_f(4, x, s, PK) == pytest.approx(0.0, abs=1e-12)
            assert two_link_f(1, x, s, PK) == pytest.approx(a1, rel=1e-12, abs=1e-12)
            # joint 2 free at q2 = q_free, q1 = 0; joint 1 held
            x = np.array([0.0, 0.0, 0.0, q_free, 0.0, i_own])
            s = np.array([0.0, 0.0, 0.0, 0.0, i_own, 0.0])
            a2 = two_link_decoupled_f(4, x, s, PK)
            Mq = P.mass_matrix(x[[0, 3]])
            tau1 = P.gravity(x[[0, 3]])[0] + Mq[0, 1] * a2
            s[1] = x[2] = tau1 / K1
            assert two_link_f(1, x, s, PK) == pytest.approx(0.0, abs=1e-12)
            assert two_link_f(4, x, s, PK) == pytest.approx(a2, rel=1e-12, abs=1e-12)
    # the kinematic and electrical channels are the coupled model's, everywhere
    for x, s in _random_states(5):
        for k in (0, 2, 3, 5):
            assert two_link_decoupled_f(k, x, s, PK) == two_link_f(k, x, s, PK)
