"""Parameters of a domain from a scenario's constants table, with messages naming the key."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

T = TypeVar("T")


def parameters_from(cls: type[T], consts: Mapping[str, Any], prefix: str, what: str,
                    base: T | None = None, positive: bool = False,
                    build: Callable[[T], Any] | None = None) -> T:
    """``cls`` (a frozen dataclass of constants) with ``consts`` over its defaults (or over
    ``base``).

    Every name must be a field and every value a finite number (> 0 with ``positive``);
    ``build``, if given, is called on the result and a ValueError it raises (``"M: ..."``,
    naming the field) comes back as ``"prefix.M: ..."``.
    """
    fields = [f.name for f in dataclasses.fields(cls)]
    for k, v in consts.items():
        if k not in fields:
            raise ValueError(f"{prefix}.{k}: unknown constant of {what} (known: "
                             f"{', '.join(fields)})")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"{prefix}.{k}: expected a finite number, got {v!r}")
        if positive and v <= 0:
            raise ValueError(f"{prefix}.{k}: must be > 0, got {v!r}")
    start = base if base is not None else cls()
    p = dataclasses.replace(start, **{k: float(v) for k, v in consts.items()})
    if build is not None:
        try:
            build(p)
        except ValueError as exc:
            raise ValueError(f"{prefix}.{exc}") from None
    return p


def constant(default: float, unit: str, doc: str) -> Any:
    """A field of a domain's frozen dataclass of constants: its default, its SI unit (``"-"``
    for none) and what it is, with the paper's symbol. ``fadi-mj show`` prints the unit beside
    the value, and a sweep's table and figure name it for a swept constant
    (:func:`units_of`, :attr:`fadi_mj.domains.base.Model.units`)."""
    return dataclasses.field(default=default, metadata={"unit": unit, "doc": doc})


def units_of(cls: Any) -> dict[str, str]:
    """name -> SI unit of each constant of ``cls`` (or of an instance) declared with
    :func:`constant`; a field without one is left out."""
    return {f.name: f.metadata["unit"] for f in dataclasses.fields(cls)
            if "unit" in f.metadata}

