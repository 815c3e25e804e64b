"""The package's one progress bar (fadi_mj/progress.py): tqdm's on a terminal (a widget in
Jupyter), plain lines without control characters elsewhere (logs, pipes), and the commands
that use it."""

from __future__ import annotations

import io
import json

import fadi_mj
from fadi_mj.cli import main
from fadi_mj.progress import Progress, SweepProgress


class Stream(io.StringIO):
    def __init__(self, tty: bool) -> None:
        super().__init__()
        self.tty = tty

    def isatty(self) -> bool:
        return self.tty


def test_on_a_terminal_the_bar_is_redrawn_in_place_and_erased():
    s = Stream(tty=True)
    bar = Progress(True, "run ", unit="steps", delay=0.0, stream=s)
    for k in range(0, 101, 25):
        bar(k, 100)
    drawn = s.getvalue()
    assert "\n" not in drawn and drawn.count("\r") >= 5  # tqdm redraws with \r
    assert "run:  50%|#####     | 50/100 [" in drawn
    assert "0/100 [00:00<?" in drawn  # no rate yet: the time left is "?", not 0 s
    bar.close()
    assert s.getvalue()[len(drawn):].strip(" \r") == ""  # erased: blanks between \r


def test_off_a_terminal_it_writes_a_line_per_tenth_and_no_control_characters():
    s = Stream(tty=False)
    bar = Progress(True, "run ", unit="steps", delay=0.0, force=True, stream=s)
    for k in range(1001):
        bar(k, 1000)
    bar.close()
    lines = s.getvalue().splitlines()
    assert len(lines) == 11  # 0, 10, ..., 100 %: a notebook cell is not flooded
    assert lines[0].startswith("run 0/1000 steps") and lines[-1].startswith("run 1000/1000 steps")
    assert not any(c in s.getvalue() for c in "\r\b\x1b")
    # the CLI draws only on a terminal: unforced, nothing
    quiet = Stream(tty=False)
    Progress(True, delay=0.0, stream=quiet)(5, 10)
    assert quiet.getvalue() == ""


def test_the_sweep_bar_counts_rows_not_ok_and_lost_tracking():
    s = Stream(tty=True)
    bar = SweepProgress(True, stream=s)
    rows = [{"status": "ok", "tracking": "held"}, {"status": "ok", "tracking": "lost"},
            {"status": "diverged", "tracking": "-"}]
    for i, r in enumerate(rows):
        bar(i + 1, 3, r)
    last = s.getvalue().rsplit("\r", 1)[1]
    assert last.startswith("100%|##########| 3/3 [")
    assert last.endswith(", 1 not ok, 1 lost tracking]")


def test_bench_shows_each_case_on_stderr_unless_told_not_to(monkeypatch, capsys):
    import sys

    from fadi_mj.studies import bench

    def fake(steps, repeats, python_steps, progress):
        for k, label in enumerate(("loading the compiled loops", "repeat 1/1: bare mj_step")):
            progress(label, k, 2)
        progress("done", 2, 2)
        return {"steps": steps}

    monkeypatch.setattr(bench, "run_bench", fake)
    monkeypatch.setattr(sys, "stderr", Stream(tty=True))
    assert main(["bench", "--json", "--steps", "100", "--repeats", "1"]) == 0
    err = sys.stderr.getvalue()
    assert "| 1/2 [" in err and "repeat 1/1: bare mj_step]" in err and "done]" in err
    assert json.loads(capsys.readouterr().out) == {"steps": 100}
    monkeypatch.setattr(sys, "stderr", Stream(tty=True))
    assert main(["bench", "--json", "--steps", "100", "--repeats", "1", "--no-progress"]) == 0
    assert sys.stderr.getvalue() == ""


def test_the_python_sweep_reports_progress_as_plain_lines(capsys):
    # pytest's captured stderr is not a terminal, as in Jupyter: lines, no carriage return
    fadi_mj.sweep("numerical", grid={"initial.u": [0.0, 1.0]}, sets={"horizon": 0.05},
                  jobs=1, progress=True)
    err = capsys.readouterr().err
    assert "\r" not in err
    assert [ln.split("  ")[0] for ln in err.splitlines()] == ["1/2 points", "2/2 points"]
