"""Example 2 of the paper: a one-link arm driven by a brush DC motor, eqs. (50)-(51)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from ...core.jit import kernel, template
from ...core.system import PureFeedbackSystem, SystemKernel, kernel_channel_function
from ..params import constant

#: Names of the constant sets: the physically consistent one and the paper's printed D, N.
ARM_CONSTANT_SETS = ("dawson1994", "as_printed")

#: x2 is the joint rate dtheta/dt (the paper's x2); "omega" is the compensator's name alone.
STATE_LABELS = ("theta", "theta_dot", "current")
STATE_UNITS = ("rad", "rad/s", "A")
#: Columns of the arm's extra streams, produced by both plants.
ARM_EXTRA_LABELS: dict[str, tuple[str, ...]] = {
    "motor": ("voltage [V]", "current [A]", "torque [N m]"),
    "pose": ("mount_angle [rad]", "payload_x [m]", "payload_y [m]", "payload_z [m]"),
    # world orientations, MuJoCo's convention (w first)
    "orientation": ("mount_qw", "mount_qx", "mount_qy", "mount_qz",
                    "link_qw", "link_qx", "link_qy", "link_qz"),
}


def hinge_quat_wxyz(angle: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) quaternion of a rotation by ``angle`` [rad] about the hinge axis -y."""
    return (math.cos(0.5 * angle), 0.0, -math.sin(0.5 * angle), 0.0)


@dataclass(frozen=True)
class ArmParameters:
    """Physical parameters of the arm and its motor (Section V.B; Dawson et al. 1994, ref. [37]).

    The defaults are the paper's values. The coefficients D, N, B of eq. (50) follow from them
    by :meth:`coefficients`.
    """

    J: float = constant(1.625e-3, "kg m^2", "rotor inertia J")
    m: float = constant(1.0, "kg", "link mass m")
    L0: float = constant(0.305, "m", "link length L_0")
    M0: float = constant(0.434, "kg", "payload mass M_0")
    R0: float = constant(0.023, "m", "payload sphere radius R_0")
    B0: float = constant(16.25e-3, "N m s/rad", "viscous joint friction B_0")
    L_a: float = constant(25.0e-3, "H", "armature inductance L")
    H: float = constant(5.0, "Ohm", "armature resistance H")
    K_tau: float = constant(0.9, "N m/A", "torque constant K_tau")
    K_m: float = constant(0.9, "V s/rad", "back-EMF constant K_m")
    G: float = constant(9.8, "m/s^2", "gravitational acceleration G")
    M: float = constant(10.0, "V", "terminal voltage limit M (saturation level, eq. 2)")

    def joint_inertia(self) -> float:
        """Inertia about the pivot, J + m L0^2/3 + M0 L0^2 + 2 M0 R0^2/5 [kg m^2]."""
        return (self.J + self.m * self.L0**2 / 3.0 + self.M0 * self.L0**2
                + 0.4 * self.M0 * self.R0**2)

    def gravity_moment(self) -> float:
        """Peak gravity moment, (m L0 / 2 + M0 L0) G [N m] (times sin theta)."""
        return (0.5 * self.m * self.L0 + self.M0 * self.L0) * self.G

    def coefficients(self) -> tuple[float, float, float]:
        """(D [kg m^2 / (N m/A) = A s^2], N [A], B [A s]) of eq. (50), Dawson's formulas."""
        return (self.joint_inertia() / self.K_tau, self.gravity_moment() / self.K_tau,
                self.B0 / self.K_tau)

    def printed_equivalent(self) -> ArmParameters:
        """Physical parameters whose *consistent* D and N equal the paper's printed ones.

        The paper prints D = (J + m L0^2/3 + M0^2 + 2 M0 R0^2/5)/K_tau and
        N = (m L0^2 G/2 + M0 L0 G)/K_tau (dimensionally inconsistent: M0^2, m L0^2). To build a
        real mechanism with those numbers two quantities change:

        - link mass m -> m * L0 (numerically, 0.305 kg): then m' L0 G/2 equals the printed
          m L0^2 G/2, and the link's own inertia becomes m' L0^2/3;
        - rotor inertia J -> J' = J + (m - m') L0^2/3 + M0^2 - M0 L0^2 (0.171 kg m^2) absorbs
          the rest of the printed D.
        """
        m_eq = self.m * self.L0
        J_eq = (self.J + (self.m - m_eq) * self.L0**2 / 3.0 + self.M0**2
                - self.M0 * self.L0**2)
        return dataclasses.replace(self, m=m_eq, J=J_eq)

    def printed_coefficients(self) -> tuple[float, float, float]:
        """(D, N, B) exactly as the paper prints them (below eq. 50)."""
        K = self.K_tau
        D = (self.J + self.m * self.L0**2 / 3.0 + self.M0**2 + 0.4 * self.M0 * self.R0**2) / K
        N = (self.m * self.L0**2 * self.G / 2.0 + self.M0 * self.L0 * self.G) / K
        return D, N, self.B0 / K


