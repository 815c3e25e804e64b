"""The interface every plant offers to the closed loop, and open-loop stepping from Python."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np

from ..core import jit


class Plant(Protocol):
    """A plant the closed loop (:mod:`fadi_mj.kernel`, :mod:`fadi_mj.loops`) can drive.

    Attributes
    ----------
    name : str
        ``analytic`` or ``mujoco``.
    extra_labels : dict
        Name -> column labels of the plant-specific streams (pose, motor).
    disturbances : tuple
        The true lumped disturbances d_i(t, x), one per channel (expressions or callables).
    noise : tuple or None
        Measurement noise n_i(t, x) per channel.
    noise_seed : int
        Seed of the noise's random draws.
    dt : float or None
        The step [s] the plant was built for (a MuJoCo model's ``opt.timestep``, and the
        constants of the exact current step): the loop refuses another
        (:func:`check_step`). None where the plant takes each step's dt as given (the
        analytic plant's RK4).

    Methods
    -------
    loop_code()
        A :class:`fadi_mj.kernel.PlantCode`: the templates bound as ``plant_read(PL, x)``,
        ``plant_step(PL, t, dt, v, x, dv, EX, RS, W)`` and ``plant_extras(PL, out, j, col, t,
        x, v, dv)``, and the true system ``plant_f`` (None where the plant is its own physics).
    loop_data()
        The namedtuple ``PL`` of arrays and numbers those templates read and advance: the
        plant's state lives there (no copy in and out).
    state()
        The true state x, for Python.
    """

    name: str
    extra_labels: dict[str, tuple[str, ...]]
    disturbances: tuple[Any, ...]
    noise: tuple[Any, ...] | None
    noise_seed: int
    dt: float | None

    def loop_code(self) -> Any: ...

    def loop_data(self) -> Any: ...

    def state(self) -> list[float]: ...


def check_step(plant: Plant, dt: float) -> None:
    """Raise ValueError where ``plant`` was built for another step than ``dt`` [s]: its
    templates step by their own (MuJoCo's ``opt.timestep``), so a loop stepping time by
    another dt would be wrong without a word."""
    own = getattr(plant, "dt", None)
    if own is not None and float(own) != float(dt):
        raise ValueError(f"the {plant.name} plant was built for a step of {float(own):g} s, "
                         f"not the loop's {float(dt):g} s: build it with the loop's plant.dt")


class OpenLoop:
    """Steps one plant from Python with the loop's own templates (compiled where numba is):
    the open-loop tests and tools drive a plant through exactly what the closed loop runs."""

    def __init__(self, plant: Plant) -> None:
        from ..expr_runtime import random_state
        from ..kernel import Functions, build, work_arrays
        from ..loops import Constants, Fx

        code = plant.loop_code()
        n = len(plant.disturbances)
        m = getattr(plant, "m", 1)
        self.lm = build(None, code, Functions(plant.disturbances, (), None), with_loop=False)
        self.plant = plant
        pp = code.system.kernel.params if code.system is not None and \
            code.system.kernel is not None else (0.0,)
        cd = self.lm.constants["cd"]
        self.EX = Constants(np.zeros(1), np.array(pp, dtype=np.float64),
                            Fx(self.lm.get("dist", pure=not jit.available()), cd), np.zeros(1),
                            np.zeros(1))
        self.RS = random_state(None)
        self.W = work_arrays(n, m)
        self._step = self.lm.function("plant_step")
        self._read = self.lm.function("plant_read")
        self._dist = self.lm.function("dist")

    def state(self) -> np.ndarray:
        x = np.zeros(self.W.x.shape[0])
        self._read(self.plant.loop_data(), x)
        return x

    def disturbance(self, t: float) -> list[float]:
        x = self.state()
        dv = np.zeros(x.shape[0])
        self._dist(float(t), x, dv, self.EX.cd.c, self.RS)
        return [float(v) for v in dv]

    def step(self, t: float, dt: float, v: float | Sequence[float]) -> None:
        check_step(self.plant, dt)
        x = self.state()
        dv = np.array(self.disturbance(t))
        vv = np.atleast_1d(np.asarray(v, dtype=np.float64))
        args = [self.plant.loop_data(), float(t), float(dt), vv, x, dv, self.EX, self.RS,
                self.W]
        self._step.prepare(*args)
        if not self._step.compiled and jit.is_kernel(self.EX.cd.f):  # fell back: a user's d
            self.EX = self.EX._replace(cd=self.EX.cd._replace(f=self.lm.get("dist", True)))
            args[6] = self.EX
        self._step(*args)
