"""The serial arm on MuJoCo physics, and its MJCF read into the analytic twin's tree.

MuJoCo plant code (with :mod:`fadi_mj.plants.mujoco_common`, where the package imports
``mujoco``). :func:`compile_arm` turns a user's MJCF into the model the plant steps: the
payload added at the tool site (plant only), the table's viscous friction added to each
joint's damping, the file's actuators removed (the motors are the plant's: it applies their
torques as ``qfrc_applied``), and constraints off (contacts, joint limits: the twin has
none). :class:`MujocoSerialPlant` steps it with the templates of
:mod:`fadi_mj.domains.serial_arm.loop`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from ...plants.mujoco_common import INTEGRATORS, ModelError, compile_spec, entry_points, load_spec
from ...plants.mujoco_common import instability as mj_instability
from ...plants.mujoco_common import warnings as mj_warnings
from ...plants.mujoco_tree import chain_bodies, check_chain, point_in_link, tree_of
from .loop import (
    MujocoSerialData,
    serial_mujoco_extras,
    serial_mujoco_read,
    serial_mujoco_step,
)
from .model import Motor, arm_constants, check_motors, extra_labels
from .twin import step_constants


@dataclass(frozen=True)
class Payload:
    """A solid sphere fixed at a site of the arm (the plant's only: the nominal model does not
    know it): mass [kg], radius [m] (inertia 2 m r^2 / 5), the site's name."""

    mass: float = 0.0
    radius: float = 0.05
    site: str = "tool"


def joint_names(model: Any) -> tuple[str, ...]:
    """The chain's joints, in its order (joint k turns link k); a ModelError for one without
    a name (the motor table names each joint it drives)."""
    out = []
    for b in chain_bodies(model):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, int(model.body_jntadr[b]))
        if not name:
            body = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"#{b}"
            raise ModelError(f"the hinge of body {body!r} has no name: name it (the motor "
                             f"table names the joint each motor drives)")
        out.append(name)
    return tuple(out)


def _quat_of(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).ravel())
    return q


def _add_payload(spec: Any, model: Any, payload: Payload, path: Any) -> None:
    """The payload's mass and inertia combined into the inertial of the body that holds the
    site (parallel axes; written as the full tensor, whatever form the file gave), and a
    sphere drawn there (no mass of its own)."""
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, payload.site)
    if sid < 0:
        raise ModelError(f"plant.payload_site: {path}: no site {payload.site!r} to hold the "
                         f"payload")
    if spec.compiler.inertiafromgeom == mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_TRUE:
        raise ModelError(f"plant.payload: {path}: <compiler inertiafromgeom=\"true\"> takes "
                         f"every inertia from the geoms, which would drop the payload: use "
                         f"explicit inertials")
    b = int(model.site_bodyid[sid])
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b)
    if not name:
        raise ModelError(f"plant.payload_site: {path}: the body holding site "
                         f"{payload.site!r} has no name: name it")
    m1, c1 = float(model.body_mass[b]), np.array(model.body_ipos[b])
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, model.body_iquat[b])
    R = R.reshape(3, 3)
    I1 = R @ np.diag(model.body_inertia[b]) @ R.T
    m2, c2 = payload.mass, np.array(model.site_pos[sid])
    I2 = 0.4 * m2 * payload.radius**2 * np.eye(3)
    m = m1 + m2
    c = (m1 * c1 + m2 * c2) / m

    def shift(mass: float, d: np.ndarray) -> np.ndarray:
        return mass * (float(d @ d) * np.eye(3) - np.outer(d, d))

    I = I1 + shift(m1, c1 - c) + I2 + shift(m2, c2 - c)
    body = spec.body(name)
    body.mass = m
    body.ipos = c
    body.iquat = [1.0, 0.0, 0.0, 0.0]
    body.ialt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT
    body.inertia = [0.0, 0.0, 0.0]
    body.fullinertia = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
    body.explicitinertial = True
    body.add_geom(name="payload", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                  size=[payload.radius, 0, 0], pos=c2, rgba=[0.9, 0.45, 0.1, 1.0],
                  contype=0, conaffinity=0, mass=0.0, density=0.0)


