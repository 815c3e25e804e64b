"""Example 1 of the paper: the second-order numerical system of eqs. (46)-(47)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ...core.jit import kernel
from ...core.system import PureFeedbackSystem, SystemKernel, kernel_channel_function
from ..params import constant


@dataclass(frozen=True)
class NumericalParameters:
    """Constants of eq. (46) (the system is dimensionless)."""

    gamma1: float = constant(2.5, "-", "gamma_1")
    gamma2: float = constant(1.6, "-", "gamma_2")
    M: float = constant(10.0, "-", "input saturation level M (eq. 2)")


@kernel
def numerical_f(k, x, s, p):
    """f_k of eq. (46) (0-based ``k``) with the slot values ``s`` and ``p`` = (gamma1, gamma2)."""
    if k == 0:
        v = s[0]
        gx = p[0] * x[0]
        return 0.4 * v + 0.5 * v * v * v + math.log1p(gx * gx)
    x1 = x[0]
    x2 = x[1]
    v = s[1]
    a = 1.0 + p[0] * x2
    return x2 * x2 * v + math.tanh(v) + p[1] * x1 * x1 / (a * a + x2 * x2)


@kernel
def numerical_dfds(k, x, s, p):
    """df_k/ds of eq. (46): 0.4 + 1.5 x_2^2 (k = 0, s = x_2) and x_2^2 + sech^2(v) (k = 1)."""
    if k == 0:
        v = s[0]
        return 0.4 + 1.5 * v * v
    x2 = x[1]
    th = math.tanh(s[1])
    return x2 * x2 + 1.0 - th * th


def numerical_system(p: NumericalParameters = NumericalParameters()) -> PureFeedbackSystem:
    """The system of eq. (46)::

        f_1 = 0.4 x_2 + x_2^3 / 2 + ln(1 + (g1 x_1)^2)
        f_2 = x_2^2 v + tanh(v) + g2 x_1^2 / ((1 + g1 x_2)^2 + x_2^2)

    The fraction in f_2 is garbled in the paper's text; this reading (docs/ALGORITHM.md) is
    never singular. Both control directions are positive: df_1/dx_2 = 0.4 + 1.5 x_2^2 > 0 and
    df_2/dv = x_2^2 + sech^2(v) > 0.
    """
    params = (p.gamma1, p.gamma2)
    return PureFeedbackSystem(
        n=2,
        f=kernel_channel_function(numerical_f, params, 2),
        sigma=(1, 1),
        M=p.M,
        state_labels=("x1", "x2"),
        state_units=("1", "1"),
        input_label="u",
        input_unit="1",
        name="numerical",
        kernel=SystemKernel(numerical_f, params, dfds=numerical_dfds),
    )
