"""The closed loop, written once: sample, measure, control, record, check, step.

:func:`closed_loop` is a template (:func:`fadi_mj.core.jit.template`): :mod:`fadi_mj.kernel`
binds it in a generated module per system, plant and controller, with the names below bound
to the system's f, the scenario's expressions, the plant's step and the controller part's
templates (:mod:`fadi_mj.parts`). It knows no particular controller: every number it
computes comes from the plant's and the controller part's kernels; this module adds only
their order (docs/ALGORITHM.md, "Discretization") and the bookkeeping: one row of results per
sample, the divergence checks, the status.
"""

from __future__ import annotations

import math
from collections import namedtuple

from .core.jit import Slot, kernel, template
from .results import LOOP_ARRAYS
from .sampled import actuate, command, hold, sense

# The slots of the templates below: each generated loop module (fadi_mj.kernel.build) binds
# them, by import or assignment, to the system's kernels, the scenario's expressions, the
# plant's templates and the controller part's (fadi_mj.parts).
sys_f = Slot("the controller's model: f_k(k, x, s, p) of channel k, slot values s, constants p")
sys_dfdsj = Slot("df_k/ds_j(k, j, x, s, p) of the controller's model (coupling 'jacobian')")
f_of = Slot("the f(k, x, s, p) a central difference differentiates (difference_dfdsj)")
difference_of = Slot("difference_dfdsj bound with the f_of of difference_dfds")
user_f = Slot("a user's Python f(k, x, s_k) (system kind 'python', --trust-code)")
dist = Slot("the disturbances d(t, x, out, c, rs): out[i] = d_i, c their Fx, draws rs")
noise = Slot("the measurement noise n(t, x, out, c, rs), as dist")
reference = Slot("the reference r(t, out, c): out[2c], out[2c+1] = y_r, dy_r/dt of chain c")
plant_read = Slot("the plant's read(PL, x): its state into x")
plant_step = Slot("the plant's step(PL, t, dt, v, x, dv, EX, RS, W) over dt [s], v held")
plant_extras = Slot("the plant's extra streams extras(PL, out, j, col, t, x, v, dv)")
with_functions = Slot("EX of the loop from its constants and the scenario's functions")
ctrl_sample = Slot("the controller at a sample (fadi_mj.parts): sets W.u_applied")
ctrl_advance = Slot("the controller's states over a step (fadi_mj.parts)")
ctrl_record = Slot("the controller's recorded blocks into a row (fadi_mj.parts)")
ctrl_bad = Slot("whether a checked state of the controller diverged (fadi_mj.parts)")
ctrl_which = Slot("which checked state of the controller diverged, into info (fadi_mj.parts)")
NX = NU = Slot("the loop's states and inputs (constants of the module)")
SAMPLED = Slot("whether the loop is sampled-data (fadi_mj.sampled; a constant of the module)")

#: Status codes of :func:`closed_loop`.
ST_OK, ST_END, ST_DIVERGED = 0, 1, 2
#: What diverged (``info[0]``); a controller part's block b is ``DV_PART + b``.
DV_STATE, DV_U, DV_DIST, DV_REF = range(4)
DV_PART = 8
#: Slots of ``info``: what, which, value, rows written in this chunk.
INFO_WHAT, INFO_INDEX, INFO_VALUE, INFO_ROWS = range(4)
INFO_SIZE = 8
#: The loop's own blocks of a row of results, in order (the result's arrays of those names);
#: the controller part's follow (:class:`fadi_mj.parts.Block`), then the plant's extras.
BLOCKS = LOOP_ARRAYS
#: Their indices in ``O`` (block b of a row starts at column ``O[b]``), then the extras' and
#: the first of the controller part's blocks (its block b at ``O[B_PART + b]``).
B_T, B_X, B_XMEAS, B_YREF, B_DYREF, B_U, B_UAPPLIED, B_D = range(len(BLOCKS))
B_EXTRAS, B_PART = len(BLOCKS), len(BLOCKS) + 1

