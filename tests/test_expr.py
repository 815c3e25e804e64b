"""The scenario expression language: what it accepts, what it refuses, its derivatives."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fadi_mj.expr import ExpressionError, parse

PAPER = {
    "15 + x1 + sin(5*t)": lambda t, x: 15 + x[0] + math.sin(5 * t),
    "3 + 5*sin(5*t)": lambda t, x: 3 + 5 * math.sin(5 * t),
    "0.2 + 0.1*sin(t)": lambda t, x: 0.2 + 0.1 * math.sin(t),
    "0.1*cos(3*t)**2": lambda t, x: 0.1 * math.cos(3 * t) ** 2,
    "1 + sin(pi*t/2)": lambda t, x: 1 + math.sin(math.pi * t / 2),
    "1 + 0.2*sin(2*t) + x1": lambda t, x: 1 + 0.2 * math.sin(2 * t) + x[0],
    "3 + 0.1*cos(t)": lambda t, x: 3 + 0.1 * math.cos(t),
    "0.5*cos(35*t)": lambda t, x: 0.5 * math.cos(35 * t),
    "-x2**2 / (1 + abs(x3)) - exp(-t) + tanh(x1) * sqrt(2)": lambda t, x: (
        -x[1] ** 2 / (1 + abs(x[2])) - math.exp(-t) + math.tanh(x[0]) * math.sqrt(2)),
}


@pytest.mark.parametrize("text", list(PAPER))
def test_accepts_the_papers_expressions(text):
    fn = parse(text, 3, "key").compile()
    for t, x in [(0.0, (0.1, -0.2, 0.3)), (1.7, (2.0, 1.0, -1.0)), (13.3, (-3.0, 0.5, 4.0))]:
        assert fn(t, x) == pytest.approx(PAPER[text](t, x), rel=1e-14, abs=1e-14)


@pytest.mark.parametrize("text,dfn", [
    ("1 + sin(pi*t/2)", lambda t: math.pi / 2 * math.cos(math.pi * t / 2)),
    ("0.3*t**3 - 2/t", lambda t: 0.9 * t**2 + 2 / t**2),
    ("exp(-0.5*t)*cos(3*t)", lambda t: math.exp(-0.5 * t) * (-0.5 * math.cos(3 * t)
                                                              - 3 * math.sin(3 * t))),
    ("t**t", lambda t: t**t * (math.log(t) + 1)),
    ("sqrt(1 + t**2) + atan(t) + log(t) + tanh(t)",
     lambda t: t / math.sqrt(1 + t**2) + 1 / (1 + t**2) + 1 / t + 1 - math.tanh(t) ** 2),
])
def test_time_derivative_is_analytic(text, dfn):
    # Symbolic differentiation: equal to the hand derivative to round-off.
    d = parse(text, 0, "reference.y").derivative().compile()
    for t in (0.3, 1.1, 4.7):
        assert d(t, ()) == pytest.approx(dfn(t), rel=1e-12)


@pytest.mark.parametrize("text,fragment", [
    ("t.real", "a Attribute expression"),
    ("x1.__class__", "a Attribute expression"),
    ("open('f')", "the function 'open'"),
    ("__import__('os').system('true')", "calling anything but a named function"),
    ("__import__('os')", "the function '__import__'"),
    ("import os", "syntax error"),
    ("__builtins__", "the name '__builtins__'"),
    ("(lambda: 1)()", "calling anything but a named function"),
    ("lambda t: t", "a Lambda expression"),
    ("[t for t in (1, 2)]", "a ListComp expression"),
    ("sum(t for t in (1,))", "the function 'sum'"),
    ("'abc'", "the literal 'abc'"),
    ("t if t else 1", "a IfExp expression"),
    ("t < 1", "a Compare expression"),
    ("sin(t, 2)", "calling sin with 2 arguments"),
    ("sin(x=t)", "keyword arguments is not allowed"),
    ("x4", "the state 'x4' (the system has x1..x3)"),
    ("x0", "the name 'x0'"),
    ("t // 2", "the operator FloorDiv"),
    ("1e999", "non-finite"),
    ("", "empty expression"),
])
def test_refuses_everything_outside_the_language(text, fragment):
    with pytest.raises(ExpressionError) as info:
        parse(text, 3, "disturbance.d[0]")
    msg = str(info.value)
    assert msg.startswith("disturbance.d[0]: ")
    assert fragment in msg


def test_states_are_refused_in_a_reference():
    with pytest.raises(ExpressionError, match="reference.y: the state 'x1' .*function of t only"):
        parse("sin(t) + x1", 0, "reference.y")


ALPHABET = list("tx123+-*/()., _abcdefilmnoqrsw'\"[]{}:=<>!@#%^&|~`e9")


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet=st.sampled_from(ALPHABET), max_size=40))
def test_only_ever_raises_its_own_error(text):
    # Generated text: parse either succeeds (and evaluates to a float or raises an arithmetic
    # error) or raises ExpressionError; never anything else.
    try:
        e = parse(text, 3, "k")
    except ExpressionError:
        return
    try:
        v = e.compile()(0.5, (0.1, 0.2, 0.3))
    except (ValueError, OverflowError, ZeroDivisionError):  # math domain errors at run time
        return
    assert isinstance(v, (int, float))


# ---------------------------------------------------------------- the generated code -------
def _generated(texts, random=False):
    """The source CodeGen writes for ``texts`` (one function, as a loop's ``dist``), its
    constants, and the function itself run uncompiled."""
    import numpy as np

    from fadi_mj import expr_runtime
    from fadi_mj.core.jit import pure
    from fadi_mj.expr import CodeGen

    gen = CodeGen("c")
    trees = [parse(t, 2, "key", allow_random=random).tree for t in texts]
    src = gen.function("dist", "t, x, out, c, rs", trees)
    glb = {name: pure(getattr(expr_runtime, name)) for name in dir(expr_runtime)
           if name.startswith(("f_", "randn", "rand"))}
    exec(src, glb)  # the generated source of a trusted test input, as the loop compiles it
    c = np.array(gen.constants or [0.0])

    def run(t, x):
        out = np.zeros(len(texts))
        glb["dist"](t, np.asarray(x, dtype=np.float64), out, c, None)
        return out

    return src, gen.constants, run


def test_a_subtree_met_again_is_computed_once():
    # Example 1's disturbances share sin(5 t): one call of sin, the numbers 5 in one entry.
    src, consts, run = _generated(["15 + x1 + sin(5*t)", "3 + 5*sin(5*t)"])
    assert src.count("f_sin(") == 1
    assert sorted(consts) == [3.0, 5.0, 15.0]
    for t, x in [(0.0, (0.1, -0.2)), (1.7, (2.0, 1.0)), (13.3, (-3.0, 0.5))]:
        # bit for bit the numbers of the tree evaluated as written (the interpreter's)
        assert list(run(t, x)) == [parse("15 + x1 + sin(5*t)", 2).compile()(t, x),
                                   parse("3 + 5*sin(5*t)", 2).compile()(t, x)]


def test_numbers_are_shared_by_their_bits_only():
    # 0.0 and -0.0 compare equal but are different numbers: x1/0.0 and x1/-0.0 are inf and
    # -inf, so neither the numbers nor the divisions may be merged.
    src, consts, run = _generated(["x1/0.0", "x1/(-0.0)"])
    assert src.count("f_div(") == 2
    assert [math.copysign(1.0, v) for v in consts] == [1.0, -1.0]
    assert list(run(0.0, (2.0, 0.0))) == [math.inf, -math.inf]


def test_random_draws_are_never_shared():
    # randn() twice is two draws; the subtree around a draw is computed again as well.
    src, _, _ = _generated(["randn() + randn()", "0.1*randn() + 0.1*randn()"], random=True)
    assert src.count("randn(rs)") == 4


def test_the_deepest_accepted_expression_generates_well_inside_the_stack():
    # The generator takes one frame per level of the tree, as the parser does: a sum of 450
    # terms of t (a tree 450 deep; the parser refuses from about 500) generates with 400
    # frames of callers above it.
    from fadi_mj.expr import CodeGen

    tree = parse("+".join(["t"] * 450), 2, "key").tree

    def below(n):
        return CodeGen("c").function("dist", "t, x, out, c, rs", [tree]) if n == 0 \
            else below(n - 1)

    src = below(400)
    code = [ln for ln in src.splitlines() if not ln.lstrip().startswith("#")]
    assert sum(" = " in ln for ln in code) == 450  # 449 sums and the output (no two equal)
    # the comment above the code: the expression's text, shortened past 160 characters
    assert src.splitlines()[1].startswith("    # out[0] = (((") and "..." in src.splitlines()[1]


def test_a_power_is_the_c_librarys_pow_on_both_paths():
    # The compiled f_pow calls the C library's pow; its uncompiled reference must too. numpy's
    # power squares for an exponent of 2, which glibc's pow misses by one ulp for about one
    # base in 1,300 (it made numerical_noise's x_meas, with cos(3t)**2, differ between the
    # paths from row 4509). Where Python's math.pow raises, the IEEE results stand.
    import numpy as np

    from fadi_mj.core.jit import available
    from fadi_mj.expr_runtime import _pow_py, f_pow

    rng = np.random.default_rng(1)
    bases = rng.uniform(-1.0, 1.0, 20_000)
    assert all(_pow_py(float(b), 2.0) == math.pow(float(b), 2.0) for b in bases)
    assert sum(_pow_py(float(b), 2.0) != float(b) * float(b) for b in bases) > 0  # not x*x
    if available():  # NaN (a negative base, a non-integer exponent) on both, any bits
        same = [(f_pow(float(b), e) == _pow_py(float(b), e))
                or (math.isnan(f_pow(float(b), e)) and math.isnan(_pow_py(float(b), e)))
                for b in bases[:2000] for e in (2.0, 0.5, -1.0, 3.0, 1.5)]
        assert all(same)
    assert math.isnan(_pow_py(-8.0, 1.0 / 3.0))
    assert _pow_py(0.0, -1.0) == math.inf and _pow_py(-0.0, -1.0) == -math.inf
    assert _pow_py(1e300, 2.0) == math.inf and _pow_py(-1e300, 3.0) == -math.inf


def test_python_evaluates_the_generated_code_so_signed_zeros_agree_with_the_loop():
    # One evaluator: Expression.compile runs the code the loop compiles (CodeGen over
    # expr_runtime), uncompiled. Before, Python's closures gave 1/x1 = +inf at x1 = -0.0
    # and the loop -inf (f_div keeps the sign of the zero, as IEEE 754 does).
    import math

    from fadi_mj.core.jit import pure
    from fadi_mj.expr_runtime import f_div

    f = parse("1/x1", 1).compile()
    assert f(0.0, [-0.0]) == -math.inf == pure(f_div)(1.0, -0.0)
    assert f(0.0, [0.0]) == math.inf
    assert math.isnan(parse("x1/x1", 1).compile()(0.0, [0.0]))
