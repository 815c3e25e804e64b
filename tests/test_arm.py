"""The one-link arm in MuJoCo against the constants, the analytic model and MuJoCo's dcmotor."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from fadi_mj.domains.arm import ArmParameters, arm_constants, arm_system
from fadi_mj.domains.arm.mujoco_plant import (
    MODEL_PATH,
    MujocoArmPlant,
    compile_model,
    joint_quantities,
)
from fadi_mj.plants import AnalyticPlant

THETAS = [0.0, 0.3, 1.0, math.pi / 2, 2.5, -1.2]
DT = 1e-4


@pytest.mark.parametrize("name", ["dawson1994", "as_printed"])
def test_compiled_model_equals_the_constants(name):
    # The compiled joint inertia (mj_fullM), gravity torque (qfrc_bias at rest) and damping equal
    # D K_tau, N K_tau sin(theta) and B K_tau of the set to round-off (1e-12 relative).
    p = arm_constants(name)
    D, N, B = p.coefficients()
    q = joint_quantities(p, THETAS)
    assert q["inertia"][0, 0] == pytest.approx(D * p.K_tau, rel=1e-12)
    np.testing.assert_allclose(q["gravity"], N * p.K_tau * np.sin(THETAS), rtol=1e-12, atol=1e-14)
    assert q["damping"][0] == pytest.approx(B * p.K_tau, rel=1e-12)


def test_as_printed_variant_has_the_papers_printed_D_and_N():
    # The paper prints D = 0.2456 and N = 1.948 (ALGORITHM.md); the variant's physics has them.
    p = arm_constants("as_printed")
    D, N, _ = p.coefficients()
    assert (D, N) == pytest.approx(ArmParameters().printed_coefficients()[:2], rel=1e-12)
    assert D == pytest.approx(0.2456, abs=1e-4) and N == pytest.approx(1.948, abs=1e-3)
    D0, N0, B0 = arm_constants("dawson1994").coefficients()
    assert (D0, N0, B0) == pytest.approx((0.08122, 3.1019, 0.018056), abs=1e-4)


def test_xml_as_written_is_the_dawson_set():
    # models/one_link_arm.xml holds the dawson1994 numbers itself (readable standalone); build_spec
    # re-applies them from ArmParameters. The file's own values agree to its 7 printed digits.
    m = mujoco.MjModel.from_xml_path(str(MODEL_PATH))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    M = np.zeros((1, 1))
    mujoco.mj_fullM(m, d, M)
    p = ArmParameters()
    assert M[0, 0] == pytest.approx(p.joint_inertia(), rel=1e-6)
    assert m.actuator_gear[0, 0] == p.K_tau
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert m.key("home").qvel[0] == 2.0


def _voltage(t):
    return 2.0 + 5.0 * math.sin(3.0 * t)


def _dists():
    return [lambda t, x: 1 + 0.2 * math.sin(2 * t) + x[0], lambda t, x: 3 + 0.1 * math.cos(t),
            lambda t, x: 0.5 * math.cos(35 * t)]


def _open_loop(plant, steps):
    xs = []
    for k in range(steps):
        xs.append(plant.state())
        plant.step(k * DT, DT, _voltage(k * DT))
    return np.array(xs)


@pytest.mark.slow  # each 10 s stepped from Python, 17 s on 2 cores: the quick run's budget
@pytest.mark.parametrize("with_disturbances", [False, True])
def test_open_loop_mujoco_matches_the_analytic_model(with_disturbances):
    # Same voltage into both plants for 2 s. Measured max differences: 5.8e-5 rad, 1.5e-4 rad/s,
    # 4.7e-5 A without disturbances; 3.0e-4, 2.8e-4, 1.4e-4 with them (theta grows to 27 rad then,
    # as nothing counters d_1). The gap is the O(dt) coupling of the Python motor (q_dot held over
    # a step) and of the mount held during mj_step; 1e-3 in each unit bounds both with margin.
    p = arm_constants("as_printed")
    dists = _dists() if with_disturbances else [lambda t, x: 0.0] * 3
    xa = _open_loop(AnalyticPlant(arm_system(p), dists, [0, 2, 1]), 20000)
    mj = MujocoArmPlant(p, dists, [0, 2, 1], dt=DT)
    xm = _open_loop(mj, 20000)
    assert np.abs(xa - xm).max() < 1e-3
    assert mj.warnings() == {}


@pytest.mark.slow  # 8-11 s on 2 cores: the quick run's 6-minute budget
def test_python_motor_matches_mujocos_dcmotor():
    # MuJoCo's <dcmotor> with inductance integrates the same L_a dI/dt + H I + K_m w = V (current
    # as its activation). Measured over 2 s: 3.0e-5 rad, 2.2e-4 rad/s, 3.5e-3 A apart; the
    # current's gap is the two schemes' O(dt) treatment of the fast electrical pole (H/L_a =
    # 200 1/s, dt H / L_a = 0.02). Tolerances: 1e-4 rad, 1e-3 rad/s, 1e-2 A.
    p = arm_constants("as_printed")
    m = compile_model(p, motor="dcmotor", dt=DT)
    d = mujoco.MjData(m)
    d.qvel[0], d.act[0] = 2.0, 1.0
    mj = MujocoArmPlant(p, [lambda t, x: 0.0] * 3, [0, 2, 1], dt=DT)
    diff = np.zeros(3)
    for k in range(20000):
        t = k * DT
        diff = np.maximum(diff, np.abs(np.array(mj.state()) - [d.qpos[0], d.qvel[0], d.act[0]]))
        d.ctrl[0] = _voltage(t)
        mujoco.mj_step(m, d)
        mj.step(t, DT, _voltage(t))
    assert diff[0] < 1e-4 and diff[1] < 1e-3 and diff[2] < 1e-2


def test_each_injection_produces_its_lumped_disturbance():
    # From the MuJoCo trajectory alone: d_1 = dtheta/dt - x_2, d_2 = dx_2/dt - f_2(x) (central
    # differences), d_3 from the exact discrete current step inverted for the effective voltage.
    # Over 0.5 s (theta stays small) the recovered d_i match the injected ones to 1e-5 rad/s,
    # 5e-3 rad/s^2 (the mount is held during a step: gravity lags by d_1 dt / 2) and 1e-6 A/s.
    p = arm_constants("as_printed")
    sysm = arm_system(p)
    dists = _dists()
    mj = MujocoArmPlant(p, dists, [0, 2, 1], dt=DT)
    xs = _open_loop(mj, 5000)
    decay = math.exp(-p.H * DT / p.L_a)
    err = np.zeros(3)
    for k in range(1, 4998, 7):
        t, x = k * DT, xs[k]
        der = (xs[k + 1] - xs[k - 1]) / (2 * DT)
        d1 = der[0] - x[1]
        d2 = der[1] - sysm.f(1, x, x[2])
        I_inf = (xs[k + 1][2] - decay * x[2]) / (1 - decay)
        d3 = (p.H * I_inf + p.K_m * x[1] - _voltage(t)) / p.L_a
        true = [f(t, x) for f in dists]
        err = np.maximum(err, np.abs(np.array([d1, d2, d3]) - true))
    assert err[0] < 1e-5 and err[1] < 5e-3 and err[2] < 1e-6


def test_energy_is_conserved_without_damping_and_drive():
    # No damping (B0 = 0), no current, no disturbances: a free swing from theta = 1 rad. MuJoCo's
    # RK4 at dt = 1e-4 keeps the total energy (its own energy flag) to 1e-9 relative over 2 s.
    p = dataclasses.replace(arm_constants("dawson1994"), B0=0.0)
    m = compile_model(p, dt=DT)
    d = mujoco.MjData(m)
    d.qpos[0] = 1.0
    mujoco.mj_forward(m, d)
    e0 = d.energy.sum()
    worst = 0.0
    for _ in range(20000):
        mujoco.mj_step(m, d)
        worst = max(worst, abs(d.energy.sum() - e0))
    assert worst < 1e-9 * abs(e0)
    assert all(w.number == 0 for w in d.warning)


def test_same_inputs_give_identical_arrays():
    p = arm_constants("as_printed")
    a = _open_loop(MujocoArmPlant(p, _dists(), [0, 2, 1], dt=DT), 3000)
    b = _open_loop(MujocoArmPlant(p, _dists(), [0, 2, 1], dt=DT), 3000)
    np.testing.assert_array_equal(a, b)
