"""PID in parallel form with anti-windup, one loop per input (decentralized): a baseline.

Per chain, on its output y with reference r, sampled every h (Astrom & Hagglund 2006,
"Advanced PID Control", ch. 3 and 13):

    P_k = K_p (b r_k - y_k)                                   setpoint weight b
    D_k = T_f/(T_f + h) D_(k-1) - K_d/(T_f + h) ((y_k - c r_k) - (y_(k-1) - c r_(k-1)))
                                                              on the measurement, filtered,
                                                              T_f = K_d/(K_p N)
    v_k = P_k + I_k + D_k,   u_k = sat(v_k)

and the integral with one of the anti-windups:

- ``backcalc``: I_(k+1) = I_k + h (K_i e_k + (u_k - v_k)/T_t), e = r - y: the
  saturation's excess bleeds the integrator with the tracking time T_t;
- ``clamp``: I_k = clamp(I_(k-1) + K_i h e_k, -M, M) before v_k, the integral held within
  the limits (simple-pid's form: tests/test_baselines.py equals it to 1e-12 with N = inf);
- ``none``: I_(k+1) = I_k + K_i h e_k.

With ``bumpless`` the integral starts at u0 - P_0 - D_0, so that the first input is the one
held before the loop started (initial.u); under ``clamp`` that start is held within the
limits too, so the transfer is bumpless only where |u0 - P_0 - D_0| <= M. N = inf drops the
filter (D from the raw difference). The default gains follow from a written rule
(:func:`rule_gains`, docs/BASELINES.md).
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
from .ladrc import adopt, b0_rule, check_bandwidth

#: Per chain (m,): gains ``kp``, ``ki``, ``kd``, setpoint weights ``b``, ``c``, filter
#: coefficients ``fa`` = T_f/(T_f + h) and ``fb`` = K_d/(T_f + h), ``tt`` the tracking time
#: T_t [s], ``M`` the limits, ``y`` the output state; ``mode``: 0 back-calculation, 1
#: clamping, 2 none; ``bumpless`` 0/1. The cascade (``cascade`` 1): the inner PI's ``ikp``,
#: ``iki`` and tracking time ``itt`` on the chain's top state ``top``, whose reference the
#: outer PID gives within +-``imax``.
PidParams = namedtuple("PidParams", ["kp", "ki", "kd", "b", "c", "fa", "fb", "tt", "M", "y",
                                     "mode", "bumpless", "u0", "cascade", "ikp", "iki", "itt",
                                     "top", "imax"])
#: ``I`` the integral, ``D`` the derivative term, ``prev`` y - c r of the last sample, ``v``
#: the outer sum (unsaturated), ``e`` r - y, ``u`` the raw input, and the cascade's ``iref``
#: (the inner reference, within its limit), ``Ii`` its integral, ``vi`` its sum, ``ei`` its
#: error (m,) each.
PidState = namedtuple("PidState", ["I", "D", "prev", "v", "e", "u", "iref", "Ii", "vi", "ei"])
PidWork = namedtuple("PidWork", ["unused"])
MODES = ("backcalc", "clamp", "none")


@template("ctrl_sample")
def pid_sample(CP, CS, CW, W, EX, xm, dt, first, updated):
    """P, D, (I where clamped) and v = P + I + D of every chain; u = sat(v), or with the
    cascade the inner PI's on the top state toward the reference v (within +-imax)."""
    for c in range(CS.u.shape[0]):
        y, r = xm[CP.y[c]], W.y_ref[c]
        meas = y - CP.c[c] * r
        if first:
            CS.prev[c] = meas
            CS.D[c] = 0.0
        CS.D[c] = CP.fa[c] * CS.D[c] - CP.fb[c] * (meas - CS.prev[c])
        CS.prev[c] = meas
        e = r - y
        CS.e[c] = e
        P = CP.kp[c] * (CP.b[c] * r - y)
        lim = CP.imax[c] if CP.cascade else CP.M[c]  # what the outer output is held within
        if first and CP.bumpless:  # the first output is what is held (the current, inner)
            start = xm[CP.top[c]] if CP.cascade else CP.u0[c]
            CS.I[c] = start - P - CS.D[c]
            if CP.mode == 1:  # clamping holds the integral within the limits from the start
                CS.I[c] = min(max(CS.I[c], -lim), lim)
        elif CP.mode == 1:
            CS.I[c] = min(max(CS.I[c] + CP.ki[c] * e * dt, -lim), lim)
        v = P + CS.I[c] + CS.D[c]
        CS.v[c] = v
        if CP.cascade:
            iref = min(max(v, -lim), lim)
            CS.iref[c] = iref
            ei = iref - xm[CP.top[c]]
            CS.ei[c] = ei
            if first and CP.bumpless:
                CS.Ii[c] = CP.u0[c] - CP.ikp[c] * ei
            v = CP.ikp[c] * ei + CS.Ii[c]
            CS.vi[c] = v
        CS.u[c] = v
        W.u_applied[c] = min(max(v, -CP.M[c]), CP.M[c])
    return 0


