"""Linear ADRC of any order n, one loop per input (decentralized): a baseline beside FADI.

The model of each chain is n integrators from the input, y^(n) = b0 u + f, with f (the total
disturbance: every mismatch, coupling and external input) an extended state. A discrete
extended state observer (ESO) of order n + 1 estimates (y, y', ..., y^(n-1), f); the control
cancels f and places the closed loop's n poles at -omega_c (Gao 2003, bandwidth
parameterization):

    u_k = (k_0 (r_k - x^_1) + k_1 (ff r'_k - x^_2) + ... - k_(n-1) x^_n - x^_(n+1)) / b0,
    s^n + k_(n-1) s^(n-1) + ... + k_0 = (s + omega_c)^n

with ``ff`` the reference-rate feedforward (``controller.feedforward``; pyadrc's form has
none). The ESO is stepped in the "current observer" form of Miklosovic, Radke & Gao (2006)
that Herbst (2013) and pyadrc's ``StateSpace`` use: with the exact discretization (A_d, B_d,
C) of the integrator chain at the control step h,

    x^_k = (A_d - L C A_d) x^_(k-1) + (B_d - L C B_d) u_(k-1) + L y_k,

its n + 1 poles all at z = exp(-omega_o h), omega_o = k_eso omega_c. For n = 1, 2, L is
the closed form of Herbst (2013), which pyadrc uses; beyond, Ackermann's formula in the
coordinates x_i h^(i-1), where the matrices do not depend on h, with (A - z I)^(n+1) expanded
about the identity so that no digit is lost at h = 1e-5 s (tests/test_baselines.py checks
the poles exactly, and Ackermann's against the closed forms).

b0 follows from the nominal model by a written rule (:func:`b0_rule`), and omega_c from the
FADI gains of the scenario (:func:`adopt`), docs/BASELINES.md.
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.jit import template
from ..keys import ControlTiming, key
from ..loops import B_PART, DV_PART
from ..parts import Block, ControllerCode
from . import ControllerKind, register

#: The ESO's matrices per chain c: ``oA`` (m, q, q) = A_d - L C A_d, ``oB`` (m, q) = B_d - L C
#: B_d, ``L`` (m, q); the control's weights ``w`` (m, q) (u = kr r + kd r' - w . x^) with
#: ``kr`` (m,) = k_0 / b0 and ``kd`` (m,) = k_1 / b0 where the reference rate is fed forward;
#: ``M`` (m,) the limits; ``y`` (m,) the output state of each chain. q = n + 1.
LadrcParams = namedtuple("LadrcParams", ["oA", "oB", "L", "w", "kr", "kd", "M", "y"])
#: ``xhat`` (m, q) the ESO's states, ``u`` (m,) the raw input, ``u_prev`` (m,) the input the
#: plant held over the last step (what the ESO integrates).
LadrcState = namedtuple("LadrcState", ["xhat", "u", "u_prev"])
LadrcWork = namedtuple("LadrcWork", ["tmp"])


@template("ctrl_sample")
def ladrc_sample(CP, CS, CW, W, EX, xm, dt, first, updated):
    """Each chain's ESO step from y_k and u_(k-1), then u_k and sat(u_k). At the first sample
    the ESO starts at (y_0, 0, ..., 0): the bumpless start."""
    m, q = CS.xhat.shape
    for c in range(m):
        y = xm[CP.y[c]]
        if first:
            for i in range(q):
                CS.xhat[c, i] = 0.0
            CS.xhat[c, 0] = y
        for i in range(q):
            acc = CP.oB[c, i] * CS.u_prev[c] + CP.L[c, i] * y
            for j in range(q):
                acc += CP.oA[c, i, j] * CS.xhat[c, j]
            CW.tmp[i] = acc
        v = CP.kr[c] * W.y_ref[c] + CP.kd[c] * W.dy_ref[c]
        for i in range(q):
            CS.xhat[c, i] = CW.tmp[i]
            v -= CP.w[c, i] * CW.tmp[i]
        CS.u[c] = v
        W.u_applied[c] = min(max(v, -CP.M[c]), CP.M[c])
    return 0


@template("ctrl_advance")
def ladrc_advance(CP, CS, CW, W, EX, xm, dt, updated):
    """The ESO integrates the input the plant holds over the step (sat u)."""
    for c in range(CS.u.shape[0]):
        CS.u_prev[c] = W.u_applied[c]
    return 0


@template("ctrl_record")
def ladrc_record(out, j, O, CS, CW):
    """Block ``eso``: every chain's (y^, y'^, ..., f^)."""
    m, q = CS.xhat.shape
    for c in range(m):
        for i in range(q):
            out[j, O[B_PART] + c * q + i] = CS.xhat[c, i]


@template("ctrl_bad")
def ladrc_bad(B, CS):
    """An ESO state beyond the divergence bound (or not finite)."""
    m, q = CS.xhat.shape
    for c in range(m):
        for i in range(q):
            if not (-B < CS.xhat[c, i] < B):
                return True
    return False


@template("ctrl_which")
def ladrc_which(B, CS, info):
    m, q = CS.xhat.shape
    for c in range(m):
        for i in range(q):
            if not (-B < CS.xhat[c, i] < B):
                info[0], info[1], info[2] = DV_PART, c * q + i, CS.xhat[c, i]
                return True
    return False


# ---------------------------------------------------------------- design (Python)
def chain_matrices(n: int, h: float, b0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A_d (q, q), B_d (q,), C (q,) of n integrators with input gain b0 and an extended
    state, held over h [s]: A_d[i, j] = h^(j-i) / (j-i)!, B_d[i] = b0 h^(n-i) / (n-i)!
    (i < n), B_d[n] = 0, C = e_0."""
    q = n + 1
    A = np.zeros((q, q))
    for i in range(q):
        for j in range(i, q):
            A[i, j] = h ** (j - i) / math.factorial(j - i)
    B = np.array([b0 * h ** (n - i) / math.factorial(n - i) for i in range(n)] + [0.0])
    C = np.zeros(q)
    C[0] = 1.0
    return A, B, C


