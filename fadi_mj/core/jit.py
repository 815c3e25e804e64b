"""One decorator for every numerical step function: numba compiles it where numba is installed.

Every step of the numerics (observers, reconstruction, controller, plants, expressions, the
closed loop) is written once, as a function over flat arrays and scalars, and decorated with
:func:`kernel`. Where numba is installed that gives a compiled dispatcher (cached on disk);
where it is not, the function itself. :func:`pure` gives the uncompiled reference of any kernel:
the same Python code, with every kernel it calls replaced by its own uncompiled reference, so
the pure-Python path runs exactly the functions the compiled path runs.

Rules for kernel code (so that both paths agree bit for bit):

- call other kernels by their bare global name (``ftdo_update(...)``, never ``mod.fn(...)``);
- read and write numpy arrays, scalars and namedtuples only;
- no Python exceptions for floating-point edge cases: guard domains explicitly (IEEE 754
  semantics, as numba gives with ``error_model="numpy"``).

numba is imported here only. ``FADI_MJ_DISABLE_NUMBA=1`` runs everything uncompiled, as if
numba were absent.
"""

from __future__ import annotations

import os
import re
import types
from collections.abc import Callable
from typing import Any

try:  # pragma: no cover - exercised where numba is missing
    if os.environ.get("FADI_MJ_DISABLE_NUMBA", "") not in ("", "0"):
        raise ImportError("disabled by FADI_MJ_DISABLE_NUMBA")
    import numba
    from numba.core.dispatcher import Dispatcher
except ImportError as _exc:  # pragma: no cover
    numba = None
    Dispatcher = ()  # isinstance(x, ()) is always False
    NUMBA_MISSING = str(_exc)
else:
    NUMBA_MISSING = ""

#: Options of every compiled kernel: cached on disk, GIL released, IEEE arithmetic (a division
#: by zero gives inf or nan, as numpy, instead of raising), inlined into its callers at numba's
#: level (so the loop is one function and LLVM sees through it), and without numba's
#: reference counting (kernels allocate nothing; the counts on the arrays passed between the
#: inlined steps cost more than half the step before).
JIT_OPTIONS: dict[str, Any] = {"cache": True, "nogil": True, "error_model": "numpy",
                               "inline": "always", "_nrt": False}


def _noalias_option() -> bool:
    """Teach numba's CPU target the ``noalias`` option (its compiler flag of that name marks
    every pointer argument of the compiled function ``noalias``; numba has the flag but no
    option for it). False where this numba lacks the flag: kernels then compile without it,
    with the same numbers."""
    try:
        from numba.core.compiler import Flags
        from numba.core.cpu import CPUTargetOptions
        from numba.core.options import TargetOptions

        if not hasattr(Flags, "noalias"):
            return False
        if not hasattr(CPUTargetOptions, "noalias"):
            CPUTargetOptions.noalias = TargetOptions.Mapping("noalias")
        return True
    except Exception:  # pragma: no cover - a numba without these internals
        return False


#: True where :func:`kernel` can mark arguments ``noalias``.
NOALIAS = numba is not None and _noalias_option()


def _module_cache_locator() -> bool:
    """Teach numba's disk cache where a bound template's compiled code goes: beside the
    generated module that binds it (its ``__pycache__``, or under ``NUMBA_CACHE_DIR`` as
    that module's own functions would be), stamped by that module's file, not by the
    template's (:func:`bind`: the code is the template's, the globals the module's). So
    ``FADI_MJ_CACHE_DIR`` holds a loop's module and its compiled code together, as before
    the templates were bound. False where this numba lacks the locator interface (the cache
    then follows the template's file)."""
    try:
        from numba.core import caching, config

        class GeneratedModuleLocator(caching._SourceFileBackedLocatorMixin,
                                     caching._CacheLocator):
            def __init__(self, py_func: Any, py_file: str) -> None:
                self._py_file = py_func.__fadi_module_file__
                self._lineno = py_func.__code__.co_firstlineno
                if config.CACHE_DIR:
                    self._cache_path = os.path.join(
                        config.CACHE_DIR, self.get_suitable_cache_subpath(self._py_file))
                else:
                    self._cache_path = os.path.join(os.path.dirname(self._py_file),
                                                    "__pycache__")

            def get_cache_path(self) -> str:
                return self._cache_path

            @classmethod
            def from_function(cls, py_func: Any, py_file: str) -> Any:
                if not getattr(py_func, "__fadi_module_file__", None):
                    return None
                return super().from_function(py_func, py_func.__fadi_module_file__)

        caching.CacheImpl._locator_classes.insert(0, GeneratedModuleLocator)
        return True
    except Exception:  # pragma: no cover - a numba without these internals
        return False


#: True where a bound template's compiled code is cached beside its generated module.
MODULE_CACHE = numba is not None and _module_cache_locator()

_PURE_OVERRIDE: dict[int, Callable[..., Any]] = {}
_PURE_MEMO: dict[int, Callable[..., Any]] = {}


def available() -> bool:
    """True if numba imported: kernels are compiled."""
    return numba is not None


