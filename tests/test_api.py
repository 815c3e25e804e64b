"""The Python API: load/run/compare/load_result, its exceptions, and the labelled results."""

from __future__ import annotations

import builtins
import json
import math

import numpy as np
import pytest

import fadi_mj
from fadi_mj.results import column_labels


def test_load_takes_python_values_and_names_a_bad_key():
    sc = fadi_mj.load("numerical", overrides={"controller.eps": 0.002, "controller.k[0]": 4.0,
                                              "horizon": 0.5})
    assert sc.controller.eps == 0.002 and sc.controller.k[0] == 4.0 and sc.horizon == 0.5
    # the same checks and one-line messages as the CLI's --set
    with pytest.raises(fadi_mj.ScenarioError, match=r"^controller\.eps: expected a number"):
        fadi_mj.load("numerical", {"controller.eps": "small"})
    with pytest.raises(fadi_mj.ScenarioError, match=r"controller\.eps.*condition 31"):
        fadi_mj.load("numerical", {"controller.eps": 0.5})
    with pytest.raises(fadi_mj.ScenarioError, match="nosuch"):
        fadi_mj.load("numerical", {"controller.nosuch": 1})


def test_run_returns_the_same_arrays_as_the_runner_and_shorthands_override():
    from fadi_mj.runner import run_scenario

    sc = fadi_mj.load("numerical", {"horizon": 0.2})
    r = fadi_mj.run(sc)
    ref = run_scenario(sc)
    for k, v in ref.arrays().items():
        assert np.array_equal(r.arrays()[k], v, equal_nan=True), k
    short = fadi_mj.load("numerical", {"horizon": 0.001})  # uncompiled: loops of their own
    abb = fadi_mj.run(short, controller="abb", kernel="python")
    assert abb.meta["controller"] == "abb" and abb.z.shape[1] == 0
    assert fadi_mj.run(short, reading="virtual", kernel="python").meta["reading"] == "virtual"


def test_a_diverged_run_raises_with_its_partial_result():
    # Example 1 under the virtual reading diverges at t = 0.74568 s (tests/test_numerics.py).
    with pytest.raises(fadi_mj.Diverged) as info:
        fadi_mj.run("numerical", {"horizon": 1.5, "controller.reading": "virtual"})
    exc = info.value
    assert exc.status == "diverged" and "t = 0.74568 s" in exc.message
    assert exc.result.t.shape == (74569, 1)  # every step up to the divergence
    kept = fadi_mj.run("numerical", {"horizon": 1.5, "controller.reading": "virtual"},
                       raise_on_divergence=False)
    assert kept.meta["status"] == "diverged" and kept.t.shape == (74569, 1)


def test_a_failing_user_function_raises_run_failed(tmp_path, monkeypatch):
    (tmp_path / "boom_sys.py").write_text(
        "import math\nfrom fadi_mj import PureFeedbackSystem\n"
        "def make(constants):\n"
        "    def f(i, x, s):\n"
        "        if abs(x[0]) > 0.3:\n"
        "            raise RuntimeError('boom')\n"
        "        return s if i == 0 else -x[0] + s\n"
        "    return PureFeedbackSystem(2, f, (1, 1), 5.0, ('q', 'w'), ('rad', 'rad/s'))\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    over = {"system.kind": "boom_sys:make", "horizon": 1.0, "initial.x": [0.0, 2.0],
            "reference.y": "0", "disturbance.d": ["0", "0"], "observer.L": [1.0, 1.0],
            "observer.c": [[3.0, 2.0, 1.1], [2.0, 1.1]], "controller.k": [1.0, 1.0],
            "output.kernel": "python"}
    with pytest.raises(fadi_mj.ScenarioError, match="--trust-code"):
        fadi_mj.run("numerical", over)
    with pytest.raises(fadi_mj.RunFailed) as info:
        fadi_mj.run("numerical", over, trust_code=True)
    assert "RuntimeError" in info.value.message and "boom" in info.value.traceback
    assert 0 < info.value.result.t.shape[0] < 100_001
    assert np.all(np.abs(info.value.result.x[:, 0]) <= 0.3)  # every sample before the raise


