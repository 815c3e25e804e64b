"""The control core imports numpy only: it must work with mujoco and rerun unavailable."""

from __future__ import annotations

import subprocess
import sys

CODE = """
import sys
sys.modules['mujoco'] = None   # any import of mujoco now raises ImportError
sys.modules['rerun'] = None
import fadi_mj, fadi_mj.core, fadi_mj.domains, fadi_mj.simulation, fadi_mj.scenario, fadi_mj.runner
from fadi_mj.runner import run_scenario
from fadi_mj.scenario import load
res = run_scenario(load('numerical', ['horizon=0.01']))
assert res.meta['status'] == 'ok', res.meta
bad = [m for m in sys.modules if m.split('.')[0] in ('mujoco', 'rerun') and sys.modules[m]]
assert not bad, bad
print('ok')
"""


def test_core_runs_without_mujoco_and_rerun():
    out = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"