def compile_arm(path: Path | str, motors: tuple[Motor, ...], dt: float = 1e-4,
                integrator: str = "rk4", payload: Payload | None = None,
                where: str = "plant.model") -> Any:
    """The MuJoCo model of the arm in ``path`` driven by ``motors``: a serial chain of hinges
    (:func:`~fadi_mj.plants.mujoco_tree.check_chain`), one motor per joint in the chain's
    order, each joint's armature J_m N^2 (:func:`~fadi_mj.domains.serial_arm.model.\
check_motors`); then the payload, the table's B_m N^2 added to each joint's damping, the
    actuators removed and the constraints off. Every fault a one-line ModelError or
    ValueError naming the element, after the key ``where`` that names the file
    (``plant.model``, ``system.model``)."""
    spec = load_spec(path)
    first = compile_spec(spec, path, dt, integrator)
    try:
        check_chain(first)
        names = joint_names(first)
    except ModelError as exc:
        raise ModelError(f"{where}: {path}: {exc}") from None
    check_motors(motors, names, first.dof_armature[first.jnt_dofadr[
        [int(first.body_jntadr[b]) for b in chain_bodies(first)]]], where)
    if payload is not None and payload.mass > 0:
        _add_payload(spec, first, payload, path)
    for name, m in zip(names, motors, strict=True):
        j = spec.joint(name)
        d = np.array(j.damping, dtype=float)
        d[0] += m.viscous
        j.damping = d
    for a in list(spec.actuators):
        spec.delete(a)
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    return compile_spec(spec, path, dt, integrator)


def arm_tree(model: Any, motors: tuple[Motor, ...]) -> Any:
    """The tree of a model :func:`compile_arm` made, its damping the MJCF's own: the kernels
    add the table's B_m N^2 (:func:`~fadi_mj.domains.serial_arm.model.arm_constants`),
    which MuJoCo's joint damping holds too, so it is taken out here."""
    from dataclasses import replace

    tree = tree_of(model)
    return replace(tree, damping=np.array(tree.damping) - [m.viscous for m in motors])


def check_against_mujoco(model: Any, tree: Any, where: str, states: int = 8) -> None:
    """A ModelError unless the twin's mass matrix, bias and forward dynamics of ``tree`` are
    MuJoCo's own on ``model`` (``mj_fullM``, ``qfrc_bias``, ``qacc`` at ``states`` seeded
    random states; 1e-9 relative): whatever the MJCF holds that the twin would miss (an
    element the checks above do not know) shows here, before any run."""
    from ...core import rigid

    links = chain_bodies(model)
    d = mujoco.MjData(model)
    qadr = [int(model.jnt_qposadr[model.body_jntadr[b]]) for b in links]
    dadr = [int(model.jnt_dofadr[model.body_jntadr[b]]) for b in links]
    rng = np.random.default_rng(0)
    M = np.zeros((model.nv, model.nv))
    for _ in range(states):
        q, qd, tau = (rng.uniform(-3, 3, tree.n), rng.uniform(-3, 3, tree.n),
                      rng.uniform(-1, 1, tree.n))
        mujoco.mj_resetData(model, d)
        d.qpos[qadr], d.qvel[dadr], d.qfrc_applied[dadr] = q, qd, tau
        mujoco.mj_forward(model, d)
        mujoco.mj_fullM(model, d, M)
        for what, mine, theirs in (
                ("mass matrix", rigid.mass_matrix(tree, q), M[np.ix_(dadr, dadr)]),
                ("bias (Coriolis, gravity)", rigid.bias(tree, q, qd), d.qfrc_bias[dadr]),
                ("accelerations", rigid.forward(tree, q, qd, tau), d.qacc[dadr])):
            scale = max(float(np.max(np.abs(theirs))), 1e-12)
            err = float(np.max(np.abs(mine - theirs))) / scale
            if not err <= 1e-9:
                raise ModelError(f"{where}: the analytic twin's {what} is not MuJoCo's on "
                                 f"this model ({err:.1e} relative at a random state): it "
                                 f"holds something the twin does not model")