#: Constants of a run: step [s], index of the last step, divergence bound, whether noise is
#: drawn, and whether the plant holds the u of the controller's step rather than the
#: sample's (``controller.applied = "updated"``).
RunParams = namedtuple("RunParams", ["dt", "N", "bound", "has_noise", "updated"])
#: Constants of the compiled functions: the controller's and the plant's system parameters,
#: and the disturbance, reference and noise functions with their constants (``Fx``; in the
#: arguments of :func:`closed_loop`, the constants alone).
Constants = namedtuple("Constants", ["pc", "pp", "cd", "cr", "cn"])
#: One of the scenario's functions (compiled apart: :func:`fadi_mj.kernel.build`) and the
#: constants array it reads.
Fx = namedtuple("Fx", ["f", "c"])
#: Scratch of the loop, made by :func:`fadi_mj.kernel.work_arrays` (n channels, m inputs):
#:
#: - ``x`` (n): the plant's state at the sample; ``x_meas`` (n): x + the measurement noise
#:   ``meas_noise`` (n); ``d`` (n): the disturbances d_i(t, x);
#: - ``ref`` (2m): y_r and dy_r/dt of each chain, interleaved, split into ``y_ref`` and
#:   ``dy_ref`` (m each);
#: - ``u_applied`` (m): the input the plant holds over the step (the controller part's);
#: - ``f_obs`` (n): the controller's model's f at the measured state with the applied input,
#:   where the part fills it (:attr:`fadi_mj.parts.ControllerCode.fills_f_obs`: a plant
#:   integrating that f reuses it as its first stage).
Work = namedtuple("Work", ["x", "x_meas", "meas_noise", "d", "ref", "y_ref", "dy_ref",
                           "u_applied", "f_obs"])


@kernel
def record_row(out, j, O, t, x, xm, yr, dyr, u, v, dv, n, m):
    """Row ``j`` of the loop's own blocks: the values at the start of the step, u held over
    it (n channels, m inputs)."""
    out[j, O[B_T]] = t
    for i in range(n):
        out[j, O[B_X] + i] = x[i]
        out[j, O[B_XMEAS] + i] = xm[i]
        out[j, O[B_D] + i] = dv[i]
    for c in range(m):
        out[j, O[B_YREF] + c] = yr[c]
        out[j, O[B_DYREF] + c] = dyr[c]
        out[j, O[B_U] + c] = u[c]
        out[j, O[B_UAPPLIED] + c] = v[c]


@template()
def diverged(B, x, u, dv, yr, dyr, CS, info, n, m):
    """True (and what, which, value in ``info``) if a state or u is non-finite or beyond
    ``B``, or a checked state of the controller part is (``ctrl_bad``, ``ctrl_which``), or a
    disturbance or the reference is non-finite (n channels, m inputs); in that order. One pass
    without branches first: on the steps that find nothing (all but the last) it is the only
    one."""
    bad = False
    for i in range(n):
        bad |= not (-B < x[i] < B)
        bad |= not math.isfinite(dv[i])
    for c in range(m):
        bad |= not (-B < u[c] < B)
        bad |= not (math.isfinite(yr[c]) and math.isfinite(dyr[c]))
    bad |= ctrl_bad(B, CS)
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
    if ctrl_which(B, CS, info):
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


@template("dist")
def call_dist(t, x, out, c, rs):
    """The disturbances d(t, x) into ``out``: ``c`` is their :data:`Fx`, the scenario's
    function (compiled in a module of its own and called through its address, so that a
    loop serves every scenario whose expressions differ: :func:`closed_loop`) and its
    constants."""
    return c.f(t, x, out, c.c, rs)


@template("noise")
def call_noise(t, x, out, c, rs):
    """The measurement noise n(t, x), as :func:`call_dist`."""
    return c.f(t, x, out, c.c, rs)


@template("reference")
def call_reference(t, out, c):
    """y_r and dy_r/dt of every chain, as :func:`call_dist`."""
    return c.f(t, out, c.c)


