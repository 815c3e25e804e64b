"""Builds the closed loop of one system on one plant from the core's kernels, and caches it.

A loop is a generated Python module that holds only imports, constants and bindings:

- the system's kernels, imported by module and name (:class:`fadi_mj.core.system.SystemKernel`;
  a system given by expressions has its own generated module, :func:`source_module`), and
  central differences where it gives no slot derivative;
- the integers that fix the loop's shape (:func:`structure`);
- the scenario's disturbances, reference and noise as generated functions
  (:class:`fadi_mj.expr.CodeGen`: only node kinds, whitelisted names and indices, no user
  text);
- one line per template, ``name = KERNEL(bind(module.template, globals(), "name"))``
  (:func:`fadi_mj.core.jit.bind`): the template's own code (in its own file: tracebacks and
  an IDE lead there) with its slots (:class:`fadi_mj.core.jit.Slot`) looked up in this module.

No source is copied or edited. The module is named by a hash of its text and of the package's
compiled source, written under the cache folder (``FADI_MJ_CACHE_DIR``, or
``~/.cache/fadi-mj``) and imported; numba caches each bound template's compiled code under the
template's file and a name that carries the module's hash, so a second process starts
stepping at once. Numbers (constants of the system, of the expressions) are arguments, not
source: scenarios that differ only in numbers share one module, as long as the same numbers
are equal in both (equal numbers share one constant, so that the expressions' equal subtrees
are computed once; and the plant's first RK4 stage reuses the observers' f only where the
plant's constants equal the controller's). With the shape constant, and the loop compiled
``noalias`` where its plant's arrays are all its own (the analytic plant, not MuJoCo's), LLVM
resolves every slot and every f_i at compile time and computes a call the step makes twice
with equal arguments once (libm's functions are pure). The bits stay the uncompiled path's:
the constants are integers, and no power of a float gets an exponent LLVM could fold (it
would turn ``x ** 0.5`` into ``sqrt``, which glibc's ``pow`` does not always equal; the
explicit observers read their orders from the controller's own arrays,
:func:`fadi_mj.loops.closed_loop`).

The pure-Python reference path runs the same module's functions uncompiled
(:func:`fadi_mj.core.jit.pure`). Python functions given by a user (a system's ``f``, a
disturbance ``d(t, x)``) enter the module by reference (:func:`injected`); numba compiles them
where it can (not cached on disk), and :class:`LoopModule` says why not where it cannot.
"""

from __future__ import annotations

import atexit
import functools
import hashlib
import importlib.util
import inspect
import itertools
import os
import re
import shutil
import sys
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from . import expr
from .core import jit
from .core.system import PureFeedbackSystem
from .loops import Work

_INJECTED: dict[str, dict[str, Any]] = {}
#: The scenario's functions of a loop, in :func:`fadi_mj.loops.closed_loop`'s order.
EXPRESSION_FUNCTIONS = ("dist", "reference", "noise")
_MODULES: dict[str, ModuleType] = {}
_TOKENS = itertools.count()


def injected(token: str, name: str) -> Any:
    """A Python function handed to a generated module (called from its source)."""
    fn = _INJECTED[token][name]
    return jit.kernel(fn, cache=False) if jit.available() else fn


@dataclass(frozen=True)
class Functions:
    """The functions of t and x a loop evaluates: expressions (compiled from their trees) or
    Python callables (compiled where numba can).

    ``disturbances`` and ``noise`` (or None) hold one ``d(t, x)`` per channel, ``reference``
    two per chain, ``(y_r(t), dy_r/dt(t))``.
    """

    disturbances: tuple[Any, ...]
    reference: tuple[Any, ...]
    noise: tuple[Any, ...] | None = None


@dataclass(frozen=True)
class PlantCode:
    """What a plant adds to the loop: its templates (bound as ``plant_read``, ``plant_step``,
    ``plant_extras`` and helpers) and the true system whose f its step integrates
    (``plant_f``; None for a plant that is its own physics, such as MuJoCo)."""

    templates: tuple[Callable[..., Any], ...]
    system: PureFeedbackSystem | None = None
    #: A ``plant_step`` that takes f at the step's start from the loop's observers (``W.f_obs``),
    #: bound instead of the templates' own where that is the plant's f (:func:`build`).
    observed_step: Callable[..., Any] | None = None
    #: True where the plant's data are numpy arrays reached only through the loop's arguments
    #: (not memory handed to C, as MuJoCo's): its loops are compiled ``noalias``
    #: (:func:`fadi_mj.core.jit.kernel`).
    own_memory: bool = False


