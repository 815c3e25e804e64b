"""A domain that lives in the tests only: a first-order heater, to show a system is one room.

    dT/dt = -a (T - T_amb) + b P + d,    y = T,    P in [-M, M]

It has its parameters (a frozen dataclass with units), its f for the loop (a kernel), an
extra stream (the heat flow b P) written by the analytic plant, and a recording view. Nothing
of the package is touched to add it: importing this module registers it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from fadi_mj.core.jit import kernel, template
from fadi_mj.core.system import PureFeedbackSystem, SystemKernel, kernel_channel_function
from fadi_mj.domains import Domain, Model, Stream, View, register
from fadi_mj.domains.params import constant, parameters_from, units_of

EXTRA = {"heat": ("heat flow b P [K/s]",)}


@dataclass(frozen=True)
class HeaterParameters:
    a: float = constant(0.5, "1/s", "cooling rate a")
    b: float = constant(2.0, "K/(s W)", "heating gain b")
    T_amb: float = constant(20.0, "K", "ambient temperature T_amb (above a datum)")
    M: float = constant(30.0, "W", "power limit M")


@kernel
def heater_f(k, x, s, p):
    """f_1 = -a (x1 - T_amb) + b u, ``p`` = (a, b, T_amb)."""
    return -p[0] * (x[0] - p[2]) + p[1] * s[0]


@template("plant_extras")
def heater_extras(PL, out, j, col, t, x, v, dv):
    """The heat flow b P the plant receives [K/s]."""
    out[j, col] = PL.ec[0] * v[0]
    return 0


def heater_system(p: HeaterParameters) -> PureFeedbackSystem:
    params = (p.a, p.b, p.T_amb)
    return PureFeedbackSystem(1, kernel_channel_function(heater_f, params, 1), (1,), p.M,
                              ("T",), ("K",), "P", "W", "heater",
                              SystemKernel(heater_f, params))


class HeaterDomain(Domain):
    name = "heater"
    description = "a first-order heater (a test's own domain)"

    def models(self, spec: Any, source: str) -> tuple[Model, Model]:
        out = []
        for prefix, consts in (("system.constants", spec.system.constants),
                               ("plant.constants", {**spec.system.constants,
                                                    **spec.plant.constants})):
            p = parameters_from(HeaterParameters, consts, prefix, "the heater",
                                build=heater_system)
            out.append(Model(heater_system(p), p, {"a": p.a, "b": p.b, "M": p.M}, units_of(p)))
        return out[0], out[1]

    def analytic_extras(self, true: Model) -> Any:
        return EXTRA, heater_extras, (true.params.b,)

    def view(self, meta: Any) -> View:
        return View(streams=(Stream("heater/heat_flow", EXTRA["heat"][0], "heat", 0),),
                    panels=(("Heat flow", ("heater/**",)),))


DOMAIN = register(HeaterDomain(), __name__)

SCENARIO = """
description = "A heater held at 25 K above the datum against a slow drift"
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
k = [2.0]
eps = 0.01
eps1 = 0.1
[observer]
L = [1.0]
c = [[2.0, 1.5]]
"""