def observer_gain(n: int, h: float, z: float) -> np.ndarray:
    """L (q,) placing every pole of A_d - L C A_d at ``z``: for n = 1, 2 Herbst's closed
    forms; beyond, Ackermann's formula for the pair (A_d, C A_d) in the scaled coordinates
    x_i h^(i-1), where A_d's entries are 1/(j-i)! (well conditioned at any h)."""
    if n == 1:  # Herbst (2013)'s closed forms, to the last bit where they exist
        return np.array([1 - z ** 2, (1 / h) * (1 - z) ** 2])
    if n == 2:
        return np.array([1 - z ** 3, (3 / (2 * h)) * (1 - z) ** 2 * (1 + z),
                         (1 / h ** 2) * (1 - z) ** 3])
    return ackermann_gain(n, h, z)


def ackermann_gain(n: int, h: float, z: float) -> np.ndarray:
    """:func:`observer_gain` by Ackermann's formula, for any n.

    phi(A) = (A - z I)^q is expanded about the identity, A = I + N with N nilpotent and
    a = 1 - z = -expm1(-omega_o h): phi = sum_k binom(q, k) a^(q-k) N^k, every term of the
    size of the result (expanding in powers of A instead sums O(1) terms to a result of size
    a^q and loses every digit at h = 1e-5 s)."""
    q = n + 1
    As, _, C = chain_matrices(n, 1.0, 0.0)  # h = 1: the scaled chain
    Nil = As - np.eye(q)
    a = 1.0 - z
    Ca = C @ As
    O = np.array([Ca @ np.linalg.matrix_power(As, k) for k in range(q)])
    phi = sum(math.comb(q, k) * a ** (q - k) * np.linalg.matrix_power(Nil, k)
              for k in range(q + 1))
    e = np.zeros(q)
    e[-1] = 1.0
    Ls = phi @ np.linalg.solve(O, e)
    return Ls / np.array([h ** i for i in range(q)])


