"""A controller defined in the tests (tests/toy_controller.py) runs through the package's
contract (fadi_mj.parts) as FADI does: compiled and not, from Python, recorded, in the API
result, swept, and as a user's code with --trust-code. Nothing of the package was touched to
add it: its kernels, its part, its scenario section and these tests are the whole of it."""

from __future__ import annotations

import json
import shutil
import textwrap

import numpy as np
import pytest
import rerun.chunk as rrc

import fadi_mj
import tests.toy_controller as toy  # registers the kind "pi"
import tests.toy_domain  # noqa: F401  (registers the heater)
from fadi_mj.core.jit import available
from fadi_mj.runner import run_scenario
from fadi_mj.scenario import ScenarioError, load


@pytest.fixture
def heater_pi(tmp_path):
    f = tmp_path / "heater_pi.toml"
    f.write_text(textwrap.dedent(toy.SCENARIO))
    return f


def test_the_scenario_section_is_the_controllers_own(heater_pi):
    sc = load(str(heater_pi))
    assert sc.controller.kind == "pi" and (sc.controller.kp, sc.controller.ki) == (4.0, 8.0)
    assert sc.observer is None  # the FTDOs are FADI's
    with pytest.raises(ScenarioError, match=r"controller\.kp: missing \(required; "
                                            r"Proportional gain k_p\.\)"):
        _load_without(heater_pi, "kp")
    with pytest.raises(ScenarioError, match=r"controller\.eps: unknown key"):
        load(str(heater_pi), {"controller.eps": 0.01})
    with pytest.raises(ScenarioError, match=r"controller\.ki: must be >= 0, got -1"):
        load(str(heater_pi), {"controller.ki": -1.0})
    with pytest.raises(ScenarioError, match="observer: the FTDOs are FADI's"):
        load(str(heater_pi), {"observer.L": [1.0]})
    # the registered kinds listed in import order, the baselines among them
    with pytest.raises(ScenarioError, match=r"controller\.kind: 'pii' is not one of fadi, "
                                            r"abb \(did you mean 'pi'\?\), nor a registered "
                                            r"kind \([a-z, ]*\bpi\b"):
        load(str(heater_pi), {"controller.kind": "pii"})


def _load_without(path, name):
    other = path.with_name(f"without_{name}.toml")
    other.write_text(path.read_text().replace(f"\n{name} = ", f"\n# {name} = "))
    return load(str(other))


def test_it_holds_the_heater_and_records_its_own_blocks(heater_pi):
    # The PI takes T from 20 to 25 K and holds it against d = 0.5 sin t. Uncompiled here (the
    # compiled loop is the slow test below, the same functions).
    res = run_scenario(load(str(heater_pi)), kernel="python")
    assert res.meta["status"] == "ok" and res.meta["controller"] == "pi"
    assert set(res.controller) == {"error", "integral"}
    late = res.time >= 2.0
    rms = np.sqrt(np.mean(res.error[late, 0] ** 2))
    # measured: 0.035 K RMS over [2, 4] s (the PI's lag on the 0.5 K/s sine); 0.1 K is 3x
    # that and 2 % of the 5 K step
    assert rms < 0.1, rms
    np.testing.assert_array_equal(res.error[:, 0], res.y_ref[:, 0] - res.x_meas[:, 0])
    assert res.labels()["integral"] == ["I"] and res.units()["integral"] == ["K s"]
    v = 4.0 * res.error[:, 0] + 8.0 * res.integral[:, 0]
    np.testing.assert_array_equal(res.u[:, 0], v)
    np.testing.assert_array_equal(res.u_applied[:, 0], np.clip(v, -30.0, 30.0))
    assert np.isnan(res.d_hat).all()  # no observers: no estimates


def test_its_integral_settles_where_it_cancels_the_loss(heater_pi):
    # Without d, at rest the integral alone supplies the heat the heater loses:
    # b k_i I = a (y_r - T_amb), I = 0.5 * 5 / (2 * 8) = 0.15625 K s. The linear loop's
    # poles are the roots of s^2 + (a + b k_p) s + b k_i = s^2 + 8.5 s + 16 (-2.8 and -5.7
    # 1/s) and v = 20 W never saturates: after 4 s the error of I is below 1e-4 relative
    # (e^(-2.8 * 4) ~ 1.4e-5, times the 5 K step's weight); Euler at 1e-3 s adds O(dt).
    res = run_scenario(load(str(heater_pi), {"disturbance.d": ["0"]}), kernel="python")
    assert res.integral[-1, 0] == pytest.approx(0.15625, rel=1e-3)
    assert abs(res.error[-1, 0]) < 1e-3


