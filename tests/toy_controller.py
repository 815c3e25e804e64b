"""A controller that lives in the tests only: a saturated PI, to show a controller is one room.

    e = y_r - x_1,    v = k_p e + k_i I,    u = sat(v, M),
    dI/dt = e while |v| < M (conditional integration: the integrator holds in saturation)

It has its kernels (five templates, :mod:`fadi_mj.parts`), its part (:class:`PIController`),
its scenario section (:class:`PISection`) and its kind (:data:`KIND`, registered on import);
nothing of the package is touched to add it. ``tests/test_toy_controller.py`` also runs this
very file as a user's code (``controller.kind = "module:KIND"`` with ``--trust-code``).
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass
from typing import Any

import numpy as np

from fadi_mj.controllers import ControllerKind, register
from fadi_mj.core.jit import template
from fadi_mj.keys import REQUIRED, key
from fadi_mj.loops import B_PART, DV_PART
from fadi_mj.parts import Block, ControllerCode

PIParams = namedtuple("PIParams", ["kp", "ki", "M"])
PIState = namedtuple("PIState", ["u", "integral"])
PIWork = namedtuple("PIWork", ["e"])


@template("ctrl_sample")
def pi_sample(CP, CS, CW, W, EX, xm, dt, first, updated):
    """e, v = k_p e + k_i I, and the input the plant holds, sat(v)."""
    e = W.y_ref[0] - xm[0]
    CW.e[0] = e
    v = CP.kp * e + CP.ki * CS.integral[0]
    CS.u[0] = v
    W.u_applied[0] = min(max(v, -CP.M), CP.M)
    return 0


@template("ctrl_advance")
def pi_advance(CP, CS, CW, W, EX, xm, dt, updated):
    """The integrator over ``dt`` [s] (explicit Euler), held while v is saturated; with
    ``updated`` the input of the new integral."""
    if -CP.M < CS.u[0] < CP.M:
        CS.integral[0] += dt * CW.e[0]
    if updated:
        v = CP.kp * CW.e[0] + CP.ki * CS.integral[0]
        CS.u[0] = v
        W.u_applied[0] = min(max(v, -CP.M), CP.M)
    return 0


@template("ctrl_record")
def pi_record(out, j, O, CS, CW):
    """Blocks ``error`` and ``integral``."""
    out[j, O[B_PART]] = CW.e[0]
    out[j, O[B_PART + 1]] = CS.integral[0]


@template("ctrl_bad")
def pi_bad(B, CS):
    """The integral beyond the divergence bound (or non-finite)."""
    return not (-B < CS.integral[0] < B)


@template("ctrl_which")
def pi_which(B, CS, info):
    if not (-B < CS.integral[0] < B):
        info[0], info[1], info[2] = DV_PART + 1, 0, CS.integral[0]
        return True
    return False


class PIController:
    """A saturated PI on the first output of ``system`` (one input)."""

    name = "pi"

    def __init__(self, system: Any, kp: float, ki: float, integral0: float = 0.0,
                 applied: str = "sampled") -> None:
        if system.m != 1:
            raise ValueError(f"controller.kind: 'pi' drives one input, the system has "
                             f"{system.m}")
        self.system = system
        self.updated = applied == "updated"
        self.params = PIParams(float(kp), float(ki), float(system.limits[0]))
        self.state = PIState(np.zeros(1), np.array([float(integral0)]))
        self.work = PIWork(np.zeros(1))

    def loop_code(self) -> ControllerCode:
        return ControllerCode((pi_sample, pi_advance, pi_record, pi_bad, pi_which))

    def loop_args(self) -> tuple[Any, Any, Any]:
        return self.params, self.state, self.work

    def blocks(self) -> tuple[Block, ...]:
        unit = self.system.state_units[0]
        return (Block("error", ("e",), (unit,), "tracking error"),
                Block("integral", ("I",), (f"{unit} s",), "integral state"))

    def meta(self) -> dict[str, Any]:
        return {}


@dataclass(frozen=True, kw_only=True)
class PISection:
    kind: str = key("str", "pi", "-", "`pi`: a saturated PI (tests/toy_controller.py).")
    kp: float = key("float", REQUIRED, "unit of u / unit of x1", "Proportional gain k_p.")
    ki: float = key("float", 0.0, "unit of u / (unit of x1 s)", "Integral gain k_i.")
    applied: str = key("str", "sampled", "-", "`sampled` or `updated`, as FADI's.",
                       choices=("sampled", "updated"))


def build(spec: Any, nominal: Any) -> PIController:
    c = spec.controller
    for name in ("kp", "ki"):
        if not getattr(c, name) >= 0:
            raise ValueError(f"controller.{name}: must be >= 0, got {getattr(c, name):g}")
    return PIController(nominal.system, c.kp, c.ki, applied=c.applied)


KIND = register(ControllerKind("pi", "a saturated PI with conditional integration",
                               PISection, build))

SCENARIO = """
description = "A heater held at 25 K above the datum by a saturated PI"
horizon = 4.0
[system]
kind = "heater"
[plant]
dt = 1e-3
[reference]
y = "25"
[disturbance]
d = ["0.5*sin(t)"]
[initial]
x = [20.0]
[controller]
kind = "pi"
kp = 4.0
ki = 8.0
"""
