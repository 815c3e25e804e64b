"""Super-twisting sliding-mode control, one loop per input (decentralized): a baseline.

The super-twisting algorithm (Levant 1993) drives a sliding variable s of relative degree one,
s' = b0 u + phi with |phi'| <= L, to s = s' = 0 in finite time without the chattering of a
first-order sliding mode: the input is continuous,

    u = (-k_1 |s|^(1/2) sign(s) + w) / b0,     w' = -k_2 sign(s),

with the gains of Moreno & Osorio (2012) for the bound L: k_1 = 1.5 sqrt(L), k_2 = 1.1 L. Per
chain, s is built from the tracking error e = y - y_r and, for ``order`` 2, its rate through
the nominal model's first channel (y' = f_1(x, x_2), what a measured state gives):

    order 1:  s = e                          (the chain's input enters s' where N = 1)
    order 2:  s = (f_1 - y_r') + lam e,      lam = omega_c

so s has relative degree one in the model y^(order) = b0 u + f of LADRC's rule (b0 likewise);
the stages a longer chain adds above (the arm's current for order 2) act as the fast
unmodelled dynamics every practical sliding mode meets. The input is saturated at +-M like
every controller's, and w is held within b0 M (an integrator beyond what the input can apply
only winds up). w is stepped by explicit Euler at the loop's step.
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.jit import template
from ..keys import key
from ..loops import B_PART, DV_PART, sys_f
from ..parts import Block, ControllerCode
from . import ControllerKind, register
from .ladrc import adopt, b0_rule, check_bandwidth

#: Per chain (m,): ``k1``, ``k2``, ``lam`` [1/s], ``b0``, ``M``, ``wmax`` = b0 M (w's bound),
#: ``y`` (the output state), ``order`` (1 or 2).
StaParams = namedtuple("StaParams", ["k1", "k2", "lam", "b0", "M", "wmax", "y", "order"])
#: ``s`` the sliding variable, ``w`` the integral term, ``u`` the raw input (m,) each.
StaState = namedtuple("StaState", ["s", "w", "u"])
#: ``slots`` (n,): the model's slot values at the sample (x_(k+1); 0 at the tops).
StaWork = namedtuple("StaWork", ["slots"])


@template("ctrl_sample")
def sta_sample(CP, CS, CW, W, EX, xm, dt, first, updated):
    """s from the error (and, for order 2, its rate y' = f_1 of the measured state), then
    u = (-k_1 |s|^(1/2) sign(s) + w) / b0 and sat(u)."""
    n = xm.shape[0]
    for k in range(n - 1):
        CW.slots[k] = xm[k + 1]
    CW.slots[n - 1] = 0.0
    for c in range(CS.u.shape[0]):
        i = CP.y[c]
        e = xm[i] - W.y_ref[c]
        if CP.order[c] == 2:
            s = sys_f(i, xm, CW.slots, EX.pc) - W.dy_ref[c] + CP.lam[c] * e
        else:
            s = e
        CS.s[c] = s
        sign = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
        v = (-CP.k1[c] * math.sqrt(abs(s)) * sign + CS.w[c]) / CP.b0[c]
        CS.u[c] = v
        W.u_applied[c] = min(max(v, -CP.M[c]), CP.M[c])
    return 0


@template("ctrl_advance")
def sta_advance(CP, CS, CW, W, EX, xm, dt, updated):
    """w' = -k_2 sign(s) over the step (explicit Euler), held within b0 M."""
    for c in range(CS.u.shape[0]):
        s = CS.s[c]
        sign = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
        w = CS.w[c] - dt * CP.k2[c] * sign
        CS.w[c] = min(max(w, -CP.wmax[c]), CP.wmax[c])
    return 0


@template("ctrl_record")
def sta_record(out, j, O, CS, CW):
    """Blocks ``sliding`` (s) and ``twisting`` (w), per chain."""
    for c in range(CS.u.shape[0]):
        out[j, O[B_PART] + c] = CS.s[c]
        out[j, O[B_PART + 1] + c] = CS.w[c]


@template("ctrl_bad")
def sta_bad(B, CS):
    for c in range(CS.u.shape[0]):
        if not (-B < CS.s[c] < B):
            return True
    return False


@template("ctrl_which")
def sta_which(B, CS, info):
    for c in range(CS.u.shape[0]):
        if not (-B < CS.s[c] < B):
            info[0], info[1], info[2] = DV_PART, c, CS.s[c]
            return True
    return False


def moreno_osorio(L: float) -> tuple[float, float]:
    """(k_1, k_2) = (1.5 sqrt(L), 1.1 L) for |phi'| <= L (Moreno & Osorio 2012, the classical
    choice that their Lyapunov function proves finite-time convergent)."""
    return 1.5 * math.sqrt(L), 1.1 * L


class StaController:
    """Super-twisting on every chain of ``system`` (see the module's docstring).

    Parameters
    ----------
    system : PureFeedbackSystem
        The nominal model: f_1 for s' rate, b0 by LADRC's rule, the limits.
    order : int
        1: s = e; 2: s = e' + lam e (needs a chain of 2 or more states).
    lam : float
        The sliding surface's pole [1/s] (order 2).
    L : sequence of float
        Each chain's bound on |phi'| [unit of s / s^2].
    b0 : sequence of float
        Each chain's input gain in s'.
    """

    name = "sta"

    def __init__(self, system: Any, order: int, lam: float, L: Any, b0: Any) -> None:
        m = system.m
        self.system, self.updated, self.order = system, False, int(order)
        L = np.broadcast_to(np.atleast_1d(np.asarray(L, dtype=float)), (m,)).copy()
        b0 = np.asarray(b0, dtype=float)
        k = np.array([moreno_osorio(v) for v in L])
        M = np.array(system.limits, dtype=float)
        self.params = StaParams(k[:, 0].copy(), k[:, 1].copy(), np.full(m, float(lam)), b0, M,
                                np.abs(b0) * M, np.array(system.cstart, dtype=np.int64),
                                np.full(m, self.order, dtype=np.int64))
        self.state = StaState(np.zeros(m), np.zeros(m), np.zeros(m))
        self.work = StaWork(np.zeros(system.n))
        self.gains = {"order": self.order, "lambda": float(lam), "L": L.tolist(),
                      "k1": k[:, 0].tolist(), "k2": k[:, 1].tolist(), "b0": b0.tolist()}

    def loop_code(self) -> ControllerCode:
        return ControllerCode((sta_sample, sta_advance, sta_record, sta_bad, sta_which),
                              model=self.system)

    def loop_args(self) -> tuple[Any, Any, Any]:
        return self.params, self.state, self.work

    def blocks(self) -> tuple[Block, ...]:
        s, m = self.system, self.system.m
        tag = [f"{c + 1}" if m > 1 else "" for c in range(m)]
        unit = [s.state_units[s.cstart[c]] for c in range(m)]
        su = [u if self.order == 1 else (f"{u}/s" if u not in ("-", "1") else "1/s")
              for u in unit]
        wu = [f"{u}/s" if u not in ("-", "1") else "1/s" for u in su]
        return (Block("sliding", tuple(f"s{t}" for t in tag), tuple(su), "sliding variable"),
                Block("twisting", tuple(f"w{t}" for t in tag), tuple(wu), "integral term"))

    def meta(self) -> dict[str, Any]:
        return {"sta": self.gains}


@dataclass(frozen=True, kw_only=True)
class StaSection:
    """The keys of ``controller.kind = "sta"``."""

    kind: str = key("str", "sta", "-", "`sta`: super-twisting sliding mode "
                    "(docs/BASELINES.md).")
    order: int = key("int", 2, "-",
                     "The sliding variable: 1, s = e (a chain of one state); 2, s = e' + "
                     "lambda e, e' from the nominal f_1 of the measured state.")
    omega_c: float = key("float", 0.0, "rad/s",
                         "lambda = omega_c (the surface's pole) and L's scale; 0: the "
                         "geometric mean of the FADI gains k_i of the scenario switched "
                         "from.")
    L: tuple[float, ...] = key("list[float]", [], "unit of s / s^2",
                               "Bound on |phi'| in s' = b0 u + phi per chain; empty: the "
                               "rule's, L = b0 M omega_c (the input's full authority over "
                               "1/omega_c).")
    b0: tuple[float, ...] = key("list[float]", [], "unit of s' / unit of u",
                                "Each chain's input gain in s'; empty: LADRC's rule at the "
                                "sliding variable's order.")


def build(spec: Any, nominal: Any) -> StaController:
    c = spec.controller
    system = nominal.system
    m = system.m
    if c.order not in (1, 2):
        raise ValueError(f"controller.order: super-twisting here needs a sliding variable of "
                         f"relative degree one, s = e (1) or s = e' + lambda e (2); got "
                         f"{c.order}")
    for ch in range(m):
        if system.chain_lengths[ch] < c.order:
            raise ValueError(f"controller.order: {c.order} needs a chain of {c.order} states; "
                             f"chain {ch + 1} has {system.chain_lengths[ch]}")
    check_bandwidth(c.omega_c)
    b0 = list(c.b0) or [b0_rule(system, spec.initial.x, ch, c.order) for ch in range(m)]
    if len(b0) != m or any(v == 0 for v in b0):
        raise ValueError(f"controller.b0: expected {m} non-zero entries, got {b0}")
    M = np.array(system.limits, dtype=float)
    if c.L:
        L = list(c.L)
        if len(L) != m or any(not v > 0 for v in L):
            raise ValueError(f"controller.L: expected {m} bounds > 0, got {L}")
    else:
        if not np.isfinite(M).all():
            raise ValueError("controller.L: the rule's L = b0 M omega_c needs a saturated "
                             "input; give controller.L")
        L = [abs(b) * Mc * c.omega_c for b, Mc in zip(b0, M, strict=True)]
    return StaController(system, c.order, c.omega_c, L, b0)


KIND = register(ControllerKind("sta", "super-twisting sliding mode on s = e' + lambda e, "
                               "decentralized (Levant 1993; Moreno & Osorio 2012)", StaSection,
                               build, adopt))
