"""Scenario files: every shipped one validates and runs; every validation error is one line."""

from __future__ import annotations

import textwrap

import pytest

from fadi_mj.results import summary_metrics
from fadi_mj.runner import run_scenario
from fadi_mj.scenario import builtin_names, check, load, load_raw, scenario_dir, to_toml

SCENARIO_DIR = scenario_dir()

SHIPPED = builtin_names()
PAPER_CASES = {"numerical", "numerical_noise", "arm_as_printed", "arm_dawson"}


def test_the_papers_cases_and_the_next_ones_ship():
    assert PAPER_CASES <= set(SHIPPED)
    assert {"arm_no_disturbance", "arm_heavy_payload", "arm_low_voltage"} <= set(SHIPPED)


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_scenario_runs(name):
    # A short horizon (200 steps) proves the file builds a plant and controller that run; the
    # outcome stays finite. Uncompiled: the compiled loops are the goldens' (test_numerics),
    # and each scenario's own would cost a compile (5-40 s) for 200 steps.
    sc = load(name, [f"horizon={200 * load(name).dt:g}"])
    res = run_scenario(sc, kernel="python")
    s = summary_metrics(res)
    assert s["status"] == "ok" and s["bounded"]
    assert res.t.shape[0] == 201
    assert sc.description


def test_builtin_names_and_files_are_the_same(tmp_path):
    assert load("arm_dawson").table() == load(str(SCENARIO_DIR / "arm_dawson.toml")).table()


def test_a_copied_file_with_new_d3_and_k3_runs(tmp_path):
    # The "done" criterion of the scenario issue: copy arm_as_printed, change d_3 and k_3, run.
    text = (SCENARIO_DIR / "arm_as_printed.toml").read_text()
    text = text.replace('"0.5*cos(35*t)"', '"0.2*sin(10*t)"').replace("k = [1.0, 3.0, 5.0]",
                                                                      "k = [1.0, 3.0, 8.0]")
    f = tmp_path / "mine.toml"
    f.write_text(text)
    sc = load(str(f), ["horizon=0.05"])
    assert sc.controller.k == (1.0, 3.0, 8.0)
    assert sc.disturbance.d[2] == "0.2*sin(10*t)"
    assert sc.name == "mine"
    # uncompiled: a new d_3 is a new loop module (a compile of 10-20 s for 500 steps)
    assert run_scenario(sc, kernel="python").meta["status"] == "ok"


def test_overrides():
    sc = load("numerical", ["controller.eps=0.002", "horizon=5", "controller.kind=abb",
                            "system.constants.M=7"])
    assert sc.controller.eps == 0.002
    assert sc.horizon == 5.0
    assert sc.controller.kind == "abb"
    assert sc.nominal.system.M == 7.0


@pytest.mark.parametrize("name", SHIPPED)
def test_show_round_trips(name, tmp_path):
    data = load(name).table()
    f = tmp_path / "shown.toml"
    f.write_text(to_toml(data))
    again = load(str(f)).table()
    assert again == data


BASE = """
horizon = 1.0
[system]
kind = "numerical"
[plant]
dt = 1e-5
[reference]
y = "0"
[disturbance]
d = ["0", "0"]
[initial]
x = [1.0, 0.0]
[controller]
k = [2.0, 3.0]
eps = 0.001
eps1 = 0.01
[observer]
L = [15.0, 15.0]
c = [[10.0, 4.0, 4.0], [10.0, 2.0]]
"""

