"""The closed loop, written once: sample, measure, control, record, check, advance, step.

:func:`closed_loop` is a template (:func:`fadi_mj.core.jit.template`): :mod:`fadi_mj.kernel`
compiles it per system and plant, binding the names below to the system's f, the scenario's
expressions and the plant's step. Every number it computes comes from the core's kernels
(observers, reconstruction, controller) and the plant's; this module adds only their order
(docs/ALGORITHM.md, "Discretization") and the bookkeeping: one row of results per sample,
the divergence checks, the status.
"""

from __future__ import annotations

import math
from collections import namedtuple

from .core.adi import (
    ControllerParams,
    applied_input,
    controller_advance,
    controller_evaluate,
    controller_slots,
    coupled_evaluate,
    observer_slots,
)
from .core.ftdo import ftdo_init, ftdo_update, ired_observer, observer_increment
from .core.jit import Slot, kernel, template

# The slots of the templates below: each generated loop module (fadi_mj.kernel.build) binds
# them, by import or assignment, to the system's kernels, the scenario's expressions, the
# plant's templates and the steps of the discretizations the run uses.
sys_f = Slot("the controller's model: f_k(k, x, s, p) of channel k, slot values s, constants p")
sys_dfdsj = Slot("df_k/ds_j(k, j, x, s, p) of the controller's model (coupling 'jacobian')")
f_of = Slot("the f(k, x, s, p) a central difference differentiates (difference_dfdsj)")
difference_of = Slot("difference_dfdsj bound with the f_of of difference_dfds")
user_f = Slot("a user's Python f(k, x, s_k) (system kind 'python', --trust-code)")
dist = Slot("the disturbances d(t, x, out, c, rs): out[i] = d_i, constants c, draws rs")
noise = Slot("the measurement noise n(t, x, out, c, rs), as dist")
reference = Slot("the reference r(t, out, c): out[2c], out[2c+1] = y_r, dy_r/dt of chain c")
plant_read = Slot("the plant's read(PL, x): its state into x")
plant_step = Slot("the plant's step(PL, t, dt, v, x, dv, EX, RS, W) over dt [s], v held")
plant_extras = Slot("the plant's extra streams extras(PL, out, j, col, t, x, v, dv)")
observer_before = Slot("the observers' step on a new sample (implicit) or nothing")
observer_sample = Slot("what the observers keep of a sample (implicit) or nothing")
observer_after = Slot("the observers' step after the controller's (explicit) or nothing")
controller_step = Slot("the controller's fast states' step (euler, implicit)")
controller_eval = Slot("the controller's fast derivatives (uncoupled, coupled)")
controller_implicit = Slot("fadi_mj.core.adi.controller_implicit, a template bound beside")
coupled_implicit = Slot("fadi_mj.core.adi.coupled_implicit, a template bound beside")
ired_fixed = Slot("ired_update over the module's implicit observers (ired_group chain)")
ired_next = Slot("the next group of ired_fixed's chain (or ired_end)")
IRED_ORDER = IRED_GROUP = Slot("an ired_group's order r and (index, offset, coefficient) each")
CSTART = CLEN = ZOFF = HAS_OBS = Slot("the module's shape constants (fadi_mj.kernel.structure)")

#: Status codes of :func:`closed_loop`.
ST_OK, ST_END, ST_DIVERGED = 0, 1, 2
#: What diverged (``info[0]``).
DV_STATE, DV_U, DV_Z, DV_ALPHA, DV_DIST, DV_REF = range(6)
#: Slots of ``info``: what, which, value, rows written in this chunk.
INFO_WHAT, INFO_INDEX, INFO_VALUE, INFO_ROWS = range(4)
INFO_SIZE = 8
#: Blocks of a row of results, in order; ``columns`` gives their first columns.
BLOCKS = ("t", "x", "x_meas", "y_ref", "dy_ref", "u", "u_applied", "d", "z", "alpha",
          "omega", "e", "extras")
#: Their indices in ``O`` (a row's block b starts at column ``O[b]``).
(B_T, B_X, B_XMEAS, B_YREF, B_DYREF, B_U, B_UAPPLIED, B_D, B_Z, B_ALPHA, B_OMEGA, B_E,
 B_EXTRAS) = range(len(BLOCKS))

