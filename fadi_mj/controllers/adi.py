"""The ADI controller (FADI and the ABB baseline) as a part of the closed loop.

:class:`AdiPart` wraps a :class:`fadi_mj.core.adi.ADIController`: its templates below are
what the loop calls at a sample and over a step (:mod:`fadi_mj.parts`), with the observers'
discretization (:mod:`fadi_mj.controllers.observers`), the fast states' (``euler``,
``implicit``) and the coupling (``none``, ``jacobian``) bound per module. Its recorded blocks
are the observers' states ``z``, the virtual controls ``alpha``, the compensator ``omega``
and the backstepping errors ``e``.
"""

from __future__ import annotations

from collections import namedtuple
from collections.abc import Callable
from typing import Any

import numpy as np

from ..core.adi import (
    ADIController,
    ControllerParams,
    applied_input,
    controller_advance,
    controller_evaluate,
    controller_slots,
    coupled_evaluate,
    coupling_scratch,
    observer_slots,
)
from ..core.ftdo import FTDOBank, ftdo_init, observer_offsets
from ..core.jit import Slot, template
from ..loops import B_PART, DV_PART, NU, NX, sys_dfdsj, sys_f
from ..parts import Block, ControllerCode
from ..results import _per
from .observers import OBSERVERS, ired_lines

observer_before = Slot("the observers' step on a new sample (implicit) or nothing")
observer_sample = Slot("what the observers keep of a sample (implicit) or nothing")
observer_after = Slot("the observers' step after the controller's (explicit) or nothing")
controller_step = Slot("the controller's fast states' step (euler, implicit)")
controller_eval = Slot("the controller's fast derivatives (uncoupled, coupled)")
controller_implicit = Slot("fadi_mj.core.adi.controller_implicit, a template bound beside")
coupled_implicit = Slot("fadi_mj.core.adi.coupled_implicit, a template bound beside")
CSTART = CLEN = ZOFF = HAS_OBS = Slot("the module's shape constants (AdiPart.loop_code)")

#: The part's parameters: the controller's, and whether z starts from the first sample.
AdiArgs = namedtuple("AdiArgs", ["P", "init_z"])
#: The controller's state, advanced in place: observers' estimates, virtual controls, inputs,
#: omega, and what the implicit observers keep (:class:`fadi_mj.core.ftdo.ObserverMemory`).
ControllerState = namedtuple("ControllerState", ["z", "alpha", "u", "omega", "obs"])
#: The part's scratch (n channels, m inputs):
#:
#: - ``S``, ``x_hat`` (n): the offsets and reconstructed states of eq. (11); ``slots`` (n): the
#:   slot values at which the controller evaluates f, ``f_ctrl`` (n) those f values;
#:   ``obs_slots`` (n): the observers' (the applied input at the tops), ``f_sat`` (m): f_n at
#:   sat(u) of each chain's top;
#: - ``e`` (n): the tracking errors of eqs. (14)-(32); ``d_alpha`` (n - m), ``d_u`` (m),
#:   ``d_omega`` (m): the fast states' derivatives;
#: - ``dz``, ``z_old`` (n + 1): the explicit observers' increments and previous states;
#: - ``jac`` (levels, m, m), ``jac_work`` (3 + 3m, 2m): the ``jacobian`` coupling's slot
#:   Jacobians and its scratch (:func:`fadi_mj.core.adi.coupling_scratch`).
AdiWork = namedtuple("AdiWork", ["S", "x_hat", "slots", "obs_slots", "f_ctrl", "f_sat", "e",
                                 "d_alpha", "d_u", "d_omega", "dz", "z_old", "jac",
                                 "jac_work"])
#: Its blocks in order (:meth:`AdiPart.blocks`); z and alpha are checked for divergence.
BLOCK_Z, BLOCK_ALPHA, BLOCK_OMEGA, BLOCK_E = range(4)


