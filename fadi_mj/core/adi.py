"""Modified approximate dynamic inversion (eqs. 14-32) with FTDOs (FADI), and the ABB baseline.

The step functions (:func:`controller_slots`, :func:`controller_evaluate`,
:func:`controller_advance`, ...) are kernels over flat arrays, what the compiled closed loop
runs; :class:`ADIController` holds a controller's parameters and state and calls the same
kernels, for use from Python.
"""

from __future__ import annotations

import math
from collections import namedtuple
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .ftdo import FTDOBank
from .jit import Slot, kernel, template
from .reconstruction import offsets, reconstruct
from .system import PureFeedbackSystem, sat

READINGS = ("measured", "virtual")
#: Anti-windup schemes for the actual control u (beyond the paper; see :class:`AntiWindup`).
ANTIWINDUPS = ("none", "clamp", "backcalc")
AW_NONE, AW_CLAMP, AW_BACKCALC = 0, 1, 2
#: Discretizations of the fast states alpha, u, omega (:func:`controller_advance`,
#: :func:`controller_implicit`).
CONTROLLER_DISCRETIZATIONS = ("euler", "implicit")
#: Which value of u the plant holds over the step from t_k (:func:`fadi_mj.loops.closed_loop`):
#: ``sampled``, the applied input (sat u for FADI, u itself for ABB, :func:`applied_input`) of
#: u(t_k), the fast state at the sample (a step behind its own update), or ``updated``, that
#: of u after the controller's step at t_k (the value implicit Euler holds over the step; no
#: sample of delay in the loop through the plant).
APPLIED = ("sampled", "updated")
#: How the fast states of a multi-input system see the other inputs (docs/MIMO.md): ``none``
#: (each chain its own sigma_k, the coupling left to the observers) or ``jacobian`` (the
#: fast states of one backstepping level move together along U^T Q, U the orthogonal polar
#: factor of the level's slot Jacobian, :func:`polar_factor`).
COUPLINGS = ("none", "jacobian")
#: Newton iterations of an implicit step at most, and their relative tolerance.
NEWTON_ITERS = 8
NEWTON_TOL = 1e-13

# The slots of the implicit step's templates (it evaluates the system's f): each generated
# loop module binds them (fadi_mj.kernel.build).
sys_f = Slot("the controller's model f_k(k, x, s, p)")
sys_dfds = Slot("the controller's model's df_k/ds_k(k, x, s, p)")


@dataclass(frozen=True)
class ControllerGains:
    """Gains of the ADI backstepping (eqs. 16, 22, 27, 30).

    Parameters
    ----------
    k : tuple of float
        Feedback gains k_1..k_n [1/s], each > 0.
    eps : float
        Singular-perturbation parameter eps of the fast virtual controls and u (eqs. 16, 22, 27).
        The paper treats it as a pure number; with ``eps * dalpha_i/dt = -sigma_i Q_i`` its unit is
        [unit of alpha_i * s / unit of Q_i].
    eps1 : float
        Time scale eps1 of the saturation compensator omega (eq. 30); 0 < eps << eps1 << 1 (31).
    reading : str
        What fills the (i+1)-th slot of fh_i in Q_i: ``"measured"`` (xh_{i+1}, the paper's
        e_{i+1} + alpha_i; the default) or ``"virtual"`` (alpha_i, Hovakimyan et al. 2008).
    """

    k: tuple[float, ...]
    eps: float
    eps1: float
    reading: str = "measured"

    def __post_init__(self) -> None:
        for i, ki in enumerate(self.k):
            if not (math.isfinite(ki) and ki > 0):
                raise ValueError(f"k[{i}]: must be finite and > 0 [1/s], got {ki:g}")
        if not (math.isfinite(self.eps) and self.eps > 0):
            raise ValueError(f"eps: must be finite and > 0, got {self.eps:g}")
        if not math.isfinite(self.eps1):
            raise ValueError(f"eps1: must be finite, got {self.eps1:g}")
        if not self.eps < self.eps1:
            raise ValueError(f"eps: must be < eps1 (condition 31: 0 < eps << eps1), got "
                             f"eps = {self.eps:g} >= eps1 = {self.eps1:g}")
        if self.reading not in READINGS:
            raise ValueError(f"reading: must be one of {', '.join(READINGS)}, "
                             f"got {self.reading!r}")


