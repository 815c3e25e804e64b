"""One implementation of the numerics: compiled and uncompiled paths, goldens, the generated loop.

"Bit-identical" here means: every array has the same shape and the same IEEE 754 doubles, with
NaN equal to NaN whatever its sign bit and payload (the sign of a NaN is not a result; the
digests of tests/golden_cases.py canonicalize it). The goldens were recorded from the code
before the numerics were rewritten (tests/data/record_goldens.py, commit in goldens.json).
"""

from __future__ import annotations

import json
import math
import os
import random
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from fadi_mj import expr
from fadi_mj.controllers.adi import AdiPart
from fadi_mj.core.jit import available, pure
from fadi_mj.runner import run_scenario
from fadi_mj.scenario import builtin_names, load
from tests.conftest import ROOT
from tests.golden_cases import cases, digest


def _goldens(stem):
    """The cases of tests/data/<stem>.json, each knowing the .npz of its sample rows."""
    cases = json.loads((ROOT / "tests" / "data" / f"{stem}.json").read_text())["cases"]
    return {k: dict(v, samples_file=f"{stem}.npz") for k, v in cases.items()}


#: Recorded before the numerics were rewritten (goldens.json), and for the cases added since
#: (goldens_added.json, tests/data/record_added_goldens.py).
GOLDENS = {**_goldens("goldens"), **_goldens("goldens_added")}


#: Multi-input scenarios differ from two_link_track only in numbers (the same loops), and
#: every variant of theirs compiles a loop of its own (about 20 s each on 2 cores): one
#: scenario, in the variant that is its own configuration (implicit observers and
#: controller, the coupled steps).
MULTI_INPUT = ("two_link_track", ("implicit", "updated", "default"))

#: The cases run compiled: every case of the scenarios users run most, on each plant, and one
#: case of each other kind of loop: the dynamic mount (MuJoCo), a plant whose constants differ
#: from the controller's (the RK4 takes its own first stage) and a system given as
#: expressions. A case's options are run-time values of its loop, so its variants share
#: a few modules (observers, controller steps, noise: 4 a plant); each module compiles once
#: (5-10 s, 30-40 s for two links, on 2 cores). A case of another scenario differs from these
#: only in the shape of its expressions (another module of the same code: the generated
#: expressions, which test_python_path_equals_the_golden and the expression tests cover):
#: compiling all 40 modules took the cold suite past 13 minutes, against 6.
COMPILED_SCENARIOS = ("numerical", "arm_as_printed", "two_link_track")
COMPILED_EXTRA = ("arm_dynamic_mount-mujoco-base", "arm_payload_mismatch-analytic-base",
                  "arm_expressions-analytic-base")
#: Compiled in the quick run (the README's test command): the loops every other quick test
#: and a user's first run compile, the scenarios' own discretizations (variant ``default``),
#: which tests/conftest.py compiles before the tests start, one per core. Every other
#: compiled case (another observer or controller step, ABB, noise, the extra kinds, the
#: two-link arm) compiles a loop of its own, 10-40 s each on 2 cores (1-3 minutes for two
#: links): they run in the slow set, which CI runs (README.md). Their uncompiled runs are in
#: the quick set (test_python_path_equals_the_golden), with the same functions.
QUICK_COMPILED = ("numerical-analytic-default", "arm_as_printed-mujoco-default",
                  "arm_as_printed-analytic-default")


def _shipped_cases():
    scen, multi = {}, set()
    for name in builtin_names():
        sc = load(name)
        scen[name] = (sc.system.kind, sc.n, sc.domain.plants)
        if sc.nominal.system.m > 1:
            multi.add(name)
    keep = []
    for cid, name, sets in cases(scen):
        if name in multi and (name != MULTI_INPUT[0]
                              or cid.rsplit("-", 1)[1] not in MULTI_INPUT[1]):
            continue
        keep.append((cid, name, sets))
    return keep


