"""Fault injection: signals at every moment of a run, full disks, failing writes, two runs on
one folder. Each test asserts what is on disk afterwards (issue 17)."""

from __future__ import annotations

import errno
import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest

from fadi_mj import cli, outputs, runner, signals, simulation
from fadi_mj.outputs import NpzSink, SummarySink

#: 0.05 s of the numerical example at dt = 1e-5: 5000 steps, 5001 samples (a second at most).
SHORT = ["--set", "horizon=0.05"]
SHORT_ROWS = 5001


def _run(out: Path, *extra: str) -> int:
    return cli.main(["run", "numerical", *SHORT, "--no-progress", "--no-record",
                     "--out", str(out), *extra])


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def _arrays(out: Path) -> dict[str, np.ndarray]:
    with np.load(out / "trajectory.npz") as f:
        return {k: f[k] for k in f.files}


def _hidden(out: Path) -> list[str]:
    return [f for f in os.listdir(out) if f.startswith(".")] if out.exists() else []


def _signal_self(sig: int) -> None:
    os.kill(os.getpid(), sig)  # delivered to this (the main) thread at its next bytecode


# ------------------------------------------------------------------- signals (items 1, 6) ----
@pytest.mark.parametrize("where", ["npz", "summary"])
def test_sigterm_while_the_files_are_written_keeps_them_whole(tmp_path, monkeypatch, capsys,
                                                             where):
    # A SIGTERM while trajectory.npz (or summary.json) is assembled: held until every file is
    # complete, then exit 143; the summary matches the arrays and says every step is there.
    sink = NpzSink if where == "npz" else SummarySink
    orig = sink.close

    def close(self, meta):
        _signal_self(signal.SIGTERM)
        orig(self, meta)

    monkeypatch.setattr(sink, "close", close)
    out = tmp_path / "o"
    assert _run(out) == 143
    err = capsys.readouterr().err
    assert "SIGTERM arrived while the results were written" in err
    s, a = _summary(out), _arrays(out)
    assert s["status"] == "ok" and s["steps"] == SHORT_ROWS - 1
    assert a["t"].shape[0] == a["x"].shape[0] == SHORT_ROWS
    assert not _hidden(out)


def test_sigint_in_the_last_flush_keeps_every_step(tmp_path, monkeypatch, capsys):
    # The flush of the last (partial) chunk: the signal waits for it; nothing is dropped.
    orig = NpzSink.write

    def write(self, chunk, start):
        _signal_self(signal.SIGINT)
        orig(self, chunk, start)

    monkeypatch.setattr(NpzSink, "write", write)
    out = tmp_path / "o"
    assert _run(out) == 130
    s, a = _summary(out), _arrays(out)
    assert a["t"].shape[0] == s["steps"] + 1 == SHORT_ROWS
    assert not _hidden(out)


def test_sigterm_while_the_loop_is_compiled_gives_an_empty_consistent_set(tmp_path,
                                                                          monkeypatch):
    # Before the first step (the loop being compiled or loaded): exit 143 and a result set of
    # every array with 0 rows, and a summary saying so.
    orig = simulation.Loop.__init__

    def init(self, *a, **kw):
        _signal_self(signal.SIGTERM)
        orig(self, *a, **kw)

    monkeypatch.setattr(simulation.Loop, "__init__", init)
    out = tmp_path / "o"
    assert _run(out) == 143
    s, a = _summary(out), _arrays(out)
    assert s["status"] == "interrupted" and s["steps"] == 0
    for name in ("t", "x", "u", "z", "d_hat"):
        assert a[name].shape[0] == 0, name
    assert a["x"].shape == (0, 2)  # the numerical example has 2 states
    assert not _hidden(out)


def test_an_interrupt_swallowed_by_library_code_still_stops_the_run(tmp_path, monkeypatch):
    # What made a SIGINT in the first second of a run vanish: code that catches
    # KeyboardInterrupt while the compiled loop loads. The handler also sets STOP, which the
    # loop checks: the run stops (130), it does not complete with exit 0.
    orig = simulation.Loop.__init__

    def init(self, *a, **kw):
        try:
            _signal_self(signal.SIGINT)
            for _ in range(1000):  # the handler runs within these bytecodes
                pass
        except KeyboardInterrupt:
            pass  # swallowed
        orig(self, *a, **kw)

    monkeypatch.setattr(simulation.Loop, "__init__", init)
    out = tmp_path / "o"
    assert _run(out) == 130
    s = _summary(out)
    assert s["status"] == "interrupted"
    assert _arrays(out)["t"].shape[0] == s["steps"] == 0


def test_sigterm_before_the_run_is_set_up_writes_nothing(tmp_path, monkeypatch, capsys):
    orig = runner._prepare

    def prepare(*a, **kw):
        _signal_self(signal.SIGTERM)
        return orig(*a, **kw)

    monkeypatch.setattr(runner, "_prepare", prepare)
    out = tmp_path / "o"
    assert _run(out) == 143
    assert "before the run started; nothing written" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("kernel", [  # the Python path: 7 s of the quick run
    "compiled", pytest.param("python", marks=pytest.mark.slow)])
def test_an_interrupt_after_a_chunk_keeps_the_whole_chunk(tmp_path, monkeypatch, kernel):
    # A signal that lands during a chunk is seen when the chunk returns (compiled code cannot
    # be interrupted): every one of its rows is kept, none of the 65,535 is dropped.
    orig = simulation.Loop.run

    def run(self, k0, k1):
        r = orig(self, k0, k1)
        if k0 == 0:
            _signal_self(signal.SIGINT)
        return r

    monkeypatch.setattr(simulation.Loop, "run", run)
    out = tmp_path / "o"
    # 1 s at 1e-5: 100,001 rows, so the first chunk is a full one of CHUNK_ROWS
    code = cli.main(["run", "numerical", "--set", "horizon=1", "--set",
                     f"output.kernel={kernel}", "--no-progress", "--no-record",
                     "--out", str(out)])
    assert code == 130
    s, a = _summary(out), _arrays(out)
    assert s["status"] == "interrupted"
    assert a["t"].shape[0] == s["steps"] + 1 == simulation.CHUNK_ROWS
    assert a["t"][-1, 0] == pytest.approx((simulation.CHUNK_ROWS - 1) * 1e-5)


