"""The contract of ``fadi-mj bench --json`` (no timing is asserted: speed belongs in the
benchmark's own output): the keys exist and the ratios are the quotients they claim."""

from __future__ import annotations

import json

import pytest


@pytest.mark.slow
def test_bench_prints_the_documented_json(cli):
    p = cli("bench", "--json", "--steps", "200", "--repeats", "1")
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    for key in ("closed_loop_over_mj_step", "analytic_step_us", "analytic_arm_step_us",
                "analytic_whole_step_us", "analytic_arm_whole_step_us",
                "mujoco_closed_loop_step_us", "bare_mj_step_us", "recording_overhead_ratio",
                "run_overhead_ratio", "python_over_compiled", "user_system_over_builtin",
                "two_link_closed_loop_over_mj_step", "native_mj_step_us",
                "closed_loop_over_native_mj_step", "writing_over_npsave",
                "new_expression_start_s", "new_expression_inlined_start_s",
                "six_joint_closed_loop_over_mj_step", "six_joint_twin_step_us",
                "six_joint_twin_step_over_native_mj_step"):
        assert r[key] > 0, key
    assert r["closed_loop_over_native_mj_step"] == pytest.approx(
        r["mujoco_closed_loop_step_us"] / r["native_mj_step_us"])
    assert r["writing_over_npsave"] == pytest.approx(r["writing_s"] / r["npsave_s"])
    assert r["deflate_over_stored_time"] == pytest.approx(r["deflate_writing_s"] / r["writing_s"])
    assert 0 < r["deflate_over_stored_size"] < 1  # deflate never grows these arrays
    assert r["run_overhead_over_floor"] == pytest.approx(
        r["run_overhead_ratio"] - r["run_floor_ratio"])
    assert r["six_joint_closed_loop_over_mj_step"] == pytest.approx(
        r["six_joint_closed_loop_step_us"] / r["six_joint_bare_mj_step_us"])
    assert r["six_joint_twin_step_over_native_mj_step"] == pytest.approx(
        r["six_joint_twin_step_us"] / r["six_joint_native_mj_step_us"])
    assert r["closed_loop_over_mj_step"] == pytest.approx(
        r["mujoco_closed_loop_step_us"] / r["bare_mj_step_us"])
    assert r["recording_overhead_ratio"] == pytest.approx(
        r["mujoco_whole_run_recording_step_us"] / r["mujoco_whole_run_step_us"])
    assert r["run_overhead_ratio"] == pytest.approx(r["run_process_s"] / r["run_loop_s"])
    assert r["run_writing_s"] == pytest.approx(
        r["run_process_s"] - r["run_start_s"] - r["run_loop_s"])
    assert r["run_floor_ratio"] == pytest.approx(
        (r["run_floor_s"] + r["run_loop_s"]) / r["run_loop_s"])
    assert r["user_system_over_builtin"] == pytest.approx(
        r["user_system_step_us"] / r["analytic_arm_step_us"])
    assert r["two_link_closed_loop_over_mj_step"] == pytest.approx(
        r["two_link_closed_loop_step_us"] / r["two_link_bare_mj_step_us"])
    # the film of the whole run is timed where this machine can film (the [video] extra and
    # EGL or OSMesa), else the bench says why not
    if r["video_overhead_ratio"] is not None:
        assert r["video_overhead_ratio"] == pytest.approx(
            r["mujoco_whole_run_video_step_us"] / r["mujoco_whole_run_recording_step_us"])
        assert r["video_overhead_ratio"] > 1  # rendering and encoding are never free
    else:
        assert r["video"].startswith("not measured: --video:")
    # stderr is a pipe here, not a terminal: no bar and no control characters in it (the bar
    # on a terminal: tests/test_progress.py)
    assert "\r" not in p.stderr and "cases" not in p.stderr