CASES = _shipped_cases()
#: The loop module a variant compiles (its other options are run-time values): the cases of
#: one module run in one xdist group, so that one worker compiles it, not both at once.
VARIANT_MODULE = {"base": "euler", "virtual": "euler", "taylor": "euler", "clamp": "euler",
                  "backcalc_no_omega": "euler", "abb": "abb", "abb_virtual": "abb",
                  "implicit": "implicit", "updated": "implicit", "random_noise": "noise",
                  "default": "default"}


def _compiled_param(case):
    cid, name, _ = case
    scenario_plant, variant = cid.rsplit("-", 1)
    module = VARIANT_MODULE[variant]
    marks = [pytest.mark.xdist_group(f"{scenario_plant}-{module}")]
    if cid not in QUICK_COMPILED:
        marks.append(pytest.mark.slow)
    return pytest.param(*case, id=cid, marks=marks)


COMPILED = [_compiled_param(c) for c in CASES
            if c[1] in COMPILED_SCENARIOS or c[0] in COMPILED_EXTRA]
needs_numba = pytest.mark.skipif(not available(), reason="numba not installed")


def _digests(res):
    return {k: digest(v) for k, v in res.arrays().items()}


def _compare(res, golden):
    """Names of the arrays that differ from the golden, with the largest difference."""
    import numpy as np

    from tests.golden_cases import canonical

    d = _digests(res)
    bad = sorted(k for k in golden["digests"] if d.get(k) != golden["digests"][k])
    assert set(d) == set(golden["digests"]), set(d) ^ set(golden["digests"])
    assert res.meta["status"] == golden["status"]
    assert res.t.shape[0] == golden["rows"]
    if bad:
        samples = np.load(ROOT / "tests" / "data" / golden["samples_file"])
        names = sorted(golden["sample_columns"])
        cols = np.cumsum([0] + [golden["sample_columns"][k] for k in names])
        ref = samples[golden_id(golden)]
        worst = {}
        for i, k in enumerate(names):
            if k in bad:
                mine = canonical(res.arrays()[k])[golden["sample_rows"]]
                worst[k] = float(np.nanmax(np.abs(mine - ref[:, cols[i]:cols[i + 1]])))
        return worst
    return {}


def golden_id(golden):
    return next(k for k, v in GOLDENS.items() if v is golden)


def test_every_shipped_case_has_a_golden():
    # goldens.json was recorded before the rewrite from the scenarios shipped then; the cases
    # added since have theirs in goldens_added.json. A new case needs its golden recorded
    # (tests/data/record_added_goldens.py) before it runs only on the Python path.
    assert set(GOLDENS) == {cid for cid, _, _ in CASES}


@needs_numba
@pytest.mark.parametrize("cid,name,sets", COMPILED)
def test_compiled_equals_its_golden(cid, name, sets):
    res = run_scenario(load(name, sets), kernel="compiled")
    assert res.meta["kernel"] == "compiled"
    assert _compare(res, GOLDENS[cid]) == {}


@needs_numba
@pytest.mark.slow  # two loops of their own (the explicit observers'), 20 s each on 2 cores
@pytest.mark.parametrize("obs", ["euler", "taylor"])
def test_explicit_observers_take_pow_on_both_paths(obs):
    # With the loop's shape constant, LLVM unrolls the explicit observers of a two-state
    # system and sees their exponents (r-j)/(r-j+1); it would compute x ** 0.5 as sqrt, which
    # glibc's pow misses by one ulp for about one input in 1,100. A review found this state,
    # where z[3, 1] came out 7.778802291457658e-05 compiled and ...656e-05 uncompiled. The
    # explicit observers read the controller's own zoff (an array), so both paths take pow.
    sets = [f"observer.discretization={obs}", "horizon=0.01",
            "initial.x=[-5.961851049410994, 7.688993473765869]"]
    res = run_scenario(load("numerical", sets), kernel="compiled")
    ref = run_scenario(load("numerical", sets), kernel="python")
    assert res.meta["kernel"] == "compiled"
    assert _digests(res) == _digests(ref)


