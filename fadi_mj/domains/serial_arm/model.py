"""A serial arm of n hinge joints given as MJCF, each joint driven by a geared brush DC motor
(issue 32): the motor table, the packed constants and the kernels of its f_i.

State, chain-major: x = (q_1, w_1, i_1, ..., q_n, w_n, i_n) [rad, rad/s, A]; chain j holds
joint j's angle, rate and motor current, its input the motor's terminal voltage V_j [V]. The
model (Lagrange's equations of the arm from its MJCF, Kirchhoff's of each armature)::

    M(q) dw/dt + c(q, w) + B w + T_c tanh(w / w_s) = K i
    L_j di_j/dt + R_j i_j + N_j K_bj w_j = V_j

with M(q) (the rotors J_m N^2 on its diagonal) and c(q, w) (Coriolis, centrifugal, gravity)
computed by the project's recursive dynamics (:mod:`fadi_mj.core.rigid_kernels`: CRBA and
RNEA) over the MJCF's compiled tree, never written by hand; K = diag(N_j K_tj), B = the joint's
viscous damping (the MJCF's plus the table's B_m N^2), T_c = the table's T_c N (Coulomb,
smoothed over w_s). Motor-side friction B_m, T_c is reflected through the gear: B_m N^2,
T_c N at the joint.

The kernels read everything from one flat array ``p`` (:func:`arm_constants`): the tree's
constants first (:func:`fadi_mj.core.rigid_kernels.tree_constants`), then :data:`MJ` numbers
per joint, then a memo: the f_k of the rate channels need M(q)^-1 and the bias at the state's
(q, w), which :func:`serial_refresh` computes once per state and keeps beside its key, so the
n channels of one state (an observer's, RK4's stage) pay for one CRBA, one RNEA and one
Cholesky factorization. The memo lives in the array the loop copies for its own run
(``SystemKernel.params``), so no two runs share it.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from ...core.jit import kernel
from ...core.rigid_kernels import (
    BODY,
    HEAD,
    O_DAMP,
    TreeScratch,
    cholesky,
    cholesky_solve,
    tree_constants,
    tree_crba,
    tree_rnea,
)
from ...core.system import PureFeedbackSystem, SystemKernel, kernel_channel_function
from ..params import constant

#: Numbers per joint after the tree's constants: torque gain N K_t [N m/A], back-EMF gain
#: N K_b [V s/rad], R [Ohm], L [H], Coulomb torque T_c N [N m], its smoothing rate w_s
#: [rad/s], the decentralized model's joint inertia D [kg m^2], (spare).
A_K, A_E, A_R, A_L, A_TC, A_WS, A_D = range(7)
MJ = 8
#: The nominal models a controller may assume (``system.nominal``).
NOMINALS = ("coupled", "decentralized")


@dataclass(frozen=True)
class Motor:
    """One joint's brush DC motor and gear, as the motor table gives it (motor side).

    Every joint torque is N K_t i; the back-EMF at the terminals N K_b w (w the joint rate);
    the rotor adds J_m N^2 to the joint's inertia (MuJoCo's ``armature``, checked against the
    MJCF); the motor's viscous friction B_m and Coulomb friction T_c act at the joint as
    B_m N^2 w and T_c N tanh(w / w_s).
    """

    joint: str = ""
    R: float = constant(1.0, "Ohm", "armature resistance R")
    L: float = constant(1e-3, "H", "armature inductance L")
    K_t: float = constant(0.1, "N m/A", "torque constant K_t (at the motor shaft)")
    K_b: float = constant(0.1, "V s/rad", "back-EMF constant K_b (at the motor shaft)")
    N: float = constant(1.0, "-", "gear ratio N (joint turns 1/N per motor turn; > 0)")
    J_m: float = constant(0.0, "kg m^2", "rotor inertia J_m (MuJoCo's armature is J_m N^2)")
    B_m: float = constant(0.0, "N m s/rad", "viscous friction at the motor B_m")
    T_c: float = constant(0.0, "N m", "Coulomb friction at the motor T_c")
    w_s: float = constant(0.01, "rad/s", "joint rate over which the Coulomb friction "
                          "turns (tanh(w / w_s))")
    M: float = constant(24.0, "V", "terminal voltage limit M (eq. 2's saturation level)")

    @property
    def torque_gain(self) -> float:
        """N K_t [N m/A]."""
        return self.N * self.K_t

    @property
    def emf_gain(self) -> float:
        """N K_b [V s/rad]."""
        return self.N * self.K_b

    @property
    def armature(self) -> float:
        """J_m N^2 [kg m^2]."""
        return self.J_m * self.N**2

    @property
    def viscous(self) -> float:
        """B_m N^2 [N m s/rad] at the joint."""
        return self.B_m * self.N**2

    @property
    def coulomb(self) -> float:
        """T_c N [N m] at the joint."""
        return self.T_c * self.N


#: The numeric columns of the table, in :class:`Motor`'s order.
MOTOR_COLUMNS = tuple(f.name for f in fields(Motor) if f.name != "joint")
#: Columns every motor must give (no default stands in for a forgotten one).
REQUIRED = ("R", "L", "K_t", "K_b", "N", "J_m", "M")
#: Columns that must be > 0, and those that must be >= 0.
POSITIVE = ("R", "L", "K_t", "K_b", "N", "w_s", "M")
NONNEGATIVE = ("J_m", "B_m", "T_c")


def read_motors(path: Path, where: str) -> tuple[Motor, ...]:
    """The motor table of a TOML file: one ``[[motor]]`` per joint with ``joint`` (the MJCF
    joint it drives) and the columns of :class:`Motor` (:data:`REQUIRED` ones; the friction
    columns B_m, T_c default to 0, w_s to 0.01 rad/s).
    Every fault a ValueError of one line naming ``where`` (the scenario key), the motor and
    the column."""
    try:
        raw = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{where}: no such motor table {str(path)!r}") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{where}: {str(path)!r} is no TOML motor table ({exc})") from None
    rows = raw.get("motor")
    if not isinstance(rows, list) or not rows or not all(isinstance(r, dict) for r in rows):
        raise ValueError(f"{where}: {str(path)!r} holds no [[motor]] tables")
    out = []
    for k, row in enumerate(rows):
        name = row.get("joint")
        label = f"motor {k + 1}" + (f" (joint {name!r})" if isinstance(name, str) else "")
        if not isinstance(name, str) or not name:
            raise ValueError(f"{where}: {label}: needs `joint`, the MJCF joint it drives")
        for col, v in row.items():
            if col == "joint":
                continue
            if col not in MOTOR_COLUMNS:
                raise ValueError(f"{where}: {label}: unknown column {col!r} (known: "
                                 f"{', '.join(MOTOR_COLUMNS)})")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{where}: {label}: {col} must be a finite number, got {v!r}")
        missing = [c for c in REQUIRED if c not in row]
        if missing:
            raise ValueError(f"{where}: {label}: needs {', '.join(missing)} (the table's "
                             f"columns: {', '.join(MOTOR_COLUMNS)})")
        m = Motor(joint=name, **{c: float(v) for c, v in row.items() if c != "joint"})
        for col in POSITIVE:
            if not getattr(m, col) > 0:
                raise ValueError(f"{where}: {label}: {col} must be > 0, got "
                                 f"{getattr(m, col):g}")
        for col in NONNEGATIVE:
            if getattr(m, col) < 0:
                raise ValueError(f"{where}: {label}: {col} must be >= 0, got "
                                 f"{getattr(m, col):g}")
        out.append(m)
    return tuple(out)


def check_motors(motors: tuple[Motor, ...], joints: tuple[str, ...],
                 armature: np.ndarray, where: str = "plant.model") -> None:
    """A ValueError naming the element unless the table has one motor per joint of the
    chain of the model ``where`` names (``plant.model``, ``system.model``), in its order,
    and each joint's armature is its rotor's J_m N^2 (relative 1e-9: a file's printed
    digits)."""
    mine = where == "plant.model"
    if len(motors) != len(joints):
        if mine:
            raise ValueError(f"plant.motors: the table has {len(motors)} motors, the chain "
                             f"{len(joints)} joints ({', '.join(joints)})")
        raise ValueError(f"{where}: its chain has {len(joints)} joints "
                         f"({', '.join(joints)}), the motor table (plant.motors) "
                         f"{len(motors)}: its tree differs from the plant's")
    for j, (m, name) in enumerate(zip(motors, joints, strict=True)):
        if m.joint != name:
            if mine:
                raise ValueError(f"plant.motors: motor {j + 1} drives joint {m.joint!r}, but "
                                 f"joint {j + 1} of the chain is {name!r} (one motor per "
                                 f"joint, in the chain's order)")
            raise ValueError(f"{where}: joint {j + 1} of its chain is {name!r}, the plant's "
                             f"{m.joint!r}: its tree differs from the plant's")
        want = m.armature
        if abs(float(armature[j]) - want) > 1e-9 * max(abs(want), 1e-12):
            raise ValueError(f"{where}: joint {name!r}: armature {float(armature[j]):.12g} "
                             f"kg m^2 in the MJCF, but the motor table's J_m N^2 = "
                             f"{want:.12g} kg m^2 (J_m {m.J_m:g} kg m^2, N {m.N:g}): make "
                             f"them agree")


# ------------------------------------------------------------------ the packed constants
def memo_size(n: int) -> int:
    """The memo's length for n joints (:func:`_memo`)."""
    return 2 * n + n * n + n + (9 + 3 * 7 + 1 + 3 + 9 + 1 + 3) * n + 6 + n * n


