"""A compiled MuJoCo model's serial chain of hinges as a :class:`fadi_mj.core.rigid.Tree`: the
bodies' frames, the hinges' anchors and axes, the inertials and the armature, as MuJoCo
compiled them (issue 32: the analytic twin of an arm given as MJCF).

This module imports ``mujoco`` (the MuJoCo plant code); the dynamics it feeds import numpy
only.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from ..core.rigid import Tree
from .mujoco_common import ModelError


def _name(model: Any, obj: Any, i: int) -> str:
    name = mujoco.mj_id2name(model, obj, i)
    return repr(name) if name else f"#{i}"


def chain_bodies(model: Any) -> list[int]:
    """The bodies that turn (one hinge each), in the model's order: the chain's links. The
    bodies without a joint are welded to the link above them (folded into it by
    :func:`tree_of`), or to the world (static: left out)."""
    return [b for b in range(1, model.nbody) if model.body_jntnum[b] > 0]


def moving_ancestor(model: Any, b: int) -> int:
    """The nearest body above ``b`` that turns (0: the world)."""
    a = int(model.body_parentid[b])
    while a > 0 and model.body_jntnum[a] == 0:
        a = int(model.body_parentid[a])
    return a


def _mat(quat: np.ndarray) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, quat)
    return out.reshape(3, 3)


def pose_in(model: Any, b: int, a: int) -> tuple[np.ndarray, np.ndarray]:
    """(R, p) of body ``b``'s frame in its ancestor ``a``'s at q = qpos0 over the welded
    bodies between them: x_a = R x_b + p."""
    R, p = np.eye(3), np.zeros(3)
    cur = b
    while cur != a:
        Rc = _mat(model.body_quat[cur])
        R, p = Rc @ R, Rc @ p + np.asarray(model.body_pos[cur], dtype=float)
        cur = int(model.body_parentid[cur])
    return R, p


def check_chain(model: Any) -> None:
    """A :class:`ModelError` naming the element unless ``model`` is a serial chain of hinge
    joints: every body turns about one hinge or none (welded to the body above it), each
    link's nearest turning ancestor is the link before it (no branch), and the model has no
    tendon, no joint spring, frictionloss or nonlinear damping, no gravity compensation, no
    fluid forces and no gravity, damper or spring disabled (what the twin of :func:`tree_of`
    does not model)."""
    body, joint = mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_JOINT
    if model.ntendon:
        raise ModelError(f"tendon {_name(model, mujoco.mjtObj.mjOBJ_TENDON, 0)}: a serial "
                         f"chain of hinges has no tendon")
    for j in range(model.njnt):
        if model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
            kind = mujoco.mjtJoint(model.jnt_type[j]).name[6:].lower()
            raise ModelError(f"joint {_name(model, joint, j)}: a {kind} joint; a serial chain "
                             f"has hinges only")
        if model.jnt_stiffness[j] != 0.0:
            raise ModelError(f"joint {_name(model, joint, j)}: has a spring (stiffness "
                             f"{model.jnt_stiffness[j]:g} N m/rad), which the analytic twin "
                             f"does not model: remove it")
        d = int(model.jnt_dofadr[j])
        if np.any(model.dof_dampingpoly[d] != 0.0) or model.dof_frictionloss[d] != 0.0:
            raise ModelError(f"joint {_name(model, joint, j)}: has nonlinear damping or "
                             f"frictionloss, which the analytic twin does not model (give "
                             f"the Coulomb friction in the motor table: T_c)")
    opt = model.opt
    for flag, what in ((mujoco.mjtDisableBit.mjDSBL_GRAVITY, "gravity"),
                       (mujoco.mjtDisableBit.mjDSBL_DAMPER, "damper"),
                       (mujoco.mjtDisableBit.mjDSBL_SPRING, "spring")):
        if opt.disableflags & int(flag):
            raise ModelError(f"<option><flag {what}=\"disable\">: the analytic twin steps "
                             f"{what} forces as the model gives them: remove the flag")
    if opt.density != 0.0 or opt.viscosity != 0.0 or np.any(np.asarray(opt.wind) != 0.0):
        raise ModelError(f"<option density/viscosity/wind>: fluid forces (density "
                         f"{opt.density:g}, viscosity {opt.viscosity:g}), which the analytic "
                         f"twin does not model: remove them")
    links = chain_bodies(model)
    if not links:
        raise ModelError("the model has no hinge joint: a serial chain needs one at least")
    for b in range(1, model.nbody):
        if model.body_jntnum[b] > 1:
            raise ModelError(f"body {_name(model, body, b)}: has {model.body_jntnum[b]} "
                             f"joints; each body of a serial chain turns about one hinge")
        if model.body_gravcomp[b] != 0.0:
            raise ModelError(f"body {_name(model, body, b)}: has gravcomp "
                             f"{model.body_gravcomp[b]:g}, which the analytic twin does not "
                             f"model: remove it")
    for k, b in enumerate(links):
        a = moving_ancestor(model, b)
        want = links[k - 1] if k else 0
        if a != want:
            raise ModelError(f"body {_name(model, body, b)}: it turns on body "
                             f"{_name(model, body, a)}, not on the link before it "
                             f"({_name(model, body, want)}): a branch (a serial chain has "
                             f"none)")


def _inertial(model: Any, b: int) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass, centre, inertia about the centre) of body ``b`` in its own frame."""
    R = _mat(model.body_iquat[b])
    return (float(model.body_mass[b]), np.asarray(model.body_ipos[b], dtype=float),
            R @ np.diag(model.body_inertia[b]) @ R.T)