def test_out_writes_the_files_and_load_result_reads_them_back(tmp_path):
    r = fadi_mj.run("arm_as_printed", {"horizon": 0.1}, out=tmp_path / "a")
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == [
        "recording.rrd", "summary.json", "trajectory.npz"]
    back = fadi_mj.load_result(tmp_path / "a")
    for k, v in r.arrays().items():
        assert np.array_equal(back.arrays()[k], v, equal_nan=True), k
    assert back.labels() == r.labels() and back.units() == r.units()
    assert back.meta["scenario"] == "arm_as_printed" and back.meta["summary"]["status"] == "ok"
    with pytest.raises(FileExistsError, match="not empty"):
        fadi_mj.run("arm_as_printed", {"horizon": 0.1}, out=tmp_path / "a")
    fadi_mj.run("numerical", {"horizon": 0.01}, out=tmp_path / "a", overwrite=True,
                record=False)
    with pytest.raises(FileNotFoundError, match="no trajectory.npz"):
        fadi_mj.load_result(tmp_path / "nothing")


def test_trajectory_npz_carries_labels_units_and_meta(tmp_path):
    fadi_mj.run("arm_as_printed", {"horizon": 0.05}, out=tmp_path / "a", record=False)
    with np.load(tmp_path / "a" / "trajectory.npz", allow_pickle=False) as data:
        labels = json.loads(str(data["labels"]))
        units = json.loads(str(data["units"]))
        meta = json.loads(str(data["meta"]))
        shapes = {k: data[k].shape for k in data.files if k not in ("labels", "units", "meta")}
    for name, shape in shapes.items():
        assert len(labels[name]) == len(units[name]) == shape[1], name
    assert labels["x"] == ["theta", "theta_dot", "current"] and units["x"] == ["rad", "rad/s", "A"]
    # the 8 quaternion columns that had no names: now named, unit 1
    assert labels["extra_orientation"][:4] == ["mount_qw", "mount_qx", "mount_qy", "mount_qz"]
    assert units["d"] == ["rad/s", "rad/s^2", "A/s"]  # d_i is in the unit of dx_i/dt
    assert units["z"][:4] == ["rad", "rad/s", "rad/s^2", "rad/s^3"]  # z^1_j ~ d_1^(j-1)
    assert meta["resolved_scenario"]["name"] == "arm_as_printed"


def test_labels_cover_every_column_of_every_plant_and_controller():
    for name, over in (("numerical", {}), ("arm_as_printed", {"plant.kind": "analytic"}),
                       ("arm_as_printed", {"controller.kind": "abb"})):
        r = fadi_mj.run(name, {"horizon": 0.01, **over}, kernel="python")  # 100 steps
        L, U = r.labels(), r.units()
        for k, arr in r.arrays().items():
            assert len(L[k]) == len(U[k]) == arr.shape[1], (name, k)
        assert "-" not in sum(U.values(), [])  # a pure number is "1", never "-"


def test_python_control_names_and_orientation():
    r = fadi_mj.run("arm_as_printed", {"horizon": 0.01}, kernel="python")
    assert r.time.shape == (101,) and r.states.shape == (3, 101)
    assert np.shares_memory(r.states, r.x)  # a view, not a copy
    assert r.inputs.shape == (1, 101) and r.outputs.shape == (1, 101)
    assert r.state_labels == ["theta", "theta_dot", "current"] and r.output_labels == ["theta"]


@pytest.mark.extras
def test_to_pandas_and_to_xarray_label_and_unit_every_column():
    pd = pytest.importorskip("pandas")
    xr = pytest.importorskip("xarray")
    r = fadi_mj.run("arm_as_printed", {"horizon": 0.01})
    df = r.to_pandas()
    assert isinstance(df, pd.DataFrame) and df.index.name == "t" and len(df) == 101
    assert df.attrs["units"]["x.theta"] == "rad" and df.attrs["units"]["u.V"] == "V"
    assert np.array_equal(df["z.z1_1"].to_numpy(), r.z[:, 1])
    ds = r.to_xarray()
    assert isinstance(ds, xr.Dataset)
    assert np.array_equal(ds["x"].sel(state="theta_dot").to_numpy(), r.x[:, 1])
    assert ds["x"].attrs["units"] == ["rad", "rad/s", "A"]
    # arrays of one kind share one coordinate (before, ds.x spanned the union of x's, x_meas's,
    # d's and e's column names and was 75 % NaN); each keeps its own column names
    assert ds.sizes["state"] == 3 and not any(np.isnan(ds[k]).any() for k in ("x", "x_meas"))
    assert np.array_equal((ds.x - ds.x_meas).sel(state="theta").to_numpy(),
                          r.x[:, 0] - r.x_meas[:, 0])
    assert ds["x_meas"].attrs["columns"] == ["theta_meas", "theta_dot_meas", "current_meas"]
    assert ds["u"].dims == ds["u_applied"].dims == ("t", "input")
    assert ds["z"].dims == ("t", "z_column")


