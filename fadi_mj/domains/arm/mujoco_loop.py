"""The one-link arm on MuJoCo in the closed loop: read, step and extras as templates.

These run inside the compiled loop (:mod:`fadi_mj.kernel`) and from Python alike. They touch
MuJoCo only through the arrays of its ``MjData`` (``qpos``, ``qvel``, ``ctrl``,
``qfrc_applied``, ``xpos``, ``xquat``, ``mocap_quat``) and through ``mj_step`` and
``mj_kinematics`` called at the addresses the plant passes in (:mod:`fadi_mj.plants.native`);
this module does not import ``mujoco``.
"""

from __future__ import annotations

import math
from collections import namedtuple

from ...core.jit import template
from ...loops import dist  # a slot: the generated module binds it (fadi_mj.loops)
from ...plants.native import call_void_pp

#: Indices in ``MujocoArmData.idx``: hinge qpos and dof, motor actuator, payload, mount and link
#: bodies, mount hinge qpos and dof and its servo (dynamic mount).
I_QA, I_VA, I_ACT, I_PAYLOAD, I_MOUNT, I_LINK, I_MQ, I_MV, I_SERVO, I_MOCAP = range(10)
#: Constants in ``MujocoArmData.c``: L_a [H], K_tau [N m/A], K_m [V s/rad], H [Ohm], the joint
#: inertia D K_tau [kg m^2], the current's decay exp(-H dt/L_a) and its step mean.
C_LA, C_KT, C_KM, C_H, C_INERTIA, C_DECAY, C_MEAN = range(7)

#: The MuJoCo arm's data in the loop: model and data addresses, those of mj_step and
#: mj_kinematics, MjData's arrays (views), indices, ``aux`` = (mount angle phi [rad], armature
#: current I [A]) advanced in place, constants, the mount kind and scratch.
MujocoArmData = namedtuple("MujocoArmData", [
    "mp", "dp", "fn_step", "fn_kin", "qpos", "qvel", "ctrl", "qfrc", "xpos", "xquat",
    "mocap_quat", "idx", "aux", "c", "dynamic", "xp", "dp2"])


@template("plant_read")
def mujoco_arm_read(PL, x):
    """(theta, q_dot, I): theta = mount angle + joint angle, q_dot relative to the mount."""
    phi = PL.qpos[PL.idx[I_MQ]] if PL.dynamic else PL.aux[0]
    x[0] = phi + PL.qpos[PL.idx[I_QA]]
    x[1] = PL.qvel[PL.idx[I_VA]]
    x[2] = PL.aux[1]


@template("plant_step")
def mujoco_arm_step(PL, t, dt, v, x, dv, EX, RS, W):
    """Advance by ``dt`` [s] with terminal voltage ``v`` [V] held (plus L_a d_3).

    The current follows ``L_a dI/dt + H I + K_m q_dot = V + L_a d_3`` exactly for q_dot held at
    its start value, ``I(dt) = I_inf + (I - I_inf) exp(-H dt / L_a)``, and the actuator applies
    K_tau times the step's mean current; d_2 enters as the joint torque D K_tau d_2. The
    kinematic mount's angle follows dphi/dt = d_1 by Heun's rule; the dynamic mount's servo is
    driven to the rate d_1.
    """
    c = PL.c
    V = v[0] + c[C_LA] * dv[2]
    I_inf = (V - c[C_KM] * x[1]) / c[C_H]
    I0 = PL.aux[1]
    PL.ctrl[PL.idx[I_ACT]] = I_inf + (I0 - I_inf) * c[C_MEAN]
    PL.qfrc[PL.idx[I_VA]] = c[C_INERTIA] * dv[1]
    d1_start = dv[0]
    if PL.dynamic:
        PL.ctrl[PL.idx[I_SERVO]] = d1_start
    call_void_pp(PL.fn_step, PL.mp, PL.dp)
    PL.aux[1] = I_inf + (I0 - I_inf) * c[C_DECAY]
    if not PL.dynamic:
        PL.xp[0] = PL.aux[0] + dt * d1_start + PL.qpos[PL.idx[I_QA]]
        PL.xp[1] = PL.qvel[PL.idx[I_VA]]
        PL.xp[2] = PL.aux[1]
        dist(t + dt, PL.xp, PL.dp2, EX.cd, RS)
        PL.aux[0] = PL.aux[0] + 0.5 * dt * (d1_start + PL.dp2[0])
        PL.mocap_quat[PL.idx[I_MOCAP], 0] = math.cos(0.5 * PL.aux[0])
        PL.mocap_quat[PL.idx[I_MOCAP], 1] = 0.0
        PL.mocap_quat[PL.idx[I_MOCAP], 2] = -math.sin(0.5 * PL.aux[0])
        PL.mocap_quat[PL.idx[I_MOCAP], 3] = 0.0
        call_void_pp(PL.fn_kin, PL.mp, PL.dp)  # xpos, xquat of the moved mount's subtree


@template("plant_extras")
def mujoco_arm_extras(PL, out, j, col, t, x, v, dv):
    """Motor (terminal voltage V + L_a d_3, current, torque K_tau I), pose (mount angle, payload
    centre [m]) and MuJoCo's world quaternions (w first) of mount and link."""
    c = PL.c
    out[j, col] = v[0] + c[C_LA] * dv[2]
    out[j, col + 1] = PL.aux[1]
    out[j, col + 2] = c[C_KT] * PL.aux[1]
    out[j, col + 3] = PL.qpos[PL.idx[I_MQ]] if PL.dynamic else PL.aux[0]
    pb = PL.idx[I_PAYLOAD]
    for q in range(3):
        out[j, col + 4 + q] = PL.xpos[pb, q]
    mb = PL.idx[I_MOUNT]
    lb = PL.idx[I_LINK]
    for q in range(4):
        out[j, col + 7 + q] = PL.xquat[mb, q]
        out[j, col + 11 + q] = PL.xquat[lb, q]
    return 0
