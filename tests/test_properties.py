"""Property-based tests of the command line's input syntax (issue 17): whatever ``--set``,
``--grid`` or ``--range`` text is generated, the program ends with 0, 2 or 3 (never a
traceback, exit 1), a refusal is one line, and on exit 2 nothing is left under a final name.

Runs use the Python path (``output.kernel = python``: no compilation per generated
expression) and 20 steps (horizon 2e-4 s at plant.dt 1e-5 s), given last so that no
generated value makes a run long; sweeps run their points in this process (the engine's
worker processes are the subject of tests/test_sweep.py, not the syntax).
"""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from fadi_mj import cli
from fadi_mj.scenario import keys
from fadi_mj.studies import sweep as sweeps

#: Fixed last: the Python path, 20 steps (see the module's docstring).
FAST = ["--set", "output.kernel=python", "--set", "plant.dt=1e-5", "--set", "horizon=2e-4"]
#: Keys a generated value may not set: they decide how long a run takes (FAST fixes them).
SLOW_KEYS = {"horizon", "plant.dt", "output.kernel"}
#: Keys of the numerical example (others apply to another system: generated as junk keys).
KEYS = sorted(k for k, _, applies in keys() if k not in SLOW_KEYS and not applies)
OTHER_KEYS = sorted(k for k, _, applies in keys() if applies)
RESULT_NAMES = {"trajectory.npz", "summary.json", "recording.rrd", "sweep.csv", "sweep.json",
                "sweep.parquet", "sweep.png", "sweep.rrd"}
#: Examples per test: enough to reach the refusals and a few runs, in seconds.
EXAMPLES = 40

_atoms = st.one_of(
    st.integers(-3, 3).map(str), st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["1e400", "9" * 40, "-0", "0x10", "true", "nan", "inf", "''", '""',
                     '"fadi"', "abb", "implicit", "[]", "[[]]", "{}", "{a = 1}", "[1, 2]",
                     '["0", "0"]', '"sin(t)"', '"x1*"', '"randn()"', '"1/0"', "[1.0]",
                     "\n", "a\nb", "=", "[", "]", '"', "'", "#", "=1"]),
    st.text(alphabet="0123456789.,:-+e[]\"'x t=", max_size=10),
)
_junk = st.lists(_atoms, min_size=1, max_size=3).map("".join)
_float = st.one_of(st.floats(-3, 3, allow_nan=False),
                   st.sampled_from([0.0, 1e-9, 0.01, 0.1, 1.0, 10.0, 1e9, -1.0]))
_expr = st.sampled_from(['"0"', '"sin(t)"', '"1 + t"', '"x1"', '"x1*x2"', '"sqrt(t - 1)"',
                         '"exp(t)"', '"1/t"', '"u"', '"0.01*randn()"', '"x3"', '"t**"'])


def _typed(key: str) -> st.SearchStrategy[str]:
    """Values of the key's own type (most are in range), as --set text."""
    field = FIELDS.get(key)
    kind = field.metadata["type"] if field is not None else ""
    choices = field.metadata["choices"] if field is not None else ()
    if choices:
        return st.sampled_from([f'"{c}"' for c in choices])
    lists = st.lists(_float, min_size=1, max_size=3).map(lambda v: repr(list(v)))
    return {"float": _float.map(repr), "int": st.integers(-2, 5).map(str),
            "bool": st.sampled_from(["true", "false"]), "list[float]": lists,
            "list[int]": st.lists(st.integers(-1, 3), min_size=1, max_size=3).map(str),
            "list[list[float]]": st.lists(lists, min_size=1, max_size=2).map(
                lambda v: "[" + ", ".join(v) + "]"),
            "expr_t": _expr, "list[expr]": st.lists(_expr, min_size=1, max_size=3).map(
                lambda v: "[" + ", ".join(v) + "]")}.get(kind, _junk)


FIELDS = {k: f for k, f, _ in keys()}
_real_keys = st.sampled_from(KEYS)
_keys = st.one_of(_real_keys, _real_keys, _real_keys, st.sampled_from(OTHER_KEYS), st.sampled_from(
    ["", "bogus", "controller.k[0]", "controller.k[9]", "controller.k[-1]", "controller.k[x]",
     "a..b", ".x", "controller.", "extends", "scenario", "plant.constants.M0", "[0]",
     "noise.seed", "observer.c[0]"]))
#: KEY=VALUE pairs: mostly the key's own type, sometimes any text.
_pairs = _keys.flatmap(lambda k: st.tuples(st.just(k), st.one_of(
    _typed(k), _typed(k), _typed(k), _typed(k), _typed(k), _junk)))


def _finals(out) -> set[str]:
    return set(os.listdir(out)) & RESULT_NAMES if out.exists() else set()


def _check(code: int, err: str, out) -> None:
    assert code in (0, 2, 3), err
    assert "Traceback" not in err and "internal error" not in err, err
    if code == 2:
        assert err.startswith("fadi-mj: ") and err.count("\n") == 1, err
        assert not _finals(out), sorted(os.listdir(out))