@pytest.mark.parametrize("cid,name,sets", CASES, ids=[c[0] for c in CASES])
def test_python_path_equals_the_golden(cid, name, sets):
    # The same functions, uncompiled (core.jit.pure): the same bits as the compiled path and
    # as the goldens (~0.2 s a case).
    res = run_scenario(load(name, sets), kernel="python")
    assert res.meta["kernel"] == "python" and res.meta["kernel_note"] == "output.kernel = python"
    assert _compare(res, GOLDENS[cid]) == {}


@pytest.mark.parametrize("name,sets,plant,observed", [
    ("numerical", [], None, True),
    ("arm_as_printed", [], "analytic", True),
    ("arm_expressions", [], "analytic", True),
    ("numerical_noise", [], None, False),            # xm is not x: f at xm is not the plant's
    ("numerical", ["controller.kind=abb"], None, False),  # no observers, no W.f_obs
    ("arm_payload_mismatch", [], "analytic", False),  # the plant's constants differ
])
def test_rk4_takes_its_first_f_from_the_observers_only_where_it_is_the_same(
        name, sets, plant, observed):
    # RK4's first stage needs the plant's f at (x(t_k), the held input): where the observers
    # evaluated exactly that (the goldens pin the bits of every shipped case), the loop reuses
    # it; anywhere else the plant evaluates its own.
    import inspect

    from fadi_mj.runner import _prepare
    from fadi_mj.simulation import Loop, run_meta

    sc = load(name, ["horizon=0.01", *sets])
    p, ctrl, meta = _prepare(sc, plant)
    loop = Loop(p, ctrl, sc.ref, run_meta(p, ctrl, sc.horizon, sc.dt, meta), 1e6, 16, "python")
    step = loop.lm.module.plant_step
    src = inspect.getsource(getattr(step, "py_func", step))
    assert ("W.f_obs[i] + dv[i]" in src) == observed
    assert ("plant_f(i, X, PL.s, EX.pp)" in src) == (not observed)


def test_the_first_stage_reuse_needs_the_same_kernel_chains_and_constants():
    # The rule itself (kernel._observed_is_plant_f), for systems the scenarios do not ship:
    # the same kernel with other chains puts other values in the slots, other constants
    # give another f; no observers or any noise and W.f_obs is not the plant's f.
    import dataclasses

    from fadi_mj import kernel as K
    from fadi_mj.domains.numerical.model import numerical_system

    s = numerical_system()
    chains = dataclasses.replace(s, chains=(1, 1), M=(10.0, 10.0), input_label=("u1", "u2"),
                                 input_unit=("1", "1"))
    consts = dataclasses.replace(s, kernel=dataclasses.replace(s.kernel, params=(2.5, 1.7)))
    from types import SimpleNamespace

    def code(system, observers=True):  # what the rule reads of a controller part's code
        return SimpleNamespace(model=system, fills_f_obs=observers)

    quiet, noisy = K.Functions((), (), None), K.Functions((), (), ("0.01*randn()",))
    assert K._observed_is_plant_f(code(s), K.PlantCode((), s), quiet)
    assert not K._observed_is_plant_f(code(s), K.PlantCode((), chains), quiet)
    assert not K._observed_is_plant_f(code(s), K.PlantCode((), consts), quiet)
    assert not K._observed_is_plant_f(code(s, False), K.PlantCode((), s), quiet)
    assert not K._observed_is_plant_f(code(s), K.PlantCode((), s), noisy)
    assert not K._observed_is_plant_f(code(None), K.PlantCode((), s), quiet)


