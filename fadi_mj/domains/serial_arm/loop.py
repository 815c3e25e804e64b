"""The serial arm's two plants in the closed loop: read, step and extras as templates.

Both plants integrate the same motors the same way: each current exactly for its joint rate
held at the step's start, ``i(dt) = i_inf + (i - i_inf) exp(-R dt / L)``, ``i_inf = (V - N
K_b w) / R``, its joint torque N K_t times the step's mean current, the Coulomb friction
-T_c N tanh(w / w_s) at the step's start, and the rate-level disturbances d_w as the joint
torques M(q) d_w, all held over the step; the mechanics by classical RK4 (the viscous damping
inside its stages). The MuJoCo plant (:func:`serial_mujoco_step`) hands the torques to
``mj_step`` as ``qfrc_applied``; the analytic twin (:func:`serial_twin_step`) integrates the
project's own recursive dynamics (:func:`fadi_mj.core.rigid_kernels.tree_rk4_step`). The
angle-level disturbances d_q enter as rate offsets of the angles, integrated by Heun's rule
after the step, in both. This module does not import ``mujoco``: the MuJoCo templates touch
``MjData``'s arrays and call ``mj_step``/``mj_kinematics`` at the addresses the plant
passes in.
"""

from __future__ import annotations

import math
from collections import namedtuple

from ...core.jit import kernel, template
from ...core.rigid_kernels import BODY, HEAD, tree_crba, tree_kinematics, tree_rk4_step
from ...loops import dist  # a slot: the generated module binds it (fadi_mj.loops)
from ...plants.native import call_void_pp
from .model import A_E, A_K, A_L, A_R, A_TC, A_WS, MJ

#: The twin's data in the loop: ``p`` the plant's packed constants
#: (:func:`fadi_mj.domains.serial_arm.model.arm_constants`), the joint angles ``q`` and rates
#: ``qd`` and the currents ``aux`` (advanced in place), the held torques ``tau``, the tree's
#: scratch ``K`` and RK4's ``S``, the mass matrix ``H``, each current's step ``decay``
#: exp(-R dt/L) and ``mean``, the predicted state ``xp`` and its disturbances ``dp2``, the
#: tool point ``tool`` (3, in the frame of body ``tb[0]``) and ``pt`` (3, its world
#: position).
TwinData = namedtuple("TwinData", ["p", "q", "qd", "aux", "tau", "K", "S", "H", "decay",
                                   "mean", "xp", "dp2", "tool", "tb", "pt"])
#: The MuJoCo plant's data: model and data addresses, those of mj_step and mj_kinematics,
#: MjData's ``qpos``, ``qvel``, ``qfrc_applied``, ``site_xpos``, ``xpos``, the joints' qpos
#: and dof addresses ``qadr``, ``dadr`` (n each), ``tool`` = (site id, body id) of the tool
#: point (site -1: the last body's origin), and the twin's arrays for the motors and M(q).
MujocoSerialData = namedtuple("MujocoSerialData", [
    "mp", "dp", "fn_step", "fn_kin", "qpos", "qvel", "qfrc", "site_xpos", "xpos", "qadr",
    "dadr", "tool", "p", "aux", "tau", "q", "K", "H", "decay", "mean", "xp", "dp2"])


@kernel
def serial_motors(p, x, v, dv, decay, mean, aux, tau):
    """Each motor's current over the step (exact for its rate held), in place on ``aux``, and
    the held joint torques into ``tau``: N K_t times the mean current, less T_c N tanh(w/w_s)
    at the step's start; ``x`` the chain-major state, ``v`` the voltages, ``dv[3j+2]`` the
    voltage-level disturbance (L d_i added to V)."""
    n = aux.shape[0]
    a0 = HEAD + BODY * int(p[0])
    for j in range(n):
        a = a0 + MJ * j
        w = x[3 * j + 1]
        V = v[j] + p[a + A_L] * dv[3 * j + 2]
        i_inf = (V - p[a + A_E] * w) / p[a + A_R]
        i0 = aux[j]
        im = i_inf + (i0 - i_inf) * mean[j]
        aux[j] = i_inf + (i0 - i_inf) * decay[j]
        tau[j] = p[a + A_K] * im - p[a + A_TC] * math.tanh(w / p[a + A_WS])
    return 0


