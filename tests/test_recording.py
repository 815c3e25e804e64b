"""Recordings read back with the pinned rerun-sdk: paths, values, blueprint, properties."""

from __future__ import annotations

import json

import numpy as np
import pytest
import rerun.chunk as rrc

from fadi_mj.recording import decimation


@pytest.fixture(scope="module")
def arm_run(tmp_path_factory):
    from tests.conftest import run_cli

    out = tmp_path_factory.mktemp("rec") / "arm"
    p = run_cli("run", "arm_as_printed", "--set", "horizon=0.5", "--out", str(out))
    assert p.returncode == 0, p.stderr
    return out


def _chunks(path):
    reader = rrc.RrdReader(str(path))
    data = {}
    for ch in reader.stream():
        rb = ch.to_record_batch()
        data.setdefault(ch.entity_path, []).append(rb)
    return reader, data


def _scalars(batches):
    t, v = [], []
    for rb in batches:
        if "Scalars:scalars" in rb.schema.names:
            t += [x.total_seconds() if hasattr(x, "total_seconds") else x
                  for x in rb.column("sim_time").to_pylist()]
            v += [row[0] for row in rb.column("Scalars:scalars").to_pylist()]
    order = np.argsort(t)
    return np.array(t)[order], np.array(v)[order]


def test_expected_entity_paths(arm_run):
    _, data = _chunks(arm_run / "recording.rrd")
    paths = set(data)
    expected = {"/output/y1/reference", "/output/y1/reference_rate", "/states/x1/true",
                "/states/x1/measured", "/states/x1/estimate", "/states/x3/estimate",
                "/errors/e1", "/disturbances/d1/true", "/disturbances/d1/estimate",
                "/disturbances/d1/derivative_1/estimate",
                "/disturbances/d1/derivative_2/estimate", "/disturbances/d3/estimate",
                "/input/V/raw", "/input/V/applied", "/input/V/limit_upper",
                "/input/V/limit_lower", "/controller/alpha1", "/controller/alpha2",
                "/controller/omega", "/motors/m1/voltage", "/motors/m1/current",
                "/motors/m1/torque",
                # the scene as MuJoCo compiled the shipped MJCF: its bodies and named geoms
                "/scene", "/scene/world_frame", "/scene/bodies/mount",
                "/scene/bodies/mount/mount_disc", "/scene/bodies/link",
                "/scene/bodies/link/link_rod", "/scene/bodies/payload",
                "/scene/bodies/payload/payload_sphere", "/scene/bodies/world/floor",
                "/scene/payload_trace"}
    assert expected <= paths, expected - paths


def test_a_stream_equals_the_result_arrays(arm_run):
    # Decimated to output.record_rate = 1 kHz from dt = 1e-4: every 10th sample, exactly.
    _, data = _chunks(arm_run / "recording.rrd")
    traj = np.load(arm_run / "trajectory.npz")
    every = decimation(1e-4, 1000.0)
    assert every == 10
    t, theta = _scalars(data["/states/x1/true"])
    np.testing.assert_array_equal(theta, traj["x"][::every, 0])
    np.testing.assert_allclose(t, traj["t"][::every, 0], atol=1e-9)  # ns time resolution
    _, u = _scalars(data["/input/V/raw"])
    np.testing.assert_array_equal(u, traj["u"][::every, 0])
    _, d1hat = _scalars(data["/disturbances/d1/estimate"])
    np.testing.assert_array_equal(d1hat, traj["d_hat"][::every, 0])


def test_blueprint_and_properties_are_there(arm_run):
    reader, data = _chunks(arm_run / "recording.rrd")
    assert len(reader.blueprints()) == 1
    props = {p: rbs for p, rbs in data.items() if p.startswith("/__properties")}
    assert "/__properties/scenario" in props and "/__properties/versions" in props
    toml = props["/__properties/scenario"][0].column("toml").to_pylist()[0][0]
    assert 'kind = "arm"' in toml and 'set = "as_printed"' in toml
    versions = props["/__properties/versions"][0]
    assert versions.column("rerun_sdk").to_pylist()[0][0].startswith("0.41.")
    summary = json.loads(props["/__properties/summary"][0].column("json").to_pylist()[0][0])
    assert summary["steps"] == 5000