#: Constants of a run: step [s], index of the last step, divergence bound, whether noise is
#: drawn, whether z starts from the first measurement (docs/ALGORITHM.md defaults), and
#: whether the plant holds the updated u over a step (``controller.applied = "updated"``).
RunParams = namedtuple("RunParams", ["dt", "N", "bound", "has_noise", "init_z", "updated"])
#: The controller's state, advanced in place: observers' estimates, virtual controls, inputs,
#: omega, and what the implicit observers keep (:class:`fadi_mj.core.ftdo.ObserverMemory`).
ControllerState = namedtuple("ControllerState", ["z", "alpha", "u", "omega", "obs"])
#: Constants of the compiled functions: the controller's and the plant's system parameters,
#: and the constants of the disturbance, reference and noise expressions.
Constants = namedtuple("Constants", ["pc", "pp", "cd", "cr", "cn"])
#: Scratch of the loop, made by :func:`fadi_mj.kernel.work_arrays` (n channels, m inputs):
#:
#: - ``x`` (n): the plant's state at the sample; ``x_meas`` (n): x + the measurement noise
#:   ``meas_noise`` (n); ``d`` (n): the disturbances d_i(t, x);
#: - ``ref`` (2m): y_r and dy_r/dt of each chain, interleaved, split into ``y_ref`` and
#:   ``dy_ref`` (m each);
#: - ``S``, ``x_hat`` (n): the offsets and reconstructed states of eq. (11); ``slots`` (n): the
#:   slot values at which the controller evaluates f, ``f_ctrl`` (n) those f values;
#:   ``obs_slots`` (n), ``f_obs`` (n): the same for the observers (the applied input at the
#:   tops), ``f_sat`` (m): f_n at sat(u) of each chain's top;
#: - ``e`` (n): the tracking errors of eqs. (14)-(32); ``d_alpha`` (n - m), ``d_u`` (m),
#:   ``d_omega`` (m): the fast states' derivatives; ``u_applied`` (m): the input the plant
#:   holds over the step (sat(u), or u for ABB);
#: - ``dz``, ``z_old`` (n + 1): the explicit observers' increments and previous states;
#: - ``jac`` (levels, m, m), ``jac_work`` (3 + 3m, 2m): the ``jacobian`` coupling's slot
#:   Jacobians and its scratch (:func:`fadi_mj.core.adi.coupling_scratch`).
Work = namedtuple("Work", ["x", "x_meas", "meas_noise", "d", "ref", "y_ref", "dy_ref", "S",
                           "x_hat", "slots", "obs_slots", "f_ctrl", "f_sat", "f_obs", "e",
                           "d_alpha", "d_u", "d_omega", "u_applied", "dz", "z_old", "jac",
                           "jac_work"])


@kernel
def record_row(out, j, O, t, x, xm, yr, dyr, u, v, dv, z, alpha, omega, e, n, m, nz, na):
    """Row ``j`` of the results: the values at the start of the step, u held over it (n
    channels, m inputs, nz observer states, na virtual controls)."""
    out[j, O[B_T]] = t
    for i in range(n):
        out[j, O[B_X] + i] = x[i]
        out[j, O[B_XMEAS] + i] = xm[i]
        out[j, O[B_D] + i] = dv[i]
        out[j, O[B_E] + i] = e[i]
    for c in range(m):
        out[j, O[B_YREF] + c] = yr[c]
        out[j, O[B_DYREF] + c] = dyr[c]
        out[j, O[B_U] + c] = u[c]
        out[j, O[B_UAPPLIED] + c] = v[c]
        out[j, O[B_OMEGA] + c] = omega[c]
    for q in range(nz):
        out[j, O[B_Z] + q] = z[q]
    for a in range(na):
        out[j, O[B_ALPHA] + a] = alpha[a]


