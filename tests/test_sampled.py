"""Control as a drive runs it (fadi_mj/sampled.py, docs/SAMPLED.md): the controller's own
rate with the input held between samples, a computation delay, sensors and a PWM actuator;
each checked against what it must do, sample by sample, on the uncompiled path (the compiled
loop runs the same functions: the slow test at the end)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import fadi_mj
from fadi_mj.scenario import builtin_names

ARM = "arm_as_printed"


def _run(over, name=ARM, horizon=0.02, **kw):
    sc = fadi_mj.load(name, {"horizon": horizon, **over})
    return sc, fadi_mj.run(sc, kernel="python", raise_on_divergence=False, **kw)


def test_every_shipped_scenario_runs_the_loop_it_ran_before():
    # nothing of the sampled loop is on by default: each shipped scenario builds the loop
    # without SAMPLED (the goldens of tests/test_numerics.py hold its bits)
    for name in builtin_names():
        assert not fadi_mj.load(name).sampling.active, name
    # a rate equal to the plant's step rate is the same loop too
    assert not fadi_mj.load(ARM, {"controller.rate": 1e4}).sampling.active


def test_the_input_is_held_between_samples_and_the_controller_steps_at_its_rate():
    sc, r = _run({"controller.rate": 1000.0})
    assert r.meta["control_every"] == 10 and r.meta["control_rate_hz"] == pytest.approx(1e3)
    ua, omega = r.u_applied[:, 0], r.controller["omega"][:, 0]
    blocks = ua[: ua.size // 10 * 10].reshape(-1, 10)
    assert np.all(blocks == blocks[:, :1])  # zero-order hold over each 1 ms
    assert not np.all(blocks[:, 0] == blocks[0, 0])  # and it does change at the samples
    # the controller's arrays are its samples, held: the nine rows after a sample repeat it
    # (its state, what it read, its u, its estimates), and they change at the samples
    for a in (omega, r.x_meas[:, 2], r.u[:, 0], r.controller["z"][:, 0], r.d_hat[:, 0]):
        held = a[: a.size // 10 * 10].reshape(-1, 10)
        assert np.all(held == held[:, :1])
    assert not np.all(omega[::10] == omega[0])
    np.testing.assert_array_equal(r.samples, np.arange(0, r.t.shape[0], 10))
    # the plant still steps at 1e-4 s: its state changes between samples
    assert np.all(np.diff(r.x[:10, 2]) != 0)


def test_the_delay_applies_each_input_d_samples_after_it_was_computed():
    # FADI's applied input at a sample is sat(u) at that sample; with d = 2 the plant holds
    # it from two samples later (and u0 before), quantized by nothing
    sc, r = _run({"controller.rate": 2000.0, "controller.delay_samples": 2})
    M = sc.nominal.system.limits[0]
    s = r.samples
    cmd = np.clip(r.u[s, 0], -M, M)
    np.testing.assert_array_equal(r.u_applied[s[2:], 0], cmd[:-2])
    assert np.all(r.u_applied[s[:2], 0] == cmd[0])  # the input held before the loop started


def test_a_delayed_baseline_holds_the_initial_input_until_its_first_input_comes_out():
    # LADRC computes its input from the sample it is at: with d = 2 the plant holds initial.u
    # (0 V) over the first two samples, not the first computed input
    sc, r = _run({"controller.kind": "ladrc", "controller.rate": 2000.0,
                  "controller.delay_samples": 2})
    s = r.samples
    assert np.all(r.u_applied[s[:2], 0] == 0.0) and r.u[0, 0] != 0.0
    np.testing.assert_array_equal(r.u_applied[s[2:], 0], np.clip(r.u[s, 0], -10, 10)[:-2])


def test_the_current_sensors_draws_are_not_the_scenarios_noise():
    # noise.seed and sensors.seed both 0: the two streams must still differ (the sensor's is
    # seeded 2^32 + seed); the sample correlation of 2000 independent draws is ~0.02
    sc, r = _run({"noise.n": ["1e-3*randn()", "0", "0"], "sensors.current": True,
                  "sensors.current_noise": 1e-3, "sensors.current_bits": 16}, horizon=0.2)
    a = r.x_meas[:, 0] - r.x[:, 0]
    b = r.x_meas[:, 2] - r.x[:, 2]
    assert abs(np.corrcoef(a, b)[0, 1]) < 0.2


def test_an_encoder_reads_whole_counts():
    counts = 1024
    sc, r = _run({"sensors.encoder": True, "sensors.encoder_counts": counts})
    q = 2 * math.pi / counts
    k = r.x_meas[:, 0] / q
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)  # a whole number of counts
    err = r.x[:, 0] - r.x_meas[:, 0]
    assert np.all((err >= 0) & (err < q))  # floor: the edges passed
    # on the motor's shaft behind a 50:1 gear, 50 times finer at the link
    sc, r = _run({"sensors.encoder": True, "sensors.encoder_counts": counts,
                  "sensors.encoder_mount": "motor", "sensors.gear_ratio": 50.0})
    assert sc.sampling.encoders[0].step == pytest.approx(q / 50)


def test_the_velocity_estimate_is_the_filtered_encoder_difference():
    sc, r = _run({"controller.rate": 5000.0, "sensors.encoder": True,
                  "sensors.velocity": True, "sensors.velocity_cutoff": 300.0}, horizon=0.05)
    s = r.samples
    h = 2e-4
    a = 1 - math.exp(-2 * math.pi * 300.0 * h)
    p, v = r.x_meas[s, 0], r.x_meas[s, 1]
    want = np.zeros_like(v)
    for k in range(1, v.size):  # v_k = v_(k-1) + a ((p_k - p_(k-1))/h - v_(k-1)), v_0 = 0
        want[k] = want[k - 1] + a * ((p[k] - p[k - 1]) / h - want[k - 1])
    np.testing.assert_allclose(v, want, rtol=0, atol=1e-12)
    assert np.any(v != r.x[s, 1])  # not the plant's velocity


def test_the_current_sensor_has_its_noise_and_its_adc():
    # 16 bits over +-10 A (0.3 mA steps) and 1e-3 A/sqrt(Hz) at 10 kHz: sigma = 1e-3
    # sqrt(5e3) = 70.7 mA per sample; over 2000 samples the standard deviation is estimated
    # to 1/sqrt(2 * 2000) = 1.6 %, so 10 % is a margin of six of its standard errors
    sc, r = _run({"sensors.current": True, "sensors.current_noise": 1e-3,
                  "sensors.current_bits": 16, "sensors.current_range": 10.0}, horizon=0.2)
    q = 20.0 / 2 ** 16
    k = r.x_meas[:, 2] / q
    np.testing.assert_allclose(k, np.round(k), atol=1e-6)
    noise = r.x_meas[:, 2] - r.x[:, 2]
    assert np.std(noise) == pytest.approx(1e-3 * math.sqrt(5e3), rel=0.1)
    # the seed fixes the draws: the same seed the same bits, another seed others
    _, r2 = _run({"sensors.current": True, "sensors.current_noise": 1e-3,
                  "sensors.current_bits": 16, "sensors.current_range": 10.0}, horizon=0.2)
    np.testing.assert_array_equal(r.x_meas, r2.x_meas)
    # a range the current leaves clips the reading to the ADC's 2^12 codes, -0.1 A .. 0.1 A
    # less one step (the largest code of a two's-complement converter)
    _, r3 = _run({"sensors.current": True, "sensors.current_range": 0.1}, horizon=0.05)
    q3 = 0.2 / 2 ** 12
    assert np.max(np.abs(r3.x[:, 2])) > 0.1
    assert set(np.round(r3.x_meas[np.abs(r3.x[:, 2]) > 0.1, 2] / q3)) <= {-2048.0, 2047.0}


def test_the_pwm_quantizes_the_applied_voltage_and_the_dead_time_opposes_the_current():
    sc, r = _run({"actuator.pwm": True, "actuator.pwm_bits": 8})
    q = 2 * 10.0 / 2 ** 8
    k = r.u_applied[:, 0] / q
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)
    # dead time 1 us at 20 kHz: 2 x 10 V x 1e-6 s x 2e4 Hz = 0.4 V against sign(i)
    sc, r2 = _run({"actuator.dead_time": 1e-6})
    i = r2.x[:, 2]
    cmd = np.clip(r2.u[:, 0], -10, 10)
    np.testing.assert_allclose(r2.u_applied[:, 0], np.clip(cmd - 0.4 * np.sign(i), -10, 10),
                               rtol=0, atol=1e-12)
    # within the supply: at full duty against a current of the other sign (the error would
    # add to it) the bridge gives the supply, not 10.4 V
    from fadi_mj.sampled import Sampling, actuate

    SD = Sampling(every=1, supply=(10.0,), dead_time=1e-6, pwm_frequency=2e4,
                  dead_channels=(2,)).loop_data(1, 1e-4)
    for cmd_v, cur, out in ((10.0, -1.0, 10.0), (-10.0, 1.0, -10.0), (10.0, 1.0, 9.6)):
        SD.u_cmd[0] = cmd_v
        actuate(SD, np.array([0.0, 0.0, cur]), 1)
        assert SD.v[0] == pytest.approx(out, abs=1e-12)


def test_every_sampled_stream_is_recorded_and_the_controllers_at_its_rate(tmp_path):
    from fadi_mj.recording import load_recording

    fadi_mj.run(fadi_mj.load(ARM, {"horizon": 0.05, "controller.rate": 1000.0,
                                   "output.record_rate": 0.0}),
                kernel="python", out=tmp_path / "r")
    rec = load_recording(tmp_path / "r" / "recording.rrd")
    true, meas = rec["states/x1/true"], rec["states/x1/measured"]
    omega = rec["controller/omega"]
    assert true.t.size == 501 and meas.t.size == omega.t.size == 51  # 10 kHz and 1 kHz
    np.testing.assert_allclose(np.diff(omega.t), 1e-3, rtol=1e-9)


def test_trajectory_npz_keeps_the_plant_at_its_step_and_the_controller_at_its_rate(tmp_path):
    from fadi_mj.outputs import NpzSink

    sc = fadi_mj.load(ARM, {"horizon": 0.05, "controller.rate": 1000.0,
                            "output.trajectory_rate": 2500.0})
    r = fadi_mj.run(sc, kernel="python", out=tmp_path / "r", record=False)
    with np.load(tmp_path / "r" / "trajectory.npz") as f:
        meta = __import__("json").loads(str(f["meta"]))
        # 0.05 s: the plant's rows every 4th step (2.5 kHz: 126), the controller's at its
        # samples (1 kHz: 51), with their own times
        assert f["t"].shape == (126, 1) and f["x"].shape == (126, 3)
        assert f["u"].shape == (51, 1) and f["z"].shape[0] == f["x_meas"].shape[0] == 51
        np.testing.assert_allclose(f["t_control"][:, 0], np.arange(51) * 1e-3, atol=1e-12)
        np.testing.assert_array_equal(f["u"], r.u[::10])
    assert meta["control_arrays_every"] == 10 and "omega" in meta["control_arrays"]
    # and load_result gives the run's result at the file's rows, the controller held again
    back = fadi_mj.load_result(tmp_path / "r")
    for k, v in r.arrays().items():
        np.testing.assert_array_equal(v[::4], back.arrays()[k], err_msg=k)
    # a run that stopped between two samples (23 of its 501 steps): both lengths cut to it
    sink = NpzSink(tmp_path / "cut" / "trajectory.npz")
    sink.open(r.meta)
    sink.write(r.rows(0, 23), 0)
    sink.close(r.meta)
    with np.load(tmp_path / "cut" / "trajectory.npz") as f:
        assert f["t"].shape[0] == 23 and f["omega"].shape[0] == 3  # samples 0, 10, 20
    back = fadi_mj.load_result(tmp_path / "cut")
    for k, v in r.rows(0, 23).arrays().items():
        np.testing.assert_array_equal(v, back.arrays()[k], err_msg=k)


@pytest.mark.parametrize("sets,words", [
    (["controller.rate=3000.0"], "controller.rate: 3000 Hz does not divide the plant's step "
                                 "rate 10000 Hz"),
    (["controller.rate=2e4"], "controller.rate: 20000 Hz is faster than the plant's step rate"),
    (["controller.dt=1e-3", "controller.rate=1e3"], "controller.rate and controller.dt: give "
                                                   "one of the two"),
    (["controller.delay_samples=-1"], "controller.delay_samples: must be >= 0, got -1"),
    (["sensors.encoder=true", "sensors.encoder_counts=0"],
     "sensors.encoder_counts: must be >= 1 count per revolution, got 0"),
    (["sensors.current_bits=0"], "sensors.current_bits: must be >= 1 bit, got 0"),
    (["actuator.pwm_bits=0"], "actuator.pwm_bits: must be >= 1 bit, got 0"),
    (["sensors.current_noise=-1e-3"], "sensors.current_noise: must be >= 0 A/sqrt(Hz)"),
])
def test_bad_sampled_input_is_one_line_naming_the_key(capsys, tmp_path, sets, words):
    from fadi_mj import cli

    args = [a for s in sets for a in ("--set", s)]
    assert cli.main(["run", ARM, *args, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err, err
    assert not (tmp_path / "o").exists()


def test_a_controller_built_for_its_rate_is_not_stepped_at_the_physics_step():
    # LADRC's discrete form is built at h = 1 ms; the low-level simulate, given it without the
    # scenario's sampling, would step it every 1e-4 s: refused, saying what to pass
    from fadi_mj.runner import _prepare
    from fadi_mj.simulation import MemorySink, run_loop, simulate

    sc = fadi_mj.load(ARM, {"horizon": 0.01, "controller.kind": "ladrc",
                            "controller.rate": 1000.0})
    plant, ctrl, meta = _prepare(sc, None)
    with pytest.raises(ValueError, match=r"the controller \(ladrc\) is discretized for a "
                                         r"0.001 s sample, and the loop would step it every "
                                         r"0.0001 s: pass sampling="):
        simulate(plant, ctrl, sc.ref, sc.horizon, sc.dt, meta)
    mem = MemorySink()
    run_loop(plant, ctrl, sc.ref, sc.horizon, sc.dt, [mem], meta, kernel_mode="python",
             sampling=sc.sampling)
    assert mem.result().meta["control_every"] == 10 and mem.result().meta["status"] == "ok"


def test_a_sensor_the_system_has_no_state_for_is_refused():
    # ex. 1's states are numbers, not an angle, a rate or a current
    with pytest.raises(ValueError, match="sensors.velocity: the system has no rate state"):
        fadi_mj.load("numerical", {"sensors.velocity": True})
    with pytest.raises(ValueError, match="actuator.dead_time: needs each input's chain to end "
                                         "in a current state"):
        fadi_mj.load("numerical", {"actuator.dead_time": 1e-6})


@pytest.mark.slow  # a sampled loop of its own: about 40 s of compiling on 2 cores
def test_a_1khz_fadi_on_the_mujoco_arm_runs_compiled_as_it_runs_uncompiled(tmp_path):
    sc = fadi_mj.load(ARM, {"horizon": 0.05, "plant.kind": "mujoco", "controller.rate": 1e3,
                            "controller.discretization": "implicit"})
    a = fadi_mj.run(sc, kernel="python")
    b = fadi_mj.run(sc, kernel="compiled")
    assert b.meta["kernel"] == "compiled" and b.meta["control_rate_hz"] == pytest.approx(1e3)
    for k, v in a.arrays().items():
        np.testing.assert_array_equal(v, b.arrays()[k], err_msg=k)