def read_tree(path: Path | str, motors: tuple[Motor, ...], payload: Payload | None = None,
              where: str = "plant.model") -> tuple[Any, tuple[str, ...], Any]:
    """(tree, joint names, compiled model) of the arm as :func:`compile_arm` makes it
    (:func:`arm_tree`), its dynamics checked against MuJoCo's (:func:`check_against_mujoco`)."""
    model = compile_arm(path, motors, payload=payload, where=where)
    check_against_mujoco(model, tree_of(model), f"{where}: {path}")
    return arm_tree(model, motors), joint_names(model), model


def same_kinematics(a: Any, b: Any, names: tuple[str, ...], where: str) -> None:
    """A ModelError naming the first joint where the trees ``a`` (the plant's) and ``b``
    (the nominal model's) differ in structure: frames, anchors, axes, refs (masses may
    differ: that is the model's mismatch)."""
    if a.n != b.n:
        raise ModelError(f"{where}: the nominal model has {b.n} joints, the plant's "
                         f"{a.n}: its tree differs from the plant's")
    for j in range(a.n):
        for what, u, v in (("body frame", a.pos[j], b.pos[j]), ("orientation", a.rot[j],
                                                                 b.rot[j]),
                           ("hinge anchor", a.anchor[j], b.anchor[j]),
                           ("hinge axis", a.axis[j], b.axis[j]), ("ref", a.ref[j], b.ref[j])):
            if not np.allclose(u, v, rtol=0, atol=1e-9):
                raise ModelError(f"{where}: joint {names[j]!r}: its {what} differs from the "
                                 f"plant's ({np.round(np.ravel(v), 6).tolist()} against "
                                 f"{np.round(np.ravel(u), 6).tolist()}): the nominal tree "
                                 f"must be the plant's")


