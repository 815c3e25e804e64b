"""The serial arm (issue 32): any MJCF chain of hinges with a motor table. Its model's f_k
against the recursive dynamics, its two plants against each other, and every bad input one
line naming the element."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from fadi_mj import data, expr
from fadi_mj.scenario import load

MODEL = data.model("puma560.xml")
MOTORS = data.model("puma560_motors.toml")


def _table(tmp_path: Path, edit=None, drop: int | None = None) -> Path:
    """The PUMA's motor table with one line edited (``edit`` = (joint, column, value)) or
    one motor dropped."""
    import tomllib

    rows = tomllib.loads(MOTORS.read_text())["motor"]
    if drop is not None:
        rows = [r for k, r in enumerate(rows) if k != drop]
    if edit is not None:
        for r in rows:
            if r["joint"] == edit[0]:
                r[edit[1]] = edit[2]
    text = "".join("[[motor]]\n" + "".join(f"{k} = {v!r}\n".replace("'", '"')
                                          for k, v in r.items()) + "\n" for r in rows)
    f = tmp_path / "motors.toml"
    f.write_text(text)
    return f


def _load(**keys):
    return load("puma_track", [f"{k}={v}" for k, v in keys.items()])


@pytest.mark.parametrize("edit,drop,words", [
    (None, 5, "plant.motors: the table has 5 motors, the chain 6 joints (j1, j2, j3, j4, j5, "
              "j6)"),
    (("j2", "R", -2.1), None, "plant.motors: motor 2 (joint 'j2'): R must be > 0, got -2.1"),
    (("j1", "L", -1e-3), None, "plant.motors: motor 1 (joint 'j1'): L must be > 0, got -0.001"),
    (("j4", "N", -76.0364), None, "plant.motors: motor 4 (joint 'j4'): N must be > 0, got "
                                  "-76.0364"),
    (("j5", "J_m", -33e-6), None, "plant.motors: motor 5 (joint 'j5'): J_m must be >= 0, got "
                                  "-3.3e-05"),
    (("j3", "J_m", 210e-6), None, "joint 'j3': armature 0.576873331938 kg m^2 in the MJCF, but "
                                  "the motor table's J_m N^2 = 0.605716998535 kg m^2"),
    (("j6", "joint", "wrist"), None, "plant.motors: motor 6 drives joint 'wrist', but joint 6 "
                                     "of the chain is 'j6'"),
    (("j1", "Kt", 0.2), None, "plant.motors: motor 1 (joint 'j1'): unknown column 'Kt'"),
])
def test_a_bad_motor_table_is_named(tmp_path, edit, drop, words):
    with pytest.raises(ValueError) as err:
        _load(**{"plant.motors": str(_table(tmp_path, edit, drop))})
    assert words in str(err.value) and "\n" not in str(err.value)


def _edited_model(tmp_path: Path, old: str, new: str) -> Path:
    text = MODEL.read_text()
    assert old in text
    f = tmp_path / "arm.xml"
    f.write_text(text.replace(old, new, 1))
    return f


def test_a_nominal_model_of_another_tree_is_refused(tmp_path):
    # masses may differ (the model's mismatch), the kinematics may not
    heavier = _edited_model(tmp_path, 'mass="4.8"', 'mass="5.8"')
    sc = _load(**{"system.model": str(heavier)})
    assert sc.nominal.params.tree.mass[2] == 5.8 and sc.true.params.tree.mass[2] == 4.8
    other = _edited_model(tmp_path, '<body name="link3" pos="0.4318 0 0">',
                          '<body name="link3" pos="0.45 0 0">')
    with pytest.raises(ValueError, match=re.escape(
            "system.model: joint 'j3': its body frame differs from the plant's")):
        _load(**{"system.model": str(other)})


def test_what_is_no_chain_of_hinges_is_named(tmp_path):
    ball = _edited_model(tmp_path, '<joint name="j4" armature="0.19079062612368"/>',
                         '<joint name="j4" type="ball"/>')
    with pytest.raises(ValueError, match=re.escape(
            "joint 'j4': a ball joint; a serial chain has hinges only")):
        _load(**{"plant.model": str(ball), "plant.motors": str(MOTORS)})
    with pytest.raises(ValueError, match=re.escape(
            "plant.motors: a model of your own needs its motor table")):
        _load(**{"plant.model": str(ball)})


def test_the_cli_refuses_a_bad_table_in_one_line_and_writes_nothing(tmp_path, capsys):
    from fadi_mj import cli

    out = tmp_path / "run"
    bad = _table(tmp_path, ("j2", "R", -2.1))
    assert cli.main(["run", "puma_track", "--set", f"plant.motors={bad}", "--out",
                     str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "motor 2 (joint 'j2'): R must be > 0" in err
    assert not out.exists()


def test_the_coupled_model_is_the_recursive_dynamics():
    # f of a rate channel is [M^-1 (K i - c - B w - T_c tanh(w/w_s))]_j of the MJCF's tree
    # (fadi_mj.core.rigid, held to MuJoCo to 1e-12 in tests/test_rigid.py); the memo gives
    # the same at a state seen before (round-off of two algorithms: 1e-12 relative).
    from dataclasses import replace

    from fadi_mj.core import rigid
    from fadi_mj.core.jit import pure

    sc = load("puma_track")
    arm, kern = sc.nominal.params, sc.nominal.system.kernel
    f, dfds, dfdsj = (pure(g) for g in (kern.f, kern.dfds, kern.dfdsj))
    p = np.array(kern.params)
    tree = replace(arm.tree, damping=arm.tree.damping + [m.viscous for m in arm.motors])
    K = np.array([m.torque_gain for m in arm.motors])
    Tc = np.array([m.coulomb for m in arm.motors])
    rng = np.random.default_rng(4)
    for trial in range(10):
        x, s = rng.uniform(-2, 2, 18), rng.uniform(-2, 2, 18)
        q, w, i = x[0::3], x[1::3], s[1::3]
        want = rigid.forward(tree, q, w, K * i - Tc * np.tanh(w / 0.01))
        got = np.array([f(3 * j + 1, x, s, p) for j in range(6)])
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.max(np.abs(want)))
        Minv = np.linalg.inv(rigid.mass_matrix(tree, q))
        for j in range(6):
            assert f(3 * j, x, s, p) == s[3 * j]
            m = arm.motors[j]
            assert f(3 * j + 2, x, s, p) == pytest.approx(
                (s[3 * j + 2] - m.R * x[3 * j + 2] - m.emf_gain * w[j]) / m.L, rel=1e-14)
            assert dfds(3 * j + 1, x, s, p) == pytest.approx(Minv[j, j] * K[j], rel=1e-12)
            for L in range(6):
                assert dfdsj(3 * j + 1, 3 * L + 1, x, s, p) == pytest.approx(
                    Minv[j, L] * K[L], rel=1e-10, abs=1e-12 * abs(Minv[j, j] * K[j]))
        assert np.array_equal(got, [f(3 * j + 1, x, s, p) for j in range(6)])  # memo hit
        for k in range(18 if trial == 0 else 0):  # one coordinate moved: a fresh array's
            y = x.copy()
            y[k] += 1e-3
            for j in range(6):
                assert f(3 * j + 1, y, s, p) == f(3 * j + 1, y, s, np.array(kern.params))
                assert dfdsj(3 * j + 1, 4, y, s, p) == dfdsj(3 * j + 1, 4, y, s,
                                                            np.array(kern.params))


def _plants(x0, dist, payload=2.0):
    from fadi_mj.domains.serial_arm.model import read_motors
    from fadi_mj.domains.serial_arm.mujoco_plant import (
        MujocoSerialPlant,
        Payload,
        read_tree,
        tool_of,
    )
    from fadi_mj.domains.serial_arm.twin import TwinPlant

    motors = read_motors(MOTORS, "plant.motors")
    pay = Payload(payload, 0.05, "tool")
    tree, _, model = read_tree(MODEL, motors, pay)
    return (MujocoSerialPlant(MODEL, motors, x0, dist, 1e-4, "rk4", pay),
            TwinPlant(tree, motors, x0, dist, 1e-4, tool_of(model, "tool")))


def _drive(mj, tw, steps, check_every=100):
    a, b = mj.open_loop(), tw.open_loop()
    worst = 0.0
    t = 0.0
    for k in range(steps):
        v = [10.0 * np.sin(2.0 * t + j) for j in range(6)]
        a.step(t, 1e-4, v)
        b.step(t, 1e-4, v)
        t += 1e-4
        if k % check_every == 0 or k == steps - 1:
            worst = max(worst, float(np.max(np.abs(mj.state() - tw.state()))))
    return worst


@pytest.mark.slow
def test_the_twin_follows_mujoco_under_the_same_voltages():
    # The check: the PUMA with a 2 kg payload at the tool, every motor driven by its
    # own 10 V sinusoid, 2 s at 1e-4 s: the same motors, torques and held friction, RK4 of the
    # project's dynamics against MuJoCo's RK4. The issue asks 1e-6 rad; measured 2e-16 rad
    # (and 9e-16 over every state: the two agree to round-off), with disturbances of every
    # kind (an angle offset, a joint torque M(q) d_w, a voltage; measured the same without).
    x0 = np.zeros(18)
    x0[3] = 0.3
    some = [expr.parse(0)] * 18
    some[0], some[4], some[8] = (expr.parse("0.1*cos(t)"), expr.parse("2*sin(3*t)"),
                                 expr.parse("50*sin(t)"))
    mj, tw = _plants(x0, some)
    assert _drive(mj, tw, 20000) < 1e-12
    assert abs(mj.state()[3] - 0.3) > 0.05  # it moved


USER_ARM = """
<mujoco model="my_arm">
  <compiler angle="radian"/>
  <option timestep="1e-4" integrator="RK4"/>
  <worldbody>
    <body name="base" pos="0 0 0.05">
      <inertial pos="0 0 0" mass="2" diaginertia="0.01 0.01 0.01"/>
      <geom name="base_geom" type="cylinder" size="0.05 0.05"/>
      <body name="upper" pos="0 0 0.1">
        <joint name="shoulder" axis="0 1 0" armature="0.018" damping="0.05" range="-2 2"/>
        <inertial pos="0 0 0.15" mass="1.2" diaginertia="0.01 0.01 0.001"/>
        <geom name="upper_geom" type="capsule" fromto="0 0 0 0 0 0.3" size="0.03"/>
        <body name="fore" pos="0 0 0.3">
          <joint name="elbow" axis="0 1 0" armature="0.0072"/>
          <inertial pos="0 0 0.12" mass="0.6" diaginertia="0.004 0.004 0.0005"/>
          <geom name="fore_geom" type="capsule" fromto="0 0 0 0 0 0.25" size="0.025"/>
          <body name="flange" pos="0 0 0.25" euler="0 0.5 0">
            <inertial pos="0 0 0.02" mass="0.2" diaginertia="0.0002 0.0002 0.0001"/>
            <site name="tool" pos="0 0 0.05"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="servo" joint="shoulder" kp="100"/>
  </actuator>
