"""Domain ``python``: a system given by a Python function, ``system.kind = "module:function"``.

The function receives the constants table (``system.constants``; for the true plant with
``plant.constants`` over it) and returns a :class:`~fadi_mj.core.system.PureFeedbackSystem`.
Building it runs that code, so it is refused unless the user says ``--trust-code`` (the
scenario's ``trusted`` flag): a scenario file is data anyone may send. The module is found
beside the scenario file first, then on ``sys.path``. Its f is compiled into the loop where
numba can compile it, and otherwise runs uncompiled (the run's meta says why).
"""

from __future__ import annotations

from typing import Any

from ...core.system import PureFeedbackSystem
from ...usercode import import_beside
from .. import register
from ..base import Domain, Model


class PythonDomain(Domain):
    """A system built by a trusted Python function."""

    name = "python"
    description = "module:function returning a PureFeedbackSystem (runs only with --trust-code)"
    runs_code = True

    def matches(self, kind: str) -> bool:
        mod, sep, fn = kind.partition(":")
        return bool(sep and mod and fn)

    def models(self, spec: Any, source: str) -> tuple[Model, Model]:
        kind = spec.system.kind
        mod_name, _, fn_name = kind.partition(":")
        try:
            mod = import_beside(mod_name, source)
        except Exception as exc:  # the user's code: report, don't crash
            raise ValueError(f"system.kind: cannot import module {mod_name!r} "
                             f"({type(exc).__name__}: {exc})") from None
        fn = getattr(mod, fn_name, None)
        if not callable(fn):
            raise ValueError(f"system.kind: module {mod_name!r} has no function {fn_name!r}")
        out = []
        for consts in (dict(spec.system.constants),
                       {**spec.system.constants, **spec.plant.constants}):
            try:
                system = fn(dict(consts))
            except Exception as exc:  # the user's code: report, don't crash
                raise ValueError(f"system.kind: {kind} raised {type(exc).__name__}: {exc}"
                                 ) from None
            if not isinstance(system, PureFeedbackSystem):
                raise ValueError(f"system.kind: {kind} returned {type(system).__name__}, "
                                 f"not a PureFeedbackSystem")
            out.append(Model(system, None, consts))
        return out[0], out[1]


register(PythonDomain())
