"""The analytic plant: the true system (1) with its disturbances, integrated at a fixed step."""

from __future__ import annotations

import math
from collections import namedtuple
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..core.jit import Slot, template
from ..core.system import PureFeedbackSystem
from ..loops import dist, no_extras

# The slots of these templates (and the disturbances, fadi_mj.loops.dist): each generated
# module binds them to the true system's kernels and its chains.
plant_f = Slot("the true system's f_k(k, x, s, p)")
plant_cstart = plant_clen = Slot("the true system's chains: first channel and length of each")

#: The analytic plant's data in the loop: its state ``x`` (advanced in place), the constants
#: of its extra streams ``ec``, RK4's scratch, and ``fault`` = (channel, value) of the first
#: disturbance that became non-finite inside a step (channel -1: none).
AnalyticData = namedtuple("AnalyticData", ["x", "ec", "k1", "k2", "k3", "k4", "xs", "s", "dv",
                                           "fault"])


@template("plant_read")
def analytic_read(PL, x):
    """The true state."""
    for i in range(plant_cstart[-1] + plant_clen[-1]):
        x[i] = PL.x[i]


@template()
def analytic_slots(PL, xs, v):
    """The slots of f in the plant: x_{k+1}, and the input at the top of each chain."""
    for c in range(len(plant_cstart)):
        s0 = plant_cstart[c]
        n = plant_clen[c]
        for kk in range(n - 1):
            PL.s[s0 + kk] = xs[s0 + kk + 1]
        PL.s[s0 + n - 1] = v[c]


@template()
def analytic_rhs(PL, t, xs, v, EX, RS, out):
    """``dx/dt = f(x, v) + d(t, x)`` (eq. 1) at ``xs``, input ``v`` held."""
    analytic_slots(PL, xs, v)
    dist(t, xs, PL.dv, EX.cd, RS)
    for i in range(plant_cstart[-1] + plant_clen[-1]):
        if PL.fault[0] < 0.0 and not math.isfinite(PL.dv[i]):  # say which, and where
            PL.fault[0] = i
            PL.fault[1] = PL.dv[i]
        out[i] = plant_f(i, xs, PL.s, EX.pp) + PL.dv[i]


@template("plant_step")
def analytic_step(PL, t, dt, v, x, dv, EX, RS, W):
    """Advance from t to t + dt [s] by one classical RK4 step with the input held."""
    X = PL.x
    analytic_slots(PL, X, v)
    for i in range(plant_cstart[-1] + plant_clen[-1]):  # the loop evaluated d at (t, x): dv
        PL.k1[i] = plant_f(i, X, PL.s, EX.pp) + dv[i]
    analytic_stages(PL, t, dt, v, EX, RS)


@template("plant_step")
def analytic_step_observed(PL, t, dt, v, x, dv, EX, RS, W):
    """:func:`analytic_step` with RK4's first f taken from the loop: the observers' f at the
    sample with the input held (``W.f_obs``), which is the plant's f at its state when the
    controller's model is the plant's system (the same kernel, chains and constants) and the
    measurement has no noise (:func:`fadi_mj.kernel.build` binds it only then): the same
    numbers, bit for bit, with one evaluation of f fewer per step."""
    for i in range(plant_cstart[-1] + plant_clen[-1]):
        PL.k1[i] = W.f_obs[i] + dv[i]
    analytic_stages(PL, t, dt, v, EX, RS)


@template()
def analytic_stages(PL, t, dt, v, EX, RS):
    """RK4's stages 2-4 from ``PL.k1`` and the step's update of the state."""
    X = PL.x
    n = plant_cstart[-1] + plant_clen[-1]
    h2 = 0.5 * dt
    for i in range(n):
        PL.xs[i] = X[i] + h2 * PL.k1[i]
    analytic_rhs(PL, t + h2, PL.xs, v, EX, RS, PL.k2)
    for i in range(n):
        PL.xs[i] = X[i] + h2 * PL.k2[i]
    analytic_rhs(PL, t + h2, PL.xs, v, EX, RS, PL.k3)
    for i in range(n):
        PL.xs[i] = X[i] + dt * PL.k3[i]
    analytic_rhs(PL, t + dt, PL.xs, v, EX, RS, PL.k4)
    h6 = dt / 6.0
    for i in range(n):
        X[i] = X[i] + h6 * (PL.k1[i] + 2.0 * PL.k2[i] + 2.0 * PL.k3[i] + PL.k4[i])