@dataclass(frozen=True)
class AntiWindup:
    """Anti-windup of the actual control u, an addition to the paper (which has omega only).

    Parameters
    ----------
    kind : str
        ``"none"`` (the paper): eps du/dt = -sigma_n Q_n.
        ``"clamp"`` (conditional integration): u's Euler step is projected onto [-M, M], so u
        never leaves the saturation limits and sat(u) = u.
        ``"backcalc"`` (back-calculation, Astrom & Rundqwist 1989):
        du/dt = -sigma_n Q_n / eps - (u - sat(u)) / T_t, which pulls u back to the limit.
    T_t : float
        Tracking time constant of ``backcalc`` [s], > 0 (unused otherwise); explicit Euler
        needs T_t > dt/2.

    Notes
    -----
    With omega converged (eq. 30: omega -> fh_n(sat u) - fh_n(u)), Q_n of eq. (27) reads
    fh_n at sat(u), so it no longer depends on u once u is past the limit: u then integrates
    the tracking error without bound (windup). ``clamp`` stops that integration at the limit,
    ``backcalc`` balances it at |u| - M = T_t |sigma_n Q_n| / eps.
    """

    kind: str = "none"
    T_t: float = 0.001

    def __post_init__(self) -> None:
        if self.kind not in ANTIWINDUPS:
            raise ValueError(f"antiwindup: must be one of {', '.join(ANTIWINDUPS)}, "
                             f"got {self.kind!r}")
        if not (math.isfinite(self.T_t) and self.T_t > 0):
            raise ValueError(f"tracking_time: T_t must be finite and > 0 s, got {self.T_t!r}")

    def check_step(self, dt: float) -> None:
        """Raise if explicit Euler of the back-calculation term is unstable at step ``dt`` [s]."""
        if self.kind == "backcalc" and self.T_t <= dt / 2:
            raise ValueError(f"tracking_time: must exceed the controller's step/2 = "
                             f"{dt / 2:g} s (plant.dt, or 1/controller.rate; explicit "
                             f"Euler of the back-calculation term is unstable otherwise), got "
                             f"{self.T_t:g} s")


#: Parameters of a controller as the kernels read them (one chain per input; m = 1: the
#: paper's single-input case). ``cstart``, ``clen``: first channel and order of each chain;
#: ``zoff``, ``lam``: observer offsets and gains; ``k``, ``sigma`` per channel; ``M`` per
#: input; flags and codes as in :class:`ADIController`.
ControllerParams = namedtuple("ControllerParams", [
    "cstart", "clen", "zoff", "lam", "k", "sigma", "M", "eps", "eps1", "Tt",
    "virtual", "has_obs", "omega_on", "saturate", "antiwindup", "disc", "coupled"])


@kernel
def invert(A, out, w):
    """``out`` = A^-1 of a small square matrix by Gauss-Jordan elimination with partial
    pivoting; ``w`` (m, 2m) is scratch. False (``out`` untouched) if A is singular."""
    m = A.shape[0]
    for i in range(m):
        for j in range(m):
            w[i, j] = A[i, j]
            w[i, m + j] = 1.0 if i == j else 0.0
    for col in range(m):
        piv = col
        for r in range(col + 1, m):
            if abs(w[r, col]) > abs(w[piv, col]):
                piv = r
        if not abs(w[piv, col]) > 0.0:
            return False
        if piv != col:
            for j in range(2 * m):
                tmp = w[col, j]
                w[col, j] = w[piv, j]
                w[piv, j] = tmp
        d = w[col, col]
        for j in range(2 * m):
            w[col, j] /= d
        for r in range(m):
            if r != col:
                fct = w[r, col]
                if fct != 0.0:
                    for j in range(2 * m):
                        w[r, j] -= fct * w[col, j]
    for i in range(m):
        for j in range(m):
            out[i, j] = w[i, m + j]
    return True


#: Newton iterations of :func:`polar_factor` at most (quadratic convergence: 6-8 suffice
#: from any well-conditioned start), and their tolerance on the change in Frobenius norm.
POLAR_ITERS = 30
POLAR_TOL = 1e-14


@kernel
def polar_factor(A, U, T, w):
    """The orthogonal polar factor U of a nonsingular A (A = U H, H symmetric positive
    definite), by Newton's scaled iteration U <- (z U + U^-T / z) / 2 (Higham 1986), in
    place on ``U``; ``T`` (m, m) and ``w`` (m, 2m) are scratch. For m = 1 it is sign(A).
    False where A is singular or the iteration has not converged in :data:`POLAR_ITERS`
    steps (U then holds the last iterate)."""
    m = A.shape[0]
    for i in range(m):
        for j in range(m):
            U[i, j] = A[i, j]
    for _ in range(POLAR_ITERS):
        if not invert(U, T, w):
            return False
        nu = 0.0
        ni = 0.0
        for i in range(m):
            for j in range(m):
                nu += U[i, j] * U[i, j]
                ni += T[i, j] * T[i, j]
        z = math.sqrt(math.sqrt(ni / nu))
        change = 0.0
        for i in range(m):
            for j in range(m):
                new = 0.5 * (z * U[i, j] + T[j, i] / z)
                change += (new - U[i, j]) ** 2
                U[i, j] = new
        if change <= POLAR_TOL * POLAR_TOL * m:
            return True
    return False