@kernel
def diverged(B, x, u, z, alpha, dv, yr, dyr, info, n, m, nz, na):
    """True (and what, which, value in ``info``) if a state, u, an observer state or alpha is
    non-finite or beyond ``B``, or a disturbance or the reference is non-finite (n channels,
    m inputs, nz observer states, na virtual controls). One pass without branches first: on
    the steps that find nothing (all but the last) it is the only one."""
    bad = False
    for i in range(n):
        bad |= not (-B < x[i] < B)
        bad |= not math.isfinite(dv[i])
    for c in range(m):
        bad |= not (-B < u[c] < B)
        bad |= not (math.isfinite(yr[c]) and math.isfinite(dyr[c]))
    for q in range(nz):
        bad |= not (-B < z[q] < B)
    for a in range(na):
        bad |= not (-B < alpha[a] < B)
    if not bad:
        return False
    for i in range(n):
        if not (-B < x[i] < B):
            info[0], info[1], info[2] = DV_STATE, i, x[i]
            return True
    for c in range(m):
        if not (-B < u[c] < B):
            info[0], info[1], info[2] = DV_U, c, u[c]
            return True
    for q in range(nz):
        if not (-B < z[q] < B):
            info[0], info[1], info[2] = DV_Z, q, z[q]
            return True
    for a in range(na):
        if not (-B < alpha[a] < B):
            info[0], info[1], info[2] = DV_ALPHA, a, alpha[a]
            return True
    for i in range(n):
        if not math.isfinite(dv[i]):
            info[0], info[1], info[2] = DV_DIST, i, dv[i]
            return True
    for c in range(m):
        if not (math.isfinite(yr[c]) and math.isfinite(dyr[c])):
            info[0], info[1] = DV_REF, c
            info[2] = yr[c] if not math.isfinite(yr[c]) else dyr[c]
            return True
    return False


@template()
def closed_loop(k0, k1, R, P0, CS, PL, EX, RS, W, out, O, info):
    """Steps ``k0 .. k1 - 1`` of the closed loop, one row of ``out`` each from row 0.

    Parameters
    ----------
    k0, k1 : int
        First step and one past the last; step k samples at t = k dt.
    R : RunParams
    P0 : ControllerParams
        The controller (:class:`fadi_mj.core.adi.ControllerParams`); the loop runs it with its
        chains, observer offsets and ``has_obs`` replaced by the module's constants
        (``fixed_params``: :func:`fadi_mj.kernel.structure`), which equal them; the explicit
        observers get P0 itself (see there).
    CS : ControllerState
        Its state, advanced in place.
    PL : tuple
        The plant's data (its ``loop_data()``), read and advanced by ``plant_read`` and
        ``plant_step``.
    EX : Constants
    RS : RandomState
        The noise's random draws (:mod:`fadi_mj.expr_runtime`).
    W : Work
    out : (rows, columns) float array
        The results; block b of a row starts at column ``O[b]`` (:data:`BLOCKS`).
    info : float array
        ``info[INFO_ROWS]``: rows written so far (kept current, so an interrupt loses none);
        on divergence what, which and the value.

    Returns
    -------
    (int, int)
        Rows written and the status: :data:`ST_OK` (k1 reached), :data:`ST_END` (step N
        written) or :data:`ST_DIVERGED` (the offending row is written).

    Notes
    -----
    At t_k the controller reads x_meas(t_k) = x(t_k) + noise; the observers and fast states
    advance by one step with the derivatives evaluated there, and the plant goes from t_k to
    t_k + dt with the input held (docs/ALGORITHM.md, "Discretization"): sat(u(t_k)), or with
    ``R.updated`` sat(u) after the fast states' step (the row's ``u_applied`` and extras are
    then rewritten with it, and a u beyond the divergence bound stops the run at that row
    before the plant holds it; the last row keeps sat(u(t_k))). The explicit observers advance
    after the controller's step: it reads xh and S, not z, so the order changes no number.
    omega needs f_n at sat(u): the observers evaluate exactly that (a chain's top f_n reads
    only its own input, eq. 1), so it is taken from them (FADI always has observers; ABB has
    no omega).
    """
    P = fixed_params(P0)
    m = len(P.cstart)
    n = P.cstart[m - 1] + P.clen[m - 1]
    nz = P.zoff[n]  # the observers' states (none without observers: zoff is all 0)
    x, xm, dv = W.x, W.x_meas, W.d
    j = 0
    for k in range(k0, k1):
        t = k * R.dt
        plant_read(PL, x)
        if R.has_noise:
            noise(t, x, W.meas_noise, EX.cn, RS)
            for i in range(n):
                xm[i] = x[i] + W.meas_noise[i]
        else:
            for i in range(n):
                xm[i] = x[i]
        reference(t, W.ref, EX.cr)
        for c in range(m):
            W.y_ref[c] = W.ref[2 * c]
            W.dy_ref[c] = W.ref[2 * c + 1]
        control_sample(P, CS, W, EX, xm, R.dt, k == 0 and R.init_z, R.updated)
        dist(t, x, dv, EX.cd, RS)
        record_row(out, j, O, t, x, xm, W.y_ref, W.dy_ref, CS.u, W.u_applied, dv, CS.z,
                   CS.alpha, CS.omega, W.e, n, m, nz, n - m)
        plant_extras(PL, out, j, O[B_EXTRAS], t, x, W.u_applied, dv)
        j += 1
        info[INFO_ROWS] = j
        if diverged(R.bound, x, CS.u, CS.z, CS.alpha, dv, W.y_ref, W.dy_ref, info, n, m, nz, n - m):
            return j, ST_DIVERGED
        if k == R.N:
            return j, ST_END
        controller_step(P, R.dt, xm, W, CS, EX)
        if R.updated:  # the plant holds sat(u) of the step just taken; the row says so
            applied_input(P, CS.u, W.u_applied)
            for c in range(m):
                out[j - 1, O[B_UAPPLIED] + c] = W.u_applied[c]
            plant_extras(PL, out, j - 1, O[B_EXTRAS], t, x, W.u_applied, dv)
            for c in range(m):  # checked before the plant holds it (ABB's u is unsaturated)
                if not (-R.bound < CS.u[c] < R.bound):
                    info[0], info[1], info[2] = DV_U, c, CS.u[c]
                    return j, ST_DIVERGED
        control_observe(P, P0, CS, W, EX, xm, R.dt, R.updated)
        plant_step(PL, t, R.dt, W.u_applied, x, dv, EX, RS, W)
    return j, ST_OK