@template("ctrl_advance")
def pid_advance(CP, CS, CW, W, EX, xm, dt, updated):
    """The integrals over the step: back-calculated (the outer's against the held inner
    reference in a cascade, the inner's against the held input), or free (clamping steps the
    outer's at the next sample)."""
    for c in range(CS.u.shape[0]):
        held = CS.iref[c] if CP.cascade else W.u_applied[c]
        if CP.mode == 0:
            CS.I[c] += dt * (CP.ki[c] * CS.e[c] + (held - CS.v[c]) / CP.tt[c])
        elif CP.mode == 2:
            CS.I[c] += dt * CP.ki[c] * CS.e[c]
        if CP.cascade:
            CS.Ii[c] += dt * (CP.iki[c] * CS.ei[c] + (W.u_applied[c] - CS.vi[c]) / CP.itt[c])
    return 0


@template("ctrl_record")
def pid_record(out, j, O, CS, CW):
    """Blocks ``integral`` and ``derivative`` (the I and D terms, per chain), and with the
    cascade ``inner_reference`` and ``inner_integral``."""
    m = CS.u.shape[0]
    for c in range(m):
        out[j, O[B_PART] + c] = CS.I[c]
        out[j, O[B_PART + 1] + c] = CS.D[c]
    if CW.unused.shape[0] == 2:  # a cascade (the part sizes its scratch so): its two blocks
        for c in range(m):
            out[j, O[B_PART + 2] + c] = CS.iref[c]
            out[j, O[B_PART + 3] + c] = CS.Ii[c]


@template("ctrl_bad")
def pid_bad(B, CS):
    for c in range(CS.u.shape[0]):
        if not (-B < CS.I[c] < B) or not (-B < CS.D[c] < B) or not (-B < CS.Ii[c] < B):
            return True
    return False


@template("ctrl_which")
def pid_which(B, CS, info):
    for c in range(CS.u.shape[0]):
        if not (-B < CS.I[c] < B):
            info[0], info[1], info[2] = DV_PART, c, CS.I[c]
            return True
        if not (-B < CS.D[c] < B):
            info[0], info[1], info[2] = DV_PART + 1, c, CS.D[c]
            return True
        if not (-B < CS.Ii[c] < B):
            info[0], info[1], info[2] = DV_PART + 3, c, CS.Ii[c]
            return True
    return False


def rule_gains(omega_c: float, b0: float) -> tuple[float, float, float]:
    """(K_p, K_i, K_d) placing a triple pole at -omega_c [rad/s] on the model y'' = b0 u:
    s^3 + b0 K_d s^2 + b0 K_p s + b0 K_i = (s + omega_c)^3 (pole placement; the PID the
    second-order LADRC of the same bandwidth approximates)."""
    return 3 * omega_c ** 2 / b0, omega_c ** 3 / b0, 3 * omega_c / b0


