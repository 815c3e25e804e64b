"""A two-link arm in a vertical plane driven by two geared brush DC motors (issue 14).

Mechanics: the two-link planar elbow manipulator of Spong, Hutchinson & Vidyasagar, *Robot
Modeling and Control* (Wiley 2006), section 7.4, with both joints about one horizontal axis,
angles measured from the downward vertical (q = 0 hangs straight down, as the one-link arm), a
payload sphere at the tip of link 2 and the rotors' inertias reflected through the gears as
joint armatures (the standard geared-arm approximation: the rotor's own gyroscopic coupling
terms, of order J_m N against J_m N^2, are left out, by this model and by MuJoCo alike).

Motors: two maxon RE 25 (diameter 25 mm, graphite brushes, 20 W, 24 V winding, order number
118752) behind planetary gearheads; the supply limits the terminal voltage to M = 12 V.

State, chain-major: x = (q1, w1, i1, q2, w2, i2) [rad, rad/s, A, rad, rad/s, A]; chains
(0, 1, 2) and (3, 4, 5); inputs (V1, V2) [V], the applied (saturated) terminal voltages.
The model (Lagrange's equations of the arm, Kirchhoff's of the two armatures)::

    M(q) dw/dt + C(q, w) w + g(q) + B w = K i,     K = diag(N_1 k_t, N_2 k_t)
    L di_j/dt + R i_j + N_j k_b w_j = V_j,          j = 1, 2

with, for a1, a2, a3 of :meth:`TwoLinkParameters.inertia_constants` and G1, G2 of
:meth:`TwoLinkParameters.gravity_constants`::

    M(q) = [[a1 + a2 + 2 a3 cos q2 + J_m1 N_1^2,  a2 + a3 cos q2],
            [a2 + a3 cos q2,                      a2 + J_m2 N_2^2]]
    C(q, w) w = (-h (2 w1 w2 + w2^2), h w1^2),   h = a3 sin q2
    g(q) = (G1 sin q1 + G2 sin(q1 + q2), G2 sin(q1 + q2))
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...core.jit import kernel, template
from ...core.system import PureFeedbackSystem, SystemKernel, kernel_channel_function
from ..params import constant

STATE_LABELS = ("q1", "w1", "i1", "q2", "w2", "i2")
STATE_UNITS = ("rad", "rad/s", "A", "rad", "rad/s", "A")
#: The chains of the layout: (start, length) of each.
CHAINS = ((0, 3), (3, 3))
INPUT_LABELS = ("V1", "V2")
#: Columns of the two-link arm's extra streams, produced by both plants.
TWO_LINK_EXTRA_LABELS: dict[str, tuple[str, ...]] = {
    "motor": ("V1 [V]", "i1 [A]", "tau1 [N m]", "V2 [V]", "i2 [A]", "tau2 [N m]"),
    "pose": ("elbow_x [m]", "elbow_y [m]", "elbow_z [m]",
             "payload_x [m]", "payload_y [m]", "payload_z [m]"),
    # world orientations, MuJoCo's convention (w first)
    "orientation": ("link1_qw", "link1_qx", "link1_qy", "link1_qz",
                    "link2_qw", "link2_qx", "link2_qy", "link2_qz"),
}

#: Indices into the packed constants ``p`` (:func:`two_link_params`).
(P_A1, P_A2, P_A3, P_JA1, P_JA2, P_B1, P_B2, P_G1, P_G2, P_K1, P_K2, P_E1, P_E2, P_R,
 P_L) = range(15)
N_PARAMS = 15


@dataclass(frozen=True)
class TwoLinkParameters:
    """Physical parameters of the two-link arm and its two motors.

    Mechanics (uniform rod links, the payload a solid sphere centred at the tip of link 2):
    a small tabletop arm of 25 cm and 20 cm aluminium-bar links, chosen to fit the motor
    (not the data of a published arm). Motors: maxon RE 25, 24 V winding, graphite brushes,
    order number 118752 (maxon motor catalogue; the values as transcribed in APBTeam's
    public motor models, motor_model_defs: speed constant 407 rpm/V, torque constant
    23.4 mNm/A, terminal resistance 2.32 Ohm, terminal inductance 0.24 mH, rotor inertia
    10.3 g cm^2), each behind a maxon GP 32 C planetary gearhead of nominal reduction 111:1
    (joint 1) and 51:1 (joint 2), taken as ideal (the gearhead's efficiency and inertia are
    left out). The electrical time constant L/R = 0.10 ms is about the step 1e-4 s: the
    MuJoCo plant integrates the current exactly over a step.

    Every joint torque is N k_t i; the back-EMF at the motor's terminals is k_b N w.
    """

    l1: float = constant(0.25, "m", "length of link 1 (shoulder to elbow) l_1")
    l2: float = constant(0.20, "m", "length of link 2 (elbow to payload centre) l_2")
    lc1: float = constant(0.125, "m", "centre of mass of link 1 from the shoulder l_c1")
    lc2: float = constant(0.10, "m", "centre of mass of link 2 from the elbow l_c2")
    m1: float = constant(0.5, "kg", "mass of link 1 m_1")
    m2: float = constant(0.3, "kg", "mass of link 2 m_2")
    I1: float = constant(0.5 * 0.25**2 / 12.0, "kg m^2",
                         "link 1 about its centre, m_1 l_1^2/12, I_1")
    I2: float = constant(0.3 * 0.20**2 / 12.0, "kg m^2",
                         "link 2 about its centre, m_2 l_2^2/12, I_2")
    mp: float = constant(0.1, "kg", "payload mass m_p")
    rp: float = constant(0.02, "m", "payload sphere radius r_p (inertia 2 m_p r_p^2 / 5)")
    B1: float = constant(0.01, "N m s/rad",
                         "viscous damping of joint 1 B_1 (assumed, gear and bearings)")
    B2: float = constant(0.01, "N m s/rad",
                         "viscous damping of joint 2 B_2 (assumed, gear and bearings)")
    N1: float = constant(111.0, "-", "gear ratio of joint 1 N_1 (maxon GP 32 C, 111:1)")
    N2: float = constant(51.0, "-", "gear ratio of joint 2 N_2 (maxon GP 32 C, 51:1)")
    Jm1: float = constant(10.3e-7, "kg m^2", "rotor inertia of motor 1 J_m1 (10.3 g cm^2)")
    Jm2: float = constant(10.3e-7, "kg m^2", "rotor inertia of motor 2 J_m2 (10.3 g cm^2)")
    k_t: float = constant(23.4e-3, "N m/A", "torque constant k_t (at the motor shaft)")
    k_b: float = constant(60.0 / (2.0 * math.pi * 407.0), "V s/rad",
                          "back-EMF constant 1/k_n, k_b")
    R_a: float = constant(2.32, "Ohm", "armature (terminal) resistance R")
    L_a: float = constant(0.24e-3, "H", "armature (terminal) inductance L")
    M: float = constant(12.0, "V",
                        "terminal voltage limit M (the supply; eq. 2's saturation level)")
    G: float = constant(9.81, "m/s^2", "gravitational acceleration g")

    # ------------------------------------------------------------- lumped constants
    def payload_inertia(self) -> float:
        """Inertia of the payload sphere about its centre, 2 m_p r_p^2 / 5 [kg m^2]."""
        return 0.4 * self.mp * self.rp**2

    def armatures(self) -> tuple[float, float]:
        """Reflected rotor inertias J_mj N_j^2 [kg m^2] (MuJoCo's joint ``armature``)."""
        return self.Jm1 * self.N1**2, self.Jm2 * self.N2**2

    def torque_gains(self) -> tuple[float, float]:
        """Joint torque per ampere, N_j k_t [N m/A] (MuJoCo's actuator ``gear``)."""
        return self.N1 * self.k_t, self.N2 * self.k_t

    def emf_gains(self) -> tuple[float, float]:
        """Back-EMF per joint rate, N_j k_b [V s/rad]."""
        return self.N1 * self.k_b, self.N2 * self.k_b

    def inertia_constants(self) -> tuple[float, float, float]:
        """(a1, a2, a3) [kg m^2] of M(q) (link 2 and payload lumped)::

            a1 = I_1 + m_1 l_c1^2 + (m_2 + m_p) l_1^2
            a2 = I_2 + m_2 l_c2^2 + I_p + m_p l_2^2
            a3 = l_1 (m_2 l_c2 + m_p l_2)
        """
        a1 = self.I1 + self.m1 * self.lc1**2 + (self.m2 + self.mp) * self.l1**2
        a2 = self.I2 + self.m2 * self.lc2**2 + self.payload_inertia() + self.mp * self.l2**2
        a3 = self.l1 * (self.m2 * self.lc2 + self.mp * self.l2)
        return a1, a2, a3

    def gravity_constants(self) -> tuple[float, float]:
        """(G1, G2) [N m] of g(q): g (m_1 l_c1 + (m_2 + m_p) l_1) and g (m_2 l_c2 + m_p l_2)."""
        return (self.G * (self.m1 * self.lc1 + (self.m2 + self.mp) * self.l1),
                self.G * (self.m2 * self.lc2 + self.mp * self.l2))

    # ------------------------------------------------------------- the model's terms
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) [kg m^2], armatures included::

            M11 = a1 + a2 + 2 a3 cos q2 + J_m1 N_1^2
            M12 = M21 = a2 + a3 cos q2
            M22 = a2 + J_m2 N_2^2
        """
        a1, a2, a3 = self.inertia_constants()
        ja1, ja2 = self.armatures()
        c2 = math.cos(float(q[1]))
        m12 = a2 + a3 * c2
        return np.array([[a1 + a2 + 2.0 * a3 * c2 + ja1, m12], [m12, a2 + ja2]])

    def coriolis(self, q: np.ndarray, w: np.ndarray) -> np.ndarray:
        """C(q, w) w [N m]: (-h (2 w1 w2 + w2^2), h w1^2) with h = a3 sin q2."""
        h = self.inertia_constants()[2] * math.sin(float(q[1]))
        w1, w2 = float(w[0]), float(w[1])
        return np.array([-h * (2.0 * w1 * w2 + w2 * w2), h * w1 * w1])

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """g(q) [N m]: (G1 sin q1 + G2 sin(q1 + q2), G2 sin(q1 + q2))."""
        g1, g2 = self.gravity_constants()
        s12 = math.sin(float(q[0]) + float(q[1]))
        return np.array([g1 * math.sin(float(q[0])) + g2 * s12, g2 * s12])

    def damping(self, w: np.ndarray) -> np.ndarray:
        """Viscous joint torques B w [N m] (opposing the motion)."""
        return np.array([self.B1 * float(w[0]), self.B2 * float(w[1])])

    def bias(self, q: np.ndarray, w: np.ndarray) -> np.ndarray:
        """C(q, w) w + g(q) [N m] (MuJoCo's ``qfrc_bias``)."""
        return self.coriolis(q, w) + self.gravity(q)

    def decoupled_inertias(self) -> tuple[float, float]:
        """The decentralized model's joint inertias [kg m^2]: M11 and M22 at q2 = 0."""
        a1, a2, a3 = self.inertia_constants()
        ja1, ja2 = self.armatures()
        return a1 + a2 + 2.0 * a3 + ja1, a2 + ja2


def two_link_params(p: TwoLinkParameters) -> tuple[float, ...]:
    """The constants ``p`` of the kernels, in the order of the ``P_*`` indices::

        (a1, a2, a3, J_m1 N_1^2, J_m2 N_2^2, B1, B2, G1, G2, N_1 k_t, N_2 k_t,
         N_1 k_b, N_2 k_b, R, L)
    """
    a1, a2, a3 = p.inertia_constants()
    ja1, ja2 = p.armatures()
    g1, g2 = p.gravity_constants()
    k1, k2 = p.torque_gains()
    e1, e2 = p.emf_gains()
    return (a1, a2, a3, ja1, ja2, p.B1, p.B2, g1, g2, k1, k2, e1, e2, p.R_a, p.L_a)


@kernel
def two_link_accel(j, x, i1, i2, p):
    """Joint acceleration dw_j/dt (``j`` = 0 or 1) of the coupled arm at state ``x`` with the
    motor currents ``i1``, ``i2``::

        dw/dt = M(q)^-1 (K i - C(q, w) w - g(q) - B w),   K = diag(N_1 k_t, N_2 k_t)
    """
    q1 = x[0]
    w1 = x[1]
    q2 = x[3]
    w2 = x[4]
    c2 = math.cos(q2)
    m11 = p[P_A1] + p[P_A2] + 2.0 * p[P_A3] * c2 + p[P_JA1]
    m12 = p[P_A2] + p[P_A3] * c2
    m22 = p[P_A2] + p[P_JA2]
    det = m11 * m22 - m12 * m12
    h = p[P_A3] * math.sin(q2)
    g12 = p[P_G2] * math.sin(q1 + q2)
    r1 = p[P_K1] * i1 + h * (2.0 * w1 * w2 + w2 * w2) - p[P_G1] * math.sin(q1) - g12 \
        - p[P_B1] * w1
    r2 = p[P_K2] * i2 - h * w1 * w1 - g12 - p[P_B2] * w2
    if j == 0:
        return (m22 * r1 - m12 * r2) / det
    return (m11 * r2 - m12 * r1) / det


@kernel
def two_link_minv(a, b, x, p):
    """Entry (a, b) of M(q)^-1 at the state ``x`` [1/(kg m^2)]."""
    c2 = math.cos(x[3])
    m11 = p[P_A1] + p[P_A2] + 2.0 * p[P_A3] * c2 + p[P_JA1]
    m12 = p[P_A2] + p[P_A3] * c2
    m22 = p[P_A2] + p[P_JA2]
    det = m11 * m22 - m12 * m12
    if a == 0 and b == 0:
        return m22 / det
    if a == 1 and b == 1:
        return m11 / det
    return -m12 / det


@kernel
def two_link_f(k, x, s, p):
    """f_k of the coupled arm (0-based ``k``, chain-major layout) with the slot values ``s``::

        f_0 = s_0                                     dq1/dt = w1
        f_1 = [M^-1 (K (s_1, s_4) - C w - g - B w)]_0  dw1/dt, both currents from the slots
        f_2 = (s_2 - R i1 - N_1 k_b w1) / L            di1/dt, s_2 = V1
        f_3 = s_3                                     dq2/dt = w2
        f_4 = [M^-1 (K (s_1, s_4) - C w - g - B w)]_1  dw2/dt
        f_5 = (s_5 - R i2 - N_2 k_b w2) / L            di2/dt, s_5 = V2

    q, w and the currents outside the slots are read from ``x``.
    """
    if k == 0 or k == 3:
        return s[k]
    if k == 1:
        return two_link_accel(0, x, s[1], s[4], p)
    if k == 4:
        return two_link_accel(1, x, s[1], s[4], p)
    if k == 2:
        return (s[2] - p[P_R] * x[2] - p[P_E1] * x[1]) / p[P_L]
    return (s[5] - p[P_R] * x[5] - p[P_E2] * x[4]) / p[P_L]


@kernel
def two_link_dfds(k, x, s, p):
    """df_k/ds_k of :func:`two_link_f`: 1, [M^-1]_11 N_1 k_t, 1/L, 1, [M^-1]_22 N_2 k_t, 1/L
    (all positive: M^-1 is positive definite)."""
    if k == 0 or k == 3:
        return 1.0
    if k == 1:
        return two_link_minv(0, 0, x, p) * p[P_K1]
    if k == 4:
        return two_link_minv(1, 1, x, p) * p[P_K2]
    return 1.0 / p[P_L]


@kernel
def two_link_dfdsj(k, j, x, s, p):
    """df_k/ds_j of :func:`two_link_f`: the diagonal is :func:`two_link_dfds`; the only cross
    terms are the rate channels' dependence on the other motor's current through M^-1::

        df_1/ds_4 = [M^-1]_12 N_2 k_t,   df_4/ds_1 = [M^-1]_21 N_1 k_t   (negative: M12 > 0)
    """
    if k == j:
        return two_link_dfds(k, x, s, p)
    if k == 1 and j == 4:
        return two_link_minv(0, 1, x, p) * p[P_K2]
    if k == 4 and j == 1:
        return two_link_minv(1, 0, x, p) * p[P_K1]
    return 0.0


@kernel
def two_link_decoupled_f(k, x, s, p):
    """f_k of the decentralized nominal model: each joint a one-link arm on its own chain::

        f_1 = (N_1 k_t s_1 - B_1 w1 - (G1 + G2) sin q1) / D_1,  D_1 = M11(q2 = 0)
        f_4 = (N_2 k_t s_4 - B_2 w2 - G2 sin q2) / D_2,          D_2 = M22

    (joint 1's gravity with q2 = 0, joint 2's with q1 = 0; no Coriolis, no cross terms);
    the kinematic and electrical channels are those of :func:`two_link_f`. A decentralized
    controller assumes this model and leaves the coupling to the observers.
    """
    if k == 1:
        d1 = p[P_A1] + p[P_A2] + 2.0 * p[P_A3] + p[P_JA1]
        return (p[P_K1] * s[1] - p[P_B1] * x[1] - (p[P_G1] + p[P_G2]) * math.sin(x[0])) / d1
    if k == 4:
        d2 = p[P_A2] + p[P_JA2]
        return (p[P_K2] * s[4] - p[P_B2] * x[4] - p[P_G2] * math.sin(x[3])) / d2
    return two_link_f(k, x, s, p)


@kernel
def two_link_decoupled_dfds(k, x, s, p):
    """df_k/ds_k of :func:`two_link_decoupled_f`: 1, N_1 k_t / D_1, 1/L, 1, N_2 k_t / D_2,
    1/L (constant)."""
    if k == 1:
        return p[P_K1] / (p[P_A1] + p[P_A2] + 2.0 * p[P_A3] + p[P_JA1])
    if k == 4:
        return p[P_K2] / (p[P_A2] + p[P_JA2])
    if k == 0 or k == 3:
        return 1.0
    return 1.0 / p[P_L]


@kernel
def two_link_split_step(x, v1, v2, dt, p, xs, kk):
    """One step of the analytic twin of the MuJoCo plant, in place on ``x`` (six states).

    It integrates what :func:`fadi_mj.domains.two_link.mujoco_loop.mujoco_two_link_step`
    integrates: each current exactly for its joint rate held at the step's start,
    ``i(dt) = i_inf + (i - i_inf) exp(-R dt / L)``, ``i_inf = (V - N k_b w) / R``, and the
    mechanics (q1, w1, q2, w2) by classical RK4 with the joint torques N k_t i_mean held,
    i_mean the current's mean over the step (MuJoCo's RK4 with ``ctrl`` held). ``xs`` (6) and
    ``kk`` (4 x 4) are scratch.
    """
    r = p[P_R] * dt / p[P_L]
    decay = math.exp(-r)
    mean = (1.0 - decay) / r
    i_inf1 = (v1 - p[P_E1] * x[1]) / p[P_R]
    i_inf2 = (v2 - p[P_E2] * x[4]) / p[P_R]
    im1 = i_inf1 + (x[2] - i_inf1) * mean
    im2 = i_inf2 + (x[5] - i_inf2) * mean
    for n in range(6):
        xs[n] = x[n]
    for stage in range(4):
        kk[stage, 0] = xs[1]
        kk[stage, 1] = two_link_accel(0, xs, im1, im2, p)
        kk[stage, 2] = xs[4]
        kk[stage, 3] = two_link_accel(1, xs, im1, im2, p)
        if stage < 3:
            h = 0.5 * dt if stage < 2 else dt
            xs[0] = x[0] + h * kk[stage, 0]
            xs[1] = x[1] + h * kk[stage, 1]
            xs[3] = x[3] + h * kk[stage, 2]
            xs[4] = x[4] + h * kk[stage, 3]
    h6 = dt / 6.0
    for n, m in ((0, 0), (1, 1), (3, 2), (4, 3)):
        x[n] = x[n] + h6 * (kk[0, m] + 2.0 * kk[1, m] + 2.0 * kk[2, m] + kk[3, m])
    x[2] = i_inf1 + (x[2] - i_inf1) * decay
    x[5] = i_inf2 + (x[5] - i_inf2) * decay


def two_link_extras_constants(p: TwoLinkParameters) -> tuple[float, ...]:
    """``PL.ec`` of :func:`two_link_analytic_extras`: (L, N_1 k_t, N_2 k_t, l_1, l_2)."""
    k1, k2 = p.torque_gains()
    return (p.L_a, k1, k2, p.l1, p.l2)


@template("plant_extras")
def two_link_analytic_extras(PL, out, j, col, t, x, v, dv):
    """The two-link arm's extra streams on the analytic plant (``TWO_LINK_EXTRA_LABELS``):
    motors (V + L d, current, torque N k_t i), pose (elbow at l1 from the shoulder, payload
    centre at l2 from the elbow; shoulder at the origin, q = 0 hanging along -z) and the links'
    orientations about the hinge axis -y. ``PL.ec`` = :func:`two_link_extras_constants`."""
    for m in range(2):
        out[j, col + 3 * m] = v[m] + PL.ec[0] * dv[3 * m + 2]
        out[j, col + 3 * m + 1] = x[3 * m + 2]
        out[j, col + 3 * m + 2] = PL.ec[1 + m] * x[3 * m + 2]
    q12 = x[0] + x[3]
    ex = PL.ec[3] * math.sin(x[0])
    ez = -PL.ec[3] * math.cos(x[0])
    out[j, col + 6] = ex
    out[j, col + 7] = 0.0
    out[j, col + 8] = ez
    out[j, col + 9] = ex + PL.ec[4] * math.sin(q12)
    out[j, col + 10] = 0.0
    out[j, col + 11] = ez - PL.ec[4] * math.cos(q12)
    out[j, col + 12] = math.cos(0.5 * x[0])
    out[j, col + 13] = 0.0
    out[j, col + 14] = -math.sin(0.5 * x[0])
    out[j, col + 15] = 0.0
    out[j, col + 16] = math.cos(0.5 * q12)
    out[j, col + 17] = 0.0
    out[j, col + 18] = -math.sin(0.5 * q12)
    out[j, col + 19] = 0.0
    return 0


# ------------------------------------------------------------------ references and voltage
#: The references proposed for the scenarios: per joint (offset [rad], amplitude [rad],
#: angular frequency [rad/s]) of q_j,ref = offset + amplitude sin(omega t).
#: ``two_link_track`` needs at most 70 % of M at every instant (peaks 3.1 V and 1.7 V of
#: M = 12 V), ``two_link_saturating`` more than M on both joints (peaks 15.8 V and 14.4 V,
#: above M 24 % and 34 % of the time) (see :func:`required_voltage`)::
#:
#:     two_link_track:       q1 = 0.5 + 0.5 sin(pi t / 2),  q2 = 0.3 sin(pi t)
#:     two_link_saturating:  q1 = 0.5 + 0.8 sin(2 pi t),    q2 = 0.9 sin(4 pi t)
REFERENCES: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "two_link_track": ((0.5, 0.5, 0.5 * math.pi), (0.0, 0.3, math.pi)),
    "two_link_saturating": ((0.5, 0.8, 2.0 * math.pi), (0.0, 0.9, 4.0 * math.pi)),
}


