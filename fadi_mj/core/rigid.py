"""Recursive rigid-body dynamics of a serial chain of hinge joints: the analytic twin of an arm
given as MJCF (issue 32; numpy only).

A :class:`Tree` holds what the dynamics need of each body, in MuJoCo's conventions (its
compiled model's ``body_pos``, ``body_quat``, ``jnt_pos``, ``jnt_axis``, ``body_ipos``,
``body_iquat``, ``body_inertia``, ``body_mass``, ``dof_armature``): the body's frame in its
parent's at q = 0, its hinge's anchor and axis in its own frame, its centre of mass and
inertia. :func:`fadi_mj.plants.mujoco_tree.tree_of` builds one from an ``MjModel``. The
algorithms are Featherstone's (Rigid Body Dynamics Algorithms, Springer 2008): spatial
motion vectors ``[angular; linear at the body's origin]`` in body coordinates, the recursive
Newton-Euler algorithm (RNEA, chapter 5.3) for the inverse dynamics and the bias, and the
composite rigid-body algorithm (CRBA, chapter 6.2) for the joint-space mass matrix. The rotor
inertia reflected through a gear (``armature`` = J_m N^2) adds to the mass matrix's diagonal
and to nothing else, as in MuJoCo.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Tree:
    """A serial chain of n bodies, each turning about one hinge; body i's parent is body
    ``parent[i]`` (-1: the world).

    Attributes
    ----------
    parent : (n,) int
        The parent of each body (-1: the world; a serial chain: i - 1).
    pos : (n, 3) float
        Each body's frame origin in its parent's frame at q = 0 [m].
    rot : (n, 3, 3) float
        Each body's frame orientation in its parent's at q = 0 (columns: its axes).
    anchor : (n, 3) float
        The hinge's anchor in the body's frame [m].
    axis : (n, 3) float
        The hinge's unit axis in the body's frame.
    mass : (n,) float
        Each body's mass [kg].
    com : (n, 3) float
        Its centre of mass in its frame [m].
    inertia : (n, 3, 3) float
        Its inertia about the centre of mass, in its frame [kg m^2].
    armature : (n,) float
        The inertia added to each joint (a geared rotor: J_m N^2) [kg m^2].
    gravity : (3,) float
        Gravity in the world frame [m/s^2].
    ref : (n,) float
        Each hinge's angle at which the body's frame is ``pos``, ``rot`` (MuJoCo's
        ``qpos0``, the joint's ``ref``) [rad].
    damping : (n,) float, optional
        Each hinge's viscous damping (MuJoCo's ``dof_damping``): the passive torque
        -damping qd [N m s/rad]; default zero.
    """

    parent: np.ndarray
    pos: np.ndarray
    rot: np.ndarray
    anchor: np.ndarray
    axis: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    armature: np.ndarray
    gravity: np.ndarray
    ref: np.ndarray
    damping: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.damping is None:
            object.__setattr__(self, "damping", np.zeros(self.parent.shape[0]))

    @property
    def n(self) -> int:
        return int(self.parent.shape[0])


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """The rotation by ``angle`` [rad] about the unit ``axis`` (Rodrigues)."""
    K = _skew(axis)
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def _transform(E: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Featherstone's X from a frame to one rotated by E (its axes in the first's: E^T)
    with its origin at r (in the first's coordinates): 6x6, motion vectors."""
    X = np.zeros((6, 6))
    X[:3, :3] = E
    X[3:, 3:] = E
    X[3:, :3] = -E @ _skew(r)
    return X


def _cross_motion(v: np.ndarray) -> np.ndarray:
    """v x (motion vectors)."""
    X = np.zeros((6, 6))
    X[:3, :3] = _skew(v[:3])
    X[3:, 3:] = _skew(v[:3])
    X[3:, :3] = _skew(v[3:])
    return X