@kernel
def level_direction(P, J, lv, U, T, w):
    """U_l of :func:`coupled_evaluate` for level ``lv``: the polar factor of ``J[lv]``, or,
    where it has none (J_l singular, or Newton's iteration not converged), the channels' own
    signs diag(sigma_k) (the ``none`` coupling's law for this step)."""
    m = len(P.cstart)
    if polar_factor(J[lv], U, T, w):
        return
    for c in range(m):
        for c2 in range(m):
            U[c, c2] = 0.0
        U[c, c] = P.sigma[P.cstart[c] + lv]


@kernel
def controller_slots(P, z, alpha, u, xm, S, xh, s):
    """S and xh of eq. (11) from measurement ``xm`` and observer states ``z``, and the slot
    values ``s`` at which the controller evaluates f: ``s_k = xi_k - S_k`` for the channels
    below the top of a chain (xi_k = xh_{k+1} in the ``measured`` reading, alpha_k in the
    ``virtual`` one; fh_k(xh, xi) = f_k(x, xi - S_k) + S_k), and ``s = u`` at the top."""
    offsets(z, P.zoff, P.cstart, P.clen, P.has_obs, S)
    reconstruct(xm, S, P.cstart, P.clen, xh)
    for c in range(len(P.cstart)):
        s0 = P.cstart[c]
        n = P.clen[c]
        for kk in range(n - 1):
            k = s0 + kk
            slot = alpha[k - c] if P.virtual else xh[k + 1]
            s[k] = slot - S[k]
        s[s0 + n - 1] = u[c]


@kernel
def controller_evaluate(P, alpha, u, omega, xh, S, fc, fsat, yr, dyr, e, dalpha, du, domega):
    """e, Q and every fast derivative (eqs. 14-32) from the f values at the slots.

    Parameters
    ----------
    P : ControllerParams
    alpha, u, omega : float arrays
        Virtual controls (n - 1 per chain), inputs and compensator states.
    xh, S : float arrays
        From :func:`controller_slots`.
    fc : float array
        f_k at the slots of :func:`controller_slots`, every channel.
    fsat : float array
        Per chain, f of its top channel with sat(u) in the slot (read if omega runs).
    yr, dyr : float arrays
        Reference and its time derivative per chain (Assumption 1).
    e, dalpha, du, domega : float arrays
        Output: tracking errors and the derivatives of alpha, u, omega.
    Notes
    -----
    Per chain, with 0-based k::

        e_1 = xh_1 - y_r,  e_{k+1} = xh_{k+1} - alpha_k
        Q_k = k_k e_k + fh_k(xh, xi_k, z) - dalpha_{k-1},  eps dalpha_k/dt = -sigma_k Q_k
        Q_n = k_n e_n + fh_n(xh, u, z) - dalpha_{n-1} + omega,  eps du/dt = -sigma_n Q_n
        Q_w = fh_n(xh, sat(u), z) - fh_n(xh, u, z) - omega,  eps1 domega/dt = Q_w

    dalpha_{k-1} is the right-hand side of the previous fast equation (Remark 3), dalpha_0 =
    dy_r/dt. ``backcalc`` anti-windup adds -(u - sat u)/T_t to du/dt. The ``jacobian``
    coupling is :func:`coupled_evaluate` (a loop holds one or the other).
    """
    for c in range(len(P.cstart)):
        s0 = P.cstart[c]
        n = P.clen[c]
        alpha_prev = yr[c]
        dalpha_prev = dyr[c]
        for kk in range(n - 1):
            k = s0 + kk
            a = k - c
            e[k] = xh[k] - alpha_prev
            Q = P.k[k] * e[k] + (fc[k] + S[k]) - dalpha_prev
            da = -P.sigma[k] * Q / P.eps
            dalpha[a] = da
            alpha_prev = alpha[a]
            dalpha_prev = da
        k = s0 + n - 1
        e[k] = xh[k] - alpha_prev
        fu = fc[k] + S[k]
        Qn = P.k[k] * e[k] + fu - dalpha_prev + omega[c]
        d = -P.sigma[k] * Qn / P.eps
        if P.antiwindup == AW_BACKCALC:
            d -= (u[c] - sat(u[c], P.M[c])) / P.Tt
        du[c] = d
        if P.omega_on:
            Qw = (fsat[c] + S[k]) - fu - omega[c]
            domega[c] = Qw / P.eps1
        else:
            domega[c] = 0.0