@settings(max_examples=EXAMPLES, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(sets=st.lists(st.tuples(_pairs, st.sampled_from(["=", "=", "=", " = ", ""])),
                     max_size=3))
# found by this test: a value that starts with "-" (here no key and no "="), which argparse
# took for an option and answered with its usage and SystemExit instead of one line
@example(sets=[(("", "-3.678866064408573e+195"), "")])
@example(sets=[(("", "-1"), ""), (("", "--out"), "")])
def test_generated_sets_end_with_documented_codes(tmp_path_factory, capsys, sets):
    out = tmp_path_factory.mktemp("run") / "o"
    args = [a for (k, v), eq in sets for a in ("--set", f"{k}{eq}{v}")]
    code = cli.main(["run", "numerical", *args, *FAST, "--no-record", "--no-progress",
                     "--out", str(out)])
    _check(code, capsys.readouterr().err, out)


@settings(max_examples=EXAMPLES, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(sets=st.lists(_real_keys.flatmap(lambda k: st.tuples(st.just(k), _typed(k))),
                     max_size=2, unique_by=lambda kv: kv[0]))
def test_generated_values_of_the_right_type_end_with_documented_codes(tmp_path_factory,
                                                                      capsys, sets):
    # Every key of its own type, so that most examples run (the ranges still refuse some).
    out = tmp_path_factory.mktemp("run") / "o"
    args = [a for k, v in sets for a in ("--set", f"{k}={v}")]
    code = cli.main(["run", "numerical", *args, *FAST, "--no-record", "--no-progress",
                     "--out", str(out)])
    _check(code, capsys.readouterr().err, out)
    if code in (0, 3):
        assert _finals(out) == {"trajectory.npz", "summary.json"}


def _in_process(tasks, jobs, progress=None, retries=0, into=None):
    """run_local's contract, each point run here (the syntax, not the engine, is tested)."""
    run = into if into is not None else sweeps.EngineRun([], 1)
    for t in tasks:
        run.rows.append(sweeps.run_point(t))
        if progress is not None:
            progress(len(run.rows), len(tasks), run.rows[-1])
    return run


_counts = st.one_of(st.integers(1, 3).map(str), st.sampled_from(
    ["0", "-1", "2.5", "x", "10000000", "1000000000000", "", "1e3"]))
_number = st.one_of(_float.map(repr), _atoms)


def _grid_text(key: str) -> st.SearchStrategy[str]:
    return st.one_of(
        st.tuples(_number, _number, _counts, st.sampled_from(["", ":log", ":lin", ":"])).map(
            lambda p: f"{p[0]}:{p[1]}:{p[2]}{p[3]}"),
        st.lists(_typed(key), min_size=1, max_size=3).map(",".join),
        st.lists(_atoms, min_size=0, max_size=3).map(",".join),
    )


_range_text = st.tuples(_number, _number, st.sampled_from(["", "", ":log", ":x"])).map(
    lambda p: f"{p[0]}:{p[1]}{p[2]}")


@settings(max_examples=EXAMPLES, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(grid=st.lists(_keys.flatmap(lambda k: st.tuples(st.just(k), _grid_text(k))),
                    max_size=2),
       ranges=st.lists(st.tuples(_keys, _range_text), max_size=1),
       samples=st.one_of(st.none(), st.sampled_from(["0", "1", "2", "-1"])),
       seed=st.one_of(st.none(), st.sampled_from(["0", "7", "-3"])))
def test_generated_grids_and_ranges_end_with_documented_codes(tmp_path_factory, capsys,
                                                              monkeypatch, grid, ranges,
                                                              samples, seed):
    monkeypatch.setattr(sweeps, "run_local", _in_process)
    out = tmp_path_factory.mktemp("sweep") / "o"
    args = [a for k, v in grid for a in ("--grid", f"{k}={v}")]
    args += [a for k, v in ranges for a in ("--range", f"{k}={v}")]
    args += ["--samples", samples] if samples is not None else []
    args += ["--seed", seed] if seed is not None else []
    try:
        code = cli.main(["sweep", "numerical", *args, *FAST, "--jobs", "1", "--no-record",
                         "--no-progress", "--out", str(out)])
    except SystemExit as exc:  # argparse: an option's own type (--samples x) is exit 2
        code = exc.code
        capsys.readouterr()
        assert code == 2
        return
    _check(code, capsys.readouterr().err, out)


@pytest.mark.parametrize("spec", ["controller.eps=0.01:0.02:1000000000000",
                                  "controller.eps=",
                                  "=1,2"])
def test_grid_syntax_errors_are_sweep_errors(spec):
    # Parsing alone: a SweepError (one line, exit 2), never another exception.
    with pytest.raises(sweeps.SweepError):
        sweeps.parse_grid(spec)


#: Tokens of the expression language and some that are not in it.
_TOKENS = ["t", "x1", "x2", "x9", "u", "pi", "e", "1", "0", "2.5", "1e308", "-", "+", "*", "/",
           "**", "(", ")", ",", "sin", "cos", "exp", "log", "sqrt", "abs", "sign", "tanh",
           "atan2", "min", "max", "randn()", "rand()", "__import__", "os", ".", "[", "]", "lambda",
           "'", " "]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.sampled_from(_TOKENS), min_size=1, max_size=12).map("".join))
def test_any_token_string_parses_or_is_one_expression_error(text):
    # The grammar's whole contract: an ExpressionError (a ValueError naming the key, one
    # line) or an expression whose value and derivative evaluate without another exception
    # (IEEE results: inf and nan are values, not errors).
    import math

    from fadi_mj import expr

    try:
        e = expr.parse(text, 2, "disturbance.d[0]", allow_random=True)
    except expr.ExpressionError as exc:
        msg = str(exc)
        assert msg.startswith("disturbance.d[0]") and "\n" not in msg
        return
    import random

    try:
        v = e.compile(random.Random(0))(0.5, (0.25, -1.0))
    except (OverflowError, ZeroDivisionError, ValueError) as exc:  # Python's float errors,
        # which the compiled loop turns into IEEE inf/nan; never a NameError or TypeError
        assert not isinstance(exc, expr.ExpressionError)
        v = math.nan
    assert isinstance(v, float)
    try:
        e.derivative()
    except expr.ExpressionError as exc:
        assert "\n" not in str(exc)