def arm_constants(tree: Any, motors: tuple[Motor, ...], inertias: np.ndarray) -> np.ndarray:
    """The flat constants of the kernels: the tree's (its damping the MJCF's plus the
    table's B_m N^2), :data:`MJ` numbers per joint, then the memo (its key NaN: no state
    matches it)."""
    n = tree.n
    tc = tree_constants(tree)
    for j, m in enumerate(motors):
        tc[HEAD + BODY * j + O_DAMP] += m.viscous
    block = np.zeros(MJ * n)
    for j, m in enumerate(motors):
        block[MJ * j:MJ * j + 7] = (m.torque_gain, m.emf_gain, m.R, m.L, m.coulomb, m.w_s,
                                    inertias[j])
    memo = np.zeros(memo_size(n))
    memo[:2 * n] = np.nan
    return np.concatenate([tc, block, memo])


@kernel
def _memo(p, n):
    """The memo's offset in ``p`` and its scratch as views: (offset, TreeScratch, H, q, qd,
    bias). Layout from the offset: the key (q, w) (2n), M^-1 (n x n), h = M^-1 (c + B w +
    T_c tanh(w/w_s)) (n), then the scratch."""
    m = HEAD + BODY * n + MJ * n
    b = m + 2 * n + n * n + n
    E = p[b:b + 9 * n].reshape((n, 3, 3))
    b += 9 * n
    o = p[b:b + 3 * n].reshape((n, 3))
    w = p[b + 3 * n:b + 6 * n].reshape((n, 3))
    v = p[b + 6 * n:b + 9 * n].reshape((n, 3))
    aw = p[b + 9 * n:b + 12 * n].reshape((n, 3))
    av = p[b + 12 * n:b + 15 * n].reshape((n, 3))
    fn = p[b + 15 * n:b + 18 * n].reshape((n, 3))
    fl = p[b + 18 * n:b + 21 * n].reshape((n, 3))
    b += 21 * n
    cm = p[b:b + n]
    ch = p[b + n:b + 4 * n].reshape((n, 3))
    b += 4 * n
    cI = p[b:b + 9 * n].reshape((n, 3, 3))
    b += 9 * n
    rhs = p[b:b + n]
    qv = p[b + n:b + 2 * n]
    qdv = p[b + 2 * n:b + 3 * n]
    bias = p[b + 3 * n:b + 4 * n]
    b += 4 * n
    t = p[b:b + 6].reshape((2, 3))
    H = p[b + 6:b + 6 + n * n].reshape((n, n))
    return m, TreeScratch(E, o, w, v, aw, av, fn, fl, cm, ch, cI, t, rhs), H, qv, qdv, bias


