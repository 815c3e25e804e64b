"""The search space of a controller's gains (``fadi-mj tune``, docs/TUNING.md).

Each controller declares its own: every gain a scenario key, with its range, its scale and its
unit, and the constraints between them (:class:`Space`). The ranges are centred on the
scenario's own values (mostly a decade either side, log-scaled: gains that span decades), so
one declaration serves any plant; a user sets another range (``--space NAME=LO:HI[:log|lin]``)
or fixes keys (``--set``). FADI and ABB declare theirs here (:func:`adi_space`), every other
kind with its :class:`~fadi_mj.controllers.ControllerKind` (``space``).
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
        The scenario's own value (of the ratio, for a ratio).
    of : str, optional
        Sampled as a ratio to this key's value: ``key = ratio * of`` (FADI's eps to eps1,
        so that every sample keeps eps < eps1). Its name is then ``key/of``.
    """

    key: str
    lo: float
    hi: float
    log: bool
    unit: str
    default: float
    of: str | None = None

    def __post_init__(self) -> None:
        check_range(self.name, self.lo, self.hi, self.log, flag="the space's ")

    @property
    def name(self) -> str:
        """The sampled parameter's name (``--space``, trials.csv): the key, or ``key/of``."""
        return self.key if self.of is None else f"{self.key}/{self.of}"


@dataclass(frozen=True)
class Constraint:
    """A relation the gains must keep (``text`` says it; ``holds(values)`` checks it on
    scenario key -> value): a trial that breaks it is scored
    :data:`fadi_mj.studies.tune.PENALTY_CONSTRAINT` without a run."""

    text: str
    holds: Callable[[Mapping[str, float]], bool]


@dataclass(frozen=True)
class Space:
    """A controller's search space: its gains (:class:`Dim`), their constraints, the full
    value of every list key an entry of which is tuned (the entries not tuned keep it), and
    the scenario's value of every scalar key a ratio or a constraint reads (``values``: with
    the user's ``--set`` applied)."""

    dims: tuple[Dim, ...]
    constraints: tuple[Constraint, ...] = ()
    lists: Mapping[str, tuple[float, ...]] = field(default_factory=dict)
    values: Mapping[str, float] = field(default_factory=dict)

    @property
    def keys(self) -> tuple[str, ...]:
        """The sampled parameters' names."""
        return tuple(d.name for d in self.dims)

    def defaults(self) -> dict[str, float]:
        """The scenario's own gains, by parameter name (the study's first trial)."""
        return {d.name: d.default for d in self.dims}

    def resolve(self, params: Mapping[str, float]) -> dict[str, float]:
        """Scenario key -> value of the sampled ``params`` (name -> value): a ratio times
        its reference's value (tuned, or the scenario's)."""
        out = {d.key: float(params[d.name]) for d in self.dims if d.of is None}
        for d in self.dims:
            if d.of is not None:
                out[d.key] = float(params[d.name]) * out.get(d.of, self.values[d.of])
        return out

    def broken(self, params: Mapping[str, float]) -> list[str]:
        """The constraints ``params`` (name -> value) break (their text)."""
        full = {**self.values, **self.resolve({**self.defaults(), **params})}
        return [c.text for c in self.constraints if not c.holds(full)]

    def overrides(self, params: Mapping[str, float]) -> list[str]:
        """``params`` (name -> value) as scenario overrides (``KEY=VALUE``): a list key
        written whole, its tuned entries replaced."""
        from ..scenario import toml_value

        lists = {k: list(v) for k, v in self.lists.items()}
        out = []
        touched = set()
        for key, value in self.resolve(params).items():
            base, index = split_key(key)
            if index is None:
                out.append(f"{key}={value!r}")
            else:
                lists[base][index] = value
                touched.add(base)
        out += [f"{k}={toml_value(v)}" for k, v in lists.items() if k in touched]
        return out

    def narrowed(self, ranges: Mapping[str, tuple[float, float, bool | None]]) -> Space:
        """This space with the ranges of ``ranges`` (name -> lo, hi, log or None: the
        dimension's own scale); a name not in the space is a ValueError naming the ones that
        are."""
        own = {d.name: d for d in self.dims}
        for name in ranges:
            if name not in own:
                raise ValueError(f"--space {name}: not a gain of this controller's space "
                                 f"(its gains: {', '.join(own)})")
        dims = []
        for d in self.dims:
            if d.name in ranges:
                lo, hi, log = ranges[d.name]
                check_range(d.name, lo, hi, d.log if log is None else log)
                if d.of is not None and not (lo > 0 and hi < 1):
                    raise ValueError(f"--space {d.name}: a ratio of {d.key} to {d.of} keeps "
                                     f"0 < ratio < 1 (eq. 31), got {lo:g}:{hi:g}")
                d = replace(d, lo=lo, hi=hi, log=d.log if log is None else log)
            dims.append(d)
        return replace(self, dims=tuple(dims))

    def without(self, keys: Sequence[str]) -> Space:
        """This space less the gains fixed by ``keys`` (``--set``: a key or a whole list);
        a ratio to a fixed key stays (its reference is then the set value)."""
        fixed = set(keys)
        dims = tuple(d for d in self.dims if d.key not in fixed
                     and split_key(d.key)[0] not in fixed)
        return replace(self, dims=dims)