class PidController:
    """PID on every chain of ``system`` (see the module's docstring).

    Parameters
    ----------
    system : PureFeedbackSystem
        The nominal model (outputs, limits; b0 for the rule's gains).
    kp, ki, kd : sequence of float
        Gains per chain [unit of u per unit of y, per (unit of y s), times s].
    N : float
        Derivative filter: T_f = K_d/(K_p N) (inf: none).
    b, c : float
        Setpoint weights of P and D.
    antiwindup : str
        One of :data:`MODES`.
    T_t : sequence of float
        Tracking times [s] (back-calculation).
    h : float
        The control step [s] (the loop's).
    bumpless : bool
        Start the integral so that the first input is ``u0``.
    u0 : sequence of float
        The input held before the loop started.
    inner : (ikp, iki, imax) of sequences, optional
        A cascade: the inner PI's gains [unit of u per unit of the top state, and per (that
        s)] on each chain's top state, whose reference the outer PID gives within +-imax
        (inf: none); its tracking time is its integral time ikp/iki.
    """

    name = "pid"

    def __init__(self, system: Any, kp: Any, ki: Any, kd: Any, N: float, b: float, c: float,
                 antiwindup: str, T_t: Any, h: float, bumpless: bool = True,
                 u0: Any = 0.0, inner: Any = None) -> None:
        m = system.m
        self.system, self.updated, self.cascade = system, False, inner is not None
        #: the sample period [s] its discrete form is built for
        self.h = float(h)

        def per(v: Any) -> np.ndarray:
            return np.broadcast_to(np.atleast_1d(np.asarray(v, dtype=float)), (m,)).copy()

        kp, ki, kd, tt = per(kp), per(ki), per(kd), per(T_t)
        tf = np.where(np.isinf(N) | (kd == 0), 0.0, kd / np.where(kp > 0, kp, 1.0) / N)
        ikp, iki, imax = (per(v) for v in (inner or (0.0, 0.0, math.inf)))
        self.gains = {"kp": kp.tolist(), "ki": ki.tolist(), "kd": kd.tolist(),
                      "T_t": tt.tolist(), "N": N, "antiwindup": antiwindup}
        if inner is not None:
            self.gains["inner"] = {"kp": ikp.tolist(), "ki": iki.tolist(),
                                   "limit": imax.tolist()}
        itt = np.where(iki > 0, ikp / np.where(iki > 0, iki, 1.0), 1.0)
        top = np.array(system.tops(), dtype=np.int64)
        self.params = PidParams(kp, ki, kd, per(b), per(c), tf / (tf + h), kd / (tf + h), tt,
                                np.array(system.limits, dtype=float),
                                np.array(system.cstart, dtype=np.int64),
                                MODES.index(antiwindup), int(bumpless), per(u0),
                                int(self.cascade), ikp, iki, itt, top, imax)
        self.state = PidState(*(np.zeros(m) for _ in range(10)))
        # no scratch: its size says whether ctrl_record writes the cascade's blocks
        self.work = PidWork(np.zeros(2 if self.cascade else 1))

    def loop_code(self) -> ControllerCode:
        return ControllerCode((pid_sample, pid_advance, pid_record, pid_bad, pid_which))

    def loop_args(self) -> tuple[Any, Any, Any]:
        return self.params, self.state, self.work

    def blocks(self) -> tuple[Block, ...]:
        s, m = self.system, self.system.m
        units = [s.input_units[c] for c in range(m)]
        tag = [f"{c + 1}" if m > 1 else "" for c in range(m)]
        if self.cascade:  # the outer terms are in the inner state's unit
            units = [s.state_units[k] for k in s.tops()]
        blocks = (Block("integral", tuple(f"I{t}" for t in tag), tuple(units),
                        "integral term"),
                  Block("derivative", tuple(f"D{t}" for t in tag), tuple(units),
                        "derivative term"))
        if self.cascade:
            top = [s.state_units[k] for k in s.tops()]
            blocks += (Block("inner_reference", tuple(f"r_inner{t}" for t in tag), tuple(top),
                             "inner loop's reference"),
                       Block("inner_integral", tuple(f"I_inner{t}" for t in tag),
                             tuple(s.input_units[c] for c in range(m)), "inner integral"))
        return blocks

    def meta(self) -> dict[str, Any]:
        return {"pid": self.gains}