@kernel(inline=False)
def serial_refresh(x, p):
    """The memo's offset in ``p``, its M^-1 and h computed for the (q, w) of ``x`` unless
    they already are (compiled once, not inlined: it is called from every f_k)."""
    n = int(p[0])
    m, K, H, qv, qdv, bias = _memo(p, n)
    same = True
    for j in range(n):
        if p[m + j] != x[3 * j] or p[m + n + j] != x[3 * j + 1]:
            same = False
            break
    if same:
        return m
    for j in range(n):
        qv[j] = x[3 * j]
        qdv[j] = x[3 * j + 1]
        K.rhs[j] = 0.0
    tree_rnea(p, qv, qdv, K.rhs, 1.0, K, bias)  # c(q, w): qdd = 0
    a = HEAD + BODY * n
    for j in range(n):
        ws = p[a + MJ * j + A_WS]
        bias[j] += (p[HEAD + BODY * j + O_DAMP] * qdv[j]
                    + p[a + MJ * j + A_TC] * math.tanh(qdv[j] / ws))
    tree_crba(p, qv, K, H)
    cholesky(H, n)
    mi = m + 2 * n
    for c in range(n):  # column c of M^-1: L L^T y = e_c
        for i in range(n):
            qdv[i] = 1.0 if i == c else 0.0  # the rates are read: free as scratch now
        cholesky_solve(H, n, qdv, K.rhs)
        for i in range(n):
            p[mi + i * n + c] = K.rhs[i]
    h = mi + n * n
    for i in range(n):
        s = 0.0
        for k in range(n):
            s += p[mi + i * n + k] * bias[k]
        p[h + i] = s
    for j in range(n):
        p[m + j] = x[3 * j]
        p[m + n + j] = x[3 * j + 1]
    return m