@pytest.mark.parametrize("name, sets, plant, noalias", [
    ("numerical", [], None, True),
    ("numerical", ["controller.kind=abb"], None, True),          # no observers: zoff all 0
    ("arm_as_printed", ["observer.discretization=taylor"], "analytic", True),
    ("arm_as_printed", [], "mujoco", False),  # mj_step writes MjData through its own pointers
    ("two_link_track", [], "mujoco", False),
    ("numerical", ["controller.applied=updated"], None, True),
])
def test_a_loop_holds_its_shape_as_constants(name, sets, plant, noalias):
    # The chains and observer offsets are constants of the loop's module (kernel.structure:
    # LLVM then folds every slot index and each f_i, and computes a call made twice with
    # equal arguments once); they must be the controller's own, and only a loop whose
    # arrays are all its own may be compiled noalias.
    from fadi_mj import kernel as K
    from fadi_mj.core import jit
    from fadi_mj.runner import _prepare
    from fadi_mj.simulation import Loop, run_meta

    sc = load(name, ["horizon=0.01", *sets])
    p, ctrl, meta = _prepare(sc, plant)
    loop = Loop(p, ctrl, sc.ref, run_meta(p, ctrl, sc.horizon, sc.dt, meta), 1e6, 16, "python")
    shape, P, mod = loop.lm.structure, ctrl.params, loop.lm.module
    for key in ("cstart", "clen", "zoff"):
        assert shape[key.upper()] == tuple(int(v) for v in getattr(P, key))
        assert getattr(mod, key.upper()) == shape[key.upper()]
    assert (mod.NX, mod.NU) == (ctrl.system.n, ctrl.system.m)
    if plant == "analytic" or (plant is None and sc.plant.kind == "analytic"):
        assert (mod.plant_cstart, mod.plant_clen) == (shape["CSTART"], shape["CLEN"])
    fixed = jit.pure(mod.fixed_params)(P)
    assert fixed.cstart == shape["CSTART"] and fixed.lam is P.lam
    assert mod.HAS_OBS is bool(P.has_obs) is fixed.has_obs
    assert loop.lm.noalias == (noalias and jit.NOALIAS)
    assert ("noalias=True" in loop.lm.path.read_text()) == (noalias and jit.NOALIAS)
    abb = AdiPart(load(name, ["controller.kind=abb"]).make_controller())
    assert abb.shape()["zoff"] == (0,) * (ctrl.system.n + 1)
    assert K.structure(None, p.loop_code(), None, None).keys() <= {"plant_cstart", "plant_clen"}


@needs_numba
@pytest.mark.parametrize("chains", [pytest.param((6,), marks=pytest.mark.slow), (3, 3),
                                    (2, 2, 2)])  # (6,): 17 s of compiling, uncached
def test_the_unrolled_implicit_observers_are_ired_update_bit_for_bit(chains):
    # A loop runs the implicit observers as ired_observer calls with their offsets and orders
    # constants, those of one order in one loop (controllers.observers.ired_lines); the shipped
    # orders (1 to 3, each once a chain, and the two-link arm's 3, 2, 1 twice) are covered by
    # the compiled-against-Python cases above (the goldens pin euler observers). Here orders
    # 1 to 6, and repeated orders across chains, compiled both ways, on states drawn so that
    # both branches (exact sliding and the root) are taken: every word equal.
    import fadi_mj.controllers.observers
    from fadi_mj.controllers.observers import ired_lines
    from fadi_mj.core import jit
    from fadi_mj.core.ftdo import FTDOBank, ired_observer, ired_update, observer_offsets

    orders = FTDOBank.orders(6, chains)  # (6 .. 1), (3, 2, 1) twice, (2, 1) three times
    zoff = tuple(int(v) for v in observer_offsets(orders))
    ns = {"KERNEL": jit.kernel(cache=False), "bind": jit.bind, "fadi_mj": fadi_mj,
          "ired_observer": ired_observer, "TOKEN": f"test_{len(chains)}"}
    exec("\n".join(ired_lines(zoff)[0]), ns)
    lam = [[2.0 + j for j in range(r + 1)] for r in orders]
    mem = FTDOBank(6, lam, [1.0] * 6, [[0.0] * (r + 1) for r in orders], chains=chains).memory
    rng = np.random.default_rng(7)
    branches = set()
    for trial in range(200):
        scale = 10.0 ** rng.uniform(-12, 1)
        zs = rng.normal(0.0, scale, zoff[-1])
        xm, F = rng.normal(0.0, scale, 6), rng.normal(0.0, scale, 6)
        out = []
        for fn in (ired_update, ns["ired_fixed"]):
            a, z, g = zs.copy(), np.zeros(zoff[-1]), np.zeros(8)
            fn(a, z, np.array(zoff), mem.kg, mem.an, mem.kq, mem.cof, xm, F, 1e-3, g)
            out.append(np.concatenate([a, z]).view(np.uint64))
        assert np.array_equal(out[0], out[1]), trial
        for i, r in enumerate(orders):  # which branch observer i took (B <= 1: sliding)
            o = zoff[i]
            b = xm[i] - F[i] - sum(1e-3 ** j * zs[o + j] for j in range(r + 1))
            branches.add(abs(b) / (mem.kg[o + r] * 1e-3 ** (r + 1)) <= 1.0)
    assert branches == {True, False}