@kernel
def coupled_evaluate(P, alpha, u, omega, xh, S, fc, fsat, yr, dyr, e, dalpha, du, domega, J,
                     CW):
    """:func:`controller_evaluate` of the ``jacobian`` coupling (docs/MIMO.md): the chains
    (all of one length n) are taken level by level, and the fast states of level l move
    together::

        eps dalpha_l/dt = -U_l^T Q_l,   J_l = U_l H_l (polar decomposition)

    with Q_l the vector of the chains' Q at level l (eqs. 15-27, each chain's own), J_l the
    Jacobian of their f with respect to their slots, ``J[l, c, c'] = df_{k_c}/ds_{k_c'}``
    (filled by the loop), and U_l its orthogonal polar factor (:func:`polar_factor`). Frozen
    at the slow states, Q_l then obeys eps dQ_l/dt = -J_l U_l^T Q_l = -U_l H_l U_l^T Q_l, a
    symmetric positive definite rate: |Q_l| decays at least at lambda_min(H_l)/eps, whatever
    the coupling, as sigma_k = sign(df_k/ds_k) makes it for m = 1 (where U = sign J). ``CW``:
    rows 0-2 the chains' Q, alpha_{l-1}, dalpha_{l-1}; the rest scratch of the factor.
    """
    m = len(P.cstart)
    n = P.clen[0]
    Q, a_prev, da_prev, U, T, w = coupling_views(CW, m)
    for c in range(m):
        a_prev[c] = yr[c]
        da_prev[c] = dyr[c]
    for lv in range(n):
        top = lv == n - 1
        for c in range(m):
            k = P.cstart[c] + lv
            e[k] = xh[k] - a_prev[c]
            Q[c] = P.k[k] * e[k] + (fc[k] + S[k]) - da_prev[c]
            if top:
                Q[c] += omega[c]
        level_direction(P, J, lv, U[:m, :m], T[:m, :m], w[:m, :2 * m])
        for c in range(m):
            acc = 0.0
            for c2 in range(m):
                acc += U[c2, c] * Q[c2]
            d = -acc / P.eps
            k = P.cstart[c] + lv
            if not top:
                a = k - c
                dalpha[a] = d
                a_prev[c] = alpha[a]
                da_prev[c] = d
                continue
            if P.antiwindup == AW_BACKCALC:
                d -= (u[c] - sat(u[c], P.M[c])) / P.Tt
            du[c] = d
            if P.omega_on:
                domega[c] = ((fsat[c] + S[k]) - (fc[k] + S[k]) - omega[c]) / P.eps1
            else:
                domega[c] = 0.0


@kernel
def coupling_views(CW, m):
    """The parts of the coupling's scratch ``CW`` (:func:`coupling_scratch`): the level's Q,
    alpha_{l-1} and dalpha_{l-1} per chain, and the polar factor U with its two scratch
    blocks."""
    return (CW[0], CW[1], CW[2], CW[3:3 + m], CW[3 + m:3 + 2 * m], CW[3 + 2 * m:3 + 3 * m])


def coupling_scratch(m: int, n_levels: int) -> tuple[np.ndarray, np.ndarray]:
    """``J`` (levels, m, m) and ``CW`` (3 + 3m, 2m) of :func:`controller_evaluate`."""
    return np.zeros((n_levels, m, m)), np.zeros((3 + 3 * m, 2 * m))


@kernel
def applied_input(P, u, v):
    """The input the plant receives over the next step: sat(u) (FADI) or u (ABB)."""
    for c in range(u.shape[0]):
        v[c] = sat(u[c], P.M[c]) if P.saturate else u[c]


@kernel
def observer_slots(P, xm, v, s):
    """The slots the observers evaluate f at (eq. 9): the measured x_{k+1}, and the applied
    input at the top of each chain."""
    for c in range(len(P.cstart)):
        s0 = P.cstart[c]
        n = P.clen[c]
        for kk in range(n - 1):
            s[s0 + kk] = xm[s0 + kk + 1]
        s[s0 + n - 1] = v[c]


@template()
def newton_slot(k, xm, s, pc, y0, rest, gain, dt):
    """The root y of ``y - y0 + dt gain (f_k(x, y) + rest) = 0`` by Newton from y0 (the
    implicit Euler step of a fast state whose own value sits in f_k's slot; ``gain`` =
    sigma/eps, so that 1 + dt gain df/ds > 0 by Assumption 2)."""
    y = y0
    for _ in range(NEWTON_ITERS):
        s[k] = y
        g = y - y0 + dt * gain * (sys_f(k, xm, s, pc) + rest)
        gp = 1.0 + dt * gain * sys_dfds(k, xm, s, pc)
        if not gp > 0.0:  # f not monotone here (Assumption 2 fails): keep the last iterate
            break
        step = g / gp
        y -= step
        if abs(step) <= NEWTON_TOL * (1.0 + abs(y)):
            break
    return y