@template()
def control_sample(P, CS, W, EX, xm, dt, start, updated):
    """The controller at the sample ``xm`` (the reference in ``W.y_ref``, ``W.dy_ref``): z set from
    ``xm`` with ``start`` (the first sample, ``init_z``), the implicit observers' step on the
    new sample (over the step of ``dt`` [s] just ended), the controller's slots and f there
    (``W.f_ctrl``), the applied input (``W.u_applied``), the observers' f with it
    (``W.f_obs``, and f(sat u) at the tops, ``W.f_sat``), kept for the implicit observers
    unless the input is the ``updated`` one (:func:`control_observe` keeps that), and the fast
    derivatives (``controller_eval``). What the closed loop runs at each sample and the Python-level
    :meth:`fadi_mj.core.adi.ADIController.evaluate` runs (:mod:`fadi_mj.stepper`)."""
    m = len(P.cstart)
    n = P.cstart[m - 1] + P.clen[m - 1]
    if start:
        ftdo_init(CS.z, P.zoff, xm)
        ftdo_init(CS.obs.zs, P.zoff, xm)
    observer_before(P, CS.obs, xm, W, EX, dt, CS.z, not start and CS.obs.have[0] >= 1)
    controller_slots(P, CS.z, CS.alpha, CS.u, xm, W.S, W.x_hat, W.slots)
    for i in range(n):
        W.f_ctrl[i] = sys_f(i, xm, W.slots, EX.pc)
    applied_input(P, CS.u, W.u_applied)
    if P.has_obs:  # the observers' f: x_{k+1} measured, the applied input at the top
        observer_slots(P, xm, W.u_applied, W.obs_slots)
        for i in range(n):
            W.f_obs[i] = sys_f(i, xm, W.obs_slots, EX.pc)
        for c in range(m):  # a chain's top f reads its own input only: f(sat u) is there
            W.f_sat[c] = W.f_obs[P.cstart[c] + P.clen[c] - 1]
        if not updated:
            observer_sample(CS.obs, W.f_obs, W.u_applied)
    controller_eval(P, CS, W, xm, EX)
    return 0


@template()
def control_observe(P, P0, CS, W, EX, xm, dt, updated):
    """The observers after the fast states' step (``controller_step``): with the ``updated``
    input (``W.u_applied``, set after that step) their f and the sample kept for the implicit
    observers, then the explicit observers' step of ``dt`` [s] (``observer_after``; P0: its
    zoff an array, so that their exponents stay run-time values: constant, LLVM computes
    x ** 0.5 as sqrt, which glibc's pow misses by one ulp for about one input in 1,100)."""
    if P.has_obs:
        if updated:  # the observers' f with the input the plant holds
            n = len(P.zoff) - 1
            observer_slots(P, xm, W.u_applied, W.obs_slots)
            for i in range(n):
                W.f_obs[i] = sys_f(i, xm, W.obs_slots, EX.pc)
            observer_sample(CS.obs, W.f_obs, W.u_applied)
        observer_after(P0, CS.z, xm, W, dt)
    return 0


@template()
def python_evaluate(P0, CS, W, EX, xm, dt, start, updated):
    """:func:`control_sample` with the module's shape constants (``fixed_params``): a sample
    of the controller stepped from Python (:mod:`fadi_mj.stepper`)."""
    return control_sample(fixed_params(P0), CS, W, EX, xm, dt, start, updated)