def test_deferred_signals_put_the_handlers_back_when_a_signal_lands_inside():
    # A SIGTERM between the swaps of SIGINT and SIGTERM must not leave SIGINT held forever
    # (a Ctrl-C swallowed for the rest of the run).
    def raising(signum, frame):
        raise KeyboardInterrupt

    old_int = signal.signal(signal.SIGINT, raising)
    old_term = signal.signal(signal.SIGTERM, raising)
    real = signal.signal
    calls = []

    def swap(sig, handler):
        calls.append(sig)
        prev = real(sig, handler)
        if len(calls) == 1:
            raise KeyboardInterrupt  # as if SIGTERM's handler ran right after the first swap
        return prev

    try:
        signal.signal = swap
        with pytest.raises(KeyboardInterrupt):
            with signals.deferred_signals():
                pass
    finally:
        signal.signal = real
        assert signal.getsignal(signal.SIGINT) is raising
        assert signal.getsignal(signal.SIGTERM) is raising
        real(signal.SIGINT, old_int)
        real(signal.SIGTERM, old_term)


# --------------------------------------------------------------- full disks, EIO (item 3) ----
def _failing(err: int, after: int = 0):
    """A write that fails with ``err`` after ``after`` successful calls."""
    state = {"n": 0}

    def fail(*a, **kw):
        state["n"] += 1
        if state["n"] > after:
            raise OSError(err, os.strerror(err))
        return None

    return fail, state


def _failing_close(monkeypatch, err: int) -> None:
    """trajectory.npz's writes fail with ``err`` from its close on (its members' headers,
    the text members, the zip directory: what follows the rows written during the run)."""
    fail, _ = _failing(err)
    orig = NpzSink._finish

    def finish(self, texts):
        monkeypatch.setattr(outputs, "_pwrite", fail)
        return orig(self, texts)

    monkeypatch.setattr(NpzSink, "_finish", finish)


@pytest.mark.parametrize("err", [errno.ENOSPC, errno.EIO])
@pytest.mark.parametrize("where", ["parts", "assembly", "summary"])
def test_a_failing_disk_gives_one_line_and_leaves_nothing(tmp_path, monkeypatch, capsys, err,
                                                          where):
    orig_write = NpzSink.write
    if where == "parts":  # the part files while the run goes
        def write(self, chunk, start):
            raise OSError(err, os.strerror(err))
        monkeypatch.setattr(NpzSink, "write", write)
    elif where == "assembly":  # the archive's headers and directory, when it closes
        _failing_close(monkeypatch, err)
    else:  # the summary, once the trajectory is in place
        orig_atomic = outputs.atomic_write

        def atomic(path, write, mode="wb"):
            if path.name == "summary.json":
                def boom(fh):
                    raise OSError(err, os.strerror(err))
                return orig_atomic(path, boom, mode)
            return orig_atomic(path, write, mode)
        monkeypatch.setattr(outputs, "atomic_write", atomic)
    del orig_write
    out = tmp_path / "o"
    assert _run(out) == 2
    e = capsys.readouterr().err
    assert e.count("\n") == 1 and e.startswith("fadi-mj: cannot write ")
    assert os.strerror(err) in e and "no results written" in e
    assert not (out / "summary.json").exists() and not (out / "trajectory.npz").exists()
    assert not _hidden(out)  # no .trajectory.npz.*.tmp, no .summary.json.*.tmp


def test_a_full_disk_with_overwrite_leaves_no_mixed_set(tmp_path, monkeypatch, capsys):
    # An older run's summary must not stay beside (or instead of) this run's trajectory.
    out = tmp_path / "o"
    assert _run(out) == 0
    _failing_close(monkeypatch, errno.ENOSPC)
    assert _run(out, "--overwrite") == 2
    assert sorted(os.listdir(out)) == []


def _consistent(out: Path, full_rows: int) -> None:
    """Nothing, or a whole result set whose summary matches its arrays."""
    if not out.exists():
        return
    assert not _hidden(out)
    s, a = _summary(out), _arrays(out)
    rows = a["t"].shape[0]
    assert rows == (s["steps"] + 1 if rows else 0) and all(
        v.shape[0] == rows for k, v in a.items() if k not in ("labels", "units", "meta"))
    assert s["status"] != "ok" or rows == full_rows


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
@pytest.mark.parametrize("wait", [0.0, 0.3])
def test_a_real_signal_in_the_first_second(tmp_path, sig, code, wait):
    # A real signal to a real process just after it starts (imports, compiled code loading,
    # the first chunk): never swallowed, never a traceback; nothing or a consistent set.
    import subprocess
    import sys
    import time

    from tests.conftest import ROOT

    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-m", "fadi_mj.cli", "run", "numerical", "--set",
                             "horizon=2", "--no-record", "--no-progress", "--out", str(out)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline().startswith("fadi-mj run: numerical")
    time.sleep(wait)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    # On a loaded machine the 2 s run (0.1 s of loop) can finish, files and all, before the
    # signal lands: main() has put the original handlers back and the interpreter is exiting,
    # so the signal takes its default action, which a shell reports as 128 + N too (seen once
    # for SIGTERM in a full suite beside a cold compile). Every step is written then, and the
    # run says nothing more.
    if proc.returncode == -sig:
        assert err == "", err
        assert json.loads((out / "summary.json").read_text())["status"] == "ok"
    else:
        assert proc.returncode == code, err
    assert "Traceback" not in err
    _consistent(out, 200_001)  # 2 s at dt = 1e-5, both ends


