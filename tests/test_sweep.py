"""Sweeps: grid and random axes, rows per point with their status, parallel = serial, the CLI."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from fadi_mj.cli import main
from fadi_mj.results import summary_metrics
from fadi_mj.runner import run_scenario
from fadi_mj.scenario import ScenarioError, apply_overrides, load, load_raw
from fadi_mj.studies.sweep import (
    Sweep,
    SweepError,
    draw,
    load_sweep,
    parse_grid,
    parse_range,
    run_point,
    run_sweep,
    sweep_dir,
)
from tests.conftest import wait_for_points

SWEEP_DIR = sweep_dir()

# Short numerical runs: 0.05 s at the paper's dt = 1e-5 (5000 steps) cost milliseconds each, so
# the time of these tests is the workers' start-up.
SHORT = ["horizon=0.05"]


# ------------------------------------------------------------------ axes ---------------------
def test_grid_specs():
    assert parse_grid("plant.constants.m=0.2:0.8:7").values == (0.2, 0.3, 0.4, 0.5, 0.6, 0.7,
                                                                 0.8)
    assert parse_grid("controller.eps=1e-3:1e-1:3:log").values == (0.001, 0.01, 0.1)
    assert parse_grid("controller.kind=fadi,abb").values == ("fadi", "abb")
    assert parse_grid("controller.omega=true,false").values == (True, False)
    # commas inside brackets do not split: two values, each a list
    assert parse_grid("controller.k=[1, 2, 3],[4, 5, 6]").values == ([1, 2, 3], [4, 5, 6])
    for bad, msg in (("controller.eps", "expected KEY="), ("x=1:2:0", "integer >= 1"),
                     ("x=0:1:3:log", "lo, hi > 0"), ("x=1,,2", "empty value")):
        with pytest.raises(SweepError, match=msg):
            parse_grid(bad)


def test_range_specs():
    a = parse_range("plant.constants.m=0.5:2")
    assert (a.low, a.high, a.log, a.integer) == (0.5, 2.0, False, False)
    assert parse_range("noise.seed=0:100").integer  # an int key draws integers
    assert not parse_range("initial.u=-2:2").integer  # a float key draws floats
    assert parse_range("controller.eps=1e-3:1e-2:log").log
    for bad, msg in (("x=2:1", "lo < hi"), ("x=0:1:log", "lo > 0"), ("x=1", "KEY=lo:hi"),
                     ("noise.seed=0.5:3", "integer ends")):
        with pytest.raises(SweepError, match=msg):
            parse_range(bad)


def test_the_same_seed_gives_the_same_samples():
    axes = [parse_range("plant.constants.m=0.5:2"), parse_range("noise.seed=0:9"),
            parse_range("controller.eps=1e-3:1e-1:log")]
    a, b, c = draw(axes, 200, 7), draw(axes, 200, 7), draw(axes, 200, 8)
    assert a == b and a != c
    m = np.array([p["plant.constants.m"] for p in a])
    assert m.min() >= 0.5 and m.max() <= 2.0
    # 200 uniform draws: the mean is 1.25 +- 3 standard errors (0.433 / sqrt(200) = 0.031)
    assert abs(m.mean() - 1.25) < 3 * 0.433 / math.sqrt(200)
    seeds = [p["noise.seed"] for p in a]
    assert all(isinstance(s, int) and 0 <= s <= 9 for s in seeds) and len(set(seeds)) == 10
    eps = np.log10([p["controller.eps"] for p in a])  # log-uniform: uniform in the exponent
    assert eps.min() >= -3 and eps.max() <= -1 and abs(eps.mean() + 2) < 3 * 0.577 / 14.1


def test_grid_crossed_with_the_same_draws():
    sw = Sweep("numerical", [parse_grid("controller.kind=fadi,abb")],
               [parse_range("initial.u=-1:1")], samples=3, seed=2)
    pts = sw.points()
    assert len(pts) == 6 and [p["point"] for p in pts] == list(range(6))
    first = [p["values"]["initial.u"] for p in pts[:3]]
    second = [p["values"]["initial.u"] for p in pts[3:]]
    assert first == second  # common random numbers across grid points
    assert [p["sample"] for p in pts] == [0, 1, 2, 0, 1, 2]


def test_bad_sweeps_are_refused_before_running():
    cases = [
        (Sweep("numerical"), "nothing to sweep"),
        (Sweep("numerical", ranges=[parse_range("initial.u=0:1")]), "needs --samples"),
        (Sweep("numerical", samples=4), "at least one --range"),
        (Sweep("numerical", [parse_grid("payload.mass=1,2")]), "plant.constants.M0"),
        (Sweep("numerical", [parse_grid("controller.k[7]=1,2")]), "out of range"),
        (Sweep("numerical", [parse_grid("horizon=1,2"), parse_grid("horizon=3")]), "twice"),
        (Sweep("numerical", [parse_grid("horizon=1,2")], metrics=["speed"]), "--metric"),
        (Sweep("numerical", [parse_grid("controller.kind=fadi,7")]),
         "controller.kind = 7: controller.kind: expected a string"),
        (Sweep("numerical", [], [parse_range("controller.reading=0:1")], samples=2),
         "expected a string"),
        (Sweep("numerical", [parse_grid("horizon=1:2:1001"), parse_grid("plant.dt=1:2:1001")]),
         "exceed the limit"),
    ]
    for sw, msg in cases:
        with pytest.raises(SweepError, match=msg):
            sw.check()


def test_indexed_overrides_set_one_entry():
    raw = apply_overrides(load_raw("arm_as_printed"), ["controller.k[1]=7",
                                                       "observer.c[2][0]=4"])
    assert raw["controller"]["k"] == [1.0, 7, 5.0]
    assert raw["observer"]["c"][2] == [4, 0.5]
    with pytest.raises(ScenarioError, match="horizon is not a list"):
        apply_overrides(raw, ["horizon[0]=1"])


# ------------------------------------------------------------------ running ------------------
def test_a_small_grid_gives_one_row_per_point_with_its_parameters():
    sw = Sweep("numerical", [parse_grid("controller.eps=0.001,0.002"),
                             parse_grid("controller.k[0]=1,3")], sets=list(SHORT))
    res = run_sweep(sw, jobs=2)
    assert len(res.rows) == 4 and res.counts() == {"ok": 4}
    got = [(r["controller.eps"], r["controller.k[0]"]) for r in res.rows]
    assert got == [(0.001, 1), (0.001, 3), (0.002, 1), (0.002, 3)]  # first axis slowest
    # each row is the run of its point: the same numbers as fadi-mj run with those --set
    for r in (res.rows[1], res.rows[2]):
        direct = summary_metrics(run_scenario(load("numerical", [
            *SHORT, f"controller.eps={r['controller.eps']}",
            f"controller.k[0]={r['controller.k[0]']}"])))
        assert r["max_abs_u"] == direct["max_abs_u"]
        assert r["abs_error_end"] == direct["abs_error_at"]["end"]
    assert res.rows[0]["max_abs_u"] != res.rows[2]["max_abs_u"]  # eps did change the run


@pytest.mark.slow  # 8-11 s on 2 cores: the quick run's 6-minute budget
def test_parallel_rows_equal_serial_rows():
    sw = Sweep("numerical", [], [parse_range("initial.u=-2:2")], samples=4, seed=5,
               sets=list(SHORT))
    a, b = run_sweep(sw, jobs=1), run_sweep(sw, jobs=2)

    def strip(rows):
        return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows]

    assert strip(a.rows) == strip(b.rows)
    assert len({r["initial.u"] for r in a.rows}) == 4


def test_tasks_mapped_by_any_engine_give_the_same_rows():
    # What README's Ray/Dask recipe relies on: run_point over Sweep.tasks(), here by plain map.
    sw = Sweep("numerical", [parse_grid("controller.k[1]=2,4")], sets=list(SHORT))
    rows = list(map(run_point, sw.tasks()))
    pooled = run_sweep(sw, jobs=2).rows
    assert [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows] == [
        {k: v for k, v in r.items() if k != "wall_time_s"} for r in pooled]


def test_a_diverging_or_invalid_point_is_a_row_not_a_crash():
    # reading = virtual diverges on example 1 at t = 0.744 s (tests/test_numerical_example.py);
    # eps = 0.5 > eps1 = 0.01 violates condition (31) and does not validate.
    sw = Sweep("numerical", [parse_grid("controller.reading=measured,virtual"),
                             parse_grid("controller.eps=0.001,0.5")], sets=["horizon=1"])
    rows = {(r["controller.reading"], r["controller.eps"]): r for r in run_sweep(sw, 2).rows}
    assert rows["measured", 0.001]["status"] == "ok"
    div = rows["virtual", 0.001]
    assert div["status"] == "diverged" and div["bounded"] is False
    assert div["message"].startswith("input u reached 1.03e+06 at t = 0.74568 s")
    assert div["t_end"] == pytest.approx(0.74568)
    for reading in ("measured", "virtual"):
        bad = rows[reading, 0.5]
        assert bad["status"] == "invalid" and "condition 31" in bad["message"]


def test_a_point_whose_plant_cannot_be_built_fails_as_a_row(tmp_path):
    broken = tmp_path / "broken.xml"
    broken.write_text("<mujoco><worldbody><body name='x'></worldbody></mujoco>")
    row = run_point({"scenario": "arm_as_printed", "sets": ["horizon=0.01"], "point": 0,
                     "sample": None, "values": {"plant.model": str(broken)}})
    # the user's MJCF is read when the point's scenario is built: an invalid point, not a
    # failed run
    assert row["status"] == "invalid" and "XML parse error" in row["message"]


def test_shipped_sweeps_load_and_check():
    names = sorted(p.stem for p in SWEEP_DIR.glob("*.toml"))
    assert {"antiwindup", "payload_monte_carlo", "tracking_time"} <= set(names)
    for name in names:
        sw = load_sweep(name)
        assert sw is not None and sw.description
        sw.check()
    aw = load_sweep("antiwindup")
    assert len(aw.points()) == 12  # 2 scenarios x omega on/off x 3 anti-windups
    assert load_sweep("arm_dawson") is None  # a scenario, not a sweep


def test_cli_writes_the_table_and_says_what_went_wrong(tmp_path, capsys):
    out = tmp_path / "sw"
    rc = main(["sweep", "numerical", "--set", "horizon=0.05", "--grid",
               "controller.reading=measured,virtual", "--range", "initial.u=-1:1",
               "--samples", "2", "--seed", "3", "--jobs", "2", "--out", str(out),
               "--no-progress"])
    assert rc == 0
    with open(out / "sweep.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 4
    assert [r["controller.reading"] for r in rows] == ["measured"] * 2 + ["virtual"] * 2
    assert rows[0]["initial.u"] == rows[2]["initial.u"] != rows[1]["initial.u"]
    assert {"status", "rms_error", "max_abs_u", "saturated_fraction", "message"} <= set(rows[0])
    info = json.loads((out / "sweep.json").read_text())
    assert info["points"] == info["done"] == 4 and info["sweep"]["seed"] == 3
    pq = pytest.importorskip("pyarrow.parquet")
    table = pq.read_table(out / "sweep.parquet")
    assert table.num_rows == 4 and table.column("initial.u").to_pylist()[0] == pytest.approx(
        float(rows[0]["initial.u"]))
    assert (out / "sweep.rrd").stat().st_size > 0
    for argv, msg in (
        (["sweep", "numerical", "--grid", "payload.mass=1,2"], "plant.constants.M0"),
        (["sweep", "numerical", "--range", "initial.u=0:1"], "needs --samples"),
        (["sweep", "nonexistent_thing", "--grid", "horizon=1,2"], "nor is it a sweep file"),
        (["sweep", "numerical", "--grid", "horizon=1,2", "--timing", "--jobs", "1"],
         "needs J >= 2"),
    ):
        capsys.readouterr()
        assert main(argv) == 2
        assert msg in capsys.readouterr().err


def test_an_interrupt_while_the_workers_stop_keeps_the_finished_rows(monkeypatch):
    # N1: Ctrl-C landing in the engine's clean-up (joining the workers after the last row)
    # used to escape into run_sweep's "nothing has run" branch: every row was dropped.
    from fadi_mj.studies.sweep import local

    real_stop, calls = local._stop, []

    def interrupted_stop(workers, now):
        calls.append(now)
        if len(calls) == 1:
            raise KeyboardInterrupt
        real_stop(workers, now)

    monkeypatch.setattr(local, "_stop", interrupted_stop)
    sw = Sweep("numerical", [parse_grid("initial.u=0.1,0.2")], [],
               sets=["horizon=0.001", "output.kernel=python"])
    res = run_sweep(sw, jobs=2)
    assert res.interrupted and len(res.rows) == 2  # both finished before the interrupt
    assert {r["status"] for r in res.rows} == {"ok"}
    assert calls == [False, True]  # a graceful stop, interrupted: then terminated at once


def test_an_interrupted_sweep_keeps_the_finished_rows(tmp_path):
    # A real SIGTERM to a real sweep: 400 points of 0.3 s of example 1 (30,000 steps, ~0.1 s
    # each after the workers' start-up); the signal lands once two points have finished.
    import os
    import signal
    import subprocess
    import sys

    from tests.conftest import ROOT as ROOT_DIR

    out = tmp_path / "s"
    proc = subprocess.Popen([sys.executable, "-m", "fadi_mj.cli", "sweep", "numerical",
                             "--set", "horizon=0.3", "--range", "initial.u=-1:1", "--samples",
                             "400", "--jobs", "2", "--out", str(out), "--no-record",
                             "--keep-trajectories"],
                            cwd=ROOT_DIR, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline().startswith("fadi-mj sweep: numerical | 400 points")
    wait_for_points(out, 2, proc)  # the workers may compile first (cold caches: ~20 s)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 143, stderr
    assert "interrupted (SIGTERM)" in stderr and "Traceback" not in stderr
    info = json.loads((out / "sweep.json").read_text())
    with open(out / "sweep.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert info["interrupted"] and 0 < len(rows) == info["done"] < 400
    assert {r["status"] for r in rows} == {"ok"}  # only finished points, none cut short
    assert not [f for f in os.listdir(out) if f.startswith(".")]  # no temporaries left


def test_a_sweep_file_may_sweep_whole_tables(tmp_path):
    # A grid value that is an inline table (system.constants), written back as TOML for the
    # point's override: the model's and plant's payload mass become 0.5 and 2 kg.
    f = tmp_path / "tables.toml"
    f.write_text('[sweep]\nscenario = "arm_as_printed"\ndescription = "d"\n'
                 '[sweep.grid]\n"system.constants" = [{m = 0.5}, {m = 2.0}]\n')
    sw = load_sweep(str(f))
    sw.check()
    tasks = sw.tasks()
    assert [t["values"]["system.constants"] for t in tasks] == [{"m": 0.5}, {"m": 2.0}]
    from fadi_mj.scenario import toml_value

    # the override run_point builds from the value, loaded as a worker would load it
    text = toml_value(tasks[1]["values"]["system.constants"])
    sc = load("arm_as_printed", [f"system.constants={text}"])
    assert sc.true.params.m == 2.0


# ------------------------------------------------------------------ lost workers, engines ----
def _sweep_children() -> list[int]:
    """The pids of this process's spawned sweep workers (from /proc: no psutil)."""
    import os
    from pathlib import Path

    me, out = os.getpid(), []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            cmd = (d / "cmdline").read_bytes()
        except (OSError, IndexError, ValueError):
            continue
        if ppid == me and b"spawn_main" in cmd:
            out.append(int(d.name))
    return out


