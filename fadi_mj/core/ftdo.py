"""Finite-time disturbance observers (eq. 9): Levant differentiators fed with the known model."""

from __future__ import annotations

import math
from collections import namedtuple
from collections.abc import Sequence

import numpy as np

from .jit import kernel

#: Observer discretizations and their codes in the kernels.
DISCRETIZATIONS = ("euler", "taylor", "implicit")
EULER, TAYLOR, IMPLICIT = 0, 1, 2


def levant_gains(c: Sequence[float], L: float) -> list[float]:
    """Observer gains lambda_j = c_j * L^(1/(r-j+1)), j = 0..r (text below eq. 9).

    Parameters
    ----------
    c : sequence of float
        Coefficients c_0..c_r (dimensionless), r + 1 of them for an order-r observer.
    L : float
        Bound on |d^(r)|, the r-th derivative of the estimated disturbance, in its unit per s^r.

    Returns
    -------
    list of float
        lambda_0..lambda_r.
    """
    r = len(c) - 1
    if r < 1:
        raise ValueError(f"c: an observer needs at least 2 coefficients c_0, c_1, got {len(c)}")
    if not (math.isfinite(L) and L > 0):
        raise ValueError(f"L: must be finite and > 0, got {L!r}")
    for j, cj in enumerate(c):
        if not (math.isfinite(cj) and cj > 0):
            raise ValueError(f"c[{j}]: must be finite and > 0, got {cj!r}")
    return [cj * L ** (1.0 / (r - j + 1)) for j, cj in enumerate(c)]


@kernel
def ftdo_rhs(z, o, r, lam, x, f, dz):
    """Right-hand side of one FTDO, eq. (9), into ``dz[0..r]``.

    Parameters
    ----------
    z : float array
        Every observer state; this observer's z_0..z_r are ``z[o..o+r]``: z_0 estimates x_i,
        z_j (j >= 1) estimates d_i^(j-1).
    o, r : int
        Offset and order of this observer.
    lam : float array
        Gains lambda_j (:func:`levant_gains`) at the same offsets as ``z``.
    x : float
        Measured state x_i.
    f : float
        Known model f_i at the measured states (channel n: with the saturated input).
    dz : float array
        Output, dz_0/dt .. dz_r/dt.

    Notes
    -----
    ``v_0 = -lambda_0 |z_0 - x|^(r/(r+1)) sign(z_0 - x) + z_1``, ``dz_0 = v_0 + f``;
    ``v_j = -lambda_j |z_j - v_{j-1}|^((r-j)/(r-j+1)) sign(z_j - v_{j-1}) + z_{j+1}``,
    ``dz_j = v_j``, with ``z_{r+1} = 0`` (so the top term is a pure sign).
    """
    target = x
    for j in range(r):
        err = z[o + j] - target
        pw = (r - j) / (r - j + 1)
        nxt = z[o + j + 1]
        if err > 0.0:
            v = -lam[o + j] * err**pw + nxt
        elif err < 0.0:
            v = lam[o + j] * (-err) ** pw + nxt
        else:
            v = nxt
        dz[j] = v
        target = v
    err = z[o + r] - target  # the top term: |err|^0 = 1, a pure sign (z_{r+1} = 0)
    if err > 0.0:
        dz[r] = -lam[o + r]
    elif err < 0.0:
        dz[r] = lam[o + r]
    else:
        dz[r] = 0.0
    dz[0] += f


@kernel
def ftdo_update(z, zoff, lam, xm, f, dt, disc, dz, old):
    """Advance every observer by one step of ``dt`` [s] (eq. 9, discretized).

    Parameters
    ----------
    z, lam : float arrays
        Observer states and gains, observer i at ``zoff[i]..zoff[i+1]-1``.
    zoff : int array
        Offsets, one per channel plus the end.
    xm, f : float arrays
        Measured states x_i and the known model f_i at them (and at the applied input).
    dt : float
        Step [s].
    disc : int
        :data:`EULER`: ``z += dt dz``. :data:`TAYLOR`: adds the terms
        ``sum_{s=2}^{r-j} dt^s/s! z_{j+s}`` of Livne & Levant (Automatica 2014), which restore
        the sampled accuracy O(dt^(r-j+1)) of Levant (2003) when f = 0; plain Euler leaves an
        O(dt) bias in every z_j with j >= 1 (a half-step lead).
    dz, old : float arrays
        Scratch of at least max(r) + 1 entries.
    """
    for i in range(len(zoff) - 1):
        o = zoff[i]
        r = zoff[i + 1] - o - 1
        ftdo_rhs(z, o, r, lam, xm[i], f[i], dz)
        if disc == TAYLOR and r >= 2:
            for j in range(r + 1):
                old[j] = z[o + j]
            for j in range(r + 1):
                acc = old[j] + dt * dz[j]
                fac = dt
                for s in range(2, r - j + 1):
                    fac *= dt / s
                    acc += fac * old[j + s]
                z[o + j] = acc
        else:
            for j in range(r + 1):
                z[o + j] += dt * dz[j]


