"""Faults a user will cause: divergence, signals, failures, bad files, long runs; nothing lost."""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import rerun.chunk as rrc
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fadi_mj import cli, signals
from fadi_mj.outputs import atomic_write
from fadi_mj.runner import run_scenario
from fadi_mj.scenario import load, load_raw, to_toml
from tests.conftest import ROOT


def _rows(out: Path) -> int:
    return np.load(out / "trajectory.npz")["t"].shape[0]


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def _rrd_paths(out: Path) -> set[str]:
    return {ch.entity_path for ch in rrc.RrdReader(str(out / "recording.rrd")).stream()}


def test_divergence_stops_at_once_and_keeps_every_step(cli, tmp_path):
    # The numerical example with the 'virtual' reading: u passes 1e6 at t = 0.74568 s
    # (74568 steps at dt = 1e-5). Exit 3, the message names what and when, and the files
    # hold every sample up to and including the offending one.
    out = tmp_path / "v"
    p = cli("run", "numerical", "--inversion", "virtual", "--set", "horizon=1.5",
            "--out", str(out))
    assert p.returncode == 3, p.stderr
    assert "diverged: input u reached" in p.stderr and "at t = 0.74" in p.stderr
    s = _summary(out)
    assert s["status"] == "diverged" and not s["bounded"]
    assert _rows(out) == s["steps"] + 1 == 74569
    t = np.load(out / "trajectory.npz")["t"]
    assert t[-1, 0] == pytest.approx(0.74568)
    assert "/input/u/raw" in _rrd_paths(out)


def test_divergence_bound_is_settable(cli, tmp_path):
    out = tmp_path / "b"
    p = cli("run", "numerical", "--set", "horizon=0.2", "--set", "output.divergence_bound=100",
            "--no-record", "--out", str(out))
    # FADI's raw u passes 100 within the first 0.2 s (it peaks at ~1500)
    assert p.returncode == 3
    assert "input u reached" in p.stderr