@dataclass(frozen=True, kw_only=True)
class PidSection(ControlTiming):
    """The keys of ``controller.kind = "pid"``."""

    kind: str = key("str", "pid", "-", "`pid`: PID with anti-windup (docs/BASELINES.md).")
    kp: tuple[float, ...] = key("list[float]", [], "unit of u / unit of y",
                                "Proportional gain per chain; empty: the rule's (triple pole "
                                "at -omega_c on y'' = b0 u).")
    ki: tuple[float, ...] = key("list[float]", [], "unit of u / (unit of y s)",
                                "Integral gain per chain; empty: the rule's.")
    kd: tuple[float, ...] = key("list[float]", [], "unit of u s / unit of y",
                                "Derivative gain per chain; empty: the rule's.")
    omega_c: float = key("float", 0.0, "rad/s",
                         "The rule's bandwidth; 0: the geometric mean of the FADI gains k_i "
                         "of the scenario switched from.")
    b0: tuple[float, ...] = key("list[float]", [], "unit of y / (s^2 unit of u)",
                                "The rule's input gain per chain; empty: the nominal model's "
                                "(LADRC's rule at order 2).")
    N: float = key("float", 10.0, "-", "Derivative filter: T_f = K_d/(K_p N); inf: none.")
    b: float = key("float", 1.0, "-", "Setpoint weight of P.")
    c: float = key("float", 0.0, "-", "Setpoint weight of D (0: D on the measurement).")
    antiwindup: str = key("str", "backcalc", "-",
                          "`backcalc` (tracking time T_t), `clamp` (the integral "
                          "held within the limits) or `none`.", choices=MODES)
    T_t: tuple[float, ...] = key("list[float]", [], "s",
                                 "Tracking time of back-calculation per chain; empty: "
                                 "sqrt(T_i T_d) = sqrt(K_d/K_i) (Astrom & Hagglund's rule).")
    bumpless: bool = key("bool", True, "-",
                         "Start the integral so that the first input is initial.u.")
    cascade: bool = key("bool", False, "-",
                        "A drive's cascade on chains of 3 states (the arms): the PID gives "
                        "the reference of the top state (the current), which an inner PI "
                        "tracks with the input; the rule's outer gains then see y'' = b0_o i.")
    inner_bandwidth: float = key("float", 10.0, "-",
                                 "The inner PI's bandwidth over omega_c (a decade apart, the "
                                 "drives' practice); its gains cancel the stage's own pole.")
    current_limit: tuple[float, ...] = key("list[float]", [], "unit of the top state",
                                           "The inner reference's limit per chain; empty: "
                                           "none.")