def controller_weights(n: int, omega_c: float) -> np.ndarray:
    """k_0 ... k_(n-1) of (s + omega_c)^n = s^n + k_(n-1) s^(n-1) + ... + k_0."""
    return np.array([math.comb(n, i) * omega_c ** (n - i) for i in range(n)])


def b0_rule(system: Any, x0: Any, chain: int, n: int) -> float:
    """b0 of chain ``chain`` for an order-n model, from the nominal f_i at x0 and zero input
    (docs/BASELINES.md): the slot gains of the chain's first n stages (s_i: the next state, or
    the input at the top), times the static gain of the stages the model leaves out (settled:
    f_k = 0), for a chain of N stages starting at x_1:

        b0 = prod_(i=1..n) df_i/ds_i  *  prod_(k=n+1..N) (-df_k/ds_k) / (df_k/dx_k)

    The arm: n = 3 gives 1/(D L_a); n = 2 leaves the current out, settled at V/R, and gives
    1/(D R), the motor's K_tau/(R J) through the gear. Central differences of 1e-6 (relative).
    """
    start = system.cstart[chain]
    N = system.chain_lengths[chain]
    if not 1 <= n <= N:
        raise ValueError(f"controller.order: {n} is beyond chain {chain + 1}'s {N} states "
                         f"(1..{N})")
    ds, dx = stage_gains(system, x0, chain)
    b0 = 1.0
    for i in range(n):
        b0 *= ds[i]
    for k in range(n, N):
        if dx[k] == 0.0:
            raise ValueError(f"controller.order: {n} leaves out stage x{start + k + 1}, "
                             f"which has no static gain (df/dx{start + k + 1} = 0): use order "
                             f"{N}")
        b0 *= -ds[k] / dx[k]
    if not math.isfinite(b0) or b0 == 0.0:
        raise ValueError(f"controller.b0: the nominal model gives b0 = {b0:g} for chain "
                         f"{chain + 1}; give controller.b0")
    return b0


def stage_gains(system: Any, x0: Any, chain: int) -> tuple[list[float], list[float]]:
    """(df_k/ds_k, df_k/dx_k) of each stage k of chain ``chain`` at x0 and zero input: the
    gain of its slot (the next state, or the input at the top) and of its own state, by
    central differences of 1e-6 (relative)."""
    start, N = system.cstart[chain], system.chain_lengths[chain]
    x = np.array(x0, dtype=float)
    s = np.array(system.slots(x, np.zeros(system.m)))

    def dfds(k: int) -> float:
        h = 1e-6 * max(1.0, abs(s[k]))
        return (system.f(k, x, s[k] + h) - system.f(k, x, s[k] - h)) / (2 * h)

    def dfdx(k: int) -> float:
        h = 1e-6 * max(1.0, abs(x[k]))
        xp, xn = x.copy(), x.copy()
        xp[k] += h
        xn[k] -= h
        return (system.f(k, xp, s[k]) - system.f(k, xn, s[k])) / (2 * h)

    ks = range(start, start + N)
    return [dfds(k) for k in ks], [dfdx(k) for k in ks]