# ---------------------------------------------------------------- the implicit observer ------
def nonrecursive_gains(lam: Sequence[float]) -> list[float]:
    """The gains k_j of the non-recursive form of eq. (9),
    ``dz_j/dt = -k_j |z_0 - x|^((r-j)/(r+1)) sign(z_0 - x) + z_{j+1}``, equal to the
    recursive form with gains lambda_j: k_0 = lambda_0, k_j = lambda_j k_{j-1}^((r-j)/(r-j+1))
    (so k_r = lambda_r)."""
    r = len(lam) - 1
    k = [float(lam[0])]
    for j in range(1, r + 1):
        k.append(float(lam[j]) * k[j - 1] ** ((r - j) / (r - j + 1)))
    return k


def output_coefficients(r: int) -> list[list[float]]:
    """c[i][j] of the implicit observer's outputs, y_i = sum_{j>=i} c_ij dt^(j-i) z_j: the
    Taylor coefficients of (-ln(1-q))^i, i.e. the backward-difference formulas of the i-th
    derivative (c_00 = 1; c_ij = ((j-1) c_i,j-1 + i c_i-1,j-1) / j)."""
    c = [[0.0] * (r + 1) for _ in range(r + 1)]
    c[0][0] = 1.0
    for j in range(1, r + 1):
        for i in range(j + 1):
            c[i][j] = ((j - 1) * c[i][j - 1] + (i * c[i - 1][j - 1] if i else 0.0)) / j
    return c


@kernel
def ired_root(an, o, r, B):
    """The root rho > 0 of P(rho) = rho^(r+1) + sum_{j=0}^{r} a_j rho^(r-j) = B (B > 1, a_r = 1),
    by Newton from an upper bound: P is increasing and convex on [0, inf), so the iterates
    fall monotonically to the root."""
    if r == 1:
        a0 = an[o]
        return 0.5 * (-a0 + math.sqrt(a0 * a0 + 4.0 * (B - 1.0)))
    rho = B ** (1.0 / (r + 1))
    alt = (B - 1.0) / an[o + r - 1]
    if alt < rho:
        rho = alt
    for _ in range(60):
        p = 1.0  # Horner on the coefficients (1, a_0, ..., a_r)
        dp = 0.0
        for j in range(r + 1):
            dp = dp * rho + p
            p = p * rho + an[o + j]
        step = (p - B) / dp
        new = rho - step
        if new <= 0.0:
            new = 0.5 * rho
        if abs(rho - new) <= 1e-15 * new:
            return new
        rho = new
    return rho


