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
from ..keys import key
from ..loops import B_PART, DV_PART
from ..parts import Block, ControllerCode
from . import ControllerKind, register
from .ladrc import adopt, b0_rule, check_bandwidth

#: Per chain (m,): gains ``kp``, ``ki``, ``kd``, setpoint weights ``b``, ``c``, filter
#: coefficients ``fa`` = T_f/(T_f + h) and ``fb`` = K_d/(T_f + h), ``tt`` the tracking time
#: T_t [s], ``M`` the limits, ``y`` the output state; ``mode``: 0 back-calculation, 1
#: clamping, 2 none; ``bumpless`` 0/1.
PidParams = namedtuple("PidParams", ["kp", "ki", "kd", "b", "c", "fa", "fb", "tt", "M", "y",
                                     "mode", "bumpless", "u0"])
#: ``I`` the integral, ``D`` the derivative term, ``prev`` y - c r of the last sample, ``v``
#: the unsaturated sum, ``e`` r - y, ``u`` the raw input (m,) each.
PidState = namedtuple("PidState", ["I", "D", "prev", "v", "e", "u"])
PidWork = namedtuple("PidWork", ["unused"])
MODES = ("backcalc", "clamp", "none")


@template("ctrl_sample")
def pid_sample(CP, CS, CW, W, EX, xm, dt, first, updated):
    """P, D, (I where clamped) and u = sat(P + I + D) of every chain."""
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
        if first and CP.bumpless:
            CS.I[c] = CP.u0[c] - P - CS.D[c]
            if CP.mode == 1:  # clamping holds the integral within the limits from the start
                CS.I[c] = min(max(CS.I[c], -CP.M[c]), CP.M[c])
        elif CP.mode == 1:
            CS.I[c] = min(max(CS.I[c] + CP.ki[c] * e * dt, -CP.M[c]), CP.M[c])
        v = P + CS.I[c] + CS.D[c]
        CS.v[c] = v
        CS.u[c] = v
        W.u_applied[c] = min(max(v, -CP.M[c]), CP.M[c])
    return 0


@template("ctrl_advance")
def pid_advance(CP, CS, CW, W, EX, xm, dt, updated):
    """The integral over the step: back-calculated, or free (clamping steps it at the next
    sample)."""
    for c in range(CS.u.shape[0]):
        if CP.mode == 0:
            CS.I[c] += dt * (CP.ki[c] * CS.e[c] + (W.u_applied[c] - CS.v[c]) / CP.tt[c])
        elif CP.mode == 2:
            CS.I[c] += dt * CP.ki[c] * CS.e[c]
    return 0


@template("ctrl_record")
def pid_record(out, j, O, CS, CW):
    """Blocks ``integral`` and ``derivative`` (the I and D terms, per chain)."""
    m = CS.u.shape[0]
    for c in range(m):
        out[j, O[B_PART] + c] = CS.I[c]
        out[j, O[B_PART + 1] + c] = CS.D[c]


@template("ctrl_bad")
def pid_bad(B, CS):
    for c in range(CS.u.shape[0]):
        if not (-B < CS.I[c] < B) or not (-B < CS.D[c] < B):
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
    """

    name = "pid"

    def __init__(self, system: Any, kp: Any, ki: Any, kd: Any, N: float, b: float, c: float,
                 antiwindup: str, T_t: Any, h: float, bumpless: bool = True,
                 u0: Any = 0.0) -> None:
        m = system.m
        self.system, self.updated = system, False

        def per(v: Any) -> np.ndarray:
            return np.broadcast_to(np.atleast_1d(np.asarray(v, dtype=float)), (m,)).copy()

        kp, ki, kd, tt = per(kp), per(ki), per(kd), per(T_t)
        tf = np.where(np.isinf(N) | (kd == 0), 0.0, kd / np.where(kp > 0, kp, 1.0) / N)
        self.gains = {"kp": kp.tolist(), "ki": ki.tolist(), "kd": kd.tolist(),
                      "T_t": tt.tolist(), "N": N, "antiwindup": antiwindup}
        self.params = PidParams(kp, ki, kd, per(b), per(c), tf / (tf + h), kd / (tf + h), tt,
                                np.array(system.limits, dtype=float),
                                np.array(system.cstart, dtype=np.int64),
                                MODES.index(antiwindup), int(bumpless), per(u0))
        self.state = PidState(*(np.zeros(m) for _ in range(6)))
        self.work = PidWork(np.zeros(1))  # no scratch

    def loop_code(self) -> ControllerCode:
        return ControllerCode((pid_sample, pid_advance, pid_record, pid_bad, pid_which))

    def loop_args(self) -> tuple[Any, Any, Any]:
        return self.params, self.state, self.work

    def blocks(self) -> tuple[Block, ...]:
        s, m = self.system, self.system.m
        units = [s.input_units[c] for c in range(m)]
        tag = [f"{c + 1}" if m > 1 else "" for c in range(m)]
        return (Block("integral", tuple(f"I{t}" for t in tag), tuple(units), "integral term"),
                Block("derivative", tuple(f"D{t}" for t in tag), tuple(units),
                      "derivative term"))

    def meta(self) -> dict[str, Any]:
        return {"pid": self.gains}


@dataclass(frozen=True, kw_only=True)
class PidSection:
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


def build(spec: Any, nominal: Any) -> PidController:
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
    if c.T_t:
        tt = np.array(c.T_t, dtype=float)
    else:
        tt = np.array([math.sqrt(d / i) if i > 0 and d > 0 else 1.0 for d, i in zip(kd, ki,
                                                                                    strict=True)])
    return PidController(system, kp, ki, kd, c.N, c.b, c.c, c.antiwindup, tt, spec.plant.dt,
                         c.bumpless, spec.initial.u)


KIND = register(ControllerKind("pid", "PID in parallel form with anti-windup, decentralized "
                               "(Astrom & Hagglund)", PidSection, build, adopt))