class LadrcController:
    """Linear ADRC of order n on every chain of ``system`` (see the module's docstring).

    Parameters
    ----------
    system : PureFeedbackSystem
        The nominal model (outputs, units, limits, and b0 by the rule).
    order : int
        n, the integrators of the model (1 .. the chain's length).
    omega_c : float
        Closed-loop bandwidth [rad/s]: n poles at -omega_c.
    k_eso : float
        omega_o / omega_c (the observer's n + 1 poles at -omega_o).
    h : float
        The control step [s] (the loop's step).
    x0 : sequence of float
        The initial state, where b0's rule reads the model.
    b0 : sequence of float, optional
        Each chain's b0 instead of the rule's.
    feedforward : bool
        Feed the reference's rate forward (k_1 r'), where n >= 2.
    u0 : sequence of float
        The input held before the first sample.
    """

    name = "ladrc"

    def __init__(self, system: Any, order: int, omega_c: float, k_eso: float, h: float,
                 x0: Any, b0: Any = (), feedforward: bool = True, u0: Any = ()) -> None:
        m, n, q = system.m, int(order), int(order) + 1
        self.system, self.order, self.updated = system, n, False
        self.b0 = [float(v) for v in b0] if len(b0) else [float(b0_rule(system, x0, c, n))
                                                         for c in range(m)]
        if len(self.b0) != m:
            raise ValueError(f"controller.b0: expected {m} entries (one per input), got "
                             f"{len(self.b0)}")
        z = math.exp(-k_eso * omega_c * h)
        k = controller_weights(n, omega_c)
        oA, oB, L, w = (np.zeros((m, q, q)), np.zeros((m, q)), np.zeros((m, q)),
                        np.zeros((m, q)))
        kd = np.zeros(m)
        for c in range(m):
            A, B, C = chain_matrices(n, h, self.b0[c])
            L[c] = observer_gain(n, h, z)
            oA[c] = A - np.outer(L[c], C @ A)
            oB[c] = B - L[c] * (C @ B)
            w[c, :n] = k / self.b0[c]
            w[c, n] = 1.0 / self.b0[c]
            if feedforward and n >= 2:  # k_1 (r' - x^_2) in place of -k_1 x^_2
                kd[c] = k[1] / self.b0[c]
        self.params = LadrcParams(oA, oB, L, w, k[0] / np.array(self.b0), kd,
                                  np.array(system.limits, dtype=float),
                                  np.array(system.cstart, dtype=np.int64))
        u_prev = np.broadcast_to(np.atleast_1d(np.asarray(u0, dtype=float)), (m,)).copy() \
            if np.size(u0) else np.zeros(m)
        self.state = LadrcState(np.zeros((m, q)), np.zeros(m), u_prev)
        self.work = LadrcWork(np.zeros(q))
        self.omega_c, self.k_eso, self.h = float(omega_c), float(k_eso), float(h)

    def loop_code(self) -> ControllerCode:
        return ControllerCode((ladrc_sample, ladrc_advance, ladrc_record, ladrc_bad,
                               ladrc_which))

    def loop_args(self) -> tuple[Any, Any, Any]:
        return self.params, self.state, self.work

    def blocks(self) -> tuple[Block, ...]:
        """``eso``: per chain (y^, y^', ..., f^), y in the unit of the chain's output."""
        sys_, n, m = self.system, self.order, self.system.m
        labels, units = [], []
        for c in range(m):
            tag = f"{c + 1}" if m > 1 else ""
            u0 = sys_.state_units[sys_.cstart[c]]
            for i in range(n):
                labels.append(f"y{tag}_hat" if i == 0 else f"y{tag}_hat_d{i}")
                units.append(_per_s(u0, i))
            labels.append(f"f{tag}_hat")
            units.append(_per_s(u0, n))
        return (Block("eso", tuple(labels), tuple(units), "extended state observer"),)

    def meta(self) -> dict[str, Any]:
        return {"ladrc": {"order": self.order, "omega_c": self.omega_c, "k_eso": self.k_eso,
                          "b0": self.b0, "h": self.h}}


def _per_s(unit: str, power: int) -> str:
    if power == 0:
        return unit
    return f"{unit}/s" if power == 1 else f"{unit}/s^{power}"


