"""Controllers as parts of the closed loop (:mod:`fadi_mj.parts`), and the kinds a scenario names.

:func:`part_of` gives the part of a controller object: the ADI controller of the core
(:class:`fadi_mj.core.adi.ADIController`: FADI and ABB) is wrapped by
:class:`~fadi_mj.controllers.adi.AdiPart`; any other object is a part where it has
``loop_part()`` (or is one already: it has ``loop_code``).

``controller.kind`` names ``fadi`` or ``abb`` (the scenario's own ``[controller]`` keys), a
kind registered with :func:`register` (a :class:`ControllerKind`: its section of keys and how
it builds its controller), or ``module:NAME``, a :class:`ControllerKind` named NAME in a
Python module beside the scenario file or on ``sys.path``, which runs only with
``--trust-code`` (docs/api.md, "A controller of your own").
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ..keys import CONTROLLERS
from ..usercode import import_beside, untrusted


@dataclass(frozen=True)
class ControllerKind:
    """A controller a scenario names by ``controller.kind``.

    Parameters
    ----------
    name : str
        The value of ``controller.kind``.
    description : str
        One line (``fadi-mj keys``).
    section : type
        A frozen dataclass of its ``[controller]`` keys, each declared with
        :func:`fadi_mj.keys.key` (type, default, SI unit, meaning); it has ``kind``.
    build : callable
        ``build(spec, nominal)``: the controller (a part, :mod:`fadi_mj.parts`) of the
        checked scenario ``spec`` on the nominal model (``nominal.system``), at its initial
        state; a ValueError names the key at fault.
    adopt : callable, optional
        ``adopt(adi_keys)``: where an override switches a scenario written for FADI or ABB
        to this kind (``--controller``), the keys of this kind's section that its written
        rule derives from the ADI controller's keys (``{"omega_c": ...}`` from the gains
        k_i), each unless given (:func:`fadi_mj.scenario.files.switch_controller`).
    space : callable, optional
        ``space(scenario)``: its gains' search space for ``fadi-mj tune``
        (:class:`fadi_mj.controllers.space.Space`, centred on the built scenario's values).
    """

    name: str
    description: str
    section: type
    build: Callable[[Any, Any], Any]
    adopt: Callable[[dict[str, Any]], dict[str, Any]] | None = None
    space: Callable[[Any], Any] | None = None


_KINDS: dict[str, ControllerKind] = {}
_MODULES: list[str] = []


def register(kind: ControllerKind, module: str | None = None) -> ControllerKind:
    """Make ``kind`` a value of ``controller.kind`` (returns it), replacing one of its name.

    ``module`` is the importable module that registers it when imported; worker processes of
    a sweep import it to know the kind too (default: the module of ``kind.build``). A module
    found beside a scenario file (``module:NAME``) is not importable by name elsewhere: a
    worker resolves it from the scenario, with its trust, as this process did.
    """
    if kind.name in CONTROLLERS or ":" in kind.name or not kind.name:
        raise ValueError(f"controller kind {kind.name!r}: the names fadi and abb, and names "
                         f"with ':' (module:NAME), are taken")
    _KINDS[kind.name] = kind
    mod = module or getattr(kind.build, "__module__", None)
    beside = getattr(sys.modules.get(mod or ""), "__fadi_beside__", None)
    if mod and not beside and mod not in _MODULES and not mod.startswith("fadi_mj."):
        _MODULES.append(mod)
    return kind


_LOADED = False


def _builtin() -> None:
    """Register the controllers shipped with the package: every module of this package that
    registers a kind (the baselines: ladrc, pid, sta), imported on first use. A new shipped
    controller is a module here and nothing else."""
    global _LOADED
    if _LOADED:
        return
    _LOADED = True
    import importlib
    import pkgutil

    for mod in pkgutil.iter_modules(__path__):
        importlib.import_module(f"{__name__}.{mod.name}")


def registered(name: str) -> ControllerKind | None:
    """The registered kind of that name (the shipped baselines included), or None."""
    _builtin()
    return _KINDS.get(name)


def shipped() -> list[str]:
    """The kinds the package ships beyond fadi and abb (the baselines), by name."""
    _builtin()
    return [k for k, v in _KINDS.items()
            if getattr(v.build, "__module__", "").startswith("fadi_mj.")]


def modules() -> list[str]:
    """The modules outside the package that registered kinds (a worker imports them)."""
    return list(_MODULES)


def names() -> list[str]:
    """Every value ``controller.kind`` takes without code named in the scenario."""
    _builtin()
    return [*CONTROLLERS, *_KINDS]


def kind_of(name: str, source: str = "", trusted: bool = False) -> ControllerKind | None:
    """The registered or named (``module:NAME``) kind ``controller.kind = name`` means; None
    for the ADI kinds (``fadi``, ``abb``). ValueError for an unknown name, or for code named
    without ``trusted``."""
    if name in CONTROLLERS:
        return None
    _builtin()
    if name in _KINDS:
        return _KINDS[name]
    mod_name, sep, attr = name.partition(":")
    if not (sep and mod_name and attr):
        from ..scenario.schema import did_you_mean

        others = f", nor a registered kind ({', '.join(_KINDS)})" if _KINDS else ""
        raise ValueError(f"controller.kind: {name!r} is not one of {', '.join(CONTROLLERS)}"
                         f"{did_you_mean(name, names())}{others}; or module:NAME for a "
                         f"controller of your own, with --trust-code")
    if not trusted:
        raise ValueError(untrusted("controller.kind", name))
    try:
        module = import_beside(mod_name, source)
    except Exception as exc:  # the user's code: report, don't crash
        raise ValueError(f"controller.kind: cannot import module {mod_name!r} "
                         f"({type(exc).__name__}: {exc})") from None
    kind = getattr(module, attr, None)
    if not isinstance(kind, ControllerKind):
        raise ValueError(f"controller.kind: module {mod_name!r} has no ControllerKind "
                         f"named {attr!r}")
    return kind


def part_of(controller: Any) -> Any:
    """The loop part of ``controller`` (raises TypeError for an object that is none)."""
    from ..core.adi import ADIController

    if isinstance(controller, ADIController):  # made afresh: it reads the controller's
        from .adi import AdiPart  # options (applied, observers) as they are now

        return AdiPart(controller)
    part = controller.loop_part() if hasattr(controller, "loop_part") else controller
    missing = [a for a in _CONTRACT if not hasattr(part, a)]
    if missing:
        raise TypeError(f"{type(part).__name__} is not a controller of the closed loop: it "
                        f"lacks {', '.join(missing)} (fadi_mj.parts.ControllerPart)")
    return part


#: What a controller part has (:class:`fadi_mj.parts.ControllerPart`).
_CONTRACT = ("name", "system", "updated", "loop_code", "loop_args", "blocks", "meta")