def arm_constants(name: str, base: ArmParameters | None = None) -> ArmParameters:
    """Physical parameters of a named constant set (``dawson1994`` or ``as_printed``)."""
    base = ArmParameters() if base is None else base
    if name == "dawson1994":
        return base
    if name == "as_printed":
        return base.printed_equivalent()
    raise ValueError(f"set: unknown arm constant set {name!r} (choose "
                     f"{' or '.join(ARM_CONSTANT_SETS)})")


@kernel
def arm_f(k, x, s, p):
    """f_k of eq. (51) (0-based ``k``) with the slot values ``s`` and ``p`` =
    (D, N, B, K_m, H, L_a)."""
    if k == 0:
        return s[0]
    if k == 1:
        return (-p[2] * x[1] - p[1] * math.sin(x[0]) + s[1]) / p[0]
    return (-p[3] * x[1] - p[4] * x[2] + s[2]) / p[5]


@kernel
def arm_dfds(k, x, s, p):
    """df_k/ds of eq. (51): 1, 1/D, 1/L_a."""
    if k == 0:
        return 1.0
    if k == 1:
        return 1.0 / p[0]
    return 1.0 / p[5]


def arm_system(p: ArmParameters, coefficients: tuple[float, float, float] | None = None
               ) -> PureFeedbackSystem:
    """The arm of eq. (51), x = (theta, dtheta/dt, I), u = V::

        f_1 = x_2
        f_2 = (-B x_2 - N sin x_1 + x_3) / D
        f_3 = (-K_m x_2 - H x_3 + u) / L_a

    All three control directions are positive (1, 1/D, 1/L_a > 0). ``coefficients`` gives
    (D, N, B) directly (a model read from an MJCF file); by default they follow from ``p``
    (:meth:`ArmParameters.coefficients`).
    """
    D, N, B = coefficients if coefficients is not None else p.coefficients()
    params = (D, N, B, p.K_m, p.H, p.L_a)
    return PureFeedbackSystem(
        n=3,
        f=kernel_channel_function(arm_f, params, 3),
        sigma=(1, 1, 1),
        M=p.M,
        state_labels=STATE_LABELS,
        state_units=STATE_UNITS,
        input_label="V",
        input_unit="V",
        name="arm",
        kernel=SystemKernel(arm_f, params, dfds=arm_dfds),
    )


@template("plant_extras")
def arm_analytic_extras(PL, out, j, col, t, x, v, dv):
    """The arm's extra streams on the analytic plant (``ARM_EXTRA_LABELS``): motor (terminal
    voltage V + L_a d_3, current, torque K_tau I), pose (no mount: NaN; the payload centre at
    L0 from the pivot) and orientations (mount: identity; link: about the hinge axis -y).
    ``PL.ec`` = (L_a, K_tau, L0)."""
    out[j, col] = v[0] + PL.ec[0] * dv[2]
    out[j, col + 1] = x[2]
    out[j, col + 2] = PL.ec[1] * x[2]
    out[j, col + 3] = math.nan
    out[j, col + 4] = PL.ec[2] * math.sin(x[0])
    out[j, col + 5] = 0.0
    out[j, col + 6] = -PL.ec[2] * math.cos(x[0])
    out[j, col + 7] = 1.0
    out[j, col + 8] = 0.0
    out[j, col + 9] = 0.0
    out[j, col + 10] = 0.0
    out[j, col + 11] = math.cos(0.5 * x[0])
    out[j, col + 12] = 0.0
    out[j, col + 13] = -math.sin(0.5 * x[0])
    out[j, col + 14] = 0.0
    return 0