@pytest.mark.parametrize("sig,code,scenario,sets,wait", [
    # Python reference loop: 10 s of the numerical example is 1e6 steps, ~20 s of wall time
    (signal.SIGINT, 130, "numerical", ["output.kernel=python"], 1.5),
    (signal.SIGTERM, 143, "numerical", ["output.kernel=python"], 1.5),
    # compiled kernel (signals land between its chunks of 65,536 steps): 60 s of the arm on
    # MuJoCo is 6e5 steps, ~5 s of wall time after ~1 s of compilation
    (signal.SIGINT, 130, "arm_as_printed", ["horizon=60", "output.kernel=compiled"], 3.0),
], ids=["sigint-python", "sigterm-python", "sigint-compiled"])
def test_signal_writes_partial_results(tmp_path, sig, code, scenario, sets, wait):
    # A real signal to a real subprocess while it runs.
    out = tmp_path / "s"
    args = [a for kv in sets for a in ("--set", kv)]
    proc = subprocess.Popen([sys.executable, "-m", "fadi_mj.cli", "run", scenario, *args,
                             "--out", str(out)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().startswith(f"fadi-mj run: {scenario}")
    time.sleep(wait)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == code, stderr
    assert "partial results written" in stderr and "Traceback" not in stderr
    s = _summary(out)
    assert s["status"] == "interrupted"
    rows = _rows(out)
    sc = load(scenario, sets)
    assert 1000 < rows < round(sc.horizon / sc.dt) + 1
    assert rows == s["steps"] + 1
    assert np.all(np.diff(np.load(out / "trajectory.npz")["t"][:, 0]) > 0)  # no gaps, no junk
    assert "/states/x1/true" in _rrd_paths(out)
    assert not [f for f in os.listdir(out) if f.startswith(".")]  # no temporaries left


def test_a_run_started_with_sigint_ignored_keeps_it_ignored(tmp_path):
    # N21: a POSIX shell starts a background job (`fadi-mj run ... &`, nohup) with SIGINT
    # ignored, so the terminal's Ctrl-C does not reach it. The run keeps it so and finishes;
    # SIGTERM would still stop it (test_signal_writes_partial_results).
    out = tmp_path / "bg"
    proc = subprocess.Popen([sys.executable, "-m", "fadi_mj.cli", "run", "numerical",
                             "--set", "horizon=0.05", "--set", "output.kernel=python",
                             "--no-record", "--out", str(out)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    assert proc.stdout.readline().startswith("fadi-mj run: numerical")
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr
    assert _summary(out)["status"] == "ok" and _rows(out) == 5001


def test_first_signal_restores_default_handlers():
    # What makes a second Ctrl-C abort at once: the first one raises KeyboardInterrupt in the
    # run and puts the default handlers back.
    with pytest.raises(KeyboardInterrupt):
        with signals.interrupting():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)
    # outside the context the caller's handlers are back
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    with signals.interrupting():
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1)
        except KeyboardInterrupt:
            assert signal.getsignal(signal.SIGINT) is signal.SIG_DFL
            assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


FAILING_SYSTEM = '''
from fadi_mj import PureFeedbackSystem


def make(constants):
    def f(i, x, s):
        if x[0] < 9.9:
            raise ZeroDivisionError("my model is undefined below x1 = 9.9")
        return s - x[0]
    return PureFeedbackSystem(1, f, (1,), 5.0, ("x1",), ("m",))
'''


@pytest.mark.slow  # its own loop module: a compile of 10-40 s
def test_a_failing_user_system_keeps_what_was_computed(tmp_path):
    (tmp_path / "mysys.py").write_text(FAILING_SYSTEM)
    (tmp_path / "s.toml").write_text(textwrap.dedent('''
        horizon = 1.0
        [system]
        kind = "mysys:make"
        [plant]
        dt = 1e-3
        [reference]
        y = "0"
        [disturbance]
        d = ["-1"]
        [initial]
        x = [10.0]
        [controller]
        k = [1.0]
        eps = 0.01
        eps1 = 0.1
        [observer]
        L = [1.0]
        c = [[2.0, 1.5]]
        '''))
    out = tmp_path / "o"
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    p = subprocess.run([sys.executable, "-m", "fadi_mj.cli", "run", str(tmp_path / "s.toml"),
                        "--trust-code", "--out", str(out)], cwd=ROOT, capture_output=True,
                       text=True, env=env)
    assert p.returncode == 4, p.stderr
    assert "raised ZeroDivisionError at t = " in p.stderr and "Traceback" not in p.stderr
    s = _summary(out)
    assert s["status"] == "failed" and "my model is undefined" in s["traceback"]
    rows = _rows(out)
    # x1 falls from 10 at ~11 per s: the model raises after ~9 steps, which are kept
    assert 5 < rows < 1001 and rows == s["steps"] + 1


@pytest.mark.slow  # its own loop module: a compile of 10-40 s
def test_same_scenario_gives_bit_identical_arrays_and_seeded_noise():
    sets = ["horizon=0.05", 'noise.n=["0.01*randn()", "0.02*(rand() - 0.5)"]', "noise.seed=7"]
    a = run_scenario(load("numerical", sets))
    b = run_scenario(load("numerical", sets))
    for name, arr in a.arrays().items():
        np.testing.assert_array_equal(arr, b.arrays()[name], err_msg=name)
    noise = a.x_meas - a.x
    assert 0.005 < noise[:, 0].std() < 0.015  # 0.01 randn: std 0.01 over 5001 samples
    c = run_scenario(load("numerical", [*sets[:2], "noise.seed=8"]))
    assert not np.array_equal(c.x_meas, a.x_meas)


def test_random_draws_are_refused_outside_noise(cli):
    p = cli("show", "numerical", "--set", 'disturbance.d=["randn()", "0"]')
    assert p.returncode == 2
    assert "disturbance.d[0]: the random function 'randn' (allowed in noise.n only)" in p.stderr


def test_a_directory_as_scenario(cli, tmp_path):
    d = tmp_path / "dir.toml"
    d.mkdir()
    p = cli("validate", str(d))
    assert p.returncode == 2 and "is a directory, not a scenario file" in p.stderr


def test_atomic_write_keeps_the_old_file_when_the_writer_fails(tmp_path):
    f = tmp_path / "summary.json"
    f.write_text("old")

    def boom(fh):
        fh.write("half")
        raise OSError("disk full")

    with pytest.raises(OSError):
        atomic_write(f, boom, mode="w")
    assert f.read_text() == "old"
    assert os.listdir(tmp_path) == ["summary.json"]


def test_absurd_horizon_is_refused_before_allocating(cli):
    p = cli("run", "arm_as_printed", "--set", "horizon=1e9", "--no-record")
    assert p.returncode == 2
    assert "horizon/plant.dt: 1e+13 samples exceed the limit" in p.stderr


# ---------------------------------------------------------------- generated scenario files ----
_BASE = load_raw("numerical")
_VALUES = st.one_of(st.none(), st.booleans(), st.integers(-3, 3),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
                    st.lists(st.floats(-5, 5), max_size=4),
                    st.lists(st.text(alphabet="tx12+*()sin", max_size=6), max_size=3),
                    st.dictionaries(st.sampled_from(["a", "M", "kind"]), st.integers(0, 2),
                                    max_size=2))
_PATHS = [("horizon",), ("plant", "dt"), ("controller", "k"), ("controller", "eps"),
          ("controller", "eps1"), ("controller", "reading"), ("observer", "c"), ("observer", "L"),
          ("initial", "x"), ("disturbance", "d"), ("reference", "y"), ("system", "kind"),
          ("system", "constants"), ("noise", "n"), ("plant", "kind"), ("bogus",),
          ("plant", "bogus")]


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(edits=st.lists(st.tuples(st.sampled_from(_PATHS), _VALUES, st.booleans()), max_size=4))
def test_generated_scenarios_end_only_with_documented_codes(tmp_path, capsys, edits):
    # Random edits (replace or delete) of the numerical scenario, run through the real CLI
    # entry point with a tiny horizon: the program ends with 0, 2 or 3 and one message, never a
    # traceback (exit 1).
    import copy

    raw = copy.deepcopy(_BASE)
    for path, value, delete in edits:
        node = raw
        for p in path[:-1]:
            node = node.setdefault(p, {}) if isinstance(node.get(p, {}), dict) else {}
        if delete:
            node.pop(path[-1], None)
        elif value is not None:
            node[path[-1]] = value
    raw.setdefault("plant", {})
    f = tmp_path / "gen.toml"
    try:
        f.write_text(to_toml(raw))
    except TypeError:  # a value TOML cannot hold; not the program's concern
        return
    out = tmp_path / "o"
    # uncompiled: an edit may give the loop another shape (a module of its own to compile)
    code = cli.main(["run", str(f), "--set", "horizon=0.0002", "--set", "output.kernel=python",
                     "--no-record", "--overwrite", "--no-progress", "--out", str(out)])
    captured = capsys.readouterr()
    assert code in (0, 2, 3), captured.err
    assert "Traceback" not in captured.err
    if code == 2:
        assert captured.err.startswith("fadi-mj: ") and captured.err.count("\n") == 1


@pytest.mark.slow
def test_long_run_keeps_memory_flat(tmp_path):
    # 300 s of the arm at dt = 1e-4: 3,000,001 samples (~1.1 GB if held whole). Results and the
    # recording stream out in 65,536-row chunks, so the peak RSS of the 300 s run stays within
    # 60 MB of a 30 s run's (measured: the difference is a few MB; the recording's 1 kHz
    # payload trace is the only thing that grows, 60 Hz x 12 B x 300 s = 0.2 MB).
    def peak(horizon, out):
        code = (f"import resource, sys; from fadi_mj import cli; "
                f"rc = cli.main(['run', 'arm_as_printed', '--set', 'horizon={horizon}', "
                f"'--no-progress', '--out', '{out}']); "
                f"print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss); sys.exit(rc)")
        p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                           text=True, timeout=900)
        assert p.returncode == 0, p.stderr
        return int(p.stdout.strip().splitlines()[-1]) / 1024  # MB (ru_maxrss is in kB)

    short = peak(30, tmp_path / "short")
    long = peak(300, tmp_path / "long")
    print(f"peak RSS: 30 s run {short:.0f} MB, 300 s run {long:.0f} MB")
    assert long < short + 60, (short, long)
    traj = np.load(tmp_path / "long" / "trajectory.npz", mmap_mode=None)
    assert traj["x"].shape == (3_000_001, 3)
    assert traj["t"][-1, 0] == pytest.approx(300.0)
    assert _summary(tmp_path / "long")["steps"] == 3_000_000
    assert "/scene/bodies/link" in _rrd_paths(tmp_path / "long")
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss > 0


def test_a_signal_during_a_flush_waits_for_the_flush():
    # The flaky failure this fixes: a SIGINT that landed between two sinks' writes of one
    # chunk left summary.json counting 65,536 rows more than trajectory.npz held.
    from fadi_mj.signals import deferred_signals

    done = []
    with pytest.raises(KeyboardInterrupt):
        with deferred_signals():
            signal.raise_signal(signal.SIGINT)  # held back ...
            done.append("every sink written")
    assert done == ["every sink written"]  # ... and delivered once the block is through
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