@template()
def controller_implicit(P, dt, xm, S, xh, fc, yr, dyr, alpha, u, omega, s, pc):
    """Advance alpha, u and omega by one implicit Euler step of ``dt`` [s] (eqs. 16-30).

    Implicit in the fast states themselves, explicit in the slow ones (x, z and y_r held at
    their values at t_k): each state's scalar equation is solved in the order of the
    backstepping, with the new values of the ones before (so dalpha_{i-1} in Q_i is the
    implicit (alpha_{i-1}^+ - alpha_{i-1})/dt, Remark 3), by Newton where the state sits in
    f's slot (u always; alpha_i in the ``virtual`` reading), in closed form where it enters
    linearly (alpha_i in the ``measured`` reading; omega, eq. 30). Stable whatever dt is
    against the fast time scales eps/|df/ds| that bound explicit Euler, with the same
    saturation and anti-windup semantics: ``clamp`` projects the new u onto [-M, M],
    ``backcalc``'s term -(u - sat u)/T_t is implicit too.

    The ``jacobian`` coupling's step is :func:`coupled_implicit`.
    """
    for c in range(len(P.cstart)):
        s0 = P.cstart[c]
        n = P.clen[c]
        a_prev = yr[c]
        da_prev = dyr[c]
        for kk in range(n - 1):
            k = s0 + kk
            a = k - c
            e = xh[k] - a_prev
            gain = P.sigma[k] / P.eps
            if P.virtual:
                # alpha+ - alpha + dt sigma/eps (k e + f(x, alpha+ - S) + S - dalpha_prev) = 0
                new = newton_slot(k, xm, s, pc, alpha[a] - S[k],
                                  P.k[k] * e + S[k] - da_prev, gain, dt) + S[k]
            else:
                Q = P.k[k] * e + (fc[k] + S[k]) - da_prev
                new = alpha[a] - dt * gain * Q
            da_prev = (new - alpha[a]) / dt
            alpha[a] = new
            a_prev = new
        implicit_input(P, c, s0 + n - 1, dt, xm, S, xh, a_prev, da_prev, u, omega, s, pc)


@template()
def implicit_input(P, c, k, dt, xm, S, xh, a_prev, da_prev, u, omega, s, pc):
    """The implicit step of chain ``c``'s input u_c (its top channel ``k``) and of omega_c
    (:func:`controller_implicit`): u by Newton on its scalar equation, omega in closed form;
    ``a_prev``, ``da_prev`` are alpha_{n-1}^+ and its implicit rate."""
    gain = P.sigma[k] / P.eps
    rest = P.k[k] * (xh[k] - a_prev) + S[k] - da_prev + omega[c]
    M = P.M[c]
    y = u[c]
    for _ in range(NEWTON_ITERS):
        s[k] = y
        g = y - u[c] + dt * gain * (sys_f(k, xm, s, pc) + rest)
        gp = 1.0 + dt * gain * sys_dfds(k, xm, s, pc)
        if P.antiwindup == AW_BACKCALC:
            g += dt * (y - sat(y, M)) / P.Tt
            if y > M or y < -M:
                gp += dt / P.Tt
        if not gp > 0.0:
            break
        step = g / gp
        y -= step
        if abs(step) <= NEWTON_TOL * (1.0 + abs(y)):
            break
    if P.antiwindup == AW_CLAMP:
        y = sat(y, M)
    u[c] = y
    if P.omega_on:  # eps1 domega/dt = fh_n(sat u) - fh_n(u) - omega, implicit in omega
        s[k] = y
        fu = sys_f(k, xm, s, pc)
        s[k] = sat(y, M)
        fs = sys_f(k, xm, s, pc)
        r = dt / P.eps1
        omega[c] = (omega[c] + r * ((fs + S[k]) - (fu + S[k]))) / (1.0 + r)