# ------------------------------------------------------------ one folder, one run (item 4) ----
def test_a_second_run_on_a_locked_folder_is_refused(tmp_path, capsys):
    from fadi_mj.runner import LOCK_NAME, FolderLock

    out = tmp_path / "o"
    with FolderLock(out):  # as another live run would hold it
        assert _run(out) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "in use by another fadi-mj run" in err
        assert f"pid {os.getpid()}" in err
        assert os.listdir(out) == [LOCK_NAME]  # nothing of the refused run
        assert _run(out, "--overwrite") == 2  # --overwrite does not break a live lock
    assert not out.exists()  # the holder created the folder and wrote nothing: removed
    assert _run(out) == 0
    assert sorted(os.listdir(out)) == ["summary.json", "trajectory.npz"]  # lock removed


def test_two_real_runs_on_one_folder_one_wins(tmp_path):
    # Two processes started at once on one --out: exactly one runs (0), the other is refused
    # (2) and the folder holds one run's whole set.
    import subprocess
    import sys

    from tests.conftest import ROOT

    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "fadi_mj.cli", "run", "numerical", "--set", "horizon=0.3",
           "--no-record", "--no-progress", "--overwrite", "--out", str(out)]
    procs = [subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for _ in range(2)]
    results = [(p.wait(timeout=120), p.stderr.read()) for p in procs]
    for p in procs:
        p.stdout.close()
        p.stderr.close()
    codes = sorted(c for c, _ in results)
    if codes == [0, 0]:  # one finished before the other took the lock: a legal serial order
        pytest.skip("the runs did not overlap on this machine")
    assert codes == [0, 2], results
    assert "in use by another fadi-mj run" in next(e for c, e in results if c == 2)
    s, a = _summary(out), _arrays(out)
    assert s["status"] == "ok" and a["t"].shape[0] == s["steps"] + 1 == 30_001


def test_a_lock_left_by_a_killed_run_does_not_block(tmp_path):
    # A run killed with SIGKILL leaves its lock file (with its pid) and temporaries: the next
    # run takes the folder (flock died with the process) and removes the temporaries.
    import subprocess
    import sys

    from fadi_mj.runner import LOCK_NAME

    out = tmp_path / "o"
    out.mkdir()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    (out / LOCK_NAME).write_text(f"{dead}\n")
    (out / f"{outputs.PARTS_PREFIX}{dead}-abc_1234").mkdir()  # mkdtemp's 8 characters
    (out / f"{outputs.PARTS_PREFIX}{dead}-abc_1234" / "x").write_bytes(b"\0" * 64)
    (out / ".summary.json.x1y2z3w4.tmp").write_text("{")  # mkstemp's
    assert _run(out) == 0  # not refused as "not empty"
    assert sorted(os.listdir(out)) == ["summary.json", "trajectory.npz"]


def test_sigterm_while_the_scenario_loads_is_an_interrupt(tmp_path, monkeypatch, capsys):
    # Before the run's own handling: still 143 and one line (it was a death by signal).
    orig = cli._load

    def load(*a, **kw):
        _signal_self(signal.SIGTERM)
        return orig(*a, **kw)

    monkeypatch.setattr(cli, "_load", load)
    out = tmp_path / "o"
    assert _run(out) == 143
    err = capsys.readouterr().err
    assert err == "fadi-mj: interrupted (SIGTERM); nothing written\n"
    assert not out.exists()


# ------------------------------------------------ what a rerun finds in its folder (item 7) ----
def test_overwrite_without_a_recording_removes_the_old_one(tmp_path):
    out = tmp_path / "o"
    assert cli.main(["run", "numerical", *SHORT, "--no-progress", "--out", str(out)]) == 0
    assert (out / "recording.rrd").exists()
    assert _run(out, "--overwrite") == 0  # --no-record
    assert sorted(os.listdir(out)) == ["summary.json", "trajectory.npz"]


@pytest.mark.parametrize("name,folder", [
    ("/tmp/evil", "tmp_evil"), ("../../evil", "evil"), ("..", "run"), ("a/../b", "a_.._b"),
    ("ok-name_1.2", "ok-name_1.2"), ("", "run"),
])
def test_a_scenario_name_cannot_choose_a_folder_outside_runs(tmp_path, monkeypatch, name,
                                                             folder):
    from fadi_mj.runner import folder_name
    from fadi_mj.scenario import load_raw, to_toml

    assert folder_name(name) == folder
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    raw = load_raw("numerical")
    raw["name"] = name
    (work / "s.toml").write_text(to_toml(raw))
    monkeypatch.chdir(work)
    code = cli.main(["run", "s.toml", *SHORT, "--no-progress", "--no-record"])
    assert code == 0
    assert sorted(os.listdir(work)) == ["runs", "s.toml"]
    assert os.listdir(work / "runs") == [folder]
    stamp, latest = sorted(os.listdir(work / "runs" / folder))  # one run, and its link
    assert latest == "latest" and os.readlink(work / "runs" / folder / latest) == stamp
    assert sorted(os.listdir(tmp_path)) == ["a"] and sorted(os.listdir(tmp_path / "a")) == ["b"]