@kernel
def ired_update(zs, z, zoff, kg, an, kq, cof, xm, F, dt, g):
    """One implicit (backward Euler) step of every observer on the new sample ``xm``.

    Parameters
    ----------
    zs : float array
        The observers' states (advanced in place); observer i at ``zoff[i]..``.
    z : float array
        Output: the estimates y_i = sum_{j>=i} c_ij dt^(j-i) zs_j (same layout); z_0 the
        estimate of x_i, z_j (j >= 1) of d_i^(j-1).
    kg, an : float arrays
        Non-recursive gains k_j (:func:`nonrecursive_gains`) and a_j = k_j / k_r^((j+1)/(r+1)).
    kq : float array
        k_r^(1/(r+1)) per observer (a constant of the step, computed once by the same ``pow``).
    cof : float array
        Output coefficients (:func:`output_coefficients`), (r + 1) x (r + 1) row-major per
        observer, one after the other.
    xm : float array
        Measured x at the end of the step.
    F : float array
        Increment of the known input f_i over the step (:func:`observer_increment`).
    dt : float
        Step [s].
    g : float array
        Scratch of at least r + 1 entries.

    Notes
    -----
    Backward Euler of the non-recursive form with the sign set-valued (R. Seeber, "Proper
    implicit discretization of arbitrary-order robust exact differentiators", 2024): with
    b = x - F - sum_l dt^l zs_l, the step is exact sliding (error zero) when
    |b| <= k_r dt^(r+1); otherwise the new error e = -sign(b) (h rho)^(r+1), h = dt
    k_r^(1/(r+1)), with rho the root of :func:`ired_root` at B = |b|/(k_r dt^(r+1)). The
    states then hold backward differences, so the estimates are their backward-difference
    combinations: no discretization chattering, no O(dt) lag, and the accuracy order of
    Levant's continuous differentiator, |y_i - w^(i)| = O(L dt^(r+1-i)).
    """
    c0 = 0  # where observer i's coefficients start in cof
    for i in range(len(zoff) - 1):
        o = zoff[i]
        r = zoff[i + 1] - o - 1
        ired_observer(zs, z, o, r, c0, kg, an, kq[i], cof, xm[i], F[i], dt, g)
        c0 += (r + 1) * (r + 1)


@kernel
def ired_observer(zs, z, o, r, c0, kg, an, kq, cof, x, F, dt, g):
    """The step of :func:`ired_update` for one observer: its states at ``o .. o + r``
    (order r), its output coefficients from ``cof[c0]``, ``kq`` its k_r^(1/(r+1)), ``x`` its
    measured state and ``F`` its known input's increment. A loop module calls it with r a
    constant of its code (and o and c0, for an order met once: :func:`fadi_mj.kernel.\
structure`), so that every loop over the order has a known length. Its only power,
    ``B ** (1/(r+1))`` in :func:`ired_root`, is then a constant exponent for r >= 2, which
    LLVM leaves a call of ``pow`` (it folds only exponents such as 0.5, 2 or -1, and r = 1
    takes the closed form)."""
    acc = 0.0
    Tl = 1.0
    for j in range(r + 1):
        acc += Tl * zs[o + j]
        Tl *= dt
    b = x - F - acc  # Tl = dt^(r+1) now
    kr = kg[o + r]
    B = abs(b) / (kr * Tl)
    if B <= 1.0:  # exact sliding: the sign takes its interior value
        for j in range(r):
            g[j] = 0.0
        g[r] = b / (Tl / dt)
    else:
        rho = ired_root(an, o, r, B)
        sz = dt * kq * rho
        sg = 1.0 if b > 0.0 else -1.0
        pw = 1.0  # sz^(r-j), from j = r down
        for j in range(r, -1, -1):
            g[j] = sg * dt * kg[o + j] * pw
            pw *= sz
    zs[o + r] += g[r]
    for j in range(r - 1, -1, -1):
        zs[o + j] = zs[o + j] + dt * zs[o + j + 1] + g[j]
    zs[o] += F
    for a in range(r + 1):
        y = 0.0
        Tp = 1.0
        for j in range(a, r + 1):
            y += cof[c0 + a * (r + 1) + j] * Tp * zs[o + j]
            Tp *= dt
        z[o + a] = y


@kernel
def observer_increment(fnew, fprev, dt, F):
    """The increment F_i = integral of the known f_i over the last step by the trapezoid rule,
    dt (f_new + f_prev)/2, from f at the step's end and start with the input held over the
    step (as the plant had it).

    Its local error O(dt^3) keeps the estimate of d at O(dt^2), Levant's O(dt^r) for r <= 2
    (one order short for r = 3). Adams-Moulton of order 3 would restore r = 3 open loop
    (tests/test_ftdo.py measures both orders), but it is not A-stable, and in the closed loop
    of example 1 at dt = 1e-4 it amplified the estimate's error 20x; the trapezoid is."""
    for i in range(F.shape[0]):
        F[i] = 0.5 * dt * (fnew[i] + fprev[i])


@kernel
def ftdo_init(z, zoff, xm):
    """The default initial observer state: z^i_0 = measured x_i(0), z^i_j = 0 (j >= 1)."""
    for i in range(len(zoff) - 1):
        z[zoff[i]] = xm[i]
        for q in range(zoff[i] + 1, zoff[i + 1]):
            z[q] = 0.0