def check_range(name: str, lo: float, hi: float, log: bool, flag: str = "--space ") -> None:
    """A ValueError naming ``name`` (after ``flag``) for a range that is empty, not finite,
    or log-scaled over 0 or below."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"{flag}{name}: the range must be finite, got {lo:g}:{hi:g}")
    if not lo < hi:
        raise ValueError(f"{flag}{name}: LO must be < HI, got {lo:g}:{hi:g}")
    if log and not lo > 0:
        raise ValueError(f"{flag}{name}: a log scale needs LO > 0 (the range {lo:g}:{hi:g} "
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


#: The largest eps/eps1 FADI's space samples: the time scales stay apart (eq. 31).
MAX_EPS_RATIO = 0.5


def adi_space(sc: Any) -> Space:
    """FADI's and ABB's gains: k_i [1/s], eps (normalized time scale) and every observer's
    bound L_i (FADI's FTDOs; ABB has none). FADI's eps is sampled as its ratio to eps1
    (from a tenth of the scenario's ratio to :data:`MAX_EPS_RATIO`), so that every sample
    keeps 0 < eps < eps1 (eq. 31); the constraint stays for an eps fixed by ``--set``."""
    c = sc.spec.controller
    lists: dict[str, tuple[float, ...]] = {}
    dims = per_entry("controller.k", c.k, "1/s", lists)
    cons: list[Constraint] = []
    values = {"controller.eps": float(c.eps), "controller.eps1": float(c.eps1)}
    if c.kind == "fadi":
        dims.append(around("controller.eps1", c.eps1, "s (normalized)"))
        r0 = c.eps / c.eps1
        # up to MAX_EPS_RATIO, or halfway to 1 for a scenario whose own ratio is above it
        hi = min(DECADE * r0, MAX_EPS_RATIO) if r0 < MAX_EPS_RATIO else 0.5 * (1.0 + r0)
        dims.append(Dim("controller.eps", r0 / DECADE, hi, True, "1 (eps/eps1)", r0,
                        of="controller.eps1"))
        cons.append(Constraint("controller.eps < controller.eps1 (0 < eps << eps1, eq. 31)",
                               lambda v: v["controller.eps"] < v["controller.eps1"]))
        dims += per_entry("observer.L", sc.spec.observer.L, "unit of d_i / s^r_i", lists)
    else:
        dims.append(around("controller.eps", c.eps, "s (normalized)"))
    return Space(tuple(dims), tuple(cons), lists, values)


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
