"""Domain ``expressions``: a system given entirely in the scenario file by its f_i.

``system.f`` holds f_1..f_n as expressions (the scenario's safe language) of the states
``x1..xn``, the input ``u`` and the names in ``system.constants``; f_i may read x_1..x_{i+1}
and f_n x_1..x_n and u (eq. 1). The control directions sigma_i = sign(df_i/dx_{i+1}) and
sign(df_n/du) (Assumption 2) are taken from the symbolic derivatives at x(0), u(0) unless
``system.sigma`` gives them. The f_i are compiled into the loop like a built-in's
(:func:`system_kernel`), their constants passed as numbers, so ``plant.constants`` makes
the true plant differ from the model without a second compilation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ... import expr
from ...core.system import PureFeedbackSystem, SystemKernel, kernel_channel_function
from ...keys import key
from .. import register
from ..base import Domain, Model


@dataclass(frozen=True)
class ExpressionSystemKeys:
    """The keys a system given by expressions adds to ``[system]``."""

    f: tuple[str, ...] = key("list[expr]", [], "unit of dx_i/dt",
                             "f_1..f_n of x1..xn, u and the names in system.constants "
                             "(f_i may read x1..x_{i+1}, f_n also u).", applies="expressions")
    sigma: tuple[int, ...] = key("list[int]", [], "-",
                                 "Control directions sign(df_i/dx_{i+1}), sign(df_n/du), each "
                                 "+1 or -1; empty: the signs of the symbolic derivatives at "
                                 "x(0), u(0).", applies="expressions")
    state_labels: tuple[str, ...] = key("list[str]", [], "-",
                                        "Names of x1..xn; empty: x1..xn.",
                                        applies="expressions")
    state_units: tuple[str, ...] = key("list[str]", [], "-",
                                       "SI units of x1..xn; empty: 1 (a pure number) each.",
                                       applies="expressions")
    input_label: str = key("str", "u", "-", "Name of the input.", applies="expressions")
    input_unit: str = key("str", "1", "-", "SI unit of the input (1: a pure number).",
                          applies="expressions")


def _names(consts: dict[str, Any]) -> list[str]:
    return sorted(k for k in consts if k.isidentifier())


def _trees(spec: Any) -> tuple[list[expr.Node], list[str]]:
    fs = spec.system.f
    n = len(fs)
    if n == 0:
        raise ValueError("system.f: a system given by expressions needs f_1..f_n (one "
                         "expression per state)")
    if len(spec.initial.x) != n:
        raise ValueError(f"initial.x: expected {n} entries (x_1..x_n, one per f_i), got "
                         f"{len(spec.initial.x)}")
    consts = dict(spec.system.constants)
    if "M" not in consts:
        raise ValueError("system.constants.M: missing: the saturation level M of the input "
                         "(eq. 2)")
    names = _names(consts)
    bad = [k for k in consts if not k.isidentifier()]
    if bad:
        raise ValueError(f"system.constants.{bad[0]}: not a name an expression can read")
    for k in names:
        if k in ("t", "u", "pi", "e") or (k.startswith("x") and k[1:].isdigit()):
            raise ValueError(f"system.constants.{k}: {k!r} is taken by the language")
    trees = []
    for i, text in enumerate(fs):
        allowed = (*names, "u") if i == n - 1 else tuple(names)
        try:
            e = expr.parse(text, n, f"system.f[{i}]", names=allowed, allow_time=False)
        except expr.ExpressionError as exc:
            raise ValueError(str(exc)) from None
        reads = {v for v in expr.variables(e.tree) if v.startswith("x") and v[1:].isdigit()}
        late = sorted(v for v in reads if int(v[1:]) > i + 2)
        if late:
            raise ValueError(f"system.f[{i}]: reads {late[0]}, but f_{i + 1} of a "
                             f"pure-feedback system may read x1..x{min(i + 2, n)} only "
                             f"(eq. 1)")
        trees.append(e.tree)
    used = set().union(*(expr.variables(t) for t in trees))
    unused = [k for k in names if k not in used and k != "M"]
    if unused:
        raise ValueError(f"system.constants.{unused[0]}: no f_i reads it")
    return trees, [k for k in names if k in used]


def _slot(i: int, n: int) -> str:
    return "u" if i == n - 1 else f"x{i + 2}"


def system_kernel(trees: list[expr.Node], names: list[str], values: dict[str, float]
                  ) -> SystemKernel:
    """``sys_f(k, x, s, p)`` and ``sys_dfds(k, x, s, p)`` (df_k/d slot, the symbolic
    derivative) of the f_i as generated source: constants first in ``p`` (``names`` order),
    then the trees' numbers; channel k's slot variable is ``s[k]``."""
    n = len(trees)
    consts: list[float] = [float(values[k]) for k in names]
    lines: list[str] = []
    for fname, pick in (("sys_f", lambda i, t: t),
                        ("sys_dfds", lambda i, t: expr.partial(t, _slot(i, n)))):
        lines += ["@KERNEL", f"def {fname}(k, x, s, p):"]
        for i, tree in enumerate(trees):
            gen = expr.CodeGen("p", {**{k: f"p[{j}]" for j, k in enumerate(names)},
                                     _slot(i, n): f"s[{i}]"})
            gen.constants = list(consts)
            gen.lines = []
            out = gen.emit(pick(i, tree))
            consts = gen.constants
            body = [*gen.lines, f"return {out}"]
            if i < n - 1:
                lines.append(f"    if k == {i}:")
                lines += [f"        {ln}" for ln in body]
            else:
                lines += [f"    {ln}" for ln in body]
        lines += ["", ""]
    from ...kernel import source_module

    module = source_module("\n".join(lines).rstrip() + "\n")
    return SystemKernel(module.sys_f, tuple(consts), dfds=module.sys_dfds)


def _sigma(spec: Any, trees: list[expr.Node], names: list[str], values: dict[str, float]
           ) -> tuple[int, ...]:
    n = len(trees)
    if spec.system.sigma:
        if len(spec.system.sigma) != n or any(s not in (1, -1) for s in spec.system.sigma):
            raise ValueError(f"system.sigma: expected {n} entries of +1 or -1, got "
                             f"{list(spec.system.sigma)!r}")
        return tuple(int(s) for s in spec.system.sigma)
    point = {f"x{j + 1}": float(v) for j, v in enumerate(spec.initial.x)}
    point.update(u=float(spec.initial.u), **{k: float(values[k]) for k in names})
    out = []
    for i, tree in enumerate(trees):
        slot = _slot(i, n)
        try:
            d = expr.partial(tree, slot)
            val = expr.evaluate_at(d, point)
        except expr.ExpressionError as exc:
            raise ValueError(f"system.sigma: cannot take df_{i + 1}/d{slot} ({exc}); give "
                             f"system.sigma") from None
        if not (math.isfinite(val) and val != 0.0):
            raise ValueError(f"system.sigma: df_{i + 1}/d{slot} is {val:g} at x(0), u(0), so "
                             f"its sign is not known (Assumption 2); give system.sigma")
        out.append(1 if val > 0 else -1)
    return tuple(out)


class ExpressionDomain(Domain):
    """A pure-feedback system written in the scenario file."""

    name = "expressions"
    description = "a system given by its f_i as expressions in the scenario file"
    system_keys = ExpressionSystemKeys

    def models(self, spec: Any, source: str) -> tuple[Model, Model]:
        trees, names = _trees(spec)
        n = len(trees)
        out = []
        for prefix, consts in (("system.constants", dict(spec.system.constants)),
                               ("plant.constants", {**spec.system.constants,
                                                    **spec.plant.constants})):
            for k, v in consts.items():
                if isinstance(v, bool) or not isinstance(v, (int, float)) or \
                        not math.isfinite(v):
                    raise ValueError(f"{prefix}.{k}: expected a finite number, got {v!r}")
            extra = sorted(set(consts) - set(names) - {"M"})
            if extra:
                raise ValueError(f"{prefix}.{extra[0]}: no f_i reads it")
            if "M" not in consts:
                raise ValueError(f"{prefix}.M: missing: the saturation level M of the input")
            values = {k: float(v) for k, v in consts.items()}
            kern = system_kernel(trees, names, values)
            sigma = _sigma(spec, trees, names, values)
            sk = spec.system
            try:
                system = PureFeedbackSystem(
                    n=n, f=_python_f(kern, n), sigma=sigma, M=values["M"],
                    state_labels=tuple(sk.state_labels) or tuple(f"x{i + 1}"
                                                                 for i in range(n)),
                    state_units=tuple(sk.state_units) or ("1",) * n,
                    input_label=sk.input_label, input_unit=sk.input_unit,
                    name="expressions", kernel=kern)
            except ValueError as exc:
                what = str(exc).split(":", 1)[0]
                where = {"M": f"{prefix}.M", "state_labels": "system.state_labels",
                         "state_units": "system.state_units"}.get(what, "system")
                raise ValueError(f"{where}:{str(exc).split(':', 1)[1]}") from None
            out.append(Model(system, None, values))
        return out[0], out[1]


def _python_f(kern: SystemKernel, n: int) -> Any:
    """The Python ``f(i, x, s)`` of a generated kernel."""
    return kernel_channel_function(kern.f, kern.params, n)


register(ExpressionDomain())