@template()
def coupled_implicit(P, dt, xm, S, xh, fc, yr, dyr, alpha, u, omega, s, pc, J, CW):
    """:func:`controller_implicit` of the ``jacobian`` coupling (chains of one length n): with
    the ``measured`` reading alpha_l does not enter its own Q_l, so its implicit step is the
    explicit one, each level below the top moving along -U_l^T Q_l (:func:`coupled_evaluate`);
    the inputs take the Newton steps of :func:`implicit_input` (the top channels' Jacobian is
    diagonal: a chain's top f reads its own input only)."""
    m = len(P.cstart)
    n = P.clen[0]
    Q, a_prev, da_prev, U, T, w = coupling_views(CW, m)
    for c in range(m):
        a_prev[c] = yr[c]
        da_prev[c] = dyr[c]
    for lv in range(n - 1):
        for c in range(m):
            k = P.cstart[c] + lv
            Q[c] = P.k[k] * (xh[k] - a_prev[c]) + (fc[k] + S[k]) - da_prev[c]
        level_direction(P, J, lv, U[:m, :m], T[:m, :m], w[:m, :2 * m])
        for c in range(m):
            acc = 0.0
            for c2 in range(m):
                acc += U[c2, c] * Q[c2]
            a = P.cstart[c] + lv - c
            new = alpha[a] - dt * acc / P.eps
            da_prev[c] = (new - alpha[a]) / dt
            alpha[a] = new
            a_prev[c] = new
    for c in range(m):
        implicit_input(P, c, P.cstart[c] + n - 1, dt, xm, S, xh, a_prev[c], da_prev[c], u,
                       omega, s, pc)


@kernel
def controller_advance(P, dt, alpha, dalpha, u, du, omega, domega):
    """Advance alpha, u and omega by one explicit Euler step of ``dt`` [s]; ``clamp``
    anti-windup then projects u onto [-M, M]."""
    for a in range(alpha.shape[0]):
        alpha[a] += dt * dalpha[a]
    for c in range(u.shape[0]):
        un = u[c] + dt * du[c]
        if P.antiwindup == AW_CLAMP:
            un = sat(un, P.M[c])
        u[c] = un
        omega[c] += dt * domega[c]


