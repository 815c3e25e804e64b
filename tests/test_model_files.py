"""Bring your own MJCF: the user's model is the true plant, and a model that lacks what the
plant needs is refused in one line."""

from __future__ import annotations

import re
import textwrap

import numpy as np
import pytest

from fadi_mj.domains.arm.mujoco_plant import MODEL_PATH
from fadi_mj.runner import run_scenario
from fadi_mj.scenario import ScenarioError, load


def _model(tmp_path, **edits):
    """A copy of the shipped model with the payload's mass (and inertia) replaced."""
    text = MODEL_PATH.read_text()
    if "payload_mass" in edits:
        text = re.sub(r'(<inertial pos="0 0 0" mass=")0\.434(" diaginertia=")[^"]+"',
                      rf'\g<1>{edits["payload_mass"]}\g<2>1e-3 1e-3 1e-3"', text)
    if edits.get("drop_payload"):
        text = text.replace('<body name="payload"', '<body name="load"')
    path = tmp_path / "my_arm.xml"
    path.write_text(text)
    return path


def _scenario(tmp_path, model):
    f = tmp_path / "mine.toml"
    f.write_text(textwrap.dedent(f'''
        extends = "arm_dawson"
        [plant]
        model = "{model.name}"
        '''))
    return f


@pytest.mark.slow  # its own loop module: a compile of 10-40 s
def test_the_users_model_is_the_true_plant(tmp_path, cli):
    # A copy of the shipped model with a 5 kg payload: its masses are read, not overwritten
    # by the constants table (they were before: the trajectory came out bit-identical).
    f = _scenario(tmp_path, _model(tmp_path, payload_mass=5.0))
    sc = load(str(f), {"horizon": 0.3})
    assert sc.true.params.M0 == 5.0 and sc.nominal.params.M0 == 0.434
    D, N = sc.true.system.kernel.params[:2]
    # D K_tau = J + m L0^2/3 + M0 L0^2 + the sphere's own 1e-3: the compiled model's inertia
    want = (1.625e-3 + 1.0 * 0.305**2 / 3 + 5.0 * 0.305**2 + 1e-3) / 0.9
    assert D == pytest.approx(want, rel=1e-9)
    assert N == pytest.approx((0.5 * 1.0 + 5.0) * 0.305 * 9.8 / 0.9, rel=1e-9)
    mine = run_scenario(sc)
    shipped = run_scenario(load("arm_dawson", {"horizon": 0.3}))
    assert np.abs(mine.x[:, 0] - shipped.x[:, 0]).max() > 0.05  # a heavier arm moves less
    # the analytic plant of the same scenario is the same true arm: within the plants' usual
    # 1e-4 rad of each other (tests/test_arm_closed_loop.py)
    analytic = run_scenario(sc, "analytic")
    assert np.abs(analytic.x[:, 0] - mine.x[:, 0]).max() < 1e-3
    p = cli("show", str(f))
    assert p.returncode == 0 and "M0 = 5" in p.stdout.split("true plant:")[1]


def test_plant_constants_override_the_users_model(tmp_path):
    f = _scenario(tmp_path, _model(tmp_path, payload_mass=5.0))
    sc = load(str(f), {"plant.constants.M0": 2.0})
    assert sc.true.params.M0 == 2.0


def test_a_model_without_what_the_plant_needs_is_one_line(tmp_path, cli):
    f = _scenario(tmp_path, _model(tmp_path, drop_payload=True))
    p = cli("validate", str(f))
    assert p.returncode == 2
    line = p.stderr.strip()
    assert "\n" not in line and "Traceback" not in line
    assert "plant.model:" in line and "no body named 'payload'" in line
    assert "the plant needs bodies 'mount' (a mocap body), 'link' and 'payload'" in line
    with pytest.raises(ScenarioError, match="no body named 'payload'"):
        load(str(f))


