"""Domain ``two_link``: a two-link arm in a vertical plane, each joint driven by its own geared
brush DC motor; the multi-input case the paper leaves open (Remark 6; docs/MIMO.md).

Six states in two chains, x = (q1, w1, i1, q2, w2, i2), inputs the two terminal voltages.
:mod:`.model` holds the physical parameters, the coupled model's kernels and a decentralized
nominal model; :mod:`.mujoco_plant` steps ``models/two_link_arm.xml`` with the motors'
electrical ODEs in Python, and :mod:`.mujoco_loop` the same step as templates of the
compiled loop.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ...keys import key
from .. import register
from ..base import Domain, Model, Stream, View
from ..params import parameters_from, units_of
from .model import (
    NOMINALS,
    TWO_LINK_EXTRA_LABELS,
    TwoLinkParameters,
    two_link_analytic_extras,
    two_link_extras_constants,
    two_link_system,
)

INTEGRATORS = ("euler", "implicitfast", "rk4")


@dataclass(frozen=True)
class TwoLinkSystemKeys:
    """The keys the two-link arm adds to ``[system]``."""

    nominal: str = key("str", "coupled", "-",
                       "The controller's model: `coupled` (M(q), Coriolis, gravity of both "
                       "links) or `decentralized` (each joint a one-link arm of its own, the "
                       "coupling left to the observers; docs/MIMO.md).", choices=NOMINALS,
                       applies="two_link")


@dataclass(frozen=True)
class TwoLinkPlantKeys:
    """The keys the two-link arm adds to ``[plant]`` (its MuJoCo plant's)."""

    integrator: str = key("str", "rk4", "-", "MuJoCo integrator: euler, implicitfast or rk4.",
                          choices=INTEGRATORS, applies="two_link, mujoco")


#: Units of the lumped constants of M(q) and g(q) (:meth:`TwoLinkParameters.\
#: inertia_constants`, :meth:`~TwoLinkParameters.gravity_constants`).
LUMPED_UNITS = {"a1": "kg m^2", "a2": "kg m^2", "a3": "kg m^2", "G1": "N m", "G2": "N m"}


def _model(system: Any, p: TwoLinkParameters) -> Model:
    """The two-link arm's model ``system`` of ``p``, every constant with its unit."""
    used = dataclasses.asdict(p)
    used.update(zip(LUMPED_UNITS, (*p.inertia_constants(), *p.gravity_constants()),
                    strict=True))
    return Model(system, p, used, {**units_of(p), **LUMPED_UNITS})


class TwoLinkDomain(Domain):
    """The two-link arm of docs/MIMO.md."""

    name = "two_link"
    description = ("a two-link arm in a vertical plane with two geared DC motors: two inputs, "
                   "coupled chains (beyond the paper, Remark 6)")
    plants = ("analytic", "mujoco")
    system_keys = TwoLinkSystemKeys
    plant_keys = TwoLinkPlantKeys

    def models(self, spec: Any, source: str) -> tuple[Model, Model]:
        nominal = spec.system.nominal

        def build(p: TwoLinkParameters) -> Any:
            return two_link_system(p, nominal)

        nom = parameters_from(TwoLinkParameters, spec.system.constants, "system.constants",
                              "the two-link arm", positive=True, build=build)
        merged = {**spec.system.constants, **spec.plant.constants}
        true = parameters_from(TwoLinkParameters, merged, "plant.constants",
                               "the two-link arm", positive=True, build=two_link_system)
        return (_model(two_link_system(nom, nominal), nom),
                _model(two_link_system(true, "coupled"), true))

    def make_plant(self, kind: str, sc: Any) -> Any:
        if kind != "mujoco":
            return super().make_plant(kind, sc)
        from .mujoco_plant import MujocoTwoLinkPlant  # lazy: imports mujoco

        return MujocoTwoLinkPlant(sc.true.params, sc.initial.x, sc.disturbance_exprs, sc.dt,
                                  sc.plant.integrator, noise=sc.noise_exprs,
                                  noise_seed=sc.noise.seed, apply=True)

    def analytic_extras(self, true: Model) -> Any:
        return (TWO_LINK_EXTRA_LABELS, two_link_analytic_extras,
                two_link_extras_constants(true.params))

    def view(self, meta: Mapping[str, Any]) -> View:
        labels = TWO_LINK_EXTRA_LABELS["motor"]
        streams = tuple(Stream(f"motors/m{j + 1}/{k}", labels[3 * j + q], "motor", 3 * j + q)
                        for j in range(2) for q, k in enumerate(("voltage", "current",
                                                                 "torque")))
        return View(streams=streams,
                    panels=(("Motors: voltage, current, torque", ("motors/**",)),),
                    configure=configure, trace_body="payload",
                    eye=(0.3, -1.6, 0.1), target=(0.0, 0.0, -0.15))

    def scene_model(self, sc: Any) -> Any:
        from .mujoco_plant import compile_model  # lazy: imports mujoco

        return compile_model(params=sc.true.params)


def configure(scene: Any, res: Any, rows: Any) -> Any:
    """The two-link arm's configuration at ``rows`` of a result: the shoulder at q1 and the
    elbow at q2 (relative to link 1, as the plant's state)."""
    c = scene.configuration(len(rows))
    c.qpos[:, scene.qpos_address("shoulder")] = res.x[rows, 0]
    c.qpos[:, scene.qpos_address("elbow")] = res.x[rows, 3]
    return c


register(TwoLinkDomain())