def test_a_loop_runs_no_more_steps_than_its_buffer_holds():
    # The compiled loop writes rows without bounds checks: a call for more steps than the
    # buffer has rows is refused before it runs (the runner's chunks always fit).
    from fadi_mj.runner import _prepare
    from fadi_mj.simulation import Loop, run_meta

    sc = load("numerical", ["horizon=0.001"])
    p, ctrl, meta = _prepare(sc, None)
    loop = Loop(p, ctrl, sc.ref, run_meta(p, ctrl, sc.horizon, sc.dt, meta), 1e6, 16, "auto")
    with pytest.raises(ValueError, match=r"steps 0 \.\. 16 do not fit the buffer of 16 rows"):
        loop.run(0, 17)
    assert loop.run(0, 16) == (16, 0)


@pytest.mark.parametrize("compiled", [True, False])
def test_divergence_names_the_first_bad_value_in_the_documented_order(compiled):
    # loops.diverged makes one pass without branches first, then looks for the culprit in
    # the order state, u, the controller part's checked blocks (ADI: z, then alpha), d,
    # reference; the verdict and info must be those of looking value by value: NaN, inf and
    # a value at the bound are bad, -0.0 and values inside are not. Bound here as a loop
    # module binds it: the ADI part's ctrl_bad and ctrl_which, 3 states, 1 input, 4
    # observer states (ZOFF[NX]).
    from fadi_mj import loops as L
    from fadi_mj.controllers import adi as A
    from fadi_mj.core import jit

    if compiled and not available():
        pytest.skip("numba not installed")
    wrap = jit.kernel(cache=False) if compiled else (lambda f: f)
    ns = {**vars(L), **vars(A), "ZOFF": (0, 2, 3, 4), "NX": 3, "NU": 1,
          "TOKEN": f"test_diverged_{compiled}"}
    for slot, fn in (("ctrl_bad", A.adi_bad), ("ctrl_which", A.adi_which)):
        ns[slot] = wrap(jit.bind(fn, ns, slot))
    fn = wrap(jit.bind(L.diverged, ns))
    B = 10.0
    Z, ALPHA = L.DV_PART + A.BLOCK_Z, L.DV_PART + A.BLOCK_ALPHA

    def check(**bad):
        arr = {"x": np.zeros(3), "u": np.full(1, -0.0), "z": np.ones(4), "alpha": np.zeros(2),
               "dv": np.full(3, 1e300), "yr": np.zeros(1), "dyr": np.zeros(1)}
        for name, (i, v) in bad.items():
            arr[name][i] = v
        info = np.zeros(L.INFO_SIZE)
        CS = A.ControllerState(arr["z"], arr["alpha"], arr["u"], np.zeros(1), np.zeros(1))
        hit = fn(B, arr["x"], arr["u"], arr["dv"], arr["yr"], arr["dyr"], CS, info, 3, 1)
        return hit, int(info[0]), int(info[1]), info[2]

    assert check() == (False, 0, 0, 0.0)
    assert check(x=(2, B)) == (True, L.DV_STATE, 2, B)                  # at the bound: out
    assert check(u=(0, -math.inf)) == (True, L.DV_U, 0, -math.inf)
    assert check(z=(3, -11.0), alpha=(0, math.nan))[:3] == (True, Z, 3)  # z before alpha
    assert check(alpha=(1, math.nan))[:3] == (True, ALPHA, 1)
    assert check(dv=(1, math.inf), x=(0, 5.0)) == (True, L.DV_DIST, 1, math.inf)  # d: finite only
    assert check(dyr=(0, math.nan))[:3] == (True, L.DV_REF, 0)
    assert check(x=(1, 12.0), dyr=(0, math.nan)) == (True, L.DV_STATE, 1, 12.0)