@template("with_functions")
def functions_apart(EX0, FD, FR, FN):
    """The loop's EX with the scenario's functions given apart (``output.expressions =
    "apart"``): each with its constants, as :func:`call_dist` ... read them."""
    return Constants(EX0.pc, EX0.pp, Fx(FD, EX0.cd), Fx(FR, EX0.cr), Fx(FN, EX0.cn))


@template("with_functions")
def functions_inlined(EX0, FD, FR, FN):
    """EX as given (``output.expressions = "inlined"``): the module defines the scenario's
    functions itself, and ``FD``, ``FR``, ``FN`` are unused placeholders."""
    return EX0


@template()
def closed_loop(k0, k1, R, CP, CS, CW, PL, EX0, FD, FR, FN, RS, W, SD, out, O, info):
    """Steps ``k0 .. k1 - 1`` of the closed loop, one row of ``out`` each from row 0.

    Parameters
    ----------
    k0, k1 : int
        First step and one past the last; step k samples at t = k dt.
    R : RunParams
    CP, CS, CW
        The controller part's parameters, state (``CS.u``: its raw inputs) and scratch
        (:mod:`fadi_mj.parts`), advanced in place.
    PL : tuple
        The plant's data (its ``loop_data()``), read and advanced by ``plant_read`` and
        ``plant_step``.
    EX0 : Constants
        The constants; its ``cd``, ``cr``, ``cn`` those of ``FD``, ``FR``, ``FN``.
    FD, FR, FN
        With ``output.expressions = "apart"``, the scenario's disturbance, reference and
        noise functions (:func:`fadi_mj.kernel.expression_module`): the loop is compiled for
        their signature (:func:`fadi_mj.kernel.function_type`), not for them, so a scenario
        with other expressions runs the same compiled loop, and its calls read them with
        their constants as ``EX.cd`` ... (:data:`Fx`, ``with_functions``). With
        ``"inlined"`` (the default) the module defines them, compiled into the loop, and
        these are unused placeholders.
    RS : RandomState
        The noise's random draws (:mod:`fadi_mj.expr_runtime`).
    W : Work
    SD : fadi_mj.sampled.SampledData
        A sampled loop's rate, delay line, sensors and actuator (read only where the module's
        ``SAMPLED`` is true: :func:`sampled_loop`).
    out : (rows, columns) float array
        The results; block b of a row starts at column ``O[b]`` (:data:`BLOCKS`,
        :data:`B_EXTRAS`, :data:`B_PART`).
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
    At t_k the controller reads x_meas(t_k) = x(t_k) + noise (``ctrl_sample``), its states
    advance by one step with the derivatives evaluated there (``ctrl_advance``), and the plant
    goes from t_k to t_k + dt with the input held (docs/ALGORITHM.md, "Discretization"): the
    sample's, or with ``R.updated`` the one after the controller's step (the row's
    ``u_applied`` and extras are then rewritten with it, and a u beyond the divergence bound
    stops the run at that row before the plant holds it; the last row keeps the sample's).
    """
    if SAMPLED:
        return sampled_loop(k0, k1, R, CP, CS, CW, PL, EX0, FD, FR, FN, RS, W, SD, out, O,
                            info)
    EX = with_functions(EX0, FD, FR, FN)
    n, m = NX, NU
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
        ctrl_sample(CP, CS, CW, W, EX, xm, R.dt, k == 0, R.updated)
        dist(t, x, dv, EX.cd, RS)
        record_row(out, j, O, t, x, xm, W.y_ref, W.dy_ref, CS.u, W.u_applied, dv, n, m)
        ctrl_record(out, j, O, CS, CW)
        plant_extras(PL, out, j, O[B_EXTRAS], t, x, W.u_applied, dv)
        j += 1
        info[INFO_ROWS] = j
        if diverged(R.bound, x, CS.u, dv, W.y_ref, W.dy_ref, CS, info, n, m):
            return j, ST_DIVERGED
        if k == R.N:
            return j, ST_END
        ctrl_advance(CP, CS, CW, W, EX, xm, R.dt, R.updated)
        if R.updated:  # the plant holds the input of the step just taken; the row says so
            for c in range(m):
                out[j - 1, O[B_UAPPLIED] + c] = W.u_applied[c]
            plant_extras(PL, out, j - 1, O[B_EXTRAS], t, x, W.u_applied, dv)
            for c in range(m):  # checked before the plant holds it (ABB's u is unsaturated)
                if not (-R.bound < CS.u[c] < R.bound):
                    info[0], info[1], info[2] = DV_U, c, CS.u[c]
                    return j, ST_DIVERGED
        plant_step(PL, t, R.dt, W.u_applied, x, dv, EX, RS, W)
    return j, ST_OK


