"""Pure-feedback systems (eq. 1): the functions f_i, control directions and the saturation level."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .jit import kernel

#: Signature shared by every channel function: ``f(i, x, s) -> float``.
#: ``i`` is the 0-based channel, ``x`` the full state (only ``x[0..i]`` is read) and ``s`` the
#: value in the (i+1)-th slot: ``x[i+1]`` for ``i < n-1``, the input for ``i = n-1``.
ChannelFunction = Callable[[int, Sequence[float], float], float]

#: A time and state function ``g(t, x) -> float``: disturbances and measurement noise.
TimeStateFunction = Callable[[float, Sequence[float]], float]


@kernel
def sat(s: float, M: float) -> float:
    """Saturation of eq. (2): ``sign(s) * min(M, |s|)``."""
    if s > M:
        return M
    if s < -M:
        return -M
    return s


@dataclass(frozen=True)
class SystemKernel:
    """How the compiled loop evaluates a system's f_i: its kernels, by reference.

    ``f(k, x, s, p) -> float`` is f of 0-based channel ``k`` at state ``x`` with the slot
    values ``s`` (one per channel: ``s[k]`` is what channel k's last argument holds), reading
    its constants from the array ``p`` (``params``). ``dfds(k, x, s, p)`` is its derivative
    with respect to the slot ``s[k]`` (what an implicit step of the controller needs) and
    ``dfdsj(k, j, x, s, p)`` with respect to ``s[j]`` (the ``jacobian`` coupling); where
    either is None the loop takes central differences of f. Each is a kernel
    (:func:`fadi_mj.core.jit.kernel`) that its module's import makes (a built-in domain's, a
    system given by expressions: generated code); a generated loop module imports it by its
    module and name.
    """

    f: Callable[..., float]
    params: tuple[float, ...]
    dfds: Callable[..., float] | None = None
    dfdsj: Callable[..., float] | None = None
    cacheable: bool = True

    def functions(self) -> tuple[Any, ...]:
        """(f, dfds, dfdsj): two kernels with the same functions compute the same f."""
        return (self.f, self.dfds, self.dfdsj)


@dataclass(frozen=True)
class PureFeedbackSystem:
    """An n-th order pure-feedback system, eq. (1)::

        dx_i/dt = f_i(x_1..x_i, x_{i+1}) + d_i,    i = 1..n-1
        dx_n/dt = f_n(x_1..x_n, sat(u)) + d_n,     y = x_1

    or m such chains side by side (``chains``; docs/MIMO.md): chain c holds the channels
    ``cstart[c] .. cstart[c] + chains[c] - 1``, its top channel's slot is the input u_c and
    its first state the output y_c. A channel's f may read every state and every slot (the
    chains are coupled through f); the single-input system is the case m = 1.

    Parameters
    ----------
    n : int
        System order, n >= 1.
    f : ChannelFunction
        ``f(i, x, s)`` returns f_{i+1} (0-based ``i``) with ``s`` in its last slot.
    sigma : tuple of int
        Control directions sign(df_i/dx_{i+1}) and sign(df_n/du) (Assumption 2), each +1 or -1
        (per channel: the sign of df_k with respect to its own slot).
    M : float or tuple of float
        Saturation level of the input (eq. 2), in the input's unit; one per input for m > 1.
    state_labels, state_units : tuple of str
        Names and SI units of x_1..x_n, for results and recordings.
    input_label, input_unit : str or tuple of str
        Name and unit of u (one each per input for m > 1).
    name : str
        Short identifier.
    kernel : SystemKernel, optional
        The same f as a kernel of the compiled loop. ``None`` (a system given only as a
        Python function): the loop compiles ``f`` itself where numba can, and otherwise runs
        uncompiled (the run's meta says why).
    chains : tuple of int
        Lengths of the chains, in the order of the state (empty: one chain of n). They sum to
        n; every chain has its own input and output.
    """

    n: int
    f: ChannelFunction
    sigma: tuple[int, ...]
    M: float | tuple[float, ...]
    state_labels: tuple[str, ...]
    state_units: tuple[str, ...]
    input_label: str | tuple[str, ...] = "u"
    input_unit: str | tuple[str, ...] = "1"
    name: str = "system"
    kernel: SystemKernel | None = None
    chains: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.n, int) or self.n < 1:
            raise ValueError(f"n: the system order must be an integer >= 1, got {self.n!r}")
        if len(self.sigma) != self.n or any(s not in (1, -1) for s in self.sigma):
            raise ValueError(f"sigma: must hold {self.n} entries of +1 or -1, got "
                             f"{self.sigma!r}")
        lengths = self.chain_lengths
        if sum(lengths) != self.n or any(not isinstance(c, int) or c < 1 for c in lengths):
            raise ValueError(f"chains: lengths >= 1 summing to n = {self.n}, got "
                             f"{list(self.chains)!r}")
        m = len(lengths)
        for what, seq in (("M", self.M), ("input_label", self.input_label),
                          ("input_unit", self.input_unit)):
            if m > 1 and (not isinstance(seq, tuple) or len(seq) != m):
                raise ValueError(f"{what}: one entry per input ({m}), got {seq!r}")
        for j, Mj in enumerate(self.limits):
            if not (math.isfinite(Mj) and Mj > 0):
                where = "M" if m == 1 else f"M[{j}]"
                raise ValueError(f"{where}: saturation level must be finite and > 0, got "
                                 f"{Mj:g}")
        for what, seq in (("state_labels", self.state_labels), ("state_units", self.state_units)):
            if len(seq) != self.n:
                raise ValueError(f"{what}: must have {self.n} entries, got {len(seq)}")
        twice = sorted({v for v in self.state_labels if self.state_labels.count(v) > 1})
        if twice:  # the results' columns are named by them: each must be its own
            raise ValueError(f"state_labels: each must be distinct, {twice[0]!r} is given "
                             f"{self.state_labels.count(twice[0])} times")

    # ------------------------------------------------------------- the chains
    @property
    def chain_lengths(self) -> tuple[int, ...]:
        """Length of every chain ((n,) for a single-input system)."""
        return tuple(self.chains) or (self.n,)

    @property
    def m(self) -> int:
        """Number of inputs (= chains = outputs)."""
        return len(self.chain_lengths)

    @property
    def cstart(self) -> tuple[int, ...]:
        """First channel (0-based) of every chain."""
        out, s = [], 0
        for c in self.chain_lengths:
            out.append(s)
            s += c
        return tuple(out)

    @property
    def limits(self) -> tuple[float, ...]:
        """The saturation level of every input."""
        return tuple(float(v) for v in self.M) if isinstance(self.M, tuple) else (
            float(self.M),)

    @property
    def input_labels(self) -> tuple[str, ...]:
        """The name of every input."""
        lab = self.input_label
        return tuple(lab) if isinstance(lab, tuple) else (lab,)

    @property
    def input_units(self) -> tuple[str, ...]:
        """The unit of every input."""
        u = self.input_unit
        return tuple(u) if isinstance(u, tuple) else (u,)

    def tops(self) -> tuple[int, ...]:
        """The top channel (whose slot is the input) of every chain."""
        return tuple(s + c - 1 for s, c in zip(self.cstart, self.chain_lengths, strict=True))

    def slots(self, x: Sequence[float], v: float | Sequence[float]) -> list[float]:
        """The slot values of every channel: x_{k+1} below the top of a chain, the input at
        its top."""
        vv = [float(e) for e in np.atleast_1d(np.asarray(v, dtype=np.float64))]
        tops = self.tops()
        s = [float(x[k + 1]) if k not in tops else 0.0 for k in range(self.n)]
        for c, k in enumerate(tops):
            s[k] = vv[c]
        return s

    def rhs(self, x: Sequence[float], v: float | Sequence[float]) -> list[float]:
        """Nominal right-hand side f(x, v) of eq. (3), with ``v`` the input actually applied
        (one per input)."""
        f = self.f
        s = self.slots(x, v)
        return [f(i, x, s[i]) for i in range(self.n)]


def kernel_channel_function(fk: Callable[..., float], params: Sequence[float], n: int
                            ) -> ChannelFunction:
    """The Python ``f(i, x, s)`` of a system given by a kernel ``fk(k, x, s, p)`` (slot values
    one per channel): the same numbers, for the Python-level API.

    Slot i holds ``s``; the other slots hold the states they stand for, x_{k+1} (what the
    loop puts there in the ``measured`` reading), which is what a channel of a coupled
    multi-input system reads from the other chains' slots.
    """
    p = np.asarray(params, dtype=np.float64)

    def f(i: int, x: Sequence[float], s: float) -> float:
        xa = np.asarray(x, dtype=np.float64)
        slots = np.zeros(n)
        slots[:n - 1] = xa[1:n]
        slots[i] = s
        return float(fk(i, xa, slots, p))

    return f