def test_a_plant_with_other_sizes_than_the_controller_is_refused():
    # The loop's arrays are sized by the controller; an analytic plant integrating a system
    # of other sizes would write past them (found by review, reachable through simulate()).
    from fadi_mj.runner import _prepare
    from fadi_mj.simulation import Loop, run_meta

    arm, num = load("arm_as_printed", ["horizon=0.001"]), load("numerical", ["horizon=0.001"])
    p, _, _ = _prepare(arm, "analytic")
    _, ctrl, meta = _prepare(num, None)
    with pytest.raises(ValueError, match="plant's system has 3 states and 1 inputs, the "
                                         "controller's 2 and 1"):
        Loop(p, ctrl, num.ref, run_meta(p, ctrl, num.horizon, num.dt, meta), 1e6, 16, "python")


def test_a_loop_refuses_a_shape_or_arrays_that_break_its_promises():
    # The module's constant shape against another controller's arrays, and two arrays of a
    # noalias loop that overlap, are the package's bugs: they stop the run before it steps.
    from fadi_mj.simulation import _check_distinct, _check_structure

    part = AdiPart(load("numerical").make_controller())
    _check_structure({"CSTART": (0,), "CLEN": (2,), "ZOFF": (0, 3, 5), "NX": 2}, part)
    with pytest.raises(RuntimeError, match=r"clen \(3,\) is not the controller's \(2,\)"):
        _check_structure({"CSTART": (0,), "CLEN": (3,)}, part)
    buf = np.zeros(10)
    _check_distinct((buf[:5], (buf[5:], np.zeros(0)), np.zeros(3)))
    with pytest.raises(RuntimeError, match="overlap in memory"):
        _check_distinct((buf[:6], (np.zeros(2), buf[5:])))


@needs_numba
@pytest.mark.slow  # 12 s of the quick run (a compiled and a Python run to divergence)
def test_divergence_is_reported_the_same_way_on_both_paths():
    sc = load("numerical", ["horizon=1.5", "controller.reading=virtual"])
    ref = run_scenario(sc, kernel="python")
    out = run_scenario(sc, kernel="compiled")
    assert ref.meta["status"] == out.meta["status"] == "diverged"
    assert out.meta["message"] == ref.meta["message"]
    assert "input u reached" in out.meta["message"] and "t = 0.74568 s" in out.meta["message"]
    assert out.t.shape == ref.t.shape == (74569, 1)


RUNTIME_EDGES = ["log(x1)", "sqrt(x1)", "exp(1000*x2)", "1/(x1 - x1)", "x2/(x1 - x1)",
                 "sign(x1) + abs(x2)", "asin(x2) + acos(x2)", "(x1)**0.5 + x2**3 - tan(t)",
                 "sinh(1000*x2) + cosh(x2)", "sin(1e308*x2*1e308)", "(-8)**(1/3) + 0**(-x2)"]


def _generated(texts):
    """The generated function of ``texts`` (as the loop's ``dist``), compiled and pure."""
    from fadi_mj.kernel import Functions, PlantCode, build
    from fadi_mj.plants.analytic import analytic_read

    exprs = [expr.parse(s, 2, "k") for s in texts]
    lm = build(None, PlantCode((analytic_read,), None), Functions(tuple(exprs), ()),
               with_loop=False)
    return lm.get("dist"), lm.get("dist", pure=True), lm.constants["cd"]