class ADIController:
    """ADI backstepping controller, with or without FTDOs and the saturation compensator.

    With ``observers`` and ``compensate_saturation=True`` this is the paper's FADI controller;
    with ``observers=None`` and no compensator it is the ABB baseline (refs. [33], [34]), which
    is meant for an unsaturated plant (``saturate_output=False``).

    The controller's state lives in flat arrays (:attr:`alpha_state`, :attr:`u_state`,
    :attr:`omega_state` and the observers' :attr:`FTDOBank.state`) that the closed loop
    advances in place; :meth:`evaluate` and :meth:`advance` run the same kernels from Python.

    Parameters
    ----------
    system : PureFeedbackSystem
        The controller's nominal model (separate from the plant's true one).
    gains : ControllerGains
        k, eps, eps1 and the reading of Q_i.
    observers : FTDOBank or None
        The FTDOs of eq. (9); ``None`` means z = 0 (xh = x, fh = f).
    alpha0 : sequence of float
        Initial virtual controls alpha_1..alpha_{n-1} (n - m of them, chain by chain).
    u0 : float or sequence of float
        Initial actual control u(0) (one per input).
    omega0 : float or sequence of float
        Initial compensator state omega(0) (one per input).
    compensate_saturation : bool
        Run omega (eqs. 28, 30, 32); False fixes omega = 0.
    saturate_output : bool
        Apply sat(u) to the plant (FADI) or u itself (ABB).
    antiwindup : AntiWindup
        Anti-windup of u (default: none, the paper). Needs ``saturate_output``.
    discretization : str
        Of the fast states: ``"euler"`` (:func:`controller_advance`) or ``"implicit"``
        (:func:`controller_implicit`).
    coupling : str
        ``"none"`` (each channel's own sigma_k) or ``"jacobian"`` (the levels of a
        multi-input system along the polar factor of their slot Jacobian,
        :func:`coupled_evaluate`; chains of one length, the ``measured`` reading).
    """

    def __init__(
        self,
        system: PureFeedbackSystem,
        gains: ControllerGains,
        observers: FTDOBank | None,
        alpha0: Sequence[float],
        u0: float | Sequence[float],
        omega0: float | Sequence[float] = 0.0,
        compensate_saturation: bool = True,
        saturate_output: bool = True,
        antiwindup: AntiWindup | None = None,
        discretization: str = "euler",
        coupling: str = "none",
        applied: str = "sampled",
    ) -> None:
        n, m = system.n, system.m
        if applied not in APPLIED:
            raise ValueError(f"applied: must be one of {', '.join(APPLIED)}, got {applied!r}")
        if coupling not in COUPLINGS:
            raise ValueError(f"coupling: must be one of {', '.join(COUPLINGS)}, got "
                             f"{coupling!r}")
        if coupling == "jacobian":
            if len(set(system.chain_lengths)) != 1:
                raise ValueError(f"coupling: 'jacobian' needs chains of one length, got "
                                 f"{list(system.chain_lengths)}")
            if gains.reading != "measured":
                raise ValueError("coupling: 'jacobian' needs the 'measured' reading (in the "
                                 "'virtual' one alpha sits in f's slot, and a level's "
                                 "implicit step would be a system of equations)")
        if discretization not in CONTROLLER_DISCRETIZATIONS:
            raise ValueError(f"discretization: must be one of "
                             f"{', '.join(CONTROLLER_DISCRETIZATIONS)}, got {discretization!r}")
        if len(gains.k) != n:
            raise ValueError(f"k: expected {n} entries (one gain per channel), got "
                             f"{len(gains.k)}")
        if len(alpha0) != n - m:
            raise ValueError(f"alpha: expected {n - m} entries (alpha_1..alpha_{{n-1}}"
                             f"{' of every chain' if m > 1 else ''}), got {len(alpha0)}")
        if observers is not None and observers.n != n:
            raise ValueError(f"observer bank has order {observers.n}, system has {n}")
        if observers is not None and tuple(observers.chains) != system.chain_lengths:
            raise ValueError(f"observer bank has chains {list(observers.chains)}, system has "
                             f"{list(system.chain_lengths)}")
        u0s = [float(v) for v in np.atleast_1d(np.asarray(u0, dtype=np.float64))]
        w0s = [float(v) for v in np.atleast_1d(np.asarray(omega0, dtype=np.float64))]
        if len(u0s) == 1 and m > 1:  # one value for every input, as for omega
            u0s = u0s * m
        if len(w0s) == 1 and m > 1:
            w0s = w0s * m
        for what, vals in (("u", u0s), ("omega", w0s)):
            if len(vals) != m:
                raise ValueError(f"{what}: expected {m} entries (one per input), got "
                                 f"{len(vals)}")
        antiwindup = antiwindup or AntiWindup()
        if antiwindup.kind != "none" and not saturate_output:
            raise ValueError(f"antiwindup: {antiwindup.kind!r} needs a saturated input; the "
                             f"ABB baseline drives an unsaturated plant (use 'none')")
        self.system = system
        self.gains = gains
        self.observers = observers
        #: Set the observers from the first measurement (:attr:`FTDOBank.from_measurement`).
        self.init_z = observers is not None and observers.from_measurement
        self.compensate_saturation = compensate_saturation
        self.saturate_output = saturate_output
        self.antiwindup = antiwindup
        self.alpha_state = np.array([float(a) for a in alpha0], dtype=np.float64)
        self.u_state = np.array(u0s)
        self.omega_state = np.array(w0s)
        self.coupling = coupling
        self.params = ControllerParams(
            cstart=np.array(system.cstart, np.int64),
            clen=np.array(system.chain_lengths, np.int64),
            zoff=observers.zoff if observers is not None else np.zeros(n + 1, np.int64),
            lam=observers.lam_flat if observers is not None else np.zeros(0),
            k=np.array(gains.k, dtype=np.float64), sigma=np.array(system.sigma, np.float64),
            M=np.array(system.limits), eps=float(gains.eps), eps1=float(gains.eps1),
            Tt=float(antiwindup.T_t), virtual=gains.reading == "virtual",
            has_obs=observers is not None, omega_on=bool(compensate_saturation),
            saturate=bool(saturate_output), antiwindup=ANTIWINDUPS.index(antiwindup.kind),
            disc=observers.code if observers is not None else 0,
            coupled=coupling == "jacobian")
        self.discretization = discretization
        #: Which u the plant holds over a step (:data:`APPLIED`).
        self.applied = applied
        # results of the last evaluate()
        self.e = np.zeros(n)
        self.dalpha_state = np.zeros(n - m)
        self.du = np.zeros(m)
        self.domega = np.zeros(m)
        self.J, self.CW = coupling_scratch(m, system.chain_lengths[0])
        #: How :meth:`evaluate` and :meth:`advance` run the loop's functions: ``"auto"``
        #: (compiled where numba is), ``"python"`` (uncompiled) or ``"compiled"``.
        self.kernel_mode = "auto"
        self._python_step: Any = None
        self._no_z = np.zeros(0)
        self._no_memory: Any = None

    # the state, as the paper names it
    @property
    def alpha(self) -> np.ndarray:
        """Virtual controls alpha_1..alpha_{n-1} (a view of the state)."""
        return self.alpha_state

    @property
    def m(self) -> int:
        """Number of inputs."""
        return self.system.m

    @property
    def u(self) -> Any:
        """The actual control u (the controller's state, before saturation): a float for one
        input, an array (a copy) for several."""
        return float(self.u_state[0]) if self.m == 1 else self.u_state.copy()

    @u.setter
    def u(self, value: Any) -> None:
        self.u_state[:] = value

    @property
    def omega(self) -> Any:
        """The saturation compensator omega (eq. 30): a float for one input, an array for
        several."""
        return float(self.omega_state[0]) if self.m == 1 else self.omega_state.copy()

    @omega.setter
    def omega(self, value: Any) -> None:
        self.omega_state[:] = value

    def saturated(self) -> bool:
        """Whether some input's raw u is at or beyond its limit."""
        return bool(np.any(np.abs(self.u_state) >= np.array(self.system.limits)))

    @property
    def z_state(self) -> np.ndarray:
        """Every observer estimate, flat (empty without observers)."""
        return self.observers.state if self.observers is not None else self._no_z

    @property
    def observer_memory(self) -> Any:
        """What implicit observers keep between steps (:class:`fadi_mj.core.ftdo.\
ObserverMemory`; a stand-in without observers)."""
        if self.observers is not None:
            return self.observers.memory
        if self._no_memory is None:
            self._no_memory = FTDOBank(1, [[1.0, 1.0]], [1.0], [[0.0, 0.0]]).memory
        return self._no_memory

    def applied_input(self) -> Any:
        """Input the plant receives over the next step: sat(u) or u (a float for one input,
        an array for several)."""
        v = np.zeros(self.m)
        applied_input(self.params, self.u_state, v)
        return float(v[0]) if self.m == 1 else v

    def evaluate(self, t: float, xm: Sequence[float], yr: Any, dyr: Any) -> None:
        """The controller at the sample ``xm`` (measured states) at time ``t`` [s]: the
        implicit observers' step on it, e, Q and every fast derivative (:attr:`e`,
        :meth:`dalpha`, :attr:`du`, :attr:`domega`).

        ``yr`` and ``dyr`` are the reference and its time derivative (Assumption 1), one per
        output. This runs the closed loop's own functions (:class:`fadi_mj.stepper.\
ControllerStepper`): one sample is ``evaluate`` then :meth:`advance`, as in the loop.
        """
        self._stepper().evaluate(xm, yr, dyr)

    def advance(self, dt: float) -> None:
        """Advance alpha, u, omega and the explicit observers by one step of ``dt`` [s] from
        the last :meth:`evaluate`, with the input applied over the step: :meth:`applied_input`
        before this call (``applied = "sampled"``) or after it (``"updated"``; the observers
        then take that input). Implicit observers step at the next :meth:`evaluate`, on the
        new sample, over this ``dt``."""
        self._stepper().advance(dt)

    def _stepper(self) -> Any:
        if self._python_step is None:
            from ..stepper import ControllerStepper  # the loop's own steps, from Python

            self._python_step = ControllerStepper(self, self.kernel_mode)
        return self._python_step

    def dalpha(self) -> list[float]:
        """dalpha_i/dt from the last :meth:`evaluate` (Remark 3)."""
        return [float(v) for v in self.dalpha_state]