def _importable(fn: Any) -> tuple[str, str] | None:
    """(module, name) by which ``fn`` (a kernel or a Python function) is imported, or None
    where its module does not hold it under its name."""
    py = getattr(fn, "py_func", fn)
    mod, name = getattr(py, "__module__", None), getattr(py, "__name__", None)
    if mod and name and getattr(sys.modules.get(mod), name, None) is fn:
        return mod, name
    return None


def _system_lines(system: PureFeedbackSystem, prefix: str, inject: dict[str, Any],
                  used: list[Callable[..., Any]], jacobian: bool = False
                  ) -> tuple[list[str], list[str]]:
    """(imports, assignments) binding ``{prefix}_f(k, x, s, p)`` to the system's f and, for
    the controller's model (``sys``), ``sys_dfds`` to its slot derivative and, with
    ``jacobian``, ``sys_dfdsj(k, j, x, s, p)``: the system's own kernels by import, or central
    differences of its f (:func:`fadi_mj.loops.difference_dfds`) where it has none. A Python
    ``f`` (the ``python`` system kind) enters by reference (:func:`injected`). The templates
    the assignments bind are appended to ``used``."""
    from . import loops

    imports, assigns = [], []
    kern = system.kernel
    if kern is None:
        if jacobian:
            raise ValueError("controller.coupling: 'jacobian' needs a system given as a kernel "
                             "(a built-in domain or expressions), not a Python function")
        key = f"user_{prefix}"
        inject[key] = system.f
        assigns += [f"{key} = injected(TOKEN, {key!r})",
                    f"{prefix}_f = KERNEL(bind(fadi_mj.loops.user_channel, globals(), "
                    f"{prefix + '_f'!r}, user_f={key}))"]
        used.append(loops.user_channel)
        given = {"f": system.f}
    else:
        given = {"f": kern.f, "dfds": kern.dfds, "dfdsj": kern.dfdsj}
        for role, fn in given.items():
            if fn is None or (role != "f" and prefix != "sys") or (role == "dfdsj"
                                                                    and not jacobian):
                continue
            where = _importable(fn)
            if where is None:  # not importable by name: by reference, not cached
                key = f"user_{prefix}_{role}"
                inject[key] = fn
                assigns.append(f"{prefix}_{role} = injected(TOKEN, {key!r})")
            else:
                imports.append(f"from {where[0]} import {where[1]} as {prefix}_{role}")
    if prefix == "sys" and (given.get("dfds") is None or (jacobian and given.get("dfdsj")
                                                          is None)):
        name = "sys_dfdsj" if jacobian and given.get("dfdsj") is None else "sys_difference"
        assigns.append(f"{name} = KERNEL(bind(fadi_mj.loops.difference_dfdsj, globals(), "
                       f"{name!r}, f_of=sys_f))")
        used.append(loops.difference_dfdsj)
        if given.get("dfds") is None:
            assigns.append(f"sys_dfds = KERNEL(bind(fadi_mj.loops.difference_dfds, globals(), "
                           f"'sys_dfds', difference_of={name}))")
            used.append(loops.difference_dfds)
    return imports, assigns


def structure(code: Any, plant: PlantCode, n: int | None, m: int | None) -> dict[str, Any]:
    """What fixes a loop's shape, as constants of its module: its states and inputs (``NX``,
    ``NU``), the controller part's own constants (:attr:`fadi_mj.parts.ControllerCode.\
constants`: for ADI the chains, observer offsets and whether it has observers), and the
    plant's chains (``plant_cstart``, ``plant_clen``). With them constant, numba's LLVM
    unrolls the loops over channels and chains and resolves every slot and every f_i at
    compile time (the same numbers: integer arithmetic and branches are folded; see the
    module's docstring on powers).

    Options that would add modules stay run-time values: ``controller.applied`` as a
    constant spared one ``tanh`` a step in example 1, but gave the test suite 17 more loops
    to compile (about 5 minutes of compiling on 2 cores)."""
    out: dict[str, Any] = {} if n is None else {"NX": int(n), "NU": int(m)}
    if code is not None:
        out.update(code.constants)
    if plant.system is not None:
        out["plant_cstart"] = tuple(int(c) for c in plant.system.cstart)
        out["plant_clen"] = tuple(int(c) for c in plant.system.chain_lengths)
    return out


