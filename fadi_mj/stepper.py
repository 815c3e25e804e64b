"""A controller stepped from Python through the closed loop's own functions.

:class:`ControllerStepper` runs, for one controller part (:mod:`fadi_mj.parts`; the ADI
controller's is :class:`fadi_mj.controllers.adi.AdiPart`), exactly the functions the closed
loop runs at a sample and over a step (``ctrl_sample``, ``ctrl_advance``), from a module of
:func:`fadi_mj.kernel.controller_module`, compiled where numba is. There is no second
orchestration of a step: every discretization of the observers and the fast states, and the
``jacobian`` coupling, steps from Python as it steps in the loop, to the bit
(tests/test_stepper.py).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .loops import Constants


class ControllerStepper:
    """The Python-level step of ``ctrl``, in the closed loop's order.

    Parameters
    ----------
    ctrl : ADIController or a controller part
        The controller; its state arrays (for ADI: z, alpha, u, omega, the implicit
        observers' memory, and its results e, dalpha, du, domega) are advanced in place.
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
        from .controllers import part_of
        from .kernel import controller_module, work_arrays

        part = part_of(ctrl)
        system = part.system
        code = part.loop_code()
        self.lm = controller_module(code, system.n, system.m)
        self.W = work_arrays(system.n, system.m)
        kern = code.model.kernel if code.model is not None else None
        z1 = np.zeros(1)
        self.EX = Constants(np.array(kern.params if kern is not None else (0.0,), np.float64),
                            z1, z1, z1, z1)
        self.CP, self.CS, self.CW = part.loop_args()
        self.updated = bool(part.updated)
        pure, strict = kernel_mode == "python", kernel_mode == "compiled"
        self._evaluate = self.lm.function("ctrl_sample", pure=pure, strict=strict)
        self._advance = self.lm.function("ctrl_advance", pure=pure, strict=strict)
        self.samples = 0
        self.dt = 0.0

    def evaluate(self, xm: Sequence[float], yr: Any, dyr: Any) -> None:
        """The loop's ``ctrl_sample`` at the measurement ``xm`` with the reference ``yr`` and
        its derivative ``dyr`` (one per output)."""
        W = self.W
        W.x_meas[:] = np.asarray(xm, dtype=np.float64)
        W.y_ref[:] = np.atleast_1d(np.asarray(yr, dtype=np.float64))
        W.dy_ref[:] = np.atleast_1d(np.asarray(dyr, dtype=np.float64))
        self._evaluate(self.CP, self.CS, self.CW, W, self.EX, W.x_meas, self.dt,
                       self.samples == 0, self.updated)
        self.samples += 1

    def advance(self, dt: float) -> None:
        """The loop's ``ctrl_advance`` over ``dt`` [s] from the last :meth:`evaluate`'s
        sample."""
        self.dt = float(dt)
        self._advance(self.CP, self.CS, self.CW, self.W, self.EX, self.W.x_meas, self.dt,
                      self.updated)

    @property
    def applied(self) -> np.ndarray:
        """The input the plant would hold (``W.u_applied``), after :meth:`evaluate` (or,
        ``updated``, after :meth:`advance`)."""
        return self.W.u_applied

    @property
    def compiled(self) -> bool:
        """Whether the steps run compiled."""
        return self._evaluate.compiled and self._advance.compiled