def test_a_missing_optional_package_says_what_to_install(monkeypatch):
    real = builtins.__import__

    def no_pandas(name, *a, **k):
        if name.split(".")[0] in ("pandas", "xarray", "matplotlib"):
            raise ImportError(f"No module named {name!r}")
        return real(name, *a, **k)

    r = fadi_mj.run("numerical", {"horizon": 0.001})
    monkeypatch.setattr(builtins, "__import__", no_pandas)
    import importlib

    monkeypatch.setattr(importlib, "import_module", lambda name: no_pandas(name))
    with pytest.raises(ImportError, match=r'pip install "fadi-mj\[dataframes\]"'):
        r.to_pandas()
    with pytest.raises(ImportError, match=r'pip install "fadi-mj\[plots\]"'):
        r.plot()


@pytest.mark.extras
def test_plot_draws_the_output_disturbances_and_input():
    pytest.importorskip("matplotlib")
    import matplotlib

    matplotlib.use("Agg")
    r = fadi_mj.run("arm_as_printed", {"horizon": 0.05})
    fig = r.plot()
    axes = fig.get_axes()
    assert len(axes) == 3
    labels = [ln.get_label() for ln in axes[1].get_lines()]
    # mathtext, not z^1_0; each disturbance with its channel's unit
    assert "$d_{1}$ [rad/s]" in labels and r"$\hat d_{1} = z^{1}_1$" in labels
    assert "$d_{2}$ [rad/s$^{2}$]" in labels
    assert axes[2].get_ylabel() == "input [V]"


def test_compare_runs_every_plant_and_controller():
    # uncompiled (2,000 steps a run): ABB's loops would be this test's own to compile
    cmp = fadi_mj.compare("arm_as_printed", {"horizon": 0.2, "output.kernel": "python"})
    assert list(cmp.runs) == ["run/mujoco/fadi", "run/analytic/fadi", "run/mujoco/abb",
                              "run/analytic/abb"]
    d = cmp.pairs["run/mujoco/fadi vs run/analytic/fadi"]["x1_theta"]["max"]
    assert d < 1e-4  # MuJoCo and the analytic model agree (tests/test_physics.py: 2e-5 rad)
    with pytest.raises(fadi_mj.ScenarioError, match="plants: bogus not in"):
        fadi_mj.compare("arm_as_printed", plants=["bogus"])


def test_column_labels_of_a_multi_input_meta():
    # m = 2 chains of orders 2 and 1: labels per input and per chain (the MIMO layout).
    meta = {"n": 3, "m": 2, "chain_starts": [0, 2], "state_labels": ["q", "w", "i"],
            "state_units": ["rad", "rad/s", "A"], "input_units": ["A", "V"],
            "z_labels": [], "extra_labels": {}}
    L = column_labels(meta)
    assert L["u"] == ["u1", "u2"] and L["y_ref"] == ["y_ref1", "y_ref2"]
    assert L["alpha"] == ["alpha1"] and L["omega"] == ["omega1", "omega2"]
    from fadi_mj.results import column_units

    U = column_units(meta)
    assert U["y_ref"] == ["rad", "A"] and U["alpha"] == ["rad/s"]
    assert U["omega"] == ["rad/s^2", "A/s"] and not math.isnan(len(U["d"]))


