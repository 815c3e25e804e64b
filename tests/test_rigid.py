"""The analytic twin's rigid-body dynamics (fadi_mj/core/rigid.py: RNEA and CRBA over a
compiled MJCF's serial chain of hinges, fadi_mj/plants/mujoco_tree.py) against MuJoCo's own:
the mass matrix, the bias and the forward dynamics at random states, on a chain built to
exercise every convention (offset frames, tilted axes, hinge anchors off the origin, a joint
reference, full inertia tensors, armature, joint damping, gravity off the vertical)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from fadi_mj.core import rigid
from fadi_mj.plants.mujoco_common import ModelError
from fadi_mj.plants.mujoco_tree import tree_of

CHAIN = """
<mujoco model="chain">
  <option gravity="0.3 -0.2 -9.81"/>
  <worldbody>
    <body name="l1" pos="0.1 0.2 0.3" quat="0.9 0.1 0.3 0.2">
      <joint name="j1" axis="0 0 1" pos="0.01 0.02 0" armature="0.05" ref="0.3"/>
      <inertial pos="0.05 0.01 0.2" mass="2" fullinertia="0.03 0.025 0.02 0.001 0.002 0.003"/>
      <body name="l2" pos="0 0.1 0.4" euler="0.3 -0.5 1">
        <joint name="j2" axis="0.3 1 0.2" pos="0 0 0.05" armature="0.1" damping="0.2"/>
        <inertial pos="0.2 0 0.03" mass="1.5" diaginertia="0.01 0.04 0.03"
                  quat="0.8 0.2 0.1 0.4"/>
        <body name="l3" pos="0.4 0 0" euler="1 0.2 0">
          <joint name="j3" axis="1 0 0"/>
          <inertial pos="0.1 0.05 0" mass="0.7" diaginertia="0.002 0.003 0.004"/>
          <body name="l4" pos="0.15 0 0.02">
            <joint name="j4" axis="0 1 0" pos="0.02 0 0" damping="0.05"/>
            <inertial pos="0.05 0 0" mass="0.3" diaginertia="0.0005 0.0006 0.0007"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>"""


def _assert_mujocos(m, tree, states, seed, qd_range=5.0):
    """The twin's M, bias and accelerations of ``tree`` against MuJoCo's on ``m`` at
    ``states`` random states; returns the MjData at the last one. Two algorithms over the
    same numbers: round-off of a few operations per body, 1e-12 relative (1e-11 for the
    accelerations; measured: 2e-15 for M and the bias, 3e-14 for the accelerations)."""
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    M = np.zeros((m.nv, m.nv))
    for _ in range(states):
        q, qd, tau = (rng.uniform(-3, 3, m.nq), rng.uniform(-qd_range, qd_range, m.nv),
                      rng.uniform(-3, 3, m.nv))
        d.qpos[:], d.qvel[:], d.qfrc_applied[:] = q, qd, tau
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M)
        np.testing.assert_allclose(rigid.mass_matrix(tree, q), M, rtol=0,
                                   atol=1e-12 * np.max(np.abs(M)))
        np.testing.assert_allclose(rigid.bias(tree, q, qd), d.qfrc_bias, rtol=0,
                                   atol=1e-12 * np.max(np.abs(d.qfrc_bias)))
        np.testing.assert_allclose(rigid.forward(tree, q, qd, tau), d.qacc, rtol=0,
                                   atol=1e-11 * np.max(np.abs(d.qacc)))
    return d


def test_the_twin_has_mujocos_mass_matrix_bias_and_accelerations():
    m = mujoco.MjModel.from_xml_string(CHAIN)
    _assert_mujocos(m, tree_of(m), 100, 0)


def test_the_inverse_dynamics_inverts_the_forward():
    tree = tree_of(mujoco.MjModel.from_xml_string(CHAIN))
    rng = np.random.default_rng(1)
    q, qd, qdd = rng.uniform(-2, 2, 4), rng.uniform(-2, 2, 4), rng.uniform(-2, 2, 4)
    tau = rigid.rnea(tree, q, qd, qdd) + tree.armature * qdd + tree.damping * qd
    np.testing.assert_allclose(rigid.forward(tree, q, qd, tau), qdd, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("body,words", [
    ('<body name="b"><joint name="s" type="ball"/><geom size="0.1" mass="1"/></body>',
     "joint 's': a ball joint; a serial chain has hinges only"),
    ('<body name="b"><freejoint name="f"/><geom size="0.1" mass="1"/></body>',
     "joint 'f': a free joint; a serial chain has hinges only"),
    ('<body name="b"><joint name="h1"/><joint name="h2" axis="1 0 0"/>'
     '<geom size="0.1" mass="1"/></body>',
     "body 'b': has 2 joints; each body of a serial chain turns about one hinge"),
    ('<body name="a"><joint name="h1"/><geom size="0.1" mass="1"/>'
     '<body name="b"><joint name="h2"/><geom size="0.1" mass="1"/></body></body>'
     '<body name="c"><joint name="h3"/><geom size="0.1" mass="1"/></body>',
     "body 'c': it turns on body 'world', not on the link before it ('b'): a branch"),
])
def test_what_is_not_a_serial_chain_of_hinges_is_named(body, words):
    m = mujoco.MjModel.from_xml_string(f"<mujoco><worldbody>{body}</worldbody></mujoco>")
    with pytest.raises(ModelError, match=None) as err:
        tree_of(m)
    assert words in str(err.value)


#: A menagerie-style arm: a static base welded to the world, a body welded between two links
#: (a flange), a tool body welded to the last link, holding a site.
WELDED = """
<mujoco model="welded">
  <option gravity="0 0 -9.81"/>
  <worldbody>
    <body name="base" pos="0 0 0.1" quat="0 0 0 1">
      <inertial pos="0 0 0" mass="4" diaginertia="0.01 0.01 0.01"/>
      <body name="l1" pos="0 0 0.2">
        <joint name="j1" axis="0 0 1" armature="0.1" damping="0.5"/>
        <inertial pos="0 0.02 0.05" mass="3" diaginertia="0.02 0.03 0.01"/>
        <body name="flange" pos="0 0.1 0.1" euler="0.4 0 0.2">
          <inertial pos="0.01 0 0" mass="0.5" fullinertia="0.002 0.003 0.002 0.0001 0 0"/>
          <body name="l2" pos="0 0 0.05" euler="0 0.3 0">
            <joint name="j2" axis="0 1 0" pos="0 0 0.01" armature="0.05"/>
            <inertial pos="0.2 0 0" mass="2" diaginertia="0.01 0.04 0.04"/>
            <body name="tool" pos="0.4 0 0" euler="0 1.2 0">
              <inertial pos="0 0 0.05" mass="0.8" diaginertia="0.001 0.001 0.0005"/>
              <site name="tip" pos="0 0 0.1"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>"""


def test_welded_bodies_fold_into_their_link():
    # the flange into link 1, the tool into link 2 (parallel axes), the base is static: the
    # twin's M, bias and accelerations are MuJoCo's (tolerances as above), and the tip's
    # point in link 2 is where MuJoCo puts the site
    from fadi_mj.plants.mujoco_tree import point_in_link

    m = mujoco.MjModel.from_xml_string(WELDED)
    tree = tree_of(m)
    assert tree.n == 2 and tree.mass.tolist() == [3.5, 2.8]
    d = _assert_mujocos(m, tree, 50, 5)
    sid = m.site("tip").id
    link, point = point_in_link(m, int(m.site_bodyid[sid]), m.site_pos[sid])
    l2 = m.body("l2").id
    assert link == 1
    np.testing.assert_allclose(d.xmat[l2].reshape(3, 3) @ point + d.xpos[l2],
                               d.site_xpos[sid], atol=1e-12)


@pytest.mark.extras
@pytest.mark.parametrize("which", ["chain", "puma560"])
def test_the_twin_agrees_with_pinocchio(tmp_path, which):
    # Pinocchio's own algorithms over the same MJCF (its parser; the [pinocchio] extra): the
    # issue's 1e-9 relative at 100 random states (measured: 1e-15). Pinocchio's parser
    # leaves MuJoCo's <option gravity> out: it is set from the compiled model.
    pin = pytest.importorskip("pinocchio", reason='pip install "fadi-mj[pinocchio]"')
    from fadi_mj.data import model as shipped

    path = tmp_path / "chain.xml"
    path.write_text(CHAIN)
    if which == "puma560":  # the flagship too (measured 9e-16 relative)
        path = shipped("puma560.xml")
    model = pin.buildModelFromMJCF(str(path))
    m = mujoco.MjModel.from_xml_path(str(path))
    model.gravity.linear = np.array(m.opt.gravity)
    data = model.createData()
    tree = tree_of(m)
    rng = np.random.default_rng(2)
    for _ in range(100):
        q, qd, tau = (rng.uniform(-3, 3, m.nv), rng.uniform(-5, 5, m.nv),
                      rng.uniform(-3, 3, m.nv))
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T  # Pinocchio fills the upper triangle
        for mine, theirs in ((rigid.mass_matrix(tree, q), M),
                             (rigid.bias(tree, q, qd), pin.rnea(model, data, q, qd,
                                                                np.zeros(m.nv))),
                             # Pinocchio's ABA has no joint damping: its torque given
                             (rigid.forward(tree, q, qd, tau),
                              pin.aba(model, data, q, qd, tau - tree.damping * qd))):
            np.testing.assert_allclose(mine, theirs, rtol=0,
                                       atol=1e-9 * np.max(np.abs(theirs)))


def _kernel_cases(n_states=50):
    from fadi_mj.core import rigid_kernels as RK

    tree = tree_of(mujoco.MjModel.from_xml_string(CHAIN))
    rng = np.random.default_rng(3)
    states = [(rng.uniform(-3, 3, 4), rng.uniform(-5, 5, 4), rng.uniform(-3, 3, 4),
               rng.uniform(-3, 3, 4)) for _ in range(n_states)]
    return tree, RK.tree_constants(tree), RK.tree_scratch(4), states


def test_the_kernels_compute_what_the_reference_does():
    # fadi_mj/core/rigid_kernels.py (flat constants, scratch, no allocation: a compiled
    # loop's) on the uncompiled path against fadi_mj/core/rigid.py: the same algorithms in
    # another arrangement of the sums, 1e-13 relative (measured: 3e-15)
    from fadi_mj.core import rigid_kernels as RK
    from fadi_mj.core.jit import pure

    tree, p, K, states = _kernel_cases()
    H, out = np.zeros((4, 4)), np.zeros(4)
    rnea, crba, forward = (pure(f) for f in (RK.tree_rnea, RK.tree_crba, RK.tree_forward))
    def close(got, want):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * np.max(np.abs(want)))

    for q, qd, qdd, tau in states:
        rnea(p, q, qd, qdd, 1.0, K, out)
        close(out, rigid.rnea(tree, q, qd, qdd))
        rnea(p, q, qd, qdd, 0.0, K, out)
        close(out, rigid.rnea(tree, q, qd, qdd, gravity=False))
        crba(p, q, K, H)
        close(H, rigid.mass_matrix(tree, q))
        forward(p, q, qd, tau, K, H, out)
        close(out, rigid.forward(tree, q, qd, tau))
    with pytest.raises(ValueError, match="the kernels take a serial chain"):
        RK.tree_constants(rigid.Tree(**{**vars(tree), "parent": np.array([-1, -1, 1, 2])}))


@pytest.mark.slow  # compiles the three kernels (numba)
def test_the_compiled_kernels_give_the_uncompiled_bits():
    from fadi_mj.core import rigid_kernels as RK
    from fadi_mj.core.jit import pure

    _, p, K, states = _kernel_cases()
    a, b, H = np.zeros(4), np.zeros(4), np.zeros((4, 4))
    for q, qd, _, tau in states:
        RK.tree_forward(p, q, qd, tau, K, H, a)
        pure(RK.tree_forward)(p, q, qd, tau, K, H, b)
        np.testing.assert_array_equal(a, b)


@pytest.mark.slow  # compiles the step (numba) and takes 20000 of them on both sides
def test_the_twins_trajectory_is_mujocos():
    # MuJoCo's RK4 and the twin's (tree_rk4_step) under the same joint torques, held over
    # each 1e-4 s step: the issue asks 1e-6 rad over 2 s (with the motors, which come with
    # the serial_arm domain); measured 4e-14 rad, round-off of two RK4s of the same dynamics
    from fadi_mj.core import rigid_kernels as RK

    m = mujoco.MjModel.from_xml_string(CHAIN.replace(
        '<option gravity="0.3 -0.2 -9.81"/>',
        '<option gravity="0.3 -0.2 -9.81" timestep="1e-4" integrator="RK4"/>'))
    d = mujoco.MjData(m)
    p = RK.tree_constants(tree_of(m))
    K, S = RK.tree_scratch(4), RK.step_scratch(4)
    q, qd = d.qpos.copy(), d.qvel.copy()
    worst = 0.0
    for k in range(20000):
        t = k * 1e-4
        tau = np.array([2.0 * np.sin(3.0 * t), np.cos(2.0 * t), 0.3 * np.sin(5.0 * t), 0.1])
        d.qfrc_applied[:] = tau
        mujoco.mj_step(m, d)
        RK.tree_rk4_step(p, q, qd, tau, 1e-4, K, S)
        worst = max(worst, float(np.max(np.abs(q - d.qpos))))
    assert worst < 1e-9


def _dh(q):
    """The PUMA 560's link frames 1..6 (standard DH of models/puma560.xml's table) at q:
    (origin, rotation) of each, in the world."""
    d = (0.0, 0.0, 0.15005, 0.4318, 0.0, 0.0)
    a = (0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0)
    alpha = (np.pi / 2, 0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, 0.0)
    T, out = np.eye(4), []
    for i in range(6):
        c, s, ca, sa = np.cos(q[i]), np.sin(q[i]), np.cos(alpha[i]), np.sin(alpha[i])
        A = np.array([[c, -s * ca, s * sa, a[i] * c], [s, c * ca, -c * sa, a[i] * s],
                      [0.0, sa, ca, d[i]], [0.0, 0.0, 0.0, 1.0]])
        T = T @ A
        out.append((T[:3, 3].copy(), T[:3, :3].copy()))
    return out


def test_the_puma_560_is_its_dh_table():
    # the shipped MJCF against the DH product at random angles: every link's COG and inertia
    # tensor in the world and the tool's frame, to round-off (1e-12)
    from fadi_mj.data import model

    m = mujoco.MjModel.from_xml_path(str(model("puma560.xml")))
    d = mujoco.MjData(m)
    r = ((0, 0, 0), (-0.3638, 0.006, 0.2275), (-0.0203, -0.0141, 0.070), (0, 0.019, 0),
         (0, 0, 0), (0, 0, 0.032))
    inertia = ((0.175, 0.35, 0.175), (0.13, 0.524, 0.539), (0.066, 0.0785, 0.0125),
               (1.8e-3, 1.3e-3, 1.8e-3), (0.3e-3, 0.4e-3, 0.3e-3), (0.15e-3, 0.15e-3, 0.04e-3))
    assert tree_of(m).n == 6
    rng = np.random.default_rng(4)
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 6)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        frames = _dh(q)
        for i, (o, R) in enumerate(frames):
            np.testing.assert_allclose(d.xipos[i + 1], o + R @ np.array(r[i]), atol=1e-12)
            got = d.ximat[i + 1].reshape(3, 3)
            np.testing.assert_allclose(got @ np.diag(m.body_inertia[i + 1]) @ got.T,
                                       R @ np.diag(inertia[i]) @ R.T, atol=1e-12)
        np.testing.assert_allclose(d.site_xpos[0], frames[5][0], atol=1e-12)
        np.testing.assert_allclose(d.site_xmat[0].reshape(3, 3), frames[5][1], atol=1e-12)