@needs_numba
def test_runtime_edges_agree_on_both_paths():
    # Domain and overflow edges evaluate alike compiled and not, with IEEE semantics: NaN for
    # log/sqrt/asin outside the domain, inf on overflow, +-inf or NaN for a division by zero.
    comp, pure_fn, c = _generated(RUNTIME_EDGES)
    from fadi_mj.expr_runtime import random_state

    def py(*args):
        with np.errstate(all="ignore"):  # as the loop runs it (kernel.Fallback)
            pure_fn(*args)

    rs = random_state(None)
    for x in ([-1.0, 0.5], [2.0, 3.0], [0.0, -2.0], [0.0, 0.0]):
        a, b = np.zeros(len(RUNTIME_EDGES)), np.zeros(len(RUNTIME_EDGES))
        comp(0.7, np.array(x), a, c, rs)
        py(0.7, np.array(x), b, c, rs)
        for i, text in enumerate(RUNTIME_EDGES):
            assert (np.isnan(a[i]) and np.isnan(b[i])) or a[i] == b[i], (text, x, a[i], b[i])
    out = np.zeros(len(RUNTIME_EDGES))
    py(0.7, np.array([-1.0, 3.0]), out, c, rs)
    assert math.isnan(out[0]) and math.isnan(out[1])  # log(-1), sqrt(-1)
    assert out[2] == math.inf and out[3] == out[4] == math.inf  # exp(3000), 1/0, 3/0
    py(0.7, np.array([0.0, 0.0]), out, c, rs)
    assert math.isnan(out[4])  # 0/0


def test_random_draws_are_pythons_on_both_paths():
    # randn() and rand() reproduce random.Random(seed).gauss(0, 1) and .random() exactly, so a
    # seed means the same noise whatever runs it (and whoever checks it with Python).
    from fadi_mj import expr_runtime as R

    for seed in (0, 7, 2**70 + 5):
        ref = random.Random(seed)
        want = [ref.gauss(0.0, 1.0) if i % 3 else ref.random() for i in range(2000)]
        for fn_n, fn_u in ((R.randn, R.rand), (pure(R.randn), pure(R.rand))):
            rs = R.random_state(seed)
            got = [fn_n(rs) if i % 3 else fn_u(rs) for i in range(2000)]
            assert got == want


USER_SYSTEM = '''
import math
from fadi_mj import PureFeedbackSystem


def make(constants):
    a = float(constants.get("a", 1.0))

    def f(i, x, s):
        if i == 0:
            return s
        return -a * math.sin(x[0]) + s
    return PureFeedbackSystem(2, f, (1, 1), 5.0, ("q", "w"), ("rad", "rad/s"))


def make_opaque(constants):
    table = {0: 1.0}  # a dict lookup inside f: numba cannot compile it

    def f(i, x, s):
        return s * table[0] - (x[0] if i == 1 else 0.0)
    return PureFeedbackSystem(2, f, (1, 1), 5.0, ("q", "w"), ("rad", "rad/s"))
'''


def _user_parts(tmp_path, fn):
    from fadi_mj.core import ControllerGains, FTDOBank, Reference, fadi_controller
    from fadi_mj.plants import AnalyticPlant

    (tmp_path / "usersys.py").write_text(textwrap.dedent(USER_SYSTEM))
    sys.path.insert(0, str(tmp_path))
    try:
        import importlib

        mod = importlib.import_module("usersys")
        sysm = getattr(mod, fn)({"a": 2.0})
    finally:
        sys.path.remove(str(tmp_path))
    d = [expr.parse("0.1", 2), expr.parse("0.2*sin(t)", 2)]
    ctrl = fadi_controller(sysm, ControllerGains((2.0, 3.0), 0.01, 0.1),
                           FTDOBank(2, [[5.0, 3.0, 2.0], [5.0, 2.0]], [1.0, 1.0], None), [0.0],
                           0.0)
    ref = Reference(lambda t: 0.5, lambda t: 0.0)
    return AnalyticPlant(sysm, d, [0.0, 0.0]), ctrl, ref


def _user_run(tmp_path, fn):
    from fadi_mj.simulation import simulate

    plant, ctrl, ref = _user_parts(tmp_path, fn)
    return simulate(plant, ctrl, ref, 0.05, 1e-4)


