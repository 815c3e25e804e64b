"""docs/REPRODUCTION.md is current: its numbers are what the code measures and what `run` writes."""

from __future__ import annotations

import json
import re

import pytest

from fadi_mj.studies.report import FIGURES, claims, close_enough, measure, read_numbers
from fadi_mj.studies.report_mimo import FIGURES as MIMO_FIGURES
from fadi_mj.studies.report_mimo import claims as mimo_claims
from tests.conftest import ROOT

REPORT = ROOT / "docs" / "REPRODUCTION.md"


@pytest.fixture(scope="module")
def committed():
    return read_numbers(REPORT)


@pytest.mark.slow
def test_committed_report_matches_the_code(committed):
    # Every run is deterministic, so the numbers agree to round-off; 1e-6 relative leaves room
    # for a libm that rounds differently. If this fails, run `fadi-mj report` and commit.
    fresh, _ = measure()
    diffs = close_enough(fresh, committed, rel=1e-6)
    assert not diffs, "docs/REPRODUCTION.md is stale (run `fadi-mj report`): " + "; ".join(
        diffs[:5])
    text = REPORT.read_text()
    for claim, measured, verdict in claims(fresh):
        assert f"| {claim} | {measured} | {verdict} |" in text
    for claim, measured, verdict in mimo_claims(fresh["mimo"]):
        assert f"| {claim} | {measured} | {verdict} |" in text


def test_report_numbers_equal_what_run_writes(cli, tmp_path, committed):
    # The report's example-1 FADI row against `fadi-mj run numerical` (same scenario, 10 s).
    out = tmp_path / "n"
    p = cli("run", "numerical", "--no-record", "--out", str(out))
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    row = committed["runs"]["ex1_fadi"]
    for key in ("rms_error", "abs_error_at", "max_abs_u", "max_abs_u_applied",
                "saturated_fraction", "observer_rms_error", "steps", "bounded"):
        assert not close_enough(s[key], row[key], rel=1e-9), key


def test_every_figure_is_there():
    text = REPORT.read_text()
    linked = re.findall(r"!\[[^]]*\]\((figures/fig\d\d\.png)\)", text)
    # the paper's 16, and 17-18 of the multi-input section (fadi_mj/studies/report_mimo.py)
    assert len(FIGURES) == 16 and len(MIMO_FIGURES) == 2
    assert len(linked) == len(FIGURES) + len(MIMO_FIGURES)
    for rel in linked:
        assert (REPORT.parent / rel).stat().st_size > 10_000  # a drawn figure, not a stub
