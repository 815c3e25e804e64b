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


def check_chain(model: Any) -> None:
    """A :class:`ModelError` naming the element unless ``model`` is a serial chain of hinge
    joints: every body below the world has one hinge, its parent the body before it, and
    the model has no tendon, no joint spring, frictionloss or nonlinear damping and no
    gravity compensation (what the twin of :func:`tree_of` does not model)."""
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
    for b in range(1, model.nbody):
        if model.body_jntnum[b] != 1:
            raise ModelError(f"body {_name(model, body, b)}: has {model.body_jntnum[b]} "
                             f"joints; each body of a serial chain turns about one hinge")
        if model.body_parentid[b] != b - 1:
            raise ModelError(f"body {_name(model, body, b)}: its parent is body "
                             f"{_name(model, body, int(model.body_parentid[b]))}, not the body "
                             f"before it: a branch (a serial chain has none)")
        if model.body_gravcomp[b] != 0.0:
            raise ModelError(f"body {_name(model, body, b)}: has gravcomp "
                             f"{model.body_gravcomp[b]:g}, which the analytic twin does not "
                             f"model: remove it")


def tree_of(model: Any) -> Tree:
    """The :class:`~fadi_mj.core.rigid.Tree` of a compiled serial chain of hinges
    (:func:`check_chain`), in its bodies' order (joint i turns body i + 1)."""
    check_chain(model)
    n = model.nbody - 1

    def mat(quat: np.ndarray) -> np.ndarray:
        out = np.zeros(9)
        mujoco.mju_quat2Mat(out, quat)
        return out.reshape(3, 3)

    bodies = range(1, model.nbody)
    joints = [int(model.body_jntadr[b]) for b in bodies]
    inertia = []
    for b in bodies:
        R = mat(model.body_iquat[b])
        inertia.append(R @ np.diag(model.body_inertia[b]) @ R.T)
    return Tree(
        parent=np.arange(-1, n - 1),
        pos=np.array([model.body_pos[b] for b in bodies], dtype=float),
        rot=np.array([mat(model.body_quat[b]) for b in bodies]),
        anchor=np.array([model.jnt_pos[j] for j in joints], dtype=float),
        axis=np.array([model.jnt_axis[j] for j in joints], dtype=float),
        mass=np.array([model.body_mass[b] for b in bodies], dtype=float),
        com=np.array([model.body_ipos[b] for b in bodies], dtype=float),
        inertia=np.array(inertia),
        armature=np.array([model.dof_armature[model.jnt_dofadr[j]] for j in joints],
                          dtype=float),
        gravity=np.array(model.opt.gravity, dtype=float),
        ref=np.array([model.qpos0[model.jnt_qposadr[j]] for j in joints], dtype=float),
        damping=np.array([model.dof_damping[model.jnt_dofadr[j]] for j in joints],
                         dtype=float),
    )