def _strip(rows):
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows]


def test_a_worker_killed_mid_sweep_costs_only_its_point():
    # SIGKILL (what the out-of-memory killer sends) to one of the two workers once two rows
    # are in: the point it was running is run again on a fresh worker, every row is there.
    import os
    import signal

    sw = Sweep("numerical", [], [parse_range("initial.u=-1:1")], samples=12, seed=4,
               sets=["horizon=0.8"])
    killed: list[int] = []

    def progress(done, total, row):
        if done == 2 and not killed:
            pids = _sweep_children()
            assert len(pids) == 2
            os.kill(pids[0], signal.SIGKILL)
            killed.append(pids[0])

    res = run_sweep(sw, jobs=2, progress=progress)
    assert killed and not res.interrupted
    assert [r["point"] for r in res.rows] == list(range(12))
    assert res.counts() == {"ok": 12}
    # the loss is reported: that worker, that signal, its point run again
    assert [(ev["worker"], ev["rerun"]) for ev in res.lost] == [(f"pid {killed[0]}", True)]
    assert res.lost[0]["cause"] == "killed by SIGKILL (as the out-of-memory killer does)"
    # and the point run again is the same run as on an undisturbed worker
    p = res.lost[0]["point"]
    assert _strip([res.rows[p]]) == _strip([run_point(sw.tasks()[p])])