def ftdo_derivative(z: Sequence[float], lam: Sequence[float], x: float, f: float) -> list[float]:
    """Right-hand side of one FTDO, eq. (9): :func:`ftdo_rhs` for one observer of order
    ``len(z) - 1`` (see there for the parameters)."""
    zz = np.asarray(z, dtype=np.float64)
    dz = np.zeros(zz.shape[0])
    ftdo_rhs(zz, 0, zz.shape[0] - 1, np.asarray(lam, dtype=np.float64), float(x), float(f), dz)
    return [float(v) for v in dz]


#: What the implicit observers keep between steps, advanced in place by the loop: their states
#: ``zs`` (the estimates are their combinations), the gains and output coefficients, and the
#: last sample's f (with the input applied then) and that input, for the known input's
#: increment; ``have`` is 1 once a sample is kept; ``F``, ``fnew``, ``g`` are scratch.
ObserverMemory = namedtuple("ObserverMemory", [
    "zs", "kg", "an", "kq", "cof", "fprev", "fnew", "vprev", "have", "F", "g"])


def observer_offsets(orders: Sequence[int]) -> np.ndarray:
    """Offsets of the observers of orders ``orders`` in the flat state (r_i + 1 entries each)."""
    return np.cumsum([0, *(r + 1 for r in orders)]).astype(np.int64)


