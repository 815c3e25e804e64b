"""``fadi-mj compare``: runs every combination, writes comparison.json and an overlaid recording."""

from __future__ import annotations

import json

import rerun.chunk as rrc


def test_compare_mujoco_and_analytic_under_fadi(cli, tmp_path):
    out = tmp_path / "c"
    p = cli("compare", "arm_as_printed", "--controllers", "fadi", "--set", "horizon=1",
            "--out", str(out))
    assert p.returncode == 0, p.stderr
    res = json.loads((out / "comparison.json").read_text())
    assert set(res["runs"]) == {"run/mujoco/fadi", "run/analytic/fadi"}
    pair = res["pairs"]["run/mujoco/fadi vs run/analytic/fadi"]
    # Identical controller and discretization; the plants differ by the O(dt) motor and mount
    # coupling only (1.8e-5 rad over 20 s, see test_arm_closed_loop): 1e-4 rad bounds it.
    assert pair["x1_theta"]["max"] < 1e-4
    assert pair["u"]["max"] < 0.1
    lines = p.stdout.splitlines()  # the table says its units: the output's, the input's
    head = next(i for i, ln in enumerate(lines) if "rms error" in ln)
    assert lines[head + 1].split() == ["[rad]", "[V]", "[fraction]"]
    assert "max |d x1_theta| = " in p.stdout and " rad, max |d u| = " in p.stdout
    paths = {ch.entity_path for ch in rrc.RrdReader(str(out / "recording.rrd")).stream()}
    assert "/run/mujoco/fadi/states/x1/true" in paths
    assert "/run/analytic/fadi/states/x1/true" in paths
    assert "/diff/mujoco_minus_analytic/fadi/x1" in paths


def test_compare_refuses_unknown_plants(cli, tmp_path):
    p = cli("compare", "numerical", "--plants", "gazebo", "--out", str(tmp_path / "x"))
    assert p.returncode == 2
    assert p.stderr.strip() == ("fadi-mj: --plants: gazebo not in analytic (the plants of "
                                "system 'numerical')")


def test_compare_reports_the_perfect_tracking_voltage(cli, tmp_path):
    out = tmp_path / "d"
    p = cli("compare", "arm_dawson", "--controllers", "fadi", "--plants", "analytic",
            "--set", "horizon=0.5", "--no-record", "--out", str(out))
    assert p.returncode == 0, p.stderr
    v = json.loads((out / "comparison.json").read_text())["perfect_tracking_voltage"]
    assert v["set"] == "dawson1994" and v["max_abs_V"] > v["M"]
    assert "a perfect tracker (model inverted along y_r) needs" in p.stdout


def test_a_dimensionless_state_is_named_once_and_printed_without_a_unit(capsys):
    # compare of example 1 printed "max |d x1_x1| = 1.21 1": the state's label repeated its
    # default name, and the dimensionless unit "1" stood after the number.
    from fadi_mj.cli import main

    assert main(["compare", "numerical", "--set", "horizon=0.05", "--set",
                 "output.kernel=python", "--no-record"]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines()
                if ln.startswith("  run/analytic/fadi vs run/analytic/abb: "))
    import re

    number = r"[0-9.]+(e[+-][0-9]+)?"
    assert re.fullmatch(rf"  run/analytic/fadi vs run/analytic/abb: max \|d x1\| = {number}, "
                        rf"max \|d u\| = {number}", line), line
