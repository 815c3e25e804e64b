"""The controllers' search spaces and the tune's scores (fadi_mj/controllers/space.py,
fadi_mj/studies/tune.py; docs/TUNING.md): what needs no Optuna, so the README's command runs
it (tests/test_tune.py runs the tunes, with the [tune] extra)."""

from __future__ import annotations

import sys

import pytest

import fadi_mj
from fadi_mj.controllers.space import space_of
from fadi_mj.studies import tune as T

ARM = "arm_as_printed"


def test_fadi_declares_its_gains_a_decade_either_side_with_eps_below_eps1():
    sp = space_of(fadi_mj.load(ARM))
    # the paper's ex. 2: k = (1, 3, 5), eps = 1/30, eps1 = 0.1, L = 30 per observer; eps is
    # sampled as its ratio to eps1, from a tenth of the paper's 1/3 up to 1/2, so that no
    # sample breaks 0 < eps < eps1 (eq. 31)
    assert sp.keys == ("controller.k[0]", "controller.k[1]", "controller.k[2]",
                       "controller.eps1", "controller.eps/controller.eps1", "observer.L[0]",
                       "observer.L[1]", "observer.L[2]")
    k1, ratio = sp.dims[1], sp.dims[4]
    assert (k1.lo, k1.hi) == pytest.approx((0.3, 30.0))
    assert k1.log and k1.unit == "1/s" and k1.default == 3.0
    assert (ratio.lo, ratio.hi, ratio.default) == pytest.approx((1 / 30, 0.5, 1 / 3))
    assert sp.broken(sp.defaults()) == []
    # a list key is written whole, its other entries the scenario's; eps = ratio x eps1
    got = sp.overrides({**sp.defaults(), "controller.k[1]": 4.0, "controller.eps1": 0.2,
                        "controller.eps/controller.eps1": 0.25})
    assert "controller.eps=0.05" in got and "controller.eps1=0.2" in got
    assert "controller.k=[1.0, 4.0, 5.0]" in got


def test_a_gain_fixed_by_set_leaves_the_space_and_the_constraint_reads_its_value():
    # eps1 fixed: the ratio then multiplies the set value
    st = T.setup(ARM, None, ["controller.eps1=0.2"])
    assert "controller.eps1" not in st.space.keys
    p = {**st.space.defaults(), "controller.eps/controller.eps1": 0.1}
    assert "controller.eps=0.020000000000000004" in st.space.overrides(p)
    # eps fixed: eps1 is tuned, and a sample below the set eps breaks eq. 31's order
    st = T.setup(ARM, None, ["controller.eps=0.05"])
    assert "controller.eps/controller.eps1" not in st.space.keys
    assert st.space.broken({"controller.eps1": 0.04}) == [
        "controller.eps < controller.eps1 (0 < eps << eps1, eq. 31)"]
    assert st.space.broken({"controller.eps1": 0.2}) == []


@pytest.mark.parametrize("kind,keys", [
    ("abb", ("controller.k[0]", "controller.k[1]", "controller.k[2]", "controller.eps")),
    ("ladrc", ("controller.omega_c", "controller.k_eso", "controller.b0[0]")),
    ("pid", ("controller.kp[0]", "controller.ki[0]", "controller.kd[0]")),
    ("sta", ("controller.omega_c", "controller.L[0]")),
])
def test_every_shipped_controller_declares_its_space_at_its_rules_gains(kind, keys):
    sc = fadi_mj.load(ARM, {"controller.kind": kind})
    sp = space_of(sc)
    assert sp.keys == keys
    # centred on what the scenario builds: the rule's gains where it gives none, so the
    # space's own centre reproduces the controller the scenario runs
    again = fadi_mj.load(ARM, [f"controller.kind=\"{kind}\"", *sp.overrides(sp.defaults())])
    assert space_of(again).defaults() == pytest.approx(sp.defaults(), rel=1e-12)