def _functions_source(name: str, args: str, items: Sequence[Any], call: str,
                      inject: dict[str, Any], gen: expr.CodeGen) -> str:
    """``def name(args)`` writing ``out[i]``: generated code for expressions, calls for
    Python callables (``call`` formats the call with the injected name)."""
    trees, lines = [], []
    for i, item in enumerate(items):
        if isinstance(item, expr.Expression):
            trees.append((i, item.tree))
        else:
            key = f"user_{name}_{i}"
            inject[key] = item
            lines.append((i, call.format(key)))
    body = [f"    {ln}" for ln in gen.assignments(trees)] + [f"    out[{i}] = {c}"
                                                             for i, c in lines]
    head = "".join(f"{k} = injected(TOKEN, {k!r})\n" for k in inject if k.startswith(
        f"user_{name}_"))
    return (f"{head}\n\n@KERNEL\ndef {name}({args}):\n" + "\n".join(body or ["    pass"])
            + "\n    return 0\n")


def _binding(fn: Callable[..., Any]) -> str:
    """The line binding template ``fn`` in a generated module, under its ``bound_as``."""
    return (f"{fn.__fadi_template__} = KERNEL(bind({fn.__module__}.{fn.__name__}, "
            f"globals(), {fn.__fadi_template__!r}))")


def _global_names(code: Any) -> set[str]:
    names = set(code.co_names)
    for const in code.co_consts:
        if inspect.iscode(const):
            names |= _global_names(const)
    return names


def _template_imports(templates: Sequence[Callable[..., Any]], defined: set[str]
                      ) -> list[str]:
    """Imports of what the templates call from their own modules (kernels, constants), but
    not their slots nor what the generated module defines itself (``defined``), and of the
    templates' modules."""
    lines = set()
    for t in templates:
        mod, glb = t.__module__, t.__globals__
        lines.add(f"import {mod}")
        for n in sorted(_global_names(t.__code__)):
            val = glb.get(n)
            if n in defined or val is None or isinstance(val, jit.Slot):
                continue
            if inspect.ismodule(val):
                lines.add(f"import {val.__name__}" + (f" as {n}" if n != val.__name__ else ""))
                continue
            where = _importable(val) if callable(val) else None
            if where is not None and where[1] == n:  # from where it is defined
                lines.add(f"from {where[0]} import {n}")
            else:
                lines.add(f"from {mod} import {n}")
    return sorted(lines)


#: What marks a source file as compiled into loops: its kernels and templates.
_COMPILED_MARKS = (b"@kernel", b"@template", b"kernel(")


@functools.lru_cache(maxsize=1)
def package_digest() -> str:
    """SHA-256 of the package's compiled source: every file of fadi_mj that defines kernels or
    templates (their code is inlined into the loops, so numba's own per-file cache check does
    not see it change), and numba's version. Editing the rest (the CLI, the report, the
    scenario reader) leaves the cached loops valid."""
    h = hashlib.sha256()
    root = Path(__file__).resolve().parent
    for p in sorted(root.rglob("*.py")):
        text = p.read_bytes()
        if any(mark in text for mark in _COMPILED_MARKS):
            h.update(str(p.relative_to(root)).encode())
            h.update(text)
    if jit.numba is not None:
        h.update(jit.numba.__version__.encode())
    return h.hexdigest()


@functools.lru_cache(maxsize=64)
def _module_digest(module: str) -> str:
    """SHA-256 of a module's source file ('' where it has none), for modules outside fadi_mj
    whose functions a loop compiles (a third-party domain's f_i)."""
    mod = sys.modules.get(module)
    path = getattr(mod, "__file__", None)
    if not path or not os.path.isfile(path):
        return ""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _source_digest(source: str) -> str:
    """The cache key's dependency part for a generated ``source``: the package's compiled
    source and that of every other module the source imports from."""
    outside = sorted({ln.split()[1] for ln in source.splitlines()
                      if ln.startswith(("from ", "import "))
                      and not ln.split()[1].startswith(("fadi_mj", "math", "numpy"))})
    return package_digest() + "".join(_module_digest(m) for m in outside)