@kernel
def serial_motor_f(k, x, s, p):
    """f_k of a kinematic (``k`` = 3j) or electrical (3j + 2) channel: w_j (the slot) or
    (V_j - R i_j - N K_b w_j) / L with V_j = the slot."""
    j = k // 3
    if k == 3 * j:
        return s[k]
    a = HEAD + BODY * int(p[0]) + MJ * j
    return (s[k] - p[a + A_R] * x[k] - p[a + A_E] * x[k - 1]) / p[a + A_L]


@kernel
def serial_f(k, x, s, p):
    """f_k of the coupled arm (0-based ``k``, chain-major) with the slot values ``s``: the
    rate channel 3j + 1 is [M(q)^-1 (K i - c(q, w) - B w - T_c tanh(w / w_s))]_j with the
    currents i from the slots s_{3l+1}; the others :func:`serial_motor_f`."""
    j = k // 3
    if k != 3 * j + 1:
        return serial_motor_f(k, x, s, p)
    n = int(p[0])
    m = serial_refresh(x, p)
    mi = m + 2 * n
    a = HEAD + BODY * n
    acc = -p[mi + n * n + j]
    for L in range(n):
        acc += p[mi + j * n + L] * p[a + MJ * L + A_K] * s[3 * L + 1]
    return acc


@kernel
def serial_dfds(k, x, s, p):
    """df_k/ds_k of :func:`serial_f`: 1, [M^-1]_jj N_j K_tj, 1/L_j (all > 0)."""
    j = k // 3
    n = int(p[0])
    a = HEAD + BODY * n + MJ * j
    if k == 3 * j:
        return 1.0
    if k == 3 * j + 2:
        return 1.0 / p[a + A_L]
    m = serial_refresh(x, p)
    return p[m + 2 * n + j * n + j] * p[a + A_K]


