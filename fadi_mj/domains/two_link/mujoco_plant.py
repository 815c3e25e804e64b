"""The two-link arm on MuJoCo physics, with both motors' electrical ODEs in the loop.

MuJoCo plant code: with :mod:`fadi_mj.plants.mujoco_common`, where the package imports
``mujoco``. :class:`MujocoTwoLinkPlant` steps ``models/two_link_arm.xml`` from Python
(:meth:`~MujocoTwoLinkPlant.step`) and offers the templates of
:mod:`fadi_mj.domains.two_link.mujoco_loop` to the compiled loop (:meth:`loop_code`,
:meth:`loop_data`); both take the same arithmetic.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from ... import data, expr
from ...plants.mujoco_common import INTEGRATORS, compile_spec, entry_points, find, load_spec
from ...plants.mujoco_common import instability as mj_instability
from ...plants.mujoco_common import warnings as mj_warnings
from .model import TWO_LINK_EXTRA_LABELS, TwoLinkParameters
from .mujoco_loop import (
    C_A1,
    C_A2,
    C_A3,
    C_DECAY,
    C_E1,
    C_E2,
    C_JA1,
    C_JA2,
    C_K1,
    C_K2,
    C_L,
    C_MEAN,
    C_R,
    I_ACT1,
    I_ACT2,
    I_LINK1,
    I_LINK2,
    I_PAYLOAD,
    I_Q1,
    I_Q2,
    I_V1,
    I_V2,
    N_CONSTS,
    MujocoTwoLinkData,
    mujoco_two_link_extras,
    mujoco_two_link_read,
    mujoco_two_link_step,
)

#: The shipped model.
MODEL_PATH = data.model("two_link_arm.xml")
#: What the plant needs of an MJCF file, by name.
NEEDS = ("bodies 'link1', 'link2' and 'payload', the hinge joints 'shoulder' and 'elbow' and "
         "the actuators 'motor1' and 'motor2' on them")
#: The bodies whose world poses :meth:`MujocoTwoLinkPlant.poses` gives.
BODIES = ("link1", "link2", "payload")


def compile_model(path: Path | str | None = None, dt: float = 1e-4,
                  integrator: str = "rk4", params: TwoLinkParameters | None = None
                  ) -> mujoco.MjModel:
    """The two-link arm's MJCF (default: the shipped one) compiled with the given timestep [s]
    and integrator; a one-line :class:`~fadi_mj.plants.mujoco_common.ModelError` where it
    lacks an element the plant needs.

    With ``params`` the mechanics are set from them before compiling (the links' and the
    payload's masses, centres and inertias, the link lengths, armatures, damping and gears),
    so that a scenario's ``plant.constants`` (a heavier payload) is the physics MuJoCo steps;
    without, the file's own numbers (the shipped file holds the defaults').
    """
    path = Path(path) if path else MODEL_PATH
    spec = load_spec(path)
    el = {}
    for kind, names in (("body", BODIES), ("joint", ("shoulder", "elbow")),
                        ("actuator", ("motor1", "motor2"))):
        for name in names:
            el[name] = find(spec, kind, name, path, NEEDS)
    if params is not None:
        p = params
        ip = p.payload_inertia()
        for name, mass, com, inertia in (("link1", p.m1, p.lc1, p.I1), ("link2", p.m2, p.lc2,
                                                                        p.I2)):
            b = el[name]
            b.mass = mass
            b.ipos = [0.0, 0.0, -com]
            b.inertia = [inertia, inertia, 1e-7]
            b.iquat = [1.0, 0.0, 0.0, 0.0]
            b.explicitinertial = True
        el["link2"].pos = [0.0, 0.0, -p.l1]
        el["payload"].pos = [0.0, 0.0, -p.l2]
        el["payload"].mass = p.mp
        el["payload"].inertia = [ip, ip, ip]
        el["payload"].explicitinertial = True
        ja1, ja2 = p.armatures()
        k1, k2 = p.torque_gains()
        for j, arm, damp in (("shoulder", ja1, p.B1), ("elbow", ja2, p.B2)):
            el[j].armature = arm
            el[j].damping = [damp, 0.0, 0.0]  # MuJoCo 4: [linear, quadratic, cubic]
        el["motor1"].gear[0] = k1
        el["motor2"].gear[0] = k2
        spec.option.gravity = [0.0, 0.0, -p.G]
    return compile_spec(spec, path, dt, integrator)


class MujocoTwoLinkPlant:
    """The two-link arm stepped by MuJoCo, the two motor currents by exact steps in Python.

    State x = (q1, w1, i1, q2, w2, i2): joint angles [rad] and rates [rad/s] from MuJoCo,
    motor currents [A] from the plant.

    Parameters
    ----------
    p : TwoLinkParameters, optional
        The motors' electrical constants (R, L, back-EMF N k_b, torque N k_t for the extras)
        and M(q)'s constants (for the disturbance torques M(q) d). The mechanics are the MJCF
        file's (the shipped file holds the defaults' numbers).
    x0 : sequence of 6, optional
        Initial state (default: the ``home`` keyframe, zero currents).
    disturbances : sequence of 6, optional
        d_k(t, x) per channel (expressions or callables; default zero) for the loop path
        (:meth:`loop_code`): d_q [rad/s] as rate offsets of the angles, d_w [rad/s^2] as the
        joint torques M(q) d_w, d_i [A/s] as the terminal voltages L d_i.
    dt : float
        Timestep [s] (MuJoCo's ``opt.timestep``; :meth:`step` sets it to its ``dt``).
    integrator : str
        MuJoCo integrator: ``euler``, ``implicitfast`` or ``rk4`` (the default and the file's).
    model_path : Path, optional
        MJCF file (default ``models/two_link_arm.xml``).
    noise : sequence, optional
        Measurement noise per state (the loop's).
    noise_seed : int
        Seed of the noise's random draws.
    apply : bool
        Set the model's mechanics from ``p`` (:func:`compile_model`), so that MuJoCo steps the
        arm ``p`` describes; False keeps the file's.

    Notes
    -----
    One step, with V_j held: ``L di_j/dt + R i_j + N_j k_b w_j = V_j`` is solved exactly for
    w_j held at its start value, ``i_j(dt) = i_inf + (i_j - i_inf) exp(-R dt / L)``, and
    actuator j applies N_j k_t times the step's mean current,
    ``i_inf + (i_j - i_inf) (1 - exp(-R dt/L)) / (R dt/L)``; then ``mj_step``.
    """

    name = "mujoco"
    extra_labels = TWO_LINK_EXTRA_LABELS
    m = 2  # inputs

    def __init__(self, p: TwoLinkParameters | None = None, x0: Sequence[float] | None = None,
                 disturbances: Sequence[Any] | None = None, dt: float = 1e-4,
                 integrator: str = "rk4", model_path: Path | str | None = None,
                 noise: Sequence[Any] | None = None, noise_seed: int = 0,
                 apply: bool = False) -> None:
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {tuple(INTEGRATORS)}, got {integrator!r}")
        self.p = p if p is not None else TwoLinkParameters()
        if disturbances is None:
            disturbances = tuple(expr.parse(0) for _ in range(6))
        if len(disturbances) != 6:
            raise ValueError("the two-link arm has six states and six disturbances")
        self.disturbances = tuple(disturbances)
        self.noise = tuple(noise) if noise is not None else None
        self.noise_seed = noise_seed
        self.model = compile_model(model_path, dt, integrator, self.p if apply else None)
        self.data = mujoco.MjData(self.model)
        m, d = self.model, self.data
        idx = np.zeros(9, dtype=np.int64)
        idx[I_Q1] = m.joint("shoulder").qposadr[0]
        idx[I_Q2] = m.joint("elbow").qposadr[0]
        idx[I_V1] = m.joint("shoulder").dofadr[0]
        idx[I_V2] = m.joint("elbow").dofadr[0]
        idx[I_ACT1] = m.actuator("motor1").id
        idx[I_ACT2] = m.actuator("motor2").id
        idx[I_LINK1] = m.body("link1").id
        idx[I_LINK2] = m.body("link2").id
        idx[I_PAYLOAD] = m.body("payload").id
        self._c = np.zeros(N_CONSTS)
        self._set_step(dt)
        step, kin = entry_points()
        self._data = MujocoTwoLinkData(
            mp=m._address, dp=d._address, fn_step=step, fn_kin=kin, qpos=d.qpos, qvel=d.qvel,
            ctrl=d.ctrl, qfrc=d.qfrc_applied, xpos=d.xpos, xquat=d.xquat, idx=idx,
            aux=np.zeros(2), c=self._c, xp=np.zeros(6), dp2=np.zeros(6))
        self._standalone: Any = None
        self.reset(x0)

    @property
    def dt(self) -> float:
        """The step [s] the model and the currents' constants are built for."""
        return self._dt

    def _set_step(self, dt: float) -> None:
        """MuJoCo's timestep and the current's step constants for ``dt`` [s]."""
        p = self.p
        self.model.opt.timestep = dt
        self._dt = dt
        r = p.R_a * dt / p.L_a
        decay = math.exp(-r)
        a1, a2, a3 = p.inertia_constants()
        ja1, ja2 = p.armatures()
        (k1, k2), (e1, e2) = p.torque_gains(), p.emf_gains()
        c = self._c
        c[[C_R, C_L, C_E1, C_E2, C_K1, C_K2, C_DECAY, C_MEAN, C_A1, C_A2, C_A3, C_JA1,
           C_JA2]] = (p.R_a, p.L_a, e1, e2, k1, k2, decay, (1.0 - decay) / r, a1, a2, a3,
                      ja1, ja2)

    # ---------------------------------------------------------------- from Python
    def reset(self, x0: Sequence[float] | None = None) -> None:
        """Back to the ``home`` keyframe, or to the state ``x0`` (six entries)."""
        m, d, idx = self.model, self.data, self._data.idx
        if m.nkey:
            mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
        else:
            mujoco.mj_resetData(m, d)
        self._data.aux[:] = 0.0
        if x0 is not None:
            if len(x0) != 6:
                raise ValueError(f"x0 needs 6 entries, got {len(x0)}")
            d.qpos[idx[I_Q1]], d.qvel[idx[I_V1]], self._data.aux[0] = (float(v) for v in x0[:3])
            d.qpos[idx[I_Q2]], d.qvel[idx[I_V2]], self._data.aux[1] = (float(v) for v in x0[3:])
        mujoco.mj_forward(m, d)

    def state(self) -> np.ndarray:
        """The true state (q1, w1, i1, q2, w2, i2)."""
        d, idx, aux = self.data, self._data.idx, self._data.aux
        return np.array([d.qpos[idx[I_Q1]], d.qvel[idx[I_V1]], aux[0],
                         d.qpos[idx[I_Q2]], d.qvel[idx[I_V2]], aux[1]])

    def step(self, V1: float, V2: float, dt: float | None = None) -> None:
        """Advance by ``dt`` [s] (default: the model's step) with the terminal voltages V1, V2
        [V] held, no disturbances: the currents exactly for the rates held, MuJoCo's step with
        the actuators given the step's mean currents (the loop's template does the same)."""
        if dt is not None and dt != self._dt:
            self._set_step(float(dt))
        m, d, c, idx, aux = self.model, self.data, self._c, self._data.idx, self._data.aux
        for j, (V, dof, act) in enumerate(((V1, idx[I_V1], idx[I_ACT1]),
                                           (V2, idx[I_V2], idx[I_ACT2]))):
            i_inf = (float(V) - c[C_E1 + j] * d.qvel[dof]) / c[C_R]
            i0 = aux[j]
            d.ctrl[act] = i_inf + (i0 - i_inf) * c[C_MEAN]
            aux[j] = i_inf + (i0 - i_inf) * c[C_DECAY]
        d.qfrc_applied[:] = 0.0
        mujoco.mj_step(m, d)
        mujoco.mj_kinematics(m, d)

    def poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """World pose of each of :data:`BODIES`: (position [m], quaternion w first)."""
        d = self.data
        return {b: (d.xpos[self.model.body(b).id].copy(), d.xquat[self.model.body(b).id].copy())
                for b in BODIES}

    def warnings(self) -> dict[str, int]:
        """MuJoCo's warning counters that are non-zero."""
        return mj_warnings(self.data)

    def instability(self) -> str | None:
        """MuJoCo's words where it found its state unstable (and reset it), else None
        (:func:`fadi_mj.plants.mujoco_common.instability`): the loop ends the run there."""
        return mj_instability(self.data)

    # ---------------------------------------------------------------- the loop interface
    def loop_code(self) -> Any:
        """The templates this plant adds to the closed loop (:class:`fadi_mj.kernel.PlantCode`)."""
        from ...kernel import PlantCode

        return PlantCode((mujoco_two_link_read, mujoco_two_link_step, mujoco_two_link_extras),
                         None)

    def loop_data(self) -> MujocoTwoLinkData:
        """MjData's arrays and the currents the templates read and advance. The templates step
        by the model's timestep: a loop of another ``dt`` is refused
        (:func:`fadi_mj.plants.base.check_step`)."""
        return self._data

    def open_loop(self) -> Any:
        """This plant driven through the loop's own templates (with its disturbances):
        :class:`fadi_mj.plants.base.OpenLoop`, whose ``step(t, dt, (V1, V2))`` runs
        :func:`~fadi_mj.domains.two_link.mujoco_loop.mujoco_two_link_step`."""
        if self._standalone is None:
            from ...plants.base import OpenLoop

            self._standalone = OpenLoop(self)
        return self._standalone
