"""Domains as rooms of their own; systems from the scenario file; code only when trusted."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import rerun.chunk as rrc

import tests.toy_domain as toy
from fadi_mj import cli, domains
from fadi_mj.runner import run_scenario, run_to_files
from fadi_mj.scenario import ScenarioError, load, scenario_dir
from tests.conftest import ROOT

SCENARIO_DIR = scenario_dir()


@pytest.fixture
def heater(tmp_path):
    f = tmp_path / "heater.toml"
    f.write_text(textwrap.dedent(toy.SCENARIO))
    return f


@pytest.mark.slow  # its own loop module: a compile of 10-40 s
def test_a_domain_from_the_tests_runs_everywhere(heater, tmp_path, capsys):
    # Registered by importing tests/toy_domain.py, nothing in the package touched: it runs,
    # records its own stream, compares, and sweeps in worker processes.
    assert "heater" in domains.names()
    sc = load(str(heater))
    assert sc.domain is toy.DOMAIN and sc.nominal.system.name == "heater"
    out = tmp_path / "run"
    info = run_to_files(sc, out)
    assert info["meta"]["status"] == "ok"
    s = json.loads((out / "summary.json").read_text())
    # FADI takes T from 20 to 25 and holds it against d = 0.5 sin t: over [2, 4] s the error
    # is 0.032 K RMS (measured), the Euler observer's lag on d; 0.1 K is 3x that and 2 % of
    # the 5 K step
    assert s["rms_error"] < 0.1
    traj = np.load(out / "trajectory.npz")
    # the domain's extra stream: b P with P = sat(u) applied
    np.testing.assert_allclose(traj["extra_heat"][:, 0], 2.0 * traj["u_applied"][:, 0])
    paths = {ch.entity_path for ch in rrc.RrdReader(str(out / "recording.rrd")).stream()}
    assert "/heater/heat_flow" in paths and "/states/x1/true" in paths
    assert cli.main(["compare", str(heater), "--out", str(tmp_path / "cmp"),
                     "--no-record"]) == 0
    cmp = json.loads((tmp_path / "cmp" / "comparison.json").read_text())
    assert set(cmp["runs"]) == {"run/analytic/fadi", "run/analytic/abb"}
    from fadi_mj.studies.sweep import Sweep, parse_grid, run_sweep

    res = run_sweep(Sweep(str(heater), [parse_grid("controller.k[0]=1,4")], sets=[
        "horizon=1"]), jobs=2)
    assert [r["status"] for r in res.rows] == ["ok", "ok"]
    capsys.readouterr()


def test_python_code_in_a_scenario_runs_only_when_trusted(cli, tmp_path):
    # The hole that was: `show` imported and called any module:function named in the file.
    pwned = tmp_path / "PWNED"
    evil = ["--set", "system.kind=subprocess:run", "--set",
            f'system.constants={{touch=1, "{pwned}"=2}}']
    for cmd in (["show", "numerical"], ["validate", "numerical"], ["run", "numerical"]):
        argv = cmd + evil if cmd[0] != "validate" else cmd
        if cmd[0] == "validate":  # validate takes files: write the evil scenario to one
            f = tmp_path / "evil.toml"
            f.write_text(textwrap.dedent(f'''
                extends = "numerical"
                [system]
                kind = "subprocess:run"
                constants = {{touch = 1, "{pwned}" = 2}}
                '''))
            argv = ["validate", str(f)]
        p = cli(*argv, "--out", str(tmp_path / "o")) if cmd[0] == "run" else cli(*argv)
        assert p.returncode == 2, (cmd, p.stderr)
        assert "only with --trust-code" in p.stderr and "Traceback" not in p.stderr
        assert not pwned.exists()
    with pytest.raises(ScenarioError, match="only with --trust-code"):
        load("numerical", {"system.kind": "os:getcwd"})


USER = '''
import math
from fadi_mj import PureFeedbackSystem


def pendulum(constants):
    g = float(constants.get("g", 9.8))

    def f(i, x, s):
        return s if i == 0 else -g * math.sin(x[0]) + s
    return PureFeedbackSystem(2, f, (1, 1), float(constants.get("M", 50.0)), ("q", "w"),
                              ("rad", "rad/s"), "tau", "N m")
'''


@pytest.mark.slow  # its own loop module: a compile of 10-40 s
def test_trusted_code_is_found_beside_the_scenario(cli, tmp_path):
    (tmp_path / "mypend.py").write_text(USER)
    f = tmp_path / "pend.toml"
    f.write_text(textwrap.dedent('''
        horizon = 0.5
        [system]
        kind = "mypend:pendulum"
        constants = { g = 9.8, M = 50.0 }
        [plant]
        dt = 1e-4
        [reference]
        y = "0.5"
        [disturbance]
        d = ["0", "0.3*sin(2*t)"]
        [initial]
        x = [0.0, 0.0]
        [controller]
        k = [2.0, 3.0]
        eps = 0.01
        eps1 = 0.1
        [observer]
        L = [1.0, 2.0]
        c = [[5.0, 3.0, 2.0], [5.0, 2.0]]
        '''))
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # not on the path
    p = subprocess.run([sys.executable, "-m", "fadi_mj.cli", "run", str(f), "--trust-code",
                        "--no-record", "--out", str(tmp_path / "o")], cwd=ROOT,
                       capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["status"] == "ok" and s["kernel"] == "compiled"
    p = cli("validate", str(f))
    assert p.returncode == 2 and "only with --trust-code" in p.stderr


ARM_AS_EXPRESSIONS = """
extends = "arm_as_printed"
[system]
kind = "expressions"
f = ["x2", "(-B*x2 - N*sin(x1) + x3)/D", "(-Km*x2 - H*x3 + u)/La"]
state_labels = ["theta", "omega", "current"]
state_units = ["rad", "rad/s", "A"]
input_label = "V"
input_unit = "V"
[plant]
kind = "analytic"
"""


def _printed_constants():
    sc = load("arm_as_printed")
    D, N, B, Km, H, La = sc.nominal.system.kernel.params
    return {"D": D, "N": N, "B": B, "Km": Km, "H": H, "La": La, "M": 10.0}


@pytest.mark.slow  # its own loop module: a compile of 10-40 s
def test_a_system_written_as_expressions_runs_like_the_built_in(tmp_path):
    # The printed arm written in the scenario file: the same operations in the same order as
    # the built-in kernel (fadi_mj/domains/arm/model.py), so the runs are bit-identical.
    f = tmp_path / "arm_expr.toml"
    f.write_text(ARM_AS_EXPRESSIONS)
    consts = _printed_constants()
    sets = {"horizon": 0.2, **{f"system.constants.{k}": v for k, v in consts.items()}}
    sc = load(str(f), sets)
    assert sc.nominal.system.sigma == (1, 1, 1)  # from the symbolic derivatives at x(0)
    a = run_scenario(sc)
    b = run_scenario(load("arm_as_printed", {"horizon": 0.2, "plant.kind": "analytic"}))
    assert a.meta["kernel"] == "compiled"
    for k in ("x", "u", "z", "alpha", "omega", "e"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)
    # plant.constants makes the true plant differ without another compilation
    c = load(str(f), {**sets, "plant.constants.D": 2 * consts["D"]})
    assert c.true.system.kernel.params != c.nominal.system.kernel.params
    assert c.true.system.kernel.functions() == c.nominal.system.kernel.functions()


@pytest.mark.parametrize("edit,message", [
    ({"system.f": ["x2", "(-B*x2 - N*sin(x1) + x3)/D", "(-Km*x2 - H*x3 + u*t)/La"]},
     "system.f[2]: the time 't' (a system's f_i do not read time"),
    ({"system.f": ["x3", "(-B*x2 - N*sin(x1) + x3)/D", "(-Km*x2 - H*x3 + u)/La"]},
     "system.f[0]: reads x3, but f_1 of a pure-feedback system may read x1..x2 only"),
    ({"system.f": ["x2", "u", "(-Km*x2 - H*x3 + u)/La"]}, "system.f[1]: the name 'u'"),
    ({"system.f": ["x2", "(-B*x2 - N*sin(x1) + x3)/D", "(-Km*x2 - H*x3 + 0*u)/La"]},
     "system.sigma: df_3/du is 0 at x(0), u(0)"),
    ({"system.constants.Q": 1.0}, "system.constants.Q: no f_i reads it"),
    ({"system.sigma": [1, 1]}, "system.sigma: expected 3 entries of +1 or -1"),
    ({"system.f": ["x2", "__import__('os')", "u"]}, "system.f[1]: the function '__import__'"),
])
def test_expression_systems_are_checked(tmp_path, edit, message):
    f = tmp_path / "arm_expr.toml"
    f.write_text(ARM_AS_EXPRESSIONS)
    sets = {f"system.constants.{k}": v for k, v in _printed_constants().items()}
    with pytest.raises(ScenarioError) as err:
        load(str(f), {**sets, **edit})
    assert message in str(err.value)


def test_version_and_keys_of_other_systems(cli):
    p = cli("--version")
    from fadi_mj import __version__

    assert p.returncode == 0 and p.stdout.strip() == f"fadi-mj {__version__}"
    p = cli("show", "numerical", "--set", "plant.mount=dynamic")
    assert p.returncode == 2
    assert p.stderr.strip() == "fadi-mj: plant.mount: applies to system.kind = arm only"


def test_show_writes_toml_that_loads_back_whatever_the_strings(cli, tmp_path):
    # A multi-line description, a quote, and a constant whose name needs quoting all survive
    # show -> file -> load (tomli-w escapes them).
    f = tmp_path / "odd.toml"
    f.write_text(textwrap.dedent('''
        extends = "arm_as_printed"
        description = """two
        lines with "quotes" and a tab\t"""
        '''))
    p = cli("show", str(f))
    assert p.returncode == 0, p.stderr
    g = tmp_path / "shown.toml"
    g.write_text(p.stdout)
    assert load(str(g)).description == 'two\nlines with "quotes" and a tab\t'
    assert "# constants used by the true plant: J = 0.171" in p.stdout


def test_docstrings_cite_only_what_the_repository_holds():
    # ALGORITHM.md is the project's own docs/ALGORITHM.md; nothing cites a file outside.
    assert (ROOT / "docs" / "ALGORITHM.md").is_file()
    for path in (ROOT / "fadi_mj").rglob("*.py"):
        text = path.read_text()
        for i, line in enumerate(text.splitlines()):
            if "ALGORITHM.md" in line:
                assert "docs/ALGORITHM.md" in line, f"{path}:{i + 1}: {line.strip()}"
            assert "shared/" not in line, f"{path}:{i + 1}"


def test_show_prints_each_constant_with_its_unit(capsys):
    # issue 27: show printed the constants without units. Each domain declares them once, on
    # its dataclass (domains.params.constant); derived coefficients with their own.
    from fadi_mj.cli import main

    assert main(["show", "arm_as_printed"]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("# constants used by the true"))
    assert "J = 0.171159 [kg m^2]" in line and "B0 = 0.01625 [N m s/rad]" in line
    assert "D = 0.245646 [A s^2], N = 1.94783 [A], B = 0.0180556 [A s]" in line
    assert main(["show", "numerical"]) == 0  # eq. (46) is dimensionless
    assert "gamma1 = 2.5 [-], gamma2 = 1.6 [-], M = 10 [-]" in capsys.readouterr().out


def test_every_constant_of_a_domain_declares_a_unit():
    import dataclasses

    from fadi_mj.domains.arm.model import ArmParameters
    from fadi_mj.domains.numerical.model import NumericalParameters
    from fadi_mj.domains.params import units_of
    from fadi_mj.domains.two_link.model import TwoLinkParameters

    for cls in (ArmParameters, NumericalParameters, TwoLinkParameters):
        assert list(units_of(cls)) == [f.name for f in dataclasses.fields(cls)], cls
    assert units_of(TwoLinkParameters)["l1"] == "m"  # once lost: "l1, l2, lc1, lc2 [m]"