class FTDOBank:
    """One FTDO per channel of an n-th order system, orders r_i = n - i + 1 (eq. 9); with
    several chains (``chains``), r_k = (length of k's chain) - (k's position in it), so that
    each chain has the observers of a single-input system of its own order.

    The states of all observers live in one flat array, :attr:`state` (what the closed loop
    advances in place); :attr:`z` gives each observer's view into it.

    Parameters
    ----------
    n : int
        System order.
    c : sequence of sequences of float
        Coefficients per channel; channel i (1-based) needs r_i + 1 = n - i + 2 of them.
    L : sequence of float
        Bound L_i on |d_i^(r_i)| per channel.
    z0 : sequence of sequences of float, or None
        Initial observer states per channel; None: the defaults of docs/ALGORITHM.md, z_0 =
        the first measurement of x_i, z_j = 0 (:attr:`from_measurement`; the closed loop sets
        them from its first sample).
    discretization : str
        ``"euler"`` (default) or ``"taylor"`` (:func:`ftdo_update`), or ``"implicit"``
        (:func:`ired_update`: the estimates :attr:`state` are combinations of the observers'
        own states :attr:`memory.zs`, updated on each new sample with the increment of the
        known input over the step).
    chains : sequence of int, optional
        Chain lengths summing to n (default: one chain, the paper's case).
    """

    def __init__(
        self,
        n: int,
        c: Sequence[Sequence[float]],
        L: Sequence[float],
        z0: Sequence[Sequence[float]] | None,
        discretization: str = "euler",
        chains: Sequence[int] | None = None,
    ) -> None:
        orders = self.orders(n, chains)
        if discretization not in DISCRETIZATIONS:
            raise ValueError(f"discretization must be one of {DISCRETIZATIONS}, "
                             f"got {discretization!r}")
        self.discretization = discretization
        self.code = DISCRETIZATIONS.index(discretization)
        self.from_measurement = z0 is None
        if z0 is None:
            z0 = [[0.0] * (r + 1) for r in orders]
        if len(L) != n:
            raise ValueError(f"L: expected {n} entries (one bound per channel), got {len(L)}")
        if len(c) != n:
            raise ValueError(f"c: expected {n} entries (one coefficient list per channel), got "
                             f"{len(c)}")
        if len(z0) != n:
            raise ValueError(f"z0: expected {n} entries (one list per channel), got {len(z0)}")
        self.n = n
        self.lam: list[list[float]] = []
        self.chains = tuple(chains) if chains else (n,)
        for i in range(n):
            r = orders[i]
            if len(c[i]) != r + 1:
                raise ValueError(f"c[{i}]: expected {r + 1} entries (c_0..c_{r} for an "
                                 f"order-{r} observer), got {len(c[i])}")
            if len(z0[i]) != r + 1:
                raise ValueError(f"z0[{i}]: expected {r + 1} entries (z^{i + 1}_0.."
                                 f"z^{i + 1}_{r}), got {len(z0[i])}")
            try:
                self.lam.append(levant_gains(c[i], L[i]))
            except ValueError as exc:
                what, _, rest = str(exc).partition(":")
                where = f"L[{i}]" if what == "L" else f"c[{i}]" + what[1:]
                raise ValueError(f"{where}:{rest}") from None
        self.zoff = observer_offsets(orders)
        self.lam_flat = np.array([v for li in self.lam for v in li], dtype=np.float64)
        self.state = np.array([float(v) for zi in z0 for v in zi], dtype=np.float64)
        self._scratch = np.zeros((2, n + 1))
        self.memory = self._memory(n, len(self.chains))

    def _memory(self, n: int, m: int = 1) -> ObserverMemory:
        kg, an, kq, cof = [], [], [], []
        for li in self.lam:
            r = len(li) - 1
            k = nonrecursive_gains(li)
            kg += k
            an += [k[j] / k[r] ** ((j + 1) / (r + 1)) for j in range(r + 1)]
            kq.append(k[r] ** (1.0 / (r + 1)))  # the pow ired_update took on every step
            cof += [v for row in output_coefficients(r) for v in row]
        z = np.zeros
        return ObserverMemory(
            zs=self.state.copy(), kg=np.array(kg), an=np.array(an), kq=np.array(kq),
            cof=np.array(cof), fprev=z(n), fnew=z(n), vprev=z(m),
            have=np.zeros(1, np.int64), F=z(n), g=z(n + 1))

    def update_implicit(self, x: Sequence[float], f: Sequence[float], f_prev: Sequence[float],
                        dt: float) -> None:
        """One implicit step (:func:`ired_update`) on the new sample ``x`` [the measured states
        at the end of the step], with ``f`` the known model there and ``f_prev`` at the step's
        start, both with the input held over the step (:func:`observer_increment`)."""
        mem = self.memory
        observer_increment(np.asarray(f, dtype=np.float64), np.asarray(f_prev, np.float64),
                           float(dt), mem.F)
        ired_update(mem.zs, self.state, self.zoff, mem.kg, mem.an, mem.kq, mem.cof,
                    np.asarray(x, dtype=np.float64), mem.F, float(dt), mem.g)

    @property
    def z(self) -> list[np.ndarray]:
        """Each observer's states z^i_0..z^i_{r_i}, views into :attr:`state`."""
        return [self.state[self.zoff[i]:self.zoff[i + 1]] for i in range(self.n)]

    def update(self, x: Sequence[float], f: Sequence[float], dt: float) -> None:
        """Advance every observer by one step of length ``dt`` [s] (:func:`ftdo_update`).

        ``x`` are the measured states, ``f`` the model f_i at the measured states and applied input.
        The explicit step (``euler``, ``taylor``); an ``implicit`` bank steps on the new
        sample instead (:meth:`update_implicit`), and is refused here.
        """
        if self.discretization == "implicit":
            raise ValueError("an implicit FTDO bank steps on the new sample, over the step just "
                             "ended: call update_implicit(x_new, f_new, f_prev, dt), not update "
                             "(its explicit step)")
        ftdo_update(self.state, self.zoff, self.lam_flat, np.asarray(x, dtype=np.float64),
                    np.asarray(f, dtype=np.float64), float(dt), self.code, self._scratch[0],
                    self._scratch[1])

    def flat(self) -> list[float]:
        """All observer states, channel by channel: z^1_0..z^1_{r_1}, z^2_0, ..."""
        return [float(v) for v in self.state]

    @staticmethod
    def orders(n: int, chains: Sequence[int] | None = None) -> list[int]:
        """The order r of every channel's observer: n - i (0-based i) on one chain, the rest
        of its chain's length on several."""
        chains = tuple(chains) if chains else (n,)
        if sum(chains) != n or any(c < 1 for c in chains):
            raise ValueError(f"chains: lengths >= 1 summing to n = {n}, got {list(chains)!r}")
        return [c - p for c in chains for p in range(c)]

    @staticmethod
    def labels(n: int, chains: Sequence[int] | None = None) -> list[str]:
        """Labels ``z{i}_{j}`` (1-based channel i, 0-based j) in :meth:`flat` order."""
        return [f"z{i + 1}_{j}" for i, r in enumerate(FTDOBank.orders(n, chains))
                for j in range(r + 1)]