@kernel
def motor_extras(p, aux, v, dv, out, j, col):
    """Each motor's terminal voltage V + L d_i [V], current [A] and joint torque N K_t i
    [N m] into row ``j`` of ``out`` from column ``col`` (the ``motor`` stream)."""
    a0 = HEAD + BODY * int(p[0])
    for m in range(aux.shape[0]):
        a = a0 + MJ * m
        out[j, col + 3 * m] = v[m] + p[a + A_L] * dv[3 * m + 2]
        out[j, col + 3 * m + 1] = aux[m]
        out[j, col + 3 * m + 2] = p[a + A_K] * aux[m]
    return 0


@kernel
def serial_disturbance_torques(p, q, dv, K, H, tau):
    """``tau += M(q) d_w`` (d_w = dv[3j+1]: the rate-level disturbances), which adds d_w to
    each joint's acceleration at the step's start (M(q) there, held over the step like every
    torque, in both plants); nothing computed where every d_w is zero."""
    n = q.shape[0]
    some = False
    for j in range(n):
        if dv[3 * j + 1] != 0.0:
            some = True
    if not some:
        return 0
    tree_crba(p, q, K, H)
    for j in range(n):
        s = 0.0
        for k in range(n):
            s += H[j, k] * dv[3 * k + 1]
        tau[j] += s
    return 0


@kernel
def tree_point(p, q, K, body, local, out):
    """The world position [m] of the point ``local`` of body ``body`` (0-based) at the angles
    ``q`` into ``out`` (3): the bodies' frames composed from the world's."""
    tree_kinematics(p, q, K)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    x0 = x1 = x2 = 0.0
    for i in range(body + 1):
        E = K.E[i]  # parent -> body: the body's axes in the parent are E's rows
        o0, o1, o2 = K.o[i, 0], K.o[i, 1], K.o[i, 2]
        x0, x1, x2 = (x0 + r00 * o0 + r01 * o1 + r02 * o2, x1 + r10 * o0 + r11 * o1 + r12 * o2,
                      x2 + r20 * o0 + r21 * o1 + r22 * o2)
        n00 = r00 * E[0, 0] + r01 * E[0, 1] + r02 * E[0, 2]
        n01 = r00 * E[1, 0] + r01 * E[1, 1] + r02 * E[1, 2]
        n02 = r00 * E[2, 0] + r01 * E[2, 1] + r02 * E[2, 2]
        n10 = r10 * E[0, 0] + r11 * E[0, 1] + r12 * E[0, 2]
        n11 = r10 * E[1, 0] + r11 * E[1, 1] + r12 * E[1, 2]
        n12 = r10 * E[2, 0] + r11 * E[2, 1] + r12 * E[2, 2]
        n20 = r20 * E[0, 0] + r21 * E[0, 1] + r22 * E[0, 2]
        n21 = r20 * E[1, 0] + r21 * E[1, 1] + r22 * E[1, 2]
        n22 = r20 * E[2, 0] + r21 * E[2, 1] + r22 * E[2, 2]
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = n00, n01, n02, n10, n11, n12, n20, n21, n22
    out[0] = x0 + r00 * local[0] + r01 * local[1] + r02 * local[2]
    out[1] = x1 + r10 * local[0] + r11 * local[1] + r12 * local[2]
    out[2] = x2 + r20 * local[0] + r21 * local[1] + r22 * local[2]
    return 0


# ------------------------------------------------------------------ the analytic twin
@template("plant_read")
def serial_twin_read(PL, x):
    """(q_j, w_j, i_j) of every joint."""
    for j in range(PL.q.shape[0]):
        x[3 * j] = PL.q[j]
        x[3 * j + 1] = PL.qd[j]
        x[3 * j + 2] = PL.aux[j]