# ---------------------------------------------------------------- the part's five templates
@template("ctrl_sample")
def adi_sample(CP, CS, CW, W, EX, xm, dt, first, updated):
    """:func:`control_sample` with the module's shape constants (``fixed_params``), z set
    from the first sample with ``init_z``."""
    return control_sample(fixed_params(CP.P), CS, CW, W, EX, xm, dt, first and CP.init_z,
                          updated)


@template("ctrl_advance")
def adi_advance(CP, CS, CW, W, EX, xm, dt, updated):
    """The fast states' step (``controller_step``), with ``updated`` the input it gives
    (``W.u_applied``: sat(u), or u for ABB), then :func:`control_observe`."""
    P = fixed_params(CP.P)
    controller_step(P, dt, xm, W, CW, CS, EX)
    if updated:
        applied_input(P, CS.u, W.u_applied)
    return control_observe(P, CP.P, CS, CW, W, EX, xm, dt, updated)


@template("ctrl_record")
def adi_record(out, j, O, CS, CW):
    """z, alpha, omega and e into row ``j`` (blocks :data:`BLOCK_Z` ...)."""
    for q in range(ZOFF[NX]):
        out[j, O[B_PART + BLOCK_Z] + q] = CS.z[q]
    for a in range(NX - NU):
        out[j, O[B_PART + BLOCK_ALPHA] + a] = CS.alpha[a]
    for c in range(NU):
        out[j, O[B_PART + BLOCK_OMEGA] + c] = CS.omega[c]
    for i in range(NX):
        out[j, O[B_PART + BLOCK_E] + i] = CW.e[i]


@template("ctrl_bad")
def adi_bad(B, CS):
    """Whether an observer state or alpha is non-finite or beyond ``B`` (no branches)."""
    bad = False
    for q in range(ZOFF[NX]):
        bad |= not (-B < CS.z[q] < B)
    for a in range(NX - NU):
        bad |= not (-B < CS.alpha[a] < B)
    return bad


@template("ctrl_which")
def adi_which(B, CS, info):
    """The first observer state, else the first alpha, that :func:`adi_bad` found."""
    for q in range(ZOFF[NX]):
        if not (-B < CS.z[q] < B):
            info[0], info[1], info[2] = DV_PART + BLOCK_Z, q, CS.z[q]
            return True
    for a in range(NX - NU):
        if not (-B < CS.alpha[a] < B):
            info[0], info[1], info[2] = DV_PART + BLOCK_ALPHA, a, CS.alpha[a]
            return True
    return False


# ---------------------------------------------------------------- a sample, and after a step
@template()
def control_sample(P, CS, CW, W, EX, xm, dt, start, updated):
    """The controller at the sample ``xm`` (the reference in ``W.y_ref``, ``W.dy_ref``): z set
    from ``xm`` with ``start``, the implicit observers' step on the new sample (over the step
    of ``dt`` [s] just ended), the controller's slots and f there (``CW.f_ctrl``), the applied
    input (``W.u_applied``), the observers' f with it (``W.f_obs``, and f(sat u) at the tops,
    ``CW.f_sat``), kept for the implicit observers unless the input is the ``updated`` one
    (:func:`control_observe` keeps that), and the fast derivatives (``controller_eval``)."""
    m = len(P.cstart)
    n = P.cstart[m - 1] + P.clen[m - 1]
    if start:
        ftdo_init(CS.z, P.zoff, xm)
        ftdo_init(CS.obs.zs, P.zoff, xm)
    observer_before(P, CS.obs, xm, CW, EX, dt, CS.z, not start and CS.obs.have[0] >= 1)
    controller_slots(P, CS.z, CS.alpha, CS.u, xm, CW.S, CW.x_hat, CW.slots)
    for i in range(n):
        CW.f_ctrl[i] = sys_f(i, xm, CW.slots, EX.pc)
    applied_input(P, CS.u, W.u_applied)
    if P.has_obs:  # the observers' f: x_{k+1} measured, the applied input at the top
        observer_slots(P, xm, W.u_applied, CW.obs_slots)
        for i in range(n):
            W.f_obs[i] = sys_f(i, xm, CW.obs_slots, EX.pc)
        for c in range(m):  # a chain's top f reads its own input only: f(sat u) is there
            CW.f_sat[c] = W.f_obs[P.cstart[c] + P.clen[c] - 1]
        if not updated:
            observer_sample(CS.obs, W.f_obs, W.u_applied)
    controller_eval(P, CS, CW, xm, W, EX)
    return 0


