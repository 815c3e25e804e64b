"""Super-twisting sliding-mode control, one loop per input (decentralized): a baseline.

The super-twisting algorithm (Levant 1993) drives a sliding variable s of relative degree one,
s' = b0 u + phi with |phi'| <= L, to s = s' = 0 in finite time without the chattering of a
first-order sliding mode: the input is continuous,

    u = (-k_1 |s|^(1/2) sign(s) + w) / b0,     w' = -k_2 sign(s),

with the gains of Moreno & Osorio (2012) for the bound L: k_1 = 1.5 sqrt(L), k_2 = 1.1 L. Per
chain of N states, s is built from the tracking error e = y - y_r and its derivatives so that
the input enters s' (relative degree one):

    s = (d/dt + lam)^(N-1) e:   N = 1: e;  N = 2: e' + lam e;  N = 3: e'' + 2 lam e' + lam^2 e

with lam = omega_c, and the rates of y from the nominal model at the measured state: y' =
f_1, y'' = df_1/dx_1 f_1 + df_1/ds_1 f_2 (central differences; the pure-feedback chain's own
derivative); y_r'' is the reference rate's difference over the step. b0 is LADRC's rule at
order N (the full chain: the arm's 1/(D L_a)). The input is saturated at +-M like every
controller's, and w is held within b0 M (an integrator beyond what the input can apply only
winds up). w is stepped by explicit Euler at the loop's step.
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.jit import template
from ..keys import ControlTiming, key
from ..loops import B_PART, DV_PART, sys_f
from ..parts import Block, ControllerCode
from . import ControllerKind, register
from .ladrc import adopt, b0_rule, check_bandwidth

#: Per chain (m,): ``k1``, ``k2``, ``lam`` [1/s], ``b0``, ``M``, ``wmax`` = b0 M (w's bound),
#: ``y`` (the output state), ``order`` (1 or 2).
StaParams = namedtuple("StaParams", ["k1", "k2", "lam", "b0", "M", "wmax", "y", "order"])
#: ``s`` the sliding variable, ``w`` the integral term, ``u`` the raw input, ``dr`` the
#: reference rate at the last sample (m,) each.
StaState = namedtuple("StaState", ["s", "w", "u", "dr"])
#: ``slots`` (n,): the model's slot values at the sample (x_(k+1); 0 at the tops).
StaWork = namedtuple("StaWork", ["slots"])


@template("ctrl_sample")
def sta_sample(CP, CS, CW, W, EX, xm, dt, first, updated):
    """s of every chain, then u = (-k_1 |s|^(1/2) sign(s) + w) / b0 and sat(u). The rates of
    y come from the nominal f_i at the measured state: y' = f_i, y'' = df_i/dx_i f_i +
    df_i/ds_i f_(i+1) (central differences); y_r'' from the reference rate's difference over
    the step."""
    n = xm.shape[0]
    for k in range(n - 1):
        CW.slots[k] = xm[k + 1]
    CW.slots[n - 1] = 0.0
    for c in range(CS.u.shape[0]):
        i = CP.y[c]
        lam = CP.lam[c]
        e = xm[i] - W.y_ref[c]
        s = e
        if CP.order[c] >= 2:
            yd = sys_f(i, xm, CW.slots, EX.pc)
            ed = yd - W.dy_ref[c]
            s = ed + lam * e
            if CP.order[c] == 3:
                x0, s0 = xm[i], CW.slots[i]
                hx, hs = 1e-6 * max(1.0, abs(x0)), 1e-6 * max(1.0, abs(s0))
                xm[i] = x0 + hx
                fp = sys_f(i, xm, CW.slots, EX.pc)
                xm[i] = x0 - hx
                fm = sys_f(i, xm, CW.slots, EX.pc)
                xm[i] = x0
                CW.slots[i] = s0 + hs
                gp = sys_f(i, xm, CW.slots, EX.pc)
                CW.slots[i] = s0 - hs
                gm = sys_f(i, xm, CW.slots, EX.pc)
                CW.slots[i] = s0
                ydd = ((fp - fm) / (2.0 * hx) * yd
                       + (gp - gm) / (2.0 * hs) * sys_f(i + 1, xm, CW.slots, EX.pc))
                rdd = 0.0 if first else (W.dy_ref[c] - CS.dr[c]) / dt
                s = (ydd - rdd) + 2.0 * lam * ed + lam * lam * e
        CS.dr[c] = W.dy_ref[c]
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
        The nominal model: the rates of y in s, the limits.
    order : int
        N, the chains' length: s = (d/dt + lam)^(N-1) e (1..3).
    lam : float
        The sliding surface's (N-1)-fold pole [1/s].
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
        self.state = StaState(np.zeros(m), np.zeros(m), np.zeros(m), np.zeros(m))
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
        from .ladrc import _per_s

        unit = [s.state_units[s.cstart[c]] for c in range(m)]
        su = [_per_s(u, self.order - 1) for u in unit]  # s: e^(order-1) + ...
        wu = [_per_s(u, self.order) for u in unit]
        return (Block("sliding", tuple(f"s{t}" for t in tag), tuple(su), "sliding variable"),
                Block("twisting", tuple(f"w{t}" for t in tag), tuple(wu), "integral term"))

    def meta(self) -> dict[str, Any]:
        return {"sta": self.gains}


@dataclass(frozen=True, kw_only=True)
class StaSection(ControlTiming):
    """The keys of ``controller.kind = "sta"``."""

    kind: str = key("str", "sta", "-", "`sta`: super-twisting sliding mode "
                    "(docs/BASELINES.md).")
    order: int = key("int", 0, "-",
                     "r of the sliding variable s = (d/dt + lambda)^(r-1) e, which has relative "
                     "degree one when r is the chain's length (1..3; the rates of y from the "
                     "nominal f_i of the measured state); 0: the chain's length.")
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
    lengths = set(system.chain_lengths)
    order = c.order or max(lengths)
    if len(lengths) > 1 or order != max(lengths) or order > 3:
        raise ValueError(f"controller.order: super-twisting needs a sliding variable of "
                         f"relative degree one: s = (d/dt + lambda)^(r-1) e with r the chain's "
                         f"length ({', '.join(str(v) for v in sorted(lengths))}; r <= 3 here), "
                         f"got r = {order} (relative degree {max(lengths) - order + 1})")
    check_bandwidth(c.omega_c)
    b0 = list(c.b0) or [b0_rule(system, spec.initial.x, ch, order) for ch in range(m)]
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
    return StaController(system, order, c.omega_c, L, b0)


def space(sc: Any) -> Any:
    """Super-twisting's gains: the surface's pole lambda = omega_c [rad/s] and each chain's
    bound L (k_1, k_2 follow from it: Moreno & Osorio), a decade either side of the rule's."""
    from .space import Space, around, per_entry

    g = sc.make_controller().gains
    lists: dict[str, tuple[float, ...]] = {}
    dims = [around("controller.omega_c", g["lambda"], "rad/s"),
            *per_entry("controller.L", g["L"], "unit of s / s^2", lists)]
    return Space(tuple(dims), (), lists)


KIND = register(ControllerKind("sta", "super-twisting sliding mode on s = (d/dt + lambda)^(N-1) e, "
                               "decentralized (Levant 1993; Moreno & Osorio 2012)", StaSection,
                               build, adopt, space))