</mujoco>
"""

USER_MOTORS = """
[[motor]]
joint = "shoulder"
R = 1.5
L = 1e-3
K_t = 0.05
K_b = 0.05
N = 30.0
J_m = 2e-5
B_m = 1e-5
T_c = 2e-3
M = 24.0

[[motor]]
joint = "elbow"
R = 2.0
L = 1e-3
K_t = 0.04
K_b = 0.04
N = 20.0
J_m = 1.8e-5
M = 24.0
"""

USER_SCENARIO = """
description = "my arm"
horizon = 0.02
[system]
kind = "serial_arm"
[plant]
kind = "mujoco"
dt = 1e-4
model = "arm/my_arm.xml"
motors = "arm/motors.toml"
payload = 0.5
[reference]
y = ["0.3*sin(t)", "0.2*sin(2*t)"]
[disturbance]
d = ["0", "0", "0", "0", "0", "0"]
[initial]
x = [0.1, 0, 0, -0.2, 0, 0]
u = 0.0
[controller]
kind = "fadi"
k = [5.0, 10.0, 20.0, 5.0, 10.0, 20.0]
eps = 0.03333333333333333
eps1 = 0.1
discretization = "implicit"
[observer]
L = [30.0, 30.0, 30.0, 30.0, 30.0, 30.0]
c = [[20.0, 10.0, 5.0, 3.0], [10.0, 1.0, 1.0], [10.0, 0.5],
     [20.0, 10.0, 5.0, 3.0], [10.0, 1.0, 1.0], [10.0, 0.5]]