def build(spec: Any, nominal: Any) -> PidController:
    from ..scenario.sampling import control_dt

    c = spec.controller
    system = nominal.system
    m = system.m
    if not c.N > 0:
        raise ValueError(f"controller.N: must be > 0 (inf: no filter), got {c.N:g}")
    if any(not v > 0 for v in c.T_t) or len(c.T_t) not in (0, m):
        raise ValueError(f"controller.T_t: expected {m} tracking times > 0 s (or none for "
                         f"the rule's), got {list(c.T_t)}")
    given = [len(g) for g in (c.kp, c.ki, c.kd)]
    if any(given) and given != [m] * 3:
        raise ValueError(f"controller.kp, ki, kd: give all three with {m} entries each (one "
                         f"per input), or none for the rule's")
    if any(given):
        kp, ki, kd = (np.array(g, dtype=float) for g in (c.kp, c.ki, c.kd))
        if (kp < 0).any() or (ki < 0).any() or (kd < 0).any():
            raise ValueError("controller.kp, ki, kd: must be >= 0")
    else:
        check_bandwidth(c.omega_c, "; or give kp, ki, kd")
        b0 = list(c.b0) or [b0_rule(system, spec.initial.x, ch, 2) for ch in range(m)]
        kp, ki, kd = (np.array(v) for v in zip(*(rule_gains(c.omega_c, b) for b in b0),
                                                strict=True))
    inner = None
    if c.cascade:
        inner, b0_outer = _cascade(system, spec.initial.x, c)
        if not any(given):
            kp, ki, kd = (np.array(v) for v in zip(*(rule_gains(c.omega_c, b)
                                                     for b in b0_outer), strict=True))
    if c.T_t:
        tt = np.array(c.T_t, dtype=float)
    else:
        tt = np.array([math.sqrt(d / i) if i > 0 and d > 0 else 1.0 for d, i in zip(kd, ki,
                                                                                    strict=True)])
    return PidController(system, kp, ki, kd, c.N, c.b, c.c, c.antiwindup, tt, control_dt(spec),
                         c.bumpless, spec.initial.u, inner)


def _cascade(system: Any, x0: Any, c: Any) -> tuple[tuple[Any, Any, Any], list[float]]:
    """The inner PI of each chain's top stage, dx_N/dt = b_i u - a_i x_N + ..., placed by
    pole-zero cancellation at -omega_i (K_p,i = omega_i / b_i, K_i,i = omega_i a_i / b_i:
    the inner loop a first-order lag at omega_i), and the outer model's gain from x_N to
    y'' (the product of the two lower stages' slot gains: the arm's 1/D)."""
    from .ladrc import stage_gains

    m = system.m
    if any(n != 3 for n in system.chain_lengths):
        raise ValueError(f"controller.cascade: needs chains of 3 states (position, rate, "
                         f"current); this system's are {list(system.chain_lengths)}")
    check_bandwidth(c.omega_c, " (the cascade's inner bandwidth follows from it)")
    if not c.inner_bandwidth > 0:
        raise ValueError(f"controller.inner_bandwidth: must be > 0, got {c.inner_bandwidth:g}")
    if len(c.current_limit) not in (0, m) or any(not v > 0 for v in c.current_limit):
        raise ValueError(f"controller.current_limit: expected {m} limits > 0 (or none), got "
                         f"{list(c.current_limit)}")
    w_i = c.inner_bandwidth * c.omega_c
    ikp, iki, outer = [], [], []
    for ch in range(m):
        ds, dx = stage_gains(system, x0, ch)
        b_i, a_i = ds[2], -dx[2]
        if b_i == 0 or a_i <= 0:
            raise ValueError(f"controller.cascade: chain {ch + 1}'s top stage has no stable "
                             f"pole to cancel (df/dx = {dx[2]:g}, df/du = {b_i:g})")
        ikp.append(w_i / b_i)
        iki.append(w_i * a_i / b_i)
        outer.append(ds[0] * ds[1])
    limit = list(c.current_limit) or [math.inf] * m
    return (ikp, iki, limit), outer


def space(sc: Any) -> Any:
    """PID's gains per chain, K_p, K_i and K_d (the outer loop's in a cascade), a decade
    either side of the rule's (or the scenario's)."""
    from .space import Space, per_entry

    p = sc.make_controller().params
    lists: dict[str, tuple[float, ...]] = {}
    dims = (per_entry("controller.kp", p.kp, "unit of u / unit of y", lists)
            + per_entry("controller.ki", p.ki, "unit of u / (unit of y s)", lists)
            + per_entry("controller.kd", p.kd, "unit of u s / unit of y", lists))
    return Space(tuple(dims), (), lists)


KIND = register(ControllerKind("pid", "PID in parallel form with anti-windup, decentralized "
                               "(Astrom & Hagglund)", PidSection, build, adopt, space))