@template()
def python_advance(P0, CS, W, EX, xm, dt, updated):
    """The fast states' step (``controller_step``), with ``updated`` the input it gives
    (``W.u_applied``), and :func:`control_observe`: what the closed loop runs after a sample's row,
    for the controller stepped from Python (:mod:`fadi_mj.stepper`)."""
    P = fixed_params(P0)
    controller_step(P, dt, xm, W, CS, EX)
    if updated:
        applied_input(P, CS.u, W.u_applied)
    return control_observe(P, P0, CS, W, EX, xm, dt, updated)


# ---------------------------------------------------------------- the module's shape
@template()
def fixed_params(P):
    """P with the module's shape constants (chains, observers) in place of its arrays, which
    equal them (:func:`fadi_mj.kernel.structure`)."""
    return ControllerParams(CSTART, CLEN, ZOFF, P.lam, P.k, P.sigma, P.M, P.eps, P.eps1, P.Tt,
                            P.virtual, HAS_OBS, P.omega_on, P.saturate, P.antiwindup, P.disc,
                            P.coupled)


assert ControllerParams._fields[:4] == ("cstart", "clen", "zoff", "lam")  # fixed_params's
assert ControllerParams._fields[11] == "has_obs"  # order of the fields


@template()
def ired_group(zs, z, zoff, kg, an, kq, cof, xm, F, dt, g):
    """:func:`fadi_mj.core.ftdo.ired_update` over the implicit observers of one order
    (``IRED_ORDER``; ``IRED_GROUP``: index, offset and first coefficient of each, constants of
    the binding), then over the rest (``ired_next``): bound once per order, the chain is
    ``ired_fixed``, every order and offset a constant of its code (LLVM does not unroll
    ired_update's own loop over the observers: its body is too large). The observers are
    independent: any order of them gives the same numbers."""
    for i, o, c in IRED_GROUP:
        ired_observer(zs, z, o, IRED_ORDER, c, kg, an, kq[i], cof, xm[i], F[i], dt, g)
    ired_next(zs, z, zoff, kg, an, kq, cof, xm, F, dt, g)


@template()
def ired_end(zs, z, zoff, kg, an, kq, cof, xm, F, dt, g):
    """The end of the ``ired_fixed`` chain (:func:`ired_group`)."""
    return 0


# ---------------------------------------------------------------- f where a system lacks it
@template()
def difference_dfds(k, x, s, p):
    """df_k/ds_k by a central difference of ``f_of`` in the slot s[k] (a system that gives
    no slot derivative of its own): ``difference_of``, :func:`difference_dfdsj` bound with
    the same ``f_of``, at j = k."""
    return difference_of(k, k, x, s, p)


@template()
def difference_dfdsj(k, j, x, s, p):
    """df_k/ds_j by a central difference of ``f_of`` in the slot s[j]."""
    s0 = s[j]
    h = 1e-6 * max(1.0, abs(s0))
    s[j] = s0 + h
    hi = f_of(k, x, s, p)
    s[j] = s0 - h
    lo = f_of(k, x, s, p)
    s[j] = s0
    return (hi - lo) / (2.0 * h)


@template()
def user_channel(k, x, s, p):
    """A user's Python ``f(k, x, s_k)`` as a system kernel (its constants are its own)."""
    return user_f(k, x, s[k])


# ---------------------------------------------------------------- the steps, by discretization
# The generator binds observer_before / observer_sample / observer_after / controller_step to
# one of these each (fadi_mj.kernel.steps), so a loop holds only the code its run uses.

@template("observer_before")
def observer_implicit(P, OM, xm, W, EX, dt, z, update):
    """The implicit observers' step on the new sample ``xm`` (:func:`fadi_mj.core.ftdo.\
ired_update`, bound as ``ired_fixed``: one call per observer, their offsets and orders
    written in, :func:`fadi_mj.kernel.structure`), with the increment of the known f over the
    step just ended: f at its end (``xm``) and at its start, both with the input held over it
    (:func:`fadi_mj.core.ftdo.observer_increment`). The estimates go to ``z``, with
    ``update`` only (not before a sample is kept, nor at the first sample with
    ``init_z``); f at the end is evaluated on every step, the first sample included (where
    it is not used), so that the step computes what it shares with the controller's f and
    the observers' f at the sample once (with the structure constant,
    :func:`fadi_mj.kernel.structure`)."""
    n = len(P.zoff) - 1
    observer_slots(P, xm, OM.vprev, W.obs_slots)
    for i in range(n):
        OM.fnew[i] = sys_f(i, xm, W.obs_slots, EX.pc)
    if update:
        observer_increment(OM.fnew, OM.fprev, dt, OM.F)
        ired_fixed(OM.zs, z, P.zoff, OM.kg, OM.an, OM.kq, OM.cof, xm, OM.F, dt, OM.g)