"""


def test_a_users_mjcf_and_motor_table_run_with_no_code(tmp_path, capsys):
    # A menagerie-style arm (a static base, a welded flange holding the tool site, its own
    # position actuator, a joint range) and its motor table, named by a scenario relative to
    # its own folder: `fadi-mj run` runs it on both plants (uncompiled: a short check), the
    # actuator removed and the range off, the twin following MuJoCo to round-off, the tool
    # stream where MuJoCo puts the site (the twin's own kinematics: 1e-12 m).
    from fadi_mj import cli, load_result

    (tmp_path / "arm").mkdir()
    (tmp_path / "arm" / "my_arm.xml").write_text(USER_ARM)
    (tmp_path / "arm" / "motors.toml").write_text(USER_MOTORS)
    scen = tmp_path / "my_arm.toml"
    scen.write_text(USER_SCENARIO)
    res = {}
    for plant in ("mujoco", "analytic"):
        out = tmp_path / plant
        assert cli.main(["run", str(scen), "--plant", plant, "--set", "output.kernel=python",
                         "--no-record", "--no-progress", "--out", str(out)]) == 0
        res[plant] = load_result(out)
    capsys.readouterr()
    a, b = res["mujoco"], res["analytic"]
    assert a.meta["status"] == "ok" and a.x.shape == (201, 6)
    assert np.max(np.abs(a.x - b.x)) < 1e-12
    assert np.max(np.abs(a.extras["pose"] - b.extras["pose"])) < 1e-12
    assert np.ptp(a.x[:, 0]) > 1e-4  # it moved
    sc = load(str(scen))
    # the flange folded into the forearm; the payload on the plant's only
    np.testing.assert_allclose(sc.true.params.tree.mass, [1.2, 0.6 + 0.2 + 0.5], rtol=1e-15)
    np.testing.assert_allclose(sc.nominal.params.tree.mass, [1.2, 0.8], rtol=1e-15)


# ------------------------------------------------------------------ the PUMA's closed loops
# Compiled loops of 18 states (1-2 minutes each on 2 cores, cached after): slow tests. The
# expressions apart, so that the loops are the ones `fadi-mj arms` compiles.
APART = {"output.expressions": "apart"}


def _puma(name, plant, **over):
    import fadi_mj

    return fadi_mj.run(fadi_mj.load(name, {**APART, "plant.kind": plant, **over}),
                       raise_on_divergence=False)


def _joint_rms(r):
    e = r.x[:, 0::3] - r.y_ref
    keep = r.time >= 2.0
    return np.sqrt(np.mean(e[keep] ** 2, axis=0))


@pytest.mark.slow
def test_coupled_fadi_tracks_the_puma_on_both_plants_alike():
    # Measured (4 s, RMS over [2 s, 4 s] per joint): 4.5e-3, 3.4e-3, 3.4e-3, 5.6e-3, 4.5e-3,
    # 5.6e-3 rad on either plant (the bound 30 % above the worst), the plants' joint angles
    # apart by 1.6e-7 rad at most (round-off grown through the observers' gains:
    # docs/ARMS.md); at most 19.0 V of the 40 V supplies
    mj, tw = _puma("puma_track", "mujoco"), _puma("puma_track", "analytic")
    for r in (mj, tw):
        assert r.meta["status"] == "ok"
        assert np.all(_joint_rms(r) < 7.5e-3)
        assert np.max(np.abs(r.u_applied)) < 25.0
    assert np.max(np.abs(mj.x[:, 0::3] - tw.x[:, 0::3])) < 1e-4  # docs/ARMS.md: its order
    np.testing.assert_allclose(_joint_rms(mj), _joint_rms(tw), rtol=1e-5)


@pytest.mark.slow
def test_the_tool_payload_is_carried_by_the_observers():
    # a 5 kg sphere at the tool that the nominal model lacks (link 6: 5.09 kg against 0.09):
    # coupled FADI still tracks: measured 4.6e-3, 3.4e-3, 4.2e-3, 5.6e-3, 4.5e-3, 5.6e-3 rad
    # (joint 3 carries most of it: 4.2e-3 against 3.4e-3 without the payload)
    import fadi_mj

    sc = fadi_mj.load("puma_payload_mismatch")
    assert sc.true.params.tree.mass[5] == pytest.approx(5.09, rel=1e-12)
    assert sc.nominal.params.tree.mass[5] == 0.09
    r = _puma("puma_payload_mismatch", "mujoco")
    assert r.meta["status"] == "ok"
    rms = _joint_rms(r)
    assert np.all(rms < 7.5e-3)
    assert rms[2] > 3.9e-3  # joint 3 feels it (3.4e-3 on puma_track)


@pytest.mark.slow
def test_the_saturating_reference_saturates_the_motors():
    # joints 1-3 asked for more than 40 V of back-EMF: measured at their limits 99.7, 99.6
    # and 99.2 % of the time, the wrist's never; the slow states omega of joints 1-3 wind up
    # (|omega| above 1e7) and FADI loses those joints (RMS 2.9, 1.9, 2.1 rad), as the paper's
    # omega does on the one-link arm (README: "Anti-windup against the paper's omega")
    r = _puma("puma_saturating", "mujoco")
    sat = np.mean(np.abs(r.u_applied) >= 40.0 - 1e-12, axis=0)
    assert np.all(sat[:3] > 0.95) and np.all(sat[3:] == 0.0)
    assert np.all(np.abs(r.u_applied) <= 40.0)
    assert np.all(np.max(np.abs(r.controller["omega"][:, :3]), axis=0) > 1e6)
    assert np.all(_joint_rms(r)[:3] > 1.0) and np.all(_joint_rms(r)[3:] < 0.1)


@pytest.mark.slow
@pytest.mark.parametrize("plant", ["mujoco", "analytic"])
def test_the_recording_shows_every_link_and_every_motor(tmp_path, plant):
    # the 3D scene is the plant's MJCF (the payload's sphere added) on either plant, posed
    # from the run's joint angles; the tool's trail, each motor's three streams
    import rerun.chunk as rrc

    from tests.conftest import run_cli

    out = tmp_path / "r"
    p = run_cli("run", "puma_payload_mismatch", "--plant", plant, "--set",
                "horizon=0.05", "--set", 'output.expressions="apart"', "--out", str(out))
    assert p.returncode == 0, p.stderr
    paths = {ch.entity_path for ch in rrc.RrdReader(str(out / "recording.rrd")).stream()}
    expected = {*(f"/scene/bodies/link{j}/link{j}_geom" for j in range(1, 6)),
                "/scene/bodies/link6/flange", "/scene/bodies/link6/payload",
                "/scene/bodies/world/pedestal", "/scene/payload_trace",
                *(f"/motors/m{j}/{k}" for j in range(1, 7)
                  for k in ("voltage", "current", "torque")),
                "/output/y6/reference", "/input/V6/applied", "/states/x18/true"}
    assert expected <= paths, sorted(expected - paths)


@pytest.mark.parametrize("old,new,keys,words", [
    ('<option timestep="1e-4" integrator="RK4" gravity="0 0 -9.81">',
     '<option timestep="1e-4" integrator="RK4" gravity="0 0 -9.81" density="1.2">', {},
     "plant.model: {path}: <option density/viscosity/wind>: fluid forces"),
    ('<flag contact="disable"/>', '<flag contact="disable" gravity="disable"/>', {},
     'plant.model: {path}: <option><flag gravity="disable">'),
    ('<joint name="j2" armature="2.324814845"/>', '<joint armature="2.324814845"/>', {},
     "plant.model: {path}: the hinge of body 'link2' has no name: name it"),
    ('<site name="tool" pos="0 0 0"/>', '<site name="tool" pos="0 0 0"/>',
     {"plant.payload_site": "base_site"}, "plant.payload_site: {path}: no site 'base_site'"),
])
def test_what_the_twin_cannot_follow_is_refused(tmp_path, old, new, keys, words):
    path = _edited_model(tmp_path, old, new)
    over = {"plant.model": str(path), "plant.motors": str(MOTORS), "plant.payload": 1.0,
            **keys}
    with pytest.raises(ValueError) as err:
        _load(**over)
    assert words.format(path=path) in str(err.value) and "\n" not in str(err.value)


def test_the_nominal_models_faults_name_system_model(tmp_path):
    # a nominal MJCF of five joints: its key is named, not the motor table's
    five = _edited_model(tmp_path, '<joint name="j6" armature="0.194064505668"/>', "")
    with pytest.raises(ValueError, match=re.escape(
            "system.model: its chain has 5 joints (j1, j2, j3, j4, j5), the motor table "
            "(plant.motors) 6: its tree differs from the plant's")):
        _load(**{"system.model": str(five)})
    (tmp_path / "b").mkdir()
    arm = _edited_model(tmp_path / "b", '<joint name="j3" armature="0.576873331938"/>',
                        '<joint name="j3" armature="0.6"/>')
    with pytest.raises(ValueError, match=re.escape(
            "system.model: joint 'j3': armature 0.6 kg m^2 in the MJCF")):
        _load(**{"system.model": str(arm)})
    with pytest.raises(ValueError, match=re.escape(
            f"system.model: no such MJCF file {str(tmp_path / 'puma560.xml')!r}")):
        _load(**{"system.model": str(tmp_path / "puma560.xml")})  # no shipped fallback


def test_a_motor_without_its_required_columns_is_refused(tmp_path):
    import tomllib

    rows = tomllib.loads(MOTORS.read_text())["motor"]
    del rows[1]["K_t"]
    f = tmp_path / "m.toml"
    f.write_text("".join("[[motor]]\n" + "".join(f"{k} = {v!r}\n".replace("'", '"')
                                                for k, v in r.items()) + "\n" for r in rows))
    with pytest.raises(ValueError, match=re.escape(
            "plant.motors: motor 2 (joint 'j2'): needs K_t")):
        _load(**{"plant.motors": str(f)})


def test_a_payload_joins_an_inertial_of_any_form(tmp_path):
    # the site's body given by its full tensor, or oriented by euler angles: the compiled
    # body is its own inertial plus the sphere's, by parallel axes (round-off: 1e-15)
    import mujoco

    from fadi_mj.domains.serial_arm.model import Motor
    from fadi_mj.domains.serial_arm.mujoco_plant import Payload, compile_arm

    def about_origin(m):
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, m.body_iquat[1])
        R = R.reshape(3, 3)
        c, M = m.body_ipos[1], m.body_mass[1]
        return M, M * c, R @ np.diag(m.body_inertia[1]) @ R.T + M * (
            c @ c * np.eye(3) - np.outer(c, c))

    for inertial in ('fullinertia="0.02 0.03 0.04 0.001 0 0"',
                     'euler="0.3 0.2 0.1" diaginertia="0.01 0.02 0.025"'):
        xml = (f'<mujoco><worldbody><body name="a"><joint name="j" axis="0 1 0"/><inertial '
               f'pos="0.1 0 0.05" mass="1" {inertial}/><site name="tool" pos="0.3 0.1 0"/>'
               f'</body></worldbody></mujoco>')
        f = tmp_path / "a.xml"
        f.write_text(xml)
        before = about_origin(mujoco.MjModel.from_xml_string(xml))
        after = about_origin(compile_arm(f, (Motor(joint="j", N=1.0),),
                                         payload=Payload(2.0, 0.05, "tool")))
        c2 = np.array([0.3, 0.1, 0.0])
        sphere = 0.4 * 2.0 * 0.05**2 * np.eye(3) + 2.0 * (c2 @ c2 * np.eye(3)
                                                           - np.outer(c2, c2))
        assert after[0] == pytest.approx(before[0] + 2.0, rel=1e-15)
        np.testing.assert_allclose(after[1], before[1] + 2.0 * c2, atol=1e-15)
        np.testing.assert_allclose(after[2], before[2] + sphere, atol=1e-14)


def test_every_model_is_checked_against_mujocos_own_dynamics():
    # built into every scenario's load: the twin's M, bias and accelerations at random
    # states against mj_fullM, qfrc_bias and qacc (1e-9 relative), so that an MJCF element
    # the twin does not model is named before a run; a tree that is not the model's fails it
    from dataclasses import replace

    from fadi_mj.domains.serial_arm.model import read_motors
    from fadi_mj.domains.serial_arm.mujoco_plant import check_against_mujoco, compile_arm
    from fadi_mj.plants.mujoco_common import ModelError
    from fadi_mj.plants.mujoco_tree import tree_of

    model = compile_arm(MODEL, read_motors(MOTORS, "plant.motors"))
    tree = tree_of(model)
    check_against_mujoco(model, tree, "plant.model")
    heavier = replace(tree, mass=tree.mass * [1, 1, 1.001, 1, 1, 1])
    with pytest.raises(ModelError, match=re.escape(
            "plant.model: the analytic twin's mass matrix is not MuJoCo's on this model")):
        check_against_mujoco(model, heavier, "plant.model")