def cache_dir() -> Path:
    """Folder of the generated loop modules: ``FADI_MJ_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/fadi-mj`` or ``~/.cache/fadi-mj``; a temporary folder where none of
    them can be written (then nothing is cached across processes)."""
    global _CACHE_DIR
    if _CACHE_DIR is not None:
        return _CACHE_DIR
    env = os.environ.get("FADI_MJ_CACHE_DIR")
    base = Path(env) if env else Path(os.environ.get("XDG_CACHE_HOME") or
                                      Path.home() / ".cache") / "fadi-mj"
    try:
        (base / "kernels").mkdir(parents=True, exist_ok=True)
        probe = base / "kernels" / f".probe-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
        _CACHE_DIR = base / "kernels"
    except OSError:
        _CACHE_DIR = Path(tempfile.mkdtemp(prefix="fadi-mj-kernels-"))
    return _CACHE_DIR


_CACHE_DIR: Path | None = None
_USER_DIR: Path | None = None


def _user_dir() -> Path:
    """This process's folder for the modules that hold a user's Python functions (not
    cacheable across processes): one temporary folder, removed when the process exits."""
    global _USER_DIR
    if _USER_DIR is None:
        _USER_DIR = Path(tempfile.mkdtemp(prefix="fadi-mj-user-"))
        atexit.register(shutil.rmtree, _USER_DIR, ignore_errors=True)
    return _USER_DIR


class LoopModule:
    """A generated module: its functions compiled (:meth:`get`) or not (``pure=True``).

    Attributes
    ----------
    module : module
        The imported module (``closed_loop``, ``plant_step``, ``dist``, ...).
    constants : dict
        The constants arrays of the scenario's functions (``cd``, ``cr``, ``cn``).
    expressions : module or None
        The module of the scenario's functions (``dist``, ``reference``, ``noise``:
        :func:`expression_module`).
    cacheable : bool
        False where the module or its expressions hold a user's Python functions.
    path : Path
        The generated file.
    structure : dict
        The integers the module holds as constants (:func:`structure`).
    noalias : bool
        True where its functions are compiled ``noalias``.
    """

    def __init__(self, module: ModuleType, constants: dict[str, np.ndarray],
                 cacheable: bool) -> None:
        self.module, self.constants, self.cacheable = module, constants, cacheable
        self.path = Path(module.__file__)
        self.structure: dict[str, Any] = {}
        self.noalias = False
        self.expressions: ModuleType | None = None
        #: The scenario's functions are compiled apart and called through their address.
        self.apart = False

    def get(self, name: str, pure: bool = False) -> Callable[..., Any]:
        """Function ``name`` of the module (``dist``, ``reference``, ``noise``: of its
        expressions' module), compiled (where numba is) or its pure reference."""
        where = (self.expressions if name in EXPRESSION_FUNCTIONS and self.expressions
                 is not None else self.module)
        fn = getattr(where, name)
        return jit.pure(fn) if pure else fn

    def expression_functions(self, pure: bool = False) -> tuple[Any, Any, Any]:
        """(``dist``, ``reference``, ``noise``): the scenario's functions, as the loop takes
        them (:func:`fadi_mj.loops.closed_loop`); placeholders where they are compiled into
        the loop."""
        if not self.apart:
            return tuple(np.zeros(0) for _ in EXPRESSION_FUNCTIONS)
        return tuple(self.get(name, pure) for name in EXPRESSION_FUNCTIONS)

    def compile_expressions(self, W: Any, EX: Any, RS: Any) -> None:
        """Compile the scenario's functions for the loop's argument types (each one
        signature, which the loop is compiled for: :func:`function_type`)."""
        nb, f64 = jit.numba, jit.numba.float64
        t = nb.typeof
        sigs = {"dist": (f64, t(W.x), t(W.d), t(EX.cd), t(RS)),
                "reference": (f64, t(W.ref), t(EX.cr)),
                "noise": (f64, t(W.x), t(W.meas_noise), t(EX.cn), t(RS))}
        for name, sig in sigs.items():
            fn = getattr(self.expressions, name)
            if not fn.signatures:
                fn.compile(sig)

    def function(self, name: str, pure: bool = False, strict: bool = False) -> Fallback:
        """Function ``name``, compiled where it can be: a :class:`Fallback` that runs the
        pure reference once numba fails to compile a user's Python function in it
        (``strict``: raise instead)."""
        return Fallback(self, name, pure or not jit.available(), strict)


