"""The examples run as a user would run them: the script as a program, the notebook's code
cells in order in one namespace (what a kernel does; no Jupyter needed)."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys

import pytest

from tests.conftest import ROOT

EXAMPLES = ROOT / "examples"


@pytest.mark.slow
def test_the_script_runs_and_prints_what_it_says(tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    p = subprocess.run([sys.executable, str(EXAMPLES / "quickstart.py")], cwd=tmp_path,
                       capture_output=True, text=True, env=env, timeout=600)
    assert p.returncode == 0, p.stderr
    out = p.stdout
    # a larger k_1 converges faster: |e| at 2 s falls from 0.2252 (k_1 = 2, the paper's;
    # docs/REPRODUCTION.md) to below 0.01
    assert "k1 = 2: |e|(1 s) = 1.6507, |e|(2 s) = 0.2252" in out
    assert "k1 = 4: ok, |e| at 2 s = 0.0038" in out
    assert out.count(": ok, rms error") == 3  # the three sweep points
    assert "virtual reading: input u reached" in out and "(74569 samples)" in out
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        assert 'pip install "fadi-mj[plots]"' in out
    else:
        assert (tmp_path / "quickstart.png").stat().st_size > 10_000


@pytest.mark.slow
def test_the_notebook_runs_cell_by_cell(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = json.loads((EXAMPLES / "quickstart.ipynb").read_text())
    assert nb["nbformat"] == 4
    ns: dict = {"__name__": "__main__"}
    for cell in nb["cells"]:
        if cell["cell_type"] != "code":
            continue
        assert not cell["outputs"], "commit the notebook without outputs"
        src = "".join(cell["source"])
        # a kernel shows the value of a cell's last expression: keep it to check
        tree = ast.parse(src)
        last = None
        if tree.body and isinstance(tree.body[-1], ast.Expr):
            tail = ast.Expression(tree.body.pop().value)
            exec(compile(tree, "<cell>", "exec"), ns)
            last = eval(compile(tail, "<cell>", "eval"), ns)
        else:
            exec(compile(tree, "<cell>", "exec"), ns)
        if "fadi_mj.sweep(" in src:
            assert [r[1] for r in last] == ["ok", "ok", "ok"]
    out = capsys.readouterr().out
    assert "input u reached 1.03e+06 at t = 0.74568 s (74569, 1)" in out
    assert ns["r"].meta["status"] == "ok"