class AnalyticPlant:
    """Integrates ``dx/dt = f(x, v) + d(t, x)`` with classical RK4, input ``v`` held over a step.

    Parameters
    ----------
    system : PureFeedbackSystem
        The plant's true model (its own object, separate from the controller's nominal one).
    disturbances : sequence
        True lumped disturbances d_i(t, x), one per channel, in the unit of dx_i/dt: parsed
        expressions (:class:`fadi_mj.expr.Expression`, compiled natively) or Python callables.
    x0 : sequence of float
        Initial true state x(0).
    noise : sequence, optional
        Measurement noise n_i(t, x) (expressions or callables): the controller sees x_i + n_i.
    noise_seed : int
        Seed of the random draws in the noise (``randn()``, ``rand()``).
    extras : (labels, template, constants), optional
        Plant-specific streams: ``labels`` maps a name to its column labels, ``template``
        (:func:`fadi_mj.core.jit.template` bound as ``plant_extras``) writes them into a row,
        reading ``constants`` (the arm's pose and motor: :func:`fadi_mj.domains.arm.model.\
arm_analytic_extras`).

    Notes
    -----
    The loop interface (:class:`fadi_mj.plants.base.Plant`): :meth:`loop_code` names the
    templates, :meth:`loop_data` the arrays they advance; the state lives in :attr:`x`.
    """

    name = "analytic"
    #: Takes each step's dt as given (:class:`fadi_mj.plants.base.Plant`).
    dt = None

    def __init__(
        self,
        system: PureFeedbackSystem,
        disturbances: Sequence[Any],
        x0: Sequence[float],
        noise: Sequence[Any] | None = None,
        extras: tuple[dict[str, tuple[str, ...]], Callable[..., Any], Sequence[float]]
        | None = None,
        noise_seed: int = 0,
    ) -> None:
        n = system.n
        if len(disturbances) != n:
            raise ValueError(f"need {n} disturbances, got {len(disturbances)}")
        if len(x0) != n:
            raise ValueError(f"x0 needs {n} entries, got {len(x0)}")
        if noise is not None and len(noise) != n:
            raise ValueError(f"need {n} noise functions, got {len(noise)}")
        self.system = system
        self.disturbances = tuple(disturbances)
        self.noise = tuple(noise) if noise is not None else None
        self.noise_seed = noise_seed
        self.x = np.array([float(v) for v in x0], dtype=np.float64)
        labels, self._extras_template, consts = extras or ({}, no_extras, ())
        self.extra_labels = dict(labels)
        z = np.zeros
        self.m = system.m
        self._data = AnalyticData(self.x, np.array(consts or [0.0], dtype=np.float64), z(n), z(n),
                                  z(n), z(n), z(n), z(n), z(n), np.array([-1.0, 0.0]))
        self._standalone: Any = None

    # ---------------------------------------------------------------- the loop interface
    def loop_code(self) -> Any:
        """The templates this plant adds to the closed loop (:class:`fadi_mj.kernel.PlantCode`)."""
        from ..kernel import PlantCode

        return PlantCode((analytic_read, analytic_slots, analytic_rhs, analytic_stages,
                          analytic_step, self._extras_template),
                         self.system, observed_step=analytic_step_observed, own_memory=True)

    def loop_data(self) -> AnalyticData:
        """The arrays the templates read and advance (the state :attr:`x` among them)."""
        return self._data

    # ---------------------------------------------------------------- from Python
    def state(self) -> list[float]:
        """True state x."""
        return [float(v) for v in self.x]

    def disturbance(self, t: float) -> list[float]:
        """True d_i(t, x) at the current state."""
        return self._open_loop().disturbance(t)

    def step(self, t: float, dt: float, v: float | Sequence[float]) -> None:
        """Advance from t to t + dt [s] by one RK4 step with input v held (one value per
        input; the loop's own :func:`analytic_step`)."""
        self._open_loop().step(t, dt, v)

    def _open_loop(self) -> Any:
        if self._standalone is None:
            from .base import OpenLoop

            self._standalone = OpenLoop(self)
        return self._standalone
