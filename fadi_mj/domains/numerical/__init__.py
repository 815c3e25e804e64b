"""Domain ``numerical``: the paper's example 1, the second-order system of eqs. (46)-(47)."""

from __future__ import annotations

import dataclasses
from typing import Any

from .. import register
from ..base import Domain, Model
from ..params import parameters_from, units_of
from .model import NumericalParameters, numerical_f, numerical_system

__all__ = ["NumericalParameters", "numerical_f", "numerical_system"]


class NumericalDomain(Domain):
    """Example 1 on the analytic plant (RK4 on eq. 46 with the scenario's disturbances)."""

    name = "numerical"
    description = "the paper's example 1, eqs. (46)-(47)"

    def models(self, spec: Any, source: str) -> tuple[Model, Model]:
        out = []
        for prefix, consts in (("system.constants", spec.system.constants),
                               ("plant.constants", {**spec.system.constants,
                                                    **spec.plant.constants})):
            p = parameters_from(NumericalParameters, consts, prefix, "the numerical system",
                                build=numerical_system)
            out.append(Model(numerical_system(p), p, dataclasses.asdict(p), units_of(p)))
        return out[0], out[1]


register(NumericalDomain())