def kernel(fn: Callable[..., Any] | None = None, *, pure: Callable[..., Any] | None = None,
           cache: bool = True, noalias: bool = False, inline: bool = True) -> Any:
    """Compile ``fn`` with numba where it is installed (``@kernel`` or ``@kernel(...)``).

    Parameters
    ----------
    fn : callable
        The step function.
    pure : callable, optional
        A Python implementation to use on the uncompiled path instead of ``fn`` itself, for
        the few kernels whose compiled form uses what Python lacks (a call through a C function
        pointer). Without numba it is the kernel.
    cache : bool
        Cache the compiled code on disk (False for code that holds process-specific objects).
    noalias : bool
        Promise that no two arrays passed to the function share memory, and that nothing it
        calls reaches them by another way (so LLVM may keep their values in registers across
        stores to other arrays and compute equal calls once). Only for a function whose
        arrays are all its own, never for one that hands memory to C (MuJoCo).
    inline : bool
        Inline the function into its callers (the default). False compiles it once, as a
        function of its own that its callers call: for a large body called from many places
        of the loop (a serial arm's dynamics), whose copies would multiply the compile time.
    """

    def wrap(f: Callable[..., Any]) -> Any:
        if numba is None:
            return pure if pure is not None else f
        opts = {**JIT_OPTIONS, "cache": cache}
        if not inline:
            opts["inline"] = "never"
        if noalias and NOALIAS:
            opts["noalias"] = True
        d = numba.njit(**opts)(f)
        if pure is not None:
            _PURE_OVERRIDE[id(d)] = pure
        return d

    return wrap if fn is None else wrap(fn)


def is_kernel(obj: Any) -> bool:
    """True for a compiled kernel (a numba dispatcher)."""
    return isinstance(obj, Dispatcher)


def pure(fn: Any) -> Callable[..., Any]:
    """The uncompiled reference of kernel ``fn``: its Python code, calling the uncompiled
    references of the kernels it calls. Anything that is not a compiled kernel is returned
    unchanged."""
    if not isinstance(fn, Dispatcher):
        return fn
    key = id(fn)
    if key in _PURE_OVERRIDE:
        return _PURE_OVERRIDE[key]
    if key in _PURE_MEMO:
        return _PURE_MEMO[key]
    py = fn.py_func
    glb = dict(py.__globals__)
    new = types.FunctionType(py.__code__, glb, py.__name__, py.__defaults__, py.__closure__)
    new.__doc__, new.__qualname__, new.__module__ = py.__doc__, py.__qualname__, py.__module__
    _PURE_MEMO[key] = new  # before the globals: a kernel may call itself
    for name, val in py.__globals__.items():
        if isinstance(val, Dispatcher):
            glb[name] = pure(val)
    return new


class Slot:
    """A name a template calls that each generated loop module fills (:mod:`fadi_mj.kernel`):
    the system's ``sys_f``, the plant's ``plant_step``, the observers' step, ... Declared where
    the templates that call it are written, with what it must be; never called there."""

    def __init__(self, what: str) -> None:
        self.what = what

    def __repr__(self) -> str:
        return f"<slot: {self.what}>"

    def __call__(self, *args: Any) -> Any:
        raise RuntimeError(f"a template's slot ({self.what}) was called outside a generated "
                           "loop module: templates run through fadi_mj.kernel.build")


def template(bound_as: str | None = None) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Mark a function as a *template*: a kernel written once whose free names (its
    :class:`Slot` s: the system's ``sys_f``, the scenario's ``dist``, ...) are resolved in a
    generated module of :mod:`fadi_mj.kernel`, which binds it there (:func:`bind`) as
    ``bound_as`` (default: its own name). A template is not called where it is defined."""

    def mark(fn: Callable[..., Any]) -> Callable[..., Any]:
        fn.__fadi_template__ = bound_as or fn.__name__  # type: ignore[attr-defined]
        return fn

    return mark


def bind(fn: Callable[..., Any], namespace: dict[str, Any], name: str | None = None,
         **names: Any) -> Callable[..., Any]:
    """Template ``fn`` as a function of the generated module whose globals are ``namespace``:
    its own code, its free names (slots, the kernels it calls) looked up there, and with
    ``names`` those names given these values instead (a snapshot: for leaf templates whose
    slots differ per binding, such as a central difference of a given f).

    The function is named ``name`` (default: the template's ``bound_as``); its qualified name
    carries the module's ``TOKEN`` (unique per module source), so that numba's disk cache,
    which files the compiled code by the template's source file and this name, keeps every
    module's code apart. Decorate the result with the module's kernel decorator."""
    name = name or getattr(fn, "__fadi_template__", fn.__name__)
    glb = namespace if not names else {**namespace, **names}
    tag = re.sub(r"\W", "_", str(namespace.get("TOKEN", "")))
    qual = f"{name}__{tag}" if tag else name
    new = types.FunctionType(fn.__code__.replace(co_name=name, co_qualname=qual), glb, name,
                             fn.__defaults__, fn.__closure__)
    new.__qualname__, new.__doc__ = qual, fn.__doc__
    new.__module__ = namespace.get("__name__", fn.__module__)
    new.__fadi_template_of__ = fn  # type: ignore[attr-defined]
    # where numba caches its compiled code: beside the module (_module_cache_locator)
    new.__fadi_module_file__ = namespace.get("__file__")  # type: ignore[attr-defined]
    return new
