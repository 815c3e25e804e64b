"""``fadi-mj benchmark``: its runs, the robustness column's common random numbers, its files,
and its bad input."""

from __future__ import annotations

import csv
import json

import pytest

import fadi_mj
from fadi_mj.studies import benchmark as B


def test_the_monte_carlo_draws_are_common_to_every_controller():
    # one draw per sample, the same for every family and controller (common random numbers):
    # the tasks of two controllers differ in controller.kind alone
    todo = B.tasks([B.FAMILIES[2]], ("fadi", "ladrc"), samples=2, seed=7)
    by = {}
    for t in todo:
        lab = t["labels"]
        by.setdefault((lab["plant"], t["sample"]), {})[lab["controller"]] = t["sets"]
    for sets in by.values():
        assert sets["fadi"] == [s for s in sets["ladrc"] if s != 'controller.kind="ladrc"']
    # the payload scaled on the MuJoCo plant only (the family's first), M0 x U[0.5, 1.5]
    draws = B._draws(2, 7)
    m0 = fadi_mj.load("arm_as_printed").true.params.M0
    sample1 = by[("mujoco", 1)]["fadi"]
    assert f"plant.constants.M0={m0 * draws[0][0]!r}" in sample1
    assert not any(k == 1 for (p, k) in by if p == "analytic")
    assert all(0.5 <= f <= 1.5 for d in draws for f in d)
    # the shipped run scales its disturbances by 1.0: the same expression shape as the draws'
    assert any(s.startswith("disturbance.d=") and "1.0*(" in s for s in by[("mujoco", 0)]["fadi"])


def test_a_small_benchmark_writes_its_table_and_files(tmp_path):
    # two families, two controllers, one Monte Carlo sample, 50 ms uncompiled: every row ran,
    # the table has a line per family, plant and controller, and the files say the same
    res = fadi_mj.benchmark(tmp_path, samples=1, controllers=["fadi", "pid"],
                            families=["ex1", "arm"], horizon=0.05, jobs=1, kernel="python",
                            figures=False)
    rows = res["rows"]
    assert len(rows) == 2 * (2 + 2 + 1)  # ex1 (1 plant, +1 sample), arm (2 plants, +1 on mujoco)
    assert {r["status"] for r in rows} == {"ok"}
    lines = {(x["family"], x["plant"], x["controller"]): x for x in res["table"]}
    assert set(lines) == {(f, p, c) for f, ps in (("ex1", ["analytic"]),
                                                   ("arm", ["mujoco", "analytic"]))
                          for p in ps for c in ("fadi", "pid")}
    assert lines[("arm", "mujoco", "pid")]["mc_samples"] == 1
    assert lines[("arm", "analytic", "pid")]["mc_samples"] == 0
    # every metric is there: |e| at 1 s is None over 50 ms; energy and chattering are not
    line = lines[("arm", "mujoco", "fadi")]
    assert line["abs_error_1"] is None and line["control_energy"] > 0 and line["chattering"] > 0
    data = json.loads((tmp_path / "benchmark.json").read_text())
    assert len(data["rows"]) == len(rows) and data["meta"]["draws"] == [list(d) for d in
                                                                         B._draws(1, 0)]
    with (tmp_path / "benchmark.csv").open() as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == len(lines)
    assert float(table[0]["control_energy"]) == pytest.approx(res["table"][0]["control_energy"])
    from fadi_mj.recording import load_recording

    rec = load_recording(tmp_path / "benchmark.rrd")
    assert set(rec.select("benchmark/arm/mujoco/*/error/y1")) == {
        "benchmark/arm/mujoco/fadi/error/y1", "benchmark/arm/mujoco/pid/error/y1"}


@pytest.mark.parametrize("args,words", [
    (["--families", "arm,nope"], "--families: nope: choose from ex1"),
    (["--controllers", "fadi,lqr"], "--controllers: lqr: choose from fadi, abb, ladrc"),
    (["--samples", "-1"], "--samples: must be >= 0"),
    (["--horizon", "0"], "--horizon: must be > 0 s"),
    (["--scheduler", "tcp://x:1"], "--scheduler needs --engine dask"),
])
def test_bad_benchmark_input_is_one_line(capsys, tmp_path, args, words):
    from fadi_mj import cli

    assert cli.main(["benchmark", *args, "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err, err
    assert not (tmp_path / "b").exists()


def test_an_earlier_benchmarks_runs_are_not_read(tmp_path):
    # a run folder left by an earlier benchmark in the same --out (a point that this one
    # does not reach) is removed before the runs start, so the figures read this one's only
    stale = tmp_path / "runs" / "999"
    stale.mkdir(parents=True)
    (stale / "trajectory.npz").write_bytes(b"an earlier benchmark's")
    fadi_mj.benchmark(tmp_path, samples=0, controllers=["pid"], families=["ex1"],
                      horizon=0.01, jobs=1, kernel="python", figures=False, record=False)
    assert not stale.exists()