@needs_numba
def test_a_loop_knows_whether_it_runs_compiled_before_its_first_step(tmp_path):
    # The loop is compiled (or loaded) when it is built, not in its first chunk: a function
    # numba cannot compile is known before anything runs (before, Loop.compiled said True
    # until the first chunk), and in "compiled" mode it is an error then, naming the key and
    # not claiming the run went on uncompiled.
    from fadi_mj.simulation import Loop, run_meta

    plant, ctrl, ref = _user_parts(tmp_path, "make_opaque")
    meta = run_meta(plant, ctrl, 0.01, 1e-4, {})
    loop = Loop(plant, ctrl, ref, meta, 1e6, 1000)
    assert loop.compiled is False
    assert loop.note.startswith("a Python-defined function is not compilable by numba (")
    assert loop.note.endswith("; ran uncompiled")
    with pytest.raises(ValueError) as err:
        Loop(plant, ctrl, ref, meta, 1e6, 1000, "compiled")
    msg = str(err.value)
    assert msg.startswith('output.kernel = "compiled": the compiled kernel cannot run this '
                          "loop: a Python-defined function is not compilable by numba (")
    assert "ran uncompiled" not in msg and "\n" not in msg


@pytest.mark.slow  # its own loop module: a compile of 10-40 s
@needs_numba
def test_a_python_system_is_compiled_when_numba_can(tmp_path):
    res = _user_run(tmp_path, "make")
    assert res.meta["status"] == "ok"
    assert res.meta["kernel"] == "compiled" and res.meta["kernel_note"] == ""


@pytest.mark.slow  # its own loop module: a compile of 10-40 s
@needs_numba
def test_an_uncompilable_python_system_runs_uncompiled_and_says_why(tmp_path):
    res = _user_run(tmp_path, "make_opaque")
    assert res.meta["status"] == "ok"
    assert res.meta["kernel"] == "python"
    assert res.meta["kernel_note"].startswith("a Python-defined function is not compilable "
                                              "by numba (")


def test_without_numba_everything_runs_uncompiled(tmp_path):
    code = ("from fadi_mj.scenario import load; from fadi_mj.runner import run_scenario; "
            "r = run_scenario(load('numerical', ['horizon=0.002'])); "
            "import sys; print(r.meta['kernel'], '|', r.meta['kernel_note'], '|', "
            "'numba' in sys.modules)")
    env = {**os.environ, "FADI_MJ_DISABLE_NUMBA": "1", "FADI_MJ_CACHE_DIR": str(tmp_path)}
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       cwd=ROOT, timeout=300)
    assert p.returncode == 0, p.stderr
    kind, note, imported = [s.strip() for s in p.stdout.strip().split("|")]
    assert kind == "python" and note.startswith("numba is not available")
    assert imported == "False"


@pytest.mark.slow  # its own loop module: a compile of 10-40 s
@needs_numba
def test_a_second_process_loads_the_compiled_loops_from_disk(tmp_path):
    # The MuJoCo loop as much as the analytic one: nothing is compiled again in a new process
    # (numba's cache hits on the generated module's closed_loop).
    code = ("from fadi_mj.scenario import load; from fadi_mj.runner import _prepare, _loop; "
            "from fadi_mj.simulation import MemorySink; import sys; "
            "sc = load('arm_as_printed', ['horizon=0.01']); p, c, m = _prepare(sc, None); "
            "_loop(sc, p, c, [MemorySink()], m); "
            "mods = [v for k, v in sys.modules.items() if k.startswith('fadi_mj_loop_')]; "
            "print(sum(sum(mod.closed_loop.stats.cache_hits.values()) for mod in mods "
            "if hasattr(mod, 'closed_loop')))")
    env = {**os.environ, "FADI_MJ_CACHE_DIR": str(tmp_path)}
    runs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           env=env, cwd=ROOT, timeout=600) for _ in range(2)]
    for p in runs:
        assert p.returncode == 0, p.stderr
    assert runs[0].stdout.strip() == "0"  # compiled in the first process
    assert runs[1].stdout.strip() == "1"  # loaded from the cache in the second