@template()
def control_observe(P, P0, CS, CW, W, EX, xm, dt, updated):
    """The observers after the fast states' step (``controller_step``): with the ``updated``
    input (``W.u_applied``, set after that step) their f and the sample kept for the implicit
    observers, then the explicit observers' step of ``dt`` [s] (``observer_after``; P0: its
    zoff an array, so that their exponents stay run-time values: constant, LLVM computes
    x ** 0.5 as sqrt, which glibc's pow misses by one ulp for about one input in 1,100)."""
    if P.has_obs:
        if updated:  # the observers' f with the input the plant holds
            n = len(P.zoff) - 1
            observer_slots(P, xm, W.u_applied, CW.obs_slots)
            for i in range(n):
                W.f_obs[i] = sys_f(i, xm, CW.obs_slots, EX.pc)
            observer_sample(CS.obs, W.f_obs, W.u_applied)
        observer_after(P0, CS.z, xm, W, CW, dt)
    return 0


@template()
def fixed_params(P):
    """P with the module's shape constants (chains, observers) in place of its arrays, which
    equal them (:meth:`AdiPart.loop_code`)."""
    return ControllerParams(CSTART, CLEN, ZOFF, P.lam, P.k, P.sigma, P.M, P.eps, P.eps1, P.Tt,
                            P.virtual, HAS_OBS, P.omega_on, P.saturate, P.antiwindup, P.disc,
                            P.coupled)


assert ControllerParams._fields[:4] == ("cstart", "clen", "zoff", "lam")  # fixed_params's
assert ControllerParams._fields[11] == "has_obs"  # order of the fields


# ---------------------------------------------------------------- the fast states' steps
@template("controller_step")
def controller_euler(P, dt, xm, W, CW, CS, EX):
    """Explicit Euler of the fast states (:func:`fadi_mj.core.adi.controller_advance`)."""
    controller_advance(P, dt, CS.alpha, CW.d_alpha, CS.u, CW.d_u, CS.omega, CW.d_omega)


@template("controller_step")
def controller_backward(P, dt, xm, W, CW, CS, EX):
    """Implicit Euler of the fast states (:func:`fadi_mj.core.adi.controller_implicit`)."""
    controller_implicit(P, dt, xm, CW.S, CW.x_hat, CW.f_ctrl, W.y_ref, W.dy_ref, CS.alpha,
                        CS.u, CS.omega, CW.slots, EX.pc)


@template("controller_step")
def controller_backward_coupled(P, dt, xm, W, CW, CS, EX):
    """Implicit Euler of the fast states of the ``jacobian`` coupling
    (:func:`fadi_mj.core.adi.coupled_implicit`)."""
    coupled_implicit(P, dt, xm, CW.S, CW.x_hat, CW.f_ctrl, W.y_ref, W.dy_ref, CS.alpha, CS.u,
                     CS.omega, CW.slots, EX.pc, CW.jac, CW.jac_work)


@template("controller_eval")
def evaluate_uncoupled(P, CS, CW, xm, W, EX):
    """e, Q and the fast derivatives, each channel with its own sigma_k
    (:func:`fadi_mj.core.adi.controller_evaluate`; ``controller.coupling = "none"``)."""
    controller_evaluate(P, CS.alpha, CS.u, CS.omega, CW.x_hat, CW.S, CW.f_ctrl, CW.f_sat,
                        W.y_ref, W.dy_ref, CW.e, CW.d_alpha, CW.d_u, CW.d_omega)


