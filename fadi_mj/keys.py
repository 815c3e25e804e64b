"""How a scenario key is declared: one dataclass field with its type, default, unit and meaning.

The scenario's sections (:mod:`fadi_mj.scenario.schema`) and the keys a domain adds to them
(:mod:`fadi_mj.domains`) are frozen dataclasses whose fields are declared with :func:`key`;
the checker, the defaults, ``fadi-mj keys`` and the README's table all read these fields, so a
key is declared once. This module depends on nothing else of the package.
"""

from __future__ import annotations

import dataclasses
from typing import Any

#: Marks a key without a default.
REQUIRED: Any = dataclasses.MISSING

#: Defaults more than one layer reads, written here once: the controller kinds
#: (``controller.kind``, ``--controller``, ``compare``) and the magnitude beyond which a
#: state, u or an observer state counts as diverged (``output.divergence_bound``).
CONTROLLERS = ("fadi", "abb")
DEFAULT_DIVERGENCE_BOUND = 1e6
#: ``output.kernel`` and ``fadi_mj.run(kernel=)``: compiled where it can be, never, always.
KERNELS = ("auto", "python", "compiled")
#: ``output.expressions``: the scenario's functions compiled into the loop, or apart from it.
EXPRESSIONS = ("inlined", "apart")


def shortcuts(controller: str | None = None, plant: str | None = None,
              reading: str | None = None) -> dict[str, str]:
    """The scenario keys behind the faces' shortcuts (``fadi-mj run --controller --plant
    --inversion``, ``fadi_mj.run(controller=, plant=, reading=)``): the ones given."""
    given = {"controller.kind": controller, "plant.kind": plant,
             "controller.reading": reading}
    return {k: v for k, v in given.items() if v is not None}

#: The value types a key may have, as the checker knows them: ``float``, ``int``, ``bool``,
#: ``str``, ``expr`` (an expression of t and the states), ``expr_t`` (of t only), ``table``
#: (a free table of numbers and strings), ``list[float]``, ``list[str]``, ``list[expr]``,
#: ``list[int]``, ``list[list[float]]``, ``str|list[str]`` (a name or a list of names) and
#: ``table[any]`` (a table of any TOML values: a sweep's axes).
TYPES = ("float", "int", "bool", "str", "expr", "expr_t", "table", "list[float]", "list[str]",
         "list[expr]", "list[int]", "list[list[float]]", "str|list[str]", "table[any]",
         "expr_t|list[expr_t]", "float|list[float]")


def key(type: str, default: Any, unit: str, doc: str, *, choices: tuple[str, ...] = (),
        applies: str = "") -> Any:
    """A dataclass field declaring one scenario key.

    Parameters
    ----------
    type : str
        One of :data:`TYPES`.
    default : any
        The default, or :data:`REQUIRED`.
    unit : str
        SI unit (``-`` for none).
    doc : str
        Its meaning, one or two sentences (the README's table).
    choices : tuple of str
        For a ``str`` key with a fixed set of values: the values (checked by the scenario).
    applies : str
        Where the key applies, for the table (``"arm"``, ``"mujoco"``); empty: everywhere.
    """
    if type not in TYPES:
        raise ValueError(f"unknown key type {type!r}")
    meta = {"type": type, "unit": unit, "doc": doc, "choices": tuple(choices),
            "applies": applies}
    if default is REQUIRED:
        return dataclasses.field(metadata=meta)
    if isinstance(default, (list, dict)):
        frozen = tuple(default) if isinstance(default, list) else dict(default)
        return dataclasses.field(default_factory=lambda: _copy(frozen), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _copy(v: Any) -> Any:
    return dict(v) if isinstance(v, dict) else tuple(v)


def default_of(field: dataclasses.Field) -> Any:
    """The default of a declared key (:data:`REQUIRED` if it has none)."""
    if field.default is not dataclasses.MISSING:
        return field.default
    if field.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        return field.default_factory()  # type: ignore[misc]
    return REQUIRED


def declared(cls: type) -> list[dataclasses.Field]:
    """The declared keys of a section class, in order."""
    return [f for f in dataclasses.fields(cls) if "type" in f.metadata]


@dataclasses.dataclass(frozen=True, kw_only=True)
class ControlTiming:
    """The keys of ``[controller]`` that every kind has: when its samples are taken and when
    its input reaches the plant (docs/SAMPLED.md). Each shipped kind's section derives from
    it; a kind of one's own may too."""

    rate: float = key("float", 0.0, "Hz",
                      "The controller's sample rate, an integer divisor of the plant's step "
                      "rate 1/plant.dt (the plant holds the input between samples); 0: "
                      "every physics step (the default: exactly the loop of a scenario "
                      "without it).")
    dt: float = key("float", 0.0, "s",
                    "The controller's sample period instead of `rate` (one of the two); 0: "
                    "by `rate`.")
    delay_samples: int = key("int", 0, "-",
                             "Computation delay: the input computed from the samples at t_k "
                             "is applied from t_(k+d) (docs/SAMPLED.md: which combination "
                             "with `applied` is causal on hardware).")