@kernel
def serial_dfdsj(k, i, x, s, p):
    """df_k/ds_i of :func:`serial_f`: the diagonal :func:`serial_dfds`; the rate channels'
    cross terms [M^-1]_jl N_l K_tl on the other joints' current slots; else 0."""
    if k == i:
        return serial_dfds(k, x, s, p)
    j = k // 3
    L = i // 3
    if k != 3 * j + 1 or i != 3 * L + 1:
        return 0.0
    n = int(p[0])
    m = serial_refresh(x, p)
    return p[m + 2 * n + j * n + L] * p[HEAD + BODY * n + MJ * L + A_K]


@kernel
def decoupled_f(k, x, s, p):
    """f_k of the decentralized nominal model: each joint a geared motor on a constant inertia
    D_j (M(q)'s diagonal at q = ref), ``(N_j K_tj s - B_j w_j - T_cj tanh(w_j/w_s)) / D_j``;
    gravity, Coriolis and the coupling are left to the observers."""
    j = k // 3
    if k != 3 * j + 1:
        return serial_motor_f(k, x, s, p)
    a = HEAD + BODY * int(p[0]) + MJ * j
    w = x[k]
    return (p[a + A_K] * s[k] - p[HEAD + BODY * j + O_DAMP] * w
            - p[a + A_TC] * math.tanh(w / p[a + A_WS])) / p[a + A_D]


@kernel
def decoupled_dfds(k, x, s, p):
    """df_k/ds_k of :func:`decoupled_f`: 1, N_j K_tj / D_j, 1/L_j (constant)."""
    j = k // 3
    a = HEAD + BODY * int(p[0]) + MJ * j
    if k == 3 * j:
        return 1.0
    if k == 3 * j + 2:
        return 1.0 / p[a + A_L]
    return p[a + A_K] / p[a + A_D]


def labels(n: int) -> tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
    """(state labels, state units, input labels) of n joints."""
    st = tuple(f"{v}{j + 1}" for j in range(n) for v in ("q", "w", "i"))
    un = ("rad", "rad/s", "A") * n
    return st, un, tuple(f"V{j + 1}" for j in range(n))


def extra_labels(n: int) -> dict[str, tuple[str, ...]]:
    """The columns of both plants' extra streams: each motor's voltage, current and torque,
    and the tool point's world position."""
    return {"motor": tuple(f"{k}{j + 1} [{u}]" for j in range(n)
                           for k, u in (("V", "V"), ("i", "A"), ("tau", "N m"))),
            "pose": ("tool_x [m]", "tool_y [m]", "tool_z [m]")}


def serial_arm_system(tree: Any, motors: tuple[Motor, ...], nominal: str = "coupled",
                      name: str = "serial_arm") -> PureFeedbackSystem:
    """The arm of ``tree`` and ``motors`` as n three-state chains (q_j, w_j, i_j), input V_j.

    ``nominal = "coupled"``: the rates of :func:`serial_f` (M(q)^-1 of every current);
    ``"decentralized"``: those of :func:`decoupled_f`. Every control direction is positive
    (1, [M^-1]_jj N_j K_tj, 1/L_j > 0: M^-1 is positive definite).
    """
    from ...core import rigid

    if nominal not in NOMINALS:
        raise ValueError(f"nominal: must be one of {', '.join(NOMINALS)}, got {nominal!r}")
    n = tree.n
    D = np.diag(rigid.mass_matrix(tree, np.asarray(tree.ref, dtype=float)))
    params = tuple(float(v) for v in arm_constants(tree, motors, D))
    if nominal == "coupled":
        kern = SystemKernel(serial_f, params, dfds=serial_dfds, dfdsj=serial_dfdsj)
    else:
        kern = SystemKernel(decoupled_f, params, dfds=decoupled_dfds)
    st, un, inp = labels(n)
    return PureFeedbackSystem(
        n=3 * n, f=kernel_channel_function(kern.f, params, 3 * n), sigma=(1,) * (3 * n),
        M=tuple(float(m.M) for m in motors) if n > 1 else float(motors[0].M),
        state_labels=st, state_units=un,
        input_label=inp if n > 1 else inp[0], input_unit=("V",) * n if n > 1 else "V",
        name=f"{name} ({nominal})", kernel=kern, chains=(3,) * n if n > 1 else ())