@template("plant_step")
def serial_twin_step(PL, t, dt, v, x, dv, EX, RS, W):
    """Advance by ``dt`` [s] with the voltages ``v`` held: the motors, then RK4 of the
    project's rigid-body dynamics under the held torques, then the angle offsets d_q."""
    n = PL.q.shape[0]
    serial_motors(PL.p, x, v, dv, PL.decay, PL.mean, PL.aux, PL.tau)
    serial_disturbance_torques(PL.p, PL.q, dv, PL.K, PL.H, PL.tau)
    tree_rk4_step(PL.p, PL.q, PL.qd, PL.tau, dt, PL.K, PL.S)
    for j in range(n):
        PL.xp[3 * j] = PL.q[j] + dt * dv[3 * j]
        PL.xp[3 * j + 1] = PL.qd[j]
        PL.xp[3 * j + 2] = PL.aux[j]
    dist(t + dt, PL.xp, PL.dp2, EX.cd, RS)
    for j in range(n):
        PL.q[j] = PL.q[j] + 0.5 * dt * (dv[3 * j] + PL.dp2[3 * j])


@template("plant_extras")
def serial_twin_extras(PL, out, j, col, t, x, v, dv):
    """Motors (terminal voltage V + L d, current, joint torque N K_t i, each joint) and the
    tool point's world position [m]."""
    n = PL.q.shape[0]
    motor_extras(PL.p, PL.aux, v, dv, out, j, col)
    tree_point(PL.p, PL.q, PL.K, PL.tb[0], PL.tool, PL.pt)
    for r in range(3):
        out[j, col + 3 * n + r] = PL.pt[r]
    return 0


# ------------------------------------------------------------------ MuJoCo
@template("plant_read")
def serial_mujoco_read(PL, x):
    """Joint angles and rates from MjData, currents from ``aux``."""
    for j in range(PL.aux.shape[0]):
        x[3 * j] = PL.qpos[PL.qadr[j]]
        x[3 * j + 1] = PL.qvel[PL.dadr[j]]
        x[3 * j + 2] = PL.aux[j]


@template("plant_step")
def serial_mujoco_step(PL, t, dt, v, x, dv, EX, RS, W):
    """Advance by ``dt`` [s] with the voltages ``v`` held: the motors, their torques (and
    M(q) d_w) as ``qfrc_applied``, ``mj_step``, then the angle offsets d_q; the poses
    brought up to the new state (``mj_kinematics``)."""
    n = PL.aux.shape[0]
    serial_motors(PL.p, x, v, dv, PL.decay, PL.mean, PL.aux, PL.tau)
    for k in range(n):
        PL.q[k] = x[3 * k]
    serial_disturbance_torques(PL.p, PL.q, dv, PL.K, PL.H, PL.tau)
    for k in range(n):
        PL.qfrc[PL.dadr[k]] = PL.tau[k]
    call_void_pp(PL.fn_step, PL.mp, PL.dp)
    for k in range(n):
        PL.xp[3 * k] = PL.qpos[PL.qadr[k]] + dt * dv[3 * k]
        PL.xp[3 * k + 1] = PL.qvel[PL.dadr[k]]
        PL.xp[3 * k + 2] = PL.aux[k]
    dist(t + dt, PL.xp, PL.dp2, EX.cd, RS)
    for k in range(n):
        PL.qpos[PL.qadr[k]] = PL.qpos[PL.qadr[k]] + 0.5 * dt * (dv[3 * k] + PL.dp2[3 * k])
    call_void_pp(PL.fn_kin, PL.mp, PL.dp)


@template("plant_extras")
def serial_mujoco_extras(PL, out, j, col, t, x, v, dv):
    """Motors (as :func:`serial_twin_extras`) and the tool point's world position [m] from
    MjData (the tool site's, else the last body's origin)."""
    n = PL.aux.shape[0]
    motor_extras(PL.p, PL.aux, v, dv, out, j, col)
    for r in range(3):
        if PL.tool[0] >= 0:
            out[j, col + 3 * n + r] = PL.site_xpos[PL.tool[0], r]
        else:
            out[j, col + 3 * n + r] = PL.xpos[PL.tool[1], r]
    return 0