def spatial_inertia(mass: float, com: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """The 6x6 spatial inertia at a body's origin of ``mass`` at ``com`` with ``inertia``
    about it (Featherstone eq. 2.63)."""
    C = _skew(com)
    out = np.zeros((6, 6))
    out[:3, :3] = inertia + mass * (C @ C.T)
    out[:3, 3:] = mass * C
    out[3:, :3] = mass * C.T
    out[3:, 3:] = mass * np.eye(3)
    return out


def _kinematics(tree: Tree, q: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray],
                                                     list[np.ndarray]]:
    """Each body's X from its parent at q, its motion subspace S (hinge: [a; p x a]) and
    its spatial inertia."""
    Xs, Ss, Is = [], [], []
    for i in range(tree.n):
        a, p = tree.axis[i], tree.anchor[i]
        R = axis_rotation(a, float(q[i]) - float(tree.ref[i]))
        E = (tree.rot[i] @ R).T  # parent -> body coordinates
        origin = tree.pos[i] + tree.rot[i] @ (p - R @ p)  # in the parent's frame
        Xs.append(_transform(E, origin))
        Ss.append(np.concatenate([a, np.cross(p, a)]))
        Is.append(spatial_inertia(float(tree.mass[i]), tree.com[i], tree.inertia[i]))
    return Xs, Ss, Is


def rnea(tree: Tree, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
         gravity: bool = True) -> np.ndarray:
    """The joint torques [N m] that give the accelerations ``qdd`` at (q, qd): M(q) qdd +
    C(q, qd) qd + g(q), the armature's part of M left out (RNEA; gravity as a base
    acceleration)."""
    Xs, Ss, Is = _kinematics(tree, q)
    n = tree.n
    v = [np.zeros(6)] * n
    a = [np.zeros(6)] * n
    f = [np.zeros(6)] * n
    a0 = np.concatenate([np.zeros(3), -tree.gravity]) if gravity else np.zeros(6)
    for i in range(n):
        p = tree.parent[i]
        vp = v[p] if p >= 0 else np.zeros(6)
        ap = a[p] if p >= 0 else a0
        vj = Ss[i] * qd[i]
        v[i] = Xs[i] @ vp + vj
        a[i] = Xs[i] @ ap + Ss[i] * qdd[i] + _cross_motion(v[i]) @ vj
        f[i] = Is[i] @ a[i] - _cross_motion(v[i]).T @ (Is[i] @ v[i])
    tau = np.zeros(n)
    for i in range(n - 1, -1, -1):
        tau[i] = Ss[i] @ f[i]
        p = tree.parent[i]
        if p >= 0:
            f[p] = f[p] + Xs[i].T @ f[i]
    return tau


def bias(tree: Tree, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """C(q, qd) qd + g(q) [N m]: MuJoCo's ``qfrc_bias``."""
    return rnea(tree, q, qd, np.zeros(tree.n))


def mass_matrix(tree: Tree, q: np.ndarray) -> np.ndarray:
    """The joint-space mass matrix M(q) [kg m^2] with the armature on its diagonal (CRBA):
    MuJoCo's ``mj_fullM``."""
    Xs, Ss, Is = _kinematics(tree, q)
    n = tree.n
    Ic = [I.copy() for I in Is]
    for i in range(n - 1, -1, -1):
        p = tree.parent[i]
        if p >= 0:
            Ic[p] = Ic[p] + Xs[i].T @ Ic[i] @ Xs[i]
    H = np.diag(np.asarray(tree.armature, dtype=float)).copy()
    for i in range(n):
        F = Ic[i] @ Ss[i]
        H[i, i] += Ss[i] @ F
        j = i
        while tree.parent[j] >= 0:
            F = Xs[j].T @ F
            j = int(tree.parent[j])
            H[i, j] = H[j, i] = Ss[j] @ F
    return H


def forward(tree: Tree, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """The accelerations [rad/s^2] under the joint torques ``tau``: M^-1 (tau - bias -
    damping qd), MuJoCo's ``qacc`` under ``qfrc_applied`` = tau (its passive force is the
    damping's)."""
    return np.linalg.solve(mass_matrix(tree, q), tau - bias(tree, q, qd)
                           - np.asarray(tree.damping) * np.asarray(qd))