class Fallback:
    """Calls a function of a loop module compiled, or uncompiled where numba cannot compile a
    user's Python function (then :attr:`note` says why). Errors of the package's own code are
    never hidden: only modules that hold user functions fall back."""

    def __init__(self, lm: LoopModule, name: str, pure: bool, strict: bool = False) -> None:
        self.lm, self.name, self.strict = lm, name, strict
        #: Run first inside the compile's guard (the scenario's functions, compiled for the
        #: loop's types: a user's function numba cannot compile falls back there too).
        self.before: Callable[[], None] | None = None
        #: One line for the user where the disk cache had to be rebuilt (set by the loop).
        self.notify: Callable[[str], None] | None = None
        self.compiled = not pure
        self.note = ""
        self._ready = False
        self.fn = lm.get(name, pure=pure)

    def will_compile(self) -> bool:
        """Whether :meth:`prepare` will compile (not load from numba's disk cache): no cached
        code of this function is on disk (always for a module holding a user's functions,
        which is not cached). A guess where the cache holds other argument types only."""
        if not self.compiled or self._ready:
            return False
        try:
            return not os.path.exists(self.fn._cache._cache_file._index_path)
        except AttributeError:  # no disk cache for it (numba's NullCache)
            return True

    def prepare(self, *args: Any) -> None:
        """Compile (or load from the disk cache) for the types of ``args``, now: setup work
        that the first call would otherwise do (typing the arguments alone takes about a
        millisecond for a loop's), and after which :attr:`compiled` and :attr:`note` are
        final."""
        if self.compiled and not self._ready:
            self._compile(args)

    def __call__(self, *args: Any) -> Any:
        if self.compiled and not self._ready:
            self._compile(args)
        if self.compiled:
            return self.fn(*args)
        with np.errstate(all="ignore"):  # IEEE results, as compiled; no warnings
            return self.fn(*args)

    def _compile_again(self, args: tuple[Any, ...], exc: Exception) -> None:
        """The package's own loop failed to compile or load: where numba's disk cache holds
        an entry for it (a cache file truncated by a full disk or a killed process fails
        every later load), drop the entry, say so (:attr:`notify`) and compile once more;
        a failure then is the package's own, raised."""
        cache = getattr(self.fn, "_cache", None)
        index = getattr(getattr(cache, "_cache_file", None), "_index_path", "")
        if not index or not os.path.exists(index):
            raise exc
        try:
            cache.flush()  # an empty index: numba compiles and writes a fresh entry
        except OSError:
            raise exc from None
        if self.notify is not None:
            self.notify(f"the cached compiled loop could not be loaded ({_first_line(exc)}); "
                        f"compiling it again")
        self._compile_for(args)

    def _user_functions_first(self) -> None:
        """Compile a user's Python functions of the module alone, with the types the loop
        calls them with, before the loop: one that numba cannot compile is known in
        milliseconds, not after typing most of the loop (20 s)."""
        nb = jit.numba
        x = nb.typeof(np.zeros(1))
        sigs = {"user_sys": (nb.int64, x, nb.float64), "user_plant": (nb.int64, x, nb.float64),
                "user_dist": (nb.float64, x), "user_noise": (nb.float64, x),
                "user_reference": (nb.float64,)}
        for mod in (self.lm.module, self.lm.expressions):
            for key in _INJECTED.get(getattr(mod, "TOKEN", ""), {}):
                sig = next((v for k, v in sigs.items() if key == k or key.startswith(k + "_")),
                           None)
                fn = getattr(mod, key, None)
                if sig is not None and jit.is_kernel(fn):
                    fn.compile(sig)

    def _types(self, args: tuple[Any, ...]) -> tuple[Any, ...]:
        """The numba types of ``args``, a compiled function (the scenario's) typed as a
        first-class function of its signature (:func:`function_type`)."""
        return tuple(function_type(a) if jit.is_kernel(a) else jit.numba.typeof(a)
                     for a in args)

    def _compile_for(self, args: tuple[Any, ...]) -> None:
        """Compile for ``args`` and accept no other types after: a call converts the
        scenario's functions to their first-class type (numba does so only for a dispatcher
        that compiles nothing new), instead of compiling the loop again for them."""
        if not any(jit.is_kernel(a) for a in args):
            self.fn.compile(self._types(args))
            return
        self.fn.disable_compile(False)
        try:
            self.fn.compile(self._types(args))
        finally:
            self.fn.disable_compile(True)

    def _compile(self, args: tuple[Any, ...]) -> None:
        """Compile for the types of ``args`` now, before anything runs: a failure here is
        numba's (typing a user's function), never a failure of the run itself."""
        try:
            if not self.lm.cacheable:
                self._user_functions_first()
            if self.before is not None:
                self.before()
            self._compile_for(args)
        except Exception as exc:
            if self.lm.cacheable:
                self._compile_again(args, exc)
                self._ready = True
                return
            why = f"a Python-defined function is not compilable by numba ({_first_line(exc)})"
            if self.strict:
                raise ValueError(f"output.kernel = \"compiled\": the compiled kernel cannot "
                                 f"run this loop: {why}") from None
            self.note = f"{why}; ran uncompiled"
            self.compiled = False
            self.fn = self.lm.get(self.name, pure=True)
        self._ready = True