@pytest.mark.skipif(not available(), reason="numba not installed")
@pytest.mark.slow  # its own loop module: a compile of about 10 s on 2 cores
def test_compiled_equals_python_and_the_stepper_steps_it_as_the_loop(heater_pi):
    sc = load(str(heater_pi), {"horizon": 0.5})
    comp, py = run_scenario(sc, kernel="compiled"), run_scenario(sc, kernel="python")
    assert comp.meta["kernel"] == "compiled"
    for name, arr in py.arrays().items():
        np.testing.assert_array_equal(comp.arrays()[name], arr, err_msg=name)
    # The Python-level step runs the loop's own ctrl_sample and ctrl_advance: the same u
    # for the same measurements, to the bit.
    from fadi_mj.stepper import ControllerStepper

    step = ControllerStepper(sc.make_controller())
    for j in range(200):
        step.evaluate(py.x_meas[j], py.y_ref[j], py.dy_ref[j])
        assert step.CS.u[0] == py.u[j, 0] and step.applied[0] == py.u_applied[j, 0], j
        step.advance(sc.dt)


def test_the_recording_and_the_files_hold_its_streams(heater_pi, tmp_path):
    from fadi_mj.runner import run_to_files

    out = tmp_path / "run"
    info = run_to_files(load(str(heater_pi), {"horizon": 0.5, "output.kernel": "python"}),
                        out)
    assert info["meta"]["status"] == "ok"
    traj = np.load(out / "trajectory.npz")
    assert traj["integral"].shape == (501, 1) and traj["error"].shape == (501, 1)
    meta = json.loads(str(traj["meta"]))
    assert meta["controller_blocks"]["integral"]["units"] == ["K s"]
    back = fadi_mj.load_result(out)  # the API reads the part's blocks back
    np.testing.assert_array_equal(back.integral, traj["integral"])
    assert back.units()["integral"] == ["K s"]
    paths = {ch.entity_path for ch in rrc.RrdReader(str(out / "recording.rrd")).stream()}
    assert {"/controller/e", "/controller/I", "/states/x1/true", "/input/P/raw"} <= paths
    assert not any(p.startswith("/controller/alpha") for p in paths)


def test_a_divergence_names_its_own_state(heater_pi):
    # A part's checked state beyond the bound stops the run at that row, and the message
    # names the part's block in its own words: here an integral started at 2e6 K s (k_i = 0,
    # so that u stays small and the integral is the first to break the 1e6 bound).
    from fadi_mj.simulation import MemorySink, run_loop

    sc = load(str(heater_pi), {"controller.ki": 0.0})
    ctrl = toy.PIController(sc.nominal.system, 4.0, 0.0, integral0=2e6)
    mem = MemorySink()
    meta = run_loop(sc.make_plant(), ctrl, sc.ref, 0.1, sc.dt, [mem], kernel_mode="python")
    assert meta["status"] == "diverged" and mem.result().t.shape[0] == 1
    assert meta["message"] == "integral state I reached 2e+06 at t = 0 s"


def test_it_is_swept(heater_pi):
    from fadi_mj.studies.sweep import Sweep, parse_grid, run_sweep

    res = run_sweep(Sweep(str(heater_pi), [parse_grid("controller.kp=1,4")],
                          sets=["horizon=1", "output.kernel=python"]), jobs=1)
    assert [r["status"] for r in res.rows] == ["ok", "ok"]
    # the larger k_p tracks closer at the end of the run (the rows keep the point's own
    # metrics, the PI's as FADI's)
    errs = [r["abs_error_end"] for r in res.rows]
    assert errs[1] < errs[0], errs


#: The heater again, as expressions (the CLI's process knows no test domain), under the user's
#: own controller: this very PI, in a module beside the file.
USER_SCENARIO = """
description = "The heater under a PI of the user's own"
horizon = 0.2
[system]
kind = "expressions"
f = ["-a*(x1 - T_amb) + b*u"]
constants = { a = 0.5, b = 2.0, T_amb = 20.0, M = 30.0 }
state_labels = ["T"]
state_units = ["K"]
input_label = "P"
input_unit = "W"
[plant]
kind = "analytic"
dt = 1e-3
[reference]
y = "25"
[disturbance]
d = ["0"]
[initial]
x = [20.0]
[controller]
kind = "my_pi:KIND"
kp = 4.0
ki = 8.0
[output]
kernel = "python"
"""