BAD = [
    ("[plant]\ndt = 1e-5\nspeed = 3", "plant.speed: unknown key"),
    ("[plant]\ndt = '1e-5'", "plant.dt: expected a number, got a string ('1e-5')"),
    ("[plant]\ndt = 0.0", "plant.dt: must be > 0 s, got 0"),
    ("[plant]\ndt = -1e-5", "plant.dt: must be > 0 s"),
    ("horizon = 0.0", "horizon: must be > 0 s, got 0"),
    ("horizon = -2", "horizon: must be > 0 s"),
    ("horizon = nan", "horizon: must be finite, got nan"),
    ("horizon = inf", "horizon: must be finite, got inf"),
    ("horizon = 1e9", "horizon/plant.dt: 1e+14 samples exceed the limit"),
    ("[controller]\nk = [2.0, 3.0, 4.0]\neps = 0.001\neps1 = 0.01",
     "controller.k: expected 2 entries (one gain per channel), got 3"),
    ("[controller]\nk = [2.0, 3.0]\neps = 0.01\neps1 = 0.01",
     "controller.eps: must be < eps1 (condition 31"),
    ("[controller]\nk = [2.0, 3.0]\neps = 0.02\neps1 = 0.01", "got eps = 0.02 >= eps1 = 0.01"),
    ("[controller]\nk = [2.0, -3.0]\neps = 0.001\neps1 = 0.01",
     "controller.k[1]: must be finite and > 0"),
    ("[controller]\nk = [2.0, 3.0]\neps = 0.001\neps1 = 0.01\nreading = 'maybe'",
     "controller.reading: 'maybe' is not one of measured, virtual"),
    ("[system]\nkind = 'numerical'\nconstants = { M = 0.0 }",
     "system.constants.M: saturation level must be finite and > 0, got 0"),
    ("[system]\nkind = 'numerical'\nconstants = { M = -1.0 }", "system.constants.M: saturation"),
    ("[system]\nkind = 'numerical'\nconstants = { gamma9 = 1.0 }",
     "system.constants.gamma9: unknown constant"),
    ("[system]\nkind = 'rocket'", "system.kind: unknown system 'rocket'"),
    ("[system]\nkind = 'no_such_module_xyz:make'",
     "system.kind: 'no_such_module_xyz:make' names Python code to run; a scenario file is data "
     "that may come from anyone, so fadi-mj runs code named in one only with --trust-code"),
    ("[observer]\nL = [15.0, 15.0]\nc = [[10.0, 4.0], [10.0, 2.0]]",
     "observer.c[0]: expected 3 entries (c_0..c_2 for an order-2 observer), got 2"),
    ("[observer]\nL = [15.0]\nc = [[10.0, 4.0, 4.0], [10.0, 2.0]]",
     "observer.L: expected 2 entries"),
    ("[disturbance]\nd = ['0', 'os.system(1)']", "disturbance.d[1]: calling anything but"),
    ("[disturbance]\nd = ['0']", "disturbance.d: expected 2 entries (d_1..d_n), got 1"),
    ("[reference]\ny = 'x1'", "reference.y: the state 'x1'"),
    ("[initial]\nx = [1.0]", "initial.x: expected 2 entries"),
    ("[initial]\nx = [1.0, true]", "initial.x[1]: expected a number, got a boolean"),
    ("[rocket]\nthrust = 1", "rocket: unknown table"),
    ("[plant]\ndt = 1e-5\nkind = 'mujoco'",
     "plant.kind: 'mujoco' is not available for system 'numerical' (it runs on analytic)"),
    ("[plant]\ndt = 1e-5\nmodel = 'nope.xml'", "plant.model: applies to system.kind = arm only"),
    ("[system]\nkind = 'numerical'\nset = 'as_printed'",
     "system.set: applies to system.kind = arm only"),
]


def _write(tmp_path, override):
    raw = load_raw_text(BASE)
    extra = load_raw_text(override)
    for k, v in extra.items():
        if isinstance(v, dict):
            raw.setdefault(k, {}).update(v)
        else:
            raw[k] = v
    f = tmp_path / "bad.toml"
    f.write_text(to_toml(raw))
    return f


def load_raw_text(text):
    import tomllib

    return tomllib.loads(textwrap.dedent(text))


def test_base_of_the_error_cases_is_valid(tmp_path):
    assert load(str(_write(tmp_path, ""))).n == 2


@pytest.mark.parametrize("override,message", BAD, ids=[m.split(":")[0] + str(i)
                                                        for i, (_, m) in enumerate(BAD)])
def test_validation_errors_name_the_key(cli, tmp_path, override, message):
    f = _write(tmp_path, override)
    p = cli("validate", str(f))
    assert p.returncode == 2, p.stdout + p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr
    assert message in lines[0]


def test_missing_key(cli, tmp_path):
    raw = load_raw_text(BASE)
    del raw["controller"]["eps"]
    f = tmp_path / "m.toml"
    f.write_text(to_toml(raw))
    p = cli("run", str(f), "--out", str(tmp_path / "o"))
    assert p.returncode == 2
    assert p.stderr.strip() == "fadi-mj: controller.eps: missing (required; Fast time scale " \
                               "eps (eq. 16).)"
    assert not (tmp_path / "o").exists()


