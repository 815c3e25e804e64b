"""The FTDOs' discretizations as parts of the ADI controller: one set of templates each.

Each entry of :data:`OBSERVERS` is the three steps a discretization binds, as
``observer_before`` (on a new sample, before the controller), ``observer_sample`` (what it
keeps of the sample) and ``observer_after`` (after the controller's step):

- ``implicit``: the non-recursive implicit Euler step on the new sample
  (:func:`fadi_mj.core.ftdo.ired_update`, docs/ALGORITHM.md "Discretization"), over the step
  just ended; it keeps f and the input of each sample;
- ``euler`` and ``taylor``: the explicit steps (:func:`fadi_mj.core.ftdo.ftdo_update`) after
  the controller's;
- ``none``: no observers (ABB).

The implicit step's observers are bound once per order (:func:`ired_lines`), so that LLVM
sees every offset and order as a constant.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from ..core.adi import observer_slots
from ..core.ftdo import ftdo_update, ired_observer, observer_increment
from ..core.jit import Slot, template
from ..loops import sys_f

ired_fixed = Slot("ired_update over the module's implicit observers (ired_group chain)")
ired_next = Slot("the next group of ired_fixed's chain (or ired_end)")
IRED_ORDER = IRED_GROUP = Slot("an ired_group's order r and (index, offset, coefficient) each")


@template("observer_before")
def observer_implicit(P, OM, xm, CW, EX, dt, z, update):
    """The implicit observers' step on the new sample ``xm`` (:func:`fadi_mj.core.ftdo.\
ired_update`, bound as ``ired_fixed``: one call per observer, their offsets and orders
    written in, :func:`ired_lines`), with the increment of the known f over the step just
    ended: f at its end (``xm``) and at its start, both with the input held over it
    (:func:`fadi_mj.core.ftdo.observer_increment`). The estimates go to ``z``, with
    ``update`` only (not before a sample is kept, nor at the first sample with ``init_z``);
    f at the end is evaluated on every step, the first sample included (where it is not
    used), so that the step computes what it shares with the controller's f and the
    observers' f at the sample once (with the module's shape constants)."""
    n = len(P.zoff) - 1
    observer_slots(P, xm, OM.vprev, CW.obs_slots)
    for i in range(n):
        OM.fnew[i] = sys_f(i, xm, CW.obs_slots, EX.pc)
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
def no_observer_before(P, OM, xm, CW, EX, dt, z, update):
    """Explicit observers update at the step's end (:func:`observer_explicit`)."""
    return 0


@template("observer_sample")
def no_observer_sample(OM, fo, v):
    """Explicit observers keep nothing between steps."""
    return 0


@template("observer_after")
def observer_explicit(P, z, xm, W, CW, dt):
    """The explicit observers' step (``euler``, ``taylor``: :func:`fadi_mj.core.ftdo.\
ftdo_update`) with f at the sample and the applied input (``W.f_obs``)."""
    ftdo_update(z, P.zoff, P.lam, xm, W.f_obs, dt, P.disc, CW.dz, CW.z_old)


@template("observer_after")
def no_observer_after(P, z, xm, W, CW, dt):
    """Implicit observers update on the next sample (:func:`observer_implicit`)."""
    return 0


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


#: The steps of each discretization: (observer_before, observer_sample, observer_after).
OBSERVERS: dict[str, tuple[Callable[..., Any], ...]] = {
    "implicit": (observer_implicit, remember_sample, no_observer_after),
    "euler": (no_observer_before, no_observer_sample, observer_explicit),
    "taylor": (no_observer_before, no_observer_sample, observer_explicit),
    "none": (no_observer_before, no_observer_sample, no_observer_after),
}


def ired_lines(zoff: Sequence[int]) -> tuple[list[str], list[Callable[..., Any]]]:
    """The binding lines of ``ired_fixed``: :func:`fadi_mj.core.ftdo.ired_update` over the
    observers at offsets ``zoff`` as a chain of :func:`ired_group` bindings, one per order (in
    order of first appearance), each with its order and its observers' offsets and
    coefficients as constants; and the templates they bind."""
    orders = [zoff[i + 1] - zoff[i] - 1 for i in range(len(zoff) - 1)]
    c0 = [sum((r + 1) * (r + 1) for r in orders[:i]) for i in range(len(orders))]
    groups = [(r, tuple((i, zoff[i], c0[i]) for i, ri in enumerate(orders) if ri == r))
              for r in dict.fromkeys(orders)]
    names = ["ired_fixed", *(f"ired_fixed_{g + 1}" for g in range(len(groups)))]
    mod = __name__
    lines = [f"{names[-1]} = KERNEL(bind({mod}.ired_end, globals(), {names[-1]!r}))"]
    for g in reversed(range(len(groups))):
        r, group = groups[g]
        lines.append(f"{names[g]} = KERNEL(bind({mod}.ired_group, globals(), "
                     f"{names[g]!r}, IRED_ORDER={r}, IRED_GROUP={group!r}, "
                     f"ired_next={names[g + 1]}))")
    return lines, [ired_group, ired_end]
