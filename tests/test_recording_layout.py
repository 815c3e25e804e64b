"""One entity layout for every domain: the table of docs/recording.md is what the recordings of
the one-link arm (MuJoCo) and the two-link arm (analytic) hold, read back with one query."""

from __future__ import annotations

import re

import numpy as np
import pytest

import fadi_mj
from fadi_mj.recording import load_recording
from tests.conftest import ROOT

# Uncompiled loops over 50 ms (500 steps): the layout does not depend on the loop's code, and
# no compile is spent on it.
RUNS = {"arm": ("arm_as_printed", "mujoco"), "two_link": ("two_link_track", "analytic")}
#: Rows of the table that only some runs have (a compare's diff, a film, a model without a
#: floor of its own).
CONDITIONAL = {"diff/*/x*", "video/*", "scene/floor"}


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    out = {}
    for key, (name, plant) in RUNS.items():  # in this process: what `fadi-mj run --out` writes
        folder = tmp_path_factory.mktemp(key)
        fadi_mj.run(name, {"horizon": 0.05, "output.kernel": "python"}, plant=plant,
                    out=folder, overwrite=True)
        out[key] = (folder, load_recording(folder / "recording.rrd"))
    return out


def documented_patterns() -> list[str]:
    """The paths of docs/recording.md's table, placeholders (``<i>``) as ``*``."""
    text = (ROOT / "docs" / "recording.md").read_text()
    rows = [ln for ln in text.splitlines() if ln.startswith("| `")]
    paths = [p for ln in rows for p in re.findall(r"`([^`]+)`", ln.split("|")[1])]
    return [re.sub(r"<[a-z]+>", "*", p) for p in paths]


def test_one_query_reads_every_input_state_and_motor_of_both_arms(recordings):
    # m = 1 is the one-input case of the layout: the same patterns give one stream per input
    # (V; V1, V2), per state (3; 6) and per motor (1; 2), each equal to trajectory.npz.
    sizes = {"arm": (1, 3), "two_link": (2, 6)}
    for key, (folder, rec) in recordings.items():
        m, n = sizes[key]
        traj = np.load(folder / "trajectory.npz")
        applied = rec.select("input/*/applied")
        assert len(applied) == m and len(rec.select("motors/*/current")) == m
        assert len(rec.select("states/*/true")) == n
        assert len(rec.select("output/*/reference")) == m
        every = 10  # record_rate 1 kHz at dt = 1e-4 s
        for c, s in enumerate(applied.values()):
            np.testing.assert_array_equal(s.values, traj["u_applied"][::every, c])
        for i, s in enumerate(rec.select("states/*/true").values()):
            np.testing.assert_array_equal(s.values, traj["x"][::every, i])
        # the compensator has its own name: no controller stream is called like a state
        labels = rec.properties["summary"]  # the run's summary travels with it
        assert labels["steps"] == 500
        assert not {p.split("/")[-1] for p in rec.select("controller/*")} & {
            "theta", "theta_dot", "current", "q1", "w1", "i1", "q2", "w2", "i2"}


def test_the_documented_table_is_what_the_recordings_hold(recordings):
    from fadi_mj.recording import _glob

    patterns = documented_patterns()
    assert len(patterns) > 20
    entities = {key: set(rec.entities) for key, (_, rec) in recordings.items()}
    every = set().union(*entities.values())
    # each documented row is in both recordings (but the conditional ones) ...
    for pat in patterns:
        if pat in CONDITIONAL:
            continue
        rx = _glob(pat)
        for key, ents in entities.items():
            assert any(rx.match(e) for e in ents), (pat, key)
    # ... and nothing is recorded that the table does not document
    rxs = [_glob(p) for p in patterns]
    undocumented = sorted(e for e in every if not any(r.match(e) for r in rxs))
    assert not undocumented, undocumented