def test_toml_syntax_error_gives_line_and_column(cli, tmp_path):
    f = tmp_path / "s.toml"
    f.write_text("horizon = 1\n[plant\ndt = 1\n")
    p = cli("validate", str(f))
    assert p.returncode == 2
    assert "TOML syntax error" in p.stderr and "line 2" in p.stderr and "column" in p.stderr


def test_non_utf8_and_missing_files(cli, tmp_path):
    f = tmp_path / "b.toml"
    f.write_bytes(b"horizon = 1\n# \xff\xfe\n")
    p = cli("validate", str(f), str(tmp_path / "none.toml"))
    assert p.returncode == 2
    err = p.stderr.strip().splitlines()
    assert "not UTF-8 text" in err[0] and "no such file" in err[1]


def test_a_broken_model_file_passes_mujocos_message(cli, tmp_path):
    (tmp_path / "broken.xml").write_text("<mujoco><worldbody><body name='x'>")
    text = (SCENARIO_DIR / "arm_as_printed.toml").read_text().replace(
        'mount = "kinematic"', 'mount = "kinematic"\nmodel = "broken.xml"')
    f = tmp_path / "arm.toml"
    f.write_text(text)
    p = cli("run", str(f), "--set", "horizon=0.01", "--out", str(tmp_path / "o"))
    assert p.returncode == 2, p.stderr
    assert "broken.xml" in p.stderr and "XML" in p.stderr and "Traceback" not in p.stderr


def test_check_fills_defaults():
    spec, domain = check(load_raw("numerical"))
    assert spec.controller.reading == "measured" and domain.name == "numerical"
    assert spec.initial.alpha == () and spec.noise.n == ()
    assert spec.output.divergence_bound == 1e6


def test_cli_list_show_and_help(cli):
    p = cli("list")
    assert p.returncode == 0
    for name in SHIPPED:
        assert name in p.stdout
    sweeps = p.stdout.split("sweeps (fadi-mj sweep NAME):")[1]
    assert "antiwindup" in sweeps and "omega vs clamp" in sweeps
    p = cli("show", "numerical_noise", "--set", "horizon=3")
    assert p.returncode == 0 and "horizon = 3.0" in p.stdout and "[noise]" in p.stdout
    p = cli("run", "--help")
    assert p.returncode == 0
    for opt in ("--controller", "--plant", "--inversion", "--set", "--out", "--overwrite"):
        assert opt in p.stdout
    assert "130" in p.stdout and "diverged" in p.stdout


def test_readme_documents_every_key():
    # The README's table sits between the keys:start/keys:end markers; regenerate it with
    # `fadi-mj keys --update README.md` when SCHEMA changes.
    from fadi_mj.scenario import schema_table
    from tests.conftest import ROOT

    text = (ROOT / "README.md").read_text()
    table = text.split("<!-- keys:start -->\n")[1].split("\n<!-- keys:end -->")[0]
    assert table == schema_table()


def test_expression_outside_its_domain_stops_the_run_with_a_message(cli, tmp_path):
    # log of a negative number at run time: NaN, caught at once as a divergence (exit 3) that
    # names the disturbance; no traceback, the one sample computed is kept.
    out = tmp_path / "d"
    p = cli("run", "numerical", "--set", "horizon=0.01", "--set",
            'disturbance.d=["log(x1 - 100)", "0"]', "--set", "output.kernel=python",
            "--no-record", "--out", str(out))  # uncompiled: its own expression shape
    assert p.returncode == 3, p.stderr
    assert "disturbance d1 is nan at t = 0 s" in p.stderr and "Traceback" not in p.stderr
    assert (out / "trajectory.npz").exists()


def test_list_json_has_the_scenarios_and_the_sweeps(capsys):
    # `list --json` omitted the sweeps that `list` prints
    import json

    from fadi_mj import cli

    assert cli.main(["list", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert set(listed) == {"scenarios", "sweeps"}
    assert "arm_as_printed" in listed["scenarios"] and "antiwindup" in listed["sweeps"]
    assert all(isinstance(v, str) and v for v in listed["sweeps"].values())
