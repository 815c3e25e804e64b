"""The registry of domains: the systems the package can run, each a folder of its own.

Built in: :mod:`~fadi_mj.domains.numerical` (the paper's example 1),
:mod:`~fadi_mj.domains.arm` (example 2, on the analytic plant and on MuJoCo),
:mod:`~fadi_mj.domains.expressions` (a system given by its f_i in the scenario file) and
:mod:`~fadi_mj.domains.python` (a Python function, with ``--trust-code``). Installed packages
add theirs through the entry point group ``fadi_mj.domains`` (an object with the
:class:`~fadi_mj.domains.base.Domain` interface), and code adds one with :func:`register`.
"""

from __future__ import annotations

import importlib
import importlib.metadata

from .base import Domain, Model, Stream, View

__all__ = ["Domain", "Model", "Stream", "View", "all_domains", "get",
           "modules", "names", "register"]

_BUILTIN = ("numerical", "arm", "two_link", "serial_arm", "expressions", "python")
_REGISTRY: dict[str, Domain] = {}
_MODULES: list[str] = []
_LOADED = [False]


def register(domain: Domain, module: str | None = None) -> Domain:
    """Add ``domain`` to the registry (replacing one of the same name).

    ``module`` is the importable module that registers it when imported; worker processes of
    a sweep import it to know the domain too (default: the domain class's module).
    """
    if not domain.name:
        raise ValueError("a domain needs a name")
    _REGISTRY[domain.name] = domain
    mod = module or type(domain).__module__
    if mod not in _MODULES and not mod.startswith("fadi_mj.domains."):
        _MODULES.append(mod)
    return domain


def _load() -> None:
    if _LOADED[0]:
        return
    _LOADED[0] = True
    for name in _BUILTIN:
        importlib.import_module(f"{__name__}.{name}")
    try:
        eps = importlib.metadata.entry_points(group="fadi_mj.domains")
    except Exception:  # pragma: no cover - broken metadata of another package
        eps = ()
    for ep in eps:
        try:
            obj = ep.load()
        except Exception as exc:  # an installed plugin that fails to import: say, go on
            import warnings

            warnings.warn(f"domain plug-in {ep.name!r} failed to load: {exc}", stacklevel=2)
            continue
        register(obj() if isinstance(obj, type) else obj, ep.module)


def all_domains() -> list[Domain]:
    """Every registered domain, built-ins first."""
    _load()
    return list(_REGISTRY.values())


def names() -> list[str]:
    """The names ``system.kind`` accepts (and ``module:function`` for Python code)."""
    return [d.name for d in all_domains()]


def get(kind: str) -> Domain:
    """The domain ``system.kind = kind`` names; ValueError naming the choices otherwise."""
    for d in all_domains():
        if d.matches(kind):
            return d
    known = ", ".join(n for n in names() if n != "python")
    raise ValueError(f"system.kind: unknown system {kind!r} (built in: {known}; or "
                     f"module:function for a Python system, with --trust-code)")


def modules() -> list[str]:
    """The modules outside the package that registered domains (a worker imports them)."""
    _load()
    return list(_MODULES)
