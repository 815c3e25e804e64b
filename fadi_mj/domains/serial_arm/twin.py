"""The serial arm's analytic twin: the project's own recursive dynamics of the MJCF's tree,
integrated by RK4 with the motors coupled as the MuJoCo plant couples them (the templates of
:mod:`fadi_mj.domains.serial_arm.loop`). numpy only: the tree comes from
:func:`fadi_mj.domains.serial_arm.mujoco_plant.read_tree`."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ...core.rigid_kernels import step_scratch, tree_scratch
from .loop import TwinData, serial_twin_extras, serial_twin_read, serial_twin_step
from .model import Motor, arm_constants, extra_labels


def step_constants(motors: tuple[Motor, ...], dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Each current's decay exp(-R dt/L) over a step [s] and its mean (1 - decay)/(R dt/L)."""
    r = np.array([m.R * dt / m.L for m in motors])
    decay = np.exp(-r)
    return decay, (1.0 - decay) / r


class TwinPlant:
    """The analytic twin of :class:`~fadi_mj.domains.serial_arm.mujoco_plant.\
MujocoSerialPlant`: the same motors, torques and disturbances, its mechanics by
    :func:`fadi_mj.core.rigid_kernels.tree_rk4_step` instead of ``mj_step``.

    Parameters
    ----------
    tree : fadi_mj.core.rigid.Tree
        The plant's tree (its damping the MJCF's own; the table's is added by the kernels).
    motors : tuple of Motor
    x0 : sequence of 3n
        Initial state (q_j, w_j, i_j).
    disturbances : sequence of 3n
        As the MuJoCo plant's.
    dt : float
        Step [s]: the currents' step constants are built for it (a loop of another dt is
        refused).
    tool : (int, sequence of 3)
        The body (0-based) and the point in its frame [m] whose world position the ``pose``
        stream gives.
    noise, noise_seed
        The loop's measurement noise.
    """

    name = "analytic"

    def __init__(self, tree: Any, motors: tuple[Motor, ...], x0: Sequence[float],
                 disturbances: Sequence[Any], dt: float, tool: tuple[int, Sequence[float]],
                 noise: Sequence[Any] | None = None, noise_seed: int = 0) -> None:
        n = tree.n
        if len(x0) != 3 * n:
            raise ValueError(f"x0 needs {3 * n} entries, got {len(x0)}")
        self.m = n
        self.dt = dt
        self.extra_labels = extra_labels(n)
        self.disturbances = tuple(disturbances)
        self.noise = tuple(noise) if noise is not None else None
        self.noise_seed = noise_seed
        decay, mean = step_constants(motors, dt)
        x = np.asarray(x0, dtype=np.float64)
        self._data = TwinData(
            p=arm_constants(tree, motors, np.ones(n)), q=x[0::3].copy(), qd=x[1::3].copy(),
            aux=x[2::3].copy(), tau=np.zeros(n), K=tree_scratch(n), S=step_scratch(n),
            H=np.zeros((n, n)), decay=decay, mean=mean, xp=np.zeros(3 * n),
            dp2=np.zeros(3 * n), tool=np.array(tool[1], dtype=np.float64),
            tb=np.array([tool[0]], dtype=np.int64), pt=np.zeros(3))
        self._standalone: Any = None

    def state(self) -> np.ndarray:
        """The true state (q_j, w_j, i_j)."""
        D = self._data
        x = np.zeros(3 * D.q.shape[0])
        x[0::3], x[1::3], x[2::3] = D.q, D.qd, D.aux
        return x

    def loop_code(self) -> Any:
        """The templates this plant adds to the closed loop."""
        from ...kernel import PlantCode

        return PlantCode((serial_twin_read, serial_twin_step, serial_twin_extras), None,
                         own_memory=True)

    def loop_data(self) -> TwinData:
        """The arrays the templates read and advance."""
        return self._data

    def open_loop(self) -> Any:
        """This plant driven through the loop's own templates."""
        if self._standalone is None:
            from ...plants.base import OpenLoop

            self._standalone = OpenLoop(self)
        return self._standalone