def test_another_mocap_body_before_the_mount_turns_nothing_else(tmp_path):
    # N4: the loop turned mocap body 0 whatever the model: a marker declared before the mount
    # was turned instead (RMS 10.85 rad against 0.758). The mount's own mocap index is used.
    text = MODEL_PATH.read_text()
    marker = ('<body name="marker" mocap="true" pos="1 0 0"><geom name="marker_geom" '
              'type="sphere" size="0.01" contype="0" conaffinity="0" mass="0"/></body>\n')
    i = text.index('<body name="mount"')
    (tmp_path / "marker.xml").write_text(text[:i] + marker + text[i:])
    (tmp_path / "plain.xml").write_text(text)
    runs = [run_scenario(load("arm_as_printed", {"horizon": 0.05, "plant.kind": "mujoco",
                                                 "plant.model": str(tmp_path / f)}),
                         kernel="python") for f in ("marker.xml", "plain.xml")]
    assert np.array_equal(runs[0].x, runs[1].x)
    assert np.array_equal(runs[0].extras["pose"], runs[1].extras["pose"])


@pytest.mark.parametrize("edit,words", [
    (('<joint name="hinge"/>', '<joint name="hinge" axis="0 1 0"/>'),
     "joint 'hinge' turns about [0. 1. 0.] in the world, not the mount's axis (0, -1, 0)"),
    (('<motor name="motor" joint="hinge" gear="0.9"/>',
      '<position name="motor" joint="hinge" gear="0.9" kp="50"/>'),
     "actuator 'motor' must be a <motor> (torque = gear * ctrl, ctrl = the current I)"),
    (('<motor name="motor" joint="hinge" gear="0.9"/>',
      '<motor name="motor" joint="hinge" gear="0.9" ctrlrange="-0.2 0.2"/>'),
     "actuator 'motor' clamps its control or force (ctrlrange/forcerange)"),
])
def test_a_model_whose_drive_is_not_eq_51s_is_refused(tmp_path, edit, words):
    # N18: a <position> 'motor' ran, ok, RMS 5.58 rad; a flipped hinge axis, RMS 20.8 rad; a
    # ctrlrange let MuJoCo apply 0.18 N m while the recorded torque reached 3.05 N m.
    text = MODEL_PATH.read_text()
    assert edit[0] in text
    (tmp_path / "m.xml").write_text(text.replace(edit[0], edit[1]))
    with pytest.raises(ScenarioError) as exc:
        load("arm_as_printed", {"plant.kind": "mujoco", "plant.model": str(tmp_path / "m.xml")})
    assert words in str(exc.value) and "\n" not in str(exc.value)


def test_the_scenario_sets_the_step_and_integrator_whatever_the_file_says(tmp_path):
    # N18: the file's <option timestep integrator> is replaced by plant.dt and
    # plant.integrator (the MJCF's comment says so): the same arrays as the shipped file.
    text = MODEL_PATH.read_text()
    i = text.index("<mujoco model=")
    j = text.index(">", i) + 1
    (tmp_path / "o.xml").write_text(text[:j] + '\n  <option timestep="0.005" '
                                    'integrator="Euler"/>' + text[j:])
    runs = [run_scenario(load("arm_as_printed", {"horizon": 0.02, "plant.kind": "mujoco",
                                                 "plant.model": str(p)}), kernel="python")
            for p in (tmp_path / "o.xml", MODEL_PATH)]
    assert np.array_equal(runs[0].x, runs[1].x)


@pytest.mark.parametrize("name", ["one_link_arm.xml", "two_link_arm.xml"])
def test_the_shipped_models_are_well_formed_xml(name):
    # MuJoCo's own parser forgives what XML does not ("--" inside a comment), but the check
    # that refuses a FIFO named by a model (mujoco_common.check_files) reads the file with
    # ElementTree first, and a model it cannot parse would skip that check and hang MuJoCo.
    import xml.etree.ElementTree as ET

    root = ET.parse(MODEL_PATH.parent / name).getroot()
    # every element the scene draws is named (not the classes of <default>)
    for part in ("worldbody", "asset"):
        for el in root.find(part).iter():
            if el.tag in ("body", "geom", "camera", "texture", "material", "joint", "light"):
                assert el.get("name"), (name, el.tag, el.attrib)