class MujocoSerialPlant:
    """The serial arm stepped by MuJoCo, its motor currents by exact steps (the loop's
    templates, :mod:`fadi_mj.domains.serial_arm.loop`).

    Parameters
    ----------
    path : Path
        The arm's MJCF.
    motors : tuple of Motor
        One per joint, in the chain's order.
    x0 : sequence of 3n
        Initial state (q_j, w_j, i_j).
    disturbances : sequence of 3n
        d_k(t, x) per channel (parsed expressions): d_q [rad/s], d_w [rad/s^2] (as joint
        torques M(q) d_w), d_i [A/s] (as voltages L d_i).
    dt : float
        Step [s] (MuJoCo's ``opt.timestep``).
    integrator : str
        MuJoCo integrator (``rk4`` is the twin's).
    payload : Payload, optional
    noise, noise_seed
        The loop's measurement noise.
    """

    name = "mujoco"

    def __init__(self, path: Path | str, motors: tuple[Motor, ...], x0: Sequence[float],
                 disturbances: Sequence[Any], dt: float = 1e-4, integrator: str = "rk4",
                 payload: Payload | None = None, noise: Sequence[Any] | None = None,
                 noise_seed: int = 0) -> None:
        from ...core.rigid_kernels import tree_scratch

        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {tuple(INTEGRATORS)}, got {integrator!r}")
        self.model = compile_arm(path, motors, dt, integrator, payload)
        self.data = mujoco.MjData(self.model)
        m, d = self.model, self.data
        tree, names = arm_tree(m, motors), joint_names(m)
        n = tree.n
        self.m = n
        self.dt = dt
        self.extra_labels = extra_labels(n)
        self.disturbances = tuple(disturbances)
        self.noise = tuple(noise) if noise is not None else None
        self.noise_seed = noise_seed
        joints = [m.joint(nm) for nm in names]
        qadr = np.array([j.qposadr[0] for j in joints], dtype=np.int64)
        dadr = np.array([j.dofadr[0] for j in joints], dtype=np.int64)
        sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, payload.site if payload else
                                "tool")
        decay, mean = step_constants(motors, dt)
        p = arm_constants(tree, motors, np.ones(n))
        step, kin = entry_points()
        self._data = MujocoSerialData(
            mp=m._address, dp=d._address, fn_step=step, fn_kin=kin, qpos=d.qpos, qvel=d.qvel,
            qfrc=d.qfrc_applied, site_xpos=d.site_xpos, xpos=d.xpos, qadr=qadr, dadr=dadr,
            tool=np.array([sid, chain_bodies(m)[-1]], dtype=np.int64), p=p, aux=np.zeros(n),
            tau=np.zeros(n), q=np.zeros(n), K=tree_scratch(n), H=np.zeros((n, n)),
            decay=decay, mean=mean, xp=np.zeros(3 * n), dp2=np.zeros(3 * n))
        self._standalone: Any = None
        self.reset(x0)

    def reset(self, x0: Sequence[float]) -> None:
        """To the state ``x0`` (3n entries)."""
        m, d, D = self.model, self.data, self._data
        n = D.aux.shape[0]
        if len(x0) != 3 * n:
            raise ValueError(f"x0 needs {3 * n} entries, got {len(x0)}")
        mujoco.mj_resetData(m, d)
        for j in range(n):
            d.qpos[D.qadr[j]] = float(x0[3 * j])
            d.qvel[D.dadr[j]] = float(x0[3 * j + 1])
            D.aux[j] = float(x0[3 * j + 2])
        mujoco.mj_forward(m, d)

    def state(self) -> np.ndarray:
        """The true state (q_j, w_j, i_j)."""
        D = self._data
        x = np.zeros(3 * D.aux.shape[0])
        for j in range(D.aux.shape[0]):
            x[3 * j] = D.qpos[D.qadr[j]]
            x[3 * j + 1] = D.qvel[D.dadr[j]]
            x[3 * j + 2] = D.aux[j]
        return x

    def warnings(self) -> dict[str, int]:
        """MuJoCo's warning counters that are non-zero."""
        return mj_warnings(self.data)

    def instability(self) -> str | None:
        """MuJoCo's words where it found its state unstable, else None."""
        return mj_instability(self.data)

    def loop_code(self) -> Any:
        """The templates this plant adds to the closed loop."""
        from ...kernel import PlantCode

        return PlantCode((serial_mujoco_read, serial_mujoco_step, serial_mujoco_extras), None)

    def loop_data(self) -> MujocoSerialData:
        """MjData's arrays, the currents and the scratch the templates read and advance."""
        return self._data

    def open_loop(self) -> Any:
        """This plant driven through the loop's own templates
        (:class:`fadi_mj.plants.base.OpenLoop`)."""
        if self._standalone is None:
            from ...plants.base import OpenLoop

            self._standalone = OpenLoop(self)
        return self._standalone



def tool_of(model: Any, site: str) -> tuple[int, tuple[float, float, float]]:
    """(link, point) of the tool: the link (0-based in the chain) that carries the site and
    the site's position in the link's frame, or the last link's origin where the model has
    no such site."""
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
    if sid < 0:
        return len(chain_bodies(model)) - 1, (0.0, 0.0, 0.0)
    try:
        link, point = point_in_link(model, int(model.site_bodyid[sid]), model.site_pos[sid])
    except ModelError as exc:
        raise ModelError(f"plant.payload_site: site {site!r}: {exc}") from None
    return link, (float(point[0]), float(point[1]), float(point[2]))


def body_of_site(path: Path | str, site: str) -> str:
    """The name of the body that holds ``site`` in the MJCF ``path`` (the last link where
    there is no such site)."""
    model = mujoco.MjModel.from_xml_path(str(path))
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
    b = int(model.site_bodyid[sid]) if sid >= 0 else chain_bodies(model)[-1]
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or ""