def test_no_record_writes_no_rrd(cli, tmp_path):
    out = tmp_path / "n"
    p = cli("run", "numerical", "--set", "horizon=0.01", "--no-record", "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert (out / "trajectory.npz").exists()
    assert not (out / "recording.rrd").exists()


def test_arm_pose_uses_mujocos_quaternions_reordered(arm_run):
    # MuJoCo's xquat is (w, x, y, z); Rerun wants (x, y, z, w). With the kinematic mount the
    # link's world orientation (mount turned by phi, hinge at theta - phi) is a rotation by
    # theta about the hinge axis -y, i.e. Rerun (0, -sin(theta/2), 0, cos(theta/2)); checked
    # against theta from trajectory.npz.
    _, data = _chunks(arm_run / "recording.rrd")
    traj = np.load(arm_run / "trajectory.npz")
    for rb in data["/scene/bodies/link"]:
        cols = [c for c in rb.schema.names if "quaternion" in c.lower()]
        if not cols:
            continue
        times = [x.total_seconds() for x in rb.column("sim_time").to_pylist()]
        quats = np.array([row[0] for row in rb.column(cols[0]).to_pylist()])
    k = np.rint(np.array(times) / 1e-4).astype(int)
    theta = traj["x"][k, 0]
    expected = np.stack([np.zeros_like(theta), -np.sin(theta / 2), np.zeros_like(theta),
                         np.cos(theta / 2)], axis=1)
    assert len(k) > 20
    np.testing.assert_allclose(quats, expected, atol=1e-6)  # stored as float32 by Rerun


def test_quaternion_reorder():
    from fadi_mj.recording import mujoco_to_rerun_quat

    np.testing.assert_array_equal(mujoco_to_rerun_quat(np.array([[1.0, 2.0, 3.0, 4.0]])),
                                  [[2.0, 3.0, 4.0, 1.0]])


def _blueprint_values(path, column):
    reader = rrc.RrdReader(str(path))
    out = []
    for ch in reader.stream(store=reader.blueprints()[0]):
        rb = ch.to_record_batch()
        if column in rb.schema.names:
            out += [(ch.entity_path, v[0]) for v in rb.column(column).to_pylist()]
    return out


def test_blueprint_shows_every_panel_at_once(arm_run):
    # Opened with `rerun DIR/recording.rrd`, nothing needs a click: every panel of the
    # paper's figure groups is its own view (no tabs), the 3D camera frames the arm, and the
    # estimates of the disturbances' derivatives (other units, larger) start hidden.
    rec = arm_run / "recording.rrd"
    names = [v for _, v in _blueprint_values(rec, "ViewBlueprint:display_name")]
    for prefix in ("Scene (3D", "Output: x1 theta", "x2 theta_dot", "x3 current", "d1 and",
                   "d2 and", "d3 and", "Input: raw", "Controller: virtual control alpha, "
                   "compensator omega", "Errors: tracking error e", "Motor: voltage"):
        assert sum(n.startswith(prefix) for n in names) == 1, prefix
    kinds = {v for _, v in _blueprint_values(rec, "ContainerBlueprint:container_kind")}
    assert 1 not in kinds and 4 in kinds  # rerun's ContainerKind: 1 Tabs, 4 Grid
    (_, eye), = _blueprint_values(rec, "EyeControls3D:position")
    assert eye[1] < -0.9  # on the -y side, facing the swing plane (hinge axis y)
    hidden = [p for p, v in _blueprint_values(rec, "EntityBehavior:visible") if v is False]
    # d1 has derivative estimates of order 1 and 2, d2 of order 1, d3 none
    assert sorted(p.split("/overrides/")[1] for p in hidden) == [
        "disturbances/d1/derivative_1/visualizers", "disturbances/d1/derivative_2/visualizers",
        "disturbances/d2/derivative_1/visualizers"]


def _store(path):
    reader = rrc.RrdReader(str(path))
    (entry,) = reader.recordings()
    return entry


def test_every_run_records_under_its_own_id_and_the_scenario_as_application(cli, tmp_path):
    # Two runs of one scenario opened together in the viewer must not merge their streams.
    for name in ("a", "b"):
        p = cli("run", "numerical", "--set", "horizon=0.01", "--no-progress", "--out",
                str(tmp_path / name))
        assert p.returncode == 0, p.stderr
    a, b = _store(tmp_path / "a" / "recording.rrd"), _store(tmp_path / "b" / "recording.rrd")
    assert a.application_id == b.application_id == "fadi-mj numerical"
    assert a.recording_id != b.recording_id
    import uuid

    uuid.UUID(a.recording_id)  # a UUID, not the scenario's name


def test_a_malformed_viewer_url_is_bad_input_before_anything_runs(cli, tmp_path):
    out = tmp_path / "x"
    p = cli("run", "numerical", "--connect", "notaurl", "--out", str(out))
    assert p.returncode == 2
    assert "--connect: 'notaurl' is not a Rerun viewer URL" in p.stderr
    assert not out.exists()
    p = cli("run", "numerical", "--url", "rerun+http://host:99999/proxy", "--out", str(out))
    assert p.returncode == 2 and "--url:" in p.stderr and not out.exists()


def _free_port():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_absent_viewer_costs_a_warning_not_the_run(cli, tmp_path):
    # Nothing listens at the port: the run completes at once, recording.rrd is written, one
    # line says why nothing was streamed (before: a hang, or an internal error after 6 s).
    import time

    url = f"rerun+http://127.0.0.1:{_free_port()}/proxy"
    t0 = time.monotonic()
    p = cli("run", "numerical", "--set", "horizon=0.05", "--no-progress", "--connect", url,
            "--out", str(tmp_path / "r"), timeout=60)
    assert p.returncode == 0, p.stderr
    assert f"warning: no Rerun viewer answers at {url}" in p.stderr
    assert (tmp_path / "r" / "recording.rrd").stat().st_size > 0
    assert not [q for q in (tmp_path / "r").iterdir() if q.name.startswith(".")]
    assert time.monotonic() - t0 < 60  # it returned (the subprocess timeout is the bound)


def test_spawn_without_a_display_warns_and_records(cli, tmp_path, monkeypatch):
    import os

    env_display = {k: os.environ.get(k) for k in ("DISPLAY", "WAYLAND_DISPLAY")}
    for k in env_display:
        monkeypatch.delenv(k, raising=False)
    p = cli("run", "numerical", "--set", "horizon=0.01", "--no-progress", "--spawn",
            "--out", str(tmp_path / "s"))
    assert p.returncode == 0, p.stderr
    assert "warning: no display to spawn a viewer on" in p.stderr
    assert (tmp_path / "s" / "recording.rrd").exists()


def test_a_live_viewer_gets_the_stream_and_the_file_is_complete(tmp_path):
    # A real gRPC server of the pinned rerun (what `rerun --serve-grpc` runs) takes the stream.
    import shutil
    import socket
    import subprocess
    import time

    exe = shutil.which("rerun")
    if exe is None:
        pytest.skip("the rerun program is not on PATH")
    port = _free_port()
    srv = subprocess.Popen([exe, "--serve-grpc", "--port", str(port)],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for _ in range(100):
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.1)
        from tests.conftest import run_cli

        p = run_cli("run", "numerical", "--set", "horizon=0.05", "--no-progress",
                    "--connect", f"rerun+http://127.0.0.1:{port}/proxy", "--out",
                    str(tmp_path / "l"))
        assert p.returncode == 0, p.stderr
        assert "warning" not in p.stderr
        assert srv.poll() is None  # the server is still up: nothing was refused
    finally:
        srv.terminate()
        srv.wait(timeout=10)
    _, data = _chunks(tmp_path / "l" / "recording.rrd")
    assert "/errors/e1" in data