@template("observer_sample")
def remember_sample(OM, fo, v):
    """Keep this sample for the implicit observers' next step: f with the input applied now,
    and that input."""
    for i in range(fo.shape[0]):
        OM.fprev[i] = fo[i]
    for c in range(v.shape[0]):
        OM.vprev[c] = v[c]
    OM.have[0] = 1


@template("observer_before")
def no_observer_before(P, OM, xm, W, EX, dt, z, update):
    """Explicit observers update at the step's end (:func:`observer_explicit`)."""
    return 0


@template("observer_sample")
def no_observer_sample(OM, fo, v):
    """Explicit observers keep nothing between steps."""
    return 0


@template("observer_after")
def observer_explicit(P, z, xm, W, dt):
    """The explicit observers' step (``euler``, ``taylor``: :func:`fadi_mj.core.ftdo.\
ftdo_update`) with f at the sample and the applied input."""
    ftdo_update(z, P.zoff, P.lam, xm, W.f_obs, dt, P.disc, W.dz, W.z_old)


@template("observer_after")
def no_observer_after(P, z, xm, W, dt):
    """Implicit observers update on the next sample (:func:`observer_implicit`)."""
    return 0


@template("controller_step")
def controller_euler(P, dt, xm, W, CS, EX):
    """Explicit Euler of the fast states (:func:`fadi_mj.core.adi.controller_advance`)."""
    controller_advance(P, dt, CS.alpha, W.d_alpha, CS.u, W.d_u, CS.omega, W.d_omega)


@template("controller_step")
def controller_backward(P, dt, xm, W, CS, EX):
    """Implicit Euler of the fast states (:func:`fadi_mj.core.adi.controller_implicit`)."""
    controller_implicit(P, dt, xm, W.S, W.x_hat, W.f_ctrl, W.y_ref, W.dy_ref, CS.alpha, CS.u,
                        CS.omega, W.slots, EX.pc)


@template("controller_step")
def controller_backward_coupled(P, dt, xm, W, CS, EX):
    """Implicit Euler of the fast states of the ``jacobian`` coupling
    (:func:`fadi_mj.core.adi.coupled_implicit`)."""
    coupled_implicit(P, dt, xm, W.S, W.x_hat, W.f_ctrl, W.y_ref, W.dy_ref, CS.alpha, CS.u,
                     CS.omega, W.slots, EX.pc, W.jac, W.jac_work)


@template("controller_eval")
def evaluate_uncoupled(P, CS, W, xm, EX):
    """e, Q and the fast derivatives, each channel with its own sigma_k
    (:func:`fadi_mj.core.adi.controller_evaluate`; ``controller.coupling = "none"``)."""
    controller_evaluate(P, CS.alpha, CS.u, CS.omega, W.x_hat, W.S, W.f_ctrl, W.f_sat, W.y_ref,
                        W.dy_ref, W.e, W.d_alpha, W.d_u, W.d_omega)


@template("controller_eval")
def evaluate_coupled(P, CS, W, xm, EX):
    """The same with ``controller.coupling = "jacobian"``
    (:func:`fadi_mj.core.adi.coupled_evaluate`), after the slot Jacobian of every level of the
    chains, ``J[l, c, c2] = df_k/ds_k2`` at the controller's slots, k and k2 the level-l
    channels of chains c and c2."""
    m = len(P.cstart)
    for lv in range(P.clen[0]):
        for c in range(m):
            k = P.cstart[c] + lv
            for c2 in range(m):
                W.jac[lv, c, c2] = sys_dfdsj(k, P.cstart[c2] + lv, xm, W.slots, EX.pc)
    coupled_evaluate(P, CS.alpha, CS.u, CS.omega, W.x_hat, W.S, W.f_ctrl, W.f_sat, W.y_ref,
                     W.dy_ref, W.e, W.d_alpha, W.d_u, W.d_omega, W.jac, W.jac_work)


@template("plant_extras")
def no_extras(PL, out, j, col, t, x, v, dv):
    """A plant without extra streams."""
    return 0