def test_narrowing_and_fixing_the_space_and_their_errors():
    st = T.setup(ARM, None, ["controller.k[2]=4.0"], ["controller.k[0]=0.5:5:log"])
    assert "controller.k[2]" not in st.space.keys  # fixed by --set
    d = st.space.dims[0]
    assert (d.key, d.lo, d.hi, d.log) == ("controller.k[0]", 0.5, 5.0, True)
    for space, words in [
        (["controller.nope=1:2"], "--space controller.nope: not a gain of this controller's "
                                  "space (its gains: controller.k[0], "),
        (["controller.eps1=0.2:0.1"], "--space controller.eps1: LO must be < HI, got "
                                      "0.2:0.1"),
        (["controller.eps1=0:0.1:log"], "--space controller.eps1: a log scale needs LO > 0 "
                                        "(the range 0:0.1 includes 0 or less)"),
        (["controller.eps1=0:0.1"], "--space controller.eps1: a log scale needs LO > 0"),
        (["controller.eps1"], "--space controller.eps1: expected NAME=LO:HI or "
                             "NAME=LO:HI:log|lin"),
        (["controller.eps1=1:2:cubic"], "the scale is log or lin, got 'cubic'"),
    ]:
        with pytest.raises(T.TuneError, match=None) as err:
            T.setup(ARM, None, (), space)
        assert words in str(err.value), str(err.value)
    with pytest.raises(T.TuneError, match="also fixed by --set"):
        T.setup(ARM, None, ["controller.eps1=0.2"], ["controller.eps1=0.01:0.1"])
    # a linear scale where the gain's own is log: 0 is then allowed
    st = T.setup(ARM, None, (), ["controller.eps1=0:0.5:lin"])
    assert [(d.lo, d.log) for d in st.space.dims if d.name == "controller.eps1"] == [(0, False)]
    with pytest.raises(T.TuneError, match=r"--objective rms: needs a horizon of at least 2 s "
                                          r"\(the scenario's is 1 s\)"):
        T.setup(ARM, None, ["horizon=1.0"])
    with pytest.raises(T.TuneError, match=r"--seed: must be within 0 .. 2\^32 - 1, got -1"):
        T.setup(ARM, objective=T.Objective(seed=-1))
    # a ratio stays within (0, 1); a scenario's own ratio above 1/2 stays inside its range
    with pytest.raises(T.TuneError, match=r"keeps 0 < ratio < 1 \(eq. 31\), got 0.1:1"):
        T.setup(ARM, None, (), ["controller.eps/controller.eps1=0.1:1"])
    st = T.setup(ARM, None, ["controller.eps1=0.05"])  # eps/eps1 = 2/3
    r = [d for d in st.space.dims if d.of is not None][0]
    assert r.lo < r.default < r.hi < 1 and r.hi == pytest.approx(5 / 6)


def test_the_score_and_its_penalties():
    obj = T.Objective(max_saturation=0.5, chattering_weight=0.01)
    ok = {"status": "ok", "rms_error": 0.04, "tracking": "held", "saturated_fraction": 0.1,
          "chattering": 10.0}
    assert obj.run_score(ok, 20.0) == pytest.approx(0.04 + 0.01 * 10.0)
    # a lost arm, and a saturated fraction 0.3 above the limit
    lost = dict(ok, rms_error=2.0, tracking="lost", saturated_fraction=0.8)
    assert obj.run_score(lost, 20.0) == pytest.approx(2.0 + 100.0 + 100.0 * 0.3 + 0.1)
    # diverged at 5 s of 20: 1000 (2 - 1/4); at its start 2000; never settled: the horizon
    assert obj.run_score({"status": "diverged", "t_end": 5.0}, 20.0) == 1750.0
    assert obj.run_score({"status": "invalid"}, 20.0) == 2000.0
    st = T.Objective(metric="settling_time")
    assert st.run_score(dict(ok, settling_time=None), 20.0) == 20.0
    # robust: the mean or the worst over the nominal run and the draws
    assert T.Objective(robust="mean").combine([1.0, 2.0, 6.0]) == 3.0
    assert T.Objective(robust="worst").combine([1.0, 2.0, 6.0]) == 6.0
    assert T.Objective().combine([1.0, 2.0, 6.0]) == 1.0
    # the same draws for every trial and controller, the held-out ones another stream
    a, b = T.Objective(robust="mean", samples=3), T.Objective(robust="worst", samples=3)
    assert a.draws() == b.draws() and a.draws()[0] == (1.0, 1.0) and len(a.draws()) == 4
    assert not set(a.holdout(3)) & set(a.draws())


def test_a_tune_without_optuna_says_what_to_install(monkeypatch, capsys):
    from fadi_mj import cli

    monkeypatch.setitem(sys.modules, "optuna", None)
    assert cli.main(["tune", ARM, "--trials", "2"]) == 2
    assert capsys.readouterr().err == ('fadi-mj: fadi-mj tune needs Optuna: pip install '
                                       '"fadi-mj[tune]"\n')