def _first_line(exc: BaseException) -> str:
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    detail = next((ln for ln in lines if not ln.startswith("Failed in")), lines[0] if lines
                  else type(exc).__name__)
    return detail[:160]


def _observed_is_plant_f(code: Any, plant: PlantCode, functions: Functions) -> bool:
    """True where the controller part's f at the sample (``W.f_obs``: its model's f at the
    measured state, the applied input in the top slots) is, bit for bit, the plant's f at its
    state with the input it holds: the part fills ``W.f_obs``, the measurement is noise-free,
    and the plant integrates the controller's own system kernel, with the same chains (so the
    same slots) and constants of equal bits."""
    system = code.model if code is not None else None
    if system is None or plant.system is None or not code.fills_f_obs or functions.noise:
        return False
    a, b = system.kernel, plant.system.kernel
    return (a is not None and b is not None and a.functions() == b.functions()
            and system.chain_lengths == plant.system.chain_lengths  # the same slots
            and [float(v).hex() for v in a.params] == [float(v).hex() for v in b.params])


def _shape_lines(shape: dict[str, Any]) -> list[str]:
    return [f"{k} = {v!r}" for k, v in shape.items()]


def build(code: Any, plant: PlantCode, functions: Functions, n: int | None = None,
          m: int | None = None, with_loop: bool = True, expressions: str = "inlined",
          sampled: bool = False) -> LoopModule:
    """Generate (or find) the loop module of the controller part's ``code``
    (:class:`fadi_mj.parts.ControllerCode`; None for a plant-only module) on ``plant`` with
    ``functions``, for n states and m inputs (None for a plant-only module); ``sampled``: the
    sampled-data loop (:mod:`fadi_mj.sampled`; the constant ``SAMPLED`` of its module).

    The module holds imports (the controller's model's kernels, what the templates call), the
    shape constants (:func:`structure`), the scenario's expressions as generated functions,
    and one binding per template (:func:`fadi_mj.core.jit.bind`): the templates' own code,
    their slots resolved in the module.

    Returns
    -------
    LoopModule
    """
    from .loops import (
        call_dist,
        call_noise,
        call_reference,
        closed_loop,
        diverged,
        functions_apart,
        functions_inlined,
        sampled_loop,
    )

    inject: dict[str, Any] = {}
    used: list[Callable[..., Any]] = []  # templates bound by assignments
    shape = structure(code if with_loop else None, plant, n if with_loop else None, m)
    if with_loop:
        shape["SAMPLED"] = bool(sampled)
    binds = list(code.bindings) if code is not None and with_loop else []
    if binds:
        used += list(code.bound)
    system = code.model if code is not None and with_loop else None
    imports: list[str] = []
    assigns: list[str] = []
    if system is not None:
        i, a = _system_lines(system, "sys", inject, used, jacobian=code.jacobian)
        imports, assigns = imports + i, assigns + a
    if plant.system is not None:
        same = (system is not None and system.kernel is not None and plant.system.kernel
                is not None and plant.system.kernel.f is system.kernel.f)
        if same:
            assigns.append("plant_f = sys_f")
        else:
            i, a = _system_lines(plant.system, "plant", inject, used)
            imports, assigns = imports + i, assigns + a
    apart = expressions == "apart" or not with_loop  # a plant alone: always apart
    if apart:
        exprs, constants = expression_module(functions)
        generated: list[str] = []
        calls = [call_dist, call_noise, call_reference, functions_apart]
    else:  # the functions written into the loop's module, compiled into its code
        generated, constants = _expression_sources(functions, inject)
        calls = [functions_inlined]
    templates = [*plant.templates, *(calls if with_loop else calls[:3]),
                 *([*code.templates, diverged, sampled_loop, closed_loop] if with_loop
                   else [])]
    # a sampled loop's plant holds another input than the one the controller's f_obs had
    if (with_loop and not sampled and plant.observed_step is not None and _observed_is_plant_f(
            code, plant, functions)):
        templates = [plant.observed_step if getattr(t, "__fadi_template__", "") == "plant_step"
                     else t for t in templates]
    cacheable = not inject and (system is None or system.kernel is None or
                                system.kernel.cacheable)
    user_exprs = apart and bool(_INJECTED.get(exprs.TOKEN))
    noalias = plant.own_memory and with_loop and not inject and not user_exprs
    module = _load(_Source(imports, _shape_lines(shape), assigns, generated,
                           binds + [_binding(t) for t in templates], [*used, *templates]),
                   inject, cacheable, noalias)
    lm = LoopModule(module, constants, cacheable and not user_exprs)
    lm.structure, lm.noalias = shape, noalias and jit.NOALIAS
    lm.expressions = exprs if apart else module
    lm.apart = apart
    return lm