@template()
def sampled_loop(k0, k1, R, CP, CS, CW, PL, EX0, FD, FR, FN, RS, W, SD, out, O, info):
    """:func:`closed_loop` as a drive runs it (:mod:`fadi_mj.sampled`; docs/SAMPLED.md).

    Every step k reads the plant, the reference and the disturbances and writes its row, as
    :func:`closed_loop` does; only every ``SD.every``-th step (k = 0, every, 2 every, ...)
    is a sample: the sensors read x (``sense``, after the scenario's noise), the controller
    samples and steps over h = every dt, and the input it applies (after its step with
    ``R.updated``) enters the delay line (``command``: out again ``SD.delay`` samples later,
    quantized by the PWM). The rows between samples repeat the sample's ``x_meas``, ``u`` and
    the part's blocks (``hold``: the controller's arrays are its samples, held), and the
    input holds; the plant gets it with the dead time's error (``actuate``) at every physics
    step, and the row's ``u_applied`` is what the plant holds.
    """
    EX = with_functions(EX0, FD, FR, FN)
    n, m = NX, NU
    x, xm, dv = W.x, W.x_meas, W.d
    h = R.dt * SD.every
    j = 0
    for k in range(k0, k1):
        t = k * R.dt
        plant_read(PL, x)
        sample = k % SD.every == 0
        reference(t, W.ref, EX.cr)
        for c in range(m):
            W.y_ref[c] = W.ref[2 * c]
            W.dy_ref[c] = W.ref[2 * c + 1]
        if sample:
            if R.has_noise:
                noise(t, x, W.meas_noise, EX.cn, RS)
                for i in range(n):
                    xm[i] = x[i] + W.meas_noise[i]
            else:
                for i in range(n):
                    xm[i] = x[i]
            sense(SD, x, xm, h)
            ctrl_sample(CP, CS, CW, W, EX, xm, h, k == 0, R.updated)
        dist(t, x, dv, EX.cd, RS)
        record_row(out, j, O, t, x, xm, W.y_ref, W.dy_ref, CS.u, W.u_applied, dv, n, m)
        ctrl_record(out, j, O, CS, CW)
        hold(SD, out, j, sample)
        j += 1
        info[INFO_ROWS] = j
        if diverged(R.bound, x, CS.u, dv, W.y_ref, W.dy_ref, CS, info, n, m):
            plant_extras(PL, out, j - 1, O[B_EXTRAS], t, x, W.u_applied, dv)
            return j, ST_DIVERGED  # the row keeps the controller's own applied input
        if sample:
            if k < R.N:
                ctrl_advance(CP, CS, CW, W, EX, xm, h, R.updated)
                if R.updated:
                    for c in range(m):
                        if not (-R.bound < CS.u[c] < R.bound):
                            info[0], info[1], info[2] = DV_U, c, CS.u[c]
                            plant_extras(PL, out, j - 1, O[B_EXTRAS], t, x, W.u_applied, dv)
                            return j, ST_DIVERGED
            command(SD, W.u_applied, m)
        actuate(SD, x, m)
        for c in range(m):
            out[j - 1, O[B_UAPPLIED] + c] = SD.v[c]
        plant_extras(PL, out, j - 1, O[B_EXTRAS], t, x, SD.v, dv)
        if k == R.N:
            return j, ST_END
        plant_step(PL, t, R.dt, SD.v, x, dv, EX, RS, W)
    return j, ST_OK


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


@template("plant_extras")
def no_extras(PL, out, j, col, t, x, v, dv):
    """A plant without extra streams."""
    return 0
