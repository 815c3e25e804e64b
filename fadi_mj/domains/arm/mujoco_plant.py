"""The one-link arm on MuJoCo physics, with the brush DC motor's electrical ODE in the loop.

MuJoCo plant code: with :mod:`fadi_mj.plants.mujoco_common`, where the package imports
``mujoco``.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from ... import data
from ...plants.mujoco_common import (
    INTEGRATORS,
    ModelError,
    compile_spec,
    entry_points,
    find,
    load_spec,
)
from ...plants.mujoco_common import instability as mj_instability
from ...plants.mujoco_common import warnings as mj_warnings
from .model import ARM_EXTRA_LABELS, ArmParameters, hinge_quat_wxyz
from .mujoco_loop import (
    C_DECAY,
    C_H,
    C_INERTIA,
    C_KM,
    C_KT,
    C_LA,
    C_MEAN,
    I_ACT,
    I_LINK,
    I_MOCAP,
    I_MOUNT,
    I_MQ,
    I_MV,
    I_PAYLOAD,
    I_QA,
    I_SERVO,
    I_VA,
    MujocoArmData,
    mujoco_arm_extras,
    mujoco_arm_read,
    mujoco_arm_step,
)

#: The shipped model.
MODEL_PATH = data.model("one_link_arm.xml")
#: What the plant needs of an MJCF file, by name.
NEEDS = ("bodies 'mount' (a mocap body), 'link' and 'payload', the hinge joint 'hinge' "
         "and the actuator 'motor' on it")
#: Dynamic mount: inertia of the mount body [kg m^2] and gain of its velocity servo [N m s/rad].
MOUNT_INERTIA = 1.0
MOUNT_KV = 2000.0
#: The constants an MJCF file holds (the rest, L_a, H, K_m and M, are the motor's and the
#: controller's, from the scenario).
IN_MODEL = ("J", "m", "L0", "M0", "R0", "B0", "K_tau", "G")


@dataclass(frozen=True)
class ExtraPhysics:
    """Physics of the MuJoCo arm that the analytic model (eq. 51) leaves out.

    The dynamic mount and a payload different from the model's are options of their own
    (``mount``, ``plant.constants``); the integrator and timestep are MuJoCo's options.
    """

    friction: float = 0.0  # Coulomb friction torque at the joint (frictionloss) [N m]
    joint_range: tuple[float, float] | None = None  # joint limit (end stops) [rad], None: free


def _elements(spec: mujoco.MjSpec, path: Any) -> dict[str, Any]:
    return {"mount": find(spec, "body", "mount", path, NEEDS),
            "link": find(spec, "body", "link", path, NEEDS),
            "payload": find(spec, "body", "payload", path, NEEDS),
            "hinge": find(spec, "joint", "hinge", path, NEEDS),
            "motor": find(spec, "actuator", "motor", path, NEEDS)}


def _check_drive(model: mujoco.MjModel, path: Any) -> None:
    """Refuse a model whose joint or motor is not what eq. (51) and the loop assume (N18):
    the hinge turns about the mount's axis -y, in its sense (the mount angle adds to it), and
    'motor' is a plain torque motor, neither clamped nor a servo (the loop sets its ctrl to
    the current, and the torque is K_tau I)."""
    j = model.joint("hinge")
    d = mujoco.MjData(model)
    mujoco.mj_kinematics(model, d)
    axis = d.xaxis[j.id]
    if not np.allclose(axis, (0.0, -1.0, 0.0), atol=1e-9):
        raise ModelError(f"plant.model: {path}: joint 'hinge' turns about {axis.round(6)} "
                         f"in the world, not the mount's axis (0, -1, 0): theta and the mount "
                         f"angle would not add (eq. 51)")
    a = model.actuator("motor")
    plain = (int(a.gaintype[0]) == mujoco.mjtGain.mjGAIN_FIXED
             and int(a.biastype[0]) == mujoco.mjtBias.mjBIAS_NONE
             and int(a.dyntype[0]) == mujoco.mjtDyn.mjDYN_NONE and float(a.gainprm[0]) == 1.0)
    if not plain:
        raise ModelError(f"plant.model: {path}: actuator 'motor' must be a <motor> (torque "
                         f"= gear * ctrl, ctrl = the current I); this one has a gain, bias "
                         f"or dynamics of its own (a <position> or <velocity> servo?)")
    if bool(a.ctrllimited[0]) or bool(a.forcelimited[0]):
        raise ModelError(f"plant.model: {path}: actuator 'motor' clamps its control or force "
                         f"(ctrlrange/forcerange): the loop's torque K_tau I would not be "
                         f"what MuJoCo applies; the saturation is the controller's M")


def read_parameters(path: Path | str, base: ArmParameters,
                    overrides: Mapping[str, float]) -> tuple[ArmParameters,
                                                              tuple[float, float, float]]:
    """The arm as an MJCF file holds it, with ``overrides`` (``plant.constants``) applied.

    :data:`IN_MODEL` are read from the file's named elements, then ``overrides`` replace
    them; the other constants (the motor's L_a, H, K_m and the limit M) come from ``base``.
    (D, N, B) of eq. (50) are those of the compiled model the plant runs (joint inertia with
    the armature, peak gravity moment, damping, each over the gear K_tau), whatever the
    bodies' shapes.

    Raises
    ------
    ModelError
        One line naming the element that is missing.
    """
    import dataclasses

    spec = load_spec(path)
    el = _elements(spec, path)
    sphere = spec.geom("payload_sphere")
    pos = np.asarray(el["payload"].pos, dtype=float)
    values = {"m": float(el["link"].mass), "M0": float(el["payload"].mass),
              "L0": float(np.linalg.norm(pos)), "J": float(el["hinge"].armature),
              "B0": float(el["hinge"].damping[0]), "K_tau": float(el["motor"].gear[0]),
              "G": float(np.linalg.norm(spec.option.gravity))}
    if sphere is not None:
        values["R0"] = float(sphere.size[0])
    over = {k: float(v) for k, v in overrides.items() if k in IN_MODEL}
    p = dataclasses.replace(base, **{**values, **over})
    model = compile_model(p, path=path, apply=tuple(over))
    _check_drive(model, path)
    d = mujoco.MjData(model)
    q = model.joint("hinge").qposadr[0]
    v = model.joint("hinge").dofadr[0]
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_forward(model, d)
    mujoco.mj_fullM(model, d, M)
    d.qpos[q] = 0.5 * math.pi
    mujoco.mj_forward(model, d)
    K = p.K_tau
    return p, (float(M[v, v]) / K, float(d.qfrc_bias[v]) / K, float(model.dof_damping[v]) / K)


def build_spec(p: ArmParameters, mount: str = "kinematic", motor: str = "python",
               path: Path | str = MODEL_PATH, physics: ExtraPhysics = ExtraPhysics(),
               apply: Collection[str] | None = None) -> mujoco.MjSpec:
    """The arm's MjSpec from an MJCF file with the parameters ``p`` applied.

    Parameters
    ----------
    p : ArmParameters
        Physical parameters: link (m, L0), payload (M0, R0), rotor J (armature), B0 (damping),
        G (gravity), K_tau (actuator gear).
    mount : str
        ``"kinematic"``: the mount is a mocap body (posed, invisible to the dynamics).
        ``"dynamic"``: the mount is a body on its own hinge, inertia :data:`MOUNT_INERTIA`,
        driven by a velocity servo to the rate d_1; link and payload then feel the mount's
        acceleration, a torque -(D K_tau - J) dd_1/dt on the joint (the armature J acts on
        the relative motion only).
    motor : str
        ``"python"``: a ``<motor>`` actuator, ctrl = current I. ``"dcmotor"``: MuJoCo's own
        ``<dcmotor>`` (ctrl = terminal voltage V, current as its activation), the cross-check.
    path : Path
        The MJCF file (default: the shipped ``models/one_link_arm.xml``).
    physics : ExtraPhysics
        Coulomb friction (``frictionloss``) and a joint limit (``range``, enforced by MuJoCo's
        constraint solver like a contact with the end stop), absent by default.
    apply : collection of str, optional
        Which of :data:`IN_MODEL` to write into the model (default: all, the shipped model,
        built from ``p`` alone). A user's model keeps its own values but for the constants a
        scenario overrides: ``m`` and ``M0`` scale a body's mass and inertia, ``R0`` resizes
        the payload sphere (a solid sphere's inertia), ``L0`` moves the payload and refits the
        link as a uniform rod.
    """
    spec = load_spec(path)
    el = _elements(spec, path)
    todo = set(IN_MODEL if apply is None else apply)
    link, payload, hinge, act = el["link"], el["payload"], el["hinge"], el["motor"]
    if "G" in todo:
        spec.option.gravity = [0.0, 0.0, -p.G]
    if "L0" in todo or apply is None:
        link.ipos = [0.0, 0.0, -p.L0 / 2.0]
        rod = spec.geom("link_rod")
        if rod is not None:
            rod.fromto = [0.0, 0.0, 0.0, 0.0, 0.0, -p.L0]
        payload.pos = [0.0, 0.0, -p.L0]
    if apply is None or "L0" in todo:
        I_rod = p.m * p.L0**2 / 12.0
        link.mass = p.m
        link.inertia = [I_rod, I_rod, 1e-7]
    elif "m" in todo:
        scale = p.m / link.mass if link.mass > 0 else 0.0
        link.inertia = [scale * v for v in link.inertia]
        link.mass = p.m
    if apply is None or "R0" in todo:
        I_s = 0.4 * p.M0 * p.R0**2
        payload.mass = p.M0
        payload.inertia = [I_s, I_s, I_s]
        sphere = spec.geom("payload_sphere")
        if sphere is not None:
            sphere.size = [p.R0, 0.0, 0.0]
    elif "M0" in todo:
        scale = p.M0 / payload.mass if payload.mass > 0 else 0.0
        payload.inertia = [scale * v for v in payload.inertia]
        payload.mass = p.M0
    if "J" in todo:
        hinge.armature = p.J
    if "B0" in todo:
        hinge.damping = [p.B0, 0.0, 0.0]  # MuJoCo 4: damping polynomial, linear term first
    hinge.frictionloss = physics.friction
    if physics.joint_range is not None:
        hinge.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        hinge.range = list(physics.joint_range)
    if motor == "python":
        if "K_tau" in todo:
            act.gear = [p.K_tau, 0, 0, 0, 0, 0]
    elif motor == "dcmotor":
        act.gear = [1.0, 0, 0, 0, 0, 0]
        act.set_to_dcmotor(motorconst=[p.K_tau, p.K_m], resistance=p.H,
                           inductance=[p.L_a, 0.0])
    else:
        raise ValueError(f"motor must be 'python' or 'dcmotor', got {motor!r}")
    mnt = el["mount"]
    if mount == "dynamic":
        mnt.mocap = False
        mnt.mass = 1.0
        mnt.inertia = [MOUNT_INERTIA, MOUNT_INERTIA, MOUNT_INERTIA]
        mnt.add_joint(name="mount_hinge", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, -1, 0])
        servo = spec.add_actuator(name="mount_servo", target="mount_hinge",
                                  trntype=mujoco.mjtTrn.mjTRN_JOINT)
        servo.set_to_velocity(kv=MOUNT_KV)
        # the keyframe predates the extra joint: drop it (qpos is set by the plant)
        for key in list(spec.keys):
            spec.delete(key)
    elif mount != "kinematic":
        raise ValueError(f"mount must be 'kinematic' or 'dynamic', got {mount!r}")
    elif not mnt.mocap:
        raise ModelError(f"plant.model: {path}: body 'mount' must be a mocap body "
                         f"(mocap=\"true\") for the kinematic mount")
    return spec


def compile_model(p: ArmParameters, mount: str = "kinematic", motor: str = "python",
                  integrator: str = "rk4", dt: float = 1e-4,
                  path: Path | str | None = None,
                  physics: ExtraPhysics = ExtraPhysics(),
                  apply: Collection[str] | None = None) -> mujoco.MjModel:
    """Compile :func:`build_spec` with the given integrator and timestep [s]."""
    path = Path(path) if path else MODEL_PATH
    return compile_spec(build_spec(p, mount, motor, path, physics, apply), path, dt, integrator)


class MujocoArmPlant:
    """The arm stepped by MuJoCo, the armature current by an exact step in Python's loop.

    State x = (theta, q_dot, I): theta = mount angle + joint angle (absolute, 0 hanging down),
    q_dot the joint velocity relative to the mount, I the armature current.

    Parameters
    ----------
    p : ArmParameters
        The plant's true physical parameters.
    disturbances : sequence of 3
        d_1 [rad/s] (mount rate), d_2 [rad/s^2] (joint torque D K_tau d_2 [N m]), d_3 [A/s]
        (terminal-voltage disturbance L_a d_3 [V]), each ``d(t, x)``: expressions or callables.
    x0 : sequence of float
        Initial (theta, q_dot, I).
    noise : sequence, optional
        Measurement noise on each state.
    integrator : str
        MuJoCo integrator: ``euler``, ``implicitfast`` or ``rk4``.
    mount : str
        ``kinematic`` or ``dynamic`` (see :func:`build_spec`).
    dt : float
        Timestep [s].
    model_path : Path, optional
        MJCF file (default ``models/one_link_arm.xml``).
    physics : ExtraPhysics
        Friction and joint limit (see :class:`ExtraPhysics`).
    noise_seed : int
        Seed of the noise's random draws.
    apply : collection of str, optional
        Which constants of ``p`` to write into the model (:func:`build_spec`; default all).
    joint_inertia : float, optional
        D K_tau [kg m^2] of the model, the scale of the torque that realizes d_2 (default:
        ``p.joint_inertia()``, the shipped model's).

    Notes
    -----
    One step (:func:`fadi_mj.domains.arm.mujoco_loop.mujoco_arm_step`): with input V held the
    current follows ``L_a dI/dt + H I + K_m q_dot = V + L_a d_3`` exactly for q_dot held at its
    start value, ``I(dt) = I_inf + (I - I_inf) exp(-H dt / L_a)``, and the actuator applies
    K_tau times the step's mean current; the mount angle phi follows dphi/dt = d_1 by Heun's
    rule. The loop runs it with ``mj_step`` called from the compiled code.
    """

    name = "mujoco"
    extra_labels = ARM_EXTRA_LABELS

    def __init__(self, p: ArmParameters, disturbances: Sequence[Any],
                 x0: Sequence[float], noise: Sequence[Any] | None = None,
                 integrator: str = "rk4", mount: str = "kinematic", dt: float = 1e-4,
                 model_path: Path | str | None = None,
                 physics: ExtraPhysics = ExtraPhysics(), noise_seed: int = 0,
                 apply: Collection[str] | None = None,
                 joint_inertia: float | None = None) -> None:
        if len(disturbances) != 3 or len(x0) != 3:
            raise ValueError("the arm has three states and three disturbances")
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {tuple(INTEGRATORS)}, got {integrator!r}")
        self.p = p
        self.mount = mount
        self.physics = physics
        self.disturbances = tuple(disturbances)
        self.noise = tuple(noise) if noise is not None else None
        self.noise_seed = noise_seed
        #: The step [s] the model and the current's constants are built for.
        self.dt = float(dt)
        self.model = compile_model(p, mount, "python", integrator, dt, model_path, physics,
                                   apply)
        self.data = mujoco.MjData(self.model)
        m, d = self.model, self.data
        dynamic = mount == "dynamic"
        idx = np.zeros(10, dtype=np.int64)
        idx[I_QA] = m.joint("hinge").qposadr[0]
        idx[I_VA] = m.joint("hinge").dofadr[0]
        idx[I_ACT] = m.actuator("motor").id
        idx[I_PAYLOAD] = m.body("payload").id
        idx[I_MOUNT] = m.body("mount").id
        idx[I_LINK] = m.body("link").id
        if dynamic:
            idx[I_MQ] = m.joint("mount_hinge").qposadr[0]
            idx[I_MV] = m.joint("mount_hinge").dofadr[0]
            idx[I_SERVO] = m.actuator("mount_servo").id
        else:  # the mount's own mocap index: a model may declare other mocap bodies first
            idx[I_MOCAP] = m.body("mount").mocapid[0]
        d.qpos[idx[I_QA]] = float(x0[0])
        d.qvel[idx[I_VA]] = float(x0[1])
        a = p.H * dt / p.L_a
        decay = math.exp(-a)
        # the step's mean of exp(-H s/L_a) (1 - e^-a)/a; where 1 - e^-a cancels (a tiny H)
        # by expm1, and its limit 1 where a underflows to 0 (H = 5e-324 divided by zero)
        mean = (1.0 - decay) / a if a > 1e-8 else (-math.expm1(-a) / a if a > 0 else 1.0)
        consts = np.zeros(7)
        consts[[C_LA, C_KT, C_KM, C_H, C_INERTIA, C_DECAY, C_MEAN]] = (
            p.L_a, p.K_tau, p.K_m, p.H,
            joint_inertia if joint_inertia is not None else p.joint_inertia(), decay, mean)
        step, kin = entry_points()
        self._data = MujocoArmData(
            mp=m._address, dp=d._address, fn_step=step, fn_kin=kin, qpos=d.qpos, qvel=d.qvel,
            ctrl=d.ctrl, qfrc=d.qfrc_applied, xpos=d.xpos, xquat=d.xquat,
            mocap_quat=d.mocap_quat if not dynamic else np.zeros((1, 4)), idx=idx,
            aux=np.array([0.0, float(x0[2])]), c=consts, dynamic=dynamic, xp=np.zeros(3),
            dp2=np.zeros(3))
        if dynamic:
            d.qvel[idx[I_MV]] = self._open_loop().disturbance(0.0)[0]
        else:
            d.mocap_quat[idx[I_MOCAP]] = hinge_quat_wxyz(0.0)
        mujoco.mj_forward(m, d)

    # ---------------------------------------------------------------- the loop interface
    def loop_code(self) -> Any:
        """The templates this plant adds to the closed loop (:class:`fadi_mj.kernel.PlantCode`)."""
        from ...kernel import PlantCode

        return PlantCode((mujoco_arm_read, mujoco_arm_step, mujoco_arm_extras), None)

    def loop_data(self) -> MujocoArmData:
        """MjData's arrays and the plant's own state (mount angle, current) the templates read
        and advance."""
        return self._data

    # ---------------------------------------------------------------- from Python
    @property
    def phi(self) -> float:
        """Mount angle [rad] (kinematic mount)."""
        return float(self._data.aux[0])

    @property
    def current(self) -> float:
        """Armature current I [A]."""
        return float(self._data.aux[1])

    def state(self) -> list[float]:
        """True (theta [rad], q_dot [rad/s], I [A])."""
        return [float(v) for v in self._open_loop().state()]

    def disturbance(self, t: float) -> list[float]:
        """The lumped disturbances d_i(t, x) the injections realize."""
        return self._open_loop().disturbance(t)

    def step(self, t: float, dt: float, v: float) -> None:
        """Advance by ``dt`` [s] with terminal voltage ``v`` [V] held (plus L_a d_3): the loop's
        own :func:`~fadi_mj.domains.arm.mujoco_loop.mujoco_arm_step`."""
        self._open_loop().step(t, dt, v)

    def _open_loop(self) -> Any:
        if getattr(self, "_standalone", None) is None:
            from ...plants.base import OpenLoop

            self._standalone = OpenLoop(self)
        return self._standalone

    def warnings(self) -> dict[str, int]:
        """MuJoCo's warning counters that are non-zero."""
        return mj_warnings(self.data)

    def instability(self) -> str | None:
        """MuJoCo's words where it found its state unstable (and reset it), else None
        (:func:`fadi_mj.plants.mujoco_common.instability`): the loop ends the run there."""
        return mj_instability(self.data)


def joint_quantities(p: ArmParameters, thetas: Sequence[float]) -> dict[str, np.ndarray]:
    """Compiled joint inertia [kg m^2], gravity torque [N m] at each angle and damping
    [N m s/rad] of the model built from ``p`` (for tests and ``compare``)."""
    model = compile_model(p)
    data = mujoco.MjData(model)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_forward(model, data)
    mujoco.mj_fullM(model, data, M)
    grav = []
    for th in thetas:
        data.qpos[:] = th
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        grav.append(float(data.qfrc_bias[0]))
    return {"inertia": M, "gravity": np.array(grav), "damping": np.array(model.dof_damping)}


def bare_step_time(p: ArmParameters, steps: int, dt: float = 1e-4) -> float:
    """Wall time [s] of ``steps`` calls of ``mj_step`` on the arm model from Python (the
    benchmark's reference), started from the home keyframe."""
    from ...plants.mujoco_common import bare_step_time as timed

    return timed(compile_model(p, dt=dt), steps)