@pytest.mark.extras
def test_a_sweep_as_a_dataframe_has_its_units():
    pd = pytest.importorskip("pandas")
    sw = fadi_mj.sweep("arm_as_printed", grid={"plant.constants.M0": [0.3, 0.5]},
                       sets={"horizon": 0.05}, jobs=1)
    df = sw.to_pandas()
    assert isinstance(df, pd.DataFrame) and list(df.index) == [0, 1]
    assert df.index.name == "point" and list(df["plant.constants.M0"]) == [0.3, 0.5]
    assert list(df["status"]) == ["ok", "ok"]
    assert list(df["tracking"]) == ["-", "-"]  # 0.05 s: the RMS window starts at 2 s
    # the rows' numbers, unchanged
    assert list(df["max_abs_u"]) == [r["max_abs_u"] for r in sw.rows]
    units = df.attrs["units"]
    assert units["plant.constants.M0"] == "kg" and units["max_abs_u"] == "V"
    assert units["rms_error"] == "rad" and units["t_end"] == "s"
    assert "status" not in units and "saturated_fraction" not in units  # no unit, left out
    assert df.attrs["status"] == {"ok": 2} and df.attrs["tracking"] == {"-": 2}


def test_a_sweep_without_pandas_says_what_to_install(monkeypatch):
    import importlib

    from fadi_mj.studies.sweep import SweepResult

    real = importlib.import_module
    monkeypatch.setattr(importlib, "import_module",
                        lambda name: (_ for _ in ()).throw(ImportError(name))
                        if name == "pandas" else real(name))
    with pytest.raises(ImportError, match=r'to_pandas\(\) needs pandas, which is not '
                                          r'installed: pip install "fadi-mj\[dataframes\]"'):
        SweepResult([], ["point"], 1, 0.0).to_pandas()


def test_a_result_shows_a_short_summary_not_its_arrays():
    # repr of a 1 s run was 7,879 characters (every array printed), a Comparison's 38,384
    r = fadi_mj.run("numerical", {"horizon": 0.01}, kernel="python")
    text = repr(r)
    assert text.startswith("<SimulationResult numerical | plant analytic | controller fadi "
                           "(measured) | 1001 samples over 0.01 s") and len(text) < 200
    html = r._repr_html_()
    assert "<table>" in html and "<td style='text-align:left'>ok</td>" in html


def test_api_input_errors_are_scenario_errors_and_damaged_results_say_so(tmp_path):
    # N13: a numpy-array override raised a raw ValueError from numpy; SweepError was not the
    # ScenarioError the docs promise; load_result on a truncated file raised BadZipFile.
    from fadi_mj.studies.sweep import SweepError

    assert fadi_mj.load("numerical", {"initial.x": np.array([1.0, 2.0])}).initial.x == (1.0,
                                                                                        2.0)
    assert issubclass(SweepError, fadi_mj.ScenarioError)
    out = tmp_path / "r"
    fadi_mj.run("numerical", {"horizon": 0.001}, kernel="python", out=out, record=False)
    data = (out / "trajectory.npz").read_bytes()
    (out / "trajectory.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match=r"trajectory.npz: damaged or truncated \("):
        fadi_mj.load_result(out)


def test_the_api_writes_what_the_cli_writes_and_locks_its_folders(tmp_path):
    # N16: sweep(out=) wrote 2 of the CLI's 5 files, and neither run(out=) nor sweep(out=)
    # took the folder's lock, so two of them (or one and a CLI run) could write one folder.
    import warnings

    from fadi_mj.runner import FolderLock

    out = tmp_path / "s"
    with warnings.catch_warnings(record=True):  # without matplotlib: "no sweep.png"
        warnings.simplefilter("always")
        fadi_mj.sweep("numerical", grid={"initial.u": [0.0, 1.0]}, sets={"horizon": 0.05},
                      jobs=1, out=out)
    names = {p.name for p in out.iterdir()}
    assert {"sweep.csv", "sweep.json", "sweep.rrd"} <= names and ".fadi-mj.lock" not in names
    info = json.loads((out / "sweep.json").read_text())
    assert (info["points"], info["done"], info["status"]) == (2, 2, {"ok": 2})
    held = FolderLock(tmp_path / "r").acquire()
    try:
        with pytest.raises(BlockingIOError, match="in use by another fadi-mj run"):
            fadi_mj.run("numerical", {"horizon": 0.01}, out=tmp_path / "r")
        with pytest.raises(BlockingIOError, match="in use by another fadi-mj run"):
            fadi_mj.sweep("numerical", grid={"initial.u": [0.0]}, jobs=1, out=tmp_path / "r")
    finally:
        held.release()
    fadi_mj.run("numerical", {"horizon": 0.01}, out=tmp_path / "r", record=False)
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == ["summary.json",
                                                                  "trajectory.npz"]