KILLER = '''
import multiprocessing
import os
import signal

from fadi_mj.domains.numerical.model import NumericalParameters, numerical_system


def make(constants):
    # die = 1: kill the worker process building the point (never the test's own process)
    if constants.get("die") and multiprocessing.parent_process() is not None:
        os.kill(os.getpid(), signal.SIGKILL)
    return numerical_system(NumericalParameters(
        **{k: v for k, v in constants.items() if k != "die"}))
'''


def test_a_point_that_keeps_killing_its_worker_is_a_failed_row(tmp_path):
    (tmp_path / "killer.py").write_text(KILLER)
    scen = tmp_path / "killer.toml"
    scen.write_text('extends = "numerical"\nhorizon = 0.05\n[system]\nkind = "killer:make"\n'
                    'constants = { gamma1 = 2.5, gamma2 = 1.6, M = 10.0, die = 0 }\n')
    sw = Sweep(str(scen), [parse_grid("system.constants.die=0,1,0")], trust_code=True)
    res = run_sweep(sw, jobs=2, retries=1)
    assert [r["status"] for r in res.rows] == ["ok", "failed", "ok"]
    bad = res.rows[1]
    assert bad["message"].startswith("the worker running this point was lost 2 times (last: "
                                     "worker process ")
    assert "killed by SIGKILL" in bad["message"] and bad["message"].endswith("not run again")
    assert [(ev["point"], ev["rerun"]) for ev in res.lost] == [(1, True), (1, False)]
    assert bad["message"].split("worker process ")[1].split(",")[0] == \
        res.lost[-1]["worker"].removeprefix("pid ")


