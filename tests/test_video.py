"""``--video``: the scene filmed offscreen into the recording and video.mp4; bad input stops
before any step with one line."""

from __future__ import annotations

import os

import numpy as np
import pytest

from tests.conftest import ROOT, run_cli


def _one_line_exit_2(p, *words):
    assert p.returncode == 2, (p.returncode, p.stderr)
    lines = [ln for ln in p.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, p.stderr
    for w in words:
        assert w in lines[0], lines[0]


@pytest.mark.parametrize("key,value,words", [
    ("output.video_fps", "0", ("video_fps: must be > 0 Hz",)),
    ("output.video_size", "[0, 480]", ("video_size: expected [width, height]",)),
    ("output.video_size", "[641, 480]", ("even number of pixels",)),
])
def test_a_bad_frame_rate_or_size_is_one_line_before_anything_runs(capsys, tmp_path, key,
                                                                     value, words):
    from fadi_mj import cli

    out = tmp_path / "x"  # in this process: refused before the renderer is probed
    assert cli.main(["run", "arm_as_printed", "--video", "--set", f"{key}={value}", "--out",
                     str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and all(w in err for w in words), err
    assert not out.exists() or not any(out.iterdir())


def test_no_renderer_is_one_line_and_nothing_written(tmp_path):
    # MUJOCO_GL names a backend that cannot start: the probe (a child process) says so
    # before the plant imports mujoco (without PyAV, the missing encoder is said first)
    out = tmp_path / "x"
    env = dict(os.environ, MUJOCO_GL="no_such_backend")
    import subprocess
    import sys

    p = subprocess.run([sys.executable, "-m", "fadi_mj.cli", "run", "arm_as_printed",
                        "--video", "--out", str(out)], capture_output=True, text=True,
                       cwd=ROOT, env=env, timeout=300)
    _one_line_exit_2(p, "--video:")
    assert ("no offscreen renderer" in p.stderr or 'pip install "fadi-mj[video]"' in p.stderr)
    assert not out.exists()


def test_video_needs_the_recording(capsys, tmp_path):
    from fadi_mj import cli

    assert cli.main(["run", "arm_as_printed", "--video", "--no-record", "--out",
                     str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--video: the video goes into the recording" in err


def _renderer():
    """Skip unless a `fadi-mj run` process can film (the tests run the CLI in children:
    whether this process imported mujoco already does not matter)."""
    pytest.importorskip("av", reason='needs the [video] extra: pip install "fadi-mj[video]"')
    from fadi_mj.plants import gl

    problem = gl.encoder_problem() or gl.fresh_process_problem()
    if problem:
        pytest.skip(problem)


@pytest.mark.extras
def test_a_camera_the_model_lacks_is_one_line(tmp_path):
    _renderer()
    out = tmp_path / "x"
    p = run_cli("run", "arm_as_printed", "--video", "--set", 'output.video_cameras=["top"]',
                "--set", "output.kernel=python", "--out", str(out))
    _one_line_exit_2(p, "no camera 'top'", "it has: side")
    assert not (out / "trajectory.npz").exists()


@pytest.mark.extras
def test_the_film_is_in_the_recording_and_the_mp4(tmp_path):
    # 0.4 s at 30 fps from dt = 1e-4 s: a frame every 333 steps, t = 0, 0.0333, ..., 0.3996
    # (13 frames, 30.03 fps). The arm swings (dtheta/dt(0) = 2 rad/s, then FADI drives it to
    # 1 rad), so the first and last frames differ; each frame reference is at its own time.
    _renderer()
    import av

    from fadi_mj.recording import load_recording

    out = tmp_path / "v"
    p = run_cli("run", "arm_as_printed", "--video", "--set", "horizon=0.4", "--set",
                "output.video_size=[160, 120]", "--set", "output.kernel=python",
                "--no-progress", "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert "video: " in p.stdout and "13 frames at 30.03 fps" in p.stdout
    with av.open(str(out / "video.mp4")) as box:
        frames = [f.to_ndarray(format="rgb24") for f in box.decode(video=0)]
    assert len(frames) == 13 and frames[0].shape == (120, 160, 3)
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 0.5
    rec = load_recording(out / "recording.rrd")
    assert "video/side" in rec.entities
    import rerun.chunk as rrc

    times = []
    for ch in rrc.RrdReader(str(out / "recording.rrd")).stream():
        rb = ch.to_record_batch()
        if ch.entity_path == "/video/side" and "VideoFrameReference:timestamp" in rb.schema.names:
            times += [x.total_seconds() for x in rb.column("sim_time").to_pylist()]
    np.testing.assert_allclose(sorted(times), np.arange(13) * 333e-4, atol=1e-9)


@pytest.mark.extras
@pytest.mark.parametrize("key,value,words", [
    ("output.video_size", "[32770, 2]", "output.video_size: the renderer cannot make 32770 x 2"),
    ("output.video_fps", "1e6", "output.video_fps: 1e+06 Hz is above the step rate 1/dt"),
    ("output.video_cameras", '["side", "side"]', "output.video_cameras: 'side' is named twice"),
])
def test_a_film_the_renderer_cannot_make_is_one_line_and_nothing_left(tmp_path, key, value,
                                                                       words):
    _renderer()
    out = tmp_path / "x"
    p = run_cli("run", "arm_as_printed", "--video", "--set", f"{key}={value}", "--set",
                "output.kernel=python", "--set", "horizon=0.02", "--out", str(out))
    _one_line_exit_2(p, words)
    assert not out.exists() or not [e for e in out.iterdir() if e.name != ".lock"]


def test_an_old_film_does_not_stay_beside_a_new_recording(tmp_path):
    # a run writes its own video.mp4 or none: --overwrite without --video removes the old one
    out = tmp_path / "x"
    out.mkdir()
    (out / "video.mp4").write_bytes(b"an earlier run's film")
    (out / "video_top.mp4").write_bytes(b"an earlier run's second camera")
    import fadi_mj

    fadi_mj.run("numerical", {"horizon": 0.01, "output.kernel": "python"}, out=out,
                overwrite=True)
    assert not list(out.glob("video*.mp4"))