@template("controller_eval")
def evaluate_coupled(P, CS, CW, xm, W, EX):
    """The same with ``controller.coupling = "jacobian"``
    (:func:`fadi_mj.core.adi.coupled_evaluate`), after the slot Jacobian of every level of the
    chains, ``J[l, c, c2] = df_k/ds_k2`` at the controller's slots, k and k2 the level-l
    channels of chains c and c2."""
    m = len(P.cstart)
    for lv in range(P.clen[0]):
        for c in range(m):
            k = P.cstart[c] + lv
            for c2 in range(m):
                CW.jac[lv, c, c2] = sys_dfdsj(k, P.cstart[c2] + lv, xm, CW.slots, EX.pc)
    coupled_evaluate(P, CS.alpha, CS.u, CS.omega, CW.x_hat, CW.S, CW.f_ctrl, CW.f_sat, W.y_ref,
                     W.dy_ref, CW.e, CW.d_alpha, CW.d_u, CW.d_omega, CW.jac, CW.jac_work)


def steps(observers: str, controller: str, coupling: str = "none"
          ) -> tuple[Callable[..., Any], ...]:
    """The templates of the ADI loop's discretization steps: the observers' (``euler``,
    ``taylor``, ``implicit``, or ``none``: :data:`fadi_mj.controllers.observers.OBSERVERS`),
    the fast states' (``euler``, ``implicit``) and the coupling's (``none``, ``jacobian``)."""
    from ..core.adi import controller_implicit, coupled_implicit, implicit_input, newton_slot

    coupled = coupling == "jacobian"
    if controller == "implicit":
        ctrl = ((newton_slot, implicit_input, coupled_implicit, controller_backward_coupled)
                if coupled else (newton_slot, implicit_input, controller_implicit,
                                 controller_backward))
    else:
        ctrl = (controller_euler,)
    return (*OBSERVERS[observers], *ctrl, evaluate_coupled if coupled else evaluate_uncoupled)


# ---------------------------------------------------------------- the part
def adi_blocks(n: int, m: int, state_units: list[str], chain_starts: list[int],
               z_labels: list[str]) -> tuple[Block, ...]:
    """The ADI part's recorded blocks for a system of n states in chains starting at
    ``chain_starts``, m inputs, with observers ``z_labels`` (none for ABB): z^i_j (the unit
    of x_i per second to the j), alpha_i (a virtual control of chain c stands for the next
    state of its chain), omega (the unit of the chain's top state per second) and e_i."""
    su = list(state_units)
    lens = [(chain_starts[c + 1] if c + 1 < m else n) - chain_starts[c] for c in range(m)]
    alpha_u = [su[chain_starts[c] + k + 1] for c in range(m) for k in range(lens[c] - 1)]
    z_u = []
    for lab in z_labels:
        i, j = (int(v) for v in lab[1:].split("_"))
        z_u.append(su[i - 1] if j == 0 else _per(su[i - 1], j))
    return (
        Block("z", tuple(z_labels), tuple(z_u), "observer", stream=None),
        Block("alpha", tuple(f"alpha{a + 1}" for a in range(n - m)), tuple(alpha_u),
              "virtual control"),
        Block("omega", tuple(f"omega{c + 1}" if m > 1 else "omega" for c in range(m)),
              tuple(_per(su[chain_starts[c] + lens[c] - 1]) for c in range(m)),
              "compensator"),
        Block("e", tuple(f"e{i + 1}" for i in range(n)), tuple(su), "tracking error",
              stream="errors"),
    )