# ------------------------------------------------------ non-regular scenario files (item 5) ----
@pytest.mark.parametrize("kind", ["fifo", "device", "big", "extends-device"])
@pytest.mark.parametrize("command", ["validate", "run", "sweep"])
def test_a_scenario_that_is_not_a_small_regular_file_is_refused(tmp_path, capsys, kind,
                                                               command):
    from fadi_mj.scenario.files import MAX_BYTES

    if kind == "fifo":
        f = tmp_path / "s.toml"
        os.mkfifo(f)  # opening it for reading would block until a writer came
    elif kind == "device":
        f = Path("/dev/zero")  # endless: reading it whole grows memory without bound
    elif kind == "big":
        f = tmp_path / "s.toml"
        f.write_text("#" * (MAX_BYTES + 1))
    else:
        f = tmp_path / "s.toml"
        f.write_text('extends = "/dev/zero"\n')
    args = {"validate": ["validate", str(f)],
            "run": ["run", str(f), "--no-record", "--out", str(tmp_path / "o")],
            "sweep": ["sweep", str(f), "--grid", "horizon=0.001,0.002", "--out",
                      str(tmp_path / "o")]}[command]
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("fadi-mj: ")
    assert ("not a regular file" in err) if kind != "big" else ("more than" in err)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("where", ["include", "mesh"])