def expression_module(functions: Functions) -> tuple[ModuleType, dict[str, np.ndarray]]:
    """The module of the scenario's disturbances, reference and noise (``dist``,
    ``reference``, ``noise``: :class:`fadi_mj.expr.CodeGen`'s code, each expression under its
    text), and their constants arrays (``cd``, ``cr``, ``cn``). Compiled apart from the loop,
    which calls them through their address (:func:`fadi_mj.loops.closed_loop`): a scenario
    that differs from another only in its expressions compiles these alone (a fraction of a
    second), and scenarios that differ only in numbers share this module too."""
    inject: dict[str, Any] = {}
    generated, constants = _expression_sources(functions, inject)
    module = _load(_Source([], [], [], generated, [], ()), inject, not inject)
    return module, constants


def _expression_sources(functions: Functions, inject: dict[str, Any]
                        ) -> tuple[list[str], dict[str, np.ndarray]]:
    """The sources of ``dist``, ``reference`` and ``noise`` and their constants arrays."""
    gens = {"cd": expr.CodeGen("c"), "cr": expr.CodeGen("c"), "cn": expr.CodeGen("c")}
    generated = [
        _functions_source("dist", "t, x, out, c, rs", functions.disturbances, "{}(t, x)",
                          inject, gens["cd"]),
        _functions_source("reference", "t, out, c", functions.reference, "{}(t)", inject,
                          gens["cr"]),
        _functions_source("noise", "t, x, out, c, rs", functions.noise or (), "{}(t, x)",
                          inject, gens["cn"])]
    return generated, {k: np.array(g.constants or [0.0]) for k, g in gens.items()}


def function_type(fn: Any) -> Any:
    """The numba type of a compiled function of one signature as a value (a first-class
    function: its address and signature), by which a loop compiled for the signature calls
    any function of it (the scenario's expressions, :func:`expression_module`)."""
    return jit.numba.types.FunctionType(fn.nopython_signatures[0])


def controller_module(code: Any, n: int, m: int) -> LoopModule:
    """The controller part's templates without a plant or a loop: ``ctrl_sample`` and
    ``ctrl_advance``, exactly the functions the closed loop runs, for a controller stepped
    from Python (:mod:`fadi_mj.stepper`)."""
    inject: dict[str, Any] = {}
    used: list[Callable[..., Any]] = list(code.bound)
    shape = structure(code, PlantCode(()), n, m)
    imports, assigns = ([], []) if code.model is None else _system_lines(
        code.model, "sys", inject, used, jacobian=code.jacobian)
    templates = tuple(code.templates)
    cacheable = not inject and (code.model is None or code.model.kernel is None or
                                code.model.kernel.cacheable)
    module = _load(_Source(imports, _shape_lines(shape), assigns, [],
                           list(code.bindings) + [_binding(t) for t in templates],
                           [*used, *templates]),
                   inject, cacheable)
    lm = LoopModule(module, {}, cacheable)
    lm.structure = shape
    return lm