def test_an_interrupt_before_the_first_row_writes_an_empty_table(tmp_path):
    # SIGTERM while the workers are still starting: no row yet, and still a table, a
    # sweep.json and exit 143 (it was TypeError: 'int' object is not iterable).
    import signal
    import subprocess
    import sys

    from tests.conftest import ROOT as ROOT_DIR

    out = tmp_path / "s"
    proc = subprocess.Popen([sys.executable, "-m", "fadi_mj.cli", "sweep", "numerical",
                             "--set", "horizon=0.3", "--grid", "initial.u=0,1,2,3",
                             "--jobs", "2", "--out", str(out)],
                            cwd=ROOT_DIR, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline().startswith("fadi-mj sweep: numerical | 4 points")
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 143, stderr
    assert "Traceback" not in stderr and "interrupted (SIGTERM): 0 of 4 points" in stderr
    assert "0/4 points (none finished)" in stdout
    info = json.loads((out / "sweep.json").read_text())
    assert info["interrupted"] and info["done"] == 0
    with open(out / "sweep.csv") as fh:
        assert list(csv.DictReader(fh)) == []


def test_dask_without_the_extra_says_how_to_install_it(monkeypatch, capsys):
    import sys

    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed fails
    assert main(["sweep", "numerical", "--grid", "horizon=0.01,0.02", "--engine", "dask",
                 "--no-progress"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1
    assert 'pip install "fadi-mj[dask]"' in err
    with pytest.raises(SweepError, match=r'pip install "fadi-mj\[dask\]"'):
        run_sweep(Sweep("numerical", [parse_grid("horizon=0.01")]), engine="dask")


def test_engine_options_are_checked(capsys):
    sw = Sweep("numerical", [parse_grid("horizon=0.01")])
    with pytest.raises(SweepError, match="--engine 'ray'"):
        run_sweep(sw, engine="ray")
    with pytest.raises(SweepError, match="--scheduler needs --engine dask"):
        run_sweep(sw, scheduler="tcp://127.0.0.1:8786")
    assert main(["sweep", "numerical", "--grid", "horizon=0.01", "--scheduler",
                 "tcp://127.0.0.1:8786"]) == 2
    assert "--scheduler needs --engine dask" in capsys.readouterr().err


def test_the_sweep_module_and_the_cli_import_without_dask():
    # the extra stays optional: nothing of dask is imported until a sweep runs on it
    import subprocess
    import sys

    from tests.conftest import ROOT as ROOT_DIR

    code = ("import sys, fadi_mj.studies.sweep, fadi_mj.cli; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')))")
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT_DIR, capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0 and p.stdout.strip() == "[]", p.stderr


@pytest.mark.slow  # 8-11 s on 2 cores: the quick run's 6-minute budget
def test_kept_trajectories_are_the_points_runs(tmp_path):
    # --keep-trajectories: points/<point>/trajectory.npz and summary.json, as fadi-mj run
    # writes them; the rows are those of a sweep that keeps nothing
    out = tmp_path / "sw"
    assert main(["sweep", "numerical", "--set", "horizon=0.05", "--grid",
                 "controller.eps=0.001,0.5", "--grid", "output.divergence_bound=1e6,100",
                 "--jobs", "2", "--out", str(out), "--keep-trajectories", "--no-progress",
                 "--no-record"]) == 0
    with open(out / "sweep.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["status"] for r in rows] == ["ok", "diverged", "invalid", "invalid"]
    assert sorted(p.name for p in (out / "points").iterdir()) == ["0", "1"]  # runs only
    for r in rows[:2]:
        folder = out / "points" / r["point"]
        summary = json.loads((folder / "summary.json").read_text())
        assert summary["status"] == r["status"]
        assert summary["max_abs_u"] == pytest.approx(float(r["max_abs_u"]), rel=1e-15)
        with np.load(folder / "trajectory.npz") as z:
            # every step, t = 0 included, up to the end or the divergence
            assert z["t"].shape == (summary["steps"] + 1, 1)
            assert z["t"][-1, 0] == pytest.approx(summary["t_end"])
            assert np.max(np.abs(z["u"])) == summary["max_abs_u"]
    plain = run_sweep(Sweep("numerical", [parse_grid("controller.eps=0.001,0.5"),
                                          parse_grid("output.divergence_bound=1e6,100")],
                            sets=["horizon=0.05"]), jobs=2)
    assert [r["max_abs_u"] for r in plain.rows[:2]] == [float(r["max_abs_u"]) for r in rows[:2]]


# ------------------------------------------------------------------ tracking -----------------
def _point(sets):
    return run_point({"scenario": "numerical", "sets": sets, "point": 0, "sample": None,
                      "values": {}})


def test_a_row_says_whether_tracking_held():
    # Example 1 regulates x1 to 0: its RMS error over [2 s, end] is 0.148 over [2, 2.5] s (x1
    # still settling) and 0.0398 over [2, 10] s (tests/test_numerical_example.py). The runs
    # are deterministic; 1e-3 relative leaves room for another libm. The default tolerance
    # (0.1) lies between the two: the short run lost tracking, the whole one held it.
    short, whole = _point(["horizon=2.5"]), _point(["horizon=10"])
    assert short["rms_error"] == pytest.approx(0.14825, rel=1e-3)
    assert whole["rms_error"] == pytest.approx(0.039807, rel=1e-3)
    assert short["status"] == whole["status"] == "ok"
    assert short["bounded"] and whole["bounded"]  # "bounded" alone would call both fine
    assert (short["tracking"], whole["tracking"]) == ("lost", "held")
    assert short["tracking_tolerance"] == whole["tracking_tolerance"] == 0.1
    # the tolerance is a scenario key: at 0.2 the short run holds
    assert _point(["horizon=2.5", "output.tracking_tolerance=0.2"])["tracking"] == "held"
    # not judged: a run that ends before the window (no rms_error), a row that is not ok
    assert _point(["horizon=1"])["tracking"] == "-"
    bad = _point(["controller.eps=0.5"])
    assert bad["status"] == "invalid" and bad["tracking"] == "-"
    with pytest.raises(ScenarioError, match=r"output.tracking_tolerance: must be > 0"):
        load("numerical", ["output.tracking_tolerance=0"])


def test_all_ok_but_tracking_lost_is_said_in_the_table_json_and_csv(tmp_path, capsys):
    # The same 2.5 s run of example 1 (RMS error 0.148, above) judged at two tolerances: every
    # row is ok, one lost tracking; the summary, sweep.json and sweep.csv must say so.
    out = tmp_path / "sw"
    rc = main(["sweep", "numerical", "--set", "horizon=2.5", "--grid",
               "output.tracking_tolerance=0.1,0.2", "--jobs", "1", "--out", str(out),
               "--no-progress", "--no-record"])
    assert rc == 0
    text = capsys.readouterr().out
    lines = {ln.split()[0]: ln for ln in text.splitlines() if ln.startswith("  0.")}
    assert lines["0.1"].endswith("1 ok (1 lost tracking)") and lines["0.2"].endswith("1 ok")
    assert "2/2 points (2 ok (1 lost tracking))" in text
    info = json.loads((out / "sweep.json").read_text())
    assert info["status"] == {"ok": 2} and info["tracking"] == {"held": 1, "lost": 1}
    with open(out / "sweep.csv") as fh:
        rows = list(csv.DictReader(fh))
    head = list(rows[0])
    assert head.index("tracking") == head.index("bounded") + 1
    assert [(r["status"], r["tracking"]) for r in rows] == [("ok", "lost"), ("ok", "held")]
    assert float(rows[0]["rms_error"]) == pytest.approx(0.14825, rel=1e-3)


# ------------------------------------------------------------------ the figure ---------------
def test_swept_keys_and_metrics_have_units():
    from fadi_mj.studies.sweep import units

    u = units(load_sweep("payload_monte_carlo"))
    # the arm's constants as its domain documents them, errors in the output's unit (rad),
    # u in the input's (V); strings and fractions have none
    assert (u["plant.constants.M0"], u["plant.constants.B0"]) == ("kg", "N m s/rad")
    assert (u["rms_error"], u["max_abs_u"], u["t_end"]) == ("rad", "V", "s")
    assert u["controller.antiwindup"] == u["saturated_fraction"] == ""
    u = units(Sweep("arm_as_printed", [parse_grid("controller.k[0]=1,2"),
                                       parse_grid("reference.dy=0,1")]))
    assert (u["controller.k[0]"], u["reference.dy"]) == ("1/s", "rad / s")
    assert units(Sweep("numerical", [parse_grid("initial.u=1,2")]))["rms_error"] == ""  # "1"
    # every constant its domain declares: the first of a list once had none ("l1, l2 [m]")
    u = units(Sweep("two_link_track", [parse_grid("plant.constants.l1=0.2,0.3"),
                                       parse_grid("system.constants.N1=100,111")]))
    assert (u["plant.constants.l1"], u["system.constants.N1"]) == ("m", "")


@pytest.mark.extras
def test_the_figure_axes_carry_units(tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    import matplotlib.pyplot as plt

    from fadi_mj.studies.sweep import SweepResult, columns, plot

    sw = Sweep("arm_as_printed", [parse_grid("plant.constants.M0=0.3,0.4,0.5")],
               sets=["horizon=0.01"], metrics=["rms_error", "max_abs_u"])
    rows = [{"point": i, "sample": None, "plant.constants.M0": m, "status": "ok",
             "rms_error": 0.01 * (i + 1), "max_abs_u": 5.0 + i, "saturated_fraction": 0.0}
            for i, m in enumerate((0.3, 0.4, 0.5))]
    res = SweepResult(rows, columns(rows, sw.keys()), 1, 0.1)
    figs = []
    monkeypatch.setattr(plt, "close", lambda fig: figs.append(fig))
    assert plot(res, sw, tmp_path / "sweep.png") == tmp_path / "sweep.png"
    axes = figs[0].axes
    assert [a.get_ylabel() for a in axes] == ["rms_error [rad]", "max_abs_u [V]"]
    assert axes[-1].get_xlabel() == "plant.constants.M0 [kg]"


def test_a_sweep_without_matplotlib_says_so_in_one_line(tmp_path, monkeypatch, capsys):
    import builtins
    import importlib

    real = builtins.__import__

    def no_matplotlib(name, *a, **k):
        if name.split(".")[0] == "matplotlib":
            raise ImportError(f"No module named {name!r}")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_matplotlib)
    monkeypatch.setattr(importlib, "import_module", lambda name: no_matplotlib(name))
    out = tmp_path / "sw"
    assert main(["sweep", "numerical", "--set", "horizon=0.05", "--grid", "initial.u=0,1",
                 "--jobs", "1", "--out", str(out), "--no-progress", "--no-record"]) == 0
    err = [ln for ln in capsys.readouterr().err.splitlines() if "matplotlib" in ln]
    assert err == ['fadi-mj: warning: sweep.png needs matplotlib, which is not installed: '
                   'pip install "fadi-mj[plots]"; no sweep.png']
    assert (out / "sweep.csv").is_file() and not (out / "sweep.png").exists()


def test_the_sweeps_help_gives_the_dask_timeouts_it_uses():
    # The help text writes the two defaults out (the CLI does not import the engine to
    # start); this keeps it true.
    from fadi_mj.cli import _parser
    from fadi_mj.studies.sweep.dask import CONNECT_TIMEOUT_S, WORKERS_TIMEOUT_S

    sub = next(a for a in _parser()._actions if a.choices and "sweep" in a.choices)
    text = " ".join(sub.choices["sweep"].format_help().split())
    assert f"answer within {CONNECT_TIMEOUT_S:g} s" in text
    assert f"exit 2 (default {WORKERS_TIMEOUT_S:g})" in text


def test_workers_timeout_without_a_scheduler_or_not_positive_is_one_line(capsys):
    # It would be silently ignored without a scheduler (the local engine and the embedded
    # cluster start their own workers); a value <= 0 s or nan is refused before any run.
    base = ["sweep", "numerical", "--grid", "initial.u=0,1", "--no-progress"]
    assert main([*base, "--workers-timeout", "5"]) == 2
    assert capsys.readouterr().err == ("fadi-mj: --workers-timeout needs a scheduler "
                                       "(--engine dask --scheduler ADDRESS, or "
                                       "$DASK_SCHEDULER_ADDRESS)\n")
    pytest.importorskip("distributed")
    for bad in ("0", "-1", "nan"):
        assert main([*base, "--engine", "dask", "--scheduler", "tcp://127.0.0.1:9",
                     "--workers-timeout", bad]) == 2
        assert capsys.readouterr().err.startswith("fadi-mj: --workers-timeout must be > 0 s")
