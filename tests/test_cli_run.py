"""``fadi-mj run`` writes the documented files with the documented shapes and keys."""

from __future__ import annotations

import json

import numpy as np
import pytest


def test_run_numerical_writes_trajectory_and_summary(cli, tmp_path):
    out = tmp_path / "n"
    p = cli("run", "numerical", "--set", "horizon=0.2", "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert "max |u| (raw)" in p.stdout
    data = np.load(out / "trajectory.npz")
    N = 20001  # 0.2 s at 1e-5, both ends included
    shapes = {"t": 1, "x": 2, "x_meas": 2, "y_ref": 1, "u": 1, "u_applied": 1, "d": 2,
              "d_hat": 2, "alpha": 1, "omega": 1}
    for name, k in shapes.items():
        assert data[name].shape == (N, k), name
    assert data["t"][-1, 0] == 0.2
    np.testing.assert_array_equal(data["x"][0], [10.0, -5.0])
    # d_hat is z^i_1: for channel 1 the column z1_1
    s = json.loads((out / "summary.json").read_text())
    for key in ("bounded", "rms_error", "abs_error_at", "max_abs_u", "max_abs_u_applied",
                "saturated_fraction", "observer_rms_error", "steps", "wall_time_s"):
        assert key in s
    assert s["steps"] == N - 1
    assert set(s["abs_error_at"]) == {"1", "2", "5", "end"}
    assert s["abs_error_at"]["1"] is None  # the run is shorter than 1 s
    assert s["max_abs_u_applied"] <= 10.0


def test_existing_output_is_not_overwritten(cli, tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    p = cli("run", "numerical", "--set", "horizon=0.01", "--out", str(out))
    assert p.returncode == 2
    assert "folder exists and is not empty (use --overwrite)" in p.stderr
    assert (out / "keep.txt").read_text() == "mine"


def test_a_run_that_compiles_says_so_and_keeps_it_out_of_the_step_time(tmp_path, monkeypatch,
                                                                         capsys):
    # The first run on a machine was silent for 10-20 s and then reported 85.67 us per step
    # (13.2 warm): compile time counted as stepping. A run that compiles its loop says so
    # before and after, and the per-step figure leaves the setup out. (The compile is
    # simulated: the loop is built as usual, told that it compiles; a real cold compile is
    # what the suite's first run of each loop does.)
    from fadi_mj import cli, kernel

    monkeypatch.setattr(kernel.Fallback, "will_compile", lambda self: True)
    out = tmp_path / "o"
    assert cli.main(["run", "numerical", "--set", "horizon=0.001", "--set",
                     "output.kernel=python", "--no-progress", "--no-record",
                     "--out", str(out)]) == 0
    captured = capsys.readouterr()
    err = captured.err.splitlines()
    assert err[0].startswith("fadi-mj: compiling the closed loop of this system and plant, "
                             "once for this machine (about 20-40 s; later runs load it from ")
    assert err[1].startswith("fadi-mj: compiled the closed loop in ") and err[1].endswith(" s")
    s = json.loads((out / "summary.json").read_text())
    assert 0 < s["setup_time_s"] < s["wall_time_s"]
    per_step = next(line for line in captured.out.splitlines() if "wall time per step" in line)
    shown = float(per_step.split()[-2])  # printed to 4 digits
    assert shown == pytest.approx(1e6 * (s["wall_time_s"] - s["setup_time_s"]) / s["steps"],
                                  rel=1e-3)


def test_trajectory_rate_keeps_every_kth_row_and_the_metrics_keep_every_step(tmp_path):
    # output.trajectory_rate = 10 kHz at dt = 1e-5 s keeps rows 0, 10, 20, ...: exactly the
    # full run's rows of those indices (the same loop), and the summary is the full run's.
    from fadi_mj import cli, load_result

    full, thin = tmp_path / "full", tmp_path / "thin"
    args = ["run", "numerical", "--set", "horizon=0.0105", "--no-progress", "--no-record"]
    assert cli.main([*args, "--out", str(full)]) == 0
    assert cli.main([*args, "--set", "output.trajectory_rate=1e4", "--out", str(thin)]) == 0
    a, b = load_result(full), load_result(thin)
    assert a.t.shape[0] == 1051 and b.t.shape[0] == 106  # rows 0, 10, ..., 1050
    for k, v in a.arrays().items():
        assert np.array_equal(b.arrays()[k], v[::10], equal_nan=True), k
    assert b.meta["trajectory_every"] == 10 and a.meta["trajectory_every"] == 1
    sa, sb = (json.loads((f / "summary.json").read_text()) for f in (full, thin))
    for key in ("rms_error", "max_abs_u", "saturated_fraction", "steps"):
        assert sa[key] == sb[key], key
    assert cli.main([*args, "--set", "output.trajectory_rate=-1", "--out",
                     str(tmp_path / "bad")]) == 2
    # a rate whose period outlasts the run keeps its first row, also where 1/(rate dt)
    # overflows (found by tests/test_properties.py: an internal error, exit 1)
    tiny = tmp_path / "tiny"
    assert cli.main([*args, "--set", "output.trajectory_rate=2.2e-309", "--out",
                     str(tiny)]) == 0
    assert load_result(tiny).t.shape[0] == 1


def test_a_deflated_trajectory_holds_the_same_rows_in_less_space(tmp_path):
    # output.trajectory_compression = "deflate": every member deflated, the arrays equal to
    # the stored archive's bit for bit, and the file smaller (measured on this 0.05 s run:
    # 0.72 of the stored size: t, the reference, the constant columns deflate well, the
    # states and estimates little; the band leaves room for another zlib's choices).
    import zipfile

    from fadi_mj import cli, load_result

    stored, packed = tmp_path / "stored", tmp_path / "packed"
    args = ["run", "numerical", "--set", "horizon=0.05", "--no-progress", "--no-record"]
    assert cli.main([*args, "--out", str(stored)]) == 0
    assert cli.main([*args, "--set", "output.trajectory_compression=deflate", "--out",
                     str(packed)]) == 0
    a, b = load_result(stored), load_result(packed)
    for k, v in a.arrays().items():
        assert np.array_equal(b.arrays()[k], v, equal_nan=True), k
    with zipfile.ZipFile(packed / "trajectory.npz") as zf:
        assert {i.compress_type for i in zf.infolist()} == {zipfile.ZIP_DEFLATED}
    ratio = (packed / "trajectory.npz").stat().st_size / (stored / "trajectory.npz").stat().st_size
    assert 0.65 < ratio < 0.8
    assert cli.main([*args, "--set", "output.trajectory_compression=zstd", "--out",
                     str(tmp_path / "bad")]) == 2