class AdiPart:
    """The :class:`~fadi_mj.core.adi.ADIController` ``ctrl`` as a part of the closed loop
    (:mod:`fadi_mj.parts`): FADI with its observers, or ABB without."""

    def __init__(self, ctrl: ADIController) -> None:
        self.ctrl = ctrl
        self.system = ctrl.system
        self.name = "fadi" if ctrl.observers is not None else "abb"
        self.updated = ctrl.applied == "updated"
        self.observers = (ctrl.observers.discretization if ctrl.observers is not None
                          else "none")

    def shape(self) -> dict[str, Any]:
        """The module's shape constants: the controller's chains (``cstart``, ``clen``),
        observer offsets (``zoff``: r_i + 1 states per channel, eq. 9; n + 1 zeros without
        observers) and whether it has observers (``has_obs``). With them constant, numba's
        LLVM unrolls the loops over channels and chains, resolves every slot and every f_i
        at compile time, and computes a call that two parts of a step make with equal
        arguments once."""
        system, observers = self.system, self.observers
        n, chains = system.n, list(system.chain_lengths)
        return {"cstart": tuple(int(c) for c in system.cstart),
                "clen": tuple(int(c) for c in chains),
                "zoff": (tuple(int(o) for o in observer_offsets(FTDOBank.orders(n, chains)))
                         if observers != "none" else (0,) * (n + 1)),
                "has_obs": observers != "none"}

    def check_shape(self, shape: dict[str, Any]) -> None:
        """Raise RuntimeError where a loop module's shape constants are not this controller's
        (a bug of the package: the module would index the controller's arrays wrongly)."""
        P = self.ctrl.params
        for key in ("cstart", "clen", "zoff", "has_obs"):
            value = getattr(P, key)
            have = bool(value) if key == "has_obs" else tuple(int(v) for v in value)
            if key.upper() in shape and have != shape[key.upper()]:
                raise RuntimeError(f"the loop module's {key} {shape[key.upper()]} is not the "
                                   f"controller's {have}")

    def loop_code(self) -> ControllerCode:
        ctrl = self.ctrl
        shape = self.shape()
        lines: list[str] = ["fixed_params = KERNEL(bind(fadi_mj.controllers.adi.fixed_params, "
                            "globals()))"]
        bound: list[Callable[..., Any]] = [fixed_params]
        if self.observers == "implicit":
            more, tpl = ired_lines(shape["zoff"])
            lines, bound = lines + more, bound + tpl
        templates = (*steps(self.observers, ctrl.discretization, ctrl.coupling),
                     control_sample, control_observe, adi_sample, adi_advance, adi_record,
                     adi_bad, adi_which)
        return ControllerCode(templates, model=self.system,
                              constants={k.upper(): v for k, v in shape.items()},
                              bindings=tuple(lines), bound=tuple(bound),
                              jacobian=ctrl.coupling == "jacobian",
                              fills_f_obs=self.observers != "none")

    def loop_args(self) -> tuple[Any, Any, Any]:
        ctrl = self.ctrl
        n, m = self.system.n, self.system.m
        return (AdiArgs(ctrl.params, bool(ctrl.init_z)),
                ControllerState(ctrl.z_state, ctrl.alpha_state, ctrl.u_state,
                                ctrl.omega_state, ctrl.observer_memory),
                adi_work(n, m, self.system.chain_lengths[0], ctrl))

    def blocks(self) -> tuple[Block, ...]:
        s = self.system
        z = FTDOBank.labels(s.n, s.chain_lengths) if self.ctrl.observers is not None else []
        return adi_blocks(s.n, s.m, list(s.state_units), list(s.cstart), z)

    def meta(self) -> dict[str, Any]:
        s = self.system
        return {"z_labels": (FTDOBank.labels(s.n, s.chain_lengths)
                             if self.ctrl.observers is not None else [])}


def adi_work(n: int, m: int, levels: int, ctrl: ADIController | None = None) -> AdiWork:
    """The part's scratch for n channels, m inputs and the slot Jacobians of ``levels`` levels;
    with ``ctrl``, its e, derivatives and coupling scratch are the controller's own arrays
    (what :meth:`~fadi_mj.core.adi.ADIController.evaluate` leaves there)."""
    z = np.zeros
    if ctrl is not None:
        e, da, du, dw, J, CW = (ctrl.e, ctrl.dalpha_state, ctrl.du, ctrl.domega, ctrl.J,
                                ctrl.CW)
    else:
        J, CW = coupling_scratch(m, levels)
        e, da, du, dw = z(n), z(max(n - m, 0)), z(m), z(m)
    return AdiWork(S=z(n), x_hat=z(n), slots=z(n), obs_slots=z(n), f_ctrl=z(n), f_sat=z(m),
                   e=e, d_alpha=da, d_u=du, d_omega=dw, dz=z(n + 1), z_old=z(n + 1), jac=J,
                   jac_work=CW)