def test_the_scene_is_the_compiled_model_posed_by_mujoco(recordings):
    # Every visual geom of the MJCF as compiled is logged under its body, and the bodies move:
    # the payload's world position from MuJoCo's xpos at the recorded configurations sits at
    # L0 = 0.305 m from the pivot (the arm's printed constants), to float32's precision.
    _, rec = recordings["arm"]
    ents = set(rec.entities)
    for geom in ("mount/mount_disc", "link/link_rod", "payload/payload_sphere", "world/floor"):
        assert f"scene/bodies/{geom}" in ents
    import rerun.chunk as rrc

    folder = recordings["arm"][0]
    pos = []
    for ch in rrc.RrdReader(str(folder / "recording.rrd")).stream():
        if ch.entity_path == "/scene/bodies/payload":
            rb = ch.to_record_batch()
            if "Transform3D:translation" in rb.schema.names:
                pos += [row[0] for row in rb.column("Transform3D:translation").to_pylist()]
    pos = np.array(pos)
    assert pos.shape[0] >= 3  # 60 poses per simulated second over 50 ms
    np.testing.assert_allclose(np.linalg.norm(pos, axis=1), 0.305, rtol=1e-6)


def test_load_recording_names_and_properties(recordings):
    folder, rec = recordings["arm"]
    assert rec["input/V/applied"].name == "V applied [V]"
    assert rec.properties["versions"]["rerun_sdk"].startswith("0.41.")
    assert 'kind = "arm"' in rec.properties["scenario"]["toml"]
    assert rec.application_id == "fadi-mj arm_as_printed"
    again = fadi_mj.load_recording(folder / "recording.rrd")  # the API's (docs/api.md)
    np.testing.assert_array_equal(again["states/x1/true"].values, rec["states/x1/true"].values)
    with pytest.raises(FileNotFoundError, match="no recording"):
        load_recording(folder / "absent.rrd")


def test_load_recording_to_pandas(recordings):
    pd = pytest.importorskip("pandas")
    _, rec = recordings["two_link"]
    df = rec.to_pandas("input/*/applied")
    assert list(df.columns) == ["input/V1/applied", "input/V2/applied"]
    assert isinstance(df.index, pd.Index) and df.index.name == "t [s]"
    np.testing.assert_array_equal(df["input/V2/applied"].to_numpy(),
                                  rec["input/V2/applied"].values)


def test_a_users_mjcf_shows_its_own_geometry(tmp_path):
    # A copy of the shipped arm whose payload is a box: the recording draws the box (its
    # half sizes and colour as the file says), not the shipped sphere, on either plant.
    import rerun.chunk as rrc

    text = (ROOT / "models" / "one_link_arm.xml").read_text()
    sphere = '<geom name="payload_sphere" type="sphere" size="0.023" rgba="0.85 0.35 0.2 1"/>'
    assert sphere in text
    model = tmp_path / "box_arm.xml"
    model.write_text(text.replace(sphere, '<geom name="payload_box" type="box" '
                                          'size="0.02 0.03 0.01" rgba="0.2 0.4 0.8 1"/>'))
    for plant in ("mujoco", "analytic"):
        out = tmp_path / plant
        fadi_mj.run("arm_as_printed", {"plant.model": str(model), "horizon": 0.02,
                                       "output.kernel": "python"}, plant=plant, out=out)
        ents = set(load_recording(out / "recording.rrd").entities)
        assert "scene/bodies/payload/payload_box" in ents
        assert "scene/bodies/payload/payload_sphere" not in ents
        for ch in rrc.RrdReader(str(out / "recording.rrd")).stream():
            if ch.entity_path == "/scene/bodies/payload/payload_box":
                rb = ch.to_record_batch()
                if "Boxes3D:half_sizes" in rb.schema.names:
                    half = rb.column("Boxes3D:half_sizes").to_pylist()[0][0]
                    color = rb.column("Boxes3D:colors").to_pylist()[0][0]
        np.testing.assert_allclose(half, [0.02, 0.03, 0.01], rtol=1e-6)  # float32
        assert color == (51 << 24) | (102 << 16) | (204 << 8) | 255  # 0.2 0.4 0.8 1 as RGBA