def test_a_users_controller_runs_only_with_trust_code(tmp_path, cli):
    shutil.copy(toy.__file__, tmp_path / "my_pi.py")
    f = tmp_path / "user.toml"
    f.write_text(textwrap.dedent(USER_SCENARIO))
    p = cli("run", str(f), "--out", str(tmp_path / "no"))
    assert p.returncode == 2
    assert "controller.kind: 'my_pi:KIND' names Python code to run" in p.stderr
    assert not (tmp_path / "no").exists()
    p = cli("run", str(f), "--trust-code", "--out", str(tmp_path / "yes"))
    assert p.returncode == 0, p.stderr
    assert "controller my_pi:KIND |" in p.stdout
    traj = np.load(tmp_path / "yes" / "trajectory.npz")
    # 0.2 s of the step: v = 20 W at t = 0 (k_p e, e = 5 K), and I = sum of e dt so far
    assert traj["u"][0, 0] == 20.0 and traj["integral"].shape == (201, 1)
    np.testing.assert_allclose(traj["integral"][1:, 0], np.cumsum(traj["error"][:-1, 0]) * 1e-3,
                               rtol=1e-12)


def _user_folder(folder, factor=1.0):
    """A folder with the user scenario and its my_pi.py (k_p scaled by ``factor``)."""
    folder.mkdir()
    text = open(toy.__file__).read()
    if factor != 1.0:
        text = text.replace("return PIController(nominal.system, c.kp, c.ki,",
                            f"return PIController(nominal.system, {factor} * c.kp, c.ki,")
    (folder / "my_pi.py").write_text(text)
    (folder / "user.toml").write_text(textwrap.dedent(USER_SCENARIO))
    return folder / "user.toml"


def test_a_users_module_is_the_one_beside_its_own_file(tmp_path):
    # Two scenarios naming my_pi:KIND in two folders: each keeps its own module's kind, built
    # once from its own file (found by review: a later load replaced the earlier's).
    from fadi_mj import controllers

    a = load(str(_user_folder(tmp_path / "a")), trust_code=True)
    b = load(str(_user_folder(tmp_path / "b", factor=100.0)), trust_code=True)
    assert a.make_controller().params.kp == 4.0 and b.make_controller().params.kp == 400.0
    # a module found beside a file is not shipped to sweep workers by name (they could not
    # import it): a worker resolves it from the scenario, as this process did
    assert "my_pi" not in controllers.modules()
    with pytest.raises(ScenarioError, match="names Python code to run"):
        load(str(tmp_path / "a" / "user.toml"))


def test_a_users_controller_is_swept_with_trust(tmp_path):
    from fadi_mj.studies.sweep import Sweep, parse_grid, run_sweep

    f = _user_folder(tmp_path / "u")
    res = run_sweep(Sweep(str(f), [parse_grid("controller.kp=2,4")], trust_code=True), jobs=1)
    assert [r["status"] for r in res.rows] == ["ok", "ok"]


def test_a_block_may_not_take_a_name_of_the_result(heater_pi):
    from fadi_mj.parts import Block
    from fadi_mj.simulation import MemorySink, run_loop

    sc = load(str(heater_pi))

    class Clash(toy.PIController):
        def blocks(self):
            return (Block("u", ("e",), ("K",)), Block("integral", ("I",), ("K s",)))

    with pytest.raises(ValueError, match="controller block 'u': the name is taken"):
        run_loop(sc.make_plant(), Clash(sc.nominal.system, 4.0, 8.0), sc.ref, 0.01, sc.dt,
                 [MemorySink()], kernel_mode="python")


def test_compare_says_why_it_does_not_switch_another_kind(heater_pi):
    from fadi_mj.studies.compare import compare

    with pytest.raises(ValueError, match="this scenario's is 'pi''s"):
        compare(load(str(heater_pi)))


def test_a_kind_that_builds_no_part_is_one_line(tmp_path, cli):
    # A user's build that returns something else, or raises, ends before anything runs, in
    # one line naming the kind (exit 2), not a traceback.
    f = _user_folder(tmp_path / "bad")
    mod = f.parent / "my_pi.py"
    mod.write_text(mod.read_text().replace(
        "return PIController(nominal.system, c.kp, c.ki, applied=c.applied)", "return 42"))
    p = cli("run", str(f), "--trust-code", "--out", str(tmp_path / "o"))
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == [
        "fadi-mj: controller.kind: 'my_pi:KIND' could not build its controller (TypeError: "
        "int is not a controller of the closed loop: it lacks name, system, updated, "
        "loop_code, loop_args, blocks, meta (fadi_mj.parts.ControllerPart))"]
