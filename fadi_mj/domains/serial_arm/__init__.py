"""Domain ``serial_arm``: any serial chain of hinge joints given as MJCF, each joint driven by
its own geared brush DC motor from a motor table (issue 32; docs/ARMS.md). The PUMA 560
(``models/puma560.xml``, ``models/puma560_motors.toml``) is the shipped arm.

3n states in n chains, x = (q_1, w_1, i_1, ..., q_n, w_n, i_n), inputs the n terminal
voltages. :mod:`.model` holds the motor table and the kernels of f (the arm's M(q) and bias
from the project's recursive dynamics over the MJCF's tree); :mod:`.mujoco_plant` steps the
MJCF with the motors in the loop, :mod:`.twin` the analytic twin, both with the templates of
:mod:`.loop`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ... import data
from ...keys import key
from .. import register
from ..base import Domain, Model, Stream, View
from .model import NOMINALS, Motor, read_motors, serial_arm_system

INTEGRATORS = ("euler", "implicitfast", "rk4")
#: The shipped arm: the plant's model and motor table where a scenario names none.
DEFAULT_MODEL = "puma560.xml"
DEFAULT_MOTORS = "puma560_motors.toml"


@dataclass(frozen=True)
class SerialArmSystemKeys:
    """The keys the serial arm adds to ``[system]`` (the controller's model)."""

    nominal: str = key("str", "coupled", "-",
                       "The controller's model: `coupled` (M(q), Coriolis and gravity of the "
                       "nominal MJCF, computed at the controller's states) or `decentralized` "
                       "(each joint a motor on the constant inertia M_jj(ref), the rest left "
                       "to the observers).", choices=NOMINALS, applies="serial_arm")
    model: str = key("str", "", "-",
                     "MJCF of the controller's nominal model (relative to the scenario file, "
                     "or a shipped model's name); empty: the plant's model without its "
                     "payload. Its tree must be the plant's; its masses may differ.",
                     applies="serial_arm")


@dataclass(frozen=True)
class SerialArmPlantKeys:
    """The keys the serial arm adds to ``[plant]``."""

    model: str = key("str", "", "-",
                     "MJCF of the arm: a serial chain of hinges (relative to the scenario "
                     "file, or a shipped model's name); empty: models/puma560.xml.",
                     applies="serial_arm")
    motors: str = key("str", "", "-",
                      "Motor table (TOML, one [[motor]] per joint: joint, R, L, K_t, K_b, N, "
                      "J_m, B_m, T_c, w_s, M); empty: models/puma560_motors.toml (with the "
                      "default model only).", applies="serial_arm")
    integrator: str = key("str", "rk4", "-", "MuJoCo integrator: euler, implicitfast or rk4 "
                          "(the analytic twin's is RK4).", choices=INTEGRATORS,
                          applies="serial_arm, mujoco")
    payload: float = key("float", 0.0, "kg",
                         "Mass of a solid sphere fixed at `payload_site`, in the plant only "
                         "(the nominal model does not know it).", applies="serial_arm")
    payload_radius: float = key("float", 0.05, "m", "Radius of the payload sphere.",
                                applies="serial_arm")
    payload_site: str = key("str", "tool", "-",
                            "Site of the MJCF that holds the payload, and whose path the "
                            "recording traces and the pose stream gives (where the MJCF has "
                            "no such site and there is no payload: the last link's origin).",
                            applies="serial_arm")

    def __post_init__(self) -> None:
        if self.payload < 0:
            raise ValueError(f"payload: must be >= 0 kg, got {self.payload:g}")
        if not self.payload_radius > 0:
            raise ValueError(f"payload_radius: must be > 0 m, got {self.payload_radius:g}")


def resolve(value: str, default: str, where: str, what: str) -> Path:
    """The file a path key names: the path, or a shipped model where the value is a bare
    name (``puma560.xml``: a scenario file keeps a bare name that names no file beside it),
    or the default where the key is empty; a ValueError naming the key where there is
    none."""
    if not value:
        return data.model(default)
    p = Path(value)
    if p.is_file():
        return p
    if p.name == value and data.model(value).is_file():
        return data.model(value)
    raise ValueError(f"{where}: no such {what} {value!r}")


@dataclass(frozen=True)
class SerialArm:
    """One side of a serial-arm scenario: its MJCF, motors, tree and joints."""

    path: Path
    motors: tuple[Motor, ...]
    tree: Any
    joints: tuple[str, ...]
    tool: tuple[int, tuple[float, float, float]]
    payload: Any = None


def _side(spec: Any, nominal: bool) -> SerialArm:
    from .mujoco_plant import Payload, read_tree, tool_of  # lazy: imports mujoco

    pk = spec.plant
    plant_path = resolve(pk.model, DEFAULT_MODEL, "plant.model", "MJCF file")
    if not pk.motors and pk.model:
        raise ValueError("plant.motors: a model of your own needs its motor table (a TOML "
                         "file of one [[motor]] per joint)")
    motors = read_motors(resolve(pk.motors, DEFAULT_MOTORS, "plant.motors", "motor table"),
                         "plant.motors")
    payload = Payload(pk.payload, pk.payload_radius, pk.payload_site)
    where = "plant.model"
    if nominal:
        path = resolve(spec.system.model, "", "system.model", "MJCF file") \
            if spec.system.model else plant_path
        payload = None
        where = "system.model" if spec.system.model else where
    else:
        path = plant_path
    tree, joints, model = read_tree(path, motors, payload, where)
    return SerialArm(path, motors, tree, joints, tool_of(model, pk.payload_site), payload)


def _model(arm: SerialArm, nominal: str) -> Model:
    """The model of one side, every constant it uses with its unit."""
    used: dict[str, Any] = {}
    units: dict[str, str] = {}
    for j, m in enumerate(arm.motors):
        for col, unit in (("R", "Ohm"), ("L", "H"), ("K_t", "N m/A"), ("K_b", "V s/rad"),
                          ("N", "-"), ("J_m", "kg m^2"), ("B_m", "N m s/rad"), ("T_c", "N m"),
                          ("w_s", "rad/s"), ("M", "V")):
            used[f"{col}_{j + 1}"] = getattr(m, col)
            units[f"{col}_{j + 1}"] = unit
        used[f"mass_{j + 1}"] = float(arm.tree.mass[j])
        units[f"mass_{j + 1}"] = "kg"
    if arm.payload is not None:  # the plant's side: the sphere folded into mass_j above
        used["payload"], units["payload"] = arm.payload.mass, "kg"
        used["payload_radius"], units["payload_radius"] = arm.payload.radius, "m"
    return Model(serial_arm_system(arm.tree, arm.motors, nominal), arm, used, units)


class SerialArmDomain(Domain):
    """A serial arm of n hinges from its MJCF and motor table."""

    name = "serial_arm"
    description = ("any serial chain of hinges given as MJCF with a DC motor and gear per "
                   "joint (the PUMA 560 shipped): n inputs, coupled chains")
    plants = ("analytic", "mujoco")
    system_keys = SerialArmSystemKeys
    plant_keys = SerialArmPlantKeys

    def models(self, spec: Any, source: str) -> tuple[Model, Model]:
        for where, given in (("system.constants", spec.system.constants),
                             ("plant.constants", spec.plant.constants)):
            if given:
                raise ValueError(f"{where}: the serial arm's constants are its MJCF's and its "
                                 f"motor table's (plant.model, plant.motors, system.model)")
        from .mujoco_plant import same_kinematics  # lazy: imports mujoco

        true = _side(spec, nominal=False)
        nom = _side(spec, nominal=True)
        same_kinematics(true.tree, nom.tree, true.joints, "system.model")
        return _model(nom, spec.system.nominal), _model(true, "coupled")

    def analytic_plant(self, sc: Any) -> Any:
        from .twin import TwinPlant

        arm = sc.true.params
        return TwinPlant(arm.tree, arm.motors, sc.initial.x, sc.disturbance_exprs, sc.dt,
                         arm.tool, sc.noise_exprs, sc.noise.seed)

    def make_plant(self, kind: str, sc: Any) -> Any:
        if kind != "mujoco":
            return super().make_plant(kind, sc)
        from .mujoco_plant import MujocoSerialPlant  # lazy: imports mujoco

        arm = sc.true.params
        return MujocoSerialPlant(arm.path, arm.motors, sc.initial.x, sc.disturbance_exprs,
                                 sc.dt, sc.plant.integrator, arm.payload, sc.noise_exprs,
                                 sc.noise.seed)

    def view(self, meta: Mapping[str, Any]) -> View:
        n = int(meta.get("m", 1))
        streams = tuple(Stream(f"motors/m{j + 1}/{k}", f"{s}{j + 1} [{u}]", "motor",
                               3 * j + q)
                        for j in range(n) for q, (k, s, u) in enumerate(
                            (("voltage", "V", "V"), ("current", "i", "A"),
                             ("torque", "tau", "N m"))))
        return View(streams=streams,
                    panels=(("Motors: voltage, current, torque", ("motors/**",)),),
                    configure=configure, trace_body=_trace_body(meta),
                    eye=(1.6, -1.6, 1.1), target=(0.0, 0.0, 0.2))

    def scene_model(self, sc: Any) -> Any:
        from .mujoco_plant import compile_arm  # lazy: imports mujoco

        arm = sc.true.params
        return compile_arm(arm.path, arm.motors, sc.dt, "rk4", arm.payload)


def _trace_body(meta: Mapping[str, Any]) -> str:
    """The body holding the payload site (its path the recording traces), from the run's
    resolved scenario; "" where it cannot be read."""
    try:
        pk = meta["resolved_scenario"]["plant"]
        from .mujoco_plant import body_of_site  # lazy: imports mujoco

        return body_of_site(resolve(pk.get("model", ""), DEFAULT_MODEL, "plant.model",
                                    "MJCF file"), pk.get("payload_site", "tool"))
    except Exception:  # a recording of a model no longer at its path: no trail
        return ""


def configure(scene: Any, res: Any, rows: Any) -> Any:
    """The arm's configuration at ``rows`` of a result: joint j (the chain's order) at q_j."""
    from ...plants.mujoco_tree import chain_bodies  # lazy: imports mujoco

    c = scene.configuration(len(rows))
    m = scene.model
    for j, b in enumerate(chain_bodies(m)):
        c.qpos[:, int(m.jnt_qposadr[m.body_jntadr[b]])] = res.x[rows, 3 * j]
    return c


register(SerialArmDomain())
