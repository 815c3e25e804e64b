"""Shared helpers for the tests."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def run_cli(*args: str, cwd: Path | None = None,
            timeout: float = 600) -> subprocess.CompletedProcess:
    """Run ``fadi-mj`` in a subprocess (the real entry point, real exit codes)."""
    env = dict(os.environ)
    env.pop("PYTHONWARNINGS", None)
    return subprocess.run([sys.executable, "-m", "fadi_mj.cli", *args], capture_output=True,
                          text=True, cwd=cwd or ROOT, timeout=timeout, env=env)


@pytest.fixture
def cli():
    return run_cli


@pytest.fixture(autouse=True)
def python_signals():
    """Python's own dispositions of SIGINT and SIGTERM for every test, whatever the suite was
    started with (a shell starts a background job with SIGINT ignored, and the tests that
    signal themselves or a child then saw nothing), restored after it. A test that needs
    another disposition sets it itself (test_robustness.py: SIGINT ignored)."""
    import signal

    old = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    yield
    for sig, handler in old.items():
        signal.signal(sig, handler)


#: The loops the quick run compiles (tests/test_numerics.py QUICK_COMPILED, as scenario and
#: overrides): every other quick test that runs compiled runs one of these.
QUICK_LOOPS = (("numerical", ["plant.kind=analytic"]),
               ("arm_as_printed", ["plant.kind=mujoco"]),
               ("arm_as_printed", ["plant.kind=analytic"]))


@pytest.fixture(scope="session", autouse=True)
def _quick_loops_compiled_first(request):
    """Compile (or load) the quick run's loops before its first test, each xdist worker its
    share: a loop compiles in 15-25 s on 2 cores, and two workers that meet a new loop at
    once each compile it. Only where the session runs the compiled goldens of these loops
    (the whole quick run, or test_numerics.py): a few tests run without it."""
    from fadi_mj.core.jit import available

    wanted = any(item.name.startswith("test_compiled_equals_its_golden[")
                 and item.get_closest_marker("slow") is None for item in request.session.items)
    if not (available() and wanted):
        return
    from fadi_mj.runner import run_scenario
    from fadi_mj.scenario import load

    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    index, count = int(worker[2:]), int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    for name, sets in QUICK_LOOPS[index::count]:
        run_scenario(load(name, ["horizon=0.0003", *sets]), kernel="compiled")


def wait_for_points(out, count, proc, timeout=300.0, settle=1.0):
    """Wait until ``count`` points of the sweep writing ``out`` (``--keep-trajectories``)
    have finished, failing if ``proc`` exits first or ``timeout`` [s] passes; then
    ``settle`` [s] more, for their rows to reach the sweep's process (a point's files are
    on disk before its row comes back from the worker that wrote them)."""
    import time

    end = time.monotonic() + timeout
    while len(list(out.glob("points/*/summary.json"))) < count:
        assert proc.poll() is None, proc.stderr.read()
        assert time.monotonic() < end, f"fewer than {count} points finished in {timeout} s"
        time.sleep(0.2)
    time.sleep(settle)