def test_an_mjcf_naming_a_fifo_is_refused_not_waited_on(tmp_path, capsys, where):
    # N10: MuJoCo opens an <include> or a mesh file itself: a FIFO there blocked validate
    # forever. It is refused in one line before MuJoCo opens anything.
    import shutil

    from tests.conftest import ROOT

    model = tmp_path / "arm.xml"
    shutil.copy(ROOT / "models" / "one_link_arm.xml", model)
    os.mkfifo(tmp_path / "part.xml" if where == "include" else tmp_path / "part.stl")
    text = model.read_text()
    extra = ('<include file="part.xml"/>' if where == "include" else
             '<asset><mesh name="part" file="part.stl"/></asset>')
    model.write_text(text.replace("</mujoco>", f"{extra}\n</mujoco>"))
    f = tmp_path / "s.toml"
    f.write_text('extends = "arm_as_printed"\n[plant]\nmodel = "arm.xml"\n')
    assert cli.main(["validate", str(f)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a regular file" in err
    assert ("part.xml" in err) if where == "include" else ("<mesh file='part.stl'>" in err)


# ---------------------------------------------- bad input: one line and exit 2, or right ----
def _one_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("fadi-mj: ") and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("args,words", [
    (["sweep", "numerical", "--range", "controller.eps=0.01:0.1", "--samples", "2",
      "--seed", "-1"], "--seed: expected an integer >= 0, got -1"),
    (["sweep", "numerical", "--grid", "controller.eps=0.01:0.1:100000000000"],
     "100,000,000,000 values exceed the limit"),
    (["run", "numerical", "--set", "horizon=0.001", "--set", "plant.dt=0.01", "--no-record"],
     "horizon = 0.001 s is shorter than one step (plant.dt = 0.01 s)"),
    (["run", "numerical", "--set", "horizon=1" + "0" * 400], "too large for a floating-point"),
    (["show", "numerical", "--set", "horizon=0.5\ncontroller.eps=5"], "holds a line break"),
    (["show", "numerical", "--set", "extends=arm_as_printed"], "--set extends: cannot be"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, words):
    out = tmp_path / "o"
    extra = ["--out", str(out)] if args[0] in ("run", "sweep") else []
    assert cli.main([*args, *extra]) == 2
    assert words in _one_line(capsys)
    assert not out.exists()


def test_an_integer_key_swept_with_range_draws_integers(tmp_path, capsys):
    import csv

    out = tmp_path / "s"
    code = cli.main(["sweep", "numerical", "--range", "noise.seed=0:100", "--samples", "3",
                     "--set", "horizon=0.001", "--set", "controller.eps1=0.2", "--jobs", "1",
                     "--no-record", "--no-progress", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    with open(out / "sweep.csv") as fh:
        seeds = [row["noise.seed"] for row in csv.DictReader(fh)]
    assert len(seeds) == 3 and all(s.isdigit() and 0 <= int(s) <= 100 for s in seeds), seeds


def test_the_header_says_the_workers_a_sweep_really_uses(tmp_path, capsys):
    code = cli.main(["sweep", "numerical", "--grid", "controller.eps=0.01,0.02", "--jobs",
                     "1000", "--set", "horizon=0.001", "--no-record", "--no-progress",
                     "--out", str(tmp_path / "s")])
    assert code == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].endswith("| 2 workers") and "on 2 workers" in lines[-2]


def test_a_sweep_is_checked_once(monkeypatch):
    from fadi_mj.studies import sweep as sweeps
    from fadi_mj.studies.sweep import spec

    calls = []
    real = spec.check
    monkeypatch.setattr(spec, "check", lambda raw, *a: calls.append(1) or real(raw, *a))
    sw = sweeps.Sweep("numerical", [sweeps.parse_grid("controller.eps=0.01,0.02,0.03")])
    sw.check()
    first = len(calls)
    assert first == 4  # the base scenario, then each of the 3 values
    sw.check()  # as run_sweep does after the command line's check
    assert len(calls) == first
    sw.grid.append(sweeps.parse_grid("controller.eps1=0.2,0.3"))
    sw.check()  # changed: checked again
    assert len(calls) == first + 6  # base, 3 eps values, 2 eps1 values


@pytest.mark.parametrize("case", ["under-a-file", "dangling-link", "too-long"])
def test_an_out_that_cannot_be_created_is_one_line(tmp_path, capsys, case):
    if case == "under-a-file":
        (tmp_path / "f").write_text("x")
        out = tmp_path / "f" / "o"
    elif case == "dangling-link":
        out = tmp_path / "link"
        out.symlink_to(tmp_path / "nowhere" / "o")
    else:
        out = tmp_path / ("o" * 300)  # NAME_MAX is 255 bytes on Linux filesystems
    assert _run(out) == 2
    assert "--out " in _one_line(capsys)


def test_a_closed_stdout_stops_quietly():
    import subprocess
    import sys

    from tests.conftest import ROOT

    proc = subprocess.Popen([sys.executable, "-m", "fadi_mj.cli", "keys"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # as `| head -1` does once it has its line
    err = proc.stderr.read().decode()
    proc.stderr.close()
    assert proc.wait(timeout=60) == 141 and err == ""  # 128 + SIGPIPE, like cat or grep


def test_a_full_stdout_is_one_line(tmp_path):
    import subprocess
    import sys

    from tests.conftest import ROOT

    with open("/dev/full", "w") as full:
        p = subprocess.run([sys.executable, "-m", "fadi_mj.cli", "run", "numerical", "--set",
                            "horizon=0.001", "--no-record", "--out", str(tmp_path / "o")],
                           cwd=ROOT, stdout=full, stderr=subprocess.PIPE, text=True,
                           timeout=60)
    assert p.returncode == 2
    assert p.stderr == "fadi-mj: cannot write to standard output: No space left on device\n"


@pytest.mark.parametrize("args", [["--version"], ["run", "--help"]])
def test_help_and_version_to_a_full_stdout_are_one_line(args):
    # argparse swallows the OSError of its own print: this was exit 0 with nothing written
    import subprocess
    import sys

    from tests.conftest import ROOT

    with open("/dev/full", "w") as full:
        p = subprocess.run([sys.executable, "-m", "fadi_mj.cli", *args], cwd=ROOT,
                           stdout=full, stderr=subprocess.PIPE, text=True, timeout=60)
    assert p.returncode == 2
    assert p.stderr == "fadi-mj: cannot write to standard output: No space left on device\n"


@pytest.mark.parametrize("y", [
    "sin(" * 80 + "t" + ")" * 80,  # chain rule: the derivative's size grows as depth^2
    "*".join(["sin(t)"] * 280),  # product rule: 280 terms of 280 factors
])
def test_a_reference_whose_derivative_cannot_compile_is_refused(capsys, y):
    # Either ran numba out of memory (the kernel killed the process) or for minutes.
    assert cli.main(["show", "numerical", "--set", f'reference.y="{y}"']) == 2
    err = _one_line(capsys)
    assert err.startswith("fadi-mj: reference.y: ") and "its time derivative has" in err


# -------------------------------------------------------------- canonical NaN (issue 17) ----
@pytest.mark.slow  # its own loop module: a compile of 10-40 s
def test_nan_is_the_same_bits_on_both_kernels():
    # sin(inf) is NaN with the sign bit set compiled (the x86 default NaN) and clear in
    # Python: the arrays now match word for word, NaN included.
    from fadi_mj.runner import run_scenario
    from fadi_mj.scenario import load

    sets = ["horizon=0.001", 'disturbance.d=["sin(exp(1000 + t))", "0"]']
    a = run_scenario(load("numerical", sets), kernel="python")
    b = run_scenario(load("numerical", sets), kernel="compiled")
    assert a.meta["status"] == b.meta["status"] == "diverged"
    assert np.isnan(a.d[0, 0])
    for name, arr in a.arrays().items():
        np.testing.assert_array_equal(arr.view(np.uint64), b.arrays()[name].view(np.uint64),
                                      err_msg=name)
    assert a.d.view(np.uint64)[0, 0] == np.array(np.nan).view(np.uint64)  # 0x7ff8...0


def test_without_the_command_line_a_held_ctrl_c_still_reaches_the_caller(tmp_path,
                                                                         monkeypatch):
    # The Python API: a Ctrl-C while the files are written is held until they are whole,
    # then raised (it must not be lost: the caller's program asked to stop).
    from fadi_mj.runner import run_to_files
    from fadi_mj.scenario import load

    orig = NpzSink.close

    def close(self, meta):
        _signal_self(signal.SIGINT)
        orig(self, meta)

    monkeypatch.setattr(NpzSink, "close", close)
    out = tmp_path / "o"
    with pytest.raises(KeyboardInterrupt):
        run_to_files(load("numerical", ["horizon=0.05"]), out, record=False)
    s, a = _summary(out), _arrays(out)
    assert s["status"] == "ok" and a["t"].shape[0] == s["steps"] + 1 == SHORT_ROWS


@pytest.mark.parametrize("text,words", [
    ('[sweep]\nscenario = "numerical"\n[sweep.grid]\n"controller.eps" = [0.01]\n[bogus]\n',
     "bogus: unknown table"),
    ('[sweep]\nscenario = "numerical"\ngrid = 5\n', "sweep.grid: expected a table"),
    ('sweep = 3\n', "sweep: expected a table"),
    ('[sweep]\nscenario = "numerical"\nrange = [1, 2]\n', "sweep.range: expected a table"),
    ('[sweep]\nscenario = "numerical"\nseed = -1\n[sweep.range]\n"controller.eps" = '
     '"0.01:0.1"\n', "--seed: expected an integer >= 0"),
])
def test_a_sweep_file_with_wrong_tables_is_one_line(tmp_path, capsys, text, words):
    f = tmp_path / "sw.toml"
    f.write_text(text)
    assert cli.main(["sweep", str(f), "--out", str(tmp_path / "o")]) == 2
    assert words in _one_line(capsys)
    assert not (tmp_path / "o").exists()


def test_a_run_ending_in_nan_keeps_the_largest_error_before_it(tmp_path):
    # N7: one NaN in a chunk made max(0.0, nan) drop the whole chunk: max_abs_error was 0.0
    # where the rows before the NaN reach |e| = 10.99. It is now the largest |e| recorded.
    out = tmp_path / "o"
    code = cli.main(["run", "numerical", "--set", "horizon=0.02", "--set",
                     'reference.y="sin(exp(100000*t))"', "--set", 'reference.dy="0"',
                     "--set", "output.kernel=python", "--no-progress", "--no-record",
                     "--out", str(out)])
    assert code == 3
    a = _arrays(out)
    err = np.abs(a["x"][:, 0] - a["y_ref"][:, 0])
    assert np.isnan(err).any()
    s = _summary(out)
    assert s["max_abs_error"] == float(np.nanmax(err)) > 10.0
    assert s["max_abs_u"] == float(np.nanmax(np.abs(a["u"]))) > 0.0


@pytest.mark.parametrize("sets,words", [
    # N8: random.Random(seed) takes |seed|, so -7 drew what 7 draws
    ({"noise.seed": -7}, "noise.seed: must be >= 0 (a negative seed draws what its absolute "
                         "value draws), got -7"),
    # N9: the results' columns are named by the labels; to_pandas kept one of three
    ({"system.state_labels": ["x", "x", "x"]},
     "system.state_labels: each must be distinct, 'x' is given 3 times"),
])
def test_values_that_would_silently_repeat_results_are_refused(sets, words):
    from fadi_mj.scenario import ScenarioError, load

    name = "arm_expressions" if "system.state_labels" in sets else "numerical_noise"
    with pytest.raises(ScenarioError) as exc:
        load(name, sets)
    assert str(exc.value) == words


def test_a_mujoco_plant_that_resets_itself_ends_the_run_as_diverged(tmp_path, capfd):
    # N6: with J = 1e308 MuJoCo finds QACC huge, resets its data every step and warns; the
    # run said "ok" and exit 0 with the joint velocity 0 in every row. MuJoCo's counters are
    # read after each chunk: the run is diverged, in MuJoCo's words.
    out = tmp_path / "o"
    code = cli.main(["run", "arm_as_printed", "--set", "horizon=0.05", "--set",
                     "plant.constants.J=1e308", "--set", "output.kernel=python",
                     "--no-progress", "--no-record", "--out", str(out)])
    assert code == 3
    assert _summary(out)["status"] == "diverged"
    err = capfd.readouterr().err
    assert ("the plant became unstable between t = 0 and 0.05 s: MuJoCo warned 1 time(s): "
            "Nan, Inf or huge value in QACC at DOF 0. The simulation is unstable.") in err


def test_runs_without_out_each_get_their_own_folder(tmp_path, monkeypatch, capsys):
    # The README's lines ran one after another: a second run of one scenario without --out
    # gave "folder exists" (naming an --out that was never given). Each run now gets
    # runs/<scenario>/<stamp>, and runs/<scenario>/latest points at the newest.
    monkeypatch.chdir(tmp_path)
    for _ in range(2):
        assert cli.main(["run", "numerical", "--set", "horizon=0.001", "--set",
                         "output.kernel=python", "--no-progress", "--no-record"]) == 0
    runs = tmp_path / "runs" / "numerical"
    folders = sorted(p.name for p in runs.iterdir() if p.name != "latest")
    assert len(folders) == 2 and os.readlink(runs / "latest") == folders[-1]
    assert all((runs / f / "summary.json").is_file() for f in folders)
    assert f"results: runs/numerical/{folders[-1]}/trajectory.npz" in capsys.readouterr().out


@pytest.mark.parametrize("case,words", [
    ("own", "--save {out}/trajectory.npz: is the run's own trajectory.npz"),
    ("scenario", "--save {scenario}: is the scenario file being run"),
    ("exists", "--save {keep}: exists (use --overwrite to replace it)"),
    ("folder", "--save {out}: is a folder, not a file"),
])
def test_save_never_replaces_what_it_should_not(tmp_path, capsys, case, words):
    # N3: --save overwrote any file, the run's own trajectory.npz and the scenario file too
    from fadi_mj.scenario import load_raw, to_toml

    out, scenario, keep = tmp_path / "o", tmp_path / "s.toml", tmp_path / "keep.rrd"
    out.mkdir()
    scenario.write_text(to_toml(load_raw("numerical")))
    keep.write_bytes(b"precious")
    save = {"own": out / "trajectory.npz", "scenario": scenario, "exists": keep,
            "folder": out}[case]
    before = scenario.read_text()
    code = cli.main(["run", str(scenario), *SHORT, "--no-progress", "--out", str(out),
                     "--save", str(save)])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"fadi-mj: {words.format(out=out, scenario=scenario, keep=keep)}"]
    assert scenario.read_text() == before and keep.read_bytes() == b"precious"
    assert os.listdir(out) == []


@pytest.mark.parametrize("name,sets,words", [
    ("numrical", {}, "scenario 'numrical': no such built-in scenario or file (did you mean "
                     "'numerical'?)"),
    ("numerical", {"controller.epss": 0.1}, "controller.epss: unknown key (did you mean "
                                            "'controller.eps'?)"),
    ("numerical", {"controller.kind": "fadii"}, "controller.kind: 'fadii' is not one of fadi, "
                                                "abb (did you mean 'fadi'?)"),
    ("numerical", {"contrller.k": [1, 2]}, "contrller: unknown table (did you mean "
                                           "'controller'?)"),
])
def test_an_unknown_name_suggests_the_nearest(name, sets, words):
    from fadi_mj.scenario import ScenarioError, load

    with pytest.raises(ScenarioError) as exc:
        load(name, sets)
    assert str(exc.value).startswith(words)


def test_extends_is_relative_to_the_extending_file_wherever_it_runs(tmp_path, monkeypatch):
    # N5 (a): extends tried the current directory first, so proj/child.toml gave horizon 1 when
    # run from proj/ and 99 from its parent (where another base.toml lay).
    from fadi_mj.scenario import load, load_raw, to_toml

    proj = tmp_path / "proj"
    proj.mkdir()
    for folder, horizon in ((proj, 1.0), (tmp_path, 99.0)):
        raw = load_raw("numerical")
        raw["horizon"] = horizon
        (folder / "base.toml").write_text(to_toml(raw))
    (proj / "child.toml").write_text('extends = "base.toml"\n')
    for cwd, path in ((proj, "child.toml"), (tmp_path, "proj/child.toml")):
        monkeypatch.chdir(cwd)
        assert load(path).horizon == 1.0


def test_a_model_path_in_an_extended_file_is_relative_to_that_file(tmp_path, monkeypatch):
    # N5 (b): plant.model in a file another one extends resolved against the extending
    # (top-level) file's folder: arm/base.toml's "arm.xml" was looked for in proj/.
    import shutil

    from fadi_mj.scenario import load, load_raw, to_toml
    from tests.conftest import ROOT

    (tmp_path / "arm").mkdir()
    (tmp_path / "proj").mkdir()
    shutil.copy(ROOT / "models" / "one_link_arm.xml", tmp_path / "arm" / "arm.xml")
    raw = load_raw("arm_as_printed")
    raw["plant"]["model"] = "arm.xml"
    (tmp_path / "arm" / "base.toml").write_text(to_toml(raw))
    (tmp_path / "proj" / "child.toml").write_text('extends = "../arm/base.toml"\n')
    monkeypatch.chdir(tmp_path)
    sc = load("proj/child.toml")
    assert Path(sc.spec.plant.model) == tmp_path / "arm" / "arm.xml"
    # a path given on the command line is the command line's: relative to where it runs
    monkeypatch.chdir(tmp_path / "arm")
    assert Path(load(str(tmp_path / "proj" / "child.toml"),
                     ["plant.model='arm.xml'"]).spec.plant.model) == Path("arm.xml")


def test_a_sweep_files_scenario_is_relative_to_it_and_workers_get_absolute_paths(
        tmp_path, monkeypatch):
    # N5 (c, d): a sweep file's scenario resolved against the current directory, and a
    # worker (a Dask worker in a folder of its own) opened a relative path in its own.
    from fadi_mj.scenario import load_raw, to_toml
    from fadi_mj.studies.sweep import load_sweep, run_point

    (tmp_path / "study").mkdir()
    raw = load_raw("numerical")
    raw["horizon"] = 0.001
    (tmp_path / "study" / "mine.toml").write_text(to_toml(raw))
    (tmp_path / "study" / "s.toml").write_text(
        '[sweep]\nscenario = ["mine.toml", "numerical"]\n'
        '[sweep.set]\n"output.kernel" = "python"\n')
    monkeypatch.chdir(tmp_path)
    sw = load_sweep("study/s.toml")
    sw.check()
    tasks = sw.tasks()
    assert tasks[0]["values"]["scenario"] == "mine.toml"  # the table shows it as written
    assert tasks[0]["scenario_files"]["mine.toml"] == str(tmp_path / "study" / "mine.toml")
    (tmp_path / "elsewhere").mkdir()  # anywhere else: the task holds the file
    monkeypatch.chdir(tmp_path / "elsewhere")
    assert run_point(tasks[0])["status"] == "ok"


def test_taking_a_folder_removes_only_this_packages_temporaries_and_only_once_taken(
        tmp_path, capsys):
    # N2: taking an --out folder deleted any .*.tmp file and .*.tmp/ tree, the user's own
    # included, even when the run then refused the folder.
    out = tmp_path / "o"
    out.mkdir()
    (out / ".notes.tmp").write_text("mine")
    (out / ".cache.tmp").mkdir()
    (out / ".cache.tmp" / "f").write_text("mine")
    ours = out / ".trajectory.npz.abcd1234.tmp"
    ours.write_bytes(b"PK")
    (out / "results.txt").write_text("a finished folder: not empty")
    assert _run(out) == 2  # refused: not empty, and nothing in it touched
    assert ours.exists() and (out / ".notes.tmp").exists()
    assert _run(out, "--overwrite") == 0
    assert not ours.exists()  # a killed run's temporary, removed once the folder is taken
    assert (out / ".notes.tmp").read_text() == "mine"
    assert (out / ".cache.tmp" / "f").read_text() == "mine"
    assert "removed 1 temporary file(s)" in capsys.readouterr().err


def test_keys_update_on_a_full_disk_leaves_the_file_whole(tmp_path, monkeypatch, capsys):
    # N15: keys --update rewrote the file in place; on a full disk README was cut mid-table
    readme = tmp_path / "README.md"
    before = "# x\n<!-- keys:start -->\nold\n<!-- keys:end -->\ntail\n"
    readme.write_text(before)

    def full(path, write, mode="wb"):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(outputs, "atomic_write", full)
    assert cli.main(["keys", "--update", str(readme)]) == 2
    assert readme.read_text() == before
    assert capsys.readouterr().err.strip() == (
        f"fadi-mj: --update {readme}: cannot write it: No space left on device; the file is "
        f"unchanged")


def test_a_run_refused_after_its_folder_is_made_leaves_no_empty_folder(tmp_path, monkeypatch,
                                                                      capsys):
    # A run without --out whose plant cannot be built (exit 2) took runs/<name>/<stamp>: the
    # empty folder is removed again and latest is not pointed at it.
    from fadi_mj import runner

    def refuse(*a, **k):
        raise ValueError("plant.model: the model does not compile")

    monkeypatch.chdir(tmp_path)
    assert cli.main(["run", "numerical", "--set", "horizon=0.001", "--set",
                     "output.kernel=python", "--no-progress", "--no-record"]) == 0
    first = os.readlink(tmp_path / "runs" / "numerical" / "latest")
    monkeypatch.setattr(runner, "run_to_files", refuse)
    assert cli.main(["run", "numerical", "--no-progress", "--no-record"]) == 2
    assert "the model does not compile" in capsys.readouterr().err
    assert sorted(os.listdir(tmp_path / "runs" / "numerical")) == [first, "latest"]
    assert os.readlink(tmp_path / "runs" / "numerical" / "latest") == first


@pytest.mark.slow  # compiles example 1's loop twice in caches of its own (~50 s on 2 cores)
def test_a_damaged_cache_file_is_compiled_again_with_one_line(tmp_path):
    # A cache file cut short (a full disk, a killed process) failed every later run with a
    # traceback until it was removed by hand. Now the loop is compiled again, and says so.
    import subprocess
    import sys

    from tests.conftest import ROOT

    env = dict(os.environ, FADI_MJ_CACHE_DIR=str(tmp_path / "f"),
               NUMBA_CACHE_DIR=str(tmp_path / "n"))

    def run(name):
        return subprocess.run([sys.executable, "-m", "fadi_mj.cli", "run", "numerical",
                               "--set", "horizon=0.001", "--no-record", "--no-progress",
                               "--out", str(tmp_path / name)], cwd=ROOT, env=env,
                              capture_output=True, text=True, timeout=600)

    assert run("a").returncode == 0
    damaged = list((tmp_path / "n").rglob("loops.closed_loop__*.nbc"))
    assert damaged
    for f in damaged:
        f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    p = run("b")
    assert p.returncode == 0, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if "could not be loaded" in ln]
    assert len(lines) == 1 and lines[0].startswith("fadi-mj: the cached compiled loop could "
                                                   "not be loaded (")
    assert lines[0].endswith("); compiling it again") and "Traceback" not in p.stderr
    again = run("c")
    assert again.returncode == 0 and "could not be loaded" not in again.stderr


@pytest.mark.parametrize("name", ["trajectory.npz", "summary.json", "recording.rrd"])
def test_overwrite_refuses_a_folder_where_a_result_file_goes(tmp_path, capsys, name):
    # N12: a folder named like a result file made --overwrite end in a traceback (exit 1)
    # after the whole run; it is refused before the run, in one line, and left as it was.
    out = tmp_path / "o"
    (out / name).mkdir(parents=True)
    (out / name / "mine").write_text("keep")
    assert _run(out, "--overwrite") == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{name} is a folder, which --overwrite does not " in err
    assert (out / name / "mine").read_text() == "keep"


@pytest.mark.parametrize("scenario,sets,code,words", [
    ("numerical", ["horizon=1e308"], 2, "horizon/plant.dt: inf samples exceed the limit"),
    ("numerical", ["plant.dt=5e-324"], 2, "(more than a float can count); shorten horizon"),
    ("arm_as_printed", ["plant.constants.R0=1e300"], 2, "these values overflow or divide"),
    ("arm_as_printed", ["plant.constants.L0=1e300"], 2, "these values overflow or divide"),
    # H underflows in the motor's step (H dt/L_a = 0): the step's mean is its limit, 1;
    # the run then goes on, and these constants make it diverge: a documented end
    ("arm_as_printed", ["plant.constants.H=5e-324"], 3, "diverged: state x3"),
])
def test_values_beyond_floats_range_end_in_one_line(tmp_path, capsys, scenario, sets, code,
                                                    words):
    # N12: each of these ended in an OverflowError or ZeroDivisionError traceback (exit 1).
    args = [a for kv in sets for a in ("--set", kv)]
    if not any(kv.startswith("horizon=") for kv in sets):
        args += ["--set", "horizon=0.001"]
    assert cli.main(["run", scenario, *args, "--set", "output.kernel=python", "--no-record",
                     "--no-progress", "--out", str(tmp_path / "o")]) == code
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err and err.count("\n") == 1


def test_a_mujoco_parser_error_is_one_line(tmp_path, capsys):
    # MuJoCo's parser writes the element and line under its message: three lines before.
    model = tmp_path / "bad.xml"
    model.write_text('<mujoco>\n<worldbody>\n<body name="a"><geom type="sphere" size="x"/>'
                     '</body>\n</worldbody>\n</mujoco>\n')
    f = tmp_path / "s.toml"
    f.write_text(f'extends = "arm_as_printed"\n[plant]\nmodel = "{model}"\n')
    assert cli.main(["validate", str(f)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "XML Error: bad format in attribute 'size'; Element 'geom', line 3" in err


@pytest.mark.parametrize("command", ["sweep", "compare"])
def test_a_signal_during_the_final_writes_waits_for_them_and_says_so(tmp_path, monkeypatch,
                                                                     capsys, command):
    # N14: a signal while a sweep's table or a comparison's files were written printed
    # "nothing written" beside the files written. It now waits for them, and says so.
    from fadi_mj import outputs
    from fadi_mj.studies.sweep import table as sweeps  # where write_sweep_files finds it

    out = tmp_path / "o"
    if command == "sweep":
        orig = sweeps.write_table

        def write_table(res, folder):
            _signal_self(signal.SIGINT)
            return orig(res, folder)

        monkeypatch.setattr(sweeps, "write_table", write_table)
        args = ["sweep", "numerical", "--grid", "initial.u=0.1,0.2", "--set", "horizon=0.001",
                "--set", "output.kernel=python", "--jobs", "1"]
        names = ["sweep.csv", "sweep.json"]
    else:
        orig = outputs.atomic_write

        def atomic(path, write, mode="wb"):
            if path.name == "comparison.json":
                _signal_self(signal.SIGINT)
            return orig(path, write, mode)

        monkeypatch.setattr(outputs, "atomic_write", atomic)
        args = ["compare", "numerical", "--set", "horizon=0.001", "--set",
                "output.kernel=python"]
        names = ["comparison.json"]
    extra = ["--no-progress"] if command == "sweep" else []
    assert cli.main([*args, *extra, "--no-record", "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert "SIGINT arrived while the " in err and "they were finished first" in err
    assert "nothing written" not in err
    for name in names:
        assert (out / name).stat().st_size > 0
