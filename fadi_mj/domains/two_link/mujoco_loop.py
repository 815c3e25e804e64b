"""The two-link arm on MuJoCo in the closed loop: read, step and extras as templates.

These mirror :mod:`fadi_mj.domains.arm.mujoco_loop`: they run inside the compiled loop
(:mod:`fadi_mj.kernel`) and from Python alike, touch MuJoCo only through the arrays of its
``MjData`` (``qpos``, ``qvel``, ``ctrl``, ``qfrc_applied``, ``xpos``, ``xquat``) and call
``mj_step`` and ``mj_kinematics`` at the addresses the plant passes in; this module does not
import ``mujoco``. The input ``v`` has two entries (V1, V2) [V]; the state and the disturbances
``dv`` six, chain-major (q1, w1, i1, q2, w2, i2).
"""

from __future__ import annotations

import math
from collections import namedtuple

from ...core.jit import template
from ...loops import dist  # a slot: the generated module binds it (fadi_mj.loops)
from ...plants.native import call_void_pp

#: Indices in ``MujocoTwoLinkData.idx``: shoulder and elbow qpos and dof, the two actuators,
#: bodies link1, link2 and payload.
I_Q1, I_Q2, I_V1, I_V2, I_ACT1, I_ACT2, I_LINK1, I_LINK2, I_PAYLOAD = range(9)
#: Constants in ``MujocoTwoLinkData.c``: R [Ohm], L [H], back-EMF gains N_j k_b [V s/rad],
#: torque gains N_j k_t [N m/A], the current's decay exp(-R dt/L) over a step and its step
#: mean (1 - decay)/(R dt/L), and M(q)'s constants a1, a2, a3, J_m1 N1^2, J_m2 N2^2 [kg m^2]
#: (for the disturbance torques M(q) d).
(C_R, C_L, C_E1, C_E2, C_K1, C_K2, C_DECAY, C_MEAN, C_A1, C_A2, C_A3, C_JA1,
 C_JA2) = range(13)
N_CONSTS = 13

#: The MuJoCo two-link arm's data in the loop: model and data addresses, those of mj_step and
#: mj_kinematics, MjData's arrays (views), indices, ``aux`` = the motor currents (i1, i2) [A]
#: advanced in place, constants and scratch (``xp``, ``dp2``: the predicted state and the
#: disturbances at the step's end).
MujocoTwoLinkData = namedtuple("MujocoTwoLinkData", [
    "mp", "dp", "fn_step", "fn_kin", "qpos", "qvel", "ctrl", "qfrc", "xpos", "xquat", "idx",
    "aux", "c", "xp", "dp2"])


@template("plant_read")
def mujoco_two_link_read(PL, x):
    """(q1, w1, i1, q2, w2, i2): joint angles and rates from MjData, currents from ``aux``."""
    x[0] = PL.qpos[PL.idx[I_Q1]]
    x[1] = PL.qvel[PL.idx[I_V1]]
    x[2] = PL.aux[0]
    x[3] = PL.qpos[PL.idx[I_Q2]]
    x[4] = PL.qvel[PL.idx[I_V2]]
    x[5] = PL.aux[1]


@template("plant_step")
def mujoco_two_link_step(PL, t, dt, v, x, dv, EX, RS, W):
    """Advance by ``dt`` [s] with the terminal voltages ``v`` = (V1, V2) [V] held.

    Each motor's current follows ``L di/dt + R i + N k_b w = V + L d_i`` exactly for the joint
    rate w held at its start value, ``i(dt) = i_inf + (i - i_inf) exp(-R dt / L)``, and its
    actuator applies N k_t times the step's mean current (``ctrl`` = the mean current). The
    rate-level disturbances d_w = (dv[1], dv[4]) enter as the joint torques M(q) d_w (q at the
    step's start), which add exactly d_w to each joint's acceleration; the angle-level ones
    (dv[0], dv[3]) as rate offsets of the angles, dq/dt = w + d_q, integrated by Heun's rule
    after MuJoCo's step. The poses are brought up to the new state (``mj_kinematics``).
    """
    c = PL.c
    for j in range(2):
        b = 3 * j
        V = v[j] + c[C_L] * dv[b + 2]
        i_inf = (V - c[C_E1 + j] * x[b + 1]) / c[C_R]
        i0 = PL.aux[j]
        PL.ctrl[PL.idx[I_ACT1 + j]] = i_inf + (i0 - i_inf) * c[C_MEAN]
        PL.aux[j] = i_inf + (i0 - i_inf) * c[C_DECAY]
    c2 = math.cos(x[3])
    m12 = c[C_A2] + c[C_A3] * c2
    m11 = c[C_A1] + c[C_A2] + 2.0 * c[C_A3] * c2 + c[C_JA1]
    m22 = c[C_A2] + c[C_JA2]
    PL.qfrc[PL.idx[I_V1]] = m11 * dv[1] + m12 * dv[4]
    PL.qfrc[PL.idx[I_V2]] = m12 * dv[1] + m22 * dv[4]
    call_void_pp(PL.fn_step, PL.mp, PL.dp)
    d1_start = dv[0]
    d2_start = dv[3]
    PL.xp[0] = PL.qpos[PL.idx[I_Q1]] + dt * d1_start
    PL.xp[1] = PL.qvel[PL.idx[I_V1]]
    PL.xp[2] = PL.aux[0]
    PL.xp[3] = PL.qpos[PL.idx[I_Q2]] + dt * d2_start
    PL.xp[4] = PL.qvel[PL.idx[I_V2]]
    PL.xp[5] = PL.aux[1]
    dist(t + dt, PL.xp, PL.dp2, EX.cd, RS)
    PL.qpos[PL.idx[I_Q1]] = PL.qpos[PL.idx[I_Q1]] + 0.5 * dt * (d1_start + PL.dp2[0])
    PL.qpos[PL.idx[I_Q2]] = PL.qpos[PL.idx[I_Q2]] + 0.5 * dt * (d2_start + PL.dp2[3])
    call_void_pp(PL.fn_kin, PL.mp, PL.dp)


@template("plant_extras")
def mujoco_two_link_extras(PL, out, j, col, t, x, v, dv):
    """Motors (terminal voltage V + L d, current, joint torque N k_t i, for each), pose (elbow
    and payload centre [m]) and MuJoCo's world quaternions (w first) of link1 and link2
    (``fadi_mj.domains.two_link.model.TWO_LINK_EXTRA_LABELS``)."""
    c = PL.c
    for m in range(2):
        out[j, col + 3 * m] = v[m] + c[C_L] * dv[3 * m + 2]
        out[j, col + 3 * m + 1] = PL.aux[m]
        out[j, col + 3 * m + 2] = c[C_K1 + m] * PL.aux[m]
    eb = PL.idx[I_LINK2]
    pb = PL.idx[I_PAYLOAD]
    for q in range(3):
        out[j, col + 6 + q] = PL.xpos[eb, q]
        out[j, col + 9 + q] = PL.xpos[pb, q]
    l1 = PL.idx[I_LINK1]
    for q in range(4):
        out[j, col + 12 + q] = PL.xquat[l1, q]
        out[j, col + 16 + q] = PL.xquat[eb, q]
    return 0
