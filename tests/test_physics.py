"""Physics the analytic model leaves out, and the voltage a perfect tracker needs: each option
changes the result in the direction physics predicts."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from fadi_mj import expr
from fadi_mj.domains.arm import arm_constants
from fadi_mj.domains.arm.analysis import perfect_tracking_trees, voltage_summary
from fadi_mj.domains.arm.mujoco_plant import ExtraPhysics, MujocoArmPlant, compile_model
from fadi_mj.plants import AnalyticPlant
from fadi_mj.runner import run_scenario
from fadi_mj.scenario import load

DT = 1e-4


@pytest.mark.parametrize("name", ["arm_as_printed", "arm_dawson"])
def test_perfect_tracking_voltage_inverts_the_model(name):
    # Fed open loop into the analytic plant from the inverted initial state, the symbolic
    # V(t) makes theta follow y_r: measured 6e-5 rad (printed) and 4e-5 rad (dawson) over 1 s,
    # the gap being RK4 with V held over each step and the open loop's instability. 1e-3 rad.
    sc = load(name)
    tr = perfect_tracking_trees(sc)
    x0 = [expr.evaluate(tr[k], 0.0) for k in ("theta", "omega", "current")]
    plant = AnalyticPlant(sc.true.system, sc.disturbance_exprs, x0)
    err = 0.0
    for k in range(10000):
        t = k * DT
        err = max(err, abs(plant.x[0] - expr.evaluate(tr["theta"], t)))
        plant.step(t, DT, expr.evaluate(tr["voltage"], t))
    assert err < 1e-3


def test_needed_voltage_explains_the_two_constant_sets():
    # Printed constants: a perfect tracker needs at most 3.5 V (M = 10 V is never reached);
    # Dawson's: 12.4 V at peak and more than M 30 % of the time, which is why FADI saturates
    # 85 % of the run there. Bands of +-5 % around the measured values.
    printed, dawson = voltage_summary(load("arm_as_printed")), voltage_summary(load("arm_dawson"))
    assert printed["max_abs_V"] == pytest.approx(3.54, rel=0.05)
    assert printed["fraction_above_M"] == 0.0
    assert dawson["max_abs_V"] == pytest.approx(12.4, rel=0.05)
    assert dawson["fraction_above_M"] == pytest.approx(0.30, abs=0.03)


@pytest.mark.slow  # its own loop module: a compile of 10-40 s
def test_heavier_payload_needs_more_voltage():
    base = voltage_summary(load("arm_as_printed"))
    heavy = voltage_summary(load("arm_heavy_payload"))
    assert heavy["rms_V"] > 2 * base["rms_V"]  # measured 5.75 V against 1.63 V
    assert heavy["max_abs_V"] > base["max_abs_V"]


def _free_swing(physics=None, integrator="rk4", dt=DT, p=None, seconds=3.0):
    """Open loop, terminal shorted (V = 0), from theta = 1 rad at rest, no disturbances."""
    p = p or arm_constants("as_printed")
    physics = physics or ExtraPhysics()
    zero = [lambda t, x: 0.0] * 3
    plant = MujocoArmPlant(p, zero, [1.0, 0.0, 0.0], integrator=integrator, dt=dt,
                           physics=physics)
    th = []
    for k in range(int(round(seconds / dt))):
        plant.step(k * dt, dt, 0.0)
        th.append(plant.state()[0])
    return np.array(th), plant


@pytest.mark.slow  # two 3 s free swings stepped from Python: 19 s of the quick run
def test_friction_lowers_the_free_swing_amplitude():
    # Coulomb friction takes energy out every swing: over the last second of a 3 s free swing
    # the amplitude is smaller with 0.05 N m of friction than without.
    free, _ = _free_swing()
    rough, plant = _free_swing(ExtraPhysics(friction=0.05))
    last = slice(-10000, None)
    assert np.abs(rough[last]).max() < 0.9 * np.abs(free[last]).max()
    assert plant.warnings() == {}


@pytest.mark.slow  # its own loop module: a compile of 10-40 s
def test_joint_limit_holds_the_arm_at_the_stop():
    # arm_joint_limit: end stops at [-0.5, 1.5] rad on a still mount, the reference runs to
    # 2 rad. The joint angle stays within the stops (the solver's soft constraint lets it in by
    # < 0.01 rad); without the stops the same run goes past 1.5 rad.
    limited = run_scenario(load("arm_joint_limit", ["horizon=2"]))
    free = run_scenario(load("arm_joint_limit", ["horizon=2", "plant.joint_range=[]"]))
    q = limited.x[:, 0] - np.nan_to_num(limited.extras["pose"][:, 0])
    assert q.max() < 1.5 + 0.01 and q.min() > -0.5 - 0.01
    assert q.max() > 1.49  # it does reach the stop
    assert free.x[:, 0].max() > 1.6


def test_dynamic_mount_adds_the_inertial_torque():
    # With the mount a driven body, the link and payload (inertia D K_tau - J about the pivot)
    # feel the mount's angular acceleration dd_1/dt: the joint gets an extra acceleration
    # -c dd_1/dt, c = (D K_tau - J) / (D K_tau). MuJoCo's armature J (the rotor) acts on the
    # joint's relative motion only, so the rotor's share is not in it: c = 0.226 for the
    # printed set, whose rotor is 0.171 of 0.221 kg m^2 (ALGORITHM.md's -D K_tau dd_1/dt would
    # be c = 1). The FTDO of channel 2 therefore estimates d_2 - c dd_1/dt: over t >= 1 s its
    # RMS distance to that (measured 1.3e-4) is far below its distance to d_2 (0.28) or to
    # d_2 - dd_1/dt (0.95).
    sc = load("arm_dynamic_mount", ["horizon=4"])
    res = run_scenario(sc)
    c = 1.0 - sc.true.params.J / sc.true.params.joint_inertia()
    assert c == pytest.approx(0.226, abs=0.002)
    t = res.t[:, 0]
    dd1 = 0.4 * np.cos(2 * t) + np.gradient(res.x[:, 0], t)
    w = t >= 1.0
    z21 = res.d_hat[w, 1]

    def rms(target):
        return np.sqrt(np.mean((z21 - target) ** 2))

    near = rms(res.d[w, 1] - c * dd1[w])
    assert near < 0.01 * rms(res.d[w, 1]) and near < 0.01 * rms(res.d[w, 1] - dd1[w])


def _energy_drift(integrator, dt):
    p = dataclasses.replace(arm_constants("dawson1994"), B0=0.0)
    m = compile_model(p, integrator=integrator, dt=dt)
    d = mujoco.MjData(m)
    d.qpos[0] = 1.0
    mujoco.mj_forward(m, d)
    e0 = d.energy.sum()
    worst = 0.0
    for _ in range(int(round(2.0 / dt))):
        mujoco.mj_step(m, d)
        worst = max(worst, abs(d.energy.sum() - e0))
    return worst / abs(e0)


def test_integrator_and_timestep_order_the_energy_error():
    # A frictionless free swing for 2 s: RK4 keeps the energy far better than (semi-implicit)
    # Euler at the same step, and Euler's error grows with the step.
    rk4 = _energy_drift("rk4", DT)
    euler = _energy_drift("euler", DT)
    euler_coarse = _energy_drift("euler", 5 * DT)
    assert rk4 < 1e-3 * euler
    assert euler < euler_coarse
    assert math.isfinite(euler_coarse)


def test_a_mujoco_plant_refuses_a_step_it_was_not_built_for():
    # The MuJoCo plants step by their model's opt.timestep (and current constants of that dt):
    # a loop or an open-loop step of another dt is an error, not a silently wrong time axis.
    from fadi_mj.simulation import MemorySink, run_loop

    sc = load("arm_as_printed", {"plant.kind": "mujoco", "horizon": 0.001})
    plant = sc.make_plant()
    assert plant.dt == sc.dt == 1e-4
    with pytest.raises(ValueError, match=r"built for a step of 0\.0001 s, not the loop's "
                                         r"5e-05 s"):
        plant.step(0.0, 5e-5, 0.0)
    with pytest.raises(ValueError, match=r"built for a step of 0\.0001 s, not the loop's "
                                         r"5e-05 s"):
        run_loop(plant, sc.make_controller(), sc.ref, 0.001, 5e-5, [MemorySink()])
    assert sc.make_plant("analytic").dt is None  # RK4 takes each step's dt as given