@dataclass(frozen=True, kw_only=True)
class LadrcSection(ControlTiming):
    """The keys of ``controller.kind = "ladrc"``."""

    kind: str = key("str", "ladrc", "-", "`ladrc`: linear ADRC (docs/BASELINES.md).")
    order: int = key("int", 2, "-",
                     "n: the ESO's model is n integrators from the input (1 .. the chain's "
                     "length; the arm: 2 leaves the motor's lag to the ESO, 3 models it).")
    omega_c: float = key("float", 0.0, "rad/s",
                         "Closed-loop bandwidth: n poles at -omega_c. 0: by the rule, the "
                         "geometric mean of the FADI gains k_i of the scenario switched "
                         "from (docs/BASELINES.md).")
    k_eso: float = key("float", 10.0, "-",
                       "Observer bandwidth over omega_c (omega_o = k_eso omega_c; Herbst's "
                       "practice: 3-10).")
    b0: tuple[float, ...] = key("list[float]", [], "unit of y / (s^n unit of u)",
                                "Each chain's input gain; empty: from the nominal model by "
                                "the rule of docs/BASELINES.md.")
    feedforward: bool = key("bool", True, "-",
                            "Feed the reference's rate forward (k_1 r'; n >= 2). pyadrc's "
                            "form has none.")


def adopt(adi: dict[str, Any]) -> dict[str, Any]:
    """omega_c from the FADI gains k_i of the scenario switched from: their geometric mean
    (the bandwidth whose n-fold pole has the product of FADI's error poles)."""
    k = adi.get("k")
    if isinstance(k, list) and k and all(isinstance(v, (int, float)) and v > 0 for v in k):
        return {"omega_c": float(np.prod(k)) ** (1.0 / len(k))}
    return {}


def check_bandwidth(omega_c: float, or_else: str = "") -> None:
    """A ValueError naming ``controller.omega_c`` unless it is > 0 rad/s (its default 0 takes
    the rule's value only where a FADI scenario is switched to a baseline)."""
    if not omega_c > 0:
        raise ValueError(f"controller.omega_c: must be > 0 rad/s, got {omega_c:g} (0 takes "
                         f"the rule's value only when switching from a FADI scenario){or_else}")


def build(spec: Any, nominal: Any) -> LadrcController:
    from ..scenario.sampling import control_dt

    c = spec.controller
    check_bandwidth(c.omega_c)
    if c.k_eso <= 0:
        raise ValueError(f"controller.k_eso: must be > 0, got {c.k_eso:g}")
    if c.order < 1:
        raise ValueError(f"controller.order: must be >= 1, got {c.order}")
    if any(not v != 0 for v in c.b0):
        raise ValueError(f"controller.b0: must be non-zero, got {list(c.b0)}")
    return LadrcController(nominal.system, c.order, c.omega_c, c.k_eso, control_dt(spec),
                           spec.initial.x, c.b0, c.feedforward, spec.initial.u)


def space(sc: Any) -> Any:
    """LADRC's gains: the bandwidth omega_c [rad/s], the observer's k_eso (omega_o / omega_c,
    1.5 .. 30: an observer faster than the loop) and each chain's input gain b0 (a factor 3
    either side of the rule's: the ESO absorbs the rest)."""
    from .space import Dim, Space, around

    ctrl = sc.make_controller()
    lists = {"controller.b0": tuple(ctrl.b0)}
    dims = [around("controller.omega_c", ctrl.omega_c, "rad/s"),
            Dim("controller.k_eso", 1.5, 30.0, True, "-", ctrl.k_eso)]
    dims += [around(f"controller.b0[{c}]", b, "unit of y / (s^n unit of u)", 3.0)
             if b > 0 else Dim(f"controller.b0[{c}]", 3.0 * b, b / 3.0, False,
                               "unit of y / (s^n unit of u)", b)
             for c, b in enumerate(ctrl.b0)]
    return Space(tuple(dims), (), lists)


KIND = register(ControllerKind("ladrc", "linear ADRC of order n, decentralized (Gao 2003; "
                               "current-observer ESO)", LadrcSection, build, adopt, space))