def fadi_controller(
    system: PureFeedbackSystem,
    gains: ControllerGains,
    observers: FTDOBank,
    alpha0: Sequence[float],
    u0: float | Sequence[float],
    omega0: float | Sequence[float] = 0.0,
    compensate_saturation: bool = True,
    antiwindup: AntiWindup | None = None,
    discretization: str = "euler",
    coupling: str = "none",
    applied: str = "sampled",
) -> ADIController:
    """The paper's FADI controller: FTDOs, modified ADI and the omega compensator.

    ``compensate_saturation=False`` drops omega and ``antiwindup`` adds an anti-windup of u;
    both are departures from the paper, as are ``discretization = "implicit"`` and
    ``applied = "updated"``.
    """
    return ADIController(system, gains, observers, alpha0, u0, omega0,
                         compensate_saturation=compensate_saturation, saturate_output=True,
                         antiwindup=antiwindup, discretization=discretization,
                         coupling=coupling, applied=applied)


def abb_controller(
    system: PureFeedbackSystem,
    gains: ControllerGains,
    alpha0: Sequence[float],
    u0: float | Sequence[float],
    antiwindup: AntiWindup | None = None,
    discretization: str = "euler",
    coupling: str = "none",
    applied: str = "sampled",
) -> ADIController:
    """ABB baseline: the same ADI backstepping, no observers, no omega, unsaturated input
    (an anti-windup other than ``none`` is refused: there is no saturation to wind up)."""
    return ADIController(system, gains, None, alpha0, u0, 0.0,
                         compensate_saturation=False, saturate_output=False,
                         antiwindup=antiwindup, discretization=discretization,
                         coupling=coupling, applied=applied)
