"""Scenarios: TOML files read strictly into typed sections, and the objects built from them.

A scenario is a TOML file (or a built-in name: a file in ``scenarios/``); ``extends`` names
another whose values it overrides. Every key is declared once, with its type, default, unit
and meaning (:mod:`.schema`, and the keys a system's domain adds); the README's table is
generated from those declarations (:func:`schema_table`). :func:`load` reads, overrides,
checks and builds: ``load("arm_as_printed", {"controller.eps": 0.02})``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from .. import domains
from ..keys import REQUIRED, declared, default_of
from .build import MAX_SAMPLES, Scenario, build, check, default_table, make_controller, spec_table
from .files import (
    MAX_BYTES,
    MAX_EXTENDS,
    apply_overrides,
    builtin_names,
    load_raw,
    parse_toml,
    read_text,
    read_toml,
    resolve_path,
    scenario_dir,
    split_set,
    text_value,
    to_toml,
    toml_value,
)
from .schema import (
    CONTROLLERS,
    EXTENDED,
    SECTIONS,
    ScenarioError,
    ScenarioSpec,
    check_value,
)

__all__ = [
    "CONTROLLERS", "MAX_BYTES", "MAX_EXTENDS", "MAX_SAMPLES", "Scenario", "ScenarioError",
    "ScenarioSpec", "apply_overrides", "build", "builtin_names", "check", "check_value",
    "key_type", "keys", "load", "load_raw", "make_controller", "parse_toml", "read_text",
    "read_toml", "resolve_path", "scenario_dir", "schema_table", "spec_table", "split_set",
    "text_value", "to_toml", "toml_value",
]


class _Defaults(Mapping):
    """Defaults of dotted keys, for overrides of one entry of a defaulted list."""

    def __getitem__(self, path: str) -> Any:
        return default_table(path)

    def __iter__(self):  # pragma: no cover - not iterated
        return iter(())

    def __len__(self) -> int:  # pragma: no cover
        return 0


DEFAULTS = _Defaults()


def load(name_or_path: str | Path, overrides: Mapping[str, Any] | Sequence[str] = (), *,
         trust_code: bool = False) -> Scenario:
    """Load, override, check and build a scenario.

    Parameters
    ----------
    name_or_path : str or Path
        A built-in name (``fadi-mj list``) or a TOML file.
    overrides : mapping or sequence of str
        ``{"controller.eps": 0.02, "controller.k[0]": 2.0}`` (Python values) or
        ``["controller.eps=0.02"]`` (the command line's ``--set``, values as TOML).
    trust_code : bool
        Allow a system given as Python code (``system.kind = "module:function"``) to run.

    Raises
    ------
    ScenarioError
        One line naming the key and what is wrong.
    """
    raw = load_raw(name_or_path)
    if overrides:
        raw = apply_overrides(raw, overrides, defaults=DEFAULTS)
    return build(raw, source=str(name_or_path), trusted=trust_code)


def keys() -> list[tuple[str, Any, str]]:
    """Every declared key: (dotted path, field, where it applies)."""
    out = []
    for f in declared(ScenarioSpec):
        out.append((f.name, f, ""))
    for section, cls in SECTIONS.items():
        for f in declared(cls):
            out.append((f"{section}.{f.name}", f, ""))
        if section in EXTENDED:
            for d in domains.all_domains():
                ocls = getattr(d, EXTENDED[section])
                for f in declared(ocls) if ocls is not None else ():
                    out.append((f"{section}.{f.name}", f, f"system.kind = {d.name}"))
        if section == "controller":  # the shipped baselines' own sections (docs/BASELINES.md)
            from .. import controllers
            from ..keys import ControlTiming

            common = {f.name for f in declared(ControlTiming)} | {"kind"}
            for name in controllers.shipped():
                for f in declared(controllers.registered(name).section):
                    if f.name not in common:
                        out.append((f"controller.{f.name}", f, f"controller.kind = {name}"))
    return out


def key_type(path: str) -> str:
    """The declared type of a dotted key (``float`` for list entries and free tables)."""
    for p, f, _ in keys():
        if p == path:
            return f.metadata["type"]
    return "float"


def schema_table() -> str:
    """The Markdown table of every scenario key (the README's, ``fadi-mj keys``)."""
    rows = ["| key | type | default | unit | meaning |", "|---|---|---|---|---|"]
    for path, f, applies in keys():
        d = default_of(f)
        if d is REQUIRED:
            default = "required"
        elif isinstance(d, dict):
            default = "`{}`"
        else:
            default = "`" + toml_value(list(d) if isinstance(d, tuple) else d) + "`"
        where = f"{applies}: " if applies else ""
        rows.append(f"| `{path}` | {f.metadata['type']} | {default} | {f.metadata['unit']} | "
                    f"{where}{f.metadata['doc']} |")
    return "\n".join(rows)
