"""The generated loop module: imports, constants and bindings of the templates, no source copied.

The numbers these modules compute are pinned by the goldens (tests/test_numerics.py); here,
what a reader of a generated module, an IDE and numba's disk cache rely on.
"""

from __future__ import annotations

import ast

import pytest

from fadi_mj.core import jit
from fadi_mj.runner import _prepare
from fadi_mj.scenario import load
from fadi_mj.simulation import Loop, run_meta


def _loop(name, sets=(), plant=None):
    sc = load(name, ["horizon=0.01", *sets])
    p, ctrl, meta = _prepare(sc, plant)
    return Loop(p, ctrl, sc.ref, run_meta(p, ctrl, sc.horizon, sc.dt, meta), 1e6, 16, "python",
                expressions=sc.output.expressions)


@pytest.mark.parametrize("name,sets,plant", [
    ("numerical", [], None),
    ("arm_as_printed", ["observer.discretization=implicit"], "mujoco"),
    ("arm_expressions", [], "analytic"),                 # a system given as expressions
    ("two_link_track", ["controller.coupling=jacobian"], "analytic"),
])
def test_a_module_holds_imports_constants_and_bindings_only(name, sets, plant):
    # The only functions written out are the scenario's expressions (dist, reference, noise);
    # every template is a binding line naming it by module, and none of its code is copied.
    lm = _loop(name, sets, plant).lm
    tree = ast.parse(lm.path.read_text())
    defs, bound = set(), {}
    for node in tree.body:
        if isinstance(node, ast.FunctionDef):
            defs.add(node.name)
        elif isinstance(node, ast.Assign) and isinstance(node.value, ast.Call):
            call = node.value
            if getattr(call.func, "id", "") == "KERNEL" and call.args:
                inner = call.args[0]
                assert getattr(inner.func, "id", "") == "bind", ast.unparse(node)
                bound[node.targets[0].id] = ast.unparse(inner.args[0])
        else:
            assert isinstance(node, (ast.Import, ast.ImportFrom, ast.Assign, ast.Expr)), \
                ast.unparse(node)
    # the scenario's expressions (dist, reference, noise), compiled into the loop (the
    # default: output.expressions = "inlined"); "apart" gives them a module of their own
    assert defs <= {"dist", "reference", "noise"}
    assert bound["closed_loop"] == "fadi_mj.loops.closed_loop"
    # the controller's five slots, bound to the ADI part's templates (fadi_mj.parts)
    assert bound["ctrl_sample"] == "fadi_mj.controllers.adi.adi_sample"
    assert bound["ctrl_advance"] == "fadi_mj.controllers.adi.adi_advance"
    assert bound["control_sample"] == "fadi_mj.controllers.adi.control_sample"
    text = lm.path.read_text()
    assert "def closed_loop" not in text and "sys_" not in text.split("import", 1)[0]


def test_a_bound_template_runs_its_own_code_under_a_name_of_its_module():
    # Tracebacks and an IDE lead to the template's file; numba files the compiled code by
    # that file and the function's qualified name, which carries the module's hash: two
    # modules binding one template never share a cache entry.
    a, b = _loop("numerical").lm.module, _loop("arm_as_printed", [], "analytic").lm.module
    fa, fb = (m.closed_loop.py_func if jit.available() else m.closed_loop for m in (a, b))
    assert fa.__code__.co_filename.endswith("fadi_mj/loops.py")
    assert fa.__qualname__ == f"closed_loop__{a.TOKEN}" != fb.__qualname__
    assert fa.__globals__ is vars(a) and fb.__globals__ is vars(b)


def test_a_slot_is_filled_by_the_module_not_where_it_is_declared():
    from fadi_mj import loops

    with pytest.raises(RuntimeError, match="the controller's model: f_k"):
        loops.sys_f(0, None, None, None)
    from fadi_mj.domains.numerical.model import numerical_dfds, numerical_f

    module = _loop("numerical").lm.module  # the module imports the domain's own kernels
    assert module.sys_f is numerical_f and module.sys_dfds is numerical_dfds
    assert isinstance(loops.sys_f, jit.Slot) and not isinstance(module.closed_loop, jit.Slot)


def test_each_expression_stands_under_its_text_and_numbers_stay_arguments():
    # The scenario's functions are a module of their own, which the loop calls through
    # their address: scenarios that differ in expressions share the loop's module, and
    # those that differ only in numbers share the expressions' too (the comment shows each
    # expression with its numbers as the constants it reads). The run's meta names the
    # loop's module.
    from fadi_mj.runner import run_scenario

    apart = "output.expressions=apart"
    a = _loop("numerical", [apart, "disturbance.d=['0.5*sin(3*t) + x1', '0']"]).lm
    b = _loop("numerical", [apart, "disturbance.d=['0.7*sin(2*t) + x1', '0']"]).lm
    c = _loop("numerical", [apart, "disturbance.d=['0.5*cos(3*t) * x2', 'x1']"]).lm
    assert a.path == b.path == c.path and "def dist" not in a.path.read_text()
    assert a.expressions is b.expressions is not c.expressions
    text = open(a.expressions.__file__).read()
    assert "    # out[0] = (c[0] * sin(c[1] * t)) + x1\n" in text
    res = run_scenario(load("numerical", ["horizon=0.001"]), kernel="python")
    assert open(res.meta["loop_module"]).read() == _loop("numerical").lm.path.read_text()


@pytest.mark.skipif(not jit.available(), reason="numba not installed")
@pytest.mark.slow  # the apart loop of example 1 is a compile of its own (30 s on 2 cores)
def test_apart_expressions_give_the_inlined_bits_and_a_new_shape_compiles_no_loop():
    from fadi_mj.runner import run_scenario

    inlined = run_scenario(load("numerical", ["horizon=0.02"]), kernel="compiled")
    apart = run_scenario(load("numerical", ["horizon=0.02", "output.expressions=apart"]),
                         kernel="compiled")
    for name, arr in inlined.arrays().items():
        assert arr.tobytes() == apart.arrays()[name].tobytes(), name
    shape = "disturbance.d=['0.25*cos(7*t)*x2 + 1e-3*t', 'sin(t)**2']"
    new = run_scenario(load("numerical", ["horizon=0.02", "output.expressions=apart", shape]),
                       kernel="compiled")
    assert new.meta["status"] == "ok" and new.meta["kernel"] == "compiled"
    assert new.meta["compiled_now"] is False  # the loop loaded: its expressions alone compiled
