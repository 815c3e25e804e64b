"""Domain ``arm``: the paper's example 2, a one-link arm driven by a brush DC motor (eqs. 50-51).

Runs on the analytic plant (RK4 on eq. 51) and on MuJoCo (:mod:`.mujoco_plant`, the MJCF of
``models/one_link_arm.xml`` or the user's own, with the motor's electrical ODE in the loop).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ...keys import key
from .. import register
from ..base import Domain, Model, Stream, View
from ..params import parameters_from, units_of
from .model import (
    ARM_CONSTANT_SETS,
    ARM_EXTRA_LABELS,
    STATE_LABELS,
    STATE_UNITS,
    ArmParameters,
    arm_analytic_extras,
    arm_constants,
    arm_f,
    arm_system,
    hinge_quat_wxyz,
)

__all__ = ["ARM_CONSTANT_SETS", "ARM_EXTRA_LABELS", "STATE_LABELS", "STATE_UNITS",
           "ArmParameters", "arm_constants", "arm_f", "arm_system", "hinge_quat_wxyz"]

MOUNTS = ("kinematic", "dynamic")
INTEGRATORS = ("euler", "implicitfast", "rk4")


@dataclass(frozen=True)
class ArmSystemKeys:
    """The keys the arm adds to ``[system]``."""

    set: str = key("str", "dawson1994", "-",
                   "Constant set: `dawson1994` (consistent D, N) or `as_printed` (the paper's "
                   "D, N).", choices=ARM_CONSTANT_SETS, applies="arm")


@dataclass(frozen=True)
class ArmPlantKeys:
    """The keys the arm adds to ``[plant]`` (its MuJoCo plant's)."""

    integrator: str = key("str", "rk4", "-", "MuJoCo integrator: euler, implicitfast or rk4.",
                          choices=INTEGRATORS, applies="arm, mujoco")
    mount: str = key("str", "kinematic", "-",
                     "`kinematic` (mocap mount, the paper's structure) or `dynamic` (a driven "
                     "mount body: adds the inertial torque -(D K_tau - J) dd_1/dt; MuJoCo's "
                     "armature J acts on the relative joint motion only).", choices=MOUNTS,
                     applies="arm, mujoco")
    friction: float = key("float", 0.0, "N m",
                          "Coulomb friction torque at the joint (frictionloss); the analytic "
                          "model has none.", applies="arm, mujoco")
    joint_range: tuple[float, ...] = key(
        "list[float]", [], "rad", "Joint limit [low, high] on the joint angle relative to the "
        "mount (end stops, enforced like a contact); empty: free.", applies="arm, mujoco")
    model: str = key("str", "", "-",
                     "MJCF file of the arm (relative to the scenario file); empty: the shipped "
                     "models/one_link_arm.xml. A user's model is the true plant: J, m, L0, "
                     "M0, R0, B0, K_tau, G and D, N, B are read from it unless "
                     "plant.constants sets them.", applies="arm")

    def __post_init__(self) -> None:
        if self.friction < 0:
            raise ValueError(f"friction: must be >= 0 N m, got {self.friction:g}")
        jr = self.joint_range
        if jr and (len(jr) != 2 or not jr[0] < jr[1]):
            raise ValueError(f"joint_range: expected [low, high] with low < high [rad], got "
                             f"{list(jr)!r}")


#: Units of eq. (50)'s coefficients (:meth:`ArmParameters.coefficients`).
COEFFICIENT_UNITS = {"D": "A s^2", "N": "A", "B": "A s"}


def _model(p: ArmParameters, coefficients: tuple[float, float, float]) -> Model:
    """The arm's model with ``p`` and eq. (50)'s coefficients, every constant with its unit."""
    used = dataclasses.asdict(p)
    used.update(zip(COEFFICIENT_UNITS, coefficients, strict=True))
    return Model(arm_system(p, coefficients), p, used, {**units_of(p), **COEFFICIENT_UNITS})


class ArmDomain(Domain):
    """The one-link arm of Section V.B."""

    name = "arm"
    description = "the paper's example 2, the one-link arm with a brush DC motor, eqs. (50)-(51)"
    plants = ("analytic", "mujoco")
    system_keys = ArmSystemKeys
    plant_keys = ArmPlantKeys

    def models(self, spec: Any, source: str) -> tuple[Model, Model]:
        try:
            base = arm_constants(spec.system.set)
        except ValueError as exc:
            raise ValueError(f"system.{exc}") from None
        nominal = parameters_from(ArmParameters, spec.system.constants, "system.constants",
                                  "the arm", base, positive=True,
                                  build=arm_system)
        merged = {**spec.system.constants, **spec.plant.constants}
        true = parameters_from(ArmParameters, merged, "plant.constants", "the arm", base,
                               positive=True, build=arm_system)
        coeff_true = true.coefficients()
        path = model_path(spec)
        if path is not None:  # the user's MJCF is the true plant
            from .mujoco_plant import read_parameters  # lazy: imports mujoco

            true, coeff_true = read_parameters(path, true, spec.plant.constants)
        D = nominal.coefficients()
        return _model(nominal, D), _model(true, coeff_true)

    def make_plant(self, kind: str, sc: Any) -> Any:
        if kind != "mujoco":
            return super().make_plant(kind, sc)
        from .mujoco_plant import MujocoArmPlant  # lazy: imports mujoco

        D = sc.true.system.kernel.params[0]
        return MujocoArmPlant(
            sc.true.params, sc.disturbance_exprs, sc.initial.x, sc.noise_exprs,
            integrator=sc.plant.integrator, dt=sc.dt, noise_seed=sc.noise.seed,
            joint_inertia=D * sc.true.params.K_tau, **_model_arguments(sc))

    def analytic_extras(self, true: Model) -> Any:
        p = true.params
        return ARM_EXTRA_LABELS, arm_analytic_extras, (p.L_a, p.K_tau, p.L0)

    def view(self, meta: Mapping[str, Any]) -> View:
        labels = ARM_EXTRA_LABELS["motor"]
        streams = tuple(Stream(f"motors/m1/{k}", labels[j], "motor", j)
                        for j, k in enumerate(("voltage", "current", "torque")))
        # Face-on to the swing plane (the hinge axis is world y), a little from above and the
        # side so the mount and the payload read as 3D; 1.1 m away frames the 0.3 m link.
        return View(streams=streams,
                    panels=(("Motor: voltage, current, torque", ("motors/**",)),),
                    configure=configure, trace_body="payload",
                    eye=(0.35, -1.05, 0.2), target=(0.0, 0.0, -0.05))

    def scene_model(self, sc: Any) -> Any:
        from .mujoco_plant import compile_model  # lazy: imports mujoco

        a = _model_arguments(sc)
        return compile_model(sc.true.params, mount=a["mount"], path=a["model_path"],
                             physics=a["physics"], apply=a["apply"])

    def analysis(self, sc: Any) -> dict[str, Any] | None:
        from .analysis import voltage_summary

        try:
            v = voltage_summary(sc)
        except ValueError as exc:  # e.g. a disturbance that reads later states
            return {"perfect_tracking_voltage": {"unavailable": str(exc)},
                    "summary": f"no perfect-tracking voltage: {exc}"}
        return {"perfect_tracking_voltage": v,
                "summary": (f"a perfect tracker (model inverted along y_r) needs max |V| = "
                            f"{v['max_abs_V']:.3g} V, RMS {v['rms_V']:.3g} V; above M = "
                            f"{v['M']:g} V {100 * v['fraction_above_M']:.0f} % of the time")}


def _model_arguments(sc: Any) -> dict[str, Any]:
    """What builds the MuJoCo model of a scenario (plant and scene alike): the mount, the
    user's MJCF, friction and joint limit, and which constants are written into a user's
    model."""
    from .mujoco_plant import IN_MODEL, ExtraPhysics  # lazy: imports mujoco

    pk = sc.plant
    path = model_path(sc.spec)
    return {"mount": pk.mount, "model_path": path,
            "physics": ExtraPhysics(friction=pk.friction, joint_range=tuple(pk.joint_range)
                                    if pk.joint_range else None),
            "apply": None if path is None else tuple(k for k in pk.constants
                                                     if k in IN_MODEL)}


def configure(scene: Any, res: Any, rows: Any) -> Any:
    """The arm's configuration at ``rows`` of a result: the hinge at theta less the mount
    angle phi, the mount turned by phi about the hinge axis -y (a mocap body, or its own hinge
    on the dynamic mount). The analytic plant has no mount (its phi is NaN): phi = 0."""
    import numpy as np

    c = scene.configuration(len(rows))
    theta = res.x[rows, 0]
    phi = res.extras["pose"][rows, 0] if "pose" in res.extras else np.zeros(len(rows))
    phi = np.where(np.isfinite(phi), phi, 0.0)
    c.qpos[:, scene.qpos_address("hinge")] = theta - phi
    if scene.has_joint("mount_hinge"):
        c.qpos[:, scene.qpos_address("mount_hinge")] = phi
    elif scene.mocap_index("mount") >= 0:
        c.mocap_quat[:, scene.mocap_index("mount")] = np.stack(
            [np.cos(phi / 2), 0 * phi, -np.sin(phi / 2), 0 * phi], axis=1)
    return c


def model_path(spec: Any) -> Path | None:
    """The user's MJCF file of a scenario, or None. A path written in a scenario file is
    relative to that file (made absolute when the file is read,
    :func:`fadi_mj.scenario.files.load_raw`); one given with ``--set`` to the current
    directory."""
    m = spec.plant.model
    if not m:
        return None
    p = Path(m)
    if not p.is_file():
        raise ValueError(f"plant.model: no such MJCF file {str(p)!r}")
    return p


register(ArmDomain())