def _link_inertial(model: Any, link: int) -> tuple[float, np.ndarray, np.ndarray]:
    """The link's inertial with every body welded to it folded in (parallel axes), in the
    link's frame."""
    parts = [_inertial(model, link)]
    for b in range(1, model.nbody):
        if model.body_jntnum[b] == 0 and moving_ancestor(model, b) == link:
            m, c, I = _inertial(model, b)
            R, p = pose_in(model, b, link)
            parts.append((m, R @ c + p, R @ I @ R.T))
    mass = sum(m for m, _, _ in parts)
    if len(parts) == 1 or mass <= 0:
        return parts[0]
    com = sum(m * c for m, c, _ in parts) / mass
    inertia = np.zeros((3, 3))
    for m, c, I in parts:
        d = c - com
        inertia += I + m * (float(d @ d) * np.eye(3) - np.outer(d, d))
    return mass, com, inertia


def point_in_link(model: Any, body: int, point: np.ndarray) -> tuple[int, np.ndarray]:
    """(link index in the chain, position in the link's frame) of ``point`` of ``body``
    (a link, or a body welded to one); a ModelError for a body welded to the world."""
    links = chain_bodies(model)
    link = body if model.body_jntnum[body] > 0 else moving_ancestor(model, body)
    if link == 0:
        raise ModelError(f"body {_name(model, mujoco.mjtObj.mjOBJ_BODY, body)}: does not "
                         f"move (welded to the world): no point of the chain is on it")
    R, p = pose_in(model, body, link)
    return links.index(link), R @ np.asarray(point, dtype=float) + p


def tree_of(model: Any) -> Tree:
    """The :class:`~fadi_mj.core.rigid.Tree` of a compiled serial chain of hinges
    (:func:`check_chain`), in its links' order (:func:`chain_bodies`): each link's frame in
    the link before it (the world for the first) over the welded bodies between, its
    inertial with the bodies welded to it folded in."""
    check_chain(model)
    links = chain_bodies(model)
    n = len(links)
    joints = [int(model.body_jntadr[b]) for b in links]
    frames = [pose_in(model, b, moving_ancestor(model, b)) for b in links]
    inertials = [_link_inertial(model, b) for b in links]
    return Tree(
        parent=np.arange(-1, n - 1),
        pos=np.array([p for _, p in frames], dtype=float),
        rot=np.array([R for R, _ in frames]),
        anchor=np.array([model.jnt_pos[j] for j in joints], dtype=float),
        axis=np.array([model.jnt_axis[j] for j in joints], dtype=float),
        mass=np.array([m for m, _, _ in inertials], dtype=float),
        com=np.array([c for _, c, _ in inertials], dtype=float),
        inertia=np.array([I for _, _, I in inertials]),
        armature=np.array([model.dof_armature[model.jnt_dofadr[j]] for j in joints],
                          dtype=float),
        gravity=np.array(model.opt.gravity, dtype=float),
        ref=np.array([model.qpos0[model.jnt_qposadr[j]] for j in joints], dtype=float),
        damping=np.array([model.dof_damping[model.jnt_dofadr[j]] for j in joints],
                         dtype=float),
    )
