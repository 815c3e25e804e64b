"""The contract of a controller part: what a controller gives the closed loop.

The closed loop (:func:`fadi_mj.loops.closed_loop`) knows no particular controller. It
samples the plant, measures, reads the reference, and calls the controller part's templates
(:func:`fadi_mj.core.jit.template`), bound in the generated module (:mod:`fadi_mj.kernel`)
under these names:

``ctrl_sample(CP, CS, CW, W, EX, xm, dt, first, updated)``
    The controller at the sample ``xm`` (the reference in ``W.y_ref``, ``W.dy_ref``; ``first``
    at the run's first sample; ``dt`` [s] the step just ended). Sets ``W.u_applied``, the input
    the plant holds over the step, always: the row records it (with ``updated``,
    ``ctrl_advance`` then replaces it, and the loop rewrites the row; the last row and a
    diverged one keep the sample's).
``ctrl_advance(CP, CS, CW, W, EX, xm, dt, updated)``
    The controller's own states over the step of ``dt`` [s]; with ``updated`` it sets
    ``W.u_applied`` from them (``controller.applied = "updated"``).
``ctrl_record(out, j, O, CS, CW)``
    Its recorded blocks into row ``j`` of ``out``: block b (:attr:`ControllerCode.blocks`)
    starts at column ``O[B_PART + b]`` (:data:`fadi_mj.loops.B_PART`).
``ctrl_bad(B, CS)``
    True where one of its checked states is non-finite or beyond the divergence bound ``B``
    (written without early returns: it runs on every step).
``ctrl_which(B, CS, info)``
    After ``ctrl_bad``: the first such state, as ``info[0] = DV_PART + b``, ``info[1]`` its
    column in block b, ``info[2]`` its value; True where it found one.

``CP``, ``CS`` and ``CW`` are the part's own: parameters, state (a namedtuple with at least
``u``, the raw inputs, m of them, that the loop records and checks) and scratch, numpy arrays,
numbers and namedtuples of them. ``W`` is the loop's (:data:`fadi_mj.loops.Work`), ``EX`` its
constants (``EX.pc``: the controller's model's constants). The module also holds ``NX`` and
``NU`` (states, inputs) and the part's own shape constants (:attr:`ControllerCode.constants`).

A controller object given to :func:`fadi_mj.simulation.run_loop` is a part where it has
``loop_part()`` (returning a :class:`ControllerPart`); the package's ADI controller is wrapped
by :func:`fadi_mj.controllers.part_of`. docs/api.md shows a complete one.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

#: The names a controller part binds (:mod:`fadi_mj.parts`' docstring gives their signatures).
CONTROLLER_SLOTS = ("ctrl_sample", "ctrl_advance", "ctrl_record", "ctrl_bad", "ctrl_which")


@dataclass(frozen=True)
class Block:
    """One recorded block of a controller part: ``len(labels)`` columns of each result row.

    Parameters
    ----------
    name : str
        The key of the result's array (``result.controller[name]``, ``trajectory.npz``).
    labels : tuple of str
        One label per column (Rerun streams ``controller/<label>``).
    units : tuple of str
        The SI unit of each column (``1`` for a pure number).
    what : str
        What a column is, in words, for a divergence message ("observer", "virtual control").
    stream : str or None
        The Rerun entity folder of its columns (``controller``: ``controller/<label>``), or
        None where the recording draws the block itself (ADI's observers, beside the states
        they estimate).
    """

    name: str
    labels: tuple[str, ...]
    units: tuple[str, ...]
    what: str = ""
    stream: str | None = "controller"

    def __post_init__(self) -> None:
        if not self.name.isidentifier():
            raise ValueError(f"a controller block's name must be an identifier: {self.name!r}")
        if len(self.labels) != len(self.units):
            raise ValueError(f"block {self.name!r}: {len(self.labels)} labels, "
                             f"{len(self.units)} units")

    @property
    def width(self) -> int:
        """Columns of the block."""
        return len(self.labels)

    def as_meta(self) -> dict[str, Any]:
        """The block as the run's metadata holds it (``meta["controller_blocks"][name]``)."""
        return {"labels": list(self.labels), "units": list(self.units), "what": self.what,
                "stream": self.stream}


@dataclass(frozen=True)
class ControllerCode:
    """What a controller part adds to a loop module (:func:`fadi_mj.kernel.build`).

    Attributes
    ----------
    templates : tuple of callables
        Templates bound by name (``bound_as``): the five of :data:`CONTROLLER_SLOTS` and the
        helpers they call through slots of their own.
    model : PureFeedbackSystem or None
        The controller's model, bound as ``sys_f`` (and ``sys_dfds``), or None where the part
        uses none.
    constants : dict
        Shape constants of the module (name -> int, bool or tuple of ints), e.g. the chains.
    bindings : tuple of str
        Binding lines the part writes itself (templates bound with names of their own, as
        ``name = KERNEL(bind(module.template, globals(), "name", ...))``), and ``bound`` the
        templates they bind.
    jacobian : bool
        The model's ``sys_dfdsj`` is bound too (the ``jacobian`` coupling).
    fills_f_obs : bool
        The part writes ``W.f_obs`` (the model's f at the sample with the held input) at each
        sample, so that a plant integrating that very f may reuse it.
    """

    templates: tuple[Callable[..., Any], ...]
    model: Any = None
    constants: dict[str, Any] = field(default_factory=dict)
    bindings: tuple[str, ...] = ()
    bound: tuple[Callable[..., Any], ...] = ()
    jacobian: bool = False
    fills_f_obs: bool = False

    def __post_init__(self) -> None:
        names = {getattr(t, "__fadi_template__", None) for t in self.templates}
        missing = [s for s in CONTROLLER_SLOTS if s not in names]
        if missing:
            raise ValueError(f"a controller part binds {', '.join(CONTROLLER_SLOTS)}; "
                             f"these templates are missing: {', '.join(missing)}")


class ControllerPart(Protocol):
    """A controller as the closed loop runs it.

    Attributes
    ----------
    name : str
        Its kind ("fadi", "abb", "pd", ...), for the run's metadata.
    system : PureFeedbackSystem
        The system it controls, for the run's sizes, labels, units and input limits.
    updated : bool
        The plant holds the input computed after the controller's step (``ctrl_advance``),
        not the one at the sample.
    """

    name: str
    system: Any
    updated: bool

    def loop_code(self) -> ControllerCode:
        """Its templates and constants (the same for every run of one shape)."""

    def loop_args(self) -> tuple[Any, Any, Any]:
        """(CP, CS, CW): its parameters, state (with ``u``) and scratch, advanced in place."""

    def blocks(self) -> Sequence[Block]:
        """Its recorded blocks, in the order ``ctrl_record`` writes them."""

    def meta(self) -> dict[str, Any]:
        """What the run's metadata says of it (merged into ``meta``)."""