def source_module(source: str) -> ModuleType:
    """The module of generated kernel ``source`` (functions decorated ``@KERNEL``; a system
    given by expressions), written to the cache folder and imported once per process: its
    functions are imported by name into the loop modules that use them."""
    return _load(_Source([], [], [], [source], [], ()), {}, True)


@dataclass(frozen=True)
class _Source:
    """The parts of a generated module, in the order it holds them: imports, shape constants,
    assignments (the system's f), generated functions (expressions), template bindings (and
    the templates, for the imports of what they call)."""

    imports: list[str]
    constants: list[str]
    assigns: list[str]
    generated: list[str]
    bindings: list[str]
    templates: Sequence[Callable[..., Any]]

    def body(self) -> str:
        parts = ["\n".join(self.constants), "\n".join(self.assigns),
                 *(g.strip() for g in self.generated),
                 "\n".join(["# the templates, bound in this module (fadi_mj.core.jit.bind)",
                            *self.bindings]) if self.bindings else ""]
        return "\n\n\n".join(p for p in parts if p) + "\n"

    def defined(self) -> set[str]:
        """The names the module defines itself (never imported from a template's module)."""
        out: set[str] = set()
        for line in (*self.constants, *self.assigns, *self.bindings):
            out.add(line.split("=", 1)[0].strip())
        for line in self.imports:
            out.add(line.rsplit(" ", 1)[-1])
        for src in self.generated:
            out |= set(re.findall(r"^def (\w+)", src, re.M))
            out |= set(re.findall(r"^(\w+) = ", src, re.M))
        return out


def _load(src: _Source, inject: dict[str, Any], cacheable: bool, noalias: bool = False
          ) -> ModuleType:
    """Write (where new) and import the module of ``src`` (its functions compiled ``noalias``
    with ``noalias``)."""
    body = src.body()
    runtime = expr.runtime_calls(body)
    head = [
        '"""Generated by fadi_mj.kernel: a closed loop of fadi-mj. Do not edit."""',
        "import math",
        "",
        "import numpy as np",
        "",
        "import fadi_mj.loops",
        "from fadi_mj.core.jit import bind, kernel",
        "from fadi_mj.kernel import injected",
    ]
    if runtime:
        head.append(f"from fadi_mj.expr_runtime import {', '.join(runtime)}")
    for line in (*_template_imports(src.templates, src.defined()), *src.imports):
        if line not in head:
            head.append(line)
    opts = ([] if cacheable else ["cache=False"]) + (["noalias=True"] if noalias else [])
    decorator = f"kernel({', '.join(opts)})" if opts else "kernel"
    text = "\n".join(head) + f"\n\nKERNEL = {decorator}\n\n" + body
    key = hashlib.sha256((text + _source_digest(text)).encode()).hexdigest()[:20]
    if cacheable and key in _MODULES:
        return _MODULES[key]
    token = key if cacheable else f"{key}-{next(_TOKENS)}"
    source = ("\n".join(head) + f"\n\nTOKEN = {token!r}  # names this module's compiled code"
              f"\nKERNEL = {decorator}\n\n" + body)
    _INJECTED[token] = inject
    name = f"fadi_mj_loop_{key}" + ("" if cacheable else f"_{token.rsplit('-', 1)[1]}")
    path = (cache_dir() if cacheable else _user_dir()) / f"{name[len('fadi_mj_'):]}.py"
    if not (path.exists() and path.read_text() == source):
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text(source)
        os.replace(tmp, path)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    if cacheable:
        _MODULES[key] = module
    return module


def work_arrays(n: int, m: int) -> Work:
    """Scratch of :func:`fadi_mj.loops.closed_loop` for n channels and m inputs."""
    z = np.zeros
    return Work(x=z(n), x_meas=z(n), meas_noise=z(n), d=z(n), ref=z(2 * m), y_ref=z(m),
                dy_ref=z(m), u_applied=z(m), f_obs=z(n))
