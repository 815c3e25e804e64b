"""A controller stepped from Python through the closed loop's own functions.

:class:`ControllerStepper` runs, for one :class:`~fadi_mj.core.adi.ADIController`, exactly the
functions the closed loop runs at a sample and after its row (:func:`fadi_mj.loops.\
control_sample`, the controller's step, :func:`fadi_mj.loops.control_observe`), from a module
of :func:`fadi_mj.kernel.controller_module`, compiled where numba is. There is no second
orchestration of a step: every discretization of the observers and the fast states, and the
``jacobian`` coupling, steps from Python as it steps in the loop, to the bit
(tests/test_stepper.py).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .loops import Constants, ControllerState


class ControllerStepper:
    """The Python-level step of ``ctrl``, in the closed loop's order.

    Parameters
    ----------
    ctrl : ADIController
        The controller; its state arrays (z, alpha, u, omega, the implicit observers'
        memory) and its results (e, dalpha, du, domega) are advanced in place.
    kernel_mode : {"auto", "python", "compiled"}
        As ``output.kernel``: compiled where numba is installed and can compile every
        function, never, or compiled or raise.

    Notes
    -----
    One sample is :meth:`evaluate` then :meth:`advance`, as in the loop. The implicit
    observers step at a sample, on the new measurement, over the step that just ended: the
    ``dt`` of the last :meth:`advance` (docs/ALGORITHM.md, "Discretization").
    """

    def __init__(self, ctrl: Any, kernel_mode: str = "auto") -> None:
        from .kernel import controller_module, work_arrays

        system = ctrl.system
        obs = ctrl.observers.discretization if ctrl.observers is not None else "none"
        self.lm = controller_module(system, obs, ctrl.discretization, ctrl.coupling)
        n, m = system.n, system.m
        W = work_arrays(n, m, ctrl.z_state.shape[0], system.chain_lengths[0])
        self.W = W._replace(e=ctrl.e, d_alpha=ctrl.dalpha_state, d_u=ctrl.du,
                            d_omega=ctrl.domega, jac=ctrl.J, jac_work=ctrl.CW)
        kern = system.kernel
        z1 = np.zeros(1)
        self.EX = Constants(np.array(kern.params if kern is not None else (0.0,), np.float64),
                            z1, z1, z1, z1)
        self.CS = ControllerState(ctrl.z_state, ctrl.alpha_state, ctrl.u_state,
                                  ctrl.omega_state, ctrl.observer_memory)
        self.P0 = ctrl.params
        self.updated = ctrl.applied == "updated"
        self.init_z = bool(getattr(ctrl, "init_z", False))
        pure, strict = kernel_mode == "python", kernel_mode == "compiled"
        self._evaluate = self.lm.function("python_evaluate", pure=pure, strict=strict)
        self._advance = self.lm.function("python_advance", pure=pure, strict=strict)
        self.samples = 0
        self.dt = 0.0

    def evaluate(self, xm: Sequence[float], yr: Any, dyr: Any) -> None:
        """The loop's :func:`~fadi_mj.loops.control_sample` at the measurement ``xm`` with the
        reference ``yr`` and its derivative ``dyr`` (one per output)."""
        W = self.W
        W.x_meas[:] = np.asarray(xm, dtype=np.float64)
        W.y_ref[:] = np.atleast_1d(np.asarray(yr, dtype=np.float64))
        W.dy_ref[:] = np.atleast_1d(np.asarray(dyr, dtype=np.float64))
        start = self.samples == 0 and self.init_z
        self._evaluate(self.P0, self.CS, W, self.EX, W.x_meas, self.dt, start, self.updated)
        self.samples += 1

    def advance(self, dt: float) -> None:
        """The loop's step of the fast states and the observers over ``dt`` [s] from the last
        :meth:`evaluate`'s sample."""
        self.dt = float(dt)
        self._advance(self.P0, self.CS, self.W, self.EX, self.W.x_meas, self.dt, self.updated)

    @property
    def compiled(self) -> bool:
        """Whether the steps run compiled."""
        return self._evaluate.compiled and self._advance.compiled