def reference_expressions(name: str) -> tuple[str, str]:
    """The reference ``name`` as two expressions of t (the scenario's syntax)."""
    return tuple(f"{c!r} + {a!r}*sin({w!r}*t)" for c, a, w in REFERENCES[name])  # type: ignore


def reference(name: str, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, dq/dt, d^2q/dt^2) of the reference ``name`` at the times ``t`` [s], each (n, 2)."""
    t = np.asarray(t, dtype=float)
    cols = [(c + a * np.sin(w * t), a * w * np.cos(w * t), -a * w * w * np.sin(w * t))
            for c, a, w in REFERENCES[name]]
    return tuple(np.stack([cols[0][d], cols[1][d]], axis=-1) for d in range(3))  # type: ignore


def required_voltage(t: np.ndarray, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray,
                     params: TwoLinkParameters) -> np.ndarray:
    """Terminal voltages [V] a perfect tracker of q(t) needs (inverse dynamics), (n, 2).

    Parameters
    ----------
    t : array (n,)
        Increasing sample times [s] (n >= 3).
    q, dq, ddq : arrays (n, 2)
        Joint angles [rad], rates [rad/s] and accelerations [rad/s^2] at ``t``.
    params : TwoLinkParameters

    Notes
    -----
    The torques and currents follow from the mechanics, the voltages from the motors::

        tau = M(q) ddq + C(q, dq) dq + g(q) + B dq,   i_j = tau_j / (N_j k_t)
        V_j = R i_j + L di_j/dt + N_j k_b dq_j

    di/dt is a second-order difference of i over ``t`` (np.gradient); with L/R = 0.1 ms the
    term is a small share of V.
    """
    t = np.asarray(t, dtype=float)
    q, dq, ddq = (np.asarray(a, dtype=float).reshape(-1, 2) for a in (q, dq, ddq))
    tau = np.empty_like(q)
    for n in range(q.shape[0]):
        tau[n] = (params.mass_matrix(q[n]) @ ddq[n] + params.bias(q[n], dq[n])
                  + params.damping(dq[n]))
    k = np.array(params.torque_gains())
    e = np.array(params.emf_gains())
    i = tau / k
    di = np.gradient(i, t, axis=0, edge_order=2)
    return params.R_a * i + params.L_a * di + e * dq


# ------------------------------------------------------------------ the system of the loop
#: The nominal models a controller may assume (``system.nominal``): the full coupled arm, or
#: each joint a one-link arm of its own (:func:`two_link_decoupled_f`).
NOMINALS = ("coupled", "decentralized")


def two_link_system(p: TwoLinkParameters, nominal: str = "coupled") -> PureFeedbackSystem:
    """The two-link arm as a two-chain pure-feedback system (docs/MIMO.md)::

        chain 1: dq1/dt = w1,  dw1/dt = f_w1(q, w, i1, i2),  di1/dt = (V1 - R i1 - N1 k_b w1)/L
        chain 2: dq2/dt = w2,  dw2/dt = f_w2(q, w, i1, i2),  di2/dt = (V2 - R i2 - N2 k_b w2)/L

    with ``nominal = "coupled"`` the rates of :func:`two_link_f` (M(q)^-1 of both currents)
    and with ``"decentralized"`` those of :func:`two_link_decoupled_f`. Every control
    direction is positive (1, [M^-1]_jj N_j k_t, 1/L > 0: M^-1 is positive definite).
    """
    if nominal not in NOMINALS:
        raise ValueError(f"nominal: must be one of {', '.join(NOMINALS)}, got {nominal!r}")
    if not p.L_a > 0 or not p.R_a > 0:
        raise ValueError(f"L_a: the motors need L_a > 0 and R_a > 0, got {p.L_a}, {p.R_a}")
    params = two_link_params(p)
    if nominal == "coupled":
        kern = SystemKernel(two_link_f, params, dfds=two_link_dfds, dfdsj=two_link_dfdsj)
    else:
        kern = SystemKernel(two_link_decoupled_f, params, dfds=two_link_decoupled_dfds)
    fk = kern.f
    return PureFeedbackSystem(
        n=6,
        f=kernel_channel_function(fk, params, 6),
        sigma=(1, 1, 1, 1, 1, 1),
        M=(p.M, p.M),
        state_labels=STATE_LABELS,
        state_units=STATE_UNITS,
        input_label=INPUT_LABELS,
        input_unit=("V", "V"),
        name=f"two_link ({nominal})",
        kernel=kern,
        chains=(3, 3),
    )
