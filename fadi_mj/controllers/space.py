"""The search space of a controller's gains (``fadi-mj tune``, docs/TUNING.md).

Each controller declares its own: every gain a scenario key, with its range, its scale and its
unit, and the constraints between them (:class:`Space`). The ranges are centred on the
scenario's own values (a decade either side, log-scaled: gains that span decades), so one
declaration serves any plant; a user narrows them (``--space KEY=LO:HI[:log]``) or fixes keys
(``--set``). FADI and ABB declare theirs here (:func:`adi_space`), every other kind with its
:class:`~fadi_mj.controllers.ControllerKind` (``space``).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

#: The default range of a gain: its scenario value divided and multiplied by this factor.
DECADE = 10.0


@dataclass(frozen=True)
class Dim:
    """One tuned gain.

    Parameters
    ----------
    key : str
        Its scenario key; an entry of a list key is ``KEY[i]`` (``controller.k[0]``).
    lo, hi : float
        Its range, lo < hi (> 0 where ``log``).
    log : bool
        Sampled on a log scale (a gain that spans decades).
    unit : str
        Its SI unit.
    default : float
        The scenario's own value.
    """

    key: str
    lo: float
    hi: float
    log: bool
    unit: str
    default: float

    def __post_init__(self) -> None:
        check_range(self.key, self.lo, self.hi, self.log)


@dataclass(frozen=True)
class Constraint:
    """A relation the gains must keep (``text`` says it; ``holds(params)`` checks it): a
    trial that breaks it is scored :data:`fadi_mj.studies.tune.PENALTY_CONSTRAINT` without a
    run."""

    text: str
    holds: Callable[[Mapping[str, float]], bool]


@dataclass(frozen=True)
class Space:
    """A controller's search space: its gains (:class:`Dim`), their constraints, and the full
    value of every list key an entry of which is tuned (the entries not tuned keep it)."""

    dims: tuple[Dim, ...]
    constraints: tuple[Constraint, ...] = ()
    lists: Mapping[str, tuple[float, ...]] = field(default_factory=dict)

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(d.key for d in self.dims)

    def defaults(self) -> dict[str, float]:
        """The scenario's own gains (the study's first trial)."""
        return {d.key: d.default for d in self.dims}

    def broken(self, params: Mapping[str, float]) -> list[str]:
        """The constraints ``params`` break (their text)."""
        full = {**self.defaults(), **params}
        return [c.text for c in self.constraints if not c.holds(full)]

    def overrides(self, params: Mapping[str, float]) -> list[str]:
        """``params`` (key -> value) as scenario overrides (``KEY=VALUE``): a list key
        written whole, its tuned entries replaced."""
        from ..scenario import toml_value

        lists = {k: list(v) for k, v in self.lists.items()}
        out = []
        for key, value in params.items():
            base, index = split_key(key)
            if index is None:
                out.append(f"{key}={float(value)!r}")
            else:
                lists[base][index] = float(value)
        touched = {split_key(k)[0] for k in params if split_key(k)[1] is not None}
        out += [f"{k}={toml_value(v)}" for k, v in lists.items() if k in touched]
        return out

    def narrowed(self, ranges: Mapping[str, tuple[float, float, bool | None]]) -> Space:
        """This space with the ranges of ``ranges`` (key -> lo, hi, log or None: the
        dimension's own scale); a key not in the space is a ValueError naming the ones that
        are."""
        own = {d.key: d for d in self.dims}
        for key in ranges:
            if key not in own:
                raise ValueError(f"--space {key}: not a gain of this controller's space "
                                 f"(its gains: {', '.join(own)})")
        dims = []
        for d in self.dims:
            if d.key in ranges:
                lo, hi, log = ranges[d.key]
                d = replace(d, lo=lo, hi=hi, log=d.log if log is None else log)
            dims.append(d)
        return replace(self, dims=tuple(dims))

    def without(self, keys: Sequence[str]) -> Space:
        """This space less the gains fixed by ``keys`` (``--set``: a key or a whole list)."""
        fixed = set(keys)
        dims = tuple(d for d in self.dims if d.key not in fixed
                     and split_key(d.key)[0] not in fixed)
        return replace(self, dims=dims)


def check_range(key: str, lo: float, hi: float, log: bool) -> None:
    """A ValueError naming ``key`` for a range that is empty, not finite, or log-scaled over
    0 or below."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"--space {key}: the range must be finite, got {lo:g}:{hi:g}")
    if not lo < hi:
        raise ValueError(f"--space {key}: LO must be < HI, got {lo:g}:{hi:g}")
    if log and not lo > 0:
        raise ValueError(f"--space {key}: a log scale needs LO > 0 (the range {lo:g}:{hi:g} "
                         f"includes 0 or less)")


_INDEXED = re.compile(r"^(.+)\[(\d+)\]$")


def split_key(key: str) -> tuple[str, int | None]:
    """``controller.k[2]`` -> (``controller.k``, 2); a plain key -> (key, None)."""
    m = _INDEXED.match(key)
    return (m.group(1), int(m.group(2))) if m else (key, None)


def around(key: str, value: float, unit: str, factor: float = DECADE) -> Dim:
    """A log-scaled gain from value/factor to value*factor."""
    return Dim(key, value / factor, value * factor, True, unit, float(value))


def per_entry(key: str, values: Sequence[float], unit: str,
              lists: dict[str, tuple[float, ...]]) -> list[Dim]:
    """Every positive entry of the list key ``key`` (its full value into ``lists``)."""
    lists[key] = tuple(float(v) for v in values)
    return [around(f"{key}[{i}]", float(v), unit) for i, v in enumerate(values) if v > 0]


def adi_space(sc: Any) -> Space:
    """FADI's and ABB's gains: k_i [1/s], eps and (FADI) eps1 (normalized time scales, with
    0 < eps < eps1: eq. 31) and every observer's bound L_i (FADI's FTDOs; ABB has none)."""
    c = sc.spec.controller
    lists: dict[str, tuple[float, ...]] = {}
    dims = per_entry("controller.k", c.k, "1/s", lists)
    dims.append(around("controller.eps", c.eps, "s (normalized)"))
    cons: list[Constraint] = []
    if c.kind == "fadi":
        dims.append(around("controller.eps1", c.eps1, "s (normalized)"))
        cons.append(Constraint("controller.eps < controller.eps1 (0 < eps << eps1, eq. 31)",
                               lambda p: p["controller.eps"] < p["controller.eps1"]))
        dims += per_entry("observer.L", sc.spec.observer.L, "unit of d_i / s^r_i", lists)
    return Space(tuple(dims), tuple(cons), lists)


def space_of(sc: Any) -> Space:
    """The search space of the scenario's controller (built: its rules' gains resolved)."""
    kind = sc.spec.controller.kind
    if kind in ("fadi", "abb"):
        return adi_space(sc)
    from . import registered

    declared = getattr(registered(kind), "space", None)
    if declared is None:
        raise ValueError(f"controller.kind = {kind!r}: declares no search space (a "
                         f"ControllerKind's space)")
    return declared(sc)


__all__ = ["Constraint", "Dim", "Space", "adi_space", "around", "check_range", "per_entry",
           "space_of", "split_key"]
